"""TIFF bytes: compressed tiles, the tags of a GDAL-written template, and a COG's directories.

The risk map's writer lays the Cloud Optimized GeoTIFF out itself (GDAL's COG layout: the
ghost area, every IFD and tile index before the data, overviews smallest first, then the
full resolution; each tile with a 4-byte size before it and its last 4 bytes repeated after
it). ZSTD and DEFLATE tiles are compressed here, a tile at a time (the same zstd frame and
zlib stream libtiff writes and reads); LZW tiles by GDAL through an in-memory GeoTIFF. The
georeferencing and metadata tags GDAL writes are copied from a tiny template.

Why not GDAL for every codec: its in-memory GeoTIFF allocates and frees a block cache of
~25 MB per block, and on a dask worker (whose nanny sets ``MALLOC_TRIM_THRESHOLD_``, which
turns off glibc's adaptive mmap threshold) every such buffer is a fresh mapping, faulted in
page by page: the workers spent twice the system time of one process.
"""

from __future__ import annotations

import dataclasses
import struct
import warnings
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from gisslip.riskmap.bands import TILE

#: TIFF field types -> bytes per value.
_TYPE_SIZE = {1: 1, 2: 1, 3: 2, 4: 4, 5: 8, 6: 1, 7: 1, 8: 2, 9: 4, 10: 8, 11: 4, 12: 8, 16: 8, 17: 8, 18: 8}
_SHORT, _LONG, _LONG8 = 3, 4, 16
NEW_SUBFILE_TYPE, IMAGE_WIDTH, IMAGE_LENGTH = 254, 256, 257
TILE_WIDTH, TILE_LENGTH, TILE_OFFSETS, TILE_BYTE_COUNTS = 322, 323, 324, 325
#: Tags that describe one image's size and data: each IFD writes its own.
STRUCTURAL = frozenset({NEW_SUBFILE_TYPE, IMAGE_WIDTH, IMAGE_LENGTH, 273, 278, 279, TILE_WIDTH, TILE_LENGTH,
                        TILE_OFFSETS, TILE_BYTE_COUNTS})
#: Georeferencing and GDAL metadata: the full-resolution image's only (GDAL reads them there).
DATASET_ONLY = frozenset({33550, 33922, 34264, 34735, 34736, 34737, 42112})
#: GDAL's ghost area of a COG (``cog.rst``): what a reader may rely on.
GHOST = ("LAYOUT=IFDS_BEFORE_DATA\nBLOCK_ORDER=ROW_MAJOR\nBLOCK_LEADER=SIZE_AS_UINT4\n"
         "BLOCK_TRAILER=LAST_4_BYTES_REPEATED\nKNOWN_INCOMPATIBLE_EDITION=NO\n ")
#: The largest file a classic (32-bit offset) TIFF can address.
CLASSIC_LIMIT = 2**32 - 1

Tags = dict[int, tuple[int, int, bytes]]  # tag -> (field type, count, little-endian value bytes)
#: GDAL's ``PREDICTOR`` of TIFF's floating-point predictor (Technical Note 3).
FLOAT_PREDICTOR = 3


def read_tags(data: bytes | memoryview) -> Tags:
    """The first IFD of a classic little-endian TIFF (what GDAL writes for a small file)."""
    if bytes(data[:4]) != b"II*\x00":
        raise ValueError("expected a classic little-endian TIFF")
    (ifd,) = struct.unpack_from("<I", data, 4)
    (n,) = struct.unpack_from("<H", data, ifd)
    tags: Tags = {}
    for i in range(n):
        tag, typ, count, value = struct.unpack_from("<HHII", data, ifd + 2 + 12 * i)
        size = _TYPE_SIZE[typ] * count
        start = ifd + 2 + 12 * i + 8 if size <= 4 else value
        tags[tag] = (typ, count, bytes(data[start:start + size]))
    return tags


def tag_array(tags: Tags, tag: int) -> np.ndarray:
    """An integer tag's values."""
    typ, count, raw = tags[tag]
    return np.frombuffer(raw, {_SHORT: "<u2", _LONG: "<u4", _LONG8: "<u8"}[typ], count).astype(np.int64)


def encode_tiles(bands: np.ndarray, creation: Mapping[str, Any]) -> list[list[bytes]]:
    """Compress one row of tiles of ``bands`` (float32, (n_bands, rows <= 512, cols)).

    Returns, per band, the compressed tiles from west to east (a GeoTIFF's tiles are always
    whole: the last column and a short last row are padded with zeros, as GDAL pads them).
    """
    n_bands, rows, cols = bands.shape
    if rows > TILE:
        raise ValueError(f"expected one row of tiles, got {rows} rows")
    compress = _tile_codec(creation)
    if compress is None:
        return _gdal_tiles(bands, creation)
    tile = np.zeros((TILE, TILE), np.float32)  # whole tiles, little-endian as the TIFF header says
    predict = _predictor(creation)
    out = []
    for b in range(n_bands):
        row = []
        for c in range(0, cols, TILE):
            n = min(TILE, cols - c)
            if n < TILE or rows < TILE:
                tile[:] = 0.0
            tile[:rows, :n] = bands[b, :, c:c + n]
            row.append(compress(predict(tile)))
        out.append(row)
    return out


def _predictor(creation: Mapping[str, Any]) -> Any:
    """A tile's bytes as the codec takes them: after TIFF's floating-point predictor where the
    creation options ask for it (GDAL's ``PREDICTOR=3``), else as they are."""
    if int(creation.get("predictor", 1)) != FLOAT_PREDICTOR:
        return lambda tile: tile.data
    from gisslip.export.tiff_lzw import float_predictor  # the GeoPackage's coverage tiles use it too

    work = np.empty((TILE, TILE * 4), np.uint8)

    def predicted(tile: np.ndarray) -> memoryview:
        float_predictor(tile.view(np.uint8).reshape(TILE, TILE * 4), work)
        return work.data

    return predicted


def _tile_codec(creation: Mapping[str, Any]) -> Any:
    """The tile compressor of GDAL creation options, or None where GDAL must encode."""
    name = str(creation.get("compress", "")).lower()
    if name == "zstd":
        import zstandard

        return zstandard.ZstdCompressor(level=int(creation.get("zstd_level", 9))).compress
    if name == "deflate":
        import zlib

        level = int(creation.get("zlevel", 6))
        return lambda data: zlib.compress(data, level)
    return None


def _gdal_tiles(bands: np.ndarray, creation: Mapping[str, Any]) -> list[list[bytes]]:
    """The tiles as GDAL encodes them in an in-memory GeoTIFF."""
    from rasterio.errors import NotGeoreferencedWarning
    from rasterio.io import MemoryFile

    n_bands, rows, cols = bands.shape
    with MemoryFile() as mem, warnings.catch_warnings():
        warnings.simplefilter("ignore", NotGeoreferencedWarning)  # only the tiles are kept
        with mem.open(driver="GTiff", width=cols, height=rows, count=n_bands, dtype="float32", tiled=True,
                      blockxsize=TILE, blockysize=TILE, interleave="band", bigtiff="no", **creation) as ds:
            ds.write(bands)
        data = mem.getbuffer()
        tags = read_tags(data)
        offsets, counts = tag_array(tags, TILE_OFFSETS), tag_array(tags, TILE_BYTE_COUNTS)
        across = -(-cols // TILE)
        return [[bytes(data[o:o + c]) for o, c in zip(offsets[b * across:(b + 1) * across],
                                                      counts[b * across:(b + 1) * across], strict=True)]
                for b in range(n_bands)]


def framed_run(tiles: Iterable[bytes]) -> bytes:
    """Tiles one after another as a COG stores them (:func:`framed`), in one allocation."""
    parts: list[bytes] = []
    for t in tiles:
        parts += (struct.pack("<I", len(t)), t, t[-4:])
    return b"".join(parts)


def framed(tile: bytes) -> bytes:
    """A tile as a COG stores it: its size (uint32) before it, its last 4 bytes again after it."""
    return framed_run((tile,))


@dataclasses.dataclass
class Image:
    """One image of the COG (full resolution or an overview): its size and its tiles' places."""

    width: int
    height: int
    offsets: np.ndarray  # per tile (band-major, then row-major), bytes from the start of the file
    counts: np.ndarray
    overview: bool = False


def ghost_area(header_size: int) -> bytes:
    """GDAL's structural metadata after the TIFF header, padded so that the first IFD is 8-byte aligned."""
    body = GHOST
    while (header_size + 43 + len(body)) % 8:
        body += " "
    return f"GDAL_STRUCTURAL_METADATA_SIZE={len(body):06d} bytes\n{body}".encode("ascii")


def directories(template: Tags, images: Sequence[Image], bigtiff: bool) -> bytes:
    """TIFF header, ghost area, the IFDs of ``images`` in order and their out-of-line values.

    Its length does not depend on the tile offsets (so a first call with offsets 0 sizes it).
    The full-resolution IFD takes every template tag; overviews take the structural and
    format tags only.
    """
    head = b"II+\x00\x08\x00\x00\x00" + b"\x00" * 8 if bigtiff else b"II*\x00" + b"\x00" * 4
    ghost = ghost_area(len(head))
    ifd_tags = [_image_tags(template, im, bigtiff) for im in images]
    entry, count_fmt, next_fmt = (20, "<Q", "<Q") if bigtiff else (12, "<H", "<I")
    ifd_sizes = [struct.calcsize(count_fmt) + entry * len(t) + struct.calcsize(next_fmt) for t in ifd_tags]
    first = len(head) + len(ghost)
    starts = list(np.cumsum([first] + ifd_sizes[:-1]))
    values_at = first + sum(ifd_sizes)
    out = bytearray(head + ghost)
    struct.pack_into("<Q" if bigtiff else "<I", out, 8 if bigtiff else 4, first)
    values = bytearray()
    inline = 8 if bigtiff else 4
    for k, tags in enumerate(ifd_tags):
        out += struct.pack(count_fmt, len(tags))
        for tag in sorted(tags):
            typ, count, raw = tags[tag]
            if len(raw) <= inline:
                field = raw.ljust(inline, b"\x00")
            else:
                values += b"\x00" * (-len(values) % 8)  # word-aligned values
                field = struct.pack("<Q" if bigtiff else "<I", values_at + len(values))
                values += raw
            out += struct.pack("<HHQ" if bigtiff else "<HHI", tag, typ, count) + field
        nxt = int(starts[k + 1]) if k + 1 < len(ifd_tags) else 0
        out += struct.pack(next_fmt, nxt)
    return bytes(out + values)


def _image_tags(template: Tags, im: Image, bigtiff: bool) -> Tags:
    tags = {t: v for t, v in template.items() if t not in STRUCTURAL and not (im.overview and t in DATASET_ONLY)}
    offsets = np.where(im.counts > 0, im.offsets, 0)  # a tile never written stays sparse (0, 0)
    kind, dtype = (_LONG8, "<u8") if bigtiff else (_LONG, "<u4")
    tags.update({
        IMAGE_WIDTH: (_LONG, 1, struct.pack("<I", im.width)),
        IMAGE_LENGTH: (_LONG, 1, struct.pack("<I", im.height)),
        TILE_WIDTH: (_SHORT, 1, struct.pack("<H", TILE)),
        TILE_LENGTH: (_SHORT, 1, struct.pack("<H", TILE)),
        TILE_OFFSETS: (kind, len(offsets), offsets.astype(dtype).tobytes()),
        TILE_BYTE_COUNTS: (kind, len(im.counts), im.counts.astype(dtype).tobytes()),
    })
    if im.overview:
        tags[NEW_SUBFILE_TYPE] = (_LONG, 1, struct.pack("<I", 1))  # a reduced-resolution image
    return tags
