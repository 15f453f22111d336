"""The block writer: each block's compressed tiles appended in file order, then the COG's directories put in front.

Per target (one per heading) the block pass appends every block's full-resolution tiles,
framed as GDAL's COG layout frames them, to a data file beside the target, in row-major
order (blocks arrive in any order and wait for their turn), and assembles each overview
level tile row by tile row from the blocks' pieces (nearest: the cell under each overview
cell's centre; averaging expert indices or flag bits would mean nothing) into a level file.
At the end :meth:`BlockWriter.finish` builds the header (TIFF header, GDAL's ghost area,
every IFD, the tile indices) and the overview data, smallest first, and puts them in front
of the full-resolution data without copying it (``FALLOC_FL_INSERT_RANGE`` on Linux file
systems that have it; elsewhere the data is copied once, as bytes). Nothing appears at a
target until its file is complete; a kill leaves pid-tagged temporaries that the next
write of the target removes (:mod:`gisslip._atomic`).
"""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from gisslip._atomic import atomic_path, clean_stale_temporaries, temporary_stem
from gisslip.errors import InputError
from gisslip.riskmap.bands import N_FLAG_VALUES, TILE, Heading
from gisslip.riskmap.block import Window
from gisslip.riskmap.encode import (
    COMPRESS,
    EncodedBlock,
    Piece,
    Placement,
    TileLayout,
    check_layout,
    overview_index,
    tiles_across,
)
from gisslip.riskmap.filespace import fs_block, insert_front, squeeze
from gisslip.riskmap.grid import Grid
from gisslip.riskmap.tiff import CLASSIC_LIMIT, Image, Tags, directories, encode_tiles, framed, read_tags

__all__ = ["BlockWriter", "COMPRESS", "output_paths", "overview_factors", "prepend", "INSERT_RANGE_MIN_BYTES"]

#: Maps of fewer bytes have their header put in front by a copy, not by the file system's
#: insert range (which first writes the file's dirty pages to disk); the file is the same.
INSERT_RANGE_MIN_BYTES = 256 << 20


def output_paths(output: Path, headings: Sequence[Heading]) -> list[Path]:
    """The file of each heading: ``output`` for one, ``OUT_h90.tif``, ``OUT_worst.tif``, ... for several."""
    if len(headings) == 1:
        return [output]
    names = []
    for h in headings:
        tag = "worst" if h == "worst" else f"h{float(h):05.1f}".replace(".", "p").replace("p0", "")
        names.append(output.with_name(f"{output.stem}_{tag}{output.suffix}"))
    if len(set(names)) != len(names):  # file names carry headings to 0.1 deg
        raise InputError(f"headings {list(headings)} name the same file; give headings at least 0.1 deg apart",
                         source="heading")
    return names


def overview_factors(width: int, height: int) -> list[int]:
    """Overview factors 2, 4, ... down to about half a tile."""
    factors, f = [], 2
    while max(width, height) / f >= TILE / 2 and min(width, height) / f >= 1:
        factors.append(f)
        f *= 2
    return factors


class _Level:
    """One overview level of one target: the tile row being filled, and the tiles written so far."""

    def __init__(self, f: int, layout: TileLayout, n_bands: int, path: Path):
        self.factor, self.path = f, path
        self.height, self.width = layout.overview_shape(f)
        self.rows_full = overview_index(layout.height, f)  # full-resolution row under each overview row
        self.buffer = np.full((n_bands, min(TILE, self.height), self.width), np.nan, np.float32)
        self.tile_row = 0
        across, down = tiles_across(self.width), tiles_across(self.height)
        self.offsets = np.zeros((n_bands, down, across), np.int64)
        self.counts = np.zeros((n_bands, down, across), np.int64)
        self.file: BinaryIO = open(path, "wb")  # closed by close()

    def place(self, piece: Piece) -> None:
        r0 = piece.row - TILE * self.tile_row
        rows, cols = piece.data.shape[1:]
        if r0 < 0 or r0 + rows > self.buffer.shape[1]:
            raise RuntimeError(f"overview piece at row {piece.row} outside tile row {self.tile_row}")
        self.buffer[:, r0:r0 + rows, piece.col:piece.col + cols] = piece.data

    def flush_done(self, done_rows: int, creation: Mapping[str, Any]) -> None:
        """Write every tile row whose cells all lie in the first ``done_rows`` full-resolution rows."""
        while self.tile_row < self.offsets.shape[1]:
            last = min(TILE * (self.tile_row + 1), self.height) - 1
            if self.rows_full[last] >= done_rows:
                return
            rows = last + 1 - TILE * self.tile_row
            for b, band in enumerate(encode_tiles(self.buffer[:, :rows], creation)):
                for tx, tile in enumerate(band):
                    self.offsets[b, self.tile_row, tx] = self.file.tell() + 4
                    self.counts[b, self.tile_row, tx] = len(tile)
                    self.file.write(framed(tile))
            self.tile_row += 1

    def close(self) -> None:
        self.file.close()


class _Target:
    """The data file, tile index and overview levels of one output file."""

    def __init__(self, target: Path, layout: TileLayout, n_bands: int, stack: contextlib.ExitStack):
        target.parent.mkdir(parents=True, exist_ok=True)
        clean_stale_temporaries(target)
        base = temporary_stem(target)
        self.target = target
        self.data_path = base.with_name(base.name + ".blocks.tif")
        stack.callback(self.data_path.unlink, missing_ok=True)
        self.data: BinaryIO = open(self.data_path, "wb")  # closed by close()
        across, down = tiles_across(layout.width), tiles_across(layout.height)
        self.offsets = np.zeros((n_bands, down, across), np.int64)
        self.counts = np.zeros((n_bands, down, across), np.int64)
        self.regions: list[tuple[int, int, int, int, int]] = []  # placed blocks: row, col, tiles, start, bytes
        self.levels = []
        for f in layout.factors:
            path = base.with_name(base.name + f".ov{f}.tiles")
            stack.callback(path.unlink, missing_ok=True)
            self.levels.append(_Level(f, layout, n_bands, path))

    def append(self, window: Window, tiles: bytes | memoryview, sizes: np.ndarray, pieces: Sequence[Piece],
               region: int | None = None) -> None:
        """Record a block's tiles (appended here, or already in the reserved ``region`` from that
        offset) and place its overview pieces."""
        col, row = window[0] // TILE, window[1] // TILE
        start = self.data.tell() if region is None else region
        at = start + 4 + np.concatenate([[0], np.cumsum(sizes.ravel() + 8)[:-1]]).reshape(sizes.shape)
        self.offsets[:, row, col:col + sizes.shape[1]] = at
        self.counts[:, row, col:col + sizes.shape[1]] = sizes
        if region is None:
            self.data.write(tiles)
        else:
            self.regions.append((row, col, sizes.shape[1], region, int((sizes + 8).sum())))
        by_factor = {p.factor: p for p in pieces}
        for level in self.levels:
            if level.factor in by_factor:
                level.place(by_factor[level.factor])

    def squeeze(self) -> None:
        """Close the gaps the reserved regions left, and move the tile offsets with the data."""
        if not self.regions:
            return
        _, _, _, starts, used = zip(*self.regions, strict=True)
        new = squeeze(self.data_path, starts, used)
        for (row, col, n, start, _), to in zip(self.regions, new.tolist(), strict=True):
            self.offsets[:, row, col:col + n] += to - start

    def close(self) -> None:
        self.data.close()
        for level in self.levels:
            level.close()


class BlockWriter:
    """Cloud Optimized GeoTIFFs (one per heading) written block by block (see the module doc).

    Use :meth:`open`, :meth:`add` per encoded block, then :meth:`finish` (or :meth:`abort`).
    ``cog=False`` writes no overviews.
    ``open(windows, placed=True)`` reserves a region of the data files for each block
    (:meth:`placement`), which whoever encodes the block writes itself, in any order; the
    gaps left are collapsed out when the blocks are in (:mod:`~gisslip.riskmap.filespace`).
    """

    def __init__(self, targets: Sequence[Path], grid: Grid, tags: Sequence[Mapping[str, str]], *,
                 bands: Sequence[tuple[str, str, str]], compress: str, cog: bool, predictor: bool = False):
        self.paths = [Path(t) for t in targets]
        self.grid, self.tags, self.bands = grid, list(tags), tuple(bands)
        factors = tuple(overview_factors(grid.width, grid.height)) if cog else ()
        self.layout = TileLayout(grid.width, grid.height, factors, compress, predictor)
        self.stack = contextlib.ExitStack()
        self.flag_counts = np.zeros((len(self.paths), N_FLAG_VALUES), np.int64)
        self.targets: list[_Target] = []
        self._order: dict[Window, int] = {}
        self._waiting: dict[int, EncodedBlock] = {}
        self._next = 0
        #: Blocks taken from the maps an update replaces (set by the render).
        self.reused = 0
        self._regions: np.ndarray | None = None  # placed: each block's reserved start, then the end
        #: Where a dask worker stores a block (beside the first target; see :meth:`block_path`).
        self.block_stem = temporary_stem(self.paths[0])

    def open(self, windows: Sequence[Window], *, placed: bool = False) -> BlockWriter:
        """Create the data files; ``windows`` are the blocks in file order."""
        check_layout(windows, self.layout)
        self._order = {w: i for i, w in enumerate(windows)}
        try:
            for path in self.paths:
                self.targets.append(_Target(path, self.layout, len(self.bands), self.stack))
        except BaseException as exc:
            self.abort(exc)
            raise
        if placed:
            self._regions = self._reserve(windows)
        return self

    def _reserve(self, windows: Sequence[Window]) -> np.ndarray:
        """Room for each block's framed tiles however badly they compress (GDAL's codecs grow
        data at most 1.5x, LZW's 12-bit codes), in whole file-system blocks."""
        block = fs_block(self.targets[0].data_path)
        need = np.array([tiles_across(w[2]) for w in windows], np.int64) * len(self.bands) * (2 * TILE * TILE * 4 + 64)
        room = -(-need // block) * block
        return np.concatenate([[0], np.cumsum(room)]).astype(np.int64)

    def placement(self, window: Window) -> Placement:
        """Where the block at ``window`` writes its tiles (``open(..., placed=True)``)."""
        if self._regions is None:
            raise RuntimeError("the writer was not opened with placed=True")
        i = self._order[window]
        return Placement(tuple(str(t.data_path) for t in self.targets), int(self._regions[i]),
                         int(self._regions[i + 1] - self._regions[i]))

    def block_path(self, window: Window) -> Path:
        """A file for one encoded block (removed when the client has appended it)."""
        path = self.block_stem.with_name(f"{self.block_stem.name}.b{self._order[window]:06d}.tiles")
        self.stack.callback(path.unlink, missing_ok=True)  # a failed run leaves none behind
        return path

    def add(self, encoded: EncodedBlock) -> None:
        """Append an encoded block once every block before it in file order is in."""
        self._waiting[self._order[encoded.window]] = encoded
        while self._next in self._waiting:
            self._append(self._waiting.pop(self._next))
            self._next += 1

    def _append(self, enc: EncodedBlock) -> None:
        col, row, width, height = enc.window
        region = None
        if self._regions is not None:
            if not enc.placed:  # encoded here: this process writes it into its region
                enc = enc.place(self.placement(enc.window))
            region = int(self._regions[self._order[enc.window]])
        for k, t in enumerate(self.targets):
            t.append(enc.window, enc.tiles[k], enc.sizes[k], enc.pieces[k], region)
            if col + width == self.grid.width:  # the last block of its row
                for level in t.levels:
                    level.flush_done(row + height, self.layout.creation())
        self.flag_counts += enc.flag_counts

    def close_blocks(self) -> None:
        """Close the data files (every block must be in)."""
        if self._waiting or self._next != len(self._order):
            raise RuntimeError(f"{len(self._order) - self._next} blocks were not written")
        for t in self.targets:
            t.close()
            t.squeeze()

    def finish(self) -> None:
        """Put each file's header and overviews in front of its data and move it onto its target."""
        try:
            template = self._template()
            # every file complete before any is renamed onto its target: a failure (a full
            # disk) in the third map of five leaves all five earlier maps as they were
            with contextlib.ExitStack() as renames:
                for t in self.targets:
                    header, overview_files, main_start = self._header(t, template)
                    part = renames.enter_context(atomic_path(t.target))
                    os.replace(t.data_path, part)
                    # shifting a file's extents makes ext4 write its dirty pages out first (0.3 s a
                    # 15 MB map on a busy disk): a small file's bytes are copied in memory instead
                    prepend(part, header, overview_files, main_start,
                            insert=os.path.getsize(part) >= INSERT_RANGE_MIN_BYTES)
        except BaseException as exc:
            self.abort(exc)
            raise
        self.stack.close()

    def _template(self) -> list[Tags]:
        """Each target's georeferencing and metadata tags, as GDAL writes them for this grid."""
        from rasterio.io import MemoryFile

        out = []
        g = self.grid
        for tags in self.tags:
            with MemoryFile() as mem:
                with mem.open(driver="GTiff", width=g.width, height=g.height, count=len(self.bands),
                              dtype="float32", crs=g.crs_wkt, transform=g.transform, nodata=np.nan, tiled=True,
                              blockxsize=TILE, blockysize=TILE, interleave="band", sparse_ok=True, bigtiff="no",
                              **self.layout.creation()) as ds:
                    for i, (name, desc, unit) in enumerate(self.bands):
                        ds.set_band_description(i + 1, desc)
                        ds.set_band_unit(i + 1, unit)
                        ds.update_tags(i + 1, NAME=name)
                    ds.update_tags(**tags)
                out.append(read_tags(mem.getbuffer()))
        return out

    def _header(self, t: _Target, templates: list[Tags]) -> tuple[bytes, list[tuple[Path, int]], int]:
        """The directories of ``t``, the overview files with where each starts, and where the data starts."""
        template = templates[self.targets.index(t)]
        main_bytes = os.path.getsize(t.data_path)
        sizes = [os.path.getsize(level.path) for level in t.levels]
        block = fs_block(t.data_path)
        for bigtiff in (False, True):
            images = [Image(self.grid.width, self.grid.height, t.offsets.ravel(), t.counts.ravel())]
            images += [Image(lv.width, lv.height, lv.offsets.ravel(), lv.counts.ravel(), overview=True)
                       for lv in t.levels]
            head = len(directories(template, images, bigtiff))
            starts, at = {}, head
            for i in reversed(range(len(t.levels))):  # the smallest overview first
                starts[i], at = at, at + sizes[i]
            main_start = -(-at // block) * block  # whole file-system blocks: the data moves without a copy
            if bigtiff or main_start + main_bytes <= CLASSIC_LIMIT:
                break
        images[0].offsets = t.offsets.ravel() + main_start
        for i, lv in enumerate(t.levels):
            images[i + 1].offsets = lv.offsets.ravel() + starts[i]
        header = directories(template, images, bigtiff)
        return header, [(t.levels[i].path, starts[i]) for i in starts], main_start

    def abort(self, exc: BaseException) -> None:
        for t in self.targets:
            with contextlib.suppress(OSError):
                t.close()
        self.stack.__exit__(type(exc), exc, exc.__traceback__)


def prepend(path: Path, header: bytes, parts: Sequence[tuple[Path, int]], data_start: int, *,
            insert: bool = True) -> None:
    """Put ``header`` at byte 0 of ``path``, each file of ``parts`` at its offset, zeros up to
    ``data_start``, and the file's old content after it.

    With ``insert`` (and a Linux file system that has ``FALLOC_FL_INSERT_RANGE``, e.g. ext4,
    XFS) the old content is shifted by the file system without being read or copied;
    otherwise it is copied once.
    """
    insert_front(path, data_start, in_place=insert)
    with open(path, "r+b") as fh:
        fh.write(header)
        for part, at in sorted(parts, key=lambda p: p[1]):
            fh.seek(at)
            with open(part, "rb") as src:
                shutil.copyfileobj(src, fh, 16 << 20)
        end = fh.tell()
        if end > data_start:
            raise RuntimeError(f"header and overviews ({end} bytes) overrun the data at {data_start}")
        fh.write(b"\x00" * (data_start - end))
