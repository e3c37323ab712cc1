"""Many robots on one Zenoh session, and radio subscriptions that follow the topology.

A robot process hosts one or more robots (``formation agent --ids 0-24``): each is its own
actor with its own inbox and its own ``HostedBus`` — a Bus with its own counters — and
all of them share the process's one session through a ``Host``.

The network carries what the radios would hear.  A hosted robot's radio subscription
(``formation/<team>/r2r/*``) declares nothing on the network: the host subscribes to
the key ``formation/<team>/r2r/<s>`` of each sender ``s`` that is a radio neighbour of
one of its robots, by the topology the world publishes (``Neighbours`` on
``formation/<team>/nbrs/<id>``, read as it passes on to the robot), and hands a sample
of ``s`` to the inboxes of the hosted robots ``s`` is a neighbour of now.  A sender
that leaves the range of every hosted robot stays subscribed for ``hold`` sim seconds
(hysteresis: a robot moving along the edge of the range does not make the process
declare and undeclare on every topology update); what arrives from it meanwhile, and
whatever was on the way when it left the range, reaches no robot and is counted in
``filtered`` (summary.json's ``radio_filtered``).  A topology update is handled on the
event loop; the declarations and undeclarations it asks for run in order on a thread of
their own (a zenoh callback subscriber takes milliseconds to declare), never on a zenoh
callback thread, and ``close`` returns once every one has run.

The robot's actor still checks every radio message against its own neighbour list
(agents/actor.py, ``filter_range``), which the same ``Neighbours`` messages, in the same
order, keep up to date: it drops only what it knows more about (a robot liveliness says
is gone).  Each robot counts what it sent, transmitted (airtime, as on the wire: with a
team key the tag too), delivered, dropped and rejected; the counts that belong to the
process — ``filtered``, the subscriptions ``declared`` and ``undeclared``, and the
rejections of payloads before they reach any robot (a bad MAC) — are reported with the
stats of the process's lowest robot id.
"""

from __future__ import annotations

import asyncio
import sys
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor

from formation.transport import messages as m
from formation.transport.bus import Bus, Counters, Inbox, Subscription, key

HOLD = 2.0      # sim s a sender out of range of every hosted robot stays subscribed


class HostedCounters(Counters):
    """A hosted robot's counters; the reporting robot's ``as_dict`` adds the process's own."""

    host: Host | None = None

    def as_dict(self) -> dict[str, int]:
        d = super().as_dict()
        host = self.host
        if host is None:
            d.update(radio_filtered=0, radio_declared=0, radio_undeclared=0)
            return d
        d["rejected"] += host.net.counters.rejected
        d.update(radio_filtered=host.filtered, radio_declared=host.declared, radio_undeclared=host.undeclared)
        return d

    def all_reasons(self) -> dict[str, int]:
        out = dict(self.reasons)
        if self.host is not None:
            for r, k in self.host.net.counters.reasons.items():
                out[r] = out.get(r, 0) + k
        return out


class HostedBus:
    """The Bus one hosted robot sees: publications go out on the process's session and are
    counted as this robot's; its radio subscription is the host's (see the module)."""

    filters_range = True

    def __init__(self, host: Host, rid: int) -> None:
        self.host, self.id = host, rid
        self.counters = HostedCounters()

    def publish(self, k: str, payload: bytes) -> None:
        host = self.host
        if k.startswith(host.r2r_prefix):
            self.counters.sent += 1
            self.counters.transmit(self.id, len(payload) + host.tag_bytes)
        host.net.publish(k, payload)

    def subscribe(self, pattern: str, inbox: Inbox, owner: int | None = None) -> Subscription:
        host = self.host
        if pattern == host.r2r_prefix + "*":
            return host.listen(self.id, inbox)
        if pattern == key(host.team, "nbrs", self.id):
            return host.net.subscribe(pattern, _TopologyTap(host, self.id, inbox), owner)
        return host.net.subscribe(pattern, inbox, owner)

    async def close(self) -> None:
        """Nothing of its own to close: the process closes the host and the session."""


class _TopologyTap:
    """Stands in for a robot's inbox on its ``nbrs`` key: the host reads the topology,
    then the robot gets the message as it came (its actor checks it)."""

    __slots__ = ("host", "rid", "inbox")

    def __init__(self, host: Host, rid: int, inbox: Inbox) -> None:
        self.host, self.rid, self.inbox = host, rid, inbox

    def put(self, k: str, payload: bytes) -> None:       # on the event loop
        try:
            msg = m.decode(payload)
        except m.Rejected:
            msg = None
        if isinstance(msg, m.Neighbours) and msg.robot == self.rid:
            self.host.topology(self.rid, msg.ids)
        self.inbox.put(k, payload)


class _SenderTap:
    """Stands in for an inbox on one sender's radio key."""

    __slots__ = ("host", "sender")

    def __init__(self, host: Host, sender: int) -> None:
        self.host, self.sender = host, sender

    def put(self, k: str, payload: bytes) -> None:       # on the event loop
        self.host.deliver(self.sender, k, payload)


class _Listening:
    def __init__(self, host: Host, rid: int) -> None:
        self.host, self.rid = host, rid

    def close(self) -> None:
        self.host.leave(self.rid)


class _Slot:
    """One sender's radio subscription: None until its declaration has run."""

    __slots__ = ("sub",)

    def __init__(self) -> None:
        self.sub: Subscription | None = None


class _Declarer:
    """Declarations and undeclarations, in the order asked, on a thread of their own: a
    zenoh callback subscriber takes milliseconds to declare (its thread must start), too
    long for the event loop at every topology update.  Never a zenoh callback thread."""

    def __init__(self) -> None:
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="radio-declare")

    def run(self, fn: Callable[[], None]) -> None:
        self._pool.submit(_reported, fn)

    async def close(self) -> None:
        """Once everything asked has run."""
        await asyncio.get_running_loop().run_in_executor(None, self._pool.shutdown)


class _Inline:
    """Declarations run at once (a bus whose subscribe is cheap: tests, in memory)."""

    def run(self, fn: Callable[[], None]) -> None:
        fn()

    async def close(self) -> None:
        return


def _reported(fn: Callable[[], None]) -> None:
    try:
        fn()
    except Exception as exc:          # a session closing under us: say so, do not die silently
        print(f"formation: radio subscription: {type(exc).__name__}: {exc}", file=sys.stderr)


class Host:
    """The robots of one process on one session (``net``: a ZenohBus, possibly signed).
    ``off_loop``: declare the radio subscriptions on a thread of their own (zenoh);
    ``size``: the team's size (a topology naming robots beyond it subscribes to none of
    theirs: one forged topology must not make the process declare thousands of keys)."""

    def __init__(self, net: Bus, team: str, ids: Iterable[int], tag_bytes: int = 0,
                 hold: float = HOLD, loop: asyncio.AbstractEventLoop | None = None,
                 off_loop: bool = True, size: int | None = None) -> None:
        self.net, self.team, self.hold, self.tag_bytes = net, team, hold, tag_bytes
        self.size = size           # the team's robots are 0 .. size - 1: no other key is subscribed
        self.loop = loop or asyncio.get_event_loop()
        self._declarer: _Declarer | _Inline = _Declarer() if off_loop else _Inline()
        self.r2r_prefix = key(team, "r2r") + "/"
        ids = sorted(set(ids))
        self.buses = {rid: HostedBus(self, rid) for rid in ids}
        if ids:
            self.buses[ids[0]].counters.host = self     # the reporter of the process's counts
        self._inbox: dict[int, Inbox] = {}              # hosted robot -> its inbox (radio)
        self._nbrs: dict[int, frozenset[int]] = {}      # hosted robot -> its neighbours now
        self._hearers: dict[int, list[Inbox]] = {}      # sender -> inboxes it reaches now
        self._wanted: dict[int, int] = {}               # sender -> hosted robots in its range
        self._subs: dict[int, _Slot] = {}               # sender -> the subscription of its key
        self._idle: dict[int, float] = {}               # sender -> when it left every range
        self._timer: asyncio.TimerHandle | None = None
        self.filtered = 0          # samples received that reached no hosted robot
        self.declared = 0          # subscriptions declared / undeclared (churn)
        self.undeclared = 0

    def bus(self, rid: int) -> HostedBus:
        return self.buses[rid]

    @property
    def senders(self) -> set[int]:
        """The senders whose radio keys this process is subscribed to now."""
        return set(self._subs)

    # -- the radio subscriptions of the process --
    def listen(self, rid: int, inbox: Inbox) -> _Listening:
        self._inbox[rid] = inbox
        self._hearers.clear()
        return _Listening(self, rid)

    def leave(self, rid: int) -> None:
        if self._inbox.pop(rid, None) is not None:
            self._hearers.clear()
        self.topology(rid, ())

    def topology(self, rid: int, ids: Iterable[int]) -> None:
        """Robot ``rid``'s neighbours, as the world says now."""
        new = frozenset(i for i in ids if self.size is None or 0 <= i < self.size) - {rid}
        old = self._nbrs.get(rid, frozenset())
        if new == old:
            return
        self._nbrs[rid] = new
        now = self.loop.time()
        for s in old - new:
            self._hearers.pop(s, None)
            left = self._wanted[s] - 1
            if left:
                self._wanted[s] = left
                continue
            del self._wanted[s]
            if s in self._subs:
                self._idle[s] = now
                if self._timer is None:
                    self._timer = self.loop.call_at(now + self.hold, self._expire)
        for s in new - old:
            self._hearers.pop(s, None)
            self._wanted[s] = self._wanted.get(s, 0) + 1
            self._idle.pop(s, None)
            if s not in self._subs:
                self._subs[s] = slot = _Slot()
                self._declarer.run(lambda s=s, slot=slot: self._declare(s, slot))
                self.declared += 1

    def _declare(self, s: int, slot: _Slot) -> None:          # by the declarer
        slot.sub = self.net.subscribe(self.r2r_prefix + str(s), _SenderTap(self, s))

    def _undeclare(self, slot: _Slot) -> None:
        def close() -> None:                                    # after its declaration
            if slot.sub is not None:
                slot.sub.close()
        self._declarer.run(close)

    def _expire(self) -> None:
        self._timer = None
        now = self.loop.time()
        for s, since in list(self._idle.items()):
            if now - since >= self.hold - 1e-9:
                del self._idle[s]
                self._undeclare(self._subs.pop(s))
                self.undeclared += 1
        if self._idle:
            self._timer = self.loop.call_at(min(self._idle.values()) + self.hold, self._expire)

    def deliver(self, s: int, k: str, payload: bytes) -> None:
        """A sample from sender ``s``: to the hosted robots in its range, else counted."""
        hearers = self._hearers.get(s)
        if hearers is None:
            hearers = self._hearers[s] = [box for rid, box in sorted(self._inbox.items())
                                          if rid != s and s in self._nbrs.get(rid, ())]
        if not hearers:
            self.filtered += 1
            return
        for box in hearers:
            box.put(k, payload)

    async def close(self) -> None:
        """Undeclare every radio subscription, and return once that is done (the session is
        the caller's to close, after this)."""
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        for slot in self._subs.values():
            self._undeclare(slot)
        self._subs.clear()
        self._idle.clear()
        await self._declarer.close()
