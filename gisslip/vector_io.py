"""Vector and table output, written atomically (temporary file beside the target, then rename)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

from gisslip._atomic import atomic_path
from gisslip.crs import ensure_mars, without_epsg_search
from gisslip.errors import InputError

__all__ = ["write_vector", "write_csv", "DRIVERS"]

DRIVERS = {".gpkg": "GPKG", ".geojson": "GeoJSON", ".fgb": "FlatGeobuf"}


def write_vector(
    frame, path: str | os.PathLike[str], layer: str | None = None, *, append_to_existing: bool = False
) -> Path:
    """Write a GeoDataFrame to GPKG/GeoJSON/FlatGeobuf atomically.

    With ``append_to_existing`` and a GeoPackage target, the other layers of an existing
    file are kept (the copy is made beside it and renamed over it), and ``layer`` is replaced.
    """
    import pyogrio

    path = Path(path)
    driver = DRIVERS.get(path.suffix.lower())
    if driver is None:
        raise InputError(f"unknown vector format; expected one of {sorted(DRIVERS)}", source=path)
    ensure_mars(frame.crs, source=layer or path.stem)
    # pyogrio asks the CRS for an EPSG code a Mars CRS has not: skip PROJ's search of its database
    frame = frame.set_crs(without_epsg_search(frame.crs), allow_override=True)
    with atomic_path(path) as tmp:
        options: dict[str, Any] = {}
        if append_to_existing and path.exists() and driver == "GPKG":
            shutil.copyfile(path, tmp)
            options["append"] = False
        if driver == "GPKG":
            options["layer"] = layer or path.stem
            # Mars CRSs have IAU codes that gpkg_spatial_ref_sys cannot key on: keep the full WKT2.
            options["dataset_options"] = {"CRS_WKT_EXTENSION": "YES"} if not tmp.exists() else None
        pyogrio.write_dataframe(frame, tmp, driver=driver, **{k: v for k, v in options.items() if v is not None})
    return path


def write_csv(frame, path: str | os.PathLike[str], **kwargs) -> Path:
    """Write a DataFrame as CSV atomically (no index by default)."""
    kwargs.setdefault("index", False)
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, **kwargs)
    return Path(path)
