"""Who takes which point of one formation (Section III): no bus, no clock.

A robot claims a role once the placement is known: by its local Hungarian over its
neighbours' positions — or, with the team view, every robot's start —, or by a baseline
rule (``"nearest"``: the nearest point no lower id claims; ``"optimal"``: the planner's).
Two neighbours on one point settle it by Algorithm 1 (agents/assignment.py, ``wins``):
the higher id asks (``Negotiate``), the other answers (``Verdict``), and the loser takes
the nearest point nobody claims.  Neighbours trade roles when that saves enough
(``Swap``); a robot without a role takes a point the board shows free.  A point a body
blocks (agents/bodies.py) is lost at once; a role the board shows a done robot holding
too.  A robot that knows of a body on a point tells a neighbour that claims it (word of a
body): one that never came near enough to the body to sense it, nor heard its robot,
would hold the point for ever.  My task is done on my point within ``tolerance`` with no
conflict open — or, without a role, once every point is claimed and I keep clear of the
points (``_clear``).

Points are claimed only once a formation is placed, and its rounds end only when every
robot counted has settled them: claims on my board as I begin agreeing on a formation
mean the team went on without me (a restart, a stall, a cut).  I then come to a
formation under way (``joined``): my Hungarian over my neighbours would claim a point
the team holds, so I claim only the point I stand on, within the tolerance (restarted
where I died: nobody else can be done on it), or else a point the board shows free —
after ``TEAM_GRACE``, once every live robot's line is in (a board missing lines misses
claims).

``Roles`` holds my role and task on one formation; the messages and reports it has to
send go into its outbox, which the actor publishes.  What it says to one neighbour —
Algorithm 1's requests and answers, trades — is agents/negotiation.py's.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

from formation.agents import assignment, control
from formation.agents.board import Board
from formation.agents.bodies import BURIED, Bodies
from formation.agents.config import RobotConfig
from formation.agents.deaths import TOLD_WITHIN
from formation.agents.negotiation import Negotiation
from formation.agents.regroup import STILL_THERE
from formation.agents.team import Outbox, Peer, Report

TEAM_GRACE = 2.0            # s a robot the team view leaves without a role waits before taking a
                            # point the board shows free (the others' claims are still on their
                            # way); and at most this long for every start before its Hungarian
RESERVE_FOR = 20.0          # s at most that such a robot leaves a point to the robot the team's
                            # assignment gave it, while that robot's line is unchanged, claiming
                            # nothing (a robot that decided on another view may never claim it)
BODY = -1000                # claims[BODY - k]: point k is held by a dead robot's body
LOOK_FROM = 0.6             # of the proximity range: how near a robot without a role goes to see a body

Pos = tuple[float, float]
Extra = int | float | str | bool | None


class Roles(Negotiation):
    """My role on formation ``epoch``; ``targets`` (its points) once placed."""

    def __init__(self, me: int, epoch: int, cfg: RobotConfig, board: Board, bodies: Bodies, out: Outbox) -> None:
        self.me, self.team, self.epoch, self.cfg = me, cfg.team, epoch, cfg
        self.board, self.bodies, self.out = board, bodies, out
        self.targets: list[Pos] = []
        self.centre: Pos = (0.0, 0.0)                 # the placement's centroid (with the targets)
        self.role: int | None = None
        self.assigned = False
        self.done = False
        self.arrived = False                          # at my goal (within the tolerance's hysteresis)
        self.goal: Pos | None = None                  # where to stand without a role
        self.surplus_since = -math.inf    # when the team view left me without a role
        self.planned: dict[int, tuple[int, int]] = {}  # role -> (robot, its line's version then): the
                                              # team view's assignment, when it left me out
        self.moving_since: float | None = None   # first move tick of this formation
        self.pending: dict[int, tuple[int, float]] = {}   # robot -> (nonce, sent at)
        self.offer: tuple[int, int | None, int, int, float] | None = None  # (to, mine, yours, nonce, sent at)
        self.traded: dict[int, float] = {}                 # robot -> when we traded roles
        self.nonce = 0
        self._best: tuple[int | None, float, float] = (None, math.inf, -math.inf)   # (role, nearest, when)
        self.told: set[int] = set()          # roles a neighbour said a body holds (word of a body)
        self.moved = False                   # the formation has moved onto a body (agents/robot.py)
        self.joined = board.claimed(epoch)   # robots claimed its points before I began agreeing
                                             # on it: I come to a formation under way (``assign``)

    def place(self, targets: list[Pos], centre: Pos, pos: Pos | None = None) -> None:
        """The formation's points (again: ``pos``, where I stand as they move).  Done on my
        point, I am done no longer if it moved away from me by more than the tolerance."""
        self.targets, self.centre = targets, centre
        if pos is not None:
            self.arrived = False
            if self.done and self.role is not None and self.dist(pos) > self.cfg.tolerance:
                self.done = False
                self.board.set_own(done=False)
                self._report("undone", role=self.role, reason="moved")

    def current_goal(self) -> Pos | None:
        if self.role is not None and self.targets:
            return self.targets[self.role]
        return self.goal

    def dist(self, pos: Pos) -> float:
        """From ``pos`` to my role's point (inf without one)."""
        if self.role is None:
            return math.inf
        tx, ty = self.targets[self.role]
        return math.hypot(tx - pos[0], ty - pos[1])

    def _point(self, role: int | None) -> Pos | None:
        return None if role is None else self.targets[role]

    def _report(self, kind: str, **data: Extra) -> None:
        self.out.append(Report(kind, data))

    # ------------------------------------------------------------------ my role
    def set_role(self, role: int | None, reason: str, **extra: Extra) -> None:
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
            self._report("undone", role=role)
        self.board.set_own(role=-1 if role is None else role, done=False)
        self._report("role", role=role, reason=reason, **extra)

    def claims(self, now: float, filled: bool = False) -> dict[int, int]:
        """robot -> role it holds on this formation: the board's live claims, and the roles
        of robots presumed dead whose body stands at (or next to) their point — nobody
        could get there.  With ``filled`` (for the completion), only the points a body fills
        (``Bodies.holding``): one that only blocks a point leaves the formation short."""
        trusted = not self.board.stale_robots() or self.bodies.absence_trusted(now)
        claims = self.board.claims(self.epoch, stale_too=not trusted)
        if trusted:
            claims.update(self._cut_off(filled))
        blocked = self.blocked(now, trusted)
        if blocked and filled:
            blocked = self.bodies.holding(blocked, self.targets, now, self.moved)
        if blocked:
            taken = set(claims.values())
            for role in blocked:
                if role not in taken:
                    claims[BODY - role] = role      # one pseudo-claimant per blocked point
        return claims

    def _cut_off(self, filled: bool) -> dict[int, int]:
        """The claims of robots I stopped counting less than STILL_THERE s ago that are
        done on their point, or that I never heard myself: cut off, a robot keeps its point
        that long (agents/regroup.py).  One I heard that is not done I judge by where it
        was (``blocked``): its body may lie short of its point.  For TOLD_WITHIN s after it
        stopped counting — until word of its death, had its neighbours found one, would
        have reached me (agents/deaths.py) — any claim stands for what I take, and only a
        done one for the completion (``filled``): its point is neither free nor filled yet.
        A partition's far side does not lapse at once (each robot's last bit crossed the
        cut or did not), and a robot of the minority that still counted a majority took
        the point of one lapsed early, done on it since — campaign case 10365: a role held
        twice.  A claim I never heard and not done still fills its point after that: on a
        formation the radio cannot hold, robots cut off by distance on their way to points
        out of everybody's range are never heard done (no-fault cases 10319, 10330, 10386
        never completed without it) — and a robot cut off alone by a partition on its way,
        which regroups after REGROUP_AFTER s, is counted on its point then (10530)."""
        board, heard, out = self.board, self.bodies.peers, {}
        for r in board.lapsed_within(STILL_THERE):
            e = board.entries[r]
            if e.epoch != self.epoch or e.role < 0:
                continue
            unjudged = board.clock - board.dead_since(r) < TOLD_WITHIN
            if e.done or ((not filled) if unjudged else r not in heard):
                out[r] = e.role
        return out

    def blocked(self, now: float, trusted: bool | None = None) -> dict[int, int]:
        """role -> what holds it instead of a robot: a body I know of (Bodies.roles), one a
        neighbour told me of (``told``: BODY - role), or the body of a robot told dead that
        I never heard, whose last line said done on the point (``_buried``)."""
        out = self.bodies.roles(self.targets, now, trusted)
        for k in self.told:
            out.setdefault(k, BODY - k)
        for k in self._buried():
            out.setdefault(k, BURIED)
        return out

    def _buried(self) -> set[int]:
        """The points of robots known dead, never heard by me, whose last line said done on
        them: word of its death came from its neighbours (agents/deaths.py), and I know no
        body to judge — but a done robot stays on its point (campaign case 10550: a robot
        told of such a death took the point as free 0.05 s before the team completed)."""
        peers = self.bodies.peers
        return {k for r, k in self.board.done_when_gone(self.epoch).items() if r not in peers}

    def lose(self, role: int, to: int, now: float, pos: Pos) -> None:
        claims = self.claims(now)
        claims[to] = role
        free = assignment.available(len(self.targets), claims, self.me, exclude=role)
        new = assignment.nearest(pos, self.targets, free) if free else None
        self.set_role(new, "lost", to=to, lost=role)

    def leave(self, now: float) -> None:
        """Regrouping (agents/regroup.py), I leave my point: no longer done (the latch
        holds only while I stand there), or the team would complete the formation at the
        heal with me away; nor do I hold it: a majority on the other side of the cut
        counts my line stale and gives the point to another robot — claiming it still
        would hold the role twice when they complete.  Back in touch, I take a point that
        is free, like any robot without a role — TEAM_GRACE s after I last regrouped (called
        once a second while I do): my board, cut off, lacks what the team said meanwhile,
        and the heal's news takes a broadcast or two (campaign case 10276: a robot took a
        point as free 2 ms after it heard the team again, on which another robot had been
        done for 6 s, and the team completed with the role held twice)."""
        if self.done:
            self.done = self.arrived = False
            self.board.set_own(done=False)
            self._report("undone", role=self.role, reason="regroup")
        self.surplus_since = now
        if self.role is not None:
            self.set_role(None, "regroup")
            self.planned = {}

    def check_taken_by_done(self, now: float, pos: Pos) -> None:
        """The board shows another robot done on my role: a robot that is done always wins
        Algorithm 1 (assignment.wins), so I have lost the role without asking — the nearest
        available one instead.  Negotiation is between radio neighbours: out of range of
        each other the two would never settle it, and I would drive for a point a robot
        stands on (seen at N = 250 with 30 % loss: a formation held up for 50 s)."""
        if self.role is None or self.done or self.cfg.rule != "negotiate":
            return
        entries = self.board.entries
        for j, r in self.board.claims(self.epoch).items():
            if r == self.role and j != self.me and (e := entries.get(j)) is not None and e.done \
                    and e.epoch == self.epoch:
                self.lose(self.role, j, now, pos)
                return

    # ------------------------------------------------------------------ the move tick
    def assign(self, now: float, pos: Pos, peers: Mapping[int, Peer],
               team_view: Callable[[], dict[int, Pos] | None]) -> bool:
        """Claim a role by my rule, if I have none yet.  False: the placement came before
        every start of the team view reached me — wait for them (a while)."""
        rule = self.cfg.rule
        if rule == "nearest":
            self._nearest_rule(now, pos)
        elif rule == "optimal":
            pass                                   # the planner's roles stand
        elif not self.assigned:
            if self.moving_since is None:
                self.moving_since = now
            if self.joined:
                # the team holds its points: the one I stand on (restarted where I died: no
                # robot can be done on it but me), else a free one once my board has every
                # line (``step``)
                tol = self.cfg.tolerance
                self.set_role(next((k for k, t in enumerate(self.targets) if math.dist(pos, t) <= tol), None),
                              "joined")
                self.surplus_since = now
                return True
            if self.cfg.view == "team" and not self.board.all_settled(self.epoch, 0) \
                    and now - self.moving_since < TEAM_GRACE:
                return False
            team = team_view()
            known = team if team is not None else {j: (p.x, p.y) for j, p in peers.items()}
            if team is None:
                known[self.me] = pos
            plan = assignment.optimal_roles(known, self.targets)
            role = plan.get(self.me)
            if role is not None:
                self.set_role(role, "hungarian")
            elif team is not None:
                self.set_role(None, "surplus")       # left out of the team's assignment
                self.surplus_since = now
                entries = self.board.entries
                self.planned = {k: (j, e.version if (e := entries.get(j)) is not None else -1)
                                for j, k in plan.items()}
            else:
                self.set_role(assignment.nearest(pos, self.targets), "nearest")
        return True

    def step(self, now: float, pos: Pos, peers: Mapping[int, Peer]) -> None:
        """After the claim (and the bodies watched): a body on my point, a free point for
        a robot without one, negotiation and trading, where to stand without a role, and
        whether my task is done."""
        cfg, targets, rule = self.cfg, self.targets, self.cfg.rule
        if self.told:
            self.told -= self.bodies.seen_free(self.told, targets, pos)
        known = self.bodies.roles(targets, now)    # (what I know myself: what I tell)
        if self.role is not None:
            body = known.get(self.role, BODY - self.role if self.role in self.told else None)
            if body is None and not self.done and self.role in self._buried():
                body = BURIED
            if body is not None:                   # a dead robot's body stands on my point
                self.lose(self.role, body, now, pos)
        if known:
            self.bodies.tell(now, self.epoch, known, peers)
        if self.role is None and rule == "negotiate" and now - self.surplus_since >= TEAM_GRACE \
                and self.board.quorum() and self.board.lined():   # (a minority cut off decides
                                                  # nothing; a board missing lines misses claims)
            free = [k for k in assignment.available(len(targets), self.claims(now), self.me)
                    if not self._planned_for_another(k, now)]
            if free:
                self.set_role(assignment.nearest(pos, targets, free), "available")
        if rule == "negotiate":
            self.negotiate(now, pos, peers)
            self.offer_trade(now, pos, peers, self._stuck(now, pos))
        if self.role is None:
            look = None if self.moved else self.bodies.to_look_at(known, targets, now)
            if look is not None:        # a body near a point, that nobody near it has seen: go and see
                self.goal = control.toward(pos, look, LOOK_FROM * cfg.proximity)
            else:
                self.goal = control.surplus_goal(pos[0], pos[1], targets, self.centre, cfg.clearance,
                                                 self._keep_radius(), standing=self.bodies.standing(now),
                                                 room=2.0 * cfg.diameter)
        self._check_done(now, pos, peers)

    def _planned_for_another(self, k: int, now: float) -> bool:
        """Is point ``k`` left to the robot the team's assignment gave it?  While that robot
        counts on my board and its line is still the one I saw when I was left out, without
        a claim, its claim is on its way: in a large team claims take longer than
        ``TEAM_GRACE`` to cross it (500 robots: 2-4 s), and a robot left out that takes such
        a point as free contests it with its holder, and the losers others' points, in a
        cascade of negotiations and trades.  Once its line has changed, what it says holds."""
        planned = self.planned.get(k)
        if planned is None or planned[0] == self.me or now - self.surplus_since > RESERVE_FOR:
            return False
        j, version = planned
        e = self.board.entries.get(j)
        return e is not None and e.version == version and e.role < 0 and self.board.is_live(j)

    def _keep_radius(self) -> float:
        cx, cy = self.centre
        spread = max(math.hypot(tx - cx, ty - cy) for tx, ty in self.targets)
        return spread + self.cfg.clearance

    def _nearest_rule(self, now: float, pos: Pos) -> None:
        """The naive baseline: head for the nearest point that no lower id claims (the
        board's claims, hop by hop); none left: surplus.  No negotiation."""
        lower = {r for j, r in self.claims(now).items() if j < self.me and r >= 0}
        if self.assigned and self.role is not None and self.role not in lower:
            return                                 # nobody with priority wants my point
        free = [k for k in range(len(self.targets)) if k not in lower]
        role = assignment.nearest(pos, self.targets, free) if free else None
        if not self.assigned or role != self.role:
            self.set_role(role, "nearest-free")

    def _check_done(self, now: float, pos: Pos, peers: Mapping[int, Peer]) -> None:
        if self.done:
            return
        if self.role is not None:
            if self.dist(pos) > self.cfg.tolerance or self.pending:
                return
            entries = self.board.entries
            if any(e.role == self.role and e.epoch == self.epoch for j in peers if (e := entries.get(j)) is not None):
                return
        else:
            claims = self.claims(now)
            if len(set(claims.values())) < len(self.targets):
                return
            if not self._clear(pos, claims):
                return
        self.done = True
        self.board.set_own(done=True)
        self._report("done", role=self.role, d=self.dist(pos) if self.role is not None else None)

    def _clear(self, pos: Pos, claims: dict[int, int]) -> bool:
        """Without a role, do I keep clear of the points?  0.9 x clearance from a point
        still being taken; beyond tolerance + diameter of one its robot is done on (or a
        body holds): nobody is coming to it (docs/decisions.md, "Roles")."""
        cfg, entries = self.cfg, self.board.entries
        settled = {k for j, k in claims.items()
                   if j < 0 or ((e := entries.get(j)) is not None and e.done and e.epoch == self.epoch and e.role == k)}
        reach, keep = cfg.tolerance + cfg.diameter, 0.9 * cfg.clearance
        return all(math.hypot(tx - pos[0], ty - pos[1]) >= (reach if k in settled else keep)
                   for k, (tx, ty) in enumerate(self.targets))

    # ------------------------------------------------------------------ Algorithm 1
