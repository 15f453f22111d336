"""Vector layers and the overlay (a part of :class:`gisslip.viewer.Viewer`): points, lines and
draped polygons by geometry type, in the session's sol range (``timeline``), labels, the scale
bar and north arrow, vertical exaggeration and the fixed panel of the standalone HTML.
"""

from __future__ import annotations

import html
import math
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from .glb import ColouredMesh, rgba8_to_linear16
from .timeline import TIME_COLUMN, in_sol_range
from .vectors import VectorGeometry, label_points, vector_geometry

if TYPE_CHECKING:
    from gisslip.layer_vector import VectorLayer

    from .legends import Legends
    from .session import Latest
    from .surface import DtmSurface
    from .terrain import TerrainGrid
    from .tile_cache import TileKey

__all__ = ["LayersView"]


class LayersViewState(Protocol):
    """What the layers part reads of the viewer's state (it sets ``overlay_z``, ``scale_bar_m``, ``sol``,
    ``sol_from``)."""

    dtm_name: str
    exaggeration: float
    label_xyz: dict[str, tuple[float, float, float]]
    latest: Latest
    layer_opacities: dict[str, float]
    layer_visibility: dict[str, bool]
    nodes: dict[str, Any]
    overlay_z: float
    scale_bar_m: float
    scene: Any
    sol: int | None
    sol_from: int | None
    sol_range: tuple[int, int] | None
    tile_nodes: dict[TileKey, Any]
    timings: dict[str, float]
    vector_meshes: dict[str, tuple[ColouredMesh, np.ndarray]]
    vectors: dict[str, VectorLayer]

    @property
    def grid(self) -> TerrainGrid: ...

    @property
    def scene_api(self) -> Any: ...

    @property
    def surface(self) -> TerrainGrid | DtmSurface: ...


class LayersView:
    """Vector layers in the sol range, labels, overlay and exaggeration (a part of the viewer).

    Given the viewer's state and the panel's texts (:class:`~gisslip.viewer.legends.Legends`,
    for the standalone page's fixed panel); draws in the current session's scene.
    """

    def __init__(self, state: LayersViewState, legends: Legends) -> None:
        self.state, self.legends = state, legends

    def frame(self, name: str) -> Any:
        """The features of vector layer ``name`` in the current session's sol range."""
        st = self.state
        return in_sol_range(st.vectors[name].data, st.sol_from, st.sol)

    def add_layers(self) -> None:
        """Every vector layer drawn in the current session's scene, each under a frame that shows
        or hides it."""
        st = self.state
        for name, layer in st.vectors.items():
            self.add_layer_frame(name, layer)
            self.draw_vector(name)

    def add_layer_frame(self, name: str, layer: Any) -> None:
        """The scene frame of vector layer ``name`` (its visibility and opacity kept, else the style's)."""
        st = self.state
        st.layer_visibility.setdefault(name, True)
        st.layer_opacities.setdefault(name, float(layer.style.opacity))
        st.nodes[f"layer:{name}"] = st.scene_api.add_frame(f"/layers/{name}", show_axes=False,
                                                           visible=st.layer_visibility[name])

    def set_sol(self, sol: int) -> None:
        """Show the features of layers with a ``sol`` column up to ``sol`` (from the range's start)."""
        self.set_sol_range(None, sol)

    def set_sol_range(self, lo: int | None, hi: int | None) -> None:
        """Show features of layers with a sol column whose sol is within [lo, hi]."""
        st = self.state
        if lo is not None:
            st.sol_from = int(lo)
        if hi is not None:
            st.sol = int(hi)

        def job() -> None:
            for name, layer in st.vectors.items():
                if TIME_COLUMN in layer.data.columns:
                    self.draw_vector(name)

        st.latest("sol", job)

    def draw_vector(self, name: str) -> None:
        """Vector layer ``name`` drawn again in the current session (its features in the sol range)."""
        st = self.state
        layer = st.vectors[name]
        scene = st.scene_api
        frame = self.frame(name)
        geom: VectorGeometry = vector_geometry(frame, layer.style, st.surface, layer.valid_range)
        e = (1.0, 1.0, st.exaggeration)
        prefix = f"/layers/{name}"
        for part in ("points", "lines", "fill"):
            old = st.nodes.pop(f"{name}:{part}", None)
            if old is not None:
                old.remove()
        if len(geom.tri_vertices):
            n = len(geom.tri_vertices)
            mesh = ColouredMesh(geom.tri_vertices, np.arange(n, dtype=np.uint32).reshape(-1, 3))
            col = rgba8_to_linear16(geom.tri_colors)
            st.vector_meshes[name] = (mesh, col)
            st.nodes[f"{name}:fill"] = scene.add_glb(f"{prefix}/fill", mesh.glb(col, st.layer_opacities[name]),
                                                       scale=e, cast_shadow=False, receive_shadow=False)
        if len(geom.segments):
            st.nodes[f"{name}:lines"] = scene.add_line_segments(
                f"{prefix}/lines", geom.segments, geom.segment_colors, thickness=float(layer.style.line_width),
                thickness_units="screen", scale=e)
        if len(geom.points):
            st.nodes[f"{name}:points"] = scene.add_point_cloud(
                f"{prefix}/points", geom.points, geom.point_colors, point_size=float(geom.point_size),
                point_shape="circle", precision="float32", scale=e)
        self._draw_labels(name, frame)
        st.timings[f"layer_{name}_features"] = float(len(frame))

    def _draw_labels(self, name: str, frame: Any) -> None:
        st = self.state
        for key in [k for k in st.nodes if k.startswith(f"{name}:label")]:
            st.nodes.pop(key).remove()
            st.label_xyz.pop(key, None)
        for i, (text, x, y) in enumerate(label_points(frame)):
            lx, ly = st.grid.to_local(x, y)
            z = float(st.surface.drape_z(np.array([x]), np.array([y]), 3.0)[0]) * st.exaggeration
            st.nodes[f"{name}:label{i}"] = st.scene_api.add_label(
                f"/layers/{name}/label{i}", text, position=(float(lx), float(ly), z), font_screen_scale=0.9,
                anchor="bottom-center")
            st.label_xyz[f"{name}:label{i}"] = (float(lx), float(ly), z / st.exaggeration)

    def draw_overlay(self) -> None:
        """North arrow and scale bar at the south-west corner, above the terrain."""
        st = self.state
        scene = st.scene_api
        xmin, ymin, xmax, ymax = st.grid.extent
        width = xmax - xmin
        target = width / 5
        mag = 10 ** math.floor(math.log10(max(target, 1e-6)))
        bar = max(m * mag for m in (1, 2, 5) if m * mag <= target) if target >= mag else mag
        st.scale_bar_m = float(bar)
        zmax = st.grid.z_range[1]
        st.overlay_z = zmax + 1.0
        x0, y0 = xmin + 0.05 * width, ymin + 0.06 * (ymax - ymin)
        tick = 0.02 * width
        seg = np.array([[[x0, y0, 0], [x0 + bar, y0, 0]], [[x0, y0 - tick, 0], [x0, y0 + tick, 0]],
                        [[x0 + bar, y0 - tick, 0], [x0 + bar, y0 + tick, 0]],
                        [[x0 + bar / 2, y0 - tick / 2, 0], [x0 + bar / 2, y0 + tick / 2, 0]]], np.float32)
        ax, ay, alen = x0, y0 + 0.08 * (ymax - ymin), 0.1 * (ymax - ymin)
        arrow = np.array([[[ax, ay, 0], [ax, ay + alen, 0]],
                          [[ax, ay + alen, 0], [ax - alen * 0.25, ay + alen * 0.7, 0]],
                          [[ax, ay + alen, 0], [ax + alen * 0.25, ay + alen * 0.7, 0]]], np.float32)
        frame = scene.add_frame("/overlay", show_axes=False, position=(0, 0, st.overlay_z * st.exaggeration))
        st.nodes["overlay"] = frame
        white = np.full(seg.shape, 255, np.uint8)
        st.nodes["overlay:scale"] = scene.add_line_segments("/overlay/scale", seg, white, thickness=4.0,
                                                              thickness_units="screen")
        st.nodes["overlay:north"] = scene.add_line_segments(
            "/overlay/north", arrow, np.full(arrow.shape, 255, np.uint8), thickness=4.0, thickness_units="screen")
        unit = f"{bar:g} m" if bar < 1000 else f"{bar / 1000:g} km"
        st.nodes["overlay:scale_label"] = scene.add_label(
            "/overlay/scale_label", unit, position=(x0 + bar / 2, y0 + 2 * tick, 0), font_screen_scale=1.0,
            anchor="bottom-center")
        st.nodes["overlay:north_label"] = scene.add_label(
            "/overlay/north_label", "N", position=(ax, ay + alen * 1.15, 0), font_screen_scale=1.2,
            anchor="bottom-center")

    def apply_exaggeration(self) -> None:
        """The current session's nodes scaled (or labels and overlay lifted) to its exaggeration."""
        st = self.state
        e = float(st.exaggeration)
        for key, node in list(st.nodes.items()):
            if key == "terrain" or key.endswith((":points", ":lines", ":fill")) or key.startswith("path:") \
                    or key == "click:marker":
                node.scale = (1.0, 1.0, e)
            elif ":label" in key:
                lx, ly, z = st.label_xyz[key]
                node.position = (lx, ly, z * e)
        for node in list(st.tile_nodes.values()):
            node.scale = (1.0, 1.0, e)
        if "overlay" in st.nodes:
            st.nodes["overlay"].position = (0.0, 0.0, st.overlay_z * e)

    def set_layer_visible(self, name: str, visible: bool) -> None:
        """Show or hide vector layer ``name`` in the current session."""
        self.state.layer_visibility[name] = visible
        node = self.state.nodes.get(f"layer:{name}")
        if node is not None:
            node.visible = visible

    def set_layer_opacity(self, name: str, opacity: float) -> None:
        """The opacity of vector layer ``name``'s polygons in the current session."""
        st = self.state
        st.layer_opacities[name] = opacity
        entry = st.vector_meshes.get(name)
        node = st.nodes.get(f"{name}:fill")
        if entry is not None and node is not None:
            mesh, col = entry
            node.glb_data = mesh.glb(col, opacity)

    def static_panel_html(self) -> str:
        """The legend and the layer list as a fixed HTML panel (the standalone file has no GUI)."""
        st = self.state
        rows = []
        for name, layer in st.vectors.items():
            shown = st.layer_visibility.get(name, True)
            n = len(self.frame(name))
            rows.append(f"<li style='{'' if shown else 'color:#999;text-decoration:line-through'}'>"
                        f"{html.escape(name)}: {html.escape(layer.style.label)} ({n} features"
                        f"{'' if shown else ', hidden'})</li>")
        sols = (f"<div>sols {st.sol_from} to {st.sol}</div>" if st.sol_range is not None else "")
        return (f"<div id='gisslip-panel' style='position:fixed;top:8px;right:8px;width:280px;max-height:90vh;"
                f"overflow:auto;background:rgba(255,255,255,0.92);color:#111;font:13px sans-serif;padding:8px;"
                f"border-radius:6px;z-index:1000'><div style='font-weight:bold'>{html.escape(st.scene.name)}</div>"
                f"<div style='margin:4px 0'><b>Terrain drape</b></div>{self.legends.legend()}"
                f"<div style='margin:6px 0 2px'><b>Layers</b></div><ul style='margin:0;padding-left:1.2em'>"
                f"{''.join(rows)}</ul>{sols}<div style='margin-top:4px'>{self.legends.vector_legends()}</div>"
                f"<div style='color:#666;margin-top:4px'>DTM {html.escape(st.dtm_name)}; "
                f"{html.escape(self.legends.mesh_info())}</div></div>")
