"""The export's own TIFF LZW (numba) and tile statistics, against GDAL's and libtiff's readers and numpy."""

from __future__ import annotations

import io

import numpy as np
import pytest
import rasterio
from PIL import Image
from rasterio.io import MemoryFile

from gisslip.export.tiff_lzw import LZW, lzw_streams, tiff_tile
from gisslip.export.tile_codec import encoded_tiles, tile_stats


def _tiles() -> np.ndarray:
    rng = np.random.default_rng(5)
    y, x = np.mgrid[0:256, 0:256]
    smooth = np.sin(x / 37.0) * np.cos(y / 23.0) * 3 + 5 + rng.normal(0, 0.01, (256, 256))
    steps = rng.integers(0, 3, (256, 256)).astype(float)
    nan_half = smooth.copy()
    nan_half[:, 100:] = np.nan
    # random floats overflow the 4096-code table many times; zeros never reach it
    return np.stack([smooth, rng.random((256, 256)), np.zeros((256, 256)), steps, nan_half]).astype(np.float32)


@pytest.mark.parametrize("predictor", [True, False])
def test_lzw_tiles_read_back_exactly_by_gdal_and_libtiff(predictor):
    tiles = _tiles()
    for tile, stream in zip(tiles, lzw_streams(tiles, predictor=predictor), strict=True):
        blob = tiff_tile(stream, 256, 256, "float32", LZW, predictor=predictor)
        with rasterio.Env(), MemoryFile(blob) as mf, mf.open() as ds:
            assert ds.profile["compress"] == "lzw" and ds.dtypes[0] == "float32"
            assert np.array_equal(ds.read(1), tile, equal_nan=True)
        assert np.array_equal(np.asarray(Image.open(io.BytesIO(blob))), tile, equal_nan=True)


def test_lzw_is_as_small_as_libtiffs():
    """The same greedy LZW as libtiff's: the streams are as long as the ones Pillow writes through libtiff."""
    tiles = _tiles()
    for tile, stream in zip(tiles, lzw_streams(tiles, predictor=True), strict=True):
        buf = io.BytesIO()
        Image.fromarray(tile, mode="F").save(buf, format="TIFF", compression="tiff_lzw", tiffinfo={317: 3})
        assert len(stream) <= len(buf.getvalue())
    assert len(lzw_streams(tiles[2:3], predictor=True)[0]) < 1100  # 256 KB of zeros


def test_tile_statistics_are_numpys():
    rng = np.random.default_rng(2)
    a = rng.normal(10, 3, (300, 520)).astype(np.float32)
    missing = rng.random(a.shape) < 0.3
    missing[:, 256:512] = True  # an empty tile: left out (the coverage has a nodata value)
    got = {(r, c): s for r, c, _, s in encoded_tiles(a, missing, "float32", -9999.0)}
    assert sorted(got) == [(0, 0), (0, 512), (256, 0), (256, 512)]
    for (r, c), stats in got.items():
        block, ok = a[r:r + 256, c:c + 256], ~missing[r:r + 256, c:c + 256]
        np.testing.assert_allclose(stats, tile_stats(block[ok]), rtol=1e-12)
