"""Headless Chromium pages on a viewer, for ``bench_viewer.py``'s twenty-browser case (a child process,
so that the server's memory is the benchmark's process alone).

``python _browsers.py URL PAGES TILES CHROMIUM``: one Chromium, one context, so the pages share
its HTTP and code caches: planners' browsers that have opened the viewer before (a warm-up
page loads it three times first, cold, from the HTTP cache, then from the code cache too, and
closes; its figures are the cold-cache ones). The protocol is twenty planners
connecting **one after another**, each page measured while the ones before it stay connected:
on a 2-core machine where Chromium renders WebGL in software, opening twenty pages at the same
instant measures Chromium compiling twenty clients and rasterising twenty scenes on two cores,
not the server. A page that has its view then stops drawing: its WebGL draw calls are skipped
(an init script's switch), as if it drew on its own machine's GPU. It stays connected and its
client goes on reading, parsing and applying every message the server sends; only the drawing
is left out (viser draws a frame a second even when idle: 64 tiles, a million vertices, in
software on the same two cores for every page, which left a second page 26 s to open its
websocket and a third none in ten minutes at load 11).

Per page:

- ``first_view_s``: from its navigation to the first draw of a terrain tile (a WebGL draw of
  at least 1000 indices, timed in the page by an init script wrapping ``drawElements``): the
  first rendered terrain, the shared scene's coarse tiles;
- ``own_tiles_s``: to the last of its own session's ``TILES`` terrain tiles received on its
  websocket (after viser's end-of-replay marker, which ends the shared scene): the view at the
  detail of its own camera, received (drawn a frame or a few later);
- ``websocket_s``: when the page, its client loaded, opened its websocket (Chromium's part).

Speaks JSON lines: ``{"phase": "warm", ...}`` and waits for a line on stdin; then
``{"phase": "page", ...}`` for each page as it has its view (after the first it waits again, so
the server can measure the first client alone); then ``{"phase": "all", ...}`` and waits again;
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
#: In the page: the time (ms from navigation) of the first WebGL draw of a terrain tile, and
#: ``__drawOff``: when set, draw calls are skipped (the page's drawing left to its own GPU).
DRAW_HOOK = """(() => {
  window.__firstTerrainMs = null;
  window.__drawOff = false;
  for (const proto of [WebGLRenderingContext.prototype, WebGL2RenderingContext.prototype]) {
    for (const name of ["drawElements", "drawArrays", "drawElementsInstanced", "drawArraysInstanced"]) {
      const orig = proto[name];
      if (!orig) continue;
      proto[name] = function (...args) {
        if (window.__drawOff) return;
        if (name === "drawElements" && args[1] >= 1000 && window.__firstTerrainMs === null) {
          window.__firstTerrainMs = performance.now();
        }
        return orig.apply(this, args);
      };
    }
  }
})();"""


def _messages(payload: bytes) -> list[dict]:
    """The messages of one viser frame: [8 B raw size][8 B compressed size][zstd msgpack][buffers]."""
    import msgpack
    import zstandard

    n = int.from_bytes(payload[8:16], "little")
    return msgpack.unpackb(zstandard.ZstdDecompressor().decompress(payload[16:16 + n]))["messages"]


class Page:
    def __init__(self, tiles: int) -> None:
        self.tiles, self.replay_done, self.own_tiles, self.t0 = tiles, False, 0, 0.0
        self.own_tiles_s: float | None = None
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
                if self.own_tiles >= self.tiles and self.own_tiles_s is None:
                    self.own_tiles_s = time.perf_counter() - self.t0
                    self.done.set()

    def figures(self) -> dict:
        return {"first_view_s": self.first_view_s, "own_tiles_s": self.own_tiles_s, "websocket_s": self.websocket_s,
                "replay_s": self.replay_s, "bytes": self.bytes, "own_tiles": self.own_tiles, "errors": self.errors}


async def _first_terrain(page, timeout: float) -> float | None:
    """Seconds from the page's navigation to its first terrain draw (None if none in ``timeout``)."""
    t_end = time.perf_counter() + timeout
    while time.perf_counter() < t_end:
        ms = await page.evaluate("window.__firstTerrainMs")
        if ms is not None:
            return ms / 1000.0
        await asyncio.sleep(0.05)
    return None


async def _visit(page, state: Page, url: str, timeout: float, reload: bool = False) -> Page:
    state.t0 = time.perf_counter()
    for _ in range(3):  # bounded: a connection refused under load is tried again, and counted
        try:
            await (page.reload(wait_until="commit") if reload else page.goto(url, wait_until="commit"))
            break
        except Exception as exc:  # playwright's Error: net::ERR_... while the server is busy
            state.errors.append(str(exc).splitlines()[0])
            if "interrupted by another navigation" in str(exc):
                break  # Chromium went on loading it
            await asyncio.sleep(0.5)
    state.first_view_s = await _first_terrain(page, timeout)
    try:
        await asyncio.wait_for(state.done.wait(), max(1.0, timeout - (time.perf_counter() - state.t0)))
    except asyncio.TimeoutError:
        pass
    return state


async def _open(ctx, url: str, tiles: int, timeout: float) -> tuple[Page, object]:
    page = await ctx.new_page()
    state = Page(tiles)
    page.on("websocket", state.opened)
    await _visit(page, state, url, timeout)
    return state, page


async def _drawing(page, on: bool) -> None:
    """Let the page draw, or skip its WebGL draw calls (see the module doc)."""
    await page.evaluate(f"window.__drawOff = {'false' if on else 'true'}")


def _line(obj: dict) -> None:
    print(json.dumps(obj), flush=True)


async def _stdin() -> None:
    await asyncio.get_running_loop().run_in_executor(None, sys.stdin.readline)


async def main(url: str, pages: int, tiles: int, chromium: str, timeout: float = 120.0) -> None:
    from playwright.async_api import async_playwright

    async with async_playwright() as p:
        browser = await p.chromium.launch(executable_path=chromium, headless=True, args=ARGS)
        ctx = await browser.new_context(viewport=VIEWPORT)
        await ctx.add_init_script(DRAW_HOOK)
        warm = []
        state, page = await _open(ctx, url, tiles, timeout)  # a browser that opens the viewer for the first time
        warm.append(state.figures())
        for _ in range(2):  # ... and again: from the HTTP cache, then from the code cache too
            state = Page(tiles)
            page.on("websocket", state.opened)
            await _visit(page, state, url, timeout, reload=True)
            warm.append(state.figures())
        await page.close()
        _line({"phase": "warm", "loads": warm})
        await _stdin()
        opened = []
        t_all = time.perf_counter()
        for i in range(pages):
            state, page = await _open(ctx, url, tiles, timeout)
            await _drawing(page, False)
            opened.append(page)
            _line({"phase": "page", "index": i, **state.figures()})
            if i == 0:
                await _stdin()
        _line({"phase": "all", "all_s": time.perf_counter() - t_all})
        await _stdin()
        await ctx.close()
        await browser.close()
    _line({"phase": "closed"})


if __name__ == "__main__":
    asyncio.run(main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]))
