"""Benchmark of the thermal model and the TI fit (issue 3).

Measures, each beside a per-case Python loop over the same code:

* periodic diurnal curves per second: a batch of 1,000 (TI, albedo) cases, 96 output times,
  every case converged (the model's own periodic-state test);
* TI fits per second after the lookup table is built: 10,000 footprints, 5-minute bins in
  the default windows;
* peak memory of each (tracemalloc: Python/numpy allocations of the step; and the process's
  maximum resident set size).

It also reruns the 720-case KRC comparison. Results: a table on stdout and
``benchmarks/results/bench_thermal.json`` / ``.csv`` (plus ``krc_comparison.csv/.png``).
Run: ``.venv/bin/python benchmarks/bench_thermal.py`` (about a minute).
"""

from __future__ import annotations

import os
import resource
import sys
import time
import tracemalloc
import warnings
from pathlib import Path

import numpy as np
from gisslip._atomic import write_text_atomic
from gisslip.thermal import diurnal_temperature
from gisslip.thermal.fit import fit_table
from gisslip.thermal.table import SiteConditions, build_table

from _common import RESULTS, write_results  # noqa: E402 - benchmarks/ is the script's directory

ROOT = Path(__file__).resolve().parents[1]
KRC = ROOT.parent / "shared" / "reference" / "krc"
SITE = dict(lat_deg=-4.6, ls_deg=150.0, tau=0.6, pressure_pa=800.0)


def _timed(fn, repeat: int = 3) -> tuple[float, object, int]:
    """Best wall time of ``repeat`` runs, the last result, and the tracemalloc peak (bytes)."""
    best = np.inf
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    tracemalloc.start()
    fn()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return best, out, peak


def bench_curves(n: int = 1000, n_loop: int = 100) -> dict:
    rng = np.random.default_rng(0)
    ti = np.exp(rng.uniform(np.log(20.0), np.log(2500.0), n))
    alb = rng.uniform(0.1, 0.4, n)
    hours = np.arange(96) / 4.0
    diurnal_temperature(ti[:2], alb[:2], hours=hours, **SITE)  # compile / load the kernel
    from gisslip.thermal import solve_diurnal
    conv = solve_diurnal(ti, alb, **SITE)
    assert conv.converged.all()
    t_batch, curves, peak = _timed(lambda: diurnal_temperature(ti, alb, hours=hours, **SITE))
    assert curves.shape == (n, 96)

    def loop():
        return [diurnal_temperature(ti[i], alb[i], hours=hours, **SITE) for i in range(n_loop)]

    t_loop, _, peak_loop = _timed(loop, repeat=1)
    return {"what": "diurnal curves (batch 1000, 96 outputs, converged)", "n": n,
            "seconds": t_batch, "per_second": n / t_batch, "loop_per_second": n_loop / t_loop,
            "ratio": (n / t_batch) / (n_loop / t_loop), "peak_traced_mb": peak / 1e6,
            "loop_peak_traced_mb": peak_loop / 1e6, "median_sols": float(np.median(conv.n_sols)),
            "max_sols": int(conv.n_sols.max())}


def bench_fits(n: int = 10_000, n_loop: int = 300) -> dict:
    rng = np.random.default_rng(1)
    site = SiteConditions(**SITE)
    t0 = time.perf_counter()
    table = build_table(site, cache_dir=False)
    t_build = time.perf_counter() - t0
    centres = (np.arange(288) + 0.5) / 12.0
    hours = centres[((centres >= 4) & (centres <= 6)) | ((centres >= 11) & (centres <= 14))]
    ti = np.exp(rng.uniform(np.log(30.0), np.log(1500.0), n))
    alb = rng.uniform(0.1, 0.4, n)
    temps = diurnal_temperature(ti, alb, hours=hours, **SITE) + rng.normal(0.0, 0.5, (n, hours.size))
    temps[rng.random(temps.shape) < 0.3] = np.nan  # GTS bins are patchy
    t_batch, fit, peak = _timed(lambda: fit_table(table, hours, temps, 0.5, warn=False))
    err = np.abs(fit.ti / ti - 1.0)

    def loop():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return [fit_table(table, hours, temps[i], 0.5, warn=False) for i in range(n_loop)]

    t_loop, _, peak_loop = _timed(loop, repeat=1)
    return {"what": "TI fits after the table (10,000 footprints)", "n": n, "seconds": t_batch,
            "per_second": n / t_batch, "loop_per_second": n_loop / t_loop,
            "ratio": (n / t_batch) / (n_loop / t_loop), "peak_traced_mb": peak / 1e6,
            "loop_peak_traced_mb": peak_loop / 1e6, "table_build_s": t_build,
            "table_curves": int(table.curves.shape[0] * table.curves.shape[1]),
            "median_ti_error_pct": float(np.median(err) * 100), "bins": int(hours.size)}


def bench_krc() -> dict | None:
    if not (KRC / "krc_gale_cases.csv").is_file():
        return None
    from gisslip.thermal.validation import krc_comparison, write_krc_report
    t0 = time.perf_counter()
    comp = krc_comparison(KRC)
    dt = time.perf_counter() - t0
    write_krc_report(comp, RESULTS)
    c = comp.cases
    per_ti = c.groupby("ti").agg(rms_max=("rms_k", "max"), window_max=("window_max_abs_k", "max"),
                                 mean_offset=("mean_k", "mean"))
    return {"what": "KRC fixed-Ls comparison, 720 cases", "seconds": dt,
            "worst_rms_k": float(c.rms_k.max()), "worst_window_abs_k": float(c.window_max_abs_k.max()),
            "worst_abs_k": float(c.max_abs_k.max()), "median_rms_k": float(c.rms_k.median()),
            "per_ti": {f"{k:g}": {kk: round(float(vv), 3) for kk, vv in v.items()}
                       for k, v in per_ti.to_dict(orient="index").items()}}


def main() -> int:
    os.environ.setdefault("GISSLIP_PROGRESS", "0")
    curves = bench_curves()
    fits = bench_fits()
    krc = bench_krc()
    maxrss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    rows = [curves, fits]
    print(f"{'benchmark':52s} {'batch/s':>10s} {'loop/s':>9s} {'ratio':>7s} {'peak MB':>8s}")
    for r in rows:
        print(f"{r['what']:52s} {r['per_second']:10.0f} {r['loop_per_second']:9.0f} {r['ratio']:7.1f} "
              f"{r['peak_traced_mb']:8.1f}")
    print(f"process max RSS: {maxrss_mb:.0f} MB; sols to converge: median {curves['median_sols']:g}, "
          f"max {curves['max_sols']}; table build {fits['table_build_s']:.2f} s "
          f"({fits['table_curves']} curves)")
    if krc:
        print(f"KRC: worst RMS {krc['worst_rms_k']:.2f} K, worst |diff| in 04-06/11-14 h "
              f"{krc['worst_window_abs_k']:.2f} K, worst anywhere {krc['worst_abs_k']:.2f} K "
              f"({krc['seconds']:.2f} s for 720 cases)")
    result = {"curves": curves, "fits": fits, "krc": krc, "max_rss_mb": maxrss_mb,
              "cpus": os.cpu_count(), "python": sys.version.split()[0]}
    write_results("bench_thermal", result)
    header = "what,per_second,loop_per_second,ratio,peak_traced_mb,loop_peak_traced_mb\n"
    lines = [f"\"{r['what']}\",{r['per_second']:.1f},{r['loop_per_second']:.1f},{r['ratio']:.2f},"
             f"{r['peak_traced_mb']:.2f},{r['loop_peak_traced_mb']:.2f}" for r in rows]
    write_text_atomic(RESULTS / "bench_thermal.csv", header + "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
