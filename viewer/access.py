"""A token for the viewer off loopback, as Jupyter does: the page, its assets and its websocket
are served only to whoever presents the token.

``gisslip view --host ADDR`` with a non-loopback address makes a random token
(:func:`secrets.token_urlsafe`) and prints the viewer's URL with it
(``http://ADDR:PORT/?token=...``). A request passes the :class:`TokenGate` when it carries
the token

- in the query (``?token=...``, how a browser first opens the URL), or
- in the cookie the gate sets on that first answer (``HttpOnly``, ``SameSite=Strict``), so the
  page's own websocket and asset requests pass without the token in their URLs, or
- in an ``Authorization: token ...`` header (programs).

Anything else is refused: HTTP with 401, a websocket handshake with 403. Tokens are compared
with :func:`hmac.compare_digest` (constant time). The token stays out of the logs: while a
gate is installed, every record of websockets' server logger (its debug lines repeat request
paths and headers) has the token replaced by ``<token>``. The standalone HTML download holds
the scene's nodes only, never a URL, cookie or token.
"""

from __future__ import annotations

import hmac
import http
import logging
import re
import secrets
from typing import Any
from urllib.parse import parse_qsl, urlsplit

from gisslip.errors import InputError

__all__ = ["TokenGate", "new_token", "check_token", "REDACTED"]

#: What the token is replaced with in log records.
REDACTED = "<token>"
_TOKEN_CHARS = re.compile(r"[A-Za-z0-9._~-]+")
_LOGGERS = ("websockets.server",)


def new_token() -> str:
    """A fresh random token (32 bytes of :func:`secrets.token_urlsafe`, 43 characters).

    >>> len(new_token()), new_token() != new_token()
    (43, True)
    """
    return secrets.token_urlsafe(32)


def check_token(token: str, *, source: str = "--token") -> str:
    """``token`` if it can stand in a URL and a cookie unquoted (letters, digits, ``-._~``).

    >>> check_token("abc-123")
    'abc-123'
    >>> check_token("a b")
    Traceback (most recent call last):
    ...
    gisslip.errors.InputError: --token: expected a non-empty token of letters, digits and -._~, found 'a b'
    """
    if not _TOKEN_CHARS.fullmatch(token or ""):
        raise InputError(f"expected a non-empty token of letters, digits and -._~, found {token!r}", source=source)
    return token


def _same(given: str, token: str) -> bool:
    return hmac.compare_digest(given.encode("utf-8", "replace"), token.encode("utf-8"))


class _Redact(logging.Filter):
    def __init__(self, token: str) -> None:
        super().__init__()
        self.token = token

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        if self.token in message:
            record.msg, record.args = message.replace(self.token, REDACTED), ()
        if record.exc_info and not record.exc_text:
            record.exc_text = logging.Formatter().formatException(record.exc_info)
        if record.exc_text and self.token in record.exc_text:
            record.exc_text = record.exc_text.replace(self.token, REDACTED)
        return True


class TokenGate:
    """Lets through the requests that carry ``token`` (see the module doc); one per server.

    >>> gate = TokenGate("s3cret")
    >>> gate.cookie_name(8080)
    'gisslip-viewer-8080'
    >>> gate.presented("/?token=s3cret", {}, 8080)
    'query'
    >>> gate.presented("/", {"Cookie": "a=1; gisslip-viewer-8080=s3cret"}, 8080)
    'cookie'
    >>> gate.presented("/", {"Cookie": "gisslip-viewer-8081=s3cret"}, 8080) is None  # another viewer's
    True
    >>> gate.presented("/?token=wrong", {"Authorization": "token wrong"}, 8080) is None
    True
    """

    def __init__(self, token: str) -> None:
        self.token = check_token(token, source="token")
        self._filter = _Redact(self.token)

    @staticmethod
    def cookie_name(port: int) -> str:
        """One cookie per port: browsers keep cookies per host, whatever the port."""
        return f"gisslip-viewer-{int(port)}"

    def presented(self, path: str, headers: Any, port: int) -> str | None:
        """Where a request of ``path`` with ``headers`` to the server on ``port`` carries the
        token ("query", "cookie", "header"), or None when it does not."""
        for key, value in parse_qsl(urlsplit(path).query, keep_blank_values=True):
            if key == "token" and _same(value, self.token):
                return "query"
        for part in (headers.get("Cookie") or "").split(";"):
            name, _, value = part.strip().partition("=")
            if name == self.cookie_name(port) and _same(value.strip().strip('"'), self.token):
                return "cookie"
        scheme, _, value = (headers.get("Authorization") or "").strip().partition(" ")
        if scheme.lower() in ("token", "bearer") and _same(value.strip(), self.token):
            return "header"
        return None

    def set_cookie(self, port: int) -> str:
        """The ``Set-Cookie`` value given with the answer to a request that had the token in its URL."""
        return f"{self.cookie_name(port)}={self.token}; HttpOnly; SameSite=Strict; Path=/"

    def refusal(self, connection: Any, websocket: bool) -> Any:
        """The answer to a request without the token: 403 for a websocket, 401 for HTTP."""
        if websocket:
            return connection.respond(http.HTTPStatus.FORBIDDEN, "gisslip viewer: websocket without the token\n")
        response = connection.respond(
            http.HTTPStatus.UNAUTHORIZED,
            "gisslip viewer: this viewer needs its token; open the URL `gisslip view` printed "
            "(http://HOST:PORT/?token=...)\n")
        response.headers["WWW-Authenticate"] = 'Token realm="gisslip viewer"'
        return response

    def install(self) -> None:
        """Redact the token from websockets' server log records (until :meth:`uninstall`)."""
        for name in _LOGGERS:
            logging.getLogger(name).addFilter(self._filter)

    def uninstall(self) -> None:
        for name in _LOGGERS:
            logging.getLogger(name).removeFilter(self._filter)
