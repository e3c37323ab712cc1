"""The PI dynamic-consensus estimator of eq. 11 (agents/sequencing.py): every z_i tracks
the share of robots not yet done."""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np
import pytest

from formation.agents.sequencing import PIEstimator

RING = [[1, 4], [0, 2], [1, 3], [2, 4], [3, 0]]
PATH = [[1], [0, 2], [1, 3], [2]]


def complete(n: int) -> list[list[int]]:
    return [[j for j in range(n) if j != i] for i in range(n)]


def run(nbrs: list[list[int]], w_of: Callable[[float], list[float]], seconds: float, dt: float = 0.1,
        k_z: float = 0.5) -> list[tuple[float, list[float], float]]:
    """All robots step together, each with its neighbours' z and eta of the previous step.
    Returns (t, [z_i], mean w) after every step."""
    est = [PIEstimator(w0, k_z) for w0 in w_of(0.0)]
    out = []
    for s in range(int(round(seconds / dt))):
        w = w_of(s * dt)
        zs, etas = [e.z for e in est], [e.eta for e in est]
        for i, e in enumerate(est):
            e.step(dt, w[i], [zs[j] for j in nbrs[i]], [etas[j] for j in nbrs[i]])
        out.append(((s + 1) * dt, [e.z for e in est], float(np.mean(w))))
    return out


def finishing(times: list[float]) -> Callable[[float], list[float]]:
    """w_i = 1 until robot i's task is done at times[i], then 0."""
    return lambda t: [0.0 if t >= f else 1.0 for f in times]


def test_starts_at_own_w() -> None:
    assert PIEstimator().z == 1.0
    assert PIEstimator().eta == 0.0
    assert PIEstimator(w0=0.0).z == 0.0


def test_all_unfinished_stays_at_one() -> None:
    for _, z, _ in run(RING, lambda t: [1.0] * 5, 20.0):
        assert z == pytest.approx([1.0] * 5, abs=1e-12)


@pytest.mark.parametrize("nbrs", [RING, PATH], ids=["ring", "path"])
def test_tracks_share_of_unfinished_robots_as_they_finish_one_by_one(nbrs: list[list[int]]) -> None:
    n = len(nbrs)
    finish = [15.0 + 20.0 * k for k in range(n)]
    trace = run(nbrs, finishing(finish), finish[-1] + 20.0)
    for k, f in enumerate(finish):
        # settled, just before the next robot finishes
        settle = (finish[k + 1] if k + 1 < n else f + 20.0) - 0.05
        t, z, share = min(trace, key=lambda r: abs(r[0] - settle))
        assert share == pytest.approx((n - k - 1) / n)
        assert z == pytest.approx([share] * n, abs=0.02), (t, z)
    # before anyone finished, everyone says "all unfinished"
    assert trace[int(14.0 / 0.1)][1] == pytest.approx([1.0] * n)


def test_estimate_falls_as_robots_finish() -> None:
    """Not only at the end: each robot's z is lower after every finish than before."""
    finish = [10.0, 30.0, 50.0, 70.0, 90.0]
    trace = run(RING, finishing(finish), 110.0)
    marks = [trace[int(round(f / 0.1)) - 1][1] for f in finish] + [trace[-1][1]]
    for before, after in itertools.pairwise(marks):
        assert all(a < b for a, b in zip(after, before, strict=True))


def test_converges_to_exact_average_for_constant_inputs() -> None:
    """The integral state removes the bias a proportional-only estimator would have."""
    w = [1.0, 0.0, 1.0, 0.0, 0.0]
    trace = run(RING, lambda t: w, 200.0)
    assert trace[-1][1] == pytest.approx([0.4] * 5, abs=1e-6)


def test_dense_graph_with_coarse_steps_stays_bounded_and_converges() -> None:
    n = 8
    finish = [5.0 * (k + 1) for k in range(n)]
    trace = run(complete(n), finishing(finish), 80.0, dt=0.1)
    peak = max(max(abs(v) for v in z) for _, z, _ in trace)
    assert peak <= 1.0 + 1e-9
    assert trace[-1][1] == pytest.approx([0.0] * n, abs=1e-3)


def test_lone_robot_converges_to_its_own_w_even_with_a_huge_step() -> None:
    e = PIEstimator(w0=1.0, k_z=0.5)
    z = e.step(100.0, 0.0, [], [])      # sub-stepped: no overshoot to negative values
    assert z == e.z
    assert 0.0 <= z < 1e-6


def test_large_step_is_sub_stepped_for_a_well_connected_robot() -> None:
    """One call with dt = 1 s and 20 neighbours must not explode (explicit Euler with one
    step would multiply by 1 - 20 - 0.5)."""
    e = PIEstimator(w0=1.0)
    z = e.step(1.0, 1.0, [0.0] * 20, [0.0] * 20)
    assert 0.0 <= z <= 1.0
