"""The training table: schema, validation, resampling and the synthetic constraint points.

A training table has one row per drive in sand (paper section V):

=============  =====================================================================
column         meaning
=============  =====================================================================
``site``       sand site (the unit of leave-one-site-out CV and of resampling)
``sol``        sol of the drive (or of the site's first drive)
``slope_deg``  signed slope along the drive, degrees, uphill positive
``slip_pct``   measured slip, percent in [-100, 100]
``ti_gts``     TI of the nearest same-class GTS footprint, J m^-2 K^-1 s^-1/2
``ti_themis``  TI of the THEMIS pixel under the drive, J m^-2 K^-1 s^-1/2
=============  =====================================================================

Optional columns, the measurement uncertainty of each drive (issue 24; absent means 0):

=================  =================================================================
``slope_sd``       standard deviation of ``slope_deg``, degrees
``ti_gts_sd``      standard deviation of ``ti_gts`` (from the footprint's TI interval)
``ti_themis_sd``   standard deviation of ``ti_themis``
=================  =================================================================

Other columns are kept and ignored. An optional ``site_id`` column, if present, is the
grouping key instead of ``site`` (Table I lists "Logans Pass" and "Ripple Crossing" twice,
as different sites visited on different sols: give them distinct ``site`` labels or a
``site_id``).
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from gisslip.errors import InputError, SchemaError
from gisslip.limits import CSV_TABLE_MAX, check_size
from gisslip.slip.values import tuples_equal

if TYPE_CHECKING:  # pandas is imported where a table is handled, so gisslip.slip stays light
    import pandas as pd

__all__ = [
    "REQUIRED_COLUMNS", "TI_COLUMNS", "SD_COLUMNS", "validate_training_table", "read_training_table",
    "site_labels", "resample_weights", "resample_rows", "constraint_points", "with_constraint_points",
    "TrainingArrays",
]

REQUIRED_COLUMNS = ("site", "sol", "slope_deg", "slip_pct", "ti_gts", "ti_themis")
NUMERIC_COLUMNS = ("sol", "slope_deg", "slip_pct", "ti_gts", "ti_themis")
TI_COLUMNS = ("ti_gts", "ti_themis")
SD_COLUMNS = ("slope_sd", "ti_gts_sd", "ti_themis_sd")


def _rows(mask: np.ndarray, index) -> str:
    bad = list(index[np.asarray(mask)])
    more = f" and {len(bad) - 1} more" if len(bad) > 1 else ""
    return f"row {bad[0]!r}{more}"


def validate_training_table(table: pd.DataFrame, *, source: object = "training table",
                            sites: list | None = None) -> pd.DataFrame:
    """Check a training table and return a copy with float numeric columns.

    Parameters
    ----------
    table : pandas.DataFrame
        The table (see the module doc for the columns).
    source : str or path-like
        Name used in error messages (the file path when read from disk).
    sites : list, optional
        Sites that must be present; a listed site with no rows is an error (so is an unused
        category of a categorical ``site`` column).

    Returns
    -------
    pandas.DataFrame

    Raises
    ------
    SchemaError
        A required column is missing or not numeric.
    InputError
        An empty table, NaN in a required column, slip outside [-100, 100], negative TI,
        a missing or empty site label, or a site with no rows.
    """
    import pandas as pd

    if not isinstance(table, pd.DataFrame):
        raise SchemaError(f"expected a pandas DataFrame, got {type(table).__name__}", source=source)
    missing = [c for c in REQUIRED_COLUMNS if c not in table.columns]
    if missing:
        raise SchemaError(f"missing required column(s) {missing}; expected {list(REQUIRED_COLUMNS)}",
                          source=source, field=missing[0])
    if len(table) == 0:
        raise InputError("the table has no rows", source=source)
    out = table.copy()
    _as_finite_floats(out, source)
    _check_ranges(out, source)
    _check_sites(out, source, sites)
    return out


def _as_finite_floats(out: pd.DataFrame, source: object) -> None:
    """The numeric columns (and the standard deviations present) as floats, in place; each
    value a finite number."""
    import pandas as pd

    for col in NUMERIC_COLUMNS + tuple(c for c in SD_COLUMNS if c in out.columns):
        try:
            out[col] = pd.to_numeric(out[col], errors="raise").astype(float)
        except (ValueError, TypeError):
            raise SchemaError("expected numbers", source=source, field=col) from None
        nan = out[col].isna().to_numpy()
        if nan.any():
            raise InputError(f"expected a number, found NaN in {_rows(nan, out.index)}", source=source, field=col)
        inf = ~np.isfinite(out[col].to_numpy())
        if inf.any():
            raise InputError(f"expected a finite number in {_rows(inf, out.index)}", source=source, field=col)


def _check_ranges(out: pd.DataFrame, source: object) -> None:
    """Slip in [-100, 100] percent; thermal inertias and standard deviations >= 0."""
    slip = out["slip_pct"].to_numpy()
    bad = (slip < -100) | (slip > 100)
    if bad.any():
        raise InputError(f"expected slip in [-100, 100] percent, found {slip[bad][0]:g} in {_rows(bad, out.index)}",
                         source=source, field="slip_pct")
    for col in TI_COLUMNS + tuple(c for c in SD_COLUMNS if c in out.columns):
        neg = out[col].to_numpy() < 0
        if neg.any():
            what = "a standard deviation >= 0" if col in SD_COLUMNS else "thermal inertia >= 0 J m^-2 K^-1 s^-1/2"
            raise InputError(f"expected {what} in {_rows(neg, out.index)}", source=source, field=col)


def _check_sites(out: pd.DataFrame, source: object, sites: list | None) -> None:
    """Every row has a site label (``site_id`` if present, else ``site``), and every site
    wanted (``sites``, a categorical column's categories) has rows."""
    import pandas as pd

    key = "site_id" if "site_id" in out.columns else "site"
    labels = out[key]
    empty = (labels.isna() | (labels.astype(str).str.strip() == "")).to_numpy()
    if empty.any():
        raise InputError(f"expected a site label, found none in {_rows(empty, out.index)}", source=source, field=key)
    present = set(labels.astype(str))
    wanted = []
    if isinstance(labels.dtype, pd.CategoricalDtype):
        wanted += [str(c) for c in labels.cat.categories]
    if sites is not None:
        wanted += [str(s) for s in sites]
    absent = [s for s in dict.fromkeys(wanted) if s not in present]
    if absent:
        more = f" (and {len(absent) - 1} more)" if len(absent) > 1 else ""
        raise InputError(f"site {absent[0]!r} has no rows{more}", source=source, field=key)


def read_training_table(path: str | os.PathLike[str], *, sites: list | None = None) -> pd.DataFrame:
    """Read a CSV training table and validate it (see :func:`validate_training_table`)."""
    import pandas as pd

    check_size(path, CSV_TABLE_MAX, "training table CSV")
    try:
        table = pd.read_csv(path)
    except FileNotFoundError:
        raise InputError("no such file", source=path) from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise SchemaError(f"not a readable CSV table ({exc})", source=path) from None
    return validate_training_table(table, source=path, sites=sites)


def site_labels(table: pd.DataFrame) -> np.ndarray:
    """The grouping key of each row: ``site_id`` if the table has it, else ``site`` (str)."""
    key = "site_id" if "site_id" in table.columns else "site"
    return table[key].astype(str).to_numpy()


def resample_weights(site) -> np.ndarray:
    """Row weights that give every site the same total weight (the paper's resampling).

    Each row of a site with ``n_s`` rows weighs ``n_max / n_s``, so every site totals
    ``n_max`` (the largest site's count), as if under-represented sites were oversampled to
    the largest site's size. Deterministic; the expectation of :func:`resample_rows`.

    Parameters
    ----------
    site : array_like, shape (n,)
        Site label of each row.

    Returns
    -------
    ndarray, shape (n,)
        Weights (dimensionless, >= 1).

    Examples
    --------
    >>> resample_weights(["a", "a", "b", "a"]).tolist()
    [1.0, 1.0, 3.0, 1.0]
    """
    site = np.asarray(site)
    if site.size == 0:
        raise InputError("expected at least one row", source="site")
    _, inverse, counts = np.unique(site, return_inverse=True, return_counts=True)
    return counts.max() / counts[inverse].astype(float)


def resample_rows(table: pd.DataFrame, *, random_state: int | None = 0) -> pd.DataFrame:
    """Oversample every site to the largest site's row count (rows, not weights).

    Each site of ``n_s`` rows is repeated ``n_max // n_s`` times, and ``n_max % n_s`` of its
    rows, drawn without replacement with ``random_state``, once more. When ``n_s`` divides
    ``n_max`` for every site this equals :func:`resample_weights` exactly (a fit on the rows
    and a fit with the weights give the same numbers); otherwise the weights are its
    expectation. Rows keep their original index; order is by site then original order.
    """
    labels = site_labels(table)
    uniq, counts = np.unique(labels, return_counts=True)
    n_max = counts.max()
    rng = np.random.default_rng(random_state)
    parts = []
    for lab, cnt in zip(uniq, counts, strict=True):
        idx = np.flatnonzero(labels == lab)
        reps = [np.tile(idx, n_max // cnt)]
        extra = n_max % cnt
        if extra:
            reps.append(np.sort(rng.choice(idx, size=extra, replace=False)))
        parts.append(np.sort(np.concatenate(reps), kind="stable"))
    return table.iloc[np.concatenate(parts)]


class TrainingArrays(NamedTuple):
    """Arrays for a fit: the rows plus (optionally) the synthetic constraint points."""

    slope_deg: np.ndarray
    slip_pct: np.ndarray
    ti: np.ndarray | None
    sample_weight: np.ndarray
    synthetic: np.ndarray
    """True on the synthetic constraint points (train only, never score)."""

    def __eq__(self, other: object) -> bool:  # by value: a tuple's == would ask arrays for one truth value
        return tuples_equal(self, other)

    def __ne__(self, other: object) -> bool:  # tuple's own != would not use __eq__
        return not tuples_equal(self, other)


def constraint_points(slope_max_deg: float = 18.0, ti_range: tuple[float, float] | None = None):
    """The paper's four synthetic points (section V-C).

    Slip +100 % at ``+slope_max_deg`` and -100 % at ``-slope_max_deg``, each at the smallest
    and the largest TI of the table (for the given instrument).

    Returns
    -------
    slope_deg, slip_pct : ndarray, shape (4,)
    ti : ndarray, shape (4,), or None when ``ti_range`` is None
    """
    smax = float(slope_max_deg)
    slope = np.array([smax, smax, -smax, -smax])
    slip = np.array([100.0, 100.0, -100.0, -100.0])
    ti = None if ti_range is None else np.array([ti_range[0], ti_range[1], ti_range[0], ti_range[1]], dtype=float)
    return slope, slip, ti


def with_constraint_points(slope_deg, slip_pct, ti=None, sample_weight=None, *, slope_max_deg: float = 18.0,
                           weight: float = 1.0, enabled: bool = True) -> TrainingArrays:
    """Append the four constraint points (each of weight ``weight``) to training arrays.

    The TI of the points is the smallest and largest of ``ti`` (the rows given: pass the
    training fold only, so that a left-out site never shapes them). With ``ti=None`` the
    points carry no TI (slope-only model).
    """
    x = np.asarray(slope_deg, dtype=float)
    y = np.asarray(slip_pct, dtype=float)
    t = None if ti is None else np.asarray(ti, dtype=float)
    w = np.ones(x.size) if sample_weight is None else np.asarray(sample_weight, dtype=float)
    if not enabled:
        return TrainingArrays(x, y, t, w, np.zeros(x.size, dtype=bool))
    cs, cy, ct = constraint_points(slope_max_deg, None if t is None else (float(t.min()), float(t.max())))
    return TrainingArrays(
        np.concatenate([x, cs]), np.concatenate([y, cy]),
        None if t is None else np.concatenate([t, ct]),
        np.concatenate([w, np.full(4, float(weight))]),
        np.concatenate([np.zeros(x.size, dtype=bool), np.ones(4, dtype=bool)]),
    )
