"""Lookup tables of periodic diurnal curves over (TI, albedo), cached on disk by content hash.

A table holds the model's whole final sol (every time step) for a log-spaced TI grid and a
linear albedo grid at one set of site conditions. It is built once with
:func:`~gisslip.thermal.model.solve_diurnal` (one batch) and saved as ``.npz`` under
``<cache>/thermal_tables/<hash>.npz``, where the hash covers the site conditions, the grid,
every model setting and the table format version, so a change to any of them builds a new
table and a stale one is never read. The cache folder is, in order: the ``cache_dir``
argument, ``$GISSLIP_CACHE``, ``~/.cache/gisslip``; ``cache_dir=False`` turns caching off.

Examples
--------
>>> site = SiteConditions(lat_deg=-4.6, ls_deg=150.0, tau=0.5, pressure_pa=750.0)
>>> grid = TableGrid(n_ti=8, n_albedo=3)
>>> t = build_table(site, grid=grid, cache_dir=False)
>>> t.curves.shape
(8, 3, 384)
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gisslip._atomic import atomic_path
from gisslip.cache import default_cache_dir
from gisslip.errors import InputError
from gisslip.thermal.model import (
    ThermalConfig,
    check_ls,
    sample_curves,
    site_pressure,
    solve_diurnal,
)

__all__ = ["SiteConditions", "TableGrid", "LookupTable", "build_table", "default_cache_dir"]

_TABLE_VERSION = 2  # 2: frost, seasonal pressure from elevation


@dataclass(frozen=True)
class SiteConditions:
    """Everything about a site and a season that is fixed in a fit (not TI or albedo).

    Parameters
    ----------
    lat_deg : float
        Latitude, deg.
    ls_deg : float
        Season, Ls in [0, 360], deg.
    tau : float, default 0.5
        Visible dust opacity referenced to 546 Pa.
    pressure_pa : float, optional
        Local surface pressure, Pa. Or give ``elevation_m``.
    elevation_m : float, optional
        Elevation, m (the seasonal pressure of
        :func:`~gisslip.thermal.atmosphere.seasonal_pressure` at ``ls_deg``).
    emissivity : float, default 1.0
        Surface emissivity.
    slope_deg, slope_azimuth_deg : float, default 0
        Slope and the direction it faces (deg clockwise from north).
    sun_dist_au, subsolar_lat_deg : float, optional
        Overrides of the Sun's distance and declination.
    """

    lat_deg: float
    ls_deg: float
    tau: float = 0.5
    pressure_pa: float | None = None
    elevation_m: float | None = None
    emissivity: float = 1.0
    slope_deg: float = 0.0
    slope_azimuth_deg: float = 0.0
    sun_dist_au: float | None = None
    subsolar_lat_deg: float | None = None

    def __post_init__(self) -> None:
        # Plain floats, so equal sites hash (and name their cache file) identically.
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is not None:
                try:
                    object.__setattr__(self, f.name, float(v))
                except (TypeError, ValueError) as exc:
                    raise InputError(f"expected a number, found {v!r}", source="SiteConditions",
                                     field=f.name) from exc
        check_ls(self.ls_deg)
        site_pressure(self.pressure_pa, self.elevation_m, self.ls_deg)

    @property
    def pressure(self) -> float:
        """The local surface pressure used, Pa."""
        return float(site_pressure(self.pressure_pa, self.elevation_m, self.ls_deg))

    def model_kwargs(self) -> dict:
        """Keyword arguments for :func:`~gisslip.thermal.model.solve_diurnal`."""
        return dict(lat_deg=self.lat_deg, ls_deg=self.ls_deg, tau=self.tau, pressure_pa=self.pressure,
                    emissivity=self.emissivity, slope_deg=self.slope_deg,
                    slope_azimuth_deg=self.slope_azimuth_deg, sun_dist_au=self.sun_dist_au,
                    subsolar_lat_deg=self.subsolar_lat_deg)


@dataclass(frozen=True)
class TableGrid:
    """The (TI, albedo) grid of a lookup table.

    Parameters
    ----------
    ti_min, ti_max : float, default 15, 3000
        TI range, J m^-2 K^-1 s^-1/2 (log-spaced).
    n_ti : int, default 64
        Number of TI values (8.7 % apart with the defaults).
    albedo_min, albedo_max : float, default 0.02, 0.60
        Albedo range (linear).
    n_albedo : int, default 30
        Number of albedo values (0.02 apart with the defaults).
    """

    ti_min: float = 15.0
    ti_max: float = 3000.0
    n_ti: int = 64
    albedo_min: float = 0.02
    albedo_max: float = 0.60
    n_albedo: int = 30

    def __post_init__(self) -> None:
        if not (0 < self.ti_min < self.ti_max) or self.n_ti < 3:
            raise InputError("expected 0 < ti_min < ti_max and n_ti >= 3", source="TableGrid", field="ti")
        if not (0 <= self.albedo_min < self.albedo_max <= 1) or self.n_albedo < 3:
            raise InputError("expected 0 <= albedo_min < albedo_max <= 1 and n_albedo >= 3",
                             source="TableGrid", field="albedo")

    @property
    def ti(self) -> NDArray:
        return np.geomspace(self.ti_min, self.ti_max, self.n_ti)

    @property
    def albedo(self) -> NDArray:
        return np.linspace(self.albedo_min, self.albedo_max, self.n_albedo)


@dataclass(frozen=True)
class LookupTable:
    """Diurnal curves on a (TI, albedo) grid for one site.

    Attributes
    ----------
    site : SiteConditions
    grid : TableGrid
    config : ThermalConfig
    curves : ndarray (n_ti, n_albedo, n_steps)
        Surface temperature at the end of each model step, K (step k ends at
        ``24 (k+1) / n_steps`` LTST hours).
    converged : ndarray of bool (n_ti, n_albedo)
    key : str
        The content hash naming the cached file.
    """

    site: SiteConditions
    grid: TableGrid
    config: ThermalConfig
    curves: NDArray = field(repr=False)
    converged: NDArray = field(repr=False)
    key: str = ""

    @property
    def ti(self) -> NDArray:
        return self.grid.ti

    @property
    def albedo(self) -> NDArray:
        return self.grid.albedo

    @property
    def frost_point_k(self) -> float:
        """The CO2 frost point at the site's pressure, K (the model's, even with frost off)."""
        return float(self.config.frost.point_k(self.site.pressure))

    def sample(self, hours: ArrayLike) -> NDArray:
        """Curves at LTST ``hours`` (periodic linear interpolation): (n_ti, n_albedo, n_hours), K."""
        return sample_curves(self.curves, np.asarray(hours, dtype=float))


def _table_key(site: SiteConditions, grid: TableGrid, config: ThermalConfig) -> str:
    text = json.dumps({"v": _TABLE_VERSION, "site": dataclasses.asdict(site),
                       "grid": dataclasses.asdict(grid), "config": config.content_hash()},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def build_table(site: SiteConditions, *, grid: TableGrid | None = None,
                config: ThermalConfig | None = None,
                cache_dir: str | os.PathLike[str] | bool | None = None) -> LookupTable:
    """Build (or read from the cache) the lookup table of ``site``.

    Parameters
    ----------
    site : SiteConditions
    grid : TableGrid, optional
        Defaults to ``TableGrid()`` (64 TI x 30 albedo).
    config : ThermalConfig, optional
        Model settings (defaults: KRC's).
    cache_dir : path, bool or None
        Cache folder; ``None`` = the default folder, ``False`` = no cache.

    Returns
    -------
    LookupTable
    """
    grid = grid or TableGrid()
    config = config or ThermalConfig()
    key = _table_key(site, grid, config)
    path = None
    if cache_dir is not False:
        folder = default_cache_dir() if cache_dir is None or cache_dir is True else Path(cache_dir)
        path = folder / "thermal_tables" / f"{key}.npz"
        if path.exists():
            try:
                with np.load(path) as data:
                    return LookupTable(site, grid, config, data["curves"], data["converged"], key)
            except (OSError, ValueError, KeyError):
                pass  # an unreadable cache file is rebuilt below
    ti = grid.ti[:, None]
    alb = grid.albedo[None, :]
    sol = solve_diurnal(ti, alb, config=config, **site.model_kwargs())
    table = LookupTable(site, grid, config, sol.ts_k.astype(np.float64), sol.converged, key)
    if path is not None:
        try:
            with atomic_path(path, suffix=".npz.part") as tmp:
                with open(tmp, "wb") as fh:
                    np.savez(fh, curves=table.curves, converged=table.converged)
        except OSError:
            pass  # a read-only cache is not an error: the table is still returned
    return table
