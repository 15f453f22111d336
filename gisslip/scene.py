"""Scenes: a set of layers in one Mars CRS, and the spatial queries a planner asks of them.

A scene folder holds a ``scene.toml`` manifest naming each layer, its plugin and file::

    [scene]
    name = "Gale sample"
    # crs = "..."            # optional: WKT or authority; default the first raster's CRS

    [layers.dtm]
    plugin = "hirise_dtm"
    path = "dtm.tif"

    [layers.traverse]
    plugin = "traverse"
    path = "traverse.geojson"

Rasters must share the scene CRS (warping a DTM is a decision for the user, with gdalwarp);
vector layers in another Mars CRS are reprojected into it. Earth CRSs are refused.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, overload

import numpy as np
import shapely
from pyproj import CRS

from gisslip.crs import ensure_mars, same_crs
from gisslip.errors import CRSError, InputError, PluginError, SchemaError
from gisslip.geoinput import points_xy
from gisslip.layer import Layer, LayerKind, caller_index, get_plugin, plugins
from gisslip.layer_raster import RasterLayer
from gisslip.layer_vector import VectorLayer
from gisslip.limits import SCENE_MANIFEST_MAX, read_text_capped

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = ["Scene", "MANIFEST_NAME"]

MANIFEST_NAME = "scene.toml"
#: The tables of a manifest: scene name and CRS, one table per layer, settings of ``gisslip run``.
MANIFEST_TABLES = ("scene", "layers", "chain")


class Scene:
    """Layers in one Mars CRS, with spatial queries.

    Build one with :meth:`open` (a folder with ``scene.toml``, or the manifest itself) or
    :meth:`from_layers`. Layers are looked up by name (``scene["dtm"]``) or by plugin
    (:meth:`first`).
    """

    def __init__(self, layers: Mapping[str, Layer], crs: Any, *, name: str = "scene", root: Path | None = None,
                 settings: Mapping[str, Any] | None = None):
        self.crs: CRS = ensure_mars(crs, source=f"scene {name!r}")
        self.name = name
        self.root = root
        #: The manifest's ``[chain]`` table: settings of ``gisslip run`` (:class:`gisslip.pipeline.ChainConfig`).
        self.settings: dict[str, Any] = dict(settings or {})
        self._layers: dict[str, Layer] = {}
        dtm = next((n for n, layer in layers.items() if layer.plugin == "hirise_dtm"), None)
        #: The scene's extent: its DTM's bounds (None without a DTM). Rasters reaching beyond
        #: it are seen only under it (:meth:`RasterLayer.warped` with ``bounds``).
        self.extent: tuple[float, float, float, float] | None = None
        dtm_view = None if dtm is None else self._in_scene_crs(dtm, layers[dtm])
        if dtm_view is not None:
            self.extent = dtm_view.bounds
        for layer_name, layer in layers.items():  # in the given order
            self._layers[layer_name] = (dtm_view if dtm_view is not None and layer_name == dtm
                                        else self._in_scene_crs(layer_name, layer))

    def _in_scene_crs(self, name: str, layer: Layer) -> Layer:
        """A layer in the scene CRS: vectors reprojected; rasters in another CRS, or reaching
        beyond the DTM, through a view of the part under the DTM; values checked."""
        if layer.kind is LayerKind.TABLE or layer.crs is None:
            return layer
        same = same_crs(layer.crs, self.crs)
        if isinstance(layer, RasterLayer):
            if not same or (self.extent is not None and layer.exceeds(self.extent)):
                layer = layer.warped(self.crs, layer.options.get("resampling"), bounds=self.extent)
            if not layer.values_checked:
                layer.check_values()
            return layer
        if same:
            return layer
        assert isinstance(layer, VectorLayer)
        return layer.to_crs(self.crs)

    # --- construction -------------------------------------------------------------------
    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> Scene:
        """Open a scene from a folder holding ``scene.toml``, or from a manifest file."""
        path = Path(path)
        manifest = path / MANIFEST_NAME if path.is_dir() else path
        if not manifest.exists():
            raise InputError(f"no scene manifest ({MANIFEST_NAME}) found", source=manifest)
        if manifest.is_dir():
            raise InputError(f"expected a {MANIFEST_NAME} file, found a folder", source=manifest)
        try:
            doc = tomllib.loads(read_text_capped(manifest, SCENE_MANIFEST_MAX, "scene manifest"))
        except tomllib.TOMLDecodeError as exc:
            raise InputError(f"malformed TOML ({exc})", source=manifest) from None
        except OSError as exc:
            raise InputError(f"cannot read the manifest ({exc.strerror})", source=manifest) from None
        unknown = sorted(set(doc) - set(MANIFEST_TABLES))
        if unknown:
            raise SchemaError(f"unknown table {unknown[0]!r}; expected {', '.join(MANIFEST_TABLES)}", source=manifest,
                              field=unknown[0])
        chain = doc.get("chain", {})
        if not isinstance(chain, dict):
            raise SchemaError("expected a [chain] table of settings", source=manifest, field="chain")
        entries = doc.get("layers")
        if not isinstance(entries, dict) or not entries:
            raise SchemaError("expected a [layers.NAME] table for each layer", source=manifest, field="layers")
        root = manifest.parent
        layers: dict[str, Layer] = {}
        registry = plugins()  # the installed packages' metadata read once for every layer
        for layer_name, entry in entries.items():
            check_layer_entry(entry, manifest, f"layers.{layer_name}")
            options = {k: v for k, v in entry.items() if k not in ("plugin", "path")}
            layers[layer_name] = plugin_for(entry, manifest, f"layers.{layer_name}", registry).open(
                root / entry["path"], name=layer_name, **options)
        meta = doc.get("scene", {})
        if not isinstance(meta, dict):
            raise SchemaError(f"expected a [scene] table, found {type(meta).__name__}", source=manifest, field="scene")
        for key in ("name", "crs"):
            if key in meta and not isinstance(meta[key], str):
                raise SchemaError(f"expected text, found {type(meta[key]).__name__}", source=manifest,
                                  field=f"scene.{key}")
        crs = meta.get("crs") or _default_crs(layers)
        return cls(layers, crs, name=meta.get("name", root.name), root=root, settings=chain)

    @classmethod
    def from_layers(cls, layers: Mapping[str, Layer] | Iterable[Layer], crs: Any = None, *,
                    name: str = "scene") -> Scene:
        """A scene of already-open layers (a mapping by name, or layers named by ``.name``)."""
        mapping = dict(layers) if isinstance(layers, Mapping) else {layer.name: layer for layer in layers}
        return cls(mapping, crs if crs is not None else _default_crs(mapping), name=name)

    # --- access -------------------------------------------------------------------------
    def __getitem__(self, name: str) -> Layer:
        try:
            return self._layers[name]
        except KeyError:
            raise InputError(f"no layer named {name!r}; layers: {', '.join(self._layers)}",
                             source=f"scene {self.name!r}") from None

    def __contains__(self, name: object) -> bool:
        return name in self._layers

    def __iter__(self) -> Iterator[str]:
        return iter(self._layers)

    def __len__(self) -> int:
        return len(self._layers)

    @property
    def layers(self) -> dict[str, Layer]:
        return dict(self._layers)

    @overload
    def first(self, plugin: str, *, required: Literal[True] = ...) -> Layer: ...

    @overload
    def first(self, plugin: str, *, required: bool) -> Layer | None: ...

    def first(self, plugin: str, *, required: bool = True) -> Layer | None:
        """The first layer of a plugin kind (e.g. ``"hirise_dtm"``)."""
        for layer in self._layers.values():
            if layer.plugin == plugin:
                return layer
        if required:
            raise InputError(f"no {plugin!r} layer in the scene; layers: {self.describe_layers()}",
                             source=f"scene {self.name!r}")
        return None

    def describe_layers(self) -> str:
        return ", ".join(f"{n} ({layer.plugin})" for n, layer in self._layers.items())

    def _layer(self, layer: str | Layer) -> Layer:
        return self[layer] if isinstance(layer, str) else layer

    # --- queries ------------------------------------------------------------------------
    def values_at(self, layer: str | Layer, points: Any, *, band: int = 1) -> np.ndarray:
        """Raster values under points (NaN for nodata or outside the raster).

        ``points``: a GeoSeries/GeoDataFrame in any Mars CRS (reprojected), or shapely Points
        or an (N, 2) array in the scene CRS (the rule of :mod:`gisslip.geoinput`).
        """
        lyr = self._layer(layer)
        if not isinstance(lyr, RasterLayer):
            raise InputError("values_at needs a raster layer", source=lyr.name)
        return lyr.sample(points, band=band)

    def zonal_stats(self, layer: str | Layer, polygons: Any,
                    stats: Sequence[str] = ("mean", "std", "min", "max", "count")):
        """Statistics of a raster layer over each polygon: a DataFrame, one float column per statistic.

        The rows keep the index of ``polygons`` (a GeoSeries or GeoDataFrame; positions
        otherwise), so the result joins back onto them, filtered or not:
        ``footprints.join(scene.zonal_stats("themis_ti", footprints[keep]))``. It carries no
        geometry of its own, which would collide with the polygons' in such a join.
        """
        return self._layer(layer).zonal(polygons, stats)

    def features_within(self, layer: str | Layer, geometry: Any, distance: float = 0.0):
        """Features of a vector layer intersecting ``geometry`` buffered by ``distance`` metres."""
        lyr = self._layer(layer)
        if not isinstance(lyr, VectorLayer) or lyr.kind is LayerKind.TABLE:
            raise InputError("features_within needs a vector layer", source=lyr.name)
        return lyr.within(geometry, distance)

    def footprints_near(self, point: Any, distance: float, layer: str | None = None):
        """GTS footprints within ``distance`` metres of a point."""
        lyr = self[layer] if layer else self.first("gts_footprints")
        if not (isinstance(point, shapely.Geometry) or hasattr(point, "geometry")):
            point = shapely.Point(points_xy(point, self.crs, source="point")[0])
        return self.features_within(lyr, point, distance)

    def drives_inside(self, polygon: Any, layer: str | None = None):
        """Drives intersecting a polygon."""
        return self.features_within(self[layer] if layer else self.first("drives"), polygon)

    def nearest(self, source: Any, target: str | Layer, *, same: str | None = None,
                max_distance: float | None = None, target_columns: Sequence[str] | None = None):
        """For each feature of ``source``, the nearest feature of ``target``.

        Parameters
        ----------
        source : layer name, Layer or GeoDataFrame
        target : layer name or Layer
        same : str, optional
            A column both share; a match must have the same value (e.g. ``"terrain_class"``).
        max_distance : float, optional
            Metres; farther features do not match.
        target_columns : sequence of str, optional
            Target columns to carry over (prefixed ``nearest_``); the target's id column
            is always carried.

        Returns
        -------
        geopandas.GeoDataFrame
            ``source`` rows (its index kept) with ``nearest_<id>``, the carried columns and
            ``nearest_distance_m``, each of the target column's kind: integer and boolean
            columns as pandas' nullable ``Int64``/``boolean`` (missing where nothing matched),
            float columns and the distance with NaN there.
        """
        import geopandas as gpd
        import pandas as pd

        src = self._vector_frame(source)
        tgt_layer = self._layer(target)
        tgt = self._vector_frame(tgt_layer)
        id_col = getattr(tgt_layer, "id_column", None) or "index"
        tgt = tgt.reset_index(names="index") if id_col == "index" else tgt
        carry = [id_col, *[c for c in (target_columns or ()) if c != id_col]]
        for frame, label in ((src, "source"), (tgt, "target")):
            if same is not None and same not in frame.columns:
                raise SchemaError(f"{label} has no column {same!r} to match on", source=label, field=same)
        rows = src.reset_index(drop=True)  # matched by position; the caller's index is put back below
        groups = [(rows, tgt)] if same is None else [
            (rows[rows[same] == value], tgt[tgt[same] == value]) for value in pd.unique(rows[same])]
        pieces = [_nearest_rows(s, t, carry, max_distance) for s, t in groups if len(s) and len(t)]
        # The target's own dtypes: numbers stay numbers (float where a row found no match).
        found = pd.concat(pieces) if pieces else pd.DataFrame(tgt[carry].iloc[:0]).assign(
            nearest_distance_m=pd.Series(dtype=float))
        found = found.reindex(rows.index)
        for c in carry:  # integers and booleans stay so where a row found no match: pandas' nullable dtypes
            kind = tgt[c].dtype.kind
            if kind in "iub":
                found[c] = found[c].astype("boolean" if kind == "b" else "Int64")
        found = found.rename(columns={c: f"nearest_{c}" for c in carry})
        found["nearest_distance_m"] = found["nearest_distance_m"].astype(float)
        found.index = src.index
        return gpd.GeoDataFrame(pd.concat([src.drop(columns="geometry"), found], axis=1), geometry=src.geometry,
                                crs=self.crs)

    def predict_slip_at(self, model: Any, points: Any, heading_deg: Any = "worst", *, ti: Any = "themis_ti",
                        limit_pct: float = 30.0):
        """Predicted slip at points for a heading (``"worst"``: straight uphill).

        Parameters
        ----------
        model : MixtureOfExperts or path to its JSON
        points : shapely Points, GeoSeries/GeoDataFrame or (N, 2) array
            A GeoSeries/GeoDataFrame in any Mars CRS is reprojected to the scene CRS; bare
            Points and arrays are in the scene CRS.
        heading_deg : float, array_like or "worst"
            Degrees clockwise from grid north.
        ti : layer name, RasterLayer or GeoDataFrame of fitted GTS footprints
            Thermal inertia on the model's own scale (THEMIS for a THEMIS-gated model).
        limit_pct : float
            Slip limit of ``p_exceed``, percent.

        Returns
        -------
        geopandas.GeoDataFrame
            Per point, with the index of ``points`` when it has one (GeoSeries/GeoDataFrame):
            ``x``, ``y`` and a point geometry in the scene CRS, slope along the heading, TI,
            class, ``slip_mean_pct``, ``slip_std_pct``, ``p_exceed``, ``expert`` and ``flags``
            (see :mod:`gisslip.riskmap`).
        """
        import geopandas as gpd

        from gisslip.riskmap import predict_at

        pred = predict_at(model, self.first("hirise_dtm"), self._ti_source(ti), points, heading_deg,
                          classes=self.first("terrain_classes", required=False), limit_pct=limit_pct)
        index = caller_index(points, len(pred))
        if index is not None:
            pred.index = index
        return gpd.GeoDataFrame(pred, geometry=gpd.points_from_xy(pred["x"], pred["y"]), crs=self.crs)

    def route_risk(self, model: Any, path: Any, *, ti: Any = "themis_ti", limit_pct: float = 30.0):
        """Slip risk along a planned path (LineString or waypoints in the scene CRS, or a GeoSeries in any Mars CRS).

        Returns the per-segment GeoDataFrame and the summary of :func:`gisslip.route.route_risk`
        (maximum slip, P(any segment exceeds the limit), time factor).
        """
        from gisslip.route import route_risk

        return route_risk(model, self.first("hirise_dtm"), self._ti_source(ti), path,
                          classes=self.first("terrain_classes", required=False), limit_pct=limit_pct)

    def _ti_source(self, ti: Any) -> Any:
        return self[ti] if isinstance(ti, str) else ti

    def _vector_frame(self, source: Any):
        if isinstance(source, (str, Layer)):
            lyr = self._layer(source)
            if not isinstance(lyr, VectorLayer) or lyr.kind is LayerKind.TABLE:
                raise InputError("expected a vector layer", source=lyr.name)
            return lyr.data
        if not hasattr(source, "geometry"):
            raise InputError(f"expected a layer name, a Layer or a GeoDataFrame, got {type(source).__name__}",
                             source="source")
        if source.crs is None:  # the rule of gisslip.geoinput: no CRS means the scene's
            return source.set_crs(self.crs)
        crs = ensure_mars(source.crs, source="features")
        return source if same_crs(crs, self.crs) else source.to_crs(self.crs)

    def info(self) -> dict[str, Any]:
        """A JSON-ready summary of the scene and each layer."""
        return {"name": self.name, "crs": self.crs.name, "root": str(self.root) if self.root else None,
                "layers": {n: layer.info() for n, layer in self._layers.items()}}

    def __repr__(self) -> str:
        return f"<Scene {self.name!r}: {len(self)} layers in {self.crs.name!r}>"

    def _repr_html_(self) -> str:
        """Jupyter's view: the layers with CRS and extent, a thumbnail of a map with its legend."""
        from gisslip.notebook import scene_html

        return scene_html(self)


def _nearest_rows(rows: Any, targets: Any, carry: list[str], max_distance: float | None) -> Any:
    """The carried target columns and the distance of the nearest target of each row (by position)."""
    import geopandas as gpd
    import pandas as pd

    joined = gpd.sjoin_nearest(rows[["geometry"]], targets[[*carry, "geometry"]], how="left",
                               max_distance=max_distance, distance_col="nearest_distance_m")
    joined = joined[~joined.index.duplicated(keep="first")]  # ties: the first target
    return pd.DataFrame(joined[[*carry, "nearest_distance_m"]])


def check_layer_entry(entry: Any, source: Path, field: str) -> None:
    """A layer entry of ``scene.toml`` or ``run.json``: a table with text ``plugin`` and ``path``."""
    if not isinstance(entry, dict):
        raise SchemaError(f"expected a table with 'plugin' and 'path', found {type(entry).__name__}", source=source,
                          field=field)
    for key in ("plugin", "path"):
        if key not in entry:
            raise SchemaError("missing key; a layer needs 'plugin' and 'path'", source=source, field=f"{field}.{key}")
        if not isinstance(entry[key], str) or not entry[key]:
            raise SchemaError(f"expected text, found {entry[key]!r}", source=source, field=f"{field}.{key}")


def plugin_for(entry: Mapping[str, Any], source: Path, field: str,
               registry: Mapping[str, type[Layer]] | None = None) -> type[Layer]:
    """The plugin class a ``scene.toml`` or ``run.json`` layer entry names, or an error naming the file
    (``registry``: one :func:`gisslip.layer.plugins` read shared by the entries of one file)."""
    try:
        return get_plugin(entry["plugin"], registry)
    except PluginError as exc:
        raise PluginError(f"{source}: field '{field}.plugin': {exc}") from None


def _default_crs(layers: Mapping[str, Layer]) -> CRS:
    for layer in layers.values():  # the DTM's grid is the output grid of the risk maps
        if layer.plugin == "hirise_dtm" and layer.crs is not None:
            return layer.crs
    for kind in (LayerKind.RASTER, LayerKind.VECTOR):
        for layer in layers.values():
            if layer.kind is kind and layer.crs is not None:
                return layer.crs
    raise CRSError("no layer with a CRS to take the scene CRS from", source="scene")


def write_manifest(path: str | os.PathLike[str], layers: Mapping[str, Mapping[str, Any]], *,
                   name: str = "scene", crs_wkt: str | None = None, chain: Mapping[str, Any] | None = None,
                   scene: Mapping[str, str] | None = None) -> Path:
    """Write a ``scene.toml`` atomically (``layers``: name -> {plugin, path, ...}; ``chain``: the
    ``[chain]`` settings of ``gisslip run``, scalars and lists of numbers; ``scene``: more keys
    of the ``[scene]`` table, such as ``rems_products``)."""
    from gisslip._atomic import write_text_atomic

    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return json.dumps(str(v), ensure_ascii=False)  # a TOML basic string: JSON's escapes are TOML's

    lines = ["[scene]", f"name = {value(name)}"]
    if crs_wkt:
        lines.append(f"crs = {value(crs_wkt)}")
    lines += [f"{k} = {value(v)}" for k, v in (scene or {}).items()]
    for layer_name, entry in layers.items():
        lines += ["", f"[layers.{layer_name}]"] + [f"{k} = {value(v)}" for k, v in entry.items()]
    if chain:
        lines += ["", "[chain]"] + [f"{k} = {value(v)}" for k, v in chain.items() if v is not None]
    path = Path(path)
    return write_text_atomic(path / MANIFEST_NAME if path.is_dir() else path, "\n".join(lines) + "\n")
