"""The sample scene's files: its layers, the generator's truth and the scene manifest.

:func:`gisslip.samplegen.build_sample` makes the data and calls these to write them (the
DTM first, as the footprints are cast on it). The grid, path, poses and sites are the
generator's own objects, read here by attribute.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import shapely

from gisslip.crs import DEFAULT_PROJECTED, from_lonlat, to_lonlat

__all__ = ["write_raster_layer", "write_layers", "waypoint_table", "write_truth", "write_sample_manifest",
           "write_mmgis_geojson"]


def write_raster_layer(path: Path, values: np.ndarray, grid: Any, plugin: str, description: str, units: str, *,
                        nodata: float, transform: Any = None) -> Path:
    from gisslip.raster_io import write_raster

    return write_raster(path, values, transform=grid.transform if transform is None else transform, crs=grid.crs,
                        nodata=nodata, plugin=plugin, descriptions=[description], units=[units])


def write_layers(out: Path, grid: Any, path: Any, poses: Any, fp: Any, series: Any, drives: Any,
                   rasters: dict[str, np.ndarray], themis_res: float) -> None:
    """Every layer file but the DTM (written first: the footprints are cast on it) and the truth."""
    from rasterio.transform import from_origin

    from gisslip.vector_io import write_csv, write_vector

    write_raster_layer(out / "ortho.tif", rasters["ortho"], grid, "hirise_ortho", "brightness", "DN", nodata=0)
    write_raster_layer(out / "terrain_classes.tif", rasters["classes"], grid, "terrain_classes", "terrain class",
                        "class", nodata=0)
    write_raster_layer(out / "themis_ti.tif", rasters["themis"], grid, "themis_ti", "thermal inertia",
                        "J m-2 K-1 s-1/2", nodata=-1.0, transform=from_origin(grid.x0, grid.y1, themis_res, themis_res))
    write_raster_layer(out / "truth_ti.tif", np.round(rasters["ti_fine"], 1).astype(np.float32), grid, "themis_ti",
                        "true thermal inertia (generator)", "J m-2 K-1 s-1/2", nodata=-1.0)
    write_mmgis_geojson(path.seg[["Length", "sol", "odometry_m", "geometry"]], out / "traverse.geojson")
    write_csv(waypoint_table(poses, grid), out / "poses.csv")
    fp_out = fp[["footprint_id", "pose_id", "sol", "terrain_class", "sand_fraction", "area_m2", "lat_deg", "ls_deg",
                 "tau", "elevation_m", "ti_true", "albedo_true", "clipped", "geometry"]].copy()
    fp_out["ti_true"] = fp_out["ti_true"].round(2)
    fp_out["albedo_true"] = fp_out["albedo_true"].round(4)
    write_vector(fp_out, out / "gts_footprints.gpkg", layer="gts_footprints")
    write_csv(series, out / "gts_series.csv.gz", compression="gzip")
    write_vector(drives, out / "drives.gpkg", layer="drives")


def waypoint_table(poses: Any, grid: Any) -> pd.DataFrame:
    """The poses as an MSL waypoint table (easting/northing in IAU_2015:49910, as the mission's files)."""
    lon, lat = to_lonlat(poses.x, poses.y, grid.crs)
    east, north = from_lonlat(lon, lat, DEFAULT_PROJECTED)
    sol = poses.sol
    return pd.DataFrame({"RMC": [f"{s}_{i}" for i, s in enumerate(sol)], "site": sol // 30,
                         "drive": np.arange(len(poses.x)), "sol": sol, "easting": np.round(east, 3),
                         "northing": np.round(north, 3), "elev_geoid": np.round(poses.z, 3), "lon": np.round(lon, 7),
                         "lat": np.round(lat, 7), "roll": np.round(poses.roll, 3), "pitch": np.round(poses.pitch, 3),
                         "yaw": np.round(poses.yaw, 3), "tilt": np.round(np.hypot(poses.roll, poses.pitch), 3)})


def write_truth(out: Path, config: Any, grid: Any, sites: list[Any], site_ti: np.ndarray) -> None:
    from gisslip._atomic import write_text_atomic

    truth = {
        "seed": config.seed, "config": dataclasses.asdict(config), "crs_wkt": grid.crs.to_wkt(),
        "ti_threshold": config.ti_threshold,
        "slip_curves": {"loose": "80 * (1 - exp(-(slope + 2) / 3))", "compact": "3 + 2 slope + 0.16 slope |slope|"},
        "sites": [{"site": site.spec.key, "x": site.x, "y": site.y, "sand_ti": float(site_ti[k]),
                   "ti_gts_table_i": site.spec.ti_gts, "ti_themis_table_i": site.spec.ti_themis,
                   "loose": site.loose, "site_effect_pct": site.site_effect}
                  for k, site in enumerate(sites)],
    }
    write_text_atomic(out / "truth.json", json.dumps(truth, indent=2, default=float) + "\n")


def write_sample_manifest(out: Path) -> None:
    from gisslip.scene import write_manifest

    write_manifest(out, {
        "dtm": {"plugin": "hirise_dtm", "path": "dtm.tif"},
        "ortho": {"plugin": "hirise_ortho", "path": "ortho.tif"},
        "terrain_classes": {"plugin": "terrain_classes", "path": "terrain_classes.tif"},
        "themis_ti": {"plugin": "themis_ti", "path": "themis_ti.tif"},
        "traverse": {"plugin": "traverse", "path": "traverse.geojson"},
        "poses": {"plugin": "poses", "path": "poses.csv", "crs": "IAU_2015:49910"},
        "drives": {"plugin": "drives", "path": "drives.gpkg"},
        "gts_footprints": {"plugin": "gts_footprints", "path": "gts_footprints.gpkg"},
        "gts_series": {"plugin": "gts_series", "path": "gts_series.csv.gz"},
    }, name="Gale sample: sols 500-1000 (real path, synthetic layers)")


def write_mmgis_geojson(frame, path: Path) -> None:
    """The traverse as MMGIS writes it: lon/lat/elevation, no ``crs`` member, ``Length`` kept."""
    from gisslip._atomic import write_text_atomic

    feats = []
    for _, row in frame.iterrows():
        geom = shapely.geometry.mapping(row.geometry)
        props = {"Length": float(row["Length"]), "sol": int(row["sol"]),
                 "odometry_m": round(float(row["odometry_m"]), 2)}
        feats.append({"type": "Feature", "properties": props, "geometry": geom})
    write_text_atomic(path, json.dumps({"type": "FeatureCollection", "name": "traverse", "features": feats}))
