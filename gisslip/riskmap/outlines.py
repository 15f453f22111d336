"""Footprint outlines as segment arrays, and the nearest outline of many points, compiled.

GEOS answers a nearest-footprint query in about 20 us on this machine (a GTS footprint is a
129-vertex polygon, and tens of them lie within 50 m of a traverse's cells): it was a quarter
of the GTS-gated map's time. Here each point visits the footprints of its block in the order
of their bounding boxes' distance and stops when no box can hold a nearer (or, for the
squares of :mod:`gisslip.riskmap.nearest`, a close enough) footprint, so most points measure
one or two outlines exactly.

Distances are Euclidean, to the outline; a point inside a footprint (even-odd rule over its
rings, so holes are not inside) is at 0. Of equidistant footprints the one listed first is
nearest (a point in the overlap of two footprints takes the earlier one).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numba
import numpy as np

__all__ = ["Outlines", "outlines_of", "nearest_outline"]


@dataclasses.dataclass(frozen=True)
class Outlines:
    """The segments of each footprint's rings (points: a segment of length 0), by footprint."""

    starts: np.ndarray  # int64 (n + 1,): footprint k's segments are starts[k]:starts[k + 1]
    ax: np.ndarray
    ay: np.ndarray
    bx: np.ndarray
    by: np.ndarray
    closed: np.ndarray  # bool per segment: part of a polygon's ring (counts for inside)
    boxes: np.ndarray  # (n, 4): xmin, ymin, xmax, ymax


def outlines_of(geoms: Any) -> Outlines:
    """The outlines of shapely geometries (polygons, lines or points, multi-parts too)."""
    import shapely

    geoms = np.asarray(geoms, dtype=object)
    parts, part_of = shapely.get_parts(geoms, return_index=True)
    polygonal = shapely.get_type_id(parts) == shapely.GeometryType.POLYGON
    rings, ring_of = shapely.get_rings(parts[polygonal], return_index=True)
    lines = np.concatenate([rings, parts[~polygonal]])
    owner = np.concatenate([part_of[polygonal][ring_of], part_of[~polygonal]])
    closed_line = np.concatenate([np.ones(rings.size, bool), np.zeros((~polygonal).sum(), bool)])
    xy, line_of = shapely.get_coordinates(lines, return_index=True)
    single = np.bincount(line_of, minlength=lines.size) == 1  # a point: its one vertex, twice
    xy = np.concatenate([xy, xy[single[line_of]]])
    line_of = np.concatenate([line_of, line_of[single[line_of]]])
    order = np.argsort(line_of, kind="stable")
    xy, line_of = xy[order], line_of[order]
    seg = np.flatnonzero(line_of[:-1] == line_of[1:])  # consecutive vertices of one line
    seg_owner = owner[line_of[seg]]
    by_owner = np.argsort(seg_owner, kind="stable")
    seg, seg_owner = seg[by_owner], seg_owner[by_owner]
    starts = np.searchsorted(seg_owner, np.arange(geoms.size + 1)).astype(np.int64)
    return Outlines(starts, np.ascontiguousarray(xy[seg, 0]), np.ascontiguousarray(xy[seg, 1]),
                    np.ascontiguousarray(xy[seg + 1, 0]), np.ascontiguousarray(xy[seg + 1, 1]),
                    np.ascontiguousarray(closed_line[line_of[seg]]), shapely.bounds(geoms))


@numba.njit(cache=True, nogil=True)
def _distance(x, y, k, starts, ax, ay, bx, by, closed):  # pragma: no cover - compiled
    """Distance of (x, y) to footprint k's outline, 0 inside it."""
    inside = False
    best = math.inf
    for s in range(starts[k], starts[k + 1]):
        x1, y1, x2, y2 = ax[s], ay[s], bx[s], by[s]
        if closed[s] and (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
        vx, vy, wx, wy = x2 - x1, y2 - y1, x - x1, y - y1
        length2 = vx * vx + vy * vy
        t = 0.0 if length2 == 0.0 else min(max((wx * vx + wy * vy) / length2, 0.0), 1.0)
        dx, dy = wx - t * vx, wy - t * vy
        best = min(best, dx * dx + dy * dy)
    return 0.0 if inside else math.sqrt(best)


@numba.njit(parallel=True, cache=True, nogil=True)
def nearest_outline(px, py, max_d, extra, near, starts, ax, ay, bx, by, closed, boxes,
                    nearest, dist, count):  # pragma: no cover - compiled
    """For each point i: the nearest footprint of ``near`` within ``max_d[i]`` (``nearest[i]``,
    -1: none) at ``dist[i]``, and how many of ``near`` lie within ``dist[i] + extra[i]``
    (``count[i]``, 0 when none is near)."""
    m = near.size
    for i in numba.prange(px.size):
        x, y = px[i], py[i]
        low = np.empty(m)
        exact = np.full(m, math.inf)
        for j in range(m):
            k = near[j]
            dx = max(boxes[k, 0] - x, 0.0, x - boxes[k, 2])
            dy = max(boxes[k, 1] - y, 0.0, y - boxes[k, 3])
            low[j] = math.sqrt(dx * dx + dy * dy)
        best, best_k = math.inf, -1
        while True:  # the unvisited footprint whose box is nearest, while a box may hold one near enough
            j = np.argmin(low) if m else -1
            if j < 0 or low[j] > min(best, max_d[i]) + extra[i]:
                break
            k = near[j]
            d = _distance(x, y, k, starts, ax, ay, bx, by, closed)
            exact[j], low[j] = d, math.inf
            if d <= max_d[i] and (d < best or (d == best and k < best_k)):
                best, best_k = d, k
        nearest[i], dist[i] = best_k, best
        n = 0
        if best_k >= 0:
            for j in range(m):
                n += exact[j] <= best + extra[i]
        count[i] = n
