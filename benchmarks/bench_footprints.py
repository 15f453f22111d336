"""Benchmark GTS footprints (issue 2): exact plane footprints, and rays cast onto a DTM.

Goal: >= 100,000 plane footprints per second, vectorised (polygons included). The baseline
in the same run is the same code called once per pose (``gts_footprint`` in a loop), so the
ratio shows what the vectorised path buys. DTM ray casting is reported as footprints per
second on a 1 m DTM. Peak memory: tracemalloc peak of each step and the process peak RSS.

Run: ``.venv/bin/python benchmarks/bench_footprints.py`` (writes benchmarks/results/bench_footprints.json).
"""

from __future__ import annotations

import os
import tempfile
import time
import tracemalloc
import warnings
from pathlib import Path

import geopandas as gpd
import numpy as np
import shapely

os.environ.setdefault("GISSLIP_PROGRESS", "0")

from _common import peak_rss_mib, write_results  # noqa: E402

from gisslip import RoverPose, gts_footprint, gts_footprints  # noqa: E402
from gisslip.testing import SCENE_CRS, plane_dtm  # noqa: E402


def poses(n: int, extent: float, seed: int = 0) -> gpd.GeoDataFrame:
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(-extent, extent, n), rng.uniform(-extent, extent, n)
    return gpd.GeoDataFrame({"x": x, "y": y, "z": np.full(n, -4500.0), "yaw_deg": rng.uniform(0, 360, n),
                             "pitch_deg": rng.normal(0, 0.7, n), "roll_deg": rng.normal(0, 0.7, n)},
                            geometry=shapely.points(x, y), crs=SCENE_CRS)


def measure(fn, repeat: int = 3) -> tuple[float, float]:
    """Best wall time (s) over ``repeat`` runs and the tracemalloc peak (MiB) of one run."""
    fn()
    best = min(_time(fn) for _ in range(repeat))
    tracemalloc.start()
    fn()
    peak = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    return best, peak


def _time(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> dict:
    warnings.simplefilter("ignore")
    n_plane, n_loop, n_dtm = 100_000, 1_000, 2_000
    many = poses(n_plane, 5_000.0)
    t_vec, m_vec = measure(lambda: gts_footprints(many))
    loop_poses = [RoverPose(r.x, r.y, r.z, r.yaw_deg, r.pitch_deg, r.roll_deg, crs=SCENE_CRS)
                  for r in many.iloc[:n_loop].itertuples()]
    t_loop, _ = measure(lambda: [gts_footprint(p) for p in loop_poses], repeat=1)
    with tempfile.TemporaryDirectory() as tmp:
        dtm = plane_dtm(Path(tmp) / "dtm.tif", size=2000, res=1.0, dzdx=0.02, dzdy=-0.01)
        on_dtm = poses(n_dtm, 800.0, seed=1)
        on_dtm["z"] = -4500.0 + 0.02 * on_dtm["x"] - 0.01 * on_dtm["y"]
        t_dtm, m_dtm = measure(lambda: gts_footprints(on_dtm, ground=dtm), repeat=1)
    result = {
        "plane_footprints_per_s": n_plane / t_vec, "plane_peak_mib": m_vec,
        "loop_footprints_per_s": n_loop / t_loop,
        "vectorised_over_loop": (n_plane / t_vec) / (n_loop / t_loop),
        "dtm_footprints_per_s": n_dtm / t_dtm, "dtm_rays_per_s": n_dtm * 128 / t_dtm, "dtm_peak_mib": m_dtm,
        "process_peak_rss_mib": peak_rss_mib(),
        "goal_plane_footprints_per_s": 100_000, "cpu_count": os.cpu_count(),
    }
    write_results("bench_footprints", result)
    print(f"plane footprints (vectorised, {n_plane:,}): {result['plane_footprints_per_s']:>10,.0f} /s   "
          f"peak {m_vec:6.0f} MiB   (goal >= 100,000 /s)")
    print(f"plane footprints (one call per pose):   {result['loop_footprints_per_s']:>10,.0f} /s   "
          f"vectorised is {result['vectorised_over_loop']:.0f}x faster")
    print(f"DTM ray casting ({n_dtm:,} poses, 128 rays): {result['dtm_footprints_per_s']:>8,.0f} /s   "
          f"peak {m_dtm:6.0f} MiB   ({result['dtm_rays_per_s']:,.0f} rays/s)")
    print(f"process peak RSS {result['process_peak_rss_mib']:.0f} MiB")
    return result


if __name__ == "__main__":
    main()
