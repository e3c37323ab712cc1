"""The centralised optimum of the placement problem (eq. 1), and the time lower bound.

    min over R, v, p of  sum_i |x_i - (R d_p(i) + v)|^2

x: N robot positions, d: M template points; with N > M only M robots take a point.  For
a fixed rotation, translation and assignment are alternated to a fixed point (each step
lowers the cost); the rotation is searched on a coarse grid and the best few refined.
This is what an all-knowing planner would do (the "optimal" baseline of the benchmark,
tools/study/bench.py) and what every other method's displacement cost is measured against.

The lower bound on the time to complete a formation: the bottleneck assignment of the
robots to the targets they finally took — the smallest possible largest distance any
robot must cover — divided by v_max.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import maximum_bipartite_matching


@dataclass(frozen=True)
class Optimum:
    cost: float                  # sum of squared distances, m^2
    theta: float                 # rad: the template turned by this about its centroid ...
    shift: tuple[float, float]   # ... then its centroid moved here
    roles: dict[int, int]        # robot -> point


def _rot(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def _at(x: np.ndarray, d: np.ndarray, theta: float) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Best cost for one rotation: (cost, v, robots, points)."""
    rd = (d - d.mean(0)) @ _rot(theta).T
    v = x.mean(0) - rd.mean(0)
    prev = None
    for _ in range(20):
        diff = x[:, None, :] - (rd[None, :, :] + v)
        ri, ci = linear_sum_assignment(np.einsum("ijk,ijk->ij", diff, diff))
        v = x[ri].mean(0) - rd[ci].mean(0)
        key = (ri.tobytes(), ci.tobytes())
        if key == prev:
            break
        prev = key
    return float(((x[ri] - (rd[ci] + v)) ** 2).sum()), v, ri, ci


def optimum(x: np.ndarray, d: np.ndarray, coarse: int = 120, keep: int = 4, fine: int = 15) -> Optimum:
    """The centralised optimum for robots ``x`` (N, 2) and template ``d`` (M, 2)."""
    x = np.asarray(x, dtype=float)
    d = np.asarray(d, dtype=float)
    step = 2 * math.pi / coarse
    grid = sorted((_at(x, d, th)[0], th) for th in np.arange(coarse) * step)
    best: tuple[float, float] = grid[0]
    for _, th in grid[:keep]:
        for t in np.linspace(th - step, th + step, fine):
            c = _at(x, d, float(t))[0]
            if c < best[0]:
                best = (c, float(t))
    cost, v, ri, ci = _at(x, d, best[1])
    for _ in range(5):          # then the exact best turn for that assignment (Kabsch), while it helps
        a = d[ci] - d.mean(0)
        a = a - a.mean(0)
        b = x[ri] - x[ri].mean(0)
        th = math.atan2(float((a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]).sum()), float((a * b).sum()))
        c2, v2, r2, k2 = _at(x, d, th)
        if c2 >= cost - 1e-15:
            break
        cost, v, ri, ci, best = c2, v2, r2, k2, (c2, th)
    return Optimum(cost=cost, theta=best[1], shift=(float(v[0]), float(v[1])),
                   roles={int(r): int(c) for r, c in zip(ri, ci)})


def targets_of(d: np.ndarray, opt: Optimum) -> np.ndarray:
    """The template's points where the optimum puts them, (M, 2)."""
    d = np.asarray(d, dtype=float)
    return (d - d.mean(0)) @ _rot(opt.theta).T + np.asarray(opt.shift)


def bottleneck(x: np.ndarray, targets: np.ndarray) -> float:
    """Smallest possible largest distance when robots ``x`` are matched to all ``targets``."""
    x = np.asarray(x, dtype=float)
    targets = np.asarray(targets, dtype=float)
    dist = np.linalg.norm(x[:, None, :] - targets[None, :, :], axis=-1)
    values = np.unique(dist)
    need = min(len(x), len(targets))
    lo, hi = 0, len(values) - 1
    while lo < hi:
        mid = (lo + hi) // 2
        matched = (maximum_bipartite_matching(csr_matrix(dist <= values[mid]), perm_type="column") >= 0).sum()
        if matched >= need:
            hi = mid
        else:
            lo = mid + 1
    return float(values[lo])
