"""Wire one in-process run: virtual-time loop, in-memory bus, world, one actor per robot."""

from __future__ import annotations

import asyncio
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.config import RobotConfig
from agents.robot import Robot
from scenarios.load import starts
from scenarios.schema import Scenario
from transport import vtime
from transport.memory import MemoryBus, NetworkModel
from world.trace import write_summary
from world.world import World


def robot_config(sc: Scenario) -> RobotConfig:
    return RobotConfig(
        team=sc.team,
        formations=tuple((f.name, tuple((float(p[0]), float(p[1])) for p in (f.points or [])))
                         for f in sc.formations),
        diameter=sc.robots.diameter, v_max=sc.robots.v_max, omega_max=sc.omega_max,
        tolerance=sc.sequencing.tolerance, threshold=sc.sequencing.threshold,
        k_z=sc.sequencing.forgetting, confirm=sc.sequencing.confirm,
        method=sc.placement.method, max_iterations=sc.placement.max_iterations,
        angle_tolerance=sc.placement.angle_tolerance, k_c=sc.control.k_c,
        length_scale=sc.control.length_scale, rate=sc.protocol.rate, agree_rate=sc.protocol.agree_rate)


class Progress:
    """One line on stderr, rewritten about once a wall second."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self._last = -1e9

    def show(self, text: str, final: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        # on a terminal: rewrite one line each wall second; in a log: a line each 10 s
        if final or now - self._last > (1.0 if self.tty else 10.0):
            self._last = now
            end = "\n" if final or not self.tty else ""
            sys.stderr.write(("\r" if self.tty else "") + text.ljust(70 if self.tty else 0) + end)
            sys.stderr.flush()


async def _run(sc: Scenario, seed: int, out: Path | None, progress: Progress,
               chaos: Any = None) -> dict[str, Any]:
    ss = np.random.SeedSequence(seed)
    world_ss, net_ss = ss.spawn(2)
    net = sc.network
    bus = MemoryBus(NetworkModel(net.delay, net.jitter, net.loss, net.duplicate),
                    seed=int(net_ss.generate_state(1)[0]))
    world = World(sc, bus, np.random.default_rng(world_ss), starts(sc, seed), out)
    bus.in_range = world.in_range
    cfg = robot_config(sc)
    robots = [Robot(i, cfg, bus) for i in range(sc.robots.count)]
    tasks = [asyncio.create_task(r.run(), name=f"robot{i}") for i, r in enumerate(robots)]
    world_task = asyncio.create_task(world.run(), name="world")
    loop = asyncio.get_running_loop()

    async def watch() -> None:
        while not world.finished.is_set():
            done = sum(f.completed_at is not None for f in world.formations)
            progress.show(f"{sc.name} seed {seed}: t = {loop.time():6.1f} s, "
                          f"{done}/{len(world.formations)} formations")
            await asyncio.sleep(1.0)

    watcher = asyncio.create_task(watch())
    # tests inject hostile traffic through this hook; it runs beside the robots
    extra = [asyncio.create_task(chaos(bus))] if chaos is not None else []
    try:
        await world_task
    finally:
        watcher.cancel()
        for t in extra:
            t.cancel()
        await asyncio.gather(*extra, return_exceptions=True)
        for r in robots:
            r.stop()
        await asyncio.gather(*tasks, return_exceptions=True)
        await asyncio.gather(watcher, return_exceptions=True)
        await bus.close()
        world.close_trace()
    # a robot that crashed is our bug: make it loud
    for t in tasks:
        if t.exception() is not None:
            raise t.exception()  # type: ignore[misc]
    return {"world": world, "bus": bus, "robots": robots}


def build_summary(sc: Scenario, seed: int, transport: str, world: World, wall: float,
                  messages: dict[str, int], reasons: dict[str, int]) -> dict[str, Any]:
    """summary.json (DESIGN.md, "Running"), the same for every transport."""
    return {
        "scenario": sc.name, "seed": seed, "transport": transport, "completed": world.completed,
        "sim_time": round(world.sim_time, 6), "wall_time": round(wall, 3),
        "speedup": round(world.sim_time / wall, 1) if wall > 0 else None,
        "min_separation": round(world.min_separation, 6) if np.isfinite(world.min_separation) else None,
        "collisions": world.contacts,
        "messages": messages,
        "rejected_reasons": dict(sorted(reasons.items())),
        "premature": {"estimate_crossed_early": world.early_estimates, "switched_early": world.early_switches},
        "faults": world.events.get("fault", 0),
        **world.summary(),
    }


def run(sc: Scenario, seed: int | None = None, out: Path | None = None, progress: bool = False,
        chaos: Any = None) -> dict[str, Any]:
    """Run a scenario in-process on the virtual clock; write and return summary.json."""
    seed = sc.seed if seed is None else seed
    prog = Progress(progress)
    wall0 = time.perf_counter()
    res = vtime.run(_run(sc, seed, out, prog, chaos))
    wall = time.perf_counter() - wall0
    world: World = res["world"]
    bus: MemoryBus = res["bus"]
    summary = build_summary(sc, seed, "memory", world, wall, bus.counters.as_dict(), bus.counters.reasons)
    prog.show(f"{sc.name} seed {seed}: {'completed' if world.completed else 'NOT completed'} "
              f"at t = {world.sim_time:.1f} s in {wall:.1f} s wall", final=True)
    if out is not None:
        write_summary(out / "summary.json", summary)
    return summary
