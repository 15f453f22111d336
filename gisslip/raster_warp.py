"""Rasters in another Mars CRS than the scene's, seen through a GDAL warped view.

A THEMIS mosaic comes in Mars lon/lat, a HiRISE DTM in an equirectangular or polar
stereographic Mars projection: the scene reads each raster whose CRS differs from its own
through a warped VRT (GDAL's ``VRTWarpedDataset``) in the scene CRS, at the raster's own
resolution, with the resampling named in the manifest (``resampling = "bilinear"``; nearest
for class rasters by default). The VRT is a small XML file in the cache folder
(``<cache>/warped/``), named by a hash of the source file (path, size, time), the target
CRS and the resampling, so a changed source is never read through a stale view; pixels are
warped when read, window by window, so every reader (scene queries, risk maps, export,
viewer) sees the same values.

A raster much larger than the scene (a THEMIS mosaic tile of 35,565 x 17,783 cells under a
scene of a few kilometres) is seen only under the scene: given ``bounds``, the view covers
those bounds (the DTM's extent), snapped outward to whole cells of the view, and nothing
else, so every reader's window, statistic and export is of the part under the scene. GDAL's
warper reads, for each window of the view, only the source blocks under it plus the halo of
its resampling kernel. A raster in the scene's own CRS is clipped on its own grid (nearest:
its cells unchanged); one in another CRS is warped onto a grid anchored at the bounds'
north-west corner, at the raster's own resolution there.
"""

from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path
from typing import Any

from gisslip._atomic import atomic_path
from gisslip.cache import default_cache_dir
from gisslip.crs import ensure_mars, same_crs
from gisslip.errors import InputError

__all__ = ["warped_vrt", "RESAMPLING", "default_resampling", "clip_grid"]

#: Resampling names a manifest may give (GDAL's).
RESAMPLING = ("nearest", "bilinear", "cubic", "cubic_spline", "lanczos", "average", "mode")


def default_resampling(categorical: bool) -> str:
    """``nearest`` for class rasters (a class is not an average), ``bilinear`` otherwise."""
    return "nearest" if categorical else "bilinear"


#: Cells of tolerance when bounds are snapped to a grid (a DTM edge that falls on a cell edge
#: up to rounding is that edge, not one more cell).
_SNAP_EPS = 1e-6

Bounds = tuple[float, float, float, float]


def _key(source: Path, src_wkt: str, crs_wkt: str, resampling: str, bounds: Bounds | None) -> str:
    st = source.stat()
    clip = "" if bounds is None else ",".join(f"{b:.3f}" for b in bounds)
    text = "\n".join([os.path.realpath(source), str(st.st_size), str(st.st_mtime_ns), src_wkt, crs_wkt, resampling,
                      clip, "v4"])
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _span(lo: float, hi: float, origin: float, step: float) -> tuple[int, int]:
    """Cells ``[i0, i1)`` of a grid (``origin + i * step``, ``step`` of either sign) covering ``[lo, hi]``."""
    a, b = sorted(((lo - origin) / step, (hi - origin) / step))
    i0, i1 = math.floor(a + _SNAP_EPS), math.ceil(b - _SNAP_EPS)
    return i0, max(i1, i0 + 1)


def clip_grid(ds: Any, crs_wkt: str, bounds: Bounds, *, src_wkt: str | None = None) -> tuple[Any, int, int]:
    """(transform, width, height) of the view of an open dataset ``ds`` over ``bounds`` (in ``crs_wkt``).

    In the raster's own CRS the view is its own grid, cut to the whole cells covering the
    bounds (and the raster). In another CRS it is a grid of whole cells across the bounds, of
    about the size GDAL suggests for the source window under them (its extent is the
    bounds'), cut to the source's footprint. Bounds that miss the raster give a view of the bounds (all nodata).

    Examples
    --------
    >>> import numpy as np, rasterio
    >>> from rasterio.io import MemoryFile
    >>> from rasterio.transform import from_origin
    >>> from gisslip.crs import DEFAULT_PROJECTED
    >>> wkt = DEFAULT_PROJECTED.to_wkt()
    >>> with MemoryFile() as mem, mem.open(driver="GTiff", width=1000, height=800, count=1, dtype="uint8",
    ...                                    crs=wkt, transform=from_origin(0, 8000, 10, 10)) as ds:
    ...     t, w, h = clip_grid(ds, wkt, (1234.0, 3000.0, 1300.0, 3050.0))
    >>> (t.c, t.f, w, h)
    (1230.0, 3050.0, 7, 5)
    """
    from affine import Affine
    from rasterio.warp import calculate_default_transform, transform_bounds
    from rasterio.windows import bounds as window_bounds

    from gisslip.windows import window_for_bounds

    src_wkt = src_wkt or ds.crs.to_wkt()
    t = ds.transform
    if same_crs(src_wkt, crs_wkt):
        cols, rows = _span(bounds[0], bounds[2], t.c, t.a), _span(bounds[1], bounds[3], t.f, t.e)
        inside = (max(cols[0], 0), min(cols[1], ds.width)), (max(rows[0], 0), min(rows[1], ds.height))
        if inside[0][0] < inside[0][1] and inside[1][0] < inside[1][1]:
            cols, rows = inside
        return t @ Affine.translation(cols[0], rows[0]), cols[1] - cols[0], rows[1] - rows[0]
    win = window_for_bounds(t, ds.width, ds.height, transform_bounds(crs_wkt, src_wkt, *bounds, densify_pts=21),
                            pad=1)
    part = (win.width, win.height, *window_bounds(win, t)) if win is not None else (ds.width, ds.height, *ds.bounds)
    suggested, _, _ = calculate_default_transform(src_wkt, crs_wkt, *part)
    res = max(abs(suggested.a), abs(suggested.e))
    # whole cells across the bounds, of about that size: the view's extent is the bounds'
    rx = (bounds[2] - bounds[0]) / max(1, round((bounds[2] - bounds[0]) / res))
    ry = (bounds[3] - bounds[1]) / max(1, round((bounds[3] - bounds[1]) / res))
    footprint = transform_bounds(src_wkt, crs_wkt, *ds.bounds, densify_pts=21)
    cut = (max(bounds[0], footprint[0]), max(bounds[1], footprint[1]),
           min(bounds[2], footprint[2]), min(bounds[3], footprint[3]))
    if cut[0] >= cut[2] or cut[1] >= cut[3]:
        cut = bounds
    cols, rows = _span(cut[0], cut[2], bounds[0], rx), _span(cut[1], cut[3], bounds[3], -ry)
    return (Affine(rx, 0.0, bounds[0] + cols[0] * rx, 0.0, -ry, bounds[3] - rows[0] * ry),
            cols[1] - cols[0], rows[1] - rows[0])


def warped_vrt(source: str | os.PathLike[str], crs: Any, resampling: str, *, src_crs: Any,
               cache_dir: str | os.PathLike[str] | None = None, bounds: Bounds | None = None) -> Path:
    """The path of a warped VRT of ``source`` (in ``src_crs``: the layer's CRS, which a manifest
    may give for a file that declares none) in ``crs`` (made once, then reused).

    ``bounds`` (xmin, ymin, xmax, ymax in ``crs``): the view covers only these (see
    :func:`clip_grid`); None, the whole raster. In the raster's own CRS, a clipped view
    reads its cells by nearest whatever ``resampling`` says (the grids coincide)."""
    import rasterio
    from rasterio.enums import Resampling

    source = Path(source)
    if resampling not in RESAMPLING:
        raise InputError(f"expected a resampling of {', '.join(RESAMPLING)}, found {resampling!r}", source=source,
                         field="resampling")
    target = ensure_mars(crs, source=source)
    wkt, src_wkt = target.to_wkt(), ensure_mars(src_crs, source=source).to_wkt()
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir() / "warped"
    path = folder / f"{source.stem}.{_key(source, src_wkt, wkt, resampling, bounds)}.vrt"
    if path.exists():
        return path
    with rasterio.open(source) as ds:
        grid: dict[str, Any] = {}
        if bounds is not None:
            transform, width, height = clip_grid(ds, wkt, bounds, src_wkt=src_wkt)
            grid = {"transform": transform, "width": width, "height": height}
            if same_crs(src_wkt, wkt):
                resampling = "nearest"
        _write_vrt(ds, path, src_wkt, wkt, Resampling[resampling], grid)
    return path


def _write_vrt(ds: Any, path: Path, src_wkt: str, wkt: str, resampling: Any, grid: dict[str, Any]) -> None:
    import rasterio
    from rasterio.shutil import copy as rio_copy
    from rasterio.vrt import WarpedVRT

    with WarpedVRT(ds, src_crs=src_wkt, crs=wkt, resampling=resampling, **grid) as vrt:
        tags = ds.tags()
        band_tags = [ds.tags(i + 1) for i in range(ds.count)]
        descriptions, units = ds.descriptions, ds.units
        scales, offsets = ds.scales, ds.offsets
        with atomic_path(path) as tmp:
            rio_copy(vrt, tmp, driver="VRT")
            with rasterio.open(tmp, "r+") as out:  # keep what plugins read: layer tag, band names and units
                out.update_tags(**tags)
                for i in range(ds.count):
                    out.update_tags(i + 1, **band_tags[i])
                    if descriptions[i]:
                        out.set_band_description(i + 1, descriptions[i])
                    if units[i]:
                        out.set_band_unit(i + 1, units[i])
                if any(v != 1.0 for v in scales) or any(v != 0.0 for v in offsets):  # a scaled product (I/F)
                    out.scales, out.offsets = scales, offsets
