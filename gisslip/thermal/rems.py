"""TI and albedo per sol from the REMS daily ground-temperature maximum and minimum.

The REMS team's daily summary (``data/rems_daily/REMS_daily_weather.csv``) gives, per sol,
the GTS ground temperature maximum (near mid-day) and minimum (pre-dawn), Ls and the mean
pressure. Each sol therefore gives two equations in two unknowns: the model's diurnal
**maximum** and **minimum** (the extremes of the periodic curve, whatever their times;
about 12:30-13:00 and 05:30-06:00 LTST at Gale) must equal the measured ones. They are
solved for (TI, albedo) by a damped Newton iteration in (log TI, albedo), all sols at once
(each iteration is one batched model run of 3 x n_sols cases: the point and two finite
differences).

CSV quirks handled: newest sol first, ``--`` and empty cells, Ls inside text such as
``"Mars  Month 6 - LS 163°"``, temperatures in whole degrees Celsius.
"""

from __future__ import annotations

import os
import warnings

import numpy as np
import pandas as pd

from gisslip.errors import FrostWarning, InputError, SchemaError
from gisslip.limits import CSV_TABLE_MAX, check_size
from gisslip.thermal.fit import FROST_MARGIN_K
from gisslip.thermal.model import ThermalConfig, solve_diurnal
from gisslip.thermal.orbit import GALE_LAT_DEG, ls_from_msl_sol

__all__ = ["TABLE_I_SOLS", "read_rems_daily", "fit_extremes", "fit_rems_daily"]

#: Sols of the paper's Table I (slip in sand sites).
TABLE_I_SOLS = (528, 606, 672, 683, 709, 747, 923, 978, 983)

_COLS = {"sol": "sol_number", "tmax": "max_ground_temp(°C)", "tmin": "min_ground_temp(°C)",
         "p": "mean_pressure(Pa)", "ls": "mars_date_time"}


def read_rems_daily(path: str | os.PathLike[str]) -> pd.DataFrame:
    """Read the REMS daily summary into ``sol, ls_deg, t_max_k, t_min_k, pressure_pa`` (sorted by sol).

    Rows missing any of the four values are dropped (``attrs["dropped"]`` counts them).

    Raises
    ------
    gisslip.errors.SchemaError
        A missing column or an unparseable Ls.
    """
    check_size(path, CSV_TABLE_MAX, "REMS daily CSV")
    try:
        raw = pd.read_csv(path, dtype=str, keep_default_na=False)
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the CSV ({exc})", source=path) from None
    for col in _COLS.values():
        if col not in raw.columns:
            raise SchemaError(f"missing column (has {list(raw.columns)})", source=path, field=col)
    num = lambda c: pd.to_numeric(raw[c].str.strip().replace({"--": "", "": None}), errors="coerce")  # noqa: E731
    ls = raw[_COLS["ls"]].str.extract(r"LS\s*([0-9]+(?:\.[0-9]+)?)", expand=False)
    if ls.isna().all():
        raise SchemaError("expected Ls as in 'Mars  Month 6 - LS 163°'", source=path, field=_COLS["ls"])
    df = pd.DataFrame({"sol": num(_COLS["sol"]), "ls_deg": pd.to_numeric(ls, errors="coerce"),
                       "t_max_k": num(_COLS["tmax"]) + 273.15, "t_min_k": num(_COLS["tmin"]) + 273.15,
                       "pressure_pa": num(_COLS["p"])})
    reasons = _bad_rows(df)
    ok = ~np.logical_or.reduce([r for _, _, r in reasons]) if len(df) else np.ones(0, bool)
    if not ok.any():
        why = "; ".join(f"{int(r.sum())} with {what}, first {raw[col].iloc[int(np.argmax(r))].strip()!r} in row "
                        f"{int(np.argmax(r))}" for what, col, r in reasons if r.any())
        to_blame = {col for _, col, r in reasons if r.all()}
        raise InputError(f"no sol with a max, min, Ls and pressure: all {len(df)} rows dropped ({why or 'no rows'})",
                         source=path, field=to_blame.pop() if len(to_blame) == 1 else None)
    out = df.loc[ok].sort_values("sol", kind="stable").drop_duplicates("sol").reset_index(drop=True)
    out["sol"] = out["sol"].astype(int)
    out.attrs["dropped"] = int((~ok).sum())
    return out


def _bad_rows(df: pd.DataFrame) -> list[tuple[str, str, np.ndarray]]:
    """(what is wrong, the CSV column at fault, which rows) for every reason a row is dropped:
    a missing value, or one outside what GTS reports (a maximum at or below the minimum too)."""
    tmax, tmin, p, ls, sol = _COLS["tmax"], _COLS["tmin"], _COLS["p"], _COLS["ls"], _COLS["sol"]
    rows = []
    for key, col in (("sol", sol), ("ls_deg", ls), ("t_max_k", tmax), ("t_min_k", tmin), ("pressure_pa", p)):
        rows.append((f"no number in {col}", col, df[key].isna().to_numpy()))
    for key, col in (("t_max_k", tmax), ("t_min_k", tmin)):
        rows.append((f"{col} outside -173.15 to 76.85 \N{DEGREE SIGN}C (100-350 K)", col,
                     (df[key].notna() & ~df[key].between(100, 350)).to_numpy()))
    rows += [(f"{tmax} at or below {tmin}", tmax, (df.t_max_k <= df.t_min_k).to_numpy()),
             (f"{p} outside 100-2000 Pa", p, (df.pressure_pa.notna() & ~df.pressure_pa.between(100, 2000)).to_numpy()),
             (f"an Ls in {ls} outside 0-360", ls, (df.ls_deg.notna() & ~df.ls_deg.between(0, 360)).to_numpy()),
             (f"{sol} not a whole number 0-100000", sol,
              (df.sol.notna() & ~(df.sol.between(0, 100_000) & (df.sol == df.sol.round()))).to_numpy())]
    return rows


def fit_extremes(t_max_k, t_min_k, *, lat_deg, ls_deg, pressure_pa, tau=0.5, emissivity=1.0,
                 ti_bounds=(15.0, 3000.0), albedo_bounds=(0.02, 0.6), tol_k: float = 0.05,
                 max_iter: int = 15, config: ThermalConfig | None = None) -> pd.DataFrame:
    """Solve for (TI, albedo) so the model's diurnal max and min equal the given ones.

    Parameters
    ----------
    t_max_k, t_min_k : array_like
        Daily maximum and minimum surface temperature, K (one per case).
    lat_deg, ls_deg, pressure_pa, tau, emissivity : array_like
        Site conditions (broadcast), see :func:`~gisslip.thermal.model.diurnal_temperature`.
    ti_bounds, albedo_bounds : (float, float)
        Search box; a solution pinned at a bound is flagged ``at_bound``.
    tol_k : float, default 0.05
        Converged when both extremes match to this, K.
    max_iter : int, default 15

    Returns
    -------
    DataFrame
        ``ti, albedo, model_t_max_k, model_t_min_k, converged, fit_flags``.
    """
    tmax = np.asarray(t_max_k, dtype=float)
    tmin = np.asarray(t_min_k, dtype=float)
    n = np.broadcast(tmax, tmin).size
    b = lambda v: np.broadcast_to(np.asarray(v, dtype=float), (n,))  # noqa: E731
    tmax, tmin = b(tmax), b(tmin)
    site = dict(lat_deg=b(lat_deg), ls_deg=b(ls_deg), pressure_pa=b(pressure_pa), tau=b(tau),
                emissivity=b(emissivity))
    lu_lo, lu_hi = np.log(ti_bounds[0]), np.log(ti_bounds[1])
    u = np.full(n, np.log(300.0))
    a = np.full(n, 0.22)
    du, da = 0.03, 0.005
    conv = np.zeros(n, dtype=bool)
    mx = np.full(n, np.nan)
    mn = np.full(n, np.nan)
    act = np.arange(n)  # only cases not yet converged are run again
    for it in range(max_iter + 1):
        m = act.size
        sub = {k: np.tile(v[act], 3) for k, v in site.items()}
        ua, aa = u[act], a[act]
        sol = solve_diurnal(np.exp(np.r_[ua, ua + du, ua]), np.r_[aa, aa, aa + da], config=config,
                            lat_deg=sub["lat_deg"], ls_deg=sub["ls_deg"], pressure_pa=sub["pressure_pa"],
                            tau=sub["tau"], emissivity=sub["emissivity"])
        hi_, lo_ = sol.ts_k.max(axis=-1), sol.ts_k.min(axis=-1)
        mx[act], mn[act] = hi_[:m], lo_[:m]
        r1, r2 = hi_[:m] - tmax[act], lo_[:m] - tmin[act]
        done = (np.abs(r1) < tol_k) & (np.abs(r2) < tol_k)
        conv[act] = done
        if done.all() or it == max_iter:
            break
        step_u, step_a = _newton_step(hi_, lo_, r1, r2, du, da)
        new_u = np.clip(ua + step_u, lu_lo, lu_hi)
        new_a = np.clip(aa + step_a, albedo_bounds[0], albedo_bounds[1])
        # A case pinned at the box that cannot move further is given up (flagged at_bound).
        stuck = (np.abs(new_u - ua) < 1e-6) & (np.abs(new_a - aa) < 1e-6)
        u[act], a[act] = new_u, new_a
        act = act[~done & ~stuck]
        if act.size == 0:
            break
    at_bound = (np.isclose(u, lu_lo) | np.isclose(u, lu_hi) | np.isclose(a, albedo_bounds[0])
                | np.isclose(a, albedo_bounds[1]))
    t_frost = (config or ThermalConfig()).frost.point_k(site["pressure_pa"])
    flags = _extreme_flags(conv, at_bound, tmin, mn, t_frost)
    return pd.DataFrame({"ti": np.exp(u), "albedo": a, "model_t_max_k": mx, "model_t_min_k": mn,
                         "converged": conv, "fit_flags": flags})


def _newton_step(hi_: np.ndarray, lo_: np.ndarray, r1: np.ndarray, r2: np.ndarray, du: float,
                 da: float) -> tuple[np.ndarray, np.ndarray]:
    """Damped Newton step in (log TI, albedo) from the extremes of the base, TI-shifted and
    albedo-shifted runs (``hi_``, ``lo_`` hold the three, one after the other)."""
    m = r1.size
    j11 = (hi_[m:2 * m] - hi_[:m]) / du
    j21 = (lo_[m:2 * m] - lo_[:m]) / du
    j12 = (hi_[2 * m:] - hi_[:m]) / da
    j22 = (lo_[2 * m:] - lo_[:m]) / da
    det = j11 * j22 - j12 * j21
    with np.errstate(divide="ignore", invalid="ignore"):
        step_u = -(j22 * r1 - j12 * r2) / det
        step_a = -(-j21 * r1 + j11 * r2) / det
    bad = ~np.isfinite(step_u) | ~np.isfinite(step_a)
    return (np.where(bad, 0.0, np.clip(step_u, -0.7, 0.7)), np.where(bad, 0.0, np.clip(step_a, -0.1, 0.1)))


def _extreme_flags(conv: np.ndarray, at_bound: np.ndarray, tmin: np.ndarray, model_min: np.ndarray,
                   t_frost: np.ndarray) -> np.ndarray:
    """``at_bound``, ``not_converged`` and ``frost`` flags of each daily fit (FrostWarning if any)."""
    flags = np.where(at_bound, "at_bound", "")
    flags = np.where(~conv & at_bound, "at_bound,not_converged", np.where(~conv, "not_converged", flags))
    # Frost: a measured minimum near the frost point, or a best-fit curve reaching it, is set
    # by CO2 frost rather than by TI.
    frosty = (tmin <= t_frost + FROST_MARGIN_K) | (model_min <= t_frost + 1e-6)
    flags = np.where(frosty, np.where(flags == "", "frost", "frost," + flags.astype(object)), flags)
    if frosty.any():
        warnings.warn(f"{int(frosty.sum())} of {conv.size} daily fits touch the CO2 frost point; their TI is "
                      "not a clean measurement (flag 'frost')", FrostWarning, stacklevel=3)
    return flags


def fit_rems_daily(daily: pd.DataFrame, *, lat_deg: float = GALE_LAT_DEG, tau: float = 0.5,
                   emissivity: float = 1.0, config: ThermalConfig | None = None) -> pd.DataFrame:
    """TI and albedo for every sol of :func:`read_rems_daily` output (one batched solve).

    Ls is recomputed from the sol number (:func:`~gisslip.thermal.orbit.ls_from_msl_sol` at
    12:00 LMST; the CSV's integer Ls is kept as ``ls_rems_deg``); the pressure is the sol's
    measured mean pressure; ``tau`` (referenced to 546 Pa) and ``emissivity`` are fixed.
    """
    if daily.empty:
        raise InputError("no sol with a max, min, Ls and pressure", source="daily")
    # The CSV's Ls is a truncated integer; the sol number gives it to 0.01 deg.
    ls = ls_from_msl_sol(daily["sol"].to_numpy(float), 12.0)
    fit = fit_extremes(daily["t_max_k"].to_numpy(), daily["t_min_k"].to_numpy(), lat_deg=lat_deg,
                       ls_deg=ls, pressure_pa=daily["pressure_pa"].to_numpy(),
                       tau=tau, emissivity=emissivity, config=config)
    out = daily.reset_index(drop=True).rename(columns={"ls_deg": "ls_rems_deg"})
    out.insert(2, "ls_deg", ls)
    return pd.concat([out, fit], axis=1)
