"""Screenshots of gisslip in QGIS 3.22 for docs/qgis.md, rendered offscreen.

Run with the system python3 (Debian's python3-qgis) after ``make demo``::

    QT_QPA_PLATFORM=offscreen /usr/bin/python3 docs/qgis_screenshots.py out/gisslip_run.gpkg docs/img

It opens the GeoPackage's embedded project (``gisslip``) as QGIS does and renders its map
canvas (the project's CRS, extent and visible layers) to ``qgis_project.jpg``, then the
risk map's expected slip over the ortho to ``qgis_riskmap.jpg``. Every layer is dropped
before exitQgis().
"""

from __future__ import annotations

import sys
from pathlib import Path


def _render(layers, extent, crs, path: Path, width=640):
    from qgis.core import QgsMapRendererSequentialJob, QgsMapSettings
    from qgis.PyQt.QtCore import QSize
    from qgis.PyQt.QtGui import QColor

    settings = QgsMapSettings()
    settings.setLayers(layers)
    settings.setDestinationCrs(crs)
    height = int(width * extent.height() / extent.width())
    settings.setOutputSize(QSize(width, height))
    settings.setExtent(extent)
    settings.setBackgroundColor(QColor(255, 255, 255))
    job = QgsMapRendererSequentialJob(settings)
    job.start()
    job.waitForFinished()
    job.renderedImage().save(str(path), "JPG", 85)
    return path


def main() -> int:
    gpkg, out = Path(sys.argv[1]).resolve(), Path(sys.argv[2])
    out.mkdir(parents=True, exist_ok=True)
    from qgis.core import QgsApplication, QgsProject

    app = QgsApplication([], False)
    app.initQgis()
    project = QgsProject.instance()
    if not project.read(f"geopackage:{gpkg}?projectName=gisslip"):
        print(f"{gpkg}: no gisslip project", file=sys.stderr)
        return 1
    crs = project.crs()
    visible = project.layerTreeRoot().checkedLayers()
    extent = next(lyr for lyr in visible if lyr.name().endswith("slip_mean")).extent()
    _render(visible, extent, crs, out / "qgis_project.jpg")
    by_name = {lyr.name(): lyr for lyr in project.mapLayers().values()}
    risk = [by_name[n] for n in ("drives", "slip_risk_worst_slip_mean", "ortho") if n in by_name]
    _render(risk, extent, crs, out / "qgis_riskmap.jpg")
    print(f"{out / 'qgis_project.jpg'}\n{out / 'qgis_riskmap.jpg'}")
    del visible, risk, by_name
    project.clear()
    app.exitQgis()
    return 0


if __name__ == "__main__":
    sys.exit(main())
