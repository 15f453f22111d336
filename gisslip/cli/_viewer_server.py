"""The viewer's server options and start-up lines, shared by ``gisslip view`` and ``gisslip demo``."""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

from gisslip.cli import _options as opt
from gisslip.net import LOOPBACK, is_loopback

DEFAULT_PORT = 8080
#: Environment variable read for the token when ``--token`` is not given (``ps`` shows arguments).
TOKEN_ENV = "GISSLIP_VIEWER_TOKEN"


def _token(text: str) -> str:
    from gisslip.errors import InputError
    from gisslip.viewer.access import check_token

    try:
        return check_token(text)
    except InputError as exc:
        raise argparse.ArgumentTypeError(exc.reason) from None


def add_server_arguments(parser: argparse.ArgumentParser) -> None:
    """``--host`` (resolved), ``--port`` (0-65535), ``--token TOKEN`` / ``--no-token``: bad values
    are usage errors, exit 2."""
    parser.add_argument("--host", type=opt.host, default=LOOPBACK,
                        help=f"interface to bind (default {LOOPBACK}); off loopback the viewer serves only "
                             f"with its token, printed in its URL")
    parser.add_argument("--port", type=opt.port, default=DEFAULT_PORT,
                        help=f"TCP port, 0-65535 (default {DEFAULT_PORT}; 0 picks a free one)")
    token = parser.add_mutually_exclusive_group()
    token.add_argument("--token", type=_token, default=None, metavar="TOKEN",
                       help=f"the token every request must carry (letters, digits, -._~; default: ${TOKEN_ENV}, "
                            f"else a random one off loopback, none on loopback)")
    token.add_argument("--no-token", dest="token", action="store_false",
                       help="serve off loopback without a token (anyone who can reach the address)")


def server_token(args: argparse.Namespace) -> str | bool | None:
    """The ``token`` argument of :class:`~gisslip.viewer.Viewer` from the options and the environment.

    Raises :class:`~gisslip.errors.InputError` for a bad ``$GISSLIP_VIEWER_TOKEN``.
    """
    if args.token is None and os.environ.get(TOKEN_ENV):
        from gisslip.viewer.access import check_token

        return check_token(os.environ[TOKEN_ENV], source=TOKEN_ENV)
    return args.token


def warn_if_exposed(host: str, token: str | bool | None = None) -> None:
    """A warning when the viewer serves beyond loopback without a token (``--no-token``)."""
    if not is_loopback(host) and token is False:
        print(f"gisslip: warning: serving the viewer on {host} without a token (--no-token): anyone who can "
              f"reach this address and port can see the scene and use its controls", file=sys.stderr)


def announce(viewer: Any) -> None:
    """Print the viewer's URL (with its token, if any), and a note when it listens on another
    port than the one asked for."""
    if viewer.port_note:
        print(f"gisslip: note: {viewer.port_note}", file=sys.stderr)
    print(f"viewer: {viewer.url}", flush=True)
