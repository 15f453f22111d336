"""What a risk map holds: its bands, its flag bits, the tile size (constants only)."""

from __future__ import annotations

from typing import Literal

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
#: Flags of a cell without a prediction.
NO_PREDICTION = FLAG_DTM_NODATA | FLAG_CLASS_NOT_MODELLED | FLAG_TI_NODATA | FLAG_EDGE
#: Flags of a cell outside the training ranges (blanked with ``out_of_domain="nodata"``).
OUT_OF_DOMAIN = FLAG_SLOPE_OUT_OF_RANGE | FLAG_TI_OUT_OF_RANGE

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
#: Bands 6-8 of a map rendered with ``uncertainty=True`` (slope, TI and parameter uncertainty,
#: :mod:`gisslip.riskmap.uncertain`); the slope bands, when asked for, follow them.
UNCERTAINTY_BANDS = (
    ("slip_q05", "5 % slip quantile (in 1/16 % steps)", "%"),
    ("slip_q95", "95 % slip quantile (in 1/16 % steps)", "%"),
    ("spread_source", "Dominant source of the spread (0 intrinsic, 1 TI, 2 slope, 3 parameters)", "index"),
)
#: Steps of the quantile bands per percent: 1/16 % (0.0625 %), exact in binary, so that the
#: quantiles' last mantissa bits are zero and compress to nothing under the predictor (0.1 %
#: steps are not: each stored value's mantissa runs to its last bit).
QUANTILE_STEPS_PER_PCT = 16
#: Mantissa bits (of float32's 23) that a map with uncertainty keeps of ``slip_mean``,
#: ``slip_std`` and ``p_exceed``: a relative rounding of at most 2**-13 (1.2e-4: 30 % slip to
#: 0.004 %), far inside what the delta method and the table's quantiles know, while float32's
#: last bits are noise that no codec can shrink (with uncertainty each cell's slope and TI
#: variances move them: the bands took 2.2x today's bytes). Stored with TIFF's floating-point
#: predictor, the zeroed bits cost the codec nothing.
UNCERTAIN_MANTISSA_BITS = 12
#: Default slip limit of P(slip > limit), percent.
DEFAULT_LIMIT_PCT = 30.0
#: Output tile size, cells; blocks are whole multiples of it so that no tile is written twice.
TILE = 512
#: GDAL block cache while rendering, bytes: bounds the cache of dirty tiles and source blocks.
#: (rasterio hands GDAL_CACHEMAX to GDALSetCacheMax64, which takes bytes, not GDAL's "MB
#: below 100000" rule: ``GDAL_CACHEMAX=128`` would be a 128-byte cache.)
GDAL_CACHE_BYTES = 128 * 2**20

#: A heading: degrees clockwise from grid north, or ``"worst"`` (straight uphill).
Heading = float | Literal["worst"]


def describe_flags(value: int) -> list[str]:
    """Names of the flags set in a flag value.

    Examples
    --------
    >>> describe_flags(FLAG_SLOPE_OUT_OF_RANGE | FLAG_TI_OUT_OF_RANGE)
    ['slope_out_of_range', 'ti_out_of_range']
    """
    return [name for name, bit in FLAGS.items() if int(value) & bit]
