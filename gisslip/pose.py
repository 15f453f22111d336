"""Rover poses and the rover-to-map rotation.

Conventions (docs/architecture.md): the map frame is the CRS's easting, northing and elevation (ENU);
the rover frame is x forward, y right, z down (the MSL convention); yaw is the heading
clockwise from grid north, pitch is nose-up positive, roll is right-side-down positive,
applied in the aerospace order yaw, then pitch, then roll.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from pyproj import CRS

from gisslip.crs import DEFAULT_PROJECTED, ensure_mars
from gisslip.errors import InputError

__all__ = ["RoverPose", "body_to_map", "validate_angles", "YAW_LIMIT_DEG"]

#: Largest |yaw| accepted, degrees. Within it a yaw is taken modulo a full turn (720 is 0,
#: -90 is 270), as unwrapped heading logs write it; beyond it the value is a sentinel or a
#: unit mix-up (-1e6, radians x 1000), not a heading.
YAW_LIMIT_DEG = 720.0

# NED (north, east, down) to ENU (east, north, up).
_NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def body_to_map(yaw_deg: Any, pitch_deg: Any = 0.0, roll_deg: Any = 0.0) -> np.ndarray:
    """Rotation matrices from the rover frame (x fwd, y right, z down) to the map (E, N, U).

    Parameters
    ----------
    yaw_deg, pitch_deg, roll_deg : array_like
        Heading clockwise from grid north, nose-up pitch and right-down roll, degrees.
        Broadcast against each other.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``R @ v_rover`` is the vector in map ENU coordinates.

    Examples
    --------
    >>> body_to_map(90.0) @ [1.0, 0.0, 0.0]   # heading east: forward is +E
    array([1., 0., 0.])
    """
    yaw, pitch, roll = np.broadcast_arrays(*(np.radians(np.asarray(a, float)) for a in (yaw_deg, pitch_deg, roll_deg)))
    cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    # Rz(yaw) @ Ry(pitch) @ Rx(roll), the body-to-NED direction cosine matrix.
    ned = np.stack(
        [
            np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
            np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
            np.stack([-sp, cp * sr, cp * cr], -1),
        ],
        -2,
    )
    return np.round(_NED_TO_ENU @ ned, 15)


def validate_angles(values: Any, name: str, *, source: object = "pose", limit: float | None = None,
                    unit: str = "degrees") -> np.ndarray:
    """Return ``values`` as a float array, refusing NaN/inf and values beyond ``limit``.

    A yaw within :data:`YAW_LIMIT_DEG` is a heading modulo a full turn: 720 or -90 deg is
    the same heading as 0 or 270 (every rotation uses its sine and cosine).
    """
    arr = np.asarray(values, float)
    bad = ~np.isfinite(arr)
    if bad.any():
        where = np.flatnonzero(bad.ravel())[:5].tolist()
        raise InputError(
            f"expected finite {unit}, found {arr.ravel()[where[0]]} at index {where}", source=source, field=name
        )
    if limit is not None and (np.abs(arr) > limit).any():
        i = int(np.flatnonzero((np.abs(arr) > limit).ravel())[0])
        raise InputError(f"expected |{name}| <= {limit:g} deg, found {arr.ravel()[i]:g} at index {i}",
                         source=source, field=name)
    return arr


@dataclasses.dataclass(frozen=True)
class RoverPose:
    """A rover pose in a Mars projected CRS.

    Parameters
    ----------
    x, y : float
        Position of the rover frame origin in the CRS, metres.
    z : float
        Ground elevation under the rover origin, metres (areoid or sphere, as the DTM).
    yaw_deg : float
        Heading, degrees clockwise from grid north; any value within +/-720 (taken modulo 360).
    pitch_deg, roll_deg : float
        Nose-up pitch and right-side-down roll, degrees (|value| <= 90).
    crs : pyproj.CRS
        A Mars projected CRS; default ``IAU_2015:49910``.

    Examples
    --------
    >>> RoverPose(10.0, 20.0, -4500.0, yaw_deg=90.0).heading_vector()
    array([1., 0.])
    """

    x: float
    y: float
    z: float
    yaw_deg: float
    pitch_deg: float = 0.0
    roll_deg: float = 0.0
    crs: CRS = dataclasses.field(default=DEFAULT_PROJECTED, compare=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("x", "y", "z"):
            value = float(getattr(self, name))
            if not math.isfinite(value):
                raise InputError(f"expected a finite coordinate in metres, got {value}", source="RoverPose", field=name)
            object.__setattr__(self, name, value)
        for name, limit in (("yaw_deg", YAW_LIMIT_DEG), ("pitch_deg", 90.0), ("roll_deg", 90.0)):
            value = float(validate_angles(getattr(self, name), name, source="RoverPose", limit=limit))
            object.__setattr__(self, name, value)
        crs = ensure_mars(self.crs, source="RoverPose")
        if not crs.is_projected:
            raise InputError("expected a projected Mars CRS (metres), got a geographic one",
                             source="RoverPose", field="crs")
        object.__setattr__(self, "crs", crs)

    def __eq__(self, other: object) -> bool:
        from gisslip.crs import same_crs

        if not isinstance(other, RoverPose):
            return NotImplemented
        return dataclasses.astuple(self)[:6] == dataclasses.astuple(other)[:6] and same_crs(self.crs, other.crs)

    __hash__ = None  # type: ignore[assignment]  # equality includes the CRS definition

    def __repr__(self) -> str:
        return (f"RoverPose(x={self.x!r}, y={self.y!r}, z={self.z!r}, yaw_deg={self.yaw_deg!r}, "
                f"pitch_deg={self.pitch_deg!r}, roll_deg={self.roll_deg!r}, crs={self.crs.name!r})")

    @classmethod
    def from_lonlat(cls, lon_deg: float, lat_deg: float, z: float, yaw_deg: float, *, crs: Any = DEFAULT_PROJECTED,
                    pitch_deg: float = 0.0, roll_deg: float = 0.0) -> RoverPose:
        """A pose from planetocentric longitude/latitude, projected into ``crs``."""
        from gisslip.crs import from_lonlat

        x, y = from_lonlat(lon_deg, lat_deg, crs)
        return cls(float(x), float(y), z, yaw_deg, pitch_deg, roll_deg, crs=ensure_mars(crs))

    def rotation(self) -> np.ndarray:
        """The 3x3 rover-to-map rotation (see :func:`body_to_map`)."""
        return body_to_map(self.yaw_deg, self.pitch_deg, self.roll_deg)

    def heading_vector(self) -> np.ndarray:
        """Unit (east, north) vector of the heading."""
        yaw = math.radians(self.yaw_deg)
        return np.round(np.array([math.sin(yaw), math.cos(yaw)]), 15)
