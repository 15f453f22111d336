"""A QGIS project (.qgs XML) for an exported GeoPackage, written without QGIS.

QGIS reads a project stored inside a GeoPackage (its ``qgis_projects`` table, QGIS >= 3.8:
*Project > Open From > GeoPackage*, or ``geopackage:/path/run.gpkg?projectName=gisslip``):
the table holds the project as a ``.qgz`` archive (a zip of one ``.qgs``), hex-encoded
as text. QGIS before about 3.34 does not apply raster styles from ``layer_styles``, so the
project carries every layer's style itself (the same QML documents as ``layer_styles``),
in groups, with vector joins and labels.

Data sources are relative to the GeoPackage (``./run.gpkg|layername=drives``,
``GPKG:./run.gpkg:dtm``), so the file can be moved or copied to another folder (keeping
its name); QGIS resolves them against the folder of the GeoPackage that holds the project.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import io
import sqlite3
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Sequence

__all__ = ["ProjectLayer", "VectorJoin", "project_xml", "project_qgz", "write_project_table", "PROJECTS_TABLE",
           "DEFAULT_PROJECT_NAME", "LONLAT_PROJECT_NAME", "project_uri", "ellipsoid_acronym", "measure_ellipsoid"]

#: QGIS's table of projects stored in a GeoPackage.
PROJECTS_TABLE = "qgis_projects"
#: Name of the project gisslip stores.
DEFAULT_PROJECT_NAME = "gisslip"
#: Name of the second project: the same layers on a Mars longitude/latitude canvas, where QGIS 3.22
#: measures great-circle metres (see :func:`measure_ellipsoid`).
LONLAT_PROJECT_NAME = "gisslip_lonlat"
_PROJECTS_DDL = f"CREATE TABLE IF NOT EXISTS {PROJECTS_TABLE}(name TEXT PRIMARY KEY, metadata BLOB, content BLOB)"
#: QGIS version the project declares (the oldest LTR it is tested with).
QGIS_PROJECT_VERSION = "3.22.16-Białowieża"


@dataclasses.dataclass(frozen=True)
class VectorJoin:
    """A QGIS vector join: ``target_field`` of this layer matched to ``join_field`` of ``join_table``."""

    target_field: str
    join_table: str
    join_field: str
    prefix: str


@dataclasses.dataclass(frozen=True)
class ProjectLayer:
    """One GeoPackage table as a project layer.

    Attributes
    ----------
    table : str
        Table name in the GeoPackage.
    title : str
        Name shown in the layer tree.
    kind : str
        ``"vector"`` (features or attributes) or ``"raster"`` (a gridded coverage).
    group : str
        Layer-tree group.
    qml : str or None
        QML style document (its renderer and options go into the layer).
    crs_wkt : str or None
        The table's CRS (None for an attributes table).
    extent : (xmin, ymin, xmax, ymax) or None
    geometry : str or None
        ``"Point"``, ``"Line"``, ``"Polygon"`` or None (no geometry).
    visible : bool
    label_field : str or None
        Field to label features with.
    joins : tuple of VectorJoin
    """

    table: str
    title: str
    kind: str
    group: str
    qml: str | None = None
    crs_wkt: str | None = None
    extent: tuple[float, float, float, float] | None = None
    geometry: str | None = None
    visible: bool = True
    label_field: str | None = None
    joins: tuple[VectorJoin, ...] = ()

    @property
    def layer_id(self) -> str:
        return f"{self.table}_gisslip"


def project_uri(gpkg_path: str, name: str = DEFAULT_PROJECT_NAME) -> str:
    """The URI QGIS opens a GeoPackage-stored project with."""
    return f"geopackage:{gpkg_path}?projectName={name}"


def _source(gpkg_name: str, layer: ProjectLayer) -> str:
    if layer.kind == "raster":
        return f"GPKG:./{gpkg_name}:{layer.table}"
    return f"./{gpkg_name}|layername={layer.table}"


def _srs(parent: ET.Element, wkt: str, cache: dict[str, tuple]) -> None:
    """A ``spatialrefsys`` element QGIS reads from its WKT (no authority code needed)."""
    srs = ET.SubElement(parent, "spatialrefsys", nativeFormat="Wkt")
    if wkt not in cache:  # pyproj's conversions take ~0.1 s each; a project has a few CRSs
        cache[wkt] = _srs_fields(wkt)
    for tag, text in cache[wkt]:
        ET.SubElement(srs, tag).text = text


def ellipsoid_acronym(wkt: str) -> str:
    """The ellipsoid of a CRS as QGIS names one without an authority: ``PARAMETER:<a>:<b>`` in metres.

    >>> from gisslip.crs import GEOGRAPHIC
    >>> ellipsoid_acronym(GEOGRAPHIC.to_wkt())
    'PARAMETER:3396190:3396190'
    """
    from pyproj import CRS

    ell = CRS.from_wkt(wkt).ellipsoid
    if ell is None:
        return "NONE"
    return f"PARAMETER:{ell.semi_major_metre:.15g}:{ell.semi_minor_metre:.15g}"


def measure_ellipsoid(wkt: str) -> str:
    """The measuring ellipsoid of a project whose canvas is in ``wkt``: the CRS's own (``PARAMETER:a:b``)
    on a geographic canvas, ``NONE`` (planar metres of the map) on a projected one.

    QGIS 3.22 (and later, as of 3.40) measures with a ``PARAMETER:a:b`` ellipsoid without
    transforming the canvas coordinates to longitude and latitude (``QgsDistanceArea`` leaves its
    transform's destination unset for a custom ellipsoid): map metres read as degrees, NaN or
    thousands of kilometres per kilometre. The Mars spheres of PROJ's database (``IAU_2015:49900``,
    ``ESRI:107971``) give NaN (inverse flattening 0 read as flattening 1/0). So a projected canvas
    measures planar metres (a local equirectangular CRS is true to scale within 0.03 % over 10 km
    of its standard parallel), and the longitude/latitude project measures great circles.

    >>> from gisslip.crs import GEOGRAPHIC, DEFAULT_PROJECTED
    >>> measure_ellipsoid(GEOGRAPHIC.to_wkt()), measure_ellipsoid(DEFAULT_PROJECTED.to_wkt())
    ('PARAMETER:3396190:3396190', 'NONE')
    """
    from pyproj import CRS

    return ellipsoid_acronym(wkt) if CRS.from_wkt(wkt).is_geographic else "NONE"


def _srs_fields(wkt: str) -> tuple[tuple[str, str], ...]:
    import warnings

    from pyproj import CRS

    crs = CRS.from_wkt(wkt)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "you will lose information": QGIS reads the WKT first
        proj4 = crs.to_proj4() or ""
    # no authority code: a Mars CRS of a GeoPackage round trip rarely keeps one, and QGIS needs none
    # (srsid 0: QGIS reads the WKT; the fields are those QGIS 3.22 writes for such a CRS)
    return (("wkt", crs.to_wkt()), ("proj4", proj4), ("srsid", "0"), ("srid", "0"), ("authid", ""),
            ("description", crs.name), ("projectionacronym", "longlat" if crs.is_geographic else "eqc"),
            ("ellipsoidacronym", ellipsoid_acronym(wkt)), ("geographicflag", "true" if crs.is_geographic else "false"))


def _extent(parent: ET.Element, tag: str, extent: Sequence[float]) -> None:
    el = ET.SubElement(parent, tag)
    for k, v in zip(("xmin", "ymin", "xmax", "ymax"), extent, strict=True):
        ET.SubElement(el, k).text = repr(float(v))


def _style_children(qml: str | None) -> list[ET.Element]:
    if not qml:
        return []
    text = qml.split("\n", 1)[1] if qml.startswith("<!DOCTYPE") else qml
    return list(ET.fromstring(text))


_WKB = {"Point": "Point", "Line": "LineString", "Polygon": "Polygon"}


def _maplayer(parent: ET.Element, gpkg_name: str, layer: ProjectLayer, cache: dict[str, tuple]) -> None:
    attrs = {"type": layer.kind, "autoRefreshEnabled": "0", "refreshOnNotifyEnabled": "0",
             "hasScaleBasedVisibilityFlag": "0", "minScale": "100000000", "maxScale": "0",
             "styleCategories": "AllStyleCategories"}
    if layer.kind == "vector":
        attrs.update(geometry=layer.geometry or "No geometry", wkbType=_WKB.get(layer.geometry or "", "NoGeometry"),
                     labelsEnabled="1" if layer.label_field else "0", readOnly="0", simplifyDrawingHints="0",
                     simplifyLocal="1", simplifyAlgorithm="0", simplifyDrawingTol="1", simplifyMaxScale="1",
                     symbologyReferenceScale="-1")
    ml = ET.SubElement(parent, "maplayer", attrs)
    if layer.extent is not None:
        _extent(ml, "extent", layer.extent)
    ET.SubElement(ml, "id").text = layer.layer_id
    ET.SubElement(ml, "datasource").text = _source(gpkg_name, layer)
    ET.SubElement(ml, "layername").text = layer.title
    srs = ET.SubElement(ml, "srs")
    if layer.crs_wkt:
        _srs(srs, layer.crs_wkt, cache)
    ET.SubElement(ml, "provider", encoding="UTF-8").text = "ogr" if layer.kind == "vector" else "gdal"
    if layer.kind == "raster":
        nd = ET.SubElement(ml, "noData")
        ET.SubElement(nd, "noDataList", bandNo="1", useSrcNoData="1")
    if layer.joins:
        joins = ET.SubElement(ml, "vectorjoins")
        for j in layer.joins:
            ET.SubElement(joins, "join", joinLayerId=f"{j.join_table}_gisslip", targetFieldName=j.target_field,
                          joinFieldName=j.join_field, memoryCache="1", cascadedDelete="0", editable="0",
                          upsertOnEdit="0", dynamicForm="0", hasCustomPrefix="1", customPrefix=j.prefix)
    for child in _style_children(layer.qml):
        ml.append(child)
    if layer.label_field:
        _labeling(ml, layer.label_field)


def _labeling(ml: ET.Element, field: str) -> None:
    """White labels with a black buffer, placed around the point."""
    lab = ET.SubElement(ml, "labeling", type="simple")
    settings = ET.SubElement(lab, "settings", calloutType="simple")
    ts = ET.SubElement(settings, "text-style", fieldName=field, isExpression="0", fontSize="10",
                       fontSizeUnit="Point", textColor="255,255,255,255", textOpacity="1", fontWeight="75",
                       fontFamily="Sans Serif", namedStyle="Bold", previewBkgrdColor="0,0,0,255")
    ET.SubElement(ts, "text-buffer", bufferDraw="1", bufferSize="1", bufferSizeUnits="MM",
                  bufferColor="0,0,0,255", bufferOpacity="1", bufferJoinStyle="128", bufferNoFill="1")
    ET.SubElement(settings, "placement", placement="0", dist="1.5", distUnits="MM", priority="5",
                  quadOffset="4", offsetType="0")
    ET.SubElement(settings, "rendering", obstacle="1", drawLabels="1", scaleVisibility="0", limitNumLabels="0",
                  displayAll="1", upsidedownLabels="0", fontLimitPixelSize="0")


def _tree_layer(parent: ET.Element, gpkg_name: str, layer: ProjectLayer) -> None:
    el = ET.SubElement(parent, "layer-tree-layer", id=layer.layer_id, name=layer.title,
                       source=_source(gpkg_name, layer), providerKey="ogr" if layer.kind == "vector" else "gdal",
                       checked="Qt::Checked" if layer.visible else "Qt::Unchecked", expanded="0", legend_exp="")
    ET.SubElement(el, "customproperties")


def _groups(layers: Sequence[ProjectLayer]) -> dict[str, list[ProjectLayer]]:
    groups: dict[str, list[ProjectLayer]] = {}
    for layer in layers:
        groups.setdefault(layer.group, []).append(layer)
    return groups


def project_xml(layers: Sequence[ProjectLayer], gpkg_name: str, *, title: str, crs_wkt: str,
                extent: Sequence[float], group_order: Sequence[str] = ()) -> str:
    """The ``.qgs`` document: layers in groups (``group_order`` first, top of the tree), the map
    canvas on ``extent`` in ``crs_wkt`` (the project's CRS), paths relative to the GeoPackage
    ``gpkg_name``, measures in metres with :func:`measure_ellipsoid`."""
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S")
    root = ET.Element("qgis", version=QGIS_PROJECT_VERSION, projectname=title, saveUser="gisslip",
                      saveUserFull="gisslip", saveDateTime=stamp)
    ET.SubElement(root, "homePath", path="")
    ET.SubElement(root, "title").text = title
    ET.SubElement(root, "autotransaction", active="0")
    ET.SubElement(root, "evaluateDefaultValues", active="0")
    ET.SubElement(root, "trust", active="0")
    cache: dict[str, tuple] = {}
    _srs(ET.SubElement(root, "projectCrs"), crs_wkt, cache)
    tree = ET.SubElement(root, "layer-tree-group")
    ET.SubElement(tree, "customproperties")
    groups = _groups(layers)
    names = [g for g in group_order if g in groups] + [g for g in groups if g not in group_order]
    for name in names:
        members = groups[name]
        g = ET.SubElement(tree, "layer-tree-group", name=name, expanded="1",
                          checked="Qt::Checked" if any(m.visible for m in members) else "Qt::Unchecked")
        ET.SubElement(g, "customproperties")
        for layer in members:
            _tree_layer(g, gpkg_name, layer)
    ET.SubElement(tree, "custom-order", enabled="0")
    canvas = ET.SubElement(root, "mapcanvas", name="theMapCanvas", annotationsVisible="1")
    ET.SubElement(canvas, "units").text = "meters"
    _extent(canvas, "extent", extent)
    ET.SubElement(canvas, "rotation").text = "0"
    _srs(ET.SubElement(canvas, "destinationsrs"), crs_wkt, cache)
    ET.SubElement(canvas, "rendermaptile").text = "0"
    maplayers = ET.SubElement(root, "projectlayers")
    for layer in layers:
        _maplayer(maplayers, gpkg_name, layer, cache)
    order = ET.SubElement(root, "layerorder")
    for name in names:
        for layer in groups[name]:
            ET.SubElement(order, "layer", id=layer.layer_id)
    _properties(ET.SubElement(root, "properties"), crs_wkt)
    ET.indent(root)
    return "<!DOCTYPE qgis PUBLIC 'http://mrcc.com/qgis.dtd' 'SYSTEM'>\n" + ET.tostring(root, encoding="unicode") + "\n"


def _properties(props: ET.Element, crs_wkt: str) -> None:
    paths = ET.SubElement(props, "Paths")
    ET.SubElement(paths, "Absolute", type="bool").text = "false"
    # QGIS 3.22 reads <projectCrs> only when this is set; without it the project CRS is empty
    ET.SubElement(ET.SubElement(props, "SpatialRefSys"), "ProjectionsEnabled", type="int").text = "1"
    ET.SubElement(ET.SubElement(props, "Measure"), "Ellipsoid", type="QString").text = measure_ellipsoid(crs_wkt)
    units = ET.SubElement(props, "Measurement")
    ET.SubElement(units, "DistanceUnits", type="QString").text = "meters"
    ET.SubElement(units, "AreaUnits", type="QString").text = "m2"


def project_qgz(qgs: str, name: str = DEFAULT_PROJECT_NAME) -> bytes:
    """A ``.qgz`` archive (a zip holding ``<name>.qgs``) of a project document."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(f"{name}.qgs", qgs.encode("utf-8"))
    return buf.getvalue()


def write_project_table(con: sqlite3.Connection, qgz: bytes, name: str = DEFAULT_PROJECT_NAME) -> None:
    """Store a ``.qgz`` in ``qgis_projects`` as QGIS does (hex text, JSON metadata)."""
    con.execute(_PROJECTS_DDL)
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S")
    meta = f'{{"last_modified_time": "{stamp}", "last_modified_user": "gisslip" }}'
    con.execute(f"DELETE FROM {PROJECTS_TABLE} WHERE name = ?", (name,))
    con.execute(f"INSERT INTO {PROJECTS_TABLE} (name, metadata, content) VALUES (?, ?, ?)", (name, meta, qgz.hex()))
