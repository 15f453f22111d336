"""The compiled per-cell kernels: the mixture's closed form from slope (and TI), and from a DTM block.

Every kernel is numba-compiled, ``nogil`` (threads of one process run them in parallel) and
cached on disk (``cache=True``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from gisslip.errors import InputError
from gisslip.riskmap.models import ModelTable
from gisslip.slope import gradient_row, window_scales

_SQRT1_2 = 0.7071067811865476


@numba.njit(inline="always", nogil=True, error_model="numpy")
def ndtr_cell(a):  # pragma: no cover - compiled
    """Phi(a), one cell (inlined here and by :mod:`gisslip.riskmap.uncertain`)."""
    # the branch structure of scipy.special.ndtr (cephes), so tails keep their precision
    x = a * _SQRT1_2
    z = abs(x)
    if z < _SQRT1_2:
        return 0.5 + 0.5 * math.erf(x)
    y = 0.5 * math.erfc(z)
    return 1.0 - y if x > 0 else y


@numba.njit(inline="always", nogil=True, error_model="numpy")
def horner_cell(coef, m, k, nc, s):  # pragma: no cover - compiled
    """Expert ``k`` of model ``m``'s polynomial (``nc`` coefficients) at slope ``s``, one cell."""
    acc = coef[m, k, nc - 1]
    for j in range(nc - 2, -1, -1):
        acc *= s
        acc += coef[m, k, j]
    return acc


@numba.njit(inline="always", nogil=True)
def _no_value(out, r, c):  # pragma: no cover - compiled
    """Bands 1-4 of a cell without a prediction: NaN (the flags band says why)."""
    for b in range(4):
        out[b, r, c] = np.nan


@numba.njit(inline="always", nogil=True, error_model="numpy")
def _two_experts(coef, sigma, gate, ti_mean, ti_scale, clo, chi, mi, nc, s, t, limit, out, r, c):  # pragma: no cover
    """Bands 1-4 of a cell of a two-expert model: :func:`_any_experts`, unrolled, with the same
    operations in the same order (so the same bits), in registers. Both exponentials rather
    than a branch on the larger: exp(0) is exactly 1, and a branch the data decides at random
    costs more than the call."""
    mu0 = horner_cell(coef, mi, 0, nc, s)
    mu1 = horner_cell(coef, mi, 1, nc, s)
    z = (t - ti_mean[mi]) / ti_scale[mi]
    e0 = gate[mi, 0, 0] * z + gate[mi, 0, 1]
    e1 = gate[mi, 1, 0] * z + gate[mi, 1, 1]
    top = max(e0, e1)
    p0 = math.exp(e0 - top)
    p1 = math.exp(e1 - top)
    tot = p0 + p1
    p0 = p0 / tot
    p1 = p1 / tot
    mean = p0 * mu0 + p1 * mu1
    s0 = sigma[mi, 0]
    s1 = sigma[mi, 1]
    d0 = mu0 - mean
    d1 = mu1 - mean
    out[0, r, c] = min(max(mean, clo[mi]), chi[mi])
    out[1, r, c] = math.sqrt(p0 * (s0 * s0 + d0 * d0) + p1 * (s1 * s1 + d1 * d1))
    out[2, r, c] = p0 * ndtr_cell((mu0 - limit) / s0) + p1 * ndtr_cell((mu1 - limit) / s1)
    out[3, r, c] = 1 if p1 > p0 else 0


@numba.njit(inline="always", nogil=True, error_model="numpy")
def _gate(gate, ti_mean, ti_scale, mi, K, t, pi_buf):  # pragma: no cover - compiled
    """Gate probabilities of the ``K`` experts at TI ``t`` into ``pi_buf``; returns the most likely expert."""
    z = (t - ti_mean[mi]) / ti_scale[mi]
    top = gate[mi, 0, 0] * z + gate[mi, 0, 1]
    pi_buf[0] = top
    for k in range(1, K):
        e = gate[mi, k, 0] * z + gate[mi, k, 1]
        pi_buf[k] = e
        top = max(top, e)
    tot = 0.0
    for k in range(K):
        pi_buf[k] = math.exp(pi_buf[k] - top)
        tot = pi_buf[k] if k == 0 else tot + pi_buf[k]
    best = -1.0
    expert = 0
    for k in range(K):
        pi_buf[k] = pi_buf[k] / tot
        if pi_buf[k] > best:
            best = pi_buf[k]
            expert = k
    return expert


@numba.njit(inline="always", nogil=True, error_model="numpy")
def _any_experts(coef, sigma, gate, ti_mean, ti_scale, clo, chi, mi, K, nc, s, t, limit, out, r, c,
                 mu_buf, pi_buf):  # pragma: no cover - compiled
    """Bands 1-4 of a cell of a model of ``K`` experts (``mu_buf``, ``pi_buf``: one slot per expert)."""
    for k in range(K):
        mu_buf[k] = horner_cell(coef, mi, k, nc, s)
    expert = 0
    if K == 1:
        pi_buf[0] = 1.0
    else:
        expert = _gate(gate, ti_mean, ti_scale, mi, K, t, pi_buf)
    mean = pi_buf[0] * mu_buf[0]
    for k in range(1, K):
        mean = mean + pi_buf[k] * mu_buf[k]
    var = 0.0
    p = 0.0
    for k in range(K):
        sg = sigma[mi, k]
        d = mu_buf[k] - mean
        var += pi_buf[k] * (sg * sg + d * d)
        p = p + pi_buf[k] * ndtr_cell((mu_buf[k] - limit) / sg)
    out[0, r, c] = min(max(mean, clo[mi]), chi[mi])
    out[1, r, c] = math.sqrt(var)
    out[2, r, c] = p
    out[3, r, c] = expert


@numba.njit(inline="always", nogil=True, error_model="numpy")
def _risk_row(x, ti, cls, has_ti, has_cls, lut, P, limit, strict, out, r, mu_buf, pi_buf):  # pragma: no cover
    """One row of cells: the closed form of gisslip.slip.closed_form, in the same order of operations.

    ``x``, ``ti``, ``cls`` are the row's slope (degrees), TI and class (``ti`` and ``cls``
    are ignored without ``has_ti`` / ``has_cls``); ``out[:5, r]`` receives the bands.
    ``mu_buf`` and ``pi_buf`` are scratch (one slot per expert) for models of more than two
    experts.
    """
    # unpacked once per row: unpacking the parameter arrays per cell costs a reference
    # count per array per cell, a third of the kernel's time
    coef, n_coef, n_exp, sigma, gate, ti_mean, ti_scale, sscale, slo, shi, tlo, thi, clo, chi = P
    for c in range(x.shape[0]):
        xc = x[c]
        mi = 0
        if has_cls:
            v = cls[c]
            mi = lut[v] if 0 <= v < lut.shape[0] else -1
        t = ti[c] if has_ti else np.nan
        flag = 0
        if math.isnan(xc):
            flag = 1
        elif mi < 0:
            flag = 8
        elif n_exp[mi] > 1 and math.isnan(t):
            flag = 16
        if flag:
            _no_value(out, r, c)
            out[4, r, c] = flag
            continue
        K = n_exp[mi]
        if xc < slo[mi] or xc > shi[mi]:
            flag |= 2
        if K > 1 and (t < tlo[mi] or t > thi[mi]):
            flag |= 4
        out[4, r, c] = flag
        if flag and strict:
            _no_value(out, r, c)
            continue
        nc = n_coef[mi]
        # beyond the constraint range the experts are held at their end values (closed_form doc)
        s = min(max(xc / sscale[mi], -1.0), 1.0)
        if K == 2:
            _two_experts(coef, sigma, gate, ti_mean, ti_scale, clo, chi, mi, nc, s, t, limit, out, r, c)
        else:
            _any_experts(coef, sigma, gate, ti_mean, ti_scale, clo, chi, mi, K, nc, s, t, limit, out, r, c,
                         mu_buf, pi_buf)


@numba.njit(parallel=True, cache=True, nogil=True, error_model="numpy")
def risk_from_slope(slope, ti, cls, has_ti, has_cls, lut, P, limit, strict, out):  # pragma: no cover
    rows = slope.shape[0]
    kmax = P[0].shape[1]
    for r in numba.prange(rows):
        mu_buf = np.empty(kmax)
        pi_buf = np.empty(kmax)
        # without TI or classes the (1, 1) placeholders stand in for every row
        _risk_row(slope[r], ti[r % ti.shape[0]], cls[r % cls.shape[0]], has_ti, has_cls, lut, P, limit, strict, out,
                  r, mu_buf, pi_buf)


@numba.njit(inline="always", nogil=True)
def slope_row(gx, gy, sin_h, cos_h, worst, tilt, x):  # pragma: no cover - compiled
    """Signed slope (degrees) of one row along a heading, as :func:`gisslip.slope.slope_along`
    and :func:`~gisslip.slope.worst_heading` compute it."""
    for c in range(x.shape[0]):
        a = gx[c]
        b = gy[c]
        if worst:
            x[c] = math.degrees(math.atan(math.hypot(a, b)))
        else:
            along = a * sin_h + b * cos_h
            if tilt:
                sign = 1.0 if along > 0 else (-1.0 if along < 0 else 0.0)
                x[c] = sign * math.degrees(math.atan(math.hypot(a, b)))
            else:
                x[c] = math.degrees(math.atan(along))


# cache=True: numba keys the cache on this file only; the inlined gisslip.slope row functions
# are covered by the tests that compare the map with predict_at (plane_gradient), which a
# stale cache after an edit of slope.py alone would fail
@numba.njit(parallel=True, cache=True, nogil=True, error_model="numpy")
def risk_from_dtm(z, h, res_x, res_y, heading_deg, worst, tilt, ti, cls, has_ti, has_cls, lut, P, limit, strict,
                   out):  # pragma: no cover - compiled
    """Every heading's bands of a block, from its DTM window with an ``h``-cell halo.

    ``out`` has shape (headings, bands, rows, cols): 5 bands, or 7 with the slope and the
    heading each cell was evaluated at. Each row's gradient is computed once, in registers
    and row buffers, for all headings.
    """
    n_head, n_bands, rows, cols = out.shape
    kmax = P[0].shape[1]
    dx, dy = window_scales(h, res_x, res_y)
    for r in numba.prange(rows):
        mu_buf = np.empty(kmax)
        pi_buf = np.empty(kmax)
        gx = np.empty(cols)
        gy = np.empty(cols)
        x = np.empty(cols)
        gradient_row(z, r, h, dx, dy, gx, gy)
        # without TI or classes the (1, 1) placeholders stand in for every row
        ti_row = ti[r % ti.shape[0]]
        cls_row = cls[r % cls.shape[0]]
        for k in range(n_head):
            th = math.radians(heading_deg[k])
            sin_h = 0.0 if worst[k] else math.sin(th)
            cos_h = 1.0 if worst[k] else math.cos(th)
            slope_row(gx, gy, sin_h, cos_h, worst[k], tilt, x)
            if n_bands > 5:
                for c in range(cols):
                    out[k, 5, r, c] = x[c]
                    if worst[k]:
                        hd = math.degrees(math.atan2(gx[c], gy[c]))
                        out[k, 6, r, c] = hd + 360.0 if hd < 0.0 else hd
                    else:
                        out[k, 6, r, c] = heading_deg[k] % 360.0
            _risk_row(x, ti_row, cls_row, has_ti, has_cls, lut, P, limit, strict, out[k], r, mu_buf, pi_buf)


@numba.njit(cache=True, nogil=True)
def count_flags(flags, counts):  # pragma: no cover - compiled
    """Add the cells of each flag value (0-63) of a flags band to ``counts``."""
    for r in range(flags.shape[0]):
        for c in range(flags.shape[1]):
            counts[int(flags[r, c])] += 1


def placeholder_2d(dtype: type) -> np.ndarray:
    """A (1, 1) stand-in for an absent TI or class array (the kernels take every row from it)."""
    return np.zeros((1, 1), dtype)


def risk_kernel(slope_deg: np.ndarray, ti: np.ndarray | None, table: ModelTable, *, limit_pct: float,
                classes: np.ndarray | None = None, strict: bool = False, out: np.ndarray | None = None) -> np.ndarray:
    """The fused per-cell kernel: slope and TI in, bands 1-5 out.

    Parameters
    ----------
    slope_deg : ndarray, 2-D
        Signed slope, degrees (NaN: no DTM).
    ti : ndarray, 2-D, or None
        Thermal inertia, J m^-2 K^-1 s^-1/2 (NaN: none). None for slope-only models.
    table : ModelTable
    limit_pct : float
        Slip limit of ``P(slip > limit)``, percent.
    classes : ndarray of int, 2-D, optional
        Terrain class per cell (``table.lut`` picks the model).
    strict : bool
        Blank out-of-domain cells instead of flagging them only.
    out : ndarray, float32, shape (>= 5, rows, cols), optional
        Output buffer (bands in :data:`BANDS` order).

    Returns
    -------
    ndarray, float32, shape (5 or more, rows, cols)
    """
    slope_deg = np.ascontiguousarray(slope_deg, dtype=np.float64)
    if slope_deg.ndim != 2:
        raise InputError(f"expected 2-D slopes, got shape {slope_deg.shape}", source="slope_deg")
    if out is None:
        out = np.empty((5, *slope_deg.shape), np.float32)
    has_ti = ti is not None
    tia = np.ascontiguousarray(ti, dtype=np.float64) if has_ti else placeholder_2d(np.float64)
    has_cls = classes is not None
    cla = np.ascontiguousarray(classes, dtype=np.int32) if has_cls else placeholder_2d(np.int32)
    if table.needs_ti and not has_ti:
        tia, has_ti = np.full(slope_deg.shape, np.nan), True
    risk_from_slope(slope_deg, tia, cla, has_ti, has_cls, table.lut, table.arrays(), float(limit_pct), bool(strict),
                    out)
    return out
