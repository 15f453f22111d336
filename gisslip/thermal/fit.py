"""Fit thermal inertia and albedo to binned surface temperatures, vectorised over footprints.

The fit (paper section IV-A, after Hamilton et al. 2014) minimises the weighted squared
difference between the binned temperatures in the pre-dawn and mid-day windows and the
model, with TI and albedo free:

1. chi^2 on the whole lookup-table grid for every footprint at once, as two matrix products
   (``sum w T^2 - 2 (w T) M^T + w (M^2)^T``), in chunks of footprints;
2. sub-grid minimum from a quadratic fitted to the 3 x 3 grid neighbourhood of the best node
   (in log TI and albedo);
3. a confidence interval on TI from the profile of the misfit: chi^2 minimised over albedo
   at every grid TI, and the TIs where it rises ``delta`` above the minimum, ``delta`` the
   chi^2 quantile of ``ci_level`` with one degree of freedom, times the reduced chi^2 when
   that exceeds 1 (so scatter beyond the stated uncertainties widens the interval).

Checks: fewer than 3 bins cannot be fitted (``FitError`` for one footprint, NaN and a flag
when many); fewer than ``min_bins``, only one window, a best fit on the edge of the table
grid, or a confidence interval open at the table's end give a :class:`FitWarning` and a flag.
A footprint whose used bins are within ``FROST_MARGIN_K`` of the CO2 frost point, or whose
best-fit curve reaches it anywhere in the sol, gets the flag ``frost`` and a
:class:`~gisslip.errors.FrostWarning`: there the temperature is set by frost, not by TI.
Footprints that touch no frost get exactly the result they had before frost was modelled.

Examples
--------
>>> import numpy as np
>>> from gisslip.thermal import diurnal_temperature
>>> h = np.array([4.5, 5.0, 5.5, 11.5, 12.0, 12.5, 13.0, 13.5])
>>> kw = dict(lat_deg=-4.6, ls_deg=150.0, tau=0.5, pressure_pa=750.0)
>>> t = diurnal_temperature(300.0, 0.2, hours=h, **kw)
>>> fit = fit_ti(h, t, grid=TableGrid(n_ti=40, n_albedo=16), cache_dir=False, **kw)
>>> bool(abs(fit.ti / 300 - 1) < 0.03 and abs(fit.albedo - 0.2) < 0.01)
True
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import gammaincinv, ndtri  # the chi2 and normal quantiles scipy.stats takes them from

from gisslip.errors import FitError, FitWarning, FrostWarning, InputError
from gisslip.thermal.fit_kernel import shared_correction
from gisslip.thermal.model import ThermalConfig, check_hours
from gisslip.thermal.table import LookupTable, SiteConditions, TableGrid, build_table

__all__ = ["CI_LEVEL", "DEFAULT_WINDOWS", "MODEL_ERROR_K", "TIFit", "fit_ti", "fit_table", "check_temperatures",
           "ti_sigma", "model_offset_sd"]

#: Default fit windows, LTST hours: pre-dawn 04:00-06:00 and mid-day 11:00-14:00.
DEFAULT_WINDOWS: tuple[tuple[float, float], ...] = ((4.0, 6.0), (11.0, 14.0))

#: Default level of the TI interval ``ti_low``-``ti_high``: it covers the true TI 90 % of the time.
CI_LEVEL = 0.90
#: Default 1-sigma error of the thermal model, K, shared by the bins of a fit window: gisslip
#: against KRC away from Gale (``docs/thermal.md``, *TI intervals*).
MODEL_ERROR_K = 0.15

_T_MIN_K, _T_MAX_K = 100.0, 350.0
#: A binned temperature this close to the frost point (K) counts as frosted data: the GTS
#: bins are averages with ~1 K noise, so a bin at the frost point reads up to ~1 K above it.
FROST_MARGIN_K = 1.0

# Least-squares quadratic on the 3x3 stencil: rows a + b u + c v + d u^2 + e uv + f v^2.
_U, _V = np.meshgrid([-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0], indexing="ij")
_QUAD_PINV = np.linalg.pinv(np.column_stack([np.ones(9), _U.ravel(), _V.ravel(), _U.ravel() ** 2,
                                             _U.ravel() * _V.ravel(), _V.ravel() ** 2]))


@dataclass(frozen=True)
class TIFit:
    """Result of a TI and albedo fit (scalars for one footprint, arrays for many).

    Attributes
    ----------
    ti, albedo : float or ndarray
        Best fit; TI in J m^-2 K^-1 s^-1/2.
    ti_low, ti_high : float or ndarray
        Confidence interval on TI from the misfit profile (level ``ci_level``).
    rms_k : float or ndarray
        RMS of the residuals in the bins used, K.
    n_bins : int or ndarray
        Bins used; ``n_windows`` of them in how many distinct windows.
    chi2 : float or ndarray
        Weighted misfit at the best fit.
    flags : str or ndarray of str
        Comma-separated: ``too_few_bins``, ``few_bins``, ``one_window``, ``ti_at_edge``,
        ``albedo_at_edge``, ``ci_open_low``, ``ci_open_high``; empty when clean.
    windows : tuple
        The LTST windows used.
    ci_level : float
    """

    ti: float | NDArray
    albedo: float | NDArray
    ti_low: float | NDArray
    ti_high: float | NDArray
    rms_k: float | NDArray
    n_bins: int | NDArray
    n_windows: int | NDArray
    chi2: float | NDArray
    flags: str | NDArray
    windows: tuple = field(default=DEFAULT_WINDOWS)
    ci_level: float = 0.90

    @property
    def ok(self) -> bool | NDArray:
        """True where no flag was raised."""
        f = np.asarray(self.flags)
        out = f == ""
        return bool(out) if out.ndim == 0 else out


def check_temperatures(temps_k: ArrayLike, name: str = "temps_k", *, allow_nan: bool = False) -> NDArray:
    """Validate surface temperatures in K (finite unless ``allow_nan``, within 100-350 K)."""
    try:
        t = np.asarray(temps_k, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"expected temperatures in K, found {temps_k!r}", source=name) from exc
    if not allow_nan and np.any(np.isnan(t)):
        raise InputError("expected finite temperatures in K, found NaN", source=name)
    fin = t[np.isfinite(t)]
    if np.any(np.isinf(t)):
        raise InputError("expected finite temperatures in K, found inf", source=name)
    bad = fin[(fin < _T_MIN_K) | (fin > _T_MAX_K)]
    if bad.size:
        raise InputError(f"expected surface temperatures in K within {_T_MIN_K:g}-{_T_MAX_K:g} "
                         f"(was Celsius given?), found {bad[0]:g}", source=name)
    return t


def _window_index(hours: NDArray, windows) -> NDArray:
    """Index of the window each hour falls in, -1 outside every window."""
    idx = np.full(hours.shape, -1, dtype=np.int64)
    if windows is None:
        return np.zeros(hours.shape, dtype=np.int64)
    for k, (lo, hi) in enumerate(windows):
        if not (0 <= lo < hi <= 24):
            raise InputError(f"expected windows as (start, end) LTST hours with 0 <= start < end <= 24, "
                             f"found {(lo, hi)}", source="windows")
        idx = np.where((idx < 0) & (hours >= lo) & (hours <= hi), k, idx)
    return idx


@dataclass(frozen=True)
class _Bins:
    """The binned data of a batch of footprints, reduced to the bins some footprint uses."""

    hours: NDArray  # (B,)
    temps: NDArray  # (F, B), NaN where empty
    use: NDArray  # (F, B) bool: finite and inside a window
    weight: NDArray  # (F, B): 1 / sigma^2 where used, else 0
    n_used: NDArray  # (F,)
    n_windows: NDArray  # (F,)
    single: bool  # temps_k was 1-D
    window: NDArray  # (B,) window index of each bin
    shared_cov: NDArray  # (F, K, K): covariance of the errors shared by each window's bins, K^2


def _fit_bins(hours: ArrayLike, temps_k: ArrayLike, sigma_k: ArrayLike | None, windows,
              systematic_k: ArrayLike | None = None, model_error_k: float = 0.0) -> _Bins:
    """Check the bins of :func:`fit_table` and weight them (1 / sigma^2, 0 outside the windows);
    the covariance of the windows' own shared errors: per window the mean systematic variance
    of its used bins plus ``model_error_k^2``."""
    h = check_hours(hours)
    if h.ndim != 1:
        raise InputError(f"expected 1-D bin hours, found shape {h.shape}", source="hours")
    t = check_temperatures(temps_k, allow_nan=True)
    t2 = np.atleast_2d(t)
    if t2.shape[-1] != h.size or t2.ndim != 2:
        raise InputError(f"expected temps_k of shape (n_footprints, {h.size}), found {t.shape}",
                         source="temps_k")
    s2 = _positive_k(sigma_k, t2, "sigma_k", allow_zero=False)
    sys2 = _positive_k(systematic_k, t2, "systematic_k", allow_zero=True) if systematic_k is not None else None
    if not (np.isfinite(model_error_k) and model_error_k >= 0):
        raise InputError(f"expected a model error >= 0 K, found {model_error_k!r}", source="model_error_k")
    win = _window_index(h, windows)
    use = np.isfinite(t2) & (win >= 0)[None, :]
    w = np.where(use, 1.0 / np.where(use, s2, 1.0) ** 2, 0.0)
    n_k = int(win.max()) + 1 if win.size else 0
    n_win = np.zeros(t2.shape[0], dtype=np.int64)
    shared = np.zeros((t2.shape[0], n_k))
    for k in range(n_k):
        in_k = use & (win == k)[None, :]
        n_win += np.any(in_k, axis=1)
        if sys2 is not None:
            with np.errstate(invalid="ignore", divide="ignore"):
                shared[:, k] = np.nan_to_num(np.sum(np.where(in_k, sys2 ** 2, 0.0), axis=1) / in_k.sum(axis=1))
    shared_cov = np.zeros((t2.shape[0], n_k, n_k))
    diag = np.arange(n_k)
    shared_cov[:, diag, diag] += shared + model_error_k ** 2
    # Only bins some footprint uses enter the matrix products.
    cols = np.flatnonzero(use.any(axis=0))
    n_used = use.sum(axis=1)
    if cols.size < h.size:
        h, t2, use, w, win = h[cols], t2[:, cols], use[:, cols], w[:, cols], win[cols]
    return _Bins(hours=h, temps=t2, use=use, weight=w, n_used=n_used, n_windows=n_win, single=t.ndim == 1,
                 window=win, shared_cov=shared_cov)


def _positive_k(value: ArrayLike | None, like: NDArray, name: str, *, allow_zero: bool) -> NDArray:
    """Uncertainties in K broadcast to ``like`` (1 K when None); positive (or >= 0) where
    ``like`` is finite."""
    if value is None:
        return np.ones_like(like)
    try:
        out = np.broadcast_to(np.asarray(value, dtype=float), like.shape)
    except (TypeError, ValueError) as exc:
        raise InputError(f"expected uncertainties in K broadcastable to {like.shape}, found {value!r}",
                         source=name) from exc
    vals = out[np.isfinite(like)]
    if np.any(~((vals >= 0) if allow_zero else (vals > 0))):
        raise InputError(f"expected {'non-negative' if allow_zero else 'positive'} uncertainties in K",
                         source=name)
    return out


@dataclass(frozen=True)
class _Minimum:
    """Best fit of each footprint of a chunk: grid node, sub-grid offset and quadratic."""

    i0: NDArray  # best grid node (TI, albedo index)
    j0: NDArray
    ic: NDArray  # centre of the 3 x 3 stencil
    jc: NDArray
    u: NDArray  # offset from the centre in grid steps (log TI, albedo)
    v: NDArray
    chi_min: NDArray
    d: NDArray  # the quadratic's u^2, uv and v^2 terms
    e: NDArray
    ff: NDArray
    refined: NDArray  # the quadratic is a bowl whose minimum is inside the stencil


def _minimum(chi: NDArray, s0: NDArray, c_min: NDArray, jr: NDArray) -> _Minimum:
    """Refine the grid minimum with a quadratic on the 3 x 3 neighbourhood of the best node."""
    n_i, n_j = chi.shape[1:]
    rows = np.arange(chi.shape[0])
    i0 = np.argmin(c_min, axis=1)
    j0 = jr[rows, i0]
    ic = np.clip(i0, 1, n_i - 2)
    jc = np.clip(j0, 1, n_j - 2)
    stencil = np.stack([chi[rows, ic + du, jc + dv] for du in (-1, 0, 1) for dv in (-1, 0, 1)],
                       axis=1) + s0[:, None]
    grid_min = c_min[rows, i0]
    a, b, c, d, e, ff = np.einsum("fk,jk->jf", stencil, _QUAD_PINV, optimize=False)  # per footprint, not BLAS
    det = 4.0 * d * ff - e * e
    good = (d > 0) & (det > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(good, (-2.0 * ff * b + e * c) / det, 0.0)
        v = np.where(good, (-2.0 * d * c + e * b) / det, 0.0)
    # Fall back to the grid node where the quadratic is not a bowl or jumps too far.
    far = (np.abs(u) > 1.0) | (np.abs(v) > 1.0)
    u = np.where(far, (i0 - ic).astype(float), u)
    v = np.where(far, (j0 - jc).astype(float), v)
    chi_min = np.where(good & ~far, a + b * u + c * v + d * u * u + e * u * v + ff * v * v,
                       grid_min)
    chi_min = np.clip(chi_min, 0.0, grid_min)
    return _Minimum(i0=i0, j0=j0, ic=ic, jc=jc, u=u, v=v, chi_min=chi_min, d=d, e=e, ff=ff,
                    refined=good & ~far)


def _fit_rms_and_frost(table: LookupTable, model: NDArray, node_min: NDArray, m: _Minimum, temps: NDArray,
                       use: NDArray, n_used: NDArray) -> tuple[NDArray, NDArray]:
    """Residual RMS with the curve interpolated (bilinear in log TI, albedo) at the fit, and
    whether the data are at (or near) the frost point or the best-fit curve reaches it."""
    n_i, n_j, _ = model.shape
    fi = np.clip(m.ic + m.u, 0, n_i - 1 - 1e-9)
    fj = np.clip(m.jc + m.v, 0, n_j - 1 - 1e-9)
    ia, ja = np.floor(fi).astype(int), np.floor(fj).astype(int)
    wi, wj = (fi - ia)[:, None], (fj - ja)[:, None]
    mfit = ((1 - wi) * (1 - wj) * model[ia, ja] + wi * (1 - wj) * model[ia + 1, ja]
            + (1 - wi) * wj * model[ia, ja + 1] + wi * wj * model[ia + 1, ja + 1])
    lowest_data = np.min(np.where(use, temps, np.inf), axis=1)
    lowest_fit = np.minimum(np.minimum(node_min[ia, ja], node_min[ia + 1, ja]),
                            np.minimum(node_min[ia, ja + 1], node_min[ia + 1, ja + 1]))
    frosty = (lowest_data <= table.frost_point_k + FROST_MARGIN_K) | (lowest_fit <= table.frost_point_k + 1e-6)
    res = np.where(use, temps - mfit, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt(np.sum(res * res, axis=1) / n_used)
    return rms, frosty


def _ti_profile(chi: NDArray, s0: NDArray, jr: NDArray, c_min: NDArray) -> NDArray:
    """The misfit at each grid TI, minimised over albedo with a parabola through the three
    nodes around the best one (the raw grid minimum sits too high). (F, I)."""
    n_j = chi.shape[2]
    jb = np.clip(jr, 1, n_j - 2)
    c_m = np.take_along_axis(chi, (jb - 1)[..., None], axis=2)[..., 0] + s0[:, None]
    c_0 = np.take_along_axis(chi, jb[..., None], axis=2)[..., 0] + s0[:, None]
    c_p = np.take_along_axis(chi, (jb + 1)[..., None], axis=2)[..., 0] + s0[:, None]
    curv = c_p - 2.0 * c_0 + c_m
    with np.errstate(invalid="ignore", divide="ignore"):
        prof = np.where(curv > 0, c_0 - (c_p - c_m) ** 2 / (8.0 * curv), c_0)
    return np.minimum(np.maximum(prof, 0.0), np.maximum(c_min, 0.0))


def _ti_interval(table: LookupTable, prof: NDArray, m: _Minimum, n_used: NDArray,
                 delta: float) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """TI interval where the profile rises ``delta`` (times max(1, reduced chi^2)) above the
    minimum: (low, high, open at the low end, open at the high end)."""
    n_i = prof.shape[1]
    log_ti = np.log(table.ti)
    dlog = log_ti[1] - log_ti[0]
    rows = np.arange(prof.shape[0])
    dof = np.maximum(n_used - 2, 1)
    scale = np.maximum(1.0, m.chi_min / dof)
    thr = (m.chi_min + delta * scale)[:, None]
    above = prof > thr
    idx = np.arange(n_i)[None, :]
    left = np.max(np.where(above & (idx < m.i0[:, None]), idx, -1), axis=1)
    right = np.min(np.where(above & (idx > m.i0[:, None]), idx, n_i), axis=1)
    thr1 = thr[:, 0]

    def cross(k_out, k_in):
        p_out = prof[rows, k_out]
        p_in = prof[rows, k_in]
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = np.clip((thr1 - p_in) / (p_out - p_in), 0.0, 1.0)
        return np.exp(log_ti[k_in] + frac * (log_ti[k_out] - log_ti[k_in]))

    open_lo = left < 0
    open_hi = right >= n_i
    lo = np.where(open_lo, table.ti[0], cross(np.maximum(left, 0), np.maximum(left, 0) + 1))
    hi = np.where(open_hi, table.ti[-1], cross(np.minimum(right, n_i - 1), np.minimum(right, n_i - 1) - 1))
    # Inside the 3x3 stencil the quadratic's own profile is better than interpolating
    # between grid TIs: chi2(u) = chi_min + (d - e^2 / 4f) (u - u*)^2.
    with np.errstate(invalid="ignore", divide="ignore"):
        d_eff = m.d - m.e * m.e / (4.0 * m.ff)
        half = np.sqrt(delta * scale / d_eff)
    inner = m.refined & (d_eff > 0) & (half <= 1.0)
    lo = np.where(inner, np.exp(log_ti[m.ic] + (m.u - half) * dlog), lo)
    hi = np.where(inner, np.exp(log_ti[m.ic] + (m.u + half) * dlog), hi)
    return lo, hi, open_lo, open_hi


def _profile_estimate(chi: NDArray, jr: NDArray, prof: NDArray, i_grid: NDArray,
                      table: LookupTable) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """The TI and albedo estimate from the misfit profile: the vertex of a parabola in log TI
    through the profile (minimised over albedo, :func:`_ti_profile`) at the three grid TIs
    around its lowest within two grid steps of the grid minimum ``i_grid`` (the same basin:
    the profile may have another, e.g. frosted curves at low TI), and the albedo of the
    profile's minimum interpolated there. The joint
    3 x 3 quadratic of :func:`_minimum` fails where the misfit valley runs diagonally across
    the grid (TI and albedo trade off: low TI, polar summer, TI >~ 2000) and then falls back
    to a grid node up to 26 % off; the profile follows the valley. Returns TI, albedo and the
    fractional grid indices (stencil centre, offset) of the estimate in TI and albedo."""
    n_i, n_j = chi.shape[1:]
    rows = np.arange(chi.shape[0])
    near = np.abs(np.arange(n_i)[None, :] - i_grid[:, None]) <= 2
    i0 = np.argmin(np.where(near, prof, np.inf), axis=1)
    ic = np.clip(i0, 1, n_i - 2)
    pm, p0, pp = prof[rows, ic - 1], prof[rows, ic], prof[rows, ic + 1]
    curv = pp - 2.0 * p0 + pm
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(curv > 0, (pm - pp) / (2.0 * curv), 0.0)
    ok = (curv > 0) & (np.abs(u) <= 1.0)
    u = np.where(ok, u, (i0 - ic).astype(float))
    # the albedo of the profile's minimum at every grid TI (parabola through three nodes)
    jb = np.clip(jr, 1, n_j - 2)
    c_m, c_0, c_p = (np.take_along_axis(chi, (jb + k)[..., None], axis=2)[..., 0] for k in (-1, 0, 1))
    curv_a = c_p - 2.0 * c_0 + c_m
    with np.errstate(invalid="ignore", divide="ignore"):
        off = np.clip(np.where(curv_a > 0, (c_m - c_p) / (2.0 * curv_a), 0.0), -1.0, 1.0)
    fj_row = jb + off
    fi = np.clip(ic + u, 0.0, n_i - 1 - 1e-9)
    ia = np.floor(fi).astype(int)
    w = fi - ia
    fj = (1.0 - w) * fj_row[rows, ia] + w * fj_row[rows, np.minimum(ia + 1, n_i - 1)]
    log_ti = np.log(table.ti)
    ti = np.exp(log_ti[0] + fi * (log_ti[1] - log_ti[0]))
    alb = table.albedo[0] + fj * (table.albedo[1] - table.albedo[0])
    return ti, alb, fi, fj


class _TableTerms(NamedTuple):
    """A lookup table's curves at the fit's bins, in the forms every chunk's fit uses."""

    model: NDArray  # (I, J, B): each node's curve at the bins
    node_min: NDArray  # (I, J): a node's coldest step
    rhs_t: NDArray  # (2B, I*J): -2 M and M^2, the misfit as one product
    win_mats: list[tuple[NDArray, NDArray]]  # per window, its bins' curves factorised (_low_rank)
    offset_var: NDArray  # (I,): variance of the model's error shared by the whole sol, K^2


def _offset_variance(table: LookupTable, model_offset_k: float | None) -> NDArray:
    """Variance of the model's error shared by every bin of the sol at each table TI, K^2:
    ``model_offset_k`` squared, or :func:`model_offset_sd`'s when None."""
    if model_offset_k is None:
        return model_offset_sd(table.ti, table.config.spinup, table.site.lat_deg) ** 2
    if np.isfinite(model_offset_k) and model_offset_k >= 0:
        return np.full(table.ti.size, float(model_offset_k) ** 2)
    raise InputError(f"expected a model error >= 0 K, found {model_offset_k!r}", source="model_offset_k")


def _table_terms(table: LookupTable, bins: _Bins, offset_var: NDArray) -> _TableTerms:
    """The table sampled at the bins' hours, with the products the misfit of every chunk reuses."""
    model = table.sample(bins.hours)  # (I, J, B)
    m2 = model.reshape(model.shape[0] * model.shape[1], -1)
    rhs_t = np.ascontiguousarray(np.concatenate([-2.0 * m2, m2 * m2], axis=1).T)  # (2B, I*J)
    # Per window, its bins' model curves (B_k, I*J) factorised for the shared-error term.
    live = bool(np.any(bins.shared_cov) or np.any(offset_var))
    win_mats = [_low_rank(m2[:, bins.window == k].T if live else np.zeros((0, m2.shape[0])))
                for k in range(bins.shared_cov.shape[1])]
    return _TableTerms(model=model, node_min=table.curves.min(axis=-1), rhs_t=rhs_t, win_mats=win_mats,
                       offset_var=offset_var)


def _fit_chunk(table: LookupTable, terms: _TableTerms, bins: _Bins, sl: slice, delta: float) -> dict[str, NDArray]:
    """Fit the footprints ``sl`` of ``bins``: best fit, RMS, frost, TI interval and edge flags."""
    n_i, n_j, _ = terms.model.shape
    wc = bins.weight[sl]
    tc = np.where(bins.use[sl], bins.temps[sl], 0.0)
    # chi2 = sum w T^2 - 2 (w T) M^T + w (M^2)^T as one product; einsum's own loop, not BLAS,
    # whose summation order depends on how many footprints share the product (an update
    # fits a few footprints, and must give each the fit a fresh run gives it)
    chi = np.einsum("fk,kn->fn", np.concatenate([wc * tc, wc], axis=1), terms.rhs_t,
                    optimize=False).reshape(-1, n_i, n_j)
    _marginalise_shared(chi, terms.win_mats, bins, sl, wc, tc, terms.offset_var)
    # The constant sum w T^2 per footprint changes no argmin: it is added only to the
    # few values read below, not to the whole grid.
    s0 = np.sum(wc * tc * tc, axis=1)
    # Best albedo at every grid TI (one pass), then the best TI from those.
    jr = np.argmin(chi, axis=2)
    c_min = np.take_along_axis(chi, jr[..., None], axis=2)[..., 0] + s0[:, None]
    m = _minimum(chi, s0, c_min, jr)
    prof = _ti_profile(chi, s0, jr, c_min)
    ti_c, alb_c, fi, fj = _profile_estimate(chi, jr, prof, m.i0, table)
    at_fit = replace(m, ic=np.zeros_like(m.ic), u=fi, jc=np.zeros_like(m.jc), v=fj)
    rms, frosty = _fit_rms_and_frost(table, terms.model, terms.node_min, at_fit, bins.temps[sl], bins.use[sl],
                                     bins.n_used[sl])
    lo, hi, open_lo, open_hi = _ti_interval(table, prof, m, bins.n_used[sl], delta)
    return {"ti": ti_c, "albedo": alb_c, "ti_low": np.minimum(lo, ti_c), "ti_high": np.maximum(hi, ti_c),
            "rms_k": rms, "chi2": m.chi_min, "frost": frosty, "ti_at_edge": np.isin(m.i0, (0, n_i - 1)),
            "albedo_at_edge": np.isin(m.j0, (0, n_j - 1)), "ci_open_low": open_lo, "ci_open_high": open_hi}


def _marginalise_shared(chi: NDArray, win_mats: list[tuple[NDArray, NDArray]], bins: _Bins, sl: slice,
                        wc: NDArray, tc: NDArray, offset_var: NDArray) -> None:
    """Marginalise, in place, the errors shared by the bins of a window.

    The bins of window k share an offset; the offsets of the K windows have covariance
    S = (each window's own: systematic calibration, ``model_error_k``) + v 1 1^T (the model's
    error common to the whole sol, ``offset_var`` at the footprint's TI). The covariance of a
    footprint's bins is D + E S E^T (D diagonal, E the bins' window indicator); by the
    Woodbury identity chi2 = r^T D^-1 r - a^T G a with a_k = sum_{b in k} w_b r_b and
    G = S (I + W S)^-1, W = diag(sum_{b in k} w_b): the offsets marginalised analytically.
    S is held at the TI of the footprint's best node without the shared errors (the model
    error varies slowly with TI), so the log-determinant is the same at every node and the
    profile needs nothing else (a TI-dependent S would add a log-determinant that pulls the
    best fit toward low TI, where the model error is smallest).
    """
    cov = bins.shared_cov[sl]
    n_f, n_k = cov.shape[:2]
    if n_k == 0 or not (np.any(cov) or np.any(offset_var)):
        return
    i_hat = np.argmin(chi.reshape(n_f, -1), axis=1) // chi.shape[2]
    sum_w = np.stack([wc[:, bins.window == k].sum(axis=1) for k in range(n_k)], axis=1)  # (F, K)
    s_all = cov + offset_var[i_hat][:, None, None]  # (F, K, K)
    g = s_all @ np.linalg.inv(np.eye(n_k)[None] + sum_w[:, :, None] * s_all)
    g = 0.5 * (g + np.swapaxes(g, -1, -2))
    chol = np.linalg.cholesky(g + 1e-12 * np.eye(n_k))
    # a_k = sum_{b in k} w_b (T_b - M_b) = a_sum_k - (w_k U_k) (S V^T)_k at every grid node.
    n_r = max([u.shape[1] for u, _ in win_mats] + [1])
    coef = np.zeros((n_f, n_k, n_r))
    svt = np.zeros((n_k, n_r, chi.shape[1] * chi.shape[2]))
    rank = np.zeros(n_k, dtype=np.int64)
    a_sum = np.zeros((n_f, n_k))
    for k, (u_k, svt_k) in enumerate(win_mats):
        cols = np.flatnonzero(bins.window == k)
        if cols.size and u_k.shape[1]:
            wk = wc[:, cols]
            rank[k] = u_k.shape[1]
            coef[:, k, :rank[k]] = wk @ u_k
            svt[k, :rank[k]] = svt_k
            a_sum[:, k] = (wk * tc[:, cols]).sum(axis=1)
    shared_correction(chi, a_sum, coef, svt, rank, np.ascontiguousarray(chol))


def _low_rank(m_k: NDArray, tol_k: float = 1e-5) -> tuple[NDArray, NDArray]:
    """``m_k`` (B_k, N) as U (B_k, r) @ SVt (r, N), the smallest rank within ``tol_k`` K
    everywhere (the curves of a 2-3 hour window over the whole grid: rank 5-8).

    The mean curve of the grid, then the eigenvectors of the (B_k x B_k) Gram matrix of the
    rest (an SVD of the whole (B_k x N) matrix costs far more); the identity (exact) if no
    rank reaches ``tol_k``.
    """
    n_b = m_k.shape[0]
    if n_b == 0:
        return np.zeros((0, 0)), np.zeros((0, m_k.shape[1]))
    mean = m_k.mean(axis=1, keepdims=True)
    rest = m_k - mean
    _, vec = np.linalg.eigh(rest @ rest.T)
    vec = vec[:, ::-1]
    proj = vec.T @ rest  # (B_k, N), rows by decreasing variance
    err = rest.copy()
    for r in range(0, n_b):
        if r:
            err -= np.outer(vec[:, r - 1], proj[r - 1])
        if np.abs(err).max() <= tol_k:
            # m_k = mean 1^T + V_r P_r
            u = np.column_stack([mean, vec[:, :r]])
            svt = np.vstack([np.ones((1, m_k.shape[1])), proj[:r]])
            return np.ascontiguousarray(u), np.ascontiguousarray(svt)
    return np.eye(n_b), np.ascontiguousarray(m_k)


#: Bins a fit needs at least: two unknowns (TI, albedo) and a misfit.
_MIN_BINS = 3
_CHUNK_FLAGS = ("frost", "ti_at_edge", "albedo_at_edge", "ci_open_low", "ci_open_high")


def _warn_flags(flags: list[list[str]], t_frost: float) -> None:
    """One FrostWarning for the frost flags and one FitWarning summarising the others."""
    n_f = len(flags)
    counts: dict[str, int] = {}
    for x in flags:
        for name in x:
            counts[name] = counts.get(name, 0) + 1
    if counts.get("frost"):
        warnings.warn(f"TI fit: {counts['frost']} of {n_f} footprint(s) touch the CO2 frost point "
                      f"({t_frost:.1f} K); their TI is not a clean measurement (flag 'frost')",
                      FrostWarning, stacklevel=3)
    counts.pop("frost", None)
    if counts:
        what = ", ".join(f"{k}: {v}" for k, v in sorted(counts.items()))
        warnings.warn(f"TI fit of {n_f} footprint(s) raised flags ({what}); read those values "
                      "with care (TIFit.flags)", FitWarning, stacklevel=3)


def _fit_footprints(table: LookupTable, terms: _TableTerms, bins: _Bins, delta: float,
                    chunk: int) -> tuple[dict[str, NDArray], list[list[str]]]:
    """Fit every footprint of ``_MIN_BINS`` bins or more, ``chunk`` footprints a product: the
    fit's arrays (NaN where none) and each footprint's flags."""
    n_f = bins.temps.shape[0]
    out = {k: np.full(n_f, np.nan) for k in ("ti", "albedo", "ti_low", "ti_high", "rms_k", "chi2")}
    flags: list[list[str]] = [[] for _ in range(n_f)]
    fit_ok = bins.n_used >= _MIN_BINS
    for f in np.flatnonzero(~fit_ok).tolist():
        flags[f].append("too_few_bins")
    for s in range(0, n_f, chunk):
        sl = slice(s, min(n_f, s + chunk))
        okc = fit_ok[sl]
        if not okc.any():
            continue
        res = _fit_chunk(table, terms, bins, sl, delta)
        for k, f in enumerate(range(sl.start, sl.stop)):
            if not okc[k]:
                continue
            for name in out:
                out[name][f] = res[name][k]
            flags[f] += [name for name in _CHUNK_FLAGS if res[name][k]]
    return out, flags


def _flag_bins(flags: list[list[str]], bins: _Bins, windows, min_bins: int) -> None:
    """Put first the flags of a fitted footprint's bins: fewer than ``min_bins``, all in one of
    several windows."""
    for f in np.flatnonzero(bins.n_used >= _MIN_BINS).tolist():
        if bins.n_used[f] < min_bins:
            flags[f].insert(0, "few_bins")
        if windows is not None and len(windows) > 1 and bins.n_windows[f] < 2:
            flags[f].insert(0, "one_window")


def _as_fit(out: dict[str, NDArray], flags: list[list[str]], bins: _Bins, windows, ci_level: float) -> TIFit:
    """The fit's arrays as a TIFit: scalars when the bins were one footprint's (1-D)."""
    flag_arr = np.array([",".join(x) for x in flags], dtype=object)
    win = tuple(windows) if windows is not None else ()
    if bins.single:
        return TIFit(ti=float(out["ti"][0]), albedo=float(out["albedo"][0]), ti_low=float(out["ti_low"][0]),
                     ti_high=float(out["ti_high"][0]), rms_k=float(out["rms_k"][0]), n_bins=int(bins.n_used[0]),
                     n_windows=int(bins.n_windows[0]), chi2=float(out["chi2"][0]), flags=str(flag_arr[0]),
                     windows=win, ci_level=ci_level)
    return TIFit(ti=out["ti"], albedo=out["albedo"], ti_low=out["ti_low"], ti_high=out["ti_high"],
                 rms_k=out["rms_k"], n_bins=bins.n_used, n_windows=bins.n_windows, chi2=out["chi2"],
                 flags=flag_arr, windows=win, ci_level=ci_level)


def fit_table(
        table: LookupTable, hours: ArrayLike, temps_k: ArrayLike, sigma_k: ArrayLike | None = None,
        *, systematic_k: ArrayLike | None = None, model_error_k: float = MODEL_ERROR_K,
        model_offset_k: float | None = None, windows=DEFAULT_WINDOWS, min_bins: int = 4,
        ci_level: float = CI_LEVEL, chunk: int = 512, warn: bool = True) -> TIFit:
    """Fit TI and albedo for many footprints sharing one lookup table.

    Parameters
    ----------
    table : LookupTable
        Curves for the footprints' site conditions.
    hours : array_like (n_bins,)
        LTST of the bins, hours, shared by all footprints.
    temps_k : array_like (n_bins,) or (n_footprints, n_bins)
        Binned temperatures, K; NaN = no data in that bin.
    sigma_k : array_like, optional
        1-sigma error of each bin that is independent from bin to bin, K (broadcast to
        ``temps_k``: the bin's standard error, plus any error shared only within its
        sampling block, see :mod:`gisslip.thermal.gts`); default 1 K everywhere, and the
        interval is then scaled by the residual scatter.
    systematic_k : array_like, optional
        1-sigma systematic error of each bin (the GTS's stated long-term uncertainty), K,
        broadcast to ``temps_k``: shared by all bins of a window (one offset per window,
        independent between windows) and marginalised analytically. Default none.
    model_error_k : float, default ``MODEL_ERROR_K``
        1-sigma error of the thermal model itself, shared by the bins of a window like
        ``systematic_k`` (measured against KRC away from Gale, ``docs/thermal.md``); 0 for
        none.
    model_offset_k : float, optional
        1-sigma error of the model shared by every bin of the sol (all windows alike), K;
        default :func:`model_offset_sd` for the table's spin-up at the footprint's TI (the
        model's error against KRC is mostly such an offset, growing with TI; a fixed-Ls
        table's is the seasonal memory it leaves out).
    windows : sequence of (start, end) or None
        LTST windows of the bins to use; None uses every bin.
    min_bins : int, default 4
        Fewer bins than this gives the ``few_bins`` flag (fewer than 3: no fit).
    ci_level : float, default ``CI_LEVEL`` (0.90)
        Confidence level of ``ti_low``/``ti_high`` (the fraction of true TIs they cover);
        :func:`ti_sigma` turns the interval into a standard deviation.
    chunk : int
        Footprints per matrix product (memory: chunk x n_ti x n_albedo doubles).
    warn : bool
        Emit one :class:`FitWarning` summarising the flags.

    Returns
    -------
    TIFit
        Arrays of length n_footprints (scalars when ``temps_k`` is 1-D).
    """
    if not 0.0 < ci_level < 1.0:
        raise InputError(f"expected a confidence level in (0, 1), found {ci_level!r}", source="ci_level")
    bins = _fit_bins(hours, temps_k, sigma_k, windows, systematic_k, model_error_k)
    terms = _table_terms(table, bins, _offset_variance(table, model_offset_k))
    delta = float(2.0 * gammaincinv(0.5, ci_level))  # scipy.stats.chi2.ppf(ci_level, 1), without importing it
    out, flags = _fit_footprints(table, terms, bins, delta, chunk)
    _flag_bins(flags, bins, windows, min_bins)
    if warn and flags:
        _warn_flags(flags, table.frost_point_k)
    return _as_fit(out, flags, bins, windows, ci_level)


def fit_ti(
        hours: ArrayLike, temps_k: ArrayLike, *, lat_deg: float, ls_deg: float, tau: float = 0.5,
        pressure_pa: float | None = None, elevation_m: float | None = None,
        emissivity: float = 1.0, slope_deg: float = 0.0, slope_azimuth_deg: float = 0.0,
        sigma_k: ArrayLike | None = None, systematic_k: ArrayLike | None = None,
        model_error_k: float = MODEL_ERROR_K, model_offset_k: float | None = None,
        windows=DEFAULT_WINDOWS, min_bins: int = 4,
        ci_level: float = CI_LEVEL, sun_dist_au: float | None = None,
        subsolar_lat_deg: float | None = None, table: LookupTable | None = None,
        grid: TableGrid | None = None, config: ThermalConfig | None = None,
        cache_dir=None) -> TIFit:
    """Fit thermal inertia and albedo to binned surface temperatures.

    Parameters
    ----------
    hours : array_like (n_bins,)
        LTST of the binned samples, hours in [0, 24].
    temps_k : array_like (n_bins,) or (n_footprints, n_bins)
        Binned temperatures, K (brightness temperatures are compared with the model's
        kinetic temperature; with emissivity near 1 they agree to well under 1 K). 1-D
        input must be finite; 2-D input may hold NaN for empty bins.
    lat_deg, ls_deg, tau, pressure_pa, elevation_m, emissivity, slope_deg, slope_azimuth_deg
        Site conditions, as for :func:`~gisslip.thermal.model.diurnal_temperature`.
    sun_dist_au, subsolar_lat_deg : float, optional
        Sun overrides (see ``diurnal_temperature``).
    sigma_k, systematic_k, model_error_k, model_offset_k, windows, min_bins, ci_level : optional
        As for :func:`fit_table`: bin errors and the model's error (K), the LTST windows of the bins used (default
        pre-dawn 04:00-06:00 and mid-day 11:00-14:00), the bins below which a fit warns, the interval's level.
    table : LookupTable, optional
        A prebuilt table (then the site arguments are not used to build one).
    grid, config, cache_dir : TableGrid, ThermalConfig, path/False/None, optional
        Grid, thermal configuration and cache of the table to build (:mod:`gisslip.thermal.table`).

    Returns
    -------
    TIFit
        ``.ti``, ``.albedo``, ``.ti_low``, ``.ti_high``, ``.rms_k`` (+ ``n_bins``, ``flags``).

    Raises
    ------
    gisslip.errors.InputError
        NaN temperatures (1-D), temperatures outside 100-350 K, hours outside 0-24, bad Ls.
    gisslip.errors.FitError
        Fewer than 3 bins in the windows (single footprint).

    Warns
    -----
    gisslip.errors.FitWarning
        One window only, fewer than ``min_bins`` bins, a fit at the table edge, an open
        confidence interval.
    gisslip.errors.FrostWarning
        The data or the best-fit curve reach the CO2 frost point (flag ``frost``).
    """
    h = check_hours(hours)
    t = check_temperatures(temps_k, allow_nan=np.ndim(temps_k) > 1)
    if table is None:
        site = SiteConditions(lat_deg=lat_deg, ls_deg=ls_deg, tau=tau, pressure_pa=pressure_pa,
                              elevation_m=elevation_m, emissivity=emissivity, slope_deg=slope_deg,
                              slope_azimuth_deg=slope_azimuth_deg, sun_dist_au=sun_dist_au,
                              subsolar_lat_deg=subsolar_lat_deg)
        table = build_table(site, grid=grid, config=config, cache_dir=cache_dir)
    if t.ndim == 1:
        _check_one_footprint(h, t, windows)
    res = fit_table(table, h, t, sigma_k, systematic_k=systematic_k, model_error_k=model_error_k,
                    model_offset_k=model_offset_k, windows=windows, min_bins=min_bins, ci_level=ci_level,
                    warn=t.ndim > 1)
    if t.ndim == 1 and res.flags:
        _warn_single(res, table, min_bins)
    return res


def _check_one_footprint(hours: NDArray, temps: NDArray, windows) -> None:
    """One footprint's bins: a temperature an hour, and enough of them inside the windows."""
    if temps.shape != hours.shape:
        raise InputError(f"expected temps_k with the shape of hours {hours.shape}, found {temps.shape}",
                         source="temps_k")
    n_in = int(np.sum(_window_index(hours, windows) >= 0))
    if n_in < _MIN_BINS:
        raise FitError(f"fit_ti: {n_in} bin(s) inside the windows {windows}; at least {_MIN_BINS} are "
                       "needed to fit TI and albedo")


def _warn_single(res: TIFit, table: LookupTable, min_bins: int) -> None:
    """The flags of one footprint's fit, in words: a FrostWarning and a FitWarning."""
    text = {"few_bins": f"only {res.n_bins} bins (fewer than {min_bins})",
            "one_window": "all bins in one window (TI and albedo are then poorly separated)",
            "ti_at_edge": f"TI at the edge of the table ({table.ti[0]:g}-{table.ti[-1]:g})",
            "albedo_at_edge": f"albedo at the edge of the table ({table.albedo[0]:g}-{table.albedo[-1]:g})",
            "ci_open_low": "TI interval open at the table's lowest TI",
            "ci_open_high": "TI interval open at the table's highest TI"}
    names = str(res.flags).split(",")
    if "frost" in names:
        warnings.warn(f"fit_ti: TI {res.ti:.0f}: the data or the best-fit curve reach the CO2 frost "
                      f"point ({table.frost_point_k:.1f} K), where frost, not TI, sets the "
                      "temperature; this TI is not a clean measurement", FrostWarning, stacklevel=3)
        names.remove("frost")
    msgs = [text.get(f, f) for f in names]
    if msgs:
        warnings.warn(f"fit_ti: TI {res.ti:.0f}: " + "; ".join(msgs), FitWarning, stacklevel=3)


def ti_sigma(ti_low: ArrayLike, ti_high: ArrayLike, level: float = CI_LEVEL) -> float | NDArray:
    """The standard deviation of TI that a two-sided interval at ``level`` stands for.

    ``(ti_high - ti_low) / (2 z)`` with ``z`` the standard normal quantile of
    ``(1 + level) / 2`` (1.645 at 0.90): the sd the risk map gives a footprint's TI
    (``SPEC24``). NaN where an end is NaN; an interval with ``ti_high < ti_low`` or a level
    outside (0, 1) is an :class:`~gisslip.errors.InputError`.

    Parameters
    ----------
    ti_low, ti_high : array_like
        Ends of the interval, J m^-2 K^-1 s^-1/2 (the ``ti_low``/``ti_high`` of a fit or of
        the fits table), broadcast against each other.
    level : float, default ``CI_LEVEL``
        The interval's level (``TIFit.ci_level``; the fits table's ``ti_ci_level``).

    Returns
    -------
    float or ndarray
        The sd, in the units of TI.

    Examples
    --------
    >>> round(ti_sigma(180.0, 220.0, 0.90), 2)
    12.16
    >>> ti_sigma([90.0, np.nan], [110.0, 120.0], 0.6827).round(3).tolist()
    [10.0, nan]
    """
    if not 0.0 < level < 1.0:
        raise InputError(f"expected a confidence level in (0, 1), found {level!r}", source="level")
    lo = np.asarray(ti_low, dtype=float)
    hi = np.asarray(ti_high, dtype=float)
    if np.any(hi < lo):
        raise InputError("expected ti_high >= ti_low, found an interval whose high end is below its low end",
                         source="ti_high")
    sd = (hi - lo) / (2.0 * float(ndtri(0.5 * (1.0 + level))))  # scipy.stats.norm.ppf
    return float(sd) if sd.ndim == 0 else sd


def model_offset_sd(ti: ArrayLike, spinup: str = "fixed-ls", lat_deg: float = 45.0) -> NDArray:
    """1-sigma error of gisslip's curve shared by the whole sol, K, at thermal inertia ``ti``.

    Measured against KRC's seasonal runs (the fit windows' mean difference at the true TI
    and albedo; ``docs/thermal.md``, *TI intervals*): with the seasonal spin-up, on the
    ``tests/data/krc/tiv`` set away from Gale, ``0.1 + 0.55 (1 - exp(-TI/300))`` (0.17 K at
    TI 40, 0.63 K at TI 1000). A fixed-Ls spin-up leaves out the seasonal memory, which
    grows with TI and with latitude: ``0.3 + c TI`` with c = 0.005 at |lat| >= 25 deg (the
    ``tiv`` set) falling linearly to 0.0015 at the equator (KRC's Gale set: 0.02-1.5 K mean
    offset for TI 25-1000, ``tests/data/krc/README.md`` section 7).

    >>> model_offset_sd([40.0, 1000.0], "seasonal").round(2).tolist()
    [0.17, 0.63]
    >>> model_offset_sd(1000.0, "fixed-ls", lat_deg=-4.6).round(2).tolist()
    2.44
    """
    t = np.asarray(ti, dtype=float)
    if spinup == "seasonal":
        return 0.1 + 0.55 * (1.0 - np.exp(-t / 300.0))
    c = 0.0015 + 0.0035 * min(1.0, abs(float(lat_deg)) / 25.0)
    return 0.3 + c * t
