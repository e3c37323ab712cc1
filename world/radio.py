"""Radio topology and contacts from the true positions.

Small teams use one vectorised distance matrix; large ones a k-d tree (scipy, imported
only then: a small team's process never pays scipy's start-up), so the cost per query
grows with the number of close pairs, not with N^2.  ``RadioRange`` is
the world's radio model as the in-memory bus asks it, at send time.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from formation.world import plain

if TYPE_CHECKING:
    from formation.world.world import World

DENSE_MAX = 48      # up to this many robots: one dense distance matrix


_PAIRS: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _kdtree(xy: np.ndarray):
    from scipy.spatial import cKDTree  # (a large team only)

    return cKDTree(xy)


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
    if n <= plain.PAIRS_MAX:
        return plain.pairs_within(xy, radius)
    if n <= DENSE_MAX:
        i, j, d2 = _pair_d2(xy)
        near = d2 < radius * radius
        return np.column_stack([i[near], j[near]])
    p = _kdtree(xy).query_pairs(radius * (1 - 1e-12), output_type="ndarray")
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
    if n <= plain.PAIRS_MAX:
        return plain.swept_close_pairs(xy0, xy1, within)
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
    # then in reals: numpy's complex product and abs round by processor (SIMD, FMA)
    pr, pi, qr, qi = p.real, p.imag, q.real, q.imag
    qq = qr * qr + qi * qi
    s = np.clip(-(pr * qr + pi * qi) / np.where(qq > 0.0, qq, 1.0), 0.0, 1.0)
    wr, wi = pr + s * qr, pi + s * qi
    d = np.sqrt(wr * wr + wi * wi)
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
    if n <= plain.PAIRS_MAX:
        return plain.nearest_distance(xy)
    if n <= DENSE_MAX:
        return float(np.sqrt(_pair_d2(xy)[2].min()))
    d, _ = _kdtree(xy).query(xy, k=2)
    return float(d[:, 1].min())


class RadioRange:
    """The radio model the in-memory bus asks (transport/memory.py), from the true
    positions at send time: ``in_range(a, b)`` — does robot b hear robot a? — and
    ``in_range.receivers(a)``, every robot that hears a now, in increasing order.

    The world's poses are those of its last event (``World._t``, integrated lazily); since
    then no robot has moved more than v_max times the age.  So a pair farther than twice
    that from the edge of the range is judged from those poses, and only a pair near the
    edge is brought to the present (``World.position_at``): exact at any age.  Which
    robots to look at comes from candidate lists, made from the poses of one moment with
    a margin that covers the next ``CANDIDATES_FOR`` seconds (every robot, for a small
    team), so that a broadcast costs its neighbourhood, not the team."""

    __slots__ = ("world", "_xy", "_cand", "_cand_until")
    CANDIDATES_FOR = 0.1        # s a set of candidate lists serves (large teams)

    def __init__(self, world: World) -> None:
        self.world = world
        self._xy: list[list[float]] | None = None
        self._cand: list[list[int]] | None = None
        self._cand_until = -math.inf

    def moved(self) -> None:
        """The robots moved: forget the poses (the candidate lists stay valid)."""
        self._xy = None

    def __call__(self, a: int, b: int) -> bool:
        n = self.world.n
        if not (0 <= a < n and 0 <= b < n):
            return False
        return a == b or b in self.receivers(a)

    def _candidates(self, now: float) -> list[list[int]]:
        w = self.world
        if w.n <= DENSE_MAX:
            self._cand_until = math.inf
            return [[j for j in range(w.n) if j != i] for i in range(w.n)]
        # a pair can close by 2 v_max per second: who may be in range until then
        until = max(w._t, now) + self.CANDIDATES_FOR
        reach = w.sc.radio.range + 2.0 * w.sc.robots.v_max * (until - w._t)
        self._cand_until = until
        return neighbour_lists(w.poses[:, :2], reach * (1.0 + 1e-9))

    def receivers(self, a: int) -> list[int]:
        w = self.world
        if not 0 <= a < w.n:
            return []
        now = w.now()
        cand = self._cand
        if cand is None or now > self._cand_until:
            cand = self._cand = self._candidates(now)
        xy = self._xy
        if xy is None:
            xy = self._xy = w.poses[:, :2].tolist()
        r = w.sc.radio.range
        slack = 2.0 * w.sc.robots.v_max * max(0.0, now - w._t)
        sure = (r - slack) ** 2 if r > slack else -1.0      # closer: in range whatever the motion since
        maybe = (r + slack) ** 2                            # farther: out of range
        cut = w._cut_now
        xa, ya = xy[a]
        pa: tuple[float, float] | None = None
        out = []
        for b in cand[a]:
            xb, yb = xy[b]
            d2 = (xa - xb) ** 2 + (ya - yb) ** 2
            if d2 >= maybe:
                continue
            if d2 >= sure:          # near the edge: where are the two now?
                if pa is None:
                    pa = w.position_at(a, now)
                pb = w.position_at(b, now)
                if (pa[0] - pb[0]) ** 2 + (pa[1] - pb[1]) ** 2 >= r * r:
                    continue
            if cut is not None and a in cut and b in cut and cut[a] != cut[b]:
                continue
            out.append(b)
        return out
