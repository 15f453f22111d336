"""The terrain by level of detail in the viewer (a :class:`gisslip.viewer.Viewer` mixin).

With ``lod`` on, the terrain is the set of pyramid tiles :func:`~gisslip.viewer.tiles.select_tiles`
picks for the camera, one GLB node per tile, each coloured by the same drape code as the
single mesh (the tile's own drape samples, the whole terrain's styles, the tile's own live
risk). A camera move re-selects; only new tiles are built and sent, tiles that left the
set are removed. The overview grid (the triangle-budget mesh, not drawn) still serves clicks
and drapes vector layers.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from .colours import shaded_colours
from .core import NOT_STARTED, ViewerCore
from .drape import LIVE_PEXC, LIVE_SLIP, LIVE_STD, Drape
from .ortho_tiles import TileTexture, is_finer, tile_texture
from .terrain import TerrainGrid
from .tile_cache import TILE_CACHE_SIZE, TileCache, TileData, TileKey
from .tiles import TilePyramid, default_cache_root, select_tiles

__all__ = ["LevelOfDetail", "DtmSurface", "LOD_AUTO_CELLS", "TILE_CACHE_SIZE", "FIRST_VIEW_TILES", "TileData",
           "TileKey", "tile_node_name"]

#: With ``lod=None`` the level of detail is on for DTMs of more cells than this.
LOD_AUTO_CELLS = 16_000_000
#: Tiles of the shared scene's first view with a panel per browser: what a browser shows from
#: viser's replay, before its own session's tiles (``lod_tiles``) take their place; coarse, so
#: the replay is small (4 of the coarsest tiles of a 10^8-cell DTM: 0.24 MB, not 64 tiles' 8.8 MB).
FIRST_VIEW_TILES = 4


def tile_node_name(key: TileKey) -> str:
    """The scene node name of tile ``key`` (one name a tile, in the shared scene and a browser's own).

    >>> tile_node_name((2, 0, 13))
    '/terrain_tiles/2_0_13'
    """
    return "/terrain_tiles/{}_{}_{}".format(*key)


class DtmSurface:
    """The overview grid, but heights from the full-resolution DTM (bilinear), so layers and
    paths drawn on full-resolution tiles sit on them rather than on the coarser overview."""

    def __init__(self, grid: TerrainGrid, dtm: Any) -> None:
        self.grid, self.dtm = grid, dtm
        self.cell = tuple(float(r) for r in dtm.res)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.grid, name)

    def drape_z(self, x: np.ndarray, y: np.ndarray, offset: float = 0.0) -> np.ndarray:
        from .measure import bilinear_heights

        x, y = np.atleast_1d(np.asarray(x, float)), np.atleast_1d(np.asarray(y, float))
        if x.size == 0:
            return np.zeros(0)
        z = bilinear_heights(self.dtm, np.column_stack([x, y])) - self.grid.origin[2]
        coarse = self.grid.drape_z(x, y, 0.0)
        return np.where(np.isfinite(z), z, coarse) + offset


class LevelOfDetail(ViewerCore):
    """Tile pyramid, tile selection by camera and tile colouring (a Viewer mixin)."""

    def _open_pyramid(self) -> TerrainGrid:
        """Open (or build) the DTM's pyramid and its tile cache; return the overview grid read from it."""
        root = self.tile_folder or (self.run.root / "viewer_tiles" if self.run is not None else default_cache_root())
        t0 = time.perf_counter()
        pyramid = TilePyramid.open(self.dtm, root)
        self.timings["pyramid_s"] = time.perf_counter() - t0
        self.prepared_tiles = TileCache(pyramid, lambda: self.rasters, self._tile_live, TILE_CACHE_SIZE)
        return pyramid.overview(self.triangle_budget)

    @property
    def tiles(self) -> TileCache:
        """The prepared tiles (level of detail only)."""
        if self.prepared_tiles is None:
            raise RuntimeError("no tile pyramid: the level of detail is off" if self.server else NOT_STARTED)
        return self.prepared_tiles

    def _trim_tiles(self) -> None:
        """Drop the prepared tiles that no session shows, but the ``lod_tiles`` most recently
        used (a browser that left no longer holds up to :data:`TILE_CACHE_SIZE` tiles, 2 MB each
        with their live risk: memory comes back when browsers leave, a warm set stays)."""
        sessions = [self._binding.shared, *self.sessions.values()]
        shown = {t for s in sessions for t in list(getattr(s, "tile_nodes", None) or ())}
        self.tiles.trim(shown, self.lod_tiles)

    def _tile_live(self, data: TileData, gradient: tuple[np.ndarray, np.ndarray]) -> None:
        from .risk import LiveRisk

        if self.live is None:
            return
        ti = data.drapes[self.ti_name].values() if self.live.ti is not None and self.ti_name else None
        live = LiveRisk(self.model, gradient, ti)
        live.set_heading(self.heading_deg)
        data.live = live
        data.drapes[LIVE_PEXC] = Drape(LIVE_PEXC, None, None, lambda: live.p_exceed(self.slip_limit_pct), live=True)
        data.drapes[LIVE_SLIP] = Drape(LIVE_SLIP, None, None, lambda: live.mean, live=True)
        data.drapes[LIVE_STD] = Drape(LIVE_STD, None, None, lambda: live.std, live=True)

    def _tile_glb(self, data: TileData) -> bytearray:
        if data.live is not None and data.live.heading_deg != self.heading_deg:
            data.live.set_heading(self.heading_deg)
        texture = self.tile_texture(data)
        if texture is None:
            return data.glb(self.terrain_colors(data))
        white = np.full((data.grid.n_vertices, 3), 255, np.uint8)
        return data.mesh.glb_textured(shaded_colours(white, data.shade if self.shading else None), texture.uv,
                                      texture.png)

    def tile_texture(self, data: TileData) -> TileTexture | None:
        """The texture of the shown drape on tile ``data`` when that drape is a raster finer
        than the DTM shown opaque (:mod:`~gisslip.viewer.ortho_tiles`); None: vertex colours."""
        drape = self.drapes.get(self.drape_key)
        if drape is None or drape.layer is None or drape.live or self.drape_opacity < 1.0:
            return None
        layer = self.rasters.get(drape.layer)
        if layer is None or not is_finer(layer, self.dtm):
            return None
        texture = data.textures.get(self.drape_key)
        if texture is None:
            own = layer.band_style(drape.band or 1)
            categorical = bool((own or layer.style).categories)
            texture = tile_texture(layer, drape, data.grid, data.key[0], categorical=categorical,
                                   reader=self.tiles.texture_reader)
            if texture is None:
                return None
            data.textures[self.drape_key] = texture
        return texture

    @property
    def surface(self) -> Any:
        """What layers and paths are draped on: the overview grid, or with ``lod`` the
        full-resolution heights (:class:`DtmSurface`)."""
        return DtmSurface(self.grid, self.dtm) if self.lod else self.grid

    def refine_hit(self, origin: Any, direction: Any, hit: np.ndarray) -> np.ndarray:
        """A click's hit on the overview grid moved onto the finest visible tile under it
        (the surface the browser draws)."""
        if not self.lod:
            return hit
        under = [t for t in self.visible_tiles() if _contains(self.pyramid.tile_bounds_local(*t), hit)]
        if not under:
            return hit
        finer = self.tiles.get(min(under)).grid.intersect(origin, direction, self.exaggeration)
        return finer if finer is not None else hit

    # ------------------------------------------------------------------ selection
    def visible_tiles(self) -> list[TileKey]:
        """The tiles the current session shows (level, row, column)."""
        return sorted(self.tile_nodes)

    def update_lod(self, camera_position: Any, max_tiles: int | None = None) -> dict[str, Any]:
        """Show the tiles for a camera at ``camera_position`` (local frame), at most ``max_tiles``
        (default ``lod_tiles``); returns what changed."""
        t0, c0 = time.perf_counter(), time.thread_time()
        want = select_tiles(self.pyramid, camera_position, exaggeration=self.exaggeration,
                            z_local=float(np.mean(self.grid.z_range)), max_tiles=max_tiles or self.lod_tiles)
        have = set(self.visible_tiles())
        added = sorted((t for t in want if t not in have), key=lambda t: t[0])  # finest (closest) first
        finest = min(t[0] for t in want)
        finest_s = finest_cpu = 0.0
        if not have:
            self._cover_shared_tiles(want)
        for t in added:
            if t[0] > finest and not finest_s:
                finest_s, finest_cpu = time.perf_counter() - t0, time.thread_time() - c0
            self.cover_nodes.pop(t, None)  # replaced in the browser by this tile (same name)
            glb = self._tile_glb(self.tiles.get(t))
            self.tile_nodes[t] = self.scene_api.add_glb(tile_node_name(t), glb, scale=(1.0, 1.0, self.exaggeration),
                                                         cast_shadow=False, receive_shadow=False)
        for t in have - set(want):
            node = self.tile_nodes.pop(t, None)
            if node is not None:
                node.remove()
            self.tiles.drop_textures(t)
        dt = time.perf_counter() - t0
        self.timings["last_lod_s"] = dt
        cpu = time.thread_time() - c0
        return {"tiles": want, "added": added, "finest_level": finest, "seconds": dt,
                "finest_seconds": finest_s or dt, "cpu_seconds": cpu, "finest_cpu_seconds": finest_cpu or cpu}

    def _cover_shared_tiles(self, want: list[TileKey]) -> None:
        """A browser's first tiles: hide there the shared scene's (coarse) tiles that are not
        among them, by nodes of the same names, hidden, in its own scene (viser has no way to
        remove a shared node from one client); a tile of that name drawn later replaces it."""
        if self._binding.current().client is None:
            return
        own = set(want)
        for t in list(getattr(self._binding.shared, "tile_nodes", None) or ()):
            if t not in own:
                self.cover_nodes[t] = self.scene_api.add_frame(tile_node_name(t), show_axes=False, visible=False)

    def _recolour_tiles(self) -> float:
        t0 = time.perf_counter()
        with self._lock:
            for t in self.visible_tiles():
                self.tile_nodes[t].glb_data = self._tile_glb(self.tiles.get(t))
            self._update_legend()
        dt = time.perf_counter() - t0
        self.timings["last_recolour_s"] = dt
        return dt

    def _watch_camera(self, client: Any) -> None:
        """Re-select tiles when ``client``'s camera moves (the newest move wins)."""
        session = self._binding.current()

        def moved(camera: Any) -> None:
            with self._binding.bound(session):
                pos = np.asarray(camera.position, float)
                self.latest(self.job_key + "lod", lambda: self.update_lod(pos))

        client.camera.on_update(moved)


def _contains(bounds: tuple[float, float, float, float], p: np.ndarray) -> bool:
    return bounds[0] <= p[0] <= bounds[2] and bounds[1] <= p[1] <= bounds[3]
