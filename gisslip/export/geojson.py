"""GeoJSON side outputs for web maps (MMGIS), plain and Enhanced, in Mars lon/lat."""

from __future__ import annotations

import contextlib
import json
import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, cast

from gisslip.crs import GEOGRAPHIC, ensure_mars
from gisslip.errors import GisslipError
from gisslip.export.colours import geometry_family
from gisslip.export.files import atomic, refuse_side_outputs
from gisslip.export.geotiff import write_sidecar_qml
from gisslip.export.qml import vector_qml
from gisslip.export.tables import as_mapping, table_name
from gisslip.export.vectors import integer_ids, storable
from gisslip.layer import Layer, LayerKind
from gisslip.layer_vector import VectorLayer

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
        with contextlib.suppress(GisslipError, OSError, ValueError):  # a raster it cannot sample is left out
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
    layers = as_mapping(layers)
    rasters = as_mapping(rasters or {})
    vectors = {name: cast(VectorLayer, layer) for name, layer in layers.items() if layer.kind is LayerKind.VECTOR}
    refuse_side_outputs({**layers, **rasters}, geojson_targets(layers, out_dir))
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for name, layer in vectors.items():
        frame = integer_ids(storable(layer.data))
        ensure_mars(frame.crs, source=name)
        lonlat = frame.to_crs(GEOGRAPHIC)
        target = out_dir / f"{table_name(name)}.geojson"
        with atomic(target) as tmp:
            pyogrio.write_dataframe(lonlat, tmp, driver="GeoJSON",
                                    layer_options={"RFC7946": "NO", "COORDINATE_PRECISION": str(precision),
                                                   "WRITE_NAME": "NO"})
        written.append(target)
        written.append(write_sidecar_qml(target, vector_qml(layer.style, frame, valid_range=layer.valid_range)))
        doc = _enhanced_geojson(target, frame, rasters) if enhanced and geometry_family(frame) == "line" else None
        if doc is not None:
            enh = out_dir / f"{table_name(name)}.enhanced.geojson"
            with atomic(enh) as tmp:
                tmp.write_text(json.dumps(doc, separators=(",", ":"), allow_nan=False))
            written.append(enh)
    return written


def geojson_targets(layers: Mapping[str, Layer], out_dir: Path) -> list[Path]:
    return [out_dir / f"{table_name(n)}{ext}" for n, lyr in layers.items() if lyr.kind is LayerKind.VECTOR
            for ext in (".geojson", ".qml", ".enhanced.geojson")]
