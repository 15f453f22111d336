"""The rover traverse: the MMGIS GeoJSON of the driven path (lon/lat/elevation on Mars)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gisslip.crs import GEOGRAPHIC, geodesic_lengths_m
from gisslip.layer import Style
from gisslip.layer_vector import VectorLayer, data_suffix

__all__ = ["Traverse"]


class Traverse(VectorLayer):
    """The driven path, one (Multi)LineString per drive, in driving order.

    Reads MMGIS traverse GeoJSON (no ``crs`` member: planetocentric lon/lat on the Mars
    sphere, ``IAU_2015:49900``) or any line layer with a Mars CRS. Adds ``segment_index``
    (file order) and ``length_m``, the great-circle length on the Mars sphere of each
    feature (computed in every CRS the same way, so it survives reprojection). The file's
    own ``Length`` column, when present, is kept.
    """

    description = "Rover traverse"
    units = "m"
    implied_crs = GEOGRAPHIC
    geometry_types = ("LineString", "MultiLineString")
    id_column = "segment_index"
    min_rows = 1
    default_style = Style(label="Traverse", color="#ffffff", line_width=3.0)

    @classmethod
    def sniff(cls, path: Path) -> bool:
        return data_suffix(path) in (".geojson", ".json") and "travers" in path.name.lower()

    def normalise(self, frame):
        frame = frame.copy()
        frame["segment_index"] = np.arange(len(frame))
        frame["length_m"] = geodesic_lengths_m(frame.geometry.values, frame.crs)
        return frame

    @property
    def total_length_m(self) -> float:
        return float(self.data["length_m"].sum())
