"""One robot of a coordinated path-following team (Section V): an asyncio actor.

The same actor shell and team layer as agents/robot.py (agents/actor.py, agents/team.py:
the neighbour table, the board's pulse, eq. 11 and the switch) — an inbox reader in which
every pose observation drives the controller at the camera rate, and a ticker that
broadcasts at ``rate`` and runs the task sequencing — but the mind is different:

* a virtual vehicle with arc length sigma_i, integrated here from eq. 17, whose
  coordination terms use the neighbours' s_j, s_j' from their ``PathState``
  broadcasts (extrapolated over the message's age);
* eqs. 15-16 (agents/pathfollow.py) drive the robot to its reference point, the path
  point at sigma_i moved by its lateral offset;
* a switch moves the offsets smoothly to the next formation's (agents/pathswitch.py),
  on one clock for the team: the switch instant travels in the broadcasts.

Before it moves, a robot stands at its start while the team's starts gather on the
board: the first formation's roles are the Hungarian over them (agents/joining.py,
which also brings a restarted robot back to the team).

When is a formation complete?  A robot's task is done once its own errors — distance to
its reference point, heading error, and the coordination error to every neighbour —
have stayed within ``tolerance`` / ``heading_tolerance`` for ``hold`` seconds (or 30 %
of the formation's interval so far, if longer) after the offsets stopped moving; a robot
that hears no neighbour is not settled.  Then, as in the core: eq. 11's estimate falls
under the threshold *and* the team board — lines stale after ``stale_after``, a majority
— says every robot is done, and the robot switches; a robot that hears a neighbour on a
later formation follows.  The hold makes the last 30 % of each formation's interval —
docs/design.md's steady state — a stretch in which the team has held the formation, not the
tail of a transient.

Beyond the paper, for robots that start anywhere and for faults: robots far from their
reference point avoid each other as the core does, and step aside when two block each
other (agents/stepaside.py); a robot that loses neighbours coordinates with where they
should be, dead-reckoned (agents/ghosts.py); done is held, not latched (``_undo``); the
team slows in bends where a place on the outside would need more than v_max
(agents/bends.py).  After the last formation the team goes on following the path in it.
(Or a fixed ``schedule``: formation k is complete at ``schedule[k]`` seconds after the
start.)
"""

from __future__ import annotations

import math

from formation.agents import bends, control
from formation.agents.actor import HEADER_BYTES, Actor
from formation.agents.config import PathConfig
from formation.agents.ghosts import Ghosts
from formation.agents.joining import CHASE, CHASE_SPEED, FINISHED, FOLLOW, GATHER, WAIT, Joining
from formation.agents.pathfollow import Offset, law
from formation.agents.pathswitch import Repulsion, blend, role_maps
from formation.agents.stepaside import GUARD_TOUCH, StepAside
from formation.agents.team import Completion, PathPeer, Peers, heard_path, where
from formation.transport import messages as m
from formation.transport.bus import Bus

MAX_DT = 0.2            # s: longest virtual-vehicle step (a gap in observations)
APPROACH = 2.0          # diameters from my reference point: still on my way to it (avoid as the core does)
STEADY = 0.3            # the share of a formation's interval judged as its steady state (docs/design.md)


class PathRobot(Joining, Actor):
    KEEPS_THE_GONE = False      # a gone robot is not coordinated with, even dead-reckoned
    peers: Peers[PathPeer]

    def __init__(self, rid: int, cfg: PathConfig, bus: Bus, incarnation: int = 0) -> None:
        super().__init__(rid, cfg, bus, incarnation)
        self.cfg = cfg
        self.path = cfg.path
        self.roles = role_maps([offs for _, offs in cfg.formations])
        self.first = rid            # my role in the first formation (the starts' Hungarian: _decide)
        self.phase = WAIT
        self.start: tuple[float, float] | None = None     # where I stood: my start, on my board line
        self.gather_since = 0.0
        # the virtual vehicle (eq. 17) and the reference in the path frame
        self.sigma = 0.0
        self.sigma_dot = 0.0
        self.s_ddot = 0.0
        self.t_ctrl: float | None = None
        self.t_start: float | None = None          # the run's start: first observation's time
        self.started = 0.0                         # when the current formation began (switch instant)
        self.moved = -math.inf                     # when my offsets last began to move to another role (_yield)
        self.from_off: tuple[float, float] = (0.0, 0.0)
        self.to_off: tuple[float, float] = (0.0, 0.0)
        self.off = Offset()
        self.repulsion = Repulsion(cfg.reach)
        self.at_end = False
        self.last_err: tuple[float, float, float] | None = None    # (distance, heading, coordination)
        self.ghosts = Ghosts()               # the neighbours lost, dead-reckoned
        self.nearby: list[tuple[float, float]] = []                # proximity sensor, last observation
        self._turn: float | None = None      # the detour taken at the last observation (control.detour)
        self.step_aside = StepAside(cfg, self.out)      # when two robots block each other
        self._speeds = bends.speed_tables(cfg)
        self._reset_epoch()

    def _team_speed(self, now: float, s_hat: float | None = None) -> float:
        """v_d where the formation is now, or with its centre at ``s_hat`` (the formations
        in force during a switch)."""
        if self.phase == CHASE:
            return CHASE_SPEED * self.cfg.v_max
        ks = {min(self.epoch, self.n_formations - 1)}
        if 0 < self.epoch < self.n_formations and now - self.started < self.cfg.transition:
            ks.add(self.epoch - 1)
        return bends.speed(self._speeds, ks, self.cfg.speed, self._centre()[0] if s_hat is None else s_hat)

    def _reset_epoch(self) -> None:
        self.completion = Completion(self.cfg.k_z)
        self.done = False
        self.settled_since: float | None = None

    @property
    def role(self) -> int:
        return self.roles[min(self.epoch, self.n_formations - 1)][self.first]

    def _on_radio(self, msg: m.Message, now: float) -> None:
        if isinstance(msg, m.PathState):
            self._on_state(msg, now)
        else:
            self._reject("unexpected")            # a formation-switching robot's message

    def _tick_rate(self) -> float:
        return self.cfg.rate

    # ------------------------------------------------------------------ outputs
    def _broadcast(self, now: float) -> None:
        header = self._header(now)
        s_hat, s_hat_dot = self._centre_at(now)
        est = self.completion.estimator
        started, z, eta = self.started, est.z, est.eta
        self._broadcast_state(
            lambda lines, pulse: m.PathState(*header, s_hat, s_hat_dot, started, z, eta, lines, pulse),
            HEADER_BYTES + 50)

    # ------------------------------------------------------------------ the reference
    def _centre(self) -> tuple[float, float]:
        """s^_i = sigma_i - a_i and its rate: the formation centre this robot implies."""
        return self.sigma - self.off.along, self.sigma_dot - self.off.d_along

    def _centre_at(self, now: float) -> tuple[float, float]:
        """The centre and its rate carried from my last control step to ``now``, as eq. 17
        moves them there: what a broadcast stamped ``now`` says.  (The state as of the
        step, stamped later, reads to every receiver as a centre behind by its rate times
        the gap — up to a camera period — and the team's consensus, pulled back by every
        such lag, runs a few per cent under v_d; a part cut off, dead-reckoning the rest at
        v_d, would drift from it by as much.)"""
        s_hat, s_hat_dot = self._centre()
        if self.t_ctrl is None or self.phase not in (FOLLOW, FINISHED) or self.at_end:
            return s_hat, s_hat_dot
        h = min(max(now - self.t_ctrl, 0.0), MAX_DT)
        acc = self.s_ddot - self.off.dd_along
        return s_hat + s_hat_dot * h + 0.5 * acc * h * h, s_hat_dot + acc * h

    def _planned(self, now: float) -> Offset:
        if self.epoch >= self.n_formations:
            return Offset(*self.to_off)
        return blend(self.from_off, self.to_off, now - max(self.started, self.moved), self.cfg.transition)

    def _following(self, j: int) -> bool:
        e = self.board.entries.get(j)
        return e is not None and e.role >= 0

    def _peers_live(self, now: float) -> list[PathPeer]:
        return self.peers.live(self._nbr_set, now, self.cfg.peer_timeout)

    def _in_the_way(self, heard: list[tuple[float, float]]) -> list[tuple[float, float]]:
        """The robots to avoid: those heard (extrapolated), and those my proximity sensor
        sees that no broadcast explains (a message lost or late, a robot that died)."""
        if not self.nearby:
            return heard
        half = 0.5 * self.cfg.diameter
        return heard + [(qx, qy) for qx, qy in self.nearby
                        if all(math.hypot(qx - hx, qy - hy) >= half for hx, hy in heard)]

    # ------------------------------------------------------------------ inputs
    def _on_pose(self, p: m.Pose, now: float) -> None:
        self.pose = pose = (p.x, p.y, p.theta)
        self.nearby = [(q[0], q[1]) for q in p.nearby if len(q) == 2]
        if self.t_start is None:
            self.t_start = p.t
        if self.phase == WAIT:
            if self.nbrs is None:
                self._command(now, 0.0, 0.0)
                return
            self._post_start(now, pose)
        if self.phase == GATHER:
            self._command(now, 0.0, 0.0)
            return
        self._control(now, pose)       # (chasing too: on the path itself, no coordination)

    def _control(self, now: float, pose: tuple[float, float, float]) -> None:
        """One step of eqs. 15-17 at an observation."""
        cfg = self.cfg
        dt = min(max(now - (self.t_ctrl if self.t_ctrl is not None else now), 0.0), MAX_DT)
        self.t_ctrl = now
        # the virtual vehicle: sigma'' held since the last step
        self.sigma += self.sigma_dot * dt + 0.5 * self.s_ddot * dt * dt
        self.sigma_dot += self.s_ddot * dt
        if self.sigma >= self.path.length:
            self.sigma, self.sigma_dot, self.s_ddot = self.path.length, 0.0, 0.0
            if not self.at_end:
                self.at_end = True
                self.report("path_end", s=self.sigma)
            self._command(now, 0.0, 0.0)
            return
        x, y, th = pose
        f = self.path.frame(self.sigma)
        plan = self._planned(now)
        rep = self.repulsion
        live_items = self.peers.live_items(self._nbr_set, now, cfg.peer_timeout)
        heard = [where(p, now) for _, p in live_items]
        # coordinated with: the robots following, each on a role (one still gathering at
        # its start — restarted, or cut off before it chose — stands still: coordinating
        # with it would hold me back, and its ghost would run on without it)
        live_items = [(j, p) for j, p in live_items if self._following(j)]
        live = [p for _, p in live_items]
        others = self._in_the_way(heard)     # and bodies: robots sensed that no broadcast explains
        ll = plan.lateral + rep.lateral
        ref = (f.x - ll * f.ty, f.y + ll * f.tx)
        was_idle = rep.idle
        push = rep.target(ref[0], ref[1], f.tx, f.ty, others)
        ra, rl = rep.step(dt, push)
        if was_idle and push != (0.0, 0.0):     # a safety layer acting is worth a line in the trace
            self.report("repulsion", along=push[0], lateral=push[1])
        self.off = Offset(plan.along + rep.along, plan.lateral + rep.lateral, plan.d_along + ra,
                          plan.d_lateral + rl, plan.dd_along, plan.dd_lateral)
        # On my way to my reference point (the start, a robot that fell behind), robots may
        # lie across my way: as in the core (Section IV-B), the reference the law steers
        # to is moved round them (control.detour), and the guard stops me short of one.
        rx, ry = f.x - self.off.lateral * f.ty, f.y + self.off.lateral * f.tx
        approach = math.hypot(rx - x, ry - y) > APPROACH * cfg.diameter
        if approach:
            gx, gy, self._turn = control.detour(x, y, rx, ry, others, cfg.diameter, 3.0 * cfg.diameter,
                                                self._turn)
            if self._turn is not None:
                f = f._replace(x=f.x + gx - rx, y=f.y + gy - ry)
        else:
            self._turn = None
        s_hat, s_hat_dot = self._centre()
        coord = rate = 0.0
        # alone in a team (cut off, or every neighbour gone) my coordination is not known
        worst = 0.0 if live or len(cfg.formations[0][1]) == 1 else math.inf
        for p in live:
            # along the path a centre moves on at its rate for as long as it is heard
            # (a pose's straight line misleads past MAX_AGE; the virtual vehicle's does not:
            # capped, a neighbour whose broadcasts were lost a few times over lags by v_d
            # per second and pulls the team back)
            d = s_hat - (p.s + p.s_dot * max(now - p.t, 0.0))
            coord += d
            rate += s_hat_dot - p.s_dot
            worst = max(worst, abs(d))
        # Neighbours lost (cut off, or left behind): go on with where they should be now
        # (agents/ghosts.py), so that parts apart do not drift apart along the path and a
        # robot left behind catches up.  (Not a test of done: alone, my coordination
        # stays unknown.)
        ghosts = self.ghosts
        ghosts.track(frozenset(j for j, _ in live_items), now, self.board.is_live,
                     self.done or self.settled_since is not None)
        for gs, gs_dot in ghosts.now(self.peers, now, lambda s: self._team_speed(now, s), not live,
                                     cfg.stale_after + cfg.peer_timeout, not self.board.quorum()):
            coord += s_hat - gs
            rate += s_hat_dot - gs_dot
        out = law(f, cfg.gains, self._team_speed(now), self.sigma_dot, self.off, x, y, th, coord, rate)
        self.s_ddot = out.s_ddot
        v = max(-cfg.v_max, min(cfg.v_max, out.v))
        w = out.omega               # (within omega_max: _command)
        self.last_err = (math.hypot(out.err.xe, out.err.ye), abs(out.err.the), worst)
        if approach or not rep.idle or len(others) > len(heard):     # the core's last safety layer too
            wanted, v = v, control.guard(v, x, y, th, others, cfg.diameter, GUARD_TOUCH)
            v, w = self.step_aside.unblock(now, pose, wanted, v, w, others)
        else:
            # holding my place: the paper's law alone — but never into another robot (a
            # robot backing onto its reference point with one right behind it)
            v = control.guard(v, x, y, th, others, cfg.diameter, cone=False)
            self.step_aside.clear()
        self._command(now, v, w)

    def _on_state(self, s: m.PathState, now: float) -> None:
        back = self.done and self.phase == FOLLOW and not self.board.is_live(s.sender)
        if not self._hear(s, heard_path(s, now)):
            return
        if back:
            self._undo(peer=s.sender)
        if self.phase in (WAIT, GATHER, CHASE):
            return
        if s.epoch > self.epoch:
            self._switch(s.epoch, now, by="follow", via=s.sender, at=s.started)
        elif s.epoch == self.epoch and s.started < self.started and self.epoch > 0:
            # two robots switched on their own a moment apart: all take the earliest instant
            self.started = max(s.started, now - self.cfg.transition)

    # ------------------------------------------------------------------ ticking
    def _tick(self, now: float) -> None:
        if self._beat(now) and self.phase != WAIT:
            self._check_silent_neighbours(now, self.gather_since)
        if self.phase == WAIT:
            return
        if self.phase in (GATHER, CHASE):
            self._gather(now)
            if self.phase == GATHER and self._behind(now):
                self._chase(now)
            if self.phase in (GATHER, CHASE):
                self._broadcast_due(now)
                return
        if self.phase == FOLLOW:
            self._yield(now)
            self._check_done(now)
        self._estimate(now, self.done, [p for p in self._peers_live(now) if p.epoch == self.epoch])
        if self.phase == FOLLOW:
            self._maybe_switch(now)
        self._broadcast_due(now)

    def _check_done(self, now: float) -> None:
        cfg = self.cfg
        if self.last_err is None:
            return
        dist, heading, coord = self.last_err
        within = dist <= cfg.tolerance and heading <= cfg.heading_tolerance and coord <= cfg.tolerance
        if self.done:
            if not within:
                self._undo(d=dist, heading=heading, coordination=coord if coord < math.inf else None)   # (alone)
            return
        moving = now - max(self.started, self.moved) < cfg.transition or not self.repulsion.idle
        if moving or not within:
            self.settled_since = None
            return
        if self.settled_since is None:
            self.settled_since = now
        # held for `hold`, and for the last STEADY of the formation's interval so far: the
        # stretch docs/design.md judges as the steady state is one the team held (a long
        # interval — a robot that came back from far behind — outgrows the hold)
        if now - self.settled_since >= max(cfg.hold, STEADY * (now - self.started)):
            self.done = True
            self.board.set_own(done=True)
            self.report("done", role=self.role, d=dist, heading=heading, coordination=coord)

    def _undo(self, **why: float | None) -> None:
        """My task is no longer done: my errors have left the tolerance (a robot's body in
        my way, a push), or a robot the team had stopped counting is heard again (its line
        stale on my board: a partition healed, a robot back) — my formation was not held
        against it while nobody could hear it, and two groups apart drift apart along the
        path.  Done means held: again for the hold (30 % of the interval so far), or the
        team would complete a formation the record shows it did not hold.  (A robot at the
        edge of my radio range, heard again, was counted all along: relayed.)"""
        self.done, self.settled_since = False, None
        self.board.set_own(done=False)
        self.report("undone", role=self.role, **why)

    def _maybe_switch(self, now: float) -> None:
        cfg = self.cfg
        if cfg.schedule is not None:
            due = (self.t_start or 0.0) + cfg.schedule[self.epoch]
            if now >= due:
                self._switch(self.epoch + 1, now, by="schedule", at=due)
            return
        super()._maybe_switch(now)      # eq. 11 and the board (agents/team.py, Completion.due)

    def _finish(self, now: float) -> None:
        # the last formation is complete: the team goes on following the path in it
        self.epoch = self.n_formations
        self.phase = FINISHED
        self.board.set_own(epoch=self.epoch, done=True)

    def _next_formation(self, to: int, now: float, at: float | None) -> None:
        plan = self._planned(now)
        self.epoch = to
        self._reset_epoch()
        self.moved = -math.inf          # (the switch's move takes over from a yield's)
        self.started = now if at is None else max(min(at, now), now - self.cfg.transition)
        self.from_off = (plan.along, plan.lateral)
        new = self.cfg.formations[to][1][self.role]
        self.to_off = (float(new[0]), float(new[1]))
        self.board.set_own(epoch=to, role=self.role, done=False)
        self.report("role", role=self.role, reason="path")
