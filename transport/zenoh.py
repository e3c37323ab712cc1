"""The Bus on Eclipse Zenoh (zenoh-python 1.x), for robots and world on separate hosts.

Key expressions (one team prefix, see transport/bus.py for the payloads):

    formation/<team>/r2r/<id>       robot -> radio neighbours (State, Negotiate, Swap, Verdict)
    formation/<team>/pose/<id>      world -> robot
    formation/<team>/nbrs/<id>      world -> robot
    formation/<team>/cmd/<id>       robot -> world
    formation/<team>/report/<id>    robot -> world
    formation/<team>/hello/<id>     robot -> world, before the start (speed, pid)
    formation/<team>/control        world -> robots (start, stop)
    formation/<team>/alive/<id>     liveliness token of each robot process

Zenoh calls back on its own threads.  A callback only appends the payload bytes to a
deque and, if no wake-up is pending, schedules one with ``call_soon_threadsafe``; the
event loop then moves the whole batch into the inboxes, where the actors decode it.
Nothing blocks in a callback and nothing re-enters Zenoh from one.  Each callback
subscriber has a Python thread of its own (zenoh-python's default): the zenoh thread
that received a sample only queues it there, and goes on receiving while that thread
waits for the GIL.  (Run on the zenoh thread itself, ``indirect=False``, a callback
that waits for the GIL holds up everything arriving behind it; in two runs each way of
25 robots in 4 processes here the world then fell up to 5-8 s behind the clock, against
up to 1.3 s.)  Declaring such a subscriber takes milliseconds (its thread must start), so
transport/hosted.py declares its many off the event loop.  Every declared subscriber,
token and the session are undeclared/closed in ``close()`` (a callback subscriber left
declared keeps the process from exiting).

Radio range across processes: the in-memory bus drops out-of-range messages at send
time; over Zenoh a robot process subscribes only to the radio keys of its robots'
current neighbours (transport/hosted.py), and the *receiving* robot still drops radio
messages from robots that are not its neighbours in the world's latest topology
(``filters_range = True`` tells the robot to do so).
"""

from __future__ import annotations

import asyncio
import collections
import json
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import zenoh

from formation.transport.bus import Counters, Inbox, is_r2r, robot_of


@dataclass
class ZenohOptions:
    """Session settings; flag names follow zenoh's own tools."""

    mode: str = "peer"                               # peer | client | router
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=list)
    config: str | None = None                        # a full zenoh JSON5 config file
    multicast: bool = False                          # multicast scouting (off: explicit endpoints)
    lease_ms: int | None = None                      # transport lease (liveliness detection of hung peers)

    def to_config(self) -> zenoh.Config:
        conf = zenoh.Config.from_file(self.config) if self.config else zenoh.Config()
        if not self.config or self.mode != "peer":
            conf.insert_json5("mode", json.dumps(self.mode))
        if self.connect:
            conf.insert_json5("connect/endpoints", json.dumps(self.connect))
        if self.listen:
            conf.insert_json5("listen/endpoints", json.dumps(self.listen))
        if not self.config or self.multicast:
            conf.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast))
        if self.lease_ms is not None:
            conf.insert_json5("transport/link/tx/lease", json.dumps(self.lease_ms))
        return conf


class ZenohError(RuntimeError):
    """The session could not be opened (bad endpoint, bad config): a user error."""


def open_session(opts: ZenohOptions) -> zenoh.Session:
    try:
        return zenoh.open(opts.to_config())
    except Exception as exc:   # zenoh raises its own ZError or ValueError subclasses
        raise ZenohError(f"cannot open a zenoh session ({opts.mode}, connect {opts.connect}, "
                         f"listen {opts.listen}): {exc}") from None


class Bridge:
    """Thread -> event loop hand-off for one subscriber, batched."""

    __slots__ = ("loop", "inbox", "items", "pending", "owner", "closed")

    def __init__(self, loop: asyncio.AbstractEventLoop, inbox: Inbox, owner: int | None) -> None:
        self.loop, self.inbox, self.owner = loop, inbox, owner
        self.items: collections.deque[tuple[str, bytes]] = collections.deque()
        self.pending = False
        self.closed = False

    def callback(self, sample: zenoh.Sample) -> None:       # on a zenoh thread
        if self.closed:
            return
        k = str(sample.key_expr)
        if self.owner is not None and is_r2r(k) and robot_of(k) == self.owner:
            return                                           # a robot does not hear itself
        self.items.append((k, sample.payload.to_bytes()))
        if not self.pending:
            self.pending = True
            try:
                self.loop.call_soon_threadsafe(self.flush)
            except RuntimeError:                             # loop already closed
                self.closed = True

    def flush(self) -> None:                                 # on the event loop
        self.pending = False
        items, put = self.items, self.inbox.put
        while items:
            k, payload = items.popleft()
            put(k, payload)


class _Sub:
    def __init__(self, bus: ZenohBus, sub: zenoh.Subscriber, bridge: Bridge) -> None:
        self.bus, self.sub, self.bridge = bus, sub, bridge

    def close(self) -> None:
        if self.bridge.closed:
            return
        self.bridge.closed = True
        try:
            self.sub.undeclare()
        except Exception:
            pass
        if self in self.bus._subs:
            self.bus._subs.remove(self)


class ZenohBus:
    """Bus over one zenoh session (one per process; its robots share it: transport/hosted.py)."""

    filters_range = True

    def __init__(self, session: zenoh.Session, loop: asyncio.AbstractEventLoop | None = None) -> None:
        self.session = session
        self.loop = loop or asyncio.get_event_loop()
        self.counters = Counters()
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._subs: list[_Sub] = []
        self._tokens: list[zenoh.LivelinessToken] = []
        self._liveliness_subs: list[tuple[zenoh.Subscriber, Bridge]] = []
        self._lock = threading.Lock()
        self._closed = False

    @classmethod
    def open(cls, opts: ZenohOptions, loop: asyncio.AbstractEventLoop | None = None) -> ZenohBus:
        return cls(open_session(opts), loop)

    def publish(self, k: str, payload: bytes) -> None:
        if self._closed:
            return
        pub = self._pubs.get(k)
        if pub is None:
            pub = self._pubs[k] = self.session.declare_publisher(k)
        if is_r2r(k):
            self.counters.sent += 1
            sender = robot_of(k)
            if sender is not None:
                self.counters.transmit(sender, len(payload))
        pub.put(payload)

    def subscribe(self, pattern: str, inbox: Inbox, owner: int | None = None) -> _Sub:
        bridge = Bridge(self.loop, inbox, owner)
        sub = _Sub(self, self.session.declare_subscriber(pattern, bridge.callback), bridge)
        self._subs.append(sub)
        return sub

    # -- liveliness --
    def declare_token(self, k: str) -> None:
        self._tokens.append(self.session.liveliness().declare_token(k))

    def watch(self, pattern: str, on_change: Callable[[str, bool], None]) -> None:
        """Call ``on_change(key, alive)`` on the event loop for every token under
        ``pattern`` that appears (including those already there) or disappears."""
        loop = self.loop

        def cb(sample: zenoh.Sample) -> None:              # on a zenoh thread
            alive = sample.kind == zenoh.SampleKind.PUT
            try:
                loop.call_soon_threadsafe(on_change, str(sample.key_expr), alive)
            except RuntimeError:
                pass

        sub = self.session.liveliness().declare_subscriber(pattern, cb, history=True)
        self._liveliness_subs.append((sub, Bridge(loop, Inbox(), None)))

    def peers(self) -> int:
        return len(list(self.session.info.peers_zid()))

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for s in list(self._subs):
            s.close()
        for sub, _ in self._liveliness_subs:
            try:
                sub.undeclare()
            except Exception:
                pass
        for t in self._tokens:
            try:
                t.undeclare()
            except Exception:
                pass
        for p in self._pubs.values():
            try:
                p.undeclare()
            except Exception:
                pass
        self._pubs.clear()
        # closing can take a moment (it flushes links): not on the loop's thread
        await asyncio.get_running_loop().run_in_executor(None, self.session.close)
