"""Atomic file writes: one place for 'write beside, fsync, rename', and for the temporaries
that writing beside leaves when a process is killed.

Every temporary of a target ``NAME`` is named ``.NAME.<random>.<pid>.<kind>`` (``kind`` is
``part.tif``, ``blocks.tif``, ``ov4.tif``, ``vrt``, ...), in the target's folder. The pid
tells a later writer of the same target whether the temporary is stale: its process no
longer runs (or it is older than a day), so a SIGKILL leaves files that the next run to the
same output removes.
"""

from __future__ import annotations

import contextlib
import glob as _glob
import os
import re
import secrets
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

__all__ = ["atomic_path", "write_text_atomic", "temporary_stem", "clean_stale_temporaries", "STALE_AGE_S"]

#: A temporary whose process still runs is left alone unless it is older than this, seconds.
STALE_AGE_S = 24 * 3600.0


def temporary_stem(target: str | os.PathLike[str]) -> Path:
    """A fresh ``.NAME.<random>.<pid>`` path beside ``target``: add ``.<kind>`` to name a temporary.

    >>> temporary_stem("/tmp/map.tif").name.startswith(".map.tif.")
    True
    """
    target = Path(target)
    return target.with_name(f".{target.name}.{secrets.token_hex(4)}.{os.getpid()}")


def _temporary_pattern(target: Path) -> re.Pattern[str]:
    return re.compile(rf"^\.{re.escape(target.name)}\.[A-Za-z0-9_]+\.(\d+)\.[A-Za-z0-9_.-]+$")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def clean_stale_temporaries(target: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporaries of ``target`` that killed writers left; return them.

    A temporary is ``.NAME.<random>.<pid>.<kind>`` (with the side files SQLite and GDAL keep
    beside it, such as ``-journal``). It is removed when its process no longer runs, or when
    it is older than :data:`STALE_AGE_S`; a live writer's temporary is left alone.
    """
    target = Path(target)
    if not target.parent.is_dir():
        return []
    pattern = _temporary_pattern(target)
    removed = []
    now = time.time()
    for path in target.parent.glob(f".{_glob.escape(target.name)}.*"):
        m = pattern.match(path.name)
        if not m:
            continue
        pid = int(m.group(1))
        try:
            age = now - path.lstat().st_mtime
        except FileNotFoundError:
            continue
        if pid == os.getpid() or (_alive(pid) and age < STALE_AGE_S):
            continue
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
            removed.append(path)
    return removed


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike[str], suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it onto ``target`` on success.

    The temporary file lives in the target's folder (so the rename is atomic on one file
    system) and is removed if the block raises. An existing ``target`` is untouched until
    the rename, so a failure or a kill never leaves a half-written file in its place; what a
    kill leaves is removed by the next write of the same target
    (:func:`clean_stale_temporaries`). ``suffix`` replaces ``.part<target suffix>``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_path(d / "a.txt") as tmp:
    ...     _ = tmp.write_text("hello")
    >>> (d / "a.txt").read_text()
    'hello'
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_temporaries(target)
    kind = suffix.lstrip(".") if suffix is not None else "part" + target.suffix  # GDAL wants the real extension
    fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=f".{os.getpid()}.{kind}", dir=target.parent)
    os.close(fd)
    tmp = Path(name)
    tmp.unlink()  # writers such as GDAL want to create the file themselves
    try:
        yield tmp
        if tmp.exists():
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
        os.replace(tmp, target)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_text_atomic(target: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` to ``target`` atomically and return the path."""
    with atomic_path(target) as tmp:
        tmp.write_text(text)
    return Path(target)
