"""Benchmark the REMS product readers (issue 23): a year of RMD and ADR products, read one sol at a time.

Goal: >= 50 MB/s through the label-driven fixed-width reader, peak RSS <= 1 GiB. The
benchmark writes the products itself (``gisslip.samplegen_rems``: sol 4803's real labels
and rows, 30,801 rows a sol, the GTS curve, clock and rover position varied from sol to
sol; an RMD table is 11.46 MB and an ADR table 4.68 MB, as published), once, into a
temporary folder, then reads every sol: its RMD and ADR (every field of both), and again
through to the GTS series and stationary poses (``gts_series``). MB/s counts the table bytes
of both products (10^6 bytes). The folder is deleted afterwards unless ``--keep``.

Run: ``.venv/bin/python benchmarks/bench_rems_products.py [--sols N] [--dir D] [--keep]``
(default: 670 sols, about 10.8 GB of tables of which 7.7 GB RMD; writes
benchmarks/results/bench_rems_products.json).
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

os.environ.setdefault("GISSLIP_PROGRESS", "0")

from _common import peak_rss_mib, write_results  # noqa: E402

from gisslip.crs import local_equirectangular  # noqa: E402
from gisslip.rems_products import find_products, gts_series, read_adr, read_rmd  # noqa: E402
from gisslip.samplegen_rems import sample_templates, synthetic_sol, write_products  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
GOAL_MB_S = 50.0
GOAL_RSS_MIB = 1024.0
FIRST_SOL = 4100


def write_year(folder: Path, sols: int) -> tuple[float, int]:
    """Write ``sols`` sols of products; returns seconds and table bytes."""
    templates = sample_templates(REPO / "tests" / "data" / "pds" / "rems")
    started, total = time.perf_counter(), 0
    for k in range(sols):
        sol = FIRST_SOL + k
        position = (-13_017.88 + 3.0 * k, 3_761.51 - 1.5 * k, 976.76 + 0.2 * k)
        day = synthetic_sol(templates, sol, seed=k, position_m=position, yaw_deg=((k * 37.0) % 360.0) - 180.0,
                            drive_hour=(10 + k % 5) if k % 3 == 0 else None)
        labels = (".xml", ".LBL") if k % 2 else (".LBL", ".xml")  # both label kinds read
        write_products(folder / f"SOL{sol:05d}", templates, day, labels=labels)
        total += day.nbytes
    return time.perf_counter() - started, total


def read_year(folder: Path) -> dict:
    """Read every sol (tables only, then through to the GTS series), one at a time."""
    crs = local_equirectangular(137.4, -4.7)
    pairs = find_products(folder)
    t_read = t_series = cpu_read = cpu_series = 0.0
    nbytes = rows = samples = poses = 0
    for rmd_path, adr_path in pairs:
        t0, c0 = time.perf_counter(), time.process_time()
        rmd, adr = read_rmd(rmd_path), read_adr(adr_path)
        t1, c1 = time.perf_counter(), time.process_time()
        series, p = gts_series(rmd, adr, crs)
        t2, c2 = time.perf_counter(), time.process_time()
        t_read += t1 - t0
        t_series += t2 - t0
        cpu_read += c1 - c0
        cpu_series += c2 - c0
        nbytes += rmd.table.records.nbytes + adr.geometry.records.nbytes + adr.corrections.records.nbytes
        rows += len(rmd.table)
        samples += len(series)
        poses += len(p)
        del rmd, adr, series, p
    return {"sols": len(pairs), "rows": rows, "table_bytes": nbytes, "read_s": round(t_read, 2),
            "read_and_series_s": round(t_series, 2), "gts_samples": samples, "poses": poses,
            "mb_per_s_read": round(nbytes / 1e6 / t_read, 1),
            "mb_per_s_read_and_series": round(nbytes / 1e6 / t_series, 1),
            "cpu_s_read": round(cpu_read, 2), "cpu_s_read_and_series": round(cpu_series, 2),
            "mb_per_cpu_s_read": round(nbytes / 1e6 / cpu_read, 1),
            "mb_per_cpu_s_read_and_series": round(nbytes / 1e6 / cpu_series, 1)}


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sols", type=int, default=670, help="sols to write and read (default 670, a year)")
    parser.add_argument("--dir", type=Path, default=None, help="folder for the products (default: a temporary one)")
    parser.add_argument("--keep", action="store_true", help="keep the products afterwards")
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="bench_rems_", dir=args.dir))
    load_before = os.getloadavg()
    try:
        write_s, written = write_year(folder, args.sols)
        rss_after_write = peak_rss_mib()
        result = read_year(folder)
    finally:
        if not args.keep:
            shutil.rmtree(folder, ignore_errors=True)
    rss = peak_rss_mib()
    result.update({"write_s": round(write_s, 1), "bytes_written": written, "peak_rss_mib": round(rss, 1),
                   "peak_rss_after_write_mib": round(rss_after_write, 1), "goal_mb_per_s": GOAL_MB_S,
                   "goal_peak_rss_mib": GOAL_RSS_MIB,
                   "ratio_read_to_goal": round(result["mb_per_s_read"] / GOAL_MB_S, 2),
                   "ratio_read_and_series_to_goal": round(result["mb_per_s_read_and_series"] / GOAL_MB_S, 2),
                   "ratio_rss_to_goal": round(rss / GOAL_RSS_MIB, 3),
                   "load_average_before": [round(x, 2) for x in load_before],
                   "load_average_after": [round(x, 2) for x in os.getloadavg()], "cpus": os.cpu_count(),
                   "note": "tables read from the page cache where they fit: the reader's speed, not the disk's; "
                           "MB/s is wall time (shared machine), MB per CPU-second this process's own work"})
    path = write_results("bench_rems_products", result)
    for k, v in result.items():
        print(f"{k:32s} {v}")
    print(f"-> {path}")
    return result


if __name__ == "__main__":
    main()
