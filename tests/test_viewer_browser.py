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

pytestmark = [pytest.mark.browser, pytest.mark.xdist_group("viewer")]

CHROMIUM = os.environ.get("GISSLIP_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-gpu",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--no-first-run"]
VIEWPORT = {"width": 960, "height": 640}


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
        yield ctx
        ctx.close()


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    return make_scene(tmp_path_factory.mktemp("viewer_browser_scene"), size=160, res=2.5)


@pytest.fixture(scope="module")
def viewer(scene_dir):
    v = Viewer(Scene.open(scene_dir), model=fit_model()).start()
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
        n0 = len(viewer.server.get_clients())
        first.goto(viewer.url)
        second.goto(viewer.url)
        _wait_for_terrain(first)
        _wait_for_terrain(second)
        _wait(lambda: len(viewer.server.get_clients()) >= n0 + 2, what="two clients")
        first.close()
        _wait(lambda: len(viewer.server.get_clients()) == n0 + 1, what="first client gone")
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
