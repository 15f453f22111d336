"""Geometry arguments of the public API, brought into the CRS of the layer or grid they query.

The one rule, for every function that takes points, lines or polygons:

* a GeoSeries or GeoDataFrame carries its CRS: any Mars CRS (projected or lon/lat) is
  reprojected into the target CRS; an Earth or unparsable CRS is a
  :class:`~gisslip.errors.CRSError` (gisslip never reprojects Earth data);
* bare shapely geometries, coordinate arrays, and GeoSeries without a CRS are taken as
  already in the target CRS.

Examples
--------
>>> import geopandas as gpd, shapely
>>> from gisslip.crs import GEOGRAPHIC, local_equirectangular
>>> crs = local_equirectangular(137.4, -4.6)
>>> pts = gpd.GeoSeries([shapely.Point(137.4, 0.0)], crs=GEOGRAPHIC)
>>> points_xy(pts, crs).round(6).tolist()      # lon/lat in, scene metres out
[[0.0, 0.0]]
>>> points_xy([[10.0, 20.0]], crs).tolist()    # an array: already in the scene CRS
[[10.0, 20.0]]
"""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely

from gisslip.crs import ensure_mars, same_crs, transformer
from gisslip.errors import InputError

__all__ = ["geometries_in", "points_xy"]


def _declared_crs(obj: Any) -> Any:
    """The CRS a GeoSeries/GeoDataFrame declares (None for bare geometries and arrays)."""
    return getattr(obj, "crs", None) if hasattr(obj, "geometry") and not isinstance(obj, shapely.Geometry) else None


def geometries_in(geoms: Any, crs: Any, *, source: str = "geometries") -> np.ndarray:
    """Shapely geometries of ``geoms`` in ``crs`` (a 1-d object array).

    Parameters
    ----------
    geoms : shapely geometry, sequence of them, GeoSeries or GeoDataFrame
    crs : the target Mars CRS (a scene's or a grid's)
    source : str
        Names the argument in error messages.
    """
    declared = _declared_crs(geoms)
    values = geoms.geometry.values if hasattr(geoms, "geometry") else geoms
    arr = np.atleast_1d(np.asarray(values, dtype=object))
    if arr.ndim != 1 or not (shapely.is_geometry(arr) | shapely.is_missing(arr)).all():
        raise InputError(f"expected shapely geometries, a GeoSeries or a GeoDataFrame, got {type(geoms).__name__}",
                         source=source)
    if declared is None:
        return arr
    src = ensure_mars(declared, source=source)
    if same_crs(src, crs):
        return arr
    t = transformer(src, crs)
    # x, y reprojected; a z (elevation) is the same number in every Mars CRS and is kept
    return shapely.transform(arr, lambda c: np.column_stack([*t.transform(c[:, 0], c[:, 1]), c[:, 2:]]),
                             include_z=None)


def points_xy(points: Any, crs: Any, *, source: str = "points") -> np.ndarray:
    """(N, 2) coordinates in ``crs`` of points: shapely Points, a GeoSeries/GeoDataFrame or an array.

    Raises
    ------
    gisslip.errors.InputError
        For a shape that is not (N, 2), or non-finite coordinates.
    gisslip.errors.CRSError
        For a GeoSeries/GeoDataFrame in an Earth or unparsable CRS.
    """
    if hasattr(points, "geometry") or isinstance(points, shapely.Geometry) or _is_geometry_list(points):
        geoms = geometries_in(points, crs, source=source)
        not_point = shapely.is_missing(geoms) | shapely.is_empty(geoms) | (shapely.get_type_id(geoms) != 0)
        if not_point.any():
            i = int(np.flatnonzero(not_point)[0])
            raise InputError(f"expected one non-empty Point per location, found {str(geoms[i])[:40]!r} at index {i}",
                             source=source)
        xy = shapely.get_coordinates(geoms)
    else:
        try:
            xy = np.asarray(points, float)
        except (TypeError, ValueError):
            raise InputError(f"expected points as shapely Points or an (N, 2) array of metres, "
                             f"got {type(points).__name__}", source=source) from None
        if xy.size == 0:
            return np.empty((0, 2))
        if xy.ndim == 1 and xy.shape[0] == 2:
            xy = xy[None, :]
        if xy.ndim != 2 or xy.shape[1] < 2:
            raise InputError(f"expected points as shapely Points or an (N, 2) array, got shape {xy.shape}",
                             source=source)
    xy = np.asarray(xy[:, :2], float)
    bad = ~np.isfinite(xy).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"expected finite coordinates, found {xy[i].tolist()} at index {i}", source=source)
    return xy


def _is_geometry_list(obj: Any) -> bool:
    if isinstance(obj, np.ndarray):
        return obj.dtype == object
    return isinstance(obj, (list, tuple)) and len(obj) > 0 and isinstance(obj[0], shapely.Geometry)
