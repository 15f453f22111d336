"""gisslip: predict where a Mars rover will slip in sand, from thermal inertia.

The package root re-exports the small public API; the parts live in their modules:
:mod:`gisslip.crs` (Mars CRSs), :mod:`gisslip.pose` and :mod:`gisslip.footprint` (rover
poses and GTS footprints), :mod:`gisslip.layer` and :mod:`gisslip.layers` (layer plugins),
:mod:`gisslip.scene` (scenes and spatial queries), :mod:`gisslip.thermal` (thermal model and
TI fits), :mod:`gisslip.slip` (slip models), :mod:`gisslip.viewer` (browser viewer).
"""

from __future__ import annotations

__version__ = "0.1.0"

from gisslip import errors
from gisslip.footprint import FootprintEllipse, GTSMount, footprint_ellipse, gts_footprint, gts_footprints
from gisslip.layer import open_layer
from gisslip.pose import RoverPose
from gisslip.scene import Scene

__all__ = [
    "__version__",
    "errors",
    "RoverPose",
    "GTSMount",
    "FootprintEllipse",
    "footprint_ellipse",
    "gts_footprint",
    "gts_footprints",
    "Scene",
    "open_layer",
]
