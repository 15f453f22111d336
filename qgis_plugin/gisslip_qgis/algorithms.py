"""gisslip's steps as Processing algorithms: typed parameters, Mars CRSs checked, the CLI run.

Each algorithm builds a gisslip command line from its parameters (layers of the project give
their files), runs it (:func:`runner.run_gisslip`: progress, cancel, gisslip's one-line
error) and adds its outputs to the project: rasters with the QML ``gisslip qml`` writes
beside them (QGIS applies it on load), GeoPackage layers with their ``layer_styles``.
"""

import json
import os

from qgis.core import (
    QgsCoordinateReferenceSystem,
    QgsEllipsoidUtils,
    QgsProcessing,
    QgsProcessingAlgorithm,
    QgsProcessingContext,
    QgsProcessingException,
    QgsProcessingOutputFile,
    QgsProcessingOutputFolder,
    QgsProcessingOutputString,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterFile,
    QgsProcessingParameterFileDestination,
    QgsProcessingParameterFolderDestination,
    QgsProcessingParameterNumber,
    QgsProcessingParameterPoint,
    QgsProcessingParameterRasterDestination,
    QgsProcessingParameterRasterLayer,
    QgsProcessingParameterString,
    QgsProcessingParameterVectorLayer,
    QgsRasterLayer,
    QgsVectorLayer,
)

from .runner import run_gisslip

#: Semi-major axes a Mars CRS may have (the sphere and the IAU ellipsoids), metres.
MARS_AXIS_M = (3_370_000.0, 3_400_000.0)
GROUP, GROUP_ID = "Mars rover slip", "slip"


def is_mars(crs):
    """Whether a QGIS CRS is on Mars (its body, or an ellipsoid of Mars' size)."""
    if not crs.isValid():
        return False
    body = crs.celestialBodyName() if hasattr(crs, "celestialBodyName") else ""
    if body:
        return body == "Mars"
    params = QgsEllipsoidUtils.ellipsoidParameters(crs.ellipsoidAcronym())
    return params.valid and MARS_AXIS_M[0] <= params.semiMajor <= MARS_AXIS_M[1]


def layer_file(layer, name):
    """The file of a project layer (a GeoPackage layer's file), its CRS checked as Mars."""
    if layer is None:
        return None
    if not is_mars(layer.crs()):
        raise QgsProcessingException(f"{name}: layer {layer.name()!r} is not in a Mars CRS "
                                     f"({layer.crs().authid() or layer.crs().description() or 'no CRS'})")
    return layer.source().split("|")[0]


def _load(context, path, name, kind="raster", layer_name=None):
    """Add an output to the project when the algorithm completes (styled: QML or layer_styles)."""
    uri = f"{path}|layername={layer_name}" if layer_name else path
    layer = QgsRasterLayer(uri, name) if kind == "raster" else QgsVectorLayer(uri, name, "ogr")
    if not layer.isValid():
        return
    context.temporaryLayerStore().addMapLayer(layer)
    context.addLayerToLoadOnCompletion(layer.id(), QgsProcessingContext.LayerDetails(name, context.project(), name))


class GisslipAlgorithm(QgsProcessingAlgorithm):
    """Common parts: names, group, help, the CLI run."""

    NAME, TITLE, HELP = "", "", ""

    def name(self):
        return self.NAME

    def displayName(self):  # noqa: N802
        return self.TITLE

    def group(self):
        return GROUP

    def groupId(self):  # noqa: N802
        return GROUP_ID

    def shortHelpString(self):  # noqa: N802
        return self.HELP

    def createInstance(self):  # noqa: N802
        return type(self)()

    def raster(self, parameters, name, context, required=True):
        layer = self.parameterAsRasterLayer(parameters, name, context)
        if layer is None and required:
            raise QgsProcessingException(f"{name}: a raster layer is required")
        return layer_file(layer, name)

    def vector(self, parameters, name, context):
        return layer_file(self.parameterAsVectorLayer(parameters, name, context), name)

    def file(self, parameters, name, context):
        return self.parameterAsFile(parameters, name, context) or None


def _opt(args, flag, value):
    if value not in (None, ""):
        args += [flag, value]


def _model_params(alg, ti_required=False):
    alg.addParameter(QgsProcessingParameterFile("MODEL", "Slip model (JSON, MixtureOfExperts.save)", extension="json"))
    alg.addParameter(QgsProcessingParameterRasterLayer("DTM", "DTM (projected Mars CRS, metres)"))
    alg.addParameter(QgsProcessingParameterRasterLayer("TI", "Thermal inertia raster", optional=not ti_required))
    alg.addParameter(QgsProcessingParameterRasterLayer("CLASSES", "Terrain classes (1 = sand)", optional=True))
    alg.addParameter(QgsProcessingParameterNumber("LIMIT", "Slip limit of P(exceed), %",
                                                  QgsProcessingParameterNumber.Double, 30.0, minValue=0.01,
                                                  maxValue=100.0))


def _model_args(alg, parameters, context):
    args = ["--model", alg.file(parameters, "MODEL", context), "--dtm", alg.raster(parameters, "DTM", context)]
    _opt(args, "--ti", alg.raster(parameters, "TI", context, required=False))
    _opt(args, "--classes", alg.raster(parameters, "CLASSES", context, required=False))
    return args + ["--limit", repr(alg.parameterAsDouble(parameters, "LIMIT", context))]


class InitScene(GisslipAlgorithm):
    NAME, TITLE = "init", "Scene from files (init)"
    HELP = ("Write a scene.toml for your own files (each opened and checked), ready for the chain (run). "
            "The traverse is a file: an MMGIS GeoJSON has Mars longitude/latitude without a CRS member, "
            "which QGIS would read as WGS 84.")
    FILES = (("DTM", "--dtm", "raster", False), ("ORTHO", "--ortho", "raster", True), ("TI", "--ti", "raster", True),
             ("CLASSES", "--classes", "raster", True), ("TRAVERSE", "--traverse", "file", True),
             ("POSES", "--poses", "file", True), ("DRIVES", "--drives", "vector", True),
             ("FOOTPRINTS", "--footprints", "file", True), ("GTS", "--gts", "file", True))

    def initAlgorithm(self, config=None):  # noqa: N802
        for key, flag, kind, optional in self.FILES:
            label = flag[2:].capitalize()
            if kind == "raster":
                self.addParameter(QgsProcessingParameterRasterLayer(key, label, optional=optional))
            elif kind == "vector":
                self.addParameter(QgsProcessingParameterVectorLayer(key, label, optional=optional))
            else:
                self.addParameter(QgsProcessingParameterFile(key, label, optional=optional))
        self.addParameter(QgsProcessingParameterString("NAME", "Scene name", optional=True))
        self.addParameter(QgsProcessingParameterFolderDestination("SCENE_DIR", "Scene folder"))
        self.addOutput(QgsProcessingOutputFile("SCENE", "scene.toml"))

    def processAlgorithm(self, parameters, context, feedback):  # noqa: N802
        out = self.parameterAsString(parameters, "SCENE_DIR", context)
        args = ["init", out, "--force"]
        for key, flag, kind, _ in self.FILES:
            value = (self.raster(parameters, key, context, required=False) if kind == "raster" else
                     self.vector(parameters, key, context) if kind == "vector" else self.file(parameters, key, context))
            _opt(args, flag, value)
        _opt(args, "--name", self.parameterAsString(parameters, "NAME", context))
        run_gisslip(args, feedback)
        return {"SCENE_DIR": out, "SCENE": os.path.join(out, "scene.toml")}


class RunChain(GisslipAlgorithm):
    NAME, TITLE = "run", "Whole chain (run)"
    HELP = ("Footprints, TI fits, matching, slip models, risk maps and export of a scene into a run folder "
            "(steps reused when unchanged). Adds the worst-heading risk map and the drives to the project.")
    STEPS = ""

    def initAlgorithm(self, config=None):  # noqa: N802
        self.addParameter(QgsProcessingParameterFile("SCENE", "Scene (scene.toml, or its folder)",
                                                     behavior=QgsProcessingParameterFile.File, extension="toml"))
        self.addParameter(QgsProcessingParameterFolderDestination("OUT", "Run folder"))
        self.addOutput(QgsProcessingOutputFile("GEOPACKAGE", "GeoPackage of the run"))
        self.addOutput(QgsProcessingOutputFile("RISKMAP", "Risk map (worst heading)"))

    def steps(self):
        return ["--only", *self.STEPS.split()] if self.STEPS else []

    def processAlgorithm(self, parameters, context, feedback):  # noqa: N802
        scene = os.path.dirname(self.parameterAsFile(parameters, "SCENE", context))
        out = self.parameterAsString(parameters, "OUT", context)
        only = self.steps()
        run_gisslip(["run", scene, "-o", out, *only], feedback, steps=len(only) - 1 if only else 8)
        results = {"OUT": out}
        risk, gpkg = os.path.join(out, "riskmap_worst.tif"), os.path.join(out, "gisslip_run.gpkg")
        if os.path.exists(risk):
            run_gisslip(["qml", risk], feedback)
            _load(context, risk, "slip_risk_worst")
            results["RISKMAP"] = risk
        if os.path.exists(gpkg):
            _load(context, gpkg, "drives", "vector", "drives")
            results["GEOPACKAGE"] = gpkg
        fits = os.path.join(out, "footprints_ti.gpkg")
        if self.STEPS and os.path.exists(fits):
            _load(context, fits, "gts_footprints", "vector")
        return results


class TIFits(RunChain):
    NAME, TITLE = "ti_fits", "GTS footprints and TI fits"
    HELP = "The chain's first two steps: GTS footprints of the scene's poses and a TI + albedo fit per footprint."
    STEPS = "footprints ti_fits"


class Footprints(GisslipAlgorithm):
    NAME, TITLE = "footprints", "GTS footprints"
    HELP = "GTS footprint polygons for rover poses (an MSL waypoint CSV or a point layer), optionally cast onto a DTM."

    def initAlgorithm(self, config=None):  # noqa: N802
        self.addParameter(QgsProcessingParameterFile("POSES", "Poses (MSL waypoint CSV or GeoPackage)"))
        self.addParameter(QgsProcessingParameterRasterLayer("DTM", "DTM to cast rays onto", optional=True))
        self.addParameter(QgsProcessingParameterFileDestination("OUTPUT", "Footprints", "GeoPackage (*.gpkg)"))

    def processAlgorithm(self, parameters, context, feedback):  # noqa: N802
        out = self.parameterAsFileOutput(parameters, "OUTPUT", context)
        args = ["footprints", self.file(parameters, "POSES", context), "-o", out]
        _opt(args, "--dtm", self.raster(parameters, "DTM", context, required=False))
        run_gisslip(args, feedback)
        _load(context, out, "gts_footprints", "vector")
        return {"OUTPUT": out}


class RiskMap(GisslipAlgorithm):
    NAME, TITLE = "riskmap", "Slip-risk map"
    HELP = ("Expected slip, its std, P(slip > limit), the expert and flags on every DTM cell, for a heading "
            "or the worst.")

    def initAlgorithm(self, config=None):  # noqa: N802
        _model_params(self)
        self.addParameter(QgsProcessingParameterString("HEADING", "Heading, degrees from north, or worst",
                                                       defaultValue="worst"))
        self.addParameter(QgsProcessingParameterRasterDestination("OUTPUT", "Risk map"))

    def processAlgorithm(self, parameters, context, feedback):  # noqa: N802
        out = self.parameterAsOutputLayer(parameters, "OUTPUT", context)
        heading = self.parameterAsString(parameters, "HEADING", context).strip() or "worst"
        run_gisslip(["riskmap", *_model_args(self, parameters, context), "--heading", heading, "-o", out], feedback)
        run_gisslip(["qml", out], feedback)
        return {"OUTPUT": out}


class RouteRisk(GisslipAlgorithm):
    NAME, TITLE = "route_risk", "Route risk"
    HELP = "Slip risk along a planned path (a line layer in any Mars CRS)."

    def initAlgorithm(self, config=None):  # noqa: N802
        _model_params(self)
        self.addParameter(QgsProcessingParameterVectorLayer("PATH", "Planned path", [QgsProcessing.TypeVectorLine]))
        self.addParameter(QgsProcessingParameterFileDestination("OUTPUT", "Route risk", "GeoPackage (*.gpkg)"))

    def processAlgorithm(self, parameters, context, feedback):  # noqa: N802
        out = self.parameterAsFileOutput(parameters, "OUTPUT", context)
        args = ["route", *_model_args(self, parameters, context), "--path", self.vector(parameters, "PATH", context),
                "-o", out]
        run_gisslip(args, feedback)
        _load(context, out, "route_segments", "vector", "route_segments")
        return {"OUTPUT": out}


class LeastRiskPath(GisslipAlgorithm):
    NAME, TITLE = "least_risk_path", "Least-risk path"
    HELP = "The least-risk path between two points on the DTM grid, with its risk per segment."

    def initAlgorithm(self, config=None):  # noqa: N802
        _model_params(self)
        self.addParameter(QgsProcessingParameterPoint("START", "Start"))
        self.addParameter(QgsProcessingParameterPoint("GOAL", "Goal"))
        self.addParameter(QgsProcessingParameterFileDestination("OUTPUT", "Least-risk path",
                                                                "GeoPackage (*.gpkg)"))

    def processAlgorithm(self, parameters, context, feedback):  # noqa: N802
        out = self.parameterAsFileOutput(parameters, "OUTPUT", context)
        dtm = self.parameterAsRasterLayer(parameters, "DTM", context)
        crs = dtm.crs() if dtm is not None else QgsCoordinateReferenceSystem()
        start = self.parameterAsPoint(parameters, "START", context, crs)
        goal = self.parameterAsPoint(parameters, "GOAL", context, crs)
        args = ["route", *_model_args(self, parameters, context), f"--start={start.x()!r},{start.y()!r}",
                f"--goal={goal.x()!r},{goal.y()!r}", "-o", out]
        run_gisslip(args, feedback)
        _load(context, out, "route_path", "vector", "route_path")
        return {"OUTPUT": out}


class PointQuery(GisslipAlgorithm):
    NAME, TITLE = "query", "Point query"
    HELP = "What is at a point of a scene or run: DTM, slope, TI, class, and the predicted slip (JSON)."

    def initAlgorithm(self, config=None):  # noqa: N802
        self.addParameter(QgsProcessingParameterFile("SCENE", "Scene or run folder",
                                                     behavior=QgsProcessingParameterFile.Folder))
        self.addParameter(QgsProcessingParameterPoint("POINT", "Point"))
        self.addParameter(QgsProcessingParameterString("HEADING", "Heading, degrees from north, or worst",
                                                       defaultValue="worst"))
        self.addParameter(QgsProcessingParameterNumber("LIMIT", "Slip limit, %", QgsProcessingParameterNumber.Double,
                                                       30.0, minValue=0.01, maxValue=100.0))
        self.addOutput(QgsProcessingOutputString("JSON", "What is at the point (JSON)"))

    def processAlgorithm(self, parameters, context, feedback):  # noqa: N802
        crs = self.parameterAsPointCrs(parameters, "POINT", context)
        if not is_mars(crs):
            raise QgsProcessingException(f"POINT: not in a Mars CRS ({crs.authid() or crs.description() or 'no CRS'})")
        p = self.parameterAsPoint(parameters, "POINT", context)
        args = ["query", self.file(parameters, "SCENE", context), f"--at={p.x()!r},{p.y()!r}", "--crs", crs.toWkt(),
                "--heading", self.parameterAsString(parameters, "HEADING", context) or "worst",
                "--limit", repr(self.parameterAsDouble(parameters, "LIMIT", context)), "--json"]
        text = run_gisslip(args, feedback)
        json.loads(text)  # gisslip's JSON, whole
        return {"JSON": text}


class Export(GisslipAlgorithm):
    NAME, TITLE = "export", "Export a run (GeoPackage, STAC)"
    HELP = "A run folder as one GeoPackage (styled, with its QGIS project), and its STAC catalog."

    def initAlgorithm(self, config=None):  # noqa: N802
        self.addParameter(QgsProcessingParameterFile("RUN", "Run folder", behavior=QgsProcessingParameterFile.Folder))
        self.addParameter(QgsProcessingParameterBoolean("STAC", "Also write the STAC catalog", True))
        self.addParameter(QgsProcessingParameterBoolean("OVERVIEWS", "Raster overviews", True))
        self.addParameter(QgsProcessingParameterFileDestination("OUTPUT", "GeoPackage", "GeoPackage (*.gpkg)"))
        self.addOutput(QgsProcessingOutputFolder("STAC_CATALOG", "STAC catalog"))

    def processAlgorithm(self, parameters, context, feedback):  # noqa: N802
        run = self.file(parameters, "RUN", context)
        out = self.parameterAsFileOutput(parameters, "OUTPUT", context)
        args = ["export", run, "-o", out]
        if self.parameterAsBoolean(parameters, "STAC", context):
            args.append("--stac")
        if not self.parameterAsBoolean(parameters, "OVERVIEWS", context):
            args.append("--no-overviews")
        run_gisslip(args, feedback)
        _load(context, out, "drives", "vector", "drives")
        return {"OUTPUT": out, "STAC_CATALOG": os.path.join(run, "stac")}


ALGORITHMS = (InitScene, RunChain, Footprints, TIFits, RiskMap, RouteRisk, LeastRiskPath, PointQuery, Export)
