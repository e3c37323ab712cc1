"""What every robot actor shares (agents/robot.py, agents/path_robot.py): the inbox and
its reader, the checks every message passes before the robot's mind sees it, the ticker,
the reports to the world, and the actor's side of the team layer (agents/team.py).

The inbox reader (pose observations drive the controller at the camera rate) and the
ticker (broadcasts, consensus steps, task sequencing) at ``_tick_rate()``.
On the in-memory bus a message that finds the reader idle is handled as it arrives,
without waking the reader (``transport.bus.HandlingInbox``): the same order, one wake-up
less per message.  The ticker is a chain of timer callbacks, not a task: one wake-up
less per tick.

Checks, in order: it decodes and validates (transport/messages.py), it is a kind the
key may carry, and a radio message names the key's robot as its sender (not me), my
team and an epoch that exists.  Over zenoh a robot's process subscribes to its
neighbours' radio keys only (transport/hosted.py); a radio message from a robot that my
latest neighbour list does not hold is dropped here.  A subclass handles what passes:
``_on_radio``, ``_on_pose``.

The team layer, the same for both robots: the board's clock, its pulse, and the checks due
once a second (``_beat``); a neighbour's broadcast heard — stale ones counted and dropped, a
robot known gone that is heard again taken back, its board lines and pulse merged
(``_hear``); a robot gone (``peer_down``); the header of my broadcast (``_header``) and the
broadcast itself within one datagram, ``MAX_MESSAGE`` bytes (``_broadcast_state``); wheel commands, the turn rate
within omega_max, an unchanged one repeated only every ``command_refresh`` s
(``_command``); eq. 11's step with its reports (``_estimate``); and the switch when it is
due (``_maybe_switch``, ``_switch``: the subclass leaves its formation in ``_finish`` or
``_next_formation``).

An old view of myself halts the robot (agents/freshness.py): a pose older than the
config's ``pose_timeout`` — by its stamp over a bus between processes, by its arrival at
every tick — or my own loop running that late (``_stalled``), after which the robot's
logic is not run until I have listened to the team again.  While halted, every wheel
command is v = 0, omega = 0.  Over a bus between processes, a robot I took for gone from
its silence alone (a stalled process looks dead) that I hear again is back (``_back``);
its process's liveliness is a hint, decided on the evidence of its broadcasts
(``liveliness``, transport/hints.py).

A robot's parts (agents/roles.py, bodies.py, stepaside.py) have no bus: what they have to
say goes into ``out``, which publishes each report or radio message as it is put in — in
the order the parts say it, among the actor's own publications.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Iterable

from formation.agents.board import Board
from formation.agents.config import TeamConfig
from formation.agents.freshness import Freshness
from formation.agents.memo import remember
from formation.agents.team import ABSENT_FOR, SEQ_BITS, Completion, Out, Outbox, Peer, Peers, Report, roles_filled
from formation.transport import messages as m
from formation.transport.bus import REJECTED, Bus, HandlingInbox, key, robot_of
from formation.transport.hints import GoneHints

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


HEADER_BYTES = 80      # an upper bound of an encoded Header (its tag and fields), the team's name aside


def _pulse_bytes(p: m.Pulse) -> int:
    """An upper bound of an encoded pulse."""
    return 15 + 6 * len(p.digests) + sum(8 + len(b) for _, b in p.sets) + 10 * len(p.dead)


class _Publisher:
    """The parts' outbox (agents/team.py, ``Outbox``): each item is published as it is put
    in, so what the parts say goes out in the order they say it, among the actor's own."""

    __slots__ = ("append",)

    def __init__(self, send: Callable[[Out], None]) -> None:
        self.append = send


class Actor:
    """The shell of a robot: subclasses set ``phase`` and ``epoch`` and implement
    ``_on_radio``, ``_on_pose``, ``_tick``, ``_tick_rate``, ``_broadcast``, ``_finish``
    and ``_next_formation``."""

    KEEPS_THE_GONE = True       # peer_down keeps a gone robot's last broadcast (where its body lies)
    ESTIMATE_EVERY: float | None = None    # s between "estimate" reports of z_i (None: none)
    completion: Completion      # eq. 11 on my current formation (the subclass's)

    def __init__(self, rid: int, cfg: TeamConfig, bus: Bus, incarnation: int) -> None:
        self.id = rid
        self.incarnation = incarnation
        self.team = team = cfg.team
        self.bus = bus
        self.n_formations = len(cfg.formations)
        self._roles = [len(points) for _, points in cfg.formations]     # roles per formation
        self.board = Board(rid, incarnation, stale_after=cfg.stale_after)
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
        self.seq = self._first_seq = incarnation << SEQ_BITS    # a restarted robot's broadcasts beat its old ones
        self.epoch = 0
        self.stopped = False
        self.counts: dict[str, int] = {}
        self.filter_range = bool(getattr(bus, "filters_range", False))
        self._ticker: asyncio.TimerHandle | None = None
        self.peers: Peers[Peer] = Peers()
        self._beat_at = -math.inf
        self.v_cmd = 0.0
        self._omega_max = cfg.omega_max
        self._refresh = cfg.command_refresh
        self._last_cmd: tuple[float, float] | None = None
        self._last_cmd_t = -math.inf
        self._threshold, self._confirm = cfg.threshold, cfg.confirm
        self._estimate_report_at = -math.inf
        self.out: Outbox = _Publisher(self._send)
        self.fresh = Freshness(cfg.pose_timeout, cfg.peer_timeout, self.out)
        self._pose_timeout = cfg.pose_timeout
        self._late_at = math.inf                   # my clock past which the due tick is late (a stall)
        self._topology: frozenset[int] = frozenset()   # the world's latest word on who is in range
        self._in_range_since: dict[int, float] = {}      # robot -> since when the topology has it in range
        self._agreeing_now = False                 # as the bus's counters last heard (``_agreeing``)
        self._backlog = getattr(bus, "backlog", None)   # my messages waiting for the medium, if it says
        self._hints = GoneHints(cfg.stale_after)   # robots whose liveliness said "gone"

    # ------------------------------------------------------------------ the actor
    async def run(self) -> None:
        loop = self._loop = asyncio.get_running_loop()
        self._now = loop.time      # (the clock, bound once: read for every message)
        # spread the robots' ticks
        due = loop.time() + 0.001 * (self.id % 50)
        self._late_at = due + self._pose_timeout
        self._ticker = loop.call_at(due, self._tick_step)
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
            if self._agreeing_now:
                self.bus.counters.agreeing(self.id, loop.time(), False)
            if self.filter_range:      # over zenoh: tell the world my counters (transport/hosted.py)
                c = self.bus.counters
                air_b, air_n = c.air.get(self.id, (0, 0))
                g = c.agree.get(self.id, (0, 0, 0.0))
                self.report("stats", **c.as_dict(), air_bytes=air_b, air_msgs=air_n, air_max=c.air_max,
                            agree_bytes=g[0], agree_msgs=g[1], agree_s=g[2],
                            **{REJECTED + r: k for r, k in c.all_reasons().items()})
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

    def liveliness(self, rid: int, up: bool) -> None:
        """The transport's word on robot ``rid``'s process (over Zenoh, its liveliness
        token): up is a (new) process, down a process gone.  A token carries no team key,
        so either is only a hint.  Down is decided on the evidence of its broadcasts
        (transport/hints.py), at my next beats.  Up decides nothing: a robot I took for
        gone is taken back when its own signed broadcast reaches me (``_back``), and a
        hint of "gone" that it outlives is dropped on the same evidence."""
        if not up and rid != self.id and rid not in self.board.gone:
            self._hints.gone(rid, self.board.clock)

    def peer_down(self, rid: int, since: int | None = None, told: int | None = None) -> None:
        """Robot ``rid`` is gone: stop waiting for it (board, neighbours).  With ``since``
        it was found dead in radio range (``Board.found_since``) — by me, or by another
        robot that ``told`` me — and the team is told (agents/deaths.py).  Its last
        broadcast stays in ``peers`` if KEEPS_THE_GONE: its body lies there."""
        if rid == self.id or rid in self.board.gone:
            return
        self.board.forget(rid, since)
        if not self.KEEPS_THE_GONE:
            self.peers.pop(rid, None)
        if self.nbrs is not None:
            self.nbrs = [j for j in self.nbrs if j != rid]
            self._nbr_set = frozenset(self.nbrs)
        if told is None:
            self.report("peer_down", peer=rid)
        else:
            self.report("peer_down", peer=rid, told=told)

    def _tick_step(self) -> None:
        """One tick, and the timer for the next ``1 / _tick_rate()`` s on.  A robot's bug
        in a tick ends it as one in a message does: the reader raises it.  While I listen
        after a stall of my own loop (agents/freshness.py), the board's clock moves on and
        my broadcast (my pulse in it) goes out — the others, stalled with me on one machine,
        must hear me as I must hear them — but my logic, on a view that old, decides nothing."""
        late_at, self._late_at = self._late_at, math.inf
        if self.stopped or self.inbox.closed:
            return
        loop = self._loop
        now = loop.time()
        if now > late_at:
            self._stalled(now, now - late_at + self._pose_timeout)
        if self._agreeing() != self._agreeing_now:
            self._agreeing_now = not self._agreeing_now
            self.bus.counters.agreeing(self.id, now, self._agreeing_now)
        try:
            if self.fresh.listening(now):
                self._beat(now)
                if self.seq != self._first_seq:     # (one that has not broadcast yet stays silent)
                    self._broadcast_due(now)
            else:
                if self.fresh.tick(now):
                    self._command(now, 0.0, 0.0)
                self._tick(now)
        except Exception as exc:
            self.inbox.failed = exc
            self.inbox.close()
            return
        if loop.time() - now > self._pose_timeout:     # stopped in the midst of this tick
            self._stalled(loop.time(), loop.time() - now)
        if not self.stopped:
            due = loop.time() + 1.0 / self._tick_rate()
            self._late_at = due + self._pose_timeout
            self._ticker = loop.call_at(due, self._tick_step)

    def _stalled(self, now: float, late: float) -> None:
        """My loop runs ``late`` s behind its due tick: stop, and listen before deciding."""
        self._late_at = math.inf
        if self.fresh.stalled(now, late):
            self.board.tick(now)
            self._command(now, 0.0, 0.0)

    def _tick(self, now: float) -> None:
        raise NotImplementedError

    def _tick_rate(self) -> float:
        raise NotImplementedError

    def _agreeing(self) -> bool:
        """Whether I am agreeing now (summary.json's radio splits its airtime by it)."""
        return False

    def _broadcast(self, now: float) -> None:
        raise NotImplementedError

    def _broadcast_due(self, now: float) -> None:
        """My periodic broadcast, unless the last one still waits for the medium (a shared
        channel: transport/channel.py): a new one would only queue behind it and go on the
        air older than it need be.  Nothing is lost by waiting: the board's news and the
        pulse's sets stay for the next broadcast, and consensus sums are running sums."""
        if self._backlog is not None and self._backlog(self.id) > 0:
            return
        self._broadcast(now)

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
        if now > self._late_at:        # handled this late, the due tick has not run: my loop stalled
            self._stalled(now, now - self._late_at + self._pose_timeout)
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
                if msg.sender not in self._nbr_set and not self._back(msg.sender):
                    self.bus.counters.dropped += 1
                    return
                self.bus.counters.delivered += 1
            if self.fresh.listening(now) and not isinstance(msg, (m.State, m.PathState)):
                self._count("listening")     # a request my stale view cannot answer: as if lost
                return
            self._on_radio(msg, now)
        elif isinstance(msg, m.Pose):
            if msg.robot != self.id:
                self._reject("wrong-sender")
                return
            # its age by its stamp over a bus between processes (their clocks are synchronised:
            # docs/design.md, "Time"); in one process a pose is handed over the instant it is taken
            if not self.fresh.pose(now, now - msg.t if self.filter_range else 0.0):
                self._command(now, 0.0, 0.0)
                return
            self._on_pose(msg, now)
        elif isinstance(msg, m.Neighbours):
            if msg.robot != self.id:
                self._reject("wrong-sender")
                return
            ids = frozenset(msg.ids)
            since = self._in_range_since
            for i in self._topology - ids:
                since.pop(i, None)
            for i in ids - self._topology:
                since[i] = now
            self._topology = ids
            self._set_nbrs()
        elif isinstance(msg, m.Control) and msg.kind in ("stop", "estop"):
            if msg.kind == "estop":        # zero on the wheels first, whatever was sent last
                self._last_cmd = None
                self._command(now, 0.0, 0.0)
            self.stopped = True
            self.inbox.close()

    def _set_nbrs(self) -> None:
        """My radio neighbours: the world's topology, less me and the robots known gone."""
        self.nbrs = sorted({i for i in self._topology if i != self.id and i not in self.board.gone})
        self._nbr_set = frozenset(self.nbrs)

    def _back(self, rid: int) -> bool:
        """A radio message from robot ``rid``, in my range by the world's topology but not
        among my neighbours (a bus between processes: I filter by range).  True when it is
        a robot I took for gone from its silence alone — a process stopped, then continued,
        is silent as a dead one is — and so is back."""
        if rid not in self.board.gone or rid not in self._topology:
            return False
        self.peer_up(rid)
        self._set_nbrs()
        return True

    def _on_radio(self, msg: m.Message, now: float) -> None:
        raise NotImplementedError

    def _on_pose(self, p: m.Pose, now: float) -> None:
        raise NotImplementedError

    # ------------------------------------------------------------------ the team layer
    def _beat(self, now: float) -> bool:
        """The board's clock moves on (a new period of its pulse marks me live, and robots
        not live lately stop counting: agents/board.py).  True once a second: the robot's
        checks of its neighbours and its majority are due."""
        self.board.tick(now)
        if now - self._beat_at < 1.0:
            return False
        self._beat_at = now
        if self._hints.at:
            for rid in self._hints.due(now, self._heard_at, self._topology.__contains__, self.board.is_live):
                self.peer_down(rid, self.board.found_since(rid) if rid in self._topology else None)
        return True

    def _check_silent_neighbours(self, now: float, since: float) -> None:
        """A robot the world's topology lists as my radio neighbour, silent for the whole
        stale window while in my range (``since``: when I began to listen for it), is not
        cut off from me: it is dead (or its radio is).  It no longer counts towards the
        majority (agents/board.py, quorum), and I tell the team (agents/deaths.py).  (Its
        silence counts from when it came into range: a robot back in range — a partition
        healed, a robot that had drifted out — last heard long ago is not dead for that;
        its next broadcast is on its way.)"""
        stale = self.cfg.stale_after
        for j in list(self.nbrs or []):
            if j in self.board.gone or j not in self.board.entries:
                continue
            p = self.peers.get(j)
            quiet = max(since if p is None else p.heard, self._in_range_since.get(j, -math.inf))
            if now - quiet > stale and not self.board.is_live(j):
                self.peer_down(j, self.board.found_since(j))

    def _heard_at(self, rid: int) -> float:
        p = self.peers.get(rid)
        return p.heard if p is not None else -math.inf

    def _hear(self, s: m.State | m.PathState, peer: Peer) -> bool:
        """A neighbour's broadcast: False (counted "stale") unless it is news; else its
        sender is (back) in ``peers`` and its board lines merged."""
        if not self.peers.is_news(s.sender, s.seq):
            self._count("stale")
            return False
        if s.sender in self.board.gone and not self.filter_range:
            # in-process there is no liveliness: hearing a robot again is its coming back
            self.peer_up(s.sender)
        self.peers.put(s.sender, peer)
        self.board.merge(s.board)
        if s.pulse is not None:
            back = self.board.merge_pulse(s.sender, s.pulse)
            if back:                        # gone robots set their bits since: they live
                for rid in back:
                    self.peer_up(rid)
                self._set_nbrs()
            for rid, since in self.board.told_dead(s.pulse):
                self.peer_down(rid, since, told=s.sender)
        return True

    def _broadcast_state(self, build: Callable[[list[m.Entry], m.Pulse], m.State | m.PathState],
                         fixed: int) -> None:
        """Publish my periodic broadcast, ``build(lines, pulse)``, within one datagram:
        ``fixed`` bytes (an upper bound) for the rest of it, the board's gossip in the room
        left.  Should the bound be short after all, lines go back to the board's news."""
        board = self.board
        pulse = board.pulse()
        room = m.MAX_MESSAGE - fixed - len(self.team) - _pulse_bytes(pulse)
        lines = board.gossip(room)
        payload = m.encode(build(lines, pulse))
        while len(payload) > m.MAX_MESSAGE and len(lines) > 1:
            keep = len(lines) // 2
            board.requeue(lines[keep:])
            lines = lines[:keep]
            payload = m.encode(build(lines, pulse))
        self.bus.publish(self._r2r_key, payload)

    def _header(self, now: float) -> tuple[int, str, int, int, float, float, float, float, float]:
        """The fields every broadcast opens with (transport/messages.py), the next ``seq``."""
        x, y, th = self.pose if self.pose else (0.0, 0.0, 0.0)
        self.seq += 1
        return self.id, self.team, self.epoch, self.seq, now, x, y, th, self.v_cmd

    def _command(self, now: float, v: float, w: float) -> None:
        if self.fresh.halted_since is not None:       # an old view of myself: stand still
            v = w = 0.0
        self.v_cmd = v
        w = max(-self._omega_max, min(self._omega_max, w))
        # the world holds the last command: repeat an unchanged one only to stay under
        # its timeout (a robot standing still does not need 25 commands a second)
        if (v, w) == self._last_cmd and now - self._last_cmd_t < self._refresh:
            return
        self._last_cmd, self._last_cmd_t = (v, w), now
        self.bus.publish(self._cmd_key, m.encode(m.Command(self.id, now, v, w)))

    def _estimate(self, now: float, done: bool, peers: Iterable[Peer]) -> None:
        """One step of eq. 11 (``peers``: the neighbours on my formation, in a fixed order)."""
        c = self.completion
        z = c.step(now, done, peers)
        if z is None:
            return
        every = self.ESTIMATE_EVERY
        if every is not None and now >= self._estimate_report_at:     # a few digits: enough to plot z_i
            self._estimate_report_at = now + every - 1e-3      # slack: ticks land on float sums
            self.report("estimate", z=round(z, 4))
        if c.crossing(z, self._threshold):
            self.report("estimate_crossed", z=z, confirmed=self.board.all_done(self.epoch))

    def _maybe_switch(self, now: float) -> None:
        if self.completion.due(self._threshold, self._confirm, self.board, self.epoch,
                               lambda: self._roles_filled(now)):
            self._switch(self.epoch + 1, now, by="estimate")

    def _roles_filled(self, now: float) -> bool:
        """Does the team I count hold my formation's roles (agents/team.py, roles_filled)?
        Free roles wait ``ABSENT_FOR`` for robots I stopped counting that nobody knows to
        be dead: cut off, they come back (docs/decisions.md, "Cut off, or dead?")."""
        return roles_filled(self._claims(now), self.board.idle(self.epoch), self._roles[self.epoch],
                            len(self.board.lapsed_within(ABSENT_FOR)))

    def _claims(self, now: float) -> dict[int, int]:
        """holder -> role on my formation: the board's claims (the core adds bodies)."""
        return self.board.claims(self.epoch)

    def _switch(self, to: int, now: float, by: str, via: int | None = None, at: float | None = None) -> None:
        """Leave my formation for formation ``to`` (``by`` the estimate, or following robot
        ``via``; ``at``: the instant the team switched, if known): the last one complete,
        ``_finish``, else ``_next_formation``."""
        z = self.completion.estimator.z
        self.report("switch", **{"from": self.epoch, "to": to, "by": by, "via": via, "z": z})
        if to >= self.n_formations:
            self._finish(now)
        else:
            self._next_formation(to, now, at)

    def _finish(self, now: float) -> None:
        raise NotImplementedError

    def _next_formation(self, to: int, now: float, at: float | None) -> None:
        raise NotImplementedError

    # ------------------------------------------------------------------ outputs
    def report(self, kind: str, **data: int | float | str | bool | None) -> None:
        now = self._now()
        self.bus.publish(self._report_key, m.encode(m.Report(self.id, now, kind, self.epoch, data)))

    def _send(self, item: Out) -> None:
        """Publish what a part put in its outbox: a report for the trace, or a radio message."""
        if isinstance(item, Report):
            self.report(item.kind, **item.data)
        else:
            self.bus.publish(self._r2r_key, m.encode(item))
