"""Progress bars for long work: one place, so every step looks the same and can be muted."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable, Iterator
from typing import TypeVar

from tqdm.auto import tqdm

T = TypeVar("T")


def progress_enabled() -> bool:
    """Progress shows on an interactive stderr unless ``GISSLIP_PROGRESS=0``."""
    flag = os.environ.get("GISSLIP_PROGRESS")
    if flag is not None:
        return flag not in ("0", "false", "no", "")
    return sys.stderr.isatty()


def progress(iterable: Iterable[T], *, desc: str, total: int | None = None, unit: str = "it") -> Iterator[T]:
    """Wrap ``iterable`` in a progress bar on stderr (a no-op when disabled)."""
    return iter(tqdm(iterable, desc=desc, total=total, unit=unit, disable=not progress_enabled(),
                     leave=False, dynamic_ncols=True))


def bar(*, desc: str, total: int | None, unit: str = "it") -> tqdm:
    """A manual progress bar (``update(n)``; use as a context manager)."""
    return tqdm(desc=desc, total=total, unit=unit, disable=not progress_enabled(), leave=False,
                dynamic_ncols=True)
