"""GeoTIFF / Cloud Optimized GeoTIFF side outputs, each with a QML beside it."""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import cast

import numpy as np

from gisslip.crs import ensure_mars
from gisslip.export.coverages import STRETCH_PERCENTILES, strips
from gisslip.export.files import atomic, refuse_side_outputs
from gisslip.export.qml import raster_qml
from gisslip.export.tables import TILE_SIZE, as_mapping, table_name
from gisslip.layer import Layer, LayerKind, Style
from gisslip.layer_raster import RasterLayer


def write_sidecar_qml(path: Path, text: str) -> Path:
    qml = path.with_suffix(".qml")
    with atomic(qml) as tmp:
        tmp.write_text(text)
    return qml


def export_rasters(layers: Mapping[str, Layer] | Iterable[Layer], out_dir: str | os.PathLike[str], *,
                   cog: bool = True) -> list[Path]:
    """Write each raster layer as a GeoTIFF (a Cloud Optimized GeoTIFF with ``cog``), with a QML beside it.

    All bands of a layer stay in one file, with their descriptions, the layer's units, its
    nodata and dtype, tiled 256 x 256 and deflate-compressed; a COG also gets overviews.
    QGIS applies ``<name>.qml`` beside a raster automatically. Files are ``<table>.tif``
    (:func:`table_name` of the layer name).
    """
    import rasterio
    import rasterio.shutil

    from gisslip.layer import LAYER_TAG

    out_dir = Path(out_dir)
    layers = as_mapping(layers)
    rasters = {name: cast(RasterLayer, layer) for name, layer in layers.items() if layer.kind is LayerKind.RASTER}
    refuse_side_outputs(layers, raster_targets(layers, out_dir))
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for name, layer in rasters.items():
        target = out_dir / f"{table_name(name)}.tif"
        height, width = layer.shape
        dtype = np.dtype(layer.dtype)
        nodata = layer.nodata
        profile = {"driver": "GTiff", "width": width, "height": height, "count": int(layer.count), "dtype": dtype,
                   "crs": ensure_mars(layer.crs, source=name), "transform": layer.transform, "nodata": nodata,
                   "tiled": True, "blockxsize": TILE_SIZE, "blockysize": TILE_SIZE, "compress": "deflate",
                   "predictor": 3 if dtype.kind == "f" else 2, "bigtiff": "IF_SAFER"}
        with atomic(target) as tmp:
            plain = tmp.with_name(tmp.name + ".tiled.tif") if cog else tmp
            try:
                with rasterio.open(plain, "w", **profile) as ds:
                    for win in strips(height, width):
                        v = layer.read(win, band=None)
                        if nodata is not None and math.isfinite(float(nodata)):
                            v = np.where(np.isnan(v), nodata, v)
                        ds.write(v.astype(dtype), window=win)
                    for b, desc in enumerate(layer.descriptions, start=1):
                        if desc:
                            ds.set_band_description(b, desc)
                        if layer.units:
                            ds.set_band_unit(b, layer.units)
                    ds.update_tags(**{LAYER_TAG: layer.plugin} if layer.plugin else {})
                    scales, offsets = getattr(layer, "scales_offsets", ((), ()))
                    if any((a, b) != (1.0, 0.0) for a, b in zip(scales, offsets, strict=True)):
                        # values as stored (DN), with the source's scaling to physical units (I/F)
                        ds.scales, ds.offsets = tuple(scales), tuple(offsets)
                if cog:
                    rasterio.shutil.copy(plain, tmp, driver="COG", compress="deflate",
                                         predictor="yes", overviews="auto", blocksize=TILE_SIZE,
                                         resampling="nearest" if (layer.style.categories or dtype.kind in "iu")
                                         else "average", bigtiff="if_safer")
            finally:
                if cog:
                    with contextlib.suppress(FileNotFoundError):
                        plain.unlink()
        written.append(target)
        style, vr, data_range = _sidecar_style(layer)
        written.append(write_sidecar_qml(target, raster_qml(style, valid_range=vr, data_range=data_range)))
    return written


def write_layer_qml(layer: RasterLayer, target: Path | None = None) -> Path:
    """Write the QML QGIS applies to a raster layer's file (``<file>.qml`` beside it, read by QGIS
    as the layer's default style): band 1 styled as the GeoPackage's coverages are."""
    style, vr, data_range = _sidecar_style(layer)
    return write_sidecar_qml(target or Path(layer.path), raster_qml(style, valid_range=vr, data_range=data_range))


def raster_targets(layers: Mapping[str, Layer], out_dir: Path) -> list[Path]:
    return [out_dir / f"{table_name(n)}{ext}" for n, lyr in layers.items() if lyr.kind is LayerKind.RASTER
            for ext in (".tif", ".qml")]


def _sidecar_style(layer: RasterLayer) -> tuple[Style, tuple[float, float] | None, tuple[float, float] | None]:
    """Band 1's style for a GeoTIFF's QML, stretched like the coverages' (2nd-98th percentiles),
    from a decimated read (the COG's overviews): (style, colour range, data range)."""
    style = layer.band_style(1) or layer.style
    if style.categories or style.colormap is None:
        return style, layer.valid_range, None
    h, w = layer.shape
    scale = max(1, int(np.ceil(max(h, w) / 1024)))
    v = layer.read(band=1, out_shape=(max(1, h // scale), max(1, w // scale)))
    v = v[np.isfinite(v)]
    if v.size == 0:
        return style, layer.valid_range, None
    lo, hi = (float(x) for x in np.percentile(v, STRETCH_PERCENTILES))
    if not hi > lo:
        lo, hi = float(v.min()), float(v.max())
    if not hi > lo:
        return style, layer.valid_range, None
    return style.replace(vmin=lo, vmax=hi, log=style.log and lo > 0), (lo, hi), (float(v.min()), float(v.max()))

