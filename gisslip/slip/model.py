"""Mixture of experts for slip in sand, gated on thermal inertia (paper section IV-B).

Model (eqs. 6-8): ``p(y | x, I) = sum_k pi_k(I) N(y; phi(s) beta_k, sigma_k^2)`` with a softmax
gate linear in ``[z, 1]`` (``z`` = standardised TI) and polynomial experts in the scaled
slope ``s = slope_deg / slope_max_deg``. Fitted by EM (eqs. 9-11) on a penalised likelihood;
see ``docs/slip.md`` for the conventions and :class:`MixtureOfExperts` for the API.
"""

from __future__ import annotations

import inspect
import json
import math
import os
import warnings
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from gisslip._atomic import write_text_atomic
from gisslip.errors import FitError, FitWarning, GisslipWarning, InputError, SchemaError
from gisslip.limits import MODEL_JSON_MAX, read_text_capped
from gisslip.slip._qp import MonotoneRidgeQP, slope_basis
from gisslip.slip.closed_form import ClosedForm, Prediction, evaluate
from gisslip.slip.features import Features, check_dense_real, matrix_shape, split_features
from gisslip.slip.persist import (
    FORMAT_NAME,
    FORMAT_VERSION,
    document_params,
    fitted_attributes,
    fitted_document,
    gisslip_version,
)
from gisslip.slip.uncertainty import ParameterCovariance, laplace_covariance, zero_covariance
from gisslip.slip.values import ArrayValue

__all__ = ["MixtureOfExperts", "FORMAT_NAME", "FORMAT_VERSION"]

_LOG_2PI = math.log(2.0 * math.pi)


def _as_1d(name: str, value: Any) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError("expected numbers", source=name) from None
    if arr.ndim != 1:
        arr = arr.reshape(-1) if arr.ndim == 0 else arr
    if arr.ndim != 1:
        raise InputError(f"expected a 1-D array, got shape {arr.shape}", source=name)
    return arr


def _first_bad(mask: np.ndarray) -> str:
    idx = np.flatnonzero(mask)
    more = f" (and {idx.size - 1} more)" if idx.size > 1 else ""
    return f"at index {idx[0]}{more}"


def _one_of(value: Any, alias: Any, name: str, alias_name: str) -> Any:
    """An argument given by its scikit-learn name (``X``, ``y``) or by its gisslip keyword."""
    if value is not None and alias is not None:
        raise InputError(f"give {name} or {alias_name}, not both", source=alias_name)
    if value is None and alias is None:
        what = "the target y" if name == "y" else name
        raise InputError(f"MixtureOfExperts requires {name} to be passed, but {what} is None", source=alias_name)
    return alias if value is None else value


def _target(y: Any) -> Any:
    """The slips, with a column vector ``(n, 1)`` taken as ``n`` values (as scikit-learn does, warning)."""
    check_dense_real(y, "y")
    shape = matrix_shape(y)
    if len(shape) == 2 and shape[1] == 1:
        warnings.warn(f"y has shape {shape}; used as {shape[0]} slips (pass a 1-D array)", GisslipWarning,
                      stacklevel=3)
        return np.asarray(y).reshape(-1)
    return y


class _Problem(NamedTuple):
    """The arrays of one fit, shared by every EM run."""

    phi: np.ndarray       # (n, M+1) slope basis
    y: np.ndarray
    z: np.ndarray | None  # standardised TI (None for one expert)
    w: np.ndarray
    wsum: float
    qps: list[MonotoneRidgeQP]
    sigma0: float         # initial sigma: the slip's standard deviation
    ti_mean: float
    ti_scale: float


@dataclass(eq=False)
class _Run(ArrayValue):
    """State of one EM run (one initialisation)."""

    beta: np.ndarray      # (K, M+1)
    sigma: np.ndarray     # (K,)
    gate: np.ndarray      # (K, 2)
    history: list         # penalised objective after each M-step
    converged: bool = False
    failed: bool = False


class MixtureOfExperts:
    """Mixture of polynomial slip-vs-slope experts with a softmax gate on thermal inertia.

    Parameters
    ----------
    n_experts : int, default 2
        Number of experts K. ``n_experts=1`` is the paper's slope-only single expert (TI is
        then not needed and ignored).
    degree : int, default 5
        Polynomial degree M of each expert in the scaled slope ``s = slope_deg/slope_max_deg``.
    ridge : float, default 1.0
        Ridge lambda (eq. 11): the penalty ``ridge/2 * sum_k beta_k' D beta_k / s_y^2`` is
        subtracted from the log-likelihood, i.e. a ridge on the coefficients of the
        standardised slip (``s_y^2`` = weighted variance of the training slip, so the
        penalty does not depend on the slip unit). In least-squares terms expert k's
        M-step is ``min sum_t w_t h_tk (y_t - phi(s_t) beta)^2 + ridge * (sigma_k/s_y)^2 *
        beta' D beta``. ``D`` is the identity without its intercept entry unless
        ``penalize_intercept``.
    monotone : bool, default True
        Constrain every expert's slip to be non-decreasing in slope on
        ``[-slope_max_deg, slope_max_deg]`` (derivative >= 0 at ``n_grid`` points).
    slope_max_deg : float, default 18.0
        Slope scale and constraint half-range, degrees (the paper's x_max for Curiosity).
    penalize_intercept : bool, default False
        Include the intercept (slip at zero slope) in the ridge penalty. The paper's
        eq. 11 penalises all of beta; the default leaves the level free so that it is not
        pulled toward 0 % slip.
    n_init : int, default 4
        EM initialisations: the first splits the rows at TI quantiles (the median for two
        experts), the others split at random TI quantiles or draw random soft
        responsibilities. The run with the highest penalised objective is kept.
    init_iter : int or None, default 5
        EM iterations each initialisation runs before the best one is continued to
        convergence ("short EM" initialisation). ``None`` runs every initialisation to
        convergence.
    max_iter : int, default 300
        Cap on EM iterations of the kept run.
    tol : float, default 1e-6
        Convergence: stop when the penalised objective rises by less than
        ``tol * sum(sample_weight)`` in one iteration.
    sigma_min : float, default 0.5
        Floor on every expert's noise standard deviation, percent; keeps the likelihood
        bounded when an expert would collapse onto a few points.
    gate_l2 : float, default 0.01
        L2 penalty ``gate_l2/2 * ||V||^2`` on the gate weights (applied to standardised
        TI); keeps them finite when the two classes are separable in TI.
    n_grid : int, default 201
        Points of the monotonicity grid on ``[-slope_max_deg, slope_max_deg]`` (>= 201).
    random_state : int or None, default 0
        Seed of the random initialisations; a fixed seed gives identical refits.
    uncertainty : {"laplace", "none"}, default "laplace"
        Parameter uncertainty computed by ``fit``: the Laplace approximation of the fit
        (:func:`gisslip.slip.uncertainty.laplace_covariance`) or none (zeros). A bootstrap
        over sites (:func:`gisslip.slip.bootstrap.site_bootstrap`) needs the sites and is set
        afterwards with :meth:`set_parameter_covariance`.

    Attributes
    ----------
    coefficients_ : ndarray, shape (K, M+1)
        Expert coefficients, ascending powers of ``s``, percent.
    sigmas_ : ndarray, shape (K,)
        Expert noise standard deviations, percent.
    gate_weights_ : ndarray, shape (K, 2)
        Gate weights on ``[z, 1]``, ``z = (ti - ti_mean_) / ti_scale_``.
    ti_mean_, ti_scale_ : float
        TI standardisation (weighted mean and std of the training TI).
    ti_threshold_ : float
        With two experts, the TI where both gates equal 0.5; NaN otherwise.
    objective_ : float
        Penalised log-likelihood (the quantity EM maximises) at the fit.
    log_likelihood_ : float
        Weighted log-likelihood of the training rows (no penalty).
    history_ : ndarray
        Penalised objective after each EM iteration of the kept run (non-decreasing).
    n_iter_ : int
        EM iterations of the kept run.
    converged_ : bool
        Whether the kept run met ``tol`` before ``max_iter``.
    init_objectives_ : ndarray
        Penalised objective each initialisation reached.
    slope_range_deg_, ti_range_ : tuple
        Ranges of the training data (``ti_range_`` None without TI).

    slip_var_ : float
        ``s_y^2``, the weighted variance of the training slip, percent^2.
    coef_cov_ : ndarray, shape (K, M+1, M+1)
        Covariance of each expert's coefficients, percent^2 (zeros with ``uncertainty="none"``).
    gate_cov_ : ndarray, shape (K, 2, 2)
        Covariance of each expert's gate weights relative to expert 0's (``gate_cov_[0] = 0``).
    parameter_uncertainty_ : str
        How the two were estimated: ``"laplace"``, ``"site_bootstrap"`` or ``"none"``.
    site_var_ : float
        Between-site variance of the slip at a new site, percent^2 (0 after ``fit``; set by
        :meth:`set_site_variance` from leave-one-site-out residuals, as ``table2`` does). The
        closed form adds it to every expert's intercept variance, ``coef_cov[k, 0, 0]``.

    Notes
    -----
    EM maximises the penalised objective ::

        F = sum_t w_t log sum_k pi_k(z_t) N(y_t; phi(s_t) beta_k, sigma_k^2)
            - ridge/2 * sum_k beta_k' D beta_k / s_y^2 - gate_l2/2 * ||V||^2

    E-step: responsibilities with the gate prior (eq. 9). M-step as conditional
    maximisations (ECM): the gate by Newton (eq. 10), each expert's beta given its sigma
    (a monotone ridge QP by OSQP), then sigma given beta (weighted residual variance,
    floored at ``sigma_min``); each step increases F, so ``history_`` never decreases.
    Experts are ordered by their gate weight on TI, ascending: expert 0 takes the lowest TI
    (loose sand, in the paper's data). A single expert alternates the beta and sigma steps
    to their joint stationary point. See ``docs/slip.md``.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> ti = rng.uniform(20, 150, 200)
    >>> slope = rng.uniform(0, 15, 200)
    >>> slip = np.where(ti < 70, 10 + 4 * slope, 2 + 1 * slope) + rng.normal(0, 3, 200)
    >>> m = MixtureOfExperts(n_experts=2).fit(slope, slip, ti)
    >>> 60 < m.ti_threshold_ < 80
    True
    """

    # The closed form of the last fit, built on first use (a class default, not set in __init__,
    # which sets only the hyper-parameters as scikit-learn requires).
    _closed_form: ClosedForm | None = None

    def __init__(
        self,
        n_experts: int = 2,
        degree: int = 5,
        ridge: float = 1.0,
        monotone: bool = True,
        slope_max_deg: float = 18.0,
        *,
        penalize_intercept: bool = False,
        n_init: int = 4,
        init_iter: int | None = 5,
        max_iter: int = 300,
        tol: float = 1e-6,
        sigma_min: float = 0.5,
        gate_l2: float = 0.01,
        n_grid: int = 201,
        random_state: int | None = 0,
        uncertainty: str = "laplace",
    ) -> None:
        self.n_experts = n_experts
        self.degree = degree
        self.ridge = ridge
        self.monotone = monotone
        self.slope_max_deg = slope_max_deg
        self.penalize_intercept = penalize_intercept
        self.n_init = n_init
        self.init_iter = init_iter
        self.max_iter = max_iter
        self.tol = tol
        self.sigma_min = sigma_min
        self.gate_l2 = gate_l2
        self.n_grid = n_grid
        self.random_state = random_state
        self.uncertainty = uncertainty

    # ------------------------------------------------------------------ sklearn protocol
    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [p for p in sig.parameters if p != "self"]

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """Hyper-parameters as a dict (scikit-learn protocol)."""
        return {name: getattr(self, name) for name in self._param_names()}

    def set_params(self, **params: Any) -> MixtureOfExperts:
        """Set hyper-parameters; unknown names raise :class:`~gisslip.errors.InputError`."""
        valid = set(self._param_names())
        for key, value in params.items():
            if key not in valid:
                raise InputError(f"unknown parameter; expected one of {sorted(valid)}", source=key)
            setattr(self, key, value)
        return self

    def __repr__(self) -> str:
        defaults = {k: v.default for k, v in inspect.signature(type(self).__init__).parameters.items()
                    if k != "self"}
        changed = [f"{k}={v!r}" for k, v in self.get_params().items() if defaults.get(k) != v]
        return f"{type(self).__name__}({', '.join(changed)})"

    @property
    def n_parameters(self) -> int:
        """Free parameters: K(M+1) coefficients, K sigmas, 2(K-1) gate weights (for BIC)."""
        k, m = int(self.n_experts), int(self.degree)
        return k * (m + 1) + k + 2 * (k - 1)

    # ------------------------------------------------------------------ validation
    def _check_params(self) -> None:
        def need(cond: bool, name: str, what: str) -> None:
            if not cond:
                raise InputError(f"expected {what}, got {getattr(self, name)!r}", source=name)

        def whole(name: str, least: int) -> bool:
            v = getattr(self, name)
            return bool(isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= least)

        def number(name: str, lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False) -> bool:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.number)) or not math.isfinite(v):
                return False
            return bool((v > lo if lo_open else v >= lo) and v <= hi)

        need(whole("n_experts", 1), "n_experts", "an integer >= 1")
        need(whole("degree", 1), "degree", "an integer >= 1")
        need(number("ridge", 0.0), "ridge", "a finite number >= 0")
        need(isinstance(self.monotone, (bool, np.bool_)), "monotone", "true or false")
        need(isinstance(self.penalize_intercept, (bool, np.bool_)), "penalize_intercept", "true or false")
        need(number("slope_max_deg", 0.0, 90.0, lo_open=True), "slope_max_deg", "degrees in (0, 90]")
        need(whole("n_init", 1), "n_init", "an integer >= 1")
        need(self.init_iter is None or whole("init_iter", 1), "init_iter", "None or an integer >= 1")
        need(whole("max_iter", 1), "max_iter", "an integer >= 1")
        need(number("tol", 0.0, lo_open=True), "tol", "a number > 0")
        need(number("sigma_min", 0.0, lo_open=True), "sigma_min", "percent > 0")
        need(number("gate_l2", 0.0, lo_open=True), "gate_l2", "a number > 0")
        need(whole("n_grid", 201), "n_grid", "an integer >= 201")
        need(self.random_state is None or whole("random_state", 0), "random_state", "None or an integer >= 0")
        need(self.uncertainty in ("laplace", "none"), "uncertainty", "'laplace' or 'none'")

    def _check_data(self, slope_deg, slip_pct, ti, sample_weight):
        x = _as_1d("slope_deg", slope_deg)
        y = _as_1d("slip_pct", slip_pct)
        n = x.size
        if y.size != n:
            raise InputError(f"expected {n} values like slope_deg, got {y.size}", source="slip_pct")
        for name, arr in (("slope_deg", x), ("slip_pct", y)):
            bad = ~np.isfinite(arr)
            if bad.any():
                raise InputError(f"expected finite values, found NaN or inf {_first_bad(bad)}", source=name)
        bad = (y < -100) | (y > 100)
        if bad.any():
            raise InputError(f"expected slip in [-100, 100] percent, found {y[bad][0]:g} {_first_bad(bad)}",
                             source="slip_pct")
        if sample_weight is None:
            w = np.ones(n)
        else:
            w = _as_1d("sample_weight", sample_weight)
            if w.size != n:
                raise InputError(f"expected {n} weights, got {w.size}", source="sample_weight")
            bad = ~np.isfinite(w) | (w < 0)
            if bad.any():
                raise InputError(f"expected finite weights >= 0 {_first_bad(bad)}", source="sample_weight")
        n_used = int(np.count_nonzero(w > 0))
        if n_used < self.n_parameters:
            raise InputError(f"{n_used} rows with positive weight, fewer than the model's "
                             f"{self.n_parameters} parameters (n_experts={self.n_experts}, "
                             f"degree={self.degree})", source="slip_pct")
        k = int(self.n_experts)
        if k > 1:
            if ti is None:
                raise InputError(f"thermal inertia is required with n_experts={k}", source="ti")
            t = _as_1d("ti", ti)
            if t.size != n:
                raise InputError(f"expected {n} values like slope_deg, got {t.size}", source="ti")
            bad = ~np.isfinite(t)
            if bad.any():
                raise InputError(f"expected finite J m^-2 K^-1 s^-1/2, found NaN or inf {_first_bad(bad)}",
                                 source="ti")
            used = t[w > 0]
            if np.ptp(used) == 0:
                raise InputError(f"all thermal inertia values equal ({used[0]:g}); two or more experts "
                                 "need TI that varies", source="ti")
        else:
            t = None if ti is None else _as_1d("ti", ti)
            if t is not None and t.size != n:
                raise InputError(f"expected {n} values like slope_deg, got {t.size}", source="ti")
        return x, y, t, w

    # ------------------------------------------------------------------ fitting
    def fit(self, X=None, y=None, ti=None, sample_weight=None, *, slope_deg=None,
            slip_pct=None) -> MixtureOfExperts:
        """Fit by EM (single expert: alternating QP and sigma steps to the joint optimum).

        Parameters
        ----------
        X : array_like, shape (n,), or (n, 2), or DataFrame
            Signed slope of each drive, degrees (uphill positive), with ``ti`` given
            separately; or, as scikit-learn passes it, slope and TI together: an ``(n, 2)``
            array of ``[slope_deg, ti]`` or a DataFrame with ``slope_deg`` and ``ti``
            columns (see :mod:`gisslip.slip.features`).
        y : array_like, shape (n,)
            Measured slip, percent in [-100, 100].
        ti : array_like, shape (n,), optional
            Thermal inertia, J m^-2 K^-1 s^-1/2, when ``X`` is the slope alone. Required
            (in one form or the other) when ``n_experts > 1``.
        sample_weight : array_like, shape (n,), optional
            Non-negative row weights (e.g. the resampling weights); an integer weight is
            the same as repeating the row.
        slope_deg, slip_pct : array_like, optional
            The keyword names of ``X`` (the slope) and ``y``.

        Returns
        -------
        MixtureOfExperts
            ``self``, fitted.

        Raises
        ------
        InputError
            Bad hyper-parameters or data (NaN, slip outside [-100, 100], fewer rows than
            parameters, constant TI with two or more experts).
        FitError
            No initialisation produced a usable fit.
        """
        self._check_params()
        features = self._fit_features(_one_of(X, slope_deg, "X", "slope_deg"), ti)
        y = _target(_one_of(y, slip_pct, "y", "slip_pct"))
        x, y, t, w = self._check_data(features.slope_deg, y, features.ti, sample_weight)
        self._closed_form = None
        keep = w > 0
        x, y, w = x[keep], y[keep], w[keep]
        t = None if t is None else t[keep]
        self._warn_outside_constraint(x)
        problem = self._problem(x, y, t, w)
        runs, best = self._fit_single(problem) if int(self.n_experts) == 1 else self._fit_mixture(problem)
        self._set_fitted(best, runs, problem, t, x)
        self._set_feature_attributes(features)
        return self

    def _fit_features(self, X, ti) -> Features:
        features = split_features(X, ti, int(self.n_experts))
        shape = matrix_shape(X)
        if ti is None and len(shape) == 2 and features.n_features is None:
            if shape[1] == 0:
                raise InputError(f"0 feature(s) (shape={shape}) while a minimum of 1 is required.", source="X")
            raise InputError(f"expected X with 2 columns [slope_deg, ti], found {shape[1]}", source="X")
        return features

    def _set_feature_attributes(self, features: Features) -> None:
        # scikit-learn's record of the input form; absent after a fit on separate arrays.
        for name in ("n_features_in_", "feature_names_in_"):
            self.__dict__.pop(name, None)
        if features.n_features is not None:
            self.n_features_in_ = features.n_features
        if features.names is not None:
            self.feature_names_in_ = np.asarray(features.names, dtype=object)

    def _warn_outside_constraint(self, x: np.ndarray) -> None:
        smax = float(self.slope_max_deg)
        outside = int(np.sum(np.abs(x) > smax))
        if outside:
            warnings.warn(f"{outside} slopes outside +/-{smax:g} deg, where the monotone constraint does "
                          "not apply", FitWarning, stacklevel=3)

    def _problem(self, x: np.ndarray, y: np.ndarray, t: np.ndarray | None, w: np.ndarray) -> _Problem:
        """Basis, standardised TI and QPs of one fit; sets ``slip_var_`` (a fitted attribute, saved)."""
        k, m = int(self.n_experts), int(self.degree)
        ymean = float(np.average(y, weights=w))
        self.slip_var_ = max(float(np.average((y - ymean) ** 2, weights=w)), float(self.sigma_min) ** 2)
        tmean, tscale = 0.0, 1.0
        if t is not None:
            tmean = float(np.average(t, weights=w))
            tscale = float(np.sqrt(np.average((t - tmean) ** 2, weights=w)))
            if not tscale > 0:
                tscale = 1.0
        z = None if k == 1 or t is None else (t - tmean) / tscale
        qps = [MonotoneRidgeQP(m, int(self.n_grid), bool(self.monotone)) for _ in range(k)]
        return _Problem(slope_basis(x / float(self.slope_max_deg), m), y, z, w, float(w.sum()), qps,
                        math.sqrt(self.slip_var_), tmean, tscale)

    def _new_run(self, p: _Problem) -> _Run:
        k, m = int(self.n_experts), int(self.degree)
        return _Run(np.zeros((k, m + 1)), np.full(k, p.sigma0), np.zeros((k, 2)), [])

    def _fit_single(self, p: _Problem) -> tuple[list[_Run], _Run]:
        """One expert: beta given sigma and sigma given beta, alternated to the joint stationary point.

        The ridge's least-squares weight is ``ridge * sigma^2 / s_y^2``, so the coefficients
        fitted at the start's sigma (``s_y``) are not the optimum at the residuals' sigma.
        At a fixed point the beta-gradient ``ridge D beta / s_y^2 * (sigma_prev^2 / sigma^2 - 1)``
        is zero and the log-sigma gradient is zero by construction (sigma is the weighted
        residual sd); iterating stops when sigma^2 changes by less than 1e-12 (relative)
        (a few steps: the map's rate is the light ridge's pull on the residuals). With
        ``ridge=0`` the first step is already the least-squares fit.
        """
        run = self._new_run(p)
        run.history = [self._objective(run, p.phi, p.y, p.w, None)[0]]
        for _ in range(int(self.max_iter)):
            before = float(run.sigma[0])
            self._m_experts(run, p.phi, p.y, p.w, np.ones((p.y.size, 1)), p.qps)
            run.history.append(self._objective(run, p.phi, p.y, p.w, None)[0])
            if abs(float(run.sigma[0]) ** 2 / before ** 2 - 1.0) <= 1e-12:
                run.converged = True
                break
        return [run], run

    def _fit_mixture(self, p: _Problem) -> tuple[list[_Run], _Run]:
        """Short EM from every initialisation, then the best run continued to convergence."""
        assert p.z is not None  # a mixture always has TI (checked with the data)
        rng = np.random.default_rng(self.random_state)
        budget = self.max_iter if self.init_iter is None else min(self.init_iter, self.max_iter)
        runs = []
        for r in range(int(self.n_init)):
            h0 = self._initial_responsibilities(r, p.z, rng)
            run = self._new_run(p)
            try:
                self._m_step(run, p.phi, p.y, p.z, p.w, h0, p.qps)
                self._em(run, p.phi, p.y, p.z, p.w, p.qps, budget, p.wsum)
            except (FitError, np.linalg.LinAlgError, FloatingPointError):
                run.failed = True
            runs.append(run)
        ok = [r for r in runs if not r.failed and np.isfinite(r.history[-1])]
        if not ok:
            raise FitError(f"EM failed from all {self.n_init} initialisations; try a larger ridge "
                           "or sigma_min, or fewer experts")
        best = max(ok, key=lambda r: r.history[-1])
        if not best.converged and len(best.history) < self.max_iter:
            self._em(best, p.phi, p.y, p.z, p.w, p.qps, self.max_iter - len(best.history), p.wsum)
        self._order_experts(best)
        return runs, best

    def _initial_responsibilities(self, r: int, z: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        k, n = int(self.n_experts), z.size
        if r == 0 or r % 2 == 1:
            # Hard split of the rows by TI: at quantiles (1/K, ..., (K-1)/K) for the first
            # initialisation, at random quantiles in [0.1, 0.9] for the others.
            qs = np.arange(1, k) / k if r == 0 else np.sort(rng.uniform(0.1, 0.9, k - 1))
            cuts = np.quantile(z, qs)
            label = np.searchsorted(cuts, z, side="right")
            h = np.zeros((n, k))
            h[np.arange(n), label] = 1.0
            # A split that leaves a group empty (many tied TI) falls back to soft noise.
            if np.any(h.sum(0) == 0):
                h = rng.dirichlet(np.ones(k), size=n)
            return h
        return rng.dirichlet(np.ones(k), size=n)

    def _gate_logits(self, gate: np.ndarray, z: np.ndarray) -> np.ndarray:
        return z[:, None] * gate[:, 0] + gate[:, 1]

    def _objective(self, run: _Run, phi, y, w, z, prior: bool = True):
        """Penalised objective, weighted log-likelihood, responsibilities (n, K)."""
        mu = phi @ run.beta.T
        resid = (y[:, None] - mu) / run.sigma
        logn = -0.5 * _LOG_2PI - np.log(run.sigma) - 0.5 * resid * resid
        if z is not None:
            eta = self._gate_logits(run.gate, z)
            eta -= eta.max(axis=1, keepdims=True)
            logpi = eta - np.log(np.exp(eta).sum(axis=1, keepdims=True))
            joint = logn + logpi
        else:
            joint = logn
        top = joint.max(axis=1, keepdims=True)
        ll_t = top[:, 0] + np.log(np.exp(joint - top).sum(axis=1))
        h = np.exp(joint - ll_t[:, None])
        ll = float(w @ ll_t)
        return (ll + self._log_prior(run) if prior else ll), ll, h

    def _log_prior(self, run: _Run) -> float:
        # Ridge on the coefficients of the standardised slip (slip / s_y) and an L2 on the
        # gate weights, both in log-likelihood units; see the class notes.
        lp = 0.0
        if self.ridge > 0:
            lp -= 0.5 * self.ridge * float(np.sum(run.beta * run.beta * self._pen_diag)) / self.slip_var_
        if self.n_experts > 1:
            lp -= 0.5 * self.gate_l2 * float(np.sum(run.gate * run.gate))
        return lp

    def _m_experts(self, run: _Run, phi, y, w, h, qps) -> None:
        """Conditional maximisation of each expert: beta given sigma (a QP), then sigma given beta."""
        floor2 = float(self.sigma_min) ** 2
        for kk, qp in enumerate(qps):
            u = w * h[:, kk]
            pu = phi * u[:, None]
            g = pu.T @ phi
            # Least-squares form of the penalty at the current sigma_k: ridge * sigma_k^2 / s_y^2.
            g.flat[:: g.shape[0] + 1] += self.ridge * self._pen_diag * (run.sigma[kk] ** 2 / self.slip_var_)
            beta = qp.solve(g, pu.T @ y).beta
            res = y - phi @ beta
            nk = float(u.sum())
            var = float(u @ (res * res)) / nk if nk > 0 else floor2
            run.beta[kk] = beta
            # The objective is unimodal in sigma^2, so the clamp is the constrained maximum.
            run.sigma[kk] = math.sqrt(max(var, floor2))

    def _m_gate(self, run: _Run, z, w, h) -> None:
        """Weighted multinomial logistic regression (eq. 10) by damped Newton, warm started.

        Maximises ``sum_t w_t sum_k h_tk log pi_k(z_t) - gate_l2/2 ||V||^2``, a strictly
        concave problem; each accepted step increases it, which is all EM's monotonicity needs.
        Compiled (:func:`gisslip.slip.gate_kernel.gate_newton`): EM's most frequent step.
        """
        from gisslip.slip.gate_kernel import gate_newton  # numba, loaded by the first fit of a mixture

        run.gate = gate_newton(np.ascontiguousarray(run.gate, dtype=np.float64), np.ascontiguousarray(z, np.float64),
                               np.ascontiguousarray(w, np.float64), np.ascontiguousarray(h, np.float64),
                               float(self.gate_l2), 1e-9 * float(w.sum()), 50)

    def _m_step(self, run: _Run, phi, y, z, w, h, qps) -> None:
        self._m_gate(run, z, w, h)
        self._m_experts(run, phi, y, w, h, qps)

    def _em(self, run: _Run, phi, y, z, w, qps, n_iter: int, wsum: float) -> None:
        obj, _, h = self._objective(run, phi, y, w, z)
        if not run.history:
            run.history.append(obj)
        for _ in range(n_iter):
            self._m_step(run, phi, y, z, w, h, qps)
            new, _, h = self._objective(run, phi, y, w, z)
            run.history.append(new)
            if not np.isfinite(new):
                run.failed = True
                return
            if new - obj < self.tol * wsum:
                run.converged = True
                return
            obj = new

    def _order_experts(self, run: _Run) -> None:
        order = np.lexsort((-run.gate[:, 1], run.gate[:, 0]))
        run.beta, run.sigma, run.gate = run.beta[order], run.sigma[order], run.gate[order]

    def _set_fitted(self, best: _Run, runs: list[_Run], p: _Problem, t: np.ndarray | None, x: np.ndarray) -> None:
        self.coefficients_ = best.beta.copy()
        self.sigmas_ = best.sigma.copy()
        self.gate_weights_ = best.gate.copy()
        self.ti_mean_ = p.ti_mean
        self.ti_scale_ = p.ti_scale
        self.history_ = np.asarray(best.history, dtype=float)
        self.n_iter_ = max(len(best.history) - 1, 1)
        self.converged_ = bool(best.converged)
        self.init_objectives_ = np.asarray([r.history[-1] if r.history and not r.failed else -np.inf
                                            for r in runs])
        self.slope_scale_deg_ = float(self.slope_max_deg)
        self.slope_range_deg_ = (float(x.min()), float(x.max()))
        self.ti_range_ = None if t is None else (float(t.min()), float(t.max()))
        self.objective_, self.log_likelihood_, _ = self._objective(best, p.phi, p.y, p.w, p.z)
        self.n_train_ = int(x.size)
        self.weight_sum_ = p.wsum
        self.ti_threshold_ = self._threshold()
        cov = zero_covariance(int(self.n_experts), int(self.degree))
        if self.uncertainty == "laplace":
            cov = laplace_covariance(p.phi, p.y, p.z, p.w, best.beta, best.sigma, best.gate, ridge=float(self.ridge),
                                     pen_diag=self._pen_diag, slip_var=self.slip_var_, gate_l2=float(self.gate_l2))
        self.site_var_ = 0.0
        self.set_parameter_covariance(cov, str(self.uncertainty))
        if not self.converged_:
            warnings.warn(f"EM stopped at max_iter={self.max_iter} before reaching tol={self.tol:g}",
                          FitWarning, stacklevel=3)

    def set_parameter_covariance(self, cov: ParameterCovariance, method: str) -> MixtureOfExperts:
        """Set ``coef_cov_``, ``gate_cov_`` and ``parameter_uncertainty_`` (e.g. from a site bootstrap)."""
        k, nc = np.shape(self.coefficients_)
        coef, gate = np.asarray(cov.coef_cov, dtype=float), np.asarray(cov.gate_cov, dtype=float)
        if coef.shape != (k, nc, nc) or gate.shape != (k, 2, 2):
            raise InputError(f"expected shapes {(k, nc, nc)} and {(k, 2, 2)}, found {coef.shape} and {gate.shape}",
                             source="cov")
        self.coef_cov_, self.gate_cov_, self.parameter_uncertainty_ = coef.copy(), gate.copy(), str(method)
        self.site_var_ = getattr(self, "site_var_", 0.0)
        self._closed_form = None
        return self

    def set_site_variance(self, tau2: float) -> MixtureOfExperts:
        """Set ``site_var_`` (percent^2, >= 0): a new site's offset, added to every expert's intercept variance."""
        if not (math.isfinite(tau2) and tau2 >= 0):
            raise InputError(f"expected a variance >= 0 (percent^2), got {tau2!r}", source="tau2")
        self.site_var_ = float(tau2)
        self._closed_form = None
        return self

    def _threshold(self) -> float:
        if int(self.n_experts) != 2:
            return float("nan")
        (a0, b0), (a1, b1) = self.gate_weights_
        if a0 == a1:
            return float("nan")
        return float(self.ti_mean_ + self.ti_scale_ * (b1 - b0) / (a0 - a1))

    # ------------------------------------------------------------------ prediction
    def _check_fitted(self) -> None:
        if not hasattr(self, "coefficients_"):
            raise FitError(f"{type(self).__name__} is not fitted; call fit() or load() first")

    def closed_form(self) -> ClosedForm:
        """The fitted parameters and the exact prediction formula as a frozen value.

        See :mod:`gisslip.slip.closed_form` for the formula; ``predict``, ``predict_dist``,
        ``prob_exceeds`` and ``gate_probabilities`` all evaluate it.
        """
        self._check_fitted()
        cf = self._closed_form
        if cf is None:
            smax = float(self.slope_scale_deg_)
            coef_cov = self.coef_cov_.copy()
            coef_cov[:, 0, 0] += self.site_var_  # a new site's offset: variance of the intercept
            cf = ClosedForm(
                slope_scale_deg=smax,
                coefficients=self.coefficients_,
                sigmas=self.sigmas_,
                gate_weights=self.gate_weights_,
                ti_mean=float(self.ti_mean_),
                ti_scale=float(self.ti_scale_),
                slope_range_deg=(float(self.slope_range_deg_[0]), float(self.slope_range_deg_[1])),
                ti_range=None if self.ti_range_ is None else (float(self.ti_range_[0]), float(self.ti_range_[1])),
                constraint_range_deg=(-smax, smax),
                coef_cov=coef_cov,
                gate_cov=self.gate_cov_,
            )
            self._closed_form = cf
        return cf

    def _ti_arg(self, ti):
        if int(self.n_experts) > 1 and ti is None:
            raise InputError(f"thermal inertia is required with n_experts={self.n_experts}", source="ti")
        return ti

    def _evaluate(self, X, ti, limit_pct=None) -> Prediction:
        cf = self.closed_form()
        on_matrix = hasattr(self, "n_features_in_")
        features = split_features(X, ti, int(self.n_experts), on_matrix)
        found = features.n_features
        if on_matrix and ti is None and found is None and len(matrix_shape(X)) == 2:
            found = int(matrix_shape(X)[1])
        if on_matrix and found is not None and found != self.n_features_in_:
            raise InputError(f"X has {found} features, but {type(self).__name__} is expecting "
                             f"{self.n_features_in_} features as input", source="X")
        return evaluate(cf, features.slope_deg, self._ti_arg(features.ti), limit_pct)

    def predict(self, X=None, ti=None, *, slope_deg=None) -> np.ndarray:
        """Mixture mean slip, percent, clipped to [-100, 100].

        Parameters
        ----------
        X : array_like
            Signed slope, degrees (uphill positive), any shape, with ``ti`` given
            separately; or slope and TI together as in :meth:`fit` (an ``(n, 2)`` array or
            a DataFrame with ``slope_deg`` and ``ti``).
        ti : array_like, optional
            Thermal inertia, J m^-2 K^-1 s^-1/2, broadcast against the slope; required
            with more than one expert unless ``X`` holds it.
        slope_deg : array_like, optional
            The keyword name of ``X`` (the slope).
        """
        return self._evaluate(_one_of(X, slope_deg, "X", "slope_deg"), ti).mean

    def score(self, X, y, ti=None, sample_weight=None) -> float:
        """Coefficient of determination R^2 of :meth:`predict` on ``y`` (weighted, as scikit-learn's).

        ``1 - sum w (y - yhat)^2 / sum w (y - ybar)^2`` with ``ybar`` the weighted mean slip;
        1 for a perfect prediction, 0 for predicting the mean.
        """
        y_arr = _as_1d("y", _target(y))
        yhat = np.asarray(self.predict(X, ti), dtype=float).reshape(-1)
        if yhat.size != y_arr.size:
            raise InputError(f"expected {yhat.size} slips like X, got {y_arr.size}", source="y")
        w = np.ones(y_arr.size) if sample_weight is None else _as_1d("sample_weight", sample_weight)
        resid = float(np.sum(w * (y_arr - yhat) ** 2))
        total = float(np.sum(w * (y_arr - np.average(y_arr, weights=w)) ** 2))
        if total == 0.0:
            return 1.0 if resid == 0.0 else 0.0
        return 1.0 - resid / total

    def __sklearn_tags__(self) -> Any:
        """scikit-learn's tags of this regressor (imports scikit-learn; see :mod:`gisslip.slip.sklearn_tags`)."""
        from gisslip.slip.sklearn_tags import estimator_tags

        return estimator_tags(self)

    def predict_dist(self, slope_deg, ti=None) -> tuple[np.ndarray, np.ndarray]:
        """Mean (clipped to [-100, 100]) and standard deviation of the mixture, percent."""
        p = self._evaluate(slope_deg, ti)
        return p.mean, p.std

    def prob_exceeds(self, limit_pct, slope_deg, ti=None) -> np.ndarray:
        """Probability that slip exceeds ``limit_pct`` (percent) under the Gaussian mixture."""
        p_exceed = self._evaluate(slope_deg, ti, limit_pct).p_exceed
        assert p_exceed is not None  # a limit was given
        return p_exceed

    def most_likely_expert(self, slope_deg, ti=None) -> np.ndarray:
        """Index of the expert with the largest gate probability (int8)."""
        return self._evaluate(slope_deg, ti).expert

    def expert_means(self, slope_deg) -> np.ndarray:
        """Each expert's mean slip (unclipped), percent; shape ``slope_deg.shape + (K,)``."""
        from gisslip.slip.closed_form import expert_means

        return np.stack(expert_means(self.closed_form(), slope_deg), axis=-1)

    def gate_probabilities(self, ti) -> np.ndarray:
        """Gate probabilities ``pi_k(ti)``, shape ``ti.shape + (K,)`` (rows sum to 1)."""
        from gisslip.slip.closed_form import gate_probabilities

        cf = self.closed_form()
        ti = np.asarray(ti, dtype=float)
        return np.stack(gate_probabilities(cf, ti, ti.shape), axis=-1)

    def responsibilities(self, slope_deg, slip_pct, ti=None) -> np.ndarray:
        """Posterior expert probabilities given the measured slip (eq. 9), shape (n, K)."""
        return self._fitted_mixture_on(slope_deg, slip_pct, ti, None)[1]

    def log_likelihood(self, slope_deg, slip_pct, ti=None, sample_weight=None) -> float:
        """Weighted log-likelihood of rows under the fitted mixture (no penalty), nats."""
        return self._fitted_mixture_on(slope_deg, slip_pct, ti, sample_weight)[0]

    def _fitted_mixture_on(self, slope_deg, slip_pct, ti, sample_weight) -> tuple[float, np.ndarray]:
        """(weighted log-likelihood, responsibilities) of rows under the fitted mixture, no penalty: the
        rows checked (one value each), TI standardised as in the fit, the slope basis on its scale."""
        self._check_fitted()
        x = _as_1d("slope_deg", slope_deg)
        n = x.size
        y = _as_1d("slip_pct", slip_pct)
        w = np.ones(n) if sample_weight is None else _as_1d("sample_weight", sample_weight)
        z = None
        if int(self.n_experts) > 1:
            z = (_as_1d("ti", self._ti_arg(ti)) - self.ti_mean_) / self.ti_scale_
        for name, arr in (("slip_pct", y), ("sample_weight", w), ("ti", z)):
            if arr is not None and arr.size != n:
                raise InputError(f"expected {n} values like slope_deg, got {arr.size}", source=name)
        run = _Run(self.coefficients_, self.sigmas_, self.gate_weights_, [])
        _, ll, h = self._objective(run, slope_basis(x / self.slope_scale_deg_, int(self.degree)), y, w, z,
                                   prior=False)
        return ll, h

    def bic(self, slope_deg, slip_pct, ti=None, sample_weight=None) -> float:
        """Bayesian information criterion ``-2 logL + p ln n`` on the given rows.

        With weights, they are rescaled to sum to the number of rows ``n`` first, so a
        weighting changes the balance between rows but not the effective sample size.
        """
        x = _as_1d("slope_deg", slope_deg)
        w = None
        if sample_weight is not None:
            w = _as_1d("sample_weight", sample_weight)
            w = w * (x.size / w.sum())
        ll = self.log_likelihood(slope_deg, slip_pct, ti, w)
        return float(-2.0 * ll + self.n_parameters * math.log(x.size))

    @property
    def _pen_diag(self) -> np.ndarray:
        """The ridge's diagonal (no penalty on the intercept unless ``penalize_intercept``): of the
        hyper-parameters alone, so no fit-time state."""
        d = np.ones(int(self.degree) + 1)
        if not self.penalize_intercept:
            d[0] = 0.0
        return d

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict:
        """Versioned JSON-ready description of the fitted model (see :mod:`gisslip.slip.persist`)."""
        self._check_fitted()
        return {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "gisslip_version": gisslip_version(),
            "params": {k: (v.item() if isinstance(v, np.generic) else v) for k, v in self.get_params().items()},
            "fitted": fitted_document(self),
            "closed_form": self.closed_form().to_dict(),
        }

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the fitted model as versioned JSON (atomically; no pickle)."""
        write_text_atomic(path, json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def from_dict(cls, doc: dict, *, source: object = "model") -> MixtureOfExperts:
        """Rebuild a fitted model from :meth:`to_dict` output."""
        model = cls(**document_params(doc, cls._param_names(), source))
        try:
            model._check_params()
        except InputError as exc:
            raise SchemaError(exc.reason, source=source, field=f"params.{exc.source}") from None
        fitted = fitted_attributes(doc["fitted"], int(model.n_experts), int(model.degree), source)
        for name, value in fitted.items():
            setattr(model, name, value)
        model.slope_scale_deg_ = float(model.slope_max_deg)
        model.ti_threshold_ = model._threshold()
        model._closed_form = None
        return model

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> MixtureOfExperts:
        """Read a model written by :meth:`save`."""
        try:
            doc = json.loads(read_text_capped(path, MODEL_JSON_MAX, "model JSON"))
        except OSError as exc:
            raise InputError(f"cannot read model file ({exc.strerror})", source=path) from None
        except UnicodeDecodeError:
            raise SchemaError("expected a JSON model file, found binary (not UTF-8) content", source=path) from None
        except json.JSONDecodeError as exc:
            raise SchemaError(f"not JSON ({exc.msg} at line {exc.lineno})", source=path) from None
        return cls.from_dict(doc, source=path)
