"""Terrain by level of detail: the tile pyramid, its cache, tile selection by camera, tile
colours and live risk, clicks (a real viser server; no browser)."""

from __future__ import annotations

import numpy as np
import pytest

from gisslip.scene import Scene
from gisslip.viewer import Viewer
from gisslip.viewer._synthetic import fit_model, hill_z, make_scene
from gisslip.viewer.app import LIVE_PEXC
from gisslip.viewer.tiles import TilePyramid, select_tiles

pytestmark = pytest.mark.xdist_group("viewer")


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    return make_scene(tmp_path_factory.mktemp("lod_scene"), size=600, res=0.5, n_footprints=6)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("lod_tiles")


@pytest.fixture(scope="module")
def viewer(scene_dir, cache):
    v = Viewer(Scene.open(scene_dir), model=fit_model(), lod=True, tile_cache=cache, lod_tiles=16,
               per_browser=False).start()
    yield v
    v.stop()


def test_pyramid_levels_are_block_means_of_the_dtm_and_cached_once(viewer, scene_dir, cache):
    p = viewer.pyramid
    assert p.levels == 3 and p.folder.parent == cache  # 600 cells: 128-cell tiles up to level 3
    z = viewer.dtm.read(band=1)
    l1 = np.load(p.folder / "level_1.npy")
    assert l1.shape == (300, 300)
    np.testing.assert_allclose(l1, z.reshape(300, 2, 300, 2).mean(axis=(1, 3)), rtol=0, atol=1e-3)
    l3 = np.load(p.folder / "level_3.npy")
    assert l3.shape == (75, 75)
    np.testing.assert_allclose(l3, z.reshape(75, 8, 75, 8).mean(axis=(1, 3)), rtol=0, atol=1e-3)
    stamp = (p.folder / "pyramid.json").stat().st_mtime_ns
    again = TilePyramid.open(viewer.dtm, cache)
    assert again.folder == p.folder and (p.folder / "pyramid.json").stat().st_mtime_ns == stamp
    assert [q.name for q in cache.iterdir()] == [p.folder.name]  # no temporary left


def test_tiles_cover_the_dtm_once_full_resolution_under_a_close_camera(viewer):
    p = viewer.pyramid
    far = select_tiles(p, viewer.camera.view_3d()[0], max_tiles=16)
    lx, ly = viewer.grid.to_local(40.0, 30.0)
    z = float(hill_z(40.0, 30.0)) - viewer.grid.origin[2]
    near = select_tiles(p, (float(lx), float(ly), z + 20.0), max_tiles=16)
    for tiles in (far, near):
        cells = sum(min(p.tile, p.level_shape(k)[0] - 1 - i * p.tile)
                    * min(p.tile, p.level_shape(k)[1] - 1 - j * p.tile) * 4 ** k for k, i, j in tiles)
        assert abs(cells - 599 * 599) < 4 ** p.levels * 600  # the whole DTM, once (edges differ by < a cell row)
        assert len(tiles) <= 16
    under = [t for t in near if _covers(p, t, float(lx), float(ly))]
    assert len(under) == 1 and under[0][0] == 0
    # the 3D view looks north from the south: full resolution at the near (south) edge, coarser
    # at the far (north) edge
    north = [t for t in far if p.tile_bounds_local(*t)[3] >= viewer.grid.extent[3] - 1]
    south = [t for t in far if p.tile_bounds_local(*t)[1] <= viewer.grid.extent[1] + 1]
    assert min(k for k, _, _ in north) >= 1 and max(k for k, _, _ in south) == 0
    g = p.grid(*under[0])
    np.testing.assert_allclose(g.z, hill_z(*np.meshgrid(g.x, g.y)), atol=2e-3)  # DTM cells, float32


def _covers(p, t, lx, ly):
    x0, y0, x1, y1 = p.tile_bounds_local(*t)
    return x0 <= lx <= x1 and y0 <= ly <= y1


def test_camera_move_sends_new_tiles_and_removes_old_ones(viewer):
    first = set(viewer.visible_tiles())
    assert first and all(t in viewer.tile_nodes for t in first)
    lx, ly = viewer.grid.to_local(-100.0, 80.0)
    out = viewer.update_lod((float(lx), float(ly), 30.0))
    now = set(viewer.visible_tiles())
    assert now == set(out["tiles"]) and now != first and out["finest_level"] == 0
    assert not any(t in viewer.tile_nodes for t in first - now)
    viewer.update_lod(viewer.camera.view_3d()[0])
    assert set(viewer.visible_tiles()) == first


def test_live_risk_recolours_every_visible_tile(viewer):
    viewer.gui.drape.value = LIVE_PEXC
    try:
        before = {t: viewer.tile_nodes[t].glb_data for t in viewer.visible_tiles()}
        viewer.gui.slip_limit.value = 5.0
        after = {t: viewer.tile_nodes[t].glb_data for t in viewer.visible_tiles()}
        assert before.keys() == after.keys() and all(before[t] != after[t] for t in before)
        # the tile's own live risk matches the model at its vertices
        t = viewer.visible_tiles()[0]
        data = viewer.tiles.get(t)
        p = data.drapes[LIVE_PEXC].values()
        ok = np.isfinite(p)
        ti = data.drapes[viewer.ti_name].values()
        ref = viewer.model.prob_exceeds(5.0, data.live.slope_deg[ok], ti[ok])
        np.testing.assert_allclose(p[ok], ref, atol=1e-6)
    finally:
        viewer.gui.slip_limit.value = 30.0
        viewer.gui.drape.value = "ortho"


def test_clicks_and_the_panel_work_on_tiled_terrain(viewer):
    q = viewer.query(37.0, 28.0)
    assert q["elevation_m"] == pytest.approx(float(hill_z(37.0, 28.0)), abs=0.05)
    assert "level of detail" in viewer.gui.mesh_info.content and "terrain" not in viewer.nodes


def test_the_sample_sized_scene_stays_one_mesh(tmp_path):
    small = make_scene(tmp_path / "s", size=100, res=2.0, n_footprints=3)
    with Viewer(Scene.open(small)) as v:
        assert not v.lod and "terrain" in v.nodes


def test_tiles_of_different_levels_meet_without_gaps_or_overlaps(viewer):
    p = viewer.pyramid
    lx, ly = viewer.grid.to_local(-120.0, 60.0)
    tiles = select_tiles(p, (float(lx), float(ly), 15.0), max_tiles=16)
    assert len({k for k, _, _ in tiles}) >= 3  # several levels side by side
    # points a quarter cell off the level-0 vertex lines, up to where the coarsest level ends
    last = (p.level_shape(p.levels)[0] - 1) * 2 ** p.levels
    cols = np.arange(0, last) + 0.25
    x = p.x0 + (cols + 0.5) * p.res - p.origin[0]
    y = p.y0 - (cols + 0.5) * p.res - p.origin[1]
    X, Y = np.meshgrid(x, y)
    count = np.zeros(X.shape, int)
    for t in tiles:
        x0, y0, x1, y1 = p.tile_bounds_local(*t)
        count += (X >= x0) & (X <= x1) & (Y >= y0) & (Y <= y1)
    assert count.min() == 1 and count.max() == 1


def test_clicks_hit_the_drawn_tiles_and_layers_sit_on_the_full_resolution_dtm(viewer):
    import viser

    x, y = 37.0, 28.0
    viewer.update_lod((*map(float, viewer.grid.to_local(x, y)), 25.0))  # full resolution there
    lx, ly = viewer.grid.to_local(x, y)
    target = np.array([lx, ly, float(hill_z(x, y)) - viewer.grid.origin[2]])
    cam = target + np.array([-40.0, -60.0, 50.0])
    d = (target - cam) / np.linalg.norm(target - cam)
    event = viser.SceneClickEvent(client=None, client_id=0, ray_origin=tuple(cam), ray_direction=tuple(d),
                                  screen_pos=(0.5, 0.5), modifier=None)
    for entry in viewer.server.scene._scene_pointer_cb:
        if entry.event_type == "click":
            entry.callback(event)
    q = viewer.last_query
    assert abs(q["x"] - x) < 0.1 and abs(q["y"] - y) < 0.1  # the full-resolution tile, not the overview
    z = viewer.surface.drape_z(np.array([x, -50.3]), np.array([y, 71.9]), 0.5)
    np.testing.assert_allclose(z, hill_z([x, -50.3], [y, 71.9]) - viewer.grid.origin[2] + 0.5, atol=0.01)
    pts = viewer.nodes["poses:points"].points
    data = viewer.vectors["poses"].data
    px, py = viewer.grid.to_local(data.geometry.x.to_numpy(), data.geometry.y.to_numpy())
    i = int(np.argmin(np.hypot(pts[0, 0] - px, pts[0, 1] - py)))
    assert abs(pts[0, 2] - (hill_z(data.geometry.x.iloc[i], data.geometry.y.iloc[i]) - viewer.grid.origin[2])) < 1.0
    viewer.update_lod(viewer.camera.view_3d()[0])


def test_sessions_with_the_same_colours_share_a_tiles_glb(viewer):
    """Twenty browsers on one scene: each tile's GLB once for the same colours, not once per
    browser (bench_viewer's twenty-browser case); only the last colouring is kept by the tile."""
    import viser
    import zstandard
    from websockets.sync.client import connect

    from gisslip.viewer.server import start_server
    from gisslip.viewer.session import Session

    t = viewer.visible_tiles()[0]
    data = viewer.tiles.get(t)
    shown = viewer.tile_nodes[t].glb_data
    assert viewer.levels.tile_glb(data) is shown and type(shown) is bytearray  # what viser's encoder takes
    colours = viewer.terrain_colors(data).copy()
    colours[0, 0] ^= 1  # another colouring: another GLB, and the tile keeps only that one
    other = data.glb(colours)
    assert other is not shown and bytes(other) != bytes(shown) and data.last_glb[1] is other
    # a session drawn from the shared state shows the same GLB objects, not copies of them, and
    # a client of its server receives them (viser encodes them)
    second = start_server("127.0.0.1", 0)  # where the session draws (as a browser's own scene)
    try:
        session = viewer.new_session(Session(second.scene, None, None), viewer.binding.shared, viewer.INHERITED)
        with viewer.binding.bound(session):
            viewer.update_lod(viewer.camera.view_3d()[0])
            mine = {t: n.glb_data for t, n in viewer.tile_nodes.items()}
        first = {t: viewer.levels.tile_glb(viewer.tiles.get(t)) for t in mine}
        assert mine and all(mine[k] is first[k] for k in mine)
        with connect(f"ws://127.0.0.1:{second.get_port()}", subprotocols=[f"viser-v{viser.__version__}"],
                     max_size=None, open_timeout=30) as ws:
            got = 0
            while got < len(mine):  # bounded by the timeout of each receive
                msg = ws.recv(timeout=30)
                n = int.from_bytes(msg[8:16], "little")
                got += zstandard.ZstdDecompressor().decompress(msg[16:16 + n]).count(b"/terrain_tiles/")
    finally:
        second.stop()


def test_tiles_no_session_shows_are_dropped_but_the_most_recent_when_a_browser_leaves(viewer):
    for x, y in ((-100.0, 80.0), (100.0, -80.0), (120.0, 120.0), (-120.0, -120.0)):
        lx, ly = viewer.grid.to_local(x, y)
        viewer.update_lod((float(lx), float(ly), 30.0))
    recent = [t for t in viewer.tiles.prepared if t not in set(viewer.visible_tiles())]
    viewer.update_lod(viewer.camera.view_3d()[0])
    shown = set(viewer.visible_tiles())
    spare = [t for t in viewer.tiles.prepared if t not in shown]
    assert len(spare) > viewer.lod_tiles  # more prepared than shown, from the camera's moves
    viewer.levels.trim_tiles()
    kept = list(viewer.tiles.prepared)
    assert shown <= set(kept) and len(kept) == len(shown) + viewer.lod_tiles
    assert [t for t in kept if t not in shown] == spare[-viewer.lod_tiles:]  # the most recently used
    assert recent


def test_a_recolour_colours_each_tile_as_the_recolouring_session_shows_it(viewer):
    """A recolour colours the shown tiles on several threads, each bound to the session that
    recolours: every tile as a plain call in that session colours it, not as the shared one."""
    from gisslip.viewer.server import start_server
    from gisslip.viewer.session import Session

    second = start_server("127.0.0.1", 0)  # where the session draws (as a browser's own scene)
    try:
        session = viewer.new_session(Session(second.scene, None, None), viewer.binding.shared, viewer.INHERITED)
        with viewer.binding.bound(session):
            viewer.update_lod(viewer.camera.view_3d()[0])
            viewer.drape_key = LIVE_PEXC  # this session's drape only
            viewer.levels.recolour_tiles()
            shown = {t: n.glb_data for t, n in viewer.tile_nodes.items()}
            plain = {t: viewer.levels.tile_glb(viewer.tiles.get(t)) for t in shown}
        assert len(shown) >= 2 and all(shown[t] is plain[t] for t in shown)
        assert viewer.drape_key != LIVE_PEXC
        shared = {t: viewer.levels.tile_glb(viewer.tiles.get(t)) for t in shown}
        assert all(bytes(shared[t]) != bytes(shown[t]) for t in shown)
    finally:
        second.stop()
