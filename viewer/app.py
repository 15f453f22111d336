"""The viser viewer: one server, the scene's layers drawn from the layer plugin interface.

See ``docs/viewer.md`` for what a planner sees and does. By default each browser has its own
session (``gisslip.viewer.session``): its own panel and scene nodes, so its camera, drape,
slip limit, sol range, click mode and drawn path are its own; the shared scene, drawn once
on the server, is what a browser shows until its own is drawn (and what a program reading
the websocket gets). With ``per_browser=False`` one GUI and one scene are shared by every
browser. :class:`Viewer` is the shared state (``core``) joined with the parts, each one concern,
an object given the state and the parts it asks something of (``docs/architecture.md`` draws
them): the terrain, its model and colours (``terrain_view``, ``colouring``), the legends
(``legends``), the vector layers in the sol range (``layers_view``), the camera (``camera``),
clicks and queries (``clicks``), routes and the other planner tools (``planner``), the terrain
by level of detail (``lod``), the run followed (``follow``) and the panel (``panel``).
"""

from __future__ import annotations

import contextlib
import io
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from gisslip.errors import GisslipError
from gisslip.net import is_loopback

from .camera import Camera
from .clicks import ClicksQueries
from .colouring import TerrainColouring
from .core import NOT_STARTED, Gui, ViewerState
from .follow import FollowRun
from .layers_view import LayersView
from .legends import Legends
from .lod import FIRST_VIEW_TILES, LevelOfDetail
from .model_view import ModelView
from .ortho_tiles import TileTexture
from .panel import Panel
from .planner import PlannerTools
from .session import Session, session_attributes
from .terrain import DEFAULT_TRIANGLE_BUDGET
from .terrain_view import ELEVATION_UNITS, LIVE_PEXC, LIVE_SLIP, LIVE_STD, TerrainView
from .tile_cache import TileData, TileKey
from .timeline import sol_range

__all__ = ["Viewer", "is_loopback", "ELEVATION_UNITS", "LIVE_PEXC", "LIVE_SLIP", "LIVE_STD", "HTML_DOWNLOAD_NAME"]

#: File name of the standalone HTML the "Download standalone HTML" button sends to the browser.
HTML_DOWNLOAD_NAME = "gisslip_scene.html"


class Viewer(ViewerState):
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
        Interface to bind; loopback by default.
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
        True (default): each connected browser has its own panel and scene nodes (active
        drape, slip limit, sol range, click mode, drawn path, measure, least-risk plan, layer
        visibility, exaggeration; the camera is always per browser). False: one GUI shared by
        every browser, also driven by this object's methods and :attr:`gui` handles.
    lod : bool, optional
        Terrain by level of detail (tiles of a DTM pyramid, full resolution near the camera);
        None: on for a DTM of more than :data:`~gisslip.viewer.lod.LOD_AUTO_CELLS` cells.
    tile_cache : path, optional
        Folder of the tile pyramid cache; default the run folder's ``viewer_tiles/``, else
        ``~/.cache/gisslip/viewer_tiles``.
    lod_tiles : int
        Most terrain tiles shown at once (128 x 128 cells each; 64 is about a million vertices).
    token : str or bool, optional
        The token every HTTP request and websocket must carry (:mod:`gisslip.viewer.access`;
        :attr:`url` has it). None (default): a random one off loopback, none on loopback; a
        string: that token; True: a random one on any host; False: none (anyone who can reach
        the address is served).
    follow : bool
        With a run: follow it (:mod:`gisslip.viewer.follow`): when its ``run.json`` reaches a new
        ``generation``, every browser gets the new drapes, layers and models in place, keeping
        its camera, panel and paths, with a notice of what changed. Polled every ``follow_s``
        seconds.

    Notes
    -----
    The viewer is its state (:class:`~gisslip.viewer.core.ViewerState`: ``drapes``, ``nodes``,
    ``gui``, ``waypoints``, ...) joined with its parts, each an attribute: ``terrain_view``,
    ``model_view``, ``colouring``, ``legends``, ``levels`` (the level of detail), ``layers_view``,
    ``camera``, ``clicks``, ``planner``, ``follow_run`` and ``panel``. Its public methods (``recolour``,
    ``set_slip_limit``, ``query``, ``add_waypoint``, ...) hand over to a part; ``docs/architecture.md``
    draws what each part may touch.

    Examples
    --------
    Serve a scene until Ctrl-C (``gisslip view SCENE`` does the same)::

        viewer = Viewer(Scene.open("sample_data")).start()
        print(viewer.url)
        viewer.serve_forever()
    """

    def __init__(self, scene: Any, *, run: Any = None, host: str = "127.0.0.1", port: int = 0, model: Any = None,
                 triangle_budget: int = DEFAULT_TRIANGLE_BUDGET, slip_limit_pct: float = 30.0,
                 per_browser: bool = True, lod: bool | None = None,
                 tile_cache: str | os.PathLike[str] | None = None, lod_tiles: int = 64,
                 token: str | bool | None = None, follow: bool = True, follow_s: float = 1.0) -> None:
        from gisslip.scene import Scene

        from .access import check_token, new_token

        if run is not None and not hasattr(run, "run_layers"):
            from gisslip.run import Run

            run = Run.open(run)
        scene_root = getattr(scene, "root", None)
        run_layers: dict[str, Any] = {}
        if run is not None:
            run_layers = run.run_layers()
            scene_root = run.scene_path or scene_root
            scene = Scene.from_layers({**scene.layers, **run_layers}, scene.crs, name=scene.name)
        super().__init__(scene, host=host, port=port, triangle_budget=triangle_budget, slip_limit_pct=slip_limit_pct,
                         per_browser=per_browser, lod=lod, tile_cache=tile_cache, lod_tiles=lod_tiles)
        self.run = run
        self.model = model
        if isinstance(token, str):
            self.token = check_token(token, source="token")
        elif token or (token is None and not is_loopback(host)):
            self.token = new_token()
        if model is not None:
            self.models["model (given)"] = model
        elif run is not None:
            for name in run.models:
                try:
                    self.models[name] = run.model(name)
                except (GisslipError, OSError, ValueError) as exc:  # a run without a usable model shows its layers
                    self.note(f"run model {name!r} not loaded: {exc}")
        self.default_model = (next(iter(self.models), None) if run is None or model is not None
                              else run.index.get("default_model"))
        self._follow_s = float(follow_s) if follow else None
        self._join_parts(scene_root, set(run_layers) if follow else None)

    def _join_parts(self, scene_root: Path | None, run_layer_names: set[str] | None) -> None:
        """The viewer's parts, each given the state (this viewer, as a :class:`ViewerState`) and the
        parts it asks something of; ``run_layer_names`` None: the run is not followed."""
        #: What the panel says about the terrain, the layers and the model.
        self.legends = Legends(self)
        #: The camera's 3D and map views.
        self.camera = Camera(self)
        #: The terrain's vertex colours in the current session's drape.
        self.colouring = TerrainColouring(self)
        #: The terrain by level of detail: the pyramid, the tiles shown, their colours.
        self.levels = LevelOfDetail(self, self.colouring, self.legends)
        #: The layers found, the terrain built, the rasters' drapes, the colours sent.
        self.terrain_view = TerrainView(self, self.levels, self.colouring, self.legends)
        #: The slip model of the live drapes and predictions, its slip limit and heading.
        self.model_view = ModelView(self, self.terrain_view, self.legends)
        #: The vector layers in the sol range, labels, overlay and exaggeration.
        self.layers_view = LayersView(self, self.legends)
        #: Measure, drawn path, route risk and least-risk paths.
        self.planner = PlannerTools(self)
        #: Scene clicks and the query at a point.
        self.clicks = ClicksQueries(self, self.levels, self.layers_view, self.planner.click_actions())
        #: The run followed (its poller runs while the viewer serves).
        self.follow_run = FollowRun(self, terrain=self.terrain_view, models=self.model_view, layers=self.layers_view,
                                    legends=self.legends, planner=self.planner, scene_root=scene_root,
                                    run_layer_names=run_layer_names, release_memory=_release_memory)
        #: The panel's folders, each control wired to the part that acts on it.
        self.panel = Panel(self, camera=self.camera, terrain=self.terrain_view, models=self.model_view,
                           layers=self.layers_view, legends=self.legends, planner=self.planner,
                           follow=self.follow_run, download_html=self._download_html)

    # ------------------------------------------------------------------ what the parts do, for Python
    # (each a one-line hand-over: the part named does it, in the current session)
    def recolour(self) -> float:
        """Recompute the terrain colours and send them; returns the seconds it took."""
        return self.terrain_view.recolour()

    def terrain_colors(self, tile: TileData | None = None) -> np.ndarray:
        """(N, 4) uint16 linear RGBA vertex colours of the terrain (or of ``tile``)."""
        return self.colouring.terrain_colors(tile)

    def set_slip_limit(self, limit_pct: float) -> float:
        """Set the slip limit; recolours when a P(exceed) drape is shown. Returns seconds."""
        return self.model_view.set_slip_limit(limit_pct)

    def set_model(self, name: str | None = None, ti_name: str | None = None) -> None:
        """Switch the slip model and/or the TI raster feeding its gate."""
        self.model_view.set_model(name, ti_name)

    def set_heading(self, heading_deg: float | None) -> None:
        """Heading for the heading-aware slope (degrees clockwise from north; None: worst heading)."""
        self.model_view.set_heading(heading_deg)

    def set_view(self, view: str, client: Any = None) -> None:
        """Point a client's camera (all clients when None) at the 3D view or the map view."""
        self.camera.set_view(view, client)

    def update_lod(self, camera_position: Any, max_tiles: int | None = None) -> dict[str, Any]:
        """Show the tiles for a camera at ``camera_position`` (local frame); returns what changed."""
        return self.levels.update_lod(camera_position, max_tiles)

    def visible_tiles(self) -> list[TileKey]:
        """The tiles the current session shows (level, row, column)."""
        return self.levels.visible_tiles()

    def tile_texture(self, data: TileData) -> TileTexture | None:
        """The texture of the shown drape on tile ``data`` (None: vertex colours)."""
        return self.levels.tile_texture(data)

    def handle_click(self, x: float, y: float) -> dict[str, Any] | None:
        """What a click at scene-CRS (x, y) does in the current click mode."""
        return self.clicks.handle_click(x, y)

    def query(self, x: float, y: float) -> dict[str, Any]:
        """Everything the viewer knows at a scene-CRS point (:meth:`ClicksQueries.query`)."""
        return self.clicks.query(x, y)

    def set_sol(self, sol: int) -> None:
        """Show the features of layers with a ``sol`` column up to ``sol``."""
        self.layers_view.set_sol(sol)

    def set_sol_range(self, lo: int | None, hi: int | None) -> None:
        """Show features of layers with a sol column whose sol is within [lo, hi]."""
        self.layers_view.set_sol_range(lo, hi)

    def set_layer_visible(self, name: str, visible: bool) -> None:
        """Show or hide vector layer ``name`` in the current session."""
        self.layers_view.set_layer_visible(name, visible)

    def set_layer_opacity(self, name: str, opacity: float) -> None:
        """The opacity of vector layer ``name``'s polygons in the current session."""
        self.layers_view.set_layer_opacity(name, opacity)

    def static_panel_html(self) -> str:
        """The legend and the layer list as a fixed HTML panel (the standalone file has no GUI)."""
        return self.layers_view.static_panel_html()

    def add_measure_point(self, x: float, y: float) -> dict[str, Any] | None:
        """Add a measure point; from two points on, the lengths and the profile."""
        return self.planner.add_measure_point(x, y)

    def measure(self) -> dict[str, Any]:
        """Lengths and the profile (elevation, slope, predicted slip) of the measure points."""
        return self.planner.measure()

    def clear_measure(self) -> None:
        """Forget the measure points and their profile."""
        self.planner.clear_measure()

    def add_waypoint(self, x: float, y: float) -> None:
        """Add a waypoint at the end of the drawn path."""
        self.planner.add_waypoint(x, y)

    def move_nearest_waypoint(self, x: float, y: float) -> None:
        """Move the waypoint nearest (x, y) there."""
        self.planner.move_nearest_waypoint(x, y)

    def delete_nearest_waypoint(self, x: float, y: float) -> None:
        """Delete the waypoint nearest (x, y)."""
        self.planner.delete_nearest_waypoint(x, y)

    def clear_path(self) -> None:
        """Forget the drawn path and its route risk."""
        self.planner.clear_path()

    def load_path(self, name: str, content: bytes) -> bool:
        """Make a path file's content the drawn path (any Mars CRS); returns success."""
        return self.planner.load_path(name, content)

    def download_path(self, client: Any, fmt: str = "GeoJSON") -> tuple[str, bytes] | None:
        """Send the drawn path with its per-segment risk to ``client`` as a file download."""
        return self.planner.download_path(client, fmt)

    def route_summary(self) -> dict[str, Any] | None:
        """Route risk of the drawn path (:meth:`gisslip.Scene.route_risk`), shown in the panel."""
        return self.planner.route_summary()

    def pick_end(self, which: str, x: float, y: float) -> None:
        """Set the least-risk path's ``"start"`` or ``"goal"`` at (x, y)."""
        self.planner.pick_end(which, x, y)

    def least_risk(self) -> dict[str, Any] | None:
        """The least-risk path between the picked ends (:func:`~gisslip.route.least_risk_path`)."""
        return self.planner.least_risk()

    def use_least_risk(self) -> None:
        """Make the least-risk path the drawn path."""
        self.planner.use_least_risk()

    @property
    def run_generation(self) -> int | None:
        """The run generation every session shows (None: the viewer follows no run)."""
        return self.follow_run.run_generation

    def update_from_run(self, generation: int | None = None, index: dict[str, Any] | None = None) -> bool:
        """Load the run's current generation and show it in every session; returns whether it was shown."""
        return self.follow_run.update_from_run(generation, index)

    # ------------------------------------------------------------------ server
    @property
    def url(self) -> str:
        if self.server is None:
            raise RuntimeError(NOT_STARTED)
        host = self.server.get_host()
        shown = f"[{host}]" if ":" in host else host
        query = f"?token={self.token}" if self.token else ""
        return f"http://{shown}:{self.server.get_port()}/{query}"

    def start(self) -> Viewer:
        """Prepare the scene, start the server, build the GUI and send every node; returns self."""
        from .access import TokenGate
        from .client_page import ClientPage
        from .server import MemoryJanitor, check_listening_port, start_server

        t0 = time.perf_counter()
        self._prepare()
        gate = TokenGate(self.token) if self.token else None
        if gate is not None:
            gate.install()  # the token out of websockets' log records
        try:
            page = ClientPage.from_viser() if self.cacheable_client else None
            server = start_server(self.host, self._port, gate, page)
        except BaseException:
            if gate is not None:
                gate.uninstall()
            raise
        self._gate = gate
        self.server = server
        self.port_note = check_listening_port(self._port, server.get_port())
        self._janitor = MemoryJanitor(idle_s=self.latest.idle_s).start()
        server.gui.configure_theme(show_share_button=False, control_width="medium",
                                   titlebar_content=None)
        server.scene.set_up_direction("+z")
        try:
            self.camera.setup()
            if self.per_browser:
                self._send_scene(clicks=False)  # what a browser shows until its own scene is drawn
                server.on_client_connect(self._client_connected)
                server.on_client_disconnect(self._client_disconnected)
            else:
                self.panel.build()
                self._send_scene()
                if self.lod:
                    server.on_client_connect(self.levels.watch_camera)
            server.flush()
            if self._follow_s is not None:
                self.follow_run.start(self._follow_s)
        except BaseException:
            self.stop()
            raise
        self.timings["start_s"] = time.perf_counter() - t0
        return self

    def _prepare(self) -> None:
        """Everything the viewer shows, made before it serves: layers, terrain, drapes, model, sols."""
        t0 = time.perf_counter()
        self.terrain_view.find_layers()
        self.terrain_view.build_terrain()
        self.timings["terrain_s"] = time.perf_counter() - t0
        self.terrain_view.add_drapes()
        if self.models:
            self.model_view.use_model(*self.model_view.pair_model_and_ti())
        else:
            self.note("no slip model: open a run (--run) or pass model= for live risk and predictions")
        self.timings["drapes_s"] = time.perf_counter() - t0
        self.sol_range = sol_range(self.vectors)
        self.sol = self.sol_range[1] if self.sol_range else None
        self.sol_from = self.sol_range[0] if self.sol_range else None
        self.timings["prepare_s"] = time.perf_counter() - t0

    def _send_scene(self, *, clicks: bool = True) -> None:
        """Draw the current session's scene: terrain (or its tiles), layers, overlay; and with
        ``clicks``, route its scene clicks to the clicks part."""
        self.server.scene.world_axes.visible = False
        self.terrain_view.recolour()
        if self.lod:  # the shared scene of a panel per browser: a coarse first view (FIRST_VIEW_TILES)
            coarse = self.per_browser and self.binding.current() is self.binding.shared
            self.levels.update_lod(self.camera.view_3d()[0], FIRST_VIEW_TILES if coarse else None)
        self.layers_view.add_layers()
        self.layers_view.draw_overlay()
        if not clicks:
            return
        session = self.binding.current()
        if session.client is not None:
            self.binding.on_scene_click(session, self.clicks.on_scene_click)
        else:
            self.scene_api.on_click()(self.clicks.on_scene_click)

    #: Session attributes a new browser starts from the shared session's values (view state;
    #: GUI handles, nodes and results are its own from the start).
    INHERITED = ("drape_key", "base_key", "drape_opacity", "exaggeration", "shading", "sol", "sol_from",
                 "click_mode", "slip_limit_pct", "layer_opacities", "layer_visibility")

    def _client_connected(self, client: Any) -> None:
        """A new browser (``per_browser``): its own session, panel and scene nodes. Its nodes
        have the shared scene's names, so in that browser they take the shared ones' place."""
        t0 = time.perf_counter()
        session = self.new_session(Session(client.scene, client.gui, client), self.binding.shared, self.INHERITED)
        self.sessions[client.client_id] = session
        with self.binding.bound(session):
            self.panel.build()
            self._send_scene()
            if self.lod:
                self.levels.watch_camera(client)
        self.timings["last_session_s"] = time.perf_counter() - t0

    #: Session attributes that are always a session's own (its panel and what it drew).
    _OWN = ("gui", "nodes", "tile_nodes", "cover_nodes", "vector_meshes", "label_xyz", "last_colours")

    def new_session(self, session: Session, start_from: Session, names: tuple[str, ...]) -> Session:
        """``session`` with ``start_from``'s values of ``names``, the rest fresh (empty or None)."""
        session.copy_state(start_from, names)
        fresh: tuple[tuple[str, Any], ...] = (("gui", Gui()), ("nodes", {}), ("tile_nodes", {}), ("cover_nodes", {}),
                                              ("vector_meshes", {}), ("label_xyz", {}), ("waypoints", []),
                                              ("measure_points", []), ("plan_ends", {}))
        for name, value in fresh:
            if name in self._OWN or name not in names:
                setattr(session, name, value)
        for name in session_attributes(type(self)):
            if not hasattr(session, name):
                setattr(session, name, None)
        return session

    def _client_disconnected(self, client: Any) -> None:
        """A browser left: drop its session (its handles, nodes, results) and its job counters,
        the prepared tiles no session shows beyond the most recent ``lod_tiles``, and have the
        janitor give the memory back."""
        session = self.sessions.pop(client.client_id, None)
        if session is not None:
            self.latest.forget(f"{id(session)}:")
        if self.lod:
            self.levels.trim_tiles()
        if self._janitor is not None:
            self._janitor.client_left()

    def session_of(self, client: Any) -> Session:
        """The session of a connected browser (a viser client or its id), ``per_browser`` only."""
        return self.sessions[getattr(client, "client_id", client)]

    def stop(self) -> None:
        """Stop the server (idempotent); the port is free when this returns."""
        server, self.server = self.server, None
        self._stopped.set()
        self.follow_run.stop()
        if self._janitor is not None:
            self._janitor.stop()
        if server is not None:
            with contextlib.redirect_stdout(io.StringIO()):
                server.stop()
        if self._gate is not None:
            self._gate.uninstall()
            self._gate = None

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

    def _download_html(self, client: Any) -> None:
        content = self.scene_html(client if self.per_browser else None).encode()
        client.send_file_download(HTML_DOWNLOAD_NAME, content, save_immediately=True)
        self.gui.save_info.content = f"Sent `{HTML_DOWNLOAD_NAME}` ({len(content) / 1e6:.1f} MB) to your browser."

    def scene_html(self, client: Any = None) -> str:
        """The current 3D scene as one standalone HTML document (see :meth:`save_html`): the
        shared scene, or with ``client`` (``per_browser``) that browser's own."""
        if self.server is None:
            raise RuntimeError(NOT_STARTED)
        session = self.binding.current()
        if client is not None and self.per_browser:
            session = self.session_of(client)
        with self.lock, self.binding.bound(session):
            page = self._browser_scene_html(session) if session.client is not None else self.server.scene.as_html()
            return _with_panel(page, self.layers_view.static_panel_html())

    def _browser_scene_html(self, source: Session) -> str:
        """One browser's scene as HTML. viser serialises only the shared scene (``as_html`` is
        for ``server.scene`` alone, and a client's own messages are dropped once sent), so the
        browser's scene is drawn again, from its session's state, on a short-lived second
        server (loopback, a free port) whose scene is then serialised; viser's public API only."""
        from .server import start_server

        server = start_server("127.0.0.1", 0)
        try:
            server.scene.set_up_direction("+z")
            server.scene.world_axes.visible = False
            camera = source.client.camera
            start = server.initial_camera
            start.fov, start.near, start.far = camera.fov, camera.near, camera.far
            start.position, start.look_at, start.up = camera.position, camera.look_at, camera.up_direction
            state = tuple(n for n in session_attributes(type(self)) if n not in self._OWN)
            copy = self.new_session(Session(server.scene, None, None), source, state)
            with self.binding.bound(copy):
                self._send_scene(clicks=False)
                if self.lod:
                    self.update_lod(np.asarray(camera.position, float))
                self.planner.draw_nodes()
                if self.last_query is not None:
                    self.clicks.mark(self.last_query["x"], self.last_query["y"])
            return str(server.scene.as_html())
        finally:
            with contextlib.redirect_stdout(io.StringIO()):
                server.stop()


def _release_memory() -> None:
    """Give the memory freed back to the system (the server room's, imported when first needed)."""
    from .server import release_freed_memory

    release_freed_memory()


def _with_panel(page: str, panel: str) -> str:
    """``page`` with ``panel`` inserted at the end of its body (or appended)."""
    at = page.lower().rfind("</body>")
    return page[:at] + panel + page[at:] if at >= 0 else page + panel


