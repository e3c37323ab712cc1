"""Path following places robots from their starts: the first formation's roles are the
optimal (Hungarian) assignment over where the robots stand, agreed over the team board
(agents/starts.py, agents/path_robot.py) — and never a role held twice, under loss or
with a start that never comes."""

from __future__ import annotations

import itertools
import json
import tomllib
from pathlib import Path

import pytest

from formation.agents.pathswitch import first_role
from formation.scenarios.load import build_path, from_dict
from formation.tools.launch.run import run

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper_path_following.toml"


def line_only(**over) -> dict:
    """The paper's scenario, its line alone (the first formation is what is judged here)."""
    data = tomllib.loads(PAPER.read_text())
    data["formations"] = data["formations"][:1]
    data["duration"] = 80.0
    for k, v in over.items():
        section, _, name = k.partition("__")
        data.setdefault(section, {})[name] = v
    return data


def optimal(frame: list[tuple[float, float]], offsets: list[list[float]]) -> float:
    """The least summed squared path-frame distance from the starts to the places, by brute force."""
    return min(sum((s - offsets[r][0]) ** 2 + (la - offsets[r][1]) ** 2 for (s, la), r in zip(frame, perm))
               for perm in itertools.permutations(range(len(offsets))))


def cost(frame: list[tuple[float, float]], offsets: list[list[float]], roles: list[int]) -> float:
    return sum((s - offsets[r][0]) ** 2 + (la - offsets[r][1]) ** 2 for (s, la), r in zip(frame, roles))


def events(run_dir: Path, kind: str) -> list[dict]:
    out = []
    for ln in (run_dir / "trace.jsonl").read_text().splitlines():
        if f'"kind":"{kind}"' in ln:
            out.append(json.loads(ln))
    return out


def starts_frame(data: dict) -> list[tuple[float, float]]:
    sc = from_dict(data)
    path = build_path(sc.path)
    return [path.enter((x, y)) for x, y, _ in data["robots"]["start"]]


def test_first_role_is_one_optimal_assignment_over_the_starts() -> None:
    """Every robot solving on the same starts gets its share of one optimal assignment:
    a permutation, of least cost; the places already held are left to their holders."""
    offs = [[0.0, 0.6], [0.0, 0.3], [0.0, 0.0], [0.0, -0.3], [0.0, -0.6]]
    frame = {0: (-0.3, -0.55), 1: (-0.1, -0.35), 2: (-0.5, 0.02), 3: (-0.2, 0.28), 4: (-0.4, 0.62)}
    roles = [first_role(i, frame, offs) for i in range(5)]
    assert sorted(roles) == list(range(5))
    assert cost(list(frame.values()), offs, roles) == pytest.approx(optimal(list(frame.values()), offs))
    assert roles == [4, 3, 2, 1, 0]
    # robot 4 stands on role 2's place already: the others share the rest, optimally
    held = [first_role(i, frame, offs, held={4: 2}) for i in range(4)]
    assert sorted(held) == [0, 1, 3, 4]


@pytest.mark.parametrize("loss", [0.0, 0.3])
def test_robots_started_in_reverse_take_the_optimal_places(tmp_path: Path, loss: float) -> None:
    """The paper's robots started in the reverse order (robot 0 where robot 2 stood ...):
    robot i no longer takes role i across the others' way — the team agrees on the
    Hungarian over the starts, and no role is held twice; under 30 % loss too."""
    data = line_only(network__loss=loss)
    data["robots"]["start"] = data["robots"]["start"][::-1]
    s = run(from_dict(data), seed=1, out=tmp_path)
    assert s["completed"] and s["collisions"] == 0
    roles = s["formations"][0]["assignment"]
    assert roles == [2, 1, 0]
    frame = starts_frame(data)
    offs = data["formations"][0]["offsets"]
    assert cost(frame, offs, roles) == pytest.approx(optimal(frame, offs))
    first = [e for e in events(tmp_path, "role") if e["epoch"] == 0]
    assert [e["reason"] for e in first] == ["starts"] * 3          # agreed on the whole team's starts
    assert all(e["known"] == 3 for e in first) and max(e["t"] for e in first) < 2.0


def test_a_start_that_never_comes_does_not_hold_the_team(tmp_path: Path) -> None:
    """A robot that dies as the run starts (its start may be out, its "settled" never
    comes): the others wait a bounded while, decide on the starts they have, and
    complete with no role held twice."""
    data = line_only(network__loss=0.0)
    data["faults"] = [{"at": 0.01, "kind": "crash", "robot": 1}]
    s = run(from_dict(data), seed=1, out=tmp_path)
    assert s["completed"] and s["collisions"] == 0
    roles = [r for r in s["formations"][0]["assignment"] if r is not None]
    assert len(roles) == 2 and len(set(roles)) == 2
    first = [e for e in events(tmp_path, "role") if e["epoch"] == 0 and e["robot"] != 1]
    assert {e["robot"] for e in first} == {0, 2}
    assert all(e["t"] <= 2.5 and e["reason"] == "starts-partial" for e in first)   # bounded: TEAM_GRACE


@pytest.fixture
def alone():
    """A path robot ``rid`` at ``xy`` that hears nobody, its board holding the settled
    lines of ``others`` (robot -> start) as its first tick comes, and ``call`` running a
    step of it on its loop."""
    from formation.agents.path_robot import PathRobot
    from formation.tools.launch.run import agent_config
    from formation.transport import messages as m
    from formation.transport.bus import key
    from formation.transport.memory import MemoryBus
    from formation.transport.vtime import VirtualClockLoop

    made = []

    def make(rid: int, xy: tuple[float, float], others: dict[int, tuple[float, float]]):
        cfg = agent_config(from_dict(line_only()))
        loop = VirtualClockLoop(5.0)
        r = PathRobot(rid, cfg, MemoryBus())
        made.append((loop, r))

        async def call(fn) -> None:
            fn()
        r.call = lambda fn: loop.run_until_complete(call(fn))          # type: ignore[attr-defined]
        team = cfg.team

        def setup() -> None:
            r._dispatch(key(team, "nbrs", rid), m.encode(m.Neighbours(rid, 0.0, [])))
            r._dispatch(key(team, "pose", rid), m.encode(m.Pose(rid, 0.0, *xy, 0.5)))
            r.board.merge([m.Entry(j, 1, 0, 0, True, False, -1, False, start=(0, *p)) for j, p in others.items()])
            r._tick(0.0)
        r.call(setup)
        return r

    yield make
    for loop, r in made:
        for s in r._subs:
            s.close()
        loop.close()


def test_a_robot_yields_a_role_another_claims_by_algorithm_1_s_order(alone) -> None:
    """Two views of the starts that differed gave two robots one role: the lower id (or
    the robot done on its place) keeps it, the other takes the nearest role nobody
    claims, its offsets moving there smoothly."""
    from formation.transport import messages as m

    r = alone(1, (-0.8, 0.3), {0: (-0.9, -0.3), 2: (-0.7, 0.0)})
    assert r.role == 0 and r.board.own.role == 0          # the Hungarian: lateral 0.3 is mine
    r.board.merge([m.Entry(2, 2, 0, 0, True, False, 1, False, start=(0, -0.7, 0.0))])
    r.call(lambda: r._tick(0.1))
    assert r.role == 0                                    # nobody else on role 0
    r.board.merge([m.Entry(0, 2, 0, 0, True, False, 0, False, start=(0, -0.9, -0.3))])
    r.call(lambda: r._tick(0.2))
    assert r.role == 2 and r.board.own.role == 2          # robot 0 keeps role 0, 2 holds 1: I take 2
    assert r._planned(0.2).lateral == pytest.approx(0.3) and r._planned(10.2).lateral == pytest.approx(-0.3)
    # a robot done on its place keeps it, whatever the ids
    low = alone(0, (-0.8, 0.3), {1: (-0.9, -0.3), 2: (-0.7, 0.0)})
    assert low.role == 0
    low.board.merge([m.Entry(2, 2, 0, 0, True, False, 0, True, start=(0, -0.7, 0.0))])
    low.call(lambda: low._tick(0.1))
    assert low.role == 1 and low.board.own.role == 1


def test_a_robot_that_sees_a_minority_of_the_starts_claims_nothing(alone) -> None:
    """Restarted out of everyone's range, a robot would claim a place blind: with the
    starts of a minority of the team in view it claims nothing and stands, gathering;
    once the team's lines come, it takes the place the team has left free — not the one
    its own Hungarian would give it."""
    from formation.agents.joining import FOLLOW, GATHER, TEAM_GRACE
    from formation.transport import messages as m

    r = alone(2, (-0.8, 0.3), {})
    r.call(lambda: r._tick(TEAM_GRACE + 1.0))
    assert r.phase == GATHER and r.board.own.role == -1 and r.v_cmd == 0.0
    r.board.merge([m.Entry(0, 2, 0, 0, True, False, 0, False, start=(0, -0.9, -0.3)),
                   m.Entry(1, 2, 0, 0, True, False, 2, False, start=(0, -0.7, 0.0))])
    r.call(lambda: r._tick(TEAM_GRACE + 1.1))
    assert r.phase == FOLLOW and r.role == 1 and r.board.own.role == 1
