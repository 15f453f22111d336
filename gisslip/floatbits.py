"""Float32 values to fewer mantissa bits: rounding them, and how many bits values use.

A risk map with uncertainty stores its float bands to 12 of float32's 23 mantissa bits (the
rest would be noise that no codec shrinks, :mod:`gisslip.riskmap.bands`); a GeoPackage's
overview averages of such a band keep the bits their cells have (:mod:`gisslip.export.pyramid`).
"""

from __future__ import annotations

import numpy as np

#: Explicit mantissa bits of a float32.
FLOAT32_MANTISSA_BITS = 23


def keep_mantissa_bits(a: np.ndarray, bits: int) -> None:
    """Round float32 ``a`` in place to ``bits`` mantissa bits (of 23; to nearest, ties away from
    zero; NaN stays NaN).

    >>> a = np.array([1.0 + 2.0**-20, 30.0001, -0.1, 1.99999, np.nan], np.float32)
    >>> keep_mantissa_bits(a, 12)
    >>> a.tolist()[:4], bool(np.isnan(a[4]))
    ([1.0, 30.0, -0.100006103515625, 2.0], True)
    """
    drop = FLOAT32_MANTISSA_BITS - bits
    if drop <= 0:
        return
    u = a.view(np.uint32)
    u += np.uint32(1 << (drop - 1))  # a carry into the exponent is the rounding up (1.9999 -> 2)
    u &= np.uint32(~((1 << drop) - 1) & 0xFFFFFFFF)


def mantissa_bits_used(a: np.ndarray) -> int:
    """The fewest mantissa bits that hold every value of float32 ``a`` exactly (0 for none, or
    for values that are all powers of two).

    >>> mantissa_bits_used(np.array([1.0, 1.5, 0.75, np.nan], np.float32))
    1
    >>> mantissa_bits_used(np.array([0.1], np.float32))
    23
    """
    u = np.ascontiguousarray(a, np.float32).view(np.uint32)
    low = int(np.bitwise_or.reduce(u[np.isfinite(a)] & np.uint32(0x7FFFFF), initial=0))
    if low == 0:
        return 0
    return FLOAT32_MANTISSA_BITS - ((low & -low).bit_length() - 1)
