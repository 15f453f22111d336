"""viser's client served as cacheable files (gisslip.viewer.client_page), through the viewer's
own server hooks (Origin check, token), over real HTTP; and the memory a leaving client hands
back (the janitor's collection, the tile cache trimmed)."""

from __future__ import annotations

import gzip
import re
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from gisslip.viewer.access import TokenGate
from gisslip.viewer.client_page import IMMUTABLE, REVALIDATE, ClientPage
from gisslip.viewer.server import MemoryJanitor, start_server


@pytest.fixture(scope="module")
def page():
    p = ClientPage.from_viser()
    assert p is not None, "viser's client build no longer has the layout client_page reads"
    return p


@pytest.fixture(scope="module")
def served(page):
    server = start_server("127.0.0.1", 0, None, page)
    yield f"http://127.0.0.1:{server.get_port()}", page
    server.stop()


def _get(url: str, **headers: str):
    try:
        with urllib.request.urlopen(urllib.request.Request(url, headers=headers), timeout=30) as r:
            return r.status, dict(r.headers), r.read()
    except urllib.error.HTTPError as e:
        return e.code, dict(e.headers), e.read()


def test_viser_client_taken_apart_whole(page):
    import viser

    html = (Path(viser.__file__).parent / "client" / "build" / "index.html").read_text()
    ss, cs = (int(x) for x in re.search(r'data-ss="(\d+)" data-cs="(\d+)"', html).groups())
    js = next(f for p, f in page.files.items() if p.endswith(".js"))
    css = next(f for p, f in page.files.items() if p.endswith(".css"))
    wasm = next(f for p, f in page.files.items() if p.endswith(".wasm"))
    assert (len(css.body), len(js.body)) == (ss, cs)
    assert wasm.body[:4] == b"\0asm"
    assert f"viser-v{viser.__version__}".encode() in js.body or viser.__version__.encode() in js.body
    index = page.files["/"]
    assert page.files["/index.html"] is index and len(index.body) < 8000  # not the 0.8 MB page
    for f in (js, css, wasm):
        assert f.path.encode() in index.body


def test_page_revalidated_and_hashed_files_immutable_with_gzip_and_304(served):
    base, page = served
    status, headers, body = _get(base + "/")
    assert status == 200 and headers["Cache-Control"] == REVALIDATE and body == page.files["/"].body
    status, _, body = _get(base + "/", **{"If-None-Match": headers["ETag"]})
    assert status == 304 and body == b""
    js = next(p for p in page.files if p.endswith(".js"))
    status, headers, body = _get(base + js, **{"Accept-Encoding": "gzip"})
    assert status == 200 and headers["Cache-Control"] == IMMUTABLE == "public, max-age=31536000, immutable"
    assert headers["Content-Encoding"] == "gzip" and gzip.decompress(body) == page.files[js].body
    assert headers["Content-Type"] == "application/javascript" and len(body) < len(page.files[js].body) / 2
    status, _, _ = _get(base + js, **{"If-None-Match": headers["ETag"]})
    assert status == 304
    wasm = next(p for p in page.files if p.endswith(".wasm"))
    status, headers, body = _get(base + wasm, **{"Accept-Encoding": "gzip"})
    assert status == 200 and headers["Content-Type"] == "application/wasm" and body[:4] == b"\0asm"
    assert _get(base + "/no-such-file.js")[0] == 404  # viser's own handler answers the rest


def test_a_token_guards_the_client_files_too(page):
    gate = TokenGate("t0ken-for-the-client-page-test")
    server = start_server("127.0.0.1", 0, gate, page)
    try:
        base = f"http://127.0.0.1:{server.get_port()}"
        js = next(p for p in page.files if p.endswith(".js"))
        assert _get(base + js)[0] == 401 and _get(base + "/")[0] == 401
        status, headers, body = _get(base + "/?token=t0ken-for-the-client-page-test")
        assert status == 200 and body == page.files["/"].body and "Set-Cookie" in headers
        assert _get(base + js + "?token=t0ken-for-the-client-page-test")[0] == 200
    finally:
        server.stop()


def test_an_unknown_viser_build_is_served_as_viser_serves_it(tmp_path):
    other = tmp_path / "index.html"
    other.write_text("<!doctype html><html><head><script>1</script></head></html>")
    assert ClientPage.from_viser(other) is None
    assert ClientPage.from_viser(tmp_path / "missing.html") is None


def test_the_janitor_waits_for_the_viewers_work_to_pause():
    """A collection holds the interpreter for its length (0.1-0.6 s at scale): never during a
    job (a recolour of twenty browsers' tiles), only once the jobs paused for quiet_s."""
    import threading

    from gisslip.viewer.session import Latest

    latest = Latest()
    janitor = MemoryJanitor(interval_s=0.02, grow_mib=1e6, quiet_s=0.2, idle_s=latest.idle_s).start()
    release, during = threading.Event(), []

    def job():
        janitor.client_left()
        time.sleep(0.5)  # a job four times quiet_s: a collection would fall in it
        during.append(janitor.collections)
        release.set()

    try:
        worker = threading.Thread(target=latest, args=("recolour", job))
        worker.start()
        assert release.wait(5) and during == [0]
        worker.join()
        deadline = time.monotonic() + 5
        while janitor.collections == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert janitor.collections == 1 and latest.idle_s() >= 0.2
    finally:
        janitor.stop()


def test_the_janitor_collects_once_after_clients_left_though_the_process_did_not_grow():
    janitor = MemoryJanitor(interval_s=0.02, grow_mib=1e6, quiet_s=0.1).start()
    try:
        time.sleep(0.1)
        assert janitor.collections == 0  # it has not grown: nothing to do
        janitor.client_left()
        janitor.client_left()  # two leaving together: one collection
        deadline = time.monotonic() + 5
        while janitor.collections == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.1)
        assert janitor.collections == 1
    finally:
        janitor.stop()
