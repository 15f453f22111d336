"""Published localizations read as poses: PLACES ``localized_interp.csv`` and MMGIS waypoint GeoJSON
give the sample's poses (sample_data/poses.csv, the real traverse), and `gisslip init --poses` takes both."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pandas as pd
import pytest
from conftest import REPO
from localization_files import HEADER, R_MARS, places_table, write_mmgis, write_places

from gisslip.cli import main
from gisslip.errors import CRSError, InputError, SchemaError
from gisslip.layer import get_plugin

SAMPLE = REPO / "sample_data"


@pytest.fixture(scope="module")
def waypoints() -> pd.DataFrame:
    return pd.read_csv(SAMPLE / "poses.csv")


@pytest.fixture(scope="module")
def reference():
    return get_plugin("poses").open(SAMPLE / "poses.csv").data


def _poses(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return get_plugin("poses").open(path, **kw).data


def _assert_same_poses(got, ref):
    assert len(got) == len(ref)
    assert got.crs.equals(ref.crs)
    for col in ("x", "y", "z"):
        assert np.abs(got[col].to_numpy() - ref[col].to_numpy()).max() < 0.01, col  # within a centimetre
    for col in ("yaw_deg", "pitch_deg", "roll_deg"):
        np.testing.assert_allclose(got[col].to_numpy(), ref[col].to_numpy(), atol=1e-9, err_msg=col)
    assert got["sol"].tolist() == ref["sol"].tolist()
    assert got["site"].tolist() == ref["site"].tolist() and got["drive"].tolist() == ref["drive"].tolist()


def test_the_places_header_is_the_published_one():
    columns = HEADER.read_text().strip().split(",")
    from gisslip.layers.localizations import PLACES_COLUMNS

    assert tuple(columns) == PLACES_COLUMNS and len(columns) == 26


def test_a_places_table_gives_the_sample_poses(tmp_path, waypoints, reference):
    path = write_places(waypoints, tmp_path / "localized_interp.csv")
    table = pd.read_csv(path)
    assert (table["frame"] == "SITE").sum() == waypoints["site"].nunique() > 1  # SITE rows are in the file
    got = _poses(path)
    _assert_same_poses(got, reference)
    assert (got["frame"] == "ROVER").all() and "landing_x" in got.columns  # the ROVER rows, their columns kept


def test_mmgis_waypoint_geojson_gives_the_sample_poses(tmp_path, waypoints, reference):
    path = write_mmgis(waypoints, tmp_path / "MSL_waypoints.json")
    assert "crs" not in json.loads(path.read_text())  # as published: lon/lat, no crs member
    got = _poses(path)
    _assert_same_poses(got, reference)
    # the published easting/northing stay as properties, and agree with the geometry
    assert np.abs(got["easting"] - got["x"]).max() < 0.01 and np.abs(got["northing"] - got["y"]).max() < 0.01


def test_places_attitude_is_gisslip_yaw_pitch_roll(tmp_path, waypoints):
    """The quaternion columns (scalar first) and yaw, pitch, roll are one rotation, rover frame to
    north-east-down, which is gisslip.pose's: the headings mean the same in both."""
    from scipy.spatial.transform import Rotation

    from gisslip.pose import body_to_map

    table = pd.read_csv(write_places(waypoints, tmp_path / "localized_interp.csv"))
    rover = table[table["frame"] == "ROVER"]
    ned = Rotation.from_quat(rover[["quat_v1", "quat_v2", "quat_v3", "quat_s"]].to_numpy()).as_matrix()
    ned_to_enu = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    got = _poses(tmp_path / "localized_interp.csv")
    np.testing.assert_allclose(body_to_map(got["yaw_deg"], got["pitch_deg"], got["roll_deg"]), ned_to_enu @ ned,
                               atol=1e-6)


def test_the_same_poses_from_places_and_mmgis(tmp_path, waypoints):
    a = _poses(write_places(waypoints, tmp_path / "localized_interp.csv"))
    b = _poses(write_mmgis(waypoints, tmp_path / "MSL_waypoints.json"))
    _assert_same_poses(a, b)


def test_a_waypoint_geojson_in_another_mars_crs_is_put_into_the_poses_crs(tmp_path, waypoints):
    """``--poses-crs`` (the manifest's crs) names the CRS the lon/lat waypoints are put into."""
    from gisslip.crs import from_lonlat

    crs = "+proj=eqc +lat_ts=0 +lon_0=137.4 +R=3396190 +units=m +no_defs +type=crs"
    got = _poses(write_mmgis(waypoints, tmp_path / "MSL_waypoints.json"), crs=crs)
    x, y = from_lonlat(waypoints["lon"], waypoints["lat"], crs)
    assert np.abs(got["x"].to_numpy() - x).max() < 1e-6 and np.abs(got["y"].to_numpy() - y).max() < 1e-6
    assert abs(got["x"]).max() < 20_000  # metres from 137.4 E, not from the prime meridian


@pytest.mark.parametrize("name", ["localized_interp.csv", "MSL_waypoints.json"])
def test_init_takes_places_and_mmgis_poses(tmp_path, waypoints, reference, name, capsys):
    from gisslip.scene import Scene

    build = write_places if name.endswith(".csv") else write_mmgis
    path = build(waypoints, tmp_path / name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main(["init", str(tmp_path / "scene"), "--dtm", str(SAMPLE / "dtm.tif"), "--poses", str(path)])
        assert code == 0, capsys.readouterr().err
        scene = Scene.open(tmp_path / "scene")
        poses = scene.layers["poses"].to_crs(reference.crs).data
    assert scene.layers["poses"].plugin == "poses"
    _assert_same_poses(poses, reference)


def test_the_poses_plugin_recognises_the_published_names():
    from pathlib import Path

    from gisslip.layers.tables import Poses

    assert all(Poses.sniff(Path(n)) for n in ("localized_interp.csv", "best_interp.csv", "MSL_waypoints.json",
                                             "localized_pos.csv"))


# --------------------------------------------------------------------------- bad files
def _places(waypoints, tmp_path, edit) -> str:
    table = places_table(waypoints)
    table = edit(table)
    path = tmp_path / "localized_interp.csv"
    table.to_csv(path, index=False, float_format="%.8f")
    return str(path)


def test_places_without_easting_names_the_file_and_column(tmp_path, waypoints):
    path = _places(waypoints, tmp_path, lambda t: t.drop(columns=["easting"]))
    with pytest.raises(SchemaError, match=r"localized_interp.csv: field 'x': missing column; a pose CSV needs "
                                          r"easting/northing"):
        _poses(path)


def test_places_yaw_of_text_names_the_file_column_and_row(tmp_path, waypoints):
    def edit(t):
        t = t.astype({"yaw": object})
        t.loc[3, "yaw"] = "north"
        return t
    with pytest.raises(SchemaError, match=r"localized_interp.csv: field 'yaw': expected numbers, found 'north' "
                                          r"in row 3 "):  # the file's row and column (a SITE row is row 0)
        _poses(_places(waypoints, tmp_path, edit))


def test_places_rover_row_without_elevation_names_the_file_row(tmp_path, waypoints):
    def edit(t):
        t.loc[4, "elevation"] = np.nan
        return t
    with pytest.raises(InputError, match=r"localized_interp.csv: field 'elevation': expected a finite number in each "
                                         r"ROVER row, found 'nan' in row 4"):
        _poses(_places(waypoints, tmp_path, edit))


def test_places_without_rover_rows_says_so(tmp_path, waypoints):
    path = _places(waypoints, tmp_path, lambda t: t[t["frame"] == "SITE"])
    with pytest.raises(InputError, match=r"localized_interp.csv: field 'frame': no ROVER rows"):
        _poses(path)


def test_places_of_an_unknown_frame_names_it(tmp_path, waypoints):
    path = _places(waypoints, tmp_path, lambda t: t.assign(frame=np.where(t.index == 5, "LOCAL", t["frame"])))
    with pytest.raises(InputError, match=r"field 'frame': expected ROVER or SITE, found 'LOCAL' in row 5"):
        _poses(path)


def test_places_with_earth_coordinates_is_refused(tmp_path, waypoints):
    """UTM metres beside Earth degrees (a table of Earth) do not agree on the Mars sphere."""
    def earth(t):
        t = t.copy()
        t["longitude"], t["planetocentric_latitude"] = -118.17, 34.2  # JPL
        t["easting"], t["northing"] = 392_000.0 + t.index, 3_785_000.0
        return t
    with pytest.raises(InputError, match=r"localized_interp.csv: field 'easting': expected easting/northing in "
                                         r"Mars .* apart in row 0 .* of Mars"):
        _poses(_places(waypoints, tmp_path, earth))


def test_places_of_another_map_frame_is_refused(tmp_path, waypoints):
    """Mars 2020's PLACES easting uses a standard parallel of 18.4663 deg: not IAU_2015:49910."""
    def m2020(t):
        return t.assign(easting=t["easting"] * np.cos(np.radians(18.4663)))
    with pytest.raises(InputError, match=r"field 'easting'.*apart in row 0"):
        _poses(_places(waypoints, tmp_path, m2020))


def test_mmgis_geojson_in_an_earth_crs_is_refused(tmp_path, waypoints):
    path = write_mmgis(waypoints, tmp_path / "MSL_waypoints.json")
    doc = json.loads(path.read_text())
    doc["crs"] = {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::4326"}}
    path.write_text(json.dumps(doc))
    with pytest.raises(CRSError, match=r"MSL_waypoints.json: .*not Mars"):
        _poses(path)


def test_mmgis_geojson_of_metres_without_crs_is_refused(tmp_path, waypoints):
    path = write_mmgis(waypoints, tmp_path / "MSL_waypoints.json")
    doc = json.loads(path.read_text())
    for f in doc["features"]:
        f["geometry"]["coordinates"] = [f["properties"]["easting"], f["properties"]["northing"]]
    path.write_text(json.dumps(doc))
    with pytest.raises(CRSError, match=r"MSL_waypoints.json: field 'geometry': coordinates .* cannot be lon/lat"):
        _poses(path)


def test_mmgis_geojson_without_yaw_names_the_column(tmp_path, waypoints):
    path = write_mmgis(waypoints.drop(columns=["yaw"]), tmp_path / "MSL_waypoints.json")
    with pytest.raises(SchemaError, match=r"MSL_waypoints.json: field 'yaw_deg': missing column"):
        _poses(path)


def test_the_lonlat_check_uses_the_mars_sphere(waypoints):
    """The sample's own lon/lat and easting agree to millimetres on R = 3,396,190 m (the check's premise)."""
    e = np.radians(waypoints["lon"].to_numpy()) * R_MARS
    assert np.abs(e - waypoints["easting"].to_numpy()).max() < 0.01


def test_two_columns_differing_only_in_case_are_refused(tmp_path, waypoints):
    """A waypoint whose property is 'Yaw' beside the others' 'yaw' (found by the fuzzer) makes two columns."""
    path = write_mmgis(waypoints.iloc[:5], tmp_path / "MSL_waypoints.json")
    doc = json.loads(path.read_text())
    doc["features"][0]["properties"]["Yaw"] = doc["features"][0]["properties"].pop("yaw")
    path.write_text(json.dumps(doc))
    with pytest.raises(SchemaError, match=r"MSL_waypoints.json: field 'yaw': two columns "
                                          r"('yaw' and 'Yaw'|'Yaw' and 'yaw') differ only in case"):
        _poses(path)
