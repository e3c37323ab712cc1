"""Agreeing where a formation goes (agents/agreement.py), without a bus or a clock: a few
robots' Agreements exchange their running sums and board lines by hand, tick by tick."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from formation.agents import placement
from formation.agents.agreement import CHOOSE, Agreement, Placed, pack, unpack
from formation.agents.board import Board
from formation.agents.config import RobotConfig
from formation.transport import messages as m
from formation.transport.messages import Entry

LINE = ((0.0, 0.0), (0.5, 0.0), (1.0, 0.0), (1.5, 0.0))
STARTS = [(0.0, 0.0), (2.0, 0.4), (1.0, 1.1), (3.0, 1.5)]
RING = {0: [1, 3], 1: [0, 2], 2: [1, 3], 3: [2, 0]}        # who hears whom


def team(starts: list[tuple[float, float]], **cfg: Any) -> list[Agreement]:
    c = RobotConfig(team="t", formations=(("line", LINE[:len(starts)]),), **cfg)
    template = [list(p) for p in c.formations[0][1]]
    return [Agreement(i, 0, c, template, s, Board(i)) for i, s in enumerate(starts)]


def agree(robots: list[Agreement], links: dict[int, list[int]], ticks: int = 2000) -> dict[int, Placed]:
    """Tick every robot, then hand each one's sums and board to its neighbours, until all
    have placed the formation."""
    placed: dict[int, Placed] = {}
    for _ in range(ticks):
        for a in robots:
            if a.me not in placed and (got := a.tick(links[a.me], {})) is not None:
                placed[a.me] = got
                a.end()
        for a in robots:
            mass = pack(a.out_sums)
            for j in links[a.me]:
                robots[j].hear(a.me, a.round, mass)
                robots[j].board.merge(a.board.lines())
        if len(placed) == len(robots):
            return placed
    raise AssertionError(f"only {sorted(placed)} placed the formation")


def test_the_team_agrees_on_the_centroid_and_the_principal_axis() -> None:
    placed = agree(team(STARTS), RING)
    cx, cy = np.mean(STARTS, axis=0)
    axis = placement.principal_axis(np.array(STARTS))
    for p in placed.values():
        pcx, pcy, qx, qy = p.placement
        assert math.hypot(pcx - cx, pcy - cy) < 1e-4
        assert placement.angle_between_lines((qx, qy), axis) < 2e-3
        assert p.report["adopted"] is False and p.report["rounds"] >= 1    # at least one power iteration
        assert (p.report["cx"], p.report["qx"]) == (pcx, qx)


def test_the_moments_take_one_round() -> None:
    placed = agree(team(STARTS, method="moments"), RING)
    axis = placement.principal_axis(np.array(STARTS))
    for p in placed.values():
        assert p.report["rounds"] == 0
        assert placement.angle_between_lines(p.placement[2:], axis) < 2e-3


def test_with_candidates_one_more_round_chooses_a_turn() -> None:
    robots = team(STARTS, candidates=4)
    placed = agree(robots, RING)
    assert all(a.round == CHOOSE and a.choosing for a in robots)
    ks = {p.report["candidate"] for p in placed.values()}
    assert len(ks) == 1                       # every robot chose the same turn
    for p in placed.values():
        assert p.report["rounds"] >= 1 and {"centroid_x", "axis_x"} <= p.report.keys()


def test_without_a_majority_a_round_never_ends() -> None:
    """A robot that counts a minority (two of three lines stale) settles its estimate but
    decides nothing: a partition's other side may be deciding otherwise."""
    a = team([(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)])[0]
    a.board.stale_after = 4.0
    a.board.merge([Entry(1, 1, 0, 0, True, False, -1, False), Entry(2, 1, 0, 0, True, False, -1, False)])
    a.board.tick(10.0)
    assert not a.board.quorum()
    assert all(a.tick([], {}) is None for _ in range(50))
    assert a.board.own.stable and a.round == 0


@pytest.mark.parametrize("ahead", [1, 2])
def test_robots_left_rounds_behind_by_the_team_carry_on_with_each_other(ahead: int) -> None:
    """A partition heals with one part a round or more behind the other: the part ahead
    has finished with the old round's sums and sends none of them.  The robots behind send
    none of theirs to it either (poured into links nobody reads, their own sums would
    shrink below what floating point can tell apart, and no neighbour's would ever count as
    news again): they settle the round between them and go on, to catch the team up."""
    robots = team(STARTS)
    behind = robots[:2]
    for a in behind:
        a.board.merge([Entry(j, 1, 0, ahead, False, False, -1, False) for j in (2, 3)])
    links = {0: [1, 2, 3], 1: [0, 2, 3]}
    least = 1.0
    for _ in range(1500):
        for a in behind:
            a.tick(links[a.me], {})
            if a.round == 0 and a.cons is not None:
                least = min(least, a.cons.weight)
                assert not {2, 3} & a.out_sums.keys()
        for a, b in (behind, behind[::-1]):
            b.hear(a.me, a.round, pack(a.out_sums))
            b.board.merge(a.board.lines())
        if all(a.round >= 1 for a in behind):
            break
    assert all(a.round >= 1 for a in behind)
    assert least > 0.1          # (poured into the links ahead, it halves at every step)


def test_sums_that_come_before_their_round_wait_for_it() -> None:
    a = team(STARTS)[0]
    a.hear(1, 0, m.Mass([9.0, 9.0], 1.0, [0, 3], [m.Sums(0, [2.0, 0.4], 0.5)]))   # (the common sums: robot 3's)
    assert a.stash == {1: ([2.0, 0.4], 0.5)}
    a.tick([1, 3], {})                        # the round starts with the mass that came early
    assert a.stash == {} and a.cons is not None and a.cons.recv == {1: [2.0, 0.4, 0.5]}
    a.hear(2, 1, m.Mass([1.0, 1.0], 0.5, [0], []))      # the next round's: kept
    a.hear(2, 5, m.Mass([1.0, 1.0], 0.5, [0], []))      # nobody's round: dropped
    assert a.stash == {2: ([1.0, 1.0], 0.5)}


def test_gather_places_the_formation_from_every_start_on_the_board() -> None:
    a = team(STARTS, method="gather", view="team")[0]
    others = [Entry(j, 1, 0, 0, True, False, -1, False, start=(0, *STARTS[j])) for j in (1, 2, 3)]
    assert a.tick([1], {}) is None            # nobody's start on my board yet
    a.board.merge(others)
    got = a.tick([1], {})
    assert got is not None and a.board.own.stable
    assert got.placement[:2] == pytest.approx(tuple(np.mean(STARTS, axis=0)), abs=1e-12)
    assert got.report["rounds"] == 0
    assert a.team_view() == dict(enumerate(STARTS))


def test_a_broadcast_carries_the_sums_its_links_share_once() -> None:
    """Every link used since the round began carries the same running sums: they go once,
    with the receivers; a link that joined late has its own; each receiver unpacks its own."""
    common, late = ([1.5, -0.25], 0.75), ([0.5, 0.0], 0.25)
    out = {1: common, 2: common, 4: late, 7: common}
    mass = pack(out)
    assert mass is not None and (mass.values, mass.weight) == ([1.5, -0.25], 0.75)
    assert mass.to == [1, 2, 4, 7] and [sm.to for sm in mass.off] == [4]
    assert {j: unpack(mass, j) for j in (1, 2, 4, 7)} == out
    assert unpack(mass, 3) is None                 # not one of its receivers: no mass for me
    assert pack({}) is None
