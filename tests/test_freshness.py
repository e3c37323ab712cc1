"""A robot with an old view of itself stops (agents/freshness.py, agents/actor.py): a pose
too old or none for too long, or its own loop running late — and, after a stall, it
listens to the team before its logic decides again.  The rule on its own, then in-process
runs on the virtual clock: one robot's poses withheld, and the whole process frozen."""

from __future__ import annotations

import asyncio
import json
import math
from pathlib import Path

import pytest

from formation.agents.config import RobotConfig
from formation.agents.freshness import Freshness
from formation.agents.robot import Robot
from formation.agents.team import Report
from formation.scenarios.load import ScenarioError, from_dict
from formation.tools.launch.run import run
from formation.transport import messages as m
from formation.transport import vtime
from formation.transport.bus import Inbox, key
from formation.transport.memory import MemoryBus

SMALL = {"name": "small", "seed": 1, "duration": 120.0,
         "robots": {"count": 4, "start": [[0.0, 0.0, 0.0], [0.5, 0.1, 1.0], [0.2, 0.6, 2.0], [0.7, 0.5, -1.0]]},
         "sensing": {"position_noise": 0.002},
         "formations": [{"name": "triangle", "points": [[0.0, 0.0], [0.4, 0.0], [0.2, 0.35]]},
                        {"name": "pair", "points": [[0.0, 0.0], [0.35, 0.0]]}]}


# ---------------------------------------------------------------------------- the rule


def test_an_old_pose_halts_and_a_fresh_one_resumes() -> None:
    out: list[Report] = []
    f = Freshness(0.2, 1.0, out)
    assert f.pose(1.00, 0.0) and not f.halted
    assert not f.tick(1.15)                       # 0.15 s without a pose: fine
    assert f.tick(1.25) and f.halted              # 0.25 s: halted, reported once
    assert not f.tick(1.35) and f.halted
    assert not f.pose(1.40, 0.3)                  # stamped 0.3 s ago: dropped, still halted
    assert f.pose(1.50, 0.01) and not f.halted    # a fresh one: resumed
    assert [(r.kind, r.data) for r in out] == [("stale_pose", {"age": 0.25}), ("resumed", {"after": 0.25})]


def test_a_stall_halts_listens_then_resumes_with_the_next_pose() -> None:
    out: list[Report] = []
    f = Freshness(0.2, 1.0, out)
    assert not f.stalled(0.5, 3.0)                # before the first pose: nothing held, nothing to do
    assert not f.halted and out == []
    f.pose(1.0, 0.0)
    assert f.stalled(13.0, 12.0)                  # a 12 s stop: listen one peer timeout
    assert f.halted and f.listening(13.5)
    assert f.pose(13.5, 0.0) and f.halted         # fresh, but still listening
    assert not f.listening(14.0)
    assert f.pose(14.02, 0.0) and not f.halted    # the first pose after the listening
    f.stalled(20.0, 0.3)                          # a short stall: listen as long as it lasted
    assert f.listening(20.29) and not f.listening(20.3)
    assert [r.kind for r in out] == ["late_loop", "resumed", "late_loop"]
    assert out[0].data == {"late": 12.0} and out[1].data == {"after": 1.02}


def test_pose_timeout_is_five_pose_periods_unless_set() -> None:
    assert from_dict(SMALL).pose_timeout == pytest.approx(0.2)
    assert from_dict({**SMALL, "sensing": {"rate": 10.0}}).pose_timeout == pytest.approx(0.5)
    assert from_dict({**SMALL, "protocol": {"pose_timeout": 0.3}}).pose_timeout == 0.3
    with pytest.raises(ScenarioError, match="protocol.pose_timeout.*two pose periods"):
        from_dict({**SMALL, "protocol": {"pose_timeout": 0.05}})


def test_the_robots_timeouts_agree_with_the_worlds() -> None:
    """The world stops a robot it has not heard from for command_timeout; a robot holding
    still repeats its command well inside it, and stops itself on an old pose before it."""
    from formation.tools.launch.run import agent_config

    for timeout in (0.5, 0.3, 2.0):
        sc = from_dict({**SMALL, "protocol": {"command_timeout": timeout}})
        cfg = agent_config(sc)
        assert cfg.command_refresh <= 0.4 * timeout and cfg.command_refresh <= 0.2
        assert cfg.pose_timeout == sc.pose_timeout
    sc = from_dict(SMALL)
    assert agent_config(sc).command_refresh == 0.2
    assert sc.pose_timeout + 1.0 / sc.protocol.rate < sc.protocol.command_timeout


# ---------------------------------------------------------------------------- in-process runs


def _trace(run_dir: Path) -> tuple[list[dict], list[dict]]:
    recs = [json.loads(line) for line in (run_dir / "trace.jsonl").read_text().splitlines()]
    return [r for r in recs if r["type"] == "frame"], [r for r in recs if r["type"] == "event"]


HALTS = ("stale_pose", "late_loop", "resumed", "overload", "overload_end")


def test_a_healthy_run_has_no_halts_and_no_lag(tmp_path: Path) -> None:
    s = run(from_dict(SMALL), out=tmp_path)
    _, events = _trace(tmp_path)
    assert s["completed"] and not [e for e in events if e["kind"] in HALTS]
    assert s["overload"] == {"lag_threshold_s": 0.1, "max_lag_s": 0.0, "time_behind_s": 0.0, "events": 0,
                             "robot_halts": 0}


def test_a_robot_whose_poses_are_withheld_stops_and_resumes_when_they_come_back(tmp_path: Path) -> None:
    """Robot 2's poses are lost from 5 s to 8 s (it drives to the triangle then): it
    stops within pose_timeout and a tick — before the world's command timeout (0.5 s) would
    stop it — stands still, and drives on with the first pose after 8 s."""
    lost_from, lost_until = 5.0, 8.0
    sc = from_dict(SMALL)
    pose2 = key(sc.team, "pose", 2)

    async def withhold(bus) -> None:
        loop = asyncio.get_running_loop()
        publish = bus.publish

        def lossy(k: str, payload: bytes) -> None:
            if k == pose2 and lost_from <= loop.time() < lost_until:
                return
            publish(k, payload)
        bus.publish = lossy                       # the world publishes through the bus it was given

    s = run(sc, out=tmp_path, chaos=withhold)
    assert s["completed"] and s["collisions"] == 0
    frames, events = _trace(tmp_path)
    halts = [(e["robot"], e["kind"]) for e in events if e["kind"] in HALTS]
    assert halts == [(2, "stale_pose"), (2, "resumed")], halts
    stale, resumed = (e for e in events if e["kind"] in ("stale_pose", "resumed"))
    # noticed at the first tick (10 Hz) past 0.2 s without a pose
    assert lost_from + 0.2 < stale["t"] <= lost_from + 0.2 + 0.1 + 1e-6
    assert lost_until <= resumed["t"] < lost_until + 0.05
    assert s["overload"]["robot_halts"] == 1 and s["overload"]["events"] == 0
    # it was moving when its poses went; once stopped it stands until they come back
    pos = {round(f["t"], 6): f["poses"][2][:2] for f in frames}
    assert math.dist(pos[4.5], pos[5.0]) > 0.01
    assert pos[5.3] == pos[6.0] == pos[7.0] == pos[8.0]
    assert math.dist(pos[8.0], pos[8.5]) > 0.01


def test_a_frozen_process_listens_before_it_decides(tmp_path: Path) -> None:
    """The whole process stops for 5 s at t = 4 (every robot and the world; on the virtual
    clock: the clock moves on and nothing runs, as for a stopped and continued process).
    The world reports that it fell behind; every robot reports its late loop, stands
    still while it listens for one peer timeout, and takes nobody for dead — though every
    neighbour was silent for longer than the stale window (4 s)."""
    frozen_at, frozen_for = 4.0, 5.0

    async def freeze(bus) -> None:
        loop = asyncio.get_running_loop()
        await asyncio.sleep(frozen_at)
        loop._now += frozen_for                   # type: ignore[attr-defined]  # transport/vtime.py's clock

    s = run(from_dict(SMALL), out=tmp_path, chaos=freeze)
    assert s["completed"] and s["collisions"] == 0
    _, events = _trace(tmp_path)
    late = [e for e in events if e["kind"] == "late_loop"]
    assert sorted(e["robot"] for e in late) == [0, 1, 2, 3]
    assert all(e["late"] > frozen_for - 0.2 for e in late)
    resumed = [e for e in events if e["kind"] == "resumed"]
    assert sorted(e["robot"] for e in resumed) == [0, 1, 2, 3]
    assert all(1.0 <= e["after"] < 1.05 for e in resumed)     # one peer timeout, then the next pose
    assert not [e for e in events if e["kind"] in ("peer_down", "fault")]
    lag = s["overload"]
    assert lag["events"] == 1 and lag["max_lag_s"] == pytest.approx(frozen_for, abs=0.05)
    assert lag["robot_halts"] == 4
    assert [e["kind"] for e in events if e["kind"].startswith("overload")] == ["overload", "overload_end"]


def test_a_stop_in_the_midst_of_a_tick_is_a_stall_too() -> None:
    """The process may be stopped anywhere — also inside a tick, after it read the clock
    and before it set the next one: the tick's own length tells."""
    cfg = RobotConfig(team="t", formations=(("pair", ((0.0, 0.0), (1.0, 0.0))),))
    reports: list[tuple[float, str, dict]] = []

    class StoppedInATick(Robot):
        stopped_once = False

        def _tick(self, now: float) -> None:
            super()._tick(now)
            if now > 2.0 and not self.stopped_once:
                self.stopped_once = True
                asyncio.get_running_loop()._now += 5.0        # type: ignore[attr-defined]

    async def main() -> None:
        bus = MemoryBus(seed=0)
        robot = StoppedInATick(0, cfg, bus)
        said = Inbox()
        bus.subscribe(key("t", "report", 0), said)
        loop = asyncio.get_running_loop()

        async def world() -> None:       # poses at 25 Hz for 10 s; what the robot reports, kept
            while loop.time() < 10.0:
                bus.publish(key("t", "pose", 0), m.encode(m.Pose(0, loop.time(), 0.0, 0.0, 0.0)))
                for _, payload in said.drain():
                    r = m.decode(payload)
                    if isinstance(r, m.Report) and r.kind in HALTS:
                        reports.append((r.t, r.kind, dict(r.data)))
                await asyncio.sleep(0.04)
            robot.stop()
        w = asyncio.create_task(world())
        await robot.run()
        await w

    vtime.run(main())
    assert [k for _, k, _ in reports] == ["late_loop", "resumed"], reports
    (t, _, data), (_, _, after) = reports
    assert 7.0 < t < 7.2 and data["late"] == pytest.approx(5.0, abs=1e-6)
    assert after["after"] == pytest.approx(1.0, abs=0.05)     # listened one peer timeout, then the next pose


def test_over_a_bus_between_processes_a_pose_too_old_by_its_stamp_is_dropped() -> None:
    """Over Zenoh the world's clock and the robot's are comparable (docs/design.md, "Time"):
    a pose that arrives older than pose_timeout — a backlog drained after a stall, a slow
    link — is not steered on: the robot halts, and the next fresh pose resumes it."""
    from formation.transport.vtime import VirtualClockLoop

    class BetweenProcesses(MemoryBus):
        filters_range = True              # as transport/zenoh.py's bus: one process per robot

    cfg = RobotConfig(team="t", formations=(("pair", ((0.0, 0.0), (1.0, 0.0))),))
    bus = BetweenProcesses()
    said = Inbox()
    bus.subscribe(key("t", "report", 0), said)
    robot = Robot(0, cfg, bus)
    loop = VirtualClockLoop(10.0)

    async def go() -> None:
        pose = key("t", "pose", 0)
        robot._dispatch(pose, m.encode(m.Pose(0, 9.95, 0.1, 0.0, 0.0)))      # 0.05 s old: fresh
        assert robot.pose == (0.1, 0.0, 0.0) and not robot.fresh.halted
        robot._dispatch(pose, m.encode(m.Pose(0, 9.5, 0.5, 0.0, 0.0)))       # 0.5 s old: dropped
        assert robot.pose == (0.1, 0.0, 0.0) and robot.fresh.halted
        robot._dispatch(pose, m.encode(m.Pose(0, 10.0, 0.2, 0.0, 0.0)))
        assert robot.pose == (0.2, 0.0, 0.0) and not robot.fresh.halted

    try:
        loop.run_until_complete(go())
    finally:
        for s in robot._subs:
            s.close()
        loop.close()
    kinds = [(r.kind, r.data) for _, p in said.drain() if isinstance(r := m.decode(p), m.Report)]
    assert kinds == [("stale_pose", {"age": 0.5}), ("resumed", {"after": 0.0})]
