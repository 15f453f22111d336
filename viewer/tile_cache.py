"""The prepared tiles of the terrain by level of detail: built on first use, kept most recently
used, trimmed when browsers leave.

A :class:`TileCache` is given what it needs when the viewer opens the DTM's pyramid: the
pyramid, a function returning the rasters to drape (read at each build: a followed run swaps
them, then clears the cache) and a function adding a tile's live-risk drapes (the viewer's
model, TI and heading). It knows nothing of sessions, scenes or GUI; the level of detail
(:mod:`~gisslip.viewer.lod`) asks it for tiles by :data:`TileKey` and tells it which are shown.
"""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import threading
from collections.abc import Callable, Collection, Mapping
from typing import Any

import numpy as np

from .colours import relief_shade
from .drape import Drape, raster_drapes
from .glb import ColouredMesh
from .ortho_tiles import TextureReader
from .terrain import TerrainGrid

__all__ = ["TileCache", "TileData", "TileKey", "TILE_CACHE_SIZE"]

#: A tile of the pyramid: (level, row, column), level 0 the full resolution.
TileKey = tuple[int, int, int]
#: Tiles kept prepared (mesh, drapes, live risk) in memory, most recently used.
TILE_CACHE_SIZE = 160


@dataclasses.dataclass
class TileData:
    """One prepared tile: its grid, mesh, relief shade and drapes (live ones on its own risk)."""

    key: TileKey
    grid: TerrainGrid
    mesh: ColouredMesh
    shade: np.ndarray
    drapes: dict[str, Drape]
    live: Any = None
    #: Textures of rasters finer than the DTM, by drape key (:mod:`~gisslip.viewer.ortho_tiles`),
    #: made when shown, dropped when the tile leaves the view.
    textures: dict[str, Any] = dataclasses.field(default_factory=dict)
    #: (colours digest, GLB) of the last colouring: browsers whose tile has the same colours
    #: share one GLB (its bytes and the time to join them) instead of a copy each. One
    #: colouring a tile, so what a cache of :data:`TILE_CACHE_SIZE` tiles keeps once every
    #: browser left is bounded; a GLB of another colouring lives as long as the nodes showing it.
    last_glb: tuple[bytes, bytearray] | None = None
    glb_lock: threading.Lock = dataclasses.field(default_factory=threading.Lock)

    def glb(self, colours: np.ndarray) -> bytearray:
        """This tile's GLB with ``colours``: the same object as the last call's for the same
        colours (a plain ``bytearray``, as viser encodes it, never modified after)."""
        key = hashlib.blake2b(np.ascontiguousarray(colours).data, digest_size=16).digest()
        with self.glb_lock:
            if self.last_glb is not None and self.last_glb[0] == key:
                return self.last_glb[1]
            glb = self.mesh.glb(colours)
            self.last_glb = (key, glb)
        return glb


class TileCache:
    """Prepared tiles of ``pyramid`` by key, at most ``size``, the most recently used kept.

    Parameters
    ----------
    pyramid : TilePyramid
        The DTM's pyramid (:mod:`~gisslip.viewer.tiles`): each tile's grid.
    rasters : callable
        Returns the rasters draped on a tile being built, by name.
    live : callable
        ``live(tile, gradient)`` adds a new tile's live-risk drapes (or does nothing).
    size : int
        Most tiles kept prepared.
    """

    def __init__(self, pyramid: Any, rasters: Callable[[], Mapping[str, Any]],
                 live: Callable[[TileData, tuple[np.ndarray, np.ndarray]], None], size: int = TILE_CACHE_SIZE) -> None:
        self.pyramid, self.size = pyramid, int(size)
        self.rasters_of, self.live_of = rasters, live
        #: The prepared tiles, oldest first (read it; :meth:`get`, :meth:`trim` and :meth:`clear` change it).
        self.prepared: collections.OrderedDict[TileKey, TileData] = collections.OrderedDict()
        #: Open readers of the rasters finer than the DTM, shared by every tile's textures.
        self.texture_reader = TextureReader()
        self._lock = threading.Lock()

    def get(self, key: TileKey) -> TileData:
        """The prepared tile ``key`` (built on first use)."""
        with self._lock:
            data = self.prepared.get(key)
            if data is not None:
                self.prepared.move_to_end(key)
                return data
        data = self.build(key)
        with self._lock:
            self.prepared[key] = data
            while len(self.prepared) > self.size:
                self.prepared.popitem(last=False)
        return data

    def build(self, key: TileKey) -> TileData:
        """Tile ``key`` prepared: its grid, mesh (a triangle strip where it has one), relief shade,
        drapes and live risk."""
        grid = self.pyramid.grid(*key)
        faces = grid.strip()
        mesh = ColouredMesh(grid.vertices(), faces, strip=True, quantize=True) if faces is not None \
            else ColouredMesh(grid.vertices(), grid.faces(), quantize=True)
        gx, gy = grid.gradient()
        xy = grid.vertex_xy()
        drapes: dict[str, Drape] = {}
        for name, layer in self.rasters_of().items():
            for d in raster_drapes(name, layer, xy, min(grid.cell)):
                drapes[d.key] = d
        data = TileData(key, grid, mesh, relief_shade(gx, gy), drapes)
        self.live_of(data, (gx, gy))
        return data

    def clear(self) -> None:
        """Forget every prepared tile (their drapes or live risk are out of date)."""
        with self._lock:
            self.prepared.clear()

    def trim(self, shown: Collection[TileKey], keep: int) -> None:
        """Drop the prepared tiles not in ``shown`` but the ``keep`` most recently used."""
        with self._lock:
            spare = [t for t in self.prepared if t not in shown]  # oldest first
            for t in spare[:max(0, len(spare) - keep)]:
                del self.prepared[t]

    def drop_textures(self, key: TileKey) -> None:
        """Forget tile ``key``'s textures (the large part of a tile; made again if it is shown again)."""
        with self._lock:
            data = self.prepared.get(key)
        if data is not None:
            data.textures.clear()
