"""Every wire type of the framework, one tagged union, MessagePack on the wire.

Robot-to-robot messages (``State``, ``PathState``, ``Negotiate``, ``Swap``, ``Verdict``) carry the
sender id, the team name and the formation epoch; they travel on ``formation/<team>/r2r/<sender>``
and are subject to the radio range and the injected network faults.  The two periodic
broadcasts open with the same fields, ``Header``: a subclass's fields follow its base's,
so the bytes are those of one flat array, the tag first.  The others are the
local links between a robot and the physics process (observations, topology, commands,
reports) and travel reliably.

Schema evolution: new fields only with defaults.  Units are SI (m, rad, s).
"""

from __future__ import annotations

import operator

import msgspec


class Entry(msgspec.Struct, frozen=True, array_like=True):
    """One robot's line of the team board, gossiped hop by hop (see agents/board.py).

    Only the robot ``robot`` writes it; a higher ``version`` replaces a lower one.
    ``start`` is written only by robots that assign roles from the whole team's view
    (``[placement] view = "team"``); None costs one byte on the wire."""

    robot: int            # the robot whose line this is (its only writer)
    version: int          # the writer's count of its changes to the line
    epoch: int            # formation index the robot is on
    round: int            # consensus round it is in (0 = centroid, r >= 1 = power iteration r)
    stable: bool          # its estimate of that round has settled
    more: bool            # it wants another power iteration after this round
    role: int             # role (index into the formation's points) it claims, -1 = none
    done: bool            # its task of this formation is done (latched, eq. 11's w_i = 0)
    start: tuple[int, float, float] | None = None   # (epoch k, x, y): where it stood, m, when it
                                                     # began agreeing on formation k


class Pulse(msgspec.Struct, frozen=True, array_like=True):
    """Who is live, period by period (agents/board.py, "the pulse"): a set of robot ids
    per period of the robots' clocks, merged by OR hop by hop."""

    period: int                    # the sender's current period
    digests: list[int]             # digests[i]: the sender's set of period - i, modulo a prime
    sets: list[tuple[int, bytes]]  # (period, set): bit r of the little-endian bytes is robot r;
                                   # only the sets a neighbour of the sender lacks
    dead: list[tuple[int, int]] = []   # (robot, since): found dead by a radio neighbour, no bit
                                       # from period since on (agents/deaths.py); told for a while


class Sums(msgspec.Struct, frozen=True, array_like=True):
    """Running sums of ratio consensus sent on the link to ``to`` (value vector, weight)."""

    to: int                        # the receiving robot's id
    values: list[float]            # running sum of the value vector
    weight: float                  # running sum of the weight


class Mass(msgspec.Struct, frozen=True, array_like=True):
    """The running sums of ratio consensus in one broadcast (agents/agreement.py, ``pack``):
    each receiver in ``to`` gets the sums (``values``, ``weight``), except those with a
    sum of their own in ``off`` (a link that joined the round late, or was left out of
    some steps).  Every link used since the round began carries the same sums, so a
    broadcast costs a few bytes per neighbour, not a sum per neighbour."""

    values: list[float]            # running sum of the value vector
    weight: float                  # running sum of the weight
    to: list[int]                  # ids of the robots these sums are for
    off: list[Sums]                # robots with sums of their own instead


class Header(msgspec.Struct, frozen=True, array_like=True):
    """What every periodic broadcast opens with (``State``, ``PathState``)."""

    sender: int                    # robot id, the one the key names
    team: str                      # team name, the one the key names
    epoch: int                     # formation index the sender is on
    seq: int                       # per-sender counter, increases by one per broadcast
    t: float                       # sender's clock when sent, s
    x: float                       # sender's own position estimate, world frame, m
    y: float                       # world frame, m
    theta: float                   # heading, rad
    v: float                       # commanded forward speed, m/s


class State(Header, frozen=True, tag="state", array_like=True):
    """A robot's periodic broadcast to its radio neighbours."""

    round: int                     # consensus instance the sums belong to (epoch, round)
    mass: Mass | None              # running sums to the intended receivers (None: none)
    placement: list[float]         # agreed [cx, cy, qx, qy] once known (+ [1.0]: moved onto a body), else []
    placement_origin: int          # lowest robot id whose placement this is, -1 = none
    z: float                       # eq. 11 estimate of the share not yet done
    eta: float                     # eq. 11 integrator state
    board: list[Entry]             # what the sender knows of the team (a part of it)
    pulse: Pulse | None = None     # who the sender knows to be live


class Negotiate(msgspec.Struct, frozen=True, tag="negotiate", array_like=True):
    """Algorithm 1: ``sender`` asks ``to`` to settle who keeps ``role``."""

    sender: int                    # robot id, the one the key names
    team: str                      # team name
    epoch: int                     # formation index
    to: int                        # the robot asked
    role: int                      # index into the formation's points
    d: float                       # sender's distance to the role's point, m
    done: bool                     # sender already stands at the point
    nonce: int                     # the sender's count of its requests, echoed by the Verdict


class Swap(msgspec.Struct, frozen=True, tag="swap", array_like=True):
    """``sender`` (holding ``mine``, -1: none) offers ``to`` (holding ``yours``) to trade
    roles; ``gain`` is the sender's share of what the trade saves: d(sender, mine)^2 -
    d(sender, yours)^2, m^2 (agents/assignment.py, swap_gain).  Answered by a ``Verdict``
    on ``yours``: ``winner`` = the sender when the trade is made, -1 when not."""

    sender: int                    # robot id, the one the key names
    team: str                      # team name
    epoch: int                     # formation index
    to: int                        # the robot asked
    mine: int                      # the sender's role, -1 = none
    yours: int                     # the role of ``to``
    gain: float                    # m^2
    nonce: int                     # the sender's count of its requests, echoed by the Verdict
    stuck: bool = False            # the sender came no nearer its point for a while: a robot done
                                   # on ``yours`` may trade too (agents/negotiation.py, STUCK_AFTER)


class Verdict(msgspec.Struct, frozen=True, tag="verdict", array_like=True):
    """The answer to a ``Negotiate`` (``winner`` keeps ``role``; -1: no conflict) or to a
    ``Swap`` (``winner`` = the asker: traded); or, unasked (``nonce`` -1, ``winner`` -2), word
    that a dead robot's body lies on ``role``'s point, to a robot that claims it."""

    sender: int                    # robot id, the one the key names
    team: str                      # team name
    epoch: int                     # formation index
    to: int                        # the robot that asked
    role: int                      # the role asked about (a Swap's ``yours``)
    winner: int                    # robot id, -1 or -2 (see above)
    nonce: int                     # the request's nonce


BODY_HOLDS = -2     # Verdict.winner: a body holds the role (agents/roles.py, "word of a body")


class Pose(msgspec.Struct, frozen=True, tag="pose", array_like=True):
    """World -> robot: one noisy observation of the robot's own pose (overhead camera)."""

    robot: int                     # the robot observed, the one the key names
    t: float                       # world's clock when taken, s
    x: float                       # world frame, m
    y: float                       # world frame, m
    theta: float                   # heading, rad
    # proximity sensor: [x, y] of the other robots within sensing.proximity (world frame,
    # same noise as the pose) — it works without radio, so a robot sees a crashed or
    # cut-off robot that it cannot hear
    nearby: list[list[float]] = []


class Neighbours(msgspec.Struct, frozen=True, tag="nbrs", array_like=True):
    """World -> robot: the robots within radio range of ``robot`` at ``t``."""

    robot: int                     # the one the key names
    t: float                       # world's clock, s
    ids: list[int]                 # the other robots in range, in increasing order


class Command(msgspec.Struct, frozen=True, tag="cmd", array_like=True):
    """Robot -> world: wheel command, held until the next one (or the world's timeout)."""

    sender: int                    # robot id, the one the key names
    t: float                       # sender's clock when sent, s
    v: float                       # m/s
    omega: float                   # rad/s


class Report(msgspec.Struct, frozen=True, tag="report", array_like=True):
    """Robot -> world: an event for the trace (role taken/lost, negotiation, switch, ...)."""

    sender: int                    # robot id, the one the key names
    t: float                       # sender's clock when sent, s
    kind: str                      # the trace event's kind ("stats": the sender's counters, not traced)
    epoch: int                     # formation index the sender is on
    data: dict[str, int | float | str | bool | None] = {}   # the event's own fields


class Hello(msgspec.Struct, frozen=True, tag="hello", array_like=True):
    """Robot process -> world, periodically: I am up, with this clock speed."""

    sender: int                    # robot id, the one the key names
    t: float                       # sender's clock when sent, s
    speed: float                   # the process's clock runs this many times real time
    pid: int                       # the process's OS process id


class Control(msgspec.Struct, frozen=True, tag="control", array_like=True):
    """World -> all robots: run-level control (``stop`` ends the robots' actors; ``estop``,
    from any process of the team — the recorder, an agent's Ctrl-C, ``formation estop`` —
    has every robot command zero first: docs/ros2.md)."""

    kind: str                      # one of CONTROL_KINDS
    t: float                       # world's clock when sent, s


class PathState(Header, frozen=True, tag="path_state", array_like=True):
    """A path-following robot's periodic broadcast (Section V, agents/path_robot.py)."""

    s: float                       # formation centre it implies: virtual vehicle's arc length
                                   # minus its along-path offset (eq. 17's s_j - s_dij part), m
    s_dot: float                   # its rate, m/s
    started: float                 # sender's clock when its current formation began (the switch), s
    z: float                       # eq. 11 estimate of the share not yet done
    eta: float                     # eq. 11 integrator state
    board: list[Entry]             # what the sender knows of the team (a part of it)
    pulse: Pulse | None = None     # who the sender knows to be live


Message = State | Negotiate | Swap | Verdict | Pose | Neighbours | Command | Report | Hello | Control | PathState
ROBOT_TO_ROBOT = (State, Negotiate, Swap, Verdict)
RADIO = (*ROBOT_TO_ROBOT, PathState)          # what may travel on formation/<team>/r2r/<id>
# each key kind carries its own message types: anything else on it is forged ("wrong-key")
KINDS_ON_KEY: dict[str, tuple[type, ...]] = {
    "r2r": RADIO, "pose": (Pose,), "nbrs": (Neighbours,), "control": (Control,),
    "cmd": (Command,), "report": (Report,), "hello": (Hello,)}


def kinds_on(k: str) -> tuple[type, ...]:
    """The message types a receiver accepts on key ``k`` (empty: none)."""
    return KINDS_ON_KEY.get(k.split("/", 3)[2] if k.count("/") >= 2 else "", ())

_encoder = msgspec.msgpack.Encoder()
_decoder = msgspec.msgpack.Decoder(Message)


def encode(msg: Message) -> bytes:
    return _encoder.encode(msg)


class Rejected(ValueError):
    """A message that failed to decode or validate; ``reason`` is a short tag for counters."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


LIMIT = 1e15              # no pose, time, speed or estimate is this large in magnitude
_LIMIT_SQ = LIMIT * LIMIT


def _sq(xs) -> float:
    return sum(map(operator.mul, xs, xs))


def _ok(sq: float) -> bool:
    # ``sq``: the sum of the squares of a message's floats.  NaN fails the comparison, an
    # infinity or a value beyond LIMIT makes it too large, and no sum of squares cancels:
    # one comparison checks them all ("non-finite": nothing a receiver could compute with —
    # 1e308 is finite, but its square is not)
    return sq < _LIMIT_SQ


MAX_MESSAGE = 1200        # bytes: a robot's radio message fits one datagram whole
MAX_SET_BYTES = 1024      # a pulse's set: robot ids up to 8191
MAX_ROBOTS = 8 * MAX_SET_BYTES     # robot ids are 0 .. MAX_ROBOTS - 1
CONTROL_KINDS = ("start", "stop", "estop")   # estop: every robot commands zero now, and ends
EVENT_FIELDS = frozenset({"type", "t", "robot", "kind", "epoch"})   # a trace event's own (world/trace.py)


MAX_PULSE = 16            # a pulse's digests, and its sets: at most this many of each
MAX_DEAD = 64             # a pulse's deaths told (a robot tells those it learned in the last 2 s)


def _pulse_ok(p: Pulse | None) -> bool:
    return p is None or (len(p.digests) <= MAX_PULSE and len(p.sets) <= MAX_PULSE
                         and all(len(b) <= MAX_SET_BYTES for _, b in p.sets)
                         and len(p.dead) <= MAX_DEAD and all(0 <= r < MAX_ROBOTS for r, _ in p.dead))


def _fits(s: State | PathState) -> bool:
    """A broadcast's lists within what a team of up to MAX_ROBOTS robots sends."""
    if isinstance(s, State) and s.mass is not None and (len(s.mass.to) > MAX_ROBOTS or len(s.mass.off) > MAX_ROBOTS):
        return False
    return _pulse_ok(s.pulse)


def _header(h: Header) -> float:
    return h.t * h.t + h.x * h.x + h.y * h.y + h.theta * h.theta + h.v * h.v


def _finite_state(s: State) -> bool:
    acc = _header(s) + s.z * s.z + s.eta * s.eta + _sq(s.placement)
    if s.mass is not None:
        acc += _sq(s.mass.values) + s.mass.weight * s.mass.weight
        for sm in s.mass.off:
            acc += _sq(sm.values) + sm.weight * sm.weight
    return _ok(acc + _board_sq(s.board))


def _board_sq(board: list[Entry]) -> float:
    """The squares of a broadcast's board lines' floats (the starts' x and y)."""
    acc = 0.0
    for e in board:
        if e.start is not None:
            acc += e.start[1] * e.start[1] + e.start[2] * e.start[2]
    return acc


_FINITE = {
    State: _finite_state,
    Negotiate: lambda n: _ok(n.d * n.d),
    Swap: lambda s: _ok(s.gain * s.gain),
    Verdict: lambda v: True,
    Pose: lambda p: _ok(p.t * p.t + p.x * p.x + p.y * p.y + p.theta * p.theta + sum(_sq(q) for q in p.nearby)),
    Neighbours: lambda n: _ok(n.t * n.t),
    Command: lambda c: _ok(c.t * c.t + c.v * c.v + c.omega * c.omega),
    Report: lambda r: _ok(r.t * r.t + _sq([v for v in r.data.values() if isinstance(v, float)])),
    Hello: lambda h: _ok(h.t * h.t + h.speed * h.speed),
    Control: lambda c: _ok(c.t * c.t),
    PathState: lambda p: _ok(_header(p) + p.s * p.s + p.s_dot * p.s_dot + p.started * p.started + p.z * p.z
                             + p.eta * p.eta + _board_sq(p.board)),
}


def decode(payload: bytes) -> Message:
    """Decode and validate one payload; raises ``Rejected`` with a reason tag."""
    try:
        msg = _decoder.decode(payload)
    except msgspec.DecodeError as exc:
        raise Rejected("undecodable", str(exc)) from None
    if not _FINITE[type(msg)](msg):
        raise Rejected("non-finite")
    if isinstance(msg, (State, PathState)) and not _fits(msg):
        raise Rejected("oversized")
    if type(msg) in _CHECKS and (why := _CHECKS[type(msg)](msg)) is not None:
        raise Rejected(why)
    return msg


# what else a local link's message must be: ids of robots, a known control, a report
# whose data does not name the trace event's own fields
_CHECKS = {
    Neighbours: lambda n: None if len(n.ids) <= MAX_ROBOTS and all(0 <= i < MAX_ROBOTS for i in n.ids)
    else "bad-ids",
    Control: lambda c: None if c.kind in CONTROL_KINDS else "bad-kind",
    Report: lambda r: "bad-report" if EVENT_FIELDS.intersection(r.data) else None,
}


def sender_of(msg: Message) -> int | None:
    """The robot a message claims to come from (None for world messages)."""
    if isinstance(msg, (State, Negotiate, Swap, Verdict, Command, Report, Hello)):
        return msg.sender
    return None
