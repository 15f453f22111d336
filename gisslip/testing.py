"""Testing helpers: compare whole rasters and frames, and make small synthetic layers."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from gisslip.crs import local_equirectangular, same_crs

__all__ = ["assert_raster_equal", "plane_dtm", "SCENE_CRS", "geopackage_rows", "GEOPACKAGE_VOLATILE"]

#: A local Mars equirectangular CRS near Gale crater, for tests.
SCENE_CRS = local_equirectangular(137.4, -4.7)


def assert_raster_equal(
    a: str | os.PathLike[str], b: str | os.PathLike[str], *, rtol: float = 0.0, atol: float = 0.0
) -> None:
    """Assert two raster files have the same grid, CRS (by definition), nodata and values."""
    import rasterio

    with rasterio.open(a) as da, rasterio.open(b) as db:
        assert (da.width, da.height, da.count) == (db.width, db.height, db.count), "shapes differ"
        assert da.transform.almost_equals(db.transform), f"transforms differ: {da.transform} vs {db.transform}"
        assert same_crs(da.crs.to_wkt(), db.crs.to_wkt()), "CRSs differ"
        assert (da.nodata == db.nodata) or (np.isnan(da.nodata) and np.isnan(db.nodata)), "nodata differs"
        xa, xb = da.read(masked=True), db.read(masked=True)
        np.testing.assert_array_equal(np.ma.getmaskarray(xa), np.ma.getmaskarray(xb))
        np.testing.assert_allclose(xa.filled(0), xb.filled(0), rtol=rtol, atol=atol)


def plane_dtm(path: str | os.PathLike[str], *, size: int = 400, res: float = 1.0, z0: float = -4500.0,
              dzdx: float = 0.0, dzdy: float = 0.0, origin: tuple[float, float] | None = None,
              crs: Any = SCENE_CRS, nodata: float = -3.4e38, holes: Any = None) -> Path:
    """Write a planar DTM ``z = z0 + dzdx * x + dzdy * y`` centred on (0, 0) by default.

    ``holes``: a boolean (size, size) mask of cells to set to nodata.
    """
    from rasterio.transform import from_origin

    from gisslip.raster_io import write_raster

    x0, y0 = origin if origin is not None else (-size * res / 2, size * res / 2)
    xs = x0 + (np.arange(size) + 0.5) * res
    ys = y0 - (np.arange(size) + 0.5) * res
    X, Y = np.meshgrid(xs, ys)
    Z = (z0 + dzdx * X + dzdy * Y).astype(np.float32)
    if holes is not None:
        Z[np.asarray(holes, bool)] = nodata
    return write_raster(path, Z, transform=from_origin(x0, y0, res, res), crs=crs, nodata=nodata, plugin="hirise_dtm")


#: Columns of a GeoPackage that differ between two exports of the same run: surrogate ids and time stamps.
GEOPACKAGE_VOLATILE = {"gpkg_2d_gridded_tile_ancillary": ("id",), "gpkg_2d_gridded_coverage_ancillary": ("id",),
                       "gpkg_contents": ("last_change",), "layer_styles": ("update_time",),
                       "gpkg_metadata_reference": ("timestamp",), "qgis_projects": ("metadata", "content")}


def geopackage_rows(path: str | os.PathLike[str], replace: dict[str, str] | None = None) -> dict[str, list[str]]:
    """Every table of a GeoPackage as its sorted rows (``repr``), to compare two files table by table.

    Left out: :data:`GEOPACKAGE_VOLATILE`, the run record's ``created_utc`` and the file's own
    entry among its inputs (``file/geopackage``). ``replace``: text replaced in the metadata
    records (the run folders' paths of two runs compared).
    """
    import json
    import sqlite3

    def record(text: str) -> str:
        rec = json.loads(text)
        rec.pop("created_utc", None)
        rec.get("inputs", {}).pop("file/geopackage", None)
        out = json.dumps(rec, sort_keys=True)
        for old, new in (replace or {}).items():
            out = out.replace(old, new)
        return out

    tables: dict[str, list[str]] = {}
    con = sqlite3.connect(os.fspath(path))  # read-write: a journal a killed writer left is rolled back first
    try:
        names = [r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table' "
                                           "AND name NOT LIKE 'sqlite_%'")]
        for name in names:
            cols = [r[1] for r in con.execute(f'PRAGMA table_info("{name}")')
                    if r[1] not in GEOPACKAGE_VOLATILE.get(name, ())]
            rows = con.execute(f'SELECT {", ".join(chr(34) + c + chr(34) for c in cols)} FROM "{name}"').fetchall()
            if name == "gpkg_metadata":
                rows = [(*r[:-1], record(r[-1])) for r in rows]
            tables[name] = sorted(map(repr, rows))
    finally:
        con.close()
    return tables
