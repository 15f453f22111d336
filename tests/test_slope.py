"""Rover-scale slope: the plane-fit window, signed slope along headings, worst heading."""

from __future__ import annotations

import numpy as np
import pytest

from gisslip import slope
from gisslip.errors import InputError


def test_window_covers_the_rover_length():
    assert slope.window_half_cells(1.0) == 1  # 3 x 3 cells of 1 m: the 3 m rover
    assert slope.window_half_cells(0.5) == 3  # 7 x 7 cells of 0.5 m: centres within +/- 1.5 m
    assert slope.window_half_cells(0.25) == 6
    assert slope.window_half_cells(2.0) == 1  # never less than one neighbour a side
    with pytest.raises(InputError):
        slope.window_half_cells(0.0)


@pytest.mark.parametrize("res", [1.0, 0.5])
def test_plane_fit_recovers_a_plane_exactly(res):
    rows, cols = np.mgrid[0:30, 0:30]
    x, y = cols * res, -rows * res  # rows run south
    gx, gy = slope.gradient(2.0 + 0.07 * x - 0.03 * y, res)
    h = slope.window_half_cells(res)
    np.testing.assert_allclose(gx[h:-h, h:-h], 0.07, atol=1e-12)
    np.testing.assert_allclose(gy[h:-h, h:-h], -0.03, atol=1e-12)
    assert np.isnan(gx[:h]).all() and np.isnan(gy[:, -h:]).all()  # no full window at the edge


def test_nodata_in_the_window_gives_no_slope():
    z = np.zeros((9, 9))
    z[4, 4] = np.nan
    gx, gy = slope.gradient(z, 1.0)
    assert np.isnan(gx[3:6, 3:6]).all() and np.isfinite(gx[1, 1]) and np.isfinite(gy[7, 7])


def test_slope_along_rotates_with_heading_and_is_uphill_positive():
    gx, gy = 0.0, 0.1  # rises to the north
    s = slope.slope_along(gx, gy, np.array([0.0, 90.0, 180.0, 270.0, 45.0]))
    np.testing.assert_allclose(s, np.degrees(np.arctan([0.1, 0.0, -0.1, 0.0, 0.1 / np.sqrt(2)])), atol=1e-12)
    tilt = slope.slope_along(gx, gy, [30.0, 150.0], mode="tilt")
    np.testing.assert_allclose(tilt, [np.degrees(np.arctan(0.1)), -np.degrees(np.arctan(0.1))])
    with pytest.raises(InputError):
        slope.slope_along(gx, gy, 0.0, mode="roll")


def test_worst_heading_is_straight_uphill():
    heading, worst = slope.worst_heading(np.array([0.1, -0.2]), np.array([0.1, 0.0]))
    np.testing.assert_allclose(heading, [45.0, 270.0])
    np.testing.assert_allclose(worst, np.degrees(np.arctan([np.hypot(0.1, 0.1), 0.2])))
    many = slope.slope_along(0.1, 0.1, np.arange(0, 360, 0.5))
    assert many.max() == pytest.approx(worst[0], abs=1e-9)
