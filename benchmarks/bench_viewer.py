"""Viewer benchmark: start -> full scene received by a client, and recolouring for a new slip limit.

1. ``start_to_scene_s``: from ``Viewer(...).start()`` to a fresh websocket client (speaking
   viser's protocol) having received the whole scene replay: terrain, drape, every layer (the
   shared scene a browser shows first; its own panel and scene follow once it sends its camera).
   The sample scene (``sample_data/``) with the run's model when present, else a synthetic
   scene of a similar size (2000 x 2000 DTM at 1 m, ortho, classes, TI, traverse, drives,
   footprints). Goal <= 5 s.
2. ``recolour_1m_s``: a 1000 x 1000 DTM drawn at full resolution (1,000,000 vertices,
   1,996,002 triangles), the live P(slip > limit) drape shown; the time of
   ``Viewer.set_slip_limit`` (P(exceed) at every vertex from the model's closed form, the
   colours: one look-up per vertex in a table of the style's colours times the relief shade,
   the GLB with the cached geometry, the message queued), median of 7 limits. Goal <= 200 ms.
   ``sample_recolour``: the same on the sample scene's terrain (the triangle-budget mesh).
   Each with ``p_exceed_s`` and ``p_exceed_and_colours_s``, its parts, and a same-run baseline of
   the colours: ``colours_by_table_s`` (now) against ``colours_by_colorize_s`` (``Style.colorize``
   of every vertex, then linearised and shaded, as before the table).
3. ``lod``: terrain by level of detail on a 10,000 x 10,000 synthetic DTM at 1 m (10^8 cells,
   written by a child process so its memory is not counted), with a coarse TI raster and the
   synthetic two-expert model. ``pyramid_build_s``: the first start, building the tile
   pyramid; ``first_view_s``: a start with the pyramid cached, to a websocket client having
   received the scene replay (goal <= 3 s); ``move_full_res_s``: the camera moved to 60 m
   above a point, until the full-resolution tiles under it are built and queued (they go
   first; goal <= 1 s, server side: selection, reads, meshes, colours, GLBs, messages), and
   ``move_all_tiles_s`` until every re-selected tile is;
   ``recolour_visible_s``: the live P(exceed) drape on the visible tiles for a new slip limit,
   median of 5 (goal <= 200 ms); ``peak_rss_mib`` of the process serving it (goal <= 2048).
4. ``browsers``: the same 10^8-cell scene with a panel per browser (the default), twenty headless
   Chromium pages (``_browsers.py``, a child process; one context, so the pages share its HTTP and
   code caches, after a warm-up page that loads the viewer cold, from the HTTP cache and from the
   code cache, and leaves) connecting **one after another**, each measured while the earlier ones
   stay connected (a page that has its view stops drawing, as if on its own GPU, and keeps reading
   every message; twenty at the same instant on 2 cores measure Chromium, not the server).
   ``first_view_s`` of each page, from its navigation to its first terrain drawn (timed in the
   page; goal <= 5 s each), with ``websocket_opened_s`` (Chromium's part), ``own_tiles_s`` (its
   own session's 64 tiles received) and ``server_cpu_per_page_s``; ``recolour_s``: the live
   P(exceed) drape of one session recoloured for a new slip limit with all twenty connected, for
   several sessions (median and worst, wall and CPU; goal <= 300 ms), against the first client
   alone in the same run; ``server_rss_mib``: the most resident memory of the serving process
   while they are connected, sampled every 0.1 s (goal <= 4096), and ``rss_after_leave_mib`` once
   they all left against ``rss_first_client_mib`` + 150 (the first client's alone). Figures also
   as ratios to the goals. ``BENCH_VIEWER_PAGES`` sets another number of pages;
   ``BENCH_VIEWER_BROWSER_NICE=N`` runs the browsers at nice N (19: the server's threads are
   served first, as when each planner's browser runs on a machine of its own).

``python bench_viewer.py [CASE ...]`` runs only the named cases (start, sample_recolour, recolour,
lod, browsers) and keeps the other cases' figures of the JSON already written;
``BENCH_VIEWER_KEEP=DIR`` keeps the 10^8-cell scene and its pyramid in DIR between runs.

5. ``--ortho`` (its own run, so its peak RSS is its own; ``benchmarks/results/bench_viewer_ortho.json``):
   the DTM of 3 with a 0.25 m orthoimage over it, 16 pixels per DTM cell (40,000 x 40,000 uint8,
   1.6e9 pixels, a tiled GeoTIFF with overviews 2-128 written in strips by a child process and
   cached in ``~/.cache/gisslip/bench/``), the default drape, so every tile is textured with it
   (``gisslip.viewer.ortho_tiles``): ``first_view_s`` (goal <= 3 s), ``move_full_res_s`` the worst of
   three camera moves to 60 m above a point until the full-resolution tiles under it, textures
   included, are built and queued (goal <= 1 s), ``under_camera`` the texture there against the
   ortho's own pixels, ``peak_rss_mib`` (goal <= 2048), each with its ratio to its goal; CPU
   seconds of the serving thread beside the wall times (the machine is shared), and a same-run
   baseline: a move with a vertex-colour drape.

Prints a summary and writes ``benchmarks/results/bench_viewer.json``.
"""

from __future__ import annotations

import contextlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from _common import write_results  # noqa: E402

from gisslip.errors import GisslipError

ROOT = Path(__file__).resolve().parents[1]


def _receive_scene(url: str, timeout: float = 60.0) -> tuple[float, int]:
    """Connect like a browser does and read until viser's end-of-replay marker; (seconds, bytes)."""
    import viser
    import zstandard
    from websockets.sync.client import connect

    ws_url = url.replace("http://", "ws://")
    t0 = time.perf_counter()
    total = 0
    with connect(ws_url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None, open_timeout=timeout) as ws:
        deadline = t0 + timeout
        while time.perf_counter() < deadline:
            msg = ws.recv(timeout=deadline - time.perf_counter())
            total += len(msg)
            # viser's frame: [8 B raw size][8 B compressed size][zstd msgpack][binary buffers]
            n = int.from_bytes(msg[8:16], "little")
            header = zstandard.ZstdDecompressor().decompress(msg[16:16 + n])
            if b"ReplayDoneMessage" in header:
                return time.perf_counter() - t0, total
    raise TimeoutError("the scene replay did not finish")


def _scene_and_model(tmp: Path):
    from gisslip.scene import Scene
    from gisslip.viewer._synthetic import fit_model, make_scene

    sample = ROOT / "sample_data"
    if (sample / "scene.toml").exists():
        scene = Scene.open(sample)
        model = None
        for run_dir in (ROOT / "out",):
            if (run_dir / "run.json").exists():
                from gisslip.run import Run

                try:
                    run = Run.open(run_dir)
                    scene = Scene.from_layers({**scene.layers, **run.run_layers()}, scene.crs, name=scene.name)
                    model = run.model()
                except (GisslipError, OSError, ValueError) as exc:  # a stale run folder: the scene alone
                    print(f"bench_viewer: run folder {run_dir} not used: {exc}", file=sys.stderr)
        return scene, model or fit_model(), "sample_data" + (" + out/" if model else "")
    folder = make_scene(tmp / "scene_2000", size=2000, res=1.0, n_footprints=200)
    return Scene.open(folder), fit_model(), "synthetic 2000 x 2000 (sample_data/ absent)"


def bench_start(tmp: Path) -> dict:
    from gisslip.viewer import Viewer

    scene, model, label = _scene_and_model(tmp)
    t0 = time.perf_counter()
    viewer = Viewer(scene, model=model).start()
    t_start = time.perf_counter() - t0
    try:
        t_recv, nbytes = _receive_scene(viewer.url)
        total = time.perf_counter() - t0
        g = viewer.grid
        return {"scene": label, "start_s": round(t_start, 3), "client_replay_s": round(t_recv, 3),
                "start_to_scene_s": round(total, 3), "bytes_sent": nbytes, "vertices": g.n_vertices,
                "triangles": int(len(viewer.faces)), "dtm_shape": list(g.source_shape), "decimation_step": g.step,
                "timings": {k: round(v, 3) for k, v in viewer.timings.items() if k.endswith("_s")},
                "goal_s": 5.0}
    finally:
        viewer.stop()


def _recolour_times(viewer, limits=(10, 15, 20, 25, 30, 35, 40)) -> dict:
    """Median time of ``set_slip_limit`` with the live P(exceed) drape shown (the shared scene),
    and of its parts: P(exceed) alone, and the colours (P(exceed) included)."""
    from gisslip.viewer.app import LIVE_PEXC
    from gisslip.viewer.colours import shaded_colours

    viewer.drape_key = LIVE_PEXC
    viewer.recolour()
    times, p_exceed, colours, before = [], [], [], []
    drape = viewer.drapes[LIVE_PEXC]
    for limit in limits:
        times.append(viewer.set_slip_limit(float(limit)))
        t0 = time.perf_counter()
        values = drape.values()
        t1 = time.perf_counter()
        viewer.terrain_colors()
        t2 = time.perf_counter()
        # same-run baseline: the colours as before the table (colorize, then linearise and shade)
        shaded_colours(drape.style.colorize(values)[:, :3], viewer.shade)
        p_exceed.append(t1 - t0)
        colours.append(t2 - t1)
        before.append(time.perf_counter() - t2)
    return {"recolour_s": round(statistics.median(times), 4), "recolour_all_s": [round(t, 4) for t in times],
            "p_exceed_s": round(statistics.median(p_exceed), 4),
            "p_exceed_and_colours_s": round(statistics.median(colours), 4),
            "colours_by_table_s": round(statistics.median(colours) - statistics.median(p_exceed), 4),
            "colours_by_colorize_s": round(statistics.median(before), 4),
            "glb_bytes": len(viewer.nodes["terrain"].glb_data)}


def bench_recolour(tmp: Path) -> dict:
    from gisslip.scene import Scene
    from gisslip.viewer import Viewer
    from gisslip.viewer._synthetic import fit_model, make_scene

    folder = make_scene(tmp / "scene_1000", size=1000, res=1.0, n_footprints=50)
    viewer = Viewer(Scene.open(folder), model=fit_model(), triangle_budget=2_000_000).start()
    try:
        assert viewer.grid.n_vertices == 1_000_000, viewer.grid.n_vertices
        out = _recolour_times(viewer)
        return {"vertices": viewer.grid.n_vertices, "triangles": int(len(viewer.faces)),
                "recolour_1m_s": out.pop("recolour_s"), **out, "goal_s": 0.2}
    finally:
        viewer.stop()


def bench_sample_recolour(tmp: Path) -> dict:
    """The sample scene's terrain (the triangle-budget mesh) recoloured for a new slip limit."""
    from gisslip.viewer import Viewer

    scene, model, label = _scene_and_model(tmp)
    viewer = Viewer(scene, model=model).start()
    try:
        return {"scene": label, "vertices": viewer.grid.n_vertices, **_recolour_times(viewer), "goal_s": 0.2}
    finally:
        viewer.stop()


_BIG_DTM = """
import sys
import numpy as np
import rasterio
from rasterio.transform import from_origin
from gisslip.testing import SCENE_CRS
path, n, res = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
half = n * res / 2
profile = dict(driver="GTiff", width=n, height=n, count=1, dtype="float32", crs=SCENE_CRS.to_wkt(),
               transform=from_origin(-half, half, res, res), nodata=-3.4e38, tiled=True, blockxsize=512,
               blockysize=512)
xs = -half + (np.arange(n) + 0.5) * res
with rasterio.open(path, "w", **profile) as ds:
    for r0 in range(0, n, 512):
        ys = half - (np.arange(r0, min(n, r0 + 512)) + 0.5) * res
        X, Y = np.meshgrid(xs, ys)
        z = (-4500 + 0.02 * X + 60 * np.sin(X / 700) * np.cos(Y / 900) + 1.5 * np.sin(X / 9) * np.sin(Y / 13))
        ds.write(z.astype(np.float32)[None], window=((r0, r0 + len(ys)), (0, n)))
"""


def _big_scene(tmp: Path, n: int = 10_000, res: float = 1.0) -> Path:
    import subprocess

    import numpy as np
    from rasterio.transform import from_origin

    from gisslip.raster_io import write_raster
    from gisslip.scene import write_manifest
    from gisslip.testing import SCENE_CRS

    folder = tmp / "scene_10k"
    folder.mkdir()
    subprocess.run([sys.executable, "-c", _BIG_DTM, str(folder / "dtm.tif"), str(n), str(res)], check=True)
    half, tres = n * res / 2, 100.0
    tn = int(n * res / tres)
    x = -half + (np.arange(tn) + 0.5) * tres
    ti = np.broadcast_to(40 + 300 * (x + half) / (2 * half), (tn, tn)).astype(np.float32)
    write_raster(folder / "themis_ti.tif", ti, transform=from_origin(-half, half, tres, tres), crs=SCENE_CRS,
                 nodata=-1.0, plugin="themis_ti")
    write_manifest(folder, {"dtm": {"plugin": "hirise_dtm", "path": "dtm.tif"},
                            "themis_ti": {"plugin": "themis_ti", "path": "themis_ti.tif"}}, name="synthetic 10k DTM")
    return folder


def _rss_mib() -> tuple[float, float]:
    """(current, peak) resident memory of this process, MiB."""
    import resource

    with open("/proc/self/status") as fh:
        now = next(int(line.split()[1]) for line in fh if line.startswith("VmRSS:"))
    return now / 1024, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


class BigScene:
    """The 10^8-cell scene and its tile pyramid, written and built once for the cases that use it."""

    def __init__(self, tmp: Path) -> None:
        self.tmp, self.folder, self.write_s, self.build_s = tmp, None, 0.0, 0.0

    def get(self) -> tuple[Path, Path]:
        from gisslip.scene import Scene
        from gisslip.viewer import Viewer
        from gisslip.viewer._synthetic import fit_model

        if self.folder is None and (self.tmp / "scene_10k" / "scene.toml").exists():  # $BENCH_VIEWER_KEEP
            self.folder = self.tmp / "scene_10k"
        if self.folder is None:
            t0 = time.perf_counter()
            self.folder = _big_scene(self.tmp)
            self.write_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            Viewer(Scene.open(self.folder), model=fit_model(), tile_cache=self.tmp / "tiles").start().stop()
            self.build_s = time.perf_counter() - t0
        return self.folder, self.tmp / "tiles"


def bench_lod(big: BigScene) -> dict:
    from gisslip.scene import Scene
    from gisslip.viewer import Viewer
    from gisslip.viewer._synthetic import fit_model
    from gisslip.viewer.app import LIVE_PEXC

    folder, cache = big.get()
    t_write, t_build, model = big.write_s, big.build_s, fit_model()
    t0 = time.perf_counter()
    viewer = Viewer(Scene.open(folder), model=model, tile_cache=cache).start()
    try:
        t_start = time.perf_counter() - t0
        t_recv, nbytes = _receive_scene(viewer.url)
        first_view = time.perf_counter() - t0
        first_tiles = viewer.visible_tiles()
        z = float(viewer.dtm.sample([[1234.0, -2345.0]])[0]) - viewer.grid.origin[2]
        lx, ly = viewer.grid.to_local(1234.0, -2345.0)
        move = viewer.update_lod((float(lx), float(ly), z + 60.0))
        under = [t for t in move["tiles"] if _covers(viewer.pyramid, t, float(lx), float(ly))]
        viewer.drape_key = LIVE_PEXC
        viewer.recolour()
        times = [viewer.set_slip_limit(float(limit)) for limit in (10, 20, 30, 40, 50)]
        vertices = sum(viewer.tiles.get(t).grid.n_vertices for t in viewer.visible_tiles())
        rss, peak = _rss_mib()
        return {"dtm_shape": list(viewer.dtm.shape), "dtm_cell_m": float(viewer.dtm.res[0]),
                "write_dtm_s": round(t_write, 2), "pyramid_build_s": round(t_build, 2),
                "pyramid_levels": viewer.pyramid.levels + 1, "start_s": round(t_start, 3),
                "client_replay_s": round(t_recv, 3), "first_view_s": round(first_view, 3), "bytes_sent": nbytes,
                "first_view_tiles": len(first_tiles), "first_view_finest_level": min(t[0] for t in first_tiles),
                "move_full_res_s": round(move["finest_seconds"], 3), "move_all_tiles_s": round(move["seconds"], 3),
                "move_tiles_added": len(move["added"]),
                "level_under_camera": under[0][0] if under else None,
                "recolour_visible_s": round(statistics.median(times), 4),
                "recolour_all_s": [round(t, 4) for t in times], "visible_tiles": len(viewer.visible_tiles()),
                "visible_vertices": vertices, "rss_mib": round(rss), "peak_rss_mib": round(peak),
                "timings": {k: round(v, 3) for k, v in viewer.timings.items() if k.endswith("_s")},
                "goals": {"first_view_s": 3.0, "move_full_res_s": 1.0, "recolour_visible_s": 0.2,
                          "peak_rss_mib": 2048}}
    finally:
        viewer.stop()


class RssSampler:
    """The most resident memory of this process, sampled every ``interval_s`` (a daemon thread)."""

    def __init__(self, interval_s: float = 0.1) -> None:
        self.interval_s, self.max_mib = interval_s, 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            self.max_mib = max(self.max_mib, _rss_mib()[0])

    def start(self) -> RssSampler:
        self.max_mib = _rss_mib()[0]
        self._thread.start()
        return self

    def stop(self) -> float:
        self._stop.set()
        self._thread.join()
        return self.max_mib


def _until(cond, timeout: float, what: str) -> float:
    t0 = time.perf_counter()
    while not cond():
        if time.perf_counter() - t0 > timeout:
            raise TimeoutError(what)
        time.sleep(0.05)
    return time.perf_counter() - t0


def _session_recolours(viewer, sessions, limits=(10, 20, 30, 40, 50)) -> tuple[list[float], list[float]]:
    """``set_slip_limit`` in ``sessions`` (browsers' sessions), the live P(exceed) drape shown in
    each: (wall seconds, CPU seconds of the serving thread) of each limit."""
    from gisslip.viewer.app import LIVE_PEXC

    wall, cpu = [], []
    for session in sessions:
        with viewer.binding.bound(session):
            viewer.drape_key = LIVE_PEXC
            viewer.recolour()
            for limit in limits:
                c0 = time.thread_time()
                wall.append(viewer.set_slip_limit(float(limit)))
                cpu.append(time.thread_time() - c0)
    return wall, cpu


class _Child:
    """``_browsers.py`` as a child process speaking JSON lines."""

    def __init__(self, url: str, pages: int, tiles: int, chromium: str, nice: int = 0) -> None:
        # Chromium's processes inherit the niceness of the child that starts them
        self.proc = subprocess.Popen([sys.executable, str(Path(__file__).with_name("_browsers.py")), url, str(pages),
                                      str(tiles), chromium], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                     preexec_fn=(lambda: os.nice(nice)) if nice else None)

    def read(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"_browsers.py ended (exit {self.proc.wait()})")
        return json.loads(line)

    def go_on(self) -> None:
        self.proc.stdin.write("\n")
        self.proc.stdin.flush()


def _pages(child: _Child, viewer, pages: int) -> tuple[list[dict], float]:
    """Each page's figures, with the server's CPU seconds while it connected; and the first
    client's RSS (MiB, 2 s after its view, before the second page opens)."""
    out, rss_first = [], 0.0
    c0 = time.process_time()
    for i in range(pages):
        page = child.read()
        assert page["phase"] == "page", page
        page["server_cpu_s"] = round(time.process_time() - c0, 3)
        page["sessions"] = len(viewer.sessions)
        page["rss_mib"] = round(_rss_mib()[0])
        print(f"bench_viewer: page {i}: {page}", file=sys.stderr)
        out.append(page)
        if i == 0:
            time.sleep(2.0)  # its camera's first moves settled
            rss_first = _rss_mib()[0]
            out[0]["recolour_alone"] = _session_recolours(viewer, list(viewer.sessions.values())[:1])
            child.go_on()
        c0 = time.process_time()
    return out, rss_first


def _worst(values) -> float:
    return max((v if v is not None else float("inf")) for v in values)


def bench_browsers(big: BigScene, pages: int = 20, chromium: str = "/usr/bin/chromium") -> dict:
    """Twenty headless Chromium pages on the 10^8-cell scene, a panel each, connecting one after
    another (see the module doc and ``_browsers.py``)."""
    from gisslip.scene import Scene
    from gisslip.viewer import Viewer
    from gisslip.viewer._synthetic import fit_model

    folder, cache = big.get()
    nice = int(os.environ.get("BENCH_VIEWER_BROWSER_NICE", "0"))
    viewer = Viewer(Scene.open(folder), model=fit_model(), tile_cache=cache).start()
    try:
        m = _measure_browsers(viewer, pages, chromium, nice)
    finally:
        viewer.stop()
    return _browser_figures(m, pages, nice)


def _measure_browsers(viewer, pages: int, chromium: str, nice: int) -> dict:
    """The pages connecting one after another, the recolours with all connected, the memory
    before, with and after them: the raw measurements of :func:`bench_browsers`."""
    m: dict = {"tiles": viewer.lod_tiles, "rss_start": _rss_mib()[0]}
    sampler = RssSampler().start()
    child = _Child(viewer.url, pages, m["tiles"], chromium, nice)
    try:
        m["warm"] = child.read()["loads"]
        print(f"bench_viewer: warm-up loads {m['warm']}", file=sys.stderr)
        _until(lambda: not viewer.sessions, 60, "the warm-up page's session dropped")
        time.sleep(1.0)
        child.go_on()
        m["per_page"], m["rss_first"] = _pages(child, viewer, pages)
        m["all_s"], m["sessions"] = child.read()["all_s"], len(viewer.sessions)
        m["alone_wall"], m["alone_cpu"] = m["per_page"][0].pop("recolour_alone")
        some = list(viewer.sessions.values())[:: max(1, len(viewer.sessions) // 5)]
        m["times"], m["cpu"] = _session_recolours(viewer, some)
        m["rss_all"], m["load"] = _rss_mib()[0], os.getloadavg()
        child.go_on()
        m["closed"] = child.read()["phase"] == "closed"
        child.proc.wait(timeout=120)
    finally:
        if child.proc.poll() is None:
            child.proc.kill()
            child.proc.wait()
    m["peak"] = sampler.stop()
    m["leave_s"] = _until(lambda: not viewer.sessions, 120, "every session dropped")
    with contextlib.suppress(TimeoutError):  # what is left after 30 s is the figure
        _until(lambda: _rss_mib()[0] <= m["rss_first"] + 150, 30, "memory back")
    m["rss_after"] = _rss_mib()[0]
    return m


def _browser_figures(m: dict, pages: int, nice: int) -> dict:
    """:func:`bench_browsers`' JSON from the raw measurements, with the ratios to the goals."""
    per_page, times = m["per_page"], m["times"]
    views = [p["first_view_s"] for p in per_page]
    own = [p["own_tiles_s"] for p in per_page]
    worst, own_worst = _worst(views), _worst(own)
    rec_med, rec_max = statistics.median(times), max(times)
    peak, rss_first, rss_after = m["peak"], m["rss_first"], m["rss_after"]

    def r(v):
        return None if v is None else round(v, 3)

    return {"protocol": "one browser context (client cached: a warm-up page loaded it cold, then twice more, "
                        "and left); pages one after another, the earlier ones connected, drawing no frames",
            "pages": pages, "browser_nice": nice, "sessions_connected": m["sessions"],
            "tiles_per_own_view": m["tiles"],
            "first_view_s": [r(v) for v in views], "own_tiles_s": [r(v) for v in own],
            "websocket_opened_s": [r(p["websocket_s"]) for p in per_page],
            "replay_done_s": [r(p["replay_s"]) for p in per_page],
            "server_cpu_per_page_s": [p["server_cpu_s"] for p in per_page],
            "bytes_per_page": [p["bytes"] for p in per_page], "goto_errors": [e for p in per_page for e in p["errors"]],
            "rss_per_page_mib": [p["rss_mib"] for p in per_page],
            "first_view_worst_s": round(worst, 3), "first_view_median_s": round(statistics.median(
                [v if v is not None else float("inf") for v in views]), 3),
            "own_tiles_worst_s": round(own_worst, 3), "twenty_pages_s": round(m["all_s"], 1),
            "warm_up_first_view_s": [r(x["first_view_s"]) for x in m["warm"]],
            "warm_up_own_tiles_s": [r(x["own_tiles_s"]) for x in m["warm"]],
            "warm_up_websocket_s": [r(x["websocket_s"]) for x in m["warm"]],
            "closed": m["closed"],
            "recolour_s": round(rec_med, 4), "recolour_worst_s": round(rec_max, 4),
            "recolour_all_s": [round(t, 4) for t in times], "recolour_cpu_s": round(statistics.median(m["cpu"]), 4),
            "recolour_first_alone_s": round(statistics.median(m["alone_wall"]), 4),
            "recolour_first_alone_cpu_s": round(statistics.median(m["alone_cpu"]), 4),
            "rss_start_mib": round(m["rss_start"]), "rss_first_client_mib": round(rss_first),
            "rss_all_connected_mib": round(m["rss_all"]), "server_rss_mib": round(peak),
            "rss_after_leave_mib": round(rss_after), "sessions_dropped_s": round(m["leave_s"], 2),
            "load_average_1_5_15_connected": [round(x, 2) for x in m["load"]],
            "ratios": {"first_view_worst": round(worst / 5.0, 3), "recolour_median": round(rec_med / 0.3, 3),
                       "recolour_worst": round(rec_max / 0.3, 3), "server_rss": round(peak / 4096, 3),
                       "rss_after_leave": round((rss_after - rss_first) / 150, 3),
                       "recolour_all_connected_to_first_alone": round(
                           rec_med / max(statistics.median(m["alone_wall"]), 1e-9), 2)},
            "goals": {"first_view_s": 5.0, "recolour_s": 0.3, "server_rss_mib": 4096,
                      "rss_after_leave_mib": "rss_first_client_mib + 150"},
            "ok": worst <= 5.0 and rec_max <= 0.3 and peak <= 4096 and rss_after <= rss_first + 150}


def _covers(pyramid, tile, lx: float, ly: float) -> bool:
    x0, y0, x1, y1 = pyramid.tile_bounds_local(*tile)
    return x0 <= lx <= x1 and y0 <= ly <= y1


_BIG_ORTHO = """
import os
import sys
import numpy as np
import rasterio
from rasterio.enums import Resampling
from rasterio.transform import from_origin
from gisslip.testing import SCENE_CRS
path, n, res, levels = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
half = n * res / 2
profile = dict(driver="GTiff", width=n, height=n, count=1, dtype="uint8", crs=SCENE_CRS.to_wkt(),
               transform=from_origin(-half, half, res, res), nodata=0, tiled=True, blockxsize=512, blockysize=512,
               BIGTIFF="YES")
rng = np.random.default_rng(23)
i = np.arange(n)
a = (60 * np.sin(i * res / 9) + rng.integers(-20, 21, n)).astype(np.int16)
b = (50 * np.cos(i * res / 13) + rng.integers(-20, 21, n)).astype(np.int16)
tmp = path + ".part"
with rasterio.open(tmp, "w", **profile) as ds:
    ds.scales, ds.offsets = (0.0002,), (0.0,)
    for r0 in range(0, n, 1024):
        rows = slice(r0, min(n, r0 + 1024))
        z = np.clip(128 + a[None, :] + b[rows, None], 1, 255).astype(np.uint8)
        ds.write(z[None], window=((r0, rows.stop), (0, n)))
with rasterio.open(tmp, "r+") as ds:
    ds.build_overviews([2 ** k for k in range(1, levels + 1)], Resampling.average)
os.replace(tmp, path)
"""


def _cached_ortho(n: int, res: float, levels: int) -> tuple[Path, float]:
    """The benchmark's orthoimage (``n`` x ``n`` uint8 at ``res`` m, DN scaled to I/F, CORE_NULL 0,
    tiled 512, overviews 2..2**levels), written once by a child process into the user cache
    (``~/.cache/gisslip/bench/``) and reused by later runs; (path, seconds spent writing it)."""
    import subprocess

    from gisslip.viewer.tiles import default_cache_root

    path = default_cache_root().parent / "bench" / f"ortho_{n}_{res:g}m_v1.tif"
    if path.exists():
        return path, 0.0
    path.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", _BIG_ORTHO, str(path), str(n), str(res), str(levels)], check=True)
    return path, time.perf_counter() - t0


def _move(viewer, x: float, y: float, above: float = 60.0) -> tuple[dict, tuple[int, int, int] | None]:
    z = float(viewer.dtm.sample([[x, y]])[0]) - viewer.grid.origin[2]
    lx, ly = viewer.grid.to_local(x, y)
    out = viewer.update_lod((float(lx), float(ly), z + above))
    under = [t for t in out["tiles"] if _covers(viewer.pyramid, t, float(lx), float(ly))]
    return out, (under[0] if under else None)


def _texture_check(viewer, tile) -> dict:
    """The texture under the camera against the ortho's own pixels (read with rasterio)."""
    import numpy as np
    import rasterio
    from rasterio.windows import Window

    from gisslip.viewer.ortho_tiles import decode_png

    tex = viewer.tile_texture(viewer.tiles.get(tile))
    col, row, width, height = tex.window
    with rasterio.open(viewer.rasters["ortho"].path) as ds:
        dn = ds.read(1, window=Window(col, row, width, height))
    grey = viewer.drapes["ortho"].style.colorize(dn.astype(float))[..., 0]
    grey[dn == 0] = 150
    return {"texture_shape": list(tex.shape), "texture_pixel_m": tex.pixel_m, "decimation": tex.decimation,
            "pixels_equal_ortho": bool(np.array_equal(decode_png(tex.png), grey))}


def _ortho_scene(tmp: Path) -> tuple[Path, Path, float, float]:
    """The 10^8-cell scene with the cached 0.25 m orthoimage: (folder, ortho, seconds writing
    the DTM, seconds writing the ortho (0 when cached))."""
    from gisslip.scene import write_manifest

    t0 = time.perf_counter()
    (tmp / "ortho").mkdir()
    folder = _big_scene(tmp / "ortho")
    t_write = time.perf_counter() - t0
    ortho, t_ortho = _cached_ortho(40_000, 0.25, 7)
    (folder / "ortho.tif").symlink_to(ortho)
    write_manifest(folder, {"dtm": {"plugin": "hirise_dtm", "path": "dtm.tif"},
                            "ortho": {"plugin": "hirise_ortho", "path": "ortho.tif"},
                            "themis_ti": {"plugin": "themis_ti", "path": "themis_ti.tif"}},
                   name="synthetic 10k DTM + 0.25 m ortho")
    return folder, ortho, t_write, t_ortho


def _first_view_without_ortho(folder: Path, model, cache: Path) -> float:
    """Same-run baseline: the first view of the scene without the ortho (vertex colours, the TI drape)."""
    from gisslip.scene import Scene
    from gisslip.viewer import Viewer

    scene = Scene.open(folder)
    plain = Scene.from_layers({k: v for k, v in scene.layers.items() if k != "ortho"}, scene.crs, name="no ortho")
    t0 = time.perf_counter()
    base_viewer = Viewer(plain, model=model, tile_cache=cache).start()
    try:
        _receive_scene(base_viewer.url)
        return time.perf_counter() - t0
    finally:
        base_viewer.stop()


def bench_lod_ortho(tmp: Path) -> dict:
    """The 10^8-cell DTM of :func:`bench_lod` with a 0.25 m orthoimage over it (16 pixels per
    DTM cell, 40,000 x 40,000 = 1.6e9 pixels, cached between runs), draped as tile textures."""
    from gisslip.scene import Scene
    from gisslip.viewer import Viewer
    from gisslip.viewer._synthetic import fit_model

    folder, ortho, t_write, t_ortho = _ortho_scene(tmp)
    cache, model = tmp / "tiles_ortho", fit_model()
    t0 = time.perf_counter()
    Viewer(Scene.open(folder), model=model, tile_cache=cache).start().stop()
    t_build = time.perf_counter() - t0
    base_first_view = _first_view_without_ortho(folder, model, cache)
    t0, c0 = time.perf_counter(), time.thread_time()
    viewer = Viewer(Scene.open(folder), model=model, tile_cache=cache).start()
    try:
        t_start, cpu_start = time.perf_counter() - t0, time.thread_time() - c0
        t_recv, nbytes = _receive_scene(viewer.url)
        first_view = time.perf_counter() - t0
        first = viewer.visible_tiles()
        textured = sum(viewer.tile_texture(viewer.tiles.get(t)) is not None for t in first)
        moves = [_move(viewer, x, y) for x, y in ((1234.0, -2345.0), (-3100.0, 2700.0), (2900.0, 3300.0))]
        check = _texture_check(viewer, moves[-1][1])
        # same-run baseline: a move with a vertex-colour drape (the coarse TI raster)
        viewer.drape_key = "themis_ti"
        base, _ = _move(viewer, -1500.0, -3900.0)
        viewer.drape_key = "ortho"
        with viewer.lock:
            tex_bytes = sum(len(tx.png) for d in viewer.tiles.prepared.values() for tx in d.textures.values())
        rss, peak = _rss_mib()
        full = [m["finest_seconds"] for m, _ in moves]
        o = viewer.rasters["ortho"]
        out = {"dtm_shape": list(viewer.dtm.shape), "dtm_cell_m": float(viewer.dtm.res[0]),
               "ortho_shape": list(o.shape), "ortho_pixel_m": float(o.res[0]),
               "ortho_pixels": int(o.shape[0]) * int(o.shape[1]), "ortho_file_bytes": ortho.stat().st_size,
               "ortho_pixels_per_dtm_cell": round((viewer.dtm.res[0] / o.res[0]) ** 2, 3),
               "write_dtm_s": round(t_write, 2), "write_ortho_s": round(t_ortho, 2), "ortho_cached": t_ortho == 0.0,
               "pyramid_build_s": round(t_build, 2), "start_s": round(t_start, 3), "client_replay_s": round(t_recv, 3),
               "first_view_s": round(first_view, 3), "bytes_sent": nbytes, "first_view_tiles": len(first),
               "first_view_textured_tiles": textured, "baseline_vertex_colour_first_view_s": round(base_first_view, 3),
               "start_cpu_s": round(cpu_start, 3),
               "move_full_res_s": round(max(full), 3), "move_full_res_all_s": [round(f, 3) for f in full],
               "move_full_res_cpu_s": [round(m["finest_cpu_seconds"], 3) for m, _ in moves],
               "move_all_tiles_cpu_s": [round(m["cpu_seconds"], 3) for m, _ in moves],
               "baseline_vertex_colour_move_full_res_cpu_s": round(base["finest_cpu_seconds"], 3),
               "move_all_tiles_s": [round(m["seconds"], 3) for m, _ in moves],
               "move_tiles_added": [len(m["added"]) for m, _ in moves],
               "level_under_camera": [u[0] if u else None for _, u in moves], "under_camera": check,
               "baseline_vertex_colour_move_full_res_s": round(base["finest_seconds"], 3),
               "texture_bytes_cached": tex_bytes, "tiles_cached": len(viewer.tiles.prepared),
               "rss_mib": round(rss), "peak_rss_mib": round(peak),
               "timings": {k: round(v, 3) for k, v in viewer.timings.items() if k.endswith("_s")},
               "goals": {"first_view_s": 3.0, "move_full_res_s": 1.0, "peak_rss_mib": 2048},
               "load_average_1_5_15": [round(x, 2) for x in os.getloadavg()]}
        out["ratios_to_goal"] = {k: round(out[k] / v, 3) for k, v in out["goals"].items()}
        out["ratio_move_textured_to_vertex_colour"] = round(max(full) / max(base["finest_seconds"], 1e-9), 2)
        out["ratio_first_view_textured_to_vertex_colour"] = round(first_view / base_first_view, 2)
        out["ok"] = (all(r <= 1.0 for r in out["ratios_to_goal"].values()) and check["pixels_equal_ortho"]
                     and check["decimation"] == 1 and all(u == 0 for u in out["level_under_camera"]))
        return out
    finally:
        viewer.stop()


def main_ortho() -> int:
    """``bench_viewer.py --ortho``: only :func:`bench_lod_ortho` (its own process, so its peak RSS
    is its own), written to ``benchmarks/results/bench_viewer_ortho.json``."""
    with tempfile.TemporaryDirectory(prefix="bench_viewer_ortho_") as tmp:
        r = bench_lod_ortho(Path(tmp))
    print(f"ortho drape, {r['ortho_shape'][1]:,} x {r['ortho_shape'][0]:,} ortho at {r['ortho_pixel_m']:g} m over a "
          f"{r['dtm_shape'][1]:,} x {r['dtm_shape'][0]:,} DTM: first view {r['first_view_s']:.2f} s (goal <= 3 s, "
          f"{r['first_view_textured_tiles']}/{r['first_view_tiles']} tiles textured); full-resolution drape under the "
          f"camera after a move {r['move_full_res_s']:.2f} s (goal <= 1 s; {r['under_camera']}); peak RSS "
          f"{r['peak_rss_mib']} MiB (goal <= 2048)")
    print(f"wrote {write_results('bench_viewer_ortho', r).relative_to(ROOT)}")
    return 0


CASES = ("start", "sample_recolour", "recolour", "lod", "browsers")


def _print(name: str, r: dict) -> None:
    if name == "start":
        print(f"start -> scene received: {r['start_to_scene_s']:.2f} s (goal <= 5 s; {r['scene']}, "
              f"{r['vertices']:,} vertices, {r['triangles']:,} triangles, {r['bytes_sent'] / 1e6:.1f} MB)")
    elif name == "sample_recolour":
        print(f"recolour for a new slip limit, {r['scene']} ({r['vertices']:,} vertices): "
              f"{r['recolour_s'] * 1000:.0f} ms (P(exceed) {r['p_exceed_s'] * 1000:.0f} ms, "
              f"with the colours {r['p_exceed_and_colours_s'] * 1000:.0f} ms; same-run baseline of the "
              f"colours by colorize {r['colours_by_colorize_s'] * 1000:.0f} ms)")
    elif name == "recolour":
        print(f"recolour for a new slip limit, 1M vertices: {r['recolour_1m_s'] * 1000:.0f} ms (goal <= 200 ms; "
              f"P(exceed) {r['p_exceed_s'] * 1000:.0f} ms, with the colours "
              f"{r['p_exceed_and_colours_s'] * 1000:.0f} ms, GLB {r['glb_bytes'] / 1e6:.0f} MB)")
    elif name == "lod":
        print(f"level of detail, {r['dtm_shape'][1]:,} x {r['dtm_shape'][0]:,} DTM at {r['dtm_cell_m']:g} m: "
              f"pyramid built in {r['pyramid_build_s']:.1f} s (once); first view {r['first_view_s']:.2f} s "
              f"(goal <= 3 s, {r['first_view_tiles']} tiles); camera moved: full-resolution tiles in "
              f"{r['move_full_res_s']:.2f} s (goal <= 1 s, level under the camera {r['level_under_camera']}); "
              f"recolour of {r['visible_tiles']} visible tiles ({r['visible_vertices']:,} vertices) "
              f"{r['recolour_visible_s'] * 1000:.0f} ms (goal <= 200 ms); peak RSS {r['peak_rss_mib']} MiB "
              f"(goal <= 2048)")
    elif name == "browsers":
        print(f"{r['pages']} browsers one after another, a panel each, 10^8-cell scene: first view (terrain drawn) "
              f"worst {r['first_view_worst_s']:.2f} s, median {r['first_view_median_s']:.2f} s (goal <= 5 s); own "
              f"{r['tiles_per_own_view']} tiles received worst {r['own_tiles_worst_s']:.2f} s; warm-up page (cold, "
              f"HTTP cache, code cache) {r['warm_up_first_view_s']} s; recolour with all connected median "
              f"{r['recolour_s'] * 1000:.0f} ms (CPU {r['recolour_cpu_s'] * 1000:.0f} ms), "
              f"worst {r['recolour_worst_s'] * 1000:.0f} ms (goal <= 300 ms; first client alone "
              f"{r['recolour_first_alone_s'] * 1000:.0f} ms); server RSS {r['server_rss_mib']} MiB (goal <= 4096); "
              f"after they left {r['rss_after_leave_mib']} MiB (goal <= first client's {r['rss_first_client_mib']} "
              f"+ 150); load average {r['load_average_1_5_15_connected']}")


def _ok(name: str, r: dict) -> bool:
    if name == "start":
        return r["start_to_scene_s"] <= 5.0
    if name in ("recolour",):
        return r["recolour_1m_s"] <= 0.2
    if name == "sample_recolour":
        return r["recolour_s"] <= 0.2
    if name == "lod":
        return all(r[k] <= v for k, v in r["goals"].items()) and r["level_under_camera"] == 0
    return bool(r["ok"])


def main(argv: list[str]) -> int:
    cases = argv or list(CASES)
    unknown = [c for c in cases if c not in CASES]
    if unknown:
        print(f"bench_viewer: unknown case(s) {unknown}; expected some of {list(CASES)}", file=sys.stderr)
        return 2
    from _common import RESULTS

    previous = RESULTS / "bench_viewer.json"
    result = json.loads(previous.read_text()) if argv and previous.exists() else {}
    keep = os.environ.get("BENCH_VIEWER_KEEP")  # a folder keeping the 10^8-cell scene between runs
    with tempfile.TemporaryDirectory(prefix="bench_viewer_") as tmp:
        big = BigScene(Path(keep) if keep else Path(tmp))
        big.tmp.mkdir(parents=True, exist_ok=True)
        run = {"start": lambda: bench_start(Path(tmp)), "sample_recolour": lambda: bench_sample_recolour(Path(tmp)),
               "recolour": lambda: bench_recolour(Path(tmp)), "lod": lambda: bench_lod(big),
               "browsers": lambda: bench_browsers(big, int(os.environ.get("BENCH_VIEWER_PAGES", "20")))}
        for name in cases:
            result[name] = run[name]()
            _print(name, result[name])
    result["load_average_1_5_15"] = [round(x, 2) for x in os.getloadavg()]
    result["ok"] = all(_ok(name, result[name]) for name in CASES if name in result)
    print(f"wrote {write_results('bench_viewer', result).relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    if {"-h", "--help"} & set(sys.argv[1:]):
        print(__doc__)
        sys.exit(0)
    sys.exit(main_ortho() if "--ortho" in sys.argv[1:] else main(sys.argv[1:]))
