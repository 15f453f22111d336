"""End to end: ``gisslip demo --no-viewer`` on the sample scene, asserting on its outputs."""

import json
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from conftest import REPO

from gisslip.run import Run

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("demo")]


@pytest.fixture(scope="module")
def demo_run(sample_run):
    return sample_run


def test_demo_writes_the_stable_outputs(demo_run):
    out, stdout = demo_run
    for name in ("training_table.csv", "table2.md", "table2.json", "run.json"):
        assert (out / name).exists(), name
    models = sorted(p.name for p in (out / "models").glob("*.json"))
    assert "two_expert_gts_resampling.json" in models and "single_no_resampling.json" in models
    t2 = json.loads((out / "table2.json").read_text())
    for model in ("single", "two_expert_themis", "two_expert_gts"):
        for mode in ("no_resampling", "resampling"):
            assert set(t2["rmse"][model][mode]) >= {"best_fit", "cv"}
    assert set(t2["thresholds"]) >= {"two_expert_themis", "two_expert_gts"}
    assert "Table II" in stdout and str(out / "table2.md") in stdout


def test_fitted_ti_is_within_15_percent_of_the_truth_for_90_percent_of_footprints(demo_run):
    out, _ = demo_run
    fits = pd.read_csv(out / "gts_fits.csv")
    err = np.abs(fits["ti"] / fits["ti_true"] - 1.0)
    assert np.mean(err <= 0.15) >= 0.90


def test_table2_keeps_the_papers_cv_ordering_and_the_gts_threshold(demo_run):
    out, _ = demo_run
    t2 = json.loads((out / "table2.json").read_text())
    truth = json.loads((REPO / "sample_data" / "truth.json").read_text())
    for mode in ("no_resampling", "resampling"):
        assert t2["rmse"]["two_expert_gts"][mode]["cv"] < t2["rmse"]["single"][mode]["cv"]
    learned = t2["thresholds"]["two_expert_gts"]["resampling"]
    assert learned == pytest.approx(truth["ti_threshold"], rel=0.15)


def test_training_table_is_the_nine_sites_of_table_i(demo_run):
    out, stdout = demo_run
    table = pd.read_csv(out / "training_table.csv")
    assert len(table) == 135 and table["site"].nunique() == 9
    assert "Moonlight Valley" in stdout  # reported as left out


def test_run_folder_reads_back(demo_run):
    out, _ = demo_run
    run = Run.open(out)
    scene = run.scene()
    assert "gts_footprints" in scene and np.isfinite(scene["gts_footprints"].data["ti"]).all()
    model = run.model()
    assert model.n_experts == 2 and 40 < model.ti_threshold_ < 100


def test_rerun_reuses_unchanged_steps(demo_run):
    out, _ = demo_run
    env = {**os.environ, "GISSLIP_PROGRESS": "0", "GISSLIP_CACHE": str(out.parent / "cache")}
    before = (out / "table2.json").read_bytes()
    proc = subprocess.run([sys.executable, "-m", "gisslip.cli", "demo", "--no-viewer", "--out", str(out)],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.count("reused") >= 4
    assert (out / "table2.json").read_bytes() == before
