"""Benchmark ``gisslip run`` at HiRISE scale (issue 16): a scene whose DTM has 10^8 cells.

The scene is the sample's, with its DTM resampled (bilinear, GDAL) from 2 m to 0.25 m: 10,000 x
12,400 = 1.24e8 cells, tiled and compressed. Every other layer is the sample's own (THEMIS at
100 m, classes and ortho at 2 m: the chain reads them onto the DTM grid). The whole chain runs
in a fresh process: footprints cast on the fine DTM, TI fits, matching, Table II, the risk maps
(5 headings + the GTS map, each 1.24e8 cells) and the GeoPackage export of every layer.

Goals (issue 28): <= 5 minutes end to end on 2 cores, peak RSS <= 2 GiB (of the process and
its children), the GeoPackage no larger than the run's COGs, the GTS-gated map >= 5 M cells/s.
Each step's time and peak RSS come from the run's ``run.json`` (the run resets the peak before
each step).

Run: ``.venv/bin/python benchmarks/bench_run_scale.py [--keep DIR] [--uncertainty] [--res M]``
(writes benchmarks/results/bench_run_scale.json). ``--uncertainty``: the scene's manifest with
``[chain] uncertainty = true``, every risk map with its uncertainty bands (issue 24), for the
same figures (results in ``bench_run_scale_uncertainty.json``). ``--res 0.5``: a DTM of 0.5 m
cells (3.1e7 cells, a quarter of the scale, ~2.5 GB written; results named ``..._res0.5``),
to compare with and without uncertainty in one sitting; the goals hold at 0.25 m only.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import write_results  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
FINE_RES_M = 0.25
GOAL_S, GOAL_RSS_MIB, GOAL_GTS_CELLS_PER_S = 300.0, 2048.0, 5e6


def build_scene(folder: Path, uncertainty: bool = False, res_m: float = FINE_RES_M) -> int:
    """The sample scene with a 0.25 m DTM (its risk maps with uncertainty when asked); returns
    its cell count."""
    import rasterio
    from rasterio.enums import Resampling
    from rasterio.shutil import copy as rio_copy
    from rasterio.vrt import WarpedVRT

    for p in (REPO / "sample_data").iterdir():
        if p.is_file() and p.name not in ("dtm.tif", "scene.toml"):
            os.symlink(p, folder / p.name)
    manifest = (REPO / "sample_data" / "scene.toml").read_text()
    (folder / "scene.toml").write_text(manifest + ("\n[chain]\nuncertainty = true\n" if uncertainty else ""))
    with rasterio.open(REPO / "sample_data" / "dtm.tif") as ds:
        scale = ds.res[0] / res_m
        width, height = int(ds.width * scale), int(ds.height * scale)
        transform = ds.transform * ds.transform.scale(1 / scale, 1 / scale)
        with WarpedVRT(ds, crs=ds.crs, transform=transform, width=width, height=height,
                       resampling=Resampling.bilinear) as vrt:
            rio_copy(vrt, folder / "dtm.tif", driver="GTiff", tiled=True, blockxsize=512, blockysize=512,
                     compress="zstd", predictor=3, bigtiff="yes", num_threads="ALL_CPUS")
        with rasterio.open(folder / "dtm.tif", "r+") as out:
            out.update_tags(**ds.tags())
    return width * height


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", type=Path, help="build the scene and the run in this folder (kept)")
    parser.add_argument("--uncertainty", action="store_true", help="the risk maps with their uncertainty (issue 24)")
    parser.add_argument("--res", type=float, default=FINE_RES_M,
                        help=f"DTM cell size, metres (default {FINE_RES_M}; the goals are for it)")
    args = parser.parse_args()
    root = args.keep or Path(tempfile.mkdtemp(prefix="gisslip_scale_"))
    scene, out = root / "scene", root / "run"
    shutil.rmtree(scene, ignore_errors=True)
    shutil.rmtree(out, ignore_errors=True)
    scene.mkdir(parents=True)
    t0 = time.perf_counter()
    cells = build_scene(scene, args.uncertainty, args.res)
    t_build = time.perf_counter() - t0
    env = {**os.environ, "GISSLIP_PROGRESS": "lines", "GISSLIP_CACHE": str(root / "cache")}
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "gisslip.cli", "run", str(scene), "-o", str(out)], env=env,
                          capture_output=True, text=True)
    t_run = time.perf_counter() - t0
    rss_mib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    if proc.returncode != 0:
        print(proc.stdout[-3000:], proc.stderr[-3000:])
        raise SystemExit(f"gisslip run failed (exit {proc.returncode})")
    index = json.loads((out / "run.json").read_text())
    steps = {name: {"seconds": st.get("seconds"), "peak_rss_mib": st.get("peak_rss_mib")}
             for name, st in index.get("steps", {}).items()}
    cog_bytes = sum(p.stat().st_size for p in out.glob("riskmap_*.tif"))
    gpkg = out / "gisslip_run.gpkg"
    gpkg_bytes = gpkg.stat().st_size if gpkg.exists() else 0
    gts_s = (steps.get("riskmap_gts") or {}).get("seconds") or float("nan")
    result = {"dtm_cells": cells, "dtm_res_m": args.res, "build_scene_s": t_build, "run_s": t_run,
              "run_ratio_to_goal": t_run / GOAL_S, "steps": steps, "peak_rss_mib": rss_mib,
              "rss_ratio_to_goal": rss_mib / GOAL_RSS_MIB, "goal_run_s": GOAL_S, "goal_rss_mib": GOAL_RSS_MIB,
              "gpkg_bytes": gpkg_bytes, "cog_bytes": cog_bytes, "gpkg_to_cog_ratio": gpkg_bytes / cog_bytes,
              "gts_map_cells_per_s": cells / gts_s, "gts_map_ratio_to_goal": cells / gts_s / GOAL_GTS_CELLS_PER_S,
              "uncertainty": args.uncertainty, "load_average": os.getloadavg(), "cpu_count": os.cpu_count()}
    name = "bench_run_scale_uncertainty" if args.uncertainty else "bench_run_scale"
    write_results(name + ("" if args.res == FINE_RES_M else f"_res{args.res:g}"), result)
    print(f"scene: {cells:,d} DTM cells at {args.res} m, built in {t_build:.0f} s")
    print(f"gisslip run: {t_run:.0f} s ({t_run / GOAL_S:.0%} of the 5-minute goal), peak RSS {rss_mib:.0f} MiB "
          f"({rss_mib / GOAL_RSS_MIB:.0%} of 2 GiB); GeoPackage {gpkg_bytes / 1e9:.2f} GB, "
          f"COGs {cog_bytes / 1e9:.2f} GB; "
          f"GTS-gated map {cells / gts_s / 1e6:.1f} M cells/s; load average {os.getloadavg()[0]:.1f}")
    for step, st in steps.items():
        print(f"  {step:<16} {st['seconds']:8.1f} s  {st['peak_rss_mib'] or float('nan'):8.0f} MiB")
    if args.keep is None:
        shutil.rmtree(root, ignore_errors=True)
    return result


if __name__ == "__main__":
    main()
