"""One coverage tile as the GeoPackage stores it: Float32 TIFF or 16-bit PNG, and its statistics."""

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


def tile_blob(block: np.ndarray, dtype: str, nodata: float | None, *, compact: bool = True) -> bytes:
    """A full 256 x 256 tile (an edge tile padded with nodata) as 16-bit grey PNG (``dtype``
    "uint16") or Float32 TIFF.

    With ``compact`` (the rasters large enough for overviews), a Float32 tile is
    LZW-compressed with the floating-point predictor (the coverage extension's one
    compression, and the predictor GDAL's TIFF reader applies), unless that comes out
    larger than the plain tile: on a 0.25 m risk map's expected slip it saves a fifth, on a
    DTM four fifths, where LZW alone made varied floats larger than they were. It costs
    about 1 ms a tile, which on small rasters (the demo's) outweighs the bytes saved: there
    a tile is LZW-compressed only where at least half its cells repeat their left neighbour
    (nodata, plateaus), else stored plain.
    """
    from PIL import Image

    if block.shape != (TILE_SIZE, TILE_SIZE):
        fill = nodata if nodata is not None else (np.nan if dtype == "float32" else 0)
        full = np.full((TILE_SIZE, TILE_SIZE), fill, dtype=block.dtype)
        full[:block.shape[0], :block.shape[1]] = block
        block = full
    if dtype == "uint16":
        buf = io.BytesIO()
        Image.fromarray(np.ascontiguousarray(block, dtype=np.uint16)).save(buf, format="PNG",
                                                                           compress_level=PNG_ZLEVEL)
        return buf.getvalue()
    block = np.ascontiguousarray(block, dtype=np.float32)
    image = Image.fromarray(block, mode="F")
    if not compact:
        bits = block.view(np.uint32)  # NaN runs compare equal as bits
        runs = np.count_nonzero(bits[:, 1:] == bits[:, :-1]) / bits[:, 1:].size
        return _tiff(image, compression="tiff_lzw") if runs >= LZW_MIN_RUNS else _tiff(image)
    packed = _tiff(image, compression="tiff_lzw", tiffinfo={TIFF_PREDICTOR_TAG: FLOAT_PREDICTOR})
    return packed if len(packed) < block.size * 4 else _tiff(image)


def _tiff(image: Any, **options: Any) -> bytes:
    buf = io.BytesIO()
    image.save(buf, format="TIFF", **options)
    return buf.getvalue()


def tile_stats(values: np.ndarray) -> Stats:
    """(min, max, mean, std) of a tile's valid cells (``values`` non-empty), as the tile
    ancillary table records them."""
    return (float(values.min()), float(values.max()), float(values.mean(dtype=np.float64)),
            float(values.std(dtype=np.float64)))


def encoded_tiles(out: np.ndarray, missing: np.ndarray, dtype: str, nodata: float | None, *,
                  compact: bool = True) -> Iterator[tuple[int, int, bytes, Stats]]:
    """``(row, column, blob, stats)`` of the 256 x 256 tiles of an array in the coverage's
    dtype, offsets in cells from its corner.

    A tile without a valid cell is left out, as GDAL does, where the coverage has a nodata
    value; a Float32 coverage whose nodata is NaN has none to record, and GDAL reads a
    missing tile as zeros there, so its empty tiles are stored (of NaN, a few hundred bytes).
    """
    keep_empty = nodata is None and dtype == "float32"
    for tr in range(0, out.shape[0], TILE_SIZE):
        for tc in range(0, out.shape[1], TILE_SIZE):
            ok = ~missing[tr:tr + TILE_SIZE, tc:tc + TILE_SIZE]
            block = out[tr:tr + TILE_SIZE, tc:tc + TILE_SIZE]
            if ok.any():
                yield tr, tc, tile_blob(block, dtype, nodata, compact=compact), tile_stats(block[ok])
            elif keep_empty:
                yield tr, tc, tile_blob(block, dtype, nodata, compact=compact), (None, None, None, None)
