"""Seasonal memory of the ground: the heat flow the earlier seasons leave at the target date.

KRC's normal run moves the Sun through the seasons for about two Mars years before the
output season, so the subsurface remembers earlier seasons (``reference/krc`` section 4).
In a fixed-Ls periodic state the sol-mean heat flow through the surface is zero; with the
seasons it is not: in autumn the ground gives up the heat stored in summer. That heat flow
shifts the whole diurnal curve (0.35 K at TI 100, 1.5 K at TI 1000, more at higher TI).

gisslip computes it on the seasonal time scale and then solves the diurnal periodic state
with that heat flow entering the diurnal column from below (``geothermal_flux_wm2`` per case):

1. sol-mean forcing at 40 dates per Mars year (KRC's season length): the absorbed sunlight
   and the atmosphere's share with the two-stream of :mod:`gisslip.thermal.atmosphere`,
   the pressure following the Viking-Lander curve through the year;
2. the surface balance on the seasonal scale, with the atmosphere in radiative equilibrium:
   ``S - B Ts^4 + G = 0`` (``S`` the sol-mean radiative input, ``B = eps f_sky sigma
   (1 - beta eps / 2)``, ``G`` the heat flow from below), held at the frost point with a frost
   budget where it would go colder (seasonal CO2 frost);
3. the conduction of KRC's column (bottom 40.5 diurnal skin depths, insulated), 160 implicit
   steps per Mars year, for two years ending at the target date (the start transient decays
   in about 200 sols).

The result matches KRC's seasonal runs for Gale within 0.5 K RMS on all 720 cases (see
docs/thermal.md).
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
_STEPS_PER_YEAR = 160
_YEARS = 2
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


@numba.njit(cache=True, fastmath=False, parallel=True)
def _march_seasons(src, loss, surf_k, h, d, t_frost, frost_on, latent, sol_s, steps_per_year, years,
                   heat_out, frost_out):
    """Implicit conduction over the seasons; the surface solves src - loss Ts^4 + G = 0."""
    n_case, n_d = src.shape
    n_lay = h.shape[0]
    n_steps = steps_per_year * years
    dt = 1.0 / steps_per_year * n_d  # in forcing-date units
    c = np.pi * (1.0 / steps_per_year) * YEAR_SOLS  # pi dt in sols (scaled heat equation)
    for ic in numba.prange(n_case):
        K = surf_k[ic]
        tf = t_frost[ic]
        t_mean = 0.0
        for k in range(n_d):
            t_mean += (max(src[ic, k], 0.0) / loss[ic, k]) ** 0.25
        t_mean /= n_d
        if frost_on and t_mean < tf:
            t_mean = tf
        T = np.full(n_lay, max(t_mean, 50.0))
        ts = T[0]
        mass = 0.0
        e = np.empty(n_lay)
        f = np.empty(n_lay)
        for n in range(1, n_steps + 1):
            # Forcing at the end of the step (periodic linear interpolation between dates).
            pos = (n - n_steps) * dt + (n_d - 1)
            pos = pos % n_d
            k0 = int(pos)
            w = pos - k0
            k1 = (k0 + 1) % n_d
            s = src[ic, k0] * (1.0 - w) + src[ic, k1] * w
            b = loss[ic, k0] * (1.0 - w) + loss[ic, k1] * w
            # Implicit Euler: bottom-up elimination T_i = e_i + f_i T_{i-1}.
            for i in range(n_lay - 1, -1, -1):
                diag = h[i] + c / d[i]
                rhs = h[i] * T[i]
                if i < n_lay - 1:
                    a_dn = c / d[i + 1]
                    diag += a_dn * (1.0 - f[i + 1])
                    rhs += a_dn * e[i + 1]
                e[i] = rhs / diag
                f[i] = (c / d[i]) / diag
            kk = K / d[0] * (1.0 - f[0])
            ke = K / d[0] * e[0]
            if frost_on and mass > 0.0:
                ts = tf
            else:
                x = ts
                for _ in range(30):
                    x3 = x * x * x
                    phi = s - b * x3 * x + ke - kk * x
                    dx = phi / (4.0 * b * x3 + kk)
                    x += dx
                    if abs(dx) < 1e-8:
                        break
                ts = x
                if frost_on and ts < tf:
                    ts = tf
            if frost_on and ts == tf:
                net = s - b * tf ** 4 + ke - kk * tf  # W m^-2 into the frost
                mass = max(mass - net * (YEAR_SOLS / steps_per_year) * sol_s / latent, 0.0)
            T[0] = e[0] + f[0] * ts
            for i in range(1, n_lay):
                T[i] = e[i] + f[i] * T[i - 1]
        heat_out[ic] = K / d[0] * (T[0] - ts)  # sol-mean heat flow up into the surface, W m^-2
        frost_out[ic] = mass


def seasonal_heat_flow(*, ti, albedo, emissivity, lat_deg, ls_deg, tau, pressure_pa, slope_deg,
                       slope_azimuth_deg, sky, t_frost, frost_on, latent, atm, period_s, grid,
                       insolation) -> tuple[NDArray, NDArray]:
    """Heat flow from below into the surface at the target date (W m^-2, > 0 upward) and the
    seasonal frost on the ground then (kg m^-2), for flat arrays of cases.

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
    _march_seasons(np.ascontiguousarray(src), np.ascontiguousarray(loss), surf_k, grid.thickness, d,
                   t_frost, bool(frost_on), float(latent), float(period_s), _STEPS_PER_YEAR, _YEARS,
                   heat, frost)
    return heat, frost
