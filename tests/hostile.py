"""Hostile payloads for a live run, and what each receiver must make of them.

``Attack`` makes random, mutated and forged payloads for every key of the layout
(transport/bus.py, ``LAYOUT``) and says, for each, which receivers get it and under which
reason each must count it (``verdict``; None: a well-formed message a receiver takes).
The receivers' checks are restated here from their contract — decode, the key's message
kinds, the sender the key names, team, epoch, ids within the team — so that the test
checks the processes against it, not against themselves.
"""

from __future__ import annotations

import math
import random
from collections.abc import Iterator
from dataclasses import dataclass

import msgspec
import msgspec.inspect as mi

from formation.transport import messages as m
from formation.transport.auth import CTR_LEN, OVERHEAD, AuthBus
from formation.transport.bus import LAYOUT, Counters, KeyKind, robot_of

TEAM = "team"
MESSAGES: tuple[type, ...] = m.Message.__args__   # every wire type (a new one is covered)
WORLD = -1                                        # the world, as a receiver
# reasons whose count ``expected`` bounds from above: a robot drops a radio message from a
# robot it takes for gone (a silence, a stall) before it judges its kind ("unexpected")
UPPER = frozenset({"unexpected"})


def _sample(t: mi.Type, rng: random.Random) -> object:
    """A plain value of msgspec type ``t``: a well-formed default for any wire type."""
    if isinstance(t, mi.IntType):
        return 0
    if isinstance(t, mi.FloatType):
        return 0.0
    if isinstance(t, mi.StrType):
        return TEAM
    if isinstance(t, mi.BoolType):
        return False
    if isinstance(t, mi.BytesType):
        return b""
    if isinstance(t, (mi.ListType, mi.DictType)):
        return [] if isinstance(t, mi.ListType) else {}
    if isinstance(t, mi.TupleType):
        return tuple(_sample(x, rng) for x in t.item_types)
    if isinstance(t, mi.UnionType):
        return None if any(isinstance(x, mi.NoneType) for x in t.types) else _sample(t.types[0], rng)
    if isinstance(t, mi.StructType):
        return t.cls(*(_sample(f.type, rng) for f in t.fields))
    return None


def sample(cls: type, rng: random.Random) -> msgspec.Struct:
    return _sample(mi.type_info(cls), rng)  # type: ignore[return-value]


def _absurd(t: mi.Type, value: object, n: int, rng: random.Random) -> object:
    """``value`` of type ``t`` made absurd: NaN/inf, ids far outside the team, huge lists."""
    if isinstance(t, mi.FloatType):
        return rng.choice([math.nan, math.inf, -math.inf, 1e308, -1e308])
    if isinstance(t, mi.IntType):
        return rng.choice([-1, -(2 ** 31), n, n + 7, 2 ** 40])
    if isinstance(t, mi.StrType):
        return rng.choice(["", "x" * rng.randrange(100, 2000), "tëam\x00"])
    if isinstance(t, mi.ListType):
        item = value[0] if value else _sample(t.item_type, rng)   # type: ignore[index]
        if isinstance(t.item_type, mi.IntType) and rng.random() < 0.5:
            item = rng.choice([-1, n + 7, m.MAX_ROBOTS, 2 ** 40])   # ids outside the team
        return [item] * rng.randrange(200, 2000)
    if isinstance(t, mi.DictType):        # (a report's data may name a trace event's own fields)
        return {f"k{i}": i for i in range(rng.randrange(100, 500))} | {rng.choice(sorted(m.EVENT_FIELDS)): 1}
    if isinstance(t, mi.BoolType):
        return not value
    return value


@dataclass
class Target:
    key: str
    kind: KeyKind
    receivers: list[int]            # robot ids, or WORLD


def targets(n: int) -> list[Target]:
    """Every key of the layout — each robot's, one beyond the team, a negative one — and
    who subscribes to it while the clock runs: radio range covers the team (every robot
    process subscribes to every other robot's radio key), one robot per process."""
    out = []
    for kk in LAYOUT:
        for i in ([*range(n), n + 3, -1] if kk.per_robot else [None]):
            k = f"formation/{TEAM}/{kk.kind}" + ("" if i is None else f"/{i}")
            member = i is not None and 0 <= i < n
            recv: list[int] = {
                "radio": [r for r in range(n) if r != i] if member else [],
                "robot": [i] if member else [],
                "robots": list(range(n)),
                "world": [] if kk.until_start else [WORLD],
                "nobody": [],
            }[kk.to]
            out.append(Target(k, kk, recv))
    return out


class Attack:
    """The payloads of one attack; ``expected``: per reason, what the receivers must count."""

    def __init__(self, n: int, n_formations: int, recorded: list[tuple[str, bytes]], seed: int,
                 team_key: bytes | None) -> None:
        self.n, self.n_formations, self.team_key = n, n_formations, team_key
        self.rng = random.Random(seed)
        self.targets = targets(n)
        self.recorded: dict[str, list[bytes]] = {}
        for k, p in recorded:
            self.recorded.setdefault(k, []).append(p)
        self.seen = {(k, p) for k, p in recorded}
        # the messages themselves (without their seal), by type, for mutations and forgeries
        strip = OVERHEAD if team_key is not None else 0
        self.bodies: dict[type, list[bytes]] = {}
        for _, p in recorded:
            body = p[:-strip] if strip else p
            self.bodies.setdefault(type(m.decode(body)), []).append(body)
        self.expected: dict[str, int] = {}
        self.accepted = 0                      # well-formed forgeries some receiver takes
        self.sent = 0
        self.delivered = 0                     # payloads x receivers
        self.by_kind: dict[str, int] = {}
        self.outsider = AuthBus(_Null(), bytes(range(100, 132))) if team_key is not None else None

    # -- what the receivers make of it --
    def verdict(self, k: str, payload: bytes, receiver: int) -> str | None:
        if self.team_key is not None:
            return "replay" if (k, payload) in self.seen else "bad-mac"
        try:
            msg = m.decode(payload)
        except m.Rejected as exc:
            return exc.reason
        if not isinstance(msg, m.kinds_on(k)):
            return "wrong-key"
        named = robot_of(k)
        if receiver == WORLD:
            s = m.sender_of(msg)
            if s is None or s != named or not 0 <= s < self.n:
                return "wrong-sender"
            return None
        if isinstance(msg, m.RADIO):
            if msg.sender != named or msg.sender == receiver:
                return "wrong-sender"
            if msg.team != TEAM:
                return "wrong-team"
            if not 0 <= msg.epoch <= self.n_formations:
                return "bad-epoch"
            # the formation-switching robot (the scenario has no path) takes no path broadcast
            # — unless it drops it first, from a sender it takes for gone: see ``UPPER``
            return "unexpected" if isinstance(msg, m.PathState) else None
        if isinstance(msg, (m.Pose, m.Neighbours)) and msg.robot != receiver:
            return "wrong-sender"
        return None

    # -- the payloads --
    def payloads(self, count: int) -> Iterator[tuple[str, bytes]]:
        makers = [(self._random, 25), (self._mutated, 30), (self._wrong_type, 15), (self._forged, 25)]
        if self.team_key is not None:
            makers.append((self._keyed, 20))
        fns, weights = zip(*makers)
        for i in range(count):
            t = self.targets[i % len(self.targets)]
            fn = self.rng.choices(fns, weights)[0]
            p = fn(t)
            if self.team_key is None:
                p = self._harmless(t, p)
            self.sent += 1
            self.by_kind[t.kind.kind] = self.by_kind.get(t.kind.kind, 0) + 1
            for r in t.receivers:
                self.delivered += 1
                why = self.verdict(t.key, p, r)
                if why is None:
                    self.accepted += 1
                else:
                    self.expected[why] = self.expected.get(why, 0) + 1
            yield t.key, p

    def _random(self, t: Target) -> bytes:
        rng = self.rng
        return rng.randbytes(rng.choice([0, 1, 2, rng.randrange(3, 64), rng.randrange(64, 4096)]))

    def _real(self, t: Target) -> bytes:
        """A recorded payload of this key, else of its kind, else any."""
        own = self.recorded.get(t.key)
        if own:
            return self.rng.choice(own)
        same = [p for k, ps in self.recorded.items() if k.split("/")[2] == t.kind.kind for p in ps]
        return self.rng.choice(same or [p for ps in self.recorded.values() for p in ps])

    def _mutated(self, t: Target) -> bytes:
        rng, p = self.rng, bytearray(self._real(t))
        how = rng.randrange(4)
        if how == 0 and p:                             # bit flips
            for _ in range(rng.randrange(1, 9)):
                i = rng.randrange(len(p))
                p[i] ^= 1 << rng.randrange(8)
        elif how == 1:                                 # truncated
            del p[rng.randrange(len(p) + 1):]
        elif how == 2:                                 # extended
            p += rng.randbytes(rng.randrange(1, 512))
        else:                                          # two fields swapped (the untyped array)
            body = bytes(p[:-OVERHEAD]) if self.team_key is not None else bytes(p)
            try:
                arr = msgspec.msgpack.decode(body)
            except msgspec.DecodeError:
                arr = None
            if isinstance(arr, list) and len(arr) > 2:
                i, j = rng.sample(range(1, len(arr)), 2)
                arr[i], arr[j] = arr[j], arr[i]
                new = msgspec.msgpack.encode(arr)
                return new + bytes(p[len(body):])
            p.reverse()
        return bytes(p)

    def _message(self, cls: type) -> msgspec.Struct:
        """A real message of this type if one was recorded, else a well-formed default."""
        bodies = self.bodies.get(cls)
        return m.decode(self.rng.choice(bodies)) if bodies else sample(cls, self.rng)

    def _wrong_type(self, t: Target) -> bytes:
        ok = m.kinds_on(t.key)
        cls = self.rng.choice([c for c in MESSAGES if c not in ok])
        return self._safe(self._named(self._message(cls), t))

    def _named(self, msg: msgspec.Struct, t: Target) -> msgspec.Struct:
        """``msg`` claiming the sender (or robot) the key names, of the team."""
        i = robot_of(t.key)
        fields = msgspec.structs.fields(msg)
        change: dict[str, object] = {}
        for f in fields:
            if f.name in ("sender", "robot") and i is not None:
                change[f.name] = i
            if f.name == "team":
                change["team"] = TEAM
        return msgspec.structs.replace(msg, **change)

    def _forged(self, t: Target) -> bytes:
        rng = self.rng
        ok = m.kinds_on(t.key) or MESSAGES
        msg = self._named(self._message(rng.choice(ok)), t)
        info = mi.type_info(type(msg))
        fields = [f for f in info.fields]
        how = rng.randrange(4)
        if how == 0:                                   # another sender than the key's
            name = next((f.name for f in fields if f.name in ("sender", "robot")), None)
            if name is not None:
                msg = msgspec.structs.replace(msg, **{name: rng.choice([-1, self.n, 2 ** 40, rng.randrange(self.n)])})
        elif how in (1, 2):                            # absurd values in one or more fields
            for f in rng.sample(fields, rng.randrange(1, min(3, len(fields)) + 1)):
                msg = msgspec.structs.replace(msg, **{f.name: _absurd(f.type, getattr(msg, f.name), self.n, rng)})
        # how == 3: the message as it is, of the right sender: an outsider's well-formed forgery
        return self._safe(msg)

    def _harmless(self, t: Target, p: bytes) -> bytes:
        """A payload a receiver takes, as ``_safe`` leaves it: a mutation can make a "stop"
        or another topology as well as a forgery can."""
        try:
            msg = m.decode(p)
        except m.Rejected:
            return p
        return self._safe(msg) if isinstance(msg, m.kinds_on(t.key)) else p

    def _safe(self, msg: msgspec.Struct) -> bytes:
        """Without a key, a forgery that would end the run or rewrite the world's record
        (a "stop", a report of the protocol's own kinds, a topology that is not the real
        one) is made harmless: an outsider can do that (docs/security.md), and it is
        measured there; here the run must go on to count the rest."""
        if self.team_key is None:
            if isinstance(msg, m.Control) and msg.kind == "stop":
                msg = msgspec.structs.replace(msg, kind="hostile")
            elif isinstance(msg, m.Report) and isinstance(msg.kind, str) and msg.kind != "hostile":
                msg = msgspec.structs.replace(msg, kind="hostile")
            elif isinstance(msg, m.Neighbours) and all(0 <= i < m.MAX_ROBOTS for i in msg.ids):
                msg = msgspec.structs.replace(msg, ids=list(range(self.n)))
        try:
            return m.encode(msg)
        except (msgspec.EncodeError, OverflowError, ValueError):
            return b"\x93"

    def _keyed(self, t: Target) -> bytes:
        """With a team key: a seal an outsider can make — made up, under another key, a real
        one with its counter changed — or a real payload sent again (a replay)."""
        rng = self.rng
        real = self._real(t)
        body = real[:-OVERHEAD]
        how = rng.randrange(4)
        if how == 0:
            return body + rng.randbytes(OVERHEAD)
        if how == 1:
            assert self.outsider is not None
            return self.outsider.seal(t.key, body)
        if how == 2:
            ctr = int.from_bytes(real[-OVERHEAD:-OVERHEAD + CTR_LEN], "big") + rng.choice([1, -1, 1000])
            return body + ctr.to_bytes(CTR_LEN, "big") + real[-OVERHEAD + CTR_LEN:]
        return rng.choice(self.recorded.get(t.key) or [real])


class _Null:
    counters = Counters()

    def publish(self, k: str, payload: bytes) -> None: ...
