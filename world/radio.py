"""Radio topology and contacts from the true positions.

Small teams use one vectorised distance matrix; large ones a k-d tree (scipy), so the
cost per query grows with the number of close pairs, not with N^2."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

_DENSE_MAX = 48


def pairs_within(xy: np.ndarray, radius: float) -> np.ndarray:
    """All index pairs (i < j) closer than ``radius`` (strictly), as a K x 2 int array."""
    n = len(xy)
    if n < 2:
        return np.empty((0, 2), dtype=int)
    if n <= _DENSE_MAX:
        d2 = ((xy[:, None, :] - xy[None, :, :]) ** 2).sum(-1)
        i, j = np.nonzero(np.triu(d2 < radius * radius, 1))
        return np.column_stack([i, j])
    p = cKDTree(xy).query_pairs(radius * (1 - 1e-12), output_type="ndarray")
    return p if len(p) else np.empty((0, 2), dtype=int)


def neighbour_lists(xy: np.ndarray, radius: float) -> list[list[int]]:
    n = len(xy)
    out: list[list[int]] = [[] for _ in range(n)]
    for i, j in pairs_within(xy, radius).tolist():
        out[i].append(j)
        out[j].append(i)
    for lst in out:
        lst.sort()
    return out


def min_separation(xy: np.ndarray, within: float) -> tuple[float, np.ndarray]:
    """Smallest centre distance among pairs closer than ``within`` (inf if none), and
    those close pairs."""
    close = pairs_within(xy, within)
    if not len(close):
        return float("inf"), close
    d = np.linalg.norm(xy[close[:, 0]] - xy[close[:, 1]], axis=1)
    return float(d.min()), close


def nearest_distance(xy: np.ndarray) -> float:
    """Smallest centre distance over all pairs (inf for fewer than two robots)."""
    n = len(xy)
    if n < 2:
        return float("inf")
    if n <= _DENSE_MAX:
        d2 = ((xy[:, None, :] - xy[None, :, :]) ** 2).sum(-1)
        return float(np.sqrt(d2[np.triu_indices(n, 1)].min()))
    d, _ = cKDTree(xy).query(xy, k=2)
    return float(d[:, 1].min())
