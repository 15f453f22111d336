"""GTS footprints: where the Ground Temperature Sensor's viewing cone meets the ground.

The GTS looks through an elliptical cone (full fields of view ``hfov`` x ``vfov``) whose
boresight is set by an azimuth clockwise from the rover's forward axis and a depression
below the rover's horizontal. On a plane the footprint is an exact conic section: a point
``X`` of the plane is seen when ``(X - S)^T Q (X - S) <= 0`` with ``S`` the sensor and

    Q = U U^T / tan^2(hfov/2) + V V^T / tan^2(vfov/2) - B B^T

(``B`` the boresight, ``U`` and ``V`` the cone's horizontal and vertical axes). Restricted
to a horizontal plane this is a 2x2 quadratic form, so the ellipse's centre, semi-axes,
orientation and area are closed-form and broadcast over any number of poses. On a DTM,
rays along the cone's edge are marched to the surface.

Both functions return footprints in the pose's CRS; areas are planimetric (map) m^2.
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
import shapely

from gisslip.errors import CRSError, FootprintClippedWarning, InputError
from gisslip.pose import YAW_LIMIT_DEG, RoverPose, body_to_map, validate_angles

__all__ = [
    "GTSMount",
    "FootprintEllipse",
    "footprint_ellipse",
    "gts_footprint",
    "gts_footprints",
    "DEFAULT_MAX_RANGE_M",
    "DEFAULT_VERTICES",
]

#: Ground range at which a cone that reaches the horizon is cut, metres.
DEFAULT_MAX_RANGE_M = 100.0
#: Vertices of a footprint polygon.
DEFAULT_VERTICES = 64


@dataclasses.dataclass(frozen=True)
class GTSMount:
    """Pointing and placement of a ground temperature sensor on the rover.

    Parameters
    ----------
    azimuth_deg : float
        Boresight azimuth, degrees clockwise from the rover's forward axis (120 = "4 o'clock").
    depression_deg : float
        Boresight angle below the rover's horizontal plane, degrees (0 < value < 90).
    hfov_deg, vfov_deg : float
        Full horizontal and vertical fields of view of the elliptical cone, degrees.
    forward_m, right_m : float
        Sensor offset from the rover origin along the rover's x (forward) and y (right)
        axes, metres.
    height_m : float
        Sensor height above the ground under the rover origin, metres (rover z is down, so
        the sensor sits at z = -height_m in the rover frame).

    Notes
    -----
    :meth:`curiosity` uses the paper's pointing (120 deg, 22 deg down, 60 x 40 deg) and
    places REMS boom 2 on Curiosity's Remote Sensing Mast: 1.6 m above the ground, 0.8 m
    forward of and 0.6 m to the right of the rover origin (the mast stands at the front
    right of the deck). The height dominates the footprint's size; the offsets only shift it.
    """

    azimuth_deg: float = 120.0
    depression_deg: float = 22.0
    hfov_deg: float = 60.0
    vfov_deg: float = 40.0
    forward_m: float = 0.8
    right_m: float = 0.6
    height_m: float = 1.6

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = float(getattr(self, f.name))
            if not np.isfinite(value):
                raise InputError(f"expected a finite number, got {value}", source="GTSMount", field=f.name)
            object.__setattr__(self, f.name, value)
        for name in ("hfov_deg", "vfov_deg"):
            if not 0.0 < getattr(self, name) < 180.0:
                raise InputError("expected a full field of view in (0, 180) deg", source="GTSMount", field=name)
        if not -90.0 < self.depression_deg < 90.0:
            raise InputError("expected a depression in (-90, 90) deg", source="GTSMount", field="depression_deg")
        if self.height_m <= 0.0:
            raise InputError("expected a sensor height above ground > 0 m", source="GTSMount", field="height_m")

    @classmethod
    def curiosity(cls) -> GTSMount:
        """Curiosity's REMS GTS, as pointed in the paper (see class Notes)."""
        return cls()

    def axes_rover(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Boresight ``b``, cone horizontal axis ``u`` and vertical axis ``v`` in the rover frame."""
        a, d = np.radians(self.azimuth_deg), np.radians(self.depression_deg)
        b = np.array([np.cos(d) * np.cos(a), np.cos(d) * np.sin(a), np.sin(d)])  # z down: depression is +z
        u = np.array([-np.sin(a), np.cos(a), 0.0])
        v = np.array([np.sin(d) * np.cos(a), np.sin(d) * np.sin(a), -np.cos(d)])  # sensor "up"
        return b, u, v

    def position_rover(self) -> np.ndarray:
        """Sensor position in the rover frame (x forward, y right, z down), metres."""
        return np.array([self.forward_m, self.right_m, -self.height_m])


@dataclasses.dataclass(frozen=True)
class FootprintEllipse:
    """The exact footprint on a horizontal plane, as arrays broadcast over poses.

    Attributes
    ----------
    centre_x, centre_y : ndarray
        Ellipse centre in the pose CRS, metres.
    semi_major_m, semi_minor_m : ndarray
        Semi-axes, metres.
    orientation_deg : ndarray
        Azimuth of the major axis, degrees clockwise from grid north, in [0, 180).
    area_m2 : ndarray
        Planimetric area, m^2.
    sensor_x, sensor_y, sensor_z : ndarray
        Sensor position in the CRS, metres.
    bounded : ndarray of bool
        False where the cone reaches the horizon (the conic is not an ellipse); the
        ellipse fields are NaN there.
    """

    centre_x: np.ndarray
    centre_y: np.ndarray
    semi_major_m: np.ndarray
    semi_minor_m: np.ndarray
    orientation_deg: np.ndarray
    area_m2: np.ndarray
    sensor_x: np.ndarray
    sensor_y: np.ndarray
    sensor_z: np.ndarray
    bounded: np.ndarray


def _cone_in_map(x, y, z, yaw_deg, pitch_deg, roll_deg, mount: GTSMount):
    """Sensor position S (..., 3) and map-frame axes B, U, V (..., 3) of each pose."""
    rot = body_to_map(validate_angles(yaw_deg, "yaw_deg"), validate_angles(pitch_deg, "pitch_deg", limit=90.0),
                      validate_angles(roll_deg, "roll_deg", limit=90.0))
    b, u, v = mount.axes_rover()
    origin = np.stack(np.broadcast_arrays(*(np.asarray(c, float) for c in (x, y, z))), -1)
    if not np.isfinite(origin).all():
        raise InputError(
            "expected finite pose coordinates (x, y, z in metres), found NaN or inf", source="pose", field="x/y/z"
        )
    sensor = origin + rot @ mount.position_rover()
    return origin, sensor, rot @ b, rot @ u, rot @ v


def _cone_quadric(B, U, V, mount: GTSMount) -> np.ndarray:
    th2 = np.tan(np.radians(mount.hfov_deg) / 2) ** 2
    tv2 = np.tan(np.radians(mount.vfov_deg) / 2) ** 2
    outer = lambda a: a[..., :, None] * a[..., None, :]  # noqa: E731
    return outer(U) / th2 + outer(V) / tv2 - outer(B)


def footprint_ellipse(x: Any, y: Any, z: Any, yaw_deg: Any, pitch_deg: Any = 0.0, roll_deg: Any = 0.0,
                      mount: GTSMount | None = None) -> FootprintEllipse:
    """The exact conic-section footprint on the horizontal plane through each pose.

    Parameters
    ----------
    x, y, z : array_like
        Rover origin in a projected CRS, metres (z = ground elevation there).
    yaw_deg, pitch_deg, roll_deg : array_like
        Rover attitude, degrees (see :mod:`gisslip.pose`). All inputs broadcast.
    mount : GTSMount, optional
        Sensor pointing; :meth:`GTSMount.curiosity` by default.

    Returns
    -------
    FootprintEllipse

    Examples
    --------
    >>> e = footprint_ellipse(0.0, 0.0, 0.0, yaw_deg=0.0)
    >>> bool(e.bounded), round(float(e.area_m2), 1)
    (True, 393.0)
    """
    mount = mount or GTSMount.curiosity()
    origin, S, B, U, V = _cone_in_map(x, y, z, yaw_deg, pitch_deg, roll_deg, mount)
    Q = _cone_quadric(B, U, V, mount)
    dz = origin[..., 2] - S[..., 2]  # plane height relative to the sensor (< 0)
    p, q, r = Q[..., 0, 0], Q[..., 0, 1], Q[..., 1, 1]
    bx, by, c = Q[..., 0, 2], Q[..., 1, 2], Q[..., 2, 2]
    det = p * r - q * q
    with np.errstate(divide="ignore", invalid="ignore"):
        # centre w0 = -dz A^-1 b, and the form's value there, k = dz^2 (c - b^T A^-1 b)
        w0x = -dz * (r * bx - q * by) / det
        w0y = -dz * (-q * bx + p * by) / det
        k = dz**2 * (c - (bx * (r * bx - q * by) + by * (-q * bx + p * by)) / det)
        # The ellipse is (w - w0)^T (A / -k) (w - w0) = 1; it lies on the front nappe when the
        # boresight points down at the plane, i.e. the centre is in front of the sensor.
        in_front = (w0x * B[..., 0] + w0y * B[..., 1] + dz * B[..., 2]) > 0
        bounded = (p > 0) & (det > 0) & (-k > 0) & in_front
        mean, half = (p + r) / 2, np.sqrt(((p - r) / 2) ** 2 + q**2)
        lam_small, lam_big = (mean - half) / -k, (mean + half) / -k
        semi_major, semi_minor = 1 / np.sqrt(lam_small), 1 / np.sqrt(lam_big)
        # the largest eigenvalue's eigenvector is at 0.5 atan2(2q, p - r) from +E; the major
        # axis is perpendicular to it. Convert to azimuth clockwise from north.
        theta_big = 0.5 * np.arctan2(2 * q, p - r)
        azimuth = np.degrees(np.pi / 2 - (theta_big + np.pi / 2)) % 180.0
    nan = np.where(bounded, 1.0, np.nan)
    return FootprintEllipse(
        centre_x=(S[..., 0] + w0x) * nan, centre_y=(S[..., 1] + w0y) * nan,
        semi_major_m=semi_major * nan, semi_minor_m=semi_minor * nan, orientation_deg=azimuth * nan,
        area_m2=np.pi * semi_major * semi_minor * nan,
        sensor_x=S[..., 0], sensor_y=S[..., 1], sensor_z=S[..., 2], bounded=np.asarray(bounded),
    )


def _ellipse_rings(e: FootprintEllipse, n_vertices: int, rows: slice = slice(None)) -> np.ndarray:
    """Closed rings (N, n_vertices + 1, 2) of the ellipses (``rows`` of them)."""
    phi = np.linspace(0.0, 2 * np.pi, n_vertices + 1)
    phi[-1] = 0.0  # close the ring exactly
    az = np.radians(e.orientation_deg.ravel()[rows])[:, None]
    sin_az, cos_az = np.sin(az), np.cos(az)
    a_cos = e.semi_major_m.ravel()[rows][:, None] * np.cos(phi)
    b_sin = e.semi_minor_m.ravel()[rows][:, None] * np.sin(phi)
    rings = np.empty((az.shape[0], n_vertices + 1, 2))
    # major axis unit vector (sin az, cos az), minor axis (cos az, -sin az), in (E, N)
    rings[..., 0] = e.centre_x.ravel()[rows][:, None] + a_cos * sin_az + b_sin * cos_az
    rings[..., 1] = e.centre_y.ravel()[rows][:, None] + a_cos * cos_az - b_sin * sin_az
    return rings


def _in_chunks(func, n: int, chunk: int = 8192) -> list:
    """``func(slice)`` over row chunks, on threads: numpy and GEOS release the GIL, and
    chunk-sized temporaries stay in cache instead of faulting in fresh pages."""
    slices = [slice(i, min(i + chunk, n)) for i in range(0, n, chunk)]
    if len(slices) <= 1:
        return [func(sl) for sl in slices]
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        return list(pool.map(func, slices))


def _ellipse_polygons(e: FootprintEllipse, sensor_xy: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Ellipse polygons and each one's farthest horizontal reach from its sensor (m)."""
    def work(rows: slice):
        rings = _ellipse_rings(e, n_vertices, rows)
        reach = np.hypot(rings[..., 0] - sensor_xy[rows, None, 0], rings[..., 1] - sensor_xy[rows, None, 1]).max(-1)
        rings[~e.bounded.ravel()[rows]] = 0.0  # unbounded conics: replaced by the clipped cone later
        return shapely.polygons(rings), np.where(np.isfinite(reach), reach, np.inf)

    parts = _in_chunks(work, len(sensor_xy))
    if not parts:
        return np.empty(0, object), np.empty(0)
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def _edge_rays(B, U, V, mount: GTSMount, n_rays: int) -> np.ndarray:
    """Directions (N, n_rays, 3) along the edge of each cone."""
    phi = np.linspace(0.0, 2 * np.pi, n_rays, endpoint=False)[:, None]
    th, tv = np.tan(np.radians(mount.hfov_deg) / 2), np.tan(np.radians(mount.vfov_deg) / 2)
    d = B[:, None, :] + th * np.cos(phi) * U[:, None, :] + tv * np.sin(phi) * V[:, None, :]
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _clip_to_range(S, d, t, max_range_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Ground points of rays; rays that miss or land beyond range stop at ``max_range_m``."""
    horiz = np.linalg.norm(d[..., :2], axis=-1)
    reach = t * horiz
    hit = np.isfinite(t) & (t > 0) & (reach <= max_range_m)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(hit, t, max_range_m / horiz)
    pts = S[:, None, :2] + scale[..., None] * d[..., :2]
    return pts, hit


def _plane_clipped_rings(S, B, U, V, plane_z, mount: GTSMount, n_rays: int, max_range_m: float) -> np.ndarray:
    d = _edge_rays(B, U, V, mount, n_rays)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (plane_z[:, None] - S[:, None, 2]) / d[..., 2]
    pts, _ = _clip_to_range(S, d, t, max_range_m)
    return np.concatenate([pts, pts[:, :1]], axis=1)


def _pose_columns(poses) -> dict[str, np.ndarray]:
    cols = {}
    defaults = (("x", None), ("y", None), ("z", None), ("yaw_deg", None), ("pitch_deg", 0.0), ("roll_deg", 0.0))
    for name, default in defaults:
        if name in poses:
            cols[name] = np.asarray(poses[name], float)
        elif default is not None:
            cols[name] = np.full(len(poses), default)
        elif name in ("x", "y") and hasattr(poses, "geometry"):
            get = shapely.get_x if name == "x" else shapely.get_y
            cols[name] = np.asarray(get(poses.geometry.values))
        else:
            raise InputError(f"missing pose column {name!r}; expected x, y, z, yaw_deg (pitch_deg, roll_deg optional)",
                             source="poses", field=name)
    for name in ("x", "y", "z"):
        validate_angles(cols[name], name, source="poses", unit="metres")
    for name, limit in (("yaw_deg", YAW_LIMIT_DEG), ("pitch_deg", 90.0), ("roll_deg", 90.0)):
        validate_angles(cols[name], name, source="poses", limit=limit)
    return cols


def check_max_range(max_range_m: Any, source: str = "max_range_m") -> float:
    """``max_range_m`` as a float, refusing NaN, infinity and values <= 0."""
    try:
        value = float(max_range_m)
    except (TypeError, ValueError):
        raise InputError(f"expected a range in metres, got {max_range_m!r}", source=source) from None
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"expected a finite range > 0 m, got {max_range_m!r}", source=source)
    return value


def _poses_in_ground_crs(cols: dict[str, np.ndarray], crs: Any, ground: Any) -> tuple[Any, dict[str, np.ndarray]]:
    """Pose columns reprojected into the DTM's Mars CRS (positions and headings; z, pitch, roll kept)."""
    from gisslip.crs import ensure_mars, reproject_headings, same_crs
    from gisslip.dtmcast import open_ground

    with open_ground(ground) as ds:
        dtm_crs = ensure_mars(ds.crs, source=ds.name)
    if same_crs(dtm_crs, crs):
        return crs, cols
    if not dtm_crs.is_projected:
        raise CRSError(f"expected a projected Mars CRS (metres) for the DTM, got {dtm_crs.name!r}",
                       source=getattr(ground, "path", ground), field="crs")
    x, y, yaw = reproject_headings(cols["x"], cols["y"], cols["yaw_deg"], crs, dtm_crs)
    return dtm_crs, {**cols, "x": x, "y": y, "yaw_deg": yaw}


def gts_footprint(pose: RoverPose, mount: GTSMount | None = None, ground: Any = None, *,
                  max_range_m: float = DEFAULT_MAX_RANGE_M, n_vertices: int = DEFAULT_VERTICES) -> shapely.Polygon:
    """The GTS footprint of one pose, as a polygon in the pose's CRS.

    Parameters
    ----------
    pose : RoverPose
    mount : GTSMount, optional
        :meth:`GTSMount.curiosity` by default.
    ground : None, str, path or rasterio dataset, optional
        None: the horizontal plane through the pose (exact ellipse). A DTM: rays along the
        cone's edge are marched onto it (see :func:`gisslip.dtm_footprints`). A DTM in
        another Mars projected CRS than the poses is fine: positions and headings are
        reprojected into the DTM's CRS, and the footprints are in it.
    max_range_m : float
        Ground range at which a cone reaching the horizon is cut (with a
        :class:`~gisslip.errors.FootprintClippedWarning`), metres.
    n_vertices : int
        Polygon vertices.

    Raises
    ------
    gisslip.errors.InputError
        If the boresight points at or above the horizon.
    """
    import geopandas as gpd

    frame = gpd.GeoDataFrame({"x": [pose.x], "y": [pose.y], "z": [pose.z], "yaw_deg": [pose.yaw_deg],
                              "pitch_deg": [pose.pitch_deg], "roll_deg": [pose.roll_deg]},
                             geometry=[shapely.Point(pose.x, pose.y)], crs=pose.crs)
    return gts_footprints(frame, mount, ground, max_range_m=max_range_m, n_vertices=n_vertices).geometry.iloc[0]


def gts_footprints(poses, mount: GTSMount | None = None, ground: Any = None, *,
                   max_range_m: float = DEFAULT_MAX_RANGE_M, n_vertices: int = DEFAULT_VERTICES):
    """Footprints of many poses at once.

    Parameters
    ----------
    poses : geopandas.GeoDataFrame
        One row per pose with ``x, y`` (or point geometry), ``z``, ``yaw_deg`` and optional
        ``pitch_deg``, ``roll_deg``, in a Mars projected CRS. Other columns are kept.
    mount, ground, max_range_m, n_vertices
        As :func:`gts_footprint`.

    Returns
    -------
    geopandas.GeoDataFrame
        The pose attributes, footprint polygons as geometry, and ``centre_x``, ``centre_y``,
        ``semi_major_m``, ``semi_minor_m``, ``orientation_deg`` (plane only), ``area_m2``,
        ``sensor_x``, ``sensor_y``, ``sensor_z`` and ``clipped`` (the cone reached the
        horizon, or on a DTM a ray found no ground within range).
    """
    import geopandas as gpd

    from gisslip.crs import ensure_mars

    crs = ensure_mars(getattr(poses, "crs", None), source="poses")
    if not crs.is_projected:
        raise CRSError(f"expected a projected Mars CRS in metres for poses, got the geographic {crs.name!r}",
                       source="poses", field="crs")
    check_max_range(max_range_m)
    mount = mount or GTSMount.curiosity()
    cols = _pose_columns(poses)
    if ground is not None:  # rays are cast in the DTM's grid: bring the poses into its CRS
        crs, cols = _poses_in_ground_crs(cols, crs, ground)
    origin, S, B, U, V = _cone_in_map(cols["x"], cols["y"], cols["z"], cols["yaw_deg"], cols["pitch_deg"],
                                      cols["roll_deg"], mount)
    if (B[:, 2] >= 0).any():
        i = int(np.flatnonzero(B[:, 2] >= 0)[0])
        raise InputError(f"the GTS boresight points at or above the horizon at pose index {i} "
                         f"(attitude tilts it {np.degrees(np.arcsin(B[i, 2])):.1f} deg up); no ground to see",
                         source="poses", field="pitch_deg/roll_deg")
    out = poses.drop(columns="geometry").copy() if hasattr(poses, "geometry") else poses.copy()
    out = out.assign(**{k: cols[k] for k in ("x", "y", "yaw_deg") if k in out.columns})
    if ground is None:
        e = footprint_ellipse(cols["x"], cols["y"], cols["z"], cols["yaw_deg"], cols["pitch_deg"], cols["roll_deg"],
                              mount)
        geoms, reach = _ellipse_polygons(e, S[:, :2], n_vertices)
        # an ellipse that runs past max_range_m (a cone grazing the horizon) is cut there too
        clipped = ~e.bounded | ~(reach <= max_range_m)
        if clipped.any():
            geoms[clipped] = shapely.polygons(_plane_clipped_rings(
                S[clipped], B[clipped], U[clipped], V[clipped], origin[clipped, 2], mount, n_vertices, max_range_m))
        exact = np.where(clipped, np.nan, 1.0)
        extra = {"centre_x": e.centre_x * exact, "centre_y": e.centre_y * exact, "semi_major_m": e.semi_major_m * exact,
                 "semi_minor_m": e.semi_minor_m * exact, "orientation_deg": e.orientation_deg * exact}
    else:
        from gisslip.dtmcast import cast_rays

        # twice the rays: the cone edge maps non-uniformly onto the ground, sparse at the far end
        rays = _edge_rays(B, U, V, mount, 2 * n_vertices)
        pts, clipped = cast_rays(ground, S, rays, max_range_m=max_range_m, crs=crs)
        geoms = shapely.make_valid(shapely.polygons(np.concatenate([pts, pts[:, :1]], axis=1)))
        extra = {}
    if clipped.any():
        warnings.warn(f"{int(clipped.sum())} of {len(clipped)} GTS footprints reach the horizon or find no ground "
                      f"within {max_range_m:g} m and are clipped at that range", FootprintClippedWarning, stacklevel=2)
    out = out.assign(**extra, area_m2=shapely.area(geoms), sensor_x=S[:, 0], sensor_y=S[:, 1], sensor_z=S[:, 2],
                     clipped=np.asarray(clipped))
    return gpd.GeoDataFrame(out, geometry=geoms, crs=crs)
