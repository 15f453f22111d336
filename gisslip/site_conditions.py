"""The thermal site columns a footprint's TI fit needs, filled from the data and the chain's
settings where the observation table does not carry them (a part of the chain's footprints step).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

import numpy as np

from gisslip.errors import InputError, SchemaError

__all__ = ["SiteSettings", "site_conditions"]


class SiteSettings(Protocol):
    """What :func:`site_conditions` reads of the chain's settings (:class:`gisslip.pipeline.ChainConfig`)."""

    @property
    def mission(self) -> str: ...
    @property
    def tau(self) -> float: ...
    @property
    def tau_table(self) -> str | None: ...
    @property
    def pressure_pa(self) -> float | None: ...


def site_conditions(footprints: Any, dtm: Any, config: SiteSettings, *, source: object = "footprints") -> Any:
    """Fill the thermal site columns a footprint's TI fit needs, from the data where the
    observation table does not carry them.

    ``lat_deg`` from each footprint's centre; ``ls_deg`` from its ``sol`` (the mission's
    calendar, :attr:`ChainConfig.mission`); ``tau`` and ``pressure_pa`` from the settings;
    ``elevation_m`` from the DTM under the centre (the fit turns it into a pressure).
    """
    from gisslip.crs import to_lonlat

    out = footprints.copy()
    centres = out.geometry.centroid
    if "lat_deg" not in out.columns:
        out["lat_deg"] = to_lonlat(centres.x.to_numpy(), centres.y.to_numpy(), out.crs)[1]
    if "ls_deg" not in out.columns:
        if config.mission != "msl" or "sol" not in out.columns:
            raise SchemaError("expected an 'ls_deg' column (or 'sol' with chain.mission = 'msl')", source=source,
                              field="ls_deg")
        from gisslip.thermal.orbit import ls_from_msl_sol

        out["ls_deg"] = ls_from_msl_sol(out["sol"].to_numpy(float))
    if "tau" not in out.columns:
        out["tau"] = _tau_at(out, config)
    if "pressure_pa" not in out.columns and config.pressure_pa is not None:
        out["pressure_pa"] = config.pressure_pa
    if "elevation_m" not in out.columns and "pressure_pa" not in out.columns:
        out["elevation_m"] = dtm.sample(np.column_stack([centres.x, centres.y]))
    return out


def _tau_at(footprints: Any, config: SiteSettings) -> Any:
    """Dust opacity per footprint: from ``config.tau_table`` at its sol, else the constant."""
    if config.tau_table is None:
        return config.tau
    from gisslip.limits import read_csv_capped
    from gisslip.table_checks import check_finite, numeric_column

    path = Path(config.tau_table)
    if not path.is_file():
        raise InputError("no such file", source=path, field="chain.tau_table")
    table = read_csv_capped(path, "dust opacity table")
    for column in ("sol", "tau"):
        if column not in table.columns:
            raise SchemaError("missing column; expected columns sol and tau", source=path, field=column)
        table[column] = numeric_column(table, column, path)
    check_finite(table, ["sol", "tau"], path)
    if table.empty:
        raise SchemaError("expected at least one row (sol, tau), found none", source=path, field="sol")
    if (table["tau"] <= 0).any():
        row = int(np.flatnonzero(table["tau"].to_numpy() <= 0)[0])
        raise SchemaError(f"expected a dust opacity > 0, found {table['tau'].iloc[row]} in row {row + 1}",
                          source=path, field="tau")
    if "sol" not in footprints.columns:
        raise SchemaError("expected a 'sol' column to look up chain.tau_table", source="footprints", field="sol")
    table = table.sort_values("sol")
    return np.interp(footprints["sol"].to_numpy(float), table["sol"].to_numpy(float), table["tau"].to_numpy(float))
