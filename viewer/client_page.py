"""viser's browser client served as separate, cacheable files.

viser 1.1 ships its client as one ``index.html`` of 0.8 MB: the CSS and 2.5 MB of JavaScript
zstd-compressed into an HTML attribute, which a loader script decompresses (with a zstd
decoder in WebAssembly, itself gzipped into the loader) and runs as an *inline* module
script, sent again with every page load and without a cache validator. An inline script
has no URL, so Chromium can neither keep it in its HTTP cache nor keep the compiled code
(V8's code cache is keyed by script URL): every page load decompresses, parses and
compiles the whole client again, which is most of a page's first second on a quiet
machine and many seconds on a loaded one.

:class:`ClientPage` takes viser's own file apart once, when the viewer starts, and serves

- ``/`` (and ``/index.html``): a small page (viser's ``<head>``, a ``<link>`` to the CSS, a
  loader of a few hundred bytes) with ``Cache-Control: no-cache`` and an ``ETag``, so a
  browser revalidates it (``304 Not Modified``) and never runs a stale client;
- ``/viser-client-HASH.js``, ``.css`` and ``/viser-zstd-HASH.wasm`` (``HASH`` of their
  content): ``Cache-Control: public, max-age=31536000, immutable`` and an ``ETag``, so a
  page that loaded them once reuses them from the HTTP cache, and Chromium's code cache
  keeps their compiled code for the next loads (the WebAssembly module the client needs
  for its websocket frames, ``globalThis.__viserZstdWasm``, is compiled from its own URL).

The files are served at the root, as viser's page is, so the client's ``import.meta.url``
resolves as before. Anything else (viser's other paths) is left to viser. A viser build
this module does not recognise is served as viser serves it (:meth:`ClientPage.from_viser`
returns None). The token and Origin checks of :mod:`gisslip.viewer.server` run before it.
"""

from __future__ import annotations

import gzip
import hashlib
import http
import re
import threading
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ClientPage", "decode_base88", "IMMUTABLE", "REVALIDATE"]

#: Cache-Control of the content-hashed files and of the page.
IMMUTABLE = "public, max-age=31536000, immutable"
REVALIDATE = "no-cache"
_ALPHABET = "!#$%()*+,-./0123456789:;=?@ABCDEFGHIJKLMNOPQRSTUVWXYZ[\\]^_abcdefghijklmnopqrstuvwxyz{|}~"
_PAYLOAD = re.compile(r'<script data-p="([^"]*)" data-ss="(\d+)" data-cs="(\d+)">(.*?)</script>', re.S)
_WASM = re.compile(r'const gzWasm="((?:[^"\\]|\\.)*)"')
_TYPES = {".js": "application/javascript", ".css": "text/css; charset=utf-8", ".wasm": "application/wasm",
          ".html": "text/html; charset=utf-8"}


def _taken_apart(path: Path) -> ClientPage | None:
    """:meth:`ClientPage.from_viser` of the file at ``path``."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None
    found, wasm = _PAYLOAD.search(text), _WASM.search(text)
    if found is None or wasm is None:
        return None
    try:
        import zstandard

        css_n, js_n = int(found.group(2)), int(found.group(3))
        body = zstandard.ZstdDecompressor().decompress(decode_base88(found.group(1)), max_output_size=css_n + js_n)
        wasm_bytes = gzip.decompress(decode_base88(wasm.group(1).encode().decode("unicode_escape")))
    except (ValueError, OSError, EOFError, UnicodeError):  # zstandard.ZstdError is a ValueError
        return None
    if len(body) != css_n + js_n or not wasm_bytes.startswith(b"\0asm"):
        return None
    return ClientPage(text[:found.start()], body[:css_n], body[css_n:], wasm_bytes)


def decode_base88(text: str) -> bytes:
    """Bytes of viser's base-88 text (4 bytes in 5 characters, big-endian; a final group of
    ``r`` characters holds ``r - 1`` bytes), as the loader in viser's page decodes it.

    >>> decode_base88("!!!!!")
    b'\\x00\\x00\\x00\\x00'
    >>> decode_base88("!$")  # digits 0, 2: one byte, 0 * 88 + 2
    b'\\x02'
    """
    lut = np.zeros(128, np.uint64)
    lut[np.frombuffer(_ALPHABET.encode(), np.uint8)] = np.arange(88, dtype=np.uint64)
    digits = lut[np.frombuffer(text.encode("ascii"), np.uint8)]
    n, r = divmod(len(digits), 5)
    value = np.zeros(n, np.uint64)
    for column in digits[:5 * n].reshape(n, 5).T:
        value = value * np.uint64(88) + column
    out = value.astype(">u4").tobytes()
    if r:
        tail = 0
        for d in digits[5 * n:]:
            tail = tail * 88 + int(d)
        out += (tail % 256 ** (r - 1)).to_bytes(r - 1, "big")  # its low bytes, as viser's loader takes them
    return out


class _File:
    def __init__(self, path: str, body: bytes, cache_control: str) -> None:
        self.path, self.body, self.cache_control = path, body, cache_control
        self.etag = '"' + hashlib.sha256(body).hexdigest()[:20] + '"'
        self.content_type = _TYPES[Path(path).suffix]
        self._gzipped: bytes | None = None
        self._lock = threading.Lock()

    def gzipped(self) -> bytes:
        with self._lock:
            if self._gzipped is None:
                self._gzipped = gzip.compress(self.body, compresslevel=6, mtime=0)
            return self._gzipped


class ClientPage:
    """viser's client as a small page and content-hashed files (see the module doc)."""

    def __init__(self, head: str, css: bytes, js: bytes, wasm: bytes) -> None:
        def hashed(stem: str, suffix: str, body: bytes) -> _File:
            return _File(f"/{stem}-{hashlib.sha256(body).hexdigest()[:16]}{suffix}", body, IMMUTABLE)

        css_f, js_f, wasm_f = hashed("viser-client", ".css", css), hashed("viser-client", ".js", js), \
            hashed("viser-zstd", ".wasm", wasm)
        loader = ("(async()=>{globalThis.__viserZstdWasm=await WebAssembly.compileStreaming(fetch("
                  f'"{wasm_f.path}"));const e=document.createElement("script");e.type="module";'
                  f'e.src="{js_f.path}";document.head.appendChild(e);}})();')
        page = (f'{head}<link rel="stylesheet" href="{css_f.path}" />'
                f'<link rel="preload" href="{wasm_f.path}" as="fetch" crossorigin />'
                f'<link rel="modulepreload" href="{js_f.path}" />'
                f"<script>{loader}</script></head>\n"
                '<body><noscript>You need to enable JavaScript to run this app.</noscript>'
                '<div id="root"></div></body></html>\n')
        index = _File("/index.html", page.encode(), REVALIDATE)
        self.files = {f.path: f for f in (css_f, js_f, wasm_f, index)}
        self.files["/"] = index

    @classmethod
    def from_viser(cls, index_html: Path | None = None) -> ClientPage | None:
        """Taken apart from viser's ``client/build/index.html`` (or ``index_html``); None when
        that file is missing or not of the layout this module knows (viser then serves its own).
        Taken apart at every call (about 0.05 s), so no state outlives its owner: the viewer
        takes it apart when it starts and its server serves it until it stops."""
        if index_html is None:
            import viser

            index_html = Path(viser.__file__).parent / "client" / "build" / "index.html"
        return _taken_apart(index_html)

    def respond(self, request: Any) -> Any:
        """The response to an HTTP ``request`` for one of these files, else None (viser's)."""
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        f = self.files.get(request.path.partition("?")[0])
        if f is None:
            return None
        headers = Headers({"Cache-Control": f.cache_control, "ETag": f.etag, "Vary": "Accept-Encoding"})
        if f.etag in [t.strip() for t in request.headers.get("If-None-Match", "").split(",")]:
            return Response(http.HTTPStatus.NOT_MODIFIED, "Not Modified", headers, b"")
        body = f.body
        if "gzip" in request.headers.get("Accept-Encoding", "") and f.content_type != "application/wasm":
            body = f.gzipped()
            headers["Content-Encoding"] = "gzip"
        headers["Content-Type"] = f.content_type
        headers["Content-Length"] = str(len(body))
        return Response(http.HTTPStatus.OK, "OK", headers, body)
