"""Local true solar time (LTST) as tables write it: hours, or ``"HH:MM:SS"`` text (REMS)."""

from __future__ import annotations

from typing import Any

import numpy as np

from gisslip.errors import SchemaError

__all__ = ["parse_ltst"]


def parse_ltst(text: Any, source: object = "series", field: str = "ltst") -> np.ndarray:
    """Hours in [0, 24] from ``"HH:MM:SS"`` (or ``"HH:MM"``) strings.

    >>> parse_ltst(["06:30:00", "13:15", "23:59:60"]).round(4).tolist()
    [6.5, 13.25, 24.0]
    """
    import pandas as pd

    values = pd.Series(np.asarray(text, dtype=object)).astype(str).str.strip()
    if values.empty:
        return np.empty(0)
    malformed = np.flatnonzero(~values.str.fullmatch(r"\d{1,2}:\d{2}(:\d{2}(\.\d*)?)?").to_numpy(bool))
    if malformed.size:
        bad = int(malformed[0])
        raise SchemaError(f"expected LTST as 'HH:MM:SS', found {values.iloc[bad]!r} in row {bad + 1}",
                          source=source, field=field)
    numbers = values.str.split(":", expand=True).astype(float).to_numpy()
    seconds = np.nan_to_num(numbers[:, 2]) if numbers.shape[1] > 2 else 0.0  # "HH:MM" rows have none
    hours = numbers[:, 0] + numbers[:, 1] / 60.0 + seconds / 3600.0
    out_of_range = np.flatnonzero(~np.isfinite(hours) | (hours < 0) | (hours > 24) | (numbers[:, 1] >= 60))
    if out_of_range.size:
        row = int(out_of_range[0])
        raise SchemaError(f"expected LTST from 00:00:00 to 24:00:00, found {values.iloc[row]!r} in row "
                          f"{row + 1}", source=source, field=field)
    return hours
