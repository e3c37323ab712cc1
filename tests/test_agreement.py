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


@pytest.mark.parametrize("start", ["moments", "fixed"])
def test_the_team_agrees_on_the_centroid_and_the_principal_axis(start: str) -> None:
    placed = agree(team(STARTS, power_start=start), RING)
    cx, cy = np.mean(STARTS, axis=0)
    axis = placement.principal_axis(np.array(STARTS))
    for p in placed.values():
        pcx, pcy, qx, qy = p.placement
        assert math.hypot(pcx - cx, pcy - cy) < 1e-4
        assert placement.angle_between_lines((qx, qy), axis) < 2e-3
        assert p.report["adopted"] is False and p.report["rounds"] >= 1    # at least one power iteration
        assert (p.report["cx"], p.report["qx"]) == (pcx, qx)


def test_started_from_the_second_moments_one_power_round_places_the_formation() -> None:
    """q(0), the principal axis of the moments averaged in round 0, is the axis up to the
    round's precision: the first iteration moves it by less than the tolerance.  From
    (1, 0) the same team iterates several times."""
    warm = agree(team(STARTS), RING)
    cold = agree(team(STARTS, power_start="fixed"), RING)
    assert {p.report["rounds"] for p in warm.values()} == {1}
    assert min(p.report["rounds"] for p in cold.values()) > 1


def test_the_moments_axis_is_the_principal_axis_in_plain_floats() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        pts = rng.normal(size=(7, 2)) * rng.uniform(0.1, 3.0, size=2) + rng.uniform(-5, 5, size=2)
        avg = np.mean([placement.moments_input(x, y) for x, y in pts], axis=0).tolist()
        assert placement.angle_between_lines(placement.moments_axis(avg), placement.principal_axis(pts)) < 1e-6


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


@pytest.mark.parametrize("ahead", [1, 2, CHOOSE])
def test_robots_the_team_went_on_without_join_its_round_holding_no_mass(ahead: int) -> None:
    """A partition heals with one part behind the other, or a robot begins agreeing after
    the team did: neighbours past my round whose sums never reached me in it.  My estimate
    of the round is my part's, so I join the team's round at once as a relay — no mass of
    my own, passing on what my neighbours send — and send none to robots past my round
    (poured into links nobody reads, my sums would stop growing in floating point and no
    neighbour's would ever count as news again)."""
    robots = team(STARTS, candidates=4 if ahead == CHOOSE else 0)
    a = robots[0]
    a.board.merge([Entry(j, 1, 0, ahead, False, False, -1, False) for j in (2, 3)])
    assert a.tick([1, 2, 3], {}) is None
    assert a.relay and a.round == ahead and a.choosing == (ahead == CHOOSE)
    assert a.cons is not None and a.cons.weight == 0.0 and not any(a.cons.value)
    assert all(w == 0.0 for _, w in a.out_sums.values())
    # what a neighbour in the round sends is passed on: the relay's estimate is theirs
    n = len(a.cons.value)
    a.hear(2, ahead, m.Mass([1.0] * n, 0.5, [0], []))
    a.tick([1, 2, 3], {})
    assert a.cons.estimate == pytest.approx([2.0] * n)
    assert all(w > 0.0 for _, w in a.out_sums.values())


def test_a_robot_left_behind_past_round_0_joins_the_team_s_round_with_its_mass() -> None:
    """Past round 0 the centroid a robot left behind holds is the team's: it joins the
    team's round with its own values of that round (its offset from the centroid exact),
    so the placement is still every robot's — but it places nothing itself."""
    a = team(STARTS)[0]
    a.round, a.centre = 1, (1.5, 0.75)
    a.board.merge([Entry(j, 1, 0, 3, False, False, -1, False) for j in (2, 3)])
    a.tick([1, 2, 3], {})
    assert a.late and not a.relay and a.round == 3 and set(a.out_sums) == {1, 2, 3}
    assert a.cons is not None and a.cons.estimate[2:] == pytest.approx([0.0 - 1.5, 0.0 - 0.75])


def test_a_robot_that_comes_late_places_the_team_s_formation_not_its_own() -> None:
    """Robots 1-3 agree without robot 0, which comes into range mid-agreement: it takes
    part in the rounds left as a relay, every robot's placement is the centroid and axis
    of the robots whose rounds they were (1-3), and robot 0 places nothing itself — it
    adopts the team's (agents/robot.py)."""
    robots = team(STARTS)
    early = {1: [2], 2: [1, 3], 3: [2]}
    late = {0: [1, 3], 1: [0, 2], 2: [1, 3], 3: [2, 0]}
    placed: dict[int, Placed] = {}
    for t in range(3000):
        links = early if t < 40 else late
        for a in robots:
            if a.me in links and a.me not in placed and (got := a.tick(links[a.me], {})) is not None:
                placed[a.me] = got
                a.end()
        for a in robots:
            mass = pack(a.out_sums)
            for j in links.get(a.me, []):
                robots[j].hear(a.me, a.round, mass)
                robots[j].board.merge(a.board.lines())
        if t == 39:
            assert robots[1].round >= 1 and robots[0].cons is None     # the team is past round 0
        if {1, 2, 3} <= placed.keys():
            break
    assert robots[0].relay and 0 not in placed
    pts = np.array(STARTS[1:])
    cx, cy = pts.mean(axis=0)
    for p in placed.values():
        assert math.hypot(p.placement[0] - cx, p.placement[1] - cy) < 1e-4
        assert placement.angle_between_lines(p.placement[2:], placement.principal_axis(pts)) < 2e-3


def test_sums_that_come_before_their_round_wait_for_it() -> None:
    a = team(STARTS, power_start="fixed")[0]          # (round 0: the centroid alone)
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
