"""The viewer off loopback serves only with its token (``gisslip.viewer.access``), tested with real
clients from another address: a network namespace joined to this one by a veth pair (as root),
else a non-loopback address of this machine's own interfaces.
"""

from __future__ import annotations

import contextlib
import ipaddress
import json
import logging
import os
import re
import secrets
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from gisslip.scene import Scene
from gisslip.viewer import Viewer
from gisslip.viewer._synthetic import fit_model, make_scene
from gisslip.viewer.access import REDACTED

pytestmark = pytest.mark.xdist_group("viewer")

CLIENT = Path(__file__).with_name("viewer_access_client.py")
CHROMIUM = os.environ.get("GISSLIP_CHROMIUM", "/usr/bin/chromium")
TOKEN_RE = re.compile(r"^viewer: http://(?P<host>[\d.]+):(?P<port>\d+)/\?token=(?P<token>[A-Za-z0-9_-]{43})$")


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)


def _own_addresses() -> list[str]:
    out = _ip("-4", "-o", "addr", "show").stdout if shutil.which("ip") else ""
    return [m.group(1) for m in re.finditer(r"inet (\d+\.\d+\.\d+\.\d+)/", out)]


class Remote:
    """Where the viewer binds (``host``) and how to run a command from another address (``prefix``)."""

    def __init__(self, host: str, client: str, prefix: list[str]) -> None:
        self.host, self.client, self.prefix = host, client, prefix

    def run(self, *args: str, timeout: float = 180) -> dict:
        proc = subprocess.run([*self.prefix, sys.executable, str(CLIENT), *args], capture_output=True, text=True,
                              timeout=timeout)
        assert proc.returncode == 0, proc.stderr[-3000:]
        return json.loads(proc.stdout.strip().splitlines()[-1])


def _free_subnet() -> ipaddress.IPv4Network:
    taken = [ipaddress.ip_address(a) for a in _own_addresses()]
    for _ in range(64):  # bounded: a random /30 of 10.200.0.0/13 not on any interface
        net = ipaddress.ip_network(f"10.{200 + secrets.randbelow(8)}.{secrets.randbelow(256)}."
                                   f"{4 * secrets.randbelow(64)}/30")
        if not any(a in net for a in taken):
            return net
    raise RuntimeError("no free 10.200.0.0/13 subnet")


@contextlib.contextmanager
def _namespace():
    """A network namespace with a veth pair to this one: (address here, address there, name)."""
    name = f"gisslip-t{os.getpid()}"
    link = f"gsl{os.getpid() % 100000}"
    net = _free_subnet()
    here, there = (str(a) for a in list(net.hosts())[:2])
    steps = [("netns", "add", name), ("link", "add", link + "a", "type", "veth", "peer", "name", link + "b"),
             ("link", "set", link + "b", "netns", name), ("addr", "add", f"{here}/30", "dev", link + "a"),
             ("link", "set", link + "a", "up"),
             ("netns", "exec", name, "ip", "addr", "add", f"{there}/30", "dev", link + "b"),
             ("netns", "exec", name, "ip", "link", "set", link + "b", "up"),
             ("netns", "exec", name, "ip", "link", "set", "lo", "up")]
    try:
        for step in steps:
            done = _ip(*step)
            if done.returncode != 0:
                raise OSError(f"ip {' '.join(step)}: {done.stderr.strip()}")
        yield here, there, name
    finally:
        _ip("link", "del", link + "a")
        _ip("netns", "del", name)


@pytest.fixture(scope="module")
def remote():
    if shutil.which("ip") and os.geteuid() == 0:
        try:
            with _namespace() as (here, there, name):
                yield Remote(here, there, ["ip", "netns", "exec", name])
                return
        except OSError as exc:
            reason = str(exc)
    else:
        reason = "not root, or no ip command"
    others = [a for a in _own_addresses() if not ipaddress.ip_address(a).is_loopback]
    if not others:
        pytest.skip(f"no network namespace ({reason}) and no non-loopback address on this machine")
    yield Remote(others[0], others[0], [])


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    return make_scene(tmp_path_factory.mktemp("viewer_access_scene"), size=120, res=2.5)


@pytest.fixture(scope="module")
def exposed(scene_dir, remote):
    """A viewer on the non-loopback address, with the token it made; websockets' debug log captured."""
    records: list[logging.LogRecord] = []
    handler = logging.Handler(logging.DEBUG)
    handler.emit = records.append  # type: ignore[method-assign]
    logger = logging.getLogger("websockets.server")
    old_level = logger.level
    logger.setLevel(logging.DEBUG)
    logger.addHandler(handler)
    viewer = Viewer(Scene.open(scene_dir), model=fit_model(), host=remote.host, port=0).start()
    try:
        yield viewer, records
    finally:
        viewer.stop()
        logger.removeHandler(handler)
        logger.setLevel(old_level)


def test_off_loopback_the_url_has_a_random_token_and_on_loopback_none(exposed, scene_dir):
    viewer, _ = exposed
    assert re.fullmatch(r"http://[\d.]+:\d+/\?token=[A-Za-z0-9_-]{43}", viewer.url)
    assert viewer.token and viewer.url.endswith("?token=" + viewer.token)
    with Viewer(Scene.open(scene_dir), port=0) as local:
        assert local.token is None and re.fullmatch(r"http://127\.0\.0\.1:\d+/", local.url)


def test_http_and_websocket_from_another_address_need_the_token(exposed, remote):
    viewer, _ = exposed
    seen = remote.run("http", viewer.url, viewer.token)
    for refused in ("page_without_token", "asset_without_token", "page_wrong_token"):
        assert seen[refused]["status"] == 401, refused
        assert "needs its token" in seen[refused]["body"] and viewer.token not in seen[refused]["body"]
        assert seen[refused]["set_cookie"] is None
    page = seen["page_with_token"]
    assert page["status"] == 200 and page["html"]
    assert page["set_cookie"] == (f"gisslip-viewer-{viewer.server.get_port()}={viewer.token}; HttpOnly; "
                                  f"SameSite=Strict; Path=/")
    assert seen["page_with_cookie"]["status"] == 200 and seen["page_with_cookie"]["set_cookie"] is None
    assert seen["ws_without_token"] == {"status": 403}
    assert seen["ws_wrong_cookie"] == {"status": 403}
    assert seen["ws_token_foreign_origin"] == {"status": 403}  # the Origin check stays
    for accepted in ("ws_with_cookie", "ws_with_query_token", "ws_with_header"):
        assert seen[accepted] == {"status": 101, "replay": True, "local_address": remote.client}, accepted


def test_the_token_stays_out_of_the_logs_and_of_the_standalone_html(exposed, remote):
    viewer, records = exposed
    remote.run("http", viewer.url, viewer.token)
    lines = [logging.Formatter().format(r) for r in records]
    assert any("< GET /?token=" + REDACTED in line for line in lines)  # the request lines are there, redacted
    assert any("Cookie: gisslip-viewer-" in line for line in lines)
    assert not [line for line in lines if viewer.token in line]
    html = viewer.scene_html()
    assert len(html) > 100_000 and viewer.token not in html


@pytest.mark.browser
def test_a_browser_from_another_address_is_refused_then_served_with_the_token_and_its_cookie(exposed, remote):
    if not Path(CHROMIUM).exists():
        pytest.skip(f"{CHROMIUM} is not installed")
    pytest.importorskip("playwright.sync_api")
    viewer, _ = exposed
    before = len(viewer.sessions)
    seen = remote.run("browser", viewer.url, viewer.token, CHROMIUM, timeout=300)
    assert seen["without_token"]["status"] == 401 and "needs its token" in seen["without_token"]["text"]
    page = seen["with_token"]
    assert page["status"] == 200 and not page["websocket_closed"]
    assert "token" not in page["websocket_url"]  # viser's page opens its websocket without the token: the cookie
    assert page["cookies"] == [{"name": f"gisslip-viewer-{viewer.server.get_port()}", "httpOnly": True,
                                "sameSite": "Strict", "value": viewer.token}]
    assert seen["cookie_only"]["panel"] and "token" not in seen["cookie_only"]["url"]
    assert viewer.timings.get("last_session_s") is not None and len(viewer.sessions) >= before


def _view(scene_dir, *args: str, env: dict | None = None) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "gisslip.cli", "view", str(scene_dir), "--port", "0", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, GISSLIP_PROGRESS="0", **(env or {})))


def _first_line_then_stop(proc: subprocess.Popen) -> tuple[str, str]:
    try:
        line = proc.stdout.readline().strip()
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=60)
    return line, err


def test_cli_off_loopback_prints_a_token_url_and_serves_only_with_it(scene_dir, remote):
    proc = _view(scene_dir, "--host", remote.host)
    try:
        line = proc.stdout.readline().strip()
        m = TOKEN_RE.match(line)
        assert m and m["host"] == remote.host, line
        seen = remote.run("http", line.split(" ", 1)[1], m["token"])
        assert seen["page_without_token"]["status"] == 401 and seen["page_with_token"]["status"] == 200
        assert seen["ws_without_token"]["status"] == 403 and seen["ws_with_cookie"]["replay"]
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=60)
    assert m["token"] not in err and "warning" not in err


def test_cli_token_option_environment_and_no_token(scene_dir, remote):
    line, err = _first_line_then_stop(_view(scene_dir, "--host", remote.host, "--token", "my-shared.token_1"))
    assert line.endswith("/?token=my-shared.token_1") and err == ""
    line, _ = _first_line_then_stop(_view(scene_dir, "--host", remote.host,
                                          env={"GISSLIP_VIEWER_TOKEN": "from-the-environment"}))
    assert line.endswith("/?token=from-the-environment")
    proc = _view(scene_dir, "--host", remote.host, "--no-token")
    try:
        line = proc.stdout.readline().strip()
        assert re.fullmatch(rf"viewer: http://{re.escape(remote.host)}:\d+/", line), line
        seen = remote.run("http", line.split(" ", 1)[1], "none")
        assert seen["page_without_token"]["status"] == 200 and seen["ws_without_token"]["replay"]
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=60)
    assert "warning" in err and "without a token" in err and remote.host in err
    bad = subprocess.run([sys.executable, "-m", "gisslip.cli", "view", str(scene_dir), "--token", "a b"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--token" in bad.stderr and "letters, digits" in bad.stderr
