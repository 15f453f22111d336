"""The viewer's panel (a part of :class:`gisslip.viewer.Viewer`): every folder of controls, each
wired to the part that acts on it. Built once per session: for the shared GUI on
``server.gui``, for a browser of its own on ``client.gui`` (callbacks bound to its session).
"""

from __future__ import annotations

import html
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from .drape import GREY_BASE, NONE_DRAPE
from .paths import PATH_FORMATS
from .planner import CLICK_MODES, PATH_DOWNLOAD_FORMATS

if TYPE_CHECKING:
    from gisslip.layer_vector import VectorLayer

    from .camera import Camera
    from .drape import Drape
    from .follow import FollowRun
    from .layers_view import LayersView
    from .legends import Legends
    from .model_view import ModelView
    from .planner import PlannerTools
    from .session import Gui, SessionBinding
    from .terrain_view import TerrainView

__all__ = ["Panel"]


class PanelState(Protocol):
    """What the panel reads of the viewer's state (it sets ``click_mode``)."""

    binding: SessionBinding
    click_mode: str
    drape_key: str
    drapes: dict[str, Drape]
    gui: Gui
    model_name: str | None
    models: dict[str, Any]
    notes: list[str]
    server: Any
    slip_limit_pct: float
    sol_range: tuple[int, int] | None
    ti_name: str | None
    ti_names: list[str]
    vectors: dict[str, VectorLayer]

    def set_and_run(self, attr: str, value: Any, then: Callable[[], Any]) -> None: ...


class Panel:
    """The panel's folders (a part of the viewer).

    Given the viewer's state and the parts its controls act on; ``download_html(client)`` sends
    the standalone page to the browser that asked (the viewer's, as it needs the server).
    """

    def __init__(self, state: PanelState, *, camera: Camera, terrain: TerrainView, models: ModelView,
                 layers: LayersView,
                 legends: Legends, planner: PlannerTools, follow: FollowRun,
                 download_html: Callable[[Any], None]) -> None:
        self.state, self.camera, self.terrain, self.models, self.layers = state, camera, terrain, models, layers
        self.legends, self.planner, self.follow, self.download_html = legends, planner, follow, download_html

    def build(self) -> None:
        """The current session's panel: on its browser's GUI (callbacks bound to it), or the shared one."""
        st = self.state
        session = st.binding.current()
        gui = st.binding.gui_api(session) if session.client is not None else st.server.gui
        self.follow.build_run_gui(gui)
        self._view_folder(gui)
        self._drape_folder(gui)
        self._layers_folder(gui)
        self._model_folder(gui)
        self._click_folder(gui)
        self._planner_folders(gui)
        self._export_folder(gui)
        if st.notes:
            st.gui.notes = gui.add_markdown("\n".join(f"- {html.escape(n)}" for n in st.notes))

    def _view_folder(self, gui: Any) -> None:
        st, g = self.state, self.state.gui
        with gui.add_folder("View"):
            g.view = gui.add_button_group("Camera", ("3D view", "Map view"))
            g.view.on_click(lambda ev: self.camera.set_view("map" if ev.target.value == "Map view" else "3d",
                                                            ev.client))
            g.exaggeration = gui.add_slider("Vertical exaggeration", 1.0, 10.0, 0.5, 1.0)
            g.exaggeration.on_update(lambda _: st.set_and_run("exaggeration", float(g.exaggeration.value),
                                                              self.layers.apply_exaggeration))
            g.shading = gui.add_checkbox("Relief shading", True)
            g.shading.on_update(lambda _: st.set_and_run("shading", bool(g.shading.value), self.terrain.recolour))
            g.mesh_info = gui.add_markdown(self.legends.mesh_info())

    def _drape_folder(self, gui: Any) -> None:
        st, g = self.state, self.state.gui
        recolour = self.terrain.recolour
        with gui.add_folder("Terrain drape"):
            g.drape = gui.add_dropdown("Active raster", [NONE_DRAPE, *st.drapes], initial_value=st.drape_key)
            g.drape.on_update(lambda _: st.set_and_run("drape_key", g.drape.value, recolour))
            g.drape_opacity = gui.add_slider("Drape opacity", 0.0, 1.0, 0.05, 1.0)
            g.drape_opacity.on_update(lambda _: st.set_and_run("drape_opacity", float(g.drape_opacity.value),
                                                               recolour))
            g.base = gui.add_dropdown("Under the drape", [GREY_BASE, *[k for k, d in st.drapes.items() if not d.live]],
                                      initial_value=GREY_BASE)
            g.base.on_update(lambda _: st.set_and_run("base_key", g.base.value, recolour))
            g.legend = gui.add_html(self.legends.legend())

    def _layers_folder(self, gui: Any) -> None:
        g, layers = self.state.gui, self.layers
        with gui.add_folder("Layers"):
            g.layer_visible = {}
            g.layer_opacity = {}
            for name, layer in self.state.vectors.items():
                cb = gui.add_checkbox(f"{name}", True, hint=layer.style.label)
                cb.on_update(lambda ev, n=name: layers.set_layer_visible(n, bool(ev.target.value)))
                g.layer_visible[name] = cb
                types = set(layer.data.geometry.geom_type.dropna().unique()) if len(layer.data) else set()
                if types & {"Polygon", "MultiPolygon"}:
                    sl = gui.add_slider(f"{name} opacity", 0.0, 1.0, 0.05, float(layer.style.opacity))
                    sl.on_update(lambda ev, n=name: layers.set_layer_opacity(n, float(ev.target.value)))
                    g.layer_opacity[name] = sl
            g.layer_legends = gui.add_html(self.legends.vector_legends())

    def _model_folder(self, gui: Any) -> None:
        st, g, models = self.state, self.state.gui, self.models
        with gui.add_folder("Model"):
            if st.models:
                g.model = gui.add_dropdown("Slip model", list(st.models), initial_value=st.model_name)
                g.model.on_update(lambda _: models.set_model(g.model.value))
                if st.ti_names:
                    g.ti_source = gui.add_dropdown("TI for the gate", st.ti_names,
                                                   initial_value=st.ti_name or st.ti_names[0])
                    g.ti_source.on_update(lambda _: models.set_model(ti_name=g.ti_source.value))
            g.slip_limit = gui.add_slider("Slip limit (%)", 0.0, 100.0, 1.0, float(st.slip_limit_pct))
            g.slip_limit.on_update(lambda _: models.set_slip_limit(float(g.slip_limit.value)))
            g.worst_heading = gui.add_checkbox("Worst heading", True, hint="slope straight up the gradient")
            g.heading = gui.add_slider("Heading (deg from N)", 0, 359, 1, 0, disabled=True)
            g.worst_heading.on_update(lambda _: models.heading_changed())
            g.heading.on_update(lambda _: models.heading_changed())
            self._sol_sliders(gui)
            g.model_info = gui.add_markdown(self.legends.model_info())

    def _sol_sliders(self, gui: Any) -> None:
        """The sol range's two sliders (none when no layer has a sol column)."""
        st, g, layers = self.state, self.state.gui, self.layers
        if st.sol_range is None:
            g.sol = g.sol_from = None
            return
        lo, hi = st.sol_range
        g.sol_from = gui.add_slider("From sol", lo, max(hi, lo + 1), 1, lo)
        g.sol_from.on_update(lambda _: layers.set_sol_range(int(g.sol_from.value), None))
        g.sol = gui.add_slider("To sol", lo, max(hi, lo + 1), 1, hi)
        g.sol.on_update(lambda _: layers.set_sol(int(g.sol.value)))

    def _click_folder(self, gui: Any) -> None:
        st, g = self.state, self.state.gui
        with gui.add_folder("Click"):
            g.click_mode = gui.add_dropdown("Click does", CLICK_MODES, initial_value="Query")
            g.click_mode.on_update(lambda _: setattr(st, "click_mode", g.click_mode.value))
            g.info = gui.add_markdown("Click the terrain for the values under it.")
            g.plot = gui.add_image(np.full((8, 8, 3), 255, np.uint8), label="Footprint TI fit", visible=False)

    def _planner_folders(self, gui: Any) -> None:
        g, planner = self.state.gui, self.planner
        with gui.add_folder("Measure", expand_by_default=False):
            g.measure = gui.add_markdown("Set *Click does* to *Measure* and click points on the terrain.")
            g.profile = gui.add_image(np.full((8, 8, 3), 255, np.uint8), label="Profile", visible=False)
            g.clear_measure = gui.add_button("Clear measure")
            g.clear_measure.on_click(lambda _: planner.clear_measure())
        with gui.add_folder("Path", expand_by_default=False):
            g.upload = gui.add_upload_button("Load a path", hint=f"{', '.join(PATH_FORMATS)}; any Mars CRS")
            g.upload.on_upload(planner.on_upload)
            g.route_button = gui.add_button("Route risk of the path")
            g.route_button.on_click(lambda _: planner.route_summary())
            g.clear_path = gui.add_button("Clear path")
            g.clear_path.on_click(lambda _: planner.clear_path())
            g.path_format = gui.add_dropdown("Download as", PATH_DOWNLOAD_FORMATS, initial_value="GeoJSON")
            g.download_path = gui.add_button("Download the path")
            g.download_path.on_click(lambda ev: planner.download_path(ev.client, g.path_format.value))
            g.route = gui.add_markdown("Switch *Click does* to *Add waypoint* and click the terrain to draw a path, "
                                       "or load one.")
        with gui.add_folder("Least-risk path", expand_by_default=False):
            g.plan_button = gui.add_button("Plan least-risk path")
            g.plan_button.on_click(lambda _: planner.least_risk())
            g.use_plan = gui.add_button("Use it as the path")
            g.use_plan.on_click(lambda _: planner.use_least_risk())
            g.plan = gui.add_markdown("Pick a start and a goal (*Click does*), then press *Plan least-risk path*.")

    def _export_folder(self, gui: Any) -> None:
        g = self.state.gui
        with gui.add_folder("Export", expand_by_default=False):
            # the file goes to the browser that asked, as a download: no client names a server path
            g.save = gui.add_button("Download standalone HTML")
            g.save.on_click(lambda ev: self.download_html(ev.client))
            g.save_info = gui.add_markdown("")
