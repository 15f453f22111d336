"""Feature and attribute tables: frames made safe to write, integer ids, lengths, written by pyogrio."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from gisslip.crs import ensure_mars, without_epsg_search
from gisslip.errors import InputError
from gisslip.export.tables import GEOMETRY_COLUMN, GPKG_VERSION
from gisslip.layer_vector import VectorLayer


def storable(frame):
    """A copy safe to write: a plain index, no column clashing with the FID, geometry named ``geometry``."""
    import geopandas as gpd

    frame = frame.copy()
    if frame.index.name is not None or not isinstance(frame.index, __import__("pandas").RangeIndex):
        frame = frame.reset_index(drop=frame.index.name is None)
    if "fid" in frame.columns:
        frame = frame.rename(columns={"fid": "fid_source"})
    if isinstance(frame, gpd.GeoDataFrame) and frame.geometry.name != "geometry":
        frame = frame.rename_geometry("geometry")
    return frame


def _is_id_column(name: Any) -> bool:
    name = str(name).lower()
    return name == "id" or name.endswith("_id")


def integer_ids(frame):
    """Id columns (``id``, ``*_id``) holding whole numbers as integers (nullable), so joins match.

    A matched footprint id came out of matching as text ("5.0") or float (5.0, NaN where
    unmatched) while the footprints' own id is an integer: a QGIS join matched nothing.
    Ids that are not numbers (drive names, say) stay text.
    """
    import pandas as pd

    for col in [c for c in frame.columns if c != "geometry" and _is_id_column(c)]:
        values = frame[col]
        if values.dtype.kind in "iu":
            continue
        numbers = pd.to_numeric(values, errors="coerce")
        if int(numbers.isna().sum()) > int(values.isna().sum()):
            continue  # some id is not a number
        whole = numbers.dropna()
        if len(whole) and not (whole == np.round(whole)).all():
            continue
        frame[col] = numbers.astype("Int64")
    return frame


def has_geometry(frame) -> bool:
    import geopandas as gpd

    return isinstance(frame, gpd.GeoDataFrame) and frame.geometry.name in frame.columns


def with_lengths(layer: VectorLayer):
    """A layer's features; a path with a total length on the Mars sphere (the traverse's
    ``total_length_m``) also gets ``cumulative_length_m`` and ``total_length_m`` columns
    beside its per-segment ``length_m``: QGIS 3.22 cannot measure on a Mars ellipsoid
    without an authority code, so the lengths are in the data."""
    frame = layer.data
    total = getattr(layer, "total_length_m", None)
    if total is None or "length_m" not in frame.columns:
        return frame
    return frame.assign(cumulative_length_m=np.cumsum(frame["length_m"].to_numpy(float)),
                        total_length_m=float(total))


@contextlib.contextmanager
def _unsynced(pyogrio: Any) -> Iterator[None]:
    """pyogrio's GDAL (its own library, not rasterio's) without an fsync at each of its commits
    while it writes a table into the export's temporary, which is fsynced whole before its
    rename (as :data:`gisslip.export.coverages.GDAL_WRITE_OPTIONS` for rasterio's GDAL)."""
    before = pyogrio.get_gdal_config_option("OGR_SQLITE_SYNCHRONOUS")
    pyogrio.set_gdal_config_options({"OGR_SQLITE_SYNCHRONOUS": "OFF"})
    try:
        yield
    finally:
        pyogrio.set_gdal_config_options({"OGR_SQLITE_SYNCHRONOUS": before})


def write_table(tmp: Path, frame, name: str, *, description: str, first: bool) -> str:
    import pyogrio

    frame = integer_ids(storable(frame))
    spatial = has_geometry(frame)
    if spatial and frame.crs is not None:
        ensure_mars(frame.crs, source=name)
    layer_options = {"IDENTIFIER": name, "DESCRIPTION": description, "FID": "fid"}
    if spatial:
        layer_options["GEOMETRY_NAME"] = GEOMETRY_COLUMN
    kwargs: dict[str, Any] = {"layer": name, "driver": "GPKG", "layer_options": layer_options}
    if first:
        kwargs["dataset_options"] = {"CRS_WKT_EXTENSION": "YES", "VERSION": GPKG_VERSION}
    if not spatial:
        import pandas as pd

        frame = pd.DataFrame(frame)
    if spatial and frame.crs is not None:
        frame = frame.set_crs(without_epsg_search(frame.crs), allow_override=True)
    try:
        with _unsynced(pyogrio):
            pyogrio.write_dataframe(frame, tmp, **kwargs)
    except (RuntimeError, ValueError) as exc:  # pyogrio's error family are RuntimeErrors; bad values ValueErrors
        raise InputError(f"cannot write as a GeoPackage table ({exc})", source=name) from None
    return "features" if spatial else "attributes"


