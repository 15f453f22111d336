"""``gisslip init`` and ``gisslip run``: a scene of the user's own files, its settings, and the
chain run step by step (real files, real processes)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO

from gisslip.errors import SchemaError
from gisslip.pipeline import ChainConfig, site_conditions
from gisslip.scene import Scene

SAMPLE = REPO / "sample_data"
FILES = {"--dtm": "dtm.tif", "--ti": "themis_ti.tif", "--classes": "terrain_classes.tif", "--poses": "poses.csv",
         "--drives": "drives.gpkg", "--footprints": "gts_footprints.gpkg", "--gts": "gts_series.csv.gz",
         "--traverse": "traverse.geojson", "--ortho": "ortho.tif"}


def gisslip(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "gisslip.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=dict(os.environ, GISSLIP_PROGRESS="0"))


def _init_args(folder):
    args = ["init", folder]
    for option, name in FILES.items():
        args += [option, SAMPLE / name]
    return args + ["--poses-crs", "IAU_2015:49910"]


@pytest.fixture(scope="module")
def user_scene(tmp_path_factory):
    folder = tmp_path_factory.mktemp("user") / "my_site"
    proc = gisslip(*_init_args(folder))
    assert proc.returncode == 0, proc.stderr
    return folder


def test_init_points_at_the_files_where_they_are_and_writes_the_settings(user_scene):
    scene = Scene.open(user_scene)
    assert {layer.path.resolve() for layer in scene.layers.values()} == {(SAMPLE / n).resolve() for n in FILES.values()}
    assert ChainConfig.from_mapping(scene.settings) == ChainConfig()  # every default written out
    assert "[chain]" in (user_scene / "scene.toml").read_text()


def test_init_refuses_a_missing_file_and_an_existing_manifest(user_scene, tmp_path):
    proc = gisslip("init", tmp_path / "s", "--dtm", tmp_path / "nope.tif")
    assert proc.returncode == 1 and "nope.tif" in proc.stderr and "--dtm" in proc.stderr
    again = gisslip("init", user_scene, "--dtm", SAMPLE / "dtm.tif")
    assert again.returncode == 1 and "--force" in again.stderr


def test_a_failed_init_keeps_the_manifest_that_was_there(user_scene, tmp_path):
    before = (user_scene / "scene.toml").read_bytes()
    junk = tmp_path / "junk.tif"
    junk.write_bytes(b"not a raster")
    proc = gisslip("init", user_scene, "--dtm", junk, "--force")
    assert proc.returncode == 1 and "junk.tif" in proc.stderr
    assert (user_scene / "scene.toml").read_bytes() == before
    own = gisslip("init", user_scene, "--dtm", user_scene / "scene.toml", "--force")
    assert own.returncode == 1 and "destroy the input" in own.stderr
    assert (user_scene / "scene.toml").read_bytes() == before


@pytest.mark.parametrize("key, value, words", [
    ("default_model", '"two_expert_gts"', "MODEL_resampling"),
    ("fit_grid", "[100000, 12]", "two whole numbers"),
    ("mission", '"mer"', "'msl' or 'none'"),
    ("models", '["single", "two_expert_lidar"]', "Table II models"),
    ("footprint_max_distance_m", "-5.0", "a distance in metres > 0"),
])
def test_settings_outside_their_rules_are_refused(key, value, words):
    import tomllib

    settings = tomllib.loads(f"{key} = {value}")
    with pytest.raises(SchemaError, match=words):
        ChainConfig.from_mapping(settings)


def test_the_default_model_must_be_one_of_the_chains_models(user_scene, tmp_path):
    text = (user_scene / "scene.toml").read_text().replace(
        'models = ["single", "two_expert_themis", "two_expert_gts"]', 'models = ["single", "two_expert_themis"]')
    (tmp_path / "scene.toml").write_text(text)
    proc = gisslip("run", tmp_path, "-o", tmp_path / "run")
    assert proc.returncode == 1 and "chain.default_model" in proc.stderr and "two_expert_gts" in proc.stderr


def test_a_bad_setting_names_its_key(user_scene, tmp_path):
    text = (user_scene / "scene.toml").read_text().replace("slip_limit_pct = 30.0", "slip_limit_pct = 250.0")
    (tmp_path / "scene.toml").write_text(text)
    with pytest.raises(SchemaError, match=r"chain.slip_limit_pct.*\(0, 100\].*250"):
        ChainConfig.from_mapping(Scene.open(tmp_path).settings, source=tmp_path / "scene.toml")
    proc = gisslip("run", tmp_path, "-o", tmp_path / "run")
    assert proc.returncode == 1 and "chain.slip_limit_pct" in proc.stderr and not (tmp_path / "run").exists()


def test_run_only_and_from_run_the_steps_asked_for(user_scene, tmp_path):
    out = tmp_path / "run"
    first = gisslip("run", user_scene, "-o", out, "--only", "footprints")
    assert first.returncode == 0, first.stderr
    assert (out / "footprints.gpkg").exists() and not (out / "gts_fits.csv").exists()
    assert f"-> {out / 'footprints.gpkg'}" in first.stdout
    stamp = (out / "footprints.gpkg").stat().st_mtime_ns
    gap = gisslip("run", user_scene, "-o", out, "--only", "match")
    assert gap.returncode == 1 and "'ti_fits'" in gap.stderr and "has not run" in gap.stderr
    fits = gisslip("run", user_scene, "-o", out, "--only", "ti_fits")
    assert fits.returncode == 0 and (out / "gts_fits.csv").exists()
    assert "footprints   kept" in fits.stdout and (out / "footprints.gpkg").stat().st_mtime_ns == stamp
    forced = gisslip("run", user_scene, "-o", out, "--from", "footprints", "--only", "footprints")
    assert forced.returncode == 1 and "not both" in forced.stderr


def test_site_conditions_come_from_the_data_when_the_table_lacks_them():
    import geopandas as gpd

    from gisslip.crs import to_lonlat
    from gisslip.thermal.orbit import ls_from_msl_sol

    scene = Scene.open(SAMPLE)
    fp = scene["gts_footprints"].data[["footprint_id", "pose_id", "sol", "geometry"]].head(20)
    fp = gpd.GeoDataFrame(fp, geometry="geometry", crs=scene.crs)
    filled = site_conditions(fp, scene.first("hirise_dtm"), ChainConfig(tau=0.8))
    c = fp.geometry.centroid
    assert np.allclose(filled["lat_deg"], to_lonlat(c.x.to_numpy(), c.y.to_numpy(), scene.crs)[1])
    assert np.allclose(filled["ls_deg"], ls_from_msl_sol(fp["sol"].to_numpy(float)))
    assert (filled["tau"] == 0.8).all() and "pressure_pa" not in filled
    assert np.allclose(filled["elevation_m"], scene.values_at("dtm", np.column_stack([c.x, c.y])))
    given = site_conditions(fp, scene.first("hirise_dtm"), ChainConfig(pressure_pa=720.0))
    assert (given["pressure_pa"] == 720.0).all() and "elevation_m" not in given
    with pytest.raises(SchemaError, match="ls_deg"):
        site_conditions(fp, scene.first("hirise_dtm"), ChainConfig(mission="none"))


def test_dust_opacity_per_sol_from_a_table(tmp_path):
    import geopandas as gpd

    scene = Scene.open(SAMPLE)
    fp = gpd.GeoDataFrame(scene["gts_footprints"].data[["footprint_id", "sol", "geometry"]].head(30),
                          geometry="geometry", crs=scene.crs)
    table = tmp_path / "tau.csv"
    table.write_text("sol,tau\n400,0.4\n1200,1.2\n")
    filled = site_conditions(fp, scene.first("hirise_dtm"), ChainConfig(tau_table=str(table)))
    assert np.allclose(filled["tau"], 0.4 + 0.8 * (fp["sol"] - 400) / 800)  # linear between the table's sols
    table.write_text("sol,tau\n")
    with pytest.raises(SchemaError, match="at least one row"):
        site_conditions(fp, scene.first("hirise_dtm"), ChainConfig(tau_table=str(table)))
    table.write_text("sol,tau\n400,0.4\n1200,-1\n")
    with pytest.raises(SchemaError, match=r"tau.csv: field 'tau'.*-1.*row 2"):
        site_conditions(fp, scene.first("hirise_dtm"), ChainConfig(tau_table=str(table)))
