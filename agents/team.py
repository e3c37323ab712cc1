"""What both robots (agents/robot.py, agents/path_robot.py) know of their team: no bus, no clock.

* ``Peer``: a neighbour's latest broadcast as I heard it (``PathPeer``: with the formation
  centre it implies); ``where`` carries it on along its heading at its speed, for at most
  MAX_AGE s.
* ``Peers``: every robot heard, in the order first heard.  A broadcast is news only with a
  higher sequence number than the last one heard from its sender: an older one is a
  replay, or a copy the network delayed past a newer one.
* ``Completion``: when is a formation complete?  Eq. 11's estimate z_i over the neighbours
  on my formation (agents/sequencing.py), the latch of its first crossing under the
  threshold, and the switch rule: z_i under the threshold and — with ``confirm`` — the
  board's word that every robot counted is done, with a majority (agents/board.py).
* ``Report``: an event for the trace, as a part returns it for the actor to publish.

The actor's side of the team layer — the board's clock and pulse, hearing a broadcast, a robot gone,
the broadcast's header, commands, the estimate's reports and the switch — is
agents/actor.py.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import NamedTuple, Protocol, TypeVar

from formation.agents.board import Board
from formation.agents.sequencing import PIEstimator
from formation.transport import messages as m

SEQ_BITS = 24           # a broadcast's seq is incarnation << SEQ_BITS plus its count
MAX_AGE = 0.5           # s: a neighbour's broadcast is extrapolated over at most this age
ABSENT_FOR = 60.0       # s: roles stand free this long for robots not heard lately and not known dead


@dataclass(slots=True)
class Peer:
    x: float
    y: float
    th: float
    v: float
    t: float          # sender's clock at sending
    heard: float      # my clock at receipt
    epoch: int
    z: float
    eta: float
    seq: int


@dataclass(slots=True)
class PathPeer(Peer):
    s: float          # formation centre the neighbour implies, m
    s_dot: float      # m/s


def heard(s: m.State, now: float) -> Peer:
    """The neighbour a broadcast tells of (its clock at sending never after mine)."""
    return Peer(s.x, s.y, s.theta, s.v, min(s.t, now), now, s.epoch, s.z, s.eta, s.seq)


def heard_path(s: m.PathState, now: float) -> PathPeer:
    return PathPeer(s.x, s.y, s.theta, s.v, min(s.t, now), now, s.epoch, s.z, s.eta, s.seq, s.s, s.s_dot)


def age(p: Peer, now: float) -> float:
    """How long ago ``p`` was sent, capped at MAX_AGE (beyond it extrapolating misleads)."""
    return min(max(now - p.t, 0.0), MAX_AGE)


def where(p: Peer, now: float) -> tuple[float, float]:
    """Where a neighbour is now, from its latest broadcast: carried on along its heading
    at its speed, for at most MAX_AGE."""
    a = age(p, now)
    return p.x + p.v * a * math.cos(p.th), p.y + p.v * a * math.sin(p.th)


P = TypeVar("P", bound=Peer)


class Peers(dict[int, P]):
    """robot -> its latest broadcast, in the order first heard; ``rank``: that order (a
    robot forgotten and heard again keeps its place); ``version`` changes when the robots
    in it do."""

    __slots__ = ("rank", "version")

    def __init__(self) -> None:
        super().__init__()
        self.rank: dict[int, int] = {}
        self.version = 0

    def is_news(self, sender: int, seq: int) -> bool:
        p = self.get(sender)
        return p is None or seq > p.seq

    def put(self, sender: int, peer: P) -> None:
        if sender not in self:
            self.version += 1
            if sender not in self.rank:
                self.rank[sender] = len(self.rank)
        self[sender] = peer

    def pop(self, robot: int, *default: P | None) -> P | None:
        if robot in self:
            self.version += 1
        return super().pop(robot, *default)

    def live_items(self, among: frozenset[int], now: float, timeout: float) -> list[tuple[int, P]]:
        """Those of ``among`` heard within ``timeout``, (robot, peer) in the order first heard."""
        return [(j, p) for j, p in self.items() if j in among and now - p.heard <= timeout]

    def live(self, among: frozenset[int], now: float, timeout: float) -> list[P]:
        return [p for _, p in self.live_items(among, now, timeout)]


class Completion:
    """Eq. 11 on one formation: z_i, integrated at every call from my task's state (w_i = 0
    once done) and my neighbours' last z_j, eta_j; and whether it has crossed the
    threshold."""

    __slots__ = ("estimator", "last_t", "crossed")

    def __init__(self, k_z: float) -> None:
        self.estimator = PIEstimator(1.0, k_z)
        self.last_t: float | None = None
        self.crossed = False

    def step(self, now: float, done: bool, peers: Iterable[Peer]) -> float | None:
        """z_i after the time since the last call (None at the first: no interval yet).
        ``peers``: the neighbours on my formation, in a fixed order (the sums' order)."""
        if self.last_t is None:
            self.last_t = now
            return None
        dt = now - self.last_t
        self.last_t = now
        ps = list(peers)
        return self.estimator.step(dt, 0.0 if done else 1.0, [p.z for p in ps], [p.eta for p in ps])

    def crossing(self, z: float, threshold: float) -> bool:
        """True once: the first time z_i is under the threshold."""
        if self.crossed or not z < threshold:
            return False
        self.crossed = True
        return True

    def due(self, threshold: float, confirm: bool, board: Board, epoch: int,
            filled: Callable[[], bool]) -> bool:
        """Switch to the next formation?  z_i under the threshold and, with ``confirm``,
        every robot I still count done, ``filled`` (``roles_filled``) — and I count a
        majority: a robot that died stops counting after the board's stale window, and of
        two sides of a partition only one goes on."""
        if self.estimator.z >= threshold:
            return False
        return not confirm or (board.all_done(epoch) and board.quorum() and filled())


def roles_filled(claims: Mapping[int, int], idle: int, roles: int, absent: int = 0) -> bool:
    """Is every role of a formation of ``roles`` held once (``claims``: holder -> role),
    or none free while a robot is ``idle`` (counted on it without a role; -1: the team
    has gone on past it) or ``absent`` (``Board.lapsed_within``: not counted lately, and not
    known dead — a partition's other side, come back to fill the free roles when it
    heals)?  "Every robot done" alone is not that: a robot without a role is done at
    once, and one that takes the role of a robot it stopped counting is done on the
    others' boards until its new line reaches them."""
    if idle < 0:
        return True
    held = set(claims.values())
    return len(held) == len(claims) and (len(held) >= roles or (idle == 0 and absent == 0))


class Report(NamedTuple):
    """An event for the trace: ``kind`` and its data, in the order given."""

    kind: str
    data: dict[str, int | float | str | bool | None]


Out = Report | m.Negotiate | m.Swap | m.Verdict       # what a part hands the actor to publish


class Outbox(Protocol):
    """Where a part puts what it has to say, in order (a list will do)."""

    def append(self, item: Out, /) -> None: ...
