"""A computed block turned into what the file stores: compressed full-resolution tiles and overview pieces.

This runs where the block was computed (this process, or a dask worker, which then stores
the result in a block file beside the target so that only its name travels back).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gisslip.riskmap.bands import TILE
from gisslip.riskmap.block import Window
from gisslip.riskmap.tiff import FLOAT_PREDICTOR, encode_tiles, framed_run

#: GDAL creation options of each tile compression.
COMPRESS: dict[str, dict[str, Any]] = {"zstd": {"compress": "zstd", "zstd_level": 1},
                                       "deflate": {"compress": "deflate", "zlevel": 1}, "lzw": {"compress": "lzw"}}


@dataclasses.dataclass(frozen=True)
class TileLayout:
    """How blocks become tiles: the grid's size, the overview factors, the compression (picklable)."""

    width: int
    height: int
    factors: tuple[int, ...]
    compress: str
    #: TIFF's floating-point predictor before the codec (a map with uncertainty, whose float
    #: bands keep :data:`~gisslip.riskmap.bands.UNCERTAIN_MANTISSA_BITS` bits: its byte planes of
    #: zeros then cost the codec nothing).
    predictor: bool = False

    def creation(self) -> Mapping[str, Any]:
        """GDAL creation options of the tiles."""
        return creation_options(self.compress, predictor=self.predictor)

    def overview_shape(self, f: int) -> tuple[int, int]:
        """(rows, cols) of the overview by ``f``."""
        return -(-self.height // f), -(-self.width // f)


@dataclasses.dataclass
class Piece:
    """The cells of one overview level under one block: overview rows from ``row``, cols from ``col``."""

    factor: int
    row: int
    col: int
    data: np.ndarray  # float32, (bands, rows, cols)


@dataclasses.dataclass(frozen=True)
class Placement:
    """The region reserved for one block's tiles in each target's data file (picklable): a
    worker writes them there itself, so they never travel to the client."""

    paths: tuple[str, ...]  # per heading
    offset: int
    capacity: int

    def write(self, tiles: Sequence[bytes | memoryview]) -> None:
        for path, data in zip(self.paths, tiles, strict=True):
            if len(data) > self.capacity:
                raise RuntimeError(f"block of {len(data)} bytes over its reserved {self.capacity} in {path}")
            # the client created the data file; a link put in its place is not followed
            fd = os.open(path, os.O_WRONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_BINARY", 0))
            try:
                view, at = memoryview(data), 0
                while at < len(view):
                    at += os.pwrite(fd, view[at:], self.offset + at)
            finally:
                os.close(fd)


@dataclasses.dataclass
class EncodedBlock:
    """One block as the file stores it, per heading: framed tiles (band by band, west to east),
    their compressed sizes, and the overview pieces. ``placed``: the tiles are already in their
    reserved regions (:class:`Placement`) and ``tiles`` is empty."""

    window: Window
    tiles: list[bytes | memoryview]
    sizes: list[np.ndarray]  # per heading: int64 (bands, tiles across)
    pieces: list[list[Piece]]
    flag_counts: np.ndarray
    placed: bool = False

    def place(self, placement: Placement) -> EncodedBlock:
        """Write the tiles into their reserved regions; the block that remains has none."""
        placement.write(self.tiles)
        return dataclasses.replace(self, tiles=[b""] * len(self.tiles), placed=True)

    def store(self, path: Path) -> StoredBlock:
        """Write the tiles and pieces to ``path``; the returned record is all that need travel."""
        layout: list[tuple[int, int, int, int, tuple[int, ...]]] = []
        if not any(len(t) for t in self.tiles) and not any(self.pieces):  # all placed: no file
            return StoredBlock(self.window, "", [0] * len(self.tiles), self.sizes, layout, self.flag_counts,
                               self.placed)
        with open(path, "wb") as fh:
            for k, tiles in enumerate(self.tiles):
                fh.write(tiles)
                for p in self.pieces[k]:
                    fh.write(np.ascontiguousarray(p.data, np.float32).data)
                    layout.append((k, p.factor, p.row, p.col, p.data.shape))
        return StoredBlock(self.window, str(path), [len(t) for t in self.tiles], self.sizes, layout, self.flag_counts,
                           self.placed)


@dataclasses.dataclass
class StoredBlock:
    """An :class:`EncodedBlock` in a file (a few hundred bytes to pickle, however large the block)."""

    window: Window
    path: str
    tile_bytes: list[int]
    sizes: list[np.ndarray]
    pieces: list[tuple[int, int, int, int, tuple[int, ...]]]  # (heading, factor, row, col, shape)
    flag_counts: np.ndarray
    placed: bool = False

    def load(self) -> EncodedBlock:
        """Read the block back and remove its file."""
        data = b""
        if self.path:
            with open(self.path, "rb") as fh:
                data = fh.read()
            os.unlink(self.path)
        view, at = memoryview(data), 0
        tiles: list[bytes | memoryview] = []
        pieces: list[list[Piece]] = [[] for _ in self.tile_bytes]
        for k, n in enumerate(self.tile_bytes):
            tiles.append(view[at:at + n])  # a view: the bytes are read once, and written once
            at += n
            for kk, f, row, col, shape in self.pieces:
                if kk == k:
                    size = int(np.prod(shape)) * 4
                    pieces[k].append(Piece(f, row, col, np.frombuffer(view[at:at + size], np.float32).reshape(shape)))
                    at += size
        return EncodedBlock(self.window, tiles, self.sizes, pieces, self.flag_counts, self.placed)


def overview_index(n: int, f: int) -> np.ndarray:
    """Full-resolution index under each overview cell's centre (nearest), the last clamped to the raster."""
    return np.minimum(np.arange(-(-n // f)) * f + f // 2, n - 1)


def decimate(bands: np.ndarray, window: Window, f: int, layout: TileLayout) -> Piece | None:
    """The overview by ``f`` of a block: the cells under the overview cells' centres that fall in it."""
    col, row, width, height = window
    ri, ci = overview_index(layout.height, f), overview_index(layout.width, f)
    rsel = np.flatnonzero((ri >= row) & (ri < row + height))
    csel = np.flatnonzero((ci >= col) & (ci < col + width))
    if rsel.size == 0 or csel.size == 0:
        return None
    rr, cc = ri[rsel] - row, ci[csel] - col
    if (rr.size < 2 or np.all(np.diff(rr) == f)) and (cc.size < 2 or np.all(np.diff(cc) == f)):
        data = np.ascontiguousarray(bands[:, rr[0]:rr[-1] + 1:f, cc[0]:cc[-1] + 1:f])  # one strided copy
    else:
        data = bands[:, rr[:, None], cc[None, :]]
    return Piece(f, int(rsel[0]), int(csel[0]), data)


def encode_block(block: np.ndarray, flag_counts: np.ndarray, window: Window, layout: TileLayout) -> EncodedBlock:
    """Compress a computed block (``(headings, bands, rows <= 512, cols)``) and cut its overview pieces."""
    creation = layout.creation()
    tiles: list[bytes | memoryview] = []
    sizes, pieces = [], []
    for k in range(block.shape[0]):
        per_band = encode_tiles(block[k], creation)
        tiles.append(framed_run(t for band in per_band for t in band))
        sizes.append(np.array([[len(t) for t in band] for band in per_band], np.int64))
        cut = (decimate(block[k], window, f, layout) for f in layout.factors)
        pieces.append([p for p in cut if p is not None])
    return EncodedBlock(window, tiles, sizes, pieces, flag_counts)


def tiles_across(width: int) -> int:
    """Tiles in a row of an image ``width`` cells wide."""
    return -(-width // TILE)


def check_layout(windows: Sequence[Window], layout: TileLayout) -> None:
    """Blocks must be single rows of whole tiles (the writer appends each block's tiles in file order)."""
    for col, row, width, height in windows:
        if row % TILE or col % TILE or height > TILE or (width % TILE and col + width != layout.width):
            raise ValueError(f"block {(col, row, width, height)} is not one row of whole {TILE}-cell tiles")


def creation_options(compress: str, *, predictor: bool = False) -> Mapping[str, Any]:
    """GDAL creation options of a compression name (and TIFF's floating-point predictor, 3)."""
    return {**COMPRESS[compress], "predictor": FLOAT_PREDICTOR} if predictor else COMPRESS[compress]
