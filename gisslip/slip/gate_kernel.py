"""The compiled gate step of the mixture's EM: a weighted multinomial logistic regression by damped Newton.

:meth:`gisslip.slip.model.MixtureOfExperts._m_gate` calls :func:`gate_newton` once an EM
iteration; Table II fits the mixture about 3000 times an update (100 fits of 30 EM steps),
and in numpy each Newton step is some forty calls on arrays of a hundred rows, so the
interpreter's overhead was most of the slip report's time (2.5 of its 4.7 CPU seconds).
Compiled, the same steps in the same order take microseconds.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["gate_newton", "load"]


@numba.njit(cache=True, nogil=True)
def _value(v: np.ndarray, z: np.ndarray, w: np.ndarray, wh: np.ndarray, lam: float, pi: np.ndarray) -> float:
    """The gate's objective at ``v`` (K, 2); ``pi`` (n, K) set to the gate's probabilities."""
    n, k = wh.shape
    f = 0.0
    for t in range(n):
        top = -np.inf
        for j in range(k):
            pi[t, j] = z[t] * v[j, 0] + v[j, 1]
            top = max(top, pi[t, j])
        s = 0.0
        for j in range(k):
            s += math.exp(pi[t, j] - top)
        lse = top + math.log(s)
        for j in range(k):
            f += wh[t, j] * pi[t, j]
            pi[t, j] = math.exp(pi[t, j] - lse)
        f -= w[t] * lse
    return f - 0.5 * lam * float(np.sum(v * v))


@numba.njit(cache=True, nogil=True)
def gate_newton(v0: np.ndarray, z: np.ndarray, w: np.ndarray, h: np.ndarray, lam: float, gtol: float,
                max_steps: int) -> np.ndarray:  # numba kernel
    """The gate weights (K, 2) that maximise ``sum_t w_t sum_k h_tk log pi_k(z_t) - lam/2 ||V||^2``
    from ``v0``: damped Newton steps (halved until the objective does not drop), stopped when
    the gradient's largest entry is at most ``gtol``, a step gains less than ``1e-15`` of the
    objective, no step gains, or after ``max_steps``.

    ``pi_k(z) = softmax_k(z V[k, 0] + V[k, 1])``; z (n,), w (n,), h (n, K). Strictly concave:
    each accepted step increases the objective, all EM's monotonicity needs.
    """
    n, k = h.shape
    wh = np.empty((n, k))
    for t in range(n):
        for j in range(k):
            wh[t, j] = w[t] * h[t, j]
    v = v0.copy()
    pi = np.empty((n, k))
    pi_new = np.empty((n, k))
    f = _value(v, z, w, wh, lam, pi)
    grad = np.empty((k, 2))
    hess = np.empty((2 * k, 2 * k))
    for _ in range(max_steps):
        for j in range(k):
            g0, g1 = 0.0, 0.0
            for t in range(n):
                r = wh[t, j] - w[t] * pi[t, j]
                g0 += r * z[t]
                g1 += r
            grad[j, 0] = g0 - lam * v[j, 0]
            grad[j, 1] = g1 - lam * v[j, 1]
        if np.max(np.abs(grad)) <= gtol:
            break
        # negative Hessian: sum_t w_t (pi_tj [j == l] - pi_tj pi_tl) x_ta x_tb, x_t = (z_t, 1)
        hess[:, :] = 0.0
        for t in range(n):
            xt = (z[t], 1.0)
            for j in range(k):
                for m in range(k):
                    c = w[t] * pi[t, j] * ((1.0 if j == m else 0.0) - pi[t, m])
                    for a in range(2):
                        for b in range(2):
                            hess[2 * j + a, 2 * m + b] += c * xt[a] * xt[b]
        for d in range(2 * k):
            hess[d, d] += lam
        step = np.linalg.solve(hess, grad.reshape(-1)).reshape(k, 2)
        s = 1.0
        while True:
            f_new = _value(v + s * step, z, w, wh, lam, pi_new)
            if f_new >= f or s < 1e-10:
                break
            s *= 0.5
        if f_new < f:
            break
        done = f_new - f <= 1e-15 * max(1.0, abs(f))
        v = v + s * step
        f = f_new
        pi, pi_new = pi_new, pi
        if done:
            break
    return v


def load() -> None:
    """Load the compiled step (from numba's cache) in this process: a process that forks
    fit workers loads it once, before the fork, rather than once in each worker."""
    gate_newton(np.zeros((2, 2)), np.zeros(1), np.ones(1), np.full((1, 2), 0.5), 1.0, 1.0, 1)
