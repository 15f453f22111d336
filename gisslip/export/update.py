"""A run's GeoPackage updated table by table: only the tables whose inputs changed are replaced, in place.

A daily update changes some of a run's layers (the new footprints and drives, the risk maps
when the model was refitted, the GTS-gated map's blocks near new footprints) and leaves the
others (the DTM, the THEMIS raster, the classes, the maps of an unchanged model). Rewriting
the whole file costs the export of every layer; here each table has a content key (the
SHA-256 of its layer's files, its style, its table names and coverage index, gisslip's and
GDAL's versions), the keys of the file as it was last written live in
``RUN/cache/export.json`` (with the file's size and modification time, so a file that
another program changed is exported whole), and an update:

1. writes the tables of the changed layers into a scratch GeoPackage beside the target
   (:func:`gisslip.export.geopackage.export_layers`, the writer of a fresh export, so each
   table's rows, tiles, style and metadata record are the ones a fresh export makes);
2. in **one SQLite transaction** on the target (rollback journal, ``synchronous=FULL``):
   drops each changed table (with its R-tree index, triggers and ``gpkg_*`` rows), copies it
   from the scratch file (tile ids moved to the coverage's id block of the whole file), and
   rewrites the file-wide rows: ``layer_styles``, ``gpkg_metadata`` and its references,
   and the QGIS projects;
3. commits, then records the new keys (the earlier ones name the file's size and time, which
   the commit changes: a kill before they are written exports the file whole next time).

When more than half of the coverages' cells changed (a refitted model re-renders every map),
the file is rebuilt instead, beside the target, and renamed onto it: the changed layers' tables
written by the fresh export's writers straight into the new file (no scratch file, no copy of
the changed rows), the kept ones (the DTM, the orthoimage, the classes, the THEMIS raster, the
old sols' traverse) copied from the target as they are stored, their tiles not encoded again.

A reader (QGIS, GDAL, a second process) sees the file before or after the transaction,
never in between: SQLite's locks keep readers out while the pages are written. A kill or a
full disk before the commit leaves SQLite's journal beside the file; the next connection
rolls it back, so the earlier content is intact (``tests/test_export_update.py``). A rebuilt
file replaces the target by a rename: a reader has the earlier file or the new one; a kill or
a full disk leaves the target as it was and a temporary that the next write removes.

The result equals a fresh export table by table (every feature, attribute and tile table's
rows, every ``gpkg_*`` row but surrogate ids and time stamps). What differs in the bytes:
the order of the tables in the file's pages and ``sqlite_master`` (a replaced table is
created again at the end), the free pages a dropped table leaves (SQLite reuses them), the
``id`` of ``gpkg_2d_gridded_tile_ancillary`` rows (an autoincrement key no reader uses; the
tile they describe is ``tpudt_id``, which equals a fresh export's), and the time stamps
(``last_change``, ``update_time``, ``created_utc``) that differ between two fresh exports too.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import sqlite3
import time
from collections.abc import Collection, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np

from gisslip._atomic import clean_stale_temporaries, reporting_disk_full, temporary_stem, write_text_atomic
from gisslip.digest import FileDigests
from gisslip.errors import DiskFullError, GisslipError
from gisslip.export.coverages import new_coverage
from gisslip.export.files import atomic, check_integrity
from gisslip.export.geopackage import export_layers, write_tables
from gisslip.export.metadata import (
    inputs_record,
    layer_record,
    register_attributes,
    software,
    utc_now,
    write_metadata,
    write_styles,
)
from gisslip.export.project import raster_project_layer, vector_project_layer
from gisslip.export.project import write_project as store_project
from gisslip.export.runs import RunExport, export_prepared, prepare_run_export
from gisslip.export.tables import (
    DEFAULT_GPKG_NAME,
    LAYER_STYLES_TABLE,
    OVERVIEW_MIN_SIZE,
    TILE_ID_BLOCK,
    Planned,
    plan_tables,
)
from gisslip.export.vectors import has_geometry, storable, with_lengths
from gisslip.layer import Layer, LayerKind
from gisslip.layer_raster import RasterLayer
from gisslip.layer_vector import VectorLayer

__all__ = ["UpdateResult", "update_run_export", "settle_journal", "KEYS_FILE"]

#: The keys of the tables of a run's GeoPackage as last written, relative to the run folder.
KEYS_FILE = "cache/export.json"
#: Share of the coverages' cells above which the file is rebuilt (a new file, renamed onto
#: the target) rather than updated in place: copying the changed tables from a scratch file
#: into the target, through its journal, costs more than writing them into a new file once
#: most of the cells changed (a refitted model's maps on the sample: 5.2-5.4 s of CPU in
#: place, 4.4-5.3 s for a whole export, 3.3-3.6 s rebuilt with the kept tables copied).
WHOLE_ABOVE = 0.5
#: How long the update waits for readers to let go of the file before it gives up, s.
BUSY_TIMEOUT_S = 60.0
#: ``gpkg_*`` tables with one row per table (or coverage): (table, column naming the table).
_PER_TABLE_ROWS = (("gpkg_contents", "table_name"), ("gpkg_geometry_columns", "table_name"),
                   ("gpkg_extensions", "table_name"), ("gpkg_ogr_contents", "table_name"),
                   ("gpkg_tile_matrix_set", "table_name"), ("gpkg_tile_matrix", "table_name"),
                   ("gpkg_data_columns", "table_name"),
                   ("gpkg_2d_gridded_coverage_ancillary", "tile_matrix_set_name"))
_TILE_STATS = "gpkg_2d_gridded_tile_ancillary"


@dataclasses.dataclass(frozen=True)
class UpdateResult:
    """What an update did: ``mode`` ``"updated"`` (tables replaced in place), ``"rebuilt"``
    (most cells changed: a new file with the kept tables copied, renamed onto the target) or
    ``"full"`` (the file exported whole: no earlier file, unknown keys, another set of tables)."""

    path: Path
    mode: str
    replaced: tuple[str, ...]
    kept: tuple[str, ...]
    seconds: float


def _fresh_order(plan: Sequence[Planned]) -> list[Planned]:
    """The tables in the order a fresh export writes them: feature and attribute tables, then coverages."""
    raster = [isinstance(p.layer, Layer) and p.layer.kind is LayerKind.RASTER for p in plan]
    return [p for p, r in zip(plan, raster, strict=True) if not r] + [p for p, r in zip(plan, raster, strict=True) if r]


def _frame_digest(frame: Any) -> str:
    import pandas as pd

    plain = pd.DataFrame({str(c): frame[c].to_numpy() for c in frame.columns if c != "geometry"})
    h = hashlib.sha256(pd.util.hash_pandas_object(plain, index=False).to_numpy().tobytes())
    h.update(json.dumps([[str(c), str(frame[c].dtype)] for c in frame.columns]).encode())
    if "geometry" in frame.columns:
        import shapely

        for blob in shapely.to_wkb(frame.geometry.to_numpy()):
            h.update(bytes(blob) if blob is not None else b"")
        h.update(str(getattr(frame, "crs", None)).encode())
    return h.hexdigest()


def _layer_keys(prepared: RunExport, plan: Sequence[Planned], hashes: Mapping[str, Any]) -> dict[str, str]:
    """One key per layer (or extra table): what its tables are made of."""
    order = _fresh_order(plan)
    rasters = [p.name for p in order if isinstance(p.layer, Layer) and p.layer.kind is LayerKind.RASTER]
    parts: dict[str, list[Any]] = {}
    versions = software()
    for p in plan:
        entry = parts.setdefault(p.layer_name, [versions])
        entry.append([p.name, p.band, rasters.index(p.name) if p.name in rasters else None,
                      p.style.to_dict() if p.style is not None else None])
        if isinstance(p.layer, Layer):
            files = {k: {f: x for f, x in v.items() if f != "path"} for k, v in hashes.items()
                     if k in (f"layer/{p.layer_name}", f"layer/{p.layer_name}/scene")}
            entry.append([files, p.layer.description, getattr(p.layer, "units", None),
                          list(getattr(p.layer, "valid_range", None) or [])])
        else:
            entry.append(_frame_digest(p.layer))
    return {name: hashlib.sha256(json.dumps(v, sort_keys=True, default=str).encode()).hexdigest()
            for name, v in parts.items()}


def _identity(path: Path) -> dict[str, int] | None:
    try:
        st = path.stat()
    except FileNotFoundError:
        return None
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns}


def _load_keys(keys_path: Path, target: Path) -> dict[str, Any]:
    try:
        stored = json.loads(keys_path.read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(stored, dict) or stored.get("file") != _identity(target):
        return {}
    return stored


def update_run_export(run_dir: str | os.PathLike[str], out_path: str | os.PathLike[str] | None = None, *,
                      overviews: bool = True, overview_min_size: int = OVERVIEW_MIN_SIZE,
                      whole_above: float = WHOLE_ABOVE, digests: FileDigests | None = None,
                      input_scene: Any = None) -> UpdateResult:
    """Bring a run's GeoPackage up to date with the run folder, replacing only the tables whose inputs changed.

    The first call (or one after a change of the set of tables, or of the file by another
    program) exports the file whole, atomically (:func:`gisslip.export.export_run`); later
    ones update it in place (see the module doc), or rebuild it when more than ``whole_above``
    of the coverages' cells changed. The run folder's writer lock is held. ``digests``: the inputs'
    SHA-256s already known (by default the run folder's, kept there for the next update);
    ``input_scene``: the run's input scene, when the caller has it open.
    """
    from gisslip.runlock import writer_lock

    with writer_lock(run_dir):
        try:
            with FileDigests.kept(run_dir, digests) as known:
                return _update(Path(run_dir), out_path, overviews=overviews, overview_min_size=overview_min_size,
                               whole_above=whole_above, digests=known, input_scene=input_scene)
        except sqlite3.OperationalError as exc:
            if "locked" not in str(exc) and "busy" not in str(exc):
                raise
            target = Path(out_path) if out_path is not None else Path(run_dir) / DEFAULT_GPKG_NAME
            raise GisslipError(f"{target}: another program kept the GeoPackage locked for {BUSY_TIMEOUT_S:g} s "
                               f"({exc}); close it (or end its edit session) and run again") from None


def _update(run_dir: Path, out_path: str | os.PathLike[str] | None, *, overviews: bool,
            overview_min_size: int, whole_above: float, digests: FileDigests, input_scene: Any) -> UpdateResult:
    t0 = time.perf_counter()
    prepared = prepare_run_export(run_dir, out_path, input_scene=input_scene)
    target, keys_path = prepared.out_path, prepared.run.root / KEYS_FILE
    plan = plan_tables(prepared.scene.layers, prepared.tables, {})
    hashes = inputs_record(prepared.inputs, digests=digests)
    keys = _layer_keys(prepared, plan, hashes)
    names = [p.name for p in _fresh_order(plan)]
    before = _load_keys(keys_path, target)
    clean_stale_temporaries(target)  # a killed update's scratch file
    settle_journal(target)
    if not before or before.get("tables") != names:
        export_prepared(prepared, overviews=overviews, overview_min_size=overview_min_size, digests=digests)
        _save_keys(keys_path, target, names, keys)
        return UpdateResult(target, "full", tuple(names), (), time.perf_counter() - t0)
    changed = [n for n, k in keys.items() if before.get("items", {}).get(n) != k]
    replaced = [p.name for p in plan if p.layer_name in changed]
    if _cells(plan, changed) > whole_above * _cells(plan, keys):  # a refitted model: (nearly) every map
        _rebuild(prepared, plan, changed, hashes, min_size=overview_min_size if overviews else None)
        _save_keys(keys_path, target, names, keys)
        return UpdateResult(target, "rebuilt", tuple(replaced), tuple(n for n in names if n not in replaced),
                            time.perf_counter() - t0)
    # the keys stay while the file changes: a commit (or a rolled-back one) changes its size or time, so keys
    # that no longer describe it are not taken (and a failure leaves nothing to put back on a full disk)
    _replace_tables(prepared, plan, changed, hashes, overviews=overviews, overview_min_size=overview_min_size)
    _save_keys(keys_path, target, names, keys)
    kept = tuple(n for n in names if n not in replaced)
    return UpdateResult(target, "updated", tuple(replaced), kept, time.perf_counter() - t0)


def settle_journal(target: Path) -> None:
    """Roll back what a killed writer left in the file's rollback journal, and remove a journal
    that holds nothing to roll back: the file may be replaced whole next, and a journal left
    beside a new file would be played into it. Nobody else may be writing (the lock is taken)."""
    journal = target.with_name(target.name + "-journal")
    if not (target.exists() and journal.exists()):
        return
    con = sqlite3.connect(target, timeout=BUSY_TIMEOUT_S, isolation_level=None)
    try:
        con.execute("BEGIN IMMEDIATE")  # a hot journal is played back first; then no writer is live
        try:
            journal.unlink(missing_ok=True)
        finally:
            con.execute("ROLLBACK")
    finally:
        con.close()


def _cells(plan: Sequence[Planned], layers: Collection[str]) -> int:
    """Raster cells of the coverages of ``layers`` (a band's cells each)."""
    return sum(int(np.prod(cast(RasterLayer, p.layer).shape)) for p in plan if _is_raster(p) and p.layer_name in layers)


def _save_keys(keys_path: Path, target: Path, names: list[str], keys: dict[str, str]) -> None:
    keys_path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(keys_path, json.dumps({"file": _identity(target), "tables": names, "items": keys},
                                            sort_keys=True, indent=1) + "\n")


@contextlib.contextmanager
def _scratch(target: Path) -> Iterator[Path]:
    """A hidden scratch GeoPackage beside the target (a killed update's is removed by the next write)."""
    stem = temporary_stem(target)
    path = stem.with_name(stem.name + ".scratch.gpkg")
    try:
        yield path
    finally:
        for side in (path, path.with_name(path.name + "-journal")):
            side.unlink(missing_ok=True)


def _replace_tables(prepared: RunExport, plan: Sequence[Planned], changed: Sequence[str], hashes: Mapping[str, Any],
                    *, overviews: bool, overview_min_size: int) -> None:
    """Write the changed layers' tables into a scratch file, then swap them into the target in one transaction."""
    target = prepared.out_path
    layers = {n: lyr for n, lyr in prepared.scene.layers.items() if n in changed}
    tables = {n: t for n, t in prepared.tables.items() if n in changed}
    with _scratch(target) as scratch, reporting_disk_full(target):
        scratch_plan: list[Planned] = []
        if layers or tables:
            try:
                export_layers(layers, scratch, tables=tables, inputs={}, overviews=overviews,
                              overview_min_size=overview_min_size)
            except DiskFullError:
                raise DiskFullError(target) from None
            scratch_plan = plan_tables(layers, tables, {})
        _swap(target, scratch if scratch_plan else None, plan, scratch_plan, _run_record(prepared), hashes)


def _rebuild(prepared: RunExport, plan: Sequence[Planned], changed: Sequence[str], hashes: Mapping[str, Any],
             *, min_size: int | None) -> None:
    """The file written anew beside the target and renamed onto it: the changed layers' tables
    by the fresh export's writers (numbered as a fresh export numbers them), the others copied
    from the target as they are stored (rows, tiles, R-trees and ``gpkg_*`` rows: nothing
    encoded again), then the file-wide rows."""
    target = prepared.out_path
    order = _fresh_order(plan)
    fresh = [p for p in order if p.layer_name in changed]
    rasters = [p.name for p in order if _is_raster(p)]
    with atomic(target) as tmp, reporting_disk_full(target):
        contents = write_tables(tmp, fresh, {n: k for k, n in enumerate(rasters)}, new_file=True, min_size=min_size)
        con = sqlite3.connect(tmp, timeout=BUSY_TIMEOUT_S, isolation_level=None)
        try:
            con.execute("PRAGMA synchronous = OFF")  # the temporary is fsynced whole before its rename
            con.execute("PRAGMA journal_mode = MEMORY")
            con.execute("ATTACH DATABASE ? AS s", (str(target),))
            con.execute("BEGIN")  # the target read under one shared lock: no other writer commits meanwhile
            _copy_kept(con, [p for p in order if p.layer_name not in changed])
            styles = {r["f_table_name"]: r for r in _rows(con, f'SELECT * FROM s."{LAYER_STYLES_TABLE}"')
                      if r["f_table_name"] not in contents.records} if _has(con, "s", LAYER_STYLES_TABLE) else {}
            old_records = _table_records(con, "s")
            con.execute("COMMIT")
            con.execute("DETACH DATABASE s")  # the file-wide rows' SQL names no schema: only the new file is open
            con.execute("BEGIN")
            write_styles(con, contents.styles)
            styles.update({r["f_table_name"]: r for r in _rows(con, f'SELECT * FROM "{LAYER_STYLES_TABLE}"')})
            records = {p.name: contents.records.get(p.name) if p.layer_name in changed
                       else _refreshed(old_records.get(p.name), p) for p in order}
            _file_rows(con, plan, styles, records, _run_record(prepared), hashes, target.name)
            con.execute("COMMIT")
        finally:
            con.close()
        check_integrity(tmp)


def _copy_kept(con: sqlite3.Connection, kept: Sequence[Planned]) -> None:
    """The kept tables from ``s`` (the target) into the new file. GDAL makes every ``gpkg_*``
    table their rows go to in a new file, coverages or not (``tests/test_export_update.py``
    rebuilds one whose own tables are all coverages)."""
    srs = _srs_map(con)
    for p in kept:
        _copy(con, p.name, srs, 0)


def _run_record(prepared: RunExport) -> dict[str, Any]:
    """The ``geopackage``-scope metadata record but its tables and inputs, as a fresh export writes it."""
    return {"gisslip_version": software()["gisslip"], "created_utc": utc_now(), "software": software(),
            "scene": prepared.scene.info(), "crs_wkt": prepared.scene.crs.to_wkt(), **prepared.metadata}


def _connect(target: Path) -> sqlite3.Connection:
    con = sqlite3.connect(target, timeout=BUSY_TIMEOUT_S, isolation_level=None)
    con.execute("PRAGMA synchronous = FULL")
    mode = con.execute("PRAGMA journal_mode").fetchone()[0]
    if str(mode).lower() not in ("delete", "wal", "truncate", "persist"):
        con.execute("PRAGMA journal_mode = DELETE")
    return con


def _swap(target: Path, scratch: Path | None, plan: Sequence[Planned], scratch_plan: Sequence[Planned],
          run_record: dict[str, Any], hashes: Mapping[str, Any]) -> None:
    con = _connect(target)
    try:
        if scratch is not None:
            con.execute("ATTACH DATABASE ? AS s", (str(scratch),))
        con.execute("BEGIN IMMEDIATE")
        try:
            _apply(con, plan, scratch_plan if scratch is not None else [], run_record, hashes, target.name)
            con.execute("COMMIT")
        except BaseException:
            con.execute("ROLLBACK")
            raise
    finally:
        con.close()


def _apply(con: sqlite3.Connection, plan: Sequence[Planned], scratch_plan: Sequence[Planned],
           run_record: dict[str, Any], hashes: Mapping[str, Any], gpkg_name: str) -> None:
    """Inside the transaction: every changed table from ``s``, then the file-wide rows."""
    order = [p.name for p in _fresh_order(plan)]
    new = {p.name for p in scratch_plan}
    old_styles = _rows(con, f'SELECT * FROM main."{LAYER_STYLES_TABLE}"') if _has(con, "main", LAYER_STYLES_TABLE) \
        else []
    new_styles = _rows(con, f'SELECT * FROM s."{LAYER_STYLES_TABLE}"') if new and _has(con, "s", LAYER_STYLES_TABLE) \
        else []
    old_records = _table_records(con, "main")
    new_records = _table_records(con, "s") if new else {}
    srs = _srs_map(con) if new else {}
    rasters = [p.name for p in _fresh_order(plan) if _is_raster(p)]
    scratch_rasters = [p.name for p in _fresh_order(scratch_plan) if _is_raster(p)]
    for name in [n for n in order if n in new]:
        _drop(con, name)
        delta = (rasters.index(name) - scratch_rasters.index(name)) * TILE_ID_BLOCK if name in scratch_rasters else 0
        _copy(con, name, srs, delta)
    styles = {r["f_table_name"]: r for r in old_styles if r["f_table_name"] not in new}
    styles.update({r["f_table_name"]: r for r in new_styles})
    planned = {p.name: p for p in plan}
    records = {n: new_records.get(n) if n in new else _refreshed(old_records.get(n), planned[n]) for n in order}
    _file_rows(con, plan, styles, records, run_record, hashes, gpkg_name)


def _file_rows(con: sqlite3.Connection, plan: Sequence[Planned], styles: Mapping[str, dict[str, Any]],
               records: Mapping[str, dict[str, Any] | None], run_record: dict[str, Any], hashes: Mapping[str, Any],
               gpkg_name: str) -> None:
    """The file-wide rows of the tables as they now are: ``layer_styles`` (``styles``: table ->
    its row), the metadata (``records``: table -> its record, in the file's order) and the QGIS projects."""
    order = [p.name for p in _fresh_order(plan)]
    _write_styles(con, [styles[n] for n in order if n in styles])
    for table in ("gpkg_metadata_reference", "gpkg_metadata"):  # a new file has none yet
        if _has(con, "main", table):
            con.execute(f"DELETE FROM main.{table}")
    tables = [r["table"] for r in records.values() if r is not None and "table" in r]
    write_metadata(con, {**run_record, "tables": tables, "inputs": dict(hashes)},
                   {n: r for n, r in records.items() if r is not None})
    _project(con, plan, {n: r.get("styleQML") for n, r in styles.items()}, gpkg_name)


def _refreshed(record: dict[str, Any] | None, p: Planned) -> dict[str, Any] | None:
    """A kept table's metadata record with its layer's description as it is now (a moved file's
    path, say), its style and statistics as written, in the order a fresh export writes them."""
    if record is None or not isinstance(p.layer, Layer):
        return record
    out = layer_record(p.layer, None)
    out["style"] = record.get("style", out["style"])
    out.update({k: v for k, v in record.items() if k not in out})
    return out


def _is_raster(p: Planned) -> bool:
    return isinstance(p.layer, Layer) and p.layer.kind is LayerKind.RASTER


def _rows(con: sqlite3.Connection, sql: str, args: Sequence[Any] = ()) -> list[dict[str, Any]]:
    cur = con.execute(sql, args)
    cols = [d[0] for d in cur.description]
    return [dict(zip(cols, row, strict=True)) for row in cur.fetchall()]


def _has(con: sqlite3.Connection, schema: str, table: str) -> bool:
    return con.execute(f"SELECT 1 FROM {schema}.sqlite_master WHERE type = 'table' AND name = ?",
                       (table,)).fetchone() is not None


def _table_records(con: sqlite3.Connection, schema: str) -> dict[str, dict[str, Any]]:
    """The table-scope metadata records of a file, by table."""
    if not _has(con, schema, "gpkg_metadata_reference"):
        return {}
    rows = con.execute(f"SELECT r.table_name, m.metadata FROM {schema}.gpkg_metadata_reference r "
                       f"JOIN {schema}.gpkg_metadata m ON m.id = r.md_file_id WHERE r.reference_scope = 'table'")
    return {str(t): json.loads(m) for t, m in rows.fetchall()}


def _srs_map(con: sqlite3.Connection) -> dict[int, int]:
    """Scratch srs_id -> the target's row of the same definition (added when the target has none)."""
    out: dict[int, int] = {}
    cols = [r[1] for r in con.execute("PRAGMA s.table_info(gpkg_spatial_ref_sys)").fetchall()]
    have = {tuple(r[1:]): r[0] for r in con.execute(
        f"SELECT srs_id, {', '.join(c for c in cols if c not in ('srs_id', 'srs_name'))} "
        "FROM main.gpkg_spatial_ref_sys").fetchall()}
    for row in _rows(con, "SELECT * FROM s.gpkg_spatial_ref_sys"):
        key = tuple(row[c] for c in cols if c not in ("srs_id", "srs_name"))
        if key in have:
            out[row["srs_id"]] = have[key]
            continue
        taken = con.execute("SELECT 1 FROM main.gpkg_spatial_ref_sys WHERE srs_id = ?", (row["srs_id"],)).fetchone()
        srs_id = row["srs_id"] if not taken else \
            int(con.execute("SELECT max(srs_id) FROM main.gpkg_spatial_ref_sys").fetchone()[0]) + 1
        con.execute(f"INSERT INTO main.gpkg_spatial_ref_sys ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})",
                    [srs_id if c == "srs_id" else row[c] for c in cols])
        out[row["srs_id"]] = srs_id
    return out


def _objects(con: sqlite3.Connection, schema: str, name: str) -> list[tuple[str, str, str | None]]:
    """(type, name, sql) of a table's objects: the table, its R-tree tables, indexes and triggers."""
    like = f"rtree\\_{name.replace('_', chr(92) + '_')}\\_%"
    return [(t, n, sql) for t, n, sql in con.execute(
        f"SELECT type, name, sql FROM {schema}.sqlite_master WHERE tbl_name = ? OR name LIKE ? ESCAPE '\\' "
        "ORDER BY rowid", (name, like)).fetchall()]


def _drop(con: sqlite3.Connection, name: str) -> None:
    for kind, obj, sql in _objects(con, "main", name):
        if kind == "table" and sql and sql.upper().startswith("CREATE VIRTUAL TABLE"):
            con.execute(f'DROP TABLE main."{obj}"')
    if _has(con, "main", name):
        con.execute(f'DROP TABLE main."{name}"')
    for table, column in _PER_TABLE_ROWS:
        if _has(con, "main", table):
            con.execute(f'DELETE FROM main."{table}" WHERE "{column}" = ?', (name,))
    if _has(con, "main", _TILE_STATS):
        con.execute(f"DELETE FROM main.{_TILE_STATS} WHERE tpudt_name = ?", (name,))


def _copy(con: sqlite3.Connection, name: str, srs: Mapping[int, int], delta: int) -> None:
    """A table of the scratch file into the target: its tables and rows, then indexes and triggers."""
    objects = _objects(con, "s", name)
    virtual = {obj for kind, obj, sql in objects if kind == "table" and sql and
               sql.upper().startswith("CREATE VIRTUAL TABLE")}
    shadow = {f"{v}_{part}" for v in virtual for part in ("node", "parent", "rowid")}
    tables = [(obj, sql) for kind, obj, sql in objects if kind == "table" and obj not in shadow and sql]
    for obj, sql in tables:
        con.execute(sql)
        if obj in virtual:  # an R-tree: its nodes as the scratch file has them (GDAL's bulk build), not rebuilt
            for part in ("node", "parent", "rowid"):
                con.execute(f'DELETE FROM main."{obj}_{part}"')
                con.execute(f'INSERT INTO main."{obj}_{part}" SELECT * FROM s."{obj}_{part}"')
        elif obj == name and delta:
            cols = [r[1] for r in con.execute(f'PRAGMA s.table_info("{obj}")').fetchall()]
            picked = ", ".join(f'"{c}" + {delta}' if c == "id" else f'"{c}"' for c in cols)
            con.execute(f'INSERT INTO main."{obj}" SELECT {picked} FROM s."{obj}"')
        else:
            con.execute(f'INSERT INTO main."{obj}" SELECT * FROM s."{obj}"')
    for kind in ("index", "trigger"):
        for k, _, ddl in objects:
            if k == kind and ddl:
                con.execute(ddl)
    for table, column in _PER_TABLE_ROWS:
        if not (_has(con, "s", table) and _has(con, "main", table)):
            continue
        for row in _rows(con, f'SELECT * FROM s."{table}" WHERE "{column}" = ?', (name,)):
            row.pop("id", None)  # a surrogate key (the coverage ancillary's): numbered anew
            if "srs_id" in row and row["srs_id"] is not None:
                row["srs_id"] = srs.get(row["srs_id"], row["srs_id"])
            names = ", ".join(f'"{c}"' for c in row)
            con.execute(f'INSERT INTO main."{table}" ({names}) VALUES ({", ".join("?" * len(row))})',
                        list(row.values()))
    if _has(con, "s", _TILE_STATS):
        con.execute(f"INSERT INTO main.{_TILE_STATS} (tpudt_name, tpudt_id, scale, offset, min, max, mean, std_dev) "
                    f"SELECT tpudt_name, tpudt_id + {delta}, scale, offset, min, max, mean, std_dev "
                    f"FROM s.{_TILE_STATS} WHERE tpudt_name = ? ORDER BY id", (name,))


def _write_styles(con: sqlite3.Connection, rows: Sequence[dict[str, Any]]) -> None:
    """``layer_styles`` as a fresh export numbers it (ids from 1, in the tables' order)."""
    if not rows:
        return
    con.execute(f'DELETE FROM "{LAYER_STYLES_TABLE}"')
    with contextlib.suppress(sqlite3.OperationalError):  # no sqlite_sequence: nothing numbered yet
        con.execute("DELETE FROM sqlite_sequence WHERE name = ?", (LAYER_STYLES_TABLE,))
    cols = [c for c in rows[0] if c != "id"]
    for r in rows:
        con.execute(f'INSERT INTO "{LAYER_STYLES_TABLE}" ({", ".join(cols)}) VALUES ({", ".join("?" * len(cols))})',
                    [r[c] for c in cols])
    register_attributes(con, LAYER_STYLES_TABLE, "Default QGIS styles written by gisslip", len(rows))


def _project(con: sqlite3.Connection, plan: Sequence[Planned], qml: Mapping[str, str | None], gpkg_name: str) -> None:
    """The QGIS projects of every table (their styles as stored), as a fresh export writes them."""
    layers = []
    for k, p in enumerate(_fresh_order(plan)):
        if _is_raster(p):
            raster = cast(RasterLayer, p.layer)
            cov = new_coverage(p.name, raster, int(p.band or 1), k)
            layers.append(raster_project_layer(cov, qml.get(p.name) or ""))
            continue
        frame = with_lengths(cast(VectorLayer, p.layer)) if isinstance(p.layer, Layer) else p.layer
        kind = "features" if has_geometry(storable(frame)) else "attributes"
        layers.append(vector_project_layer(p, frame, kind, qml.get(p.name)))
    store_project(con, layers, gpkg_name, plan)
