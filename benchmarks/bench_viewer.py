"""Viewer benchmark: start -> full scene received by a client, and recolouring for a new slip limit.

1. ``start_to_scene_s``: from ``Viewer(...).start()`` to a fresh websocket client (speaking
   viser's protocol) having received the whole scene replay: terrain, drape, every layer, GUI.
   The sample scene (``sample_data/``) with the run's model when present, else a synthetic
   scene of a similar size (2000 x 2000 DTM at 1 m, ortho, classes, TI, traverse, drives,
   footprints). Goal <= 5 s.
2. ``recolour_1m_s``: a 1000 x 1000 DTM drawn at full resolution (1,000,000 vertices,
   1,996,002 triangles), the live P(slip > limit) drape shown; the time of
   ``Viewer.set_slip_limit`` (P(exceed) at every vertex from the model's closed form, colours
   through ``Style.colorize``, relief shading, the GLB with the cached geometry, the message
   queued), median of 7 limits. Goal <= 200 ms.

Prints a summary and writes ``benchmarks/results/bench_viewer.json``.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

from _common import write_results  # noqa: E402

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
                except Exception as exc:  # a stale run folder: benchmark the scene alone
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
                "triangles": int(len(viewer._faces)), "dtm_shape": list(g.source_shape), "decimation_step": g.step,
                "timings": {k: round(v, 3) for k, v in viewer.timings.items() if k.endswith("_s")},
                "goal_s": 5.0}
    finally:
        viewer.stop()


def bench_recolour(tmp: Path) -> dict:
    from gisslip.scene import Scene
    from gisslip.viewer import Viewer
    from gisslip.viewer._synthetic import fit_model, make_scene
    from gisslip.viewer.app import LIVE_PEXC

    folder = make_scene(tmp / "scene_1000", size=1000, res=1.0, n_footprints=50)
    viewer = Viewer(Scene.open(folder), model=fit_model(), triangle_budget=2_000_000).start()
    try:
        assert viewer.grid.n_vertices == 1_000_000, viewer.grid.n_vertices
        viewer.gui.drape.value = LIVE_PEXC
        times, compute = [], []
        for limit in (10, 15, 20, 25, 30, 35, 40):
            times.append(viewer.set_slip_limit(float(limit)))
            t0 = time.perf_counter()
            viewer.drapes[LIVE_PEXC].rgba()
            compute.append(time.perf_counter() - t0)
        return {"vertices": viewer.grid.n_vertices, "triangles": int(len(viewer._faces)),
                "recolour_1m_s": round(statistics.median(times), 4), "recolour_all_s": [round(t, 4) for t in times],
                "p_exceed_and_colorize_s": round(statistics.median(compute), 4),
                "glb_bytes": len(viewer.nodes["terrain"].glb_data), "goal_s": 0.2}
    finally:
        viewer.stop()


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="bench_viewer_") as tmp:
        start = bench_start(Path(tmp))
        print(f"start -> scene received: {start['start_to_scene_s']:.2f} s (goal <= 5 s; {start['scene']}, "
              f"{start['vertices']:,} vertices, {start['triangles']:,} triangles, {start['bytes_sent'] / 1e6:.1f} MB)")
        rec = bench_recolour(Path(tmp))
        print(f"recolour for a new slip limit, 1M vertices: {rec['recolour_1m_s'] * 1000:.0f} ms (goal <= 200 ms; "
              f"P(exceed) + colours {rec['p_exceed_and_colorize_s'] * 1000:.0f} ms, GLB {rec['glb_bytes'] / 1e6:.0f} MB)")
    result = {"start": start, "recolour": rec,
              "ok": start["start_to_scene_s"] <= 5.0 and rec["recolour_1m_s"] <= 0.2}
    print(f"wrote {write_results('bench_viewer', result).relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
