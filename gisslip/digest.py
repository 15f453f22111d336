"""SHA-256 digests of files, each file read once while it stays unchanged.

A run hashes the same files for several purposes (its steps' cache keys, the GeoPackage's
provenance, the STAC checksums); at a HiRISE scene's size each pass over the products is
tens of seconds. :class:`FileDigests` remembers a digest by the file's identity (device,
inode, size, modification and change times in nanoseconds), as git's index does: any write,
even in place at the same size with the modification time put back, moves the change time,
which no user call can set. Like git's "racy" rule, a digest taken within :data:`RACY_NS` of
the file's last change is used once and not remembered: a write in the same clock tick would
not move the change time.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import time
from collections.abc import Iterator
from pathlib import Path

from gisslip._atomic import write_text_atomic

__all__ = ["FileDigests", "RACY_NS", "RUN_STORE"]

#: A digest is remembered only when the file was last changed this long before it was read
#: (the file system's clock ticks are milliseconds; its times come from the same clock as ours).
RACY_NS = 500_000_000
#: Where a run folder keeps its digests (beside the export's keys, under the run's ``cache/``).
RUN_STORE = "cache/digests.json"
_STORE_VERSION = 1


def _identity(st: os.stat_result) -> list[int]:
    return [st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns]


class FileDigests:
    """SHA-256 of files, remembered by each file's identity.

    Parameters
    ----------
    store : path-like, optional
        A JSON file to load the digests from and :meth:`save` them to, so that a later
        process reads only the files that changed. Without it they live as long as the object.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> path = Path(tempfile.mkdtemp()) / "a.bin"
    >>> _ = path.write_bytes(b"mars")
    >>> digests = FileDigests()
    >>> digests.hexdigest(path) == hashlib.sha256(b"mars").hexdigest()
    True
    >>> digests.bytes_read
    4
    """

    def __init__(self, store: str | os.PathLike[str] | None = None) -> None:
        self.store = Path(store) if store is not None else None
        self.bytes_read = 0
        self._known: dict[str, tuple[list[int], str]] = self._load()
        self._changed = False

    @classmethod
    def of_run(cls, run_dir: str | os.PathLike[str]) -> FileDigests:
        """The digests a run folder keeps (:data:`RUN_STORE`)."""
        return cls(Path(run_dir) / RUN_STORE)

    @classmethod
    @contextlib.contextmanager
    def kept(cls, run_dir: str | os.PathLike[str], given: FileDigests | None = None) -> Iterator[FileDigests]:
        """``given`` (a caller's digests, the caller's to keep), or else the run folder's
        (:meth:`of_run`), saved when the block ends without an error."""
        if given is not None:
            yield given
            return
        digests = cls.of_run(run_dir)
        yield digests
        digests.save()

    def hexdigest(self, path: str | os.PathLike[str], *, chunk: int = 1 << 20) -> str:
        """The hex SHA-256 of a file's bytes, read only when the file is not known unchanged."""
        key = os.path.abspath(path)
        identity = _identity(os.stat(key))
        known = self._known.get(key)
        if known is not None and known[0] == identity:
            return known[1]
        started = time.time_ns()
        h = hashlib.sha256()
        with open(key, "rb") as fh:
            for block in iter(lambda: fh.read(chunk), b""):
                h.update(block)
                self.bytes_read += len(block)
        digest = h.hexdigest()
        if identity[4] < started - RACY_NS and _identity(os.stat(key)) == identity:
            self._known[key] = (identity, digest)
            self._changed = True
        return digest

    def save(self) -> None:
        """Write the digests of the files that still exist to the store, atomically. A cache:
        a failure to write it (a full disk, a read-only folder) is no error."""
        if self.store is None or not self._changed:
            return
        kept = {}
        for key, (identity, digest) in self._known.items():
            with contextlib.suppress(OSError):
                if _identity(os.stat(key)) == identity:
                    kept[key] = [identity, digest]
        text = json.dumps({"version": _STORE_VERSION, "files": kept}, sort_keys=True) + "\n"
        with contextlib.suppress(Exception):  # noqa: BLE001 - losing a cache is never worth failing a run
            self.store.parent.mkdir(parents=True, exist_ok=True)
            write_text_atomic(self.store, text)
            self._changed = False

    def _load(self) -> dict[str, tuple[list[int], str]]:
        if self.store is None:
            return {}
        try:
            doc = json.loads(self.store.read_text())
            files = doc["files"] if doc.get("version") == _STORE_VERSION else {}
            return {str(k): ([int(x) for x in v[0]], str(v[1])) for k, v in files.items()}
        except (OSError, ValueError, TypeError, KeyError, IndexError, AttributeError):
            return {}  # none yet, or not ours to trust: every file is read
