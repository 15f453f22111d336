"""What the panel says about the terrain (a part of the viewer): the drape's legend, the vector
layers' legends, the terrain's mesh and the slip model in a line each.

Given the viewer's state only; every part that changes what is shown asks it for the texts
(:meth:`Legends.update` puts the drape legend in the current session's panel).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from gisslip.query import INTERVAL_LEGEND

from .drape import LIVE_PEXC, TI_UNITS, legend_html, pexc_style, units_of

if TYPE_CHECKING:
    from gisslip.layer_raster import RasterLayer
    from gisslip.layer_vector import VectorLayer

    from .drape import Drape
    from .risk import LiveRisk
    from .session import Gui
    from .terrain import TerrainGrid
    from .tiles import TilePyramid

__all__ = ["Legends"]


class LegendsState(Protocol):
    """What the legends reads of the viewer's state."""

    base_key: str
    drape_key: str
    drapes: dict[str, Drape]
    faces: np.ndarray
    gui: Gui
    live: LiveRisk | None
    lod: bool
    model: Any
    model_name: str | None
    rasters: dict[str, RasterLayer]
    slip_limit_pct: float
    ti_name: str | None
    triangle_budget: int
    vectors: dict[str, VectorLayer]

    @property
    def grid(self) -> TerrainGrid: ...

    @property
    def pyramid(self) -> TilePyramid: ...


class Legends:
    """The legends and the info lines of the panel (and of the standalone page's fixed panel)."""

    def __init__(self, state: LegendsState) -> None:
        self.state = state

    def legend(self) -> str:
        """HTML legend of the current session's drape and the raster under it."""
        st = self.state
        parts = []
        for key in (st.drape_key, st.base_key):
            d = st.drapes.get(key)
            if d is None:
                continue
            layer = st.rasters.get(d.layer) if d.layer else None
            layer_units = layer.band_units(d.band or 1) if layer is not None else ""
            units = units_of(d.style, layer_units if layer_units not in ("1", "index", "bitmask") else "")
            style = pexc_style(st.slip_limit_pct) if key == LIVE_PEXC else d.style  # this session's limit
            parts.append(legend_html(style, d.valid_range, title=f"{style.label if style else key}", units=units))
        if not parts:
            parts.append("<div style='font-size:0.8em'>relief shading only</div>")
        if st.model is not None:  # what a click's readout shows, 12% [5, 24]
            parts.append(f"<div style='font-size:0.8em'>{INTERVAL_LEGEND}</div>")
        return "<hr style='margin:2px 0'>".join(parts)

    def vector_legends(self) -> str:
        """HTML legends of every vector layer (by attribute, or its one colour)."""
        out = []
        for name, layer in self.state.vectors.items():
            st = layer.style
            if st.attribute and st.attribute in layer.data.columns:
                out.append(legend_html(st, layer.valid_range, title=f"{name}: {st.label}",
                                       units=units_of(st, layer.units)))
            else:
                out.append(legend_html(st.replace(colormap=None, categories=()), title=f"{name}: {st.label}"))
        return "".join(out)

    def update(self) -> None:
        """The current session's panel legend, when it has one, set to :meth:`legend`."""
        if hasattr(self.state.gui, "legend"):
            self.state.gui.legend.content = self.legend()

    def mesh_info(self) -> str:
        """One line on the terrain: the mesh and its decimation, or the pyramid's levels."""
        st = self.state
        g = st.grid
        dx, dy = g.cell
        if st.lod:
            p = st.pyramid
            return (f"Terrain by level of detail: DTM {g.source_shape[1]} x {g.source_shape[0]} at "
                    f"{p.res:.2g} m, {p.levels + 1} levels of {p.tile}-cell tiles "
                    f"(coarsest {p.cell_m(p.levels):.3g} m), "
                    f"full resolution near the camera.")
        return (f"Terrain: {g.shape[1]} x {g.shape[0]} vertices, {len(st.faces):,} triangles "
                f"(budget {st.triangle_budget:,}; DTM {g.source_shape[1]} x {g.source_shape[0]}, "
                f"step {g.step}, {dx:.2g} m cells).")

    def model_info(self) -> str:
        """One line on the slip model: experts, training ranges, the TI feeding its gate."""
        st = self.state
        if st.model is None:
            return "No slip model loaded."
        cf = st.model.closed_form()
        thr = getattr(st.model, "ti_threshold_", float("nan"))
        txt = f"Model `{st.model_name}`: {cf.n_experts} expert(s), degree {cf.degree}"
        if thr is not None and np.isfinite(thr):
            txt += f", TI threshold {thr:.0f} {TI_UNITS}"
        if cf.ti_range is not None:
            txt += f"; trained on TI {cf.ti_range[0]:.0f}-{cf.ti_range[1]:.0f}, gate fed `{st.ti_name}`"
        txt += f"; slopes {cf.slope_range_deg[0]:.0f} to {cf.slope_range_deg[1]:.0f} deg"
        if st.live is None:
            txt += ". Live risk drapes unavailable (see notes)."
        return txt + "."
