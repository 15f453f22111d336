"""One coverage tile as the GeoPackage stores it: Float32 TIFF or 16-bit PNG, and its statistics.

The tiles of a strip are cut, summarised and compressed together: their statistics in one
compiled pass (:func:`_tiles_stats`) and their Float32 TIFFs in one compiled LZW call
(:mod:`gisslip.export.tiff_lzw`), both without the GIL, so the export's worker threads
run side by side.
"""

from __future__ import annotations

import io
from collections.abc import Iterator

import numba
import numpy as np

from gisslip.export.tables import PNG_ZLEVEL, TILE_SIZE
from gisslip.export.tiff_lzw import LZW, NONE, lzw_streams, tiff_tile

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
    return _blobs(block[None], dtype, compact=compact)[0]


def _pad(block: np.ndarray, dtype: str, nodata: float | None) -> np.ndarray:
    if block.shape == (TILE_SIZE, TILE_SIZE):
        return block
    full = np.full((TILE_SIZE, TILE_SIZE), _fill(dtype, nodata), dtype=block.dtype)
    full[:block.shape[0], :block.shape[1]] = block
    return full


def _blobs(blocks: np.ndarray, dtype: str, *, compact: bool) -> list[bytes]:
    """The blobs of full tiles ``blocks`` (n x 256 x 256)."""
    from PIL import Image

    if dtype == "uint16":
        out = []
        for block in blocks:
            buf = io.BytesIO()
            Image.fromarray(np.ascontiguousarray(block, dtype=np.uint16)).save(buf, format="PNG",
                                                                               compress_level=PNG_ZLEVEL)
            out.append(buf.getvalue())
        return out
    blocks = np.ascontiguousarray(blocks, dtype=np.float32)
    raw = TILE_SIZE * TILE_SIZE * 4
    if compact:
        packed = lzw_streams(blocks, predictor=True)
        return [tiff_tile(s, TILE_SIZE, TILE_SIZE, dtype, LZW, predictor=True) if len(s) < raw
                else _plain(b) for s, b in zip(packed, blocks, strict=True)]
    bits = blocks.view(np.uint32)  # NaN runs compare equal as bits
    runs = np.count_nonzero(bits[:, :, 1:] == bits[:, :, :-1], axis=(1, 2)) / bits[0, :, 1:].size
    repeat = np.flatnonzero(runs >= LZW_MIN_RUNS)
    streams = dict(zip(repeat.tolist(), lzw_streams(blocks[repeat], predictor=False), strict=True))
    return [tiff_tile(streams[k], TILE_SIZE, TILE_SIZE, dtype, LZW) if k in streams else _plain(b)
            for k, b in enumerate(blocks)]


def _plain(block: np.ndarray) -> bytes:
    return tiff_tile(np.ascontiguousarray(block, dtype="<f4").tobytes(), TILE_SIZE, TILE_SIZE, "float32", NONE)


def tile_stats(values: np.ndarray) -> Stats:
    """(min, max, mean, std) of a tile's valid cells (``values`` non-empty), as the tile
    ancillary table records them."""
    return (float(values.min()), float(values.max()), float(values.mean(dtype=np.float64)),
            float(values.std(dtype=np.float64)))


@numba.njit(cache=True, nogil=True)
def _tiles_stats(blocks, missing):  # pragma: no cover - compiled
    """(valid cells, min, max, mean, std) of each tile's valid cells (two passes, float64)."""
    n = blocks.shape[0]
    stats = np.full((n, 5), np.nan)
    for t in range(n):
        b, m = blocks[t].ravel(), missing[t].ravel()
        count, lo, hi, total = 0, np.inf, -np.inf, 0.0
        for i in range(b.size):
            if not m[i]:
                v = np.float64(b[i])
                count += 1
                total += v
                lo = min(lo, v)
                hi = max(hi, v)
        stats[t, 0] = count
        if count == 0:
            continue
        mean = total / count
        dev = 0.0
        for i in range(b.size):
            if not m[i]:
                d = np.float64(b[i]) - mean
                dev += d * d
        stats[t, 1], stats[t, 2], stats[t, 3], stats[t, 4] = lo, hi, mean, np.sqrt(dev / count)
    return stats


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
    cols = -(-out.shape[1] // TILE_SIZE)
    blocks, gone = _as_tiles(out, _fill(dtype, nodata)), _as_tiles(missing, True)
    stats = _tiles_stats(blocks, gone)
    keep = np.flatnonzero((stats[:, 0] > 0) | (nodata is None and dtype == "float32"))
    blobs = _blobs(blocks[keep], dtype, compact=compact)
    for k, blob in zip(keep.tolist(), blobs, strict=True):
        s = stats[k]
        tile_stat: Stats = (float(s[1]), float(s[2]), float(s[3]), float(s[4])) if s[0] > 0 else (None,) * 4
        yield (k // cols) * TILE_SIZE, (k % cols) * TILE_SIZE, blob, tile_stat
