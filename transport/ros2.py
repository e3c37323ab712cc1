"""ROS 2 topics over Zenoh as rmw_zenoh carries them (transport/rmw.py): the wire, a node of
ours on it, and the frames a robot's pose is given in.

Three parties use it: an agent's adapter (transport/ros2_robot.py: its robot's pose comes
from the robot's pose topic, its commands go to the robot's ``cmd_vel``), the recorder that
stands in for the physics process on a real run (world/observed.py, tools/launch/ros2.py),
and the robot emulator (tools/launch/ros2sim.py).  Robot-to-robot traffic stays on our own
keys (transport/bus.py): only the robot's own topics are ROS 2's.

**The wire.**  ``ZenohWire`` is one zenoh session, reached at ``[ros2] router`` (an
``rmw_zenohd``; ROS 2's default is ``tcp/localhost:7447``), in peer mode with multicast
scouting off, as rmw_zenoh's own sessions run.  A sample is put with rmw_zenoh's
attachment (sequence number, source timestamp, GID: an rmw_zenoh subscriber drops a
sample without one), and a zenoh callback only hands the payload to the event loop, as
transport/zenoh.py does.  ``LocalWire`` is the same in one process, for tests on the
virtual clock.

**A node** declares its liveliness token and one per publisher and subscription, so that
``ros2 node list`` and ``ros2 topic list`` on the robots' network show ours (rmw_zenoh
matches data on the data key alone; the tokens are for the graph).

**Frames.**  A pose topic is either odometry, whose (0, 0, 0) is where the robot started —
its start pose in the scenario, where it must be placed — or motion capture, already in
the world's frame (``[ros2] origin``: "start" or "world").  ``Frames`` turns one into the
other; the emulator publishes odometry the way a robot's ``diff_drive_controller`` does.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np
import zenoh

from formation.scenarios.load import ros_topic
from formation.scenarios.schema import Ros2
from formation.transport import rmw
from formation.transport.bus import Handler
from formation.transport.zenoh import Bridge, ZenohOptions, open_session


class Closer(Protocol):
    def close(self) -> None: ...


class Wire(Protocol):
    zid: str

    def put(self, k: str, payload: bytes, attachment: bytes) -> None: ...
    def subscribe(self, k: str, on_payload: Callable[[bytes], None]) -> Closer: ...
    def token(self, k: str) -> None: ...
    async def close(self) -> None: ...


class ZenohWire:
    """One zenoh session on the ROS 2 side (its own: the robots' router may not be ours)."""

    def __init__(self, session: zenoh.Session, loop: asyncio.AbstractEventLoop) -> None:
        self.session, self.loop = session, loop
        self.zid = str(session.info.zid())
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._decl: list = []
        self._closed = False

    @classmethod
    def open(cls, endpoints: list[str], loop: asyncio.AbstractEventLoop, listen: list[str] | None = None) -> ZenohWire:
        return cls(open_session(ZenohOptions(connect=list(endpoints), listen=list(listen or []))), loop)

    def put(self, k: str, payload: bytes, attachment: bytes) -> None:
        if self._closed:
            return
        pub = self._pubs.get(k)
        if pub is None:
            pub = self._pubs[k] = self.session.declare_publisher(k)
        pub.put(payload, attachment=attachment)

    def subscribe(self, k: str, on_payload: Callable[[bytes], None]) -> Closer:
        # batched to the loop, as our bus's subscriptions are (transport/zenoh.py)
        bridge = Bridge(self.loop, Handler(lambda k, p: on_payload(p)), None)
        sub = self.session.declare_subscriber(k, bridge.callback)
        self._decl.append(sub)
        return _Undeclare(sub, bridge)

    def token(self, k: str) -> None:
        self._decl.append(self.session.liveliness().declare_token(k))

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for d in [*self._decl, *self._pubs.values()]:
            try:
                d.undeclare()
            except Exception:       # already undeclared
                pass
        await asyncio.get_running_loop().run_in_executor(None, self.session.close)


class _Undeclare:
    def __init__(self, sub, bridge: Bridge) -> None:
        self.sub, self.bridge = sub, bridge

    def close(self) -> None:
        self.bridge.closed = True
        try:
            self.sub.undeclare()
        except Exception:
            pass


class LocalWire:
    """The wire in one process: every put reaches the subscribers of its key at the top
    of the loop (``call_soon``), never inside the publisher's code."""

    zid = "0" * 32

    def __init__(self) -> None:
        self.subs: dict[str, list[Callable[[bytes], None]]] = {}
        self.tokens: list[str] = []
        self.puts: list[tuple[str, bytes, bytes]] = []      # (key, payload, attachment), in order

    def put(self, k: str, payload: bytes, attachment: bytes) -> None:
        self.puts.append((k, payload, attachment))
        for fn in self.subs.get(k, ()):
            asyncio.get_running_loop().call_soon(fn, payload)

    def subscribe(self, k: str, on_payload: Callable[[bytes], None]) -> Closer:
        self.subs.setdefault(k, []).append(on_payload)
        return _Remove(self.subs[k], on_payload)

    def token(self, k: str) -> None:
        self.tokens.append(k)

    async def close(self) -> None:
        self.subs.clear()


class _Remove:
    def __init__(self, fns: list, fn) -> None:
        self.fns, self.fn = fns, fn

    def close(self) -> None:
        if self.fn in self.fns:
            self.fns.remove(self.fn)


class Publisher:
    """One topic we publish: rmw_zenoh's attachment on every sample."""

    def __init__(self, wire: Wire, k: str, gid: bytes) -> None:
        self.wire, self.key, self.gid = wire, k, gid
        self.seq = 0

    def put(self, payload: bytes, stamp_ns: int) -> None:
        self.seq += 1
        self.wire.put(self.key, payload, rmw.Attachment(self.seq, stamp_ns, self.gid).encode())


class Node:
    """A ROS 2 node of ours: its token, and its publishers' and subscriptions' tokens."""

    def __init__(self, wire: Wire, cfg: Ros2, namespace: str, name: str, nid: int = 0) -> None:
        self.wire, self.cfg, self.namespace, self.name, self.nid = wire, cfg, namespace, name, nid
        self._eid = nid * 1000
        wire.token(rmw.node_token(cfg.domain_id, wire.zid, nid, namespace, name))

    def _entity(self, kind: str, fq: str, type_name: str) -> str:
        self._eid += 1
        cfg = self.cfg
        self.wire.token(rmw.entity_token(cfg.domain_id, self.wire.zid, self.nid, self._eid, kind,
                                         self.namespace, self.name, fq, type_name, cfg.distro))
        return rmw.data_key(cfg.domain_id, fq, type_name, cfg.distro)

    def publisher(self, fq: str, type_name: str) -> Publisher:
        return Publisher(self.wire, self._entity("MP", fq, type_name), rmw.new_gid())

    def subscription(self, fq: str, type_name: str, on_payload: Callable[[bytes], None]) -> Closer:
        return self.wire.subscribe(self._entity("MS", fq, type_name), on_payload)


def namespace_of(cfg: Ros2, robot: int) -> str:
    return rmw.fq_topic(cfg.namespace.replace("{id}", str(robot)), "x")[:-2] or "/"


def pose_topic(cfg: Ros2, robot: int) -> str:
    return ros_topic(cfg.namespace, cfg.pose.topic, robot)


def cmd_topic(cfg: Ros2, robot: int) -> str:
    return ros_topic(cfg.namespace, cfg.cmd.topic, robot)


class Frames:
    """A robot's pose topic in its own frame <-> the world's (see the module)."""

    def __init__(self, origin: str, starts: np.ndarray) -> None:
        self.origin = origin
        self.starts = [tuple(float(v) for v in s) for s in np.asarray(starts, dtype=float).tolist()]

    def to_world(self, i: int, x: float, y: float, th: float) -> tuple[float, float, float]:
        if self.origin == "world":
            return x, y, th
        x0, y0, th0 = self.starts[i]
        c, s = math.cos(th0), math.sin(th0)
        return x0 + c * x - s * y, y0 + s * x + c * y, _wrap(th0 + th)

    def from_world(self, i: int, x: float, y: float, th: float) -> tuple[float, float, float]:
        if self.origin == "world":
            return x, y, th
        x0, y0, th0 = self.starts[i]
        c, s = math.cos(th0), math.sin(th0)
        dx, dy = x - x0, y - y0
        return c * dx + s * dy, -s * dx + c * dy, _wrap(th - th0)


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def stamp_now() -> int:
    """A sample's source timestamp: ns since the epoch (rmw_zenoh's attachment and headers)."""
    return time.time_ns()
