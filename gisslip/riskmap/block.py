"""One block of the map: its inputs read onto the grid with the slope window's halo, then every band."""

from __future__ import annotations

import dataclasses

import numba
import numpy as np

from gisslip.floatbits import keep_mantissa_bits
from gisslip.riskmap.bands import (
    FLAG_DTM_NODATA,
    FLAG_EDGE,
    GDAL_CACHE_BYTES,
    N_FLAG_VALUES,
    TILE,
    UNCERTAIN_MANTISSA_BITS,
)
from gisslip.riskmap.grid import Grid, read_padded
from gisslip.riskmap.job import Job
from gisslip.riskmap.kernel import count_flags, placeholder_2d, risk_from_dtm
from gisslip.riskmap.state import BlockState
from gisslip.riskmap.ti import FootprintSource, RasterSource, footprint_values, resample
from gisslip.riskmap.uncertain import uncertain_from_dtm

#: A block of the grid: (col_off, row_off, width, height), cells.
Window = tuple[int, int, int, int]
#: The most a block's bands may hold (headings x bands x cells x 4 bytes): today's five bands of
#: five headings in 1024 x 1024-cell blocks fill it; more bands (the uncertainty map's eight) get
#: narrower blocks, so the few blocks a render holds at once stay within it (issue 24: the five
#: THEMIS maps' step reached 2.2 GiB with eight bands in blocks of that size).
BLOCK_BYTES = 100 * 2**20

def block_inputs(job: Job, state: BlockState, col: int, row: int, width: int,
                 height: int) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """DTM window with the slope window's halo, TI and class of a block.

    Returns
    -------
    z : ndarray, shape (height + 2 half, width + 2 half)
        Elevations (float32 for a float32 DTM, else float64), NaN for none.
    ti : ndarray of float64 or None
    cls : ndarray of int32 (-1: none) or None
    """
    z, ti, _, cls = block_inputs_sd(job, state, (col, row, width, height), with_sd=False)
    return z, ti, cls


def block_inputs_sd(job: Job, state: BlockState, window: Window, *, with_sd: bool = True
                    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """:func:`block_inputs` and each cell's TI standard deviation where its footprint has an
    interval (``ti_sd``; None for a TI raster, whose error is relative, or without ``with_sd``)."""
    import rasterio

    col, row, width, height = window

    g = job.grid
    with rasterio.Env(GDAL_CACHEMAX=GDAL_CACHE_BYTES):
        ds = state.reader(g.path)
        # a float32 DTM stays float32 (half the memory; the slope sums are float64 anyway)
        z = read_padded(ds, g.band, col, row, width, height, job.half, state=state, scratch="dtm",
                         dtype=np.float32 if ds.dtypes[g.band - 1] == "float32" else np.float64)
        cls = None
        if job.classes is not None:
            raw = resample(job.classes, g, col, row, width, height, state)
            cls = np.where(np.isfinite(raw), raw, -1).astype(np.int32)
        ti = ti_sd = None
        if isinstance(job.ti, RasterSource):
            ti = resample(job.ti, g, col, row, width, height, state, scratch="ti")
        elif isinstance(job.ti, FootprintSource):
            sd = job.ti.ti_sd if with_sd else None
            found = footprint_values(job.ti, (job.ti.ti,) if sd is None else (job.ti.ti, sd), g, cls, window, state)
            ti, ti_sd = found[0], (found[1] if sd is not None else None)
    return z, ti, ti_sd, cls


def compute_block(job: Job, state: BlockState, window: Window) -> tuple[np.ndarray, np.ndarray]:
    """All bands of one block for every heading of the job.

    Parameters
    ----------
    job : Job
        The run's inputs (picklable).
    state : BlockState
        This process's readers and buffers.
    window : (col_off, row_off, width, height)
        Block of the DTM grid, cells.

    Returns
    -------
    bands : ndarray, float32, shape (n_headings, len(job.bands), height, width)
    flag_counts : ndarray, int64, shape (n_headings, N_FLAG_VALUES)
        Cells per flag value (counted here, so on a dask worker, not on the writing client).
    """
    if job.kernel_threads:
        before = numba.get_num_threads()
        most = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]  # numba.config sets it at import
        numba.set_num_threads(min(job.kernel_threads, most))
        try:
            return compute_block(dataclasses.replace(job, kernel_threads=None), state, window)
        finally:
            numba.set_num_threads(before)
    col, row, width, height = window
    z, ti, ti_sd, cls = block_inputs_sd(job, state, window, with_sd=job.uncertainty is not None)
    out = state.block_buffer((len(job.headings), len(job.bands), height, width))
    has_ti = ti is not None
    if job.table.needs_ti and not has_ti:
        ti, has_ti = np.full((height, width), np.nan), True
    tia = ti if has_ti else placeholder_2d(np.float64)
    cla = cls if cls is not None else placeholder_2d(np.int32)
    worst = np.array([h == "worst" for h in job.headings])
    heading_deg = np.array([0.0 if h == "worst" else float(h) for h in job.headings])
    u = job.uncertainty
    if u is None:
        risk_from_dtm(z, job.half, *job.grid.res, heading_deg, worst, job.slope_mode == "tilt", tia, cla, has_ti,
                      cls is not None, job.table.lut, job.table.arrays(), job.limit_pct, job.strict, out)
    else:
        tsd = ti_sd if ti_sd is not None else placeholder_2d(np.float64)
        uncertain_from_dtm(z, job.half, *job.grid.res, heading_deg, worst, job.slope_mode == "tilt",
                           np.array(u.gradient_var), tia, tsd, cla, has_ti, ti_sd is not None, u.ti_rel_error,
                           cls is not None, job.table.lut, job.table.arrays(), job.table.covariances(u.parameters),
                           u.quantile_arrays, job.limit_pct, job.strict, out)
        keep_mantissa_bits(out[:, :3], UNCERTAIN_MANTISSA_BITS)
    flag_edges(out, z, job.half, window, (job.grid.height, job.grid.width))
    counts = np.zeros((len(job.headings), N_FLAG_VALUES), np.int64)
    for k in range(len(job.headings)):
        count_flags(out[k, 4], counts[k])
    return out, counts


def flag_edges(out: np.ndarray, z: np.ndarray, h: int, window: Window, shape: tuple[int, int]) -> None:
    """Border cells, whose slope window runs off the raster, get :data:`FLAG_EDGE` instead of
    :data:`FLAG_DTM_NODATA`, which they keep only where the window's part on the raster
    holds DTM nodata. (The kernel sees NaN either way: the halo off the raster is NaN.)

    Only the strips of border cells are looked at (a few cells wide): arrays the size of
    the block would cost a block's worth of fresh pages for every block on the raster's edge.
    """
    col, row, width, height = window
    rows, cols = np.arange(row, row + height), np.arange(col, col + width)
    edge_r, edge_c = (rows < h) | (rows >= shape[0] - h), (cols < h) | (cols >= shape[1] - h)
    strips = [(rs, slice(0, width)) for rs in _runs(edge_r)] + [(slice(0, height), cs) for cs in _runs(edge_c)]
    for rs, cs in strips:
        _flag_strip(out, z, h, (col + cs.start, row + rs.start), rs, cs, shape)


def _runs(mask: np.ndarray) -> list[slice]:
    """The runs of True in a 1-D mask, as slices."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return [slice(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _flag_strip(out: np.ndarray, z: np.ndarray, h: int, origin: tuple[int, int], rs: slice, cs: slice,
                shape: tuple[int, int]) -> None:
    """:func:`flag_edges` on the border cells ``rs`` x ``cs`` of the block (raster origin ``origin``)."""
    n_r, n_c = rs.stop - rs.start, cs.stop - cs.start
    zs = z[rs.start:rs.stop + 2 * h, cs.start:cs.stop + 2 * h]  # the strip with its halo
    gr = np.arange(origin[1] - h, origin[1] + n_r + h)
    gc = np.arange(origin[0] - h, origin[0] + n_c + h)
    on_raster = ((gr >= 0) & (gr < shape[0]))[:, None] & ((gc >= 0) & (gc < shape[1]))[None, :]
    # nodata cells on the raster in each (2h+1)^2 window: a box sum over the padded strip
    s = np.zeros((zs.shape[0] + 1, zs.shape[1] + 1), np.int64)
    s[1:, 1:] = np.cumsum(np.cumsum(np.isnan(zs) & on_raster, axis=0), axis=1)
    n = 2 * h + 1
    nodata = (s[n:, n:] - s[:-n, n:] - s[n:, :-n] + s[:-n, :-n])[:n_r, :n_c] > 0
    for k in range(out.shape[0]):
        flags = out[k, 4, rs, cs]
        hit = (flags.astype(np.int64) & FLAG_DTM_NODATA) > 0
        flags[hit] = np.where(nodata[hit], FLAG_DTM_NODATA | FLAG_EDGE, FLAG_EDGE)


def block_windows(grid: Grid, block: int, *, balance: int = 1, planes: int = 1) -> list[Window]:
    """The blocks of the grid in file order: rows of one tile row (512 cells) each, about
    ``block`` x ``block`` cells per block (fewer where ``planes``, the float32 bands a block
    computes for all its headings, would fill more than :data:`BLOCK_BYTES`), so that every
    block's tiles follow the previous block's in the file. With ``balance`` > 1 the blocks of a
    row are a multiple of it where a block width near the target allows (so that as many
    workers take equal strips)."""
    tiles_x = -(-grid.width // TILE)
    target = max(1, round(max(block, TILE) ** 2 / TILE / TILE))
    target = max(1, min(target, BLOCK_BYTES // (planes * TILE * TILE * 4)))
    per_block = min(target, tiles_x)
    if balance > 1:
        # the block width nearest the target whose count of blocks per row is a multiple of `balance`
        fits = [t for t in range(1, tiles_x + 1) if -(-tiles_x // t) % balance == 0]
        if fits:
            per_block = min(fits, key=lambda t: (abs(t - target), -t))
    width = per_block * TILE
    return [(c, r, min(width, grid.width - c), min(TILE, grid.height - r))
            for r in range(0, grid.height, TILE) for c in range(0, grid.width, width)]
