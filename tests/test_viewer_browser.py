"""The viewer in real headless Chromium (Debian's ``/usr/bin/chromium``, driven by Playwright).

Skipped when Chromium (or Playwright) is missing, unless ``GISSLIP_REQUIRE_BROWSER=1`` (set
by ``make test``), which turns the skip into a failure.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from gisslip.scene import Scene
from gisslip.viewer import Viewer
from gisslip.viewer._synthetic import fit_model, hill_z, make_scene
from gisslip.viewer.app import LIVE_PEXC

# the browser tests share one worker (two software-rendering Chromiums at once starve each other);
# the viewer's other tests are group "viewer", so the two run side by side
pytestmark = [pytest.mark.browser, pytest.mark.xdist_group("viewer_browser")]

CHROMIUM = os.environ.get("GISSLIP_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-gpu",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--no-first-run"]
VIEWPORT = {"width": 960, "height": 640}
# The canvas drawn at half the page's resolution, by viser's own ``fixedDpr`` setting (read from
# the page's URL): software rendering (SwiftShader in Chromium's GPU process) is most of these
# tests' time, and a quarter of the pixels is a quarter of it. The page's layout, its clicks
# and its screenshots keep their CSS pixels (the canvas is scaled up to them).
HALF_DPR = """(() => {
  const url = new URL(window.location.href);
  if (url.protocol.startsWith("http") && !url.searchParams.has("fixedDpr")) {
    url.searchParams.set("fixedDpr", "0.5");
    history.replaceState(history.state, "", url.toString());
  }
})();"""


def _need_browser():
    reason = None
    if not Path(CHROMIUM).exists():
        reason = f"{CHROMIUM} is not installed (make test installs Debian's chromium)"
    else:
        try:
            import playwright.sync_api  # noqa: F401
        except ImportError:
            reason = "the playwright Python package is not installed (pip install -e '.[test]')"
    if reason:
        if os.environ.get("GISSLIP_REQUIRE_BROWSER") == "1":
            pytest.fail(f"GISSLIP_REQUIRE_BROWSER=1 but {reason}")
        pytest.skip(reason)


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    _need_browser()
    from playwright.sync_api import sync_playwright

    profile = tmp_path_factory.mktemp("chromium_profile")
    with sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            str(profile), executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS, viewport=VIEWPORT)
        ctx.add_init_script(HALF_DPR)
        yield ctx
        ctx.close()


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    return make_scene(tmp_path_factory.mktemp("viewer_browser_scene"), size=160, res=2.5)


@pytest.fixture(scope="module")
def viewer(scene_dir):
    v = Viewer(Scene.open(scene_dir), model=fit_model(), per_browser=False).start()  # one GUI shared by all
    yield v
    v.stop()


def _canvas_stats(png: bytes) -> tuple[int, float]:
    """(distinct colours, fraction of pixels unlike the background) of a screenshot."""
    import io

    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    bg = np.median(np.concatenate([img[:, :3].reshape(-1, 3), img[:, -3:].reshape(-1, 3)]), axis=0)
    quant = (img // 4).reshape(-1, 3)
    distinct = len(np.unique(quant[:, 0] * 4096 + quant[:, 1] * 64 + quant[:, 2]))
    differs = (np.abs(img - bg).sum(axis=2) > 30).mean()
    return distinct, float(differs)


def _canvas_region(page):
    box = page.locator("canvas").first.bounding_box()
    # the left two thirds: the control panel floats on the right
    return {"x": box["x"], "y": box["y"], "width": box["width"] * 0.62, "height": box["height"]}


def _wait_for_terrain(page, min_colours=300, min_fraction=0.25, timeout=60.0):
    page.wait_for_selector("canvas", timeout=timeout * 1000)
    deadline = time.time() + timeout
    stats = (0, 0.0)
    while time.time() < deadline:
        png = page.screenshot(clip=_canvas_region(page))
        stats = _canvas_stats(png)
        if stats[0] >= min_colours and stats[1] >= min_fraction:
            return png, stats
        time.sleep(0.5)
    raise AssertionError(f"no terrain on the canvas after {timeout:.0f} s: distinct colours, "
                         f"non-background fraction = {stats}")


def _wait(cond, timeout=20.0, what="condition"):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if cond():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def test_screenshot_shows_the_terrain_and_the_gui(viewer, browser, tmp_path):
    page = browser.new_page()
    try:
        page.goto(viewer.url)
        png, (colours, fraction) = _wait_for_terrain(page)
        (tmp_path / "viewer.png").write_bytes(png)
        assert colours >= 300 and fraction >= 0.25
        for text in ("Terrain drape", "Active raster", "Layers", "Slip limit (%)", "Click does"):
            assert page.get_by_text(text, exact=True).first.is_visible(), text
        assert page.get_by_text("Share", exact=True).count() == 0
    finally:
        page.close()


def test_gui_change_in_the_browser_reaches_the_server_and_recolours(viewer, browser):
    """Pick the live P(exceed) drape from the dropdown, then move the slip limit: the
    server recolours the terrain and the browser shows different pixels."""
    page = browser.new_page()
    try:
        page.goto(viewer.url)
        before, _ = _wait_for_terrain(page)
        viewer.gui.drape.value = LIVE_PEXC  # through the handle: the browser gets the update
        _wait(lambda: viewer.drape_key == LIVE_PEXC, what="drape switch")
        glb = viewer.nodes["terrain"].glb_data
        viewer.gui.slip_limit.value = 3.0
        assert viewer.nodes["terrain"].glb_data != glb
        deadline = time.time() + 30
        after = before
        while time.time() < deadline:
            after = page.screenshot(clip=_canvas_region(page))
            if after != before:
                break
            time.sleep(0.5)
        assert after != before
        # the slider is in the page, showing the new value
        _wait(lambda: page.locator("input[value='3']").count() > 0 or "3" in page.content(),
              what="slider value in the page")
    finally:
        page.close()


def test_map_view_button_and_a_real_click_fill_the_panel(viewer, browser):
    page = browser.new_page()
    try:
        page.goto(viewer.url)
        _wait_for_terrain(page)
        _wait(lambda: len(viewer.server.get_clients()) >= 1, what="client")
        page.get_by_role("button", name="Map view").click()
        client = max(viewer.server.get_clients().values(), key=lambda c: c.client_id)
        _wait(lambda: client.camera.position[2] > 1000 and abs(client.camera.look_at[2]) < 1e-6,
              what="camera straight down")
        cam = client.camera
        look_dir = cam.look_at - cam.position
        assert abs(look_dir[2]) / np.linalg.norm(look_dir) > 0.999  # straight down
        time.sleep(1.0)
        png, _ = _wait_for_terrain(page)
        viewer.last_query = None
        box = page.locator("canvas").first.bounding_box()
        page.mouse.click(box["x"] + box["width"] * 0.45, box["y"] + box["height"] * 0.55)
        _wait(lambda: viewer.last_query is not None, timeout=20, what="click query")
        q = viewer.last_query
        assert q["elevation_m"] == pytest.approx(float(hill_z(q["x"], q["y"])), abs=0.1)
        _wait(lambda: page.get_by_text("elevation", exact=False).count() > 0, what="panel text")
        assert "lon, lat" in viewer.gui.info.content
    finally:
        page.close()


def test_second_client_sees_the_same_scene_and_survives_the_first_closing(viewer, browser):
    first, second = browser.new_page(), browser.new_page()
    try:
        # counted by id: an earlier test's page may still be leaving while these two arrive
        earlier = set(viewer.server.get_clients())

        def these_pages() -> int:
            return len(set(viewer.server.get_clients()) - earlier)

        first.goto(viewer.url)
        second.goto(viewer.url)
        _wait_for_terrain(first)
        _wait_for_terrain(second)
        _wait(lambda: these_pages() == 2, what="two clients")
        first.close()
        _wait(lambda: these_pages() == 1, what="first client gone")
        viewer.gui.layer_visible["drives"].value = False
        viewer.gui.drape.value = "classes"
        _wait(lambda: viewer.drape_key == "classes", what="drape")
        _, stats = _wait_for_terrain(second)
        assert stats[1] > 0.25
        assert second.get_by_text("Active raster").first.is_visible()
    finally:
        viewer.gui.layer_visible["drives"].value = True
        if not first.is_closed():
            first.close()
        second.close()


def test_saved_html_opens_offline_and_shows_the_terrain(viewer, browser, tmp_path):
    path = viewer.save_html(tmp_path / "scene.html")
    page = browser.new_page()
    try:
        page.context.set_offline(True)
        page.goto(path.as_uri())
        _, (colours, fraction) = _wait_for_terrain(page, min_colours=200, min_fraction=0.2)
        assert colours >= 200
        # the standalone file opens with the legend and the layer list
        panel = page.locator("#gisslip-panel")
        assert panel.is_visible()
        text = panel.inner_text()
        drape = viewer.drapes[viewer.drape_key]
        assert drape.style.label in text and "Layers" in text
        for name in viewer.vectors:
            assert name in text, name
        n = len(viewer.vectors["drives"].data)
        assert f"drives: {viewer.vectors['drives'].style.label} ({n} features)" in text
    finally:
        page.context.set_offline(False)
        page.close()


def test_a_page_from_another_origin_cannot_open_the_viewer_websocket(viewer, browser, tmp_path):
    """Cross-site websocket hijacking, tried in the browser: a page on another local origin
    opens a websocket to the viewer. The handshake is refused; the viewer's own page connects."""
    import http.server
    import threading

    import viser

    (tmp_path / "evil.html").write_text("<html><body>evil</body></html>")
    handler = lambda *a, **kw: http.server.SimpleHTTPRequestHandler(*a, directory=str(tmp_path), **kw)  # noqa: E731
    evil = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=evil.serve_forever, daemon=True)
    thread.start()
    probe = """async ([url, proto]) => await new Promise(done => {
        const ws = new WebSocket(url, [proto]);
        ws.binaryType = "arraybuffer";
        let opened = false;
        ws.onopen = () => { opened = true; setTimeout(() => done({opened, bytes: 0}), 30000); };
        ws.onmessage = (m) => { ws.close(); done({opened, bytes: m.data.byteLength || m.data.length || 0}); };
        ws.onerror = () => done({opened, bytes: 0});
        ws.onclose = () => done({opened, bytes: 0});
    })"""
    ws_url = viewer.url.replace("http://", "ws://")
    proto = f"viser-v{viser.__version__}"
    page = browser.new_page()
    try:
        page.goto(f"http://127.0.0.1:{evil.server_address[1]}/evil.html")
        foreign = page.evaluate(probe, [ws_url, proto])
        page.goto(viewer.url)
        own = page.evaluate(probe, [ws_url, proto])
    finally:
        page.close()
        evil.shutdown()
        evil.server_close()
    assert foreign == {"opened": False, "bytes": 0}
    assert own["opened"] and own["bytes"] > 10_000


def test_download_button_sends_the_standalone_html_to_the_browser(viewer, browser):
    page = browser.new_page()
    try:
        page.goto(viewer.url)
        _wait_for_terrain(page)
        page.get_by_text("Export").first.click()
        with page.expect_download(timeout=30_000) as info:
            page.get_by_role("button", name="Download standalone HTML").click()
        download = info.value
        text = Path(download.path()).read_text()
    finally:
        page.close()
    assert download.suggested_filename == "gisslip_scene.html"
    assert text.lstrip().lower().startswith("<!doctype html") and len(text) > 100_000


# --- the planner's tools, through real clicks -------------------------------------------
def _select(page, label, option):
    """Pick ``option`` in the GUI dropdown labelled ``label`` (a Mantine select), by clicks."""
    page.get_by_label(label).first.click()
    page.get_by_role("option", name=option, exact=True).click()


def _open_folder(page, name):
    page.get_by_text(name, exact=True).first.click()


def _map_client(page, viewer, client=None):
    """Press *Map view* in ``page`` (whose viser client is ``client``, default the newest);
    return the client once its camera looks straight down."""
    _wait_for_terrain(page)
    ids = set(viewer.server.get_clients())
    page.get_by_role("button", name="Map view").click()
    client = client or max(viewer.server.get_clients().values(), key=lambda c: c.client_id)
    _wait(lambda: client.camera.position[2] > 1000 and abs(client.camera.look_at[2]) < 1e-6, what="map camera")
    time.sleep(1.0)
    assert client.client_id in ids
    return client


def _screen_xy(page, viewer, client, x, y):
    """Page pixel where scene point (x, y) on the terrain is drawn by ``client``'s camera."""
    cam = client.camera
    lx, ly = viewer.grid.to_local(x, y)
    z = (float(hill_z(x, y)) - viewer.grid.origin[2]) * viewer.exaggeration
    pos, look = np.asarray(cam.position, float), np.asarray(cam.look_at, float)
    fwd = (look - pos) / np.linalg.norm(look - pos)
    right = np.cross(fwd, np.asarray(cam.up_direction, float))
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    v = np.array([float(lx), float(ly), z]) - pos
    depth = v @ fwd
    box = page.locator("canvas").first.bounding_box()
    t = np.tan(cam.fov / 2)
    ndc_x = (v @ right) / (depth * t * box["width"] / box["height"])
    ndc_y = (v @ up) / (depth * t)
    return box["x"] + (ndc_x + 1) / 2 * box["width"], box["y"] + (1 - ndc_y) / 2 * box["height"]


def _click_scene(page, viewer, client, x, y):
    page.mouse.click(*_screen_xy(page, viewer, client, x, y))


def test_measure_by_clicks_shows_the_sphere_length_and_the_profile(viewer, browser):
    page = browser.new_page()
    viewer.clear_measure()
    try:
        page.goto(viewer.url)
        client = _map_client(page, viewer)
        _select(page, "Click does", "Measure")
        _wait(lambda: viewer.click_mode == "Measure", what="measure mode")
        _open_folder(page, "Measure")
        a, b = (-150.0, -60.0), (60.0, 40.0)
        _click_scene(page, viewer, client, *a)
        _wait(lambda: len(viewer.measure_points) == 1, what="first measure point")
        _click_scene(page, viewer, client, *b)
        _wait(lambda: viewer.last_measure is not None, timeout=90, what="profile")
        got = np.array(viewer.measure_points)
        assert np.abs(got - np.array([a, b])).max() < 4.0  # the clicks landed where aimed
        m = viewer.last_measure
        assert m["lengths"]["projected_m"] == pytest.approx(float(np.hypot(*(got[1] - got[0]))))
        assert abs(m["lengths"]["sphere_m"] - m["lengths"]["projected_m"]) < 0.01 * m["lengths"]["projected_m"]
        _wait(lambda: page.get_by_text("length on the Mars sphere").first.is_visible(), what="lengths in the panel")
        _wait(lambda: page.locator("img").count() > 0 and any(
            (page.locator("img").nth(i).bounding_box() or {"height": 0})["height"] > 150
            for i in range(page.locator("img").count())), what="profile image in the panel")
        assert m["profile"].slip_mean_pct.size > 50
    finally:
        viewer.gui.click_mode.value = "Query"
        viewer.clear_measure()
        page.close()


def test_a_path_is_loaded_extended_by_a_click_and_downloaded_with_its_risk(viewer, browser, tmp_path):
    import json

    from gisslip.crs import to_lonlat

    xy = np.array([[-160.0, -80.0], [-100.0, -20.0], [-40.0, 10.0]])
    lon, lat = to_lonlat(xy[:, 0], xy[:, 1], viewer.scene.crs)
    plan = tmp_path / "plan.geojson"
    plan.write_text(json.dumps({"type": "FeatureCollection", "features": [{
        "type": "Feature", "properties": {}, "geometry": {"type": "LineString",
                                                          "coordinates": np.column_stack([lon, lat]).tolist()}}]}))
    earth = tmp_path / "utm.geojson"
    earth.write_text(json.dumps({"type": "FeatureCollection", "crs": {"type": "name", "properties": {
        "name": "urn:ogc:def:crs:EPSG::32633"}}, "features": [{"type": "Feature", "properties": {},
        "geometry": {"type": "LineString", "coordinates": [[500000, 0], [500100, 40]]}}]}))
    viewer.clear_path()
    page = browser.new_page()
    try:
        page.goto(viewer.url)
        client = _map_client(page, viewer)
        _open_folder(page, "Path")
        with page.expect_file_chooser() as fc:
            page.get_by_role("button", name="Load a path").click()
        fc.value.set_files(str(earth))
        _wait(lambda: page.get_by_text("Path not loaded", exact=False).count() > 0, what="refusal in the panel")
        assert "not Mars" in viewer.path_error and viewer.waypoints == []
        with page.expect_file_chooser() as fc:
            page.get_by_role("button", name="Load a path").click()
        fc.value.set_files(str(plan))
        _wait(lambda: len(viewer.waypoints) == 3, what="loaded path")
        assert np.allclose(viewer.waypoints, xy, atol=1e-6)
        _select(page, "Click does", "Add waypoint")
        _wait(lambda: viewer.click_mode == "Add waypoint", what="waypoint mode")
        _click_scene(page, viewer, client, 20.0, 40.0)
        _wait(lambda: len(viewer.waypoints) == 4, what="clicked waypoint")
        assert np.hypot(viewer.waypoints[3][0] - 20.0, viewer.waypoints[3][1] - 40.0) < 4.0
        with page.expect_download(timeout=60_000) as info:
            page.get_by_role("button", name="Download the path").click()
        download = info.value
        gj = json.loads(Path(download.path()).read_text())
    finally:
        viewer.gui.click_mode.value = "Query"
        page.close()
    assert download.suggested_filename == "gisslip_path.geojson"
    seg = viewer.last_segments
    assert len(gj["features"]) == len(seg) > 50
    props = gj["features"][0]["properties"]
    assert {"slip_mean_pct", "slip_std_pct", "p_exceed", "time_factor"} <= set(props)
    total = sum(f["properties"]["length_m"] for f in gj["features"])
    assert total == pytest.approx(viewer.last_route["length_m"], rel=1e-6)
    viewer.clear_path()


def test_start_and_goal_picked_by_clicks_give_the_least_risk_path_beside_the_straight_one(viewer, browser):
    viewer.last_plan = None
    viewer.plan_ends.clear()
    page = browser.new_page()
    try:
        page.goto(viewer.url)
        client = _map_client(page, viewer)
        _select(page, "Click does", "Pick start")
        _wait(lambda: viewer.click_mode == "Pick start", what="start mode")
        _click_scene(page, viewer, client, -170.0, -100.0)
        _wait(lambda: "start" in viewer.plan_ends, what="start")
        _select(page, "Click does", "Pick goal")
        _wait(lambda: viewer.click_mode == "Pick goal", what="goal mode")
        _click_scene(page, viewer, client, -110.0, 60.0)
        _wait(lambda: "goal" in viewer.plan_ends, what="goal")
        _open_folder(page, "Least-risk path")
        page.get_by_role("button", name="Plan least-risk path").click()
        _wait(lambda: viewer.last_plan is not None, timeout=60, what="least-risk path")
        _wait(lambda: page.get_by_text("straight", exact=True).count() > 0, what="comparison table")
        assert page.get_by_text("max slip (%)", exact=True).first.is_visible()
        plan = viewer.last_plan
        assert plan["least"]["length_m"] >= plan["straight"]["length_m"] - 1e-6
        assert tuple(plan["least_xy"][0]) == viewer.plan_ends["start"]
        assert "path:least" in viewer.nodes and "path:straight" in viewer.nodes
    finally:
        viewer.gui.click_mode.value = "Query"
        page.close()


def test_sol_range_sliders_and_a_click_on_a_footprint_show_its_sol_and_ls(viewer, browser):
    lo, hi = viewer.sol_range
    page = browser.new_page()
    try:
        page.goto(viewer.url)
        client = _map_client(page, viewer)
        for label, key, n in (("From sol", "ArrowRight", 2), ("To sol", "ArrowLeft", 3)):
            sid = page.get_by_text(label, exact=True).first.get_attribute("for")
            thumb = page.locator(f"[id='{sid}'] [role=slider]")
            thumb.focus()
            for _ in range(n):
                thumb.press(key)
        _wait(lambda: (viewer.sol_from, viewer.sol) == (lo + 2, hi - 3), what="sol range from the sliders")
        drives = viewer.vectors["drives"].data
        inside = int(drives["sol"].between(lo + 2, hi - 3).sum())
        _wait(lambda: len(viewer.nodes["drives:points"].points) == inside, what="drives in the sol range")
        fps = viewer.vectors["gts_footprints"].data
        in_range = fps[fps["sol"].between(lo + 2, hi - 3)]
        fp = in_range.loc[in_range.geometry.area.idxmax()]  # the widest target for a real click
        c = fp.geometry.representative_point()
        t = []
        for _ in range(3):  # a loaded machine may still be moving the camera: click again
            viewer.last_query = None
            _click_scene(page, viewer, client, float(c.x), float(c.y))
            _wait(lambda: viewer.last_query is not None, what="click on the footprint")
            t = [t for t in viewer.last_query["times"] if t["layer"] == "gts_footprints"]
            if t:
                break
        mine = [x for x in t if x["id"] == fp["footprint_id"]]  # footprints overlap: it is among those hit
        assert mine and mine[0]["sol"] == fp["sol"]
        text = f"sol {fp['sol']:.0f}, Ls {mine[0]['ls_deg']:.1f} deg"
        _wait(lambda: page.get_by_text(text, exact=False).count() > 0, what="sol and Ls in the panel")
    finally:
        viewer.gui.sol_from.value, viewer.gui.sol.value = lo, hi
        page.close()


# --- panel state per browser --------------------------------------------------------------
@pytest.fixture(scope="module")
def per_browser_viewer(scene_dir):
    v = Viewer(Scene.open(scene_dir), model=fit_model()).start()  # a panel per browser: the default
    yield v
    v.stop()


def _open_session(page, v, n: int):
    """Load the per-browser viewer in ``page``, the ``n``-th browser: (its session, its first screenshot)."""
    page.goto(v.url)
    png, _ = _wait_for_terrain(page)
    _wait(lambda: len(v.sessions) == n, what=f"session {n}")
    return v.session_of(max(v.sessions)), png


def _two_sessions(browser, v):
    """Pages A and B, each with its session, B's page made once A has its view: A's first view
    does not come from a page behind B (the tests bring A to the front before its clicks)."""
    a = browser.new_page()
    try:
        _open_session(a, v, 1)
        b = browser.new_page()
    except BaseException:
        a.close()
        raise
    try:
        _open_session(b, v, 2)
    except BaseException:
        a.close()
        b.close()
        raise
    return a, b


def test_each_browser_has_its_own_drape_sol_range_path_and_camera(per_browser_viewer, browser, tmp_path):
    v = per_browser_viewer
    a, b = _two_sessions(browser, v)
    try:
        sa, sb = v.session_of(min(v.sessions)), v.session_of(max(v.sessions))
        default = sb.drape_key
        a.bring_to_front()
        # browser A: another drape, a narrower sol range, the map view and a clicked path
        _select(a, "Active raster", "classes")
        _wait(lambda: sa.drape_key == "classes", what="A's drape")
        lo, hi = v.sol_range
        sid = a.get_by_text("To sol", exact=True).first.get_attribute("for")
        thumb = a.locator(f"[id='{sid}'] [role=slider]")
        thumb.focus()
        for _ in range(4):
            thumb.press("ArrowLeft")
        _wait(lambda: sa.sol == hi - 4, what="A's sol range")
        client_a = _map_client(a, v, sa.client)
        _select(a, "Click does", "Add waypoint")
        _wait(lambda: sa.click_mode == "Add waypoint", what="A's click mode")
        for x, y in ((-120.0, -50.0), (-40.0, 20.0)):
            _click_scene(a, v, client_a, x, y)
        _wait(lambda: len(sa.waypoints) == 2 and "path:line" in sa.nodes, what="A's path")
        drives = v.vectors["drives"].data
        assert len(sa.nodes["drives:points"].points) == int((drives["sol"] <= hi - 4).sum())
        assert "path:line" in sa.nodes
        # browser B kept its own state, and its pixels did not change
        assert (sb.drape_key, sb.sol, sb.click_mode, sb.waypoints) == (default, hi, "Query", [])
        assert len(sb.nodes["drives:points"].points) == len(drives) and "path:line" not in sb.nodes
        client_b = next(c for cid, c in v.server.get_clients().items() if v.sessions.get(cid) is sb)
        assert client_b.camera.position[2] < 1000 < client_a.camera.position[2]
        assert b.get_by_label("Active raster").first.input_value() == default
        assert a.get_by_label("Active raster").first.input_value() == "classes"
        # a click in B fills B's panel only
        page_b_box = b.locator("canvas").first.bounding_box()
        b.mouse.click(page_b_box["x"] + page_b_box["width"] * 0.3, page_b_box["y"] + page_b_box["height"] * 0.6)
        _wait(lambda: sb.last_query is not None, what="B's query")
        assert sa.last_query is None and "lon, lat" in sb.gui.info.content
        # A's standalone HTML is A's scene and legend
        _open_folder(a, "Export")
        with a.expect_download(timeout=60_000) as info:
            a.get_by_role("button", name="Download standalone HTML").click()
        text = Path(info.value.path()).read_text()
        assert "gisslip-panel" in text and v.drapes["classes"].style.label in text
        assert f"sols {lo} to {hi - 4}" in text
        # ... and its 3D scene is A's: the classes drape in colour, not the shared grey ortho
        mine, shared = tmp_path / "a.html", tmp_path / "shared.html"
        mine.write_text(text)
        shared.write_text(v.scene_html())
        assert _colourful_fraction(browser, mine) > 0.2 > 0.05 > _colourful_fraction(browser, shared)
    finally:
        a.close()
        b.close()
    _wait(lambda: not v.sessions, what="sessions dropped when the tabs close")


def _colourful_fraction(browser, html_file: Path) -> float:
    """Fraction of the canvas of a standalone HTML file in strong colour (channels far apart)."""
    import io

    from PIL import Image

    page = browser.new_page()
    try:
        page.goto(html_file.as_uri())
        png, _ = _wait_for_terrain(page, min_colours=100, min_fraction=0.2)
        # the mesh can show before its colours do: measure the picture once it has settled
        deadline = time.time() + 20.0
        while time.time() < deadline:
            time.sleep(0.5)
            now = page.screenshot(clip=_canvas_region(page))
            if now == png:
                break
            png = now
    finally:
        page.close()
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    return float(((img.max(axis=2) - img.min(axis=2)) > 40).mean())


def test_a_browser_that_leaves_frees_its_session(per_browser_viewer, browser):
    import gc
    import weakref

    v = per_browser_viewer
    _wait(lambda: not v.sessions, what="no browser left from earlier tests")
    page = browser.new_page()
    session, _ = _open_session(page, v, 1)
    sid = max(v.sessions)
    _select(page, "Active raster", "classes")
    _wait(lambda: v.sessions[sid].drape_key == "classes", what="the browser's drape")
    ref, jobs = weakref.ref(session), f"{id(session)}:"
    assert any(k.startswith(jobs) for k in v.latest.keys())
    del session
    page.close()
    _wait(lambda: not v.sessions, what="the session dropped when the tab closes")
    _wait(lambda: gc.collect() >= 0 and ref() is None, what="the session's panel, nodes and results freed")
    assert not any(k.startswith(jobs) for k in v.latest.keys())
    assert v.drape_key != "classes"  # the shared scene kept its own state


def test_by_default_a_browser_first_shows_the_shared_scene_then_its_own(per_browser_viewer, browser):
    v = per_browser_viewer
    assert v.per_browser and "terrain" in v.nodes  # drawn once on the server: what a program client reads
    page = browser.new_page()
    try:
        session, png = _open_session(page, v, len(v.sessions) + 1)
        assert session.nodes["terrain"] is not v.nodes["terrain"]
        assert set(v.nodes) <= set(session.nodes)  # every shared node has the browser's own in its place
    finally:
        page.close()


# --- terrain by level of detail -----------------------------------------------------------
@pytest.fixture(scope="module")
def lod_scene(tmp_path_factory):
    return make_scene(tmp_path_factory.mktemp("lod_browser_scene"), size=600, res=0.5, n_footprints=6)


@pytest.fixture(scope="module")
def lod_cache(tmp_path_factory):
    """The LOD scene's tile pyramid, built by the first viewer of it and read by the next."""
    return tmp_path_factory.mktemp("lod_cache")


@pytest.fixture(scope="module")
def lod_viewer(lod_scene, lod_cache):
    v = Viewer(Scene.open(lod_scene), model=fit_model(), lod=True, tile_cache=lod_cache,
               lod_tiles=16, per_browser=False).start()
    yield v
    v.stop()


def test_tiles_follow_the_camera_moved_by_the_map_button_and_the_mouse_wheel(lod_viewer, browser):
    v = lod_viewer
    page = browser.new_page()
    try:
        page.goto(v.url)
        _, (colours, fraction) = _wait_for_terrain(page)
        first = set(v.visible_tiles())
        client = _map_client(page, v)
        _wait(lambda: set(v.visible_tiles()) != first, what="tiles re-selected for the map view")
        map_tiles = set(v.visible_tiles())
        # the map view looks straight down on the middle: no tile is much nearer than another
        assert max(k for k, _, _ in map_tiles) - min(k for k, _, _ in map_tiles) <= 1
        box = page.locator("canvas").first.bounding_box()
        page.mouse.move(box["x"] + box["width"] * 0.3, box["y"] + box["height"] * 0.5)
        for _ in range(12):
            page.mouse.wheel(0, -400)
            time.sleep(0.15)
        _wait(lambda: client.camera.position[2] < 0.5 * 1000, timeout=30, what="zoomed in")
        _wait(lambda: any(k == 0 and _under(v, (k, i, j), client.camera.look_at) for k, i, j in v.visible_tiles()),
              timeout=30, what="full-resolution tile under the camera")
        _, (colours, fraction) = _wait_for_terrain(page, min_colours=100, min_fraction=0.25)
        assert fraction > 0.25
    finally:
        page.close()


def _under(v, tile, look_at):
    x0, y0, x1, y1 = v.pyramid.tile_bounds_local(*tile)
    return x0 <= look_at[0] <= x1 and y0 <= look_at[1] <= y1


def test_with_a_panel_per_browser_each_browser_gets_the_tiles_of_its_own_camera(lod_scene, lod_cache, browser):
    v = Viewer(Scene.open(lod_scene), model=fit_model(), lod=True, tile_cache=lod_cache, lod_tiles=16).start()
    a, b = _two_sessions(browser, v)
    try:
        sa, sb = v.session_of(min(v.sessions)), v.session_of(max(v.sessions))
        tiles = lambda s: sorted(s.tile_nodes)  # noqa: E731
        _wait(lambda: tiles(sa) and tiles(sb), what="tiles in both")
        first_b = tiles(sb)
        a.bring_to_front()
        _map_client(a, v, sa.client)
        _wait(lambda: tiles(sa) != first_b, what="A's tiles for its map view")
        time.sleep(1.0)
        assert tiles(sb) == first_b  # B's camera did not move: B keeps its tiles
    finally:
        a.close()
        b.close()
        v.stop()
