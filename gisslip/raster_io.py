"""Raster output: tiled, compressed GeoTIFFs written atomically, tagged with their layer plugin."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gisslip._atomic import atomic_path
from gisslip.crs import ensure_mars

__all__ = ["write_raster", "GTIFF_OPTIONS", "unreadable_raster_errors"]

#: Creation options for every GeoTIFF gisslip writes.
GTIFF_OPTIONS = {"tiled": True, "blockxsize": 256, "blockysize": 256, "compress": "deflate", "predictor": 2}


def unreadable_raster_errors() -> tuple[type[BaseException], ...]:
    """What rasterio raises for a file it cannot read: I/O and GDAL errors, a malformed CRS, non-UTF-8 metadata.

    Catch these (and only these) to turn a damaged raster into an :class:`~gisslip.errors.InputError`.
    Only rasterio's public exceptions: its dataset calls (``open``, ``read``, a warp) turn GDAL's own
    errors (the ``CPLE_*`` classes of the private ``rasterio._err``) into
    :class:`rasterio.errors.RasterioIOError` and its kin, which the fuzzed damaged GeoTIFFs of
    ``tests/test_fuzz_readers.py`` confirm.
    """
    import rasterio

    return (rasterio.errors.RasterioError, rasterio.errors.CRSError, UnicodeDecodeError)


def write_raster(path: str | os.PathLike[str], data: np.ndarray, *, transform: Any, crs: Any,
                 nodata: float | None = None, plugin: str | None = None,
                 descriptions: Sequence[str] | None = None, units: Sequence[str] | None = None,
                 tags: Mapping[str, str] | None = None) -> Path:
    """Write a (bands, rows, cols) or (rows, cols) array as a tiled GeoTIFF, atomically.

    Parameters
    ----------
    plugin : str, optional
        Layer plugin name stored as the ``GISSLIP_LAYER`` tag, so :func:`gisslip.open_layer`
        recognises the file.
    descriptions, units : sequence of str, optional
        Per-band description and units (GDAL band metadata).
    """
    import rasterio

    from gisslip.layer import LAYER_TAG

    arr = np.asarray(data)
    if arr.ndim == 2:
        arr = arr[None]
    crs = ensure_mars(crs, source=Path(path).name)
    options = dict(GTIFF_OPTIONS)
    if arr.dtype.kind == "f":
        options["predictor"] = 3
    if arr.shape[1] < 256 or arr.shape[2] < 256:
        options.update(tiled=False)
        options.pop("blockxsize"), options.pop("blockysize")
    with atomic_path(path) as tmp:
        with rasterio.open(tmp, "w", driver="GTiff", width=arr.shape[2], height=arr.shape[1], count=arr.shape[0],
                           dtype=arr.dtype, crs=crs, transform=transform, nodata=nodata, **options) as ds:
            ds.write(arr)
            all_tags = dict(tags or {})
            if plugin:
                all_tags[LAYER_TAG] = plugin
            ds.update_tags(**all_tags)
            for i in range(arr.shape[0]):
                if descriptions is not None:
                    ds.set_band_description(i + 1, descriptions[i])
                if units is not None:
                    ds.set_band_unit(i + 1, units[i])
    return Path(path)
