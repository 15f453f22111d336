"""Atomic files and the SQLite connection the export writes through."""

from __future__ import annotations

import contextlib
import glob as _glob
import os
import sqlite3
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

from gisslip._atomic import atomic_path
from gisslip.errors import GisslipError
from gisslip.layer import Layer
from gisslip.overwrite import input_file, refuse_overwrite


def fsync_dir(folder: Path) -> None:
    """fsync a folder, so that a rename in it is durable (where the file system allows)."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def atomic(target: str | os.PathLike[str]) -> Iterator[Path]:
    """:func:`gisslip._atomic.atomic_path`, removing the side files SQLite and GDAL keep beside the temporary."""
    target = Path(target)
    with atomic_path(target) as tmp:
        try:
            yield tmp
        finally:
            for side in tmp.parent.glob(_glob.escape(tmp.name) + "?*"):  # -journal, .partial_tiles.db
                with contextlib.suppress(FileNotFoundError):
                    side.unlink()
    fsync_dir(target.parent)


@contextlib.contextmanager
def sqlite(path: Path) -> Iterator[sqlite3.Connection]:
    """A connection to the export's temporary file, committed on leaving the block.

    No fsync at each commit and the rollback journal in memory: the temporary is removed on
    any failure and fsynced as a whole before its rename (:func:`atomic`), so a crash in
    between can only lose a file nobody reads. Neither setting is stored in the file.
    """
    con = sqlite3.connect(path)
    con.execute("PRAGMA synchronous = OFF")
    con.execute("PRAGMA journal_mode = MEMORY")
    try:
        with con:
            yield con
    finally:
        con.close()


def check_integrity(path: Path) -> None:
    """SQLite's integrity and foreign key checks of a written file."""
    with sqlite(path) as con:
        result = con.execute("PRAGMA integrity_check").fetchall()
        if result != [("ok",)]:
            raise GisslipError(f"{path}: SQLite integrity check failed: {result[:5]}")
        bad = con.execute("PRAGMA foreign_key_check").fetchall()
        if bad:
            raise GisslipError(f"{path}: foreign key check failed: {bad[:5]}")


def refuse_side_outputs(layers: Mapping[str, Layer], targets: Sequence[Path]) -> None:
    """Refuse side-output targets that are an input of the layers (before anything is written)."""
    refuse_overwrite(targets, {f"layer {name}": input_file(layer) for name, layer in layers.items()})
