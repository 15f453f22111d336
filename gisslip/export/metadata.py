"""Hashes of the inputs, the run and table records in ``gpkg_metadata``, the ``layer_styles`` table."""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import os
import sqlite3
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gisslip.digest import FileDigests
from gisslip.errors import GisslipError
from gisslip.export.tables import LAYER_STYLES_TABLE, RUN_METADATA_URI, TABLE_METADATA_URI
from gisslip.layer import Layer, Style


def sha256_file(path: str | os.PathLike[str], *, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a file, read in chunks."""
    return FileDigests().hexdigest(path, chunk=chunk)


def inputs_record(inputs: Mapping[str, Any], *, digests: FileDigests | None = None) -> dict[str, dict[str, Any]]:
    """Path, size and SHA-256 of each input file (of each file of an input folder)."""
    sha256 = (digests if digests is not None else FileDigests()).hexdigest
    out: dict[str, dict[str, Any]] = {}
    for key, path in inputs.items():
        p = Path(path)
        if p.is_file():
            out[key] = {"path": str(p.resolve()), "bytes": p.stat().st_size, "sha256": sha256(p)}
        elif p.is_dir():  # a multi-file source (a shapefile folder, say): hash each file
            files = sorted(f for f in p.rglob("*") if f.is_file())
            out[key] = {"path": str(p.resolve()), "files": {str(f.relative_to(p)): sha256(f) for f in files}}
    return out


def software() -> dict[str, str]:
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


def dumps_json(obj: Any) -> str:
    """Strict JSON (NaN and infinities become null)."""
    return json.dumps(_nan_to_none(obj), indent=1, default=_json_default, allow_nan=False)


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


def utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"


def register_attributes(con: sqlite3.Connection, table: str, description: str, rows: int) -> None:
    con.execute("DELETE FROM gpkg_contents WHERE table_name = ?", (table,))
    con.execute("INSERT INTO gpkg_contents (table_name, data_type, identifier, description, last_change) "
                "VALUES (?, 'attributes', ?, ?, ?)", (table, table, description, utc_now()))
    if con.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'gpkg_ogr_contents'").fetchone():
        con.execute("DELETE FROM gpkg_ogr_contents WHERE table_name = ?", (table,))
        con.execute("INSERT INTO gpkg_ogr_contents (table_name, feature_count) VALUES (?, ?)", (table, rows))


def write_styles(con: sqlite3.Connection, rows: Sequence[dict[str, Any]]) -> None:
    con.execute(_LAYER_STYLES_DDL)
    for r in rows:
        con.execute(f'DELETE FROM "{LAYER_STYLES_TABLE}" WHERE f_table_name = ? AND styleName = ?',
                    (r["f_table_name"], r["styleName"]))
        con.execute(f'INSERT INTO "{LAYER_STYLES_TABLE}" (f_table_catalog, f_table_schema, f_table_name, '
                    "f_geometry_column, styleName, styleQML, styleSLD, useAsDefault, description, owner, ui, "
                    "update_time) VALUES ('', '', :f_table_name, :f_geometry_column, :styleName, :styleQML, :styleSLD, "
                    "1, :description, 'gisslip', NULL, :update_time)", {**r, "update_time": utc_now()})
    count = con.execute(f'SELECT count(*) FROM "{LAYER_STYLES_TABLE}"').fetchone()[0]
    register_attributes(con, LAYER_STYLES_TABLE, "Default QGIS styles written by gisslip", count)


def write_metadata(con: sqlite3.Connection, run_record: dict[str, Any], table_records: Mapping[str, dict]) -> None:
    for ddl in _METADATA_DDL:
        con.execute(ddl)
    for table in ("gpkg_metadata", "gpkg_metadata_reference"):
        if not con.execute("SELECT 1 FROM gpkg_extensions WHERE table_name = ? AND extension_name = 'gpkg_metadata'",
                           (table,)).fetchone():
            con.execute("INSERT INTO gpkg_extensions (table_name, column_name, extension_name, definition, scope) "
                        "VALUES (?, NULL, 'gpkg_metadata', ?, 'read-write')", (table, _METADATA_EXTENSION))
    stamp = utc_now()
    cur = con.execute("INSERT INTO gpkg_metadata (md_scope, md_standard_uri, mime_type, metadata) "
                      "VALUES ('dataset', ?, 'application/json', ?)", (RUN_METADATA_URI, dumps_json(run_record)))
    run_id = cur.lastrowid
    con.execute("INSERT INTO gpkg_metadata_reference (reference_scope, table_name, column_name, row_id_value, "
                "timestamp, md_file_id, md_parent_id) VALUES ('geopackage', NULL, NULL, NULL, ?, ?, NULL)",
                (stamp, run_id))
    for table, record in table_records.items():
        cur = con.execute("INSERT INTO gpkg_metadata (md_scope, md_standard_uri, mime_type, metadata) "
                          "VALUES ('dataset', ?, 'application/json', ?)", (TABLE_METADATA_URI, dumps_json(record)))
        con.execute("INSERT INTO gpkg_metadata_reference (reference_scope, table_name, column_name, row_id_value, "
                    "timestamp, md_file_id, md_parent_id) VALUES ('table', ?, NULL, NULL, ?, ?, ?)",
                    (table, stamp, cur.lastrowid, run_id))


def layer_record(layer: Layer, style: Style | None) -> dict[str, Any]:
    rec: dict[str, Any] = {}
    with contextlib.suppress(GisslipError, OSError, ValueError):  # a layer that cannot describe itself
        rec.update(layer.info())
    rec["description"] = layer.description
    rec["style"] = (style or layer.style).to_dict()
    if layer.crs is not None:
        rec["crs_wkt"] = layer.crs.to_wkt()
    return rec

