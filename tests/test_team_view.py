"""``[placement] view = "team"`` (agents/agreement.py, team_view): every robot writes where it
stood when it began agreeing on a formation into its board line, and runs its Hungarian
on every robot's start from the board — not only its radio neighbours' — so the team
claims the roles of one assignment; a robot that assignment leaves out stays without a
role (a while: then a point the board still shows free is taken, as in the paper)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from formation.agents.config import RobotConfig
from formation.agents.placement import place
from formation.agents.robot import AGREE, MOVE, Robot
from formation.agents.roles import RESERVE_FOR, TEAM_GRACE, Roles
from formation.scenarios.load import ScenarioError, from_dict
from formation.tools.launch.run import run
from formation.tools.study.analysis import frame_at, load
from formation.tools.study.scale import scale_scenario
from formation.transport import messages as m
from formation.transport.bus import key
from formation.transport.memory import MemoryBus
from formation.transport.vtime import VirtualClockLoop

TEAM = "team"
PLACEMENT = (0.5, 0.0, 1.0, 0.0)          # role 0 at (0, 0), role 1 at (1, 0)


def roles(r: Robot) -> Roles:
    return r._form().roles


def config(view: str) -> RobotConfig:
    return RobotConfig(team=TEAM, formations=(("pair", ((0.0, 0.0), (1.0, 0.0))),), view=view)


@pytest.fixture
def robot_at():
    """A robot 0 that has begun agreeing at ``pos`` and hears nobody (its radio
    neighbours: none), whose board holds the lines ``others`` (robot -> start), every
    line settled unless ``settled=False``."""
    made: list[tuple[VirtualClockLoop, Robot]] = []

    def make(view: str, pos: tuple[float, float], others: dict[int, tuple[float, float]],
             settled: bool = True) -> Robot:
        loop = VirtualClockLoop(5.0)
        r = Robot(0, config(view), MemoryBus())
        made.append((loop, r))

        async def call(fn) -> None:
            fn()
        r.on_loop = lambda fn: loop.run_until_complete(call(fn))  # type: ignore[attr-defined]
        r.move_tick = lambda now: r.on_loop(lambda: r._move_tick(now, r._same_epoch_peers(now)))  # type: ignore[attr-defined]

        async def setup() -> None:
            r._dispatch(key(TEAM, "nbrs", 0), m.encode(m.Neighbours(0, 0.0, [])))
            for k in range(4):
                r._dispatch(key(TEAM, "pose", 0), m.encode(m.Pose(0, 0.1 * k, *pos, 0.0)))
            r._tick(loop.time())
            assert r.phase == AGREE
            r.board.merge([m.Entry(j, 1, 0, 0, settled, False, -1, False, start=(0, x, y))
                           for j, (x, y) in others.items()])
            r.board.set_own(stable=True)
            r._set_placement(PLACEMENT, 0)
            assert r.phase == MOVE
        loop.run_until_complete(setup())
        return r

    yield make
    for loop, r in made:
        for s in r._subs:
            s.close()
        loop.close()


def test_the_start_goes_on_my_board_line_only_with_the_team_view(robot_at) -> None:
    assert robot_at("team", (0.4, 0.0), {}).board.own.start == (0, pytest.approx(0.4), pytest.approx(0.0))
    assert robot_at("neighbours", (0.4, 0.0), {}).board.own.start is None


def test_the_hungarian_sees_robots_that_are_no_neighbours(robot_at) -> None:
    # robot 1 (not in radio range, known from the board) stands by role 0's point: the team's
    # assignment gives robot 0 role 1; alone in its view, robot 0 would take the nearer role 0
    for view, role in (("team", 1), ("neighbours", 0)):
        r = robot_at(view, (0.4, 0.0), {1: (-0.2, 0.0)})
        r.move_tick(5.0)
        assert roles(r).role == role, view


def test_before_every_start_has_come_a_robot_waits_for_them_a_while(robot_at) -> None:
    """The placement can reach a robot (flooded by a neighbour) before every start has:
    the robots it knows have not all said "settled".  It waits for their lines rather
    than claim from part of the team, and after TEAM_GRACE goes with what it has."""
    r = robot_at("team", (0.4, 0.0), {1: (-0.2, 0.0)}, settled=False)
    r.move_tick(5.0)
    assert roles(r).role is None and not roles(r).assigned   # waiting, not surplus
    r.board.merge([m.Entry(1, 2, 0, 0, True, False, -1, False, start=(0, -0.2, 0.0))])
    r.move_tick(5.1)
    assert roles(r).role == 1                                 # every line settled: it claims
    late = robot_at("team", (0.4, 0.0), {1: (-0.2, 0.0)}, settled=False)
    late.move_tick(5.0)
    late.move_tick(5.0 + TEAM_GRACE)
    assert roles(late).role == 1                              # nobody settled in time: it goes


def test_a_line_from_another_formation_is_not_in_the_view(robot_at) -> None:
    r = robot_at("team", (0.4, 0.0), {})
    r.board.merge([m.Entry(1, 1, 0, 0, False, False, -1, False, start=(3, -0.2, 0.0))])
    assert r._form().agreement.team_view() == {0: pytest.approx((0.4, 0.0))}


def test_left_out_by_the_team_a_robot_waits_before_taking_a_free_point(robot_at) -> None:
    r = robot_at("team", (3.0, 0.0), {1: (0.0, 0.1), 2: (1.0, 0.1)})   # two robots stand on the points
    r.move_tick(5.0)
    assert roles(r).role is None and roles(r).assigned
    r.move_tick(5.0 + 0.5 * TEAM_GRACE)             # their claims are not on the board yet: it waits
    assert roles(r).role is None
    r.move_tick(5.0 + TEAM_GRACE)                   # still none, and their lines are the ones it saw:
    assert roles(r).role is None                    # their claims are on their way
    r.move_tick(5.0 + RESERVE_FOR + 0.1)            # none ever came (they decided on another view?)
    assert roles(r).role == 1


def test_left_out_by_the_team_a_robot_takes_a_point_whose_robot_said_otherwise(robot_at) -> None:
    r = robot_at("team", (3.0, 0.0), {1: (0.0, 0.1), 2: (1.0, 0.1)})
    r.move_tick(5.0)
    r.on_loop(lambda: r.board.merge([m.Entry(2, 2, 0, 0, True, False, -1, False, start=(0, 1.0, 0.1))]))
    r.move_tick(5.0 + TEAM_GRACE)                   # robot 2's line changed, no claim: nobody is coming
    assert roles(r).role == 1                       # to its point


def test_view_is_checked_in_the_scenario() -> None:
    base = scale_scenario(6, 1, "mix")
    assert from_dict(base | {"placement": {"view": "team"}}).placement.view == "team"
    with pytest.raises(ScenarioError, match="placement.view"):
        from_dict(base | {"placement": {"view": "everyone"}})
    with pytest.raises(ScenarioError, match="placement.method.*view"):
        from_dict(base | {"placement": {"method": "gather"}})        # gather needs the starts


def test_gather_places_the_formation_from_the_starts(tmp_path: Path) -> None:
    """``method = "gather"``: no consensus round; the placement is the centroid and
    second-moment axis of where the robots stood, exactly (up to the pose noise averaged
    over the first observations), and it comes sooner than consensus on the moments."""
    base = scale_scenario(20, 3, "mix") | {"duration": 120.0}
    base["formations"] = base["formations"][:1]
    agreed = {}
    for method in ("gather", "moments"):
        sc = from_dict(base | {"placement": {"method": method, "view": "team"}})
        out = tmp_path / method
        assert run(sc, seed=3, out=out)["completed"]
        _, _, t, p, events = load(out)
        pl = min((e for e in events if e["kind"] == "placement"), key=lambda e: e["t"])
        xy = p[frame_at(t, pl["t"]), :, :2]
        assert abs(pl["cx"] - xy[:, 0].mean()) < 0.003 and abs(pl["cy"] - xy[:, 1].mean()) < 0.003
        agreed[method] = pl["t"]
    assert agreed["gather"] < agreed["moments"]


@pytest.mark.parametrize("method,seed", [("moments", 1), ("gather", 1), ("gather", 2)])
def test_a_team_view_run_takes_the_best_roles_at_its_placement(method: str, seed: int, tmp_path: Path) -> None:
    """20 robots, grid -> random points (M < N) -> ring: every formation completes without a
    contact, no two robots ever negotiate, and the robots' displacement is within 5 % of the
    best assignment to the agreed placement's points (robots stop up to the 5 cm tolerance
    short of them, so a little under is possible).  With the radio neighbours' view the
    same runs hold 21 and 24 negotiations."""
    sc = from_dict(scale_scenario(20, seed, "mix") | {"placement": {"method": method, "view": "team"}})
    s = run(sc, seed=seed, out=tmp_path)
    assert s["completed"] and s["collisions"] == 0
    summary, header, t, p, events = load(tmp_path)
    assert not [e for e in events if e["kind"] == "negotiation"]
    start = float(t[0])
    for k, rec in enumerate(summary["formations"]):
        begin = p[frame_at(t, start), :, :2]
        end = p[frame_at(t, float(rec["completed_at"])), :, :2]
        robots = [i for i, role in enumerate(rec["assignment"]) if role is not None]
        cost = float(((end[robots] - begin[robots]) ** 2).sum())
        pl = min((e for e in events if e["kind"] == "placement" and e["epoch"] == k), key=lambda e: e["t"])
        targets = np.asarray(place(header["formations"][k]["points"], (pl["cx"], pl["cy"]), (pl["qx"], pl["qy"])))
        d2 = ((begin[:, None, :] - targets[None]) ** 2).sum(-1)
        rows, cols = linear_sum_assignment(d2)
        best = float(d2[rows, cols].sum())
        assert cost <= 1.05 * best, (rec["name"], cost / best)
        start = float(rec["completed_at"])


def test_a_robot_gives_up_a_role_the_board_shows_a_done_robot_holding(robot_at) -> None:
    """Out of radio range the two claimants never negotiate; the board says robot 1 is
    done on role 1, and a done robot always wins Algorithm 1, so robot 0 takes another
    role (at its next once-a-second check) instead of driving for an occupied point."""
    r = robot_at("neighbours", (0.9, 0.0), {})
    r.on_loop(lambda: roles(r).set_role(1, "test"))
    r.on_loop(lambda: r._check_taken_by_done(5.0))
    assert roles(r).role == 1                                 # nobody else claims it
    r.board.merge([m.Entry(1, 5, 0, 0, True, False, 1, True)])       # robot 1: done on role 1
    r.on_loop(lambda: r._check_taken_by_done(5.0))
    assert roles(r).role == 0
