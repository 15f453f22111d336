"""The planner's tools of the viewer: measure and profile, paths in and out, least-risk paths,
and the sol range with each feature's sol and Ls.

:class:`PlannerTools` is mixed into :class:`gisslip.viewer.Viewer`; it draws with the
viewer's grid and server and writes to its GUI handles (built by :meth:`_build_planner_gui`).
"""

from __future__ import annotations

import html
from typing import Any

import numpy as np
import shapely

from gisslip.errors import InputError
from gisslip.viewer.measure import profile_along, profile_image
from gisslip.viewer.paths import PATH_FORMATS, path_file_bytes, read_path_bytes

__all__ = ["PlannerTools", "CLICK_MODES", "TIME_COLUMN", "sol_and_ls"]

#: What a click on the terrain can do (the "Click does" dropdown).
CLICK_MODES = ("Query", "Measure", "Add waypoint", "Move nearest waypoint", "Delete nearest waypoint",
               "Pick start", "Pick goal")
#: The time column of a layer: features are shown when their sol is inside the sol range.
TIME_COLUMN = "sol"
PATH_DOWNLOAD_FORMATS = ("GeoJSON", "GeoPackage")
#: Time factor of cells without a prediction when no least-risk route avoids them all.
UNKNOWN_TIME_FACTOR = 3.0
_COLOURS = {"measure": (0, 255, 255), "straight": (255, 160, 0), "least": (0, 200, 255), "ends": (255, 255, 255)}


def sol_and_ls(sol: Any) -> tuple[float, float]:
    """(sol, Ls in degrees) of a Curiosity mission sol (:func:`gisslip.thermal.orbit.ls_from_msl_sol`)."""
    from gisslip.thermal.orbit import ls_from_msl_sol

    s = float(sol)
    return s, float(ls_from_msl_sol(s)) if np.isfinite(s) else float("nan")


class PlannerTools:
    """Measure, path editing and I/O, least-risk planning and the sol range (a Viewer mixin)."""

    # ------------------------------------------------------------------ drawing helpers
    def _line_node(self, key: str, xy: np.ndarray, colour: tuple[int, int, int], lift: float = 0.5) -> None:
        old = self.nodes.pop(key, None)
        if old is not None:
            old.remove()
        if xy is None or len(xy) < 2:
            return
        c = shapely.get_coordinates(shapely.segmentize(shapely.LineString(xy), min(self.surface.cell)))
        lx, ly = self.grid.to_local(c[:, 0], c[:, 1])
        z = self.surface.drape_z(c[:, 0], c[:, 1], lift)
        p = np.column_stack([lx, ly, z]).astype(np.float32)
        self.nodes[key] = self._scene_api.add_line_segments(
            f"/planner/{key.replace(':', '_')}", np.stack([p[:-1], p[1:]], axis=1), np.array(colour, np.uint8),
            thickness=3.0, thickness_units="screen", scale=(1.0, 1.0, self.exaggeration))

    def _points_node(self, key: str, xy: np.ndarray, colour: tuple[int, int, int]) -> None:
        old = self.nodes.pop(key, None)
        if old is not None:
            old.remove()
        if xy is None or len(xy) == 0:
            return
        xy = np.asarray(xy, float).reshape(-1, 2)
        lx, ly = self.grid.to_local(xy[:, 0], xy[:, 1])
        z = self.surface.drape_z(xy[:, 0], xy[:, 1], 0.7)
        self.nodes[key] = self._scene_api.add_point_cloud(
            f"/planner/{key.replace(':', '_')}", np.column_stack([lx, ly, z]).astype(np.float32),
            np.array(colour, np.uint8), point_size=max(1.0, 2.5 * min(self.grid.cell)), point_shape="circle",
            precision="float32", scale=(1.0, 1.0, self.exaggeration))

    # ------------------------------------------------------------------ measure
    def add_measure_point(self, x: float, y: float) -> dict[str, Any] | None:
        """Add a measure point; from two points on, the panel shows lengths and the profile."""
        self.measure_points.append((float(x), float(y)))
        xy = np.array(self.measure_points)
        self._points_node("path:measure_points", xy, _COLOURS["measure"])
        self._line_node("path:measure_line", xy, _COLOURS["measure"])
        if len(xy) < 2:
            self.gui.measure.content = "1 point; click the next one."
            return None
        return self.measure()

    def measure(self) -> dict[str, Any]:
        """Lengths and the profile (elevation, slope, predicted slip) of the measure points."""
        xy = np.array(self.measure_points)
        ti = self.rasters[self.ti_name] if self.ti_name else None
        prof = profile_along(xy, self.dtm, self.scene.crs, model=self.model, ti=ti, classes=self._classes_layer(),
                             limit_pct=self.slip_limit_pct)
        img = profile_image(prof, limit_pct=self.slip_limit_pct)
        self.gui.profile.image = img
        self.gui.profile.visible = True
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
        self.gui.measure.content = "\n".join(lines)
        self.last_measure = {"lengths": L, "profile": prof, "image_shape": img.shape}
        return self.last_measure

    def clear_measure(self) -> None:
        self.measure_points.clear()
        self.last_measure = None
        for key in ("path:measure_points", "path:measure_line"):
            self._points_node(key, None, (0, 0, 0))
        self.gui.profile.visible = False
        self.gui.measure.content = "Measure cleared."

    def _classes_layer(self) -> Any:
        return self.scene.first("terrain_classes", required=False)

    # ------------------------------------------------------------------ path editing
    def _nearest_waypoint(self, x: float, y: float) -> int | None:
        if not self.waypoints:
            return None
        d = np.hypot(*(np.array(self.waypoints) - (x, y)).T)
        return int(np.argmin(d))

    def move_nearest_waypoint(self, x: float, y: float) -> None:
        i = self._nearest_waypoint(x, y)
        if i is None:
            self.gui.route.content = "No waypoint to move: add some first."
            return
        self.waypoints[i] = (float(x), float(y))
        self._path_edited(f"Moved waypoint {i + 1}.")

    def delete_nearest_waypoint(self, x: float, y: float) -> None:
        i = self._nearest_waypoint(x, y)
        if i is None:
            self.gui.route.content = "No waypoint to delete."
            return
        del self.waypoints[i]
        self._path_edited(f"Deleted waypoint {i + 1}.")

    def _path_edited(self, what: str) -> None:
        self.last_route = None
        self.last_segments = None
        self._draw_path()
        self.gui.route.content = f"{what} {len(self.waypoints)} waypoint(s); press *Route risk of the path*."

    def load_path(self, name: str, content: bytes) -> bool:
        """Make an uploaded file (GeoJSON, GeoPackage, CSV; any Mars CRS) the drawn path.
        A bad file leaves the path as it was and the panel says why; returns success."""
        try:
            xy = read_path_bytes(name, content, self.scene.crs)
        except Exception as exc:  # shown in the panel, never raised into viser's thread
            self.gui.route.content = f"**Path not loaded:** {html.escape(str(exc))}"
            self.path_error = str(exc)
            return False
        self.path_error = None
        self.waypoints[:] = [(float(a), float(b)) for a, b in xy]
        x0, y0, x1, y1 = self.grid.extent
        outside = int(np.sum((xy[:, 0] < x0) | (xy[:, 0] > x1) | (xy[:, 1] < y0) | (xy[:, 1] > y1)))
        note = f" ({outside} of them off the DTM)" if outside else ""
        self._path_edited(f"Loaded `{html.escape(name)}`: {len(xy)} waypoints{note}.")
        return True

    def _on_upload(self, event: Any) -> None:
        f = event.target.value
        self.load_path(f.name, f.content)

    def download_path(self, client: Any, fmt: str = "GeoJSON") -> tuple[str, bytes] | None:
        """Send the drawn path with its per-segment risk to ``client`` as a file download."""
        if self.last_segments is None and self.route_summary() is None:
            return None
        if self.last_segments is None:
            self.gui.route.content += "  \nNothing to download: the route risk needs a slip model."
            return None
        seg = self.last_segments
        if fmt == "GeoJSON":
            from gisslip.crs import GEOGRAPHIC

            seg = seg.to_crs(GEOGRAPHIC)  # GeoJSON is lon/lat (on Mars, as MMGIS reads it)
        name, content = path_file_bytes(seg, fmt)
        client.send_file_download(name, content, save_immediately=True)
        self.gui.route.content += f"  \nSent `{name}` ({len(seg)} segments, {len(content):,} bytes) to your browser."
        return name, content

    # ------------------------------------------------------------------ least-risk path
    def pick_end(self, which: str, x: float, y: float) -> None:
        self.plan_ends[which] = (float(x), float(y))
        self._points_node("path:plan_ends", np.array(list(self.plan_ends.values())), _COLOURS["ends"])
        have = ", ".join(f"{k} {v[0]:.1f}, {v[1]:.1f}" for k, v in self.plan_ends.items())
        self.gui.plan.content = f"{have}; press *Plan least-risk path* when both are set."

    def least_risk(self) -> dict[str, Any] | None:
        """The least-risk path between the picked start and goal beside the straight line,
        with both route-risk summaries (:func:`gisslip.route.least_risk_path`)."""
        from gisslip.route import least_risk_path, route_risk

        if set(self.plan_ends) != {"start", "goal"}:
            self.gui.plan.content = "Pick a start and a goal first (*Click does*: Pick start / Pick goal)."
            return None
        if self.model is None:
            self.gui.plan.content = "No slip model loaded: open a run (--run) for least-risk paths."
            return None
        a, b = self.plan_ends["start"], self.plan_ends["goal"]
        ti = self.rasters[self.ti_name] if self.ti_name else None
        note = ""
        try:
            try:
                best = least_risk_path(self.model, self.dtm, ti, a, b, classes=self._classes_layer(),
                                       limit_pct=self.slip_limit_pct)
            except InputError:  # every route crosses cells without a prediction: cross them, slowly
                best = least_risk_path(self.model, self.dtm, ti, a, b, classes=self._classes_layer(),
                                       limit_pct=self.slip_limit_pct, unknown_time_factor=UNKNOWN_TIME_FACTOR)
                note = (f"\n\n*No route avoids cells without a prediction (nodata, unmodelled class, no TI); "
                        f"they were crossed at time factor {UNKNOWN_TIME_FACTOR:g}.*")
            _, straight = route_risk(self.model, self.dtm, ti, [a, b], classes=self._classes_layer(),
                                     limit_pct=self.slip_limit_pct)
        except Exception as exc:  # shown in the panel
            self.gui.plan.content = f"**No least-risk path:** {html.escape(str(exc))}"
            return None
        xy = shapely.get_coordinates(best.path)
        self._line_node("path:least", xy, _COLOURS["least"], lift=0.8)
        self._line_node("path:straight", np.array([a, b]), _COLOURS["straight"], lift=0.8)
        self.last_plan = {"least": best.summary, "straight": straight, "least_xy": xy, "segments": best.segments}
        self.gui.plan.content = _plan_markdown(best.summary, straight) + note
        return self.last_plan

    def use_least_risk(self) -> None:
        """Make the least-risk path the drawn path (to edit, route or download it)."""
        if not self.last_plan:
            self.gui.plan.content = "Compute a least-risk path first."
            return
        self.waypoints[:] = [(float(a), float(b)) for a, b in self.last_plan["least_xy"]]
        self._path_edited("The least-risk path is now the path:")

    # ------------------------------------------------------------------ time
    def set_sol_range(self, lo: int | None, hi: int | None) -> None:
        """Show features of layers with a sol column whose sol is within [lo, hi]."""
        if lo is not None:
            self.sol_from = int(lo)
        if hi is not None:
            self.sol = int(hi)

        def job() -> None:
            for name, layer in self.vectors.items():
                if TIME_COLUMN in layer.data.columns:
                    self._draw_vector(name)

        self._latest("sol", job)

    def _time_filter(self, frame: Any) -> Any:
        if TIME_COLUMN not in frame.columns:
            return frame
        sol = np.asarray(frame[TIME_COLUMN], float)
        drop = np.zeros(len(frame), bool)
        if self.sol is not None:
            drop |= sol > self.sol
        if self.sol_from is not None:
            drop |= sol < self.sol_from
        return frame[~drop]

    @staticmethod
    def feature_times(features: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
        """Sol and Ls of every queried feature with a sol (Ls from the sol, Curiosity's calendar)."""
        out = []
        for layer, rows in features.items():
            for row in rows:
                if TIME_COLUMN in row:
                    sol, ls = sol_and_ls(row[TIME_COLUMN])
                    ident = next((row[k] for k in row if k.endswith("_id")), None)
                    out.append({"layer": layer, "id": ident, "sol": sol, "ls_deg": ls})
        return out

    # ------------------------------------------------------------------ GUI
    def _build_planner_gui(self, gui: Any) -> None:
        g = self.gui
        with gui.add_folder("Measure", expand_by_default=False):
            g.measure = gui.add_markdown("Set *Click does* to *Measure* and click points on the terrain.")
            g.profile = gui.add_image(np.full((8, 8, 3), 255, np.uint8), label="Profile", visible=False)
            g.clear_measure = gui.add_button("Clear measure")
            g.clear_measure.on_click(lambda _: self.clear_measure())
        with gui.add_folder("Path", expand_by_default=False):
            g.upload = gui.add_upload_button("Load a path", hint=f"{', '.join(PATH_FORMATS)}; any Mars CRS")
            g.upload.on_upload(self._on_upload)
            g.route_button = gui.add_button("Route risk of the path")
            g.route_button.on_click(lambda _: self.route_summary())
            g.clear_path = gui.add_button("Clear path")
            g.clear_path.on_click(lambda _: self.clear_path())
            g.path_format = gui.add_dropdown("Download as", PATH_DOWNLOAD_FORMATS, initial_value="GeoJSON")
            g.download_path = gui.add_button("Download the path")
            g.download_path.on_click(lambda ev: self.download_path(ev.client, g.path_format.value))
            g.route = gui.add_markdown("Switch *Click does* to *Add waypoint* and click the terrain to draw a path, "
                                       "or load one.")
        with gui.add_folder("Least-risk path", expand_by_default=False):
            g.plan_button = gui.add_button("Plan least-risk path")
            g.plan_button.on_click(lambda _: self.least_risk())
            g.use_plan = gui.add_button("Use it as the path")
            g.use_plan.on_click(lambda _: self.use_least_risk())
            g.plan = gui.add_markdown("Pick a start and a goal (*Click does*), then press *Plan least-risk path*.")


def _plan_markdown(least: dict[str, Any], straight: dict[str, Any]) -> str:
    rows = [("length (m)", "length_m", ".1f"), ("max slip (%)", "max_slip_pct", ".1f"),
            ("max P(exceed)", "max_p_exceed", ".2f"), ("P(any exceed)", "p_any_exceed", ".2f"),
            ("effective length (m)", "effective_length_m", ".1f"), ("mean time factor", "mean_time_factor", ".2f"),
            ("segments without prediction", "n_without_prediction", "d")]
    out = ["| | least-risk | straight |", "|---|---|---|"]
    for label, key, fmt in rows:
        out.append(f"| {label} | {format(least.get(key, -1), fmt)} | {format(straight.get(key, -1), fmt)} |")
    return "\n".join(out)

