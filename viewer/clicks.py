"""Clicks and queries (a part of :class:`gisslip.viewer.Viewer`): a click's ray on the
terrain, what the click mode does with the point, and the query panel: values of every
raster, the model's prediction, the features under the point with their sol and Ls, and a
clicked footprint's TI-fit plot.
"""

from __future__ import annotations

import html
import math
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import shapely

from gisslip.errors import GisslipError
from gisslip.query import point_interval, slip_interval
from gisslip.slope import gradient_at

from .drape import describe_value
from .terrain import directional_slope_deg
from .timeline import feature_times

if TYPE_CHECKING:
    from gisslip.layer_raster import RasterLayer
    from gisslip.layer_vector import VectorLayer

    from .drape import Drape
    from .layers_view import LayersView
    from .lod import LevelOfDetail
    from .session import Gui
    from .surface import DtmSurface
    from .terrain import TerrainGrid

__all__ = ["ClicksQueries", "short_text"]


class ClicksState(Protocol):
    """What the clicks part reads of the viewer's state (it sets ``last_query``)."""

    click_mode: str
    drapes: dict[str, Drape]
    dtm_name: str
    exaggeration: float
    gui: Gui
    heading_deg: float | None
    last_query: dict[str, Any] | None
    layer_visibility: dict[str, bool]
    model: Any
    nodes: dict[str, Any]
    rasters: dict[str, RasterLayer]
    scene: Any
    slip_limit_pct: float
    tables: dict[str, Any]
    ti_name: str | None
    vectors: dict[str, VectorLayer]

    @property
    def dtm(self) -> RasterLayer: ...

    @property
    def grid(self) -> TerrainGrid: ...

    @property
    def scene_api(self) -> Any: ...

    @property
    def surface(self) -> TerrainGrid | DtmSurface: ...

    def remove_node(self, key: str) -> None: ...


class ClicksQueries:
    """Scene clicks, the query at a point and its panel (a part of the viewer).

    Given the viewer's state, the level of detail (a click's hit refined onto the finest tile
    shown), the layers part (the features shown in the sol range) and what the other click
    modes do (``actions``: the planner's, by mode).
    """

    def __init__(self, state: ClicksState, lod: LevelOfDetail, layers: LayersView,
                 actions: Mapping[str, Callable[[float, float], Any]]) -> None:
        self.state, self.lod, self.layers, self.actions = state, lod, layers, actions

    def on_scene_click(self, event: Any) -> None:
        """A click on the current session's scene: its ray's hit on the terrain, handled."""
        st = self.state
        hit = st.grid.intersect(event.ray_origin, event.ray_direction, st.exaggeration)
        if hit is None:
            st.gui.info.content = "No terrain under the click."
            return
        hit = self.lod.refine_hit(event.ray_origin, event.ray_direction, hit)
        x, y = st.grid.to_scene(hit[0], hit[1])
        self.handle_click(float(x), float(y))

    def handle_click(self, x: float, y: float) -> dict[str, Any] | None:
        """What a click at scene-CRS (x, y) does in the current click mode."""
        action = self.actions.get(self.state.click_mode)
        if action is not None:
            return action(x, y)
        q = self.query(x, y)
        self.state.gui.info.content = self._query_markdown(q)
        self.mark(x, y)
        self._footprint_plot(q)
        return q

    def mark(self, x: float, y: float) -> None:
        """The click marker at scene-CRS (x, y) in the current session's scene."""
        st = self.state
        lx, ly = st.grid.to_local(x, y)
        z = float(st.surface.drape_z(np.array([x]), np.array([y]), 0.5)[0])
        size = max(1.0, 2.0 * min(st.grid.cell))
        st.remove_node("click:marker")
        st.nodes["click:marker"] = st.scene_api.add_point_cloud(
            "/click/marker", np.array([[lx, ly, z]], np.float32), np.array([[255, 0, 255]], np.uint8),
            point_size=size, point_shape="diamond", precision="float32", scale=(1.0, 1.0, st.exaggeration))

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
        st = self.state
        q = self._terrain_at(x, y)
        q["rasters"] = self._raster_values(np.array([[x, y]]))
        ti_name = st.ti_name
        q["ti"] = q["rasters"].get(ti_name, (float("nan"), ""))[0] if ti_name else float("nan")
        if st.model is not None:
            q.update(self._prediction(q["slope_along_deg"], q["ti"]))
        q["features"] = self._features_at(x, y)
        q["times"] = feature_times(q["features"])
        st.last_query = q
        return q

    def _terrain_at(self, x: float, y: float) -> dict[str, Any]:
        """Position, elevation, slope and aspect at (x, y), and the slope along the heading."""
        from gisslip.crs import to_lonlat

        st = self.state
        q: dict[str, Any] = {"x": x, "y": y}
        lon, lat = to_lonlat(np.array([x]), np.array([y]), st.scene.crs)
        q["lon"], q["lat"] = float(lon[0]), float(lat[0])
        q["elevation_m"] = float(st.dtm.sample(np.array([[x, y]]))[0])
        gx, gy = gradient_at(st.dtm, x, y)  # the risk map's own rover-scale plane fit
        q["slope_deg"] = float(np.degrees(np.arctan(math.hypot(gx, gy)))) if np.isfinite(gx) else float("nan")
        q["aspect_deg"] = float(np.degrees(np.arctan2(-gx, -gy)) % 360) if np.isfinite(gx) else float("nan")
        q["heading_deg"] = st.heading_deg
        q["slope_along_deg"] = float(directional_slope_deg(np.array(gx), np.array(gy), st.heading_deg))
        return q

    def _raster_values(self, pt: np.ndarray) -> dict[str, tuple[float, str]]:
        """(value, text) of every raster drape at the point ``pt`` (an RGB drape: its bands as text)."""
        rasters: dict[str, tuple[float, str]] = {}
        for key, d in self.state.drapes.items():
            if d.live or d.layer is None:
                continue
            layer = self.state.rasters[d.layer]
            if d.band is None:  # RGB
                vals = [float(layer.sample(pt, band=b)[0]) for b in range(1, layer.count + 1)]
                rasters[key] = (float("nan"), "RGB " + ", ".join("-" if not np.isfinite(v) else f"{v:.0f}"
                                                                  for v in vals))
                continue
            v = float(layer.sample(pt, band=d.band)[0])
            rasters[key] = (v, describe_value(d.style, v, layer.units if layer.units not in ("class",) else ""))
        return rasters

    def _prediction(self, slope_deg: float, ti: float) -> dict[str, Any]:
        """The model's slip prediction, P(exceed) and gate probabilities at ``slope_deg`` and ``ti``."""
        model = self.state.model
        try:
            n_exp = int(getattr(model, "n_experts", 1))
            ti_arg = np.array([ti]) if n_exp > 1 else None
            slope = np.array([slope_deg])
            mean, std = model.predict_dist(slope, ti_arg)
            q05, q95 = point_interval(model, slope_deg, ti)
            return {"slip_mean_pct": float(mean[0]), "slip_std_pct": float(std[0]),
                    "p_exceed": float(model.prob_exceeds(self.state.slip_limit_pct, slope, ti_arg)[0]),
                    "gates": [float(g) for g in model.gate_probabilities(np.array([ti]) if n_exp > 1
                                                                         else np.array([0.0]))[0]],
                    "slip_q05_pct": q05, "slip_q95_pct": q95}
        except (GisslipError, ValueError) as exc:  # a prediction the model refuses is shown as such
            return {"model_error": str(exc)}

    def _features_at(self, x: float, y: float) -> dict[str, list[dict[str, Any]]]:
        """The features of the shown vector layers under (x, y), else the nearest one within a few cells."""
        st = self.state
        feats: dict[str, list[dict[str, Any]]] = {}
        near = max(2.0, 3 * min(st.grid.cell))
        for name in st.vectors:
            if not st.layer_visibility.get(name, True):
                continue
            frame = self.layers.frame(name)
            if len(frame) == 0:
                continue
            geoms = np.asarray(frame.geometry.values, dtype=object)
            is_poly = np.isin(shapely.get_type_id(geoms), (3, 6))
            hit = np.flatnonzero(is_poly & shapely.contains_xy(geoms, x, y))
            if hit.size == 0:
                d = shapely.distance(geoms, shapely.Point(x, y))
                order = np.argsort(d)
                hit = order[:1][d[order[:1]] <= near] if len(order) else order
            rows = []
            for i in hit[:5]:
                row = frame.iloc[int(i)]
                rows.append({k: row[k] for k in frame.columns if k != "geometry"})
            if rows:
                feats[name] = rows
        return feats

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
            if key == self.state.dtm_name:
                continue
            lines.append(f"**{html.escape(key)}** {html.escape(text)}  ")
        if "slip_mean_pct" in q:
            lines.append(f"**predicted slip** {slip_interval(q)} (90 %), +/- {q['slip_std_pct']:.1f} %  ")
            lines.append(f"**P(slip > {self.state.slip_limit_pct:g} %)** {q['p_exceed']:.2f}  ")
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
        st = self.state
        for name, rows in q["features"].items():
            layer = st.vectors[name]
            idc = layer.id_column
            if not idc or not rows or idc not in rows[0]:
                continue
            types = set(layer.data.geometry.geom_type.dropna().unique())
            if not types & {"Polygon", "MultiPolygon"}:
                continue
            for tname, table in st.tables.items():
                if idc not in table.data.columns:
                    continue
                fid = rows[0][idc]
                series = table.data[table.data[idc] == fid]
                if len(series) == 0:
                    continue
                from .plots import footprint_fit_image

                st.gui.plot.visible = True
                img, kind = footprint_fit_image(rows[0], series, lat_deg=q["lat"], elevation_m=q["elevation_m"])
                st.gui.plot.image = img
                st.gui.plot.label = f"{name} {fid}: TI fit ({kind})"
                q["plot"] = {"layer": name, "id": fid, "table": tname, "kind": kind, "shape": img.shape}
                return
        st.gui.plot.visible = False


def short_text(v: Any) -> str:
    """A value as at most 24 characters of panel text."""
    if isinstance(v, float):
        return f"{v:.3g}"
    s = str(v)
    return s if len(s) <= 24 else s[:21] + "..."

