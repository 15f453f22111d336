"""The sample scene: deterministic, small, and calibrated to the paper's Table I."""

import json

import geopandas as gpd
import numpy as np
import pandas as pd
import pytest
import rasterio
import shapely
from conftest import REPO

from gisslip import Scene
from gisslip.samplegen import TABLE_I, compact_slip_pct, loose_slip_pct

SAMPLE = REPO / "sample_data"


@pytest.fixture(scope="module")
def scene():
    return Scene.open(SAMPLE)


def test_sample_scene_opens_with_every_layer_kind(scene):
    plugins = {scene[n].plugin for n in scene}
    assert plugins == {"hirise_dtm", "hirise_ortho", "terrain_classes", "themis_ti", "traverse", "poses", "drives",
                       "gts_footprints", "gts_series"}
    assert scene["dtm"].res == (2.0, 2.0)
    assert scene["themis_ti"].res == (100.0, 100.0)


def test_sample_data_is_under_30_mb():
    size = sum(p.stat().st_size for p in SAMPLE.rglob("*") if p.is_file())
    assert size < 30 * 2**20


def test_dtm_agrees_with_the_real_traverse_elevations(scene):
    coords = shapely.get_coordinates(scene["traverse"].data.geometry.values, include_z=True)
    z = scene.values_at("dtm", coords[:, :2])
    assert np.nanmax(np.abs(z - coords[:, 2])) < 1.5
    assert np.nanmedian(np.abs(z - coords[:, 2])) < 0.3


def test_sand_drives_reproduce_table_i(scene):
    drives = scene["drives"].data
    sand = drives[drives["kind"] == "sand"]
    assert len(sand[sand["site"].isin([s.key for s in TABLE_I])]) == 135
    for spec in TABLE_I:
        d = sand[sand["site"] == spec.key]
        assert len(d) == spec.n, spec.key
        assert d["slope_deg"].max() == pytest.approx(spec.slope_max_deg, abs=0.01)
        assert d["slip_pct"].max() == pytest.approx(spec.slip_max_pct, abs=0.01)


def test_site_ti_follows_table_i_order_from_the_ground_and_from_orbit(scene):
    truth = {s["site"]: s for s in json.loads((SAMPLE / "truth.json").read_text())["sites"]}
    drives = scene["drives"].data
    sand = drives[drives["kind"] == "sand"]
    mids = shapely.line_interpolate_point(sand.geometry.values, 0.5, normalized=True)
    themis = pd.Series(scene.values_at("themis_ti", mids), index=sand.index).groupby(sand["site"]).mean()
    for spec in TABLE_I:
        assert themis[spec.key] == pytest.approx(spec.ti_themis, abs=3.0), spec.key
        loose = truth[spec.key]["loose"]
        assert loose == (spec.ti_gts < 69), spec.key
    by_themis = sorted(TABLE_I, key=lambda s: (s.ti_themis, s.key))
    measured = sorted(TABLE_I, key=lambda s: (round(themis[s.key]), s.key))
    assert [s.key for s in measured] == [s.key for s in by_themis]


def test_slip_follows_the_true_curves_up_to_a_site_effect(scene):
    truth = {s["site"]: s for s in json.loads((SAMPLE / "truth.json").read_text())["sites"]}
    sand = scene["drives"].data.query("kind == 'sand'")
    for spec in TABLE_I:
        d = sand[sand["site"] == spec.key]
        curve = loose_slip_pct if truth[spec.key]["loose"] else compact_slip_pct
        resid = d["slip_pct"] - curve(d["slope_deg"]) - truth[spec.key]["site_effect_pct"]
        clipped = d["slip_pct"].abs() >= 100
        assert np.abs(resid[~clipped]).max() < 5 * 5.0  # 5 sigma of the 5-point noise


def test_rebuilding_the_sample_gives_the_same_data(tmp_path, traverse_file):
    import warnings

    from gisslip.samplegen import build_sample

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = build_sample(tmp_path / "again", traverse_file)
    for name in ("dtm.tif", "terrain_classes.tif", "themis_ti.tif", "ortho.tif"):
        with rasterio.open(SAMPLE / name) as a, rasterio.open(out / name) as b:
            np.testing.assert_array_equal(a.read(), b.read())
    for name in ("drives.gpkg", "gts_footprints.gpkg"):
        a, b = gpd.read_file(SAMPLE / name), gpd.read_file(out / name)
        pd.testing.assert_frame_equal(a.drop(columns="geometry"), b.drop(columns="geometry"))
        assert a.geometry.geom_equals_exact(b.geometry, tolerance=1e-6).all()
    pd.testing.assert_frame_equal(pd.read_csv(SAMPLE / "gts_series.csv.gz"), pd.read_csv(out / "gts_series.csv.gz"))
