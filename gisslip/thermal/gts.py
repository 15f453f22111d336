"""GTS temperature series to TI and albedo per footprint: filters, low-pass, 5-minute bins, fit.

GTS series schema (one row per sample; modelled on the REMS RDR columns)
-----------------------------------------------------------------------
=====================  =======  ===============================================================
column                 type     meaning (REMS RDR counterpart)
=====================  =======  ===============================================================
``footprint_id``       any      footprint the sample belongs to (required)
``ltst_h``             float    local true solar time, hours in [0, 24) (LTST); or give
``ltst``               str      ``"HH:MM:SS"`` LTST instead (REMS LTST)
``brightness_temp_k``  float    ground brightness temperature, K (BRIGHTNESS_TEMP; required)
``uncertainty_k``      float    long-term 1-sigma uncertainty, K
                                (BRIGHTNESS_TEMP_LONG_TERM_UNCERTAINTY; default 1.5 K)
``uncertainty_long_k`` float    the long-term (absolute systematic) part, K, when
                                ``uncertainty_k`` combines it with the short-term part
                                (optional; as :mod:`gisslip.rems_products` writes it)
``uncertainty_short_k`` float   short-term (relative systematic) 1-sigma uncertainty, K
                                (BRIGHTNESS_TEMP_SHORT_TERM_UNCERTAINTY; optional, default 0)
``confidence``         int      quality bitfield (GTS_CONFIDENCE_LEVEL-like): bit 0 = rover
                                shadow on the footprint, bit 1 = out of calibration range,
                                bit 2 = power supply out of range; 0 = good (optional)
``shadowed``           bool     rover shadow on the footprint (optional)
``out_of_calibration`` bool     sample outside the calibration range (optional)
``power_anomaly``      bool     power supply out of its nominal range (optional)
``sol``                int      sol of the sample (optional; separates blocks of different sols)
=====================  =======  ===============================================================

A sample is dropped when any of its flags (bitfield or boolean column) is set, when its
temperature is missing or outside 100-350 K. Survivors are low-pass filtered (a centred
running mean over ``lowpass_s`` seconds inside each contiguous block of samples), then
averaged in 5-minute LTST bins. The errors of a bin (``bin_series``) have three parts, kept
apart because they are correlated differently (the TI interval is only right if the fit
knows which errors average down):

* ``sem_k``: the standard error of its raw samples (sample scatter / sqrt(n));
* ``short_term_k``: the short-term (relative systematic) uncertainty, taken as one offset
  per contiguous sampling block; a bin that is one of ``block_bins`` bins of its block
  carries it as an independent error of ``short_term_k * sqrt(block_bins)`` (that gives the
  block's mean the right variance), so ``sigma_k = sqrt(sem^2 + short^2 block_bins)``;
* ``systematic_k``: the long-term (absolute systematic) uncertainty, an offset shared by
  every bin of a fit window, which :func:`~gisslip.thermal.fit.fit_table` marginalises.

Footprints table (one row per footprint; a DataFrame or GeoDataFrame)
---------------------------------------------------------------------
``footprint_id``, ``lat_deg``, ``ls_deg`` (required); ``pressure_pa`` or ``elevation_m``
(one required); ``tau`` (default 0.5, referenced to 546 Pa), ``emissivity`` (1.0),
``slope_deg`` (0), ``slope_azimuth_deg`` (0). :func:`fit_footprints` returns a copy with the
columns ``ti, albedo, ti_low, ti_high, rms_k, n_bins, n_windows, fit_flags, ti_ci_level``
added: ``ti_low``-``ti_high`` is the TI interval at the level ``ti_ci_level`` (0.90 by
default; :func:`~gisslip.thermal.fit.ti_sigma` turns it into an sd).
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from gisslip.errors import FitWarning, FrostWarning, InputError, SchemaError
from gisslip.progress import progress
from gisslip.solar_time import parse_ltst
from gisslip.table_checks import float_values, numeric_column
from gisslip.thermal.fit import CI_LEVEL, DEFAULT_WINDOWS, MODEL_ERROR_K, TIFit, fit_table
from gisslip.thermal.model import ThermalConfig, diurnal_temperature
from gisslip.thermal.table import LookupTable, SiteConditions, TableGrid, build_table

__all__ = [
    "SERIES_COLUMNS",
    "FOOTPRINT_COLUMNS",
    "DEFAULT_SITE_ROUNDING",
    "validate_series",
    "filter_samples",
    "lowpass",
    "bin_series",
    "prepare_bins",
    "fit_footprints",
    "plot_fit",
]

SERIES_COLUMNS = ("footprint_id", "ltst_h", "brightness_temp_k", "uncertainty_k", "confidence",
                  "shadowed", "out_of_calibration", "power_anomaly", "sol")
FOOTPRINT_COLUMNS = ("footprint_id", "lat_deg", "ls_deg", "tau", "pressure_pa", "elevation_m",
                     "emissivity", "slope_deg", "slope_azimuth_deg")
_FLAG_BITS = {"shadowed": 1, "out_of_calibration": 2, "power_anomaly": 4}
#: Footprints whose site conditions agree to these steps share one lookup table.
DEFAULT_SITE_ROUNDING: Mapping[str, float] = {"lat_deg": 0.05, "ls_deg": 0.5, "tau": 0.01,
                                              "pressure_pa": 2.0, "emissivity": 0.005,
                                              "slope_deg": 0.5, "slope_azimuth_deg": 5.0}


def validate_series(series: pd.DataFrame, source: str = "series") -> pd.DataFrame:
    """Check a GTS series table against the schema; return a normalised copy.

    The copy has ``ltst_h`` (from ``ltst`` if needed), ``uncertainty_k`` (default 1.5 K),
    ``sol`` (default 0) and one boolean ``bad_flag`` column combining every quality flag.

    Raises
    ------
    gisslip.errors.SchemaError
        A missing required column, or one of the wrong type.
    """
    if not isinstance(series, pd.DataFrame):
        raise SchemaError(f"expected a pandas DataFrame, found {type(series).__name__}", source=source)
    for col in ("footprint_id", "brightness_temp_k"):
        if col not in series.columns:
            raise SchemaError(f"missing required column (has {list(series.columns)})", source=source, field=col)
    df = pd.DataFrame({"footprint_id": series["footprint_id"].to_numpy()})
    if "ltst_h" in series.columns:
        h = float_values(series["ltst_h"], "ltst_h", source)
    elif "ltst" in series.columns:
        h = parse_ltst(series["ltst"], source)
    else:
        raise SchemaError("missing LTST: give 'ltst_h' (hours) or 'ltst' ('HH:MM:SS')", source=source,
                          field="ltst_h")
    if np.any(np.isfinite(h) & ((h < 0) | (h > 24))):
        raise SchemaError("expected LTST hours in [0, 24]", source=source, field="ltst_h")
    df["ltst_h"] = np.mod(h, 24.0)
    t = numeric_column(series, "brightness_temp_k", source)
    if np.isnan(t).all() and len(t):
        raise SchemaError("expected numbers (K), found none", source=source, field="brightness_temp_k")
    df["brightness_temp_k"] = _no_infinity(t, "brightness_temp_k", source)
    df["uncertainty_k"] = (_no_infinity(numeric_column(series, "uncertainty_k", source), "uncertainty_k", source)
                           if "uncertainty_k" in series.columns else 1.5)
    for col, default in (("uncertainty_long_k", df["uncertainty_k"]), ("uncertainty_short_k", 0.0)):
        df[col] = (_no_infinity(numeric_column(series, col, source), col, source)
                   if col in series.columns else default)
    df["sol"] = series["sol"].to_numpy() if "sol" in series.columns else 0
    bad = np.zeros(len(series), dtype=bool)
    if "confidence" in series.columns:
        conf = float_values(series["confidence"], "confidence", source)
        wrong = ~np.isfinite(conf) | (conf < 0) | (conf >= 2**31) | (conf != np.round(conf))
        if wrong.any():
            i = int(np.flatnonzero(wrong)[0])
            raise SchemaError(f"expected an integer bitfield 0 to 2^31-1 (0 = good), found "
                              f"{series['confidence'].iloc[i]!r} in row {i}", source=source, field="confidence")
        bad |= (conf.astype(np.int64) & 7) != 0
    for col in _FLAG_BITS:
        if col in series.columns:
            v = series[col]
            if v.dtype != bool:
                try:
                    v = v.astype(bool)
                except (TypeError, ValueError) as exc:
                    raise SchemaError("expected booleans", source=source, field=col) from exc
            bad |= v.to_numpy(bool)
    df["bad_flag"] = bad
    return df


def _no_infinity(values: np.ndarray, column: str, source: str) -> np.ndarray:
    """Refuse infinite values (a CSV's ``1e400`` reads as one); empty cells stay NaN (missing)."""
    bad = np.isinf(values)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise InputError(f"expected finite numbers or empty cells, found {values[row]} in row {row} "
                         f"(a number beyond a float's range, |x| > 1.8e308, reads as inf)", source=source, field=column)
    return values


def filter_samples(series: pd.DataFrame, *, t_min_k: float = 100.0, t_max_k: float = 350.0,
                   source: str = "series") -> pd.DataFrame:
    """Drop flagged samples (shadow, calibration, power), missing values and temperatures
    outside ``[t_min_k, t_max_k]``. ``result.attrs["dropped"]`` counts each reason."""
    df = series if "bad_flag" in series.columns else validate_series(series, source)
    t = df["brightness_temp_k"].to_numpy()
    missing = ~np.isfinite(t) | ~np.isfinite(df["ltst_h"].to_numpy())
    out_range = ~missing & ((t < t_min_k) | (t > t_max_k))
    flagged = df["bad_flag"].to_numpy()
    keep = ~(missing | out_range | flagged)
    out = df.loc[keep].copy()
    out.attrs["dropped"] = {"flagged": int(flagged.sum()), "missing": int((missing & ~flagged).sum()),
                            "out_of_range": int((out_range & ~flagged).sum())}
    return out


def lowpass(series: pd.DataFrame, *, window_s: float = 30.0, max_gap_s: float = 10.0,
            period_s: float = 88_775.244) -> pd.DataFrame:
    """Centred running mean of ``brightness_temp_k`` over ``window_s`` within contiguous blocks.

    Samples are ordered by footprint, sol and LTST; a new block starts at a new footprint or
    sol or a gap longer than ``max_gap_s``. Vectorised with cumulative sums (no Python loop
    over blocks). Returns a sorted copy with ``temp_lp_k`` and ``block`` (the block's number).
    """
    df = series.sort_values(["footprint_id", "sol", "ltst_h"], kind="stable").reset_index(drop=True)
    if df.empty:
        df["temp_lp_k"] = []
        df["block"] = np.zeros(0, dtype=np.int64)
        return df
    sec = df["ltst_h"].to_numpy() * period_s / 24.0
    fp = pd.factorize(df["footprint_id"])[0]
    so = pd.factorize(df["sol"])[0]
    new = np.ones(len(df), dtype=bool)
    new[1:] = (fp[1:] != fp[:-1]) | (so[1:] != so[:-1]) | (np.diff(sec) > max_gap_s)
    seg = np.cumsum(new) - 1
    starts = np.flatnonzero(new)
    ends = np.r_[starts[1:], len(df)] - 1
    t = df["brightness_temp_k"].to_numpy()
    # cumulative sums restarting at each block: a footprint's running mean does not depend
    # on the samples of the footprints before it (an update bins only the new ones)
    cs = pd.Series(t).groupby(seg).cumsum().to_numpy()
    # Half-window in samples from each block's own median spacing.
    dt = np.diff(sec)
    spacing = np.ones(len(df))
    spacing[1:] = np.where(new[1:], np.nan, dt)
    block_dt = pd.Series(spacing).groupby(seg).median().fillna(1.0).to_numpy()
    half = np.maximum(0, np.round(0.5 * window_s / np.maximum(block_dt, 1e-3))).astype(np.int64)[seg]
    k = np.arange(len(df))
    lo = np.maximum(k - half, starts[seg])
    hi = np.minimum(k + half, ends[seg])
    before = np.where(lo > starts[seg], cs[np.maximum(lo - 1, 0)], 0.0)
    df["temp_lp_k"] = (cs[hi] - before) / (hi - lo + 1)
    df["block"] = seg
    return df


def bin_series(series: pd.DataFrame, *, bin_minutes: float = 5.0,
               column: str = "temp_lp_k") -> pd.DataFrame:
    """Average samples in LTST bins of ``bin_minutes``.

    Returns one row per (footprint, bin) with ``bin``, ``ltst_h`` (bin centre), ``temp_k``,
    ``sigma_k`` (the error independent from bin to bin), ``n_samples`` and its parts
    ``sem_k``, ``short_term_k``, ``block_bins``, and ``systematic_k`` (module notes).
    """
    col = column if column in series.columns else "brightness_temp_k"
    b = np.floor(series["ltst_h"].to_numpy() * 60.0 / bin_minutes).astype(np.int64)
    n = len(series)
    long_u = series["uncertainty_long_k"] if "uncertainty_long_k" in series.columns else series["uncertainty_k"]
    short_u = series["uncertainty_short_k"] if "uncertainty_short_k" in series.columns else np.zeros(n)
    g = pd.DataFrame({"footprint_id": series["footprint_id"].to_numpy(), "bin": b,
                      "t": series[col].to_numpy(), "raw": series["brightness_temp_k"].to_numpy(),
                      "ul2": np.asarray(long_u, dtype=float) ** 2, "us2": np.asarray(short_u, dtype=float) ** 2,
                      "block": series["block"].to_numpy() if "block" in series.columns else np.arange(n)})
    agg = g.groupby(["footprint_id", "bin"], sort=True).agg(temp_k=("t", "mean"), sd=("raw", "std"),
                                                          n_samples=("t", "size"), ul2=("ul2", "mean"),
                                                          us2=("us2", "mean"), block=("block", "first"))
    agg = agg.reset_index()
    # Bins of one contiguous sampling block share its short-term offset.
    per_block = agg.groupby("block")["bin"].transform("size").to_numpy() if "block" in series.columns \
        else np.ones(len(agg), dtype=np.int64)
    sem2 = np.where(agg["n_samples"] > 1, agg["sd"].fillna(0.0) ** 2 / agg["n_samples"], 0.0)
    short2 = agg["us2"].fillna(0.0).to_numpy()
    agg["sem_k"] = np.sqrt(sem2)
    agg["short_term_k"] = np.sqrt(short2)
    agg["block_bins"] = per_block
    # Floor: the RDR's 0.01 K resolution (a bin of one sample has no scatter of its own).
    agg["sigma_k"] = np.maximum(np.sqrt(sem2 + short2 * per_block), 0.01)
    agg["systematic_k"] = np.sqrt(agg["ul2"].fillna(1.5 ** 2))
    agg["ltst_h"] = (agg["bin"] + 0.5) * bin_minutes / 60.0
    return agg[["footprint_id", "bin", "ltst_h", "temp_k", "sigma_k", "n_samples", "sem_k", "short_term_k",
                "block_bins", "systematic_k"]]


def prepare_bins(series: pd.DataFrame, *, lowpass_s: float = 30.0, bin_minutes: float = 5.0,
                 source: str = "series") -> pd.DataFrame:
    """The paper's chain on raw samples: filters, low-pass filter, 5-minute LTST bins."""
    filt = filter_samples(validate_series(series, source), source=source)
    out = bin_series(lowpass(filt, window_s=lowpass_s), bin_minutes=bin_minutes)
    out.attrs["dropped"] = filt.attrs.get("dropped", {})
    return out


def _footprint_sites(footprints: pd.DataFrame, source: str) -> pd.DataFrame:
    cols = {c.lower(): c for c in footprints.columns}
    aliases = {"lat": "lat_deg", "ls": "ls_deg", "latitude": "lat_deg"}
    fp = footprints.rename(columns={cols[a]: b for a, b in aliases.items() if a in cols and b not in cols})
    for col in ("footprint_id", "lat_deg", "ls_deg"):
        if col not in fp.columns:
            raise SchemaError(f"missing required column (has {list(footprints.columns)})", source=source,
                              field=col)
    if "pressure_pa" not in fp.columns and "elevation_m" not in fp.columns:
        raise SchemaError("expected a 'pressure_pa' or an 'elevation_m' column", source=source,
                          field="pressure_pa")
    if fp["footprint_id"].duplicated().any():
        dup = fp["footprint_id"][fp["footprint_id"].duplicated()].iloc[0]
        raise SchemaError(f"expected unique ids, found {dup!r} twice", source=source, field="footprint_id")
    defaults = {"tau": 0.5, "emissivity": 1.0, "slope_deg": 0.0, "slope_azimuth_deg": 0.0}
    out = pd.DataFrame({"footprint_id": fp["footprint_id"].to_numpy()})
    for col in ("lat_deg", "ls_deg", "tau", "pressure_pa", "elevation_m", "emissivity", "slope_deg",
                "slope_azimuth_deg"):
        if col in fp.columns:
            v = float_values(fp[col], col, source)
            if col in ("lat_deg", "ls_deg") and np.any(~np.isfinite(v)):
                raise SchemaError("expected finite degrees, found a missing value", source=source, field=col)
            out[col] = v
        elif col in defaults:
            out[col] = defaults[col]
    if "pressure_pa" in out.columns and "elevation_m" in out.columns:
        out["elevation_m"] = np.where(np.isfinite(out["pressure_pa"]), np.nan, out["elevation_m"])
    return out


def fit_footprints(footprints: pd.DataFrame, series: pd.DataFrame, *, windows=DEFAULT_WINDOWS,
                   lowpass_s: float = 30.0, bin_minutes: float = 5.0, min_bins: int = 4,
                   ci_level: float = CI_LEVEL, model_error_k: float = MODEL_ERROR_K,
                   model_offset_k: float | None = None, absolute: bool = False,
                   grid: TableGrid | None = None,
                   config: ThermalConfig | None = None, cache_dir=None,
                   site_rounding: Mapping[str, float] | None = DEFAULT_SITE_ROUNDING,
                   binned: pd.DataFrame | None = None) -> pd.DataFrame:
    """Fit TI and albedo for every footprint from its GTS series.

    Parameters
    ----------
    footprints : DataFrame or GeoDataFrame
        One row per footprint (schema in the module notes); geometry and other columns are
        kept.
    series : DataFrame
        GTS samples of all footprints (schema in the module notes).
    windows : sequence of (start, end) LTST hours
        Fit windows (default pre-dawn 04:00-06:00, mid-day 11:00-14:00).
    lowpass_s, bin_minutes : float
        Low-pass window (s) and bin width (min).
    min_bins, ci_level, model_error_k, model_offset_k : see :func:`~gisslip.thermal.fit.fit_table` (the
        interval's level, 0.90 by default, is written in the column ``ti_ci_level``).
    absolute : bool, default False
        Widen the interval by the series' long-term (absolute calibration) uncertainty,
        ``systematic_k`` of the bins: for comparing TI with other instruments or models. By
        default the interval holds the errors that differ from footprint to footprint (the
        samples' scatter, the short-term uncertainty, the model's error), which is what
        comparing footprints of the same instrument (the slip model's TI gate) needs.
    grid, config, cache_dir : lookup-table grid, model settings and cache folder.
    site_rounding : mapping or None
        Footprints whose site conditions agree after rounding to these steps share one
        table (the rounded values are used); None = one table per exact site.
    binned : DataFrame, optional
        Already-binned series (output of :func:`prepare_bins`) to skip the filters.

    Returns
    -------
    DataFrame or GeoDataFrame
        ``footprints`` with ``ti, albedo, ti_low, ti_high, rms_k, n_bins, n_windows, fit_flags,
        ti_ci_level``;
        footprints with no usable data get NaN and the flag ``no_data``.
    """
    sites = _footprint_sites(footprints, "footprints")
    bins = prepare_bins(series, lowpass_s=lowpass_s, bin_minutes=bin_minutes) if binned is None else binned
    hours, temps, sig, syst = _bin_matrix(sites, bins, windows, bin_minutes)
    tables = functools.partial(build_table, grid=grid, config=config, cache_dir=cache_dir)
    fits = functools.partial(fit_table, model_error_k=model_error_k, model_offset_k=model_offset_k,
                             windows=windows, min_bins=min_bins, ci_level=ci_level, warn=False)
    columns = _fit_sites(sites, hours, temps, sig, syst if absolute else None, _site_groups(sites, site_rounding),
                         tables, fits)
    out = footprints.copy()
    for name, vals in columns.items():
        out[name] = vals
    out["ti_ci_level"] = ci_level
    _warn_footprint_flags(columns["fit_flags"])
    return out


def _fit_sites(sites: pd.DataFrame, hours: np.ndarray, temps: np.ndarray, sig: np.ndarray, syst: np.ndarray | None,
               site_groups: tuple[pd.DataFrame, dict], tables: Callable[[SiteConditions], LookupTable],
               fits: Callable[..., TIFit]) -> dict[str, np.ndarray]:
    """Fit the footprints with data, one lookup table per group of a site (``tables`` builds it,
    ``fits`` fits its footprints' bin matrices, ``syst`` None leaves the long-term uncertainty
    out): the fit's columns, NaN and the flag ``no_data`` where a footprint has no bin."""
    keys, groups = site_groups
    n = len(sites)
    res = {k: np.full(n, np.nan) for k in ("ti", "albedo", "ti_low", "ti_high", "rms_k")}
    n_used = np.zeros(n, dtype=np.int64)
    n_win = np.zeros(n, dtype=np.int64)
    flags = np.array(["no_data"] * n, dtype=object)
    has_data = np.isfinite(temps).any(axis=1)
    for _, idx in progress(groups.items(), desc="TI fits", total=len(groups), unit="site"):
        idx = np.asarray(idx)
        idx = idx[has_data[idx]]
        if idx.size == 0:
            continue
        fit = fits(tables(_site_of(keys.iloc[idx[0]])), hours, temps[idx],
                   np.where(np.isfinite(sig[idx]), sig[idx], 1.5),
                   systematic_k=None if syst is None else np.where(np.isfinite(syst[idx]), syst[idx], 0.0))
        for name in res:
            res[name][idx] = getattr(fit, name)
        n_used[idx] = fit.n_bins
        n_win[idx] = fit.n_windows
        flags[idx] = fit.flags
    return {**res, "n_bins": n_used, "n_windows": n_win, "fit_flags": flags}


def _bin_matrix(sites: pd.DataFrame, bins: pd.DataFrame, windows,
                bin_minutes: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The binned series as (footprint, bin) matrices over the bins inside the windows:
    bin hours, temperatures, independent and systematic uncertainties (NaN where a footprint
    has no bin)."""
    n_bins_day = int(round(24 * 60 / bin_minutes))
    centres = (np.arange(n_bins_day) + 0.5) * bin_minutes / 60.0
    in_win = np.zeros(n_bins_day, dtype=bool)
    for lo, hi in (windows or [(0.0, 24.0)]):
        in_win |= (centres >= lo) & (centres <= hi)
    cols = np.flatnonzero(in_win)
    pos = {fid: i for i, fid in enumerate(sites["footprint_id"].tolist())}
    row = bins["footprint_id"].map(pos)
    unknown = row.isna()
    if unknown.any():
        warnings.warn(f"{int(bins.loc[unknown, 'footprint_id'].nunique())} footprint id(s) in the series "
                      "are not in the footprints table and were ignored", FitWarning, stacklevel=3)
    col_of_bin = np.full(n_bins_day, -1)
    col_of_bin[cols] = np.arange(cols.size)
    b = bins.loc[~unknown]
    r = b["footprint_id"].map(pos).to_numpy(np.int64)
    c = col_of_bin[np.clip(b["bin"].to_numpy(np.int64), 0, n_bins_day - 1)]
    keep = c >= 0
    temps = np.full((len(sites), cols.size), np.nan)
    sig = np.full((len(sites), cols.size), np.nan)
    syst = np.full((len(sites), cols.size), np.nan)
    temps[r[keep], c[keep]] = b["temp_k"].to_numpy()[keep]
    sig[r[keep], c[keep]] = b["sigma_k"].to_numpy()[keep]
    if "systematic_k" in b.columns:  # binned by an older bin_series: no systematic part
        syst[r[keep], c[keep]] = b["systematic_k"].to_numpy()[keep]
    return centres[cols], temps, sig, syst


def _site_groups(sites: pd.DataFrame,
                 site_rounding: Mapping[str, float] | None) -> tuple[pd.DataFrame, dict]:
    """Site conditions rounded by ``site_rounding``, and the footprints of each distinct site."""
    key_cols = ["lat_deg", "ls_deg", "tau", "pressure_pa" if "pressure_pa" in sites else "elevation_m",
                "elevation_m", "emissivity", "slope_deg", "slope_azimuth_deg"]
    key_cols = [k for k in dict.fromkeys(key_cols) if k in sites.columns]
    keys = sites[key_cols].copy()
    if site_rounding:
        for k, step in site_rounding.items():
            if k in keys.columns and step:
                keys[k] = np.round(keys[k] / step) * step
    return keys, keys.fillna(-9999.0).groupby(key_cols, sort=False).indices


def _site_of(k: pd.Series) -> SiteConditions:
    """The lookup-table site of one row of :func:`_site_groups`' keys."""
    p = k.get("pressure_pa", np.nan)
    return SiteConditions(
        lat_deg=float(k["lat_deg"]), ls_deg=float(k["ls_deg"]), tau=float(k["tau"]),
        pressure_pa=float(p) if np.isfinite(p) else None,
        elevation_m=None if np.isfinite(p) else float(k["elevation_m"]),
        emissivity=float(k["emissivity"]), slope_deg=float(k["slope_deg"]),
        slope_azimuth_deg=float(k["slope_azimuth_deg"]))


def _warn_footprint_flags(flags: np.ndarray) -> None:
    """One FrostWarning for the frosted footprints and one FitWarning for the other flags."""
    n_frost = int(sum("frost" in str(fl).split(",") for fl in flags))
    if n_frost:
        warnings.warn(f"{n_frost} of {len(flags)} footprint fits touch the CO2 frost point; their TI "
                      "is not a clean measurement (flag 'frost' in 'fit_flags')", FrostWarning, stacklevel=3)
    other = [[f for f in str(fl).split(",") if f and f != "frost"] for fl in flags]
    n_flag = sum(bool(x) for x in other)
    if n_flag:
        kinds = sorted({f for x in other for f in x})
        warnings.warn(f"{n_flag} of {len(flags)} footprint fits are flagged ({', '.join(kinds)}); "
                      "see the 'fit_flags' column", FitWarning, stacklevel=3)


def plot_fit(binned: pd.DataFrame, fit: TIFit, site: SiteConditions, *, footprint_id=None,
             windows=DEFAULT_WINDOWS, config: ThermalConfig | None = None, title: str | None = None,
             path: str | Path | None = None):
    """A figure like the paper's Fig. 2: binned GTS data, the bins used (x), the best fit.

    Parameters
    ----------
    binned : DataFrame
        Output of :func:`prepare_bins` (one or many footprints).
    fit : TIFit
        The footprint's fit (scalar fields).
    site : SiteConditions
        The footprint's site conditions (for the model curve).
    footprint_id : optional
        Which footprint of ``binned`` to draw (default: the only one).
    path : path, optional
        Also save the figure there (atomically; format from the suffix).

    Returns
    -------
    matplotlib.figure.Figure
        Drawn on the Agg canvas (no display needed).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from gisslip._atomic import atomic_path

    b = binned if footprint_id is None else binned[binned["footprint_id"] == footprint_id]
    fig = Figure(figsize=(7.0, 4.2))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    h = b["ltst_h"].to_numpy()
    t = b["temp_k"].to_numpy()
    used = np.zeros(h.shape, dtype=bool)
    for lo, hi in windows or [(0.0, 24.0)]:
        used |= (h >= lo) & (h <= hi)
    ax.errorbar(h, t, yerr=b["sigma_k"].to_numpy() if "sigma_k" in b else None, fmt="o", ms=3,
                color="0.45", ecolor="0.8", label="GTS 5-min bins")
    ax.plot(h[used], t[used], "x", color="C3", ms=8, mew=2, label="bins used in the fit")
    if np.isfinite(fit.ti):
        hh = np.linspace(0.0, 24.0, 289)
        curve = diurnal_temperature(fit.ti, fit.albedo, hours=hh, config=config, **{
            k: v for k, v in site.model_kwargs().items()})
        ax.plot(hh, curve, "-", color="C0",
                label=f"model: TI {fit.ti:.0f} [{fit.ti_low:.0f}, {fit.ti_high:.0f}], A {fit.albedo:.2f}")
    for lo, hi in windows or []:
        ax.axvspan(lo, hi, color="C1", alpha=0.08)
    ax.set_xlim(0, 24)
    ax.set_xticks(range(0, 25, 3))
    ax.set_xlabel("local true solar time (h)")
    ax.set_ylabel("ground temperature (K)")
    ax.set_title(title or f"GTS fit, RMS {fit.rms_k:.2f} K" + (f" [{fit.flags}]" if fit.flags else ""))
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    if path is not None:
        path = Path(path)
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", dpi=120)
    return fig
