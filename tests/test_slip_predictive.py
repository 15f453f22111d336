"""The predictive distribution with slope, TI and parameter uncertainty (gisslip.slip.predictive)."""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate
from scipy.optimize import brentq
from scipy.stats import norm

from gisslip.errors import InputError
from gisslip.slip import ClosedForm, MixtureOfExperts
from gisslip.slip.data import with_constraint_points
from gisslip.slip.predictive import crps_gaussian, crps_mixture, mixture_quantile, predictive

sys.path.insert(0, str(Path(__file__).parent))
from test_slip_synthetic import make_table  # noqa: E402


@pytest.fixture(scope="module")
def two():
    table = make_table(seed=1)
    a = with_constraint_points(table["slope_deg"], table["slip_pct"], table["ti_gts"])
    return MixtureOfExperts(n_experts=2, degree=3, uncertainty="none").fit(a.slope_deg, a.slip_pct, a.ti,
                                                                          a.sample_weight)


@pytest.fixture(scope="module")
def points():
    rng = np.random.default_rng(3)
    slope = rng.uniform(-22, 22, 400)
    ti = rng.uniform(10, 200, 400)
    return slope, ti


def _with_cov(cf: ClosedForm, seed: int = 0, scale: float = 1.0) -> ClosedForm:
    rng = np.random.default_rng(seed)
    k, nc = cf.coefficients.shape
    a = rng.normal(size=(k, nc, nc))
    g = rng.normal(size=(k, 2, 2)) * 0.3
    return dataclasses.replace(cf, coef_cov=scale * a @ a.transpose(0, 2, 1),
                               gate_cov=scale * g @ g.transpose(0, 2, 1))


def test_without_uncertainty_it_is_todays_mixture_bit_for_bit(two, points):
    slope, ti = points
    cf = two.closed_form()
    today = cf.evaluate(slope, ti, 12.0)
    p = predictive(cf, slope, 0.0, ti, 0.0)
    assert np.array_equal(p.mean, today.mean)
    assert np.array_equal(p.std, today.std)
    assert np.array_equal(p.p_exceed(12.0), today.p_exceed)
    assert np.all(p.spread_source == 0)


def test_single_expert_without_uncertainty_is_todays_mixture(points):
    table = make_table(seed=1)
    one = MixtureOfExperts(n_experts=1, degree=3, uncertainty="none").fit(table["slope_deg"], table["slip_pct"])
    slope, _ = points
    p = predictive(one, slope)
    today = one.closed_form().evaluate(slope, None, 5.0)
    assert np.array_equal(p.mean, today.mean) and np.array_equal(p.std, today.std)
    assert np.array_equal(p.p_exceed(5.0), today.p_exceed)


def test_slope_noise_matches_monte_carlo(two):
    # Delta method on the slope: the expert's variance grows by (d mu/dx)^2 sx^2.
    cf = two.closed_form()
    rng = np.random.default_rng(0)
    x0, sx, ti = 6.0, 0.8, 40.0
    draws = x0 + sx * rng.normal(size=400_000)
    mus = np.stack([m for m in two.expert_means(draws).T])
    p = predictive(cf, x0, sx, ti, 0.0)
    assert np.allclose(p.variances - cf.sigmas[:, None].reshape(-1) ** 2,
                       mus.var(axis=1), rtol=0.03)


def test_ti_noise_matches_monte_carlo_of_the_gate(two):
    # MacKay's probit approximation of E[softmax] for two experts, against sampling the TI.
    cf = two.closed_form()
    rng = np.random.default_rng(1)
    for t0 in (40.0, 70.0, 100.0):
        st = 15.0
        draws = t0 + st * rng.normal(size=400_000)
        mc = two.gate_probabilities(draws).mean(axis=0)
        p = predictive(cf, 5.0, 0.0, t0, st)
        assert np.allclose(p.weights, mc, atol=0.02)


def test_gate_covariance_matches_monte_carlo_of_the_relative_gate(two):
    # gate_cov[1] is the covariance of expert 1's gate relative to expert 0's.
    cf = two.closed_form()
    g = np.array([[0.0, 0.0], [0.0, 0.0]]), np.array([[0.3, 0.1], [0.1, 0.5]])
    cf = dataclasses.replace(cf, gate_cov=np.stack(g))
    rng = np.random.default_rng(4)
    d = (cf.gate_weights[1] - cf.gate_weights[0]) + rng.multivariate_normal([0, 0], g[1], size=400_000)
    for t0 in (30.0, 70.0, 120.0):
        z = (t0 - cf.ti_mean) / cf.ti_scale
        mc = np.mean(1.0 / (1.0 + np.exp(-(d[:, 0] * z + d[:, 1]))))
        assert abs(float(predictive(cf, 5.0, 0.0, t0, 0.0).weights[1]) - mc) < 0.02


def test_parameter_covariance_matches_monte_carlo_of_coefficients(two):
    cf = _with_cov(two.closed_form(), scale=0.5)
    rng = np.random.default_rng(2)
    x = np.array([-5.0, 3.0, 12.0])
    p = predictive(cf, x, 0.0, 50.0, 0.0)
    s = np.clip(x / cf.slope_scale_deg, -1, 1)
    phi = s[None, :] ** np.arange(cf.degree + 1)[:, None]
    for k in range(cf.n_experts):
        c = rng.multivariate_normal(cf.coefficients[k], cf.coef_cov[k], size=200_000)
        extra = (c @ phi).var(axis=0)
        assert np.allclose(p.variances[k] - cf.sigmas[k] ** 2, extra, rtol=0.03)


def test_uncertainty_only_widens_the_distribution(two, points):
    slope, ti = points
    cf = _with_cov(two.closed_form())
    base = predictive(cf, slope, 0.0, ti, 0.0, parameters=False)
    wide = predictive(cf, slope, 1.0, ti, 20.0)
    assert np.all(wide.variances >= base.variances)
    # Same gate (no TI noise), wider experts: a wider mixture. (Not always a wider 90 % interval:
    # a far minority expert's spread can pull the 95 % quantile in.)
    inside = np.abs(slope) < 12
    wider = predictive(dataclasses.replace(cf, gate_cov=None), slope[inside], 1.0, ti[inside], 0.0)
    narrow = predictive(cf, slope[inside], 0.0, ti[inside], 0.0, parameters=False)
    assert np.array_equal(wider.weights, narrow.weights)
    assert np.all(wider.std > narrow.std)


def test_quantiles_solve_the_mixture_cdf(two, points):
    slope, ti = points
    p = predictive(_with_cov(two.closed_form()), slope, 1.0, ti, 15.0)
    sds = np.sqrt(p.variances)
    for q in (0.05, 0.5, 0.95):
        got = mixture_quantile(p.weights, p.means, sds, q)
        for i in range(0, slope.size, 37):
            def cdf(y, i=i, q=q):
                return float(np.sum(p.weights[:, i] * norm.cdf((y - p.means[:, i]) / sds[:, i]))) - q
            want = brentq(cdf, -1e4, 1e4, xtol=1e-10)
            assert abs(got[i] - want) < 1e-6


def test_p_exceed_is_one_minus_cdf_at_the_quantile(two, points):
    slope, ti = points
    p = predictive(two, slope, 0.5, ti, 10.0)
    q = mixture_quantile(p.weights, p.means, np.sqrt(p.variances), 0.9)
    assert np.allclose(p.p_exceed(q), 0.1, atol=1e-9)


def test_crps_mixture_equals_the_integral_of_the_squared_cdf_error():
    w, mu, v = np.array([0.3, 0.7]), np.array([2.0, 10.0]), np.array([4.0, 9.0])
    for y in (-3.0, 5.0, 14.0):
        def sq(t, y=y):
            f = float(np.sum(w * norm.cdf((t - mu) / np.sqrt(v))))
            return (f - (t >= y)) ** 2
        want = integrate.quad(sq, -60, y, limit=200)[0] + integrate.quad(sq, y, 80, limit=200)[0]
        got = float(crps_mixture(w[:, None], mu[:, None], v[:, None], [y])[0])
        assert abs(got - want) < 1e-6


def test_crps_of_one_expert_is_the_gaussian_crps():
    y = np.linspace(-5, 5, 11)
    one = crps_mixture(np.ones((1, 11)), np.full((1, 11), 1.0), np.full((1, 11), 4.0), y)
    assert np.allclose(one, crps_gaussian(1.0, 2.0, y))


def test_spread_source_names_the_dominant_input(two):
    cf = two.closed_form()
    # A steep slope with a large slope sd: slope dominates; a mid TI with a large TI sd: TI.
    assert predictive(cf, 8.0, 6.0, 150.0, 0.0).spread_source == 2
    p = predictive(cf, 8.0, 0.0, float(two.ti_threshold_), 60.0)
    assert p.contributions[1] > 0
    big = _with_cov(cf, scale=1e4)
    assert predictive(big, 8.0, 0.0, 150.0, 0.0).spread_source == 3


def test_inputs_broadcast_and_refuse_negative_sd(two):
    p = predictive(two, np.zeros((3, 1)), 0.5, np.full((1, 4), 60.0), 5.0)
    assert p.mean.shape == (3, 4) and p.weights.shape == (2, 3, 4)
    assert p.quantile(0.05).shape == (3, 4) and p.spread_source.dtype == np.uint8
    with pytest.raises(InputError, match="slope_sd"):
        predictive(two, 1.0, -1.0, 50.0, 0.0)
    with pytest.raises(InputError, match="ti"):
        predictive(two, 1.0)


def test_closed_form_carries_covariances_of_the_right_shape(two):
    cf = two.closed_form()
    assert cf.coef_cov.shape == (2, 4, 4) and cf.gate_cov.shape == (2, 2, 2)
    with pytest.raises(ValueError, match="coef_cov"):
        dataclasses.replace(cf, coef_cov=np.zeros((2, 3, 3)))
    assert math.isfinite(float(np.sum(cf.to_dict()["coef_cov"])))


def _single_expert_data():
    rng = np.random.default_rng(0)
    x = np.linspace(0.0, 10.0, 50)
    return x, 2.0 * x + rng.normal(0.0, 2.8, x.size)


def test_single_expert_fit_is_a_stationary_point_of_its_objective():
    # Its coefficients are fitted at its own sigma (not at the start's, s_y): the penalised
    # objective's gradient in beta and in log sigma is zero at the fit. One conditional step
    # (the fit before) left the slope coefficient at 24 where the optimum is 38.6.
    from gisslip.slip.model import MixtureOfExperts

    x, y = _single_expert_data()
    m = MixtureOfExperts(n_experts=1, degree=1).fit(slope_deg=x, slip_pct=y)
    phi = np.stack([np.ones_like(x), x / m.slope_scale_deg_], axis=1)
    beta, sigma2 = m.coefficients_[0], float(m.sigmas_[0]) ** 2
    r = y - phi @ beta
    d = np.array([1.0 if m.penalize_intercept else 0.0, 1.0])
    g_beta = phi.T @ r / sigma2 - m.ridge * d * beta / m.slip_var_
    g_logs = float(np.sum(r * r) / sigma2 - r.size)
    scale = np.abs(phi).T @ np.abs(y) / sigma2
    assert np.all(np.abs(g_beta) <= 1e-9 * scale), g_beta
    assert abs(g_logs) <= 1e-9 * r.size
    assert m.converged_ and 2 < m.n_iter_ < 30 and np.all(np.diff(m.history_) >= -1e-9 * np.abs(m.history_[1:]))
    assert beta[1] == pytest.approx(38.62, abs=0.01)


def test_single_expert_covariance_is_the_inverse_of_its_joint_information():
    # At the stationary point the information in (beta, log sigma) is positive definite and
    # its inverse is the covariance (the ridge couples beta and sigma: b = 2 phi' r / sigma^2
    # = 2 ridge D beta / s_y^2, which moves the slope's variance by ~10 % from the
    # conditional, sigma-fixed one). It was once 7e5 for an intercept variance of ~0.5.
    from gisslip.slip.model import MixtureOfExperts

    x, y = _single_expert_data()
    m = MixtureOfExperts(n_experts=1, degree=1).fit(slope_deg=x, slip_pct=y)
    phi = np.stack([np.ones_like(x), x / m.slope_scale_deg_], axis=1)
    sigma2 = float(m.sigmas_[0]) ** 2
    r = y - phi @ m.coefficients_[0]
    d = np.array([1.0 if m.penalize_intercept else 0.0, 1.0])
    info = np.zeros((3, 3))
    info[:2, :2] = phi.T @ phi / sigma2 + np.diag(m.ridge * d / m.slip_var_)
    info[:2, 2] = info[2, :2] = 2.0 * phi.T @ r / sigma2
    info[2, 2] = 2.0 * r.size
    joint = np.linalg.inv(info)[:2, :2]
    np.testing.assert_allclose(m.closed_form().coef_cov[0], joint, rtol=1e-5)
    conditional = np.linalg.inv(info[:2, :2])
    assert m.coef_cov_[0, 1, 1] > 1.05 * conditional[1, 1]


def test_a_fit_against_its_monotone_constraint_gets_the_conditional_covariance():
    # Slip falling with slope: the monotone fit is held flat by its constraint, not at a
    # maximum of the unconstrained objective, and the joint information is indefinite there;
    # the covariance is then the conditional (sigma-fixed) ridge least-squares one, finite.
    from gisslip.slip.model import MixtureOfExperts

    rng = np.random.default_rng(0)
    x = np.linspace(0.0, 15.0, 60)
    y = 40.0 - 2.0 * x + rng.normal(0.0, 2.0, x.size)
    m = MixtureOfExperts(n_experts=1, degree=3).fit(slope_deg=x, slip_pct=y)
    phi = (x / m.slope_scale_deg_)[:, None] ** np.arange(4)
    d = np.ones(4)
    d[0] = 1.0 if m.penalize_intercept else 0.0
    r = y - phi @ m.coefficients_[0]
    sigma2 = float(m.sigmas_[0]) ** 2
    a = phi.T @ phi / sigma2 + np.diag(m.ridge * d / m.slip_var_)
    b = 2.0 * phi.T @ r / sigma2
    assert b @ np.linalg.solve(a, b) > 2.0 * x.size  # the joint information is indefinite
    np.testing.assert_allclose(m.coef_cov_[0], np.linalg.inv(a), rtol=1e-5)
