"""The viewer's panel (a part of :class:`gisslip.viewer.Viewer`): every folder of controls, each
wired to the part that acts on it. Built once per session: for the shared GUI on
``server.gui``, for a browser of its own on ``client.gui`` (callbacks bound to its session).
"""

from __future__ import annotations

import html
from typing import Any

import numpy as np

from .core import GREY_BASE, NONE_DRAPE, ViewerCore
from .paths import PATH_FORMATS
from .planner import CLICK_MODES, PATH_DOWNLOAD_FORMATS

__all__ = ["Panel"]


class Panel(ViewerCore):
    """The panel's folders (a Viewer part)."""

    def _build_gui(self) -> None:
        session = self._binding.current()
        gui = self._binding.gui_api(session) if session.client is not None else self.server.gui
        g = self.gui
        self._build_run_gui(gui)
        with gui.add_folder("View"):
            g.view = gui.add_button_group("Camera", ("3D view", "Map view"))
            g.view.on_click(lambda ev: self.set_view("map" if ev.target.value == "Map view" else "3d", ev.client))
            g.exaggeration = gui.add_slider("Vertical exaggeration", 1.0, 10.0, 0.5, 1.0)
            g.exaggeration.on_update(lambda _: self.set_and_run("exaggeration", float(g.exaggeration.value),
                                                         self._apply_exaggeration))
            g.shading = gui.add_checkbox("Relief shading", True)
            g.shading.on_update(lambda _: self.set_and_run("shading", bool(g.shading.value), self.recolour))
            g.mesh_info = gui.add_markdown(self._mesh_info())
        with gui.add_folder("Terrain drape"):
            options = [NONE_DRAPE, *self.drapes]
            g.drape = gui.add_dropdown("Active raster", options, initial_value=self.drape_key)
            g.drape.on_update(lambda _: self.set_and_run("drape_key", g.drape.value, self.recolour))
            g.drape_opacity = gui.add_slider("Drape opacity", 0.0, 1.0, 0.05, 1.0)
            g.drape_opacity.on_update(lambda _: self.set_and_run("drape_opacity", float(g.drape_opacity.value),
                                                          self.recolour))
            g.base = gui.add_dropdown("Under the drape", [GREY_BASE, *[k for k, d in self.drapes.items()
                                                                      if not d.live]],
                                      initial_value=GREY_BASE)
            g.base.on_update(lambda _: self.set_and_run("base_key", g.base.value, self.recolour))
            g.legend = gui.add_html(self._legend())
        with gui.add_folder("Layers"):
            g.layer_visible = {}
            g.layer_opacity = {}
            for name, layer in self.vectors.items():
                cb = gui.add_checkbox(f"{name}", True, hint=layer.style.label)
                cb.on_update(lambda ev, n=name: self.set_layer_visible(n, bool(ev.target.value)))
                g.layer_visible[name] = cb
                types = set(layer.data.geometry.geom_type.dropna().unique()) if len(layer.data) else set()
                if types & {"Polygon", "MultiPolygon"}:
                    sl = gui.add_slider(f"{name} opacity", 0.0, 1.0, 0.05, float(layer.style.opacity))
                    sl.on_update(lambda ev, n=name: self.set_layer_opacity(n, float(ev.target.value)))
                    g.layer_opacity[name] = sl
            g.layer_legends = gui.add_html(self._vector_legends())
        with gui.add_folder("Model"):
            if self.models:
                g.model = gui.add_dropdown("Slip model", list(self.models), initial_value=self.model_name)
                g.model.on_update(lambda _: self.set_model(g.model.value))
                if self.ti_names:
                    g.ti_source = gui.add_dropdown("TI for the gate", self.ti_names,
                                                   initial_value=self.ti_name or self.ti_names[0])
                    g.ti_source.on_update(lambda _: self.set_model(ti_name=g.ti_source.value))
            g.slip_limit = gui.add_slider("Slip limit (%)", 0.0, 100.0, 1.0, float(self.slip_limit_pct))
            g.slip_limit.on_update(lambda _: self.set_slip_limit(float(g.slip_limit.value)))
            g.worst_heading = gui.add_checkbox("Worst heading", True, hint="slope straight up the gradient")
            g.heading = gui.add_slider("Heading (deg from N)", 0, 359, 1, 0, disabled=True)
            g.worst_heading.on_update(lambda _: self._heading_changed())
            g.heading.on_update(lambda _: self._heading_changed())
            if self.sol_range is not None:
                lo, hi = self.sol_range
                g.sol_from = gui.add_slider("From sol", lo, max(hi, lo + 1), 1, lo)
                g.sol_from.on_update(lambda _: self.set_sol_range(int(g.sol_from.value), None))
                g.sol = gui.add_slider("To sol", lo, max(hi, lo + 1), 1, hi)
                g.sol.on_update(lambda _: self.set_sol(int(g.sol.value)))
            else:
                g.sol = g.sol_from = None
            g.model_info = gui.add_markdown(self._model_info())
        with gui.add_folder("Click"):
            g.click_mode = gui.add_dropdown("Click does", CLICK_MODES, initial_value="Query")
            g.click_mode.on_update(lambda _: setattr(self, "click_mode", g.click_mode.value))
            g.info = gui.add_markdown("Click the terrain for the values under it.")
            g.plot = gui.add_image(np.full((8, 8, 3), 255, np.uint8), label="Footprint TI fit", visible=False)
        self._build_planner_gui(gui)
        with gui.add_folder("Export", expand_by_default=False):
            # the file goes to the browser that asked, as a download: no client names a server path
            g.save = gui.add_button("Download standalone HTML")
            g.save.on_click(lambda ev: self._download_html(ev.client))
            g.save_info = gui.add_markdown("")
        if self.notes:
            g.notes = gui.add_markdown("\n".join(f"- {html.escape(n)}" for n in self.notes))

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


