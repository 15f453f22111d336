"""Open a gisslip GeoPackage's embedded project in real QGIS and report on it, as JSON.

Run with the system python3 (Debian's python3-qgis), QT_QPA_PLATFORM=offscreen:
``python3 open_project.py RUN.gpkg OUT_DIR``. Prints one JSON document: QGIS and GDAL
versions, each layer (valid, CRS, renderer, feature count, legend), the drives-to-footprints
join, QGIS/GDAL messages, and the pixel statistics of rendered maps (PNG files in OUT_DIR).
Every layer is dropped before exitQgis(): QGIS 3.22 can crash at teardown otherwise.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def _layer_report(layer, QgsMapLayerType):
    rep = {"name": layer.name(), "valid": layer.isValid(), "source": layer.source(),
           "crs_wkt": layer.crs().toWkt(), "crs_proj": layer.crs().toProj(),
           "ellipsoid": layer.crs().ellipsoidAcronym(), "crs_valid": layer.crs().isValid()}
    if layer.type() == QgsMapLayerType.VectorLayer:
        r = layer.renderer()
        rep.update(kind="vector", renderer=r.type() if r else None, features=layer.featureCount(),
                   fields=[f.name() for f in layer.fields()], labels=layer.labelsEnabled())
        if r is not None and r.type() == "graduatedSymbol":
            rep["ranges"] = [[rg.lowerValue(), rg.upperValue(), rg.label()] for rg in r.ranges()]
    else:
        r = layer.renderer()
        rep.update(kind="raster", renderer=r.type() if r else None,
                   legend=[[label, color.name()] for label, color in (r.legendSymbologyItems() if r else [])])
    return rep


def _render(layers, extent, crs, path: Path, size=400):
    from qgis.core import QgsMapRendererSequentialJob, QgsMapSettings
    from qgis.PyQt.QtCore import QSize
    from qgis.PyQt.QtGui import QColor

    settings = QgsMapSettings()
    settings.setLayers(layers)
    settings.setDestinationCrs(crs)
    settings.setExtent(extent)
    settings.setOutputSize(QSize(size, size))
    settings.setBackgroundColor(QColor(0, 0, 0, 0))
    job = QgsMapRendererSequentialJob(settings)
    job.start()
    job.waitForFinished()
    image = job.renderedImage()
    image.save(str(path), "PNG")
    return path


def main() -> int:
    gpkg, out_dir = Path(sys.argv[1]).resolve(), Path(sys.argv[2])
    out_dir.mkdir(parents=True, exist_ok=True)
    from osgeo import gdal
    from qgis.core import Qgis, QgsApplication, QgsMapLayerType, QgsProject

    messages = []
    app = QgsApplication([], False)
    app.initQgis()
    QgsApplication.messageLog().messageReceived.connect(
        lambda msg, tag, level: messages.append({"tag": tag, "level": int(level), "message": msg}))
    report = {"qgis": Qgis.QGIS_VERSION, "gdal": gdal.__version__}
    project = QgsProject.instance()
    uri = f"geopackage:{gpkg}?projectName=gisslip"
    report["read"] = project.read(uri)
    layers = list(project.mapLayers().values())
    report["layers"] = {lyr.name(): _layer_report(lyr, QgsMapLayerType) for lyr in layers}
    root = project.layerTreeRoot()
    report["groups"] = {g.name(): [c.name() for c in g.children()] for g in root.children()}
    report["visible"] = [lyr.name() for lyr in root.checkedLayers()]
    drives = project.mapLayersByName("drives")
    if drives:
        d = drives[0]
        names = [f.name() for f in d.fields()]
        joined = [n for n in names if n.startswith("gts_footprints_")]
        n_keyed = n_joined = 0
        for f in d.getFeatures():
            if f["gts_footprint_id"] is not None and str(f["gts_footprint_id"]) not in ("", "NULL"):
                n_keyed += 1
                if joined and f[joined[0]] is not None and str(f[joined[0]]) != "NULL":
                    n_joined += 1
        report["join"] = {"fields": joined, "keyed": n_keyed, "joined": n_joined}
    crs = project.crs()
    report["project_crs"] = crs.toWkt()
    images = {}
    for name in sys.argv[3:]:
        for lyr in project.mapLayersByName(name):
            images[name] = str(_render([lyr], lyr.extent(), lyr.crs(), out_dir / f"{name}.png"))
    report["images"] = images
    report["messages"] = messages
    del layers, drives, root
    d = lyr = None
    project.clear()
    print(json.dumps(report))
    sys.stdout.flush()
    app.exitQgis()
    return 0


if __name__ == "__main__":
    sys.exit(main())
