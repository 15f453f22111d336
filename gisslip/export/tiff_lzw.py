"""Single-strip TIFF tiles of a GeoPackage coverage, LZW-compressed here (numba, without the GIL).

With the other compiled kernels of a large raster's strips: the tiles' statistics
(:func:`tiles_stats`) and the first overview level's sums (:func:`first_sums`). Imported
only for rasters large enough for overviews (a small export does not load numba).

Pillow compressed each Float32 tile through libtiff, about 3 ms of held-up thread a tile:
most of a HiRISE-sized export's time. Here the tiles of a strip are compressed in one
compiled call that lets go of the GIL, so the export's two worker threads compress side by
side, and each is wrapped in a TIFF header built once (one strip of the whole tile).

The LZW stream is TIFF's (TIFF 6.0 section 13, as libtiff writes it): MSB-first codes of 9 to
12 bits, a clear code first and whenever the table is full, the code width growing one
code early, end-of-information last. The floating-point predictor (TIFF Technical Note 3,
the one GDAL's reader applies): each row's bytes laid out most significant byte plane
first, then each byte replaced by its difference from the one before it in the row.
"""

from __future__ import annotations

import struct

import numba
import numpy as np

_CLEAR, _EOI, _FIRST = 256, 257, 258
#: The code after which the table is full and cleared (libtiff's ``CODE_MAX - 1``).
_FULL = 4094
#: TIFF compression codes.
NONE, LZW = 1, 5
#: TIFF SampleFormat: unsigned integer, IEEE float.
_UINT, _FLOAT = 1, 3


@numba.njit(cache=True, nogil=True)
def _put(out, pos, acc, nacc, code, nbits):  # pragma: no cover - compiled
    acc = (acc << nbits) | code
    nacc += nbits
    while nacc >= 8:
        nacc -= 8
        out[pos] = (acc >> nacc) & 0xFF
        pos += 1
    return pos, acc & ((1 << nacc) - 1), nacc


#: Slots of the open-addressing table of (prefix code, byte) -> code: a power of two over
#: four times the 3836 codes a table holds (64 KB; 1.5x as fast as libtiff's 9001 slots).
_SLOTS = 16384


@numba.njit(cache=True, nogil=True)
def _lzw(data, out, table):  # pragma: no cover - compiled
    """LZW of the bytes ``data`` into ``out`` (large enough); returns the bytes written.
    ``table``: ``_SLOTS`` of 0 (left so): key (prefix code * 256 + byte) << 12 | code."""
    pos, acc, nacc = _put(out, 0, 0, 0, _CLEAR, 9)
    nbits, maxcode, free = 9, 511, _FIRST
    mask = _SLOTS - 1
    ent = np.int64(data[0])
    for i in range(1, data.size):
        c = np.int64(data[i])
        key = (ent << 8) | c
        h = ((key * 40503) >> 7) & mask
        slot = table[h]
        while slot != 0 and (slot >> 12) != key:
            h = (h + 1) & mask
            slot = table[h]
        if slot != 0:
            ent = np.int64(slot & 0xFFF)
            continue
        # the code out: bits gathered MSB first, whole bytes written once 32 or more wait
        acc = (acc << nbits) | ent
        nacc += nbits
        if nacc >= 32:
            nacc -= 32
            word = acc >> nacc
            out[pos] = (word >> 24) & 0xFF
            out[pos + 1] = (word >> 16) & 0xFF
            out[pos + 2] = (word >> 8) & 0xFF
            out[pos + 3] = word & 0xFF
            pos += 4
            acc &= (1 << nacc) - 1
        table[h] = (key << 12) | free
        free += 1
        ent = c
        if free == _FULL:
            pos, acc, nacc = _put(out, pos, acc, nacc, _CLEAR, nbits)
            table[:] = 0
            nbits, maxcode, free = 9, 511, _FIRST
        elif free > maxcode:
            nbits += 1
            maxcode = (1 << nbits) - 1
    pos, acc, nacc = _put(out, pos, acc, nacc, ent, nbits)
    free += 1
    if free == _FULL:
        pos, acc, nacc = _put(out, pos, acc, nacc, _CLEAR, nbits)
        nbits = 9
    elif free > maxcode:
        nbits += 1
    pos, acc, nacc = _put(out, pos, acc, nacc, _EOI, nbits)
    if nacc > 0:
        out[pos] = (acc << (8 - nacc)) & 0xFF
        pos += 1
    table[:] = 0
    return pos


@numba.njit(cache=True, nogil=True)
def float_predictor(tile, out):  # pragma: no cover - compiled
    """TIFF TN3 on each row of a tile's bytes (``tile``: rows x width*4, little-endian
    float32) into ``out`` (the same shape)."""
    width = out.shape[1] // 4
    for r in range(tile.shape[0]):
        src, row = tile[r], out[r]
        for j in range(width):
            for b in range(4):
                row[(3 - b) * width + j] = src[4 * j + b]
        prev = row[0]
        for k in range(1, row.size):
            cur = row[k]
            row[k] = (cur - prev) & 0xFF
            prev = cur


@numba.njit(cache=True, nogil=True)
def _lzw_tiles(tiles, predictor):  # pragma: no cover - compiled
    """LZW of each tile's bytes (``tiles``: n x rows x rowbytes), after the float predictor
    when ``predictor``: (concatenated streams, end of each)."""
    n, rows, rowbytes = tiles.shape
    size = rows * rowbytes
    out = np.empty(n * (size + size // 2 + 16), np.uint8)
    ends = np.empty(n, np.int64)
    table = np.zeros(_SLOTS, np.uint32)
    work = np.empty((rows, rowbytes), np.uint8)
    pos = 0
    for t in range(n):
        if predictor:
            float_predictor(tiles[t], work)
            data = work.ravel()
        else:
            data = tiles[t].ravel()
        pos += _lzw(data, out[pos:], table)
        ends[t] = pos
    return out, ends


def lzw_streams(blocks: np.ndarray, *, predictor: bool) -> list[bytes]:
    """The LZW streams of tiles ``blocks`` (n x rows x columns, little-endian; ``predictor``:
    float32 only, TN3's floating-point predictor first), each as a TIFF strip holds it.

    >>> import io, numpy as np
    >>> from PIL import Image
    >>> tiles = np.arange(2 * 8 * 8, dtype=np.float32).reshape(2, 8, 8)
    >>> blob = tiff_tile(lzw_streams(tiles, predictor=True)[1], 8, 8, "float32", LZW, predictor=True)
    >>> bool((np.asarray(Image.open(io.BytesIO(blob))) == tiles[1]).all())
    True
    """
    blocks = np.ascontiguousarray(blocks)
    if blocks.dtype.byteorder == ">" or (predictor and blocks.dtype != np.float32):
        raise ValueError(f"expected little-endian tiles (float32 with the predictor), got {blocks.dtype}")
    n, rows, cols = blocks.shape
    if n == 0:
        return []
    out, ends = _lzw_tiles(blocks.view(np.uint8).reshape(n, rows, cols * blocks.itemsize), predictor)
    starts = np.concatenate([[0], ends[:-1]])
    return [out[a:b].tobytes() for a, b in zip(starts.tolist(), ends.tolist(), strict=True)]


@numba.njit(cache=True, nogil=True)
def tiles_stats(blocks, missing):  # pragma: no cover - compiled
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


@numba.njit(cache=True, nogil=True)
def first_sums(values, missing):  # pragma: no cover - compiled
    """Sums (float64) and counts of the valid cells of each 2 x 2 block of an array whose
    first cell has even indices (a last odd row or column pairs alone)."""
    h, w = values.shape
    sums = np.zeros(((h + 1) // 2, (w + 1) // 2))
    counts = np.zeros(sums.shape, np.int32)
    for i in range(h):
        for j in range(w):
            if not missing[i, j]:
                sums[i // 2, j // 2] += values[i, j]
                counts[i // 2, j // 2] += 1
    return sums, counts


def _header(width: int, height: int, dtype: str, compression: int, predictor: bool) -> tuple[bytes, int]:
    """A little-endian TIFF's header and only IFD for one strip of ``width`` x ``height``
    right after it, and where its StripByteCounts value sits."""
    item = np.dtype(dtype)
    fmt = _FLOAT if item.kind == "f" else _UINT
    tags = [(256, 4, width), (257, 4, height), (258, 3, 8 * item.itemsize), (259, 3, compression),
            (262, 3, 1), (273, 4, 0), (277, 3, 1), (278, 4, height), (279, 4, 0), (284, 3, 1)]
    if predictor:
        tags.append((317, 3, 3))
    tags.append((339, 3, fmt))
    data_at = 8 + 2 + 12 * len(tags) + 4
    ifd = bytearray(struct.pack("<2sHIH", b"II", 42, 8, len(tags)))
    counts_at = 0
    for tag, kind, value in tags:
        if tag == 273:
            value = data_at
        if tag == 279:
            counts_at = len(ifd) + 8
        ifd += struct.pack("<HHI", tag, kind, 1) + (struct.pack("<HH", value, 0) if kind == 3 else
                                                    struct.pack("<I", value))
    ifd += struct.pack("<I", 0)
    return bytes(ifd), counts_at


def tiff_tile(stream: bytes, width: int, height: int, dtype: str, compression: int, *,
              predictor: bool = False) -> bytes:
    """One TIFF of a single strip holding ``stream`` (the tile's bytes, LZW-compressed or not)."""
    head, at = _header(width, height, dtype, compression, predictor)
    return b"".join((head[:at], struct.pack("<I", len(stream)), head[at + 4:], stream))
