"""Live model outputs on the terrain vertices, from the fitted model's closed form.

For a heading, the per-vertex expert means ``mu_k`` and the gate probabilities ``pi_k`` (they
depend on TI only) are computed once; a new slip limit ``L`` is then one compiled pass
(:mod:`~gisslip.viewer.vertex_kernels`),
``P(slip > L) = sum_k pi_k Phi((mu_k - L) / sigma_k)``, the formula of
:mod:`gisslip.slip.closed_form`, evaluated with its own helpers.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gisslip.slip.closed_form import evaluate, expert_means, gate_probabilities

from .terrain import directional_slope_deg
from .vertex_kernels import p_exceed_vertices

__all__ = ["LiveRisk"]


class LiveRisk:
    """Expected slip, its std and P(slip > limit) at every terrain vertex.

    Parameters
    ----------
    model : MixtureOfExperts
        Fitted model (its :meth:`closed_form` is used).
    gradient : (gx, gy) arrays
        Terrain gradient (dz/dx east, dz/dy north) at the vertices.
    ti : (N,) array or None
        Thermal inertia at the vertices (NaN: no prediction); None for a slope-only model.
    """

    def __init__(self, model: Any, gradient: tuple[np.ndarray, np.ndarray], ti: np.ndarray | None) -> None:
        self.cf = model.closed_form()
        self.gx = np.asarray(gradient[0], float).ravel()
        self.gy = np.asarray(gradient[1], float).ravel()
        n = self.gx.size
        if self.cf.n_experts > 1:
            if ti is None:
                raise ValueError("a model with several experts needs TI at the vertices")
            self.ti: np.ndarray | None = np.asarray(ti, float).ravel()
            pis = gate_probabilities(self.cf, self.ti, (n,))
        else:
            self.ti = None
            pis = gate_probabilities(self.cf, None, (n,))
        self.pis = np.stack(pis)  # (experts, vertices), as the compiled pass reads them
        self.heading_deg: float | None = None
        self._set = False
        # per heading (set by set_heading): slope along it, expert means, mu/sigma, mean, std, validity
        self.slope_deg = np.zeros(n)
        self.mus: list[np.ndarray] = []
        self._scaled = np.zeros((self.cf.n_experts, n))
        self.mean = self.std = np.zeros(n)
        self._valid = np.zeros(n, bool)
        self.set_heading(None)

    def set_heading(self, heading_deg: float | None) -> None:
        """Recompute the per-vertex slope and expert means for a heading (None: worst heading)."""
        if self._set and heading_deg == self.heading_deg:
            return
        self.heading_deg = heading_deg
        self.slope_deg = directional_slope_deg(self.gx, self.gy, heading_deg)
        self.mus = expert_means(self.cf, self.slope_deg)
        # mu_k / sigma_k, so a limit costs one subtraction and one Phi per expert
        self._scaled = np.stack([mu / sg for mu, sg in zip(self.mus, self.cf.sigmas, strict=True)])
        pred = evaluate(self.cf, self.slope_deg, self.ti)
        valid = np.isfinite(self.slope_deg) & (np.isfinite(self.ti) if self.ti is not None else True)
        self.mean = np.where(valid, pred.mean, np.nan)
        self.std = np.where(valid, pred.std, np.nan)
        self._valid = valid
        self._set = True

    def p_exceed(self, limit_pct: float) -> np.ndarray:
        """P(slip > ``limit_pct``) at every vertex (NaN where TI or slope is missing)."""
        lim = float(limit_pct)
        offsets = np.array([lim / sg for sg in self.cf.sigmas], float)
        p = np.empty(self.gx.size)
        p_exceed_vertices(self.pis, self._scaled, offsets, self._valid, p)  # no GIL: tiles colour in parallel
        return p
