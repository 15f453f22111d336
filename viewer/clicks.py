"""Clicks and queries (a part of :class:`gisslip.viewer.Viewer`): a click's ray on the
terrain, what the click mode does with the point, and the query panel: values of every
raster, the model's prediction, the features under the point with their sol and Ls, and a
clicked footprint's TI-fit plot.
"""

from __future__ import annotations

import html
import math
from typing import Any

import numpy as np
import shapely

from gisslip.errors import GisslipError
from gisslip.query import point_interval, slip_interval
from gisslip.slope import gradient_at

from .core import ViewerCore
from .drape import describe_value
from .terrain import directional_slope_deg
from .timeline import feature_times

__all__ = ["ClicksQueries", "short_text"]


class ClicksQueries(ViewerCore):
    """Scene clicks, the query at a point and its panel (a Viewer part)."""

    def _on_scene_click(self, event: Any) -> None:
        hit = self.grid.intersect(event.ray_origin, event.ray_direction, self.exaggeration)
        if hit is None:
            self.gui.info.content = "No terrain under the click."
            return
        hit = self.refine_hit(event.ray_origin, event.ray_direction, hit)
        x, y = self.grid.to_scene(hit[0], hit[1])
        self.handle_click(float(x), float(y))

    def handle_click(self, x: float, y: float) -> dict[str, Any] | None:
        """What a click at scene-CRS (x, y) does in the current click mode."""
        actions = {"Add waypoint": self.add_waypoint, "Measure": self.add_measure_point,
                   "Move nearest waypoint": self.move_nearest_waypoint,
                   "Delete nearest waypoint": self.delete_nearest_waypoint,
                   "Pick start": lambda a, b: self.pick_end("start", a, b),
                   "Pick goal": lambda a, b: self.pick_end("goal", a, b)}
        if self.click_mode in actions:
            return actions[self.click_mode](x, y)
        q = self.query(x, y)
        self.gui.info.content = self._query_markdown(q)
        self._mark(x, y)
        self._footprint_plot(q)
        return q

    def _mark(self, x: float, y: float) -> None:
        lx, ly = self.grid.to_local(x, y)
        z = float(self.surface.drape_z(np.array([x]), np.array([y]), 0.5)[0])
        size = max(1.0, 2.0 * min(self.grid.cell))
        old = self.nodes.pop("click:marker", None)
        if old is not None:
            old.remove()
        self.nodes["click:marker"] = self.scene_api.add_point_cloud(
            "/click/marker", np.array([[lx, ly, z]], np.float32), np.array([[255, 0, 255]], np.uint8),
            point_size=size, point_shape="diamond", precision="float32", scale=(1.0, 1.0, self.exaggeration))

    def query(self, x: float, y: float) -> dict[str, Any]:
        """Everything the viewer knows at a scene-CRS point (what the click panel shows).

        Returns
        -------
        dict
            ``x, y`` (scene CRS, m), ``lon, lat`` (deg), ``elevation_m``, ``slope_deg``
            (magnitude), ``aspect_deg`` (downhill direction, clockwise from north),
            ``heading_deg`` and ``slope_along_deg`` (the slope the model uses: along the
            heading, or the magnitude for the worst heading), ``rasters`` (name -> value,
            text), and with a model ``slip_mean_pct``, ``slip_std_pct``, ``p_exceed``,
            ``gates``, ``slip_q05_pct``, ``slip_q95_pct`` (:func:`gisslip.query.point_interval`);
            ``features`` (layer -> list of attribute dicts) under or near the point.
        """
        from gisslip.crs import to_lonlat

        q: dict[str, Any] = {"x": x, "y": y}
        lon, lat = to_lonlat(np.array([x]), np.array([y]), self.scene.crs)
        q["lon"], q["lat"] = float(lon[0]), float(lat[0])
        pt = np.array([[x, y]])
        q["elevation_m"] = float(self.dtm.sample(pt)[0])
        gx, gy = gradient_at(self.dtm, x, y)  # the risk map's own rover-scale plane fit
        q["slope_deg"] = float(np.degrees(np.arctan(math.hypot(gx, gy)))) if np.isfinite(gx) else float("nan")
        q["aspect_deg"] = float(np.degrees(np.arctan2(-gx, -gy)) % 360) if np.isfinite(gx) else float("nan")
        q["heading_deg"] = self.heading_deg
        q["slope_along_deg"] = float(directional_slope_deg(np.array(gx), np.array(gy), self.heading_deg))
        rasters: dict[str, tuple[float, str]] = {}
        for key, d in self.drapes.items():
            if d.live or d.layer is None:
                continue
            layer = self.rasters[d.layer]
            if d.band is None:  # RGB
                vals = [float(layer.sample(pt, band=b)[0]) for b in range(1, layer.count + 1)]
                rasters[key] = (float("nan"), "RGB " + ", ".join("-" if not np.isfinite(v) else f"{v:.0f}"
                                                                  for v in vals))
                continue
            v = float(layer.sample(pt, band=d.band)[0])
            rasters[key] = (v, describe_value(d.style, v, layer.units if layer.units not in ("class",) else ""))
        q["rasters"] = rasters
        ti = rasters.get(self.ti_name, (float("nan"), ""))[0] if self.ti_name else float("nan")
        q["ti"] = ti
        if self.model is not None:
            try:
                n_exp = int(getattr(self.model, "n_experts", 1))
                ti_arg = np.array([ti]) if n_exp > 1 else None
                mean, std = self.model.predict_dist(np.array([q["slope_along_deg"]]), ti_arg)
                q["slip_mean_pct"], q["slip_std_pct"] = float(mean[0]), float(std[0])
                q["p_exceed"] = float(self.model.prob_exceeds(self.slip_limit_pct, np.array([q["slope_along_deg"]]),
                                                              ti_arg)[0])
                q["gates"] = [float(g) for g in self.model.gate_probabilities(np.array([ti]) if n_exp > 1
                                                                              else np.array([0.0]))[0]]
                q["slip_q05_pct"], q["slip_q95_pct"] = point_interval(self.model, q["slope_along_deg"], ti)
            except (GisslipError, ValueError) as exc:  # a prediction the model refuses is shown as such
                q["model_error"] = str(exc)
        feats: dict[str, list[dict[str, Any]]] = {}
        near = max(2.0, 3 * min(self.grid.cell))
        for name in self.vectors:
            if not self.layer_visibility.get(name, True):
                continue
            frame = self._layer_frame(name)
            if len(frame) == 0:
                continue
            geoms = np.asarray(frame.geometry.values, dtype=object)
            p = shapely.Point(x, y)
            is_poly = np.isin(shapely.get_type_id(geoms), (3, 6))
            hit = np.flatnonzero(is_poly & shapely.contains_xy(geoms, x, y))
            if hit.size == 0:
                d = shapely.distance(geoms, p)
                order = np.argsort(d)
                hit = order[:1][d[order[:1]] <= near] if len(order) else order
            rows = []
            for i in hit[:5]:
                row = frame.iloc[int(i)]
                rows.append({k: row[k] for k in frame.columns if k != "geometry"})
            if rows:
                feats[name] = rows
        q["features"] = feats
        q["times"] = feature_times(feats)
        self.last_query = q
        return q

    def _query_markdown(self, q: dict[str, Any]) -> str:
        def f(v: Any, fmt: str = ".2f") -> str:
            return "n/a" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, fmt)

        heading = "worst" if q["heading_deg"] is None else f"{q['heading_deg']:.0f} deg"
        lines = [f"**lon, lat** {q['lon']:.6f}, {q['lat']:.6f} deg  ",
                 f"**x, y** {q['x']:.1f}, {q['y']:.1f} m  ",
                 f"**elevation** {f(q['elevation_m'])} m  ",
                 f"**slope** {f(q['slope_deg'], '.1f')} deg, facing {f(q['aspect_deg'], '.0f')} deg; "
                 f"along heading ({heading}) {f(q['slope_along_deg'], '.1f')} deg  "]
        for key, (_, text) in q["rasters"].items():
            if key == self.dtm_name:
                continue
            lines.append(f"**{html.escape(key)}** {html.escape(text)}  ")
        if "slip_mean_pct" in q:
            lines.append(f"**predicted slip** {slip_interval(q)} (90 %), +/- {q['slip_std_pct']:.1f} %  ")
            lines.append(f"**P(slip > {self.slip_limit_pct:g} %)** {q['p_exceed']:.2f}  ")
            lines.append("**gate probabilities** " + ", ".join(f"expert {k}: {g:.2f}" for k, g in enumerate(q["gates"]))
                         + "  ")
        elif "model_error" in q:
            lines.append(f"no prediction: {html.escape(q['model_error'])}  ")
        else:
            lines.append("no slip model loaded  ")
        for t in q["times"][:4]:
            lines.append(f"**{html.escape(t['layer'])} {html.escape(short_text(t['id']))}** sol {t['sol']:.0f}, "
                         f"Ls {t['ls_deg']:.1f} deg  ")
        for name, rows in q["features"].items():
            for row in rows[:3]:
                shown = ", ".join(f"{k} {short_text(v)}" for k, v in list(row.items())[:8])
                lines.append(f"**{html.escape(name)}** {html.escape(shown)}  ")
        return "\n".join(lines)

    def _footprint_plot(self, q: dict[str, Any]) -> None:
        """Show the TI fit plot of a clicked polygon feature that has a series in a table layer."""
        for name, rows in q["features"].items():
            layer = self.vectors[name]
            idc = layer.id_column
            if not idc or not rows or idc not in rows[0]:
                continue
            types = set(layer.data.geometry.geom_type.dropna().unique())
            if not types & {"Polygon", "MultiPolygon"}:
                continue
            for tname, table in self.tables.items():
                if idc not in table.data.columns:
                    continue
                fid = rows[0][idc]
                series = table.data[table.data[idc] == fid]
                if len(series) == 0:
                    continue
                from .plots import footprint_fit_image

                self.gui.plot.visible = True
                img, kind = footprint_fit_image(rows[0], series, lat_deg=q["lat"], elevation_m=q["elevation_m"])
                self.gui.plot.image = img
                self.gui.plot.label = f"{name} {fid}: TI fit ({kind})"
                q["plot"] = {"layer": name, "id": fid, "table": tname, "kind": kind, "shape": img.shape}
                return
        self.gui.plot.visible = False

    # ------------------------------------------------------------------ path and route risk

def short_text(v: Any) -> str:
    """A value as at most 24 characters of panel text."""
    if isinstance(v, float):
        return f"{v:.3g}"
    s = str(v)
    return s if len(s) <= 24 else s[:21] + "..."

