"""What every part of the viewer shares: its state, set in one place, and the session it works for.

:class:`ViewerState` is what each of the viewer's parts (``terrain_view``, ``layers_view``,
``clicks``, ``planner``, ``lod``, ``panel``, ...) is given as its ``state``; it has no part's
methods, so a part asks another part only through the collaborators it was given
(:class:`gisslip.viewer.Viewer` is this state joined with its parts). Its ``__init__`` sets every
attribute any part uses; what exists only once the viewer has started (the DTM, the terrain
grid, its mesh, the tiles) is reached through properties that say so when it is not there yet.
Attributes declared as :class:`~gisslip.viewer.session.PerSession` live in the current session:
the browser a callback runs for, else the shared one.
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
from .drape import GREY_BASE, NO_DATA_RGB, NONE_DRAPE, Drape
from .glb import ColouredMesh
from .session import Gui, Latest, PerSession, Session, SessionBinding
from .surface import DtmSurface
from .terrain import TerrainGrid

if TYPE_CHECKING:
    from .risk import LiveRisk
    from .tile_cache import TileCache
    from .tiles import TilePyramid

__all__ = ["ViewerState", "Gui", "Latest", "NONE_DRAPE", "GREY_BASE", "NOT_STARTED"]

NOT_STARTED = "the viewer is not started; call start() first"


class ViewerState:
    """The viewer's state (see the module doc); the parts act on it, never add attributes to it."""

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
        vector_meshes: dict[str, tuple[ColouredMesh, np.ndarray]]
        label_xyz: dict[str, tuple[float, float, float]]
        last_colours: np.ndarray | None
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
        vector_meshes = PerSession()
        label_xyz = PerSession()
        last_colours = PerSession()

    def __init__(self, scene: Any, *, host: str, port: int, triangle_budget: int, slip_limit_pct: float,
                 per_browser: bool, lod: bool | None, tile_cache: str | os.PathLike[str] | None,
                 lod_tiles: int) -> None:
        #: Which session the running thread works for (:class:`~gisslip.viewer.session.SessionBinding`).
        self.binding = SessionBinding(Session())
        self.per_browser = bool(per_browser)
        #: client id -> that browser's :class:`~gisslip.viewer.session.Session` (``per_browser``).
        self.sessions: dict[int, Session] = {}
        self.scene = scene
        self._init_server(host, port)
        self.triangle_budget = int(triangle_budget)
        self.timings: dict[str, float] = {}
        self.notes: list[str] = []
        self.latest = Latest()
        #: Held while the terrain's colours, the drapes or the layers change (re-entrant).
        self.lock = threading.RLock()
        self._stopped = threading.Event()
        self._init_models()
        self._init_layers()
        self._init_terrain()
        # level of detail
        self.lod_asked = lod
        self.lod = False
        self._init_tiles(tile_cache, lod_tiles)
        self._init_shared_session(slip_limit_pct)

    def _init_models(self) -> None:
        """The run and the models (set by the viewer from its arguments) and the live risk."""
        self.run: Any = None
        self.models: dict[str, Any] = {}
        self.model: Any = None
        self.model_name: str | None = None
        #: The model the run names as its default (it wins ties when a model is paired with a TI raster).
        self.default_model: str | None = None
        self.live: LiveRisk | None = None
        self.heading_deg: float | None = None

    def _init_layers(self) -> None:
        """The layers (found by the terrain part when the viewer starts) and their drapes."""
        self.dtm_name = ""
        self._dtm: RasterLayer | None = None
        self.rasters: dict[str, RasterLayer] = {}
        self.vectors: dict[str, VectorLayer] = {}
        self.tables: dict[str, Any] = {}
        self.ti_name: str | None = None
        self.ti_names: list[str] = []
        self.drapes: dict[str, Drape] = {}
        self.sol_range: tuple[int, int] | None = None

    def _init_terrain(self) -> None:
        """The terrain (built when the viewer starts: :meth:`use_terrain`)."""
        self._grid: TerrainGrid | None = None
        self._mesh: ColouredMesh | None = None
        self.vertex_xy = np.zeros((0, 2))
        #: The single mesh's triangles (vertex indices) and the relief shade and gradient at its vertices.
        self.faces = np.zeros((0, 3), np.uint32)
        self.gradient: tuple[np.ndarray, np.ndarray] = (np.zeros(0), np.zeros(0))
        self.shade = np.zeros(0, np.uint32)
        self.palette = TerrainPalette(NO_DATA_RGB)
        self.scale_bar_m = 0.0
        #: Height of the north arrow and scale bar above the local origin (before exaggeration).
        self.overlay_z = 0.0

    def _init_shared_session(self, slip_limit_pct: float) -> None:
        """The shared session's view state (a browser's session starts from these)."""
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
        self.vector_meshes = {}
        self.label_xyz = {}  # label node -> its position without exaggeration
        self.last_colours = None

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

    def use_layers(self, dtm_name: str, rasters: dict[str, RasterLayer], vectors: dict[str, VectorLayer],
                   tables: dict[str, Any], ti_names: list[str]) -> None:
        """The scene's layers by kind, ``dtm_name`` the raster the terrain is built from."""
        self.dtm_name, self._dtm = dtm_name, rasters[dtm_name]
        self.rasters, self.vectors, self.tables = rasters, vectors, tables
        self.ti_names = ti_names
        self.ti_name = ti_names[0] if ti_names else None

    def use_terrain(self, grid: TerrainGrid, mesh: ColouredMesh, faces: np.ndarray,
                    gradient: tuple[np.ndarray, np.ndarray], shade: np.ndarray) -> None:
        """The terrain built from the DTM: its grid, single mesh, triangles, gradient and relief shade."""
        self._grid, self._mesh = grid, mesh
        self.vertex_xy = grid.vertex_xy()
        self.faces, self.gradient, self.shade = faces, gradient, shade

    @property
    def tiles(self) -> TileCache:
        """The prepared tiles (level of detail only)."""
        if self.prepared_tiles is None:
            raise RuntimeError("no tile pyramid: the level of detail is off" if self.server else NOT_STARTED)
        return self.prepared_tiles

    @property
    def pyramid(self) -> TilePyramid:
        """The DTM's tile pyramid (level of detail only)."""
        pyramid: TilePyramid = self.tiles.pyramid
        return pyramid

    @property
    def surface(self) -> TerrainGrid | DtmSurface:
        """What layers and paths are draped on: the overview grid, or with ``lod`` the
        full-resolution heights (:class:`~gisslip.viewer.surface.DtmSurface`)."""
        return DtmSurface(self.grid, self.dtm) if self.lod else self.grid

    # ------------------------------------------------------------------ sessions
    @property
    def scene_api(self) -> Any:
        """Where the current session draws: its client's scene, or the shared one."""
        session = self.binding.current()
        return session.scene if session.scene is not None else self.server.scene

    @property
    def job_key(self) -> str:
        """Prefix of the current session's latest-only job keys (one browser's slider drags
        never cancel another's)."""
        return f"{id(self.binding.current())}:"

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
