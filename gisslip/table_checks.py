"""Checks of tabular columns: numbers that are numbers, finite values, value ranges.

Used by the vector and table plugins on their attribute columns, each error naming the
file, the column and the first bad row.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from gisslip.errors import InputError, SchemaError

__all__ = ["float_values", "numeric_column", "check_finite", "check_range"]

#: A decimal number as text (what a CSV cell of numbers holds), or inf / infinity / nan.
_NUMBER = r"[+-]?(?:(?:\d+\.?\d*|\.\d+)(?:e[+-]?\d+)?|inf|infinity|nan)"


def float_values(raw, column: str, source: Any) -> np.ndarray:
    """A column's numbers as float64: NaN where a cell is not a number, and an error for a
    number too large for a float (``1e400``, a 400-digit integer) rather than an
    ``OverflowError`` or a silent infinity. A cell reading ``inf`` stays infinite.

    >>> import pandas as pd
    >>> float_values(pd.Series(["1", "x", "2.5"]), "t", "a.csv").tolist()
    [1.0, nan, 2.5]
    >>> float_values(pd.Series(["1", "9" * 400]), "t", "a.csv")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    gisslip.errors.InputError: a.csv: field 't': ... found '9999999999...' (400 characters) in row 1
    """
    import pandas as pd

    raw = pd.Series(raw)
    if raw.dtype.kind in "fiub":
        values = np.asarray(raw, dtype=float)
    else:  # text, or Python ints beyond 64 bits (pandas overflows on those): numbers read from their text
        text = raw.astype(str).str.strip()
        number = text.str.fullmatch(_NUMBER, case=False).to_numpy(bool)
        values = np.where(number, text.to_numpy(str), "nan").astype(float)
    if raw.dtype.kind == "f":  # a float column was parsed already: its infinities are its own
        return values
    written_inf = raw.astype(str).str.strip().str.lower().str.lstrip("+-").isin(("inf", "infinity")).to_numpy()
    huge = np.isinf(values) & ~written_inf
    if huge.any():
        row = int(np.flatnonzero(huge)[0])
        cell = str(raw.iloc[row]).strip()
        shown = f"{cell!r}" if len(cell) <= 12 else f"'{cell[:10]}...' ({len(cell)} characters)"
        raise InputError(f"expected numbers within a float's range (|x| <= 1.8e308), found {shown} in row {row}",
                         source=source, field=column)
    return values


def numeric_column(frame, column: str, source: Any) -> np.ndarray:
    """A column as float64, refusing text that is not a number (``8143259.0x``, ``5OO``), naming the row.

    Empty cells become NaN (the finite checks name them).
    """

    raw = frame[column]
    if raw.dtype.kind in "fiub":
        return np.asarray(raw, dtype=float)
    values = float_values(raw, column, source)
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
