"""The risk map with every source of uncertainty (issue 24 item 2): the compiled kernel against the
numpy reference (gisslip.slip.predictive), the quantile table's bound, the slope's sd from the DTM's
precision, footprint intervals, and the rendered bands."""

from __future__ import annotations

import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin
from scipy.special import ndtr

from gisslip import riskmap
from gisslip.errors import InputError
from gisslip.raster_io import write_raster
from gisslip.riskmap import quantile_table as qt
from gisslip.riskmap.bands import QUANTILE_STEPS_PER_PCT, UNCERTAIN_MANTISSA_BITS
from gisslip.riskmap.job import gradient_variance
from gisslip.riskmap.models import model_table
from gisslip.slip import MixtureOfExperts
from gisslip.slip.closed_form import ClosedForm
from gisslip.slip.predictive import Predictive, predictive
from gisslip.slope import plane_gradient, slope_along
from gisslip.testing import SCENE_CRS, plane_dtm, two_expert_model

LIMIT = 30.0


@pytest.fixture(scope="module")
def two() -> MixtureOfExperts:
    """A two-expert fit with its Laplace covariance (the default)."""
    return two_expert_model()


@pytest.fixture(scope="module")
def table() -> qt.QuantileTable:
    return qt.load()


def _three_experts() -> ClosedForm:
    coef = [[5.0, 10.0, 1.0], [1.0, 4.0, 0.0], [20.0, 30.0, 2.0]]
    cov = np.stack([np.diag([4.0, 1.0, 0.5])] * 3)
    gcov = np.array([np.zeros((2, 2)), [[0.2, 0.01], [0.01, 0.1]], [[0.3, 0.0], [0.0, 0.2]]])
    return ClosedForm(18.0, coef, [2.0, 3.0, 6.0], [[0.0, 0.0], [1.5, 0.2], [-1.0, 0.5]], 80.0, 30.0, (-10.0, 18.0),
                      (20.0, 150.0), (-18.0, 18.0), coef_cov=cov, gate_cov=gcov)


def _cells(n: int, seed: int = 3) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    return (rng.uniform(-12, 22, n), rng.uniform(0, 3, n), rng.uniform(10, 170, n), rng.uniform(0, 40, n))


def _cdf(p: Predictive, y: np.ndarray) -> np.ndarray:
    return np.sum(p.weights * ndtr((y - p.means) / np.sqrt(p.variances)), axis=0)


def _assert_quantiles(got: np.ndarray, p: Predictive, level: float) -> None:
    """Within the table's bound: the value within TOLERANCE of the widest expert's sd (plus the
    rounding to 1/QUANTILE_STEPS_PER_PCT %), or (where the quantile is ill-conditioned) the
    quantile of a level within LEVEL_TOLERANCE."""
    want = p.quantile(level)
    sd_b = np.sqrt(p.variances.max(axis=0))
    half = 0.5 / QUANTILE_STEPS_PER_PCT + 1e-4
    close = np.abs(got - want) <= qt.TOLERANCE * sd_b + half
    lo, hi = p.slip_bounds_pct
    level_ok = ((_cdf(p, got - half) <= level + qt.LEVEL_TOLERANCE)
                & (_cdf(p, got + half) >= level - qt.LEVEL_TOLERANCE)) | (got <= lo) | (got >= hi)
    assert np.all(close | level_ok), np.flatnonzero(~(close | level_ok))[:5]


@pytest.mark.parametrize("which", ["two", "one", "three"])
def test_kernel_equals_the_predictive_reference_on_random_cells(two, table, which):
    model = {"two": two.closed_form(), "three": _three_experts()}.get(which)
    if model is None:
        rng = np.random.default_rng(1)
        slope = rng.uniform(-6, 16, 200)
        fit = MixtureOfExperts(n_experts=1, degree=2).fit(slope, 1 + 0.5 * slope + rng.normal(0, 1, 200))
        model = fit.closed_form()
    x, sx, t, st = _cells(20_000)
    out = riskmap.uncertainty_kernel(x[None], t[None], model_table(model), table, limit_pct=LIMIT, slope_sd=sx[None],
                                     ti_sd=st[None])[:, 0]
    p = predictive(model, x, sx, t if model.n_experts > 1 else None, st)
    np.testing.assert_allclose(out[0], p.mean, rtol=2e-6, atol=2e-5)
    np.testing.assert_allclose(out[1], p.std, rtol=2e-6, atol=2e-5)
    np.testing.assert_allclose(out[2], p.p_exceed(LIMIT), rtol=2e-6, atol=1e-7)
    np.testing.assert_array_equal(out[7], p.spread_source)
    np.testing.assert_array_equal(out[3], np.argmax(p.weights, axis=0))
    for band, level in ((5, 0.05), (6, 0.95)):
        _assert_quantiles(out[band].astype(float), p, level)
        steps = out[band] * QUANTILE_STEPS_PER_PCT
        np.testing.assert_array_equal(steps[np.isfinite(steps)], np.round(steps[np.isfinite(steps)]))  # 1/16 % steps
    if which == "two":  # the spread's source is a real choice: TI, slope and parameters each dominate somewhere
        assert len(np.unique(out[7])) >= 3


def test_ti_sd_from_the_relative_error_where_a_cell_has_none(two, table):
    x, sx, t, _ = _cells(2000, seed=5)
    st = np.full(x.shape, np.nan)
    st[::2] = 7.0
    out = riskmap.uncertainty_kernel(x[None], t[None], model_table(two), table, limit_pct=LIMIT, slope_sd=sx[None],
                                     ti_sd=st[None], ti_rel_error=0.2)[:, 0]
    p = predictive(two, x, sx, t, np.where(np.isnan(st), 0.2 * t, st))
    np.testing.assert_allclose(out[1], p.std, rtol=2e-6, atol=2e-5)


def test_without_uncertainty_the_kernel_gives_todays_bands(two, table):
    x, _, t, _ = _cells(5000, seed=7)
    tab = model_table(two)
    today = riskmap.risk_kernel(x[None], t[None], tab, limit_pct=LIMIT)
    out = riskmap.uncertainty_kernel(x[None], t[None], tab, table, limit_pct=LIMIT, parameters=False)
    np.testing.assert_array_equal(out[:5], today[:5])
    spread = out[7]
    assert np.all(spread[np.isfinite(out[0])] == 0)  # only the intrinsic spread is left


@pytest.mark.parametrize("strict", [False, True])
def test_two_expert_row_path_gives_the_per_cell_paths_bits(two, table, strict):
    """A row without classes takes the chunked two-expert path; so do the sand cells of a row
    with classes (gathered); the cells of another class whose model is the same two-expert fit
    (model 1, not the sand model) take the per-cell path: the same bits, on cells that reach
    the table, its rough cells, the solver off the grid, a settled gate, no slope and no TI."""
    from gisslip.layers.rasters import SAND

    other = SAND + 1
    rng = np.random.default_rng(21)
    n = 20_000
    x, sx = rng.uniform(-25, 30, n), rng.uniform(0, 4, n)
    t, st = rng.uniform(0, 800, n), rng.uniform(0, 200, n)
    x[::97], t[::89], st[::5] = np.nan, np.nan, np.nan
    kw = dict(limit_pct=LIMIT, slope_sd=sx[None], ti_sd=st[None], ti_rel_error=0.2, strict=strict)
    rows = riskmap.uncertainty_kernel(x[None], t[None], model_table(two), table, **kw)
    per_cell = model_table(two, {other: two}, classes=True)
    cells = riskmap.uncertainty_kernel(x[None], t[None], per_cell, table, classes=np.full((1, n), other), **kw)
    np.testing.assert_array_equal(rows.view(np.uint32), cells.view(np.uint32))
    mixed = np.where(rng.random(n) < 0.7, SAND, other)[None]  # runs of sand between cells of the other class
    gathered = riskmap.uncertainty_kernel(x[None], t[None], per_cell, table, classes=mixed, **kw)
    np.testing.assert_array_equal(rows.view(np.uint32), gathered.view(np.uint32))
    predicted = np.isfinite(rows[5]).sum()
    assert predicted < n // 10 if strict else predicted > n // 2  # strict: most random cells are out of range


def test_stored_table_is_the_reference_solver_at_its_nodes(table):
    rng = np.random.default_rng(11)
    i, j, k = (rng.integers(0, n, 3000) for n in (qt.P_NODES, qt.T_NODES, qt.R_NODES))
    pg, tg, rg = qt.axes()
    np.testing.assert_allclose(table.values[i, j, k], qt.solved(pg[i], tg[j], rg[k]), atol=1e-5)


def test_table_is_within_its_bound_off_rough_cells(table):
    rng = np.random.default_rng(12)
    n = 200_000
    p, t, r = rng.uniform(0, 1, n), rng.uniform(-qt.T_MAX, qt.T_MAX, n), rng.uniform(qt.R_MIN, 1, n)
    approx = qt.interpolate(table.values, p, t, r)
    axes = ((p, 0, 1, qt.P_NODES), (t, -qt.T_MAX, qt.T_MAX, qt.T_NODES), (r, qt.R_MIN, 1, qt.R_NODES))
    cell = [np.clip(((v - lo) / (hi - lo) * (m - 1)).astype(int), 0, m - 2) for v, lo, hi, m in axes]
    smooth = table.rough[cell[0], cell[1], cell[2]] == 0
    value_err = np.abs(approx - qt.solved(p, t, r))
    level_err = np.abs(qt.level_of(p, t, r, approx) - qt.LEVEL)
    ok = (value_err <= qt.TOLERANCE) | (level_err <= qt.LEVEL_TOLERANCE)
    assert smooth.mean() > 0.9
    assert np.all(ok[smooth]), (value_err[smooth & ~ok].max(), np.flatnonzero(smooth & ~ok)[:3])


def test_slope_sd_from_the_dtm_precision_matches_noisy_plane_fits():
    """The formula against the spread of plane fits on a plane with independent elevation noise."""
    sigma_z, res, half = 0.3, 1.0, 1
    rng = np.random.default_rng(4)
    z = 0.05 * np.arange(400)[None, :] + 0.10 * np.arange(400)[:, None] + rng.normal(0, sigma_z, (400, 400))
    gx, gy = plane_gradient(z, res, res, half)
    vgx, vgy = gradient_variance(sigma_z, half, (res, res))
    ok = np.isfinite(gx)
    assert np.var(gx[ok]) == pytest.approx(vgx, rel=0.05)
    assert np.var(gy[ok]) == pytest.approx(vgy, rel=0.05)
    along = slope_along(gx, gy, np.full(gx.shape, 30.0), "pitch")[ok][::7]  # every 7th: windows overlap
    g = 0.05 * np.sin(np.radians(30)) - 0.10 * np.cos(np.radians(30))
    want = np.degrees(np.sqrt(np.sin(np.radians(30)) ** 2 * vgx + np.cos(np.radians(30)) ** 2 * vgy) / (1 + g * g))
    assert np.std(along) == pytest.approx(want, rel=0.05)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("unc")
    plane_dtm(d / "dtm.tif", size=300, z0=0.0, dzdx=0.05, dzdy=0.10)
    ti = np.tile(30.0 + np.arange(30) * 4.0, (30, 1)).astype(np.float32)
    write_raster(d / "ti.tif", ti, transform=from_origin(-150, 150, 10, 10), crs=SCENE_CRS, nodata=-1.0,
                 plugin="themis_ti")
    return d


def _read(path):
    with rasterio.open(path) as ds:
        return ds.read(), [ds.tags(b + 1).get("NAME") or ds.descriptions[b] for b in range(ds.count)]


def test_render_with_uncertainty_equals_the_kernel_on_the_plane(two, table, scene, tmp_path):
    out = riskmap.render(two, scene / "dtm.tif", scene / "ti.tif", tmp_path / "u.tif", heading=90.0,
                         uncertainty=True, dtm_vertical_precision_m=0.5, ti_rel_error=0.2, slope_bands=True)
    bands, _ = _read(out.paths[90.0])
    assert bands.shape[0] == 10
    plain = riskmap.render(two, scene / "dtm.tif", scene / "ti.tif", tmp_path / "t.tif", heading=90.0)
    today = _read(plain.paths[90.0])[0]
    assert today.shape[0] == 5
    rows, cols = np.array([5, 100, 200, 290]), np.array([7, 150, 33, 280])
    x = bands[8, rows, cols].astype(float)
    ti = riskmap.predict_at(two, scene / "dtm.tif", scene / "ti.tif", np.c_[-150 + cols + 0.5, 150 - rows - 0.5],
                            90.0)["ti"].to_numpy()
    vgx, _ = gradient_variance(0.5, 1, (1.0, 1.0))
    sx = np.degrees(np.sqrt(vgx) / (1 + 0.05 ** 2))  # heading 90: along = gx
    want = riskmap.uncertainty_kernel(x[None], ti[None], model_table(two), table, limit_pct=30.0, slope_sd=sx,
                                      ti_rel_error=0.2)[:, 0]
    # the mean, sd and P(exceed) stored to UNCERTAIN_MANTISSA_BITS (their last bits zero), the rest as computed
    np.testing.assert_allclose(bands[:3, rows, cols], want[:3], rtol=2.0 ** -UNCERTAIN_MANTISSA_BITS, atol=1e-5)
    np.testing.assert_allclose(bands[3:8, rows, cols], want[3:], rtol=1e-5, atol=1e-5)
    drop = 23 - UNCERTAIN_MANTISSA_BITS
    assert not np.any(bands[:3].view(np.uint32) & np.uint32((1 << drop) - 1))
    assert np.any(today[:3].view(np.uint32) & np.uint32((1 << drop) - 1))  # today's map: every bit
    # the quantiles bracket the mean; the spread is wider than without uncertainty
    ok = np.isfinite(bands[0])
    assert np.all(bands[5][ok] <= bands[0][ok] + 0.05) and np.all(bands[6][ok] >= bands[0][ok] - 0.05)
    assert np.all(bands[1][ok] >= today[1][ok])


def _rough_scene(folder, size: int):
    """A rough plane (every cell its own slope) and a TI ramp over it, both ``size`` cells square."""
    plane_dtm(folder / "dtm.tif", size=size, z0=0.0, dzdy=0.05)
    with rasterio.open(folder / "dtm.tif", "r+") as ds:
        z = ds.read(1)
        ds.write(z + np.random.default_rng(5).normal(0, 0.05, z.shape).astype(z.dtype), 1)
    write_raster(folder / "ti.tif", np.linspace(20, 300, size * size, dtype=np.float32).reshape(size, size),
                 crs=SCENE_CRS, transform=from_origin(-size / 2, size / 2, 1.0, 1.0))
    return folder / "dtm.tif", folder / "ti.tif"


def test_the_uncertainty_cog_is_read_back_by_gdal_with_its_predictor_and_overviews(two, tmp_path):
    """The map with uncertainty is stored with TIFF's floating-point predictor: GDAL reads its
    full resolution and its overviews (the cells under each overview cell's centre) back, the
    three float bands to their stated bits, the quantiles in their 1/16 % steps."""
    from gisslip.riskmap.encode import overview_index

    size = 1100
    dtm, ti = _rough_scene(tmp_path, size)
    out = riskmap.render(two, dtm, ti, tmp_path / "u.tif", heading=0.0, uncertainty=True)
    with rasterio.open(out.paths[0.0]) as ds:
        assert ds.tags(ns="IMAGE_STRUCTURE")["PREDICTOR"] == "3" and ds.overviews(1) == [2, 4]
        full = ds.read()
        half = ds.read(out_shape=(ds.count, -(-size // 2), -(-size // 2)))
    assert np.isfinite(full[0]).mean() > 0.9
    near = full[:, overview_index(size, 2)][:, :, overview_index(size, 2)]
    np.testing.assert_array_equal(half, near)
    drop = 23 - UNCERTAIN_MANTISSA_BITS
    assert not np.any(full[:3].view(np.uint32) & np.uint32((1 << drop) - 1))
    q = full[5:7][np.isfinite(full[5:7])] * QUANTILE_STEPS_PER_PCT
    np.testing.assert_array_equal(q, np.round(q))  # 1/16 % steps, stored exactly


_SYSTEM_GDAL_READ = """
import json, sys
import numpy as np
from osgeo import gdal
ds = gdal.Open(sys.argv[1])
bands = [ds.GetRasterBand(b + 1).ReadAsArray() for b in range(ds.RasterCount)]
over = ds.GetRasterBand(1).GetOverview(0).ReadAsArray()
print(json.dumps({"predictor": ds.GetMetadata("IMAGE_STRUCTURE").get("PREDICTOR"),
                  "sums": [float(np.nansum(b)) for b in bands], "overview_sum": float(np.nansum(over))}))
"""


def test_the_uncertainty_cog_reads_the_same_in_the_systems_gdal_as_qgis_reads_it(two, tmp_path):
    """QGIS reads through the system's GDAL (Debian's 3.6, not rasterio's wheel): the predictor's
    tiles decode there to the same cells and overviews."""
    import json
    import subprocess
    from pathlib import Path

    python = "/usr/bin/python3"
    if not Path(python).exists() or subprocess.run([python, "-c", "import osgeo.gdal"],
                                                   capture_output=True).returncode:
        pytest.skip("the system python3 has no GDAL bindings (Debian's python3-gdal)")
    dtm, ti = _rough_scene(tmp_path, 1100)
    path = riskmap.render(two, dtm, ti, tmp_path / "u.tif", heading=90.0, uncertainty=True).paths[90.0]
    with rasterio.open(path) as ds:
        mine = ds.read()
        over = ds.read(1, out_shape=(ds.height // 2 + ds.height % 2, ds.width // 2 + ds.width % 2))
    got = json.loads(subprocess.run([python, "-c", _SYSTEM_GDAL_READ, str(path)], capture_output=True, text=True,
                                    check=True).stdout)
    assert got["predictor"] == "3"
    np.testing.assert_allclose(got["sums"], np.nansum(mine.astype(np.float64), axis=(1, 2)), rtol=1e-6)
    np.testing.assert_allclose(got["overview_sum"], np.nansum(over.astype(np.float64)), rtol=1e-6)


def test_footprint_intervals_give_each_cell_its_ti_sd(two, table, tmp_path):
    import geopandas as gpd
    import shapely

    plane_dtm(tmp_path / "dtm.tif", size=100, z0=0.0, dzdy=0.05)
    fp = gpd.GeoDataFrame({"ti": [60.0, 90.0], "ti_low": [50.0, 89.0], "ti_high": [70.0, 91.0],
                           "ti_level": [0.9, 0.9]},
                          geometry=[shapely.Point(-25, 0).buffer(10), shapely.Point(25, 0).buffer(10)], crs=SCENE_CRS)
    out = riskmap.render(two, tmp_path / "dtm.tif", fp, tmp_path / "fp.tif", heading=0.0, uncertainty=True,
                         dtm_vertical_precision_m=0.0, parameter_uncertainty=False, footprint_max_distance_m=2.0)
    bands, _ = _read(out.paths[0.0])
    sd = (np.array([20.0, 2.0]) / (2 * 1.6448536269514722))
    x = np.degrees(np.arctan(0.05))
    want = predictive(two, np.array([x, x]), 0.0, np.array([60.0, 90.0]), sd, parameters=False)
    np.testing.assert_allclose(bands[1, 50, [25, 75]], want.std, rtol=2.0 ** -UNCERTAIN_MANTISSA_BITS)
    np.testing.assert_allclose(bands[2, 50, [25, 75]], want.p_exceed(30.0), rtol=2.0 ** -UNCERTAIN_MANTISSA_BITS,
                               atol=1e-7)
    assert np.isnan(bands[0, 50, 50]) and np.isnan(bands[5, 50, 50])  # between the footprints: no TI


def test_uncertainty_settings_are_checked(two, scene, tmp_path):
    with pytest.raises(InputError, match="ti_rel_error"):
        riskmap.render(two, scene / "dtm.tif", scene / "ti.tif", tmp_path / "bad.tif", uncertainty=True,
                       ti_rel_error=-0.1)


def test_route_probability_is_one_minus_the_product_over_segments_with_uncertainty(two, scene):
    from gisslip import route

    path = shapely_line([(-60, -60), (0, 10), (60, 40)])
    seg, summary = route.route_risk(two, scene / "dtm.tif", scene / "ti.tif", path, limit_pct=20.0, uncertainty=True)
    plain, plain_summary = route.route_risk(two, scene / "dtm.tif", scene / "ti.tif", path, limit_pct=20.0)
    p = seg["p_exceed"].to_numpy()
    assert summary["p_any_exceed"] == pytest.approx(1 - np.prod(1 - p), rel=1e-12)
    assert summary["risk_nats"] == pytest.approx(-np.sum(np.log(1 - p)), rel=1e-12)
    assert 1 - np.exp(-summary["risk_nats"]) == pytest.approx(summary["p_any_exceed"], rel=1e-9)
    # each segment is the point prediction with uncertainty at its midpoint and heading
    mid = np.array([np.asarray(g.interpolate(0.5, normalized=True).coords[0]) for g in seg.geometry])
    at = riskmap.predict_at(two, scene / "dtm.tif", scene / "ti.tif", mid, seg["heading_deg"].to_numpy(),
                            limit_pct=20.0, uncertainty=True)
    np.testing.assert_allclose(p, at["p_exceed"], rtol=1e-12)
    np.testing.assert_allclose(seg["slip_q95_pct"], at["slip_q95_pct"])
    assert np.all(seg["slip_q05_pct"] <= seg["slip_q95_pct"])
    # the uncertainty moves every segment's probability (the TI's 20 % moves the gate)
    assert not np.allclose(p, plain["p_exceed"].to_numpy())
    assert summary["p_any_exceed"] != pytest.approx(plain_summary["p_any_exceed"])


def test_least_risk_path_with_a_risk_weight_lowers_the_path_probability(two, scene):
    from gisslip import route

    args = (two, scene / "dtm.tif", scene / "ti.tif", (-100.0, -100.0), (100.0, 100.0))
    fast = route.least_risk_path(*args, limit_pct=15.0, uncertainty=True)
    safe = route.least_risk_path(*args, limit_pct=15.0, uncertainty=True, risk_weight=50.0)
    assert "slip_q95_pct" in safe.segments.columns
    assert safe.summary["risk_nats"] <= fast.summary["risk_nats"] + 1e-9
    assert safe.summary["p_any_exceed"] <= fast.summary["p_any_exceed"] + 1e-12


def shapely_line(coords):
    import shapely

    return shapely.LineString(coords)


def test_gisslip_query_prints_the_interval_and_the_spread_source(tmp_path):
    import subprocess
    import sys

    from gisslip.query import slip_interval
    from gisslip.scene import Scene
    from gisslip.viewer._synthetic import fit_model, make_scene

    scene_dir = make_scene(tmp_path / "scene", size=160, res=2.5)
    fit_model().save(tmp_path / "model.json")
    scene = Scene.open(scene_dir)
    with rasterio.open(scene_dir / "classes.tif") as ds:  # a sand cell inside the scene
        rows, cols = np.nonzero(ds.read(1)[20:-20, 20:-20] == 1)
        x, y = ds.xy(rows[len(rows) // 2] + 20, cols[len(cols) // 2] + 20)
    want = riskmap.predict_at(MixtureOfExperts.load(tmp_path / "model.json"), scene.first("hirise_dtm"),
                              scene["themis_ti"], np.array([[x, y]]),
                              classes=scene.first("terrain_classes", required=False), uncertainty=True).iloc[0]
    res = subprocess.run([sys.executable, "-m", "gisslip.cli", "query", str(scene_dir), f"--at={x},{y}", "--model",
                          str(tmp_path / "model.json"), "--ti", "themis_ti", "--uncertainty"], capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert np.isfinite(want["slip_mean_pct"]) and want["slip_q05_pct"] < want["slip_q95_pct"]
    names = ("intrinsic", "ti", "slope", "parameters")
    assert f"{slip_interval(want.to_dict())} (90 % interval), spread mostly from " \
           f"{names[int(want['spread_source'])]}" in res.stdout


def test_geopackage_styles_the_uncertainty_bands(tmp_path):
    import sqlite3

    from gisslip.export.geopackage import export_layers
    from gisslip.layer import get_plugin

    rng = np.random.default_rng(1)
    slope = rng.uniform(-6, 16, 200)
    one = MixtureOfExperts(n_experts=1, degree=2).fit(slope, 1 + 0.5 * slope + rng.normal(0, 1, 200))
    plane_dtm(tmp_path / "dtm.tif", size=100, z0=0.0, dzdy=0.05)
    risk = riskmap.render(one, tmp_path / "dtm.tif", None, tmp_path / "risk.tif", heading=0.0, uncertainty=True)
    layer = get_plugin("slip_risk").open(risk.paths[0.0])
    assert layer.band_style(8).categories[1].label == "TI"
    export_layers({"riskmap": layer}, tmp_path / "out.gpkg")
    with sqlite3.connect(tmp_path / "out.gpkg") as con:
        qml = dict(con.execute("SELECT f_table_name, styleQML FROM layer_styles"))
    spread = qml["riskmap_spread_source"]
    # the classes the band holds: on a plane with the default 0.2 m precision the slope's sd dominates everywhere
    assert 'type="paletted"' in spread
    assert 'value="2" color="#2ca02c" alpha="255" label="slope (DTM precision)"' in spread
    for name in ("riskmap_slip_q05", "riskmap_slip_q95"):
        assert 'type="singlebandpseudocolor"' in qml[name]


def test_cli_riskmap_uncertainty_writes_the_three_bands(two, scene, tmp_path):
    import subprocess
    import sys

    two.save(tmp_path / "m.json")
    res = subprocess.run([sys.executable, "-m", "gisslip.cli", "riskmap", "--model", str(tmp_path / "m.json"),
                          "--dtm", str(scene / "dtm.tif"), "--ti", str(scene / "ti.tif"), "--heading", "45",
                          "--uncertainty", "--dtm-precision", "0.4", "-o", str(tmp_path / "u.tif")],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    got, names = _read(tmp_path / "u.tif")
    want, _ = _read(riskmap.render(two, scene / "dtm.tif", scene / "ti.tif", tmp_path / "api.tif", heading=45.0,
                                   uncertainty=True, dtm_vertical_precision_m=0.4).paths[45.0])
    assert names[5:] == ["slip_q05", "slip_q95", "spread_source"]
    np.testing.assert_array_equal(got, want)


def test_cli_route_uncertainty_writes_the_quantiles_of_each_segment(two, scene, tmp_path):
    import subprocess
    import sys

    import geopandas as gpd

    from gisslip import route

    two.save(tmp_path / "m.json")
    line = shapely_line([(-60, -60), (0, 10)])
    gpd.GeoDataFrame(geometry=[line], crs=SCENE_CRS).to_file(tmp_path / "path.gpkg")
    res = subprocess.run([sys.executable, "-m", "gisslip.cli", "route", "--model", str(tmp_path / "m.json"), "--dtm",
                          str(scene / "dtm.tif"), "--ti", str(scene / "ti.tif"), "--path", str(tmp_path / "path.gpkg"),
                          "--uncertainty", "-o", str(tmp_path / "route.gpkg")], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    got = gpd.read_file(tmp_path / "route.gpkg", layer="route_segments")
    want, _ = route.route_risk(two, scene / "dtm.tif", scene / "ti.tif", line, uncertainty=True)
    np.testing.assert_allclose(got["slip_q95_pct"], want["slip_q95_pct"])
    np.testing.assert_allclose(got["p_exceed"], want["p_exceed"])


def test_an_update_after_one_footprints_interval_changed_equals_a_fresh_render(two, tmp_path):
    """A map with uncertainty reads the footprints' intervals: the footprint's state holds them, so
    an update re-renders the blocks near a footprint whose interval alone changed."""
    import geopandas as gpd
    import shapely

    from gisslip.incremental import changed_bounds, footprint_state

    plane_dtm(tmp_path / "dtm.tif", size=1536, z0=0.0, dzdy=0.05)
    xs = np.linspace(-700, 700, 8)
    fp = gpd.GeoDataFrame({"footprint_id": np.arange(8), "sol": np.arange(8) + 100, "ti": np.linspace(40, 120, 8),
                           "ti_low": np.linspace(35, 110, 8), "ti_high": np.linspace(45, 130, 8),
                           "ti_level": np.full(8, 0.9)},
                          geometry=[shapely.Point(x, 0).buffer(20) for x in xs], crs=SCENE_CRS)
    fp.to_file(tmp_path / "before.gpkg", layer="gts_footprints")
    fp.loc[2, "ti_high"] = 90.0  # the interval alone: the TI stays
    fp.to_file(tmp_path / "after.gpkg", layer="gts_footprints")
    common = dict(heading=0.0, footprint_max_distance_m=30.0, block_size=512, threads=1, uncertainty=True)
    riskmap.render(two, tmp_path / "dtm.tif", tmp_path / "before.gpkg", tmp_path / "map.tif", **common)
    riskmap.render(two, tmp_path / "dtm.tif", tmp_path / "after.gpkg", tmp_path / "fresh.tif", **common)
    changed = changed_bounds(footprint_state(tmp_path / "before.gpkg"), footprint_state(tmp_path / "after.gpkg"),
                             32.0)
    assert len(changed) == 2  # the footprint as it was and as it is
    new = riskmap.render(two, tmp_path / "dtm.tif", tmp_path / "after.gpkg", tmp_path / "map.tif",
                         update=riskmap.Update((tmp_path / "map.tif",), changed), **common)
    assert 0 < new.seconds["reused_blocks"] < 9
    assert (tmp_path / "map.tif").read_bytes() == (tmp_path / "fresh.tif").read_bytes()


def test_reference_quantile_does_not_cycle_on_a_two_component_mixture():
    """Plain safeguarded Newton cycled between two points on either side of this mixture's 5 %
    quantile and returned -1.49 (the bracket never shrank); rtsafe's test finds -4.1643."""
    from scipy.optimize import brentq

    from gisslip.slip.predictive import mixture_quantile

    p, d, r = 0.49431611, -2.993314, 0.91833656
    got = mixture_quantile(np.array([[1 - p], [p]]), np.array([[0.0], [d]]), np.array([[1.0], [r]]), 0.05)[0]
    want = brentq(lambda q: (1 - p) * ndtr(q) + p * ndtr((q - d) / r) - 0.05, -20, 20, xtol=1e-12)
    assert got == pytest.approx(want, abs=1e-9) and want == pytest.approx(-4.1643, abs=1e-4)
