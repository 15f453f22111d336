"""MixtureOfExperts meets scikit-learn: its own estimator checks, CV by site, Pipeline, GridSearchCV."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.compose import ColumnTransformer
from sklearn.metrics import r2_score
from sklearn.model_selection import GridSearchCV, GroupKFold, cross_val_score
from sklearn.pipeline import Pipeline

from gisslip.errors import InputError
from gisslip.slip import ClosedForm, MixtureOfExperts
from gisslip.slip._qp import QPSolution
from gisslip.slip.data import site_labels, validate_training_table
from gisslip.slip.report import Table2
from gisslip.slip.sklearn_tags import expected_failed_checks

EXPECTED_FAILED_CHECKS = expected_failed_checks()

sys.path.insert(0, str(Path(__file__).parent))  # the shared generator, whether or not tests/ is a package
from test_slip_synthetic import THRESHOLD, make_table  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def table():
    return validate_training_table(make_table(seed=1))


@pytest.fixture(scope="module")
def xy(table):
    """The training table as scikit-learn takes it: X = [slope_deg, ti] (GTS), y = slip, groups = sites."""
    x = table[["slope_deg", "ti_gts"]].rename(columns={"ti_gts": "ti"})
    return x, table["slip_pct"], site_labels(table)


# ------------------------------------------------------------------ scikit-learn's own checks
CHECKS = textwrap.dedent("""
    import json, warnings
    from sklearn.utils.estimator_checks import check_estimator
    from gisslip.slip import MixtureOfExperts
    from gisslip.slip.sklearn_tags import expected_failed_checks
    seen = {}
    def record(check_name, status, exception=None, **_):
        seen.setdefault(check_name, []).append([status, repr(exception)[:300]])
    warnings.simplefilter("ignore")
    check_estimator(MixtureOfExperts(degree=2), expected_failed_checks=expected_failed_checks(),
                    on_fail=None, on_skip=None, callback=record)
    print(json.dumps(seen))
""")


def test_check_estimator_passes_every_check_but_the_documented_ones():
    # A fresh interpreter: SCIPY_ARRAY_API must be set before scipy is imported, so that the
    # array-API check runs instead of skipping.
    env = {**os.environ, "SCIPY_ARRAY_API": "1", "PYTHONPATH": str(REPO)}
    proc = subprocess.run([sys.executable, "-c", CHECKS], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    seen = json.loads(proc.stdout.strip().splitlines()[-1])
    statuses = {name: {s for s, _ in runs} for name, runs in seen.items()}
    assert len(statuses) >= 50
    unexpected = {n: seen[n] for n, s in statuses.items() if n not in EXPECTED_FAILED_CHECKS and s != {"passed"}}
    assert not unexpected
    # Each documented failure does fail (status "xfail"), so the list cannot outgrow the truth.
    assert {n: s for n, s in statuses.items() if n in EXPECTED_FAILED_CHECKS} == {
        n: {"xfail"} for n in EXPECTED_FAILED_CHECKS}
    assert all(reason for reason in EXPECTED_FAILED_CHECKS.values())


def test_tags_say_regressor_on_a_two_dimensional_x():
    from sklearn.utils import get_tags

    tags = get_tags(MixtureOfExperts())
    assert tags.estimator_type == "regressor" and tags.target_tags.required
    assert tags.input_tags.two_d_array and not tags.input_tags.allow_nan and not tags.non_deterministic
    assert get_tags(MixtureOfExperts(random_state=None)).non_deterministic


# ------------------------------------------------------------------ the two input forms
def test_x_forms_give_the_numbers_of_the_keyword_form(table, xy):
    x, y, _ = xy
    ref = MixtureOfExperts().fit(table["slope_deg"], table["slip_pct"], ti=table["ti_gts"])
    on_frame = MixtureOfExperts().fit(x, y)
    on_array = MixtureOfExperts().fit(x.to_numpy(), y.to_numpy())
    by_name = MixtureOfExperts().fit(slope_deg=table["slope_deg"], slip_pct=table["slip_pct"], ti=table["ti_gts"])
    for model in (on_frame, on_array, by_name):
        np.testing.assert_array_equal(model.coefficients_, ref.coefficients_)
        assert model.closed_form() == ref.closed_form()
    want = ref.predict(table["slope_deg"], table["ti_gts"])
    np.testing.assert_array_equal(on_frame.predict(x), want)
    np.testing.assert_array_equal(on_array.predict(x.to_numpy()), want)
    np.testing.assert_array_equal(ref.predict(slope_deg=table["slope_deg"], ti=table["ti_gts"]), want)
    assert on_frame.n_features_in_ == 2 and on_frame.feature_names_in_.tolist() == ["slope_deg", "ti"]
    assert on_array.n_features_in_ == 2 and not hasattr(on_array, "feature_names_in_")
    assert not hasattr(ref, "n_features_in_")
    mean, std = on_frame.predict_dist(x)
    np.testing.assert_array_equal(mean, want) and np.testing.assert_array_less(0, std)
    np.testing.assert_array_equal(on_frame.prob_exceeds(20.0, x),
                                  ref.prob_exceeds(20.0, table["slope_deg"], table["ti_gts"]))


def test_score_is_the_weighted_r2(table, xy):
    x, y, site = xy
    model = MixtureOfExperts().fit(x, y)
    w = np.where(site == "Hidden Valley", 0.5, 2.0)
    assert model.score(x, y) == pytest.approx(r2_score(y, model.predict(x)), rel=1e-12)
    assert model.score(x, y, sample_weight=w) == pytest.approx(r2_score(y, model.predict(x), sample_weight=w),
                                                               rel=1e-12)
    assert 0.5 < model.score(x, y) < 1.0
    assert model.score(table["slope_deg"], y, ti=table["ti_gts"]) == model.score(x, y)


@pytest.mark.parametrize("bad, match", [
    (lambda x: x.rename(columns={"ti": "ti_gts"}), r"field 'ti'.*expected columns \['slope_deg', 'ti'\]"),
    (lambda x: x.to_numpy()[:, :1], "expected X with 2 columns"),
    (lambda x: np.column_stack([x.to_numpy(), x.to_numpy()[:, :1]]), "expected X with 2 columns"),
    (lambda x: x.to_numpy().astype(complex), "Complex data not supported"),
    (lambda x: x.assign(ti=np.where(np.arange(len(x)) == 7, np.nan, x["ti"])), "NaN"),
])
def test_a_bad_x_is_refused_by_name(xy, bad, match):
    x, y, _ = xy
    with pytest.raises(InputError, match=match):
        MixtureOfExperts().fit(bad(x), y)


def test_predict_refuses_an_x_of_another_width(xy):
    x, y, _ = xy
    model = MixtureOfExperts(n_experts=1).fit(x.to_numpy(), y.to_numpy())
    with pytest.raises(InputError, match="X has 3 features, but MixtureOfExperts is expecting 2 features"):
        model.predict(np.ones((4, 3)))
    with pytest.raises(InputError, match="give X or slope_deg, not both"):
        model.predict(x.to_numpy(), slope_deg=x["slope_deg"])


# The properties of scikit-learn's checks that it runs on data of other widths (EXPECTED_FAILED_CHECKS),
# on two-column data.
def test_fit_predict_invariances_on_two_column_data(xy):
    x, y, _ = xy
    xa, ya = x.to_numpy(), y.to_numpy()
    before = (xa.copy(), ya.copy())
    model = MixtureOfExperts().fit(xa, ya)
    np.testing.assert_array_equal(xa, before[0]) and np.testing.assert_array_equal(ya, before[1])
    pred = model.predict(xa)
    order = np.random.default_rng(0).permutation(len(xa))
    np.testing.assert_allclose(model.predict(xa[order]), pred[order], rtol=0, atol=1e-12)  # sample order
    np.testing.assert_allclose(np.concatenate([model.predict(b) for b in np.array_split(xa, 7)]), pred,
                               rtol=0, atol=1e-12)  # subsets
    back = pickle.loads(pickle.dumps(model))
    np.testing.assert_array_equal(back.predict(xa), pred)
    again = clone(model).fit(xa, ya)  # a clone refits to the same numbers (fixed seed)
    np.testing.assert_array_equal(again.predict(xa), pred)
    assert not hasattr(clone(model), "coefficients_")
    with pytest.raises(InputError, match="thermal inertia is required"):
        model.predict(xa[:, 0])  # a 1-D X is the slope alone: TI is missing
    with pytest.warns(UserWarning, match=r"y has shape \(135, 1\)"):
        column = MixtureOfExperts().fit(xa, ya[:, None])
    np.testing.assert_array_equal(column.predict(xa), pred)


# ------------------------------------------------------------------ model selection tools
def test_cross_val_score_with_group_kfold_on_sites(table, xy):
    x, y, site = xy
    cv = GroupKFold(n_splits=3)
    scores = cross_val_score(MixtureOfExperts(), x, y, groups=site, cv=cv)
    assert scores.shape == (3,) and np.all(np.isfinite(scores))
    # The same folds by hand, in the keyword form: the same numbers.
    by_hand = []
    for train, test in cv.split(x, y, groups=site):
        rows, held = table.iloc[train], table.iloc[test]
        m = MixtureOfExperts().fit(rows["slope_deg"], rows["slip_pct"], rows["ti_gts"])
        by_hand.append(m.score(held["slope_deg"], held["slip_pct"], held["ti_gts"]))
    np.testing.assert_allclose(scores, by_hand, rtol=1e-12)
    # No site is in both sides of a fold.
    for train, test in cv.split(x, y, groups=site):
        assert not set(site[train]) & set(site[test])


def test_pipeline_selects_the_columns_from_the_training_table(table):
    pipe = Pipeline([
        ("columns", ColumnTransformer([("keep", "passthrough", ["slope_deg", "ti_gts"])])),
        ("slip", MixtureOfExperts()),
    ])
    pipe.fit(table, table["slip_pct"])
    direct = MixtureOfExperts().fit(table["slope_deg"], table["slip_pct"], ti=table["ti_gts"])
    np.testing.assert_array_equal(pipe.predict(table), direct.predict(table["slope_deg"], table["ti_gts"]))
    assert pipe.score(table, table["slip_pct"]) == direct.score(table["slope_deg"], table["slip_pct"],
                                                                 table["ti_gts"])
    assert pipe.named_steps["slip"].ti_threshold_ == direct.ti_threshold_


def test_grid_search_over_experts_picks_two_on_a_two_class_truth(xy):
    x, y, site = xy
    search = GridSearchCV(MixtureOfExperts(), {"n_experts": [1, 2], "degree": [3]}, cv=GroupKFold(n_splits=3))
    search.fit(x, y, groups=site)
    assert search.best_params_ == {"n_experts": 2, "degree": 3}
    one, two = search.cv_results_["mean_test_score"]
    assert two > one + 0.1
    assert abs(search.best_estimator_.ti_threshold_ - THRESHOLD) / THRESHOLD < 0.25


# ------------------------------------------------------------------ value classes compare by value
def test_value_classes_holding_arrays_compare_by_value(xy):
    x, y, _ = xy
    cf = MixtureOfExperts().fit(x, y).closed_form()
    same = ClosedForm(**{f: getattr(cf, f) for f in cf.__dataclass_fields__})
    other = ClosedForm(**{**{f: getattr(cf, f) for f in cf.__dataclass_fields__},
                          "sigmas": cf.sigmas + 1e-9})
    assert cf == same and not (cf != same)
    assert cf != other and cf != cf.to_dict()
    a = QPSolution(np.array([1.0, 2.0]), np.zeros(3), "osqp", 3)
    assert a == QPSolution(np.array([1.0, 2.0]), np.zeros(3), "osqp", 3)
    assert a != QPSolution(np.array([1.0, 2.0]), np.zeros(4), "osqp", 3)
    t = Table2({}, {}, {}, None, (), {}, {("single", "resampling"): np.array([1.0, np.nan])})
    assert t == Table2({}, {}, {}, None, (), {}, {("single", "resampling"): np.array([1.0, np.nan])})
    assert t != Table2({}, {}, {}, None, (), {}, {("single", "resampling"): np.array([1.0, 2.0])})


def test_named_tuples_of_arrays_compare_by_value():
    from gisslip.slip.closed_form import Prediction
    from gisslip.slip.data import with_constraint_points

    a = with_constraint_points([1.0, 2.0], [3.0, 4.0], [50.0, 60.0])
    assert a == with_constraint_points([1.0, 2.0], [3.0, 4.0], [50.0, 60.0]) and not (a != a)
    assert a != with_constraint_points([1.0, 2.0], [3.0, 5.0], [50.0, 60.0])
    p = Prediction(np.ones(2), np.ones(2), None, np.zeros(2, np.int8))
    assert p == Prediction(np.ones(2), np.ones(2), None, np.zeros(2, np.int8))
    assert p != Prediction(np.ones(2), np.ones(2), np.zeros(2), np.zeros(2, np.int8))
    mean, std, _, _ = p  # still a tuple
    assert mean.tolist() == [1.0, 1.0]
