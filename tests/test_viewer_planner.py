"""The viewer's planner tools without a browser: measure and profile, paths in and out,
least-risk paths and the sol range (a real viser server, GUI driven through its handles)."""

from __future__ import annotations

import json

import geopandas as gpd
import numpy as np
import pyogrio
import pytest
import shapely

from gisslip.crs import geodesic_length_m, to_lonlat
from gisslip.scene import Scene
from gisslip.testing import SCENE_CRS
from gisslip.thermal.orbit import ls_from_msl_sol
from gisslip.viewer import Viewer
from gisslip.viewer._synthetic import fit_model, hill_z, make_scene
from gisslip.viewer.paths import path_file_bytes, read_path_bytes

pytestmark = pytest.mark.xdist_group("viewer")


@pytest.fixture(scope="module")
def viewer(tmp_path_factory):
    # without the class raster every cell is sand, which the model predicts (the hill included)
    full = Scene.open(make_scene(tmp_path_factory.mktemp("planner_scene"), size=160, res=2.5))
    scene = Scene.from_layers({k: v for k, v in full.layers.items() if k != "classes"}, full.crs, name="sand")
    v = Viewer(scene, model=fit_model(), per_browser=False).start()  # one GUI, driven by the tests
    yield v
    v.stop()


class _Client:
    """Collects what the viewer sends with ``send_file_download`` (the real call's signature)."""

    def __init__(self):
        self.files = []

    def send_file_download(self, filename, content, chunk_size=1024 * 1024, save_immediately=False):
        self.files.append((filename, content))


# --- measure ----------------------------------------------------------------------------
def test_measure_gives_the_mars_sphere_length_and_a_profile_at_dtm_resolution(viewer):
    viewer.gui.click_mode.value = "Measure"
    try:
        a, b = (-120.0, -40.0), (110.0, 50.0)
        viewer.handle_click(*a)
        assert viewer.last_measure is None and "1 point" in viewer.gui.measure.content
        m = viewer.handle_click(*b)
    finally:
        viewer.gui.click_mode.value = "Query"
    lon, lat = to_lonlat(np.array([a[0], b[0]]), np.array([a[1], b[1]]), SCENE_CRS)
    sphere = geodesic_length_m(np.linspace(lon[0], lon[1], 200), np.linspace(lat[0], lat[1], 200))
    assert m["lengths"]["sphere_m"] == pytest.approx(sphere, rel=1e-4)
    assert m["lengths"]["projected_m"] == pytest.approx(np.hypot(230.0, 90.0), rel=1e-9)
    assert m["lengths"]["surface_m"] > m["lengths"]["sphere_m"]
    p = m["profile"]
    step = np.diff(p.distance_m)
    assert step.max() <= 2.5 + 1e-9 and p.distance_m.size >= 247 / 2.5  # one sample per DTM cell
    t = p.distance_m / p.distance_m[-1]
    x, y = a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])
    inner = (np.abs(x) < 190) & (np.abs(y) < 190)
    assert np.abs(p.elevation_m - hill_z(x, y))[inner].max() < 0.15  # bilinear on a smooth surface
    # slope along the line: the analytic directional derivative of the surface at mid-samples
    u = np.array([b[0] - a[0], b[1] - a[1]]) / np.hypot(b[0] - a[0], b[1] - a[1])
    xm, ym = (x[1:] + x[:-1]) / 2, (y[1:] + y[:-1]) / 2
    h = 1e-3
    dzds = (hill_z(xm + h * u[0], ym + h * u[1]) - hill_z(xm - h * u[0], ym - h * u[1])) / (2 * h)
    assert np.abs(p.slope_deg - np.degrees(np.arctan(dzds))).max() < 0.5
    # predicted slip per DTM-cell segment, with its band
    assert p.slip_mean_pct.size == p.distance_m.size - 1 and np.isfinite(p.slip_mean_pct).any()
    assert np.nanmin(p.slip_std_pct) > 0
    assert viewer.gui.profile.visible and viewer.gui.profile.image.shape[0] > 300
    assert f"{m['lengths']['sphere_m']:.2f} m" in viewer.gui.measure.content
    viewer.gui.clear_measure.value = True
    assert viewer.measure_points == [] and not viewer.gui.profile.visible
    assert "path:measure_line" not in viewer.nodes


# --- paths in ---------------------------------------------------------------------------
def _scene_lonlat(xy):
    lon, lat = to_lonlat(xy[:, 0], xy[:, 1], SCENE_CRS)
    return np.column_stack([lon, lat])


XY = np.array([[-100.0, -60.0], [-20.0, 10.0], [80.0, 45.0]])


def test_a_mars_lonlat_geojson_path_loads_in_the_scene_crs(viewer):
    ll = _scene_lonlat(XY)
    gj = {"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {"name": "plan"},
                                                     "geometry": {"type": "LineString", "coordinates": ll.tolist()}}]}
    assert viewer.load_path("plan.geojson", json.dumps(gj).encode())
    assert np.allclose(viewer.waypoints, XY, atol=1e-6)
    assert "Loaded `plan.geojson`: 3 waypoints" in viewer.gui.route.content and "path:line" in viewer.nodes


def test_a_geopackage_in_another_mars_crs_is_reprojected(tmp_path):
    other = "IAU_2015:49910"  # equirectangular at lon 0: far from the scene's own projection
    frame = gpd.GeoDataFrame({"id": [1]}, geometry=[shapely.LineString(XY)], crs=SCENE_CRS).to_crs(other)
    f = tmp_path / "plan.gpkg"
    pyogrio.write_dataframe(frame, f, driver="GPKG")
    assert abs(shapely.get_coordinates(frame.geometry.values[0])[0, 0] - XY[0, 0]) > 1e5
    xy = read_path_bytes("plan.gpkg", f.read_bytes(), SCENE_CRS)
    assert np.allclose(xy, XY, atol=1e-4)


def test_csv_paths_in_lonlat_or_scene_metres():
    ll = _scene_lonlat(XY)
    text = "lon,lat\n" + "\n".join(f"{a:.10f},{b:.10f}" for a, b in ll)
    assert np.allclose(read_path_bytes("p.csv", text.encode(), SCENE_CRS), XY, atol=1e-3)
    text = "x,y\n" + "\n".join(f"{a},{b}" for a, b in XY)
    assert np.allclose(read_path_bytes("p.csv", text.encode(), SCENE_CRS), XY)


def test_an_earth_crs_or_a_bad_file_is_refused_in_the_panel(viewer, tmp_path):
    viewer.waypoints[:] = [(0.0, 0.0), (10.0, 10.0)]
    utm = gpd.GeoDataFrame(geometry=[shapely.LineString([(500000, 0), (500100, 50)])], crs="EPSG:32633")
    f = tmp_path / "earth.gpkg"
    pyogrio.write_dataframe(utm, f, driver="GPKG")
    assert not viewer.load_path("earth.gpkg", f.read_bytes())
    assert "Path not loaded" in viewer.gui.route.content and "not Mars" in viewer.path_error
    assert "earth.gpkg" in viewer.path_error and "WGS 84" in viewer.path_error
    assert viewer.waypoints == [(0.0, 0.0), (10.0, 10.0)]  # the path is kept
    assert not viewer.load_path("p.csv", b"easting,northing\n1,2\n3,4\n")
    assert "expected columns lon, lat" in viewer.path_error and "p.csv" in viewer.path_error
    assert not viewer.load_path("p.kml", b"<kml/>")
    assert "unknown path format '.kml'" in viewer.path_error
    assert not viewer.load_path("p.geojson", b"{not json")
    assert "cannot read" in viewer.path_error


# --- editing and paths out ----------------------------------------------------------------
def test_waypoints_are_moved_and_deleted_by_clicks(viewer):
    viewer.clear_path()
    viewer.gui.click_mode.value = "Add waypoint"
    for p in XY:
        viewer.handle_click(*p)
    viewer.gui.click_mode.value = "Move nearest waypoint"
    viewer.handle_click(-25.0, 20.0)
    assert viewer.waypoints[1] == (-25.0, 20.0) and len(viewer.waypoints) == 3
    viewer.gui.click_mode.value = "Delete nearest waypoint"
    viewer.handle_click(75.0, 40.0)
    viewer.gui.click_mode.value = "Query"
    assert viewer.waypoints == [tuple(XY[0]), (-25.0, 20.0)]


def test_the_path_downloads_with_its_per_segment_risk(viewer, tmp_path):
    viewer.waypoints[:] = [tuple(p) for p in XY]
    client = _Client()
    name, content = viewer.download_path(client, "GeoPackage")
    assert client.files == [(name, content)] and name == "gisslip_path.gpkg"
    f = tmp_path / name
    f.write_bytes(content)
    seg = pyogrio.read_dataframe(f)
    assert {"slip_mean_pct", "slip_std_pct", "p_exceed", "time_factor", "heading_deg"} <= set(seg.columns)
    assert seg.crs.equals(SCENE_CRS) or seg.crs.to_wkt() == viewer.last_segments.crs.to_wkt()
    assert seg["length_m"].sum() == pytest.approx(viewer.last_route["length_m"], rel=1e-9)
    np.testing.assert_allclose(seg["slip_mean_pct"], viewer.last_segments["slip_mean_pct"])
    # GeoJSON: Mars lon/lat, and it loads back as the same path
    name, content = viewer.download_path(client, "GeoJSON")
    gj = json.loads(content)
    assert name == "gisslip_path.geojson" and len(gj["features"]) == len(seg)
    lon0, lat0 = gj["features"][0]["geometry"]["coordinates"][0]
    assert (lon0, lat0) == pytest.approx(tuple(_scene_lonlat(XY[:1])[0]), abs=1e-7)
    back = read_path_bytes(name, content, SCENE_CRS)
    assert np.allclose(back[[0, -1]], XY[[0, -1]], atol=1e-3)
    assert "Sent `gisslip_path.geojson`" in viewer.gui.route.content


# --- least-risk path ------------------------------------------------------------------------
def test_least_risk_path_bends_to_firm_ground_and_is_shown_beside_the_straight_one(viewer):
    # x = -60 is low TI (the model's sandy expert, ~25 % slip on the regional slope); a few tens
    # of metres east the TI passes the gate's threshold and slip drops to a few percent
    start, goal = (-60.0, -150.0), (-60.0, 150.0)
    viewer.gui.click_mode.value = "Pick start"
    viewer.handle_click(*start)
    viewer.gui.click_mode.value = "Pick goal"
    viewer.handle_click(*goal)
    viewer.gui.click_mode.value = "Query"
    viewer.gui.plan_button.value = True
    plan = viewer.last_plan
    assert plan is not None, viewer.gui.plan.content
    least, straight = plan["least"], plan["straight"]
    xy = plan["least_xy"]
    assert tuple(xy[0]) == start and tuple(xy[-1]) == goal
    assert least["length_m"] > straight["length_m"] == pytest.approx(300.0)
    assert least["effective_length_m"] < 0.98 * straight["effective_length_m"]  # less expected drive time
    assert least["max_slip_pct"] < straight["max_slip_pct"]
    assert xy[:, 0].max() > -50  # bends east, to the firmer ground
    assert "path:least" in viewer.nodes and "path:straight" in viewer.nodes
    md = viewer.gui.plan.content
    assert "| max slip (%) |" in md and f"{least['max_slip_pct']:.1f}" in md and f"{straight['max_slip_pct']:.1f}" in md
    viewer.gui.use_plan.value = True
    assert np.allclose(viewer.waypoints, xy)


# --- time -----------------------------------------------------------------------------------
def test_sol_range_filters_every_layer_with_a_sol_column(viewer):
    drives = viewer.vectors["drives"].data
    n_all = len(viewer.nodes["drives:points"].points)
    viewer.gui.sol_from.value = 103
    viewer.gui.sol.value = 105
    try:
        inside = int(((drives["sol"] >= 103) & (drives["sol"] <= 105)).sum())
        assert len(viewer.nodes["drives:points"].points) == inside < n_all
        fps = viewer.vectors["gts_footprints"].data
        assert viewer.timings["layer_gts_footprints_features"] == int(fps["sol"].between(103, 105).sum())
    finally:
        viewer.gui.sol_from.value, viewer.gui.sol.value = viewer.sol_range
    assert len(viewer.nodes["drives:points"].points) == n_all


def test_a_click_on_a_footprint_shows_its_sol_and_ls(viewer):
    fp = viewer.vectors["gts_footprints"].data.iloc[7]
    c = fp.geometry.centroid
    q = viewer.handle_click(float(c.x), float(c.y))
    t = next(t for t in q["times"] if t["layer"] == "gts_footprints")
    assert t["id"] == fp["footprint_id"] and t["sol"] == fp["sol"]
    assert t["ls_deg"] == pytest.approx(float(ls_from_msl_sol(fp["sol"])), abs=1e-9)
    assert 150.0 < t["ls_deg"] < 220.0  # Curiosity's sol 0 was at Ls 150.6
    assert f"sol {fp['sol']:.0f}, Ls {t['ls_deg']:.1f} deg" in viewer.gui.info.content


def test_download_formats_are_checked():
    frame = gpd.GeoDataFrame({"a": [1]}, geometry=[shapely.LineString(XY)], crs=SCENE_CRS)
    with pytest.raises(Exception, match="unknown download format 'KML'"):
        path_file_bytes(frame, "KML")
