"""The 5 % and 95 % quantiles of a two-expert Gaussian mixture, tabulated in standardized parameters.

A two-component mixture ``(1 - p) N(mu_b, s_b^2) + p N(mu_o, s_o^2)``, with ``b`` the component
of the larger standard deviation, is fixed up to location and scale by three numbers: the
other's weight ``p``, the ratio ``r = s_o / s_b`` in ``(0, 1]`` and the separation
``delta = (mu_o - mu_b) / s_b``. Its quantile is ``mu_b + s_b Q(p, delta, r)``; this module
holds ``Q`` for the 5 % level on a grid uniform in ``p`` (257 nodes over [0, 1]),
``t = delta / (|delta| + 2)`` (257 nodes over [-0.9, 0.9]: ``|delta| <= 18``) and ``r``
(17 nodes over [0.2, 1]), computed by :func:`gisslip.slip.predictive.mixture_quantile`. The
95 % quantile is the reflection, ``-Q(p, -delta, r)``, of the same table.

The risk map's kernel interpolates it trilinearly. Where the quantile jumps from one
component to the other (separated components, ``p`` near the level) trilinear interpolation
is not accurate: a grid cell in which, at any of eight interior points, it misses the solved
quantile by more than half of :data:`TOLERANCE` *and* is the quantile of a level off 5 % by
more than half of :data:`LEVEL_TOLERANCE` is marked *rough*; there, and off the grid
(``|delta| > 18`` or ``r < 0.2``), the kernel solves the quantile (safeguarded Newton from the
table's value, as the reference solves it). The bound, off rough cells: the table's value is
within :data:`TOLERANCE` (0.005) standard deviations ``s_b`` of the solved quantile, or it is
the quantile of a level within :data:`LEVEL_TOLERANCE` (0.001) of 5 % (between separated
components the density is low and a quantile ill-conditioned: a tiny change of level moves
it far); ``tests/test_riskmap_uncertainty.py`` checks it on 2e5 random points. 5 % of the
grid's cells are rough, nearly all at ``|delta| > 3``.

``python -m gisslip.riskmap.quantile_table`` rebuilds ``quantile_table.npz`` (~40 s).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

__all__ = ["QuantileTable", "load", "build", "LEVEL", "TOLERANCE", "P_NODES", "T_NODES", "R_NODES", "T_MAX",
           "DELTA_SCALE", "R_MIN", "separation_of", "FILE"]

LEVEL = 0.05
"""The tabulated level; 0.95 is its reflection."""
TOLERANCE = 0.005
"""Bound of the table's error off rough cells, in standard deviations of the wider component."""
P_NODES, T_NODES, R_NODES = 257, 257, 17
T_MAX = 0.9
DELTA_SCALE = 2.0
R_MIN = 0.2
FILE = Path(__file__).with_name("quantile_table.npz")

LEVEL_TOLERANCE = 1e-3
"""...or the table's value is the quantile of a level within this of :data:`LEVEL` (where the
mixture's density is low, between separated components, a quantile is ill-conditioned: a
tiny change of level moves it far)."""

#: Interior points (fractions of a grid cell) at which a cell's interpolation is checked.
_CHECKS = ((.5, .5, .5), (.5, .5, 0.), (.5, 0., .5), (0., .5, .5), (.25, .25, .25), (.75, .75, .75),
           (.25, .75, .5), (.75, .25, .5))


@dataclasses.dataclass(frozen=True, eq=False)
class QuantileTable:
    """``values`` (P_NODES, T_NODES, R_NODES) float32 (as stored) and ``rough`` (one less each way) uint8."""

    values: np.ndarray
    rough: np.ndarray

    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """``(pairs, rough)`` for the kernel: at each node the 5 % value and the 95 % one,
        ``-Q(p, -t, r)`` (the ``t`` axis reversed), side by side, and each cell's two rough
        flags alike, so that a cell's two quantiles read the same cache lines."""
        pairs = np.stack([self.values, -self.values[:, ::-1, :]], axis=-1).astype(np.float32)
        rough = np.stack([self.rough, self.rough[:, ::-1, :]], axis=-1).astype(np.uint8)
        return np.ascontiguousarray(pairs), np.ascontiguousarray(rough)


def separation_of(t: np.ndarray) -> np.ndarray:
    """``delta`` of a grid coordinate ``t`` (the inverse of ``t = delta / (|delta| + 2)``)."""
    return DELTA_SCALE * t / (1.0 - np.abs(t))


def axes() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The grid's nodes in ``p``, ``t`` and ``r``."""
    return np.linspace(0.0, 1.0, P_NODES), np.linspace(-T_MAX, T_MAX, T_NODES), np.linspace(R_MIN, 1.0, R_NODES)


def solved(p: np.ndarray, t: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``Q`` at grid coordinates, by the reference solver."""
    from gisslip.slip.predictive import mixture_quantile

    d = separation_of(t)
    weights = np.stack([1.0 - p, p])
    means = np.stack([np.zeros_like(d), d])
    sds = np.stack([np.ones_like(r), r])
    with np.errstate(all="ignore"):
        return mixture_quantile(weights, means, sds, LEVEL)


def level_of(p: np.ndarray, t: np.ndarray, r: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The mixture's CDF at ``q`` (grid coordinates): the level ``q`` is the quantile of."""
    from scipy.special import ndtr

    with np.errstate(all="ignore"):
        return (1.0 - p) * ndtr(q) + p * ndtr((q - separation_of(t)) / r)


def interpolate(values: np.ndarray, p: np.ndarray, t: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Trilinear interpolation of the table at grid coordinates (numpy; the kernel's twin)."""
    from scipy.interpolate import RegularGridInterpolator

    return RegularGridInterpolator(axes(), values)(np.stack([p, t, r], axis=-1))


def build() -> QuantileTable:
    """The table and its rough cells, from the reference solver (~10 s)."""
    pg, tg, rg = axes()
    values = solved(*np.meshgrid(pg, tg, rg, indexing="ij"))
    rough = np.zeros((P_NODES - 1, T_NODES - 1, R_NODES - 1), bool)
    for fp, ft, fr in _CHECKS:
        grid = np.meshgrid(pg[:-1] + fp * np.diff(pg), tg[:-1] + ft * np.diff(tg), rg[:-1] + fr * np.diff(rg),
                           indexing="ij")
        p, t, r = grid
        approx = interpolate(values, p, t, r)
        miss = np.abs(solved(p, t, r) - approx) > TOLERANCE / 2
        rough |= miss & (np.abs(level_of(p, t, r, approx) - LEVEL) > LEVEL_TOLERANCE / 2)
    return QuantileTable(values, rough.astype(np.uint8))


def load(path: Path = FILE) -> QuantileTable:
    """The table shipped with gisslip (float32 values: half the cache a float64 table takes)."""
    with np.load(path) as data:
        values, rough = data["values"], data["rough"]
        return QuantileTable(np.ascontiguousarray(values, np.float32), np.ascontiguousarray(rough, np.uint8))


def save(table: QuantileTable, path: Path = FILE) -> None:
    """Write the table (values as float32, atomically)."""
    from gisslip._atomic import atomic_path

    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, values=table.values.astype(np.float32), rough=table.rough)


if __name__ == "__main__":  # pragma: no cover - rebuilds the shipped file
    save(build())
