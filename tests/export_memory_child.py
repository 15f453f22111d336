"""Child process of ``tests/test_export_memory.py``: a risk map of 10^8 cells rendered, a raster of
10^8 cells exported, each stage's peak resident memory measured.

``python export_memory_child.py FOLDER SIDE`` makes, in FOLDER:

1. a SIDE x SIDE DTM (1 m cells, Float32, 512-cell tiles) that is nodata but for a 1024 x 1024
   patch, a 100 m TI raster over it and a fitted two-expert model, and renders the risk map of
   every cell through :func:`gisslip.riskmap.render` (one kernel thread). The DTM is written
   sparse (GDAL's ``SPARSE_OK``: blocks never written are not stored and read as nodata), so
   making it costs nothing; the render still reads, computes, encodes and writes every cell
   of its five bands;
2. a SIDE x SIDE Float32 raster whose every cell is valid and equal (its tiles read and encode
   fast), exported to a GeoPackage coverage with its overviews by
   :func:`gisslip.export.export_layers`: every cell is valid, so statistics samples that kept
   their strips' arrays alive would hold the whole raster.

It prints one JSON line: for each stage the resident memory at its start and its peak
(``VmHWM``, reset at the start: :func:`gisslip.memory.reset_peak_rss`), MiB, and its seconds.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

#: The valid patch of the DTM, cells on a side.
PATCH = 1024
NODATA = -3.4e38
#: Tiles of the rasters made here, cells on a side.
BLOCK = 512


def rss_mib() -> float:
    """This process's resident memory now (``VmRSS``), MiB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def _profile(side: int, **more):
    from rasterio.transform import from_origin

    from gisslip.testing import SCENE_CRS

    return dict(driver="GTiff", width=side, height=side, count=1, dtype="float32", crs=SCENE_CRS,
                transform=from_origin(0.0, float(side), 1.0, 1.0), nodata=NODATA, tiled=True, blockxsize=BLOCK,
                blockysize=BLOCK, compress="deflate", **more)


def render_inputs(folder: Path, side: int) -> tuple[Path, Path, Path]:
    import numpy as np
    import rasterio
    from rasterio.transform import from_origin
    from rasterio.windows import Window

    from gisslip.slip import MixtureOfExperts
    from gisslip.testing import SCENE_CRS

    dtm = folder / "dtm.tif"
    y, x = np.mgrid[0:PATCH, 0:PATCH].astype(np.float32)
    patch = (-4500.0 + 0.05 * x - 0.03 * y + 2.0 * np.sin(x / 40.0) * np.cos(y / 55.0)).astype(np.float32)
    with rasterio.open(dtm, "w", **_profile(side, SPARSE_OK=True)) as ds:
        ds.update_tags(GISSLIP_LAYER="hirise_dtm")
        ds.write(patch, 1, window=Window(side // 2, side // 2, PATCH, PATCH))
    ti = folder / "ti.tif"
    n = max(2, side // 100)
    values = np.linspace(40.0, 400.0, n * n, dtype=np.float32).reshape(n, n)
    with rasterio.open(ti, "w", driver="GTiff", width=n, height=n, count=1, dtype="float32", crs=SCENE_CRS,
                       transform=from_origin(0.0, float(side), side / n, side / n), nodata=float("nan")) as ds:
        ds.write(values, 1)
    rng = np.random.default_rng(0)
    slope, ti_rows = rng.uniform(-15, 15, 400), rng.uniform(40, 400, 400)
    slip = np.clip(np.where(ti_rows < 150, 3.0, 1.0) * np.abs(slope) + rng.normal(0, 3, 400), -100, 100)
    model = folder / "model.json"
    MixtureOfExperts(n_experts=2, random_state=0).fit(slope, slip, ti_rows).save(model)
    return dtm, ti, model


def constant_raster(path: Path, side: int) -> Path:
    import numpy as np
    import rasterio
    from rasterio.windows import Window

    block = np.full((BLOCK, BLOCK), -4500.0, np.float32)
    with rasterio.open(path, "w", **_profile(side)) as ds:
        ds.update_tags(GISSLIP_LAYER="hirise_dtm")
        for r in range(0, side, BLOCK):
            for c in range(0, side, BLOCK):
                h, w = min(BLOCK, side - r), min(BLOCK, side - c)
                ds.write(block[:h, :w], 1, window=Window(c, r, w, h))
    return path


def main(folder: Path, side: int) -> dict:
    import sqlite3
    import warnings

    import rasterio

    from gisslip import riskmap
    from gisslip.export import export_layers
    from gisslip.layer import get_plugin
    from gisslip.memory import peak_rss_mib, reset_peak_rss

    figures: dict = {"cells": side * side}
    dtm, ti, model = render_inputs(folder, side)
    raster = constant_raster(folder / "constant.tif", side)
    layer = get_plugin("hirise_dtm").open(raster)
    for stage in ("render", "export"):
        start, started = rss_mib(), time.perf_counter()
        if not reset_peak_rss():
            raise RuntimeError("this system cannot reset the peak resident memory (/proc/self/clear_refs)")
        if stage == "render":
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # slopes off the model's domain: flagged, not an error
                riskmap.render(model, dtm, ti, output=folder / "risk.tif", threads=1)
        else:
            export_layers({"constant": layer}, folder / "constant.gpkg")
        figures[stage] = {"rss_start_mib": round(start, 1), "peak_mib": round(peak_rss_mib(), 1),
                          "seconds": round(time.perf_counter() - started, 2)}
    with rasterio.open(folder / "risk.tif") as ds:
        figures["risk_map"] = [ds.count, ds.height, ds.width]
    with sqlite3.connect(folder / "constant.gpkg") as con:
        figures["tiles"] = con.execute("SELECT zoom_level, count(*) FROM constant GROUP BY zoom_level "
                                       "ORDER BY zoom_level DESC").fetchall()
    return figures


if __name__ == "__main__":
    print(json.dumps(main(Path(sys.argv[1]), int(sys.argv[2]))))
