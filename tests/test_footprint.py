
import geopandas as gpd
import numpy as np
import pytest
import shapely

from gisslip import GTSMount, RoverPose, footprint_ellipse, gts_footprint, gts_footprints
from gisslip.errors import FootprintClippedWarning, InputError
from gisslip.testing import SCENE_CRS, plane_dtm


def _analytic_ellipse_by_sampling(pose, mount, n=4_000_000, seed=0):
    """Area and centroid of the footprint by Monte Carlo over the plane (independent of the conic maths)."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-100, 100, (n, 2)) + [pose.x, pose.y]
    R = pose.rotation()
    b, u, v = mount.axes_rover()
    S = np.array([pose.x, pose.y, pose.z]) + R @ mount.position_rover()
    p = np.c_[xy, np.full(n, pose.z)] - S
    pb, pu, pv = p @ (R @ b), p @ (R @ u), p @ (R @ v)
    th, tv = np.tan(np.radians(mount.hfov_deg / 2)), np.tan(np.radians(mount.vfov_deg / 2))
    inside = (pb > 0) & ((pu / pb / th) ** 2 + (pv / pb / tv) ** 2 <= 1)
    return inside.mean() * 200.0**2, xy[inside].mean(0)


def test_curiosity_mount_is_the_papers_pointing():
    m = GTSMount.curiosity()
    assert (m.azimuth_deg, m.depression_deg, m.hfov_deg, m.vfov_deg) == (120.0, 22.0, 60.0, 40.0)


@pytest.mark.parametrize("yaw", [0.0, 37.0, 90.0, 200.0, 333.0])
def test_footprint_centre_lies_along_the_120_deg_azimuth(yaw):
    e = footprint_ellipse(100.0, -50.0, -4500.0, yaw)
    az = np.degrees(np.arctan2(e.centre_x - e.sensor_x, e.centre_y - e.sensor_y)) % 360
    assert float(az) == pytest.approx((yaw + 120.0) % 360, abs=1e-9)
    assert float(e.orientation_deg) == pytest.approx((yaw + 120.0) % 180, abs=1e-9)


def test_footprint_ellipse_matches_monte_carlo_area_and_centroid():
    for seed, (yaw, pitch, roll) in enumerate([(0, 0, 0), (45, 1, -1), (250, 1.5, 2), (120, 3, 3)]):
        pose = RoverPose(10.0, 20.0, -4500.0, yaw, pitch, roll, crs=SCENE_CRS)
        e = footprint_ellipse(pose.x, pose.y, pose.z, yaw, pitch, roll)
        area, centroid = _analytic_ellipse_by_sampling(pose, GTSMount.curiosity(), seed=seed)
        assert float(e.area_m2) == pytest.approx(area, rel=0.015)  # 4 sigma of the sampling
        assert np.array([e.centre_x, e.centre_y]).ravel() == pytest.approx(centroid, abs=0.1)


def test_footprint_semi_axes_match_the_ray_geometry_on_level_ground():
    m = GTSMount.curiosity()
    e = footprint_ellipse(0.0, 0.0, 0.0, 0.0, mount=m)
    h = m.height_m
    near, far = h / np.tan(np.radians(42.0)), h / np.tan(np.radians(2.0))
    # the major axis spans the near and far edges of the vertical field of view
    assert float(e.semi_major_m) == pytest.approx((far - near) / 2, rel=1e-9)
    assert float(e.area_m2) == pytest.approx(np.pi * e.semi_major_m * e.semi_minor_m)


def test_many_poses_broadcast_and_keep_attributes():
    rng = np.random.default_rng(1)
    n = 500
    poses = gpd.GeoDataFrame({"x": rng.uniform(0, 1000, n), "y": rng.uniform(0, 1000, n), "z": -4500.0,
                              "yaw_deg": rng.uniform(0, 360, n), "pitch_deg": rng.normal(0, 1, n),
                              "roll_deg": rng.normal(0, 1, n), "sol": np.arange(n)},
                             geometry=shapely.points(np.zeros((n, 2))), crs=SCENE_CRS)
    fp = gts_footprints(poses)
    assert len(fp) == n and (fp["sol"].to_numpy() == np.arange(n)).all()
    single = [gts_footprint(RoverPose(*row, crs=SCENE_CRS)) for row in
              poses[["x", "y", "z", "yaw_deg", "pitch_deg", "roll_deg"]].to_numpy()[:5]]
    for a, b in zip(fp.geometry[:5], single, strict=True):
        assert shapely.equals_exact(a, b, tolerance=1e-9)
    exact = ~fp["clipped"].to_numpy()
    assert exact.sum() > 0.8 * n
    assert fp["area_m2"].to_numpy()[exact] == pytest.approx(
        (np.pi * fp.semi_major_m * fp.semi_minor_m)[exact], rel=2e-3
    )
    assert np.isnan(fp["semi_major_m"].to_numpy()[~exact]).all()


def test_footprint_rotates_with_yaw():
    a = gts_footprint(RoverPose(0, 0, 0, 0.0, crs=SCENE_CRS))
    b = gts_footprint(RoverPose(0, 0, 0, 90.0, crs=SCENE_CRS))
    rotated = shapely.affinity.rotate(a, -90.0, origin=(0, 0))
    assert shapely.hausdorff_distance(rotated, b) < 1e-6


def test_pitch_tilts_the_boresight():
    level = footprint_ellipse(0, 0, 0, 0.0)
    # GTS looks backwards-right, so a nose-down pitch raises it: the footprint grows and moves out
    nose_down = footprint_ellipse(0, 0, 0, 0.0, pitch_deg=-1.5)
    nose_up = footprint_ellipse(0, 0, 0, 0.0, pitch_deg=1.5)
    assert nose_down.area_m2 > level.area_m2 > nose_up.area_m2
    dist = lambda e: np.hypot(e.centre_x - e.sensor_x, e.centre_y - e.sensor_y)  # noqa: E731
    assert dist(nose_down) > dist(level) > dist(nose_up)


def test_cone_reaching_the_horizon_is_clipped_with_a_warning():
    pose = RoverPose(0, 0, 0, 0.0, pitch_deg=-12.0, crs=SCENE_CRS)
    with pytest.warns(FootprintClippedWarning, match="clipped"):
        poly = gts_footprint(pose, max_range_m=60.0)
    reach = (
        shapely.get_coordinates(poly)
        - gts_footprints(
            gpd.GeoDataFrame(
                {"x": [0.0], "y": [0.0], "z": [0.0], "yaw_deg": [0.0], "pitch_deg": [-12.0]},
                geometry=[shapely.Point(0, 0)],
                crs=SCENE_CRS,
            ),
            max_range_m=60.0,
        )[["sensor_x", "sensor_y"]].to_numpy()
    )
    assert np.hypot(*reach.T).max() == pytest.approx(60.0, rel=1e-9)
    assert poly.is_valid


def test_boresight_above_horizon_is_an_error():
    with pytest.raises(InputError, match="above the horizon"):
        gts_footprint(RoverPose(0, 0, 0, 0.0, pitch_deg=-45.0, crs=SCENE_CRS))


def test_non_finite_pose_values_are_refused():
    with pytest.raises(InputError, match="yaw_deg"):
        RoverPose(0, 0, 0, float("nan"))
    with pytest.raises(InputError, match="pitch_deg"):
        RoverPose(0, 0, 0, 0.0, pitch_deg=95.0)
    with pytest.raises(InputError, match="'x'"):
        RoverPose(float("inf"), 0, 0, 0.0)


def test_dtm_ray_cast_equals_the_plane_case_on_a_flat_dtm(tmp_path):
    dtm = plane_dtm(tmp_path / "flat.tif", z0=-4500.0, res=0.5, size=400)
    for yaw in (0.0, 70.0, 215.0):
        pose = RoverPose(3.0, -2.0, -4500.0, yaw, crs=SCENE_CRS)
        plane, cast = gts_footprint(pose), gts_footprint(pose, ground=dtm)
        assert cast.area == pytest.approx(plane.area, rel=5e-3)
        assert shapely.hausdorff_distance(plane, cast) < 0.15


def test_dtm_ray_hits_lie_on_the_cone_edge_and_the_slope(tmp_path):
    dtm = plane_dtm(tmp_path / "slope.tif", z0=-4500.0, dzdx=0.15, res=0.5, size=400)
    pose = RoverPose(0.0, 0.0, -4500.0, 0.0, crs=SCENE_CRS)  # GTS looks east-south-east: up the slope
    poly = gts_footprint(pose, ground=dtm)
    flat = gts_footprint(pose)
    assert poly.area < 0.5 * flat.area  # rising ground in view: a nearer, smaller footprint
    xy = shapely.get_coordinates(poly)[:-1]
    z = -4500.0 + 0.15 * xy[:, 0]
    m = GTSMount.curiosity()
    S = np.array([pose.x, pose.y, pose.z]) + pose.rotation() @ m.position_rover()
    b, u, v = (pose.rotation() @ a for a in m.axes_rover())
    p = np.c_[xy, z] - S
    pb = p @ b
    cone = (p @ u / pb / np.tan(np.radians(30))) ** 2 + (p @ v / pb / np.tan(np.radians(20))) ** 2
    assert cone == pytest.approx(np.ones_like(cone), abs=0.02)


def test_dtm_without_valid_cells_under_the_footprint_is_an_error(tmp_path):
    holes = np.zeros((400, 400), bool)
    holes[:, 200:] = True
    holes[200:, :] = True
    dtm = plane_dtm(tmp_path / "holes.tif", size=400, res=0.5, holes=holes)
    with pytest.raises(InputError, match="no valid DTM cell"):
        gts_footprint(RoverPose(5.0, -5.0, -4500.0, 60.0, crs=SCENE_CRS), ground=dtm)


def test_earth_crs_poses_are_refused():
    poses = gpd.GeoDataFrame({"x": [0.0], "y": [0.0], "z": [0.0], "yaw_deg": [0.0]}, geometry=[shapely.Point(0, 0)],
                             crs="EPSG:32611")
    with pytest.raises(InputError, match="not Mars"):
        gts_footprints(poses)
