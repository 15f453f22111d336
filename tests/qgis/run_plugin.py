"""Load the gisslip QGIS plugin in real QGIS and run its algorithms through processing.run, as JSON.

Run with the system python3 (Debian's python3-qgis), QT_QPA_PLATFORM=offscreen:
``python3 run_plugin.py PLUGIN_DIR CASES.json``: CASES maps a name to {"alg": ..., "params": {...}}
(``"cancel_after_s"`` cancels it that many seconds in; ``"layers"``: output key -> the GeoPackage
layer to load). Prints one JSON document: the provider's
algorithms, and per case its results or error, and each output layer loaded (valid, CRS, renderer).
Every layer is dropped before exitQgis().
"""

from __future__ import annotations

import json
import sys
import threading
import time


def _layers(context, project):
    out = {}
    for layer_id, details in context.layersToLoadOnCompletion().items():
        layer = context.temporaryLayerStore().mapLayer(layer_id) or project.mapLayer(layer_id)
        if layer is None:
            continue
        r = layer.renderer()
        out[details.name] = {"valid": layer.isValid(), "crs_proj": layer.crs().toProj(),
                             "renderer": r.type() if r is not None else None, "source": layer.source()}
    return out


def _files(results, layers):
    """Each output file as QGIS loads it: valid, CRS, renderer (a raster's QML, a GeoPackage's styles)."""
    from qgis.core import QgsRasterLayer, QgsVectorLayer

    out = {}
    for key, path in results.items():
        if path.endswith(".tif"):
            layer = QgsRasterLayer(path, key)
        elif path.endswith(".gpkg"):
            sub = layers.get(key)
            layer = QgsVectorLayer(f"{path}|layername={sub}" if sub else path, key, "ogr")
        else:
            continue
        r = layer.renderer()
        out[key] = {"valid": layer.isValid(), "crs_proj": layer.crs().toProj(), "crs_wkt": layer.crs().toWkt(),
                    "renderer": r.type() if r else None}
        del layer
    return out


def main() -> int:
    plugin_dir, cases = sys.argv[1], json.loads(open(sys.argv[2]).read())
    sys.path.insert(0, plugin_dir)
    from qgis.core import QgsApplication, QgsProcessingContext, QgsProcessingFeedback, QgsProject

    app = QgsApplication([], False)
    app.initQgis()
    sys.path.insert(0, "/usr/share/qgis/python/plugins")
    import processing
    from processing.core.Processing import Processing

    Processing.initialize()
    import gisslip_qgis

    plugin = gisslip_qgis.classFactory(None)
    plugin.initProcessing()
    registry = QgsApplication.processingRegistry()
    report = {"algorithms": sorted(a.id() for a in registry.providerById("gisslip").algorithms()), "cases": {}}
    project = QgsProject.instance()
    for name, case in cases.items():
        context = QgsProcessingContext()
        context.setProject(project)
        feedback = QgsProcessingFeedback()
        progress = []
        feedback.progressChanged.connect(progress.append)
        if case.get("cancel_after_s"):
            threading.Timer(case["cancel_after_s"], feedback.cancel).start()
        started = time.monotonic()
        rep = {}
        try:
            rep["results"] = {k: v for k, v in processing.run(case["alg"], case["params"], context=context,
                                                               feedback=feedback).items() if isinstance(v, str)}
        except Exception as exc:  # noqa: BLE001 - the error is what the case checks
            rep["error"] = str(exc)
        rep["files"] = _files(rep.get("results", {}), case.get("layers", {}))
        rep["pid"] = getattr(feedback, "gisslip_pid", None)
        rep.update(seconds=time.monotonic() - started, progress_max=max(progress, default=0.0),
                   progress_steps=len(set(progress)), layers=_layers(context, project))
        report["cases"][name] = rep
        del context
    plugin.unload()
    project.clear()
    print(json.dumps(report))
    sys.stdout.flush()
    app.exitQgis()
    return 0


if __name__ == "__main__":
    sys.exit(main())
