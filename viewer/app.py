"""The viser viewer: one server, the scene's layers drawn from the layer plugin interface.

See ``docs/viewer.md`` for what a planner sees and does. By default the whole scene
(terrain, layers, GUI) is shared by every connected browser: a second client sees the same
scene and the same controls, and a client closing its tab changes nothing for the others.
With ``per_browser=True`` each browser has its own session (``gisslip.viewer.session``):
its own panel and scene nodes. Camera moves (3D / map view buttons) apply to the client that
pressed them. The planner's tools (measure, paths, least-risk paths, sol range) are in
``gisslip.viewer.planner``, the terrain by level of detail in ``gisslip.viewer.lod``.
"""

from __future__ import annotations

import contextlib
import html
import io
import math
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from gisslip.errors import InputError
from gisslip.net import is_loopback, parse_port
from gisslip.layer import LayerKind, RasterLayer, Style, VectorLayer

from gisslip.viewer.drape import (
    NO_DATA_RGB, TI_UNITS, Drape, describe_value, legend_html, raster_drapes, units_of,
)
from gisslip.viewer.glb import ColouredMesh, rgba8_to_linear16, srgb8_to_linear16
from gisslip.viewer.lod import LOD_AUTO_CELLS, LevelOfDetail
from gisslip.viewer.planner import CLICK_MODES, PlannerTools
from gisslip.viewer.session import PER_SESSION, PerSession, Session, SessionBinding
from gisslip.slope import gradient_at
from gisslip.viewer.terrain import DEFAULT_TRIANGLE_BUDGET, TerrainGrid, directional_slope_deg, hillshade
from gisslip.viewer.vectors import VectorGeometry, label_points, vector_geometry

__all__ = ["Viewer", "is_loopback", "ELEVATION_UNITS"]

#: Units of the raster the terrain is built from (the first raster layer in these units).
ELEVATION_UNITS = "m"
LIVE_SLIP = "model: expected slip (live)"
LIVE_STD = "model: slip std (live)"
LIVE_PEXC = "model: P(slip > limit) (live)"
NONE_DRAPE = "none (relief only)"
GREY_BASE = "grey relief"
#: File name of the standalone HTML the "Download standalone HTML" button sends to the browser.
HTML_DOWNLOAD_NAME = "gisslip_scene.html"
SLIP_STYLE = Style(label="Expected slip (%)", colormap="inferno", vmin=0.0, vmax=100.0)
STD_STYLE = Style(label="Slip std (%)", colormap="viridis", vmin=0.0, vmax=40.0)


def _pexc_style(limit: float) -> Style:
    return Style(label=f"P(slip > {limit:g} %)", colormap="RdYlGn_r", vmin=0.0, vmax=1.0)


class _Latest:
    """Run a job only for the newest request of its kind (slider drags queue many updates)."""

    def __init__(self) -> None:
        self._gen: dict[str, int] = {}
        self._gen_lock = threading.Lock()
        self._work_lock = threading.RLock()

    def __call__(self, key: str, job: Callable[[], None]) -> None:
        with self._gen_lock:
            gen = self._gen[key] = self._gen.get(key, 0) + 1
        with self._work_lock:
            with self._gen_lock:
                if self._gen[key] != gen:
                    return
            job()


class _Gui:
    """The GUI handles (attributes set while building; tests drive them through viser's API)."""


class Viewer(PlannerTools, LevelOfDetail):
    """A browser viewer of a scene (and a run's outputs), served by viser.

    Parameters
    ----------
    scene : gisslip.Scene
        The layers to show. The terrain is the first raster layer in metres
        (:data:`ELEVATION_UNITS`); every other raster can be draped on it; vector layers are
        drawn by geometry type; table layers feed the click plots.
    run : gisslip.run.Run or path, optional
        A run folder: its layers (fitted footprints, matched drives, risk maps) are added to
        the scene, and its default model is used unless ``model`` is given.
    host : str
        Interface to bind; loopback by default (the viewer has no authentication).
    port : int
        TCP port; 0 picks a free one (read it back from :attr:`url`).
    model : MixtureOfExperts, optional
        Fitted slip model for the live risk drapes and click predictions.
    triangle_budget : int
        Most triangles the terrain mesh may have; a larger DTM is decimated (block average)
        by the smallest integer step that fits.
    slip_limit_pct : float
        Initial slip limit for P(slip > limit), percent.
    per_browser : bool
        Give each connected browser its own panel and scene nodes (active drape, slip limit,
        sol range, click mode, drawn path, measure, least-risk plan, layer visibility,
        exaggeration; the camera is always per browser). Otherwise one GUI is shared by all.
    lod : bool, optional
        Terrain by level of detail (tiles of a DTM pyramid, full resolution near the camera);
        None: on for a DTM of more than :data:`~gisslip.viewer.lod.LOD_AUTO_CELLS` cells.
    tile_cache : path, optional
        Folder of the tile pyramid cache; default the run folder's ``viewer_tiles/``, else
        ``~/.cache/gisslip/viewer_tiles``.
    lod_tiles : int
        Most terrain tiles shown at once (128 x 128 cells each; 64 is about a million vertices).

    Examples
    --------
    >>> v = Viewer(Scene.open("sample_data")).start()   # doctest: +SKIP
    >>> print(v.url); v.serve_forever()                  # doctest: +SKIP
    """

    def __init__(self, scene: Any, *, run: Any = None, host: str = "127.0.0.1", port: int = 0, model: Any = None,
                 triangle_budget: int = DEFAULT_TRIANGLE_BUDGET, slip_limit_pct: float = 30.0,
                 per_browser: bool = False, lod: bool | None = None,
                 tile_cache: str | os.PathLike[str] | None = None, lod_tiles: int = 64) -> None:
        from gisslip.scene import Scene

        self._binding = SessionBinding(Session())
        self.per_browser = bool(per_browser)
        #: client id -> that browser's :class:`~gisslip.viewer.session.Session` (``per_browser``).
        self.sessions: dict[int, Session] = {}
        self._lod_asked = lod
        self.lod = False
        self._tile_cache = Path(tile_cache) if tile_cache is not None else None
        self.lod_tiles = int(lod_tiles)

        if run is not None and not hasattr(run, "run_layers"):
            from gisslip.run import Run

            run = Run.open(run)
        self.run = run
        if run is not None:
            layers = dict(scene.layers)
            layers.update(run.run_layers())
            scene = Scene.from_layers(layers, scene.crs, name=scene.name)
        self.models: dict[str, Any] = {}
        if model is not None:
            self.models["model (given)"] = model
        elif run is not None:
            for name in run.models:
                try:
                    self.models[name] = run.model(name)
                except Exception as exc:  # a run without a usable model still shows its layers
                    self._note(f"run model {name!r} not loaded: {exc}")
        self._default_model = (next(iter(self.models), None) if run is None or model is not None
                               else run.index.get("default_model"))
        self.model_name: str | None = None
        self.scene = scene
        self.model = model
        self.host = host
        self._port = parse_port(port, source="port")
        #: Set by :meth:`start` when the server listens on another port than the one asked for.
        self.port_note: str | None = None
        self._janitor: Any = None
        self.triangle_budget = int(triangle_budget)
        self.server: Any = None
        self.gui = _Gui()
        self.nodes: dict[str, Any] = {}
        self.timings: dict[str, float] = {}
        self.notes: list[str] = getattr(self, "notes", [])
        self.slip_limit_pct = float(slip_limit_pct)
        self.heading_deg: float | None = None
        self.exaggeration = 1.0
        self.shading = True
        self.drape_key = NONE_DRAPE
        self.base_key = GREY_BASE
        self.drape_opacity = 1.0
        self.sol: int | None = None
        self.click_mode = "Query"
        self.waypoints: list[tuple[float, float]] = []
        self.measure_points: list[tuple[float, float]] = []
        self.last_measure: dict[str, Any] | None = None
        self.plan_ends: dict[str, tuple[float, float]] = {}
        self.last_plan: dict[str, Any] | None = None
        self.last_segments: Any = None
        self.path_error: str | None = None
        self.sol_from: int | None = None
        self.last_query: dict[str, Any] | None = None
        self.last_route: dict[str, Any] | None = None
        self._latest = _Latest()
        self._lock = threading.RLock()
        self._stopped = threading.Event()
        self._layer_opacity: dict[str, float] = {}
        self._layer_visible: dict[str, bool] = {}
        self._vector_meshes: dict[str, tuple[ColouredMesh, np.ndarray]] = {}

    def _note(self, text: str) -> None:
        if not hasattr(self, "notes"):
            self.notes = []
        self.notes.append(text)

    # ------------------------------------------------------------------ preparation
    def _find_layers(self) -> None:
        rasters = {n: lyr for n, lyr in self.scene.layers.items() if lyr.kind is LayerKind.RASTER}
        elevation = [n for n, lyr in rasters.items() if lyr.units == ELEVATION_UNITS and lyr.count == 1]
        if not elevation:
            raise InputError(f"the viewer needs an elevation raster (a raster layer in {ELEVATION_UNITS!r}); "
                             f"layers: {self.scene.describe_layers()}", source=f"scene {self.scene.name!r}")
        self.dtm_name = elevation[0]
        self.dtm: RasterLayer = rasters[self.dtm_name]  # type: ignore[assignment]
        self.rasters: dict[str, RasterLayer] = rasters  # type: ignore[assignment]
        ti = [n for n, lyr in rasters.items() if lyr.units == TI_UNITS and lyr.count == 1]
        self.ti_name = ti[0] if ti else None
        self.vectors: dict[str, VectorLayer] = {
            n: lyr for n, lyr in self.scene.layers.items() if lyr.kind is LayerKind.VECTOR}  # type: ignore[misc]
        self.tables = {n: lyr for n, lyr in self.scene.layers.items() if lyr.kind is LayerKind.TABLE}

    def _prepare(self) -> None:
        t0 = time.perf_counter()
        self._find_layers()
        h, w = self.dtm.shape
        self.lod = bool(self._lod_asked) if self._lod_asked is not None else h * w > LOD_AUTO_CELLS
        grid = self._open_pyramid() if self.lod else TerrainGrid.from_layer(self.dtm, self.triangle_budget)
        self.grid = grid
        self._xy = grid.vertex_xy()
        self._faces = grid.faces()
        strip = grid.strip()
        self.mesh = (ColouredMesh(grid.vertices(), strip, strip=True) if strip is not None
                     else ColouredMesh(grid.vertices(), self._faces))
        gx, gy = grid.gradient()
        self._gradient = (gx, gy)
        # relief shading as a factor of 256 applied to linear colours (0.4 in shadow to 1 facing the sun)
        self._shade = np.round((0.4 + 0.6 * hillshade(gx, gy)) * 256).astype(np.uint32).ravel()
        self.timings["terrain_s"] = time.perf_counter() - t0
        cell = min(grid.cell)
        self.drapes: dict[str, Drape] = {}
        for name, layer in self.rasters.items():
            for d in raster_drapes(name, layer, self._xy, cell):
                self.drapes[d.key] = d
        self.live = None
        self.ti_names = [n for n, lyr in self.rasters.items() if lyr.units == TI_UNITS and lyr.count == 1]
        if self.models:
            name, ti_name = self._pair_model_and_ti()
            self._use_model(name, ti_name)
        else:
            self._note("no slip model: open a run (--run) or pass model= for live risk and predictions")
        # default drape: the first raster layer that is not the terrain itself
        others = [d.key for d in self.drapes.values() if d.layer not in (None, self.dtm_name)]
        self.drape_key = others[0] if others else self.dtm_name
        self.timings["drapes_s"] = time.perf_counter() - t0
        sols = []
        for layer in self.vectors.values():
            if "sol" in layer.data.columns and len(layer.data):
                s = np.asarray(layer.data["sol"], float)
                s = s[np.isfinite(s)]
                if s.size:
                    sols += [s.min(), s.max()]
        self.sol_range = (int(min(sols)), int(max(sols))) if sols else None
        self.sol = self.sol_range[1] if self.sol_range else None
        self.sol_from = self.sol_range[0] if self.sol_range else None
        self.timings["prepare_s"] = time.perf_counter() - t0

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
        from gisslip.viewer.risk import LiveRisk

        model = self.models[name]
        self.model, self.model_name, self.ti_name = model, name, ti_name
        self.live = None
        if self.lod:
            self._tiles.clear()  # their live risk is the old model's
        try:
            ti = None
            if model.closed_form().n_experts > 1:
                if ti_name is None:
                    raise InputError(f"no thermal inertia raster (units {TI_UNITS!r}) for the model's gate",
                                     source=f"scene {self.scene.name!r}")
                ti = self.drapes[ti_name].values()
            self.live = LiveRisk(model, self._gradient, ti)
            if self.heading_deg is not None:
                self.live.set_heading(self.heading_deg)
        except Exception as exc:
            self._note(f"live risk unavailable: {exc}")
            for key in (LIVE_PEXC, LIVE_SLIP, LIVE_STD):
                self.drapes.pop(key, None)
            return
        live = self.live
        self.drapes[LIVE_PEXC] = Drape(LIVE_PEXC, _pexc_style(self.slip_limit_pct), None,
                                       lambda: live.p_exceed(self.slip_limit_pct), live=True)
        self.drapes[LIVE_SLIP] = Drape(LIVE_SLIP, SLIP_STYLE, None, lambda: live.mean, live=True)
        self.drapes[LIVE_STD] = Drape(LIVE_STD, STD_STYLE, None, lambda: live.std, live=True)

    def set_model(self, name: str | None = None, ti_name: str | None = None) -> None:
        """Switch the slip model and/or the TI raster feeding its gate; recolours live drapes."""
        self._use_model(name or self.model_name, ti_name if ti_name is not None else self.ti_name)
        if hasattr(self.gui, "model_info"):
            self.gui.model_info.content = self._model_info()
        if any(k in (LIVE_PEXC, LIVE_SLIP, LIVE_STD) for k in (self.drape_key, self.base_key)):
            self._latest(self._job_key + "model", self.recolour)

    # ------------------------------------------------------------------ colours
    def _drape_rgba(self, key: str, drapes: dict[str, Drape] | None = None) -> np.ndarray | None:
        d = (self.drapes if drapes is None else drapes).get(key)
        if d is None:
            return None
        if drapes is not None and key in self.drapes:  # a tile's drape: the whole terrain's colours
            d.style, d.valid_range = self.drapes[key].style, self.drapes[key].valid_range
        return d.rgba()

    def terrain_colors(self, tile: Any = None) -> np.ndarray:
        """(N, 4) uint16 *linear* RGBA vertex colours: drape over base, times relief shading.

        The drape's sRGB colours come from its style (:meth:`Style.colorize`); blending,
        linearisation (a lookup table) and shading are integer passes, so a new slip limit
        costs one P(exceed) pass, one colormap lookup and a few vectorised copies.
        """
        drapes, shade = (None, self._shade) if tile is None else (tile.drapes, tile.shade)
        n = self.grid.n_vertices if tile is None else tile.grid.n_vertices
        base = self._drape_rgba(self.base_key, drapes) if self.base_key != GREY_BASE else None
        rgb = np.empty((n, 3), np.uint8)
        rgb[:] = NO_DATA_RGB
        if base is not None:
            ok = base[:, 3] > 0
            rgb[ok] = base[ok, :3]
        drape = self._drape_rgba(self.drape_key, drapes) if self.drape_key != NONE_DRAPE else None
        if drape is not None:
            alpha = drape[:, 3]
            if self.drape_opacity >= 1.0 and np.all((alpha == 0) | (alpha == 255)):
                ok = alpha == 255
                if ok.all():
                    rgb = drape[:, :3]
                else:
                    rgb[ok] = drape[ok, :3]
            else:
                a = alpha[:, None].astype(np.float32) * (self.drape_opacity / 255.0)
                rgb = np.clip(rgb * (1.0 - a) + drape[:, :3] * a, 0, 255).astype(np.uint8)
        out = np.empty((n, 4), np.uint16)
        lin = srgb8_to_linear16(rgb)
        if self.shading:
            np.right_shift(lin.astype(np.uint32) * shade[:, None], 8, out=lin, casting="unsafe")
        out[:, :3] = lin
        out[:, 3] = 65535
        return out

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

    def _send_terrain(self, glb: bytes) -> None:
        handle = self.nodes.get("terrain")
        if handle is not None:
            handle.glb_data = glb
        else:
            self.nodes["terrain"] = self._scene_api.add_glb(
                "/terrain", glb, scale=(1.0, 1.0, self.exaggeration), cast_shadow=False, receive_shadow=False)

    # ------------------------------------------------------------------ server
    @property
    def url(self) -> str:
        if self.server is None:
            raise RuntimeError("the viewer is not started; call start() first")
        host = self.server.get_host()
        shown = f"[{host}]" if ":" in host else host
        return f"http://{shown}:{self.server.get_port()}/"

    def start(self) -> Viewer:
        """Prepare the scene, start the server, build the GUI and send every node; returns self."""
        from gisslip.viewer.server import MemoryJanitor, check_listening_port, start_server

        t0 = time.perf_counter()
        self._prepare()
        server = start_server(self.host, self._port)
        self.server = server
        self.port_note = check_listening_port(self._port, server.get_port())
        self._janitor = MemoryJanitor().start()
        server.gui.configure_theme(show_share_button=False, control_width="medium",
                                   titlebar_content=None)
        server.scene.set_up_direction("+z")
        try:
            self._setup_camera()
            if self.per_browser:
                server.on_client_connect(self._client_connected)
                server.on_client_disconnect(self._client_disconnected)
            else:
                self._build_gui()
                self._send_scene()
                if self.lod:
                    server.on_client_connect(self._watch_camera)
            server.flush()
        except BaseException:
            self.stop()
            raise
        self.timings["start_s"] = time.perf_counter() - t0
        return self

    #: Session attributes a new browser starts from the shared session's values (view state;
    #: GUI handles, nodes and results are its own from the start).
    _INHERITED = ("drape_key", "base_key", "drape_opacity", "exaggeration", "shading", "sol", "sol_from",
                  "click_mode", "slip_limit_pct", "_layer_opacity", "_layer_visible")

    def _client_connected(self, client: Any) -> None:
        """A new browser (``per_browser``): its own session, panel and scene nodes."""
        session = Session(client.scene, client.gui, client)
        session.copy_state(self._binding.shared, self._INHERITED)
        for name, value in (("gui", _Gui()), ("nodes", {}), ("_vector_meshes", {}), ("waypoints", []),
                            ("measure_points", []), ("plan_ends", {})):
            setattr(session, name, value)
        for name in PER_SESSION:
            if not hasattr(session, name):
                setattr(session, name, None)
        self.sessions[client.client_id] = session
        with self._binding.bound(session):
            self._build_gui()
            self._send_scene()
            if self.lod:
                self._watch_camera(client)

    def _client_disconnected(self, client: Any) -> None:
        self.sessions.pop(client.client_id, None)

    def session_of(self, client: Any) -> Session:
        """The session of a connected browser (a viser client or its id), ``per_browser`` only."""
        return self.sessions[getattr(client, "client_id", client)]

    def stop(self) -> None:
        """Stop the server (idempotent); the port is free when this returns."""
        server, self.server = self.server, None
        self._stopped.set()
        if self._janitor is not None:
            self._janitor.stop()
        if server is not None:
            with contextlib.redirect_stdout(io.StringIO()):
                server.stop()

    def serve_forever(self) -> None:
        """Serve until Ctrl-C (or :meth:`stop` from another thread), then stop."""
        if self.server is None:
            self.start()
        try:
            while not self._stopped.wait(0.5):
                pass
        except KeyboardInterrupt:
            pass
        finally:
            self.stop()

    def __enter__(self) -> Viewer:
        return self.start() if self.server is None else self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    def save_html(self, path: str | os.PathLike[str]) -> Path:
        """Write the current 3D scene as one standalone HTML file (opens offline, no server).

        The file holds viser's client and the scene's nodes as they are now (terrain with
        its current drape, layers, labels, scale bar) and a fixed panel with the legend and
        the layer list (:meth:`static_panel_html`); the interactive GUI is not included.
        """
        from gisslip._atomic import write_text_atomic

        return write_text_atomic(path, self.scene_html())

    def scene_html(self, client: Any = None) -> str:
        """The current 3D scene as one standalone HTML document (see :meth:`save_html`).

        With ``per_browser``, the scene of ``client`` (default: the newest browser)."""
        from gisslip.viewer.server import client_scene_html

        if self.server is None:
            raise RuntimeError("the viewer is not started; call start() first")
        session = self._binding.current()
        if self.per_browser and session.client is None:
            if client is None and not self.sessions:
                raise RuntimeError("per_browser: no browser is connected, so there is no scene to save")
            session = self.session_of(client) if client is not None else self.sessions[max(self.sessions)]
        with self._lock, self._binding.bound(session):
            self.server.flush()
            page = (client_scene_html(self.server, session.client) if session.client is not None
                    else self.server.get_scene_serializer().as_html())
            return _with_panel(page, self.static_panel_html())

    def static_panel_html(self) -> str:
        """The legend and the layer list as a fixed HTML panel (the standalone file has no GUI)."""
        rows = []
        for name, layer in self.vectors.items():
            shown = self._layer_visible.get(name, True)
            n = len(self._layer_frame(name))
            rows.append(f"<li style='{'' if shown else 'color:#999;text-decoration:line-through'}'>"
                        f"{html.escape(name)}: {html.escape(layer.style.label)} ({n} features"
                        f"{'' if shown else ', hidden'})</li>")
        sols = (f"<div>sols {self.sol_from} to {self.sol}</div>" if self.sol_range is not None else "")
        return (f"<div id='gisslip-panel' style='position:fixed;top:8px;right:8px;width:280px;max-height:90vh;"
                f"overflow:auto;background:rgba(255,255,255,0.92);color:#111;font:13px sans-serif;padding:8px;"
                f"border-radius:6px;z-index:1000'><div style='font-weight:bold'>{html.escape(self.scene.name)}</div>"
                f"<div style='margin:4px 0'><b>Terrain drape</b></div>{self._legend()}"
                f"<div style='margin:6px 0 2px'><b>Layers</b></div><ul style='margin:0;padding-left:1.2em'>"
                f"{''.join(rows)}</ul>{sols}<div style='margin-top:4px'>{self._vector_legends()}</div>"
                f"<div style='color:#666;margin-top:4px'>DTM {html.escape(self.dtm_name)}; "
                f"{html.escape(self._mesh_info())}</div></div>")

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

    # ------------------------------------------------------------------ scene nodes
    @property
    def _scene_api(self) -> Any:
        """Where the current session draws: its client's scene, or the shared one."""
        session = self._binding.current()
        return session.scene if session.scene is not None else self.server.scene

    def _send_scene(self) -> None:
        scene = self._scene_api
        self.server.scene.world_axes.visible = False
        self.recolour()
        if self.lod:
            self.update_lod(self._view_3d()[0])
        for name, layer in self.vectors.items():
            self.nodes[f"layer:{name}"] = scene.add_frame(f"/layers/{name}", show_axes=False)
            self._layer_visible.setdefault(name, True)
            self._layer_opacity.setdefault(name, float(layer.style.opacity))
            self._draw_vector(name)
        self._draw_overlay()
        session = self._binding.current()
        if session.client is not None:
            self._binding.on_scene_click(session, self._on_scene_click)
        else:
            scene.on_click()(self._on_scene_click)

    def _layer_frame(self, name: str):
        return self._time_filter(self.vectors[name].data)

    def _draw_vector(self, name: str) -> None:
        layer = self.vectors[name]
        scene = self._scene_api
        frame = self._layer_frame(name)
        geom: VectorGeometry = vector_geometry(frame, layer.style, self.surface, layer.valid_range)
        e = (1.0, 1.0, self.exaggeration)
        prefix = f"/layers/{name}"
        for part in ("points", "lines", "fill"):
            old = self.nodes.pop(f"{name}:{part}", None)
            if old is not None:
                old.remove()
        if len(geom.tri_vertices):
            n = len(geom.tri_vertices)
            mesh = ColouredMesh(geom.tri_vertices, np.arange(n, dtype=np.uint32).reshape(-1, 3))
            col = rgba8_to_linear16(geom.tri_colors)
            self._vector_meshes[name] = (mesh, col)
            self.nodes[f"{name}:fill"] = scene.add_glb(f"{prefix}/fill", mesh.glb(col, self._layer_opacity[name]),
                                                       scale=e, cast_shadow=False, receive_shadow=False)
        if len(geom.segments):
            self.nodes[f"{name}:lines"] = scene.add_line_segments(
                f"{prefix}/lines", geom.segments, geom.segment_colors, thickness=float(layer.style.line_width),
                thickness_units="screen", scale=e)
        if len(geom.points):
            self.nodes[f"{name}:points"] = scene.add_point_cloud(
                f"{prefix}/points", geom.points, geom.point_colors, point_size=float(geom.point_size),
                point_shape="circle", precision="float32", scale=e)
        self._draw_labels(name, frame)
        self.timings[f"layer_{name}_features"] = float(len(frame))

    def _draw_labels(self, name: str, frame: Any) -> None:
        for key in [k for k in self.nodes if k.startswith(f"{name}:label")]:
            self.nodes.pop(key).remove()
        for i, (text, x, y) in enumerate(label_points(frame)):
            lx, ly = self.grid.to_local(x, y)
            z = float(self.surface.drape_z(np.array([x]), np.array([y]), 3.0)[0]) * self.exaggeration
            self.nodes[f"{name}:label{i}"] = self._scene_api.add_label(
                f"/layers/{name}/label{i}", text, position=(float(lx), float(ly), z), font_screen_scale=0.9,
                anchor="bottom-center")
            self.nodes[f"{name}:label{i}"]._gisslip_xyz = (float(lx), float(ly), z / self.exaggeration)

    def _draw_overlay(self) -> None:
        """North arrow and scale bar at the south-west corner, above the terrain."""
        scene = self._scene_api
        xmin, ymin, xmax, ymax = self.grid.extent
        width = xmax - xmin
        target = width / 5
        mag = 10 ** math.floor(math.log10(max(target, 1e-6)))
        bar = max(m * mag for m in (1, 2, 5) if m * mag <= target) if target >= mag else mag
        self.scale_bar_m = float(bar)
        zmax = self.grid.z_range[1]
        self._overlay_z = zmax + 1.0
        x0, y0 = xmin + 0.05 * width, ymin + 0.06 * (ymax - ymin)
        tick = 0.02 * width
        seg = np.array([[[x0, y0, 0], [x0 + bar, y0, 0]], [[x0, y0 - tick, 0], [x0, y0 + tick, 0]],
                        [[x0 + bar, y0 - tick, 0], [x0 + bar, y0 + tick, 0]],
                        [[x0 + bar / 2, y0 - tick / 2, 0], [x0 + bar / 2, y0 + tick / 2, 0]]], np.float32)
        ax, ay, alen = x0, y0 + 0.08 * (ymax - ymin), 0.1 * (ymax - ymin)
        arrow = np.array([[[ax, ay, 0], [ax, ay + alen, 0]],
                          [[ax, ay + alen, 0], [ax - alen * 0.25, ay + alen * 0.7, 0]],
                          [[ax, ay + alen, 0], [ax + alen * 0.25, ay + alen * 0.7, 0]]], np.float32)
        frame = scene.add_frame("/overlay", show_axes=False, position=(0, 0, self._overlay_z * self.exaggeration))
        self.nodes["overlay"] = frame
        white = np.full(seg.shape, 255, np.uint8)
        self.nodes["overlay:scale"] = scene.add_line_segments("/overlay/scale", seg, white, thickness=4.0, thickness_units="screen")
        self.nodes["overlay:north"] = scene.add_line_segments("/overlay/north", arrow,
                                                              np.full(arrow.shape, 255, np.uint8), thickness=4.0, thickness_units="screen")
        unit = f"{bar:g} m" if bar < 1000 else f"{bar / 1000:g} km"
        self.nodes["overlay:scale_label"] = scene.add_label(
            "/overlay/scale_label", unit, position=(x0 + bar / 2, y0 + 2 * tick, 0), font_screen_scale=1.0,
            anchor="bottom-center")
        self.nodes["overlay:north_label"] = scene.add_label(
            "/overlay/north_label", "N", position=(ax, ay + alen * 1.15, 0), font_screen_scale=1.2,
            anchor="bottom-center")

    def _overlay_visible(self, visible: bool) -> None:
        node = self.nodes.get("overlay")
        if node is not None:
            node.visible = visible

    def _apply_exaggeration(self) -> None:
        e = float(self.exaggeration)
        for key, node in list(self.nodes.items()):
            if key == "terrain" or key.endswith((":points", ":lines", ":fill")) or key.startswith(("path:", "tile:")) \
                    or key == "click:marker":
                node.scale = (1.0, 1.0, e)
            elif ":label" in key:
                lx, ly, z = node._gisslip_xyz
                node.position = (lx, ly, z * e)
        if "overlay" in self.nodes:
            self.nodes["overlay"].position = (0.0, 0.0, self._overlay_z * e)

    # ------------------------------------------------------------------ GUI
    def _build_gui(self) -> None:
        session = self._binding.current()
        gui = self._binding.gui_api(session) if session.client is not None else self.server.gui
        g = self.gui
        with gui.add_folder("View"):
            g.view = gui.add_button_group("Camera", ("3D view", "Map view"))
            g.view.on_click(lambda ev: self.set_view("map" if ev.target.value == "Map view" else "3d", ev.client))
            g.exaggeration = gui.add_slider("Vertical exaggeration", 1.0, 10.0, 0.5, 1.0)
            g.exaggeration.on_update(lambda _: self._set("exaggeration", float(g.exaggeration.value),
                                                         self._apply_exaggeration))
            g.shading = gui.add_checkbox("Relief shading", True)
            g.shading.on_update(lambda _: self._set("shading", bool(g.shading.value), self.recolour))
            g.mesh_info = gui.add_markdown(self._mesh_info())
        with gui.add_folder("Terrain drape"):
            options = [NONE_DRAPE, *self.drapes]
            g.drape = gui.add_dropdown("Active raster", options, initial_value=self.drape_key)
            g.drape.on_update(lambda _: self._set("drape_key", g.drape.value, self.recolour))
            g.drape_opacity = gui.add_slider("Drape opacity", 0.0, 1.0, 0.05, 1.0)
            g.drape_opacity.on_update(lambda _: self._set("drape_opacity", float(g.drape_opacity.value),
                                                          self.recolour))
            g.base = gui.add_dropdown("Under the drape", [GREY_BASE, *[k for k, d in self.drapes.items()
                                                                      if not d.live]],
                                      initial_value=GREY_BASE)
            g.base.on_update(lambda _: self._set("base_key", g.base.value, self.recolour))
            g.legend = gui.add_html(self._legend())
        with gui.add_folder("Layers"):
            g.layer_visible = {}
            g.layer_opacity = {}
            for name, layer in self.vectors.items():
                cb = gui.add_checkbox(f"{name}", True, hint=layer.style.label)
                cb.on_update(lambda ev, n=name: self.set_layer_visible(n, bool(ev.target.value)))
                g.layer_visible[name] = cb
                types = set(layer.data.geometry.geom_type.dropna().unique()) if len(layer.data) else set()
                if types & {"Polygon", "MultiPolygon"}:
                    sl = gui.add_slider(f"{name} opacity", 0.0, 1.0, 0.05, float(layer.style.opacity))
                    sl.on_update(lambda ev, n=name: self.set_layer_opacity(n, float(ev.target.value)))
                    g.layer_opacity[name] = sl
            g.layer_legends = gui.add_html(self._vector_legends())
        with gui.add_folder("Model"):
            if self.models:
                g.model = gui.add_dropdown("Slip model", list(self.models), initial_value=self.model_name)
                g.model.on_update(lambda _: self.set_model(g.model.value))
                if self.ti_names:
                    g.ti_source = gui.add_dropdown("TI for the gate", self.ti_names,
                                                   initial_value=self.ti_name or self.ti_names[0])
                    g.ti_source.on_update(lambda _: self.set_model(ti_name=g.ti_source.value))
            g.slip_limit = gui.add_slider("Slip limit (%)", 0.0, 100.0, 1.0, float(self.slip_limit_pct))
            g.slip_limit.on_update(lambda _: self.set_slip_limit(float(g.slip_limit.value)))
            g.worst_heading = gui.add_checkbox("Worst heading", True, hint="slope straight up the gradient")
            g.heading = gui.add_slider("Heading (deg from N)", 0, 359, 1, 0, disabled=True)
            g.worst_heading.on_update(lambda _: self._heading_changed())
            g.heading.on_update(lambda _: self._heading_changed())
            if self.sol_range is not None:
                lo, hi = self.sol_range
                g.sol_from = gui.add_slider("From sol", lo, max(hi, lo + 1), 1, lo)
                g.sol_from.on_update(lambda _: self.set_sol_range(int(g.sol_from.value), None))
                g.sol = gui.add_slider("To sol", lo, max(hi, lo + 1), 1, hi)
                g.sol.on_update(lambda _: self.set_sol(int(g.sol.value)))
            else:
                g.sol = g.sol_from = None
            g.model_info = gui.add_markdown(self._model_info())
        with gui.add_folder("Click"):
            g.click_mode = gui.add_dropdown("Click does", CLICK_MODES, initial_value="Query")
            g.click_mode.on_update(lambda _: setattr(self, "click_mode", g.click_mode.value))
            g.info = gui.add_markdown("Click the terrain for the values under it.")
            g.plot = gui.add_image(np.full((8, 8, 3), 255, np.uint8), label="Footprint TI fit", visible=False)
        self._build_planner_gui(gui)
        with gui.add_folder("Export", expand_by_default=False):
            # the file goes to the browser that asked, as a download: no client names a server path
            g.save = gui.add_button("Download standalone HTML")
            g.save.on_click(lambda ev: self._download_html(ev.client))
            g.save_info = gui.add_markdown("")
        if self.notes:
            g.notes = gui.add_markdown("\n".join(f"- {html.escape(n)}" for n in self.notes))

    @property
    def _job_key(self) -> str:
        """Prefix of the current session's latest-only job keys (one browser's slider drags
        never cancel another's)."""
        return f"{id(self._binding.current())}:"

    def _set(self, attr: str, value: Any, then: Callable[[], Any]) -> None:
        setattr(self, attr, value)
        self._latest(self._job_key + attr, then)

    def _mesh_info(self) -> str:
        g = self.grid
        dx, dy = g.cell
        if self.lod:
            p = self.pyramid
            return (f"Terrain by level of detail: DTM {g.source_shape[1]} x {g.source_shape[0]} at "
                    f"{p.res:.2g} m, {p.levels + 1} levels of {p.tile}-cell tiles (coarsest {p.cell_m(p.levels):.3g} m), "
                    f"full resolution near the camera.")
        return (f"Terrain: {g.shape[1]} x {g.shape[0]} vertices, {len(self._faces):,} triangles "
                f"(budget {self.triangle_budget:,}; DTM {g.source_shape[1]} x {g.source_shape[0]}, "
                f"step {g.step}, {dx:.2g} m cells).")

    def _legend(self) -> str:
        parts = []
        for key, role in ((self.drape_key, "drape"), (self.base_key, "under")):
            d = self.drapes.get(key)
            if d is None:
                continue
            layer = self.scene.layers.get(d.layer) if d.layer else None
            layer_units = layer.band_units(d.band or 1) if hasattr(layer, "band_units") else getattr(layer, "units", "")
            units = units_of(d.style, layer_units if layer_units not in ("1", "index", "bitmask") else "")
            style = _pexc_style(self.slip_limit_pct) if key == LIVE_PEXC else d.style  # this session's limit
            parts.append(legend_html(style, d.valid_range, title=f"{style.label if style else key}", units=units))
        if not parts:
            parts.append("<div style='font-size:0.8em'>relief shading only</div>")
        return "<hr style='margin:2px 0'>".join(parts)

    def _vector_legends(self) -> str:
        out = []
        for name, layer in self.vectors.items():
            st = layer.style
            if st.attribute and st.attribute in layer.data.columns:
                out.append(legend_html(st, layer.valid_range, title=f"{name}: {st.label}",
                                       units=units_of(st, layer.units)))
            else:
                out.append(legend_html(st.replace(colormap=None, categories=()), title=f"{name}: {st.label}"))
        return "".join(out)

    def _update_legend(self) -> None:
        if hasattr(self.gui, "legend"):
            self.gui.legend.content = self._legend()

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

    # ------------------------------------------------------------------ control actions
    def set_layer_visible(self, name: str, visible: bool) -> None:
        self._layer_visible[name] = visible
        node = self.nodes.get(f"layer:{name}")
        if node is not None:
            node.visible = visible

    def set_layer_opacity(self, name: str, opacity: float) -> None:
        self._layer_opacity[name] = opacity
        entry = self._vector_meshes.get(name)
        node = self.nodes.get(f"{name}:fill")
        if entry is not None and node is not None:
            mesh, col = entry
            node.glb_data = mesh.glb(col, opacity)

    def set_slip_limit(self, limit_pct: float) -> float:
        """Set the slip limit; recolours the terrain when a P(exceed) drape is shown. Returns seconds."""
        self.slip_limit_pct = float(limit_pct)
        if LIVE_PEXC in self.drapes:
            self.drapes[LIVE_PEXC].style = _pexc_style(self.slip_limit_pct)
        if LIVE_PEXC in (self.drape_key, self.base_key):
            box: list[float] = []
            self._latest(self._job_key + "slip_limit", lambda: box.append(self.recolour()))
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

        self._latest(self._job_key + "heading", job)

    def set_sol(self, sol: int) -> None:
        """Show the features of layers with a ``sol`` column up to ``sol`` (from the range's start)."""
        self.set_sol_range(None, sol)

    def _download_html(self, client: Any) -> None:
        content = self.scene_html(client if self.per_browser else None).encode()
        client.send_file_download(HTML_DOWNLOAD_NAME, content, save_immediately=True)
        self.gui.save_info.content = f"Sent `{HTML_DOWNLOAD_NAME}` ({len(content) / 1e6:.1f} MB) to your browser."

    # ------------------------------------------------------------------ clicks
    def _on_scene_click(self, event: Any) -> None:
        hit = self.grid.intersect(event.ray_origin, event.ray_direction, self.exaggeration)
        if hit is None:
            self.gui.info.content = "No terrain under the click."
            return
        hit = self.refine_hit(event.ray_origin, event.ray_direction, hit)
        x, y = self.grid.to_scene(hit[0], hit[1])
        self.handle_click(float(x), float(y))

    def handle_click(self, x: float, y: float) -> dict[str, Any] | None:
        """What a click at scene-CRS (x, y) does in the current click mode."""
        actions = {"Add waypoint": self.add_waypoint, "Measure": self.add_measure_point,
                   "Move nearest waypoint": self.move_nearest_waypoint,
                   "Delete nearest waypoint": self.delete_nearest_waypoint,
                   "Pick start": lambda a, b: self.pick_end("start", a, b),
                   "Pick goal": lambda a, b: self.pick_end("goal", a, b)}
        if self.click_mode in actions:
            return actions[self.click_mode](x, y)
        q = self.query(x, y)
        self.gui.info.content = self._query_markdown(q)
        self._mark(x, y)
        self._footprint_plot(q)
        return q

    def _mark(self, x: float, y: float) -> None:
        lx, ly = self.grid.to_local(x, y)
        z = float(self.surface.drape_z(np.array([x]), np.array([y]), 0.5)[0])
        size = max(1.0, 2.0 * min(self.grid.cell))
        old = self.nodes.pop("click:marker", None)
        if old is not None:
            old.remove()
        self.nodes["click:marker"] = self._scene_api.add_point_cloud(
            "/click/marker", np.array([[lx, ly, z]], np.float32), np.array([[255, 0, 255]], np.uint8),
            point_size=size, point_shape="diamond", precision="float32", scale=(1.0, 1.0, self.exaggeration))

    def query(self, x: float, y: float) -> dict[str, Any]:
        """Everything the viewer knows at a scene-CRS point (what the click panel shows).

        Returns
        -------
        dict
            ``x, y`` (scene CRS, m), ``lon, lat`` (deg), ``elevation_m``, ``slope_deg``
            (magnitude), ``aspect_deg`` (downhill direction, clockwise from north),
            ``heading_deg`` and ``slope_along_deg`` (the slope the model uses: along the
            heading, or the magnitude for the worst heading), ``rasters`` (name -> value,
            text), and with a model ``slip_mean_pct``, ``slip_std_pct``, ``p_exceed``,
            ``gates``; ``features`` (layer -> list of attribute dicts) under or near the point.
        """
        from gisslip.crs import to_lonlat

        q: dict[str, Any] = {"x": x, "y": y}
        lon, lat = to_lonlat(np.array([x]), np.array([y]), self.scene.crs)
        q["lon"], q["lat"] = float(lon[0]), float(lat[0])
        pt = np.array([[x, y]])
        q["elevation_m"] = float(self.dtm.sample(pt)[0])
        gx, gy = gradient_at(self.dtm, x, y)  # the risk map's own rover-scale plane fit
        q["slope_deg"] = float(np.degrees(np.arctan(math.hypot(gx, gy)))) if np.isfinite(gx) else float("nan")
        q["aspect_deg"] = float(np.degrees(np.arctan2(-gx, -gy)) % 360) if np.isfinite(gx) else float("nan")
        q["heading_deg"] = self.heading_deg
        q["slope_along_deg"] = float(directional_slope_deg(np.array(gx), np.array(gy), self.heading_deg))
        rasters: dict[str, tuple[float, str]] = {}
        for key, d in self.drapes.items():
            if d.live or d.layer is None:
                continue
            layer = self.rasters[d.layer]
            if d.band is None:  # RGB
                vals = [float(layer.sample(pt, band=b)[0]) for b in range(1, layer.count + 1)]
                rasters[key] = (float("nan"), "RGB " + ", ".join("-" if not np.isfinite(v) else f"{v:.0f}"
                                                                  for v in vals))
                continue
            v = float(layer.sample(pt, band=d.band)[0])
            rasters[key] = (v, describe_value(d.style, v, layer.units if layer.units not in ("class",) else ""))
        q["rasters"] = rasters
        ti = rasters.get(self.ti_name, (float("nan"), ""))[0] if self.ti_name else float("nan")
        q["ti"] = ti
        if self.model is not None:
            try:
                n_exp = int(getattr(self.model, "n_experts", 1))
                ti_arg = np.array([ti]) if n_exp > 1 else None
                mean, std = self.model.predict_dist(np.array([q["slope_along_deg"]]), ti_arg)
                q["slip_mean_pct"], q["slip_std_pct"] = float(mean[0]), float(std[0])
                q["p_exceed"] = float(self.model.prob_exceeds(self.slip_limit_pct, np.array([q["slope_along_deg"]]),
                                                              ti_arg)[0])
                q["gates"] = [float(g) for g in self.model.gate_probabilities(np.array([ti]) if n_exp > 1
                                                                              else np.array([0.0]))[0]]
            except Exception as exc:
                q["model_error"] = str(exc)
        feats: dict[str, list[dict[str, Any]]] = {}
        near = max(2.0, 3 * min(self.grid.cell))
        for name, layer in self.vectors.items():
            if not self._layer_visible.get(name, True):
                continue
            frame = self._layer_frame(name)
            if len(frame) == 0:
                continue
            geoms = np.asarray(frame.geometry.values, dtype=object)
            p = shapely.Point(x, y)
            is_poly = np.isin(shapely.get_type_id(geoms), (3, 6))
            hit = np.flatnonzero(is_poly & shapely.contains_xy(geoms, x, y))
            if hit.size == 0:
                d = shapely.distance(geoms, p)
                order = np.argsort(d)
                hit = order[:1][d[order[:1]] <= near] if len(order) else order
            rows = []
            for i in hit[:5]:
                row = frame.iloc[int(i)]
                rows.append({k: row[k] for k in frame.columns if k != "geometry"})
            if rows:
                feats[name] = rows
        q["features"] = feats
        q["times"] = self.feature_times(feats)
        self.last_query = q
        return q

    def _query_markdown(self, q: dict[str, Any]) -> str:
        def f(v: Any, fmt: str = ".2f") -> str:
            return "n/a" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, fmt)

        heading = "worst" if q["heading_deg"] is None else f"{q['heading_deg']:.0f} deg"
        lines = [f"**lon, lat** {q['lon']:.6f}, {q['lat']:.6f} deg  ",
                 f"**x, y** {q['x']:.1f}, {q['y']:.1f} m  ",
                 f"**elevation** {f(q['elevation_m'])} m  ",
                 f"**slope** {f(q['slope_deg'], '.1f')} deg, facing {f(q['aspect_deg'], '.0f')} deg; "
                 f"along heading ({heading}) {f(q['slope_along_deg'], '.1f')} deg  "]
        for key, (_, text) in q["rasters"].items():
            if key == self.dtm_name:
                continue
            lines.append(f"**{html.escape(key)}** {html.escape(text)}  ")
        if "slip_mean_pct" in q:
            lines.append(f"**predicted slip** {q['slip_mean_pct']:.1f} +/- {q['slip_std_pct']:.1f} %  ")
            lines.append(f"**P(slip > {self.slip_limit_pct:g} %)** {q['p_exceed']:.2f}  ")
            lines.append("**gate probabilities** " + ", ".join(f"expert {k}: {g:.2f}" for k, g in enumerate(q["gates"]))
                         + "  ")
        elif "model_error" in q:
            lines.append(f"no prediction: {html.escape(q['model_error'])}  ")
        else:
            lines.append("no slip model loaded  ")
        for t in q["times"][:4]:
            lines.append(f"**{html.escape(t['layer'])} {html.escape(_short(t['id']))}** sol {t['sol']:.0f}, "
                         f"Ls {t['ls_deg']:.1f} deg  ")
        for name, rows in q["features"].items():
            for row in rows[:3]:
                shown = ", ".join(f"{k} {_short(v)}" for k, v in list(row.items())[:8])
                lines.append(f"**{html.escape(name)}** {html.escape(shown)}  ")
        return "\n".join(lines)

    def _footprint_plot(self, q: dict[str, Any]) -> None:
        """Show the TI fit plot of a clicked polygon feature that has a series in a table layer."""
        for name, rows in q["features"].items():
            layer = self.vectors[name]
            idc = layer.id_column
            if not idc or not rows or idc not in rows[0]:
                continue
            types = set(layer.data.geometry.geom_type.dropna().unique())
            if not types & {"Polygon", "MultiPolygon"}:
                continue
            for tname, table in self.tables.items():
                if idc not in table.data.columns:
                    continue
                fid = rows[0][idc]
                series = table.data[table.data[idc] == fid]
                if len(series) == 0:
                    continue
                from gisslip.viewer.plots import footprint_fit_image

                self.gui.plot.visible = True
                img, kind = footprint_fit_image(rows[0], series, lat_deg=q["lat"], elevation_m=q["elevation_m"])
                self.gui.plot.image = img
                self.gui.plot.label = f"{name} {fid}: TI fit ({kind})"
                q["plot"] = {"layer": name, "id": fid, "table": tname, "kind": kind, "shape": img.shape}
                return
        self.gui.plot.visible = False

    # ------------------------------------------------------------------ path and route risk
    def add_waypoint(self, x: float, y: float) -> None:
        self.waypoints.append((float(x), float(y)))
        self._draw_path()
        self.gui.route.content = f"{len(self.waypoints)} waypoint(s); press *Route risk of the path*."

    def clear_path(self) -> None:
        self.waypoints.clear()
        self.last_route = None
        self.last_segments = None
        self._draw_path()
        self.gui.route.content = "Path cleared."

    def _draw_path(self) -> None:
        for key in ("path:line", "path:points"):
            old = self.nodes.pop(key, None)
            if old is not None:
                old.remove()
        if not self.waypoints:
            return
        xy = np.array(self.waypoints)
        lx, ly = self.grid.to_local(xy[:, 0], xy[:, 1])
        z = self.surface.drape_z(xy[:, 0], xy[:, 1], 0.6)
        pts = np.column_stack([lx, ly, z]).astype(np.float32)
        e = (1.0, 1.0, self.exaggeration)
        self.nodes["path:points"] = self._scene_api.add_point_cloud(
            "/path/points", pts, np.array([255, 255, 0], np.uint8), point_size=max(1.0, 2 * min(self.grid.cell)),
            point_shape="circle", precision="float32", scale=e)
        if len(xy) >= 2:
            line = shapely.segmentize(shapely.LineString(xy), min(self.surface.cell))
            c = shapely.get_coordinates(line)
            clx, cly = self.grid.to_local(c[:, 0], c[:, 1])
            cz = self.surface.drape_z(c[:, 0], c[:, 1], 0.5)
            p = np.column_stack([clx, cly, cz]).astype(np.float32)
            seg = np.stack([p[:-1], p[1:]], axis=1)
            self.nodes["path:line"] = self._scene_api.add_line_segments(
                "/path/line", seg, np.array([255, 255, 0], np.uint8), thickness=3.0, thickness_units="screen", scale=e)

    def route_summary(self) -> dict[str, Any] | None:
        """Route risk of the drawn path, from the risk-map kernel (:meth:`gisslip.Scene.route_risk`);
        without a model (or on an error) the panel says why, with the path's length."""
        if len(self.waypoints) < 2:
            self.gui.route.content = "Draw at least two waypoints first."
            return None
        line = shapely.LineString(self.waypoints)
        result: dict[str, Any]
        try:
            result = self._route_risk_api(line)
        except Exception as exc:  # shown to the user, not raised into the GUI thread
            result = {"length_m": float(line.length), "source": f"no route risk: {type(exc).__name__}: {exc}"}
        self.last_route = result
        self.gui.route.content = _route_markdown(result)
        return result

    def _route_risk_api(self, line: Any) -> dict[str, Any]:
        """The risk-map kernel along the path (:meth:`gisslip.Scene.route_risk`)."""
        if self.model is None:
            raise RuntimeError("no slip model loaded")
        from gisslip.route import route_risk

        ti = self.rasters[self.ti_name] if self.ti_name else None
        segments, summary = route_risk(self.model, self.dtm, ti, line, classes=self._classes_layer(),
                                       limit_pct=self.slip_limit_pct)
        self.last_segments = segments
        summary = _as_summary(summary)
        summary["source"] = "gisslip.route.route_risk"
        return summary


for _name in PER_SESSION:  # these attributes live in the current session (gisslip.viewer.session)
    setattr(Viewer, _name, PerSession(_name))


def _with_panel(page: str, panel: str) -> str:
    """``page`` with ``panel`` inserted at the end of its body (or appended)."""
    at = page.lower().rfind("</body>")
    return page[:at] + panel + page[at:] if at >= 0 else page + panel


def _short(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    s = str(v)
    return s if len(s) <= 24 else s[:21] + "..."


def _as_summary(out: Any) -> dict[str, Any]:
    """A flat dict from whatever route_risk returns (dict, dataclass, named tuple, Series)."""
    import dataclasses

    if isinstance(out, dict):
        d = dict(out)
    elif dataclasses.is_dataclass(out):
        d = {f.name: getattr(out, f.name) for f in dataclasses.fields(out)}
    elif hasattr(out, "_asdict"):
        d = dict(out._asdict())
    elif hasattr(out, "to_dict"):
        d = dict(out.to_dict())
    else:
        d = {"result": out}
    return {k: v for k, v in d.items() if np.isscalar(v) or isinstance(v, (str, type(None)))}


def _route_markdown(r: dict[str, Any]) -> str:
    lines = ["**Route risk**  "]
    for k, v in r.items():
        if k == "source":
            continue
        lines.append(f"{html.escape(k.replace('_', ' '))}: {_short(v)}  ")
    lines.append(f"*{html.escape(str(r.get('source', '')))}*")
    return "\n".join(lines)
