"""Benchmark the GeoPackage export: 100,000 GTS footprints and a 4096 x 4096 Float32 raster.

Run ``python benchmarks/bench_export.py`` (``make bench``). The data are made in one process
and exported in a fresh one, so the peak RSS (``getrusage``) is the export's own (the RSS after
opening the layers is printed beside it); the tracemalloc peak of Python/numpy allocations
comes from a second, untimed run, since tracemalloc slows allocation-heavy code several-fold. Results are printed and written to
``benchmarks/results/bench_export.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

from _common import write_results  # noqa: E402

N_FOOTPRINTS = 100_000
RASTER_SIZE = 4096


def make(folder: Path) -> None:
    import geopandas as gpd
    import numpy as np
    import shapely
    from gisslip.raster_io import write_raster
    from gisslip.testing import SCENE_CRS
    from gisslip.vector_io import write_vector
    from rasterio.transform import from_origin

    rng = np.random.default_rng(0)
    n = N_FOOTPRINTS
    cx, cy = rng.uniform(-2000, 2000, (2, n))
    fp = gpd.GeoDataFrame({
        "footprint_id": np.arange(n), "sol": rng.integers(0, 4000, n), "pose_id": np.arange(n),
        "ltst_start_h": rng.uniform(5, 6, n), "ltst_end_h": rng.uniform(13, 14, n),
        "terrain_class": rng.integers(1, 7, n), "ti": rng.uniform(20, 700, n), "albedo": rng.uniform(0.1, 0.3, n),
        "ti_low": rng.uniform(10, 20, n), "ti_high": rng.uniform(700, 800, n), "rms_k": rng.uniform(0.2, 2, n)},
        geometry=shapely.buffer(shapely.points(cx, cy), 5.6, quad_segs=8), crs=SCENE_CRS)
    write_vector(fp, folder / "footprints.gpkg", layer="gts_footprints")
    size = RASTER_SIZE
    y, x = np.mgrid[0:size, 0:size].astype(np.float32)
    dtm = (-4500 + 0.01 * x - 0.02 * y + 3 * np.sin(x / 50) * np.cos(y / 70)).astype(np.float32)
    dtm[:100, :100] = -3.4e38
    write_raster(folder / "dtm.tif", dtm, transform=from_origin(-size / 2, size / 2, 1.0, 1.0), crs=SCENE_CRS,
                 nodata=-3.4e38, plugin="hirise_dtm")


def export(folder: Path, what: str, trace: bool) -> dict:
    from gisslip.export import export_layers
    from gisslip.layer import get_plugin

    layers = {}
    if what in ("footprints", "both"):
        layers["gts_footprints"] = get_plugin("gts_footprints").open(folder / "footprints.gpkg")
    if what in ("raster", "both"):
        layers["dtm"] = get_plugin("hirise_dtm").open(folder / "dtm.tif")
    out = folder / f"bench_{what}.gpkg"
    rss_before_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    if trace:  # tracemalloc slows allocation-heavy code several-fold: a separate run, not timed
        tracemalloc.start()
    t0 = time.perf_counter()
    result = export_layers(layers, out)
    seconds = time.perf_counter() - t0
    doc = {"what": what, "gpkg_mb": round(out.stat().st_size / 1e6, 1), "tables": result.names}
    if trace:
        doc["tracemalloc_peak_mb"] = round(tracemalloc.get_traced_memory()[1] / 2**20, 1)
        tracemalloc.stop()
    else:
        doc["seconds"] = round(seconds, 2)
        doc["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
        doc["rss_after_opening_layers_mb"] = round(rss_before_kb / 1024, 1)
    return doc


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--make", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--export", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--what", default="both", help=argparse.SUPPRESS)
    p.add_argument("--trace", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.make:
        make(args.make)
        return 0
    if args.export:
        print(json.dumps(export(args.export, args.what, args.trace)))
        return 0
    env = dict(os.environ, GISSLIP_PROGRESS="0")
    with tempfile.TemporaryDirectory(prefix="bench_export_") as tmp:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, __file__, "--make", tmp], check=True, env=env)
        make_s = time.perf_counter() - t0
        runs = []
        for what in ("footprints", "raster", "both"):
            r = {}
            for extra in ([], ["--trace"]):
                out = subprocess.run([sys.executable, __file__, "--export", tmp, "--what", what, *extra], check=True,
                                     env=env, capture_output=True, text=True)
                r.update(json.loads(out.stdout.strip().splitlines()[-1]))
            runs.append(r)
            print(f"export {what:<10} {r['seconds']:7.2f} s   peak RSS {r['peak_rss_mb']:7.1f} MB "
                  f"(after opening the layers {r['rss_after_opening_layers_mb']:.1f} MB)   "
                  f"tracemalloc peak {r['tracemalloc_peak_mb']:7.1f} MB   GeoPackage {r['gpkg_mb']:6.1f} MB")
    import platform

    doc = {"benchmark": "bench_export", "n_footprints": N_FOOTPRINTS, "raster": [RASTER_SIZE, RASTER_SIZE, "float32"],
           "overviews": True, "data_generation_s": round(make_s, 1), "runs": runs,
           "machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "platform": platform.platform()}}
    print(f"written {write_results('bench_export', doc)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
