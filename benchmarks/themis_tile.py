"""A THEMIS quantitative TI mosaic tile of the published size and layout, built window by window.

``THEMIS_TI_Mosaic_Quant_30S120E_100mpp.tif`` (USGS/ASU, the tile Gale lies in): 35,565 x 17,783
float32 cells of 100 m, LZW, 256 x 256 internal tiles, Mars equirectangular (centre longitude 0)
on the 3,396,190 m sphere, nodata -3.4028226550889045e+38, 30 S to 0 and 120 E to 180 E. Its
values here are made: a smooth regional TI between about 150 and 900 with 3 % cell-to-cell noise
(which, as in the real tiles, LZW cannot compress: the file is about 2.6 GB), a strip of nodata
along the tile's south edge (the real tiles have gaps), and under the sample scene cells that
GDAL's bilinear warp turns back into the sample's own THEMIS TI (within about 2.5 units a cell:
the warper approximates the transform to 1/8 cell), so a run with the tile is comparable with
a run with ``sample_data/themis_ti.tif``. Every strip of 256 rows is made and written on its own
(bounded memory).

Used by ``bench_themis_tile.py``; ``python benchmarks/themis_tile.py OUT.tif [--width W --height H]``
builds one alone.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
#: The published tile's name, shape and grid.
TILE_NAME = "THEMIS_TI_Mosaic_Quant_30S120E_100mpp.tif"
WIDTH, HEIGHT = 35_565, 17_783
RES_M = 100.0
RADIUS_M = 3_396_190.0
WEST_LON_DEG, NORTH_LAT_DEG = 120.0, 0.0
NODATA = -3.4028226550889045e38
#: Bumped when the content changes: a cached tile of another version is rebuilt.
VERSION = "2"


def tile_crs():
    """Mars equirectangular, centre longitude 0, on the 3,396,190 m sphere (``IAU_2015:49910``)."""
    from gisslip.crs import DEFAULT_PROJECTED

    return DEFAULT_PROJECTED


def tile_transform(west_lon_deg: float = WEST_LON_DEG, north_lat_deg: float = NORTH_LAT_DEG, res_m: float = RES_M):
    from affine import Affine

    m_per_deg = math.pi * RADIUS_M / 180.0
    return Affine(res_m, 0.0, west_lon_deg * m_per_deg, 0.0, -res_m, north_lat_deg * m_per_deg)


def regional_ti(x: np.ndarray, y: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Plausible TI at cell centres (x: columns' eastings, y: rows' northings, metres): smooth
    terms at 300, 60 and 12 km times 3 % noise, float32, within 20-3016."""
    xx, yy = x[None, :] / 1000.0, y[:, None] / 1000.0
    field = (420.0 + 180.0 * np.sin(xx / 300.0 + 1.3) * np.cos(yy / 260.0)
             + 90.0 * np.sin(xx / 60.0) * np.sin(yy / 75.0 + 0.7) + 45.0 * np.cos(xx / 12.0 + yy / 17.0))
    noise = 1.0 + 0.03 * rng.standard_normal(field.shape, dtype=np.float32)
    return np.clip(field * noise, 20.0, 3016.0).astype(np.float32)


def build_tile(path: Path, *, width: int = WIDTH, height: int = HEIGHT, transform=None, block: int = 256,
               sample: Path | None = REPO / "sample_data" / "themis_ti.tif", nodata_rows: int | None = None,
               seed: int = 23, compress: str = "lzw") -> Path:
    """Write the tile at ``path`` (atomically), strip by strip of ``block`` rows.

    ``sample``: a TI raster whose values the part of the tile under it gives back when warped
    bilinearly onto its grid (:func:`_sample_cells`). ``nodata_rows``: rows of nodata along the
    south edge (default 1 % of the height).
    """
    import rasterio
    from rasterio.windows import Window

    from gisslip._atomic import atomic_path

    transform = transform if transform is not None else tile_transform()
    crs = tile_crs()
    nodata_rows = height // 100 if nodata_rows is None else nodata_rows
    under = _sample_cells(sample, transform, crs) if sample is not None else None
    profile = {"driver": "GTiff", "width": width, "height": height, "count": 1, "dtype": "float32", "crs": crs,
               "transform": transform, "nodata": NODATA, "tiled": True, "blockxsize": block, "blockysize": block,
               "compress": compress, "bigtiff": "yes", "num_threads": "2"}
    x = transform.c + (np.arange(width) + 0.5) * transform.a
    with atomic_path(path) as tmp, rasterio.open(tmp, "w", **profile) as ds:
        ds.update_tags(GISSLIP_BENCH_TILE=VERSION)
        for r0 in range(0, height, block):
            rows = min(block, height - r0)
            y = transform.f + (r0 + np.arange(rows) + 0.5) * transform.e
            strip = regional_ti(x, y, np.random.default_rng([seed, r0]))
            strip[max(0, height - nodata_rows - r0):] = NODATA
            if under is not None:
                _paste(strip, r0, under)
            ds.write(strip, 1, window=Window(0, r0, width, rows))
    return path


def _sample_cells(sample: Path, transform, crs, damping: float = 0.01):
    """(window, cells) of the tile under ``sample`` such that GDAL's bilinear warp of the tile
    back onto the sample's grid gives the sample's values (least squares over the bilinear
    weights, damped towards a plain bilinear resampling of the sample), so a run with the tile
    matches a run with the sample's own raster up to the warper's 1/8-cell approximation."""
    import rasterio
    from rasterio.enums import Resampling
    from rasterio.warp import reproject, transform_bounds
    from rasterio.windows import Window, from_bounds
    from rasterio.windows import transform as window_transform
    from scipy.sparse import csr_matrix, identity, vstack
    from scipy.sparse.linalg import lsqr

    from gisslip.crs import transformer

    with rasterio.open(sample) as src:
        values = src.read(1, masked=True).filled(np.nan).astype(np.float64)
        b = transform_bounds(src.crs, crs, *src.bounds, densify_pts=21)
        f = from_bounds(*b, transform=transform)
        c0, r0 = math.floor(f.col_off) - 2, math.floor(f.row_off) - 2
        win = Window(c0, r0, math.ceil(f.col_off + f.width) + 2 - c0, math.ceil(f.row_off + f.height) + 2 - r0)
        h, w = int(win.height), int(win.width)
        guess = np.full((h, w), np.nan)
        reproject(values, guess, src_transform=src.transform, src_crs=src.crs, src_nodata=np.nan,
                  dst_transform=window_transform(win, transform), dst_crs=crs, dst_nodata=np.nan,
                  resampling=Resampling.bilinear)
        rows, cols = np.mgrid[0:src.height, 0:src.width]
        x, y = src.transform * (cols.ravel() + 0.5, rows.ravel() + 0.5)
        tx, ty = transformer(src.crs, crs).transform(x, y)
    u, v = ~window_transform(win, transform) * (np.asarray(tx), np.asarray(ty))
    u, v = u - 0.5, v - 0.5  # from cell centres
    i0, j0 = np.floor(u).astype(int), np.floor(v).astype(int)
    fu, fv = u - i0, v - j0
    ok = np.isfinite(values.ravel())
    eq = np.flatnonzero(ok)
    data, ii, jj = [], [], []
    for di, dj, wgt in ((0, 0, (1 - fu) * (1 - fv)), (1, 0, fu * (1 - fv)), (0, 1, (1 - fu) * fv), (1, 1, fu * fv)):
        data.append(wgt[eq]), ii.append(np.arange(eq.size)), jj.append((j0[eq] + dj) * w + i0[eq] + di)
    a = csr_matrix((np.concatenate(data), (np.concatenate(ii), np.concatenate(jj))), shape=(eq.size, h * w))
    t0 = np.where(np.isfinite(guess), guess, np.nanmean(values)).ravel()
    rhs = np.concatenate([values.ravel()[eq], damping * t0])
    cells = lsqr(vstack([a, damping * identity(h * w)]).tocsr(), rhs, atol=1e-10, btol=1e-10)[0]
    cells = np.clip(cells, 20.0, 3016.0).reshape(h, w).astype(np.float32)
    cells[~np.isfinite(guess)] = np.nan
    return win, cells


def _paste(strip: np.ndarray, r0: int, under) -> None:
    """Put the resampled sample cells (where valid) into a strip starting at row ``r0``."""
    win, values = under
    a, b = max(r0, int(win.row_off)), min(r0 + strip.shape[0], int(win.row_off + win.height))
    if a >= b:
        return
    part = values[a - int(win.row_off):b - int(win.row_off)]
    c0 = int(win.col_off)
    target = strip[a - r0:b - r0, c0:c0 + part.shape[1]]
    ok = np.isfinite(part)
    target[ok] = part[ok]


def cached_tile(folder: Path) -> Path:
    """The published-size tile in ``folder``, built once (rebuilt when its version changed)."""
    import rasterio

    path = folder / TILE_NAME
    if path.exists():
        with rasterio.open(path) as ds:
            if ds.tags().get("GISSLIP_BENCH_TILE") == VERSION and ds.shape == (HEIGHT, WIDTH):
                return path
    folder.mkdir(parents=True, exist_ok=True)
    return build_tile(path)


def cached_cube(folder: Path, tile: Path, *, block: int = 256) -> Path:
    """The tile as an ISIS3 cube (the masters' format: raw float32 with an attached label, written
    by GDAL's ISIS3 driver), built from the tile strip by strip, once."""
    import rasterio
    from rasterio.windows import Window

    from gisslip._atomic import atomic_path

    path = folder / (Path(TILE_NAME).stem + ".cub")
    stamp = folder / (path.name + ".version")
    if path.exists() and stamp.exists() and stamp.read_text() == VERSION + tile.name:
        return path
    with rasterio.open(tile) as src:
        profile = {"driver": "ISIS3", "width": src.width, "height": src.height, "count": 1, "dtype": "float32",
                   "crs": src.crs, "transform": src.transform, "nodata": NODATA, "TARGET_NAME": "Mars"}
        with atomic_path(path) as tmp, rasterio.open(tmp, "w", **profile) as dst:
            for r0 in range(0, src.height, block):
                win = Window(0, r0, src.width, min(block, src.height - r0))
                dst.write(src.read(1, window=win), 1, window=win)
    stamp.write_text(VERSION + tile.name)
    return path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", type=Path)
    p.add_argument("--width", type=int, default=WIDTH)
    p.add_argument("--height", type=int, default=HEIGHT)
    args = p.parse_args()
    build_tile(args.out, width=args.width, height=args.height)


if __name__ == "__main__":
    main()
