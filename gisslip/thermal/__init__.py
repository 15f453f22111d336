"""Mars surface thermal model and thermal-inertia fitting (issue 3).

Public API (re-exported here):

* :func:`diurnal_temperature` - periodic diurnal surface temperature, batched and broadcast.
* :func:`solve_diurnal` - the same with the whole final sol, fluxes and diagnostics.
* :class:`ThermalConfig`, :class:`AtmosphereConfig` - numerics and KRC-like atmosphere.
* :func:`fit_ti` -> :class:`TIFit` - TI and albedo from binned temperatures (with a CI).
* :class:`SiteConditions`, :class:`TableGrid`, :func:`build_table` - cached lookup tables.
* :func:`fit_footprints` - the GTS pipeline over many footprints (:mod:`~gisslip.thermal.gts`).
* :func:`simulate_gts_series` - synthetic GTS samples with artefacts.

Submodules: :mod:`~gisslip.thermal.orbit` (season, Sun, local time),
:mod:`~gisslip.thermal.atmosphere` (pressure, opacities, two-stream sunlight),
:mod:`~gisslip.thermal.model` (conduction and spin-up).
"""

from gisslip.thermal.fit import TIFit, fit_ti
from gisslip.thermal.gts import fit_footprints
from gisslip.thermal.model import (
    AtmosphereConfig,
    DiurnalSolution,
    ThermalConfig,
    diurnal_temperature,
    solve_diurnal,
)
from gisslip.thermal.simulate import simulate_gts_series
from gisslip.thermal.table import SiteConditions, TableGrid, build_table

__all__ = [
    "AtmosphereConfig",
    "DiurnalSolution",
    "ThermalConfig",
    "diurnal_temperature",
    "solve_diurnal",
    "TIFit",
    "fit_ti",
    "fit_footprints",
    "simulate_gts_series",
    "SiteConditions",
    "TableGrid",
    "build_table",
]
