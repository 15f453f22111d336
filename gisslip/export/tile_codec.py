"""One coverage tile as the GeoPackage stores it: Float32 TIFF or 16-bit PNG, and its statistics.

With ``compact`` (rasters large enough for overviews), the tiles of a strip are cut,
summarised and compressed together: their statistics in one compiled pass and their
Float32 TIFFs in one compiled LZW call (:mod:`gisslip.export.tiff_lzw`, imported only
then: loading its compiled code costs a small export a second), both without the GIL, so
the export's worker threads run side by side. Small rasters keep Pillow, a tile at a time.
"""

from __future__ import annotations

import io
from collections.abc import Iterator
from typing import Any

import numpy as np

from gisslip.export.tables import PNG_ZLEVEL, TILE_SIZE

#: TIFF tag of the predictor; 3 is the floating-point predictor (TIFF Technical Note 3).
TIFF_PREDICTOR_TAG = 317
FLOAT_PREDICTOR = 3
#: Without ``compact``: the fraction of cells equal to their left neighbour above which a
#: Float32 tile is LZW-compressed.
LZW_MIN_RUNS = 0.5

#: (min, max, mean, std) of a tile's valid cells; all None for a tile of none.
Stats = tuple[float, float, float, float] | tuple[None, None, None, None]


def _fill(dtype: str, nodata: float | None) -> float:
    return nodata if nodata is not None else (np.nan if dtype == "float32" else 0)


def tile_blob(block: np.ndarray, dtype: str, nodata: float | None, *, compact: bool = True) -> bytes:
    """A full 256 x 256 tile (an edge tile padded with nodata) as 16-bit grey PNG (``dtype``
    "uint16") or Float32 TIFF.

    With ``compact`` (the rasters large enough for overviews), a Float32 tile is
    LZW-compressed with the floating-point predictor (the coverage extension's one
    compression, and the predictor GDAL's TIFF reader applies), unless that comes out
    larger than the plain tile: on a 0.25 m risk map's expected slip it saves a fifth, on a
    DTM four fifths, where LZW alone made varied floats larger than they were. It costs
    about 4 ms of CPU a tile, which on small rasters (the demo's) outweighs the bytes saved:
    there a tile is LZW-compressed only where at least half its cells repeat their left
    neighbour (nodata, plateaus), else stored plain.
    """
    block = _pad(block, dtype, nodata)
    if compact:
        return _blobs(block[None], dtype)[0]
    return _small_blob(block, dtype)


def _pad(block: np.ndarray, dtype: str, nodata: float | None) -> np.ndarray:
    if block.shape == (TILE_SIZE, TILE_SIZE):
        return block
    full = np.full((TILE_SIZE, TILE_SIZE), _fill(dtype, nodata), dtype=block.dtype)
    full[:block.shape[0], :block.shape[1]] = block
    return full


def _png(block: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(block, dtype=np.uint16)).save(buf, format="PNG", compress_level=PNG_ZLEVEL)
    return buf.getvalue()


def _small_blob(block: np.ndarray, dtype: str) -> bytes:
    """A full tile of a small raster: PNG, or a Float32 TIFF by Pillow, LZW (no predictor)
    where at least half its cells repeat their left neighbour."""
    from PIL import Image

    if dtype == "uint16":
        return _png(block)
    block = np.ascontiguousarray(block, dtype=np.float32)
    bits = block.view(np.uint32)  # NaN runs compare equal as bits
    runs = np.count_nonzero(bits[:, 1:] == bits[:, :-1]) / bits[:, 1:].size
    buf = io.BytesIO()
    Image.fromarray(block, mode="F").save(buf, format="TIFF", **({"compression": "tiff_lzw"}
                                                                 if runs >= LZW_MIN_RUNS else {}))
    return buf.getvalue()


def _blobs(blocks: np.ndarray, dtype: str) -> list[bytes]:
    """The blobs of full tiles ``blocks`` (n x 256 x 256) of a raster with overviews: PNG, or
    Float32 TIFF LZW-compressed with the predictor where that is smaller than plain."""
    from gisslip.export.tiff_lzw import LZW, NONE, lzw_streams, tiff_tile

    if dtype == "uint16":
        return [_png(block) for block in blocks]
    blocks = np.ascontiguousarray(blocks, dtype=np.float32)
    raw = TILE_SIZE * TILE_SIZE * 4
    return [tiff_tile(s, TILE_SIZE, TILE_SIZE, dtype, LZW, predictor=True) if len(s) < raw else
            tiff_tile(b.astype("<f4").tobytes(), TILE_SIZE, TILE_SIZE, dtype, NONE)
            for s, b in zip(lzw_streams(blocks, predictor=True), blocks, strict=True)]


def tile_stats(values: np.ndarray) -> Stats:
    """(min, max, mean, std) of a tile's valid cells (``values`` non-empty), as the tile
    ancillary table records them."""
    return (float(values.min()), float(values.max()), float(values.mean(dtype=np.float64)),
            float(values.std(dtype=np.float64)))


def _as_tiles(a: np.ndarray, fill: float | bool) -> np.ndarray:
    """An array cut into full tiles, (tile rows * tile columns) x 256 x 256, edges padded with ``fill``."""
    h, w = a.shape
    rows, cols = -(-h // TILE_SIZE), -(-w // TILE_SIZE)
    if (rows * TILE_SIZE, cols * TILE_SIZE) != (h, w):
        full = np.full((rows * TILE_SIZE, cols * TILE_SIZE), fill, a.dtype)
        full[:h, :w] = a
        a = full
    return np.ascontiguousarray(a.reshape(rows, TILE_SIZE, cols, TILE_SIZE).swapaxes(1, 2)).reshape(
        rows * cols, TILE_SIZE, TILE_SIZE)


def encoded_tiles(out: np.ndarray, missing: np.ndarray, dtype: str, nodata: float | None, *,
                  compact: bool = True) -> Iterator[tuple[int, int, bytes, Stats]]:
    """``(row, column, blob, stats)`` of the 256 x 256 tiles of an array in the coverage's
    dtype, offsets in cells from its corner.

    A tile without a valid cell is left out, as GDAL does, where the coverage has a nodata
    value; a Float32 coverage whose nodata is NaN has none to record, and GDAL reads a
    missing tile as zeros there, so its empty tiles are stored (of NaN, a few hundred bytes).

    >>> a = np.arange(300 * 10, dtype=np.float32).reshape(300, 10)
    >>> [(r, c, s) for r, c, _, s in encoded_tiles(a, a > 2559, "float32", -1.0)]
    [(0, 0, (0.0, 2559.0, 1279.5, 739.0082881808567))]
    """
    keep_empty = nodata is None and dtype == "float32"
    if not compact:
        for tr in range(0, out.shape[0], TILE_SIZE):
            for tc in range(0, out.shape[1], TILE_SIZE):
                ok = ~missing[tr:tr + TILE_SIZE, tc:tc + TILE_SIZE]
                block = out[tr:tr + TILE_SIZE, tc:tc + TILE_SIZE]
                if ok.any() or keep_empty:
                    stats: Stats = tile_stats(block[ok]) if ok.any() else (None, None, None, None)
                    yield tr, tc, _small_blob(_pad(block, dtype, nodata), dtype), stats
        return
    yield from _strip_tiles(out, missing, dtype, nodata, keep_empty)


def _strip_tiles(out: np.ndarray, missing: np.ndarray, dtype: str, nodata: float | None,
                 keep_empty: bool) -> Iterator[tuple[int, int, bytes, Stats]]:
    from gisslip.export.tiff_lzw import tiles_stats

    cols = -(-out.shape[1] // TILE_SIZE)
    blocks, gone = _as_tiles(out, _fill(dtype, nodata)), _as_tiles(missing, True)
    stats: Any = tiles_stats(blocks, gone)
    keep = np.flatnonzero((stats[:, 0] > 0) | keep_empty)
    for k, blob in zip(keep.tolist(), _blobs(blocks[keep], dtype), strict=True):
        s = stats[k]
        tile_stat: Stats = (float(s[1]), float(s[2]), float(s[3]), float(s[4])) if s[0] > 0 else (None,) * 4
        yield (k // cols) * TILE_SIZE, (k % cols) * TILE_SIZE, blob, tile_stat
