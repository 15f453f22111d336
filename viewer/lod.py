"""The terrain by level of detail in the viewer (a part of :class:`gisslip.viewer.Viewer`).

With ``lod`` on, the terrain is the set of pyramid tiles :func:`~gisslip.viewer.tiles.select_tiles`
picks for the camera, one GLB node per tile, each coloured by the same drape code as the
single mesh (the tile's own drape samples, the whole terrain's styles, the tile's own live
risk). A camera move re-selects; only new tiles are built and sent, tiles that left the
set are removed. The overview grid (the triangle-budget mesh, not drawn) still serves clicks
and drapes vector layers.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from .colours import shaded_colours
from .drape import LIVE_PEXC, LIVE_SLIP, LIVE_STD, Drape
from .ortho_tiles import TileTexture, is_finer, tile_texture
from .surface import DtmSurface
from .terrain import TerrainGrid
from .tile_cache import TILE_CACHE_SIZE, TileCache, TileData, TileKey
from .tiles import TilePyramid, default_cache_root, select_tiles

#: Threads a recolour of the shown tiles colours them on (each tile on one).
COLOUR_THREADS = 2

if TYPE_CHECKING:
    import threading
    from pathlib import Path

    from gisslip.layer_raster import RasterLayer

    from .colouring import TerrainColouring
    from .legends import Legends
    from .risk import LiveRisk
    from .session import Latest, Session, SessionBinding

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


class LevelOfDetailState(Protocol):
    """What the level of detail reads of the viewer's state (it sets ``prepared_tiles``)."""

    binding: SessionBinding
    cover_nodes: dict[TileKey, Any]
    drape_key: str
    drape_opacity: float
    drapes: dict[str, Drape]
    exaggeration: float
    heading_deg: float | None
    latest: Latest
    live: LiveRisk | None
    lock: threading.RLock
    lod: bool
    lod_tiles: int
    model: Any
    prepared_tiles: TileCache | None
    rasters: dict[str, RasterLayer]
    run: Any
    sessions: dict[int, Session]
    shading: bool
    slip_limit_pct: float
    ti_name: str | None
    tile_folder: Path | None
    tile_nodes: dict[TileKey, Any]
    timings: dict[str, float]
    triangle_budget: int

    @property
    def dtm(self) -> RasterLayer: ...

    @property
    def grid(self) -> TerrainGrid: ...

    @property
    def job_key(self) -> str: ...

    @property
    def pyramid(self) -> TilePyramid: ...

    @property
    def scene_api(self) -> Any: ...

    @property
    def tiles(self) -> TileCache: ...


class LevelOfDetail:
    """Tile pyramid, tile selection by camera and tile colouring (a part of the viewer).

    Given the viewer's state, the terrain's colouring (a tile's vertex colours) and the
    legends (updated after a recolour); draws the tiles in the current session's scene.
    """

    def __init__(self, state: LevelOfDetailState, colouring: TerrainColouring, legends: Legends) -> None:
        self.state, self.colouring, self.legends = state, colouring, legends

    def open_pyramid(self) -> TerrainGrid:
        """Open (or build) the DTM's pyramid and its tile cache; return the overview grid read from it."""
        st = self.state
        root = st.tile_folder or (st.run.root / "viewer_tiles" if st.run is not None else default_cache_root())
        t0 = time.perf_counter()
        pyramid = TilePyramid.open(st.dtm, root)
        st.timings["pyramid_s"] = time.perf_counter() - t0
        st.prepared_tiles = TileCache(pyramid, lambda: st.rasters, self._tile_live, TILE_CACHE_SIZE)
        return pyramid.overview(st.triangle_budget)

    def trim_tiles(self) -> None:
        """Drop the prepared tiles that no session shows, but the ``lod_tiles`` most recently
        used (a browser that left no longer holds up to :data:`TILE_CACHE_SIZE` tiles, 2 MB each
        with their live risk: memory comes back when browsers leave, a warm set stays)."""
        st = self.state
        sessions = [st.binding.shared, *st.sessions.values()]
        shown = {t for s in sessions for t in list(getattr(s, "tile_nodes", None) or ())}
        st.tiles.trim(shown, st.lod_tiles)

    def _tile_live(self, data: TileData, gradient: tuple[np.ndarray, np.ndarray]) -> None:
        """A new tile's live risk (the viewer's model, TI and heading) and its live drapes."""
        from .risk import LiveRisk

        st = self.state
        if st.live is None:
            return
        ti = data.drapes[st.ti_name].values() if st.live.ti is not None and st.ti_name else None
        live = LiveRisk(st.model, gradient, ti)
        live.set_heading(st.heading_deg)
        data.live = live
        data.drapes[LIVE_PEXC] = Drape(LIVE_PEXC, None, None, lambda: live.p_exceed(st.slip_limit_pct), live=True)
        data.drapes[LIVE_SLIP] = Drape(LIVE_SLIP, None, None, lambda: live.mean, live=True)
        data.drapes[LIVE_STD] = Drape(LIVE_STD, None, None, lambda: live.std, live=True)

    def tile_glb(self, data: TileData) -> bytearray:
        """Tile ``data``'s GLB in the current session's drape (textured, or by vertex colours)."""
        st = self.state
        if data.live is not None and data.live.heading_deg != st.heading_deg:
            data.live.set_heading(st.heading_deg)
        texture = self.tile_texture(data)
        if texture is None:
            return data.glb(self.colouring.terrain_colors(data))
        white = np.full((data.grid.n_vertices, 3), 255, np.uint8)
        return data.mesh.glb_textured(shaded_colours(white, data.shade if st.shading else None), texture.uv,
                                      texture.png)

    def tile_glbs(self, tiles: list[TileData]) -> list[bytearray]:
        """:meth:`tile_glb` of each of ``tiles``, on up to :data:`COLOUR_THREADS` threads: the
        P(exceed) pass, the colour look-up and the hash run without the GIL, so a recolour
        uses the cores it finds free. Textures are made first, here: they read a shared raster."""
        for data in tiles:
            self.tile_texture(data)
        if len(tiles) < 2:
            return [self.tile_glb(data) for data in tiles]
        colour = self.state.binding.wrap(self.state.binding.current(), self.tile_glb)
        with ThreadPoolExecutor(max_workers=min(COLOUR_THREADS, len(tiles)), thread_name_prefix="recolour") as pool:
            return list(pool.map(colour, tiles))

    def tile_texture(self, data: TileData) -> TileTexture | None:
        """The texture of the shown drape on tile ``data`` when that drape is a raster finer
        than the DTM shown opaque (:mod:`~gisslip.viewer.ortho_tiles`); None: vertex colours."""
        st = self.state
        drape = st.drapes.get(st.drape_key)
        if drape is None or drape.layer is None or drape.live or st.drape_opacity < 1.0:
            return None
        layer = st.rasters.get(drape.layer)
        if layer is None or not is_finer(layer, st.dtm):
            return None
        texture = data.textures.get(st.drape_key)
        if texture is None:
            own = layer.band_style(drape.band or 1)
            categorical = bool((own or layer.style).categories)
            texture = tile_texture(layer, drape, data.grid, data.key[0], categorical=categorical,
                                   reader=st.tiles.texture_reader)
            if texture is None:
                return None
            data.textures[st.drape_key] = texture
        return texture

    def refine_hit(self, origin: Any, direction: Any, hit: np.ndarray) -> np.ndarray:
        """A click's hit on the overview grid moved onto the finest visible tile under it
        (the surface the browser draws)."""
        st = self.state
        if not st.lod:
            return hit
        under = [t for t in self.visible_tiles() if _contains(st.pyramid.tile_bounds_local(*t), hit)]
        if not under:
            return hit
        finer = st.tiles.get(min(under)).grid.intersect(origin, direction, st.exaggeration)
        return finer if finer is not None else hit

    # ------------------------------------------------------------------ selection
    def visible_tiles(self) -> list[TileKey]:
        """The tiles the current session shows (level, row, column)."""
        return sorted(self.state.tile_nodes)

    def update_lod(self, camera_position: Any, max_tiles: int | None = None) -> dict[str, Any]:
        """Show the tiles for a camera at ``camera_position`` (local frame), at most ``max_tiles``
        (default ``lod_tiles``); returns what changed."""
        st = self.state
        t0, c0 = time.perf_counter(), time.thread_time()
        want = select_tiles(st.pyramid, camera_position, exaggeration=st.exaggeration,
                            z_local=float(np.mean(st.grid.z_range)), max_tiles=max_tiles or st.lod_tiles)
        have = set(self.visible_tiles())
        added = sorted((t for t in want if t not in have), key=lambda t: t[0])  # finest (closest) first
        finest = min(t[0] for t in want)
        finest_s = finest_cpu = 0.0
        if not have:
            self._cover_shared_tiles(want)
        for t in added:
            if t[0] > finest and not finest_s:
                finest_s, finest_cpu = time.perf_counter() - t0, time.thread_time() - c0
            st.cover_nodes.pop(t, None)  # replaced in the browser by this tile (same name)
            glb = self.tile_glb(st.tiles.get(t))
            st.tile_nodes[t] = st.scene_api.add_glb(tile_node_name(t), glb, scale=(1.0, 1.0, st.exaggeration),
                                                         cast_shadow=False, receive_shadow=False)
        for t in have - set(want):
            node = st.tile_nodes.pop(t, None)
            if node is not None:
                node.remove()
            st.tiles.drop_textures(t)
        dt = time.perf_counter() - t0
        st.timings["last_lod_s"] = dt
        cpu = time.thread_time() - c0
        return {"tiles": want, "added": added, "finest_level": finest, "seconds": dt,
                "finest_seconds": finest_s or dt, "cpu_seconds": cpu, "finest_cpu_seconds": finest_cpu or cpu}

    def _cover_shared_tiles(self, want: list[TileKey]) -> None:
        """A browser's first tiles: hide there the shared scene's (coarse) tiles that are not
        among them, by nodes of the same names, hidden, in its own scene (viser has no way to
        remove a shared node from one client); a tile of that name drawn later replaces it."""
        st = self.state
        if st.binding.current().client is None:
            return
        own = set(want)
        for t in list(getattr(st.binding.shared, "tile_nodes", None) or ()):
            if t not in own:
                st.cover_nodes[t] = st.scene_api.add_frame(tile_node_name(t), show_axes=False, visible=False)

    def recolour_tiles(self) -> float:
        """Every tile the current session shows coloured again (its legend too); returns seconds."""
        st = self.state
        t0 = time.perf_counter()
        with st.lock:
            shown = self.visible_tiles()
            for t, glb in zip(shown, self.tile_glbs([st.tiles.get(t) for t in shown]), strict=True):
                st.tile_nodes[t].glb_data = glb
            self.legends.update()
        dt = time.perf_counter() - t0
        st.timings["last_recolour_s"] = dt
        return dt

    def watch_camera(self, client: Any) -> None:
        """Re-select tiles when ``client``'s camera moves (the newest move wins)."""
        st = self.state
        session = st.binding.current()

        def moved(camera: Any) -> None:
            with st.binding.bound(session):
                pos = np.asarray(camera.position, float)
                st.latest(st.job_key + "lod", lambda: self.update_lod(pos))

        client.camera.on_update(moved)


def _contains(bounds: tuple[float, float, float, float], p: np.ndarray) -> bool:
    return bounds[0] <= p[0] <= bounds[2] and bounds[1] <= p[1] <= bounds[3]
