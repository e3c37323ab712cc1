"""Role assignment (agents/assignment.py): local Hungarian, nearest/available sets and the
conflict rule of Algorithm 1."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation.agents import assignment as asg


def cost(p: tuple[float, float], t: tuple[float, float]) -> float:
    return (p[0] - t[0]) ** 2 + (p[1] - t[1]) ** 2


def brute_force_min(positions: dict[int, tuple[float, float]], targets: list[tuple[float, float]]) -> float:
    ids = sorted(positions)
    n, m = len(ids), len(targets)
    best = math.inf
    if n <= m:
        for roles in itertools.permutations(range(m), n):
            best = min(best, sum(cost(positions[i], targets[r]) for i, r in zip(ids, roles, strict=True)))
    else:
        for robots in itertools.permutations(ids, m):
            best = min(best, sum(cost(positions[i], targets[r]) for r, i in enumerate(robots)))
    return best


Point = tuple[float, float]


def scene(rng: np.random.Generator, n: int, m: int) -> tuple[dict[int, Point], list[Point]]:
    ids = rng.choice(20, n, replace=False).tolist()      # ids need not be 0..n-1
    positions = {i: tuple(rng.uniform(-2, 2, 2).tolist()) for i in ids}
    targets = [tuple(rng.uniform(-1, 1, 2).tolist()) for _ in range(m)]
    return positions, targets


@pytest.mark.parametrize("n, m", [(1, 1), (2, 2), (3, 3), (4, 4), (5, 5), (6, 6), (3, 5), (2, 6),
                                  (4, 2), (6, 5), (5, 3)])
@pytest.mark.parametrize("seed", range(3))
def test_local_hungarian_is_optimal(n: int, m: int, seed: int) -> None:
    rng = np.random.default_rng(1000 * n + 10 * m + seed)
    positions, targets = scene(rng, n, m)
    roles = {i: asg.local_hungarian(i, positions, targets) for i in positions}
    held = [r for r in roles.values() if r is not None]
    assert len(held) == len(set(held)) == min(n, m)        # one robot per role, nobody twice
    assert all(0 <= r < m for r in held)
    total = sum(cost(positions[i], targets[r]) for i, r in roles.items() if r is not None)
    assert total == pytest.approx(brute_force_min(positions, targets), rel=1e-12)


def test_local_hungarian_leaves_the_far_robot_out() -> None:
    targets = [(0.0, 0.0), (1.0, 0.0)]
    positions = {0: (0.1, 0.0), 1: (1.1, 0.0), 7: (9.0, 9.0)}
    assert asg.local_hungarian(7, positions, targets) is None
    assert asg.local_hungarian(0, positions, targets) == 0
    assert asg.local_hungarian(1, positions, targets) == 1


def test_local_hungarian_is_not_greedy() -> None:
    # greedy nearest would give robot 0 target 0 and robot 1 target 1 at total cost 1 + 4.41;
    # the optimum swaps them (0.81 + 1.21)
    targets = [(0.0, 0.0), (2.0, 0.0)]
    positions = {0: (1.0, 0.0), 1: (-1.1, 0.0)}
    assert asg.local_hungarian(0, positions, targets) == 1
    assert asg.local_hungarian(1, positions, targets) == 0


def test_nearest() -> None:
    targets = [(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)]
    assert asg.nearest((1.9, 0.0), targets) == 2
    assert asg.nearest((1.9, 0.0), targets, allowed=[0, 1]) == 1
    assert asg.nearest((0.5, 0.0), targets) == 0                     # tie: lower index
    assert asg.nearest((0.5, 0.0), targets, allowed=[]) is None
    assert asg.nearest((0.5, 0.0), []) is None


def test_nearest_tie_goes_to_lower_index_whatever_the_order_given() -> None:
    targets = [(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)]
    assert asg.nearest((0.5, 0.0), targets, allowed=[1, 0]) == 0


def test_available() -> None:
    claims = {0: 2, 1: 0, 3: -1, 4: 2}
    assert asg.available(4, claims, me=5) == [1, 3]
    assert asg.available(4, claims, me=1) == [0, 1, 3]       # my own claim does not count
    assert asg.available(4, claims, me=1, exclude=0) == [1, 3]
    assert asg.available(4, {}, me=0) == [0, 1, 2, 3]
    assert asg.available(2, {0: 0, 1: 1}, me=2) == []


def test_conflict_queue() -> None:
    claims = {1: 3, 4: 3, 2: 3, 5: 1, 0: 3}
    assert asg.conflict_queue(2, 3, claims) == [4, 1, 0]     # descending index, not me
    assert asg.conflict_queue(5, 1, claims) == []
    assert asg.conflict_queue(5, None, claims) == []
    assert asg.conflict_queue(9, 0, claims) == []


def test_wins_rules() -> None:
    assert asg.wins(5.0, True, 3, 0.1, False, 1)           # done beats not done, however far
    assert not asg.wins(0.1, False, 1, 5.0, True, 3)
    assert asg.wins(0.2, False, 7, 0.3, False, 1)          # closer wins
    assert not asg.wins(0.3, False, 1, 0.2, False, 7)
    assert asg.wins(0.2, False, 1, 0.2, False, 7)          # tie: lower id
    assert not asg.wins(0.2, False, 7, 0.2, False, 1)
    assert asg.wins(0.2, False, 1, 0.2 - 5e-7, False, 7)   # within 1 um is a tie
    assert asg.wins(0.0, True, 2, 0.0, True, 4)            # both done: lower id


robot = st.tuples(st.floats(0.0, 3.0, allow_nan=False), st.booleans())


@given(a=robot, b=robot, ids=st.lists(st.integers(0, 50), min_size=2, max_size=2, unique=True))
def test_wins_is_antisymmetric(a: tuple[float, bool], b: tuple[float, bool], ids: list[int]) -> None:
    ia, ib = ids
    ab = asg.wins(a[0], a[1], ia, b[0], b[1], ib)
    ba = asg.wins(b[0], b[1], ib, a[0], a[1], ia)
    assert ab != ba                           # exactly one of the two keeps the role


def test_wins_is_transitive() -> None:
    a = (0.0, False, 2)
    b = (0.7e-6, False, 1)
    c = (1.4e-6, False, 0)
    robots = [a, b, c]
    for x, y, z in itertools.permutations(robots, 3):
        if asg.wins(*x, *y) and asg.wins(*y, *z):
            assert asg.wins(*x, *z)


# -- Algorithm 1, simulated: claims collide, neighbours resolve them pairwise --

def resolve(positions: list[Point], targets: list[Point], claims: dict[int, int | None], done: set[int],
            order: list[int]) -> tuple[dict[int, int | None], int]:
    """Apply Algorithm 1 until nobody's role is claimed twice.  Robots act in ``order``;
    for each conflict the higher index asks, the asked robot decides with ``wins``, and
    the loser takes the nearest available role or becomes surplus (None)."""
    claims = dict(claims)
    rounds = 0
    changed = True
    while changed:
        changed = False
        rounds += 1
        assert rounds < 10 * len(positions) * (len(targets) + 1), "resolution does not terminate"
        for i in order:
            others = {j: r for j, r in claims.items() if r is not None}
            for k in asg.conflict_queue(i, claims[i], others):
                if k < i:
                    continue                    # the higher index asks (Section III)
                role = claims[i]
                assert role is not None
                t = targets[role]
                d_i, d_k = math.dist(positions[i], t), math.dist(positions[k], t)
                loser = k if asg.wins(d_i, i in done, i, d_k, k in done, k) else i
                winner = i if loser == k else k
                assert loser not in done
                d_win, d_lose = (d_i, d_k) if winner == i else (d_k, d_i)
                assert winner in done or d_win <= d_lose + 1e-6       # the closer one keeps it
                free = asg.available(len(targets), {j: r for j, r in claims.items() if r is not None},
                                     loser, exclude=role)
                claims[loser] = asg.nearest(positions[loser], targets, free)
                changed = True
                break
            if changed:
                break
    return claims, rounds


@st.composite
def contested(draw):
    n = draw(st.integers(2, 8))
    m = draw(st.integers(1, 7))
    coord = st.floats(-2.0, 2.0, allow_nan=False)
    targets = draw(st.lists(st.tuples(coord, coord), min_size=m, max_size=m,
                            unique_by=lambda p: (round(p[0], 3), round(p[1], 3))))
    positions = draw(st.lists(st.tuples(coord, coord), min_size=n, max_size=n))
    claims: dict[int, int | None] = {i: draw(st.integers(0, m - 1)) for i in range(n)}
    # some robots already stand at their point (task done): distinct roles, on the point
    n_done = draw(st.integers(0, min(n, m) // 2))
    done_robots = draw(st.permutations(range(n)))[:n_done]
    done_roles = draw(st.permutations(range(m)))[:n_done]
    for i, r in zip(done_robots, done_roles, strict=True):
        claims[i] = r
        positions[i] = targets[r]
    order = draw(st.permutations(range(n)))
    return positions, targets, claims, set(done_robots), order


@settings(max_examples=300, deadline=None)
@given(contested())
def test_algorithm1_resolves_every_conflict(case) -> None:
    positions, targets, claims, done, order = case
    final, _ = resolve(positions, targets, claims, done, order)
    held = [r for r in final.values() if r is not None]
    assert len(held) == len(set(held))                    # no role held twice
    n, m = len(positions), len(targets)
    if n <= m:
        assert None not in final.values()                 # everybody has a role
    else:
        assert sorted(held) == list(range(m))             # every role is held; the rest are surplus
        assert sum(r is None for r in final.values()) == n - m
    for i in done:
        assert final[i] == claims[i]                      # a finished robot never loses its role
