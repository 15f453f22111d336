"""Periodic diurnal surface temperature: 1-D conduction with a KRC-like surface and atmosphere.

The physics is the paper's eqs. 1-4 with KRC's surface and atmosphere (Kieffer 2013):

* Ground: a homogeneous half-space of thermal inertia ``ti`` (J m^-2 K^-1 s^-1/2). Written
  in depths scaled by the diurnal skin depth ``delta = sqrt(k P / (pi rho c))`` the heat
  equation is ``dT/dt = (pi/P) d2T/dx2`` (eq. 4), the same for every TI, and TI enters
  only the surface balance. So one layer grid (KRC's: first layer 0.18 delta thick, each
  next 1.2 times thicker) and one tridiagonal matrix serve every case in a batch.
* Surface (eq. 2, KRC form): ``(1 - A) S_direct + (1 - A) S_diffuse + eps f_sky beta sigma
  Ta^4 + G - eps f_sky sigma Ts^4 = 0`` with ``G = I sqrt(pi/P) (T_1 - Ts) / x_1`` the
  conductive flux from the centre of the first layer (a zero-heat-capacity skin, as KRC).
* Atmosphere: one grey IR layer whose temperature Ta follows
  ``(c_p P/g) dTa/dt = Q_atm + beta sigma (eps Ts^4 - 2 Ta^4)`` (explicit Euler, as KRC),
  sunlight from the delta-Eddington two-stream of :mod:`gisslip.thermal.atmosphere`.
* Time: a theta scheme (Crank-Nicolson by default) with the surface balance solved exactly
  (scalar Newton) at the end of each step; sunlight at the middle of the step; the stored
  value is the state at the end of the step, so the curve sampled at ``24 (n+1)/N`` hours is
  the state after step n (KRC's convention).

Spin-up to the periodic state (stated convergence test)
-------------------------------------------------------
Each case starts isothermal at the radiative-equilibrium temperature of its sol-mean
fluxes. After every sol two corrections act on the two slow modes a plain time march would
take hundreds of sols to settle (the column mean and the atmosphere):

1. every layer's sol-mean is set to the sol-mean surface temperature (the periodic state of
   an insulated column has the same mean at every depth; with a geothermal flux the means
   follow the linear gradient ``q/k``). This is KRC's "reset the lower layers to the mean
   surface temperature", applied every sol;
2. a Newton step on the energy left over from the sol: the column's heat gain and the
   atmosphere's, divided by their radiative derivatives, shift the column and Ta together.

A case is **converged** when, over the sol just computed, every layer changed by less than
``tol_k`` from midnight to midnight, and both corrections above are below ``tol_k``; that sol
is the output. Cases are independent and run in parallel (numba ``prange``); each stops as
soon as it converges. (``FrostConfig(start="krc")`` instead follows KRC's own season loop,
:func:`krc_season_pressure`; in fixed-Ls mode it exists to compare with KRC where frost
makes the periodic state ambiguous. In seasonal mode the cases whose seasons meet frost
always take it, with the Sun moving: ``_frost_seasons``.)

Examples
--------
>>> import numpy as np
>>> t = diurnal_temperature([100.0, 1000.0], 0.25, lat_deg=-4.6, ls_deg=150.0,
...                         hours=[5.5, 13.0], tau=0.5, pressure_pa=750.0)
>>> t.shape
(2, 2)
>>> bool(t[0, 0] < t[1, 0] and t[0, 1] > t[1, 1])
True
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import warnings
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gisslip.errors import FitWarning, InputError
from gisslip.thermal import atmosphere as _atm
from gisslip.thermal import orbit as _orbit
from gisslip.thermal.frost import FrostConfig, atmosphere_saturation_k
from gisslip.thermal.kernel import MODE_EQUILIBRIUM, MODE_FROST_POINT, MODE_KRC_FIRST, MODE_SEASON, march
from gisslip.thermal.seasons import seasonal_heat_flow

__all__ = [
    "SIGMA",
    "AtmosphereConfig",
    "ThermalConfig",
    "LayerGrid",
    "DiurnalSolution",
    "layer_grid",
    "solve_diurnal",
    "diurnal_temperature",
    "krc_season_pressure",
    "krc_scale_height_factor",
    "krc_extrapolate",
    "krc_first_season_start",
    "krc_season_datum",
]

#: Stefan-Boltzmann constant, W m^-2 K^-4 (the value KRC uses).
SIGMA = 5.670367e-8


@dataclass(frozen=True)
class AtmosphereConfig:
    """Atmosphere and Sun settings; the defaults are KRC's (``reference/krc/README.md``).

    Parameters
    ----------
    solar_constant_wm2 : float, default 1368
        Solar flux at 1 AU (KRC SOLCON), W m^-2; the flux at Mars is this / r^2.
    dust_ssa : float, default 0.9
        Dust single-scattering albedo in the visible (DUSTA).
    dust_asymmetry : float, default 0.5
        Henyey-Greenstein asymmetry g of the dust (ARC2).
    ir_gas_opacity : float, default 0.11
        Zenith IR opacity of the dust-free atmosphere at ``reference_pressure_pa`` (CABR).
    ir_dust_ratio : float, default 0.25
        Dust IR / visible opacity ratio (TAURAT).
    ir_opacity_factor : float, default 2.0
        Effective hemispheric / zenith IR opacity. 2 is what the KRC code actually uses
        (README section 5); the JGR paper's formula would give 1.57-1.67 at Gale.
    reference_pressure_pa : float, default 546
        Pressure to which ``tau`` and the IR opacities refer (PTOTAL), Pa.
    atm_cp : float, default 735.9
        Specific heat of the atmosphere (AtmCp), J kg^-1 K^-1.
    gravity : float, default 3.727
        Surface gravity, m s^-2; the atmosphere's heat capacity is ``atm_cp P / gravity``.
    sun_up_min_cos : float, default 0.001
        The Sun is up when cos(zenith) > max(this, tau_local / 700) (KRC, no twilight).
    """

    solar_constant_wm2: float = 1368.0
    dust_ssa: float = 0.9
    dust_asymmetry: float = 0.5
    ir_gas_opacity: float = 0.11
    ir_dust_ratio: float = 0.25
    ir_opacity_factor: float = 2.0
    reference_pressure_pa: float = _atm.REFERENCE_PRESSURE_PA
    atm_cp: float = 735.9
    gravity: float = 3.727
    sun_up_min_cos: float = 0.001


@dataclass(frozen=True)
class ThermalConfig:
    """Numerics of the diurnal model, and the atmosphere settings.

    Parameters
    ----------
    period_s : float, default 88775.244
        Length of the sol, s (KRC's reference runs used 88776 s).
    steps_per_sol : int, default 384
        Time steps per sol (KRC N2 = 384, i.e. 231 s).
    scheme : {"crank-nicolson", "implicit"}, default "crank-nicolson"
        Time scheme of the conduction (theta = 0.5 or 1); the surface balance is always
        solved at the end of the step.
    first_layer_skin : float, default 0.18
        Thickness of the first layer in diurnal skin depths (KRC FLAY).
    layer_growth : float, default 1.2
        Thickness ratio of successive layers (KRC RLAY).
    bottom_skin : float, default 8.0
        Layers are added until the bottom is at least this many skin depths deep. The
        diurnal wave is down by exp(-8) = 3e-4 there, so a deeper insulated bottom does not
        change the periodic state (KRC goes to 40 skin depths because it carries seasons).
    geothermal_flux_wm2 : float, default 0.0
        Heat flow into the bottom of the column, W m^-2 (0 = insulating bottom).
    tol_k : float, default 0.01
        Convergence tolerance of the periodic state, K (see the module notes).
    max_sols : int, default 60
        Most sols run per case; a case that has not converged by then is flagged.
    atmosphere : AtmosphereConfig
        Sun and atmosphere settings.
    frost : FrostConfig
        CO2 frost on the ground (on by default; see :mod:`gisslip.thermal.frost`).
    spinup : {"fixed-ls", "seasonal"}, default "fixed-ls"
        ``"fixed-ls"``: the Sun held at the target Ls until the periodic state (KRC's
        ``fixedls`` reference). ``"seasonal"``: the ground also carries the heat flow left by
        the seasons before the target date, as KRC's normal run and the THEMIS TI products
        (:mod:`gisslip.thermal.seasons`). The default stays fixed-Ls: it needs nothing about
        the site's past (dust, frost) beyond the target sol, and earlier results keep their
        values; use ``"seasonal"`` to compare with seasonal products at TI >~ 200.
    seasonal_bottom_skin : float, default 40.5
        Depth of the insulated bottom of the seasonal column, diurnal skin depths (KRC's).
    """

    period_s: float = _orbit.SOL_S
    steps_per_sol: int = 384
    scheme: Literal["crank-nicolson", "implicit"] = "crank-nicolson"
    first_layer_skin: float = 0.18
    layer_growth: float = 1.2
    bottom_skin: float = 8.0
    geothermal_flux_wm2: float = 0.0
    tol_k: float = 0.01
    max_sols: int = 60
    atmosphere: AtmosphereConfig = field(default_factory=AtmosphereConfig)
    frost: FrostConfig = field(default_factory=FrostConfig)
    spinup: Literal["fixed-ls", "seasonal"] = "fixed-ls"
    seasonal_bottom_skin: float = 40.5

    def __post_init__(self) -> None:
        if self.spinup not in ("fixed-ls", "seasonal"):
            raise InputError(f"expected 'fixed-ls' or 'seasonal', found {self.spinup!r}",
                             source="ThermalConfig", field="spinup")
        if self.scheme not in ("crank-nicolson", "implicit"):
            raise InputError(f"expected 'crank-nicolson' or 'implicit', found {self.scheme!r}",
                             source="ThermalConfig", field="scheme")
        for name in ("period_s", "first_layer_skin", "bottom_skin", "tol_k"):
            if not getattr(self, name) > 0:
                raise InputError(f"expected a positive number, found {getattr(self, name)!r}",
                                 source="ThermalConfig", field=name)
        if not self.layer_growth >= 1.0:
            raise InputError(f"expected >= 1, found {self.layer_growth!r}", source="ThermalConfig",
                             field="layer_growth")
        if int(self.steps_per_sol) < 24 or int(self.max_sols) < 2:
            raise InputError("expected steps_per_sol >= 24 and max_sols >= 2",
                             source="ThermalConfig", field="steps_per_sol")

    @property
    def theta(self) -> float:
        return 0.5 if self.scheme == "crank-nicolson" else 1.0

    def content_hash(self) -> str:
        """A stable hash of every setting (used to key cached lookup tables)."""
        text = json.dumps(dataclasses.asdict(self), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class LayerGrid:
    """Layers in units of the diurnal skin depth: thicknesses, centre depths, bottom depth."""

    thickness: NDArray
    centre: NDArray

    @property
    def bottom(self) -> float:
        return float(self.thickness.sum())

    @property
    def n_layers(self) -> int:
        return int(self.thickness.size)


def layer_grid(config: ThermalConfig) -> LayerGrid:
    """The geometric layer grid of ``config`` in skin depths (TI-independent)."""
    h = [config.first_layer_skin]
    while sum(h) < config.bottom_skin:
        h.append(h[-1] * config.layer_growth)
    thick = np.asarray(h, dtype=float)
    centre = np.cumsum(thick) - 0.5 * thick
    return LayerGrid(thickness=thick, centre=centre)


@dataclass(frozen=True)
class DiurnalSolution:
    """The converged final sol of every case of a batch (arrays broadcast to ``shape``).

    Attributes
    ----------
    hours : ndarray (n_steps,)
        LTST at the end of each step, hours (``24 (n+1) / n_steps``; the last is 24 = 0).
    ts_k, ta_k : ndarray (..., n_steps)
        Surface kinetic temperature and atmosphere temperature at the end of each step, K.
    solar_surface_wm2 : ndarray (..., n_steps)
        Sunlight reaching a horizontal surface (direct + diffuse) at mid-step, W m^-2.
    absorbed_solar_wm2 : ndarray (..., n_steps)
        Sunlight absorbed by the (possibly sloped) surface at mid-step, W m^-2.
    down_ir_wm2 : ndarray (..., n_steps)
        Downwelling IR from the atmosphere at the start of each step, beta sigma Ta^4, W m^-2.
    net_surface_flux_wm2 : ndarray (...)
        Sol-mean net radiative flux into the surface (absorbed solar + absorbed IR - emitted),
        W m^-2; about 0 when converged with an insulating bottom (minus the geothermal flux).
    n_sols : ndarray of int (...)
        Sols run, including the output sol.
    converged : ndarray of bool (...)
        The convergence test of the module notes passed.
    frost_kg_m2 : ndarray (..., n_steps) or None
        CO2 frost on the ground at the end of each step, kg m^-2.
    frost_point_k : ndarray (...) or None
        The frost point used, K.
    """

    hours: NDArray
    ts_k: NDArray
    ta_k: NDArray
    solar_surface_wm2: NDArray
    absorbed_solar_wm2: NDArray
    down_ir_wm2: NDArray
    net_surface_flux_wm2: NDArray
    n_sols: NDArray
    converged: NDArray
    frost_kg_m2: NDArray | None = None
    frost_point_k: NDArray | None = None

    @property
    def frosted(self) -> NDArray:
        """Cases whose output sol reaches the frost point (frost on the ground at any step)."""
        if self.frost_kg_m2 is None or self.frost_point_k is None:
            return np.zeros(self.converged.shape, dtype=bool)
        at_point = self.ts_k <= self.frost_point_k[..., None] + 1e-9
        return np.any(at_point | (self.frost_kg_m2 > 0.0), axis=-1)


# ----------------------------------------------------------------------------------------
# Input checks and the driver.


def _as_float(name: str, value: ArrayLike) -> NDArray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"expected numbers, found {value!r}", source=name) from exc
    return arr


def _check_range(name: str, arr: NDArray, lo: float, hi: float, *, lo_open: bool = False,
                 hi_open: bool = False, what: str = "") -> None:
    if not np.all(np.isfinite(arr)):
        raise InputError(f"expected finite {what or 'values'}, found NaN or inf", source=name)
    bad = (arr <= lo if lo_open else arr < lo) | (arr >= hi if hi_open else arr > hi)
    if np.any(bad):
        first = arr[bad].flat[0]
        lo_b = "(" if lo_open else "["
        hi_b = ")" if hi_open else "]"
        raise InputError(f"expected {what + ' ' if what else ''}in {lo_b}{lo:g}, {hi:g}{hi_b}, "
                         f"found {first:g}", source=name)


def check_hours(hours: ArrayLike, name: str = "hours") -> NDArray:
    """Validate local true solar times (hours in [0, 24]) and return them as floats."""
    h = _as_float(name, hours)
    _check_range(name, h, 0.0, 24.0, what="LTST hours")
    return h


def check_ls(ls_deg: ArrayLike, name: str = "ls_deg") -> NDArray:
    """Validate Ls (finite, degrees in [0, 360])."""
    ls = _as_float(name, ls_deg)
    _check_range(name, ls, 0.0, 360.0, what="Ls degrees")
    return ls


def site_pressure(pressure_pa: ArrayLike | None, elevation_m: ArrayLike | None,
                  ls_deg: ArrayLike | None = None) -> NDArray:
    """Local surface pressure from ``pressure_pa`` or, failing that, ``elevation_m``.

    Exactly one must be given. ``elevation_m`` goes through
    :func:`gisslip.thermal.atmosphere.seasonal_pressure` at ``ls_deg`` (KRC's Viking-Lander
    seasonal cycle), or :func:`~gisslip.thermal.atmosphere.pressure_from_elevation` (the
    annual mean) when no season is given.
    """
    if pressure_pa is not None and elevation_m is not None:
        raise InputError("give pressure_pa or elevation_m, not both", source="pressure_pa")
    if pressure_pa is not None:
        p = _as_float("pressure_pa", pressure_pa)
        _check_range("pressure_pa", p, 0.0, 2.0e5, what="Pa")
        return p
    if elevation_m is None:
        raise InputError("expected the local surface pressure (pressure_pa) or the elevation "
                         "(elevation_m); found neither", source="pressure_pa")
    z = _as_float("elevation_m", elevation_m)
    _check_range("elevation_m", z, -12_000.0, 30_000.0, what="m")
    if ls_deg is None:
        return _atm.pressure_from_elevation(z)
    return _atm.seasonal_pressure(z, check_ls(ls_deg))


def insolation(albedo: ArrayLike, *, lat_deg: ArrayLike, ls_deg: ArrayLike, tau: ArrayLike,
               pressure_pa: ArrayLike, hours: ArrayLike, slope_deg: ArrayLike = 0.0,
               slope_azimuth_deg: ArrayLike = 0.0, sun_dist_au: ArrayLike | None = None,
               subsolar_lat_deg: ArrayLike | None = None,
               atmosphere: AtmosphereConfig | None = None) -> dict[str, NDArray]:
    """Sunlight at the surface and in the atmosphere at the given LTST hours.

    Parameters are as for :func:`diurnal_temperature`; ``hours`` is the last axis of every
    output, everything else broadcasts.

    Returns
    -------
    dict of ndarray, W m^-2
        ``surface`` (direct + diffuse on a horizontal surface), ``direct`` (direct beam on
        a horizontal surface), ``diffuse``, ``incident`` (reaching the possibly sloped
        surface: direct, sky and terrain-reflected), ``absorbed`` (absorbed by it),
        ``atmosphere`` (absorbed by the atmosphere), ``top`` (at the top of the
        atmosphere, horizontal).
    """
    atm = atmosphere or AtmosphereConfig()
    ls = np.asarray(ls_deg, dtype=float)
    dist = _orbit.sun_distance_au(ls) if sun_dist_au is None else np.asarray(sun_dist_au, float)
    dec = _orbit.subsolar_latitude_deg(ls) if subsolar_lat_deg is None else np.asarray(subsolar_lat_deg, float)
    ex = lambda a: np.asarray(a, dtype=float)[..., None]  # noqa: E731 - add the hours axis
    hours = np.asarray(hours, dtype=float)
    cos_z, cos_i = _orbit.cos_incidence(ex(lat_deg), ex(dec), hours, ex(slope_deg),
                                        ex(slope_azimuth_deg))
    tau_loc = ex(tau) * ex(pressure_pa) / atm.reference_pressure_pa
    up = cos_z > np.maximum(atm.sun_up_min_cos, tau_loc / 700.0)
    mu = np.where(up, cos_z, 0.0)
    alb = ex(albedo)
    direct, diffuse, absorbed_atm = _atm.delta_eddington(mu, tau_loc, alb, ssa=atm.dust_ssa,
                                                         asymmetry=atm.dust_asymmetry)
    s0 = atm.solar_constant_wm2 / ex(dist) ** 2
    direct_h = s0 * mu * direct
    diff = s0 * diffuse
    sky = (1.0 + np.cos(np.radians(ex(slope_deg)))) / 2.0
    direct_s = s0 * direct * np.where(up, np.maximum(cos_i, 0.0), 0.0)
    # Sky light on the slope, and the terrain's reflection of the flat ground's direct and
    # (sky-weighted) diffuse light at the slope's own albedo (KRC tlats8.f 522-529).
    diffuse_s = sky * diff + (1.0 - sky) * alb * (direct_h + sky * diff)
    incident = direct_s + diffuse_s
    return {
        "surface": direct_h + diff,
        "direct": direct_h,
        "diffuse": diff,
        "incident": incident,
        "absorbed": (1.0 - alb) * incident,
        "atmosphere": s0 * absorbed_atm,
        "top": s0 * mu,
    }


@dataclass(frozen=True)
class _Cases:
    """The checked case arguments of a batch, broadcast and flattened (one entry per case)."""

    shape: tuple[int, ...]
    ti: NDArray
    albedo: NDArray
    emissivity: NDArray
    lat: NDArray
    ls: NDArray
    tau: NDArray
    pressure: NDArray
    slope: NDArray
    azimuth: NDArray
    sun_dist: NDArray | None
    subsolar_lat: NDArray | None


def _checked(name: str, value: ArrayLike, lo: float, hi: float, what: str, **open_ends: bool) -> NDArray:
    arr = _as_float(name, value)
    _check_range(name, arr, lo, hi, what=what, **open_ends)
    return arr


def _check_cases(ti: ArrayLike, albedo: ArrayLike, emissivity: ArrayLike, lat_deg: ArrayLike,
                 ls_deg: ArrayLike, tau: ArrayLike, pressure_pa: ArrayLike | None,
                 elevation_m: ArrayLike | None, slope_deg: ArrayLike, slope_azimuth_deg: ArrayLike,
                 sun_dist_au: ArrayLike | None, subsolar_lat_deg: ArrayLike | None) -> _Cases:
    """Check every case argument of :func:`solve_diurnal` and broadcast them together."""
    named = {
        "ti": _checked("ti", ti, 0.0, 1.0e5, "thermal inertia (J m-2 K-1 s-1/2)", lo_open=True),
        "albedo": _checked("albedo", albedo, 0.0, 1.0, "albedo"),
        "emissivity": _checked("emissivity", emissivity, 0.0, 1.0, "emissivity", lo_open=True),
        "lat": _checked("lat_deg", lat_deg, -90.0, 90.0, "latitude degrees"),
        "ls": check_ls(ls_deg),
    }
    named["tau"] = _checked("tau", tau, 0.0, 20.0, "dust opacity")
    named["pressure"] = site_pressure(pressure_pa, elevation_m, named["ls"])
    named["slope"] = _checked("slope_deg", slope_deg, 0.0, 90.0, "slope degrees", hi_open=True)
    named["azimuth"] = _checked("slope_azimuth_deg", slope_azimuth_deg, -360.0, 360.0, "degrees")
    if sun_dist_au is not None:
        named["sun_dist"] = _checked("sun_dist_au", sun_dist_au, 0.1, 10.0, "AU")
    if subsolar_lat_deg is not None:
        named["subsolar_lat"] = _checked("subsolar_lat_deg", subsolar_lat_deg, -90.0, 90.0, "degrees")
    try:
        arrays = np.broadcast_arrays(*named.values())
    except ValueError as exc:
        shapes = ", ".join(f"{k} {np.shape(v)}" for k, v in named.items() if np.ndim(v))
        raise InputError(f"expected case arguments that broadcast together, found shapes {shapes}",
                         source="solve_diurnal") from exc
    # owned, writable copies: numba compiles the kernels again for each read-only pattern of
    # their arguments (a pandas column's to_numpy() is read-only), each compile a minute cold
    flat = {k: np.array(a, dtype=float).ravel() for k, a in zip(named, arrays, strict=True)}
    return _Cases(shape=arrays[0].shape, sun_dist=flat.pop("sun_dist", None),
                  subsolar_lat=flat.pop("subsolar_lat", None), **flat)


def _case_sunlight(cases: _Cases, hours: NDArray, atm: AtmosphereConfig,
                   keys: tuple[str, ...] = ("absorbed", "atmosphere", "surface")) -> dict[str, NDArray]:
    """Sunlight (``keys`` of :func:`insolation`; (n_cases, n_steps)) at ``hours``.

    Sunlight does not depend on TI or emissivity: it is computed once per distinct geometry,
    in chunks of 500 (the two-stream keeps ~30 temporaries of (chunk, n_steps)).
    """
    nan = np.full_like(cases.albedo, np.nan)
    geo = np.column_stack([cases.albedo, cases.lat, cases.ls, cases.tau, cases.pressure, cases.slope,
                           cases.azimuth, nan if cases.sun_dist is None else cases.sun_dist,
                           nan if cases.subsolar_lat is None else cases.subsolar_lat])
    uniq, inverse = np.unique(geo, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    parts = []
    for s0 in range(0, uniq.shape[0], 500):
        u = uniq[s0:s0 + 500]
        parts.append(insolation(u[:, 0], lat_deg=u[:, 1], ls_deg=u[:, 2], tau=u[:, 3],
                                pressure_pa=u[:, 4], hours=hours, slope_deg=u[:, 5],
                                slope_azimuth_deg=u[:, 6],
                                sun_dist_au=None if cases.sun_dist is None else u[:, 7],
                                subsolar_lat_deg=None if cases.subsolar_lat is None else u[:, 8],
                                atmosphere=atm))
    return {k: np.ascontiguousarray(np.concatenate([p[k] for p in parts])[inverse]) for k in keys}


def _sunlight(cases: _Cases, hours: NDArray, cfg: ThermalConfig) -> dict[str, NDArray]:
    """The sunlight of every case; with ``FrostConfig(bare_albedo="krc")`` also that of a sol
    that begins frosted (``frost_incident`` on the slope and ``frost_atmosphere``: the
    two-stream and the terrain's reflection with the frost albedo, KRC tlats8.f 403-406, 433)."""
    sun = _case_sunlight(cases, hours, cfg.atmosphere)
    fr = cfg.frost
    if fr.enabled and fr.bare_albedo == "krc" and fr.albedo is not None:
        frosty = dataclasses.replace(cases, albedo=np.full_like(cases.albedo, float(fr.albedo)))
        more = _case_sunlight(frosty, hours, cfg.atmosphere, keys=("incident", "atmosphere"))
        sun.update({"frost_" + k: v for k, v in more.items()})
    return sun


@dataclass(frozen=True)
class _Conduction:
    """The TI-independent conduction factors of one layer grid and time step."""

    h: NDArray  # layer thicknesses, skin depths
    d: NDArray  # distances between successive centres (d[0]: surface to the first centre)
    centre: NDArray
    f_elim: NDArray  # bottom-up elimination: T_i = e_i + f_i T_{i-1}
    inv_den: NDArray
    c_theta: float  # implicit and explicit weights of the theta scheme
    c_expl: float


def _conduction(grid: LayerGrid, dt: float, period: float, theta: float) -> _Conduction:
    """Shared tridiagonal factors (bottom-up elimination), identical for every TI."""
    h = grid.thickness
    d = np.empty_like(h)
    d[0] = grid.centre[0]
    d[1:] = np.diff(grid.centre)
    c = np.pi * dt / period
    ct = c * theta
    n_lay = h.size
    f_elim = np.empty(n_lay)
    inv_den = np.empty(n_lay)
    for i in range(n_lay - 1, -1, -1):
        b = h[i] + ct / d[i] + (ct / d[i + 1] if i < n_lay - 1 else 0.0)
        den = b - (ct / d[i + 1]) * f_elim[i + 1] if i < n_lay - 1 else b
        inv_den[i] = 1.0 / den
        f_elim[i] = (ct / d[i]) * inv_den[i]
    return _Conduction(h=h, d=d, centre=grid.centre, f_elim=f_elim, inv_den=inv_den, c_theta=ct,
                       c_expl=c * (1.0 - theta))


def _bottom_heat_flow(cases: _Cases, cfg: ThermalConfig, sky: NDArray,
                      t_frost: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Heat flow into the bottom of each diurnal column, W m^-2: the geothermal flux, plus in
    seasonal mode the heat flow the seasons leave (:mod:`gisslip.thermal.seasons`); the
    seasonal CO2 frost on the ground at the target date (kg m^-2, 0 in fixed-Ls mode) and the
    sol-mean seasons' closest approach to the frost point (K, infinite in fixed-Ls mode)."""
    q_up = np.full(cases.ti.shape, cfg.geothermal_flux_wm2)
    if cfg.spinup != "seasonal":
        return q_up, np.zeros(cases.ti.shape), np.full(cases.ti.shape, np.inf)
    fr = cfg.frost
    heat, cap, seen = seasonal_heat_flow(
        ti=cases.ti, albedo=cases.albedo, emissivity=cases.emissivity, lat_deg=cases.lat,
        ls_deg=cases.ls, tau=cases.tau, pressure_pa=cases.pressure, slope_deg=cases.slope,
        slope_azimuth_deg=cases.azimuth, sky=sky, t_frost=t_frost, frost_on=fr.enabled,
        latent=fr.latent_heat_j_kg, atm=cfg.atmosphere, period_s=float(cfg.period_s),
        grid=layer_grid(dataclasses.replace(cfg, bottom_skin=cfg.seasonal_bottom_skin)),
        insolation=insolation)
    return q_up + heat, cap, seen


def _march_cases(cases: _Cases, cfg: ThermalConfig, sun: dict[str, NDArray], mode: int | None = None,
                 state: NDArray | None = None, mid: NDArray | None = None,
                 bottom: tuple[NDArray, NDArray] | None = None, krc_n2: int = 0,
                 krc_qs: NDArray | None = None, datum: NDArray | None = None,
                 krc_season: bool = False) -> dict[str, NDArray]:
    """Run the compiled kernel on every case; the final sol's arrays (flat, one row per case).

    ``mode`` is a :mod:`gisslip.thermal.kernel` spin-up mode (default: the config's start);
    ``state`` (n_cases, n_layers + 3: layers, Ts, Ta, frost) is the start for the continuing
    modes and holds the end state afterwards (``out["state"]``); ``mid`` receives the
    midnight states of :data:`~gisslip.thermal.kernel.MODE_SEASON`; ``krc_qs`` (W m^-2, < 0:
    none) the atmosphere's solar term of KRC's first-season start (:func:`_krc_first_qs`);
    ``datum`` the date's datum-pressure factor for KRC's CO2 partial pressure of the
    atmosphere's saturation point (:func:`~gisslip.thermal.frost.atmosphere_saturation_k`);
    ``krc_season``: the march is one of KRC's seasons, whose frost albedo
    (``bare_albedo="krc"``) is decided once from the frost it begins with.
    """
    atm, fr = cfg.atmosphere, cfg.frost
    n_step = int(cfg.steps_per_sol)
    period = float(cfg.period_s)
    dt = period / n_step
    p = cases.pressure
    sky = (1.0 + np.cos(np.radians(cases.slope))) / 2.0
    tau_ir = _atm.ir_zenith_opacity(cases.tau, p, gas_opacity=atm.ir_gas_opacity,
                                    dust_ir_ratio=atm.ir_dust_ratio, p_ref_pa=atm.reference_pressure_pa)
    beta = _atm.ir_absorptivity(tau_ir, atm.ir_opacity_factor)
    cond = _conduction(layer_grid(cfg), dt, period, cfg.theta)
    scale = np.sqrt(np.pi / period)
    t_frost = fr.point_k(p)
    if bottom is None:
        q_up, cap, seen = _bottom_heat_flow(cases, cfg, sky, t_frost)
    else:
        (q_up, cap), seen = bottom, np.full(cases.ti.shape, np.inf)
    q_geo_nd = q_up * scale / cases.ti
    n = cases.ti.size
    eps = cases.emissivity
    if mode is None:
        mode = MODE_FROST_POINT if fr.start == "frost-point" else MODE_EQUILIBRIUM
    if state is None:
        state = np.zeros((n, cond.h.size + 3))
    if mid is None:
        mid = np.zeros((1, 1, 1))
    # FrostConfig(bare_albedo="krc"): decided each sol (1), or once for the march (2, a KRC season)
    season_albedo = ("frost_incident" in sun) * (2 if krc_season else 1)
    q_inc_f = sun["frost_incident"] if season_albedo else sun["absorbed"]
    q_atm_f = sun["frost_atmosphere"] if season_albedo else sun["atmosphere"]
    out = {"ts": np.empty((n, n_step)), "ta": np.empty((n, n_step)), "down_ir": np.empty((n, n_step)),
           "net": np.empty(n), "n_sols": np.empty(n, dtype=np.int64), "converged": np.empty(n, dtype=np.bool_),
           "frost": np.empty((n, n_step))}
    march(cases.ti * scale / cond.d[0], eps * sky * SIGMA, eps, beta, atm.atm_cp * p / atm.gravity, q_geo_nd,
          sun["absorbed"], sun["atmosphere"], cond.h, cond.d, cond.centre, cond.f_elim, cond.inv_den,
          cond.c_theta, cond.c_expl, dt, period, float(cfg.tol_k), int(cfg.max_sols), cases.albedo, t_frost,
          atmosphere_saturation_k(p, datum), bool(fr.enabled),
          cases.albedo if fr.albedo is None else np.full(n, float(fr.albedo)),
          eps if fr.emissivity is None else np.full(n, float(fr.emissivity)),
          float(fr.albedo_scale_kg_m2), float(fr.latent_heat_j_kg), season_albedo, q_inc_f, q_atm_f,
          int(krc_n2), np.full(n, -1.0) if krc_qs is None else krc_qs, int(mode), state,
          out["ts"], out["ta"], out["down_ir"], out["net"], out["n_sols"], out["converged"], out["frost"],
          mid)
    out["t_frost"] = t_frost
    out["state"] = state
    out["q_up"], out["seasonal_frost"], out["seasonal_seen"] = q_up, cap, seen
    return out


def _seasonal_cap(cases: _Cases, cfg: ThermalConfig, sun: dict[str, NDArray],
                  out: dict[str, NDArray]) -> dict[str, NDArray]:
    """Seasonal mode: the cases still under the seasonal CO2 cap at the target date (the
    seasonal frost of :mod:`gisslip.thermal.seasons`) get two more sols marched
    from the periodic state with that frost on the ground, as KRC carries its cap from season
    to season (its output sol starts with the frost predicted for the previous season's end);
    the periodic diurnal solve alone knows no frost from earlier seasons."""
    idx = np.flatnonzero(out["seasonal_frost"] > 0.0)
    if idx.size == 0:
        return out
    sub = _Cases(shape=(idx.size,), ti=cases.ti[idx], albedo=cases.albedo[idx],
                 emissivity=cases.emissivity[idx], lat=cases.lat[idx], ls=cases.ls[idx], tau=cases.tau[idx],
                 pressure=cases.pressure[idx], slope=cases.slope[idx], azimuth=cases.azimuth[idx],
                 sun_dist=None, subsolar_lat=None)
    state = out["state"][idx].copy()
    n_lay = state.shape[1] - 3
    state[:, n_lay] = out["t_frost"][idx]
    state[:, n_lay + 2] = out["seasonal_frost"][idx]
    mid = np.zeros((idx.size, 3, state.shape[1]))
    again = _march_cases(sub, dataclasses.replace(cfg, max_sols=2), {k: v[idx] for k, v in sun.items()},
                         MODE_SEASON, state, mid, bottom=(out["q_up"][idx], out["seasonal_frost"][idx]))
    # Only where the cap lasts the output sol: a thinner one is gone within the sol, and the
    # periodic state (with its own diurnal frost) stands. A lasting cap has no periodic amount
    # (it shrinks season by season); its temperatures are periodic, held at the frost point.
    last = again["frost"].min(axis=1) > 0.0
    keep = idx[last]
    for key in ("ts", "ta", "down_ir", "frost", "net"):
        out[key][keep] = again[key][last]
    out["n_sols"][keep] += 2
    out["converged"][keep] = True
    return out


def _frost_seasons(cases: _Cases, cfg: ThermalConfig, n_step: int, out: dict[str, NDArray],
                   elevation: NDArray | None = None) -> dict[str, NDArray]:
    """Seasonal mode: the cases whose seasons meet CO2 frost (frost in the output sol, a
    seasonal cap, or sol-mean seasons within ``FROST_SEASON_MARGIN_K`` of the frost point
    in the last Mars year, where a night reaches it) are run through KRC's own
    season loop with the diurnal kernel (:func:`_krc_spinup` with the Sun moving), since the
    sol-mean seasons cannot hold frost that forms by night and goes by day: its latent heat
    and the surface held at the frost point each night set the seasonal memory there (docs/
    thermal.md, *Seasons*). Frost-free seasons keep the sol-mean path (bit for bit)."""
    hit = (out["frost"] > 0.0).any(axis=1) | (out["seasonal_frost"] > 0.0)
    hit |= out["seasonal_seen"] < FROST_SEASON_MARGIN_K
    hit |= (out["ts"] <= out["t_frost"][:, None]).any(axis=1)
    idx = np.flatnonzero(hit)
    if idx.size == 0:
        return out
    sub = _Cases(shape=(idx.size,), ti=cases.ti[idx], albedo=cases.albedo[idx],
                 emissivity=cases.emissivity[idx], lat=cases.lat[idx], ls=cases.ls[idx], tau=cases.tau[idx],
                 pressure=cases.pressure[idx], slope=cases.slope[idx], azimuth=cases.azimuth[idx],
                 sun_dist=None if cases.sun_dist is None else cases.sun_dist[idx],
                 subsolar_lat=None if cases.subsolar_lat is None else cases.subsolar_lat[idx])
    # KRC's scale height follows the previous season's Ta; the final one's (season 79's) is
    # about the output sol's, which the periodic solve has already given
    _, again = _krc_spinup(sub, cfg, n_step, ta_ref=out["ta"][idx].mean(axis=1),
                           elevation=None if elevation is None else elevation[idx])
    for key in ("ts", "ta", "down_ir", "frost", "net", "n_sols", "converged"):
        out[key][idx] = again[key]
    return out


#: KRC's fixed-Ls spin-up (``frost/`` README section 2): N5 seasons of DELJUL days; after
#: the first (up to N3 sols) each season runs KRC's test (3 sols when nothing moves, up to N3) and
#: extrapolates to its end.
KRC_SEASONS = 80
KRC_SEASON_DAYS = 17.174822
KRC_FIRST_SEASON_SOLS = 15
#: Seasonal mode's KRC loop steps the seasons before the last with 1/KRC_COARSE of the steps.
KRC_COARSE = 4
#: Seasonal mode's KRC loop copies the ground heat KRC's explicit frost steps lose (docs/thermal.md).
KRC_FROST_STEP_LOSSES = True
#: KRC's Ta for the first season's scale height (the decks' TATM, tlats8.f 371).
KRC_FIRST_TATM_K = 200.0
#: Seasonal mode takes KRC's diurnal season loop where the sol-mean seasons come this close
#: to the frost point (K) in the last Mars year.
FROST_SEASON_MARGIN_K = 22.0
_YEAR_DAYS = 686.9957


def krc_extrapolate(y: NDArray, x: float | NDArray) -> NDArray:
    """KRC's EPRED8 on the last three of ``y[..., k, :]`` (axis -2 the sols): the asymptotic
    exponential ``y3 + d2 / (1/r - 1) (1 - r^x)`` with ``r = d2 / d1`` in (0, 1), else linear.

    >>> round(float(krc_extrapolate(np.array([[4.0], [2.0], [1.0]]), 50.0)[0]), 9)  # halving: to 0
    0.0
    >>> float(krc_extrapolate(np.array([[1.0], [2.0], [4.0]]), 3.0)[0])  # growing: linear
    10.0
    >>> float(krc_extrapolate(np.array([[4.0], [2.0], [1.0]]), -2.0)[0])  # no step back: the last
    1.0
    """
    y1, y2, y3 = y[..., -3, :], y[..., -2, :], y[..., -1, :]
    d1, d2 = y2 - y1, y3 - y2
    x = np.maximum(x, 0.0)  # EPRED8 returns the last value for X <= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(d1 != 0.0, d2 / np.where(d1 != 0.0, d1, 1.0), 1.0)
        asym = (r > 0.0) & (r < 1.0)
        step = np.where(asym, d2 / np.where(asym, 1.0 / r - 1.0, 1.0) * (1.0 - r ** x), x * d2)
    return y3 + step


def krc_season_pressure(ls_deg: ArrayLike, pressure_pa: ArrayLike) -> NDArray:
    """Local pressure in each season of KRC's fixed-Ls spin-up, Pa, shape (..., 80).

    KRC holds the Sun at ``ls_deg`` but its date still advances 17.17 days a season (ending
    at the target date), and with KPREF = 1 the pressure follows the Viking-Lander curve of
    that date (tlats8.f, VLPRES); the last season has ``pressure_pa``. (At another elevation
    KRC's scale height also follows the previous season's atmosphere: the factor of
    :func:`krc_scale_height_factor`, which :func:`_krc_spinup` applies.)

    >>> p = krc_season_pressure(60.0, 569.396)  # frost set, -45 deg, 0 km, Ls 60
    >>> round(float(p[-1]), 1), round(float(p[-20:].min()), 1), round(float(p.min()), 1)
    (569.4, 553.8, 468.2)
    """
    ls = np.asarray(ls_deg, dtype=float)[..., None]
    return np.asarray(pressure_pa, dtype=float)[..., None] * krc_season_datum(ls_deg) / _atm.viking_pressure_factor(ls)


def krc_season_datum(ls_deg: ArrayLike) -> NDArray:
    """The Viking-Lander factor of each season's date in KRC's spin-up to ``ls_deg`` (KRC's
    PZREF / PTOTAL, KPREF = 1), shape (..., 80): the seasons' datum pressure over the annual
    mean, whatever the Sun does (fixed-Ls runs advance the date too)."""
    ls = np.asarray(ls_deg, dtype=float)[..., None]
    years = -(KRC_SEASONS - 1 - np.arange(KRC_SEASONS)) * KRC_SEASON_DAYS / _YEAR_DAYS
    return _atm.viking_pressure_factor(_orbit.ls_from_year_fraction(years, ls))


def _krc_first_qs(cases: _Cases, cfg: ThermalConfig) -> NDArray:
    """The atmosphere's solar term of KRC's first-season TEQUIL and Ta, W m^-2 (-1: the
    sol-mean solar heating over beta, the kernel's default). KRC's small-opacity limit
    ``QS = TAUD SOLR / pi`` is meant for TAUD < 0.01, but its test ``TAUD.LT .01D0`` reads,
    in fixed form where blanks do not count, as ``TAUD .LT. 01D0`` (1.0): every case with
    TAUD < 1 starts from it (tlats8.f 638-642; KRC's own TEQUIL, printed from the code that
    ran, matches it: docs/thermal.md, *KRC's TEQUIL*). SOLR is the solar constant (KRC's
    1368 W m^-2) over the first season's r^2."""
    dist = _orbit.sun_distance_au(cases.ls) if cases.sun_dist is None else cases.sun_dist
    solar = cfg.atmosphere.solar_constant_wm2 / dist**2
    return np.ascontiguousarray(np.where(cases.tau < 1.0, cases.tau * solar / np.pi, -1.0))


def krc_first_season_start(albedo: ArrayLike, *, lat_deg: ArrayLike, ls_deg: ArrayLike, tau: ArrayLike = 0.5,
                           pressure_pa: ArrayLike | None = None, elevation_m: ArrayLike | None = None,
                           emissivity: ArrayLike = 1.0, slope_deg: ArrayLike = 0.0,
                           slope_azimuth_deg: ArrayLike = 0.0, sun_dist_au: ArrayLike | None = None,
                           subsolar_lat_deg: ArrayLike | None = None,
                           config: ThermalConfig | None = None) -> tuple[NDArray, NDArray]:
    """KRC's first-season start at these sites (K): TEQUIL (the column and surface) and Ta,
    as the kernel takes them (``MODE_KRC_FIRST``, with :func:`_krc_first_qs`) for the first
    of KRC's seasons; KRC reports that TEQUIL for the case's own date (its ``t_equil_start``).

    >>> t, ta = krc_first_season_start(0.25, lat_deg=-30.0, ls_deg=97.62, tau=0.3, pressure_pa=540.0,
    ...                                sun_dist_au=1.64812, subsolar_lat_deg=24.96)
    >>> bool(146.0 < float(t) < 200.0 and float(ta) < float(t))
    True
    """
    cfg = config or ThermalConfig()
    cases = _check_cases(1.0, albedo, emissivity, lat_deg, ls_deg, tau, pressure_pa, elevation_m, slope_deg,
                         slope_azimuth_deg, sun_dist_au, subsolar_lat_deg)
    n_step = int(cfg.steps_per_sol)
    sun = _sunlight(cases, 24.0 * (np.arange(n_step) + 0.5) / n_step, cfg)
    n_lay = layer_grid(cfg).n_layers
    state = np.zeros((cases.ti.size, n_lay + 3))
    mid = np.zeros((cases.ti.size, 3, n_lay + 3))  # the start and the midnights of max_sols = 2
    # one sol (the start is stored before it: the first midnight of the season)
    _march_cases(cases, dataclasses.replace(cfg, max_sols=2), sun, MODE_KRC_FIRST, state, mid,
                 krc_qs=_krc_first_qs(cases, cfg))
    return mid[:, 0, n_lay].reshape(cases.shape), mid[:, 0, n_lay + 1].reshape(cases.shape)


def krc_scale_height_factor(ls_deg: NDArray, pressure_pa: NDArray, ta_ref: NDArray | None, ta_prev: NDArray,
                            atm: AtmosphereConfig, elevation_m: NDArray | None = None) -> NDArray:
    """Factor on a season's pressure (:func:`krc_season_pressure`) for KRC's scale height of
    that season: KRC's local pressure is ``PZREF exp(-z / H)`` with H from the previous
    season's mean Ta (``TATMAVE``; the deck's TATM, 200 K, before the first season:
    tlats8.f 371-381), so away from datum it moves with the atmosphere's temperature. The
    elevation is ``elevation_m`` (KRC's input) or else that of ``pressure_pa`` at the target
    date with the scale height of Ta ``ta_ref`` (season 79's, about the output sol's); H is
    proportional to Ta.

    >>> # +60 deg, -4 km, Ls 270 (1065.5 Pa, season 79's Ta 142.8 K): KRC's first season 898.8 Pa
    >>> f = krc_scale_height_factor(np.array([270.0]), np.array([1065.54]), np.array([142.81]),
    ...                             np.array([200.0]), AtmosphereConfig())
    >>> round(float(krc_season_pressure(270.0, 1065.54)[0] * f[0]), 1)
    898.8
    >>> # the same from the deck's elevation, -4 km exactly
    >>> f = krc_scale_height_factor(np.array([270.0]), np.array([1065.54]), None, np.array([200.0]),
    ...                             AtmosphereConfig(), elevation_m=np.array([-4000.0]))
    >>> round(float(krc_season_pressure(270.0, 1065.54)[0] * f[0]), 1)
    898.7
    """
    # ln(p / PZREF) at the target date; -z / H at KRC's first-season TATM (200 K), from the
    # elevation or from that log with the scale height of ta_ref
    a = np.log(pressure_pa / (atm.reference_pressure_pa * _atm.viking_pressure_factor(ls_deg)))
    if elevation_m is None:
        b = a * np.asarray(ta_ref) / KRC_FIRST_TATM_K
    else:
        b = -elevation_m / _atm.DEFAULT_SCALE_HEIGHT_M
    return np.exp(b * KRC_FIRST_TATM_K / ta_prev - a)


def _season_end_state(mid: NDArray, done: NDArray, sols: float, pressure: NDArray, cfg: ThermalConfig,
                      datum: NDArray | None) -> NDArray:
    """The state KRC predicts for a season's end (layers, Ts, Ta, frost) from its last three
    midnights ``mid`` after ``done`` of its ``sols`` sols: EPRED8, the layers and Ts no colder
    than the frost point, Ta no colder than 20 K under saturation, frost in [0, 9999]."""
    n_lay = mid.shape[2] - 3
    last3 = np.take_along_axis(mid, (done[:, None] + np.arange(-2, 1))[:, :, None], axis=1)
    state = krc_extrapolate(last3, (sols - done)[:, None])
    if cfg.frost.enabled:
        tf = cfg.frost.point_k(pressure)[:, None]
        state[:, :n_lay + 1] = np.maximum(state[:, :n_lay + 1], tf)
        state[:, n_lay + 1] = np.maximum(state[:, n_lay + 1], atmosphere_saturation_k(pressure, datum) - 20.0)
    state[:, n_lay + 2] = np.clip(state[:, n_lay + 2], 0.0, 9999.0)
    return state


def _krc_season_setup(cases: _Cases, cfg: ThermalConfig,
                      n_step: int) -> tuple[NDArray, ThermalConfig, ThermalConfig]:
    """Each season's Ls (seasonal mode: the Sun follows the date; fixed-Ls: the target) and
    the configs of the last season and of the ones before it."""
    if cfg.spinup != "seasonal":
        return np.repeat(cases.ls[:, None], KRC_SEASONS, axis=1), cfg, cfg
    years = -(KRC_SEASONS - 1 - np.arange(KRC_SEASONS)) * KRC_SEASON_DAYS / _YEAR_DAYS
    season_ls = np.mod(_orbit.ls_from_year_fraction(years, cases.ls[:, None]), 360.0)
    run = dataclasses.replace(cfg, spinup="fixed-ls", bottom_skin=max(cfg.bottom_skin, cfg.seasonal_bottom_skin))
    # the seasons before the last carry only the memory: a quarter of the steps, implicit
    # (Crank-Nicolson rings at steps this long across a frost jump, docs/thermal.md)
    return season_ls, run, dataclasses.replace(run, steps_per_sol=max(n_step // KRC_COARSE, 24), scheme="implicit")


def _krc_spinup(cases: _Cases, cfg: ThermalConfig, n_step: int, ta_ref: NDArray | None = None,
                elevation: NDArray | None = None) -> tuple[dict[str, NDArray], dict[str, NDArray]]:
    """KRC's season loop (``FrostConfig(start="krc")``, KRC tseas8.f/tlats8.f).

    The date, and with it the Viking-Lander pressure (the atmosphere's mass, opacity and
    saturation point), runs through the 80 seasons of 17.17 days that end at the target date;
    in fixed-Ls mode the Sun stays at the target (KRC's LPORB = F), in seasonal mode it
    follows the date (LPORB = T: each season's Ls, declination and distance) and the column
    is KRC's whole one (``seasonal_bottom_skin``, insulated). In fixed-Ls mode the first
    season is KRC's (MODE_KRC_FIRST) and every later one runs KRC's season test (3 sols when
    nothing moves, up to N3 = 15); in seasonal mode every season is KRC's too (never more
    than the season's 16 sols), with the ground
    heat KRC's explicit frost steps lose (``krc_n2``, docs/thermal.md *Seasons*) and the
    seasons before the last at 1/KRC_COARSE of the steps, implicit. After each season every
    layer, Ts, Ta and the frost are extrapolated to the season's end from the last three
    midnights (KRC's EPRED8; layers no colder than the frost point, Ta no colder than 20 K
    under saturation), and the last season's last sol is the output, as KRC's. With
    ``bare_albedo="krc"`` a season's frost albedo is decided once, from the frost it begins
    with (tlats8.f 373-376, 401-404; the first season bare, 372-373). With
    ``ta_ref`` or ``elevation`` (m) every season before the last has KRC's scale height of the
    previous season's Ta (:func:`krc_scale_height_factor`), the first 200 K. Returns the
    sunlight and kernel output."""
    sols = KRC_SEASON_DAYS * 86400.0 / float(cfg.period_s)
    pressure = krc_season_pressure(cases.ls, cases.pressure)
    dates = krc_season_datum(cases.ls)
    moving = cfg.spinup == "seasonal"
    season_ls, run, coarse = _krc_season_setup(cases, cfg, n_step)

    def season(j: int, ta_prev: NDArray) -> tuple[_Cases, dict[str, NDArray], ThermalConfig]:
        p = pressure[:, j]
        if (ta_ref is not None or elevation is not None) and j < KRC_SEASONS - 1:
            p = p * krc_scale_height_factor(cases.ls, cases.pressure, ta_ref, ta_prev, cfg.atmosphere, elevation)
        c = dataclasses.replace(cases, pressure=np.ascontiguousarray(p))
        cj = run if j == KRC_SEASONS - 1 else coarse
        if moving and j < KRC_SEASONS - 1:
            c = dataclasses.replace(c, ls=np.ascontiguousarray(season_ls[:, j]), sun_dist=None, subsolar_lat=None)
        k = int(cj.steps_per_sol)
        return c, _sunlight(c, 24.0 * (np.arange(k) + 0.5) / k, cj), cj

    # KRC's N3: no season runs past its own end (tday8.f 120)
    n3 = min(KRC_FIRST_SEASON_SOLS, int(sols))
    n_lay = layer_grid(run).n_layers
    state = np.zeros((cases.ti.size, n_lay + 3))
    # KRC's heat losses at its frost steps, as its own steps (N2 = the run's) make them
    n2 = int(run.steps_per_sol) if moving and KRC_FROST_STEP_LOSSES else 0
    # Both modes as KRC: the first season its own (MODE_KRC_FIRST, TEQUIL start, up to N3 sols),
    # every season KRC's test (3 to 15 sols: fixed-Ls seasons whose frost still moves run on,
    # tday8.f 908-917), each extrapolated to its end.
    n_max = n3
    ta_prev = np.full(cases.ti.size, KRC_FIRST_TATM_K)
    for j in range(KRC_SEASONS):
        c, sun, cj = season(j, ta_prev)
        mid = np.zeros((cases.ti.size, n_max + 1, state.shape[1]))
        mode = MODE_KRC_FIRST if j == 0 else MODE_SEASON
        qs = _krc_first_qs(c, cfg) if j == 0 else None
        # the date's datum pressure for KRC's CO2 partial pressure (tlats8.f 243, 401), in
        # fixed-Ls runs too: their date advances
        datum = _atm.viking_pressure_factor(c.ls) if moving else np.ascontiguousarray(dates[:, j])
        out = _march_cases(c, dataclasses.replace(cj, max_sols=n_max), sun, mode, state, mid, krc_n2=n2, krc_qs=qs,
                           datum=datum, krc_season=True)
        ta_prev = out["ta"].mean(axis=1)
        state = _season_end_state(mid, out["n_sols"], sols, c.pressure, cfg, datum)
    if moving:
        out["converged"][:] = True  # KRC's season test has run: a season's sol is not a periodic state
    return sun, out


def _krc_elevation(elevation_m: ArrayLike, shape: tuple[int, ...]) -> NDArray:
    """The elevation (m) of every case, for KRC's path when the pressure is given too."""
    z = _checked("elevation_m", elevation_m, -12_000.0, 30_000.0, "m")
    try:
        return np.array(np.broadcast_to(z, shape), dtype=float).ravel()
    except ValueError as exc:
        raise InputError(f"expected elevation_m that broadcasts to the cases' shape {shape}, found "
                         f"{np.shape(z)}", source="solve_diurnal") from exc


def _krc_reference_ta(cases: _Cases, cfg: ThermalConfig, n_step: int) -> NDArray | None:
    """Fixed-Ls KRC path: the sol-mean Ta of the default spin-up, which stands for KRC's
    season-79 Ta in the elevation behind the given pressure, so that every season's pressure
    takes KRC's scale height of the previous season's Ta (:func:`krc_scale_height_factor`;
    KRC does so in fixed-Ls runs too, tlats8.f 371-381: the first season's from 200 K).
    None in seasonal mode (its callers pass their own)."""
    if cfg.spinup == "seasonal":
        return None
    sun = _sunlight(cases, 24.0 * (np.arange(n_step) + 0.5) / n_step, cfg)
    return _march_cases(cases, cfg, sun, MODE_EQUILIBRIUM)["ta"].mean(axis=1)


def solve_diurnal(ti: ArrayLike, albedo: ArrayLike, *, lat_deg: ArrayLike, ls_deg: ArrayLike,
                  tau: ArrayLike = 0.5, pressure_pa: ArrayLike | None = None,
                  elevation_m: ArrayLike | None = None, emissivity: ArrayLike = 1.0,
                  slope_deg: ArrayLike = 0.0, slope_azimuth_deg: ArrayLike = 0.0,
                  sun_dist_au: ArrayLike | None = None, subsolar_lat_deg: ArrayLike | None = None,
                  config: ThermalConfig | None = None, seasonal: bool | None = None) -> DiurnalSolution:
    """Run the model to its periodic state for every case of a broadcast batch.

    Parameters are those of :func:`diurnal_temperature` (without ``hours``); all of them
    broadcast against each other. Returns the whole final sol at the model's own steps.
    """
    cfg = config or ThermalConfig()
    if seasonal is not None:
        cfg = dataclasses.replace(cfg, spinup="seasonal" if seasonal else "fixed-ls")
    krc_path = cfg.frost.start == "krc" or cfg.spinup == "seasonal"
    both = krc_path and pressure_pa is not None and elevation_m is not None
    cases = _check_cases(ti, albedo, emissivity, lat_deg, ls_deg, tau, pressure_pa, None if both else elevation_m,
                         slope_deg, slope_azimuth_deg, sun_dist_au, subsolar_lat_deg)
    # KRC's loop takes the elevation when it is given (with the pressure or alone)
    z = _krc_elevation(elevation_m, cases.shape) if krc_path and elevation_m is not None else None
    n_step = int(cfg.steps_per_sol)
    if cfg.frost.start == "krc":
        ta_ref = _krc_reference_ta(cases, cfg, n_step) if z is None else None
        sun, out = _krc_spinup(cases, cfg, n_step, ta_ref=ta_ref, elevation=z)
    else:
        sun = _sunlight(cases, 24.0 * (np.arange(n_step) + 0.5) / n_step, cfg)
        out = _march_cases(cases, cfg, sun)
        if cfg.spinup == "seasonal" and cfg.frost.enabled:
            out = _seasonal_cap(cases, cfg, sun, out)
            out = _frost_seasons(cases, cfg, n_step, out, z)
    curve = cases.shape + (n_step,)
    return DiurnalSolution(
        hours=24.0 * (np.arange(n_step) + 1.0) / n_step,
        ts_k=out["ts"].reshape(curve),
        ta_k=out["ta"].reshape(curve),
        solar_surface_wm2=sun["surface"].reshape(curve),
        absorbed_solar_wm2=sun["absorbed"].reshape(curve),
        down_ir_wm2=out["down_ir"].reshape(curve),
        net_surface_flux_wm2=out["net"].reshape(cases.shape),
        n_sols=out["n_sols"].reshape(cases.shape),
        converged=out["converged"].reshape(cases.shape),
        frost_kg_m2=out["frost"].reshape(curve),
        frost_point_k=out["t_frost"].reshape(cases.shape),
    )


def periodic_interp_weights(step_hours_n: int, hours: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Indices and weights to sample a curve stored at ``24 (k+1)/n`` hours at ``hours``."""
    n = int(step_hours_n)
    pos = np.asarray(hours, dtype=float) / 24.0 * n - 1.0  # fractional index into the store
    lo = np.floor(pos).astype(np.int64)
    w = pos - lo
    return np.mod(lo, n), np.mod(lo + 1, n), w


def sample_curves(curves: NDArray, hours: ArrayLike) -> NDArray:
    """Linear, periodic interpolation of model curves (last axis = steps) at LTST ``hours``."""
    lo, hi, w = periodic_interp_weights(curves.shape[-1], np.asarray(hours, dtype=float))
    return curves[..., lo] * (1.0 - w) + curves[..., hi] * w


def diurnal_temperature(ti: ArrayLike, albedo: ArrayLike, *, lat_deg: ArrayLike, ls_deg: ArrayLike,
                        hours: ArrayLike, tau: ArrayLike = 0.5, pressure_pa: ArrayLike | None = None,
                        elevation_m: ArrayLike | None = None, emissivity: ArrayLike = 1.0,
                        slope_deg: ArrayLike = 0.0, slope_azimuth_deg: ArrayLike = 0.0,
                        sun_dist_au: ArrayLike | None = None,
                        subsolar_lat_deg: ArrayLike | None = None,
                        config: ThermalConfig | None = None, seasonal: bool | None = None) -> NDArray:
    """Periodic diurnal surface kinetic temperature, K.

    Parameters
    ----------
    ti : array_like
        Thermal inertia, J m^-2 K^-1 s^-1/2 (> 0).
    albedo : array_like
        Lambert (bolometric solar) albedo in [0, 1].
    lat_deg : array_like
        Latitude, deg.
    ls_deg : array_like
        Season, areocentric solar longitude in [0, 360], deg. By default the Sun is held at
        this Ls for the whole spin-up (a fixed-Ls periodic state, KRC's ``fixedls``
        reference); see ``seasonal``.
    hours : array_like, 1-D
        Local true solar times in [0, 24] at which to return temperatures, hours.
    tau : array_like, default 0.5
        Visible dust opacity referenced to 546 Pa (KRC TAUD); local opacity is tau P / 546.
    pressure_pa, elevation_m : array_like, optional
        Local surface pressure (Pa), or the elevation (m) from which the seasonal pressure is
        estimated with :func:`gisslip.thermal.atmosphere.seasonal_pressure` (KRC's
        Viking-Lander curve at ``ls_deg``, scaled by elevation). Exactly one is needed; for
        KRC's season loop (``start="krc"``, seasonal mode) both may be: the pressure is the
        output sol's, the elevation (KRC's input; also alone) sets the earlier seasons'
        pressures with KRC's scale height of the previous season's Ta (else inferred).
    emissivity : array_like, default 1.0
        Surface IR emissivity in (0, 1].
    slope_deg, slope_azimuth_deg : array_like, default 0
        Surface slope and the direction it faces (deg clockwise from north).
    sun_dist_au, subsolar_lat_deg : array_like, optional
        Override the Sun's distance (AU) and declination (deg) computed from ``ls_deg``
        (e.g. to use exactly KRC's values).
    config : ThermalConfig, optional
        Numerics and atmosphere settings (defaults: KRC's).
    seasonal : bool, optional
        Override ``config.spinup``: True spins up through the seasons (the ground carries
        the heat of earlier seasons, as KRC's normal run), False holds the Sun at ``ls_deg``.
        The default (``config.spinup``, itself "fixed-ls" by default) is fixed-Ls.

    Returns
    -------
    ndarray, shape ``broadcast(ti, albedo, ...) + (len(hours),)``
        Surface kinetic temperature, K.

    Raises
    ------
    gisslip.errors.InputError
        Negative or zero TI, albedo outside [0, 1], hours outside [0, 24], non-finite or
        out-of-range Ls, missing pressure and elevation, and similar.

    See Also
    --------
    solve_diurnal : the whole final sol with fluxes and convergence diagnostics.
    """
    h = check_hours(hours)
    if h.ndim != 1:
        raise InputError(f"expected a 1-D array of LTST hours, found shape {h.shape}", source="hours")
    sol = solve_diurnal(ti, albedo, lat_deg=lat_deg, ls_deg=ls_deg, tau=tau, pressure_pa=pressure_pa,
                        elevation_m=elevation_m, emissivity=emissivity, slope_deg=slope_deg,
                        slope_azimuth_deg=slope_azimuth_deg, sun_dist_au=sun_dist_au,
                        subsolar_lat_deg=subsolar_lat_deg, config=config, seasonal=seasonal)
    _warn_unconverged(sol, config or ThermalConfig())
    return sample_curves(sol.ts_k, h)


def _warn_unconverged(sol: DiurnalSolution, config: ThermalConfig) -> None:
    """A FitWarning, for the caller of :func:`diurnal_temperature`, when some cases did not
    reach the periodic state."""
    if not np.all(sol.converged):
        warnings.warn(f"{int(np.sum(~sol.converged))} of {sol.converged.size} cases did not reach "
                      f"the periodic state within {config.max_sols} sols", FitWarning, stacklevel=3)
