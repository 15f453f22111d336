"""SLD 1.1 styles with the rules and colours of the QML ones."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from types import MappingProxyType
from typing import Any

import numpy as np

from gisslip.export.colours import (
    RGBA,
    column_range,
    fmt_number,
    geometry_family,
    graduated,
    hex_colour,
    single_rgba,
    style_rgba,
    value_at,
    vector_mode,
)
from gisslip.layer import Style

_SLD_NS = MappingProxyType({"": "http://www.opengis.net/sld", "ogc": "http://www.opengis.net/ogc", "se": "http://www.opengis.net/se",
           "xlink": "http://www.w3.org/1999/xlink", "xsi": "http://www.w3.org/2001/XMLSchema-instance"})


def _sld_root(name: str) -> tuple[ET.Element, ET.Element]:
    root = ET.Element("StyledLayerDescriptor", {
        "xmlns": _SLD_NS[""], "xmlns:ogc": _SLD_NS["ogc"], "xmlns:se": _SLD_NS["se"], "xmlns:xlink": _SLD_NS["xlink"],
        "xmlns:xsi": _SLD_NS["xsi"], "version": "1.1.0",
        "xsi:schemaLocation": "http://www.opengis.net/sld http://schemas.opengis.net/sld/1.1.0/StyledLayerDescriptor.xsd"})
    nl = ET.SubElement(root, "NamedLayer")
    ET.SubElement(nl, "se:Name").text = name
    us = ET.SubElement(nl, "UserStyle")
    ET.SubElement(us, "se:Name").text = name
    return root, us


def _sld_param(parent: ET.Element, name: str, value: Any) -> None:
    ET.SubElement(parent, "se:SvgParameter", name=name).text = str(value)


def _sld_symbolizer(rule: ET.Element, family: str, rgba: RGBA, style: Style) -> None:
    colour = hex_colour(rgba)
    if family == "line":
        s = ET.SubElement(ET.SubElement(rule, "se:LineSymbolizer"), "se:Stroke")
        _sld_param(s, "stroke", colour)
        _sld_param(s, "stroke-width", fmt_number(style.line_width))
        _sld_param(s, "stroke-opacity", fmt_number(style.opacity))
    elif family == "fill":
        ps = ET.SubElement(rule, "se:PolygonSymbolizer")
        f = ET.SubElement(ps, "se:Fill")
        _sld_param(f, "fill", colour)
        _sld_param(f, "fill-opacity", fmt_number(style.opacity))
        s = ET.SubElement(ps, "se:Stroke")
        _sld_param(s, "stroke", colour)
        _sld_param(s, "stroke-width", fmt_number(style.line_width))
    else:
        g = ET.SubElement(ET.SubElement(rule, "se:PointSymbolizer"), "se:Graphic")
        m = ET.SubElement(g, "se:Mark")
        ET.SubElement(m, "se:WellKnownName").text = "circle"
        _sld_param(ET.SubElement(m, "se:Fill"), "fill", colour)
        ET.SubElement(g, "se:Size").text = fmt_number(max(4.0, 3.0 * style.line_width))


def _sld_rule(fts: ET.Element, label: str) -> ET.Element:
    rule = ET.SubElement(fts, "se:Rule")
    ET.SubElement(rule, "se:Name").text = label
    ET.SubElement(ET.SubElement(rule, "se:Description"), "se:Title").text = label
    return rule


def _sld_compare(parent: ET.Element, op: str, attr: str, value: Any) -> None:
    c = ET.SubElement(parent, f"ogc:{op}")
    ET.SubElement(c, "ogc:PropertyName").text = attr
    ET.SubElement(c, "ogc:Literal").text = str(value)


def _sld_text(root: ET.Element) -> str:
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def vector_sld(style: Style, frame: Any, name: str, *, valid_range: tuple[float, float] | None = None) -> str:
    """An SLD 1.1 document with the same rules as :func:`vector_qml`."""
    family = geometry_family(frame)
    mode = vector_mode(style, frame)
    attr = str(style.attribute)  # used by the modes that have one
    root, us = _sld_root(name)
    fts = ET.SubElement(us, "se:FeatureTypeStyle")
    if mode == "single":
        _sld_symbolizer(_sld_rule(fts, style.label), family, single_rgba(style.color), style)
    elif mode == "categorized":
        for cat in style.categories:
            rule = _sld_rule(fts, cat.label)
            _sld_compare(ET.SubElement(rule, "ogc:Filter"), "PropertyIsEqualTo", attr, cat.value)
            _sld_symbolizer(rule, family, single_rgba(cat.color), style)
    else:
        for lo, hi, label, colour in graduated(style, valid_range, column_range(frame, style.attribute)):
            rule = _sld_rule(fts, label)
            both = ET.SubElement(ET.SubElement(rule, "ogc:Filter"), "ogc:And")
            _sld_compare(both, "PropertyIsGreaterThanOrEqualTo", attr, repr(lo))
            _sld_compare(both, "PropertyIsLessThanOrEqualTo", attr, repr(hi))
            _sld_symbolizer(rule, family, colour, style)
    return _sld_text(root)


def raster_sld(style: Style, name: str, *, valid_range: tuple[float, float] | None = None) -> str:
    """An SLD 1.1 raster symbolizer with the colours of :func:`raster_qml`."""
    root, us = _sld_root(name)
    rule = _sld_rule(ET.SubElement(us, "se:CoverageStyle"), style.label)
    rs = ET.SubElement(rule, "se:RasterSymbolizer")
    ET.SubElement(rs, "se:Opacity").text = fmt_number(style.opacity)
    cmap = ET.SubElement(rs, "se:ColorMap")
    if style.categories:
        cats = sorted(style.categories, key=lambda c: c.value)
        cz = ET.SubElement(cmap, "se:Categorize", fallbackValue="#000000")
        ET.SubElement(cz, "se:LookupValue").text = "Rasterdata"
        for i, cat in enumerate(cats):
            ET.SubElement(cz, "se:Value").text = hex_colour(single_rgba(cat.color))
            if i + 1 < len(cats):
                ET.SubElement(cz, "se:Threshold").text = fmt_number((cat.value + cats[i + 1].value) / 2)
    else:
        lo, hi = style.range(valid_range)
        ip = ET.SubElement(cmap, "se:Interpolate", fallbackValue="#000000")
        ET.SubElement(ip, "se:LookupValue").text = "Rasterdata"
        if style.colormap is None:
            points = [(lo, single_rgba("#000000")), (hi, single_rgba("#ffffff"))]
        else:
            values = value_at(np.linspace(0.0, 1.0, 16), lo, hi, style.log)
            points = list(zip(values, style_rgba(style, values, valid_range), strict=True))
        for v, c in points:
            pt = ET.SubElement(ip, "se:InterpolationPoint")
            ET.SubElement(pt, "se:Data").text = repr(float(v))
            ET.SubElement(pt, "se:Value").text = hex_colour(c)
    return _sld_text(root)


