"""The viser server behind the viewer, with what viser 1.1 leaves to its host application:
an Origin check on every websocket handshake, a token off loopback (``access``), and memory
handed back when a client leaves.

Why the handshake needs a check: a browser lets any web page open a websocket to
``127.0.0.1``, and sends the page's own origin in the ``Origin`` header. Without a check, a
page the user visits while the viewer runs could connect, read the scene and press its
buttons (cross-site websocket hijacking). The viewer accepts a handshake whose ``Origin`` is
the address the browser used to load the viewer itself (``Origin == "http://" + Host``),
and only for host names that are this server's (loopback names, the ``--host`` given, an IP
literal), which also refuses DNS-rebinding names. A handshake without ``Origin`` comes from
a program, not a page (browsers always send it), and is accepted.

The same hook refuses, when the viewer has a token (off loopback), every HTTP request and
websocket handshake that does not carry it (see :mod:`gisslip.viewer.access`).

viser offers no hook into its websocket handshake (viser 1.1; websockets has one,
``process_request``, which viser passes its own HTTP handler through), so a
:class:`HandshakeCheck` wraps ``websockets.asyncio.server.serve`` for the moment viser's
server thread calls it (viser waits until its socket is bound before returning, so the wrap is
undone before any other code could use it); a lock keeps two viewers of one process from
starting at once. The check **fails closed**: should a viser release start its server another
way, the wrap is never called, and :func:`start_server` stops the server it got and raises
:class:`HandshakeCheckMissing` (one line) instead of serving every web page.
``pyproject.toml`` pins viser and websockets to the releases the tests ran on.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import functools
import gc
import http
import io
import ipaddress
import os
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any
from urllib.parse import urlsplit

from gisslip.errors import GisslipError
from gisslip.net import loopback_names, parse_port, resolve_host

from .access import TokenGate
from .client_page import ClientPage

__all__ = ["start_server", "HandshakeCheck", "HandshakeCheckMissing", "origin_allowed", "release_freed_memory",
           "check_listening_port", "MemoryJanitor", "resident_bytes"]

_START_LOCK = threading.Lock()  # one viser start at a time (see the module doc)
_M_MMAP_THRESHOLD = -3  # glibc's mallopt parameter number
_PAGE_BYTES = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


def _hostname(netloc: str) -> str:
    return (urlsplit(f"//{netloc}").hostname or "").lower()


def origin_allowed(origin: str | None, host_header: str | None, server_host: str) -> bool:
    """May a websocket handshake with these ``Origin`` and ``Host`` headers reach the viewer?

    >>> origin_allowed("http://127.0.0.1:8080", "127.0.0.1:8080", "127.0.0.1")
    True
    >>> origin_allowed("http://evil.example", "127.0.0.1:8080", "127.0.0.1")
    False
    >>> origin_allowed("http://evil.example:8080", "evil.example:8080", "127.0.0.1")  # DNS rebinding
    False
    >>> origin_allowed(None, "127.0.0.1:8080", "127.0.0.1")  # a program, not a web page
    True
    """
    if origin is None:
        return True
    if not host_header or origin.rstrip("/").lower() != f"http://{host_header}".lower():
        return False
    name = _hostname(host_header)
    allowed = {_hostname(n) for n in loopback_names()} | {server_host.lower().strip("[]")}
    if name in allowed:
        return True
    with contextlib.suppress(ValueError):
        ipaddress.ip_address(name)
        return True  # an address literal cannot be rebound to another site's name
    return False


class HandshakeCheckMissing(GisslipError, RuntimeError):
    """viser started its websocket server without the viewer's handshake check (the Origin
    check and the token): the viewer refuses to serve rather than serve every web page."""


class HandshakeCheck:
    """The viewer's check of every HTTP request and websocket handshake (Origin, token, the
    cacheable client), and its installation into the websockets server viser starts.

    :attr:`installed` is True once viser's call of ``websockets.asyncio.server.serve`` went
    through :meth:`installed_around` with this check as its ``process_request``.
    """

    def __init__(self, server_host: str, token: TokenGate | None = None, page: ClientPage | None = None) -> None:
        self.server_host, self.token, self.page = server_host, token, page
        self.installed = False

    def process_request(self, inner: Callable[..., Any] | None) -> Callable[..., Any]:
        """websockets' ``process_request`` hook: this check, then ``inner`` (viser's own)."""
        server_host, token, page = self.server_host, self.token, self.page

        def process_request(connection: Any, request: Any) -> Any:
            websocket = request.headers.get("Upgrade", "").lower() == "websocket"
            if websocket and not origin_allowed(request.headers.get("Origin"), request.headers.get("Host"),
                                                server_host):
                return connection.respond(http.HTTPStatus.FORBIDDEN, "gisslip viewer: websocket Origin not allowed\n")
            port = connection.local_address[1]
            where = token.presented(request.path, request.headers, port) if token is not None else None
            if token is not None and where is None:
                return token.refusal(connection, websocket)
            response = page.respond(request) if page is not None and not websocket else None
            if response is None and inner is not None:
                response = inner(connection, request)
            if token is not None and where == "query" and response is not None:
                response.headers["Set-Cookie"] = token.set_cookie(port)  # the page's own requests carry it
            return response
        return process_request

    @contextlib.contextmanager
    def installed_around(self) -> Iterator[None]:
        """While inside: ``websockets.asyncio.server.serve`` passes this check as its
        ``process_request`` (around the caller's), and marks it :attr:`installed`."""
        import websockets.asyncio.server as ws_server

        original = ws_server.serve

        def serve(handler: Any, *args: Any, process_request: Any = None, **kwargs: Any) -> Any:
            served = original(handler, *args, process_request=self.process_request(process_request), **kwargs)
            self.installed = True
            return served

        ws_server.serve = serve  # type: ignore[misc, assignment]
        try:
            yield
        finally:
            ws_server.serve = original  # type: ignore[misc]


def start_server(host: str, port: int, token: TokenGate | None = None, page: ClientPage | None = None) -> Any:
    """Start a ``viser.ViserServer`` on ``host``/``port`` that refuses foreign websocket origins,
    and with ``token`` every request (HTTP and websocket) that does not carry it
    (:mod:`gisslip.viewer.access`); with ``page``, viser's client is served as cacheable
    files (:mod:`gisslip.viewer.client_page`) once those checks passed.

    ``port`` 0 picks a free port; a busy port makes viser take the next free one (read
    ``get_port()``). Raises :class:`~gisslip.errors.InputError` for a port outside 0-65535
    or a host that does not resolve, before anything starts, and :class:`HandshakeCheckMissing`
    (the server stopped, its port free) when viser started without the check.
    """
    import viser

    port = parse_port(port)
    resolve_host(host)
    check = HandshakeCheck(host, token, page)
    with _START_LOCK, check.installed_around(), contextlib.redirect_stdout(io.StringIO()):
        server = viser.ViserServer(host=host, port=port, verbose=False)  # viser prints a banner otherwise
    if not check.installed:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()
        raise HandshakeCheckMissing(
            f"gisslip viewer: viser {getattr(viser, '__version__', '?')} started its websocket server without "
            f"the viewer's Origin check, so the viewer does not serve (install the viser pyproject.toml names)")
    _large_buffers_from_mmap()
    return server


@functools.cache
def _libc() -> Any:
    name = ctypes.util.find_library("c")  # runs ldconfig: once per process
    return ctypes.CDLL(name) if name else None


def _large_buffers_from_mmap(threshold: int = 1 << 17) -> None:
    """Serve allocations of ``threshold`` bytes and more from their own memory maps (glibc).

    Every client is sent the whole scene in buffers of megabytes, and with the level of detail
    tiles' GLBs and messages of 0.1-0.5 MB each. glibc's default threshold (128 KiB) grows after
    the first large free, so later buffers come from the heap, and the heap keeps what they
    occupied: about 10 MB more per client that came and went, never given back. Mapped buffers
    go back to the system as soon as they are freed (fixed at 128 KiB, twenty program clients
    of the 10^8-cell scene peaked at 764 MiB against 817 MiB at 1 MiB). A no-op off glibc.
    """
    libc = _libc()
    with contextlib.suppress(OSError, AttributeError):
        if libc is not None:
            libc.mallopt(_M_MMAP_THRESHOLD, threshold)


class MemoryJanitor:
    """Frees, every ``interval_s``, what closed connections left behind (a daemon thread).

    A connection that ends mid-send leaves its last buffer (megabytes) referenced from the
    exception's traceback, a reference cycle that Python's collector reaches only rarely;
    and program clients that never send a camera message do not fire viser's disconnect
    callbacks. A full collection of the viewer's heap costs 0.1-0.6 s of CPU (and holds the
    interpreter meanwhile), so the janitor collects only when the process has grown by
    ``grow_mib`` since its last collection (a reading of ``/proc/self/statm`` when idle), and
    once after clients left, when none has left for ``quiet_s`` (:meth:`client_left`); and
    only once the viewer's work has been idle for ``quiet_s`` (``idle_s``, seconds since its
    last job ended): a collection in the middle of a recolour held it up by its length.
    """

    def __init__(self, interval_s: float = 0.5, grow_mib: float = 24.0, quiet_s: float = 1.0,
                 idle_s: Callable[[], float] | None = None) -> None:
        self.interval_s, self.quiet_s = interval_s, quiet_s
        self._idle_s = idle_s or (lambda: float("inf"))
        self.grow_bytes = int(grow_mib * 2**20)
        self.collections = 0
        self._stop = threading.Event()
        self._left = threading.Event()
        self._left_at = 0.0
        self._thread = threading.Thread(target=self._run, name="gisslip-viewer-janitor", daemon=True)

    def _run(self) -> None:
        floor = resident_bytes()
        while not self._stop.wait(self.interval_s):
            quiet = self._left.is_set() and time.monotonic() - self._left_at >= self.quiet_s
            if self._idle_s() < self.quiet_s:
                continue  # the viewer is working: collect between its jobs, not during them
            if quiet or resident_bytes() - floor > self.grow_bytes:
                self._left.clear()
                release_freed_memory()
                self.collections += 1
                floor = resident_bytes()

    def client_left(self) -> None:
        """A client left: collect and trim once no other has left for ``quiet_s`` (clients
        leaving together or churning, once). Without it nothing is given back once they left,
        since the process no longer grows."""
        self._left_at = time.monotonic()
        self._left.set()

    def start(self) -> MemoryJanitor:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()


def resident_bytes() -> int:
    """This process's resident memory, bytes (0 where ``/proc`` is missing)."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * _PAGE_BYTES
    except (OSError, ValueError, IndexError):
        return 0


def release_freed_memory() -> None:
    """Collect garbage, then give the C heap's free pages back to the system (glibc ``malloc_trim``).

    Each client is sent the whole scene (about 6 MB for the sample) in large buffers; glibc
    keeps what they occupied once freed, so without this the server grows by about 10 MB per
    connection that has come and gone. A no-op where the C library is not glibc.
    """
    gc.collect()  # a closed connection's buffers can sit in reference cycles (its exception's traceback)
    libc = _libc()
    with contextlib.suppress(OSError, AttributeError):
        if libc is not None:
            libc.malloc_trim(0)


def check_listening_port(requested: int, bound: int) -> str | None:
    """A note when the server listens on another port than the one asked for (None if the same)."""
    if requested in (0, bound):
        return None
    return f"port {requested} was not free; listening on {bound} instead"
