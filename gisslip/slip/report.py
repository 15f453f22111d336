"""The paper's Table II (and Figs. 7-8) from a training table, plus model selection over K.

:func:`table2` computes, :func:`table2_report` computes and writes::

    DIR/table2.md                       the table (RMSE and CRPS), calibration, thresholds,
                                        model selection, conventions
    DIR/table2.json                     {"rmse": {MODEL: {MODE: {"best_fit", "cv"}}},
                                         "crps": {MODEL: {MODE: {"best_fit", "cv"}}},
                                         "calibration": {MODEL: {MODE: {"ece", ...}}},
                                         "thresholds": {MODEL: {MODE: t}}, ...}
    DIR/models/MODEL_MODE.json          every best-fit model (MixtureOfExperts.save)
    DIR/fig7_slip_vs_slope.png          slip vs slope coloured by TI (THEMIS, GTS)
    DIR/fig8_experts.png                expert curves, 2-sigma bands, samples by expert
    DIR/fig_reliability.png             reliability of the CV's P(slip > limit) (issue 24)

CRPS and calibration are of the predictive distribution (:mod:`gisslip.slip.predictive`)
with every uncertainty the table states (``slope_sd``, ``ti_gts_sd``, ``ti_themis_sd``
columns), the fit's Laplace parameter covariance and the between-site variance (see
:mod:`gisslip.slip.calibration`); the RMSE stays that of ``predict``, as the paper's.

MODE is ``no_resampling`` or ``resampling``; MODEL is a name like ``single``,
``two_expert_gts``, ``three_expert_themis`` (see :func:`parse_model`).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np
import pandas as pd

from gisslip._atomic import atomic_path, write_text_atomic
from gisslip.errors import InputError
from gisslip.overwrite import refuse_overwrite
from gisslip.progress import bar
from gisslip.slip.calibration import (
    Reliability,
    default_limits,
    ece_summary,
    loso_predictive,
    loso_site_variance,
    pooled_reliability,
    predict_rows,
    scores,
    site_variance,
    with_site_variance,
)
from gisslip.slip.cv import BestFit, best_fit, clone, weighted_rmse
from gisslip.slip.data import resample_weights, site_labels, validate_training_table
from gisslip.slip.model import MixtureOfExperts
from gisslip.slip.predictive import Predictive
from gisslip.slip.values import ArrayValue

__all__ = ["ModelSpec", "parse_model", "DEFAULT_MODELS", "MODES", "Table2", "table2", "table2_report", "Figures"]

Mode = Literal["no_resampling", "resampling"]
MODES: tuple[Mode, Mode] = ("no_resampling", "resampling")
DEFAULT_MODELS = ("single", "two_expert_themis", "two_expert_gts")
_WORDS = {"one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7, "eight": 8, "nine": 9}
_INSTRUMENTS = {"gts": "ti_gts", "themis": "ti_themis"}
_LABELS = {"single": "Single Expert (Slope Only)"}


@dataclass(frozen=True)
class ModelSpec:
    """One row of Table II: a name, the number of experts and the TI column used."""

    name: str
    n_experts: int
    ti_column: str | None

    @property
    def label(self) -> str:
        if self.name in _LABELS:
            return _LABELS[self.name]
        word = {v: k for k, v in _WORDS.items()}.get(self.n_experts, str(self.n_experts))
        inst = (self.ti_column or "").replace("ti_", "").upper()
        return f"{word.capitalize()}-Expert {inst}"


def parse_model(name: str) -> ModelSpec:
    """``single`` or ``<K>_expert_<gts|themis>`` with K a word (``two``) or a digit (``2``).

    Examples
    --------
    >>> parse_model("two_expert_gts")
    ModelSpec(name='two_expert_gts', n_experts=2, ti_column='ti_gts')
    >>> parse_model("3_expert_themis").n_experts
    3
    """
    if name == "single":
        return ModelSpec("single", 1, None)
    parts = name.split("_")
    if len(parts) == 3 and parts[1] == "expert" and parts[2] in _INSTRUMENTS:
        k = _WORDS.get(parts[0]) or (int(parts[0]) if parts[0].isdigit() else None)
        if k:
            return ModelSpec(name, k, _INSTRUMENTS[parts[2]])
    raise InputError("expected 'single' or '<K>_expert_<gts|themis>' (e.g. 'two_expert_gts')",
                     source="models", field=name)


@dataclass(eq=False)
class Table2(ArrayValue):
    """The numbers of the report.

    Attributes
    ----------
    rmse : dict
        ``rmse[model][mode] = {"best_fit": x, "cv": x}``, percent points.
    thresholds : dict
        ``thresholds[model][mode]``: learned TI threshold of a two-expert model (None else).
    models : dict
        ``models[(model, mode)]``: the best-fit :class:`MixtureOfExperts`.
    model_selection : dict or None
        CV RMSE and BIC over ``n_experts = 1..max_experts`` per TI source and mode.
    info : dict
        Rows, sites, conventions, timings.
    files : dict
        Written files by role (empty until :func:`table2_report`).
    crps : dict
        ``crps[model][mode] = {"best_fit": x, "cv": x}``, percent (mean CRPS, weighted as the RMSE).
    calibration : dict
        ``calibration[model][mode]``: the CV's ECE with its site-bootstrap interval and the ECE
        of calibrated forecasts (:func:`~gisslip.slip.calibration.ece_summary`), 90 % coverage,
        between-site sd, limits.
    reliability : dict
        ``reliability[(model, mode)]``: the CV's pooled :class:`~gisslip.slip.calibration.Reliability`.
    """

    rmse: dict
    thresholds: dict
    models: dict
    model_selection: dict | None
    specs: tuple
    info: dict
    cv_predictions: dict = field(default_factory=dict)
    files: dict = field(default_factory=dict)
    crps: dict = field(default_factory=dict)
    calibration: dict = field(default_factory=dict)
    reliability: dict = field(default_factory=dict)

    def to_json_dict(self) -> dict:
        out = {"rmse": self.rmse, "thresholds": self.thresholds}
        if self.crps:
            out["crps"] = self.crps
            out["calibration"] = self.calibration
        if self.model_selection is not None:
            out["model_selection"] = self.model_selection
        out["info"] = self.info
        return out

    def markdown(self) -> str:
        f = lambda v: "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.1f}"  # noqa: E731
        lines = [
            "# Table II: slip prediction RMSE and CRPS (percent points)",
            "",
            "| Model | No resampling: Best-fit | No resampling: CV | Resampling: Best-fit | Resampling: CV "
            "| No resampling: CRPS best-fit | No resampling: CRPS CV | Resampling: CRPS best-fit "
            "| Resampling: CRPS CV |",
            "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
        ]
        g = lambda v: "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.2f}"  # noqa: E731
        for spec in self.specs:
            r = self.rmse[spec.name]
            c = self.crps.get(spec.name, {m: {"best_fit": None, "cv": None} for m in MODES})
            lines.append(f"| {spec.label} | {f(r['no_resampling']['best_fit'])} | {f(r['no_resampling']['cv'])} "
                         f"| {f(r['resampling']['best_fit'])} | {f(r['resampling']['cv'])} "
                         f"| {g(c['no_resampling']['best_fit'])} | {g(c['no_resampling']['cv'])} "
                         f"| {g(c['resampling']['best_fit'])} | {g(c['resampling']['cv'])} |")
        if self.calibration:
            lines += ["", "## Calibration of P(slip > limit), leave one site out", "",
                      "| Model | Mode | CRPS CV | ECE | 90 % interval coverage | between-site sd (%) |",
                      "| --- | --- | ---: | ---: | ---: | ---: |"]
            for spec in self.specs:
                for mode in MODES:
                    cal = self.calibration[spec.name][mode]
                    lines.append(f"| {spec.label} | {mode.replace('_', ' ')} | {g(self.crps[spec.name][mode]['cv'])} "
                                 f"| {cal['ece']:.3f} | {cal['coverage_90']:.3f} | {f(cal['site_sd_pct'])} |")
            lims = next(iter(next(iter(self.calibration.values())).values()))["limits_pct"]
            lines += ["", f"Limits pooled in the ECE: {', '.join(f'{v:g}' for v in lims)} % (the observed "
                      "slip's 25, 50, 75 and 90 % quantiles); ten equal-width probability bins. "
                      "Between-site variance: the log-score maximum on the other sites' CV rows."]
            lines += self._ece_floor_lines()
        lines += ["", "## Learned TI thresholds (J m^-2 K^-1 s^-1/2)", "",
                  "| Model | No resampling | Resampling |", "| --- | ---: | ---: |"]
        for spec in self.specs:
            t = self.thresholds[spec.name]
            if spec.n_experts == 2:
                lines.append(f"| {spec.label} | {f(t['no_resampling'])} | {f(t['resampling'])} |")
        if self.model_selection:
            lines += ["", "## Model selection over the number of experts", "",
                      "CV: leave-one-site-out RMSE (percent points); BIC on the real rows of the best fit.", "",
                      "| TI | Mode | K | CV RMSE | BIC |", "| --- | --- | ---: | ---: | ---: |"]
            for col, modes in self.model_selection["scores"].items():
                for mode, ks in modes.items():
                    for k, sc in ks.items():
                        lines.append(f"| {col} | {mode} | {k} | {f(sc['cv'])} | {f(sc['bic'])} |")
            lines += [""] + [f"- best K by {crit}: " + ", ".join(
                f"{col}/{mode}: {k}" for col, modes in self.model_selection[f"best_by_{crit}"].items()
                for mode, k in modes.items()) for crit in ("cv", "bic")]
        i = self.info
        lines += ["", "## Conventions", "",
                  f"- {i['n_rows']} rows from {i['n_sites']} sites; four synthetic constraint points "
                  f"(+/-100 % at +/-{i['slope_max_deg']:g} deg, at each instrument's min and max TI) "
                  "in every training set, never scored.",
                  "- RMSE = sqrt(sum w (y - yhat)^2 / sum w) over the real rows; w = 1 without "
                  "resampling, w = n_max / n_site with it (every site the same total weight).",
                  "- CV: leave one site out; the left-out sites' predictions are pooled into one RMSE.",
                  "- CRPS: the mean continuous ranked probability score of the predictive mixture (slope, "
                  "TI and parameter uncertainty, plus a between-site variance from the other sites' CV "
                  "residuals), weighted as the RMSE; lower is better.",
                  f"- Experts: degree {i['degree']} in s = slope/{i['slope_max_deg']:g} deg, ridge "
                  f"{i['ridge']:g} (intercept {'penalised' if i['penalize_intercept'] else 'not penalised'}), "
                  f"{'monotone' if i['monotone'] else 'unconstrained'}.", ""]
        return "\n".join(lines)


    def _ece_floor_lines(self) -> list[str]:
        """The observed ECE beside the ECE of forecasts calibrated by construction (its noise floor)."""
        lines = ["", "## What an ECE of this size means", "",
                 "ECE of the CV with its 95 % interval over sites drawn with replacement, beside the ECE of "
                 "outcomes drawn from the same predictive distributions (calibrated by construction; "
                 "1000 draws): independent drives, and drives sharing their site's error with the "
                 "intra-site correlation rho of the CV's own normal scores. p: the fraction of calibrated "
                 "draws with an ECE at least the observed one.", "",
                 "| Model | Mode | ECE | 95 % interval | calibrated, independent: mean | 95 % | p "
                 "| rho | calibrated, site-correlated: mean | 95 % | p |",
                 "| --- | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for spec in self.specs:
            for mode in MODES:
                cal = self.calibration[spec.name][mode]
                ind, cor = cal["calibrated_independent"], cal["calibrated_site_correlated"]
                lo, hi = cal["ece_interval_95"]
                lines.append(f"| {spec.label} | {mode.replace('_', ' ')} | {cal['ece']:.3f} | [{lo:.3f}, {hi:.3f}] "
                             f"| {ind['mean']:.3f} | {ind['q95']:.3f} | {ind['p_value']:.3f} | {cor['rho']:.2f} "
                             f"| {cor['mean']:.3f} | {cor['q95']:.3f} | {cor['p_value']:.3f} |")
        return lines


def _ti(table: pd.DataFrame, spec: ModelSpec) -> np.ndarray | None:
    return None if spec.ti_column is None else table[spec.ti_column].to_numpy(float)


def table2(table: pd.DataFrame, *, models=DEFAULT_MODELS, estimator: MixtureOfExperts | None = None,
           max_experts: int | None = 3, constraint_points: bool = True, show_progress: bool = True,
           source: object = "training table") -> Table2:
    """Compute Table II (best-fit and leave-one-site-out RMSE, with and without resampling).

    Parameters
    ----------
    table : pandas.DataFrame
        Training table (validated here; see :mod:`gisslip.slip.data`).
    models : sequence of str or ModelSpec
        Rows of the table (default: single, two-expert THEMIS, two-expert GTS).
    estimator : MixtureOfExperts, optional
        Hyper-parameters shared by every model (``n_experts`` is set per model);
        defaults to the paper's (degree 5, ridge 1, monotone, 18 deg).
    max_experts : int or None, default 3
        Model selection over ``n_experts = 1..max_experts`` for both TI sources and both
        modes (CV RMSE and BIC); None or 0 skips it.
    constraint_points : bool, default True
        Add the paper's synthetic points to every training set.
    show_progress : bool, default True
        Progress bar over the fits (interactive terminals only).

    Returns
    -------
    Table2
    """
    started = time.perf_counter()
    table = validate_training_table(table, source=source)
    specs = tuple(s if isinstance(s, ModelSpec) else parse_model(s) for s in models)
    if not specs:
        raise InputError("expected at least one model", source="models")
    base = estimator if estimator is not None else MixtureOfExperts()
    rows = _Rows.of(table, source)
    scored = {(s.n_experts, None if s.n_experts == 1 else s.ti_column) for s in specs}
    results, row_scores = _fit_all(rows, _jobs(specs, max_experts), base, constraint_points, source, scored)
    rmse, thresholds, fitted, cvpred = _table_rows(specs, results)
    crps, calibration, reliab = _probabilistic_scores(specs, row_scores)
    selection = _model_selection(rows, results, int(max_experts)) if max_experts else None
    info = {
        "n_rows": int(rows.x.size), "n_sites": rows.n_sites,
        "sites": {str(s): int(c) for s, c in zip(*np.unique(rows.site, return_counts=True), strict=True)},
        "slope_max_deg": float(base.slope_max_deg), "degree": int(base.degree), "ridge": float(base.ridge),
        "monotone": bool(base.monotone), "penalize_intercept": bool(base.penalize_intercept),
        "constraint_points": bool(constraint_points),
        "rmse_convention": "sqrt(sum w r^2 / sum w) over real rows; w = 1 (no_resampling) or n_max/n_site "
                           "(resampling); CV pools the left-out sites' predictions",
        "units": {"rmse": "percent points", "thresholds": "J m^-2 K^-1 s^-1/2"},
        "seconds": round(time.perf_counter() - started, 3),
    }
    return Table2(rmse, thresholds, fitted, selection, specs, info, cvpred, crps=crps, calibration=calibration,
                  reliability=reliab)


class _Rows(NamedTuple):
    """The training table as the arrays every fit of the report shares."""

    table: pd.DataFrame
    x: np.ndarray
    y: np.ndarray
    site: np.ndarray
    n_sites: int
    weights: dict[str, np.ndarray]

    @classmethod
    def of(cls, table: pd.DataFrame, source: object) -> _Rows:
        site = site_labels(table)
        n_sites = int(np.unique(site).size)
        if n_sites < 2:
            raise InputError(f"leave-one-site-out needs at least two sites, found {n_sites}", source=source,
                             field="site")
        x = table["slope_deg"].to_numpy(float)
        weights = {"no_resampling": np.ones(x.size), "resampling": resample_weights(site)}
        return cls(table, x, table["slip_pct"].to_numpy(float), site, n_sites, weights)

    def ti(self, col: str | None) -> np.ndarray | None:
        return None if col is None else self.table[col].to_numpy(float)

    def sd(self, col: str | None) -> np.ndarray | None:
        """The optional standard deviation column ``col`` (None: absent, taken as 0)."""
        return None if col is None or col not in self.table.columns else self.table[col].to_numpy(float)


# (n_experts, TI column or None, mode) -> (best fit, CV RMSE, CV predictions, CV predictive)
_Results = dict[tuple[int, str | None, str], tuple[BestFit, float, np.ndarray, Predictive]]
# (n_experts, TI column or None, mode) of a row of the table -> (CRPS, calibration, reliability)
_Scores = dict[tuple[int, str | None, str], tuple[dict, dict, Reliability]]


def _jobs(specs: tuple[ModelSpec, ...], max_experts: int | None) -> list[tuple[int, str | None]]:
    """Distinct (n_experts, TI column) fits: the table's rows, then the model selection's."""
    jobs: list[tuple[int, str | None]] = [(s.n_experts, s.ti_column) for s in specs]
    if max_experts:
        jobs += [(k, col) for col in ("ti_gts", "ti_themis") for k in range(1, int(max_experts) + 1)]
    # A single expert ignores TI: one job whatever the column.
    return list(dict.fromkeys((k, None if k == 1 else col) for k, col in jobs))


def _fit_all(rows: _Rows, jobs: list[tuple[int, str | None]], base: MixtureOfExperts, constraint_points: bool,
             source: object, scored: set[tuple[int, str | None]]) -> tuple[_Results, _Scores]:
    """Best fit and leave-one-site-out predictions of every job in both modes, and the
    probabilistic scores of the jobs ``scored`` (the table's rows; :func:`_row_scores`).

    The (job, mode) fits are independent: with two or more CPUs they run in forked worker
    processes (:func:`_fit_pool`), the heaviest (most experts) first, each with its scores;
    each is the same computation as in this process, so the results are the same to the bit.
    """
    tasks = sorted(((k, col, mode) for k, col in jobs for mode in MODES), key=lambda t: -t[0])
    if tasks and tasks[0][0] > 1:  # the mixture's compiled gate step, loaded before the workers fork
        from gisslip.slip.gate_kernel import load

        load()
    results: _Results = {}
    row_scores: _Scores = {}
    limits = default_limits(rows.y)
    args = [(rows, task, base, constraint_points, source, limits if task[:2] in scored else None) for task in tasks]
    with bar(desc="Table II fits", total=len(tasks) * (rows.n_sites + 1), unit="fit") as pbar, \
            _fit_pool(len(tasks)) as pool:
        done = (_fit_one(*a) for a in args) if pool is None else pool.map(_fit_one, *zip(*args, strict=True))
        for task, (result, row) in zip(tasks, done, strict=True):
            results[task] = result
            if row is not None:
                row_scores[task] = row
            pbar.update(rows.n_sites + 1)
    return {(k, col, mode): results[(k, col, mode)] for k, col in jobs for mode in MODES}, row_scores


#: Worker processes of Table II's fits (at most; never more than the CPUs this process may use).
FIT_WORKERS = 2


@contextlib.contextmanager
def _fit_pool(n_tasks: int, at_most: int = FIT_WORKERS) -> Iterator[Any]:
    """A pool of forked workers for the fits, or None (one CPU, one task, or no ``fork`` here).
    ``at_most`` 1: one worker, on a second CPU (the caller goes on meanwhile)."""
    import multiprocessing

    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cpus = os.cpu_count() or 1
    workers = min(at_most, cpus, n_tasks)
    if cpus < 2 or min(FIT_WORKERS, n_tasks) < 2 or "fork" not in multiprocessing.get_all_start_methods():
        yield None
        return
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("fork")) as pool:
        yield pool


def _fit_one(rows: _Rows, task: tuple[int, str | None, str], base: MixtureOfExperts, constraint_points: bool,
             source: object, limits: tuple[float, ...] | None
             ) -> tuple[tuple[BestFit, float, np.ndarray, Predictive], tuple[dict, dict, Reliability] | None]:
    """One job in one mode: the best fit, the CV RMSE, the CV predictions and predictive
    distributions; with ``limits`` (a row of the table) its scores too (:func:`_row_scores`)."""
    k, col, mode = task
    t = rows.ti(col)
    model = clone(base).set_params(n_experts=k)
    w = rows.weights[mode]
    try:
        fit = best_fit(model, rows.x, rows.y, t, w, constraint_points=constraint_points)
        pred, dist = loso_predictive(model, rows.x, rows.y, t, rows.site, w, slope_sd=rows.sd("slope_sd"),
                                     ti_sd=rows.sd(None if col is None else f"{col}_sd"),
                                     constraint_points=constraint_points)
    except InputError as exc:  # name the table and column, not the fit's own argument
        raise InputError(f"{exc.reason} (fitting {k} expert(s), {mode.replace('_', ' ')})",
                         source=source, field=col if exc.source == "ti" else exc.source) from None
    row = None if limits is None else _row_scores(rows, task, fit, dist, limits)
    return (fit, weighted_rmse(rows.y, pred, w), pred, dist), row


def _table_rows(specs: tuple[ModelSpec, ...], results: _Results) -> tuple[dict, dict, dict, dict]:
    """RMSE, thresholds, best-fit models and CV predictions of the table's rows."""
    rmse: dict = {}
    thresholds: dict = {}
    fitted: dict = {}
    cvpred: dict = {}
    for spec in specs:
        col = None if spec.n_experts == 1 else spec.ti_column
        rmse[spec.name], thresholds[spec.name] = {}, {}
        for mode in MODES:
            fit, cv, pred, _ = results[(spec.n_experts, col, mode)]
            rmse[spec.name][mode] = {"best_fit": fit.rmse, "cv": cv}
            thr = fit.model.ti_threshold_
            thresholds[spec.name][mode] = None if math.isnan(thr) else float(thr)
            fitted[(spec.name, mode)] = fit.model
            cvpred[(spec.name, mode)] = pred
    return rmse, thresholds, fitted, cvpred


def _row_scores(rows: _Rows, task: tuple[int, str | None, str], fit: BestFit, dist: Predictive,
                limits: tuple[float, ...]) -> tuple[dict, dict, Reliability]:
    """CRPS (best fit, CV), the CV's calibration and reliability diagram of one row of the table
    in one mode.

    The CV's between-site variance comes from the other sites' CV residuals; the best fit
    gets the one of all the CV residuals (``site_var_``, set here and saved with the model).
    """
    _, col, mode = task
    w = rows.weights[mode]
    cv_dist = with_site_variance(dist, loso_site_variance(dist, rows.y, rows.site, w))
    cv = scores(cv_dist, rows.y, w, limits)
    tau2 = site_variance(dist, rows.y, w)
    fit.model.set_site_variance(tau2)
    sd_ti = rows.sd(None if col is None else f"{col}_sd")
    own = predict_rows(fit.model, rows.x, rows.ti(col), rows.sd("slope_sd"), sd_ti)
    crps = {"best_fit": scores(own, rows.y, w, limits)["crps"], "cv": cv["crps"]}
    calibration = {**ece_summary(cv_dist, rows.y, limits, rows.site, w), "coverage_90": cv["coverage_90"],
                   "site_sd_pct": math.sqrt(tau2), "limits_pct": cv["limits_pct"]}
    return crps, calibration, pooled_reliability(cv_dist, rows.y, limits, w)


def _probabilistic_scores(specs: tuple[ModelSpec, ...], row_scores: _Scores) -> tuple[dict, dict, dict]:
    """CRPS, calibration and reliability of every row of the table (:func:`_row_scores`), by model and mode."""
    crps: dict = {}
    calibration: dict = {}
    reliab: dict = {}
    for spec in specs:
        col = None if spec.n_experts == 1 else spec.ti_column
        crps[spec.name], calibration[spec.name] = {}, {}
        for mode in MODES:
            crps[spec.name][mode], calibration[spec.name][mode], reliab[(spec.name, mode)] = \
                row_scores[(spec.n_experts, col, mode)]
    return crps, calibration, reliab


def _model_selection(rows: _Rows, results: _Results, max_experts: int) -> dict:
    """CV RMSE and BIC over ``n_experts = 1..max_experts`` per TI source and mode, and the best K of each."""
    scores: dict = {}
    best_cv: dict = {}
    best_bic: dict = {}
    for col in ("ti_gts", "ti_themis"):
        t = rows.ti(col)
        scores[col], best_cv[col], best_bic[col] = {}, {}, {}
        for mode in MODES:
            per_k = {}
            for k in range(1, max_experts + 1):
                fit, cv, _, _ = results[(k, None if k == 1 else col, mode)]
                w = None if mode == "no_resampling" else rows.weights[mode]
                per_k[str(k)] = {"cv": cv, "bic": fit.model.bic(rows.x, rows.y, t if k > 1 else None, w)}
            scores[col][mode] = per_k
            best_cv[col][mode] = int(min(per_k, key=lambda kk: per_k[kk]["cv"]))
            best_bic[col][mode] = int(min(per_k, key=lambda kk: per_k[kk]["bic"]))
    return {"scores": scores, "best_by_cv": best_cv, "best_by_bic": best_bic,
            "bic_convention": "-2 logL + p ln n on the real rows of the best fit; with resampling the "
                              "weights are rescaled to sum to n"}


# ---------------------------------------------------------------------------- figures
def _figure(nrows: int, ncols: int = 1, size=(7.0, 7.5)):
    # The object API with an Agg canvas: no pyplot global state, no display needed.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


def _save(fig, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    return path


def plot_fig7(table: pd.DataFrame, result: Table2, path: Path, mode: Mode = "resampling") -> Path:
    """Slip vs slope coloured by TI, THEMIS (top) and GTS (bottom), with model curves."""
    fig, axes = _figure(2, 1)
    x = table["slope_deg"].to_numpy(float)
    y = table["slip_pct"].to_numpy(float)
    smax = float(result.info["slope_max_deg"])
    grid = np.linspace(min(-2.0, x.min()), smax, 200)
    single = result.models.get(("single", mode))
    for ax, col, inst in ((axes[0, 0], "ti_themis", "THEMIS"), (axes[1, 0], "ti_gts", "GTS")):
        sc = ax.scatter(x, y, c=table[col].to_numpy(float), cmap="viridis", s=18, edgecolors="none")
        fig.colorbar(sc, ax=ax, label=f"TI {inst} (J m$^{{-2}}$ K$^{{-1}}$ s$^{{-1/2}}$)")
        for spec in result.specs:
            if spec.ti_column == col and spec.n_experts >= 2:
                model = result.models[(spec.name, mode)]
                means = model.expert_means(grid)
                for kk in range(means.shape[1]):
                    ax.plot(grid, np.clip(means[:, kk], -100, 100), lw=1.8,
                            label=f"{spec.label} expert {kk}")
        if single is not None:
            ax.plot(grid, single.predict(grid), color="k", lw=1.5, label="single expert")
        ax.set_xlim(grid[0], smax)
        ax.set_ylim(-20, 100)
        ax.set_xlabel("slope (deg)")
        ax.set_ylabel("slip (%)")
        ax.set_title(f"Slip vs slope, coloured by {inst} TI ({mode.replace('_', ' ')} models)")
        ax.legend(fontsize=7, loc="upper left")
    return _save(fig, path)


def plot_fig8(table: pd.DataFrame, result: Table2, path: Path, model_name: str = "two_expert_gts",
              mode: Mode = "resampling") -> Path | None:
    """Expert curves with 2-sigma bands; samples coloured by most likely expert, sized by weight."""
    if (model_name, mode) not in result.models:
        candidates = [n for (n, m) in result.models if m == mode and result.models[(n, m)].n_experts >= 2]
        if not candidates:
            return None
        model_name = candidates[0]
    model = result.models[(model_name, mode)]
    spec = next(s for s in result.specs if s.name == model_name)
    x = table["slope_deg"].to_numpy(float)
    y = table["slip_pct"].to_numpy(float)
    t = table[spec.ti_column].to_numpy(float)
    w = resample_weights(site_labels(table)) if mode == "resampling" else np.ones(x.size)
    expert = np.argmax(model.responsibilities(x, y, t), axis=1)
    smax = float(result.info["slope_max_deg"])
    grid = np.linspace(min(-2.0, x.min()), smax, 200)
    fig, axes = _figure(1, 1, size=(7.0, 4.8))
    ax = axes[0, 0]
    colors = ["tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple"]
    means = model.expert_means(grid)
    for kk in range(model.n_experts):
        c = colors[kk % len(colors)]
        mu, sg = means[:, kk], model.sigmas_[kk]
        ax.plot(grid, mu, color=c, lw=2, label=f"expert {kk} (sigma {sg:.1f} %)")
        ax.fill_between(grid, mu - 2 * sg, mu + 2 * sg, color=c, alpha=0.15)
        sel = expert == kk
        ax.scatter(x[sel], y[sel], s=12 * w[sel] / w.mean(), color=c, alpha=0.6, edgecolors="none")
    single = result.models.get(("single", mode))
    if single is not None:
        ax.plot(grid, single.predict(grid), color="k", lw=1.5, label="single expert mean")
    thr = model.ti_threshold_
    title = f"{spec.label}, {mode.replace('_', ' ')}"
    if not math.isnan(thr):
        title += f"; TI threshold {thr:.0f}"
    ax.set_title(title)
    ax.set_xlim(grid[0], smax)
    ax.set_ylim(-40, 100)
    ax.set_xlabel("slope (deg)")
    ax.set_ylabel("slip (%)")
    ax.legend(fontsize=8, loc="upper left")
    return _save(fig, path)


def plot_reliability(result: Table2, path: Path) -> Path | None:
    """Reliability diagram of the CV's ``P(slip > limit)``: one panel per mode, one curve per model."""
    if not result.reliability:
        return None
    fig, axes = _figure(1, 2, size=(10.0, 4.8))
    for ax, mode in zip(axes[0], MODES, strict=True):
        ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="perfect")
        for spec in result.specs:
            rel: Reliability = result.reliability[(spec.name, mode)]
            used = rel.weight > 0
            line, = ax.plot(rel.prob[used], rel.freq[used], marker="o", lw=1.5,
                            label=f"{spec.label} (ECE {rel.ece:.3f})")
            size = 200 * rel.weight[used] / rel.weight.sum()
            ax.scatter(rel.prob[used], rel.freq[used], s=size, color=line.get_color(), alpha=0.3, edgecolors="none")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_aspect("equal")
        ax.set_xlabel("predicted P(slip > limit)")
        ax.set_ylabel("observed frequency")
        ax.set_title(f"Leave-one-site-out reliability, {mode.replace('_', ' ')}")
        ax.legend(fontsize=7, loc="upper left")
    return _save(fig, path)


class Figures:
    """The report's three figures, drawn side by side in forked workers where there are two
    CPUs (the same bytes as drawn here), while the caller goes on: :meth:`wait` gives their
    paths by role (a figure with nothing to show is left out). Leaving the block waits too."""

    #: The figures (role, file name): each is replaced as a whole, when it is drawn.
    FILES = (("fig7", "fig7_slip_vs_slope.png"), ("fig8", "fig8_experts.png"),
             ("fig_reliability", "fig_reliability.png"))

    def __init__(self, made: list[tuple[str, Future]], stack: contextlib.ExitStack) -> None:
        self._made, self._stack = made, stack

    @classmethod
    def start(cls, table: pd.DataFrame, result: Table2, out_dir: str | os.PathLike[str], *,
              workers: int = FIT_WORKERS) -> Figures:
        """Begin drawing the figures of ``result`` (of the training table ``table``) into ``out_dir``,
        in up to ``workers`` processes (1: one after another in one, while this process works on
        the other CPU: the worker imports matplotlib once, not once each).

        The figures there go first: a process killed while they are drawn leaves none, never
        an earlier fit's beside the new models.
        """
        out = Path(out_dir)
        table = validate_training_table(table)
        for _, name in cls.FILES:
            (out / name).unlink(missing_ok=True)
        stack = contextlib.ExitStack()
        pool = stack.enter_context(_fit_pool(3, workers))
        plots: dict[str, tuple[Callable[..., Path | None], tuple]] = {
            "fig7": (plot_fig7, (table,)), "fig8": (plot_fig8, (table,)), "fig_reliability": (plot_reliability, ())}
        made = []
        for role, name in cls.FILES:
            plot, first = plots[role]
            args = (*first, result, out / name)
            made.append((role, pool.submit(plot, *args) if pool is not None else _done(plot(*args))))
        return cls(made, stack)

    @classmethod
    def always(cls, out_dir: str | os.PathLike[str]) -> list[Path]:
        """The figures every report has (``fig8`` needs a mixture)."""
        return [Path(out_dir) / name for role, name in cls.FILES if role != "fig8"]

    def wait(self) -> dict[str, Path]:
        """The figures' paths by role, once drawn (a figure's error is raised here)."""
        try:
            done = {role: made.result() for role, made in self._made}
        finally:
            self._stack.close()
        return {role: path for role, path in done.items() if path is not None}

    def __enter__(self) -> Figures:
        return self

    def close(self) -> None:
        """Wait for the workers to end, without the figures' results (after a failure elsewhere)."""
        self._stack.close()

    def __exit__(self, *exc: object) -> None:
        self.close()


def _done(value: Any) -> Future:
    future: Future = Future()
    future.set_result(value)
    return future


#: Files :func:`table2_report` writes in its folder, besides ``models/*.json``.
REPORT_FILES = ("table2.md", "table2.json", "fig7_slip_vs_slope.png", "fig8_experts.png", "fig_reliability.png")


def table2_report(table: pd.DataFrame, out_dir: str | os.PathLike[str], *, models=DEFAULT_MODELS,
                  estimator: MixtureOfExperts | None = None, max_experts: int | None = 3,
                  constraint_points: bool = True, plots: bool = True, show_progress: bool = True,
                  source: object = "training table") -> Table2:
    """Compute Table II (see :func:`table2`) and write it into ``out_dir``.

    Writes ``table2.md``, ``table2.json``, ``models/<model>_<mode>.json`` and, with
    ``plots``, ``fig7_slip_vs_slope.png``, ``fig8_experts.png`` and ``fig_reliability.png``;
    every file atomically.
    Returns the :class:`Table2`, whose ``files`` maps roles to paths.
    """
    out = Path(out_dir)
    source_file = {"training table": source} if isinstance(source, (str, os.PathLike)) else {}
    refuse_overwrite([out / name for name in REPORT_FILES], source_file)
    result = table2(table, models=models, estimator=estimator, max_experts=max_experts,
                    constraint_points=constraint_points, show_progress=show_progress, source=source)
    table = validate_training_table(table, source=source)
    files: dict = {}
    refuse_overwrite([out / "models" / f"{name}_{mode}.json" for name, mode in result.models], source_file)
    for (name, mode), model in result.models.items():
        path = out / "models" / f"{name}_{mode}.json"
        model.save(path)
        files[f"model:{name}:{mode}"] = path
    if plots:
        started = time.perf_counter()
        with Figures.start(table, result, out) as figures:
            files.update(figures.wait())
        result.info["plot_seconds"] = round(time.perf_counter() - started, 3)
    files["table2.md"] = write_text_atomic(out / "table2.md", result.markdown())
    files["table2.json"] = write_text_atomic(out / "table2.json",
                                             json.dumps(result.to_json_dict(), indent=2) + "\n")
    result.files = files
    return result
