"""Raster bands as GeoPackage 2D gridded coverages: how each band is stored, and its tables.

A coverage is single band, so a raster of several bands gives one coverage per band.
GDAL's GPKG driver creates each coverage's tables and metadata (tile matrix set and
matrices of every zoom level, coverage ancillary, extensions, nodata); the tiles of the
full resolution and of the overview levels are written by :mod:`gisslip.export.tiles`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import sqlite3
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import MappingProxyType

import numpy as np

from gisslip.crs import ensure_mars
from gisslip.errors import GisslipError
from gisslip.export.pyramid import overview_factors
from gisslip.export.tables import GDAL_CACHE_BYTES, GPKG_VERSION, PNG_ZLEVEL, TILE_ID_BLOCK, TILE_SIZE
from gisslip.layer import Style
from gisslip.layer_raster import RasterLayer

#: Band units of integer quantities (stored as integer coverages whatever the source dtype).
INTEGER_UNITS = ("index", "bitmask", "class")
#: Nodata of an integer coverage made from a float band with undefined cells (NaN).
_UINT16_NODATA = 65535.0
#: Cells sampled per coverage for the percentile stretch of its style.
STRETCH_SAMPLE = 400_000
#: Percentiles of the valid cells a continuous raster style stretches over.
STRETCH_PERCENTILES = (2.0, 98.0)
#: GDAL configuration while it writes the temporary: no fsync at each of its commits (half
#: of the time of an overview build), as :func:`gisslip.export.files.sqlite` does, and a
#: bounded block cache.
GDAL_WRITE_OPTIONS = MappingProxyType({"OGR_SQLITE_SYNCHRONOUS": "OFF", "GDAL_CACHEMAX": GDAL_CACHE_BYTES})


def integer_band(layer: RasterLayer, band: int) -> bool:
    """An integer quantity: an unsigned source band, integer units, or a categorical band style."""
    dtype = np.dtype(layer.dtype)
    if dtype.kind in "ub" and dtype.itemsize <= 2:
        return True
    style = layer.band_style(band)
    return band_units(layer, band) in INTEGER_UNITS or bool(style is not None and style.categories)


def band_units(layer: RasterLayer, band: int) -> str:
    """One band's units, ``""`` for none (:meth:`gisslip.layer.Layer.band_units`)."""
    return layer.band_units(band) or ""


def coverage_encoding(layer: RasterLayer, band: int = 1) -> tuple[str, str, float | None]:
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
    if integer_band(layer, band):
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


def strips(height: int, width: int, rows: int = TILE_SIZE, max_cols: int = 16 * TILE_SIZE):
    from rasterio.windows import Window

    for r0 in range(0, height, rows):
        for c0 in range(0, width, max_cols):
            yield Window(c0, r0, min(max_cols, width - c0), min(rows, height - r0))


@dataclasses.dataclass
class Coverage:
    """One band on its way into a coverage table, and the statistics of its valid cells.

    ``index`` is its place among the export's coverages: its tile ids start at
    ``index * TILE_ID_BLOCK + 1``, so that no two coverages share one.
    """

    table: str
    layer: RasterLayer
    band: int
    dtype: str
    nodata: float | None
    index: int = 0
    vmin: float = math.inf
    vmax: float = -math.inf
    valid: int = 0
    samples: list[np.ndarray] = dataclasses.field(default_factory=list)
    counts: np.ndarray | None = None  # integer coverages: cells per value
    styled: tuple[Style, tuple[float, float] | None] | None = None
    overview_factors: tuple[int, ...] = ()  # overview levels written with the tiles (none: ())

    @property
    def categorical(self) -> bool:
        """Overviews take the nearest cell (an average of class values or flag bits means nothing)."""
        return bool(self.layer.style.categories) or self.dtype == "uint16"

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

    @property
    def first_tile_id(self) -> int:
        return self.index * TILE_ID_BLOCK + 1

    @property
    def sample_step(self) -> int:
        """Every how many valid cells one is kept for the percentiles."""
        height, width = self.layer.shape
        return max(1, (height * width) // STRETCH_SAMPLE)


def new_coverage(table: str, layer: RasterLayer, band: int, index: int, *, overviews: bool = False) -> Coverage:
    """A band's coverage, stored as :func:`coverage_encoding` says; with ``overviews``, with
    its overview levels (factors 2, 4, ... down to one tile)."""
    dtype, _, nodata = coverage_encoding(layer, band)
    factors = overview_factors(*layer.shape) if overviews else ()
    return Coverage(table, layer, band, dtype, nodata, index, overview_factors=factors)


def _set_nodata(ds, value: float) -> None:
    # GDAL's GPKG driver records data_null when nodata is set after the geotransform and
    # before any tile is written, but reports a failure that rasterio turns into a
    # ValueError (GDAL 3.10). Whether it took is checked in SQL after the dataset closes.
    with contextlib.suppress(ValueError):
        ds.nodata = value


def create_table(tmp: Path, cov: Coverage, *, first: bool) -> None:
    """Have GDAL create a coverage's (empty) tile table and its metadata; ``first``: the file too.

    All tables are created before any tile is stored: GDAL opening a file that already
    holds a hundred megabytes of tiles took 10x as long.
    """
    import rasterio

    layer = cov.layer
    height, width = layer.shape
    fmt = "PNG" if cov.dtype == "uint16" else "TIFF"
    options = {"RASTER_TABLE": cov.table, "TILE_FORMAT": fmt, "BLOCKSIZE": TILE_SIZE, "ZLEVEL": PNG_ZLEVEL,
               "GRID_CELL_ENCODING": "grid-value-is-area", "RASTER_IDENTIFIER": cov.table,
               "RASTER_DESCRIPTION": band_label(layer, cov.band)}
    if first:
        options.update(CRS_WKT_EXTENSION="YES", VERSION=GPKG_VERSION)
    else:
        options["APPEND_SUBDATASET"] = "YES"
    crs = ensure_mars(layer.crs, source=layer.name)
    with rasterio.Env(**GDAL_WRITE_OPTIONS), \
            rasterio.open(tmp, "w", driver="GPKG", width=width, height=height, count=1, dtype=cov.dtype, crs=crs,
                          transform=layer.transform, **options) as ds:
        if cov.nodata is not None:
            _set_nodata(ds, cov.nodata)


def tile_grid(con: sqlite3.Connection, cov: Coverage) -> tuple[int, int, int]:
    """(full-resolution zoom level, tile row shift, tile column shift) of a coverage GDAL created."""
    table, transform = cov.table, cov.layer.transform
    x0, y1 = con.execute("SELECT min_x, max_y FROM gpkg_tile_matrix_set WHERE table_name = ?", (table,)).fetchone()
    zoom, px, py = con.execute("SELECT zoom_level, pixel_x_size, pixel_y_size FROM gpkg_tile_matrix "
                               "WHERE table_name = ? ORDER BY zoom_level DESC LIMIT 1", (table,)).fetchone()
    col, row = int(round((transform.c - x0) / px)), int(round((y1 - transform.f) / py))
    if col % TILE_SIZE or row % TILE_SIZE:
        raise GisslipError(f"GDAL's tile matrix of {table!r} is not aligned with the raster ({col}, {row} cells)")
    return int(zoom), row // TILE_SIZE, col // TILE_SIZE


def band_label(layer: RasterLayer, band: int) -> str:
    desc = list(layer.descriptions) + [None] * band
    text = desc[band - 1] or layer.description or layer.style.label
    return str(text)


def fix_coverages(con: sqlite3.Connection, covs: Sequence[Coverage], quantities: Mapping[str, str]) -> None:
    """Record each band's units, name and quantity (``quantities``: table -> its style's label);
    check the nodata GDAL recorded."""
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
        con.execute("UPDATE gpkg_2d_gridded_coverage_ancillary SET uom = ?, field_name = ?, quantity_definition = ? "
                    "WHERE tile_matrix_set_name = ?",
                    (band_units(layer, cov.band) or None, band_label(layer, cov.band), quantities[cov.table],
                     cov.table))
