"""Matching: drives in sand paired with thermal inertia from the ground (GTS) and from orbit.

Following the paper (section V):

* drives in sand only: terrain class sand, at least four wheels on sand, at least 0.5 m long;
* TI_GTS: the fitted TI of the nearest GTS footprint of the same terrain class (the mode
  class under the footprint), within ``max_distance_m``; its id and distance are kept;
* TI_THEMIS: the orbital TI pixel under the drive's midpoint, and (beyond the paper) the
  mean over the rover's own footprint (3 m x 2.8 m, aligned with the drive's heading);
* sites where no drive finds a same-class footprint are reported and left out, as the
  paper did for Moonlight Valley;
* (issue 24) the standard deviation of TI_GTS, ``ti_gts_sd``, from the footprint's fitted
  interval ``[ti_low, ti_high]`` (:func:`ti_sd_from_interval`), where the thermal fit and
  the slip model meet (neither imports the other).

The result is the training table of :mod:`gisslip.slip`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, cast

import numpy as np
import pandas as pd
import shapely

from gisslip.errors import InputError, SchemaError
from gisslip.layer import get_plugin
from gisslip.layer_raster import RasterLayer
from gisslip.layer_vector import VectorLayer
from gisslip.scene import Scene

__all__ = ["MatchResult", "sand_drives", "drive_midpoints", "footprint_classes", "rover_rectangles", "match_drives",
           "ti_sd_from_interval", "ROVER_LENGTH_M", "ROVER_WIDTH_M", "SAND_CLASS", "TI_INTERVAL_LEVEL"]

#: Curiosity's size (the paper, section V): 3 m long, 2.8 m wide.
ROVER_LENGTH_M, ROVER_WIDTH_M = 3.0, 2.8
SAND_CLASS = 1
#: Level of the TI fit's interval when the fits table does not state one (``fit_footprints``'s ``ci_level``).
TI_INTERVAL_LEVEL = 0.68


def _add_ti_sd(kept: pd.DataFrame, near: pd.DataFrame) -> None:
    """``ti_gts_sd`` of the matched footprints, when they have an interval."""
    if "nearest_ti_low" in near.columns and "nearest_ti_high" in near.columns:
        level = near["nearest_ti_level"].to_numpy(float) if "nearest_ti_level" in near.columns else TI_INTERVAL_LEVEL
        kept["ti_gts_sd"] = ti_sd_from_interval(near["nearest_ti_low"], near["nearest_ti_high"], level)


def ti_sd_from_interval(ti_low: Any, ti_high: Any, level: Any = TI_INTERVAL_LEVEL) -> np.ndarray:
    """TI standard deviation of a footprint from its interval at ``level``: ``(high - low) / (2 z)``.

    ``z = Phi^-1((1 + level) / 2)``, the normal form of issue 24 (to be replaced by
    ``gisslip.thermal.fit.ti_sigma`` once the calibrated intervals provide it).

    >>> float(np.round(ti_sd_from_interval(90.0, 110.0, 0.68), 3))
    10.056
    """
    from scipy.special import ndtri

    z = ndtri((1.0 + np.asarray(level, dtype=float)) / 2.0)
    return (np.asarray(ti_high, dtype=float) - np.asarray(ti_low, dtype=float)) / (2.0 * z)


@dataclasses.dataclass(frozen=True)
class MatchResult:
    """What matching produced.

    Attributes
    ----------
    drives : geopandas.GeoDataFrame
        The sand drives that passed the filters, with ``ti_gts``, ``gts_footprint_id``,
        ``gts_distance_m``, ``ti_themis`` (pixel under the midpoint), ``ti_themis_rover``
        (mean over the rover footprint), including unmatched ones (NaN TI_GTS).
    table : pandas.DataFrame
        The training table: matched drives only, columns ``site, sol, slope_deg, slip_pct,
        ti_gts, ti_themis`` then ``drive_id, gts_footprint_id, gts_distance_m, ti_themis_rover``
        (and ``ti_gts_sd`` when the footprints have ``ti_low``, ``ti_high``).
    excluded_sites : pandas.DataFrame
        Sites left out (``site, n_drives, reason``).
    filtered : dict
        Drives removed by each filter.
    """

    drives: object
    table: pd.DataFrame
    excluded_sites: pd.DataFrame
    filtered: dict


def sand_drives(drives, *, sand_class: int = SAND_CLASS, min_wheels_on_sand: int = 4,
                min_length_m: float = 0.5) -> tuple[Any, dict]:
    """The drives the paper keeps: sand, >= ``min_wheels_on_sand`` wheels on it, >= ``min_length_m`` long.

    Returns the kept drives and the count removed by each filter.
    """
    for col in ("terrain_class", "length_m"):
        if col not in drives.columns:
            raise SchemaError("missing column needed to select drives in sand", source="drives", field=col)
    cls = drives["terrain_class"].to_numpy()
    wheels = drives["wheels_on_sand"].to_numpy() if "wheels_on_sand" in drives.columns else np.full(len(drives), 6)
    length = drives["length_m"].to_numpy(float)
    not_sand = cls != sand_class
    few_wheels = ~not_sand & (wheels < min_wheels_on_sand)
    short = ~not_sand & ~few_wheels & (length < min_length_m)
    keep = ~(not_sand | few_wheels | short)
    counts = {
        "not_sand": int(not_sand.sum()),
        f"fewer_than_{min_wheels_on_sand:d}_wheels_on_sand": int(few_wheels.sum()),
        f"shorter_than_{min_length_m:g}_m": int(short.sum()),
    }
    return drives[keep].copy(), counts


def drive_midpoints(drives) -> np.ndarray:
    """The point halfway along each drive (a Point drive is its own midpoint)."""
    geoms = np.asarray(drives.geometry.values, dtype=object)
    lines = shapely.get_type_id(geoms) != 0
    out = geoms.copy()
    out[lines] = shapely.line_interpolate_point(geoms[lines], 0.5, normalized=True)
    return out


def footprint_classes(footprints, classes: RasterLayer) -> np.ndarray:
    """Mode terrain class under each footprint (0 where no class cell is covered)."""
    stats = classes.zonal(footprints.geometry.values, stats=("mode",))
    return np.nan_to_num(stats["mode"].to_numpy(), nan=0).astype(int)


def rover_rectangles(midpoints, heading_deg) -> np.ndarray:
    """The rover's footprint (3 m x 2.8 m) centred on each point, long axis along the heading."""
    h = np.radians(np.asarray(heading_deg, float))[:, None]
    fwd = np.stack([np.sin(h), np.cos(h)], -1)
    right = np.stack([np.cos(h), -np.sin(h)], -1)
    corners = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1], [1, 1]], float)
    xy = np.c_[shapely.get_x(midpoints), shapely.get_y(midpoints)][:, None, :]
    ring = xy + corners[None, :, :1] * fwd * ROVER_LENGTH_M / 2 + corners[None, :, 1:] * right * ROVER_WIDTH_M / 2
    return shapely.polygons(ring)


def match_drives(scene: Scene, footprints, *, drives=None, themis: str | RasterLayer | None = None,
                 classes: str | RasterLayer | None = None, ti_column: str = "ti",
                 max_distance_m: float = 100.0, min_wheels_on_sand: int = 4, min_length_m: float = 0.5) -> MatchResult:
    """Match drives in sand to GTS footprint TI and orbital TI.

    Parameters
    ----------
    scene : Scene
        Holds the drives (plugin ``drives``), the orbital TI (``themis_ti``) and the terrain
        classes (``terrain_classes``) unless given explicitly.
    footprints : geopandas.GeoDataFrame
        GTS footprints with a fitted TI column ``ti_column`` (NaN = no fit) in the scene CRS.
        Their ``terrain_class`` is taken from the class raster when absent.
    drives : geopandas.GeoDataFrame, optional
        Drives (default: the scene's drives layer). Their class at the midpoint is taken from
        the class raster when ``terrain_class`` is absent.
    themis, classes : layer name or RasterLayer, optional
    ti_column : str
        Footprint TI column.
    max_distance_m : float
        Farthest a matched footprint may be, m (100 by default: one THEMIS pixel).
    min_wheels_on_sand, min_length_m
        The paper's filters.
    """
    # the plugin kinds fix the layer classes: drives are vectors, THEMIS TI and classes rasters
    drives = cast(VectorLayer, scene.first("drives")).data if drives is None else drives
    themis_layer = cast(RasterLayer, scene[themis] if isinstance(themis, str) else
                        (themis or scene.first("themis_ti")))
    classes_layer = cast(RasterLayer | None, scene[classes] if isinstance(classes, str) else
                         (classes or scene.first("terrain_classes", required=False)))
    if ti_column not in footprints.columns:
        raise SchemaError(f"footprints have no fitted TI column {ti_column!r}; run the TI fit first",
                          source="footprints", field=ti_column)
    drives = _with_terrain_class(drives, classes_layer, "drives", _midpoint_classes)
    fps = _with_terrain_class(footprints, classes_layer, "footprints", footprint_classes)
    fps = fps[np.isfinite(fps[ti_column].to_numpy(float))]
    kept, filtered = sand_drives(drives, min_wheels_on_sand=min_wheels_on_sand, min_length_m=min_length_m)
    kept = _with_nearest_footprint(scene, kept, fps, ti_column, max_distance_m)
    _add_themis_ti(kept, themis_layer)
    return MatchResult(drives=kept, table=_training_table(kept), excluded_sites=_excluded_sites(kept, max_distance_m),
                       filtered=filtered)


def _with_terrain_class(frame: pd.DataFrame, classes: RasterLayer | None, what: str,
                        classify: Callable[[Any, RasterLayer], np.ndarray]) -> Any:
    """A copy of ``frame`` with its ``terrain_class``: its own, or ``classify(frame, classes)``."""
    frame = frame.copy()
    if "terrain_class" not in frame.columns:
        if classes is None:
            raise InputError(f"{what} have no terrain_class and the scene has no terrain_classes layer", source=what)
        frame["terrain_class"] = classify(frame, classes)
    return frame


def _midpoint_classes(drives: Any, classes: RasterLayer) -> np.ndarray:
    """The terrain class under each drive's midpoint (0 where none)."""
    return np.nan_to_num(classes.sample(drive_midpoints(drives)), nan=0).astype(int)


def _with_nearest_footprint(scene: Scene, kept: Any, fps: Any, ti_column: str, max_distance_m: float) -> Any:
    """The drives (index reset) with the TI of the nearest footprint of their class within
    ``max_distance_m`` (``ti_gts``, NaN where none), its id, its distance and its TI's sd."""
    fp_layer = cast(type[VectorLayer], get_plugin("gts_footprints")).from_frame(fps, name="footprints")
    near = scene.nearest(kept, fp_layer, same="terrain_class", max_distance=max_distance_m,
                         target_columns=[ti_column, *(c for c in ("ti_low", "ti_high", "ti_level") if c in fps)])
    kept = kept.reset_index(drop=True)
    kept["ti_gts"] = near[f"nearest_{ti_column}"].to_numpy(float)
    kept["gts_footprint_id"] = near["nearest_footprint_id"].array  # nullable Int64: ids stay integers
    kept["gts_distance_m"] = near["nearest_distance_m"].to_numpy(float)
    _add_ti_sd(kept, near)
    return kept


def _add_themis_ti(kept: Any, themis: RasterLayer) -> None:
    """The orbital TI of each drive: the pixel under its midpoint (``ti_themis``) and the mean
    over the rover's rectangle along its heading (``ti_themis_rover``)."""
    mids = drive_midpoints(kept)
    kept["ti_themis"] = themis.sample(mids)
    heading = kept["heading_deg"].to_numpy(float) if "heading_deg" in kept.columns else np.zeros(len(kept))
    rectangles = rover_rectangles(mids, heading)
    kept["ti_themis_rover"] = themis.zonal(rectangles, stats=("mean",))["mean"].to_numpy()
    # a rover footprint smaller than a THEMIS pixel may hold no pixel centre: fall back to the pixel under it
    kept["ti_themis_rover"] = kept["ti_themis_rover"].fillna(kept["ti_themis"])


def _excluded_sites(kept: pd.DataFrame, max_distance_m: float) -> pd.DataFrame:
    """The sites where no drive found a footprint (the paper's Moonlight Valley), with their drives."""
    by_site = kept.groupby("site", sort=False)["ti_gts"].agg(lambda v: int(np.isfinite(v).sum()))
    sizes = kept.groupby("site", sort=False).size()
    return pd.DataFrame({"site": by_site.index[by_site == 0], "n_drives": sizes[by_site == 0].to_numpy(),
                         "reason": f"no {'same-class '}GTS footprint within {max_distance_m:g} m"})


def _training_table(kept: pd.DataFrame) -> pd.DataFrame:
    """The drives with both a ground and an orbital TI, as the slip model's training table."""
    matched = kept[np.isfinite(kept["ti_gts"].to_numpy()) & np.isfinite(kept["ti_themis"].to_numpy())]
    return pd.DataFrame({
        "site": matched["site"].astype(str).to_numpy(), "sol": matched["sol"].astype(int).to_numpy(),
        "slope_deg": matched["slope_deg"].to_numpy(float), "slip_pct": matched["slip_pct"].to_numpy(float),
        "ti_gts": matched["ti_gts"].to_numpy(float), "ti_themis": matched["ti_themis"].to_numpy(float),
        "drive_id": matched["drive_id"].to_numpy(), "gts_footprint_id": matched["gts_footprint_id"].to_numpy(),
        "gts_distance_m": matched["gts_distance_m"].to_numpy(float),
        "ti_themis_rover": matched["ti_themis_rover"].to_numpy(float),
        **({"ti_gts_sd": matched["ti_gts_sd"].to_numpy(float)} if "ti_gts_sd" in matched.columns else {}),
    })
