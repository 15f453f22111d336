"""Overview tiles of a coverage, built from its full-resolution strips as they stream past.

GDAL's overview build read every full-resolution tile back out of the file and stored the
overview tiles LZW-compressed without a predictor, larger than the plain floats of a risk
map. Here each strip is reduced where it is read (:func:`reduce_strip`, in the worker
thread), and each overview level keeps one tile row of partial sums, or of picked cells,
until every strip under it has passed (:class:`Pyramid`, in the storing thread): the
memory held is a tile row per level, whatever the raster's size.

Continuous bands average their valid cells, as GDAL's ``average``; integer and categorical
bands take the cell under each overview cell's centre, as GDAL's ``nearest``. An average is
stored with no more mantissa bits than the cells it averages use (:data:`MIN_AVERAGE_BITS` at
least): the float bands of a risk map with uncertainty keep 12 of float32's 23, and their
averages' last bits would be noise that LZW cannot shrink (they took as many bytes as the
full resolution's); a DTM's cells use every bit, and so do its averages.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from gisslip.export.tables import TILE_SIZE
from gisslip.export.tile_codec import Stats, encoded_tiles
from gisslip.floatbits import FLOAT32_MANTISSA_BITS, keep_mantissa_bits

#: The fewest mantissa bits an average keeps (relative 1.2e-4), however few its cells use.
MIN_AVERAGE_BITS = 12
#: An overview tile: (level index, tile row, tile column, blob, statistics).
OverviewTile = tuple[int, int, int, bytes, Stats]


def overview_factors(height: int, width: int) -> tuple[int, ...]:
    """Factors 2, 4, ... while the longer side keeps at least one tile's cells (as GDAL's
    ``gdaladdo`` levels down to one tile)."""
    factors, f = [], 2
    while max(height, width) / f >= TILE_SIZE:
        factors.append(f)
        f *= 2
    return tuple(factors)


def nearest_index(n: int, f: int) -> np.ndarray:
    """Full-resolution index under each overview cell's centre, the last clamped to the raster."""
    return np.minimum(np.arange(-(-n // f)) * f + f // 2, n - 1)


@dataclasses.dataclass(frozen=True)
class Piece:
    """One strip's share of one overview level: cells from overview row ``row``, column ``col``.

    Averaged levels: ``values`` are sums of the valid cells (float64), ``counts`` how many.
    Picked levels: ``values`` are the picked cells, ``counts`` 1 where valid.
    """

    level: int
    row: int
    col: int
    values: np.ndarray
    counts: np.ndarray


def _sum_pairs(a: np.ndarray, row: int, col: int) -> tuple[np.ndarray, int, int]:
    """Sums of the 2 x 2 cells of the next level of an array whose first cell is at level index
    ``(row, col)`` (a first row or column of odd index pairs with none), and its first index."""
    top, left = row % 2, col % 2
    h, w = a.shape
    rows, cols = h + top + (h + top) % 2, w + left + (w + left) % 2
    if (rows, cols) != (h, w):
        padded = np.zeros((rows, cols), a.dtype)
        padded[top:top + h, left:left + w] = a
        a = padded
    # four strided views added: six times faster than a reshaped sum or np.add.reduceat
    return a[0::2, 0::2] + a[1::2, 0::2] + a[0::2, 1::2] + a[1::2, 1::2], row // 2, col // 2


def reduce_strip(values: np.ndarray, missing: np.ndarray, row: int, col: int, shape: tuple[int, int],
                 factors: Sequence[int], average: bool) -> list[Piece]:
    """The pieces of every overview level under one strip (``values`` in the coverage's
    dtype, at full-resolution ``row``, ``col`` of a raster of ``shape``).

    Averages cascade: the sums of level ``2f`` are sums of 2 x 2 cells of level ``f``'s
    (the cells nest; a strip starting at an odd index of a level pairs its first row alone).
    """
    pieces: list[Piece] = []
    h, w = values.shape
    if average:
        if list(factors) != [2 ** (k + 1) for k in range(len(factors))]:
            raise ValueError(f"expected overview factors 2, 4, 8, ..., got {list(factors)}")
        r, c = row, col
        if factors and row % 2 == 0 and col % 2 == 0:  # the first level in one compiled pass
            from gisslip.export.tiff_lzw import first_sums

            sums, counts = first_sums(values, missing)
            r, c = row // 2, col // 2
            pieces.append(Piece(0, r, c, sums, counts))
        else:
            sums = np.where(missing, 0.0, values.astype(np.float64))
            counts = (~missing).astype(np.int32)
        for k in range(len(pieces), len(factors)):  # each level from the one before
            sums, _, _ = _sum_pairs(sums, r, c)
            counts, r, c = _sum_pairs(counts, r, c)
            pieces.append(Piece(k, r, c, sums, counts))
        return pieces
    for k, f in enumerate(factors):
        ri, ci = nearest_index(shape[0], f), nearest_index(shape[1], f)
        rsel = np.flatnonzero((ri >= row) & (ri < row + h))
        csel = np.flatnonzero((ci >= col) & (ci < col + w))
        if rsel.size and csel.size:
            rr, cc = ri[rsel] - row, ci[csel] - col
            pieces.append(Piece(k, int(rsel[0]), int(csel[0]), values[rr[:, None], cc[None, :]],
                                (~missing[rr[:, None], cc[None, :]]).astype(np.int32)))
    return pieces


class _Level:
    """One overview level: the tile row being filled."""

    def __init__(self, factor: int, shape: tuple[int, int], average: bool, dtype: str) -> None:
        self.factor, self.average = factor, average
        self.full_height = shape[0]
        self.height, self.width = -(-shape[0] // factor), -(-shape[1] // factor)
        rows = min(TILE_SIZE, self.height)
        self.values = np.zeros((rows, self.width), np.float64 if average else dtype)
        self.counts = np.zeros((rows, self.width), np.int32)
        self.tile_row = 0
        self.last_pick = nearest_index(shape[0], factor)

    def place(self, piece: Piece) -> None:
        r0 = piece.row - TILE_SIZE * self.tile_row
        rows, cols = piece.values.shape
        if r0 < 0 or r0 + rows > self.values.shape[0]:
            raise RuntimeError(f"overview piece at row {piece.row} outside tile row {self.tile_row}")
        region = np.s_[r0:r0 + rows, piece.col:piece.col + cols]
        if self.average:
            self.values[region] += piece.values
            self.counts[region] += piece.counts
        else:
            self.values[region] = piece.values
            self.counts[region] = piece.counts

    def rows_needed(self) -> int:
        """Full-resolution rows the current tile row needs."""
        last = min(TILE_SIZE * (self.tile_row + 1), self.height) - 1
        if self.average:
            return min(self.full_height, (last + 1) * self.factor)
        return int(self.last_pick[last]) + 1

    @property
    def done(self) -> bool:
        return TILE_SIZE * self.tile_row >= self.height

    def take_row(self) -> tuple[int, np.ndarray, np.ndarray]:
        """(tile row, values, missing) of the filled tile row; the buffer is reset for the next."""
        rows = min(TILE_SIZE, self.height - TILE_SIZE * self.tile_row)
        counts = self.counts[:rows]
        missing = counts == 0
        if self.average:
            with np.errstate(invalid="ignore", divide="ignore"):
                values = self.values[:rows] / np.maximum(counts, 1)
        else:
            values = self.values[:rows].copy()
        row = self.tile_row
        self.values.fill(0)
        self.counts.fill(0)
        self.tile_row += 1
        return row, values, missing.copy()


class Pyramid:
    """The overview levels of one coverage (``factors``), filled piece by piece."""

    def __init__(self, shape: tuple[int, int], factors: Sequence[int], *, average: bool, dtype: str,
                 nodata: float | None) -> None:
        self.dtype, self.nodata, self.average = dtype, nodata, average
        self.levels = [_Level(f, shape, average, dtype) for f in factors]
        self.bits = 0  # the most mantissa bits a strip's cells used so far

    def add(self, pieces: Sequence[Piece], done_rows: int, bits: int = FLOAT32_MANTISSA_BITS) -> list[OverviewTile]:
        """Place a strip's pieces (its cells using ``bits`` mantissa bits); return the tiles of
        every tile row whose full-resolution rows are all among the first ``done_rows``."""
        self.bits = max(self.bits, bits)
        for piece in pieces:
            self.levels[piece.level].place(piece)
        tiles: list[OverviewTile] = []
        for k, level in enumerate(self.levels):
            while not level.done and level.rows_needed() <= done_rows:
                row, values, missing = level.take_row()
                tiles.extend((k, row, tc, blob, stats) for tc, blob, stats in self._encode_row(values, missing))
        return tiles

    def _encode_row(self, values: np.ndarray, missing: np.ndarray):
        fill = self.nodata if self.nodata is not None else (np.nan if self.dtype == "float32" else 0)
        out = np.where(missing, fill, values).astype(self.dtype)
        if self.average and self.dtype == "float32" and self.bits < FLOAT32_MANTISSA_BITS:
            keep_mantissa_bits(out, max(self.bits, MIN_AVERAGE_BITS))
            out[missing] = fill
        for _, tc, blob, stats in encoded_tiles(out, missing, self.dtype, self.nodata):
            yield tc // TILE_SIZE, blob, stats
