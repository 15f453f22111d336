"""The expert M-step: a weighted ridge least-squares fit with slip non-decreasing in slope.

One :class:`MonotoneRidgeQP` is built per expert per fit and reused for every EM iteration
and every initialisation of that fit: the OSQP problem is set up once (its sparsity pattern
never changes) and later solves only ``update`` the numbers and warm start.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp
from scipy.optimize import nnls

from gisslip.errors import FitError
from gisslip.slip.values import ArrayValue

__all__ = ["MonotoneRidgeQP", "QPSolution", "derivative_matrix", "slope_basis", "OSQP_SETTINGS"]

#: OSQP settings. The defaults (1e-3) are far from the exact optimum on this problem, whose
#: 201+ derivative rows are nearly collinear; 1e-9 with polishing matches an active-set solver
#: to ~1e-12. ``polish_refine_iter`` is raised because the default 3 refinement steps leave the
#: polished KKT system unsolved often enough here for OSQP to reject the polish.
OSQP_SETTINGS: dict = dict(
    eps_abs=1e-9, eps_rel=1e-9, eps_prim_inf=1e-10, eps_dual_inf=1e-10,
    polishing=True, polish_refine_iter=20, max_iter=200_000, verbose=False, warm_starting=True,
)


def slope_basis(s: np.ndarray, degree: int) -> np.ndarray:
    """Monomial basis ``[1, s, s^2, ..., s^degree]`` (ascending) of the scaled slope ``s``.

    Parameters
    ----------
    s : ndarray
        Scaled slope ``slope_deg / slope_max_deg`` (dimensionless, 1-D).
    degree : int
        Polynomial degree M.

    Returns
    -------
    ndarray, shape (n, degree + 1)
    """
    return np.vander(np.asarray(s, dtype=float), degree + 1, increasing=True)


def derivative_matrix(grid: np.ndarray, degree: int) -> np.ndarray:
    """Rows ``d/ds [1, s, ..., s^M]`` at ``grid``: ``A @ beta`` is the slope of slip there.

    The derivative is in percent per unit of scaled slope; it has the sign of the derivative
    in degrees, which is all the monotone constraint needs.
    """
    grid = np.asarray(grid, dtype=float)
    a = np.zeros((grid.size, degree + 1))
    for j in range(1, degree + 1):
        a[:, j] = j * grid ** (j - 1)
    return a


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Silence C-level stdout: OSQP prints "Polishing not needed" even with verbose=False."""
    try:
        fd = sys.stdout.fileno() if hasattr(sys.stdout, "fileno") else 1
    except (OSError, ValueError):
        fd = 1
    try:
        sys.stdout.flush()
        saved = os.dup(fd)
    except (OSError, ValueError):
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)


@dataclass(frozen=True, eq=False)
class QPSolution(ArrayValue):
    """The solution of one M-step QP.

    Attributes
    ----------
    beta : ndarray, shape (M + 1,)
        Coefficients (ascending powers of the scaled slope), percent.
    mu : ndarray, shape (n_grid,)
        Lagrange multipliers (>= 0) of the constraints ``A beta >= 0`` in the objective
        ``0.5 beta' G beta - r' beta`` (zero when no constraint is active).
    solver : str
        ``"unconstrained"`` (the ridge solution already satisfies every constraint, so it is
        the QP optimum with zero multipliers and OSQP is not called) or ``"osqp"``.
    iterations : int
        OSQP ADMM iterations (0 when OSQP was not called).
    """

    beta: np.ndarray
    mu: np.ndarray
    solver: str
    iterations: int


class MonotoneRidgeQP:
    """Solve ``min 0.5 b'Gb - r'b  s.t.  A b >= 0`` for a stream of (G, r) of one shape.

    ``G = Phi' diag(u) Phi + ridge * D`` and ``r = Phi' diag(u) y`` for expert weights ``u``;
    ``A`` holds the derivative of the basis on ``n_grid`` points spanning ``[-1, 1]`` in the
    scaled slope, i.e. ``[-slope_max, slope_max]`` in degrees.

    Parameters
    ----------
    degree : int
        Polynomial degree M.
    n_grid : int
        Number of grid points of the derivative constraint.
    monotone : bool
        If False, the plain ridge solution is returned.

    Notes
    -----
    A solve goes: (1) Cholesky solve of the unconstrained ridge problem; if it satisfies every
    constraint it is optimal (KKT holds with zero multipliers) and is returned. (2) Otherwise
    the dual, a non-negative least-squares problem in the multipliers, is solved by
    Lawson-Hanson (``scipy.optimize.nnls``) to estimate the active set, and (3) OSQP, set up
    once and updated in place, is warm started from that primal-dual pair and solves to
    ``eps = 1e-9`` with polishing. OSQP's answer is the one returned. Without step (2) a cold
    OSQP solve at these tolerances takes ~50,000 ADMM iterations here (the constraint rows are
    nearly collinear); warm started it takes a few dozen.
    """

    def __init__(self, degree: int, n_grid: int = 201, monotone: bool = True) -> None:
        self.degree = int(degree)
        self.monotone = bool(monotone)
        self.grid = np.linspace(-1.0, 1.0, int(n_grid))
        self.A = derivative_matrix(self.grid, self.degree)
        n = self.degree + 1
        # Column-major upper triangle: the order OSQP stores a CSC upper-triangular P in.
        self._iu = (np.array([i for j in range(n) for i in range(j + 1)]),
                    np.array([j for j in range(n) for _ in range(j + 1)]))
        self._solver: osqp.OSQP | None = None
        self.n_osqp_solves = 0

    def _p_upper(self, g: np.ndarray) -> sp.csc_matrix:
        n = self.degree + 1
        # Built from explicit (row, col) pairs so zeros stay stored and the pattern is fixed.
        return sp.csc_matrix((g[self._iu], self._iu), shape=(n, n))

    def solve(self, g: np.ndarray, r: np.ndarray) -> QPSolution:
        """Solve for one (G, r); see the class notes for the steps.

        Raises
        ------
        FitError
            If ``G`` is not positive definite, or OSQP fails to reach its tolerance.
        """
        try:
            chol = np.linalg.cholesky(g)
        except np.linalg.LinAlgError:
            raise FitError("expert normal equations are singular: increase `ridge` or check that "
                           "the slopes are not all equal") from None
        beta = np.linalg.solve(g, r)
        n_grid = self.grid.size
        if not self.monotone or float(np.min(self.A @ beta)) >= 0.0:
            return QPSolution(beta, np.zeros(n_grid), "unconstrained", 0)

        # Dual of the QP: min_{mu >= 0} || L^-1 (A' mu + r) ||^2, beta = G^-1 (A' mu + r).
        # The explicit inverse of the (M+1)-square factor keeps every product a tiny matmul:
        # triangular solves with 201 right-hand sides go through threaded BLAS and cost 10-100x
        # more on a busy machine. This is only the warm start; OSQP gives the answer.
        linv = np.linalg.inv(chol)
        c = linv @ r
        b = linv @ self.A.T
        mu0, _ = nnls(b, -c, maxiter=50 * n_grid)
        beta0 = linv.T @ (b @ mu0 + c)

        # OSQP works on the problem scaled to O(1) entries; the scale drops out of the solution
        # and multiplies the multipliers.
        scale = float(np.max(np.diag(g)))
        p_data = (g / scale)[self._iu]
        q = -r / scale
        if self._solver is None:
            self._solver = osqp.OSQP()
            self._solver.setup(self._p_upper(g / scale), q, sp.csc_matrix(self.A),
                               np.zeros(n_grid), np.full(n_grid, np.inf), **OSQP_SETTINGS)
        else:
            self._solver.update(q=q, Px=p_data)
        # OSQP's multiplier of an active lower bound is negative.
        self._solver.warm_start(x=beta0, y=-mu0 / scale)
        with _quiet_stdout():
            res = self._solver.solve(raise_error=False)
        self.n_osqp_solves += 1
        if res.info.status_val != osqp.SolverStatus.OSQP_SOLVED:
            raise FitError(f"OSQP did not solve the monotone expert QP: {res.info.status}")
        mu = np.maximum(-np.asarray(res.y) * scale, 0.0)
        return QPSolution(np.asarray(res.x, dtype=float).copy(), mu, "osqp", int(res.info.iter))
