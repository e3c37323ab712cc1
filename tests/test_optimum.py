"""The centralised optimum (tools/study/optimum.py) and the better placement the team can agree
on (agents/placement.py: candidates), against the paper's centroid + first PCA axis."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from formation.agents import placement as P
from formation.tools.study.optimum import bottleneck, optimum, targets_of

TRIANGLE = [[0.0, 0.0], [0.45, 0.0], [0.9, 0.0], [0.675, 0.39], [0.45, 0.78], [0.225, 0.39]]
X5 = [[0.0, 0.0], [0.35, 0.35], [-0.35, 0.35], [-0.35, -0.35], [0.35, -0.35]]
CIRCLE = [[0.45 * math.cos(a), 0.45 * math.sin(a)] for a in np.arange(6) * math.pi / 3]


def _hungarian_cost(x: np.ndarray, t: np.ndarray) -> float:
    c = ((x[:, None] - t[None]) ** 2).sum(-1)
    r, k = linear_sum_assignment(c)
    return float(c[r, k].sum())


def test_optimum_recovers_a_moved_template() -> None:
    rng = np.random.default_rng(3)
    d = np.array(TRIANGLE)
    th = 1.1
    r = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    perm = rng.permutation(len(d))
    x = (d @ r.T + [2.0, -1.0])[perm]
    opt = optimum(x, d)
    assert opt.cost == pytest.approx(0.0, abs=1e-9)
    assert opt.roles == {i: int(perm[i]) for i in range(len(d))}
    assert np.allclose(targets_of(d, opt)[list(opt.roles.values())], x[list(opt.roles)], atol=1e-6)


def test_optimum_is_no_worse_than_any_turn_of_the_centroid_placement() -> None:
    rng = np.random.default_rng(4)
    for _ in range(10):
        x = rng.uniform(0, 2, size=(7, 2))
        d = np.array(X5)
        best = optimum(x, d).cost
        for th in np.linspace(0, 2 * math.pi, 37):
            t = P.place(X5, tuple(x.mean(0)), (math.cos(th), math.sin(th)))
            assert best <= _hungarian_cost(x, np.array(t)) + 1e-9


def test_bottleneck() -> None:
    x = np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0]])
    t = np.array([[0.0, 1.0], [1.0, 2.0]])
    # matchings of two of the three robots: the largest distance is at best 2 (0 -> (0,1), 1 -> (1,2))
    assert bottleneck(x, t) == pytest.approx(2.0)
    assert bottleneck(t, t) == 0.0


@pytest.mark.parametrize("tpl", [TRIANGLE, X5, CIRCLE], ids=["triangle", "X-with-a-surplus-robot", "circle"])
def test_team_choice_of_candidates_beats_the_papers_placement(tpl: list[list[float]]) -> None:
    """200 random 6-robot starts in a 2 m square, every robot hearing every other: the
    averaged shares pick a placement as good as the centralised optimum (the paper's:
    1.1-1.8x on average, measured the same way)."""
    rng = np.random.default_rng(11)
    paper, best = [], []
    for _ in range(200):
        x = rng.uniform(0, 2, size=(6, 2))
        c, ax = tuple(x.mean(0)), P.principal_axis(x)
        opt = optimum(x, np.array(tpl), coarse=72).cost
        paper.append(_hungarian_cost(x, np.array(P.place(tpl, c, ax))) / opt)
        pos = {i: (float(x[i, 0]), float(x[i, 1])) for i in range(6)}
        avg = np.mean([P.candidate_shares(i, pos, tpl, c, ax, 12) for i in range(6)], axis=0)
        _, c2, ax2, _ = P.choose_candidate(list(avg), c, ax, 12, surplus=len(tpl) < 6)
        best.append(_hungarian_cost(x, np.array(P.place(tpl, c2, ax2))) / opt)
    assert np.mean(best) < 1.01 and max(best) < 1.1
    assert np.mean(paper) > 1.08 and np.mean(best) < np.mean(paper)


@pytest.mark.parametrize("tpl", [TRIANGLE, X5, CIRCLE], ids=["triangle", "X-with-a-surplus-robot", "circle"])
def test_a_robot_with_the_whole_team_in_view_fits_the_optimum(tpl: list[list[float]]) -> None:
    """The same 200 starts, the team view's choice (agents/placement.py, fit_candidates):
    12 turns of the axis, each fitted by alternating assignment and Kabsch, from the
    robots' centroid and axis — the optimum's cost (within 1 % on average), surplus robot
    or not."""
    rng = np.random.default_rng(11)
    ratios = []
    for _ in range(200):
        x = rng.uniform(0, 2, size=(6, 2))
        c, ax = tuple(x.mean(0)), P.principal_axis(x)
        opt = optimum(x, np.array(tpl), coarse=72).cost
        pos = {i: (float(x[i, 0]), float(x[i, 1])) for i in range(6)}
        _, c2, ax2, cost = P.fit_candidates(pos, tpl, c, ax, 12)
        got = _hungarian_cost(x, np.array(P.place(tpl, c2, ax2)))
        assert got == pytest.approx(cost)
        ratios.append(got / opt)
    assert np.mean(ratios) < 1.01 and max(ratios) < 1.1


def test_with_surplus_robots_the_fit_leaves_the_centroid_of_all() -> None:
    """Three robots nearly on a line (the template), two surplus robots 1 m away pulling
    the centroid of all five off it: the fit lands on the three (the optimum's cost), the
    centroid placement costs 200 times more."""
    tpl = [[0.0, 0.0], [0.4, 0.0], [0.8, 0.0]]
    x = np.array([(0.0, 0.0), (0.4, 0.05), (0.8, 0.0), (0.3, 1.0), (0.5, 1.1)])
    pos = {i: (float(p[0]), float(p[1])) for i, p in enumerate(x)}
    c, ax = tuple(x.mean(0)), P.principal_axis(x)
    _, c2, ax2, cost = P.fit_candidates(pos, tpl, c, ax, 12)
    assert cost == pytest.approx(optimum(x, np.array(tpl)).cost, abs=1e-9)
    assert _hungarian_cost(x, np.array(P.place(tpl, c, ax))) > 200 * cost


_xy = st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0))


@settings(max_examples=60, deadline=None)
@given(robots=st.lists(_xy, min_size=2, max_size=9, unique=True), tpl=st.lists(_xy, min_size=2, max_size=9),
       count=st.integers(1, 12))
def test_the_fit_is_never_worse_than_the_placement_it_starts_from(robots, tpl, count) -> None:
    """Any robots, any template, N > M, N = M or N < M: each alternation step lowers the
    cost and turn 0 starts from the given placement, so the fit costs at most what the
    best assignment to the unfitted placement costs — and the returned cost is that of
    the returned placement."""
    x = np.array(robots)
    pos = {i: (float(p[0]), float(p[1])) for i, p in enumerate(x)}
    c, ax = (float(x[:, 0].mean()), float(x[:, 1].mean())), P.principal_axis(x)
    points = [list(p) for p in tpl]
    _, c2, ax2, cost = P.fit_candidates(pos, points, c, ax, count)
    assert cost <= _hungarian_cost(x, np.array(P.place(points, c, ax))) + 1e-9
    assert cost == pytest.approx(_hungarian_cost(x, np.array(P.place(points, c2, ax2))), abs=1e-9)
