"""Benchmark the daily loop (issue 27): a run updated with new sols against a fresh run of the same scene.

The sample is cut before a sol (``--cut``, default 983: the sols 983-997 bring 2 footprints,
8 drives in sand and 6 on rock, so the slip model is refitted; with ``--products-only`` only
their poses, footprints and GTS series, as the REMS products come before the drives) and
run; the sols then arrive
in the cut's tables and ``gisslip run`` updates the same run folder; a fresh run of the
whole scene, in another folder, is the baseline, and its outputs must equal the update's
(fits, training table, Table II, models, every map's pixels, the GeoPackage table by table but
its metadata records, whose run index differs; the GeoPackages streamed a batch of rows at a
time, :func:`gisslip.testing.geopackage_differences`, as two 4.75 GB files at scale do not fit
in memory side by side). Each ``gisslip run`` is a fresh
process, as a planner's command is; the thermal lookup tables' cache is warm for all three
(the first run fills it).

``--scale`` runs the same on the 1.24e8-cell scene of ``bench_run_scale.py`` (the sample
with a 0.25 m DTM): minutes and several GB; check ``free -g`` and ``pgrep -af bench_`` first.

Each step of the update is reported with its wall and CPU time (``run.json``'s ``seconds`` and
``cpu_s``), and each run's CPU time: on a loaded machine the CPU time is the steadier figure;
``outside_steps_s`` is what no step holds (start-up: imports, the scene opened and hashed; the
update's record; the STAC catalog). ``--profile PROF`` runs the update under cProfile.

Goals: the sample's update <= 8 s; at scale the default map (``riskmap_gts_worst.tif``, the
viewer's first) in place <= 30 s after the update starts and the whole update <= 3 minutes.

Run: ``.venv/bin/python benchmarks/bench_daily.py [--cut SOL] [--scale] [--keep DIR] [--profile PROF]``
(writes benchmarks/results/bench_daily[_scale].json).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from _common import write_results  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
GOAL_SAMPLE_S, GOAL_SCALE_DEFAULT_MAP_S, GOAL_SCALE_S = 8.0, 30.0, 180.0


def _run(scene: Path, out: Path, env: dict, watch: Path | None = None, profile: Path | None = None) -> dict:
    """``gisslip run SCENE -o OUT`` in a fresh process: wall time, and when ``watch`` was last replaced
    (``profile``: under cProfile, its statistics written there)."""
    before = watch.stat().st_mtime_ns if watch is not None and watch.exists() else None
    seen: dict[str, float] = {}
    cpu0 = _children_cpu()
    t0 = time.perf_counter()
    profiler = ["-m", "cProfile", "-o", str(profile)] if profile is not None else []
    proc = subprocess.Popen([sys.executable, *profiler, "-m", "gisslip.cli", "run", str(scene), "-o", str(out)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    stop = threading.Event()

    def poll() -> None:  # when the default map is replaced, as a viewer polling the folder sees it
        while not stop.wait(0.05):
            if watch is not None and watch.exists() and watch.stat().st_mtime_ns != before and "map" not in seen:
                seen["map"] = time.perf_counter() - t0

    thread = threading.Thread(target=poll, daemon=True)
    thread.start()
    output, _ = proc.communicate()
    wall = time.perf_counter() - t0
    stop.set()
    thread.join()
    if proc.returncode != 0:
        print(output[-3000:])
        raise SystemExit(f"gisslip run failed (exit {proc.returncode})")
    index = json.loads((out / "run.json").read_text())
    outcomes = (index.get("last_update") or {}).get("steps") or {}
    steps = {n: 0.0 if outcomes.get(n) == "reused" else st.get("seconds")  # a reused step keeps its old record
             for n, st in index.get("steps", {}).items()}
    cpu = {n: 0.0 if outcomes.get(n) == "reused" else st.get("cpu_s") for n, st in index.get("steps", {}).items()}
    # what no step holds: start-up (imports, the scene opened and hashed), the update's record, the STAC catalog
    outside = wall - sum(v or 0.0 for v in steps.values())
    return {"wall_s": wall, "default_map_s": seen.get("map"), "steps_s": steps, "steps_cpu_s": cpu,
            "outside_steps_s": outside, "cpu_s": _children_cpu() - cpu0,
            "outside_steps_cpu_s": _children_cpu() - cpu0 - sum(v or 0.0 for v in cpu.values()), "outcomes": outcomes,
            "summary": (index.get("last_update") or {}).get("summary"), "generation": index.get("generation")}


def _children_cpu() -> float:
    """CPU seconds (user + system) of this benchmark's finished child processes (the ``gisslip run``s)."""
    t = os.times()
    return t.children_user + t.children_system


def compare(a: Path, b: Path) -> list[str]:
    """What differs between two run folders' results (empty: identical)."""
    import geopandas as gpd
    import numpy as np
    import pandas as pd
    import rasterio

    bad = []
    for name in ("footprints.gpkg", "footprints_ti.gpkg", "drives_matched.gpkg"):
        x, y = gpd.read_file(a / name), gpd.read_file(b / name)
        try:
            pd.testing.assert_frame_equal(pd.DataFrame(x.drop(columns="geometry")),
                                          pd.DataFrame(y.drop(columns="geometry")))
            if not x.geometry.geom_equals_exact(y.geometry, 0).all():
                bad.append(name)
        except AssertionError:
            bad.append(name)
    for name in ["training_table.csv", "gts_fits.csv", *(f"models/{p.name}" for p in (b / "models").glob("*.json"))]:
        if (a / name).read_bytes() != (b / name).read_bytes():
            bad.append(name)
    t2 = [json.loads((d / "table2.json").read_text()) for d in (a, b)]
    for d in t2:
        d["info"].pop("seconds", None), d["info"].pop("plot_seconds", None)
    if t2[0] != t2[1]:
        bad.append("table2.json")
    if (b / "gisslip_run.gpkg").exists():  # the GeoPackage, table by table (each folder's paths as one), streamed
        from gisslip.testing import geopackage_differences

        paths = tuple({str(d.resolve()): "RUN", str(d.parent.resolve()): "ROOT"} for d in (a, b))
        bad += [f"gisslip_run.gpkg:{t}" for t in geopackage_differences(a / "gisslip_run.gpkg", b / "gisslip_run.gpkg",
                                                                         (paths[0], paths[1]),
                                                                         ignore=("gpkg_metadata",))]
    for path in sorted(b.glob("riskmap*.tif")):
        with rasterio.open(a / path.name) as x, rasterio.open(path) as y:
            for _, win in y.block_windows(1):
                if not np.array_equal(x.read(window=win), y.read(window=win), equal_nan=True):
                    bad.append(path.name)
                    break
    return bad


def build(args: argparse.Namespace, root: Path) -> tuple[Path, Path]:
    """The full scene (the sample, or the sample at 0.25 m) and the cut beside it."""
    from gisslip.scene_sols import cut_scene

    full = root / "full"
    if args.scale:
        sys.path.insert(0, str(Path(__file__).parent))
        from bench_run_scale import build_scene

        full.mkdir(parents=True, exist_ok=True)
        if not (full / "dtm.tif").exists():
            build_scene(full)
    else:
        full = REPO / "sample_data"
    scene = root / "scene"
    shutil.rmtree(scene, ignore_errors=True)
    cut_scene(full, scene, args.cut)
    if args.no_export:  # the scene's own manifest, with the chain's export step off
        manifest = scene / "scene.toml"
        text = manifest.read_text()
        manifest.unlink()
        manifest.write_text(text + "\n[chain]\nexport = false\n")
    return full, scene


def main() -> dict:
    from gisslip.scene_sols import SOL_TABLES, cut_scene

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cut", type=int, default=983, help="the first sol that arrives in the update")
    parser.add_argument("--scale", action="store_true", help="the 1.24e8-cell scene of bench_run_scale.py")
    parser.add_argument("--products-only", action="store_true",
                        help="the new sols bring poses, footprints and series but no drives")
    parser.add_argument("--no-export", action="store_true",
                        help="leave the GeoPackage out (chain.export = false): at scale it is 5 GB a run")
    parser.add_argument("--keep", type=Path, help="build the scenes and runs in this folder (kept)")
    parser.add_argument("--profile", type=Path, metavar="PROF",
                        help="run the update under cProfile and write its statistics here (its times are then "
                             "the profiler's; the 20 costliest gisslip functions are printed)")
    args = parser.parse_args()
    root = args.keep or Path(tempfile.mkdtemp(prefix="gisslip_daily_"))
    root.mkdir(parents=True, exist_ok=True)
    for d in ("run", "fresh", "fresh_scene"):
        shutil.rmtree(root / d, ignore_errors=True)
    full, scene = build(args, root)
    env = {**os.environ, "GISSLIP_PROGRESS": "lines", "GISSLIP_CACHE": str(root / "cache")}
    default_map = root / "run" / "riskmap_gts_worst.tif"
    load = [os.getloadavg()[0]]
    first = _run(scene, root / "run", env)
    # the new sols arrive (with --products-only their REMS products, not yet their drives)
    arriving = ("poses", "gts_footprints", "gts_series") if args.products_only else SOL_TABLES
    cut_scene(full, scene, 10**6, tables=arriving)
    load.append(os.getloadavg()[0])
    update = _run(scene, root / "run", env, watch=default_map, profile=args.profile)
    shutil.copytree(scene, root / "fresh_scene", symlinks=True)
    load.append(os.getloadavg()[0])
    fresh = _run(root / "fresh_scene", root / "fresh", env, watch=root / "fresh" / "riskmap_gts_worst.tif")
    load.append(os.getloadavg()[0])
    differ = compare(root / "run", root / "fresh")
    goal = GOAL_SCALE_S if args.scale else GOAL_SAMPLE_S
    result = {"scene": "sample at 0.25 m (1.24e8 cells)" if args.scale else "sample (1.94e6 cells)", "cut": args.cut,
              "export": not args.no_export, "products_only": args.products_only,
              "first_run": first, "update": update, "fresh": fresh,
              "update_to_fresh": update["wall_s"] / fresh["wall_s"],
              "update_to_goal": update["wall_s"] / goal, "goal_update_s": goal, "identical_to_fresh": not differ,
              "differ": differ, "load_average_at_each_run": load, "cpu_count": os.cpu_count(),
              "profiled": args.profile is not None}
    if args.scale:
        result["goal_default_map_s"] = GOAL_SCALE_DEFAULT_MAP_S
    name = "bench_daily" + ("_scale" if args.scale else "") + ("_products" if args.products_only else "")
    write_results(name, result)
    print(f"{result['scene']}, sols from {args.cut} added")
    print(f"  first run (the cut) {first['wall_s']:.1f} s; update {update['wall_s']:.1f} s (goal {goal:.0f} s), "
          f"default map in place after {update['default_map_s'] or float('nan'):.1f} s; "
          f"fresh run {fresh['wall_s']:.1f} s "
          f"(update/fresh {result['update_to_fresh']:.2f})")
    print(f"  update: {update['summary']}; steps {update['outcomes']}")
    print(f"  update's steps, wall (s): {update['steps_s']}")
    print(f"  update's steps, CPU (s): {update['steps_cpu_s']}; the update's process {update['cpu_s']:.1f} s CPU, "
          f"the fresh run's {fresh['cpu_s']:.1f} s")
    print(f"  outside the steps: {update['outside_steps_s']:.1f} s wall, {update['outside_steps_cpu_s']:.1f} s CPU "
          "(start-up, the update's record, the STAC catalog)")
    print(f"  identical to the fresh run: {not differ} {differ or ''}; load average {load}")
    if args.profile is not None:
        import pstats

        pstats.Stats(str(args.profile)).sort_stats("cumulative").print_stats("gisslip", 20)
    if args.keep is None:
        shutil.rmtree(root, ignore_errors=True)
    return result


if __name__ == "__main__":
    main()
