"""Terrain by level of detail: a tile pyramid of the DTM and the tiles a camera needs.

Level 0 is the DTM itself (tiles read as windows of the GeoTIFF); level ``k`` averages
``2**k x 2**k`` cells (NaN-aware) and is built once into ``level_k.npy`` files in a cache
folder (the run folder's ``viewer_tiles/`` when the viewer has a run), memory-mapped when
read. A tile is ``TILE`` cells square plus one shared edge row and column, so neighbours of
one level meet without gaps; :func:`select_tiles` walks the quadtree from the coarsest level
and splits the tile that looks largest from the camera until a tile budget is spent, so
tiles under a close camera are full resolution and distant ones coarser.

Each tile is a :class:`~gisslip.viewer.terrain.TerrainGrid` in the viewer's local frame,
so the mesh, gradient and drapes code of the single-mesh terrain is reused as is.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from gisslip._atomic import is_disk_full
from gisslip.errors import DiskFullError

from .terrain import TerrainGrid

__all__ = ["TILE", "TilePyramid", "select_tiles", "default_cache_root"]

#: Cells per tile side (plus one shared edge).
TILE = 128
_STRIP_ROWS = 1024  # DTM rows read at a time while building (a multiple of 2**levels)


def default_cache_root() -> Path:
    """``$XDG_CACHE_HOME/gisslip/viewer_tiles`` (``~/.cache`` by default)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "gisslip" / "viewer_tiles"


def _levels_for(shape: tuple[int, int], tile: int) -> int:
    """Levels above 0 so that the coarsest level fits one tile."""
    return max(0, math.ceil(math.log2(max(shape) / tile))) if max(shape) > tile else 0


def _block_mean(z: np.ndarray) -> np.ndarray:
    """NaN-aware mean of 2 x 2 blocks (a trailing odd row/column averages what it has)."""
    h, w = z.shape
    hp, wp = h + h % 2, w + w % 2
    if (hp, wp) != (h, w):
        pad = np.full((hp, wp), np.nan, np.float32)
        pad[:h, :w] = z
        z = pad
    blocks = z.reshape(hp // 2, 2, wp // 2, 2)
    ok = np.isfinite(blocks)
    total = np.where(ok, blocks, 0).sum(axis=(1, 3), dtype=np.float64)
    n = ok.sum(axis=(1, 3))
    with np.errstate(invalid="ignore"):
        return np.where(n > 0, total / np.maximum(n, 1), np.nan).astype(np.float32)


class TilePyramid:
    """The DTM's levels (0 = the DTM) and their tiles; see the module doc."""

    def __init__(self, dtm: Any, folder: Path, levels: int, tile: int) -> None:
        self.dtm, self.folder, self.levels, self.tile = dtm, folder, levels, tile
        #: Scene-CRS (x, y) and elevation of the local frame's origin (set from the overview).
        self.origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.shape0 = tuple(dtm.shape)
        self._arrays = {k: np.load(folder / f"level_{k}.npy", mmap_mode="r") for k in range(1, levels + 1)}
        t = dtm.transform
        self.x0, self.y0, self.res = float(t.c), float(t.f), float(t.a)

    # --- building ----------------------------------------------------------------------
    @classmethod
    def open(cls, dtm: Any, cache_root: str | os.PathLike[str], *, tile: int = TILE) -> TilePyramid:
        """The pyramid of ``dtm`` from its cache folder under ``cache_root``, built when missing."""
        t = dtm.transform
        if t.b != 0 or t.d != 0 or t.a <= 0 or t.e >= 0:
            from gisslip.errors import InputError

            raise InputError("level of detail needs a north-up DTM grid (no rotation or flip)", source=dtm.path)
        levels = _levels_for(dtm.shape, tile)
        folder = Path(cache_root) / f"tiles-{cls._key(dtm, tile)}"
        if not (folder / "pyramid.json").exists():
            cls._build(dtm, folder, levels)
        return cls(dtm, folder, levels, tile)

    @staticmethod
    def _key(dtm: Any, tile: int) -> str:
        st = os.stat(dtm.path)
        ident = [str(Path(dtm.path).resolve()), st.st_size, st.st_mtime_ns, list(dtm.shape), list(dtm.transform)[:6],
                 tile]
        return hashlib.sha1(json.dumps(ident).encode()).hexdigest()[:16]

    @staticmethod
    def _build(dtm: Any, folder: Path, levels: int) -> None:
        """Write level_1..level_K.npy from the DTM read in strips, into a temporary folder
        renamed into place (a killed build leaves no half pyramid)."""
        from rasterio.windows import Window

        folder.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}-", dir=folder.parent))
        try:
            h, w = dtm.shape
            shapes = {}
            for k in range(1, levels + 1):
                shapes[k] = (math.ceil(h / 2 ** k), math.ceil(w / 2 ** k))
            out = {k: _allocated_memmap(tmp / f"level_{k}.npy", shapes[k]) for k in shapes}
            step = max(_STRIP_ROWS, 2 ** levels)
            for r0 in range(0, h, step):
                z = dtm.read(Window(0, r0, w, min(step, h - r0)), band=1).astype(np.float32)
                for k in range(1, levels + 1):
                    z = _block_mean(z)
                    rk = r0 // 2 ** k
                    out[k][rk:rk + z.shape[0]] = z
            for a in out.values():
                a.flush()
            del out
            (tmp / "pyramid.json").write_text(json.dumps({"levels": levels, "shape": [h, w], "source": str(dtm.path)}))
            os.replace(tmp, folder) if not folder.exists() else shutil.rmtree(tmp)
        except BaseException as exc:
            full = isinstance(exc, Exception) and is_disk_full(exc, folder.parent)
            shutil.rmtree(tmp, ignore_errors=True)
            if full:
                raise DiskFullError(folder) from exc
            raise

    def overview(self, triangle_budget: int) -> TerrainGrid:
        """The whole DTM from the finest cached level within ``triangle_budget`` (read from
        the pyramid, not the GeoTIFF); sets :attr:`origin` as
        :meth:`TerrainGrid.from_layer` does (DTM centre, median elevation)."""
        fits = [k for k in range(1, self.levels + 1)
                if 2 * (self.level_shape(k)[0] - 1) * (self.level_shape(k)[1] - 1) <= triangle_budget]
        if not fits:
            grid = TerrainGrid.from_layer(self.dtm, triangle_budget)
        else:
            k = fits[0]
            z = np.asarray(self._arrays[k], dtype=np.float64)
            c = self.cell_m(k)
            x = self.x0 + (np.arange(z.shape[1]) + 0.5) * c
            y = self.y0 - (np.arange(z.shape[0]) + 0.5) * c
            finite = z[np.isfinite(z)]
            if finite.size == 0:
                from gisslip.errors import InputError

                raise InputError("the DTM has no valid cells to draw", source=self.dtm.path)
            origin = (float((x[0] + x[-1]) / 2), float((y[0] + y[-1]) / 2), float(np.median(finite)))
            grid = TerrainGrid(x=x, y=y, z=z, origin=origin, step=2 ** k, source_shape=self.shape0)
        self.origin = grid.origin
        return grid

    # --- tiles -------------------------------------------------------------------------
    def level_shape(self, k: int) -> tuple[int, int]:
        h, w = self.shape0
        return (math.ceil(h / 2 ** k), math.ceil(w / 2 ** k))

    def n_tiles(self, k: int) -> tuple[int, int]:
        h, w = self.level_shape(k)
        return max(1, math.ceil((h - 1) / self.tile)), max(1, math.ceil((w - 1) / self.tile))

    def cell_m(self, k: int) -> float:
        return self.res * 2 ** k

    def vertex_x(self, k: int, cols: np.ndarray | int) -> np.ndarray:
        """Scene x of level-``k`` vertex columns: on the DTM's column ``c * 2**k`` (not the
        block's centre), so tile edges of every level fall on the same lines and tiles of
        different levels meet without gaps (a coarse tile is shifted by under half its cell)."""
        return self.x0 + (np.asarray(cols) * 2 ** k + 0.5) * self.res

    def vertex_y(self, k: int, rows: np.ndarray | int) -> np.ndarray:
        return self.y0 - (np.asarray(rows) * 2 ** k + 0.5) * self.res

    def tile_bounds_local(self, k: int, i: int, j: int) -> tuple[float, float, float, float]:
        """Local (xmin, ymin, xmax, ymax) of a tile's vertices, metres."""
        h, w = self.level_shape(k)
        c0, c1 = j * self.tile, min((j + 1) * self.tile, w - 1)
        r0, r1 = i * self.tile, min((i + 1) * self.tile, h - 1)
        ox, oy = self.origin[0], self.origin[1]
        return (float(self.vertex_x(k, c0)) - ox, float(self.vertex_y(k, r1)) - oy,
                float(self.vertex_x(k, c1)) - ox, float(self.vertex_y(k, r0)) - oy)

    def grid(self, k: int, i: int, j: int) -> TerrainGrid:
        """Tile (level, row, column) as a grid in the viewer's local frame."""
        from rasterio.windows import Window

        h, w = self.level_shape(k)
        r0, r1 = i * self.tile, min((i + 1) * self.tile + 1, h)
        c0, c1 = j * self.tile, min((j + 1) * self.tile + 1, w)
        if k == 0:
            z = self.dtm.read(Window(c0, r0, c1 - c0, r1 - r0), band=1)
        else:
            z = np.asarray(self._arrays[k][r0:r1, c0:c1], dtype=np.float64)
        x, y = self.vertex_x(k, np.arange(c0, c1)), self.vertex_y(k, np.arange(r0, r1))
        return TerrainGrid(x=x, y=y, z=z, origin=self.origin, step=2 ** k, source_shape=self.shape0)


def select_tiles(pyramid: TilePyramid, camera_local: Any, *, exaggeration: float = 1.0, lod_factor: float = 20.0,
                 max_tiles: int = 64, z_local: float = 0.0) -> list[tuple[int, int, int]]:
    """Tiles (level, row, column) covering the DTM once, finer where the camera is close.

    Starting from the coarsest level, the tile that looks largest from the camera (width over
    distance) is split into its four children, again and again while the count stays within
    ``max_tiles`` and the tile is closer than ``lod_factor`` times its width: a budget of
    vertices (``max_tiles`` tiles) spent where the camera is, full resolution right under it.
    """
    cam = np.asarray(camera_local, float)
    top = pyramid.levels
    ni, nj = pyramid.n_tiles(top)
    leaves = {(top, i, j) for i in range(ni) for j in range(nj)}

    def distance(t: tuple[int, int, int]) -> float:
        x0, y0, x1, y1 = pyramid.tile_bounds_local(*t)
        dx = max(x0 - cam[0], 0.0, cam[0] - x1)
        dy = max(y0 - cam[1], 0.0, cam[1] - y1)
        return max(math.sqrt(dx * dx + dy * dy + (cam[2] - z_local * exaggeration) ** 2), 1e-6)

    def children(t: tuple[int, int, int]) -> list[tuple[int, int, int]]:
        k, i, j = t
        ci, cj = pyramid.n_tiles(k - 1)
        return [(k - 1, a, b) for a in (2 * i, 2 * i + 1) for b in (2 * j, 2 * j + 1) if a < ci and b < cj]

    while True:
        best = None
        for t in leaves:
            if t[0] == 0:
                continue
            width = pyramid.tile * pyramid.cell_m(t[0])
            d = distance(t)
            if d < lod_factor * width and (best is None or width / d > best[0]):
                best = (width / d, t)
        if best is None:
            return sorted(leaves)
        kids = children(best[1])
        if len(leaves) - 1 + len(kids) > max_tiles:
            return sorted(leaves)
        leaves.remove(best[1])
        leaves.update(kids)


def _allocated_memmap(path: Path, shape: tuple[int, int]) -> np.memmap:
    """A float32 ``.npy`` memory map whose blocks are allocated on disk before it is written:
    a sparse one on a full file system would kill the process with SIGBUS at the first
    write to a page the disk has no room for; allocated, a full disk is an ``ENOSPC`` here."""
    arr = np.lib.format.open_memmap(path, mode="w+", dtype=np.float32, shape=shape)
    fd = os.open(path, os.O_RDWR)
    try:
        os.posix_fallocate(fd, 0, os.fstat(fd).st_size)
    finally:
        os.close(fd)
    return arr
