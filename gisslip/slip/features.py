"""The two input forms of :class:`~gisslip.slip.MixtureOfExperts`: arrays by name, or one X.

The estimator takes slope and thermal inertia either as separate arrays
(``fit(slope_deg, slip_pct, ti)``, ``predict(slope_deg, ti)``) or, as scikit-learn passes
them, as one ``X``: an ``(n, 2)`` array of ``[slope_deg, ti]`` columns or a DataFrame with
``slope_deg`` and ``ti`` columns (other columns are ignored). A one-expert model needs no TI,
so its X may also be ``(n, 1)`` or a DataFrame without ``ti``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from gisslip.errors import InputError

__all__ = ["FEATURE_NAMES", "Features", "is_feature_matrix", "split_features", "check_dense_real", "matrix_shape"]

FEATURE_NAMES = ("slope_deg", "ti")


class Features(NamedTuple):
    """Slope and TI taken apart, with how they came (for ``n_features_in_``)."""

    slope_deg: Any
    ti: Any
    n_features: int | None
    """Columns of X (None for the separate-array form)."""
    names: tuple[str, ...] | None
    """Column names when X was a DataFrame."""


def _is_frame(value: object) -> bool:
    """A DataFrame with named columns (duck-typed, so that pandas is not imported here).

    A frame whose column labels are not strings (e.g. ``0, 1``) is read by position, like an array.
    """
    if not (hasattr(value, "columns") and hasattr(value, "iloc")):
        return False
    return any(isinstance(c, str) for c in value.columns)


def check_dense_real(value: object, source: str) -> None:
    """Refuse sparse and complex inputs by name (they would otherwise fail deep in numpy)."""
    if hasattr(value, "toarray") or hasattr(value, "tocsr"):
        raise InputError("sparse input is not supported; pass a dense array", source=source)
    if np.iscomplexobj(value if isinstance(value, np.ndarray) else np.asarray(value)):
        raise InputError("Complex data not supported; expected real numbers", source=source)


def matrix_shape(value: object) -> tuple[int, ...]:
    if isinstance(value, np.ndarray):
        return value.shape
    if isinstance(value, (list, tuple)) or hasattr(value, "__array__"):
        return np.asarray(value).shape
    return ()


def is_feature_matrix(value: object, n_experts: int, fitted_on_matrix: bool = True) -> bool:
    """Whether a first argument given without ``ti`` is an X rather than a slope array.

    A DataFrame always is. A 2-D array is when it has two columns (or one, for a single
    expert); for a single expert, whose slope array may have any shape, only when the
    model was fitted on an X (``fitted_on_matrix``).
    """
    if _is_frame(value):
        return True
    shape = matrix_shape(value)
    if len(shape) != 2:
        return False
    if n_experts > 1:
        return shape[1] == 2
    return fitted_on_matrix and shape[1] in (1, 2)


def _frame_columns(frame: Any, n_experts: int) -> Features:
    wanted = FEATURE_NAMES if n_experts > 1 else FEATURE_NAMES[:1]
    missing = [c for c in wanted if c not in frame.columns]
    if missing:
        found = [str(c) for c in frame.columns][:8]
        raise InputError(f"expected columns {list(wanted)}, found {found}", source="X", field=missing[0])
    names = tuple(c for c in FEATURE_NAMES if c in frame.columns)
    ti = frame["ti"].to_numpy() if "ti" in names else None
    return Features(frame["slope_deg"].to_numpy(), ti, len(names), names)


def split_features(x: Any, ti: Any, n_experts: int, fitted_on_matrix: bool = True) -> Features:
    """Slope and TI from either input form (see the module doc).

    Examples
    --------
    >>> f = split_features(np.array([[5.0, 40.0], [8.0, 120.0]]), None, n_experts=2)
    >>> f.slope_deg.tolist(), f.ti.tolist(), f.n_features
    ([5.0, 8.0], [40.0, 120.0], 2)
    >>> split_features([1.0, 2.0], [30.0, 60.0], n_experts=2).n_features is None
    True
    """
    check_dense_real(x, "X")
    if ti is not None or not is_feature_matrix(x, n_experts, fitted_on_matrix):
        return Features(x, ti, None, None)
    if _is_frame(x):
        return _frame_columns(x, n_experts)
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise InputError("expected numbers", source="X") from None
    second = arr[:, 1] if arr.shape[1] == 2 else None
    return Features(arr[:, 0], second, int(arr.shape[1]), None)
