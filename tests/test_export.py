"""GeoPackage / GeoTIFF / GeoJSON export: round trips with pyogrio, rasterio and sqlite3, no mocks."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import sqlite3
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import geopandas as gpd
import numpy as np
import pandas as pd
import pyogrio
import pytest
import rasterio
import shapely
from process_signals import signal_when
from rasterio.transform import from_origin

from gisslip.crs import DEFAULT_PROJECTED, GEOGRAPHIC, same_crs, to_lonlat
from gisslip.errors import InputError
from gisslip.export import (
    DEFAULT_GPKG_NAME,
    LAYER_STYLES_TABLE,
    RUN_METADATA_URI,
    SITES_TABLE,
    TABLE_METADATA_URI,
    TRAINING_TABLE,
    clean_stale_temporaries,
    export_geojson,
    export_layers,
    export_rasters,
    export_run,
    raster_qml,
    sha256_file,
    sites_summary,
    table_name,
    vector_qml,
)
from gisslip.layer import Style, get_plugin
from gisslip.raster_io import write_raster
from gisslip.run import Run, record
from gisslip.scene import write_manifest
from gisslip.testing import SCENE_CRS, plane_dtm
from gisslip.vector_io import write_vector

RISK_BANDS = ("expected_slip_pct", "slip_std_pct", "p_exceed", "expert", "flags")
SITES = ("Moosilauke Valley", "Hidden Valley", "Logans Pass")
#: Drives of the synthetic scene that the synthetic run's matching left out.
N_LEFT_OUT = 10


# ----------------------------------------------------------------------------------------
# A synthetic run folder with the layout of gisslip.run
# ----------------------------------------------------------------------------------------
def make_run(root: Path, *, size: int = 600, n_footprints: int = 60, seed: int = 0) -> Path:
    """Scene (DTM, TI, classes, traverse, poses) and run (footprints, drives, 5-band risk, table)."""
    rng = np.random.default_rng(seed)
    scene_dir, run_dir = root / "scene", root / "run"
    scene_dir.mkdir(parents=True, exist_ok=True)
    half = size / 2.0
    holes = np.zeros((size + 100, size + 100), bool)
    holes[:7, :9] = True
    plane_dtm(scene_dir / "dtm.tif", size=size + 100, dzdx=0.01, dzdy=-0.02, origin=(-half, half), holes=holes)
    tr = from_origin(-half, half, 1.0, 1.0)
    ti = rng.uniform(50, 600, (size, size)).astype(np.float32)
    ti[-10:, -10:] = -9999.0
    write_raster(scene_dir / "themis_ti.tif", ti, transform=tr, crs=SCENE_CRS, nodata=-9999.0, plugin="themis_ti")
    classes = rng.integers(1, 7, (size, size)).astype(np.uint8)
    classes[: min(size, 300), : min(size, 300)] = 0  # class 0 "unknown": whole zero tiles
    classes[-5:, :5] = 255
    write_raster(scene_dir / "classes.tif", classes, transform=tr, crs=SCENE_CRS, nodata=255, plugin="terrain_classes")
    # traverse: MMGIS-like lon/lat GeoJSON with z
    xs = np.linspace(-half * 0.8, half * 0.8, 12)
    lon, lat = to_lonlat(xs, xs * 0.3, SCENE_CRS)
    lines = [shapely.LineString([(lon[i], lat[i], -4500.0 + i), (lon[i + 1], lat[i + 1], -4500.0 + i + 1)])
             for i in range(len(xs) - 1)]
    trav = gpd.GeoDataFrame({"sol": np.arange(len(lines)) + 500, "Length": np.full(len(lines), 10.0)},
                            geometry=lines, crs=GEOGRAPHIC)
    trav.to_file(scene_dir / "traverse.geojson", driver="GeoJSON", engine="pyogrio")
    n_poses = 20
    px, py = rng.uniform(-half * 0.7, half * 0.7, (2, n_poses))
    poses = gpd.GeoDataFrame({"pose_id": np.arange(n_poses), "sol": 500 + np.arange(n_poses), "x": px, "y": py,
                              "z": -4500.0 + rng.normal(0, 1, n_poses), "yaw_deg": rng.uniform(0, 360, n_poses),
                              "pitch_deg": rng.normal(0, 2, n_poses), "roll_deg": rng.normal(0, 2, n_poses)},
                             geometry=shapely.points(px, py), crs=SCENE_CRS)
    write_vector(poses, scene_dir / "poses.gpkg", layer="poses")
    write_manifest(scene_dir, {"dtm": {"plugin": "hirise_dtm", "path": "dtm.tif"},
                               "themis_ti": {"plugin": "themis_ti", "path": "themis_ti.tif"},
                               "terrain_classes": {"plugin": "terrain_classes", "path": "classes.tif"},
                               "traverse": {"plugin": "traverse", "path": "traverse.geojson"},
                               "poses": {"plugin": "poses", "path": "poses.gpkg"},
                               "drives": {"plugin": "drives", "path": "drives.gpkg"}}, name="synthetic Gale")
    # run outputs
    run_dir.mkdir(parents=True, exist_ok=True)
    cx, cy = rng.uniform(-half * 0.8, half * 0.8, (2, n_footprints))
    fp = gpd.GeoDataFrame({
        "footprint_id": np.arange(n_footprints), "sol": rng.integers(500, 1000, n_footprints),
        "pose_id": np.arange(n_footprints), "ltst_start_h": rng.uniform(5, 6, n_footprints),
        "ltst_end_h": rng.uniform(13, 14, n_footprints), "terrain_class": rng.integers(1, 7, n_footprints),
        "ti": rng.uniform(20, 700, n_footprints), "albedo": rng.uniform(0.1, 0.3, n_footprints),
        "ti_low": rng.uniform(10, 20, n_footprints), "ti_high": rng.uniform(700, 800, n_footprints),
        "rms_k": rng.uniform(0.2, 2.0, n_footprints)},
        geometry=shapely.buffer(shapely.points(cx, cy), 5.0, quad_segs=8), crs=SCENE_CRS)
    fp.loc[3, "ti"] = np.nan  # a failed fit
    write_vector(fp, run_dir / "footprints.gpkg", layer="gts_footprints")
    n_drives = 30
    x0, y0 = rng.uniform(-half * 0.7, half * 0.7, (2, n_drives))
    drives = gpd.GeoDataFrame({
        "drive_id": np.arange(n_drives), "site": [SITES[i % 3] for i in range(n_drives)],
        "sol": rng.integers(500, 1000, n_drives), "slope_deg": rng.uniform(-5, 20, n_drives),
        "slip_pct": rng.uniform(-5, 90, n_drives), "length_m": rng.uniform(0.5, 20, n_drives),
        "heading_deg": rng.uniform(0, 360, n_drives), "wheels_on_sand": rng.integers(4, 7, n_drives),
        "terrain_class": np.ones(n_drives, int), "ti_gts": rng.uniform(50, 600, n_drives),
        "ti_themis": rng.uniform(200, 400, n_drives), "nearest_footprint_id": rng.integers(0, n_footprints, n_drives),
        "nearest_distance_m": rng.uniform(0, 30, n_drives)},
        geometry=shapely.linestrings(np.stack([np.c_[x0, y0], np.c_[x0 + 3, y0 + 4]], axis=1)), crs=SCENE_CRS)
    # matched footprint ids as matching makes them: float, NaN where no footprint was near
    drives["gts_footprint_id"] = np.where(np.arange(n_drives) % 5 == 4, np.nan, drives["nearest_footprint_id"])
    write_vector(drives, run_dir / "drives_matched.gpkg", layer="drives")
    # the scene's drives: the run's 30 and N_LEFT_OUT that matching left out (not in sand, say)
    left = drives.iloc[:N_LEFT_OUT].assign(drive_id=np.arange(n_drives, n_drives + N_LEFT_OUT), terrain_class=3)
    left = left.set_geometry(left.geometry.translate(1.0, 1.0))
    base = pd.concat([drives, left], ignore_index=True)[["drive_id", "site", "sol", "slope_deg", "slip_pct", "length_m",
                                                         "heading_deg", "wheels_on_sand", "terrain_class", "geometry"]]
    write_vector(gpd.GeoDataFrame(base, geometry="geometry", crs=SCENE_CRS).iloc[::-1], scene_dir / "drives.gpkg",
                 layer="drives")
    risk = np.stack([rng.uniform(0, 100, (size, size)), rng.uniform(0, 20, (size, size)),
                     rng.uniform(0, 1, (size, size)), rng.integers(0, 2, (size, size)),
                     np.zeros((size, size))]).astype(np.float32)
    risk[:, :20, :20] = -9999.0
    risk[4, -100:, -100:] = 3.0
    write_raster(run_dir / "riskmap_worst.tif", risk, transform=tr, crs=SCENE_CRS, nodata=-9999.0, plugin="slip_risk",
                 descriptions=list(RISK_BANDS))
    drives.drop(columns="geometry").rename(columns={})[["site", "sol", "slope_deg", "slip_pct", "ti_gts", "ti_themis",
                                                        "length_m", "nearest_distance_m"]].to_csv(
        run_dir / "training_table.csv", index=False)
    (run_dir / "models").mkdir(exist_ok=True)
    model = {"n_experts": 2, "degree": 3, "ridge": 1e-3, "gate": {"threshold_ti": 217.5},
             "coef": [[0, 1, 2], [0, 3, 4]]}
    (run_dir / "models" / "two_expert_gts.json").write_text(json.dumps(model))
    record(run_dir, scene=str(scene_dir.resolve()),
           layers={"gts_footprints": {"plugin": "gts_footprints", "path": "footprints.gpkg"},
                   "drives": {"plugin": "drives", "path": "drives_matched.gpkg"},
                   "riskmap": {"plugin": "slip_risk", "path": "riskmap_worst.tif"}},
           models={"two_expert_gts": "models/two_expert_gts.json"}, default_model="two_expert_gts",
           files={"training_table": "training_table.csv"}, timings_s={"demo": 1.0})
    return run_dir


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    return make_run(tmp_path_factory.mktemp("export_run"))


@pytest.fixture(scope="module")
def small_run(tmp_path_factory) -> Path:
    return make_run(tmp_path_factory.mktemp("small_run"), size=200, n_footprints=10)


@pytest.fixture(scope="module")
def exported(run_dir: Path, tmp_path_factory):
    out = tmp_path_factory.mktemp("export_out")
    # overviews for every raster of more than one tile (by default only above OVERVIEW_MIN_SIZE)
    result = export_run(run_dir, out / "run.gpkg", geotiff_dir=out / "tif", geojson_dir=out / "web",
                        overview_min_size=0)
    return result


def _gpkg_raster(path: Path, table: str):
    return rasterio.open(f"GPKG:{path}:{table}")


# ----------------------------------------------------------------------------------------
# Table names and layout
# ----------------------------------------------------------------------------------------
def test_table_names_are_sql_safe():
    assert table_name("Risk map", "Expected slip (%)") == "risk_map_expected_slip"
    assert table_name("riskmap", None, 2) == "riskmap_band2"
    assert table_name("gpkg_x") == "t_gpkg_x"
    assert table_name("layer_styles") == "t_layer_styles"


def test_geopackage_has_every_table(exported):
    names = set(pyogrio.list_layers(exported.path)[:, 0])
    vectors = {"traverse", "poses", "gts_footprints", "drives", SITES_TABLE, TRAINING_TABLE, LAYER_STYLES_TABLE}
    assert vectors <= names
    with sqlite3.connect(exported.path) as con:
        contents = dict(con.execute("SELECT table_name, data_type FROM gpkg_contents").fetchall())
    rasters = {"dtm", "themis_ti", "terrain_classes", *(f"riskmap_{b}" for b in RISK_BANDS)}
    assert {t: contents[t] for t in rasters} == {t: "2d-gridded-coverage" for t in rasters}
    assert contents["drives"] == "features" and contents[TRAINING_TABLE] == "attributes"
    assert contents[LAYER_STYLES_TABLE] == "attributes"
    assert set(exported.names) == (vectors - {LAYER_STYLES_TABLE}) | rasters


def test_integrity_check_ok(exported):
    with sqlite3.connect(exported.path) as con:
        assert con.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
        assert con.execute("PRAGMA foreign_key_check").fetchall() == []
        assert con.execute("PRAGMA application_id").fetchone()[0] == 0x47504B47  # "GPKG"


# ----------------------------------------------------------------------------------------
# Round trips
# ----------------------------------------------------------------------------------------
def _assert_frames_equal(got, want):
    want = want.reset_index(drop=True)
    got = got.reset_index(drop=True)
    assert len(got) == len(want)
    for col in want.columns:
        if col == want.geometry.name if hasattr(want, "geometry") else False:
            continue
        a, b = got[col].to_numpy(), want[col].to_numpy()
        if a.dtype.kind in "fiu" and b.dtype.kind in "fiu":
            np.testing.assert_array_equal(a.astype(float), b.astype(float), err_msg=col)
        else:
            assert list(a) == list(b), col


def test_vector_layers_round_trip(exported, run_dir):
    scene = Run.open(run_dir).scene()
    for name in ("traverse", "poses", "gts_footprints", "drives"):
        want = scene[name].data
        got = pyogrio.read_dataframe(exported.path, layer=name)
        if name == "drives":  # the run's drives, among all the scene's (test_every_drive_is_exported)
            got = got[got["in_run_layer"] == 1].sort_values("drive_id").drop(columns="in_run_layer")
            want = want.sort_values("drive_id")
        assert same_crs(got.crs, want.crs), name
        assert same_crs(got.crs, SCENE_CRS), name
        _assert_frames_equal(got, want)
        assert shapely.equals_exact(got.geometry.values, want.geometry.values, tolerance=0).all(), name
        if name == "traverse":
            assert shapely.has_z(got.geometry.values).all()


def test_every_drive_is_exported_with_nulls_where_not_matched(exported, run_dir):
    got = pyogrio.read_dataframe(exported.path, layer="drives")
    scene_drives = pyogrio.read_dataframe(run_dir.parent / "scene" / "drives.gpkg")
    assert len(got) == len(scene_drives) == 30 + N_LEFT_OUT
    assert list(got["drive_id"]) == list(scene_drives["drive_id"])  # the scene's order
    left = got["in_run_layer"] == 0
    assert int(left.sum()) == N_LEFT_OUT and set(got.loc[left, "drive_id"]) == set(range(30, 30 + N_LEFT_OUT))
    for col in ("ti_gts", "ti_themis", "gts_footprint_id", "nearest_distance_m"):
        assert got.loc[left, col].isna().all(), col
        assert got.loc[~left, col].notna().any(), col
    # the scene's own columns are there for every drive
    assert got["slip_pct"].notna().all() and got["terrain_class"].notna().all()
    assert (got.loc[left, "terrain_class"] == 3).all()


def test_ids_are_integers_so_joins_match(exported):
    with sqlite3.connect(exported.path) as con:
        types = {(t, r[1]): r[2] for t in ("drives", "gts_footprints", "poses", TRAINING_TABLE)
                 for r in con.execute(f'PRAGMA table_info("{t}")')}
        keyed = con.execute("SELECT count(*) FROM drives WHERE gts_footprint_id IS NOT NULL").fetchone()[0]
        joined = con.execute("SELECT count(*) FROM drives d JOIN gts_footprints f "
                             "ON d.gts_footprint_id = f.footprint_id").fetchone()[0]
        stored = {r[0] for r in con.execute("SELECT DISTINCT typeof(gts_footprint_id) FROM drives")}
    ids = {k: v for k, v in types.items() if k[1] == "id" or k[1].endswith("_id")}
    assert ids and set(ids.values()) == {"INTEGER"}, ids
    assert stored == {"integer", "null"}
    assert keyed == joined == 24  # every matched drive finds its footprint (6 of 30 unmatched)


def test_drives_carry_matched_ti_and_distances(exported):
    got = pyogrio.read_dataframe(exported.path, layer="drives")
    for col in ("slope_deg", "slip_pct", "site", "ti_gts", "ti_themis", "nearest_distance_m", "nearest_footprint_id"):
        assert col in got.columns
    fp = pyogrio.read_dataframe(exported.path, layer="gts_footprints")
    for col in ("ti", "ti_low", "ti_high", "albedo", "rms_k", "sol", "ltst_start_h", "ltst_end_h"):
        assert col in fp.columns
    assert np.isnan(fp.loc[3, "ti"])  # a failed fit stays missing


def test_rasters_round_trip_with_nodata_and_crs(exported, run_dir):
    scene = Run.open(run_dir).scene()
    cases = [("dtm", "dtm", 1), ("themis_ti", "themis_ti", 1), ("terrain_classes", "terrain_classes", 1)]
    cases += [(f"riskmap_{b}", "riskmap", i) for i, b in enumerate(RISK_BANDS, start=1)]
    for table, lname, band in cases:
        layer = scene[lname]
        with _gpkg_raster(exported.path, table) as ds, layer.dataset() as src:
            assert (ds.width, ds.height, ds.count) == (src.width, src.height, 1), table
            assert ds.transform.almost_equals(src.transform), table
            assert same_crs(ds.crs.to_wkt(), src.crs.to_wkt()), table
            assert np.float32(ds.nodata) == np.float32(src.nodata), table
            got, want = ds.read(1, masked=True), src.read(band, masked=True)
            np.testing.assert_array_equal(np.ma.getmaskarray(got), np.ma.getmaskarray(want), err_msg=table)
            np.testing.assert_array_equal(got.filled(0).astype(np.float64), want.filled(0).astype(np.float64),
                                          err_msg=table)
            assert ds.units[0] == (layer.units or None) or ds.units[0] == layer.units
        # the same through the layer protocol
        np.testing.assert_array_equal(_read_gpkg_as_float(exported.path, table), layer.read(band=band))


def _read_gpkg_as_float(path, table):
    with _gpkg_raster(path, table) as ds:
        return np.ma.filled(ds.read(1, masked=True).astype(np.float64), np.nan)


def test_coverages_are_float_tiff_and_uint16_png(exported):
    with sqlite3.connect(exported.path) as con:
        rows = dict(con.execute("SELECT tile_matrix_set_name, datatype FROM gpkg_2d_gridded_coverage_ancillary"))
        assert rows["dtm"] == "float" and rows["terrain_classes"] == "integer"
        tiff = con.execute('SELECT substr(tile_data, 1, 4) FROM "dtm" LIMIT 1').fetchone()[0]
        png = con.execute('SELECT substr(tile_data, 1, 4) FROM "terrain_classes" LIMIT 1').fetchone()[0]
        assert tiff in (b"II*\x00", b"MM\x00*") and png == b"\x89PNG"
        enc = con.execute("SELECT DISTINCT grid_cell_encoding FROM gpkg_2d_gridded_coverage_ancillary").fetchall()
        assert enc == [("grid-value-is-area",)]
    with _gpkg_raster(exported.path, "terrain_classes") as ds:
        assert ds.dtypes[0] == "uint16" and ds.nodata == 255
    with _gpkg_raster(exported.path, "dtm") as ds:
        assert ds.dtypes[0] == "float32"


def test_tile_statistics_exclude_nodata(exported):
    with sqlite3.connect(exported.path) as con:
        lo = con.execute("SELECT min(t.min) FROM gpkg_2d_gridded_tile_ancillary t "
                         "WHERE tpudt_name = 'dtm'").fetchone()[0]
        hi = con.execute("SELECT max(t.max) FROM gpkg_2d_gridded_tile_ancillary t "
                         "WHERE tpudt_name = 'themis_ti'").fetchone()[0]
    assert -5000 < lo < -4000  # the DTM's nodata (-3.4e38) is not a minimum
    assert 50 <= hi <= 600


def test_overviews_built(exported, run_dir, tmp_path):
    # by default only for rasters larger than OVERVIEW_MIN_SIZE cells on a side
    export_layers({"dtm": Run.open(run_dir).scene()["dtm"]}, tmp_path / "small.gpkg")
    with _gpkg_raster(tmp_path / "small.gpkg", "dtm") as ds:
        assert ds.overviews(1) == []
    with _gpkg_raster(exported.path, "dtm") as ds:
        assert ds.overviews(1) == [2]
        small = ds.read(1, out_shape=(ds.height // 2, ds.width // 2), masked=True)
        assert -4600 < small.min() and small.max() < -4400


def _block_means(a: np.ndarray, f: int) -> np.ndarray:
    """Mean of the valid (non-NaN) cells of each f x f block, NaN where none (the raster's
    last blocks partial)."""
    h, w = -(-a.shape[0] // f), -(-a.shape[1] // f)
    pad = np.full((h * f, w * f), np.nan)
    pad[:a.shape[0], :a.shape[1]] = a
    blocks = pad.reshape(h, f, w, f)
    n = np.isfinite(blocks).sum(axis=(1, 3))
    with np.errstate(invalid="ignore"):
        return np.where(n > 0, np.nansum(blocks, axis=(1, 3)) / np.maximum(n, 1), np.nan)


def test_overviews_written_with_the_tiles_are_block_means_and_centre_cells(tmp_path):
    """Overview levels are built as the strips stream: over several strips of rows (f = 4:
    1,024 rows), across column chunks (4,500 columns), with nodata and a partial last tile."""
    from gisslip.layer import open_layer

    rng = np.random.default_rng(3)
    h, w = 1300, 4500
    dtm = (-4500 + np.cumsum(rng.normal(0, 0.05, (h, w)), axis=1)).astype(np.float32)
    dtm[rng.random((h, w)) < 0.2] = np.nan
    dtm[:300, :700] = np.nan  # blocks and whole tiles of nodata
    classes = rng.integers(1, 7, (h, w)).astype(np.uint8)
    tf = from_origin(-2000.0, 1000.0, 1.0, 1.0)
    write_raster(tmp_path / "dtm.tif", dtm, transform=tf, crs=SCENE_CRS, nodata=np.nan)
    write_raster(tmp_path / "classes.tif", classes, transform=tf, crs=SCENE_CRS, nodata=0)
    layers = {"dtm": open_layer(tmp_path / "dtm.tif", plugin="hirise_dtm"),
              "classes": open_layer(tmp_path / "classes.tif", plugin="terrain_classes")}
    out = tmp_path / "ov.gpkg"
    export_layers(layers, out, overview_min_size=0)
    with _gpkg_raster(out, "dtm") as ds:
        assert ds.overviews(1) == [2, 4, 8, 16]
        assert np.array_equal(ds.read(1, masked=True).filled(np.nan), dtm, equal_nan=True)
    # each level as GDAL reads it (GDAL shows the last partial row or column of a level, or not)
    for level, f in enumerate((2, 4, 8, 16)):
        with rasterio.open(f"GPKG:{out}:dtm", overview_level=level) as ds:
            got = ds.read(1, masked=True).filled(np.nan)
        want = _block_means(dtm.astype(np.float64), f)[:got.shape[0], :got.shape[1]]
        assert got.shape[0] >= h // f and got.shape[1] >= w // f
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-3)
    for level, f in ((0, 2), (2, 8)):
        with rasterio.open(f"GPKG:{out}:classes", overview_level=level) as ds:
            got = ds.read(1)
        ri = np.minimum(np.arange(got.shape[0]) * f + f // 2, h - 1)
        ci = np.minimum(np.arange(got.shape[1]) * f + f // 2, w - 1)
        np.testing.assert_array_equal(got, classes[ri[:, None], ci[None, :]])
    with sqlite3.connect(out) as con:  # every overview tile has its statistics row, ids unique
        n_tiles = con.execute("SELECT count(*) FROM dtm").fetchone()[0]
        n_stats = con.execute("SELECT count(*) FROM gpkg_2d_gridded_tile_ancillary "
                              "WHERE tpudt_name = 'dtm'").fetchone()[0]
        assert n_tiles == n_stats > 6 * 18


def test_overview_averages_keep_the_mantissa_bits_their_cells_use(tmp_path):
    """A float band stored to 12 mantissa bits (a risk map with uncertainty) has averages of 12
    bits too (their last bits were noise that LZW could not shrink), within that rounding of
    the block means; a band of every bit (the DTM of the test above) keeps every bit."""
    from gisslip.floatbits import keep_mantissa_bits, mantissa_bits_used
    from gisslip.layer import open_layer

    rng = np.random.default_rng(4)
    h, w = 1100, 1300
    slip = rng.uniform(0.0, 60.0, (h, w)).astype(np.float32)
    keep_mantissa_bits(slip, 12)
    slip[:40, :50] = np.nan
    write_raster(tmp_path / "slip.tif", slip, transform=from_origin(-2000.0, 1000.0, 1.0, 1.0), crs=SCENE_CRS,
                 nodata=np.nan)
    out = tmp_path / "slip.gpkg"
    export_layers({"slip": open_layer(tmp_path / "slip.tif", plugin="hirise_dtm")}, out, overview_min_size=0)
    for level, f in enumerate((2, 4)):
        with rasterio.open(f"GPKG:{out}:slip", overview_level=level) as ds:
            got = ds.read(1, masked=True).filled(np.nan)
        want = _block_means(slip.astype(np.float64), f)[:got.shape[0], :got.shape[1]]
        np.testing.assert_allclose(got, want, rtol=2.0 ** -12, atol=1e-3)
        assert mantissa_bits_used(got) <= 12 < mantissa_bits_used(want.astype(np.float32))
    with rasterio.open(f"GPKG:{out}:slip") as ds:  # the full resolution as it was
        np.testing.assert_array_equal(ds.read(1, masked=True).filled(np.nan), slip)


def test_crs_stored_as_wkt2_with_extension(exported):
    with sqlite3.connect(exported.path) as con:
        ext = con.execute("SELECT column_name FROM gpkg_extensions WHERE table_name = 'gpkg_spatial_ref_sys' "
                          "AND extension_name LIKE 'gpkg_crs_wkt%'").fetchall()
        assert ("definition_12_063",) in ext
        rows = con.execute("SELECT srs_id, definition, definition_12_063 FROM gpkg_spatial_ref_sys "
                           "WHERE srs_id IN (SELECT srs_id FROM gpkg_geometry_columns UNION "
                           "SELECT srs_id FROM gpkg_tile_matrix_set)").fetchall()
    assert rows
    for _, wkt1, wkt2 in rows:
        assert wkt2.startswith(("PROJCRS", "GEOGCRS")) and "Mars" in wkt2
        assert same_crs(wkt2, SCENE_CRS) and same_crs(wkt1, SCENE_CRS)


def test_iau_authority_kept_in_spatial_ref_sys(tmp_path):
    from gisslip.crs import DEFAULT_PROJECTED

    frame = gpd.GeoDataFrame({"drive_id": [1], "site": ["a"], "sol": [1], "slope_deg": [1.0], "slip_pct": [2.0],
                              "length_m": [1.0], "heading_deg": [0.0]},
                             geometry=[shapely.LineString([(0, 0), (1, 1)])], crs=DEFAULT_PROJECTED)
    write_vector(frame, tmp_path / "drives.gpkg", layer="drives")
    layer = get_plugin("drives").open(tmp_path / "drives.gpkg")
    out = export_layers([layer], tmp_path / "x.gpkg").path
    with sqlite3.connect(out) as con:
        org, code, wkt2 = con.execute("SELECT organization, organization_coordsys_id, definition_12_063 FROM "
                                      "gpkg_spatial_ref_sys s JOIN gpkg_contents c ON s.srs_id = c.srs_id "
                                      "WHERE c.table_name = 'drives'").fetchone()
    assert org.upper().startswith("IAU") and code == 49910 and 'ID["IAU",49910]' in wkt2
    got = pyogrio.read_dataframe(out, layer="drives")
    assert same_crs(got.crs, DEFAULT_PROJECTED)


def test_sites_summary_table(exported):
    sites = pyogrio.read_dataframe(exported.path, layer=SITES_TABLE)
    assert sorted(sites["site"]) == sorted(SITES)
    assert sites["n_drives"].sum() == 30
    for col in ("sol_first", "sol_last", "slope_deg_max", "slip_pct_max", "ti_gts_median", "ti_themis_median"):
        assert col in sites.columns
    assert sites.geometry.geom_type.eq("Point").all() and same_crs(sites.crs, SCENE_CRS)
    training = pyogrio.read_dataframe(exported.path, layer=TRAINING_TABLE)
    assert len(training) == 30 and "ti_gts" in training.columns


def test_sites_summary_values():
    table = pd.DataFrame({"site": ["a", "a", "b"], "sol": [3, 5, 9], "slope_deg": [1.0, 4.0, 2.0],
                          "slip_pct": [10.0, 30.0, 5.0], "ti_gts": [100.0, 300.0, 50.0]})
    s = sites_summary(table).set_index("site")
    assert s.loc["a", "n_drives"] == 2 and s.loc["a", "sol_first"] == 3 and s.loc["a", "sol_last"] == 5
    assert s.loc["a", "slope_deg_max"] == 4.0 and s.loc["a", "slip_pct_mean"] == 20.0
    assert s.loc["a", "ti_gts_median"] == 200.0 and s.loc["b", "n_drives"] == 1


# ----------------------------------------------------------------------------------------
# layer_styles and metadata
# ----------------------------------------------------------------------------------------
LAYER_STYLES_COLUMNS = ["id", "f_table_catalog", "f_table_schema", "f_table_name", "f_geometry_column", "styleName",
                        "styleQML", "styleSLD", "useAsDefault", "description", "owner", "ui", "update_time"]


def test_layer_styles_table_is_valid(exported):
    with sqlite3.connect(exported.path) as con:
        cols = [r[1] for r in con.execute(f"PRAGMA table_info({LAYER_STYLES_TABLE})")]
        assert cols == LAYER_STYLES_COLUMNS
        rows = con.execute(f"SELECT f_table_name, f_geometry_column, styleQML, styleSLD, useAsDefault "
                           f"FROM {LAYER_STYLES_TABLE}").fetchall()
        tables = {r[0] for r in con.execute("SELECT table_name FROM gpkg_contents")}
        geom_cols = dict(con.execute("SELECT table_name, column_name FROM gpkg_geometry_columns"))
    styled = {r[0] for r in rows}
    assert styled == {t.name for t in exported.tables if t.data_type != "attributes"}
    for name, geom, qml, sld, default in rows:
        assert name in tables and default == 1
        assert geom == geom_cols.get(name, "")
        root = ET.fromstring(qml.split("\n", 1)[1])  # after the DOCTYPE line
        assert root.tag == "qgis"
        assert ET.fromstring(sld.encode()).tag.endswith("StyledLayerDescriptor")
    qml = {r[0]: ET.fromstring(r[2].split("\n", 1)[1]) for r in rows}
    drives = qml["drives"].find("renderer-v2")
    assert drives.get("type") == "graduatedSymbol" and drives.get("attr") == "slip_pct"
    assert len(drives.findall("ranges/range")) == 8
    fp = qml["gts_footprints"].find("renderer-v2")
    assert fp.get("type") == "graduatedSymbol" and fp.get("attr") == "ti"
    classes = qml["terrain_classes"].find("pipe/rasterrenderer")
    assert classes.get("type") == "paletted"
    assert [e.get("label") for e in classes.findall("colorPalette/paletteEntry")][0] == "sand"
    for t in ("dtm", "themis_ti", "riskmap_expected_slip_pct", "riskmap_flags"):
        r = qml[t].find("pipe/rasterrenderer")
        assert r.get("type") == "singlebandpseudocolor", t
        items = r.findall("rastershader/colorrampshader/item")
        assert 16 <= len(items) <= 18, t
        # the legend ends at the data's true range, beyond the percentile stretch
        with _gpkg_raster(exported.path, t) as ds:
            v = ds.read(1, masked=True).compressed()
        assert float(items[0].get("value")) == pytest.approx(v.min(), rel=1e-6), t
        assert float(items[-1].get("value")) == pytest.approx(v.max(), rel=1e-6), t
    assert qml["traverse"].find("renderer-v2").get("type") == "singleSymbol"


def test_graduated_classes_cover_every_feature():
    frame = gpd.GeoDataFrame({"slip_pct": [-5.0, 50.0, 120.0]},
                             geometry=[shapely.LineString([(0, 0), (1, 1)])] * 3, crs=SCENE_CRS)
    style = get_plugin("drives").default_style
    root = ET.fromstring(vector_qml(style, frame).split("\n", 1)[1])
    ranges = root.findall("renderer-v2/ranges/range")
    assert float(ranges[0].get("lower")) <= -5.0 and float(ranges[-1].get("upper")) >= 120.0
    # log-spaced classes for thermal inertia
    fp_style = get_plugin("gts_footprints").default_style
    poly = gpd.GeoDataFrame({"ti": [20.0, 700.0]}, geometry=[shapely.box(0, 0, 1, 1)] * 2, crs=SCENE_CRS)
    r = ET.fromstring(vector_qml(fp_style, poly).split("\n", 1)[1]).findall("renderer-v2/ranges/range")
    uppers = np.array([float(x.get("upper")) for x in r[:-1]])
    ratios = uppers[1:] / uppers[:-1]
    np.testing.assert_allclose(ratios, ratios[0], rtol=1e-9)


def test_raster_qml_uses_style_colours():
    style = Style(label="x", colormap="viridis", vmin=0.0, vmax=1.0)
    root = ET.fromstring(raster_qml(style).split("\n", 1)[1])
    items = root.findall("pipe/rasterrenderer/rastershader/colorrampshader/item")
    first = style.colorize(np.array([0.0]))[0]
    assert items[0].get("color") == "#{:02x}{:02x}{:02x}".format(*first[:3])


def test_metadata_records(exported, run_dir):
    with sqlite3.connect(exported.path) as con:
        md = con.execute("SELECT id, md_scope, md_standard_uri, mime_type, metadata FROM gpkg_metadata").fetchall()
        refs = con.execute("SELECT reference_scope, table_name, column_name, row_id_value, md_file_id, md_parent_id "
                           "FROM gpkg_metadata_reference").fetchall()
        ext = {r[0] for r in con.execute("SELECT table_name FROM gpkg_extensions WHERE extension_name='gpkg_metadata'")}
        tables = {r[0] for r in con.execute("SELECT table_name FROM gpkg_contents")}
    assert ext == {"gpkg_metadata", "gpkg_metadata_reference"}
    by_id = {r[0]: r for r in md}
    assert all(r[1] == "dataset" and r[3] == "application/json" for r in md)
    run_refs = [r for r in refs if r[0] == "geopackage"]
    assert len(run_refs) == 1 and run_refs[0][1] is None
    run_md = by_id[run_refs[0][4]]
    assert run_md[2] == RUN_METADATA_URI
    doc = json.loads(run_md[4])
    from gisslip import __version__

    assert doc["gisslip_version"] == __version__
    assert doc["models"]["two_expert_gts"]["gate"]["threshold_ti"] == 217.5
    assert doc["default_model"] == "two_expert_gts"
    assert doc["inputs"]["layer/dtm"]["sha256"] == sha256_file(Path(doc["inputs"]["layer/dtm"]["path"]))
    assert doc["inputs"]["model/two_expert_gts"]["sha256"] == sha256_file(run_dir / "models" / "two_expert_gts.json")
    assert doc["inputs"]["file/training_table"]["sha256"] == hashlib.sha256(
        (run_dir / "training_table.csv").read_bytes()).hexdigest()
    # run.json is rewritten after the export (it records the export): embedded, not hashed
    assert "run/run.json" not in doc["inputs"] and "scene/manifest" in doc["inputs"]
    assert doc["run"]["index"]["layers"]["drives"]["path"] == "drives_matched.gpkg"
    assert doc["inputs"]["layer/drives/scene"]["path"].endswith("drives.gpkg")
    table_refs = [r for r in refs if r[0] == "table"]
    assert {r[1] for r in table_refs} == {t.name for t in exported.tables}
    for _scope, table, column, row, file_id, parent in table_refs:
        assert table in tables and column is None and row is None
        assert parent == run_refs[0][4] and by_id[file_id][2] == TABLE_METADATA_URI
        rec = json.loads(by_id[file_id][4])
        assert rec["table"]["name"] == table and "style" in rec
    flags = next(json.loads(by_id[r[4]][4]) for r in table_refs if r[1] == "riskmap_flags")
    assert flags["band"] == 5 and flags["band_description"] == "flags" and flags["nodata"] == -9999.0


def test_run_json_records_the_geopackage(small_run):
    run_dir = small_run
    out = run_dir / DEFAULT_GPKG_NAME
    export_run(run_dir, overviews=False)
    assert out.exists()
    index = json.loads((run_dir / "run.json").read_text())
    assert index["files"]["geopackage"] == DEFAULT_GPKG_NAME
    # the index still opens, and a second export skips the GeoPackage as an input
    result = export_run(run_dir, overviews=False)
    with sqlite3.connect(result.path) as con:
        doc = json.loads(con.execute("SELECT metadata FROM gpkg_metadata WHERE md_standard_uri = ?",
                                     (RUN_METADATA_URI,)).fetchone()[0])
    assert "file/geopackage" not in doc["inputs"]
    # every hash names the file as it is after the export (which rewrote run.json)
    record(run_dir, summary={"after": "the export"})  # as the demo does after its export step
    hashed = {k: v for k, v in doc["inputs"].items() if "sha256" in v}
    assert len(hashed) >= 8
    for key, entry in hashed.items():
        assert sha256_file(entry["path"]) == entry["sha256"], key
    out.unlink()


# ----------------------------------------------------------------------------------------
# GeoTIFF / COG and GeoJSON
# ----------------------------------------------------------------------------------------
def test_cog_round_trip(exported, run_dir):
    scene = Run.open(run_dir).scene()
    tif = {p.stem: p for p in exported.files if p.suffix == ".tif"}
    assert set(tif) == {"dtm", "themis_ti", "terrain_classes", "riskmap"}
    for name, path in tif.items():
        layer = scene[name]
        with rasterio.open(path) as ds, layer.dataset() as src:
            assert ds.driver == "GTiff" and ds.profile.get("tiled")
            assert ds.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") == "COG"
            assert ds.count == src.count and ds.dtypes == src.dtypes
            assert same_crs(ds.crs.to_wkt(), src.crs.to_wkt()) and ds.transform.almost_equals(src.transform)
            assert ds.nodata == src.nodata and ds.descriptions == src.descriptions
            np.testing.assert_array_equal(ds.read(), src.read())
        assert path.with_suffix(".qml").exists()
        ET.fromstring(path.with_suffix(".qml").read_text().split("\n", 1)[1])
    # the DTM's QML stretches over its own few metres, not Mars' -9000..22000 m
    shader = ET.fromstring(tif["dtm"].with_suffix(".qml").read_text().split("\n", 1)[1]).find(
        "pipe/rasterrenderer/rastershader/colorrampshader")
    z = scene["dtm"].read()
    z = z[np.isfinite(z)]
    assert z.min() <= float(shader.get("minimumValue")) < float(shader.get("maximumValue")) <= z.max()
    # the COG is recognised by its plugin again
    assert get_plugin("slip_risk").sniff(tif["riskmap"])


def test_geojson_is_mars_lonlat_with_crs_member(exported, run_dir):
    scene = Run.open(run_dir).scene()
    web = {p.name: p for p in exported.files if p.suffix == ".geojson"}
    for name in ("traverse", "poses", "gts_footprints", "drives", ):
        path = web[f"{name}.geojson"]
        doc = json.loads(path.read_text())
        assert doc["crs"]["properties"]["name"].endswith("::49900")
        got = pyogrio.read_dataframe(path)
        assert same_crs(got.crs, GEOGRAPHIC)
        want = pyogrio.read_dataframe(exported.path, layer=name).to_crs(GEOGRAPHIC)  # what the GeoPackage holds
        assert len(got) == len(want)
        np.testing.assert_allclose(shapely.get_coordinates(got.geometry.values),
                                   shapely.get_coordinates(want.geometry.values), atol=1e-9)
        # and the layer plugin opens it back as Mars (poses into their projected CRS, x and y from the points)
        layer = get_plugin(scene[name].plugin).open(path)
        if name == "poses":
            assert same_crs(layer.crs, DEFAULT_PROJECTED)
            back = want.to_crs(DEFAULT_PROJECTED)
            np.testing.assert_allclose(layer.data[["x", "y"]].to_numpy(), shapely.get_coordinates(back.geometry.values),
                                       atol=1e-3)  # the GeoJSON's lon/lat digits: a millimetre
        else:
            assert same_crs(layer.crs, GEOGRAPHIC)


def test_enhanced_geojson_for_lines(exported, run_dir):
    scene = Run.open(run_dir).scene()
    web = {p.name: p for p in exported.files}
    assert "traverse.enhanced.geojson" in web and "drives.enhanced.geojson" in web
    assert "poses.enhanced.geojson" not in web and "gts_footprints.enhanced.geojson" not in web
    doc = json.loads(web["traverse.enhanced.geojson"].read_text())
    names = doc["coord_properties"]
    assert names[:4] == ["longitude", "latitude", "elevation", "index"]
    assert "dtm" in names and "themis_ti" in names
    positions = [p for f in doc["features"] for p in f["geometry"]["coordinates"]]
    assert all(len(p) == len(names) for p in positions)
    assert [p[3] for p in positions] == list(range(len(positions)))
    # the DTM value under the first vertex, as the layer samples it
    x, y = shapely.get_coordinates(scene["traverse"].data.geometry.values)[0]
    lon, lat = to_lonlat(x, y, SCENE_CRS)
    assert positions[0][:2] == pytest.approx([float(lon), float(lat)], abs=1e-9)
    expect = scene["dtm"].sample(np.array([[x, y]]))[0]
    assert positions[0][names.index("dtm")] == pytest.approx(expect, abs=1e-3)


# ----------------------------------------------------------------------------------------
# Atomicity
# ----------------------------------------------------------------------------------------
def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_reexport_replaces_layers_cleanly(run_dir, tmp_path):
    layers = Run.open(run_dir).scene().layers
    out = tmp_path / "x.gpkg"
    export_layers({"drives": layers["drives"], "dtm": layers["dtm"]}, out, overviews=False)
    export_layers({"drives": layers["drives"], "poses": layers["poses"]}, out, overviews=False)
    names = set(pyogrio.list_layers(out)[:, 0])
    assert "poses" in names and "dtm" not in names
    with sqlite3.connect(out) as con:
        assert con.execute("SELECT count(*) FROM gpkg_contents WHERE table_name = 'dtm'").fetchone()[0] == 0
        assert con.execute("SELECT count(*) FROM layer_styles WHERE f_table_name = 'drives'").fetchone()[0] == 1
        assert con.execute("SELECT count(*) FROM gpkg_metadata_reference WHERE reference_scope='geopackage'"
                           ).fetchone()[0] == 1
        assert con.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    assert len(pyogrio.read_dataframe(out, layer="drives")) == 30
    assert [p.name for p in tmp_path.iterdir()] == ["x.gpkg"]


def test_failed_export_leaves_earlier_file_intact(run_dir, tmp_path):
    layers = Run.open(run_dir).scene().layers
    out = tmp_path / "x.gpkg"
    export_layers({"drives": layers["drives"]}, out, overviews=False)
    before = _sha(out)
    bad = gpd.GeoDataFrame({"v": [1]}, geometry=[shapely.Point(0, 0)], crs="EPSG:4326")  # Earth: refused midway
    with pytest.raises(InputError):
        export_layers({"drives": layers["drives"], "dtm": layers["dtm"]}, out, tables={"earth": bad})
    assert _sha(out) == before
    assert [p.name for p in tmp_path.iterdir()] == ["x.gpkg"]
    with pytest.raises(InputError, match="both map to table"):
        export_layers({"a b": layers["drives"], "a-b": layers["poses"]}, out)
    assert _sha(out) == before


_KILL_SCRIPT = """
import sys
from gisslip.export import export_run
export_run(sys.argv[1], sys.argv[2], record=False)
"""


@pytest.fixture(scope="module")
def big_run(tmp_path_factory) -> Path:
    return make_run(tmp_path_factory.mktemp("big_run"), size=1200, n_footprints=2000, seed=1)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_killed_export_leaves_earlier_file_byte_identical(big_run, tmp_path, sig):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    out = out_dir / "run.gpkg"
    out.write_bytes(b"an earlier export" * 1000)
    before = _sha(out)
    script = _KILL_SCRIPT if sig == signal.SIGKILL else (
        "import signal, sys\n"
        "def _stop(*a):\n    raise KeyboardInterrupt\n"
        "signal.signal(signal.SIGTERM, _stop)\n" + _KILL_SCRIPT)
    env = dict(os.environ, GISSLIP_PROGRESS="0")
    proc = subprocess.Popen([sys.executable, "-c", script, str(big_run), str(out)], stderr=subprocess.PIPE, env=env)
    temps: list[Path] = []

    def temporary_appeared() -> bool:
        temps[:] = [p for p in out_dir.iterdir() if ".part" in p.name]
        return bool(temps)

    # 0.3 s more: well inside the export, tables are being written
    signal_when(proc, temporary_appeared, sig, what="the export's temporary file", delay_s=0.3, timeout=60.0)
    assert _sha(out) == before
    left = sorted(p.name for p in out_dir.iterdir() if p != out)
    if sig == signal.SIGTERM:  # the process unwinds and removes its temporary
        assert left == []
    else:  # SIGKILL cannot be handled: the hidden, pid-tagged temporary is left ...
        assert left and all(n.startswith(".run.gpkg.") and f".{proc.pid}.part" in n for n in left)
        main = {t.name for t in temps if t.name.endswith(".part.gpkg")}  # journals come and go
        assert main <= set(left) and any(n.endswith(".part.gpkg") for n in left)
        # ... is never taken for the output, and the next export (or a clean) removes it
        removed = clean_stale_temporaries(out)
        assert sorted(p.name for p in removed) == left
        assert [p.name for p in out_dir.iterdir()] == ["run.gpkg"]


def test_next_export_cleans_stale_temporaries(run_dir, tmp_path):
    out = tmp_path / "x.gpkg"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)
    stale = tmp_path / f".x.gpkg.abc123.{pid}.part.gpkg"
    stale.write_bytes(b"half")
    (tmp_path / (stale.name + "-journal")).write_bytes(b"j")
    live = tmp_path / f".x.gpkg.def456.{os.getppid()}.part.gpkg"  # a running process: left alone
    live.write_bytes(b"busy")
    layers = Run.open(run_dir).scene().layers
    export_layers({"poses": layers["poses"]}, out)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["x.gpkg", live.name])


# ----------------------------------------------------------------------------------------
# Edge cases of the coverage encoding
# ----------------------------------------------------------------------------------------
def test_float_raster_without_nodata_and_zero_tiles(tmp_path):
    tr = from_origin(0, 600, 1, 1)
    a = np.zeros((600, 600), np.float32)
    a[300:, 300:] = 3.5
    a[10, 10] = np.nan
    write_raster(tmp_path / "risk.tif", a, transform=tr, crs=SCENE_CRS, plugin="slip_risk")
    b = np.full((600, 600), 0.0, np.float32)
    b[:100, :100] = -1.0
    write_raster(tmp_path / "risk2.tif", b, transform=tr, crs=SCENE_CRS, nodata=-1.0, plugin="slip_risk")
    layers = {n: get_plugin("slip_risk").open(tmp_path / f"{n}.tif") for n in ("risk", "risk2")}
    out = export_layers(layers, tmp_path / "r.gpkg").path
    for name in ("risk", "risk2"):
        with _gpkg_raster(out, name) as ds:
            got = ds.read(1, masked=True)
            assert ds.nodata == layers[name].nodata
            np.testing.assert_array_equal(np.ma.filled(got.astype(float), np.nan),
                                          layers[name].read())


def _stream_tiles(run_dir: Path, path: Path, workers: int) -> tuple[list, list]:
    """The risk map's five coverages written by ``workers`` threads: (tiles, tile statistics)."""
    from gisslip.export.coverages import create_table, new_coverage
    from gisslip.export.tiles import write_tiles

    layer = Run.open(run_dir).run_layers()["riskmap"]
    covs = [new_coverage(f"b{band}", layer, band, band - 1) for band in range(1, layer.count + 1)]
    for k, cov in enumerate(covs):
        create_table(path, cov, first=k == 0)
    cells: list[int] = []
    write_tiles(path, covs, progress=cells.append, workers=workers)
    assert sum(cells) == layer.count * layer.shape[0] * layer.shape[1]
    with sqlite3.connect(path) as con:
        tiles = [con.execute(f"SELECT id, zoom_level, tile_column, tile_row, tile_data FROM b{band} ORDER BY id")
                 .fetchall() for band in range(1, layer.count + 1)]
        stats = con.execute("SELECT tpudt_name, tpudt_id, min, max, mean, std_dev FROM gpkg_2d_gridded_tile_ancillary "
                            "ORDER BY tpudt_id").fetchall()
    return tiles, stats


def test_tile_stream_is_the_same_with_several_workers(run_dir, tmp_path):
    """Every band of a raster comes from one read of each strip, on whichever worker thread
    reads it; the tiles and their statistics do not depend on how many there are."""
    one = _stream_tiles(run_dir, tmp_path / "one.gpkg", workers=1)
    three = _stream_tiles(run_dir, tmp_path / "three.gpkg", workers=3)
    assert one == three
    tiles, stats = one
    assert [len(t) for t in tiles] == [9] * 5  # 600 x 600 cells: 3 x 3 tiles a band, none empty
    assert [t[0][0] for t in tiles] == [k * 2**32 + 1 for k in range(5)]  # each coverage's own id range
    with rasterio.open(run_dir / "riskmap_worst.tif") as src:
        band1 = np.ma.masked_equal(src.read(1), -9999.0)
    assert stats[0][:2] == ("b1", 1)
    np.testing.assert_allclose(stats[0][2:4], [band1[:256, :256].min(), band1[:256, :256].max()])


def test_export_rasters_plain_geotiff(run_dir, tmp_path):
    layers = Run.open(run_dir).scene().layers
    files = export_rasters({"terrain_classes": layers["terrain_classes"]}, tmp_path, cog=False)
    assert [p.name for p in files] == ["terrain_classes.tif", "terrain_classes.qml"]
    with rasterio.open(files[0]) as ds:
        assert ds.dtypes[0] == "uint8" and ds.nodata == 255
    assert sorted(p.name for p in tmp_path.iterdir()) == ["terrain_classes.qml", "terrain_classes.tif"]


def test_export_geojson_without_rasters(run_dir, tmp_path):
    layers = Run.open(run_dir).scene().layers
    # 2D drives and no DTM: no elevation to put third in a position, so no enhanced file
    files = export_geojson({"drives": layers["drives"]}, tmp_path)
    assert sorted(p.name for p in files) == ["drives.geojson", "drives.qml"]
    assert not shapely.has_z(pyogrio.read_dataframe(tmp_path / "drives.geojson").geometry.values).any()
    # the traverse has z: its elevation is its own
    export_geojson({"traverse": layers["traverse"]}, tmp_path)
    doc = json.loads((tmp_path / "traverse.enhanced.geojson").read_text())
    assert doc["coord_properties"] == ["longitude", "latitude", "elevation", "index"]
    z = shapely.get_coordinates(layers["traverse"].data.geometry.values, include_z=True)[:, 2]
    positions = [p for f in doc["features"] for p in f["geometry"]["coordinates"]]
    np.testing.assert_allclose([p[2] for p in positions], z, atol=1e-6)


# ----------------------------------------------------------------------------------------
# CLI
# ----------------------------------------------------------------------------------------
def test_cli_export(small_run, tmp_path, capsys):
    run_dir = small_run
    from gisslip.cli import main

    out = tmp_path / "cli.gpkg"
    code = main(["export", str(run_dir), "-o", str(out), "--geotiff", str(tmp_path / "tif"), "--no-overviews"])
    assert code == 0
    text = capsys.readouterr().out
    assert "cli.gpkg" in text and "drives" in text
    with _gpkg_raster(out, "dtm") as ds:
        assert ds.overviews(1) == []
    assert (tmp_path / "tif" / "dtm.tif").exists()


def test_cli_export_errors(tmp_path, capsys):
    from gisslip.cli import main

    assert main(["export", str(tmp_path), "-o", str(tmp_path / "x.gpkg")]) == 1
    assert "not a gisslip run folder" in capsys.readouterr().err
    assert main(["export", str(tmp_path), "-o", str(tmp_path / "x.tif")]) == 1
