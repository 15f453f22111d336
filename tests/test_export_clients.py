"""The exported GeoPackage in real clients: Debian's GDAL 3.6 (ogrinfo, gdalinfo, validate_gpkg.py)
and QGIS 3.22 LTR (its embedded project opened with the system python3, offscreen).

The clients are skipped when missing, unless ``GISSLIP_REQUIRE_QGIS=1`` (set by ``make test``,
which installs ``python3-qgis``, ``qgis-providers``, ``gdal-bin`` and ``python3-gdal``), which
turns the skip into a failure. The run is the synthetic one of ``test_export`` with a risk map
written the way :mod:`gisslip.riskmap` writes one (band names, descriptions, units, limit).
"""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import rasterio
from conftest import REPO
from rasterio.transform import from_origin
from test_export import make_run

from gisslip.export import export_run
from gisslip.qgis_project import PROJECTS_TABLE
from gisslip.raster_io import write_raster
from gisslip.riskmap import BANDS, FLAGS
from gisslip.testing import SCENE_CRS

pytestmark = pytest.mark.xdist_group("export_clients")

SYSTEM_PYTHON = "/usr/bin/python3"
QGIS_SCRIPT = REPO / "tests" / "qgis" / "open_project.py"
MEASURE_SCRIPT = REPO / "tests" / "qgis" / "measure_project.py"
SIZE = 300
LIMIT_PCT = 25.0
#: Flag values the synthetic risk map holds (a DTM hole, slope out of range, slope + TI, TI
#: nodata, edge rows).
FLAG_VALUES = (0, 1, 2, 6, 16, 32)


def _need(what: str, ok: bool) -> None:
    if ok:
        return
    reason = (f"{what} is not installed "
              "(make test installs Debian's python3-qgis, qgis-providers, gdal-bin, python3-gdal)")
    if os.environ.get("GISSLIP_REQUIRE_QGIS") == "1":
        pytest.fail(f"GISSLIP_REQUIRE_QGIS=1 but {reason}")
    pytest.skip(reason)


def _system_python_has(module: str) -> bool:
    if not Path(SYSTEM_PYTHON).exists():
        return False
    return subprocess.run([SYSTEM_PYTHON, "-c", f"import {module}"], capture_output=True).returncode == 0


def write_risk_map(path: Path, size: int, seed: int = 1) -> dict[str, np.ndarray]:
    """A 5-band risk map as gisslip.riskmap writes it: NaN nodata, per-band NAME, description, units."""
    rng = np.random.default_rng(seed)
    flags = np.zeros((size, size), np.float32)
    flags[:2, :] = FLAGS["edge"]
    flags[150:155, 150:155] = FLAGS["dtm_nodata"]
    flags[40:80, 40:80] = 2
    flags[100:120, :] = 6
    flags[-30:, -30:] = 16
    no_value = (flags.astype(int) & (FLAGS["dtm_nodata"] | FLAGS["ti_nodata"] | FLAGS["edge"])) > 0
    mean = rng.gamma(2.0, 6.0, (size, size)).astype(np.float32)
    bands = {"slip_mean": mean, "slip_std": (0.3 * mean + 1).astype(np.float32),
             "p_exceed": (mean / (mean.max() + 1)).astype(np.float32),
             "expert": rng.integers(0, 2, (size, size)).astype(np.float32), "flags": flags}
    for name in ("slip_mean", "slip_std", "p_exceed", "expert"):
        bands[name][no_value] = np.nan
    half = size / 2.0
    write_raster(path, np.stack([bands[b[0]] for b in BANDS]), transform=from_origin(-half, half, 1.0, 1.0),
                 crs=SCENE_CRS, nodata=float("nan"), plugin="slip_risk", descriptions=[b[1] for b in BANDS],
                 units=[b[2] for b in BANDS],
                 tags={"GISSLIP_SETTINGS": json.dumps({"limit_pct": LIMIT_PCT}), "GISSLIP_FLAGS": json.dumps(FLAGS)})
    with rasterio.open(path, "r+") as ds:
        for i, (name, _, _) in enumerate(BANDS, start=1):
            ds.update_tags(i, NAME=name)
    return bands


@pytest.fixture(scope="module")
def client_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("export_clients")
    run_dir = make_run(root, size=SIZE, n_footprints=30)
    bands = write_risk_map(run_dir / "riskmap_worst.tif", SIZE)
    gpkg = run_dir / "gisslip_run.gpkg"
    export_run(run_dir, gpkg)
    return gpkg, bands


# ----------------------------------------------------------------------------------------
# Band kinds, without a client
# ----------------------------------------------------------------------------------------
def _styles(gpkg: Path) -> dict[str, ET.Element]:
    with sqlite3.connect(gpkg) as con:
        rows = con.execute("SELECT f_table_name, styleQML FROM layer_styles").fetchall()
    return {name: ET.fromstring(qml.split("\n", 1)[1]) for name, qml in rows}


def test_risk_bands_have_their_own_units_labels_and_encodings(client_run):
    gpkg, bands = client_run
    with sqlite3.connect(gpkg) as con:
        rows = {r[0]: r[1:] for r in con.execute(
            "SELECT tile_matrix_set_name, datatype, uom, quantity_definition, data_null "
            "FROM gpkg_2d_gridded_coverage_ancillary WHERE tile_matrix_set_name LIKE 'riskmap_%'")}
    assert rows["riskmap_slip_mean"][:3] == ("float", "%", "Expected slip (%)")
    assert rows["riskmap_slip_std"][:3] == ("float", "%", "Slip std (%)")
    assert rows["riskmap_p_exceed"][:3] == ("float", "1", f"P(slip > {LIMIT_PCT:g} %)")
    assert rows["riskmap_expert"][:2] == ("integer", "index") and rows["riskmap_expert"][3] == 65535
    assert rows["riskmap_flags"][:2] == ("integer", "bitmask")
    with rasterio.open(f"GPKG:{gpkg}:riskmap_flags") as ds:
        assert ds.dtypes[0] == "uint16"
        np.testing.assert_array_equal(ds.read(1), bands["flags"].astype(np.uint16))
    with rasterio.open(f"GPKG:{gpkg}:riskmap_expert") as ds:
        got = ds.read(1, masked=True)
        np.testing.assert_array_equal(np.ma.getmaskarray(got), np.isnan(bands["expert"]))
        np.testing.assert_array_equal(got.compressed(), bands["expert"][~np.isnan(bands["expert"])])


def test_flags_and_expert_are_labelled_classes(client_run):
    gpkg, _ = client_run
    qml = _styles(gpkg)
    flags = qml["riskmap_flags"].find("pipe/rasterrenderer")
    assert flags.get("type") == "paletted"
    entries = {int(e.get("value")): e.get("label") for e in flags.findall("colorPalette/paletteEntry")}
    assert sorted(entries) == list(FLAG_VALUES)
    assert entries[1] == "1: 1 DTM nodata"
    assert entries[6] == "6: 2 slope out of range + 4 TI out of range"
    assert entries[16] == "16: 16 TI nodata"
    assert entries[32] == "32: 32 edge of the raster"
    expert = qml["riskmap_expert"].find("pipe/rasterrenderer")
    assert expert.get("type") == "paletted"
    assert [e.get("value") for e in expert.findall("colorPalette/paletteEntry")] == ["0", "1"]


def test_a_fraction_in_an_integer_band_is_a_clear_error(tmp_path):
    from gisslip.errors import InputError
    from gisslip.export import export_layers
    from gisslip.layer import get_plugin

    bands = write_risk_map(tmp_path / "risk.tif", 600)
    with rasterio.open(tmp_path / "risk.tif", "r+") as ds:
        expert = bands["expert"].copy()
        expert[500, 7] = 0.5  # in the second strip, read by the worker thread
        ds.write(expert, 4)
    layer = get_plugin("slip_risk").open(tmp_path / "risk.tif")
    out = tmp_path / "risk.gpkg"
    with pytest.raises(InputError, match="expected integers") as err:
        export_layers({"risk": layer}, out)
    assert "band 4" in str(err.value)
    assert not out.exists() and [p.name for p in tmp_path.iterdir()] == ["risk.tif"]


def test_continuous_styles_stretch_over_data_percentiles(client_run):
    gpkg, bands = client_run
    qml = _styles(gpkg)
    for table, values in (("riskmap_slip_mean", bands["slip_mean"]), ("riskmap_p_exceed", bands["p_exceed"])):
        shader = qml[table].find("pipe/rasterrenderer/rastershader/colorrampshader")
        valid = values[np.isfinite(values)]
        lo, hi = np.percentile(valid, [2, 98])
        assert float(shader.get("minimumValue")) == pytest.approx(lo, rel=0.05), table
        assert float(shader.get("maximumValue")) == pytest.approx(hi, rel=0.05), table
        items = shader.findall("item")
        assert items[0].get("label").endswith("(min)") and items[-1].get("label").endswith("(max)")
        assert float(items[-1].get("value")) == pytest.approx(valid.max(), rel=1e-6)
    dtm = qml["dtm"].find("pipe/rasterrenderer/rastershader/colorrampshader")
    span = float(dtm.get("maximumValue")) - float(dtm.get("minimumValue"))
    assert 0 < span < 50  # the synthetic DTM's few metres, not Mars' -9000..22000 m


def test_project_table_holds_a_qgz_of_every_table(client_run):
    import io
    import zipfile

    gpkg, _ = client_run
    with sqlite3.connect(gpkg) as con:
        names = [r[0] for r in con.execute(f"SELECT name FROM {PROJECTS_TABLE} ORDER BY name")]
        name, meta, content = con.execute(f"SELECT name, metadata, content FROM {PROJECTS_TABLE} "
                                          "WHERE name = 'gisslip'").fetchone()
        tables = {r[0] for r in con.execute("SELECT table_name FROM gpkg_contents WHERE table_name != 'layer_styles'")}
    assert names == ["gisslip", "gisslip_lonlat"]
    assert name == "gisslip" and "last_modified_time" in json.loads(meta)
    with zipfile.ZipFile(io.BytesIO(bytes.fromhex(content))) as zf:
        assert zf.namelist() == ["gisslip.qgs"]
        root = ET.fromstring(zf.read("gisslip.qgs").decode().split("\n", 1)[1])
    sources = {ml.findtext("layername"): ml.findtext("datasource") for ml in root.iter("maplayer")}
    assert set(sources) == tables
    assert sources["drives"] == "./gisslip_run.gpkg|layername=drives"
    assert sources["dtm"] == "GPKG:./gisslip_run.gpkg:dtm"
    assert root.find("properties/Paths/Absolute").text == "false"


# ----------------------------------------------------------------------------------------
# GDAL 3.6 (Debian's gdal-bin and python3-gdal)
# ----------------------------------------------------------------------------------------
def _run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, **kw)


def _system_gdal() -> None:
    _need("gdal-bin (ogrinfo, gdalinfo)", shutil.which("ogrinfo", path="/usr/bin") is not None)


def test_system_gdal_reads_every_table_without_a_warning(client_run, tmp_path):
    _system_gdal()
    gpkg, _ = client_run
    version = _run(["/usr/bin/gdalinfo", "--version"]).stdout
    proc = _run(["/usr/bin/ogrinfo", "-ro", "-so", "-al", str(gpkg)])
    assert proc.returncode == 0, proc.stderr
    assert "Warning" not in proc.stderr and "ERROR" not in proc.stderr, (version, proc.stderr)
    assert "drives" in proc.stdout
    with sqlite3.connect(gpkg) as con:
        coverages = [r[0] for r in con.execute("SELECT table_name FROM gpkg_contents "
                                               "WHERE data_type = '2d-gridded-coverage'")]
    for table in coverages:
        proc = _run(["/usr/bin/gdalinfo", f"GPKG:{gpkg}:{table}"])
        assert proc.returncode == 0 and "Warning" not in proc.stderr, (table, proc.stderr)


def test_validate_gpkg_passes(client_run):
    """GDAL's own validator (``validate_gpkg.py``, shipped by Debian's python3-gdal as
    ``osgeo_utils.samples.validate_gpkg``), run by the system python3."""
    _need("python3-gdal's validate_gpkg.py", _system_python_has("osgeo_utils.samples.validate_gpkg"))
    gpkg, _ = client_run
    proc = _run([SYSTEM_PYTHON, "-m", "osgeo_utils.samples.validate_gpkg", str(gpkg)])
    assert proc.returncode == 0 and proc.stdout.strip() == "" and proc.stderr.strip() == "", proc.stdout + proc.stderr


def test_gdalinfo_stats_equal_numpy(client_run, tmp_path):
    _system_gdal()
    gpkg, _ = client_run
    copy = tmp_path / "stats.gpkg"  # gdalinfo -stats stores what it computes in the file
    shutil.copy(gpkg, copy)
    run_dir = gpkg.parent
    scene = run_dir.parent / "scene"
    cases = {"dtm": (scene / "dtm.tif", 1), "themis_ti": (scene / "themis_ti.tif", 1),
             "riskmap_slip_mean": (run_dir / "riskmap_worst.tif", 1),
             "riskmap_flags": (run_dir / "riskmap_worst.tif", 5)}
    for table, (source, band) in cases.items():
        proc = _run(["/usr/bin/gdalinfo", "-stats", "-json", f"GPKG:{copy}:{table}"])
        assert proc.returncode == 0, proc.stderr
        meta = json.loads(proc.stdout)["bands"][0]["metadata"][""]  # full precision (the -json summary rounds)
        got = {k: float(meta[f"STATISTICS_{k.upper()}"]) for k in ("minimum", "maximum", "mean", "stddev")}
        with rasterio.open(source) as src:
            v = src.read(band, masked=True).astype(np.float64).compressed()
        v = v[np.isfinite(v)]
        assert got["minimum"] == pytest.approx(v.min(), rel=1e-6, abs=1e-6), table
        assert got["maximum"] == pytest.approx(v.max(), rel=1e-6, abs=1e-6), table
        assert got["mean"] == pytest.approx(v.mean(), rel=1e-5, abs=1e-6), table
        assert got["stddev"] == pytest.approx(v.std(), rel=1e-4, abs=1e-6), table


# ----------------------------------------------------------------------------------------
# QGIS 3.22 LTR
# ----------------------------------------------------------------------------------------
RENDERED = ("riskmap_slip_mean", "riskmap_flags", "terrain_classes", "drives")


def qgis_env(tmp_path_factory) -> dict[str, str]:
    """The environment Debian's QGIS runs headless in: the system python3's own paths, offscreen Qt."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    runtime = tmp_path_factory.mktemp("xdg_runtime")
    runtime.chmod(0o700)  # as Qt wants it
    env.update(QT_QPA_PLATFORM="offscreen", XDG_RUNTIME_DIR=str(runtime))
    return env


@pytest.fixture(scope="module")
def qgis_report(client_run, tmp_path_factory):
    _need("Debian's python3-qgis", _system_python_has("qgis.core"))
    gpkg, _ = client_run
    # the sources are relative to the GeoPackage's folder: the file can move (under the same name)
    moved = tmp_path_factory.mktemp("moved folder") / gpkg.name
    shutil.copy(gpkg, moved)
    images = tmp_path_factory.mktemp("qgis_images")
    proc = _run([SYSTEM_PYTHON, str(QGIS_SCRIPT), str(moved), str(images), *RENDERED], env=qgis_env(tmp_path_factory))
    assert proc.returncode == 0, proc.stderr[-3000:]  # and QGIS exited cleanly
    return json.loads(proc.stdout.strip().splitlines()[-1]), proc.stderr


def test_qgis_opens_every_layer_styled_on_the_mars_sphere(qgis_report, client_run):
    report, stderr = qgis_report
    assert report["qgis"].startswith("3.") and report["read"] is True
    gpkg, _ = client_run
    with sqlite3.connect(gpkg) as con:
        tables = {r[0] for r in con.execute("SELECT table_name FROM gpkg_contents WHERE table_name != 'layer_styles'")}
    assert set(report["layers"]) == tables
    for name, layer in report["layers"].items():
        assert layer["valid"], name
        if layer["kind"] == "raster" or layer.get("features") and layer["crs_valid"]:
            assert "3396190" in layer["crs_proj"] or "3396190" in layer["crs_wkt"], (name, layer["crs_proj"])
        if layer["kind"] == "raster":
            assert layer["renderer"] in ("singlebandpseudocolor", "paletted"), (name, layer["renderer"])
    assert report["layers"]["drives"]["renderer"] == "graduatedSymbol"
    assert report["layers"]["gts_footprints"]["renderer"] == "graduatedSymbol"
    assert report["layers"]["sites"]["labels"] is True
    assert report["layers"]["riskmap_flags"]["renderer"] == "paletted"
    legend = [label for label, _ in report["layers"]["riskmap_flags"]["legend"]]
    assert "6: 2 slope out of range + 4 TI out of range" in legend
    assert set(report["groups"]) >= {"Rover data", "Risk map riskmap", "Thermal inertia", "Base maps"}
    assert "riskmap_slip_mean" in report["visible"] and "riskmap_slip_std" not in report["visible"]
    # GDAL 3.6 under QGIS: no "GeoPackage v1.4 may only be partially supported"
    assert "partially supported" not in stderr
    assert not [m for m in report["messages"] if "GeoPackage" in m["message"]]


def test_qgis_joins_every_matched_drive_to_its_footprint(qgis_report):
    join = qgis_report[0]["join"]
    assert join["fields"] and join["keyed"] == join["joined"] == 24


def _pixels(path: str) -> np.ndarray:
    from PIL import Image

    rgba = np.asarray(Image.open(path).convert("RGBA"))
    return rgba[rgba[..., 3] > 0][:, :3].astype(int)


def _hex_rgb(colour: str) -> tuple[int, int, int]:
    return tuple(int(colour[i:i + 2], 16) for i in (1, 3, 5))


def test_qgis_renders_the_intended_colours(qgis_report, client_run):
    report, _ = qgis_report
    images = report["images"]
    assert set(images) == set(RENDERED)
    # slip: the inferno ramp, dark purple to yellow, not grey
    px = _pixels(images["riskmap_slip_mean"])
    assert len(px) > 10_000
    spread = px.max(axis=1) - px.min(axis=1)
    assert np.mean(spread > 40) > 0.5 and len(np.unique(px, axis=0)) > 50
    assert px[:, 0].mean() > px[:, 1].mean()  # inferno is red over green
    # flags and terrain classes: exactly the palette's colours
    for table in ("riskmap_flags", "terrain_classes"):
        palette = {_hex_rgb(c) for _, c in report["layers"][table]["legend"]}
        colours, counts = np.unique(_pixels(images[table]), axis=0, return_counts=True)
        main = {tuple(int(x) for x in c) for c, n in zip(colours, counts, strict=True)
                if n > 0.01 * counts.sum()}
        assert main and main <= palette, (table, main, palette)
    # drives: graduated colours from the RdYlBu_r ramp, several classes drawn
    px = _pixels(images["drives"])
    assert len(np.unique(px, axis=0)) >= 3


@pytest.fixture(scope="module")
def qgis_measures(client_run, tmp_path_factory):
    _need("Debian's python3-qgis", _system_python_has("qgis.core"))
    gpkg, _ = client_run
    proc = _run([SYSTEM_PYTHON, str(MEASURE_SCRIPT), str(gpkg), "gisslip", "gisslip_lonlat"],
                env=qgis_env(tmp_path_factory))
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])["projects"]


def test_qgis_project_crs_is_the_scenes_and_takes_a_users_layer(qgis_measures):
    main = qgis_measures["gisslip"]
    assert main["read"] and main["crs_valid"] and not main["crs_geographic"]
    assert main["same_crs_as_traverse"] and main["crs_proj"] == main["traverse_crs_proj"]
    assert "+R=3396190" in main["crs_proj"] and "+lon_0=137.4" in main["crs_proj"]
    # a user's layer in Mars longitude/latitude lands on the canvas where pyproj puts it
    from gisslip.crs import from_lonlat

    x, y = from_lonlat(137.4, -4.7, SCENE_CRS)
    assert main["user_layer"]["valid"]
    assert main["user_layer"]["x"] == pytest.approx(float(x), abs=1e-6)
    assert main["user_layer"]["y"] == pytest.approx(float(y), abs=1e-6)
    assert main["ellipsoid"] == "NONE" and main["distance_units"] == 0  # metres


def test_qgis_measures_the_traverse_in_great_circle_metres_on_the_lonlat_project(qgis_measures):
    lonlat = qgis_measures["gisslip_lonlat"]
    assert lonlat["read"] and lonlat["crs_valid"] and lonlat["crs_geographic"]
    assert lonlat["crs_proj"] == "+proj=longlat +R=3396190 +no_defs"
    assert lonlat["ellipsoid"] == "PARAMETER:3396190:3396190"
    assert lonlat["user_layer"] == {"valid": True, "x": pytest.approx(137.4), "y": pytest.approx(-4.7)}
    stored = lonlat["stored_length_m"]
    assert len(stored) == 11 and all(v > 10 for v in stored.values())
    for seg, length in lonlat["lengths"].items():
        assert length == pytest.approx(stored[seg], rel=1e-9), seg
    # the scene's own canvas measures planar metres of its CRS, close to the great circles but not them
    main = qgis_measures["gisslip"]
    for seg, length in main["lengths"].items():
        assert length == pytest.approx(stored[seg], rel=5e-3) and length != pytest.approx(stored[seg], rel=1e-4)


def test_qgis_322_cannot_measure_a_custom_ellipsoid_from_a_projected_canvas(qgis_measures):
    """Why the scene's project measures planar: ``PARAMETER:a:b`` on the projected canvas reads
    map metres as degrees. When a QGIS measures this right, the project can take the sphere."""
    main = qgis_measures["gisslip"]
    stored = main["stored_length_m"]
    wrong = [length for seg, length in main["lengths_parameter"].items()
             if not length == pytest.approx(stored[seg], rel=1e-2)]
    assert len(wrong) == len(stored)
