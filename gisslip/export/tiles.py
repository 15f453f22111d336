"""The tiles of the coverages: read in strips, encoded, summarised and stored through one connection.

GDAL would build each tile through a GTiff or PNG dataset in memory, at about 2 ms a tile,
most of the export's time; here the full-resolution tiles are encoded by
:mod:`gisslip.export.tile_codec` (Float32 TIFF, LZW-compressed by a compiled LZW a strip at
a time without the GIL, or 16-bit PNG) and inserted in SQL, with their statistics from the
valid cells.

Every strip of every coverage goes through one stream: worker threads read a strip of a
raster (all its bands in one read, so a pixel-interleaved source is decoded once, not once
a band), encode and summarise its tiles, while the main thread stores the strips before
it in one transaction. Tables are created beforehand (:func:`gisslip.export.coverages.create_table`),
so reading and encoding overlap the inserts from the first strip to the last.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import queue
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from gisslip.errors import GisslipError, InputError
from gisslip.export.coverages import Coverage, strips, tile_grid
from gisslip.export.files import sqlite
from gisslip.export.pyramid import Piece, Pyramid, reduce_strip
from gisslip.export.tables import GDAL_CACHE_BYTES, OVERVIEW_MIN_SIZE, TILE_SIZE
from gisslip.export.tile_codec import Stats, encoded_tiles
from gisslip.floatbits import FLOAT32_MANTISSA_BITS, mantissa_bits_used
from gisslip.layer_raster import RasterLayer

#: Threads that read and encode strips while the main thread stores them and builds the
#: overview tiles. Two: the LZW (numba) lets go of the GIL while it compresses a strip's
#: tiles, and with the predictor's tiles two threads export a 0.25 m risk map 1.23x as fast
#: as one (91 s against 74 s for two maps, quiet machine, with Pillow's LZW then).
WORKERS = 2
#: Strips read and encoded ahead of the one being stored (bounds the memory held).
LOOKAHEAD = 3
#: GDAL threads decoding a source's compressed tiles (a strip spans several; 1.6x faster).
DECODE_THREADS = 2
#: Rows of a strip: two tile rows, so a source tiled 512 x 512 (a risk map) is decoded once.
STRIP_ROWS = 2 * TILE_SIZE

Tile = tuple[int, int, bytes, Stats]


@dataclasses.dataclass
class Strip:
    """What a worker made of one strip of one band: its encoded tiles, its share of the
    statistics and of the overview levels."""

    tiles: list[Tile]
    sample: np.ndarray
    counts: np.ndarray | None
    vmin: float
    vmax: float
    valid: int
    pieces: list[Piece] = dataclasses.field(default_factory=list)
    mantissa_bits: int = FLOAT32_MANTISSA_BITS  # the most its valid float32 cells use (the averages keep no more)


class Sources:
    """Open datasets of the rasters, ``copies`` per raster so that each worker thread reads
    through its own (a GDAL dataset is not for two threads). Opened in the calling thread
    with GDAL's multi-threaded decoding, borrowed by the workers, closed as soon as a
    raster's last strip is done (so GDAL's block cache lets go of its decoded blocks)."""

    def __init__(self, copies: int) -> None:
        self._copies = copies
        self._free: dict[int, queue.SimpleQueue[Any]] = {}
        self._open: dict[int, list[Any]] = {}

    def open(self, layer: RasterLayer) -> None:
        import rasterio

        if id(layer) in self._open:
            return
        self._free[id(layer)], self._open[id(layer)] = queue.SimpleQueue(), []
        with rasterio.Env(GDAL_NUM_THREADS=str(DECODE_THREADS)):
            for _ in range(self._copies):
                ds = layer.dataset()
                self._open[id(layer)].append(ds)
                self._free[id(layer)].put(ds)

    @contextlib.contextmanager
    def borrow(self, layer: RasterLayer) -> Iterator[Any]:
        ds = self._free[id(layer)].get()
        try:
            yield ds
        finally:
            self._free[id(layer)].put(ds)

    def close(self, layer: RasterLayer | None = None) -> None:
        """Close one raster's datasets (no worker may be reading it), or every one."""
        for key in [id(layer)] if layer is not None else list(self._open):
            for ds in self._open.pop(key, []):
                ds.close()
            self._free.pop(key, None)


def read_bands(src: Any, bands: Sequence[int], win: Any, nodata: float | None) -> list[tuple[np.ndarray, np.ndarray]]:
    """(values, missing) of each band of one strip, all bands in one read, raw (no float64
    copy); a band with a mask band of its own gets its mask from a masked read."""
    from rasterio.enums import MaskFlags

    values = src.read(list(bands), window=win)
    out = []
    for k, band in enumerate(bands):
        flags = src.mask_flag_enums[band - 1]
        if MaskFlags.per_dataset in flags or MaskFlags.alpha in flags or \
                (MaskFlags.nodata not in flags and MaskFlags.all_valid not in flags):
            arr = src.read(band, window=win, masked=True)
            out.append((np.ma.getdata(arr), np.ma.getmaskarray(arr)))
            continue
        v = values[k]
        missing = np.isnan(v) if v.dtype.kind == "f" else np.zeros(v.shape, bool)
        if nodata is not None and not math.isnan(float(nodata)):
            missing |= v == np.asarray(nodata).astype(v.dtype)
        out.append((v, missing))
    return out


def encode(values: np.ndarray, missing: np.ndarray, cov: Coverage) -> np.ndarray:
    """One strip in the coverage's dtype, nodata where missing; integer bands must hold integers."""
    if cov.dtype == "uint16":
        if cov.nodata is None and missing.any():
            raise InputError("integer band has undefined cells but no nodata value", source=cov.layer.name,
                             field=f"band {cov.band}")
        ok = values[~missing]
        if ok.size and (ok.min() < 0 or ok.max() > 65534 or (values.dtype.kind == "f" and (ok != np.round(ok)).any())):
            raise InputError(f"expected integers 0-65534 in an integer band, found {ok.min():g} to {ok.max():g}",
                             source=cov.layer.name, field=f"band {cov.band}")
        out = np.where(missing, 0, values).astype(np.uint16)
        if cov.nodata is not None:
            out[missing] = int(cov.nodata)
        return out
    out = values.astype(np.float32, copy=False)
    if cov.nodata is not None and missing.any():
        out = np.where(missing, np.float32(cov.nodata), out)
    return out


def prepare_strip(values: np.ndarray, missing: np.ndarray, cov: Coverage, win: Any) -> Strip:
    """One band's strip, in the coverage's dtype, summarised, cut into encoded tiles
    ``(tile row, tile column, blob, (min, max, mean, std))`` and reduced for the coverage's
    overview levels; tiles without a valid cell are left out, as GDAL does. Reads ``cov``,
    never writes it (workers run side by side)."""
    out = encode(values, missing, cov)
    valid = out[~missing]
    counts = np.bincount(valid, minlength=65536) if cov.dtype == "uint16" else None
    # a copy: a view would keep the whole strip of valid cells alive until the export ends
    strip = Strip([], valid[::cov.sample_step].copy(), counts, math.inf, -math.inf, int(valid.size))
    r0, c0 = int(win.row_off), int(win.col_off)
    compact = max(cov.layer.shape) > OVERVIEW_MIN_SIZE  # see tile_blob
    for tr, tc, block, stats in encoded_tiles(out, missing, cov.dtype, cov.nodata, compact=compact):
        if stats[0] is not None:
            strip.vmin, strip.vmax = min(strip.vmin, stats[0]), max(strip.vmax, stats[1])
        strip.tiles.append(((r0 + tr) // TILE_SIZE, (c0 + tc) // TILE_SIZE, block, stats))
    if cov.overview_factors:
        strip.pieces = reduce_strip(out, missing, r0, c0, cov.layer.shape, cov.overview_factors,
                                    average=not cov.categorical)
        if not cov.categorical and out.dtype == np.float32:
            strip.mantissa_bits = mantissa_bits_used(valid)
    return strip


def merge_strip(cov: Coverage, strip: Strip) -> list[Tile]:
    """Add a strip's statistics to its coverage; return its tiles."""
    cov.samples.append(strip.sample)
    if cov.counts is not None and strip.counts is not None:
        cov.counts += strip.counts
    cov.vmin, cov.vmax = min(cov.vmin, strip.vmin), max(cov.vmax, strip.vmax)
    cov.valid += strip.valid
    return strip.tiles


@dataclasses.dataclass(frozen=True)
class _Job:
    """One strip of one raster, for all of its bands that become coverages."""

    layer: RasterLayer
    covs: tuple[Coverage, ...]
    win: Any
    last: bool  # the raster's last strip


def _jobs(covs: Sequence[Coverage]) -> Iterator[_Job]:
    """The strips of every raster, raster after raster, in the coverages' order."""
    groups: dict[int, list[Coverage]] = {}
    for cov in covs:
        groups.setdefault(id(cov.layer), []).append(cov)
    for group in groups.values():
        layer = group[0].layer
        windows = list(strips(*layer.shape, rows=STRIP_ROWS))
        for k, win in enumerate(windows):
            yield _Job(layer, tuple(group), win, k == len(windows) - 1)


def _run_job(sources: Sources, job: _Job) -> list[Strip]:
    with sources.borrow(job.layer) as src:
        bands = read_bands(src, [cov.band for cov in job.covs], job.win, job.layer.nodata)
    return [prepare_strip(values, missing, cov, job.win)
            for (values, missing), cov in zip(bands, job.covs, strict=True)]


def _done(item: tuple[_Job, Future[list[Strip]]], sources: Sources) -> tuple[_Job, list[Strip]]:
    """A job's strips, once its worker is done; after a raster's last strip, its datasets close."""
    job, fut = item
    prepared = fut.result()
    if job.last:
        sources.close(job.layer)
    return job, prepared


def _stream(covs: Sequence[Coverage], workers: int) -> Iterator[tuple[_Job, list[Strip]]]:
    """Each job with its strips, in order, up to ``LOOKAHEAD`` jobs prepared ahead."""
    sources = Sources(workers)
    try:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            ahead: deque[tuple[_Job, Future[list[Strip]]]] = deque()
            try:
                for job in _jobs(covs):
                    sources.open(job.layer)
                    ahead.append((job, pool.submit(_run_job, sources, job)))
                    if len(ahead) > LOOKAHEAD:
                        yield _done(ahead.popleft(), sources)
                while ahead:
                    yield _done(ahead.popleft(), sources)
            finally:
                for _, fut in ahead:  # a failure: the strips not yet started are dropped
                    fut.cancel()
    finally:
        sources.close()  # after the pool has joined its threads


_INSERT_STATS = ("INSERT INTO gpkg_2d_gridded_tile_ancillary (tpudt_name, tpudt_id, scale, offset, min, max, mean, "
                 "std_dev) VALUES (?, ?, 1.0, 0.0, ?, ?, ?, ?)")


def _pyramid(cov: Coverage) -> Pyramid:
    return Pyramid(cov.layer.shape, cov.overview_factors, average=not cov.categorical, dtype=cov.dtype,
                   nodata=cov.nodata)


def _done_rows(job: _Job) -> int:
    """Full-resolution rows of the job's raster stored once this job's strips are."""
    win = job.win
    row_end = int(win.row_off) + int(win.height)
    return row_end if int(win.col_off) + int(win.width) >= job.layer.shape[1] else int(win.row_off)


def write_tiles(tmp: Path, covs: Sequence[Coverage], *, progress: Callable[[int], Any] = lambda n: None,
                workers: int = WORKERS) -> None:
    """Store the full-resolution and overview tiles of every coverage (whose tables exist)
    and gather each coverage's statistics. Tile ids start at each coverage's
    ``first_tile_id``. ``progress`` is called with the cells of each strip stored."""
    import rasterio

    for cov in covs:
        if cov.dtype == "uint16":
            cov.counts = np.zeros(65536, np.int64)
    # a raster's levels live while its strips pass (each holds a tile row of sums per level)
    pyramids: dict[str, Pyramid] = {}
    with rasterio.Env(GDAL_CACHEMAX=GDAL_CACHE_BYTES), sqlite(tmp) as con:
        grids = {cov.table: tile_grid(con, cov) for cov in covs}
        for cov in covs:
            if cov.overview_factors and grids[cov.table][1:] != (0, 0):
                raise GisslipError(f"GDAL's tile matrix of {cov.table!r} does not start at the raster's corner")
        next_id = {cov.table: cov.first_tile_id for cov in covs}
        for job, prepared in _stream(covs, workers):
            for cov, strip in zip(job.covs, prepared, strict=True):
                tiles = merge_strip(cov, strip)
                zoom, row_shift, col_shift = grids[cov.table]
                rows = [(zoom, tc + col_shift, tr + row_shift, blob, stats) for tr, tc, blob, stats in tiles]
                if cov.overview_factors:
                    pyramid = pyramids.get(cov.table) or pyramids.setdefault(cov.table, _pyramid(cov))
                    rows += [(zoom - 1 - k, tc, tr, blob, stats)
                             for k, tr, tc, blob, stats in pyramid.add(strip.pieces, _done_rows(job),
                                                                       strip.mantissa_bits)]
                    if job.last:  # every level flushed: let go of its buffers
                        del pyramids[cov.table]
                first = next_id[cov.table]
                next_id[cov.table] += len(rows)
                _insert(con, cov.table, first, rows)
                progress(int(job.win.height) * int(job.win.width))


def _insert(con: Any, table: str, first_id: int, rows: Sequence[tuple[int, int, int, bytes, Stats]]) -> None:
    """Tiles ``(zoom, column, row, blob, stats)`` with ids from ``first_id``, and their statistics."""
    con.executemany(f'INSERT INTO "{table}" (id, zoom_level, tile_column, tile_row, tile_data) VALUES (?, ?, ?, ?, ?)',
                    [(first_id + i, z, c, r, blob) for i, (z, c, r, blob, _) in enumerate(rows)])
    con.executemany(_INSERT_STATS, [(table, first_id + i, *stats) for i, (*_, stats) in enumerate(rows)])
