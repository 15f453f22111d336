"""THEMIS mosaic tiles in place: a raster much larger than the scene is read only under it.

The measure is the file itself: every internal block of the tile away from the scene (beyond
the source window under the DTM plus a few cells of halo for the resampling kernel) is
overwritten with zeros, which no deflate stream decodes, so any read of one fails. A scene
that opens, samples, summarises, renders a risk map on and exports such a tile has read none
of them. ISIS3 cubes (raw, nothing to corrupt) are measured by the bytes the process reads
(``rchar`` of ``/proc/self/io``): a fraction of the cube's against the whole cube's.
"""

from __future__ import annotations

import math
import os
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest
import rasterio
from pyproj import Transformer
from rasterio.errors import RasterioIOError
from rasterio.transform import from_origin
from rasterio.warp import transform_bounds
from rasterio.windows import Window

from gisslip import riskmap
from gisslip.crs import DEFAULT_PROJECTED
from gisslip.errors import InputError
from gisslip.export.geopackage import export_scene
from gisslip.layer import get_plugin
from gisslip.raster_io import write_raster
from gisslip.scene import Scene
from gisslip.slip import MixtureOfExperts
from gisslip.testing import SCENE_CRS, plane_dtm, two_expert_model
from gisslip.windows import window_for_bounds

DATA = Path(__file__).parent / "data" / "pds" / "isis"
NODATA = -3.4028226550889045e38  # the THEMIS tiles' nodata: ISIS's Null of 32-bit reals
TILE_W, TILE_H, RES = 3072, 2048, 100.0  # 6.3e6 cells of 100 m: larger than a raster is checked when opened
M_PER_DEG = math.pi * 3_396_190.0 / 180.0
NORTH_M = round(-4.7 * M_PER_DEG, -2)  # SCENE_CRS's northing of its standard parallel (4.7 S)
DTM_SIZE, DTM_RES, DTM_ORIGIN = 250, 10.0, (-1234.0, NORTH_M + 1266.0)  # a 2.5 km scene of 10 m cells
HALO = 4  # source cells around the window under the scene that a resampling kernel may read


def field(x, y):
    """The tile's TI at map coordinates of its CRS: smooth (bilinear is near exact on it), varying
    a few units a cell, so a view one cell off is seen; within a GTS model's domain (20-150)."""
    return 80.0 + 30.0 * np.sin(2 * np.pi * x / 5000.0) + 20.0 * np.cos(2 * np.pi * y / 4000.0)


def tile_origin(crs) -> tuple[float, float]:
    """A north-west corner that puts the scene inside the tile, off its block grid."""
    if crs is SCENE_CRS:
        return -1337.0 * RES + 37.0, NORTH_M + 1000.0 * RES + 63.0
    lon, lat = 137.4, -4.7  # SCENE_CRS's centre
    return (lon - 1.5) * M_PER_DEG, (lat + 1.0) * M_PER_DEG


def write_tile(path: Path, crs, **profile) -> Path:
    x0, y0 = tile_origin(crs)
    xs = x0 + (np.arange(TILE_W) + 0.5) * RES
    ys = y0 - (np.arange(TILE_H) + 0.5) * RES
    values = field(xs[None, :], ys[:, None]).astype(np.float32)
    if profile:
        with rasterio.open(path, "w", width=TILE_W, height=TILE_H, count=1, dtype="float32", crs=crs,
                           transform=from_origin(x0, y0, RES, RES), nodata=NODATA, **profile) as ds:
            ds.write(values, 1)
        return path
    return write_raster(path, values, transform=from_origin(x0, y0, RES, RES), crs=crs, nodata=NODATA,
                        plugin="themis_ti")


def window_under(tile: Path, dtm: Path) -> Window:
    with rasterio.open(dtm) as d, rasterio.open(tile) as t:
        win = window_for_bounds(t.transform, t.width, t.height, transform_bounds(d.crs, t.crs, *d.bounds), pad=HALO)
    assert win is not None
    return win


def corrupt_away_from(tile: Path, keep: Window) -> int:
    """Zero every internal block of a tiled GeoTIFF that does not meet ``keep``; the count."""
    with rasterio.open(tile) as ds:
        (bh, bw), = ds.block_shapes
        spans = []
        for j in range(math.ceil(ds.height / bh)):
            for i in range(math.ceil(ds.width / bw)):
                if (i + 1) * bw <= keep.col_off or i * bw >= keep.col_off + keep.width or \
                        (j + 1) * bh <= keep.row_off or j * bh >= keep.row_off + keep.height:
                    spans.append((int(ds.get_tag_item(f"BLOCK_OFFSET_{i}_{j}", "TIFF", bidx=1)),
                                  int(ds.get_tag_item(f"BLOCK_SIZE_{i}_{j}", "TIFF", bidx=1))))
    with open(tile, "r+b") as fh:
        for offset, size in spans:
            fh.seek(offset)
            fh.write(bytes(size))
    return len(spans)


@pytest.fixture(scope="module")
def model() -> MixtureOfExperts:
    return two_expert_model()


@pytest.fixture()
def dtm(tmp_path, monkeypatch) -> Path:
    monkeypatch.setenv("GISSLIP_CACHE", str(tmp_path / "cache"))
    return plane_dtm(tmp_path / "dtm.tif", size=DTM_SIZE, res=DTM_RES, z0=-4500.0 - 0.02 * NORTH_M, dzdx=0.05,
                     dzdy=0.02, origin=DTM_ORIGIN)


def open_scene(dtm: Path, tile: Path) -> Scene:
    layers = {"themis_ti": get_plugin("themis_ti").open(tile, name="themis_ti"),
              "dtm": get_plugin("hirise_dtm").open(dtm, name="dtm")}
    with rasterio.open(tile) as ds:  # opening a tile reads none of its cells; a small raster is checked then
        assert layers["themis_ti"].values_checked is (ds.width * ds.height <= 2048 * 2048)
    scene = Scene.from_layers(layers)
    assert list(scene) == ["themis_ti", "dtm"]  # the DTM's extent is taken first, the order kept
    return scene


def points_in(scene: Scene, n: int = 200) -> np.ndarray:
    x0, y0, x1, y1 = scene.extent
    rng = np.random.default_rng(3)
    return np.column_stack([rng.uniform(x0 + 50, x1 - 50, n), rng.uniform(y0 + 50, y1 - 50, n)])


def exported_bounds(gpkg: Path, table: str) -> tuple[float, ...]:
    with sqlite3.connect(gpkg) as db:
        assert db.execute("SELECT data_type FROM gpkg_contents WHERE table_name = ?", (table,)).fetchone() == \
               ("2d-gridded-coverage",)
    with rasterio.open(f"GPKG:{gpkg}:{table}") as ds:  # GDAL's own reading of the coverage
        return tuple(ds.bounds)


def read_everything_under_the_scene(scene: Scene, dtm: Path, model, out: Path) -> None:
    """What the chain reads of a TI raster: cells under points and polygons, a risk map's TI
    resampling and TI-scale check, the export's strips and statistics."""
    import shapely

    view = scene["themis_ti"]
    assert np.isfinite(view.read()).all()
    assert np.isfinite(scene.values_at("themis_ti", points_in(scene))).all()
    boxes = [shapely.box(x - 60, y - 60, x + 60, y + 60) for x, y in points_in(scene, 20)]
    assert (scene.zonal_stats("themis_ti", boxes)["count"] > 0).all()
    riskmap.render(model, dtm, view.path, output=out / "risk.tif")
    export_scene(scene, out / "scene.gpkg")


def test_a_tile_in_another_crs_is_read_only_under_the_scene(dtm, model, tmp_path):
    tile = write_tile(tmp_path / "THEMIS_TI_Mosaic_Quant_30S120E_100mpp.tif", DEFAULT_PROJECTED)
    keep = window_under(tile, dtm)
    assert corrupt_away_from(tile, keep) >= 90  # of the 12 x 8 blocks, all but those under the scene
    with rasterio.open(tile) as ds, pytest.raises(RasterioIOError):
        ds.read(1)  # the measure works: a whole read fails
    scene = open_scene(dtm, tile)
    view = scene["themis_ti"]
    assert view.source_path == tile
    assert view.bounds == pytest.approx(scene.extent, abs=1e-6)  # the DTM's extent, in whole cells
    assert view.res == pytest.approx((RES, RES), rel=0.01)  # the tile's 100 m, in the scene's CRS
    xy = points_in(scene)
    t = view.transform  # each point's value is the tile's field at the centre of its view cell
    cx = t.c + (np.floor((xy[:, 0] - t.c) / t.a) + 0.5) * t.a
    cy = t.f + (np.floor((xy[:, 1] - t.f) / t.e) + 0.5) * t.e
    tx, ty = Transformer.from_crs(SCENE_CRS, DEFAULT_PROJECTED, always_xy=True).transform(cx, cy)
    # GDAL's warper approximates the transform to 1/8 cell: 0.5 at most here, a cell off is 3.8
    np.testing.assert_allclose(scene.values_at("themis_ti", xy), field(tx, ty), atol=0.6)
    read_everything_under_the_scene(scene, dtm, model, tmp_path)
    assert exported_bounds(tmp_path / "scene.gpkg", "themis_ti") == pytest.approx(scene.extent, abs=1e-6)
    assert exported_bounds(tmp_path / "scene.gpkg", "dtm") == pytest.approx(scene.extent, abs=1e-6)


def test_a_tile_in_the_scene_crs_is_clipped_on_its_own_grid(dtm, model, tmp_path):
    tile = write_tile(tmp_path / "ti_scene_crs.tif", SCENE_CRS)
    keep = window_under(tile, dtm)
    corrupt_away_from(tile, keep)
    scene = open_scene(dtm, tile)
    view = scene["themis_ti"]
    x0, y0, x1, y1 = scene.extent
    vx0, vy0, vx1, vy1 = view.bounds  # the whole cells of the tile covering the DTM, nothing more
    assert x0 - RES < vx0 <= x0 and y0 - RES < vy0 <= y0 and x1 <= vx1 < x1 + RES and y1 <= vy1 < y1 + RES
    ox, oy = tile_origin(SCENE_CRS)
    assert (vx0 - ox) / RES == pytest.approx(round((vx0 - ox) / RES), abs=1e-9)  # on the tile's own grid
    col, row = round((vx0 - ox) / RES), round((oy - vy1) / RES)
    with rasterio.open(tile) as ds:  # the cells unchanged (nearest on the same grid)
        own = ds.read(1, window=Window(col, row, view.shape[1], view.shape[0])).astype(float)
    np.testing.assert_array_equal(view.read(), own)
    read_everything_under_the_scene(scene, dtm, model, tmp_path)
    assert exported_bounds(tmp_path / "scene.gpkg", "themis_ti") == pytest.approx(view.bounds, abs=1e-6)


def test_a_tile_away_from_the_scene_names_the_tile(dtm, tmp_path):
    tile = write_tile(tmp_path / "far_tile.tif", DEFAULT_PROJECTED)
    with rasterio.open(tile, "r+") as ds:  # the scene's part of the tile is a gap of nodata
        win = window_under(tile, dtm)
        ds.write(np.full((int(win.height), int(win.width)), NODATA, np.float32), 1, window=win)
    with pytest.raises(InputError, match="far_tile.tif.*no valid cells"):
        open_scene(dtm, tile)


def rchar() -> int:
    """Bytes this process has read through read() and pread() (page cache or not)."""
    with open("/proc/self/io") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("rchar:"))


def bytes_read(dtm: Path, cube: Path, model, out: Path) -> int:
    """What the process reads (every file: PROJ's database too) to open a scene on ``cube`` and
    read all a chain reads of it, its views made afresh."""
    shutil.rmtree(out, ignore_errors=True)
    shutil.rmtree(Path(os.environ["GISSLIP_CACHE"]), ignore_errors=True)
    out.mkdir()
    before = rchar()
    read_everything_under_the_scene(open_scene(dtm, cube), dtm, model, out)
    return rchar() - before


@pytest.mark.parametrize("label", ["attached", "detached"])
def test_an_isis3_cube_is_read_only_under_the_scene(dtm, model, tmp_path, label):
    """The cube against a cube of only the part under the scene (the same reads of everything
    else): the big one costs at most the wider lines under the scene, not its 25 MB."""
    options = {"driver": "ISIS3", "TARGET_NAME": "Mars"}
    if label == "detached":
        options["DATA_LOCATION"] = "EXTERNAL"  # a PDS-style label beside the raw cube
    big = write_tile(tmp_path / f"ti_master.{'cub' if label == 'attached' else 'lbl'}", DEFAULT_PROJECTED, **options)
    assert ("^Core" in big.read_text(errors="replace")[:4096]) is (label == "detached")
    win = window_under(big, dtm)
    small = tmp_path / f"ti_part.{big.suffix[1:]}"
    with rasterio.open(big) as src:
        profile = {**src.profile, **options, "width": int(win.width), "height": int(win.height),
                   "transform": src.window_transform(win)}
        with rasterio.open(small, "w", **profile) as dst:
            dst.write(src.read(1, window=win), 1)
    bytes_read(dtm, big, model, tmp_path / "warm")  # imports, compiled kernels, PROJ's caches
    part = bytes_read(dtm, small, model, tmp_path / "part")
    used = bytes_read(dtm, big, model, tmp_path / "big")
    before = rchar()
    with rasterio.open(big) as ds:
        ds.read(1)
    whole = rchar() - before
    cells = TILE_W * TILE_H * 4
    assert whole >= cells  # the measure sees a whole read: every cell's 4 bytes
    assert used - part < cells / 4, (used, part, whole)  # lines of 12 KB under the scene, a few times over
    print(f"{label}: {(used - part) / 2**20:.2f} MiB more than for the part, whole read {whole / 2**20:.1f} MiB")
    assert exported_bounds(tmp_path / "big" / "scene.gpkg", "themis_ti") == pytest.approx(
        get_plugin("hirise_dtm").open(dtm).bounds, abs=1e-6)


def test_the_detached_label_of_gdals_tests_opens_on_a_body_of_its_size(tmp_path):
    label = tmp_path / "isis3_detached.lbl"
    shutil.copy(DATA / "isis3_detached.lbl", label)
    (tmp_path / "isis3_detached.cub").write_bytes(np.arange(317 * 30, dtype=np.uint8).tobytes())  # 317 x 30 bytes
    layer = get_plugin("terrain_classes").open(label, name="classes")
    assert layer.shape == (30, 317)
    assert layer.res == pytest.approx((10.1025, 10.1025))
    assert layer.bounds[0] == pytest.approx(-4766.9649842452) and layer.bounds[3] == pytest.approx(-872623.62882223)
    assert "Mars" in layer.crs.name
    np.testing.assert_array_equal(layer.read(Window(0, 1, 3, 1)), [[317 % 256, 318 % 256, 319 % 256]])
