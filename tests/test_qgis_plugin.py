"""The QGIS plugin (``qgis_plugin/gisslip_qgis``) in Debian's QGIS 3.22, headless: it loads, every
algorithm runs through ``processing.run`` on the sample, the chain through ``qgis_process run
gisslip:run``, outputs are valid layers on Mars and styled, a cancel stops the child and leaves
no temporaries, a failure is gisslip's one-line message. ``make qgis-plugin`` builds the zip."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import geopandas as gpd
import pytest
import shapely
from conftest import REPO
from test_export_clients import SYSTEM_PYTHON, _need, _system_python_has

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("demo")]

PLUGIN = REPO / "qgis_plugin"
SCRIPT = REPO / "tests" / "qgis" / "run_plugin.py"
SAMPLE = REPO / "sample_data"
GISSLIP = Path(sys.executable).with_name("gisslip")
ALGORITHMS = ["gisslip:export", "gisslip:footprints", "gisslip:init", "gisslip:least_risk_path", "gisslip:query",
              "gisslip:riskmap", "gisslip:route_risk", "gisslip:run", "gisslip:ti_fits"]


def _env(tmp: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    runtime = tmp / "xdg"
    runtime.mkdir(mode=0o700, exist_ok=True)
    # GDAL_PAM_ENABLED=NO: QGIS writes no .aux.xml statistics beside the repository's sample rasters
    env.update(QT_QPA_PLATFORM="offscreen", XDG_RUNTIME_DIR=str(runtime), GISSLIP_EXECUTABLE=str(GISSLIP),
               GISSLIP_CACHE=str(tmp / "cache"), GDAL_PAM_ENABLED="NO")
    return env


def _cases(run: Path, tmp: Path) -> dict:
    model = str(run / "models" / "two_expert_themis_resampling.json")
    maps = {"DTM": str(SAMPLE / "dtm.tif"), "TI": str(SAMPLE / "themis_ti.tif"),
            "CLASSES": str(SAMPLE / "terrain_classes.tif"), "MODEL": model, "LIMIT": 30}
    drives = gpd.read_file(SAMPLE / "drives.gpkg")
    a, b = drives.geometry.iloc[0].centroid, drives.geometry.iloc[1].centroid
    path = tmp / "path.gpkg"
    gpd.GeoDataFrame(geometry=[shapely.LineString([a, b])], crs=drives.crs).to_file(path, layer="path")
    earth = tmp / "earth.geojson"
    gpd.GeoDataFrame(geometry=[shapely.LineString([(0, 0), (0.01, 0.01)])], crs="EPSG:4326").to_file(earth)
    ends = shapely.get_coordinates(drives.geometry.iloc[0])  # a drive on sand: a passable start and goal
    lonlat = gpd.GeoSeries(shapely.points(ends[[0, -1]]), crs=drives.crs).to_crs("IAU_2015:49900")
    start, goal = (f"{p.x!r},{p.y!r} [IAU_2015:49900]" for p in lonlat)
    for name in ("ti_fits", "export"):
        shutil.copytree(run, tmp / f"run_{name}", ignore=shutil.ignore_patterns("stac", "gisslip_run.gpkg"),
                        copy_function=os.link)
    return {
        "init": {"alg": "gisslip:init", "params": {"DTM": maps["DTM"], "TI": maps["TI"], "CLASSES": maps["CLASSES"],
                                                   "TRAVERSE": str(SAMPLE / "traverse.geojson"), "NAME": "from QGIS",
                                                   "SCENE_DIR": str(tmp / "scene")}},
        "footprints": {"alg": "gisslip:footprints", "params": {"POSES": str(SAMPLE / "poses.csv"),
                                                               "OUTPUT": str(tmp / "footprints.gpkg")}},
        "ti_fits": {"alg": "gisslip:ti_fits", "params": {"SCENE": str(SAMPLE / "scene.toml"),
                                                         "OUT": str(tmp / "run_ti_fits")}},
        "riskmap": {"alg": "gisslip:riskmap", "params": {**maps, "HEADING": "worst", "OUTPUT": str(tmp / "risk.tif")}},
        "route_risk": {"alg": "gisslip:route_risk", "params": {**maps, "PATH": f"{path}|layername=path",
                                                               "OUTPUT": str(tmp / "route.gpkg")},
                       "layers": {"OUTPUT": "route_segments"}},
        "least_risk_path": {"alg": "gisslip:least_risk_path", "params": {**maps, "START": start, "GOAL": goal,
                                                                         "OUTPUT": str(tmp / "best.gpkg")},
                            "layers": {"OUTPUT": "route_path"}},
        "query": {"alg": "gisslip:query", "params": {"SCENE": str(run), "POINT": start, "HEADING": "worst",
                                                     "LIMIT": 30}},
        "export": {"alg": "gisslip:export", "params": {"RUN": str(tmp / "run_export"), "STAC": True,
                                                       "OVERVIEWS": False, "OUTPUT": str(tmp / "export.gpkg")},
                   "layers": {"OUTPUT": "drives"}},
        "earth_path": {"alg": "gisslip:route_risk", "params": {**maps, "PATH": str(earth),
                                                               "OUTPUT": str(tmp / "earth.gpkg")}},
        "bad_model": {"alg": "gisslip:riskmap", "params": {**maps, "MODEL": str(run / "run.json"),
                                                           "OUTPUT": str(tmp / "bad.tif")}},
        "cancel": {"alg": "gisslip:run", "params": {"SCENE": str(SAMPLE / "scene.toml"), "OUT": str(tmp / "cancelled")},
                   "cancel_after_s": 6.0},
    }


@pytest.fixture(scope="module")
def plugin_report(sample_run, tmp_path_factory):
    _need("Debian's python3-qgis", _system_python_has("qgis.core"))
    run, _ = sample_run
    tmp = tmp_path_factory.mktemp("qgis_plugin")
    cases = tmp / "cases.json"
    cases.write_text(json.dumps(_cases(run, tmp)))
    proc = subprocess.run([SYSTEM_PYTHON, str(SCRIPT), str(PLUGIN), str(cases)], capture_output=True, text=True,
                          env=_env(tmp), timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (tmp / "report.json").write_text(proc.stdout.strip().splitlines()[-1])
    return json.loads(proc.stdout.strip().splitlines()[-1]), tmp


def test_the_plugin_loads_its_provider_with_every_algorithm(plugin_report):
    assert plugin_report[0]["algorithms"] == ALGORITHMS


@pytest.mark.parametrize("name", ["init", "footprints", "ti_fits", "riskmap", "route_risk", "least_risk_path",
                                  "query", "export"])
def test_every_algorithm_runs_through_processing(plugin_report, name):
    report, tmp = plugin_report
    case = report["cases"][name]
    assert "error" not in case, case.get("error")
    assert case["progress_max"] == 100.0
    for key, f in case["files"].items():
        assert f["valid"], (name, key)
        # on the Mars sphere (the CLI's own GeoPackages carry an IAU code PROJ 9.1 lacks: no PROJ string)
        assert "+R=3396190" in f["crs_proj"] or "3396190" in f["crs_wkt"], (name, key, f["crs_wkt"][:200])
    if name == "init":
        text = (tmp / "scene" / "scene.toml").read_text()
        assert 'name = "from QGIS"' in text and "themis_ti.tif" in text and "terrain_classes.tif" in text
    if name == "riskmap":  # styled by the QML gisslip wrote beside it
        assert case["files"]["OUTPUT"]["renderer"] == "singlebandpseudocolor"
        assert (tmp / "risk.qml").exists()
    if name == "query":
        answer = json.loads(case["results"]["JSON"])
        assert answer["prediction"]["limit_pct"] == 30.0 and answer["layers"]["dtm"]["units"] == "m"
    if name == "export":
        assert (tmp / "run_export" / "stac" / "catalog.json").exists()
        assert case["files"]["OUTPUT"]["renderer"] == "graduatedSymbol"  # drives, from layer_styles
    if name in ("route_risk", "least_risk_path"):
        assert case["files"]["OUTPUT"]["valid"]


def test_a_layer_off_mars_and_a_gisslip_failure_are_one_line_errors(plugin_report):
    report, _ = plugin_report
    earth = report["cases"]["earth_path"]["error"]
    assert "PATH" in earth and "not in a Mars CRS" in earth and "EPSG:4326" in earth
    bad = report["cases"]["bad_model"]["error"]
    assert "\n" not in bad.strip() and "Traceback" not in bad and "run.json" in bad


def test_a_cancel_stops_the_child_and_leaves_no_temporaries(plugin_report):
    report, tmp = plugin_report
    case = report["cases"]["cancel"]
    assert case["error"] == "gisslip: cancelled"
    assert case["seconds"] < 45.0
    pid = case["pid"]
    assert pid and not Path(f"/proc/{pid}").exists()
    out = tmp / "cancelled"
    left = [p.name for p in out.rglob(".*")] if out.exists() else []
    assert left == []


def test_qgis_process_runs_the_chain(sample_run, tmp_path):
    _need("Debian's qgis (qgis_process)", shutil.which("qgis_process.bin", path="/usr/bin") is not None)
    run, _ = sample_run
    out = tmp_path / "run"
    shutil.copytree(run, out, copy_function=os.link)  # steps unchanged: reused, the chain takes seconds
    profile = tmp_path / "profile" / "profiles" / "default"
    (profile / "python" / "plugins").mkdir(parents=True)
    (profile / "python" / "plugins" / "gisslip_qgis").symlink_to(PLUGIN / "gisslip_qgis")
    (profile / "QGIS").mkdir()
    (profile / "QGIS" / "QGIS3.ini").write_text("[PythonPlugins]\ngisslip_qgis=true\n")
    env = {**_env(tmp_path), "QGIS_CUSTOM_CONFIG_PATH": str(tmp_path / "profile")}
    # Debian's /usr/bin/qgis_process wrapper passes --noversioncheck, which qgis_process.bin refuses
    proc = subprocess.run(["/usr/bin/qgis_process.bin", "run", "gisslip:run", "--", f"SCENE={SAMPLE / 'scene.toml'}",
                           f"OUT={out}"], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert f"RISKMAP:\t{out / 'riskmap_worst.tif'}" in proc.stdout
    assert (out / "riskmap_worst.qml").exists() and (out / "stac" / "catalog.json").exists()


def test_make_qgis_plugin_builds_the_zip_qgis_installs(tmp_path):
    proc = subprocess.run(["make", "-s", "qgis-plugin", f"PLUGIN_ZIP={tmp_path / 'gisslip_qgis.zip'}"], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    with zipfile.ZipFile(tmp_path / "gisslip_qgis.zip") as zf:
        names = zf.namelist()
        meta = zf.read("gisslip_qgis/metadata.txt").decode()
    assert {"gisslip_qgis/__init__.py", "gisslip_qgis/provider.py", "gisslip_qgis/algorithms.py",
            "gisslip_qgis/runner.py", "gisslip_qgis/plugin.py"} <= set(names)
    assert all(n.startswith("gisslip_qgis/") and "__pycache__" not in n for n in names)
    assert "qgisMinimumVersion=3.22" in meta and "hasProcessingProvider=yes" in meta
