"""The actor shell (agents/actor.py): a robot's bug ends the robot, loudly and at once —
in a tick (the ticker is a chain of timer callbacks) as in a message."""

from __future__ import annotations

import asyncio

import pytest

from formation.agents.config import RobotConfig
from formation.agents.robot import Robot
from formation.transport import messages as m
from formation.transport import vtime
from formation.transport.bus import key
from formation.transport.memory import MemoryBus

TEAM = "t"
CFG = RobotConfig(team=TEAM, formations=(("pair", ((0.0, 0.0), (1.0, 0.0))),))


class TickBug(Robot):
    def _tick(self, now: float) -> None:
        if now > 0.3:
            raise ValueError("bug in a tick")
        super()._tick(now)


class PoseBug(Robot):
    def _on_pose(self, p: m.Pose, now: float) -> None:
        raise ValueError("bug in a message")


@pytest.mark.parametrize("cls, what", [(TickBug, "bug in a tick"), (PoseBug, "bug in a message")])
def test_a_robots_bug_ends_its_run_at_once(cls: type[Robot], what: str) -> None:
    ended: list[float] = []

    async def main() -> None:
        bus = MemoryBus(seed=0)
        robot = cls(0, CFG, bus)
        loop = asyncio.get_running_loop()

        async def world() -> None:       # poses at 25 Hz, as long as the robot lives
            while True:
                bus.publish(key(TEAM, "pose", 0), m.encode(m.Pose(0, loop.time(), 0.0, 0.0, 0.0)))
                await asyncio.sleep(0.04)
        w = asyncio.create_task(world())
        try:
            await robot.run()
        finally:
            ended.append(loop.time())
            w.cancel()

    with pytest.raises(ValueError, match=what):
        vtime.run(main())
    assert ended and ended[0] < 0.5       # not at the end of a run: when it happened
