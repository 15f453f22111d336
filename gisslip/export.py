"""Export a run or a scene for GIS tools: one GeoPackage, GeoTIFF/COG rasters, GeoJSON for web maps.

The GeoPackage (:func:`export_run`, :func:`export_scene`, :func:`export_layers`) holds

* every vector layer as a feature table (geometry column ``geom``), every table layer
  (no geometry) as an attributes table, plus extra tables such as the ``sites`` summary;
* every raster band as its own tiled gridded coverage (the GeoPackage 2D gridded coverage
  extension; a coverage is single band, so a 5-band risk map is 5 tables): floating point
  bands as Float32 TIFF tiles, integer quantities (``uint8``/``uint16`` bands, and bands in
  integer units such as the risk map's expert index and flag bits) as 16-bit PNG tiles,
  nodata in ``gpkg_2d_gridded_coverage_ancillary.data_null``, each band's own units in its
  ``uom``, overviews as lower zoom levels for large rasters;
* the Mars CRS as WKT2 in ``gpkg_spatial_ref_sys.definition_12_063`` (the ``gpkg_crs_wkt``
  extension, ``CRS_WKT_EXTENSION=YES``) beside the WKT1 ``definition``; the IAU authority
  code may not survive, the definition does (compare with :func:`gisslip.crs.same_crs`);
* a default QGIS style per table in ``layer_styles`` (QML and SLD made from each layer's
  :class:`~gisslip.layer.Style`; continuous rasters stretched over the data's 2nd-98th
  percentiles, integer ones as labelled classes);
* a QGIS project (``qgis_projects``, see :mod:`gisslip.qgis_project`) with every layer
  styled in groups, for QGIS versions (before about 3.34) that ignore raster styles in
  ``layer_styles``;
* ids as integers in every table (joins match), and a run layer that keeps only some of
  the scene's features (the matched drives) completed with the others;
* run metadata (gisslip version, model parameters, inputs and their SHA-256) in
  ``gpkg_metadata`` / ``gpkg_metadata_reference`` (the GeoPackage metadata extension), as
  JSON: one ``geopackage``-scope record and one ``table``-scope record per table.

Table names are the layer names (as in ``scene.toml`` and ``run.json``) made SQL-safe
(lower case, ``[a-z0-9_]``); a raster of several bands gives ``<layer>_<band description>``
tables. See ``docs/export.md``.

Only the layer protocol is used (``kind``, ``style``, ``units``, ``valid_range``, ``crs``,
``read``/``data``, ``sample``, ``transform``, ``nodata``, ``descriptions``, and where a
plugin has them ``band_style``, ``band_units``, ``id_column``): no layer kind is
special-cased. The file is a GeoPackage 1.3, which GDAL 3.6 and QGIS 3.22 read without a
warning.

Writes are atomic: each file is built in a hidden temporary beside its target, named
``.<target name>.<random>.<pid>.part<suffix>``, fsynced and renamed over the target. A
failure (or Ctrl-C / SIGTERM in the CLI) removes the temporary; a SIGKILL cannot, so every
export first removes the temporaries of its target left by processes that no longer run.
An earlier file is never touched until the rename.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import glob as _glob
import hashlib
import json
import math
import os
import re
import sqlite3
import time
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from pyproj import CRS

from gisslip._atomic import atomic_path, clean_stale_temporaries
from gisslip.crs import GEOGRAPHIC, ensure_mars
from gisslip.errors import GisslipError, InputError
from gisslip.layer import Category, Layer, LayerKind, Style
from gisslip.overwrite import input_file, refuse_overwrite, same_file
from gisslip.qgis_project import ProjectLayer, VectorJoin, project_qgz, project_xml, write_project_table

__all__ = [
    "export_run",
    "export_scene",
    "export_layers",
    "export_rasters",
    "export_geojson",
    "sites_summary",
    "vector_qml",
    "raster_qml",
    "vector_sld",
    "raster_sld",
    "table_name",
    "clean_stale_temporaries",
    "sha256_file",
    "ExportResult",
    "ExportedTable",
    "DEFAULT_GPKG_NAME",
    "LAYER_STYLES_TABLE",
    "SITES_TABLE",
    "TRAINING_TABLE",
    "RUN_METADATA_URI",
    "TABLE_METADATA_URI",
    "TILE_SIZE",
    "OVERVIEW_MIN_SIZE",
]

#: Name of the run GeoPackage inside a run folder (``gisslip export RUN_DIR`` without ``-o``).
DEFAULT_GPKG_NAME = "gisslip_run.gpkg"
#: The table QGIS reads default styles from.
LAYER_STYLES_TABLE = "layer_styles"
#: Per-site summary of the drives / training table.
SITES_TABLE = "sites"
#: The slip-model training table, when the run recorded one.
TRAINING_TABLE = "training_table"
#: ``md_standard_uri`` of the run record and of the per-table records in ``gpkg_metadata``.
RUN_METADATA_URI = "urn:gisslip:metadata:run:1"
TABLE_METADATA_URI = "urn:gisslip:metadata:table:1"
#: Tile size of the gridded coverages, pixels.
TILE_SIZE = 256
#: DEFLATE level of the 16-bit PNG tiles of integer coverages (class and flag maps compress
#: well at any level; 1 is several times faster than GDAL's default 6).
PNG_ZLEVEL = 1
#: Rasters whose longer side exceeds this many cells get coverage overviews.
OVERVIEW_MIN_SIZE = 2048
#: QGIS version written into QML documents (the format is read by QGIS 3.x).
QGIS_VERSION = "3.22.16-Białowieża"
#: GeoPackage version written: 1.3 is read without a warning by GDAL 3.6 and QGIS 3.22 (1.4 is not).
GPKG_VERSION = "1.3"
_GEOMETRY_COLUMN = "geom"
_RESERVED = ("gpkg_", "rtree_", "sqlite_")
_N_CLASSES = 8
# Each coverage's tile ids start at its own multiple of 2^32: GDAL 3.6 takes a coverage's
# min/max from gpkg_2d_gridded_tile_ancillary rows matched by tpudt_id alone, not by
# tpudt_name, so with every tile table numbered from 1 gdalinfo reported the DTM's maximum
# as the TI raster's. Overview tiles GDAL adds later continue each table's own range.
_TILE_ID_BLOCK = 1 << 32


# ----------------------------------------------------------------------------------------
# Results
# ----------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class ExportedTable:
    """One table of an exported GeoPackage.

    Attributes
    ----------
    name : str
        Table name in the GeoPackage.
    layer : str
        Source layer (or extra table) name.
    data_type : str
        ``gpkg_contents.data_type``: ``"features"``, ``"attributes"`` or ``"2d-gridded-coverage"``.
    band : int or None
        Raster band (1-based) of a coverage.
    rows : int
        Features or rows; for a coverage, raster rows x columns.
    """

    name: str
    layer: str
    data_type: str
    band: int | None = None
    rows: int = 0

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class ExportResult:
    """What an export wrote: the GeoPackage, its tables, side files and the time taken (s)."""

    path: Path
    tables: tuple[ExportedTable, ...]
    seconds: float
    files: tuple[Path, ...] = ()

    def table(self, name: str) -> ExportedTable:
        for t in self.tables:
            if t.name == name:
                return t
        raise KeyError(name)

    @property
    def names(self) -> list[str]:
        return [t.name for t in self.tables]


# ----------------------------------------------------------------------------------------
# Atomic files and stale temporaries
# ----------------------------------------------------------------------------------------
def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def _atomic(target: str | os.PathLike[str]) -> Iterator[Path]:
    """:func:`gisslip._atomic.atomic_path`, removing the side files SQLite and GDAL keep beside the temporary."""
    target = Path(target)
    with atomic_path(target) as tmp:
        try:
            yield tmp
        finally:
            for side in tmp.parent.glob(_glob.escape(tmp.name) + "?*"):  # -journal, .partial_tiles.db
                with contextlib.suppress(FileNotFoundError):
                    side.unlink()
    _fsync_dir(target.parent)


# ----------------------------------------------------------------------------------------
# Table names
# ----------------------------------------------------------------------------------------
def _slug(text: str) -> str:
    s = re.sub(r"[^a-z0-9]+", "_", str(text).lower()).strip("_")
    return s


def table_name(layer_name: str, band_description: str | None = None, band: int | None = None) -> str:
    """The GeoPackage table name of a layer, or of one band of a multi-band raster.

    Examples
    --------
    >>> table_name("Risk map", "Expected slip (%)")
    'risk_map_expected_slip'
    >>> table_name("slip_risk", "Flags bit-mask (1 DTM nodata, 2 slope out of range)")
    'slip_risk_flags_bit_mask'
    >>> table_name("risk", None, 3)
    'risk_band3'
    >>> table_name("3d")
    't_3d'
    """
    base = _slug(layer_name) or "layer"
    if band is not None or band_description:
        # the description's head names the band; a parenthetical (units, flag bits) would only lengthen it
        suffix = _slug(re.split(r"[(:;]", band_description or "")[0]) or f"band{band}"
        base = f"{base}_{suffix}"
    if base[0].isdigit() or base.startswith(_RESERVED) or base == LAYER_STYLES_TABLE:
        base = f"t_{base}"
    return base


@dataclasses.dataclass(frozen=True)
class _Planned:
    name: str
    layer_name: str
    layer: Any  # a Layer, or a DataFrame / GeoDataFrame for extra tables
    band: int | None = None
    style: Style | None = None


def _plan(layers: Mapping[str, Layer], tables: Mapping[str, Any], names: Mapping[str, str]) -> list[_Planned]:
    plan: list[_Planned] = []
    for lname, layer in layers.items():
        base = names.get(lname)
        if layer.kind is LayerKind.RASTER:
            count = int(layer.count)
            # a band's short name (NAME tag) when it has one, else its description
            desc = [layer.band_name(b) or d for b, d in enumerate(layer.descriptions, 1)] + [None] * count
            for b in range(1, count + 1):
                if count == 1:
                    name = base or table_name(lname)
                else:
                    name = f"{base}_{_slug(desc[b - 1] or '') or f'band{b}'}" if base else table_name(lname, desc[b - 1], b)
                plan.append(_Planned(name, lname, layer, b, layer.style))
        else:
            plan.append(_Planned(base or table_name(lname), lname, layer, None, layer.style))
    for tname, frame in tables.items():
        style = None
        if isinstance(frame, tuple):
            frame, style = frame
        plan.append(_Planned(names.get(tname) or table_name(tname), tname, frame, None, style))
    seen: dict[str, str] = {}
    for p in plan:
        if p.name in seen:
            raise InputError(f"layers {seen[p.name]!r} and {p.layer_name!r} both map to table {p.name!r}; "
                             "rename one, or give table_names", source="export")
        seen[p.name] = p.layer_name
    return plan


# ----------------------------------------------------------------------------------------
# Colours and styles (QML for QGIS, SLD 1.1)
# ----------------------------------------------------------------------------------------
def _rgba(style: Style, values: Any, valid_range=None) -> np.ndarray:
    return style.colorize(np.asarray(values, float), valid_range=valid_range)


def _hex(c: Sequence[int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*(int(v) for v in c[:3]))


def _qcolor(c: Sequence[int], alpha: float | None = None) -> str:
    a = int(c[3]) if alpha is None else int(round(255 * alpha))
    return f"{int(c[0])},{int(c[1])},{int(c[2])},{a}"


def _single_rgba(color: str) -> np.ndarray:
    return Style(label="", color=color).colorize(np.array([0.0]))[0]


def _fmt(v: float) -> str:
    return f"{v:.6g}"


def _value_at(t: np.ndarray, lo: float, hi: float, log: bool) -> np.ndarray:
    if log:
        lo, hi = max(lo, 1e-12), max(hi, 1e-12)
        return lo * (hi / lo) ** t
    return lo + t * (hi - lo)


def _graduated(style: Style, valid_range, data_range: tuple[float, float] | None, n: int = _N_CLASSES):
    """Classes (lower, upper, label, rgba) spanning the style's range, the ends widened to the data."""
    lo, hi = style.range(valid_range)
    if not hi > lo:
        hi = lo + 1.0
    edges = _value_at(np.linspace(0.0, 1.0, n + 1), lo, hi, style.log)
    mids = np.sqrt(edges[:-1] * edges[1:]) if style.log else (edges[:-1] + edges[1:]) / 2
    colours = _rgba(style, mids, valid_range)
    classes = []
    for i in range(n):
        lower, upper = float(edges[i]), float(edges[i + 1])
        if data_range is not None:
            if i == 0 and np.isfinite(data_range[0]):
                lower = min(lower, data_range[0])
            if i == n - 1 and np.isfinite(data_range[1]):
                upper = max(upper, data_range[1])
        # the label names the class's true bounds, the widened ends included
        classes.append((lower, upper, f"{_fmt(lower)} - {_fmt(upper)}", colours[i]))
    return classes


def _ramp_stops(style: Style, valid_range, n: int = 11) -> list[tuple[float, np.ndarray]]:
    lo, hi = style.range(valid_range)
    t = np.linspace(0.0, 1.0, n)
    return list(zip(t, _rgba(style, _value_at(t, lo, hi, style.log), valid_range)))


def _opt(parent: ET.Element, name: str, value: Any) -> ET.Element:
    return ET.SubElement(parent, "Option", name=name, type="QString", value=str(value))


def _colorramp_el(parent: ET.Element, style: Style, valid_range) -> None:
    stops = _ramp_stops(style, valid_range)
    ramp = ET.SubElement(parent, "colorramp", name="[source]", type="gradient")
    opts = ET.SubElement(ramp, "Option", type="Map")
    _opt(opts, "color1", _qcolor(stops[0][1]))
    _opt(opts, "color2", _qcolor(stops[-1][1]))
    _opt(opts, "discrete", "0")
    _opt(opts, "rampType", "gradient")
    _opt(opts, "stops", ":".join(f"{t:.4f};{_qcolor(c)}" for t, c in stops[1:-1]))


def _geometry_family(frame) -> str:
    if not hasattr(frame, "geometry") or len(frame) == 0:
        return "line"
    types = set(frame.geometry.geom_type.dropna().unique())
    if types and all("Polygon" in t for t in types):
        return "fill"
    if types and all("Point" in t for t in types):
        return "marker"
    return "line"


def _symbol_el(parent: ET.Element, name: str, family: str, rgba: Sequence[int], style: Style) -> None:
    sym = ET.SubElement(parent, "symbol", type=family, name=name, alpha=_fmt(style.opacity), clip_to_extent="1",
                        force_rhr="0")
    layer = ET.SubElement(sym, "layer", {"class": {"line": "SimpleLine", "fill": "SimpleFill",
                                                  "marker": "SimpleMarker"}[family]},
                          enabled="1", locked="0", opacity="1", mode="0", **{"pass": "0"})
    opts = ET.SubElement(layer, "Option", type="Map")
    colour = _qcolor(rgba, 1.0)
    width = _fmt(style.line_width)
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
                     ("size", _fmt(max(4.0, 3.0 * style.line_width))), ("size_unit", "Pixel")):
            _opt(opts, k, v)


def _qgis_root() -> ET.Element:
    return ET.Element("qgis", version=QGIS_VERSION, styleCategories="Symbology")


def _qml_text(root: ET.Element) -> str:
    ET.indent(root)
    return "<!DOCTYPE qgis PUBLIC 'http://mrcc.com/qgis.dtd' 'SYSTEM'>\n" + ET.tostring(root, encoding="unicode") + "\n"


def _column_range(frame, column: str) -> tuple[float, float] | None:
    if column is None or column not in getattr(frame, "columns", ()):
        return None
    with contextlib.suppress(TypeError, ValueError):
        v = np.asarray(frame[column], dtype=float)
        v = v[np.isfinite(v)]
        if v.size:
            return float(v.min()), float(v.max())
    return None


def _vector_mode(style: Style, frame) -> str:
    attr = style.attribute
    if attr is None or attr not in getattr(frame, "columns", ()):
        return "single"
    if style.categories:
        return "categorized"
    if style.colormap is not None and _column_range(frame, attr) is not None:
        return "graduated"
    return "single"


def vector_qml(style: Style, frame, *, valid_range: tuple[float, float] | None = None) -> str:
    """A QGIS QML style for a feature table drawn with ``style``.

    An ``attribute`` with ``categories`` gives a categorised renderer, one with a
    ``colormap`` a graduated one (equal steps, or logarithmic with ``log``; the outer classes
    widened to the data so that every feature is drawn); otherwise a single symbol.
    Colours come from :meth:`Style.colorize`, the same as the viewer's.
    """
    family = _geometry_family(frame)
    mode = _vector_mode(style, frame)
    root = _qgis_root()
    attrs = {"forceraster": "0", "symbollevels": "0", "enableorderby": "0", "referencescale": "-1"}
    symbols_parent: ET.Element
    if mode == "single":
        r = ET.SubElement(root, "renderer-v2", type="singleSymbol", **attrs)
        symbols_parent = ET.SubElement(r, "symbols")
        _symbol_el(symbols_parent, "0", family, _single_rgba(style.color), style)
    elif mode == "categorized":
        r = ET.SubElement(root, "renderer-v2", type="categorizedSymbol", attr=style.attribute, **attrs)
        cats = ET.SubElement(r, "categories")
        symbols_parent = ET.SubElement(r, "symbols")
        for i, cat in enumerate(style.categories):
            ET.SubElement(cats, "category", render="true", symbol=str(i), value=str(cat.value), label=cat.label)
            _symbol_el(symbols_parent, str(i), family, _single_rgba(cat.color), style)
        src = ET.SubElement(r, "source-symbol")
        _symbol_el(src, "0", family, _single_rgba(style.color), style)
    else:
        r = ET.SubElement(root, "renderer-v2", type="graduatedSymbol", attr=style.attribute,
                          graduatedMethod="GraduatedColor", **attrs)
        ranges = ET.SubElement(r, "ranges")
        symbols_parent = ET.SubElement(r, "symbols")
        for i, (lo, hi, label, rgba) in enumerate(_graduated(style, valid_range, _column_range(frame, style.attribute))):
            ET.SubElement(ranges, "range", render="true", symbol=str(i), lower=repr(lo), upper=repr(hi), label=label)
            _symbol_el(symbols_parent, str(i), family, rgba, style)
        src = ET.SubElement(r, "source-symbol")
        _symbol_el(src, "0", family, _single_rgba(style.color), style)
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
        r = ET.SubElement(pipe, "rasterrenderer", type="paletted", band=str(band), opacity=_fmt(style.opacity),
                          alphaBand="-1", nodataColor="")
        ET.SubElement(r, "rasterTransparency")
        pal = ET.SubElement(r, "colorPalette")
        for cat in style.categories:
            c = _single_rgba(cat.color)
            ET.SubElement(pal, "paletteEntry", value=str(cat.value), color=_hex(c), alpha="255", label=cat.label)
    elif style.colormap is not None and style.colormap not in _GREY_COLORMAPS:
        lo, hi = style.range(valid_range)
        r = ET.SubElement(pipe, "rasterrenderer", type="singlebandpseudocolor", band=str(band),
                          opacity=_fmt(style.opacity), alphaBand="-1", classificationMin=repr(lo),
                          classificationMax=repr(hi), nodataColor="")
        ET.SubElement(r, "rasterTransparency")
        _min_max_origin(r)
        shader = ET.SubElement(ET.SubElement(r, "rastershader"), "colorrampshader", colorRampType="INTERPOLATED",
                               classificationMode="1", clip="0", minimumValue=repr(lo), maximumValue=repr(hi),
                               labelPrecision="4")
        _colorramp_el(shader, style, valid_range)
        for v, c, label in _ramp_items(style, valid_range, data_range):
            ET.SubElement(shader, "item", alpha=str(int(c[3])), value=repr(float(v)), label=label, color=_hex(c))
    else:
        lo, hi = style.range(valid_range)
        r = ET.SubElement(pipe, "rasterrenderer", type="singlebandgray", grayBand=str(band), gradient="BlackToWhite",
                          opacity=_fmt(style.opacity), alphaBand="-1", nodataColor="")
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
    values = _value_at(np.linspace(0.0, 1.0, n), lo, hi, style.log)
    colours = _rgba(style, values, valid_range)
    items = [(float(v), c, _fmt(float(v))) for v, c in zip(values, colours)]
    if data_range is not None and np.isfinite(data_range[0]) and data_range[0] < lo:
        items.insert(0, (float(data_range[0]), colours[0], f"{_fmt(data_range[0])} (min)"))
    if data_range is not None and np.isfinite(data_range[1]) and data_range[1] > hi:
        items.append((float(data_range[1]), colours[-1], f"{_fmt(data_range[1])} (max)"))
    return items


_SLD_NS = {"": "http://www.opengis.net/sld", "ogc": "http://www.opengis.net/ogc", "se": "http://www.opengis.net/se",
           "xlink": "http://www.w3.org/1999/xlink", "xsi": "http://www.w3.org/2001/XMLSchema-instance"}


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


def _sld_symbolizer(rule: ET.Element, family: str, rgba: Sequence[int], style: Style) -> None:
    colour = _hex(rgba)
    if family == "line":
        s = ET.SubElement(ET.SubElement(rule, "se:LineSymbolizer"), "se:Stroke")
        _sld_param(s, "stroke", colour)
        _sld_param(s, "stroke-width", _fmt(style.line_width))
        _sld_param(s, "stroke-opacity", _fmt(style.opacity))
    elif family == "fill":
        ps = ET.SubElement(rule, "se:PolygonSymbolizer")
        f = ET.SubElement(ps, "se:Fill")
        _sld_param(f, "fill", colour)
        _sld_param(f, "fill-opacity", _fmt(style.opacity))
        s = ET.SubElement(ps, "se:Stroke")
        _sld_param(s, "stroke", colour)
        _sld_param(s, "stroke-width", _fmt(style.line_width))
    else:
        g = ET.SubElement(ET.SubElement(rule, "se:PointSymbolizer"), "se:Graphic")
        m = ET.SubElement(g, "se:Mark")
        ET.SubElement(m, "se:WellKnownName").text = "circle"
        _sld_param(ET.SubElement(m, "se:Fill"), "fill", colour)
        ET.SubElement(g, "se:Size").text = _fmt(max(4.0, 3.0 * style.line_width))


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


def vector_sld(style: Style, frame, name: str, *, valid_range: tuple[float, float] | None = None) -> str:
    """An SLD 1.1 document with the same rules as :func:`vector_qml`."""
    family = _geometry_family(frame)
    mode = _vector_mode(style, frame)
    root, us = _sld_root(name)
    fts = ET.SubElement(us, "se:FeatureTypeStyle")
    if mode == "single":
        _sld_symbolizer(_sld_rule(fts, style.label), family, _single_rgba(style.color), style)
    elif mode == "categorized":
        for cat in style.categories:
            rule = _sld_rule(fts, cat.label)
            _sld_compare(ET.SubElement(rule, "ogc:Filter"), "PropertyIsEqualTo", style.attribute, cat.value)
            _sld_symbolizer(rule, family, _single_rgba(cat.color), style)
    else:
        for lo, hi, label, rgba in _graduated(style, valid_range, _column_range(frame, style.attribute)):
            rule = _sld_rule(fts, label)
            both = ET.SubElement(ET.SubElement(rule, "ogc:Filter"), "ogc:And")
            _sld_compare(both, "PropertyIsGreaterThanOrEqualTo", style.attribute, repr(lo))
            _sld_compare(both, "PropertyIsLessThanOrEqualTo", style.attribute, repr(hi))
            _sld_symbolizer(rule, family, rgba, style)
    return _sld_text(root)


def raster_sld(style: Style, name: str, *, valid_range: tuple[float, float] | None = None) -> str:
    """An SLD 1.1 raster symbolizer with the colours of :func:`raster_qml`."""
    root, us = _sld_root(name)
    rule = _sld_rule(ET.SubElement(us, "se:CoverageStyle"), style.label)
    rs = ET.SubElement(rule, "se:RasterSymbolizer")
    ET.SubElement(rs, "se:Opacity").text = _fmt(style.opacity)
    cmap = ET.SubElement(rs, "se:ColorMap")
    if style.categories:
        cats = sorted(style.categories, key=lambda c: c.value)
        cz = ET.SubElement(cmap, "se:Categorize", fallbackValue="#000000")
        ET.SubElement(cz, "se:LookupValue").text = "Rasterdata"
        for i, cat in enumerate(cats):
            ET.SubElement(cz, "se:Value").text = _hex(_single_rgba(cat.color))
            if i + 1 < len(cats):
                ET.SubElement(cz, "se:Threshold").text = _fmt((cat.value + cats[i + 1].value) / 2)
    else:
        lo, hi = style.range(valid_range)
        ip = ET.SubElement(cmap, "se:Interpolate", fallbackValue="#000000")
        ET.SubElement(ip, "se:LookupValue").text = "Rasterdata"
        if style.colormap is None:
            points = [(lo, _single_rgba("#000000")), (hi, _single_rgba("#ffffff"))]
        else:
            values = _value_at(np.linspace(0.0, 1.0, 16), lo, hi, style.log)
            points = list(zip(values, _rgba(style, values, valid_range)))
        for v, c in points:
            pt = ET.SubElement(ip, "se:InterpolationPoint")
            ET.SubElement(pt, "se:Data").text = repr(float(v))
            ET.SubElement(pt, "se:Value").text = _hex(c)
    return _sld_text(root)


# ----------------------------------------------------------------------------------------
# Hashes and metadata
# ----------------------------------------------------------------------------------------
def sha256_file(path: str | os.PathLike[str], *, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a file, read in chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(chunk), b""):
            h.update(block)
    return h.hexdigest()


def _inputs_record(inputs: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for key, path in inputs.items():
        p = Path(path)
        if p.is_file():
            out[key] = {"path": str(p.resolve()), "bytes": p.stat().st_size, "sha256": sha256_file(p)}
        elif p.is_dir():  # a multi-file source (a shapefile folder, say): hash each file
            files = sorted(f for f in p.rglob("*") if f.is_file())
            out[key] = {"path": str(p.resolve()), "files": {str(f.relative_to(p)): sha256_file(f) for f in files}}
    return out


def _software() -> dict[str, str]:
    import pyogrio
    import pyproj
    import rasterio

    from gisslip import __version__

    return {"gisslip": __version__, "rasterio": rasterio.__version__, "gdal_raster": rasterio.__gdal_version__,
            "pyogrio": pyogrio.__version__, "gdal_vector": pyogrio.__gdal_version_string__,
            "pyproj": pyproj.__version__, "proj": pyproj.proj_version_str}


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, np.ndarray):
        return _nan_to_none(obj.tolist())
    return str(obj)


def _nan_to_none(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {str(k): _nan_to_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_nan_to_none(v) for v in obj]
    return obj


def _dumps(obj: Any) -> str:
    """Strict JSON (NaN and infinities become null)."""
    return json.dumps(_nan_to_none(obj), indent=1, default=_json_default, allow_nan=False)


# ----------------------------------------------------------------------------------------
# Sites summary
# ----------------------------------------------------------------------------------------
def sites_summary(table, *, site: str = "site", locations=None):
    """One row per site: counts, sols, slope and slip extremes, median TIs (the paper's Table I).

    Parameters
    ----------
    table : pandas.DataFrame
        Drives or a training table with a ``site`` column; ``sol``, ``slope_deg`` (deg),
        ``slip_pct`` (%), ``ti_gts``/``ti_themis`` (J m-2 K-1 s-1/2), ``length_m`` (m) and
        ``*distance*`` (m) columns are summarised when present.
    site : str
        The grouping column.
    locations : geopandas.GeoDataFrame, optional
        Features with the same ``site`` column (the drives): each site gets the centroid of
        its features' centroids as a Point, and the result is a GeoDataFrame.

    Returns
    -------
    pandas.DataFrame or geopandas.GeoDataFrame
        Columns ``site``, ``n_drives``, ``sol_first``, ``sol_last``, ``slope_deg_max``,
        ``slope_deg_mean``, ``slip_pct_max``, ``slip_pct_mean``, ``ti_gts_median``,
        ``ti_themis_median``, ``length_m_total``, ``<distance>_mean`` (those whose source
        columns exist).
    """
    import pandas as pd

    if site not in table.columns:
        raise InputError(f"no {site!r} column to summarise sites by", source="sites summary", field=site)
    frame = pd.DataFrame(table.drop(columns="geometry", errors="ignore"))
    g = frame.groupby(site, sort=True)
    out = pd.DataFrame({"n_drives": g.size()})
    numeric = {c for c in frame.columns if c != site and np.asarray(frame[c]).dtype.kind in "fiu"}
    if "sol" in numeric:
        out["sol_first"] = g["sol"].min()
        out["sol_last"] = g["sol"].max()
    for col in ("slope_deg", "slip_pct"):
        if col in numeric:
            out[f"{col}_max"] = g[col].max()
            out[f"{col}_mean"] = g[col].mean()
    for col in ("ti_gts", "ti_themis"):
        if col in numeric:
            out[f"{col}_median"] = g[col].median()
    if "length_m" in numeric:
        out["length_m_total"] = g["length_m"].sum()
    for col in sorted(c for c in numeric if "distance" in c):
        out[f"{col}_mean"] = g[col].mean()
    out = out.reset_index()
    if locations is not None and site in getattr(locations, "columns", ()) and len(locations):
        import geopandas as gpd
        import shapely

        cent = locations.geometry.centroid
        xy = pd.DataFrame({site: locations[site].to_numpy(), "x": cent.x.to_numpy(), "y": cent.y.to_numpy()})
        mean = xy.groupby(site)[["x", "y"]].mean()
        xs = out[site].map(mean["x"]).to_numpy(float)
        ys = out[site].map(mean["y"]).to_numpy(float)
        geom = [shapely.Point(x, y) if np.isfinite(x) else None for x, y in zip(xs, ys)]
        return gpd.GeoDataFrame(out, geometry=geom, crs=locations.crs)
    return out


#: Default style of the sites summary (magenta points).
SITES_STYLE = Style(label="Sand sites", color="#ff3fb4", line_width=3.0)


# ----------------------------------------------------------------------------------------
# Vector tables
# ----------------------------------------------------------------------------------------
def _storable(frame):
    """A copy safe to write: a plain index, no column clashing with the FID, geometry named ``geometry``."""
    import geopandas as gpd

    frame = frame.copy()
    if frame.index.name is not None or not isinstance(frame.index, __import__("pandas").RangeIndex):
        frame = frame.reset_index(drop=frame.index.name is None)
    if "fid" in frame.columns:
        frame = frame.rename(columns={"fid": "fid_source"})
    if isinstance(frame, gpd.GeoDataFrame) and frame.geometry.name != "geometry":
        frame = frame.rename_geometry("geometry")
    return frame


def _is_id_column(name: Any) -> bool:
    name = str(name).lower()
    return name == "id" or name.endswith("_id")


def _integer_ids(frame):
    """Id columns (``id``, ``*_id``) holding whole numbers as integers (nullable), so joins match.

    A matched footprint id came out of matching as text ("5.0") or float (5.0, NaN where
    unmatched) while the footprints' own id is an integer: a QGIS join matched nothing.
    Ids that are not numbers (drive names, say) stay text.
    """
    import pandas as pd

    for col in [c for c in frame.columns if c != "geometry" and _is_id_column(c)]:
        values = frame[col]
        if values.dtype.kind in "iu":
            continue
        numbers = pd.to_numeric(values, errors="coerce")
        if int(numbers.isna().sum()) > int(values.isna().sum()):
            continue  # some id is not a number
        whole = numbers.dropna()
        if len(whole) and not (whole == np.round(whole)).all():
            continue
        frame[col] = numbers.astype("Int64")
    return frame


def _has_geometry(frame) -> bool:
    import geopandas as gpd

    return isinstance(frame, gpd.GeoDataFrame) and frame.geometry.name in frame.columns


def _with_lengths(layer: Layer):
    """A layer's features; a path with a total length on the Mars sphere (the traverse's
    ``total_length_m``) also gets ``cumulative_length_m`` and ``total_length_m`` columns
    beside its per-segment ``length_m``: QGIS 3.22 cannot measure on a Mars ellipsoid
    without an authority code, so the lengths are in the data."""
    frame = layer.data
    total = getattr(layer, "total_length_m", None)
    if total is None or "length_m" not in frame.columns:
        return frame
    return frame.assign(cumulative_length_m=np.cumsum(frame["length_m"].to_numpy(float)),
                        total_length_m=float(total))


class _NoEpsgSearch(CRS):
    """A CRS that does not look itself up in the EPSG registry.

    pyogrio asks every layer's CRS for an EPSG code; for a Mars CRS, which has none, PROJ
    searches its whole database first (0.2 s a layer, a fifth of a small export).
    """

    def to_epsg(self, min_confidence: int = 70) -> int | None:
        return None


def _write_table(tmp: Path, frame, name: str, *, description: str, first: bool) -> str:
    import pyogrio

    frame = _integer_ids(_storable(frame))
    spatial = _has_geometry(frame)
    if spatial and frame.crs is not None:
        ensure_mars(frame.crs, source=name)
    layer_options = {"IDENTIFIER": name, "DESCRIPTION": description, "FID": "fid"}
    if spatial:
        layer_options["GEOMETRY_NAME"] = _GEOMETRY_COLUMN
    kwargs: dict[str, Any] = {"layer": name, "driver": "GPKG", "layer_options": layer_options}
    if first:
        kwargs["dataset_options"] = {"CRS_WKT_EXTENSION": "YES", "VERSION": GPKG_VERSION}
    if not spatial:
        import pandas as pd

        frame = pd.DataFrame(frame)
    if spatial and frame.crs is not None:
        frame = frame.set_crs(_NoEpsgSearch.from_user_input(frame.crs.to_wkt()), allow_override=True)
    try:
        pyogrio.write_dataframe(frame, tmp, **kwargs)
    except Exception as exc:  # pyogrio raises its own error family
        raise InputError(f"cannot write as a GeoPackage table ({exc})", source=name) from None
    return "features" if spatial else "attributes"


# ----------------------------------------------------------------------------------------
# Gridded coverages
# ----------------------------------------------------------------------------------------
#: Band units of integer quantities (stored as integer coverages whatever the source dtype).
INTEGER_UNITS = ("index", "bitmask", "class")
#: Nodata of an integer coverage made from a float band with undefined cells (NaN).
_UINT16_NODATA = 65535.0


def _integer_band(layer: Layer, band: int) -> bool:
    """An integer quantity: an unsigned source band, integer units, or a categorical band style."""
    dtype = np.dtype(layer.dtype)
    if dtype.kind in "ub" and dtype.itemsize <= 2:
        return True
    style = layer.band_style(band) if hasattr(layer, "band_style") else None
    return _band_units(layer, band) in INTEGER_UNITS or bool(style is not None and style.categories)


def _band_units(layer: Layer, band: int) -> str:
    return layer.band_units(band) if hasattr(layer, "band_units") else (layer.units or "")


def _coverage_encoding(layer: Layer, band: int = 1) -> tuple[str, str, float | None]:
    """(numpy dtype, tile format, nodata) of one band of a layer in a GeoPackage coverage.

    Integer quantities (unsigned bands up to 16 bits such as terrain classes, and bands of
    integer units such as the risk map's expert index and flag bits, even when the source
    stores them as float) are stored exactly as 16-bit PNG tiles, nodata 65535 for a float
    source's NaN; everything else as Float32 TIFF tiles (GeoPackage coverages hold nothing
    wider). A NaN nodata cannot be recorded (``data_null`` is an SQLite REAL, where NaN is
    NULL): NaN cells stay NaN and the coverage has no nodata value.
    """
    dtype = np.dtype(layer.dtype)
    nodata = layer.nodata
    if _integer_band(layer, band):
        if nodata is not None and math.isfinite(float(nodata)) and float(nodata).is_integer() \
                and 0 <= float(nodata) <= 65535:
            return "uint16", "PNG", float(int(nodata))
        if dtype.kind == "f" or nodata is not None:
            return "uint16", "PNG", _UINT16_NODATA
        return "uint16", "PNG", None
    if nodata is None or not math.isfinite(float(nodata)):
        return "float32", "TIFF", None
    nd = float(np.float32(nodata))
    if not math.isfinite(nd):
        nd = float(np.finfo(np.float32).min)
    return "float32", "TIFF", nd


def _strips(height: int, width: int, rows: int = TILE_SIZE, max_cols: int = 16 * TILE_SIZE):
    from rasterio.windows import Window

    for r0 in range(0, height, rows):
        for c0 in range(0, width, max_cols):
            yield Window(c0, r0, min(max_cols, width - c0), min(rows, height - r0))


#: Threads that read and encode strips of tiles while the main thread stores them (one:
#: two workers' datasets decode the source tiles they share twice, and gained nothing).
_WORKERS = 1
#: GDAL threads decoding a source's compressed tiles (a strip spans several; 1.6x faster).
_DECODE_THREADS = 2
#: Rows of a strip: two tile rows, so a source tiled 512 x 512 (a risk map) is decoded once.
_STRIP_ROWS = 2 * TILE_SIZE
#: Fraction of cells equal to their left neighbour above which a Float32 tile is LZW-compressed.
_LZW_MIN_RUNS = 0.5
#: Cells sampled per coverage for the percentile stretch of its style.
_STRETCH_SAMPLE = 400_000
#: Percentiles of the valid cells a continuous raster style stretches over.
STRETCH_PERCENTILES = (2.0, 98.0)


@dataclasses.dataclass
class _Coverage:
    table: str
    layer: Any
    band: int
    dtype: str
    nodata: float | None
    vmin: float = math.inf
    vmax: float = -math.inf
    valid: int = 0
    samples: list[np.ndarray] = dataclasses.field(default_factory=list)
    counts: np.ndarray | None = None  # integer coverages: cells per value
    styled: tuple[Style, tuple[float, float] | None] | None = None

    @property
    def value_range(self) -> tuple[float, float] | None:
        return (self.vmin, self.vmax) if self.valid else None

    def percentiles(self, q: Sequence[float] = STRETCH_PERCENTILES) -> tuple[float, ...] | None:
        """Percentiles of the valid cells (from a regular sample of them)."""
        if not self.samples:
            return None
        values = np.concatenate(self.samples)
        return tuple(float(v) for v in np.percentile(values, q)) if values.size else None

    def values_present(self) -> list[int]:
        return [] if self.counts is None else [int(v) for v in np.flatnonzero(self.counts)]


def _set_nodata(ds, value: float) -> None:
    # GDAL's GPKG driver records data_null when nodata is set after the geotransform and
    # before any tile is written, but reports a failure that rasterio turns into a
    # ValueError (GDAL 3.10). Whether it took is checked in SQL after the dataset closes.
    with contextlib.suppress(ValueError):
        ds.nodata = value


def _read_strip(src, band: int, win, nodata: float | None) -> tuple[np.ndarray, np.ndarray]:
    """(values, missing) of one strip, read raw (no float64 copy) unless the band has a mask band."""
    from rasterio.enums import MaskFlags

    flags = src.mask_flag_enums[band - 1]
    if MaskFlags.per_dataset in flags or MaskFlags.alpha in flags or \
            (MaskFlags.nodata not in flags and MaskFlags.all_valid not in flags):
        arr = src.read(band, window=win, masked=True)
        return np.ma.getdata(arr), np.ma.getmaskarray(arr)
    values = src.read(band, window=win)
    missing = np.isnan(values) if values.dtype.kind == "f" else np.zeros(values.shape, bool)
    if nodata is not None and not math.isnan(float(nodata)):
        missing |= values == np.asarray(nodata).astype(values.dtype)
    return values, missing


def _write_coverage(tmp: Path, cov: _Coverage, *, first: bool, bar, id_offset: int = 0) -> None:
    """Write one band as a coverage.

    GDAL's GPKG driver creates the table and its metadata (tile matrix set and matrices,
    coverage ancillary, extensions, nodata); the full-resolution tiles are then encoded
    here (TIFF or 16-bit PNG, with Pillow) and inserted in one transaction, with their
    statistics from the valid cells. GDAL itself would build each tile through a GTiff or
    PNG dataset in memory, at about 2 ms a tile, most of the export's time. A worker thread
    reads, encodes and summarises the next strip of tiles while this one is stored. Tile ids
    start at ``id_offset``, so that no two coverages share one (see ``_TILE_ID_BLOCK``).
    """
    import rasterio

    layer = cov.layer
    height, width = layer.shape
    fmt = "PNG" if cov.dtype == "uint16" else "TIFF"
    options = {"RASTER_TABLE": cov.table, "TILE_FORMAT": fmt, "BLOCKSIZE": TILE_SIZE, "ZLEVEL": PNG_ZLEVEL,
               "GRID_CELL_ENCODING": "grid-value-is-area", "RASTER_IDENTIFIER": cov.table,
               "RASTER_DESCRIPTION": _band_label(layer, cov.band)}
    if first:
        options.update(CRS_WKT_EXTENSION="YES", VERSION=GPKG_VERSION)
    else:
        options["APPEND_SUBDATASET"] = "YES"
    crs = ensure_mars(layer.crs, source=layer.name)
    with rasterio.open(tmp, "w", driver="GPKG", width=width, height=height, count=1, dtype=cov.dtype, crs=crs,
                       transform=layer.transform, **options) as ds:
        if cov.nodata is not None:
            _set_nodata(ds, cov.nodata)
    step = max(1, (height * width) // _STRETCH_SAMPLE)
    if cov.dtype == "uint16":
        cov.counts = np.zeros(65536, np.int64)
    insert_tile = f'INSERT INTO "{cov.table}" (id, zoom_level, tile_column, tile_row, tile_data) VALUES (?, ?, ?, ?, ?)'
    insert_stats = ("INSERT INTO gpkg_2d_gridded_tile_ancillary (tpudt_name, tpudt_id, scale, offset, min, max, mean, "
                    "std_dev) VALUES (?, ?, 1.0, 0.0, ?, ?, ?, ?)")
    # exits in reverse: the workers finish before their datasets close
    with _sqlite(tmp) as con, contextlib.ExitStack() as stack, ThreadPoolExecutor(max_workers=_WORKERS) as workers:
        zoom, row_shift, col_shift = _tile_grid(con, cov.table, layer.transform)
        # each worker reads through its own dataset (a GDAL dataset is not for two threads),
        # opened with GDAL's multi-threaded decoding of the source's compressed tiles
        with rasterio.Env(GDAL_NUM_THREADS=str(_DECODE_THREADS)):
            sources = [stack.enter_context(layer.dataset()) for _ in range(_WORKERS)]
        next_id = id_offset + 1
        strips = list(_strips(height, width, rows=_STRIP_ROWS))
        ahead = [workers.submit(_prepare_strip, sources[k % _WORKERS], cov, win, step)
                 for k, win in enumerate(strips[:_WORKERS])]
        for k, win in enumerate(strips):
            tiles = _merge_strip(cov, ahead.pop(0).result())
            if k + _WORKERS < len(strips):
                ahead.append(workers.submit(_prepare_strip, sources[(k + _WORKERS) % _WORKERS], cov,
                                            strips[k + _WORKERS], step))
            ids = range(next_id, next_id + len(tiles))
            next_id += len(tiles)
            con.executemany(insert_tile, [(i, zoom, tc + col_shift, tr + row_shift, blob)
                                          for i, (tr, tc, blob, _) in zip(ids, tiles)])
            con.executemany(insert_stats, [(cov.table, i, *stats) for i, (_, _, _, stats) in zip(ids, tiles)])
            bar.update(int(win.height) * int(win.width))


def _tile_grid(con: sqlite3.Connection, table: str, transform) -> tuple[int, int, int]:
    """(full-resolution zoom level, tile row shift, tile column shift) of a coverage GDAL created."""
    x0, y1 = con.execute("SELECT min_x, max_y FROM gpkg_tile_matrix_set WHERE table_name = ?", (table,)).fetchone()
    zoom, px, py = con.execute("SELECT zoom_level, pixel_x_size, pixel_y_size FROM gpkg_tile_matrix "
                               "WHERE table_name = ? ORDER BY zoom_level DESC LIMIT 1", (table,)).fetchone()
    col, row = int(round((transform.c - x0) / px)), int(round((y1 - transform.f) / py))
    if col % TILE_SIZE or row % TILE_SIZE:
        raise GisslipError(f"GDAL's tile matrix of {table!r} is not aligned with the raster ({col}, {row} cells)")
    return int(zoom), row // TILE_SIZE, col // TILE_SIZE


@dataclasses.dataclass
class _Strip:
    """What a worker made of one strip: its encoded tiles and its share of the statistics."""

    tiles: list[tuple[int, int, bytes, tuple[float, float, float, float]]]
    sample: np.ndarray
    counts: np.ndarray | None
    vmin: float
    vmax: float
    valid: int


def _prepare_strip(src, cov: _Coverage, win, step: int) -> _Strip:
    """One strip read, in the coverage's dtype, summarised, and cut into encoded tiles
    ``(tile row, tile column, blob, (min, max, mean, std))``; tiles without a valid cell are
    left out, as GDAL does. Reads ``cov``, never writes it (workers run side by side)."""
    values, missing = _read_strip(src, cov.band, win, cov.layer.nodata)
    out = _encode(values, missing, cov)
    valid = out[~missing]
    counts = np.bincount(valid, minlength=65536) if cov.dtype == "uint16" else None
    strip = _Strip([], valid[::step], counts, math.inf, -math.inf, int(valid.size))
    r0, c0 = int(win.row_off), int(win.col_off)
    for tr in range(0, out.shape[0], TILE_SIZE):
        for tc in range(0, out.shape[1], TILE_SIZE):
            ok = ~missing[tr:tr + TILE_SIZE, tc:tc + TILE_SIZE]
            if not ok.any():
                continue
            block = out[tr:tr + TILE_SIZE, tc:tc + TILE_SIZE]
            x = block[ok]
            stats = (float(x.min()), float(x.max()), float(x.mean(dtype=np.float64)), float(x.std(dtype=np.float64)))
            strip.vmin, strip.vmax = min(strip.vmin, stats[0]), max(strip.vmax, stats[1])
            strip.tiles.append(((r0 + tr) // TILE_SIZE, (c0 + tc) // TILE_SIZE, _tile_blob(block, cov), stats))
    return strip


def _merge_strip(cov: _Coverage, strip: _Strip) -> list:
    """Add a strip's statistics to its coverage; return its tiles."""
    cov.samples.append(strip.sample)
    if cov.counts is not None:
        cov.counts += strip.counts
    cov.vmin, cov.vmax = min(cov.vmin, strip.vmin), max(cov.vmax, strip.vmax)
    cov.valid += strip.valid
    return strip.tiles


def _tile_blob(block: np.ndarray, cov: _Coverage) -> bytes:
    """A full 256 x 256 tile (an edge tile padded with nodata) as TIFF (Float32, uncompressed,
    as the coverage extension allows) or 16-bit grey PNG."""
    import io

    from PIL import Image

    if block.shape != (TILE_SIZE, TILE_SIZE):
        fill = cov.nodata if cov.nodata is not None else (np.nan if cov.dtype == "float32" else 0)
        full = np.full((TILE_SIZE, TILE_SIZE), fill, dtype=block.dtype)
        full[:block.shape[0], :block.shape[1]] = block
        block = full
    buf = io.BytesIO()
    if cov.dtype == "uint16":
        Image.fromarray(np.ascontiguousarray(block, dtype=np.uint16)).save(buf, format="PNG",
                                                                           compress_level=PNG_ZLEVEL)
    else:
        block = np.ascontiguousarray(block, dtype=np.float32)
        bits = block.view(np.uint32)  # NaN runs compare equal as bits
        runs = np.count_nonzero(bits[:, 1:] == bits[:, :-1]) / bits[:, 1:].size
        # LZW (the one compression the coverage extension allows) where it pays: tiles of
        # nodata, constants or plateaus shrink 10-50x in about 1 ms; on varied floats it
        # saves a third at best, at 4 ms a tile (what made GDAL's writing slow)
        extra = {"compression": "tiff_lzw"} if runs >= _LZW_MIN_RUNS else {}
        Image.fromarray(block, mode="F").save(buf, format="TIFF", **extra)
    return buf.getvalue()


def _encode(values: np.ndarray, missing: np.ndarray, cov: _Coverage) -> np.ndarray:
    """One strip in the coverage's dtype, nodata where missing; integer bands must hold integers."""
    if cov.dtype == "uint16":
        if cov.nodata is None and missing.any():
            raise InputError("integer band has undefined cells but no nodata value", source=cov.layer.name,
                             field=f"band {cov.band}")
        ok = values[~missing]
        if ok.size and (ok.min() < 0 or ok.max() > 65534 or (values.dtype.kind == "f" and (ok != np.round(ok)).any())):
            raise InputError(f"expected integers 0-65534 in an integer band, found {ok.min():g} to {ok.max():g}",
                             source=cov.layer.name, field=f"band {cov.band}")
        out = np.where(missing, 0, values).astype(np.uint16)
        if cov.nodata is not None:
            out[missing] = int(cov.nodata)
        return out
    out = values.astype(np.float32, copy=False)
    if cov.nodata is not None and missing.any():
        out = np.where(missing, np.float32(cov.nodata), out)
    return out


def _band_label(layer: Layer, band: int) -> str:
    desc = list(layer.descriptions) + [None] * band
    text = desc[band - 1] or layer.description or layer.style.label
    return str(text)


def _fix_coverages(con: sqlite3.Connection, covs: Sequence[_Coverage]) -> None:
    """Record each band's units, name and quantity; check the nodata GDAL recorded."""
    for cov in covs:
        row = con.execute("SELECT data_null FROM gpkg_2d_gridded_coverage_ancillary WHERE tile_matrix_set_name = ?",
                          (cov.table,)).fetchone()
        if row is None:
            raise GisslipError(f"GDAL wrote no gpkg_2d_gridded_coverage_ancillary row for {cov.table!r}")
        recorded = row[0]
        if cov.nodata is not None and (recorded is None or not np.isclose(recorded, cov.nodata, rtol=1e-6)):
            raise GisslipError(f"GDAL did not record nodata {cov.nodata!r} for coverage {cov.table!r} "
                               f"(found {recorded!r}); this GDAL version's GPKG driver is not supported")
        layer = cov.layer
        style, _ = _band_style(cov)
        con.execute("UPDATE gpkg_2d_gridded_coverage_ancillary SET uom = ?, field_name = ?, quantity_definition = ? "
                    "WHERE tile_matrix_set_name = ?",
                    (_band_units(layer, cov.band) or None, _band_label(layer, cov.band), style.label, cov.table))


def _overview_factors(height: int, width: int) -> list[int]:
    factors, f = [], 2
    while max(height, width) / f >= TILE_SIZE:
        factors.append(f)
        f *= 2
    return factors


def _build_overviews(tmp: Path, cov: _Coverage) -> None:
    """Overviews (factors 2, 4, ... down to one tile) of a written coverage, by GDAL: nearest
    for integer and categorical bands (an average of class values or flag bits means
    nothing), else average."""
    import rasterio
    from rasterio.enums import Resampling

    factors = _overview_factors(*cov.layer.shape)
    if not factors:
        return
    categorical = bool(cov.layer.style.categories) or cov.dtype == "uint16"
    with rasterio.open(f"GPKG:{tmp}:{cov.table}", "r+") as ds:
        ds.build_overviews(factors, Resampling.nearest if categorical else Resampling.average)


def _band_style(cov: _Coverage) -> tuple[Style, tuple[float, float] | None]:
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


def _derive_band_style(cov: _Coverage) -> tuple[Style, tuple[float, float] | None]:
    layer = cov.layer
    own = layer.band_style(cov.band) if hasattr(layer, "band_style") else None
    label = _band_label(layer, cov.band)
    style = own if own is not None else (layer.style if cov.band == 1 else layer.style.replace(label=label))
    if cov.dtype == "uint16":
        present = cov.values_present()
        known = {c.value: c for c in style.categories}
        if _band_units(layer, cov.band) == "bitmask":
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


# ----------------------------------------------------------------------------------------
# layer_styles and gpkg_metadata
# ----------------------------------------------------------------------------------------
_LAYER_STYLES_DDL = f"""CREATE TABLE IF NOT EXISTS "{LAYER_STYLES_TABLE}" (
  "id" INTEGER PRIMARY KEY AUTOINCREMENT NOT NULL,
  "f_table_catalog" TEXT(256), "f_table_schema" TEXT(256), "f_table_name" TEXT(256),
  "f_geometry_column" TEXT(256), "styleName" TEXT(30), "styleQML" TEXT, "styleSLD" TEXT,
  "useAsDefault" BOOLEAN, "description" TEXT, "owner" TEXT(30), "ui" TEXT(30),
  "update_time" DATETIME DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ','now')))"""

_METADATA_DDL = (
    """CREATE TABLE IF NOT EXISTS gpkg_metadata (
  id INTEGER CONSTRAINT m_pk PRIMARY KEY ASC NOT NULL,
  md_scope TEXT NOT NULL DEFAULT 'dataset', md_standard_uri TEXT NOT NULL,
  mime_type TEXT NOT NULL DEFAULT 'text/xml', metadata TEXT NOT NULL DEFAULT '')""",
    """CREATE TABLE IF NOT EXISTS gpkg_metadata_reference (
  reference_scope TEXT NOT NULL, table_name TEXT, column_name TEXT, row_id_value INTEGER,
  timestamp DATETIME NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ','now')),
  md_file_id INTEGER NOT NULL, md_parent_id INTEGER,
  CONSTRAINT crmr_mfi_fk FOREIGN KEY (md_file_id) REFERENCES gpkg_metadata(id),
  CONSTRAINT crmr_mpi_fk FOREIGN KEY (md_parent_id) REFERENCES gpkg_metadata(id))""",
)
_METADATA_EXTENSION = "http://www.geopackage.org/spec121/#extension_metadata"


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"


def _register_attributes(con: sqlite3.Connection, table: str, description: str, rows: int) -> None:
    con.execute("DELETE FROM gpkg_contents WHERE table_name = ?", (table,))
    con.execute("INSERT INTO gpkg_contents (table_name, data_type, identifier, description, last_change) "
                "VALUES (?, 'attributes', ?, ?, ?)", (table, table, description, _now()))
    if con.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'gpkg_ogr_contents'").fetchone():
        con.execute("DELETE FROM gpkg_ogr_contents WHERE table_name = ?", (table,))
        con.execute("INSERT INTO gpkg_ogr_contents (table_name, feature_count) VALUES (?, ?)", (table, rows))


def _write_styles(con: sqlite3.Connection, rows: Sequence[dict[str, Any]]) -> None:
    con.execute(_LAYER_STYLES_DDL)
    for r in rows:
        con.execute(f'DELETE FROM "{LAYER_STYLES_TABLE}" WHERE f_table_name = ? AND styleName = ?',
                    (r["f_table_name"], r["styleName"]))
        con.execute(f'INSERT INTO "{LAYER_STYLES_TABLE}" (f_table_catalog, f_table_schema, f_table_name, '
                    "f_geometry_column, styleName, styleQML, styleSLD, useAsDefault, description, owner, ui, "
                    "update_time) VALUES ('', '', :f_table_name, :f_geometry_column, :styleName, :styleQML, :styleSLD, "
                    "1, :description, 'gisslip', NULL, :update_time)", {**r, "update_time": _now()})
    count = con.execute(f'SELECT count(*) FROM "{LAYER_STYLES_TABLE}"').fetchone()[0]
    _register_attributes(con, LAYER_STYLES_TABLE, "Default QGIS styles written by gisslip", count)


def _write_metadata(con: sqlite3.Connection, run_record: dict[str, Any], table_records: Mapping[str, dict]) -> None:
    for ddl in _METADATA_DDL:
        con.execute(ddl)
    for table in ("gpkg_metadata", "gpkg_metadata_reference"):
        if not con.execute("SELECT 1 FROM gpkg_extensions WHERE table_name = ? AND extension_name = 'gpkg_metadata'",
                           (table,)).fetchone():
            con.execute("INSERT INTO gpkg_extensions (table_name, column_name, extension_name, definition, scope) "
                        "VALUES (?, NULL, 'gpkg_metadata', ?, 'read-write')", (table, _METADATA_EXTENSION))
    stamp = _now()
    cur = con.execute("INSERT INTO gpkg_metadata (md_scope, md_standard_uri, mime_type, metadata) "
                      "VALUES ('dataset', ?, 'application/json', ?)", (RUN_METADATA_URI, _dumps(run_record)))
    run_id = cur.lastrowid
    con.execute("INSERT INTO gpkg_metadata_reference (reference_scope, table_name, column_name, row_id_value, "
                "timestamp, md_file_id, md_parent_id) VALUES ('geopackage', NULL, NULL, NULL, ?, ?, NULL)",
                (stamp, run_id))
    for table, record in table_records.items():
        cur = con.execute("INSERT INTO gpkg_metadata (md_scope, md_standard_uri, mime_type, metadata) "
                          "VALUES ('dataset', ?, 'application/json', ?)", (TABLE_METADATA_URI, _dumps(record)))
        con.execute("INSERT INTO gpkg_metadata_reference (reference_scope, table_name, column_name, row_id_value, "
                    "timestamp, md_file_id, md_parent_id) VALUES ('table', ?, NULL, NULL, ?, ?, ?)",
                    (table, stamp, cur.lastrowid, run_id))


@contextlib.contextmanager
def _sqlite(path: Path) -> Iterator[sqlite3.Connection]:
    con = sqlite3.connect(path)
    try:
        with con:
            yield con
    finally:
        con.close()


def _check_integrity(path: Path) -> None:
    with _sqlite(path) as con:
        result = con.execute("PRAGMA integrity_check").fetchall()
        if result != [("ok",)]:
            raise GisslipError(f"{path}: SQLite integrity check failed: {result[:5]}")
        bad = con.execute("PRAGMA foreign_key_check").fetchall()
        if bad:
            raise GisslipError(f"{path}: foreign key check failed: {bad[:5]}")


# ----------------------------------------------------------------------------------------
# The GeoPackage
# ----------------------------------------------------------------------------------------
def _as_mapping(layers: Mapping[str, Layer] | Iterable[Layer]) -> dict[str, Layer]:
    return dict(layers) if isinstance(layers, Mapping) else {layer.name: layer for layer in layers}


def _layer_record(layer: Layer, style: Style | None) -> dict[str, Any]:
    rec: dict[str, Any] = {}
    with contextlib.suppress(Exception):
        rec.update(layer.info())
    rec["description"] = layer.description
    rec["style"] = (style or layer.style).to_dict()
    if layer.crs is not None:
        rec["crs_wkt"] = layer.crs.to_wkt()
    return rec


# ----------------------------------------------------------------------------------------
# The embedded QGIS project
# ----------------------------------------------------------------------------------------
#: Layer-tree groups of the project, top first (risk maps get a group each, after "Rover data").
GROUP_ROVER, GROUP_TI, GROUP_BASE, GROUP_TABLES = "Rover data", "Thermal inertia", "Base maps", "Tables"
_TI_UNITS = "J m-2 K-1 s-1/2"
_FAMILY_GEOMETRY = {"marker": "Point", "line": "Line", "fill": "Polygon"}
#: Columns a point layer is labelled with, the first present.
_LABEL_COLUMNS = ("site", "name")


def _vector_project_layer(p: _Planned, frame, data_type: str, qml: str | None) -> ProjectLayer:
    units = p.layer.units if isinstance(p.layer, Layer) else ""
    if data_type != "features":
        return ProjectLayer(p.name, p.name, "vector", GROUP_TABLES, visible=False)
    family = _geometry_family(frame)
    label = next((c for c in _LABEL_COLUMNS if family == "marker" and c in frame.columns), None)
    bounds = tuple(float(b) for b in frame.total_bounds) if len(frame) else None
    return ProjectLayer(p.name, p.name, "vector", GROUP_TI if units == _TI_UNITS else GROUP_ROVER, qml,
                        frame.crs.to_wkt() if frame.crs is not None else None, bounds, _FAMILY_GEOMETRY[family],
                        label_field=label)


def _raster_project_layer(cov: _Coverage, qml: str) -> ProjectLayer:
    layer = cov.layer
    if int(layer.count) > 1:
        group = f"Risk map {layer.name}" if layer.plugin == "slip_risk" else layer.name
    else:
        group = GROUP_TI if _band_units(layer, cov.band) == _TI_UNITS else GROUP_BASE
    return ProjectLayer(cov.table, cov.table, "raster", group, qml, layer.crs.to_wkt(), tuple(layer.bounds))


def _joins(project: Sequence[ProjectLayer], plan: Sequence[_Planned]) -> dict[str, tuple[VectorJoin, ...]]:
    """Join each table's ``<x>_<id>`` column to the table whose layer is identified by ``<id>``
    (drives' ``gts_footprint_id`` to the footprints' ``footprint_id``)."""
    columns, ids = {}, {}
    for p in plan:
        frame = p.layer.data if isinstance(p.layer, Layer) and p.layer.kind is not LayerKind.RASTER else p.layer
        if isinstance(p.layer, Layer) and p.layer.kind is LayerKind.RASTER:
            continue
        columns[p.name] = [str(c) for c in frame.columns]
        idc = getattr(p.layer, "id_column", None)
        if idc and idc in columns[p.name]:
            ids[p.name] = idc
    out: dict[str, tuple[VectorJoin, ...]] = {}
    for layer in project:
        found = [VectorJoin(c, other, idc, f"{other}_") for c in columns.get(layer.table, ())
                 for other, idc in ids.items() if other != layer.table and c != idc and c.endswith(f"_{idc}")]
        if found:
            out[layer.table] = tuple(found)
    return out


def _arranged(project: Sequence[ProjectLayer], plan: Sequence[_Planned]) -> tuple[list[ProjectLayer], list[str]]:
    """Layers with their joins and visibility, and the group order (top first).

    Shown at start: the vectors, the first risk map's first band, and the first raster of
    each other group (a grey one, the ortho, preferred): stacked opaque rasters would only
    hide each other.
    """
    joins = _joins(project, plan)
    risk_groups = list(dict.fromkeys(lyr.group for lyr in project
                                     if lyr.kind == "raster" and lyr.group not in (GROUP_TI, GROUP_BASE)))
    shown: set[str] = set()
    for group in [GROUP_TI, GROUP_BASE] + risk_groups[:1]:
        rasters = [lyr for lyr in project if lyr.kind == "raster" and lyr.group == group]
        grey = [lyr for lyr in rasters if lyr.qml and 'type="singlebandgray"' in lyr.qml]
        if rasters:
            shown.add((grey or rasters)[0].table)
    out = [dataclasses.replace(lyr, joins=joins.get(lyr.table, ()),
                               visible=lyr.visible if lyr.kind == "vector" else lyr.table in shown) for lyr in project]
    return out, [GROUP_ROVER, *risk_groups, GROUP_TI, GROUP_BASE, GROUP_TABLES]


def _write_project(con: sqlite3.Connection, project: Sequence[ProjectLayer], gpkg_name: str,
                   plan: Sequence[_Planned]) -> None:
    layers, order = _arranged(project, plan)
    mapped = [lyr for lyr in layers if lyr.extent is not None and lyr.crs_wkt]
    rasters = [lyr for lyr in mapped if lyr.kind == "raster"] or mapped
    if not rasters:
        return
    crs_wkt = rasters[0].crs_wkt
    same = [lyr.extent for lyr in mapped if lyr.crs_wkt == crs_wkt]
    extent = (min(e[0] for e in same), min(e[1] for e in same), max(e[2] for e in same), max(e[3] for e in same))
    qgs = project_xml(layers, gpkg_name, title=f"gisslip: {Path(gpkg_name).stem}", crs_wkt=crs_wkt, extent=extent,
                      group_order=order)
    write_project_table(con, project_qgz(qgs))


def export_layers(layers: Mapping[str, Layer] | Iterable[Layer], out_path: str | os.PathLike[str], *,
                  metadata: Mapping[str, Any] | None = None, tables: Mapping[str, Any] | None = None,
                  table_names: Mapping[str, str] | None = None, inputs: Mapping[str, Any] | None = None,
                  overviews: bool = True, overview_min_size: int = OVERVIEW_MIN_SIZE) -> ExportResult:
    """Write layers (and extra tables) into one GeoPackage, atomically.

    Parameters
    ----------
    layers : mapping of name to Layer, or iterable of Layer
        Vector, table and raster layers; names become table names (:func:`table_name`).
    out_path : path-like
        The GeoPackage; an existing file is replaced as a whole (never edited in place).
    metadata : mapping, optional
        JSON-ready run metadata, stored in the ``geopackage``-scope ``gpkg_metadata`` record
        beside ``gisslip_version``, ``software``, ``created_utc``, ``tables``, ``layers`` and
        ``inputs``.
    tables : mapping of name to DataFrame / GeoDataFrame (or ``(frame, Style)``), optional
        Extra tables (the ``sites`` summary, the training table).
    table_names : mapping, optional
        Layer name -> table name overrides.
    inputs : mapping of key to path, optional
        Files to hash into the metadata (default: each layer's file).
    overviews : bool
        Build coverage overviews (lower zoom levels) so QGIS draws large rasters fast: for
        rasters whose longer side exceeds ``overview_min_size`` cells. Below that QGIS reads
        the full-resolution tiles as fast as it would read overviews, and building them
        would cost a third of the export.
    overview_min_size : int
        See ``overviews`` (0: every raster of more than one tile).

    Returns
    -------
    ExportResult
    """
    from gisslip.progress import bar

    t0 = time.perf_counter()
    layers = _as_mapping(layers)
    plan = _plan(layers, dict(tables or {}), dict(table_names or {}))
    out_path = Path(out_path)
    if out_path.suffix.lower() != ".gpkg":
        raise InputError("expected a .gpkg file name for the GeoPackage", source=out_path)
    layer_paths = {f"layer {name}": input_file(layer) for name, layer in layers.items()
                   if getattr(layer, "path", None) is not None}
    refuse_overwrite([out_path], {**layer_paths, **dict(inputs or {})})
    if inputs is None:
        inputs = {name: layer.path for name, layer in layers.items() if getattr(layer, "path", None) is not None}
    inputs_record = _inputs_record(inputs)
    exported: list[ExportedTable] = []
    covs: list[_Coverage] = []
    pending: list[_Coverage] = []  # coverages to build overviews for, once every table is written
    styles: list[dict[str, Any]] = []
    project: list[ProjectLayer] = []
    table_records: dict[str, dict[str, Any]] = {}
    total_cells = sum(int(np.prod(p.layer.shape)) for p in plan
                      if isinstance(p.layer, Layer) and p.layer.kind is LayerKind.RASTER)
    with _atomic(out_path) as tmp, bar(desc=f"export {out_path.name}", total=total_cells or None, unit="cell") as pbar:
        first = True
        for p in plan:
            if isinstance(p.layer, Layer) and p.layer.kind is LayerKind.RASTER:
                continue
            frame = _with_lengths(p.layer) if isinstance(p.layer, Layer) else p.layer
            description = p.layer.description if isinstance(p.layer, Layer) else p.layer_name
            data_type = _write_table(tmp, frame, p.name, description=description, first=first)
            first = False
            exported.append(ExportedTable(p.name, p.layer_name, data_type, None, int(len(frame))))
            style = p.style or (p.layer.style if isinstance(p.layer, Layer) else (SITES_STYLE if data_type == "features"
                                                                                  else None))
            valid_range = p.layer.valid_range if isinstance(p.layer, Layer) else None
            qml = None
            if style is not None and data_type == "features":
                qml = vector_qml(style, frame, valid_range=valid_range)
                styles.append({"f_table_name": p.name, "f_geometry_column": _GEOMETRY_COLUMN, "styleName": p.name,
                               "styleQML": qml,
                               "styleSLD": vector_sld(style, frame, p.name, valid_range=valid_range),
                               "description": f"gisslip default style: {style.label}"})
            project.append(_vector_project_layer(p, frame, data_type, qml))
            table_records[p.name] = (_layer_record(p.layer, style) if isinstance(p.layer, Layer)
                                     else {"name": p.layer_name, "kind": data_type,
                                           "columns": [str(c) for c in frame.columns if c != "geometry"],
                                           "style": style.to_dict() if style else None})
            table_records[p.name]["table"] = exported[-1].to_dict()
        for p in plan:
            if not (isinstance(p.layer, Layer) and p.layer.kind is LayerKind.RASTER):
                continue
            dtype, _, nodata = _coverage_encoding(p.layer, int(p.band))
            cov = _Coverage(p.name, p.layer, int(p.band), dtype, nodata)
            _write_coverage(tmp, cov, first=first, bar=pbar, id_offset=len(covs) * _TILE_ID_BLOCK)
            if overviews and max(p.layer.shape) > overview_min_size:
                pending.append(cov)
            first = False
            covs.append(cov)
            exported.append(ExportedTable(p.name, p.layer_name, "2d-gridded-coverage", cov.band,
                                          int(np.prod(p.layer.shape))))
        if covs:
            with _sqlite(tmp) as con:
                _fix_coverages(con, covs)
            for cov in pending:
                _build_overviews(tmp, cov)
        for cov in covs:
            style, vr = _band_style(cov)
            qml = raster_qml(style, valid_range=vr, data_range=cov.value_range)
            project.append(_raster_project_layer(cov, qml))
            styles.append({"f_table_name": cov.table, "f_geometry_column": "", "styleName": cov.table,
                           "styleQML": qml,
                           "styleSLD": raster_sld(style, cov.table, valid_range=vr),
                           "description": f"gisslip default style: {style.label}"})
            rec = _layer_record(cov.layer, style)
            rec.update(band=cov.band, band_description=_band_label(cov.layer, cov.band), gpkg_dtype=cov.dtype,
                       nodata=cov.nodata, value_range=cov.value_range, source_nodata=cov.layer.nodata,
                       table=next(t.to_dict() for t in exported if t.name == cov.table))
            table_records[cov.table] = rec
        record = {"gisslip_version": _software()["gisslip"], "created_utc": _now(), "software": _software(),
                  **dict(metadata or {}),
                  "tables": [t.to_dict() for t in exported],
                  "inputs": inputs_record}
        with _sqlite(tmp) as con:
            if styles:
                _write_styles(con, styles)
            _write_metadata(con, record, table_records)
            if project:
                _write_project(con, project, out_path.name, plan)
        _check_integrity(tmp)
    return ExportResult(out_path, tuple(exported), time.perf_counter() - t0)


def export_scene(scene, out_path: str | os.PathLike[str], *, metadata: Mapping[str, Any] | None = None,
                 **kwargs: Any) -> ExportResult:
    """Write every layer of a :class:`gisslip.Scene` into one GeoPackage (see :func:`export_layers`)."""
    meta = {"scene": scene.info(), "crs_wkt": scene.crs.to_wkt(), **dict(metadata or {})}
    return export_layers(scene.layers, out_path, metadata=meta, **kwargs)


# ----------------------------------------------------------------------------------------
# GeoTIFF / COG and GeoJSON
# ----------------------------------------------------------------------------------------
def _write_sidecar_qml(path: Path, text: str) -> Path:
    qml = path.with_suffix(".qml")
    with _atomic(qml) as tmp:
        tmp.write_text(text)
    return qml


def export_rasters(layers: Mapping[str, Layer] | Iterable[Layer], out_dir: str | os.PathLike[str], *,
                   cog: bool = True) -> list[Path]:
    """Write each raster layer as a GeoTIFF (a Cloud Optimized GeoTIFF with ``cog``), with a QML beside it.

    All bands of a layer stay in one file, with their descriptions, the layer's units, its
    nodata and dtype, tiled 256 x 256 and deflate-compressed; a COG also gets overviews.
    QGIS applies ``<name>.qml`` beside a raster automatically. Files are ``<table>.tif``
    (:func:`table_name` of the layer name).
    """
    import rasterio
    import rasterio.shutil

    from gisslip.layer import LAYER_TAG

    out_dir = Path(out_dir)
    layers = _as_mapping(layers)
    rasters = {name: layer for name, layer in layers.items() if layer.kind is LayerKind.RASTER}
    _refuse_side_outputs(layers, _raster_targets(layers, out_dir))
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for name, layer in rasters.items():
        target = out_dir / f"{table_name(name)}.tif"
        height, width = layer.shape
        dtype = np.dtype(layer.dtype)
        nodata = layer.nodata
        profile = {"driver": "GTiff", "width": width, "height": height, "count": int(layer.count), "dtype": dtype,
                   "crs": ensure_mars(layer.crs, source=name), "transform": layer.transform, "nodata": nodata,
                   "tiled": True, "blockxsize": TILE_SIZE, "blockysize": TILE_SIZE, "compress": "deflate",
                   "predictor": 3 if dtype.kind == "f" else 2, "bigtiff": "IF_SAFER"}
        with _atomic(target) as tmp:
            plain = tmp.with_name(tmp.name + ".tiled.tif") if cog else tmp
            try:
                with rasterio.open(plain, "w", **profile) as ds:
                    for win in _strips(height, width):
                        v = layer.read(win, band=None)
                        if nodata is not None and math.isfinite(float(nodata)):
                            v = np.where(np.isnan(v), nodata, v)
                        ds.write(v.astype(dtype), window=win)
                    for b, desc in enumerate(layer.descriptions, start=1):
                        if desc:
                            ds.set_band_description(b, desc)
                        if layer.units:
                            ds.set_band_unit(b, layer.units)
                    ds.update_tags(**{LAYER_TAG: layer.plugin} if layer.plugin else {})
                if cog:
                    rasterio.shutil.copy(plain, tmp, driver="COG", compress="deflate",
                                         predictor="yes", overviews="auto", blocksize=TILE_SIZE,
                                         resampling="nearest" if (layer.style.categories or dtype.kind in "iu")
                                         else "average", bigtiff="if_safer")
            finally:
                if cog:
                    with contextlib.suppress(FileNotFoundError):
                        plain.unlink()
        written.append(target)
        style, vr, data_range = _sidecar_style(layer)
        written.append(_write_sidecar_qml(target, raster_qml(style, valid_range=vr, data_range=data_range)))
    return written


def _raster_targets(layers: Mapping[str, Layer], out_dir: Path) -> list[Path]:
    return [out_dir / f"{table_name(n)}{ext}" for n, lyr in layers.items() if lyr.kind is LayerKind.RASTER
            for ext in (".tif", ".qml")]


def _geojson_targets(layers: Mapping[str, Layer], out_dir: Path) -> list[Path]:
    return [out_dir / f"{table_name(n)}{ext}" for n, lyr in layers.items() if lyr.kind is LayerKind.VECTOR
            for ext in (".geojson", ".qml", ".enhanced.geojson")]


def _refuse_side_outputs(layers: Mapping[str, Layer], targets: Sequence[Path]) -> None:
    refuse_overwrite(targets, {f"layer {name}": input_file(layer) for name, layer in layers.items()})
def _sidecar_style(layer: Layer) -> tuple[Style, tuple[float, float] | None, tuple[float, float] | None]:
    """Band 1's style for a GeoTIFF's QML, stretched like the coverages' (2nd-98th percentiles),
    from a decimated read (the COG's overviews): (style, colour range, data range)."""
    style = (layer.band_style(1) if hasattr(layer, "band_style") else None) or layer.style
    if style.categories or style.colormap is None:
        return style, layer.valid_range, None
    h, w = layer.shape
    scale = max(1, int(np.ceil(max(h, w) / 1024)))
    v = layer.read(band=1, out_shape=(max(1, h // scale), max(1, w // scale)))
    v = v[np.isfinite(v)]
    if v.size == 0:
        return style, layer.valid_range, None
    lo, hi = (float(x) for x in np.percentile(v, STRETCH_PERCENTILES))
    if not hi > lo:
        lo, hi = float(v.min()), float(v.max())
    if not hi > lo:
        return style, layer.valid_range, None
    return style.replace(vmin=lo, vmax=hi, log=style.log and lo > 0), (lo, hi), (float(v.min()), float(v.max()))


#: The ``crs`` member of the GeoJSON side outputs, as GDAL writes it (GDAL and QGIS read it back as Mars).
GEOJSON_CRS_URN = "urn:ogc:def:crs:IAU::49900"


def _geojson_crs_member() -> dict[str, Any]:
    return {"type": "name", "properties": {"name": GEOJSON_CRS_URN}}


def _flat_coordinates(coords: Any) -> list[list]:
    """The positions of a GeoJSON coordinates array, in order (the lists themselves, to extend)."""
    if coords and isinstance(coords[0], (int, float)):
        return [coords]
    out: list[list] = []
    for c in coords or []:
        out.extend(_flat_coordinates(c))
    return out


def _elevation_raster(rasters: Mapping[str, Layer]) -> str | None:
    """The raster the vertices' elevation comes from when a line has no z: the first in metres."""
    return next((n for n, r in rasters.items() if r.units == "m" and int(getattr(r, "count", 1)) == 1), None)


def _enhanced_geojson(path: Path, frame, rasters: Mapping[str, Layer]) -> dict[str, Any] | None:
    """MMGIS Enhanced GeoJSON: every position ``[lon, lat, elevation, index, raster values...]``.

    The third element of a GeoJSON position is the elevation for every reader (GDAL, QGIS),
    so it is always a true elevation: the geometry's z, or else the value of the elevation
    raster (:func:`_elevation_raster`) under the vertex. Without either there is no honest
    third element, and no enhanced file (None).
    """
    import shapely

    doc = json.loads(path.read_text())
    has_z = bool(shapely.has_z(frame.geometry.values).any()) if len(frame) else False
    xy = shapely.get_coordinates(frame.geometry.values, include_z=has_z)
    extra = {}
    for rname, raster in rasters.items():
        with contextlib.suppress(Exception):
            extra[table_name(rname)] = raster.sample(xy[:, :2])
    source = _elevation_raster(rasters)
    if has_z:
        elevation = xy[:, 2]
    elif source is not None and table_name(source) in extra:
        elevation = extra[table_name(source)]
    else:
        return None
    names = ["longitude", "latitude", "elevation", "index", *extra]
    doc["coord_properties"] = names
    doc.setdefault("crs", _geojson_crs_member())  # the same member as the plain file's
    i = 0
    for feature in doc["features"]:
        positions = _flat_coordinates((feature.get("geometry") or {}).get("coordinates"))
        feature.setdefault("properties", {})["coord_properties"] = names
        for pos in positions:
            del pos[2:]
            pos.append(_json_number(elevation[i] if i < len(elevation) else float("nan")))
            pos.append(i)
            for values in extra.values():
                pos.append(_json_number(values[i] if i < len(values) else float("nan")))
            i += 1
    if i != len(xy):
        raise GisslipError(f"{path}: {i} GeoJSON positions for {len(xy)} vertices")
    return doc


def _json_number(v: float) -> float | None:
    v = float(v)
    return round(v, 6) if math.isfinite(v) else None


def export_geojson(layers: Mapping[str, Layer] | Iterable[Layer], out_dir: str | os.PathLike[str], *,
                   enhanced: bool = True, rasters: Mapping[str, Layer] | Iterable[Layer] | None = None,
                   precision: int = 9) -> list[Path]:
    """Write each vector layer as GeoJSON for web maps, in Mars lon/lat (``IAU_2015:49900``).

    RFC 7946 GeoJSON is WGS 84 by definition, so these files are GeoJSON 2008 with an
    explicit ``crs`` member naming the Mars geographic CRS (``urn:ogc:def:crs:IAU::49900``,
    which GDAL and QGIS read back as Mars); coordinates are x = longitude east, y = latitude,
    degrees, as MMGIS expects, with z only where the layer has it. With ``enhanced``, each
    line layer also gets ``<table>.enhanced.geojson``, MMGIS's Enhanced GeoJSON: every
    position is ``[longitude, latitude, elevation, index, <raster values>...]`` (listed in
    ``coord_properties``): the elevation is the geometry's z, or else the value of the first
    raster in metres in ``rasters`` (the DTM); a line layer with neither gets no enhanced file.
    A ``<table>.qml`` sidecar carries the QGIS style.
    """
    import pyogrio

    out_dir = Path(out_dir)
    layers = _as_mapping(layers)
    rasters = _as_mapping(rasters or {})
    vectors = {name: layer for name, layer in layers.items() if layer.kind is LayerKind.VECTOR}
    _refuse_side_outputs({**layers, **rasters}, _geojson_targets(layers, out_dir))
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for name, layer in vectors.items():
        frame = _integer_ids(_storable(layer.data))
        ensure_mars(frame.crs, source=name)
        lonlat = frame.to_crs(GEOGRAPHIC)
        target = out_dir / f"{table_name(name)}.geojson"
        with _atomic(target) as tmp:
            pyogrio.write_dataframe(lonlat, tmp, driver="GeoJSON",
                                    layer_options={"RFC7946": "NO", "COORDINATE_PRECISION": str(precision),
                                                   "WRITE_NAME": "NO"})
        written.append(target)
        written.append(_write_sidecar_qml(target, vector_qml(layer.style, frame, valid_range=layer.valid_range)))
        doc = _enhanced_geojson(target, frame, rasters) if enhanced and _geometry_family(frame) == "line" else None
        if doc is not None:
            enh = out_dir / f"{table_name(name)}.enhanced.geojson"
            with _atomic(enh) as tmp:
                tmp.write_text(json.dumps(doc, separators=(",", ":"), allow_nan=False))
            written.append(enh)
    return written


# ----------------------------------------------------------------------------------------
# Runs
# ----------------------------------------------------------------------------------------
def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


#: Column of a completed layer: 1 for the features the run's own layer holds, 0 for the others.
IN_RUN_COLUMN = "in_run_layer"


def _completed_layers(scene_layers: Mapping[str, Layer], run_layers: Mapping[str, Layer]) -> dict[str, Layer]:
    """The scene's layers with the run's layers over them; a run layer that keeps only some of
    the scene's features (the matched sand drives of all drives) is completed with the
    others, its own columns null there and :data:`IN_RUN_COLUMN` saying which is which."""
    out = dict(scene_layers)
    for name, layer in run_layers.items():
        full = scene_layers.get(name)
        merged = _complete(full, layer) if full is not None else None
        out[name] = merged if merged is not None else layer
    return out


def _complete(full: Layer, part: Layer) -> Layer | None:
    import pandas as pd

    idc = getattr(part, "id_column", None)
    if full.kind is not LayerKind.VECTOR or part.kind is not LayerKind.VECTOR or not idc:
        return None
    a, b = full.data, part.data
    if idc not in a.columns or idc not in b.columns or len(b) >= len(a) or not b[idc].isin(a[idc]).all():
        return None
    if b.crs is not None and a.crs is not None and not a.crs.equals(b.crs):
        a = a.to_crs(b.crs)
    rest = a[~a[idc].isin(b[idc])]
    merged = pd.concat([b.assign(**{IN_RUN_COLUMN: 1}), rest.assign(**{IN_RUN_COLUMN: 0})], ignore_index=True)
    order = pd.Index(a[idc]).get_indexer(merged[idc])
    merged = merged.iloc[np.argsort(order, kind="stable")].reset_index(drop=True)
    merged = merged[[c for c in merged.columns if c != "geometry"] + ["geometry"]]
    layer = type(part).from_frame(merged.set_geometry("geometry", crs=b.crs), name=part.name, style=part.style)
    layer.path = part.path  # the run's file; the scene's is hashed beside it
    return layer


def _layer_paths(name: str, layer: Layer, base, run_layers: Mapping[str, Layer]) -> dict[str, Any]:
    paths = {f"layer/{name}": input_file(layer)}
    if base is not None and name in run_layers and name in base.layers and base.layers[name].path != layer.path:
        paths[f"layer/{name}/scene"] = input_file(base.layers[name])
    return paths


def export_run(run_dir: str | os.PathLike[str], out_path: str | os.PathLike[str] | None = None, *,
               geotiff_dir: str | os.PathLike[str] | None = None, geojson_dir: str | os.PathLike[str] | None = None,
               cog: bool = True, overviews: bool = True, record: bool = True,
               overview_min_size: int = OVERVIEW_MIN_SIZE) -> ExportResult:
    """Export a run folder (as ``gisslip demo --out DIR`` writes it) into one GeoPackage.

    Parameters
    ----------
    run_dir : path-like
        The run folder (with ``run.json``); see :mod:`gisslip.run`.
    out_path : path-like, optional
        The GeoPackage; ``RUN_DIR/gisslip_run.gpkg`` by default.
    geotiff_dir, geojson_dir : path-like, optional
        Also write each raster as GeoTIFF/COG (:func:`export_rasters`) and each vector
        layer as GeoJSON (:func:`export_geojson`) into these folders.
    cog : bool
        Cloud Optimized GeoTIFFs (else plain tiled GeoTIFFs).
    overviews : bool
        Build GeoPackage coverage overviews (rasters larger than ``overview_min_size``
        cells on a side; see :func:`export_layers`).
    record : bool
        Record the GeoPackage in ``run.json`` (``files.geopackage``) when it is inside the run folder.

    Returns
    -------
    ExportResult
        The tables of the GeoPackage, and in ``files`` the side outputs.

    Notes
    -----
    Tables: every layer of :meth:`gisslip.run.Run.scene` (the input scene and the run's own
    layers), ``training_table`` (when the run recorded ``files.training_table``) and
    ``sites``, a per-site summary of the training table, or else of the first vector layer
    with ``site`` and ``slip_pct`` columns, located at the centroid of that site's features.
    """
    import pandas as pd

    from gisslip.run import Run
    from gisslip.run import record as record_run
    from gisslip.scene import Scene

    t0 = time.perf_counter()
    run = Run.open(run_dir)
    out_path = Path(out_path) if out_path is not None else run.root / DEFAULT_GPKG_NAME
    base = Scene.open(run.scene_path) if run.scene_path else None
    run_layers = run.run_layers()
    layers = _completed_layers(dict(base.layers) if base else {}, run_layers)
    scene = Scene.from_layers(layers, base.crs if base else None, name=base.name if base else run.root.name)
    layers = scene.layers
    tables: dict[str, Any] = {}
    sited = [layer for layer in layers.values() if layer.kind is LayerKind.VECTOR
             and "site" in layer.data.columns and "slip_pct" in layer.data.columns]
    locations = sited[0].data if sited else None
    training = None
    files = run.index.get("files", {})
    if "training_table" in files and (run.root / files["training_table"]).exists():
        try:
            training = pd.read_csv(run.root / files["training_table"])
        except Exception as exc:  # pandas raises many types for malformed CSV
            raise InputError(f"cannot read the training table ({exc})", source=run.root / files["training_table"]) \
                from None
        tables[TRAINING_TABLE] = training
    source = training if training is not None and "site" in training.columns else locations
    if source is not None and "site" in source.columns:
        tables[SITES_TABLE] = (sites_summary(source, locations=locations), SITES_STYLE)
    # run.json is not hashed: it is rewritten after the export (the export records itself in
    # it), so a hash taken here could never match; its content at export time is embedded
    inputs: dict[str, Any] = {}
    if run.scene_path is not None:
        manifest = run.scene_path / "scene.toml" if run.scene_path.is_dir() else run.scene_path
        inputs["scene/manifest"] = manifest
    for name, layer in layers.items():
        for key, path in _layer_paths(name, layer, base, run_layers).items():
            inputs[key] = path
    for name, path in run.models.items():
        inputs[f"model/{name}"] = path
    for key, rel in files.items():
        p = run.root / rel
        if not (key == "geopackage" and same_file(p, out_path)):  # replacing its own earlier export is a rerun
            inputs[f"file/{key}"] = p
    models = {name: _read_json(path) for name, path in run.models.items()}
    metadata = {"run": {"root": str(run.root.resolve()), "index": run.index},
                "models": models, "default_model": run.index.get("default_model"),
                "timings_s": run.index.get("timings_s", {})}
    # every target checked before anything is written (the side outputs too)
    refuse_overwrite([out_path], inputs)
    if geotiff_dir is not None:
        _refuse_side_outputs(layers, _raster_targets(layers, Path(geotiff_dir)))
    if geojson_dir is not None:
        _refuse_side_outputs(layers, _geojson_targets(layers, Path(geojson_dir)))
    result = export_scene(scene, out_path, metadata=metadata, tables=tables, inputs=inputs, overviews=overviews,
                          overview_min_size=overview_min_size)
    side: list[Path] = []
    if geotiff_dir is not None:
        side += export_rasters(layers, geotiff_dir, cog=cog)
    if geojson_dir is not None:
        rasters = {n: lyr for n, lyr in layers.items() if lyr.kind is LayerKind.RASTER}
        side += export_geojson(layers, geojson_dir, rasters=rasters)
    if record:
        with contextlib.suppress(ValueError):
            rel = out_path.resolve().relative_to(run.root.resolve())
            record_run(run.root, files={"geopackage": str(rel)},
                       timings_s={"export": round(time.perf_counter() - t0, 3)})
    return dataclasses.replace(result, files=tuple(side), seconds=time.perf_counter() - t0)
