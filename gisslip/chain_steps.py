"""The step runner of a chain (:mod:`gisslip.pipeline`): a step reused when its inputs are
unchanged, else run, timed and recorded in ``run.json``; a step may run in two halves (begun,
then joined while later steps run) and is recorded when joined."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Collection, Sequence
from pathlib import Path

from gisslip.errors import InputError
from gisslip.memory import peak_rss_mib, reset_peak_rss
from gisslip.run import read_index, record

__all__ = ["STEPS", "SUBSTEPS", "ORDER", "ChainDone", "selection", "Steps", "cpu_seconds"]

#: The steps of the chain, in order, as ``gisslip run --only/--from`` names them.
STEPS = ("footprints", "ti_fits", "match", "slip_report", "riskmaps", "export")
#: Internal steps (run.json keys) of each named step.
SUBSTEPS = {"slip_report": ("slip_report", "other_terrain"), "riskmaps": ("riskmaps_themis", "riskmap_gts")}
ORDER = [sub for n in STEPS for sub in SUBSTEPS.get(n, (n,))]


class ChainDone(Exception):
    """Raised by the first step after the last one ``--only`` selected: the chain stops there."""

    def __init__(self, timings: dict[str, float]):
        super().__init__("chain done")
        self.timings = timings


def selection(only: Sequence[str], from_step: str | None) -> tuple[set[str], set[str]]:
    """(steps to force, steps to leave as they are) of internal names, from --only / --from."""
    for name in [*only, *([from_step] if from_step else [])]:
        if name not in STEPS:
            raise InputError(f"unknown step {name!r}; the steps are {', '.join(STEPS)}", source="--only/--from")
    if only and from_step:
        raise InputError("give --only or --from, not both", source="--from")
    named = set(only) if only else set(STEPS[STEPS.index(from_step):]) if from_step else set()
    chosen = {sub for n in named for sub in SUBSTEPS.get(n, (n,))}
    if not only:
        return chosen, set()
    every = {sub for n in STEPS for sub in SUBSTEPS.get(n, (n,))}
    return chosen, every - chosen


class Steps:
    """Runs steps with timing, progress lines and reuse of unchanged work.

    ``force``: steps run even when their inputs are unchanged; ``keep``: steps not run at all
    (their earlier outputs must exist).
    """

    def __init__(self, out: Path, log: Callable[[str], None], *, force: Collection[str] = frozenset(),
                 keep: Collection[str] = frozenset()):
        self.out, self.log = out, log
        self.force, self.keep = set(force), set(keep)
        self.index = read_index(out)
        self.timings: dict[str, float] = {}
        #: What each step did: "reused" (inputs unchanged), "updated" (some of its items or
        #: blocks kept) or "rerun".
        self.outcomes: dict[str, str] = {}
        self._pending: list[Callable[[], dict]] = []

    def run(self, name: str, key: str, outputs: list[Path], func: Callable[[], dict]) -> dict:
        return self.begin(name, key, outputs, lambda: _given(func()))()

    def begin(self, name: str, key: str, outputs: list[Path], start: Callable[[], Callable[[], dict]]
              ) -> Callable[[], dict]:
        """:meth:`run` in two halves: ``start()`` now, the function it returns when the step is
        joined (by calling what this returns; before the chain ends, at the latest). The step is
        recorded when joined; its time is that of both halves (what the chain waited for it)."""
        done = self.index.get("steps", {}).get(name, {})
        if self.keep and self.force and ORDER.index(name) > max(ORDER.index(s) for s in self.force):
            self.join()  # the steps under way are recorded before the chain stops
            raise ChainDone(self.timings)
        if name in self.keep:
            missing = [p for p in outputs if not p.exists()]
            if missing:
                raise InputError(f"step {name!r} is left out by --only but has not run in this run folder "
                                 f"({missing[0].name} is missing); run it too", source=self.out)
            self.log(f"  {name:<12} kept (not selected)")
            return _given(done.get("summary", {}))
        if name not in self.force and done.get("key") == key and all(p.exists() for p in outputs):
            self.log(f"  {name:<12} reused (inputs unchanged)")
            self.timings[name] = 0.0
            self.outcomes[name] = "reused"
            return _given(done.get("summary", {}))
        reset_peak_rss()
        self.outcomes[name] = "rerun"  # its place in the order of the steps, until it is joined
        started, cpu = time.perf_counter(), cpu_seconds()
        finish = start()
        spent = [time.perf_counter() - started, cpu_seconds() - cpu]
        joined: list[dict] = []

        def join() -> dict:
            if not joined:
                t, c = time.perf_counter(), cpu_seconds()
                joined.append(self._record(name, key, outputs, finish() or {}, spent[0] + time.perf_counter() - t,
                                           spent[1] + cpu_seconds() - c))
                self._pending.remove(join)
            return joined[0]

        self._pending.append(join)
        return join

    def join(self) -> None:
        """Join every step under way (:meth:`begin`)."""
        for join in list(self._pending):
            join()

    def _record(self, name: str, key: str, outputs: list[Path], summary: dict, seconds: float, cpu_s: float) -> dict:
        seconds, cpu_s = round(seconds, 2), round(cpu_s, 2)
        self.timings[name] = seconds
        kept = summary.get("kept", 0) or (summary.get("seconds") or {}).get("reused_blocks", 0)
        self.outcomes[name] = "updated" if kept else "rerun"
        steps = self.index.setdefault("steps", {})
        # the process's own peak while the step ran (dask workers' memory is theirs)
        steps[name] = {"key": key, "seconds": seconds, "cpu_s": cpu_s, "peak_rss_mib": round(peak_rss_mib(), 1),
                       "summary": summary}
        record(self.out, steps=steps, timings_s={name: seconds})
        self.index = read_index(self.out)
        self.log(f"  {name:<12} {seconds:7.2f} s  -> " + ", ".join(str(p) for p in outputs))
        return summary


def _given(value: dict) -> Callable[[], dict]:
    return lambda: value


def cpu_seconds() -> float:
    """CPU time of this process and of its finished children (Table II's workers), user + system, s."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system
