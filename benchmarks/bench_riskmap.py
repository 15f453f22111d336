"""Benchmark of gisslip.riskmap: per-cell kernel, end to end at 1e7 and 1e8 cells, dask speed-up.

Run ``python benchmarks/bench_riskmap.py [--quick]``; results go to
``benchmarks/results/bench_riskmap.json`` (and a plot, ``bench_riskmap.png``) and a table is printed.

1. Kernel: slope and TI in; mean, std, P(exceed), expert and flags out, on 1e7 cells held in
   memory. gisslip's kernel (:func:`gisslip.riskmap.risk_kernel`) against a fused numba loop
   of the same closed form written here (one two-expert model, no class lookup: the
   "reference"), and the naive numpy closed form (:func:`gisslip.slip.closed_form.evaluate`).
2. End to end: a synthetic DTM (sinusoid hills plus hashed noise, 1 m cells) written block by
   block to a temporary tiled GeoTIFF (its generation is timed separately), a 20 m TI raster,
   and :func:`gisslip.riskmap.render` for the worst heading: DTM read, slope, TI resampled,
   kernel, every band (the five of the spec) compressed into tiles laid out as the COG's, and
   overview levels decimated from the same blocks (the "block pass"), then the COG's header
   and overviews put in front of the data (the "cog" step; goal: >= 8 M cells/s with it at
   1e8 cells). Each run is a fresh subprocess and its peak RSS is its own ``VmHWM``
   (``ru_maxrss`` would inherit the parent's peak across exec).
3. dask: a LocalCluster of 2 single-thread worker processes (as a remote cluster has: the
   workers compress and store their blocks, the client appends them; goal >= 1.6x) and of 2
   worker threads (as ``--scheduler local`` starts it) against one single-thread process, whole
   renders of the 1e8 case (``cog=False``), alternated ``--repeats`` times (default 3), the best
   of each; worker peak RSS from each worker's ``VmHWM``. Note the machine: 2 cores shared with
   other jobs, so parallel figures move with their load (the JSON records the load average).
4. ``--uncertainty`` (issue 24): after each of today's maps the same inputs rendered with
   ``uncertainty=True`` in a fresh process, the ratios of its speed and bytes to today's map of
   the same run, and the uncertainty kernel's compile time with an empty numba cache.
   ``--no-dask --sizes 1e7`` runs only that (results in ``bench_riskmap_uncertainty.json``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _common  # noqa: E402 - benchmarks/ is the script's directory
import numba
import numpy as np
from _common import peak_rss_mib, write_results  # noqa: E402

HERE = Path(__file__).resolve().parent
RESULTS = _common.RESULTS / "bench_riskmap.json"
#: Goals of issue 14: end to end with the final COG at 1e8 cells, and 2 worker processes against one.
GOAL_TOTAL_CELLS_PER_S = 8e6
GOAL_DASK_SPEEDUP = 1.6


# --------------------------------------------------------------------------- model
def fit_model():
    from gisslip.slip import MixtureOfExperts

    rng = np.random.default_rng(0)
    ti = rng.uniform(20, 600, 400)
    slope = rng.uniform(-15, 20, 400)
    slip = np.where(ti < 200, 10 + 3 * slope, 2 + 1 * slope) + rng.normal(0, 3, 400)
    return MixtureOfExperts(n_experts=2, degree=5).fit(slope, np.clip(slip, -100, 100), ti)


# --------------------------------------------------------------------------- reference
@numba.njit(parallel=True, fastmath=False, nogil=True)
def reference_kernel(slope, ti, coef, sigma, gate, ti_mean, ti_scale, sscale, srange, trange, limit,
                     mean, std, pexc, expert, flags):  # pragma: no cover - compiled
    """The closed form for one two-expert model, as plainly as a compiled loop can be."""
    n = slope.size
    nc = coef.shape[1]
    for i in numba.prange(n):
        x = slope[i]
        t = ti[i]
        f = 0
        if x < srange[0] or x > srange[1]:
            f |= 2
        if t < trange[0] or t > trange[1]:
            f |= 4
        s = x / sscale
        z = (t - ti_mean) / ti_scale
        mu0 = coef[0, nc - 1]
        mu1 = coef[1, nc - 1]
        for j in range(nc - 2, -1, -1):
            mu0 = mu0 * s + coef[0, j]
            mu1 = mu1 * s + coef[1, j]
        e0 = gate[0, 0] * z + gate[0, 1]
        e1 = gate[1, 0] * z + gate[1, 1]
        top = max(e0, e1)
        x0 = np.exp(e0 - top)
        x1 = np.exp(e1 - top)
        tot = x0 + x1
        p0 = x0 / tot
        p1 = x1 / tot
        m = p0 * mu0 + p1 * mu1
        v = p0 * (sigma[0] ** 2 + (mu0 - m) ** 2) + p1 * (sigma[1] ** 2 + (mu1 - m) ** 2)
        a0 = (mu0 - limit) / sigma[0]
        a1 = (mu1 - limit) / sigma[1]
        pe = p0 * 0.5 * math.erfc(-a0 * 0.7071067811865476) + p1 * 0.5 * math.erfc(-a1 * 0.7071067811865476)
        mean[i] = min(max(m, -100.0), 100.0)
        std[i] = np.sqrt(v)
        pexc[i] = pe
        expert[i] = 1 if p1 > p0 else 0
        flags[i] = f


def bench_kernel(n: int, repeats: int = 3) -> dict:
    from gisslip.riskmap import model_table, risk_kernel
    from gisslip.slip.closed_form import evaluate

    cf = fit_model().closed_form()
    rng = np.random.default_rng(1)
    side = int(np.sqrt(n))
    slope = rng.uniform(-20, 25, (side, side))
    ti = rng.uniform(10, 700, (side, side))
    n = side * side
    table = model_table(cf)
    out = np.empty((5, side, side), np.float32)
    mean, std, pexc = (np.empty(n, np.float32) for _ in range(3))
    expert, flags = np.empty(n, np.float32), np.empty(n, np.float32)
    args = (slope.ravel(), ti.ravel(), cf.coefficients, cf.sigmas, cf.gate_weights, cf.ti_mean, cf.ti_scale,
            cf.slope_scale_deg, np.array(cf.slope_range_deg), np.array(cf.ti_range), 30.0, mean, std, pexc, expert,
            flags)

    def best(f):
        f()  # compile / warm
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            f()
            times.append(time.perf_counter() - t)
        return min(times)

    t_ours = best(lambda: risk_kernel(slope, ti, table, limit_pct=30.0, out=out))
    t_ref = best(lambda: reference_kernel(*args))
    t_np = best(lambda: evaluate(cf, slope, ti, 30.0))
    ref_np = evaluate(cf, slope, ti, 30.0)
    diff = float(np.max(np.abs(out[0] - ref_np.mean.astype(np.float32))))
    return {"cells": n, "threads": numba.get_num_threads(), "gisslip_cells_per_s": n / t_ours,
            "reference_cells_per_s": n / t_ref, "numpy_cells_per_s": n / t_np, "ratio_vs_reference": t_ref / t_ours,
            "max_abs_diff_mean_vs_numpy_pct": diff}


# --------------------------------------------------------------------------- data
def make_dtm(path: Path, width: int, height: int, block_rows: int = 512) -> float:
    """Write the synthetic DTM block by block (never whole in memory); returns seconds."""
    import rasterio
    from rasterio.transform import from_origin
    from rasterio.windows import Window

    from gisslip.testing import SCENE_CRS

    t = time.perf_counter()
    x = np.arange(width) + 0.5
    with rasterio.Env(GDAL_CACHEMAX=128 * 2**20), rasterio.open(
            path, "w", driver="GTiff", width=width, height=height, count=1, dtype="float32", crs=SCENE_CRS,
            transform=from_origin(0, height, 1.0, 1.0), nodata=-3.4e38, tiled=True, blockxsize=512, blockysize=512,
            compress="zstd", zstd_level=1, bigtiff="if_safer") as ds:
        for r0 in range(0, height, block_rows):
            h = min(block_rows, height - r0)
            y = (np.arange(r0, r0 + h) + 0.5)[:, None]
            # dunes (60 m) on broad hills (700 m), plus deterministic per-cell noise of 2 cm
            z = (3.0 * np.sin(x / 60.0) * np.cos(y / 45.0) + 40.0 * np.sin(x / 700.0 + y / 900.0)
                 + 0.02 * np.sin(x * 12.9898 + y * 78.233))
            ds.write(z.astype(np.float32)[None], window=Window(0, r0, width, h))
    return time.perf_counter() - t


def make_ti(path: Path, width: int, height: int, res: float = 20.0) -> None:
    from rasterio.transform import from_origin

    from gisslip.raster_io import write_raster
    from gisslip.testing import SCENE_CRS

    nx, ny = int(np.ceil(width / res)), int(np.ceil(height / res))
    yy, xx = np.mgrid[0:ny, 0:nx]
    ti = (250 + 200 * np.sin(xx / 23.0) * np.cos(yy / 31.0)).astype(np.float32)
    write_raster(path, ti, transform=from_origin(0, height, res, res), crs=SCENE_CRS, nodata=-1.0)


# --------------------------------------------------------------------------- child runs
def child(args) -> None:
    """One render in this (fresh) process; prints a JSON line."""
    from gisslip import riskmap
    from gisslip.slip import MixtureOfExperts

    model = MixtureOfExperts.load(args.model)
    kw = {"cog": not args.no_cog, "threads": args.threads}
    if args.uncertainty:  # only then: a --baseline checkout has no such setting
        kw["uncertainty"] = True
    if args.scheduler in ("dask2", "dask2proc"):
        import distributed

        # dask2: what `--scheduler local` starts (worker threads); dask2proc: worker processes
        procs = args.scheduler == "dask2proc"  # threads talk in-process (inproc://); processes over loopback TCP
        where = {"host": "127.0.0.1"} if procs else {}
        import cloudpickle

        cloudpickle.register_pickle_by_value(_common)  # worker processes need not find benchmarks/
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=procs,
                                      dashboard_address="127.0.0.1:0",
                                      **where) as cluster, distributed.Client(cluster) as client:
            # warm the workers (imports, numba cache) outside the timing, as a long-lived cluster would be
            client.run(_warm_worker, str(args.model))
            t = time.perf_counter()
            r = riskmap.render(model, args.dtm, args.ti, args.out, heading="worst", scheduler=client, **kw)
            wall = time.perf_counter() - t
            worker_rss = client.run(peak_rss_mib)
        worker_mib = list(worker_rss.values())
    else:
        # warm numba (cache load) outside the timing
        _warm_worker(args.model)
        if args.uncertainty:
            warm_uncertainty(args.model)
        t = time.perf_counter()
        r = riskmap.render(model, args.dtm, args.ti, args.out, heading="worst", **kw)
        wall = time.perf_counter() - t
        worker_mib = []
    print(json.dumps({"wall_s": wall, "blocks_s": r.seconds["blocks"], "cog_s": r.seconds["cog"],
                      "cells": r.n_cells, "peak_rss_mib": peak_rss_mib(),
                      "worker_peak_rss_mib": worker_mib, "out_bytes": os.path.getsize(args.out)}))


def _warm_worker(model_path: str) -> None:
    """Load the compiled kernels (numba cache) before timing, as a long-lived process would have."""
    from gisslip import riskmap
    from gisslip.slip import MixtureOfExperts

    table = riskmap.model_table(MixtureOfExperts.load(model_path))
    riskmap.risk_kernel(np.zeros((2, 2)), np.zeros((2, 2)) + 100, table, limit_pct=30.0)
    out = np.empty((1, riskmap.N_BANDS, 2, 2), np.float32)  # the default bands (no slope bands)
    # a --baseline checkout (before issue 14) has the kernels under their old private names
    risk_from_dtm = getattr(riskmap, "risk_from_dtm", None) or riskmap._risk_from_dtm
    bilinear = getattr(riskmap, "bilinear", None) or riskmap._bilinear
    risk_from_dtm(np.zeros((4, 4), np.float32), 1, 1.0, 1.0, np.zeros(1), np.ones(1, bool), False,
                  np.full((2, 2), 100.0), np.zeros((1, 1), np.int32), True, False, table.lut, table.arrays(),
                  30.0, False, out)
    bilinear(np.zeros((2, 2)), 0.5, 1.0, 0.5, 1.0, np.empty((2, 2)))


def warm_uncertainty(model_path: str) -> None:
    """Load (or, with a cold cache, compile) the uncertainty kernel (issue 24) before timing."""
    from gisslip import riskmap
    from gisslip.riskmap import quantile_table
    from gisslip.riskmap.uncertain import uncertain_from_dtm
    from gisslip.slip import MixtureOfExperts

    table = riskmap.model_table(MixtureOfExperts.load(model_path))
    q = quantile_table.load()
    out = np.empty((1, 8, 2, 2), np.float32)
    one = np.zeros((1, 1))
    uncertain_from_dtm(np.zeros((4, 4), np.float32), 1, 1.0, 1.0, np.zeros(1), np.ones(1, bool), False,
                       np.array([0.01, 0.01]), np.full((2, 2), 100.0), one, np.zeros((1, 1), np.int32), True, False,
                       0.2, False, table.lut, table.arrays(), table.covariances(), q.kernel_arrays(), 30.0, False,
                       out)


def cold_compile_s(model_path: Path, tmp: Path) -> float:
    """Seconds to compile the uncertainty kernel with an empty numba cache (as CI's first run)."""
    code = (f"import sys, time; sys.path.insert(0, {str(HERE)!r}); t = time.perf_counter(); import bench_riskmap as b; "
            f"b.warm_uncertainty({str(model_path)!r}); print(time.perf_counter() - t)")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp / "numba_cold_cache"))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    return float(res.stdout.strip().splitlines()[-1])


def run_child(model, dtm, ti, out, *, scheduler="process", threads=None, no_cog=False,
              code: Path | None = None, uncertainty: bool = False) -> dict:
    """One render in a fresh process; ``code``: a checkout whose ``gisslip`` it imports instead."""
    cmd = [sys.executable, __file__, "--child", "--model", str(model), "--dtm", str(dtm), "--ti", str(ti),
           "--out", str(out), "--scheduler", scheduler] + (["--uncertainty"] if uncertainty else [])
    if threads:
        cmd += ["--threads", str(threads)]
    if no_cog:
        cmd += ["--no-cog"]
    env = dict(os.environ, GISSLIP_PROGRESS="0")
    if code is not None:
        env["PYTHONPATH"] = str(code)
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    if res.returncode != 0:
        raise RuntimeError(res.stderr[-3000:])
    return json.loads(res.stdout.strip().splitlines()[-1])


def plot(results: dict, path: Path) -> None:
    """The three comparisons as bar charts, each against its goal."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k, e, d = results["kernel"], results["end_to_end"], results["dask"]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    ax = axes[0]
    vals = [k["gisslip_cells_per_s"], k["reference_cells_per_s"], k["numpy_cells_per_s"]]
    ax.bar(["gisslip kernel", "fused reference", "naive numpy"], [v / 1e6 for v in vals],
           color=["tab:blue", "tab:gray", "tab:orange"])
    ax.axhline(0.5 * vals[1] / 1e6, color="k", ls="--", lw=1, label="goal: 50 % of the reference")
    ax.set(ylabel="M cells/s", title=f"per-cell kernel (ratio {k['ratio_vs_reference']:.2f})",
           ylim=(0, 1.3 * max(vals) / 1e6))
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[1]
    labels = list(e)
    x = np.arange(len(labels))
    ax.bar(x - 0.2, [e[lb]["blocks_cells_per_s"] / 1e6 for lb in labels], 0.4, label="block pass (tiled, compressed)")
    ax.bar(x + 0.2, [e[lb]["total_cells_per_s"] / 1e6 for lb in labels], 0.4, label="with the final COG")
    ax.axhline(GOAL_TOTAL_CELLS_PER_S / 1e6, color="k", ls="--", lw=1, label="goal: 8 M cells/s with the COG")
    for i, lb in enumerate(labels):
        ax.annotate(f"{e[lb]['peak_rss_mib']:.0f} MiB", (i, 0.3), ha="center", fontsize=8, color="w")
    ax.set(xticks=x, xticklabels=[f"{lb} cells" for lb in labels], ylabel="M cells/s",
           title="end to end (peak RSS in the bars)",
           ylim=(0, 1.4 * max(e[lb]["blocks_cells_per_s"] for lb in labels) / 1e6))
    ax.legend(loc="upper left", fontsize=8)
    ax = axes[2]
    secs = [d["one_process_one_core_s"], d["dask_2_workers_s"], d["dask_2_worker_processes_s"]]
    ax.bar(["one core", "2 worker threads\n(--scheduler local)", "2 worker\nprocesses"], secs,
           color=["tab:gray", "tab:blue", "tab:cyan"])
    ax.axhline(secs[0] / GOAL_DASK_SPEEDUP, color="k", ls="--", lw=1, label="goal: 1.6x faster than one core")
    ax.set(ylabel="s (render, 1e8 cells, best of runs)", title=f"dask processes: {d['speedup_worker_processes']:.2f}x",
           ylim=(0, 1.3 * max(secs)))
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _baseline_code(rev: str, tmp: Path) -> Path:
    """The ``gisslip`` package of git revision ``rev``, extracted under ``tmp``."""
    dest = tmp / "baseline"
    dest.mkdir()
    archive = subprocess.run(["git", "-C", str(HERE.parent), "archive", rev, "gisslip", "layers"], capture_output=True,
                             check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    # installed, layers/ is gisslip.layers: put the revision's own there, or this checkout's would be found
    (dest / "layers").rename(dest / "gisslip" / "layers")
    return dest


def _baseline_runs(model_path: Path, dtm: Path, ti: Path, tmp: Path, code: Path, ours: dict, rev: str) -> dict:
    """The baseline revision's end-to-end render and its one-core / 2-worker-process runs, beside ours."""
    e2e = run_child(model_path, dtm, ti, tmp / "base.tif", code=code)
    (tmp / "base.tif").unlink()
    return {"revision": rev, "wall_s": e2e["wall_s"], "total_cells_per_s": e2e["cells"] / e2e["wall_s"],
            "peak_rss_mib": e2e["peak_rss_mib"], "ratio_total_speed_ours_vs_baseline": e2e["wall_s"] / ours["wall_s"],
            "ratio_peak_rss_ours_vs_baseline": ours["peak_rss_mib"] / e2e["peak_rss_mib"]}


def _arguments() -> argparse.Namespace:
    p = argparse.ArgumentParser()
    p.add_argument("--quick", action="store_true", help="1e6 and 1e7 cells only")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    for name in ("--model", "--dtm", "--ti", "--out", "--scheduler"):
        p.add_argument(name)
    p.add_argument("--repeats", type=int, default=3, help="runs of each dask comparison (best of them)")
    p.add_argument("--threads", type=int)
    p.add_argument("--no-cog", action="store_true")
    p.add_argument("--uncertainty", action="store_true", help="also render with uncertainty=True (issue 24) after "
                   "each of today's maps, in the same run, and time the uncertainty kernel's cold compile")
    p.add_argument("--no-dask", action="store_true", help="skip the dask comparisons (not the baseline's)")
    p.add_argument("--sizes", help="comma-separated subset of the sizes (1e6, 1e7, 1e8)")
    p.add_argument("--baseline", metavar="REV", help="also time the code of git revision REV on the largest case "
                   "(e.g. 7e28806, before issue 14), in the same run, as the baseline of the ratios")
    return p.parse_args()


def _sizes(args: argparse.Namespace) -> dict[str, tuple[int, int]]:
    every = {"1e6": (1000, 1000), "1e7": (3200, 3125), "1e8": (10_000, 10_000)}
    if args.sizes:
        return {s: every[s] for s in args.sizes.split(",")}
    return {s: every[s] for s in (("1e6", "1e7") if args.quick else ("1e7", "1e8"))}


def _end_to_end(model_path: Path, tmp: Path, label: str, w: int, h: int) -> dict:
    """Today's map rendered end to end on a generated ``w`` x ``h`` DTM and TI, with its ratios."""
    dtm, ti = tmp / f"dtm_{label}.tif", tmp / f"ti_{label}.tif"
    print(f"generate {label} DTM ...", flush=True)
    gen = make_dtm(dtm, w, h)
    make_ti(ti, w, h)
    print(f"render {label} ...", flush=True)
    r = run_child(model_path, dtm, ti, tmp / f"risk_{label}.tif")
    r["generate_dtm_s"] = gen
    r["blocks_cells_per_s"] = r["cells"] / r["blocks_s"]
    r["total_cells_per_s"] = r["cells"] / r["wall_s"]
    r["ratio_total_vs_goal"] = r["total_cells_per_s"] / GOAL_TOTAL_CELLS_PER_S
    r["ratio_cog_step_vs_block_pass"] = r["cog_s"] / r["blocks_s"]
    r["ratio_peak_rss_vs_1gib"] = r["peak_rss_mib"] / 1024
    (tmp / f"risk_{label}.tif").unlink()
    return r


def _dask_comparison(model_path: Path, dtm: Path, ti: Path, tmp: Path, repeats: int) -> dict:
    """One core against dask's 2 worker threads and 2 worker processes, whole renders."""
    # alternated and repeated, the best of each: the host's load moves single runs by 20 %
    runs: dict[str, list[dict]] = {"one": [], "dask2": [], "dask2proc": []}
    for _ in range(repeats):
        runs["one"].append(run_child(model_path, dtm, ti, tmp / "one.tif", threads=1, no_cog=True))
        runs["dask2"].append(run_child(model_path, dtm, ti, tmp / "dask.tif", scheduler="dask2", no_cog=True))
        runs["dask2proc"].append(run_child(model_path, dtm, ti, tmp / "daskp.tif", scheduler="dask2proc",
                                           no_cog=True))
    # whole renders (block pass and the final file): the workers store their blocks, the client appends them
    one, two, procs = (min(runs[k], key=lambda r: r["wall_s"]) for k in ("one", "dask2", "dask2proc"))
    return {"cells": one["cells"], "repeats": repeats,
            "one_process_one_core_s": one["wall_s"],
            "dask_2_workers_s": two["wall_s"], "speedup": one["wall_s"] / two["wall_s"],
            "dask_2_worker_processes_s": procs["wall_s"],
            "speedup_worker_processes": one["wall_s"] / procs["wall_s"],
            "goal_speedup_worker_processes": GOAL_DASK_SPEEDUP,
            "all_runs_s": {k: [r["wall_s"] for r in v] for k, v in runs.items()},
            "one_process_peak_rss_mib": one["peak_rss_mib"],
            "client_peak_rss_mib": two["peak_rss_mib"],
            "worker_peak_rss_mib": two["worker_peak_rss_mib"],
            "process_client_peak_rss_mib": procs["peak_rss_mib"],
            "process_worker_peak_rss_mib": procs["worker_peak_rss_mib"]}


def main() -> int:
    args = _arguments()
    if args.child:
        child(args)
        return 0
    results: dict = {"machine": {"cpus": os.cpu_count(), "numba_threads": numba.get_num_threads(),
                                 "load_average_start": os.getloadavg()}}
    print("kernel ...", flush=True)
    results["kernel"] = k = bench_kernel(10_000_000)
    results["end_to_end"] = {}
    with tempfile.TemporaryDirectory(prefix="bench_riskmap_") as tmp:
        tmp = Path(tmp)
        model_path = tmp / "model.json"
        fit_model().save(model_path)
        for label, (w, h) in _sizes(args).items():
            results["end_to_end"][label] = r = _end_to_end(model_path, tmp, label, w, h)
            if args.uncertainty:
                print(f"render {label} with uncertainty ...", flush=True)
                results.setdefault("uncertainty", {})[label] = _uncertainty_run(
                    model_path, tmp / f"dtm_{label}.tif", tmp / f"ti_{label}.tif", tmp, label, r)
        if args.uncertainty:
            results.setdefault("uncertainty", {})["cold_compile_s"] = cold_compile_s(model_path, tmp)
        dtm, ti = tmp / f"dtm_{label}.tif", tmp / f"ti_{label}.tif"  # the largest size's
        base = _baseline_code(args.baseline, tmp) if args.baseline else None
        if base is not None:
            print(f"baseline {args.baseline} on {label} ...", flush=True)
            results["baseline"] = _baseline_runs(model_path, dtm, ti, tmp, base, results["end_to_end"][label],
                                                 args.baseline)
        if args.no_dask:
            return _finish(results, k, args)
        print(f"one core vs dask 2 workers on {label} ...", flush=True)
        results["dask"] = _dask_comparison(model_path, dtm, ti, tmp, args.repeats)
    return _finish(results, k, args)


def _uncertainty_run(model_path: Path, dtm: Path, ti: Path, tmp: Path, label: str, today: dict) -> dict:
    """The map with uncertainty=True on the same inputs, right after today's, and its ratios to it."""
    u = run_child(model_path, dtm, ti, tmp / f"risk_u_{label}.tif", uncertainty=True)
    (tmp / f"risk_u_{label}.tif").unlink()
    u["blocks_cells_per_s"] = u["cells"] / u["blocks_s"]
    u["total_cells_per_s"] = u["cells"] / u["wall_s"]
    u["ratio_total_vs_todays_map"] = u["total_cells_per_s"] / today["total_cells_per_s"]
    u["ratio_bytes_vs_todays_map"] = u["out_bytes"] / today["out_bytes"]
    u["goal_total_cells_per_s"] = 5e6
    return u


def _finish(results: dict, k: dict, args) -> int:
    """Results written, plotted and printed."""
    results["machine"]["load_average_end"] = os.getloadavg()
    name = "bench_riskmap_uncertainty" if args.no_dask else "bench_riskmap"
    write_results(name, results)
    if args.no_dask:
        print(json.dumps(results.get("uncertainty", {}), indent=1))
        print(json.dumps({k: {m: v[m] for m in ("total_cells_per_s", "peak_rss_mib", "out_bytes")}
                          for k, v in results["end_to_end"].items()}, indent=1))
        return 0
    plot(results, RESULTS.with_suffix(".png"))

    print()
    print(f"kernel ({k['cells']:.0e} cells, {k['threads']} threads)")
    print(f"  gisslip risk_kernel      {k['gisslip_cells_per_s'] / 1e6:8.1f} M cells/s")
    print(f"  fused numba reference    {k['reference_cells_per_s'] / 1e6:8.1f} M cells/s")
    print(f"  naive numpy closed form  {k['numpy_cells_per_s'] / 1e6:8.1f} M cells/s")
    print(f"  ratio gisslip/reference  {k['ratio_vs_reference']:8.2f}   (goal >= 0.50)")
    print(f"  max |mean - numpy|       {k['max_abs_diff_mean_vs_numpy_pct']:.2e} %")
    print("end to end (worst heading, 5 bands)   block pass     with COG    vs goal   peak RSS   DTM gen")
    for label, r in results["end_to_end"].items():
        print(f"  {label:4s} {r['cells']:>12,d} cells   {r['blocks_cells_per_s'] / 1e6:6.1f} M/s   "
              f"{r['total_cells_per_s'] / 1e6:6.1f} M/s   {r['ratio_total_vs_goal']:6.2f}x  "
              f"{r['peak_rss_mib']:6.0f} MiB"
              f"   {r['generate_dtm_s']:5.1f} s")
    d = results["dask"]
    print(f"dask ({d['cells']:,d} cells, whole render, best of {d['repeats']}): "
          f"one core {d['one_process_one_core_s']:.1f} s, "
          f"LocalCluster 2 workers (--scheduler local: threads) {d['dask_2_workers_s']:.1f} s, "
          f"speed-up {d['speedup']:.2f}x; peak RSS {d['client_peak_rss_mib']:.0f} MiB")
    print(f"  with 2 worker processes (as a remote cluster has): {d['dask_2_worker_processes_s']:.1f} s, "
          f"speed-up {d['speedup_worker_processes']:.2f}x (goal >= {GOAL_DASK_SPEEDUP})")
    if "baseline" in results:
        b = results["baseline"]
        print(f"baseline {b['revision']} end to end with COG: {b['total_cells_per_s'] / 1e6:.1f} M cells/s, "
              f"{b['peak_rss_mib']:.0f} MiB; ours {b['ratio_total_speed_ours_vs_baseline']:.2f}x as fast, "
              f"{b['ratio_peak_rss_ours_vs_baseline']:.2f}x the memory")
    print(f"results: {RESULTS} (plot: {RESULTS.with_suffix('.png')})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
