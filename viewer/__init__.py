"""The viser browser viewer (``gisslip.viewer``): 3D terrain and map view of a scene's layers.

:class:`Viewer` serves a :class:`gisslip.Scene` (plus a run's outputs and fitted model) on
127.0.0.1; ``gisslip view SCENE`` is the command line. See ``docs/viewer.md``.
"""

from .app import ELEVATION_UNITS, Viewer, is_loopback
from .terrain import DEFAULT_TRIANGLE_BUDGET, TerrainGrid

__all__ = ["Viewer", "TerrainGrid", "DEFAULT_TRIANGLE_BUDGET", "ELEVATION_UNITS", "is_loopback"]
