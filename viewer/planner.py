"""The planner's tools (a part of :class:`gisslip.viewer.Viewer`): measure and profile, the
drawn path (edited by clicks, loaded, downloaded) with its route risk, and least-risk paths.
"""

from __future__ import annotations

import dataclasses
import html
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import shapely

from gisslip.errors import GisslipError, InputError

from .clicks import short_text
from .measure import profile_along, profile_image
from .paths import path_file_bytes, read_path_bytes

if TYPE_CHECKING:
    from gisslip.layer_raster import RasterLayer

    from .session import Gui
    from .surface import DtmSurface
    from .terrain import TerrainGrid

__all__ = ["PlannerTools", "CLICK_MODES", "PATH_DOWNLOAD_FORMATS"]

#: What a click on the terrain can do (the "Click does" dropdown).
CLICK_MODES = ("Query", "Measure", "Add waypoint", "Move nearest waypoint", "Delete nearest waypoint",
               "Pick start", "Pick goal")
PATH_DOWNLOAD_FORMATS = ("GeoJSON", "GeoPackage")
#: Time factor of cells without a prediction when no least-risk route avoids them all.
UNKNOWN_TIME_FACTOR = 3.0
_COLOURS = {"measure": (0, 255, 255), "straight": (255, 160, 0), "least": (0, 200, 255), "ends": (255, 255, 255)}


class PlannerState(Protocol):
    """What the planner reads of the viewer's state (it sets ``last_measure``, ``last_plan``,
    ``last_route``, ``last_segments``, ``path_error``)."""

    exaggeration: float
    gui: Gui
    last_measure: dict[str, Any] | None
    last_plan: dict[str, Any] | None
    last_route: dict[str, Any] | None
    last_segments: Any
    measure_points: list[tuple[float, float]]
    model: Any
    nodes: dict[str, Any]
    path_error: str | None
    plan_ends: dict[str, tuple[float, float]]
    rasters: dict[str, RasterLayer]
    scene: Any
    slip_limit_pct: float
    ti_name: str | None
    waypoints: list[tuple[float, float]]

    @property
    def dtm(self) -> RasterLayer: ...

    @property
    def grid(self) -> TerrainGrid: ...

    @property
    def scene_api(self) -> Any: ...

    @property
    def surface(self) -> TerrainGrid | DtmSurface: ...


class PlannerTools:
    """Measure, path editing and I/O, least-risk planning (a part of the viewer).

    Given the viewer's state only: it draws in the current session's scene and writes its
    panel's planner folders, its measure points, waypoints, plan ends and results.
    """

    def __init__(self, state: PlannerState) -> None:
        self.state = state

    def click_actions(self) -> dict[str, Callable[[float, float], Any]]:
        """What a click at scene-CRS (x, y) does, by click mode (the planner's modes)."""
        return {"Add waypoint": self.add_waypoint, "Measure": self.add_measure_point,
                "Move nearest waypoint": self.move_nearest_waypoint,
                "Delete nearest waypoint": self.delete_nearest_waypoint,
                "Pick start": lambda a, b: self.pick_end("start", a, b),
                "Pick goal": lambda a, b: self.pick_end("goal", a, b)}

    # ------------------------------------------------------------------ drawing helpers
    def _line_node(self, key: str, xy: np.ndarray | None, colour: tuple[int, int, int], lift: float = 0.5) -> None:
        st = self.state
        old = st.nodes.pop(key, None)
        if old is not None:
            old.remove()
        if xy is None or len(xy) < 2:
            return
        c = shapely.get_coordinates(shapely.segmentize(shapely.LineString(xy), min(st.surface.cell)))
        lx, ly = st.grid.to_local(c[:, 0], c[:, 1])
        z = st.surface.drape_z(c[:, 0], c[:, 1], lift)
        p = np.column_stack([lx, ly, z]).astype(np.float32)
        st.nodes[key] = st.scene_api.add_line_segments(
            f"/planner/{key.replace(':', '_')}", np.stack([p[:-1], p[1:]], axis=1), np.array(colour, np.uint8),
            thickness=3.0, thickness_units="screen", scale=(1.0, 1.0, st.exaggeration))

    def _points_node(self, key: str, xy: np.ndarray | None, colour: tuple[int, int, int]) -> None:
        st = self.state
        old = st.nodes.pop(key, None)
        if old is not None:
            old.remove()
        if xy is None or len(xy) == 0:
            return
        xy = np.asarray(xy, float).reshape(-1, 2)
        lx, ly = st.grid.to_local(xy[:, 0], xy[:, 1])
        z = st.surface.drape_z(xy[:, 0], xy[:, 1], 0.7)
        st.nodes[key] = st.scene_api.add_point_cloud(
            f"/planner/{key.replace(':', '_')}", np.column_stack([lx, ly, z]).astype(np.float32),
            np.array(colour, np.uint8), point_size=max(1.0, 2.5 * min(st.grid.cell)), point_shape="circle",
            precision="float32", scale=(1.0, 1.0, st.exaggeration))

    # ------------------------------------------------------------------ measure
    def add_measure_point(self, x: float, y: float) -> dict[str, Any] | None:
        """Add a measure point; from two points on, the panel shows lengths and the profile."""
        st = self.state
        st.measure_points.append((float(x), float(y)))
        xy = np.array(st.measure_points)
        self._points_node("path:measure_points", xy, _COLOURS["measure"])
        self._line_node("path:measure_line", xy, _COLOURS["measure"])
        if len(xy) < 2:
            st.gui.measure.content = "1 point; click the next one."
            return None
        return self.measure()

    def measure(self) -> dict[str, Any]:
        """Lengths and the profile (elevation, slope, predicted slip) of the measure points."""
        st = self.state
        xy = np.array(st.measure_points)
        ti = st.rasters[st.ti_name] if st.ti_name else None
        prof = profile_along(xy, st.dtm, st.scene.crs, model=st.model, ti=ti, classes=self.classes_layer(),
                             limit_pct=st.slip_limit_pct)
        img = profile_image(prof, limit_pct=st.slip_limit_pct)
        st.gui.profile.image = img
        st.gui.profile.visible = True
        L = prof.lengths
        lines = [f"**{len(xy)} points**  ", f"length on the Mars sphere **{L['sphere_m']:.2f} m**  ",
                 f"along the surface {L['surface_m']:.2f} m, in the projection {L['projected_m']:.2f} m  ",
                 f"elevation {np.nanmin(prof.elevation_m):.2f} to {np.nanmax(prof.elevation_m):.2f} m, "
                 f"steepest {np.nanmax(np.abs(prof.slope_deg)):.1f} deg  "]
        if prof.slip_mean_pct.size:
            lines.append(f"predicted slip up to {np.nanmax(prof.slip_mean_pct):.1f} % "
                         f"(+/- {prof.slip_std_pct[np.nanargmax(prof.slip_mean_pct)]:.1f})  ")
        if prof.note:
            lines.append(f"*{html.escape(prof.note)}*")
        st.gui.measure.content = "\n".join(lines)
        st.last_measure = {"lengths": L, "profile": prof, "image_shape": img.shape}
        return st.last_measure

    def clear_measure(self) -> None:
        st = self.state
        st.measure_points.clear()
        st.last_measure = None
        for key in ("path:measure_points", "path:measure_line"):
            self._points_node(key, None, (0, 0, 0))
        st.gui.profile.visible = False
        st.gui.measure.content = "Measure cleared."

    def classes_layer(self) -> Any:
        return self.state.scene.first("terrain_classes", required=False)

    # ------------------------------------------------------------------ path editing
    def _nearest_waypoint(self, x: float, y: float) -> int | None:
        if not self.state.waypoints:
            return None
        d = np.hypot(*(np.array(self.state.waypoints) - (x, y)).T)
        return int(np.argmin(d))

    def move_nearest_waypoint(self, x: float, y: float) -> None:
        i = self._nearest_waypoint(x, y)
        if i is None:
            self.state.gui.route.content = "No waypoint to move: add some first."
            return
        self.state.waypoints[i] = (float(x), float(y))
        self._path_edited(f"Moved waypoint {i + 1}.")

    def delete_nearest_waypoint(self, x: float, y: float) -> None:
        i = self._nearest_waypoint(x, y)
        if i is None:
            self.state.gui.route.content = "No waypoint to delete."
            return
        del self.state.waypoints[i]
        self._path_edited(f"Deleted waypoint {i + 1}.")

    def _path_edited(self, what: str) -> None:
        st = self.state
        st.last_route = None
        st.last_segments = None
        self._draw_path()
        st.gui.route.content = f"{what} {len(st.waypoints)} waypoint(s); press *Route risk of the path*."

    def load_path(self, name: str, content: bytes) -> bool:
        """Make an uploaded file (GeoJSON, GeoPackage, CSV; any Mars CRS) the drawn path.
        A bad file leaves the path as it was and the panel says why; returns success."""
        st = self.state
        try:
            xy = read_path_bytes(name, content, st.scene.crs)
        except GisslipError as exc:  # a bad file is refused in the panel (read_path_bytes names why)
            st.gui.route.content = f"**Path not loaded:** {html.escape(str(exc))}"
            st.path_error = str(exc)
            return False
        st.path_error = None
        st.waypoints[:] = [(float(a), float(b)) for a, b in xy]
        x0, y0, x1, y1 = st.grid.extent
        outside = int(np.sum((xy[:, 0] < x0) | (xy[:, 0] > x1) | (xy[:, 1] < y0) | (xy[:, 1] > y1)))
        note = f" ({outside} of them off the DTM)" if outside else ""
        self._path_edited(f"Loaded `{html.escape(name)}`: {len(xy)} waypoints{note}.")
        return True

    def on_upload(self, event: Any) -> None:
        f = event.target.value
        self.load_path(f.name, f.content)

    def download_path(self, client: Any, fmt: str = "GeoJSON") -> tuple[str, bytes] | None:
        """Send the drawn path with its per-segment risk to ``client`` as a file download."""
        st = self.state
        if st.last_segments is None and self.route_summary() is None:
            return None
        if st.last_segments is None:
            st.gui.route.content += "  \nNothing to download: the route risk needs a slip model."
            return None
        seg = st.last_segments
        if fmt == "GeoJSON":
            from gisslip.crs import GEOGRAPHIC

            seg = seg.to_crs(GEOGRAPHIC)  # GeoJSON is lon/lat (on Mars, as MMGIS reads it)
        try:
            name, content = path_file_bytes(seg, fmt)
        except (GisslipError, OSError) as exc:  # a full disk: say so; the viewer serves on
            st.gui.route.content += f"  \nNo download: {exc}"
            return None
        client.send_file_download(name, content, save_immediately=True)
        st.gui.route.content += f"  \nSent `{name}` ({len(seg)} segments, {len(content):,} bytes) to your browser."
        return name, content

    # ------------------------------------------------------------------ least-risk path
    def pick_end(self, which: str, x: float, y: float) -> None:
        st = self.state
        st.plan_ends[which] = (float(x), float(y))
        self._points_node("path:plan_ends", np.array(list(st.plan_ends.values())), _COLOURS["ends"])
        have = ", ".join(f"{k} {v[0]:.1f}, {v[1]:.1f}" for k, v in st.plan_ends.items())
        st.gui.plan.content = f"{have}; press *Plan least-risk path* when both are set."

    def least_risk(self) -> dict[str, Any] | None:
        """The least-risk path between the picked start and goal beside the straight line,
        with both route-risk summaries (:func:`gisslip.route.least_risk_path`)."""
        from gisslip.route import least_risk_path, route_risk

        st = self.state
        if set(st.plan_ends) != {"start", "goal"}:
            st.gui.plan.content = "Pick a start and a goal first (*Click does*: Pick start / Pick goal)."
            return None
        if st.model is None:
            st.gui.plan.content = "No slip model loaded: open a run (--run) for least-risk paths."
            return None
        a, b = st.plan_ends["start"], st.plan_ends["goal"]
        ti = st.rasters[st.ti_name] if st.ti_name else None
        note = ""
        try:
            try:
                best = least_risk_path(st.model, st.dtm, ti, a, b, classes=self.classes_layer(),
                                       limit_pct=st.slip_limit_pct)
            except InputError:  # every route crosses cells without a prediction: cross them, slowly
                best = least_risk_path(st.model, st.dtm, ti, a, b, classes=self.classes_layer(),
                                       limit_pct=st.slip_limit_pct, unknown_time_factor=UNKNOWN_TIME_FACTOR)
                note = (f"\n\n*No route avoids cells without a prediction (nodata, unmodelled class, no TI); "
                        f"they were crossed at time factor {UNKNOWN_TIME_FACTOR:g}.*")
            _, straight = route_risk(st.model, st.dtm, ti, [a, b], classes=self.classes_layer(),
                                     limit_pct=st.slip_limit_pct)
        except GisslipError as exc:  # no route between the ends, ends off the DTM, ...: shown in the panel
            st.gui.plan.content = f"**No least-risk path:** {html.escape(str(exc))}"
            return None
        xy = shapely.get_coordinates(best.path)
        self._line_node("path:least", xy, _COLOURS["least"], lift=0.8)
        self._line_node("path:straight", np.array([a, b]), _COLOURS["straight"], lift=0.8)
        st.last_plan = {"least": best.summary, "straight": straight, "least_xy": xy, "segments": best.segments}
        st.gui.plan.content = _plan_markdown(best.summary, straight) + note
        return st.last_plan

    def use_least_risk(self) -> None:
        """Make the least-risk path the drawn path (to edit, route or download it)."""
        st = self.state
        if not st.last_plan:
            st.gui.plan.content = "Compute a least-risk path first."
            return
        st.waypoints[:] = [(float(a), float(b)) for a, b in st.last_plan["least_xy"]]
        self._path_edited("The least-risk path is now the path:")

    # ------------------------------------------------------------------ drawn path and its risk
    def add_waypoint(self, x: float, y: float) -> None:
        st = self.state
        st.waypoints.append((float(x), float(y)))
        self._draw_path()
        st.gui.route.content = f"{len(st.waypoints)} waypoint(s); press *Route risk of the path*."

    def clear_path(self) -> None:
        st = self.state
        st.waypoints.clear()
        st.last_route = None
        st.last_segments = None
        self._draw_path()
        st.gui.route.content = "Path cleared."

    def draw_nodes(self) -> None:
        """Draw the session's path, measure and least-risk plan again (a scene drawn anew)."""
        st = self.state
        self._draw_path()
        if st.measure_points:
            xy = np.array(st.measure_points)
            self._points_node("path:measure_points", xy, _COLOURS["measure"])
            self._line_node("path:measure_line", xy, _COLOURS["measure"])
        if st.plan_ends:
            self._points_node("path:plan_ends", np.array(list(st.plan_ends.values())), _COLOURS["ends"])
        if st.last_plan and set(st.plan_ends) == {"start", "goal"}:
            self._line_node("path:least", st.last_plan["least_xy"], _COLOURS["least"], lift=0.8)
            self._line_node("path:straight", np.array([st.plan_ends["start"], st.plan_ends["goal"]]),
                            _COLOURS["straight"], lift=0.8)

    def _draw_path(self) -> None:
        st = self.state
        for key in ("path:line", "path:points"):
            old = st.nodes.pop(key, None)
            if old is not None:
                old.remove()
        if not st.waypoints:
            return
        xy = np.array(st.waypoints)
        lx, ly = st.grid.to_local(xy[:, 0], xy[:, 1])
        z = st.surface.drape_z(xy[:, 0], xy[:, 1], 0.6)
        pts = np.column_stack([lx, ly, z]).astype(np.float32)
        e = (1.0, 1.0, st.exaggeration)
        st.nodes["path:points"] = st.scene_api.add_point_cloud(
            "/path/points", pts, np.array([255, 255, 0], np.uint8), point_size=max(1.0, 2 * min(st.grid.cell)),
            point_shape="circle", precision="float32", scale=e)
        if len(xy) >= 2:
            line = shapely.segmentize(shapely.LineString(xy), min(st.surface.cell))
            c = shapely.get_coordinates(line)
            clx, cly = st.grid.to_local(c[:, 0], c[:, 1])
            cz = st.surface.drape_z(c[:, 0], c[:, 1], 0.5)
            p = np.column_stack([clx, cly, cz]).astype(np.float32)
            seg = np.stack([p[:-1], p[1:]], axis=1)
            st.nodes["path:line"] = st.scene_api.add_line_segments(
                "/path/line", seg, np.array([255, 255, 0], np.uint8), thickness=3.0, thickness_units="screen", scale=e)

    def route_summary(self) -> dict[str, Any] | None:
        """Route risk of the drawn path, from the risk-map kernel (:meth:`gisslip.Scene.route_risk`);
        without a model (or on an error) the panel says why, with the path's length."""
        st = self.state
        if len(st.waypoints) < 2:
            st.gui.route.content = "Draw at least two waypoints first."
            return None
        line = shapely.LineString(st.waypoints)
        result: dict[str, Any]
        try:
            result = self._route_risk_api(line)
        except GisslipError as exc:  # no model, a path off the DTM, ...: shown in the panel
            result = {"length_m": float(line.length), "source": f"no route risk: {type(exc).__name__}: {exc}"}
        st.last_route = result
        st.gui.route.content = _route_markdown(result)
        return result

    def _route_risk_api(self, line: Any) -> dict[str, Any]:
        """The risk-map kernel along the path (:meth:`gisslip.Scene.route_risk`)."""
        st = self.state
        if st.model is None:
            raise InputError("no slip model loaded", source="model")
        from gisslip.route import route_risk

        ti = st.rasters[st.ti_name] if st.ti_name else None
        segments, summary = route_risk(st.model, st.dtm, ti, line, classes=self.classes_layer(),
                                       limit_pct=st.slip_limit_pct)
        st.last_segments = segments
        summary = _as_summary(summary)
        summary["source"] = "gisslip.route.route_risk"
        return summary


def _plan_markdown(least: dict[str, Any], straight: dict[str, Any]) -> str:
    rows = [("length (m)", "length_m", ".1f"), ("max slip (%)", "max_slip_pct", ".1f"),
            ("max P(exceed)", "max_p_exceed", ".2f"), ("P(any exceed)", "p_any_exceed", ".2f"),
            ("effective length (m)", "effective_length_m", ".1f"), ("mean time factor", "mean_time_factor", ".2f"),
            ("segments without prediction", "n_without_prediction", "d")]
    out = ["| | least-risk | straight |", "|---|---|---|"]
    for label, key, fmt in rows:
        out.append(f"| {label} | {format(least.get(key, -1), fmt)} | {format(straight.get(key, -1), fmt)} |")
    return "\n".join(out)


def _as_summary(out: Any) -> dict[str, Any]:
    """A flat dict from whatever route_risk returns (dict, dataclass, named tuple, Series)."""
    if isinstance(out, dict):
        d = dict(out)
    elif dataclasses.is_dataclass(out):
        d = {f.name: getattr(out, f.name) for f in dataclasses.fields(out)}
    elif hasattr(out, "_asdict"):
        d = dict(out._asdict())
    elif hasattr(out, "to_dict"):
        d = dict(out.to_dict())
    else:
        d = {"result": out}
    return {k: v for k, v in d.items() if np.isscalar(v) or isinstance(v, (str, type(None)))}


def _route_markdown(r: dict[str, Any]) -> str:
    lines = ["**Route risk**  "]
    for k, v in r.items():
        if k == "source":
            continue
        lines.append(f"{html.escape(k.replace('_', ' '))}: {short_text(v)}  ")
    lines.append(f"*{html.escape(str(r.get('source', '')))}*")
    return "\n".join(lines)
