"""One writer per run folder: a lock file that the kernel lets go of when its holder dies.

``gisslip run``, ``gisslip export RUN_DIR`` and ``gisslip riskmap -o RUN_DIR/...`` hold the
folder's :func:`writer_lock` while they write; a second writer refuses at once, naming the
holder's pid and command (or, with ``wait``, waits for it). Readers (:func:`reader_lock`,
taken by :meth:`gisslip.run.Run.open`) wait for a writer to finish, so that nobody reads a
run half rewritten.

The lock is ``flock(2)`` on ``DIR/.gisslip.lock``: a killed holder's lock is released with
its process, so a lock never goes stale, whatever the file still says. The file holds the
holder's pid, its start time and its command, to name it to the next comer and to let the
holder's own nested calls (the chain's export step) pass; a writer removes it as it leaves
(and a folder it made and left empty), and a lock taken on a file so removed is dropped. ``flock`` does not reach across
NFS hosts: give each host its own run folder.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from gisslip._atomic import process_started
from gisslip.errors import GisslipError

__all__ = ["LOCK_NAME", "RunFolderBusy", "writer_lock", "reader_lock", "holder"]

#: The lock file of a run folder.
LOCK_NAME = ".gisslip.lock"
#: How often a waiting writer or reader tries again, seconds.
POLL_S = 0.2


class RunFolderBusy(GisslipError):
    """Another process is writing the run folder."""


def _identity() -> str:
    """This process as the lock file names it: pid and start time (a pid alone is reused)."""
    return f"{os.getpid()}:{process_started(os.getpid())}"


def holder(run_dir: str | os.PathLike[str]) -> dict[str, str] | None:
    """What the lock file says of its holder (``pid``, ``since``, ``command``), or None."""
    try:
        text = (Path(run_dir) / LOCK_NAME).read_text()
    except OSError:
        return None
    lines = text.splitlines()
    if len(lines) < 3:
        return None
    return {"id": lines[0], "pid": lines[0].split(":")[0], "since": lines[1], "command": lines[2]}


def _busy_message(run_dir: Path, who: dict[str, str] | None, action: str) -> str:
    if who is None:
        return f"another gisslip process is writing this run folder; {action}"
    return (f"gisslip process {who['pid']} ({who['command']}, since {who['since']}) is writing this run folder; "
            f"{action}")


def _open_lock(path: Path, mode: int) -> int | None:
    """A descriptor of the lock file (created for a writer; None: a reader finds none)."""
    nofollow = getattr(os, "O_NOFOLLOW", 0)
    if mode == fcntl.LOCK_EX:
        return os.open(path, os.O_RDWR | os.O_CREAT | nofollow, 0o644)
    try:
        return os.open(path, os.O_RDONLY | nofollow)
    except FileNotFoundError:
        return None


def _is_current(fd: int, path: Path) -> bool:
    """Is the locked file still the one at ``path``? A leaving writer removes it, so a lock
    taken on the removed file locks nothing."""
    try:
        st, now = os.fstat(fd), os.stat(path, follow_symlinks=False)
    except FileNotFoundError:
        return False
    return (st.st_dev, st.st_ino) == (now.st_dev, now.st_ino)


@contextlib.contextmanager
def _locked(run_dir: Path, mode: int, wait_s: float, action: str) -> Iterator[int | None]:
    """Hold ``flock(mode)`` on the folder's lock file; yields its descriptor, or None when
    this process holds the writer lock already (a nested call) or, for a reader, when the
    folder has no lock file (no writer at work: nothing is created in a folder only read)."""
    path = run_dir / LOCK_NAME
    deadline = time.monotonic() + wait_s
    while True:
        fd = _open_lock(path, mode)
        if fd is None:
            yield None
            return
        try:
            fcntl.flock(fd, mode | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            who = holder(run_dir)
            if who is not None and who["id"] == _identity():
                yield None  # the writer is this process: its own steps pass
                return
            if time.monotonic() >= deadline:
                raise RunFolderBusy(f"{run_dir}: {_busy_message(run_dir, who, action)}") from None
            time.sleep(POLL_S)
            continue
        if _is_current(fd, path):
            break
        os.close(fd)  # taken on a file its writer removed as it left: try the new one
    try:
        yield fd
    finally:
        os.close(fd)  # releases the lock


def _note(fd: int, text: str) -> None:
    os.ftruncate(fd, 0)
    os.pwrite(fd, text.encode(), 0)


@contextlib.contextmanager
def writer_lock(run_dir: str | os.PathLike[str], *, wait_s: float = 0.0) -> Iterator[None]:
    """Be the one writer of ``run_dir`` for the block (nested in the holder: a no-op).

    Refuses with :class:`RunFolderBusy` naming the holder when another process writes the
    folder, after waiting up to ``wait_s`` seconds for it.
    """
    run_dir = Path(run_dir)
    made = not run_dir.exists()
    run_dir.mkdir(parents=True, exist_ok=True)
    try:
        with _locked(run_dir, fcntl.LOCK_EX, wait_s, "wait for it to finish (or stop it), then run again") as fd:
            if fd is None:
                yield
                return
            command = " ".join(["gisslip", *sys.argv[1:2]])
            _note(fd, f"{_identity()}\n{time.strftime('%Y-%m-%dT%H:%M:%S')}\n{command}\n")
            try:
                yield
            finally:
                # removed while still held: the next writer's lock on the old file is refused
                # by its check (_is_current), so no two ever hold one
                with contextlib.suppress(OSError):
                    (run_dir / LOCK_NAME).unlink()
    finally:
        if made:  # a writer that wrote nothing leaves no folder behind
            with contextlib.suppress(OSError):
                run_dir.rmdir()


@contextlib.contextmanager
def reader_lock(run_dir: str | os.PathLike[str], *, wait_s: float = 600.0) -> Iterator[None]:
    """Read ``run_dir`` with no writer at work: waits up to ``wait_s`` seconds for one to
    finish (then :class:`RunFolderBusy`). The holder's own reads pass."""
    with _locked(Path(run_dir), fcntl.LOCK_SH, wait_s, "try again when it has finished"):
        yield
