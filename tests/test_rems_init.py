"""``gisslip init --rems DIR``: poses, footprints and GTS series of a scene from REMS products, and
``gisslip rems-ti`` on RMD products."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest
from conftest import REPO

from gisslip.cli import main
from gisslip.crs import local_equirectangular
from gisslip.rems_products import topo_to_crs
from gisslip.samplegen_rems import sample_templates, synthetic_sol, write_products
from gisslip.testing import plane_dtm

DATA = REPO / "tests" / "data" / "pds" / "rems"
CRS = local_equirectangular(137.4417, -4.5895)


@pytest.fixture(scope="module")
def products(tmp_path_factory):
    d = tmp_path_factory.mktemp("rems_products")
    templates = sample_templates(DATA)
    for k, sol in enumerate((1200, 1201, 1202)):
        day = synthetic_sol(templates, sol, rows=4800, position_m=(20.0 * k, -10.0 * k, 0.5 * k), yaw_deg=30.0 * k,
                            drive_hour=20 if k == 1 else None)
        write_products(d / f"SOL{sol:05d}" / "nested", templates, day, labels=(".LBL", ".xml")[:: 1 - 2 * (k % 2)])
    far = synthetic_sol(templates, 1300, rows=480, position_m=(5000.0, 0.0, 0.0))  # off the DTM
    write_products(d / "SOL01300", templates, far)
    return d


@pytest.fixture(scope="module")
def dtm(tmp_path_factory):
    x, y, *_ = topo_to_crs([0.0], [0.0], [0.0], CRS)
    path = tmp_path_factory.mktemp("rems_dtm") / "dtm.tif"
    return plane_dtm(path, size=300, res=1.0, z0=-4501.0, origin=(float(x[0]) - 150.0, float(y[0]) + 150.0), crs=CRS)


def test_init_with_rems_products_makes_poses_footprints_and_series(products, dtm, tmp_path, capsys):
    from gisslip.scene import Scene

    scene_dir = tmp_path / "scene"
    assert main(["init", str(scene_dir), "--dtm", str(dtm), "--rems", str(products)]) == 0
    scene = Scene.open(scene_dir)
    poses = scene["poses"].data
    # three sols on the DTM; the one that drives has two poses; the far sol is left out
    assert len(poses) == 4 and sorted(poses["sol"].unique()) == [1200, 1201, 1202]
    assert poses["z"].to_numpy() == pytest.approx(-4501.0)  # the DTM under the rover
    assert poses.sort_values("sol")["adr_elevation_m"].iloc[-1] == pytest.approx(-4500.0, abs=0.01)
    x0, y0, *_ = topo_to_crs([20.0], [-10.0], [0.5], CRS)
    p1201 = poses[poses["sol"] == 1201].sort_values("timestamp_start").iloc[0]
    assert (p1201["x"], p1201["y"]) == pytest.approx((float(x0[0]), float(y0[0])), abs=1e-3)
    assert p1201["yaw_deg"] == pytest.approx(30.0, abs=1e-4)  # grid north is true north to 1e-5 deg here
    fp = scene["gts_footprints"].data
    assert set(fp["footprint_id"]) == set(poses["pose_id"]) and fp.geometry.area.min() > 10
    series = scene["gts_series"].data
    assert set(series["footprint_id"]) <= set(poses["pose_id"]) and len(series) > 10_000
    assert set(np.unique(series["shadowed"])) == {0, 1}
    assert "rems_poses.gpkg" in (scene_dir / "scene.toml").read_text()


def test_run_takes_its_footprints_and_fits_from_the_rems_layers(products, dtm, tmp_path):
    from gisslip.pipeline import ChainConfig, run_chain

    x, y, *_ = topo_to_crs([0.0], [0.0], [0.0], CRS)
    drives = tmp_path / "drives.csv"
    header = "drive_id,site,sol,slope_deg,slip_pct,length_m,heading_deg,x_start,y_start,x_end,y_end\n"
    drives.write_text(header + "".join(
        f"{i},s{i % 2},{1200 + i},{2 + i}.5,{5 * i}.0,10.0,90.0,{x[0] + 3 * i},{y[0]},{x[0] + 3 * i + 10},{y[0]}\n"
        for i in range(4)))
    scene_dir = tmp_path / "scene"
    assert main(["init", str(scene_dir), "--dtm", str(dtm), "--rems", str(products), "--drives", str(drives)]) == 0
    config = ChainConfig(fit_grid=(16, 8), riskmaps=False, export=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run_chain(scene_dir, tmp_path / "run", config=config, only=["footprints", "ti_fits"], log=lambda s: None)
    from gisslip.run import read_index

    steps = read_index(tmp_path / "run")["steps"]
    assert steps["footprints"]["summary"]["n"] == 4
    fits = pd.read_csv(tmp_path / "run" / "gts_fits.csv")
    assert len(fits) == 4 and fits["ti"].notna().sum() >= 3
    assert fits["ti"].dropna().between(20, 3000).all()


def test_init_rems_refuses_conflicts_and_places_without_products(products, dtm, tmp_path, capsys):
    def error(argv) -> str:
        assert main(argv) == 1
        err = capsys.readouterr().err.strip()
        assert err.startswith("gisslip: error:") and "\n" not in err
        return err

    assert "--rems makes the poses" in error(["init", str(tmp_path / "a"), "--dtm", str(dtm), "--rems", str(products),
                                              "--poses", str(dtm)])
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "expected REMS RMD products" in error(["init", str(tmp_path / "b"), "--dtm", str(dtm), "--rems", str(empty)])
    far = tmp_path / "far"
    templates = sample_templates(DATA)
    write_products(far, templates, synthetic_sol(templates, 1400, rows=480, position_m=(9000.0, 0.0, 0.0)))
    err = error(["init", str(tmp_path / "c"), "--dtm", str(dtm), "--rems", str(far)])
    assert "field 'ROVER_POSITION_X'" in err and "lies on the DTM" in err
    assert not (tmp_path / "c" / "scene.toml").exists()


def test_rems_ti_accepts_rmd_products(products, tmp_path, capsys):
    out = tmp_path / "ti"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["rems-ti", str(products), "-o", str(out)]) == 0
    res = pd.read_csv(out / "rems_ti.csv")
    assert sorted(res["sol"]) == [1200, 1201, 1202, 1300]
    assert res["ti"].between(20, 3000).all()
    assert "from RMD products" in capsys.readouterr().out
