"""Message authentication with a team key: a Bus decorator over any transport.

With a team key configured, every payload published through ``AuthBus`` carries an
8-byte counter and a 16-byte tag: body + counter + tag, the tag HMAC-SHA256 over the key
expression, the body and the counter (truncated, as RFC 2104 section 5 allows); on the
receiving side the tag is checked with ``hmac.compare_digest``, then the counter, and
both are stripped before the actor sees the payload.  A payload with a missing,
truncated or wrong tag — one from a process that lacks the key, or altered on the way —
is dropped and counted as rejected, reason ``"bad-mac"``.

The key expression is part of what is authenticated, so a captured message cannot be
replayed onto another sender's key or another team's keys.  Nor on its own key: the
publisher counts, per key expression, from the wall clock in ns when its AuthBus was made
(a restarted process, a new incarnation, starts above its old stream), one up per
message; each subscription keeps, per key expression, the highest counter it accepted
and which of the ``WINDOW`` (64) below it it has accepted.  A counter above the highest,
or inside the window and not seen yet (the network reordered it), is accepted once; one
seen already or older than the window is dropped and counted, reason ``"replay"``.  That
state is made only for payloads whose tag checked, so outsiders cannot grow it.  Limits:
a subscription that has heard nothing yet on a key accepts the first valid message
there, however old, and (until the live stream moves it up) the ones after it; the
publisher's clock must not go back by more than its process's lifetime between
incarnations; and one key expression has one publisher (true here: every key names its
sender, ``control`` is the world's).  A subscription closed and declared again with the
same pattern and owner (transport/hosted.py follows the topology) keeps its state.  In
memory, the network model's own copies ([network] duplicate) go to ``put_copy``: the MAC
is checked, the window is not (the actor copes with copies as it does without a key, so
the key does not change the trace); and a verifier in front of a HandlingInbox delivers
the way the bus would deliver to that inbox without a key (``_HandlingVerifier``).

Scope: robot-to-robot keys always; by default the local links too (pose, nbrs, cmd,
report, hello, control: a forged Command would move a robot).  Both ends of every link
must then wrap their bus with the same key — tools/launch/run.py wraps the one in-memory bus
that world and robots share, tools/launch/deploy.py wraps the world's and every agent's Zenoh
bus.  Liveliness tokens carry no payload and are not covered: use mTLS and access
control (tools/launch/zenoh-examples/) to keep outsiders off the network itself.

Keys are left unchanged: the in-memory network model reads the sender id from the key.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import re
import time
from pathlib import Path
from typing import Any, cast

from formation.transport.bus import Bus, Counters, Inbox, Subscription, is_r2r

TAG_LEN = 16                 # bytes of HMAC-SHA256 kept (128 bits)
CTR_LEN = 8                  # bytes of the per-key counter, big-endian, before the tag
OVERHEAD = CTR_LEN + TAG_LEN   # bytes a sealed payload adds
WINDOW = 64                  # counters below the highest accepted that may still come late
_WINDOW_MASK = (1 << WINDOW) - 1
MIN_KEY_LEN = 16             # bytes; shorter team keys are refused
ENV_KEY = "FORMATION_TEAM_KEY"
ENV_KEY_FILE = "FORMATION_TEAM_KEY_FILE"
_CONTEXT = b"formation-auth-v2\x00"   # domain separation: these tags mean nothing elsewhere
_HEX = re.compile(r"[0-9a-fA-F]+")
_MAX_CACHED_KEYS = 4096       # key expressions whose HMAC state is kept


class TeamKeyError(ValueError):
    """The team key could not be loaded; the message is the one line to print."""


def _parse(raw: bytes, where: str) -> bytes:
    """Text (hex, or anything else used as is) or binary key material -> key bytes."""
    try:
        text = raw.decode("utf-8").strip()
    except UnicodeDecodeError:
        key = raw                            # binary key file: used byte for byte
    else:
        if _HEX.fullmatch(text) and len(text) % 2 == 0:
            key = bytes.fromhex(text)        # e.g. the output of `openssl rand -hex 32`
        else:
            key = text.encode("utf-8")
    if not key:
        raise TeamKeyError(f"formation: team key from {where} is empty")
    if len(key) < MIN_KEY_LEN:
        raise TeamKeyError(f"formation: team key from {where} is {len(key)} bytes, at least {MIN_KEY_LEN} "
                           "are needed (make one with `openssl rand -hex 32`)")
    return key


def _read(path: str, where: str) -> bytes:
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise TeamKeyError(f"formation: team key file {path} ({where}): no such file") from None
    except OSError as exc:
        raise TeamKeyError(f"formation: team key file {path} ({where}): {exc.strerror or exc}") from None
    return _parse(raw, f"file {path}")


def load_team_key(key_file: str | None = None) -> bytes | None:
    """The team key: from ``key_file`` if given, else ``$FORMATION_TEAM_KEY`` (hex or raw
    text), else the file named by ``$FORMATION_TEAM_KEY_FILE``; None when none is set.

    Never take the key itself from the command line (it would show in ``ps``).  Raises
    ``TeamKeyError`` (one line) for a missing, empty or too short key."""
    if key_file is not None:
        return _read(key_file, "--key-file")
    env_key, env_file = os.environ.get(ENV_KEY), os.environ.get(ENV_KEY_FILE)
    if env_key is not None and env_file is not None:
        raise TeamKeyError(f"formation: both {ENV_KEY} and {ENV_KEY_FILE} are set; set one")
    if env_key is not None:
        return _parse(env_key.encode("utf-8"), f"${ENV_KEY}")
    if env_file is not None:
        return _read(env_file, f"${ENV_KEY_FILE}")
    return None


class _Verifier:
    """Stands in for an actor's inbox on the inner bus: checks the tag and the counter,
    strips both, hands the body on.

    ``seen``: per key expression, ``[top, mask]`` — the highest counter accepted and a
    bitmask of the ``WINDOW`` counters at and below it already accepted (bit ``d`` is
    ``top - d``).  One per receiver: every robot judges for itself."""

    __slots__ = ("auth", "inbox", "seen", "every")

    def __init__(self, auth: AuthBus, inbox: Inbox, seen: dict[str, list[int]]) -> None:
        self.auth, self.inbox, self.seen = auth, inbox, seen
        self.every = auth.local_links            # every key covered (else robot-to-robot only)

    def _body(self, k: str, payload: bytes, judge: bool = True) -> bytes | None:
        """What to hand on of a payload on key ``k``: as it is on a key not covered; for a
        covered key its body when the tag checks and — ``judge`` — its counter is new here;
        else None (counted: ``bad-mac`` or ``replay``).  The hot path of an in-memory run:
        the MAC check is the AuthBus's cache hit, then one dict lookup and a few int
        operations."""
        if not (self.every or is_r2r(k)):
            return payload
        auth = self.auth
        last = auth._last
        if last is not None and last[1] is payload and last[0] == k:
            c, body = last[2], last[3]            # this very object was checked (or made) there
        else:
            opened = auth.open_counted(k, payload)
            if opened is None:
                auth.counters.reject("bad-mac")
                return None
            c, body = opened
        if not judge:
            return body
        w = self.seen.get(k)          # created only here, after the MAC: outsiders cannot grow it
        if w is None:
            self.seen[k] = [c, 1]
        elif c > w[0]:                # newer than anything seen: slide the window up
            shift = c - w[0]
            w[1] = ((w[1] << shift) | 1) & _WINDOW_MASK if shift < WINDOW else 1
            w[0] = c
        else:
            d = w[0] - c
            if d >= WINDOW or (w[1] >> d) & 1:   # older than the window, or seen already
                auth.counters.reject("replay")
                return None
            w[1] |= 1 << d            # late, but inside the window and new
        return body

    def put(self, k: str, payload: bytes) -> None:    # on the event loop (both transports)
        if (body := self._body(k, payload)) is not None:
            self.inbox.put(k, body)

    def put_copy(self, k: str, payload: bytes) -> None:
        """The in-memory network model's second copy of a delivery ([network] duplicate,
        transport/memory.py): the MAC checked, the window neither checked nor moved.  The
        actor copes with copies (it did before there were counters), and so a key does not
        change a run's trace; a payload sent again by anyone, through ``publish``, is
        still judged by ``put``.  No transport between processes calls it."""
        if (body := self._body(k, payload, judge=False)) is not None:
            self.inbox.put(k, body)


class _HandlingVerifier(_Verifier):
    """The same in front of an inbox with ``deliver`` (transport/bus.py, HandlingInbox):
    the in-memory bus delivers to it as it would to the inbox itself, so a key does not
    change when a message is handled."""

    __slots__ = ()

    def deliver(self, k: str, payload: bytes) -> None:
        if (body := self._body(k, payload)) is not None:
            self.inbox.deliver(k, body)  # type: ignore[attr-defined]

    def deliver_copy(self, k: str, payload: bytes) -> None:
        if (body := self._body(k, payload, judge=False)) is not None:
            self.inbox.deliver(k, body)  # type: ignore[attr-defined]


class _AuthSubscription:
    """The inner subscription; closing it gives its receiver state back to the AuthBus,
    for the next subscription of the same pattern and owner (see ``AuthBus.subscribe``)."""

    __slots__ = ("auth", "inner", "slot", "seen")

    def __init__(self, auth: AuthBus, inner: Subscription, slot: tuple[str, int | None],
                 seen: dict[str, list[int]]) -> None:
        self.auth, self.inner, self.slot, self.seen = auth, inner, slot, seen

    def close(self) -> None:
        if self.seen is not None:
            self.inner.close()
            self.auth._free.setdefault(self.slot, []).append(self.seen)
            self.seen = None  # type: ignore[assignment]


class AuthBus:
    """A Bus that signs what it publishes and verifies what it delivers.

    ``local_links=False`` authenticates robot-to-robot keys only and passes every other
    key unchanged.  ``counters`` is the inner bus's; any other attribute (``in_range``,
    ``filters_range``, ``watch``, ``declare_token``, ``peers``, ...) is the inner bus's."""

    _OWN = frozenset({"inner", "counters", "_key", "local_links", "_macs", "_last", "_start", "_sent", "_free"})

    def __init__(self, inner: Bus, key: bytes, local_links: bool = True) -> None:
        if len(key) < MIN_KEY_LEN:
            raise ValueError(f"team key of {len(key)} bytes, at least {MIN_KEY_LEN} needed")
        self.inner = inner
        self.counters = inner.counters
        self._key = bytes(key)
        self.local_links = local_links
        self._macs: dict[str, hmac.HMAC] = {}     # per key: HMAC state after the key prefix
        # (key, sealed, counter, body) of the last payload sealed or verified here: the
        # in-memory bus hands one bytes object to every receiver, so one MAC check serves
        # them all (each receiver still checks the counter against its own window)
        self._last: tuple[str, bytes, int, bytes] | None = None
        # the publisher's counters, one per key expression, all starting at the wall clock
        # in ns when this bus was made: a later incarnation (a restarted process) starts
        # above anything an earlier one could have sent, at fewer than 1e9 messages a second
        self._start = time.time_ns()
        self._sent: dict[str, int] = {}
        # receiver state of closed subscriptions, by (pattern, owner): a subscription that
        # is declared again (transport/hosted.py follows the topology) keeps its memory
        self._free: dict[tuple[str, int | None], list[dict[str, list[int]]]] = {}

    # -- attributes of the inner bus --
    def __getattr__(self, name: str) -> Any:          # only for names not found on self
        if name.startswith("__") or name in AuthBus._OWN:
            raise AttributeError(name)
        return getattr(self.inner, name)

    def __setattr__(self, name: str, value: Any) -> None:
        if name in AuthBus._OWN:
            object.__setattr__(self, name, value)
        else:                                          # e.g. run.py's ``bus.in_range = ...``
            setattr(self.inner, name, value)

    # -- tags --
    def covers(self, k: str) -> bool:
        return self.local_links or is_r2r(k)

    def _tag(self, k: str, signed: bytes) -> bytes:
        """The tag over ``signed`` (body + counter) on key ``k``."""
        base = self._macs.get(k)
        if base is None:
            kb = k.encode("utf-8")
            # length-prefixed key: the split between key and payload is unambiguous
            base = hmac.new(self._key, _CONTEXT + len(kb).to_bytes(2, "big") + kb, hashlib.sha256)
            if len(self._macs) < _MAX_CACHED_KEYS:     # forgers can make up keys: stay bounded
                self._macs[k] = base
        h = base.copy()
        h.update(signed)
        return h.digest()[:TAG_LEN]

    def seal(self, k: str, payload: bytes) -> bytes:
        """``payload`` with its counter (the next on ``k``) and tag appended (unchanged for a
        key this bus does not cover)."""
        if not self.covers(k):
            return payload
        c = self._sent.get(k, self._start) + 1
        self._sent[k] = c
        signed = payload + c.to_bytes(CTR_LEN, "big")
        return signed + self._tag(k, signed)

    def open_counted(self, k: str, payload: bytes) -> tuple[int, bytes] | None:
        """(counter, payload without counter and tag) for a covered key, or None when the
        tag is missing or wrong.  No freshness check: that is each receiver's (``_Verifier``)."""
        last = self._last
        if last is not None and last[1] is payload and last[0] == k:
            return last[2], last[3]                    # this very object was checked (or made) here
        if len(payload) < OVERHEAD:
            return None
        signed = payload[:-TAG_LEN]
        if not hmac.compare_digest(payload[-TAG_LEN:], self._tag(k, signed)):
            return None
        c = int.from_bytes(signed[-CTR_LEN:], "big")
        body = signed[:-CTR_LEN]
        self._last = (k, payload, c, body)
        return c, body

    def open(self, k: str, payload: bytes) -> bytes | None:
        """The payload without counter and tag, or None when the tag is missing or wrong
        (the MAC only: replays are refused by the subscriptions, see ``_Verifier``)."""
        if not self.covers(k):
            return payload
        opened = self.open_counted(k, payload)
        return None if opened is None else opened[1]

    # -- the Bus interface --
    def publish(self, k: str, payload: bytes) -> None:
        sealed = self.seal(k, payload)
        if sealed is not payload:
            self._last = (k, sealed, self._sent[k], payload)
        self.inner.publish(k, sealed)

    def subscribe(self, pattern: str, inbox: Inbox, owner: int | None = None) -> Subscription:
        # both transports only ever call ``put`` on the inbox they are given
        slot = (pattern, owner)
        free = self._free.get(slot)
        seen: dict[str, list[int]] = free.pop() if free else {}
        verifier = (_HandlingVerifier if hasattr(inbox, "deliver") else _Verifier)(self, inbox, seen)
        inner = self.inner.subscribe(pattern, cast(Inbox, verifier), owner)
        return _AuthSubscription(self, inner, slot, seen)

    async def close(self) -> None:
        await self.inner.close()


def mac_hint(counters: Counters) -> str:
    """A note for a "nobody came" error when payloads with bad tags (or, without a key,
    tagged payloads, which do not decode) did arrive."""
    if n := counters.reasons.get("bad-mac", 0):
        return f"; {n} messages had a bad MAC: do all processes use the same team key?"
    if n := counters.reasons.get("undecodable", 0):
        return f"; {n} messages did not decode: is a team key set on some processes only?"
    return ""


def secure(bus: Bus, key: bytes | None) -> Bus:
    """``bus`` wrapped in an ``AuthBus`` when a team key is configured, else ``bus``."""
    return bus if key is None else AuthBus(bus, key)
