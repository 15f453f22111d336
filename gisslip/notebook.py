"""How a scene, a run and a risk map show themselves in Jupyter (``_repr_html_``).

Each is an HTML fragment: a table of the layers (name, plugin, kind, CRS, extent, units) and a
thumbnail of a map with its legend (a PNG inline, drawn by matplotlib from a decimated read:
GDAL's overviews where the file has them, so a large risk map costs a small read).

>>> html = layers_table({})
>>> html.startswith("<table") and "no layers" in html
True
"""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["layers_table", "thumbnail_html", "scene_html", "run_html", "riskmap_html", "THUMBNAIL_PX"]

#: Longest side of a thumbnail, pixels.
THUMBNAIL_PX = 320
_STYLE = "border-collapse:collapse;font-size:12px"


def _esc(value: Any) -> str:
    return html.escape(str(value))


def _extent(bounds: Sequence[float] | None) -> str:
    if bounds is None or not np.all(np.isfinite(np.asarray(bounds, dtype=float))):
        return ""
    x0, y0, x1, y1 = bounds
    return f"{x0:.6g}, {y0:.6g} .. {x1:.6g}, {y1:.6g}"


def layers_table(layers: Mapping[str, Any]) -> str:
    """An HTML table of layers: name, plugin, kind, CRS, extent (in the CRS's units), units."""
    head = "".join(f"<th style='text-align:left;padding:2px 6px'>{h}</th>"
                   for h in ("layer", "plugin", "kind", "CRS", "extent", "units"))
    rows = []
    for name, layer in layers.items():
        kind = getattr(getattr(layer, "kind", None), "value", "")
        if kind == "raster":
            kind = f"raster {layer.shape[1]} x {layer.shape[0]}, {layer.count} band(s)"
        elif kind == "vector":
            kind = f"vector, {len(layer.data)} features"
        crs = getattr(layer, "crs", None)
        cells = (name, getattr(layer, "plugin", ""), kind, crs.name if crs is not None else "",
                 _extent(getattr(layer, "bounds", None)),
                 getattr(layer, "units", "") or "")
        rows.append("<tr>" + "".join(f"<td style='padding:2px 6px'>{_esc(c)}</td>" for c in cells) + "</tr>")
    if not rows:
        rows = ["<tr><td colspan='6'>no layers</td></tr>"]
    return f"<table style='{_STYLE}'><tr>{head}</tr>{''.join(rows)}</table>"


def _thumbnail_png(layer: Any, band: int) -> bytes:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.colors import BoundaryNorm, ListedColormap

    rows, cols = layer.shape
    scale = min(1.0, THUMBNAIL_PX / max(rows, cols))
    shape = (max(1, round(rows * scale)), max(1, round(cols * scale)))
    values = layer.read(band=band, out_shape=shape)
    style = layer.band_style(band)
    style = style or layer.style
    x0, y0, x1, y1 = layer.bounds
    fig, ax = plt.subplots(figsize=(4.2, 4.2 * shape[0] / shape[1] + 0.3), dpi=80)
    try:
        if style is not None and style.categories:
            cats = list(style.categories)
            cmap = ListedColormap([c.color for c in cats])
            values_idx = np.full(values.shape, np.nan)
            for i, c in enumerate(cats):
                values_idx[values == c.value] = i
            im = ax.imshow(values_idx, extent=(x0, x1, y0, y1), cmap=cmap,
                           norm=BoundaryNorm(np.arange(len(cats) + 1) - 0.5, len(cats)), interpolation="nearest")
            bar = fig.colorbar(im, ax=ax, ticks=range(len(cats)), shrink=0.8)
            bar.ax.set_yticklabels([c.label for c in cats], fontsize=7)
        else:
            finite = values[np.isfinite(values)]
            lo, hi = (np.percentile(finite, [2, 98]) if finite.size else (0.0, 1.0))
            lo = style.vmin if style is not None and style.vmin is not None else lo
            hi = style.vmax if style is not None and style.vmax is not None else hi
            im = ax.imshow(values, extent=(x0, x1, y0, y1), cmap=getattr(style, "colormap", None) or "gray",
                           vmin=lo, vmax=hi if hi > lo else lo + 1, interpolation="nearest")
            bar = fig.colorbar(im, ax=ax, shrink=0.8)
            bar.set_label(getattr(style, "label", "") or layer.band_units(band), fontsize=8)
        ax.set_title(f"{layer.name}, band {band}", fontsize=9)
        ax.tick_params(labelsize=7)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", bbox_inches="tight")
    finally:
        plt.close(fig)
    return buf.getvalue()


def thumbnail_html(layer: Any, band: int = 1) -> str:
    """An ``<img>`` of a raster layer's band with its legend (a colour bar, or the classes)."""
    data = base64.b64encode(_thumbnail_png(layer, band)).decode("ascii")
    return f"<img alt='{_esc(layer.name)} band {band}' src='data:image/png;base64,{data}'/>"


def _first_raster(layers: Mapping[str, Any], prefer: Sequence[str]) -> Any:
    rasters = [lyr for lyr in layers.values() if getattr(getattr(lyr, "kind", None), "value", "") == "raster"]
    for plugin in prefer:
        for lyr in rasters:
            if getattr(lyr, "plugin", "") == plugin:
                return lyr
    return rasters[0] if rasters else None


def scene_html(scene: Any) -> str:
    """A scene: its name and CRS, its layers, a thumbnail of a base map (risk map, ortho, DTM first)."""
    layers = scene.layers
    head = f"<b>Scene {_esc(scene.name)}</b>: {len(layers)} layers in <i>{_esc(scene.crs.name)}</i>"
    base = _first_raster(layers, ("slip_risk", "hirise_ortho", "hirise_dtm"))
    picture = thumbnail_html(base) if base is not None else ""
    return f"<div>{head}{layers_table(layers)}{picture}</div>"


def run_html(run: Any) -> str:
    """A run folder: its steps and times, its own layers, a thumbnail of its first risk map."""
    index = run.index
    steps = index.get("steps", {})
    rows = "".join(f"<tr><td style='padding:2px 6px'>{_esc(name)}</td>"
                   f"<td style='padding:2px 6px;text-align:right'>{_esc(s.get('seconds', ''))} s</td></tr>"
                   for name, s in steps.items())
    layers = run.run_layers()
    risk = _first_raster(layers, ("slip_risk",))
    picture = thumbnail_html(risk) if risk is not None else ""
    return (f"<div><b>Run {_esc(run.root)}</b> (scene {_esc(index.get('scene', ''))})"
            f"<table style='{_STYLE}'><tr><th>step</th><th>time</th></tr>{rows}</table>"
            f"{layers_table(layers)}{picture}</div>")


def riskmap_html(result: Any) -> str:
    """What :func:`gisslip.riskmap.render` wrote: files, cells, flag counts, the first map's thumbnail."""
    from gisslip.layer import get_plugin

    rows = []
    for heading, path in result.paths.items():
        counts = result.flag_counts.get(heading, {})
        rows.append(f"<tr><td style='padding:2px 6px'>{_esc(heading)}</td><td style='padding:2px 6px'>{_esc(path)}"
                    f"</td><td style='padding:2px 6px;text-align:right'>{_esc(counts.get('predicted', ''))}</td></tr>")
    first = next(iter(result.paths.values()), None)
    layers = {}
    picture = ""
    if first is not None:
        layer = get_plugin("slip_risk").open(first)
        layers = {layer.name: layer}
        picture = thumbnail_html(layer)
    return (f"<div><b>Risk map</b>: {result.n_cells:,} cells, {len(result.paths)} file(s)"
            f"<table style='{_STYLE}'><tr><th>heading</th><th>file</th><th>predicted cells</th></tr>"
            f"{''.join(rows)}</table>{layers_table(layers)}{picture}</div>")
