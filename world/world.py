"""The physics actor: the only owner of the true state.

It integrates every robot's unicycle (eq. 6) with the last command held (clamped to the
robot's limits; a robot it has not heard from for ``command_timeout`` is stopped), lazily:
the motion is exact for constant inputs over any interval, so it brings the poses up to
the present only when something needs them — a command arrives, a pose is sensed, a frame
is recorded, the topology or the contacts are checked (at least every 50 ms).  It
publishes each robot's own noisy pose at ``sensing.rate`` and its radio neighbours,
counts contacts (closest approach over each interval, not only at its ends), and records
trace.jsonl — with ``silent`` when a live robot has sent no command for ``command_timeout``
(its process hangs or is stopped) and ``heard`` when it does again.  It learns what the
robots decide only from their reports, and judges
completion from them (docs/design.md: ``completed_at`` is when the first robot switched away
from a formation).  On a wall clock it measures how late each step wakes against its due
time, and says when it falls behind (world/overload.py): a trace event, summary.json's
``overload``, and one line through ``warn``.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from formation.scenarios.schema import Scenario
from formation.transport import messages as m
from formation.transport.bus import Bus, HandlingInbox, key, robot_of
from formation.world import dynamics, radio
from formation.world.ledger import KINDS, Ledger
from formation.world.overload import Overload
from formation.world.pathmetrics import PathLog
from formation.world.trace import TraceWriter


@dataclass
class FormationRecord:
    name: str
    completed_at: float | None = None
    assignment: list[int | None] = field(default_factory=list)


CONTACT_CHECK = 0.05     # s: the poses and contacts are brought up to date at least this often


class World:
    def __init__(self, sc: Scenario, bus: Bus, rng: np.random.Generator, starts: np.ndarray,
                 out: Path | None, dt: float = 0.01, frame_rate: float = 10.0,
                 topology_rate: float = 10.0, linger: float = 0.5,
                 warn: Callable[[str], None] | None = None) -> None:
        self.sc, self.bus, self.rng = sc, bus, rng
        self.n = sc.robots.count
        self.poses = np.array(starts, dtype=float)
        self.v = np.zeros(self.n)
        self.omega = np.zeros(self.n)
        self.last_cmd = np.full(self.n, -math.inf)
        self._t = 0.0                     # loop time of the poses (see _advance)
        self._loop: asyncio.AbstractEventLoop | None = None
        self.dt = dt                      # the grid of event times: every event falls on a multiple
        self.contact_every = max(1, round(CONTACT_CHECK / dt))
        self.frame_every = max(1, round(1.0 / (frame_rate * dt)))
        self.sense_every = max(1, round(1.0 / (sc.sensing.rate * dt)))
        self.topo_every = max(1, round(1.0 / (topology_rate * dt)))
        self.linger = linger
        self.team = sc.team
        self._pose_keys = [key(self.team, "pose", i) for i in range(self.n)]
        self._nbrs_keys = [key(self.team, "nbrs", i) for i in range(self.n)]
        self.min_separation = math.inf
        self.contacts = 0
        self._touching: set[tuple[int, int]] = set()
        self.formations = [FormationRecord(f.name) for f in sc.formations]
        self.ledger = Ledger(sc)          # who holds which role (world/ledger.py)
        self.events: dict[str, int] = {}
        self.early_estimates = 0          # a z_i fell under the threshold while a robot was unfinished
        self.early_switches = 0           # a robot switched while another was unfinished
        self.in_range = radio.RadioRange(self)      # tools/launch/run.py hands it to the in-memory bus
        self._nbrs: list[list[int]] = [[] for _ in range(self.n)]
        self._nbr_sent_at = -math.inf
        self._done_at: float | None = None
        # partitions (stress scenarios): links between groups are cut during [at, until)
        self.partitions = [(f.at, f.until, {r: g for g, grp in enumerate(f.groups or []) for r in grp})
                           for f in sc.faults if f.kind == "partition"]
        self._cut_now: dict[int, int] | None = None     # robot -> group of the partition in force
        self._partition_steps: list[int] = []            # steps at which a partition starts or ends
        # path following (Section V): the header's path, frames kept for summary.json's errors
        self.pathlog = PathLog(sc) if sc.path is not None else None
        self.trace = TraceWriter(out / "trace.jsonl", self._header()) if out is not None else None
        self.inbox = HandlingInbox(self._handle)
        self._subs = [bus.subscribe(key(self.team, "cmd", None) + "/*", self.inbox),
                      bus.subscribe(key(self.team, "report", None) + "/*", self.inbox)]
        self.finished = asyncio.Event()
        self.t0 = 0.0             # loop time at which the run's clock starts
        self._stopping = False
        self.ended = False        # the clock has stopped (robots leaving now is no fault)
        self.stopped_early = False
        self.alive = [True] * self.n
        self.on_command: Callable[[int, float], None] | None = None   # (a run between processes)
        self.silent: set[int] = set()     # live robots not heard for command_timeout (``_check_silent``)
        self.stats: dict[int, dict[str, float]] = {}   # per-process counters (multi-process runs)
        self.expect_stats = False
        self._stats_in = asyncio.Event()
        self._stats_after: set[int] = set()        # robots whose counters came after the stop
        # falling behind the clock (wall-clock runs): warned about once, on the first episode
        self.overload = Overload(0.5 * sc.pose_timeout)
        self.warn = warn


    def _update_partition(self, t: float) -> None:
        cut = None
        for at, until, groups in self.partitions:
            if at <= t < until:
                cut = groups
                if self._cut_now is not groups:
                    self.fault(None, "partition", groups=[sorted(r for r, g in groups.items() if g == k)
                                                          for k in sorted(set(groups.values()))], until=until)
                break
        if cut is None and self._cut_now is not None:
            self.fault(None, "partition_healed")
        self._cut_now = cut

    def _header(self) -> dict[str, Any]:
        sc = self.sc
        return {"robots": self.n, "diameter": sc.robots.diameter, "v_max": sc.robots.v_max,
                "omega_max": sc.omega_max, "radio_range": sc.radio.range,
                "tolerance": sc.sequencing.tolerance, "threshold": sc.sequencing.threshold,
                "scenario": sc.name, "seed": sc.seed,
                "formations": [{"name": f.name, "points": f.points} for f in sc.formations],
                **(self.pathlog.header() if self.pathlog is not None else {})}

    @property
    def completed(self) -> bool:
        return all(f.completed_at is not None for f in self.formations)

    # -- actor --
    def now(self) -> float:
        """The loop's clock (the time of the poses before the run starts)."""
        return self._loop.time() if self._loop is not None else self._t

    def _end_step(self, since_t0: float) -> int:
        """The first step k of the grid with t0 + k dt - t0 >= since_t0 (as the loop tests it)."""
        t0, dt = self.t0, self.dt
        k = max(0, math.ceil(since_t0 / dt) - 1)
        while (t0 + k * dt) - t0 < since_t0:
            k += 1
        return k

    def _next_wake(self, k: int, k_duration: int) -> int:
        """The next step at which something is due: a sense, a frame, a topology check,
        a contact check (at most ``contact_every`` steps apart), a partition's start or
        end, or the end of the run."""
        nxt = min(k + self.contact_every, k_duration)
        for every in (self.sense_every, self.frame_every, self.topo_every):
            nxt = min(nxt, (k // every + 1) * every)
        for k_cut in self._partition_steps:
            if k_cut > k:
                nxt = min(nxt, k_cut)
        if self._done_at is not None:
            nxt = min(nxt, max(k + 1, self._end_step(self._done_at - self.t0)))
        return nxt

    async def run(self) -> None:
        loop = self._loop = asyncio.get_running_loop()
        reader = asyncio.create_task(self._read(), name="world-inbox")
        t0 = self.t0 = self._t = loop.time()
        k = 0
        k_duration = self._end_step(self.sc.duration)
        self._partition_steps = [self._end_step(max(0.0, t)) for at, until, _ in self.partitions
                                 for t in (at, until) if t is not None and math.isfinite(t)]
        try:
            self._publish_topology(t0, force=True)
            self._sense(t0)
            while True:
                now = t0 + k * self.dt
                if now - t0 >= self.sc.duration or (self._done_at is not None and now >= self._done_at):
                    break
                if self._stopping:
                    self.stopped_early = True
                    break
                if k % self.frame_every == 0:
                    t = loop.time()      # when the poses are: the step's due time, later if behind it
                    self._advance(t)
                    self.min_separation = min(self.min_separation, radio.nearest_distance(self.poses[:, :2]))
                    if self.trace is not None:
                        self.trace.frame(t - t0, self.poses.tolist())
                    if self.pathlog is not None:
                        self.pathlog.frame(t - t0, self.poses)
                k_next = self._next_wake(k, k_duration)
                await asyncio.sleep(max(0.0, t0 + k_next * self.dt - loop.time()))
                k = k_next
                self._keep_up(loop.time(), t0 + k * self.dt)
                if self.partitions:
                    self._update_partition(loop.time() - t0)
                self._advance(loop.time())
                self._check_silent(loop.time())
                if k % self.sense_every == 0:
                    self._sense(loop.time())
                if k % self.topo_every == 0:
                    self._publish_topology(loop.time())
        finally:
            self.ended = True
            self.sim_time = min(k * self.dt, self.sc.duration)
            if (event := self.overload.end(self.sim_time)) is not None:
                self._event(None, event[0], **event[1])
            self.bus.publish(key(self.team, "control"), m.encode(m.Control("stop", loop.time())))
            if self.expect_stats and not reader.done():
                # each robot process answers the stop with its counters; wait a moment
                try:
                    await asyncio.wait_for(self._stats_in.wait(), timeout=2.0 * getattr(loop, "speed", 1.0))
                except (TimeoutError, asyncio.CancelledError):
                    pass
            reader.cancel()
            try:
                await reader
            except asyncio.CancelledError:
                pass
            for s in self._subs:
                s.close()
            self.inbox.close()
            t_end = max(self.sim_time, self._t - t0)      # (later than the grid's if the world fell behind)
            if self.trace is not None:
                self.trace.frame(t_end, self.poses.tolist())
            if self.pathlog is not None:
                self.pathlog.frame(t_end, self.poses)
            self.finished.set()

    def _keep_up(self, now: float, due: float) -> None:
        """A wake-up at ``now`` for the step due at ``due``: is the world falling behind
        (world/overload.py)?  On the virtual clock, never."""
        event = self.overload.observe(due - self.t0, now - due)
        if event is not None:
            self._event(None, event[0], **event[1])
            if event[0] == "overload" and self.overload.episodes == 1 and self.warn is not None:
                self.warn(self.overload.advice(now - due, getattr(self._loop, "speed", 1.0)))

    def stop(self) -> None:
        """End the run at the next step (a signal, a fault the run cannot survive)."""
        self._stopping = True

    def fault(self, robot: int | None, kind: str, **data: Any) -> None:
        """Record something that happened to the run (a process died, came back, ...)."""
        if robot is not None and 0 <= robot < self.n:
            self.alive[robot] = kind != "robot_down"
            if kind == "robot_up":        # a new incarnation: it holds nothing yet
                self.ledger.reborn(robot)
        self._event(robot, "fault", fault=kind, **data)

    def close_trace(self) -> None:
        if self.trace is not None:
            self.trace.close()

    def _advance(self, now: float) -> None:
        """Bring the poses from ``_t`` up to ``now``: every robot on its last command,
        exactly (dynamics.step), a robot whose command times out meanwhile only up to that
        moment (a command holds ``command_timeout``, then the robot stops)."""
        timeout = self.sc.protocol.command_timeout
        while now > self._t:
            end, stale = dynamics.held_until(self._t, now, self.v, self.omega, self.last_cmd, timeout)
            if end > self._t:
                self._move(end)
            if stale is not None:
                self.v[stale] = 0.0
                self.omega[stale] = 0.0

    def _check_silent(self, now: float) -> None:
        """A live robot that has sent no command for ``command_timeout`` (its process
        hangs, or is stopped: the world has stopped its body) is ``silent`` from then
        (``since``) until a command comes again (``heard``): the trace says so, and
        ``formation verify`` counts such a robot as no robot up at a completion, as
        ``_assignment`` does."""
        due = now - self.sc.protocol.command_timeout
        lapsed = np.flatnonzero((self.last_cmd < due) & (self.last_cmd > -math.inf))
        for i in lapsed.tolist():
            if i not in self.silent and self.alive[i] and not self.ended:
                self.silent.add(i)
                since = float(self.last_cmd[i]) + self.sc.protocol.command_timeout - self.t0
                self._event(i, "silent", since=round(since, 6))

    def position_at(self, i: int, now: float) -> tuple[float, float]:
        """Where robot i is at ``now`` (before ``_t``: where it is at ``_t``), without
        integrating the others."""
        x, y, th = self.poses[i].tolist()
        v, w = float(self.v[i]), float(self.omega[i])
        dt = min(now, float(self.last_cmd[i]) + self.sc.protocol.command_timeout) - self._t
        if dt <= 0.0 or (v == 0.0 and w == 0.0):
            return x, y
        return dynamics.position_at(x, y, th, v, w, dt)

    def _move(self, end: float) -> None:
        """Integrate every robot from ``_t`` to ``end`` on its command; count contacts on
        the way (closest approach of each close pair over the interval)."""
        before = self.poses[:, :2]
        self._place(dynamics.step(self.poses, self.v, self.omega, end - self._t), end, before)

    def _place(self, poses: np.ndarray, end: float, before: np.ndarray) -> None:
        """The bodies are at ``poses`` at ``end``, having come from ``before`` ([x, y] each)
        on straight enough paths: count the contacts on the way."""
        self.poses = poses
        self._t = end
        self.in_range.moved()
        d = self.sc.robots.diameter
        close, dist = radio.swept_close_pairs(before, self.poses[:, :2], 2.0 * d)
        if len(close):
            self.min_separation = min(self.min_separation, float(dist.min()))
            touching = {(int(a), int(b)) for (a, b), dd in zip(close.tolist(), dist.tolist()) if dd < d}
        else:
            touching = set()
        for pair in sorted(touching - self._touching):
            self.contacts += 1
            self._event(None, "contact", robots=list(pair))
        self._touching = touching

    def _sense(self, now: float) -> None:
        s = self.sc.sensing
        noise_xy = self.rng.normal(0.0, s.position_noise, (self.n, 2)) if s.position_noise else np.zeros((self.n, 2))
        noise_th = self.rng.normal(0.0, s.heading_noise, self.n) if s.heading_noise else np.zeros(self.n)
        obs = self.poses.copy()
        obs[:, :2] += noise_xy
        obs[:, 2] = dynamics.wrap_angles(obs[:, 2] + noise_th)
        near: list[list[list[float]]] = [[] for _ in range(self.n)]
        if s.proximity > 0:
            xy = obs[:, :2].tolist()
            for a, b in radio.pairs_within(self.poses[:, :2], s.proximity).tolist():
                near[a].append(xy[b])
                near[b].append(xy[a])
        for i, (x, y, th) in enumerate(obs.tolist()):
            self.bus.publish(self._pose_keys[i], m.encode(m.Pose(i, now, x, y, th, near[i])))

    def _publish_topology(self, now: float, force: bool = False) -> None:
        nbrs = self._neighbour_lists()
        cut = self._cut_now
        if cut is not None:
            nbrs = [[j for j in ids if not (i in cut and j in cut and cut[i] != cut[j])] for i, ids in enumerate(nbrs)]
        refresh = force or now - self._nbr_sent_at >= 1.0
        for i, ids in enumerate(nbrs):
            if refresh or ids != self._nbrs[i]:
                self.bus.publish(self._nbrs_keys[i], m.encode(m.Neighbours(i, now, ids)))
        if refresh:
            self._nbr_sent_at = now
        self._nbrs = nbrs

    def _neighbour_lists(self) -> list[list[int]]:
        return radio.neighbour_lists(self.poses[:, :2], self.sc.radio.range)

    async def _read(self) -> None:
        async for k, payload in self.inbox:
            self._handle(k, payload)
        if self.inbox.failed is not None:
            raise self.inbox.failed

    def _handle(self, k: str, payload: bytes) -> None:
        """A command or a report from a robot (from the reader, or as it arrives: the
        inbox's ``deliver``)."""
        now = asyncio.get_running_loop().time()
        try:
            msg = m.decode(payload)
        except m.Rejected as exc:
            self.bus.counters.reject(exc.reason)
            return
        if not isinstance(msg, m.kinds_on(k)):      # a report on a command key is forged
            self.bus.counters.reject("wrong-key")
            return
        sender = m.sender_of(msg)
        if sender is None or sender != robot_of(k) or not 0 <= sender < self.n:
            self.bus.counters.reject("wrong-sender")
            return
        if isinstance(msg, m.Command):
            sc = self.sc
            self._advance(now)        # the old command holds up to now
            self.v[sender], self.omega[sender] = (
                max(-sc.robots.v_max, min(sc.robots.v_max, msg.v)),
                max(-sc.omega_max, min(sc.omega_max, msg.omega)))
            self.last_cmd[sender] = now
            if self.on_command is not None:
                self.on_command(sender, now)
            if sender in self.silent:
                self.silent.discard(sender)
                self._event(sender, "heard")
        elif isinstance(msg, m.Report):
            self._on_report(now, msg)

    def _event(self, robot: int | None, kind: str, **data: Any) -> None:
        self.events[kind] = self.events.get(kind, 0) + 1
        if self.trace is not None:
            t = asyncio.get_running_loop().time() - self.t0
            self.trace.event(t, robot, kind, **data)

    def _on_report(self, now: float, r: m.Report) -> None:
        if r.kind == "stats":
            self.stats[r.sender] = {k: v for k, v in r.data.items()
                                    if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)}
            # a robot process sends its counters as it leaves, on the stop: what came
            # before is kept (a process that left early), but waited for again after it
            if self.ended:
                self._stats_after.add(r.sender)
            if all(i in self._stats_after for i in range(self.n) if self.alive[i]):
                self._stats_in.set()
            return
        self._event(r.sender, r.kind, epoch=r.epoch, **r.data)
        k = r.epoch
        if not 0 <= k < len(self.formations):
            return
        if r.kind in KINDS:
            self.ledger.report(r.sender, r.kind, k, r.data, bool(self.alive[r.sender]),
                               lambda i: self.position_at(i, now))
        done = self.ledger.done_robots[k]
        if r.kind == "estimate_crossed" and len(done) < self.n:
            self.early_estimates += 1
        elif r.kind == "switch":
            if r.data.get("by") == "estimate" and len(done) < self.n:
                self.early_switches += 1
            rec = self.formations[k]
            if rec.completed_at is None:
                rec.completed_at = now - self.t0
                rec.assignment = self._assignment(k, now)
                if self.completed and self._done_at is None:
                    self._done_at = now + self.linger

    def _assignment(self, k: int, now: float) -> list[int | None]:
        """Robot -> role held as formation k completes (world/ledger.py).  A robot that has
        gone silent for ``command_timeout`` (its process hangs: the world has stopped it)
        counts as a dead one — the others take it for dead, and its last report may name a
        role another robot holds by now."""
        silent = now - self.sc.protocol.command_timeout
        up = [bool(self.alive[i]) and not -math.inf < float(self.last_cmd[i]) < silent for i in range(self.n)]
        return self.ledger.assignment(k, up, lambda i: self.position_at(i, now))

    def summary(self) -> dict[str, Any]:
        out = {"formations": [{"name": f.name,
                               "completed_at": None if f.completed_at is None else round(f.completed_at, 6),
                               "assignment": f.assignment if f.completed_at is not None else None}
                              for f in self.formations]}
        if self.pathlog is not None:       # started_at, steady_state (docs/design.md, "Path following")
            self.pathlog.annotate(out["formations"], getattr(self, "sim_time", 0.0))
        return out
