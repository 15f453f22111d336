"""Thermal inertia and terrain classes on the DTM grid: rasters resampled, GTS footprints looked up."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numba
import numpy as np

from gisslip.crs import ensure_mars, same_crs
from gisslip.errors import InputError
from gisslip.raster_io import unreadable_raster_errors
from gisslip.riskmap.grid import Grid, path_of, read_padded
from gisslip.riskmap.models import ModelTable
from gisslip.riskmap.nearest import nearest_within
from gisslip.riskmap.outlines import outlines_of
from gisslip.riskmap.state import BlockState
from gisslip.windows import window_for_bounds


@dataclasses.dataclass(frozen=True)
class RasterSource:
    """A raster resampled onto the DTM grid (TI bilinear, classes nearest)."""

    path: str
    band: int
    resampling: str
    same_grid: bool
    same_crs: bool = False


@dataclasses.dataclass(frozen=True)
class FootprintSource:
    """GTS footprint fits: polygons (WKB), TI, terrain class and (from an interval) TI sd per footprint."""

    wkb: tuple[bytes, ...]
    ti: np.ndarray
    terrain_class: np.ndarray | None
    max_distance_m: float
    token: str
    ti_sd: np.ndarray | None = None



def raster_source(layer: Any, grid: Grid, resampling: str, source: str) -> RasterSource:
    import rasterio

    path = path_of(layer, source)
    try:
        with rasterio.open(path) as ds:
            crs = ensure_mars(ds.crs.to_wkt() if ds.crs else None, source=path)
            same = (ds.width == grid.width and ds.height == grid.height
                    and ds.transform.almost_equals(grid.transform) and same_crs(crs, grid.crs_wkt))
            same_crs_ = same_crs(crs, grid.crs_wkt)
    except unreadable_raster_errors() as exc:
        raise InputError(f"cannot read as a raster ({exc})", source=path) from None
    return RasterSource(str(path), 1, resampling, bool(same), bool(same_crs_))


def footprint_source(frame: Any, grid: Grid, max_distance_m: float) -> FootprintSource:
    import hashlib

    import shapely

    data = getattr(frame, "data", frame)
    for column in ("ti",):
        if column not in data.columns:
            from gisslip.errors import SchemaError

            raise SchemaError("GTS footprints need a fitted 'ti' column", source="footprints", field=column)
    crs = ensure_mars(getattr(data, "crs", None), source="footprints")
    if not same_crs(crs, grid.crs_wkt):
        data = data.to_crs(grid.crs_wkt)
    ti = np.asarray(data["ti"], float)
    keep = np.isfinite(ti) & ~shapely.is_missing(data.geometry.values) & ~shapely.is_empty(data.geometry.values)
    data, ti = data[keep], ti[keep]
    cls = np.asarray(data["terrain_class"], float) if "terrain_class" in data.columns else None
    wkb = tuple(shapely.to_wkb(data.geometry.values))
    digest = hashlib.sha1(b"".join(wkb) + ti.tobytes() + (b"" if cls is None else cls.tobytes())).hexdigest()
    if not (np.isfinite(max_distance_m) and max_distance_m >= 0):
        raise InputError(f"expected a distance >= 0 m, got {max_distance_m!r}", source="footprint_max_distance_m")
    return FootprintSource(wkb, ti, cls, float(max_distance_m), digest, footprint_ti_sd(data))


def footprint_ti_sd(data: Any) -> np.ndarray | None:
    """Each footprint's TI standard deviation from its fitted interval ``[ti_low, ti_high]`` at
    ``ti_level`` (the fit's level where the table has none; :func:`gisslip.thermal.fit.ti_sigma`);
    None without the interval."""
    if "ti_low" not in data.columns or "ti_high" not in data.columns:
        return None
    from gisslip.thermal.fit import CI_LEVEL, ti_sigma

    low, high = np.asarray(data["ti_low"], float), np.asarray(data["ti_high"], float)
    levels = np.asarray(data["ti_level"], float) if "ti_level" in data.columns else np.full(low.shape, CI_LEVEL)
    sd = np.full(low.shape, np.nan)
    for level in np.unique(levels[np.isfinite(levels)]):  # a level or two per table
        at = levels == level
        sd[at] = ti_sigma(low[at], high[at], float(level))
    return sd



@numba.njit(parallel=True, cache=True, nogil=True)
def bilinear(src, u0, du, v0, dv, out):  # pragma: no cover - compiled
    """GDAL's bilinear rule on axis-aligned grids: destination cell centres at source pixel
    coordinates ``u = u0 + j du``, ``v = v0 + i dv`` (pixel-corner origin); the four
    nearest source centres weigh by distance, NaN or off-raster neighbours drop out and the
    weights renormalise; centres off the source raster or inside a nodata pixel get NaN."""
    h, w = src.shape
    rows, cols = out.shape
    for i in numba.prange(rows):
        v = v0 + i * dv
        if v < 0.0 or v > h:
            for j in range(cols):
                out[i, j] = np.nan
            continue
        vv = v - 0.5
        r0 = int(math.floor(vv))
        fy = vv - r0
        for j in range(cols):
            u = u0 + j * du
            if u < 0.0 or u > w:
                out[i, j] = np.nan
                continue
            # as GDAL: a centre inside a nodata source pixel is nodata
            rc = min(int(v), h - 1)
            cc = min(int(u), w - 1)
            if math.isnan(src[rc, cc]):
                out[i, j] = np.nan
                continue
            uu = u - 0.5
            c0 = int(math.floor(uu))
            fx = uu - c0
            acc = 0.0
            wsum = 0.0
            for di in range(2):
                r = r0 + di
                if r < 0 or r >= h:
                    continue
                wy = fy if di else 1.0 - fy
                for dj in range(2):
                    c = c0 + dj
                    if c < 0 or c >= w:
                        continue
                    val = src[r, c]
                    if math.isnan(val):
                        continue
                    wgt = wy * (fx if dj else 1.0 - fx)
                    acc += wgt * val
                    wsum += wgt
            out[i, j] = acc / wsum if wsum > 0.0 else np.nan



def resample(src: RasterSource, grid: Grid, col: int, row: int, width: int, height: int,
             state: BlockState, scratch: str | None = None) -> np.ndarray:
    """Values of ``src`` on a window of the DTM grid (float64, NaN for none); with ``scratch``,
    into this thread's work array of that name (:meth:`BlockState.scratch`).

    A bilinear TI raster in the DTM's CRS, north up, takes :func:`bilinear` (the same rule
    as GDAL's, tested against it, several times faster); anything else goes through
    :func:`rasterio.warp.reproject`.
    """
    from rasterio.enums import Resampling
    from rasterio.warp import reproject, transform_bounds
    from rasterio.windows import Window
    from rasterio.windows import transform as window_transform

    ds = state.reader(src.path)  # stays open for the next block
    if src.same_grid:
        return read_padded(ds, src.band, col, row, width, height, 0, state=None if scratch is None else state,
                           scratch=scratch or "")
    dst_transform = window_transform(Window(col, row, width, height), grid.transform)
    x0, y1 = dst_transform @ (0, 0)
    x1, y0 = dst_transform @ (width, height)
    bounds = transform_bounds(grid.crs_wkt, ds.crs, x0, y0, x1, y1, densify_pts=21)
    # 2 source pixels of halo: bilinear needs the neighbours of the edge cells' centres
    win = window_for_bounds(ds.transform, ds.width, ds.height, bounds, pad=2)
    # every cell is written below (the kernel and reproject's init_dest_nodata fill all)
    out = np.empty((height, width)) if scratch is None else state.scratch(scratch, (height, width))
    if win is None:
        out.fill(np.nan)
        return out
    data = np.ma.filled(ds.read(src.band, window=win, masked=True).astype(np.float64), np.nan)
    st = ds.window_transform(win)
    if src.resampling == "bilinear" and src.same_crs and st.b == 0 and st.d == 0:
        # destination centre (col + 0.5, row + 0.5) in source pixel coordinates
        u0 = (dst_transform.c + 0.5 * dst_transform.a - st.c) / st.a
        v0 = (dst_transform.f + 0.5 * dst_transform.e - st.f) / st.e
        bilinear(np.ascontiguousarray(data), u0, dst_transform.a / st.a, v0, dst_transform.e / st.e, out)
        # the window has 2 pixels of halo or ends at the raster's edge, so "off the window"
        # in the kernel is "off the raster" (nodata), as in GDAL
        return out
    reproject(data, out, src_transform=ds.window_transform(win), src_crs=ds.crs, src_nodata=np.nan,
              dst_transform=dst_transform, dst_crs=grid.crs_wkt, dst_nodata=np.nan,
              resampling=Resampling[src.resampling], init_dest_nodata=True)
    return out


def footprint_trees(src: FootprintSource) -> dict:
    """STRtrees of the footprints per terrain class (None: all), with the footprint indices (in
    the table's order) and the outlines (:func:`outlines_of`, with each footprint's bounds)."""
    import shapely

    geoms = shapely.from_wkb(np.array(src.wkb, dtype=object))
    trees = {}
    groups = [None] if src.terrain_class is None else np.unique(src.terrain_class[np.isfinite(src.terrain_class)])
    for value in groups:
        idx = np.arange(len(geoms)) if value is None else np.flatnonzero(src.terrain_class == value)
        trees[value] = (shapely.STRtree(geoms[idx]), idx, outlines_of(geoms[idx]))
    return trees


def near_footprints_mask(bounds: np.ndarray, xs: np.ndarray, ys: np.ndarray, d: float) -> np.ndarray:
    """Cells (centres ``xs`` ascending, ``ys`` descending) inside the bounding box, grown by
    ``d``, of any of the footprints whose ``bounds`` (n x 4) are given: the only cells that
    can lie within ``d`` of one. A loop over the footprints near one block, not over cells."""
    mask = np.zeros((ys.size, xs.size), bool)
    c0 = np.searchsorted(xs, bounds[:, 0] - d, side="left")
    c1 = np.searchsorted(xs, bounds[:, 2] + d, side="right")
    neg_ys = -ys  # ascending
    r0 = np.searchsorted(neg_ys, -(bounds[:, 3] + d), side="left")
    r1 = np.searchsorted(neg_ys, -(bounds[:, 1] - d), side="right")
    for a, b, c, e in zip(r0, r1, c0, c1, strict=True):
        mask[a:b, c:e] = True
    return mask


def footprint_ti(src: FootprintSource, grid: Grid, cls: np.ndarray | None, col: int, row: int,
                 width: int, height: int, state: BlockState) -> np.ndarray:
    """TI of the nearest same-class footprint within the distance, per cell (NaN: none)
    (:func:`footprint_values` of the footprints' TI)."""
    return footprint_values(src, (src.ti,), grid, cls, (col, row, width, height), state)[0]


def footprint_values(src: FootprintSource, columns: tuple[np.ndarray, ...], grid: Grid, cls: np.ndarray | None,
                     window: tuple[int, int, int, int], state: BlockState) -> list[np.ndarray]:
    """Per cell, each of ``columns`` (one value per footprint) of the nearest same-class
    footprint within the distance (NaN: none); the trees are built once per source and
    process (:meth:`BlockState.cached`).

    Only the cells within the grown bounding boxes of the footprints near the block are
    candidates (:func:`near_footprints_mask`), and those are decided square by square
    (:func:`gisslip.riskmap.nearest.nearest_within`): a nearest-neighbour query per cell
    made the GTS-gated map of a HiRISE-sized grid ten times slower than a THEMIS-gated one.
    """
    import shapely

    col, row, width, height = window
    outs = [np.full((height, width), np.nan) for _ in columns]
    if not src.wkb:
        return outs
    t = grid.transform
    xs = t.c + (col + np.arange(width) + 0.5) * t.a
    ys = t.f + (row + np.arange(height) + 0.5) * t.e
    d = src.max_distance_m
    block = shapely.box(xs.min() - d, ys.min() - d, xs.max() + d, ys.max() + d)
    for value, (tree, idx, outlines) in state.cached("footprints:" + src.token, lambda: footprint_trees(src)).items():
        near = tree.query(block)  # footprints whose envelope reaches the block
        if near.size == 0:
            continue
        cand = near_footprints_mask(outlines.boxes[near], xs, ys, d)
        if value is not None and cls is not None:
            cand &= cls == int(value)
        rr, cc, tree_i = nearest_within(outlines, near, xs, ys, cand, d)
        for out, values in zip(outs, columns, strict=True):
            out[rr, cc] = values[idx[tree_i]]
    return outs



#: A TI value within its model's TI domain widened by this factor at each end is on the model's
#: scale; THEMIS and GTS TI of the same sand differ by about 3x (400-480 against 20-150).
SCALE_SLACK = 1.25
#: Fewer sand TI values than this share on the model's scale: the TI is on another scale.
MIN_ON_SCALE = 0.02


def check_ti_domain(values: Any, table: ModelTable, source: Any, *, classes: Any = None) -> None:
    """Refuse TI on another scale than the sand model's: THEMIS TI (hundreds) given to a
    GTS-gated model (tens to about 150), or GTS TI given to a THEMIS-gated one.

    A scale mix-up moves every value by the factor between the scales, so almost none lies
    within the model's TI domain, even widened by :data:`SCALE_SLACK` at each end; rock
    (hundreds to a thousand on either scale) only adds values above it while the sand's
    stay within. So the values counted are those the sand model applies to (``classes``,
    one per value: the terrain classes whose model is the sand one; none given: every
    value), and the TI is refused when fewer than :data:`MIN_ON_SCALE` of them lie in the
    widened domain. A share outside the domain says nothing: a scene half on rock has half
    its footprints above it. Slope-only models take any TI.
    """
    lo, hi = float(table.ti_lo[0]), float(table.ti_hi[0])
    v = np.asarray(values, float).ravel()
    bad = v[np.isfinite(v) & (v <= 0)]
    if bad.size:  # no scale has TI <= 0: say so, not "another scale"
        raise InputError(f"{bad.size} TI value(s) <= 0 (lowest {bad.min():g}); thermal inertia is positive, "
                         "J m-2 K-1 s-1/2 (mark missing values as nodata)", source=source, field="ti")
    if classes is not None:
        c = np.asarray(classes, float).ravel()
        codes = np.where(np.isfinite(c) & (c >= 0) & (c < table.lut.size), c, -1).astype(np.int64)
        v = v[(codes >= 0) & (table.lut[np.maximum(codes, 0)] == 0)]
    v = v[np.isfinite(v)]
    if v.size == 0 or not (np.isfinite(lo) and np.isfinite(hi)):
        return
    on_scale = float(np.mean((v >= lo / SCALE_SLACK) & (v <= hi * SCALE_SLACK)))
    if on_scale < MIN_ON_SCALE:
        side = "above" if np.median(v) > hi else "below"
        raise InputError(f"{1 - on_scale:.0%} of the sand's TI values ({v.min():g} to {v.max():g}, median "
                         f"{np.median(v):g}) lie {side} the model's TI domain [{lo:g}, {hi:g}] J m-2 K-1 s-1/2 "
                         f"(widened {SCALE_SLACK:g}x): the TI is on another scale than the model's "
                         "(THEMIS vs GTS)", source=source, field="ti")


def ti_preview(src: RasterSource, grid: Grid, classes: RasterSource | None = None
               ) -> tuple[np.ndarray, np.ndarray | None]:
    """TI values over the DTM's extent, decimated to at most 1024 x 1024 (never the whole
    raster), and the terrain classes read onto the same cells (nearest; None without them)."""
    import rasterio
    from rasterio.warp import transform_bounds

    with rasterio.open(src.path) as ds:
        g = grid.transform
        bounds = (g.c, g.f + grid.height * g.e, g.c + grid.width * g.a, g.f)
        if not src.same_crs:
            bounds = transform_bounds(grid.crs_wkt, ds.crs, *bounds)
        win = window_for_bounds(ds.transform, ds.width, ds.height, bounds)
        if win is None:
            return np.empty(0), None
        shape = (max(1, min(int(win.height), 1024)), max(1, min(int(win.width), 1024)))
        values = np.ma.filled(ds.read(src.band, window=win, out_shape=shape, masked=True).astype(float), np.nan)
        ti_crs, read_bounds = ds.crs, ds.window_bounds(win)
    if classes is None:
        return values, None
    with rasterio.open(classes.path) as cs:
        cb = transform_bounds(ti_crs, cs.crs, *read_bounds) if cs.crs != ti_crs else read_bounds
        cwin = window_for_bounds(cs.transform, cs.width, cs.height, cb)
        if cwin is None:
            return values, np.full(shape, np.nan)
        codes = np.ma.filled(cs.read(classes.band, window=cwin, out_shape=shape, masked=True).astype(float), np.nan)
    return values, codes


def describe_ti(src: RasterSource | FootprintSource | None) -> str | None:
    """The TI source as the settings record it."""
    if src is None:
        return None
    if isinstance(src, RasterSource):
        return src.path
    return f"{len(src.wkb)} GTS footprints within {src.max_distance_m:g} m"
