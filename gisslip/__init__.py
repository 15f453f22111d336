"""gisslip: predict where a Mars rover will slip in sand, from thermal inertia.

The package root re-exports the small public API; the parts live in their modules:
:mod:`gisslip.crs` (Mars CRSs), :mod:`gisslip.pose` and :mod:`gisslip.footprint` (rover
poses and GTS footprints), :mod:`gisslip.layer` and :mod:`gisslip.layers` (layer plugins),
:mod:`gisslip.scene` (scenes and spatial queries), :mod:`gisslip.thermal` (thermal model and
TI fits), :mod:`gisslip.slip` (slip models), :mod:`gisslip.viewer` (browser viewer).

The names are loaded on first use (PEP 562), so ``import gisslip.thermal`` or
``import gisslip.slip`` loads neither rasterio, geopandas nor the scene: each part can be used
alone.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import Any

try:
    __version__ = version("gisslip")  # the one place: pyproject.toml
except PackageNotFoundError:  # pragma: no cover - a source tree that was never installed
    __version__ = "0+unknown"

#: Public name -> module that defines it.
_EXPORTS = {
    "errors": "gisslip.errors",
    "RoverPose": "gisslip.pose",
    "GTSMount": "gisslip.footprint",
    "FootprintEllipse": "gisslip.footprint",
    "footprint_ellipse": "gisslip.footprint",
    "gts_footprint": "gisslip.footprint",
    "gts_footprints": "gisslip.footprint",
    "Scene": "gisslip.scene",
    "open_layer": "gisslip.layer",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'gisslip' has no attribute {name!r}")
    value = importlib.import_module(module) if name == "errors" else getattr(importlib.import_module(module), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
