"""The slip model in the viewer (a part of :class:`gisslip.viewer.Viewer`): which model and which
TI raster feed the live risk drapes and the click predictions, the slip limit of P(slip > limit)
and the heading of the heading-aware slope.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from gisslip.errors import GisslipError, InputError

from .drape import LIVE_DRAPES, LIVE_PEXC, LIVE_SLIP, LIVE_STD, SLIP_STYLE, STD_STYLE, TI_UNITS, Drape, pexc_style

if TYPE_CHECKING:
    from .legends import Legends
    from .risk import LiveRisk
    from .session import Gui, Latest
    from .terrain_view import TerrainView
    from .tile_cache import TileCache

__all__ = ["ModelView"]


class ModelViewState(Protocol):
    """What the model part reads of the viewer's state (it sets ``heading_deg``, ``live``,
    ``model``, ``model_name``, ``slip_limit_pct``, ``ti_name``)."""

    base_key: str
    default_model: str | None
    drape_key: str
    drapes: dict[str, Drape]
    gradient: tuple[np.ndarray, np.ndarray]
    gui: Gui
    heading_deg: float | None
    latest: Latest
    live: LiveRisk | None
    model: Any
    model_name: str | None
    models: dict[str, Any]
    prepared_tiles: TileCache | None
    scene: Any
    slip_limit_pct: float
    ti_name: str | None
    ti_names: list[str]

    @property
    def job_key(self) -> str: ...

    def note(self, text: str) -> None: ...


class ModelView:
    """The model of the live drapes, its slip limit and heading (a part of the viewer).

    Given the viewer's state, the terrain (recoloured when a live drape shown changes) and the
    legends (the model's line, the P(exceed) legend).
    """

    def __init__(self, state: ModelViewState, terrain: TerrainView, legends: Legends) -> None:
        self.state, self.terrain, self.legends = state, terrain, legends

    def pair_model_and_ti(self) -> tuple[str, str | None]:
        """The (model, TI raster) pair whose TI values fall most inside the model's training TI
        range (a gate fed TI on another scale than it learnt is meaningless); the run's default
        model wins ties."""
        st = self.state
        best: tuple[float, int, str, str | None] | None = None
        names = list(st.models)
        for i, name in enumerate(names):
            cf = st.models[name].closed_form()
            prefer = 0 if name == st.default_model else 1
            if cf.n_experts == 1 or cf.ti_range is None:
                cand = (0.5, prefer, name, st.ti_names[0] if st.ti_names else None)
            else:
                lo, hi = cf.ti_range
                pad = 0.1 * (hi - lo)
                for ti_name in st.ti_names:
                    v = st.drapes[ti_name].values()
                    v = v[np.isfinite(v)]
                    inside = float(np.mean((v >= lo - pad) & (v <= hi + pad))) if v.size else 0.0
                    cand = (inside, prefer, name, ti_name)
                    if best is None or (-cand[0], cand[1], names.index(cand[2])) < (-best[0], best[1],
                                                                                    names.index(best[2])):
                        best = cand
                continue
            if best is None or (-cand[0], cand[1], i) < (-best[0], best[1], names.index(best[2])):
                best = cand
        assert best is not None
        return best[2], best[3]

    def use_model(self, name: str, ti_name: str | None) -> None:
        """Make ``name`` the model of the live drapes and click predictions, gated on ``ti_name``."""
        from .risk import LiveRisk

        st = self.state
        model = st.models[name]
        st.model, st.model_name, st.ti_name = model, name, ti_name
        st.live = None
        if st.prepared_tiles is not None:
            st.prepared_tiles.clear()  # their live risk is the old model's
        try:
            ti = None
            if model.closed_form().n_experts > 1:
                if ti_name is None:
                    raise InputError(f"no thermal inertia raster (units {TI_UNITS!r}) for the model's gate",
                                     source=f"scene {st.scene.name!r}")
                ti = st.drapes[ti_name].values()
            live = LiveRisk(model, st.gradient, ti)
            live.set_heading(st.heading_deg)
        except (GisslipError, ValueError) as exc:  # a model the viewer cannot drape still answers clicks
            st.note(f"live risk unavailable: {exc}")
            for key in LIVE_DRAPES:
                st.drapes.pop(key, None)
            return
        st.live = live
        st.drapes[LIVE_PEXC] = Drape(LIVE_PEXC, pexc_style(st.slip_limit_pct), None,
                                       lambda: live.p_exceed(st.slip_limit_pct), live=True)
        st.drapes[LIVE_SLIP] = Drape(LIVE_SLIP, SLIP_STYLE, None, lambda: live.mean, live=True)
        st.drapes[LIVE_STD] = Drape(LIVE_STD, STD_STYLE, None, lambda: live.std, live=True)

    def set_model(self, name: str | None = None, ti_name: str | None = None) -> None:
        """Switch the slip model and/or the TI raster feeding its gate; recolours live drapes."""
        st = self.state
        name = name or st.model_name
        if name is None:
            raise InputError("no slip model to switch to", source="model")
        self.use_model(name, ti_name if ti_name is not None else st.ti_name)
        if hasattr(st.gui, "model_info"):
            st.gui.model_info.content = self.legends.model_info()
        if any(k in LIVE_DRAPES for k in (st.drape_key, st.base_key)):
            st.latest(st.job_key + "model", self.terrain.recolour)

    def set_slip_limit(self, limit_pct: float) -> float:
        """Set the slip limit; recolours the terrain when a P(exceed) drape is shown. Returns seconds."""
        st = self.state
        st.slip_limit_pct = float(limit_pct)
        if LIVE_PEXC in st.drapes:
            st.drapes[LIVE_PEXC].style = pexc_style(st.slip_limit_pct)
        if LIVE_PEXC in (st.drape_key, st.base_key):
            box: list[float] = []
            st.latest(st.job_key + "slip_limit", lambda: box.append(self.terrain.recolour()))
            return box[0] if box else 0.0
        self.legends.update()
        return 0.0

    def heading_changed(self) -> None:
        """The panel's heading controls changed: the worst heading, or the slider's."""
        st = self.state
        worst = bool(st.gui.worst_heading.value)
        st.gui.heading.disabled = worst
        self.set_heading(None if worst else float(st.gui.heading.value))

    def set_heading(self, heading_deg: float | None) -> None:
        """Heading for the heading-aware slope (degrees clockwise from north; None: worst heading)."""
        st = self.state
        st.heading_deg = heading_deg

        def job() -> None:
            if st.live is not None:
                st.live.set_heading(heading_deg)
                if st.drapes[st.drape_key].live if st.drape_key in st.drapes else False:
                    self.terrain.recolour()

        st.latest(st.job_key + "heading", job)
