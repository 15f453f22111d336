"""The viewer follows its run (``gisslip.viewer.follow``): a new ``generation`` in ``run.json``
brings the new layers, drapes and model into the running viewer, keeping the rest; a
generation that cannot be read leaves the old one shown; memory does not grow with updates.

The run folder is real: the synthetic scene's outputs written as an update writes them
(``tests/viewer_run_updates.py``). The browser side is in ``tests/test_viewer_browser.py``.
"""

from __future__ import annotations

import gc
import logging
import time
import weakref

import numpy as np
import pytest
from viewer_run_updates import RunUpdates

from gisslip.history import kept_band
from gisslip.run import Run
from gisslip.scene import Scene
from gisslip.viewer import Viewer
from gisslip.viewer.drape import LIVE_SLIP, grid_values
from gisslip.viewer.follow import LOGGER, RunPoller, latest_summary
from gisslip.viewer.server import release_freed_memory, resident_bytes
from gisslip.viewer.slip_change import change_key

pytestmark = pytest.mark.xdist_group("viewer")

SLIP = "slip_risk_worst: Expected slip"


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    from gisslip.viewer._synthetic import make_scene

    return make_scene(tmp_path_factory.mktemp("follow_scene"), size=160, res=2.5)


@pytest.fixture
def run(scene_dir, tmp_path):
    updates = RunUpdates(scene_dir, tmp_path / "run")
    updates.update()
    return updates


def _wait(cond, timeout=30.0, what="condition"):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if cond():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _viewer(scene_dir, run, **kw):
    return Viewer(Scene.open(scene_dir), run=Run.open(run.run_dir), **kw).start()


def test_the_poller_hands_on_each_new_generation_once(run):
    seen = []
    poller = RunPoller(run.run_dir, 1, lambda gen, index: seen.append((gen, index["history"][-1]["summary"])))
    assert poller.poll() is None  # nothing changed since it started
    run.write_index(run.index())  # the same generation written again (a step's record)
    assert poller.poll() is None and seen == []
    run.update()
    assert poller.poll() == 2 and poller.poll() is None
    assert seen == [(2, "sol 106 added: 2 footprints, model refitted")]
    assert latest_summary(run.run_dir, run.index()) == seen[0][1]


def test_an_update_brings_the_new_footprints_drape_and_model_and_keeps_the_rest(scene_dir, run):
    v = _viewer(scene_dir, run, per_browser=False)
    try:
        v.gui.drape.value = SLIP
        _wait(lambda: v.drape_key == SLIP, what="drape")
        v.gui.slip_limit.value = 20.0
        v.add_waypoint(-120.0, -50.0)
        v.add_waypoint(-40.0, 20.0)
        route = v.route_summary()
        ortho, terrain_glb = v.drapes["ortho"], bytes(v.nodes["terrain"].glb_data)
        fill = v.nodes["gts_footprints:fill"]
        live_mean = v.drapes[LIVE_SLIP].values().copy()
        assert len(v.vectors["gts_footprints"].data) == 15 and v.run_generation == 1
        assert change_key(1) not in v.drapes
        run.update()  # sol 106 added, the model refitted, the risk map rendered again
        _wait(lambda: v.run_generation == 2, what="generation 2 shown")
        # the new footprints drawn, the new risk map on the terrain, the new model's live drapes
        assert len(v.vectors["gts_footprints"].data) == 17
        assert v.nodes["gts_footprints:fill"] is not fill
        assert len(v.layers_view.frame("drives")) == len(v.vectors["drives"].data) == 28  # the sol range followed
        assert v.sol == v.sol_range[1] == 109  # the poses reach sol 109
        layer = v.rasters["slip_risk_worst"]
        expected = grid_values(layer, v.vertex_xy, min(v.grid.cell), band=1)
        np.testing.assert_array_equal(v.drapes[SLIP].values(), expected)
        assert bytes(v.nodes["terrain"].glb_data) != terrain_glb
        assert not np.allclose(v.drapes[LIVE_SLIP].values(), live_mean)
        # what did not change is kept: the scene's rasters (with their values), the panel, the path
        assert v.drapes["ortho"] is ortho
        assert (v.drape_key, v.slip_limit_pct, v.gui.drape.value) == (SLIP, 20.0, SLIP)
        assert v.waypoints == [(-120.0, -50.0), (-40.0, 20.0)] and "path:line" in v.nodes
        assert v.last_route is not None and v.last_route is not route  # the path's risk, with the new model
        assert change_key(1) in v.gui.drape.options
        assert "**Run update 2**" in v.gui.run_notice.content
        assert "sol 106 added: 2 footprints, model refitted" in v.gui.run_notice.content
    finally:
        v.stop()


def test_the_change_drape_is_the_expected_slip_now_minus_the_kept_one(scene_dir, run):
    v = _viewer(scene_dir, run)
    try:
        run.update()
        run.update()
        _wait(lambda: v.run_generation == 3, what="generation 3 shown")
        cell = min(v.grid.cell)
        now = grid_values(v.rasters["slip_risk_worst"], v.vertex_xy, cell, band=1)
        for n in (1, 2):
            kept = _kept_at_vertices(kept_band(run.run_dir, n, "slip_risk_worst"), v)
            drape = v.drapes[change_key(n)]
            got = drape.values()
            now_kept = _kept_at_vertices(kept_band(run.run_dir, 3, "slip_risk_worst"), v)
            np.testing.assert_allclose(now_kept, now, rtol=0, atol=0.006)  # the band kept: the map within a step
            np.testing.assert_allclose(got, now_kept - kept, rtol=0, atol=1e-4)  # float32 differences
            ok = np.isfinite(got)
            assert ok.mean() > 0.9 and np.abs(got[ok]).max() > 0.5  # the refits moved the slip
            assert drape.style.vmin == -drape.style.vmax and drape.style.vmax >= 1.0  # centred on no change
        assert list(v.drapes).index(change_key(2)) < list(v.drapes).index(change_key(1))  # the newest first
        assert change_key(3) not in v.drapes  # no change since the update shown
    finally:
        v.stop()


def _kept_at_vertices(path, v):
    """A kept band (Int16 steps of 0.01 %) at the viewer's vertices: the cell under each (the
    terrain is drawn at the DTM's grid, so no decimation), read with rasterio."""
    import rasterio

    with rasterio.open(path) as ds:
        assert ds.dtypes[0] == "int16" and ds.scales[0] == 0.01
        band = ds.read(1, masked=True).astype(float).filled(np.nan) * ds.scales[0]
        rows, cols = rasterio.transform.rowcol(ds.transform, v.vertex_xy[:, 0], v.vertex_xy[:, 1])
    return band[np.asarray(rows), np.asarray(cols)]


def test_a_generation_that_cannot_be_read_leaves_the_old_one_shown(scene_dir, run, caplog):
    v = _viewer(scene_dir, run, per_browser=False)
    try:
        drape, fps = v.drapes[SLIP], v.vectors["gts_footprints"]
        index = run.index()
        (run.run_dir / "broken.tif").write_bytes(b"II*\x00 not a GeoTIFF")
        index["layers"]["slip_risk_worst"]["path"] = "broken.tif"
        index["generation"] = 2
        with caplog.at_level(logging.WARNING, logger=LOGGER):
            run.write_index(index)
            _wait(lambda: "not loaded" in v.gui.run_notice.content, what="the failure in the notice")
        lines = [r.getMessage() for r in caplog.records if r.name == LOGGER]
        assert len(lines) == 1 and "run update 2 not loaded, still showing update 1" in lines[0]
        assert "broken.tif" in lines[0]
        assert v.run_generation == 1 and v.drapes[SLIP] is drape and v.vectors["gts_footprints"] is fps
        # the next good generation is shown
        run.generation = 2
        run.update()
        _wait(lambda: v.run_generation == 3, what="generation 3 shown")
        assert "not loaded" not in v.gui.run_notice.content
    finally:
        v.stop()


@pytest.mark.slow
def test_repeated_updates_free_the_old_generation(scene_dir, tmp_path):
    """Ten updates of a 400 x 400 scene: each generation's layers and drapes are freed once
    the next is shown, and the process's resident memory does not grow with them."""
    from gisslip.viewer._synthetic import make_scene

    big = make_scene(tmp_path / "scene400", size=400, res=1.0, n_footprints=24)
    run = RunUpdates(big, tmp_path / "run")
    run.update(100)
    v = Viewer(Scene.open(big), run=Run.open(run.run_dir), per_browser=False).start()
    try:
        v.drape_key = SLIP
        v.recolour()
        for last in (101, 102):  # warm-up: caches, allocator pools
            run.update(last)
            _wait(lambda g=run.generation: v.run_generation == g, what=f"generation {run.generation}")
        release_freed_memory()
        rss0 = resident_bytes()
        refs = []
        for i in range(10):
            refs.append((weakref.ref(v.drapes[SLIP]), weakref.ref(v.rasters["slip_risk_worst"])))
            run.update(103 + i % 7)
            _wait(lambda g=run.generation: v.run_generation == g, what=f"generation {run.generation}")
        gc.collect()
        release_freed_memory()
        grown_mib = (resident_bytes() - rss0) / 2**20
        assert all(d() is None and r() is None for d, r in refs), "an old generation's drape or layer is still held"
        assert grown_mib < 25.0, f"resident memory grew by {grown_mib:.1f} MiB over 10 updates"
    finally:
        v.stop()


def test_a_viewer_started_with_follow_off_does_not_poll(scene_dir, run):
    v = _viewer(scene_dir, run, follow=False)
    try:
        run.update()
        time.sleep(2.5)
        assert v.run_generation is None and len(v.vectors["gts_footprints"].data) == 15
    finally:
        v.stop()
