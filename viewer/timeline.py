"""Time in the viewer (a part of :class:`gisslip.viewer.Viewer`): the sol range of every layer
with a time column, and each queried feature's sol and Ls.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .core import ViewerCore

__all__ = ["TimeRange", "TIME_COLUMN", "sol_and_ls", "in_sol_range", "feature_times"]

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


class TimeRange(ViewerCore):
    """The sol range and features' sol and Ls (a Viewer part)."""

    def set_sol(self, sol: int) -> None:
        """Show the features of layers with a ``sol`` column up to ``sol`` (from the range's start)."""
        self.set_sol_range(None, sol)

    def set_sol_range(self, lo: int | None, hi: int | None) -> None:
        """Show features of layers with a sol column whose sol is within [lo, hi]."""
        if lo is not None:
            self.sol_from = int(lo)
        if hi is not None:
            self.sol = int(hi)

        def job() -> None:
            for name, layer in self.vectors.items():
                if TIME_COLUMN in layer.data.columns:
                    self._draw_vector(name)

        self.latest("sol", job)
