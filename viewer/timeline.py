"""Time in the viewer, as functions of the layers they are given: the sol range of every layer
with a time column, a layer's features within a range, and each queried feature's sol and Ls.
The session's range is set by the layers part (:meth:`~gisslip.viewer.layers_view.LayersView.set_sol_range`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["TIME_COLUMN", "sol_and_ls", "in_sol_range", "feature_times", "sol_range"]

#: The time column of a layer: features are shown when their sol is inside the sol range.
TIME_COLUMN = "sol"


def sol_and_ls(sol: Any) -> tuple[float, float]:
    """(sol, Ls in degrees) of a Curiosity mission sol (:func:`gisslip.thermal.orbit.ls_from_msl_sol`)."""
    from gisslip.thermal.orbit import ls_from_msl_sol

    s = float(sol)
    return s, float(ls_from_msl_sol(s)) if np.isfinite(s) else float("nan")


def in_sol_range(frame: Any, lo: int | None, hi: int | None) -> Any:
    """The rows of ``frame`` whose sol (:data:`TIME_COLUMN`) is within [lo, hi] (None: open);
    a frame without a sol column whole.

    >>> import pandas as pd
    >>> in_sol_range(pd.DataFrame({"sol": [10, 20, 30]}), 15, None)["sol"].tolist()
    [20, 30]
    """
    if TIME_COLUMN not in frame.columns:
        return frame
    sol = np.asarray(frame[TIME_COLUMN], float)
    drop = np.zeros(len(frame), bool)
    if hi is not None:
        drop |= sol > hi
    if lo is not None:
        drop |= sol < lo
    return frame[~drop]


def feature_times(features: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Sol and Ls of every queried feature with a sol (Ls from the sol, Curiosity's calendar)."""
    out = []
    for layer, rows in features.items():
        for row in rows:
            if TIME_COLUMN in row:
                sol, ls = sol_and_ls(row[TIME_COLUMN])
                ident = next((row[k] for k in row if k.endswith("_id")), None)
                out.append({"layer": layer, "id": ident, "sol": sol, "ls_deg": ls})
    return out


def sol_range(vectors: Mapping[str, Any]) -> tuple[int, int] | None:
    """(first, last) sol of the features of every vector layer with a sol column (None: no sols).

    >>> import pandas as pd
    >>> class Layer:
    ...     data = pd.DataFrame({"sol": [12.0, float("nan"), 30.0]})
    >>> sol_range({"drives": Layer()})
    (12, 30)
    """
    sols: list[float] = []
    for layer in vectors.values():
        if TIME_COLUMN in layer.data.columns and len(layer.data):
            s = np.asarray(layer.data[TIME_COLUMN], float)
            s = s[np.isfinite(s)]
            if s.size:
                sols += [float(s.min()), float(s.max())]
    return (int(min(sols)), int(max(sols))) if sols else None
