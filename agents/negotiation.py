"""Two neighbours on one formation: settling a point both claim (Algorithm 1) and trading
points.  No bus, no clock: what a robot has to say goes into its outbox.

The higher id of two robots that claim one point asks (``Negotiate``), the other answers
(``Verdict``) by agents/assignment.py's ``wins``, and the loser takes the nearest point
nobody claims.  A neighbour with whom a trade of points saves enough is offered one
(``Swap``), answered by a ``Verdict``; a robot done on its point keeps it, unless the
offer is a stuck robot's (``_stuck``).  A ``Verdict`` with ``winner`` BODY_HOLDS is word
of a body (agents/bodies.py, ``tell``).

``Negotiation`` is the part of ``Roles`` (agents/roles.py) that talks: it reads my role,
my board and my neighbours, and changes my role through ``Roles.set_role`` and ``lose``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from formation.agents import assignment
from formation.agents.board import Board
from formation.agents.team import Outbox, Peer
from formation.transport import messages as m

NEGOTIATE_RETRY = 0.5       # s before a negotiation request (or a trade offer) is sent again
TRADE_GRACE = 1.0           # s after a trade in which the two do not negotiate with each other
STUCK_AFTER = 15.0          # s without coming PROGRESS m nearer my point: I am stuck, and may
PROGRESS = 0.05             # offer a trade to a robot done on its point

Pos = tuple[float, float]


class Negotiation:
    """Algorithm 1's requests and answers, and trades, for ``Roles`` — whose ``dist``,
    ``set_role``, ``lose``, ``blocked``, ``_point`` and ``_report`` these use."""

    me: int
    team: str
    epoch: int
    board: Board
    out: Outbox
    role: int | None
    done: bool
    targets: list[Pos]
    told: set[int]
    pending: dict[int, tuple[int, float]]           # robot -> (nonce, sent at)
    offer: tuple[int, int | None, int, int, float] | None   # (to, mine, yours, nonce, sent at)
    traded: dict[int, float]                        # robot -> when we traded roles
    nonce: int
    _best: tuple[int | None, float, float]          # (role, nearest my point, when): ``_stuck``

    def negotiate(self, now: float, pos: Pos, peers: Mapping[int, Peer]) -> None:
        """Ask every neighbour that claims my role, and has a lower id, to settle it."""
        if self.role is None:
            return
        entries, traded = self.board.entries, self.traded
        nbr_claims = {j: e.role for j in peers
                      if (e := entries.get(j)) is not None and e.epoch == self.epoch and e.role >= 0
                      and now - traded.get(j, -math.inf) >= TRADE_GRACE}
        queue = assignment.conflict_queue(self.me, self.role, nbr_claims)
        # a request whose conflict is gone is settled, whether or not its verdict arrived
        for k in [k for k in self.pending if k not in queue]:
            del self.pending[k]
        for k in queue:
            if k > self.me:
                continue      # the higher index starts the negotiation (Section III)
            sent = self.pending.get(k)
            if sent is not None and now - sent[1] < NEGOTIATE_RETRY:
                continue
            self.nonce += 1
            self.pending[k] = (self.nonce, now)
            self.out.append(m.Negotiate(self.me, self.team, self.epoch, k, self.role, self.dist(pos), self.done,
                                        self.nonce))

    def on_negotiate(self, msg: m.Negotiate, now: float, pos: Pos) -> None:
        role = self.role
        if role != msg.role:
            winner = -1
        elif assignment.wins(self.dist(pos), self.done, self.me, msg.d, msg.done, msg.sender):
            winner = self.me
        else:
            winner = msg.sender
        self.out.append(m.Verdict(self.me, self.team, self.epoch, msg.sender, msg.role, winner, msg.nonce))
        if winner >= 0:
            self._report("negotiation", role=msg.role, asked_by=msg.sender, winner=winner,
                         d_self=self.dist(pos), d_other=msg.d)
        if winner == msg.sender:
            self.lose(msg.role, msg.sender, now, pos)

    def on_verdict(self, msg: m.Verdict, now: float, pos: Pos) -> None:
        if msg.winner == m.BODY_HOLDS:             # word of a body (Bodies.tell)
            if 0 <= msg.role < len(self.targets) and not (self.done and msg.role == self.role) \
                    and msg.role not in self.told:
                self.told.add(msg.role)
                self._report("body_told", role=msg.role, by=msg.sender)
            return
        offer = self.offer
        if offer is not None and msg.nonce == offer[3] and msg.sender == offer[0]:
            self.offer = None
            if msg.winner == self.me and self.role == offer[1]:
                self.traded[msg.sender] = now
                self.set_role(offer[2], "traded", to=msg.sender, gave=offer[1])
            return
        sent = self.pending.get(msg.sender)
        if sent is not None and sent[0] == msg.nonce:
            del self.pending[msg.sender]
        if msg.role == self.role and msg.winner == msg.sender:
            self.lose(msg.role, msg.sender, now, pos)

    def _stuck(self, now: float, pos: Pos) -> bool:
        """Have I come no PROGRESS m nearer my point for STUCK_AFTER s?  Held off by the
        robots done around an inner point (their fields close the gaps between them, a
        local minimum), I would wait there for good: campaign case 10325, three robots
        0.5-0.95 m from points of a grid for 1,100 s."""
        role, best, since = self._best
        d = self.dist(pos)
        if self.role != role or d < best - PROGRESS:
            self._best = (self.role, d, now)
            return False
        return self.role is not None and not self.done and now - since >= STUCK_AFTER

    def offer_trade(self, now: float, pos: Pos, peers: Mapping[int, Peer], stuck: bool = False) -> None:
        """Offer the neighbour with whom a trade of roles saves most (see
        agents/assignment.py, trading roles) to trade; one offer at a time, none while a
        negotiation is open or once done (a done robot keeps its role).  Between two
        robots holding roles the higher id offers; a robot without a role offers any
        neighbour holding one (who never offers it: only a holder is offered to) — so two
        offers never cross, and a surplus robot nearer a point than its holder takes it
        whatever their ids (with M < N, who is left out is otherwise down to the order
        in which conflicts were settled).  Without a majority I offer nothing, as I take
        no free point (``step``): cut off, I may be regrouping and would drop the point
        again (campaign case 9739: a point lost so just before the completion).  Stuck
        (``_stuck``), I offer robots done on their points too, whatever their ids (a done
        robot offers nothing): the one whose point I stand nearer, with the trade's saving,
        goes on to mine from beside it."""
        if self.done or self.pending or (self.offer is not None and now - self.offer[4] < NEGOTIATE_RETRY) \
                or not self.board.quorum():
            return
        self.offer = None
        mine = self._point(self.role)
        entries, n = self.board.entries, len(self.targets)
        best: tuple[float, int, int, float] | None = None
        blocked: dict[int, int] | None = None        # points a body stands on: not worth taking
        for j, p in peers.items():
            e = entries.get(j)
            if e is None or e.epoch != self.epoch or not 0 <= e.role < n or e.role == self.role \
                    or (e.done and not stuck) or (j > self.me and self.role is not None and not e.done):
                continue
            share = assignment.swap_gain(pos, mine, self.targets[e.role])
            gain = share + assignment.swap_gain((p.x, p.y), self.targets[e.role], mine)
            if gain > assignment.SWAP_MARGIN and (best is None or gain > best[0]):
                if blocked is None:
                    blocked = self.blocked(now)
                if e.role not in blocked:
                    best = (gain, j, e.role, share)
        if best is None:
            return
        _, j, yours, share = best
        self.nonce += 1
        self.offer = (j, self.role, yours, self.nonce, now)
        self.out.append(m.Swap(self.me, self.team, self.epoch, j, -1 if self.role is None else self.role, yours,
                               share, self.nonce, stuck))

    def on_swap(self, msg: m.Swap, now: float, pos: Pos) -> None:
        """A trade offer: made when I still hold ``yours``, am free (not done — unless the
        offer is a stuck robot's, for its point — and nothing open), count a majority
        (``offer_trade``) and, with my own share from where I stand, it saves enough."""
        n = len(self.targets)
        mine = None if msg.mine < 0 else msg.mine
        ok = (self.role == msg.yours and (mine is None or mine < n) and not self.pending
              and (not self.done or (msg.stuck and mine is not None))
              and (self.offer is None or now - self.offer[4] >= NEGOTIATE_RETRY) and self.board.quorum())
        if ok:
            ok = msg.gain + assignment.swap_gain(pos, self.targets[msg.yours], self._point(mine)) \
                > assignment.SWAP_MARGIN and (mine is None or mine not in self.blocked(now))
        self.out.append(m.Verdict(self.me, self.team, self.epoch, msg.sender, msg.yours,
                                  msg.sender if ok else -1, msg.nonce))
        if ok:
            self.traded[msg.sender] = now
            self.set_role(mine, "traded", to=msg.sender, gave=msg.yours)
