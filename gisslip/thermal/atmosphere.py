"""The Mars atmosphere as KRC models it: pressure, dust opacities, sunlight and IR.

Small broadcasting functions; the settings are those of KRC v4 (Kieffer 2013, JGR Planets
118, 451) as described in ``reference/krc/README.md``:

* Dust opacity ``tau`` is the visible opacity referenced to 546 Pa (KRC's TAUD); the local
  zenith opacity is ``tau * P / 546``.
* Sunlight: one uniform layer of dust, delta-Eddington two-stream (Joseph, Wiscombe &
  Weinman 1976 on the Eddington approximation of Shettle & Weinman 1970) over a Lambert
  surface, single-scattering albedo 0.9, asymmetry 0.5.
* Thermal IR: one grey layer with zenith opacity ``(0.11 + 0.25 tau) P / 546`` and
  absorptivity ``1 - exp(-2 tau_IR)`` (KRC's hemispheric factor is exactly 2 in the code
  that made the reference curves, README section 5).

Examples
--------
>>> round(float(ir_absorptivity(ir_zenith_opacity(0.3, 741.0))), 3)
0.395
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "REFERENCE_PRESSURE_PA",
    "DEFAULT_SCALE_HEIGHT_M",
    "pressure_from_elevation",
    "viking_pressure_factor",
    "seasonal_pressure",
    "local_visible_opacity",
    "ir_zenith_opacity",
    "ir_absorptivity",
    "delta_eddington",
]

#: Global annual-mean surface pressure at 0 km (KRC PTOTAL), Pa; ``tau`` refers to it.
REFERENCE_PRESSURE_PA = 546.0
#: Scale height of the elevation-to-pressure model, m: H = R T / (M g) with T = 200 K
#: (KRC's first-season TATM), M = 43.5 g/mol, g = 3.727 m s^-2.
DEFAULT_SCALE_HEIGHT_M = 8.3144598 * 200.0 / (0.0435 * 3.727)


def pressure_from_elevation(elevation_m: ArrayLike, *, p0_pa: float = REFERENCE_PRESSURE_PA,
                            scale_height_m: float = DEFAULT_SCALE_HEIGHT_M) -> NDArray:
    """Annual-mean surface pressure at an elevation above the Mars datum, Pa.

    ``P = p0 exp(-z / H)``: KRC's annual-mean 546 Pa at 0 km and a 10.26 km scale height
    (200 K atmosphere). The model itself, given only an elevation, uses the seasonal
    :func:`seasonal_pressure` (KRC's Viking-Lander curve, 468-619 Pa at 0 km); pass
    ``pressure_pa`` where the local pressure is known (REMS measures it), which is better
    than any elevation model.

    Examples
    --------
    >>> round(float(pressure_from_elevation(-4500.0)))
    847
    """
    return p0_pa * np.exp(-np.asarray(elevation_m, dtype=float) / scale_height_m)


# The Viking-Lander seasonal pressure curves as 5-harmonic fits over the Mars year (Tillman
# et al. 1993, JGR 98(E6), 10963): VL1 year 1, VL1 year 2, VL2; mean pressure (hPa), then the
# amplitude (hPa) and phase (deg) of each harmonic. KRC (KPREF = 1) normalises each set by its
# mean and averages the three; the year starts at Ls 330.24.
_VL_MEAN_HPA = np.array([7.936, 7.942, 8.663])
_VL_AMP_HPA = np.array([[0.661, 0.574, 0.113, 0.065, 0.014],
                        [0.658, 0.557, 0.096, 0.056, 0.015],
                        [0.798, 0.613, 0.114, 0.063, 0.018]])
_VL_PHASE_DEG = np.array([[91.96, -129.23, -66.20, -4.04, 25.60],
                          [91.37, -131.80, -75.58, -8.78, 24.22],
                          [93.59, -131.37, -67.50, -17.19, 98.84]])
_VL_LS0_DEG = 330.24


def viking_pressure_factor(ls_deg: ArrayLike) -> NDArray:
    """KRC's normalised, averaged Viking-Lander seasonal pressure curve (annual mean 1).

    Multiply by 546 Pa for the pressure at 0 km; it ranges 0.86-1.13 over the year.

    Examples
    --------
    >>> round(float(546.0 * viking_pressure_factor(150.0)), 1)  # KRC: 468.3 Pa
    468.3
    """
    from gisslip.thermal.orbit import year_fraction_from_ls

    amp = (_VL_AMP_HPA / _VL_MEAN_HPA[:, None]).mean(axis=0)
    phase = np.radians(_VL_PHASE_DEG.mean(axis=0))
    arg = 2.0 * np.pi * year_fraction_from_ls(ls_deg, _VL_LS0_DEG)
    out = np.ones_like(arg)
    for i in range(amp.size):
        out = out + amp[i] * np.sin((i + 1) * arg + phase[i])
    return out


def seasonal_pressure(elevation_m: ArrayLike, ls_deg: ArrayLike, *,
                      p0_pa: float = REFERENCE_PRESSURE_PA,
                      scale_height_m: float = DEFAULT_SCALE_HEIGHT_M) -> NDArray:
    """Surface pressure at an elevation and season, Pa: KRC's Viking-Lander curve scaled by
    elevation, ``P = p0 f_VL(Ls) exp(-z / H)``.

    This is what the model uses when no measured pressure is given. (KRC's own H follows the
    previous season's atmosphere temperature, 7-11 km; the fixed 10.26 km here is its 200 K
    first-season value.)

    Examples
    --------
    >>> round(float(seasonal_pressure(-2000.0, 280.0)))
    740
    """
    return (pressure_from_elevation(elevation_m, p0_pa=p0_pa, scale_height_m=scale_height_m)
            * viking_pressure_factor(ls_deg))


def local_visible_opacity(tau: ArrayLike, pressure_pa: ArrayLike,
                          p_ref_pa: float = REFERENCE_PRESSURE_PA) -> NDArray:
    """Local zenith visible dust opacity: ``tau`` (referenced to ``p_ref_pa``) times P / p_ref."""
    return np.asarray(tau, dtype=float) * np.asarray(pressure_pa, dtype=float) / p_ref_pa


def ir_zenith_opacity(tau: ArrayLike, pressure_pa: ArrayLike, *, gas_opacity: float = 0.11,
                      dust_ir_ratio: float = 0.25, p_ref_pa: float = REFERENCE_PRESSURE_PA) -> NDArray:
    """Zenith thermal-IR opacity, KRC's ``(CABR + TAUD TAURAT) P / PTOTAL``.

    Parameters
    ----------
    tau : array_like
        Visible dust opacity referenced to ``p_ref_pa``.
    pressure_pa : array_like
        Local surface pressure, Pa.
    gas_opacity : float, default 0.11
        IR opacity of the dust-free gas at ``p_ref_pa`` (CABR).
    dust_ir_ratio : float, default 0.25
        Ratio of dust IR to visible opacity (TAURAT).
    """
    return ((gas_opacity + np.asarray(tau, dtype=float) * dust_ir_ratio)
            * np.asarray(pressure_pa, dtype=float) / p_ref_pa)


def ir_absorptivity(tau_ir_zenith: ArrayLike, factor: float = 2.0) -> NDArray:
    """IR absorptivity (= emissivity) of the one-layer atmosphere, ``1 - exp(-factor tau_IR)``.

    ``factor = 2`` is what KRC v2.4-v4.0 actually use (README section 5).
    """
    return 1.0 - np.exp(-factor * np.asarray(tau_ir_zenith, dtype=float))


def delta_eddington(mu0: ArrayLike, tau_vis: ArrayLike, surface_albedo: ArrayLike, *,
                    ssa: float = 0.9, asymmetry: float = 0.5) -> tuple[NDArray, NDArray, NDArray]:
    """Delta-Eddington two-stream sunlight through one dust layer over a Lambert surface.

    Parameters
    ----------
    mu0 : array_like
        Cosine of the solar zenith angle (> 0 where the Sun is up; <= 0 gives zeros).
    tau_vis : array_like
        Local zenith visible opacity of the layer (not yet delta-scaled).
    surface_albedo : array_like
        Lambert albedo of the ground below.
    ssa : float, default 0.9
        Single-scattering albedo of the dust (KRC DUSTA).
    asymmetry : float, default 0.5
        Henyey-Greenstein asymmetry parameter g (KRC ARC2).

    Returns
    -------
    direct, diffuse, absorbed : ndarray
        Per unit solar flux normal to the beam at the top of the atmosphere: the direct beam
        reaching the ground per unit beam area, ``exp(-tau'/mu0)`` (it includes the
        forward-scattered aureole, as KRC's); the diffuse downward flux on a horizontal
        surface at the ground; the flux absorbed by the atmosphere (horizontal surface).

    Notes
    -----
    Delta scaling: ``f = g^2``, ``tau' = (1 - w f) tau``, ``w' = (1 - f) w / (1 - w f)``,
    ``g' = (g - f)/(1 - f)``. The Eddington two-stream equations (Meador & Weaver 1980,
    coefficients gamma_1..4) are solved in closed form with ``F_down(0) = 0`` at the top and
    ``F_up = A (F_down + mu0 direct)`` at the ground. ``mu0`` exactly at the resonance
    ``1/lambda`` is nudged by 1e-6 to avoid 0/0.
    """
    mu0, tau, alb = np.broadcast_arrays(np.asarray(mu0, dtype=float), np.asarray(tau_vis, dtype=float),
                                        np.asarray(surface_albedo, dtype=float))
    up = mu0 > 0.0
    tau_p, w, g = _delta_scaled(tau, ssa, asymmetry)
    gammas = _eddington_coefficients(w, g, np.where(up, mu0, 1.0))
    mu = gammas.mu
    ex, f_dn_bot, f_up_top = _layer_fluxes(tau_p, w, alb, gammas)
    direct = ex
    absorbed = mu - f_up_top - (1.0 - alb) * (f_dn_bot + mu * ex)
    zero = np.zeros_like(mu)
    return (np.where(up, direct, zero), np.where(up, np.maximum(f_dn_bot, 0.0), zero),
            np.where(up, np.maximum(absorbed, 0.0), zero))


def _delta_scaled(tau: NDArray, ssa: float, asymmetry: float) -> tuple[NDArray, float, float]:
    """The layer with its forward-scattering peak taken as unscattered (delta scaling,
    ``f = g^2``): its opacity, single-scattering albedo and asymmetry."""
    f = asymmetry**2
    return (1.0 - ssa * f) * tau, (1.0 - f) * ssa / (1.0 - ssa * f), (asymmetry - f) / (1.0 - f)


class _Eddington(NamedTuple):
    """Meador & Weaver's (1980) Eddington coefficients, the homogeneous solutions' eigenvalue
    and the cosine of the solar zenith angle they were taken at."""

    g1: float
    g2: float
    g3: NDArray
    g4: NDArray
    lam: float
    mu: NDArray


def _eddington_coefficients(w: float, g: float, mu: NDArray) -> _Eddington:
    """The Eddington two-stream coefficients gamma_1..4 of a layer of single-scattering
    albedo ``w`` and asymmetry ``g`` at ``mu``, nudged by 1e-6 off the resonance ``1/lambda``
    (where the particular solution is 0/0)."""
    g1 = (7.0 - w * (4.0 + 3.0 * g)) / 4.0
    g2 = -(1.0 - w * (4.0 - 3.0 * g)) / 4.0
    lam = np.sqrt(g1 * g1 - g2 * g2)
    mu = np.where(np.abs(mu * lam - 1.0) < 1e-6, mu + 1e-6, mu)
    g3 = (2.0 - 3.0 * g * mu) / 4.0
    return _Eddington(g1=g1, g2=g2, g3=g3, g4=1.0 - g3, lam=lam, mu=mu)


def _layer_fluxes(tau_p: NDArray, w: float, alb: NDArray, e: _Eddington) -> tuple[NDArray, NDArray, NDArray]:
    """The two-stream equations solved in closed form with no diffuse flux down at the top and
    a Lambert ground at the bottom, per unit normal flux: the direct beam's transmission
    ``exp(-tau'/mu0)``, the diffuse flux down at the ground and the flux up at the top."""
    g1, g2, g3, g4, lam, mu = e
    # Particular solution F_up,down = Z_up,down exp(-t / mu0) for unit normal flux.
    det = 1.0 / mu**2 - lam**2
    z_up = w * (g3 * (1.0 / mu - g1) - g2 * g4) / det
    z_dn = -w * (g4 * (g1 + 1.0 / mu) + g2 * g3) / det
    # Homogeneous solutions: eigenvectors (g2, g1 -+ lam) for exp(+-lam t); written with
    # exp(lam (t - tau)) for the growing one so nothing overflows.
    e_tau = np.exp(-lam * tau_p)
    ex = np.exp(-tau_p / mu)
    # Unknowns C1 (growing, referenced at t = tau) and C2 (decaying, at t = 0):
    # F_up(t) = C1 g2 e^{lam(t-tau)} + C2 g2 e^{-lam t} + z_up e^{-t/mu}
    # F_dn(t) = C1 (g1-lam) e^{lam(t-tau)} + C2 (g1+lam) e^{-lam t} + z_dn e^{-t/mu}
    # Top: F_dn(0) = 0.  Bottom: F_up(tau) = A (F_dn(tau) + mu ex).
    a11 = (g1 - lam) * e_tau
    a12 = g1 + lam
    b1 = -z_dn
    a21 = g2 - alb * (g1 - lam)
    a22 = (g2 - alb * (g1 + lam)) * e_tau
    b2 = alb * (z_dn * ex + mu * ex) - z_up * ex
    den = a11 * a22 - a12 * a21
    c1 = (b1 * a22 - a12 * b2) / den
    c2 = (a11 * b2 - a21 * b1) / den
    f_dn_bot = c1 * (g1 - lam) + c2 * (g1 + lam) * e_tau + z_dn * ex
    f_up_top = c1 * g2 * e_tau + c2 * g2 + z_up
    return ex, f_dn_bot, f_up_top
