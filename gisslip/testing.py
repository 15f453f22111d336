"""Testing helpers: compare whole rasters and frames, and make small synthetic layers."""

from __future__ import annotations

import contextlib
import hashlib
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from gisslip.crs import local_equirectangular, same_crs

__all__ = ["assert_raster_equal", "plane_dtm", "SCENE_CRS", "geopackage_rows", "geopackage_digests",
           "geopackage_differences", "GEOPACKAGE_VOLATILE", "two_expert_model"]

#: A local Mars equirectangular CRS near Gale crater, for tests.
SCENE_CRS = local_equirectangular(137.4, -4.7)


def two_expert_model(n: int = 300, seed: int = 0) -> Any:
    """A two-expert, degree-3 :class:`~gisslip.slip.MixtureOfExperts` fitted on ``n`` synthetic
    drives: TI 20-150, slopes -6 to 16 degrees, loose sand (TI < 70) slipping 10 + 4 slope %,
    compact sand 2 + slope %, 3 % noise."""
    from gisslip.slip import MixtureOfExperts

    rng = np.random.default_rng(seed)
    ti = rng.uniform(20, 150, n)
    slope = rng.uniform(-6, 16, n)
    slip = np.where(ti < 70, 10 + 4 * slope, 2 + 1 * slope) + rng.normal(0, 3, n)
    return MixtureOfExperts(n_experts=2, degree=3).fit(slope, np.clip(slip, -100, 100), ti)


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


def _table_rows(con: Any, name: str, replace: dict[str, str] | None, batch: int) -> Iterator[tuple]:
    """The rows of one table as compared (volatile columns left out, the run record normalised),
    ``batch`` rows fetched at a time."""
    import json

    def record(text: str) -> str:
        rec = json.loads(text)
        rec.pop("created_utc", None)
        rec.get("inputs", {}).pop("file/geopackage", None)
        out = json.dumps(rec, sort_keys=True)
        for old, new in (replace or {}).items():
            out = out.replace(old, new)
        return out

    cols = [r[1] for r in con.execute(f'PRAGMA table_info("{name}")') if r[1] not in GEOPACKAGE_VOLATILE.get(name, ())]
    cursor = con.execute(f'SELECT {", ".join(chr(34) + c + chr(34) for c in cols)} FROM "{name}"')
    while rows := cursor.fetchmany(batch):
        for r in rows:
            yield (*r[:-1], record(r[-1])) if name == "gpkg_metadata" else r


@contextlib.contextmanager
def _tables(path: str | os.PathLike[str]) -> Iterator[tuple[Any, list[str]]]:
    """A connection to a GeoPackage and its tables' names."""
    import sqlite3

    con = sqlite3.connect(os.fspath(path))  # read-write: a journal a killed writer left is rolled back first
    try:
        yield con, [r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table' "
                                              "AND name NOT LIKE 'sqlite_%'")]
    finally:
        con.close()


def geopackage_rows(path: str | os.PathLike[str], replace: dict[str, str] | None = None) -> dict[str, list[str]]:
    """Every table of a GeoPackage as its sorted rows (``repr``), to compare two files table by table.

    Left out: :data:`GEOPACKAGE_VOLATILE`, the run record's ``created_utc`` and the file's own
    entry among its inputs (``file/geopackage``). ``replace``: text replaced in the metadata
    records (the run folders' paths of two runs compared). Holds every row in memory: for a
    large file, :func:`geopackage_digests`.
    """
    with _tables(path) as (con, names):
        return {name: sorted(map(repr, _table_rows(con, name, replace, 256))) for name in names}


def _row_digest(row: tuple) -> int:
    """128 bits of a row's values (a blob by its bytes, anything else by its ``repr``)."""
    if bytes not in map(type, row):  # no blob (SQLite gives bytes): the row's repr at once
        return int.from_bytes(hashlib.blake2b(repr(row).encode(), digest_size=16).digest(), "little")
    h = hashlib.blake2b(digest_size=16)
    for v in row:
        if isinstance(v, bytes | bytearray | memoryview):
            h.update(b"B%d:" % len(v))
            h.update(v)
        else:
            text = repr(v).encode()
            h.update(b"V%d:" % len(text))
            h.update(text)
    return int.from_bytes(h.digest(), "little")


def geopackage_digests(path: str | os.PathLike[str], replace: dict[str, str] | None = None, *,
                       batch: int = 64) -> dict[str, tuple[int, str]]:
    """Every table of a GeoPackage as (its number of rows, a digest of its rows in any order),
    the rows read ``batch`` at a time: two files compared table by table in bounded memory
    (a 5 GB GeoPackage of tiles), what :func:`geopackage_rows` compares.

    A table's digest is the sum modulo 2**128 of its rows' 128-bit BLAKE2b digests, so it does
    not depend on the order SQLite returns the rows in, and a row repeated counts each time.
    """
    out: dict[str, tuple[int, str]] = {}
    with _tables(path) as (con, names):
        for name in names:
            n, total = 0, 0
            for row in _table_rows(con, name, replace, batch):
                n, total = n + 1, (total + _row_digest(row)) % (1 << 128)
            out[name] = (n, f"{total:032x}")
    return out


def geopackage_differences(a: str | os.PathLike[str], b: str | os.PathLike[str],
                           replace: tuple[dict[str, str] | None, dict[str, str] | None] = (None, None), *,
                           ignore: tuple[str, ...] = (), batch: int = 64) -> list[str]:
    """The tables (sorted) whose rows differ between two GeoPackages, or that only one holds;
    compared by :func:`geopackage_digests` (bounded memory). ``replace``: each file's."""
    da, db = geopackage_digests(a, replace[0], batch=batch), geopackage_digests(b, replace[1], batch=batch)
    return [t for t in sorted(set(da) | set(db)) if t not in ignore and da.get(t) != db.get(t)]
