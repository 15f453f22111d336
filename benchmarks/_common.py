"""What the benchmarks share: where results go, how they are written, peak memory."""

from __future__ import annotations

import json
import resource
from collections.abc import Mapping
from pathlib import Path
from typing import Any

#: benchmarks/results/ (gitignored): one JSON per benchmark, plus its plots.
RESULTS = Path(__file__).resolve().parent / "results"


def write_results(name: str, results: Mapping[str, Any]) -> Path:
    """Write ``results`` to ``benchmarks/results/<name>.json`` atomically; returns the path."""
    from gisslip._atomic import write_text_atomic

    RESULTS.mkdir(parents=True, exist_ok=True)
    return write_text_atomic(RESULTS / f"{name}.json", json.dumps(results, indent=2) + "\n")


def peak_rss_mib() -> float:
    """This process's peak RSS (VmHWM), MiB. Unlike ``ru_maxrss``, VmHWM starts afresh at exec,
    so a child does not inherit its parent's peak."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
