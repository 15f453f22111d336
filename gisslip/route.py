"""Slip risk along rover paths: a planned path's risk, least-risk paths, GTS look-ahead.

Every prediction here is :func:`gisslip.riskmap.predict_at`'s, so a segment's slip equals the
risk map's value for that heading at the cell under the segment's midpoint.

- :func:`route_risk`: a planned path (LineString or waypoints) cut into segments no longer
  than the rover (3 m); per segment its heading, signed slope along it, predicted slip and
  std, ``P(slip > limit)`` and the time factor ``1 / (1 - slip/100)`` (the drive takes that
  many times as long as on firm ground: the wheels turn ``1/(1 - s)`` times per metre made
  good); for the path its maximum slip and ``P(any segment exceeds the limit)``.
  That probability treats segments as **independent**: ``1 - prod(1 - p_i)``. Neighbouring
  segments in the same sand are positively correlated, so the truth lies between the
  perfectly correlated bound ``max p_i`` (also reported) and the independent value.
- :func:`least_risk_path`: the path between two points that minimises the expected drive
  time ``sum L_e * t_e`` (``t_e`` the mean time factor of the edge's two end nodes, each
  predicted with the slope *along the edge's direction*, so climbing and descending the
  same edge cost differently), optionally plus ``risk_weight * L_e * p_e``, on an 8- or
  16-connected grid of nodes, solved by :func:`scipy.sparse.csgraph.dijkstra` on a directed
  sparse graph.
- :func:`gts_lookahead`: the GTS footprints the rover will see from the poses the path
  implies (:func:`gisslip.footprint.gts_footprints`), which sand cells they cover, and which
  sand on the path ahead is seen before the rover drives onto it.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from typing import Any, Literal, NamedTuple

import numpy as np
import shapely

from gisslip.crs import ensure_mars
from gisslip.errors import CRSError, GisslipWarning, InputError
from gisslip.geoinput import geometries_in, points_xy
from gisslip.riskmap import (
    DEFAULT_LIMIT_PCT,
    Grid,
    Job,
    Prediction,
    open_grid,
    predict_job,
    prepare,
    read_padded,
)
from gisslip.riskmap.points import inputs_sd_at, point_slope_sd, predict_cells
from gisslip.slope import ROVER_LENGTH_M, heading_of, slope_along

__all__ = ["route_risk", "least_risk_path", "gts_lookahead", "path_segments", "LeastRiskPath", "GTSLookahead",
           "time_factor"]

INDEPENDENCE_NOTE = ("p_any_exceed assumes segments exceed the limit independently; correlated sand makes the "
                     "true value lower, down to p_any_exceed_correlated = max over segments")


def time_factor(slip_pct: Any) -> np.ndarray:
    """Drive-time factor ``1 / (1 - slip/100)`` (inf at or above 100 % slip, NaN stays NaN).

    Examples
    --------
    >>> time_factor([0.0, 50.0, -25.0, 100.0]).tolist()
    [1.0, 2.0, 0.8, inf]
    """
    s = np.asarray(slip_pct, float) / 100.0
    with np.errstate(divide="ignore"):
        return np.where(s < 1.0, 1.0 / (1.0 - s), np.where(np.isnan(s), np.nan, np.inf))


def _coords(path: Any, crs: Any = None) -> np.ndarray:
    """(N, 2) vertices of a LineString, a GeoSeries/GeoDataFrame of one line, or waypoints.

    With ``crs``, a GeoSeries/GeoDataFrame in another Mars CRS is reprojected into it
    (:mod:`gisslip.geoinput`); bare lines and waypoints are taken as in ``crs``. Without
    one (:func:`path_segments`), a GeoSeries must be in a projected Mars CRS: lengths are metres.
    """
    if hasattr(path, "geometry") and not isinstance(path, shapely.Geometry):
        if crs is None and path.crs is not None:
            declared = ensure_mars(path.crs, source="path")
            if not declared.is_projected:
                raise CRSError(f"expected a projected Mars CRS (metres) for the path, got {declared.name!r}",
                               source="path", field="crs")
        geoms = (geometries_in(path, crs, source="path") if crs is not None
                 else np.asarray(path.geometry.values, dtype=object))
        if len(geoms) != 1:
            raise InputError(f"expected one path line, got {len(geoms)} features", source="path")
        path = geoms[0]
    if isinstance(path, shapely.Geometry):
        if path.geom_type == "MultiLineString":
            path = shapely.line_merge(path)
        if path.geom_type != "LineString":
            raise InputError(f"expected a LineString path, got a {path.geom_type}", source="path")
        xy = shapely.get_coordinates(path)
    else:
        xy = np.asarray(path, float)
    if xy.ndim != 2 or xy.shape[1] < 2 or len(xy) < 2:
        raise InputError(f"expected at least two (x, y) waypoints, got shape {xy.shape}", source="path")
    xy = xy[:, :2]
    if not np.isfinite(xy).all():
        raise InputError("expected finite waypoint coordinates (m)", source="path")
    keep = np.r_[True, np.any(np.diff(xy, axis=0) != 0, axis=1)]
    if keep.sum() < 2:
        raise InputError("the path has no length (all waypoints coincide)", source="path")
    return xy[keep]


def path_segments(path: Any, max_segment_m: float = ROVER_LENGTH_M) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cut a path into segments no longer than ``max_segment_m`` (each leg into equal parts).

    Returns
    -------
    starts, ends : ndarray, shape (N, 2)
        Segment end points, metres.
    leg : ndarray of int, shape (N,)
        Index of the waypoint leg each segment belongs to.

    Examples
    --------
    >>> s, e, leg = path_segments([[0, 0], [0, 7], [3, 7]], 3.0)
    >>> len(s), leg.tolist()
    (4, [0, 0, 0, 1])
    """
    if not (np.isfinite(max_segment_m) and max_segment_m > 0):
        raise InputError(f"expected a positive segment length in metres, got {max_segment_m!r}", source="max_segment_m")
    xy = _coords(path)
    d = np.diff(xy, axis=0)
    n = np.maximum(1, np.ceil(np.hypot(d[:, 0], d[:, 1]) / max_segment_m - 1e-9).astype(int))
    leg = np.repeat(np.arange(len(d)), n)
    frac0 = np.concatenate([np.arange(k) / k for k in n])
    frac1 = np.concatenate([np.arange(1, k + 1) / k for k in n])
    starts = xy[leg] + d[leg] * frac0[:, None]
    ends = xy[leg] + d[leg] * frac1[:, None]
    return starts, ends, leg


def risk_nats(p_exceed: Any) -> np.ndarray:
    """``-log(1 - p)``: additive over independent segments, ``1 - exp(-sum)`` is the probability
    that any exceeds the limit (inf at p = 1).

    >>> float(np.round(1 - np.exp(-risk_nats([0.1, 0.2]).sum()), 6))     # 1 - 0.9 * 0.8
    0.28
    """
    with np.errstate(divide="ignore"):
        return -np.log1p(-np.asarray(p_exceed, dtype=float))


def _summary(seg, limit_pct: float) -> dict:
    ok = np.isfinite(seg["slip_mean_pct"].to_numpy())
    p = seg["p_exceed"].to_numpy()[ok]
    length = seg["length_m"].to_numpy()
    tf = seg["time_factor"].to_numpy()
    out = {
        "length_m": float(length.sum()), "n_segments": int(len(seg)), "n_without_prediction": int((~ok).sum()),
        "limit_pct": float(limit_pct),
        "max_slip_pct": float(np.nanmax(seg["slip_mean_pct"])) if ok.any() else float("nan"),
        "max_slip_segment": int(np.nanargmax(seg["slip_mean_pct"].to_numpy())) if ok.any() else -1,
        "max_p_exceed": float(p.max()) if p.size else float("nan"),
        "p_any_exceed": float(1.0 - np.prod(1.0 - p)) if p.size else float("nan"),
        "p_any_exceed_correlated": float(p.max()) if p.size else float("nan"),
        "risk_nats": float(np.sum(risk_nats(p))) if p.size else float("nan"),
        "effective_length_m": float(np.sum(length[ok] * tf[ok])),
        "mean_time_factor": float(np.sum(length[ok] * tf[ok]) / length[ok].sum()) if ok.any() else float("nan"),
        "flags": int(np.bitwise_or.reduce(seg["flags"].to_numpy())) if len(seg) else 0,
        "independence": INDEPENDENCE_NOTE,
    }
    return out


def _segments_frame(job, starts: np.ndarray, ends: np.ndarray, leg: np.ndarray):
    import geopandas as gpd

    d = ends - starts
    heading = heading_of(d[:, 0], d[:, 1])
    mid = (starts + ends) / 2.0
    pred = predict_job(job, mid, heading)
    frame = pred.drop(columns=["x", "y"]).assign(
        segment=np.arange(len(starts)), leg=leg, length_m=np.hypot(d[:, 0], d[:, 1]),
        time_factor=time_factor(pred["slip_mean_pct"].to_numpy()))
    extra = [c for c in ("slip_q05_pct", "slip_q95_pct", "spread_source") if c in frame.columns]
    frame = frame[["segment", "leg", "length_m", "heading_deg", "slope_deg", "ti", "terrain_class", "slip_mean_pct",
                   "slip_std_pct", "p_exceed", "expert", "flags", "time_factor", *extra]]
    lines = shapely.linestrings(np.stack([starts, ends], axis=1))
    return gpd.GeoDataFrame(frame, geometry=lines, crs=job.grid.crs_wkt)


def route_risk(model: Any, dtm: Any, ti: Any, path: Any, classes: Any = None, limit_pct: float = DEFAULT_LIMIT_PCT,
               *, max_segment_m: float = ROVER_LENGTH_M, class_models: dict | None = None,
               footprint_max_distance_m: float = 10.0, slope_mode: Literal["pitch", "tilt"] = "pitch",
               uncertainty: bool = False):
    """Slip risk along a planned path.

    Parameters
    ----------
    model, dtm, ti, classes, class_models, footprint_max_distance_m, slope_mode
        As :func:`gisslip.riskmap.render`.
    path : LineString, GeoSeries/GeoDataFrame of one line, or (N, 2) waypoints
        The planned path in driving order: a GeoSeries/GeoDataFrame in any Mars CRS
        (reprojected to the DTM's), a bare line or waypoints in the DTM's CRS, metres.
    limit_pct : float
        Slip limit, percent.
    max_segment_m : float
        Longest segment, metres (default the rover's length).
    uncertainty : bool
        Each segment's probability integrates the slope's, TI's and parameters' uncertainty
        (as ``render(uncertainty=True)``, with its default errors); the segments gain
        ``slip_q05_pct``, ``slip_q95_pct`` and ``spread_source``.

    Returns
    -------
    segments : geopandas.GeoDataFrame
        One row per segment: ``segment, leg, length_m, heading_deg, slope_deg, ti,
        terrain_class, slip_mean_pct, slip_std_pct, p_exceed, expert, flags, time_factor``.
    summary : dict
        ``length_m, n_segments, n_without_prediction, max_slip_pct, max_slip_segment,
        max_p_exceed, p_any_exceed`` (``1 - prod(1 - p_i)``, independent segments),
        ``p_any_exceed_correlated``, ``risk_nats`` (``-sum log(1 - p_i)``, what
        :func:`least_risk_path` adds up), ``effective_length_m`` (sum of length x time
        factor), ``mean_time_factor``, ``flags`` (union) and the independence note.
    """
    job = prepare(model, dtm, ti, classes, Prediction(limit_pct=limit_pct, class_models=class_models,
                                                      footprint_max_distance_m=footprint_max_distance_m,
                                                      slope_mode=slope_mode, uncertainty=uncertainty))
    starts, ends, leg = path_segments(_coords(path, job.grid.crs_wkt), max_segment_m)
    seg = _segments_frame(job, starts, ends, leg)
    return seg, _summary(seg, limit_pct)


# --------------------------------------------------------------------------- least risk
class LeastRiskPath(NamedTuple):
    """Result of :func:`least_risk_path`."""

    path: Any
    """shapely LineString from start to goal through grid nodes."""
    segments: Any
    """:func:`route_risk` segments of the path."""
    summary: dict
    """:func:`route_risk` summary plus the grid and the optimised cost."""


_OFFSETS = {8: [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)]}
_OFFSETS[16] = _OFFSETS[8] + [(-2, -1), (-2, 1), (2, -1), (2, 1), (-1, -2), (-1, 2), (1, -2), (1, 2)]


def _check_options(**options: tuple) -> None:
    """Each option (value, lower bound, bound excluded) is None or a finite number above its bound."""
    for name, (value, lo, strict) in options.items():
        if value is None:
            continue
        ok = (isinstance(value, (int, float, np.number)) and math.isfinite(value)
              and (value > lo if strict else value >= lo))
        if not ok:
            raise InputError(f"expected a finite number {'>' if strict else '>='} {lo:g}, got {value!r}", source=name)


def least_risk_path(model: Any, dtm: Any, ti: Any, start: Any, goal: Any, classes: Any = None,
                    limit_pct: float = DEFAULT_LIMIT_PCT, *, spacing_m: float | None = None,
                    connectivity: Literal[8, 16] = 16, margin_m: float | None = None, max_nodes: int = 250_000,
                    risk_weight: float = 0.0, max_p_exceed: float | None = None,
                    unknown_time_factor: float | None = None, class_models: dict | None = None,
                    footprint_max_distance_m: float = 10.0, uncertainty: bool = False) -> LeastRiskPath:
    """The least-cost path between two points over a heading-aware slip cost.

    Parameters
    ----------
    model, dtm, ti, classes, limit_pct, class_models, footprint_max_distance_m
        As :func:`route_risk`.
    start, goal : shapely Point, (x, y) or a one-point GeoSeries
        End points in the DTM's CRS, metres (a GeoSeries in any Mars CRS is reprojected).
    spacing_m : float, optional
        Node spacing, metres; default ``max(DTM cell, rover length)``. Raised (with a
        warning) when the region would need more than ``max_nodes`` nodes.
    connectivity : {8, 16}
        Neighbours per node (16 adds the knight's moves, for smoother headings).
    margin_m : float, optional
        The search region is the start-goal box grown by this much; default
        ``max(50 m, half the start-goal distance)``.
    risk_weight : float
        Extra cost per metre per nat of risk: cost ``L (t + risk_weight (-log(1 - p)))``, so
        that over a path the risk term is ``risk_weight`` x rover length x
        ``-log(1 - P(any segment exceeds))`` (independent segments; ``-log(1 - p) ~ p`` for
        small ``p``); a node with ``p = 1`` is impassable when ``risk_weight > 0``.
    max_p_exceed : float, optional
        Edges whose end nodes exceed this probability are impassable.
    unknown_time_factor : float, optional
        Time factor of nodes without a prediction (DTM nodata, unmodelled class, no TI);
        None makes them impassable.
    uncertainty : bool
        As :func:`route_risk`: the nodes' probabilities integrate the uncertainty.

    Returns
    -------
    LeastRiskPath

    Raises
    ------
    InputError
        End points off the DTM, or no passable path between them.
    """
    job = prepare(model, dtm, ti, classes, Prediction(limit_pct=limit_pct, class_models=class_models,
                                                      footprint_max_distance_m=footprint_max_distance_m,
                                                      uncertainty=uncertainty))
    _check_path_options(connectivity, max_nodes, max_p_exceed, spacing_m=(spacing_m, 0.0, True),
                        margin_m=(margin_m, 0.0, False), risk_weight=(risk_weight, 0.0, False),
                        unknown_time_factor=(unknown_time_factor, 0.0, True))
    a, b = (points_xy(p, job.grid.crs_wkt, source=name)[0] for p, name in ((start, "start"), (goal, "goal")))
    nodes = _search_grid(job.grid, a, b, spacing_m, margin_m, max_nodes)
    graph = _edge_graph(job, nodes, connectivity, limit_pct, risk_weight=risk_weight, max_p_exceed=max_p_exceed,
                        unknown_time_factor=unknown_time_factor)
    line, cost_m = _cheapest_line(graph, nodes, a, b)
    seg = _segments_frame(job, *path_segments(line, ROVER_LENGTH_M))
    summary = _summary(seg, limit_pct)
    summary.update({"grid_spacing_m": nodes.spacing, "grid_nodes": int(nodes.nx * nodes.ny),
                    "connectivity": int(connectivity), "grid_cost_m": cost_m,
                    "straight_line_m": float(np.hypot(*(b - a)))})
    return LeastRiskPath(line, seg, summary)


def _cheapest_line(graph: Any, nodes: Any, a: np.ndarray, b: np.ndarray) -> tuple[shapely.LineString, float]:
    """The cheapest path on ``graph`` from the node nearest ``a`` to the one nearest ``b`` (Dijkstra),
    as a line from ``a`` through the nodes to ``b``, and its cost."""
    from scipy.sparse.csgraph import dijkstra

    s_id, g_id = nodes.nearest(a), nodes.nearest(b)
    costs, pred = dijkstra(graph, directed=True, indices=s_id, return_predecessors=True)
    if not np.isfinite(costs[g_id]):
        raise InputError("no passable path between start and goal on the grid (every route crosses impassable "
                         "cells; raise max_p_exceed, set unknown_time_factor or widen margin_m)", source="goal")
    chain = [g_id]
    while chain[-1] != s_id:
        chain.append(int(pred[chain[-1]]))
    pts = np.vstack([a, nodes.xy[chain[::-1]], b])
    keep = np.r_[True, np.any(np.diff(pts, axis=0) != 0, axis=1)]
    return shapely.LineString(pts[keep]), float(costs[g_id])


def _check_path_options(connectivity: int, max_nodes: int, max_p_exceed: float | None, **bounded: tuple) -> None:
    if connectivity not in _OFFSETS:
        raise InputError(f"expected connectivity 8 or 16, got {connectivity!r}", source="connectivity")
    _check_options(**bounded)
    if max_p_exceed is not None and not (0.0 <= max_p_exceed <= 1.0):
        raise InputError(f"expected a probability in [0, 1], got {max_p_exceed!r}", source="max_p_exceed")
    if not (isinstance(max_nodes, int) and max_nodes >= 4):
        raise InputError(f"expected a whole number >= 4, got {max_nodes!r}", source="max_nodes")


@dataclasses.dataclass(frozen=True)
class _Nodes:
    """The search grid: ``nx`` x ``ny`` nodes ``spacing`` apart from (x0, y1), row 0 north."""

    x0: float
    y1: float
    spacing: float
    nx: int
    ny: int

    @property
    def xy(self) -> np.ndarray:
        gx, gy = np.meshgrid(self.x0 + np.arange(self.nx) * self.spacing, self.y1 - np.arange(self.ny) * self.spacing)
        return np.column_stack([gx.ravel(), gy.ravel()])

    @property
    def ids(self) -> np.ndarray:
        return np.arange(self.nx * self.ny).reshape(self.ny, self.nx)

    def nearest(self, p: np.ndarray) -> int:
        j = int(np.clip(round((p[0] - self.x0) / self.spacing), 0, self.nx - 1))
        i = int(np.clip(round((self.y1 - p[1]) / self.spacing), 0, self.ny - 1))
        return i * self.nx + j


def _search_grid(g: Grid, a: np.ndarray, b: np.ndarray, spacing_m: float | None, margin_m: float | None,
                 max_nodes: int) -> _Nodes:
    """The nodes around the start-goal box (grown by the margin, cut at the DTM), coarsened to ``max_nodes``."""
    t = g.transform
    x0, x1 = t.c, t.c + g.width * t.a
    y1, y0 = t.f, t.f + g.height * t.e
    for name, p in (("start", a), ("goal", b)):
        if not (x0 <= p[0] <= x1 and y0 <= p[1] <= y1):
            raise InputError(f"point ({p[0]:.1f}, {p[1]:.1f}) is off the DTM", source=name)
    dist = float(np.hypot(*(b - a)))
    margin = max(50.0, dist / 2) if margin_m is None else float(margin_m)
    spacing = float(spacing_m) if spacing_m is not None else max(min(g.res), ROVER_LENGTH_M)
    bx0, bx1 = max(x0, min(a[0], b[0]) - margin), min(x1, max(a[0], b[0]) + margin)
    by0, by1 = max(y0, min(a[1], b[1]) - margin), min(y1, max(a[1], b[1]) + margin)
    nx, ny = int((bx1 - bx0) // spacing) + 1, int((by1 - by0) // spacing) + 1
    if nx * ny > max_nodes:
        spacing *= math.sqrt(nx * ny / max_nodes)
        nx, ny = int((bx1 - bx0) // spacing) + 1, int((by1 - by0) // spacing) + 1
        warnings.warn(f"least-risk grid coarsened to {spacing:.1f} m spacing to stay within {max_nodes} nodes",
                      GisslipWarning, stacklevel=3)
    return _Nodes(bx0, by1, spacing, nx, ny)


def _edge_graph(job: Job, nodes: _Nodes, connectivity: int, limit_pct: float, *, risk_weight: float,
                max_p_exceed: float | None, unknown_time_factor: float | None) -> Any:
    """The directed graph of the node grid: each edge costs its length times the mean cost of its end
    nodes, each predicted with the slope along the edge's direction."""
    from scipy.sparse import csr_matrix

    gx, gy, tiv, tisd, clv = inputs_sd_at(job, nodes.xy)
    ny, nx, ids = nodes.ny, nodes.nx, nodes.ids
    src_l, dst_l, cost_l = [], [], []
    for di, dj in _OFFSETS[connectivity]:
        theta = float(heading_of(dj, -di))  # row offsets run south
        heads = np.full(len(gx), theta)
        out = predict_cells(dataclasses.replace(job, limit_pct=float(limit_pct)), slope_along(gx, gy, theta),
                            point_slope_sd(job, gx, gy, heads, False), tiv, tisd, clv)
        tf = time_factor(out[0].astype(float))
        p = out[2].astype(float)
        unknown = ~np.isfinite(tf) & np.isnan(out[0])
        if unknown_time_factor is not None:
            tf = np.where(unknown, float(unknown_time_factor), tf)
            p = np.where(unknown, 0.0, p)
        node_cost = tf + (risk_weight * risk_nats(p) if risk_weight else 0.0)
        if max_p_exceed is not None:
            node_cost = np.where(p > max_p_exceed, np.inf, node_cost)
        r0, r1 = max(0, -di), ny - max(0, di)
        c0, c1 = max(0, -dj), nx - max(0, dj)
        u = ids[r0:r1, c0:c1].ravel()
        v = ids[r0 + di:r1 + di, c0 + dj:c1 + dj].ravel()
        c = nodes.spacing * math.hypot(di, dj) * 0.5 * (node_cost[u] + node_cost[v])
        ok = np.isfinite(c)
        src_l.append(u[ok])
        dst_l.append(v[ok])
        cost_l.append(c[ok])
    n = nx * ny
    return csr_matrix((np.concatenate(cost_l), (np.concatenate(src_l), np.concatenate(dst_l))), shape=(n, n))


# --------------------------------------------------------------------------- look-ahead
class GTSLookahead(NamedTuple):
    """Result of :func:`gts_lookahead`."""

    footprints: Any
    """GeoDataFrame: one footprint per pose with ``station_m``, ``sand_cells``, ``sand_area_m2``,
    ``covers_path``, ``path_from_m``, ``path_to_m`` and ``ahead_m``."""
    samples: Any
    """GeoDataFrame of path points (every DTM cell) with ``station_m``, ``sand`` and
    ``seen_before`` (inside a footprint taken from a pose behind it)."""
    summary: dict


def gts_lookahead(path: Any, dtm: Any, classes: Any = None, *, mount: Any = None, pose_spacing_m: float = 2.0,
                  on_dtm: bool = False, max_range_m: float = 100.0) -> GTSLookahead:
    """The GTS footprints seen along a planned path, and the sand they measure ahead of the rover.

    Parameters
    ----------
    path : LineString, (N, 2) waypoints or a GeoSeries/GeoDataFrame of one line
        Planned path in driving order, DTM CRS, metres (a GeoSeries in any Mars CRS is reprojected).
    dtm : path or RasterLayer
        Elevations (pose z, pitch and roll from the rover-scale plane fit).
    classes : path or RasterLayer, optional
        Terrain classes on any Mars grid; without it every cell counts as sand.
    mount : GTSMount, optional
        Sensor pointing; Curiosity's by default.
    pose_spacing_m : float
        Distance between the poses the path implies, metres.
    on_dtm : bool
        Cast the viewing cone onto the DTM (else the exact ellipse on each pose's local plane).
    max_range_m : float
        Range cut of cones reaching the horizon, metres.

    Returns
    -------
    GTSLookahead
        ``summary``: ``n_poses``, ``sand_on_path_m``, ``sand_seen_before_m`` (path sand inside
        a footprint from an earlier pose), ``fraction_seen_before``, ``footprints_covering_path``.
    """
    from gisslip.footprint import GTSMount, gts_footprints

    grid = open_grid(dtm)
    line = shapely.LineString(_coords(path, grid.crs_wkt))
    if not (np.isfinite(pose_spacing_m) and pose_spacing_m > 0):
        raise InputError(f"expected a positive pose spacing in metres, got {pose_spacing_m!r}", source="pose_spacing_m")
    poses = _path_poses(line, grid, pose_spacing_m)
    fp = gts_footprints(poses, mount or GTSMount.curiosity(), ground=grid.path if on_dtm else None,
                        max_range_m=max_range_m)
    covers = _path_coverage(fp, line, poses["station_m"].to_numpy())
    samples, sand_m, seen_m = _sand_seen(fp, line, grid, classes)
    summary = {"n_poses": int(len(fp)), "pose_spacing_m": float(pose_spacing_m), "path_length_m": float(line.length),
               "sand_on_path_m": sand_m, "sand_seen_before_m": seen_m,
               "fraction_seen_before": seen_m / sand_m if sand_m > 0 else float("nan"),
               "footprints_covering_path": int(covers.sum()),
               "median_footprint_area_m2": float(np.median(fp["area_m2"])) if len(fp) else float("nan")}
    return GTSLookahead(fp, samples, summary)


def _path_poses(line: Any, grid: Grid, pose_spacing_m: float) -> Any:
    """Poses every ``pose_spacing_m`` along the path: yaw from the path, z, pitch and roll from the
    rover-scale plane fit of the DTM under each."""
    import geopandas as gpd
    import rasterio

    from gisslip.slope import plane_gradient, window_half_cells

    total = line.length
    stations = np.arange(0.0, total + 1e-9, pose_spacing_m)
    pts = shapely.line_interpolate_point(line, stations)
    xy = shapely.get_coordinates(pts)
    ahead = shapely.get_coordinates(shapely.line_interpolate_point(line, np.minimum(stations + 0.5, total)))
    behind = shapely.get_coordinates(shapely.line_interpolate_point(line, np.maximum(stations - 0.5, 0.0)))
    yaw = heading_of(ahead[:, 0] - behind[:, 0], ahead[:, 1] - behind[:, 1])
    half = window_half_cells(min(grid.res))
    z, gxa, gya = (np.full(len(xy), np.nan) for _ in range(3))
    cols, rows = ~grid.transform @ (xy[:, 0], xy[:, 1])
    rows, cols = np.floor(rows).astype(int), np.floor(cols).astype(int)
    with rasterio.open(grid.path) as ds:
        for k, (r, c) in enumerate(zip(rows, cols, strict=True)):
            win = read_padded(ds, 1, int(c), int(r), 1, 1, half)
            z[k] = win[half, half]
            if np.isfinite(win).all():
                gx, gy = plane_gradient(win, *grid.res, half)
                gxa[k], gya[k] = gx[0, 0], gy[0, 0]
    if not np.isfinite(z).all():
        raise InputError(f"{int((~np.isfinite(z)).sum())} poses fall on DTM nodata or off the DTM", source="path")
    th = np.radians(yaw)
    gxa, gya = np.nan_to_num(gxa), np.nan_to_num(gya)
    pitch = np.degrees(np.arctan(gxa * np.sin(th) + gya * np.cos(th)))  # nose up climbing
    roll = -np.degrees(np.arctan(gxa * np.cos(th) - gya * np.sin(th)))  # right side down positive
    return gpd.GeoDataFrame({"pose_id": np.arange(len(xy)), "station_m": stations, "x": xy[:, 0], "y": xy[:, 1],
                             "z": z, "yaw_deg": yaw, "pitch_deg": pitch, "roll_deg": roll},
                            geometry=pts, crs=grid.crs_wkt)


def _path_coverage(fp: Any, line: Any, stations: np.ndarray) -> np.ndarray:
    """Add to each footprint the station interval of the path inside it (and how far ahead of its
    pose that starts); returns which footprints cover the path."""
    inter = shapely.intersection(fp.geometry.values, line)
    covers = ~shapely.is_empty(inter)
    p_from, p_to = np.full(len(fp), np.nan), np.full(len(fp), np.nan)
    for k in np.flatnonzero(covers):
        c = shapely.get_coordinates(inter[k])
        st = shapely.line_locate_point(line, shapely.points(c))
        p_from[k], p_to[k] = st.min(), st.max()
    fp["covers_path"] = covers
    fp["path_from_m"], fp["path_to_m"] = p_from, p_to
    fp["ahead_m"] = np.where(covers & (p_to > stations), np.maximum(p_from, stations) - stations, np.nan)
    return covers


def _sand_seen(fp: Any, line: Any, grid: Grid, classes: Any) -> tuple[Any, float, float]:
    """Add the sand cells inside each footprint; the path's samples (every DTM cell) with whether each
    is sand seen from a pose behind it, and the metres of sand and of sand seen before."""
    import geopandas as gpd

    res = min(grid.res)
    cell_area = grid.res[0] * grid.res[1]
    samples_st = np.arange(0.0, line.length + 1e-9, res)
    sxy = shapely.get_coordinates(shapely.line_interpolate_point(line, samples_st))
    if classes is not None:
        from gisslip.layers.rasters import SAND

        fp["sand_cells"] = _sand_cells(classes, fp.geometry.values, SAND)
        sand = _class_values(classes, sxy) == SAND
    else:
        fp["sand_cells"] = np.floor(fp["area_m2"].to_numpy() / cell_area).astype(int)
        sand = np.ones(len(sxy), bool)
    fp["sand_area_m2"] = fp["sand_cells"] * cell_area
    tree = shapely.STRtree(fp.geometry.values)
    s_i, f_i = tree.query(shapely.points(sxy), predicate="within")
    seen = np.zeros(len(sxy), bool)
    before = fp["station_m"].to_numpy()[f_i] < samples_st[s_i]
    seen[s_i[before]] = True
    samples = gpd.GeoDataFrame({"station_m": samples_st, "sand": sand, "seen_before": seen & sand},
                               geometry=shapely.points(sxy), crs=grid.crs_wkt)
    return samples, float(sand.sum() * res), float((seen & sand).sum() * res)


def _class_values(classes: Any, xy: np.ndarray) -> np.ndarray:
    from gisslip.layer import get_plugin

    layer = classes if hasattr(classes, "sample") else get_plugin("terrain_classes").open(classes)
    v = layer.sample(xy)
    return np.where(np.isfinite(v), v, -1).astype(int)


def _sand_cells(classes: Any, polygons: np.ndarray, sand_value: int) -> np.ndarray:
    """Sand cells (centres inside) of each polygon, read window by window."""
    import rasterio
    from rasterio.features import geometry_mask

    from gisslip.windows import window_for_bounds

    counts = np.zeros(len(polygons), int)
    with rasterio.open(getattr(classes, "path", classes)) as ds:
        for k, poly in enumerate(polygons):
            win = window_for_bounds(ds.transform, ds.width, ds.height, tuple(shapely.bounds(poly)))
            if win is None:
                continue
            values = ds.read(1, window=win, masked=True)
            inside = geometry_mask([poly], out_shape=values.shape, transform=ds.window_transform(win), invert=True)
            counts[k] = int(np.sum(inside & ~np.ma.getmaskarray(values) & (np.ma.getdata(values) == sand_value)))
    return counts
