"""Training-table handling, leave-one-site-out CV, and the Table II report and command."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from gisslip.cli import main
from gisslip.errors import InputError, SchemaError
from gisslip.slip import MixtureOfExperts
from gisslip.slip.cv import best_fit, leave_one_site_out, loso_predictions, weighted_rmse
from gisslip.slip.data import (
    constraint_points,
    read_training_table,
    resample_rows,
    resample_weights,
    site_labels,
    validate_training_table,
    with_constraint_points,
)
from gisslip.slip.report import Figures, parse_model, table2, table2_report

sys.path.insert(0, str(Path(__file__).parent))  # the shared generator, whether or not tests/ is a package
from test_slip_synthetic import THRESHOLD, make_table  # noqa: E402

# its module fixtures are costly: one worker makes them once
pytestmark = pytest.mark.xdist_group("slip_report")

MODELS = ("single", "two_expert_themis", "two_expert_gts")


@pytest.fixture(scope="module")
def table():
    return make_table(seed=1)


# ------------------------------------------------------------------ validation
def test_validator_names_a_missing_column(table):
    with pytest.raises(SchemaError, match="ti_themis") as err:
        validate_training_table(table.drop(columns="ti_themis"), source="t.csv")
    assert err.value.field == "ti_themis" and err.value.source == "t.csv"


@pytest.mark.parametrize("column, value, match", [
    ("slip_pct", 130.0, r"slip in \[-100, 100\]"),
    ("slip_pct", -100.5, r"slip in \[-100, 100\]"),
    ("slope_deg", np.nan, "NaN in row 3"),
    ("ti_gts", np.nan, "NaN"),
    ("site", "", "site label"),
])
def test_validator_rejects_bad_values(table, column, value, match):
    bad = table.copy()
    bad.loc[3, column] = value
    with pytest.raises(InputError, match=match) as err:
        validate_training_table(bad)
    assert err.value.field == column


def test_validator_rejects_a_site_with_no_rows(table):
    cat = table.assign(site=pd.Categorical(table["site"], categories=[*table["site"].unique(), "Moonlight Valley"]))
    with pytest.raises(InputError, match="'Moonlight Valley' has no rows"):
        validate_training_table(cat)
    with pytest.raises(InputError, match="has no rows"):
        validate_training_table(table, sites=["Hidden Valley", "Nowhere"])


def test_read_training_table_reports_the_file(tmp_path, table):
    path = tmp_path / "t.csv"
    table.to_csv(path, index=False)
    assert len(read_training_table(path)) == 135
    with pytest.raises(InputError, match="no such file"):
        read_training_table(tmp_path / "missing.csv")


# ------------------------------------------------------------------ resampling and constraint points
def test_resampling_gives_every_site_the_same_total_weight(table):
    site = site_labels(table)
    w = resample_weights(site)
    totals = pd.Series(w).groupby(site).sum()
    np.testing.assert_allclose(totals, 50.0)  # the largest site (Hidden Valley) has 50 rows
    assert resample_weights(site).tolist() == w.tolist()  # deterministic


def test_resampled_rows_fit_like_resampling_weights():
    # Counts that divide the largest (4, 8, 16): rows and weights are the same data set.
    t = make_table(seed=3)
    t = t[t["site"].isin(["Moosilauke Valley", "Logans Pass 983", "Ripple Crossing 606", "Artists Drive"])]
    t = pd.concat([t[t["site"] != "Ripple Crossing 606"],
                   t[t["site"] == "Ripple Crossing 606"].iloc[:16]]).reset_index(drop=True)
    t = pd.concat([t[t["site"] != "Artists Drive"], t[t["site"] == "Artists Drive"].iloc[:8]]).reset_index(drop=True)
    rows = resample_rows(t, random_state=0)
    assert rows.groupby("site").size().eq(16).all()
    w = resample_weights(site_labels(t))
    a = MixtureOfExperts(n_experts=1).fit(t["slope_deg"], t["slip_pct"], sample_weight=w)
    b = MixtureOfExperts(n_experts=1).fit(rows["slope_deg"], rows["slip_pct"])
    np.testing.assert_allclose(a.coefficients_, b.coefficients_, rtol=1e-9)
    np.testing.assert_allclose(a.sigmas_, b.sigmas_, rtol=1e-9)


def test_resampled_rows_are_seeded_when_counts_do_not_divide(table):
    a, b = resample_rows(table, random_state=4), resample_rows(table, random_state=4)
    assert a.index.tolist() == b.index.tolist()
    assert a.groupby("site").size().eq(50).all()


def test_constraint_points_sit_at_the_table_ti_extremes(table):
    ti = table["ti_gts"].to_numpy()
    arrays = with_constraint_points(table["slope_deg"], table["slip_pct"], ti)
    syn = arrays.synthetic
    assert syn.sum() == 4 and not syn[:-4].any()
    np.testing.assert_array_equal(arrays.slope_deg[syn], [18, 18, -18, -18])
    np.testing.assert_array_equal(arrays.slip_pct[syn], [100, 100, -100, -100])
    np.testing.assert_array_equal(arrays.ti[syn], [ti.min(), ti.max(), ti.min(), ti.max()])
    assert constraint_points(18.0)[2] is None


def test_constraint_points_are_trained_on_but_never_scored(table):
    x, y, t = table["slope_deg"], table["slip_pct"], table["ti_gts"]
    fit = best_fit(MixtureOfExperts(), x, y, t)
    assert fit.model.n_train_ == 139
    assert fit.rmse == pytest.approx(weighted_rmse(y, fit.model.predict(x, t)), rel=1e-12)


# ------------------------------------------------------------------ cross validation
def test_leave_one_site_out_predicts_each_site_from_the_others(table):
    x, y, t, site = table["slope_deg"], table["slip_pct"], table["ti_gts"], site_labels(table)
    model = MixtureOfExperts()
    pred = loso_predictions(model, x, y, t, site)
    assert not hasattr(model, "coefficients_")  # cloned, not fitted in place
    left_out = site == "Artists Drive"
    keep = ~left_out
    a = with_constraint_points(x[keep], y[keep], t[keep])
    manual = MixtureOfExperts().fit(a.slope_deg, a.slip_pct, a.ti).predict(x[left_out], t[left_out])
    np.testing.assert_array_equal(pred[left_out], manual)
    w = resample_weights(site)
    assert leave_one_site_out(model, x, y, t, site, w) == pytest.approx(
        weighted_rmse(y, loso_predictions(model, x, y, t, site, w), w))


def test_leave_one_site_out_needs_two_sites(table):
    with pytest.raises(InputError, match="at least two sites"):
        leave_one_site_out(MixtureOfExperts(n_experts=1), [1.0] * 10, [5.0] * 10, None, ["a"] * 10)


# ------------------------------------------------------------------ Table II
@pytest.fixture(scope="module")
def report(table, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    return table2_report(table, out, max_experts=3), out


def test_table2_reproduces_the_paper_ordering(report):
    rmse = report[0].rmse
    for mode in ("no_resampling", "resampling"):
        for metric in ("best_fit", "cv"):
            assert rmse["two_expert_gts"][mode][metric] < rmse["single"][mode][metric]
            assert rmse["two_expert_themis"][mode][metric] < rmse["single"][mode][metric]
        # As in the paper: GTS separates the sands better than THEMIS in cross validation.
        assert rmse["two_expert_gts"][mode]["cv"] < rmse["two_expert_themis"][mode]["cv"]
        assert rmse["single"][mode]["best_fit"] < rmse["single"][mode]["cv"]  # CV is harder, as in the paper
    thr = report[0].thresholds
    assert abs(thr["two_expert_gts"]["resampling"] - THRESHOLD) / THRESHOLD < 0.15
    assert thr["single"] == {"no_resampling": None, "resampling": None}


def test_table2_json_has_the_stable_shape(report):
    doc = json.loads((report[1] / "table2.json").read_text())
    assert set(doc) >= {"rmse", "thresholds"}
    assert set(doc["rmse"]) == set(doc["thresholds"]) == set(MODELS)
    for model in MODELS:
        assert set(doc["rmse"][model]) == set(doc["thresholds"][model]) == {"no_resampling", "resampling"}
        for mode in ("no_resampling", "resampling"):
            assert set(doc["rmse"][model][mode]) == {"best_fit", "cv"}
            assert all(isinstance(v, float) for v in doc["rmse"][model][mode].values())
    assert doc["model_selection"]["best_by_bic"]["ti_gts"]["resampling"] == 2
    for model in MODELS:
        for mode in ("no_resampling", "resampling"):
            crps = doc["crps"][model][mode]
            assert set(crps) == {"best_fit", "cv"} and 0 < crps["best_fit"] < crps["cv"]
            # CRPS <= mean absolute error <= RMSE for any forecast; here well below the RMSE
            assert crps["cv"] < doc["rmse"][model][mode]["cv"]
            assert 0 <= doc["calibration"][model][mode]["ece"] <= 1


def test_report_writes_markdown_models_and_figures(report, table):
    out = report[1]
    md = (out / "table2.md").read_text()
    assert "| Two-Expert GTS |" in md and "Single Expert (Slope Only)" in md
    for model in MODELS:
        for mode in ("no_resampling", "resampling"):
            loaded = MixtureOfExperts.load(out / "models" / f"{model}_{mode}.json")
            ti = None if model == "single" else table["ti_gts" if model.endswith("gts") else "ti_themis"]
            np.testing.assert_array_equal(loaded.predict(table["slope_deg"], ti),
                                          report[0].models[(model, mode)].predict(table["slope_deg"], ti))
    assert "| No resampling: CRPS CV |" in md and "| ECE |" in md
    for fig in ("fig7_slip_vs_slope.png", "fig8_experts.png", "fig_reliability.png"):
        assert (out / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_figures_drawn_in_one_worker_replace_the_earlier_ones_with_the_same_bytes(report, table, tmp_path):
    result, out = report
    for _, name in Figures.FILES:  # an earlier fit's figures
        (tmp_path / name).write_bytes(b"earlier")
    with Figures.start(table, result, tmp_path, workers=1) as figures:
        paths = figures.wait()
    assert set(paths) == {"fig7", "fig8", "fig_reliability"}
    for _, name in Figures.FILES:
        assert (tmp_path / name).read_bytes() == (out / name).read_bytes()  # drawn by table2_report's two workers
    assert Figures.always(tmp_path) == [tmp_path / "fig7_slip_vs_slope.png", tmp_path / "fig_reliability.png"]


def test_any_number_of_experts_is_a_model_name(table):
    assert parse_model("three_expert_gts").n_experts == 3
    with pytest.raises(InputError, match="expert"):
        parse_model("two_experts_gts")
    result = table2(table, models=["single", "3_expert_gts"], max_experts=None)
    assert set(result.rmse) == {"single", "3_expert_gts"}
    assert result.thresholds["3_expert_gts"]["resampling"] is None


def test_slip_report_command(tmp_path, table, capsys):
    path = tmp_path / "t.csv"
    table.to_csv(path, index=False)
    assert main(["slip-report", str(path), "-o", str(tmp_path / "out"), "--no-plots", "--max-experts", "0"]) == 0
    assert "two_expert_gts" in capsys.readouterr().out
    assert (tmp_path / "out" / "table2.json").exists()
    bad = table.copy()
    bad.loc[0, "slip_pct"] = 150.0
    bad.to_csv(path, index=False)
    assert main(["slip-report", str(path), "-o", str(tmp_path / "out2")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "slip_pct" in err and str(path) in err
