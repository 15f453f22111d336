"""Panel state per browser: a :class:`Session` holds one client's GUI handles, scene nodes and
view state (active drape, sol range, click mode, drawn path, measure, least-risk plan, ...).

The viewer keeps one shared session (the Python API, and every browser when the GUI is
shared) and, with ``per_browser=True``, one session per connected client whose GUI and scene
nodes are that client's own (``client.gui``, ``client.scene``). Viewer attributes declared as
:class:`PerSession` read and write the *current* session: the one bound to the running
thread by :meth:`SessionBinding.bound`, else the shared one. GUI and click callbacks of a
client's session are wrapped so they run bound to it. :class:`Gui` declares a session's panel
handles; :class:`Latest` runs only the newest of a session's queued requests of a kind.
"""

from __future__ import annotations

import contextlib
import functools
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any, Generic, TypeVar, overload

__all__ = ["Session", "SessionBinding", "PerSession", "session_attributes", "Gui", "Latest"]

T = TypeVar("T")
_CALLBACK_METHODS = ("on_update", "on_click", "on_upload")


class Session:
    """One browser's (or the shared) panel state; ``scene`` and ``gui_api`` are where it draws."""

    def __init__(self, scene: Any = None, gui_api: Any = None, client: Any = None) -> None:
        self.scene, self.gui_api, self.client = scene, gui_api, client

    def copy_state(self, other: Session, names: tuple[str, ...]) -> None:
        """Start from ``other``'s values of ``names`` (lists and dicts copied, not shared)."""
        for name in names:
            if hasattr(other, name):
                v = getattr(other, name)
                setattr(self, name, type(v)(v) if isinstance(v, (list, dict)) else v)


class PerSession(Generic[T]):
    """A viewer attribute stored in the current session (see the module doc); the owner
    class has a ``binding`` (:class:`SessionBinding`)."""

    def __init__(self) -> None:
        self.name = ""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    @overload
    def __get__(self, obj: None, owner: Any = None) -> PerSession[T]: ...
    @overload
    def __get__(self, obj: object, owner: Any = None) -> T: ...

    def __get__(self, obj: Any, owner: Any = None) -> Any:
        if obj is None:
            return self
        try:
            return getattr(obj.binding.current(), self.name)
        except AttributeError:
            raise AttributeError(self.name) from None

    def __set__(self, obj: Any, value: Any) -> None:  # Any: mypy narrows a generic descriptor's T oddly
        setattr(obj.binding.current(), self.name, value)


def session_attributes(cls: type) -> tuple[str, ...]:
    """Names of the :class:`PerSession` attributes of ``cls`` and its bases."""
    names: dict[str, None] = {}
    for klass in reversed(cls.__mro__):
        names.update((n, None) for n, v in vars(klass).items() if isinstance(v, PerSession))
    return tuple(names)


class SessionBinding:
    """Which session the running thread works for."""

    def __init__(self, shared: Session) -> None:
        self.shared = shared
        self._local = threading.local()

    def current(self) -> Session:
        return getattr(self._local, "session", None) or self.shared

    @contextlib.contextmanager
    def bound(self, session: Session) -> Iterator[Session]:
        previous = getattr(self._local, "session", None)
        self._local.session = session
        try:
            yield session
        finally:
            self._local.session = previous

    def wrap(self, session: Session, func: Callable[..., Any]) -> Callable[..., Any]:
        """``func`` run bound to ``session`` (for callbacks viser runs in its thread pool)."""

        @functools.wraps(func)
        def run(*args: Any, **kwargs: Any) -> Any:
            with self.bound(session):
                return func(*args, **kwargs)

        return run

    def gui_api(self, session: Session) -> Any:
        """``session.gui_api`` whose new handles register callbacks bound to ``session``."""
        return _BoundApi(session.gui_api, self, session)

    def on_scene_click(self, session: Session, func: Callable[[Any], None]) -> None:
        session.scene.on_click()(self.wrap(session, func))


class _BoundApi:
    """A viser GUI API proxy: ``add_*`` handles get callback registrars that bind the session."""

    def __init__(self, api: Any, binding: SessionBinding, session: Session) -> None:
        self._api, self._binding, self._session = api, binding, session

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._api, name)
        if not name.startswith("add_") or name == "add_folder":
            return attr

        def add(*args: Any, **kwargs: Any) -> Any:
            handle = attr(*args, **kwargs)
            for method in _CALLBACK_METHODS:
                register = getattr(handle, method, None)
                if register is not None:
                    setattr(handle, method, self._registrar(register))
            return handle

        return add

    def _registrar(self, register: Callable[[Any], Any]) -> Callable[[Any], Any]:
        def reg(func: Callable[..., Any]) -> Any:
            return register(self._binding.wrap(self._session, func))

        return reg


class Latest:
    """Run a job only for the newest request of its kind (slider drags queue many updates)."""

    def __init__(self) -> None:
        self._gen: dict[str, int] = {}
        self._gen_lock = threading.Lock()
        self._work_lock = threading.RLock()
        self._running = 0  # jobs running (nested ones counted), changed under the work lock
        self._last_end = time.monotonic()

    def __call__(self, key: str, job: Callable[[], Any]) -> None:
        with self._gen_lock:
            gen = self._gen[key] = self._gen.get(key, 0) + 1
        with self._work_lock:
            with self._gen_lock:
                if self._gen.get(key) != gen:  # a newer request, or its browser left (forget)
                    return
            self._running += 1
            try:
                job()
            finally:
                self._running -= 1
                self._last_end = time.monotonic()

    def idle_s(self) -> float:
        """Seconds since the last job ended; 0 while one runs."""
        return 0.0 if self._running else time.monotonic() - self._last_end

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
