"""In-memory bus with a seeded network model on robot-to-robot traffic.

Everything runs on one event loop.  A robot-to-robot payload published on
``formation/<team>/r2r/<sender>`` is, for each subscribed robot, checked against the radio
range at send time (the ``in_range`` callable, given by the world from the true poses —
never the sender's claims), then lost with probability ``loss``, delayed by
``delay + jitter * N(0, 1)`` (clipped at 0; reordering follows from the spread) and
duplicated with probability ``duplicate``.  Local links (world <-> robot) are reliable
and immediate.  One ``random.Random`` seeded by the run drives every draw, so a run is
reproducible byte for byte.
"""

from __future__ import annotations

import asyncio
import random
from collections.abc import Callable
from dataclasses import dataclass

from transport.bus import Counters, Inbox, is_r2r, matches, robot_of


@dataclass(frozen=True)
class NetworkModel:
    delay: float = 0.0       # s, mean one-way delay
    jitter: float = 0.0      # s, std of the delay
    loss: float = 0.0        # probability a delivery is lost
    duplicate: float = 0.0   # probability a delivery happens twice

    @property
    def ideal(self) -> bool:
        return self.delay == 0 and self.jitter == 0 and self.loss == 0 and self.duplicate == 0


class _Sub:
    __slots__ = ("pattern", "inbox", "owner", "bus", "exact")

    def __init__(self, bus: MemoryBus, pattern: str, inbox: Inbox, owner: int | None) -> None:
        self.bus, self.pattern, self.inbox, self.owner = bus, pattern, inbox, owner
        self.exact = "*" not in pattern

    def close(self) -> None:
        self.bus._remove(self)


class MemoryBus:
    def __init__(self, network: NetworkModel | None = None, seed: int = 0,
                 in_range: Callable[[int, int], bool] | None = None) -> None:
        self.network = network or NetworkModel()
        self.rng = random.Random(seed)
        self.in_range = in_range
        self.counters = Counters()
        self._subs: list[_Sub] = []
        self._route_cache: dict[str, list[_Sub]] = {}
        self._closed = False
        self._link_due: dict[tuple[int | None, int], float] = {}   # (sender, subscription) -> last deadline

    def subscribe(self, pattern: str, inbox: Inbox, owner: int | None = None) -> _Sub:
        sub = _Sub(self, pattern, inbox, owner)
        self._subs.append(sub)
        self._route_cache.clear()
        return sub

    def _remove(self, sub: _Sub) -> None:
        if sub in self._subs:
            self._subs.remove(sub)
            self._route_cache.clear()

    def _routes(self, k: str) -> list[_Sub]:
        subs = self._route_cache.get(k)
        if subs is None:
            subs = [s for s in self._subs if (s.pattern == k if s.exact else matches(s.pattern, k))]
            self._route_cache[k] = subs
        return subs

    def publish(self, k: str, payload: bytes) -> None:
        if self._closed:
            return
        subs = self._routes(k)
        if not is_r2r(k):
            for s in subs:
                s.inbox.put(k, payload)
            return
        sender = robot_of(k)
        net, rng, c = self.network, self.rng, self.counters
        loop = None
        for s in subs:
            if s.owner == sender:
                continue
            c.sent += 1
            if s.owner is not None and self.in_range is not None and sender is not None \
                    and not self.in_range(sender, s.owner):
                c.dropped += 1
                continue
            if net.ideal:
                c.delivered += 1
                s.inbox.put(k, payload)
                continue
            if net.loss and rng.random() < net.loss:
                c.dropped += 1
                continue
            copies = 2 if (net.duplicate and rng.random() < net.duplicate) else 1
            for _ in range(copies):
                d = net.delay + (net.jitter * rng.gauss(0.0, 1.0) if net.jitter else 0.0)
                c.delivered += 1
                if d <= 0.0:
                    s.inbox.put(k, payload)
                    continue
                if loop is None:
                    loop = asyncio.get_running_loop()
                due = loop.time() + d
                if not net.jitter:
                    # a constant delay keeps each link FIFO: equal deadlines would fire in
                    # heap order, so nudge each one just past the link's previous one
                    link = (sender, id(s))
                    last = self._link_due.get(link)
                    if last is not None and due <= last:
                        due = last + 1e-9
                    self._link_due[link] = due
                loop.call_at(due, s.inbox.put, k, payload)

    async def close(self) -> None:
        self._closed = True
        self._subs.clear()
        self._route_cache.clear()
