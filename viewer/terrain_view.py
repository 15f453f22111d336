"""The terrain and its drapes (a part of :class:`gisslip.viewer.Viewer`): the layers found in
the scene, the terrain mesh, the slip models and their live risk, the vertex colours and
the camera views.

Colours: a drape's values become sRGB colours through its style (:meth:`Style.colorize`);
:class:`~gisslip.viewer.colours.TerrainPalette` then blends, linearises and shades them.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from gisslip.errors import GisslipError, InputError
from gisslip.layer import LayerKind, Style
from gisslip.layer_raster import RasterLayer
from gisslip.layer_vector import VectorLayer

from .colours import is_ramp, relief_shade, shaded_colours
from .core import GREY_BASE, NONE_DRAPE, ViewerCore
from .drape import (
    LIVE_DRAPES,
    LIVE_PEXC,
    LIVE_SLIP,
    LIVE_STD,
    NO_DATA_RGB,
    TI_UNITS,
    Drape,
    raster_drapes,
)
from .glb import ColouredMesh
from .lod import LOD_AUTO_CELLS
from .terrain import TerrainGrid

__all__ = ["TerrainDrapes", "ELEVATION_UNITS", "LIVE_SLIP", "LIVE_STD", "LIVE_PEXC", "LIVE_DRAPES", "SLIP_STYLE",
           "STD_STYLE", "pexc_style"]

#: Units of the raster the terrain is built from (the first raster layer in these units).
ELEVATION_UNITS = "m"
SLIP_STYLE = Style(label="Expected slip (%)", colormap="inferno", vmin=0.0, vmax=100.0)
STD_STYLE = Style(label="Slip std (%)", colormap="viridis", vmin=0.0, vmax=40.0)


def pexc_style(limit: float) -> Style:
    """The style of the live P(slip > limit) drape."""
    return Style(label=f"P(slip > {limit:g} %)", colormap="RdYlGn_r", vmin=0.0, vmax=1.0)


class TerrainDrapes(ViewerCore):
    """Layers, terrain, models, colours and camera views (a Viewer part)."""

    # ------------------------------------------------------------------ preparation
    def _find_layers(self) -> None:
        layers = self.scene.layers
        rasters = {n: lyr for n, lyr in layers.items() if lyr.kind is LayerKind.RASTER and isinstance(lyr, RasterLayer)}
        elevation = [n for n, lyr in rasters.items() if lyr.units == ELEVATION_UNITS and lyr.count == 1]
        if not elevation:
            raise InputError(f"the viewer needs an elevation raster (a raster layer in {ELEVATION_UNITS!r}); "
                             f"layers: {self.scene.describe_layers()}", source=f"scene {self.scene.name!r}")
        self.dtm_name = elevation[0]
        self._dtm = rasters[self.dtm_name]
        self.rasters = rasters
        self.ti_names = [n for n, lyr in rasters.items() if lyr.units == TI_UNITS and lyr.count == 1]
        self.ti_name = self.ti_names[0] if self.ti_names else None
        self.vectors = {n: lyr for n, lyr in layers.items()
                        if lyr.kind is LayerKind.VECTOR and isinstance(lyr, VectorLayer)}
        self.tables = {n: lyr for n, lyr in layers.items() if lyr.kind is LayerKind.TABLE}

    def _prepare(self) -> None:
        t0 = time.perf_counter()
        self._find_layers()
        h, w = self.dtm.shape
        self.lod = bool(self._lod_asked) if self._lod_asked is not None else h * w > LOD_AUTO_CELLS
        grid = self._open_pyramid() if self.lod else TerrainGrid.from_layer(self.dtm, self.triangle_budget)
        self._grid = grid
        self.vertex_xy = grid.vertex_xy()
        self._faces = grid.faces()
        strip = grid.strip()
        self._mesh = (ColouredMesh(grid.vertices(), strip, strip=True) if strip is not None
                      else ColouredMesh(grid.vertices(), self._faces))
        self._gradient = grid.gradient()
        self._shade = relief_shade(*self._gradient)
        self.timings["terrain_s"] = time.perf_counter() - t0
        cell = min(grid.cell)
        for name, layer in self.rasters.items():
            for d in raster_drapes(name, layer, self.vertex_xy, cell):
                self.drapes[d.key] = d
        if self.models:
            self._use_model(*self._pair_model_and_ti())
        else:
            self.note("no slip model: open a run (--run) or pass model= for live risk and predictions")
        # default drape: the first raster layer that is not the terrain itself
        others = [d.key for d in self.drapes.values() if d.layer not in (None, self.dtm_name)]
        self.drape_key = others[0] if others else self.dtm_name
        self.timings["drapes_s"] = time.perf_counter() - t0
        self.sol_range = self._sol_range()
        self.sol = self.sol_range[1] if self.sol_range else None
        self.sol_from = self.sol_range[0] if self.sol_range else None
        self.timings["prepare_s"] = time.perf_counter() - t0

    def _sol_range(self) -> tuple[int, int] | None:
        """(first, last) sol of the features of every vector layer with a ``sol`` column."""
        sols: list[float] = []
        for layer in self.vectors.values():
            if "sol" in layer.data.columns and len(layer.data):
                s = np.asarray(layer.data["sol"], float)
                s = s[np.isfinite(s)]
                if s.size:
                    sols += [float(s.min()), float(s.max())]
        return (int(min(sols)), int(max(sols))) if sols else None

    def _pair_model_and_ti(self) -> tuple[str, str | None]:
        """The (model, TI raster) pair whose TI values fall most inside the model's training TI
        range (a gate fed TI on another scale than it learnt is meaningless); the run's default
        model wins ties."""
        best: tuple[float, int, str, str | None] | None = None
        names = list(self.models)
        for i, name in enumerate(names):
            cf = self.models[name].closed_form()
            prefer = 0 if name == self._default_model else 1
            if cf.n_experts == 1 or cf.ti_range is None:
                cand = (0.5, prefer, name, self.ti_names[0] if self.ti_names else None)
            else:
                lo, hi = cf.ti_range
                pad = 0.1 * (hi - lo)
                for ti_name in self.ti_names:
                    v = self.drapes[ti_name].values()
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

    def _use_model(self, name: str, ti_name: str | None) -> None:
        """Make ``name`` the model of the live drapes and click predictions, gated on ``ti_name``."""
        from .risk import LiveRisk

        model = self.models[name]
        self.model, self.model_name, self.ti_name = model, name, ti_name
        self.live = None
        if self.prepared_tiles is not None:
            self.prepared_tiles.clear()  # their live risk is the old model's
        try:
            ti = None
            if model.closed_form().n_experts > 1:
                if ti_name is None:
                    raise InputError(f"no thermal inertia raster (units {TI_UNITS!r}) for the model's gate",
                                     source=f"scene {self.scene.name!r}")
                ti = self.drapes[ti_name].values()
            live = LiveRisk(model, self._gradient, ti)
            live.set_heading(self.heading_deg)
        except (GisslipError, ValueError) as exc:  # a model the viewer cannot drape still answers clicks
            self.note(f"live risk unavailable: {exc}")
            for key in LIVE_DRAPES:
                self.drapes.pop(key, None)
            return
        self.live = live
        self.drapes[LIVE_PEXC] = Drape(LIVE_PEXC, pexc_style(self.slip_limit_pct), None,
                                       lambda: live.p_exceed(self.slip_limit_pct), live=True)
        self.drapes[LIVE_SLIP] = Drape(LIVE_SLIP, SLIP_STYLE, None, lambda: live.mean, live=True)
        self.drapes[LIVE_STD] = Drape(LIVE_STD, STD_STYLE, None, lambda: live.std, live=True)

    def set_model(self, name: str | None = None, ti_name: str | None = None) -> None:
        """Switch the slip model and/or the TI raster feeding its gate; recolours live drapes."""
        name = name or self.model_name
        if name is None:
            raise InputError("no slip model to switch to", source="model")
        self._use_model(name, ti_name if ti_name is not None else self.ti_name)
        if hasattr(self.gui, "model_info"):
            self.gui.model_info.content = self._model_info()
        if any(k in LIVE_DRAPES for k in (self.drape_key, self.base_key)):
            self.latest(self.job_key + "model", self.recolour)

    # ------------------------------------------------------------------ colours
    def _drape_entry(self, key: str, drapes: dict[str, Drape] | None) -> Drape | None:
        """The drape ``key`` of the terrain, or of a tile (``drapes``) with the whole terrain's style."""
        d = (self.drapes if drapes is None else drapes).get(key)
        if d is not None and drapes is not None and key in self.drapes:  # a tile's: the terrain's colours
            d.style, d.valid_range = self.drapes[key].style, self.drapes[key].valid_range
        return d

    def terrain_colors(self, tile: Any = None) -> np.ndarray:
        """(N, 4) uint16 *linear* RGBA vertex colours: drape over base, times relief shading.

        The drape's sRGB colours come from its style (:meth:`Style.colorize`). A ramp drape
        shown alone is one table look-up per vertex (:class:`~gisslip.viewer.colours.TerrainPalette`),
        so a new slip limit costs one P(exceed) pass and that look-up; otherwise blending,
        linearisation (a lookup table) and shading are integer passes.
        """
        drapes, shade = (None, self._shade) if tile is None else (tile.drapes, tile.shade)
        n = self.grid.n_vertices if tile is None else tile.grid.n_vertices
        drape = self._drape_entry(self.drape_key, drapes) if self.drape_key != NONE_DRAPE else None
        if (drape is not None and drape.style is not None and is_ramp(drape.style) and self.base_key == GREY_BASE
                and self.drape_opacity >= 1.0):
            return self._palette.ramp(drape.values(), drape.style, drape.valid_range,
                                      shade if self.shading else None)
        base = self._drape_entry(self.base_key, drapes) if self.base_key != GREY_BASE else None
        rgb = np.empty((n, 3), np.uint8)
        rgb[:] = NO_DATA_RGB
        if base is not None:
            base_rgba = base.rgba()
            ok = base_rgba[:, 3] > 0
            rgb[ok] = base_rgba[ok, :3]
        if drape is not None:
            rgb = _over(rgb, drape.rgba(), self.drape_opacity)
        return shaded_colours(rgb, shade if self.shading else None)

    def recolour(self) -> float:
        """Recompute the terrain colours and send them; returns the seconds it took."""
        t0 = time.perf_counter()
        if self.lod:
            return self._recolour_tiles()
        with self._lock:
            col = self.terrain_colors()
            glb = self.mesh.glb(col)
            self._terrain_colors = col
            if self.server is not None:
                self._send_terrain(glb)
            self._update_legend()
        dt = time.perf_counter() - t0
        self.timings["last_recolour_s"] = dt
        return dt

    def _send_terrain(self, glb: bytearray) -> None:
        handle = self.nodes.get("terrain")
        if handle is not None:
            handle.glb_data = glb
        else:
            self.nodes["terrain"] = self.scene_api.add_glb(
                "/terrain", glb, scale=(1.0, 1.0, self.exaggeration), cast_shadow=False, receive_shadow=False)

    # ------------------------------------------------------------------ camera
    #: Vertical field of view of the map view, degrees: narrow, so the perspective camera
    #: looking straight down is close to an orthographic map (little relief displacement).
    MAP_FOV_DEG = 12.0
    FOV_3D_DEG = 60.0

    def _size(self) -> float:
        xmin, ymin, xmax, ymax = self.grid.extent
        return max(xmax - xmin, ymax - ymin, 1.0)

    def _setup_camera(self) -> None:
        cam = self.server.initial_camera
        size = self._size()
        cam.fov = math.radians(self.FOV_3D_DEG)
        cam.near, cam.far = size / 1000, size * 20
        pos, look = self._view_3d()
        cam.look_at = look
        cam.position = pos
        cam.up = (0.0, 0.0, 1.0)

    def _panel_offset(self) -> float:
        """East shift of the look-at point so the terrain is not under the control panel."""
        xmin, _, xmax, _ = self.grid.extent
        return 0.12 * (xmax - xmin)

    def _view_3d(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        size = self._size()
        zc = float(np.mean(self.grid.z_range)) * self.exaggeration
        dx = self._panel_offset()
        return (dx, -0.95 * size, zc + 0.75 * size), (dx, 0.0, zc)

    def _view_map(self) -> tuple[tuple[float, float, float], tuple[float, float, float], float]:
        """(camera position, look-at, distance) of the map view: straight down, north up."""
        xmin, ymin, xmax, ymax = self.grid.extent
        half = 0.5 * max(ymax - ymin, (xmax - xmin) * 0.8, 1.0) * 1.05
        zmax = self.grid.z_range[1] * self.exaggeration
        dist = half / math.tan(math.radians(self.MAP_FOV_DEG) / 2)
        dx = self._panel_offset()
        # a hair south of straight down, so the orbit controls keep north at the top
        return (dx, -1e-5 * dist, zmax + dist), (dx, 0.0, 0.0), dist

    def set_view(self, view: str, client: Any = None) -> None:
        """Point a client's camera (all clients when None) at the 3D view or the map view."""
        clients = [client] if client is not None else list(self.server.get_clients().values())
        size = self._size()
        for c in clients:
            cam = c.camera
            with c.atomic():
                if view == "map":
                    pos, look, dist = self._view_map()
                    cam.fov = math.radians(self.MAP_FOV_DEG)
                    # near plane as in 3D: zooming in on the map must not clip the terrain
                    cam.near, cam.far = size / 1000, dist * 3 + size
                else:
                    pos, look = self._view_3d()
                    cam.fov = math.radians(self.FOV_3D_DEG)
                    cam.near, cam.far = size / 1000, size * 20
                cam.up_direction = (0.0, 0.0, 1.0)
                cam.look_at = look
                cam.position = pos
                cam.look_at = look

    def _mesh_info(self) -> str:
        g = self.grid
        dx, dy = g.cell
        if self.lod:
            p = self.pyramid
            return (f"Terrain by level of detail: DTM {g.source_shape[1]} x {g.source_shape[0]} at "
                    f"{p.res:.2g} m, {p.levels + 1} levels of {p.tile}-cell tiles "
                    f"(coarsest {p.cell_m(p.levels):.3g} m), "
                    f"full resolution near the camera.")
        return (f"Terrain: {g.shape[1]} x {g.shape[0]} vertices, {len(self._faces):,} triangles "
                f"(budget {self.triangle_budget:,}; DTM {g.source_shape[1]} x {g.source_shape[0]}, "
                f"step {g.step}, {dx:.2g} m cells).")

    def _model_info(self) -> str:
        if self.model is None:
            return "No slip model loaded."
        cf = self.model.closed_form()
        thr = getattr(self.model, "ti_threshold_", float("nan"))
        txt = f"Model `{self.model_name}`: {cf.n_experts} expert(s), degree {cf.degree}"
        if thr is not None and np.isfinite(thr):
            txt += f", TI threshold {thr:.0f} {TI_UNITS}"
        if cf.ti_range is not None:
            txt += f"; trained on TI {cf.ti_range[0]:.0f}-{cf.ti_range[1]:.0f}, gate fed `{self.ti_name}`"
        txt += f"; slopes {cf.slope_range_deg[0]:.0f} to {cf.slope_range_deg[1]:.0f} deg"
        if self.live is None:
            txt += ". Live risk drapes unavailable (see notes)."
        return txt + "."

    def set_slip_limit(self, limit_pct: float) -> float:
        """Set the slip limit; recolours the terrain when a P(exceed) drape is shown. Returns seconds."""
        self.slip_limit_pct = float(limit_pct)
        if LIVE_PEXC in self.drapes:
            self.drapes[LIVE_PEXC].style = pexc_style(self.slip_limit_pct)
        if LIVE_PEXC in (self.drape_key, self.base_key):
            box: list[float] = []
            self.latest(self.job_key + "slip_limit", lambda: box.append(self.recolour()))
            return box[0] if box else 0.0
        self._update_legend()
        return 0.0

    def _heading_changed(self) -> None:
        worst = bool(self.gui.worst_heading.value)
        self.gui.heading.disabled = worst
        self.set_heading(None if worst else float(self.gui.heading.value))

    def set_heading(self, heading_deg: float | None) -> None:
        """Heading for the heading-aware slope (degrees clockwise from north; None: worst heading)."""
        self.heading_deg = heading_deg

        def job() -> None:
            if self.live is not None:
                self.live.set_heading(heading_deg)
                if self.drapes[self.drape_key].live if self.drape_key in self.drapes else False:
                    self.recolour()

        self.latest(self.job_key + "heading", job)


def _over(rgb: np.ndarray, drape: np.ndarray, opacity: float) -> np.ndarray:
    """sRGB ``rgb`` with the (N, 4) ``drape`` laid over it at ``opacity`` (its alpha too)."""
    alpha = drape[:, 3]
    if opacity >= 1.0 and np.all((alpha == 0) | (alpha == 255)):
        ok = alpha == 255
        if ok.all():
            return drape[:, :3]
        rgb[ok] = drape[ok, :3]
        return rgb
    a = alpha[:, None].astype(np.float32) * (opacity / 255.0)
    return np.clip(rgb * (1.0 - a) + drape[:, :3] * a, 0, 255).astype(np.uint8)
