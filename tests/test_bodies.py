"""Robots in the way and the bodies of dead ones (agents/bodies.py), without a bus or a
clock: a robot that died before another came into its range lies where it fell; the
proximity sensor sees it, no broadcast accounts for it, and a point it stands on must
count as blocked — or the robot holding that point drives at it for ever."""

from __future__ import annotations

import pytest

from formation.agents.board import Board
from formation.agents.bodies import SILENT_AFTER, STANDING, UNHEARD, Bodies, blocking
from formation.agents.config import RobotConfig
from formation.agents.team import Peer, Peers, Report
from formation.transport.messages import Entry

POINTS = [(0.0, 0.0), (1.0, 0.0)]
CFG = RobotConfig(team="t", formations=(("pair", tuple(POINTS)),))
POS = (-0.09, 0.0)                         # kept 9 cm short of point 0 ...


def peer(x: float, y: float, t: float, v: float = 0.0, seq: int = 1) -> Peer:
    return Peer(x, y, 0.0, v, t, t, 0, 1.0, 0.0, seq)


@pytest.fixture
def bodies() -> Bodies:
    b = Bodies(0, CFG, Board(0, stale_after=CFG.stale_after), Peers(), [])
    b.nearby = [(0.07, 0.0)]               # ... by a robot standing 7 cm past it
    return b


def test_a_robot_sensed_on_my_point_that_nobody_hears_becomes_a_body_after_the_stale_window(bodies) -> None:
    stale = CFG.stale_after
    bodies.watch(10.0, POS, POINTS[0], 0)
    bodies.watch(10.0 + 0.5 * stale, POS, POINTS[0], 0)
    assert bodies.ghosts == [] and bodies.roles(POINTS, 15.0) == {}      # not yet: it may be a robot I miss
    bodies.watch(10.0 + stale, POS, POINTS[0], 0)
    assert bodies.ghosts == [(0.07, 0.0)]
    assert bodies.roles(POINTS, 15.0) == {0: UNHEARD}                     # point 0 is blocked
    assert bodies.out == [Report("body_sensed", {"x": 0.07, "y": 0.0, "role": 0})]   # and the trace says so


def test_a_robot_i_hear_there_is_no_body(bodies) -> None:
    for t in (10.0, 20.0, 30.0):
        bodies.peers.put(1, peer(0.07, 0.0, t, seq=int(t)))               # it broadcasts
        bodies.board.merge([Entry(1, int(t), 0, 0, False, False, 0, True)])
        bodies.watch(t, POS, POINTS[0], 0)
    assert bodies.ghosts == [] and bodies.roles(POINTS, 30.0) == {}


def test_nothing_is_watched_without_a_point(bodies) -> None:
    """Done on my point (or holding none), a robot sensed there is nobody's concern."""
    for t in (10.0, 20.0):
        bodies.watch(t, POS, None, 0)
    assert bodies.ghosts == [] and bodies.unexplained == []


def test_a_body_no_longer_sensed_where_it_lay_is_forgotten(bodies) -> None:
    bodies.ghosts = [(0.07, 0.0)]
    bodies.nearby = []                     # close enough to sense it, and nothing there
    bodies.watch(50.0, POS, None, 0)       # (watching my point or not, the memory is checked)
    assert bodies.ghosts == []


def test_a_silent_robot_with_a_stale_line_is_a_body_only_when_absence_can_be_judged(bodies) -> None:
    """Robot 1 fell silent on point 1; robot 2 I hear lately.  Once 1's line is stale, its
    body blocks point 1 — but not when I am the one cut off (nobody heard lately)."""
    b = bodies.board
    bodies.peers.put(1, peer(1.02, 0.0, 0.0))
    bodies.peers.put(2, peer(3.0, 0.0, 0.0))
    b.merge([Entry(1, 1, 0, 0, False, False, 1, True), Entry(2, 1, 0, 0, False, False, -1, False)])
    b.tick(5.0)                            # both lines stale ...
    b.merge([Entry(2, 2, 0, 0, False, False, -1, False)])      # ... robot 2's advances again
    assert b.stale_robots() == {1} and b.quorum()
    bodies.peers.put(2, peer(3.0, 0.0, 4.9, seq=2))
    assert bodies.absence_trusted(5.0) and bodies.roles(POINTS, 5.0) == {1: 1}
    assert not bodies.absence_trusted(4.9 + SILENT_AFTER)       # nobody heard for SILENT_AFTER: me
    assert bodies.roles(POINTS, 4.9 + SILENT_AFTER) == {}
    assert bodies.roles(POINTS, 5.0, trusted=False) == {}


def test_obstacles_are_the_sensed_the_heard_and_the_dead_once_each(bodies) -> None:
    bodies.nearby = [(0.2, 0.0)]
    bodies.peers.put(1, peer(0.21, 0.0, 10.0))           # heard, and sensed: counted once (the sensor's)
    bodies.peers.put(2, peer(2.0, 0.0, 10.0, v=0.1))     # heard: where it is now, moved on
    bodies.peers.put(3, peer(-2.0, 0.0, 0.0))            # silent long, its line not on the board: dead
    got = bodies.obstacles(10.2, (0.0, 0.0))
    assert got == [(0.2, 0.0), (pytest.approx(2.02), 0.0), (-2.0, 0.0)]
    assert bodies.standing(10.2) == [(0.21, 0.0), (-2.0, 0.0)]    # robot 2 moves faster than STANDING
    assert 0.1 > STANDING * CFG.v_max


@pytest.mark.parametrize(("off", "blocks"), [(-0.005, True), (0.005, False)])
def test_a_body_blocks_a_point_only_nearer_than_a_robot_could_drive_onto_it(bodies, off: float, blocks: bool) -> None:
    """Robot 1, dead (its line stale, robot 2 heard lately), lies ``off`` the edge of
    ``blocking`` round point 1: within it nobody could drive onto the point (tests/test_control.py) and it is
    blocked; beyond, it is free for a robot to take."""
    b = bodies.board
    bodies.peers.put(1, peer(1.0 + blocking(CFG.diameter) + off, 0.0, 0.0))
    bodies.peers.put(2, peer(3.0, 0.0, 0.0))
    b.merge([Entry(1, 1, 0, 0, False, False, 1, False), Entry(2, 1, 0, 0, False, False, -1, False)])
    b.tick(5.0)
    b.merge([Entry(2, 2, 0, 0, False, False, -1, False)])
    bodies.peers.put(2, peer(3.0, 0.0, 4.9, seq=2))
    assert bodies.roles(POINTS, 5.0) == ({1: 1} if blocks else {})


def test_a_stale_robot_not_known_dead_stops_filling_its_point_once_it_would_have_left(bodies) -> None:
    """Robot 1 fell silent on point 1 and nobody in its radio range found it dead: a
    partition's other side, perhaps.  Cut off, a robot done on its point leaves it after
    STILL_THERE s (agents/regroup.py), so its point stays blocked that long, then
    is free; known dead (silent in radio range), its body blocks it for good."""
    from formation.agents.regroup import STILL_THERE

    b = bodies.board
    bodies.peers.put(1, peer(1.02, 0.0, 0.0))
    b.merge([Entry(1, 1, 0, 0, False, False, 1, True), Entry(2, 1, 0, 0, False, False, -1, False)])
    t = 1.0
    while t < 5.0 + STILL_THERE + 2.0:      # robot 2 I hear all along; 1 lapses at 4-5 s
        b.tick(t)
        b.merge([Entry(2, int(t) + 1, 0, 0, False, False, -1, False)])
        bodies.peers.put(2, peer(3.0, 0.0, t, seq=int(t) + 1))
        if t == 6.0:
            assert b.stale_robots() == {1} and bodies.roles(POINTS, t) == {1: 1}
        t += 1.0
    assert b.stale_robots() == {1} and bodies.roles(POINTS, t) == {}
    b.forget(1)                                    # found dead: its body is there for good
    assert bodies.roles(POINTS, t) == {1: 1}


def test_a_body_off_a_point_blocks_it_without_holding_it_until_the_formation_moves_onto_it(bodies) -> None:
    """Robot 1 died 8 cm short of point 1 (known dead: gone), in my sensor's view.  No robot
    can stand on point 1, and the body, beyond OFF_POINT tolerances of it, does not fill
    it: ``off_point`` says where the body lies, for the team to move the formation onto it.
    Moved once already, or OFF_POINT_WAIT s after it died, the body holds the point."""
    from formation.agents.bodies import OFF_POINT_WAIT

    b = bodies.board
    bodies.peers.put(1, peer(0.93, 0.0, 0.0))            # last heard 7 cm short, went on 1 cm
    b.merge([Entry(1, 1, 0, 0, False, False, 1, False)])
    b.tick(2.0)
    b.forget(1)                                           # silent in radio range: dead
    bodies.nearby = [(0.92, 0.0)]
    blocked = bodies.roles(POINTS, 3.0)
    assert blocked == {1: 1}
    assert bodies.holding(blocked, POINTS, 3.0, moved=False) == {}
    k, at = bodies.off_point(blocked, POINTS, 3.0)
    assert k == 1 and at == (0.92, 0.0)
    assert bodies.holding(blocked, POINTS, 3.0, moved=True) == {1: 1}
    assert bodies.holding(blocked, POINTS, 2.0 + OFF_POINT_WAIT, moved=False) == {1: 1}
    moved = [(x - 0.08, y) for x, y in POINTS]            # the formation moved onto the body
    assert bodies.holding(bodies.roles(moved, 3.0), moved, 3.0, moved=False) == {1: 1}
    assert bodies.off_point(bodies.roles(moved, 3.0), moved, 3.0) is None


def test_a_robot_i_hear_where_a_body_lay_does_not_move_the_formation(bodies) -> None:
    b = bodies.board
    bodies.peers.put(1, peer(0.93, 0.0, 0.0))
    b.merge([Entry(1, 1, 0, 0, False, False, 1, False)])
    b.forget(1)
    bodies.peers.put(2, peer(0.92, 0.0, 3.0))             # a live robot stands there now
    bodies.nearby = [(0.92, 0.0)]
    assert bodies.off_point(bodies.roles(POINTS, 3.0), POINTS, 3.0) is None


def test_a_robot_without_a_role_goes_to_see_a_body_off_a_point_nobody_sees(bodies) -> None:
    """Robot 1 died 8 cm short of point 1; nobody's sensor sees it, so nobody can move the
    formation onto it: a robot without a role goes near enough to see it."""
    from formation.agents.control import toward

    b = bodies.board
    bodies.peers.put(1, peer(0.92, 0.0, 0.0))
    b.merge([Entry(1, 1, 0, 0, False, False, 1, False)])
    b.tick(2.0)
    b.forget(1)
    bodies.nearby = []
    blocked = bodies.roles(POINTS, 3.0)
    assert bodies.to_look_at(blocked, POINTS, 3.0) == (0.92, 0.0)
    assert toward((0.92, 2.0), (0.92, 0.0), 0.3) == (0.92, 0.3)
    assert toward((0.92, 0.1), (0.92, 0.0), 0.3) == (0.92, 0.1)        # near enough already
    bodies.nearby = [(0.92, 0.0)]                                        # there: seen
    assert bodies.to_look_at(blocked, POINTS, 3.0) is None


def test_a_robot_heard_but_without_a_line_on_my_board_holds_no_point(bodies) -> None:
    """A broadcast heard from a robot whose board line never came (a forged sender, over a
    network without the team key; a line still on its way) puts a robot on a point that I
    know nothing else of: it holds nothing, and judging it must not fail."""
    bodies.peers.put(3, peer(1.0, 0.0, 0.0))             # on point 1, no board line
    blocked = {1: 3}
    assert 3 not in bodies.board.entries
    assert bodies.holding(blocked, POINTS, 0.5, moved=False) == {}
