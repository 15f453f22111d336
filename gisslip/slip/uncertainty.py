"""Parameter uncertainty of a fitted mixture of experts (issue 24).

Two estimates of the covariance of the experts' coefficients and of the gate, both in the
closed-form basis (ascending powers of the scaled slope; the gate relative to expert 0's):

* :func:`laplace_covariance`: the Laplace approximation of the EM fit, the inverse of the
  negative Hessian of the penalised log-likelihood at the optimum. The parameters are
  ``beta`` (K x (M+1)), ``log sigma`` (K) and the gate relative to expert 0,
  ``d_k = V_k - V_0`` (K-1 x 2; a softmax only sees differences of logits, and the fit's
  gate is the representative of ``d`` that minimises the L2 penalty, ``V = P [0; d]`` with
  ``P`` the centring matrix). The Hessian is the central difference of the analytic
  gradient. Weights are rescaled to sum to the number of rows, so resampling reweights the
  rows without inventing data (the convention of ``MixtureOfExperts.bic``). Monotone
  constraints are ignored (the Gaussian is over the unconstrained space: conservative where a
  constraint binds). It assumes independent drives.
* :func:`gisslip.slip.bootstrap.site_bootstrap`: refits on sites drawn with replacement; the spread of the refits'
  parameters. It carries the between-site variation the Laplace approximation cannot see
  (drives of one site share their sand), at the price of many fits.

``docs/slip.md`` says which is calibrated on the sample and on the generator, and why.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = ["ParameterCovariance", "laplace_covariance", "zero_covariance"]

_LOG_2PI = math.log(2.0 * math.pi)


class ParameterCovariance(NamedTuple):
    """Covariances in the closed-form basis."""

    coef_cov: np.ndarray
    """(K, M+1, M+1): each expert's coefficients, percent^2."""
    gate_cov: np.ndarray
    """(K, 2, 2): each expert's gate ``[w_z, bias]`` relative to expert 0's (``gate_cov[0] = 0``)."""


def zero_covariance(n_experts: int, degree: int) -> ParameterCovariance:
    """Zeros of the right shapes (parameters taken as exact)."""
    nc = degree + 1
    return ParameterCovariance(np.zeros((n_experts, nc, nc)), np.zeros((n_experts, 2, 2)))


class _Penalty(NamedTuple):
    ridge: float
    pen_diag: np.ndarray
    slip_var: float
    gate_l2: float


def _gradient(theta: np.ndarray, phi: np.ndarray, y: np.ndarray, z: np.ndarray | None, w: np.ndarray,
              k: int, pen: _Penalty) -> np.ndarray:
    """Gradient of the penalised log-likelihood in ``[beta, log sigma, d]``, for a batch ``theta`` (B, P).

    Arrays are laid out (n, B, K) so that every product over rows is one matrix product.
    """
    n, nc = phi.shape
    b = theta.shape[0]
    beta = theta[:, :k * nc].reshape(b, k, nc)
    logs = theta[:, k * nc:k * nc + k]
    sigma = np.exp(logs)                                                   # (B, K)
    r = (y[:, None, None] - (phi @ beta.reshape(b * k, nc).T).reshape(n, b, k)) / sigma
    joint = -0.5 * _LOG_2PI - logs - 0.5 * r * r                           # (n, B, K)
    if k > 1:
        assert z is not None
        v = np.concatenate([np.zeros((b, 1, 2)), theta[:, k * nc + k:].reshape(b, k - 1, 2)], axis=1)
        xz = np.stack([z, np.ones_like(z)], axis=1)                        # (n, 2)
        eta = (xz @ v.reshape(b * k, 2).T).reshape(n, b, k)
        eta -= eta.max(axis=2, keepdims=True)
        logpi = eta - np.log(np.exp(eta).sum(axis=2, keepdims=True))
        joint = joint + logpi
    h = np.exp(joint - joint.max(axis=2, keepdims=True))
    h /= h.sum(axis=2, keepdims=True)
    wh = w[:, None, None] * h
    score = (wh * r / sigma).reshape(n, b * k)
    g_beta = (score.T @ phi).reshape(b, k, nc) - pen.ridge * pen.pen_diag * beta / pen.slip_var
    g_logs = np.sum(wh * (r * r - 1.0), axis=0)                            # (B, K)
    parts = [g_beta.reshape(b, -1), g_logs]
    if k > 1:
        resid = (wh - w[:, None, None] * np.exp(logpi)).reshape(n, b * k)
        g_gate = (resid.T @ xz).reshape(b, k, 2) - pen.gate_l2 * (v - v.mean(axis=1, keepdims=True))
        parts.append(g_gate[:, 1:].reshape(b, -1))
    return np.concatenate(parts, axis=1)


def _inverse_information(info: np.ndarray, k: int, nc: int) -> np.ndarray:
    """Inverse of the information matrix, or of its block diagonal where it is not positive definite.

    At an unconstrained optimum of the penalised objective (every fit's, the single expert's
    included: its fit alternates the coefficient and sigma steps to a joint stationary point)
    the information is positive definite and its inverse is the Laplace covariance. Where a
    monotone constraint binds hard (data that fall with slope), the fit is a constrained
    optimum, not a maximum of the unconstrained objective: moving the coefficients past the
    constraint and shrinking sigma together raises it, and the full information is indefinite
    (``b' A^-1 b > d`` for the coefficients' block ``A``, the log sigma's ``d`` and their
    coupling ``b``, which grows with the constraint's pull on the residuals). Inverting it, or
    clipping its eigenvalues, gives variances without meaning; the blocks (each expert's
    coefficients, the log sigmas, the gate) are each positive definite and their inverses are
    the conditional covariances (for an expert, the ridge least-squares one at its sigma).
    """
    vals, vecs = np.linalg.eigh(info)
    if vals.min() <= 1e-9 * max(float(vals.max()), 1e-300):
        # block ids: expert i's coefficients -> i, the log sigmas -> k, the gate -> k + 1
        blocks = np.concatenate([np.repeat(np.arange(k), nc), np.full(k, k),
                                 np.full(info.shape[0] - k * nc - k, k + 1)])
        info = np.where(blocks[:, None] == blocks[None, :], info, 0.0)
        vals, vecs = np.linalg.eigh(info)
        vals = np.maximum(vals, 1e-9 * max(float(vals.max()), 1e-300))
    return (vecs / vals) @ vecs.T


def laplace_covariance(phi: np.ndarray, y: np.ndarray, z: np.ndarray | None, w: np.ndarray,
                       beta: np.ndarray, sigma: np.ndarray, gate: np.ndarray, *, ridge: float,
                       pen_diag: np.ndarray, slip_var: float, gate_l2: float) -> ParameterCovariance:
    """Laplace approximation of the fit's parameter covariance (see the module doc).

    Parameters
    ----------
    phi : ndarray, shape (n, M+1)
        Slope basis of the training rows (constraint points included).
    y, w : ndarray, shape (n,)
        Slip (percent) and weights of the rows.
    z : ndarray, shape (n,), or None
        Standardised TI (None for one expert).
    beta, sigma, gate : ndarray
        The fitted parameters (``gate`` as fitted; only its differences from expert 0 matter).
    ridge, pen_diag, slip_var, gate_l2 :
        The fit's penalty (see ``MixtureOfExperts``).

    Returns
    -------
    ParameterCovariance
    """
    k, nc = beta.shape
    n_used = int(np.count_nonzero(w > 0))
    w = w * (n_used / float(w.sum()))
    pen = _Penalty(float(ridge), np.asarray(pen_diag, dtype=float), float(slip_var), float(gate_l2))
    parts = [beta.ravel(), np.log(sigma)]
    if k > 1:
        parts.append((gate[1:] - gate[0]).ravel())
    theta = np.concatenate(parts)
    p = theta.size
    # Central differences of the analytic gradient, all 2p perturbed points in one batch.
    steps = 1e-5 * np.maximum(1.0, np.abs(theta))
    pert = np.concatenate([theta + np.diag(steps), theta - np.diag(steps)])
    grads = _gradient(pert, phi, y, z, w, k, pen)
    hess = (grads[:p] - grads[p:]) / (2.0 * steps[:, None])
    cov = _inverse_information(-0.5 * (hess + hess.T), k, nc)
    coef_cov = np.stack([cov[i * nc:(i + 1) * nc, i * nc:(i + 1) * nc] for i in range(k)])
    gate_cov = np.zeros((k, 2, 2))
    off = k * nc + k
    for i in range(1, k):
        a = off + 2 * (i - 1)
        gate_cov[i] = cov[a:a + 2, a:a + 2]
    return ParameterCovariance(coef_cov, gate_cov)
