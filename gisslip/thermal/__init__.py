"""Mars surface thermal model and thermal-inertia fitting (issue 3).

Public API (re-exported here):

* :func:`diurnal_temperature` - periodic diurnal surface temperature, batched and broadcast.
* :func:`solve_diurnal` - the same with the whole final sol, fluxes and diagnostics.
* :class:`ThermalConfig`, :class:`AtmosphereConfig` - numerics and KRC-like atmosphere.

Submodules: :mod:`~gisslip.thermal.orbit` (season, Sun, local time),
:mod:`~gisslip.thermal.atmosphere` (pressure, opacities, two-stream sunlight),
:mod:`~gisslip.thermal.model` (conduction and spin-up).
"""

from gisslip.thermal.model import (
    AtmosphereConfig,
    DiurnalSolution,
    ThermalConfig,
    diurnal_temperature,
    solve_diurnal,
)

__all__ = [
    "AtmosphereConfig",
    "DiurnalSolution",
    "ThermalConfig",
    "diurnal_temperature",
    "solve_diurnal",
]
