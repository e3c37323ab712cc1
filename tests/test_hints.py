"""Liveliness is a hint: robots and the world call a robot gone, or back, on the evidence
of its own signed traffic (transport/hints.py, world/liveness.py)."""

from __future__ import annotations

import math

from formation.transport.hints import SILENCE, GoneHints
from formation.world.liveness import SILENCE as WORLD_SILENCE
from formation.world.liveness import Liveness


def _due(h: GoneHints, now: float, heard: dict[int, float], near: set[int], live: set[int]) -> list[int]:
    return h.due(now, lambda r: heard.get(r, -math.inf), near.__contains__, live.__contains__)


def test_a_neighbour_hinted_gone_is_gone_only_once_it_is_silent() -> None:
    h = GoneHints(stale_after=4.0)
    h.gone(3, 10.0)
    heard = {3: 9.9}                                   # its last broadcast came just before the hint
    assert _due(h, 10.5, heard, {3}, {3}) == []        # not silent long enough yet
    assert _due(h, 10.0 + SILENCE, heard, {3}, {3}) == [3]
    assert h.at == {}


def test_a_forged_gone_hint_for_a_neighbour_that_keeps_talking_is_dropped() -> None:
    h = GoneHints(stale_after=4.0)
    h.gone(3, 10.0)
    for k in range(1, 30):                             # it broadcasts 10 times a second
        now = 10.0 + 0.1 * k
        assert _due(h, now, {3: now}, {3}, {3}) == []
    assert h.at == {}                                  # outlived: no longer watched


def test_a_robot_further_away_is_gone_when_its_line_leaves_the_pulse() -> None:
    h = GoneHints(stale_after=4.0)
    h.gone(7, 10.0)
    h.gone(8, 10.0)
    assert _due(h, 11.0, {}, set(), {7, 8}) == []
    assert _due(h, 12.0, {}, set(), {8}) == [7]        # 7 stopped counting on the board
    assert _due(h, 14.0, {}, set(), {8}) == []
    assert _due(h, 15.5, {}, set(), {8}) == []         # 8 outlived its hint: dropped
    assert h.at == {}


class _World:
    def __init__(self, n: int) -> None:
        self.alive = [True] * n
        self.events: list[tuple[int, str]] = []

    def fault(self, robot: int, kind: str, **data) -> None:
        self.alive[robot] = kind != "robot_down"
        self.events.append((robot, kind))


def test_the_world_records_a_death_on_a_hint_and_silent_commands_and_a_return_on_commands() -> None:
    w = _World(3)
    lv = Liveness(w.alive, w.fault)
    for k in range(10):
        lv.command(1, 0.2 * k)
    lv.hint(1, False, 1.9)                             # its process died after its last command at 1.8
    lv.check(2.5)
    assert w.events == []
    lv.check(1.9 + WORLD_SILENCE)
    assert w.events == [(1, "robot_down")]
    lv.hint(1, True, 5.0)                              # a token: not yet evidence
    lv.check(6.0)
    assert w.events == [(1, "robot_down")]
    lv.command(1, 6.1)                                 # its new process commands: it is up
    assert w.events == [(1, "robot_down"), (1, "robot_up")]


def test_a_forged_token_makes_no_fault() -> None:
    w = _World(3)
    lv = Liveness(w.alive, w.fault)
    lv.hint(0, False, 1.0)                             # a token declared and dropped by an outsider
    for k in range(40):
        lv.command(0, 1.0 + 0.1 * k)                   # robot 0 goes on commanding
        lv.check(1.0 + 0.1 * k)
    lv.hint(2, True, 2.0)                              # a token for a robot that is up anyway
    lv.hint(7, False, 2.0)                             # and for one the team does not have
    lv.check(9.0)
    assert w.events == [] and lv.forged == 1


def test_a_forged_up_token_after_a_real_death_does_not_keep_it_from_being_recorded() -> None:
    """The token went with the process; an outsider declares one on its key at once.  Its
    commands stay silent, so the world records the death all the same."""
    w = _World(3)
    lv = Liveness(w.alive, w.fault)
    for k in range(10):
        lv.command(2, 0.2 * k)
    lv.hint(2, False, 1.9)
    lv.hint(2, True, 2.0)                              # forged: no command comes with it
    lv.check(1.9 + WORLD_SILENCE)
    assert w.events == [(2, "robot_down")]
    lv.hint(2, True, 4.0)                              # nor does a token bring it back
    lv.check(5.0)
    assert w.events == [(2, "robot_down")]
