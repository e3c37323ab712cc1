"""Who takes which place: local Hungarian, taken/available sets, Algorithm 1.

Section III of the paper.  Robot i runs the Hungarian algorithm on what it knows — its
own position and its neighbours' — against all M target points, and claims the role it
gets; with more robots than roles it may get none, and then claims the nearest point, so
that every robot starts with a claim.  Claims travel hop by hop (the team board), giving
each robot its taken set I^t_i and available set I^a_i.  Two neighbours claiming the
same role negotiate (Algorithm 1): the robot with the higher index asks, the asked robot
decides — the closer one keeps the role, the other takes the nearest available role or,
if none is left, becomes surplus.

A robot whose task is done (it stands at its point) always keeps its role: nobody else
can be closer without the two touching, and it makes completion a one-way latch.
Ties on distance go to the lower id, so every robot applies one total order.
"""

from __future__ import annotations

import math

import numpy as np

from formation.agents.lsap import linear_sum_assignment
from formation.agents.memo import remember

_MEMO: dict[tuple, dict[int, int]] = {}
_MEMO_MAX = 64


def min_sq_assignment(p: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """The assignment of positions ``p`` (K x 2) to points ``t`` (M x 2) of least summed
    squared distance (Hungarian; K != M leaves some out): (rows, cols, its cost)."""
    cost = ((p[:, None, :] - t[None, :, :]) ** 2).sum(-1)
    rows, cols = linear_sum_assignment(cost)
    return rows, cols, float(cost[rows, cols].sum())


def optimal_roles(positions: dict[int, tuple[float, float]],
                  targets: list[tuple[float, float]]) -> dict[int, int]:
    """robot -> role of the optimal assignment of the known robots (squared distance);
    robots left out (more robots than roles) are not in it.  Memoised on its exact
    inputs: robots of one process with the same view (the team view,
    agents/agreement.py) solve it once.  Not to be changed: it is shared."""
    ids = sorted(positions)
    memo_key = (tuple((i, positions[i]) for i in ids), tuple(targets))
    roles = _MEMO.get(memo_key)
    if roles is None:
        rows, cols, _ = min_sq_assignment(np.array([positions[i] for i in ids], dtype=float),
                                          np.array(targets, dtype=float))
        roles = remember(_MEMO, memo_key, {ids[r]: int(c) for r, c in zip(rows.tolist(), cols.tolist())},
                         _MEMO_MAX)
    return roles


def local_hungarian(me: int, positions: dict[int, tuple[float, float]],
                    targets: list[tuple[float, float]]) -> int | None:
    """Role for ``me`` from the optimal assignment of the known robots; None if ``me`` is
    left out (more known robots than roles)."""
    return optimal_roles(positions, targets).get(me)


def nearest(pos: tuple[float, float], targets: list[tuple[float, float]],
            allowed: list[int] | None = None) -> int | None:
    """Index of the nearest target among ``allowed`` (all if None); ties to the lower index."""
    cands = range(len(targets)) if allowed is None else sorted(allowed)
    best, best_d = None, math.inf
    for k in cands:
        d = (targets[k][0] - pos[0]) ** 2 + (targets[k][1] - pos[1]) ** 2
        if d < best_d:
            best, best_d = k, d
    return best


def available(n_roles: int, claims: dict[int, int], me: int, exclude: int | None = None) -> list[int]:
    """I^a_i: roles that no other robot is known to claim (minus ``exclude``)."""
    taken = {r for rid, r in claims.items() if rid != me and r >= 0}
    return [k for k in range(n_roles) if k not in taken and k != exclude]


def wins(d_a: float, done_a: bool, id_a: int, d_b: float, done_b: bool, id_b: int) -> bool:
    """Algorithm 1's rule: does robot a keep the role against robot b?

    A robot that is done wins; otherwise the closer one; equal distances (within 1 um)
    go to the lower id."""
    if done_a != done_b:
        return done_a
    qa, qb = round(d_a * 1e6), round(d_b * 1e6)     # 1 um steps: a total order, ties to ids
    if qa != qb:
        return qa < qb
    return id_a < id_b


def conflict_queue(me: int, role: int | None, neighbour_claims: dict[int, int]) -> list[int]:
    """A_i of Algorithm 1: neighbours claiming my role, in descending index order."""
    if role is None:
        return []
    return sorted((j for j, r in neighbour_claims.items() if r == role and j != me), reverse=True)


# ---------------------------------------------------------------------- trading roles
# Local Hungarians on partial views and "the loser takes its nearest available role"
# leave assignments far from the best (2-4x the optimal cost at 25-100 robots).  Two
# neighbours can fix much of it by trading: robot i (holding a, or nothing) and robot j
# (holding b) trade when d(i, b)^2 + d(j, a)^2 is less than d(i, a)^2 + d(j, b)^2 by a
# margin — so every trade lowers the team's summed squared distance and trading ends.
# A robot with no role "holds" nothing: its share is just -d(i, b)^2 (and j's +d(j, b)^2).

SWAP_MARGIN = 0.01      # m^2 a trade must save


def swap_gain(pos: tuple[float, float], mine: tuple[float, float] | None,
              yours: tuple[float, float] | None) -> float:
    """One robot's share of what trading the point ``mine`` for ``yours`` saves, m^2 (None:
    no point; a robot without one adds nothing to the cost)."""
    px, py = pos
    a = 0.0 if mine is None else (mine[0] - px) ** 2 + (mine[1] - py) ** 2
    b = 0.0 if yours is None else (yours[0] - px) ** 2 + (yours[1] - py) ** 2
    return a - b
