"""The physics actor: the only owner of the true state.

It integrates every robot's unicycle (eq. 6) at a fixed step with the last command held
(clamped to the robot's limits; a robot it has not heard from for ``command_timeout`` is
stopped), publishes each robot's own noisy pose at ``sensing.rate`` and its radio
neighbours, counts contacts, and records trace.jsonl.  It learns what the robots decide
only from their reports, and judges completion from them (DESIGN.md: ``completed_at`` is
when the first robot switched away from a formation).
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from scenarios.schema import Scenario
from transport import messages as m
from transport.bus import Bus, Inbox, key, robot_of
from world import dynamics, radio
from world.pathmetrics import PathLog
from world.trace import TraceWriter


class RadioRange:
    """The radio model the in-memory bus asks (transport/memory.py), from the true
    positions at send time: ``in_range(a, b)`` — does robot b hear robot a?  And
    ``in_range.near(a)`` — the robots that may: a superset, from a k-d tree of this
    step's positions with a hair of margin (None for a small team, where asking about
    each robot is cheaper), so that a broadcast costs its neighbourhood, not the team."""

    __slots__ = ("world", "_xy", "_tree")

    def __init__(self, world: World) -> None:
        self.world = world
        self._xy: list[list[float]] | None = None
        self._tree: cKDTree | None = None

    def moved(self) -> None:
        """The robots moved: forget what was computed from the old positions."""
        self._xy = self._tree = None

    def __call__(self, a: int, b: int) -> bool:
        w = self.world
        xy = self._xy
        if xy is None:
            xy = self._xy = w.poses[:, :2].tolist()
        if not (0 <= a < w.n and 0 <= b < w.n):
            return False
        cut = w._cut_now
        if cut is not None and a in cut and b in cut and cut[a] != cut[b]:
            return False
        (xa, ya), (xb, yb) = xy[a], xy[b]
        r = w.sc.radio.range
        return (xa - xb) ** 2 + (ya - yb) ** 2 < r * r

    def near(self, a: int) -> list[int] | None:
        w = self.world
        if w.n <= radio.DENSE_MAX or not 0 <= a < w.n:
            return None
        tree = self._tree
        if tree is None:
            tree = self._tree = cKDTree(w.poses[:, :2])
        return tree.query_ball_point(w.poses[a, :2], w.sc.radio.range * (1.0 + 1e-9))


@dataclass
class FormationRecord:
    name: str
    completed_at: float | None = None
    assignment: list[int | None] = field(default_factory=list)


class World:
    def __init__(self, sc: Scenario, bus: Bus, rng: np.random.Generator, starts: np.ndarray,
                 out: Path | None, dt: float = 0.01, frame_rate: float = 10.0,
                 topology_rate: float = 10.0, linger: float = 0.5) -> None:
        self.sc, self.bus, self.rng = sc, bus, rng
        self.n = sc.robots.count
        self.poses = np.array(starts, dtype=float)
        self.v = np.zeros(self.n)
        self.omega = np.zeros(self.n)
        self.last_cmd = np.full(self.n, -math.inf)
        self._cmd_floor = -math.inf       # no robot's last command is older (see _apply_timeouts)
        self.dt = dt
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
        self.roles: list[dict[int, int | None]] = [{} for _ in sc.formations]
        self.events: dict[str, int] = {}
        self.done_robots: list[set[int]] = [set() for _ in sc.formations]
        self.early_estimates = 0          # a z_i fell under the threshold while a robot was unfinished
        self.early_switches = 0           # a robot switched while another was unfinished
        self.in_range = RadioRange(self)      # tools/run.py hands it to the in-memory bus
        self._nbrs: list[list[int]] = [[] for _ in range(self.n)]
        self._nbr_sent_at = -math.inf
        self._done_at: float | None = None
        # partitions (stress scenarios): links between groups are cut during [at, until)
        self.partitions = [(f.at, f.until, {r: g for g, grp in enumerate(f.groups or []) for r in grp})
                           for f in sc.faults if f.kind == "partition"]
        self._cut_now: dict[int, int] | None = None     # robot -> group of the partition in force
        # path following (Section V): the header's path, frames kept for summary.json's errors
        self.pathlog = PathLog(sc) if sc.path is not None else None
        self.trace = TraceWriter(out / "trace.jsonl", self._header()) if out is not None else None
        self.inbox = Inbox()
        self._subs = [bus.subscribe(key(self.team, "cmd", None) + "/*", self.inbox),
                      bus.subscribe(key(self.team, "report", None) + "/*", self.inbox)]
        self.finished = asyncio.Event()
        self.t0 = 0.0             # loop time at which the run's clock starts
        self._stopping = False
        self.ended = False        # the clock has stopped (robots leaving now is no fault)
        self.stopped_early = False
        self.alive = [True] * self.n
        self.stats: dict[int, dict[str, int]] = {}     # per-process counters (multi-process runs)
        self.expect_stats = False
        self._stats_in = asyncio.Event()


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
    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        reader = asyncio.create_task(self._read(), name="world-inbox")
        t0 = self.t0 = loop.time()
        k = 0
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
                    self.min_separation = min(self.min_separation, radio.nearest_distance(self.poses[:, :2]))
                    if self.trace is not None:
                        self.trace.frame(now - t0, self.poses.tolist())
                    if self.pathlog is not None:
                        self.pathlog.frame(now - t0, self.poses)
                k += 1
                await asyncio.sleep(max(0.0, t0 + k * self.dt - loop.time()))
                self._apply_timeouts(loop.time())
                if self.partitions:
                    self._update_partition(loop.time() - t0)
                self._step()
                if k % self.sense_every == 0:
                    self._sense(loop.time())
                if k % self.topo_every == 0:
                    self._publish_topology(loop.time())
        finally:
            self.ended = True
            self.sim_time = min(k * self.dt, self.sc.duration)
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
            if self.trace is not None:
                self.trace.frame(self.sim_time, self.poses.tolist())
            if self.pathlog is not None:
                self.pathlog.frame(self.sim_time, self.poses)
            self.finished.set()

    def stop(self) -> None:
        """End the run at the next step (a signal, a fault the run cannot survive)."""
        self._stopping = True

    def fault(self, robot: int | None, kind: str, **data: Any) -> None:
        """Record something that happened to the run (a process died, came back, ...)."""
        if robot is not None and 0 <= robot < self.n:
            self.alive[robot] = kind != "robot_down"
            if kind == "robot_down":      # a dead robot holds no role
                for roles in self.roles:
                    roles[robot] = None
        self._event(robot, "fault", fault=kind, **data)

    def close_trace(self) -> None:
        if self.trace is not None:
            self.trace.close()

    def _apply_timeouts(self, now: float) -> None:
        timeout = self.sc.protocol.command_timeout
        if not now - self._cmd_floor > timeout:
            return            # every robot was commanded since the floor: none is stale
        stale = now - self.last_cmd > timeout
        if stale.any():
            self.v[stale] = 0.0
            self.omega[stale] = 0.0
        else:
            self._cmd_floor = float(self.last_cmd.min())

    def _step(self) -> None:
        self.poses = dynamics.step(self.poses, self.v, self.omega, self.dt)
        self.in_range.moved()
        d = self.sc.robots.diameter
        close, dist = radio.close_pairs(self.poses[:, :2], 2.0 * d)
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
        obs[:, 2] = np.angle(np.exp(1j * (obs[:, 2] + noise_th)))
        near: list[list[list[float]]] = [[] for _ in range(self.n)]
        if s.proximity > 0:
            xy = obs[:, :2].tolist()
            for a, b in radio.pairs_within(self.poses[:, :2], s.proximity).tolist():
                near[a].append(xy[b])
                near[b].append(xy[a])
        for i, (x, y, th) in enumerate(obs.tolist()):
            self.bus.publish(self._pose_keys[i], m.encode(m.Pose(i, now, x, y, th, near[i])))

    def _publish_topology(self, now: float, force: bool = False) -> None:
        nbrs = radio.neighbour_lists(self.poses[:, :2], self.sc.radio.range)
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

    async def _read(self) -> None:
        loop = asyncio.get_running_loop()
        sc = self.sc
        async for k, payload in self.inbox:
            try:
                msg = m.decode(payload)
            except m.Rejected as exc:
                self.bus.counters.reject(exc.reason)
                continue
            sender = m.sender_of(msg)
            if sender is None or sender != robot_of(k) or not 0 <= sender < self.n:
                self.bus.counters.reject("wrong-sender")
                continue
            if isinstance(msg, m.Command):
                self.v[sender], self.omega[sender] = (
                    max(-sc.robots.v_max, min(sc.robots.v_max, msg.v)),
                    max(-sc.omega_max, min(sc.omega_max, msg.omega)))
                self.last_cmd[sender] = loop.time()
            elif isinstance(msg, m.Report):
                self._on_report(loop.time(), msg)

    def _event(self, robot: int | None, kind: str, **data: Any) -> None:
        self.events[kind] = self.events.get(kind, 0) + 1
        if self.trace is not None:
            t = asyncio.get_running_loop().time() - self.t0
            self.trace.event(t, robot, kind, **data)

    def _on_report(self, now: float, r: m.Report) -> None:
        if r.kind == "stats":
            self.stats[r.sender] = {k: int(v) for k, v in r.data.items() if isinstance(v, int)}
            if all(i in self.stats for i in range(self.n) if self.alive[i]):
                self._stats_in.set()
            return
        self._event(r.sender, r.kind, epoch=r.epoch, **r.data)
        k = r.epoch
        if not 0 <= k < len(self.formations):
            return
        if r.kind == "role" and self.alive[r.sender]:
            role = r.data.get("role")
            self.roles[k][r.sender] = role if isinstance(role, int) and role >= 0 else None
        elif r.kind == "done":
            self.done_robots[k].add(r.sender)
        elif r.kind == "estimate_crossed" and len(self.done_robots[k]) < self.n:
            self.early_estimates += 1
        elif r.kind == "switch":
            if r.data.get("by") == "estimate" and len(self.done_robots[k]) < self.n:
                self.early_switches += 1
            rec = self.formations[k]
            if rec.completed_at is None:
                rec.completed_at = now - self.t0
                rec.assignment = [self.roles[k].get(i) if self.alive[i] else None for i in range(self.n)]
                if self.completed and self._done_at is None:
                    self._done_at = now + self.linger

    def summary(self) -> dict[str, Any]:
        out = {"formations": [{"name": f.name,
                               "completed_at": None if f.completed_at is None else round(f.completed_at, 6),
                               "assignment": f.assignment if f.completed_at is not None else None}
                              for f in self.formations]}
        if self.pathlog is not None:       # started_at, steady_state (DESIGN.md, "Path following")
            self.pathlog.annotate(out["formations"], getattr(self, "sim_time", 0.0))
        return out
