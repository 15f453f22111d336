"""The fitted slip models of a render, packed into arrays for the compiled kernel."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from gisslip.errors import InputError


@dataclasses.dataclass(frozen=True, eq=False)
class ModelTable:
    """One or more fitted closed forms packed into arrays for the compiled kernel.

    Model ``m`` has ``n_experts[m]`` experts with ``n_coef[m]`` coefficients each, padded
    to the largest. ``lut[c]`` is the model of terrain class ``c`` (0-255), -1 for none.
    ``ti_lo``/``ti_hi`` are -inf/inf for a slope-only model (TI is then neither needed nor
    checked). ``coef_cov`` (models, experts, coefficients, coefficients) and ``gate_cov``
    (models, experts, 2, 2) are the closed forms' parameter covariances (zeros padded), for
    the uncertainty kernel (:mod:`gisslip.riskmap.uncertain`).
    """

    coef: np.ndarray
    n_coef: np.ndarray
    n_experts: np.ndarray
    sigma: np.ndarray
    gate: np.ndarray
    ti_mean: np.ndarray
    ti_scale: np.ndarray
    slope_scale: np.ndarray
    slope_lo: np.ndarray
    slope_hi: np.ndarray
    ti_lo: np.ndarray
    ti_hi: np.ndarray
    clip_lo: np.ndarray
    clip_hi: np.ndarray
    lut: np.ndarray
    names: tuple[str, ...] = ()
    coef_cov: np.ndarray | None = None
    gate_cov: np.ndarray | None = None

    @classmethod
    def from_closed_forms(cls, forms: Sequence[Any], lut: np.ndarray | None = None,
                          names: Sequence[str] = ()) -> ModelTable:
        n = len(forms)
        kmax = max(f.n_experts for f in forms)
        jmax = max(f.degree + 1 for f in forms)
        coef = np.zeros((n, kmax, jmax))
        sigma = np.ones((n, kmax))
        gate = np.zeros((n, kmax, 2))
        coef_cov = np.zeros((n, kmax, jmax, jmax))
        gate_cov = np.zeros((n, kmax, 2, 2))
        for m, f in enumerate(forms):
            coef[m, :f.n_experts, :f.degree + 1] = f.coefficients
            sigma[m, :f.n_experts] = f.sigmas
            gate[m, :f.n_experts] = f.gate_weights
            coef_cov[m, :f.n_experts, :f.degree + 1, :f.degree + 1] = f.coef_cov
            gate_cov[m, :f.n_experts] = f.gate_cov
        ti_ranges = [f.ti_range if (f.ti_range is not None and f.n_experts > 1) else (-np.inf, np.inf) for f in forms]
        return cls(
            coef=coef,
            n_coef=np.array([f.degree + 1 for f in forms], np.int64),
            n_experts=np.array([f.n_experts for f in forms], np.int64),
            sigma=sigma, gate=gate,
            ti_mean=np.array([f.ti_mean for f in forms], float),
            ti_scale=np.array([f.ti_scale for f in forms], float),
            slope_scale=np.array([f.slope_scale_deg for f in forms], float),
            slope_lo=np.array([f.slope_range_deg[0] for f in forms], float),
            slope_hi=np.array([f.slope_range_deg[1] for f in forms], float),
            ti_lo=np.array([r[0] for r in ti_ranges], float),
            ti_hi=np.array([r[1] for r in ti_ranges], float),
            clip_lo=np.array([f.slip_bounds_pct[0] for f in forms], float),
            clip_hi=np.array([f.slip_bounds_pct[1] for f in forms], float),
            lut=np.zeros(256, np.int64) if lut is None else np.asarray(lut, np.int64),
            names=tuple(names), coef_cov=coef_cov, gate_cov=gate_cov,
        )

    @property
    def needs_ti(self) -> bool:
        """Whether any model uses TI (more than one expert)."""
        return bool((self.n_experts > 1).any())

    def arrays(self) -> tuple:
        """The kernel's parameter tuple."""
        return (self.coef, self.n_coef, self.n_experts, self.sigma, self.gate, self.ti_mean, self.ti_scale,
                self.slope_scale, self.slope_lo, self.slope_hi, self.ti_lo, self.ti_hi, self.clip_lo, self.clip_hi)

    def covariances(self, parameters: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The uncertainty kernel's arrays: each expert's derivative coefficients (``d mu / d s``
        in ascending powers, (models, experts, coefficients - 1)), its parameter variance
        ``phi' C phi`` as a polynomial in ``s`` ((models, experts, 2 coefficients - 1): the
        sums of the covariance's anti-diagonals, so a cell evaluates it by Horner's rule) and
        ``gate_cov``; the covariances are zeros with ``parameters=False`` (or for a table
        built without them)."""
        n, kmax, jmax = self.coef.shape
        dcoef = self.coef[:, :, 1:] * np.arange(1, jmax)
        cov = self.coef_cov if parameters and self.coef_cov is not None else np.zeros((n, kmax, jmax, jmax))
        quad = np.zeros((n, kmax, 2 * jmax - 1))
        for i in range(jmax):
            quad[:, :, i:i + jmax] += cov[:, :, i, :]
        gate_cov = self.gate_cov if parameters and self.gate_cov is not None else np.zeros((n, kmax, 2, 2))
        return np.ascontiguousarray(dcoef), quad, np.ascontiguousarray(gate_cov)


def closed_form_of(model: Any, source: str) -> Any:
    """A ClosedForm from a MixtureOfExperts, a ClosedForm, or a model JSON path."""
    from gisslip.slip import ClosedForm, MixtureOfExperts

    if isinstance(model, ClosedForm):
        return model
    if isinstance(model, MixtureOfExperts):
        return model.closed_form()
    if isinstance(model, (str, os.PathLike)):
        return MixtureOfExperts.load(model).closed_form()
    if hasattr(model, "closed_form"):
        return model.closed_form()
    raise InputError(f"expected a MixtureOfExperts, a ClosedForm or a model JSON path, got {type(model).__name__}",
                     source=source)


def is_monotone(model: Any) -> bool:
    """Whether the model was fitted with slip non-decreasing in slope (the worst heading is uphill)."""
    mono = getattr(model, "monotone", True)
    return bool(mono)


def model_table(model: Any, class_models: Mapping[int, Any] | None = None, *, classes: bool = False) -> ModelTable:
    """Pack the sand model and the per-class models into a :class:`ModelTable`.

    Parameters
    ----------
    model : MixtureOfExperts, ClosedForm or path
        The sand model (class :data:`~gisslip.layers.rasters.SAND`; every cell without a
        class raster).
    class_models : mapping of int to model or None, optional
        Models of other classes (None: explicitly not modelled).
    classes : bool
        Whether a class raster is in use (otherwise every cell takes ``model``).
    """
    from gisslip.layers.rasters import SAND

    forms, names = [closed_form_of(model, "model")], ["sand"]
    lut = np.full(256, -1 if classes else 0, np.int64)
    if classes:
        lut[SAND] = 0
    for value, m in (class_models or {}).items():
        v = int(value)
        if not 0 <= v <= 255:
            raise InputError(f"expected class values 0-255, got {value!r}", source="class_models")
        if m is None:
            lut[v] = -1
            continue
        forms.append(closed_form_of(m, f"class_models[{v}]"))
        names.append(f"class {v}")
        lut[v] = len(forms) - 1
    return ModelTable.from_closed_forms(forms, lut, names)
