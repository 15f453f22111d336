"""``gisslip run SCENE -o RUN --watch``: update a run as a scene's new products arrive.

The watcher polls the scene's folders (the scene folder, the folders of its layer files
outside it, and the REMS products folder that ``gisslip init --rems`` recorded as
``[scene] rems_products``) every :attr:`WatchSettings.poll_s` seconds. A file that appeared,
changed or went away is read only once it is *ready*:

* **settled**: its size and modification time have not changed for
  :attr:`WatchSettings.settle_s` seconds, and it was last modified at least that long ago;
* **not a temporary**: hidden files (``.NAME.*``, the atomic writers' temporaries) and
  ``*.part``, ``*.tmp``, ``*.partial``, ``*.crdownload``, ``*~`` are never read;
* **whole, by its label**: a PDS label (``.xml``, ``.lbl``) must parse and its table file
  must be beside it with exactly the bytes its records say (a ``.gz`` one decompressed);
  a table (``.tab``, ``.tab.gz``, ``.dat``) waits for its label; a REMS RMD waits for its
  ADR. A product still incomplete after :attr:`WatchSettings.give_up_s` is passed on, and
  the chain reports what is wrong with it.

When every changed file is ready, one update runs: the REMS layers are made again from the
products when those changed (:func:`gisslip.scene_rems.write_rems_layers`), then the chain
(reusing what did not change), and one line is printed, the update's history summary
(:mod:`gisslip.history`). A failed update prints its error and the watcher waits for the
next change; the run keeps its last complete update.

Ctrl-C (SIGINT) or SIGTERM while waiting stops at once; during an update it stops when the
update is complete (a second signal aborts the update: the chain's writes are atomic and the
run keeps its last complete update). The run folder's writer lock
(:mod:`gisslip.runlock`) is held only while an update runs, so viewers read the run between
updates, and it is released on every way out.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import os
import signal
import threading
import time
from collections.abc import Callable, Collection, Iterator
from pathlib import Path
from typing import Any

from gisslip.errors import GisslipError, InputError

__all__ = ["WatchSettings", "Watcher", "watched_roots", "snapshot", "not_ready", "watch_run", "chain_update",
           "rems_products_dir",
           "REMS_PRODUCTS_KEY"]

#: The ``[scene]`` key of a scene's REMS products folder (written by ``gisslip init --rems``).
REMS_PRODUCTS_KEY = "rems_products"
#: Name endings of files being written by other programs (never read).
PARTIAL_SUFFIXES = (".part", ".tmp", ".partial", ".crdownload", "~", "-journal", "-wal", "-shm")
#: Side files that readers write beside rasters (not inputs).
SIDE_SUFFIXES = (".aux.xml", ".ovr", ".msk")
LABEL_SUFFIXES = (".xml", ".lbl")
TABLE_SUFFIXES = (".tab", ".tab.gz", ".dat", ".dat.gz")

#: (size, modification time in ns) of a file.
FileState = tuple[int, int]


@dataclasses.dataclass(frozen=True)
class WatchSettings:
    """How the watcher polls and when it calls a file ready.

    Parameters
    ----------
    poll_s : float
        Seconds between two looks at the folders.
    settle_s : float
        A file is read once its size and time have not changed for this long.
    give_up_s : float
        A product still incomplete by its label after this long is passed on anyway.
    """

    poll_s: float = 1.0
    settle_s: float = 2.0
    give_up_s: float = 600.0


def rems_products_dir(scene_dir: Path) -> Path | None:
    """The REMS products folder a scene's manifest records (``[scene] rems_products``), or None."""
    import tomllib

    from gisslip.scene import MANIFEST_NAME

    try:
        doc = tomllib.loads((scene_dir / MANIFEST_NAME).read_text())
    except (OSError, ValueError):
        return None
    value = doc.get("scene", {}).get(REMS_PRODUCTS_KEY) if isinstance(doc.get("scene"), dict) else None
    if not isinstance(value, str) or not value:
        return None
    path = Path(value)
    return path if path.is_absolute() else scene_dir / path


def watched_roots(scene_dir: Path) -> list[Path]:
    """The folders a scene's new products arrive in: its own, those of its layer files outside
    it, and its REMS products folder (each once; none inside another)."""
    import tomllib

    from gisslip.scene import MANIFEST_NAME

    scene_dir = scene_dir.resolve()
    roots = [scene_dir]
    try:
        layers = tomllib.loads((scene_dir / MANIFEST_NAME).read_text()).get("layers", {})
    except (OSError, ValueError):
        layers = {}
    for entry in layers.values() if isinstance(layers, dict) else ():
        if isinstance(entry, dict) and isinstance(entry.get("path"), str):
            roots.append((scene_dir / entry["path"]).resolve().parent)
    products = rems_products_dir(scene_dir)
    if products is not None:
        roots.append(products.resolve())
    unique = list(dict.fromkeys(roots))
    return [r for r in unique if not any(r != o and r.is_relative_to(o) for o in unique)]


def _skipped(name: str) -> bool:
    low = name.lower()
    return name.startswith(".") or low.endswith(PARTIAL_SUFFIXES) or low.endswith(SIDE_SUFFIXES)


def snapshot(roots: Collection[Path], skip: Collection[Path] = ()) -> dict[Path, FileState]:
    """``{file: (size, mtime_ns)}`` of every file under ``roots`` (any depth), leaving out
    temporaries, hidden files and folders, and the folders in ``skip`` (the run folder)."""
    skipped = {p.resolve() for p in skip}
    out: dict[Path, FileState] = {}
    for root in roots:
        for folder, dirs, files in os.walk(root):
            here = Path(folder)
            dirs[:] = [d for d in dirs if not d.startswith(".") and (here / d).resolve() not in skipped]
            for name in files:
                if _skipped(name):
                    continue
                with contextlib.suppress(OSError):  # gone since the listing
                    st = (here / name).stat()
                    out[here / name] = (st.st_size, st.st_mtime_ns)
    return out


def _label_of(table: Path) -> Path | None:
    stem = table.name[: -len(next(s for s in TABLE_SUFFIXES if table.name.lower().endswith(s)))]
    for p in table.parent.iterdir():
        if p.name.lower() in (stem.lower() + s for s in LABEL_SUFFIXES):
            return p
    return None


def _rems_twin(label: Path) -> str | None:
    """Why a REMS RMD label is not ready: its ADR is not beside it (None: not an RMD, or paired)."""
    from gisslip.rems_products import product_key

    try:
        key, kind = product_key(label.stem)
    except GisslipError:
        return None
    if kind != "RMD":
        return None
    prefix, _, rest = key.partition("*")
    for p in label.parent.iterdir():
        low = p.name.lower()
        if low.startswith(prefix.lower() + "adr") and low.endswith(LABEL_SUFFIXES) and rest.lower() in low:
            return None
    return "waiting for its ADR product"


def not_ready(path: Path) -> str | None:
    """Why a settled file is not yet whole by its label (None: ready to read).

    A PDS label must parse and its table file be beside it with the bytes its records say; a
    table waits for its label; a REMS RMD for its ADR. Other files are ready once settled.
    """
    from gisslip.pds_table import read_file_bytes, read_label

    low = path.name.lower()
    if low.endswith(TABLE_SUFFIXES):
        label = _label_of(path)
        if label is None:
            return "waiting for its label"
        path, low = label, label.name.lower()
    if not low.endswith(LABEL_SUFFIXES) or not path.exists():
        return None
    try:
        label_def = read_label(path)
    except InputError as exc:
        if low.endswith(".xml") and "<Product_Observational" not in path.read_text(errors="replace")[:4096]:
            return None  # an XML file that is no PDS4 product label
        return f"its label does not parse yet ({exc.reason})"
    try:
        read_file_bytes(label_def)
    except InputError as exc:
        return exc.reason
    return _rems_twin(path)


@dataclasses.dataclass
class _Pending:
    state: FileState | None
    since: float
    first: float


class Watcher:
    """The changes under a scene's folders, and when they are ready to read.

    :meth:`poll` looks once and returns the changed files when every one is ready (None
    otherwise); :meth:`accept` makes them the new baseline. ``clock`` is monotonic seconds.
    """

    def __init__(self, roots: Collection[Path], *, skip: Collection[Path] = (), settings: WatchSettings | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self.roots, self.skip = list(roots), list(skip)
        self.settings = settings or WatchSettings()
        self.clock = clock
        self.baseline = snapshot(self.roots, self.skip)
        self.pending: dict[Path, _Pending] = {}
        self.waiting: dict[Path, str] = {}

    def poll(self) -> dict[Path, FileState | None] | None:
        now, wall = self.clock(), time.time()
        seen = snapshot(self.roots, self.skip)
        changed = {p: seen.get(p) for p in set(seen) | set(self.baseline) if seen.get(p) != self.baseline.get(p)}
        for p in list(self.pending):
            if p not in changed:  # back to the baseline (a file put back as it was)
                del self.pending[p]
        for p, state in changed.items():
            old = self.pending.get(p)
            if old is None or old.state != state:
                self.pending[p] = _Pending(state, now, old.first if old else now)
        self.waiting = {}
        for p, item in self.pending.items():
            settle = self.settings.settle_s
            if item.state is not None and (now - item.since < settle or wall - item.state[1] / 1e9 < settle):
                self.waiting[p] = "still being written"
                continue
            reason = None if item.state is None else not_ready(p)
            if reason is not None and now - item.first < self.settings.give_up_s:
                self.waiting[p] = reason
        if not self.pending or self.waiting:
            return None
        return {p: item.state for p, item in self.pending.items()}

    def accept(self, changes: dict[Path, FileState | None], written: Collection[Path] = ()) -> None:
        """Take ``changes`` (and the files an update wrote itself) into the baseline."""
        for p, state in changes.items():
            self.pending.pop(p, None)
            if state is None:
                self.baseline.pop(p, None)
            else:
                self.baseline[p] = state
        for p in written:
            with contextlib.suppress(OSError):
                st = p.stat()
                self.baseline[p] = (st.st_size, st.st_mtime_ns)
                self.pending.pop(p, None)


@dataclasses.dataclass
class _Stop:
    requested: bool = False
    aborted: bool = False
    # counted inside the signal-guarded block: a Ctrl-C just after an update's line would
    # otherwise land before the count and report one update fewer than were made
    updates: int = 0


@contextlib.contextmanager
def _finish_first(stop: _Stop, log: Callable[[str], None]) -> Iterator[None]:
    """SIGINT and SIGTERM during the block: the first asks to stop after it, a second aborts it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        if stop.requested:
            stop.aborted = True
            raise KeyboardInterrupt
        stop.requested = True
        log(f"watch: {signal.Signals(signum).name}: stopping when this update is complete (again to abort it)")

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def _refresh_products(scene_dir: Path, changes: Collection[Path]) -> list[Path]:
    """Make the scene's REMS layers again when products under its products folder changed."""
    products = rems_products_dir(scene_dir)
    if products is None or not any(p.is_relative_to(products.resolve()) for p in changes):
        return []
    from gisslip.scene import Scene
    from gisslip.scene_rems import REMS_LAYER_FILES, write_rems_layers

    dtm = Scene.open(scene_dir).first("hirise_dtm")
    write_rems_layers(products, scene_dir, dtm)
    return [(scene_dir / name).resolve() for name, _ in REMS_LAYER_FILES.values()]


def watch_run(scene_dir: str | os.PathLike[str], run_dir: str | os.PathLike[str], update: Callable[[], str | None],
              *, settings: WatchSettings | None = None, log: Callable[[str], None] = print,
              max_updates: int | None = None) -> int:
    """Run ``update`` (one update of the run; returns its line, None for no new update) now and
    whenever the scene's products change and are ready; return the exit code (0 stopped by a
    signal or after ``max_updates`` updates, 130 an update aborted by a second signal)."""
    scene_dir, run_dir = Path(scene_dir).resolve(), Path(run_dir).resolve()
    settings = settings or WatchSettings()
    stop = _Stop()
    roots = watched_roots(scene_dir)
    watcher = Watcher(roots, skip=[run_dir], settings=settings)
    try:
        _one_update(update, log, stop, lambda: [])
        log(f"watch: waiting for new products in {', '.join(str(r) for r in roots)} (every {settings.poll_s:g} s, "
            f"settled after {settings.settle_s:g} s); Ctrl-C stops")
        reported: dict[Path, str] = {}
        while not stop.requested and (max_updates is None or stop.updates < max_updates):
            time.sleep(settings.poll_s)
            changes = watcher.poll()
            for p, why in watcher.waiting.items():
                if why != "still being written" and reported.get(p) != why:
                    log(f"watch: waiting for {p}: {why}")
            reported = dict(watcher.waiting)
            if changes is None:
                continue
            written = _one_update(update, log, stop, functools.partial(_refresh_products, scene_dir, changes))
            watcher.accept(changes, written)
    except KeyboardInterrupt:
        if stop.aborted:
            log("watch: update aborted; the run keeps its last complete update")
            return 130
    log(f"watch: stopped after {stop.updates} update{'s' if stop.updates != 1 else ''}")
    return 0


def _one_update(update: Callable[[], str | None], log: Callable[[str], None], stop: _Stop,
                refresh: Callable[[], list[Path]]) -> list[Path]:
    """One update (the products' layers made first): logs its line or its error, counts it in
    ``stop.updates``, and returns the files the refresh wrote."""
    started = time.perf_counter()
    written: list[Path] = []
    with _finish_first(stop, log):
        try:
            written = refresh()
            line = update()
        except GisslipError as exc:
            log(f"watch: update failed: {exc}; waiting for the next change")
            return written
        if line is not None:
            stop.updates += 1
            log(f"{line} ({time.perf_counter() - started:.1f} s)")
    return written


def chain_update(scene_dir: str | os.PathLike[str], run_dir: str | os.PathLike[str], **chain_options: Any
                 ) -> Callable[[], str | None]:
    """One update of a run by the chain (:func:`gisslip.pipeline.run_chain`, its step lines
    kept quiet): returns ``"update N: SUMMARY"``, or None when nothing changed.

    The chain records the update in the history; where it made no record (a chain without
    one), the record is told from the run folder (:func:`gisslip.history.infer_update`).
    """
    from gisslip.history import infer_update, load_history, record_update
    from gisslip.pipeline import run_chain
    from gisslip.run import RUN_INDEX
    from gisslip.runlock import writer_lock

    out = Path(run_dir)

    def update() -> str | None:
        with writer_lock(out):
            before = load_history(out) if (out / RUN_INDEX).exists() else []
            run_chain(Path(scene_dir), out, log=lambda line: None, **chain_options)
            after = load_history(out)
            if len(after) == len(before) or (after and before and after[-1].update == before[-1].update):
                entry = infer_update(out)
                if before and all(state == "reused" for state in entry.steps.values()):
                    return None
                record_update(out, entry)
                after = load_history(out)
        return f"update {after[-1].update}: {after[-1].summary}"

    return update
