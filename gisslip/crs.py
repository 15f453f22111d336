"""Mars coordinate reference systems.

gisslip works on Mars only. Projected work defaults to ``IAU_2015:49910`` (equirectangular
on the Mars sphere, R = 3,396,190 m); scenes usually use a local equirectangular CRS with the
standard parallel and central meridian at the scene centre, as HiRISE products do.
Geographic coordinates are ``IAU_2015:49900`` and always in x = longitude, y = latitude order.

An Earth CRS is never reprojected silently: it is refused with a :class:`~gisslip.errors.CRSError`.
CRSs are compared by definition (:func:`same_crs`), never by authority code, because a
GeoPackage round trip keeps the definition but may drop the code.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from pyproj import CRS, Transformer
from pyproj.crs import ProjectedCRS
from pyproj.crs.coordinate_operation import EquidistantCylindricalConversion

from gisslip.errors import CRSError

__all__ = [
    "MARS_RADIUS_M",
    "GEOGRAPHIC",
    "DEFAULT_PROJECTED",
    "local_equirectangular",
    "is_mars",
    "ensure_mars",
    "without_epsg_search",
    "same_crs",
    "require_same_crs",
    "transformer",
    "to_lonlat",
    "from_lonlat",
    "reproject_headings",
    "geodesic_length_m",
    "geodesic_lengths_m",
]

#: Radius of the IAU 2015 Mars sphere, in metres.
MARS_RADIUS_M = 3_396_190.0
_MARS_AXIS_RANGE_M = (3_370_000.0, 3_400_000.0)  # sphere and IAU ellipsoid axes, any year

#: Planetocentric longitude/latitude on the Mars sphere (x = lon, y = lat).
GEOGRAPHIC = CRS.from_user_input("IAU_2015:49900")
#: Equirectangular on the Mars sphere, centre longitude 0, standard parallel 0.
DEFAULT_PROJECTED = CRS.from_user_input("IAU_2015:49910")


def local_equirectangular(lon_0_deg: float, lat_ts_deg: float) -> CRS:
    """Equirectangular CRS on the Mars sphere centred on a scene.

    Parameters
    ----------
    lon_0_deg : float
        Central meridian, degrees east (planetocentric).
    lat_ts_deg : float
        Latitude of true scale, degrees; use the scene's centre latitude so that metres are
        metres in both axes there (as HiRISE DTMs do).

    Returns
    -------
    pyproj.CRS
        A projected CRS whose geodetic base is ``IAU_2015:49900``.

    Examples
    --------
    >>> crs = local_equirectangular(137.4, -4.7)
    >>> is_mars(crs), crs.is_projected
    (True, True)
    """
    for name, value, limit in (("lon_0_deg", lon_0_deg, 360.0), ("lat_ts_deg", lat_ts_deg, 90.0)):
        if not np.isfinite(value) or abs(value) > limit:
            raise CRSError(f"expected degrees within +/-{limit:g}, got {value!r}", source=name)
    conversion = EquidistantCylindricalConversion(
        latitude_first_parallel=float(lat_ts_deg), longitude_natural_origin=float(lon_0_deg)
    )
    return ProjectedCRS(
        conversion=conversion,
        geodetic_crs=GEOGRAPHIC,
        name=f"Mars 2015 sphere / local equirectangular lon_0={lon_0_deg:g} lat_ts={lat_ts_deg:g}",
    )


def is_mars(crs: Any) -> bool:
    """True when ``crs`` is defined on a Mars sphere or ellipsoid (by its axes, not its code)."""
    try:
        crs = CRS.from_user_input(crs)
    except Exception:
        return False
    ellipsoid = crs.ellipsoid
    if ellipsoid is None:
        return False
    lo, hi = _MARS_AXIS_RANGE_M
    return lo <= ellipsoid.semi_major_metre <= hi


def ensure_mars(crs: Any, *, source: object = "input", field: str = "crs") -> CRS:
    """Return ``crs`` as a :class:`pyproj.CRS`, refusing a missing or non-Mars CRS.

    Raises
    ------
    gisslip.errors.CRSError
        When ``crs`` is None, cannot be parsed, or is not on Mars (an Earth EPSG CRS, say).
    """
    if crs is None:
        raise CRSError("no CRS; expected a Mars CRS such as IAU_2015:49910", source=source, field=field)
    try:
        parsed = CRS.from_user_input(crs)
    except Exception as exc:
        raise CRSError(f"cannot parse CRS {str(crs)[:80]!r} ({exc})", source=source, field=field) from None
    if not is_mars(parsed):
        body = parsed.ellipsoid.name if parsed.ellipsoid is not None else "unknown body"
        axis = parsed.ellipsoid.semi_major_metre if parsed.ellipsoid is not None else float("nan")
        raise CRSError(
            f"CRS {parsed.name!r} is on {body} (semi-major axis {axis:,.0f} m), not Mars; "
            "expected a Mars CRS such as IAU_2015:49910 (gisslip never reprojects Earth data)",
            source=source, field=field,
        )
    return parsed


class _NoEpsgSearch(CRS):
    """A CRS that does not look itself up in the EPSG registry (see :func:`without_epsg_search`)."""

    def to_epsg(self, min_confidence: int = 70) -> int | None:
        return None


def without_epsg_search(crs: Any) -> CRS:
    """``crs`` (a Mars CRS) as a CRS whose ``to_epsg()`` is None at once.

    pyogrio asks a frame's CRS for an EPSG code before it writes the layer; for a Mars CRS,
    which has none, PROJ first searches its whole database (0.2-0.4 s a layer). The answer
    is None either way, so the file written is the same.

    >>> without_epsg_search(DEFAULT_PROJECTED).to_epsg() is None
    True
    >>> same_crs(without_epsg_search(DEFAULT_PROJECTED), DEFAULT_PROJECTED)
    True
    """
    return _NoEpsgSearch.from_user_input(ensure_mars(crs).to_wkt())


def same_crs(a: Any, b: Any) -> bool:
    """True when two CRSs have the same definition (names and authority codes ignored)."""
    a, b = CRS.from_user_input(a), CRS.from_user_input(b)
    if a == b:
        return True
    # A GeoPackage or GeoTIFF round trip may rename the datum; compare the maths.
    return _definition(a) == _definition(b)


def _definition(crs: CRS) -> tuple:
    geod = crs.geodetic_crs
    ell = crs.ellipsoid
    params: tuple = ()
    if crs.is_projected and crs.coordinate_operation is not None:
        op = crs.coordinate_operation
        params = (op.method_name.split(" (")[0].lower(),) + tuple(
            sorted((p.name, round(float(p.value), 9)) for p in op.params)
        )
    axes = (round(ell.semi_major_metre, 3), round(ell.semi_minor_metre, 3)) if ell is not None else None
    meridian = geod.prime_meridian if geod is not None else None
    return (crs.is_projected, axes, meridian is not None and meridian.longitude, params)


def require_same_crs(crs_by_name: dict[str, Any], *, context: str = "scene") -> CRS:
    """Return the common CRS of named inputs, or raise naming the one that differs."""
    items = list(crs_by_name.items())
    if not items:
        raise CRSError("no layers to take a CRS from", source=context)
    first_name, first = items[0]
    first = ensure_mars(first, source=first_name)
    for name, crs in items[1:]:
        crs = ensure_mars(crs, source=name)
        if not same_crs(first, crs):
            raise CRSError(
                f"CRS {crs.name!r} differs from {first_name!r}'s {first.name!r}; "
                f"every layer of the {context} must share one CRS",
                source=name,
            )
    return first


@functools.lru_cache(maxsize=64)
def _transformer_cached(src_wkt: str, dst_wkt: str) -> Transformer:
    return Transformer.from_crs(CRS.from_wkt(src_wkt), CRS.from_wkt(dst_wkt), always_xy=True)


def transformer(src: Any, dst: Any) -> Transformer:
    """A cached, always-xy transformer between two Mars CRSs."""
    src = ensure_mars(src, source="source CRS")
    dst = ensure_mars(dst, source="target CRS")
    return _transformer_cached(src.to_wkt(), dst.to_wkt())


def to_lonlat(x: Any, y: Any, crs: Any) -> tuple[np.ndarray, np.ndarray]:
    """Project ``x, y`` in ``crs`` to planetocentric longitude, latitude (degrees)."""
    lon, lat = transformer(crs, GEOGRAPHIC).transform(np.asarray(x, float), np.asarray(y, float))
    return np.asarray(lon), np.asarray(lat)


def from_lonlat(lon: Any, lat: Any, crs: Any) -> tuple[np.ndarray, np.ndarray]:
    """Project planetocentric longitude, latitude (degrees) into ``crs``."""
    x, y = transformer(GEOGRAPHIC, crs).transform(np.asarray(lon, float), np.asarray(lat, float))
    return np.asarray(x), np.asarray(y)


def reproject_headings(x: Any, y: Any, heading_deg: Any, src: Any, dst: Any,
                       step_m: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points and grid headings (clockwise from grid north) from one Mars CRS into another.

    A heading is a direction on the ground, so it is carried as a short step along it: the
    step's two ends are reprojected and the heading is re-measured from the target grid's
    north. Grid north differs between projections, and an equirectangular grid with
    another standard parallel stretches east-west, so headings change off the cardinal
    directions; a step of a metre is exact to well under 1e-6 deg on a scene.

    Returns
    -------
    x, y, heading_deg : ndarray
        In ``dst``; headings in [0, 360).

    Examples
    --------
    >>> x, y, h = reproject_headings([0.0], [0.0], [90.0], local_equirectangular(0, 0), DEFAULT_PROJECTED)
    >>> float(h[0])
    90.0
    """
    t = transformer(src, dst)
    x, y, h = np.broadcast_arrays(*(np.asarray(v, float) for v in (x, y, heading_deg)))
    rad = np.radians(h)
    x2, y2 = t.transform(x, y)
    xs, ys = t.transform(x + step_m * np.sin(rad), y + step_m * np.cos(rad))
    heading = np.degrees(np.arctan2(np.asarray(xs) - x2, np.asarray(ys) - y2)) % 360.0
    return np.asarray(x2), np.asarray(y2), np.round(heading, 9) % 360.0


def _haversine_m(lon1, lat1, lon2, lat2):
    lon1, lat1, lon2, lat2 = (np.radians(v) for v in (lon1, lat1, lon2, lat2))
    a = np.sin((lat2 - lat1) / 2) ** 2 + np.cos(lat1) * np.cos(lat2) * np.sin((lon2 - lon1) / 2) ** 2
    return 2 * MARS_RADIUS_M * np.arcsin(np.sqrt(np.clip(a, 0.0, 1.0)))


def geodesic_length_m(lon_deg: Any, lat_deg: Any, z_m: Any | None = None) -> float:
    """Length of one polyline on the Mars sphere, in metres (great-circle segments).

    With ``z_m`` the vertical change is added per segment (slope distance).

    Examples
    --------
    >>> round(geodesic_length_m([0, 1], [0, 0]))  # one degree of the equator
    59275
    """
    lon, lat = np.asarray(lon_deg, float), np.asarray(lat_deg, float)
    if lon.size < 2:
        return 0.0
    horizontal = _haversine_m(lon[:-1], lat[:-1], lon[1:], lat[1:])
    if z_m is None:
        return float(horizontal.sum())
    return float(np.hypot(horizontal, np.diff(np.asarray(z_m, float))).sum())


def geodesic_lengths_m(geometries: Any, crs: Any) -> np.ndarray:
    """Great-circle length on the Mars sphere of each (multi)line, metres.

    Broadcasts over an array of shapely geometries in any Mars CRS; segments between the
    parts of a MultiLineString are not counted.
    """
    import shapely

    geoms = np.asarray(geometries, dtype=object)
    parts, owner = shapely.get_parts(geoms, return_index=True)
    coords, vertex_part = shapely.get_coordinates(parts, return_index=True)
    lon, lat = to_lonlat(coords[:, 0], coords[:, 1], crs) if not CRS.from_user_input(crs).is_geographic else coords.T
    same = vertex_part[1:] == vertex_part[:-1]
    seg = _haversine_m(lon[:-1], lat[:-1], lon[1:], lat[1:])[same]
    return np.bincount(owner[vertex_part[:-1][same]], weights=seg, minlength=geoms.size)
