"""Planned paths in and out of the viewer, as bytes (uploads from, and downloads to, a browser).

A browser uploads a file's name and bytes; nothing here ever takes a server path from a
client. The bytes are read from a private temporary folder under a fixed file name (only the
suffix of the uploaded name is used), reprojected from any Mars CRS (lon/lat included) to the
scene CRS; an Earth CRS is refused by :func:`gisslip.crs.ensure_mars`.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from gisslip.crs import GEOGRAPHIC, ensure_mars, same_crs, transformer
from gisslip.errors import InputError, SchemaError

__all__ = ["PATH_FORMATS", "UPLOAD_MAX_BYTES", "read_path_bytes", "path_file_bytes"]

#: Upload suffixes the viewer reads.
PATH_FORMATS = (".geojson", ".json", ".gpkg", ".csv")
#: Largest uploaded path file, bytes (a planned path is a few kilobytes).
UPLOAD_MAX_BYTES = 16 * 1024 * 1024
_DOWNLOAD_SUFFIX = {"GeoJSON": ".geojson", "GeoPackage": ".gpkg"}


def _suffix(name: str) -> str:
    suffix = Path(name).suffix.lower()
    if suffix not in PATH_FORMATS:
        raise InputError(f"unknown path format {suffix or '(none)'!r}; expected one of {list(PATH_FORMATS)}",
                         source=name)
    return suffix


def _csv_path(name: str, content: bytes) -> tuple[np.ndarray, Any]:
    """Waypoints of a CSV: ``lon, lat`` columns (Mars degrees) or ``x, y`` (scene CRS, metres)."""
    import io

    import pandas as pd

    try:
        frame = pd.read_csv(io.BytesIO(content))
    except (ValueError, UnicodeDecodeError, pd.errors.ParserError) as exc:  # malformed, empty, not text
        raise InputError(f"cannot read as CSV ({exc})", source=name) from None
    cols = {c.lower().strip(): c for c in frame.columns}
    for pair, crs in ((("lon", "lat"), GEOGRAPHIC), (("x", "y"), None)):
        if all(c in cols for c in pair):
            try:
                xy = frame[[cols[pair[0]], cols[pair[1]]]].to_numpy(float)
            except ValueError:
                xy = np.array([[np.nan, np.nan]])
            if not np.isfinite(xy).all():
                raise SchemaError("expected numbers in every row, found blanks or text", source=name,
                                  field=cols[pair[0]])
            return xy, crs
    raise SchemaError(f"expected columns lon, lat (degrees) or x, y (scene CRS, m); found {list(frame.columns)}",
                      source=name, field="lon")


def _vector_path(name: str, content: bytes, suffix: str) -> tuple[np.ndarray, Any]:
    """Vertices of the first line of a GeoJSON/GeoPackage file (or its points, in order)."""
    import pyogrio
    import pyogrio.errors

    with tempfile.TemporaryDirectory(prefix="gisslip-upload-") as tmp:
        f = Path(tmp) / f"path{suffix}"
        f.write_bytes(content)
        try:
            frame = pyogrio.read_dataframe(f)
        except (pyogrio.errors.DataSourceError, pyogrio.errors.DataLayerError, ValueError) as exc:  # not a vector file
            raise InputError(f"cannot read as a vector file ({exc})", source=name) from None
    crs = frame.crs
    if suffix in (".geojson", ".json") and not _geojson_declares_crs(content):
        crs = GEOGRAPHIC  # RFC 7946 says WGS 84, but Mars GeoJSON (MMGIS) is Mars lon/lat
    if crs is None:
        raise InputError("the file declares no CRS", source=name, field="crs")
    ensure_mars(crs, source=name)
    geoms = frame.geometry.values
    kinds = np.asarray(shapely.get_type_id(geoms))
    lines = geoms[np.isin(kinds, (1, 5))]
    if len(lines):
        return _chained(lines), crs
    points = geoms[kinds == 0]
    if len(points) >= 2:
        return shapely.get_coordinates(points)[:, :2], crs
    raise SchemaError("expected a LineString feature (or two or more points in driving order)", source=name,
                      field="geometry")


def _chained(lines: np.ndarray) -> np.ndarray:
    """Vertices of the first line, or of all lines when each starts where the one before ends
    (a per-segment file, such as the viewer's own download, is one path)."""
    parts = shapely.get_parts(lines)
    coords = [shapely.get_coordinates(p)[:, :2] for p in parts]
    joined = all(np.allclose(a[-1], b[0], atol=1e-6, rtol=0) for a, b in zip(coords[:-1], coords[1:], strict=True))
    if not joined:
        return coords[0]
    return np.vstack([coords[0], *[c[1:] for c in coords[1:]]])


def _geojson_declares_crs(content: bytes) -> bool:
    try:
        doc = json.loads(content)
    except ValueError:
        return False
    return isinstance(doc, dict) and "crs" in doc


def read_path_bytes(name: str, content: bytes, scene_crs: Any) -> np.ndarray:
    """(N, 2) waypoints in the scene CRS of an uploaded path file (``name`` gives the format).

    Raises
    ------
    InputError
        Unknown format, unreadable file, no line, no CRS, an Earth CRS (CRSError), or a file
        over :data:`UPLOAD_MAX_BYTES`.
    """
    suffix = _suffix(name)
    if len(content) > UPLOAD_MAX_BYTES:
        raise InputError(f"file of {len(content):,} bytes; the viewer reads paths up to {UPLOAD_MAX_BYTES:,}",
                         source=name)
    xy, crs = _csv_path(name, content) if suffix == ".csv" else _vector_path(name, content, suffix)
    if crs is not None and not same_crs(crs, scene_crs):
        x, y = transformer(crs, scene_crs).transform(xy[:, 0], xy[:, 1])
        xy = np.column_stack([x, y])
    keep = np.r_[True, np.any(np.diff(xy, axis=0) != 0, axis=1)]
    xy = xy[keep]
    if len(xy) < 2 or not np.isfinite(xy).all():
        raise SchemaError(f"expected a path of two or more distinct finite points, found {len(xy)}", source=name,
                          field="geometry")
    return xy


def path_file_bytes(segments: Any, fmt: str, stem: str = "gisslip_path") -> tuple[str, bytes]:
    """(file name, bytes) of a per-segment risk GeoDataFrame as GeoJSON or GeoPackage."""
    from gisslip.vector_io import write_vector

    if fmt not in _DOWNLOAD_SUFFIX:
        raise InputError(f"unknown download format {fmt!r}; expected one of {list(_DOWNLOAD_SUFFIX)}", source="format")
    name = stem + _DOWNLOAD_SUFFIX[fmt]
    with tempfile.TemporaryDirectory(prefix="gisslip-download-") as tmp:
        out = write_vector(segments, Path(tmp) / name, layer=stem)
        return name, out.read_bytes()
