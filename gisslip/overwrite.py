"""Outputs never replace inputs: one check every command and public writer makes first.

Two paths name the same file when their resolved real paths are equal (symbolic links
followed) or when both exist with the same (device, inode) (hard links). A writer that
would replace one of its inputs raises :class:`OverwriteError` before it writes anything,
so the input stays byte-identical.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path

from gisslip.errors import InputError

__all__ = ["OverwriteError", "refuse_overwrite", "same_file", "input_file", "key_file"]

PathLike = str | os.PathLike[str]


class OverwriteError(InputError):
    """An output path names one of the inputs (itself, through a link, or a hard link to it)."""


def input_file(source: object) -> object:
    """The user's file behind an input: a path as it is; a layer's file (a warped layer's
    source, not its view in the cache); anything else unchanged (skipped by the check)."""
    return getattr(source, "source_path", None) or getattr(source, "path", None) or source


def key_file(source: object) -> object:
    """The file whose bytes stand for an input in a content key or a provenance hash: a layer
    clipped to a scene (``clip_bounds`` set) is its view, a small VRT named by its source's
    path, size and time and by the window, so a 2.6 GB mosaic tile is not read whole to key
    the part under the scene; anything else is :func:`input_file`."""
    if getattr(source, "clip_bounds", None) is not None:
        return getattr(source, "path", source)
    return input_file(source)


def _identity(path: Path) -> tuple[str, tuple[int, int] | None]:
    real = os.path.realpath(path)
    try:
        st = os.stat(real)
    except OSError:
        return real, None
    return real, (st.st_dev, st.st_ino)


def same_file(a: PathLike, b: PathLike) -> bool:
    """True when ``a`` and ``b`` name one file (same real path, or same device and inode).

    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp()); (d / "a").write_text("x"); (d / "b").symlink_to(d / "a")
    1
    >>> same_file(d / "a", d / "b"), same_file(d / "a", d / "c")
    (True, False)
    """
    ra, ia = _identity(Path(a))
    rb, ib = _identity(Path(b))
    return ra == rb or (ia is not None and ia == ib)


def _named(inputs: Mapping[str, PathLike | None] | Iterable[PathLike | None]) -> list[tuple[str, Path]]:
    items = inputs.items() if isinstance(inputs, Mapping) else ((None, p) for p in inputs)
    out = []
    for role, path in items:
        if isinstance(path, (str, os.PathLike)) and str(path):
            out.append((role or "input", Path(path)))
    return out


def refuse_overwrite(outputs: Iterable[PathLike], inputs: Mapping[str, PathLike | None] | Iterable[PathLike | None],
                     ) -> None:
    """Raise :class:`OverwriteError` if an output names one of the inputs.

    ``inputs`` maps a role (``"--dtm"``, ``"layer dtm"``) to a path, or is a list of paths;
    entries that are not paths (a layer object, None) are skipped. Inputs that are folders
    are compared as folders: an output file inside an input folder is allowed.

    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp()); _ = (d / "dtm.tif").write_bytes(b"x")
    >>> refuse_overwrite([d / "dtm.tif"], {"--dtm": d / "dtm.tif"})  # doctest: +IGNORE_EXCEPTION_DETAIL
    Traceback (most recent call last):
    gisslip.overwrite.OverwriteError: /tmp/.../dtm.tif: output is the --dtm input /tmp/.../dtm.tif ...
    """
    named = [(role, path, _identity(path)) for role, path in _named(inputs)]
    for out in outputs:
        out = Path(out)
        real, ino = _identity(out)
        for role, path, (in_real, in_ino) in named:
            if real == in_real or (ino is not None and ino == in_ino):
                how = "" if str(out) == str(path) else " (the same file through a link)"
                raise OverwriteError(f"output is the {role} input {path}{how}; writing it would destroy the "
                                     "input; choose another output path", source=out)
