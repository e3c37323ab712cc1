"""Robots in the way, and the bodies of dead ones: no bus, no clock.

The world stops a robot it no longer hears, so a robot that died stays where it fell —
an obstacle nobody will report, and a point nobody can take if it lies on one.  A robot
presumed dead is one I heard of whose board line is gone, or stale for less than
STILL_THERE s (a robot cut off leaves its point after that), when absence can be judged
at all (``absence_trusted``: not while I am the one cut off, nor without a majority).
The proximity sensor sees robots the radio does not: one that died before I
came into its range never told me where it lies; ``watch`` makes a robot sensed on my
point, that no robot I hear accounts for, a body ("ghost") once it has stood there for
the board's stale window.

``Bodies`` answers: which points a body blocks (``roles``), which of those it fills
(``holding``: near enough the point), where the sensor sees a body off the point it
blocks (``off_point``: the team moves the formation onto it) and where to go to see one
(``to_look_at``), what to steer round (``obstacles``), and where robots stand still
(``standing``, for a robot without a role looking for room).  It tells a neighbour
that claims a point a body blocks (``tell``: a robot that never came near the body would
hold the point for ever), and says which points I was told of my sensor now sees free
(``seen_free``).  It reads the board and the neighbour table it is given, and puts
"body_sensed" and those words in its outbox.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from formation.agents.board import Board
from formation.agents.config import RobotConfig
from formation.agents.control import GUARD_TOUCH
from formation.agents.regroup import STILL_THERE
from formation.agents.team import Outbox, Peer, Peers, Report, where
from formation.transport import messages as m

UNHEARD = -1                # who holds a point blocked by a body sensed, never heard (``watch``)
BURIED = -2                 # ... by the body of a robot known dead that I never heard, whose last
                            # line said it was done on the point (agents/roles.py, ``blocked``)
SILENT_AFTER = 2.0          # s: a robot that has heard nobody this long is the one cut off
STANDING = 0.05             # a robot commanding under this fraction of v_max stands (nearly) still
TELL_EVERY = 1.0            # s between two words of the same body to the same neighbour
OFF_POINT = 0.5             # tolerances: a body farther than this from the point it blocks moves the formation
OFF_POINT_WAIT = 10.0       # s: ... if the formation does not move by then, the body holds the point all the same


def blocking(diameter: float) -> float:
    """How near a point a body blocks it, m: nearer than GUARD_TOUCH diameters.  A robot
    drives onto a point from any side (its own frame: agents/control.py, ``drive``) when a
    body lies beyond that of it, and not from every side when nearer: the guard keeps it
    GUARD_STOP diameters from a body ahead, and it comes to rest off the point, pointing
    at the body (tests/test_control.py).  Nearer, nobody takes the point; within the
    tolerance of it, the body fills it (world/ledger.py)."""
    return GUARD_TOUCH * diameter


class Bodies:
    """What the proximity sensor shows (``nearby``: its latest observation) and the
    bodies it has found (``ghosts``)."""

    def __init__(self, me: int, cfg: RobotConfig, board: Board, peers: Peers[Peer], out: Outbox) -> None:
        self.me, self.cfg, self.board, self.peers, self.out = me, cfg, board, peers, out
        self.nearby: list[tuple[float, float]] = []     # proximity sensor, latest observation
        self.ghosts: list[tuple[float, float]] = []     # bodies sensed that the radio never told of
        self.unexplained: list[tuple[float, float, float]] = []   # (x, y, since): sensed, not yet a body
        self._silent: tuple[tuple[int, int], frozenset[int]] = ((-1, -1), frozenset())
        self._telling: tuple[int, dict[tuple[int, int], float]] = (-1, {})   # epoch, (robot, role) -> when told

    def silent(self) -> frozenset[int]:
        """The robots I have heard whose line is not counted (usually none); worked out
        again only when the robots heard, or the lines on the board, change."""
        key = (self.peers.version, self.board.keys_version)
        if self._silent[0] != key:
            self._silent = (key, frozenset(self.board.not_live(self.peers.keys()) - {self.me}))
        return self._silent[1]

    def absence_trusted(self, now: float) -> bool:
        """May a stale line mean its robot is gone — its claim void, its body in the way?
        Not when I am the one cut off: having heard no robot for SILENT_AFTER s, every
        line on my board ages for the same reason, me (a robot left over that strayed out
        of range took a point another robot was driving to, and the team completed with
        the role held twice); nor without a majority, as for every decision a partition
        could split (agents/board.py, quorum)."""
        if not self.board.quorum():
            return False
        return any(now - p.heard < SILENT_AFTER for p in self.peers.values())

    def roles(self, targets: list[tuple[float, float]], now: float, trusted: bool | None = None) -> dict[int, int]:
        """role -> presumed-dead robot whose body stands within reach of that role's point
        (any formation: a body stays where it died).  Presumed dead: known gone, or — when
        absence can be judged (``trusted``, else ``absence_trusted``) — its line stale."""
        if not targets:
            return {}
        reach = blocking(self.cfg.diameter)
        out: dict[int, int] = {}
        peers = self.peers
        silent = self.silent()
        if not silent and not self.ghosts:
            return out
        for j in sorted(self._presumed_dead(now, trusted, silent)):
            p = peers[j]
            for k, (tx, ty) in enumerate(targets):
                if k not in out and math.hypot(p.x - tx, p.y - ty) <= reach:
                    out[k] = j
        for gx, gy in self.ghosts:
            for k, (tx, ty) in enumerate(targets):
                if k not in out and math.hypot(gx - tx, gy - ty) <= reach:
                    out[k] = UNHEARD
        return out

    def watch(self, now: float, pos: tuple[float, float], point: tuple[float, float] | None, role: int | None) -> None:
        """A robot sensed within reach of my ``point`` (None: I hold none, or am done on
        it) that no robot heard lately accounts for, standing there for ``stale_after``
        s, is a body — remembered in ``ghosts`` (a body does not move), and the point is
        blocked (``roles``): without it I would drive at the point for ever, kept off it
        by the body (seen with 21 robots, one dead since 12 s).  A body I would sense if
        it were there but do not (a robot restarted, and drove off) is forgotten."""
        cfg, nearby = self.cfg, self.nearby
        if self.ghosts:
            x, y, d = pos[0], pos[1], cfg.diameter
            near = 0.9 * cfg.proximity
            self.ghosts = [(gx, gy) for gx, gy in self.ghosts if math.hypot(gx - x, gy - y) >= near
                           or any(math.hypot(gx - qx, gy - qy) < d for qx, qy in nearby)]
        if point is None or not nearby:
            self.unexplained = []
            return
        tx, ty = point
        reach = blocking(cfg.diameter)
        seen = [q for q in nearby if math.hypot(q[0] - tx, q[1] - ty) <= reach]
        if not seen:
            self.unexplained = []
            return
        heard = [where(p, now) for p in self.peers.values() if now - p.heard <= cfg.peer_timeout]
        match = 0.5 * cfg.diameter     # two robots are a diameter apart at least: nearer is the same one
        still: list[tuple[float, float, float]] = []
        for qx, qy in seen:
            if any(math.hypot(x - qx, y - qy) < match for x, y in heard):
                continue                      # a robot I hear is there
            since = next((t for x, y, t in self.unexplained if math.hypot(x - qx, y - qy) < 0.5 * cfg.diameter), now)
            if now - since < cfg.stale_after:
                still.append((qx, qy, since))
            elif all(math.hypot(x - qx, y - qy) >= cfg.diameter for x, y in self.ghosts):
                self.ghosts.append((qx, qy))
                self.out.append(Report("body_sensed", {"x": round(qx, 4), "y": round(qy, 4), "role": role}))
        self.unexplained = still

    def tell(self, now: float, epoch: int, blocked: dict[int, int], peers: Mapping[int, Peer]) -> None:
        """Word of a body: a neighbour that claims a point of formation ``epoch`` that I
        know a body holds (``blocked``: mine, from ``roles`` — not what I was told), and is
        not done on it, is told so — an unasked ``Verdict`` with ``winner`` BODY_HOLDS —
        every TELL_EVERY s while it claims it."""
        if self._telling[0] != epoch:
            self._telling = (epoch, {})            # (what I told on an earlier formation is over)
        entries, told = self.board.entries, self._telling[1]
        for j in peers:
            e = entries.get(j)
            if e is None or e.epoch != epoch or e.done or e.role not in blocked or blocked[e.role] == j:
                continue
            if now - told.get((j, e.role), -math.inf) >= TELL_EVERY:
                told[(j, e.role)] = now
                self.out.append(m.Verdict(self.me, self.cfg.team, epoch, j, e.role, m.BODY_HOLDS, -1))

    def seen_free(self, told: set[int], targets: list[tuple[float, float]], pos: tuple[float, float]) -> set[int]:
        """Of the points ``told`` a body holds, those near enough that my proximity sensor
        would see a body on them, and sees none (its robot restarted and drove off, or the
        word was wrong): free again, on my own evidence."""
        cfg = self.cfg
        reach = blocking(cfg.diameter)
        view = 0.9 * cfg.proximity - reach
        return {k for k in told
                if math.hypot(targets[k][0] - pos[0], targets[k][1] - pos[1]) < view
                and not any(math.hypot(qx - targets[k][0], qy - targets[k][1]) <= reach for qx, qy in self.nearby)}

    def _presumed_dead(self, now: float, trusted: bool | None = None,
                       silent: frozenset[int] | None = None) -> frozenset[int]:
        """The robots heard of whose bodies lie where they were last heard: known gone, or
        — when absence can be judged (``trusted``, else ``absence_trusted``) — with a
        stale line, for STILL_THERE s: cut off and alive, a robot done on its point leaves
        it after that (agents/regroup.py)."""
        silent = self.silent() if silent is None else silent
        stale = self.board.stale_robots() & silent
        if stale:
            if not (self.absence_trusted(now) if trusted is None else trusted):
                silent = silent - stale
            else:
                silent = silent - (stale - self.board.lapsed_within(STILL_THERE))
        return silent

    def holding(self, blocked: dict[int, int], targets: list[tuple[float, float]], now: float,
                moved: bool) -> dict[int, int]:
        """Of the points ``blocked`` (``roles``), those the body fills: within OFF_POINT
        tolerances of it (a robot known dead, or a ghost), or within the tolerance (a robot
        whose line went stale, done on its point: cut off, it keeps it STILL_THERE s), where
        I know the body to be (my sensor's view of it, else where its robot was last heard).
        A body farther off blocks a point it does not hold — the team moves the formation
        onto it (``off_point``) — unless the formation has ``moved`` once already, or
        OFF_POINT_WAIT s went by without a move: then it holds it too.  A body I was only
        told of holds nothing for me: its teller judged that it is in the way, not that it
        fills the point (the teller, who sees it, completes the formation); a body of a
        robot known dead that I never heard, done on the point by its own last line, fills
        it (``BURIED``).  A robot stale
        and not done holds nothing: were it dead, its neighbours would tell (agents/deaths.py),
        and its body would lie where it stopped, not where it was last heard going; cut off,
        it leaves for where the others were after REGROUP_AFTER s.  (Claims of robots I
        never heard, with no body to judge, are agents/roles.py's ``_cut_off``.)"""
        tol, reach = self.cfg.tolerance, blocking(self.cfg.diameter)
        board = self.board
        out = {}
        for k, j in blocked.items():
            tx, ty = targets[k]
            line = board.entries.get(j)
            if j >= 0 and j not in board.gone and (line is None or not line.done):
                continue        # (no line at all: a robot I know nothing of holds nothing either)
            if moved or j == BURIED:
                out[k] = j
                continue
            if j < 0 and j != UNHEARD:
                continue
            off = OFF_POINT * tol if j == UNHEARD or j in board.gone else tol
            if j == UNHEARD:
                at = self.ghosts
            else:
                since = board.dead_since(j)
                if since is not None and now - since >= OFF_POINT_WAIT:
                    out[k] = j
                    continue
                p = self.peers[j]
                at = [q for q in self.nearby if math.hypot(q[0] - p.x, q[1] - p.y) <= reach] or [(p.x, p.y)]
            if min((math.hypot(x - tx, y - ty) for x, y in at), default=0.0) <= off:
                out[k] = j
        return out

    def to_look_at(self, blocked: dict[int, int], targets: list[tuple[float, float]],
                   now: float) -> tuple[float, float] | None:
        """Where a body lies that blocks one of ``blocked`` without holding it and that my
        sensor does not see: a robot without a role goes near enough to see it, for the
        team to move the formation onto it (``off_point``) — else nobody may be in sensor
        range of a body nobody can get past, and the team waits OFF_POINT_WAIT s for nothing."""
        if self.cfg.proximity <= 0.0:
            return None
        short = {k: j for k, j in blocked.items() if j in self.board.gone or j == UNHEARD}
        short = {k: j for k, j in short.items() if k not in self.holding(short, targets, now, False)}
        reach = blocking(self.cfg.diameter)
        for k in sorted(short):
            j = short[k]
            tx, ty = targets[k]
            if j == UNHEARD:
                at = min(self.ghosts, key=lambda g: math.hypot(g[0] - tx, g[1] - ty))
            else:
                at = (self.peers[j].x, self.peers[j].y)
            if not any(math.hypot(q[0] - at[0], q[1] - at[1]) <= reach for q in self.nearby):
                return at
        return None

    def off_point(self, blocked: dict[int, int], targets: list[tuple[float, float]],
                  now: float) -> tuple[int, tuple[float, float]] | None:
        """Of the points ``blocked`` (``roles``) by a robot known dead or a ghost, one whose
        body my proximity sensor sees farther than OFF_POINT tolerances from it: (that
        point, where the sensor shows the body).  Nobody can stand on such a point, nor
        does the body fill it (world/ledger.py), so the team moves the formation onto the
        body (agents/robot.py, ``_revise``).  Not for a robot presumed dead from a stale
        line alone: it may be alive, cut off by a partition.  Where its robot was last
        heard is not enough: a body goes on for ``command_timeout`` after its robot's
        last broadcast."""
        if not self.nearby:
            return None
        cfg = self.cfg
        reach, off, match = blocking(cfg.diameter), OFF_POINT * cfg.tolerance, 0.5 * cfg.diameter
        heard = [where(p, now) for p in self.peers.values() if now - p.heard <= cfg.peer_timeout]
        seen = [q for q in self.nearby if not any(math.hypot(x - q[0], y - q[1]) < match for x, y in heard)]
        for k in sorted(blocked):
            j = blocked[k]
            if j == UNHEARD:
                was = self.ghosts
            elif j in self.board.gone:        # (only a robot known dead: a stale one may be cut off)
                was = [(self.peers[j].x, self.peers[j].y)]
            else:
                continue                      # (or a body I was told of: I do not know where)
            tx, ty = targets[k]
            for qx, qy in seen:
                if any(math.hypot(qx - x, qy - y) <= reach for x, y in was) \
                        and off < math.hypot(qx - tx, qy - ty) <= reach:
                    return k, (qx, qy)
        return None

    def obstacles(self, now: float, pos: tuple[float, float]) -> list[tuple[float, float]]:
        """Where the other robots are, as far as I know: what the sensor sees, neighbours
        from their latest broadcast (extrapolated a little), and robots presumed dead —
        silent, and their board line stale — where they fell silent."""
        nearby = self.nearby
        out = list(nearby)
        x, y = pos
        near = 0.9 * self.cfg.proximity
        timeout, is_live = self.cfg.peer_timeout, self.board.is_live
        for j, p in self.peers.items():
            if now - p.heard <= timeout:
                q = where(p, now)
            else:
                if is_live(j):
                    continue
                q = (p.x, p.y)
            # the proximity sensor already reports robots this close: do not count them twice
            if nearby and math.hypot(q[0] - x, q[1] - y) < near:
                continue
            out.append(q)
        return out

    def standing(self, now: float) -> list[tuple[float, float]]:
        """Where other robots stand (nearly) still, as far as I know: neighbours heard
        lately whose last broadcast said a speed under STANDING of v_max — one holding its
        place creeps at a fraction of a mm/s —, and the bodies of robots presumed dead."""
        timeout, is_live = self.cfg.peer_timeout, self.board.is_live
        slow = STANDING * self.cfg.v_max
        return [(p.x, p.y) for j, p in self.peers.items()
                if (abs(p.v) < slow if now - p.heard <= timeout else not is_live(j))]
