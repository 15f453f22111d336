"""``gisslip query`` and ``gisslip info``: what is at a point, and what a scene holds."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import rasterio

from gisslip.crs import to_lonlat
from gisslip.errors import CRSError, InputError
from gisslip.query import query_point
from gisslip.scene import Scene
from gisslip.viewer._synthetic import fit_model, hill_z, make_scene


def gisslip(*args):
    return subprocess.run([sys.executable, "-m", "gisslip.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=120)


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    return make_scene(tmp_path_factory.mktemp("query_scene"), size=160, res=2.5)


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("query_model") / "model.json"
    fit_model().save(path)
    return path


def _sand_point(scene_dir):
    with rasterio.open(scene_dir / "classes.tif") as ds:
        cls = ds.read(1)
        rows, cols = np.nonzero(cls[20:-20, 20:-20] == 1)
        return ds.xy(rows[len(rows) // 2] + 20, cols[len(cols) // 2] + 20)


def test_query_reads_the_dtm_and_predicts_like_predict_at(scene_dir, model_path):
    from gisslip.riskmap import predict_at
    from gisslip.slip import MixtureOfExperts

    scene = Scene.open(scene_dir)
    model = MixtureOfExperts.load(model_path)
    x, y = _sand_point(scene_dir)
    out = query_point(scene, x, y, model=model, ti="themis_ti")
    assert out["layers"]["dtm"]["value"] == pytest.approx(float(hill_z(x, y)), abs=0.05)
    ref = predict_at(model, scene.first("hirise_dtm"), scene["themis_ti"], np.array([[x, y]]),
                     classes=scene.first("terrain_classes", required=False)).iloc[0]
    assert np.isfinite(ref["slip_mean_pct"])
    assert out["prediction"]["slip_mean_pct"] == ref["slip_mean_pct"]
    assert out["prediction"]["p_exceed"] == ref["p_exceed"]
    assert out["slope_deg"] == pytest.approx(ref["slope_deg"], abs=1e-9)  # the map's own rover-scale slope


def test_query_in_lon_lat_equals_the_scene_crs(scene_dir):
    scene = Scene.open(scene_dir)
    lon, lat = to_lonlat(10.0, -20.0, scene.crs)
    a = query_point(scene, 10.0, -20.0)
    b = query_point(scene, float(lon), float(lat), crs="IAU_2015:49900")
    assert b["x"] == pytest.approx(10.0, abs=1e-6) and b["y"] == pytest.approx(-20.0, abs=1e-6)
    assert b["layers"]["dtm"]["value"] == a["layers"]["dtm"]["value"]


def test_query_refuses_earth_crs_and_points_off_the_scene(scene_dir):
    scene = Scene.open(scene_dir)
    with pytest.raises(CRSError):
        query_point(scene, 10.0, -20.0, crs="EPSG:4326")
    with pytest.raises(InputError, match="outside every raster"):
        query_point(scene, 1e6, 1e6)


def test_query_cli_json_and_text(scene_dir, model_path):
    x, y = _sand_point(scene_dir)
    proc = gisslip("query", scene_dir, f"--at={x},{y}", "--model", model_path, "--ti", "themis_ti", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert np.isfinite(out["prediction"]["slip_mean_pct"]) and 0 <= out["prediction"]["p_exceed"] <= 1
    text = gisslip("query", scene_dir, "--at", "10,-20", "--model", model_path, "--ti", "themis_ti")
    assert text.returncode == 0 and "predicted slip" in text.stdout and "slope" in text.stdout
    bad = gisslip("query", scene_dir, "--at", "10")
    assert bad.returncode == 2 and "expected X,Y" in bad.stderr
    name = gisslip("query", scene_dir, f"--at={x},{y}", "--model", "two_expert_gts_resampling")
    assert name.returncode == 1 and "needs a run folder" in name.stderr


def test_info_lists_size_bands_and_fields(scene_dir):
    proc = gisslip("info", scene_dir)
    assert proc.returncode == 0, proc.stderr
    with rasterio.open(scene_dir / "dtm.tif") as ds:
        size = f"{ds.width:,d} x {ds.height:,d} cells of {ds.res[0]:.6g} x {ds.res[1]:.6g} m"
    assert size in proc.stdout
    assert "band 1" in proc.stdout and "features" in proc.stdout and "fields" in proc.stdout
    info = json.loads(gisslip("info", scene_dir, "--json").stdout)
    vectors = [li for li in info["layers"].values() if li["kind"] == "vector"]
    assert vectors and all(li["count"] == len(Scene.open(scene_dir)[n].data)
                           for n, li in info["layers"].items() if li["kind"] == "vector")
