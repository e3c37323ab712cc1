"""The ROS 2 side of a multi-process run (docs/ros2.md): what ``formation agent --ros2``,
``formation record --ros2`` and ``formation estop`` add to the Zenoh processes of
tools/launch/deploy.py.

- An agent's robots get their poses from their pose topics and send their commands to
  their ``cmd_vel`` (transport/ros2_robot.py).  Ctrl-C or SIGTERM in an agent is an
  e-stop of the whole team: it puts ``Control("estop")`` on our control key — every
  robot's actor then commands zero at once and ends — and zero on its own robots'
  ``cmd_vel``.  On its way out, however it ends, it puts zero on them again.
- The recorder is the world process with world/observed.py's ``Recorder`` for physics:
  it waits for every robot's pose as well as for its agent, and feeds it every pose
  sample.  An ``estop`` on the control key ends its run (``interrupted``); its own Ctrl-C
  sends one.
- ``formation estop`` stops every robot by two roads: ``estop`` on our control key
  (signed, with a team key) and zero twists straight onto every robot's ``cmd_vel``,
  which need no agent at all.
"""

from __future__ import annotations

import asyncio
import sys
import time
from collections.abc import Callable

from formation.scenarios.load import starts
from formation.scenarios.schema import Ros2, Scenario
from formation.transport import clock, rmw
from formation.transport import messages as m
from formation.transport.auth import secure
from formation.transport.bus import Bus, Handler, key
from formation.transport.ros2 import Frames, Node, ZenohWire, cmd_topic, pose_topic, stamp_now
from formation.transport.ros2_robot import PoseFeed, adapt
from formation.transport.zenoh import ZenohBus, ZenohOptions

ESTOP_REPEAT = 5          # an e-stop is sent this many times, 50 ms apart (one may be lost)


def config(sc: Scenario) -> Ros2:
    return sc.ros2 if sc.ros2 is not None else Ros2()


def _side(sc: Scenario, router: str | None, name: str) -> tuple[Ros2, ZenohWire, Node]:
    cfg = config(sc)
    wire = ZenohWire.open([router or cfg.router], asyncio.get_running_loop())
    return cfg, wire, Node(wire, cfg, "/", name)


class AgentSide:
    """An agent process's robots on ROS 2."""

    def __init__(self, sc: Scenario, seed: int, router: str | None, buses: dict[int, Bus], net: Bus) -> None:
        self.cfg, self.wire, node = _side(sc, router, f"formation_agent_{min(buses)}")
        self.team, self.net, self.router = sc.team, net, router or self.cfg.router
        frames = Frames(self.cfg.pose_origin, starts(sc, seed))
        self.feed, self.buses = adapt(node, self.cfg, sc.team, sc.robots.count, frames, sc.sensing.proximity,
                                      buses, sc.robots.v_max, sc.omega_max)

    def waiting(self, robots: list[int]) -> list[str]:
        """What the robots without a pose wait for, one phrase each."""
        return [f"no pose from robot {i} on {pose_topic(self.cfg, i)} ({self.cfg.pose.type}) via {self.router}"
                for i in robots]

    def estop(self) -> None:
        """Ctrl-C: stop the whole team, now."""
        loop = asyncio.get_running_loop()
        self.net.publish(key(self.team, "control"), m.encode(m.Control("estop", loop.time())))
        self.halt()

    def halt(self) -> None:
        for b in self.buses.values():
            b.halt()

    async def close(self) -> None:
        self.halt()
        self.feed.close()
        await self.wire.close()


class RecorderSide:
    """The recorder's watch on every robot's pose topic, and on e-stops."""

    def __init__(self, sc: Scenario, seed: int, router: str | None, bus: Bus, on_estop: Callable[[], None]) -> None:
        self.cfg, self.wire, node = _side(sc, router, "formation_recorder")
        self.n, self.bus, self.team = sc.robots.count, bus, sc.team
        frames = Frames(self.cfg.pose_origin, starts(sc, seed))
        self.feed = PoseFeed(node, self.cfg, sc.team, frames, range(self.n), (), 0.0,
                             lambda rid, why: bus.counters.reject(why))
        self.on_estop = on_estop
        self._control = Handler(self._on_control)
        self._sub = bus.subscribe(key(sc.team, "control"), self._control)

    def _on_control(self, k: str, payload: bytes) -> None:
        try:
            msg = m.decode(payload)
        except m.Rejected as exc:
            self.bus.counters.reject(exc.reason)
            return
        if isinstance(msg, m.Control) and msg.kind == "estop":
            self.on_estop()

    def missing(self) -> list[int]:
        """The robots whose pose has not come yet."""
        return [i for i in range(self.n) if i not in self.feed.latest]

    def poses(self) -> list[tuple[float, float, float]]:
        return [self.feed.latest[i][:3] for i in range(self.n)]

    def attach(self, observe: Callable[[int, float, float, float], None]) -> None:
        self.feed.on_pose = observe

    def estop(self) -> None:
        loop = asyncio.get_running_loop()
        self.bus.publish(key(self.team, "control"), m.encode(m.Control("estop", loop.time())))

    async def close(self) -> None:
        self._sub.close()
        self._control.close()
        self.feed.close()
        await self.wire.close()


async def _estop(sc: Scenario, opts: ZenohOptions, router: str | None, team_key: bytes | None) -> int:
    loop = asyncio.get_running_loop()
    cfg, wire, node = _side(sc, router, "formation_estop")
    bus = secure(ZenohBus.open(opts, loop), team_key)
    pubs = [node.publisher(cmd_topic(cfg, i), cfg.cmd.type) for i in range(sc.robots.count)]
    try:
        for _ in range(ESTOP_REPEAT):
            bus.publish(key(sc.team, "control"), m.encode(m.Control("estop", loop.time())))
            stamp = stamp_now()
            zero = rmw.encode_twist(cfg.cmd.type, stamp, cfg.frame_id, 0.0, 0.0)
            for p in pubs:
                p.put(zero, stamp)
            await asyncio.sleep(0.05)
    finally:
        await bus.close()
        await wire.close()
    print(f"formation estop: sent to {sc.robots.count} robots of team {sc.team!r} "
          f"({time.strftime('%H:%M:%S')})", file=sys.stderr)
    return 0


def estop_main(sc: Scenario, opts: ZenohOptions, router: str | None, team_key: bytes | None) -> int:
    return clock.run(_estop(sc, opts, router, team_key), speed=1.0)

