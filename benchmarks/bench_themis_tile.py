"""Benchmark a THEMIS mosaic tile of the published size used in place (issue 23, item 4).

The tile (``themis_tile.py``: 35,565 x 17,783 float32, LZW, 256 x 256 tiles, about 2.6 GB, Mars
equirectangular; under the sample scene, cells that warp back to the sample's own THEMIS TI)
is built once and cached (``benchmarks/results/cache/``, or ``--cache DIR``); ``--cube`` adds
the tile as an ISIS3 cube (the masters' format, raw, 2.4 GiB), cached too. Scenes are made
with ``gisslip init`` from the sample's files, one with the sample's ``themis_ti.tif``, one
with the tile (and one with the cube); then ``gisslip run`` of each (the whole chain, the
GeoPackage export included), after one run not counted (it fills the cache of thermal
lookup tables and compiles the kernels), alternating, ``--repeats`` times (the best time of
each counts), each in a fresh process measured alone: wall time, the child's own peak RSS
(VmHWM) and the bytes it read (``rchar``: every file, PROJ's database included; a whole read
of the tile would add 2.4 GiB). Every raster
coverage of each exported GeoPackage is opened with GDAL and its extent compared with the
scene's (the DTM's); its size is recorded.

Goals: ``init`` with the tile <= 5 s and <= 500 MiB; ``run`` with the tile <= 1.25 x the run
with the sample's raster, peak RSS <= 1 GiB; every exported raster clipped to the scene.

Run: ``.venv/bin/python benchmarks/bench_themis_tile.py [--keep DIR] [--cache DIR] [--cube]``
(writes benchmarks/results/bench_themis_tile.json).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import RESULTS, write_results  # noqa: E402
from themis_tile import cached_cube, cached_tile  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sample_data"
GOAL_INIT_S, GOAL_INIT_MIB = 5.0, 500.0
GOAL_RUN_RATIO, GOAL_RUN_MIB = 1.25, 1024.0
LAYER_FILES = {"dtm": "dtm.tif", "ortho": "ortho.tif", "classes": "terrain_classes.tif",
               "traverse": "traverse.geojson", "poses": "poses.csv", "drives": "drives.gpkg",
               "footprints": "gts_footprints.gpkg", "gts": "gts_series.csv.gz"}


#: ``python -m gisslip.cli`` that, at exit, writes to stderr the bytes it read (``rchar`` of
#: /proc/self/io) and its peak RSS (``VmHWM``: afresh at exec, where ``ru_maxrss`` keeps the
#: forking parent's, and this parent's GDAL block cache is full from building the tile).
CLI = ("import atexit, runpy, sys\n"
       "atexit.register(lambda: sys.stderr.write('\\n' + open('/proc/self/io').read()"
       " + open('/proc/self/status').read()))\n"
       "sys.argv[0] = 'gisslip'\n"
       "runpy.run_module('gisslip.cli', run_name='__main__', alter_sys=True)\n")


def child(args: list[str], env: dict[str, str]) -> tuple[float, float, str, int]:
    """Run ``gisslip ARGS`` in a fresh process: (seconds, peak RSS MiB of that child alone, stdout,
    bytes it read through read()/pread(): every file, from disk or the page cache)."""
    t0 = time.perf_counter()
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen([sys.executable, "-c", CLI, *args], env=env, stdout=out, stderr=err, text=True)
        _, status, _ = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        seconds = time.perf_counter() - t0
        out.seek(0), err.seek(0)
        stdout, stderr = out.read(), err.read()
    if proc.returncode != 0:
        print(stdout[-3000:], stderr[-3000:])
        raise SystemExit(f"gisslip {args[0]} failed (exit {proc.returncode})")
    read = next(int(ln.split()[1]) for ln in stderr.splitlines() if ln.startswith("rchar:"))
    peak_kib = next(int(ln.split()[1]) for ln in stderr.splitlines() if ln.startswith("VmHWM:"))
    return seconds, peak_kib / 1024, stdout, read


def init_args(folder: Path, ti: Path) -> list[str]:
    files = [a for option, name in LAYER_FILES.items() for a in (f"--{option}", str(SAMPLE / name))]
    return ["init", str(folder), *files, "--ti", str(ti), "--poses-crs", "IAU_2015:49910"]


def steps_of(stdout: str) -> dict[str, float]:
    return {ln.split()[0]: float(ln.split()[1]) for ln in stdout.splitlines()
            if ln.startswith("  ") and len(ln.split()) > 2 and ln.split()[2] == "s"}


def coverages(gpkg: Path) -> dict[str, dict]:
    """Each raster coverage of a GeoPackage, opened with GDAL: its bounds, size and bytes of tiles."""
    import sqlite3

    import rasterio

    with sqlite3.connect(gpkg) as db:
        names = [r[0] for r in db.execute("SELECT table_name FROM gpkg_contents WHERE data_type = "
                                          "'2d-gridded-coverage' OR data_type = 'tiles'")]
        sizes = {n: db.execute(f'SELECT COALESCE(SUM(LENGTH(tile_data)), 0) FROM "{n}"').fetchone()[0]
                 for n in names}
    out = {}
    for name in names:
        with rasterio.open(f"GPKG:{gpkg}:{name}") as ds:
            out[name] = {"bounds": list(ds.bounds), "width": ds.width, "height": ds.height,
                         "tile_bytes": int(sizes[name])}
    return out


def _arguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", type=Path, help="build the scenes and runs in this folder (kept)")
    parser.add_argument("--cache", type=Path, default=RESULTS / "cache", help="where the tile is built and kept")
    parser.add_argument("--repeats", type=int, default=2, help="runs of each scene, alternating (the best counts)")
    parser.add_argument("--cube", action="store_true", help="also init and run with the tile as an ISIS3 cube")
    return parser.parse_args()


def _sources(args: argparse.Namespace, result: dict) -> dict[str, Path]:
    """The TI rasters the scenes are made with: the sample's, the tile, and the tile as a cube."""
    t0 = time.perf_counter()
    tile = cached_tile(args.cache)
    result.update(tile=str(tile), tile_bytes=tile.stat().st_size, tile_ready_s=round(time.perf_counter() - t0, 1))
    sources = {"sample": SAMPLE / "themis_ti.tif", "tile": tile}
    if args.cube:
        t0 = time.perf_counter()
        sources["cube"] = cached_cube(args.cache, tile)
        result.update(cube=str(sources["cube"]), cube_bytes=sources["cube"].stat().st_size,
                      cube_ready_s=round(time.perf_counter() - t0, 1))
    return sources


def _inits(root: Path, sources: dict[str, Path], env: dict, result: dict) -> None:
    for label, ti in sources.items():
        scene = root / f"scene_{label}"
        shutil.rmtree(scene, ignore_errors=True)
        shutil.rmtree(root / "cache", ignore_errors=True)  # the init makes its views afresh
        s, mib, _, read = child(init_args(scene, ti), env)
        result[f"init_{label}_s"], result[f"init_{label}_rss_mib"] = round(s, 2), round(mib, 1)
        result[f"init_{label}_read_mib"] = round(read / 2**20, 1)


def _runs(root: Path, sources: dict[str, Path], env: dict, repeats: int, result: dict) -> None:
    # a first run, not counted, builds what every later run reuses (the thermal lookup tables
    # in the cache, the compiled kernels); then runs alternate (sample, tile, [cube,] sample,
    # ...): the best time of each, the highest peak
    s, _, _, _ = child(["run", str(root / "scene_sample"), "-o", str(root / "run_warmup")], env)
    result["run_warmup_s"] = round(s, 2)
    for repeat in range(repeats):
        for label in sources:
            run = root / f"run_{label}"
            shutil.rmtree(run, ignore_errors=True)
            s, mib, stdout, read = child(["run", str(root / f"scene_{label}"), "-o", str(run)], env)
            if repeat == 0 or s < result[f"run_{label}_s"]:
                result[f"run_{label}_s"], result[f"run_{label}_steps_s"] = round(s, 2), steps_of(stdout)
            result[f"run_{label}_rss_mib"] = max(round(mib, 1), result.get(f"run_{label}_rss_mib", 0.0))
            result[f"run_{label}_read_mib"] = round(read / 2**20, 1)
            result.setdefault(f"run_{label}_all_s", []).append(round(s, 2))


def _run_products(root: Path, sources: dict[str, Path], result: dict) -> None:
    """What each run made: its GeoPackage's coverages, the mean THEMIS TI of its drives, Table II."""
    for label in sources:
        run = root / f"run_{label}"
        gpkg = run / "gisslip_run.gpkg"
        if gpkg.exists():
            result[f"export_{label}_bytes"] = gpkg.stat().st_size
            result[f"export_{label}_coverages"] = coverages(gpkg)
            result[f"export_{label}_s"] = result[f"run_{label}_steps_s"].get("export")
        table = run / "training_table.csv"
        if table.exists():
            import pandas as pd

            result[f"run_{label}_ti_themis_mean"] = float(pd.read_csv(table)["ti_themis"].mean())
        table2 = run / "table2.json"
        if table2.exists():
            result[f"run_{label}_table2_rmse"] = json.loads(table2.read_text())["rmse"]


def _ratios(sources: dict[str, Path], result: dict) -> None:
    """Whether each export is clipped to the scene, and the figures against their goals."""
    with __import__("rasterio").open(SAMPLE / "dtm.tif") as ds:
        scene_bounds = list(ds.bounds)
    result.update({
        "scene_bounds": scene_bounds,
        "export_clipped_to_scene": {label: bool(result.get(f"export_{label}_coverages")) and all(
            max(abs(a - b) for a, b in zip(c["bounds"], scene_bounds, strict=True)) < 1e-6
            for c in result[f"export_{label}_coverages"].values()) for label in sources},
        "init_ratio_to_goal_s": result["init_tile_s"] / GOAL_INIT_S,
        "init_ratio_to_goal_rss": result["init_tile_rss_mib"] / GOAL_INIT_MIB,
        "run_ratio_tile_to_sample": result["run_tile_s"] / result["run_sample_s"],
        "run_ratio_to_goal": result["run_tile_s"] / result["run_sample_s"] / GOAL_RUN_RATIO,
        "run_ratio_to_goal_rss": result["run_tile_rss_mib"] / GOAL_RUN_MIB,
        "goals": {"init_s": GOAL_INIT_S, "init_rss_mib": GOAL_INIT_MIB, "run_ratio": GOAL_RUN_RATIO,
                  "run_rss_mib": GOAL_RUN_MIB},
        "cpu_count": os.cpu_count()})


def _print_summary(sources: dict[str, Path], result: dict) -> None:
    print(f"tile: {result['tile']} ({result['tile_bytes'] / 2**30:.2f} GiB, ready in {result['tile_ready_s']:.0f} s)")
    for label in sources:
        print(f"{label:>6}: init {result[f'init_{label}_s']:.2f} s {result[f'init_{label}_rss_mib']:.0f} MiB "
              f"(read {result[f'init_{label}_read_mib']:.0f} MiB); run {result[f'run_{label}_s']:.1f} s "
              f"{result[f'run_{label}_rss_mib']:.0f} MiB (read {result[f'run_{label}_read_mib']:.0f} MiB); "
              f"export {result.get(f'export_{label}_bytes', 0) / 2**20:.1f} MiB in {result.get(f'export_{label}_s')} s")
    print(f"run with the tile / with the sample's raster: {result['run_ratio_tile_to_sample']:.2f} (goal <= 1.25); "
          f"export clipped to the scene: {result['export_clipped_to_scene']}")


def main() -> dict:
    args = _arguments()
    root = args.keep or Path(tempfile.mkdtemp(prefix="gisslip_themis_"))
    env = {**os.environ, "GISSLIP_PROGRESS": "lines", "GISSLIP_CACHE": str(root / "cache")}
    result: dict = {}
    sources = _sources(args, result)
    _inits(root, sources, env, result)
    _runs(root, sources, env, args.repeats, result)
    _run_products(root, sources, result)
    _ratios(sources, result)
    write_results("bench_themis_tile", result)
    _print_summary(sources, result)
    if args.keep is None:
        shutil.rmtree(root, ignore_errors=True)
    return result


if __name__ == "__main__":
    main()
