"""The terrain and its drapes (a part of :class:`gisslip.viewer.Viewer`): the layers found in
the scene, the terrain mesh, the slip models and their live risk, and the terrain's colours
sent to the current session's scene (made by :mod:`~gisslip.viewer.colouring`).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from gisslip.errors import GisslipError, InputError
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
    Drape,
    pexc_style,
    raster_drapes,
)
from .glb import ColouredMesh
from .lod import LOD_AUTO_CELLS
from .terrain import TerrainGrid
from .timeline import sol_range

if TYPE_CHECKING:
    from .colouring import TerrainColouring
    from .core import ViewerState
    from .legends import Legends
    from .lod import LevelOfDetail

__all__ = ["TerrainView", "ELEVATION_UNITS", "LIVE_SLIP", "LIVE_STD", "LIVE_PEXC", "LIVE_DRAPES", "SLIP_STYLE",
           "STD_STYLE", "pexc_style"]

#: Units of the raster the terrain is built from (the first raster layer in these units).
ELEVATION_UNITS = "m"


class TerrainView:
    """The layers found, the terrain built, the slip model and its live drapes, the terrain's
    colours sent (a part of the viewer).

    Given the viewer's state, the level of detail (the pyramid opened, its tiles recoloured),
    the terrain's colouring and the legends.
    """

    def __init__(self, state: ViewerState, lod: LevelOfDetail, colouring: TerrainColouring,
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

    def prepare(self) -> None:
        """Everything the viewer shows, made before it serves: layers, terrain, drapes, model, sols."""
        st = self.state
        t0 = time.perf_counter()
        self.find_layers()
        self.build_terrain()
        st.timings["terrain_s"] = time.perf_counter() - t0
        cell = min(st.grid.cell)
        for name, layer in st.rasters.items():
            for d in raster_drapes(name, layer, st.vertex_xy, cell):
                st.drapes[d.key] = d
        if st.models:
            self.use_model(*self.pair_model_and_ti())
        else:
            st.note("no slip model: open a run (--run) or pass model= for live risk and predictions")
        # default drape: the first raster layer that is not the terrain itself
        others = [d.key for d in st.drapes.values() if d.layer not in (None, st.dtm_name)]
        st.drape_key = others[0] if others else st.dtm_name
        st.timings["drapes_s"] = time.perf_counter() - t0
        st.sol_range = sol_range(st.vectors)
        st.sol = st.sol_range[1] if st.sol_range else None
        st.sol_from = st.sol_range[0] if st.sol_range else None
        st.timings["prepare_s"] = time.perf_counter() - t0

    def build_terrain(self) -> None:
        """The terrain grid (the DTM decimated to the triangle budget, or the pyramid's overview
        with the level of detail), its mesh, gradient and relief shade."""
        st = self.state
        h, w = st.dtm.shape
        st.lod = bool(st.lod_asked) if st.lod_asked is not None else h * w > LOD_AUTO_CELLS
        grid = self.lod.open_pyramid() if st.lod else TerrainGrid.from_layer(st.dtm, st.triangle_budget)
        faces = grid.faces()
        strip = grid.strip()
        mesh = (ColouredMesh(grid.vertices(), strip, strip=True) if strip is not None
                else ColouredMesh(grid.vertices(), faces))
        gradient = grid.gradient()
        st.use_terrain(grid, mesh, faces, gradient, relief_shade(*gradient))

    def pair_model_and_ti(self) -> tuple[str, str | None]:
        """The (model, TI raster) pair whose TI values fall most inside the model's training TI
        range (a gate fed TI on another scale than it learnt is meaningless); the run's default
        model wins ties."""
        st = self.state
        best: tuple[float, int, str, str | None] | None = None
        names = list(st.models)
        for i, name in enumerate(names):
            cf = st.models[name].closed_form()
            prefer = 0 if name == st.default_model else 1
            if cf.n_experts == 1 or cf.ti_range is None:
                cand = (0.5, prefer, name, st.ti_names[0] if st.ti_names else None)
            else:
                lo, hi = cf.ti_range
                pad = 0.1 * (hi - lo)
                for ti_name in st.ti_names:
                    v = st.drapes[ti_name].values()
                    v = v[np.isfinite(v)]
                    inside = float(np.mean((v >= lo - pad) & (v <= hi + pad))) if v.size else 0.0
                    cand = (inside, prefer, name, ti_name)
                    if best is None or (-cand[0], cand[1], names.index(cand[2])) < (-best[0], best[1],
                                                                                    names.index(best[2])):
                        best = cand
                continue
            if best is None or (-cand[0], cand[1], i) < (-best[0], best[1], names.index(best[2])):
                best = cand
        assert best is not None
        return best[2], best[3]

    def use_model(self, name: str, ti_name: str | None) -> None:
        """Make ``name`` the model of the live drapes and click predictions, gated on ``ti_name``."""
        from .risk import LiveRisk

        st = self.state
        model = st.models[name]
        st.model, st.model_name, st.ti_name = model, name, ti_name
        st.live = None
        if st.prepared_tiles is not None:
            st.prepared_tiles.clear()  # their live risk is the old model's
        try:
            ti = None
            if model.closed_form().n_experts > 1:
                if ti_name is None:
                    raise InputError(f"no thermal inertia raster (units {TI_UNITS!r}) for the model's gate",
                                     source=f"scene {st.scene.name!r}")
                ti = st.drapes[ti_name].values()
            live = LiveRisk(model, st.gradient, ti)
            live.set_heading(st.heading_deg)
        except (GisslipError, ValueError) as exc:  # a model the viewer cannot drape still answers clicks
            st.note(f"live risk unavailable: {exc}")
            for key in LIVE_DRAPES:
                st.drapes.pop(key, None)
            return
        st.live = live
        st.drapes[LIVE_PEXC] = Drape(LIVE_PEXC, pexc_style(st.slip_limit_pct), None,
                                       lambda: live.p_exceed(st.slip_limit_pct), live=True)
        st.drapes[LIVE_SLIP] = Drape(LIVE_SLIP, SLIP_STYLE, None, lambda: live.mean, live=True)
        st.drapes[LIVE_STD] = Drape(LIVE_STD, STD_STYLE, None, lambda: live.std, live=True)

    def set_model(self, name: str | None = None, ti_name: str | None = None) -> None:
        """Switch the slip model and/or the TI raster feeding its gate; recolours live drapes."""
        st = self.state
        name = name or st.model_name
        if name is None:
            raise InputError("no slip model to switch to", source="model")
        self.use_model(name, ti_name if ti_name is not None else st.ti_name)
        if hasattr(st.gui, "model_info"):
            st.gui.model_info.content = self.legends.model_info()
        if any(k in LIVE_DRAPES for k in (st.drape_key, st.base_key)):
            st.latest(st.job_key + "model", self.recolour)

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

    def set_slip_limit(self, limit_pct: float) -> float:
        """Set the slip limit; recolours the terrain when a P(exceed) drape is shown. Returns seconds."""
        st = self.state
        st.slip_limit_pct = float(limit_pct)
        if LIVE_PEXC in st.drapes:
            st.drapes[LIVE_PEXC].style = pexc_style(st.slip_limit_pct)
        if LIVE_PEXC in (st.drape_key, st.base_key):
            box: list[float] = []
            st.latest(st.job_key + "slip_limit", lambda: box.append(self.recolour()))
            return box[0] if box else 0.0
        self.legends.update()
        return 0.0

    def heading_changed(self) -> None:
        """The panel's heading controls changed: the worst heading, or the slider's."""
        st = self.state
        worst = bool(st.gui.worst_heading.value)
        st.gui.heading.disabled = worst
        self.set_heading(None if worst else float(st.gui.heading.value))

    def set_heading(self, heading_deg: float | None) -> None:
        """Heading for the heading-aware slope (degrees clockwise from north; None: worst heading)."""
        st = self.state
        st.heading_deg = heading_deg

        def job() -> None:
            if st.live is not None:
                st.live.set_heading(heading_deg)
                if st.drapes[st.drape_key].live if st.drape_key in st.drapes else False:
                    self.recolour()

        st.latest(st.job_key + "heading", job)

