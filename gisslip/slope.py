"""Rover-scale, heading-aware terrain slope from a DTM.

The slope a rover feels is not the slope of one DTM cell: the wheels span the vehicle, so
gisslip fits a least-squares plane ``z = a + gx * x + gy * y`` over a rover-sized window
and takes the slope of that plane. Curiosity is 3 m long (paper, section V), so the window
is the square of cells whose centres lie within +/- ``length_m / 2`` = 1.5 m of the cell's
centre in each axis: ``(2h + 1) x (2h + 1)`` cells with ``h = max(1, floor(1.5 m / res))``
(3 x 3 cells on a 1 m HiRISE DTM, 7 x 7 on a 0.5 m one, 3 x 3 on a 2 m one). A cell whose
window holds a nodata cell or runs off the raster has no slope (NaN).

On a complete, symmetric window the plane fit's normal equations decouple, so

    gx = sum_ij x_j z_ij / sum_ij x_j^2,   gy = sum_ij y_i z_ij / sum_ij y_i^2

with ``x_j = j * res_x`` (east positive) and ``y_i = -i * res_y`` (rows run south). For
``h = 1`` this is the Prewitt operator.

The slope along a heading ``theta`` (degrees clockwise from grid north; the unit vector
``d = (sin theta, cos theta)`` in (east, north)) is the rover's pitch on that plane,

    slope_deg = atan(gx sin theta + gy cos theta)        # "pitch" mode (default)

positive when driving uphill, as the paper's slope is. The paper's drive slope is the
*magnitude* of the rover tilt signed by up or down hill; ``mode="tilt"`` gives that,
``sign(g . d) * atan(|g|)``. The worst heading (largest slip under a model that is
non-decreasing in slope) is straight uphill: heading ``atan2(gx, gy)``, slope
``atan(|g|)``.

All functions broadcast like numpy ufuncs.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numba
import numpy as np

from gisslip.errors import InputError

__all__ = [
    "ROVER_LENGTH_M",
    "SlopeMode",
    "window_half_cells",
    "plane_gradient",
    "gradient",
    "slope_along",
    "worst_heading",
    "worst_slope",
    "heading_of",
]

#: Curiosity's length, metres (paper section V): the side of the plane-fit window.
ROVER_LENGTH_M = 3.0

SlopeMode = Literal["pitch", "tilt"]


def window_half_cells(res_m: float, length_m: float = ROVER_LENGTH_M) -> int:
    """Half-width ``h`` (cells) of the plane-fit window for a DTM of ``res_m`` metres.

    The window is ``2h + 1`` cells square, holding the cells whose centres lie within
    ``length_m / 2`` of the centre cell's, with at least one neighbour on each side.

    Examples
    --------
    >>> window_half_cells(1.0), window_half_cells(0.5), window_half_cells(2.0)
    (1, 3, 1)
    """
    if not (np.isfinite(res_m) and res_m > 0):
        raise InputError(f"expected a positive cell size in metres, got {res_m!r}", source="res_m")
    if not (np.isfinite(length_m) and length_m > 0):
        raise InputError(f"expected a positive rover length in metres, got {length_m!r}", source="length_m")
    return max(1, int(math.floor(length_m / 2.0 / res_m + 1e-9)))


@numba.njit(inline="always", nogil=True)
def window_scales(h, res_x, res_y):  # pragma: no cover - compiled
    """The plane fit's divisors: ``1 / (n sum j^2 res)`` east and north (n = 2h + 1)."""
    n = 2 * h + 1
    sjj = 0.0
    for j in range(-h, h + 1):
        sjj += j * j
    # the window sums over rows (or columns) n times, so each slope divides by n sum j^2
    return 1.0 / (n * sjj * res_x), 1.0 / (n * sjj * res_y)


@numba.njit(inline="always", nogil=True)
def gradient_row(z, r, h, dx, dy, gx, gy):  # pragma: no cover - compiled
    """Row ``r`` of the plane-fit gradient of a block with an ``h``-cell halo, into the 1-D
    ``gx`` and ``gy`` (float64, used as the accumulators)."""
    cols = gx.shape[0]
    for c in range(cols):
        gx[c] = 0.0
        gy[c] = 0.0
    # window offsets outside, cells inside: the inner loop runs along a row, so it
    # vectorises; each cell still sums its window in the same order
    for i in range(-h, h + 1):
        zr = z[r + h + i]
        for j in range(-h, h + 1):
            for c in range(cols):
                v = zr[c + h + j]
                gx[c] += j * v
                gy[c] += i * v
    for c in range(cols):
        # NaN anywhere in the window propagates: no slope without the whole rover footprint
        gx[c] = gx[c] * dx
        gy[c] = -gy[c] * dy  # rows run south, so north is -i


@numba.njit(parallel=True, cache=True, nogil=True)
def _plane_gradient(z, res_x, res_y, h, gx, gy):  # pragma: no cover - compiled
    dx, dy = window_scales(h, res_x, res_y)
    for r in numba.prange(gx.shape[0]):
        gradient_row(z, r, h, dx, dy, gx[r], gy[r])


def plane_gradient(z: np.ndarray, res_x: float, res_y: float, half: int,
                   out: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Plane-fit gradient of the interior of a block that carries a ``half``-cell halo.

    Parameters
    ----------
    z : ndarray, shape (rows + 2 half, cols + 2 half)
        Elevations, metres, NaN for nodata; north up (row 0 is the northernmost). Float32
        is used as it is (the sums are float64 either way, so the result is the same).
    res_x, res_y : float
        Cell size east and north, metres (positive).
    half : int
        Window half-width ``h`` in cells (see :func:`window_half_cells`).
    out : (ndarray, ndarray), optional
        Float64 C-contiguous arrays of shape (rows, cols) to write ``gx`` and ``gy`` into.

    Returns
    -------
    gx, gy : ndarray, shape (rows, cols)
        ``dz/dx`` (east) and ``dz/dy`` (north) of the fitted plane, metres per metre; NaN
        where the window holds a NaN.
    """
    z = np.ascontiguousarray(z, dtype=z.dtype if getattr(z, "dtype", None) == np.float32 else np.float64)
    if z.ndim != 2 or z.shape[0] <= 2 * half or z.shape[1] <= 2 * half:
        raise InputError(f"expected a 2-D block larger than its {half}-cell halo, got shape {z.shape}", source="z")
    shape = (z.shape[0] - 2 * half, z.shape[1] - 2 * half)
    gx, gy = (np.empty(shape), np.empty(shape)) if out is None else out
    if gx.shape != shape or gy.shape != shape or gx.dtype != np.float64 or gy.dtype != np.float64:
        raise InputError(f"expected float64 outputs of shape {shape}", source="out")
    _plane_gradient(z, float(res_x), float(res_y), int(half), gx, gy)
    return gx, gy


def gradient(
    z: Any, res_m: float | tuple[float, float], length_m: float = ROVER_LENGTH_M
) -> tuple[np.ndarray, np.ndarray]:
    """Rover-scale plane-fit gradient of a whole (small) DTM array, same shape as ``z``.

    Cells within ``h`` of the edge have no complete window and get NaN. For rasters
    larger than memory use :mod:`gisslip.riskmap`, which runs :func:`plane_gradient`
    block by block with the halo.

    Examples
    --------
    >>> yy, xx = np.mgrid[0:5, 0:5].astype(float)
    >>> gx, gy = gradient(0.1 * xx - 0.2 * yy, 1.0)      # rows run south: +0.2 north
    >>> round(float(gx[2, 2]), 6), round(float(gy[2, 2]), 6)
    (0.1, 0.2)
    """
    res = np.atleast_1d(np.asarray(res_m, dtype=np.float64))  # one resolution, or (east, north)
    rx, ry = float(res[0]), float(res[-1])
    h = window_half_cells(min(rx, ry), length_m)
    z = np.asarray(z, dtype=np.float64)
    padded = np.pad(z, h, mode="constant", constant_values=np.nan)
    return plane_gradient(padded, rx, ry, h)


def heading_of(dx: Any, dy: Any) -> np.ndarray:
    """Heading of a displacement (east ``dx``, north ``dy``), degrees clockwise from north in [0, 360)."""
    return np.degrees(np.arctan2(np.asarray(dx, float), np.asarray(dy, float))) % 360.0


def slope_along(gx: Any, gy: Any, heading_deg: Any, mode: SlopeMode = "pitch") -> np.ndarray:
    """Signed slope along a heading, degrees, uphill positive.

    Parameters
    ----------
    gx, gy : array_like
        Plane gradient east and north, m/m.
    heading_deg : array_like
        Heading, degrees clockwise from grid north; broadcast against ``gx``, so a
        trailing axis of headings gives one slope per heading.
    mode : {"pitch", "tilt"}
        ``"pitch"``: the rover's pitch on the plane, ``atan(g . d)``. ``"tilt"``: the
        tilt magnitude ``atan(|g|)`` signed by ``g . d`` (the paper's IMU slope).

    Examples
    --------
    >>> np.round(slope_along(0.0, 0.1, [0.0, 90.0, 180.0]), 4).tolist()
    [5.7106, 0.0, -5.7106]
    """
    gx, gy = np.asarray(gx, float), np.asarray(gy, float)
    th = np.radians(np.asarray(heading_deg, float))
    along = gx * np.sin(th) + gy * np.cos(th)
    if mode == "pitch":
        return np.degrees(np.arctan(along))
    if mode == "tilt":
        return np.sign(along) * np.degrees(np.arctan(np.hypot(gx, gy)))
    raise InputError(f"expected mode 'pitch' or 'tilt', got {mode!r}", source="mode")


def worst_heading(gx: Any, gy: Any) -> tuple[np.ndarray, np.ndarray]:
    """The steepest uphill heading and its slope.

    Returns
    -------
    heading_deg : ndarray
        Azimuth of the gradient, degrees clockwise from north in [0, 360) (0 on flat ground).
    slope_deg : ndarray
        ``atan(|g|)``, degrees (>= 0): the largest signed slope over all headings.
    """
    return heading_of(gx, gy), worst_slope(gx, gy)


def worst_slope(gx: Any, gy: Any) -> np.ndarray:
    """The slope straight uphill, ``atan(|g|)``, degrees (>= 0): the largest signed slope
    over all headings (:func:`worst_heading` without the heading)."""
    return np.degrees(np.arctan(np.hypot(np.asarray(gx, float), np.asarray(gy, float))))


def gradient_at(dtm: Any, x: float, y: float, length_m: float = ROVER_LENGTH_M) -> tuple[float, float]:
    """(dz/dx, dz/dy) of the rover-scale plane fit under one point of a DTM layer (its CRS):
    the risk map's own slope (:func:`plane_gradient`) at the cell under the point. NaN where
    the fit window does not fit inside the DTM."""
    import math

    from rasterio.windows import Window

    c, r = ~dtm.transform @ (x, y)
    c, r = int(math.floor(c)), int(math.floor(r))
    half = window_half_cells(min(dtm.res), length_m)
    h, w = dtm.shape
    if not (half <= c < w - half and half <= r < h - half):
        return math.nan, math.nan
    z = dtm.read(Window(c - half, r - half, 2 * half + 1, 2 * half + 1), band=1)
    gx, gy = plane_gradient(z, dtm.res[0], dtm.res[1], half)
    return float(gx[0, 0]), float(gy[0, 0])
