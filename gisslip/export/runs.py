"""A run folder as one GeoPackage: the scene completed with the run's layers, extra tables, inputs."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any, cast

import numpy as np

from gisslip.digest import FileDigests
from gisslip.errors import InputError
from gisslip.export.files import refuse_side_outputs
from gisslip.export.geojson import export_geojson, geojson_targets
from gisslip.export.geopackage import export_scene
from gisslip.export.geotiff import export_rasters, raster_targets
from gisslip.export.sites import SITES_STYLE, sites_summary
from gisslip.export.tables import DEFAULT_GPKG_NAME, OVERVIEW_MIN_SIZE, SITES_TABLE, TRAINING_TABLE, ExportResult
from gisslip.layer import Layer, LayerKind
from gisslip.layer_vector import VectorLayer
from gisslip.overwrite import key_file, refuse_overwrite, same_file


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
    a, b = cast(VectorLayer, full).data, cast(VectorLayer, part).data
    if idc not in a.columns or idc not in b.columns or len(b) >= len(a) or not b[idc].isin(a[idc]).all():
        return None
    if b.crs is not None and a.crs is not None and not a.crs.equals(b.crs):
        a = a.to_crs(b.crs)
    rest = a[~a[idc].isin(b[idc])]
    merged = pd.concat([b.assign(**{IN_RUN_COLUMN: 1}), rest.assign(**{IN_RUN_COLUMN: 0})], ignore_index=True)
    order = pd.Index(a[idc]).get_indexer(merged[idc])
    merged = merged.iloc[np.argsort(order, kind="stable")].reset_index(drop=True)
    merged = merged[[c for c in merged.columns if c != "geometry"] + ["geometry"]]
    frame = merged.set_geometry("geometry", crs=b.crs)
    layer = type(cast(VectorLayer, part)).from_frame(frame, name=part.name, style=part.style)
    layer.path = part.path  # the run's file; the scene's is hashed beside it
    return layer


def _layer_paths(name: str, layer: Layer, base, run_layers: Mapping[str, Layer]) -> dict[str, Any]:
    paths = {f"layer/{name}": key_file(layer)}  # a clipped view's VRT: a mosaic tile is not hashed whole
    if base is not None and name in run_layers and name in base.layers and base.layers[name].path != layer.path:
        paths[f"layer/{name}/scene"] = key_file(base.layers[name])
    return paths


def export_run(run_dir: str | os.PathLike[str], out_path: str | os.PathLike[str] | None = None, *,
               geotiff_dir: str | os.PathLike[str] | None = None, geojson_dir: str | os.PathLike[str] | None = None,
               cog: bool = True, overviews: bool = True, record: bool = True,
               overview_min_size: int = OVERVIEW_MIN_SIZE, digests: FileDigests | None = None) -> ExportResult:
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
    digests : FileDigests, optional
        The SHA-256s of the inputs already known; by default the run folder's
        (:meth:`gisslip.digest.FileDigests.of_run`), kept there for the next export.

    Returns
    -------
    ExportResult
        The tables of the GeoPackage, and in ``files`` the side outputs.

    Notes
    -----
    The run folder's writer lock is held throughout (:func:`gisslip.runlock.writer_lock`):
    an export while another process writes the folder refuses, naming it.

    Tables: every layer of :meth:`gisslip.run.Run.scene` (the input scene and the run's own
    layers), ``training_table`` (when the run recorded ``files.training_table``) and
    ``sites``, a per-site summary of the training table, or else of the first vector layer
    with ``site`` and ``slip_pct`` columns, located at the centroid of that site's features.
    """
    from gisslip.runlock import writer_lock

    with writer_lock(run_dir):  # a no-op inside the chain, which holds it
        with FileDigests.kept(run_dir, digests) as known:
            return _export_run(run_dir, out_path, geotiff_dir=geotiff_dir, geojson_dir=geojson_dir, cog=cog,
                               overviews=overviews, record=record, overview_min_size=overview_min_size,
                               digests=known)


def _export_run(run_dir: str | os.PathLike[str], out_path: str | os.PathLike[str] | None, *,
                geotiff_dir: str | os.PathLike[str] | None, geojson_dir: str | os.PathLike[str] | None,
                cog: bool, overviews: bool, record: bool, overview_min_size: int,
                digests: FileDigests) -> ExportResult:
    from gisslip.run import record as record_run

    t0 = time.perf_counter()
    prepared = prepare_run_export(run_dir, out_path)
    run, out_path, layers = prepared.run, prepared.out_path, prepared.scene.layers
    if geotiff_dir is not None:
        refuse_side_outputs(layers, raster_targets(layers, Path(geotiff_dir)))
    if geojson_dir is not None:
        refuse_side_outputs(layers, geojson_targets(layers, Path(geojson_dir)))
    result = export_prepared(prepared, overviews=overviews, overview_min_size=overview_min_size, digests=digests)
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


@dataclasses.dataclass(frozen=True)
class RunExport:
    """What the GeoPackage of a run is made of (:func:`prepare_run_export`), before anything is written."""

    run: Any
    out_path: Path
    scene: Any
    tables: dict[str, Any]
    inputs: dict[str, Any]
    metadata: dict[str, Any]


def prepare_run_export(run_dir: str | os.PathLike[str], out_path: str | os.PathLike[str] | None = None, *,
                       input_scene: Any = None) -> RunExport:
    """The scene (the input scene completed with the run's layers), extra tables, hashed inputs
    and run metadata of a run folder's GeoPackage; every target is checked against the inputs.
    ``input_scene``: the run's input scene, when the caller has it open."""
    from gisslip.run import Run
    from gisslip.scene import Scene

    run = Run.open(run_dir)
    out = Path(out_path) if out_path is not None else run.root / DEFAULT_GPKG_NAME
    base = run.input_scene(input_scene)
    run_layers = run.run_layers()
    layers = _completed_layers(dict(base.layers) if base else {}, run_layers)
    scene = Scene.from_layers(layers, base.crs if base else None, name=base.name if base else run.root.name)
    inputs = _run_inputs(run, base, scene.layers, run_layers, out)
    # every target checked before anything is written (the side outputs too)
    refuse_overwrite([out], inputs)
    return RunExport(run, out, scene, _extra_tables(run, scene.layers), inputs, _run_metadata(run))


def export_prepared(prepared: RunExport, *, overviews: bool = True, overview_min_size: int = OVERVIEW_MIN_SIZE,
                    digests: FileDigests | None = None) -> ExportResult:
    """The GeoPackage of a run as :func:`prepare_run_export` read it, written whole and atomically
    (no side outputs, nothing recorded in ``run.json``)."""
    return export_scene(prepared.scene, prepared.out_path, metadata=prepared.metadata, tables=prepared.tables,
                        inputs=prepared.inputs, overviews=overviews, overview_min_size=overview_min_size,
                        digests=digests)


def _extra_tables(run: Any, layers: Mapping[str, Layer]) -> dict[str, Any]:
    """``training_table`` (when the run recorded one) and the ``sites`` summary."""
    import pandas as pd

    tables: dict[str, Any] = {}
    sited = [cast(VectorLayer, layer).data for layer in layers.values() if layer.kind is LayerKind.VECTOR]
    sited = [frame for frame in sited if "site" in frame.columns and "slip_pct" in frame.columns]
    locations = sited[0] if sited else None
    training = None
    files = run.index.get("files", {})
    if "training_table" in files and (run.root / files["training_table"]).exists():
        try:
            training = pd.read_csv(run.root / files["training_table"])
        except (OSError, ValueError) as exc:  # pandas' parser errors are ValueErrors
            raise InputError(f"cannot read the training table ({exc})", source=run.root / files["training_table"]) \
                from None
        tables[TRAINING_TABLE] = training
    source = training if training is not None and "site" in training.columns else locations
    if source is not None and "site" in source.columns:
        tables[SITES_TABLE] = (sites_summary(source, locations=locations), SITES_STYLE)
    return tables


def _run_inputs(run: Any, base: Any, layers: Mapping[str, Layer], run_layers: Mapping[str, Layer],
                out_path: Path) -> dict[str, Any]:
    """The files hashed into the metadata: the scene manifest, every layer's file, the models,
    the run's recorded files.

    run.json is not hashed: it is rewritten after the export (the export records itself in
    it), so a hash taken here could never match; its content at export time is embedded.
    """
    inputs: dict[str, Any] = {}
    if run.scene_path is not None:
        manifest = run.scene_path / "scene.toml" if run.scene_path.is_dir() else run.scene_path
        inputs["scene/manifest"] = manifest
    for name, layer in layers.items():
        for key, path in _layer_paths(name, layer, base, run_layers).items():
            inputs[key] = path
    for name, path in run.models.items():
        inputs[f"model/{name}"] = path
    for key, rel in run.index.get("files", {}).items():
        p = run.root / rel
        if not (key == "geopackage" and same_file(p, out_path)):  # replacing its own earlier export is a rerun
            inputs[f"file/{key}"] = p
    return inputs


def _run_metadata(run: Any) -> dict[str, Any]:
    models = {name: _read_json(path) for name, path in run.models.items()}
    return {"run": {"root": str(run.root.resolve()), "index": run.index},
            "models": models, "default_model": run.index.get("default_model"),
            "timings_s": run.index.get("timings_s", {})}
