"""``scipy.optimize.linear_sum_assignment`` without importing ``scipy.optimize``.

Importing ``scipy.optimize`` costs about half a second of process start, and the robots
only solve small assignment problems.  This is a pure-Python port of scipy's solver
(rectangular_lsap.cpp: Crouse's shortest augmenting path, with its transpose, column
order, tie rule and floating-point evaluation order), so it returns exactly what scipy
returns.  Large matrices go to scipy itself, imported on first use, and so does every
matrix once the port has spent as long as that import takes (a long run of mid-sized
problems: scipy's C is 25-45x faster per call).  Either way the answer is the same, so
results do not depend on which path ran.
"""

from __future__ import annotations

import math
import time

import numpy as np

#: Matrices with more cells than this go to scipy.  The port is 25-45x slower per call;
#: up to this size a call takes at most ~5 ms on random points (~17 ms on adversarial
#: ones), small against the one-off ~0.5 s import; beyond it the cost grows ~n^3.
SCIPY_ABOVE = 5000
#: Seconds of solving in the port after which scipy is imported and used from then on:
#: about what its import costs.
PORT_BUDGET = 0.5

_INF = math.inf
_spent = 0.0


def linear_sum_assignment(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns (int64, rows ascending) of a least-cost assignment of ``cost``,
    identical to ``scipy.optimize.linear_sum_assignment(cost)``."""
    c = np.asarray(cost, dtype=np.float64)
    if c.ndim != 2:
        raise ValueError(f"expected a matrix (2-D array), got a {c.ndim} array")
    nr, nc = c.shape
    if nr == 0 or nc == 0:
        return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
    if not np.isfinite(c).all() and (np.isnan(c).any() or np.isneginf(c).any()):
        raise ValueError("matrix contains invalid numeric entries")
    global _spent
    if c.size > SCIPY_ABOVE or _spent > PORT_BUDGET:
        from scipy.optimize import linear_sum_assignment as _scipy_lsap

        return _scipy_lsap(c)
    t0 = time.perf_counter()
    try:
        if nc < nr:  # the solver wants at least as many columns as rows
            col4row = np.array(_solve(c.T.tolist(), nc, nr), dtype=np.int64)
            order = np.argsort(col4row)  # col4row holds distinct rows: no ties to order
            return col4row[order], order.astype(np.int64)
        return np.arange(nr, dtype=np.int64), np.array(_solve(c.tolist(), nr, nc), dtype=np.int64)
    finally:
        _spent += time.perf_counter() - t0


def _solve(cost: list[list[float]], nr: int, nc: int) -> list[int]:
    """Column of each row of ``cost`` (nr <= nc) — scipy's ``solve``, step for step."""
    u = [0.0] * nr
    v = [0.0] * nc
    path = [-1] * nc
    col4row = [-1] * nr
    row4col = [-1] * nc
    for cur in range(nr):
        # shortest augmenting path from row ``cur``
        spc = [_INF] * nc  # shortestPathCosts
        remaining = list(range(nc - 1, -1, -1))  # reversed: a constant matrix gives the identity
        sr: list[int] = []  # rows and columns the path search reached
        sc: list[int] = []
        min_val = 0.0
        i = cur
        sink = -1
        while sink == -1:
            sr.append(i)
            row = cost[i]
            ui = u[i]
            index = -1
            lowest = _INF
            for it, j in enumerate(remaining):
                r = min_val + row[j] - ui - v[j]
                s = spc[j]
                if r < s:
                    path[j] = i
                    spc[j] = s = r
                # among equal minima prefer a free column (a new sink)
                if s <= lowest and (s < lowest or row4col[j] == -1):
                    lowest = s
                    index = it
            min_val = lowest
            if min_val == _INF:
                raise ValueError("cost matrix is infeasible")
            j = remaining[index]
            if row4col[j] == -1:
                sink = j
            else:
                i = row4col[j]
            sc.append(j)
            remaining[index] = remaining[-1]
            remaining.pop()
        # update the duals
        u[cur] += min_val
        for i in sr:
            if i != cur:
                u[i] += min_val - spc[col4row[i]]
        for j in sc:
            v[j] -= min_val - spc[j]
        # augment along the path
        j = sink
        while True:
            i = path[j]
            row4col[j] = i
            col4row[i], j = j, col4row[i]
            if i == cur:
                break
    return col4row
