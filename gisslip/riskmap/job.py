"""A render's inputs checked and packed into one picklable :class:`Job`, the same for every block."""

from __future__ import annotations

import dataclasses
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from gisslip.errors import GisslipWarning, InputError
from gisslip.riskmap.bands import BANDS, SLOPE_BANDS, UNCERTAINTY_BANDS, Heading
from gisslip.riskmap.grid import Grid, open_grid
from gisslip.riskmap.models import ModelTable, is_monotone, model_table
from gisslip.riskmap.options import Prediction
from gisslip.riskmap.quantile_table import QuantileTable
from gisslip.riskmap.ti import (
    FootprintSource,
    RasterSource,
    check_ti_domain,
    footprint_source,
    raster_source,
    ti_preview,
)
from gisslip.slope import SlopeMode, window_half_cells


@dataclasses.dataclass(frozen=True, eq=False)
class Uncertainty:
    """What the uncertainty kernel needs besides the models (:mod:`gisslip.riskmap.uncertain`).

    ``gradient_var``: the variances of the plane fit's east and north gradient components
    (:func:`gradient_variance`); ``ti_rel_error``: a TI raster's relative error;
    ``parameters``: whether the models' covariances count; ``quantiles``: the two-expert
    quantile table, and ``quantile_arrays`` the same as the kernel reads it
    (:meth:`~gisslip.riskmap.quantile_table.QuantileTable.kernel_arrays`).
    """

    ti_rel_error: float
    gradient_var: tuple[float, float]
    parameters: bool
    quantiles: QuantileTable
    quantile_arrays: tuple[np.ndarray, np.ndarray] = ()  # type: ignore[assignment]  # set by prepare

    def __post_init__(self) -> None:
        if not self.quantile_arrays:  # the table as the kernel reads it, made once per render
            object.__setattr__(self, "quantile_arrays", self.quantiles.kernel_arrays())


def gradient_variance(sigma_z: float, half: int, res: tuple[float, float]) -> tuple[float, float]:
    """Variances of the plane fit's gradient components for independent elevation errors of
    ``sigma_z`` metres: ``gx = sum j z / (n sum j^2 res_x)`` over the ``n x n`` window, so
    ``var(gx) = sigma_z^2 / (n sum j^2 res_x^2)`` (north alike).

    >>> gradient_variance(0.3, 1, (1.0, 1.0))   # 3 x 3 window, 1 m cells: 0.09 / 6
    (0.015, 0.015)
    """
    n = 2 * half + 1
    sjj = sum(j * j for j in range(-half, half + 1))
    return tuple(float(sigma_z) ** 2 / (n * sjj * r * r) for r in res)  # type: ignore[return-value]


@dataclasses.dataclass(frozen=True)
class Job:
    """Everything one block needs; picklable, so dask workers get the same inputs."""

    grid: Grid
    half: int
    ti: RasterSource | FootprintSource | None
    classes: RasterSource | None
    table: ModelTable
    headings: tuple[Heading, ...]
    slope_mode: SlopeMode
    limit_pct: float
    strict: bool
    slope_bands: bool = False
    kernel_threads: int | None = None
    uncertainty: Uncertainty | None = None

    @property
    def bands(self) -> tuple:
        """(name, description, units) of each output band."""
        return BANDS + (UNCERTAINTY_BANDS if self.uncertainty else ()) + (SLOPE_BANDS if self.slope_bands else ())


def parse_headings(heading: Any) -> tuple[Heading, ...]:
    """One heading or several as a tuple of degrees in [0, 360) and ``"worst"``, checked."""
    items = [heading] if isinstance(heading, (str, int, float)) else list(heading)
    if not items:
        raise InputError("expected at least one heading", source="heading")
    out: list[Heading] = []
    for h in items:
        if isinstance(h, str) and h.strip().lower() == "worst":
            out.append("worst")
            continue
        try:
            value = float(h)
        except (TypeError, ValueError):
            raise InputError(f"expected a heading in degrees or 'worst', got {h!r}", source="heading") from None
        if not np.isfinite(value):
            raise InputError(f"expected a finite heading in degrees, got {h!r}", source="heading")
        out.append(value % 360.0)
    if len(set(out)) != len(out):
        raise InputError(f"headings repeat: {items!r}", source="heading")
    return tuple(out)


def prepare(model: Any, dtm: Any, ti: Any = None, classes: Any = None, prediction: Prediction | None = None) -> Job:
    """Check every input and option of a render (or a point prediction) and pack them into a :class:`Job`."""
    p = prediction or Prediction()
    _check_options(p)
    headings = parse_headings(p.heading)
    grid = open_grid(dtm)
    table = model_table(model, p.class_models, classes=classes is not None)
    if "worst" in headings and not is_monotone(model):
        warnings.warn("the worst heading is taken as straight uphill, which is the worst only for a model whose "
                      "slip does not decrease with slope; this model was fitted with monotone=False",
                      GisslipWarning, stacklevel=3)
    cls_src = raster_source(classes, grid, "nearest", "classes") if classes is not None else None
    ti_src = _ti_source(ti, grid, table, p, cls_src)
    if isinstance(ti_src, FootprintSource) and ti_src.terrain_class is not None and cls_src is None:
        warnings.warn("footprint TI without a class raster: cells take the nearest footprint of any class",
                      GisslipWarning, stacklevel=3)
        ti_src = dataclasses.replace(ti_src, terrain_class=None, token=ti_src.token + "-any")
    half = window_half_cells(min(grid.res), p.rover_length_m)
    return Job(grid, half, ti_src, cls_src, table, headings, p.slope_mode, float(p.limit_pct),
               p.out_of_domain == "nodata", uncertainty=_uncertainty(p, half, grid))


def _uncertainty(p: Prediction, half: int, grid: Grid) -> Uncertainty | None:
    """The uncertainty kernel's inputs, when asked for (the quantile table read once here)."""
    if not p.uncertainty:
        return None
    from gisslip.riskmap import quantile_table

    return Uncertainty(float(p.ti_rel_error), gradient_variance(p.dtm_vertical_precision_m, half, grid.res),
                       bool(p.parameter_uncertainty), quantile_table.load())


def _check_options(p: Prediction) -> None:
    if not (np.isfinite(p.limit_pct) and 0 < p.limit_pct <= 100):
        raise InputError(f"expected a slip limit in percent in (0, 100], got {p.limit_pct!r}", source="limit_pct")
    if p.slope_mode not in ("pitch", "tilt"):
        raise InputError(f"expected 'pitch' or 'tilt', got {p.slope_mode!r}", source="slope_mode")
    if p.out_of_domain not in ("flag", "nodata"):
        raise InputError(f"expected 'flag' or 'nodata', got {p.out_of_domain!r}", source="out_of_domain")
    for name in ("ti_rel_error", "dtm_vertical_precision_m"):
        value = getattr(p, name)
        if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
            raise InputError(f"expected a finite number >= 0, got {value!r}", source=name)
    if p.ti_resampling not in ("bilinear", "nearest", "cubic"):
        raise InputError(f"expected 'bilinear', 'nearest' or 'cubic', got {p.ti_resampling!r}",
                         source="ti_resampling")


def _ti_source(ti: Any, grid: Grid, table: ModelTable, p: Prediction,
               classes: RasterSource | None = None) -> RasterSource | FootprintSource | None:
    """The TI input as a raster or footprint source, its values checked against the model's TI
    scale (those of the cells, or footprints, the sand model applies to where classes say)."""
    if ti is None:
        if table.needs_ti:
            raise InputError("the model has more than one expert and needs thermal inertia; give a TI raster or "
                             "GTS footprints", source="ti")
        return None
    src: RasterSource | FootprintSource
    if isinstance(ti, (str, os.PathLike)) and Path(ti).suffix.lower() in (".gpkg", ".geojson", ".fgb", ".shp"):
        from gisslip.layer import get_plugin

        src = footprint_source(get_plugin("gts_footprints").open(ti), grid, p.footprint_max_distance_m)
    elif hasattr(ti, "geometry") or hasattr(getattr(ti, "data", None), "geometry"):
        src = footprint_source(ti, grid, p.footprint_max_distance_m)
    else:
        src = raster_source(ti, grid, p.ti_resampling, "ti")
    if isinstance(src, RasterSource):
        values, codes = ti_preview(src, grid, classes)
        check_ti_domain(values, table, src.path, classes=codes)
    else:
        check_ti_domain(src.ti, table, "footprints", classes=src.terrain_class)
    return src
