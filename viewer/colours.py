"""Terrain vertex colours: sRGB drape colours to linear, relief-shaded RGBA for the GLB.

Two ways, one result. The general one (:func:`shaded_colours`) takes any sRGB colours (a
blend of drape and base, true colour, categories): a 256-entry linearisation table, then the
shade factor. For a drape on a colour ramp shown alone (the live P(exceed) drape after a new
slip limit, most rasters), :class:`TerrainPalette` does the same in one table look-up per
vertex: the ramp's colours come from :meth:`Style.colorize` at the centre of each of the
colormap's bins, linearised and multiplied by every shade factor once, so a vertex's colour is
``table[bin * SHADES + shade]``. The bin of a value is computed as matplotlib does (``t * N``
floored, ``t = 1`` in the last bin), so both ways give the same colours bit for bit
(``tests/test_viewer.py`` checks).
"""

from __future__ import annotations

import numpy as np

from gisslip.layer import Style

from .glb import srgb8_to_linear16
from .terrain import hillshade
from .vertex_kernels import ramp_lookup_vertices

__all__ = ["relief_shade", "shaded_colours", "TerrainPalette", "is_ramp", "SHADES"]

#: Relief shade factors are integers 0..256 (a factor of 256 is full light).
SHADES = 257


def relief_shade(gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """Per-vertex shade factor of 256 for linear colours (0.4 in shadow to 1 facing the sun)."""
    return np.round((0.4 + 0.6 * hillshade(gx, gy)) * 256).astype(np.uint32).ravel()


def shaded_colours(rgb: np.ndarray, shade: np.ndarray | None) -> np.ndarray:
    """(N, 4) linear uint16 RGBA from (N, 3) sRGB uint8 colours, times ``shade`` / 256 (None: unshaded)."""
    out = np.empty((len(rgb), 4), np.uint16)
    lin = srgb8_to_linear16(rgb)
    if shade is not None:
        np.right_shift(lin.astype(np.uint32) * shade[:, None], 8, out=lin, casting="unsafe")
    out[:, :3] = lin
    out[:, 3] = 65535
    return out


def is_ramp(style: Style | None) -> bool:
    """Does ``style`` colour values on a continuous colormap (not categories, not one colour)?"""
    return style is not None and bool(style.colormap) and not style.categories


class TerrainPalette:
    """Ramp colours of vertices by one table look-up (see the module doc); keeps the table of
    the last ramp used, so a new slip limit reuses it."""

    def __init__(self, nodata_rgb: tuple[int, int, int]) -> None:
        self.nodata_rgb = nodata_rgb
        # (ramp key, table, bins) as one tuple, so a thread never sees one ramp's table with another's key
        self._last: tuple[tuple[object, ...], np.ndarray, int] | None = None

    def _ramp_table(self, style: Style, valid_range: tuple[float, float] | None) -> tuple[np.ndarray, int]:
        from matplotlib import colormaps

        key = (style.colormap, style.vmin, style.vmax, style.log, valid_range)
        last = self._last
        if last is not None and last[0] == key:
            return last[1], last[2]
        if style.colormap is not None:
            n = int(colormaps[style.colormap].N)
            lo, hi = style.range(valid_range)
            centres = (np.arange(n) + 0.5) / n
            if style.log:
                llo, lhi = np.log10(max(lo, 1e-12)), np.log10(max(hi, 1e-12))
                values = 10.0 ** (llo + centres * (lhi - llo))
            else:
                values = lo + centres * (hi - lo if hi > lo else 1.0)
            srgb = np.vstack([style.colorize(values, valid_range=valid_range)[:, :3],
                              np.array([self.nodata_rgb], np.uint8)])
            lin = srgb8_to_linear16(srgb).astype(np.uint32)  # (n + 1, 3)
            factors = np.arange(SHADES, dtype=np.uint32)
            table = np.empty((n + 1, SHADES, 4), np.uint16)
            table[..., :3] = (lin[:, None, :] * factors[None, :, None]) >> 8
            table[..., 3] = 65535
            self._last = (key, table.reshape(-1, 4).view(np.uint64).ravel(), n)
            return self._last[1], n
        raise ValueError(f"style {style.label!r} has no colour ramp")

    def ramp(self, values: np.ndarray, style: Style, valid_range: tuple[float, float] | None,
             shade: np.ndarray | None) -> np.ndarray:
        """(N, 4) linear uint16 RGBA of ``values`` on ``style``'s ramp, no-data grey where NaN,
        times ``shade`` / 256 (None: unshaded); equal to :func:`shaded_colours` of the
        style's :meth:`~Style.colorize` colours over grey."""
        table, n = self._ramp_table(style, valid_range)
        lo, hi = style.range(valid_range)
        v = np.ascontiguousarray(values, dtype=np.float64).ravel()
        if style.log:
            lo, hi = np.log10(max(lo, 1e-12)), np.log10(max(hi, 1e-12))
            with np.errstate(divide="ignore", invalid="ignore"):
                lv = np.log10(v)  # NaN below zero: no data, as colorize
            lv[v == 0] = lo - 1.0  # log10(0) = -inf: the ramp's start, as colorize
            lv[~np.isfinite(v)] = np.nan
            v = lv
        return _ramp_lookup(v, float(lo), float(hi), n, shade, table)


def _ramp_lookup(values: np.ndarray, lo: float, hi: float, n: int, shade: np.ndarray | None,
                 table: np.ndarray) -> np.ndarray:
    """``table[bin(values) * SHADES + shade]`` as (N, 4) uint16, the bin as matplotlib's (``t * n``
    floored, ``t = 1`` in the last bin), the no-data row for non-finite values."""
    if shade is not None and shade.size != values.size:  # the compiled loop reads shade[i] unchecked
        raise ValueError(f"expected one shade factor per value ({values.size}), got {shade.size}")
    span = hi - lo if hi > lo else 1.0
    out = np.empty(values.size, np.uint64)
    shades = np.empty(0, np.uint32) if shade is None else np.ascontiguousarray(shade, np.uint32)
    ramp_lookup_vertices(values, lo, span, n, shades, SHADES, table, out)  # no GIL: tiles colour in parallel
    return out.view(np.uint16).reshape(-1, 4)
