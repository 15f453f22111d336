"""Size caps of the user files gisslip reads whole into memory.

A model JSON, a run index, a scene manifest or a CSV table bigger than its cap is refused
with an :class:`~gisslip.errors.InputError` naming the file, its size and the cap, before a
byte is read, instead of reading gigabytes (a wrong file, or a hostile one). Rasters and
GeoPackages are read by window and have no cap.

============================  ==========
file                          cap
============================  ==========
model JSON                    16 MiB
``run.json``                  16 MiB
``scene.toml``                1 MiB
CSV table (poses, drives,     1 GiB
GTS series, REMS daily,
training table, path)
============================  ==========
"""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any

from gisslip.errors import InputError, SchemaError

__all__ = ["MODEL_JSON_MAX", "RUN_INDEX_MAX", "SCENE_MANIFEST_MAX", "CSV_TABLE_MAX", "check_size", "read_text_capped",
           "read_csv_capped"]

MiB = 1 << 20
MODEL_JSON_MAX = 16 * MiB
RUN_INDEX_MAX = 16 * MiB
SCENE_MANIFEST_MAX = 1 * MiB
CSV_TABLE_MAX = 1024 * MiB


def _human(n: int) -> str:
    return f"{n / MiB:,.1f} MiB" if n >= MiB else f"{n:,d} bytes"


def check_size(path: str | os.PathLike[str], limit: int, what: str) -> Path:
    """Raise :class:`~gisslip.errors.InputError` if the file at ``path`` is larger than ``limit`` bytes.

    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "m.json"; _ = p.write_text("{}" + " " * 100)
    >>> check_size(p, 10, "model JSON")  # doctest: +IGNORE_EXCEPTION_DETAIL
    Traceback (most recent call last):
    gisslip.errors.InputError: .../m.json: expected a model JSON of at most 10 bytes, found 102 bytes
    """
    path = Path(path)
    try:
        size = path.stat().st_size
    except OSError:
        return path  # a missing file is the reader's error, with its own words
    if size > limit:
        raise InputError(f"expected a {what} of at most {_human(limit)}, found {_human(size)}", source=path)
    return path


def read_text_capped(path: str | os.PathLike[str], limit: int, what: str) -> str:
    """The UTF-8 text of a regular file no larger than ``limit`` bytes (see :func:`check_size`).

    At most ``limit + 1`` bytes are read, so a file that grows, or a device or pipe that
    reports no size, cannot make it read more.
    """
    path = check_size(path, limit, what)
    if path.exists() and not path.is_file():
        raise InputError(f"expected a {what} file, found a folder, device or pipe", source=path)
    with open(path, "rb") as fh:
        data = fh.read(limit + 1)
    if len(data) > limit:
        raise InputError(f"expected a {what} of at most {_human(limit)}, found more", source=path)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SchemaError(f"expected a UTF-8 text {what}, found binary (not UTF-8) content ({exc.reason} at byte "
                         f"{exc.start})", source=path) from None


def read_csv_capped(path: str | os.PathLike[str], what: str = "CSV table", **kwargs: Any) -> Any:
    """A CSV table (pandas) no larger than :data:`CSV_TABLE_MAX`; a file pandas cannot parse is an
    :class:`~gisslip.errors.InputError` naming it (``kwargs`` go to ``pandas.read_csv``)."""
    import pandas as pd

    path = check_size(path, CSV_TABLE_MAX, what)
    try:
        return pd.read_csv(path, **kwargs)
    except FileNotFoundError:
        raise InputError("no such file", source=path) from None
    except (ValueError, OSError, EOFError, csv.Error) as exc:  # pandas' parse errors are ValueErrors;
        raise InputError(f"cannot read as CSV ({exc})", source=path) from None  # a bad gzip an OSError
