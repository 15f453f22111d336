"""Predictive distribution of slip with slope, TI and parameter uncertainty (issue 24).

The numpy reference of the shared formula (the risk map's compiled kernel is tested equal to
it). Inputs of a point: signed slope ``x`` (degrees) with standard deviation ``sx``; thermal
inertia ``t`` with standard deviation ``st``; the model's parameters with their covariances
(``ClosedForm.coef_cov``, ``ClosedForm.gate_cov``). For expert ``k``, with the closed-form
basis ``phi = [1, s, s**2, ...]``, ``s = clip(x / slope_scale_deg, -1, 1)``::

    mu_k   = phi . c_k                                    (Horner, as closed_form.evaluate)
    v_k    = sigma_k**2 + (dmu_k/dx)**2 sx**2 + phi' C_k phi
    z      = (t - ti_mean) / ti_scale
    a_k    = w_k z + b_k                                  (logits, as closed_form.evaluate)
    d_k    = a_k - a_0                                    (relative to expert 0: d_0 = 0)
    var_dk = ((w_k - w_0) st / ti_scale)**2 + [z, 1] G_k [z, 1]'
    d*_k   = d_k / sqrt(1 + pi var_dk / 8)                (MacKay's probit approximation)
    p      = softmax(d*)
    m      = sum_k p_k mu_k;  mean = clip(m, -100, 100)
    var    = sum_k p_k (v_k + (mu_k - m)**2)
    P(slip > L) = sum_k p_k Phi((mu_k - L) / sqrt(v_k))

The gate is taken relative to expert 0 because a softmax is unchanged by adding one line to
every logit: only the differences ``d_k`` are determined by the data, so their variances are
what the probit approximation needs (with two experts it is then exact MacKay on the one
logit that matters). ``G_k`` (``ClosedForm.gate_cov[k]``) is the covariance of
``(w_k - w_0, b_k - b_0)``; ``G_0 = 0``. The softmax of ``d*`` is computed as that of
``a_k r_k + a_0 (1 - r_k)``, ``r_k = 1 / sqrt(1 + pi var_dk / 8)``, the same distribution,
whose logits are today's exactly when there is no uncertainty.

``dmu_k/dx`` is the slope of the expert curve per degree (zero beyond the constraint range,
where the curve is held at its end value). Quantiles are those of the Gaussian mixture
``sum_k p_k N(mu_k, v_k)``, found by safeguarded Newton steps inside the bracket
``[min_k mu_k - 8 sd_k, max_k mu_k + 8 sd_k]`` with a fixed iteration count, then clipped to
the slip bounds like the mean. Which source dominates the spread is the largest of four
delta-method contributions (``g_k = d m / d a_k = p_k (mu_k - m)``)::

    0 intrinsic   sum_k p_k sigma_k**2 + sum_k p_k (mu_k - m)**2
    1 TI          sum_k g_k**2 ((w_k - w_0) st / ti_scale)**2
    2 slope       sum_k p_k (dmu_k/dx)**2 sx**2
    3 parameters  sum_k p_k phi' C_k phi + sum_k g_k**2 [z, 1] G_k [z, 1]'

With ``sx = st = 0`` and zero covariances the mean, std and P(exceed) are bit for bit those
of :func:`gisslip.slip.closed_form.evaluate` (the same operations in the same order).

Examples
--------
>>> import numpy as np
>>> from gisslip.slip.closed_form import ClosedForm
>>> cf = ClosedForm(18.0, [[5.0, 10.0]], [2.0], [[0.0, 0.0]], 0.0, 1.0, (0.0, 18.0), None, (-18.0, 18.0))
>>> p = predictive(cf, np.array([0.0, 9.0]), slope_sd=np.array([0.0, 1.8]))
>>> p.mean.tolist(), np.round(p.std, 4).tolist()     # d mu / dx = 10 / 18 % per degree
([5.0, 10.0], [2.0, 2.2361])
>>> np.round(p.quantile(0.5), 6).tolist()
[5.0, 10.0]
>>> round(float(crps_gaussian(0.0, 1.0, 0.0)), 4)     # CRPS of N(0, 1) at its mean
0.2337
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import ndtr

from gisslip.errors import InputError
from gisslip.slip.closed_form import ClosedForm, expert_means, softmax
from gisslip.slip.values import ArrayValue

__all__ = ["Predictive", "predictive", "crps_gaussian", "crps_mixture", "mixture_quantile",
           "SPREAD_SOURCES", "QUANTILE_ITERATIONS", "QUANTILE_BRACKET_SD"]

SPREAD_SOURCES = ("intrinsic", "ti", "slope", "parameters")
"""Names of the ``spread_source`` codes 0, 1, 2, 3."""

QUANTILE_ITERATIONS = 40
"""Safeguarded Newton/bisection steps of :func:`mixture_quantile` (a fixed count)."""

QUANTILE_BRACKET_SD = 8.0
"""Half-width of the quantile bracket around the experts' means, in expert standard deviations."""

_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)


def _pdf(u: np.ndarray) -> np.ndarray:
    return _INV_SQRT_2PI * np.exp(-0.5 * u * u)


def _closed_form(model: Any) -> ClosedForm:
    if isinstance(model, ClosedForm):
        return model
    if hasattr(model, "closed_form"):
        return model.closed_form()
    raise InputError(f"expected a ClosedForm or a fitted MixtureOfExperts, got {type(model).__name__}",
                     source="model")


def _sd(name: str, value: ArrayLike) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if np.any(arr < 0):
        raise InputError(f"expected standard deviations >= 0, found {arr[arr < 0].flat[0]:g}", source=name)
    return arr


def _basis(cf: ClosedForm, slope: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``phi`` (nc, ...) at the clipped scaled slope and ``d phi / dx`` (nc, ...) per degree."""
    u = slope / cf.slope_scale_deg
    inside = np.abs(u) <= 1.0
    s = np.clip(u, -1.0, 1.0)
    nc = cf.degree + 1
    phi = np.empty((nc,) + s.shape)
    phi[0] = 1.0
    for j in range(1, nc):
        phi[j] = phi[j - 1] * s
    dphi = np.zeros_like(phi)
    for j in range(1, nc):
        dphi[j] = j * phi[j - 1] * (inside / cf.slope_scale_deg)
    return phi, dphi


def _quadratic(basis: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """``basis' cov_k basis`` for every expert: (K, ...) from (n, ...) and (K, n, n)."""
    return np.einsum("i...,kij,j...->k...", basis, cov, basis)


@dataclass(frozen=True, eq=False)
class Predictive(ArrayValue):
    """The predictive distribution at every point: a Gaussian mixture ``sum_k p_k N(mu_k, var_k)``.

    Attributes
    ----------
    weights : ndarray, shape (K, ...)
        Gate probabilities ``p_k`` after the probit approximation.
    means : ndarray, shape (K, ...)
        Expert means ``mu_k``, percent.
    variances : ndarray, shape (K, ...)
        Expert predictive variances ``v_k``, percent^2.
    mean : ndarray
        Mixture mean clipped to the slip bounds, percent.
    std : ndarray
        Mixture standard deviation (of the unclipped mixture), percent.
    contributions : ndarray, shape (4, ...)
        Delta-method variance contributions (intrinsic, TI, slope, parameters), percent^2.
    slip_bounds_pct : tuple of float
        Bounds of the mean and of the quantiles, percent.
    """

    weights: np.ndarray
    means: np.ndarray
    variances: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    contributions: np.ndarray
    slip_bounds_pct: tuple[float, float]

    @property
    def spread_source(self) -> np.ndarray:
        """Code of the largest contribution (0 intrinsic, 1 TI, 2 slope, 3 parameters), uint8."""
        return np.argmax(self.contributions, axis=0).astype(np.uint8)

    def p_exceed(self, limit_pct: ArrayLike) -> np.ndarray:
        """``P(slip > limit)`` under the mixture (``limit_pct`` broadcast against the points)."""
        lim = np.asarray(limit_pct, dtype=float)
        sds = np.sqrt(self.variances)
        out = np.zeros(np.broadcast_shapes(self.mean.shape, lim.shape))
        for p, mu, sd in zip(self.weights, self.means, sds, strict=True):
            out = out + p * ndtr((mu - lim) / sd)
        return out

    def quantile(self, q: float) -> np.ndarray:
        """The ``q`` quantile of the mixture, percent, clipped to the slip bounds."""
        return np.clip(mixture_quantile(self.weights, self.means, np.sqrt(self.variances), q),
                       *self.slip_bounds_pct)

    def crps(self, observed_pct: ArrayLike) -> np.ndarray:
        """Continuous ranked probability score of observed slips (percent; lower is better)."""
        return crps_mixture(self.weights, self.means, self.variances, observed_pct)


def mixture_quantile(weights: np.ndarray, means: np.ndarray, sds: np.ndarray, q: float) -> np.ndarray:
    """Quantile ``q`` of ``sum_k weights_k N(means_k, sds_k**2)`` (expert axis first).

    Safeguarded Newton (Numerical Recipes' ``rtsafe``): a Newton step from the current point
    when it stays inside the bracket and is at most half the step before last, else
    bisection; the bracket ``[min mu - 8 sd, max mu + 8 sd]`` shrinks every step; a fixed
    :data:`QUANTILE_ITERATIONS` steps (accurate to far below 1e-3 % slip).

    >>> float(np.round(mixture_quantile(np.array([1.0]), np.array([0.0]), np.array([1.0]), 0.95), 6))
    1.644854
    """
    if not 0.0 < q < 1.0:
        raise InputError(f"expected a probability in (0, 1), got {q!r}", source="q")
    lo = np.min(means - QUANTILE_BRACKET_SD * sds, axis=0)
    hi = np.max(means + QUANTILE_BRACKET_SD * sds, axis=0)
    y = np.clip(np.sum(weights * means, axis=0), lo, hi)
    step_before = hi - lo
    for _ in range(QUANTILE_ITERATIONS):
        u = (y - means) / sds
        f = np.sum(weights * ndtr(u), axis=0) - q
        dens = np.sum(weights * _pdf(u) / sds, axis=0)
        below = f < 0
        lo = np.where(below, y, lo)
        hi = np.where(below, hi, y)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            step = f / dens
        newton = y - step
        # as Numerical Recipes' rtsafe: Newton only while it stays in the bracket and at least
        # halves the step before last; else bisection (Newton alone can cycle between two
        # points on either side of a two-component mixture's quantile, never shrinking the bracket)
        ok = (newton > lo) & (newton < hi) & (np.abs(step) < 0.5 * step_before)
        y_new = np.where(ok, newton, 0.5 * (lo + hi))
        step_before = np.abs(y_new - y)
        y = y_new
    return y


def _crps_term(d: np.ndarray, var: np.ndarray) -> np.ndarray:
    """``E|X|`` for ``X ~ N(d, var)``: ``2 sd phi(d/sd) + d (2 Phi(d/sd) - 1)``."""
    sd = np.sqrt(var)
    u = d / sd
    return 2.0 * sd * _pdf(u) + d * (2.0 * ndtr(u) - 1.0)


def crps_mixture(weights: ArrayLike, means: ArrayLike, variances: ArrayLike, observed: ArrayLike) -> np.ndarray:
    """Closed-form CRPS of a Gaussian mixture (expert axis first) at ``observed``.

    ``CRPS = sum_k p_k E|Y - X_k| - 1/2 sum_kl p_k p_l E|X_k - X_l|`` (Grimit et al. 2006),
    with ``E|N(d, v)| = 2 sqrt(v) phi(d / sqrt v) + d (2 Phi(d / sqrt v) - 1)``.

    >>> round(float(crps_mixture([[0.5], [0.5]], [[-1.0], [1.0]], [[1.0], [1.0]], [0.0])[0]), 4)
    0.3594
    """
    p = np.asarray(weights, dtype=float)
    mu = np.asarray(means, dtype=float)
    v = np.asarray(variances, dtype=float)
    y = np.asarray(observed, dtype=float)
    first = np.sum(p * _crps_term(y - mu, v), axis=0)
    pair = np.zeros_like(first)
    for k in range(p.shape[0]):
        pair = pair + np.sum(p[k] * p * _crps_term(mu[k] - mu, v[k] + v), axis=0)
    return first - 0.5 * pair


def crps_gaussian(mean: ArrayLike, sd: ArrayLike, observed: ArrayLike) -> np.ndarray:
    """CRPS of ``N(mean, sd**2)`` at ``observed`` (Gneiting and Raftery 2007)."""
    m = np.asarray(mean, dtype=float)
    s = np.asarray(sd, dtype=float)
    u = (np.asarray(observed, dtype=float) - m) / s
    return s * (u * (2.0 * ndtr(u) - 1.0) + 2.0 * _pdf(u) - 1.0 / math.sqrt(math.pi))


def predictive(model: Any, slope_deg: ArrayLike, slope_sd: ArrayLike = 0.0, ti: ArrayLike | None = None,
               ti_sd: ArrayLike = 0.0, *, parameters: bool = True) -> Predictive:
    """The predictive distribution of slip at every point (see the module doc for the formula).

    Parameters
    ----------
    model : ClosedForm or MixtureOfExperts
        The fitted model (its ``coef_cov`` and ``gate_cov`` carry the parameter uncertainty).
    slope_deg, slope_sd : array_like
        Signed slope along the heading and its standard deviation, degrees.
    ti, ti_sd : array_like, optional
        Thermal inertia and its standard deviation, J m^-2 K^-1 s^-1/2; ``ti`` is required
        with more than one expert. All four inputs broadcast together.
    parameters : bool, default True
        Include the parameter covariances; False treats the parameters as exact.

    Returns
    -------
    Predictive
        Arrays of the broadcast shape of the inputs (expert axis first where there is one).
    """
    cf = _closed_form(model)
    k = cf.n_experts
    if k > 1 and ti is None:
        raise InputError(f"thermal inertia is required with n_experts={k}", source="ti")
    arrays = [np.asarray(slope_deg, dtype=float), _sd("slope_sd", slope_sd)]
    if k > 1:
        arrays += [np.asarray(ti, dtype=float), _sd("ti_sd", ti_sd)]
    arrays = list(np.broadcast_arrays(*arrays))
    slope, sx = arrays[0], arrays[1]
    mus = expert_means(cf, slope)
    phi, dphi = _basis(cf, slope)
    dmu = np.einsum("kj,j...->k...", cf.coefficients, dphi)
    slope_var = dmu * dmu * (sx * sx)
    param_var = _quadratic(phi, cf.coef_cov) if parameters else np.zeros_like(slope_var)
    zeros = np.zeros(slope.shape)
    if k > 1:
        z = (arrays[2] - cf.ti_mean) / cf.ti_scale
        zb = np.stack([z, np.ones_like(z)])
        gate_param = _quadratic(zb, cf.gate_cov) if parameters else np.zeros((k,) + z.shape)
        w_rel = cf.gate_weights[:, 0] - cf.gate_weights[0, 0]
        gate_ti = np.stack([(wk * arrays[3] / cf.ti_scale) ** 2 for wk in w_rel])
        eta = [w[0] * z + w[1] for w in cf.gate_weights]
        # MacKay on the logits relative to expert 0's, a*_k - a*_0 = r_k (a_k - a_0), written
        # a_k r_k + a_0 (1 - r_k) so that r_k = 1 (no uncertainty) keeps today's logits' bits.
        r = [1.0 / np.sqrt(1.0 + math.pi * (gate_ti[i] + gate_param[i]) / 8.0) for i in range(k)]
        pis = softmax([eta[i] * r[i] + eta[0] * (1.0 - r[i]) for i in range(k)])
    else:
        gate_param = gate_ti = np.zeros((1,) + slope.shape)
        pis = [np.ones(slope.shape)]
    m = pis[0] * mus[0]
    for p, mu in zip(pis[1:], mus[1:], strict=True):
        m = m + p * mu
    var_k = [sg * sg + slope_var[i] + param_var[i] for i, sg in enumerate(cf.sigmas)]
    var = zeros.copy()
    for p, mu, v in zip(pis, mus, var_k, strict=True):
        var += p * (v + (mu - m) ** 2)
    weights, means = np.stack(pis), np.stack(mus)
    g2 = (weights * (means - m)) ** 2
    sig2 = (np.asarray(cf.sigmas) ** 2).reshape((k,) + (1,) * slope.ndim)
    contributions = np.stack([
        np.sum(weights * (sig2 + (means - m) ** 2), axis=0),
        np.sum(g2 * gate_ti, axis=0),
        np.sum(weights * slope_var, axis=0),
        np.sum(weights * param_var + g2 * gate_param, axis=0),
    ])
    return Predictive(weights, means, np.stack(var_k), np.clip(m, *cf.slip_bounds_pct), np.sqrt(var),
                      contributions, tuple(cf.slip_bounds_pct))  # type: ignore[arg-type]
