"""Checks of tabular columns: numbers that are numbers, finite values, value ranges.

Used by the vector and table plugins on their attribute columns, each error naming the
file, the column and the first bad row.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from gisslip.errors import InputError, SchemaError

__all__ = ["numeric_column", "check_finite", "check_range"]


def numeric_column(frame, column: str, source: Any) -> np.ndarray:
    """A column as float64, refusing text that is not a number (``8143259.0x``, ``5OO``), naming the row.

    Empty cells become NaN (the finite checks name them).
    """
    import pandas as pd

    raw = frame[column]
    if raw.dtype.kind in "fiub":
        return np.asarray(raw, dtype=float)
    values = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=float, na_value=np.nan)
    text = raw.astype(str).str.strip()
    bad = np.isnan(values) & raw.notna().to_numpy() & (text != "").to_numpy() & (text.str.lower() != "nan").to_numpy()
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise SchemaError(f"expected numbers, found {str(raw.iloc[row])[:40]!r} in row {row} "
                          f"({int(bad.sum())} bad rows)", source=source, field=column)
    return values


def check_finite(frame, columns: Sequence[str], source: Any) -> None:
    """Refuse NaN or infinite values in numeric ``columns``, naming the first bad row."""
    for column in columns:
        if column not in frame.columns:
            continue
        values = numeric_column(frame, column, source)
        bad = ~np.isfinite(values)
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise InputError(f"expected finite values, found {values[row]} in row {row} "
                             f"({int(bad.sum())} bad rows)", source=source, field=column)


def check_range(frame, column: str, lo: float, hi: float, source: Any, units: str = "") -> None:
    """Refuse values of ``column`` outside [lo, hi], naming the first bad row."""
    if column not in frame.columns:
        return
    values = numeric_column(frame, column, source)
    bad = (values < lo) | (values > hi)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise InputError(f"expected values in [{lo:g}, {hi:g}]{' ' + units if units else ''}, "
                         f"found {values[row]:g} in row {row}", source=source, field=column)
