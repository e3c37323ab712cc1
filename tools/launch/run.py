"""Wire one in-process run: virtual-time loop, in-memory bus, world, one actor per robot."""

from __future__ import annotations

import asyncio
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from formation.agents import placement
from formation.agents.config import PathConfig, RobotConfig
from formation.agents.path_robot import PathRobot
from formation.agents.pathfollow import Gains
from formation.agents.robot import Oracle, Robot
from formation.scenarios.load import build_path, starts
from formation.scenarios.schema import Formation, Scenario
from formation.tools.launch.stall import Stall
from formation.transport import vtime
from formation.transport.auth import load_team_key, secure
from formation.transport.bus import radio_summary
from formation.transport.memory import MemoryBus, NetworkModel
from formation.world.trace import write_summary
from formation.world.world import World


def agent_config(sc: Scenario) -> RobotConfig | PathConfig:
    """What every robot of the scenario is told (agents/config.py): the fields both robots
    take, then the formation switcher's — or, with a [path], the path follower's (the
    formations' offsets instead of their points)."""
    p = sc.path

    def points(f: Formation) -> tuple[tuple[float, float], ...]:
        return tuple((float(q[0]), float(q[1])) for q in (f.points if p is None else f.offsets) or [])

    team = dict(
        team=sc.team, formations=tuple((f.name, points(f)) for f in sc.formations),
        diameter=sc.robots.diameter, v_max=sc.robots.v_max, omega_max=sc.omega_max,
        # settled: within the point's tolerance, or the path steady state's own limits (Section V)
        tolerance=sc.sequencing.tolerance if p is None else p.tolerance, threshold=sc.sequencing.threshold,
        k_z=sc.sequencing.forgetting, confirm=sc.sequencing.confirm, rate=sc.protocol.rate,
        pose_timeout=sc.pose_timeout)
    if p is None:
        pl = sc.placement
        # an unchanged command is repeated well inside the world's command timeout (0.2 s of 0.5)
        refresh = min(RobotConfig.command_refresh, 0.4 * sc.protocol.command_timeout)
        return RobotConfig(
            **team, command_refresh=refresh, method=pl.method, max_iterations=pl.max_iterations,
            power_start=pl.power_start,
            candidates=pl.candidates, rule=pl.rule, view=pl.view, angle_tolerance=pl.angle_tolerance,
            k_c=sc.control.k_c, length_scale=sc.control.length_scale, agree_rate=sc.protocol.agree_rate,
            proximity=sc.sensing.proximity)
    return PathConfig(
        **team, path=build_path(p), speed=p.speed, gains=Gains(p.k1, p.k2, p.k3, p.k4, p.k5, p.k6),
        transition=p.transition, hold=p.hold, schedule=tuple(p.schedule) if p.schedule is not None else None,
        heading_tolerance=p.heading_tolerance)


def planner(sc: Scenario, world: World) -> Oracle:
    """The "optimal" baseline's central planner: for each formation, the first time a
    robot asks, the centralised optimum (tools/study/optimum.py) for where every robot truly
    stands then — placement and roles for all."""
    from formation.tools.study.optimum import optimum  # scipy's solver: only the optimal baseline

    plans: dict[int, tuple[tuple[float, float, float, float], dict[int, int]]] = {}

    def plan(epoch: int) -> tuple[tuple[float, float, float, float], dict[int, int]]:
        if epoch not in plans:
            tpl = [list(p) for p in sc.formations[epoch].points or []]
            opt = optimum(world.poses[:, :2], np.asarray(tpl))
            (_, _), (ax, ay) = placement.template_frame(tpl)
            c, s = math.cos(opt.theta), math.sin(opt.theta)
            plans[epoch] = ((opt.shift[0], opt.shift[1], c * ax - s * ay, s * ax + c * ay), opt.roles)
        return plans[epoch]

    return plan


def robot_factory(sc: Scenario, oracle: Oracle | None = None) -> Callable[..., Robot | PathRobot]:
    """``make(rid, bus, incarnation=0)``: the scenario's robot actor — agents/robot.py, or
    agents/path_robot.py when the scenario has a [path].  Used by every transport.
    ``oracle``: the central planner of the "optimal" baseline (``planner``)."""
    cfg = agent_config(sc)      # (one path for all the robots of a process)
    if isinstance(cfg, RobotConfig):
        if cfg.rule == "optimal" and oracle is None:
            raise ValueError("placement.rule = \"optimal\" (a central planner) runs in-process only: "
                             "use --transport memory")
        return lambda rid, bus, incarnation=0: Robot(rid, cfg, bus, incarnation=incarnation, oracle=oracle)
    return lambda rid, bus, incarnation=0: PathRobot(rid, cfg, bus, incarnation=incarnation)


def fault_schedule(sc: Scenario) -> list[tuple[float, str, int]]:
    """What happens to the robots, in time order: ``(at, kind, robot)`` with kind ``crash``
    (the robot stops; over Zenoh its process is killed), ``restart`` (a new robot; a new
    process), ``stall`` (tools/launch/stall.py; over Zenoh SIGSTOP) and ``stall_end`` (at
    the stall's ``until``; SIGCONT).  Over Zenoh each such robot has a process of its own
    (tools/launch/ids.py, ``process_groups``).  Faults at one time keep the file's order."""
    steps = [(f.at, f.kind, f.robot) for f in sc.faults if f.kind in ("crash", "restart", "stall")]
    steps += [(f.until, "stall_end", f.robot) for f in sc.faults if f.kind == "stall"]
    return sorted(((float(at), kind, int(r)) for at, kind, r in steps  # type: ignore[arg-type]
                   if at is not None and r is not None), key=lambda s: s[0])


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
               chaos: Any = None, holder: dict[str, Any] | None = None,
               key: bytes | None = None) -> dict[str, Any]:
    ss = np.random.SeedSequence(seed)
    world_ss, net_ss = ss.spawn(2)
    net = sc.network
    bus = MemoryBus(NetworkModel(net.delay, net.jitter, net.loss, net.duplicate, frame_bytes=net.frame_bytes,
                                 capacity=net.capacity, queue=net.queue),
                    seed=int(net_ss.generate_state(1)[0]))
    bus = secure(bus, key)    # team key: every payload signed and checked (transport/auth.py)
    world = World(sc, bus, np.random.default_rng(world_ss), starts(sc, seed), out)
    bus.in_range = world.in_range
    if holder is not None:
        holder.update(world=world, bus=bus)
    make = robot_factory(sc, planner(sc, world) if sc.placement.rule == "optimal" and sc.path is None else None)
    robots = [make(i, bus) for i in range(sc.robots.count)]
    tasks = [asyncio.create_task(r.run(), name=f"robot{i}") for i, r in enumerate(robots)]
    world_task = asyncio.create_task(world.run(), name="world")
    loop = asyncio.get_running_loop()

    async def watch() -> None:
        while not world.finished.is_set():
            done = sum(f.completed_at is not None for f in world.formations)
            progress.show(f"{sc.name} seed {seed}: t = {loop.time():6.1f} s, "
                          f"{done}/{len(world.formations)} formations")
            await asyncio.sleep(1.0)

    async def faults() -> None:
        """Crashes, restarts and stalls of the scenario's [[faults]] (partitions are the
        world's); a stall is its start and its end (tools/launch/stall.py)."""
        restarts = 0
        stalls: dict[int, Stall] = {}
        for at, kind, i in fault_schedule(sc):
            await asyncio.sleep(max(0.0, at - (loop.time() - world.t0)))
            if kind == "stall":
                stalls[i] = Stall(robots[i])
                stalls[i].begin()
                world.fault(i, "stall")
            elif kind == "stall_end":
                stalls.pop(i).end()
                world.fault(i, "stall_end")
            elif kind == "crash":
                robots[i].stop()
                await asyncio.gather(tasks[i], return_exceptions=True)
                world.fault(i, "robot_down", cause="crash")
            else:
                restarts += 1
                robots[i] = make(i, bus, restarts)
                tasks[i] = asyncio.create_task(robots[i].run(), name=f"robot{i}-{restarts}")
                world.fault(i, "robot_up", cause="restart")

    watcher = asyncio.create_task(watch())
    # tests inject hostile traffic through this hook; it runs beside the robots
    extra = [asyncio.create_task(chaos(bus))] if chaos is not None else []
    if sc.faults:
        extra.append(asyncio.create_task(faults(), name="faults"))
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
                  messages: dict[str, int], reasons: dict[str, int],
                  air: dict[int, list[int]], air_max: int, agree: dict[int, list] | None,
                  channel: dict[str, float] | None = None) -> dict[str, Any]:
    """summary.json (docs/design.md, "Running"), the same for every transport; ``air``:
    robot -> [bytes, messages] it transmitted on its radio key, ``agree`` the same while
    agreeing (transport/bus.py, Counters);
    ``channel``: the in-memory bus's channel figures (MemoryBus.channel_summary), none over
    a real network."""
    return {
        "scenario": sc.name, "seed": seed, "transport": transport, "completed": world.completed,
        "sim_time": round(world.sim_time, 6), "wall_time": round(wall, 3),
        "speedup": round(world.sim_time / wall, 1) if wall > 0 else None,
        "min_separation": round(world.min_separation, 6) if np.isfinite(world.min_separation) else None,
        "collisions": world.contacts,
        "messages": messages,
        "rejected_reasons": dict(sorted(reasons.items())),
        "radio": radio_summary(air, air_max, sc.robots.count, world.sim_time, agree),
        **({"channel": channel} if channel is not None else {}),
        "premature": {"estimate_crossed_early": world.early_estimates, "switched_early": world.early_switches},
        "faults": world.events.get("fault", 0),
        # the world's lag, and how often a robot halted on an old view of itself (agents/freshness.py)
        "overload": {**world.overload.summary(),
                     "robot_halts": world.events.get("stale_pose", 0) + world.events.get("late_loop", 0)},
        **world.summary(),
    }


def run(sc: Scenario, seed: int | None = None, out: Path | None = None, progress: bool = False,
        chaos: Any = None, key: bytes | None = None) -> dict[str, Any]:
    """Run a scenario in-process on the virtual clock; write and return summary.json.

    ``key``: the team key (transport/auth.py); None takes it from the environment, if set."""
    seed = sc.seed if seed is None else seed
    if key is None:
        key = load_team_key(None)
    prog = Progress(progress)
    wall0 = time.perf_counter()
    holder: dict[str, Any] = {}
    try:
        res = vtime.run(_run(sc, seed, out, prog, chaos, holder, key))
    except Exception as exc:
        # our bug: stay loud, but do not lose the run's output
        if out is not None and "world" in holder:
            s = build_summary(sc, seed, "memory", holder["world"], time.perf_counter() - wall0,
                              holder["bus"].counters.as_dict(), holder["bus"].counters.reasons,
                              holder["bus"].counters.air, holder["bus"].counters.air_max, None,
                              holder["bus"].channel_summary())
            s["completed"] = False
            s["error"] = f"{type(exc).__name__}: {exc}"
            write_summary(out / "summary.json", s)
        raise
    wall = time.perf_counter() - wall0
    world: World = res["world"]
    bus: MemoryBus = res["bus"]
    c = bus.counters
    c.agreeing_until(world.t0 + world.sim_time)
    summary = build_summary(sc, seed, "memory", world, wall, c.as_dict(), c.reasons, c.air, c.air_max,
                            c.agree, bus.channel_summary())
    prog.show(f"{sc.name} seed {seed}: {'completed' if world.completed else 'NOT completed'} "
              f"at t = {world.sim_time:.1f} s in {wall:.1f} s wall", final=True)
    if out is not None:
        write_summary(out / "summary.json", summary)
    return summary
