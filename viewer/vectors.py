"""Vector layers as viewer geometry: points, draped lines, draped polygons, labels.

Drawing is decided by geometry type and style only: points become a point cloud, lines
become line segments densified to the terrain cell and lifted onto it (with a marker point
at each feature's middle when the style colours by an attribute, so a drive is a dot
coloured by its slip), polygons become a draped, triangulated mesh with an outline.
Colours come from the layer's :class:`~gisslip.layer.Style` (``attribute`` column through
:meth:`Style.colorize`).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import shapely

from gisslip.layer import Style

__all__ = ["feature_colors", "VectorGeometry", "vector_geometry", "LABEL_COLUMNS", "label_points"]

#: Text columns whose values label features (one label per distinct value), first found wins.
LABEL_COLUMNS = ("site", "name", "label")
#: sRGB of a feature whose colouring attribute is missing.
MISSING_RGBA = np.array([140, 140, 140, 255], np.uint8)
#: Lift above the terrain, metres (so lines and polygons are not hidden in it).
LIFT_M = 0.25


def feature_colors(style: Style, frame: Any, valid_range: tuple[float, float] | None = None) -> np.ndarray:
    """(n, 4) uint8 sRGB colours of the features: ``style.attribute`` through the style, else ``style.color``."""
    n = len(frame)
    if style.attribute and style.attribute in frame.columns:
        values = np.asarray(frame[style.attribute].to_numpy(), dtype=float)
        rgba = style.colorize(values, valid_range=valid_range)
        rgba[rgba[:, 3] == 0] = MISSING_RGBA
        rgba[:, 3] = 255
        return rgba
    return style.replace(colormap=None, categories=()).colorize(np.zeros(n))


@dataclasses.dataclass
class VectorGeometry:
    """Local-frame geometry of one vector layer (arrays may be empty)."""

    points: np.ndarray  # (P, 3) float32
    point_colors: np.ndarray  # (P, 3) uint8
    point_feature: np.ndarray  # (P,) row of the feature
    segments: np.ndarray  # (S, 2, 3) float32
    segment_colors: np.ndarray  # (S, 2, 3) uint8
    tri_vertices: np.ndarray  # (T*3, 3) float32
    tri_colors: np.ndarray  # (T*3, 4) uint8
    point_size: float = 1.0

    @property
    def empty(self) -> bool:
        return not (len(self.points) or len(self.segments) or len(self.tri_vertices))


def _empty(point_size: float = 1.0) -> VectorGeometry:
    return VectorGeometry(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8), np.zeros(0, np.int64),
                          np.zeros((0, 2, 3), np.float32), np.zeros((0, 2, 3), np.uint8),
                          np.zeros((0, 3), np.float32), np.zeros((0, 4), np.uint8), point_size)


def _line_segments(lines: np.ndarray, owner: np.ndarray, colors: np.ndarray, grid: Any, step: float):
    """Segments of (multi)lines densified to ``step`` m and draped; colours per owner row."""
    dense = shapely.segmentize(lines, max_segment_length=step)
    parts, part_owner = shapely.get_parts(dense, return_index=True)
    if len(parts) == 0:
        return np.zeros((0, 2, 3), np.float32), np.zeros((0, 2, 3), np.uint8)
    coords, vpart = shapely.get_coordinates(parts, return_index=True)
    same = vpart[1:] == vpart[:-1]
    a, b = coords[:-1][same], coords[1:][same]
    row = owner[part_owner[vpart[:-1][same]]]
    za = grid.drape_z(a[:, 0], a[:, 1], LIFT_M)
    zb = grid.drape_z(b[:, 0], b[:, 1], LIFT_M)
    ax, ay = grid.to_local(a[:, 0], a[:, 1])
    bx, by = grid.to_local(b[:, 0], b[:, 1])
    seg = np.stack([np.column_stack([ax, ay, za]), np.column_stack([bx, by, zb])], axis=1).astype(np.float32)
    col = np.repeat(colors[row, None, :3], 2, axis=1)
    return seg, col


def vector_geometry(frame: Any, style: Style, grid: Any, valid_range: tuple[float, float] | None = None,
                    ) -> VectorGeometry:
    """Local-frame points, segments and draped triangles of a GeoDataFrame in the scene CRS."""
    cell = min(grid.cell)
    size = max(0.6, 1.5 * cell) * max(0.5, style.line_width / 3.0)
    out = _empty(point_size=size)
    if len(frame) == 0:
        return out
    geoms = np.asarray(frame.geometry.values, dtype=object)
    valid = ~(shapely.is_missing(geoms) | shapely.is_empty(geoms))
    colors = feature_colors(style, frame, valid_range)
    types = shapely.get_type_id(geoms)
    rows = np.arange(len(geoms))
    # points (Point=0, MultiPoint=4)
    pt = valid & np.isin(types, (0, 4))
    pts_list, pcol, pfeat = [], [], []
    if pt.any():
        parts, owner = shapely.get_parts(geoms[pt], return_index=True)
        xy = shapely.get_coordinates(parts)
        pts_list.append(xy)
        pcol.append(colors[rows[pt][owner], :3])
        pfeat.append(rows[pt][owner])
    # lines (LineString=1, MultiLineString=5)
    ln = valid & np.isin(types, (1, 5))
    seg_list, seg_col = [], []
    if ln.any():
        s, c = _line_segments(geoms[ln], rows[ln], colors, grid, cell)
        seg_list.append(s)
        seg_col.append(c)
        if style.attribute and style.attribute in frame.columns:
            mid = shapely.line_interpolate_point(geoms[ln], 0.5, normalized=True)
            pts_list.append(shapely.get_coordinates(mid))
            pcol.append(colors[rows[ln], :3])
            pfeat.append(rows[ln])
    # polygons (Polygon=3, MultiPolygon=6)
    pg = valid & np.isin(types, (3, 6))
    if pg.any():
        polys = shapely.segmentize(geoms[pg], max_segment_length=cell)
        tris = shapely.constrained_delaunay_triangles(polys)
        tparts, towner = shapely.get_parts(tris, return_index=True)
        if len(tparts):
            ring = shapely.get_exterior_ring(tparts)
            tc = shapely.get_coordinates(ring).reshape(-1, 4, 2)[:, :3, :]  # drop the closing vertex
            flat = tc.reshape(-1, 2)
            lx, ly = grid.to_local(flat[:, 0], flat[:, 1])
            lz = grid.drape_z(flat[:, 0], flat[:, 1], LIFT_M)
            out.tri_vertices = np.column_stack([lx, ly, lz]).astype(np.float32)
            out.tri_colors = np.repeat(colors[rows[pg][towner]], 3, axis=0)
        rings = shapely.get_exterior_ring(shapely.get_parts(polys))
        _, ring_owner = shapely.get_parts(polys, return_index=True)
        s, c = _line_segments(rings, rows[pg][ring_owner], np.clip(colors.astype(int) * 0.6, 0, 255).astype(np.uint8),
                              grid, cell)
        s[..., 2] += 0.05
        seg_list.append(s)
        seg_col.append(c)
    if pts_list:
        xy = np.concatenate(pts_list)
        lx, ly = grid.to_local(xy[:, 0], xy[:, 1])
        lz = grid.drape_z(xy[:, 0], xy[:, 1], LIFT_M + size / 2)
        out.points = np.column_stack([lx, ly, lz]).astype(np.float32)
        out.point_colors = np.concatenate(pcol).astype(np.uint8)
        out.point_feature = np.concatenate(pfeat)
    if seg_list:
        out.segments = np.concatenate(seg_list).astype(np.float32)
        out.segment_colors = np.concatenate(seg_col).astype(np.uint8)
    return out


def label_points(frame: Any) -> list[tuple[str, float, float]]:
    """(text, x, y) per distinct value of the first text column of :data:`LABEL_COLUMNS`, at the
    mean of its features' centroids (scene CRS); at most 100 labels."""
    from pandas.api.types import is_object_dtype, is_string_dtype

    for column in LABEL_COLUMNS:
        text = column in frame.columns and (is_string_dtype(frame[column]) or is_object_dtype(frame[column]))
        if text and len(frame):
            cent = shapely.centroid(np.asarray(frame.geometry.values, dtype=object))
            cx, cy = shapely.get_x(cent), shapely.get_y(cent)
            out = []
            values = frame[column].astype(str).to_numpy()
            for value in list(dict.fromkeys(values))[:100]:
                m = (values == value) & np.isfinite(cx)
                if m.any():
                    out.append((value, float(cx[m].mean()), float(cy[m].mean())))
            return out
    return []
