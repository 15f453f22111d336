"""Vector layers, their legends and the overlay (a part of :class:`gisslip.viewer.Viewer`):
points, lines and draped polygons by geometry type, labels, the scale bar and north arrow,
vertical exaggeration, the legends of the panel and the fixed panel of the standalone HTML.
"""

from __future__ import annotations

import html
import math
from typing import Any

import numpy as np

from gisslip.query import INTERVAL_LEGEND

from .core import ViewerCore
from .drape import legend_html, units_of
from .glb import ColouredMesh, rgba8_to_linear16
from .terrain_view import LIVE_PEXC, pexc_style
from .timeline import in_sol_range
from .vectors import VectorGeometry, label_points, vector_geometry

__all__ = ["LayersLegends"]


class LayersLegends(ViewerCore):
    """Vector layers, labels, overlay, exaggeration and legends (a Viewer part)."""

    def _layer_frame(self, name: str) -> Any:
        return in_sol_range(self.vectors[name].data, self.sol_from, self.sol)

    def _draw_vector(self, name: str) -> None:
        layer = self.vectors[name]
        scene = self.scene_api
        frame = self._layer_frame(name)
        geom: VectorGeometry = vector_geometry(frame, layer.style, self.surface, layer.valid_range)
        e = (1.0, 1.0, self.exaggeration)
        prefix = f"/layers/{name}"
        for part in ("points", "lines", "fill"):
            old = self.nodes.pop(f"{name}:{part}", None)
            if old is not None:
                old.remove()
        if len(geom.tri_vertices):
            n = len(geom.tri_vertices)
            mesh = ColouredMesh(geom.tri_vertices, np.arange(n, dtype=np.uint32).reshape(-1, 3))
            col = rgba8_to_linear16(geom.tri_colors)
            self._vector_meshes[name] = (mesh, col)
            self.nodes[f"{name}:fill"] = scene.add_glb(f"{prefix}/fill", mesh.glb(col, self.layer_opacities[name]),
                                                       scale=e, cast_shadow=False, receive_shadow=False)
        if len(geom.segments):
            self.nodes[f"{name}:lines"] = scene.add_line_segments(
                f"{prefix}/lines", geom.segments, geom.segment_colors, thickness=float(layer.style.line_width),
                thickness_units="screen", scale=e)
        if len(geom.points):
            self.nodes[f"{name}:points"] = scene.add_point_cloud(
                f"{prefix}/points", geom.points, geom.point_colors, point_size=float(geom.point_size),
                point_shape="circle", precision="float32", scale=e)
        self._draw_labels(name, frame)
        self.timings[f"layer_{name}_features"] = float(len(frame))

    def _draw_labels(self, name: str, frame: Any) -> None:
        for key in [k for k in self.nodes if k.startswith(f"{name}:label")]:
            self.nodes.pop(key).remove()
            self._label_xyz.pop(key, None)
        for i, (text, x, y) in enumerate(label_points(frame)):
            lx, ly = self.grid.to_local(x, y)
            z = float(self.surface.drape_z(np.array([x]), np.array([y]), 3.0)[0]) * self.exaggeration
            self.nodes[f"{name}:label{i}"] = self.scene_api.add_label(
                f"/layers/{name}/label{i}", text, position=(float(lx), float(ly), z), font_screen_scale=0.9,
                anchor="bottom-center")
            self._label_xyz[f"{name}:label{i}"] = (float(lx), float(ly), z / self.exaggeration)

    def _draw_overlay(self) -> None:
        """North arrow and scale bar at the south-west corner, above the terrain."""
        scene = self.scene_api
        xmin, ymin, xmax, ymax = self.grid.extent
        width = xmax - xmin
        target = width / 5
        mag = 10 ** math.floor(math.log10(max(target, 1e-6)))
        bar = max(m * mag for m in (1, 2, 5) if m * mag <= target) if target >= mag else mag
        self.scale_bar_m = float(bar)
        zmax = self.grid.z_range[1]
        self._overlay_z = zmax + 1.0
        x0, y0 = xmin + 0.05 * width, ymin + 0.06 * (ymax - ymin)
        tick = 0.02 * width
        seg = np.array([[[x0, y0, 0], [x0 + bar, y0, 0]], [[x0, y0 - tick, 0], [x0, y0 + tick, 0]],
                        [[x0 + bar, y0 - tick, 0], [x0 + bar, y0 + tick, 0]],
                        [[x0 + bar / 2, y0 - tick / 2, 0], [x0 + bar / 2, y0 + tick / 2, 0]]], np.float32)
        ax, ay, alen = x0, y0 + 0.08 * (ymax - ymin), 0.1 * (ymax - ymin)
        arrow = np.array([[[ax, ay, 0], [ax, ay + alen, 0]],
                          [[ax, ay + alen, 0], [ax - alen * 0.25, ay + alen * 0.7, 0]],
                          [[ax, ay + alen, 0], [ax + alen * 0.25, ay + alen * 0.7, 0]]], np.float32)
        frame = scene.add_frame("/overlay", show_axes=False, position=(0, 0, self._overlay_z * self.exaggeration))
        self.nodes["overlay"] = frame
        white = np.full(seg.shape, 255, np.uint8)
        self.nodes["overlay:scale"] = scene.add_line_segments("/overlay/scale", seg, white, thickness=4.0,
                                                              thickness_units="screen")
        self.nodes["overlay:north"] = scene.add_line_segments(
            "/overlay/north", arrow, np.full(arrow.shape, 255, np.uint8), thickness=4.0, thickness_units="screen")
        unit = f"{bar:g} m" if bar < 1000 else f"{bar / 1000:g} km"
        self.nodes["overlay:scale_label"] = scene.add_label(
            "/overlay/scale_label", unit, position=(x0 + bar / 2, y0 + 2 * tick, 0), font_screen_scale=1.0,
            anchor="bottom-center")
        self.nodes["overlay:north_label"] = scene.add_label(
            "/overlay/north_label", "N", position=(ax, ay + alen * 1.15, 0), font_screen_scale=1.2,
            anchor="bottom-center")

    def _overlay_visible(self, visible: bool) -> None:
        node = self.nodes.get("overlay")
        if node is not None:
            node.visible = visible

    def _apply_exaggeration(self) -> None:
        e = float(self.exaggeration)
        for key, node in list(self.nodes.items()):
            if key == "terrain" or key.endswith((":points", ":lines", ":fill")) or key.startswith("path:") \
                    or key == "click:marker":
                node.scale = (1.0, 1.0, e)
            elif ":label" in key:
                lx, ly, z = self._label_xyz[key]
                node.position = (lx, ly, z * e)
        for node in list(self.tile_nodes.values()):
            node.scale = (1.0, 1.0, e)
        if "overlay" in self.nodes:
            self.nodes["overlay"].position = (0.0, 0.0, self._overlay_z * e)

    # ------------------------------------------------------------------ GUI

    def _legend(self) -> str:
        parts = []
        for key in (self.drape_key, self.base_key):
            d = self.drapes.get(key)
            if d is None:
                continue
            layer = self.rasters.get(d.layer) if d.layer else None
            layer_units = layer.band_units(d.band or 1) if layer is not None else ""
            units = units_of(d.style, layer_units if layer_units not in ("1", "index", "bitmask") else "")
            style = pexc_style(self.slip_limit_pct) if key == LIVE_PEXC else d.style  # this session's limit
            parts.append(legend_html(style, d.valid_range, title=f"{style.label if style else key}", units=units))
        if not parts:
            parts.append("<div style='font-size:0.8em'>relief shading only</div>")
        if self.model is not None:  # what a click's readout shows, 12% [5, 24]
            parts.append(f"<div style='font-size:0.8em'>{INTERVAL_LEGEND}</div>")
        return "<hr style='margin:2px 0'>".join(parts)

    def _vector_legends(self) -> str:
        out = []
        for name, layer in self.vectors.items():
            st = layer.style
            if st.attribute and st.attribute in layer.data.columns:
                out.append(legend_html(st, layer.valid_range, title=f"{name}: {st.label}",
                                       units=units_of(st, layer.units)))
            else:
                out.append(legend_html(st.replace(colormap=None, categories=()), title=f"{name}: {st.label}"))
        return "".join(out)

    def _update_legend(self) -> None:
        if hasattr(self.gui, "legend"):
            self.gui.legend.content = self._legend()


    def set_layer_visible(self, name: str, visible: bool) -> None:
        self.layer_visibility[name] = visible
        node = self.nodes.get(f"layer:{name}")
        if node is not None:
            node.visible = visible

    def set_layer_opacity(self, name: str, opacity: float) -> None:
        self.layer_opacities[name] = opacity
        entry = self._vector_meshes.get(name)
        node = self.nodes.get(f"{name}:fill")
        if entry is not None and node is not None:
            mesh, col = entry
            node.glb_data = mesh.glb(col, opacity)


    def static_panel_html(self) -> str:
        """The legend and the layer list as a fixed HTML panel (the standalone file has no GUI)."""
        rows = []
        for name, layer in self.vectors.items():
            shown = self.layer_visibility.get(name, True)
            n = len(self._layer_frame(name))
            rows.append(f"<li style='{'' if shown else 'color:#999;text-decoration:line-through'}'>"
                        f"{html.escape(name)}: {html.escape(layer.style.label)} ({n} features"
                        f"{'' if shown else ', hidden'})</li>")
        sols = (f"<div>sols {self.sol_from} to {self.sol}</div>" if self.sol_range is not None else "")
        return (f"<div id='gisslip-panel' style='position:fixed;top:8px;right:8px;width:280px;max-height:90vh;"
                f"overflow:auto;background:rgba(255,255,255,0.92);color:#111;font:13px sans-serif;padding:8px;"
                f"border-radius:6px;z-index:1000'><div style='font-weight:bold'>{html.escape(self.scene.name)}</div>"
                f"<div style='margin:4px 0'><b>Terrain drape</b></div>{self._legend()}"
                f"<div style='margin:6px 0 2px'><b>Layers</b></div><ul style='margin:0;padding-left:1.2em'>"
                f"{''.join(rows)}</ul>{sols}<div style='margin-top:4px'>{self._vector_legends()}</div>"
                f"<div style='color:#666;margin-top:4px'>DTM {html.escape(self.dtm_name)}; "
                f"{html.escape(self._mesh_info())}</div></div>")

    # ------------------------------------------------------------------ camera
    #: Vertical field of view of the map view, degrees: narrow, so the perspective camera
    #: looking straight down is close to an orthographic map (little relief displacement).
    MAP_FOV_DEG = 12.0
