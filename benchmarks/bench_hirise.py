"""Benchmark HiRISE products as published: ``gisslip init`` and the export with an orthoimage of 16x its DTM's cells.

A DTM of the real DTEED size (8,252 x 3,504 PC_REAL, 28.9 M cells, its attached label built from
the real DTEED label's keywords, on the 1 m grid of the Jezero orthoimages' frame), and the RED
orthoimage over it at 0.25 m (33,008 x 14,016 = 462.6 M pixels, 16x the DTM's cells), in two
published forms: the JPEG 2000 file with the real detached label (its LINES/LINE_SAMPLES edited
to this size), and the uncompressed 8-bit image the label's UNCOMPRESSED_FILE describes (a
detached PDS3 label of its own). Each is measured in a fresh process (wall time, peak RSS):

1. ``init``: ``gisslip init SCENE --dtm DTM --ortho ORTHO`` (every file opened and checked);
2. ``export_geotiff``: :func:`gisslip.export.export_rasters` of the scene's ortho (plain GeoTIFF);
3. ``export_gpkg``: :func:`gisslip.export.export_layers` of the DTM and the ortho into one
   GeoPackage, without overviews (``--skip-gpkg`` leaves it out: it encodes every tile).

Goal (issue 23): neither reads the ortho whole, so the peak RSS stays far below the ortho's
462 MB of pixels. Run ``python benchmarks/bench_hirise.py [--dir DIR]``; results are printed and
written to ``benchmarks/results/bench_hirise.json``.
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import write_results  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "tests" / "data" / "pds" / "hirise"
DTM_LINES, DTM_SAMPLES = 8252, 3504
SCALE = 4  # ortho pixels per DTM pixel, each way (1 m DTM, 0.25 m ortho)
RED = "ESP_022680_1985_RED_A_01_ORTHO"


def set_keyword(text: str, key: str, value: str) -> str:
    new, n = re.subn(rf"(?m)^(\s*{re.escape(key)}\s*=\s*)[^\r\n]*", lambda m: m.group(1) + value, text, count=1)
    assert n == 1, key
    return new


def write_dtm(folder: Path) -> Path:
    """The attached-label DTM: the DTEED label's keywords on the IRB orthoimage's 1 m frame, then the elevations."""
    import numpy as np

    record = gzip.decompress((DATA / "DTEED_029716_1980_029426_1980_A02.LBL.gz").read_bytes())
    text = record.decode("ascii").rstrip("\0 ")
    for key, value in {"CENTER_LONGITUDE": "77.44 <DEG>", "MAP_SCALE": "1.0097038146737 <METERS/PIXEL>",
                       "SAMPLE_PROJECTION_OFFSET": "3916.5 <PIXEL>", "LINE_PROJECTION_OFFSET": "1077902.5 <PIXEL>",
                       "PRODUCT_ID": '"DTEEC_022680_1985_022746_1985_A01"'}.items():
        text = set_keyword(text, key, value)
    label = text.encode("ascii").ljust(len(record), b" ")
    assert len(label) == len(record) == DTM_SAMPLES * 4
    path = folder / "DTEEC_022680_1985_022746_1985_A01.IMG"
    with open(path, "wb") as fh:
        fh.write(label)
        c = np.arange(DTM_SAMPLES)[None, :]
        for start in range(0, DTM_LINES, 1024):  # a block of lines at a time, vectorised
            r = np.arange(start, min(start + 1024, DTM_LINES))[:, None]
            z = -2500.0 + 0.02 * r + 0.01 * c + 5 * np.sin(r / 90.0) * np.cos(c / 70.0)
            fh.write(z.astype("<f4").tobytes())
    return path


def write_ortho(folder: Path) -> tuple[Path, Path]:
    """The RED ortho at 16x the DTM's cells: the raw 8-bit image (with a PDS3 label of its own) and its JPEG 2000
    file (with the real label, sizes edited)."""
    import numpy as np
    import rasterio.shutil

    lines, samples = DTM_LINES * SCALE, DTM_SAMPLES * SCALE
    raw = folder / f"{RED}.IMG"
    rng = np.random.default_rng(23)
    with open(raw, "wb") as fh:
        c = np.arange(samples)[None, :]
        for start in range(0, lines, 2048):
            r = np.arange(start, min(start + 2048, lines))[:, None]
            dn = 128 + 60 * np.sin(r / 300.0) * np.cos(c / 170.0) + rng.normal(0, 4, (len(r), samples))
            dn = np.clip(dn, 1, 255).astype(np.uint8)
            dn[:, :64] = 0  # CORE_NULL margin
            fh.write(dn.tobytes())
    text = (DATA / f"{RED}.LBL").read_text()
    edits = {"LINES": str(lines), "LINE_SAMPLES": str(samples), "LINE_LAST_PIXEL": str(lines),
             "SAMPLE_LAST_PIXEL": str(samples), "RECORD_BYTES": f"{samples} <BYTES>", "FILE_RECORDS": str(lines)}
    for key, value in edits.items():
        text = set_keyword(text, key, value)
    jp2_label = folder / f"{RED}.LBL"
    jp2_label.write_text(text)
    # the uncompressed product: the label's UNCOMPRESSED_FILE as a plain detached label
    start, end = "    OBJECT = IMAGE\n", "    END_OBJECT = IMAGE\n"
    image = text[text.index(start):text.index(end) + len(end)]
    head = text[:text.index("/* The JPEG2000 image data file")]
    raw_label = folder / f"{RED}_IMG.LBL"
    raw_label.write_text(head.replace("PDS_VERSION_ID            = PDS3",
                                      f"PDS_VERSION_ID            = PDS3\nRECORD_TYPE = FIXED_LENGTH\n"
                                      f"RECORD_BYTES = {samples}\nFILE_RECORDS = {lines}\n^IMAGE = \"{raw.name}\"", 1)
                         + image.replace("    OBJECT = IMAGE", "OBJECT = IMAGE").replace("    END_OBJECT", "END_OBJECT")
                         + "END\n")
    vrt = folder / "raw.vrt"
    vrt.write_text(f'<VRTDataset rasterXSize="{samples}" rasterYSize="{lines}"><VRTRasterBand dataType="Byte" '
                   f'band="1" subClass="VRTRawRasterBand"><SourceFilename relativetoVRT="1">{raw.name}'
                   f'</SourceFilename><ImageOffset>0</ImageOffset><PixelOffset>1</PixelOffset>'
                   f'<LineOffset>{samples}</LineOffset></VRTRasterBand></VRTDataset>')
    t = time.perf_counter()
    rasterio.shutil.copy(vrt, folder / f"{RED}.JP2", driver="JP2OpenJPEG", QUALITY=100, REVERSIBLE="YES",
                         BLOCKXSIZE=1024, BLOCKYSIZE=1024, RESOLUTIONS=7)
    print(f"  JPEG 2000 written in {time.perf_counter() - t:.1f} s", flush=True)
    return jp2_label, raw_label


CHILD = """
import json, sys, time
sys.path.insert(0, {bench!r})
from _common import peak_rss_mib
t = time.perf_counter()
{code}
print(json.dumps({{"wall_s": round(time.perf_counter() - t, 2), "peak_rss_mib": round(peak_rss_mib(), 1)}}))
"""


def measure(code: str, cache: Path, gdal_cachemax: str | None = None) -> dict[str, float]:
    env = dict(os.environ, GISSLIP_PROGRESS="0", GISSLIP_CACHE=str(cache))
    if gdal_cachemax:  # GDAL's block cache (5 % of the RAM by default) is part of the peak RSS
        env["GDAL_CACHEMAX"] = gdal_cachemax
    proc = subprocess.run([sys.executable, "-W", "ignore", "-c", CHILD.format(bench=str(Path(__file__).parent),
                                                                               code=code)],
                          capture_output=True, text=True, env=env, timeout=3600)
    if proc.returncode != 0:
        raise SystemExit(proc.stderr[-3000:])
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", type=Path, help="work folder (kept; its files are reused when there)")
    ap.add_argument("--skip-gpkg", action="store_true", help="leave out the GeoPackage export")
    ap.add_argument("--gdal-cachemax", help="GDAL_CACHEMAX of the measured processes (e.g. 256 MB); GDAL's default "
                    "when not given")
    args = ap.parse_args()
    folder = args.dir or Path(tempfile.mkdtemp(prefix="bench_hirise_"))
    folder.mkdir(parents=True, exist_ok=True)
    dtm = folder / "DTEEC_022680_1985_022746_1985_A01.IMG"
    if not dtm.exists():
        print("writing the DTM ...", flush=True)
        write_dtm(folder)
    jp2_label, raw_label = folder / f"{RED}.LBL", folder / f"{RED}_IMG.LBL"
    if not (folder / f"{RED}.JP2").exists():
        print("writing the orthoimage ...", flush=True)
        jp2_label, raw_label = write_ortho(folder)
    results: dict[str, object] = {"dtm_cells": DTM_LINES * DTM_SAMPLES,
                                  "ortho_pixels": DTM_LINES * DTM_SAMPLES * SCALE * SCALE,
                                  "ortho_jp2_mib": round((folder / f"{RED}.JP2").stat().st_size / 2**20, 1),
                                  "gdal_cachemax": args.gdal_cachemax or "GDAL default (5 % of RAM)",
                                  "load_average": os.getloadavg()}
    for form, ortho in (("jp2", jp2_label), ("img", raw_label)):
        scene = folder / f"scene_{form}"
        code = (f"from gisslip.cli import main\nassert main(['init', {str(scene)!r}, '--dtm', {str(dtm)!r}, "
                f"'--ortho', {str(ortho)!r}, '--force']) == 0")
        results[f"init_{form}"] = measure(code, folder / "cache", args.gdal_cachemax)
        print(f"init ({form}): {results[f'init_{form}']}", flush=True)
        code = (f"from gisslip.scene import Scene\nfrom gisslip.export import export_rasters\n"
                f"import shutil; shutil.rmtree({str(folder / 'tif')!r}, ignore_errors=True)\n"
                f"export_rasters({{'ortho': Scene.open({str(scene)!r})['ortho']}}, {str(folder / 'tif')!r}, cog=False)")
        results[f"export_geotiff_{form}"] = measure(code, folder / "cache", args.gdal_cachemax)
        print(f"export GeoTIFF ({form}): {results[f'export_geotiff_{form}']}", flush=True)
        if not args.skip_gpkg and form == "jp2":
            code = (f"from gisslip.scene import Scene\nfrom gisslip.export import export_layers\n"
                    f"s = Scene.open({str(scene)!r})\n"
                    f"export_layers({{'dtm': s['dtm'], 'ortho': s['ortho']}}, {str(folder / 'out.gpkg')!r}, "
                    f"overviews=False)")
            results[f"export_gpkg_{form}"] = measure(code, folder / "cache", args.gdal_cachemax)
            print(f"export GeoPackage ({form}): {results[f'export_gpkg_{form}']}", flush=True)
    print(write_results("bench_hirise", results))


if __name__ == "__main__":
    main()
