"""Comparison of the model with KRC's reference curves for Gale crater (``reference/krc``).

:func:`krc_comparison` runs every KRC case with KRC's settings (its per-case pressure, Sun
distance and subsolar latitude, sol of 88,776 s) in one batch and returns per-case
differences; :func:`write_krc_report` writes them as CSV plus a summary plot.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from gisslip.errors import InputError
from gisslip.thermal.model import DiurnalSolution, ThermalConfig, solve_diurnal

__all__ = ["KRC_WINDOWS", "KRCComparison", "load_krc", "krc_comparison", "write_krc_report"]

#: Windows of the per-time acceptance test, LTST hours.
KRC_WINDOWS = ((4.0, 6.0), (11.0, 14.0))


@dataclass(frozen=True)
class KRCComparison:
    """Model minus KRC for every case: ``cases`` (one row per case with ``rms_k``,
    ``max_abs_k``, ``window_max_abs_k``, ``mean_k``), ``diff`` (n_cases, 96) K, ``hours``
    (96,), ``model`` (n_cases, 96) K, ``solution`` (the raw batch)."""

    cases: pd.DataFrame
    diff: np.ndarray
    hours: np.ndarray
    model: np.ndarray
    solution: DiurnalSolution


def load_krc(krc_dir: str | os.PathLike[str], curves: str = "fixedls") -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per-case table and curves (``krc_gale_curves_<curves>.csv``, or the primary file for
    ``curves="primary"``), checked to share the case order."""
    d = Path(krc_dir)
    name = "krc_gale_curves.csv" if curves == "primary" else f"krc_gale_curves_{curves}.csv"
    if not (d / name).is_file():
        raise InputError("KRC reference file not found", source=d / name)
    cases = pd.read_csv(d / "krc_gale_cases.csv")
    cur = pd.read_csv(d / name)
    if len(cur) != 96 * len(cases) or not (cur.case_id.to_numpy()[::96] == cases.case_id.to_numpy()).all():
        raise InputError("expected 96 rows per case in the case order of krc_gale_cases.csv", source=d / name)
    return cases, cur


def _at_krc_hours(x: np.ndarray) -> np.ndarray:
    """Model step values (384 per sol, step k ends at 24(k+1)/384 h) at KRC's 0.00..23.75."""
    n = x.shape[-1]
    every = n // 96
    return np.roll(x[..., every - 1::every], 1, axis=-1)


def krc_comparison(krc_dir: str | os.PathLike[str], *, curves: str = "fixedls",
                   config: ThermalConfig | None = None) -> KRCComparison:
    """Run every KRC case with KRC's settings and compare with its curves."""
    cases, cur = load_krc(krc_dir, curves)
    cfg = config or replace(ThermalConfig(), period_s=88_776.0)
    if cfg.steps_per_sol % 96:
        raise InputError("expected steps_per_sol a multiple of 96", source="config", field="steps_per_sol")
    sol = solve_diurnal(cases.ti.to_numpy(), cases.albedo.to_numpy(), lat_deg=cases.lat_deg.to_numpy(),
                        ls_deg=cases.ls_deg.to_numpy(), tau=cases.tau.to_numpy(),
                        pressure_pa=cases.p_surf_pa.to_numpy(), emissivity=cases.emissivity.to_numpy(),
                        slope_deg=cases.slope_deg.to_numpy(), slope_azimuth_deg=cases.slope_az_deg.to_numpy(),
                        sun_dist_au=cases.sun_dist_au.to_numpy(),
                        subsolar_lat_deg=cases.subsolar_lat_deg.to_numpy(), config=cfg)
    model = _at_krc_hours(sol.ts_k)
    ref = cur.ts_k.to_numpy().reshape(len(cases), 96)
    hours = cur.hour_ltst.to_numpy()[:96]
    diff = model - ref
    win = np.zeros(96, dtype=bool)
    for lo, hi in KRC_WINDOWS:
        win |= (hours >= lo) & (hours <= hi)
    out = cases[["case_id", "ls_deg", "ti", "albedo", "tau", "emissivity", "p_surf_pa"]].copy()
    out["rms_k"] = np.sqrt(np.mean(diff**2, axis=1))
    out["max_abs_k"] = np.abs(diff).max(axis=1)
    out["window_max_abs_k"] = np.abs(diff[:, win]).max(axis=1)
    out["mean_k"] = diff.mean(axis=1)
    out["krc_min_k"] = ref.min(axis=1)
    out["krc_max_k"] = ref.max(axis=1)
    out["model_min_k"] = model.min(axis=1)
    out["model_max_k"] = model.max(axis=1)
    out["n_sols"] = sol.n_sols
    out["converged"] = sol.converged
    return KRCComparison(out, diff, hours, model, sol)


def write_krc_report(comp: KRCComparison, out_dir: str | os.PathLike[str]) -> tuple[Path, Path]:
    """Write ``krc_comparison.csv`` (per case) and ``krc_comparison.png`` under ``out_dir``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from gisslip._atomic import atomic_path, write_text_atomic

    out = Path(out_dir)
    csv = write_text_atomic(out / "krc_comparison.csv", comp.cases.to_csv(index=False, float_format="%.4f"))
    fig = Figure(figsize=(10, 4))
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    for ti in sorted(comp.cases.ti.unique()):
        sel = (comp.cases.ti == ti).to_numpy()
        ax1.plot(comp.hours, np.abs(comp.diff[sel]).max(axis=0), label=f"TI {ti:g}")
    for lo, hi in KRC_WINDOWS:
        ax1.axvspan(lo, hi, color="0.9")
    ax1.axhline(3.0, color="k", lw=0.8, ls="--")
    ax1.set_xlabel("LTST (h)")
    ax1.set_ylabel("max |model - KRC| over cases (K)")
    ax1.legend(fontsize=7, ncol=2)
    ax2.hist(comp.cases.rms_k, bins=40, color="C0")
    ax2.axvline(2.0, color="k", lw=0.8, ls="--")
    ax2.set_xlabel("RMS difference per case (K)")
    ax2.set_ylabel("cases")
    fig.suptitle(f"gisslip vs KRC, {len(comp.cases)} Gale cases: worst RMS {comp.cases.rms_k.max():.2f} K, "
                 f"worst window |diff| {comp.cases.window_max_abs_k.max():.2f} K")
    fig.tight_layout()
    png = out / "krc_comparison.png"
    with atomic_path(png) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    return csv, png
