"""One formation-switching robot: an asyncio actor that routes messages to its parts and
publishes what they return.

It knows its own observations and its neighbours' messages, never N or the world's
state.  Per formation it goes through the phases (``Phase``)

    AGREE   where the formation goes: agents/agreement.py (consensus rounds, the power
            method, the candidates; with the team view, gathering the starts)
    MOVE    who takes which point, and driving there: agents/roles.py (the local
            Hungarian, Algorithm 1, trading), agents/bodies.py (robots in the way, the
            bodies of dead ones), agents/control.py (eqs. 9-10, detours, the guard)
    ...     until eq. 11 and the board say the formation is complete (agents/team.py,
            Completion): the switch to the next one

after WAIT (the first observations and the topology) and, after the last formation,
FINISHED (it holds its place).  What it holds for one formation is one object
(agents/epoch.py), replaced at the switch.  Without a majority for a while it regroups
(agents/regroup.py).  The parts have no bus and no clock: they take the time and data,
and put what to send in the outbox the actor publishes.  The actor's shell — inbox
reader, message checks, ticker at ``rate`` / ``agree_rate``, the team layer (the board's
pulse, peers, broadcasts within one datagram, commands, eq. 11's reports, the switch) — is agents/actor.py.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Callable
from enum import Enum

from formation.agents import control, placement
from formation.agents.actor import HEADER_BYTES, Actor
from formation.agents.agreement import pack
from formation.agents.bodies import SILENT_AFTER, Bodies
from formation.agents.config import RobotConfig
from formation.agents.epoch import Epoch
from formation.agents.regroup import Regroup
from formation.agents.team import SEQ_BITS, Completion, Peer, heard
from formation.transport import messages as m
from formation.transport.bus import Bus

# a central planner, for the "optimal" baseline only: epoch -> (placement, robot -> role)
Oracle = Callable[[int], tuple[tuple[float, float, float, float], dict[int, int]]]


class Phase(Enum):
    WAIT = "wait"           # for the first observations and the topology
    AGREE = "agree"         # on where the formation goes
    MOVE = "move"           # to my point of it
    FINISHED = "finished"   # the last formation is complete: holding my place


WAIT, AGREE, MOVE, FINISHED = Phase.WAIT, Phase.AGREE, Phase.MOVE, Phase.FINISHED
REVISION_GRACE = 4.0        # s after a move onto a body (``_revise``) before a robot completes the formation
OFF_ROOM = 500              # bytes of links' own running sums one broadcast carries at most


def _sum_bytes(mass: m.Mass) -> int:
    """An upper bound of one encoded ``Sums`` of ``mass``."""
    return 14 + 9 * len(mass.values)


def _mass_bytes(mass: m.Mass | None) -> int:
    """An upper bound of an encoded ``Mass``."""
    if mass is None:
        return 0
    return 16 + 9 * len(mass.values) + 3 * len(mass.to) + _sum_bytes(mass) * len(mass.off)


class Robot(Actor):
    ESTIMATE_EVERY = 0.5        # s between "estimate" reports of z_i (eq. 11) for the trace

    def __init__(self, rid: int, cfg: RobotConfig, bus: Bus, incarnation: int = 0,
                 oracle: Oracle | None = None) -> None:
        if cfg.rule == "optimal" and oracle is None:
            raise ValueError("the optimal baseline needs a central planner (in-process runs only)")
        super().__init__(rid, cfg, bus, incarnation)
        self.oracle = oracle
        self.cfg = cfg
        self.recent: collections.deque[tuple[float, float]] = collections.deque(maxlen=5)
        self.phase = WAIT
        self.form: Epoch | None = None      # my formation, from the first time I agree on one
        self.bodies = Bodies(rid, cfg, self.board, self.peers, self.out)
        self.regroup = Regroup()
        self._turn: float | None = None      # the detour taken at the last frame (control.detour)
        self.agree_since = 0.0
        self._off_at = 0                     # the rotation of links' own sums (``_mass``)

    @property
    def completion(self) -> Completion:
        return self._form().completion

    def _form(self) -> Epoch:
        form = self.form
        assert form is not None, "no formation before the robot agrees on one"
        return form

    def _pos(self) -> tuple[float, float]:
        pose = self.pose
        assert pose is not None, "no position before the first observation"
        return pose[0], pose[1]

    def _tick_rate(self) -> float:
        return self.cfg.agree_rate if self._agreeing() else self.cfg.rate

    def _agreeing(self) -> bool:
        return self.phase in (WAIT, AGREE)

    # ------------------------------------------------------------------ inputs
    def _on_radio(self, msg: m.Message, now: float) -> None:
        if isinstance(msg, m.State):
            self._on_state(msg, now)
            return
        if not isinstance(msg, (m.Negotiate, m.Swap, m.Verdict)):
            self._reject("unexpected")            # a path robot's broadcast
            return
        form = self.form
        if form is None or msg.to != self.id or msg.epoch != self.epoch:
            return
        if isinstance(msg, m.Verdict):
            form.roles.on_verdict(msg, now, self._pos())
        elif self.phase == MOVE:
            if isinstance(msg, m.Negotiate):
                form.roles.on_negotiate(msg, now, self._pos())
            else:
                form.roles.on_swap(msg, now, self._pos())

    def _on_state(self, s: m.State, now: float) -> None:
        if not self._hear(s, heard(s, now)) or self.form is None:
            return                                # (not agreeing yet: heard, nothing more)
        if s.epoch > self.epoch:
            self._switch(s.epoch, now, by="follow", via=s.sender)
        if s.epoch != self.epoch:
            return
        form = self._form()                       # (a new one after the switch)
        if self.phase == AGREE:
            form.agreement.hear(s.sender, s.round, s.mass, s.seq >> SEQ_BITS)
        pl = s.placement
        if len(pl) == 4 or (len(pl) == 5 and pl[4] == 1.0):      # [cx, cy, qx, qy(, revision)]
            rev = len(pl) - 4
            if 0 <= s.placement_origin and form.beaten_by(rev, s.placement_origin) and self.phase in (AGREE, MOVE):
                self._adopt((pl[0], pl[1], pl[2], pl[3]), s.placement_origin, rev)

    def _on_pose(self, p: m.Pose, now: float) -> None:
        self.pose = (p.x, p.y, p.theta)
        self.bodies.nearby = [(q[0], q[1]) for q in p.nearby if len(q) == 2]
        self.recent.append((p.x, p.y))
        form, regroup = self.form, self.regroup.point
        goal = regroup or (form.roles.current_goal() if form is not None else None)
        if form is None or goal is None or (self.phase == AGREE and regroup is None):
            self._command(now, 0.0, 0.0)
            return
        roles, cfg = form.roles, self.cfg
        x, y, th = self.pose
        e = math.hypot(goal[0] - x, goal[1] - y)
        tol = cfg.tolerance
        if roles.arrived and e > 0.8 * tol:
            roles.arrived = False
        elif not roles.arrived and e < 0.4 * tol:
            roles.arrived = True
        if roles.arrived:
            self._command(now, 0.0, 0.0)
            return
        others = self.bodies.obstacles(now, (x, y))
        v, w, self._turn = control.drive(x, y, th, goal[0], goal[1], others, cfg.diameter, cfg.v_max, cfg.k_c,
                                         cfg.length_scale, self._turn)
        self._command(now, v, w)

    # ------------------------------------------------------------------ ticking
    def _tick(self, now: float) -> None:
        if self._beat(now):
            self._check_silent_neighbours(now, self.agree_since)
            self._check_quorum(now)
            if self.phase == MOVE:
                self._check_taken_by_done(now)
        if self.phase == WAIT:
            if self.pose is None or self.nbrs is None or len(self.recent) < 3:
                return
            self._begin_agree(now)
        phase = self.phase
        if phase == AGREE:
            self._agree_tick(now)
        peers = self._same_epoch_peers(now) if self.phase != FINISHED else {}
        if phase == MOVE:
            self._move_tick(now, peers)
        if self.phase != FINISHED:
            self._estimate(now, self._form().roles.done, peers.values())
        if self.phase == MOVE:
            self._maybe_switch(now)
        self._broadcast_due(now)

    def _check_quorum(self, now: float) -> None:
        active = self.phase in (AGREE, MOVE) and self.pose is not None
        form = self.form
        targets = form.roles.targets if form is not None and form.placement is not None else None
        if self.regroup.check(now, active, self.board, self.peers, self._pos() if self.pose is not None else None,
                              targets, done=form is not None and form.roles.done):
            self._form().roles.leave(now)

    def _check_taken_by_done(self, now: float) -> None:
        self._form().roles.check_taken_by_done(now, self._pos())

    def _live_nbrs(self, now: float) -> list[int]:
        """Radio neighbours worth sending consensus mass to: in range per the world, and
        heard lately (or not yet expected to be).  Mass split towards a crashed robot
        would drain away round after round."""
        grace = now - self.agree_since < SILENT_AFTER
        out = []
        for j in self.nbrs or []:
            p = self.peers.get(j)
            if (p is None and grace) or (p is not None and now - p.heard < SILENT_AFTER):
                out.append(j)
        return out

    def _same_epoch_peers(self, now: float) -> dict[int, Peer]:
        """Live neighbours heard lately on my formation, in the order first heard (eq. 11
        sums their estimates in this order).  Looked up from the neighbours, not by a pass
        over every robot ever heard."""
        peers, ep, timeout = self.peers, self.epoch, self.cfg.peer_timeout
        got = [j for j in self._live_nbrs(now)
               if (p := peers.get(j)) is not None and p.epoch == ep and now - p.heard <= timeout]
        got.sort(key=peers.rank.__getitem__)
        return {j: peers[j] for j in got}

    # -- agree: where the formation goes (Section IV-A) --
    def _begin_agree(self, now: float) -> None:
        self.phase = AGREE
        self.agree_since = now
        xs = [p[0] for p in self.recent]
        ys = [p[1] for p in self.recent]
        snapshot = (sum(xs) / len(xs), sum(ys) / len(ys))
        self.form = form = Epoch.begin(self.id, self.epoch, self.cfg, snapshot, self.board, self.bodies, self.out)
        start = {"start": (self.epoch, *snapshot)} if self.cfg.view == "team" else {}
        self.board.set_own(epoch=self.epoch, round=0, stable=False, more=False, role=-1, done=False, **start)
        if self.oracle is not None:            # the optimal baseline: told, not agreed
            pl, roles = self.oracle(self.epoch)
            self._set_placement(pl, 0)
            self.report("placement", cx=pl[0], cy=pl[1], qx=pl[2], qy=pl[3], rounds=0, adopted=False, planner=True)
            form.roles.set_role(roles.get(self.id), "planner")

    def _agree_tick(self, now: float) -> None:
        placed = self._form().agreement.tick(self._live_nbrs(now), self.peers)
        if placed is not None:
            self.report("placement", **placed.report)
            self._set_placement(placed.placement, self.id)

    def _adopt(self, pl: tuple[float, float, float, float], origin: int, revision: int = 0) -> None:
        """A neighbour's placement, agreed by a lower robot id than mine, or moved onto a
        body: the team's."""
        form = self._form()
        first = form.placement is None
        self._set_placement(pl, origin, revision)
        if first:
            self.report("placement", cx=pl[0], cy=pl[1], qx=pl[2], qy=pl[3], rounds=form.agreement.round,
                        adopted=True)

    def _set_placement(self, pl: tuple[float, float, float, float], origin: int, revision: int = 0) -> None:
        form = self._form()
        moved = form.placement is not None and self.pose is not None
        if revision > form.revision:
            form.revised_at = self._now()
        form.placement, form.origin = pl, origin
        form.roles.moved = revision > 0
        form.roles.place(placement.place(form.template, (pl[0], pl[1]), (pl[2], pl[3])), (pl[0], pl[1]),
                         self._pos() if moved else None)
        if self.phase == AGREE:
            self.phase = MOVE
            form.agreement.end()

    def _revise(self, now: float) -> None:
        """A body known dead blocks a point of my formation without standing on it
        (``Bodies.off_point``): nobody can hold that point, and the body does not.  So,
        with a majority, I move the formation onto the body — the centre by the body's
        offset from the point — as revision 1 of its placement, which my broadcasts carry
        and the team adopts as it adopts a placement.  Once a formation: two bodies off
        two points cannot both be put right by one move."""
        form = self._form()
        if form.revision or form.placement is None or not self.bodies.nearby or not self.board.quorum():
            return          # (no body in my sensor's view: nothing to see, the common case)
        hit = self.bodies.off_point(form.roles.blocked(now), form.roles.targets, now)
        if hit is None:
            return
        k, (bx, by) = hit
        tx, ty = form.roles.targets[k]
        cx, cy, qx, qy = form.placement
        pl = (cx + (bx - tx), cy + (by - ty), qx, qy)
        self.report("revised", role=k, dx=bx - tx, dy=by - ty, cx=pl[0], cy=pl[1])
        self._set_placement(pl, self.id, 1)

    # -- move: roles (Section III, Algorithm 1) and driving (Section IV-B) --
    def _move_tick(self, now: float, peers: dict[int, Peer]) -> None:
        self._revise(now)
        form, pos = self._form(), self._pos()
        roles = form.roles
        if not roles.assign(now, pos, peers, form.agreement.team_view):
            return      # the placement came before every start reached me: wait for them
        point = roles.targets[roles.role] if roles.role is not None and not roles.done else None
        self.bodies.watch(now, pos, point, roles.role)
        roles.step(now, pos, peers)

    # -- the switch (agents/actor.py) --
    def _roles_filled(self, now: float) -> bool:
        # moved onto a body, the formation is not complete until the move has reached the
        # team: the done lines on my board until then may be the old placement's
        form = self._form()
        if form.revision and now - form.revised_at < REVISION_GRACE:
            return False
        return super()._roles_filled(now)

    def _claims(self, now: float) -> dict[int, int]:
        # the board's, and bodies on their points (agents/roles.py) — not those only near one
        return self._form().roles.claims(now, filled=True)

    def _finish(self, now: float) -> None:
        # the last formation is complete: hold the place, keep telling neighbours
        roles = self._form().roles
        hold = roles.current_goal()
        self.epoch = self.n_formations
        self.phase = FINISHED
        roles.goal, roles.role, roles.targets = hold, None, []
        self.board.set_own(epoch=self.epoch, round=0, stable=False, more=False, role=-1, done=True)

    def _next_formation(self, to: int, now: float, at: float | None) -> None:
        self.epoch = to
        self._begin_agree(now)

    # ------------------------------------------------------------------ outputs
    def _broadcast(self, now: float) -> None:
        header = self._header(now)
        form = self.form
        if form is None:        # not agreeing yet: where I am, and the board
            self._broadcast_state(lambda lines, pulse: m.State(*header, 0, None, [], -1, 1.0, 0.0, lines, pulse),
                                  HEADER_BYTES + 60)
            return
        mass = self._mass(form.agreement.out_sums) if self.phase == AGREE else None
        est = form.completion.estimator
        place = [*form.placement, 1.0] if form.revision else list(form.placement) if form.placement else []
        rnd, origin, z, eta = form.agreement.round, form.origin, est.z, est.eta
        self._broadcast_state(lambda lines, pulse: m.State(*header, rnd, mass, place, origin, z, eta, lines, pulse),
                              HEADER_BYTES + 60 + _mass_bytes(mass))

    def _mass(self, out: dict[int, tuple[list[float], float]]) -> m.Mass | None:
        """The running sums my broadcast carries (agents/agreement.py, ``pack``); should
        the links with sums of their own be so many as to crowd out the board, ``OFF_ROOM``
        bytes of them in rotation (a link left out is as a lost message is to ratio
        consensus: made up by the next sum on it, agents/consensus.py)."""
        mass = pack(out)
        if mass is None or len(mass.off) * _sum_bytes(mass) <= OFF_ROOM:
            return mass
        off = mass.off
        k = max(1, OFF_ROOM // _sum_bytes(mass))
        i = self._off_at % len(off)
        self._off_at = i + k
        keep = (off[i:] + off[:i])[:k]
        left = {sm.to for sm in off} - {sm.to for sm in keep}
        return m.Mass(mass.values, mass.weight, [j for j in mass.to if j not in left], keep)
