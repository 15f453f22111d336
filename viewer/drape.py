"""What can be draped on the terrain: any raster layer (each band), and live model outputs.

A drape is a set of values at the terrain vertices plus the :class:`~gisslip.layer.Style`
that turns them into colours (:meth:`Style.colorize`, the one place values become
colours). Nothing here knows a layer kind by name: a raster's drape comes from its
``style``, ``units``, ``valid_range``, band count and descriptions only.
"""

from __future__ import annotations

import dataclasses
import functools
import html
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from gisslip.layer import Category, Style
from gisslip.layer_raster import RasterLayer

__all__ = ["Drape", "raster_drapes", "grid_values", "legend_html", "band_style", "TI_UNITS", "LIVE_SLIP", "LIVE_STD",
           "LIVE_PEXC", "LIVE_DRAPES", "SLIP_STYLE", "STD_STYLE", "pexc_style",
           "NONE_DRAPE", "GREY_BASE"]

#: Units of thermal inertia in gisslip (DESIGN.md conventions); a raster in these units is a TI source.
TI_UNITS = "J m-2 K-1 s-1/2"
#: Menu labels of the live model drapes (recomputed for a new slip limit or heading).
LIVE_SLIP = "model: expected slip (live)"
LIVE_STD = "model: slip std (live)"
LIVE_PEXC = "model: P(slip > limit) (live)"
LIVE_DRAPES = (LIVE_PEXC, LIVE_SLIP, LIVE_STD)
#: Styles of the live expected slip and its standard deviation.
SLIP_STYLE = Style(label="Expected slip (%)", colormap="inferno", vmin=0.0, vmax=100.0)
STD_STYLE = Style(label="Slip std (%)", colormap="viridis", vmin=0.0, vmax=40.0)
#: The drape menu's entry of no drape, and the base menu's entry of plain grey relief.
NONE_DRAPE = "none (relief only)"
GREY_BASE = "grey relief"
#: Colour of terrain with no drape value (nodata, or outside the draped raster), sRGB.
NO_DATA_RGB = (150, 150, 150)
_AUTO_CATEGORY_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
                          "#7f7f7f", "#bcbd22", "#17becf", "#aec7e8", "#ffbb78")


def pexc_style(limit: float) -> Style:
    """The style of the live P(slip > limit) drape.

    >>> pexc_style(25).label
    'P(slip > 25 %)'
    """
    return Style(label=f"P(slip > {limit:g} %)", colormap="RdYlGn_r", vmin=0.0, vmax=1.0)


@dataclasses.dataclass
class Drape:
    """One entry of the drape menu.

    Attributes
    ----------
    key : str
        Menu label (unique).
    style : Style or None
        How values become colours; None for a true-colour (RGB) raster.
    valid_range : tuple or None
        Passed to :meth:`Style.colorize`.
    compute : callable
        Returns the vertex values: (N,) floats, or (N, 3) for RGB.
    live : bool
        Depends on the slip limit / heading (recomputed on change, never cached).
    """

    key: str
    style: Style | None
    valid_range: tuple[float, float] | None
    compute: Callable[[], np.ndarray]
    live: bool = False
    layer: str | None = None
    band: int | None = None
    _cache: np.ndarray | None = dataclasses.field(default=None, repr=False)

    def values(self) -> np.ndarray:
        if self.live:
            return self.compute()
        if self._cache is None:
            self._cache = self.compute()
        return self._cache

    def rgba(self) -> np.ndarray:
        """(N, 4) uint8 sRGB colours of the vertices (alpha 0 where there is no value)."""
        v = self.values()
        if self.style is None:  # true colour
            v = np.asarray(v, float)
            ok = np.isfinite(v).all(axis=1)
            out = np.zeros((len(v), 4), np.uint8)
            out[ok, :3] = np.clip(np.round(v[ok]), 0, 255).astype(np.uint8)
            out[ok, 3] = 255
            return out
        return self.style.colorize(v, valid_range=self.valid_range)


def _window_for(layer: RasterLayer, xmin: float, ymin: float, xmax: float, ymax: float):
    from rasterio.windows import Window

    inv = ~layer.transform
    c0, r0 = inv @ (xmin, ymax)
    c1, r1 = inv @ (xmax, ymin)
    c0, c1 = sorted((c0, c1))
    r0, r1 = sorted((r0, r1))
    h, w = layer.shape
    c0, r0 = max(0, int(math.floor(c0))), max(0, int(math.floor(r0)))
    c1, r1 = min(w, int(math.ceil(c1))), min(h, int(math.ceil(r1)))
    if c1 <= c0 or r1 <= r0:
        return None
    return Window(c0, r0, c1 - c0, r1 - r0)


def grid_values(layer: RasterLayer, xy: np.ndarray, cell: float, band: int | None = 1, *,
                categorical: bool = False) -> np.ndarray:
    """Values of a raster at points spaced about ``cell`` metres apart (nearest cell).

    Reads only the window covering the points, decimated (GDAL overviews when present) when
    the raster is finer than the points, so a 1 m ortho under a 4 m mesh reads a quarter of
    its cells per axis. ``band=None`` reads every band: the result is then (N, bands).
    """
    n = len(xy)
    nb = layer.count if band is None else 1
    out = np.full((n, nb), np.nan)
    if n == 0:
        return out[:, 0] if band is not None else out
    pad = 2 * cell
    win = _window_for(layer, xy[:, 0].min() - pad, xy[:, 1].min() - pad, xy[:, 0].max() + pad, xy[:, 1].max() + pad)
    if win is None:
        return out[:, 0] if band is not None else out
    res = min(layer.res)
    factor = max(1.0, cell / res)
    out_shape = (max(1, int(round(win.height / factor))), max(1, int(round(win.width / factor))))
    if factor > 1.5:
        arr = layer.read(win, band=band, out_shape=out_shape, resampling="nearest" if categorical else "average")
    else:
        arr = layer.read(win, band=band)
        out_shape = arr.shape[-2:]
    if arr.ndim == 2:
        arr = arr[None]
    t = layer.transform
    # the read array covers the window with out_shape cells
    sx = win.width / out_shape[1]
    sy = win.height / out_shape[0]
    inv = ~t
    cols, rows = inv @ (xy[:, 0], xy[:, 1])
    cc = np.floor((np.asarray(cols) - win.col_off) / sx).astype(np.int64)
    rr = np.floor((np.asarray(rows) - win.row_off) / sy).astype(np.int64)
    ok = (cc >= 0) & (cc < out_shape[1]) & (rr >= 0) & (rr < out_shape[0])
    for b in range(nb):
        out[ok, b] = arr[b][rr[ok], cc[ok]]
    return out[:, 0] if band is not None else out


def _finite_sample(values: np.ndarray, limit: int = 200_000) -> np.ndarray:
    v = values[np.isfinite(values)]
    if v.size > limit:
        v = v[:: v.size // limit + 1]
    return v


def band_style(layer: RasterLayer, band: int, values: np.ndarray | None = None) -> Style:
    """The style of one band: the plugin's own ``band_style(band)`` when it has one, the
    layer style for band 1, else one derived from the band's data (a small set of integer
    values is categorical, anything else keeps the layer's colormap over the 2-98 % range)."""
    own = layer.band_style(band)
    if own is not None:
        return own.replace(label=f"{layer.name}: {own.label}") if layer.count > 1 else own
    desc = layer.descriptions[band - 1] if band - 1 < len(layer.descriptions) else None
    if band == 1 and (layer.count == 1 or not desc):
        return layer.style
    label = f"{layer.style.label.split(' (')[0]}: {desc or f'band {band}'}"
    if values is not None:
        v = _finite_sample(np.asarray(values, float))
        if v.size and np.all(v == np.round(v)):
            uniq = np.unique(v)
            if uniq.size <= len(_AUTO_CATEGORY_COLOURS):
                cats = tuple(Category(int(u), f"{int(u)}", _AUTO_CATEGORY_COLOURS[i]) for i, u in enumerate(uniq))
                return Style(label=label, categories=cats)
        if v.size:
            lo, hi = np.percentile(v, [2, 98])
            if hi <= lo:
                hi = lo + 1.0
            return layer.style.replace(label=label, vmin=float(lo), vmax=float(hi), categories=(),
                                       colormap=layer.style.colormap or "viridis", log=False)
    return layer.style.replace(label=label)


def raster_drapes(name: str, layer: RasterLayer, xy: np.ndarray, cell: float) -> list[Drape]:
    """The drape entries of one raster layer: true colour for a 3-band 8-bit image, else one per band."""
    drapes: list[Drape] = []
    if layer.count == 3 and layer.dtype == np.uint8:
        drapes.append(Drape(key=f"{name} (RGB)", style=None, valid_range=None, layer=name,
                            compute=lambda: grid_values(layer, xy, cell, band=None)))
        return drapes
    for band in range(1, layer.count + 1):
        desc = layer.descriptions[band - 1] if band - 1 < len(layer.descriptions) else None
        key = name if layer.count == 1 else f"{name}: {desc or f'band {band}'}"
        # categories (and bit masks) decimate by nearest cell: an average of classes means nothing
        own = layer.band_style(band)
        categorical = bool((own or layer.style).categories) or (desc or "").lower().startswith("flags")
        d = Drape(key=key, style=None, valid_range=layer.valid_range, layer=name, band=band,
                  compute=functools.partial(grid_values, layer, xy, cell, band=band, categorical=categorical))
        if layer.band_style(band) is not None or (band == 1 and (layer.count == 1 or not desc)):
            d.style = band_style(layer, band)
        else:
            d.style = band_style(layer, band, d.values())
        drapes.append(d)
    return drapes


def _fmt(v: float) -> str:
    if v == 0:
        return "0"
    a = abs(v)
    if a >= 1000:
        return f"{v:.1f}"
    if a < 0.01:
        return f"{v:.3g}"
    if a >= 100:
        return f"{v:.0f}"
    if a >= 10:
        return f"{v:.1f}"
    return f"{v:.2f}"


def legend_html(style: Style | None, valid_range: tuple[float, float] | None = None, *, title: str | None = None,
                units: str = "") -> str:
    """A small HTML legend: colour ramp with its range and units, or category swatches."""
    esc = html.escape
    head = f"<div style='font-size:0.8em;line-height:1.35'><b>{esc(title or (style.label if style else ''))}</b>"
    if style is None:
        return head + "<br>true colour image</div>"
    if style.categories:
        rows = "".join(
            f"<div><span style='display:inline-block;width:0.9em;height:0.9em;background:{esc(c.color)};"
            f"border:1px solid #555;margin-right:0.4em;vertical-align:middle'></span>{esc(str(c.value))} "
            f"{esc(c.label)}</div>" for c in style.categories)
        return head + rows + "</div>"
    if style.colormap is None:
        return (head + f"<div><span style='display:inline-block;width:2em;height:0.9em;background:{esc(style.color)};"
                "border:1px solid #555'></span></div></div>")
    lo, hi = style.range(valid_range)
    n = 11
    if style.log and lo > 0 and hi > 0:
        ticks = np.geomspace(lo, hi, n)
    else:
        ticks = np.linspace(lo, hi, n)
    rgba = style.colorize(ticks, valid_range=valid_range)
    stops = ",".join(f"rgb({r},{g},{b}) {100 * i / (n - 1):.0f}%" for i, (r, g, b, _) in enumerate(rgba))
    mid = ticks[n // 2]
    unit = f" {esc(units)}" if units else ""
    scale = " (log scale)" if style.log else ""
    ramp = f"<div style='height:0.9em;border:1px solid #555;background:linear-gradient(to right,{stops})'></div>"
    return (head + ramp +
            "<div style='display:flex;justify-content:space-between'>"
            f"<span>{_fmt(lo)}</span><span>{_fmt(mid)}</span><span>{_fmt(hi)}{unit}</span></div>"
            f"<div style='color:#666'>range {_fmt(lo)} to {_fmt(hi)}{unit}{scale}; grey: no data</div></div>")


def units_of(style: Style | None, fallback: str = "") -> str:
    """Units from a style label ``"Name (units)"``, else ``fallback``."""
    if style is not None and style.label.endswith(")") and " (" in style.label:
        return style.label.rsplit(" (", 1)[1][:-1]
    return fallback


def describe_value(style: Style | None, value: float, units: str = "") -> str:
    """A value as text, with its category label when the style is categorical."""
    if not np.isfinite(value):
        return "no data"
    if style is not None and style.categories:
        for c in style.categories:
            if c.value == value:
                return f"{c.label} ({int(value)})"
        return f"{value:g}"
    return f"{_fmt(float(value))}{(' ' + units) if units else ''}"


def any_to_float(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return float("nan")
