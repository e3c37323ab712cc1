"""Multi-process runs over Zenoh: the world process and the agent processes (each hosting
one robot or several, on one session: transport/hosted.py); tools/launch/spawn.py starts
them on one host for ``formation run --transport zenoh [--procs K]``.

    formation world SCENARIO --listen tcp/0.0.0.0:7447 --out DIR [--speed K]
    formation agent SCENARIO --id 3 --connect tcp/10.0.0.5:7447 [--speed K]
    formation agent SCENARIO --ids 0-24 --connect tcp/10.0.0.5:7447 [--speed K]

The robot and world code is the in-process code; only the bus (transport/zenoh.py) and
the clock (transport/clock.py, wall time x K) differ.  The world waits, bounded, until
every robot of the scenario is up (liveliness token + hello at the same speed) before it
starts the clock; robot processes that die or come back are fault events in the trace.
SIGINT/SIGTERM end any process within a second, and the world still writes summary.json.
"""

from __future__ import annotations

import asyncio
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from formation.agents.actor import Actor
from formation.scenarios.load import starts
from formation.scenarios.schema import Scenario
from formation.tools.launch.ids import ids_text
from formation.tools.launch.run import build_summary, robot_factory
from formation.transport import clock
from formation.transport import messages as m
from formation.transport.auth import OVERHEAD, mac_hint, secure
from formation.transport.bus import REJECTED, Inbox, key, robot_of
from formation.transport.hosted import Host
from formation.transport.zenoh import ZenohBus, ZenohOptions
from formation.world.liveness import Liveness
from formation.world.trace import write_summary
from formation.world.world import World


class DeployError(Exception):
    """A user-facing failure of a multi-process run (one line, exit code given)."""

    def __init__(self, message: str, code: int = 1) -> None:
        super().__init__(message)
        self.code = code


def _signals(loop: asyncio.AbstractEventLoop, on_signal) -> None:
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, on_signal)
        except (NotImplementedError, RuntimeError):
            pass


# ---------------------------------------------------------------------------- world
async def _world(sc: Scenario, seed: int, opts: ZenohOptions, out: Path, speed: float, wait: float,
                 log=print, team_key: bytes | None = None, ros2: str | None = None) -> dict[str, Any]:
    """The world process; with ``ros2`` (the ROS 2 router, "" for the scenario's) the
    recorder of a run on ROS 2 robots (tools/launch/ros2.py)."""
    loop = asyncio.get_running_loop()
    bus = secure(ZenohBus.open(opts, loop), team_key)    # all links signed (transport/auth.py)
    world: World | None = None
    liveness: Liveness | None = None
    interrupted = asyncio.Event()
    _signals(loop, interrupted.set)
    ros = None
    if ros2 is not None:
        from formation.tools.launch.ros2 import RecorderSide

        ros = RecorderSide(sc, seed, ros2 or None, bus, interrupted.set)
    transport = "zenoh" if ros is None else "ros2"
    name = "formation world" if ros is None else "formation record"
    n = sc.robots.count
    alive: dict[int, bool] = {}
    hello: dict[int, m.Hello] = {}
    changed = asyncio.Event()

    def on_alive(k: str, up: bool) -> None:
        rid = robot_of(k)
        if rid is None or not 0 <= rid < n:
            return
        alive[rid] = up
        changed.set()
        if liveness is not None and not world.ended:
            liveness.hint(rid, up, loop.time())       # a hint: the evidence is its commands

    inbox = Inbox()
    hello_sub = bus.subscribe(key(sc.team, "hello") + "/*", inbox)
    bus.watch(key(sc.team, "alive") + "/*", on_alive)

    async def read_hello() -> None:
        async for k, payload in inbox:
            try:
                msg = m.decode(payload)
            except m.Rejected as exc:
                bus.counters.reject(exc.reason)
                continue
            if not isinstance(msg, m.Hello):
                bus.counters.reject("wrong-key")
            elif msg.sender != robot_of(k) or not 0 <= msg.sender < n:
                bus.counters.reject("wrong-sender")
            else:
                hello[msg.sender] = msg
                changed.set()

    reader = asyncio.create_task(read_hello())
    wall0 = time.perf_counter()
    try:
        # -- wait until every robot is up, bounded --
        deadline = time.perf_counter() + wait
        last_note = 0.0
        while True:
            up = sorted(i for i in range(n) if alive.get(i) and i in hello)
            if ros is not None:
                up = sorted(set(up) - set(ros.missing()))       # and its pose has come
            wrong = [(i, h.speed) for i, h in sorted(hello.items()) if abs(h.speed - speed) > 1e-9]
            if wrong:
                i, s = wrong[0]
                raise DeployError(f"{name}: robot {i} runs at --speed {s:g}, the world at --speed {speed:g}; "
                                  "start every process with the same --speed", code=2)
            if len(up) == n:
                break
            if interrupted.is_set():
                raise DeployError(f"{name}: interrupted while waiting for robots", code=1)
            if time.perf_counter() > deadline:
                missing = [i for i in range(n) if i not in up]
                poses = "" if ros is None else f"; no pose yet from {ros.missing()} on {ros2 or ros.cfg.router}"
                raise DeployError(f"{name}: robots {missing} did not come up within {wait:g} s "
                                  f"(listening on {opts.listen or opts.connect}{poses}){mac_hint(bus.counters)}",
                                  code=1)
            if time.perf_counter() - last_note > 5.0:
                last_note = time.perf_counter()
                log(f"{name}: waiting for robots, {len(up)}/{n} up", file=sys.stderr)
            changed.clear()
            try:
                await asyncio.wait_for(changed.wait(), timeout=0.5 * speed)
            except TimeoutError:
                pass
        hello_sub.close()
        log(f"{name}: all {n} robots up, starting the clock", file=sys.stderr)
        bus.publish(key(sc.team, "control"), m.encode(m.Control("start", loop.time())))
        ss = np.random.SeedSequence(seed)
        world_ss, _ = ss.spawn(2)
        warn = lambda line: log(line, file=sys.stderr)      # noqa: E731
        if ros is None:
            world = World(sc, bus, np.random.default_rng(world_ss), starts(sc, seed), out, warn=warn)
        else:
            from formation.world.observed import Recorder

            world = Recorder(sc, bus, np.random.default_rng(world_ss), np.array(ros.poses()), out, warn=warn,
                             all_in_range=ros.cfg.radio == "all")
            ros.attach(world.observe)
        world.expect_stats = True
        liveness = Liveness(world.alive, world.fault)
        world.on_command = liveness.command
        for rid, up in alive.items():
            if not up:
                liveness.hint(rid, False, loop.time())
        stopper = asyncio.create_task(interrupted.wait())
        runner = asyncio.create_task(world.run())
        checker = asyncio.create_task(_check_liveness(liveness, runner))
        await asyncio.wait({runner, stopper}, return_when=asyncio.FIRST_COMPLETED)
        if not runner.done():
            if ros is not None:                 # a real robot: every one stops now
                ros.estop()
                world.fault(None, "estop")
            world.stop()
            await runner
        stopper.cancel()
        checker.cancel()
        await asyncio.gather(checker, return_exceptions=True)
        wall = time.perf_counter() - wall0
        # as the in-memory bus counts them: one "sent" per intended receiver (every other
        # robot of the team), delivered and rejected as the receivers counted them, and
        # dropped what was sent and not delivered (out of range: the network never carried
        # it, transport/hosted.py; or lost); radio_filtered: what robot processes received
        # and no robot of theirs was in range of
        msgs = {"sent": 0, "delivered": 0, "dropped": 0, "rejected": bus.counters.rejected}
        publications = air_max = filtered = declared = undeclared = 0
        air: dict[int, list[int]] = {}
        agree: dict[int, list] = {}
        reasons = dict(bus.counters.reasons)             # the world's, then every process's
        for rid, st in world.stats.items():
            publications += st.get("sent", 0)
            air[rid] = [st.get("air_bytes", 0), st.get("air_msgs", 0)]
            agree[rid] = [st.get("agree_bytes", 0), st.get("agree_msgs", 0), st.get("agree_s", 0.0), None]
            air_max = max(air_max, st.get("air_max", 0))
            filtered += st.get("radio_filtered", 0)
            declared += st.get("radio_declared", 0)
            undeclared += st.get("radio_undeclared", 0)
            for k2 in ("delivered", "rejected"):
                msgs[k2] += st.get(k2, 0)
            for k2, v in st.items():
                if k2.startswith(REJECTED):
                    why = k2.removeprefix(REJECTED)
                    reasons[why] = reasons.get(why, 0) + int(v)
        msgs["sent"] = publications * (n - 1)
        msgs["dropped"] = max(0, msgs["sent"] - msgs["delivered"])
        summary = build_summary(sc, seed, transport, world, wall, msgs, reasons, air, air_max, agree)
        summary["radio_filtered"] = filtered
        summary["liveliness_refuted"] = liveness.forged    # "gone" tokens its commands outlived
        summary["radio_subscriptions"] = {"declared": declared, "undeclared": undeclared}
        summary["speed"] = speed
        summary["publications"] = publications
        summary["stats_from"] = sorted(world.stats)
        summary["interrupted"] = world.stopped_early
        write_summary(out / "summary.json", summary)
        return summary
    except DeployError:
        if world is None:
            # nothing ran: still leave a summary behind so that tools see what happened
            write_summary(out / "summary.json", {"scenario": sc.name, "seed": seed, "transport": transport,
                                                 "completed": False, "sim_time": 0.0,
                                                 "wall_time": round(time.perf_counter() - wall0, 3),
                                                 "formations": [{"name": f.name, "completed_at": None,
                                                                 "assignment": None} for f in sc.formations]})
        raise
    finally:
        reader.cancel()
        await asyncio.gather(reader, return_exceptions=True)
        if world is not None:
            world.close_trace()
        if ros is not None:
            await ros.close()
        await bus.close()


async def _check_liveness(liveness: Liveness, runner: asyncio.Task) -> None:
    """The liveliness hints that are due, four times a second of the run's clock."""
    loop = asyncio.get_running_loop()
    while not runner.done():
        await asyncio.sleep(0.25)
        liveness.check(loop.time())


def world_main(sc: Scenario, seed: int, opts: ZenohOptions, out: Path, speed: float, wait: float,
               team_key: bytes | None = None, ros2: str | None = None) -> int:
    out.mkdir(parents=True, exist_ok=True)
    summary = clock.run(_world(sc, seed, opts, out, speed, wait, team_key=team_key, ros2=ros2), speed=speed)
    return 0 if summary["completed"] else 1


# ---------------------------------------------------------------------------- agent
async def _agent(sc: Scenario, ids: list[int], opts: ZenohOptions, speed: float, wait: float,
                 team_key: bytes | None = None, ros2: str | None = None, seed: int | None = None) -> int:
    """An agent process; with ``ros2`` (the ROS 2 router, "" for the scenario's) its robots'
    poses and commands are ROS 2 topics (tools/launch/ros2.py)."""
    loop = asyncio.get_running_loop()
    net = secure(ZenohBus.open(opts, loop), team_key)    # same key and scope as the world's
    host = Host(net, sc.team, ids, tag_bytes=OVERHEAD if team_key is not None else 0, loop=loop,
                size=sc.robots.count)
    # a restarted process is a new incarnation: its lines and broadcasts beat its old ones
    incarnation = time.time_ns() // 1_000_000 - 1_735_689_600_000       # ms since 2025-01-01
    make = robot_factory(sc)                              # Robot, or PathRobot for [path]
    buses = {rid: host.bus(rid) for rid in ids}
    ros = None
    if ros2 is not None:
        from formation.tools.launch.ros2 import AgentSide

        ros = AgentSide(sc, sc.seed if seed is None else seed, ros2 or None, buses, net)
        buses = dict(ros.buses)
    robots = [make(rid, buses[rid], incarnation=incarnation) for rid in ids]
    name = f"formation agent {ids_text(ids)}"

    def stop() -> None:
        for r in robots:
            r.stop()

    def interrupt() -> None:            # Ctrl-C, SIGTERM: on ROS 2 robots, an e-stop of the team
        if ros is not None:
            ros.estop()
        stop()

    _signals(loop, interrupt)
    tasks: list[asyncio.Task] = []
    ann: asyncio.Task | None = None
    try:
        for rid in ids:
            net.declare_token(key(sc.team, "alive", rid))
        net.watch(key(sc.team, "alive") + "/*", lambda k, up: _on_peer(robots, k, up))
        hellos = [(key(sc.team, "hello", rid), rid) for rid in ids]

        async def announce() -> None:
            while True:
                for k, rid in hellos:
                    net.publish(k, m.encode(m.Hello(rid, loop.time(), speed, os.getpid())))
                await asyncio.sleep(0.5 * speed)

        ann = asyncio.create_task(announce())
        tasks = [asyncio.create_task(r.run(), name=f"robot{r.id}") for r in robots]
        print(f"{name}: up, waiting for the world", file=sys.stderr, flush=True)
        t_end = time.perf_counter() + wait
        # up once the world is: its topology (and, on ROS 2 robots, each robot's own pose)
        while any(r.pose is None or (ros is not None and r.nbrs is None) for r in robots) \
                and not any(t.done() for t in tasks):
            if time.perf_counter() > t_end:
                world = "world" if ros is None else "recorder"
                waits = [] if ros is None else ros.waiting([r.id for r in robots if r.pose is None])
                raise DeployError(f"{name}: no {world} within {wait:g} s "
                                  f"(connect {opts.connect or 'none'}, listen {opts.listen or 'none'})"
                                  + "".join(f"; {w}" for w in waits) + mac_hint(net.counters))
            await asyncio.sleep(0.1 * speed)
        # a robot's bug ends its process loudly: the others stop, the error is raised
        done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_EXCEPTION)
        for t in done:
            if not t.cancelled() and t.exception() is not None:
                raise t.exception()  # type: ignore[misc]
        return 0
    finally:
        stop()
        await asyncio.gather(*tasks, return_exceptions=True)
        if ann is not None:
            ann.cancel()
            await asyncio.gather(ann, return_exceptions=True)
        if ros is not None:
            await ros.close()
        await host.close()
        await net.close()


def _on_peer(robots: list[Actor], k: str, up: bool) -> None:
    rid = robot_of(k)
    if rid is None:
        return
    for robot in robots:
        if rid != robot.id:
            robot.liveliness(rid, up)


def agent_main(sc: Scenario, ids: list[int], opts: ZenohOptions, speed: float, wait: float,
               team_key: bytes | None = None, ros2: str | None = None, seed: int | None = None) -> int:
    """One agent process hosting robots ``ids`` (``tools.launch.ids.parse_ids``)."""
    bad = [i for i in ids if not 0 <= i < sc.robots.count]
    if not ids or bad:
        raise DeployError(f"formation agent: {'no robot ids' if not ids else f'robot {bad[0]}'} "
                          f"is not a robot of {sc.name} (0..{sc.robots.count - 1})", code=2)
    return clock.run(_agent(sc, ids, opts, speed, wait, team_key=team_key, ros2=ros2, seed=seed), speed=speed)
