"""What every part of the viewer shares: its state, set in one place, and the session it works for.

:class:`ViewerCore` is the base of the viewer's parts (``terrain_view``, ``layers_view``,
``clicks``, ``planner``, ``timeline``, ``lod``, ``panel``), which :class:`gisslip.viewer.Viewer`
joins. Its ``__init__`` sets every attribute any part uses; what exists only once the
viewer has started (the DTM, the terrain grid, its mesh) is reached through properties that
say so when it is not there yet. Attributes declared as :class:`~gisslip.viewer.session.PerSession`
live in the current session: the browser a callback runs for, else the shared one.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gisslip.layer_raster import RasterLayer
from gisslip.layer_vector import VectorLayer
from gisslip.net import parse_port

from .colours import TerrainPalette
from .drape import NO_DATA_RGB, Drape
from .glb import ColouredMesh
from .session import PerSession, Session, SessionBinding
from .terrain import TerrainGrid

if TYPE_CHECKING:
    from .risk import LiveRisk
    from .tile_cache import TileCache
    from .tiles import TilePyramid

__all__ = ["ViewerCore", "Gui", "Latest", "NONE_DRAPE", "GREY_BASE", "NOT_STARTED"]

NONE_DRAPE = "none (relief only)"
GREY_BASE = "grey relief"
NOT_STARTED = "the viewer is not started; call start() first"


class Latest:
    """Run a job only for the newest request of its kind (slider drags queue many updates)."""

    def __init__(self) -> None:
        self._gen: dict[str, int] = {}
        self._gen_lock = threading.Lock()
        self._work_lock = threading.RLock()

    def __call__(self, key: str, job: Callable[[], Any]) -> None:
        with self._gen_lock:
            gen = self._gen[key] = self._gen.get(key, 0) + 1
        with self._work_lock:
            with self._gen_lock:
                if self._gen.get(key) != gen:  # a newer request, or its browser left (forget)
                    return
            job()

    def keys(self) -> list[str]:
        """The job kinds seen so far."""
        with self._gen_lock:
            return list(self._gen)

    def forget(self, prefix: str) -> None:
        """Drop the counters of keys starting with ``prefix`` (a browser that left)."""
        with self._gen_lock:
            for key in [k for k in self._gen if k.startswith(prefix)]:
                del self._gen[key]


class Gui:
    """One session's GUI handles (viser handles; set while the panel is built, see ``panel``).

    Declared here so a misspelt handle is a type error; ``hasattr`` tells whether a panel
    (and which of its optional parts) was built.
    """

    view: Any
    exaggeration: Any
    shading: Any
    mesh_info: Any
    drape: Any
    drape_opacity: Any
    base: Any
    legend: Any
    layer_visible: dict[str, Any]
    layer_opacity: dict[str, Any]
    layer_legends: Any
    model: Any
    ti_source: Any
    slip_limit: Any
    worst_heading: Any
    heading: Any
    sol_from: Any
    sol: Any
    model_info: Any
    click_mode: Any
    info: Any
    plot: Any
    measure: Any
    profile: Any
    clear_measure: Any
    upload: Any
    route_button: Any
    clear_path: Any
    path_format: Any
    download_path: Any
    route: Any
    plan_button: Any
    use_plan: Any
    plan: Any
    save: Any
    save_info: Any
    notes: Any
    run_notice: Any


class ViewerCore:
    """The viewer's state (see the module doc); parts add behaviour, never new attributes."""

    # ---- per session (a browser's own; the shared session for the API and a shared GUI)
    if TYPE_CHECKING:  # plain attributes to the type checker; at run time each is a PerSession
        gui: Gui
        nodes: dict[str, Any]
        tile_nodes: dict[tuple[int, int, int], Any]
        cover_nodes: dict[tuple[int, int, int], Any]
        drape_key: str
        base_key: str
        drape_opacity: float
        exaggeration: float
        shading: bool
        sol: int | None
        sol_from: int | None
        click_mode: str
        waypoints: list[tuple[float, float]]
        measure_points: list[tuple[float, float]]
        plan_ends: dict[str, tuple[float, float]]
        last_query: dict[str, Any] | None
        last_route: dict[str, Any] | None
        last_segments: Any
        last_measure: dict[str, Any] | None
        last_plan: dict[str, Any] | None
        path_error: str | None
        slip_limit_pct: float
        layer_opacities: dict[str, float]
        layer_visibility: dict[str, bool]
        _vector_meshes: dict[str, tuple[ColouredMesh, np.ndarray]]
        _label_xyz: dict[str, tuple[float, float, float]]
        _terrain_colors: np.ndarray | None
    else:
        gui = PerSession()
        nodes = PerSession()
        tile_nodes = PerSession()  # terrain tiles shown (level of detail), by tile
        cover_nodes = PerSession()  # the shared scene's tiles hidden in a browser's own, by tile
        drape_key = PerSession()
        base_key = PerSession()
        drape_opacity = PerSession()
        exaggeration = PerSession()
        shading = PerSession()
        sol = PerSession()
        sol_from = PerSession()
        click_mode = PerSession()
        waypoints = PerSession()
        measure_points = PerSession()
        plan_ends = PerSession()
        last_query = PerSession()
        last_route = PerSession()
        last_segments = PerSession()
        last_measure = PerSession()
        last_plan = PerSession()
        path_error = PerSession()
        slip_limit_pct = PerSession()
        layer_opacities = PerSession()
        layer_visibility = PerSession()
        _vector_meshes = PerSession()
        _label_xyz = PerSession()
        _terrain_colors = PerSession()

    def __init__(self, scene: Any, *, host: str, port: int, triangle_budget: int, slip_limit_pct: float,
                 per_browser: bool, lod: bool | None, tile_cache: str | os.PathLike[str] | None,
                 lod_tiles: int) -> None:
        self._binding = SessionBinding(Session())
        self.per_browser = bool(per_browser)
        #: client id -> that browser's :class:`~gisslip.viewer.session.Session` (``per_browser``).
        self.sessions: dict[int, Session] = {}
        self.scene = scene
        self._init_server(host, port)
        self.triangle_budget = int(triangle_budget)
        self.timings: dict[str, float] = {}
        self.notes: list[str] = []
        self.latest = Latest()
        self._lock = threading.RLock()
        self._stopped = threading.Event()
        # the run and the models (set by the viewer from its arguments)
        self.run: Any = None
        self.models: dict[str, Any] = {}
        self.model: Any = None
        self.model_name: str | None = None
        self._default_model: str | None = None
        # the run followed (``follow``): what is shown of it, and the poller of its run.json
        self._follow: Any = None
        self._follower: Any = None
        self.live: LiveRisk | None = None
        self.heading_deg: float | None = None
        # layers (found by the terrain part when the viewer starts)
        self.dtm_name = ""
        self._dtm: RasterLayer | None = None
        self.rasters: dict[str, RasterLayer] = {}
        self.vectors: dict[str, VectorLayer] = {}
        self.tables: dict[str, Any] = {}
        self.ti_name: str | None = None
        self.ti_names: list[str] = []
        self.drapes: dict[str, Drape] = {}
        self.sol_range: tuple[int, int] | None = None
        # terrain (built when the viewer starts)
        self._grid: TerrainGrid | None = None
        self._mesh: ColouredMesh | None = None
        self.vertex_xy = np.zeros((0, 2))
        self._faces = np.zeros((0, 3), np.uint32)
        self._gradient: tuple[np.ndarray, np.ndarray] = (np.zeros(0), np.zeros(0))
        self._shade = np.zeros(0, np.uint32)
        self._palette = TerrainPalette(NO_DATA_RGB)
        self.scale_bar_m = 0.0
        self._overlay_z = 0.0
        # level of detail
        self._lod_asked = lod
        self.lod = False
        self._init_tiles(tile_cache, lod_tiles)
        # the shared session's view state (a browser's session starts from these)
        self.gui = Gui()
        self.nodes = {}
        self.tile_nodes = {}
        self.cover_nodes = {}
        self.slip_limit_pct = float(slip_limit_pct)
        self.exaggeration = 1.0
        self.shading = True
        self.drape_key = NONE_DRAPE
        self.base_key = GREY_BASE
        self.drape_opacity = 1.0
        self.sol = None
        self.sol_from = None
        self.click_mode = "Query"
        self.waypoints = []
        self.measure_points = []
        self.plan_ends = {}
        self.last_query = self.last_route = self.last_measure = self.last_plan = None
        self.last_segments = None
        self.path_error = None
        self.layer_opacities = {}
        self.layer_visibility = {}
        self._vector_meshes = {}
        self._label_xyz = {}  # label node -> its position without exaggeration
        self._terrain_colors = None

    def _init_server(self, host: str, port: int) -> None:
        """The server's state (started by the viewer's ``start``)."""
        self.host = host
        self._port = parse_port(port, source="port")
        #: Set by :meth:`start` when the server listens on another port than the one asked for.
        self.port_note: str | None = None
        self.server: Any = None
        self._janitor: Any = None
        self.token: str | None = None  # what every request must carry (off loopback: ``access``)
        self._gate: Any = None
        #: Serve viser's client as cacheable files (:mod:`~gisslip.viewer.client_page`); False:
        #: as viser serves it (one page, compiled again at every load), set before :meth:`start`.
        self.cacheable_client = True

    def _init_tiles(self, tile_cache: Any, lod_tiles: int) -> None:
        """The level of detail's state: the pyramid's cache folder and the tile budget (the
        pyramid and its :class:`~gisslip.viewer.tile_cache.TileCache` are opened at start)."""
        self.tile_folder = Path(tile_cache) if tile_cache is not None else None
        self.lod_tiles = int(lod_tiles)
        #: The prepared tiles of the pyramid (``lod`` only, once started).
        self.prepared_tiles: TileCache | None = None

    # ------------------------------------------------------------------ started state
    @property
    def dtm(self) -> RasterLayer:
        """The elevation raster the terrain is built from."""
        if self._dtm is None:
            raise RuntimeError(NOT_STARTED)
        return self._dtm

    @property
    def grid(self) -> TerrainGrid:
        """The terrain grid (with level of detail, the overview that serves clicks and drapes)."""
        if self._grid is None:
            raise RuntimeError(NOT_STARTED)
        return self._grid

    @property
    def mesh(self) -> ColouredMesh:
        """The single terrain mesh (with level of detail: the overview's, not drawn)."""
        if self._mesh is None:
            raise RuntimeError(NOT_STARTED)
        return self._mesh

    @property
    def pyramid(self) -> TilePyramid:
        """The DTM's tile pyramid (level of detail only)."""
        if self.prepared_tiles is None:
            raise RuntimeError("no tile pyramid: the level of detail is off" if self.server else NOT_STARTED)
        pyramid: TilePyramid = self.prepared_tiles.pyramid
        return pyramid

    # ------------------------------------------------------------------ sessions
    @property
    def scene_api(self) -> Any:
        """Where the current session draws: its client's scene, or the shared one."""
        session = self._binding.current()
        return session.scene if session.scene is not None else self.server.scene

    @property
    def job_key(self) -> str:
        """Prefix of the current session's latest-only job keys (one browser's slider drags
        never cancel another's)."""
        return f"{id(self._binding.current())}:"

    def set_and_run(self, attr: str, value: Any, then: Callable[[], Any]) -> None:
        """Set ``attr`` (in the current session), then run ``then`` if no newer request of this
        session for ``attr`` came meanwhile (:class:`Latest`)."""
        setattr(self, attr, value)
        self.latest(self.job_key + attr, then)

    def note(self, text: str) -> None:
        """Add a line to :attr:`notes` (what the viewer says about the scene, shown in the panel)."""
        self.notes.append(text)

    def remove_node(self, key: str) -> None:
        """Remove the current session's scene node ``key`` (if drawn)."""
        old = self.nodes.pop(key, None)
        if old is not None:
            old.remove()

    # ------------------------------------------------------------------ what one part asks of another
    if TYPE_CHECKING:
        def recolour(self) -> float: ...
        def terrain_colors(self, tile: Any = None) -> np.ndarray: ...
        def _update_legend(self) -> None: ...
        def _draw_vector(self, name: str) -> None: ...
        def _draw_path(self) -> None: ...
        def _layer_frame(self, name: str) -> Any: ...
        def _classes_layer(self) -> Any: ...
        def route_summary(self) -> dict[str, Any] | None: ...
        def refine_hit(self, origin: Any, direction: Any, hit: np.ndarray) -> np.ndarray: ...
        def update_lod(self, camera_position: Any, max_tiles: int | None = None) -> dict[str, Any]: ...
        def _open_pyramid(self) -> TerrainGrid: ...
        def _recolour_tiles(self) -> float: ...
        def _trim_tiles(self) -> None: ...
        def _watch_camera(self, client: Any) -> None: ...
        def _view_3d(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]: ...
        def set_view(self, view: str, client: Any = None) -> None: ...
        def set_model(self, name: str | None = None, ti_name: str | None = None) -> None: ...
        def set_slip_limit(self, limit_pct: float) -> float: ...
        def set_sol(self, sol: int) -> None: ...
        def set_sol_range(self, lo: int | None, hi: int | None) -> None: ...
        def set_layer_visible(self, name: str, visible: bool) -> None: ...
        def set_layer_opacity(self, name: str, opacity: float) -> None: ...
        def _heading_changed(self) -> None: ...
        def _apply_exaggeration(self) -> None: ...
        def _legend(self) -> str: ...
        def _vector_legends(self) -> str: ...
        def _mesh_info(self) -> str: ...
        def _model_info(self) -> str: ...
        def _download_html(self, client: Any) -> None: ...
        def _build_run_gui(self, gui: Any) -> None: ...
        def _pair_model_and_ti(self) -> tuple[str, str | None]: ...
        def _use_model(self, name: str, ti_name: str | None) -> None: ...
        def _sol_range(self) -> tuple[int, int] | None: ...
        def _on_scene_click(self, event: Any) -> None: ...
        def _on_upload(self, event: Any) -> None: ...
        def clear_measure(self) -> None: ...
        def add_waypoint(self, x: float, y: float) -> None: ...
        def add_measure_point(self, x: float, y: float) -> dict[str, Any] | None: ...
        def move_nearest_waypoint(self, x: float, y: float) -> None: ...
        def delete_nearest_waypoint(self, x: float, y: float) -> None: ...
        def pick_end(self, which: str, x: float, y: float) -> None: ...
        def clear_path(self) -> None: ...
        def download_path(self, client: Any, fmt: str = "GeoJSON") -> tuple[str, bytes] | None: ...
        def least_risk(self) -> dict[str, Any] | None: ...
        def use_least_risk(self) -> None: ...
        @property
        def surface(self) -> Any: ...
