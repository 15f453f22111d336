"""``gisslip view``: one URL line on stdout, serves until interrupted, warns off loopback."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import urllib.request
from pathlib import Path

import pytest
from process_signals import as_from_a_terminal

from gisslip.viewer._synthetic import make_scene

pytestmark = pytest.mark.xdist_group("viewer")


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    return make_scene(tmp_path_factory.mktemp("viewer_cli_scene"), size=120)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


#: The environment's names when this module was imported (a hang reports what was added since).
_START_ENV = frozenset(os.environ)
#: ``gisslip view`` in a child that dumps its threads' stacks on SIGABRT.
VIEW = (sys.executable, "-X", "faulthandler", "-m", "gisslip.cli", "view")


def _interrupt(proc: subprocess.Popen) -> int:
    """Ctrl-C to ``proc`` and its exit code; if it has not exited within 60 s (a loaded machine
    takes well under 1), its threads' stacks (faulthandler on SIGABRT) are the failure message."""
    proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        status = Path(f"/proc/{proc.pid}/status")
        masks = [ln for ln in status.read_text().splitlines() if ln.startswith("Sig")] if status.exists() else []
        proc.send_signal(signal.SIGABRT)
        _, err = proc.communicate(timeout=20)
        pytest.fail(f"gisslip view still running 60 s after SIGINT; signal masks {masks}; environment "
                    f"{sorted(k for k in os.environ if k not in _START_ENV)}; its threads:\n{err[-6000:]}")


def test_cli_prints_one_url_line_serves_and_stops_on_interrupt(scene_dir):
    port = _free_port()
    env = dict(os.environ, GISSLIP_PROGRESS="0")
    proc = subprocess.Popen([*VIEW, str(scene_dir), "--port", str(port)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, preexec_fn=as_from_a_terminal)
    try:
        line = proc.stdout.readline().strip()
        assert line == f"viewer: http://127.0.0.1:{port}/"
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as resp:
            assert resp.status == 200 and b"<html" in resp.read(2000).lower()
        assert _interrupt(proc) == 0
        assert proc.stdout.read().strip() == ""  # exactly one line on stdout
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    with socket.socket() as s:
        # the port is free again for a viewer started anew (asyncio's servers set SO_REUSEADDR,
        # as this does: a connection the server closed first may sit in TIME_WAIT on the port)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", port))
        s.listen()


def _blocked_from_a_terminal() -> None:
    as_from_a_terminal()
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})


def test_cli_stops_on_interrupt_even_when_its_parent_had_the_signal_blocked(scene_dir):
    # A blocked signal mask is inherited across exec: a test process whose main thread had
    # SIGINT blocked (left so by a library) made `gisslip view` ignore Ctrl-C for good.
    port = _free_port()
    proc = subprocess.Popen([*VIEW, str(scene_dir), "--port", str(port)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=dict(os.environ, GISSLIP_PROGRESS="0"),
                            preexec_fn=_blocked_from_a_terminal)
    try:
        assert proc.stdout.readline().strip() == f"viewer: http://127.0.0.1:{port}/"
        assert _interrupt(proc) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_cli_warns_when_serving_beyond_loopback_without_a_token(capsys):
    """(Serving off loopback, with and without a token, is tested in test_viewer_access.py.)"""
    from gisslip.cli._viewer_server import warn_if_exposed

    warn_if_exposed("127.0.0.1")
    warn_if_exposed("0.0.0.0")  # a random token: no warning
    warn_if_exposed("127.0.0.1", False)
    assert capsys.readouterr().err == ""
    warn_if_exposed("0.0.0.0", False)
    err = capsys.readouterr().err
    assert "0.0.0.0" in err and "without a token" in err


def test_cli_per_browser_with_level_of_detail_builds_the_pyramid_in_the_cache_and_serves(scene_dir, tmp_path):
    port = _free_port()
    env = dict(os.environ, GISSLIP_PROGRESS="0", XDG_CACHE_HOME=str(tmp_path))
    proc = subprocess.Popen([*VIEW, str(scene_dir), "--port", str(port),
                             "--per-browser", "--lod", "on"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, preexec_fn=as_from_a_terminal)
    try:
        assert proc.stdout.readline().strip() == f"viewer: http://127.0.0.1:{port}/"
        # built in the cache folder before the URL was printed (a browser's session and its
        # tiles are tested in test_viewer_browser.py: viser waits for a browser's camera)
        assert len(list((tmp_path / "gisslip" / "viewer_tiles").glob("tiles-*/pyramid.json"))) == 1
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as resp:
            assert resp.status == 200
        assert _interrupt(proc) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.parametrize("flags, per_browser", [([], True), (["--per-browser"], True), (["--shared-gui"], False)])
def test_a_panel_per_browser_is_the_default_and_shared_gui_shares_one(flags, per_browser):
    from gisslip.cli import build_parser

    args = build_parser().parse_args(["view", "scene", *flags])
    assert args.per_browser is per_browser


def test_shared_gui_and_per_browser_together_is_a_usage_error(capsys):
    from gisslip.cli import build_parser

    with pytest.raises(SystemExit) as info:
        build_parser().parse_args(["view", "scene", "--shared-gui", "--per-browser"])
    assert info.value.code == 2 and "not allowed with argument" in capsys.readouterr().err
