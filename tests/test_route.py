"""Paths: risk along a planned path, heading-aware least-risk paths, GTS look-ahead."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from rasterio.transform import from_origin

from gisslip import route
from gisslip.errors import InputError
from gisslip.raster_io import write_raster
from gisslip.slip import MixtureOfExperts
from gisslip.testing import SCENE_CRS, plane_dtm


@pytest.fixture(scope="module")
def model() -> MixtureOfExperts:
    rng = np.random.default_rng(1)
    slope = rng.uniform(-15, 18, 300)
    return MixtureOfExperts(n_experts=1, degree=2).fit(slope, 5 + 2.5 * slope + rng.normal(0, 2, 300))


@pytest.fixture(scope="module")
def plane(tmp_path_factory):
    d = tmp_path_factory.mktemp("route")
    plane_dtm(d / "dtm.tif", size=200, z0=0.0, dzdy=0.1)
    return d / "dtm.tif"


def test_route_risk_per_segment_matches_the_closed_form(model, plane):
    seg, summary = route.route_risk(model, plane, None, shapely.LineString([(0, -15), (0, 15)]), limit_pct=20.0)
    assert len(seg) == 10 and np.allclose(seg["length_m"], 3.0) and np.allclose(seg["heading_deg"], 0.0)
    slope = np.degrees(np.arctan(0.1))
    np.testing.assert_allclose(seg["slope_deg"], slope, atol=1e-6)
    hand = model.closed_form().evaluate(slope, None, 20.0)
    np.testing.assert_allclose(seg["slip_mean_pct"], hand.mean, rtol=1e-6)
    np.testing.assert_allclose(seg["time_factor"], 1 / (1 - hand.mean / 100), rtol=1e-6)
    p = seg["p_exceed"].to_numpy()
    assert summary["p_any_exceed"] == pytest.approx(1 - np.prod(1 - p))
    assert summary["p_any_exceed_correlated"] == pytest.approx(p.max())
    assert summary["max_slip_pct"] == pytest.approx(float(hand.mean), rel=1e-6)
    assert summary["effective_length_m"] == pytest.approx(30 / (1 - float(hand.mean) / 100), rel=1e-6)
    back, back_summary = route.route_risk(model, plane, None, [(0, 15), (0, -15)])
    np.testing.assert_allclose(back["slope_deg"], -slope, atol=1e-6)  # downhill: negative, less slip
    assert back_summary["max_slip_pct"] < summary["max_slip_pct"]
    assert route.time_factor([0.0, 50.0, 100.0]).tolist() == [1.0, 2.0, np.inf]


def test_least_risk_path_avoids_the_steep_band_and_knows_up_from_down(model, tmp_path):
    # a 10 m high ridge (26.6 deg flanks) across the middle, fading out to flat ground east of x = 30
    size = 200
    xs = -size / 2 + np.arange(size) + 0.5
    ys = size / 2 - np.arange(size) - 0.5
    X, Y = np.meshgrid(xs, ys)
    band = np.clip(10 - 0.5 * np.abs(Y), 0, None)
    Z = (band * np.clip((30 - X) / 30, 0, 1)).astype(np.float32)
    write_raster(tmp_path / "dtm.tif", Z, transform=from_origin(-100, 100, 1, 1), crs=SCENE_CRS, nodata=-9999.0)
    rng = np.random.default_rng(2)
    slope = rng.uniform(-15, 18, 300)
    slip = np.clip(5 + 4 * slope + rng.normal(0, 2, 300), -100, 100)
    steep = MixtureOfExperts(n_experts=1, degree=2).fit(slope, slip)
    best = route.least_risk_path(steep, tmp_path / "dtm.tif", None, (0, -40), (0, 40), connectivity=16,
                                 margin_m=45.0)
    straight, s_sum = route.route_risk(steep, tmp_path / "dtm.tif", None, [(0, -40), (0, 40)])
    assert best.summary["max_slip_pct"] < s_sum["max_slip_pct"] - 10
    assert shapely.get_coordinates(best.path)[:, 0].max() > 15  # round the east end, where the ridge is low
    assert best.summary["effective_length_m"] < s_sum["effective_length_m"]
    assert best.segments.crs is not None and best.path.coords[0] == (0.0, -40.0)

    plane_dtm(tmp_path / "slope.tif", size=120, z0=0.0, dzdy=0.15)
    up = route.least_risk_path(model, tmp_path / "slope.tif", None, (0, -30), (0, 30), connectivity=8, margin_m=5)
    down = route.least_risk_path(model, tmp_path / "slope.tif", None, (0, 30), (0, -30), connectivity=8, margin_m=5)
    assert up.summary["grid_cost_m"] > down.summary["grid_cost_m"]  # climbing slips more


def test_gts_lookahead_sees_the_return_leg_not_the_road_ahead(tmp_path):
    plane_dtm(tmp_path / "flat.tif", size=120, z0=0.0)
    write_raster(tmp_path / "cls.tif", np.ones((120, 120), np.uint8), transform=from_origin(-60, 60, 1, 1),
                 crs=SCENE_CRS, nodata=0, plugin="terrain_classes")
    straight = route.gts_lookahead([(0, -30), (0, 30)], tmp_path / "flat.tif", tmp_path / "cls.tif")
    assert straight.summary["n_poses"] == 31
    assert straight.summary["sand_seen_before_m"] == 0.0  # the GTS looks right and behind, never ahead
    assert (straight.footprints["sand_cells"] > 50).all()
    loop = route.gts_lookahead([(0, -30), (0, 30), (4, 30), (4, -30)], tmp_path / "flat.tif", tmp_path / "cls.tif")
    assert loop.summary["fraction_seen_before"] > 0.3  # the way back runs through the footprints of the way out
    assert loop.footprints["covers_path"].any()
    with pytest.raises(InputError, match="waypoints"):
        route.gts_lookahead([(0, 0)], tmp_path / "flat.tif")


def test_cli_route_plans_and_writes_a_geopackage(model, plane, tmp_path, capsys):
    import json

    import pyogrio

    from gisslip.cli import main

    model.save(tmp_path / "m.json")
    out = tmp_path / "route.gpkg"
    assert main(["route", "--model", str(tmp_path / "m.json"), "--dtm", str(plane), "--start", "0,-30", "--goal",
                 "0,30", "--connectivity", "8", "--lookahead", "-o", str(out)]) == 0
    assert {"route_segments", "route_path", "gts_lookahead"} <= {name for name, _ in pyogrio.list_layers(out)}
    summary = json.loads(capsys.readouterr().out.split("route: ", 1)[1])
    assert summary["n_segments"] > 0 and "gts_lookahead" in summary
