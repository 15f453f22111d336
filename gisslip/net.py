"""Network addresses gisslip listens on: loopback by default, ports and hosts checked first.

Every server gisslip starts (the viewer, a local dask cluster and its dashboards) binds
:data:`LOOPBACK` unless the user names another address, so nothing is reachable from other
hosts by accident.
"""

from __future__ import annotations

import ipaddress
import socket

from gisslip.errors import InputError

__all__ = ["LOOPBACK", "is_loopback", "parse_port", "resolve_host", "loopback_names"]

#: The address servers bind unless told otherwise.
LOOPBACK = "127.0.0.1"


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback addresses (the only hosts served without a warning).

    >>> is_loopback("127.0.0.1"), is_loopback("::1"), is_loopback("0.0.0.0")
    (True, True, False)
    """
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def loopback_names() -> tuple[str, ...]:
    """Host names a browser on this machine may use for a loopback server."""
    return ("127.0.0.1", "localhost", "[::1]")


def parse_port(text: str | int, *, source: str = "--port") -> int:
    """A TCP port from 0 to 65535 (0: the system picks a free one).

    >>> parse_port("8080")
    8080
    >>> parse_port("99999")
    Traceback (most recent call last):
    ...
    gisslip.errors.InputError: --port: expected a TCP port from 0 to 65535 (0 picks a free one), found '99999'
    """
    try:
        port = int(str(text).strip())
    except ValueError:
        port = -1
    if not 0 <= port <= 65535:
        raise InputError(f"expected a TCP port from 0 to 65535 (0 picks a free one), found {str(text)!r}",
                         source=source)
    return port


def resolve_host(host: str, *, source: str = "--host") -> str:
    """Check that ``host`` names an address of this machine's resolver; return it unchanged.

    A name that does not resolve is an :class:`~gisslip.errors.InputError` at once, instead
    of a server that retries binding it.
    """
    try:
        socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as exc:
        raise InputError(f"expected a host name or address that resolves, found {host!r} ({exc})",
                         source=source) from None
    return host
