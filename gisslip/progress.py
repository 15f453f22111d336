"""Progress for long work: one place, so every step looks the same and can be muted.

Three modes, from ``GISSLIP_PROGRESS``: ``bar`` (a tqdm bar; the default on a terminal),
``lines`` (the default without a terminal: log files and CI see a line when long work
passes each tenth, at most every few seconds and only once it has run
:data:`QUIET_SECONDS`, and one line when it ends) and ``0`` (nothing).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterable, Iterator
from typing import Any, TypeVar

from tqdm.auto import tqdm

T = TypeVar("T")

__all__ = ["progress", "bar", "progress_mode", "progress_enabled", "LineProgress", "QUIET_SECONDS"]

#: Work shorter than this prints no periodic line in ``lines`` mode.
QUIET_SECONDS = 10.0


def progress_mode() -> str:
    """``"bar"``, ``"lines"`` or ``"off"`` (see the module doc)."""
    flag = os.environ.get("GISSLIP_PROGRESS")
    if flag is None:
        return "bar" if sys.stderr.isatty() else "lines"
    flag = flag.strip().lower()
    if flag in ("0", "false", "no", "off", ""):
        return "off"
    return "lines" if flag == "lines" else "bar"


def progress_enabled() -> bool:
    """Whether any progress is shown."""
    return progress_mode() != "off"


class LineProgress:
    """A progress report as plain lines on stderr, for logs: the ``tqdm`` calls gisslip uses."""

    def __init__(self, *, desc: str, total: int | None, unit: str = "it", min_interval_s: float = 5.0,
                 quiet_s: float = QUIET_SECONDS, stream: Any = None):
        self.desc, self.total, self.unit = desc, total, unit
        self.n = 0
        self.min_interval_s, self.quiet_s = min_interval_s, quiet_s
        self.stream = stream if stream is not None else sys.stderr
        self.start = self._last = time.monotonic()
        self._next_tenth = 1
        self._closed = False

    def _print(self, text: str) -> None:
        print(f"{self.desc}: {text}", file=self.stream, flush=True)

    def update(self, n: int = 1) -> None:
        self.n += n
        now = time.monotonic()
        elapsed = now - self.start
        if elapsed < self.quiet_s or now - self._last < self.min_interval_s:
            return
        if self.total:
            tenth = int(10 * self.n / self.total)
            if tenth < self._next_tenth:
                return
            self._next_tenth = tenth + 1
            self._print(f"{100 * self.n / self.total:.0f}% ({self.n:,d} of {self.total:,d} {self.unit}), "
                        f"{elapsed:.0f} s")
        else:
            self._print(f"{self.n:,d} {self.unit}, {elapsed:.0f} s")
        self._last = now

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        elapsed = time.monotonic() - self.start
        if elapsed >= 1.0:
            self._print(f"done, {self.n:,d} {self.unit} in {elapsed:.1f} s")

    def __enter__(self) -> LineProgress:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _make(desc: str, total: int | None, unit: str) -> Any:
    mode = progress_mode()
    if mode == "lines":
        return LineProgress(desc=desc, total=total, unit=unit)
    return tqdm(desc=desc, total=total, unit=unit, disable=mode == "off", leave=False, dynamic_ncols=True)


def progress(iterable: Iterable[T], *, desc: str, total: int | None = None, unit: str = "it") -> Iterator[T]:
    """Wrap ``iterable`` with progress on stderr (a no-op when off)."""
    if total is None and hasattr(iterable, "__len__"):
        total = len(iterable)  # type: ignore[arg-type]
    report = _make(desc, total, unit)
    try:
        for item in iterable:
            yield item
            report.update(1)
    finally:
        report.close()


def bar(*, desc: str, total: int | None, unit: str = "it") -> Any:
    """A manual progress report (``update(n)``, ``close()``; use as a context manager)."""
    return _make(desc, total, unit)
