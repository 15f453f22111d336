"""Slip-risk maps: hand-computed planes, headings, flags, block seams, dask, COG layout."""

from __future__ import annotations

import json

import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin

from gisslip import riskmap
from gisslip.errors import CRSError, InputError
from gisslip.raster_io import write_raster
from gisslip.slip import MixtureOfExperts
from gisslip.testing import SCENE_CRS, assert_raster_equal, plane_dtm, two_expert_model

DZDX, DZDY = 0.05, 0.10  # m/m: the plane rises east and (twice as fast) north
SIZE = 600  # cells of 1 m
TI_RES = 10.0  # m


def _ti_field(x):
    """The TI raster's truth: linear in x, 30 to 130 across the scene (bilinear is exact on it)."""
    return 30.0 + 100.0 * (x + SIZE / 2) / SIZE


@pytest.fixture(scope="module")
def model() -> MixtureOfExperts:
    return two_expert_model()


@pytest.fixture(scope="module")
def slope_only() -> MixtureOfExperts:
    rng = np.random.default_rng(1)
    slope = rng.uniform(-6, 16, 200)
    return MixtureOfExperts(n_experts=1, degree=2).fit(slope, 1 + 0.5 * slope + rng.normal(0, 1, 200))


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("risk")
    plane_dtm(d / "dtm.tif", size=SIZE, z0=0.0, dzdx=DZDX, dzdy=DZDY)
    n = int(SIZE / TI_RES)
    x0, y0 = -SIZE / 2, SIZE / 2
    tx = x0 + (np.arange(n) + 0.5) * TI_RES
    ti = np.tile(_ti_field(tx), (n, 1)).astype(np.float32)
    write_raster(d / "ti.tif", ti, transform=from_origin(x0, y0, TI_RES, TI_RES), crs=SCENE_CRS, nodata=-1.0,
                 plugin="themis_ti")
    return d


def _cell_x(col):
    return -SIZE / 2 + col + 0.5


def _read(path):
    with rasterio.open(path) as ds:
        return ds.read()


def test_plane_slope_and_slip_match_closed_form(model, scene, tmp_path):
    out = riskmap.render(model, scene / "dtm.tif", scene / "ti.tif", tmp_path / "r.tif", heading=0.0, limit_pct=20.0,
                         slope_bands=True)
    bands = _read(out.paths[0.0])
    rows, cols = np.s_[10:-10], np.s_[10:-10]  # away from the TI raster's outer half-pixel
    slope = np.degrees(np.arctan(DZDY))  # heading north: the pitch is atan(dz/dy)
    np.testing.assert_allclose(bands[5][rows, cols], slope, atol=1e-4)
    ti = np.broadcast_to(_ti_field(_cell_x(np.arange(SIZE)))[cols], bands[0][rows, cols].shape)
    hand = model.closed_form().evaluate(np.full(ti.shape, slope), ti, 20.0)
    np.testing.assert_allclose(bands[0][rows, cols], hand.mean, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(bands[1][rows, cols], hand.std, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(bands[2][rows, cols], hand.p_exceed, rtol=1e-4, atol=1e-6)
    np.testing.assert_array_equal(bands[3][rows, cols], hand.expert)
    assert (bands[4][rows, cols] == 0).all()
    assert out.settings["slope_window_cells"] == 3


def test_headings_rotate_the_slope(model, scene, tmp_path):
    out = riskmap.render(model, scene / "dtm.tif", scene / "ti.tif", tmp_path / "r.tif",
                         heading=[0, 90, 180, 270, "worst"], slope_bands=True)
    assert set(out.paths) == {0.0, 90.0, 180.0, 270.0, "worst"}
    expect = {0.0: np.arctan(DZDY), 90.0: np.arctan(DZDX), 180.0: -np.arctan(DZDY), 270.0: -np.arctan(DZDX),
              "worst": np.arctan(np.hypot(DZDX, DZDY))}
    means = {}
    for h, path in out.paths.items():
        b = _read(path)
        np.testing.assert_allclose(b[5, 300, 300], np.degrees(expect[h]), atol=1e-4)
        means[h] = b[0, 300, 300]
        if h == "worst":
            np.testing.assert_allclose(b[6, 300, 300], np.degrees(np.arctan2(DZDX, DZDY)), atol=1e-3)
        else:
            assert b[6, 300, 300] == pytest.approx(h)
    # monotone experts: uphill slips more than downhill, and the worst heading most of all
    assert means["worst"] >= max(means[h] for h in (0.0, 90.0, 180.0, 270.0)) - 1e-4
    assert means[0.0] > means[90.0] > means[270.0] > means[180.0]


def test_flags_mark_nodata_ranges_and_classes(model, slope_only, tmp_path):
    holes = np.zeros((SIZE, SIZE), bool)
    holes[100, 100] = True
    plane_dtm(tmp_path / "dtm.tif", size=SIZE, z0=0.0, dzdx=0.0, dzdy=0.5, holes=holes)  # 26.6 deg: too steep
    plane_dtm(tmp_path / "flat.tif", size=SIZE, z0=0.0, dzdx=0.0, dzdy=0.02)
    ti = np.full((SIZE, SIZE), 60.0, np.float32)
    ti[:, :100] = 900.0  # far above the training TI
    ti[:, 100:150] = -1.0  # nodata
    tf = from_origin(-SIZE / 2, SIZE / 2, 1, 1)
    write_raster(tmp_path / "ti.tif", ti, transform=tf, crs=SCENE_CRS, nodata=-1.0)
    cls = np.ones((SIZE, SIZE), np.uint8)
    cls[400:, :] = 5  # bedrock, no model
    cls[400:, 300:] = 2  # smooth regolith, slope-only model
    write_raster(tmp_path / "cls.tif", cls, transform=tf, crs=SCENE_CRS, nodata=0, plugin="terrain_classes")

    steep = _read(riskmap.render(model, tmp_path / "dtm.tif", tmp_path / "ti.tif", tmp_path / "a.tif",
                                 heading=0).paths[0.0])
    f = steep[4].astype(int)
    assert (f[99:102, 99:102] & riskmap.FLAG_DTM_NODATA).all() and np.isnan(steep[0, 100, 100])
    # border cells: the slope window runs off the raster, which is not DTM nodata
    assert (f[0, :] & riskmap.FLAG_EDGE).all() and (f[:, -1] & riskmap.FLAG_EDGE).all()
    assert (f[0, 200:300] == riskmap.FLAG_EDGE).all() and np.isnan(steep[0, 0, 200:300]).all()
    assert not (f[riskmap_half(f):-riskmap_half(f), riskmap_half(f):-riskmap_half(f)] & riskmap.FLAG_EDGE).any()
    assert (f[200:300, 200:300] == riskmap.FLAG_SLOPE_OUT_OF_RANGE).all()
    assert np.isfinite(steep[0, 200:300, 200:300]).all()  # flagged, not silently dropped or extrapolated
    with pytest.raises(InputError, match="no cell .* predicted .*slope_out_of_range 327,701"):  # strict: nothing left
        riskmap.render(model, tmp_path / "dtm.tif", tmp_path / "ti.tif", tmp_path / "s.tif", heading=0,
                       out_of_domain="nodata")
    assert not (tmp_path / "s.tif").exists()
    strict = _read(riskmap.render(model, tmp_path / "flat.tif", tmp_path / "ti.tif", tmp_path / "s.tif", heading=0,
                                  out_of_domain="nodata").paths[0.0])
    assert np.isnan(strict[0, 10:390, 10:90]).all() and (strict[4, 10:390, 10:90] == 4).all()

    flat = riskmap.render(model, tmp_path / "flat.tif", tmp_path / "ti.tif", tmp_path / "b.tif", heading=0,
                          classes=tmp_path / "cls.tif", class_models={2: slope_only})
    b = _read(flat.paths[0.0])
    fb = b[4].astype(int)
    assert (fb[10:390, 10:90] == riskmap.FLAG_TI_OUT_OF_RANGE).all()
    assert (fb[10:390, 110:140] == riskmap.FLAG_TI_NODATA).all() and np.isnan(b[0, 10:390, 110:140]).all()
    assert (fb[410:590, 160:290] == riskmap.FLAG_CLASS_NOT_MODELLED).all() and np.isnan(b[0, 410:590, 160:290]).all()
    hand = slope_only.closed_form().evaluate(np.degrees(np.arctan(0.02)))
    np.testing.assert_allclose(b[0, 410:590, 310:590], hand.mean, rtol=1e-5)
    assert (fb[410:590, 310:590] == 0).all()
    assert flat.flag_counts[0.0]["class_not_modelled"] == int((fb & 8 > 0).sum())
    assert riskmap.describe_flags(6) == ["slope_out_of_range", "ti_out_of_range"]


def test_block_seams_equal_a_one_block_run(model, scene, tmp_path):
    small = riskmap.render(model, scene / "dtm.tif", scene / "ti.tif", tmp_path / "small.tif", heading="worst",
                           block_size=512, cog=False)
    one = riskmap.render(model, scene / "dtm.tif", scene / "ti.tif", tmp_path / "one.tif", heading="worst",
                         block_size=1024, cog=False)
    assert_raster_equal(small.paths["worst"], one.paths["worst"], rtol=1e-6, atol=1e-6)
    a = _read(small.paths["worst"])
    assert np.isfinite(a[0, 505:520, 505:520]).all()  # across the seam at cell 512


def test_output_is_a_tiled_cog_with_overviews_and_metadata(model, tmp_path):
    plane_dtm(tmp_path / "dtm.tif", size=1100, z0=0.0, dzdx=0.03)
    out = riskmap.render(MixtureOfExperts(n_experts=1, degree=1).fit([0, 5, 10], [1, 5, 9]),
                         tmp_path / "dtm.tif", None, tmp_path / "cog.tif", heading=90)
    with rasterio.open(out.paths[90.0]) as ds:
        assert ds.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") == "COG"
        assert ds.profile["tiled"] and ds.block_shapes[0] == (512, 512)
        assert ds.overviews(1) == [2, 4]
        full = ds.read(5)
    with rasterio.open(out.paths[90.0], overview_level=0) as ov:  # nearest: the cell under each centre
        np.testing.assert_array_equal(ov.read(5), full[1::2, 1::2])
    with rasterio.open(out.paths[90.0]) as ds:
        assert ds.count == len(riskmap.BANDS) and np.isnan(ds.nodata)
        assert ds.descriptions[0] == "Expected slip" and ds.units[0] == "%" and ds.units[4] == "bitmask"
        assert ds.tags()["GISSLIP_LAYER"] == "slip_risk" and ds.tags(5)["NAME"] == "flags"
        with rasterio.open(tmp_path / "dtm.tif") as src:
            assert ds.transform == src.transform and ds.crs == src.crs
    assert not list(tmp_path.glob(".*"))  # no intermediate left behind
    from gisslip.layer import open_layer

    assert open_layer(out.paths[90.0]).plugin == "slip_risk"


def test_slope_bands_are_opt_in_and_leave_the_other_bands_unchanged(model, scene, tmp_path):
    plain = riskmap.render(model, scene / "dtm.tif", scene / "ti.tif", tmp_path / "p.tif", heading=[30, "worst"])
    extra = riskmap.render(model, scene / "dtm.tif", scene / "ti.tif", tmp_path / "e.tif", heading=[30, "worst"],
                           slope_bands=True)
    for h in (30.0, "worst"):
        with rasterio.open(plain.paths[h]) as a, rasterio.open(extra.paths[h]) as b:
            assert a.count == 5 and b.count == 7
            assert [a.tags(i)["NAME"] for i in range(1, 6)] == [n for n, _, _ in riskmap.BANDS]
            assert b.tags(6)["NAME"] == "slope" and b.units[5] == "deg" and b.tags(7)["NAME"] == "heading"
            assert json.loads(a.tags()["GISSLIP_BANDS"])[-1] == "flags"
            np.testing.assert_array_equal(a.read(), b.read(list(range(1, 6))))


def riskmap_half(flags: np.ndarray) -> int:
    """The slope window's half width, from the rows the edge flag takes at the top."""
    return int(np.argmin((flags[:, flags.shape[1] // 2] & riskmap.FLAG_EDGE) > 0))


def test_edge_cells_next_to_nodata_keep_both_flags(model, tmp_path):
    holes = np.zeros((SIZE, SIZE), bool)
    holes[0, 200] = True  # nodata on the border
    plane_dtm(tmp_path / "dtm.tif", size=SIZE, z0=0.0, dzdx=0.0, dzdy=0.02, holes=holes)
    ti = np.full((SIZE, SIZE), 60.0, np.float32)
    write_raster(tmp_path / "ti.tif", ti, transform=from_origin(-SIZE / 2, SIZE / 2, 1, 1), crs=SCENE_CRS)
    f = _read(riskmap.render(model, tmp_path / "dtm.tif", tmp_path / "ti.tif", tmp_path / "e.tif",
                             heading=0).paths[0.0])[4].astype(int)
    h = riskmap_half(f)
    assert h >= 1
    both = riskmap.FLAG_EDGE | riskmap.FLAG_DTM_NODATA
    assert (f[:h, 200 - h:201 + h] == both).all()  # windows on the raster reach the hole
    assert (f[:h, 200 + h + 1:300] == riskmap.FLAG_EDGE).all()
    assert f[h, 200] == riskmap.FLAG_DTM_NODATA and f[h + 1, 200] == 0  # inside: the hole alone, then nothing


def test_predict_at_equals_the_map(model, scene, tmp_path):
    out = riskmap.render(model, scene / "dtm.tif", scene / "ti.tif", tmp_path / "r.tif", heading=90.0)
    b = _read(out.paths[90.0])
    pts = np.array([[-250.5, 200.5], [10.5, -3.5], [280.5, -280.5], [5000.0, 0.0]])
    df = riskmap.predict_at(model, scene / "dtm.tif", scene / "ti.tif", pts, 90.0)
    cols = (pts[:3, 0] + SIZE / 2).astype(int)
    rows = (SIZE / 2 - pts[:3, 1]).astype(int)
    np.testing.assert_allclose(df["slip_mean_pct"][:3], b[0, rows, cols], rtol=1e-6)
    np.testing.assert_allclose(df["p_exceed"][:3], b[2, rows, cols], rtol=1e-5, atol=1e-7)
    assert df["flags"][3] == riskmap.FLAG_DTM_NODATA and np.isnan(df["slip_mean_pct"][3])
    worst = riskmap.predict_at(model, scene / "dtm.tif", scene / "ti.tif", pts[:1], "worst")
    assert worst["slope_deg"][0] == pytest.approx(np.degrees(np.arctan(np.hypot(DZDX, DZDY))), abs=1e-4)


def test_footprint_ti_takes_the_nearest_same_class_footprint(model, tmp_path):
    import geopandas as gpd
    import shapely

    plane_dtm(tmp_path / "dtm.tif", size=200, z0=0.0, dzdy=0.05)
    cls = np.ones((200, 200), np.uint8)
    cls[:, 100:] = 2
    tf = from_origin(-100, 100, 1, 1)
    write_raster(tmp_path / "cls.tif", cls, transform=tf, crs=SCENE_CRS, nodata=0)
    fp = gpd.GeoDataFrame({"footprint_id": [1, 2, 3], "ti": [40.0, 120.0, 90.0], "terrain_class": [1, 1, 2]},
                          geometry=[shapely.Point(-50, 0).buffer(5), shapely.Point(-20, 0).buffer(5),
                                    shapely.Point(-15, 0).buffer(5)], crs=SCENE_CRS)
    out = riskmap.render(model, tmp_path / "dtm.tif", fp, tmp_path / "fp.tif", heading=0, classes=tmp_path / "cls.tif",
                         class_models={2: model}, footprint_max_distance_m=8.0)
    df = riskmap.predict_at(model, tmp_path / "dtm.tif", fp, [[-50.5, 0.5], [-38.5, 0.5], [-20.5, 0.5], [-60.5, 30.5],
                                                              [10.5, 0.5]], 0.0, classes=tmp_path / "cls.tif",
                            class_models={2: model}, footprint_max_distance_m=8.0)
    np.testing.assert_array_equal(df["ti"][:3], [40.0, 40.0, 120.0])
    assert np.isnan(df["ti"][3]) and df["flags"][3] == riskmap.FLAG_TI_NODATA  # 30 m from any footprint
    # class 2 cells east of x = 0 are 15+ m from the class-2 footprint: no TI, not the nearer sand one
    assert np.isnan(df["ti"][4])
    b = _read(out.paths[0.0])
    assert b[4, 99, 50] == 0 and b[4, 99, 50 + 60] == riskmap.FLAG_TI_NODATA


def test_footprint_lookup_of_a_block_equals_a_measure_of_every_cell_to_every_footprint():
    """Only cells near a footprint are measured, square by square: the result must be every
    cell's nearest same-class footprint within the distance, by GEOS's distances, the first of
    equidistant ones (a cell in the overlap of two footprints, at 0 from both, takes the first)."""
    import geopandas as gpd
    import shapely

    from gisslip.riskmap.grid import Grid
    from gisslip.riskmap.state import BlockState
    from gisslip.riskmap.ti import footprint_source, footprint_ti

    rng = np.random.default_rng(7)
    n = 40
    centres = rng.uniform(-90, 90, (n, 2))
    geoms = [shapely.Point(x, y).buffer(r) for (x, y), r in zip(centres, rng.uniform(0.5, 4, n), strict=True)]
    # overlaps, a footprint with a hole (its hole is not inside), two parts, a point and a line
    x, y = centres[3]
    geoms[4] = shapely.Point(x + 1.5, y).buffer(3.0)
    geoms[5] = shapely.Point(x - 1.0, y + 1.0).buffer(2.5)
    geoms[6] = shapely.Point(-20, -20).buffer(14).difference(shapely.Point(-20, -20).buffer(10))
    geoms[7] = shapely.MultiPolygon([shapely.box(-60, -60, -55, -50), shapely.box(-45, -60, -40, -50)])
    geoms[8] = shapely.Point(-30, 30)
    geoms[9] = shapely.LineString([(-70, 20), (-50, 35)])
    fp = gpd.GeoDataFrame({"ti": rng.uniform(30, 140, n), "terrain_class": rng.integers(1, 3, n).astype(float)},
                          geometry=geoms, crs=SCENE_CRS)
    fp.loc[[3, 4, 5, 6, 7, 8, 9], "terrain_class"] = 1.0
    tf = from_origin(-100, 100, 0.5, 0.5)
    grid = Grid("dtm.tif", 1, 400, 400, tf, rasterio.crs.CRS.from_user_input(SCENE_CRS).to_wkt())
    src = footprint_source(fp, grid, 6.0)
    cls = rng.integers(1, 3, (150, 170)).astype(np.uint8)
    col, row = 37, 101  # a block off the grid's origin, across footprints and empty land
    got = footprint_ti(src, grid, cls, col, row, 170, 150, BlockState())
    # the same block around the special footprints
    got2 = footprint_ti(src, grid, np.ones((200, 200), np.uint8), 0, 200, 200, 200, BlockState())

    def every_cell(cls, col, row, width, height):
        xs = tf.c + (col + np.arange(width) + 0.5) * tf.a
        ys = tf.f + (row + np.arange(height) + 0.5) * tf.e
        want = np.full((height, width), np.nan)
        for value in (1, 2):
            idx = np.flatnonzero(fp["terrain_class"] == value)
            rr, cc = np.nonzero(cls == value)
            cells = shapely.points(xs[cc], ys[rr])
            dist = shapely.distance(cells[:, None], np.asarray(fp.geometry.values)[idx][None, :])
            j = np.argmin(dist, axis=1)  # the first of the nearest
            hit = dist[np.arange(rr.size), j] <= 6.0
            want[rr[hit], cc[hit]] = fp["ti"].to_numpy()[idx[j[hit]]]
        return want

    want = every_cell(cls, col, row, 170, 150)
    assert 0.05 < np.isfinite(want).mean() < 0.9  # the block has cells near footprints and cells far from all
    np.testing.assert_array_equal(got, want)
    want2 = every_cell(np.ones((200, 200), np.uint8), 0, 200, 200, 200)
    np.testing.assert_array_equal(got2, want2)
    hole = (round((100 - (-20)) / 0.5) - 200, round((-20 - (-100)) / 0.5))  # the hole's centre: 10 m from the ring
    assert np.isnan(got2[hole]) and np.isfinite(got2[hole[0], hole[1] + 12])


def test_bad_inputs_raise_clear_errors(model, scene, tmp_path):
    with pytest.raises(InputError, match="heading"):
        riskmap.render(model, scene / "dtm.tif", scene / "ti.tif", tmp_path / "x.tif", heading="north-ish")
    with pytest.raises(InputError, match="thermal inertia"):
        riskmap.render(model, scene / "dtm.tif", None, tmp_path / "x.tif")
    with rasterio.open(tmp_path / "earth.tif", "w", driver="GTiff", width=10, height=10, count=1, dtype="float32",
                       crs="EPSG:32633", transform=from_origin(0, 10, 1, 1)) as ds:
        ds.write(np.zeros((1, 10, 10), np.float32))
    with pytest.raises(CRSError, match="not Mars"):
        riskmap.render(model, tmp_path / "earth.tif", scene / "ti.tif", tmp_path / "x.tif")
    with pytest.raises(InputError, match="not found"):
        riskmap.render(model, tmp_path / "missing.tif", scene / "ti.tif", tmp_path / "x.tif")
    assert not (tmp_path / "x.tif").exists()


@pytest.fixture(scope="module")
def dask_client():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address="127.0.0.1:0") as cluster, \
            distributed.Client(cluster) as client:
        yield client


def test_dask_cluster_equals_the_single_process_run(model, scene, tmp_path, dask_client):
    local = riskmap.render(model, scene / "dtm.tif", scene / "ti.tif", tmp_path / "local.tif", heading=[45, "worst"],
                           block_size=512, cog=False)
    dist = riskmap.render(model, scene / "dtm.tif", scene / "ti.tif", tmp_path / "dask.tif", heading=[45, "worst"],
                          block_size=512, cog=False, scheduler=dask_client)
    for h in (45.0, "worst"):
        assert_raster_equal(local.paths[h], dist.paths[h], rtol=1e-6, atol=1e-6)
    assert local.flag_counts == dist.flag_counts


def test_scheduler_local_starts_a_cluster_whose_map_equals_the_single_process_run(model, scene, tmp_path):
    pytest.importorskip("distributed")
    local = riskmap.render(model, scene / "dtm.tif", scene / "ti.tif", tmp_path / "local.tif", block_size=512,
                           cog=False)
    dist = riskmap.render(model, scene / "dtm.tif", scene / "ti.tif", tmp_path / "dask.tif", block_size=512,
                          cog=False, scheduler="local", n_workers=2)
    assert_raster_equal(local.paths["worst"], dist.paths["worst"], rtol=1e-6, atol=1e-6)
    assert dist.settings["scheduler"] == "local"


def test_a_worker_killed_during_a_render_leaves_the_map_bit_identical(slope_only, tmp_path):
    """SIGKILL of one of two worker processes while the blocks are being written: the
    scheduler recomputes the lost worker's blocks elsewhere, they are written again into
    their reserved regions, and the map equals an undisturbed render byte for byte."""
    import os
    import signal
    import threading
    import time

    distributed = pytest.importorskip("distributed")
    plane_dtm(tmp_path / "dtm.tif", size=3072, z0=0.0, dzdx=DZDX, dzdy=DZDY)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        calm = riskmap.render(slope_only, tmp_path / "dtm.tif", None, tmp_path / "calm.tif", heading=[0, "worst"],
                              block_size=512, cog=True, scheduler=client)
        pids = client.run(os.getpid)
        victim = sorted(pids.values())[0]
        killed = threading.Event()

        def kill_when_blocks_are_written() -> None:
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and not killed.is_set():
                data = [q for q in tmp_path.glob(".hit_*.blocks.tif")]
                if data and sum(q.stat().st_blocks for q in data) > 0:  # the first blocks in place
                    os.kill(victim, signal.SIGKILL)
                    killed.set()
                    return
                time.sleep(0.01)

        killer = threading.Thread(target=kill_when_blocks_are_written, daemon=True)
        killer.start()
        hit = riskmap.render(slope_only, tmp_path / "dtm.tif", None, tmp_path / "hit.tif", heading=[0, "worst"],
                             block_size=512, cog=True, scheduler=client)
        killed.set()
        killer.join()
        assert victim not in client.run(os.getpid).values()  # the worker did die (its nanny made a new one)
    for h in (0.0, "worst"):
        assert calm.paths[h].read_bytes() == hit.paths[h].read_bytes()
    assert not list(tmp_path.glob(".hit_*"))  # no temporary left


def test_cli_riskmap_writes_every_heading_and_refuses_bad_input(model, scene, tmp_path, capsys):
    from gisslip.cli import main

    model.save(tmp_path / "model.json")
    code = main(["riskmap", "--model", str(tmp_path / "model.json"), "--dtm", str(scene / "dtm.tif"), "--ti",
                 str(scene / "ti.tif"), "--heading", "0,worst", "--limit", "25", "-o", str(tmp_path / "cli.tif")])
    assert code == 0
    assert (tmp_path / "cli_h000.tif").exists() and (tmp_path / "cli_worst.tif").exists()
    assert "heading worst" in capsys.readouterr().out
    code = main(["riskmap", "--model", str(tmp_path / "model.json"), "--dtm", str(tmp_path / "nope.tif"),
                 "--ti", str(scene / "ti.tif"), "-o", str(tmp_path / "bad.tif")])
    assert code == 1 and "nope.tif" in capsys.readouterr().err


def test_ti_bilinear_on_the_dtm_grid_equals_gdal_reproject(tmp_path):
    import dataclasses

    rng = np.random.default_rng(0)
    plane_dtm(tmp_path / "dtm.tif", size=700, z0=0.0, origin=(-333.3, 351.7))
    ti = rng.uniform(30, 300, (40, 37)).astype(np.float32)
    ti[5, 7] = -1.0
    ti[20:22, 30] = -1.0
    write_raster(tmp_path / "ti.tif", ti, transform=from_origin(-350, 360, 17.3, 17.9), crs=SCENE_CRS, nodata=-1.0)
    grid = riskmap.open_grid(tmp_path / "dtm.tif")
    src = riskmap.raster_source(tmp_path / "ti.tif", grid, "bilinear", "ti")
    assert src.same_crs and not src.same_grid
    for window in [(0, 0, 700, 700), (100, 250, 313, 97)]:
        fast = riskmap.resample(src, grid, *window, riskmap.BlockState())
        gdal = riskmap.resample(dataclasses.replace(src, same_crs=False), grid, *window, riskmap.BlockState())
        np.testing.assert_array_equal(np.isnan(fast), np.isnan(gdal))
        np.testing.assert_allclose(fast, gdal, rtol=1e-10, equal_nan=True)
        if window[0] == 0:  # the whole grid: nodata pixels and the raster's edge both show
            assert np.isnan(fast).sum() > 1000 and np.isfinite(fast).sum() > 400_000


_FORK_SCRIPT = """
import os, sys
import numpy as np, rasterio
from rasterio.windows import Window
from gisslip import riskmap
path, expected = sys.argv[1], np.load(sys.argv[2])
state = riskmap.BlockState()
state.reader(path).read(1, window=Window(0, 0, 1, 1))  # the cached handle is open and has read
pid = os.fork()
ok = True
with rasterio.Env(GDAL_CACHEMAX=1):  # bytes: no block cache, every read goes to the file
    for r in list(range(0 if pid else 16, 1024, 32)) * 3:
        try:
            ok &= np.array_equal(state.reader(path).read(1, window=Window(0, r, 1024, 16)), expected[r:r + 16])
        except rasterio.errors.RasterioIOError:
            ok = False
if pid == 0:
    os._exit(0 if ok else 1)
_, status = os.waitpid(pid, 0)
print(ok, os.waitstatus_to_exitcode(status))
"""


def test_cached_readers_are_not_shared_with_a_forked_child(tmp_path):
    import subprocess
    import sys

    z = np.random.default_rng(3).normal(size=(1024, 1024)).astype(np.float32)  # incompressible tiles
    dtm = write_raster(tmp_path / "dtm.tif", z, transform=from_origin(0, 1024, 1, 1), crs=SCENE_CRS)
    np.save(tmp_path / "z.npy", z)
    res = subprocess.run([sys.executable, "-c", _FORK_SCRIPT, str(dtm), str(tmp_path / "z.npy")],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.split() == ["True", "0"]  # parent and child each read their own rows intact


def test_a_thread_that_closed_its_readers_first_can_still_read(scene):
    import threading

    errors = []
    state = riskmap.BlockState()

    def work():
        try:
            state.close()  # as a render's finally does on a thread that never read
            assert state.reader(str(scene / "dtm.tif")).width == SIZE
        except Exception as exc:  # noqa: BLE001 - reported to the test's thread
            errors.append(exc)
        finally:
            state.close()

    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert errors == []


@pytest.mark.parametrize("n_experts", [1, 2, 3])
def test_kernel_equals_the_closed_form_for_one_two_and_three_experts(n_experts):
    # two experts take an unrolled path in the kernel, others the general loop: both must
    # give ClosedForm.evaluate's numbers, out-of-range cells included
    rng = np.random.default_rng(7)
    ti = rng.uniform(20, 600, 600)
    slope = rng.uniform(-15, 18, 600)  # within the monotone constraint's range
    slip = np.where(ti < 150, 15 + 3 * slope, np.where(ti < 350, 8 + 1.5 * slope, 2 + 0.5 * slope))
    model = MixtureOfExperts(n_experts=n_experts, degree=3).fit(
        slope, np.clip(slip + rng.normal(0, 2, 600), -100, 100), ti if n_experts > 1 else None)
    cf = model.closed_form()
    s, t = rng.uniform(-25, 30, (40, 50)), rng.uniform(5, 800, (40, 50))
    t_in = t if n_experts > 1 else None
    out = riskmap.risk_kernel(s, t_in, riskmap.model_table(cf), limit_pct=20.0)
    ref = cf.evaluate(s, t_in, 20.0)
    for band, want in zip(out[:3], (ref.mean, ref.std, ref.p_exceed), strict=True):
        np.testing.assert_array_max_ulp(band, want.astype(np.float32), maxulp=2)
    np.testing.assert_array_equal(out[3], ref.expert)
    assert (out[4] > 0).any()  # the inputs do reach outside the training ranges


def test_blocks_of_many_bands_are_narrower_so_that_a_block_stays_within_its_bytes():
    from gisslip.riskmap.block import BLOCK_BYTES

    grid = type("G", (), {"width": 10_000, "height": 1200})()
    today = riskmap.block_windows(grid, 1024, planes=5 * 5)  # five headings of the five bands
    uncertain = riskmap.block_windows(grid, 1024, planes=5 * 8)  # ... of the uncertainty map's eight
    assert max(w[2] for w in today) == 2048 and max(w[2] for w in uncertain) == 1024
    assert max(w[2] * w[3] for w in uncertain) * 5 * 8 * 4 <= BLOCK_BYTES
    assert riskmap.block_windows(grid, 1024, planes=8) == riskmap.block_windows(grid, 1024)  # one heading: as before
    assert {w[2] for w in riskmap.block_windows(grid, 1024, planes=10_000)} <= {512, 10_000 % 512}  # one tile at least


def test_dask_strips_split_the_blocks_by_column_and_keep_every_block_once():
    grid = type("G", (), {"width": 5000, "height": 3000})()
    windows = riskmap.block_windows(grid, 1024)
    strips = riskmap.strips(windows, grid.width, 2)
    assert sorted(w for s in strips for w in s) == sorted(windows)
    assert max(w[0] for w in strips[0]) < min(w[0] for w in strips[1])  # left strip, right strip
    assert riskmap.strips(windows, grid.width, 1) == [windows]


# ----------------------------------------------------------------------------------------
# The COG is laid out in the block pass; dask workers store their own blocks
# ----------------------------------------------------------------------------------------
def _cog_layout_errors(path) -> list[str]:
    """GDAL's validate_cloud_optimized_geotiff rules, read with tifffile (an independent TIFF reader):
    the main IFD first, the overviews' IFDs after it, every IFD before the data, overview data smallest
    first and before the full resolution, tiles of each band in row-major order, each framed by its
    size (uint32) before it and its last 4 bytes after it."""
    import struct

    import tifffile

    errors = []
    with tifffile.TiffFile(path) as tif, open(path, "rb") as fh:
        pages = list(tif.pages)
        ifds = [p.offset for p in pages]
        if ifds != sorted(ifds) or pages[0].is_reduced or not all(p.is_reduced for p in pages[1:]):
            errors.append(f"IFDs out of order: {ifds}")
        first = [min(o for o in p.dataoffsets if o) for p in pages]
        if min(first) < max(ifds):
            errors.append("tile data before an IFD")
        if first != sorted(first, reverse=True):
            errors.append(f"data not smallest overview first, full resolution last: {first}")
        for k, p in enumerate(pages):
            per_band = np.reshape(p.dataoffsets, (p.samplesperpixel, -1))
            if any((np.diff(b) <= 0).any() for b in per_band):
                errors.append(f"image {k}: tiles of a band not in row-major order")
            for off, n in zip(p.dataoffsets, p.databytecounts, strict=True):
                fh.seek(off - 4)
                framed = fh.read(n + 8)
                if struct.unpack("<I", framed[:4])[0] != n or framed[-8:-4] != framed[-4:]:
                    errors.append(f"image {k}: tile at {off} without its leader or trailer")
                    break
        fh.seek(0)
        head = fh.read(200)
    if b"GDAL_STRUCTURAL_METADATA_SIZE=" not in head or b"LAYOUT=IFDS_BEFORE_DATA" not in head:
        errors.append("no ghost area")
    return errors


def test_the_cog_is_laid_out_as_gdal_validates_it(model, scene, tmp_path):
    out = riskmap.render(model, scene / "dtm.tif", scene / "ti.tif", tmp_path / "r.tif", heading=[45.0, "worst"],
                         block_size=512, slope_bands=True)
    for path in out.paths.values():
        assert _cog_layout_errors(path) == []
        with rasterio.open(path) as ds:
            assert ds.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") == "COG" and ds.overviews(1) == [2]
    # the same rules catch a file that breaks them: GDAL's own GeoTIFF (data before the IFDs)
    with rasterio.open(out.paths["worst"]) as src:
        profile = src.profile | {"driver": "GTiff"}
        with rasterio.open(tmp_path / "plain.tif", "w", **profile) as dst:
            dst.write(src.read())
    assert _cog_layout_errors(tmp_path / "plain.tif") != []


def test_gdal_validator_accepts_the_cog(model, scene, tmp_path):
    """GDAL's own validate_cloud_optimized_geotiff.py (Debian's python3-gdal), with --full-check."""
    import os
    import shutil
    import subprocess

    system = shutil.which("python3", path="/usr/bin")
    has = system and subprocess.run([system, "-c", "import osgeo_utils.samples.validate_cloud_optimized_geotiff"],
                                    capture_output=True).returncode == 0
    if not has:
        if os.environ.get("GISSLIP_REQUIRE_QGIS") == "1":
            pytest.fail("GISSLIP_REQUIRE_QGIS=1 but python3-gdal's validate_cloud_optimized_geotiff is missing")
        pytest.skip("python3-gdal (validate_cloud_optimized_geotiff) not installed")
    out = riskmap.render(model, scene / "dtm.tif", scene / "ti.tif", tmp_path / "r.tif", heading="worst",
                         compress="deflate")
    proc = subprocess.run([system, "-m", "osgeo_utils.samples.validate_cloud_optimized_geotiff", "--full-check=yes",
                           str(out.paths["worst"])], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "is a valid cloud optimized GeoTIFF" in proc.stdout, proc.stdout + proc.stderr


def test_header_goes_in_front_of_the_data_with_or_without_insert_range(tmp_path):
    from gisslip.riskmap.writer import prepend

    rng = np.random.default_rng(5)
    data, ov = rng.bytes(3 * 4096 + 17), rng.bytes(1000)
    (tmp_path / "ov").write_bytes(ov)
    files = []
    for insert in (True, False):
        path = tmp_path / f"f{insert}"
        path.write_bytes(data)
        prepend(path, b"HEADER", [(tmp_path / "ov", 100)], 8192, insert=insert)
        files.append(path.read_bytes())
    expected = b"HEADER" + b"\0" * 94 + ov + b"\0" * (8192 - 1100) + data
    assert files[0] == expected and files[1] == expected
    with pytest.raises(RuntimeError, match="overrun"):
        prepend(tmp_path / "fTrue", b"H" * 9000, [], 8192)


def test_edge_flags_of_border_strips_match_a_cell_by_cell_reference():
    from gisslip.riskmap.bands import FLAG_DTM_NODATA, FLAG_EDGE
    from gisslip.riskmap.block import flag_edges

    rng = np.random.default_rng(1)
    for _ in range(40):
        (H, W), h = rng.integers(3, 30, 2), int(rng.integers(1, 4))
        r0, c0 = int(rng.integers(0, H)), int(rng.integers(0, W))
        hh, ww = int(rng.integers(1, H - r0 + 1)), int(rng.integers(1, W - c0 + 1))
        z = rng.normal(size=(hh + 2 * h, ww + 2 * h))
        z[rng.random(z.shape) < 0.2] = np.nan
        out = rng.integers(0, 64, size=(2, 5, hh, ww)).astype(np.float32)
        want = out.copy()
        for i in range(hh):  # the rule, one cell at a time
            for j in range(ww):
                r, c = r0 + i, c0 + j
                if h <= r < H - h and h <= c < W - h:
                    continue
                rr, cc = np.arange(r - h, r + h + 1), np.arange(c - h, c + h + 1)
                on = ((rr >= 0) & (rr < H))[:, None] & ((cc >= 0) & (cc < W))[None, :]
                gap = bool((np.isnan(z[i:i + 2 * h + 1, j:j + 2 * h + 1]) & on).any())
                for k in range(2):
                    if int(want[k, 4, i, j]) & FLAG_DTM_NODATA:
                        want[k, 4, i, j] = (FLAG_DTM_NODATA | FLAG_EDGE) if gap else FLAG_EDGE
        flag_edges(out, z, h, (c0, r0, ww, hh), (int(H), int(W)))
        np.testing.assert_array_equal(out, want)


def test_gaps_between_regions_collapse_with_or_without_collapse_range(tmp_path):
    from gisslip.riskmap.filespace import fs_block, squeeze

    block = fs_block(tmp_path)
    rng = np.random.default_rng(7)
    starts, used = [0, 4 * block, 9 * block, 10 * block], [block + 5, 3 * block, 0, 2 * block - 1]
    chunks = [rng.bytes(n) for n in used]
    files = []
    for in_place in (True, False):
        path = tmp_path / f"g{in_place}"
        with open(path, "wb") as fh:
            for at, chunk in zip(starts, chunks, strict=True):
                fh.seek(at)
                fh.write(chunk)
        new = squeeze(path, starts, used, in_place=in_place)
        assert new.tolist() == [0, 2 * block, 5 * block, 5 * block]
        files.append(path.read_bytes())
    pad = b"\0" * (block - 5)
    assert files[0] == files[1] == chunks[0] + pad + chunks[1] + chunks[3]
    assert len(files[0]) == 7 * block - 1


def test_every_compression_reads_back_the_same_bands(model, scene, tmp_path):
    maps = {c: riskmap.render(model, scene / "dtm.tif", scene / "ti.tif", tmp_path / f"{c}.tif", heading=0.0,
                              compress=c, cog=False) for c in ("zstd", "deflate", "lzw")}
    for c in ("deflate", "lzw"):
        assert_raster_equal(maps["zstd"].paths[0.0], maps[c].paths[0.0], rtol=0, atol=0)


def test_cluster_workers_write_their_tiles_in_place_and_return_only_a_record(model, scene, tmp_path, dask_client):
    import pickle

    from gisslip.riskmap.encode import Placement, StoredBlock, TileLayout, encode_block
    from gisslip.riskmap.schedule import encode_on_worker

    job = riskmap.prepare(model, scene / "dtm.tif", scene / "ti.tif")
    layout = TileLayout(SIZE, SIZE, (2,), "zstd")
    window = (0, 0, SIZE, 512)
    path, data = tmp_path / "block.tiles", tmp_path / "data.tif"
    data.write_bytes(b"\xff" * 100)  # the client creates the data file; the region starts past its end
    placement = Placement((str(data),), 8192, 4 << 20)
    result = dask_client.submit(encode_on_worker, job, riskmap.BlockState(), layout, window, placement, str(path),
                                -1, pure=False).result()
    assert isinstance(result, StoredBlock) and len(pickle.dumps(result)) < 16_000  # the record, not the block
    assert result.placed and result.tile_bytes == [0]
    here = encode_block(*riskmap.compute_block(job, riskmap.BlockState(), window), window, layout)
    written = data.read_bytes()  # the worker wrote its tiles at their place, the rest untouched
    assert written[:100] == b"\xff" * 100 and written[8192:] == here.tiles[0] and len(here.tiles[0]) > 100_000
    assert path.stat().st_size == here.pieces[0][0].data.nbytes  # only the overview piece is in the block file
    back = result.load()
    assert not path.exists()  # read: the client removes it
    np.testing.assert_array_equal(back.pieces[0][0].data.view(np.uint32), here.pieces[0][0].data.view(np.uint32))
    with pytest.raises(RuntimeError, match="over its reserved"):
        Placement((str(data),), 0, 10).write([b"x" * 11])
    # a whole render on the cluster leaves no block file behind, with or without overviews
    local = riskmap.render(model, scene / "dtm.tif", scene / "ti.tif", tmp_path / "here" / "l.tif", block_size=512)
    for cog in (True, False):
        riskmap.render(model, scene / "dtm.tif", scene / "ti.tif", tmp_path / "d.tif", block_size=512,
                       scheduler=dask_client, cog=cog)
        assert sorted(p.name for p in tmp_path.iterdir()) == ["d.tif", "data.tif", "here"]
        assert_raster_equal(local.paths["worst"], tmp_path / "d.tif", rtol=0, atol=0)
    # the COG the cluster wrote (its blocks' regions squeezed together) keeps GDAL's layout rules
    riskmap.render(model, scene / "dtm.tif", scene / "ti.tif", tmp_path / "d.tif", block_size=512,
                   scheduler=dask_client, heading=[45.0, "worst"])
    assert _cog_layout_errors(tmp_path / "d_worst.tif") == [] and _cog_layout_errors(tmp_path / "d_h045.tif") == []
