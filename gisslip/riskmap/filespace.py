"""A file's bytes moved without reading them: a range inserted at the front, or gaps collapsed out.

Linux file systems such as ext4 and XFS move whole file-system blocks by editing their
extent maps (``fallocate`` with ``FALLOC_FL_INSERT_RANGE`` / ``FALLOC_FL_COLLAPSE_RANGE``);
where a file system (or system) cannot, the bytes are copied once instead. Both paths give
the same file.
"""

from __future__ import annotations

import ctypes
import errno
import os
import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np

__all__ = ["fs_block", "insert_front", "squeeze"]

_FALLOC_FL_COLLAPSE_RANGE = 0x08
_FALLOC_FL_INSERT_RANGE = 0x20
# errno values meaning "this file system cannot do that here", not a failure of the file
_UNSUPPORTED = (errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS, errno.EPERM, errno.ENODEV)


def fs_block(path: Path) -> int:
    """The file-system block size at ``path`` (what ranges must be whole multiples of)."""
    try:
        return max(512, os.statvfs(path).f_bsize)
    except (OSError, AttributeError):  # no statvfs (Windows)
        return 4096


def _fallocate(fd: int, mode: int, offset: int, length: int, path: Path) -> bool:
    """``fallocate(fd, mode, offset, length)``; False where the system or file system cannot."""
    try:
        fallocate = ctypes.CDLL(None, use_errno=True).fallocate
    except (OSError, AttributeError):  # not Linux
        return False
    fallocate.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int64, ctypes.c_int64]
    if fallocate(fd, mode, offset, length) == 0:
        return True
    code = ctypes.get_errno()
    if code in _UNSUPPORTED:
        return False
    raise OSError(code, os.strerror(code), str(path))


def insert_front(path: Path, size: int, *, in_place: bool = True) -> None:
    """Put ``size`` zero bytes (whole file-system blocks) before the content of ``path``."""
    if size == 0:
        return
    with open(path, "r+b") as fh:
        if in_place and os.fstat(fh.fileno()).st_size > 0 and _fallocate(
                fh.fileno(), _FALLOC_FL_INSERT_RANGE, 0, size, path):
            return
    moved = path.with_name(path.name + ".data")
    os.replace(path, moved)
    try:
        with open(moved, "rb") as src, open(path, "wb") as dst:
            dst.truncate(size)
            dst.seek(size)
            shutil.copyfileobj(src, dst, 16 << 20)
    finally:
        moved.unlink(missing_ok=True)


def squeeze(path: Path, starts: Sequence[int], used: Sequence[int], *, in_place: bool = True) -> np.ndarray:
    """Close the gaps between regions of ``path``: region ``i`` holds ``used[i]`` bytes from
    ``starts[i]`` (ascending, whole file-system blocks) up to the next region. Each region
    then follows the one before it, rounded up to a whole block (the rest of which reads as
    zeros), and the file ends with the last region's bytes. Returns the regions' new starts.
    """
    path = Path(path)
    block = fs_block(path)
    starts_in, used_in = np.asarray(starts, np.int64), np.asarray(used, np.int64)
    kept = -(-used_in // block) * block
    new = np.concatenate([[0], np.cumsum(kept)[:-1]]).astype(np.int64)
    if starts_in.size == 0:
        os.truncate(path, 0)
        return new
    if in_place and _collapse_gaps(path, starts_in, kept):
        os.truncate(path, int(new[-1] + used_in[-1]))
        return new
    moved = path.with_name(path.name + ".gaps")
    os.replace(path, moved)
    try:
        with open(moved, "rb") as src, open(path, "wb") as dst:
            for at, to, n in zip(starts_in.tolist(), new.tolist(), used_in.tolist(), strict=True):
                src.seek(at)
                dst.seek(to)
                dst.write(src.read(n))
    finally:
        moved.unlink(missing_ok=True)
    return new


def _collapse_gaps(path: Path, starts: np.ndarray, kept: np.ndarray) -> bool:
    """Collapse each gap in place, the last first (so the earlier offsets hold); False if the
    file system cannot (then nothing has moved: the first attempt is the last gap)."""
    ends = np.append(starts[1:], 0)
    with open(path, "r+b") as fh:
        # a collapse may not reach the end of the file: make it end past the last region's start
        size = max(os.fstat(fh.fileno()).st_size, int(starts[-1] + kept[-1]) + fs_block(path))
        os.truncate(fh.fileno(), size)
        first = True
        for i in range(starts.size - 2, -1, -1):  # the last region's tail is cut by the truncate
            gap_at, gap = int(starts[i] + kept[i]), int(ends[i] - starts[i] - kept[i])
            if gap <= 0:
                continue
            if not _fallocate(fh.fileno(), _FALLOC_FL_COLLAPSE_RANGE, gap_at, gap, path):
                if first:
                    return False
                raise OSError(errno.EIO, "the file system stopped collapsing ranges part way", str(path))
            first = False
    return True
