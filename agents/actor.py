"""What every robot actor shares (agents/robot.py, agents/path_robot.py): the inbox and
its reader, the checks every message passes before the robot's mind sees it, the ticker,
and the reports to the world.

The inbox reader (pose observations drive the controller at the camera rate) and the
ticker (broadcasts, consensus steps, task sequencing) at ``_tick_rate()``.
On the in-memory bus a message that finds the reader idle is handled as it arrives,
without waking the reader (``transport.bus.HandlingInbox``): the same order, one wake-up
less per message.  The ticker is a chain of timer callbacks, not a task: one wake-up
less per tick.

Checks, in order: it decodes and validates (transport/messages.py), it is a kind the
key may carry, and a radio message names the key's robot as its sender (not me), my
team and an epoch that exists.  Over zenoh every robot hears what the network delivers:
radio messages from robots the world's topology says are out of range are dropped
(transport/zenoh.py).  A subclass handles what passes: ``_on_radio``, ``_on_pose``.
"""

from __future__ import annotations

import asyncio

from formation.agents.board import Board
from formation.agents.memo import remember
from formation.transport import messages as m
from formation.transport.bus import Bus, HandlingInbox, key, robot_of

_KEYS: dict[str, tuple[tuple[type, ...], int | None]] = {}    # key -> (kinds it may carry, robot it names)
_DECODED: dict[bytes, m.Message] = {}                          # radio payload -> its decoded message
_CACHE_MAX = 4096


def _key_info(k: str) -> tuple[tuple[type, ...], int | None]:
    info = _KEYS.get(k)
    if info is None:
        info = (m.kinds_on(k), robot_of(k))
        if len(_KEYS) < _CACHE_MAX:        # anybody can make up keys: stay bounded
            _KEYS[k] = info
    return info


def _decode_radio(payload: bytes) -> m.Message:
    """``m.decode``, once per payload: in one process the in-memory bus hands the same
    bytes of a broadcast to every neighbour, and a decoded message is never changed
    (frozen; its lists are only read).  Rejected payloads are not kept: each receiver
    counts its own rejection."""
    if type(payload) is not bytes:
        return m.decode(payload)
    msg = _DECODED.get(payload)
    if msg is None:                 # (the oldest goes first: its deliveries are over)
        msg = remember(_DECODED, payload, m.decode(payload), _CACHE_MAX)
    return msg


class Actor:
    """The shell of a robot: subclasses set ``phase`` and ``epoch`` and implement
    ``_on_radio``, ``_on_pose``, ``_tick`` and ``_tick_rate``."""

    def __init__(self, rid: int, team: str, bus: Bus, board: Board, n_formations: int, incarnation: int) -> None:
        self.id = rid
        self.incarnation = incarnation
        self.team = team
        self.bus = bus
        self.n_formations = n_formations
        self.board = board
        self.inbox = HandlingInbox(self._dispatch)     # (a "stop" closes the inbox)
        self._subs = [
            bus.subscribe(key(team, "r2r", None) + "/*", self.inbox, owner=rid),
            bus.subscribe(key(team, "pose", rid), self.inbox),
            bus.subscribe(key(team, "nbrs", rid), self.inbox),
            bus.subscribe(key(team, "control"), self.inbox),
        ]
        self._r2r_key = key(team, "r2r", rid)
        self._cmd_key = key(team, "cmd", rid)
        self._report_key = key(team, "report", rid)
        self.pose: tuple[float, float, float] | None = None
        self.nbrs: list[int] | None = None
        self._nbr_set: frozenset[int] = frozenset()
        self.seq = incarnation << 24          # a restarted robot's broadcasts beat its old ones
        self.epoch = 0
        self.stopped = False
        self.counts: dict[str, int] = {}
        self.filter_range = bool(getattr(bus, "filters_range", False))
        self._ticker: asyncio.TimerHandle | None = None

    # ------------------------------------------------------------------ the actor
    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        # spread the robots' ticks
        self._ticker = loop.call_at(loop.time() + 0.001 * (self.id % 50), self._tick_step)
        try:
            async for k, payload in self.inbox:
                self._dispatch(k, payload)
                if self.stopped:
                    break
            if self.inbox.failed is not None:
                raise self.inbox.failed
        finally:
            if self._ticker is not None:
                self._ticker.cancel()
            if self.filter_range:      # one process per robot: tell the world our counters
                self.report("stats", **self.bus.counters.as_dict())
            for s in self._subs:
                s.close()
            self.inbox.close()
            self.inbox.drain()

    def stop(self) -> None:
        self.stopped = True
        self.inbox.close()

    def peer_up(self, rid: int) -> None:
        if rid in self.board.gone:
            self.board.readmit(rid)
            self.report("peer_up", peer=rid)

    def _tick_step(self) -> None:
        """One tick, and the timer for the next ``1 / _tick_rate()`` s on.  A robot's bug
        in a tick ends it as one in a message does: the reader raises it."""
        if self.stopped or self.inbox.closed:
            return
        loop = asyncio.get_running_loop()
        try:
            self._tick(loop.time())
        except Exception as exc:
            self.inbox.failed = exc
            self.inbox.close()
            return
        if not self.stopped:
            self._ticker = loop.call_at(loop.time() + 1.0 / self._tick_rate(), self._tick_step)

    def _tick(self, now: float) -> None:
        raise NotImplementedError

    def _tick_rate(self) -> float:
        raise NotImplementedError

    @staticmethod
    def _now() -> float:
        return asyncio.get_running_loop().time()

    # ------------------------------------------------------------------ inputs
    def _count(self, what: str) -> None:
        self.counts[what] = self.counts.get(what, 0) + 1

    def _reject(self, reason: str) -> None:
        self.bus.counters.reject(reason)
        self._count("rejected:" + reason)

    def _dispatch(self, k: str, payload: bytes) -> None:
        kinds, named = _key_info(k)
        try:
            msg = _decode_radio(payload) if kinds is m.RADIO else m.decode(payload)
        except m.Rejected as exc:
            self._reject(exc.reason)
            return
        now = self._now()
        # each key carries one kind of message: a "stop" or a pose on a radio key is forged
        if not isinstance(msg, kinds):
            self._reject("wrong-key")
            return
        if isinstance(msg, m.RADIO):
            if msg.sender != named or msg.sender == self.id:
                self._reject("wrong-sender")
                return
            if msg.team != self.team:
                self._reject("wrong-team")
                return
            if not 0 <= msg.epoch <= self.n_formations:
                self._reject("bad-epoch")
                return
            if self.filter_range:
                if msg.sender not in self._nbr_set:
                    self.bus.counters.dropped += 1
                    return
                self.bus.counters.delivered += 1
            self._on_radio(msg, now)
        elif isinstance(msg, m.Pose):
            if msg.robot != self.id:
                self._reject("wrong-sender")
                return
            self._on_pose(msg, now)
        elif isinstance(msg, m.Neighbours):
            if msg.robot != self.id:
                self._reject("wrong-sender")
                return
            self.nbrs = sorted({i for i in msg.ids if i != self.id and i not in self.board.gone})
            self._nbr_set = frozenset(self.nbrs)
        elif isinstance(msg, m.Control) and msg.kind == "stop":
            self.stopped = True
            self.inbox.close()

    def _on_radio(self, msg: m.Message, now: float) -> None:
        raise NotImplementedError

    def _on_pose(self, p: m.Pose, now: float) -> None:
        raise NotImplementedError

    # ------------------------------------------------------------------ outputs
    def report(self, kind: str, **data: int | float | str | bool | None) -> None:
        now = self._now()
        self.bus.publish(self._report_key, m.encode(m.Report(self.id, now, kind, self.epoch, data)))
