"""A scene's poses, GTS footprints and GTS series from a folder of REMS products (``gisslip init --rems``).

The chain (:mod:`gisslip.pipeline`) reads three layers: ``poses``, ``gts_footprints`` (which
pose saw what) and ``gts_series``. :func:`write_rems_layers` makes them from the RMD and ADR
products under a folder (:func:`gisslip.rems_products.read_products`), in the DTM's CRS,
keeping the poses that lie on the DTM, and writes them beside the scene's manifest:

==============================  =================  ==========================================
file                            layer (plugin)     what
==============================  =================  ==========================================
``rems_poses.gpkg``             ``poses``          stationary poses; ``z`` the DTM under the
                                                   rover (the ADR's is ``adr_elevation_m``)
``rems_gts_footprints.gpkg``    ``gts_footprints`` one footprint per pose that saw the ground
                                                   (``footprint_id`` = ``pose_id``), cast on
                                                   the DTM; ``moved_during_gts`` kept
``rems_gts_series.csv.gz``      ``gts_series``     the samples of those poses, flags as 0/1
==============================  =================  ==========================================

Re-run ``gisslip init --force`` after the products change: the layers are made once.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from gisslip.errors import FootprintClippedWarning, InputError

__all__ = ["REMS_LAYER_FILES", "write_rems_layers"]

#: Layer name -> (file name, plugin) of the layers made from REMS products.
REMS_LAYER_FILES = {"poses": ("rems_poses.gpkg", "poses"),
                    "gts_footprints": ("rems_gts_footprints.gpkg", "gts_footprints"),
                    "gts_series": ("rems_gts_series.csv.gz", "gts_series")}
_SERIES_COLUMNS = ("footprint_id", "sol", "ltst_h", "timestamp", "brightness_temp_k", "uncertainty_k",
                   "uncertainty_long_k", "uncertainty_short_k", "asic_power_in_range", "recalibration_high_quality",
                   "rover_still", "no_shadow", "power_anomaly", "out_of_calibration", "shadowed")


def write_rems_layers(products: str | os.PathLike[str], folder: str | os.PathLike[str], dtm: Any,
                      **options: Any) -> dict[str, dict[str, str]]:
    """Read the REMS products under ``products`` and write the scene's three layers into
    ``folder`` (see the module notes); returns their manifest entries (paths relative to
    ``folder``) and prints nothing.

    Parameters
    ----------
    dtm : a raster layer (the scene's DTM): its CRS, its elevations and the ground the
        footprints are cast on.
    options : passed to :func:`gisslip.rems_products.gts_series`.

    Raises
    ------
    gisslip.errors.InputError
        No product, or no stationary pose on the DTM.
    """
    import geopandas as gpd

    from gisslip.rems_products import read_products, rems_footprints
    from gisslip.vector_io import write_csv, write_vector

    out = Path(folder)
    series, poses = read_products(products, dtm.crs, **options)
    ground = dtm.sample(np.column_stack([poses["x"].to_numpy(), poses["y"].to_numpy()]))
    seen = poses["n_gts"].to_numpy() > 0
    on_dtm = np.isfinite(ground) & seen
    if not on_dtm.any():
        raise InputError(f"none of the {len(poses)} stationary poses with GTS samples ({int(seen.sum())}) lies on "
                         f"the DTM {Path(str(dtm.path)).name}; expected products of the scene's place", source=products,
                         field="ROVER_POSITION_X")
    kept = poses.loc[on_dtm].copy()
    kept["adr_elevation_m"] = kept["z"]
    kept["z"] = ground[on_dtm]
    kept = gpd.GeoDataFrame(kept, geometry="geometry", crs=poses.crs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FootprintClippedWarning)
        cast = rems_footprints(kept, ground=str(dtm.path))
    obs = gpd.GeoDataFrame({"footprint_id": kept["pose_id"].to_numpy(), "pose_id": kept["pose_id"].to_numpy(),
                            "sol": kept["sol"].to_numpy(), "moved_during_gts": kept["moved_during_gts"].to_numpy(),
                            "n_gts": kept["n_gts"].to_numpy()}, geometry=cast.geometry.values, crs=cast.crs)
    samples = series[series["footprint_id"].isin(set(kept["pose_id"]))]
    samples = samples[[c for c in _SERIES_COLUMNS if c in samples.columns]].copy()
    for col in ("power_anomaly", "out_of_calibration", "shadowed"):
        samples[col] = samples[col].astype(np.int8)  # a CSV's "False" would read back as true
    out.mkdir(parents=True, exist_ok=True)
    write_vector(kept, out / REMS_LAYER_FILES["poses"][0], layer="poses")
    write_vector(obs, out / REMS_LAYER_FILES["gts_footprints"][0], layer="gts_footprints")
    write_csv(samples, out / REMS_LAYER_FILES["gts_series"][0], compression="gzip")
    return {layer: {"plugin": plugin, "path": name} for layer, (name, plugin) in REMS_LAYER_FILES.items()}
