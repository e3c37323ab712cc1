"""A path-following robot's way into the team: the first formation's roles from the
starts, a role two robots claim settled, a restarted robot's return (agents/path_robot.py).

Before it moves, a robot stands at its start while the team's starts gather on the
board; the first formation's roles are the Hungarian over them (``_gather``, which
argues the wait, its bound and the fallback; agents/starts.py).  A robot restarted out
of everyone's range runs after the team along the path (``_chase``) until it hears it.
"""

from __future__ import annotations

import math
from enum import Enum

from formation.agents import starts
from formation.agents.assignment import available, nearest, wins
from formation.agents.board import Board
from formation.agents.config import PathConfig
from formation.agents.pathfollow import Offset
from formation.agents.pathswitch import first_role
from formation.agents.roles import TEAM_GRACE
from formation.agents.team import PathPeer, Peers
from formation.scenarios.path import Path


class Phase(Enum):
    WAIT = "wait"           # for the first observation and the topology
    GATHER = "gather"       # standing at my start: the team's starts, for the first formation's roles
    CHASE = "chase"         # restarted out of everyone's range: along the path after the team
    FOLLOW = "follow"       # the path, in my formation
    FINISHED = "finished"   # the last formation is complete: following the path in it


WAIT, GATHER, CHASE, FOLLOW, FINISHED = Phase.WAIT, Phase.GATHER, Phase.CHASE, Phase.FOLLOW, Phase.FINISHED
CHASE_SPEED = 0.9       # share of v_max a robot restarted behind the team runs along the path at


class Joining:
    """The first roles, for ``PathRobot`` — whose ``report``, ``_planned``,
    ``_reset_epoch`` and ``_following`` these use, and the state below."""

    id: int
    incarnation: int
    cfg: PathConfig
    path: Path
    board: Board
    peers: Peers[PathPeer]
    nbrs: list[int] | None
    _nbr_set: frozenset[int]
    phase: Phase
    epoch: int
    n_formations: int
    roles: list[list[int]]
    first: int
    done: bool
    pose: tuple[float, float, float] | None
    start: tuple[float, float] | None
    gather_since: float
    sigma: float
    sigma_dot: float
    s_ddot: float
    t_ctrl: float | None
    started: float
    moved: float
    from_off: tuple[float, float]
    to_off: tuple[float, float]
    off: Offset

    def _post_start(self, now: float, pose: tuple[float, float, float]) -> None:
        """My start on my board line; I stand there while the team's starts gather."""
        self.start = (pose[0], pose[1])
        self.sigma, _ = self.path.enter(self.start)      # (the centre my broadcasts imply meanwhile)
        self.phase = GATHER
        self.gather_since = now
        starts.post(self.board, 0, self.start)

    def _gather(self, now: float) -> None:
        """Standing at my start, the first formation's roles: from the team's starts once
        the board says every robot it counts has its neighbours' (agents/starts.py: in a
        connected team every robot is then on my board, and every robot that decides so
        solves the same Hungarian on the same inputs — one optimal assignment, no role
        twice).  A start that never comes (a robot that died before its line went out, a
        line lost again and again) must not hold the team: after TEAM_GRACE s I decide on
        the starts I have — if they are a majority of the team's (``_decide``; else I go
        on gathering).  The gathering takes a few broadcasts, far less than the grace; a
        robot that finds the team past it (a restart) decides at once, on the places the
        team has left free.

        Deciding on a partial view can give two robots one role: then the claims on the
        board settle it (``_yield``) — deterministically, by Algorithm 1's order
        (agents/assignment.py, ``wins``: a robot on its place keeps it, else the lower
        id), the loser taking the nearest role nobody claims.  Claims reach every board
        of a connected team, so every conflict is seen by both sides and ends; and a
        formation completes only when every robot counted is done, each on a place it
        alone holds — two robots cannot both hold one place for ``hold`` s, so no role is
        held twice at completion.  (Two robots that never hear each other again do not
        settle it: the majority rule keeps a robot cut off from the start — or restarted
        out of range — from claiming at all; restarted, it runs after the team: ``_behind``.)"""
        board = self.board
        starts.settle(board, 0, self.nbrs or ())
        if starts.agreed(board, 0, board.ahead(0, 0)):
            self._decide(now, "starts")
        elif now - self.gather_since >= TEAM_GRACE:
            self._decide(now, "starts-partial")

    def _behind(self, now: float) -> bool:
        """Restarted, and no robot following the path within my range after TEAM_GRACE:
        the team went on without me (a crash leaves the body behind it), so it is ahead
        along the path — standing at my start, up but out of everyone's range, I would
        never rejoin it."""
        return (self.incarnation > 0 and now - self.gather_since >= TEAM_GRACE
                and not any(self._following(j) for j, _ in self.peers.live_items(self._nbr_set, now,
                                                                                 self.cfg.peer_timeout)))

    def _chase(self, now: float) -> None:
        """After the team along the path, at CHASE_SPEED of v_max, on the path itself and
        avoiding as on the way to a place (``_control``), until I hear it: then I take a
        role it left free (``_gather``)."""
        assert self.pose is not None
        self.phase = CHASE
        self.moved, self.s_ddot = -math.inf, 0.0
        self._vehicle_at(now, self.pose, (0.0, 0.0))
        self.report("chase", s=self.sigma)

    def _decide(self, now: float, reason: str) -> None:
        """My first formation's role: the Hungarian over the starts on my board, in the
        path frame, the roles other robots already claim left to them — mapped back to
        the first formation's if the team has moved on (a robot restarted, a line late:
        I take what the team left free).  With the starts of a minority of the team in
        view (the formations have one place per robot: N is known) I claim nothing yet
        — a robot restarted out of everyone's range would claim blind — and go on
        gathering; so I do with no place left free."""
        assert self.start is not None and self.pose is not None
        offs = self.cfg.formations[0][1]
        view = starts.view(self.board, 0, self.id, self.start)
        if 2 * len(view) <= len(offs):
            return
        last = self.n_formations - 1
        held = {e.robot: self.roles[min(e.epoch, last)].index(e.role) for e in self.board.live()
                if e.robot != self.id and 0 <= e.role < len(offs)}
        role = first_role(self.id, {i: self.path.enter(p) for i, p in view.items()}, offs, held)
        if role is None:
            return
        self.first = role
        self._begin(now, self.pose, reason, len(view))

    def _yield(self, now: float) -> None:
        """Another robot on my formation claims my role (two views of the starts that
        differed: ``_gather``): the one that keeps it is the one done on its place, else
        the lower id; I take the role nobody claims that is nearest my offset now, my
        offsets moving there as at a switch."""
        if self.epoch >= self.n_formations:
            return
        entries, role, me = self.board.entries, self.role, self.id
        claims = self.board.claims(self.epoch)
        rivals = [j for j, r in claims.items() if r == role and j != me]
        if all(wins(0.0, self.done, me, 0.0, entries[j].done, j) for j in rivals):
            return
        offs = self.cfg.formations[self.epoch][1]
        free = available(len(offs), claims, me, exclude=role)
        if not free:
            return
        plan = self._planned(now)
        new = nearest((plan.along, plan.lateral), [(float(a), float(la)) for a, la in offs], free)
        assert new is not None
        self.first = self.roles[self.epoch].index(new)
        self.from_off, self.to_off = (plan.along, plan.lateral), (float(offs[new][0]), float(offs[new][1]))
        self.moved = now
        if self.done:
            self.report("undone", role=role)
        self._reset_epoch()
        self.board.set_own(role=new, done=False)
        self.report("role", role=new, reason="yield", lost=role, to=min(rivals))

    def _begin(self, now: float, pose: tuple[float, float, float], reason: str, known: int) -> None:
        """Start following: the virtual vehicle starts at my closest path point (of the
        path's first pass near me: ``Path.enter``), at rest."""
        self.phase = FOLLOW
        first = self.cfg.formations[0][1][self.role]
        self._vehicle_at(now, pose, (float(first[0]), float(first[1])))
        self.board.set_own(epoch=0, role=self.role, done=False)
        self.report("role", role=self.role, reason=reason, known=known)

    def _vehicle_at(self, now: float, pose: tuple[float, float, float], offset: tuple[float, float]) -> None:
        """My virtual vehicle at my closest path point (of the path's first pass near me:
        ``Path.enter``), at rest, my offsets held at ``offset``."""
        self.sigma, _ = self.path.enter(pose[:2])
        self.sigma_dot = 0.0
        self.started = self.t_ctrl = now
        self.from_off = self.to_off = offset
        self.off = self._planned(now)
