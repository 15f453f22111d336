"""A small synthetic scene folder for the viewer's tests and benchmark (not sample data).

Every layer kind the viewer draws: a DTM (a tilted plane with a hill), an 8-bit ortho, terrain
classes, a coarse TI raster, a traverse, poses, drives with sites, GTS footprints with TI fits
and their temperature series, and a fitted two-expert slip model.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["make_scene", "fit_model", "hill_z"]

#: The DTM: z = Z0 + DZDX * x + DZDY * y + hill, local metres (origin at the DTM centre).
Z0, DZDX, DZDY = -4500.0, 0.05, -0.02
HILL_H, HILL_R, HILL_XY = 25.0, 60.0, (40.0, 30.0)


def hill_z(x: Any, y: Any) -> np.ndarray:
    """Elevation of the synthetic DTM at scene-CRS (x, y), metres (the exact surface)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    r2 = (x - HILL_XY[0]) ** 2 + (y - HILL_XY[1]) ** 2
    return Z0 + DZDX * x + DZDY * y + HILL_H * np.exp(-r2 / (2 * HILL_R ** 2))


def make_scene(folder: str | Path, *, size: int = 400, res: float = 1.0, n_footprints: int = 24,
               seed: int = 0) -> Path:
    """Write the synthetic scene into ``folder`` (``scene.toml`` and its layers); return the folder."""
    import geopandas as gpd
    import shapely

    from gisslip.scene import write_manifest
    from gisslip.testing import SCENE_CRS
    from gisslip.vector_io import write_vector

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    half = size * res / 2
    _write_rasters(folder, size, res, rng)
    # traverse: a path from west to east, through the middle
    px = np.linspace(-0.8 * half, 0.8 * half, 40)
    py = 0.3 * half * np.sin(px / half * 3)
    sols = np.repeat(np.arange(100, 110), 4)
    trav = gpd.GeoDataFrame({"sol": np.arange(100, 110)},
                            geometry=[shapely.LineString(np.column_stack([px[i * 4:i * 4 + 5], py[i * 4:i * 4 + 5]]))
                                      for i in range(10) if len(px[i * 4:i * 4 + 5]) >= 2], crs=SCENE_CRS)
    write_vector(trav, folder / "traverse.gpkg")
    poses = gpd.GeoDataFrame({"pose_id": np.arange(40), "sol": sols, "site": np.repeat(np.arange(1, 6), 8),
                              "x": px, "y": py, "z": hill_z(px, py), "yaw_deg": 90.0, "pitch_deg": 0.0,
                              "roll_deg": 0.0}, geometry=shapely.points(px, py), crs=SCENE_CRS)
    write_vector(poses, folder / "poses.gpkg")
    seg = [shapely.LineString([(px[i], py[i]), (px[i + 1], py[i + 1])]) for i in range(39)]
    slope = rng.uniform(-5, 15, 39)
    drives = gpd.GeoDataFrame({
        "drive_id": np.arange(39), "site": np.where(np.arange(39) < 20, "Hidden Valley", "Pahrump Hills"),
        "sol": sols[:39], "slope_deg": slope, "slip_pct": np.clip(5 + 3 * slope + rng.normal(0, 5, 39), -100, 100),
        "length_m": [g.length for g in seg], "heading_deg": 90.0}, geometry=seg, crs=SCENE_CRS)
    write_vector(drives, folder / "drives.gpkg")
    _write_footprints(folder, px, py, sols, n_footprints, half, rng)
    write_manifest(folder, {
        "dtm": {"plugin": "hirise_dtm", "path": "dtm.tif"},
        "ortho": {"plugin": "hirise_ortho", "path": "ortho.tif"},
        "classes": {"plugin": "terrain_classes", "path": "classes.tif"},
        "themis_ti": {"plugin": "themis_ti", "path": "themis_ti.tif"},
        "traverse": {"plugin": "traverse", "path": "traverse.gpkg"},
        "poses": {"plugin": "poses", "path": "poses.gpkg"},
        "drives": {"plugin": "drives", "path": "drives.gpkg"},
        "gts_footprints": {"plugin": "gts_footprints", "path": "footprints.gpkg"},
        "gts_series": {"plugin": "gts_series", "path": "gts_series.csv"},
    }, name="synthetic viewer scene")
    return folder


def _write_rasters(folder: Path, size: int, res: float, rng: np.random.Generator) -> None:
    """DTM, ortho, terrain classes and a coarse TI raster."""
    from rasterio.transform import from_origin

    from gisslip.raster_io import write_raster
    from gisslip.testing import SCENE_CRS

    half = size * res / 2
    x0, y0 = -half, half
    xs = x0 + (np.arange(size) + 0.5) * res
    ys = y0 - (np.arange(size) + 0.5) * res
    X, Y = np.meshgrid(xs, ys)
    Z = hill_z(X, Y).astype(np.float32)
    t = from_origin(x0, y0, res, res)
    write_raster(folder / "dtm.tif", Z, transform=t, crs=SCENE_CRS, nodata=-3.4e38, plugin="hirise_dtm")
    ortho = np.clip(120 + 60 * np.sin(X / 9.0) * np.cos(Y / 13.0) + rng.normal(0, 10, X.shape), 0, 255)
    write_raster(folder / "ortho.tif", ortho.astype(np.uint8), transform=t, crs=SCENE_CRS, plugin="hirise_ortho")
    classes = np.where(X < -half / 3, 1, np.where(X < half / 3, 2, 5)).astype(np.uint8)
    classes[(X - 40) ** 2 + (Y - 30) ** 2 < 30 ** 2] = 4
    write_raster(folder / "classes.tif", classes, transform=t, crs=SCENE_CRS, nodata=0, plugin="terrain_classes")
    tres = 20 * res
    tn = int(np.ceil(size * res / tres))
    txs = x0 + (np.arange(tn) + 0.5) * tres
    TX, TY = np.meshgrid(txs, y0 - (np.arange(tn) + 0.5) * tres)
    ti = (40 + 300 * (TX + half) / (2 * half) + rng.normal(0, 5, TX.shape)).astype(np.float32)
    write_raster(folder / "themis_ti.tif", ti, transform=from_origin(x0, y0, tres, tres), crs=SCENE_CRS,
                 nodata=-1.0, plugin="themis_ti")


def _write_footprints(folder: Path, px: np.ndarray, py: np.ndarray, sols: np.ndarray, n_footprints: int,
                      half: float, rng: np.random.Generator) -> None:
    """GTS footprints beside the traverse and their brightness-temperature series."""
    import geopandas as gpd
    import pandas as pd
    import shapely

    from gisslip.testing import SCENE_CRS
    from gisslip.vector_io import write_csv, write_vector

    # footprints: ellipses beside the traverse, ~100 m2, each with a fitted TI
    idx = np.linspace(0, 39, n_footprints).astype(int)
    cx, cy = px[idx] + 6.0, py[idx] - 4.0
    ell = [shapely.affinity.rotate(shapely.affinity.scale(shapely.Point(a, b).buffer(1.0, 16), 7.0, 4.5), 30)
           for a, b in zip(cx, cy, strict=True)]
    fp_ti = 40 + 300 * (cx + half) / (2 * half)
    fps = gpd.GeoDataFrame({"footprint_id": [f"fp{i:03d}" for i in range(n_footprints)], "sol": sols[idx],
                            "ti": fp_ti, "albedo": 0.22, "ti_low": fp_ti * 0.9, "ti_high": fp_ti * 1.1,
                            "rms_k": 1.1, "ls_deg": 150.0},
                           geometry=ell, crs=SCENE_CRS)
    write_vector(fps, folder / "footprints.gpkg")
    rows = []
    for i, fid in enumerate(fps["footprint_id"]):
        h = np.sort(rng.uniform(0, 24, 400))
        amp = 70 * (200 / fp_ti[i]) ** 0.5
        temp = 215 + amp * np.clip(np.cos((h - 13) / 24 * 2 * np.pi), -0.4, 1) + rng.normal(0, 1.0, h.size)
        rows.append(pd.DataFrame({"footprint_id": fid, "ltst_h": h, "brightness_temp_k": temp, "sol": sols[idx[i]]}))
    write_csv(pd.concat(rows), folder / "gts_series.csv")


def fit_model(seed: int = 0):
    """A two-expert MixtureOfExperts fitted on synthetic drives (low TI slips more)."""
    from gisslip.slip import MixtureOfExperts

    rng = np.random.default_rng(seed)
    ti = rng.uniform(30, 350, 300)
    slope = rng.uniform(-5, 16, 300)
    slip = np.where(ti < 150, 12 + 4.5 * slope, 2 + 1.0 * slope) + rng.normal(0, 3, 300)
    return MixtureOfExperts(n_experts=2, degree=3, n_init=2).fit(slope, np.clip(slip, -100, 100), ti)
