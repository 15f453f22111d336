"""Compiled per-vertex passes of a recolour: P(slip > limit) of the live drape, and the colour
ramp's table look-up.

A new slip limit recolours every shown vertex (about 10^6 on a HiRISE scene's 64 tiles), for
each connected browser that moves its slider. As numpy passes these were five temporaries and
a scipy call per expert; here each is one loop that holds no GIL, so two tiles colour on two
cores. The look-up gives the numpy pass's colours exactly (the same operations in the same
order, no fastmath). P(exceed) is the numpy pass's to a few ulp, not its bits: ``Phi`` is
:func:`gisslip.riskmap.kernel.ndtr_cell`, ``scipy.special.ndtr``'s branches (cephes) on
libm's ``erf`` / ``erfc``, where scipy has its own (1e6 vertices at four limits: 44 % of the
values differ, by at most 66 ulp; their colours, 1/256-wide bins, did not differ).
"""

from __future__ import annotations

import numba
import numpy as np

from gisslip.riskmap.kernel import ndtr_cell

__all__ = ["p_exceed_vertices", "ramp_lookup_vertices"]


@numba.njit(nogil=True, cache=True, error_model="numpy")
def p_exceed_vertices(pis, scaled, offsets, valid, out):  # pragma: no cover - compiled
    """``out[i] = sum_k pis[k, i] * Phi(scaled[k, i] - offsets[k])``, NaN where not ``valid[i]``:
    P(slip > L) of a mixture whose expert ``k`` has mean ``mu_k = scaled[k] * sigma_k`` and
    standard deviation ``sigma_k``, with ``offsets[k] = L / sigma_k``."""
    n_experts, n = scaled.shape
    for i in range(n):
        if not valid[i]:
            out[i] = np.nan
            continue
        acc = 0.0
        for k in range(n_experts):
            acc += pis[k, i] * ndtr_cell(scaled[k, i] - offsets[k])
        out[i] = acc


@numba.njit(nogil=True, cache=True, error_model="numpy")
def ramp_lookup_vertices(values, lo, span, n, shade, shades, table, out):  # pragma: no cover - compiled
    """``out[i] = table[bin(values[i]) * shades + shade[i]]``: the bin as matplotlib's (``t * n``
    floored, ``t = 1`` in the last bin), the no-data row ``n`` for non-finite values;
    ``shade`` of length 0: unshaded (the last shade factor)."""
    shaded = shade.size > 0
    for i in range(values.size):
        v = values[i]
        if np.isfinite(v):
            t = (v - lo) / span
            t = min(max(t, 0.0), 1.0) * n
            row = min(int(t), n - 1)
        else:
            row = n
        out[i] = table[row * shades + (shade[i] if shaded else shades - 1)]
