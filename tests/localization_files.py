"""Localization files of the published shapes, written from a table of poses (the sample's).

- :func:`places_table`: the PLACES ``localized_interp.csv`` (its real header,
  ``tests/data/pds/msl_localization/``), ROVER rows plus a SITE row at each new site;
- :func:`mmgis_waypoints`: MMGIS's ``MSL_waypoints.json``, Points ``[lon, lat, elev_geoid]``
  whose properties are the waypoint columns, no ``crs`` member.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
from conftest import REPO
from scipy.spatial.transform import Rotation

HEADER = REPO / "tests" / "data" / "pds" / "msl_localization" / "localized_interp_header.csv"
R_MARS = 3_396_190.0  # the sphere of IAU_2015:49900/49910, m
C_MARS = 3_376_200.0  # the IAU ellipsoid's polar radius, m
#: Bradbury Landing, SITE 1's origin (sample_data/source/SOURCE.md), lon, lat in degrees, and its elevation.
LANDING = (137.441633, -4.589467, -4501.0)


def places_table(poses: pd.DataFrame) -> pd.DataFrame:
    """PLACES rows for MMGIS-style waypoint rows (``easting, northing, elev_geoid, roll, pitch, yaw, site, drive,
    sol``), every column of the real header filled as the product fills it."""
    columns = HEADER.read_text().strip().split(",")
    lon = np.degrees(poses["easting"].to_numpy() / R_MARS)
    lat = np.degrees(poses["northing"].to_numpy() / R_MARS)
    e0, n0 = np.radians(LANDING[0]) * R_MARS, np.radians(LANDING[1]) * R_MARS
    quat = Rotation.from_euler("ZYX", poses[["yaw", "pitch", "roll"]].to_numpy(), degrees=True).as_quat()  # x y z w
    rover = pd.DataFrame({
        "frame": "ROVER", "site": poses["site"], "drive": poses["drive"], "pose": 0,
        "landing_x": np.round(poses["northing"] - n0, 3), "landing_y": np.round(poses["easting"] - e0, 3),
        "landing_z": np.round(-(poses["elev_geoid"] - LANDING[2]), 3),
        "northing": poses["northing"], "easting": poses["easting"],
        "planetocentric_latitude": np.round(lat, 8),
        "planetodetic_latitude": np.round(np.degrees(np.arctan(np.tan(np.radians(lat)) * (R_MARS / C_MARS) ** 2)), 8),
        "longitude": np.round(lon, 8), "elevation": poses["elev_geoid"],
        "map_pixel_line": np.round((-lat + 4.5) * 1e4, 2), "map_pixel_sample": np.round((lon - 137.3) * 1e4, 2),
        "dem_pixel_line": np.round((-lat + 4.5) * 5e3, 2), "dem_pixel_sample": np.round((lon - 137.3) * 5e3, 2),
        "roll": poses["roll"], "pitch": poses["pitch"], "yaw": poses["yaw"],
        "quat_s": np.round(quat[:, 3], 7), "quat_v1": np.round(quat[:, 0], 7), "quat_v2": np.round(quat[:, 1], 7),
        "quat_v3": np.round(quat[:, 2], 7), "sclk": 397_502_188.872 + poses["sol"] * 88_775.244, "sol": poses["sol"],
    })[columns]
    # a SITE row where each site starts: its origin, attitude zero, the identity quaternion, sclk 0 and sol -1
    # (the pattern of the rows quoted beside the header in public code)
    first = ~poses["site"].duplicated().to_numpy()
    site = rover.loc[first].assign(frame="SITE", drive=-1, pose=-1, roll=0.0, pitch=0.0, yaw=0.0, quat_s=1.0,
                                   quat_v1=0.0, quat_v2=0.0, quat_v3=0.0, sclk=0, sol=-1)
    table = pd.concat([site, rover]).sort_index(kind="stable").reset_index(drop=True)
    return table


def write_places(poses: pd.DataFrame, path: Path) -> Path:
    places_table(poses).to_csv(path, index=False, float_format="%.8f")
    return path


def mmgis_waypoints(poses: pd.DataFrame) -> dict:
    """The FeatureCollection MMGIS publishes for waypoint rows."""
    features = [{"type": "Feature", "properties": row,
                 "geometry": {"type": "Point", "coordinates": [row["lon"], row["lat"], row["elev_geoid"]]}}
                for row in json.loads(poses.to_json(orient="records"))]
    return {"type": "FeatureCollection", "name": "MSL_waypoints", "features": features}


def write_mmgis(poses: pd.DataFrame, path: Path) -> Path:
    path.write_text(json.dumps(mmgis_waypoints(poses)))
    return path
