"""The layer protocol: what every layer plugin provides, and the plugin registry.

A layer is a named dataset with a CRS, a kind (raster, vector or table), units, a valid
range and a default style. Each layer kind is a plugin class registered under the entry
point group ``gisslip.layers``; gisslip's own plugins live in :mod:`gisslip.layers` and a
third-party package adds one the same way, in its ``pyproject.toml``::

    [project.entry-points."gisslip.layers"]
    my_kind = "my_package.layers:MyLayer"

The viewer and the GeoPackage export use only this interface (``kind``, ``style``,
``units``, ``valid_range``, ``read``/``data``, ``sample``, ``zonal``) and never special-case
a layer kind.
"""

from __future__ import annotations

import abc
import dataclasses
import enum
import functools
import gzip
import json
import os
from collections.abc import Iterator, Sequence
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import shapely
from pyproj import CRS

from gisslip.crs import ensure_mars
from gisslip.errors import CRSError, InputError, PluginError, SchemaError
from gisslip.geoinput import geometries_in, points_xy
from gisslip.limits import read_csv_capped
from gisslip.windows import window_for_bounds

__all__ = [
    "LayerKind",
    "Category",
    "Style",
    "Layer",
    "RasterLayer",
    "VectorLayer",
    "TableLayer",
    "plugins",
    "get_plugin",
    "open_layer",
    "ENTRY_POINT_GROUP",
    "LAYER_TAG",
    "check_finite",
    "cells_in_polygons",
    "check_range",
    "numeric_column",
    "caller_index",
]

ENTRY_POINT_GROUP = "gisslip.layers"
#: GeoTIFF metadata tag naming the plugin of a raster gisslip wrote (used when sniffing).
LAYER_TAG = "GISSLIP_LAYER"


class LayerKind(str, enum.Enum):
    """What a layer holds."""

    RASTER = "raster"
    VECTOR = "vector"
    TABLE = "table"


@dataclasses.dataclass(frozen=True)
class Category:
    """One class of a categorical raster or attribute: its value, label and colour."""

    value: int
    label: str
    color: str


@dataclasses.dataclass(frozen=True)
class Style:
    """How a layer is drawn by default (viewer, QGIS styles, legends).

    Parameters
    ----------
    label : str
        Legend title, with units where they apply (e.g. ``"Thermal inertia (J m-2 K-1 s-1/2)"``).
    colormap : str, optional
        A matplotlib colormap name for continuous values.
    vmin, vmax : float, optional
        Colour range; the layer's valid range when None.
    attribute : str, optional
        Vector layers: the column that drives the colour (None: one ``color``).
    color : str
        Single colour of a vector layer without ``attribute``, ``#rrggbb``.
    categories : tuple of Category
        Categorical rasters or attributes: the classes in legend order.
    line_width : float
        Lines and polygon outlines, pixels.
    opacity : float
        0 (transparent) to 1.
    log : bool
        Colour on a log scale (thermal inertia spans decades).
    """

    label: str
    colormap: str | None = None
    vmin: float | None = None
    vmax: float | None = None
    attribute: str | None = None
    color: str = "#ffffff"
    categories: tuple[Category, ...] = ()
    line_width: float = 2.0
    opacity: float = 1.0
    log: bool = False

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (categories as lists)."""
        d = dataclasses.asdict(self)
        d["categories"] = [dataclasses.asdict(c) for c in self.categories]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Style:
        d = dict(d)
        d["categories"] = tuple(Category(**c) for c in d.get("categories", ()))
        return cls(**d)

    def replace(self, **changes: Any) -> Style:
        return dataclasses.replace(self, **changes)

    def colorize(self, values: Any, *, valid_range: tuple[float, float] | None = None) -> np.ndarray:
        """RGBA colours (uint8, shape (..., 4)) for ``values``; NaN is transparent.

        The one place where values become colours: the viewer, legends and exports call it.
        """
        from matplotlib import colormaps
        from matplotlib.colors import to_rgba

        v = np.asarray(values, dtype=float)
        out = np.zeros(v.shape + (4,), np.uint8)
        finite = np.isfinite(v)
        if self.categories:
            for cat in self.categories:
                out[finite & (v == cat.value)] = np.round(np.array(to_rgba(cat.color)) * 255).astype(np.uint8)
            return out
        if self.colormap is None:
            out[finite] = np.round(np.array(to_rgba(self.color)) * 255).astype(np.uint8)
            return out
        lo, hi = self.range(valid_range)
        if self.log:
            lo, hi = np.log10(max(lo, 1e-12)), np.log10(max(hi, 1e-12))
            with np.errstate(divide="ignore", invalid="ignore"):
                v = np.log10(v)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.clip((v - lo) / (hi - lo if hi > lo else 1.0), 0.0, 1.0)
        rgba = colormaps[self.colormap](np.where(finite, t, 0.0), bytes=True)
        out[finite] = rgba[finite]
        return out

    def range(self, valid_range: tuple[float, float] | None = None) -> tuple[float, float]:
        """The colour range: ``vmin``/``vmax``, else ``valid_range``, else (0, 1)."""
        lo, hi = valid_range if valid_range is not None else (0.0, 1.0)
        return (float(self.vmin if self.vmin is not None else lo), float(self.vmax if self.vmax is not None else hi))


class Layer(abc.ABC):
    """Base of every layer plugin.

    Subclasses set the class attributes and implement :meth:`validate` (called by
    :meth:`open`), :meth:`sample` and :meth:`zonal`. Construct layers with :meth:`open`.

    Attributes
    ----------
    plugin : str
        The entry-point name the plugin is registered under.
    kind : LayerKind
    units : str
        Units of the layer's values (``""`` for none).
    valid_range : tuple of float or None
        Values outside it are invalid input.
    default_style : Style
    """

    plugin: ClassVar[str] = ""
    kind: ClassVar[LayerKind]
    units: ClassVar[str] = ""
    valid_range: ClassVar[tuple[float, float] | None] = None
    default_style: ClassVar[Style] = Style(label="layer")
    description: ClassVar[str] = ""
    #: File suffixes the plugin claims when sniffing (lower case, with the dot).
    suffixes: ClassVar[tuple[str, ...]] = ()
    #: CRS assumed when the file declares none (None: a missing CRS is an error).
    implied_crs: ClassVar[Any] = None

    def __init__(self, path: str | os.PathLike[str], *, name: str | None = None, crs: Any = None,
                 style: Style | None = None, **options: Any) -> None:
        self.path = Path(path)
        self.name = name or self.path.stem
        self.style = style or self.default_style
        self.options = options
        self._crs_override = crs

    @classmethod
    def open(cls, path: str | os.PathLike[str], *, name: str | None = None, crs: Any = None,
             style: Style | None = None, **options: Any) -> Layer:
        """Open and validate a layer file.

        Parameters
        ----------
        path : path-like
            The layer's file.
        name : str, optional
            Layer name; the file stem by default.
        crs : optional
            CRS to use when the file declares none (an explicit Earth CRS in the file is
            still refused).
        style : Style, optional
            Overrides :attr:`default_style`.
        **options
            Plugin-specific options.
        """
        path = Path(path)
        if not path.exists():
            raise InputError(f"file not found (for a {cls.plugin or cls.__name__} layer)", source=path)
        layer = cls(path, name=name, crs=crs, style=style, **options)
        layer.validate()
        return layer

    @classmethod
    def sniff(cls, path: Path) -> bool:
        """True when this plugin recognises ``path`` (used by :func:`open_layer` without a plugin)."""
        return False

    @abc.abstractmethod
    def validate(self) -> None:
        """Read what is needed and raise a :mod:`gisslip.errors` exception on bad input."""

    @property
    @abc.abstractmethod
    def crs(self) -> CRS:
        """The layer's Mars CRS."""

    @property
    @abc.abstractmethod
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) in the layer's CRS."""

    @abc.abstractmethod
    def sample(self, points: Any) -> Any:
        """Values at points (rasters: an array; vectors: the features under each point)."""

    @abc.abstractmethod
    def zonal(self, polygons: Any, stats: Sequence[str] = ("mean", "std", "min", "max", "count")) -> Any:
        """Statistics of the layer over each polygon, as a DataFrame with one row per polygon."""

    def _resolve_crs(self, declared: Any) -> CRS:
        """The declared CRS, else the override, else the plugin's implied CRS, checked for Mars."""
        crs = declared if declared is not None else (self._crs_override if self._crs_override is not None else self.implied_crs)
        return ensure_mars(crs, source=self.path)

    def info(self) -> dict[str, Any]:
        """A JSON-ready summary (``gisslip info``, metadata in exports)."""
        return {"name": self.name, "plugin": self.plugin, "kind": self.kind.value, "path": str(self.path),
                "crs": self.crs.name if self.crs is not None else None,
                "crs_units": "deg" if self.crs is not None and self.crs.is_geographic else "m", "units": self.units, "valid_range": self.valid_range,
                "bounds": [round(b, 3) for b in self.bounds]}

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name!r} ({self.plugin}, {self.kind.value}) {self.path}>"


class RasterLayer(Layer):
    """A raster layer read through rasterio, one band by default.

    Rasters are opened lazily, inside ``with`` blocks; nothing reads the whole raster
    unless asked (:meth:`read` without a window).
    """

    kind = LayerKind.RASTER
    suffixes = (".tif", ".tiff", ".img", ".lbl", ".vrt", ".jp2", ".cub", ".xml")
    #: GDAL drivers whose files a raster plugin claims (GeoTIFF/COG, PDS3, PDS4, ISIS cubes, ...).
    drivers: ClassVar[tuple[str, ...]] = ("GTiff", "COG", "PDS", "PDS4", "ISIS3", "ISIS2", "VICAR", "VRT",
                                           "JP2OpenJPEG")
    #: Numpy dtype kinds accepted for band values ("f" float, "u" unsigned, "i" signed).
    dtype_kinds: ClassVar[str] = "fiu"
    band_count: ClassVar[tuple[int, ...]] = (1,)
    #: Lower-case substrings of a file name this plugin claims when a raster has no tag.
    name_patterns: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def sniff(cls, path: Path) -> bool:
        if path.suffix.lower() not in cls.suffixes:
            return False
        import rasterio

        from gisslip.raster_io import unreadable_raster_errors

        try:
            with rasterio.open(path) as ds:  # GDAL tells the format by content, not by name
                tag, driver = ds.tags().get(LAYER_TAG), ds.driver
        except unreadable_raster_errors():
            return False
        if driver not in cls.drivers:
            return False
        if tag is not None:
            return tag == cls.plugin
        return any(p in path.name.lower() for p in cls.name_patterns)

    def validate(self) -> None:
        import rasterio

        from gisslip.raster_io import unreadable_raster_errors

        try:
            with rasterio.open(self.path) as ds:
                self._profile = dict(ds.profile)
                self._crs = self._resolve_crs(ds.crs)
                self._transform = ds.transform
                self._shape = (ds.height, ds.width)
                self._nodata = ds.nodata
                self._count = ds.count
                self._dtype = np.dtype(ds.dtypes[0])
                self._tags = ds.tags()
                self._descriptions = ds.descriptions
                self._band_units = ds.units
                # a short band name (GDAL keeps only descriptions): the NAME tag gisslip writes
                self._band_names = tuple(ds.tags(i + 1).get("NAME") for i in range(ds.count))
        except unreadable_raster_errors() as exc:
            raise InputError(f"cannot read as a raster ({exc})", source=self.path) from None
        if self._count not in self.band_count:
            raise SchemaError(f"expected {' or '.join(map(str, self.band_count))} band(s), found {self._count}",
                              source=self.path, field="bands")
        if self._dtype.kind not in self.dtype_kinds:
            raise SchemaError(f"expected a band type of kind {self.dtype_kinds!r}, found {self._dtype}",
                              source=self.path, field="band 1")
        if self._transform.b != 0 or self._transform.d != 0:
            raise InputError("rotated rasters are not supported; warp to a north-up grid first",
                             source=self.path, field="geotransform")
        self._check_value_range()

    def _check_value_range(self) -> None:
        """Check values against :attr:`valid_range` on a decimated read (never the whole raster)."""
        if self.valid_range is None:
            return
        h, w = self._shape
        scale = max(1, int(np.ceil(max(h, w) / 1024)))
        preview = self.read(band=1, out_shape=(max(1, h // scale), max(1, w // scale)))
        finite = preview[np.isfinite(preview)]
        if finite.size == 0:
            raise InputError("no valid cells (every cell is nodata)", source=self.path, field="band 1")
        lo, hi = self.valid_range
        if finite.min() < lo or finite.max() > hi:
            raise InputError(f"values {finite.min():g} to {finite.max():g} {self.units} fall outside the valid range "
                             f"[{lo:g}, {hi:g}] {self.units}; is nodata set?", source=self.path, field="band 1")

    # --- properties -----------------------------------------------------------------
    @property
    def crs(self) -> CRS:
        return self._crs

    @property
    def transform(self):
        return self._transform

    @property
    def shape(self) -> tuple[int, int]:
        return self._shape

    @property
    def nodata(self) -> float | None:
        return self._nodata

    @property
    def count(self) -> int:
        return self._count

    @property
    def dtype(self) -> np.dtype:
        return self._dtype

    @property
    def res(self) -> tuple[float, float]:
        return (abs(self._transform.a), abs(self._transform.e))

    @property
    def descriptions(self) -> tuple[str | None, ...]:
        return tuple(self._descriptions)

    def info(self) -> dict[str, Any]:
        """The base summary plus the grid: size, resolution, data type, nodata and each band."""
        h, w = self.shape
        bands = [{"band": b, "name": self.band_name(b), "description": self.descriptions[b - 1]
                  if b - 1 < len(self.descriptions) else None, "units": self.band_units(b)}
                 for b in range(1, self.count + 1)]
        return {**super().info(), "width": w, "height": h, "res": list(self.res), "dtype": str(self.dtype),
                "nodata": self.nodata, "bands": bands}

    def band_name(self, band: int) -> str | None:
        """A short identifier of one band (its ``NAME`` tag), when the file has one."""
        return self._band_names[band - 1] if band - 1 < len(self._band_names) else None

    def band_units(self, band: int) -> str:
        """Units of one band: the file's own band unit, else the layer's :attr:`units`."""
        own = self._band_units[band - 1] if band - 1 < len(self._band_units) else None
        return own or self.units

    def band_style(self, band: int) -> Style | None:
        """The style of one band, when the plugin knows it (None: derive one from the data).

        Band 1 of a single-band layer is :attr:`style`; multi-band plugins override this.
        """
        return self.style if band == 1 else None

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        h, w = self._shape
        x0, y0 = self._transform @ (0, 0)
        x1, y1 = self._transform @ (w, h)
        return (min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1))

    def warped(self, crs: Any, resampling: str | None = None) -> RasterLayer:
        """This raster seen in another Mars CRS, through a warped view (:mod:`gisslip.raster_warp`).

        ``resampling`` None: nearest for a categorical raster, bilinear otherwise. The
        returned layer reads the warped VRT; :attr:`source_path` and :attr:`resampling` say
        what it warps and how.
        """
        from gisslip.raster_warp import default_resampling, warped_vrt

        how = resampling or default_resampling(bool(self.style.categories) or self._dtype.kind in "iu"
                                               and self.units == "class")
        vrt = warped_vrt(self.path, crs, how, src_crs=self.crs)
        layer = type(self).open(vrt, name=self.name, style=self.style, **self.options)
        layer.source_path, layer.resampling = self.path, how
        return layer

    #: The file a warped layer warps (None: the layer reads its own file).
    source_path: Path | None = None
    #: The resampling of a warped layer.
    resampling: str | None = None

    # --- reading --------------------------------------------------------------------
    def dataset(self):
        """The open rasterio dataset, as a context manager: ``with layer.dataset() as ds:``."""
        import rasterio

        return rasterio.open(self.path)

    def read(self, window: Any = None, *, band: int | None = 1, out_shape: tuple[int, int] | None = None,
             resampling: str = "nearest") -> np.ndarray:
        """Band values as float64 with NaN for nodata (``band=None``: all bands, first axis).

        Parameters
        ----------
        window : rasterio.windows.Window, optional
            The block to read; the whole raster when None.
        out_shape : (rows, cols), optional
            Decimated read (GDAL overviews when present), for previews.
        resampling : str
            rasterio resampling name used with ``out_shape``.
        """
        from rasterio.enums import Resampling

        from gisslip.raster_io import unreadable_raster_errors

        indexes = band if band is not None else list(range(1, self._count + 1))
        try:
            with self.dataset() as ds:
                kw: dict[str, Any] = {"window": window, "masked": True}
                if out_shape is not None:
                    kw["out_shape"] = (out_shape if band is not None else (self._count, *out_shape))
                    kw["resampling"] = Resampling[resampling]
                arr = ds.read(indexes, **kw)
        except unreadable_raster_errors() as exc:  # a damaged block (a truncated file)
            raise InputError(f"cannot read the raster's cells ({exc})", source=self.path, field=f"band {band}") from None
        return np.ma.filled(arr.astype(np.float64), np.nan)

    def sample(self, points: Any, *, band: int = 1) -> np.ndarray:
        """Values of the cell under each point (NaN for nodata or outside the raster)."""
        xy = points_xy(points, self._crs)
        out = np.full(len(xy), np.nan)
        if len(xy) == 0:
            return out
        rows, cols = self._rowcol(xy)
        inside = (rows >= 0) & (rows < self._shape[0]) & (cols >= 0) & (cols < self._shape[1])
        if inside.any():
            r0, r1, c0, c1 = rows[inside].min(), rows[inside].max(), cols[inside].min(), cols[inside].max()
            if (r1 - r0 + 1) * (c1 - c0 + 1) <= 25_000_000:
                from rasterio.windows import Window

                block = self.read(Window(c0, r0, c1 - c0 + 1, r1 - r0 + 1), band=band)
                out[inside] = block[rows[inside] - r0, cols[inside] - c0]
            else:  # scattered points over a huge raster: let GDAL fetch each cell
                with self.dataset() as ds:
                    vals = np.array([v[0] for v in ds.sample(xy[inside], indexes=band, masked=True)], dtype=object)
                out[inside] = [np.nan if v is np.ma.masked else float(v) for v in vals]
        return out

    def _rowcol(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cols, rows = ~self._transform @ (xy[:, 0], xy[:, 1])
        return np.floor(rows).astype(np.int64), np.floor(cols).astype(np.int64)

    def zonal(self, polygons: Any, stats: Sequence[str] = ("mean", "std", "min", "max", "count"), *,
              band: int = 1):
        """Statistics of the cells whose centres fall inside each polygon.

        Cells are matched to polygons with a spatial index on cell centres, block by block,
        so overlapping polygons (GTS footprints overlap) each get all of their cells.

        Returns
        -------
        pandas.DataFrame
            One row per polygon, columns ``stats`` (NaN where a polygon covers no valid cell).
        """
        import pandas as pd

        known = {"mean", "std", "min", "max", "count", "sum", "median", "mode"}
        unknown = set(stats) - known
        if unknown:
            raise InputError(f"unknown statistics {sorted(unknown)}; expected some of {sorted(known)}", source="stats")
        geoms = geometries_in(polygons, self._crs, source="polygons")
        n = len(geoms)
        result = {s: np.full(n, np.nan) for s in stats}
        if "count" in result:
            result["count"][:] = 0
        for idx, values in self._cells_per_polygon(geoms, band):
            for s in stats:
                result[s][idx] = _reduce(values, s)
        return pd.DataFrame(result, index=caller_index(polygons, n))

    def _cells_per_polygon(self, geoms: np.ndarray, band: int) -> Iterator[tuple[int, np.ndarray]]:
        """(polygon index, valid cell values) for each polygon, block by block."""
        valid = ~shapely.is_missing(geoms) & ~shapely.is_empty(geoms)
        if not valid.any():
            return
        b = shapely.bounds(geoms[valid])
        order = np.flatnonzero(valid)[np.lexsort(((b[:, 1] + b[:, 3]) / 2, (b[:, 0] + b[:, 2]) / 2))]
        for chunk in np.array_split(order, max(1, len(order) // 256)):
            cb = shapely.bounds(geoms[chunk])
            win = window_for_bounds(self._transform, self._shape[1], self._shape[0],
                                    (cb[:, 0].min(), cb[:, 1].min(), cb[:, 2].max(), cb[:, 3].max()))
            if win is None:
                continue
            block = self.read(win, band=band)
            poly_j, rows, cols = cells_in_polygons(self.dataset_window_transform(win), block.shape, geoms[chunk])
            vals = block[rows, cols]
            ok = np.isfinite(vals)
            poly_j, vals = poly_j[ok], vals[ok]
            splits = np.flatnonzero(np.diff(poly_j)) + 1
            for j, v in zip(poly_j[np.r_[0, splits]] if len(poly_j) else [], np.split(vals, splits)):
                yield int(chunk[j]), v

    def dataset_window_transform(self, window) -> Any:
        """The affine transform of a window of this raster."""
        from rasterio.windows import transform as window_transform

        return window_transform(window, self._transform)


def cells_in_polygons(transform: Any, shape: tuple[int, int], polygons: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cells of a grid whose centres fall inside each polygon.

    Parameters
    ----------
    transform : affine.Affine
        North-up grid transform.
    shape : (rows, cols)
    polygons : array of shapely geometries

    Returns
    -------
    polygon_index, row, col : ndarray of int
        One entry per (polygon, cell) pair, sorted by polygon; overlapping polygons each
        get their cells.
    """
    geoms = np.atleast_1d(np.asarray(polygons, dtype=object))
    out = (np.empty(0, np.int64),) * 3
    if geoms.size == 0:
        return out
    tree = shapely.STRtree(geoms)
    b = shapely.bounds(geoms)
    win = window_for_bounds(transform, shape[1], shape[0], (b[:, 0].min(), b[:, 1].min(), b[:, 2].max(), b[:, 3].max()))
    if win is None:
        return out
    rows = win.row_off + np.arange(win.height)
    cols = win.col_off + np.arange(win.width)
    cc, rr = np.meshgrid(cols, rows)
    x, y = transform @ (cc.ravel() + 0.5, rr.ravel() + 0.5)
    cell_i, poly_j = tree.query(shapely.points(x, y), predicate="within")
    order = np.argsort(poly_j, kind="stable")
    return poly_j[order], rr.ravel()[cell_i[order]], cc.ravel()[cell_i[order]]


def _reduce(values: np.ndarray, stat: str) -> float:
    if stat == "count":
        return float(values.size)
    if values.size == 0:
        return float("nan")
    if stat == "mode":  # categorical rasters: the most common value (smallest on ties)
        uniq, counts = np.unique(values, return_counts=True)
        return float(uniq[np.argmax(counts)])
    return float({"mean": np.mean, "std": np.std, "min": np.min, "max": np.max, "sum": np.sum,
                  "median": np.median}[stat](values))


class VectorLayer(Layer):
    """A vector layer read with pyogrio into a GeoDataFrame (``.data``).

    Subclasses declare :attr:`required_columns` (name: numpy dtype kinds accepted) and
    :attr:`geometry_types`, and may normalise columns in :meth:`normalise`.
    """

    kind = LayerKind.VECTOR
    suffixes = (".gpkg", ".geojson", ".json", ".shp", ".fgb")
    required_columns: ClassVar[dict[str, str]] = {}
    geometry_types: ClassVar[tuple[str, ...]] = ()
    #: Column that identifies a feature (kept through queries and exports).
    id_column: ClassVar[str | None] = None
    #: Fewest features a usable file holds (a pose table without poses is not input).
    min_rows: ClassVar[int] = 0

    def validate(self) -> None:
        if self.path.suffix.lower() == ".csv":
            table = _read_csv(self.path)
            if len(table) < self.min_rows:
                raise InputError(f"no rows; expected at least {self.min_rows} feature(s)", source=self.path)
            frame, declared = self.geometry_from_table(table), None
        else:
            frame, declared = _read_vector(self.path, self.options.get("layer"))
        if len(frame) < self.min_rows:
            raise InputError(f"no features; expected at least {self.min_rows}", source=self.path)
        crs = self._resolve_crs(declared)
        _check_lonlat_extent(frame, crs, self.path)
        frame = frame.set_crs(crs, allow_override=True)
        frame = self.normalise(frame)
        _check_columns(frame, self.required_columns, self.path)
        if self.geometry_types and len(frame):
            types = set(frame.geometry.geom_type.dropna().unique())
            if not types <= set(self.geometry_types):
                raise SchemaError(f"expected geometries of type {'/'.join(self.geometry_types)}, found {sorted(types)}",
                                  source=self.path, field="geometry")
        self._check_values(frame)
        self._data = frame

    @classmethod
    def from_frame(cls, frame, *, name: str = "layer", style: Style | None = None) -> VectorLayer:
        """A layer of this kind around an in-memory GeoDataFrame (validated like a file)."""
        layer = cls(Path(f"<memory:{name}>"), name=name, style=style)
        frame = frame.set_crs(ensure_mars(frame.crs, source=name), allow_override=True)
        frame = layer.normalise(frame)
        _check_columns(frame, cls.required_columns, name)
        layer._check_values(frame)
        layer._data = frame
        return layer

    def normalise(self, frame):
        """Map a file's own column names onto gisslip's schema (override in plugins)."""
        return frame

    def geometry_from_table(self, frame):
        """Build geometry for a CSV of this layer kind (override in plugins that read CSV)."""
        raise SchemaError(f"a {self.plugin} layer needs geometry; give a GeoPackage or GeoJSON", source=self.path)

    def _check_values(self, frame) -> None:
        """Check value ranges (override in plugins)."""

    @property
    def data(self):
        """The features as a GeoDataFrame in :attr:`crs`."""
        return self._data

    @property
    def crs(self) -> CRS:
        return self._data.crs

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return tuple(float(b) for b in self._data.total_bounds) if len(self._data) else (np.nan,) * 4

    def info(self) -> dict[str, Any]:
        """The base summary plus the features: their count, geometry types and fields."""
        frame = self._data
        geometry = frame.geometry.name if hasattr(frame, "geometry") and self.kind is not LayerKind.TABLE else None
        fields = {str(c): str(t) for c, t in frame.dtypes.items() if c != geometry}
        types = sorted(set(frame.geometry.geom_type.dropna())) if geometry else []
        return {**super().info(), "count": int(len(frame)), "geometry_types": types, "fields": fields}

    def to_crs(self, crs: Any) -> VectorLayer:
        """A copy of this layer with its features in another Mars CRS."""
        crs = ensure_mars(crs, source=self.name)
        clone = object.__new__(type(self))
        clone.__dict__.update(self.__dict__)
        clone._data = self._data.to_crs(crs)
        return clone

    def sample(self, points: Any):
        """The features under each point: a GeoDataFrame with ``point_index`` per match."""
        import geopandas as gpd

        xy = points_xy(points, self.crs)
        pts = gpd.GeoDataFrame({"point_index": np.arange(len(xy))}, geometry=shapely.points(xy), crs=self.crs)
        joined = gpd.sjoin(pts, self._data, how="inner", predicate="intersects")
        return self._data.loc[joined["index_right"].values].assign(point_index=joined["point_index"].values)

    def within(self, geometry: Any, distance: float = 0.0):
        """Features within ``distance`` metres of ``geometry`` (0: intersecting it)."""
        if not (np.isfinite(distance) and distance >= 0):
            raise InputError(f"expected a finite distance >= 0 m, got {distance!r}", source="distance")
        geoms = geometries_in(geometry, self.crs, source="geometry")
        if len(geoms) != 1 or shapely.is_missing(geoms[0]):
            raise InputError(f"expected one geometry, got {len(geoms)}", source="geometry")
        geom = geoms[0].buffer(distance) if distance > 0 else geoms[0]
        hits = self._data.sindex.query(geom, predicate="intersects")
        return self._data.iloc[np.sort(hits)]

    def zonal(self, polygons: Any, stats: Sequence[str] = ("count",)):
        """Per polygon: the number of features intersecting it (``count``)."""
        import pandas as pd

        geoms = geometries_in(polygons, self.crs, source="polygons")
        poly_i, _ = self._data.sindex.query(geoms, predicate="intersects")
        return pd.DataFrame({"count": np.bincount(poly_i, minlength=len(geoms)).astype(float)},
                            index=caller_index(polygons, len(geoms)))


class TableLayer(VectorLayer):
    """A table without geometry of its own (a CSV), such as GTS sample series."""

    kind = LayerKind.TABLE
    suffixes = (".csv",)

    def validate(self) -> None:
        frame = self.normalise(_read_csv(self.path))
        _check_columns(frame, self.required_columns, self.path)
        self._check_values(frame)
        self._data = frame
        self._crs = self._resolve_crs(None) if (self._crs_override or self.implied_crs) else None

    @property
    def crs(self) -> CRS:
        return self._crs

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return (np.nan,) * 4

    def sample(self, points: Any):
        raise InputError("a table layer has no geometry to sample", source=self.name)

    def zonal(self, polygons: Any, stats: Sequence[str] = ("count",)):
        raise InputError("a table layer has no geometry for zonal statistics", source=self.name)


def caller_index(values: Any, n: int) -> Any:
    """The pandas index of ``values`` (a GeoSeries, GeoDataFrame or Series) when it has ``n`` rows, else None.

    A query's result rows keep it, so that they join back onto what the caller passed in.
    """
    index = getattr(values, "index", None) if hasattr(values, "iloc") else None
    return index if index is not None and len(index) == n else None


def numeric_column(frame, column: str, source: Any) -> np.ndarray:
    """A column as float64, refusing text that is not a number (``8143259.0x``, ``5OO``), naming the row.

    Empty cells become NaN (the finite checks name them).
    """
    import pandas as pd

    raw = frame[column]
    if raw.dtype.kind in "fiub":
        return np.asarray(raw, dtype=float)
    values = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=float, na_value=np.nan)
    text = raw.astype(str).str.strip()
    bad = np.isnan(values) & raw.notna().to_numpy() & (text != "").to_numpy() & (text.str.lower() != "nan").to_numpy()
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise SchemaError(f"expected numbers, found {str(raw.iloc[row])[:40]!r} in row {row} ({int(bad.sum())} bad rows)",
                          source=source, field=column)
    return values


def check_finite(frame, columns: Sequence[str], source: Any) -> None:
    """Refuse NaN or infinite values in numeric ``columns``, naming the first bad row."""
    for column in columns:
        if column not in frame.columns:
            continue
        values = numeric_column(frame, column, source)
        bad = ~np.isfinite(values)
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise InputError(f"expected finite values, found {values[row]} in row {row} "
                             f"({int(bad.sum())} bad rows)", source=source, field=column)


def check_range(frame, column: str, lo: float, hi: float, source: Any, units: str = "") -> None:
    """Refuse values of ``column`` outside [lo, hi], naming the first bad row."""
    if column not in frame.columns:
        return
    values = numeric_column(frame, column, source)
    bad = (values < lo) | (values > hi)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise InputError(f"expected values in [{lo:g}, {hi:g}]{' ' + units if units else ''}, "
                         f"found {values[row]:g} in row {row}", source=source, field=column)


def _read_csv(path: Path):
    return read_csv_capped(path, "CSV table")


def _read_vector(path: Path, layer: str | None = None):
    """Read a vector file; return (GeoDataFrame, declared CRS or None).

    A GeoJSON file without a ``crs`` member declares nothing: pyogrio reports the RFC 7946
    default (WGS 84) for it, but Mars GeoJSON (MMGIS) is lon/lat on Mars, so the layer's
    implied CRS applies instead. An explicit Earth CRS is still refused.
    """
    import pyogrio

    source = f"/vsigzip/{path}" if path.suffix.lower() == ".gz" else path  # GDAL reads gzip itself
    try:
        frame = pyogrio.read_dataframe(source, layer=layer)
    except Exception as exc:  # pyogrio raises DataSourceError and friends
        raise InputError(f"cannot read as a vector file ({exc})", source=path) from None
    declared = frame.crs
    if data_suffix(path) in (".geojson", ".json") and not _geojson_declares_crs(path):
        declared = None
    return frame, declared


def data_suffix(path: Path) -> str:
    """The suffix naming a file's format, under a ``.gz`` (``a.geojson.gz`` -> ``.geojson``).

    >>> data_suffix(Path("MSL_traverse.geojson.gz")), data_suffix(Path("poses.CSV"))
    ('.geojson', '.csv')
    """
    suffixes = [s.lower() for s in path.suffixes]
    if len(suffixes) >= 2 and suffixes[-1] == ".gz":
        return suffixes[-2]
    return suffixes[-1] if suffixes else ""


def _check_lonlat_extent(frame, crs: CRS, source: Path) -> None:
    """Refuse coordinates in a geographic CRS that cannot be longitude/latitude (metres read as degrees)."""
    if not crs.is_geographic or len(frame) == 0:
        return
    xmin, ymin, xmax, ymax = frame.total_bounds
    if not (np.isfinite([xmin, ymin, xmax, ymax]).all() and -360 <= xmin <= xmax <= 360 and -90 <= ymin <= ymax <= 90):
        raise CRSError(f"coordinates x {xmin:.6g} to {xmax:.6g}, y {ymin:.6g} to {ymax:.6g} cannot be lon/lat "
                       f"degrees of {crs.name!r}; declare the file's projected CRS (a GeoJSON 'crs' member)",
                       source=source, field="geometry")


def _geojson_declares_crs(path: Path) -> bool:
    opener = gzip.open if path.suffix.lower() == ".gz" else open
    with opener(path, "rb") as fh:
        head = fh.read(1 << 16)
        if b'"crs"' not in head:
            return False
        fh.seek(0)
        body = fh.read()
    try:
        return "crs" in json.loads(body)
    except ValueError:
        return True


def _check_columns(frame, required: dict[str, str], source: Path) -> None:
    for column, kinds in required.items():
        if column not in frame.columns:
            raise SchemaError(f"missing column; expected columns {sorted(required)}", source=source, field=column)
        kind = np.asarray(frame[column]).dtype.kind
        if kinds and kind not in kinds:
            raise SchemaError(f"expected a column of kind {kinds!r} (f float, i/u integer, b bool, O text), "
                              f"found dtype {frame[column].dtype}", source=source, field=column)


@functools.cache
def plugins() -> dict[str, type[Layer]]:
    """Layer plugins registered under the ``gisslip.layers`` entry-point group, by name."""
    found: dict[str, type[Layer]] = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            cls = ep.load()
        except Exception as exc:
            raise PluginError(f"layer plugin {ep.name!r} ({ep.value}) failed to load: {exc}") from exc
        if not (isinstance(cls, type) and issubclass(cls, Layer)):
            raise PluginError(f"layer plugin {ep.name!r} ({ep.value}) is not a gisslip.layer.Layer subclass")
        cls.plugin = ep.name
        found[ep.name] = cls
    return found


def get_plugin(name: str) -> type[Layer]:
    """The plugin class registered as ``name``."""
    registry = plugins()
    if name not in registry:
        raise PluginError(f"unknown layer plugin {name!r}; known plugins: {', '.join(sorted(registry))}")
    return registry[name]


def open_layer(path: str | os.PathLike[str], plugin: str | None = None, **kwargs: Any) -> Layer:
    """Open a layer file with a named plugin, or the first plugin that recognises it.

    Parameters
    ----------
    path : path-like
    plugin : str, optional
        Entry-point name (``gisslip.layer.plugins()`` lists them).
    **kwargs
        Passed to :meth:`Layer.open` (``name``, ``crs``, ``style``, plugin options).

    Examples
    --------
    >>> layer = open_layer("traverse.geojson", plugin="traverse")  # doctest: +SKIP
    """
    path = Path(path)
    if plugin is not None:
        return get_plugin(plugin).open(path, **kwargs)
    if not path.exists():
        raise InputError("file not found", source=path)
    for cls in plugins().values():
        if cls.sniff(path):
            return cls.open(path, **kwargs)
    raise PluginError(f"{path}: no layer plugin recognises this file; name one with plugin= "
                      f"({', '.join(sorted(plugins()))})")
