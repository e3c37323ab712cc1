"""One robot: an asyncio actor that only moves messages between the bus and its mind.

It knows its own observations and its neighbours' messages, never N or the world's
state.  Per formation epoch it goes through

    agree   (consensus on centroid and axis, agents/consensus.py + placement.py; with
            ``candidates`` one more round picks the cheapest of K turns of the axis; with
            ``view = "team"`` every robot's start travels on the board, and ``gather``
            places the formation from the starts once every robot is known)
    move    (claim a role — from my neighbours' positions, or with the team view from
            every robot's start —, negotiate, trade, drive there: assignment.py, control.py)
    ...     (eq. 11 and the board say the formation is complete: next epoch)

and after the last formation it holds its place.  The actor's shell — inbox reader,
message checks, ticker (broadcasts, consensus steps, negotiation, eq. 11) at ``rate`` /
``agree_rate``, reports — is agents/actor.py.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Callable

from formation.agents import assignment, control, placement
from formation.agents.actor import Actor
from formation.agents.config import RobotConfig
from formation.agents.consensus import RatioConsensus
from formation.agents.team import Completion, Peer, heard, where
from formation.transport import messages as m
from formation.transport.bus import Bus

WAIT, AGREE, MOVE, FINISHED = "wait", "agree", "move", "finished"
SETTLE_TICKS = 3            # consensus: ticks (with word from every neighbour) an estimate must hold
EPS_POS = 2e-5              # m: centroid settled
EPS_DIR = 2e-5              # rad: power-iteration direction settled
EPS_COST = 1e-5             # m^2 (and m): candidate shares settled
CHOOSE = 4096               # the candidates round's number: past any power iteration, so a
                            # robot still iterating sees the team has moved on to choosing
NEGOTIATE_RETRY = 0.5       # s before a negotiation request (or a trade offer) is sent again
TRADE_GRACE = 1.0           # s after a trade in which the two do not negotiate with each other
TEAM_GRACE = 2.0            # s a robot the team view leaves without a role waits before taking a
                            # point the board shows free (the others' claims are still on their
                            # way); and at most this long for every start before its Hungarian
UNHEARD = -1                # who holds a point blocked by a body sensed, never heard (_watch_my_point)
BODY = -1000               # claims[BODY - k]: point k is held by a dead robot's body
REGROUP_AFTER = 6.0         # s without a majority before a robot drives to rejoin the others
SILENT_AFTER = 2.0          # s: a radio neighbour not heard for this long gets no consensus mass
STANDING = 0.05            # a robot commanding under this fraction of v_max stands (nearly) still


# a central planner, for the "optimal" baseline only: epoch -> (placement, robot -> role)
Oracle = Callable[[int], tuple[tuple[float, float, float, float], dict[int, int]]]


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
        self.no_quorum_since: float | None = None
        self.regroup: tuple[float, float] | None = None     # where to drive to rejoin the team
        self.nearby: list[tuple[float, float]] = []     # proximity sensor, latest observation
        self.ghosts: list[tuple[float, float]] = []     # bodies sensed that the radio never told of
        self._unexplained: list[tuple[float, float, float]] = []   # (x, y, since): sensed, not yet a body
        self._turn: float | None = None      # the detour taken at the last frame (control.detour)
        self.agree_since = 0.0
        self._reset_epoch()

    # ------------------------------------------------------------------ epoch state
    def _reset_epoch(self) -> None:
        self.snapshot: tuple[float, float] | None = None
        self.round = 0
        self.cons: RatioConsensus | None = None
        self.stash: dict[int, tuple[list[float], float]] = {}
        self.out_sums: dict[int, tuple[list[float], float]] = {}
        self.heard_round: set[int] = set()
        self.mark_est: list[float] | None = None
        self.mark_ticks = 0
        self.stable_est: list[float] | None = None
        self.centre: tuple[float, float] | None = None
        self.q: tuple[float, float] = placement.Q0
        self.choosing = False         # the candidates round (after the axis is agreed)
        self.iterations = 0           # power iterations before it
        self.agreed: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 0.0)   # centroid and axis
        self.last_step: float | None = None
        self.placement: tuple[float, float, float, float] | None = None
        self.origin = -1
        self.targets: list[tuple[float, float]] = []
        self.role: int | None = None
        self.assigned = False
        self.surplus_since = -math.inf    # when the team view left me without a role
        self.moving_since: float | None = None   # first move tick of this formation
        self.pending: dict[int, tuple[int, float]] = {}   # robot -> (nonce, sent at)
        self.offer: tuple[int, int | None, int, int, float] | None = None  # (to, mine, yours, nonce, sent at)
        self.traded: dict[int, float] = {}                 # robot -> when we traded roles
        self.nonce = 0
        self.done = False
        self.arrived = False
        self.goal: tuple[float, float] | None = None
        self.completion = Completion(self.cfg.k_z)

    @property
    def template(self) -> list[list[float]]:
        return [list(p) for p in self.cfg.formations[self.epoch][1]]

    def _check_silent_neighbours(self, now: float) -> None:
        """A robot the world's topology lists as my radio neighbour, silent for the whole
        stale window, is not cut off from me: it is dead (or its radio is).  It no longer
        counts towards the majority (agents/board.py, quorum)."""
        stale = self.cfg.stale_after
        for j in list(self.nbrs or []):
            if j in self.board.gone or j not in self.board.entries:
                continue
            p = self.peers.get(j)
            if (p is None and now - self.agree_since > stale) or (p is not None and now - p.heard > stale):
                if not self.board.is_live(j):
                    self.peer_down(j)

    def _check_taken_by_done(self) -> None:
        """The board shows another robot done on my role: a robot that is done always wins
        Algorithm 1 (assignment.wins), so I have lost the role without asking — the nearest
        available one instead.  Negotiation is between radio neighbours: out of range of
        each other the two would never settle it, and I would drive for a point a robot
        stands on (seen at N = 250 with 30 % loss: a formation held up for 50 s)."""
        if self.phase != MOVE or self.role is None or self.done or self.cfg.rule != "negotiate":
            return
        entries = self.board.entries
        for j, r in self.board.claims(self.epoch).items():
            if r == self.role and j != self.id and (e := entries.get(j)) is not None and e.done \
                    and e.epoch == self.epoch:
                self._lose(self.role, j)
                return

    def _check_quorum(self, now: float) -> None:
        """Without a majority for a while, drive towards where the others were last seen:
        a crash may have cut the radio graph, and only moving can join it again."""
        if self.board.quorum() or self.phase not in (AGREE, MOVE) or self.pose is None:
            self.no_quorum_since, self.regroup = None, None
            return
        if self.no_quorum_since is None:
            self.no_quorum_since = now
            return
        if now - self.no_quorum_since < REGROUP_AFTER:
            return
        # the robots not heard lately — cut off, or dead: a dead connector's body lies where
        # the two sides of the cut last met
        is_live = self.board.is_live
        lost = [(p.x, p.y) for j, p in self.peers.items() if not is_live(j)]
        if lost:
            self.regroup = (sum(x for x, _ in lost) / len(lost), sum(y for _, y in lost) / len(lost))
            if self.done:
                # I leave my point: no longer done (the latch holds only while I stand
                # there), or the team would complete the formation at the heal with me away
                self.done = self.arrived = False
                self.board.set_own(done=False)
                self.report("undone", role=self.role, reason="regroup")
            if self.role is not None:
                # nor do I hold it: a majority on the other side of the cut counts my line
                # stale and gives the point to another robot — claiming it still would
                # hold the role twice when they complete.  Back in touch, I take a point
                # that is free, like any robot without a role.
                self._set_role(None, "regroup")
                self.surplus_since = now

    def _on_radio(self, msg: m.Message, now: float) -> None:
        if isinstance(msg, m.State):
            self._on_state(msg, now)
        elif isinstance(msg, m.Negotiate):
            self._on_negotiate(msg, now)
        elif isinstance(msg, m.Swap):
            self._on_swap(msg, now)
        elif isinstance(msg, m.Verdict):
            self._on_verdict(msg, now)
        else:
            self._reject("unexpected")            # a path robot's broadcast

    def _tick_rate(self) -> float:
        return self.cfg.agree_rate if self.phase in (WAIT, AGREE) else self.cfg.rate

    # ------------------------------------------------------------------ outputs
    def _broadcast(self, now: float) -> None:
        header = self._header(now)
        sums = [m.Sums(j, v, w) for j, (v, w) in self.out_sums.items()] if self.phase == AGREE else []
        est = self.completion.estimator
        msg = m.State(*header, self.round, sums, list(self.placement) if self.placement else [], self.origin,
                      est.z, est.eta, self.board.gossip())
        self.bus.publish(self._r2r_key, m.encode(msg))

    # ------------------------------------------------------------------ inputs
    def _on_pose(self, p: m.Pose, now: float) -> None:
        self.pose = (p.x, p.y, p.theta)
        self.nearby = [(q[0], q[1]) for q in p.nearby if len(q) == 2]
        self.recent.append((p.x, p.y))
        goal = self.regroup or self._current_goal()
        if goal is None or (self.phase in (WAIT, AGREE) and self.regroup is None):
            self._command(now, 0.0, 0.0)
            return
        x, y, th = self.pose
        e = math.hypot(goal[0] - x, goal[1] - y)
        tol = self.cfg.tolerance
        if self.arrived and e > 0.8 * tol:
            self.arrived = False
        elif not self.arrived and e < 0.4 * tol:
            self.arrived = True
        if self.arrived:
            self._command(now, 0.0, 0.0)
            return
        others = self._others(now)
        cfg = self.cfg
        gx, gy, self._turn = control.detour(x, y, goal[0], goal[1], others, cfg.diameter, 3.0 * cfg.diameter,
                                            self._turn)
        v, w = control.navigate(x, y, th, gx, gy, cfg.v_max, cfg.k_c, cfg.length_scale)
        v = control.guard(v, x, y, th, others, cfg.diameter)
        self._command(now, v, w)

    def _others(self, now: float) -> list[tuple[float, float]]:
        """Where the other robots are, as far as I know: neighbours from their latest
        broadcast (extrapolated a little), and robots presumed dead — silent, and their
        board line stale — where they fell silent: the world stops a robot it no longer
        hears, so its body stays there, an obstacle nobody else will report."""
        out = list(self.nearby)
        x, y = self.pose[0], self.pose[1]  # type: ignore[index]
        near = 0.9 * self.cfg.proximity
        for j, p in self.peers.items():
            if now - p.heard <= self.cfg.peer_timeout:
                q = where(p, now)
            else:
                if self.board.is_live(j):
                    continue
                q = (p.x, p.y)
            # the proximity sensor already reports robots this close: do not count them twice
            if self.nearby and math.hypot(q[0] - x, q[1] - y) < near:
                continue
            out.append(q)
        return out

    def _standing(self, now: float) -> list[tuple[float, float]]:
        """Where other robots stand (nearly) still, as far as I know: neighbours heard
        lately whose last broadcast said a speed under STANDING of v_max — one holding its
        place creeps at a fraction of a mm/s —, and the bodies of robots presumed dead."""
        timeout, is_live = self.cfg.peer_timeout, self.board.is_live
        slow = STANDING * self.cfg.v_max
        return [(p.x, p.y) for j, p in self.peers.items()
                if (abs(p.v) < slow if now - p.heard <= timeout else not is_live(j))]

    def _current_goal(self) -> tuple[float, float] | None:
        if self.role is not None and self.targets:
            return self.targets[self.role]
        return self.goal

    def _on_state(self, s: m.State, now: float) -> None:
        if not self._hear(s, heard(s, now)):
            return
        if s.epoch > self.epoch and self.phase != WAIT:
            self._switch(s.epoch, now, by="follow", via=s.sender)
        if s.epoch != self.epoch:
            return
        if self.phase == AGREE:
            for sm in s.sums:
                if sm.to != self.id:
                    continue
                if s.round == self.round and self.cons is not None:
                    if self.cons.receive(s.sender, sm.values, sm.weight):
                        self.heard_round.add(s.sender)
                elif s.round == self.round + 1 or (s.round == self.round and self.cons is None):
                    self.stash[s.sender] = (sm.values, sm.weight)
        if len(s.placement) == 4 and 0 <= s.placement_origin and (self.origin < 0 or s.placement_origin < self.origin):
            if self.phase in (AGREE, MOVE):
                self._adopt(tuple(s.placement), s.placement_origin, now)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ ticking
    def _tick(self, now: float) -> None:
        if self._beat(now):
            self._check_silent_neighbours(now)
            self._check_quorum(now)
            self._check_taken_by_done()
        if self.phase == WAIT:
            if self.pose is not None and self.nbrs is not None and len(self.recent) >= 3:
                self._begin_agree(now)
            else:
                return
        phase = self.phase
        if phase == AGREE:
            self._agree_tick(now)
        peers = self._same_epoch_peers(now) if self.phase != FINISHED else {}
        if phase == MOVE:
            self._move_tick(now, peers)
        if self.phase != FINISHED:
            self._estimate(now, self.done, peers.values())
        if self.phase == MOVE:
            self._maybe_switch(now)
        self._broadcast(now)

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

    # -- agree: consensus on the placement (Section IV-A) --
    def _begin_agree(self, now: float) -> None:
        self.phase = AGREE
        self.agree_since = now
        xs = [p[0] for p in self.recent]
        ys = [p[1] for p in self.recent]
        self.snapshot = (sum(xs) / len(xs), sum(ys) / len(ys))
        start = {"start": (self.epoch, *self.snapshot)} if self.cfg.view == "team" else {}
        self.board.set_own(epoch=self.epoch, round=0, stable=False, more=False, role=-1, done=False, **start)
        if self.oracle is not None:            # the optimal baseline: told, not agreed
            pl, roles = self.oracle(self.epoch)
            self._set_placement(pl, 0)
            self.report("placement", cx=pl[0], cy=pl[1], qx=pl[2], qy=pl[3], rounds=0, adopted=False, planner=True)
            role = roles.get(self.id)
            self._set_role(role, "planner")

    def _round_values(self, now: float) -> list[float]:
        sx, sy = self.snapshot  # type: ignore[misc]
        if self.choosing:          # (with the team view a robot chooses alone: _finalize)
            known = {j: (p.x, p.y) for j in self._live_nbrs(now)
                     if (p := self.peers.get(j)) is not None and p.epoch == self.epoch}
            known[self.id] = (sx, sy)
            return placement.candidate_shares(self.id, known, self.template, self.centre,  # type: ignore[arg-type]
                                              self.q, self.cfg.candidates)
        if self.cfg.method == "moments":
            return placement.moments_input(sx, sy)
        if self.round == 0:
            return [sx, sy]
        return placement.power_input(sx, sy, self.centre[0], self.centre[1], self.q)  # type: ignore[index]

    def _team_view(self) -> dict[int, tuple[float, float]] | None:
        """With ``view = "team"``: where every robot on the board stood when it began
        agreeing on this formation (mine included), else None.  The robots stand still
        while they agree, far longer than the board takes to cross the team, so every
        robot's Hungarian sees the same robots at the same places, and they claim the
        roles of one optimal assignment without a conflict; a robot missing from a view
        (its line late) is what negotiation and trading are still there for."""
        if self.cfg.view != "team" or self.snapshot is None:
            return None
        ep = self.epoch
        known = {e.robot: (e.start[1], e.start[2]) for e in self.board.live()
                 if e.start is not None and e.start[0] == ep}
        known[self.id] = self.snapshot
        # in id order: robots with the same view then sum the moments in the same order and
        # place the formation on the same floats (and the memoised fit is asked once)
        return dict(sorted(known.items()))

    def _start_round(self, now: float) -> None:
        self.cons = RatioConsensus(self._round_values(now))
        self.out_sums = {}          # the last round's sums must not go out labelled with this one
        self.heard_round = set()
        for j, (v, w) in sorted(self.stash.items()):
            if self.cons.receive(j, v, w):
                self.heard_round.add(j)
        self.stash = {}
        self.mark_est, self.mark_ticks, self.stable_est = None, 0, None
        self.board.set_own(round=self.round, stable=False, more=False)

    def _settled_delta(self, a: list[float], b: list[float]) -> float:
        """How far apart two estimates of this round are, in the round's own units
        (metres for the centroid, radians for a power-iteration direction)."""
        if self.choosing:
            return max(abs(x - y) for x, y in zip(a, b)) / EPS_COST
        if self.cfg.method == "moments" or self.round == 0:
            return max(abs(x - y) for x, y in zip(a, b)) / (EPS_POS if self.round == 0 else EPS_POS * 0.1)
        qa = placement.power_step(a, self.q)
        qb = placement.power_step(b, self.q)
        rel = abs(math.hypot(*a) - math.hypot(*b)) / max(math.hypot(*a), 1e-12)
        return max(placement.angle_between_lines(qa, qb) / EPS_DIR, rel / 1e-4)

    def _agree_tick(self, now: float) -> None:
        if self.cfg.method == "gather":
            self._gather_tick(now)
            return
        if self.cons is None:
            self._start_round(now)
        assert self.cons is not None
        nbrs = self._live_nbrs(now)
        self.out_sums = self.cons.step(nbrs)
        est = self.cons.estimate
        # neighbours already past this round no longer send its sums
        waiting = [j for j in nbrs if j not in self.heard_round and not self._past_round(j)]
        if self.stable_est is None:
            if self.mark_est is None:
                self.mark_est, self.mark_ticks = est, 0
                self.heard_round = set()
            else:
                self.mark_ticks += 1
                if self.mark_ticks >= SETTLE_TICKS and not waiting:
                    if self._settled_delta(est, self.mark_est) < 1.0:
                        self.stable_est = est
                        self.board.set_own(stable=True, more=self._want_more(est))
                    else:
                        self.mark_est, self.mark_ticks = est, 0
                        self.heard_round = set()
        elif self._settled_delta(est, self.stable_est) > 5.0:
            self.stable_est, self.mark_est = None, None        # withdraw: something arrived late
            self.board.set_own(stable=False, more=False)
        if self.stable_est is not None and (self.board.all_settled(self.epoch, self.round) or self._team_moved_on()) \
                and self.board.quorum():
            self._end_round(now)

    def _gather_tick(self, now: float) -> None:
        """``method = "gather"`` (with the team view): no consensus.  Every robot's start is
        on its board line; my line says "settled" once the line of every radio neighbour
        has come with its start, and once every robot I know of has said so, every robot
        of a connected team is on my board (the argument of agents/board.py) and I place
        the formation from the starts themselves: their centroid and the axis of their
        second moments — the values the consensus rounds converge to — then, with
        ``candidates``, the cheapest turn, fitted (agents/placement.py, fit_candidates)."""
        board, ep = self.board, self.epoch
        if not board.own.stable and all((e := board.entries.get(j)) is not None and e.start is not None
                                        and e.start[0] == ep for j in self._live_nbrs(now)):
            board.set_own(stable=True, more=False)
        if board.own.stable and (board.all_settled(ep, 0) or self._team_moved_on()) and board.quorum():
            view = self._team_view()
            assert view is not None
            moments = [sum(col) / len(view) for col in zip(*(placement.moments_input(x, y) for x, y in view.values()))]
            self._finalize(*placement.axis_from_moments(moments), now)

    def _past_round(self, j: int) -> bool:
        e = self.board.entries.get(j)
        return e is not None and (e.epoch > self.epoch or (e.epoch == self.epoch and e.round > self.round))

    def _team_moved_on(self) -> bool:
        return self.board.ahead(self.epoch, self.round)

    def _want_more(self, est: list[float]) -> bool:
        """Another power iteration?  The power method contracts the angle error by about
        r = lambda2 / lambda1 per iteration; with r estimated from the last two steps the
        error left is about step * r / (1 - r).  Iterate until that is under tolerance."""
        if self.cfg.method == "moments" or self.choosing:
            return False
        if self.round == 0:
            return True
        step = placement.angle_between_lines(placement.power_step(est, self.q), self.q)
        prev = self.last_step
        self.last_step = step
        if self.round >= self.cfg.max_iterations:
            return False
        if prev is None or prev <= 0.0:
            return step > self.cfg.angle_tolerance
        r = min(step / prev, 0.999)
        return step * r / (1.0 - r) > self.cfg.angle_tolerance

    def _end_round(self, now: float) -> None:
        est = self.cons.estimate  # type: ignore[union-attr]
        if self.choosing:
            surplus = len(self.template) < len(self.board.entries)      # the robots known, hop by hop
            k, centre, axis, _ = placement.choose_candidate(est, self.centre, self.q,  # type: ignore[arg-type]
                                                            self.cfg.candidates, surplus)
            self._finalize(centre, axis, now, candidate=k)
            return
        if self.cfg.method == "moments":
            centre, axis = placement.axis_from_moments(est)
            self._finalize(centre, axis, now)
            return
        if self.round == 0:
            self.centre = (est[0], est[1])
            self.q = placement.Q0
            self.round = 1
            self._start_round(now)
            return
        q_new = placement.power_step(est, self.q)
        choosing = self.cfg.candidates > 0 and self.board.ahead(self.epoch, CHOOSE - 1)
        if self.board.wants_more(self.epoch, self.round) and not choosing:
            self.q = q_new
            self.round += 1
            self._start_round(now)
        else:
            self._finalize(self.centre, q_new, now)  # type: ignore[arg-type]

    def _finalize(self, centre: tuple[float, float], axis: tuple[float, float], now: float,
                  candidate: int | None = None) -> None:
        if self.cfg.candidates > 0 and candidate is None:
            # the axis and centroid are agreed: choose among its turns — alone with the whole
            # team in view, else by one more consensus round
            self.centre, self.q = centre, placement.canonical(*axis)
            self.agreed = (centre[0], centre[1], self.q[0], self.q[1])
            team = self._team_view()
            if team is not None:
                k, centre, axis, _ = placement.fit_candidates(team, self.template, centre, self.q,
                                                              self.cfg.candidates)
                self.iterations = self.round
                self._finalize(centre, axis, now, candidate=k)
                return
            self.choosing = True
            self.iterations = self.round
            self.round = CHOOSE
            self._start_round(now)
            return
        ax, ay = placement.canonical(*axis) if candidate is None else axis
        extra: dict[str, int | float | str | bool | None] = {}
        if candidate is not None:      # what the consensus agreed, before the choice
            extra = {"candidate": candidate, "centroid_x": self.agreed[0], "centroid_y": self.agreed[1],
                     "axis_x": self.agreed[2], "axis_y": self.agreed[3]}
        self.report("placement", cx=centre[0], cy=centre[1], qx=ax, qy=ay, adopted=False,
                    rounds=self.iterations if candidate is not None else self.round, **extra)
        self._set_placement((centre[0], centre[1], ax, ay), self.id)

    def _adopt(self, pl: tuple[float, float, float, float], origin: int, now: float) -> None:
        first = self.placement is None
        self._set_placement(pl, origin)
        if first:
            self.report("placement", cx=pl[0], cy=pl[1], qx=pl[2], qy=pl[3], rounds=self.round, adopted=True)

    def _set_placement(self, pl: tuple[float, float, float, float], origin: int) -> None:
        self.placement, self.origin = pl, origin
        self.targets = placement.place(self.template, (pl[0], pl[1]), (pl[2], pl[3]))
        if self.phase == AGREE:
            self.phase = MOVE
            self.cons, self.out_sums, self.stash = None, {}, {}

    # -- move: roles (Section III, Algorithm 1) and driving (Section IV-B) --
    def _same_epoch_peers(self, now: float) -> dict[int, Peer]:
        """Live neighbours heard lately on my formation, in the order first heard (eq. 11
        sums their estimates in this order).  Looked up from the neighbours, not by a pass
        over every robot ever heard."""
        peers, epoch, timeout = self.peers, self.epoch, self.cfg.peer_timeout
        got = [j for j in self._live_nbrs(now)
               if (p := peers.get(j)) is not None and p.epoch == epoch and now - p.heard <= timeout]
        got.sort(key=self.peers.rank.__getitem__)
        return {j: peers[j] for j in got}

    def _set_role(self, role: int | None, reason: str, **extra: int | float | str | bool | None) -> None:
        if role == self.role and self.assigned:
            return
        self.role = role
        self.assigned = True
        self.arrived = False
        self.pending.clear()
        # a done robot keeps its role (Algorithm 1 here), so this only happens to a
        # surplus robot taking over the role of a robot that is gone: it is not done
        if self.done:
            self.done = False
            self.report("undone", role=role)
        self.board.set_own(role=-1 if role is None else role, done=False)
        self.report("role", role=role, reason=reason, **extra)

    def _dist_to_role(self) -> float:
        if self.role is None or self.pose is None:
            return math.inf
        tx, ty = self.targets[self.role]
        return math.hypot(tx - self.pose[0], ty - self.pose[1])

    def _move_tick(self, now: float, peers: dict[int, Peer]) -> None:
        pos = (self.pose[0], self.pose[1])  # type: ignore[index]
        m_roles = len(self.targets)
        rule = self.cfg.rule
        if rule == "nearest":
            self._nearest_rule(pos)
        elif rule == "optimal":
            pass                                   # the planner's roles stand
        elif not self.assigned:
            if self.moving_since is None:
                self.moving_since = now
            if self.cfg.view == "team" and not self.board.all_settled(self.epoch, 0) \
                    and now - self.moving_since < TEAM_GRACE:
                return      # the placement came before every start reached me: wait for them
            team = self._team_view()
            known = team if team is not None else {j: (p.x, p.y) for j, p in peers.items()}
            if team is None:
                known[self.id] = pos
            role = assignment.local_hungarian(self.id, known, self.targets)
            if role is not None:
                self._set_role(role, "hungarian")
            elif team is not None:
                self._set_role(None, "surplus")       # left out of the team's assignment
                self.surplus_since = now
            else:
                self._set_role(assignment.nearest(pos, self.targets), "nearest")
        self._watch_my_point(now)
        if self.role is not None:
            body = self._body_roles().get(self.role)
            if body is not None:                   # a dead robot's body stands on my point
                self._lose(self.role, body)
        if self.role is None and rule == "negotiate" and now - self.surplus_since >= TEAM_GRACE \
                and self.board.quorum():          # (a minority cut off decides nothing)
            free = assignment.available(m_roles, self._claims(), self.id)
            if free:
                self._set_role(assignment.nearest(pos, self.targets, free), "available")
        if rule == "negotiate":
            self._negotiate(now, peers)
            self._offer_trade(now, peers)
        if self.role is None:
            self.goal = control.surplus_goal(pos[0], pos[1], self.targets, (self.placement[0], self.placement[1]),
                                             self.cfg.clearance, self._keep_radius(),
                                             standing=self._standing(now), room=2.0 * self.cfg.diameter)
        self._check_done(now, pos, peers)

    def _nearest_rule(self, pos: tuple[float, float]) -> None:
        """The naive baseline: head for the nearest point that no lower id claims (the
        board's claims, hop by hop); none left: surplus.  No negotiation."""
        lower = {r for j, r in self._claims().items() if j < self.id and r >= 0}
        if self.assigned and self.role is not None and self.role not in lower:
            return                                 # nobody with priority wants my point
        free = [k for k in range(len(self.targets)) if k not in lower]
        role = assignment.nearest(pos, self.targets, free) if free else None
        if not self.assigned or role != self.role:
            self._set_role(role, "nearest-free")

    def _claims(self) -> dict[int, int]:
        """robot -> role it holds on this formation: the board's live claims, and the roles
        of robots presumed dead whose body stands at (or next to) their point — the body
        fills the place, and nobody could get there anyway."""
        trusted = not self.board.stale_robots() or self._absence_trusted(self._now())
        claims = self.board.claims(self.epoch, stale_too=not trusted)
        bodies = self._body_roles(trusted)
        if bodies:
            taken = set(claims.values())
            for role in bodies:
                if role not in taken:
                    claims[BODY - role] = role      # one pseudo-claimant per blocked point
        return claims

    def _body_roles(self, trusted: bool | None = None) -> dict[int, int]:
        """role -> presumed-dead robot whose body stands within reach of that role's point
        (any formation: a body stays where it died).  Presumed dead: known gone, or — when
        absence can be judged (``_absence_trusted``) — its line stale."""
        if not self.targets:
            return {}
        reach = self.cfg.tolerance + self.cfg.diameter
        out: dict[int, int] = {}
        peers = self.peers
        silent = self.board.not_live(peers.keys()) - {self.id}          # (usually none)
        if not silent and not self.ghosts:
            return out
        stale = self.board.stale_robots() & silent
        if stale and not (self._absence_trusted(self._now()) if trusted is None else trusted):
            silent -= stale
        for j in sorted(silent):
            p = peers[j]
            for k, (tx, ty) in enumerate(self.targets):
                if k not in out and math.hypot(p.x - tx, p.y - ty) <= reach:
                    out[k] = j
        for gx, gy in self.ghosts:
            for k, (tx, ty) in enumerate(self.targets):
                if k not in out and math.hypot(gx - tx, gy - ty) <= reach:
                    out[k] = UNHEARD
        return out

    def _watch_my_point(self, now: float) -> None:
        """The proximity sensor sees robots the radio does not: one that died before I came
        into its range never told me where it lies.  A robot sensed within reach of my
        point that no robot heard lately accounts for, standing there for ``stale_after``
        s, is a body — remembered in ``ghosts`` (a body does not move), and the point is
        blocked (``_body_roles``): without it I would drive at the point for ever, kept
        off it by the body (seen with 21 robots, one dead since 12 s).  A body I would
        sense if it were there but do not (a robot restarted, and drove off) is forgotten."""
        if self.ghosts and self.pose is not None:
            x, y, d = self.pose[0], self.pose[1], self.cfg.diameter
            near = 0.9 * self.cfg.proximity
            self.ghosts = [(gx, gy) for gx, gy in self.ghosts if math.hypot(gx - x, gy - y) >= near
                           or any(math.hypot(gx - qx, gy - qy) < d for qx, qy in self.nearby)]
        if self.role is None or self.done or not self.nearby:
            self._unexplained = []
            return
        cfg = self.cfg
        tx, ty = self.targets[self.role]
        reach = cfg.tolerance + cfg.diameter
        seen = [q for q in self.nearby if math.hypot(q[0] - tx, q[1] - ty) <= reach]
        if not seen:
            self._unexplained = []
            return
        heard = [where(p, now) for p in self.peers.values() if now - p.heard <= cfg.peer_timeout]
        match = 0.5 * cfg.diameter     # two robots are a diameter apart at least: nearer is the same one
        still: list[tuple[float, float, float]] = []
        for qx, qy in seen:
            if any(math.hypot(x - qx, y - qy) < match for x, y in heard):
                continue                      # a robot I hear is there
            since = next((t for x, y, t in self._unexplained if math.hypot(x - qx, y - qy) < 0.5 * cfg.diameter), now)
            if now - since < cfg.stale_after:
                still.append((qx, qy, since))
            elif all(math.hypot(x - qx, y - qy) >= cfg.diameter for x, y in self.ghosts):
                self.ghosts.append((qx, qy))
                self.report("body_sensed", x=round(qx, 4), y=round(qy, 4), role=self.role)
        self._unexplained = still

    def _absence_trusted(self, now: float) -> bool:
        """May a stale line mean its robot is gone — its claim void, its body in the way?
        Not when I am the one cut off: having heard no robot for SILENT_AFTER s, every
        line on my board ages for the same reason, me (a robot left over that strayed out
        of range took a point another robot was driving to, and the team completed with
        the role held twice); nor without a majority, as for every decision a partition
        could split (agents/board.py, quorum)."""
        if not self.board.quorum():
            return False
        return any(now - p.heard < SILENT_AFTER for p in self.peers.values())

    def _keep_radius(self) -> float:
        cx, cy = self.placement[0], self.placement[1]  # type: ignore[index]
        spread = max(math.hypot(tx - cx, ty - cy) for tx, ty in self.targets)
        return spread + self.cfg.clearance

    def _negotiate(self, now: float, peers: dict[int, Peer]) -> None:
        if self.role is None:
            return
        entries = self.board.entries
        traded = self.traded
        nbr_claims = {j: e.role for j in peers
                      if (e := entries.get(j)) is not None and e.epoch == self.epoch and e.role >= 0
                      and now - traded.get(j, -math.inf) >= TRADE_GRACE}
        queue = assignment.conflict_queue(self.id, self.role, nbr_claims)
        # a request whose conflict is gone is settled, whether or not its verdict arrived
        for k in [k for k in self.pending if k not in queue]:
            del self.pending[k]
        for k in queue:
            if k > self.id:
                continue      # the higher index starts the negotiation (Section III)
            sent = self.pending.get(k)
            if sent is not None and now - sent[1] < NEGOTIATE_RETRY:
                continue
            self.nonce += 1
            self.pending[k] = (self.nonce, now)
            self.bus.publish(self._r2r_key, m.encode(m.Negotiate(
                self.id, self.team, self.epoch, k, self.role, self._dist_to_role(), self.done, self.nonce)))

    def _on_negotiate(self, msg: m.Negotiate, now: float) -> None:
        if msg.to != self.id or msg.epoch != self.epoch or self.phase != MOVE:
            return
        role = self.role
        if role != msg.role:
            winner = -1
        elif assignment.wins(self._dist_to_role(), self.done, self.id, msg.d, msg.done, msg.sender):
            winner = self.id
        else:
            winner = msg.sender
        self.bus.publish(self._r2r_key, m.encode(m.Verdict(
            self.id, self.team, self.epoch, msg.sender, msg.role, winner, msg.nonce)))
        if winner >= 0:
            self.report("negotiation", role=msg.role, asked_by=msg.sender, winner=winner,
                        d_self=self._dist_to_role(), d_other=msg.d)
        if winner == msg.sender:
            self._lose(msg.role, msg.sender)

    def _point(self, role: int | None) -> tuple[float, float] | None:
        return None if role is None else self.targets[role]

    def _offer_trade(self, now: float, peers: dict[int, Peer]) -> None:
        """Offer the neighbour with whom a trade of roles saves most (see
        agents/assignment.py, trading roles) to trade; one offer at a time, none while a
        negotiation is open or once done (a done robot keeps its role).  Between two
        robots holding roles the higher id offers; a robot without a role offers any
        neighbour holding one (who never offers it: only a holder is offered to) — so two
        offers never cross, and a surplus robot nearer a point than its holder takes it
        whatever their ids (with M < N, who is left out is otherwise down to the order
        in which conflicts were settled)."""
        if self.done or self.pending or (self.offer is not None and now - self.offer[4] < NEGOTIATE_RETRY):
            return
        self.offer = None
        pos = (self.pose[0], self.pose[1])  # type: ignore[index]
        mine = self._point(self.role)
        entries, n = self.board.entries, len(self.targets)
        best: tuple[float, int, int, float] | None = None
        blocked: dict[int, int] | None = None        # points a body stands on: not worth taking
        for j, p in peers.items():
            e = entries.get(j)
            if (j > self.id and self.role is not None) or e is None or e.epoch != self.epoch or e.done \
                    or not 0 <= e.role < n or e.role == self.role:
                continue
            share = assignment.swap_gain(pos, mine, self.targets[e.role])
            gain = share + assignment.swap_gain((p.x, p.y), self.targets[e.role], mine)
            if gain > assignment.SWAP_MARGIN and (best is None or gain > best[0]):
                if blocked is None:
                    blocked = self._body_roles()
                if e.role not in blocked:
                    best = (gain, j, e.role, share)
        if best is None:
            return
        _, j, yours, share = best
        self.nonce += 1
        self.offer = (j, self.role, yours, self.nonce, now)
        self.bus.publish(self._r2r_key, m.encode(m.Swap(
            self.id, self.team, self.epoch, j, -1 if self.role is None else self.role, yours, share, self.nonce)))

    def _on_swap(self, msg: m.Swap, now: float) -> None:
        """A trade offer: made when I still hold ``yours``, am free (not done, nothing
        open) and, with my own share from where I stand, it saves enough."""
        if msg.to != self.id or msg.epoch != self.epoch or self.phase != MOVE:
            return
        n = len(self.targets)
        mine = None if msg.mine < 0 else msg.mine
        ok = (self.role == msg.yours and (mine is None or mine < n) and not self.done and not self.pending
              and (self.offer is None or now - self.offer[4] >= NEGOTIATE_RETRY))
        if ok:
            pos = (self.pose[0], self.pose[1])  # type: ignore[index]
            ok = msg.gain + assignment.swap_gain(pos, self.targets[msg.yours], self._point(mine)) \
                > assignment.SWAP_MARGIN and (mine is None or mine not in self._body_roles())
        self.bus.publish(self._r2r_key, m.encode(m.Verdict(
            self.id, self.team, self.epoch, msg.sender, msg.yours, msg.sender if ok else -1, msg.nonce)))
        if ok:
            self.traded[msg.sender] = now
            self._set_role(mine, "traded", to=msg.sender, gave=msg.yours)

    def _on_verdict(self, msg: m.Verdict, now: float) -> None:
        if msg.to != self.id or msg.epoch != self.epoch:
            return
        offer = self.offer
        if offer is not None and msg.nonce == offer[3] and msg.sender == offer[0]:
            self.offer = None
            if msg.winner == self.id and self.role == offer[1]:
                self.traded[msg.sender] = now
                self._set_role(offer[2], "traded", to=msg.sender, gave=offer[1])
            return
        sent = self.pending.get(msg.sender)
        if sent is not None and sent[0] == msg.nonce:
            del self.pending[msg.sender]
        if msg.role == self.role and msg.winner == msg.sender:
            self._lose(msg.role, msg.sender)

    def _lose(self, role: int, to: int) -> None:
        pos = (self.pose[0], self.pose[1])  # type: ignore[index]
        claims = self._claims()
        claims[to] = role
        free = assignment.available(len(self.targets), claims, self.id, exclude=role)
        new = assignment.nearest(pos, self.targets, free) if free else None
        self._set_role(new, "lost", to=to, lost=role)

    def _check_done(self, now: float, pos: tuple[float, float], peers: dict[int, Peer]) -> None:
        if self.done:
            return
        if self.role is not None:
            if self._dist_to_role() > self.cfg.tolerance or self.pending:
                return
            entries = self.board.entries
            if any(e.role == self.role and e.epoch == self.epoch for j in peers if (e := entries.get(j)) is not None):
                return
        else:
            claims = self._claims()
            if len(set(claims.values())) < len(self.targets):
                return
            near = min(math.hypot(tx - pos[0], ty - pos[1]) for tx, ty in self.targets)
            if near < 0.9 * self.cfg.clearance:
                return
        self.done = True
        self.board.set_own(done=True)
        self.report("done", role=self.role, d=self._dist_to_role() if self.role is not None else None)

    # -- task sequencing (Section IV-C: eq. 11 and the switch, agents/actor.py) --
    def _finish(self, now: float) -> None:
        # the last formation is complete: hold the place, keep telling neighbours
        hold = self._current_goal()
        self.epoch = self.n_formations
        self.phase = FINISHED
        self.goal, self.role, self.targets = hold, None, []
        self.board.set_own(epoch=self.epoch, round=0, stable=False, more=False, role=-1, done=True)

    def _next_formation(self, to: int, now: float, at: float | None) -> None:
        self.epoch = to
        self._reset_epoch()
        self._begin_agree(now)
