"""Parameter uncertainty (Laplace, site bootstrap, between-site variance) and measured calibration (issue 24)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.stats import norm

from gisslip.slip import MixtureOfExperts
from gisslip.slip.bootstrap import site_bootstrap
from gisslip.slip.calibration import (
    batch_ece,
    calibrated_eces,
    intra_site_correlation,
    loso_predictive,
    loso_site_variance,
    reliability,
    scores,
    site_bootstrap_ece,
    site_variance,
    with_site_variance,
)
from gisslip.slip.data import read_training_table, resample_weights, site_labels, with_constraint_points
from gisslip.slip.predictive import Predictive, predictive
from gisslip.slip.report import table2
from gisslip.slip.simulate import simulate_training_table

SAMPLE = Path(__file__).parent / "data" / "slip" / "sample_training_table.csv"


# ------------------------------------------------------------------ Laplace approximation
def test_laplace_of_a_linear_gaussian_model_is_the_least_squares_covariance():
    rng = np.random.default_rng(0)
    x = rng.uniform(-10, 15, 300)
    y = 2 + 0.8 * x + rng.normal(0, 3, 300)
    m = MixtureOfExperts(n_experts=1, degree=2, ridge=0.0, monotone=False).fit(x, y)
    phi = np.clip(x / 18, -1, 1)[:, None] ** np.arange(3)
    want = m.sigmas_[0] ** 2 * np.linalg.inv(phi.T @ phi)
    np.testing.assert_allclose(m.coef_cov_[0], want, rtol=1e-4)
    assert m.parameter_uncertainty_ == "laplace" and not np.any(m.gate_cov_)


def test_laplace_matches_the_spread_of_refits_of_a_two_expert_truth():
    # Data drawn again and again from one two-expert model: the fits' spread is what the
    # Laplace approximation of one fit claims (within the Monte Carlo error of 40 refits).
    def draw(seed):
        rng = np.random.default_rng(seed)
        ti = rng.uniform(20, 150, 400)
        x = rng.uniform(-2, 15, 400)
        p_loose = 1 / (1 + np.exp((ti - 70) / 8))
        loose = rng.random(400) < p_loose
        y = np.where(loose, 8 + 4 * x, 2 + 1 * x) + rng.normal(0, np.where(loose, 4, 2))
        return x, y, ti

    params = dict(n_experts=2, degree=1, ridge=0.0, monotone=False)
    coefs, gates = [], []
    for seed in range(40):
        m = MixtureOfExperts(**params).fit(*draw(seed))
        coefs.append(m.coefficients_)
        gates.append(m.gate_weights_[1] - m.gate_weights_[0])
    m = MixtureOfExperts(**params).fit(*draw(99))
    ratio_coef = np.std(coefs, axis=0) / np.sqrt(np.diagonal(m.coef_cov_, axis1=1, axis2=2))
    ratio_gate = np.std(gates, axis=0) / np.sqrt(np.diag(m.gate_cov_[1]))
    assert np.all((ratio_coef > 0.7) & (ratio_coef < 1.4)), ratio_coef
    assert np.all((ratio_gate > 0.6) & (ratio_gate < 1.6)), ratio_gate
    assert not np.any(m.gate_cov_[0])


def test_uncertainty_none_gives_todays_model_exactly():
    t = simulate_training_table(seed=3)
    a = with_constraint_points(t["slope_deg"], t["slip_pct"], t["ti_gts"])
    lap = MixtureOfExperts().fit(a.slope_deg, a.slip_pct, a.ti)
    none = MixtureOfExperts(uncertainty="none").fit(a.slope_deg, a.slip_pct, a.ti)
    np.testing.assert_array_equal(lap.coefficients_, none.coefficients_)
    assert not np.any(none.coef_cov_) and none.parameter_uncertainty_ == "none"
    assert np.all(np.linalg.eigvalsh(lap.coef_cov_) > 0)


# ------------------------------------------------------------------ persistence
def test_a_reloaded_model_gives_identical_predictive_output(tmp_path):
    t = simulate_training_table(seed=4)
    a = with_constraint_points(t["slope_deg"], t["slip_pct"], t["ti_gts"])
    m = MixtureOfExperts().fit(a.slope_deg, a.slip_pct, a.ti).set_site_variance(12.5)
    m.save(tmp_path / "m.json")
    back = MixtureOfExperts.load(tmp_path / "m.json")
    assert back.site_var_ == 12.5 and back.parameter_uncertainty_ == "laplace"
    x, ti = np.linspace(-5, 20, 50), np.linspace(10, 200, 50)
    p, q = predictive(m, x, 0.7, ti, 9.0), predictive(back, x, 0.7, ti, 9.0)
    for name in ("mean", "std", "weights", "variances", "contributions"):
        np.testing.assert_array_equal(getattr(p, name), getattr(q, name))
    np.testing.assert_array_equal(p.quantile(0.05), q.quantile(0.05))
    np.testing.assert_array_equal(p.p_exceed(20.0), q.p_exceed(20.0))
    assert back.closed_form() == m.closed_form()


def test_a_document_without_covariances_loads_as_exact_parameters(tmp_path):
    t = simulate_training_table(seed=4)
    m = MixtureOfExperts(n_experts=1).fit(t["slope_deg"], t["slip_pct"])
    doc = m.to_dict()
    for key in ("coef_cov", "gate_cov", "parameter_uncertainty", "site_var"):
        del doc["fitted"][key]
    back = MixtureOfExperts.from_dict(doc)
    assert not np.any(back.coef_cov_) and back.parameter_uncertainty_ == "none" and back.site_var_ == 0.0
    bad = m.to_dict()
    bad["fitted"]["coef_cov"] = [[[1.0]]]
    with pytest.raises(Exception, match="fitted.coef_cov"):
        MixtureOfExperts.from_dict(bad)


def test_site_variance_adds_to_every_experts_variance():
    t = simulate_training_table(seed=5)
    a = with_constraint_points(t["slope_deg"], t["slip_pct"], t["ti_gts"])
    m = MixtureOfExperts().fit(a.slope_deg, a.slip_pct, a.ti)
    before = predictive(m, [2.0, 9.0], 0.0, [40.0, 120.0], 0.0)
    after = predictive(m.set_site_variance(25.0), [2.0, 9.0], 0.0, [40.0, 120.0], 0.0)
    np.testing.assert_allclose(after.variances - before.variances, 25.0, rtol=1e-12)
    assert np.all(after.spread_source == 3) or np.all(after.contributions[3] > before.contributions[3])


# ------------------------------------------------------------------ site bootstrap
def test_site_bootstrap_gives_covariances_in_the_closed_form_basis():
    t = simulate_training_table(seed=6)
    m = MixtureOfExperts(degree=3)
    cov = site_bootstrap(m, t["slope_deg"], t["slip_pct"], t["ti_gts"], site_labels(t), n_boot=12)
    assert cov.coef_cov.shape == (2, 4, 4) and cov.gate_cov.shape == (2, 2, 2)
    assert np.all(np.diagonal(cov.coef_cov, axis1=1, axis2=2) > 0) and not np.any(cov.gate_cov[0])
    np.testing.assert_allclose(cov.coef_cov, cov.coef_cov.transpose(0, 2, 1))


# ------------------------------------------------------------------ reliability and ECE
def test_ece_of_a_perfect_forecast_is_small_and_of_a_wrong_one_large():
    rng = np.random.default_rng(0)
    p = rng.random(20_000)
    assert reliability(p, rng.random(p.size) < p).ece < 0.01
    assert reliability(p, rng.random(p.size) < p ** 3).ece > 0.15
    r = reliability([0.05, 0.15, 0.15], [0, 1, 0])
    np.testing.assert_allclose(r.freq[[0, 1]], [0.0, 0.5])
    assert r.weight.sum() == 3


def test_batch_ece_is_the_reliability_diagrams_ece_row_by_row():
    rng = np.random.default_rng(1)
    p = rng.random(300)
    hits = rng.random((4, 300)) < p
    w = rng.uniform(0.5, 3.0, (4, 300))
    for got, o, ww in ((batch_ece(p, hits, w), hits, w), (batch_ece(p, hits, w[0]), hits, [w[0]] * 4),
                       (batch_ece(p, hits[0], w), [hits[0]] * 4, w)):
        np.testing.assert_allclose(got, [reliability(p, o[i], ww[i]).ece for i in range(4)], rtol=1e-12)


def _gaussian_rows(n_sites, per_site, rho, seed=0):
    """N(0, 1) forecasts of slips that share a site term (intra-site correlation rho)."""
    rng = np.random.default_rng(seed)
    site = np.repeat(np.arange(n_sites), per_site)
    y = np.sqrt(rho) * rng.standard_normal(n_sites)[site] + np.sqrt(1 - rho) * rng.standard_normal(site.size)
    one = np.ones((1, site.size))
    pred = Predictive(one, 0 * one, one, np.zeros(site.size), np.ones(site.size), np.zeros((4, site.size)),
                      (-100.0, 100.0))
    return pred, y, site


def test_intra_site_correlation_recovers_the_shared_part_of_the_errors():
    for rho in (0.0, 0.5, 0.9):
        pred, y, site = _gaussian_rows(200, 10, rho)
        assert intra_site_correlation(pred, y, site) == pytest.approx(rho, abs=0.06)


def test_calibrated_draws_are_calibrated_and_noisier_when_sites_share_their_error():
    pred, _, site = _gaussian_rows(9, 15, 0.0)
    pred = Predictive(pred.weights, pred.means + np.linspace(-2, 2, site.size), pred.variances, pred.mean,
                      pred.std, pred.contributions, pred.slip_bounds_pct)
    lims = (-1.0, 0.0, 1.0)
    ind = calibrated_eces(pred, lims, n_draws=400)
    cor = calibrated_eces(pred, lims, site=site, rho=0.9, n_draws=400)
    assert 0.02 < ind.mean() < 0.08 and cor.mean() > 1.5 * ind.mean()
    # the draws are calibrated: with many rows their ECE vanishes, correlated or not
    big, _, big_site = _gaussian_rows(400, 10, 0.0)
    assert calibrated_eces(big, (0.0, 1.0), n_draws=20).mean() < 0.015
    assert calibrated_eces(big, (0.0, 1.0), site=big_site, rho=0.5, n_draws=20).mean() < 0.03


def test_site_bootstrap_ece_reweights_the_drawn_sites():
    pred, y, site = _gaussian_rows(5, 6, 0.3)
    lims = (-0.5, 0.5)
    got = site_bootstrap_ece(pred, y, lims, site, n_boot=3, random_state=7)
    draws = np.random.default_rng(7).integers(0, 5, (3, 5))
    probs = np.concatenate([pred.p_exceed(v) for v in lims])
    hits = np.concatenate([y > v for v in lims])
    for i in range(3):
        w = np.tile(np.bincount(draws[i], minlength=5)[site].astype(float), 2)
        assert got[i] == pytest.approx(reliability(probs, hits, w).ece, rel=1e-12)


def test_site_variance_by_log_score_sees_the_mixtures_shape_the_moment_does_not():
    # Two equally likely experts at -10 and +10 %, sd 2 each, and slips that fall between them
    # (N(0, 1)): their squared residuals (~1) are far below the mixture's variance (104), so the
    # moment estimate is 0, yet the forecast puts no mass where the slips are. The held-out
    # likelihood widens each expert until it does (4 + tau^2 ~ E (y - 10)^2 = 101).
    rng = np.random.default_rng(0)
    n = 400
    y = rng.normal(0.0, 1.0, n)
    means = np.stack([np.full(n, -10.0), np.full(n, 10.0)])
    pred = Predictive(np.full((2, n), 0.5), means, np.full((2, n), 4.0), np.zeros(n), np.full(n, np.sqrt(104.0)),
                      np.zeros((4, n)), (-100.0, 100.0))
    t = np.linspace(85.0, 115.0, 3001)[:, None]
    loglik = np.log(0.5 * norm.pdf(y, -10.0, np.sqrt(4.0 + t)) + 0.5 * norm.pdf(y, 10.0, np.sqrt(4.0 + t))).sum(1)
    assert site_variance(pred, y) == pytest.approx(float(t[np.argmax(loglik), 0]), abs=0.02)
    assert site_variance(pred, y, method="moment") == 0.0
    # and where the mixture is a single Gaussian both estimate the same excess variance
    one = Predictive(np.ones((1, n)), np.zeros((1, n)), np.ones((1, n)), np.zeros(n), np.ones(n), np.zeros((4, n)),
                     (-100.0, 100.0))
    wide = 3.0 * y
    assert site_variance(one, wide) == pytest.approx(site_variance(one, wide, method="moment"), rel=1e-4)
    with pytest.raises(Exception, match="log_score"):
        site_variance(pred, y, method="ml")


def test_generator_loso_is_calibrated_and_two_experts_beat_one_in_crps():
    # Known truth, known noise (slope 0.5 deg, TI 10 %, slip 6 % / 3 %), 4 x Table I's drives.
    t = simulate_training_table(seed=0, scale_counts=4)
    site = site_labels(t)
    out = {}
    for k, col in ((1, None), (2, "ti_gts")):
        _, pred = loso_predictive(MixtureOfExperts(n_experts=k), t["slope_deg"], t["slip_pct"],
                                  None if col is None else t[col], site, slope_sd=t["slope_sd"],
                                  ti_sd=t["ti_gts_sd"])
        pred = with_site_variance(pred, loso_site_variance(pred, t["slip_pct"], site))
        out[k] = scores(pred, t["slip_pct"])
    assert out[2]["ece"] <= 0.05, out[2]
    assert 0.85 <= out[2]["coverage_90"] <= 0.97
    assert out[2]["crps"] < 0.5 * out[1]["crps"]


@pytest.fixture(scope="module")
def sample_table2():
    table = read_training_table(SAMPLE)
    return table, table2(table, models=["single", "two_expert_gts"], max_experts=None, show_progress=False)


def test_on_the_sample_the_uncertainty_aware_two_expert_model_beats_slope_only_in_crps(sample_table2):
    _, result = sample_table2
    for mode in ("no_resampling", "resampling"):
        assert result.crps["two_expert_gts"][mode]["cv"] < 0.85 * result.crps["single"][mode]["cv"]
    # the figures docs/slip.md quotes
    assert result.crps["single"]["no_resampling"]["cv"] == pytest.approx(18.56, abs=0.01)
    assert result.crps["two_expert_gts"]["no_resampling"]["cv"] == pytest.approx(14.95, abs=0.01)
    assert result.crps["two_expert_gts"]["resampling"]["cv"] == pytest.approx(12.27, abs=0.01)
    doc = json.loads(json.dumps(result.to_json_dict()))
    cal = doc["calibration"]["two_expert_gts"]["resampling"]
    assert set(cal) == {"ece", "ece_interval_95", "calibrated_independent", "calibrated_site_correlated",
                        "coverage_90", "site_sd_pct", "limits_pct"}
    # The ECE beside its noise floor: calibrated independent drives of this layout score ~0.06
    # (95 % at ~0.09), above the goal's 0.05; the resampled two-expert model is within it.
    ind, cor = cal["calibrated_independent"], cal["calibrated_site_correlated"]
    assert cal["ece"] == pytest.approx(0.062, abs=0.001)
    assert 0.05 < ind["mean"] < ind["q95"] < 0.1 and ind["p_value"] > 0.1
    assert 0.8 < cor["rho"] < 0.95 and cor["mean"] > ind["mean"] and cor["p_value"] > ind["p_value"]
    lo, hi = cal["ece_interval_95"]
    assert lo < hi and lo < 0.1 < hi
    # without resampling Hidden Valley's 50 drives carry the ECE: not calibrated for independent drives
    assert doc["calibration"]["two_expert_gts"]["no_resampling"]["calibrated_independent"]["p_value"] < 0.01


def test_the_sample_table_joins_the_footprints_ti_sd(sample_table2):
    table, _ = sample_table2
    assert (table["ti_gts_sd"] > 0).all()
    # Against the sample generator's footprint truth the intervals are wide (issue 24): errors
    # are a fraction of the stated sd, so the TI source barely moves the CRPS.
    z = np.abs(table["ti_gts"] - table["ti_gts_true"]) / table["ti_gts_sd"]
    assert float(np.median(z)) < 0.5
    w = resample_weights(site_labels(table))
    _, with_sd = loso_predictive(MixtureOfExperts(), table["slope_deg"], table["slip_pct"], table["ti_gts"],
                                 site_labels(table), w, ti_sd=table["ti_gts_sd"])
    assert pd.Series(with_sd.contributions[1]).max() > 0
