"""Rasters in another Mars CRS than the scene's: read through a warped view; Earth refused;
GDAL's planetary formats (PDS3, PDS4, ISIS3) recognised by content."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import rasterio
from conftest import REPO
from rasterio.enums import Resampling
from rasterio.shutil import copy as rio_copy
from rasterio.vrt import WarpedVRT

from gisslip.crs import GEOGRAPHIC
from gisslip.errors import CRSError, InputError
from gisslip.layer import open_layer
from gisslip.scene import Scene, write_manifest

SAMPLE = REPO / "sample_data"


def _to_crs(src, dst, crs, resampling=Resampling.bilinear):
    with rasterio.open(src) as ds, WarpedVRT(ds, crs=crs, resampling=resampling) as vrt:
        rio_copy(vrt, dst, driver="GTiff")
        with rasterio.open(dst, "r+") as out:
            out.update_tags(**ds.tags())
    return dst


@pytest.fixture(scope="module")
def lonlat_scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("warped")
    shutil.copy(SAMPLE / "dtm.tif", d / "dtm.tif")
    _to_crs(SAMPLE / "themis_ti.tif", d / "themis_ll.tif", GEOGRAPHIC)
    _to_crs(SAMPLE / "terrain_classes.tif", d / "classes_ll.tif", GEOGRAPHIC, Resampling.nearest)
    write_manifest(d, {"dtm": {"plugin": "hirise_dtm", "path": "dtm.tif"},
                       "themis_ti": {"plugin": "themis_ti", "path": "themis_ll.tif", "resampling": "bilinear"},
                       "terrain_classes": {"plugin": "terrain_classes", "path": "classes_ll.tif"}}, name="warped")
    return d


def test_a_lonlat_themis_mosaic_is_read_in_the_scene_crs(lonlat_scene):
    scene = Scene.open(lonlat_scene)
    sample = Scene.open(SAMPLE)
    ti = scene["themis_ti"]
    assert ti.source_path == lonlat_scene / "themis_ll.tif" and ti.resampling == "bilinear"
    assert ti.crs == sample.crs
    rng = np.random.default_rng(0)
    xmin, ymin, xmax, ymax = sample["themis_ti"].bounds
    pts = np.column_stack([rng.uniform(xmin + 300, xmax - 300, 200), rng.uniform(ymin + 300, ymax - 300, 200)])
    a, b = scene.values_at("themis_ti", pts), sample.values_at("themis_ti", pts)
    ok = np.isfinite(a) & np.isfinite(b)
    assert ok.mean() > 0.95
    assert np.median(np.abs(a[ok] - b[ok])) < 15.0  # two bilinear warps of a 100 m grid
    cls = scene.values_at("terrain_classes", pts)
    assert set(np.unique(cls[np.isfinite(cls)])) <= set(np.unique(sample.values_at("terrain_classes", pts)))
    assert scene["terrain_classes"].resampling == "nearest"  # classes are not averaged


def test_the_warped_view_is_made_once_and_follows_its_source(lonlat_scene, tmp_path):
    first = Scene.open(lonlat_scene)["themis_ti"].path
    assert Scene.open(lonlat_scene)["themis_ti"].path == first
    again = tmp_path / "copy"
    shutil.copytree(lonlat_scene, again)
    with rasterio.open(again / "themis_ll.tif", "r+") as ds:
        ds.write(ds.read() + 1)
    assert Scene.open(again)["themis_ti"].path != first


def test_an_earth_crs_raster_is_still_refused(lonlat_scene, tmp_path):
    shutil.copy(SAMPLE / "dtm.tif", tmp_path / "dtm.tif")
    _to_crs(SAMPLE / "themis_ti.tif", tmp_path / "ti_earth.tif", GEOGRAPHIC)
    with rasterio.open(tmp_path / "ti_earth.tif", "r+") as ds:
        ds.crs = "EPSG:4326"
    write_manifest(tmp_path, {"dtm": {"plugin": "hirise_dtm", "path": "dtm.tif"},
                              "themis_ti": {"plugin": "themis_ti", "path": "ti_earth.tif"}})
    with pytest.raises(CRSError, match="ti_earth.tif"):
        Scene.open(tmp_path)


def test_a_bad_resampling_names_the_key(lonlat_scene, tmp_path):
    for name in ("dtm.tif", "themis_ll.tif"):
        shutil.copy(lonlat_scene / name, tmp_path / name)
    write_manifest(tmp_path, {"dtm": {"plugin": "hirise_dtm", "path": "dtm.tif"},
                              "themis_ti": {"plugin": "themis_ti", "path": "themis_ll.tif", "resampling": "magic"}})
    with pytest.raises(InputError, match="resampling.*magic"):
        Scene.open(tmp_path)


# ----------------------------------------------------------------------------------------
# Planetary raster formats, built with GDAL (PDS3 by hand: GDAL reads it but cannot write it)
# ----------------------------------------------------------------------------------------
def _pds3(path, z, transform, lon_0, lat_ts, nodata):
    """A detached-label PDS3 image as HiRISE DTMs are published (EQUIRECTANGULAR on the sphere)."""
    rows, cols = z.shape
    res = transform.a
    raw = path.with_suffix(".IMG")
    z.astype("<f4").tofile(raw)
    label = f"""PDS_VERSION_ID = PDS3
RECORD_TYPE = FIXED_LENGTH
RECORD_BYTES = {cols * 4}
FILE_RECORDS = {rows}
^IMAGE = "{raw.name}"
OBJECT = IMAGE
  LINES = {rows}
  LINE_SAMPLES = {cols}
  BANDS = 1
  SAMPLE_TYPE = PC_REAL
  SAMPLE_BITS = 32
  MISSING_CONSTANT = {nodata}
END_OBJECT = IMAGE
OBJECT = IMAGE_MAP_PROJECTION
  MAP_PROJECTION_TYPE = "EQUIRECTANGULAR"
  PROJECTION_LATITUDE_TYPE = PLANETOCENTRIC
  A_AXIS_RADIUS = 3396.19 <KM>
  B_AXIS_RADIUS = 3396.19 <KM>
  C_AXIS_RADIUS = 3396.19 <KM>
  CENTER_LATITUDE = {lat_ts} <DEG>
  CENTER_LONGITUDE = {lon_0} <DEG>
  LINE_PROJECTION_OFFSET = {transform.f / res - 0.5} <PIXEL>
  SAMPLE_PROJECTION_OFFSET = {-transform.c / res - 0.5} <PIXEL>
  MAP_SCALE = {res / 1000.0} <KM/PIXEL>
  POSITIVE_LONGITUDE_DIRECTION = EAST
END_OBJECT = IMAGE_MAP_PROJECTION
END
"""
    path.write_text(label)
    return path


@pytest.fixture(scope="module")
def dtm_array():
    with rasterio.open(SAMPLE / "dtm.tif") as ds:
        return ds.read(1), ds.transform, ds.crs


@pytest.mark.parametrize("fmt", ["GTiff", "COG", "ISIS3", "PDS4", "PDS3"])
def test_each_planetary_format_is_recognised_by_content_and_read(tmp_path, dtm_array, fmt):
    z, transform, crs = dtm_array
    if fmt == "PDS3":
        path = _pds3(tmp_path / "DTEEC_test.LBL", z, transform, 137.386, -4.651, -3.4e38)
    else:
        ext = {"GTiff": ".tif", "COG": ".tif", "ISIS3": ".cub", "PDS4": ".xml"}[fmt]
        path = tmp_path / f"DTEEC_test{ext}"
        rio_copy(SAMPLE / "dtm.tif", path, driver=fmt)
    layer = open_layer(path)  # no plugin named: found by content and name
    assert layer.plugin == "hirise_dtm"
    with rasterio.open(path) as ds:
        assert ds.driver == ("PDS" if fmt == "PDS3" else "GTiff" if fmt == "COG" else fmt)
    got = layer.read()
    ref = np.where(z < -1e30, np.nan, z)
    assert np.array_equal(np.isnan(got), np.isnan(ref)) and np.nanmax(np.abs(got - ref)) == 0.0
    x0, y0 = layer.transform.c, layer.transform.f
    assert abs(x0 - transform.c) < 1e-3 and abs(y0 - transform.f) < 1e-3 and layer.res == (2.0, 2.0)
    scene_crs = Scene.open(SAMPLE).crs
    if fmt == "PDS3":  # the label's own projection on the sphere, equal in effect to the sample's
        from gisslip.crs import transformer

        tx, ty = transformer(layer.crs, scene_crs).transform(x0 + 500.0, y0 - 500.0)
        assert abs(tx - (x0 + 500.0)) < 1e-3 and abs(ty - (y0 - 500.0)) < 1e-3


def test_a_warped_rasters_own_file_is_an_input_no_export_may_replace(lonlat_scene):
    from gisslip.export import export_rasters
    from gisslip.overwrite import OverwriteError

    scene = Scene.open(lonlat_scene)
    before = (lonlat_scene / "themis_ll.tif").read_bytes()
    with pytest.raises(OverwriteError, match="themis_ll.tif"):
        export_rasters({"themis_ll": scene["themis_ti"]}, lonlat_scene)
    assert (lonlat_scene / "themis_ll.tif").read_bytes() == before


def test_a_raster_without_a_crs_takes_the_manifests_crs_into_the_warp(lonlat_scene, tmp_path):
    shutil.copy(lonlat_scene / "dtm.tif", tmp_path / "dtm.tif")
    with rasterio.open(lonlat_scene / "themis_ll.tif") as src:
        profile = {**src.profile, "crs": None}
        with rasterio.open(tmp_path / "ti_nocrs.tif", "w", **profile) as dst:
            dst.write(src.read())
            dst.update_tags(**src.tags())
    write_manifest(tmp_path, {"dtm": {"plugin": "hirise_dtm", "path": "dtm.tif"},
                              "themis_ti": {"plugin": "themis_ti", "path": "ti_nocrs.tif", "crs": "IAU_2015:49900"}})
    ti, ref = Scene.open(tmp_path)["themis_ti"], Scene.open(lonlat_scene)["themis_ti"]
    assert np.allclose(ti.bounds, ref.bounds) and np.array_equal(ti.read(), ref.read(), equal_nan=True)
