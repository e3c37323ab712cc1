"""Bodies the radio never told of (agents/robot.py, _watch_my_point): a robot that died
before another came into its range lies where it fell; the proximity sensor sees it, no
broadcast accounts for it, and a point it stands on must count as blocked — or the robot
holding that point drives at it for ever."""

from __future__ import annotations

from formation.agents.config import RobotConfig
from formation.agents.robot import MOVE, UNHEARD, Peer, Robot
from formation.transport.memory import MemoryBus
from formation.transport.messages import Entry

POINTS = ((0.0, 0.0), (1.0, 0.0))


def _robot_on_its_way() -> Robot:
    r = Robot(0, RobotConfig(team="t", formations=(("pair", POINTS),)), MemoryBus())
    r.reports = []  # type: ignore[attr-defined]
    r.report = lambda kind, **data: r.reports.append((kind, data))  # type: ignore[method-assign]
    r.phase, r.targets, r.role, r.assigned = MOVE, list(POINTS), 0, True
    r.pose = (-0.09, 0.0, 0.0)            # kept 9 cm short of point 0 ...
    r.nearby = [(0.07, 0.0)]              # ... by a robot standing 7 cm past it
    return r


def test_a_robot_sensed_on_my_point_that_nobody_hears_becomes_a_body_after_the_stale_window() -> None:
    r = _robot_on_its_way()
    stale = r.cfg.stale_after
    r._watch_my_point(10.0)
    r._watch_my_point(10.0 + 0.5 * stale)
    assert r.ghosts == [] and r._body_roles() == {}          # not yet: it may be a robot I miss
    r._watch_my_point(10.0 + stale)
    assert r.ghosts == [(0.07, 0.0)]
    assert r._body_roles() == {0: UNHEARD}                   # point 0 is blocked
    assert r.reports == [("body_sensed", {"x": 0.07, "y": 0.0, "role": 0})]   # and the trace says so


def test_a_robot_i_hear_there_is_no_body() -> None:
    r = _robot_on_its_way()
    for t in (10.0, 20.0, 30.0):
        r.peers[1] = Peer(0.07, 0.0, 0.0, 0.0, t, t, 0, 0.0, 0.0, int(t))     # it broadcasts
        r.board.merge([Entry(1, int(t), 0, 0, False, False, 0, True)])
        r._watch_my_point(t)
    assert r.ghosts == [] and r._body_roles() == {}


def test_a_body_no_longer_sensed_where_it_lay_is_forgotten() -> None:
    r = _robot_on_its_way()
    r.ghosts = [(0.07, 0.0)]
    r.done = True                          # (watching my point or not, the memory is checked)
    r.nearby = []                          # close enough to sense it, and nothing there
    r._watch_my_point(50.0)
    assert r.ghosts == []
