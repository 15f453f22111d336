"""Benchmark the whole demo chain (issue 5) on sample_data/: each stage's time, cold and warm.

Goal: the whole chain <= 3 minutes on the project's 2-core machine once .venv exists. "Cold"
starts with an empty thermal lookup-table cache and an empty run folder (the first
``make demo``); "warm" reruns into the same folder (every unchanged step is reused). Peak
memory is the process's peak RSS (children included: the risk maps' workers, if any).

Run: ``.venv/bin/python benchmarks/bench_demo.py`` (writes benchmarks/results/bench_demo.json).
"""

from __future__ import annotations

import os
import resource
import tempfile
import time
from pathlib import Path

from _common import write_results  # noqa: E402

os.environ.setdefault("GISSLIP_PROGRESS", "0")
REPO = Path(__file__).resolve().parents[1]


def main() -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["GISSLIP_CACHE"] = str(Path(tmp) / "cache")
        from gisslip.pipeline import run_chain

        out = Path(tmp) / "out"
        t0 = time.perf_counter()
        cold = run_chain(REPO / "sample_data", out, log=lambda s: None)
        t_cold = time.perf_counter() - t0
        t0 = time.perf_counter()
        warm = run_chain(REPO / "sample_data", out, log=lambda s: None)
        t_warm = time.perf_counter() - t0
    rss = max(
        resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    )
    result = {"cold_total_s": t_cold, "warm_total_s": t_warm, "cold_stages_s": cold["timings_s"],
              "warm_stages_s": warm["timings_s"], "peak_rss_mib": rss / 1024, "goal_total_s": 180.0,
              "cpu_count": os.cpu_count()}
    write_results("bench_demo", result)
    print(f"whole chain, cold: {t_cold:6.1f} s   (goal <= 180 s; {t_cold / 180:.0%} of it)")
    for stage, s in cold["timings_s"].items():
        print(f"  {stage:<22} {s:7.2f} s")
    print(f"whole chain, warm rerun: {t_warm:6.1f} s (unchanged steps reused)")
    print(f"peak RSS {result['peak_rss_mib']:.0f} MiB")
    return result


if __name__ == "__main__":
    main()
