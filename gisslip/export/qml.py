"""QGIS QML styles of feature tables and single-band rasters."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import Any

import numpy as np

from gisslip.export.colours import (
    RGBA,
    Range,
    column_range,
    fmt_number,
    geometry_family,
    graduated,
    hex_colour,
    qcolor,
    ramp_stops,
    single_rgba,
    style_rgba,
    value_at,
    vector_mode,
)
from gisslip.export.tables import QGIS_VERSION
from gisslip.layer import Style


def _opt(parent: ET.Element, name: str, value: Any) -> ET.Element:
    return ET.SubElement(parent, "Option", name=name, type="QString", value=str(value))


def _colorramp_el(parent: ET.Element, style: Style, valid_range: Range | None) -> None:
    stops = ramp_stops(style, valid_range)
    ramp = ET.SubElement(parent, "colorramp", name="[source]", type="gradient")
    opts = ET.SubElement(ramp, "Option", type="Map")
    _opt(opts, "color1", qcolor(stops[0][1]))
    _opt(opts, "color2", qcolor(stops[-1][1]))
    _opt(opts, "discrete", "0")
    _opt(opts, "rampType", "gradient")
    _opt(opts, "stops", ":".join(f"{t:.4f};{qcolor(c)}" for t, c in stops[1:-1]))


def _symbol_el(parent: ET.Element, name: str, family: str, rgba: RGBA, style: Style) -> None:
    sym = ET.SubElement(parent, "symbol", type=family, name=name, alpha=fmt_number(style.opacity), clip_to_extent="1",
                        force_rhr="0")
    layer = ET.SubElement(sym, "layer", {"class": {"line": "SimpleLine", "fill": "SimpleFill",
                                                  "marker": "SimpleMarker"}[family]},
                          enabled="1", locked="0", opacity="1", mode="0", **{"pass": "0"})
    opts = ET.SubElement(layer, "Option", type="Map")
    colour = qcolor(rgba, 1.0)
    width = fmt_number(style.line_width)
    if family == "line":
        for k, v in (("line_color", colour), ("line_style", "solid"), ("line_width", width),
                     ("line_width_unit", "Pixel"), ("capstyle", "round"), ("joinstyle", "round")):
            _opt(opts, k, v)
    elif family == "fill":
        for k, v in (("color", colour), ("style", "solid"), ("outline_color", colour), ("outline_style", "solid"),
                     ("outline_width", width), ("outline_width_unit", "Pixel"), ("joinstyle", "round")):
            _opt(opts, k, v)
    else:
        for k, v in (("name", "circle"), ("color", colour), ("outline_color", "35,35,35,255"),
                     ("outline_style", "solid"), ("outline_width", "0.5"), ("outline_width_unit", "Pixel"),
                     ("size", fmt_number(max(4.0, 3.0 * style.line_width))), ("size_unit", "Pixel")):
            _opt(opts, k, v)


def _qgis_root() -> ET.Element:
    return ET.Element("qgis", version=QGIS_VERSION, styleCategories="Symbology")


def _qml_text(root: ET.Element) -> str:
    ET.indent(root)
    return "<!DOCTYPE qgis PUBLIC 'http://mrcc.com/qgis.dtd' 'SYSTEM'>\n" + ET.tostring(root, encoding="unicode") + "\n"


def vector_qml(style: Style, frame: Any, *, valid_range: tuple[float, float] | None = None) -> str:
    """A QGIS QML style for a feature table drawn with ``style``.

    An ``attribute`` with ``categories`` gives a categorised renderer, one with a
    ``colormap`` a graduated one (equal steps, or logarithmic with ``log``; the outer classes
    widened to the data so that every feature is drawn); otherwise a single symbol.
    Colours come from :meth:`Style.colorize`, the same as the viewer's.
    """
    family = geometry_family(frame)
    mode = vector_mode(style, frame)
    attr = str(style.attribute)  # used by the modes that have one
    root = _qgis_root()
    attrs = {"forceraster": "0", "symbollevels": "0", "enableorderby": "0", "referencescale": "-1"}
    symbols_parent: ET.Element
    if mode == "single":
        r = ET.SubElement(root, "renderer-v2", {"type": "singleSymbol", **attrs})
        symbols_parent = ET.SubElement(r, "symbols")
        _symbol_el(symbols_parent, "0", family, single_rgba(style.color), style)
    elif mode == "categorized":
        r = ET.SubElement(root, "renderer-v2", {"type": "categorizedSymbol", "attr": attr, **attrs})
        cats = ET.SubElement(r, "categories")
        symbols_parent = ET.SubElement(r, "symbols")
        for i, cat in enumerate(style.categories):
            ET.SubElement(cats, "category", render="true", symbol=str(i), value=str(cat.value), label=cat.label)
            _symbol_el(symbols_parent, str(i), family, single_rgba(cat.color), style)
        src = ET.SubElement(r, "source-symbol")
        _symbol_el(src, "0", family, single_rgba(style.color), style)
    else:
        r = ET.SubElement(root, "renderer-v2", {"type": "graduatedSymbol", "attr": attr,
                                                "graduatedMethod": "GraduatedColor", **attrs})
        ranges = ET.SubElement(r, "ranges")
        symbols_parent = ET.SubElement(r, "symbols")
        classes = graduated(style, valid_range, column_range(frame, style.attribute))
        for i, (lo, hi, label, colour) in enumerate(classes):
            ET.SubElement(ranges, "range", render="true", symbol=str(i), lower=repr(lo), upper=repr(hi), label=label)
            _symbol_el(symbols_parent, str(i), family, colour, style)
        src = ET.SubElement(r, "source-symbol")
        _symbol_el(src, "0", family, single_rgba(style.color), style)
        _colorramp_el(r, style, valid_range)
        ET.SubElement(r, "mode", name="log" if style.log else "equal")
    ET.SubElement(root, "layerOpacity").text = "1"
    ET.SubElement(root, "blendMode").text = "0"
    ET.SubElement(root, "featureBlendMode").text = "0"
    ET.SubElement(root, "layerGeometryType").text = {"marker": "0", "line": "1", "fill": "2"}[family]
    return _qml_text(root)


#: Colormaps drawn as QGIS's single-band grey renderer (the ortho image).
_GREY_COLORMAPS = ("gray", "grey", "Greys_r")


def raster_qml(style: Style, *, valid_range: tuple[float, float] | None = None, band: int = 1,
               data_range: tuple[float, float] | None = None) -> str:
    """A QGIS QML style for a single-band raster drawn with ``style``.

    ``categories`` give a paletted renderer, a grey ``colormap`` the single-band grey
    renderer, another ``colormap`` a pseudocolour ramp over ``style.range(valid_range)``
    (log-spaced stops with ``log``), no colormap grey too. With ``data_range`` the ramp's
    legend ends at the data's true minimum and maximum (the colours beyond the stretch are
    those of its ends, as QGIS draws them).
    """
    root = _qgis_root()
    pipe = ET.SubElement(root, "pipe")
    if style.categories:
        r = ET.SubElement(pipe, "rasterrenderer", type="paletted", band=str(band), opacity=fmt_number(style.opacity),
                          alphaBand="-1", nodataColor="")
        ET.SubElement(r, "rasterTransparency")
        pal = ET.SubElement(r, "colorPalette")
        for cat in style.categories:
            c = single_rgba(cat.color)
            ET.SubElement(pal, "paletteEntry", value=str(cat.value), color=hex_colour(c), alpha="255", label=cat.label)
    elif style.colormap is not None and style.colormap not in _GREY_COLORMAPS:
        lo, hi = style.range(valid_range)
        r = ET.SubElement(pipe, "rasterrenderer", type="singlebandpseudocolor", band=str(band),
                          opacity=fmt_number(style.opacity), alphaBand="-1", classificationMin=repr(lo),
                          classificationMax=repr(hi), nodataColor="")
        ET.SubElement(r, "rasterTransparency")
        _min_max_origin(r)
        shader = ET.SubElement(ET.SubElement(r, "rastershader"), "colorrampshader", colorRampType="INTERPOLATED",
                               classificationMode="1", clip="0", minimumValue=repr(lo), maximumValue=repr(hi),
                               labelPrecision="4")
        _colorramp_el(shader, style, valid_range)
        for v, c, label in _ramp_items(style, valid_range, data_range):
            ET.SubElement(shader, "item", alpha=str(int(c[3])), value=repr(float(v)), label=label, color=hex_colour(c))
    else:
        lo, hi = style.range(valid_range)
        r = ET.SubElement(pipe, "rasterrenderer", type="singlebandgray", grayBand=str(band), gradient="BlackToWhite",
                          opacity=fmt_number(style.opacity), alphaBand="-1", nodataColor="")
        ET.SubElement(r, "rasterTransparency")
        _min_max_origin(r)
        ce = ET.SubElement(r, "contrastEnhancement")
        ET.SubElement(ce, "minValue").text = repr(lo)
        ET.SubElement(ce, "maxValue").text = repr(hi)
        ET.SubElement(ce, "algorithm").text = "StretchToMinimumMaximum"
    ET.SubElement(pipe, "brightnesscontrast", brightness="0", contrast="0", gamma="1")
    ET.SubElement(pipe, "huesaturation", saturation="0", colorizeOn="0", colorizeRed="255", colorizeGreen="128",
                  colorizeBlue="128", colorizeStrength="100", grayscaleMode="0", invertColors="0")
    ET.SubElement(pipe, "rasterresampler", maxOversampling="2")
    ET.SubElement(root, "blendMode").text = "0"
    return _qml_text(root)


def _min_max_origin(renderer: ET.Element) -> None:
    # limits "None": the stored min/max are used as they are, not recomputed by QGIS
    mm = ET.SubElement(renderer, "minMaxOrigin")
    for k, v in (("limits", "None"), ("extent", "WholeRaster"), ("statAccuracy", "Estimated"),
                 ("cumulativeCutLower", "0.02"), ("cumulativeCutUpper", "0.98"), ("stdDevFactor", "2")):
        ET.SubElement(mm, k).text = v


def _ramp_items(style: Style, valid_range, data_range, n: int = 16) -> list[tuple[float, np.ndarray, str]]:
    """The colour ramp's items (value, rgba, label), extended to the data's true ends."""
    lo, hi = style.range(valid_range)
    values = value_at(np.linspace(0.0, 1.0, n), lo, hi, style.log)
    colours = style_rgba(style, values, valid_range)
    items = [(float(v), c, fmt_number(float(v))) for v, c in zip(values, colours, strict=True)]
    if data_range is not None and np.isfinite(data_range[0]) and data_range[0] < lo:
        items.insert(0, (float(data_range[0]), colours[0], f"{fmt_number(data_range[0])} (min)"))
    if data_range is not None and np.isfinite(data_range[1]) and data_range[1] > hi:
        items.append((float(data_range[1]), colours[-1], f"{fmt_number(data_range[1])} (max)"))
    return items
