"""``formation ros2-sim SCENARIO``: N unicycles that behave, on the ROS 2 side, as robots
behind a ``diff_drive_controller`` do — for trying the ROS 2 adapter and recorder with no
robot (``formation run --transport ros2`` starts one).

Each robot publishes its pose on its pose topic (rmw_zenoh's keys, attachment, liveliness:
transport/ros2.py) at ``sensing.rate``, with the scenario's sensing noise — odometry from
its start, or motion capture in the world's frame (``[ros2] origin``) — and obeys
``cmd_vel``: the twist it last got, clamped to the scenario's ``v_max`` and ``omega_max`` as
a robot's own limits clamp it, held for ``[ros2] command_timeout`` (0.5 s) and then zero.
That timeout is what stops a robot whose agent dies; set the same on a real robot's
controller (docs/ros2.md).  The motion is world/dynamics.py's exact unicycle step.

It counts what it got (``--log FILE``, JSON at exit): commands per robot, commands over
the limits, timeouts, and samples that did not decode.
"""

from __future__ import annotations

import asyncio
import json
import math
import signal
import sys
from pathlib import Path

import numpy as np

from formation.scenarios.load import starts
from formation.scenarios.schema import Ros2, Scenario
from formation.transport import clock, rmw
from formation.transport.ros2 import Frames, Node, ZenohWire, cmd_topic, namespace_of, pose_topic, stamp_now
from formation.world import dynamics


class Emulator:
    """The robots' bodies and their ROS 2 side, on one wire."""

    def __init__(self, sc: Scenario, cfg: Ros2, wire, seed: int) -> None:
        self.sc, self.cfg, self.wire = sc, cfg, wire
        n = self.n = sc.robots.count
        self.poses = np.array(starts(sc, seed), dtype=float)
        self.v = np.zeros(n)
        self.omega = np.zeros(n)
        self.cmd_at = np.full(n, -math.inf)
        self.frames = Frames(cfg.pose_origin, self.poses)
        self.rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(3)[2])
        self.counts = {"commands": [0] * n, "over_limit": 0, "timeouts": 0, "bad": 0, "poses": 0}
        self.pubs = []
        self._subs = []
        for i in range(n):
            node = Node(wire, cfg, namespace_of(cfg, i), "diff_drive_emulator", nid=i + 1)
            self.pubs.append(node.publisher(pose_topic(cfg, i), cfg.pose.type))
            self._subs.append(node.subscription(cmd_topic(cfg, i), cfg.cmd.type, lambda p, i=i: self._on_cmd(i, p)))
        self._t: float | None = None

    def _on_cmd(self, i: int, payload: bytes) -> None:
        try:
            v, w = rmw.decode_twist(self.cfg.cmd.type, payload)
        except ValueError:
            self.counts["bad"] += 1
            return
        now = asyncio.get_running_loop().time()
        self._advance(now)
        sc = self.sc
        if abs(v) > sc.robots.v_max + 1e-9 or abs(w) > sc.omega_max + 1e-9:
            self.counts["over_limit"] += 1
        self.v[i] = max(-sc.robots.v_max, min(sc.robots.v_max, v))
        self.omega[i] = max(-sc.omega_max, min(sc.omega_max, w))
        self.cmd_at[i] = now
        self.counts["commands"][i] += 1

    def _advance(self, now: float) -> None:
        """Bring the bodies to ``now``, each on its twist until its command timeout."""
        if self._t is None:
            self._t = now
        timeout = self.cfg.command_timeout
        while now > self._t:
            end, stale = dynamics.held_until(self._t, now, self.v, self.omega, self.cmd_at, timeout)
            if end > self._t:
                self.poses = dynamics.step(self.poses, self.v, self.omega, end - self._t)
                self._t = end
            if stale is not None:
                self.counts["timeouts"] += int(stale.sum())
                self.v[stale] = 0.0
                self.omega[stale] = 0.0

    def publish(self, now: float) -> None:
        self._advance(now)
        s, cfg = self.sc.sensing, self.cfg
        stamp = stamp_now()
        for i, (x, y, th) in enumerate(self.poses.tolist()):
            if s.position_noise:
                x, y = x + self.rng.normal(0.0, s.position_noise), y + self.rng.normal(0.0, s.position_noise)
            if s.heading_noise:
                th = th + self.rng.normal(0.0, s.heading_noise)
            xo, yo, tho = self.frames.from_world(i, x, y, th)
            if cfg.pose.type == "nav_msgs/msg/Odometry":
                payload = rmw.encode_odometry(stamp, cfg.frame_id, "base_link", xo, yo, tho,
                                              float(self.v[i]), float(self.omega[i]))
            else:
                payload = rmw.encode_pose_stamped(stamp, "world", xo, yo, tho)
            self.pubs[i].put(payload, stamp)
        self.counts["poses"] += 1

    def close(self) -> None:
        for s in self._subs:
            s.close()


async def _emulate(sc: Scenario, seed: int, listen: list[str], connect: list[str], log: Path | None,
                   duration: float | None) -> int:
    loop = asyncio.get_running_loop()
    cfg = sc.ros2 or Ros2()
    wire = ZenohWire.open(connect, loop, listen)
    done = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, done.set)
    emu = Emulator(sc, cfg, wire, seed)
    print(f"formation ros2-sim: {sc.robots.count} robots up ({cfg.pose.type} on {pose_topic(cfg, 0)}, "
          f"{cfg.cmd.type} on {cmd_topic(cfg, 0)}, ...)", file=sys.stderr, flush=True)
    period = 1.0 / sc.sensing.rate
    t0 = loop.time()
    k = 0
    try:
        while not done.is_set() and (duration is None or loop.time() - t0 < duration):
            emu.publish(loop.time())
            k += 1
            try:
                await asyncio.wait_for(done.wait(), timeout=max(0.0, t0 + k * period - loop.time()))
            except TimeoutError:
                pass
    finally:
        emu.close()
        await wire.close()
        if log is not None:
            log.write_text(json.dumps(emu.counts) + "\n")
    return 0


def emulate_main(sc: Scenario, seed: int, listen: list[str], connect: list[str], speed: float,
                 log: Path | None = None, duration: float | None = None) -> int:
    return clock.run(_emulate(sc, seed, listen, connect, log, duration), speed=speed)
