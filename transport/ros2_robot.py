"""The ROS 2 adapter of an agent: its robots' poses come from their pose topics and their
commands go to their ``cmd_vel`` (transport/ros2.py), while the rest of a robot's traffic
stays on our own bus.

``RobotBus`` decorates the bus a robot gets from its process (transport/hosted.py): the
actor subscribes its pose key and publishes its command key as it does against the
physics process, and never knows the difference.

- A pose sample of robot i becomes the ``Pose`` message the physics process would have
  sent: in the world's frame (``Frames``), stamped on arrival — robots' clocks are often
  not synchronised with ours, so the age of a pose is judged from when it came; a topic
  that stops still stops the robot within ``pose_timeout`` (agents/freshness.py).  Its
  ``nearby`` (the proximity sensor) is every other robot whose pose is within
  ``sensing.proximity``, from their own topics, as motion capture sees them (``PoseFeed``
  subscribes every robot's pose topic for it; with no proximity sensor, only its own).
  A sample that does not decode is refused and counted ("bad-ros2").
- A command goes to ``cmd_vel`` clamped to the scenario's ``v_max`` and ``omega_max`` —
  the robot's limits hold whatever the controller asked — and also to our command key,
  where the recorder hears it as the physics process does (a robot whose commands stop is
  ``silent``; liveliness hints are decided on them: transport/hints.py).
- ``halt`` puts a zero twist on ``cmd_vel`` (an e-stop, the end of the run, Ctrl-C):
  a robot that keeps its last command until its own timeout would drive on till then.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Iterable

from formation.scenarios.schema import Ros2
from formation.transport import messages as m
from formation.transport import rmw
from formation.transport.bus import Bus, Inbox, Subscription, key
from formation.transport.ros2 import Closer, Frames, Node, Publisher, cmd_topic, pose_topic, stamp_now

NEARBY_FRESH = 0.5      # s: another robot's pose older than this is not sensed as nearby


class PoseFeed:
    """Every robot's latest pose (world frame, loop time of arrival), from its pose topic;
    each hosted robot's own handed to its inbox as it comes."""

    def __init__(self, node: Node, cfg: Ros2, team: str, frames: Frames, watch: Iterable[int],
                 hosted: Iterable[int], proximity: float, reject: Callable[[int | None, str], None]) -> None:
        self.cfg, self.team, self.frames, self.proximity = cfg, team, frames, proximity
        self.reject = reject
        self.latest: dict[int, tuple[float, float, float, float]] = {}
        self.on_pose: Callable[[int, float, float, float], None] | None = None   # (the recorder's)
        self._inboxes: dict[int, Inbox] = {}
        self._keys = {i: key(team, "pose", i) for i in hosted}
        self._subs: list[Closer] = [node.subscription(pose_topic(cfg, j), cfg.pose.type,
                                                      lambda p, j=j: self._on(j, p)) for j in watch]

    def listen(self, rid: int, inbox: Inbox) -> Subscription:
        self._inboxes[rid] = inbox
        return _Forget(self._inboxes, rid)

    def _on(self, j: int, payload: bytes) -> None:          # on the event loop
        try:
            _, x, y, th = rmw.decode_pose(self.cfg.pose.type, payload)
        except ValueError:
            self.reject(j if j in self._keys else None, "bad-ros2")
            return
        x, y, th = self.frames.to_world(j, x, y, th)
        now = asyncio.get_running_loop().time()
        self.latest[j] = (x, y, th, now)
        if self.on_pose is not None:
            self.on_pose(j, x, y, th)
        inbox = self._inboxes.get(j)
        if inbox is None:
            return
        near = [[xk, yk] for k, (xk, yk, _, tk) in self.latest.items()
                if k != j and now - tk <= NEARBY_FRESH and math.hypot(xk - x, yk - y) <= self.proximity]
        payload = m.encode(m.Pose(j, now, x, y, th, near))
        deliver = getattr(inbox, "deliver", inbox.put)
        deliver(self._keys[j], payload)

    def close(self) -> None:
        for s in self._subs:
            s.close()
        self._inboxes.clear()


class _Forget:
    def __init__(self, d: dict, k: int) -> None:
        self.d, self.k = d, k

    def close(self) -> None:
        self.d.pop(self.k, None)


class RobotBus:
    """Robot ``rid``'s bus with its pose and commands on ROS 2 (see the module)."""

    def __init__(self, inner: Bus, feed: PoseFeed, cmd: Publisher, rid: int, team: str, cfg: Ros2,
                 v_max: float, omega_max: float) -> None:
        self.inner, self.feed, self.cmd, self.id, self.cfg = inner, feed, cmd, rid, cfg
        self.v_max, self.omega_max = v_max, omega_max
        self.counters = inner.counters
        self.filters_range = getattr(inner, "filters_range", True)
        self._pose_key = key(team, "pose", rid)
        self._cmd_key = key(team, "cmd", rid)
        self.last: tuple[float, float] | None = None      # the twist last put on cmd_vel

    def publish(self, k: str, payload: bytes) -> None:
        if k == self._cmd_key:
            try:
                c = m.decode(payload)
            except m.Rejected:          # (our own encoding: cannot happen)
                c = None
            if isinstance(c, m.Command):
                self.twist(c.v, c.omega)
        self.inner.publish(k, payload)

    def twist(self, v: float, omega: float) -> None:
        """Put one command on cmd_vel, within the robot's limits."""
        v = max(-self.v_max, min(self.v_max, v)) if math.isfinite(v) else 0.0
        omega = max(-self.omega_max, min(self.omega_max, omega)) if math.isfinite(omega) else 0.0
        stamp = stamp_now()
        self.cmd.put(rmw.encode_twist(self.cfg.cmd.type, stamp, self.cfg.frame_id, v, omega), stamp)
        self.last = (v, omega)

    def halt(self) -> None:
        self.twist(0.0, 0.0)

    def subscribe(self, pattern: str, inbox: Inbox, owner: int | None = None) -> Subscription:
        if pattern == self._pose_key:
            return self.feed.listen(self.id, inbox)
        return self.inner.subscribe(pattern, inbox, owner)

    async def close(self) -> None:
        self.halt()
        await self.inner.close()


def adapt(node: Node, cfg: Ros2, team: str, n: int, frames: Frames, proximity: float,
          buses: dict[int, Bus], v_max: float, omega_max: float) -> tuple[PoseFeed, dict[int, RobotBus]]:
    """The ROS 2 side of an agent process hosting ``buses`` (robot id -> its bus)."""
    def reject(rid: int | None, reason: str) -> None:
        bus = buses.get(rid) if rid is not None else next(iter(buses.values()))
        bus.counters.reject(reason)

    hosted = sorted(buses)
    feed = PoseFeed(node, cfg, team, frames, range(n) if proximity > 0 else hosted, hosted, proximity, reject)
    robots = {rid: RobotBus(bus, feed, node.publisher(cmd_topic(cfg, rid), cfg.cmd.type), rid, team, cfg,
                            v_max, omega_max) for rid, bus in buses.items()}
    return feed, robots
