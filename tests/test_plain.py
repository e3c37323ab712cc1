"""The small-team float paths (world/plain.py) give the very bits of the numpy paths
they stand in for: which path ran must never show in a trace."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation.world import dynamics, plain, radio

coord = st.floats(-3.0, 3.0, allow_nan=False, width=64)
team = st.integers(2, plain.PAIRS_MAX)


def _poses(draw, n: int, spread: float = 1.0) -> np.ndarray:
    xs = draw(st.lists(coord, min_size=3 * n, max_size=3 * n))
    return np.array(xs, dtype=float).reshape(n, 3) * spread


@st.composite
def motion(draw):
    n = draw(team)
    poses = _poses(draw, n)
    # robots that stand, turn on the spot, go straight, or arc; headings beyond pi
    v = np.array(draw(st.lists(st.sampled_from([0.0, 0.05, -0.1, 0.3]) | coord, min_size=n, max_size=n)))
    w = np.array(draw(st.lists(st.sampled_from([0.0, 1e-12, -2.0]) | coord, min_size=n, max_size=n)))
    dt = draw(st.sampled_from([0.0, 0.01, 0.05, 1.0 / 3.0]) | st.floats(0.0, 2.0))
    return poses, v, w, dt


def _same(a, b) -> None:
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.dtype == b.dtype
    assert a.tobytes() == b.tobytes()


@settings(max_examples=300, deadline=None)
@given(m=motion(), r=st.floats(0.05, 4.0))
def test_the_float_paths_give_numpys_bits(m, r):
    poses, v, w, dt = m
    after = dynamics.step(poses, v, w, dt)
    xy0, xy1 = poses[:, :2], after[:, :2]
    got = (after, radio.pairs_within(xy1, r), radio.nearest_distance(xy1),
           *radio.swept_close_pairs(xy0, xy1, r), radio.neighbour_lists(xy1, r))
    with pytest.MonkeyPatch.context() as mp:          # the numpy twins, whatever the size
        mp.setattr(plain, "STEP_MAX", -1)
        mp.setattr(plain, "PAIRS_MAX", -1)
        after_np = dynamics.step(poses, v, w, dt)
        want = (after_np, radio.pairs_within(xy1, r), radio.nearest_distance(xy1),
                *radio.swept_close_pairs(xy0, xy1, r), radio.neighbour_lists(xy1, r))
    for a, b in zip(got[:5], want[:5]):
        _same(a, b)
    assert got[5] == want[5]


def test_robots_on_top_of_each_other_and_apart():
    """The corner cases: two robots in one place, a pair that passes through each other,
    none in range."""
    xy0 = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [-1.0, 0.0]])
    xy1 = np.array([[0.0, 0.0], [0.0, 0.0], [-1.0, 0.0], [1.0, 0.0]])
    pairs, d = radio.swept_close_pairs(xy0, xy1, 0.2)
    assert pairs.tolist() == [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]
    assert d.tolist() == [0.0] * 6
    assert radio.nearest_distance(xy1) == 0.0
    far = np.array([[0.0, 0.0], [5.0, 0.0]])
    assert radio.pairs_within(far, 1.0).shape == (0, 2)
    p, d = radio.swept_close_pairs(far, far, 1.0)
    assert p.shape == (0, 2) and d.shape == (0,)
