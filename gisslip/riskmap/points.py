"""Predictions at points, equal to the map's value at the cell under each point."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from gisslip.errors import InputError
from gisslip.riskmap.bands import DEFAULT_LIMIT_PCT
from gisslip.riskmap.block import block_inputs_sd
from gisslip.riskmap.job import Job, prepare
from gisslip.riskmap.kernel import risk_kernel
from gisslip.riskmap.options import OutOfDomain, Prediction, Resampling
from gisslip.riskmap.state import BlockState
from gisslip.riskmap.uncertain import slope_sd_at, uncertainty_kernel
from gisslip.slope import ROVER_LENGTH_M, SlopeMode, plane_gradient


def predict_at(model: Any, dtm: Any, ti: Any, points: Any, heading_deg: Any = "worst", *, classes: Any = None,
               limit_pct: float = DEFAULT_LIMIT_PCT, class_models: Mapping[int, Any] | None = None,
               footprint_max_distance_m: float = 10.0,
               ti_resampling: Resampling = "bilinear", slope_mode: SlopeMode = "pitch",
               out_of_domain: OutOfDomain = "flag", rover_length_m: float = ROVER_LENGTH_M,
               uncertainty: bool = False) -> Any:
    """Slip prediction at points, equal to the map's value at the cell under each point.

    Parameters
    ----------
    model, dtm, ti, classes, limit_pct, class_models, footprint_max_distance_m, ti_resampling, slope_mode,
    out_of_domain, rover_length_m
        As :func:`render`.
    uncertainty : bool
        As :func:`render` (with :class:`~gisslip.riskmap.options.Prediction`'s default errors):
        the slope's, TI's and parameters' uncertainty, and three more columns.
    points : shapely Points, GeoSeries/GeoDataFrame or (N, 2) array
        Locations: a GeoSeries/GeoDataFrame in any Mars CRS (reprojected to the DTM's);
        bare Points and arrays in the DTM's CRS, metres (see :mod:`gisslip.geoinput`).
    heading_deg : float, "worst" or array_like
        Heading per point (broadcast), degrees clockwise from north; ``"worst"``: uphill.

    Returns
    -------
    pandas.DataFrame
        One row per point: ``x, y, heading_deg, slope_deg, ti, terrain_class,
        slip_mean_pct, slip_std_pct, p_exceed, expert, flags`` (NaN where no prediction); with
        ``uncertainty``, also ``slope_sd_deg, ti_sd, slip_q05_pct, slip_q95_pct, spread_source``.
    """
    from gisslip.geoinput import points_xy

    job = prepare(model, dtm, ti, classes, Prediction(
        heading="worst", limit_pct=limit_pct, class_models=class_models,
        footprint_max_distance_m=footprint_max_distance_m, ti_resampling=ti_resampling, slope_mode=slope_mode,
        out_of_domain=out_of_domain, rover_length_m=rover_length_m, uncertainty=uncertainty))
    return predict_job(job, points_xy(points, job.grid.crs_wkt), heading_deg)


def point_headings(heading_deg: Any, n: int) -> np.ndarray:
    """One finite heading per point (a scalar is broadcast), degrees."""
    from gisslip.pose import validate_angles

    try:
        heads = np.broadcast_to(np.asarray(heading_deg, float), (n,)).copy()
    except (TypeError, ValueError):
        raise InputError(f"expected one heading in degrees or one per point ({n}), got {str(heading_deg)[:60]!r}",
                         source="heading_deg") from None
    return validate_angles(heads, "heading_deg", source="heading_deg")


def predict_job(job: Job, xy: np.ndarray, heading_deg: Any) -> Any:
    """:func:`predict_at` on a prepared job (:func:`gisslip.riskmap.job.prepare`): one DataFrame row per point."""
    import pandas as pd

    from gisslip.slope import slope_along, worst_heading

    n = len(xy)
    worst = isinstance(heading_deg, str)
    if worst and heading_deg.lower() != "worst":
        raise InputError(f"expected headings in degrees or 'worst', got {heading_deg!r}", source="heading_deg")
    heads = np.zeros(n) if worst else point_headings(heading_deg, n)
    gx, gy, tiv, tisd, clv = inputs_sd_at(job, xy)
    if worst:
        heads, slope = worst_heading(gx, gy)
    else:
        slope = slope_along(gx, gy, heads, job.slope_mode)
    sx = point_slope_sd(job, gx, gy, heads, worst)
    out = predict_cells(job, slope, sx, tiv, tisd, clv)
    frame = pd.DataFrame({
        "x": xy[:, 0], "y": xy[:, 1], "heading_deg": heads, "slope_deg": slope,
        "ti": np.full(n, np.nan) if tiv is None else tiv,
        "terrain_class": np.full(n, -1) if clv is None else clv,
        "slip_mean_pct": out[0].astype(float), "slip_std_pct": out[1].astype(float),
        "p_exceed": out[2].astype(float), "expert": out[3].astype(float), "flags": out[4].astype(np.int64),
    })
    if job.uncertainty is not None:
        frame = frame.assign(slope_sd_deg=sx, ti_sd=np.full(n, np.nan) if tisd is None else tisd,
                             slip_q05_pct=out[5].astype(float), slip_q95_pct=out[6].astype(float),
                             spread_source=out[7].astype(float))
    return frame


def point_slope_sd(job: Job, gx: np.ndarray, gy: np.ndarray, heads: np.ndarray, worst: bool) -> np.ndarray:
    """Each point's slope standard deviation (degrees) from the DTM's precision (zeros without uncertainty)."""
    sx = np.zeros(len(gx))
    if job.uncertainty is not None:
        slope_sd_at(np.asarray(gx, float), np.asarray(gy, float), np.asarray(heads, float), bool(worst),
                    job.slope_mode == "tilt", np.array(job.uncertainty.gradient_var), sx)
    return sx


def predict_cells(job: Job, slope: np.ndarray, slope_sd: np.ndarray, ti: np.ndarray | None,
                  ti_sd: np.ndarray | None, classes: np.ndarray | None) -> np.ndarray:
    """The bands (1-5, and 6-8 with uncertainty) of cells given as 1-D arrays: ``(bands, n)``."""
    row = _as_row
    if job.uncertainty is None:
        return risk_kernel(slope[None, :], row(ti), job.table, limit_pct=job.limit_pct, classes=row(classes),
                           strict=job.strict)[:, 0, :]
    u = job.uncertainty
    return uncertainty_kernel(slope[None, :], row(ti), job.table, u.quantiles, limit_pct=job.limit_pct,
                              slope_sd=slope_sd[None, :], ti_sd=row(ti_sd), ti_rel_error=u.ti_rel_error,
                              classes=row(classes), strict=job.strict, parameters=u.parameters)[:, 0, :]


def _as_row(a: np.ndarray | None) -> np.ndarray | None:
    """A 1-D array as one row of a 2-D grid (None stays None)."""
    return None if a is None else a[None, :]


def inputs_at(job: Job, xy: np.ndarray,
              block: int = 1024) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Gradient, TI and class at the cells under points (NaN/-1 off the raster): :func:`inputs_sd_at`."""
    gx, gy, tiv, _, clv = inputs_sd_at(job, xy, block)
    return gx, gy, tiv, clv


def inputs_sd_at(job: Job, xy: np.ndarray, block: int = 1024) -> tuple[np.ndarray, np.ndarray, np.ndarray | None,
                                                                       np.ndarray | None, np.ndarray | None]:
    """Gradient, TI, the TI's sd (footprint intervals, with uncertainty; else None) and class at
    the cells under points (NaN/-1 off the raster).

    Points are grouped by the map block they fall in and each group's bounding window is
    computed like a map block, so a value equals the map's at that cell and memory stays
    bounded however the points are spread.
    """
    g = job.grid
    n = len(xy)
    gx, gy = np.full(n, np.nan), np.full(n, np.nan)
    tiv = np.full(n, np.nan) if job.ti is not None else None
    tisd = np.full(n, np.nan) if job.uncertainty is not None and getattr(job.ti, "ti_sd", None) is not None else None
    clv = np.full(n, -1, np.int32) if job.classes is not None else None
    if n == 0:
        return gx, gy, tiv, tisd, clv
    cols, rows = ~g.transform @ (xy[:, 0], xy[:, 1])
    rows, cols = np.floor(rows).astype(np.int64), np.floor(cols).astype(np.int64)
    inside = (rows >= 0) & (rows < g.height) & (cols >= 0) & (cols < g.width)
    idx = np.flatnonzero(inside)
    if idx.size == 0:
        return gx, gy, tiv, tisd, clv
    key = (rows[idx] // block) * (g.width // block + 1) + cols[idx] // block
    order = np.argsort(key, kind="stable")
    idx, key = idx[order], key[order]
    state = BlockState()
    try:
        for grp in np.split(idx, np.flatnonzero(np.diff(key)) + 1):
            rr, cc = rows[grp], cols[grp]
            wc0, wr0 = int(cc.min()), int(rr.min())
            w, h = int(cc.max()) - wc0 + 1, int(rr.max()) - wr0 + 1
            bz, bt, bsd, bc = block_inputs_sd(job, state, (wc0, wr0, w, h), with_sd=tisd is not None)
            bx, by = plane_gradient(bz, *g.res, job.half)
            gx[grp], gy[grp] = bx[rr - wr0, cc - wc0], by[rr - wr0, cc - wc0]
            if tiv is not None and bt is not None:
                tiv[grp] = bt[rr - wr0, cc - wc0]
            if tisd is not None and bsd is not None:
                tisd[grp] = bsd[rr - wr0, cc - wc0]
            if clv is not None and bc is not None:
                clv[grp] = bc[rr - wr0, cc - wc0]
    finally:
        state.close()
    return gx, gy, tiv, tisd, clv
