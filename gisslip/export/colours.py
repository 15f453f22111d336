"""Colours and classes shared by the QML and SLD styles: the same colours as the viewer's."""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from typing import Any

import numpy as np

from gisslip.export.tables import N_CLASSES
from gisslip.layer import Style

#: A colour as its red, green, blue and alpha components, 0-255 (a row of :meth:`Style.colorize`).
RGBA = Sequence[int] | np.ndarray


def style_rgba(style: Style, values: Any, valid_range: tuple[float, float] | None = None) -> np.ndarray:
    """The colours of ``values`` in ``style``, one RGBA row each."""
    return style.colorize(np.asarray(values, float), valid_range=valid_range)


def hex_colour(c: RGBA) -> str:
    """``#rrggbb``."""
    return "#{:02x}{:02x}{:02x}".format(*(int(v) for v in c[:3]))


def qcolor(c: RGBA, alpha: float | None = None) -> str:
    """QGIS's ``r,g,b,a``; ``alpha`` (0-1) in place of the colour's own."""
    a = int(c[3]) if alpha is None else int(round(255 * alpha))
    return f"{int(c[0])},{int(c[1])},{int(c[2])},{a}"


def single_rgba(color: str) -> np.ndarray:
    """The RGBA of a colour name or ``#rrggbb``."""
    return Style(label="", color=color).colorize(np.array([0.0]))[0]


def fmt_number(v: float) -> str:
    """A number as a legend shows it (6 significant digits)."""
    return f"{v:.6g}"


def value_at(t: np.ndarray, lo: float, hi: float, log: bool) -> np.ndarray:
    """The values at fractions ``t`` of ``lo..hi``, in equal or logarithmic steps."""
    if log:
        lo, hi = max(lo, 1e-12), max(hi, 1e-12)
        return lo * (hi / lo) ** t
    return lo + t * (hi - lo)


Range = tuple[float, float]


def graduated(style: Style, valid_range: Range | None, data_range: Range | None,
              n: int = N_CLASSES) -> list[tuple[float, float, str, np.ndarray]]:
    """Classes (lower, upper, label, rgba) spanning the style's range, the ends widened to the data."""
    lo, hi = style.range(valid_range)
    if not hi > lo:
        hi = lo + 1.0
    edges = value_at(np.linspace(0.0, 1.0, n + 1), lo, hi, style.log)
    mids = np.sqrt(edges[:-1] * edges[1:]) if style.log else (edges[:-1] + edges[1:]) / 2
    colours = style_rgba(style, mids, valid_range)
    classes = []
    for i in range(n):
        lower, upper = float(edges[i]), float(edges[i + 1])
        if data_range is not None:
            if i == 0 and np.isfinite(data_range[0]):
                lower = min(lower, data_range[0])
            if i == n - 1 and np.isfinite(data_range[1]):
                upper = max(upper, data_range[1])
        # the label names the class's true bounds, the widened ends included
        classes.append((lower, upper, f"{fmt_number(lower)} - {fmt_number(upper)}", colours[i]))
    return classes


def ramp_stops(style: Style, valid_range: Range | None, n: int = 11) -> list[tuple[float, np.ndarray]]:
    """``n`` stops (fraction, rgba) of the style's colour ramp."""
    lo, hi = style.range(valid_range)
    t = np.linspace(0.0, 1.0, n)
    return list(zip(t, style_rgba(style, value_at(t, lo, hi, style.log), valid_range), strict=True))


def geometry_family(frame: Any) -> str:
    """QGIS's symbol family of a frame's geometries: ``marker``, ``line`` (also for mixed) or ``fill``."""
    if not hasattr(frame, "geometry") or len(frame) == 0:
        return "line"
    types = set(frame.geometry.geom_type.dropna().unique())
    if types and all("Polygon" in t for t in types):
        return "fill"
    if types and all("Point" in t for t in types):
        return "marker"
    return "line"


def column_range(frame: Any, column: str | None) -> Range | None:
    """(min, max) of a numeric column's finite values, None without any."""
    if column is None or column not in getattr(frame, "columns", ()):
        return None
    with contextlib.suppress(TypeError, ValueError):
        v = np.asarray(frame[column], dtype=float)
        v = v[np.isfinite(v)]
        if v.size:
            return float(v.min()), float(v.max())
    return None


def vector_mode(style: Style, frame: Any) -> str:
    """How a feature table is drawn: ``single``, ``categorized`` or ``graduated``."""
    attr = style.attribute
    if attr is None or attr not in getattr(frame, "columns", ()):
        return "single"
    if style.categories:
        return "categorized"
    if style.colormap is not None and column_range(frame, attr) is not None:
        return "graduated"
    return "single"

