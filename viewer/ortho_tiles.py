"""Tile textures: a raster finer than the DTM draped on the level-of-detail tiles at its own resolution.

A 0.25 m orthoimage over a 1 m DTM has 16 pixels per DTM cell; vertex colours would show one
of them. With the level of detail on, a tile of level ``k`` shown with such a raster's drape
gets a texture instead: the raster's window under the tile (its vertex extent, rounded out
to whole raster pixels, and for ``k > 0`` to whole blocks of ``2**k`` pixels, so that a
decimated read takes the overview's own pixels), read at ``2**k`` raster pixels per texture pixel, so a level-0 tile
(the tiles under a close camera) shows every pixel of the raster and a coarser, farther tile
a decimated read (GDAL takes it from the raster's overviews or JPEG 2000 resolution levels
when it has them; no pixel outside the tile's window is read). A texture side is capped at
:data:`TEXTURE_MAX` pixels (decimating further).

Pixels become colours as vertex colours do: the values as :meth:`RasterLayer.read` returns
them (an 8-bit orthoimage's DN, not its I/F; I/F is linear in DN, so the image is the same
up to the style's stretch), through the drape's :class:`~gisslip.layer.Style`. For 8-bit
rasters the style is evaluated once per DN value (a 256-entry table, the same colours as
:meth:`Style.colorize` of each pixel); nodata is :data:`~gisslip.viewer.drape.NO_DATA_RGB`.
The texture travels inside the tile's GLB as a PNG (8-bit grey when the colours are grey;
stored, not deflated: :data:`PNG_LEVEL`),
its relief shading as the vertex colours the texture is multiplied by.
"""

from __future__ import annotations

import dataclasses
import math
import struct
import threading
import zlib
from typing import Any

import numpy as np

from .drape import NO_DATA_RGB, Drape
from .terrain import TerrainGrid

__all__ = ["TileTexture", "TextureReader", "TEXTURE_MAX", "PNG_LEVEL", "is_finer", "tile_texture", "encode_png",
           "decode_png"]

#: Largest texture side, pixels (coarser tiles are decimated further to stay within it).
TEXTURE_MAX = 2048
#: zlib level of the tile PNGs: 0, stored. Deflating was the largest cost of a texture (about
#: 40 % of a full-resolution tile's time at level 1, in ``bench_viewer.py --ortho``), for less
#: than half the bytes on the benchmark's synthetic ortho (an image's noise compresses less);
#: the GLB goes over the viewer's websocket (loopback by default) as it is.
PNG_LEVEL = 0


@dataclasses.dataclass(frozen=True)
class TileTexture:
    """One tile's texture.

    Attributes
    ----------
    png : bytes
        The image (PNG, grey or RGB, 8-bit).
    uv : (N, 2) float32
        Texture coordinates of the tile's vertices (glTF: (0, 0) is the image's top left).
    shape : (rows, cols)
        Texture pixels.
    window : (col_off, row_off, width, height)
        The raster pixels the texture covers.
    pixel_m : float
        Ground size of one texture pixel, metres (the raster's own at full resolution).
    decimation : int
        Raster pixels per texture pixel along each axis (1: full resolution).
    """

    png: bytes
    uv: np.ndarray
    shape: tuple[int, int]
    window: tuple[int, int, int, int]
    pixel_m: float
    decimation: int


def is_finer(layer: Any, dtm: Any) -> bool:
    """Is ``layer`` a north-up raster finer than ``dtm`` (worth a texture)?"""
    t = layer.transform
    return t.b == 0 and t.d == 0 and t.a > 0 and t.e < 0 and max(layer.res) < min(dtm.res) / 1.01


def _window(layer: Any, grid: TerrainGrid) -> tuple[int, int, int, int] | None:
    """Whole raster pixels covering the grid's vertex extent (clipped to the raster)."""
    t = layer.transform
    c0 = (float(grid.x[0]) - t.c) / t.a
    c1 = (float(grid.x[-1]) - t.c) / t.a
    r0 = (float(grid.y[0]) - t.f) / t.e
    r1 = (float(grid.y[-1]) - t.f) / t.e
    h, w = layer.shape
    c0i, r0i = max(0, math.floor(c0 + 1e-9)), max(0, math.floor(r0 + 1e-9))
    c1i, r1i = min(w, math.ceil(c1 - 1e-9)), min(h, math.ceil(r1 - 1e-9))
    if c1i <= c0i or r1i <= r0i:
        return None
    return c0i, r0i, c1i - c0i, r1i - r0i


def _colours(values: np.ndarray, drape: Drape, dtype: Any) -> np.ndarray:
    """(..., 3) sRGB uint8 of read values through the drape's style (a 256-entry table for 8-bit)."""
    nodata = np.array(NO_DATA_RGB, np.uint8)
    if drape.style is None:  # true colour: (bands, rows, cols)
        ok = np.isfinite(values).all(axis=0)
        rgb = np.clip(np.round(np.nan_to_num(values)), 0, 255).astype(np.uint8).transpose(1, 2, 0)
        rgb[~ok] = nodata
        return np.ascontiguousarray(rgb)
    if np.dtype(dtype) == np.uint8:
        index = np.where(np.isfinite(values), np.clip(np.rint(np.nan_to_num(values)), 0, 255), 256).astype(np.intp)
        return _lut(drape)[index]
    rgba = drape.style.colorize(values, valid_range=drape.valid_range)
    return np.where(rgba[..., 3:] > 0, rgba[..., :3], nodata).astype(np.uint8)


class TextureReader:
    """The textured rasters' files kept open, one dataset a thread (tile after tile, a file is
    not re-opened for each window), and the DN tables of the styles used."""

    def __init__(self) -> None:
        self._local = threading.local()

    def lut(self, drape: Drape) -> np.ndarray:
        """:func:`_lut` of ``drape``, kept for the style it was made for (this thread's)."""
        key = repr((drape.style, drape.valid_range))
        tables = self._local.__dict__.setdefault("luts", {})
        if key not in tables:
            if len(tables) > 32:
                tables.clear()
            tables[key] = _lut(drape)
        return tables[key]

    def dataset(self, layer: Any) -> Any:
        """``layer``'s open rasterio dataset for this thread."""
        held = self._local.__dict__.setdefault("open", {})
        ds = held.get(str(layer.path))
        if ds is None or ds.closed:
            ds = held[str(layer.path)] = layer.dataset()
        return ds


def _read_8bit(ds: Any, band: int, window: Any, out_shape: tuple[int, int] | None,
               resampling: str) -> np.ndarray | None:
    """8-bit values as stored with 256 where there is no data (nodata value, or outside the
    file's valid mask when it has none), or None when the band's mask is another kind (then
    :meth:`RasterLayer.read` decides)."""
    from rasterio.enums import MaskFlags, Resampling

    flags = ds.mask_flag_enums[band - 1]
    if MaskFlags.all_valid not in flags and MaskFlags.nodata not in flags:
        return None
    kw: dict[str, Any] = {"window": window}
    if out_shape is not None:
        kw.update(out_shape=out_shape, resampling=Resampling[resampling])
    dn = ds.read(band, **kw).astype(np.intp)
    if MaskFlags.nodata in flags and ds.nodatavals[band - 1] is not None:
        dn[dn == int(ds.nodatavals[band - 1])] = 256
    return dn


def _lut(drape: Drape) -> np.ndarray:
    """(257, 3) sRGB of DN 0..255 through the drape's style, then the no-data grey."""
    assert drape.style is not None
    nodata = np.array(NO_DATA_RGB, np.uint8)
    table = drape.style.colorize(np.arange(256.0), valid_range=drape.valid_range)
    return np.vstack([np.where(table[:, 3:] > 0, table[:, :3], nodata), nodata[None]])


def tile_texture(layer: Any, drape: Drape, grid: TerrainGrid, level: int, *, categorical: bool = False,
                 reader: TextureReader | None = None) -> TileTexture | None:
    """The texture of ``drape`` (a band of ``layer``, or its RGB) on a level-``level`` tile ``grid``
    (scene coordinates; see the module doc), or None where the raster misses the tile. With a
    ``reader``, an 8-bit band is read through its open dataset as stored (the values
    :meth:`RasterLayer.read` gives, without their conversion to float)."""
    from rasterio.windows import Window

    win = _window(layer, grid)
    if win is None:
        return None
    factor = 2 ** level
    while max(win[2], win[3]) / factor > TEXTURE_MAX:
        factor *= 2
    # whole blocks of ``factor`` pixels from the raster's origin: the pixels of its overview of
    # that factor, read as they are (a shifted window would resample them by half a pixel)
    h, w = layer.shape
    col, row = win[0] - win[0] % factor, win[1] - win[1] % factor
    width = min(w, math.ceil((win[0] + win[2]) / factor) * factor) - col
    height = min(h, math.ceil((win[1] + win[3]) / factor) * factor) - row
    win = (col, row, width, height)
    shape = (max(1, math.ceil(height / factor)), max(1, math.ceil(width / factor)))
    band = None if drape.style is None else (drape.band or 1)
    window = Window(col, row, width, height)
    how = "nearest" if categorical else "average"
    dn = _read_8bit(reader.dataset(layer), band, window, shape if factor > 1 else None, how) \
        if reader is not None and band is not None and np.dtype(layer.dtype) == np.uint8 else None
    if dn is not None and reader is not None:
        lut = reader.lut(drape)
        grey = bool(np.all(lut == lut[:, :1]))
        rgb = lut[:, 0][dn] if grey else lut[dn]  # grey: one byte a pixel
    else:
        values = layer.read(window, band=band, out_shape=shape, resampling=how) if factor > 1 \
            else layer.read(window, band=band)
        rgb = _colours(np.asarray(values, np.float64), drape, layer.dtype)
    t = layer.transform
    x0, x1 = t.c + col * t.a, t.c + (col + width) * t.a
    y0, y1 = t.f + row * t.e, t.f + (row + height) * t.e  # top, bottom
    gx, gy = np.meshgrid(np.asarray(grid.x, float), np.asarray(grid.y, float))
    uv = np.column_stack([((gx - x0) / (x1 - x0)).ravel(), ((gy - y0) / (y1 - y0)).ravel()]).astype(np.float32)
    return TileTexture(png=encode_png(rgb, PNG_LEVEL), uv=uv, shape=(rgb.shape[0], rgb.shape[1]), window=win,
                       pixel_m=float(abs(t.a)) * width / rgb.shape[1], decimation=factor)


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def encode_png(rgb: np.ndarray, level: int = 1) -> bytes:
    """An 8-bit PNG of (rows, cols, 3) sRGB ``rgb`` (grey when the three channels are equal), or
    of (rows, cols) grey levels.

    >>> img = np.zeros((2, 3, 3), np.uint8); img[1, 2] = 200
    >>> bool(np.array_equal(decode_png(encode_png(img)), img[..., 0]))
    True
    """
    rgb = np.ascontiguousarray(rgb, np.uint8)
    h, w = rgb.shape[:2]
    grey = rgb.ndim == 2 or bool(np.array_equal(rgb[..., 0], rgb[..., 1]) and np.array_equal(rgb[..., 0], rgb[..., 2]))
    pixels = rgb if rgb.ndim == 2 else rgb[..., 0] if grey else rgb.reshape(h, w * 3)
    rows = np.empty((h, pixels.shape[1] + 1), np.uint8)
    rows[:, 0] = 0  # filter: none
    rows[:, 1:] = pixels
    head = struct.pack(">IIBBBBB", w, h, 8, 0 if grey else 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", head) + _chunk(b"IDAT", zlib.compress(rows.tobytes(), level))
            + _chunk(b"IEND", b""))


def decode_png(png: bytes) -> np.ndarray:
    """The pixels of a PNG written by :func:`encode_png`: (rows, cols) grey or (rows, cols, 3)."""
    pos, idat, head = 8, b"", b""
    while pos < len(png):
        (n,) = struct.unpack(">I", png[pos:pos + 4])
        kind, data = png[pos + 4:pos + 8], png[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            head = data
        elif kind == b"IDAT":
            idat += data
        pos += 12 + n
    w, h, _, colour = struct.unpack(">IIBB", head[:10])
    channels = 1 if colour == 0 else 3
    rows = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, w * channels + 1)
    if np.any(rows[:, 0] != 0):
        raise ValueError("only unfiltered PNG rows are decoded here")
    return rows[:, 1:].reshape((h, w) if channels == 1 else (h, w, 3))
