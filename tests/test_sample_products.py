"""The sample's sols as REMS products (sample_data/rems/, written by ``gisslip make-sample``):
read back by the product readers they give the sample's values, and the chain run from them
gives the footprints and TIs of the chain run from the sample's CSVs."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest
from conftest import REPO

from gisslip.cli import main
from gisslip.crs import local_equirectangular
from gisslip.rems_products import find_products, local_level_to_pose, read_products, topo_to_crs
from gisslip.samplegen_products import crs_to_topo, heading_to_local_level
from gisslip.scene import Scene

SAMPLE = REPO / "sample_data"
PRODUCTS = SAMPLE / "rems"


def _nearest(a_xy: np.ndarray, b_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from scipy.spatial import cKDTree

    return cKDTree(b_xy).query(a_xy)


def test_frames_invert_the_readers_conversions():
    crs = local_equirectangular(137.386, -4.651)
    north, west, up = np.array([-2500.0, 310.0]), np.array([1200.0, -40.0]), np.array([30.0, -2.5])
    e, n, z, lon, lat = topo_to_crs(north, west, up, crs)
    assert crs_to_topo(e, n, z, crs) == pytest.approx(np.column_stack([north, west, up]), abs=1e-6)
    yaw = heading_to_local_level(e, n, [359.9, 181.0], crs)
    assert yaw == pytest.approx([-0.1, -179.0], abs=1e-3)  # grid north is near true north here
    assert local_level_to_pose(lon, lat, yaw, crs) == pytest.approx([359.9, 181.0], abs=1e-6)


def test_products_are_in_the_bundle_layout_and_hold_every_observed_sol():
    pairs = find_products(PRODUCTS)
    scene = Scene.open(SAMPLE)
    poses = scene["poses"].data
    assert len(pairs) == len(poses) and all(adr is not None for _, adr in pairs)
    for rmd, adr in pairs:
        assert rmd.suffix == ".xml" and rmd.with_suffix(".LBL").exists() and adr is not None
        assert rmd.parent.name == f"SOL{int(rmd.stem[16:20]):05d}" and rmd.parent.parent.name.startswith("SOL_")
        assert (rmd.parent / f"{rmd.stem}.TAB.gz").exists() and not (rmd.parent / f"{rmd.stem}.TAB").exists()
    size = sum(p.stat().st_size for p in PRODUCTS.rglob("*") if p.is_file())
    assert size < 10 * 2**20


def test_products_read_back_as_the_samples_series_and_poses():
    scene = Scene.open(SAMPLE)
    crs, obs, csv = scene.crs, scene["gts_footprints"].data, scene["gts_series"].data
    poses = scene["poses"].data
    series, rposes = read_products(PRODUCTS, crs)
    assert len(rposes) == len(poses)
    d, j = _nearest(np.column_stack([rposes["x"], rposes["y"]]), np.column_stack([poses["x"], poses["y"]]))
    assert d.max() < 0.01  # the ADR writes positions to the centimetre
    assert (rposes["sol"].to_numpy() == poses["sol"].to_numpy()[j]).all()  # a product is the pose's mission sol
    turn = (rposes["yaw_deg"].to_numpy() - poses["yaw_deg"].to_numpy()[j] + 180.0) % 360.0 - 180.0
    assert np.abs(turn).max() < 0.006 and np.abs(rposes["pitch_deg"] - poses["pitch_deg"].to_numpy()[j]).max() < 0.006
    # every GTS sample of the sample, with its value, uncertainty and flags
    fid = dict(zip(obs["pose_id"], obs["footprint_id"], strict=True))
    series["footprint_id"] = poses["pose_id"].to_numpy()[j][
        pd.Index(rposes["pose_id"]).get_indexer(series["footprint_id"])]
    series["footprint_id"] = series["footprint_id"].map(fid)
    a = series.sort_values(["footprint_id", "timestamp"]).reset_index(drop=True)
    b = csv.sort_values(["footprint_id", "sol", "ltst_h"]).reset_index(drop=True)
    # LTST wraps at the end of a mission sol (samples after LTST midnight): compare by LTST within the day
    a = a.sort_values(["footprint_id", "ltst_h"], kind="stable").reset_index(drop=True)
    b = b.sort_values(["footprint_id", "ltst_h"], kind="stable").reset_index(drop=True)
    assert len(a) == len(b) and (a["footprint_id"].to_numpy() == b["footprint_id"].to_numpy()).all()
    assert np.abs(a["ltst_h"] - b["ltst_h"]).max() * 3600 <= 0.5 + 0.04  # LTST is written in whole seconds
    assert (a["brightness_temp_k"].to_numpy() == b["brightness_temp_k"].to_numpy()).all()
    assert (a["uncertainty_k"].to_numpy() == b["uncertainty_k"].to_numpy()).all()
    conf = b["confidence"].to_numpy()
    assert (a["shadowed"].to_numpy() == ((conf & 1) > 0)).all()
    assert (a["out_of_calibration"].to_numpy() == ((conf & 2) > 0)).all()
    assert (a["power_anomaly"].to_numpy() == ((conf & 4) > 0)).all()
    wrapped = a["sol"].to_numpy() != b["sol"].to_numpy()
    assert 0 < wrapped.mean() < 0.05 and (np.abs(a["sol"] - b["sol"]) <= 1).all()


def test_chain_from_the_products_gives_the_footprints_and_tis_of_the_csvs(tmp_path):
    """Tolerances: the ADR writes positions to 0.01 m and angles to 0.01 deg, so the poses
    agree to 0.7 cm and 0.005 deg. The footprints cast from them agree to a few cm: the cast
    answers steeply to the attitude where the view meets the DTM at a grazing angle (adding
    0.004 deg to the CSV poses' pitch alone moves the footprints' centres by 7 mm in the
    median, up to 4 cm, and one by 0.9 m); from the products they moved 8 mm in the median
    and 8 cm at most when this was written. The RMD's LTST has whole seconds (0.5 s); the
    chain takes Ls from the unrounded sol and the elevation from the DTM under the
    footprint's centre (the CSVs carry Ls to 0.01 deg and the footprint's mean elevation,
    < 1 m apart: < 0.1 Pa, under the fit's 2 Pa rounding). Measured: TIs within 0.15 %,
    albedos within 0.0002."""
    import geopandas as gpd

    from gisslip.pipeline import ChainConfig, run_chain

    scene_dir = tmp_path / "scene"
    assert main(["init", str(scene_dir), "--dtm", str(SAMPLE / "dtm.tif"), "--ti", str(SAMPLE / "themis_ti.tif"),
                 "--classes", str(SAMPLE / "terrain_classes.tif"), "--drives", str(SAMPLE / "drives.gpkg"),
                 "--rems", str(PRODUCTS)]) == 0
    config = ChainConfig(tau=0.6, fit_grid=(16, 8), riskmaps=False, export=False)  # the sample's tau
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for scene, out in ((scene_dir, tmp_path / "rems"), (SAMPLE, tmp_path / "csv")):
            run_chain(scene, out, config=config, only=["footprints", "ti_fits"], log=lambda s: None)
    a = gpd.read_file(tmp_path / "rems" / "footprints_ti.gpkg")
    b = gpd.read_file(tmp_path / "csv" / "footprints_ti.gpkg")
    assert len(a) == len(b) == 76
    d, j = _nearest(np.column_stack([a["x"], a["y"]]), np.column_stack([b["x"], b["y"]]))
    b = b.iloc[j].reset_index(drop=True)
    assert d.max() < 0.01 and len(set(j)) == len(b) and (a["sol"].to_numpy() == b["sol"].to_numpy()).all()
    turn = (a["yaw_deg"] - b["yaw_deg"] + 180.0) % 360.0 - 180.0
    assert np.abs(turn).max() < 0.006
    shift = np.hypot(a.geometry.centroid.x - b.geometry.centroid.x, a.geometry.centroid.y - b.geometry.centroid.y)
    assert np.median(shift) < 0.02 and shift.max() < 0.1
    assert a["ti"].notna().all() and b["ti"].notna().all()
    assert np.abs(a["ti"] / b["ti"] - 1).max() < 0.005
    assert np.abs(a["albedo"] - b["albedo"]).max() < 0.002


def test_products_rebuild_byte_identical_and_stale_ones_go(tmp_path):
    from gisslip.samplegen_products import write_sample_products

    for p in SAMPLE.iterdir():
        if p.is_file():
            (tmp_path / p.name).symlink_to(p)
    stale = tmp_path / "rems" / "SOL_00000_00099" / "SOL00001" / "RME_000000001RMD00010000000_______P1.xml"
    stale.parent.mkdir(parents=True)
    stale.write_text("an earlier build's")
    written = write_sample_products(tmp_path)
    assert len(written) == 95 and not stale.exists()
    mine = sorted(p.relative_to(tmp_path / "rems") for p in (tmp_path / "rems").rglob("*") if p.is_file())
    theirs = sorted(p.relative_to(PRODUCTS) for p in PRODUCTS.rglob("*") if p.is_file())
    assert mine == theirs and len(mine) == 95 * 6
    assert all((tmp_path / "rems" / p).read_bytes() == (PRODUCTS / p).read_bytes() for p in mine)
