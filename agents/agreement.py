"""Agreeing where one formation goes (Section IV-A): no bus, no clock.

Consensus rounds (agents/consensus.py: ratio consensus, exact under loss) on the team's
averages: round 0 the centroid; then, with ``method = "power"``, power iterations on the
axis (eqs. 7-8, agents/placement.py), as many as the board's flags say; with
``"moments"`` the second moments at once.  A robot that dies mid-agreement takes no mass
with it (agents/consensus.py), and the power iterations carry every robot's offset from
round 0's centroid, so the survivors' centroid and axis come out of the last one.  With
``candidates`` one more round (number CHOOSE) averages every robot's share of the cost of
K turns of the agreed axis and picks the cheapest.  With the team view (``view =
"team"``) every robot's start travels on the board: the candidates are then fitted alone,
and ``method = "gather"`` needs no consensus at all — the placement comes from the starts
themselves once every robot is known.

A round ends when my estimate has settled (SETTLE_TICKS ticks with word from every radio
neighbour, within the round's EPS) and the board says every robot known has settled it
too — or has moved on — and I count a majority (agents/board.py).  My board line carries
the round, "settled" and "wants another iteration".

``Agreement.tick`` takes the radio neighbours worth sending mass to and the neighbour
table, steps the round and returns the placement once it is agreed (a ``Placed``: the
actor reports and applies it); ``hear`` takes a neighbour's running sums; ``out_sums``
are the sums my next broadcast carries.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import NamedTuple

from formation.agents import placement, starts
from formation.agents.board import Board
from formation.agents.config import RobotConfig
from formation.agents.consensus import RatioConsensus
from formation.agents.team import SEQ_BITS, Peer
from formation.transport import messages as m

SETTLE_TICKS = 3            # consensus: ticks (with word from every neighbour) an estimate must hold
EPS_POS = 2e-5              # m: centroid settled
EPS_DIR = 2e-5              # rad: power-iteration direction settled
EPS_COST = 1e-5             # m^2 (and m): candidate shares settled
CHOOSE = 4096               # the candidates round's number: past any power iteration, so a
                            # robot still iterating sees the team has moved on to choosing

Sums = dict[int, tuple[list[float], float]]        # receiver -> running sums (values, weight)


def pack(out: Sums) -> m.Mass | None:
    """The running sums ``out`` as one broadcast carries them: the sums most links share
    (every link used since the round began: the same additions in the same order, so the
    same floats), the receivers, and the links with sums of their own."""
    if not out:
        return None
    groups: dict[tuple[float, ...], list[int]] = {}
    for j, (v, w) in out.items():
        groups.setdefault((*v, w), []).append(j)
    common = max(groups.items(), key=lambda kv: (len(kv[1]), -min(kv[1])))[0]
    off = [m.Sums(j, v, w) for j, (v, w) in out.items() if (*v, w) != common]
    return m.Mass(list(common[:-1]), common[-1], sorted(out), off)


def unpack(mass: m.Mass, me: int) -> tuple[list[float], float] | None:
    """My running sums in a neighbour's ``mass`` (None: I am not one of its receivers)."""
    for sm in mass.off:
        if sm.to == me:
            return sm.values, sm.weight
    if me in mass.to:
        return mass.values, mass.weight
    return None


class Placed(NamedTuple):
    """An agreed placement (centroid, axis) and what the trace says of it."""

    placement: tuple[float, float, float, float]
    report: dict[str, int | float | str | bool | None]


class Agreement:
    """The consensus on formation ``epoch``'s placement, from where I stood (``snapshot``)
    when I began agreeing on it."""

    def __init__(self, me: int, epoch: int, cfg: RobotConfig, template: list[list[float]],
                 snapshot: tuple[float, float], board: Board) -> None:
        self.me, self.epoch, self.cfg, self.template, self.board = me, epoch, cfg, template, board
        self.snapshot = snapshot
        self.round = 0
        self.cons: RatioConsensus | None = None
        self.stash: Sums = {}                   # sums that came before their round
        self.out_sums: Sums = {}
        self.heard_round: set[int] = set()
        self.mark_est: list[float] | None = None
        self.mark_ticks = 0
        self.stable_est: list[float] | None = None
        self.centre: tuple[float, float] = snapshot       # the agreed centroid once round 0 ends
                                                          # (read only from then on)
        self.q: tuple[float, float] = placement.Q0
        self.choosing = False         # the candidates round (after the axis is agreed)
        self.iterations = 0           # power iterations before it
        self.agreed: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 0.0)   # centroid and axis
        self.last_step: float | None = None
        self.incarnations: dict[int, int] = {}    # robot -> the process its sums came from
        self.late = False             # the team's rounds went on without me: I place nothing myself
        self.relay = False            # ... nor did I agree its centroid: I pass mass on, hold none

    # ------------------------------------------------------------------ inputs
    def hear(self, sender: int, rnd: int, mass: m.Mass | None, incarnation: int = 0) -> None:
        """A neighbour's running sums of its round ``rnd``: mine now, or the next round's
        (kept until I start it)."""
        self._process(sender, incarnation)
        mine = unpack(mass, self.me) if mass is not None else None
        if mine is None:
            return
        cons = self.cons
        if rnd == self.round and cons is not None:
            if cons.receive(sender, *mine):
                self.heard_round.add(sender)
        elif rnd == self.round + 1 or (rnd == self.round and cons is None):
            self.stash[sender] = mine

    def _process(self, j: int, incarnation: int) -> None:
        """Robot ``j``'s sums come from process ``incarnation``: a new one (a restart) holds
        none of its old one's mass, so our link starts afresh (agents/consensus.py)."""
        was = self.incarnations.get(j)
        if was != incarnation:
            self.incarnations[j] = incarnation
            if was is not None:
                self.stash.pop(j, None)
                if self.cons is not None:
                    self.cons.forget(j)

    def end(self) -> None:
        """The placement is known: nothing more to send or keep."""
        self.cons, self.out_sums, self.stash = None, {}, {}

    def team_view(self) -> dict[int, tuple[float, float]] | None:
        """With ``view = "team"``: where every robot on the board stood when it began
        agreeing on this formation (mine included), else None.  The robots stand still
        while they agree, far longer than the board takes to cross the team, so every
        robot's Hungarian sees the same robots at the same places, and they claim the
        roles of one optimal assignment without a conflict; a robot missing from a view
        (its line late) is what negotiation and trading are still there for."""
        if self.cfg.view != "team":
            return None
        return starts.view(self.board, self.epoch, self.me, self.snapshot)

    # ------------------------------------------------------------------ the rounds
    def tick(self, nbrs: list[int], peers: Mapping[int, Peer]) -> Placed | None:
        """One consensus step towards ``nbrs`` (the radio neighbours worth sending mass
        to); the placement once it is agreed."""
        if self.cfg.method == "gather":
            return self._gather(nbrs, peers)
        for j in nbrs:
            if (p := peers.get(j)) is not None:
                self._process(j, p.seq >> SEQ_BITS)
        past = [j for j in nbrs if self._past(j)]
        if past and (ahead := self._left_behind(past)) is not None:
            self._join(ahead)
            past = [j for j in nbrs if self._past(j)]
        if self.cons is None:
            self._start_round(nbrs, peers)
        cons = self.cons
        assert cons is not None
        # A neighbour past my round (a later round or formation) has finished with this
        # round's sums and took what is on our link with it: the link is held, neither fed
        # nor taken back.  Fed on, my mass would sit unread: a part of the team left behind
        # (a partition healed mid-agreement, a stall) would drain its mass into the part
        # ahead step after step, until its sums stop growing in floating point, no
        # neighbour's sum counts as news, and it never settles the round.  (A neighbour not
        # yet in my round is fed: it keeps the sums until it begins the round, ``hear``.)
        out = [j for j in nbrs if j not in past] if past else nbrs
        self.out_sums = cons.step(out, past)
        est = cons.estimate
        # neighbours already past this round no longer send its sums
        waiting = [j for j in nbrs if j not in self.heard_round and j not in past]
        board = self.board
        if self.stable_est is None:
            if self.mark_est is None:
                self.mark_est, self.mark_ticks = est, 0
                self.heard_round = set()
            else:
                self.mark_ticks += 1
                if self.mark_ticks >= SETTLE_TICKS and not waiting:
                    if self._settled_delta(est, self.mark_est) < 1.0:
                        self.stable_est = est
                        board.set_own(stable=True, more=self._want_more(est))
                    else:
                        self.mark_est, self.mark_ticks = est, 0
                        self.heard_round = set()
        elif self._settled_delta(est, self.stable_est) > 5.0:
            self.stable_est, self.mark_est = None, None        # withdraw: something arrived late
            board.set_own(stable=False, more=False)
        if self.stable_est is not None and (board.all_settled(self.epoch, self.round) or self._team_moved_on()) \
                and board.quorum():
            return self._end_round(est, nbrs, peers)
        return None

    def _gather(self, nbrs: list[int], peers: Mapping[int, Peer]) -> Placed | None:
        """``method = "gather"`` (with the team view): no consensus.  Every robot's start is
        on its board line; my line says "settled" once the line of every radio neighbour
        has come with its start, and once every robot I know of has said so, every robot
        of a connected team is on my board (agents/starts.py) and I place
        the formation from the starts themselves: their centroid and the axis of their
        second moments — the values the consensus rounds converge to — then, with
        ``candidates``, the cheapest turn, fitted (agents/placement.py, fit_candidates)."""
        board, ep = self.board, self.epoch
        starts.settle(board, ep, nbrs)
        if starts.agreed(board, ep, self._team_moved_on()):
            view = self.team_view()
            assert view is not None          # (the scenario's check: gather needs the team view)
            moments = [sum(col) / len(view) for col in zip(*(placement.moments_input(x, y) for x, y in view.values()))]
            return self._finalize(*placement.axis_from_moments(moments), nbrs, peers)
        return None

    def _left_behind(self, past: list[int]) -> int | None:
        """The round my neighbours are in, if the team went on without me: a neighbour on
        my formation past my round (of ``past``, the neighbours past it) whose sums never
        reached me in it — our link was cut (a partition) or I began agreeing after the
        team had (a restart, a robot that followed the team late).  My estimate of this
        round is then my part's, not the team's; None while my round is the team's."""
        recv = self.cons.recv if self.cons is not None else {}
        entries = self.board.entries
        ahead = [entries[j].round for j in past if entries[j].epoch == self.epoch and j not in recv]
        return max(ahead) if ahead else None

    def _join(self, rnd: int) -> None:
        """Join the team's round ``rnd``; from now on I place nothing myself but adopt the
        team's placement (agents/robot.py).  Past round 0 the centroid I hold is the team's,
        and I take part with my mass (my own values of round ``rnd``: my offset from that
        centroid exact, my axis a few iterations old), so the placement is still every
        robot's.  Left behind in round 0 (a restart, a robot that followed the team late) or
        in the candidates' round, with no agreed centroid or axis of my own, I join as a
        relay: no mass, my neighbours' sums passed on, and the placement is that of the
        robots whose rounds they were (as after a death).  A part left behind that went on
        with its own rounds would bring its own estimate of the rounds it missed (its own
        centroid, its own axis) into the team's."""
        if rnd != self.round + 1:
            self.stash = {}                  # (kept for the round after mine: not this one)
        self.late = True
        self.relay = self.relay or self.round == 0 or rnd == CHOOSE
        self.last_step = None                # (my last step is of a round the team did without me)
        self.round = rnd
        self.choosing = rnd == CHOOSE
        self.cons = None

    def _round_values(self, nbrs: list[int], peers: Mapping[int, Peer]) -> list[float]:
        sx, sy = self.snapshot
        if self.choosing:          # (with the team view a robot chooses alone: _finalize)
            known = {j: (p.x, p.y) for j in nbrs if (p := peers.get(j)) is not None and p.epoch == self.epoch}
            known[self.me] = (sx, sy)
            return placement.candidate_shares(self.me, known, self.template, self.centre, self.q,
                                              self.cfg.candidates)
        if self.cfg.method == "moments" or (self.round == 0 and self._warm()):
            return placement.moments_input(sx, sy)
        if self.round == 0:
            return [sx, sy]
        # eq. 8's term, and my offset from the agreed centroid: its average is how far the
        # centroid of the robots still here lies from the one agreed (nothing, unless a
        # robot died since, its mass taken back: agents/consensus.py), so a death during
        # the power iterations corrects the centroid and the axis (``_axis_part``) too
        cx, cy = self.centre
        return [*placement.power_input(sx, sy, cx, cy, self.q), sx - cx, sy - cy]

    def _warm(self) -> bool:
        """Does the power method start from the axis of the second moments (agreed in round
        0 with the centroid)?  Else from Q0, the same vector on every robot."""
        return self.cfg.method == "power" and self.cfg.power_start == "moments"

    def _start_round(self, nbrs: list[int], peers: Mapping[int, Peer]) -> None:
        values = self._round_values(nbrs, peers)
        self.cons = cons = RatioConsensus([0.0] * len(values), 0.0) if self.relay else RatioConsensus(values)
        self.out_sums = {}          # the last round's sums must not go out labelled with this one
        self.heard_round = set()
        for j, (v, w) in sorted(self.stash.items()):
            if cons.receive(j, v, w):
                self.heard_round.add(j)
        self.stash = {}
        self.mark_est, self.mark_ticks, self.stable_est = None, 0, None
        self.board.set_own(round=self.round, stable=False, more=False)

    def _settled_delta(self, a: list[float], b: list[float]) -> float:
        """How far apart two estimates of this round are, in the round's own units
        (metres for the centroid, radians for a power-iteration direction)."""
        if self.choosing:
            return max(abs(x - y) for x, y in zip(a, b)) / EPS_COST
        if self.round == 0:        # the centroid: with the power method, q(0)'s moments need no more
            k = len(a) if self.cfg.method == "moments" else 2
            return max(abs(x - y) for x, y in zip(a[:k], b[:k])) / EPS_POS
        drift = max(abs(a[2] - b[2]), abs(a[3] - b[3])) / EPS_POS
        a, b = self._axis_part(a), self._axis_part(b)
        qa = placement.power_step(a, self.q)
        qb = placement.power_step(b, self.q)
        rel = abs(math.hypot(*a) - math.hypot(*b)) / max(math.hypot(*a), 1e-12)
        return max(placement.angle_between_lines(qa, qb) / EPS_DIR, rel / 1e-4, drift)

    def _axis_part(self, est: list[float]) -> list[float]:
        """A power round's estimate as eq. 8's average about the robots' own centroid: the
        moments about the agreed centroid, less the outer product of the drift d between
        the two (sum of y y^T over n = Sigma + d d^T)."""
        dx, dy = est[2], est[3]
        dq = dx * self.q[0] + dy * self.q[1]
        return [est[0] - dx * dq, est[1] - dy * dq]

    def _past(self, j: int) -> bool:
        """Is neighbour ``j`` past my round, by its board line: on a later round or formation?"""
        e = self.board.entries.get(j)
        return e is not None and (e.epoch, e.round) > (self.epoch, self.round)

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
        step = placement.angle_between_lines(placement.power_step(self._axis_part(est), self.q), self.q)
        prev = self.last_step
        self.last_step = step
        if self.round >= self.cfg.max_iterations:
            return False
        if prev is None or prev <= 0.0:
            return step > self.cfg.angle_tolerance
        r = min(step / prev, 0.999)
        return step * r / (1.0 - r) > self.cfg.angle_tolerance

    def _end_round(self, est: list[float], nbrs: list[int], peers: Mapping[int, Peer]) -> Placed | None:
        cfg, board = self.cfg, self.board
        if self.choosing:
            surplus = len(self.template) < len(board.entries)      # the robots known, hop by hop
            k, centre, axis, _ = placement.choose_candidate(est, self.centre, self.q, cfg.candidates, surplus)
            return self._finalize(centre, axis, nbrs, peers, candidate=k)
        if cfg.method == "moments":
            centre, axis = placement.axis_from_moments(est)
            return self._finalize(centre, axis, nbrs, peers)
        if self.round == 0:
            self.centre = (est[0], est[1])
            self.q = placement.moments_axis(est) if self._warm() else placement.Q0
            self.round = 1
            self._start_round(nbrs, peers)
            return None
        q_new = placement.power_step(self._axis_part(est), self.q)
        choosing = cfg.candidates > 0 and board.ahead(self.epoch, CHOOSE - 1)
        if board.wants_more(self.epoch, self.round) and not choosing:
            self.q = q_new
            self.round += 1
            self._start_round(nbrs, peers)
            return None
        # the centroid of the robots still here: every round's offsets are from round 0's
        # centroid (the same on every robot), so only the last round's drift counts
        return self._finalize((self.centre[0] + est[2], self.centre[1] + est[3]), q_new, nbrs, peers)

    def _finalize(self, centre: tuple[float, float], axis: tuple[float, float], nbrs: list[int],
                  peers: Mapping[int, Peer], candidate: int | None = None) -> Placed | None:
        cfg = self.cfg
        if cfg.candidates > 0 and candidate is None:
            # the axis and centroid are agreed: choose among its turns — alone with the whole
            # team in view, else by one more consensus round
            self.centre, self.q = centre, placement.canonical(*axis)
            self.agreed = (centre[0], centre[1], self.q[0], self.q[1])
            team = self.team_view()
            self.iterations = self.round
            if team is not None:
                k, centre, axis, _ = placement.fit_candidates(team, self.template, centre, self.q, cfg.candidates)
                return self._finalize(centre, axis, nbrs, peers, candidate=k)
            self.choosing = True
            self.round = CHOOSE
            self._start_round(nbrs, peers)
            return None
        if self.late:
            return None                 # (the team's placement comes from a robot that took part)
        ax, ay = placement.canonical(*axis) if candidate is None else axis
        extra: dict[str, int | float | str | bool | None] = {}
        if candidate is not None:      # what the consensus agreed, before the choice
            extra = {"candidate": candidate, "centroid_x": self.agreed[0], "centroid_y": self.agreed[1],
                     "axis_x": self.agreed[2], "axis_y": self.agreed[3]}
        report = dict(cx=centre[0], cy=centre[1], qx=ax, qy=ay, adopted=False,
                      rounds=self.iterations if candidate is not None else self.round, **extra)
        return Placed((centre[0], centre[1], ax, ay), report)
