"""The versioned JSON document of a fitted :class:`~gisslip.slip.MixtureOfExperts`.

``MixtureOfExperts.to_dict`` / ``from_dict`` / ``save`` / ``load`` are the API; this module
holds the document's layout and the checks that refuse a document which would predict
nonsense (wrong shapes, NaN, sigma <= 0), each naming the field at fault.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from importlib.metadata import PackageNotFoundError, version
from typing import Any

import numpy as np

from gisslip.errors import SchemaError

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "gisslip_version", "fitted_document", "document_params",
           "fitted_attributes"]

FORMAT_NAME = "gisslip.slip.MixtureOfExperts"
FORMAT_VERSION = 1


def gisslip_version() -> str | None:
    """The installed gisslip version, None when running from a source tree without metadata."""
    try:
        return version("gisslip")
    except PackageNotFoundError:
        return None


def fitted_document(model: Any) -> dict[str, Any]:
    """The ``fitted`` section: every fitted attribute as JSON numbers and lists."""
    return {
        "coefficients": model.coefficients_.tolist(),
        "sigmas": model.sigmas_.tolist(),
        "gate_weights": model.gate_weights_.tolist(),
        "ti_mean": model.ti_mean_,
        "ti_scale": model.ti_scale_,
        "ti_threshold": None if math.isnan(model.ti_threshold_) else model.ti_threshold_,
        "objective": model.objective_,
        "log_likelihood": model.log_likelihood_,
        "history": model.history_.tolist(),
        "n_iter": model.n_iter_,
        "converged": model.converged_,
        "init_objectives": [None if not np.isfinite(v) else float(v) for v in model.init_objectives_],
        "slope_range_deg": list(model.slope_range_deg_),
        "ti_range": None if model.ti_range_ is None else list(model.ti_range_),
        "n_train": model.n_train_,
        "slip_var": model.slip_var_,
        "weight_sum": model.weight_sum_,
        "coef_cov": model.coef_cov_.tolist(),
        "gate_cov": model.gate_cov_.tolist(),
        "parameter_uncertainty": model.parameter_uncertainty_,
        "site_var": model.site_var_,
        # scikit-learn's record of a fit on a matrix or DataFrame (absent after one on separate arrays)
        "n_features_in": getattr(model, "n_features_in_", None),
        "feature_names_in": None if getattr(model, "feature_names_in_", None) is None
        else [str(n) for n in model.feature_names_in_],
    }


def document_params(doc: object, param_names: list[str], source: object) -> dict[str, Any]:
    """Check the document's format, version and sections; return its hyper-parameters."""
    if not isinstance(doc, dict) or doc.get("format") != FORMAT_NAME:
        if not isinstance(doc, dict):
            found = f"a JSON {type(doc).__name__}"
        else:
            found = "no 'format' key" if "format" not in doc else repr(str(doc["format"])[:60])
        raise SchemaError(f"expected a {FORMAT_NAME} document, found {found}", source=source, field="format")
    if doc.get("format_version") != FORMAT_VERSION:
        raise SchemaError(f"expected format_version {FORMAT_VERSION}, found {doc.get('format_version')!r}",
                          source=source, field="format_version")
    for key in ("params", "fitted"):
        if not isinstance(doc.get(key), dict):
            raise SchemaError(f"expected an object, found {type(doc.get(key)).__name__}", source=source, field=key)
    unknown = sorted(set(doc["params"]) - set(param_names))
    if unknown:
        raise SchemaError(f"unknown parameters {unknown}; expected some of {param_names}", source=source,
                          field="params")
    return dict(doc["params"])


def _read_fitted(f: Mapping[str, Any]) -> dict[str, Any]:
    return {**_input_form(f), 
        "coefficients_": np.asarray(f["coefficients"], dtype=float),
        "sigmas_": np.asarray(f["sigmas"], dtype=float),
        "gate_weights_": np.asarray(f["gate_weights"], dtype=float),
        "ti_mean_": float(f["ti_mean"]),
        "ti_scale_": float(f["ti_scale"]),
        "objective_": float(f["objective"]),
        "log_likelihood_": float(f["log_likelihood"]),
        "history_": np.asarray(f["history"], dtype=float),
        "n_iter_": int(f["n_iter"]),
        "converged_": bool(f["converged"]),
        "init_objectives_": np.asarray([-np.inf if v is None else v for v in f["init_objectives"]]),
        "slope_range_deg_": tuple(float(v) for v in f["slope_range_deg"]),
        "ti_range_": None if f["ti_range"] is None else tuple(float(v) for v in f["ti_range"]),
        "n_train_": int(f["n_train"]),
        "slip_var_": float(f["slip_var"]),
        "weight_sum_": float(f["weight_sum"]),
        # Documents written before issue 24 have no covariances: the parameters were exact.
        "coef_cov_": None if f.get("coef_cov") is None else np.asarray(f["coef_cov"], dtype=float),
        "gate_cov_": None if f.get("gate_cov") is None else np.asarray(f["gate_cov"], dtype=float),
        "parameter_uncertainty_": str(f.get("parameter_uncertainty", "none")),
        "site_var_": float(f.get("site_var", 0.0)),
    }


def fitted_attributes(fitted: Mapping[str, Any], n_experts: int, degree: int, source: object) -> dict[str, Any]:
    """The fitted attributes (name with trailing ``_`` -> value) of a checked ``fitted`` section."""
    try:
        attrs = _read_fitted(fitted)
    except KeyError as exc:
        raise SchemaError("missing key", source=source, field=f"fitted.{exc.args[0]}") from None
    except (TypeError, ValueError, OverflowError) as exc:
        raise SchemaError(f"malformed model document ({exc})", source=source, field="fitted") from None
    nc = degree + 1
    for name, shape in (("coef_cov_", (n_experts, nc, nc)), ("gate_cov_", (n_experts, 2, 2))):
        if attrs[name] is None:
            attrs[name] = np.zeros(shape)
    _check_shapes(attrs, n_experts, degree, source)
    _check_values(attrs, source)
    return attrs


def _input_form(f: Mapping[str, Any]) -> dict[str, Any]:
    """``n_features_in_`` and ``feature_names_in_`` when the model was fitted on a matrix (documents
    written before issue 29 have neither)."""
    form: dict[str, Any] = {}
    if f.get("n_features_in") is not None:
        form["n_features_in_"] = int(f["n_features_in"])
    if f.get("feature_names_in") is not None:
        form["feature_names_in_"] = np.asarray([str(n) for n in f["feature_names_in"]], dtype=object)
    return form


def _check_shapes(attrs: dict[str, Any], k: int, m: int, source: object) -> None:
    shapes = {"coefficients": (k, m + 1), "sigmas": (k,), "gate_weights": (k, 2), "coef_cov": (k, m + 1, m + 1),
              "gate_cov": (k, 2, 2)}
    for name, shape in shapes.items():
        found = attrs[name + "_"].shape
        if found != shape:
            raise SchemaError(f"expected shape {shape} for n_experts={k}, degree={m}, found {found}",
                              source=source, field=f"fitted.{name}")


def _check_values(attrs: dict[str, Any], source: object) -> None:
    """Refuse fitted numbers that would predict nonsense: NaN/inf, sigma <= 0, reversed ranges."""
    finite = ("coefficients", "sigmas", "gate_weights", "ti_mean", "ti_scale", "slope_range_deg", "ti_range",
              "slip_var", "coef_cov", "gate_cov", "site_var")
    for name in finite:
        value = attrs[name + "_"]
        arr = np.asarray(() if value is None else value, float)
        if not np.isfinite(arr).all():
            raise SchemaError(f"expected finite numbers, found {arr.ravel()[~np.isfinite(arr.ravel())][0]}",
                              source=source, field=f"fitted.{name}")
    if attrs["site_var_"] < 0:
        raise SchemaError(f"expected site_var >= 0 (percent^2), found {attrs['site_var_']:g}", source=source,
                          field="fitted.site_var")
    sigmas = attrs["sigmas_"]
    if (sigmas <= 0).any():
        raise SchemaError(f"expected sigmas > 0 (percent), found {sigmas.min():g}", source=source,
                          field="fitted.sigmas")
    if attrs["ti_scale_"] <= 0:
        raise SchemaError(f"expected ti_scale > 0, found {attrs['ti_scale_']:g}", source=source,
                          field="fitted.ti_scale")
    for name in ("slope_range_deg", "ti_range"):
        rng = attrs[name + "_"]
        if rng is not None and (len(rng) != 2 or rng[0] > rng[1]):
            raise SchemaError(f"expected [low, high], found {list(rng)}", source=source, field=f"fitted.{name}")
