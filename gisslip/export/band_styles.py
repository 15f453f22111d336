"""The style a coverage is drawn with: the band's own, stretched over its data or classed by its values."""

from __future__ import annotations

import re
from collections.abc import Sequence

from gisslip.export.coverages import Coverage, band_label, band_units
from gisslip.layer import Category, Style


def coverage_style(cov: Coverage) -> tuple[Style, tuple[float, float] | None]:
    """The style a coverage is drawn with, and the value range its colours span.

    The plugin's style of the band (the layer's style for band 1; later bands of a plugin
    without band styles keep its colormap), then: an integer coverage keeps the categories
    of the values it holds (a bit mask gets one class per combination of bits present,
    named from the band description), a continuous one stretches over the 2nd-98th
    percentiles of its valid cells (a fixed scale such as slip 0-100 % hides the variation
    of a scene that reads 5-40 %; the DTM's -9000..22000 m was one flat colour).
    """
    if cov.styled is None:
        cov.styled = _derive_band_style(cov)
    return cov.styled


def _derive_band_style(cov: Coverage) -> tuple[Style, tuple[float, float] | None]:
    layer = cov.layer
    own = layer.band_style(cov.band)
    label = band_label(layer, cov.band)
    style = own if own is not None else (layer.style if cov.band == 1 else layer.style.replace(label=label))
    if cov.dtype == "uint16":
        present = cov.values_present()
        known = {c.value: c for c in style.categories}
        if band_units(layer, cov.band) == "bitmask":
            cats = _bit_categories(present, label)
        elif known or not style.colormap:
            # the style's classes that occur, in legend order, then any other value the band holds
            cats = tuple([c for c in style.categories if c.value in present] +
                         [Category(v, str(v), _palette_colour(i)) for i, v in enumerate(present) if v not in known])
        else:
            cats = ()
        if cats:
            return style.replace(categories=cats, colormap=None), cov.value_range
    q = cov.percentiles()
    if q is None or not q[1] > q[0]:
        q = cov.value_range
    if q is None:
        return style, layer.valid_range
    lo, hi = q
    log = style.log and lo > 0
    return style.replace(vmin=lo, vmax=hi, log=log), (lo, hi)


_PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf",
            "#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173", "#3182bd", "#e6550d", "#31a354", "#756bb1")


def _palette_colour(i: int) -> str:
    return _PALETTE[i % len(_PALETTE)]


def _bit_names(description: str) -> dict[int, str]:
    """``{1: "DTM nodata", 2: "slope out of range", ...}`` from "Flags bit-mask (1 DTM nodata, 2 slope ...)"."""
    inner = description[description.find("(") + 1:description.rfind(")")] if "(" in description else ""
    return {int(m.group(1)): m.group(2).strip() for m in re.finditer(r"(\d+)\s+([^,;]+)", inner)}


def _bit_categories(values: Sequence[int], description: str) -> tuple[Category, ...]:
    """One class per flag value present, labelled with the bits it holds."""
    names = _bit_names(description)
    cats = []
    for i, v in enumerate(values):
        bits = [b for b in sorted(names) if v & b] if v else []
        rest = v & ~sum(bits)
        label = "0 no flag" if v == 0 else f"{v}: " + " + ".join([f"{b} {names[b]}" for b in bits] +
                                                                  ([f"bits {rest}"] if rest else []))
        cats.append(Category(v, label, "#f2f2f2" if v == 0 else _palette_colour(i)))
    return tuple(cats)


