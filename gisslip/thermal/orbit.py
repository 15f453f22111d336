"""Mars orbit, solar geometry and local time: small broadcasting functions.

Everything here is plain numpy and broadcasts like a ufunc. Angles are degrees, times are
hours of local true solar time (LTST, 12:00 = the Sun on the meridian) unless a name says
otherwise.

* Season: Ls from a Mars Sol Date or a Curiosity mission sol with the Allison & McEwen
  (2000, Planet. Space Sci. 48, 215) series; the equation of time from the same paper.
* Sun: declination from Ls with obliquity 25.19 deg; heliocentric distance from a Kepler
  ellipse (a = 1.5237 AU, e = 0.0934, Ls of perihelion 251 deg).
* Geometry: cosine of the solar incidence on a flat or sloped surface, sunrise and sunset.

Examples
--------
>>> round(float(ls_from_msl_sol(0.0)), 1)
150.6
>>> round(float(sun_distance_au(90.0)), 4)
1.6567
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "SOL_S",
    "OBLIQUITY_DEG",
    "SEMI_MAJOR_AU",
    "ECCENTRICITY",
    "LS_PERIHELION_DEG",
    "GALE_LON_EAST_DEG",
    "GALE_LAT_DEG",
    "msd_from_jd_tt",
    "ls_from_msd",
    "ls_from_msl_sol",
    "equation_of_time_deg",
    "ltst_from_lmst",
    "subsolar_latitude_deg",
    "sun_distance_au",
    "year_fraction_from_ls",
    "ls_from_year_fraction",
    "mean_anomaly_from_ls",
    "ls_from_mean_anomaly",
    "cos_incidence",
    "sunrise_sunset_ltst",
]

#: Length of the mean solar day on Mars, s.
SOL_S = 88_775.244
#: Obliquity of Mars' spin axis, deg.
OBLIQUITY_DEG = 25.19
#: Semi-major axis of Mars' orbit, AU.
SEMI_MAJOR_AU = 1.5237
#: Eccentricity of Mars' orbit.
ECCENTRICITY = 0.0934
#: Areocentric longitude of perihelion, deg.
LS_PERIHELION_DEG = 251.0
#: Curiosity's landing site (Bradbury Landing), planetocentric east longitude and latitude.
GALE_LON_EAST_DEG = 137.4417
GALE_LAT_DEG = -4.5895

# Mars Sol Date epoch and ratio (Allison & McEwen 2000, eq. 32), with JD in TT.
_MSD_JD0 = 2405522.0028779
_MSD_RATIO = 1.0274912517
_JD_J2000 = 2451545.0
# Curiosity touched down at 2012-08-06 05:17:57 UTC (spacecraft event time); TT - UTC was
# 67.184 s then. Mission sols count local mean solar days at Gale, landing sol = sol 0.
_MSL_LANDING_JD_TT = 2456145.5 + (5 * 3600 + 17 * 60 + 57 + 67.184) / 86400.0

# Planetary perturbation terms of Allison & McEwen (2000) table 5: amplitude (deg),
# period (Julian years), phase (deg).
_PBS = np.array([
    (0.0071, 2.2353, 49.409),
    (0.0057, 2.7543, 168.173),
    (0.0039, 1.1177, 191.837),
    (0.0037, 15.7866, 21.736),
    (0.0021, 2.1354, 15.704),
    (0.0020, 2.4694, 95.528),
    (0.0018, 32.8493, 49.095),
])


def _mean_anomaly_and_eoc(dt_j2000: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Mean anomaly, fictitious mean sun and equation of centre (all deg)."""
    m = 19.3871 + 0.52402073 * dt_j2000
    alpha_fms = 270.3871 + 0.524038496 * dt_j2000
    pbs = np.zeros_like(dt_j2000)
    for amp, tau_yr, phi in _PBS:
        pbs = pbs + amp * np.cos(np.radians(0.985626 * dt_j2000 / tau_yr + phi))
    mr = np.radians(m)
    eoc = ((10.691 + 3.0e-7 * dt_j2000) * np.sin(mr) + 0.623 * np.sin(2 * mr)
           + 0.050 * np.sin(3 * mr) + 0.005 * np.sin(4 * mr) + 0.0005 * np.sin(5 * mr) + pbs)
    return m, alpha_fms, eoc


def msd_from_jd_tt(jd_tt: ArrayLike) -> NDArray:
    """Mars Sol Date from a Julian date in terrestrial time (TT).

    Parameters
    ----------
    jd_tt : array_like
        Julian date, TT, days.

    Returns
    -------
    ndarray
        Mars Sol Date (MSD), sols.
    """
    return (np.asarray(jd_tt, dtype=float) - _MSD_JD0) / _MSD_RATIO


def ls_from_msd(msd: ArrayLike) -> NDArray:
    """Areocentric solar longitude Ls at a Mars Sol Date.

    Parameters
    ----------
    msd : array_like
        Mars Sol Date, sols.

    Returns
    -------
    ndarray
        Ls in [0, 360), deg.
    """
    jd = np.asarray(msd, dtype=float) * _MSD_RATIO + _MSD_JD0
    _, alpha_fms, eoc = _mean_anomaly_and_eoc(jd - _JD_J2000)
    return np.mod(alpha_fms + eoc, 360.0)


def _msl_sol0_midnight_msd() -> float:
    msd_land = float(msd_from_jd_tt(_MSL_LANDING_JD_TT))
    lmst_land_h = np.mod(24.0 * (msd_land % 1.0) + GALE_LON_EAST_DEG / 15.0, 24.0)
    return msd_land - lmst_land_h / 24.0


_MSL_SOL0_MIDNIGHT_MSD = _msl_sol0_midnight_msd()


def ls_from_msl_sol(sol: ArrayLike, lmst_h: ArrayLike = 12.0) -> NDArray:
    """Ls on a Curiosity (MSL) mission sol.

    Parameters
    ----------
    sol : array_like
        Mission sol number (landing sol = 0; fractions allowed).
    lmst_h : array_like, default 12.0
        Local mean solar time at Gale within the sol, hours.

    Returns
    -------
    ndarray
        Ls in [0, 360), deg. Sol 0 is at Ls 150.6-150.7 in Mars Year 31.

    Notes
    -----
    Mission sols are local mean solar days at Gale (137.44 deg E), starting at local mean
    midnight before landing; the landing instant fixes the offset to the Mars Sol Date.
    """
    msd = _MSL_SOL0_MIDNIGHT_MSD + np.asarray(sol, dtype=float) + np.asarray(lmst_h, dtype=float) / 24.0
    return ls_from_msd(msd)


#: TT - UTC (s) from each UTC date on (leap seconds of 2012-07-01, 2015-07-01, 2017-01-01).
_TT_MINUS_UTC = ((2456109.5, 67.184), (2457204.5, 68.184), (2457754.5, 69.184))


def utc_jd_from_msl_sol(sol: ArrayLike, lmst_h: ArrayLike = 0.0) -> NDArray:
    """Julian date (UTC) of a local mean solar time on a Curiosity (MSL) mission sol.

    The inverse of the Mars Sol Date of :func:`ls_from_msl_sol`, with the leap seconds since
    landing (sols before 2012-07-01 UTC read 67.184 s too).

    Examples
    --------
    >>> import datetime as dt
    >>> jd = float(utc_jd_from_msl_sol(0.0, 15.0 + 0.2 / 60))  # landing at about 15:00 LMST
    >>> (dt.datetime(2000, 1, 1, 12) + dt.timedelta(days=jd - 2451545.0)).strftime("%Y-%m-%d %H:%M")
    '2012-08-06 05:...'
    """
    msd = _MSL_SOL0_MIDNIGHT_MSD + np.asarray(sol, dtype=float) + np.asarray(lmst_h, dtype=float) / 24.0
    jd_tt = msd * _MSD_RATIO + _MSD_JD0
    starts = np.array([d for d, _ in _TT_MINUS_UTC])
    offsets = np.array([o for _, o in _TT_MINUS_UTC])
    offset = offsets[np.clip(np.searchsorted(starts, jd_tt, side="right") - 1, 0, len(offsets) - 1)]
    return jd_tt - offset / 86400.0


def equation_of_time_deg(msd: ArrayLike) -> NDArray:
    """Equation of time (true minus mean solar time) at a Mars Sol Date, deg of hour angle.

    Allison & McEwen (2000) eq. 20; divide by 15 for hours.
    """
    jd = np.asarray(msd, dtype=float) * _MSD_RATIO + _MSD_JD0
    _, alpha_fms, eoc = _mean_anomaly_and_eoc(jd - _JD_J2000)
    ls = np.radians(alpha_fms + eoc)
    return 2.861 * np.sin(2 * ls) - 0.071 * np.sin(4 * ls) + 0.002 * np.sin(6 * ls) - eoc


def ltst_from_lmst(lmst_h: ArrayLike, msd: ArrayLike) -> NDArray:
    """Local true solar time from local mean solar time, hours in [0, 24)."""
    return np.mod(np.asarray(lmst_h, dtype=float) + equation_of_time_deg(msd) / 15.0, 24.0)


def subsolar_latitude_deg(ls_deg: ArrayLike, obliquity_deg: float = OBLIQUITY_DEG) -> NDArray:
    """Solar declination (subsolar latitude), deg: sin(dec) = sin(obliquity) sin(Ls).

    Examples
    --------
    >>> float(subsolar_latitude_deg(90.0))
    25.19
    """
    s = np.sin(np.radians(obliquity_deg)) * np.sin(np.radians(np.asarray(ls_deg, dtype=float)))
    return np.degrees(np.arcsin(s))


def sun_distance_au(ls_deg: ArrayLike, *, semi_major_au: float = SEMI_MAJOR_AU,
                    eccentricity: float = ECCENTRICITY,
                    ls_perihelion_deg: float = LS_PERIHELION_DEG) -> NDArray:
    """Mars-Sun distance from a Kepler ellipse, AU: r = a(1 - e^2) / (1 + e cos(Ls - Ls_p))."""
    nu = np.radians(np.asarray(ls_deg, dtype=float) - ls_perihelion_deg)
    return semi_major_au * (1.0 - eccentricity**2) / (1.0 + eccentricity * np.cos(nu))


def mean_anomaly_from_ls(ls_deg: ArrayLike, *, eccentricity: float = ECCENTRICITY,
                         ls_perihelion_deg: float = LS_PERIHELION_DEG) -> NDArray:
    """Mean anomaly (radians, from perihelion) at Ls, through Kepler's equation."""
    nu = np.radians(np.asarray(ls_deg, dtype=float) - ls_perihelion_deg)
    ecc = 2.0 * np.arctan(np.sqrt((1.0 - eccentricity) / (1.0 + eccentricity)) * np.tan(nu / 2.0))
    return ecc - eccentricity * np.sin(ecc)


def ls_from_mean_anomaly(mean_anomaly_rad: ArrayLike, *, eccentricity: float = ECCENTRICITY,
                         ls_perihelion_deg: float = LS_PERIHELION_DEG) -> NDArray:
    """Ls (deg, in [0, 360)) at a mean anomaly (radians): Kepler's equation by Newton."""
    m = np.asarray(mean_anomaly_rad, dtype=float)
    ecc = m.copy()
    for _ in range(30):  # converges in a few steps for e = 0.09
        ecc = ecc - (ecc - eccentricity * np.sin(ecc) - m) / (1.0 - eccentricity * np.cos(ecc))
    nu = 2.0 * np.arctan(np.sqrt((1.0 + eccentricity) / (1.0 - eccentricity)) * np.tan(ecc / 2.0))
    return np.mod(np.degrees(nu) + ls_perihelion_deg, 360.0)


def year_fraction_from_ls(ls_deg: ArrayLike, ls0_deg: float = 0.0) -> NDArray:
    """Fraction of a Mars year from Ls ``ls0_deg`` to ``ls_deg`` (Kepler's equation), in [0, 1).

    Examples
    --------
    >>> round(float(year_fraction_from_ls(180.0)), 3)  # northern spring + summer are long
    0.556
    """
    return np.mod((mean_anomaly_from_ls(ls_deg) - mean_anomaly_from_ls(ls0_deg)) / (2.0 * np.pi), 1.0)


def ls_from_year_fraction(frac: ArrayLike, ls0_deg: ArrayLike = 0.0) -> NDArray:
    """Ls reached a fraction ``frac`` of a Mars year after Ls ``ls0_deg``, deg.

    Examples
    --------
    >>> round(float(ls_from_year_fraction(year_fraction_from_ls(250.0, 40.0), 40.0)), 6)
    250.0
    """
    return ls_from_mean_anomaly(mean_anomaly_from_ls(ls0_deg) + 2.0 * np.pi * np.asarray(frac, dtype=float))


def cos_incidence(lat_deg: ArrayLike, dec_deg: ArrayLike, ltst_h: ArrayLike,
                  slope_deg: ArrayLike = 0.0, slope_azimuth_deg: ArrayLike = 0.0) -> tuple[NDArray, NDArray]:
    """Cosine of the solar zenith angle and of the incidence on a sloped surface.

    Parameters
    ----------
    lat_deg : array_like
        Planetocentric latitude, deg.
    dec_deg : array_like
        Solar declination (subsolar latitude), deg.
    ltst_h : array_like
        Local true solar time, hours (12 = noon).
    slope_deg : array_like, default 0
        Surface slope from horizontal, deg.
    slope_azimuth_deg : array_like, default 0
        Direction the slope faces (dips toward), deg clockwise from north (90 = east), as
        KRC's slope azimuth.

    Returns
    -------
    cos_zenith, cos_incidence : ndarray
        Both broadcast; neither is clipped at zero (negative = Sun below the horizon or
        behind the slope).
    """
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    dec = np.radians(np.asarray(dec_deg, dtype=float))
    h = np.radians((np.asarray(ltst_h, dtype=float) - 12.0) * 15.0)
    # Sun direction in local east-north-up coordinates.
    east = -np.cos(dec) * np.sin(h)
    north = np.cos(lat) * np.sin(dec) - np.sin(lat) * np.cos(dec) * np.cos(h)
    up = np.sin(lat) * np.sin(dec) + np.cos(lat) * np.cos(dec) * np.cos(h)
    s = np.radians(np.asarray(slope_deg, dtype=float))
    az = np.radians(np.asarray(slope_azimuth_deg, dtype=float))
    cos_i = np.sin(s) * np.sin(az) * east + np.sin(s) * np.cos(az) * north + np.cos(s) * up
    return up, cos_i


def sunrise_sunset_ltst(lat_deg: ArrayLike, dec_deg: ArrayLike) -> tuple[NDArray, NDArray]:
    """Sunrise and sunset for a flat horizon (Sun centre, no refraction), LTST hours.

    Polar day gives (0, 24) and polar night (12, 12).
    """
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    dec = np.radians(np.asarray(dec_deg, dtype=float))
    cos_h0 = np.clip(-np.tan(lat) * np.tan(dec), -1.0, 1.0)
    h0 = np.degrees(np.arccos(cos_h0)) / 15.0
    return 12.0 - h0, 12.0 + h0
