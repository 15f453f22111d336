"""The viewer follows its run (a part of :class:`gisslip.viewer.Viewer`): when the run folder's
``run.json`` reaches a new ``generation`` (a completed update, written last and atomically
after every output of the update is in place), every connected browser is sent the new
drapes, footprints, drives and paths in place, keeping its camera, panel and drawn paths.

Three pieces, each one concern:

- :class:`RunPoller`, a daemon thread that looks at ``run.json`` about once a second (a
  ``stat``; the file is parsed only when it changed) and calls back on a new generation;
- :func:`load_run_state`, which reads the new generation whole, off every lock: the run's
  layers (a layer whose file did not change is kept, with its drape values), its models, the
  drapes of changed rasters with their values at the terrain vertices, the change of the
  expected slip since earlier updates (:mod:`~gisslip.viewer.slip_change`) and the notice;
- :class:`FollowRun`, the viewer part that swaps that state in and refreshes each session.

If the new generation cannot be read, the viewer keeps serving the old one and says so in one
log line (logger ``gisslip.viewer``) and in the panel's run notice.
"""

from __future__ import annotations

import dataclasses
import datetime
import logging
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from gisslip.errors import GisslipError
from gisslip.layer import LayerKind
from gisslip.layer_raster import RasterLayer
from gisslip.layer_vector import VectorLayer

from .drape import GREY_BASE, NONE_DRAPE, TI_UNITS, Drape, raster_drapes
from .slip_change import slip_change_drapes
from .timeline import TIME_COLUMN, sol_range

if TYPE_CHECKING:
    from .layers_view import LayersView
    from .legends import Legends
    from .model_view import ModelView
    from .planner import PlannerTools
    from .session import Gui, Latest, Session, SessionBinding
    from .terrain import TerrainGrid
    from .terrain_view import TerrainView
    from .tile_cache import TileCache

__all__ = ["FollowRun", "RunPoller", "RunState", "load_run_state", "latest_summary", "read_generation",
           "POLL_S", "LOGGER"]

#: How often the poller looks at ``run.json``, seconds.
POLL_S = 1.0
#: The logger of the viewer's run updates (one line per update, one per failure).
LOGGER = "gisslip.viewer"

Signature = tuple[Any, ...]


def _file_signature(path: Path) -> Signature | None:
    """What tells a replaced file from the one before: inode, size and modification time."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_ino, st.st_size, st.st_mtime_ns)


def layer_signature(layer: Any) -> Signature | None:
    """(plugin, path, file signature) of a layer read from a file (None without one)."""
    path = getattr(layer, "path", None)
    if path is None:
        return None
    return (layer.plugin, str(path), _file_signature(Path(path)))


def read_generation(index: dict[str, Any]) -> int:
    """The run index's ``generation`` (0 for a run written before generations existed).

    >>> read_generation({"generation": 3}), read_generation({})
    (3, 0)
    """
    gen = index.get("generation", 0)
    return gen if isinstance(gen, int) and not isinstance(gen, bool) else 0


def latest_summary(run_dir: Path, index: dict[str, Any]) -> str:
    """The one-line summary of the run's latest update ('' when the run keeps no history).

    The last entry of the index's ``history`` list, read as :func:`gisslip.history.load_history`
    reads each (from the index already read, so the summary is that generation's).

    >>> latest_summary(Path("run"), {"history": [{"update": 1, "time": "2026-12-22T02:10:00Z",
    ...                                           "summary": "sol 1012 added: 3 footprints"}]})
    'sol 1012 added: 3 footprints'
    >>> latest_summary(Path("run"), {})
    ''
    """
    from gisslip.history import UpdateRecord, summary_line

    history = index.get("history")
    if not isinstance(history, list) or not history:
        return ""
    try:
        entry = UpdateRecord.from_json_dict(history[-1], source=run_dir / "run.json",
                                            where=f"history[{len(history) - 1}]")
    except GisslipError as exc:
        return f"(the latest history entry is unreadable: {exc})"
    return entry.summary or summary_line(entry)


class RunPoller:
    """Calls ``on_generation(generation, index)`` from a daemon thread each time ``run.json``
    of ``run_dir`` holds a generation other than the last one seen.

    Looks every ``interval_s`` seconds; ``run.json`` is read only when its inode, size or
    modification time changed (it is replaced atomically, so it is never half written). An
    unreadable index is reported once (``on_error``) and tried again when the file changes.
    """

    def __init__(self, run_dir: str | os.PathLike[str], generation: int,
                 on_generation: Callable[[int, dict[str, Any]], None], *,
                 on_error: Callable[[str], None] | None = None, interval_s: float = POLL_S) -> None:
        self.run_dir = Path(run_dir)
        self.generation = generation
        self.interval_s = float(interval_s)
        self._on_generation, self._on_error = on_generation, on_error
        self._seen = _file_signature(self.run_dir / "run.json")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gisslip-viewer-follow", daemon=True)

    def start(self) -> RunPoller:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()

    def poll(self) -> int | None:
        """Look once: the new generation handed on (None when nothing changed)."""
        from gisslip.run import read_index

        sig = _file_signature(self.run_dir / "run.json")
        if sig is None or sig == self._seen:
            return None
        self._seen = sig
        try:
            index = read_index(self.run_dir)
        except GisslipError as exc:
            if self._on_error is not None:
                self._on_error(f"run index not read: {exc}")
            return None
        gen = read_generation(index)
        if gen == self.generation:
            return None
        self.generation = gen
        self._on_generation(gen, index)
        return gen

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            try:
                self.poll()
            except Exception as exc:  # noqa: BLE001 - the thread must outlive any one bad update
                if self._on_error is not None:
                    self._on_error(f"{type(exc).__name__}: {exc}")


@dataclasses.dataclass
class RunState:
    """One generation of the run, read whole and ready to be shown."""

    generation: int
    run: Any
    scene: Any
    rasters: dict[str, RasterLayer]
    vectors: dict[str, VectorLayer]
    tables: dict[str, Any]
    #: Raster drapes (values computed), then the change-of-slip drapes.
    drapes: dict[str, Drape]
    models: dict[str, Any]
    summary: str
    #: Names of layers and models that are new, replaced or gone since the state before.
    changed: set[str]
    #: File signatures of the layers and models (to tell at the next update what changed).
    signatures: dict[str, Signature | None]
    model_signatures: dict[str, Signature | None]
    #: The kept expected-slip bands at the vertices, by update (:mod:`~gisslip.viewer.slip_change`).
    kept_slip: dict[int, np.ndarray] = dataclasses.field(default_factory=dict)
    seconds: float = 0.0


@dataclasses.dataclass
class ShownRun:
    """What the viewer shows of its run now: the generation and what each piece came from."""

    run_dir: Path
    scene_root: Path | None
    #: Names of the layers that come from the scene (not the run) and the scene's CRS and name.
    scene_layers: tuple[str, ...]
    crs: Any
    name: str
    generation: int = 0
    #: The generation every session has been refreshed to (set last; :attr:`FollowRun.run_generation`).
    complete: int = 0
    summary: str = ""
    time: str = ""
    error: str = ""
    #: File signatures of the layers and models shown, taken when they were opened.
    signatures: dict[str, Signature | None] = dataclasses.field(default_factory=dict)
    model_signatures: dict[str, Signature | None] = dataclasses.field(default_factory=dict)
    kept_slip: dict[int, np.ndarray] = dataclasses.field(default_factory=dict)


def _keep_or_open(name: str, entry: dict[str, Any], shown: ShownRun, old: Any) -> tuple[Any, Signature]:
    """The run layer ``name`` of a run index entry and its file's signature: ``old`` when its
    file is the one ``old`` was opened from."""
    from gisslip.scene import check_layer_entry, plugin_for

    source = shown.run_dir / "run.json"
    check_layer_entry(entry, source, f"layers.{name}")
    path = shown.run_dir / entry["path"]
    sig = (entry["plugin"], str(path), _file_signature(path))
    if old is not None and shown.signatures.get(name) == sig:
        return old, sig
    options = {k: v for k, v in entry.items() if k not in ("plugin", "path")}
    return plugin_for(entry, source, f"layers.{name}").open(path, name=name, **options), sig


def _scene_layers(shown: ShownRun, old: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Signature | None]]:
    """The scene's own layers and their signatures: the old objects, or the scene opened again
    when one of its files changed (layers whose file did not change are still kept)."""
    from gisslip.scene import Scene

    mine = {n: old[n] for n in shown.scene_layers if n in old}
    now = {n: layer_signature(lyr) for n, lyr in mine.items()}
    if shown.scene_root is None or all(now[n] == shown.signatures.get(n) for n in mine):
        return mine, now
    fresh = Scene.open(shown.scene_root).layers
    kept = {n: (mine[n] if n in mine and now[n] == shown.signatures.get(n) else lyr) for n, lyr in fresh.items()}
    return kept, {n: layer_signature(lyr) if lyr is not mine.get(n) else now[n] for n, lyr in kept.items()}


def _models(shown: ShownRun, run: Any, old: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any], set[str]]:
    """(models, their file signatures, names changed): a model whose JSON did not change is kept."""
    models = {n: m for n, m in old.items() if n not in shown.model_signatures}  # e.g. "model (given)"
    sigs, changed = {}, set()
    for name, path in run.models.items():
        sig = _file_signature(path)
        if name in old and sig is not None and shown.model_signatures.get(name) == sig:
            models[name] = old[name]
        else:
            models[name] = run.model(name)
            changed.add(name)
        sigs[name] = sig
    changed |= set(old) - set(models)
    return models, sigs, changed


def load_run_state(shown: ShownRun, generation: int, index: dict[str, Any], *, layers: dict[str, Any],
                   drapes: dict[str, Drape], models: dict[str, Any], xy: np.ndarray, cell: float,
                   dtm_name: str) -> RunState:
    """Read the run's generation ``generation`` (its index ``index``) whole.

    ``layers``, ``drapes`` and ``models`` are what the viewer shows now: a layer or model whose
    file did not change is kept as it is (with its drape values); a changed raster's drapes are
    computed at the terrain vertices ``xy`` (cell ``cell``) here, so that showing the state
    reads nothing. The terrain's DTM ``dtm_name`` is always kept. Raises what reading a file raises.
    """
    from gisslip.run import Run
    from gisslip.scene import Scene

    t0 = time.perf_counter()
    run = Run(root=shown.run_dir, index=index)
    merged, sigs = _scene_layers(shown, layers)
    for name, entry in index.get("layers", {}).items():
        merged[name], sigs[name] = _keep_or_open(name, entry, shown, layers.get(name))
    if dtm_name in layers:
        merged[dtm_name], sigs[dtm_name] = layers[dtm_name], shown.signatures.get(dtm_name)  # a new DTM: restart
    scene = Scene.from_layers(merged, shown.crs, name=shown.name)
    new_layers = dict(scene.layers)
    changed = {n for n in set(layers) | set(new_layers) if layers.get(n) is not new_layers.get(n)}
    rasters = {n: lyr for n, lyr in new_layers.items() if lyr.kind is LayerKind.RASTER and isinstance(lyr, RasterLayer)}
    new_drapes: dict[str, Drape] = {}
    for name, layer in rasters.items():
        if name in changed:
            for d in raster_drapes(name, layer, xy, cell):
                d.values()  # read now, off the lock
                new_drapes[d.key] = d
        else:
            new_drapes.update({k: d for k, d in drapes.items() if d.layer == name})
    changes, kept = slip_change_drapes(shown.run_dir, index, generation, rasters, xy, cell, shown.kept_slip)
    new_drapes.update(changes)
    new_models, model_sigs, models_changed = _models(shown, run, models)
    return RunState(
        generation=generation, run=run, scene=scene, rasters=rasters,
        vectors={n: lyr for n, lyr in new_layers.items()
                 if lyr.kind is LayerKind.VECTOR and isinstance(lyr, VectorLayer)},
        tables={n: lyr for n, lyr in new_layers.items() if lyr.kind is LayerKind.TABLE},
        drapes=new_drapes, models=new_models, summary=latest_summary(shown.run_dir, index),
        changed=changed | {f"model:{n}" for n in models_changed}, signatures=sigs, model_signatures=model_sigs,
        kept_slip=kept, seconds=time.perf_counter() - t0)


class FollowState(Protocol):
    """What the run followed reads of the viewer's state (it sets ``base_key``, ``drape_key``,
    ``drapes``, ``models``, ``rasters``, ``run``, ``scene``, ``sol``, ``sol_from``,
    ``sol_range``, ``tables``, ``ti_names``, ``vectors``)."""

    base_key: str
    binding: SessionBinding
    drape_key: str
    drapes: dict[str, Drape]
    dtm_name: str
    gui: Gui
    last_route: dict[str, Any] | None
    latest: Latest
    lock: threading.RLock
    model_name: str | None
    models: dict[str, Any]
    nodes: dict[str, Any]
    per_browser: bool
    prepared_tiles: TileCache | None
    rasters: dict[str, RasterLayer]
    run: Any
    scene: Any
    server: Any
    sessions: dict[int, Session]
    sol: int | None
    sol_from: int | None
    sol_range: tuple[int, int] | None
    tables: dict[str, Any]
    ti_name: str | None
    ti_names: list[str]
    vectors: dict[str, VectorLayer]
    vertex_xy: np.ndarray
    waypoints: list[tuple[float, float]]

    @property
    def grid(self) -> TerrainGrid: ...

    def remove_node(self, key: str) -> None: ...


class FollowRun:
    """The run followed: polled, loaded off the lock, swapped in, each session refreshed (a part
    of the viewer).

    Given the viewer's state and the parts a new generation refreshes: the terrain (its colours),
    the model part, the layers, the legends and the planner (the drawn path's risk). ``scene_root``
    is the scene's folder, ``run_layer_names`` the layers the run added to it (None: the run,
    if any, is not followed), ``release_memory`` what gives freed memory back after an update.
    """

    def __init__(self, state: FollowState, *, terrain: TerrainView, models: ModelView, layers: LayersView,
                 legends: Legends, planner: PlannerTools, scene_root: Path | None,
                 run_layer_names: set[str] | None, release_memory: Callable[[], None]) -> None:
        self.state, self.terrain, self.models, self.layers = state, terrain, models, layers
        self.legends, self.planner = legends, planner
        #: Gives the memory freed back to the system (the server room's; called after an update shown).
        self.release_memory = release_memory
        #: What the viewer shows of its run (None: it follows none).
        self.shown: ShownRun | None = None
        #: The poller of the run's ``run.json`` (while the viewer serves).
        self.poller: RunPoller | None = None
        if state.run is not None and run_layer_names is not None:
            self.shown = self._shown_at_start(state.run, scene_root, run_layer_names)

    def start(self, interval_s: float = POLL_S) -> None:
        """Start polling the run folder (a viewer with a run; called by ``start``)."""
        if self.shown is None:
            return
        self.poller = RunPoller(self.shown.run_dir, self.shown.generation, self._on_generation,
                                on_error=self._follow_failed, interval_s=interval_s).start()

    def stop(self) -> None:
        """Stop polling (idempotent)."""
        if self.poller is not None:
            self.poller.stop()
            self.poller = None

    def _shown_at_start(self, run: Any, scene_root: Path | None, run_layer_names: set[str]) -> ShownRun:
        """What the viewer shows of its run at start (generation, summary, scene layers)."""
        from gisslip.run import read_index

        scene = self.state.scene
        index = run.index
        try:
            index = read_index(run.root)
        except GisslipError:  # the index read by Run.open stands
            pass
        shown = ShownRun(run_dir=Path(run.root), scene_root=scene_root,
                         scene_layers=tuple(n for n in scene.layers if n not in run_layer_names),
                         crs=scene.crs, name=scene.name, generation=read_generation(index),
                         complete=read_generation(index), summary=latest_summary(Path(run.root), index))
        shown.model_signatures = {n: _file_signature(p) for n, p in run.models.items()}
        run_dir = shown.run_dir
        for name, layer in scene.layers.items():
            entry = index.get("layers", {}).get(name) if name in run_layer_names else None
            shown.signatures[name] = ((entry["plugin"], str(run_dir / entry["path"]),
                                       _file_signature(run_dir / entry["path"]))
                                      if isinstance(entry, dict) and "path" in entry and "plugin" in entry
                                      else layer_signature(layer))
        return shown

    @property
    def run_generation(self) -> int | None:
        """The run generation every session shows (None: the viewer follows no run)."""
        return self.shown.complete if self.shown is not None else None

    def _follow_failed(self, message: str) -> None:
        if self.shown is not None:
            self.shown.error = message
        logging.getLogger(LOGGER).warning("viewer: %s", message)

    def _on_generation(self, generation: int, index: dict[str, Any]) -> None:
        """The poller saw a new generation: load it (off the lock), then show it."""
        self.update_from_run(generation, index)

    def update_from_run(self, generation: int | None = None, index: dict[str, Any] | None = None) -> bool:
        """Load the run's current generation and show it in every session; returns whether it
        was shown. On failure the old generation stays (one log line, and the run notice says so)."""
        from gisslip.run import read_index

        st = self.state
        shown = self.shown
        if shown is None:
            raise GisslipError("the viewer follows no run (it was started without one)")
        try:
            index = index if index is not None else read_index(shown.run_dir)
            generation = generation if generation is not None else read_generation(index)
            new = load_run_state(shown, generation, index, layers=dict(st.scene.layers),
                                         drapes=st.drapes, models=st.models, xy=st.vertex_xy,
                                         cell=min(st.grid.cell), dtm_name=st.dtm_name)
        except Exception as exc:  # noqa: BLE001 - whatever the new generation's fault, the old one stays served
            self._follow_failed(f"run update {generation} not loaded, still showing update {shown.generation}: "
                                f"{type(exc).__name__}: {exc}")
            self._refresh_notices()
            return False
        box: list[bool] = []
        st.latest("run-update", lambda: box.append(self._show_run_state(new)))
        if box:
            self.release_memory()  # the old generation's arrays and GLBs
            logging.getLogger(LOGGER).info("viewer: run update %d shown (%.2f s): %s", new.generation,
                                           new.seconds, new.summary or "no summary")
        return bool(box)

    def _show_run_state(self, new: RunState) -> bool:
        """Swap ``new`` in, then refresh every session (its camera, panel and paths kept)."""
        st = self.state
        shown = self.shown
        assert shown is not None
        with st.lock:
            old_range = st.sol_range
            live = {k: d for k, d in st.drapes.items() if d.live}
            ti_changed = st.ti_name is not None and st.ti_name in new.changed
            st.scene, st.run, st.models = new.scene, new.run, new.models
            st.rasters, st.vectors, st.tables = new.rasters, new.vectors, new.tables
            st.ti_names = [n for n, lyr in st.rasters.items() if lyr.units == TI_UNITS and lyr.count == 1]
            st.drapes = dict(new.drapes)
            if st.prepared_tiles is not None:
                st.prepared_tiles.clear()  # their drapes are the old layers'
            if st.model_name is not None and st.model_name in st.models and not ti_changed \
                    and f"model:{st.model_name}" not in new.changed:
                st.drapes.update(live)
            elif st.models:
                name = st.model_name if st.model_name in st.models else None
                if name is None:
                    name, ti = self.models.pair_model_and_ti()
                else:
                    ti = st.ti_name if st.ti_name in st.ti_names else next(iter(st.ti_names), None)
                self.models.use_model(name, ti)
            st.sol_range = sol_range(st.vectors)
            shown.generation, shown.summary, shown.error = new.generation, new.summary, ""
            shown.time = datetime.datetime.now(datetime.timezone.utc).strftime("%H:%M:%S UTC")
            shown.signatures, shown.model_signatures = new.signatures, new.model_signatures
            shown.kept_slip = new.kept_slip
        # the shared scene first: viser sends its nodes to every browser, so each browser's own
        # nodes of the same names are drawn again after it (and at least those the shared one drew)
        with st.binding.bound(st.binding.shared):
            drawn = self._refresh_session(new, old_range, set())
        for session in list(st.sessions.values()):
            with st.binding.bound(session):
                self._refresh_session(new, old_range, drawn)
        shown.complete = new.generation
        return True

    def _refresh_session(self, new: RunState, old_range: tuple[int, int] | None, also: set[str]) -> set[str]:
        """The current session shows the new state: its drape kept when it still exists, its
        sol range following the newest sol when it showed the newest, the vector layers that
        changed (and ``also``) drawn again, its panel's menus and ranges updated, its path's
        risk recomputed. Returns the names of the layers drawn."""
        st = self.state
        if st.drape_key != NONE_DRAPE and st.drape_key not in st.drapes:
            others = [d.key for d in st.drapes.values() if d.layer not in (None, st.dtm_name)]
            st.drape_key = others[0] if others else st.dtm_name
        if st.base_key != GREY_BASE and st.base_key not in st.drapes:
            st.base_key = GREY_BASE
        sols_moved = self._follow_sol_range(old_range)
        drawn: set[str] = set()
        if st.server is not None:
            drawn = self._redraw_layers(new, sols_moved, also)
            self.terrain.recolour()
        self._refresh_panel()
        if st.last_route is not None and len(st.waypoints) >= 2 and hasattr(st.gui, "route"):
            self.planner.route_summary()  # the drawn path's risk with the new model and maps
        self._notify()
        return drawn

    def _follow_sol_range(self, old_range: tuple[int, int] | None) -> bool:
        """Move the session's sol range with the run's: an end at the old first or last sol
        follows it; returns whether the range shown changed."""
        st = self.state
        new = st.sol_range
        before = (st.sol_from, st.sol)
        if new is None:
            st.sol_from = st.sol = None
        elif old_range is None or st.sol is None or st.sol_from is None:
            st.sol_from, st.sol = new
        else:
            lo = new[0] if st.sol_from == old_range[0] else int(np.clip(st.sol_from, *new))
            hi = new[1] if st.sol == old_range[1] else int(np.clip(st.sol, *new))
            st.sol_from, st.sol = lo, max(lo, hi)
        return (st.sol_from, st.sol) != before

    def _redraw_layers(self, new: RunState, sols_moved: bool, also: set[str]) -> set[str]:
        """Draw the vector layers that changed (or whose shown sols did, or named in ``also``),
        drop those gone; returns the names drawn."""
        st = self.state
        drawn: set[str] = set()
        for key in [k for k in st.nodes if k.startswith("layer:") and k[6:] not in st.vectors]:
            name = key[6:]
            for part in [k for k in st.nodes if k == key or k.startswith(f"{name}:")]:
                st.remove_node(part)
        for name, layer in st.vectors.items():
            first = f"layer:{name}" not in st.nodes
            if first:
                self.layers.add_layer_frame(name, layer)
            if first or name in new.changed or name in also or (sols_moved and TIME_COLUMN in layer.data.columns):
                self.layers.draw_vector(name)
                drawn.add(name)
        return drawn

    def _refresh_panel(self) -> None:
        """The session's panel with the new menus, ranges, legends and notice (values kept)."""
        st = self.state
        g = st.gui
        if not hasattr(g, "drape"):
            return
        _set_options(g.drape, [NONE_DRAPE, *st.drapes], st.drape_key)
        _set_options(g.base, [GREY_BASE, *[k for k, d in st.drapes.items() if not d.live]], st.base_key)
        g.legend.content = self.legends.legend()
        g.layer_legends.content = self.legends.vector_legends()
        if hasattr(g, "model") and st.models:
            _set_options(g.model, list(st.models), st.model_name)
            if hasattr(g, "ti_source") and st.ti_names:
                _set_options(g.ti_source, st.ti_names, st.ti_name)
        if g.sol is not None and st.sol_range is not None:
            lo, hi = st.sol_range
            for slider, value in ((g.sol_from, st.sol_from), (g.sol, st.sol)):
                slider.min, slider.max = lo, max(hi, lo + 1)
                if slider.value != value:
                    slider.value = value
        g.model_info.content = self.legends.model_info()
        self._refresh_notices()

    def _refresh_notices(self) -> None:
        for session in [self.state.binding.shared, *self.state.sessions.values()]:
            gui = getattr(session, "gui", None)
            if gui is not None and hasattr(gui, "run_notice"):
                gui.run_notice.content = self.run_notice()

    def run_notice(self) -> str:
        """The panel's line on the run: the update shown and what it changed (or why not the newest)."""
        shown = self.shown
        if shown is None:
            return ""
        when = f" at {shown.time}" if shown.time else ""
        text = f"**Run update {shown.generation}**{when}: {shown.summary or 'no summary recorded'}"
        if shown.error:
            text += f"\n\n*Not shown:* {shown.error}"
        return text

    def build_run_gui(self, gui: Any) -> None:
        """The run notice at the top of the panel (a viewer with a run)."""
        if self.shown is not None:
            self.state.gui.run_notice = gui.add_markdown(self.run_notice())

    def _notify(self) -> None:
        """A notification in the current session's browser (or every browser of a shared GUI)."""
        st = self.state
        shown = self.shown
        session = st.binding.current()
        if shown is None or st.server is None:
            return
        if session.client is not None:
            clients = [session.client]
        elif not st.per_browser:
            clients = list(st.server.get_clients().values())
        else:
            return
        for client in clients:
            client.add_notification(f"Run update {shown.generation}", shown.summary or "the run changed",
                                    auto_close_seconds=30.0)


def _set_options(handle: Any, options: list[Any], value: Any) -> None:
    """A dropdown's options, keeping ``value`` selected (no update event when nothing changed)."""
    options = list(dict.fromkeys(options))
    if tuple(handle.options) != tuple(options):
        handle.options = options
    if value is not None and value in options and handle.value != value:
        handle.value = value


