"""Two headless Chromium browsers follow a run that is updated while they look at it
(``gisslip.viewer.follow``): each keeps its camera, its panel and its drawn path, and shows the
new footprints, the new risk map and the notice of what changed, without a reload.

Skipped without Chromium unless ``GISSLIP_REQUIRE_BROWSER=1`` (as ``tests/test_viewer_browser.py``).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from test_viewer_browser import (  # noqa: F401 - the browser fixture, shared
    _click_scene,
    _map_client,
    _open_session,
    _select,
    _wait,
    _wait_for_terrain,
    browser,
)
from viewer_run_updates import RunUpdates

from gisslip.run import Run
from gisslip.scene import Scene
from gisslip.viewer import Viewer
from gisslip.viewer.slip_change import change_key

pytestmark = [pytest.mark.browser, pytest.mark.xdist_group("viewer_browser")]

SLIP = "slip_risk_worst: Expected slip"


def _camera(client):
    return np.asarray(client.camera.position, float).copy(), np.asarray(client.camera.look_at, float).copy()


def _settle(client, timeout=60.0, still_s=3.0):
    """Wait until the browser's camera has not moved for ``still_s`` seconds (the orbit controls
    glide, frame by frame, and a loaded machine renders a frame slowly)."""
    deadline = time.time() + timeout
    last, since = _camera(client), time.time()
    while time.time() < deadline:
        time.sleep(0.25)
        now = _camera(client)
        if not (np.allclose(now[0], last[0], atol=1e-4) and np.allclose(now[1], last[1], atol=1e-4)):
            last, since = now, time.time()
        elif time.time() - since >= still_s:
            return
    raise AssertionError("the camera kept moving")


def _shown_footprints(v, session):
    with v.binding.bound(session):
        return len(v.layers_view.frame("gts_footprints"))


def test_two_browsers_follow_the_run_keeping_camera_panel_and_path(browser, tmp_path):  # noqa: F811
    from gisslip.viewer._synthetic import make_scene

    scene = make_scene(tmp_path / "scene", size=160, res=2.5)
    run = RunUpdates(scene, tmp_path / "run")
    run.update()
    v = Viewer(Scene.open(scene), run=Run.open(run.run_dir)).start()  # a panel per browser
    a, b = browser.new_page(), browser.new_page()
    for page in (a, b):
        page.set_default_timeout(90_000)  # two pages rendering by software on a shared machine
    try:
        sa, _ = _open_session(a, v, 1)
        sb, _ = _open_session(b, v, 2)
        assert a.get_by_text("first run: 15 footprints, model fitted", exact=False).first.is_visible()
        # A: the risk map's expected slip, the map view, a path of two clicks
        _select(a, "Active raster", SLIP)
        _wait(lambda: sa.drape_key == SLIP, what="A's drape")
        client_a = _map_client(a, v, sa.client)
        _select(a, "Click does", "Add waypoint")
        _wait(lambda: sa.click_mode == "Add waypoint", what="A's click mode")
        for x, y in ((-120.0, -50.0), (-40.0, 20.0)):
            _click_scene(a, v, client_a, x, y)
        _wait(lambda: len(sa.waypoints) == 2 and "path:line" in sa.nodes, what="A's path")
        # B: the same drape without relief shading, the map view, its own path, then zoomed in by the wheel
        _select(b, "Active raster", SLIP)
        _wait(lambda: sb.drape_key == SLIP, what="B's drape")
        b.get_by_label("Relief shading").first.uncheck(force=True)
        _wait(lambda: sb.shading is False, what="B's relief shading off")
        client_b = _map_client(b, v, sb.client)
        _select(b, "Click does", "Add waypoint")
        _wait(lambda: sb.click_mode == "Add waypoint", what="B's click mode")
        for x, y in ((-60.0, -30.0), (0.0, 0.0), (30.0, -20.0)):
            _click_scene(b, v, client_b, x, y)
        _wait(lambda: len(sb.waypoints) == 3 and "path:line" in sb.nodes, what="B's path")
        box = b.locator("canvas").first.bounding_box()
        b.mouse.move(box["x"] + box["width"] * 0.3, box["y"] + box["height"] * 0.5)
        z0 = client_b.camera.position[2]
        for _ in range(3):
            b.mouse.wheel(0, -200)
            time.sleep(0.2)
        _wait(lambda: client_b.camera.position[2] < 0.9 * z0, what="B zoomed in")
        for client in (client_a, client_b):
            _settle(client)
        before = {
            "a": (_camera(client_a), list(sa.waypoints), bytes(sa.nodes["terrain"].glb_data),
                  sa.nodes["gts_footprints:fill"], sa.nodes["path:line"]),
            "b": (_camera(client_b), list(sb.waypoints), bytes(sb.nodes["terrain"].glb_data),
                  sb.nodes["gts_footprints:fill"], sb.nodes["path:line"]),
        }
        assert _shown_footprints(v, sa) == _shown_footprints(v, sb) == 15

        run.update()  # sol 106 added: new footprints and drives, the model refitted, the risk map rendered again
        _wait(lambda: v.run_generation == 2, what="generation 2 shown")
        notice = "sol 106 added: 2 footprints, model refitted"
        for page, session, client, key in ((a, sa, client_a, "a"), (b, sb, client_b, "b")):
            (cam, waypoints, glb, fill, path) = before[key]
            _wait(lambda p=page: p.get_by_text(notice, exact=False).count() >= 1, what=f"{key}'s notice")
            assert page.get_by_text(notice, exact=False).first.is_visible()
            # the new footprints and the new risk map, in this browser's own nodes
            assert _shown_footprints(v, session) == 17 and session.nodes["gts_footprints:fill"] is not fill
            assert bytes(session.nodes["terrain"].glb_data) != glb
            # camera, panel and path kept
            time.sleep(0.5)
            now = _camera(client)
            assert np.allclose(now[0], cam[0], atol=1e-3) and np.allclose(now[1], cam[1], atol=1e-3), key
            assert session.drape_key == SLIP and page.get_by_label("Active raster").first.input_value() == SLIP
            assert session.click_mode == "Add waypoint"
            assert session.waypoints == waypoints and session.nodes["path:line"] is path
        assert sb.shading is False and not b.get_by_label("Relief shading").first.is_checked()
        assert sa.shading is True and a.get_by_label("Relief shading").first.is_checked()
        # the change of the expected slip since update 1, a choice of the drape menu
        _select(a, "Active raster", change_key(1))
        _wait(lambda: sa.drape_key == change_key(1), what="A's change drape")
        assert sb.drape_key == SLIP
        # the drape is chosen first, the legend written once the recolour has sent the tiles
        _wait(lambda: "Change of expected slip since update 1" in sa.gui.legend.content, what="A's change legend")
        _, stats = _wait_for_terrain(a, min_colours=50, min_fraction=0.25)
        assert stats[1] > 0.25
    finally:
        a.close()
        b.close()
        v.stop()
