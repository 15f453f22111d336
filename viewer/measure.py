"""The measure tool: a polyline's length on the Mars sphere and its profile at DTM resolution.

The profile samples the DTM every cell along the line (elevation, and the slope along the
line from those samples) and, with a slip model, runs the risk-map kernel on the same
segments (:func:`gisslip.route.route_risk` with the DTM cell as the segment length), so the
predicted slip and its band are what the risk map gives for a rover driving that line.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
import shapely

from gisslip.crs import geodesic_length_m, to_lonlat
from gisslip.errors import GisslipError

__all__ = ["Profile", "path_lengths", "profile_along", "profile_image", "bilinear_heights"]


class Profile(NamedTuple):
    """Samples along a measured line, one per DTM cell (``distance_m`` from the first point)."""

    distance_m: np.ndarray
    elevation_m: np.ndarray
    slope_deg: np.ndarray
    """Slope along the line from the DTM samples (positive uphill), degrees, between samples."""
    slip_distance_m: np.ndarray
    """Mid-points of the risk segments, metres along the line (empty without a model)."""
    slip_mean_pct: np.ndarray
    slip_std_pct: np.ndarray
    model_slope_deg: np.ndarray
    """The slope the model used (rover-scale plane fit, along the heading), per segment."""
    lengths: dict
    note: str


def path_lengths(xy: np.ndarray, crs: Any, z: np.ndarray | None = None) -> dict[str, float]:
    """Lengths of the polyline ``xy`` (scene CRS): on the Mars sphere (great circles), in the
    projection, and along the surface (sphere length with the elevation change) when ``z``."""
    xy = np.asarray(xy, float)
    lon, lat = to_lonlat(xy[:, 0], xy[:, 1], crs)
    out = {"sphere_m": geodesic_length_m(lon, lat),
           "projected_m": float(np.hypot(*np.diff(xy, axis=0).T).sum()) if len(xy) > 1 else 0.0}
    if z is not None:
        ok = np.isfinite(z)
        out["surface_m"] = geodesic_length_m(lon[ok], lat[ok], z[ok]) if ok.sum() > 1 else float("nan")
    return out


def _densify(xy: np.ndarray, cell: float) -> np.ndarray:
    return shapely.get_coordinates(shapely.segmentize(shapely.LineString(xy), cell))


#: Largest DTM window (cells) read for bilinear profile samples; longer lines use cell values.
_BILINEAR_WINDOW_MAX = 16_000_000


def bilinear_heights(dtm: Any, pts: np.ndarray) -> np.ndarray:
    """DTM elevations at ``pts``, bilinear between cell centres (NaN off the DTM or at nodata),
    so the slope between samples one cell apart is not a staircase of cell values."""
    from rasterio.windows import Window
    from scipy.ndimage import map_coordinates

    cols, rows = ~dtm.transform @ (pts[:, 0], pts[:, 1])
    cols, rows = np.asarray(cols) - 0.5, np.asarray(rows) - 0.5
    h, w = dtm.shape
    c0, r0 = max(0, int(np.floor(cols.min()))), max(0, int(np.floor(rows.min())))
    c1, r1 = min(w, int(np.ceil(cols.max())) + 2), min(h, int(np.ceil(rows.max())) + 2)
    if c1 <= c0 or r1 <= r0 or (c1 - c0) * (r1 - r0) > _BILINEAR_WINDOW_MAX:
        return np.asarray(dtm.sample(pts), float)
    z = dtm.read(Window(c0, r0, c1 - c0, r1 - r0), band=1)
    out = map_coordinates(z, [rows - r0, cols - c0], order=1, mode="nearest")
    off = (cols < -0.5) | (rows < -0.5) | (cols > w - 0.5) | (rows > h - 0.5)
    out[off] = np.nan
    return out


def profile_along(xy: np.ndarray, dtm: Any, crs: Any, *, model: Any = None, ti: Any = None, classes: Any = None,
                  limit_pct: float = 30.0) -> Profile:
    """The profile of the polyline ``xy`` (scene CRS, >= 2 points) over ``dtm``.

    Without ``model`` (or when the kernel cannot run) the slip arrays are empty and ``note``
    says why.
    """
    cell = float(min(dtm.res))
    pts = _densify(np.asarray(xy, float), cell)
    dist = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    z = bilinear_heights(dtm, pts)
    with np.errstate(invalid="ignore", divide="ignore"):
        slope = np.degrees(np.arctan(np.diff(z) / np.diff(dist)))
    empty = np.empty(0)
    slip = (empty, empty, empty, empty)
    note = ""
    if model is None:
        note = "no slip model loaded"
    else:
        try:
            from gisslip.route import route_risk

            seg, _ = route_risk(model, dtm, ti, pts, classes=classes, limit_pct=limit_pct, max_segment_m=cell)
            length = seg["length_m"].to_numpy()
            mid = np.cumsum(length) - length / 2
            slip = (mid, seg["slip_mean_pct"].to_numpy(float), seg["slip_std_pct"].to_numpy(float),
                    seg["slope_deg"].to_numpy(float))
        except (GisslipError, ValueError) as exc:  # a path the model cannot predict on: shown in the panel
            note = f"no slip prediction: {type(exc).__name__}: {exc}"
    return Profile(dist, z, slope, *slip, lengths=path_lengths(pts, crs, z), note=note)


def profile_image(p: Profile, *, limit_pct: float | None = None, dpi: int = 80) -> np.ndarray:
    """Elevation, slope and predicted slip (mean and +/- 1 std band) against distance, as RGB."""
    from matplotlib.figure import Figure

    from .plots import figure_to_array

    rows = 3 if p.slip_distance_m.size else 2
    fig = Figure(figsize=(6.0, 1.6 * rows + 0.6), dpi=dpi)
    axes = fig.subplots(rows, 1, sharex=True)
    axes[0].plot(p.distance_m, p.elevation_m, color="0.2")
    axes[0].set_ylabel("elevation (m)")
    axes[0].set_title(f"{p.lengths['sphere_m']:.1f} m on the Mars sphere, {p.distance_m.size} samples", fontsize=9)
    mid = (p.distance_m[1:] + p.distance_m[:-1]) / 2
    axes[1].plot(mid, p.slope_deg, color="tab:blue", lw=1, label="DTM along the line")
    if p.model_slope_deg.size:
        axes[1].plot(p.slip_distance_m, p.model_slope_deg, color="tab:orange", lw=1, label="model input (rover scale)")
        axes[1].legend(fontsize=6, loc="upper right")
    axes[1].axhline(0, color="0.6", lw=0.5)
    axes[1].set_ylabel("slope (deg)")
    if rows == 3:
        d, m, s = p.slip_distance_m, p.slip_mean_pct, p.slip_std_pct
        axes[2].fill_between(d, m - s, m + s, color="tab:red", alpha=0.25, lw=0, label="+/- 1 std")
        axes[2].plot(d, m, color="tab:red", lw=1, label="expected slip")
        if limit_pct is not None and math.isfinite(limit_pct):
            axes[2].axhline(limit_pct, color="k", ls="--", lw=0.8, label=f"limit {limit_pct:g} %")
        axes[2].set_ylabel("slip (%)")
        axes[2].legend(fontsize=6, loc="upper right")
    axes[-1].set_xlabel("distance along the line (m)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
    fig.tight_layout()
    return figure_to_array(fig)
