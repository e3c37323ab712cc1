"""Wire types (transport/messages.py): round trips, strict decoding, finite numbers."""

from __future__ import annotations

import math

import msgspec
import pytest

from formation.transport import messages as m


def state(**over) -> m.State:
    fields = dict(sender=3, team="team", epoch=1, seq=17, t=12.5, x=0.4, y=-1.25, theta=0.3, v=0.15, round=2,
                  mass=m.Mass([0.5, -0.25], 0.75, [1, 4], [m.Sums(to=4, values=[0.25, 0.0], weight=0.5)]),
                  placement=[1.0, 2.0, 0.5, 1.0], placement_origin=0, z=0.6, eta=-0.1,
                  board=[m.Entry(3, 5, 1, 2, True, False, 4, False),
                         m.Entry(1, 2, 1, 2, False, True, -1, True)])
    fields.update(over)
    return m.State(**fields)


def pose(**over) -> m.Pose:
    fields = dict(robot=2, t=1.0, x=0.5, y=0.25, theta=-3.0)
    fields.update(over)
    return m.Pose(**fields)


EXAMPLES = [
    state(),
    m.Negotiate(sender=5, team="team", epoch=2, to=1, role=3, d=0.42, done=False, nonce=9),
    m.Verdict(sender=1, team="team", epoch=2, to=5, role=3, winner=1, nonce=9),
    pose(),
    m.Neighbours(robot=0, t=3.5, ids=[1, 2, 5]),
    m.Command(sender=4, t=2.0, v=-0.2, omega=1.5),
    m.Report(sender=4, t=2.0, kind="role", epoch=0, data={"role": 2, "by": "hungarian", "d": 0.1,
                                                           "ok": True, "none": None}),
    m.Report(sender=4, t=2.0, kind="switch", epoch=1),
    m.Control(kind="stop", t=100.0),
]


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda x: type(x).__name__)
def test_round_trip(msg: m.Message) -> None:
    out = m.decode(m.encode(msg))
    assert type(out) is type(msg)
    assert out == msg


# the bytes of one State and one PathState as the wire carries them (MessagePack arrays, the
# tag first): fixed, so that a change of the structs that changes the wire fails here
STATE_BYTES = bytes.fromhex(
    "dc0012a5737461746503a47465616d0111cb4029000000000000cb3fd999999999999acbbff4000000000000cb3fd333"
    "3333333333cb3fc3333333333333029492cb3fe0000000000000cbbfd0000000000000cb3fe800000000000092010590"
    "94cb3ff0000000000000cb4000000000000000cb3fe0000000000000cb3ff000000000000000cb3fe3333333333333cb"
    "bfb999999999999a929903050102c3c204c2c09901020102c2c3ffc39301cb3fe0000000000000cbbfe0000000000000"
    "940c95070005000091920cc4010a91920409")
PATH_STATE_BYTES = bytes.fromhex(
    "dc0011aa706174685f737461746502a47465616d0009cb400a000000000000cb3ff8000000000000cb3fe00000000000"
    "00cbbfe8000000000000cb3fb999999999999acb4010000000000000cb3fb851eb851eb852cb3ff0000000000000cb3f"
    "e999999999999acb3fa999999999999a919902070000c2c201c3c0c0")


def test_the_broadcasts_wire_bytes_are_fixed() -> None:
    s = m.State(3, "team", 1, 17, 12.5, 0.4, -1.25, 0.3, 0.15, 2, m.Mass([0.5, -0.25], 0.75, [1, 5], []),
                [1.0, 2.0, 0.5, 1.0], 0, 0.6, -0.1,
                [m.Entry(3, 5, 1, 2, True, False, 4, False),
                 m.Entry(1, 2, 1, 2, False, True, -1, True, start=(1, 0.5, -0.5))],
                m.Pulse(12, [7, 0, 5, 0, 0], [(12, bytes([0b1010]))], [(4, 9)]))
    p = m.PathState(2, "team", 0, 9, 3.25, 1.5, 0.5, -0.75, 0.1, 4.0, 0.095, 1.0, 0.8, 0.05,
                    [m.Entry(2, 7, 0, 0, False, False, 1, True)])
    assert m.encode(s) == STATE_BYTES and m.encode(p) == PATH_STATE_BYTES
    assert m.decode(STATE_BYTES) == s and m.decode(PATH_STATE_BYTES) == p


def test_both_broadcasts_open_with_the_header() -> None:
    header = m.Header.__struct_fields__
    assert len(header) == 9
    for kind in (m.State, m.PathState):
        assert issubclass(kind, m.Header) and kind.__struct_fields__[:9] == header


def test_tags_tell_the_types_apart() -> None:
    # same field layout would otherwise be ambiguous: the tag decides
    c = m.Command(sender=1, t=0.0, v=0.0, omega=0.0)
    assert isinstance(m.decode(m.encode(c)), m.Command)
    assert msgspec.msgpack.decode(m.encode(c))[0] == "cmd"


def test_sender_of() -> None:
    assert m.sender_of(state()) == 3
    assert m.sender_of(EXAMPLES[1]) == 5
    assert m.sender_of(pose()) is None
    assert m.sender_of(m.Control(kind="stop", t=0.0)) is None


def test_messages_are_frozen() -> None:
    s = state()
    with pytest.raises(AttributeError):
        s.x = 1.0  # type: ignore[misc]


@pytest.mark.parametrize("payload", [
    b"",
    b"\xc1",                                          # never-used msgpack byte
    b"garbage, not msgpack at all",
    m.encode(state())[:-5],                           # truncated
    m.encode(pose())[:3],
    msgspec.msgpack.encode(["nope", 1, 2, 3]),        # unknown tag
    msgspec.msgpack.encode({"x": 1.0}),               # not a tagged array
    msgspec.msgpack.encode(["pose", 2, 1.0, "a", 0.0, 0.0]),   # wrong type
    msgspec.msgpack.encode(["pose", 2, 1.0]),         # missing fields
    msgspec.msgpack.encode(42),
    m.encode(pose()) + b"\x00",                      # trailing bytes
], ids=["empty", "reserved-byte", "text", "truncated-state", "truncated-pose", "unknown-tag",
        "map", "wrong-type", "missing-fields", "int", "trailing"])
def test_undecodable_payloads_are_rejected(payload: bytes) -> None:
    with pytest.raises(m.Rejected) as exc:
        m.decode(payload)
    assert exc.value.reason == "undecodable"
    assert isinstance(exc.value, ValueError)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("build", [
    lambda b: state(x=b),
    lambda b: state(theta=b),
    lambda b: state(z=b),
    lambda b: state(eta=b),
    lambda b: state(t=b),
    lambda b: state(placement=[0.0, b, 0.0, 1.0]),
    lambda b: state(mass=m.Mass([1.0, b], 1.0, [1], [])),
    lambda b: state(mass=m.Mass([1.0, 1.0], 1.0, [1], [m.Sums(to=1, values=[1.0, 1.0], weight=b)])),
    lambda b: state(board=[m.Entry(3, 5, 1, 2, True, False, 4, False, start=(1, b, 0.0))]),
    lambda b: pose(x=b),
    lambda b: pose(y=b),
    lambda b: pose(theta=b),
    lambda b: pose(t=b),
], ids=["state.x", "state.theta", "state.z", "state.eta", "state.t", "state.placement", "state.mass.values",
        "state.mass.off", "state.board.start", "pose.x", "pose.y", "pose.theta", "pose.t"])
def test_non_finite_numbers_are_rejected(build, bad: float) -> None:
    payload = m.encode(build(bad))        # the encoder writes them; the receiver must refuse them
    with pytest.raises(m.Rejected) as exc:
        m.decode(payload)
    assert exc.value.reason == "non-finite"


def test_a_broadcast_with_lists_no_team_sends_is_rejected() -> None:
    """A pulse's set, its deaths, or the receivers of its sums, past a team of 8192 robots
    (or more deaths than a robot tells at once): refused before anything of it is believed."""
    huge = m.Pulse(3, [0] * 5, [(3, b"\xff" * (m.MAX_SET_BYTES + 1))])
    no_such_robot = m.Pulse(3, [0] * 5, [], [(m.MAX_ROBOTS, 2)])
    many_dead = m.Pulse(3, [0] * 5, [], [(r, 2) for r in range(m.MAX_DEAD + 1)])
    for msg in (state(pulse=huge), state(pulse=no_such_robot), state(pulse=many_dead),
                state(mass=m.Mass([1.0, 1.0], 1.0, list(range(9000)), []))):
        with pytest.raises(m.Rejected) as exc:
            m.decode(m.encode(msg))
        assert exc.value.reason == "oversized"
    assert m.decode(m.encode(state(pulse=m.Pulse(3, [0] * 5, [(3, b"\xff" * 16)])))).pulse is not None


def test_opposite_infinities_do_not_cancel() -> None:
    with pytest.raises(m.Rejected, match="non-finite"):
        m.decode(m.encode(state(x=math.inf, y=-math.inf)))


@pytest.mark.parametrize("msg", [
    m.Negotiate(sender=5, team="team", epoch=2, to=1, role=3, d=math.nan, done=False, nonce=9),
    m.Command(sender=4, t=2.0, v=math.inf, omega=0.0),
    m.Neighbours(robot=0, t=math.nan, ids=[]),
    m.Report(sender=4, t=2.0, kind="x", epoch=0, data={"d": math.inf}),
    m.Control(kind="stop", t=math.nan),
], ids=lambda x: type(x).__name__)
def test_other_messages_reject_non_finite_numbers_too(msg: m.Message) -> None:
    with pytest.raises(m.Rejected, match="non-finite"):
        m.decode(m.encode(msg))


def test_large_but_finite_values_pass() -> None:
    s = state(x=1e6, y=-1e6, t=1e5)
    assert m.decode(m.encode(s)) == s


def test_new_fields_with_defaults_decode_old_payloads() -> None:
    """Schema evolution: a Report written without ``data`` decodes with the default."""
    old = msgspec.msgpack.encode(["report", 1, 0.5, "switch", 2])
    r = m.decode(old)
    assert isinstance(r, m.Report) and r.data == {}


def test_a_board_line_without_a_start_position_decodes_as_before() -> None:
    """``Entry.start`` came later: a line of the eight old fields decodes with None, and
    None is what goes out unless the robot uses the team view."""
    old = msgspec.msgpack.encode([3, 5, 1, 2, True, False, 4, False])
    e = msgspec.msgpack.decode(old, type=m.Entry)
    assert e.start is None and e.role == 4
    with_start = m.Entry(3, 5, 1, 2, True, False, 4, False, start=(1, 0.5, -0.25))
    assert msgspec.msgpack.decode(msgspec.msgpack.encode(with_start), type=m.Entry) == with_start


def test_what_a_receiver_could_not_compute_with_is_refused_at_decode() -> None:
    """Found by the hostile-traffic test (tests/test_hostile_zenoh.py): a finite but huge
    position crashed a robot (its square overflows), a report whose data names a trace
    event's own fields crashed the world, and a topology can name any id."""
    huge = m.Pose(0, 1.0, 1e308, 0.0, 0.0)
    with pytest.raises(m.Rejected, match="non-finite"):
        m.decode(m.encode(huge))
    assert m.decode(m.encode(m.Pose(0, 1.0, 1e12, 0.0, 0.0))).x == 1e12
    for bad, why in ((m.Neighbours(0, 1.0, [1, -1]), "bad-ids"), (m.Neighbours(0, 1.0, [m.MAX_ROBOTS]), "bad-ids"),
                     (m.Control("halt", 1.0), "bad-kind"), (m.Report(0, 1.0, "role", 0, {"epoch": 3}), "bad-report")):
        with pytest.raises(m.Rejected) as exc:
            m.decode(m.encode(bad))
        assert exc.value.reason == why, bad


def test_every_key_kind_the_code_publishes_or_subscribes_is_in_the_layout() -> None:
    """tests/test_hostile_zenoh.py attacks every kind of transport/bus.py's LAYOUT: a kind
    used anywhere in the code (``key(team, "kind", ...)``) must be listed there."""
    import re
    from pathlib import Path

    from formation.transport.bus import LAYOUT

    root = Path(__file__).resolve().parents[1]
    used = set()
    for d in ("agents", "world", "transport", "tools"):
        for f in (root / d).rglob("*.py"):
            used |= set(re.findall(r"\bkey\([^,()]+,\s*\"([a-z0-9]+)\"", f.read_text()))
    assert used and used <= {kk.kind for kk in LAYOUT}, used - {kk.kind for kk in LAYOUT}
