"""The ``gisslip`` command line.

Each subcommand is one module in this package exposing ``NAME``, ``HELP``,
``add_arguments(parser)`` and ``run(args) -> int``; modules are discovered, so adding a
subcommand is adding a file. Exit codes: 0 success, 1 bad input or failed step (a
:class:`gisslip.errors.GisslipError`, printed on one line), 2 usage error, 130 interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import importlib
import os
import pkgutil
import signal
import sys
import threading
import warnings
from collections.abc import Sequence

EXIT_OK = 0
EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


def _commands() -> list:
    mods = []
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{__name__}.{info.name}")
        if hasattr(mod, "NAME") and hasattr(mod, "run"):
            mods.append(mod)
    return mods


def build_parser() -> argparse.ArgumentParser:
    from gisslip import __version__

    parser = argparse.ArgumentParser(
        prog="gisslip",
        description="Predict where a Mars rover will slip in sand, from thermal inertia.",
    )
    parser.add_argument("--version", action="version", version=f"gisslip {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for mod in _commands():
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"gisslip: warning: {message}", file=sys.stderr)


def _show_unraisable(unraisable) -> None:
    # e.g. rasterio's GDAL log callback failing to decode the bytes of a damaged file: one line, no traceback
    print(f"gisslip: warning: {unraisable.exc_value}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the gisslip command line and return its exit code.

    ``argv`` None (the process's own command line): the objects of the modules loaded to
    parse it, and at the end every object left, are kept from the garbage collector's passes
    (its full passes walk every object; at exit they took 0.5 s of a `gisslip run`; every
    output is closed by then and atexit handlers still run).
    """
    try:
        return _command(argv)
    finally:
        if argv is None:
            gc.freeze()


def _command(argv: Sequence[str] | None) -> int:
    from gisslip.errors import GisslipError

    args = build_parser().parse_args(argv)
    if argv is None:
        gc.freeze()
    warnings.showwarning = _show_warning
    sys.unraisablehook = _show_unraisable
    with _sigterm_unwinds():
        try:
            return int(args._run(args) or EXIT_OK)
        except GisslipError as exc:
            print(f"gisslip: error: {exc}", file=sys.stderr)
            return EXIT_ERROR
        except BrokenPipeError:  # the reader of our output went away (`| head`): nothing more to say
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - so the interpreter's final flush is quiet
            return EXIT_ERROR
        except OSError as exc:  # the file system refused a read or write (a folder in the way, permissions)
            where = exc.filename2 if getattr(exc, "filename2", None) else exc.filename
            print(f"gisslip: error: {where}: {exc.strerror or exc}", file=sys.stderr)
            return EXIT_ERROR
        except KeyboardInterrupt:
            print("gisslip: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED


#: The signals every command unwinds on (as KeyboardInterrupt).
_UNWINDING = {signal.SIGINT, signal.SIGTERM}


def _terminate(signum, frame):
    raise KeyboardInterrupt


@contextlib.contextmanager
def _sigterm_unwinds():
    """SIGTERM unwinds like Ctrl-C, so every writer removes its temporaries on the way out."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _terminate)
    # A blocked mask is inherited: a parent that spawned us from a thread with SIGINT and
    # SIGTERM blocked (multiprocessing's helpers block them) would make Ctrl-C and kill
    # pend forever. Ours unblocked, for this command only.
    mask = signal.pthread_sigmask(signal.SIG_UNBLOCK, _UNWINDING) if hasattr(signal, "pthread_sigmask") else None
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
        if mask is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
