"""A client of the viewer's token gate, run in another network namespace (``ip netns exec``) so
its requests come from another address; prints one JSON line of what it saw.

``python viewer_access_client.py http URL TOKEN``: HTTP and websocket requests with and without
the token (urllib, websockets). ``python viewer_access_client.py browser URL TOKEN CHROMIUM``:
headless Chromium (Playwright) opens the page without, then with the token.
"""

from __future__ import annotations

import json
import sys
import time
import urllib.error
import urllib.request
from urllib.parse import urlsplit


def _get(url: str, headers: dict[str, str] | None = None) -> dict:
    try:
        with urllib.request.urlopen(urllib.request.Request(url, headers=headers or {}), timeout=30) as r:
            return {"status": r.status, "set_cookie": r.headers.get("Set-Cookie"), "html": b"<html" in r.read().lower()}
    except urllib.error.HTTPError as e:
        return {"status": e.code, "set_cookie": e.headers.get("Set-Cookie"), "body": e.read().decode()}


def _websocket(url: str, headers: dict[str, str]) -> dict:
    """Open viser's websocket; the status a refused handshake got, or whether the scene replay came."""
    import viser
    import zstandard
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    try:
        with connect(url, subprotocols=[f"viser-v{viser.__version__}"], additional_headers=headers,
                     max_size=None, open_timeout=30) as ws:
            local = ws.local_address[0]
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:  # bounded: the replay ends with viser's marker
                msg = ws.recv(timeout=deadline - time.monotonic())
                n = int.from_bytes(msg[8:16], "little")
                if b"ReplayDoneMessage" in zstandard.ZstdDecompressor().decompress(msg[16:16 + n]):
                    return {"status": 101, "replay": True, "local_address": local}
            return {"status": 101, "replay": False, "local_address": local}
    except InvalidStatus as exc:
        return {"status": exc.response.status_code}


def http_checks(url: str, token: str) -> dict:
    parts = urlsplit(url)
    base = f"http://{parts.netloc}/"
    ws = f"ws://{parts.netloc}/"
    origin = {"Origin": f"http://{parts.netloc}"}
    first = _get(url)
    cookie = first["set_cookie"].split(";")[0] if first["set_cookie"] else ""
    return {
        "page_without_token": _get(base),
        "asset_without_token": _get(base + "index.html"),
        "page_wrong_token": _get(base + "?token=" + "x" * len(token)),
        "page_with_token": first,
        "page_with_cookie": _get(base, {"Cookie": cookie}),
        "ws_without_token": _websocket(ws, origin),
        "ws_wrong_cookie": _websocket(ws, {**origin, "Cookie": cookie.split("=")[0] + "=" + "x" * len(token)}),
        "ws_with_cookie": _websocket(ws, {**origin, "Cookie": cookie}),
        "ws_with_query_token": _websocket(ws + "?token=" + token, {}),
        "ws_with_header": _websocket(ws, {"Authorization": "token " + token}),
        "ws_token_foreign_origin": _websocket(ws, {"Origin": "http://evil.example", "Cookie": cookie}),
    }


def browser_checks(url: str, chromium: str) -> dict:
    from playwright.sync_api import sync_playwright

    parts = urlsplit(url)
    base = f"http://{parts.netloc}/"
    args = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-gpu",
            "--disable-background-networking", "--disable-component-update", "--no-first-run"]
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, headless=True, args=args)
        try:
            ctx = browser.new_context()
            page = ctx.new_page()
            refused = page.goto(base)
            out = {"without_token": {"status": refused.status, "text": page.inner_text("body")[:200]}}
            page = ctx.new_page()
            with page.expect_websocket(timeout=60_000) as ws_info:
                loaded = page.goto(url)
            ws = ws_info.value
            page.wait_for_selector("canvas", timeout=60_000)
            page.get_by_text("Terrain drape", exact=True).first.wait_for(timeout=60_000)  # the panel: websocket up
            out["with_token"] = {"status": loaded.status, "websocket_url": ws.url, "websocket_closed": ws.is_closed(),
                                 "cookies": [{k: c[k] for k in ("name", "httpOnly", "sameSite", "value")}
                                             for c in ctx.cookies()]}
            page.reload()  # the cookie alone (the token still in the address bar is not re-read: same URL)
            page.goto(base)  # no token in the URL: the cookie lets it through
            page.get_by_text("Terrain drape", exact=True).first.wait_for(timeout=60_000)
            out["cookie_only"] = {"url": page.url, "panel": True}
            ctx.close()
        finally:
            browser.close()
    return out


if __name__ == "__main__":
    mode, url, token = sys.argv[1:4]
    result = http_checks(url, token) if mode == "http" else browser_checks(url, sys.argv[4])
    print(json.dumps(result))
