"""CO2 frost settings and the frost point, as KRC defines them (``reference/krc/frost``).

* Frost point of the ground: CO2's vapour-pressure law ``ln p = A - B / T`` (KRC SatPrA
  27.9546, SatPrB 3182.48, p in Pa) at the local CO2 partial pressure ``(1 - 0.055) P``
  (KRC's FANON = 0.055 is the non-condensing fraction). 146.3 K at 520 Pa; KRC's reference
  runs held it at a fixed 146 K (TFROST, LVFT off), which :class:`FrostConfig` allows.
* Saturation point of KRC's one-layer atmosphere: the same law one pressure scale height
  up (``p / e``); it reproduces the ``t_atm_sat`` KRC reports to 0.05 K.

Examples
--------
>>> round(float(frost_point_k(520.0)), 1)
146.3
>>> round(float(atmosphere_saturation_k(536.333)), 2)
140.03
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gisslip.errors import InputError

__all__ = ["FrostConfig", "frost_point_k", "atmosphere_saturation_k"]

_SAT_A = 27.9546
_SAT_B = 3182.48
#: Non-condensing fraction of the Mars atmosphere (KRC FANON).
NONCONDENSING_FRACTION = 0.055


@dataclass(frozen=True)
class FrostConfig:
    """CO2 frost on the ground; the defaults are KRC's master-deck values.

    Parameters
    ----------
    enabled : bool, default True
        Hold the surface at the frost point while frost is present and account for the
        latent heat. With False the ground can cool without limit (and polar night then
        has no periodic state).
    frost_point_k : float or None, default None
        Fixed frost point, K (KRC TFROST with LVFT off, 146 K in its reference runs). None
        takes it from the local pressure (:func:`frost_point_k`).
    albedo : float or None, default 0.65
        Albedo of thick frost (AFROST). Frost of mass M has ``a + (A - a) exp(-M / scale)``
        with A the soil's albedo. None: the soil's albedo (frost then changes only the
        temperature floor and adds latent heat).
    emissivity : float or None, default 0.95
        Emissivity of frost-covered ground (FEMIS); None: the soil's.
    albedo_scale_kg_m2 : float, default 50
        Frost mass over which the albedo goes from the soil's to ``albedo`` (FROEXT).
    latent_heat_j_kg : float, default 589944
        Latent heat of CO2 sublimation (CFROST).
    start : {"equilibrium", "frost-point", "krc"}, default "equilibrium"
        Where a fixed-Ls spin-up starts. ``"equilibrium"``: isothermal at the radiative
        equilibrium of the sol-mean fluxes, with the sol-mean reset every sol.
        ``"frost-point"``: isothermal at the frost point, and sols with frost march plainly
        (no mean reset), so the periodic state is approached from the frosted side.
        ``"krc"``: KRC's own fixed-Ls path (80 seasons of 17.17 days whose pressure follows
        the Viking-Lander curve of each season's date, each run to KRC's season test, 3 sols
        when nothing moves, and extrapolated to its end; the output is the last season's
        last sol, so near but not at the periodic
        state; fixed-Ls only). They differ only where the periodic state is not unique: KRC's
        rule that the step in which the last frost sublimates stays at the frost point (its
        leftover energy lost, KRC tday8.f) can leave two periodic states whose frost lasts
        one step longer or shorter (docs/thermal.md, *Frost set*). Cases that never reach
        the frost point are the same (with ``"krc"``: to within KRC's own convergence).
    bare_albedo : {"soil", "krc"}, default "soil"
        Albedo of bare ground. ``"soil"``: the soil's, always (frost brightens the ground only
        while it is there). ``"krc"``: KRC's rule (tlats8.f, decided once a season from the
        frost the season begins with): a sol that begins with frost on the ground has
        ``albedo`` for its bare ground, its sky and terrain-reflected light and the
        atmosphere's two-stream all sol, even after the frost has gone (docs/thermal.md,
        *CO2 frost on slopes*). Use it to compare with KRC; it is a convention, not physics.
        To compare with a KRC fixed-Ls run, use ``start="krc"`` with it (ibid., *Which
        start*: with KRC's conventions the periodic state need not be unique).
    """

    enabled: bool = True
    frost_point_k: float | None = None
    albedo: float | None = 0.65
    emissivity: float | None = 0.95
    albedo_scale_kg_m2: float = 50.0
    latent_heat_j_kg: float = 589_944.0
    start: Literal["equilibrium", "frost-point", "krc"] = "equilibrium"
    bare_albedo: Literal["soil", "krc"] = "soil"

    def __post_init__(self) -> None:
        if self.bare_albedo not in ("soil", "krc"):
            raise InputError(f"expected 'soil' or 'krc', found {self.bare_albedo!r}",
                             source="FrostConfig", field="bare_albedo")
        if self.start not in ("equilibrium", "frost-point", "krc"):
            raise InputError(f"expected 'equilibrium', 'frost-point' or 'krc', found {self.start!r}",
                             source="FrostConfig", field="start")
        if self.frost_point_k is not None and not 50.0 <= self.frost_point_k <= 250.0:
            raise InputError(f"expected a frost point in [50, 250] K, found {self.frost_point_k!r}",
                             source="FrostConfig", field="frost_point_k")
        if self.albedo is not None and not 0.0 <= self.albedo <= 1.0:
            raise InputError(f"expected an albedo in [0, 1], found {self.albedo!r}",
                             source="FrostConfig", field="albedo")
        if self.emissivity is not None and not 0.0 < self.emissivity <= 1.0:
            raise InputError(f"expected an emissivity in (0, 1], found {self.emissivity!r}",
                             source="FrostConfig", field="emissivity")
        for name in ("albedo_scale_kg_m2", "latent_heat_j_kg"):
            if not getattr(self, name) > 0:
                raise InputError(f"expected a positive number, found {getattr(self, name)!r}",
                                 source="FrostConfig", field=name)

    def point_k(self, pressure_pa: ArrayLike) -> NDArray:
        """The frost point used at local pressure ``pressure_pa``, K."""
        p = np.asarray(pressure_pa, dtype=float)
        if self.frost_point_k is not None:
            return np.full(p.shape, float(self.frost_point_k))
        return frost_point_k(p)


def _co2_saturation_k(co2_pa: NDArray) -> NDArray:
    return _SAT_B / (_SAT_A - np.log(np.maximum(co2_pa, 1e-3)))


def frost_point_k(pressure_pa: ArrayLike) -> NDArray:
    """CO2 frost point at the ground for total surface pressure ``pressure_pa``, K."""
    return _co2_saturation_k((1.0 - NONCONDENSING_FRACTION) * np.asarray(pressure_pa, dtype=float))


def atmosphere_saturation_k(pressure_pa: ArrayLike, datum_factor: ArrayLike | None = None) -> NDArray:
    """Saturation temperature of KRC's one-layer atmosphere over surface pressure ``pressure_pa``, K.

    With ``datum_factor`` (the date's datum pressure over the annual mean, KRC's PZREF /
    PTOTAL) the CO2 partial pressure is KRC's seasonal one: KRC (KPREF = 1) counts every
    seasonal change of pressure as CO2, so the non-condensing gas is FANON of the annual
    mean, P (1 - FANON / f), not FANON of P (tlats8.f 235, 243, 401: PGASG = PGASM + PZREF -
    PTOTAL, TATMIN from PFACTOR PGASG / e).

    >>> round(float(atmosphere_saturation_k(1051.7, 617.12 / 546.0)), 3)  # KRC's TATMIN: 144.354
    144.354
    """
    p = np.asarray(pressure_pa, dtype=float)
    if datum_factor is None:
        co2 = (1.0 - NONCONDENSING_FRACTION) * p
    else:
        co2 = p * (1.0 - NONCONDENSING_FRACTION / np.asarray(datum_factor, dtype=float))
    return _co2_saturation_k(co2 / np.e)
