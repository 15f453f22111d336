"""CRS at every entry point: geometries in any Mars CRS give the same answers as the same
geometries in the scene CRS (to 1e-6), bare geometries are the scene's CRS, Earth CRSs are refused.
"""

from __future__ import annotations

import math
import warnings

import geopandas as gpd
import numpy as np
import pandas as pd
import pytest
import shapely
from conftest import REPO

from gisslip import route as groute
from gisslip.cli import main
from gisslip.crs import DEFAULT_PROJECTED, GEOGRAPHIC, is_mars, local_equirectangular, reproject_headings, same_crs
from gisslip.errors import CRSError
from gisslip.footprint import gts_footprints
from gisslip.riskmap import predict_at
from gisslip.scene import Scene
from gisslip.slip import MixtureOfExperts

SAMPLE = REPO / "sample_data"
MARS_CRSS = {"lonlat": GEOGRAPHIC, "iau49910": DEFAULT_PROJECTED,
             "other_local": local_equirectangular(137.3, -4.5)}


@pytest.fixture(scope="module")
def scene() -> Scene:
    return Scene.open(SAMPLE)


@pytest.fixture(scope="module")
def model(scene) -> MixtureOfExperts:
    drives = scene["drives"].data
    sand = drives[drives["kind"] == "sand"]
    mids = shapely.line_interpolate_point(sand.geometry.values, 0.5, normalized=True)
    return MixtureOfExperts(n_experts=2, degree=3).fit(sand["slope_deg"], sand["slip_pct"],
                                                       ti=scene.values_at("themis_ti", mids))


@pytest.fixture(scope="module")
def points(scene) -> gpd.GeoSeries:
    """Points on the traverse (inside the DTM), in the scene CRS."""
    xy = scene["poses"].data[["x", "y"]].to_numpy()[:12]
    return gpd.GeoSeries(shapely.points(xy), crs=scene.crs)


def _frame(result) -> pd.DataFrame:
    if isinstance(result, tuple):  # route_risk: (segments, summary)
        result = result[0]
    if isinstance(result, np.ndarray):
        return pd.DataFrame({"v": result})
    if hasattr(result, "geometry"):
        result = pd.DataFrame(result.drop(columns="geometry"))
    return result.select_dtypes("number").reset_index(drop=True)


QUERIES = {
    "values_at": lambda s, m, g: s.values_at("dtm", g),
    "zonal_stats": lambda s, m, g: s.zonal_stats("dtm", _buffered(g, s.crs)),
    "predict_slip_at": lambda s, m, g: s.predict_slip_at(m, g, heading_deg=90.0),
    "riskmap.predict_at": lambda s, m, g: predict_at(m, s["dtm"], s["themis_ti"], g, "worst"),
    "route_risk": lambda s, m, g: s.route_risk(m, _line(g)),
    "route.gts_lookahead": lambda s, m, g: pd.DataFrame([groute.gts_lookahead(_line(g), s["dtm"]).summary]),
    "route.least_risk_path": lambda s, m, g: pd.DataFrame(shapely.get_coordinates(groute.least_risk_path(
        m, s["dtm"], s["themis_ti"], g.iloc[[0]], g.iloc[[1]], spacing_m=5.0).path)),
    "footprints_near": lambda s, m, g: pd.DataFrame({"id": np.sort(s.footprints_near(g.iloc[[3]], 40.0)
                                                                   ["footprint_id"].to_numpy())}),
    "drives_inside": lambda s, m, g: pd.DataFrame({"id": np.sort(s.drives_inside(_hull(g))["drive_id"].to_numpy())}),
    "nearest": lambda s, m, g: s.nearest(gpd.GeoDataFrame(geometry=g), "gts_footprints")[["nearest_distance_m"]],
}


def _buffered(g: gpd.GeoSeries, scene_crs) -> gpd.GeoSeries:
    """15 m polygons around the points, built in the scene CRS and handed over in the points' CRS."""
    if g.crs is None or not is_mars(g.crs) or same_crs(g.crs, scene_crs):
        return g.buffer(15.0)
    return g.to_crs(scene_crs).buffer(15.0).to_crs(g.crs)


def _line(g: gpd.GeoSeries) -> gpd.GeoSeries:
    return gpd.GeoSeries([shapely.LineString(shapely.get_coordinates(g.values[:4]))], crs=g.crs)


def _hull(g: gpd.GeoSeries) -> gpd.GeoSeries:
    return gpd.GeoSeries([shapely.convex_hull(shapely.multipoints(shapely.get_coordinates(g.values)))], crs=g.crs)


def _in(points: gpd.GeoSeries, crs) -> gpd.GeoSeries:
    return points.to_crs(crs)


@pytest.mark.parametrize("query", list(QUERIES))
def test_geometries_in_any_mars_crs_give_the_scene_crs_answer(query, scene, model, points):
    run = QUERIES[query]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        expected = _frame(run(scene, model, points))
        bare = _frame(run(scene, model, gpd.GeoSeries(np.asarray(points.values))))  # no CRS: the scene's
        assert len(expected) and np.isfinite(expected.to_numpy(float)).any()
        pd.testing.assert_frame_equal(bare, expected)
        for name, crs in MARS_CRSS.items():
            got = _frame(run(scene, model, _in(points, crs)))
            pd.testing.assert_frame_equal(got, expected, check_exact=False, atol=1e-6, rtol=1e-9,
                                          check_dtype=False, obj=f"{query} in {name}")


@pytest.mark.parametrize("query", list(QUERIES))
@pytest.mark.parametrize("earth", ["EPSG:4326", "EPSG:32633"])
def test_geometries_in_an_earth_crs_are_refused(query, earth, scene, model, points):
    earthly = gpd.GeoSeries(np.asarray(points.values), crs=earth)  # the same numbers, declared Earth
    with pytest.raises(CRSError, match="not Mars"):
        QUERIES[query](scene, model, earthly)


def test_bare_geometries_and_arrays_are_in_the_scene_crs(scene, points):
    xy = shapely.get_coordinates(points.values)
    np.testing.assert_array_equal(scene.values_at("dtm", xy), scene.values_at("dtm", list(points.values)))
    np.testing.assert_array_equal(scene.values_at("dtm", xy), scene.values_at("dtm", points))


def test_headings_follow_the_ground_direction_between_equirectangular_grids():
    # x = R lon cos(lat_ts), y = R lat: a grid heading h in one grid is atan(tan h cos(ts2) / cos(ts1)) in another
    src, dst = local_equirectangular(137.4, 0.0), local_equirectangular(137.4, -60.0)
    _, _, h = reproject_headings([0.0] * 5, [0.0] * 5, [0.0, 45.0, 90.0, 180.0, 300.0], src, dst)
    expected = np.degrees(np.arctan2(np.sin(np.radians([0, 45, 90, 180, 300])) * 0.5,
                                     np.cos(np.radians([0, 45, 90, 180, 300])))) % 360
    np.testing.assert_allclose(h, expected, atol=1e-6)
    assert h[1] == pytest.approx(math.degrees(math.atan(0.5)), abs=1e-6)


def test_footprints_on_a_dtm_in_another_crs_are_cast_in_the_dtm_crs(scene):
    poses = scene["poses"]  # reprojected into the scene (DTM) CRS by the scene
    from gisslip.layer import get_plugin

    raw = get_plugin("poses").open(SAMPLE / "poses.csv", crs="IAU_2015:49910").data.iloc[:8]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        got = gts_footprints(raw, ground=SAMPLE / "dtm.tif")
        x, y, yaw = reproject_headings(raw["x"], raw["y"], raw["yaw_deg"], raw.crs, scene.crs)
        local = raw.assign(x=x, y=y, yaw_deg=yaw).set_geometry(shapely.points(x, y)).set_crs(scene.crs,
                                                                                             allow_override=True)
        expected = gts_footprints(local, ground=SAMPLE / "dtm.tif")
    assert same_crs(got.crs, scene.crs) and len(poses.data) >= 8
    np.testing.assert_allclose(got["area_m2"], expected["area_m2"], rtol=1e-9)
    np.testing.assert_allclose(got["x"], x, atol=1e-9)
    assert shapely.equals_exact(got.geometry.values, expected.geometry.values, tolerance=1e-6).all()


def test_cli_footprints_on_the_sample_dtm_runs_in_the_dtm_crs(tmp_path, capsys):
    assert main(["footprints", str(SAMPLE / "poses.csv"), "--dtm", str(SAMPLE / "dtm.tif"), "-o",
                 str(tmp_path / "fp.gpkg")]) == 0
    fp = gpd.read_file(tmp_path / "fp.gpkg")
    assert len(fp) == len(pd.read_csv(SAMPLE / "poses.csv"))
    assert same_crs(fp.crs, Scene.open(SAMPLE).crs) and (fp["area_m2"] > 0).all()


def test_cli_route_takes_a_lonlat_path(scene, model, points, tmp_path, capsys):
    model.save(tmp_path / "model.json")
    line = _line(points)
    line.to_crs(GEOGRAPHIC).to_frame("geometry").to_file(tmp_path / "path_lonlat.geojson", driver="GeoJSON")
    xy = shapely.get_coordinates(line.values)
    pd.DataFrame({"x": xy[:, 0], "y": xy[:, 1]}).to_csv(tmp_path / "path.csv", index=False)
    common = ["route", "--model", str(tmp_path / "model.json"), "--dtm", str(SAMPLE / "dtm.tif"),
              "--ti", str(SAMPLE / "themis_ti.tif")]
    assert main(common + ["--path", str(tmp_path / "path_lonlat.geojson"), "-o", str(tmp_path / "a.gpkg")]) == 0
    assert main(common + ["--path", str(tmp_path / "path.csv"), "-o", str(tmp_path / "b.gpkg")]) == 0
    a, b = gpd.read_file(tmp_path / "a.gpkg"), gpd.read_file(tmp_path / "b.gpkg")
    pd.testing.assert_frame_equal(_frame(a), _frame(b), check_exact=False, atol=1e-6)
