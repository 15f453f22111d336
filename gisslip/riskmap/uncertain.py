"""The compiled per-cell kernel with every source of uncertainty (issue 24): slope, TI, parameters.

The formula is :mod:`gisslip.slip.predictive`'s (its numpy reference; the kernel is tested
against it on random cells): the expert variances carry the slope's variance through the
expert curve's derivative and the coefficients' covariance; the gate is moderated by the TI's
variance and the gate's covariance (MacKay's probit approximation on logits relative to
expert 0). Besides today's five bands it writes the 5 % and 95 % slip quantiles, rounded to
1/16 % (exact in binary, so that they compress to little under the file's predictor), and
which source dominates the spread (0 intrinsic, 1 TI, 2 slope, 3 parameters).

A two-expert quantile is read from :mod:`gisslip.riskmap.quantile_table` (trilinear; the table
is the reference solver's, within its stated tolerance) and solved only on the table's rough
cells or off its grid; one expert's is exact (``mu + z sd``); more experts' are solved. The
slope's standard deviation comes from the DTM's vertical precision through the plane fit:
each gradient component is a weighted sum of the window's elevations, so with independent
errors of ``sigma_z`` its variance is ``sigma_z^2 / (n sum j^2 res^2)``; the slope along a
heading, ``atan(g . u)``, has the standard deviation ``sd(g . u) / (1 + (g . u)^2)``
(radians; the worst heading and the tilt: the gradient's magnitude, along the gradient).

A row without classes whose model has two experts (the paper's model) runs chunk by chunk,
pass by pass (:func:`_two_row`): the same operations per cell as the per-cell path, so the
same bits (tested), but the arithmetic vectorizes and the calls (exp, Phi) run in loops of
their own; it halved the kernel's time. In a row with classes the sand model's cells are
gathered into a row of their own for it (:func:`_sand_cells`); the others take the per-cell path.

This module is compiled only when a render asks for uncertainty; today's kernels
(:mod:`gisslip.riskmap.kernel`) are untouched by it.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from gisslip.errors import InputError
from gisslip.riskmap.bands import QUANTILE_STEPS_PER_PCT
from gisslip.riskmap.kernel import horner_cell, ndtr_cell, placeholder_2d, slope_row
from gisslip.riskmap.models import ModelTable
from gisslip.riskmap.quantile_table import (
    DELTA_SCALE,
    LEVEL,
    P_NODES,
    R_MIN,
    R_NODES,
    T_MAX,
    T_NODES,
    QuantileTable,
)
from gisslip.slope import gradient_row, window_scales

_STEPS = float(QUANTILE_STEPS_PER_PCT)
#: Bands 6-8 of a map with uncertainty (after :data:`~gisslip.riskmap.BANDS`): indices in ``out``.
Q05, Q95, SPREAD = 5, 6, 7
#: Buffer rows of one cell's experts.
_MU, _VAR, _P, _LOGIT, _SLOPE_VAR, _PARAM_VAR, _GATE_TI, _GATE_PARAM, _SIGMA2, _SD = range(10)
_ROWS = 10
_Z95 = 1.6448536269514722  # the standard normal's 95 % quantile
_INV_SQRT_2PI = 0.3989422804014327
_SOLVE_STEPS = 40  # as gisslip.slip.predictive.QUANTILE_ITERATIONS
_BRACKET_SD = 8.0  # as gisslip.slip.predictive.QUANTILE_BRACKET_SD
#: An expert's weight below which a two-expert cell's quantiles are the other's alone (its
#: effect on a 5 % level is below 1e-12 of probability, far below the table's bound).
_NEGLIGIBLE = 1e-12


@numba.njit(nogil=True, error_model="numpy", cache=True)
def _solve(buf, K, q, start):  # pragma: no cover - compiled
    """The ``q`` quantile of the cell's mixture (weights, means, variances in ``buf``), as
    :func:`gisslip.slip.predictive.mixture_quantile` solves it (rtsafe, in the same bracket),
    from ``start`` (NaN: the mixture's mean), stopping once converged."""
    lo = np.inf
    hi = -np.inf
    y = 0.0
    for k in range(K):
        sd = buf[_SD, k]
        lo = min(lo, buf[_MU, k] - _BRACKET_SD * sd)
        hi = max(hi, buf[_MU, k] + _BRACKET_SD * sd)
        y += buf[_P, k] * buf[_MU, k]
    y = min(max(y if math.isnan(start) else start, lo), hi)
    before = hi - lo
    for _ in range(_SOLVE_STEPS):
        f = -q
        dens = 0.0
        for k in range(K):
            sd = buf[_SD, k]
            u = (y - buf[_MU, k]) / sd
            f += buf[_P, k] * ndtr_cell(u)
            dens += buf[_P, k] * _INV_SQRT_2PI * math.exp(-0.5 * u * u) / sd
        if f < 0:
            lo = y
        else:
            hi = y
        step = f / dens if dens > 0 else np.inf
        newton = y - step
        y_new = newton if (lo < newton < hi and abs(step) < 0.5 * before) else 0.5 * (lo + hi)
        before = abs(y_new - y)
        y = y_new
        if before <= 1e-12 * (1.0 + abs(y)):
            break
    return y


@numba.njit(inline="always", nogil=True, error_model="numpy")
def _lerp3(v, i, j, k, q, fp, ft, fr):  # pragma: no cover - compiled
    """Trilinear interpolation of ``v[..., q]`` in the grid cell ``(i, j, k)``."""
    a = v[i, j, k, q] + fr * (v[i, j, k + 1, q] - v[i, j, k, q])
    b = v[i, j + 1, k, q] + fr * (v[i, j + 1, k + 1, q] - v[i, j + 1, k, q])
    c = v[i + 1, j, k, q] + fr * (v[i + 1, j, k + 1, q] - v[i + 1, j, k, q])
    d = v[i + 1, j + 1, k, q] + fr * (v[i + 1, j + 1, k + 1, q] - v[i + 1, j + 1, k, q])
    a += ft * (b - a)
    c += ft * (d - c)
    return a + fp * (c - a)


@numba.njit(inline="always", nogil=True, error_model="numpy")
def _tabulated(pairs, rough, p, t, r):  # pragma: no cover - compiled
    """Trilinear ``Q05(p, t, r)`` and ``Q95(p, t, r)`` of the table
    (:meth:`~gisslip.riskmap.quantile_table.QuantileTable.kernel_arrays`), and whether each
    one's cell is rough (the caller solves there)."""
    fp = p * (P_NODES - 1)
    i = min(int(fp), P_NODES - 2)
    fp -= i
    ft = (t + T_MAX) * ((T_NODES - 1) / (2.0 * T_MAX))
    j = min(int(ft), T_NODES - 2)
    ft -= j
    fr = (r - R_MIN) * ((R_NODES - 1) / (1.0 - R_MIN))
    k = min(max(int(fr), 0), R_NODES - 2)
    fr -= k
    return (_lerp3(pairs, i, j, k, 0, fp, ft, fr), _lerp3(pairs, i, j, k, 1, fp, ft, fr), rough[i, j, k, 0] != 0,
            rough[i, j, k, 1] != 0)


@numba.njit(inline="always", nogil=True, error_model="numpy")
def _two_quantiles(mu0, mu1, var0, var1, sd0, sd1, p0, p1, values, rough, buf):  # pragma: no cover - compiled
    """The 5 % and 95 % quantiles of a two-expert cell: the table, solved where it is rough or
    off its grid (only then are the experts written to ``buf``, which the solver reads)."""
    wide0 = var0 >= var1
    mu_b, sd_b, p_b = (mu0, sd0, p0) if wide0 else (mu1, sd1, p1)
    mu_o, sd_o, p_o = (mu1, sd1, p1) if wide0 else (mu0, sd0, p0)
    if p_o < _NEGLIGIBLE:  # the gate has settled on one expert: its own quantiles
        return mu_b - _Z95 * sd_b, mu_b + _Z95 * sd_b
    if p_b < _NEGLIGIBLE:
        return mu_o - _Z95 * sd_o, mu_o + _Z95 * sd_o
    r = sd_o / sd_b
    d = (mu_o - mu_b) / sd_b
    t = d / (abs(d) + DELTA_SCALE)
    if r < R_MIN or abs(t) > T_MAX:
        _two_into(buf, mu0, mu1, sd0, sd1, p0, p1)
        return _solve(buf, 2, LEVEL, np.nan), _solve(buf, 2, 1.0 - LEVEL, np.nan)
    lo, hi, lo_rough, hi_rough = _tabulated(values, rough, p_o, t, r)
    q05 = mu_b + sd_b * lo
    q95 = mu_b + sd_b * hi
    if lo_rough or hi_rough:  # a rough cell's value is still a good start: a few Newton steps from it
        _two_into(buf, mu0, mu1, sd0, sd1, p0, p1)
        q05 = _solve(buf, 2, LEVEL, q05) if lo_rough else q05
        q95 = _solve(buf, 2, 1.0 - LEVEL, q95) if hi_rough else q95
    return q05, q95


@numba.njit(inline="always", nogil=True)
def _two_into(buf, mu0, mu1, sd0, sd1, p0, p1):  # pragma: no cover - compiled
    """A two-expert cell's means, sds and weights into the rows of ``buf`` the solver reads."""
    buf[_MU, 0], buf[_MU, 1] = mu0, mu1
    buf[_SD, 0], buf[_SD, 1] = sd0, sd1
    buf[_P, 0], buf[_P, 1] = p0, p1


@numba.njit(inline="always", nogil=True, error_model="numpy")
def _experts(coef, sigma, dcoef, quad, mi, K, nc, xc, sscale, sx, buf):  # pragma: no cover - compiled
    """Each expert's mean, slope variance, parameter variance and predictive variance into
    ``buf``: ``d mu / dx`` and ``phi' C phi`` are polynomials in ``s`` too (``dcoef``, ``quad``:
    :meth:`~gisslip.riskmap.models.ModelTable.covariances`), each by Horner's rule."""
    u = xc / sscale
    s = min(max(u, -1.0), 1.0)
    per_deg = 1.0 / sscale if abs(u) <= 1.0 else 0.0
    for k in range(K):
        dmu = horner_cell(dcoef, mi, k, nc - 1, s) * per_deg if nc > 1 else 0.0
        pv = max(horner_cell(quad, mi, k, 2 * nc - 1, s), 0.0)
        sg = sigma[mi, k]
        buf[_MU, k] = horner_cell(coef, mi, k, nc, s)
        buf[_SLOPE_VAR, k] = dmu * dmu * (sx * sx)
        buf[_PARAM_VAR, k] = pv
        buf[_SIGMA2, k] = sg * sg
        buf[_VAR, k] = sg * sg + buf[_SLOPE_VAR, k] + pv
        buf[_SD, k] = math.sqrt(buf[_VAR, k])


@numba.njit(inline="always", nogil=True, error_model="numpy")
def _gate(gate, gate_cov, ti_mean, ti_scale, mi, K, t, st, buf):  # pragma: no cover - compiled
    """Moderated gate probabilities into ``buf[_P]``; returns the most likely expert."""
    if K == 1:
        buf[_P, 0] = 1.0
        buf[_GATE_TI, 0] = 0.0
        buf[_GATE_PARAM, 0] = 0.0
        return 0
    z = (t - ti_mean[mi]) / ti_scale[mi]
    eta0 = gate[mi, 0, 0] * z + gate[mi, 0, 1]
    top = -np.inf
    for k in range(K):
        eta = gate[mi, k, 0] * z + gate[mi, k, 1]
        g = gate_cov[mi, k]
        w = (gate[mi, k, 0] - gate[mi, 0, 0]) * st / ti_scale[mi]
        buf[_GATE_TI, k] = w * w
        buf[_GATE_PARAM, k] = z * (g[0, 0] * z + g[0, 1]) + (g[1, 0] * z + g[1, 1])
        if k == 0:  # no variance relative to itself: r_0 = 1
            buf[_LOGIT, k] = eta
        else:
            rk = 1.0 / math.sqrt(1.0 + math.pi * (buf[_GATE_TI, k] + buf[_GATE_PARAM, k]) / 8.0)
            buf[_LOGIT, k] = eta * rk + eta0 * (1.0 - rk)
        top = max(top, buf[_LOGIT, k])
    tot = 0.0
    for k in range(K):
        buf[_P, k] = math.exp(buf[_LOGIT, k] - top)
        tot += buf[_P, k]
    expert = 0
    for k in range(K):
        buf[_P, k] = buf[_P, k] / tot
        if buf[_P, k] > buf[_P, expert]:
            expert = k
    return expert


@numba.njit(inline="always", nogil=True, error_model="numpy")
def _mixture(buf, K, limit, out, r, c):  # pragma: no cover - compiled
    """Mean (unclipped, returned), standard deviation, P(exceed) and the dominant source of the spread."""
    m = buf[_P, 0] * buf[_MU, 0]
    for k in range(1, K):
        m = m + buf[_P, k] * buf[_MU, k]
    var = 0.0
    p = 0.0
    c0 = c1 = c2 = c3 = 0.0
    for k in range(K):
        pk = buf[_P, k]
        d = buf[_MU, k] - m
        g2 = (pk * d) * (pk * d)
        var += pk * (buf[_VAR, k] + d * d)
        p += pk * ndtr_cell((buf[_MU, k] - limit) / buf[_SD, k])
        c0 += pk * (buf[_SIGMA2, k] + d * d)
        c1 += g2 * buf[_GATE_TI, k]
        c2 += pk * buf[_SLOPE_VAR, k]
        c3 += pk * buf[_PARAM_VAR, k] + g2 * buf[_GATE_PARAM, k]
    out[1, r, c] = math.sqrt(var)
    out[2, r, c] = p
    top = max(max(c0, c1), max(c2, c3))
    out[SPREAD, r, c] = 0 if c0 == top else (1 if c1 == top else (2 if c2 == top else 3))
    return m


@numba.njit(inline="always", nogil=True)
def _rounded(q, lo, hi):  # pragma: no cover - compiled
    """A quantile clipped to the slip bounds and rounded to :data:`QUANTILE_STEPS_PER_PCT` steps a percent."""
    return math.floor(min(max(q, lo), hi) * _STEPS + 0.5) / _STEPS


@numba.njit(inline="always", nogil=True, error_model="numpy")
def _cell(M, dcoef, quad, gate_cov, values, rough, mi, xc, sx, t, st, limit, out, r, c,
          buf):  # pragma: no cover - compiled
    """Bands 1-4 and 6-8 of one predicted cell (``M``: the model arrays, unpacked per row)."""
    coef, n_coef, n_exp, sigma, gate, ti_mean, ti_scale, sscale, clo, chi = M
    K = n_exp[mi]
    _experts(coef, sigma, dcoef, quad, mi, K, n_coef[mi], xc, sscale[mi], sx, buf)
    expert = _gate(gate, gate_cov, ti_mean, ti_scale, mi, K, t, st, buf)
    m = _mixture(buf, K, limit, out, r, c)
    out[0, r, c] = min(max(m, clo[mi]), chi[mi])
    out[3, r, c] = expert
    if K == 1:
        sd = buf[_SD, 0]
        q05, q95 = buf[_MU, 0] - _Z95 * sd, buf[_MU, 0] + _Z95 * sd
    elif K == 2:
        q05, q95 = _two_quantiles(buf[_MU, 0], buf[_MU, 1], buf[_VAR, 0], buf[_VAR, 1], buf[_SD, 0], buf[_SD, 1],
                                  buf[_P, 0], buf[_P, 1], values, rough, buf)
    else:
        q05, q95 = _solve(buf, K, LEVEL, np.nan), _solve(buf, K, 1.0 - LEVEL, np.nan)
    out[Q05, r, c] = _rounded(q05, clo[mi], chi[mi])
    out[Q95, r, c] = _rounded(q95, clo[mi], chi[mi])


@numba.njit(inline="always", nogil=True)
def _blank(out, r, c):  # pragma: no cover - compiled
    """Every band but the flags of a cell without a prediction: NaN."""
    for b in range(out.shape[0]):
        if b != 4 and b < 8:
            out[b, r, c] = np.nan


@numba.njit(inline="always", nogil=True)
def _cell_flags(xc, mi, t, K, slo, shi, tlo, thi):  # pragma: no cover - compiled
    """A cell's flags, as :func:`gisslip.riskmap.kernel` sets them; negative: no prediction."""
    if math.isnan(xc):
        return -1
    if mi < 0:
        return -8
    if K > 1 and math.isnan(t):
        return -16
    flag = 0
    if xc < slo or xc > shi:
        flag |= 2
    if K > 1 and (t < tlo or t > thi):
        flag |= 4
    return flag


#: Cells of a row the two-expert row path takes at a time (its scratch rows, 32 KB, stay in L1: 128 beat 256 by 8 %).
_CHUNK = 128
#: Scratch rows of the row path: the scaled slope and d s / d slope, each expert's mean, slope
#: derivative, parameter variance, variance and sd, logit and gate variances, weight, P argument,
#: slope variance; the standardized mixture (wide expert's mean and sd, the other's weight,
#: separation and sd ratio), the table's values, and whether the solver must answer.
(_S, _PER_DEG, _MU0, _MU1, _DM0, _DM1, _PV0, _PV1, _VAR0, _VAR1, _SD0, _SD1, _E0, _E1, _GT0, _GT1, _GP0, _GP1,
 _P0, _P1, _A0, _A1, _SV0, _SV1, _MUB, _SDB, _PO, _TT, _RR, _Q05, _Q95, _FIX) = range(32)


@numba.njit(inline="always", nogil=True, error_model="numpy")
def _poly_rows(a, mi, n, s, acc0, acc1, m):  # pragma: no cover - compiled
    """Experts 0 and 1 of ``a[mi]`` (``n`` coefficients) at ``s[:m]``: Horner's rule a
    coefficient at a time over the chunk (:func:`~gisslip.riskmap.kernel.horner_cell`'s
    operations per cell, so its bits; the loop over cells vectorizes)."""
    c0 = a[mi, 0, n - 1]
    c1 = a[mi, 1, n - 1]
    for i in range(m):
        acc0[i] = c0
        acc1[i] = c1
    for j in range(n - 2, -1, -1):
        c0 = a[mi, 0, j]
        c1 = a[mi, 1, j]
        for i in range(m):
            acc0[i] = acc0[i] * s[i] + c0
            acc1[i] = acc1[i] * s[i] + c1


@numba.njit(inline="always", nogil=True, error_model="numpy")
def _experts_rows(M, dcoef, quad, sx, w, m):  # pragma: no cover - compiled
    """:func:`_experts` of model 0 (two experts) on a chunk of ``m`` cells (slopes in ``w[_S]``)."""
    coef, n_coef, n_exp, sigma, gate, ti_mean, ti_scale, sscale, clo, chi = M
    nc = n_coef[0]
    _poly_rows(coef, 0, nc, w[_S], w[_MU0], w[_MU1], m)
    if nc > 1:
        _poly_rows(dcoef, 0, nc - 1, w[_S], w[_DM0], w[_DM1], m)
    else:
        w[_DM0, :m] = 0.0
        w[_DM1, :m] = 0.0
    _poly_rows(quad, 0, 2 * nc - 1, w[_S], w[_PV0], w[_PV1], m)
    s0, s1 = sigma[0, 0], sigma[0, 1]
    for i in range(m):
        sxx = sx[i] * sx[i]
        d0 = w[_DM0, i] * w[_PER_DEG, i]
        d1 = w[_DM1, i] * w[_PER_DEG, i]
        w[_SV0, i] = d0 * d0 * sxx
        w[_SV1, i] = d1 * d1 * sxx
        w[_PV0, i] = max(w[_PV0, i], 0.0)
        w[_PV1, i] = max(w[_PV1, i], 0.0)
        w[_VAR0, i] = s0 * s0 + w[_SV0, i] + w[_PV0, i]
        w[_VAR1, i] = s1 * s1 + w[_SV1, i] + w[_PV1, i]
        w[_SD0, i] = math.sqrt(w[_VAR0, i])
        w[_SD1, i] = math.sqrt(w[_VAR1, i])


@numba.njit(inline="always", nogil=True, error_model="numpy")
def _gate_rows(gate, gate_cov, ti_mean, ti_scale, t, st, w, m):  # pragma: no cover - compiled
    """:func:`_gate` of model 0 (two experts) on a chunk: the weights into ``w[_P0]``, ``w[_P1]``."""
    g0, g1 = gate_cov[0, 0], gate_cov[0, 1]
    ts, tm = ti_scale[0], ti_mean[0]
    a0, b0, a1, b1 = gate[0, 0, 0], gate[0, 0, 1], gate[0, 1, 0], gate[0, 1, 1]
    for i in range(m):
        z = (t[i] - tm) / ts
        l0 = a0 * z + b0
        w0 = (a0 - a0) * st[i] / ts
        w1 = (a1 - a0) * st[i] / ts
        w[_GT0, i] = w0 * w0
        w[_GT1, i] = w1 * w1
        w[_GP0, i] = z * (g0[0, 0] * z + g0[0, 1]) + (g0[1, 0] * z + g0[1, 1])
        w[_GP1, i] = z * (g1[0, 0] * z + g1[0, 1]) + (g1[1, 0] * z + g1[1, 1])
        rk = 1.0 / math.sqrt(1.0 + math.pi * (w[_GT1, i] + w[_GP1, i]) / 8.0)
        l1 = (a1 * z + b1) * rk + l0 * (1.0 - rk)
        top = max(l0, l1)
        w[_E0, i] = l0 - top
        w[_E1, i] = l1 - top
    for i in range(m):  # the exponentials (calls) in a loop of their own
        p0 = math.exp(w[_E0, i])
        p1 = math.exp(w[_E1, i])
        tot = p0 + p1
        w[_P0, i] = p0 / tot
        w[_P1, i] = p1 / tot


@numba.njit(inline="always", nogil=True, error_model="numpy")
def _mixture_rows(M, limit, w, m, out, r, c0):  # pragma: no cover - compiled
    """:func:`_mixture` on a chunk: bands 1-4 and the spread's source of ``out[:, r, c0:c0 + m]``."""
    coef, n_coef, n_exp, sigma, gate, ti_mean, ti_scale, sscale, clo, chi = M
    s0, s1 = sigma[0, 0], sigma[0, 1]
    lo, hi = clo[0], chi[0]
    for i in range(m):
        p0, p1 = w[_P0, i], w[_P1, i]
        mu0, mu1 = w[_MU0, i], w[_MU1, i]
        mean = p0 * mu0
        mean = mean + p1 * mu1
        d0, d1 = mu0 - mean, mu1 - mean
        h0, h1 = (p0 * d0) * (p0 * d0), (p1 * d1) * (p1 * d1)
        var = p0 * (w[_VAR0, i] + d0 * d0) + p1 * (w[_VAR1, i] + d1 * d1)
        out[1, r, c0 + i] = math.sqrt(var)
        w[_A0, i] = (mu0 - limit) / w[_SD0, i]
        w[_A1, i] = (mu1 - limit) / w[_SD1, i]
        k0 = p0 * (s0 * s0 + d0 * d0) + p1 * (s1 * s1 + d1 * d1)
        k1 = h0 * w[_GT0, i] + h1 * w[_GT1, i]
        k2 = p0 * w[_SV0, i] + p1 * w[_SV1, i]
        k3 = (p0 * w[_PV0, i] + h0 * w[_GP0, i]) + (p1 * w[_PV1, i] + h1 * w[_GP1, i])
        most = max(max(k0, k1), max(k2, k3))
        out[SPREAD, r, c0 + i] = 0 if k0 == most else (1 if k1 == most else (2 if k2 == most else 3))
        out[0, r, c0 + i] = min(max(mean, lo), hi)
        out[3, r, c0 + i] = 1 if p1 > p0 else 0
    for i in range(m):  # Phi (calls, branches) in a loop of its own
        out[2, r, c0 + i] = w[_P0, i] * ndtr_cell(w[_A0, i]) + w[_P1, i] * ndtr_cell(w[_A1, i])


@numba.njit(inline="always", nogil=True, error_model="numpy")
def _quantile_rows(values, rough, lo, hi, w, m, out, r, c0):  # pragma: no cover - compiled
    """:func:`_two_quantiles` on a chunk where the table answers (``w[_FIX]`` 1 where it does
    not: a rough or off-grid cell, which the caller solves): the standardized mixture of each
    cell (vectorizes), the table's lookups (gathers), then the settled gates and the rounding."""
    for i in range(m):
        wide0 = w[_VAR0, i] >= w[_VAR1, i]
        mu_b = w[_MU0, i] if wide0 else w[_MU1, i]
        sd_b = w[_SD0, i] if wide0 else w[_SD1, i]
        mu_o = w[_MU1, i] if wide0 else w[_MU0, i]
        sd_o = w[_SD1, i] if wide0 else w[_SD0, i]
        p_o = w[_P1, i] if wide0 else w[_P0, i]
        rr = sd_o / sd_b
        d = (mu_o - mu_b) / sd_b
        tt = d / (abs(d) + DELTA_SCALE)
        on_grid = rr >= R_MIN and abs(tt) <= T_MAX and p_o >= 0.0
        # off the grid (and NaN: no slope, no TI) a harmless node is read, and the cell marked for the solver
        w[_MUB, i], w[_SDB, i] = mu_b, sd_b
        w[_PO, i] = p_o if on_grid else 0.0
        w[_TT, i] = tt if on_grid else 0.0
        w[_RR, i] = rr if on_grid else 1.0
        w[_FIX, i] = 0.0 if on_grid else 1.0
    for i in range(m):
        q05, q95, lo_rough, hi_rough = _tabulated(values, rough, w[_PO, i], w[_TT, i], w[_RR, i])
        w[_Q05, i], w[_Q95, i] = q05, q95
        if lo_rough or hi_rough:
            w[_FIX, i] = 1.0
    for i in range(m):
        wide0 = w[_VAR0, i] >= w[_VAR1, i]
        p_b = w[_P0, i] if wide0 else w[_P1, i]
        p_o = w[_P1, i] if wide0 else w[_P0, i]
        mu_o = w[_MU1, i] if wide0 else w[_MU0, i]
        sd_o = w[_SD1, i] if wide0 else w[_SD0, i]
        mu_b, sd_b = w[_MUB, i], w[_SDB, i]
        q05 = mu_b + sd_b * w[_Q05, i]
        q95 = mu_b + sd_b * w[_Q95, i]
        if p_b < _NEGLIGIBLE:
            q05, q95 = mu_o - _Z95 * sd_o, mu_o + _Z95 * sd_o
            w[_FIX, i] = 0.0
        if p_o < _NEGLIGIBLE:
            q05, q95 = mu_b - _Z95 * sd_b, mu_b + _Z95 * sd_b
            w[_FIX, i] = 0.0
        out[Q05, r, c0 + i] = _rounded(q05, lo, hi)
        out[Q95, r, c0 + i] = _rounded(q95, lo, hi)


@numba.njit(nogil=True, error_model="numpy", cache=True)
def _two_row(x, sx, ti, tsd, has_tsd, ti_rel, P, C, T, limit, strict, out, r, buf):  # pragma: no cover - compiled
    """:func:`_uncertain_row` of a row without classes whose model has two experts: the same
    operations (so the same bits), a chunk of cells at a time, pass by pass, so that the
    arithmetic vectorizes and the calls (exp, Phi) run in loops of their own."""
    coef, n_coef, n_exp, sigma, gate, ti_mean, ti_scale, sscale, slo, shi, tlo, thi, clo, chi = P
    M = (coef, n_coef, n_exp, sigma, gate, ti_mean, ti_scale, sscale, clo, chi)
    dcoef, quad, gate_cov = C
    values, rough = T
    w = np.empty((_FIX + 1, _CHUNK))
    st = np.empty(_CHUNK)
    ss = sscale[0]
    per_deg = 1.0 / ss
    for c0 in range(0, x.shape[0], _CHUNK):
        m = min(_CHUNK, x.shape[0] - c0)
        xs, sxs, ts = x[c0:c0 + m], sx[c0:c0 + m], ti[c0:c0 + m]
        for i in range(m):
            u = xs[i] / ss
            w[_S, i] = min(max(u, -1.0), 1.0)
            w[_PER_DEG, i] = per_deg if abs(u) <= 1.0 else 0.0
            v = tsd[c0 + i] if has_tsd else np.nan
            v = ti_rel * abs(ts[i]) if math.isnan(v) else v  # no interval of its own: the raster's relative error
            st[i] = 0.0 if math.isnan(v) else v
        _experts_rows(M, dcoef, quad, sxs, w, m)
        _gate_rows(gate, gate_cov, ti_mean, ti_scale, ts, st, w, m)
        _mixture_rows(M, limit, w, m, out, r, c0)
        _quantile_rows(values, rough, clo[0], chi[0], w, m, out, r, c0)
        for i in range(m):  # flags, blanks, and the quantiles the table does not give
            c = c0 + i
            flag = _cell_flags(xs[i], 0, ts[i], 2, slo[0], shi[0], tlo[0], thi[0])
            out[4, r, c] = abs(flag)
            if flag < 0 or (flag and strict):
                _blank(out, r, c)
            elif w[_FIX, i] != 0.0:
                q05, q95 = _two_quantiles(w[_MU0, i], w[_MU1, i], w[_VAR0, i], w[_VAR1, i], w[_SD0, i], w[_SD1, i],
                                          w[_P0, i], w[_P1, i], values, rough, buf)
                out[Q05, r, c] = _rounded(q05, clo[0], chi[0])
                out[Q95, r, c] = _rounded(q95, clo[0], chi[0])


@numba.njit(nogil=True, error_model="numpy", cache=True)
def _sand_cells(x, sx, ti, tsd, has_tsd, ti_rel, models, P, C, T, limit, strict, out, r,
                buf):  # pragma: no cover - compiled
    """:func:`_two_row` on the cells of a row whose model is 0 (the sand model, two experts),
    gathered into a row of their own and written back: a class raster's row is mostly sand, and
    the row path computes each cell as the per-cell path does (the same bits, tested)."""
    n = 0
    for c in range(x.shape[0]):
        n += models[c] == 0
    if n == 0:
        return
    at = np.empty(n, np.int64)
    k = 0
    for c in range(x.shape[0]):
        if models[c] == 0:
            at[k] = c
            k += 1
    xs, sxs, ts = x[at], sx[at], ti[at]
    tss = tsd[at] if has_tsd else tsd[:1]
    bands = min(out.shape[0], 8)  # the slope bands (9, 10) are the caller's
    row = np.empty((bands, 1, n), out.dtype)
    _two_row(xs, sxs, ts, tss, has_tsd, ti_rel, P, C, T, limit, strict, row, np.int64(0), buf)
    for b in range(bands):
        for i in range(n):
            out[b, r, at[i]] = row[b, 0, i]


@numba.njit(nogil=True, error_model="numpy", cache=True)
def _uncertain_row(x, sx, ti, tsd, cls, has_ti, has_tsd, ti_rel, has_cls, lut, P, C, T, limit, strict, out, r,
                   buf):  # pragma: no cover - compiled
    """One row of cells: slope ``x`` and its sd ``sx`` (degrees), TI and its sd (``tsd``; where
    it is NaN or absent, ``ti_rel`` times the TI), class; every band of ``out[:, r]``."""
    # unpacked once per row: per cell, numba counts a reference per array (as in kernel.py)
    coef, n_coef, n_exp, sigma, gate, ti_mean, ti_scale, sscale, slo, shi, tlo, thi, clo, chi = P
    M = (coef, n_coef, n_exp, sigma, gate, ti_mean, ti_scale, sscale, clo, chi)
    two = has_ti and n_exp[0] == 2
    if two and not has_cls:  # one two-expert model for the whole row
        _two_row(x, sx, ti, tsd, has_tsd, ti_rel, P, C, T, limit, strict, out, r, buf)
        return
    models = np.empty(x.shape[0], np.int64)
    for c in range(x.shape[0]):
        v = cls[c] if has_cls else 0
        models[c] = (lut[v] if 0 <= v < lut.shape[0] else -1) if has_cls else 0
    if two:  # the cells of the sand model (model 0) take the row path, gathered; the others follow
        _sand_cells(x, sx, ti, tsd, has_tsd, ti_rel, models, P, C, T, limit, strict, out, r, buf)
    dcoef, quad, gate_cov = C
    values, rough = T
    for c in range(x.shape[0]):
        mi = models[c]
        if two and mi == 0:
            continue
        t = ti[c] if has_ti else np.nan
        j = max(mi, 0)
        flag = _cell_flags(x[c], mi, t, n_exp[j], slo[j], shi[j], tlo[j], thi[j])
        out[4, r, c] = abs(flag)
        if flag < 0 or (flag and strict):
            _blank(out, r, c)
            continue
        st = tsd[c] if has_tsd else np.nan
        if math.isnan(st):  # no interval of its own: the TI raster's relative error
            st = ti_rel * abs(t)
        _cell(M, dcoef, quad, gate_cov, values, rough, mi, x[c], sx[c], t, 0.0 if math.isnan(st) else st, limit,
              out, r, c, buf)


@numba.njit(inline="always", nogil=True)
def _slope_sd(a, b, sin_h, cos_h, along_heading, vgx, vgy):  # pragma: no cover - compiled
    """Standard deviation (degrees) of a cell's slope from its gradient ``(a, b)`` and the
    gradient components' variances: along a heading, or (worst heading, tilt) the magnitude."""
    if along_heading:
        g = a * sin_h + b * cos_h
        var = sin_h * sin_h * vgx + cos_h * cos_h * vgy
    else:
        g2 = a * a + b * b
        var = (a * a * vgx + b * b * vgy) / g2 if g2 > 0.0 else 0.5 * (vgx + vgy)
        g = math.sqrt(g2)
    return math.degrees(math.sqrt(var) / (1.0 + g * g))


@numba.njit(inline="always", nogil=True)
def _slope_sd_row(gx, gy, sin_h, cos_h, along_heading, vgx, vgy, sx):  # pragma: no cover - compiled
    """:func:`_slope_sd` of one row."""
    for c in range(sx.shape[0]):
        sx[c] = _slope_sd(gx[c], gy[c], sin_h, cos_h, along_heading, vgx, vgy)


@numba.njit(cache=True, nogil=True)
def slope_sd_at(gx, gy, heading_deg, worst, tilt, vg, out):  # pragma: no cover - compiled
    """:func:`_slope_sd` of points, each with its own heading (degrees; ``worst``: uphill)."""
    for i in range(out.shape[0]):
        th = math.radians(heading_deg[i])
        out[i] = _slope_sd(gx[i], gy[i], math.sin(th), math.cos(th), not (worst or tilt), vg[0], vg[1])


@numba.njit(parallel=True, cache=True, nogil=True, error_model="numpy")
def uncertain_from_dtm(z, h, res_x, res_y, heading_deg, worst, tilt, vg, ti, tsd, cls, has_ti, has_tsd, ti_rel,
                       has_cls, lut, P, C, T, limit, strict, out):  # pragma: no cover - compiled
    """Every heading's bands of a block with uncertainty, from its DTM window with an ``h``-cell halo.

    ``out``: (headings, bands, rows, cols), 8 bands (:data:`UNCERTAINTY_BANDS` after the five),
    or 10 with the slope and the heading. ``vg``: the variances of the gradient's east and
    north components (DTM precision squared over the plane fit's sums). ``C``: the models'
    :meth:`~gisslip.riskmap.models.ModelTable.covariances`; ``T``: the quantile table's ``(values, rough)``.
    """
    n_head, n_bands, rows, cols = out.shape
    kmax = P[0].shape[1]
    dx, dy = window_scales(h, res_x, res_y)
    for r in numba.prange(rows):
        buf = np.empty((_ROWS, kmax))
        gx = np.empty(cols)
        gy = np.empty(cols)
        x = np.empty(cols)
        sx = np.empty(cols)
        gradient_row(z, r, h, dx, dy, gx, gy)
        ti_row, tsd_row, cls_row = ti[r % ti.shape[0]], tsd[r % tsd.shape[0]], cls[r % cls.shape[0]]
        for k in range(n_head):
            th = math.radians(heading_deg[k])
            sin_h = 0.0 if worst[k] else math.sin(th)
            cos_h = 1.0 if worst[k] else math.cos(th)
            slope_row(gx, gy, sin_h, cos_h, worst[k], tilt, x)
            _slope_sd_row(gx, gy, sin_h, cos_h, not (worst[k] or tilt), vg[0], vg[1], sx)
            if n_bands > 8:
                for c in range(cols):
                    out[k, 8, r, c] = x[c]
                    hd = math.degrees(math.atan2(gx[c], gy[c])) if worst[k] else heading_deg[k] % 360.0
                    out[k, 9, r, c] = hd + 360.0 if hd < 0.0 else hd
            _uncertain_row(x, sx, ti_row, tsd_row, cls_row, has_ti, has_tsd, ti_rel, has_cls, lut, P, C, T, limit,
                           strict, out[k], np.int64(r), buf)  # one row signature for both kernels


@numba.njit(parallel=True, cache=True, nogil=True, error_model="numpy")
def uncertain_from_slope(slope, slope_sd, ti, tsd, cls, has_ti, has_tsd, ti_rel, has_cls, lut, P, C, T, limit,
                         strict, out):  # pragma: no cover - compiled
    """:func:`uncertain_from_dtm` given each cell's slope and its standard deviation (degrees)."""
    kmax = P[0].shape[1]
    for r in numba.prange(slope.shape[0]):
        buf = np.empty((_ROWS, kmax))
        _uncertain_row(slope[r], slope_sd[r % slope_sd.shape[0]], ti[r % ti.shape[0]], tsd[r % tsd.shape[0]],
                       cls[r % cls.shape[0]], has_ti, has_tsd, ti_rel, has_cls, lut, P, C, T, limit, strict, out,
                       np.int64(r), buf)


def _grid_or_placeholder(a: np.ndarray | None, dtype: type) -> tuple[np.ndarray, bool]:
    """A 2-D contiguous array and True, or the kernels' (1, 1) stand-in and False."""
    if a is None:
        return placeholder_2d(dtype), False
    return np.ascontiguousarray(a, dtype=dtype), True


def uncertainty_kernel(slope_deg: np.ndarray, ti: np.ndarray | None, table: ModelTable, quantiles: QuantileTable, *,
                       limit_pct: float, slope_sd: np.ndarray | float = 0.0, ti_sd: np.ndarray | None = None,
                       ti_rel_error: float = 0.0, classes: np.ndarray | None = None, strict: bool = False,
                       parameters: bool = True) -> np.ndarray:
    """The uncertainty kernel on cells given their slope: bands 1-5 and 6-8 (:data:`UNCERTAINTY_BANDS`).

    Parameters
    ----------
    slope_deg : ndarray, 2-D
        Signed slope, degrees (NaN: none).
    ti : ndarray, 2-D, or None
        Thermal inertia (NaN: none); None for slope-only models.
    table : ModelTable
    quantiles : QuantileTable
        :func:`gisslip.riskmap.quantile_table.load`.
    limit_pct : float
    slope_sd : ndarray or float
        The slope's standard deviation, degrees (broadcast to ``slope_deg``).
    ti_sd : ndarray, 2-D, optional
        The TI's standard deviation per cell; without it ``ti_rel_error`` times the TI.
    classes : ndarray of int, 2-D, optional
    strict : bool
    parameters : bool
        Include the models' parameter covariances.

    Returns
    -------
    ndarray, float32, shape (8, rows, cols)
    """
    x = np.ascontiguousarray(slope_deg, dtype=np.float64)
    if x.ndim != 2:
        raise InputError(f"expected 2-D slopes, got shape {x.shape}", source="slope_deg")
    sx = np.ascontiguousarray(np.broadcast_to(np.asarray(slope_sd, np.float64), x.shape))
    if table.needs_ti and ti is None:
        ti = np.full(x.shape, np.nan)
    tia, has_ti = _grid_or_placeholder(ti, np.float64)
    tsd, has_tsd = _grid_or_placeholder(ti_sd, np.float64)
    cla, has_cls = _grid_or_placeholder(classes, np.int32)
    out = np.empty((8, *x.shape), np.float32)
    uncertain_from_slope(x, sx, tia, tsd, cla, has_ti, has_tsd, float(ti_rel_error), has_cls, table.lut,
                         table.arrays(), table.covariances(parameters), quantiles.kernel_arrays(),
                         float(limit_pct), bool(strict), out)
    return out
