"""The terrain and its drapes (a part of :class:`gisslip.viewer.Viewer`): the layers found in
the scene, the terrain mesh, the rasters' drapes at its vertices, and the terrain's colours sent
to the current session's scene (made by :mod:`~gisslip.viewer.colouring`; the live drapes of
the slip model are :mod:`~gisslip.viewer.model_view`'s).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any, Protocol

from gisslip.errors import InputError
from gisslip.layer import LayerKind
from gisslip.layer_raster import RasterLayer
from gisslip.layer_vector import VectorLayer

from .colours import relief_shade
from .drape import (
    LIVE_DRAPES,
    LIVE_PEXC,
    LIVE_SLIP,
    LIVE_STD,
    SLIP_STYLE,
    STD_STYLE,
    TI_UNITS,
    pexc_style,
    raster_drapes,
)
from .glb import ColouredMesh
from .lod import LOD_AUTO_CELLS
from .terrain import TerrainGrid

if TYPE_CHECKING:
    import threading

    import numpy as np

    from .colouring import TerrainColouring
    from .drape import Drape
    from .legends import Legends
    from .lod import LevelOfDetail

__all__ = ["TerrainView", "ELEVATION_UNITS", "LIVE_SLIP", "LIVE_STD", "LIVE_PEXC", "LIVE_DRAPES", "SLIP_STYLE",
           "STD_STYLE", "pexc_style"]

#: Units of the raster the terrain is built from (the first raster layer in these units).
ELEVATION_UNITS = "m"


class TerrainViewState(Protocol):
    """What the terrain part reads of the viewer's state (it sets ``drape_key``, ``last_colours``, ``lod``)."""

    drape_key: str
    drapes: dict[str, Drape]
    dtm_name: str
    exaggeration: float
    last_colours: np.ndarray | None
    lock: threading.RLock
    lod: bool
    lod_asked: bool | None
    nodes: dict[str, Any]
    rasters: dict[str, RasterLayer]
    scene: Any
    server: Any
    timings: dict[str, float]
    triangle_budget: int
    vertex_xy: np.ndarray

    @property
    def dtm(self) -> RasterLayer: ...

    @property
    def grid(self) -> TerrainGrid: ...

    @property
    def mesh(self) -> ColouredMesh: ...

    @property
    def scene_api(self) -> Any: ...

    def use_layers(self, dtm_name: str, rasters: dict[str, RasterLayer], vectors: dict[str, VectorLayer],
                   tables: dict[str, Any], ti_names: list[str]) -> None: ...

    def use_terrain(self, grid: TerrainGrid, mesh: ColouredMesh, faces: np.ndarray,
                    gradient: tuple[np.ndarray, np.ndarray], shade: np.ndarray) -> None: ...


class TerrainView:
    """The layers found, the terrain built, the rasters' drapes, the terrain's colours sent (a
    part of the viewer).

    Given the viewer's state, the level of detail (the pyramid opened, its tiles recoloured),
    the terrain's colouring and the legends.
    """

    def __init__(self, state: TerrainViewState, lod: LevelOfDetail, colouring: TerrainColouring,
                 legends: Legends) -> None:
        self.state, self.lod, self.colouring, self.legends = state, lod, colouring, legends

    # ------------------------------------------------------------------ preparation
    def find_layers(self) -> None:
        """The scene's layers by kind; the terrain is the first raster in :data:`ELEVATION_UNITS`."""
        scene = self.state.scene
        layers = scene.layers
        rasters = {n: lyr for n, lyr in layers.items() if lyr.kind is LayerKind.RASTER and isinstance(lyr, RasterLayer)}
        elevation = [n for n, lyr in rasters.items() if lyr.units == ELEVATION_UNITS and lyr.count == 1]
        if not elevation:
            raise InputError(f"the viewer needs an elevation raster (a raster layer in {ELEVATION_UNITS!r}); "
                             f"layers: {scene.describe_layers()}", source=f"scene {scene.name!r}")
        self.state.use_layers(
            elevation[0], rasters,
            {n: lyr for n, lyr in layers.items() if lyr.kind is LayerKind.VECTOR and isinstance(lyr, VectorLayer)},
            {n: lyr for n, lyr in layers.items() if lyr.kind is LayerKind.TABLE},
            [n for n, lyr in rasters.items() if lyr.units == TI_UNITS and lyr.count == 1])

    def add_drapes(self) -> None:
        """Every raster's drapes, sampled at the terrain's vertices; the default drape the first
        raster that is not the terrain itself."""
        st = self.state
        cell = min(st.grid.cell)
        for name, layer in st.rasters.items():
            for d in raster_drapes(name, layer, st.vertex_xy, cell):
                st.drapes[d.key] = d
        others = [d.key for d in st.drapes.values() if d.layer not in (None, st.dtm_name)]
        st.drape_key = others[0] if others else st.dtm_name

    def build_terrain(self) -> None:
        """The terrain grid (the DTM decimated to the triangle budget, or the pyramid's overview
        with the level of detail), its mesh, gradient and relief shade."""
        st = self.state
        h, w = st.dtm.shape
        st.lod = bool(st.lod_asked) if st.lod_asked is not None else h * w > LOD_AUTO_CELLS
        grid = self.lod.open_pyramid() if st.lod else TerrainGrid.from_layer(st.dtm, st.triangle_budget)
        faces = grid.faces()
        strip = grid.strip()
        mesh = (ColouredMesh(grid.vertices(), strip, strip=True, quantize=True) if strip is not None
                else ColouredMesh(grid.vertices(), faces, quantize=True))
        gradient = grid.gradient()
        st.use_terrain(grid, mesh, faces, gradient, relief_shade(*gradient))

    # ------------------------------------------------------------------ colours
    def recolour(self) -> float:
        """Recompute the terrain colours and send them; returns the seconds it took."""
        st = self.state
        t0 = time.perf_counter()
        if st.lod:
            return self.lod.recolour_tiles()
        with st.lock:
            col = self.colouring.terrain_colors()
            glb = st.mesh.glb(col)
            st.last_colours = col
            if st.server is not None:
                self._send_terrain(glb)
            self.legends.update()
        dt = time.perf_counter() - t0
        st.timings["last_recolour_s"] = dt
        return dt

    def _send_terrain(self, glb: bytearray) -> None:
        st = self.state
        handle = st.nodes.get("terrain")
        if handle is not None:
            handle.glb_data = glb
        else:
            st.nodes["terrain"] = st.scene_api.add_glb(
                "/terrain", glb, scale=(1.0, 1.0, st.exaggeration), cast_shadow=False, receive_shadow=False)
