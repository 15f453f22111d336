"""An orthoimage finer than the DTM draped on the level-of-detail tiles as textures: full
resolution under a close camera, decimated farther away, the pixels the ortho's own (DN
through the drape style), textures dropped when their tile leaves the view (a real viser
server and real GeoTIFFs; no browser)."""

from __future__ import annotations

import json
import struct
import time

import numpy as np
import pytest
import rasterio
from rasterio.enums import Resampling
from rasterio.transform import from_origin
from rasterio.windows import Window

from gisslip.raster_io import write_raster
from gisslip.scene import Scene
from gisslip.testing import SCENE_CRS
from gisslip.viewer import Viewer
from gisslip.viewer._synthetic import hill_z, make_scene
from gisslip.viewer.drape import NO_DATA_RGB
from gisslip.viewer.ortho_tiles import decode_png, encode_png

pytestmark = pytest.mark.xdist_group("viewer_browser")

SIZE, RES, ORTHO_RES = 1024, 1.0, 0.25  # 16 ortho pixels per DTM cell, as a 0.25 m HiRISE ortho over its 1 m DTM
SCALE = 0.0002  # I/F = DN * SCALE (the label's SCALING_FACTOR, as the band's GDAL scale)


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    folder = make_scene(tmp_path_factory.mktemp("ortho_scene"), size=SIZE, res=RES, n_footprints=3)
    n = int(SIZE * RES / ORTHO_RES)
    rng = np.random.default_rng(5)
    dn = rng.integers(1, 256, (n, n)).astype(np.uint8)
    dn[:40, :300] = 0  # CORE_NULL: nodata
    half = SIZE * RES / 2
    path = folder / "ortho.tif"
    path.unlink()
    write_raster(path, dn, transform=from_origin(-half, half, ORTHO_RES, ORTHO_RES), crs=SCENE_CRS, nodata=0,
                 plugin="hirise_ortho")
    with rasterio.open(path, "r+") as ds:
        ds.scales, ds.offsets = (SCALE,), (0.0,)
        ds.build_overviews([2, 4, 8], Resampling.average)
    return folder


@pytest.fixture(scope="module")
def viewer(scene_dir, tmp_path_factory):
    v = Viewer(Scene.open(scene_dir), lod=True, tile_cache=tmp_path_factory.mktemp("ortho_tiles"), lod_tiles=10,
               per_browser=False).start()
    yield v
    v.stop()


def _dn(scene_dir) -> np.ndarray:
    with rasterio.open(scene_dir / "ortho.tif") as ds:
        return ds.read(1)


def _grey(viewer, dn: np.ndarray) -> np.ndarray:
    """The ortho drape's sRGB grey level of each DN (Style.colorize, one pixel at a time)."""
    rgba = viewer.drapes["ortho"].style.colorize(dn.astype(float))
    assert np.array_equal(rgba[..., 0], rgba[..., 1]) and np.array_equal(rgba[..., 0], rgba[..., 2])
    return rgba[..., 0]


def _close_camera(viewer, x, y, above=20.0):
    lx, ly = viewer.grid.to_local(x, y)
    z = float(hill_z(x, y)) - viewer.grid.origin[2]
    return float(lx), float(ly), z + above


def _under(viewer, tiles, x, y):
    lx, ly = viewer.grid.to_local(x, y)
    return [t for t in tiles if _covers(viewer.pyramid.tile_bounds_local(*t), float(lx), float(ly))]


def _covers(b, lx, ly):
    return b[0] <= lx <= b[2] and b[1] <= ly <= b[3]


def test_the_ortho_is_read_as_dn_with_its_i_over_f_scaling(viewer, scene_dir):
    layer = viewer.rasters["ortho"]
    assert viewer.drape_key == "ortho" and layer.scaled_units == "I/F"
    dn = _dn(scene_dir)
    w = Window(400, 300, 4, 3)
    np.testing.assert_array_equal(layer.read(w), dn[300:303, 400:404])
    np.testing.assert_allclose(layer.read(w, scaled=True), dn[300:303, 400:404] * SCALE)


def test_the_drape_under_the_camera_is_the_ortho_at_full_resolution(viewer, scene_dir):
    x, y = -315.0, 317.0
    out = viewer.update_lod(_close_camera(viewer, x, y))
    (t,) = _under(viewer, out["tiles"], x, y)
    assert t[0] == 0
    tex = viewer.tile_texture(viewer.tiles.get(t))
    assert tex is not None and tex.decimation == 1 and tex.pixel_m == pytest.approx(ORTHO_RES)
    # an inner tile: 128 cells of 1 m between its first and last vertex, 512 ortho pixels
    x0, y0, x1, y1 = viewer.pyramid.tile_bounds_local(*t)
    assert tex.shape == (round((y1 - y0) / ORTHO_RES), round((x1 - x0) / ORTHO_RES)) == (512, 512)
    col, row, width, height = tex.window
    dn = _dn(scene_dir)[row:row + height, col:col + width]
    img = decode_png(tex.png)
    # the texture's pixels are the ortho's DN (not I/F) through the drape's style, pixel by pixel,
    # as Style.colorize gives them (the gray 0-255 ramp: the DN's grey level, matplotlib's bytes
    # floor it, so within 1 of the DN)
    np.testing.assert_array_equal(img, _grey(viewer, dn))
    assert np.abs(img.astype(int) - dn).max() <= 1
    # each vertex's texture coordinate falls in the ortho pixel under the vertex
    grid = viewer.tiles.get(t).grid
    gx, gy = np.meshgrid(grid.x, grid.y)
    inv = ~viewer.rasters["ortho"].transform
    pc, pr = inv @ (gx.ravel(), gy.ravel())
    u, v = tex.uv[:, 0], tex.uv[:, 1]
    np.testing.assert_array_equal(np.floor(u * width), np.floor(np.asarray(pc)) - col)
    np.testing.assert_array_equal(np.floor(v * height), np.floor(np.asarray(pr)) - row)


def test_far_tiles_are_coarser_decimations_of_the_ortho(viewer, scene_dir):
    out = viewer.update_lod(_close_camera(viewer, -315.0, 317.0))
    dn = _dn(scene_dir).astype(float)
    levels, checked = set(), False
    for t in out["tiles"]:
        tex = viewer.tile_texture(viewer.tiles.get(t))
        assert tex is not None
        k = t[0]
        levels.add(k)
        assert tex.decimation == 2 ** k and tex.pixel_m == pytest.approx(ORTHO_RES * 2 ** k)
        col, row, width, height = tex.window
        assert tex.shape == (-(-height // 2 ** k), -(-width // 2 ** k))
        assert col % 2 ** k == 0 and row % 2 ** k == 0
        if k >= 1 and width % 2 ** k == 0 and height % 2 ** k == 0 and row >= 40:
            f = 2 ** k
            block = dn[row:row + height, col:col + width].reshape(height // f, f, width // f, f).mean(axis=(1, 3))
            # GDAL's average (rounded), then the gray ramp (floored): within 2 DN of the block mean
            assert np.abs(decode_png(tex.png).astype(float) - block).max() <= 2.0
            checked = True
    assert 0 in levels and max(levels) >= 2 and checked


def test_nodata_is_grey_and_the_tile_glb_carries_the_texture(viewer, scene_dir):
    half = SIZE * RES / 2
    x, y = -half + 20.0, half - 4.0  # over the CORE_NULL block in the north-west corner
    out = viewer.update_lod(_close_camera(viewer, x, y))
    (t,) = _under(viewer, out["tiles"], x, y)
    tex = viewer.tile_texture(viewer.tiles.get(t))
    img = decode_png(tex.png)
    col, row, width, height = tex.window
    dn = _dn(scene_dir)[row:row + height, col:col + width]
    assert (dn == 0).any() and np.all(img[dn == 0] == NO_DATA_RGB[0])
    np.testing.assert_array_equal(img[dn > 0], _grey(viewer, dn)[dn > 0])
    glb = bytes(viewer.tile_nodes[t].glb_data)
    (n_json,) = struct.unpack("<I", glb[12:16])
    doc = json.loads(glb[20:20 + n_json])
    prim = doc["meshes"][0]["primitives"][0]
    assert "TEXCOORD_0" in prim["attributes"] and doc["images"][0]["mimeType"] == "image/png"
    view = doc["bufferViews"][doc["images"][0]["bufferView"]]
    start = 20 + n_json + 8 + view["byteOffset"]
    assert glb[start:start + view["byteLength"]] == tex.png
    assert struct.unpack("<I", glb[8:12])[0] == len(glb)


def test_textures_are_dropped_when_their_tile_leaves_the_view(viewer):
    x, y = -315.0, 317.0
    out = viewer.update_lod(_close_camera(viewer, x, y))
    (t,) = _under(viewer, out["tiles"], x, y)
    assert viewer.tiles.get(t).textures
    viewer.update_lod(viewer.camera.view_3d()[0])
    assert t not in viewer.visible_tiles() and not viewer.tiles.get(t).textures


def test_a_raster_at_the_dtm_resolution_stays_vertex_colours(viewer):
    viewer.drape_key = "classes"
    try:
        t = viewer.visible_tiles()[0]
        assert viewer.tile_texture(viewer.tiles.get(t)) is None
        viewer.recolour()
        glb = bytes(viewer.tile_nodes[t].glb_data)
        assert b"TEXCOORD_0" not in glb
    finally:
        viewer.drape_key = "ortho"
        viewer.recolour()


def test_png_round_trip_colour():
    rgb = np.random.default_rng(1).integers(0, 256, (5, 7, 3)).astype(np.uint8)
    np.testing.assert_array_equal(decode_png(encode_png(rgb)), rgb)
    import io

    from PIL import Image  # an independent decoder (pillow comes with matplotlib)

    np.testing.assert_array_equal(np.asarray(Image.open(io.BytesIO(encode_png(rgb)))), rgb)


def test_the_open_dataset_path_equals_the_layer_read_path(viewer):
    from gisslip.viewer.ortho_tiles import tile_texture

    layer, drape = viewer.rasters["ortho"], viewer.drapes["ortho"]
    for t in viewer.visible_tiles()[:3] + [(0, 0, 0)]:
        grid = viewer.tiles.get(t).grid
        fast = tile_texture(layer, drape, grid, t[0], reader=viewer.tiles.texture_reader)
        slow = tile_texture(layer, drape, grid, t[0])
        assert fast.window == slow.window
        np.testing.assert_array_equal(decode_png(fast.png), decode_png(slow.png))


def test_a_published_jp2_ortho_with_its_detached_label_textures_its_dn(tmp_path, monkeypatch):
    """The HiRISE RED orthoimage as published (JPEG 2000, detached PDS3 label, here the real label
    with its sizes edited to a 400 x 300 body): full-resolution and decimated textures, through
    the open dataset and through RasterLayer.read alike, DN (not I/F), CORE_NULL grey."""
    from test_hirise_products import RED, ortho_label

    from gisslip import open_layer
    from gisslip.viewer.drape import raster_drapes
    from gisslip.viewer.ortho_tiles import TextureReader, tile_texture
    from gisslip.viewer.terrain import TerrainGrid

    monkeypatch.setenv("GISSLIP_CACHE", str(tmp_path / "cache"))
    label, dn = ortho_label(tmp_path, RED, 400, 300)
    layer = open_layer(label)
    assert layer.scaled_units == "I/F" and layer.source_path is not None  # read through its view of the label
    (drape,) = raster_drapes("ortho", layer, np.zeros((1, 2)), 1.0)
    t = layer.transform
    cols, rows = 2 + 4 * np.arange(70), 2 + 4 * np.arange(95)  # vertices of a DTM at 4 ortho pixels a cell
    grid = TerrainGrid(x=t.c + (cols + 0.5) * t.a, y=t.f + (rows + 0.5) * t.e, z=np.zeros((95, 70)),
                       origin=(0.0, 0.0, 0.0), step=1, source_shape=(95, 70))
    reader = TextureReader()
    full = tile_texture(layer, drape, grid, 0, reader=reader)
    # vertices on pixel centres 2.5 ... 278.5: the pixels holding them, 2 to 278
    assert full.decimation == 1 and full.window == (2, 2, 277, 377) and full.shape == (377, 277)
    want = dn[0][2:379, 2:279]
    grey = drape.style.colorize(want.astype(float))[..., 0]
    img = decode_png(full.png)
    assert (want == 0).any() and np.all(img[want == 0] == NO_DATA_RGB[0])
    np.testing.assert_array_equal(img[want > 0], grey[want > 0])
    for level in (0, 2):
        fast, slow = tile_texture(layer, drape, grid, level, reader=reader), tile_texture(layer, drape, grid, level)
        assert fast.decimation == 2 ** level and fast.window == slow.window
        np.testing.assert_array_equal(decode_png(fast.png), decode_png(slow.png))


@pytest.mark.browser
def test_chromium_draws_the_texture_where_vertex_colours_cannot(tmp_path):
    """In real headless Chromium: a checker of 0.5 m squares (2 ortho pixels) over a 1 m DTM is
    drawn by the textured tiles; the same drape as vertex colours (semi-transparent: no
    texture) samples one colour of it at every vertex and shows no checker."""
    from test_viewer_browser import CHROMIUM, CHROMIUM_ARGS, VIEWPORT, _need_browser, _wait_for_terrain

    _need_browser()
    import io

    from PIL import Image
    from playwright.sync_api import sync_playwright

    folder = make_scene(tmp_path / "scene", size=512, res=1.0, n_footprints=3)
    i = np.arange(2048)
    dn = np.where((i[:, None] // 2 + i[None, :] // 2) % 2 == 0, 40, 220).astype(np.uint8)
    (folder / "ortho.tif").unlink()
    write_raster(folder / "ortho.tif", dn, transform=from_origin(-256, 256, 0.25, 0.25), crs=SCENE_CRS, nodata=0,
                 plugin="hirise_ortho")
    v = Viewer(Scene.open(folder), lod=True, tile_cache=tmp_path / "tiles", lod_tiles=16, per_browser=False).start()

    def edges(page) -> float:
        box = page.locator("canvas").first.bounding_box()
        png = page.screenshot(clip={"x": box["x"], "y": box["y"] + box["height"] * 0.4, "width": box["width"] * 0.6,
                                    "height": box["height"] * 0.6})
        img = np.asarray(Image.open(io.BytesIO(png)).convert("L")).astype(int)
        return float((np.abs(np.diff(img, axis=1)) > 40).mean())

    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport=VIEWPORT)
            page.goto(v.url)
            _wait_for_terrain(page)
            client = next(iter(v.server.get_clients().values()))
            lx, ly, z = _close_camera(v, 10.0, 10.0, above=0.0)
            client.camera.look_at = (lx, ly, z)
            client.camera.position = (lx, ly - 6.0, z + 14.0)
            time.sleep(8.0)
            textured = edges(page)
            v.gui.drape_opacity.value = 0.99  # vertex colours
            time.sleep(5.0)
            vertex = edges(page)
            browser.close()
    finally:
        v.stop()
    assert textured > 0.03 and vertex < textured / 5, (textured, vertex)
