"""The viser viewer, without a browser: terrain mesh, ray casting, GUI events, clicks, routes.

A real viser server runs in-process on a free port; GUI events go through viser's own handle
API (assigning ``handle.value`` runs the registered callbacks, as a browser's update does),
and scene clicks through the registered ``scene.on_click`` callback with a
``viser.SceneClickEvent`` carrying a real ray.
"""

from __future__ import annotations

import json
import socket
import struct

import numpy as np
import pytest

from gisslip.layer import Style
from gisslip.scene import Scene
from gisslip.testing import plane_dtm
from gisslip.viewer import TerrainGrid, Viewer, is_loopback
from gisslip.viewer._synthetic import fit_model, hill_z, make_scene
from gisslip.viewer.app import LIVE_PEXC, LIVE_SLIP
from gisslip.viewer.glb import ColouredMesh, rgba8_to_linear16

pytestmark = pytest.mark.xdist_group("viewer")


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    return make_scene(tmp_path_factory.mktemp("viewer_scene"))


@pytest.fixture(scope="module")
def model():
    return fit_model()


@pytest.fixture(scope="module")
def viewer(scene_dir, model):
    v = Viewer(Scene.open(scene_dir), model=model, per_browser=False).start()  # one GUI, driven by the tests
    yield v
    v.stop()


def _click_event(viewer, x, y, *, from_xyz=None):
    """A viser click event whose ray runs from a camera point to the terrain at scene (x, y)."""
    import viser

    lx, ly = viewer.grid.to_local(x, y)
    z = float(hill_z(x, y)) - viewer.grid.origin[2]
    target = np.array([lx, ly, z * viewer.exaggeration])
    cam = np.array(from_xyz) if from_xyz is not None else target + np.array([-120.0, -200.0, 300.0])
    d = (target - cam) / np.linalg.norm(target - cam)
    return viser.SceneClickEvent(client=None, client_id=0, ray_origin=tuple(cam), ray_direction=tuple(d),
                                 screen_pos=(0.5, 0.5), modifier=None)


def _fire_click(viewer, event):
    for entry in viewer.server.scene._scene_pointer_cb:  # the callbacks viser dispatches a click to
        if entry.event_type == "click":
            entry.callback(event)


# --- terrain ----------------------------------------------------------------------------
def test_terrain_is_decimated_to_the_triangle_budget(scene_dir):
    dtm = Scene.open(scene_dir)["dtm"]
    full = TerrainGrid.from_layer(dtm, 10_000_000)
    assert full.step == 1 and len(full.faces()) == 2 * 399 * 399
    small = TerrainGrid.from_layer(dtm, 20_000)
    assert len(small.faces()) <= 20_000 and small.step > 1
    v = small.vertices()
    # local frame: centred on the DTM, z above its median elevation
    assert np.abs(v[:, :2]).max() <= 200.0 and abs(float(np.median(v[:, 2]))) < 1.0


def test_ray_cast_hits_a_plane_dtm_at_its_elevation(tmp_path):
    from gisslip.layers.rasters import HiRISEDTM

    dtm = HiRISEDTM.open(plane_dtm(tmp_path / "plane.tif", size=200, dzdx=0.1, dzdy=-0.05))
    grid = TerrainGrid.from_layer(dtm)
    for exaggeration in (1.0, 3.0):
        target = np.array([12.3, -40.7])
        tz = (-4500 + 0.1 * 12.3 - 0.05 * -40.7) - grid.origin[2]
        cam = np.array([-60.0, -150.0, 90.0])
        d = np.array([*target, tz * exaggeration]) - cam
        hit = grid.intersect(cam, d, exaggeration)
        assert hit is not None
        np.testing.assert_allclose(hit[:2], target, atol=0.02)
        assert hit[2] == pytest.approx(tz, abs=0.01)
    assert grid.intersect((0, 0, 500), (1, 0, 0)) is None  # parallel to the ground, above it


def test_glb_is_valid_gltf_with_vertex_colours():
    import io

    import trimesh

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    mesh = ColouredMesh(v, np.array([[0, 1, 2]]))
    glb = mesh.glb(rgba8_to_linear16(np.array([[255, 0, 0, 255]] * 3, np.uint8)))
    loaded = trimesh.load(io.BytesIO(glb), file_type="glb", force="mesh")
    np.testing.assert_allclose(loaded.vertices, v)
    assert len(loaded.faces) == 1


def _glb_json(glb: bytes) -> dict:
    (n_json,) = struct.unpack("<I", glb[12:16])
    return json.loads(glb[20:20 + n_json])


def test_a_quantized_glb_keeps_positions_within_its_bound_and_is_smaller():
    import io

    import trimesh

    rng = np.random.default_rng(5)
    v = rng.uniform([-300, -250, -40], [212, 262, 160], (20_000, 3)).astype(np.float32)
    faces = rng.integers(0, len(v), (9_000, 3))
    colours = rgba8_to_linear16(rng.integers(0, 256, (len(v), 4), dtype=np.uint8))
    plain, quantized = ColouredMesh(v, faces).glb(colours), ColouredMesh(v, faces, quantize=True).glb(colours)
    doc = _glb_json(bytes(quantized))
    assert doc["extensionsRequired"] == ["KHR_mesh_quantization"]
    assert [a["componentType"] for a in doc["accessors"][:2]] == [5123, 5123]  # 16-bit positions and indices
    assert doc["bufferViews"][0]["byteLength"] == 8 * len(v) and len(quantized) < len(plain) - 3.9 * len(v)
    loaded = trimesh.load(io.BytesIO(bytes(quantized)), file_type="glb", force="mesh", process=False)
    bound = np.ptp(v, axis=0) / 131_070
    err = np.abs(loaded.vertices - v).max(axis=0)
    assert np.all(err <= bound * 1.001) and np.all(err > bound / 4)  # quantized, to half a step
    np.testing.assert_array_equal(loaded.faces, faces)
    # a vertex count over 16 bits keeps 32-bit indices; a non-finite position keeps floats
    big = ColouredMesh(np.zeros((70_000, 3)), np.array([[0, 1, 69_999]]), quantize=True)
    assert _glb_json(bytes(big.glb(np.zeros((70_000, 4), np.uint16))))["accessors"][1]["componentType"] == 5125
    holed = v.copy()
    holed[3] = np.nan
    assert not ColouredMesh(holed, faces, quantize=True).quantized


# --- server, GUI events, clicks ---------------------------------------------------------
def test_start_sends_terrain_layers_and_hides_the_share_button(viewer):
    assert viewer.url.startswith("http://127.0.0.1:") and viewer.url.endswith("/")
    assert "terrain" in viewer.nodes
    for name in ("traverse", "poses", "drives", "gts_footprints"):
        assert f"layer:{name}" in viewer.nodes
    assert "gts_footprints:fill" in viewer.nodes  # polygons draped as a mesh
    assert "drives:points" in viewer.nodes  # drives as points coloured by slip
    assert any(k.startswith("drives:label") for k in viewer.nodes)  # site labels
    themes = [m for m in viewer.server._websock_server._broadcast_buffer.message_from_id.values()
              if type(m).__name__ == "ThemeConfigurationMessage"]
    assert themes and all(m.show_share_button is False for m in themes)


def test_slip_limit_recolours_the_pexceed_drape(viewer):
    viewer.gui.drape.value = LIVE_PEXC
    before_rgba = viewer.last_colours.copy()
    before_glb = viewer.nodes["terrain"].glb_data
    viewer.gui.slip_limit.value = 5.0
    after = viewer.last_colours.copy()
    assert viewer.nodes["terrain"].glb_data != before_glb
    assert (np.abs(after.astype(int) - before_rgba.astype(int)).sum(axis=1) > 0).mean() > 0.2
    assert "P(slip &gt; 5 %)" in viewer.gui.legend.content or "P(slip > 5 %)" in viewer.gui.legend.content
    # a higher limit lowers every exceedance probability
    p5 = viewer.live.p_exceed(5.0)
    p50 = viewer.live.p_exceed(50.0)
    ok = np.isfinite(p5)
    assert ok.mean() > 0.9 and np.all(p50[ok] <= p5[ok] + 1e-12)


def test_pexceed_matches_the_model_closed_form(viewer, model):
    live = viewer.live
    i = np.flatnonzero(np.isfinite(live.ti))[::997]
    expected = model.prob_exceeds(25.0, live.slope_deg[i], live.ti[i])
    np.testing.assert_allclose(live.p_exceed(25.0)[i], expected, rtol=1e-10, atol=1e-12)


def test_pexceed_is_nan_exactly_where_ti_or_slope_is_missing(viewer, model):
    from gisslip.viewer.risk import LiveRisk

    ti, gx = viewer.live.ti.copy(), viewer.live.gx.copy()
    ti[::7] = np.nan  # no TI there
    gx[3::11] = np.nan  # no slope there
    live = LiveRisk(model, (gx, viewer.live.gy), ti)
    missing = ~(np.isfinite(ti) & np.isfinite(gx))
    p = live.p_exceed(25.0)
    np.testing.assert_array_equal(np.isnan(p), missing)
    i = np.flatnonzero(~missing)[::997]
    np.testing.assert_allclose(p[i], model.prob_exceeds(25.0, live.slope_deg[i], ti[i]), rtol=1e-10, atol=1e-12)


def test_heading_changes_the_live_slope(viewer):
    viewer.gui.drape.value = LIVE_SLIP
    viewer.gui.worst_heading.value = False
    viewer.gui.heading.value = 90
    east = viewer.live.slope_deg.copy()
    viewer.gui.heading.value = 270
    west = viewer.live.slope_deg.copy()
    np.testing.assert_allclose(east, -west, atol=1e-9)
    viewer.gui.worst_heading.value = True
    assert np.all(viewer.live.slope_deg[np.isfinite(east)] >= np.abs(east[np.isfinite(east)]) - 1e-9)


def test_layer_toggle_hides_its_node_and_opacity_changes_the_fill(viewer):
    node = viewer.nodes["layer:drives"]
    viewer.gui.layer_visible["drives"].value = False
    assert node.visible is False
    viewer.gui.layer_visible["drives"].value = True
    assert node.visible is True
    fill = viewer.nodes["gts_footprints:fill"]
    before = fill.glb_data
    viewer.gui.layer_opacity["gts_footprints"].value = 0.25
    assert fill.glb_data != before and b'"alphaMode":"BLEND"' in fill.glb_data


def test_sol_slider_shows_features_up_to_that_sol(viewer):
    lo, hi = viewer.sol_range
    assert (lo, hi) == (100, 109)
    n_all = len(viewer.nodes["drives:points"].points)
    viewer.gui.sol.value = 102
    n_early = len(viewer.nodes["drives:points"].points)
    assert n_early < n_all and n_early == int((viewer.vectors["drives"].data["sol"] <= 102).sum())
    viewer.gui.sol.value = hi
    assert len(viewer.nodes["drives:points"].points) == n_all


def test_click_fills_the_panel_with_the_elevation_under_it(viewer):
    x, y = 37.0, 28.0  # on the hill's flank
    viewer.gui.click_mode.value = "Query"
    _fire_click(viewer, _click_event(viewer, x, y))
    q = viewer.last_query
    assert q["x"] == pytest.approx(x, abs=0.3) and q["y"] == pytest.approx(y, abs=0.3)
    assert q["elevation_m"] == pytest.approx(float(hill_z(q["x"], q["y"])), abs=0.05)
    md = viewer.gui.info.content
    assert f"{q['elevation_m']:.2f}" in md and "lon, lat" in md and "predicted slip" in md
    assert "gate probabilities" in md and "themis_ti" in md and "classes" in md
    assert q["slip_std_pct"] > 0 and sum(q["gates"]) == pytest.approx(1.0)
    # issue 24: the readout's interval, 12% [5, 24], and the legend's note on it
    assert q["slip_q05_pct"] < q["slip_mean_pct"] < q["slip_q95_pct"]
    assert f"{q['slip_mean_pct']:.0f}% [{q['slip_q05_pct']:.0f}, {q['slip_q95_pct']:.0f}] (90 %)" in md
    assert "12% [5, 24]" in viewer.gui.legend.content
    assert "click:marker" in viewer.nodes


def test_click_reads_the_slope_the_risk_map_uses(viewer):
    b = viewer.dtm.bounds
    x, y = b[0] + 0.37 * (b[2] - b[0]), b[1] + 0.61 * (b[3] - b[1])
    q = viewer.query(x, y)
    pred = viewer.scene.predict_slip_at(viewer.model, np.array([[x, y]]), "worst", ti=viewer.ti_name)
    assert np.isfinite(q["slope_along_deg"])
    assert q["slope_along_deg"] == pytest.approx(float(pred["slope_deg"].iloc[0]), abs=1e-6)


def test_click_with_exaggeration_still_hits_the_same_point(viewer):
    viewer.gui.exaggeration.value = 4.0
    try:
        assert viewer.nodes["terrain"].scale == (1.0, 1.0, 4.0)
        _fire_click(viewer, _click_event(viewer, -50.0, 60.0))
        assert viewer.last_query["x"] == pytest.approx(-50.0, abs=0.3)
        assert viewer.last_query["y"] == pytest.approx(60.0, abs=0.3)
    finally:
        viewer.gui.exaggeration.value = 1.0


def test_click_on_a_footprint_shows_its_ti_fit_plot(viewer):
    fp = viewer.vectors["gts_footprints"].data.iloc[5]
    c = fp.geometry.centroid
    q = viewer.handle_click(float(c.x), float(c.y))
    assert q["features"]["gts_footprints"][0]["footprint_id"] == fp["footprint_id"]
    assert q["plot"]["id"] == fp["footprint_id"] and q["plot"]["table"] == "gts_series"
    assert viewer.gui.plot.visible and viewer.gui.plot.image.shape[0] > 100


def test_waypoints_give_a_route_risk_summary(viewer):
    viewer.gui.click_mode.value = "Add waypoint"
    try:
        for x, y in ((-150.0, -100.0), (0.0, -60.0), (120.0, 40.0)):
            _fire_click(viewer, _click_event(viewer, x, y))
        assert len(viewer.waypoints) == 3 and "path:line" in viewer.nodes
        viewer.gui.route_button.value = True  # a button press through the handle runs on_click
        r = viewer.last_route
        assert r is not None and r["length_m"] > 300
        assert r["source"] == "gisslip.route.route_risk"  # the risk-map kernel, not the fallback estimate
        assert 0.0 <= r["p_any_exceed"] <= 1.0
        assert "Route risk" in viewer.gui.route.content
        viewer.gui.clear_path.value = True
        assert viewer.waypoints == [] and "path:line" not in viewer.nodes
    finally:
        viewer.gui.click_mode.value = "Query"


def test_save_html_writes_a_standalone_file(viewer, tmp_path):
    path = viewer.save_html(tmp_path / "scene.html")
    text = path.read_text()
    assert text.startswith("<!doctype html>") and "__VISER_EMBED_DATA__" in text
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # atomic: no temp left


def test_viewer_without_model_still_starts_and_says_so(scene_dir):
    with Viewer(Scene.open(scene_dir), triangle_budget=50_000) as v:
        assert LIVE_PEXC not in v.drapes
        assert any("no slip model" in n for n in v.notes)
        q = v.query(0.0, 0.0)
        assert "slip_mean_pct" not in q and np.isfinite(q["elevation_m"])


def test_stop_frees_the_port(scene_dir):
    v = Viewer(Scene.open(scene_dir), triangle_budget=20_000).start()
    port = v.server.get_port()
    v.stop()
    v.stop()  # idempotent
    with socket.socket() as s:
        s.bind(("127.0.0.1", port))


def test_viewer_refuses_to_start_when_its_handshake_check_was_not_installed(scene_dir, monkeypatch):
    """A viser that starts its websocket server another way (so the Origin check's wrap of
    ``websockets.asyncio.server.serve`` is never called) must not serve every web page."""
    import contextlib

    from gisslip.errors import GisslipError
    from gisslip.viewer.server import HandshakeCheck, HandshakeCheckMissing

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(HandshakeCheck, "installed_around", lambda self: contextlib.nullcontext())
    v = Viewer(Scene.open(scene_dir), triangle_budget=20_000, port=port, follow=False)
    with pytest.raises(HandshakeCheckMissing) as caught:
        v.start()
    assert isinstance(caught.value, GisslipError)  # the command line prints it on one line, exit 1
    message = str(caught.value)
    assert "\n" not in message and "Origin check" in message and "does not serve" in message
    assert v.server is None
    with socket.socket() as s:  # the server viser started was stopped: its port is free
        s.bind(("127.0.0.1", port))


def test_is_loopback():
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.4")


def test_triangle_strip_draws_the_same_triangles_as_the_face_list(tmp_path):
    from gisslip.layers.rasters import HiRISEDTM

    grid = TerrainGrid.from_layer(HiRISEDTM.open(plane_dtm(tmp_path / "p.tif", size=7, dzdx=0.3)))
    strip = grid.strip().astype(np.int64)
    tris = []
    for k in range(len(strip) - 2):
        t = strip[k:k + 3] if k % 2 == 0 else strip[[k + 1, k, k + 2]]
        if len(set(t.tolist())) == 3:
            tris.append(tuple(t))
    faces = [tuple(f) for f in grid.faces().astype(np.int64)]
    def rot(t):  # the same triangle, the same winding
        return min((t[i], t[(i + 1) % 3], t[(i + 2) % 3]) for i in range(3))

    assert sorted(map(rot, tris)) == sorted(map(rot, faces))


def test_sample_scene_is_drawn_within_the_triangle_budget():
    from pathlib import Path

    sample = Path(__file__).resolve().parents[1] / "sample_data"
    if not (sample / "scene.toml").exists():
        pytest.skip("sample_data/ is not in this checkout")
    with Viewer(Scene.open(sample), model=fit_model()) as v:
        assert len(v.faces) <= v.triangle_budget and v.grid.n_vertices > 100_000
        assert {"traverse", "poses", "drives", "gts_footprints"} <= set(v.vectors)
        c = v.vectors["gts_footprints"].data.geometry.iloc[0].centroid
        q = v.query(float(c.x), float(c.y))
        assert np.isfinite(q["elevation_m"]) and "gts_footprints" in q["features"]


@pytest.mark.parametrize("style, valid_range", [
    (Style(label="P", colormap="RdYlGn_r", vmin=0.0, vmax=1.0), None),
    (Style(label="slip", colormap="inferno", vmin=0.0, vmax=100.0), None),
    (Style(label="TI", colormap="viridis", log=True, vmin=20.0, vmax=800.0), None),
    (Style(label="z", colormap="terrain"), (-4600.0, -4400.0)),
])
def test_ramp_colours_by_table_equal_the_style_colours_shaded(style, valid_range):
    from gisslip.viewer.colours import TerrainPalette, relief_shade, shaded_colours
    from gisslip.viewer.drape import NO_DATA_RGB

    rng = np.random.default_rng(3)
    lo, hi = style.range(valid_range)
    v = rng.uniform(lo - 0.2 * (hi - lo), hi + 0.2 * (hi - lo), 20_000)
    v[:6] = [np.nan, np.inf, -np.inf, lo, hi, 0.0]
    shade = relief_shade(rng.normal(0, 0.3, v.size), rng.normal(0, 0.3, v.size))
    rgba = style.colorize(v, valid_range=valid_range)
    rgb = np.where(rgba[:, 3:] > 0, rgba[:, :3], np.array(NO_DATA_RGB, np.uint8)).astype(np.uint8)
    palette = TerrainPalette(NO_DATA_RGB)
    for s in (shade, None):
        np.testing.assert_array_equal(palette.ramp(v, style, valid_range, s), shaded_colours(rgb, s))


def test_ramp_refuses_a_shade_of_another_length():
    """The compiled look-up reads ``shade[i]`` unchecked: a shorter shade must not read past its end."""
    from gisslip.viewer.colours import TerrainPalette
    from gisslip.viewer.drape import NO_DATA_RGB

    style = Style(label="P", colormap="RdYlGn_r", vmin=0.0, vmax=1.0)
    with pytest.raises(ValueError, match="one shade factor per value"):
        TerrainPalette(NO_DATA_RGB).ramp(np.linspace(0.0, 1.0, 100), style, None, np.full(10, 256, np.uint32))
