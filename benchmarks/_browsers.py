"""Headless Chromium pages on a viewer, for ``bench_viewer.py``'s twenty-browser case (a child process,
so that the server's memory is the benchmark's process alone).

``python _browsers.py URL PAGES TILES CHROMIUM``: one Chromium, each page in its own context (its
own cookies and storage: a browser of its own to the viewer). A page's first view is the time
from its navigation to the last of its own session's ``TILES`` terrain tiles received on its
websocket (after viser's end-of-replay marker, which ends the shared scene); ``websocket_s``
is when the page, loaded, opened its websocket (Chromium's own part, on the same cores). Speaks JSON lines:
prints ``{"phase": "first", ...}`` once the first page has its view and waits for a line on
stdin; then opens the other pages at once, prints ``{"phase": "all", ...}`` and waits again;
then closes them all and prints ``{"phase": "closed"}``.
"""

from __future__ import annotations

import asyncio
import json
import sys
import time

ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-gpu",
        "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
        "--max-active-webgl-contexts=32"]  # Chromium loses the oldest WebGL context beyond 16
VIEWPORT = {"width": 480, "height": 320}


def _messages(payload: bytes) -> list[dict]:
    """The messages of one viser frame: [8 B raw size][8 B compressed size][zstd msgpack][buffers]."""
    import msgpack
    import zstandard

    n = int.from_bytes(payload[8:16], "little")
    return msgpack.unpackb(zstandard.ZstdDecompressor().decompress(payload[16:16 + n]))["messages"]


class Page:
    def __init__(self, tiles: int) -> None:
        self.tiles, self.replay_done, self.own_tiles, self.t0 = tiles, False, 0, 0.0
        self.first_view_s: float | None = None
        self.bytes = 0
        self.errors: list[str] = []
        self.replay_s: float | None = None
        self.websocket_s: float | None = None  # the page loaded and opened its websocket
        self.done = asyncio.Event()

    def opened(self, ws) -> None:
        self.websocket_s = time.perf_counter() - self.t0
        ws.on("framereceived", self.frame)

    def frame(self, payload: bytes | str) -> None:
        if isinstance(payload, str):
            return
        self.bytes += len(payload)
        for m in _messages(payload):
            if m.get("type") == "ReplayDoneMessage":
                self.replay_done = True
                self.replay_s = time.perf_counter() - self.t0
            elif self.replay_done and m.get("type") == "GlbMessage" and m.get("name", "").startswith("/terrain_tiles"):
                self.own_tiles += 1
                if self.own_tiles >= self.tiles and self.first_view_s is None:
                    self.first_view_s = time.perf_counter() - self.t0
                    self.done.set()


async def _open(browser, url: str, tiles: int, timeout: float) -> tuple[Page, object]:
    ctx = await browser.new_context(viewport=VIEWPORT)
    page = await ctx.new_page()
    state = Page(tiles)
    page.on("websocket", state.opened)
    state.t0 = time.perf_counter()
    for _ in range(3):  # bounded: a connection refused under load is tried again, and counted
        try:
            await page.goto(url, wait_until="commit")
            break
        except Exception as exc:  # playwright's Error: net::ERR_... while the server is busy
            state.errors.append(str(exc).splitlines()[0])
            if "interrupted by another navigation" in str(exc):
                break  # Chromium went on loading it
            await asyncio.sleep(0.5)
    try:
        await asyncio.wait_for(state.done.wait(), timeout)
    except asyncio.TimeoutError:
        pass
    return state, ctx


def _line(obj: dict) -> None:
    print(json.dumps(obj), flush=True)


async def main(url: str, pages: int, tiles: int, chromium: str, timeout: float = 240.0) -> None:
    from playwright.async_api import async_playwright

    async with async_playwright() as p:
        browser = await p.chromium.launch(executable_path=chromium, headless=True, args=ARGS)
        first, ctx = await _open(browser, url, tiles, timeout)
        _line({"phase": "first", "first_view_s": first.first_view_s, "bytes": first.bytes,
               "websocket_s": first.websocket_s, "replay_s": first.replay_s})
        await asyncio.get_running_loop().run_in_executor(None, sys.stdin.readline)
        t0 = time.perf_counter()
        others = await asyncio.gather(*(_open(browser, url, tiles, timeout) for _ in range(pages - 1)))
        _line({"phase": "all", "first_view_s": [s.first_view_s for s, _ in others],
               "errors": [e for s, _ in others for e in s.errors], "replay_s": [s.replay_s for s, _ in others],
               "own_tiles": [s.own_tiles for s, _ in others], "websocket_s": [s.websocket_s for s, _ in others],
               "all_s": time.perf_counter() - t0, "bytes": [s.bytes for s, _ in others]})
        await asyncio.get_running_loop().run_in_executor(None, sys.stdin.readline)
        for _, c in [(first, ctx), *others]:
            await c.close()
        await browser.close()
    _line({"phase": "closed"})


if __name__ == "__main__":
    asyncio.run(main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]))
