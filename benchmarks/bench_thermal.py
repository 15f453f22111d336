"""Benchmark of the thermal model and the TI fit (issues 3 and 17).

Measures, each beside a per-case Python loop over the same code:

* periodic diurnal curves per second: a batch of 1,000 (TI, albedo) cases, 96 output times,
  every case converged (the model's own periodic-state test), in fixed-Ls and in seasonal
  mode (frost on, as by default), at Gale and at a frosted site (-60 deg, Ls 90);
* TI fits per second after the lookup table is built: 10,000 footprints, 5-minute bins in
  the default windows;
* peak memory of each (tracemalloc: Python/numpy allocations of the step; and the process's
  maximum resident set size).

Curves per second are given two ways: wall clock on the machine as it is (2 cores, shared
with other jobs, so it varies with their load), and per core (one numba thread, CPU time),
which the other jobs disturb much less. KRC as built from its public source: 68 curves/s
(720 seasonal Gale cases in 10.65 s) and 77 curves/s fixed-Ls on this machine.

It also reruns the KRC comparisons in tests/data/krc (720 fixed-Ls and 720 seasonal Gale
cases, 288 frost cases). Results: a table on stdout and ``benchmarks/results/
bench_thermal.json`` / ``.csv`` (plus ``krc_*comparison.csv/.png``).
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
from _common import RESULTS, write_results  # benchmarks/ is on sys.path as the script's directory

from gisslip._atomic import write_text_atomic
from gisslip.thermal import diurnal_temperature
from gisslip.thermal.fit import fit_table
from gisslip.thermal.table import SiteConditions, build_table

ROOT = Path(__file__).resolve().parents[1]
KRC = ROOT / "tests" / "data" / "krc"
SITE = dict(lat_deg=-4.6, ls_deg=150.0, tau=0.6, pressure_pa=800.0)
FROSTED = dict(lat_deg=-60.0, ls_deg=90.0, tau=0.3, pressure_pa=470.0)
KRC_CURVES_PER_S = {"seasonal": 68.0, "fixed-ls": 77.0}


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


def _per_core_seconds(fn, repeat: int = 3) -> float:
    """Best CPU time of ``fn`` on one numba thread (what one core delivers)."""
    import numba

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        best = np.inf
        for _ in range(repeat):
            t0 = time.process_time()
            fn()
            best = min(best, time.process_time() - t0)
    finally:
        numba.set_num_threads(threads)
    return best


def bench_curves(n: int = 1000, n_loop: int = 100, *, seasonal: bool = False, site: dict | None = None,
                 label: str = "Gale") -> dict:
    site = site or SITE
    rng = np.random.default_rng(0)
    ti = np.exp(rng.uniform(np.log(20.0), np.log(2500.0), n))
    alb = rng.uniform(0.1, 0.4, n)
    hours = np.arange(96) / 4.0
    kw = dict(site, seasonal=seasonal)
    diurnal_temperature(ti[:2], alb[:2], hours=hours, **kw)  # compile / load the kernel
    from gisslip.thermal import solve_diurnal
    conv = solve_diurnal(ti, alb, **kw)
    assert conv.converged.all()
    t_batch, curves, peak = _timed(lambda: diurnal_temperature(ti, alb, hours=hours, **kw))
    assert curves.shape == (n, 96) and np.isfinite(curves).all()
    t_core = _per_core_seconds(lambda: diurnal_temperature(ti, alb, hours=hours, **kw))

    def loop():
        return [diurnal_temperature(ti[i], alb[i], hours=hours, **kw) for i in range(n_loop)]

    t_loop, _, peak_loop = _timed(loop, repeat=1)
    mode = "seasonal" if seasonal else "fixed-ls"
    return {"what": f"diurnal curves, {mode}, {label} (batch {n}, 96 outputs)", "n": n, "mode": mode,
            "seconds": t_batch, "per_second": n / t_batch, "per_core_per_second": n / t_core,
            "vs_krc": (n / t_batch) / KRC_CURVES_PER_S[mode], "loop_per_second": n_loop / t_loop,
            "ratio": (n / t_batch) / (n_loop / t_loop), "peak_traced_mb": peak / 1e6,
            "loop_peak_traced_mb": peak_loop / 1e6, "median_sols": float(np.median(conv.n_sols)),
            "max_sols": int(conv.n_sols.max()), "frosted_fraction": float(np.mean(conv.frosted))}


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


def _krc_summary(what: str, comp, seconds: float) -> dict:
    c = comp.cases
    per_ti = c.groupby("ti").agg(rms_max=("rms_k", "max"), window_max=("window_max_abs_k", "max"),
                                 mean_offset=("mean_k", "mean"))
    return {"what": what, "seconds": seconds, "cases": len(c),
            "worst_rms_k": float(c.rms_k.max()), "worst_window_abs_k": float(c.window_max_abs_k.max()),
            "worst_abs_k": float(c.max_abs_k.max()), "median_rms_k": float(c.rms_k.median()),
            "per_ti": {f"{k:g}": {kk: round(float(vv), 3) for kk, vv in v.items()}
                       for k, v in per_ti.to_dict(orient="index").items()}}


def bench_krc() -> list[dict]:
    from dataclasses import replace

    from gisslip.thermal import ThermalConfig
    from gisslip.thermal.validation import krc_comparison, krc_frost_comparison, plot_frost_example, write_krc_report
    out = []
    t0 = time.perf_counter()
    comp = krc_comparison(KRC)
    out.append(_krc_summary("KRC fixed-Ls comparison, 720 Gale cases", comp, time.perf_counter() - t0))
    write_krc_report(comp, RESULTS)
    cfg = replace(ThermalConfig(), period_s=88_776.0, spinup="seasonal")
    t0 = time.perf_counter()
    comp = krc_comparison(KRC, curves="primary", config=cfg)
    out.append(_krc_summary("KRC seasonal comparison, 720 Gale cases (seasonal mode)", comp,
                            time.perf_counter() - t0))
    write_krc_report(comp, RESULTS, name="krc_seasonal_comparison", what="Gale cases, seasonal mode")
    t0 = time.perf_counter()
    comp = krc_frost_comparison(KRC / "frost")
    dt = time.perf_counter() - t0
    write_krc_report(comp, RESULTS, name="krc_frost_comparison", what="frost cases (both variants)")
    plot_frost_example(KRC / "frost", RESULTS / "krc_frost_example.png")
    out += _frost_rows(comp, dt, "KRC frost comparison")
    # KRC's own fixed-Ls path (FrostConfig(start="krc")), side by side in docs/thermal.md.
    cfg = replace(ThermalConfig(), period_s=88_776.0)
    cfg = replace(cfg, frost=replace(cfg.frost, start="krc"))
    t0 = time.perf_counter()
    comp = krc_frost_comparison(KRC / "frost", config=cfg)
    dt = time.perf_counter() - t0
    write_krc_report(comp, RESULTS, name="krc_frost_comparison_krc_spinup", what="frost cases, KRC's fixed-Ls path")
    out += _frost_rows(comp, dt, "KRC frost comparison, KRC's fixed-Ls path (start='krc')")
    return out


def _frost_rows(comp, dt: float, label: str) -> list[dict]:
    """Summary rows of a frost-set comparison: the soil variant and the default variant's groups."""
    c = comp.cases
    out = []
    for variant, sel in (("soil", c.frost_variant == "soil"),
                         ("def, frost formed after the season start", (c.frost_variant == "def")
                          & (c.frost_at_start == 0)),
                         ("def, no season-long frost albedo", (c.frost_variant == "def")
                          & (c.frost_albedo_all_sol == 0)),
                         ("def, season-long frost albedo (KRC convention)", (c.frost_variant == "def")
                          & (c.frost_albedo_all_sol == 1))):
        s = c[sel]
        out.append({"what": f"{label}, {variant}", "seconds": dt, "cases": len(s),
                    "worst_rms_k": float(s.rms_k.max()), "median_rms_k": float(s.rms_k.median()),
                    "within_1p5_k": int((s.rms_k <= 1.5).sum()),
                    "worst_window_abs_k": float(s.window_max_abs_k.max()),
                    "worst_abs_k": float(s.max_abs_k.max())})
    return out


def main() -> int:
    os.environ.setdefault("GISSLIP_PROGRESS", "0")
    curve_rows = [bench_curves(), bench_curves(seasonal=True),
                  bench_curves(site=FROSTED, label="frosted -60 deg Ls 90"),
                  bench_curves(seasonal=True, site=FROSTED, label="frosted -60 deg Ls 90")]
    curves = curve_rows[0]
    fits = bench_fits()
    krc = bench_krc()
    maxrss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    rows = [*curve_rows, fits]
    print(f"{'benchmark':62s} {'batch/s':>9s} {'/core/s':>8s} {'loop/s':>8s} {'ratio':>6s} {'peak MB':>8s}")
    for r in rows:
        print(f"{r['what']:62s} {r['per_second']:9.0f} {r.get('per_core_per_second', float('nan')):8.0f} "
              f"{r['loop_per_second']:8.0f} {r['ratio']:6.1f} {r['peak_traced_mb']:8.1f}")
    print(f"process max RSS: {maxrss_mb:.0f} MB; sols to converge: median {curves['median_sols']:g}, "
          f"max {curves['max_sols']}; table build {fits['table_build_s']:.2f} s "
          f"({fits['table_curves']} curves); load average {os.getloadavg()[0]:.1f}")
    for k in krc:
        extra = f", {k['within_1p5_k']}/{k['cases']} within 1.5 K" if "within_1p5_k" in k else ""
        print(f"{k['what']}: worst RMS {k['worst_rms_k']:.2f} K, median {k['median_rms_k']:.3f} K, "
              f"worst |diff| in 04-06/11-14 h {k['worst_window_abs_k']:.2f} K{extra} ({k['seconds']:.2f} s)")
    result = {"curves": curves, "curves_all": curve_rows, "fits": fits, "krc": krc, "max_rss_mb": maxrss_mb,
              "load_average": os.getloadavg()[0], "cpus": os.cpu_count(), "python": sys.version.split()[0]}
    write_results("bench_thermal", result)
    header = "what,per_second,loop_per_second,ratio,peak_traced_mb,loop_peak_traced_mb\n"
    lines = [f"\"{r['what']}\",{r['per_second']:.1f},{r['loop_per_second']:.1f},{r['ratio']:.2f},"
             f"{r['peak_traced_mb']:.2f},{r['loop_peak_traced_mb']:.2f}" for r in rows]
    write_text_atomic(RESULTS / "bench_thermal.csv", header + "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
