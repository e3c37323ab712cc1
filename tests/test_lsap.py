"""agents/lsap.py: the port gives exactly scipy's answer, and importing it leaves scipy out."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.optimize import linear_sum_assignment as scipy_lsap

from formation.agents import lsap
from formation.agents.lsap import linear_sum_assignment


@pytest.fixture(autouse=True)
def port_always(monkeypatch) -> None:
    """Every call below the size threshold runs the port, however long this file has spent
    in it (otherwise, past PORT_BUDGET, scipy would be compared with itself)."""
    monkeypatch.setattr(lsap, "PORT_BUDGET", float("inf"))


def outcome(f, cost) -> tuple:
    """What ``f(cost)`` gives, comparable across implementations: arrays as bytes with their
    dtypes, or the ValueError's message."""
    try:
        rows, cols = f(cost)
    except ValueError as e:
        return ("error", str(e))
    return (rows.dtype.str, rows.tobytes(), cols.dtype.str, cols.tobytes())


def same_as_scipy(cost) -> None:
    assert outcome(linear_sum_assignment, cost) == outcome(scipy_lsap, cost)


shapes = st.tuples(st.integers(0, 12), st.integers(0, 12))


@settings(max_examples=300, deadline=None)
@given(arrays(np.float64, shapes, elements=st.floats(-1e6, 1e6)))
def test_random_floats(cost) -> None:
    same_as_scipy(cost)


@settings(max_examples=100, deadline=None)
@given(arrays(np.float64, shapes, elements=st.floats(allow_nan=False, allow_infinity=False)))
def test_any_finite_floats(cost) -> None:  # huge spreads: overflow must go the same way too
    same_as_scipy(cost)


@settings(max_examples=400, deadline=None)
@given(arrays(np.int64, st.tuples(st.integers(1, 12), st.integers(1, 12)), elements=st.integers(0, 3)))
def test_small_integers_many_ties(cost) -> None:
    same_as_scipy(cost)


@settings(max_examples=300, deadline=None)
@given(st.integers(2, 12), st.integers(-2, 2), st.integers(0, 2**32 - 1))
def test_tenths(k, d, seed) -> None:
    # ties in exact arithmetic that rounding breaks: any change in the order of float ops shows
    # (uniform draws find these far more often than hypothesis's own, which favour simple values)
    same_as_scipy(np.random.default_rng(seed).integers(0, 10, (k, max(1, k + d))) / 10)


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 12), st.integers(1, 12), st.integers(0, 2**32 - 1))
def test_squared_distances(k, m, seed) -> None:  # what the robots solve
    rng = np.random.default_rng(seed)
    p, t = rng.integers(-3, 4, (k, 2)) * 0.5, rng.integers(-3, 4, (m, 2)) * 0.5  # on a grid: ties
    same_as_scipy(((p[:, None, :] - t[None, :, :]) ** 2).sum(-1))


@pytest.mark.parametrize("shape", [(60, 60), (40, 100), (100, 40), (70, 71), (90, 90), (30, 300)])
@pytest.mark.parametrize("ties", [False, True])
def test_larger_across_the_threshold(shape, ties) -> None:
    rng = np.random.default_rng(shape[0] * 1000 + shape[1])
    same_as_scipy(rng.integers(0, 4, shape) if ties else rng.random(shape))


@pytest.mark.parametrize("shape", [(100, 100), (30, 300), (300, 30)])
def test_port_above_the_threshold(shape, monkeypatch) -> None:  # the two paths agree where both could run
    monkeypatch.setattr(lsap, "SCIPY_ABOVE", 10**9)
    rng = np.random.default_rng(7)
    same_as_scipy(rng.random(shape))
    same_as_scipy(rng.integers(0, 4, shape))


@pytest.mark.parametrize("cost", [
    [[4, 1, 3], [2, 0, 5], [3, 2, 2]],                    # a list, ints
    np.ones((5, 5)),                                     # constant: the identity
    np.ones((3, 7)), np.ones((7, 3)),
    np.eye(4, dtype=bool),
    np.arange(12, dtype=np.float32).reshape(3, 4) / 7,
    np.asfortranarray(np.arange(20.0).reshape(4, 5) % 3),
    [[np.inf, 1.0], [1.0, np.inf]],                       # +inf is allowed where avoidable
    [[1.0, np.inf, np.inf], [np.inf, np.inf, 2.0]],
    # each decided by the order of float ops alone: in r, in r again, in the update of u
    [[0.7, 0.9], [0.9, 0.5], [0.2, 0.2], [0.5, 0.9]],
    [[0.4, 0.2, 0.1], [0.4, 0.5, 0.1], [0.7, 0.5, 0.6]],
    [[0.4, 0.3, 0.5], [0.7, 0.6, 0.9], [0.1, 0.3, 0.2]],
])
def test_special_inputs(cost) -> None:
    same_as_scipy(cost)


@pytest.mark.parametrize("cost, message", [
    (np.zeros(3), "expected a matrix"),
    (np.zeros((2, 2, 2)), "expected a matrix"),
    ([[0.0, np.nan], [1.0, 2.0]], "invalid numeric entries"),
    ([[0.0, -np.inf], [1.0, 2.0]], "invalid numeric entries"),
    ([[np.inf, np.inf], [1.0, 2.0]], "infeasible"),
    ([[np.inf]], "infeasible"),
    (np.full((3, 2), np.inf), "infeasible"),
    (np.where(np.eye(80) > 0, np.nan, 1.0), "invalid numeric entries"),  # checked before scipy runs
])
def test_bad_input(cost, message) -> None:
    with pytest.raises(ValueError, match=message):
        linear_sum_assignment(cost)
    assert outcome(linear_sum_assignment, cost) == outcome(scipy_lsap, cost)


def test_import_leaves_scipy_optimize_out() -> None:
    code = ("import sys, numpy as np; from formation.agents.lsap import linear_sum_assignment as f; "
            "f(np.random.default_rng(0).random((8, 6))); print('scipy.optimize' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_scipy_takes_over_once_the_port_has_spent_its_budget(monkeypatch) -> None:
    calls: list[tuple] = []

    def port(cost, nr, nc):
        calls.append((nr, nc))
        return real(cost, nr, nc)

    real = lsap._solve
    monkeypatch.setattr(lsap, "_solve", port)
    monkeypatch.setattr(lsap, "PORT_BUDGET", 0.0)
    monkeypatch.setattr(lsap, "_spent", 0.0)
    cost = np.random.default_rng(3).random((6, 6))
    same_as_scipy(cost)                   # the port, and its time counted
    assert calls == [(6, 6)] and lsap._spent > 0.0
    same_as_scipy(cost)                   # over the budget: scipy's
    assert calls == [(6, 6)]
