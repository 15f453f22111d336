import json

import geopandas as gpd
import numpy as np
import pandas as pd
import pytest
import shapely
from rasterio.transform import from_origin

import gisslip
from gisslip.crs import GEOGRAPHIC, same_crs
from gisslip.errors import CRSError, InputError, PluginError, SchemaError
from gisslip.layer import ENTRY_POINT_GROUP, LayerKind, get_plugin, open_layer, plugins
from gisslip.raster_io import write_raster
from gisslip.testing import SCENE_CRS, plane_dtm

BUILTIN = {"hirise_dtm", "hirise_ortho", "themis_ti", "terrain_classes", "slip_risk", "traverse", "poses", "drives",
           "gts_footprints", "gts_series"}


def test_builtin_plugins_are_discovered_through_entry_points():
    from importlib.metadata import entry_points

    names = {ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)}
    assert BUILTIN <= names
    assert BUILTIN <= set(plugins())
    for name in BUILTIN:
        cls = get_plugin(name)
        assert cls.plugin == name and cls.default_style.label and isinstance(cls.kind, LayerKind)


def test_unknown_plugin_names_the_known_ones():
    with pytest.raises(PluginError, match="unknown layer plugin 'lidar'.*hirise_dtm"):
        get_plugin("lidar")


def test_missing_file_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="nope.tif: file not found"):
        gisslip.open_layer(tmp_path / "nope.tif", plugin="hirise_dtm")


def test_real_traverse_lengths_match_the_files_own_total_on_the_mars_sphere(traverse_file):
    layer = gisslip.open_layer(traverse_file)
    assert layer.plugin == "traverse"
    assert same_crs(layer.crs, GEOGRAPHIC)
    assert len(layer.data) == 1273
    total = layer.data["length_m"].sum()
    assert total == pytest.approx(36_835.0, rel=0.005)
    assert total == pytest.approx(layer.data["Length"].sum(), rel=0.005)
    # per drive, too: all but a handful (odometry that is not the polyline) within 1%
    close = np.isclose(layer.data["length_m"], layer.data["Length"], rtol=0.01, atol=0.5)
    assert close.mean() > 0.995


def test_geojson_with_an_explicit_earth_crs_is_refused(tmp_path):
    doc = {"type": "FeatureCollection", "crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::4326"}},
           "features": [{"type": "Feature", "properties": {},
                         "geometry": {"type": "LineString", "coordinates": [[0, 0], [1, 1]]}}]}
    path = tmp_path / "earth_traverse.geojson"
    path.write_text(json.dumps(doc))
    with pytest.raises(CRSError, match="earth_traverse.geojson.*not Mars"):
        open_layer(path, plugin="traverse")


def test_dtm_samples_and_zonal_stats_match_the_plane(tmp_path):
    dtm = open_layer(plane_dtm(tmp_path / "dtm.tif", size=200, res=1.0, dzdx=0.1, dzdy=-0.05))
    assert dtm.plugin == "hirise_dtm" and dtm.units == "m"
    pts = np.array([[0.5, 0.5], [10.5, -20.5], [500.0, 0.0]])
    z = dtm.sample(pts)
    np.testing.assert_allclose(z[:2], -4500.0 + 0.1 * pts[:2, 0] - 0.05 * pts[:2, 1], atol=1e-3)
    assert np.isnan(z[2])
    squares = [shapely.box(0, 0, 10, 10), shapely.box(-30, -30, -10, -20), shapely.box(5, 5, 15, 15)]  # overlapping
    stats = dtm.zonal(squares)
    assert stats["count"].tolist() == [100, 200, 100]
    expected = [-4500 + 0.1 * 5 - 0.05 * 5, -4500 + 0.1 * -20 - 0.05 * -25, -4500 + 0.1 * 10 - 0.05 * 10]
    np.testing.assert_allclose(stats["mean"], expected, atol=1e-3)


def test_dtm_values_outside_the_mars_range_are_refused(tmp_path):
    path = write_raster(tmp_path / "dtm.tif", np.full((20, 20), -32768.0 * 1000, np.float32),
                        transform=from_origin(0, 20, 1, 1), crs=SCENE_CRS)
    with pytest.raises(InputError, match="outside the valid range"):
        open_layer(path, plugin="hirise_dtm")


def test_raster_in_an_earth_crs_is_refused(tmp_path):
    path = write_raster(tmp_path / "ti.tif", np.full((20, 20), 300.0, np.float32), transform=from_origin(0, 20, 1, 1),
                        crs=SCENE_CRS)
    import rasterio

    with rasterio.open(path, "r+") as ds:
        ds.crs = "EPSG:32633"
    with pytest.raises(CRSError, match="not Mars"):
        open_layer(path, plugin="themis_ti")


def test_msl_waypoint_table_becomes_poses(tmp_path):
    table = pd.DataFrame({"RMC": ["1_0", "1_2"], "site": [1, 1], "drive": [0, 2], "sol": [10, 10],
                          "easting": [8152630.0, 8152640.0], "northing": [-272000.0, -272010.0],
                          "elev_geoid": [-4500.0, -4501.0], "lon": [137.5398, 137.53997], "lat": [-4.5888, -4.58897],
                          "roll": [1.0, 2.0], "pitch": [-1.0, 0.5], "yaw": [120.0, 130.0], "tilt": [1.4, 2.1]})
    path = tmp_path / "waypoints.csv"
    table.to_csv(path, index=False)
    before = path.read_bytes()
    poses = open_layer(path)
    assert poses.plugin == "poses"
    assert poses.data[["x", "y", "z", "yaw_deg", "pitch_deg", "roll_deg"]].to_numpy().tolist()[1] == [
        8152640.0, -272010.0, -4501.0, 130.0, 0.5, 2.0]
    assert same_crs(poses.crs, "IAU_2015:49910")
    assert path.read_bytes() == before  # inputs are never modified
    fp = gisslip.gts_footprints(poses.data)
    assert (fp["rmc"] == ["1_0", "1_2"]).all()


def test_pose_table_with_nan_yaw_names_row_and_column(tmp_path):
    path = tmp_path / "poses.csv"
    pd.DataFrame({"easting": [0.0, 1.0], "northing": [0.0, 1.0], "elev_geoid": [0.0, 0.0], "yaw": [1.0, np.nan],
                  "pitch": [0.0, 0.0], "roll": [0.0, 0.0]}).to_csv(path, index=False)
    with pytest.raises(InputError, match=r"poses.csv: field 'yaw_deg': expected finite values, found nan in row 1"):
        open_layer(path, plugin="poses")


def test_drives_csv_missing_a_column_is_a_schema_error(tmp_path):
    path = tmp_path / "drives.csv"
    pd.DataFrame({"drive_id": [1], "site": ["a"], "sol": [1], "slope_deg": [2.0], "length_m": [1.0],
                  "heading_deg": [0.0], "x_start": [0.0], "y_start": [0.0], "x_end": [1.0],
                  "y_end": [0.0]}).to_csv(path, index=False)
    with pytest.raises(SchemaError, match="field 'slip_pct': missing column"):
        open_layer(path, plugin="drives")


def test_drives_with_slip_out_of_range_are_refused(tmp_path):
    path = tmp_path / "drives.gpkg"
    gpd.GeoDataFrame({"drive_id": [1], "site": ["a"], "sol": [1], "slope_deg": [2.0], "slip_pct": [130.0],
                      "length_m": [1.0], "heading_deg": [0.0]},
                     geometry=[shapely.LineString([(0, 0), (1, 0)])], crs=SCENE_CRS).to_file(path)
    with pytest.raises(InputError, match=r"slip_pct.*\[-100, 100\] %, found 130"):
        open_layer(path, plugin="drives")


def test_style_colorize_maps_range_and_categories():
    ti = get_plugin("themis_ti").default_style
    rgba = ti.colorize([15.0, 800.0, np.nan])
    assert rgba.shape == (3, 4) and rgba[2, 3] == 0 and rgba[0, 3] == 255
    assert not np.array_equal(rgba[0], rgba[1])
    classes = get_plugin("terrain_classes").default_style
    sand = classes.colorize([1])[0]
    assert tuple(sand[:3]) == (0xE8, 0xC1, 0x5A)


def test_the_layer_protocol_imports_neither_rasterio_nor_geopandas():
    import subprocess
    import sys

    code = ("import sys, gisslip.layer as L\n"
            "heavy = sorted(m for m in ('rasterio', 'geopandas', 'pyogrio', 'gisslip.scene', 'gisslip.layer_raster')"
            " if m in sys.modules)\n"
            "print(','.join(heavy) or 'none')\n"
            "from gisslip.layer_raster import RasterLayer\n"
            "print(RasterLayer.__module__, 'rasterio' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    first, second = proc.stdout.split("\n")[:2]
    assert first == "none"
    assert second == "gisslip.layer_raster True"


@pytest.mark.parametrize(("name", "home"), [("RasterLayer", "gisslip.layer_raster"),
                                            ("VectorLayer", "gisslip.layer_vector"),
                                            ("check_finite", "gisslip.table_checks")])
def test_the_concrete_kinds_are_named_where_they_live(name, home):
    """gisslip.layer no longer re-exports them (that made an import cycle): a lookup says where they are."""
    import importlib

    import gisslip.layer as layer_module

    with pytest.raises(AttributeError, match=f"no attribute '{name}': import it from {home}"):
        getattr(layer_module, name)
    assert getattr(importlib.import_module(home), name).__module__ == home


def test_unknown_names_of_the_layer_module_are_attribute_errors():
    import gisslip.layer as layer_module

    with pytest.raises(AttributeError, match="no attribute 'Rasterlayer'"):
        layer_module.Rasterlayer  # noqa: B018 - the lookup is the test
    assert {"Layer", "LayerKind", "Style", "open_layer"} <= set(dir(layer_module))
    assert "RasterLayer" not in dir(layer_module)
