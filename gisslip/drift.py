"""Drift: do a new sol's drives still follow the slip model that the earlier sols taught?

Each drive of the new sols is compared with the upper predictive quantile (:data:`QUANTILE`,
95 %) of the model fitted *before* those sols came in (the previous update's model, kept in
the run's history), at the drive's slope and TI. Where the model is right, each drive lies
above its quantile with probability ``1 - QUANTILE`` = 5 %, independently, so the count
above is binomial, ``Binomial(n, 0.05)``. Drift is flagged when that count is larger than
chance allows: the one-sided binomial test's p-value ``P(X >= n_above)`` is at most
:data:`LEVEL` (1 %), so a model that is right raises a false alarm on at most 1 % of the
updates (less where ``n`` is small: the test is discrete).

:func:`drift_test` is the test on arrays; :func:`assess_update` runs it on a run folder's
new drives (those of the training table that the previous update's table lacked) and returns
what ``run.json``'s history entry keeps as ``drift`` (the CLI line and the viewer read it).

The quantile comes from one function, :func:`predictive_quantile`: the uncertainty-aware
predictive distribution of :mod:`gisslip.slip.predictive` (the fit's parameter covariance and
the matched footprint's TI sd, ``ti_gts_sd``, where the training table has it), or, where that
module is absent, the fitted mixture ``sum_k pi_k(ti) N(mu_k(slope), sigma_k^2)``. The
uncertainty-aware quantile is the wider, so the false-alarm rate stays at most the level.
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["QUANTILE", "LEVEL", "drift_test", "predictive_quantile", "mixture_quantile", "assess_update",
           "ti_column", "binomial_sf"]

#: The predictive quantile a drive's slip is compared with.
QUANTILE = 0.95
#: Significance level of the one-sided binomial test (the false-alarm rate it allows).
LEVEL = 0.01
#: Bisection steps of :func:`mixture_quantile` (the bracket, 16 sd or more wide, halved to < 1e-3 %).
_BISECT_STEPS = 48


def ti_column(model_name: str) -> str | None:
    """The training-table column a model's gate reads: ``ti_gts``, ``ti_themis`` or None (slope only).

    >>> ti_column("two_expert_gts_resampling"), ti_column("single_no_resampling")
    ('ti_gts', None)
    """
    if "_themis" in model_name:
        return "ti_themis"
    if "_gts" in model_name:
        return "ti_gts"
    return None


def mixture_quantile(model: Any, slope_deg: Any, ti: Any, q: float) -> np.ndarray:
    """Quantile ``q`` of the fitted mixture ``sum_k pi_k(ti) N(mu_k(slope), sigma_k^2)``, percent.

    Vectorised bisection on the mixture's CDF, bracketed by ``[min mu_k - 8 sigma_k,
    max mu_k + 8 sigma_k]``; accurate to better than 1e-3 % of slip.

    >>> from gisslip.slip import MixtureOfExperts
    >>> m = MixtureOfExperts(n_experts=1, degree=1).fit(np.linspace(0, 10, 50), np.linspace(0, 20, 50))
    >>> mean, sd = m.predict_dist(np.array([5.0]))
    >>> bool(abs(mixture_quantile(m, np.array([5.0]), None, 0.95)[0] - (mean[0] + 1.6449 * sd[0])) < 1e-2)
    True
    """
    from scipy.special import ndtr

    slope = np.asarray(slope_deg, dtype=float)
    mu = model.expert_means(slope)  # (..., K)
    sigma = np.broadcast_to(np.asarray(model.sigmas_, dtype=float), mu.shape)
    if mu.shape[-1] > 1:
        pi = model.gate_probabilities(np.broadcast_to(np.asarray(ti, dtype=float), slope.shape))
    else:
        pi = np.ones_like(mu)
    lo = np.min(mu - 8 * sigma, axis=-1)
    hi = np.max(mu + 8 * sigma, axis=-1)
    for _ in range(_BISECT_STEPS):
        mid = 0.5 * (lo + hi)
        below = np.sum(pi * ndtr((mid[..., None] - mu) / sigma), axis=-1) < q
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return 0.5 * (lo + hi)


def predictive_quantile(model: Any, slope_deg: Any, ti: Any, q: float = QUANTILE, *, ti_sd: Any = 0.0) -> np.ndarray:
    """Quantile ``q`` of the model's predictive slip distribution at each drive, percent.

    The one place the drift test takes its quantile from: the uncertainty-aware predictive
    distribution of :mod:`gisslip.slip.predictive` (the parameters' covariance, and the TI's
    standard deviation ``ti_sd`` where known; the slope as measured) where that module is
    installed, else the fitted mixture (:func:`mixture_quantile`).
    """
    if importlib.util.find_spec("gisslip.slip.predictive") is None:
        return mixture_quantile(model, slope_deg, ti, q)
    from gisslip.slip import predictive as pred  # the uncertainty-aware model (issue 24)

    slope = np.asarray(slope_deg, dtype=float)
    ti_arr = None if ti is None else np.broadcast_to(np.asarray(ti, dtype=float), slope.shape)
    sd = 0.0 if ti is None else np.nan_to_num(np.asarray(ti_sd, dtype=float), nan=0.0)
    return np.asarray(pred.predictive(model, slope, 0.0, ti_arr, sd).quantile(q), dtype=float)


def binomial_sf(k: Any, n: Any, p: float) -> np.ndarray:
    """``P(X >= k)`` for ``X ~ Binomial(n, p)`` (the one-sided test's p-value), vectorised.

    >>> round(float(binomial_sf(2, 10, 0.05)), 4)
    0.0861
    """
    from scipy.special import bdtrc  # binom.sf's own function, without scipy.stats' 0.6 s import

    k, n = np.asarray(k), np.asarray(n)
    with np.errstate(invalid="ignore"):
        return np.where(k > n, 0.0, np.asarray(bdtrc(k - 1, n, p), dtype=float))


def drift_test(slip_pct: Any, upper_pct: Any, *, quantile: float = QUANTILE, level: float = LEVEL
               ) -> dict[str, Any]:
    """The one-sided binomial test of drives' slips against their upper predictive quantiles.

    Parameters
    ----------
    slip_pct, upper_pct : array_like
        Each drive's observed slip and the model's ``quantile`` quantile there, percent.
    quantile, level : float
        The quantile (each drive lies above it with probability ``1 - quantile`` where the
        model is right) and the test's level.

    Returns
    -------
    dict
        ``n_drives``, ``n_above``, ``expected`` (``n (1 - quantile)``), ``p_value``
        (``P(X >= n_above)``), ``critical`` (the least count flagged with these ``n``),
        ``quantile``, ``level`` and ``flagged``.

    Examples
    --------
    >>> drift_test([10, 30, 31, 40], [20, 20, 20, 20])["flagged"]
    True
    >>> drift_test([10, 30, 11, 12], [20, 20, 20, 20])["p_value"]
    0.18549375
    """
    slip = np.asarray(slip_pct, dtype=float).reshape(-1)
    upper = np.asarray(upper_pct, dtype=float).reshape(-1)
    ok = np.isfinite(slip) & np.isfinite(upper)
    n, above = int(ok.sum()), int(np.count_nonzero(slip[ok] > upper[ok]))
    p_tail = 1.0 - quantile
    p_value = float(binomial_sf(above, n, p_tail)) if n else 1.0
    counts = np.arange(n + 2)
    flaggable = counts[binomial_sf(counts, n, p_tail) <= level] if n else counts[:0]
    return {"n_drives": n, "n_above": above, "expected": round(n * p_tail, 3), "p_value": round(p_value, 8),
            "critical": int(flaggable[0]) if flaggable.size and flaggable[0] <= n else None,
            "quantile": quantile, "level": level, "flagged": bool(n and p_value <= level)}


def _read_table(path: Path) -> Any:
    from gisslip.limits import read_csv_capped

    return read_csv_capped(path, "training table")


def assess_update(run_dir: str | os.PathLike[str], previous: str | os.PathLike[str], index: Mapping[str, Any],
                  *, quantile: float = QUANTILE, level: float = LEVEL) -> dict[str, Any] | None:
    """The drift test of a run's new drives against the previous update's default model.

    ``previous`` is the previous update's history folder (its ``models/`` and
    ``training_table.csv``); ``index`` the run's ``run.json``. The new drives are the rows of
    the run's training table whose ``drive_id`` the previous table lacks. None when there is
    nothing to test (no previous model or table, no new drive).

    The result is :func:`drift_test`'s, plus ``model`` (the model tested), ``by_sol``
    (``{sol: [n_drives, n_above]}``) and ``drives``: each new drive's ``drive_id``, ``sol``,
    ``slope_deg``, ``slip_pct``, the quantile ``q_pct`` and ``above`` (what the viewer marks).
    """
    from gisslip.slip import MixtureOfExperts

    run_dir, previous = Path(run_dir), Path(previous)
    name = str(index.get("default_model") or "")
    model_path = previous / "models" / f"{name}.json"
    table_path = run_dir / index.get("files", {}).get("training_table", "training_table.csv")
    if not (model_path.is_file() and table_path.is_file() and (previous / "training_table.csv").is_file()):
        return None
    table, before = _read_table(table_path), _read_table(previous / "training_table.csv")
    new = table[~table["drive_id"].astype(str).isin(set(before["drive_id"].astype(str)))]
    if new.empty:
        return None
    model = MixtureOfExperts.load(model_path)
    column = ti_column(name)
    ti = new[column].to_numpy(float) if column else None
    ti_sd = new[f"{column}_sd"].to_numpy(float) if column and f"{column}_sd" in new.columns else 0.0
    slope, slip = new["slope_deg"].to_numpy(float), new["slip_pct"].to_numpy(float)
    upper = predictive_quantile(model, slope, ti, quantile, ti_sd=ti_sd)
    result = drift_test(slip, upper, quantile=quantile, level=level)
    import pandas as pd

    drives = pd.DataFrame({"drive_id": new["drive_id"].astype(str).to_numpy(), "sol": new["sol"].to_numpy(int),
                           "slope_deg": slope.round(3), "slip_pct": slip.round(3), "q_pct": upper.round(3),
                           "above": slip > upper})
    counts = drives.groupby("sol")["above"].agg(["size", "sum"])
    result["model"] = name
    result["by_sol"] = {str(s): [int(n), int(a)] for s, n, a in counts.itertuples()}
    result["drives"] = drives.to_dict("records")
    return result
