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
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

from gisslip._atomic import atomic_path
from gisslip.cache import default_cache_dir
from gisslip.crs import ensure_mars
from gisslip.errors import InputError

__all__ = ["warped_vrt", "RESAMPLING", "default_resampling"]

#: Resampling names a manifest may give (GDAL's).
RESAMPLING = ("nearest", "bilinear", "cubic", "cubic_spline", "lanczos", "average", "mode")


def default_resampling(categorical: bool) -> str:
    """``nearest`` for class rasters (a class is not an average), ``bilinear`` otherwise."""
    return "nearest" if categorical else "bilinear"


def _key(source: Path, src_wkt: str, crs_wkt: str, resampling: str) -> str:
    st = source.stat()
    text = "\n".join([os.path.realpath(source), str(st.st_size), str(st.st_mtime_ns), src_wkt, crs_wkt, resampling,
                      "v3"])
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def warped_vrt(source: str | os.PathLike[str], crs: Any, resampling: str, *, src_crs: Any,
               cache_dir: str | os.PathLike[str] | None = None) -> Path:
    """The path of a warped VRT of ``source`` (in ``src_crs``: the layer's CRS, which a manifest
    may give for a file that declares none) in ``crs`` (made once, then reused)."""
    import rasterio
    from rasterio.enums import Resampling
    from rasterio.shutil import copy as rio_copy
    from rasterio.vrt import WarpedVRT

    source = Path(source)
    if resampling not in RESAMPLING:
        raise InputError(f"expected a resampling of {', '.join(RESAMPLING)}, found {resampling!r}", source=source,
                         field="resampling")
    target = ensure_mars(crs, source=source)
    wkt, src_wkt = target.to_wkt(), ensure_mars(src_crs, source=source).to_wkt()
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir() / "warped"
    path = folder / f"{source.stem}.{_key(source, src_wkt, wkt, resampling)}.vrt"
    if path.exists():
        return path
    with rasterio.open(source) as ds, WarpedVRT(ds, src_crs=src_wkt, crs=wkt, resampling=Resampling[resampling]) as vrt:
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
    return path
