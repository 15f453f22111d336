"""What scikit-learn needs to know about :class:`~gisslip.slip.MixtureOfExperts`.

scikit-learn is not a dependency of gisslip: this module imports it when scikit-learn asks
for the tags (``sklearn.utils.get_tags``), which only happens when scikit-learn is in use.

:func:`expected_failed_checks` lists the checks of ``sklearn.utils.estimator_checks`` that
cannot apply to a slip model, each with the reason; pass it to ``check_estimator`` (the
test suite does, and asserts that each listed check does fail and every other one passes).
Almost all of them are one property: scikit-learn's generic check data have 3 to 30
columns, and the model's X has two named ones. The check estimator is
``MixtureOfExperts(degree=2)``: some checks fit on 12 rows, fewer than the default model's
16 parameters.
"""

from __future__ import annotations

from typing import Any

__all__ = ["estimator_tags", "expected_failed_checks"]

_FEATURES = ("the check fits on X of 1, 3 or more columns (or 0); the model's X is exactly "
             "[slope_deg, ti], so it refuses them by name (tests/test_slip_sklearn.py checks the "
             "same property on two-column data)")

_EXPECTED_FAILED: tuple[tuple[str, str], ...] = (
    ("check_all_zero_sample_weights_error", _FEATURES),
    ("check_array_api_input", _FEATURES),
    ("check_dict_unchanged", _FEATURES),
    ("check_dont_overwrite_parameters", _FEATURES),
    ("check_dtype_object", _FEATURES),
    ("check_estimators_dtypes", _FEATURES),
    ("check_estimators_nan_inf", _FEATURES),
    ("check_estimators_pickle", _FEATURES),
    ("check_f_contiguous_array_estimator", _FEATURES),
    ("check_fit2d_1feature", _FEATURES),
    ("check_fit2d_1sample", _FEATURES),
    ("check_fit2d_predict1d", _FEATURES),
    ("check_fit_score_takes_y", _FEATURES),
    ("check_methods_sample_order_invariance", _FEATURES),
    ("check_methods_subset_invariance", _FEATURES),
    ("check_n_features_in_after_fitting", _FEATURES),
    ("check_non_transformer_estimators_n_iter", _FEATURES),
    ("check_pipeline_consistency", _FEATURES),
    ("check_positive_only_tag_during_fit", _FEATURES),
    ("check_regressor_data_not_an_array", _FEATURES),
    ("check_regressors_int", _FEATURES),
    ("check_regressors_no_decision_function", _FEATURES),
    ("check_regressors_train", _FEATURES),
    ("check_sample_weight_equivalence_on_dense_data", _FEATURES),
    ("check_sample_weights_list", _FEATURES),
    ("check_supervised_y_2d", _FEATURES),
    ("check_estimators_unfitted", "expects scikit-learn's NotFittedError; gisslip raises its FitError "
                                  "(scikit-learn is not a dependency of gisslip)"),
)


def expected_failed_checks() -> dict[str, str]:
    """The checks of ``check_estimator`` that cannot apply, with the reason of each (a new dict)."""
    return dict(_EXPECTED_FAILED)


def estimator_tags(model: Any) -> Any:
    """A regressor on a 2-D X with one continuous target and no missing values."""
    from sklearn.utils import InputTags, RegressorTags, Tags, TargetTags

    return Tags(
        estimator_type="regressor",
        target_tags=TargetTags(required=True, one_d_labels=False, single_output=True),
        regressor_tags=RegressorTags(poor_score=False),
        input_tags=InputTags(two_d_array=True, allow_nan=False),
        non_deterministic=model.random_state is None,
    )
