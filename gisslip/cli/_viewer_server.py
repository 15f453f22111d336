"""The viewer's server options and start-up lines, shared by ``gisslip view`` and ``gisslip demo``."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from gisslip.cli import _options as opt
from gisslip.net import LOOPBACK, is_loopback

DEFAULT_PORT = 8080


def add_server_arguments(parser: argparse.ArgumentParser) -> None:
    """``--host`` (resolved) and ``--port`` (0-65535) options: bad values are usage errors, exit 2."""
    parser.add_argument("--host", type=opt.host, default=LOOPBACK,
                        help=f"interface to bind (default {LOOPBACK}; the viewer has no authentication)")
    parser.add_argument("--port", type=opt.port, default=DEFAULT_PORT,
                        help=f"TCP port, 0-65535 (default {DEFAULT_PORT}; 0 picks a free one)")


def warn_if_exposed(host: str) -> None:
    if not is_loopback(host):
        print(f"gisslip: warning: serving the viewer on {host}: it has no authentication; anyone who can "
              f"reach this address and port can see the scene and use its controls", file=sys.stderr)


def announce(viewer: Any) -> None:
    """Print the viewer's URL, and a note when it listens on another port than the one asked for."""
    if viewer.port_note:
        print(f"gisslip: note: {viewer.port_note}", file=sys.stderr)
    print(f"viewer: {viewer.url}", flush=True)
