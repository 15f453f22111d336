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

__all__ = ["KRC_WINDOWS", "KRCComparison", "load_krc", "krc_comparison", "load_krc_frost",
           "krc_frost_config", "krc_frost_comparison", "load_krc_set", "krc_set_comparison",
           "write_krc_report", "plot_frost_example"]

#: Windows of the per-time acceptance test, LTST hours.
KRC_WINDOWS = ((4.0, 6.0), (11.0, 14.0))


@dataclass(frozen=True)
class KRCComparison:
    """Model minus KRC for every case: ``cases`` (one row per case with ``rms_k``,
    ``max_abs_k``, ``window_max_abs_k``, ``mean_k``), ``diff`` (n_cases, 96) K, ``hours``
    (96,), ``model`` (n_cases, 96) K, ``solution`` (the raw batch; for the frost set, the
    soil variant's), ``frost_kg_m2`` (n_cases, 96), the model's frost at KRC's times."""

    cases: pd.DataFrame
    diff: np.ndarray
    hours: np.ndarray
    model: np.ndarray
    solution: DiurnalSolution
    frost_kg_m2: np.ndarray


def load_krc(krc_dir: str | os.PathLike[str], curves: str = "fixedls") -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per-case table and curves (``krc_gale_curves_<curves>.csv``, or the primary file for
    ``curves="primary"``), checked to share the case order."""
    d = Path(krc_dir)
    name = "krc_gale_curves.csv" if curves == "primary" else f"krc_gale_curves_{curves}.csv"
    cases = pd.read_csv(_find(d, "krc_gale_cases.csv"))
    cur = pd.read_csv(_find(d, name))
    if len(cur) != 96 * len(cases) or not (cur.case_id.to_numpy()[::96] == cases.case_id.to_numpy()).all():
        raise InputError("expected 96 rows per case in the case order of krc_gale_cases.csv", source=d / name)
    return cases, cur


def _find(d: Path, name: str) -> Path:
    """``d/name``, or its xz-compressed copy ``d/name.xz`` (as kept under tests/data/krc)."""
    for p in (d / name, d / (name + ".xz")):
        if p.is_file():
            return p
    raise InputError(f"KRC reference file not found (nor {name}.xz)", source=d / name)


def _at_krc_hours(x: np.ndarray) -> np.ndarray:
    """Model step values (384 per sol, step k ends at 24(k+1)/384 h) at KRC's 0.00..23.75."""
    n = x.shape[-1]
    every = n // 96
    return np.roll(x[..., every - 1::every], 1, axis=-1)


def _compare(cases: pd.DataFrame, cur: pd.DataFrame, cfg: ThermalConfig) -> KRCComparison:
    """Run ``cases`` with KRC's per-case pressure and Sun and compare with ``cur``'s Ts."""
    if cfg.steps_per_sol % 96:
        raise InputError("expected steps_per_sol a multiple of 96", source="config", field="steps_per_sol")
    # KRC's path takes its seasons' pressures from the deck's elevation, as KRC's run did
    krc_path = cfg.frost.start == "krc" or cfg.spinup == "seasonal"
    elevation = cases.elev_m.to_numpy() if krc_path and "elev_m" in cases else None
    sol = solve_diurnal(cases.ti.to_numpy(), cases.albedo.to_numpy(), lat_deg=cases.lat_deg.to_numpy(),
                        ls_deg=cases.ls_deg.to_numpy(), tau=cases.tau.to_numpy(),
                        pressure_pa=cases.p_surf_pa.to_numpy(), elevation_m=elevation,
                        emissivity=cases.emissivity.to_numpy(),
                        slope_deg=cases.slope_deg.to_numpy(), slope_azimuth_deg=cases.slope_az_deg.to_numpy(),
                        sun_dist_au=cases.sun_dist_au.to_numpy(),
                        subsolar_lat_deg=cases.subsolar_lat_deg.to_numpy(), config=cfg)
    return _tabulate(cases, cur, sol, _at_krc_hours(sol.ts_k))


def _tabulate(cases: pd.DataFrame, cur: pd.DataFrame, sol: DiurnalSolution, model: np.ndarray) -> KRCComparison:
    ref = cur.ts_k.to_numpy().reshape(len(cases), 96)
    hours = cur.hour_ltst.to_numpy()[:96]
    diff = model - ref
    win = np.zeros(96, dtype=bool)
    for lo, hi in KRC_WINDOWS:
        win |= (hours >= lo) & (hours <= hi)
    out = cases[["case_id", "ls_deg", "ti", "albedo", "tau", "emissivity", "p_surf_pa"]].copy()
    out["rms_k"] = np.sqrt(np.mean(diff**2, axis=1))
    out["max_abs_k"] = np.abs(diff).max(axis=1)
    out["window_rms_k"] = np.sqrt(np.mean(diff[:, win] ** 2, axis=1))
    out["window_max_abs_k"] = np.abs(diff[:, win]).max(axis=1)
    out["mean_k"] = diff.mean(axis=1)
    out["krc_min_k"] = ref.min(axis=1)
    out["krc_max_k"] = ref.max(axis=1)
    out["model_min_k"] = model.min(axis=1)
    out["model_max_k"] = model.max(axis=1)
    out["n_sols"] = sol.n_sols
    out["converged"] = sol.converged
    out["model_frosted"] = sol.frosted
    frost = np.zeros_like(sol.ts_k) if sol.frost_kg_m2 is None else sol.frost_kg_m2
    return KRCComparison(out, diff, hours, model, sol, _at_krc_hours(frost))


def krc_comparison(krc_dir: str | os.PathLike[str], *, curves: str = "fixedls",
                   config: ThermalConfig | None = None) -> KRCComparison:
    """Run every KRC Gale case with KRC's settings and compare with its curves."""
    cases, cur = load_krc(krc_dir, curves)
    return _compare(cases, cur, config or replace(ThermalConfig(), period_s=88_776.0))


def load_krc_frost(frost_dir: str | os.PathLike[str]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per-case table and curves of KRC's frost set (``krc_frost_cases.csv``, ``krc_frost_curves.csv``)."""
    d = Path(frost_dir)
    found = {n: _find(d, n) for n in ("krc_frost_cases.csv", "krc_frost_curves.csv")}
    cases = pd.read_csv(found["krc_frost_cases.csv"])
    cur = pd.read_csv(found["krc_frost_curves.csv"])
    if len(cur) != 96 * len(cases) or not (cur.case_id.to_numpy()[::96] == cases.case_id.to_numpy()).all():
        raise InputError("expected 96 rows per case in the case order of krc_frost_cases.csv",
                         source=found["krc_frost_curves.csv"])
    return cases, cur


def krc_frost_config(variant: str, base: ThermalConfig | None = None) -> ThermalConfig:
    """KRC's frost settings of the frost set: 146 K fixed frost point, and the frost albedo
    and emissivity of ``variant`` (``"soil"``: the soil's; ``"def"``: 0.65 and 0.95)."""
    if variant not in ("soil", "def"):
        raise InputError(f"expected 'soil' or 'def', found {variant!r}", source="variant")
    cfg = base or replace(ThermalConfig(), period_s=88_776.0)
    albedo, emis = (None, None) if variant == "soil" else (0.65, 0.95)
    return replace(cfg, frost=replace(cfg.frost, enabled=True, frost_point_k=146.0, albedo=albedo,
                                      emissivity=emis))


def krc_frost_comparison(frost_dir: str | os.PathLike[str], *,
                         config: ThermalConfig | None = None) -> KRCComparison:
    """Run every case of KRC's frost set (both variants) and compare with its curves.

    The per-case table adds KRC's ``frost_variant``, ``frost_at_start``, ``frost_all_sol``
    and ``frost_albedo_all_sol`` (the season-long frost albedo KRC applies to bare ground
    when a season begins frosted, which gisslip does not copy).
    """
    cases, cur = load_krc_frost(frost_dir)
    parts = []
    for variant in ("soil", "def"):
        sel = (cases.frost_variant == variant).to_numpy()
        c = cases[sel].reset_index(drop=True)
        rows = np.repeat(sel, 96)
        parts.append((sel, _compare(c, cur[rows].reset_index(drop=True), krc_frost_config(variant, config))))
    n = len(cases)
    diff = np.empty((n, 96))
    model = np.empty((n, 96))
    frost = np.empty((n, 96))
    tables = []
    for sel, comp in parts:
        diff[sel] = comp.diff
        model[sel] = comp.model
        frost[sel] = comp.frost_kg_m2
        t = comp.cases.copy()
        t.index = np.flatnonzero(sel)
        tables.append(t)
    out = pd.concat(tables).sort_index()
    for col in ("frost_variant", "slope_deg", "frost_at_start", "frost_all_sol", "frost_albedo_all_sol",
                "frost_kg_m2_max"):
        out[col] = cases[col].to_numpy()
    return KRCComparison(out, diff, parts[0][1].hours, model, parts[0][1].solution, frost)


def load_krc_set(set_dir: str | os.PathLike[str], name: str) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per-case table and curves of a KRC set made with the repository's recipe (``tools/krc``):
    ``krc_<name>_cases.csv`` and ``krc_<name>_curves.csv`` (or their ``.xz``) in ``set_dir``."""
    d = Path(set_dir)
    found = {k: _find(d, f"krc_{name}_{k}.csv") for k in ("cases", "curves")}
    cases = pd.read_csv(found["cases"])
    cur = pd.read_csv(found["curves"])
    if len(cur) != 96 * len(cases) or not (cur.case_id.to_numpy()[::96] == cases.case_id.to_numpy()).all():
        raise InputError(f"expected 96 rows per case in the case order of krc_{name}_cases.csv",
                         source=found["curves"])
    return cases, cur


def krc_set_comparison(set_dir: str | os.PathLike[str], name: str, *,
                       config: ThermalConfig | None = None) -> KRCComparison:
    """Run every case of a recipe-made KRC set with KRC's settings and compare with its curves.

    Each case runs with its own frost variant (``frost_variant`` ``soil`` or ``def``, KRC's
    146 K frost point, :func:`krc_frost_config`); the table adds ``lat_deg``, ``slope_deg``,
    ``slope_az_deg``, ``frost_variant`` and KRC's ``frost_flag``.
    """
    cases, cur = load_krc_set(set_dir, name)
    variants = cases.frost_variant.fillna("def").replace("", "def").to_numpy()
    n = len(cases)
    diff, model, frost = np.empty((n, 96)), np.empty((n, 96)), np.empty((n, 96))
    tables, first = [], None
    for variant in ("soil", "def"):
        sel = variants == variant
        if not sel.any():
            continue
        c = cases[sel].reset_index(drop=True)
        comp = _compare(c, cur[np.repeat(sel, 96)].reset_index(drop=True), krc_frost_config(variant, config))
        diff[sel], model[sel], frost[sel] = comp.diff, comp.model, comp.frost_kg_m2
        t = comp.cases.copy()
        t.index = np.flatnonzero(sel)
        tables.append(t)
        first = first or comp
    if first is None:
        raise InputError(f"no cases in krc_{name}_cases.csv", source=set_dir)
    out = pd.concat(tables).sort_index()
    for col in ("lat_deg", "slope_deg", "slope_az_deg", "frost_variant", "frost_flag"):
        out[col] = cases[col].to_numpy()
    return KRCComparison(out, diff, first.hours, model, first.solution, frost)


def write_krc_report(comp: KRCComparison, out_dir: str | os.PathLike[str], *, name: str = "krc_comparison",
                     what: str = "Gale cases") -> tuple[Path, Path]:
    """Write ``<name>.csv`` (per case) and ``<name>.png`` under ``out_dir``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from gisslip._atomic import atomic_path, write_text_atomic

    out = Path(out_dir)
    csv = write_text_atomic(out / f"{name}.csv", comp.cases.to_csv(index=False, float_format="%.4f"))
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
    fig.suptitle(f"gisslip vs KRC, {len(comp.cases)} {what}: worst RMS {comp.cases.rms_k.max():.2f} K, "
                 f"worst window |diff| {comp.cases.window_max_abs_k.max():.2f} K")
    fig.tight_layout()
    png = out / f"{name}.png"
    with atomic_path(png) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    return csv, png


#: The frost set's example case (README section 6): KRC's two frost variants differ by 24 K by day.
FROST_EXAMPLE = "fr_s45_ls090_ti0030_a0.15_tau0.30_s00az000_e1.00"


def plot_frost_example(frost_dir: str | os.PathLike[str], png: str | os.PathLike[str], *,
                       case: str = FROST_EXAMPLE) -> Path:
    """Plot KRC and gisslip side by side for both frost variants of ``case`` (Ts and frost mass).

    KRC's default variant gives bare ground the frost albedo for the whole season when the
    season began frosted; gisslip uses the frost albedo only while frost is on the ground.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from gisslip._atomic import atomic_path

    cases, cur = load_krc_frost(frost_dir)
    amount = pd.read_csv(_find(Path(frost_dir), "krc_frost_amount.csv"))
    fig = Figure(figsize=(10, 4))
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    for variant, colour in (("soil", "C0"), ("def", "C3")):
        cid = f"{case}_af{variant}"
        c = cases[cases.case_id == cid].reset_index(drop=True)
        if c.empty:
            raise InputError(f"case {cid} not in the frost set", source=frost_dir)
        rows = cur[cur.case_id == cid].reset_index(drop=True)
        comp = _compare(c, rows, krc_frost_config(variant))
        label = "soil albedo/emissivity" if variant == "soil" else "frost albedo 0.65, emissivity 0.95"
        ax1.plot(comp.hours, rows.ts_k, color=colour, lw=2.5, alpha=0.4, label=f"KRC, {label}")
        ax1.plot(comp.hours, comp.model[0], color=colour, lw=1, label=f"gisslip, {label}")
        m = amount[amount.case_id == cid].frost_kg_m2.to_numpy()
        ax2.plot(comp.hours, m, color=colour, lw=2.5, alpha=0.4, label=f"KRC, {variant}")
        ax2.plot(comp.hours, comp.frost_kg_m2[0], color=colour, lw=1, label=f"gisslip, {variant}")
    ax1.axhline(146.0, color="k", lw=0.6, ls=":")
    ax1.set_xlabel("LTST (h)")
    ax1.set_ylabel("surface temperature (K)")
    ax1.legend(fontsize=7)
    ax2.set_xlabel("LTST (h)")
    ax2.set_ylabel("CO2 frost (kg m$^{-2}$)")
    ax2.legend(fontsize=7)
    fig.suptitle(f"{case}: -45 deg, Ls 90, TI 30, albedo 0.15 (frost point 146 K)", fontsize=9)
    fig.tight_layout()
    out = Path(png)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    return out
