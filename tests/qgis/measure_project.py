"""Open each project a gisslip GeoPackage holds in real QGIS and measure its traverse as the
measure tool does, as JSON.

Run with the system python3 (Debian's python3-qgis), QT_QPA_PLATFORM=offscreen:
``python3 measure_project.py RUN.gpkg PROJECT_NAME...``. For each project: its CRS (valid, PROJ,
equal to the traverse layer's), its measuring ellipsoid, a user's layer in Mars longitude/latitude
(IAU_2015:49900) reprojected onto its canvas, and each traverse segment's length as the measure
tool computes it (``QgsDistanceArea`` on the canvas CRS with the project's ellipsoid and transform
context, the geometry drawn on the canvas). Every layer is dropped before exitQgis().
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def _measure(project, layer, ellipsoid):
    from qgis.core import QgsCoordinateTransform, QgsDistanceArea

    da = QgsDistanceArea()
    da.setSourceCrs(project.crs(), project.transformContext())
    da.setEllipsoid(ellipsoid)
    to_canvas = QgsCoordinateTransform(layer.crs(), project.crs(), project.transformContext())
    out = {}
    for f in layer.getFeatures():
        g = f.geometry()
        g.transform(to_canvas)
        out[str(f["segment_index"])] = da.measureLength(g)
    return out


def _report(project, uri):
    from qgis.core import QgsCoordinateReferenceSystem, QgsCoordinateTransform, QgsPointXY

    rep = {"read": project.read(uri)}
    crs = project.crs()
    rep.update(crs_valid=crs.isValid(), crs_proj=crs.toProj(), crs_geographic=crs.isGeographic(),
               ellipsoid=project.ellipsoid(), distance_units=int(project.distanceUnits()))
    traverse = project.mapLayersByName("traverse")[0]
    rep["traverse_crs_proj"] = traverse.crs().toProj()
    rep["same_crs_as_traverse"] = crs == traverse.crs()
    user = QgsCoordinateReferenceSystem("IAU_2015:49900")
    t = QgsCoordinateTransform(user, crs, project.transformContext())
    p = t.transform(QgsPointXY(137.4, -4.7))
    rep["user_layer"] = {"valid": t.isValid(), "x": p.x(), "y": p.y()}
    rep["lengths"] = _measure(project, traverse, project.ellipsoid())
    rep["lengths_parameter"] = _measure(project, traverse, "PARAMETER:3396190:3396190")
    rep["stored_length_m"] = {str(f["segment_index"]): f["length_m"] for f in traverse.getFeatures()}
    del traverse
    project.clear()
    return rep


def main() -> int:
    gpkg = Path(sys.argv[1]).resolve()
    from qgis.core import Qgis, QgsApplication, QgsProject

    app = QgsApplication([], False)
    app.initQgis()
    report = {"qgis": Qgis.QGIS_VERSION, "projects": {}}
    project = QgsProject.instance()
    for name in sys.argv[2:]:
        report["projects"][name] = _report(project, f"geopackage:{gpkg}?projectName={name}")
    project.clear()
    print(json.dumps(report))
    sys.stdout.flush()
    app.exitQgis()
    return 0


if __name__ == "__main__":
    sys.exit(main())
