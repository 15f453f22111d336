"""An update of a map: the blocks whose inputs did not change taken from the map as it was.

When a render's only changed input is a set of GTS footprints (a new sol's), a cell's TI
changes only within ``footprint_max_distance_m`` of a footprint that came, went or changed;
every other cell is what the map already holds. :class:`Update` names the maps as they are
and the changed areas; a block that meets none of them is *reused*: its compressed tiles
are copied from the old file as they are (the bytes a fresh render writes for the same
cells) and its cells decoded once for the overview pieces and the flag counts. Nothing
is edited in place: the writer builds the new file beside the old one and renames it over
it (:mod:`gisslip.riskmap.writer`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from gisslip.riskmap.bands import N_FLAG_VALUES, TILE
from gisslip.riskmap.block import Window
from gisslip.riskmap.encode import EncodedBlock, TileLayout, decimate, tiles_across
from gisslip.riskmap.grid import Grid
from gisslip.riskmap.tiff import framed_run

__all__ = ["Update", "reused_windows", "reuse_block", "compatible"]


@dataclasses.dataclass(frozen=True)
class Update:
    """The maps a render replaces (one per heading, in the render's order) and the areas
    whose cells may change: ``(n, 4)`` bounds ``(xmin, ymin, xmax, ymax)`` in the DTM's CRS,
    already grown by the distance the change reaches."""

    previous: tuple[Path, ...]
    changed: np.ndarray


def compatible(update: Update, grid: Grid, bands: Sequence[tuple[str, str, str]], layout: TileLayout) -> bool:
    """Whether every old map has the render's grid, bands, tiles, compression and predictor (else nothing is reused)."""
    import rasterio

    for path in update.previous:
        if not Path(path).is_file():
            return False
        try:
            with rasterio.open(path) as ds:
                names = [ds.tags(i + 1).get("NAME") for i in range(ds.count)]
                ok = (ds.width == grid.width and ds.height == grid.height and ds.transform.almost_equals(grid.transform)
                      and names == [b[0] for b in bands] and ds.block_shapes[0] == (TILE, TILE)
                      and str(ds.compression.value if ds.compression else "").lower() == layout.compress
                      and _predictor(ds) == int(layout.creation().get("predictor", 1))
                      and len(ds.overviews(1)) == len(layout.factors))
        except rasterio.errors.RasterioError:
            return False
        if not ok:
            return False
    return True


def _predictor(ds) -> int:
    """A GeoTIFF's TIFF predictor (1: none), as GDAL reports it."""
    return int(ds.tags(ns="IMAGE_STRUCTURE").get("PREDICTOR", 1))


def reused_windows(windows: Sequence[Window], grid: Grid, changed: np.ndarray) -> set[Window]:
    """The blocks none of whose cells lies in a changed area."""
    t = grid.transform
    w = np.asarray(windows, np.float64).reshape(-1, 4)
    x0, x1 = t.c + w[:, 0] * t.a, t.c + (w[:, 0] + w[:, 2]) * t.a
    y0, y1 = t.f + (w[:, 1] + w[:, 3]) * t.e, t.f + w[:, 1] * t.e
    xmin, xmax = np.minimum(x0, x1), np.maximum(x0, x1)
    ymin, ymax = np.minimum(y0, y1), np.maximum(y0, y1)
    c = np.asarray(changed, np.float64).reshape(-1, 4)
    hit = ((xmin[:, None] <= c[None, :, 2]) & (xmax[:, None] >= c[None, :, 0])
           & (ymin[:, None] <= c[None, :, 3]) & (ymax[:, None] >= c[None, :, 1])).any(axis=1)
    return {tuple(int(v) for v in win) for win, h in zip(windows, hit, strict=True) if not h}  # type: ignore[misc]


def _raw_tiles(fh, ds, window: Window, n_bands: int) -> tuple[bytes, np.ndarray]:
    """The block's compressed tiles as the file holds them (band by band, west to east), framed."""
    col, row, width, _ = window
    ty, across = row // TILE, tiles_across(width)
    tiles, sizes = [], np.zeros((n_bands, across), np.int64)
    for b in range(n_bands):
        for k in range(across):
            tx = col // TILE + k
            offset = int(ds.get_tag_item(f"BLOCK_OFFSET_{tx}_{ty}", "TIFF", bidx=b + 1))
            size = int(ds.get_tag_item(f"BLOCK_SIZE_{tx}_{ty}", "TIFF", bidx=b + 1))
            fh.seek(offset)
            tiles.append(fh.read(size))
            sizes[b, k] = size
    return framed_run(tiles), sizes


def reuse_block(update: Update, window: Window, layout: TileLayout, n_bands: int, flags_band: int) -> EncodedBlock:
    """One block taken from the old maps: tiles copied, cells decoded for overviews and flag counts."""
    import rasterio
    from rasterio.windows import Window as RioWindow

    col, row, width, height = window
    tiles: list[bytes | memoryview] = []
    sizes, pieces = [], []
    counts = np.zeros((len(update.previous), N_FLAG_VALUES), np.int64)
    for k, path in enumerate(update.previous):
        with rasterio.open(path) as ds, open(path, "rb") as fh:
            raw, size = _raw_tiles(fh, ds, window, n_bands)
            cells = ds.read(window=RioWindow(col, row, width, height))
        tiles.append(raw)
        sizes.append(size)
        cut = (decimate(cells, window, f, layout) for f in layout.factors)
        pieces.append([p for p in cut if p is not None])
        flags = cells[flags_band].astype(np.int64).ravel()
        counts[k] += np.bincount(flags, minlength=N_FLAG_VALUES)[:N_FLAG_VALUES]
    return EncodedBlock(window, tiles, sizes, pieces, counts)
