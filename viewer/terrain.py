"""The DTM as a decimated grid mesh in a local metric frame, and rays cast onto it.

The viewer draws the DTM in a *local frame*: x east and y north in metres from the centre of
the DTM, z the elevation in metres above the DTM's median elevation (times the vertical
exaggeration, applied as a node scale). Coordinates near the origin keep the browser's
float32 (and float16 for points) precision at the centimetre level; raw projected
coordinates of a Mars scene (millions of metres) would not.

Everything here is a function of arrays; :class:`TerrainGrid` holds the decimated grid.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

__all__ = ["TerrainGrid", "DEFAULT_TRIANGLE_BUDGET", "decimation_factor", "hillshade", "directional_slope_deg",
           "ray_box_span"]

#: Triangles of the terrain mesh at most (two per grid quad); ~1M triangles is ~500k vertices.
DEFAULT_TRIANGLE_BUDGET = 1_000_000


def decimation_factor(shape: tuple[int, int], triangle_budget: int) -> int:
    """Smallest integer step so that a ``shape`` grid read every ``step`` cells fits the budget.

    >>> decimation_factor((1001, 1001), 2_000_000)
    1
    >>> decimation_factor((4000, 4000), 1_000_000)
    6
    """
    h, w = shape
    if triangle_budget < 2:
        raise ValueError(f"triangle_budget must be >= 2, got {triangle_budget}")
    step = 1
    while 2 * (math.ceil(h / step) - 1) * (math.ceil(w / step) - 1) > triangle_budget:
        step += 1
    return step


@dataclasses.dataclass(frozen=True)
class TerrainGrid:
    """A (decimated) DTM grid and its local frame.

    Attributes
    ----------
    x : ndarray (ncols,)
        Cell-centre x of each column, scene CRS metres (increasing, east).
    y : ndarray (nrows,)
        Cell-centre y of each row, scene CRS metres (decreasing, north first).
    z : ndarray (nrows, ncols)
        Elevation, metres; NaN for nodata.
    origin : (float, float, float)
        Scene-CRS (x, y) and elevation that map to the local origin.
    step : int
        Decimation factor from the DTM's own grid (1: full resolution).
    source_shape : (int, int)
        Shape of the DTM.
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    origin: tuple[float, float, float]
    step: int
    source_shape: tuple[int, int]

    # --- construction -------------------------------------------------------------------
    @classmethod
    def from_layer(cls, dtm: Any, triangle_budget: int = DEFAULT_TRIANGLE_BUDGET) -> TerrainGrid:
        """Read a raster layer (elevation, m) decimated to at most ``triangle_budget`` triangles."""
        h, w = dtm.shape
        step = decimation_factor((h, w), triangle_budget)
        out_shape = (math.ceil(h / step), math.ceil(w / step))
        if step == 1:
            z = dtm.read(band=1)
        else:
            z = dtm.read(band=1, out_shape=out_shape, resampling="average")
        t = dtm.transform
        x0, y0 = t.c, t.f
        dx, dy = t.a * w / out_shape[1], t.e * h / out_shape[0]
        x = x0 + (np.arange(out_shape[1]) + 0.5) * dx
        y = y0 + (np.arange(out_shape[0]) + 0.5) * dy
        if dx < 0:  # east-west flipped grid: store increasing x
            x, z = x[::-1], z[:, ::-1]
        if dy > 0:  # south-up grid: store decreasing y
            y, z = y[::-1], z[::-1]
        finite = z[np.isfinite(z)]
        if finite.size == 0:
            from gisslip.errors import InputError

            raise InputError("the DTM has no valid cells to draw", source=getattr(dtm, "path", "dtm"))
        origin = (float((x[0] + x[-1]) / 2), float((y[0] + y[-1]) / 2), float(np.median(finite)))
        return cls(x=x, y=y, z=z, origin=origin, step=step, source_shape=(h, w))

    # --- geometry -----------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return self.z.shape

    @property
    def n_vertices(self) -> int:
        return int(self.z.size)

    @property
    def cell(self) -> tuple[float, float]:
        """Grid spacing (dx, dy) in metres, both positive."""
        dx = float(self.x[1] - self.x[0]) if len(self.x) > 1 else 1.0
        dy = float(self.y[0] - self.y[1]) if len(self.y) > 1 else 1.0
        return dx, dy

    @property
    def local_x(self) -> np.ndarray:
        return self.x - self.origin[0]

    @property
    def local_y(self) -> np.ndarray:
        return self.y - self.origin[1]

    @property
    def local_z(self) -> np.ndarray:
        """Elevation above the origin, metres (NaN kept)."""
        return self.z - self.origin[2]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """Local (xmin, ymin, xmax, ymax), metres."""
        lx, ly = self.local_x, self.local_y
        return float(lx[0]), float(ly[-1]), float(lx[-1]), float(ly[0])

    @property
    def z_range(self) -> tuple[float, float]:
        """Local (zmin, zmax) of the valid cells, metres."""
        lz = self.local_z
        return float(np.nanmin(lz)), float(np.nanmax(lz))

    def vertex_xy(self) -> np.ndarray:
        """(N, 2) scene-CRS coordinates of every vertex, row-major."""
        gx, gy = np.meshgrid(self.x, self.y)
        return np.column_stack([gx.ravel(), gy.ravel()])

    def vertices(self) -> np.ndarray:
        """(N, 3) float32 local vertex positions (nodata vertices at z = 0; no face uses them)."""
        gx, gy = np.meshgrid(self.local_x.astype(np.float32), self.local_y.astype(np.float32))
        z = np.nan_to_num(self.local_z, nan=0.0).astype(np.float32)
        return np.column_stack([gx.ravel(), gy.ravel(), z.ravel()])

    def faces(self) -> np.ndarray:
        """(M, 3) uint32 triangles, counter-clockwise seen from above; quads with a nodata corner dropped."""
        nr, nc = self.shape
        if nr < 2 or nc < 2:
            return np.zeros((0, 3), np.uint32)
        idx = np.arange(nr * nc, dtype=np.uint32).reshape(nr, nc)
        a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[:-1, 1:], idx[1:, 1:]
        ok = np.isfinite(self.z)
        keep = (ok[:-1, :-1] & ok[1:, :-1] & ok[:-1, 1:] & ok[1:, 1:]).ravel()
        tri1 = np.stack([a.ravel(), b.ravel(), c.ravel()], axis=1)[keep]
        tri2 = np.stack([b.ravel(), d.ravel(), c.ravel()], axis=1)[keep]
        return np.concatenate([tri1, tri2], axis=0)

    def strip(self) -> np.ndarray | None:
        """The grid as one triangle strip (rows joined by degenerate triangles), uint32.

        A third of the bytes of :meth:`faces` (2 indices a quad instead of 6), the same
        triangles with the same winding. None when the grid has nodata (use :meth:`faces`).
        """
        nr, nc = self.shape
        if nr < 2 or nc < 2 or not np.isfinite(self.z).all():
            return None
        idx = np.arange(nr * nc, dtype=np.uint32).reshape(nr, nc)
        rows = np.empty((nr - 1, 2 * nc + 2), np.uint32)
        rows[:, 0:2 * nc:2] = idx[:-1]  # a_i (upper row)
        rows[:, 1:2 * nc:2] = idx[1:]  # b_i (lower row)
        rows[:, 2 * nc] = idx[1:, -1]  # repeat the last index ...
        rows[:, 2 * nc + 1] = np.r_[idx[1:-1, 0], idx[-1, 0]]  # ... and the next row's first
        return rows.ravel()[:-2]

    def gradient(self) -> tuple[np.ndarray, np.ndarray]:
        """(dz/dx east, dz/dy north) on the grid, dimensionless (NaN where undefined)."""
        dx, dy = self.cell
        if min(self.shape) < 2:
            zero = np.zeros(self.shape)
            return zero, zero
        gy_rows, gx = np.gradient(self.z, dy, dx)
        return gx, -gy_rows  # rows run south, so north is minus the row derivative

    # --- sampling -----------------------------------------------------------------------
    def height_local(self, lx: np.ndarray, ly: np.ndarray) -> np.ndarray:
        """Bilinear local elevation at local coordinates (NaN outside the grid or over nodata)."""
        lx, ly = np.asarray(lx, float), np.asarray(ly, float)
        dx, dy = self.cell
        fc = (lx - self.local_x[0]) / dx
        fr = (self.local_y[0] - ly) / dy
        nr, nc = self.shape
        inside = (fc >= 0) & (fc <= nc - 1) & (fr >= 0) & (fr <= nr - 1)
        c0 = np.clip(np.floor(fc), 0, max(nc - 2, 0)).astype(np.int64)
        r0 = np.clip(np.floor(fr), 0, max(nr - 2, 0)).astype(np.int64)
        c1, r1 = np.minimum(c0 + 1, nc - 1), np.minimum(r0 + 1, nr - 1)
        tc, tr = np.clip(fc - c0, 0, 1), np.clip(fr - r0, 0, 1)
        lz = self.local_z
        h = ((lz[r0, c0] * (1 - tc) + lz[r0, c1] * tc) * (1 - tr)
             + (lz[r1, c0] * (1 - tc) + lz[r1, c1] * tc) * tr)
        return np.where(inside, h, np.nan)

    def drape_z(self, x: np.ndarray, y: np.ndarray, offset: float = 0.0) -> np.ndarray:
        """Local z of scene-CRS points on the terrain (+ ``offset`` m); 0 where off the DTM."""
        h = self.height_local(np.asarray(x, float) - self.origin[0], np.asarray(y, float) - self.origin[1])
        return np.nan_to_num(h, nan=0.0) + offset

    def to_local(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(x, float) - self.origin[0], np.asarray(y, float) - self.origin[1]

    def to_scene(self, lx: Any, ly: Any) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(lx, float) + self.origin[0], np.asarray(ly, float) + self.origin[1]

    # --- rays ---------------------------------------------------------------------------
    def intersect(self, origin: Any, direction: Any, exaggeration: float = 1.0) -> np.ndarray | None:
        """First hit of a ray with the terrain surface, in local *unscaled* coordinates.

        Parameters
        ----------
        origin, direction : (3,) array_like
            The ray in the viewer's world frame (local metres, z scaled by ``exaggeration``).
        exaggeration : float
            Vertical exaggeration the terrain is drawn with.

        Returns
        -------
        ndarray (3,) or None
            Local (x, y, z) of the hit, z in true metres above the origin; None on a miss.

        Notes
        -----
        The ray is clipped to the grid's bounding box, marched at half a cell (bilinear
        surface, the same one the mesh draws up to the triangle split), and the first
        crossing is refined by bisection.
        """
        o = np.array(origin, float)
        d = np.array(direction, float)
        o[2] /= exaggeration
        d[2] /= exaggeration
        norm = np.linalg.norm(d)
        if not np.isfinite(norm) or norm == 0:
            return None
        d /= norm
        xmin, ymin, xmax, ymax = self.extent
        zmin, zmax = self.z_range
        span = ray_box_span(o, d, np.array([xmin, ymin, zmin - 1e-6]), np.array([xmax, ymax, zmax + 1e-6]))
        if span is None:
            return None
        t0, t1 = span
        cell = min(self.cell)
        horizontal = (t1 - t0) * math.hypot(d[0], d[1])
        n = int(min(400_000, max(8, math.ceil(horizontal / (0.5 * cell)) + 2)))
        t = np.linspace(t0, t1, n)

        def f(tt: np.ndarray) -> np.ndarray:
            p = o[None, :] + tt[:, None] * d[None, :]
            return p[:, 2] - self.height_local(p[:, 0], p[:, 1])

        ft = f(t)
        above = ft > 0
        below = ft <= 0
        cross = np.flatnonzero(above[:-1] & below[1:])
        if cross.size == 0:  # no crossing from above (a miss, or a ray starting underground)
            return None
        i = int(cross[0])
        a, b = t[i], t[i + 1]
        for _ in range(40):
            m = 0.5 * (a + b)
            fm = f(np.array([m]))[0]
            if fm > 0:
                a = m
            else:
                b = m
        p = o + 0.5 * (a + b) * d
        p[2] = float(self.height_local(np.array([p[0]]), np.array([p[1]]))[0])
        return p


def ray_box_span(o: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[float, float] | None:
    """(t0, t1): the stretch of the ray ``o + t d`` (t >= 0) inside the box [lo, hi]; None: it misses.

    >>> ray_box_span(np.array([0.0, 0, 5]), np.array([0.0, 0, -1]), np.zeros(3) - 1, np.ones(3))
    (4.0, 6.0)
    >>> ray_box_span(np.array([3.0, 0, 5]), np.array([0.0, 0, -1]), np.zeros(3) - 1, np.ones(3)) is None
    True
    """
    t0, t1 = 0.0, np.inf
    for k in range(3):
        if abs(d[k]) < 1e-15:
            if o[k] < lo[k] or o[k] > hi[k]:
                return None
            continue
        ta, tb = (lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]
        t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
    return (float(t0), float(t1)) if t0 <= t1 else None


def hillshade(gx: np.ndarray, gy: np.ndarray, azimuth_deg: float = 315.0, altitude_deg: float = 45.0) -> np.ndarray:
    """Lambertian relief shading in [0, 1] from (dz/dx east, dz/dy north); NaN -> 1.

    ``azimuth_deg`` is where the light comes from, clockwise from north.
    """
    az, alt = np.radians(azimuth_deg), np.radians(altitude_deg)
    light = np.array([np.sin(az) * np.cos(alt), np.cos(az) * np.cos(alt), np.sin(alt)])
    n = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    hs = np.clip(n @ light, 0.0, 1.0)
    return np.where(np.isfinite(hs), hs, 1.0)


def directional_slope_deg(gx: np.ndarray, gy: np.ndarray, heading_deg: float | None) -> np.ndarray:
    """Signed slope along a heading (clockwise from north), degrees, uphill positive.

    ``heading_deg=None`` is the worst heading: straight up the gradient (the slope magnitude).
    The maths is :mod:`gisslip.slope`'s (the risk map's), in the viewer's heading convention.
    """
    from gisslip.slope import slope_along, worst_slope

    if heading_deg is None:
        return worst_slope(gx, gy)
    return slope_along(gx, gy, heading_deg)
