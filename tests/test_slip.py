"""MixtureOfExperts: recovery of a known truth, constraints, EM, closed form, persistence."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize, nnls
from scipy.stats import norm

from gisslip.errors import FitError, InputError, SchemaError
from gisslip.slip import ClosedForm, MixtureOfExperts
from gisslip.slip._qp import MonotoneRidgeQP, derivative_matrix, slope_basis
from gisslip.slip.cv import leave_one_site_out
from gisslip.slip.data import site_labels, with_constraint_points

sys.path.insert(0, str(Path(__file__).parent))  # the shared generator, whether or not tests/ is a package
from test_slip_synthetic import THRESHOLD, make_table  # noqa: E402


def _fit(table, n_experts=2, column="ti_gts", **params):
    a = with_constraint_points(table["slope_deg"], table["slip_pct"],
                               table[column] if n_experts > 1 else None)
    return MixtureOfExperts(n_experts=n_experts, **params).fit(a.slope_deg, a.slip_pct, a.ti, a.sample_weight)


@pytest.fixture(scope="module")
def table():
    return make_table(seed=1)


@pytest.fixture(scope="module")
def two(table):
    return _fit(table)


# ------------------------------------------------------------------ known truth
def test_threshold_recovered_within_10_percent():
    # Per-row TI spread wide enough that rows of both classes sit near the true threshold.
    model = _fit(make_table(seed=2, ti_spread=0.3))
    assert abs(model.ti_threshold_ - THRESHOLD) / THRESHOLD < 0.10


def test_two_experts_beat_single_expert_in_leave_one_site_out_cv(table):
    x, y, t, site = table["slope_deg"], table["slip_pct"], table["ti_gts"], site_labels(table)
    single = leave_one_site_out(MixtureOfExperts(n_experts=1), x, y, None, site)
    two = leave_one_site_out(MixtureOfExperts(n_experts=2), x, y, t, site)
    assert two < 0.8 * single


def test_low_ti_expert_is_the_loose_sand(two):
    slopes = np.linspace(0, 10, 11)
    means = two.expert_means(slopes)
    assert np.all(means[1:, 0] > means[1:, 1])  # expert 0 (lowest TI) slips more


def test_predictions_stay_within_slip_bounds(two):
    slope = np.linspace(-90, 90, 721)
    for ti in (0.0, 50.0, 1e4):
        mean = two.predict(slope, ti)
        assert mean.min() >= -100 and mean.max() <= 100
    assert two.predict(90.0, 10.0) == two.predict(18.0, 10.0)  # held at the constraint end


def test_gate_is_monotone_in_ti(two):
    ti = np.linspace(-50, 500, 2001)
    pi = two.gate_probabilities(ti)
    np.testing.assert_allclose(pi.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    assert np.all(np.diff(pi[:, 0]) <= 0) and np.all(np.diff(pi[:, 1]) >= 0)
    np.testing.assert_allclose(two.gate_probabilities(two.ti_threshold_), [0.5, 0.5], atol=1e-9)


def test_refit_with_fixed_seed_gives_identical_numbers(table):
    a, b = _fit(table, random_state=7), _fit(table, random_state=7)
    for name in ("coefficients_", "sigmas_", "gate_weights_", "history_"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.ti_threshold_ == b.ti_threshold_


def test_sample_weight_two_equals_repeating_rows(table):
    x, y, t = (table[c].to_numpy() for c in ("slope_deg", "slip_pct", "ti_gts"))
    w = np.where(np.arange(x.size) % 3 == 0, 2.0, 1.0)
    rep = np.repeat(np.arange(x.size), w.astype(int))
    a = MixtureOfExperts().fit(x, y, t, w)
    b = MixtureOfExperts().fit(x[rep], y[rep], t[rep])
    # Same optimum; the random initial soft responsibilities differ in length, so compare
    # the fitted numbers to solver precision rather than bit for bit.
    np.testing.assert_allclose(a.predict(x, t), b.predict(x, t), atol=1e-5)


# ------------------------------------------------------------------ monotone QP
def test_experts_never_decrease_with_slope_on_a_dense_grid():
    # Data that fall with slope force the constraint to bind.
    rng = np.random.default_rng(3)
    x = rng.uniform(-5, 15, 120)
    y = np.clip(30 - 2.0 * x + 0.15 * x**2 + rng.normal(0, 3, x.size), -100, 100)
    model = MixtureOfExperts(n_experts=1).fit(x, y)
    grid = np.linspace(-18, 18, 20001)
    # Between the 201 constraint points the quartic derivative may dip by ~1e-5 %/deg.
    slope = np.gradient(model.predict(grid), grid)
    assert slope.min() >= -1e-4
    dense = derivative_matrix(grid / 18.0, model.degree) @ model.coefficients_[0] / 18.0
    assert dense.min() >= -1e-4
    assert dense.min() < 1e-2  # the constraint binds: without it the fit would fall
    # Beyond +/-slope_max the curve is held at its end values, so it never turns back.
    far = model.predict(np.linspace(-90, 90, 1001))
    assert np.diff(far).min() >= -1e-5


def _random_qp(seed):
    rng = np.random.default_rng(seed)
    s = rng.uniform(-1, 1, 80)
    y = 20 - 35 * s + 25 * s**3 + rng.normal(0, 4, s.size)   # wants to decrease somewhere
    u = rng.uniform(0.1, 2.0, s.size)
    phi = slope_basis(s, 5)
    g = (phi * u[:, None]).T @ phi + np.diag([0, 1, 1, 1, 1, 1.0])
    r = (phi * u[:, None]).T @ y
    return g, r


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_qp_solution_satisfies_kkt_conditions(seed):
    g, r = _random_qp(seed)
    qp = MonotoneRidgeQP(5, 201)
    sol = qp.solve(g, r)
    assert sol.solver == "osqp"
    a = qp.A
    beta, mu = sol.beta, sol.mu
    scale = np.abs(r).max()
    # Primal feasibility, dual feasibility, complementary slackness, stationarity.
    assert (a @ beta).min() >= -1e-9 * scale
    assert mu.min() >= 0
    assert np.abs(mu * (a @ beta)).max() <= 1e-8 * scale
    np.testing.assert_allclose(g @ beta - r - a.T @ mu, 0, atol=1e-7 * scale)
    # Independent multipliers: NNLS over the active rows must also close stationarity.
    active = (a @ beta) <= 1e-7 * scale
    lam, resid = nnls(a[active].T, g @ beta - r)
    assert resid <= 1e-6 * scale
    # Independent solver: SLSQP cannot find a better feasible point.
    f = lambda b: 0.5 * b @ g @ b - r @ b  # noqa: E731
    ref = minimize(f, np.zeros(6), jac=lambda b: g @ b - r, method="SLSQP",
                   constraints=[{"type": "ineq", "fun": lambda b: a @ b, "jac": lambda b: a}],
                   options={"ftol": 1e-15, "maxiter": 1000})
    assert f(beta) <= ref.fun + 1e-9 * abs(ref.fun)
    np.testing.assert_allclose(beta, ref.x, atol=1e-5 * np.abs(ref.x).max())


def test_qp_returns_ridge_solution_when_no_constraint_binds():
    rng = np.random.default_rng(0)
    s = rng.uniform(-1, 1, 50)
    phi = slope_basis(s, 5)
    g = phi.T @ phi + np.eye(6)
    r = phi.T @ (10 + 20 * s + rng.normal(0, 1, s.size))
    sol = MonotoneRidgeQP(5).solve(g, r)
    assert sol.solver == "unconstrained" and not sol.mu.any()
    np.testing.assert_allclose(sol.beta, np.linalg.solve(g, r), rtol=1e-12)


# ------------------------------------------------------------------ EM
@pytest.mark.parametrize("k", [2, 3])
def test_penalised_objective_never_decreases(table, k):
    model = _fit(table, n_experts=k, init_iter=None, tol=1e-9, max_iter=400)
    h = model.history_
    assert h.size > 3
    assert np.all(np.diff(h) >= -1e-9 * np.abs(h[:-1]))
    assert model.objective_ == pytest.approx(h[-1], rel=1e-12)


def test_best_initialisation_is_kept(two):
    assert two.objective_ >= np.max(two.init_objectives_) - 1e-9 * abs(two.objective_)


def test_sigma_floor_holds():
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 10, 40)
    model = MixtureOfExperts(n_experts=1, sigma_min=2.0, ridge=0.0).fit(x, 5 + 2 * x)  # noise-free
    assert model.sigmas_[0] == 2.0


def test_single_expert_is_slope_only(table):
    x, y = table["slope_deg"], table["slip_pct"]
    a = MixtureOfExperts(n_experts=1).fit(x, y)
    b = MixtureOfExperts(n_experts=1).fit(x, y, table["ti_gts"])
    np.testing.assert_array_equal(a.coefficients_, b.coefficients_)
    np.testing.assert_array_equal(a.predict([1.0, 5.0]), a.predict([1.0, 5.0], [10.0, 900.0]))
    assert math.isnan(a.ti_threshold_)


# ------------------------------------------------------------------ predictions and closed form
def test_predict_dist_is_the_mixture_mean_and_std(two):
    x, t = np.array([0.0, 4.0, 9.0]), np.array([30.0, 70.0, 120.0])
    pi = two.gate_probabilities(t)
    mu = two.expert_means(x)
    m = (pi * mu).sum(1)
    var = (pi * (two.sigmas_**2 + mu**2)).sum(1) - m**2
    mean, std = two.predict_dist(x, t)
    np.testing.assert_allclose(mean, np.clip(m, -100, 100), rtol=1e-12)
    np.testing.assert_allclose(std, np.sqrt(var), rtol=1e-9)


def test_prob_exceeds_is_the_mixture_tail(two):
    x, t = np.array([2.0, 6.0]), np.array([40.0, 100.0])
    pi, mu = two.gate_probabilities(t), two.expert_means(x)
    want = (pi * norm.sf(30.0, loc=mu, scale=two.sigmas_)).sum(1)
    np.testing.assert_allclose(two.prob_exceeds(30.0, x, t), want, rtol=1e-10)


def test_closed_form_by_hand_matches_predictions(two):
    cf = two.closed_form()
    assert isinstance(cf, ClosedForm) and cf.coefficients.shape == (2, 6)
    with pytest.raises(ValueError):
        cf.coefficients[0, 0] = 1.0  # frozen
    for x, ti in [(-3.0, 25.0), (5.5, 68.0), (12.0, 140.0)]:
        s = x / cf.slope_scale_deg
        mus = [sum(c * s**j for j, c in enumerate(row)) for row in cf.coefficients]
        z = (ti - cf.ti_mean) / cf.ti_scale
        eta = [w[0] * z + w[1] for w in cf.gate_weights]
        e = [math.exp(v - max(eta)) for v in eta]
        pis = [v / sum(e) for v in e]
        m = sum(p * mu for p, mu in zip(pis, mus, strict=True))
        var = sum(p * (sg**2 + (mu - m) ** 2) for p, mu, sg in zip(pis, mus, cf.sigmas, strict=True))
        pe = sum(p * 0.5 * math.erfc((20.0 - mu) / (sg * math.sqrt(2)))
                 for p, mu, sg in zip(pis, mus, cf.sigmas, strict=True))
        out = cf.evaluate(x, ti, 20.0)
        assert out.mean == pytest.approx(min(max(m, -100), 100), rel=1e-12)
        assert out.std == pytest.approx(math.sqrt(var), rel=1e-12)
        assert out.p_exceed == pytest.approx(pe, rel=1e-9, abs=1e-15)
        assert int(out.expert) == int(np.argmax(pis))
    assert cf.ti_range == two.ti_range_ and cf.constraint_range_deg == (-18.0, 18.0)


def test_predictions_broadcast_over_arrays(two):
    slope = np.linspace(0, 10, 12).reshape(3, 4)
    ti = np.array([20.0, 60.0, 90.0, 140.0])
    mean, std = two.predict_dist(slope, ti)
    assert mean.shape == std.shape == (3, 4)
    np.testing.assert_allclose(mean[1], [two.predict(slope[1, j], ti[j]) for j in range(4)], rtol=1e-12)
    assert two.prob_exceeds(np.array([[10.0], [50.0]]), 5.0, 60.0).shape == (2, 1)
    assert two.gate_probabilities(ti.reshape(2, 2)).shape == (2, 2, 2)


# ------------------------------------------------------------------ persistence and protocol
def test_json_round_trip_gives_identical_predictions(two, tmp_path):
    path = tmp_path / "m.json"
    two.save(path)
    doc = json.loads(path.read_text())
    assert doc["format"] == "gisslip.slip.MixtureOfExperts" and doc["format_version"] == 1
    back = MixtureOfExperts.load(path)
    x, t = np.linspace(-18, 18, 101), np.linspace(10, 200, 101)
    np.testing.assert_array_equal(back.predict_dist(x, t), two.predict_dist(x, t))
    assert back.ti_threshold_ == two.ti_threshold_
    assert back.get_params() == two.get_params()


def _fitted_state(model: MixtureOfExperts) -> dict:
    """Everything a model holds but its hyper-parameters and the closed form's cache (rebuilt on use)."""
    return {k: v for k, v in vars(model).items() if k not in model.get_params() and k != "_closed_form"}


@pytest.mark.parametrize("form", ["arrays", "frame"])
def test_reloaded_model_equals_the_fitted_one_in_every_attribute(table, form, tmp_path):
    """No fit-time state outside the ``*_`` attributes, and each of them survives save and load."""
    import pandas as pd

    from gisslip.slip.values import values_equal

    a = with_constraint_points(table["slope_deg"], table["slip_pct"], table["ti_gts"])
    frame = pd.DataFrame({"slope_deg": a.slope_deg, "ti": a.ti})
    model = MixtureOfExperts(n_experts=2)
    if form == "arrays":
        model.fit(a.slope_deg, a.slip_pct, a.ti, a.sample_weight)
    else:
        model.fit(frame, a.slip_pct, sample_weight=a.sample_weight)
    state = _fitted_state(model)
    assert all(k.endswith("_") and not k.startswith("_") for k in state), sorted(state)
    assert ("feature_names_in_" in state) == (form == "frame")
    model.save(tmp_path / "m.json")
    back = MixtureOfExperts.load(tmp_path / "m.json")
    restored = _fitted_state(back)
    assert sorted(restored) == sorted(state)
    differ = [k for k in state if not (values_equal(state[k], restored[k]) and type(state[k]) is type(restored[k]))]
    assert not differ, differ
    assert back.closed_form() == model.closed_form()
    x, t = table["slope_deg"].to_numpy(), table["ti_gts"].to_numpy()
    if form == "frame":
        np.testing.assert_array_equal(back.predict(frame), model.predict(frame))
    np.testing.assert_array_equal(back.predict_dist(x, t), model.predict_dist(x, t))
    np.testing.assert_array_equal(back.responsibilities(x, table["slip_pct"], t),
                                  model.responsibilities(x, table["slip_pct"], t))
    assert back.log_likelihood(x, table["slip_pct"], t) == model.log_likelihood(x, table["slip_pct"], t)


def test_responsibilities_and_log_likelihood_check_their_rows(two):
    x = np.array([1.0, 2.0, 3.0])
    with pytest.raises(InputError, match="expected 3 values like slope_deg, got 2"):
        two.responsibilities(x, [1.0, 2.0], [50.0, 60.0, 70.0])
    with pytest.raises(InputError, match="expected 3 values like slope_deg, got 1"):
        two.log_likelihood(x, [1.0, 2.0, 3.0], [50.0, 60.0, 70.0], sample_weight=[1.0])
    h = two.responsibilities(x, [1.0, 2.0, 3.0], [50.0, 60.0, 70.0])
    assert h.shape == (3, 2) and np.allclose(h.sum(axis=1), 1.0)


def test_load_rejects_another_format_version(two, tmp_path):
    doc = two.to_dict()
    doc["format_version"] = 99
    path = tmp_path / "m.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(SchemaError, match="format_version"):
        MixtureOfExperts.load(path)
    path.write_text("{not json")
    with pytest.raises(SchemaError):
        MixtureOfExperts.load(path)


def test_get_params_and_set_params():
    m = MixtureOfExperts(n_experts=3, ridge=2.0)
    p = m.get_params()
    assert p["n_experts"] == 3 and p["ridge"] == 2.0 and p["degree"] == 5
    assert MixtureOfExperts(**p).get_params() == p
    assert m.set_params(degree=3) is m and m.degree == 3
    with pytest.raises(InputError, match="bogus"):
        m.set_params(bogus=1)
    assert repr(m) == "MixtureOfExperts(n_experts=3, degree=3, ridge=2.0)"


def test_unfitted_model_raises_fit_error():
    with pytest.raises(FitError, match="not fitted"):
        MixtureOfExperts().predict(1.0, 50.0)


# ------------------------------------------------------------------ validation
X = np.linspace(0, 10, 30)
Y = 5 + 2 * X
T = np.linspace(20, 150, 30)


@pytest.mark.parametrize("kwargs, match", [
    (dict(slip_pct=np.r_[Y[:-1], 120.0]), r"slip in \[-100, 100\]"),
    (dict(slip_pct=np.r_[np.nan, Y[1:]]), "NaN"),
    (dict(ti=np.r_[T[:-1], np.nan]), "NaN"),
    (dict(ti=np.full(30, 80.0)), "all thermal inertia values equal"),
    (dict(ti=None), "thermal inertia is required"),
    (dict(slope_deg=X[:10], slip_pct=Y[:10], ti=T[:10]), "fewer than the model's 16 parameters"),
    (dict(sample_weight=-np.ones(30)), "weights >= 0"),
])
def test_fit_rejects_bad_data(kwargs, match):
    args = dict(slope_deg=X, slip_pct=Y, ti=T) | kwargs
    with pytest.raises(InputError, match=match):
        MixtureOfExperts().fit(**args)


@pytest.mark.parametrize("params", [dict(n_experts=0), dict(ridge=-1.0), dict(n_grid=50), dict(gate_l2=0.0)])
def test_fit_rejects_bad_hyper_parameters(params):
    with pytest.raises(InputError, match=next(iter(params))):
        MixtureOfExperts(**params).fit(X, Y, T)
