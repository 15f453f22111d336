"""Rover localizations as published: the PLACES table and MMGIS waypoints, read as poses.

The :class:`~gisslip.layers.tables.Poses` plugin reads three published shapes of the same
thing, Curiosity's localized poses:

- **MMGIS waypoints as a CSV** (``RMC, site, drive, sol, easting, northing, elev_geoid,
  lon, lat, roll, pitch, yaw, tilt, ...``), the shape gisslip's sample uses;
- **MMGIS waypoints as published** (``MSL_waypoints.json``): a GeoJSON FeatureCollection of
  Points ``[lon, lat, elev_geoid]`` whose properties are the CSV's columns. It has no
  ``crs`` member: the coordinates are planetocentric lon/lat on Mars (``IAU_2015:49900``),
  put into the poses' projected CRS (``IAU_2015:49910`` unless the scene's ``crs`` says
  otherwise) on reading; ``easting``/``northing`` are kept as properties;
- **PLACES** ``localized_interp.csv`` (PDS ``MSL-M-ROVER-6-RDR-PLACES-V1.0``, the MSL
  localization team's refined poses, interpolated within drives), header
  ``frame, site, drive, pose, landing_x, landing_y, landing_z, northing, easting,
  planetocentric_latitude, planetodetic_latitude, longitude, elevation, map_pixel_line,
  map_pixel_sample, dem_pixel_line, dem_pixel_sample, roll, pitch, yaw, quat_s, quat_v1,
  quat_v2, quat_v3, sclk, sol``.

What each PLACES column holds (the product's PDS3 label, the PLACES SIS, and the Mars 2020
PLACES SIS's formulas; see ``docs/localizations.md``):

=====================  ===========================================================  ==========
column                 meaning                                                      gisslip
=====================  ===========================================================  ==========
frame                  ``ROVER`` (a pose of the rover) or ``SITE`` (a site frame's   rows kept
                       origin, ``drive = pose = -1``, no attitude)                   ``ROVER``
site, drive, pose      the rover motion counter (RMC) of the pose                    kept
landing_x/y/z          metres from the landing site (SITE 1), +X north, +Y east,     not used
                       +Z down (the SITE frame's north-east-nadir axes)
northing, easting      metres in the map: equirectangular on the 3,396,190 m         x, y
                       sphere, standard parallel 0, central meridian 0 (for MSL),
                       ``northing = R lat``, ``easting = R lon``: ``IAU_2015:49910``
planetocentric_lat.    degrees, on that sphere (``northing / R``)                    checked
planetodetic_latitude  degrees, on the IAU ellipsoid 3,396.19 x 3,376.2 km           not used
longitude              degrees east (``easting / R``)                                checked
elevation              metres above the areoid (the MMGIS ``elev_geoid``)            z
map_/dem_pixel_*       line and sample in the PLACES base map and DEM                not used
roll, pitch, yaw       degrees, the rover frame (x forward, y right, z down) from    roll_deg,
                       the local level frame (north, east, down): yaw about down,    pitch_deg,
                       clockwise from north; then pitch, then roll (Z-Y-X)           yaw_deg
quat_s, quat_v1..3     the same attitude as a quaternion (scalar first)              not used
sclk, sol              spacecraft clock (s) and sol of the pose                      kept
=====================  ===========================================================  ==========

So a PLACES table and the MMGIS waypoints of the same poses give the same x, y, z and
headings (the waypoints are PLACES's poses at the end of each drive).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gisslip.crs import from_lonlat
from gisslip.errors import InputError
from gisslip.table_checks import numeric_column

__all__ = ["PLACES_COLUMNS", "POSE_SOURCE_COLUMNS", "is_places", "rover_rows", "check_lonlat_agrees",
           "LONLAT_TOLERANCE_M"]

#: The columns of PLACES ``localized_interp.csv`` (tests/data/pds/msl_localization/).
PLACES_COLUMNS = ("frame", "site", "drive", "pose", "landing_x", "landing_y", "landing_z", "northing", "easting",
                  "planetocentric_latitude", "planetodetic_latitude", "longitude", "elevation", "map_pixel_line",
                  "map_pixel_sample", "dem_pixel_line", "dem_pixel_sample", "roll", "pitch", "yaw", "quat_s",
                  "quat_v1", "quat_v2", "quat_v3", "sclk", "sol")

#: Farthest a table's easting/northing may lie from its own lon/lat put into the poses' CRS, metres.
#: PLACES and MMGIS give lon/lat to 1e-7 deg (6 mm); 50 m lets a table of 4 decimals (6 m) pass,
#: while a wrong frame is off by kilometres (Mars 2020's standard parallel: 5 % of the easting).
LONLAT_TOLERANCE_M = 50.0

#: lon/lat column pairs a pose table may carry beside its easting/northing (MMGIS, PLACES).
_LONLAT = (("lon", "lat"), ("longitude", "planetocentric_latitude"))


def is_places(frame) -> bool:
    """Whether a table (columns lower-cased) is a PLACES localization table.

    >>> import pandas as pd
    >>> is_places(pd.DataFrame(columns=["frame", "site", "landing_x", "northing"]))
    True
    >>> is_places(pd.DataFrame(columns=["RMC", "easting", "northing"]))
    False
    """
    return {"frame", "landing_x", "northing"} <= set(frame.columns)


#: The PLACES columns a pose is made of: numbers in every row, finite in the ROVER rows.
POSE_SOURCE_COLUMNS = ("northing", "easting", "elevation", "roll", "pitch", "yaw")


def rover_rows(frame, source: Any):
    """A PLACES table's ``ROVER`` rows (the poses); its ``SITE`` rows are site-frame origins.

    The columns a pose is made of are checked here, before the SITE rows go, so that an error
    names the file's own column and row (rows count from 0 after the header, as everywhere).

    Raises
    ------
    gisslip.errors.InputError
        No ROVER row, a frame other than ROVER and SITE, a pose column that is not numbers
        (:class:`~gisslip.errors.SchemaError`) or not finite in a ROVER row.
    """
    kind = frame["frame"].astype(str).str.strip().str.upper()
    unknown = ~kind.isin(("ROVER", "SITE")).to_numpy()
    if unknown.any():
        row = int(np.flatnonzero(unknown)[0])
        raise InputError(f"expected ROVER or SITE, found {str(frame['frame'].iloc[row])[:20]!r} in row {row}",
                         source=source, field="frame")
    rover = (kind == "ROVER").to_numpy()
    if not rover.any():
        raise InputError(f"no ROVER rows (a pose each) among {len(frame)} rows; the SITE rows are site origins",
                         source=source, field="frame")
    for column in (c for c in POSE_SOURCE_COLUMNS if c in frame.columns):
        bad = rover & ~np.isfinite(numeric_column(frame, column, source))
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            found = str(frame[column].iloc[row])[:20]
            raise InputError(f"expected a finite number in each ROVER row, found {found!r} in row {row} "
                             f"({int(bad.sum())} bad rows)", source=source, field=column)
    return frame.loc[rover].reset_index(drop=True)


def check_lonlat_agrees(frame, crs: Any, source: Any) -> None:
    """Refuse a table whose x, y (its easting, northing) are not where its own lon/lat put them in ``crs``.

    Catches a table read in the wrong CRS: Earth coordinates (UTM metres beside Earth degrees),
    another map's easting (Mars 2020's standard parallel), degrees swapped.
    """
    pair = next((p for p in _LONLAT if set(p) <= set(frame.columns)), None)
    if pair is None or not len(frame):
        return
    lon, lat = (numeric_column(frame, c, source) for c in pair)
    x, y = from_lonlat(lon, lat, crs)
    off = np.hypot(x - frame["x"].to_numpy(float), y - frame["y"].to_numpy(float))
    bad = ~(off <= LONLAT_TOLERANCE_M)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise InputError(f"expected easting/northing in {crs.name} at the table's own {pair[0]}/{pair[1]} (within "
                         f"{LONLAT_TOLERANCE_M:g} m), found them {off[row]:.6g} m apart in row {row} ({int(bad.sum())} "
                         f"rows): is the table of Mars, and its CRS right?", source=source, field="easting")
