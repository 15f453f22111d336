"""The GeoPackage: feature, attribute and coverage tables, their styles, the metadata and the QGIS project."""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np

from gisslip.digest import FileDigests
from gisslip.errors import InputError
from gisslip.export.band_styles import coverage_style
from gisslip.export.coverages import Coverage, band_label, create_table, fix_coverages, new_coverage
from gisslip.export.files import atomic, check_integrity, sqlite
from gisslip.export.metadata import inputs_record, layer_record, software, utc_now, write_metadata, write_styles
from gisslip.export.project import raster_project_layer, vector_project_layer, write_project
from gisslip.export.qml import raster_qml, vector_qml
from gisslip.export.sites import SITES_STYLE
from gisslip.export.sld import raster_sld, vector_sld
from gisslip.export.tables import (
    GEOMETRY_COLUMN,
    OVERVIEW_MIN_SIZE,
    ExportedTable,
    ExportResult,
    Planned,
    as_mapping,
    plan_tables,
)
from gisslip.export.tiles import write_tiles
from gisslip.export.vectors import with_lengths, write_table
from gisslip.layer import Layer, LayerKind
from gisslip.layer_raster import RasterLayer
from gisslip.layer_vector import VectorLayer
from gisslip.overwrite import input_file, refuse_overwrite
from gisslip.qgis_project import ProjectLayer


@dataclasses.dataclass
class Contents:
    """What the tables written so far add to the file's styles, metadata and project (a
    :func:`write_tables` caller writes them itself)."""

    exported: list[ExportedTable] = dataclasses.field(default_factory=list)
    styles: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    project: list[ProjectLayer] = dataclasses.field(default_factory=list)
    records: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)

    def add_style(self, table: str, geometry_column: str, qml: str, sld: str, label: str) -> None:
        self.styles.append({"f_table_name": table, "f_geometry_column": geometry_column, "styleName": table,
                            "styleQML": qml, "styleSLD": sld, "description": f"gisslip default style: {label}"})


def _is_raster(p: Planned) -> bool:
    return isinstance(p.layer, Layer) and p.layer.kind is LayerKind.RASTER


def export_layers(layers: Mapping[str, Layer] | Iterable[Layer], out_path: str | os.PathLike[str], *,
                  metadata: Mapping[str, Any] | None = None, tables: Mapping[str, Any] | None = None,
                  table_names: Mapping[str, str] | None = None, inputs: Mapping[str, Any] | None = None,
                  overviews: bool = True, overview_min_size: int = OVERVIEW_MIN_SIZE,
                  digests: FileDigests | None = None) -> ExportResult:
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
    digests : FileDigests, optional
        The inputs' SHA-256s already known (a run's: :meth:`gisslip.digest.FileDigests.of_run`).

    Returns
    -------
    ExportResult
    """
    from gisslip.progress import bar

    t0 = time.perf_counter()
    layers = as_mapping(layers)
    plan = plan_tables(layers, dict(tables or {}), dict(table_names or {}))
    out_path = Path(out_path)
    if out_path.suffix.lower() != ".gpkg":
        raise InputError("expected a .gpkg file name for the GeoPackage", source=out_path)
    hashes = inputs_record(_inputs(layers, inputs, out_path), digests=digests)
    contents = Contents()
    vectors = [p for p in plan if not _is_raster(p)]
    rasters = [p for p in plan if _is_raster(p)]
    total_cells = sum(int(np.prod(cast(RasterLayer, p.layer).shape)) for p in rasters)
    with atomic(out_path) as tmp, bar(desc=f"export {out_path.name}", total=total_cells or None, unit="cell") as pbar:
        for k, p in enumerate(vectors):
            _write_vector(tmp, p, contents, first=k == 0)
        _write_coverages(tmp, rasters, contents, first=not vectors, min_size=overview_min_size if overviews else None,
                         progress=pbar.update)
        record = {"gisslip_version": software()["gisslip"], "created_utc": utc_now(), "software": software(),
                  **dict(metadata or {}), "tables": [t.to_dict() for t in contents.exported], "inputs": hashes}
        _write_records(tmp, contents, record, out_path.name, plan)
        check_integrity(tmp)
    return ExportResult(out_path, tuple(contents.exported), time.perf_counter() - t0)


def _inputs(layers: Mapping[str, Layer], inputs: Mapping[str, Any] | None, out_path: Path) -> Mapping[str, Any]:
    """The files to hash into the metadata (``inputs``, or each layer's file), refusing an
    ``out_path`` that is one of them or of the layers' files."""
    guarded: dict[str, Any] = {f"layer {name}": input_file(layer) for name, layer in layers.items()
                               if getattr(layer, "path", None) is not None}
    guarded.update(inputs or {})
    refuse_overwrite([out_path], guarded)
    if inputs is None:
        inputs = {name: layer.path for name, layer in layers.items() if getattr(layer, "path", None) is not None}
    return inputs


def _write_records(tmp: Path, contents: Contents, record: dict[str, Any], file_name: str,
                   plan: Sequence[Planned]) -> None:
    """What the tables add to the file, once they are written: their styles, the metadata and
    the QGIS project."""
    with sqlite(tmp) as con:
        if contents.styles:
            write_styles(con, contents.styles)
        write_metadata(con, record, contents.records)
        if contents.project:
            write_project(con, contents.project, file_name, plan)


def _write_vector(tmp: Path, p: Planned, contents: Contents, *, first: bool) -> None:
    """One feature or attribute table, its style, project layer and metadata record."""
    layer = cast(VectorLayer, p.layer) if isinstance(p.layer, Layer) else None
    frame = with_lengths(layer) if layer is not None else p.layer
    description = layer.description if layer is not None else p.layer_name
    data_type = write_table(tmp, frame, p.name, description=description, first=first)
    table = ExportedTable(p.name, p.layer_name, data_type, None, int(len(frame)))
    contents.exported.append(table)
    style = p.style or (layer.style if layer is not None else (SITES_STYLE if data_type == "features" else None))
    valid_range = layer.valid_range if layer is not None else None
    qml = None
    if style is not None and data_type == "features":
        qml = vector_qml(style, frame, valid_range=valid_range)
        contents.add_style(p.name, GEOMETRY_COLUMN, qml, vector_sld(style, frame, p.name, valid_range=valid_range),
                           style.label)
    contents.project.append(vector_project_layer(p, frame, data_type, qml))
    record = (layer_record(layer, style) if layer is not None
              else {"name": p.layer_name, "kind": data_type,
                    "columns": [str(c) for c in frame.columns if c != "geometry"],
                    "style": style.to_dict() if style else None})
    record["table"] = table.to_dict()
    contents.records[p.name] = record


def write_tables(tmp: Path, plan: Sequence[Planned], indices: Mapping[str, int], *, new_file: bool,
                 min_size: int | None = None, progress: Callable[[int], Any] = lambda n: None) -> Contents:
    """Write the tables of ``plan`` into a GeoPackage (``new_file``: the first table creates it),
    as a fresh export writes them.

    The feature and attribute tables first, then the coverages, each numbered by ``indices``
    (table -> its place among the whole file's coverages, so that its tile ids are a fresh
    export's). The file-wide rows (styles, metadata, the QGIS projects) are left to the
    caller: what the tables add to them is returned. ``min_size``: see :func:`_write_coverages`.
    """
    contents = Contents()
    vectors = [p for p in plan if not _is_raster(p)]
    for k, p in enumerate(vectors):
        _write_vector(tmp, p, contents, first=new_file and k == 0)
    rasters = [p for p in plan if _is_raster(p)]
    _write_coverages(tmp, rasters, contents, first=new_file and not vectors, min_size=min_size, progress=progress,
                     indices=[indices[p.name] for p in rasters])
    return contents


def _write_coverages(tmp: Path, rasters: Sequence[Planned], contents: Contents, *, first: bool,
                     min_size: int | None, progress: Callable[[int], Any],
                     indices: Sequence[int] | None = None) -> None:
    """Every raster band as a coverage: all tables first, then the tiles of all of them in one
    stream with their overviews (rasters larger than ``min_size`` on a side; None: none),
    then units and nodata checked, and each coverage's style, project layer and metadata record.
    ``indices``: each coverage's place among the file's coverages (default: its place in ``rasters``)."""
    places = list(indices) if indices is not None else list(range(len(rasters)))
    covs = [new_coverage(p.name, cast(RasterLayer, p.layer), int(p.band or 1), k,
                         overviews=min_size is not None and max(cast(RasterLayer, p.layer).shape) > min_size)
            for k, p in zip(places, rasters, strict=True)]
    if not covs:
        return
    for k, cov in enumerate(covs):
        create_table(tmp, cov, first=first and k == 0)
    write_tiles(tmp, covs, progress=progress)
    tables = {}
    for p, cov in zip(rasters, covs, strict=True):
        tables[cov.table] = ExportedTable(cov.table, p.layer_name, "2d-gridded-coverage", cov.band,
                                          int(np.prod(cov.layer.shape)))
        contents.exported.append(tables[cov.table])
    with sqlite(tmp) as con:
        fix_coverages(con, covs, {cov.table: coverage_style(cov)[0].label for cov in covs})
    for cov in covs:
        _describe_coverage(cov, tables[cov.table], contents)


def _describe_coverage(cov: Coverage, table: ExportedTable, contents: Contents) -> None:
    """A written coverage's style, project layer and metadata record."""
    style, vr = coverage_style(cov)
    qml = raster_qml(style, valid_range=vr, data_range=cov.value_range)
    contents.project.append(raster_project_layer(cov, qml))
    contents.add_style(cov.table, "", qml, raster_sld(style, cov.table, valid_range=vr), style.label)
    record = layer_record(cov.layer, style)
    record.update(band=cov.band, band_description=band_label(cov.layer, cov.band), gpkg_dtype=cov.dtype,
                  nodata=cov.nodata, value_range=cov.value_range, source_nodata=cov.layer.nodata,
                  table=table.to_dict())
    contents.records[cov.table] = record


def export_scene(scene, out_path: str | os.PathLike[str], *, metadata: Mapping[str, Any] | None = None,
                 **kwargs: Any) -> ExportResult:
    """Write every layer of a :class:`gisslip.Scene` into one GeoPackage (see :func:`export_layers`)."""
    meta = {"scene": scene.info(), "crs_wkt": scene.crs.to_wkt(), **dict(metadata or {})}
    return export_layers(scene.layers, out_path, metadata=meta, **kwargs)

