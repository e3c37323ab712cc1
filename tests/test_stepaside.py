"""Stepping aside (agents/stepaside.py), without a bus or a clock: two path robots each
in the other's way would wait for ever; held still by the guard for YIELD_AFTER, one
steps aside, to its left of the way to the nearest robot and a little back, and then
goes on."""

from __future__ import annotations

import math

import pytest

from formation.agents.config import PathConfig
from formation.agents.stepaside import ASIDE_BACK, YIELD_AFTER, YIELD_FOR, StepAside
from formation.agents.team import Out, Report
from formation.scenarios.load import build_path
from formation.scenarios.schema import PathSpec

CFG = PathConfig(team="t", path=build_path(PathSpec(kind="sine")), formations=(("one", ((0.0, 0.0),)),))
ME = (0.0, 0.0, 0.0)
AHEAD = [(0.15, 0.0)]                     # a robot right in front
ACROSS, BACK = 2.0 * CFG.diameter * math.cos(ASIDE_BACK), 2.0 * CFG.diameter * math.sin(ASIDE_BACK)


def test_held_still_for_a_while_a_robot_steps_aside_to_its_left_then_goes_on() -> None:
    out: list[Out] = []
    s = StepAside(CFG, out)
    assert s.unblock(10.0, ME, 0.1, 0.0, 0.3, AHEAD) == (0.0, 0.3)       # held still: since now
    assert s.unblock(10.0 + 0.5 * YIELD_AFTER, ME, 0.1, 0.0, 0.3, AHEAD) == (0.0, 0.3)
    assert out == []
    s.unblock(10.0 + YIELD_AFTER, ME, 0.1, 0.0, 0.3, AHEAD)
    assert out == [Report("step_aside", {"x": pytest.approx(-BACK), "y": pytest.approx(ACROSS)})]   # to the left
    v, w = s.unblock(10.1 + YIELD_AFTER, ME, 0.1, 0.0, 0.3, AHEAD)
    assert w > 0.0                            # turning left, towards the step's point
    s.unblock(10.0 + YIELD_AFTER + YIELD_FOR, ME, 0.1, 0.0, 0.3, AHEAD)     # the step is over: wait anew
    assert s.aside is None and s.blocked_since == 10.0 + YIELD_AFTER + YIELD_FOR


def test_after_a_step_aside_that_did_not_help_the_next_goes_the_other_way() -> None:
    out: list[Out] = []
    s = StepAside(CFG, out)
    s.asides = 1
    s.blocked_since = 0.0
    s.unblock(YIELD_AFTER, ME, 0.1, 0.0, 0.0, AHEAD)
    assert out[-1].data["y"] == pytest.approx(-ACROSS) and out[-1].data["x"] == pytest.approx(-BACK)


def test_a_robot_up_against_a_body_steps_away_from_it() -> None:
    """Within the guard's touch of a body, no motion that closes the gap is let through:
    straight across, the least turn towards the body held the robot still for ever."""
    body = [(CFG.diameter + 0.02, 0.0)]         # 2 cm off a body in front
    s = StepAside(CFG, [])
    s.blocked_since = 0.0
    s.unblock(YIELD_AFTER, ME, 0.1, 0.0, 0.0, body)
    ax, ay, _ = s.aside
    facing = (0.0, 0.0, math.atan2(ay, ax))     # turned towards the step's point
    v, _ = s.unblock(YIELD_AFTER + 0.5, facing, 0.1, 0.0, 0.0, body)
    assert v > 0.0


def test_moving_or_not_wanting_to_clears_the_wait() -> None:
    s = StepAside(CFG, [])
    s.unblock(0.0, ME, 0.1, 0.0, 0.0, AHEAD)
    assert s.blocked_since == 0.0
    assert s.unblock(1.0, ME, 0.1, 0.05, 0.0, AHEAD) == (0.05, 0.0) and s.blocked_since is None   # it moves
    s.unblock(2.0, ME, 0.1, 0.0, 0.0, AHEAD)
    s.clear()
    assert (s.blocked_since, s.aside, s.asides) == (None, None, 0)
    assert not math.isnan(s.unblock(3.0, ME, 0.0, 0.0, 0.0, AHEAD)[0]) and s.blocked_since is None   # wants nothing
