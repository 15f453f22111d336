"""Atomic file writes: one place for 'write beside, fsync, rename', and for the temporaries
that writing beside leaves when a process is killed.

Every temporary of a target ``NAME`` is named ``.NAME.<random>.<pid>.<kind>`` (``kind`` is
``part.tif``, ``part.gpkg``, ``blocks.tif``, ``ov4.tiles``, ``b000012.tiles``, ...), in the
target's folder. The pid tells a later writer of the same target whether the temporary is
stale: its process no longer runs (or it is older than a day), so a SIGKILL leaves files that
the next run to the same output removes.
"""

from __future__ import annotations

import contextlib
import errno
import glob as _glob
import os
import re
import secrets
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from gisslip.errors import DiskFullError

__all__ = ["atomic_path", "write_text_atomic", "temporary_stem", "clean_stale_temporaries", "STALE_AGE_S",
           "is_disk_full", "reporting_disk_full", "process_started"]

#: A temporary whose process still runs is left alone unless it is older than this, seconds.
STALE_AGE_S = 24 * 3600.0
#: A file system with less room than this for a non-root writer, bytes, counts as full when a
#: write into it failed (GDAL and SQLite say so in words of their own, or not at all).
FULL_BELOW_BYTES = 1 << 20
#: How GDAL, SQLite and libtiff say that the disk is full.
_FULL_WORDS = ("no space left on device", "database or disk is full", "disk quota exceeded", "disk full")


def is_disk_full(exc: BaseException, folder: str | os.PathLike[str]) -> bool:
    """Did writing into ``folder`` fail because its file system is full? An ``ENOSPC`` or
    ``EDQUOT`` anywhere in the exception's chain, a library's words for it, or (for the
    libraries that say neither) less than :data:`FULL_BELOW_BYTES` left there now, before
    the temporaries are removed."""
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EDQUOT):
            return True
        if any(w in str(e).lower() for w in _FULL_WORDS):
            return True
        e = e.__cause__ or e.__context__
    try:
        st = os.statvfs(folder)
    except OSError:
        return False
    return st.f_bavail * st.f_frsize < FULL_BELOW_BYTES


@contextlib.contextmanager
def reporting_disk_full(target: str | os.PathLike[str]) -> Iterator[None]:
    """Turn a failure of the block that a full file system caused into one
    :class:`gisslip.errors.DiskFullError` naming ``target``."""
    try:
        yield
    except Exception as exc:
        if isinstance(exc, DiskFullError) or not is_disk_full(exc, Path(target).parent):
            raise
        raise DiskFullError(target) from exc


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
    except (ProcessLookupError, OverflowError):  # no such process (or no such pid at all)
        return False
    except PermissionError:  # another user's process
        return True
    return True


def process_started(pid: int) -> float | None:
    """When process ``pid`` started (epoch seconds; Linux ``/proc``), None where unknown."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        boot = next(float(ln.split()[1]) for ln in Path("/proc/stat").read_text().splitlines()
                    if ln.startswith("btime"))
        ticks = float(stat.rsplit(")", 1)[1].split()[19])  # field 22: start time, clock ticks after boot
        return boot + ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, StopIteration):
        return None


def _writer_alive(pid: int, mtime: float) -> bool:
    """Is the process that wrote a temporary last modified at ``mtime`` still running?

    A pid is reused: a process (this one included, in a container that restarts its program
    under the same pid) that started after the file was last written is not its writer.
    """
    if pid != os.getpid() and not _alive(pid):
        return False
    started = process_started(pid)
    return started is None or started <= mtime + 1.0


def clean_stale_temporaries(target: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporaries of ``target`` that killed writers left; return them.

    A temporary is ``.NAME.<random>.<pid>.<kind>`` (with the side files SQLite and GDAL keep
    beside it, such as ``-journal``). It is removed when its process no longer runs (or its pid
    now belongs to a process started after the file was written), or when it is older than
    :data:`STALE_AGE_S`; a live writer's temporary is left alone. Writers on other hosts
    sharing the folder are not seen: give each host its own output folder.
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
            mtime = path.lstat().st_mtime
        except FileNotFoundError:
            continue
        if _writer_alive(pid, mtime) and now - mtime < STALE_AGE_S:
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
    (:func:`clean_stale_temporaries`). ``suffix`` replaces ``.part<target suffix>``. A
    failure that a full file system caused is :class:`gisslip.errors.DiskFullError`.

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
    with reporting_disk_full(target):  # no room for even an empty file (or no inode left)
        fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=f".{os.getpid()}.{kind}", dir=target.parent)
    os.close(fd)
    tmp = Path(name)
    tmp.unlink()  # writers such as GDAL want to create the file themselves
    try:
        with reporting_disk_full(target):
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
