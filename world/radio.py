"""Radio topology and contacts from the true positions.

Small teams use one vectorised distance matrix; large ones a k-d tree (scipy), so the
cost per query grows with the number of close pairs, not with N^2."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

DENSE_MAX = 48      # up to this many robots: one dense distance matrix


_PAIRS: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _all_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Every index pair i < j of n robots, row by row (cached: the world asks each step)."""
    p = _PAIRS.get(n)
    if p is None:
        p = _PAIRS[n] = np.triu_indices(n, 1)
    return p


def _pair_d2(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Squared distances of every pair i < j (dense: for small teams)."""
    i, j = _all_pairs(len(xy))
    z = xy[:, 0] + 1j * xy[:, 1]          # complex: far fewer array operations than the columns
    d = z[i] - z[j]
    return i, j, d.real * d.real + d.imag * d.imag


def pairs_within(xy: np.ndarray, radius: float) -> np.ndarray:
    """All index pairs (i < j) closer than ``radius`` (strictly), as a K x 2 int array."""
    n = len(xy)
    if n < 2:
        return np.empty((0, 2), dtype=int)
    if n <= DENSE_MAX:
        i, j, d2 = _pair_d2(xy)
        near = d2 < radius * radius
        return np.column_stack([i[near], j[near]])
    p = cKDTree(xy).query_pairs(radius * (1 - 1e-12), output_type="ndarray")
    return p if len(p) else np.empty((0, 2), dtype=int)


def neighbour_lists(xy: np.ndarray, radius: float) -> list[list[int]]:
    """For each robot, the others closer than ``radius``, in increasing order."""
    n = len(xy)
    p = pairs_within(xy, radius)
    if not len(p):
        return [[] for _ in range(n)]
    a = np.concatenate([p[:, 0], p[:, 1]])
    b = np.concatenate([p[:, 1], p[:, 0]])
    order = np.lexsort((b, a))
    ids = b[order].tolist()
    out: list[list[int]] = []
    at = 0
    for c in np.bincount(a, minlength=n).tolist():
        out.append(ids[at:at + c])
        at += c
    return out


def close_pairs(xy: np.ndarray, within: float) -> tuple[np.ndarray, np.ndarray]:
    """The pairs (i < j) closer than ``within``, K x 2, and their centre distances."""
    n = len(xy)
    if 2 <= n <= DENSE_MAX:
        i, j, d2 = _pair_d2(xy)
        near = d2 < within * within
        if not near.any():
            return np.empty((0, 2), dtype=int), np.empty(0)
        return np.column_stack([i[near], j[near]]), np.sqrt(d2[near])
    close = pairs_within(xy, within)
    if not len(close):
        return close, np.empty(0)
    return close, np.linalg.norm(xy[close[:, 0]] - xy[close[:, 1]], axis=1)


def swept_close_pairs(xy0: np.ndarray, xy1: np.ndarray, within: float) -> tuple[np.ndarray, np.ndarray]:
    """The pairs (i < j) that came closer than ``within`` while every robot moved from
    ``xy0`` to ``xy1`` at constant speed along the straight line between them, K x 2,
    and the smallest centre distance of each over that motion (closest approach of two
    linear motions: exact for straight segments; for the short arcs of one integration
    interval the chord is off the arc by its sagitta, a fraction of a millimetre)."""
    n = len(xy0)
    if n < 2:
        return np.empty((0, 2), dtype=int), np.empty(0)
    if n <= DENSE_MAX:
        i, j = _all_pairs(n)
    else:
        disp = np.sqrt(((xy1 - xy0) ** 2).sum(-1)).max()
        cand = pairs_within(xy1, within + 2.0 * disp)       # a pair closes by at most 2 disp
        if not len(cand):
            return cand, np.empty(0)
        i, j = cand[:, 0], cand[:, 1]
    # on complex numbers (x + iy): a third of the array operations of the x, y columns
    z0 = xy0[:, 0] + 1j * xy0[:, 1]
    z1 = xy1[:, 0] + 1j * xy1[:, 1]
    p = z0[i] - z0[j]                     # relative position at the start
    q = (z1[i] - z1[j]) - p               # its change over the interval
    qq = q.real * q.real + q.imag * q.imag
    s = np.clip(-(p * q.conjugate()).real / np.where(qq > 0.0, qq, 1.0), 0.0, 1.0)
    d = np.abs(p + s * q)
    near = np.flatnonzero(d < within)
    return np.column_stack([i[near], j[near]]), d[near]


def min_separation(xy: np.ndarray, within: float) -> tuple[float, np.ndarray]:
    """Smallest centre distance among pairs closer than ``within`` (inf if none), and
    those close pairs."""
    close, d = close_pairs(xy, within)
    return (float(d.min()) if len(d) else float("inf")), close


def nearest_distance(xy: np.ndarray) -> float:
    """Smallest centre distance over all pairs (inf for fewer than two robots)."""
    n = len(xy)
    if n < 2:
        return float("inf")
    if n <= DENSE_MAX:
        return float(np.sqrt(_pair_d2(xy)[2].min()))
    d, _ = cKDTree(xy).query(xy, k=2)
    return float(d[:, 1].min())
