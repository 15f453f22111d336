"""The DTM grid every output cell lives on, and windows of rasters read onto it."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from gisslip.crs import ensure_mars
from gisslip.errors import CRSError, InputError
from gisslip.raster_io import unreadable_raster_errors
from gisslip.riskmap.state import BlockState


def path_of(layer: Any, source: str) -> Path:
    """The file of a path or layer, which must exist."""
    if layer is None:
        raise InputError("expected a raster path or layer", source=source)
    path = Path(getattr(layer, "path", layer))
    if not path.exists():
        raise InputError("file not found", source=path, field=source)
    return path


@dataclasses.dataclass(frozen=True)
class Grid:
    """The DTM grid every output cell lives on."""

    path: str
    band: int
    width: int
    height: int
    transform: Any
    crs_wkt: str

    @property
    def res(self) -> tuple[float, float]:
        return (abs(self.transform.a), abs(self.transform.e))


def open_grid(dtm: Any) -> Grid:
    """The grid of a DTM (path or layer), checked: a projected Mars CRS, north up, float elevations."""
    import rasterio

    path = path_of(dtm, "dtm")
    try:
        with rasterio.open(path) as ds:
            crs = ensure_mars(ds.crs.to_wkt() if ds.crs else None, source=path)
            if not crs.is_projected:
                raise CRSError("expected a projected Mars CRS in metres for a DTM, got a geographic one", source=path,
                               field="crs")
            if ds.transform.b != 0 or ds.transform.d != 0 or ds.transform.e >= 0:
                raise InputError("expected a north-up DTM (no rotation); warp it first", source=path,
                                 field="geotransform")
            if np.dtype(ds.dtypes[0]).kind != "f":
                raise InputError(f"expected float elevations, found {ds.dtypes[0]}", source=path, field="band 1")
            return Grid(str(path), 1, ds.width, ds.height, ds.transform, crs.to_wkt())
    except unreadable_raster_errors() as exc:
        raise InputError(f"cannot read as a raster ({exc})", source=path) from None


def read_padded(ds: Any, band: int, col: int, row: int, width: int, height: int, pad: int, *,
                state: BlockState | None = None, scratch: str = "", dtype: Any = np.float64) -> np.ndarray:
    """Window (col, row, width, height) grown by ``pad`` cells, NaN beyond the raster and for nodata.

    With ``state``, the result is this thread's work array named ``scratch`` (:meth:`BlockState.scratch`).
    ``dtype``: float64, or float32 for a float32 band read as it is.
    """
    from rasterio.enums import MaskFlags
    from rasterio.windows import Window

    shape = (height + 2 * pad, width + 2 * pad)
    out = np.empty(shape, dtype) if state is None else state.scratch(scratch, shape, dtype)
    c0, r0 = max(col - pad, 0), max(row - pad, 0)
    c1, r1 = min(col + width + pad, ds.width), min(row + height + pad, ds.height)
    if (c1 - c0, r1 - r0) != (shape[1], shape[0]):
        out.fill(np.nan)  # part of the window is off the raster
    if c1 > c0 and r1 > r0:
        win = Window(c0, r0, c1 - c0, r1 - r0)
        dest = out[r0 - (row - pad):r1 - (row - pad), c0 - (col - pad):c1 - (col - pad)]
        flags = ds.mask_flag_enums[band - 1]
        if MaskFlags.per_dataset in flags or MaskFlags.alpha in flags:
            # an explicit mask band: let GDAL apply it
            dest[...] = np.ma.filled(ds.read(band, window=win, masked=True).astype(dtype), np.nan)
        else:
            # the common case, a nodata value: cheaper than a masked read
            if dest.shape == out.shape and out.dtype == ds.dtypes[band - 1]:
                data = ds.read(band, window=win, out=out)  # straight into the result
            else:
                raw_shape = (r1 - r0, c1 - c0)
                raw = None if state is None else state.scratch(scratch + ".raw", raw_shape, ds.dtypes[band - 1])
                data = ds.read(band, window=win, out=raw)
                dest[...] = data
            nodata = ds.nodatavals[band - 1]
            if nodata is not None and not np.isnan(nodata):
                # compare in the band's type: a float32 -3.4e38 is not the double -3.4e38
                dest[data == np.asarray(nodata).astype(data.dtype)] = np.nan
    return out
