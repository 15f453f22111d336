"""Raster layers: a band of a GDAL raster read through rasterio, sampled and summarised.

:class:`RasterLayer` is the kind every raster plugin derives from (:mod:`gisslip.layers.rasters`);
the protocol it implements is :class:`gisslip.layer.Layer`.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import shapely
from pyproj import CRS

from gisslip.errors import InputError, SchemaError
from gisslip.geoinput import geometries_in, points_xy
from gisslip.layer import LAYER_TAG, Layer, LayerKind, caller_index
from gisslip.windows import window_for_bounds

__all__ = ["RasterLayer", "cells_in_polygons"]


class RasterLayer(Layer):
    """A raster layer read through rasterio, one band by default.

    Rasters are opened lazily, inside ``with`` blocks; nothing reads the whole raster
    unless asked (:meth:`read` without a window).
    """

    kind = LayerKind.RASTER
    suffixes: ClassVar[tuple[str, ...]] = (".tif", ".tiff", ".img", ".lbl", ".vrt", ".jp2", ".cub", ".xml")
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
            with rasterio.open(self.path) as ds:  # opened once (15-30 ms for a Mars CRS), unless a PDS3 label
                viewed = self._view_pds3(ds)
                if not viewed:
                    self._read_header(ds)
            if viewed:  # the label's checked view
                with rasterio.open(self.path) as ds:
                    self._read_header(ds)
        except unreadable_raster_errors() as exc:
            raise InputError(f"cannot read as a raster ({exc})", source=self.user_path) from None
        self._adapt_to_file()
        if self._count not in self.band_count:
            raise SchemaError(f"expected {' or '.join(map(str, self.band_count))} band(s), found {self._count}",
                              source=self.user_path, field="bands")
        if self._dtype.kind not in self.dtype_kinds:
            raise SchemaError(f"expected a band type of kind {self.dtype_kinds!r}, found {self._dtype}",
                              source=self.user_path, field="band 1")
        if self._transform.b != 0 or self._transform.d != 0:
            raise InputError("rotated rasters are not supported; warp to a north-up grid first",
                             source=self.user_path, field="geotransform")
        self.values_checked = False
        if not self._view and self._shape[0] * self._shape[1] <= self.check_max_cells:
            self.check_values()

    def _read_header(self, ds: Any) -> None:
        """The grid, CRS, nodata, bands and tags of an open dataset."""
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
        self._scales, self._offsets = tuple(ds.scales), tuple(ds.offsets)
        # a short band name (GDAL keeps only descriptions): the NAME tag gisslip writes
        self._band_names = tuple(ds.tags(i + 1).get("NAME") for i in range(ds.count))

    def _view_pds3(self, ds: Any) -> bool:
        """Read a PDS3 label (``ds``, open) through its checked view (:func:`gisslip.pds3.pds3_view`): the
        label's grid, nodata, scaling and band names, whatever GDAL's configuration; :attr:`source_path`
        keeps the label. True when the layer now reads the view."""
        from gisslip.pds3 import is_pds3, pds3_view

        if not is_pds3(ds):
            return False
        self.source_path, self.path = self.path, pds3_view(self.path)
        return True

    def _adapt_to_file(self) -> None:
        """Hook for a plugin whose units or style follow the file (an ortho scaled to I/F); called
        after the file's metadata is read, before its values are checked."""

    #: Units of :meth:`read` with ``scaled=True`` (None: the same as :attr:`units`).
    scaled_units: str | None = None

    @property
    def user_path(self) -> Path:
        """The file the user gave (a PDS3 label, or the raster a warped view warps), for messages."""
        return self.source_path or self.path

    @property
    def scales_offsets(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Each band's GDAL scale and offset (value = stored * scale + offset; :meth:`read` applies them)."""
        return self._scales, self._offsets

    #: Rasters of more cells are not read when opened: a scene checks their values under it
    #: (:meth:`check_values` on its view), so a mosaic tile is never read whole.
    check_max_cells: ClassVar[int] = 2048 * 2048
    #: False while the values are unchecked (a raster larger than :attr:`check_max_cells`, just opened).
    values_checked: bool = False
    #: A view file opened by :meth:`open_view` (checked by :meth:`warped`, naming its source).
    _view: bool = False

    def check_values(self) -> None:
        """Check values against :attr:`valid_range` on a decimated read (never the whole raster):
        some valid cell, none outside the range. Errors name the file the layer reads (a view's
        source). Done when a raster is opened, or by the scene for larger ones."""
        self.values_checked = True
        if self.valid_range is None:
            return
        try:
            self._check_value_range()
        except InputError as exc:
            if self.source_path is None:
                raise
            raise InputError(exc.reason, source=self.source_path, field=exc.field) from None

    def _check_value_range(self) -> None:
        assert self.valid_range is not None
        h, w = self._shape
        scale = max(1, int(np.ceil(max(h, w) / 1024)))
        preview = self.read(band=1, out_shape=(max(1, h // scale), max(1, w // scale)))
        finite = preview[np.isfinite(preview)]
        if finite.size == 0:
            raise InputError("no valid cells (every cell is nodata)", source=self.user_path, field="band 1")
        lo, hi = self.valid_range
        if finite.min() < lo or finite.max() > hi:
            raise InputError(f"values {finite.min():g} to {finite.max():g} {self.units} fall outside the valid range "
                             f"[{lo:g}, {hi:g}] {self.units}; is nodata set?", source=self.user_path, field="band 1")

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
        scales, offsets = self.scales_offsets
        bands: list[dict[str, Any]] = [
            {"band": b, "name": self.band_name(b), "description": self.descriptions[b - 1]
             if b - 1 < len(self.descriptions) else None, "units": self.band_units(b),
             # a scaled band: value = stored * scale + offset (read(scaled=True))
             **({"scale": scales[b - 1], "offset": offsets[b - 1], "scaled_units": self.scaled_units}
                if (scales[b - 1], offsets[b - 1]) != (1.0, 0.0) else {})}
            for b in range(1, self.count + 1)]
        view = {"path": str(self.user_path), "view": str(self.path)} if self.source_path is not None else {}
        return {**super().info(), **view, "width": w, "height": h, "res": list(self.res), "dtype": str(self.dtype),
                "nodata": self.nodata, "bands": bands}

    def band_name(self, band: int) -> str | None:
        """A short identifier of one band (its ``NAME`` tag), when the file has one."""
        return self._band_names[band - 1] if band - 1 < len(self._band_names) else None

    def band_units(self, band: int = 1) -> str:
        """Units of one band: the file's own band unit, else the layer's :attr:`units`."""
        own = self._band_units[band - 1] if band - 1 < len(self._band_units) else None
        return own or self.units

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        h, w = self._shape
        x0, y0 = self._transform @ (0, 0)
        x1, y1 = self._transform @ (w, h)
        return (min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1))

    def warped(self, crs: Any, resampling: str | None = None, *,
               bounds: tuple[float, float, float, float] | None = None) -> RasterLayer:
        """This raster seen in another Mars CRS, through a warped view (:mod:`gisslip.raster_warp`).

        ``resampling`` None: nearest for a categorical raster, bilinear otherwise. ``bounds``
        (in ``crs``): the view covers only these, snapped to whole cells (a scene passes its
        DTM's extent; the CRS may then be the raster's own). The returned layer reads the VRT;
        :attr:`source_path`, :attr:`resampling` and :attr:`clip_bounds` say what it shows and how.
        Its values are checked (:meth:`check_values`) as any raster's, errors naming the source.
        """
        from gisslip.raster_warp import default_resampling, warped_vrt

        how = resampling or default_resampling(bool(self.style.categories) or self._dtype.kind in "iu"
                                               and self.units == "class")
        vrt = warped_vrt(self.path, crs, how, src_crs=self.crs, bounds=bounds)  # a view of a view reads the first
        layer = type(self).open_view(vrt, name=self.name, style=self.style, **self.options)
        layer.source_path, layer.resampling, layer.clip_bounds = self.user_path, how, bounds
        layer.check_values()
        return layer

    @classmethod
    def open_view(cls, path: Path, **kwargs: Any) -> RasterLayer:
        """A layer on a view file (a VRT), its values left unchecked (:meth:`warped` checks them,
        naming the source)."""
        layer = cls(path, **kwargs)
        layer._view = True
        layer.validate()
        return layer

    def exceeds(self, bounds: tuple[float, float, float, float]) -> bool:
        """True when this raster reaches more than a cell beyond ``bounds`` (in its CRS) on some side."""
        (x0, y0, x1, y1), (rx, ry) = self.bounds, self.res
        return x0 < bounds[0] - rx or y0 < bounds[1] - ry or x1 > bounds[2] + rx or y1 > bounds[3] + ry

    #: The file a warped layer warps (None: the layer reads its own file).
    source_path: Path | None = None
    #: The resampling of a warped layer.
    resampling: str | None = None
    #: The extent a view is clipped to (None: the whole raster).
    clip_bounds: tuple[float, float, float, float] | None = None

    # --- reading --------------------------------------------------------------------
    def dataset(self):
        """The open rasterio dataset, as a context manager: ``with layer.dataset() as ds:``."""
        import rasterio

        return rasterio.open(self.path)

    @contextlib.contextmanager
    def _reading(self) -> Iterator[Any]:
        """The dataset :meth:`read` reads through. A layer read through a view in the cache (a PDS3
        label's, a warped raster's: immutable, content-addressed files) keeps one open dataset a
        thread, so that reading window after window does not re-open, and re-decode, the product
        each time (a JPEG 2000 orthoimage's tiles: 4.6x the time when strips re-open it); other
        files are opened for each read, as :meth:`dataset` does."""
        if self.source_path is None:
            with self.dataset() as ds:
                yield ds
            return
        import rasterio

        readers = self.__dict__.setdefault("_readers", threading.local())
        ds = getattr(readers, "ds", None)
        if ds is None or ds.closed:
            ds = readers.ds = rasterio.open(self.path)
        try:
            yield ds
        except BaseException:
            readers.ds = None  # a failed read: the next one opens afresh
            ds.close()
            raise

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state.pop("_readers", None)  # open datasets stay with their process
        return state

    def read(self, window: Any = None, *, band: int | None = 1, out_shape: tuple[int, int] | None = None,
             resampling: str = "nearest", scaled: bool = False) -> np.ndarray:
        """Band values as float64 with NaN for nodata (``band=None``: all bands, first axis).

        Parameters
        ----------
        window : rasterio.windows.Window, optional
            The block to read; the whole raster when None.
        out_shape : (rows, cols), optional
            Decimated read (GDAL overviews when present), for previews.
        resampling : str
            rasterio resampling name used with ``out_shape``.
        scaled : bool
            Apply each band's GDAL scale and offset (:attr:`scales_offsets`): the physical
            value, such as the I/F of a HiRISE orthoimage's DN. False (the default): the
            values as stored, in :attr:`dtype`'s range, as the exports write them.
        """
        from rasterio.enums import Resampling

        from gisslip.raster_io import unreadable_raster_errors

        indexes = band if band is not None else list(range(1, self._count + 1))
        try:
            with self._reading() as ds:
                kw: dict[str, Any] = {"window": window, "masked": True}
                if out_shape is not None:
                    kw["out_shape"] = (out_shape if band is not None else (self._count, *out_shape))
                    kw["resampling"] = Resampling[resampling]
                arr = ds.read(indexes, **kw)
        except unreadable_raster_errors() as exc:  # a damaged block (a truncated file)
            raise InputError(f"cannot read the raster's cells ({exc})", source=self.user_path,
                             field=f"band {band}") from None
        values = arr.astype(np.float64)
        picked = [band] if band is not None else list(range(1, self._count + 1))
        scale = np.array([self._scales[b - 1] for b in picked], np.float64)
        offset = np.array([self._offsets[b - 1] for b in picked], np.float64)
        if scaled and (np.any(scale != 1.0) or np.any(offset != 0.0)):  # GDAL's scale/offset: the physical value
            shape = (-1, 1, 1) if band is None else ()
            values = values * scale.reshape(shape) + offset.reshape(shape)
        return np.ma.filled(values, np.nan)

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
                result[s][idx] = _reduce_cells(values, s)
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
            if not len(poly_j):
                continue
            splits = np.flatnonzero(np.diff(poly_j)) + 1
            for j, v in zip(poly_j[np.r_[0, splits]], np.split(vals, splits), strict=True):
                yield int(chunk[j]), v

    def dataset_window_transform(self, window) -> Any:
        """The affine transform of a window of this raster."""
        from rasterio.windows import transform as window_transform

        return window_transform(window, self._transform)


def cells_in_polygons(transform: Any, shape: tuple[int, int],
                      polygons: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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


def _reduce_cells(values: np.ndarray, stat: str) -> float:
    if stat == "count":
        return float(values.size)
    if values.size == 0:
        return float("nan")
    if stat == "mode":  # categorical rasters: the most common value (smallest on ties)
        uniq, counts = np.unique(values, return_counts=True)
        return float(uniq[np.argmax(counts)])
    return float(getattr(np, stat)(values))  # mean, std, min, max, sum, median: numpy's own (checked by zonal)
