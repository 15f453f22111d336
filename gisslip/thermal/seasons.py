"""Seasonal memory of the ground: the heat flow the earlier seasons leave at the target date.

KRC's normal run moves the Sun through the seasons for about two Mars years before the
output season, so the subsurface remembers earlier seasons (``reference/krc`` section 4).
In a fixed-Ls periodic state the sol-mean heat flow through the surface is zero; with the
seasons it is not: in autumn the ground gives up the heat stored in summer. That heat flow
shifts the whole diurnal curve (0.35 K at TI 100, 1.5 K at TI 1000, more at higher TI).

gisslip computes it on the seasonal time scale and then solves the diurnal periodic state
with that heat flow entering the diurnal column from below (``geothermal_flux_wm2`` per case):

1. sol-mean forcing at 40 dates per Mars year (KRC's season dates): the absorbed sunlight
   and the atmosphere's share with the two-stream of :mod:`gisslip.thermal.atmosphere`,
   the pressure following the Viking-Lander curve through the year;
2. the surface balance on the seasonal scale, with the atmosphere in radiative equilibrium:
   ``S - B Ts^4 + G = 0`` (``S`` the sol-mean radiative input, ``B = eps f_sky sigma
   (1 - beta eps / 2)``, ``G`` the heat flow from below), held at the frost point with a frost
   budget where it would go colder (seasonal CO2 frost);
3. KRC's own season loop on KRC's column (bottom 40.5 diurnal skin depths, insulated): 80
   seasons of 17.17 days ending at the target date, each holding the forcing of its date,
   started isothermal at the first season's equilibrium; each season runs sols (one implicit
   step a sol) until KRC's convergence test passes (3 to 15 sols: the RMS midnight change of
   the layers <= 0.1 K or no longer falling, plus one sol; ``tday8.f`` 908-917), and then
   every layer and the frost are extrapolated to the season's end from their last three
   midnights with KRC's EPRED8 (``tlats8.f`` 745-784). The heat flow is that of the last sol
   of the final season, as KRC's output sol is.

Why KRC's loop and not a converged annual cycle: KRC's two Mars years do not reach the
periodic state of the seasonal wave. Its column starts at the first season's equilibrium
(about two years before the target) and at TI 400-2500 is still 0.5-1.2 K below its
periodic mean after 80 seasons (KRC itself run to 160 seasons: the annual-mean bottom
temperature rises 214.5 -> 215.7 K at TI 2500, latitude -30); and its output sol is the
3rd-15th sol after the forcing jumped to the target date's, not a season mean. A periodic
annual wave (this module's earlier method: 160 implicit steps a year, linearly interpolated
forcing, two years) is the physically converged answer, but it is 0.5-1.3 K off KRC's
curves at latitude -30 (issue 25), where the seasonal wave is large.

The result matches KRC's seasonal runs for Gale within 0.15 K RMS on all 720 cases and the
repository's ``seasons`` set (latitudes -60..+60, slopes to 30 degrees) on its frost-free
cases (see docs/thermal.md).
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from gisslip.thermal import atmosphere as _atm
from gisslip.thermal import orbit as _orbit

__all__ = ["FORCING_DATES_PER_YEAR", "YEAR_SOLS", "seasonal_heat_flow"]

#: Dates per Mars year at which the sol-mean forcing is computed (KRC: 40 seasons a year).
FORCING_DATES_PER_YEAR = 40
#: Length of the Mars year in sols of 88,775 s.
YEAR_SOLS = 686.9957 * 86400.0 / _orbit.SOL_S
_HOURS = (np.arange(32) + 0.5) * 24.0 / 32
_SIGMA = 5.670367e-8


def _forcing(alb, lat, ls_final, tau, p_final, slope, az, atm, insolation) -> tuple[NDArray, NDArray, NDArray]:
    """Sol-mean absorbed sunlight, atmosphere absorption and pressure at the forcing dates,
    each (n_case, n_dates); the last date is the target's."""
    n_d = FORCING_DATES_PER_YEAR
    frac = (np.arange(n_d) - (n_d - 1)) / n_d  # ... -1/40, 0 (years before the target)
    ls_k = _orbit.ls_from_year_fraction(frac[None, :], ls_final[:, None])
    p_k = p_final[:, None] * (_atm.viking_pressure_factor(ls_k)
                              / _atm.viking_pressure_factor(ls_final)[:, None])
    ex = lambda a: np.broadcast_to(a[:, None], ls_k.shape).ravel()  # noqa: E731
    geo = np.column_stack([ex(alb), ex(lat), ls_k.ravel(), ex(tau), p_k.ravel(), ex(slope), ex(az)])
    uniq, inverse = np.unique(np.round(geo, 9), axis=0, return_inverse=True)
    q_s = np.empty(uniq.shape[0])
    q_a = np.empty(uniq.shape[0])
    for s0 in range(0, uniq.shape[0], 2000):
        u = uniq[s0:s0 + 2000]
        sun = insolation(u[:, 0], lat_deg=u[:, 1], ls_deg=u[:, 2], tau=u[:, 3], pressure_pa=u[:, 4],
                         hours=_HOURS, slope_deg=u[:, 5], slope_azimuth_deg=u[:, 6], atmosphere=atm)
        q_s[s0:s0 + 2000] = sun["absorbed"].mean(axis=-1)
        q_a[s0:s0 + 2000] = sun["atmosphere"].mean(axis=-1)
    inverse = inverse.ravel()
    return q_s[inverse].reshape(ls_k.shape), q_a[inverse].reshape(ls_k.shape), p_k


#: KRC's season loop (``tseas8.f``, ``tlats8.f`` 745-784, ``tday8.f`` 908-917): N5 seasons of
#: DELJUL days, each run for at least 3 and at most N3 sols, then extrapolated (``epred8.f``).
KRC_SEASONS = 80
KRC_DELJUL_DAYS = 17.174822
KRC_MAX_SOLS = 15
KRC_DTMAX_K = 0.1
KRC_DDT = 0.002


@numba.njit(cache=True)
def _epred(y1, y2, y3, x, lo, hi):
    """KRC's EPRED8: extrapolate y1, y2, y3 (one sol apart) ``x`` sols beyond y3."""
    d2 = y3 - y2
    d1 = y2 - y1
    r = d2 / d1 if d1 != 0.0 else 1.0
    if 0.0 < r < 1.0:
        yp = y3 + d2 / (1.0 / r - 1.0) * (1.0 - r ** x)
    else:
        yp = y3 + x * d2
    return min(hi, max(yp, lo))


@numba.njit(cache=True)
def _sol_step(T, ts, mass, s, b, kk_fac, h, d, c, tf, frost_on, latent_dt, e, f):
    """One implicit step (``c`` = pi dt in sols) of the column ``T`` under the sol-mean
    balance s - b Ts^4 + G = 0 (at the frost point with a frost budget); returns (Ts, mass)."""
    n_lay = h.shape[0]
    for i in range(n_lay - 1, -1, -1):
        diag = h[i] + c / d[i]
        rhs = h[i] * T[i]
        if i < n_lay - 1:
            a_dn = c / d[i + 1]
            diag += a_dn * (1.0 - f[i + 1])
            rhs += a_dn * e[i + 1]
        e[i] = rhs / diag
        f[i] = (c / d[i]) / diag
    kk = kk_fac * (1.0 - f[0])
    ke = kk_fac * e[0]
    if frost_on and mass > 0.0:
        ts = tf
    else:
        x = ts
        for _ in range(30):
            x3 = x * x * x
            dx = (s - b * x3 * x + ke - kk * x) / (4.0 * b * x3 + kk)
            x += dx
            if abs(dx) < 1e-8:
                break
        ts = x
        if frost_on and ts < tf:
            ts = tf
    if frost_on and ts == tf:
        mass = max(mass - (s - b * tf ** 4 + ke - kk * tf) * latent_dt, 0.0)
    T[0] = e[0] + f[0] * ts
    for i in range(1, n_lay):
        T[i] = e[i] + f[i] * T[i - 1]
    return ts, mass


@numba.njit(cache=True, fastmath=False, parallel=True)
def _march_krc_seasons(src, loss, surf_k, h, d, t_frost, frost_on, latent, sol_s, heat_out, frost_out, seen_out):
    """KRC's season loop on the sol-mean column: season j holds the forcing of its date, runs
    sols of one implicit step until KRC's convergence test passes (3 to 15 sols), then every
    layer (and the frost) is extrapolated to the season's end from its last three midnights.
    ``seen_out``: the sol-mean surface's closest approach to the frost point over the last
    Mars year of the run (K; 0 where frost formed in any sol of the run)."""
    n_case, n_d = src.shape
    n_lay = h.shape[0]
    fp_total = KRC_DELJUL_DAYS * 86400.0 / sol_s  # sols in a season
    c = np.pi  # one sol
    latent_dt = sol_s / latent
    for ic in numba.prange(n_case):
        kk_fac = surf_k[ic] / d[0]
        tf = t_frost[ic]
        k_first = (n_d - 1) - ((KRC_SEASONS - 1) % n_d)
        t0 = (max(src[ic, k_first], 0.0) / loss[ic, k_first]) ** 0.25
        if frost_on and t0 < tf:
            t0 = tf
        T = np.full(n_lay, max(t0, 50.0))
        ts = T[0]
        mass = 0.0
        seen = 0.0
        close = 1e9
        e = np.empty(n_lay)
        f = np.empty(n_lay)
        mids = np.empty((KRC_MAX_SOLS + 1, n_lay))
        frost_mid = np.empty(KRC_MAX_SOLS + 1)
        for j in range(1, KRC_SEASONS + 1):
            k = (n_d - 1) - ((KRC_SEASONS - j) % n_d)
            s = src[ic, k]
            b = loss[ic, k]
            mids[0, :] = T
            frost_mid[0] = mass
            dtm_prev = -1.0
            last_day = False
            n_sol = 0
            for jj in range(1, KRC_MAX_SOLS + 1):
                ts, mass = _sol_step(T, ts, mass, s, b, kk_fac, h, d, c, tf, frost_on, latent_dt, e, f)
                mids[jj, :] = T
                frost_mid[jj] = mass
                seen = max(seen, mass)
                if j > KRC_SEASONS - n_d:
                    close = min(close, ts - tf)
                n_sol = jj
                dtm = 0.0
                for i in range(n_lay):
                    dtm += (mids[jj, i] - mids[jj - 1, i]) ** 2
                dtm = np.sqrt(dtm / n_lay)
                if last_day and (dtm <= dtm_prev or dtm <= KRC_DTMAX_K or jj >= KRC_MAX_SOLS):
                    break
                zd = max(dtm_prev, 1e-6)
                last_day = ((abs(1.0 - dtm / zd) <= KRC_DDT or dtm <= KRC_DTMAX_K) and jj >= 2) \
                    or jj == KRC_MAX_SOLS - 1
                dtm_prev = dtm
            if j == KRC_SEASONS:
                break
            fp = fp_total - n_sol
            lo = tf if frost_on else 0.0
            for i in range(n_lay):
                if n_sol >= 2:
                    T[i] = _epred(mids[n_sol - 2, i], mids[n_sol - 1, i], mids[n_sol, i], fp, lo, 1e9)
                else:
                    T[i] = max(mids[1, i] + fp * (mids[1, i] - mids[0, i]), lo)
            if frost_on:
                mass = _epred(frost_mid[n_sol - 2], frost_mid[n_sol - 1], frost_mid[n_sol], fp, 0.0, 9999.0)
        heat_out[ic] = kk_fac * (T[0] - ts)  # the last sol's heat flow up into the surface, W m^-2
        frost_out[ic] = mass
        seen_out[ic] = 0.0 if seen > 0.0 else close


def seasonal_heat_flow(*, ti, albedo, emissivity, lat_deg, ls_deg, tau, pressure_pa, slope_deg,
                       slope_azimuth_deg, sky, t_frost, frost_on, latent, atm, period_s, grid,
                       insolation) -> tuple[NDArray, NDArray, NDArray]:
    """Heat flow from below into the surface at the target date (W m^-2, > 0 upward), the
    seasonal frost on the ground then (kg m^-2), and the sol-mean surface's closest approach
    to the frost point over the last Mars year (K, 0 where the sol-mean seasons reach it),
    for flat arrays of cases.

    ``grid`` is KRC's seasonal layer grid in diurnal skin depths; ``insolation`` is
    :func:`gisslip.thermal.model.insolation` (passed in to keep the modules one-way).
    """
    q_s, q_a, p_k = _forcing(albedo, lat_deg, ls_deg, tau, pressure_pa, slope_deg, slope_azimuth_deg,
                             atm, insolation)
    tau_ir = _atm.ir_zenith_opacity(tau[:, None], p_k, gas_opacity=atm.ir_gas_opacity,
                                    dust_ir_ratio=atm.ir_dust_ratio, p_ref_pa=atm.reference_pressure_pa)
    beta = _atm.ir_absorptivity(tau_ir, atm.ir_opacity_factor)
    e_sky = (emissivity * sky * _SIGMA)[:, None]
    # Sol-mean balance with the atmosphere in radiative equilibrium (the kernel's start state):
    # surface gains q_s + e_sky q_a / (2 sigma) and loses e_sky (1 - beta eps / 2) Ts^4.
    src = q_s + e_sky * q_a / (2.0 * _SIGMA)
    loss = e_sky * (1.0 - 0.5 * beta * emissivity[:, None])
    surf_k = ti * np.sqrt(np.pi / period_s)
    d = np.empty_like(grid.thickness)
    d[0] = grid.centre[0]
    d[1:] = np.diff(grid.centre)
    heat = np.empty(ti.size)
    frost = np.empty(ti.size)
    seen = np.empty(ti.size)
    _march_krc_seasons(np.ascontiguousarray(src), np.ascontiguousarray(loss), surf_k, grid.thickness, d,
                       t_frost, bool(frost_on), float(latent), float(period_s), heat, frost, seen)
    return heat, frost, seen
