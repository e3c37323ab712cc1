"""A run on ROS 2 robots in one process, on the virtual clock: the emulator
(tools/launch/ros2sim.py), the recorder (world/observed.py) and the robots with their
ROS 2 adapter (transport/ros2_robot.py), the ROS 2 side on a ``LocalWire``, our own
traffic on the in-memory bus.  The same pieces as ``formation run --transport ros2``,
without processes and sockets, so the tests of it are deterministic."""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from formation.scenarios.load import starts
from formation.scenarios.schema import Ros2, Scenario
from formation.tools.launch.ros2sim import Emulator
from formation.tools.launch.run import build_summary, robot_factory
from formation.transport import vtime
from formation.transport.memory import MemoryBus, NetworkModel
from formation.transport.ros2 import Frames, LocalWire, Node
from formation.transport.ros2_robot import PoseFeed, RobotBus, adapt
from formation.world.observed import Recorder
from formation.world.trace import write_summary


@dataclass
class LocalRun:
    sc: Scenario
    wire: LocalWire
    bus: MemoryBus
    world: Recorder
    emulator: Emulator
    robots: list
    buses: dict[int, RobotBus]
    silent_poses: set[int] = field(default_factory=set)     # robots whose pose topic the emulator skips


async def _run(sc: Scenario, seed: int, out: Path | None,
               during: Callable[[LocalRun], Awaitable[None]] | None) -> LocalRun:
    cfg = sc.ros2 or Ros2()
    wire = LocalWire()
    bus = MemoryBus(NetworkModel(0.0, 0.0, 0.0, 0.0), seed=seed)
    emu = Emulator(sc, cfg, wire, seed)
    frames = Frames(cfg.pose_origin, starts(sc, seed))
    rec_node = Node(wire, cfg, "/", "formation_recorder")
    world = Recorder(sc, bus, np.random.default_rng(seed), np.array(starts(sc, seed)), out,
                     all_in_range=cfg.radio == "all")
    bus.in_range = world.in_range
    rec = PoseFeed(rec_node, cfg, sc.team, frames, range(sc.robots.count), (), 0.0, lambda r, why: None)
    rec.on_pose = world.observe
    _, buses = adapt(Node(wire, cfg, "/", "formation_agent"), cfg, sc.team, sc.robots.count, frames,
                     sc.sensing.proximity, {i: bus for i in range(sc.robots.count)}, sc.robots.v_max, sc.omega_max)
    make = robot_factory(sc)
    robots = [make(i, buses[i]) for i in range(sc.robots.count)]
    run = LocalRun(sc, wire, bus, world, emu, robots, buses)
    loop = asyncio.get_running_loop()

    async def emulate() -> None:
        period = 1.0 / sc.sensing.rate
        t0, k = loop.time(), 0
        keep = emu.pubs[:]
        while True:
            emu.pubs = [_Mute() if i in run.silent_poses else p for i, p in enumerate(keep)]
            emu.publish(loop.time())
            k += 1
            await asyncio.sleep(max(0.0, t0 + k * period - loop.time()))

    emu_task = asyncio.create_task(emulate())
    await asyncio.sleep(0)
    tasks = [asyncio.create_task(r.run()) for r in robots]
    world_task = asyncio.create_task(world.run())
    side = asyncio.create_task(during(run)) if during is not None else None
    try:
        await world_task
    finally:
        for t in [emu_task] + ([side] if side is not None else []):
            t.cancel()
        for r in robots:
            r.stop()
        await asyncio.gather(*tasks, emu_task, *([side] if side else []), return_exceptions=True)
        for b in buses.values():
            b.halt()
        await bus.close()
        world.close_trace()
    for t in tasks:
        if t.exception() is not None:
            raise t.exception()
    if out is not None:
        c = bus.counters
        write_summary(out / "summary.json", build_summary(sc, seed, "ros2", world, 0.0, c.as_dict(), c.reasons,
                                                          c.air, c.air_max, None))
    return run


class _Mute:
    def put(self, payload: bytes, stamp_ns: int) -> None:
        pass


def run_local(sc: Scenario, seed: int = 1, out: Path | None = None,
              during: Callable[[LocalRun], Awaitable[None]] | None = None) -> LocalRun:
    return vtime.run(_run(sc, seed, out, during))
