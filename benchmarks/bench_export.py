"""Benchmark the GeoPackage export: the demo run's export, and a synthetic scaling case.

1. The demo run (the target of issue 15: <= 5 s, or <= 20 % of the demo's total, whichever
   is larger): ``gisslip demo --no-viewer`` makes a run folder (or ``--run DIR`` reuses one),
   then its export (:func:`gisslip.export.export_run`, the same call the demo's export step
   makes) runs ``--repeat`` times, each in a fresh process: wall time, CPU time and peak
   RSS (VmHWM) of the export alone. The demo's total is the sum of its step timings in
   ``run.json`` with the measured export in place of the recorded one. Baseline: the
   export before issue 15, 14 s on a quiet machine (13.8 s measured here). The same export
   with overviews on every raster (``overview_min_size=0``, as the export before issue 15
   built them; by default only rasters over 2048 cells on a side get them) is measured too,
   and with ``--compare-with SRC`` (another checkout's source folder) the same exports by
   that code, interleaved with these, for a ratio taken under the same load.
2. Synthetic scaling: 100,000 GTS footprints and a 4096 x 4096 Float32 raster (which gets
   overviews), exported in a fresh process; the tracemalloc peak comes from a second,
   untimed run, since tracemalloc slows allocation-heavy code several-fold.

Run ``python benchmarks/bench_export.py`` (``make bench``); ``--only demo`` or ``--only
synthetic`` for one part. The machine's load average is recorded beside the figures (the
machine is shared). Results are printed and written to ``benchmarks/results/bench_export.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

from _common import peak_rss_mib, write_results  # noqa: E402

N_FOOTPRINTS = 100_000
RASTER_SIZE = 4096
#: The export of the demo run before issue 15 (quiet machine), seconds.
BASELINE_DEMO_EXPORT_S = 13.8


def make(folder: Path) -> None:
    import geopandas as gpd
    import numpy as np
    import shapely
    from rasterio.transform import from_origin

    from gisslip.raster_io import write_raster
    from gisslip.testing import SCENE_CRS
    from gisslip.vector_io import write_vector

    rng = np.random.default_rng(0)
    n = N_FOOTPRINTS
    cx, cy = rng.uniform(-2000, 2000, (2, n))
    fp = gpd.GeoDataFrame({
        "footprint_id": np.arange(n), "sol": rng.integers(0, 4000, n), "pose_id": np.arange(n),
        "ltst_start_h": rng.uniform(5, 6, n), "ltst_end_h": rng.uniform(13, 14, n),
        "terrain_class": rng.integers(1, 7, n), "ti": rng.uniform(20, 700, n), "albedo": rng.uniform(0.1, 0.3, n),
        "ti_low": rng.uniform(10, 20, n), "ti_high": rng.uniform(700, 800, n), "rms_k": rng.uniform(0.2, 2, n)},
        geometry=shapely.buffer(shapely.points(cx, cy), 5.6, quad_segs=8), crs=SCENE_CRS)
    write_vector(fp, folder / "footprints.gpkg", layer="gts_footprints")
    size = RASTER_SIZE
    y, x = np.mgrid[0:size, 0:size].astype(np.float32)
    dtm = (-4500 + 0.01 * x - 0.02 * y + 3 * np.sin(x / 50) * np.cos(y / 70)).astype(np.float32)
    dtm[:100, :100] = -3.4e38
    write_raster(folder / "dtm.tif", dtm, transform=from_origin(-size / 2, size / 2, 1.0, 1.0), crs=SCENE_CRS,
                 nodata=-3.4e38, plugin="hirise_dtm")


def export(folder: Path, what: str, trace: bool) -> dict:
    from gisslip.export import export_layers
    from gisslip.layer import get_plugin

    layers = {}
    if what in ("footprints", "both"):
        layers["gts_footprints"] = get_plugin("gts_footprints").open(folder / "footprints.gpkg")
    if what in ("raster", "both"):
        layers["dtm"] = get_plugin("hirise_dtm").open(folder / "dtm.tif")
    out = folder / f"bench_{what}.gpkg"
    rss_before_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    if trace:  # tracemalloc slows allocation-heavy code several-fold: a separate run, not timed
        tracemalloc.start()
    t0 = time.perf_counter()
    result = export_layers(layers, out)
    seconds = time.perf_counter() - t0
    doc = {"what": what, "gpkg_mb": round(out.stat().st_size / 1e6, 1), "tables": result.names}
    if trace:
        doc["tracemalloc_peak_mb"] = round(tracemalloc.get_traced_memory()[1] / 2**20, 1)
        tracemalloc.stop()
    else:
        doc["seconds"] = round(seconds, 2)
        doc["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
        doc["rss_after_opening_layers_mb"] = round(rss_before_kb / 1024, 1)
    return doc


def export_demo_run(run_dir: Path, out: Path, overview_min_size: int | None = None) -> dict:
    """One export of a run folder in this (fresh) process: wall, CPU, peak RSS."""
    import geopandas  # noqa: F401  (imports are not the export's time)
    import matplotlib  # noqa: F401
    import rasterio  # noqa: F401

    from gisslip.export import OVERVIEW_MIN_SIZE, export_run

    r0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
    min_size = OVERVIEW_MIN_SIZE if overview_min_size is None else overview_min_size
    result = export_run(run_dir, out, record=False, overview_min_size=min_size)
    seconds = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    return {"seconds": round(seconds, 2), "cpu_s": round(r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime, 2),
            "peak_rss_mib": round(peak_rss_mib(), 1), "tables": len(result.tables),
            "gpkg_mb": round(out.stat().st_size / 1e6, 1), "load_avg_1min": round(os.getloadavg()[0], 2)}


def _export_once(run_dir: Path, out: Path, env: dict, overview_min_size: int | None, src: Path | None) -> dict:
    """One export in a fresh process; ``src``: by that checkout, through its own ``.venv``
    (an editable install's finder comes before ``PYTHONPATH``) or else with its ``gisslip``
    on the path."""
    python = sys.executable
    if src is not None and (Path(src) / ".venv" / "bin" / "python").exists():
        python = str(Path(src) / ".venv" / "bin" / "python")
    elif src is not None:
        env = dict(env, PYTHONPATH=str(src))
    extra = [] if overview_min_size is None else ["--overview-min-size", str(overview_min_size)]
    out_run = subprocess.run([python, __file__, "--export-run", str(run_dir), "--out", str(out), *extra],
                             check=True, env=env, capture_output=True, text=True)
    return json.loads(out_run.stdout.strip().splitlines()[-1])


def _median(runs: list[dict], key: str = "seconds") -> float:
    return sorted(r[key] for r in runs)[len(runs) // 2]


def bench_demo(run_dir: Path | None, repeat: int, env: dict, compare_with: Path | None = None) -> dict:
    cases = {"default": None, "all_overviews": 0}
    codes = {"this": None} if compare_with is None else {"this": None, "compared": compare_with}
    with tempfile.TemporaryDirectory(prefix="bench_export_demo_") as tmp:
        made_s = None
        if run_dir is None:
            run_dir = Path(tmp) / "run"
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "gisslip.cli", "demo", "--no-viewer", "--out", str(run_dir)],
                           check=True, env=env, capture_output=True)
            made_s = round(time.perf_counter() - t0, 1)
        runs: dict[str, dict[str, list[dict]]] = {code: {case: [] for case in cases} for code in codes}
        for _ in range(repeat):  # interleaved, so that every case sees the same load
            for code, src in codes.items():
                for case, min_size in cases.items():
                    runs[code][case].append(_export_once(run_dir, Path(tmp) / f"{code}_{case}.gpkg", env, min_size,
                                                         src))
        timings = json.loads((run_dir / "run.json").read_text()).get("timings_s", {})
    mine = runs["this"]["default"]
    median = _median(mine)
    others = sum(v for k, v in timings.items() if k != "export")
    total = others + median
    target = max(5.0, 0.2 * total)
    doc = {"runs": runs, "export_s_median": median, "export_s_best": min(r["seconds"] for r in mine),
           "export_cpu_s_median": _median(mine, "cpu_s"),
           "export_all_overviews_s_median": _median(runs["this"]["all_overviews"]),
           "export_all_overviews_cpu_s_median": _median(runs["this"]["all_overviews"], "cpu_s"),
           "demo_steps_s": timings, "demo_total_s": round(total, 2), "export_share": round(median / total, 3),
           "target_s": round(target, 2), "meets_target": median <= target,
           "ratio_vs_baseline": round(median / BASELINE_DEMO_EXPORT_S, 3),
           "baseline_s": BASELINE_DEMO_EXPORT_S, "demo_made_in_s": made_s,
           "load_avg_1min": [r["load_avg_1min"] for r in mine]}
    print(f"demo export: median {median:.2f} s (best {doc['export_s_best']:.2f} s, "
          f"CPU {doc['export_cpu_s_median']:.2f} s, "
          f"peak RSS {max(r['peak_rss_mib'] for r in mine):.0f} MiB) of a {total:.1f} s demo = "
          f"{100 * median / total:.0f} %; target {target:.1f} s: {'met' if doc['meets_target'] else 'NOT met'}; "
          f"{doc['ratio_vs_baseline']:.2f} x the {BASELINE_DEMO_EXPORT_S} s baseline; with overviews on every raster "
          f"{doc['export_all_overviews_s_median']:.2f} s (CPU {doc['export_all_overviews_cpu_s_median']:.2f} s) "
          f"(load average {', '.join(str(x) for x in doc['load_avg_1min'])})")
    if compare_with is not None:
        for case in cases:
            theirs, ours = runs["compared"][case], runs["this"][case]
            doc[f"compared_{case}"] = {"seconds_median": _median(theirs), "cpu_s_median": _median(theirs, "cpu_s"),
                                       "wall_ratio": round(_median(ours) / _median(theirs), 3),
                                       "cpu_ratio": round(_median(ours, "cpu_s") / _median(theirs, "cpu_s"), 3)}
            c = doc[f"compared_{case}"]
            print(f"  {case}: {compare_with} {c['seconds_median']:.2f} s (CPU {c['cpu_s_median']:.2f} s) -> "
                  f"{_median(ours):.2f} s (CPU {_median(ours, 'cpu_s'):.2f} s): wall {c['wall_ratio']:.2f}x, "
                  f"CPU {c['cpu_ratio']:.2f}x")
    return doc


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", type=Path, help="reuse this demo run folder instead of making one")
    p.add_argument("--repeat", type=int, default=3, help="exports of the demo run (median reported)")
    p.add_argument("--only", choices=("demo", "synthetic"), help="run one part only")
    p.add_argument("--compare-with", type=Path, metavar="SRC",
                   help="also time the demo export by another checkout's source folder (its gisslip package)")
    p.add_argument("--overview-min-size", type=int, help=argparse.SUPPRESS)
    p.add_argument("--make", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--export", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--export-run", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--what", default="both", help=argparse.SUPPRESS)
    p.add_argument("--trace", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.make:
        make(args.make)
        return 0
    if args.export:
        print(json.dumps(export(args.export, args.what, args.trace)))
        return 0
    if args.export_run:
        print(json.dumps(export_demo_run(args.export_run, args.out, args.overview_min_size)))
        return 0
    env = dict(os.environ, GISSLIP_PROGRESS="0")
    import platform

    doc = {"benchmark": "bench_export",
           "machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "platform": platform.platform()}}
    if args.only in (None, "demo"):
        doc["demo"] = bench_demo(args.run, args.repeat, env, args.compare_with)
    if args.only in (None, "synthetic"):
        doc["synthetic"] = bench_synthetic(env)
    print(f"written {write_results('bench_export', doc)}")
    return 0


def bench_synthetic(env: dict) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench_export_") as tmp:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, __file__, "--make", tmp], check=True, env=env)
        make_s = time.perf_counter() - t0
        runs = []
        for what in ("footprints", "raster", "both"):
            r = {}
            for extra in ([], ["--trace"]):
                out = subprocess.run([sys.executable, __file__, "--export", tmp, "--what", what, *extra], check=True,
                                     env=env, capture_output=True, text=True)
                r.update(json.loads(out.stdout.strip().splitlines()[-1]))
            runs.append(r)
            print(f"export {what:<10} {r['seconds']:7.2f} s   peak RSS {r['peak_rss_mb']:7.1f} MB "
                  f"(after opening the layers {r['rss_after_opening_layers_mb']:.1f} MB)   "
                  f"tracemalloc peak {r['tracemalloc_peak_mb']:7.1f} MB   GeoPackage {r['gpkg_mb']:6.1f} MB")
    return {"n_footprints": N_FOOTPRINTS, "raster": [RASTER_SIZE, RASTER_SIZE, "float32"], "overviews": True,
            "data_generation_s": round(make_s, 1), "runs": runs}


if __name__ == "__main__":
    sys.exit(main())
