"""The nearest footprint within a distance of every cell of a block, decided square by square.

A query per cell (a nearest-footprint search, :func:`gisslip.riskmap.outlines.nearest_outline`)
made the GTS-gated map of a HiRISE-sized grid ten times slower than a THEMIS-gated one, and footprints within
50 m cover most of a traverse's scene. Most cells lie well inside one footprint's zone, so
the block is cut into squares, coarse first: a square whose centre ``c`` has its nearest
footprint ``F`` at ``d1``, and no other within ``d1 + 2r`` (``r``: from ``c`` to the
square's farthest cell centre), has ``F`` nearest for every cell (any cell ``p``:
``|pF| <= d1 + r < |pG|``), and within the distance ``d`` when ``d1 + r <= d``; a square
with no footprint within ``d + r`` has none within ``d``. Such squares are filled at
once; the others are split, down to a query per cell. A decided square has no tie in it
(``|pG| > |pF|`` strictly), so the result is the per-cell query's, cell for cell (tested
against a measure of every cell to every footprint).
"""

from __future__ import annotations

import numpy as np

from gisslip.riskmap.outlines import Outlines, nearest_outline

#: Square sides tried, in cells, coarse to fine; what they leave undecided is queried per cell.
#: Down to 2 x 2: the cells near two footprints' zones or the distance's edge, a few percent,
#: took four fifths of the time queried one by one after squares of 8 (1.7x as fast).
SQUARE_SIDES = (32, 8, 4, 2)


def _squares(r0: np.ndarray, c0: np.ndarray, side: int, step: int, height: int,
             width: int) -> tuple[np.ndarray, np.ndarray]:
    """Origins of the sub-squares of side ``step`` of squares of ``side`` at ``(r0, c0)``, inside the block."""
    k = np.arange(0, side, step)
    rr = (r0[:, None, None] + k[None, :, None]).repeat(k.size, axis=2).ravel()
    cc = (c0[:, None, None] + k[None, None, :]).repeat(k.size, axis=1).ravel()
    keep = (rr < height) & (cc < width)
    return rr[keep], cc[keep]


def _cells(r0: np.ndarray, r1: np.ndarray, c0: np.ndarray, c1: np.ndarray, side: int,
           cand: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(rows, cols, square)`` of the candidate cells of squares of at most ``side``."""
    k = np.arange(side)
    rr = (r0[:, None, None] + k[None, :, None]) + np.zeros((1, 1, side), np.intp)
    cc = (c0[:, None, None] + k[None, None, :]) + np.zeros((1, side, 1), np.intp)
    sq = np.broadcast_to(np.arange(r0.size)[:, None, None], rr.shape)
    inside = (rr < r1[:, None, None]) & (cc < c1[:, None, None])
    rr, cc, sq = rr[inside], cc[inside], sq[inside]
    keep = cand[rr, cc]
    return rr[keep], cc[keep], sq[keep]


def _occupied(cand: np.ndarray) -> dict[int, np.ndarray]:
    """For each side of :data:`SQUARE_SIDES` (powers of two): whether each square of that
    side (on its grid from the block's corner) holds a candidate cell."""
    height, width = cand.shape
    top = SQUARE_SIDES[0]
    padded = np.zeros((-(-height // top) * top, -(-width // top) * top), bool)
    padded[:height, :width] = cand
    out, level, size = {}, padded, 1
    for side in reversed(SQUARE_SIDES):
        while size < side:  # four strided views: several times faster than a reshaped any()
            level = level[0::2, 0::2] | level[1::2, 0::2] | level[0::2, 1::2] | level[1::2, 1::2]
            size *= 2
        out[side] = level
    return out


def nearest_within(outlines: Outlines, near: np.ndarray, xs: np.ndarray, ys: np.ndarray, cand: np.ndarray,
                   d: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(rows, cols, footprint)`` of the candidate cells (``cand``, a block mask) that have a
    footprint of ``near`` (indices into ``outlines``) within ``d`` of their centre (``xs`` by
    column, ``ys`` by row), with that nearest footprint (of equidistant ones, the first)."""
    height, width = cand.shape
    occupied = _occupied(cand)
    near = np.ascontiguousarray(np.sort(near), dtype=np.int64)
    out_r, out_c, out_j = [], [], []
    side = SQUARE_SIDES[0]
    r0, c0 = (a.ravel() for a in np.meshgrid(np.arange(0, height, side), np.arange(0, width, side), indexing="ij"))
    dx = abs(xs[1] - xs[0]) if xs.size > 1 else 0.0
    dy = abs(ys[1] - ys[0]) if ys.size > 1 else 0.0
    for k, side in enumerate(SQUARE_SIDES):
        r1, c1 = np.minimum(r0 + side, height), np.minimum(c0 + side, width)
        has = occupied[side][r0 // side, c0 // side]
        r0, c0, r1, c1 = r0[has], c0[has], r1[has], c1[has]
        if r0.size == 0:
            break
        reach = np.hypot((c1 - c0 - 1) * dx / 2, (r1 - r0 - 1) * dy / 2)
        # the nearest footprint of each centre, and how many lie within d1 + 2r of it
        nearest, d1, n_close = _nearest(outlines, near, 0.5 * (xs[c0] + xs[c1 - 1]), 0.5 * (ys[r0] + ys[r1 - 1]),
                                        d + reach, 2 * reach)
        empty = nearest < 0  # no footprint within d + r of the centre: none within d of any cell
        decided = (n_close == 1) & (d1 + reach <= d)  # the nearest alone decides the square
        rr, cc, sq = _cells(r0[decided], r1[decided], c0[decided], c1[decided], side, cand)
        out_r.append(rr)
        out_c.append(cc)
        out_j.append(nearest[decided][sq])
        open_ = ~(decided | empty)
        if k + 1 < len(SQUARE_SIDES):
            r0, c0 = _squares(r0[open_], c0[open_], side, SQUARE_SIDES[k + 1], height, width)
            continue
        # what the squares left: a query per candidate cell
        rr, cc, _ = _cells(r0[open_], r1[open_], c0[open_], c1[open_], side, cand)
        if rr.size:
            jj, _, _ = _nearest(outlines, near, xs[cc], ys[rr], np.full(rr.size, d), np.zeros(rr.size))
            hit = jj >= 0
            out_r.append(rr[hit])
            out_c.append(cc[hit])
            out_j.append(jj[hit])
    if not out_r:
        none = np.zeros(0, np.intp)
        return none, none, none
    return np.concatenate(out_r), np.concatenate(out_c), np.concatenate(out_j)


def _nearest(outlines: Outlines, near: np.ndarray, px: np.ndarray, py: np.ndarray, max_d: np.ndarray,
             extra: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(nearest footprint within ``max_d`` or -1, its distance, footprints within it + ``extra``) per point."""
    n = px.size
    nearest, dist, count = np.empty(n, np.int64), np.empty(n), np.empty(n, np.int64)
    o = outlines
    nearest_outline(np.ascontiguousarray(px, dtype=float), np.ascontiguousarray(py, dtype=float),
                    np.ascontiguousarray(max_d, dtype=float), np.ascontiguousarray(extra, dtype=float), near,
                    o.starts, o.ax, o.ay, o.bx, o.by, o.closed, o.boxes, nearest, dist, count)
    return nearest, dist, count
