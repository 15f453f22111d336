"""The QGIS project embedded in the GeoPackage: layers in groups, joins, what is shown at start."""

from __future__ import annotations

import dataclasses
import sqlite3
from collections.abc import Sequence
from pathlib import Path
from types import MappingProxyType
from typing import cast

from gisslip.crs import transformer
from gisslip.export.colours import geometry_family
from gisslip.export.coverages import Coverage, band_units
from gisslip.export.tables import Planned
from gisslip.layer import Layer, LayerKind
from gisslip.layer_vector import VectorLayer
from gisslip.qgis_project import (
    DEFAULT_PROJECT_NAME,
    LONLAT_PROJECT_NAME,
    ProjectLayer,
    VectorJoin,
    project_qgz,
    project_xml,
    write_project_table,
)

#: Layer-tree groups of the project, top first (risk maps get a group each, after "Rover data").
GROUP_ROVER, GROUP_TI, GROUP_BASE, GROUP_TABLES = "Rover data", "Thermal inertia", "Base maps", "Tables"
_TI_UNITS = "J m-2 K-1 s-1/2"
_FAMILY_GEOMETRY = MappingProxyType({"marker": "Point", "line": "Line", "fill": "Polygon"})
#: Columns a point layer is labelled with, the first present.
_LABEL_COLUMNS = ("site", "name")


def vector_project_layer(p: Planned, frame, data_type: str, qml: str | None) -> ProjectLayer:
    units = p.layer.units if isinstance(p.layer, Layer) else ""
    if data_type != "features":
        return ProjectLayer(p.name, p.name, "vector", GROUP_TABLES, visible=False)
    family = geometry_family(frame)
    label = next((c for c in _LABEL_COLUMNS if family == "marker" and c in frame.columns), None)
    x0, y0, x1, y1 = (float(b) for b in frame.total_bounds)
    bounds = (x0, y0, x1, y1) if len(frame) else None
    return ProjectLayer(p.name, p.name, "vector", GROUP_TI if units == _TI_UNITS else GROUP_ROVER, qml,
                        frame.crs.to_wkt() if frame.crs is not None else None, bounds, _FAMILY_GEOMETRY[family],
                        label_field=label)


def raster_project_layer(cov: Coverage, qml: str) -> ProjectLayer:
    layer = cov.layer
    if int(layer.count) > 1:
        group = f"Risk map {layer.name}" if layer.plugin == "slip_risk" else layer.name
    else:
        group = GROUP_TI if band_units(layer, cov.band) == _TI_UNITS else GROUP_BASE
    return ProjectLayer(cov.table, cov.table, "raster", group, qml, layer.crs.to_wkt(), layer.bounds)


def _joins(project: Sequence[ProjectLayer], plan: Sequence[Planned]) -> dict[str, tuple[VectorJoin, ...]]:
    """Join each table's ``<x>_<id>`` column to the table whose layer is identified by ``<id>``
    (drives' ``gts_footprint_id`` to the footprints' ``footprint_id``)."""
    columns, ids = {}, {}
    for p in plan:
        if isinstance(p.layer, Layer) and p.layer.kind is LayerKind.RASTER:
            continue
        frame = cast(VectorLayer, p.layer).data if isinstance(p.layer, Layer) else p.layer
        columns[p.name] = [str(c) for c in frame.columns]
        idc = getattr(p.layer, "id_column", None)
        if idc and idc in columns[p.name]:
            ids[p.name] = idc
    out: dict[str, tuple[VectorJoin, ...]] = {}
    for layer in project:
        found = [VectorJoin(c, other, idc, f"{other}_") for c in columns.get(layer.table, ())
                 for other, idc in ids.items() if other != layer.table and c != idc and c.endswith(f"_{idc}")]
        if found:
            out[layer.table] = tuple(found)
    return out


def _arranged(project: Sequence[ProjectLayer], plan: Sequence[Planned]) -> tuple[list[ProjectLayer], list[str]]:
    """Layers with their joins and visibility, and the group order (top first).

    Shown at start: the vectors, the first risk map's first band, and the first raster of
    each other group (a grey one, the ortho, preferred): stacked opaque rasters would only
    hide each other.
    """
    joins = _joins(project, plan)
    risk_groups = list(dict.fromkeys(lyr.group for lyr in project
                                     if lyr.kind == "raster" and lyr.group not in (GROUP_TI, GROUP_BASE)))
    shown: set[str] = set()
    for group in [GROUP_TI, GROUP_BASE] + risk_groups[:1]:
        rasters = [lyr for lyr in project if lyr.kind == "raster" and lyr.group == group]
        grey = [lyr for lyr in rasters if lyr.qml and 'type="singlebandgray"' in lyr.qml]
        if rasters:
            shown.add((grey or rasters)[0].table)
    out = [dataclasses.replace(lyr, joins=joins.get(lyr.table, ()),
                               visible=lyr.visible if lyr.kind == "vector" else lyr.table in shown) for lyr in project]
    return out, [GROUP_ROVER, *risk_groups, GROUP_TI, GROUP_BASE, GROUP_TABLES]


def write_project(con: sqlite3.Connection, project: Sequence[ProjectLayer], gpkg_name: str,
                   plan: Sequence[Planned]) -> None:
    layers, order = _arranged(project, plan)
    mapped = [lyr for lyr in layers if lyr.extent is not None and lyr.crs_wkt]
    rasters = [lyr for lyr in mapped if lyr.kind == "raster"] or mapped
    if not rasters:
        return
    crs_wkt = str(rasters[0].crs_wkt)
    same = [lyr.extent for lyr in mapped if lyr.crs_wkt == crs_wkt and lyr.extent is not None]
    extent = (min(e[0] for e in same), min(e[1] for e in same), max(e[2] for e in same), max(e[3] for e in same))
    title = f"gisslip: {Path(gpkg_name).stem}"
    qgs = project_xml(layers, gpkg_name, title=title, crs_wkt=crs_wkt, extent=extent, group_order=order)
    write_project_table(con, project_qgz(qgs, DEFAULT_PROJECT_NAME), DEFAULT_PROJECT_NAME)
    # the same layers on the scene's longitude/latitude canvas: QGIS 3.22 measures great circles there only
    lonlat = lonlat_wkt(crs_wkt)
    if lonlat != crs_wkt:
        box = transformer(crs_wkt, lonlat).transform_bounds(*extent, densify_pts=21)
        qgs = project_xml(layers, gpkg_name, title=f"{title} (longitude, latitude)", crs_wkt=lonlat, extent=box,
                          group_order=order)
        write_project_table(con, project_qgz(qgs, LONLAT_PROJECT_NAME), LONLAT_PROJECT_NAME)


def lonlat_wkt(crs_wkt: str) -> str:
    """The geographic (longitude, latitude) CRS of a Mars CRS, as WKT (itself when geographic)."""
    from pyproj import CRS

    crs = CRS.from_wkt(crs_wkt)
    if crs.is_geographic or crs.geodetic_crs is None:
        return crs_wkt
    return crs.geodetic_crs.to_wkt()

