"""The Bus interface and the key layout shared by every transport.

Keys (zenoh key expressions, one team prefix):

    formation/<team>/r2r/<id>       robot -> its radio neighbours (State, Negotiate, Swap, Verdict)
    formation/<team>/pose/<id>      world -> robot: noisy pose observations
    formation/<team>/nbrs/<id>      world -> robot: radio neighbours
    formation/<team>/cmd/<id>       robot -> world: velocity commands
    formation/<team>/report/<id>    robot -> world: events for the trace
    formation/<team>/hello/<id>     robot -> world: up, at this speed (read until the start)
    formation/<team>/control        world -> robots: run control
    formation/<team>/alive/<id>     liveliness token of each robot process (no payload)

``LAYOUT`` says the same for code (who publishes and who subscribes each kind): the
hostile-traffic test (tests/test_hostile_zenoh.py) attacks every kind it lists.

A bus moves bytes; decoding and validation happen at the receiver (``transport.messages``)
so that a garbage payload is rejected and counted where it arrives, over any transport.
"""

from __future__ import annotations

import asyncio
import collections
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from typing import Any, Protocol


@dataclass(frozen=True)
class KeyKind:
    """One kind of key of the layout.  ``to``: who subscribes — ``"radio"`` the robots in
    radio range of the robot the key names, ``"robot"`` the robot it names, ``"robots"``
    every robot, ``"world"`` the world (every id: it subscribes ``<kind>/*``), ``"nobody"``
    no payload subscriber (a liveliness token).  ``until_start``: subscribed only until
    the world starts the clock."""

    kind: str
    per_robot: bool
    by: str            # "robot" | "world": who publishes
    to: str
    until_start: bool = False


LAYOUT: tuple[KeyKind, ...] = (
    KeyKind("r2r", True, "robot", "radio"),
    KeyKind("pose", True, "world", "robot"),
    KeyKind("nbrs", True, "world", "robot"),
    KeyKind("cmd", True, "robot", "world"),
    KeyKind("report", True, "robot", "world"),
    KeyKind("hello", True, "robot", "world", until_start=True),
    KeyKind("control", False, "world", "robots"),
    KeyKind("alive", True, "robot", "nobody"),
)


def key(team: str, kind: str, robot: int | None = None) -> str:
    return f"formation/{team}/{kind}" if robot is None else f"formation/{team}/{kind}/{robot}"


def robot_of(k: str) -> int | None:
    """The robot id a key names (its last chunk), or None."""
    tail = k.rsplit("/", 1)[-1]
    return int(tail) if tail.isdigit() else None


def is_r2r(k: str) -> bool:
    parts = k.split("/")
    return len(parts) == 4 and parts[2] == "r2r"


def matches(pattern: str, k: str) -> bool:
    """Zenoh-style key expression match: ``*`` is one chunk, ``**`` any number of chunks."""
    return _match(pattern.split("/"), k.split("/"))


def _match(p: list[str], k: list[str]) -> bool:
    if not p:
        return not k
    head = p[0]
    if head == "**":
        return any(_match(p[1:], k[i:]) for i in range(len(k) + 1))
    if not k:
        return False
    if head == "*" or head == k[0]:
        return _match(p[1:], k[1:])
    return False


REJECTED = "rejected:"     # a robot process's "stats" report: REJECTED + reason -> how many


@dataclass
class Counters:
    """Message counters of one run (robot-to-robot traffic unless noted)."""

    sent: int = 0          # r2r publications (one per intended delivery)
    delivered: int = 0     # r2r payloads handed to a receiver's inbox
    dropped: int = 0       # r2r payloads lost: out of range, injected loss
    rejected: int = 0      # payloads a receiver refused (any link)
    reasons: dict[str, int] = field(default_factory=dict)
    # airtime: what each robot put on its r2r key, one count per transmission (a broadcast
    # is one transmission however many hear it) — robot -> [bytes, messages]
    air: dict[int, list[int]] = field(default_factory=dict)
    air_max: int = 0       # the largest single r2r payload, bytes
    # the same while agreeing (``agreeing``) — robot -> [bytes, messages, seconds, since]
    # (since: when its current stretch of agreeing began, None while it does not agree)
    agree: dict[int, list] = field(default_factory=dict)

    def reject(self, reason: str) -> None:
        self.rejected += 1
        self.reasons[reason] = self.reasons.get(reason, 0) + 1

    def transmit(self, sender: int, size: int) -> None:
        a = self.air.get(sender)
        if a is None:
            a = self.air[sender] = [0, 0]
        a[0] += size
        a[1] += 1
        if size > self.air_max:
            self.air_max = size
        g = self.agree.get(sender)
        if g is not None and g[3] is not None:
            g[0] += size
            g[1] += 1

    def agreeing(self, sender: int, now: float, yes: bool) -> None:
        """Robot ``sender`` agrees (agents/robot.py: WAIT, AGREE, at ``agree_rate``) from
        ``now`` on, or not: what it transmits meanwhile, and for how long, is counted apart."""
        g = self.agree.get(sender)
        if g is None:
            g = self.agree[sender] = [0, 0, 0.0, None]
        if g[3] is not None:
            g[2] += now - g[3]
        g[3] = now if yes else None

    def agreeing_until(self, now: float) -> None:
        """The run ended at ``now``: close every stretch of agreeing still open."""
        for sender, g in self.agree.items():
            if g[3] is not None:
                self.agreeing(sender, now, False)

    def as_dict(self) -> dict[str, int]:
        return {"sent": self.sent, "delivered": self.delivered, "dropped": self.dropped,
                "rejected": self.rejected}

    def all_reasons(self) -> dict[str, int]:
        """``reasons``: what was rejected, by reason (they add up to ``rejected``)."""
        return dict(self.reasons)


def radio_summary(air: dict[int, list[int]], air_max: int, robots: int, sim_time: float,
                  agree: dict[int, list] | None = None) -> dict[str, Any]:
    """summary.json's ``radio`` (docs/design.md): airtime per robot per sim second, the mean
    over the team's ``robots`` (a robot that sent nothing counts as 0) and the busiest; with
    ``agree`` (Counters.agree), the same split between the robots' time agreeing and the rest."""
    t = sim_time if sim_time > 0 else float("inf")
    total_b = sum(a[0] for a in air.values())
    total_m = sum(a[1] for a in air.values())
    busiest = max((a[0] for a in air.values()), default=0)
    out: dict[str, Any] = {"bytes_per_robot_s": round(total_b / (max(robots, 1) * t), 1),
                           "bytes_per_robot_s_max": round(busiest / t, 1),
                           "messages_per_robot_s": round(total_m / (max(robots, 1) * t), 2),
                           "max_message_bytes": air_max}
    if agree is not None and sim_time > 0:
        robot_s = max(robots, 1) * sim_time
        ab, am = sum(g[0] for g in agree.values()), sum(g[1] for g in agree.values())
        at = min(sum(g[2] for g in agree.values()), robot_s)
        out["agreeing"] = _share(ab, am, at, robot_s)
        out["moving"] = _share(total_b - ab, total_m - am, robot_s - at, robot_s)
    return out


def _share(b: float, msgs: float, seconds: float, robot_s: float) -> dict[str, float]:
    """Airtime over ``seconds`` of robot time, out of the run's ``robot_s``."""
    per = seconds if seconds > 0 else float("inf")
    return {"share": round(seconds / robot_s, 3), "bytes_per_robot_s": round(b / per, 1),
            "messages_per_robot_s": round(msgs / per, 2)}


class Inbox:
    """An actor's inbox: a FIFO of (key, payload) with one awaiting consumer.

    Cheaper than asyncio.Queue on the hot path; ``close`` ends the async iteration after
    the items already queued have been drained (actor teardown drains its inbox).
    ``hold`` is a stopped process (an in-process stall, tools/launch/stall.py): what
    arrives is queued and the consumer is not woken until ``release`` (or ``close``)."""

    def __init__(self) -> None:
        self._items: collections.deque[tuple[str, bytes]] = collections.deque()
        self._waiter: asyncio.Future[None] | None = None
        self._closed = False
        self._held = False

    def put(self, k: str, payload: bytes) -> None:
        if self._closed:
            return
        self._items.append((k, payload))
        w = self._waiter
        if w is not None and not w.done() and not self._held:
            w.set_result(None)

    def hold(self) -> None:
        self._held = True

    def release(self) -> None:
        self._held = False
        w = self._waiter
        if self._items and w is not None and not w.done():
            w.set_result(None)

    @property
    def held(self) -> bool:
        return self._held

    def close(self) -> None:
        self._closed = True
        self._held = False
        w = self._waiter
        if w is not None and not w.done():
            w.set_result(None)

    @property
    def closed(self) -> bool:
        return self._closed

    def __len__(self) -> int:
        return len(self._items)

    def drain(self) -> list[tuple[str, bytes]]:
        items = list(self._items)
        self._items.clear()
        return items

    async def get(self) -> tuple[str, bytes] | None:
        """The next item, or None once closed and empty."""
        while not self._items or self._held:
            if self._closed and not self._items:
                return None
            self._waiter = asyncio.get_running_loop().create_future()
            try:
                await self._waiter
            finally:
                self._waiter = None
        return self._items.popleft()

    async def __aiter__(self) -> AsyncIterator[tuple[str, bytes]]:
        while (item := await self.get()) is not None:
            yield item


class HandlingInbox(Inbox):
    """An inbox whose owner handles a message as it arrives when it is idle.  The
    in-memory bus delivers from a timer of its own (``deliver``, transport/memory.py),
    at the top of the loop — never inside another actor's code — and a message that
    finds the reader parked and nothing queued is handled there and then: exactly what
    waking the reader would do first thing, without the wake-up.  Anything else is
    queued in order, as by ``put``.  An exception from ``handle`` is kept in ``failed``
    and closes the inbox: the reader raises it (an actor's bug stays loud)."""

    def __init__(self, handle: Callable[[str, bytes], None]) -> None:
        super().__init__()
        self.handle = handle
        self.failed: Exception | None = None

    def deliver(self, k: str, payload: bytes) -> None:
        w = self._waiter
        if self._items or w is None or w.done() or self._closed or self._held:
            self.put(k, payload)
            return
        try:
            self.handle(k, payload)
        except Exception as exc:
            self.failed = exc
            self.close()


class Handler:
    """In place of an inbox, for a subscriber with no reader task: each message is handed
    to ``handle(key, payload)`` as it arrives, on the event loop."""

    def __init__(self, handle: Callable[[str, bytes], None]) -> None:
        self.put = self.deliver = handle

    def close(self) -> None:
        pass


class Subscription(Protocol):
    def close(self) -> None: ...


class Bus(Protocol):
    """Publish bytes to a key; subscribe an inbox to a key pattern."""

    counters: Counters

    def publish(self, k: str, payload: bytes) -> None: ...

    def subscribe(self, pattern: str, inbox: Inbox, owner: int | None = None) -> Subscription:
        """Deliver every payload whose key matches ``pattern`` into ``inbox``.

        ``owner`` is the robot id of the subscriber, for robot-to-robot traffic: the
        network model applies range and faults on the link sender -> owner, and a robot
        does not hear its own broadcasts."""
        ...

    async def close(self) -> None: ...
