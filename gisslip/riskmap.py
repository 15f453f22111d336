"""Slip-risk maps: the fitted slip model applied to every cell of a DTM, block by block.

For each cell the map holds the mixture's expected slip, its standard deviation, the
probability that slip exceeds a limit, the most likely expert and a bit-mask of flags,
for one heading, a set of headings, or the worst heading (see :mod:`gisslip.slope` for the
rover-scale slope). Work runs on blocks of the DTM with the halo the slope window needs,
so peak memory depends on the block size, never on the raster's; the same block function
runs in this process or on a dask.distributed cluster and gives the same numbers.

Inputs
------
- DTM: any GDAL raster in a projected Mars CRS (metres). The output grid, CRS and
  geotransform are the DTM's.
- Thermal inertia: a raster (THEMIS, or a TI mosaic) *resampled to the DTM grid by
  bilinear interpolation* (GDAL's, through :func:`rasterio.warp.reproject`, per block,
  from a source window padded by 2 source pixels so that block edges see the same
  neighbours as a one-block run), or GTS footprint fits: each cell takes the TI of the
  nearest footprint of the same terrain class within ``footprint_max_distance_m``
  (distance to the footprint polygon, 0 inside it), else no TI.
- Terrain classes (optional): a class raster (nearest-neighbour onto the DTM grid). The
  slip model applies to sand (:data:`gisslip.layers.rasters.SAND`); other classes take a
  model from ``class_models`` (e.g. a slope-only fit) or get no prediction and the flag
  :data:`FLAG_CLASS_NOT_MODELLED`. Without a class raster every cell is taken as sand.

Bands (float32, nodata NaN)
---------------------------
==  =================  ======  ===========================================================
1   ``slip_mean``      %       expected slip (mixture mean clipped to [-100, 100])
2   ``slip_std``       %       standard deviation of the mixture
3   ``p_exceed``       1       P(slip > limit) under the Gaussian mixture
4   ``expert``         index   most likely expert (largest gate probability)
5   ``flags``          bits    sum of the flag bits below (never nodata)
6   ``slope``          deg     signed slope along the heading, uphill positive (``slope_bands=True``)
7   ``heading``        deg     heading the slope is taken along (worst: the uphill azimuth; ``slope_bands=True``)
==  =================  ======  ===========================================================

Flag bits
---------
====  ============================  ============================================================
1     ``FLAG_DTM_NODATA``           the slope window holds DTM nodata (on the raster)
2     ``FLAG_SLOPE_OUT_OF_RANGE``   slope outside the model's training slope range
4     ``FLAG_TI_OUT_OF_RANGE``      TI outside the model's training TI range
8     ``FLAG_CLASS_NOT_MODELLED``   terrain class without a model (or class nodata)
16    ``FLAG_TI_NODATA``            the model needs TI and the cell has none
32    ``FLAG_EDGE``                 the slope window runs off the raster (a border cell)
====  ============================  ============================================================

With ``out_of_domain="flag"`` (default) a cell outside the training ranges still gets the
model's value and its flag, so nothing is extrapolated silently; ``"nodata"`` blanks it.

Files
-----
Blocks are written to a tiled (512 x 512), band-interleaved, ZSTD-compressed GeoTIFF
beside the target, and each overview level (factors 2, 4, ... down to about 256 cells) is
decimated from the same blocks into its own tiled GeoTIFF by nearest neighbour (the cell
under each overview cell's centre: averaging expert indices or flag bits would mean
nothing). GDAL's COG driver then copies the block file, with those levels as its
overviews (through a VRT), to the target as a Cloud Optimized GeoTIFF (``cog=False``
keeps the tiled GeoTIFF instead). Writes are atomic and the intermediates are removed. The file is tagged ``GISSLIP_LAYER=slip_risk`` with band descriptions, units and
the run's settings in its metadata.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import threading
import time
import warnings
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Literal, Union

import numba
import numpy as np

from gisslip._atomic import atomic_path, clean_stale_temporaries, temporary_stem
from gisslip.crs import ensure_mars, same_crs
from gisslip.errors import CRSError, GisslipWarning, InputError
from gisslip.net import LOOPBACK
from gisslip.overwrite import input_file, refuse_overwrite
from gisslip.progress import bar
from gisslip.raster_io import unreadable_raster_errors
from gisslip.slope import (ROVER_LENGTH_M, SlopeMode, gradient_row, window_scales, plane_gradient,
                           window_half_cells)
from gisslip.windows import window_for_bounds

__all__ = [
    "render",
    "predict_at",
    "RiskMap",
    "ModelTable",
    "BANDS",
    "FLAGS",
    "FLAG_DTM_NODATA",
    "FLAG_SLOPE_OUT_OF_RANGE",
    "FLAG_TI_OUT_OF_RANGE",
    "FLAG_CLASS_NOT_MODELLED",
    "FLAG_TI_NODATA",
    "FLAG_EDGE",
    "DEFAULT_LIMIT_PCT",
    "risk_kernel",
    "describe_flags",
]

FLAG_DTM_NODATA = 1
FLAG_SLOPE_OUT_OF_RANGE = 2
FLAG_TI_OUT_OF_RANGE = 4
FLAG_CLASS_NOT_MODELLED = 8
FLAG_TI_NODATA = 16
FLAG_EDGE = 32
#: Distinct flag values (every combination of the bits).
N_FLAG_VALUES = 64
#: Flag name -> bit value.
FLAGS = {
    "dtm_nodata": FLAG_DTM_NODATA,
    "slope_out_of_range": FLAG_SLOPE_OUT_OF_RANGE,
    "ti_out_of_range": FLAG_TI_OUT_OF_RANGE,
    "class_not_modelled": FLAG_CLASS_NOT_MODELLED,
    "ti_nodata": FLAG_TI_NODATA,
    "edge": FLAG_EDGE,
}
_NO_PREDICTION = FLAG_DTM_NODATA | FLAG_CLASS_NOT_MODELLED | FLAG_TI_NODATA | FLAG_EDGE
_OUT_OF_DOMAIN = FLAG_SLOPE_OUT_OF_RANGE | FLAG_TI_OUT_OF_RANGE

#: (name, description, units) of each output band, in band order.
BANDS = (
    ("slip_mean", "Expected slip", "%"),
    ("slip_std", "Slip standard deviation", "%"),
    ("p_exceed", "P(slip > limit)", "1"),
    ("expert", "Most likely expert", "index"),
    ("flags", "Flags bit-mask (1 DTM nodata, 2 slope out of range, 4 TI out of range, "
              "8 class not modelled, 16 TI nodata, 32 edge of the raster)", "bitmask"),
)
N_BANDS = len(BANDS)
#: Bands 6 and 7, written with ``slope_bands=True``: the slope and heading each cell was
#: evaluated at (a diagnostic; the slope is also :func:`gisslip.slope.slope_along` of the DTM).
SLOPE_BANDS = (
    ("slope", "Signed slope along heading, uphill positive", "deg"),
    ("heading", "Heading, clockwise from grid north", "deg"),
)
#: Default slip limit of P(slip > limit), percent.
DEFAULT_LIMIT_PCT = 30.0
#: Output tile size, cells; blocks are whole multiples of it so that no tile is written twice.
TILE = 512
#: GDAL block cache while rendering, bytes: bounds the cache of dirty tiles and source blocks.
#: (rasterio hands GDAL_CACHEMAX to GDALSetCacheMax64, which takes bytes, not GDAL's "MB
#: below 100000" rule: ``GDAL_CACHEMAX=128`` would be a 128-byte cache.)
GDAL_CACHE_BYTES = 128 * 2**20

Heading = Union[float, Literal["worst"]]
Scheduler = Union[Literal["local"], str, Any, None]


def describe_flags(value: int) -> list[str]:
    """Names of the flags set in a flag value.

    Examples
    --------
    >>> describe_flags(FLAG_SLOPE_OUT_OF_RANGE | FLAG_TI_OUT_OF_RANGE)
    ['slope_out_of_range', 'ti_out_of_range']
    """
    return [name for name, bit in FLAGS.items() if int(value) & bit]


# --------------------------------------------------------------------------- models
@dataclasses.dataclass(frozen=True, eq=False)
class ModelTable:
    """One or more fitted closed forms packed into arrays for the compiled kernel.

    Model ``m`` has ``n_experts[m]`` experts with ``n_coef[m]`` coefficients each, padded
    to the largest. ``lut[c]`` is the model of terrain class ``c`` (0-255), -1 for none.
    ``ti_lo``/``ti_hi`` are -inf/inf for a slope-only model (TI is then neither needed nor
    checked).
    """

    coef: np.ndarray
    n_coef: np.ndarray
    n_experts: np.ndarray
    sigma: np.ndarray
    gate: np.ndarray
    ti_mean: np.ndarray
    ti_scale: np.ndarray
    slope_scale: np.ndarray
    slope_lo: np.ndarray
    slope_hi: np.ndarray
    ti_lo: np.ndarray
    ti_hi: np.ndarray
    clip_lo: np.ndarray
    clip_hi: np.ndarray
    lut: np.ndarray
    names: tuple[str, ...] = ()

    @classmethod
    def from_closed_forms(cls, forms: Sequence[Any], lut: np.ndarray | None = None,
                          names: Sequence[str] = ()) -> ModelTable:
        n = len(forms)
        kmax = max(f.n_experts for f in forms)
        jmax = max(f.degree + 1 for f in forms)
        coef = np.zeros((n, kmax, jmax))
        sigma = np.ones((n, kmax))
        gate = np.zeros((n, kmax, 2))
        for m, f in enumerate(forms):
            coef[m, :f.n_experts, :f.degree + 1] = f.coefficients
            sigma[m, :f.n_experts] = f.sigmas
            gate[m, :f.n_experts] = f.gate_weights
        ti_ranges = [f.ti_range if (f.ti_range is not None and f.n_experts > 1) else (-np.inf, np.inf) for f in forms]
        return cls(
            coef=coef,
            n_coef=np.array([f.degree + 1 for f in forms], np.int64),
            n_experts=np.array([f.n_experts for f in forms], np.int64),
            sigma=sigma, gate=gate,
            ti_mean=np.array([f.ti_mean for f in forms], float),
            ti_scale=np.array([f.ti_scale for f in forms], float),
            slope_scale=np.array([f.slope_scale_deg for f in forms], float),
            slope_lo=np.array([f.slope_range_deg[0] for f in forms], float),
            slope_hi=np.array([f.slope_range_deg[1] for f in forms], float),
            ti_lo=np.array([r[0] for r in ti_ranges], float),
            ti_hi=np.array([r[1] for r in ti_ranges], float),
            clip_lo=np.array([f.slip_bounds_pct[0] for f in forms], float),
            clip_hi=np.array([f.slip_bounds_pct[1] for f in forms], float),
            lut=np.zeros(256, np.int64) if lut is None else np.asarray(lut, np.int64),
            names=tuple(names),
        )

    @property
    def needs_ti(self) -> bool:
        """Whether any model uses TI (more than one expert)."""
        return bool((self.n_experts > 1).any())

    def arrays(self) -> tuple:
        """The kernel's parameter tuple."""
        return (self.coef, self.n_coef, self.n_experts, self.sigma, self.gate, self.ti_mean, self.ti_scale,
                self.slope_scale, self.slope_lo, self.slope_hi, self.ti_lo, self.ti_hi, self.clip_lo, self.clip_hi)


def _closed_form(model: Any, source: str):
    """A ClosedForm from a MixtureOfExperts, a ClosedForm, or a model JSON path."""
    from gisslip.slip import ClosedForm, MixtureOfExperts

    if isinstance(model, ClosedForm):
        return model
    if isinstance(model, MixtureOfExperts):
        return model.closed_form()
    if isinstance(model, (str, os.PathLike)):
        return MixtureOfExperts.load(model).closed_form()
    if hasattr(model, "closed_form"):
        return model.closed_form()
    raise InputError(f"expected a MixtureOfExperts, a ClosedForm or a model JSON path, got {type(model).__name__}",
                     source=source)


def _is_monotone(model: Any) -> bool:
    mono = getattr(model, "monotone", True)
    return bool(mono)


def model_table(model: Any, class_models: Mapping[int, Any] | None = None, *, classes: bool = False) -> ModelTable:
    """Pack the sand model and the per-class models into a :class:`ModelTable`.

    Parameters
    ----------
    model : MixtureOfExperts, ClosedForm or path
        The sand model (class :data:`~gisslip.layers.rasters.SAND`; every cell without a
        class raster).
    class_models : mapping of int to model or None, optional
        Models of other classes (None: explicitly not modelled).
    classes : bool
        Whether a class raster is in use (otherwise every cell takes ``model``).
    """
    from gisslip.layers.rasters import SAND

    forms, names = [_closed_form(model, "model")], ["sand"]
    lut = np.full(256, -1 if classes else 0, np.int64)
    if classes:
        lut[SAND] = 0
    for value, m in (class_models or {}).items():
        v = int(value)
        if not 0 <= v <= 255:
            raise InputError(f"expected class values 0-255, got {value!r}", source="class_models")
        if m is None:
            lut[v] = -1
            continue
        forms.append(_closed_form(m, f"class_models[{v}]"))
        names.append(f"class {v}")
        lut[v] = len(forms) - 1
    return ModelTable.from_closed_forms(forms, lut, names)


# --------------------------------------------------------------------------- kernel
_SQRT1_2 = 0.7071067811865476


@numba.njit(inline="always", nogil=True, error_model="numpy")
def _ndtr(a):  # pragma: no cover - compiled
    # the branch structure of scipy.special.ndtr (cephes), so tails keep their precision
    x = a * _SQRT1_2
    z = abs(x)
    if z < _SQRT1_2:
        return 0.5 + 0.5 * math.erf(x)
    y = 0.5 * math.erfc(z)
    return 1.0 - y if x > 0 else y


@numba.njit(inline="always", nogil=True, error_model="numpy")
def _horner(coef, m, k, nc, s):  # pragma: no cover - compiled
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
            # the paper's two experts in registers: the general loop below, unrolled, with
            # the same operations in the same order (so the same bits). Both exponentials
            # rather than a branch on the larger: exp(0) is exactly 1, and a branch the data
            # decides at random costs more than the call.
            mu0 = _horner(coef, mi, 0, nc, s)
            mu1 = _horner(coef, mi, 1, nc, s)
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
            out[2, r, c] = p0 * _ndtr((mu0 - limit) / s0) + p1 * _ndtr((mu1 - limit) / s1)
            out[3, r, c] = 1 if p1 > p0 else 0
            continue
        for k in range(K):
            mu_buf[k] = _horner(coef, mi, k, nc, s)
        expert = 0
        if K == 1:
            pi_buf[0] = 1.0
        else:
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
            for k in range(K):
                pi_buf[k] = pi_buf[k] / tot
                if pi_buf[k] > best:
                    best = pi_buf[k]
                    expert = k
        mean = pi_buf[0] * mu_buf[0]
        for k in range(1, K):
            mean = mean + pi_buf[k] * mu_buf[k]
        var = 0.0
        p = 0.0
        for k in range(K):
            sg = sigma[mi, k]
            d = mu_buf[k] - mean
            var += pi_buf[k] * (sg * sg + d * d)
            p = p + pi_buf[k] * _ndtr((mu_buf[k] - limit) / sg)
        out[0, r, c] = min(max(mean, clo[mi]), chi[mi])
        out[1, r, c] = math.sqrt(var)
        out[2, r, c] = p
        out[3, r, c] = expert


@numba.njit(parallel=True, cache=True, nogil=True, error_model="numpy")
def _risk_from_slope(slope, ti, cls, has_ti, has_cls, lut, P, limit, strict, out):  # pragma: no cover
    rows = slope.shape[0]
    kmax = P[0].shape[1]
    for r in numba.prange(rows):
        mu_buf = np.empty(kmax)
        pi_buf = np.empty(kmax)
        # without TI or classes the (1, 1) placeholders stand in for every row
        _risk_row(slope[r], ti[r % ti.shape[0]], cls[r % cls.shape[0]], has_ti, has_cls, lut, P, limit, strict, out,
                  r, mu_buf, pi_buf)


@numba.njit(inline="always", nogil=True)
def _slope_row(gx, gy, sin_h, cos_h, worst, tilt, x):  # pragma: no cover - compiled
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
def _risk_from_dtm(z, h, res_x, res_y, heading_deg, worst, tilt, ti, cls, has_ti, has_cls, lut, P, limit, strict,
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
            _slope_row(gx, gy, sin_h, cos_h, worst[k], tilt, x)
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
def _count_flags(flags, counts):  # pragma: no cover - compiled
    """Add the cells of each flag value (0-63) of a flags band to ``counts``."""
    for r in range(flags.shape[0]):
        for c in range(flags.shape[1]):
            counts[int(flags[r, c])] += 1


def _dummy_2d(dtype) -> np.ndarray:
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
    tia = np.ascontiguousarray(ti, dtype=np.float64) if has_ti else _dummy_2d(np.float64)
    has_cls = classes is not None
    cla = np.ascontiguousarray(classes, dtype=np.int32) if has_cls else _dummy_2d(np.int32)
    if table.needs_ti and not has_ti:
        tia, has_ti = np.full(slope_deg.shape, np.nan), True
    _risk_from_slope(slope_deg, tia, cla, has_ti, has_cls, table.lut, table.arrays(), float(limit_pct), bool(strict), out)
    return out


# --------------------------------------------------------------------------- inputs
def _path_of(layer: Any, source: str) -> Path:
    if layer is None:
        raise InputError("expected a raster path or layer", source=source)
    path = Path(getattr(layer, "path", layer))
    if not path.exists():
        raise InputError("file not found", source=path, field=source)
    return path


@dataclasses.dataclass(frozen=True)
class _Grid:
    """The DTM grid every output cell lives on."""

    path: str
    band: int
    width: int
    height: int
    transform: Any
    crs_wkt: str

    @property
    def res(self) -> tuple[float, float]:
        return (abs(self.transform.a), abs(self.transform.e))


@dataclasses.dataclass(frozen=True)
class _RasterSource:
    """A raster resampled onto the DTM grid (TI bilinear, classes nearest)."""

    path: str
    band: int
    resampling: str
    same_grid: bool
    same_crs: bool = False


@dataclasses.dataclass(frozen=True)
class _FootprintSource:
    """GTS footprint fits: polygons (WKB), TI and terrain class per footprint."""

    wkb: tuple[bytes, ...]
    ti: np.ndarray
    terrain_class: np.ndarray | None
    max_distance_m: float
    token: str


def _open_grid(dtm: Any) -> _Grid:
    import rasterio

    path = _path_of(dtm, "dtm")
    try:
        with rasterio.open(path) as ds:
            crs = ensure_mars(ds.crs.to_wkt() if ds.crs else None, source=path)
            if not crs.is_projected:
                raise CRSError("expected a projected Mars CRS in metres for a DTM, got a geographic one", source=path,
                               field="crs")
            if ds.transform.b != 0 or ds.transform.d != 0 or ds.transform.e >= 0:
                raise InputError("expected a north-up DTM (no rotation); warp it first", source=path,
                                 field="geotransform")
            if np.dtype(ds.dtypes[0]).kind != "f":
                raise InputError(f"expected float elevations, found {ds.dtypes[0]}", source=path, field="band 1")
            return _Grid(str(path), 1, ds.width, ds.height, ds.transform, crs.to_wkt())
    except unreadable_raster_errors() as exc:
        raise InputError(f"cannot read as a raster ({exc})", source=path) from None


def _raster_source(layer: Any, grid: _Grid, resampling: str, source: str) -> _RasterSource:
    import rasterio

    path = _path_of(layer, source)
    try:
        with rasterio.open(path) as ds:
            crs = ensure_mars(ds.crs.to_wkt() if ds.crs else None, source=path)
            same = (ds.width == grid.width and ds.height == grid.height
                    and ds.transform.almost_equals(grid.transform) and same_crs(crs, grid.crs_wkt))
            same_crs_ = same_crs(crs, grid.crs_wkt)
    except unreadable_raster_errors() as exc:
        raise InputError(f"cannot read as a raster ({exc})", source=path) from None
    return _RasterSource(str(path), 1, resampling, bool(same), bool(same_crs_))


def _footprint_source(frame: Any, grid: _Grid, max_distance_m: float) -> _FootprintSource:
    import hashlib

    import shapely

    data = getattr(frame, "data", frame)
    for column in ("ti",):
        if column not in data.columns:
            from gisslip.errors import SchemaError

            raise SchemaError("GTS footprints need a fitted 'ti' column", source="footprints", field=column)
    crs = ensure_mars(getattr(data, "crs", None), source="footprints")
    if not same_crs(crs, grid.crs_wkt):
        data = data.to_crs(grid.crs_wkt)
    ti = np.asarray(data["ti"], float)
    keep = np.isfinite(ti) & ~shapely.is_missing(data.geometry.values) & ~shapely.is_empty(data.geometry.values)
    data, ti = data[keep], ti[keep]
    cls = np.asarray(data["terrain_class"], float) if "terrain_class" in data.columns else None
    wkb = tuple(shapely.to_wkb(data.geometry.values))
    digest = hashlib.sha1(b"".join(wkb) + ti.tobytes() + (b"" if cls is None else cls.tobytes())).hexdigest()
    if not (np.isfinite(max_distance_m) and max_distance_m >= 0):
        raise InputError(f"expected a distance >= 0 m, got {max_distance_m!r}", source="footprint_max_distance_m")
    return _FootprintSource(wkb, ti, cls, float(max_distance_m), digest)


@dataclasses.dataclass(frozen=True)
class _Job:
    """Everything one block needs; picklable, so dask workers get the same inputs."""

    grid: _Grid
    half: int
    ti: _RasterSource | _FootprintSource | None
    classes: _RasterSource | None
    table: ModelTable
    headings: tuple
    slope_mode: str
    limit_pct: float
    strict: bool
    slope_bands: bool = False
    kernel_threads: int | None = None

    @property
    def bands(self) -> tuple:
        """(name, description, units) of each output band."""
        return BANDS + SLOPE_BANDS if self.slope_bands else BANDS


_SCRATCH = threading.local()


def _scratch(name: str, shape: tuple[int, ...], dtype: Any = np.float64) -> np.ndarray:
    """A work array of this thread, reused from block to block (contents undefined).

    Fresh multi-megabyte arrays for every block cost page faults, which two threads of one
    process take in turn: the block inputs ran no faster on 2 threads than on 1. One array
    per name and thread, replaced when the shape changes, keeps memory bounded.
    """
    arrays = getattr(_SCRATCH, "arrays", None)
    if arrays is None:
        arrays = _SCRATCH.arrays = {}
    a = arrays.get(name)
    if a is None or a.shape != shape or a.dtype != np.dtype(dtype):
        a = arrays[name] = np.empty(shape, dtype)
    return a


_FREE_BLOCKS: list[np.ndarray] = []
_FREE_BLOCKS_LOCK = threading.Lock()
#: Written block buffers kept for the next blocks of this process (bounded memory).
MAX_FREE_BLOCKS = 2


def _block_buffer(shape: tuple[int, ...]) -> np.ndarray:
    """An output buffer for one block: a written one recycled (see :func:`_recycle_block`) or new.

    A block's bands are ~20 MB per million cells; allocating them afresh for every block
    costs page faults that threads of one process (the single-process writer and kernel,
    dask's worker threads) take in turn.
    """
    with _FREE_BLOCKS_LOCK:
        for i, a in enumerate(_FREE_BLOCKS):
            if a.shape == shape:
                return _FREE_BLOCKS.pop(i)
    return np.empty(shape, np.float32)


def _recycle_block(block: np.ndarray) -> None:
    """Offer a block buffer, once written and referenced by nothing else, to the next
    :func:`_block_buffer` of this process (only arrays that own writable memory qualify)."""
    if block.base is not None or not block.flags.writeable or not block.flags.c_contiguous:
        return
    with _FREE_BLOCKS_LOCK:
        _FREE_BLOCKS.append(block)
        del _FREE_BLOCKS[:-MAX_FREE_BLOCKS]  # the oldest go: an odd edge-block shape does not stay


def _release_buffers() -> None:
    """Free the recycled block buffers and this thread's work arrays (at the end of a render)."""
    with _FREE_BLOCKS_LOCK:
        _FREE_BLOCKS.clear()
    _SCRATCH.arrays = {}


def _read_padded(ds, band: int, col: int, row: int, width: int, height: int, pad: int,
                 scratch: str | None = None, dtype: Any = np.float64) -> np.ndarray:
    """Window (col, row, width, height) grown by ``pad`` cells, NaN beyond the raster and for nodata.

    With ``scratch``, the result is this thread's work array of that name (see :func:`_scratch`).
    ``dtype``: float64, or float32 for a float32 band read as it is.
    """
    from rasterio.windows import Window

    from rasterio.enums import MaskFlags

    shape = (height + 2 * pad, width + 2 * pad)
    out = np.empty(shape, dtype) if scratch is None else _scratch(scratch, shape, dtype)
    c0, r0 = max(col - pad, 0), max(row - pad, 0)
    c1, r1 = min(col + width + pad, ds.width), min(row + height + pad, ds.height)
    if (c1 - c0, r1 - r0) != (shape[1], shape[0]):
        out.fill(np.nan)  # part of the window is off the raster
    if c1 > c0 and r1 > r0:
        win = Window(c0, r0, c1 - c0, r1 - r0)
        dest = out[r0 - (row - pad):r1 - (row - pad), c0 - (col - pad):c1 - (col - pad)]
        flags = ds.mask_flag_enums[band - 1]
        if MaskFlags.per_dataset in flags or MaskFlags.alpha in flags:
            # an explicit mask band: let GDAL apply it
            dest[...] = np.ma.filled(ds.read(band, window=win, masked=True).astype(dtype), np.nan)
        else:
            # the common case, a nodata value: cheaper than a masked read
            if dest.shape == out.shape and out.dtype == ds.dtypes[band - 1]:
                data = ds.read(band, window=win, out=out)  # straight into the result
            else:
                data = ds.read(band, window=win, out=None if scratch is None else
                               _scratch(scratch + ".raw", (r1 - r0, c1 - c0), ds.dtypes[band - 1]))
                dest[...] = data
            nodata = ds.nodatavals[band - 1]
            if nodata is not None and not np.isnan(nodata):
                # compare in the band's type: a float32 -3.4e38 is not the double -3.4e38
                dest[data == np.asarray(nodata).astype(data.dtype)] = np.nan
    return out


@numba.njit(parallel=True, cache=True, nogil=True)
def _bilinear(src, u0, du, v0, dv, out):  # pragma: no cover - compiled
    """GDAL's bilinear rule on axis-aligned grids: destination cell centres at source pixel
    coordinates ``u = u0 + j du``, ``v = v0 + i dv`` (pixel-corner origin); the four
    nearest source centres weigh by distance, NaN or off-raster neighbours drop out and the
    weights renormalise; centres off the source raster or inside a nodata pixel get NaN."""
    h, w = src.shape
    rows, cols = out.shape
    for i in numba.prange(rows):
        v = v0 + i * dv
        if v < 0.0 or v > h:
            for j in range(cols):
                out[i, j] = np.nan
            continue
        vv = v - 0.5
        r0 = int(math.floor(vv))
        fy = vv - r0
        for j in range(cols):
            u = u0 + j * du
            if u < 0.0 or u > w:
                out[i, j] = np.nan
                continue
            # as GDAL: a centre inside a nodata source pixel is nodata
            rc = min(int(v), h - 1)
            cc = min(int(u), w - 1)
            if math.isnan(src[rc, cc]):
                out[i, j] = np.nan
                continue
            uu = u - 0.5
            c0 = int(math.floor(uu))
            fx = uu - c0
            acc = 0.0
            wsum = 0.0
            for di in range(2):
                r = r0 + di
                if r < 0 or r >= h:
                    continue
                wy = fy if di else 1.0 - fy
                for dj in range(2):
                    c = c0 + dj
                    if c < 0 or c >= w:
                        continue
                    val = src[r, c]
                    if math.isnan(val):
                        continue
                    wgt = wy * (fx if dj else 1.0 - fx)
                    acc += wgt * val
                    wsum += wgt
            out[i, j] = acc / wsum if wsum > 0.0 else np.nan


_READERS = threading.local()


def _reader(path: str):
    """An open dataset for reading ``path``, kept per thread across blocks (an open costs ~6 ms,
    a few per block). Keyed by the file's size and modification time, so a file rewritten
    between renders is opened afresh; :func:`_close_readers` ends a render's datasets."""
    import rasterio

    st = os.stat(path)
    key = (path, st.st_size, st.st_mtime_ns)
    cache = getattr(_READERS, "datasets", None)
    if cache is None or getattr(_READERS, "pid", None) != os.getpid():
        # a forked child must not read through its parent's handles: they share the file
        # offset, and two processes seeking one descriptor read each other's tiles
        cache = _READERS.datasets = {}
        _READERS.pid = os.getpid()
    ds = cache.get(key)
    if ds is None or ds.closed:
        for old in [k for k in cache if k[0] == path]:
            cache.pop(old).close()
        ds = cache[key] = rasterio.open(path)
    return ds


def _close_readers() -> None:
    """Close the datasets this thread kept open for reading."""
    if getattr(_READERS, "pid", None) == os.getpid():  # a forked child's are its parent's to close
        for ds in getattr(_READERS, "datasets", {}).values():
            ds.close()
    _READERS.datasets = {}
    _READERS.pid = os.getpid()


def _resample(src: _RasterSource, grid: _Grid, col: int, row: int, width: int, height: int,
              scratch: str | None = None) -> np.ndarray:
    """Values of ``src`` on a window of the DTM grid (float64, NaN for none); with ``scratch``,
    into this thread's work array of that name (see :func:`_scratch`).

    A bilinear TI raster in the DTM's CRS, north up, takes :func:`_bilinear` (the same rule
    as GDAL's, tested against it, several times faster); anything else goes through
    :func:`rasterio.warp.reproject`.
    """
    from rasterio.enums import Resampling
    from rasterio.warp import reproject, transform_bounds
    from rasterio.windows import Window
    from rasterio.windows import transform as window_transform

    ds = _reader(src.path)  # stays open for the next block
    if src.same_grid:
        return _read_padded(ds, src.band, col, row, width, height, 0, scratch=scratch)
    dst_transform = window_transform(Window(col, row, width, height), grid.transform)
    x0, y1 = dst_transform @ (0, 0)
    x1, y0 = dst_transform @ (width, height)
    bounds = transform_bounds(grid.crs_wkt, ds.crs, x0, y0, x1, y1, densify_pts=21)
    # 2 source pixels of halo: bilinear needs the neighbours of the edge cells' centres
    win = window_for_bounds(ds.transform, ds.width, ds.height, bounds, pad=2)
    # every cell is written below (the kernel and reproject's init_dest_nodata fill all)
    out = np.empty((height, width)) if scratch is None else _scratch(scratch, (height, width))
    if win is None:
        out.fill(np.nan)
        return out
    data = np.ma.filled(ds.read(src.band, window=win, masked=True).astype(np.float64), np.nan)
    st = ds.window_transform(win)
    if src.resampling == "bilinear" and src.same_crs and st.b == 0 and st.d == 0:
        # destination centre (col + 0.5, row + 0.5) in source pixel coordinates
        u0 = (dst_transform.c + 0.5 * dst_transform.a - st.c) / st.a
        v0 = (dst_transform.f + 0.5 * dst_transform.e - st.f) / st.e
        _bilinear(np.ascontiguousarray(data), u0, dst_transform.a / st.a, v0, dst_transform.e / st.e, out)
        # the window has 2 pixels of halo or ends at the raster's edge, so "off the window"
        # in the kernel is "off the raster" (nodata), as in GDAL
        return out
    reproject(data, out, src_transform=ds.window_transform(win), src_crs=ds.crs, src_nodata=np.nan,
              dst_transform=dst_transform, dst_crs=grid.crs_wkt, dst_nodata=np.nan,
              resampling=Resampling[src.resampling], init_dest_nodata=True)
    return out


_TREES: dict[str, Any] = {}


def _footprint_trees(src: _FootprintSource) -> dict:
    """STRtrees of the footprints per terrain class (None: all), cached per process."""
    import shapely

    trees = _TREES.get(src.token)
    if trees is None:
        geoms = shapely.from_wkb(np.array(src.wkb, dtype=object))
        trees = {}
        groups = [None] if src.terrain_class is None else np.unique(src.terrain_class[np.isfinite(src.terrain_class)])
        for value in groups:
            idx = np.arange(len(geoms)) if value is None else np.flatnonzero(src.terrain_class == value)
            trees[value] = (shapely.STRtree(geoms[idx]), idx)
        _TREES.clear()  # one source at a time: a worker keeps a bounded cache
        _TREES[src.token] = trees
    return trees


def _footprint_ti(src: _FootprintSource, grid: _Grid, cls: np.ndarray | None, col: int, row: int,
                  width: int, height: int) -> np.ndarray:
    """TI of the nearest same-class footprint within the distance, per cell (NaN: none)."""
    import shapely

    out = np.full((height, width), np.nan)
    if not src.wkb:
        return out
    t = grid.transform
    xs = t.c + (col + np.arange(width) + 0.5) * t.a
    ys = t.f + (row + np.arange(height) + 0.5) * t.e
    for value, (tree, idx) in _footprint_trees(src).items():
        # only cells near the footprints of this class can match: test the block first
        bx0, by0, bx1, by1 = shapely.total_bounds(tree.geometries)
        d = src.max_distance_m
        if xs.max() < bx0 - d or xs.min() > bx1 + d or ys.max() < by0 - d or ys.min() > by1 + d:
            continue
        cand = np.ones((height, width), bool) if (value is None or cls is None) else (cls == int(value))
        cand &= ((xs >= bx0 - d) & (xs <= bx1 + d))[None, :] & ((ys >= by0 - d) & (ys <= by1 + d))[:, None]
        rr, cc = np.nonzero(cand)
        if rr.size == 0:
            continue
        pts = shapely.points(xs[cc], ys[rr])
        hit, tree_i = tree.query_nearest(pts, max_distance=d, all_matches=False)
        out[rr[hit], cc[hit]] = src.ti[idx[tree_i]]
    return out


def _block_inputs(job: _Job, col: int, row: int, width: int, height: int):
    """DTM window with the slope window's halo, TI and class of a block.

    Returns
    -------
    z : ndarray, shape (height + 2 half, width + 2 half)
        Elevations (float32 for a float32 DTM, else float64), NaN for none.
    ti : ndarray of float64 or None
    cls : ndarray of int32 (-1: none) or None
    """
    import rasterio

    g = job.grid
    with rasterio.Env(GDAL_CACHEMAX=GDAL_CACHE_BYTES):
        ds = _reader(g.path)
        # a float32 DTM stays float32 (half the memory; the slope sums are float64 anyway)
        z = _read_padded(ds, g.band, col, row, width, height, job.half, scratch="dtm",
                         dtype=np.float32 if ds.dtypes[g.band - 1] == "float32" else np.float64)
        cls = None
        if job.classes is not None:
            raw = _resample(job.classes, g, col, row, width, height)
            cls = np.where(np.isfinite(raw), raw, -1).astype(np.int32)
        ti = None
        if isinstance(job.ti, _RasterSource):
            ti = _resample(job.ti, g, col, row, width, height, scratch="ti")
        elif isinstance(job.ti, _FootprintSource):
            ti = _footprint_ti(job.ti, g, cls, col, row, width, height)
    return z, ti, cls


def compute_block(job: _Job, window: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """All bands of one block for every heading of the job.

    Parameters
    ----------
    job : _Job
        The run's inputs (picklable).
    window : (col_off, row_off, width, height)
        Block of the DTM grid, cells.

    Returns
    -------
    bands : ndarray, float32, shape (n_headings, len(job.bands), height, width)
    flag_counts : ndarray, int64, shape (n_headings, N_FLAG_VALUES)
        Cells per flag value (counted here, so on a dask worker, not on the writing client).
    """
    if job.kernel_threads:
        before = numba.get_num_threads()
        numba.set_num_threads(min(job.kernel_threads, numba.config.NUMBA_NUM_THREADS))
        try:
            return compute_block(dataclasses.replace(job, kernel_threads=None), window)
        finally:
            numba.set_num_threads(before)
    col, row, width, height = window
    z, ti, cls = _block_inputs(job, col, row, width, height)
    out = _block_buffer((len(job.headings), len(job.bands), height, width))
    has_ti = ti is not None
    if job.table.needs_ti and not has_ti:
        ti, has_ti = np.full((height, width), np.nan), True
    tia = ti if has_ti else _dummy_2d(np.float64)
    cla = cls if cls is not None else _dummy_2d(np.int32)
    worst = np.array([h == "worst" for h in job.headings])
    heading_deg = np.array([0.0 if h == "worst" else float(h) for h in job.headings])
    _risk_from_dtm(z, job.half, *job.grid.res, heading_deg, worst, job.slope_mode == "tilt", tia, cla, has_ti,
                   cls is not None, job.table.lut, job.table.arrays(), job.limit_pct, job.strict, out)
    _flag_edges(out, z, job.half, window, (job.grid.height, job.grid.width))
    counts = np.zeros((len(job.headings), N_FLAG_VALUES), np.int64)
    for k in range(len(job.headings)):
        _count_flags(out[k, 4], counts[k])
    return out, counts


def _flag_edges(out: np.ndarray, z: np.ndarray, h: int, window: tuple[int, int, int, int],
                shape: tuple[int, int]) -> None:
    """Border cells, whose slope window runs off the raster, get :data:`FLAG_EDGE` instead of
    :data:`FLAG_DTM_NODATA`, which they keep only where the window's part on the raster
    holds DTM nodata. (The kernel sees NaN either way: the halo off the raster is NaN.)"""
    col, row, width, height = window
    rows, cols = np.arange(row, row + height), np.arange(col, col + width)
    edge_r, edge_c = (rows < h) | (rows >= shape[0] - h), (cols < h) | (cols >= shape[1] - h)
    if not (edge_r.any() or edge_c.any()):
        return
    edge = edge_r[:, None] | edge_c[None, :]
    gr, gc = np.arange(row - h, row + height + h), np.arange(col - h, col + width + h)
    on_raster = ((gr >= 0) & (gr < shape[0]))[:, None] & ((gc >= 0) & (gc < shape[1]))[None, :]
    # nodata cells on the raster in each (2h+1)^2 window: a box sum over the padded block
    s = np.zeros((z.shape[0] + 1, z.shape[1] + 1), np.int64)
    s[1:, 1:] = np.cumsum(np.cumsum(np.isnan(z) & on_raster, axis=0), axis=1)
    n = 2 * h + 1
    nodata = (s[n:, n:] - s[:-n, n:] - s[n:, :-n] + s[:-n, :-n])[:height, :width] > 0
    for k in range(out.shape[0]):
        flags = out[k, 4]
        hit = edge & ((flags.astype(np.int64) & FLAG_DTM_NODATA) > 0)
        flags[hit] = np.where(nodata[hit], FLAG_DTM_NODATA | FLAG_EDGE, FLAG_EDGE)


def _windows(grid: _Grid, block: int) -> list[tuple[int, int, int, int]]:
    return [(c, r, min(block, grid.width - c), min(block, grid.height - r))
            for r in range(0, grid.height, block) for c in range(0, grid.width, block)]


# --------------------------------------------------------------------------- output
_COMPRESS = {"zstd": {"compress": "zstd", "zstd_level": 1}, "deflate": {"compress": "deflate", "zlevel": 1},
             "lzw": {"compress": "lzw"}}


def _output_paths(output: Path, headings: Sequence[Any]) -> list[Path]:
    if len(headings) == 1:
        return [output]
    names = []
    for h in headings:
        tag = "worst" if h == "worst" else f"h{float(h):05.1f}".replace(".", "p").replace("p0", "")
        names.append(output.with_name(f"{output.stem}_{tag}{output.suffix}"))
    if len(set(names)) != len(names):  # file names carry headings to 0.1 deg
        raise InputError(f"headings {list(headings)} name the same file; give headings at least 0.1 deg apart",
                         source="heading")
    return names


class _Writer:
    """Tiled, compressed GeoTIFFs (one per heading) written block by block, then COGs.

    Use :meth:`open`, :meth:`write` per block, then :meth:`finish` (or :meth:`abort`):
    nothing appears at a target path until its file is complete. For a COG the overview
    levels are decimated from each block as it is written (nearest: the cell under each
    overview cell's centre), into one GeoTIFF per level, so the COG step only copies.
    """

    def __init__(self, targets: Sequence[Path], grid: _Grid, tags: Sequence[Mapping[str, str]], *,
                 bands: Sequence[tuple[str, str, str]], compress: str, cog: bool):
        self.targets = [Path(t) for t in targets]
        self.grid, self.tags, self.bands, self.compress, self.cog = grid, tags, tuple(bands), compress, cog
        self.stack = contextlib.ExitStack()
        self.flag_counts = np.zeros((len(targets), N_FLAG_VALUES), np.int64)
        self.datasets: list = []
        self.overviews: list[list] = []  # per target: datasets of each overview level
        self.tmp: list[Path] = []
        self.factors = _overview_factors(grid.width, grid.height) if cog else []

    def _create(self, path: Path, width: int, height: int, transform, tags: Mapping[str, str]):
        import rasterio

        opts: dict[str, Any] = dict(_COMPRESS[self.compress], interleave="band", bigtiff="if_safer")
        if width >= TILE and height >= TILE:
            opts.update(tiled=True, blockxsize=TILE, blockysize=TILE)
        ds = rasterio.open(path, "w", driver="GTiff", width=width, height=height, count=len(self.bands),
                           dtype="float32", crs=self.grid.crs_wkt, transform=transform, nodata=np.nan, **opts)
        for i, (name, desc, unit) in enumerate(self.bands):
            ds.set_band_description(i + 1, desc)
            ds.set_band_unit(i + 1, unit)
            ds.update_tags(i + 1, NAME=name)
        ds.update_tags(**tags)
        return ds

    def open(self) -> _Writer:
        import rasterio
        from affine import Affine

        g = self.grid
        try:
            self.stack.enter_context(rasterio.Env(GDAL_CACHEMAX=GDAL_CACHE_BYTES))
            for target, tags in zip(self.targets, self.tags):
                if self.cog:
                    # intermediates beside the target, named so that a later run removes what a
                    # kill leaves (gisslip._atomic); the COG copy onto the target is atomic
                    target.parent.mkdir(parents=True, exist_ok=True)
                    clean_stale_temporaries(target)
                    base = temporary_stem(target).name
                    tmp = target.with_name(base + ".blocks.tif")
                    self.stack.callback(tmp.unlink, missing_ok=True)
                else:
                    tmp = self.stack.enter_context(atomic_path(target))
                self.tmp.append(tmp)
                self.datasets.append(self._create(tmp, g.width, g.height, g.transform, tags))
                levels = []
                for f in self.factors:
                    path = target.with_name(base + f".ov{f}.tif")
                    self.stack.callback(path.unlink, missing_ok=True)
                    levels.append(self._create(path, -(-g.width // f), -(-g.height // f),
                                               g.transform @ Affine.scale(f), tags))
                self.overviews.append(levels)
        except BaseException as exc:
            self.abort(exc)
            raise
        return self

    def write(self, window: tuple[int, int, int, int], result: tuple[np.ndarray, np.ndarray]) -> None:
        from rasterio.windows import Window

        block, counts = result
        col, row, width, height = window
        for k, ds in enumerate(self.datasets):
            ds.write(block[k], window=Window(col, row, width, height))
            for f, ov in zip(self.factors, self.overviews[k]):
                ov.write(_decimate(block[k], f), window=Window(col // f, row // f, -(-width // f), -(-height // f)))
        self.flag_counts += counts

    def close_blocks(self) -> None:
        for ds in self.datasets + [o for levels in self.overviews for o in levels]:
            ds.close()
        self.datasets, self.overviews = [], []

    def finish(self) -> None:
        """Close the block files and copy each, with its overview files, to a COG (atomically)."""
        import xml.etree.ElementTree as ET

        import rasterio
        from rasterio.shutil import copy as rio_copy

        self.close_blocks()
        try:
            if self.cog:
                level = {} if self.compress == "lzw" else {"level": 1}
                for tmp, target in zip(self.tmp, self.targets):
                    vrt = tmp.with_name(tmp.name[:-len(".blocks.tif")] + ".vrt")
                    self.stack.callback(vrt.unlink, missing_ok=True)
                    with rasterio.Env(GDAL_CACHEMAX=GDAL_CACHE_BYTES):
                        # a VRT of the block file that lists the overview files as its overviews
                        rio_copy(tmp, vrt, driver="VRT")
                        tree = ET.parse(vrt)
                        for band in tree.getroot().iter("VRTRasterBand"):
                            for f in self.factors:
                                ov = ET.SubElement(band, "Overview")
                                src = ET.SubElement(ov, "SourceFilename", relativeToVRT="0")
                                src.text = str(tmp.with_name(tmp.name[:-len(".blocks.tif")] + f".ov{f}.tif"))
                                ET.SubElement(ov, "SourceBand").text = band.get("band")
                        tree.write(vrt)
                        with atomic_path(target) as cog_tmp:
                            rio_copy(vrt, cog_tmp, driver="COG", compress=self.compress.upper(), blocksize=TILE,
                                     overviews="FORCE_USE_EXISTING" if self.factors else "NONE",
                                     num_threads="ALL_CPUS", bigtiff="IF_SAFER", **level)
        except BaseException as exc:
            self.abort(exc)
            raise
        self.stack.close()

    def abort(self, exc: BaseException) -> None:
        for ds in self.datasets + [o for levels in self.overviews for o in levels]:
            with contextlib.suppress(Exception):
                ds.close()
        self.datasets, self.overviews = [], []
        self.stack.__exit__(type(exc), exc, exc.__traceback__)


def _decimate(bands: np.ndarray, f: int) -> np.ndarray:
    """Overview of a block by ``f``: the cell under each overview cell's centre (nearest).

    Blocks start on multiples of every factor; in the last, partial one a centre beyond the
    block takes its last row or column.
    """
    _, height, width = bands.shape
    ri = np.minimum(np.arange(-(-height // f)) * f + f // 2, height - 1)
    ci = np.minimum(np.arange(-(-width // f)) * f + f // 2, width - 1)
    if ri[-1] == (len(ri) - 1) * f + f // 2 and ci[-1] == (len(ci) - 1) * f + f // 2:
        return np.ascontiguousarray(bands[:, f // 2::f, f // 2::f])  # one strided copy
    return bands[:, ri[:, None], ci[None, :]]


def _overview_factors(width: int, height: int) -> list[int]:
    factors, f = [], 2
    while max(width, height) / f >= TILE / 2 and min(width, height) / f >= 1:
        factors.append(f)
        f *= 2
    return factors


# --------------------------------------------------------------------------- render
@dataclasses.dataclass(frozen=True)
class RiskMap:
    """What :func:`render` wrote.

    Attributes
    ----------
    paths : dict
        Heading (degrees, or ``"worst"``) -> output file.
    n_cells : int
        Cells of the DTM grid.
    seconds : dict
        Wall time of the block pass (read, slope, TI, kernel, tiled compressed write) and
        of the COG conversion (overviews and copy), seconds.
    flag_counts : dict
        Heading -> {flag name: cells with that flag set, "predicted": cells with a value}.
    settings : dict
        The run's settings (also in each file's metadata).
    """

    paths: dict
    n_cells: int
    seconds: dict
    flag_counts: dict
    settings: dict

    def summary(self) -> dict:
        """A JSON-ready summary (paths as strings)."""
        return {"paths": {str(k): str(v) for k, v in self.paths.items()}, "n_cells": self.n_cells,
                "seconds": self.seconds, "flag_counts": {str(k): v for k, v in self.flag_counts.items()},
                "settings": self.settings}


def _headings(heading: Any) -> tuple:
    items = [heading] if isinstance(heading, (str, int, float)) else list(heading)
    if not items:
        raise InputError("expected at least one heading", source="heading")
    out = []
    for h in items:
        if isinstance(h, str) and h.strip().lower() == "worst":
            out.append("worst")
            continue
        try:
            value = float(h)
        except (TypeError, ValueError):
            raise InputError(f"expected a heading in degrees or 'worst', got {h!r}", source="heading") from None
        if not np.isfinite(value):
            raise InputError(f"expected a finite heading in degrees, got {h!r}", source="heading")
        out.append(value % 360.0)
    if len(set(out)) != len(out):
        raise InputError(f"headings repeat: {items!r}", source="heading")
    return tuple(out)


def _prepare(model, dtm, ti, *, classes, class_models, heading, limit_pct, footprint_max_distance_m, ti_resampling,
             slope_mode, out_of_domain, rover_length_m) -> _Job:
    if not (np.isfinite(limit_pct) and 0 < limit_pct <= 100):
        raise InputError(f"expected a slip limit in percent in (0, 100], got {limit_pct!r}", source="limit_pct")
    if slope_mode not in ("pitch", "tilt"):
        raise InputError(f"expected 'pitch' or 'tilt', got {slope_mode!r}", source="slope_mode")
    if out_of_domain not in ("flag", "nodata"):
        raise InputError(f"expected 'flag' or 'nodata', got {out_of_domain!r}", source="out_of_domain")
    if ti_resampling not in ("bilinear", "nearest", "cubic"):
        raise InputError(f"expected 'bilinear', 'nearest' or 'cubic', got {ti_resampling!r}", source="ti_resampling")
    headings = _headings(heading)
    grid = _open_grid(dtm)
    table = model_table(model, class_models, classes=classes is not None)
    if "worst" in headings and not _is_monotone(model):
        warnings.warn("the worst heading is taken as straight uphill, which is the worst only for a model whose "
                      "slip does not decrease with slope; this model was fitted with monotone=False",
                      GisslipWarning, stacklevel=3)
    cls_src = _raster_source(classes, grid, "nearest", "classes") if classes is not None else None
    if ti is None:
        ti_src = None
        if table.needs_ti:
            raise InputError("the model has more than one expert and needs thermal inertia; give a TI raster or "
                             "GTS footprints", source="ti")
    elif isinstance(ti, (str, os.PathLike)) and Path(ti).suffix.lower() in (".gpkg", ".geojson", ".fgb", ".shp"):
        from gisslip.layer import get_plugin

        ti_src = _footprint_source(get_plugin("gts_footprints").open(ti), grid, footprint_max_distance_m)
    elif hasattr(ti, "geometry") or hasattr(getattr(ti, "data", None), "geometry"):
        ti_src = _footprint_source(ti, grid, footprint_max_distance_m)
    else:
        ti_src = _raster_source(ti, grid, ti_resampling, "ti")
    if isinstance(ti_src, _RasterSource):
        _check_ti_domain(_ti_preview(ti_src, grid), table, ti_src.path)
    elif isinstance(ti_src, _FootprintSource):
        _check_ti_domain(ti_src.ti, table, "footprints")
    if isinstance(ti_src, _FootprintSource) and ti_src.terrain_class is not None and cls_src is None:
        warnings.warn("footprint TI without a class raster: cells take the nearest footprint of any class",
                      GisslipWarning, stacklevel=3)
        ti_src = dataclasses.replace(ti_src, terrain_class=None, token=ti_src.token + "-any")
    half = window_half_cells(min(grid.res), rover_length_m)
    return _Job(grid, half, ti_src, cls_src, table, headings, slope_mode, float(limit_pct), out_of_domain == "nodata")


@contextlib.contextmanager
def _client(scheduler: Scheduler, n_workers: int | None) -> Iterator[tuple[Any, int | None]]:
    """A dask client: ``"local"`` starts a LocalCluster of single-thread workers in this
    process, a string is an address, a ``distributed.Client`` is used as is. Yields (client,
    kernel threads per worker).

    On one machine the workers are threads: the kernel (numba, ``nogil``) and GDAL release the
    GIL, so threads compute in parallel, and no 20 MB block is pickled between processes to
    reach the writing client (with processes the copy costs a third of the gain on 2 cores).
    A remote cluster (an address) has its own worker processes."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:  # pragma: no cover - distributed is in the 'distributed' extra
        raise InputError("dask.distributed is not installed; pip install 'gisslip[distributed]'",
                         source="scheduler") from None
    if isinstance(scheduler, Client):
        yield scheduler, _worker_threads(scheduler)
        return
    if scheduler == "local":
        n = n_workers or os.cpu_count() or 1
        # scheduler, workers and their HTTP dashboards would bind every interface: loopback, free ports
        with LocalCluster(n_workers=n, threads_per_worker=1, processes=False,
                          dashboard_address=f"{LOOPBACK}:0", worker_dashboard_address=f"{LOOPBACK}:0") as cluster, \
                Client(cluster) as client:
            yield client, 1  # one numba thread per single-threaded worker: no oversubscription
        return
    if isinstance(scheduler, str):
        try:
            client = Client(scheduler, timeout="10s")
        except OSError as exc:
            raise InputError(f"cannot reach the dask scheduler ({exc})", source="scheduler") from None
        with client:
            yield client, _worker_threads(client)
        return
    raise InputError(f"expected None, 'local', a scheduler address or a distributed.Client, got {scheduler!r}",
                     source="scheduler")


def _worker_threads(client) -> int | None:
    """Threads of the smallest worker: the numba kernel uses that many, not every core."""
    workers = client.scheduler_info().get("workers", {})
    threads = [w.get("nthreads") for w in workers.values() if w.get("nthreads")]
    return min(threads) if threads else None


def _run_local(job: _Job, windows, writer: _Writer, pbar, threads: int | None) -> None:
    def write(w, result):
        writer.write(w, result)
        _recycle_block(result[0])  # only here is a written block nobody else's (dask keeps its own)

    if threads == 1:
        job = dataclasses.replace(job, kernel_threads=1)
        for w in windows:
            write(w, compute_block(job, w))
            pbar.update(w[2] * w[3])
        return
    # The compressing write of block i overlaps the computation of block i + 1 (GDAL and the
    # numba kernel release the GIL); at most two blocks are alive at once.
    with ThreadPoolExecutor(max_workers=1) as pool:
        pending = None
        for w in windows:
            block = compute_block(job, w)
            if pending is not None:
                pending.result()
            pending = pool.submit(write, w, block)
            pbar.update(w[2] * w[3])
        if pending is not None:
            pending.result()


def _strips(windows, grid_width: int, n: int) -> list[list[tuple]]:
    """The windows cut into ``n`` vertical strips (row-major within each)."""
    strips: list[list[tuple]] = [[] for _ in range(n)]
    for w in windows:
        strips[min(w[0] * n // grid_width, n - 1)].append(w)
    return [s for s in strips if s]


def _run_dask(job: _Job, windows, writer: _Writer, pbar, client, kernel_threads: int | None) -> None:
    import itertools

    from distributed import as_completed

    job = dataclasses.replace(job, kernel_threads=kernel_threads)
    [job_future] = client.scatter([job], broadcast=True)
    workers = sorted(client.scheduler_info().get("workers", {}))
    in_flight = 2 * max(1, len(workers))  # bounded: memory stays flat however many blocks there are
    # each worker takes a vertical strip, block after block, so the DTM tiles a block shares
    # with its neighbour are already in that worker's cache; the strips are interleaved so
    # every worker has work from the start (a loose hint: the scheduler may still balance)
    strips = _strips(windows, job.grid.width, max(1, len(workers)))
    order = [w for group in itertools.zip_longest(*strips) for w in group if w is not None]
    home = {w: [workers[i]] for i, strip in enumerate(strips) for w in strip} if workers else {}
    todo = iter(order)
    by_key: dict[str, tuple] = {}
    ac = as_completed()

    def submit(w):
        f = client.submit(compute_block, job_future, w, pure=False, workers=home.get(w), allow_other_workers=True)
        by_key[f.key] = w
        ac.add(f)

    for w in itertools.islice(todo, in_flight):
        submit(w)
    for f in ac:
        w = by_key.pop(f.key)
        block = f.result()
        f.release()
        writer.write(w, block)
        del block
        pbar.update(w[2] * w[3])
        nxt = next(todo, None)
        if nxt is not None:
            submit(nxt)


def render(model: Any, dtm: Any, ti: Any = None, output: str | os.PathLike[str] = "slip_risk.tif", *,
           classes: Any = None, heading: Heading | Sequence[Heading] = "worst",
           limit_pct: float = DEFAULT_LIMIT_PCT, class_models: Mapping[int, Any] | None = None,
           footprint_max_distance_m: float = 10.0, ti_resampling: Literal["bilinear", "nearest", "cubic"] = "bilinear",
           slope_mode: SlopeMode = "pitch", out_of_domain: Literal["flag", "nodata"] = "flag",
           scheduler: Scheduler = None, n_workers: int | None = None, block_size: int = 1024, cog: bool = True,
           compress: Literal["zstd", "deflate", "lzw"] = "zstd", threads: int | None = None,
           rover_length_m: float = ROVER_LENGTH_M, slope_bands: bool = False) -> RiskMap:
    """Render a slip-risk map of every DTM cell (see the module doc for bands and flags).

    Parameters
    ----------
    model : MixtureOfExperts, ClosedForm or path
        The fitted sand slip model (a ``MixtureOfExperts`` JSON file written by ``save``).
    dtm : path or RasterLayer
        Elevations, metres, in a projected Mars CRS; the output grid.
    ti : path, RasterLayer, GeoDataFrame or VectorLayer, optional
        Thermal inertia (J m^-2 K^-1 s^-1/2): a raster, resampled to the DTM grid with
        ``ti_resampling``; or GTS footprints with a ``ti`` column (and ``terrain_class``).
        Needed unless every model is slope-only.
    output : path
        Output file (a COG). With several headings, one file per heading:
        ``OUT_h90.tif``, ``OUT_worst.tif``, ... beside it.
    classes : path or RasterLayer, optional
        Terrain classes (nearest-neighbour onto the DTM grid).
    heading : float, "worst" or sequence of them
        Heading, degrees clockwise from grid north; ``"worst"``: straight uphill.
    limit_pct : float
        Slip limit of the ``p_exceed`` band, percent.
    class_models : mapping of int to model or None, optional
        Models for non-sand classes, e.g. ``{2: slope_only_fit, 5: None}``.
    footprint_max_distance_m : float
        Footprint TI: the farthest a cell may be from its footprint, metres.
    ti_resampling : {"bilinear", "nearest", "cubic"}
        GDAL resampling of a TI raster onto the DTM grid.
    slope_mode : {"pitch", "tilt"}
        See :func:`gisslip.slope.slope_along`.
    out_of_domain : {"flag", "nodata"}
        Out-of-training-range cells: value and flag, or flag only.
    scheduler : None, "local", address or distributed.Client
        None: this process. ``"local"``: a dask LocalCluster of ``n_workers`` single-thread
        processes (default one per CPU). An address (``tcp://host:8786``): that cluster,
        whose workers must read the same paths. Results equal the single-process run.
    n_workers : int, optional
        Workers of the ``"local"`` cluster.
    block_size : int
        Block side, cells (rounded up to a multiple of 512, the tile size).
    cog : bool
        Convert to a Cloud Optimized GeoTIFF with overviews (else keep the tiled GeoTIFF).
    compress : {"zstd", "deflate", "lzw"}
        Compression of the tiles.
    threads : int, optional
        Single-process run: 1 keeps it on one core (kernel and I/O in one thread);
        default: every core for the kernel and a writer thread overlapping it.
    rover_length_m : float
        Side of the slope plane-fit window, metres (Curiosity: 3 m).
    slope_bands : bool
        Also write bands 6 and 7 (:data:`SLOPE_BANDS`): the signed slope and the heading
        each cell was evaluated at. Off by default: two more float bands to compress cost
        about a third of the block pass, and the slope is the DTM's (:mod:`gisslip.slope`).

    Returns
    -------
    RiskMap

    Raises
    ------
    gisslip.errors.InputError, gisslip.errors.CRSError
        Missing files, non-Mars or geographic DTM CRS, bad options.
    """
    if compress not in _COMPRESS:
        raise InputError(f"expected one of {sorted(_COMPRESS)}, got {compress!r}", source="compress")
    if not (isinstance(block_size, int) and block_size > 0):
        raise InputError(f"expected a positive block size in cells, got {block_size!r}", source="block_size")
    job = _prepare(model, dtm, ti, classes=classes, class_models=class_models, heading=heading, limit_pct=limit_pct,
                   footprint_max_distance_m=footprint_max_distance_m, ti_resampling=ti_resampling,
                   slope_mode=slope_mode, out_of_domain=out_of_domain, rover_length_m=rover_length_m)
    job = dataclasses.replace(job, slope_bands=bool(slope_bands))
    grid = job.grid
    # blocks are whole tiles, and start on multiples of every overview factor
    step = max([TILE] + (_overview_factors(grid.width, grid.height) if cog else []))
    block = step * max(1, math.ceil(block_size / step))
    targets = _output_paths(Path(output), job.headings)
    refuse_overwrite(targets, _input_paths(model, dtm, ti, classes, class_models))
    settings = {
        "model": str(model) if isinstance(model, (str, os.PathLike)) else type(model).__name__,
        "dtm": grid.path, "ti": _describe_ti(job.ti), "classes": None if job.classes is None else job.classes.path,
        "limit_pct": job.limit_pct, "slope_mode": slope_mode, "out_of_domain": out_of_domain,
        "slope_window_cells": 2 * job.half + 1, "slope_window_m": [(2 * job.half + 1) * r for r in grid.res],
        "rover_length_m": rover_length_m, "ti_resampling": ti_resampling if isinstance(job.ti, _RasterSource) else None,
        "class_models": {str(i): n for i, n in enumerate(job.table.names)},
        "class_model_lut": {str(v): int(m) for v, m in enumerate(job.table.lut) if m >= 0 and job.classes is not None},
        "flags": FLAGS, "scheduler": "process" if scheduler is None else str(scheduler)[:80],
    }
    tags = []
    for h in job.headings:
        tags.append({"GISSLIP_LAYER": "slip_risk", "GISSLIP_HEADING_DEG": str(h),
                     "GISSLIP_SETTINGS": json.dumps(settings), "GISSLIP_FLAGS": json.dumps(FLAGS),
                     "GISSLIP_BANDS": json.dumps([b[0] for b in job.bands])})
    windows = _windows(grid, block)
    t0 = time.perf_counter()
    writer = _Writer(targets, grid, tags, bands=job.bands, compress=compress, cog=cog).open()
    try:
        with bar(desc="slip risk", total=grid.width * grid.height, unit="cell") as pbar:
            if scheduler is None:
                _run_local(job, windows, writer, pbar, threads)
            else:
                with _client(scheduler, n_workers) as (client, kthreads):
                    _run_dask(job, windows, writer, pbar, client, kthreads)
        writer.close_blocks()
        counts = {h: _flag_summary(fc, job.strict) for h, fc in zip(job.headings, writer.flag_counts)}
        _require_predictions(counts, grid)  # a map without one predicted cell is not a result
    except BaseException as exc:
        writer.abort(exc)
        raise
    finally:
        _close_readers()
        _release_buffers()
    t1 = time.perf_counter()
    writer.finish()
    t2 = time.perf_counter()
    return RiskMap(dict(zip(job.headings, targets)), grid.width * grid.height,
                   {"blocks": t1 - t0, "cog": t2 - t1, "total": t2 - t0}, counts, settings)


def _input_paths(model: Any, dtm: Any, ti: Any, classes: Any, class_models: Mapping[int, Any] | None) -> dict:
    """The files a render reads, by role (layers by their file: :func:`gisslip.overwrite.input_file`)."""
    paths = {"model": model, "dtm": dtm, "ti": ti, "classes": classes}
    paths.update({f"class {k} model": m for k, m in (class_models or {}).items()})
    return {role: input_file(v) for role, v in paths.items()}


def _flag_summary(fc: np.ndarray, strict: bool) -> dict:
    """Cells with each flag set, and ``predicted``: cells with a value, from the flag-value histogram."""
    d = {name: int(fc[[v for v in range(N_FLAG_VALUES) if v & bit]].sum()) for name, bit in FLAGS.items()}
    d["predicted"] = int(sum(fc[v] for v in range(N_FLAG_VALUES)
                             if not v & _NO_PREDICTION and (not strict or not v & _OUT_OF_DOMAIN)))
    return d


def _require_predictions(counts: Mapping[Any, dict], grid: _Grid) -> None:
    """Refuse a map in which no cell got a prediction, naming why (the flag counts)."""
    for heading, c in counts.items():
        if c["predicted"] == 0:
            reasons = ", ".join(f"{k} {v:,d}" for k, v in c.items() if k != "predicted" and v) or "none flagged"
            raise InputError(f"no cell of the {grid.width} x {grid.height} grid has a predicted slip at heading "
                             f"{heading} (cells flagged: {reasons}); nothing written", source=grid.path)


def _check_ti_domain(values: Any, table: ModelTable, source: Any, *, max_outside: float = 0.5) -> None:
    """Refuse TI values that lie outside the sand model's TI domain for most cells.

    The usual cause is a scale mix-up: THEMIS TI (hundreds) given to a GTS-gated model
    (tens to about 150), or the reverse. Slope-only models take any TI.
    """
    lo, hi = float(table.ti_lo[0]), float(table.ti_hi[0])
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0 or not (np.isfinite(lo) and np.isfinite(hi)):
        return
    outside = float(np.mean((v < lo) | (v > hi)))
    if outside > max_outside:
        raise InputError(f"{outside:.0%} of the TI values ({v.min():g} to {v.max():g}) lie outside the model's TI "
                         f"domain [{lo:g}, {hi:g}] J m-2 K-1 s-1/2; is the TI on the model's scale "
                         "(THEMIS vs GTS)?", source=source, field="ti")


def _ti_preview(src: _RasterSource, grid: _Grid) -> np.ndarray:
    """TI values over the DTM's extent, decimated to at most 1024 x 1024 (never the whole raster)."""
    import rasterio
    from rasterio.warp import transform_bounds

    with rasterio.open(src.path) as ds:
        g = grid.transform
        bounds = (g.c, g.f + grid.height * g.e, g.c + grid.width * g.a, g.f)
        if not src.same_crs:
            bounds = transform_bounds(grid.crs_wkt, ds.crs, *bounds)
        win = window_for_bounds(ds.transform, ds.width, ds.height, bounds)
        if win is None:
            return np.empty(0)
        shape = (max(1, min(int(win.height), 1024)), max(1, min(int(win.width), 1024)))
        return np.ma.filled(ds.read(src.band, window=win, out_shape=shape, masked=True).astype(float), np.nan)


def _describe_ti(src) -> Any:
    if src is None:
        return None
    if isinstance(src, _RasterSource):
        return src.path
    return f"{len(src.wkb)} GTS footprints within {src.max_distance_m:g} m"


# --------------------------------------------------------------------------- points
def predict_at(model: Any, dtm: Any, ti: Any, points: Any, heading_deg: Any = "worst", *, classes: Any = None,
               limit_pct: float = DEFAULT_LIMIT_PCT, class_models: Mapping[int, Any] | None = None,
               footprint_max_distance_m: float = 10.0,
               ti_resampling: Literal["bilinear", "nearest", "cubic"] = "bilinear", slope_mode: SlopeMode = "pitch",
               out_of_domain: Literal["flag", "nodata"] = "flag", rover_length_m: float = ROVER_LENGTH_M):
    """Slip prediction at points, equal to the map's value at the cell under each point.

    Parameters
    ----------
    model, dtm, ti, classes, limit_pct, class_models, footprint_max_distance_m, ti_resampling, slope_mode,
    out_of_domain, rover_length_m
        As :func:`render`.
    points : shapely Points, GeoSeries/GeoDataFrame or (N, 2) array
        Locations: a GeoSeries/GeoDataFrame in any Mars CRS (reprojected to the DTM's);
        bare Points and arrays in the DTM's CRS, metres (see :mod:`gisslip.geoinput`).
    heading_deg : float, "worst" or array_like
        Heading per point (broadcast), degrees clockwise from north; ``"worst"``: uphill.

    Returns
    -------
    pandas.DataFrame
        One row per point: ``x, y, heading_deg, slope_deg, ti, terrain_class,
        slip_mean_pct, slip_std_pct, p_exceed, expert, flags`` (NaN where no prediction).
    """
    from gisslip.geoinput import points_xy

    job = _prepare(model, dtm, ti, classes=classes, class_models=class_models, heading="worst", limit_pct=limit_pct,
                   footprint_max_distance_m=footprint_max_distance_m, ti_resampling=ti_resampling,
                   slope_mode=slope_mode, out_of_domain=out_of_domain, rover_length_m=rover_length_m)
    return _predict_job(job, points_xy(points, job.grid.crs_wkt), heading_deg)


def _point_headings(heading_deg: Any, n: int) -> np.ndarray:
    """One finite heading per point (a scalar is broadcast), degrees."""
    from gisslip.pose import validate_angles

    try:
        heads = np.broadcast_to(np.asarray(heading_deg, float), (n,)).copy()
    except (TypeError, ValueError):
        raise InputError(f"expected one heading in degrees or one per point ({n}), got {str(heading_deg)[:60]!r}",
                         source="heading_deg") from None
    return validate_angles(heads, "heading_deg", source="heading_deg")


def _predict_job(job: _Job, xy: np.ndarray, heading_deg: Any):
    """predict_at on a prepared job: one DataFrame row per point."""
    import pandas as pd

    from gisslip.slope import slope_along, worst_heading

    n = len(xy)
    worst = isinstance(heading_deg, str)
    if worst and heading_deg.lower() != "worst":
        raise InputError(f"expected headings in degrees or 'worst', got {heading_deg!r}", source="heading_deg")
    heads = np.zeros(n) if worst else _point_headings(heading_deg, n)
    gx, gy, tiv, clv = _inputs_at(job, xy)
    if worst:
        heads, slope = worst_heading(gx, gy)
    else:
        slope = slope_along(gx, gy, heads, job.slope_mode)
    out = risk_kernel(slope[None, :], None if tiv is None else tiv[None, :], job.table, limit_pct=job.limit_pct,
                      classes=None if clv is None else clv[None, :], strict=job.strict)[:, 0, :]
    return pd.DataFrame({
        "x": xy[:, 0], "y": xy[:, 1], "heading_deg": heads, "slope_deg": slope,
        "ti": np.full(n, np.nan) if tiv is None else tiv,
        "terrain_class": np.full(n, -1) if clv is None else clv,
        "slip_mean_pct": out[0].astype(float), "slip_std_pct": out[1].astype(float),
        "p_exceed": out[2].astype(float), "expert": out[3].astype(float), "flags": out[4].astype(np.int64),
    })


def _inputs_at(job: _Job, xy: np.ndarray, block: int = 1024):
    """Gradient, TI and class at the cells under points (NaN/-1 off the raster).

    Points are grouped by the map block they fall in and each group's bounding window is
    computed like a map block, so a value equals the map's at that cell and memory stays
    bounded however the points are spread.
    """
    g = job.grid
    n = len(xy)
    gx, gy = np.full(n, np.nan), np.full(n, np.nan)
    tiv = np.full(n, np.nan) if job.ti is not None else None
    clv = np.full(n, -1, np.int32) if job.classes is not None else None
    if n == 0:
        return gx, gy, tiv, clv
    cols, rows = ~g.transform @ (xy[:, 0], xy[:, 1])
    rows, cols = np.floor(rows).astype(np.int64), np.floor(cols).astype(np.int64)
    inside = (rows >= 0) & (rows < g.height) & (cols >= 0) & (cols < g.width)
    idx = np.flatnonzero(inside)
    if idx.size == 0:
        return gx, gy, tiv, clv
    key = (rows[idx] // block) * (g.width // block + 1) + cols[idx] // block
    order = np.argsort(key, kind="stable")
    idx, key = idx[order], key[order]
    try:
        for grp in np.split(idx, np.flatnonzero(np.diff(key)) + 1):
            rr, cc = rows[grp], cols[grp]
            wc0, wr0 = int(cc.min()), int(rr.min())
            w, h = int(cc.max()) - wc0 + 1, int(rr.max()) - wr0 + 1
            bz, bt, bc = _block_inputs(job, wc0, wr0, w, h)
            bx, by = plane_gradient(bz, *g.res, job.half)
            gx[grp], gy[grp] = bx[rr - wr0, cc - wc0], by[rr - wr0, cc - wc0]
            if tiv is not None and bt is not None:
                tiv[grp] = bt[rr - wr0, cc - wc0]
            if clv is not None and bc is not None:
                clv[grp] = bc[rr - wr0, cc - wc0]
    finally:
        _close_readers()
        _SCRATCH.arrays = {}
    return gx, gy, tiv, clv
