import geopandas as gpd
import numpy as np
import pandas as pd
import pytest
import shapely
from rasterio.transform import from_origin

from gisslip import Scene
from gisslip.crs import DEFAULT_PROJECTED, same_crs
from gisslip.errors import InputError, PluginError, SchemaError
from gisslip.raster_io import write_raster
from gisslip.scene import write_manifest
from gisslip.testing import SCENE_CRS, plane_dtm
from gisslip.vector_io import write_vector


@pytest.fixture()
def scene_dir(tmp_path):
    plane_dtm(tmp_path / "dtm.tif", size=200, res=1.0, dzdx=0.05)
    classes = np.ones((200, 200), np.uint8)
    classes[:, 100:] = 5  # east half bedrock
    write_raster(tmp_path / "classes.tif", classes, transform=from_origin(-100, 100, 1, 1), crs=SCENE_CRS,
                 nodata=0, plugin="terrain_classes")
    fp = gpd.GeoDataFrame({"footprint_id": [10, 11, 12], "sol": [1, 2, 3], "terrain_class": [1, 5, 1],
                           "ti": [80.0, 400.0, 150.0]},
                          geometry=[shapely.Point(-50, 0).buffer(5), shapely.Point(40, 0).buffer(5),
                                    shapely.Point(-20, 60).buffer(5)], crs=SCENE_CRS)
    write_vector(fp, tmp_path / "footprints.gpkg", layer="gts_footprints")
    # drives given in another Mars CRS: the scene reprojects vectors
    from gisslip.crs import from_lonlat, to_lonlat

    lon, lat = to_lonlat([-45.0, 35.0, 0.0], [5.0, 5.0, 80.0], SCENE_CRS)
    x, y = from_lonlat(lon, lat, DEFAULT_PROJECTED)
    drives = gpd.GeoDataFrame({"drive_id": ["a", "b", "c"], "site": ["s1", "s2", "s3"], "sol": [1, 2, 3],
                               "slope_deg": [3.0, 5.0, 1.0], "slip_pct": [40.0, 5.0, 10.0], "length_m": [1.0] * 3,
                               "heading_deg": [90.0] * 3, "terrain_class": [1, 1, 5]},
                              geometry=[shapely.LineString([(xi, yi), (xi + 1, yi)])
                                        for xi, yi in zip(x, y, strict=True)],
                              crs=DEFAULT_PROJECTED)
    write_vector(drives, tmp_path / "drives.gpkg", layer="drives")
    write_manifest(tmp_path, {"dtm": {"plugin": "hirise_dtm", "path": "dtm.tif"},
                              "classes": {"plugin": "terrain_classes", "path": "classes.tif"},
                              "footprints": {"plugin": "gts_footprints", "path": "footprints.gpkg"},
                              "drives": {"plugin": "drives", "path": "drives.gpkg"}}, name="test scene")
    return tmp_path


def test_scene_opens_from_a_manifest_in_one_crs(scene_dir):
    scene = Scene.open(scene_dir)
    assert scene.name == "test scene" and len(scene) == 4
    assert same_crs(scene.crs, SCENE_CRS)
    assert same_crs(scene["drives"].crs, SCENE_CRS)  # reprojected from IAU_2015:49910
    x0 = shapely.get_x(shapely.get_point(scene["drives"].data.geometry.values, 0))
    np.testing.assert_allclose(x0, [-45.0, 35.0, 0.0], atol=1e-6)


def test_values_at_points(scene_dir):
    scene = Scene.open(scene_dir)
    z = scene.values_at("dtm", [shapely.Point(10.5, 3.5), shapely.Point(-20.5, 0.5)])
    np.testing.assert_allclose(z, [-4500 + 0.05 * 10.5, -4500 - 0.05 * 20.5], atol=1e-3)
    assert scene.values_at("classes", np.array([[-10.0, 0.0], [10.0, 0.0]])).tolist() == [1.0, 5.0]


def test_zonal_stats_over_footprints(scene_dir):
    scene = Scene.open(scene_dir)
    stats = scene.zonal_stats("classes", scene["footprints"].data, stats=("min", "max", "count"))
    assert stats["min"].tolist() == [1.0, 5.0, 1.0]
    assert (stats["count"] > 70).all()


def test_footprints_near_a_point_and_drives_inside_a_polygon(scene_dir):
    scene = Scene.open(scene_dir)
    near = scene.footprints_near((-45.0, 0.0), distance=2.0)
    assert near["footprint_id"].tolist() == [10]
    inside = scene.drives_inside(shapely.box(-100, -100, 0, 100))
    assert sorted(inside["drive_id"]) == ["a", "c"]


def test_nearest_same_class_footprint_to_each_drive(scene_dir):
    scene = Scene.open(scene_dir)
    any_class = scene.nearest("drives", "footprints", target_columns=["ti"])
    assert any_class["nearest_footprint_id"].tolist() == [10, 11, 12]
    same = scene.nearest("drives", "footprints", same="terrain_class", target_columns=["ti"])
    # drive b (sand) skips the bedrock footprint 11 next to it; drive c (bedrock) finds 11
    assert same["nearest_footprint_id"].tolist() == [10, 12, 11]
    assert same["nearest_ti"].tolist() == [80.0, 150.0, 400.0]
    d_b = shapely.distance(scene["drives"].data.geometry.iloc[1], scene["footprints"].data.geometry.iloc[2])
    assert same["nearest_distance_m"].iloc[1] == pytest.approx(d_b)
    capped = scene.nearest("drives", "footprints", same="terrain_class", max_distance=10.0)
    assert capped["nearest_distance_m"].isna().tolist() == [False, True, True]


def test_rasters_in_another_mars_crs_are_read_through_a_warped_view(scene_dir):
    """(This was a refusal; rasters in another Mars CRS are now warped: tests/test_warped_rasters.py.)"""
    from gisslip.crs import from_lonlat, local_equirectangular, to_lonlat

    other_crs = local_equirectangular(137.0, -4.0)  # over the scene (a raster missing it is refused)
    (x,), (y,) = from_lonlat(*to_lonlat([0.0], [0.0], SCENE_CRS), other_crs)
    plane_dtm(scene_dir / "other.tif", size=50, crs=other_crs, origin=(x - 25.0, y + 25.0))
    text = (scene_dir / "scene.toml").read_text() + '\n[layers.other]\nplugin = "hirise_dtm"\npath = "other.tif"\n'
    (scene_dir / "scene.toml").write_text(text)
    scene = Scene.open(scene_dir)
    other = scene["other"]
    assert other.source_path == scene_dir / "other.tif" and other.resampling == "bilinear"
    assert same_crs(other.crs, scene.crs) and other.path.suffix == ".vrt"


def test_manifest_with_unknown_plugin_or_missing_keys(scene_dir):
    (scene_dir / "scene.toml").write_text('[layers.x]\nplugin = "lidar"\npath = "dtm.tif"\n')
    with pytest.raises(PluginError, match="lidar"):
        Scene.open(scene_dir)
    (scene_dir / "scene.toml").write_text('[layers.x]\npath = "dtm.tif"\n')
    with pytest.raises(SchemaError, match="layers.x.plugin"):
        Scene.open(scene_dir)
    with pytest.raises(InputError, match="no scene manifest"):
        Scene.open(scene_dir / "missing")


def test_predicted_slip_at_points_and_along_a_path_on_the_sample_scene():
    from conftest import REPO

    from gisslip.slip import MixtureOfExperts

    scene = Scene.open(REPO / "sample_data")
    drives = scene["drives"].data
    sand = drives[drives["kind"] == "sand"]
    mids = shapely.line_interpolate_point(sand.geometry.values, 0.5, normalized=True)
    ti = scene.values_at("themis_ti", mids)
    model = MixtureOfExperts(n_experts=2).fit(sand["slope_deg"], sand["slip_pct"], ti=ti)
    pts = mids[:5]
    pred = scene.predict_slip_at(model, pts, heading_deg=sand["heading_deg"].to_numpy()[:5])
    assert len(pred) == 5 and np.isfinite(pred["slip_mean_pct"]).all()
    mean, std = model.predict_dist(pred["slope_deg"].to_numpy(), ti=pred["ti"].to_numpy())
    np.testing.assert_allclose(pred["slip_mean_pct"], mean, atol=1e-6)
    path = shapely.LineString(shapely.get_coordinates(pts))
    segments, summary = scene.route_risk(model, path)
    assert summary["length_m"] == pytest.approx(path.length, rel=1e-6)
    assert 0.0 <= summary["p_any_exceed"] <= 1.0 and len(segments) >= 4


# ------------------------------------------------------------------ query results keep the caller's index and types
def test_zonal_stats_keep_the_index_so_a_join_on_a_filtered_frame_matches(scene_dir):
    scene = Scene.open(scene_dir)
    fp = scene["footprints"].data.set_index(pd.Index([101, 205, 307], name="fid"))
    keep = fp[fp["terrain_class"] == 1]  # rows 101 and 307
    stats = scene.zonal_stats("classes", keep, stats=("min", "count"))
    assert stats.index.tolist() == [101, 307] and stats.index.name == "fid"
    joined = fp.join(stats)
    assert joined["min"].notna().tolist() == [True, False, True]
    assert joined.loc[[101, 307], "min"].tolist() == [1.0, 1.0]
    assert stats.dtypes.map(lambda d: d.kind).tolist() == ["f", "f"]
    # a plain list of polygons has no index: positions
    assert scene.zonal_stats("classes", list(keep.geometry)).index.tolist() == [0, 1]
    # the vector layers' zonal count keeps it too
    assert scene["drives"].zonal(keep.geometry.buffer(20.0)).index.tolist() == [101, 307]


def test_nearest_keeps_the_source_index_and_numeric_dtypes(scene_dir):
    scene = Scene.open(scene_dir)
    drives = scene["drives"].data.set_index(pd.Index(["d1", "d2", "d3"]))
    near = scene.nearest(drives.iloc[[2, 0]], "footprints", same="terrain_class", target_columns=["ti", "sol"])
    assert isinstance(near, gpd.GeoDataFrame) and near.index.tolist() == ["d3", "d1"]
    assert near["nearest_footprint_id"].tolist() == [11, 10]
    assert near["nearest_footprint_id"].dtype == "Int64" and near["nearest_sol"].dtype == "Int64"
    assert near["nearest_ti"].dtype.kind == "f" and near["nearest_distance_m"].dtype.kind == "f"
    assert drives.join(near[["nearest_ti"]])["nearest_ti"].tolist()[::2] == [80.0, 400.0]
    capped = scene.nearest(drives, "footprints", same="terrain_class", max_distance=10.0)
    # unmatched rows: missing in an integer column (not None in an object column)
    assert capped["nearest_footprint_id"].dtype == "Int64"
    assert capped["nearest_footprint_id"].isna().tolist() == [False, True, True]
    none = scene.nearest(drives.assign(terrain_class=9), "footprints", same="terrain_class")
    assert none["nearest_footprint_id"].dtype == "Int64" and none["nearest_distance_m"].isna().all()
    assert pd.api.types.is_numeric_dtype(none["nearest_footprint_id"])


def test_predicted_slip_is_a_geodataframe_of_points_in_the_scene_crs():
    from conftest import REPO

    from gisslip.crs import DEFAULT_PROJECTED
    from gisslip.slip import MixtureOfExperts

    scene = Scene.open(REPO / "sample_data")
    drives = scene["drives"].data
    sand = drives[drives["kind"] == "sand"]
    mids = gpd.GeoSeries(shapely.line_interpolate_point(sand.geometry.values, 0.5, normalized=True),
                         index=sand.index, crs=scene.crs)
    model = MixtureOfExperts(n_experts=1, degree=3).fit(sand["slope_deg"], sand["slip_pct"])
    pts = mids.iloc[[4, 1, 3]]
    pred = scene.predict_slip_at(model, pts.to_crs(DEFAULT_PROJECTED), heading_deg=90.0)
    assert isinstance(pred, gpd.GeoDataFrame) and same_crs(pred.crs, scene.crs)
    assert pred.index.tolist() == pts.index.tolist()
    np.testing.assert_allclose(shapely.get_coordinates(pred.geometry.values), shapely.get_coordinates(pts.values),
                               atol=1e-6)
    np.testing.assert_allclose(pred["x"], shapely.get_x(pts.values), atol=1e-6)
    assert pred["slip_mean_pct"].dtype.kind == "f" and np.isfinite(pred["slip_mean_pct"]).all()
    bare = scene.predict_slip_at(model, shapely.get_coordinates(pts.values), heading_deg=90.0)
    assert bare.index.tolist() == [0, 1, 2]
    np.testing.assert_allclose(bare["slip_mean_pct"], pred["slip_mean_pct"], atol=1e-9)
