"""Vector and table layers: features read with pyogrio into a GeoDataFrame, and CSV tables.

:class:`VectorLayer` and :class:`TableLayer` are the kinds the vector and table plugins
derive from (:mod:`gisslip.layers.traverse`, :mod:`gisslip.layers.tables`); the protocol
they implement is :class:`gisslip.layer.Layer`.
"""

from __future__ import annotations

import gzip
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np
import shapely
from pyproj import CRS

from gisslip.crs import ensure_mars
from gisslip.errors import CRSError, InputError, SchemaError
from gisslip.geoinput import geometries_in, points_xy
from gisslip.layer import Layer, LayerKind, Style, caller_index
from gisslip.limits import read_csv_capped
from gisslip.table_checks import numeric_column

__all__ = ["VectorLayer", "TableLayer", "data_suffix"]

_V = TypeVar("_V", bound="VectorLayer")


class VectorLayer(Layer):
    """A vector layer read with pyogrio into a GeoDataFrame (``.data``).

    Subclasses declare :attr:`required_columns` (name: numpy dtype kinds accepted) and
    :attr:`geometry_types`, and may normalise columns in :meth:`normalise`.
    """

    kind = LayerKind.VECTOR
    suffixes: ClassVar[tuple[str, ...]] = (".gpkg", ".geojson", ".json", ".shp", ".fgb")
    required_columns: ClassVar[dict[str, str]] = {}
    geometry_types: ClassVar[tuple[str, ...]] = ()
    #: Column that identifies a feature (kept through queries and exports).
    id_column: ClassVar[str | None] = None
    #: Fewest features a usable file holds (a pose table without poses is not input).
    min_rows: ClassVar[int] = 0

    def validate(self) -> None:
        if self.path.suffix.lower() == ".csv":
            table = _read_csv(self.path)
            if len(table) < self.min_rows:
                raise InputError(f"no rows; expected at least {self.min_rows} feature(s)", source=self.path)
            frame, declared = self.geometry_from_table(table), None
        else:
            frame, declared = _read_vector(self.path, self.options.get("layer"))
        if len(frame) < self.min_rows:
            raise InputError(f"no features; expected at least {self.min_rows}", source=self.path)
        crs = self._resolve_crs(declared)
        _check_lonlat_extent(frame, crs, self.path)
        frame = frame.set_crs(crs, allow_override=True)
        frame = self.normalise(frame)
        _check_columns(frame, self.required_columns, self.path)
        if self.geometry_types and len(frame):
            types = set(frame.geometry.geom_type.dropna().unique())
            if not types <= set(self.geometry_types):
                raise SchemaError(f"expected geometries of type {'/'.join(self.geometry_types)}, found {sorted(types)}",
                                  source=self.path, field="geometry")
        self._check_values(frame)
        self._data = frame

    @classmethod
    def from_frame(cls: type[_V], frame: Any, *, name: str = "layer", style: Style | None = None) -> _V:
        """A layer of this kind around an in-memory GeoDataFrame (validated like a file)."""
        layer = cls(Path(f"<memory:{name}>"), name=name, style=style)
        frame = frame.set_crs(ensure_mars(frame.crs, source=name), allow_override=True)
        frame = layer.normalise(frame)
        _check_columns(frame, cls.required_columns, name)
        layer._check_values(frame)
        layer._data = frame
        return layer

    def normalise(self, frame):
        """Map a file's own column names onto gisslip's schema (override in plugins)."""
        return frame

    def geometry_from_table(self, frame):
        """Build geometry for a CSV of this layer kind (override in plugins that read CSV)."""
        raise SchemaError(f"a {self.plugin} layer needs geometry; give a GeoPackage or GeoJSON", source=self.path)

    def _check_values(self, frame) -> None:
        """Check value ranges (override in plugins)."""

    @property
    def data(self):
        """The features as a GeoDataFrame in :attr:`crs`."""
        return self._data

    @property
    def crs(self) -> CRS:
        return self._data.crs

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        if not len(self._data):
            return (np.nan, np.nan, np.nan, np.nan)
        xmin, ymin, xmax, ymax = (float(b) for b in self._data.total_bounds)
        return (xmin, ymin, xmax, ymax)

    def info(self) -> dict[str, Any]:
        """The base summary plus the features: their count, geometry types and fields."""
        frame = self._data
        geometry = frame.geometry.name if hasattr(frame, "geometry") and self.kind is not LayerKind.TABLE else None
        fields = {str(c): str(t) for c, t in frame.dtypes.items() if c != geometry}
        types = sorted(set(frame.geometry.geom_type.dropna())) if geometry else []
        return {**super().info(), "count": int(len(frame)), "geometry_types": types, "fields": fields}

    def to_crs(self, crs: Any) -> VectorLayer:
        """A copy of this layer with its features in another Mars CRS."""
        return self.with_frame(self._data.to_crs(ensure_mars(crs, source=self.name)))

    def with_frame(self: _V, frame: Any) -> _V:
        """A copy of this layer (its path, name, style and options) holding ``frame`` instead of
        its features: a frame derived from :attr:`data` (reprojected, columns added), not checked again.

        >>> import geopandas as gpd, shapely
        >>> from gisslip.crs import DEFAULT_PROJECTED
        >>> frame = gpd.GeoDataFrame({"n": [1]}, geometry=[shapely.Point(0, 0)], crs=DEFAULT_PROJECTED)
        >>> layer = VectorLayer.from_frame(frame, name="p")
        >>> moved = layer.with_frame(frame.assign(n=[2]))
        >>> moved.name, int(moved.data["n"][0]), int(layer.data["n"][0])
        ('p', 2, 1)
        """
        clone = object.__new__(type(self))
        clone.__dict__.update(self.__dict__)
        clone._data = frame
        return clone

    def sample(self, points: Any):
        """The features under each point: a GeoDataFrame with ``point_index`` per match."""
        import geopandas as gpd

        xy = points_xy(points, self.crs)
        pts = gpd.GeoDataFrame({"point_index": np.arange(len(xy))}, geometry=shapely.points(xy), crs=self.crs)
        joined = gpd.sjoin(pts, self._data, how="inner", predicate="intersects")
        return self._data.loc[joined["index_right"].values].assign(point_index=joined["point_index"].values)

    def within(self, geometry: Any, distance: float = 0.0):
        """Features within ``distance`` metres of ``geometry`` (0: intersecting it)."""
        if not (np.isfinite(distance) and distance >= 0):
            raise InputError(f"expected a finite distance >= 0 m, got {distance!r}", source="distance")
        geoms = geometries_in(geometry, self.crs, source="geometry")
        if len(geoms) != 1 or shapely.is_missing(geoms[0]):
            raise InputError(f"expected one geometry, got {len(geoms)}", source="geometry")
        geom = geoms[0].buffer(distance) if distance > 0 else geoms[0]
        hits = self._data.sindex.query(geom, predicate="intersects")
        return self._data.iloc[np.sort(hits)]

    def zonal(self, polygons: Any, stats: Sequence[str] = ("count",)):
        """Per polygon: the number of features intersecting it (``count``)."""
        import pandas as pd

        geoms = geometries_in(polygons, self.crs, source="polygons")
        poly_i, _ = self._data.sindex.query(geoms, predicate="intersects")
        return pd.DataFrame({"count": np.bincount(poly_i, minlength=len(geoms)).astype(float)},
                            index=caller_index(polygons, len(geoms)))


class TableLayer(VectorLayer):
    """A table without geometry of its own (a CSV), such as GTS sample series."""

    kind = LayerKind.TABLE
    suffixes: ClassVar[tuple[str, ...]] = (".csv",)

    def validate(self) -> None:
        frame = self.normalise(_read_csv(self.path))
        _check_columns(frame, self.required_columns, self.path)
        self._check_values(frame)
        self._data = frame
        self._crs = self._resolve_crs(None) if (self._crs_override or self.implied_crs) else None

    @property
    def crs(self) -> CRS | None:  # type: ignore[override]  # a table without geometry may have no CRS
        return self._crs

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return (np.nan,) * 4

    def sample(self, points: Any):
        raise InputError("a table layer has no geometry to sample", source=self.name)

    def zonal(self, polygons: Any, stats: Sequence[str] = ("count",)):
        raise InputError("a table layer has no geometry for zonal statistics", source=self.name)


def _read_csv(path: Path):
    return read_csv_capped(path, "CSV table")


def _read_vector(path: Path, layer: str | None = None):
    """Read a vector file; return (GeoDataFrame, declared CRS or None).

    A GeoJSON file without a ``crs`` member declares nothing: pyogrio reports the RFC 7946
    default (WGS 84) for it, but Mars GeoJSON (MMGIS) is lon/lat on Mars, so the layer's
    implied CRS applies instead. An explicit Earth CRS is still refused.
    """
    import pyogrio
    from pyogrio.errors import DataLayerError, DataSourceError
    from shapely.errors import ShapelyError

    source = f"/vsigzip/{path}" if path.suffix.lower() == ".gz" else path  # GDAL reads gzip itself
    try:
        frame = pyogrio.read_dataframe(source, layer=layer)
    except (DataSourceError, DataLayerError, ShapelyError, OSError, ValueError) as exc:  # what a bad file raises
        raise InputError(f"cannot read as a vector file ({exc})", source=path) from None
    declared = frame.crs
    if data_suffix(path) in (".geojson", ".json") and not _geojson_declares_crs(path):
        declared = None
    return frame, declared


def data_suffix(path: Path) -> str:
    """The suffix naming a file's format, under a ``.gz`` (``a.geojson.gz`` -> ``.geojson``).

    >>> data_suffix(Path("MSL_traverse.geojson.gz")), data_suffix(Path("poses.CSV"))
    ('.geojson', '.csv')
    """
    suffixes = [s.lower() for s in path.suffixes]
    if len(suffixes) >= 2 and suffixes[-1] == ".gz":
        return suffixes[-2]
    return suffixes[-1] if suffixes else ""


def _check_lonlat_extent(frame, crs: CRS, source: Path) -> None:
    """Refuse coordinates in a geographic CRS that cannot be longitude/latitude (metres read as degrees)."""
    if not crs.is_geographic or len(frame) == 0:
        return
    xmin, ymin, xmax, ymax = frame.total_bounds
    if not (np.isfinite([xmin, ymin, xmax, ymax]).all() and -360 <= xmin <= xmax <= 360 and -90 <= ymin <= ymax <= 90):
        raise CRSError(f"coordinates x {xmin:.6g} to {xmax:.6g}, y {ymin:.6g} to {ymax:.6g} cannot be lon/lat "
                       f"degrees of {crs.name!r}; declare the file's projected CRS (a GeoJSON 'crs' member)",
                       source=source, field="geometry")


def _geojson_declares_crs(path: Path) -> bool:
    opener = gzip.open if path.suffix.lower() == ".gz" else open
    with opener(path, "rb") as fh:
        head = fh.read(1 << 16)
        if b'"crs"' not in head:
            return False
        fh.seek(0)
        body = fh.read()
    try:
        return "crs" in json.loads(body)
    except ValueError:
        return True


def _check_columns(frame, required: dict[str, str], source: Any) -> None:
    for column, kinds in required.items():
        if column not in frame.columns:
            raise SchemaError(f"missing column; expected columns {sorted(required)}", source=source, field=column)
        kind = np.asarray(frame[column]).dtype.kind
        if kinds and kind not in kinds:
            if kind == "O" and set(kinds) & set("fiu"):
                numeric_column(frame, column, source)  # names the first cell that is no number, or too large
            raise SchemaError(f"expected a column of kind {kinds!r} (f float, i/u integer, b bool, O text), "
                              f"found dtype {frame[column].dtype}", source=source, field=column)
