"""The layer protocol: what every layer plugin provides, and the plugin registry.

A layer is a named dataset with a CRS, a kind (raster, vector or table), units, a valid
range and a default style. Each layer kind is a plugin class registered under the entry
point group ``gisslip.layers``; gisslip's own plugins live in :mod:`gisslip.layers` and a
third-party package adds one the same way, in its ``pyproject.toml`` (``docs/plugins.md``)::

    [project.entry-points."gisslip.layers"]
    my_kind = "my_package.layers:MyLayer"

The viewer and the GeoPackage export use only this interface (``kind``, ``style``,
``units``, ``band_units``, ``band_style``, ``valid_range``, ``read``/``data``, ``sample``,
``zonal``) and never special-case a layer kind.

This module is the protocol alone and imports neither rasterio nor geopandas. The concrete
kinds a plugin derives from live in :mod:`gisslip.layer_raster` (``RasterLayer``) and
:mod:`gisslip.layer_vector` (``VectorLayer``, ``TableLayer``), the column checks in
:mod:`gisslip.table_checks`; import them from there. They import this module, never the
other way round (``tests/test_architecture.py`` refuses import cycles).
"""

from __future__ import annotations

import abc
import dataclasses
import enum
import os
from collections.abc import Mapping, Sequence
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np
from pyproj import CRS

from gisslip.crs import ensure_mars
from gisslip.errors import InputError, PluginError

__all__ = [
    "LayerKind",
    "Category",
    "Style",
    "Layer",
    "plugins",
    "get_plugin",
    "open_layer",
    "ENTRY_POINT_GROUP",
    "LAYER_TAG",
    "caller_index",
]

#: Names this module once re-exported -> where they live (a lookup here says so; nothing is imported).
_MOVED = {
    "RasterLayer": "gisslip.layer_raster",
    "cells_in_polygons": "gisslip.layer_raster",
    "VectorLayer": "gisslip.layer_vector",
    "TableLayer": "gisslip.layer_vector",
    "data_suffix": "gisslip.layer_vector",
    "numeric_column": "gisslip.table_checks",
    "check_finite": "gisslip.table_checks",
    "check_range": "gisslip.table_checks",
}


def __getattr__(name: str) -> Any:
    where = _MOVED.get(name)
    hint = f": import it from {where} (which imports this module, not the other way round)" if where else ""
    raise AttributeError(f"module 'gisslip.layer' has no attribute {name!r}{hint}")


ENTRY_POINT_GROUP = "gisslip.layers"
#: GeoTIFF metadata tag naming the plugin of a raster gisslip wrote (used when sniffing).
LAYER_TAG = "GISSLIP_LAYER"


class LayerKind(str, enum.Enum):
    """What a layer holds."""

    RASTER = "raster"
    VECTOR = "vector"
    TABLE = "table"


@dataclasses.dataclass(frozen=True)
class Category:
    """One class of a categorical raster or attribute: its value, label and colour."""

    value: int
    label: str
    color: str


@dataclasses.dataclass(frozen=True)
class Style:
    """How a layer is drawn by default (viewer, QGIS styles, legends).

    Parameters
    ----------
    label : str
        Legend title, with units where they apply (e.g. ``"Thermal inertia (J m-2 K-1 s-1/2)"``).
    colormap : str, optional
        A matplotlib colormap name for continuous values.
    vmin, vmax : float, optional
        Colour range; the layer's valid range when None.
    attribute : str, optional
        Vector layers: the column that drives the colour (None: one ``color``).
    color : str
        Single colour of a vector layer without ``attribute``, ``#rrggbb``.
    categories : tuple of Category
        Categorical rasters or attributes: the classes in legend order.
    line_width : float
        Lines and polygon outlines, pixels.
    opacity : float
        0 (transparent) to 1.
    log : bool
        Colour on a log scale (thermal inertia spans decades).
    """

    label: str
    colormap: str | None = None
    vmin: float | None = None
    vmax: float | None = None
    attribute: str | None = None
    color: str = "#ffffff"
    categories: tuple[Category, ...] = ()
    line_width: float = 2.0
    opacity: float = 1.0
    log: bool = False

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (categories as lists)."""
        d = dataclasses.asdict(self)
        d["categories"] = [dataclasses.asdict(c) for c in self.categories]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Style:
        d = dict(d)
        d["categories"] = tuple(Category(**c) for c in d.get("categories", ()))
        return cls(**d)

    def replace(self, **changes: Any) -> Style:
        return dataclasses.replace(self, **changes)

    def colorize(self, values: Any, *, valid_range: tuple[float, float] | None = None) -> np.ndarray:
        """RGBA colours (uint8, shape (..., 4)) for ``values``; NaN is transparent.

        The one place where values become colours: the viewer, legends and exports call it.
        """
        from matplotlib import colormaps
        from matplotlib.colors import to_rgba

        v = np.asarray(values, dtype=float)
        out = np.zeros(v.shape + (4,), np.uint8)
        finite = np.isfinite(v)
        if self.categories:
            for cat in self.categories:
                out[finite & (v == cat.value)] = np.round(np.array(to_rgba(cat.color)) * 255).astype(np.uint8)
            return out
        if self.colormap is None:
            out[finite] = np.round(np.array(to_rgba(self.color)) * 255).astype(np.uint8)
            return out
        lo, hi = self.range(valid_range)
        if self.log:
            lo, hi = np.log10(max(lo, 1e-12)), np.log10(max(hi, 1e-12))
            with np.errstate(divide="ignore", invalid="ignore"):
                v = np.log10(v)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.clip((v - lo) / (hi - lo if hi > lo else 1.0), 0.0, 1.0)
        rgba = colormaps[self.colormap](np.where(finite, t, 0.0), bytes=True)
        out[finite] = rgba[finite]
        return out

    def range(self, valid_range: tuple[float, float] | None = None) -> tuple[float, float]:
        """The colour range: ``vmin``/``vmax``, else ``valid_range``, else (0, 1)."""
        lo, hi = valid_range if valid_range is not None else (0.0, 1.0)
        return (float(self.vmin if self.vmin is not None else lo), float(self.vmax if self.vmax is not None else hi))


_L = TypeVar("_L", bound="Layer")


class Layer(abc.ABC):
    """Base of every layer plugin.

    Subclasses set the class attributes and implement :meth:`validate` (called by
    :meth:`open`), :meth:`sample` and :meth:`zonal`. Construct layers with :meth:`open`.

    Attributes
    ----------
    plugin : str
        The entry-point name the plugin is registered under.
    kind : LayerKind
    units : str
        Units of the layer's values (``""`` for none).
    valid_range : tuple of float or None
        Values outside it are invalid input.
    default_style : Style
    """

    plugin: ClassVar[str] = ""
    kind: ClassVar[LayerKind]
    units: ClassVar[str] = ""
    valid_range: ClassVar[tuple[float, float] | None] = None
    default_style: ClassVar[Style] = Style(label="layer")
    description: ClassVar[str] = ""
    #: File suffixes the plugin claims when sniffing (lower case, with the dot).
    suffixes: ClassVar[tuple[str, ...]] = ()
    #: CRS assumed when the file declares none (None: a missing CRS is an error).
    implied_crs: ClassVar[Any] = None

    def __init__(self, path: str | os.PathLike[str], *, name: str | None = None, crs: Any = None,
                 style: Style | None = None, **options: Any) -> None:
        self.path = Path(path)
        self.name = name or self.path.stem
        self.style = style or self.default_style
        self.options = options
        self._crs_override = crs

    @classmethod
    def open(cls: type[_L], path: str | os.PathLike[str], *, name: str | None = None, crs: Any = None,
             style: Style | None = None, **options: Any) -> _L:
        """Open and validate a layer file.

        Parameters
        ----------
        path : path-like
            The layer's file.
        name : str, optional
            Layer name; the file stem by default.
        crs : optional
            CRS to use when the file declares none (an explicit Earth CRS in the file is
            still refused).
        style : Style, optional
            Overrides :attr:`default_style`.
        **options
            Plugin-specific options.
        """
        path = Path(path)
        if not path.exists():
            raise InputError(f"file not found (for a {cls.plugin or cls.__name__} layer)", source=path)
        layer = cls(path, name=name, crs=crs, style=style, **options)
        layer.validate()
        return layer

    @classmethod
    def sniff(cls, path: Path) -> bool:
        """True when this plugin recognises ``path`` (used by :func:`open_layer` without a plugin)."""
        return False

    @abc.abstractmethod
    def validate(self) -> None:
        """Read what is needed and raise a :mod:`gisslip.errors` exception on bad input."""

    @property
    @abc.abstractmethod
    def crs(self) -> CRS:
        """The layer's Mars CRS."""

    @property
    @abc.abstractmethod
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) in the layer's CRS."""

    @abc.abstractmethod
    def sample(self, points: Any) -> Any:
        """Values at points (rasters: an array; vectors: the features under each point)."""

    @abc.abstractmethod
    def zonal(self, polygons: Any, stats: Sequence[str] = ("mean", "std", "min", "max", "count")) -> Any:
        """Statistics of the layer over each polygon, as a DataFrame with one row per polygon."""

    def band_units(self, band: int = 1) -> str:
        """Units of one band's values: :attr:`units` (a raster's file may name its own per band)."""
        return self.units

    def band_style(self, band: int = 1) -> Style | None:
        """The style of one band, when the plugin knows it (None: derive one from the data).

        Band 1 is :attr:`style`; multi-band plugins override this.
        """
        return self.style if band == 1 else None

    def _resolve_crs(self, declared: Any) -> CRS:
        """The declared CRS, else the override, else the plugin's implied CRS, checked for Mars."""
        crs = declared
        if crs is None:
            crs = self._crs_override if self._crs_override is not None else self.implied_crs
        return ensure_mars(crs, source=self.path)

    def info(self) -> dict[str, Any]:
        """A JSON-ready summary (``gisslip info``, metadata in exports)."""
        return {"name": self.name, "plugin": self.plugin, "kind": self.kind.value, "path": str(self.path),
                "crs": self.crs.name if self.crs is not None else None,
                "crs_units": "deg" if self.crs is not None and self.crs.is_geographic else "m", "units": self.units,
                "valid_range": self.valid_range,
                "bounds": [round(b, 3) for b in self.bounds]}

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name!r} ({self.plugin}, {self.kind.value}) {self.path}>"


def caller_index(values: Any, n: int) -> Any:
    """The pandas index of ``values`` (a GeoSeries, GeoDataFrame or Series) when it has ``n`` rows, else None.

    A query's result rows keep it, so that they join back onto what the caller passed in.
    """
    index = getattr(values, "index", None) if hasattr(values, "iloc") else None
    return index if index is not None and len(index) == n else None


def plugins() -> dict[str, type[Layer]]:
    """Layer plugins registered under the ``gisslip.layers`` entry-point group, by name.

    Read from the installed packages' metadata on every call (a few milliseconds), so a
    plugin installed while a program runs is found and nothing is cached at module level.
    """
    found: dict[str, type[Layer]] = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            cls = ep.load()
        except Exception as exc:  # a third party's import can fail any way: name the plugin, keep the cause
            raise PluginError(f"layer plugin {ep.name!r} ({ep.value}) failed to load: {exc}") from exc
        if not (isinstance(cls, type) and issubclass(cls, Layer)):
            raise PluginError(f"layer plugin {ep.name!r} ({ep.value}) is not a gisslip.layer.Layer subclass")
        cls.plugin = ep.name
        found[ep.name] = cls
    return found


def get_plugin(name: str, registry: Mapping[str, type[Layer]] | None = None) -> type[Layer]:
    """The plugin class registered as ``name`` (in ``registry``, one :func:`plugins` read that a
    caller opening many layers shares; by default read now)."""
    registry = plugins() if registry is None else registry
    if name not in registry:
        raise PluginError(f"unknown layer plugin {name!r}; known plugins: {', '.join(sorted(registry))}")
    return registry[name]


def open_layer(path: str | os.PathLike[str], plugin: str | None = None, **kwargs: Any) -> Layer:
    """Open a layer file with a named plugin, or the first plugin that recognises it.

    Parameters
    ----------
    path : path-like
    plugin : str, optional
        Entry-point name (``gisslip.layer.plugins()`` lists them).
    **kwargs
        Passed to :meth:`Layer.open` (``name``, ``crs``, ``style``, plugin options).

    Examples
    --------
    The sample scene's traverse, by plugin name and by sniffing:

    >>> from pathlib import Path
    >>> import gisslip
    >>> sample = Path(gisslip.__file__).resolve().parents[1] / "sample_data"
    >>> layer = open_layer(sample / "traverse.geojson", plugin="traverse")
    >>> layer.kind.value, len(layer.data) > 0
    ('vector', True)
    >>> open_layer(sample / "dtm.tif").plugin
    'hirise_dtm'
    """
    path = Path(path)
    if plugin is not None:
        return get_plugin(plugin).open(path, **kwargs)
    if not path.exists():
        raise InputError("file not found", source=path)
    for cls in plugins().values():
        if cls.sniff(path):
            return cls.open(path, **kwargs)
    raise PluginError(f"{path}: no layer plugin recognises this file; name one with plugin= "
                      f"({', '.join(sorted(plugins()))})")
