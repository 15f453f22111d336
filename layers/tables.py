"""Table-like layer plugins: rover poses (waypoints), drives, GTS footprints, GTS series.

Schemas (canonical column names; CSV or GeoPackage). A CSV carries no CRS: the manifest's
``crs`` applies, else the plugin's implied CRS (MSL waypoint tables: ``IAU_2015:49910``).

Poses (``poses``), one row per rover pose, point geometry at (x, y):
    ``pose_id`` int (made when absent), ``sol`` int, ``site`` int, ``drive`` int,
    ``x``, ``y`` m (MSL ``easting``, ``northing``), ``z`` m (MSL ``elev_geoid``),
    ``yaw_deg`` (MSL ``yaw``, clockwise from north), ``pitch_deg`` (``pitch``),
    ``roll_deg`` (``roll``); MSL's ``RMC``, ``lon``, ``lat``, ``tilt``, ``dist_m``,
    ``dist_total_m``, ``drive_type`` are kept when present. MMGIS's waypoint GeoJSON (lon/lat
    Points) and PLACES ``localized_interp.csv`` (its ROVER rows; ``elevation`` as z) are
    read too: :mod:`gisslip.layers.localizations`.

Drives (``drives``), one row per VO-measured drive, LineString geometry start -> end
(a CSV gives ``x_start, y_start, x_end, y_end``):
    ``drive_id``, ``site`` str (site name), ``sol`` int, ``slope_deg`` float (rover tilt
    along the drive, uphill positive), ``slip_pct`` float in [-100, 100],
    ``length_m`` float >= 0, ``heading_deg``; optional ``wheels_on_sand`` int 0-6,
    ``terrain_class`` int.

GTS footprints (``gts_footprints``), Polygon geometry:
    ``footprint_id``, ``sol`` int; optional ``pose_id``, ``ltst_start_h``, ``ltst_end_h``,
    ``terrain_class`` and the fit: ``ti``, ``albedo``, ``ti_low``, ``ti_high``, ``rms_k``.

GTS series (``gts_series``), a CSV of samples, no geometry:
    ``footprint_id``, ``ltst_h`` (local true solar time, hours), ``brightness_temp_k``,
    and the quality columns of :mod:`gisslip.thermal.gts`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import shapely

from gisslip.crs import DEFAULT_PROJECTED, GEOGRAPHIC
from gisslip.errors import InputError, SchemaError
from gisslip.layer import Style
from gisslip.layer_vector import TableLayer, VectorLayer, data_suffix
from gisslip.pose import YAW_LIMIT_DEG
from gisslip.solar_time import parse_ltst
from gisslip.table_checks import check_finite, check_range

from .localizations import check_lonlat_agrees, is_places, rover_rows

__all__ = ["Poses", "Drives", "GTSFootprints", "GTSSeries", "MSL_POSE_COLUMNS"]

#: MSL waypoint (MMGIS) and PLACES column -> gisslip pose column (the first present of each target).
MSL_POSE_COLUMNS = {"easting": "x", "northing": "y", "elev_geoid": "z", "elevation": "z", "yaw": "yaw_deg",
                    "pitch": "pitch_deg", "roll": "roll_deg"}


def _rename_lower(frame, mapping, source=None):
    lower = {c: c.lower() for c in frame.columns if c != "geometry"}
    seen: dict[str, str] = {}
    for column, low in lower.items():
        if low in seen:  # 'Yaw' and 'yaw': which is the yaw?
            raise SchemaError(f"two columns {seen[low]!r} and {column!r} differ only in case; expected one",
                              source=source, field=low)
        seen[low] = column
    frame = frame.rename(columns=lower)
    rename: dict[str, str] = {}
    for k, v in mapping.items():
        if k in frame.columns and v not in frame.columns and v not in rename.values():
            rename[k] = v
    return frame.rename(columns=rename)


class Poses(VectorLayer):
    """Rover poses (MSL waypoint tables or point layers)."""

    description = "Rover poses (waypoints)"
    implied_crs = DEFAULT_PROJECTED
    geometry_types = ("Point",)
    id_column = "pose_id"
    min_rows = 1
    required_columns = {"x": "fi", "y": "fi", "z": "fi", "yaw_deg": "fi", "pitch_deg": "fi", "roll_deg": "fi"}
    default_style = Style(label="Rover poses", color="#00e5ff", line_width=1.0)

    @classmethod
    def sniff(cls, path: Path) -> bool:
        return any(k in path.name.lower() for k in ("pose", "waypoint", "localization", "localized_", "best_interp"))

    def _resolve_crs(self, declared):
        if declared is None and data_suffix(self.path) in (".geojson", ".json"):
            return GEOGRAPHIC  # MMGIS waypoints (and RFC 7946): lon/lat; normalise puts them on the map
        return super()._resolve_crs(declared)

    def geometry_from_table(self, frame):
        import geopandas as gpd

        frame = _rename_lower(frame, {}, self.path)
        if is_places(frame):  # PLACES: the ROVER rows are the poses
            frame = rover_rows(frame, self.path)
        frame = _rename_lower(frame, MSL_POSE_COLUMNS, self.path)
        for col in ("x", "y"):
            if col not in frame.columns:
                raise SchemaError("missing column; a pose CSV needs easting/northing (or x/y)", source=self.path,
                                  field=col)
        check_finite(frame, ["x", "y"], self.path)
        return gpd.GeoDataFrame(frame, geometry=shapely.points(frame["x"].to_numpy(float), frame["y"].to_numpy(float)))

    def normalise(self, frame):
        if frame.crs is not None and frame.crs.is_geographic:  # lon/lat points: into the poses' projected CRS
            frame = frame.to_crs(super()._resolve_crs(None))
        table = data_suffix(self.path) == ".csv"  # a CSV's x, y are its easting, northing; else the geometry's
        frame = _rename_lower(frame, MSL_POSE_COLUMNS if table else
                              {k: v for k, v in MSL_POSE_COLUMNS.items() if v not in ("x", "y")}, self.path)
        if not table or "x" not in frame.columns:
            frame["x"], frame["y"] = shapely.get_x(frame.geometry.values), shapely.get_y(frame.geometry.values)
        if "z" not in frame.columns and len(frame) and shapely.has_z(frame.geometry.values).all():
            frame["z"] = shapely.get_z(frame.geometry.values)
        for col in ("pitch_deg", "roll_deg"):
            if col not in frame.columns:
                frame[col] = 0.0
        if "pose_id" not in frame.columns:
            frame["pose_id"] = np.arange(len(frame))
        return frame

    def to_crs(self, crs):
        data = super().to_crs(crs).data.copy()
        data["x"], data["y"] = shapely.get_x(data.geometry.values), shapely.get_y(data.geometry.values)
        return self.with_frame(data)

    def _check_values(self, frame) -> None:
        check_finite(frame, ["x", "y", "z", "yaw_deg", "pitch_deg", "roll_deg"], self.path)
        check_lonlat_agrees(frame, frame.crs, self.path)
        check_range(frame, "yaw_deg", -YAW_LIMIT_DEG, YAW_LIMIT_DEG, self.path, "deg")
        check_range(frame, "pitch_deg", -90, 90, self.path, "deg")
        check_range(frame, "roll_deg", -90, 90, self.path, "deg")
        check_range(frame, "sol", 0, 100_000, self.path)
        _check_unique_rows(frame, self.path)


def _check_unique_rows(frame, source) -> None:
    """Refuse a pose listed twice (the same pose_id, or the same row of values)."""
    columns = [c for c in frame.columns if c not in ("geometry", "pose_id")]
    values = frame[columns].astype({c: str for c in columns if frame[c].dtype == object})  # a GeoJSON list or dict
    for label, dup in (("pose_id", frame["pose_id"].astype(str).duplicated(keep=False).to_numpy()),
                       ("row", values.duplicated(keep=False).to_numpy())):
        if dup.any():
            rows = np.flatnonzero(dup)[:2].tolist()
            raise InputError(f"duplicate {'pose_id' if label == 'pose_id' else 'rows'}: row {rows[1]} repeats row "
                             f"{rows[0]} ({int(dup.sum())} rows involved); expected each pose once", source=source,
                             field=label if label == "pose_id" else None)


class Drives(VectorLayer):
    """Drives with their measured slope and slip (one VO measurement each)."""

    description = "Drives (slope, slip)"
    implied_crs = DEFAULT_PROJECTED
    geometry_types = ("LineString", "Point")
    id_column = "drive_id"
    required_columns = {"drive_id": "", "site": "", "sol": "iu", "slope_deg": "f", "slip_pct": "fi", "length_m": "fi",
                        "heading_deg": "fi"}
    default_style = Style(label="Slip (%)", attribute="slip_pct", colormap="RdYlBu_r", vmin=0.0, vmax=100.0,
                          line_width=4.0)

    @classmethod
    def sniff(cls, path: Path) -> bool:
        return "drive" in path.name.lower()

    def geometry_from_table(self, frame):
        import geopandas as gpd

        cols = ["x_start", "y_start", "x_end", "y_end"]
        missing = [c for c in cols if c not in frame.columns]
        if missing:
            raise SchemaError(f"missing column; a drives CSV needs {cols}", source=self.path, field=missing[0])
        check_finite(frame, cols, self.path)
        xy = frame[cols].to_numpy(float).reshape(-1, 2, 2)
        return gpd.GeoDataFrame(frame, geometry=shapely.linestrings(xy))

    def _check_values(self, frame) -> None:
        check_finite(frame, ["slope_deg", "slip_pct", "length_m", "heading_deg"], self.path)
        check_range(frame, "slip_pct", -100, 100, self.path, "%")
        check_range(frame, "slope_deg", -90, 90, self.path, "deg")
        check_range(frame, "length_m", 0, 1e5, self.path, "m")
        check_range(frame, "wheels_on_sand", 0, 6, self.path)


class GTSFootprints(VectorLayer):
    """GTS footprints, with the fitted TI and albedo once :mod:`gisslip.thermal` has run."""

    description = "GTS footprints"
    implied_crs = DEFAULT_PROJECTED
    geometry_types = ("Polygon", "MultiPolygon")
    id_column = "footprint_id"
    required_columns = {"footprint_id": "", "sol": "iu"}
    units = "J m-2 K-1 s-1/2"
    valid_range = (5.0, 5000.0)
    default_style = Style(label="GTS thermal inertia (J m-2 K-1 s-1/2)", attribute="ti", colormap="viridis",
                          vmin=15.0, vmax=800.0, log=True, line_width=1.5, opacity=0.6)

    @classmethod
    def sniff(cls, path: Path) -> bool:
        return "footprint" in path.name.lower()

    def _check_values(self, frame) -> None:
        check_range(frame, "albedo", 0, 1, self.path)


class GTSSeries(TableLayer):
    """GTS brightness-temperature samples per footprint (see :mod:`gisslip.thermal.gts`)."""

    description = "GTS temperature series"
    units = "K"
    valid_range = (100.0, 350.0)
    required_columns = {"footprint_id": "", "ltst_h": "fi", "brightness_temp_k": "fi"}
    default_style = Style(label="GTS brightness temperature (K)", colormap="magma", vmin=150.0, vmax=300.0)

    @classmethod
    def sniff(cls, path: Path) -> bool:
        return path.name.lower().endswith((".csv", ".csv.gz")) and "series" in path.name.lower()

    def normalise(self, frame):
        if "ltst_h" not in frame.columns and "ltst" in frame.columns:  # the schema's text form, "HH:MM:SS"
            frame = frame.copy()
            frame["ltst_h"] = parse_ltst(frame["ltst"], self.path)
        return frame

    def _check_values(self, frame) -> None:
        check_range(frame, "ltst_h", 0, 24, self.path, "h")
