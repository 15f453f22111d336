"""Calibration of the predictive distribution: leave-one-site-out CRPS, reliability, ECE (issue 24).

:func:`loso_predictive` predicts every row from the model fitted on the other sites, with the
row's slope and TI uncertainty (and the fold's parameter covariance) carried through
:func:`gisslip.slip.predictive.predictive`. :func:`reliability` bins the probabilities
``P(slip > L)`` of several limits ``L`` against the outcomes ``slip > L``; the expected
calibration error (ECE) is the weight-averaged gap between a bin's mean probability and its
observed frequency::

    ECE = sum_b W_b |freq_b - prob_b| / sum_b W_b

with ten equal-width bins of probability. :func:`scores` gathers CRPS (the closed-form CRPS of
the Gaussian mixture, weighted as the RMSE), ECE and the coverage of the 90 % interval.

:func:`site_variance` estimates a new site's variance ``tau^2`` from leave-one-site-out rows
(by default the maximum of their log predictive density). What an observed ECE means is
measured against forecasts calibrated by construction: :func:`calibrated_eces` draws outcomes
from the rows' own predictive distributions (independent drives, or drives sharing their
site's error, :func:`intra_site_correlation`), :func:`site_bootstrap_ece` gives the observed
ECE's spread over the sites seen, and :func:`ece_summary` puts the three side by side.
"""

from __future__ import annotations

import math
from typing import Any, Literal, NamedTuple

import numpy as np

from gisslip.errors import InputError
from gisslip.slip.cv import loso_folds
from gisslip.slip.predictive import Predictive, predictive

__all__ = ["Reliability", "loso_predictive", "predict_rows", "reliability", "pooled_reliability",
           "default_limits", "scores", "site_variance", "with_site_variance", "loso_site_variance", "N_BINS",
           "ECEFloor", "batch_ece", "pit", "intra_site_correlation", "calibrated_eces", "ece_floor",
           "site_bootstrap_ece"]

N_BINS = 10
"""Equal-width probability bins of the reliability diagram."""


class Reliability(NamedTuple):
    """A reliability diagram: per bin, the mean probability, the observed frequency, the weight."""

    edges: np.ndarray
    prob: np.ndarray
    freq: np.ndarray
    weight: np.ndarray
    ece: float


def _sd(value: Any, n: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(0.0 if value is None else value, dtype=float), (n,))


def predict_rows(model: Any, slope_deg: Any, ti: Any = None, slope_sd: Any = None, ti_sd: Any = None) -> Predictive:
    """The predictive distribution of rows (TI ignored by a single expert; sd None means 0)."""
    x = np.asarray(slope_deg, dtype=float).reshape(-1)
    use_ti = int(model.n_experts) > 1
    return predictive(model, x, _sd(slope_sd, x.size), np.asarray(ti, dtype=float).reshape(-1) if use_ti else None,
                      _sd(ti_sd, x.size) if use_ti else 0.0)


def loso_predictive(model: Any, slope_deg: Any, slip_pct: Any, ti: Any, site: Any, sample_weight: Any = None, *,
                    slope_sd: Any = None, ti_sd: Any = None, constraint_points: bool = True,
                    show_progress: bool = False) -> tuple[np.ndarray, Predictive]:
    """Leave-one-site-out point predictions (``predict``) and predictive distributions of every row.

    Returns
    -------
    (ndarray, Predictive)
        The mean slip each fold's ``predict`` gives (the RMSE's predictions) and the
        predictive distribution (arrays over the rows, expert axis first).
    """
    x = np.asarray(slope_deg, dtype=float).reshape(-1)
    n = x.size
    use_ti = int(model.n_experts) > 1
    t = None if not use_ti else np.asarray(ti, dtype=float).reshape(-1)
    sx, st = _sd(slope_sd, n), _sd(ti_sd, n)
    k = int(model.n_experts)
    point = np.empty(n)
    weights, means, variances = np.empty((k, n)), np.empty((k, n)), np.empty((k, n))
    mean, std, contrib = np.empty(n), np.empty(n), np.empty((4, n))
    bounds = (-100.0, 100.0)
    for test, fold in loso_folds(model, x, slip_pct, t, site, sample_weight, constraint_points=constraint_points,
                                 show_progress=show_progress):
        tt = None if t is None else t[test]
        point[test] = fold.predict(x[test], tt)
        p = predict_rows(fold, x[test], tt, sx[test], st[test])
        weights[:, test], means[:, test], variances[:, test] = p.weights, p.means, p.variances
        mean[test], std[test], contrib[:, test] = p.mean, p.std, p.contributions
        bounds = p.slip_bounds_pct
    return point, Predictive(weights, means, variances, mean, std, contrib, bounds)


def default_limits(slip_pct: Any) -> tuple[float, ...]:
    """Slip limits of the reliability diagram: the observed slip's 25, 50, 75 and 90 % quantiles, whole percent.

    >>> default_limits(np.arange(101.0))
    (25.0, 50.0, 75.0, 90.0)
    """
    q = np.quantile(np.asarray(slip_pct, dtype=float), [0.25, 0.5, 0.75, 0.9])
    return tuple(float(v) for v in dict.fromkeys(np.round(q).tolist()))


def reliability(prob: Any, outcome: Any, weight: Any = None, n_bins: int = N_BINS) -> Reliability:
    """Reliability diagram and ECE of probabilities against binary outcomes (see the module doc).

    >>> r = reliability([0.05, 0.05, 0.95, 0.95], [0, 0, 1, 1])
    >>> round(r.ece, 3)
    0.05
    """
    p = np.asarray(prob, dtype=float).reshape(-1)
    o = np.asarray(outcome, dtype=float).reshape(-1)
    w = np.ones(p.size) if weight is None else np.asarray(weight, dtype=float).reshape(-1)
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    b = np.clip(np.searchsorted(edges, p, side="right") - 1, 0, n_bins - 1)
    wsum = np.bincount(b, w, n_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_p = np.bincount(b, w * p, n_bins) / wsum
        freq = np.bincount(b, w * o, n_bins) / wsum
    used = wsum > 0
    ece = float(np.sum(wsum[used] * np.abs(freq[used] - mean_p[used])) / np.sum(wsum))
    return Reliability(edges, mean_p, freq, wsum, ece)


def pooled_reliability(pred: Predictive, slip_pct: Any, limits: tuple[float, ...], weight: Any = None) -> Reliability:
    """One reliability diagram of ``P(slip > L)`` pooled over the ``limits``."""
    y = np.asarray(slip_pct, dtype=float).reshape(-1)
    w = np.ones(y.size) if weight is None else np.asarray(weight, dtype=float).reshape(-1)
    probs = np.concatenate([pred.p_exceed(lim) for lim in limits])
    hits = np.concatenate([y > lim for lim in limits])
    return reliability(probs, hits, np.tile(w, len(limits)))


def scores(pred: Predictive, slip_pct: Any, weight: Any = None, limits: tuple[float, ...] | None = None) -> dict:
    """CRPS (weighted mean, percent), ECE over the limits, and the 90 % interval's coverage."""
    y = np.asarray(slip_pct, dtype=float).reshape(-1)
    w = np.ones(y.size) if weight is None else np.asarray(weight, dtype=float).reshape(-1)
    lims = default_limits(y) if limits is None else tuple(limits)
    inside = (y >= pred.quantile(0.05)) & (y <= pred.quantile(0.95))
    return {
        "crps": float(np.sum(w * pred.crps(y)) / np.sum(w)),
        "ece": pooled_reliability(pred, y, lims, w).ece,
        "coverage_90": float(np.sum(w * inside) / np.sum(w)),
        "limits_pct": list(lims),
    }


def site_variance(pred: Predictive, slip_pct: Any, weight: Any = None,
                  method: Literal["log_score", "moment"] = "log_score") -> float:
    """Between-site variance ``tau^2`` (percent^2) of a new site, from leave-one-site-out rows.

    The rows are predicted from models that never saw their site (leave-one-site-out), so
    their residuals hold what a new site adds to the curves' error: the spread that the
    within-site noise and the parameter uncertainty do not explain. ``tau^2`` is added to
    every expert's variance (:func:`with_site_variance`).

    method : {"log_score", "moment"}, default "log_score"
        ``"log_score"``: the maximum of the held-out rows' log predictive density
        ``sum_t w_t log sum_k p_tk N(y_t; mu_tk, v_tk + tau^2)`` over ``tau^2 >= 0`` (the
        likelihood of the left-out sites, the variance a leave-one-site-out fit supports).
        ``"moment"``: ``max(0, sum w ((y - mean)^2 - var) / sum w)``, the residuals' excess
        over the mixture's variance (insensitive to the mixture's shape: on the sample it
        gives the two-expert GTS model ``tau`` = 3 % where the left-out sites are off by
        -29 to +28 %).

    >>> from gisslip.slip.predictive import Predictive
    >>> y = np.array([-3.0, 3.0, -3.0, 3.0])             # N(0, 1) forecasts of a spread of 3
    >>> one = np.ones((1, 4))
    >>> pred = Predictive(one, 0 * one, one, np.zeros(4), np.ones(4), np.zeros((4, 4)), (-100.0, 100.0))
    >>> round(site_variance(pred, y), 4), round(site_variance(pred, y, method="moment"), 4)
    (8.0, 8.0)
    """
    y = np.asarray(slip_pct, dtype=float).reshape(-1)
    w = np.ones(y.size) if weight is None else np.asarray(weight, dtype=float).reshape(-1)
    if method == "moment":
        r2 = (y - pred.mean) ** 2 - pred.std ** 2
        return max(0.0, float(np.sum(w * r2) / np.sum(w)))
    if method != "log_score":
        raise InputError(f"expected 'log_score' or 'moment', got {method!r}", source="method")
    return _log_score_tau2(pred, y, w)


def _neg_log_score(pred: Predictive, y: np.ndarray, w: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """``-sum w log p(y)`` (per unit weight) of the mixture widened by ``tau**2``, for every ``tau`` (G,)."""
    var = pred.variances[None] + (tau * tau)[:, None, None]            # (G, K, n)
    logn = -0.5 * (np.log(2.0 * math.pi * var) + (y - pred.means) ** 2 / var)
    with np.errstate(divide="ignore"):
        joint = logn + np.log(pred.weights)
    top = joint.max(axis=1)
    ll = top + np.log(np.exp(joint - top[:, None]).sum(axis=1))       # (G, n)
    return -(ll @ w) / float(w.sum())


def _log_score_tau2(pred: Predictive, y: np.ndarray, w: np.ndarray) -> float:
    """The log-score ``tau^2``: a grid over ``tau`` in [0, 3 rms], a finer one around its best, then a parabola.

    ``rms`` is the root mean square distance of the slips from the experts' means (weighted
    by the gate), the largest width the likelihood can ask for. Three vectorised passes, no
    iteration: the refined ``tau`` is within ~1e-5 rms of the maximum.
    """
    rms = math.sqrt(float(np.sum(w * np.sum(pred.weights * (y - pred.means) ** 2, axis=0)) / np.sum(w)))
    grid = np.linspace(0.0, 3.0 * rms + 1e-6, 61)
    for _ in range(2):
        f = _neg_log_score(pred, y, w, grid)
        i = int(np.argmin(f))
        lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
        grid = np.linspace(lo, hi, 41)
    f = _neg_log_score(pred, y, w, grid)
    i = int(np.clip(np.argmin(f), 1, grid.size - 2))
    best = float(grid[int(np.argmin(f))])
    curv = f[i - 1] - 2.0 * f[i] + f[i + 1]
    if curv > 0:  # the parabola through the best point and its neighbours
        step = grid[1] - grid[0]
        best = float(np.clip(grid[i] + 0.5 * step * (f[i - 1] - f[i + 1]) / curv, grid[i - 1], grid[i + 1]))
    return best * best if best > 0 else 0.0


def with_site_variance(pred: Predictive, tau2: Any) -> Predictive:
    """The predictive distribution with ``tau2`` added to every expert's variance (a new site's offset)."""
    t = np.asarray(tau2, dtype=float)
    contrib = pred.contributions.copy()
    contrib[3] = contrib[3] + t
    return Predictive(pred.weights, pred.means, pred.variances + t, pred.mean, np.sqrt(pred.std ** 2 + t), contrib,
                      pred.slip_bounds_pct)


def loso_site_variance(pred: Predictive, slip_pct: Any, site: Any, weight: Any = None,
                       method: Literal["log_score", "moment"] = "log_score") -> np.ndarray:
    """Per row, ``tau^2`` from the leave-one-site-out residuals of the *other* sites (no row sees its own)."""
    g = np.asarray(site).reshape(-1)
    y = np.asarray(slip_pct, dtype=float).reshape(-1)
    w = np.ones(y.size) if weight is None else np.asarray(weight, dtype=float).reshape(-1)
    out = np.empty(y.size)
    for s in dict.fromkeys(g.tolist()):
        test = g == s
        out[test] = site_variance(_rows(pred, ~test), y[~test], w[~test], method)
    return out


def _rows(pred: Predictive, mask: np.ndarray) -> Predictive:
    return Predictive(pred.weights[:, mask], pred.means[:, mask], pred.variances[:, mask], pred.mean[mask],
                      pred.std[mask], pred.contributions[:, mask], pred.slip_bounds_pct)


# ------------------------------------------------------------------ what an ECE of this size means
class ECEFloor(NamedTuple):
    """The ECE of forecasts calibrated by construction, beside the observed one (see :func:`ece_floor`)."""

    mean: float
    """Mean ECE of the calibrated draws."""
    q95: float
    """Their 95 % quantile."""
    p_value: float
    """Fraction of calibrated draws whose ECE is at least the observed one."""
    rho: float
    """Intra-site correlation of the draws (0: independent drives)."""


def batch_ece(prob: Any, outcome: Any, weight: Any, n_bins: int = N_BINS) -> np.ndarray:
    """The ECE of fixed probabilities against a batch of outcomes or of weights, one per row of the batch.

    ``prob`` (N,); ``outcome`` and ``weight`` (B, N) or (N,) (shared by the batch). Equal to
    :func:`reliability`'s ``ece`` row by row: per bin ``|sum w o - sum w p|`` summed and
    divided by ``sum w``, as matrix products over one bin indicator.

    >>> batch_ece([0.05, 0.05, 0.95, 0.95], [[0, 0, 1, 1], [1, 1, 1, 1]], 1.0).round(3).tolist()
    [0.05, 0.5]
    """
    p = np.asarray(prob, dtype=float).reshape(-1)
    o = np.asarray(outcome, dtype=float)
    w = np.broadcast_to(np.asarray(weight, dtype=float), p.shape) if np.ndim(weight) < 2 else np.asarray(weight, float)
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    b = np.clip(np.searchsorted(edges, p, side="right") - 1, 0, n_bins - 1)
    onehot = np.zeros((p.size, n_bins))
    onehot[np.arange(p.size), b] = 1.0
    if w.ndim == 1:  # one weighting, many outcomes
        hit = np.atleast_2d(o) @ (w[:, None] * onehot)
        return np.sum(np.abs(hit - (w * p) @ onehot), axis=1) / float(w.sum())
    if o.ndim == 1:  # one set of outcomes, many weightings
        return np.sum(np.abs(w @ ((o - p)[:, None] * onehot)), axis=1) / w.sum(axis=1)
    return np.sum(np.abs((w * (o - p)) @ onehot), axis=1) / w.sum(axis=1)


def _pooled(pred: Predictive, limits: tuple[float, ...], weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``P(slip > L)`` of every row at every limit (limits outer) and their weights."""
    return np.concatenate([pred.p_exceed(lim) for lim in limits]), np.tile(weight, len(limits))


def pit(pred: Predictive, slip_pct: Any) -> np.ndarray:
    """Probability integral transform ``F(y)`` of every row under its predictive mixture."""
    from scipy.special import ndtr

    y = np.asarray(slip_pct, dtype=float).reshape(-1)
    return np.sum(pred.weights * ndtr((y - pred.means) / np.sqrt(pred.variances)), axis=0)


def intra_site_correlation(pred: Predictive, slip_pct: Any, site: Any) -> float:
    """Intra-site correlation of the normal scores ``Phi^-1(PIT)`` (one-way ANOVA estimator, in [0, 1)).

    How much of a drive's forecast error its site shares: near 0 for independent drives,
    near 1 when a site's drives all miss by the same amount.
    """
    from scipy.special import ndtri

    e = ndtri(np.clip(pit(pred, slip_pct), 1e-9, 1.0 - 1e-9))
    _, g = np.unique(np.asarray(site).reshape(-1), return_inverse=True)
    n_g = np.bincount(g).astype(float)
    k, n = n_g.size, float(e.size)
    means = np.bincount(g, e) / n_g
    msb = float(np.sum(n_g * (means - e.mean()) ** 2)) / (k - 1)
    msw = float(np.sum((e - means[g]) ** 2)) / (n - k)
    n0 = (n - float(np.sum(n_g ** 2)) / n) / (k - 1)
    return float(np.clip((msb - msw) / (msb + (n0 - 1.0) * msw), 0.0, 0.999))


def calibrated_eces(pred: Predictive, limits: tuple[float, ...], weight: Any = None, site: Any = None,
                    rho: float = 0.0, n_draws: int = 1000, random_state: int = 0) -> np.ndarray:
    """ECEs of outcomes drawn from the rows' own predictive distributions (calibrated by construction).

    Each draw gives every row a uniform ``u = Phi(sqrt(rho) a_site + sqrt(1 - rho) e_row)``
    (``a``, ``e`` standard normal; a Gaussian copula with intra-site correlation ``rho``) and
    the outcome ``slip > L`` is ``u > 1 - P(slip > L)``: the slip ``F^-1(u)`` of the row's
    mixture exceeds ``L``, nested over the limits as real outcomes are. The probabilities,
    limits, bins and weights are the ones the observed ECE was computed with.
    """
    from scipy.special import ndtri

    n = pred.mean.size
    w = np.ones(n) if weight is None else np.asarray(weight, dtype=float).reshape(-1)
    prob, wt = _pooled(pred, limits, w)
    rng = np.random.default_rng(random_state)
    z = rng.standard_normal((int(n_draws), n))
    if rho > 0:
        _, g = np.unique(np.asarray(site).reshape(-1), return_inverse=True)
        z = math.sqrt(1.0 - rho) * z + math.sqrt(rho) * rng.standard_normal((int(n_draws), int(g.max()) + 1))[:, g]
    edge = ndtri(1.0 - prob)  # u > 1 - p  <=>  z > Phi^-1(1 - p)
    hits = np.concatenate([z > edge[i * n:(i + 1) * n] for i in range(len(limits))], axis=1)
    return batch_ece(prob, hits, wt)


def ece_floor(observed: float, eces: np.ndarray, rho: float = 0.0) -> ECEFloor:
    """Summary of :func:`calibrated_eces` beside the observed ECE."""
    return ECEFloor(float(np.mean(eces)), float(np.quantile(eces, 0.95)), float(np.mean(eces >= observed)), rho)


def site_bootstrap_ece(pred: Predictive, slip_pct: Any, limits: tuple[float, ...], site: Any, weight: Any = None,
                       n_boot: int = 1000, random_state: int = 0) -> np.ndarray:
    """ECEs of the rows of sites drawn with replacement (as many as there are), for an interval.

    A site drawn twice counts twice (its rows' weights doubled); probabilities and outcomes
    are the rows' own, so the spread is that of the observed ECE over which sites were seen.
    """
    y = np.asarray(slip_pct, dtype=float).reshape(-1)
    w = np.ones(y.size) if weight is None else np.asarray(weight, dtype=float).reshape(-1)
    _, g = np.unique(np.asarray(site).reshape(-1), return_inverse=True)
    k = int(g.max()) + 1
    rng = np.random.default_rng(random_state)
    draws = rng.integers(0, k, (int(n_boot), k))
    counts = np.zeros((int(n_boot), k))
    np.add.at(counts, (np.arange(int(n_boot))[:, None], draws), 1.0)
    prob, _ = _pooled(pred, limits, w)
    hits = np.concatenate([y > lim for lim in limits])
    return batch_ece(prob, hits, np.tile(counts[:, g] * w, (1, len(limits))))


def ece_summary(pred: Predictive, slip_pct: Any, limits: tuple[float, ...], site: Any, weight: Any = None,
                n_draws: int = 1000, random_state: int = 0) -> dict:
    """The observed ECE, its site-bootstrap 95 % interval and the ECE of calibrated forecasts, as JSON.

    ``{"ece", "ece_interval_95": [lo, hi], "calibrated_independent": {"mean", "q95", "p_value"},
    "calibrated_site_correlated": {"rho", "mean", "q95", "p_value"}}``: the calibrated draws
    (:func:`calibrated_eces`) are independent drives, and drives sharing their site's error
    with the intra-site correlation of the rows' own normal scores
    (:func:`intra_site_correlation`). ``p_value`` is the fraction of calibrated draws with an
    ECE at least the observed one: a small one says the forecast is not calibrated.
    """
    y = np.asarray(slip_pct, dtype=float).reshape(-1)
    w = np.ones(y.size) if weight is None else np.asarray(weight, dtype=float).reshape(-1)
    ece = pooled_reliability(pred, y, limits, w).ece
    boot = site_bootstrap_ece(pred, y, limits, site, w, n_boot=n_draws, random_state=random_state)
    rho = intra_site_correlation(pred, y, site)
    out: dict = {"ece": ece, "ece_interval_95": [float(v) for v in np.quantile(boot, [0.025, 0.975])]}
    for name, r in (("calibrated_independent", 0.0), ("calibrated_site_correlated", rho)):
        floor = ece_floor(ece, calibrated_eces(pred, limits, w, site, r, n_draws, random_state), r)
        out[name] = {"mean": floor.mean, "q95": floor.q95, "p_value": floor.p_value}
    out["calibrated_site_correlated"] = {"rho": rho, **out["calibrated_site_correlated"]}
    return out
