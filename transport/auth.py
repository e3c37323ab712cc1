"""Message authentication with a team key: a Bus decorator over any transport.

With a team key configured, every payload published through ``AuthBus`` carries a
16-byte tag, HMAC-SHA256 over the key expression and the payload (truncated, as
RFC 2104 section 5 allows); on the receiving side the tag is checked with
``hmac.compare_digest`` and stripped before the actor sees the payload.  A payload with
a missing, truncated or wrong tag — one from a process that lacks the key, or altered on
the way — is dropped and counted as rejected, reason ``"bad-mac"``.

The key expression is part of what is authenticated, so a captured message cannot be
replayed onto another sender's key or another team's keys.  It can still be replayed on
its own key (there is no freshness check here); the receiver's epoch and sequence rules
are what limit old messages.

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
from pathlib import Path
from typing import Any, cast

from formation.transport.bus import Bus, Counters, Inbox, Subscription, is_r2r

TAG_LEN = 16                 # bytes of HMAC-SHA256 kept (128 bits)
MIN_KEY_LEN = 16             # bytes; shorter team keys are refused
ENV_KEY = "FORMATION_TEAM_KEY"
ENV_KEY_FILE = "FORMATION_TEAM_KEY_FILE"
_CONTEXT = b"formation-auth-v1\x00"   # domain separation: these tags mean nothing elsewhere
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
    """Stands in for an actor's inbox on the inner bus: checks, strips, hands on."""

    __slots__ = ("auth", "inbox")

    def __init__(self, auth: AuthBus, inbox: Inbox) -> None:
        self.auth, self.inbox = auth, inbox

    def put(self, k: str, payload: bytes) -> None:    # on the event loop (both transports)
        body = self.auth.open(k, payload)
        if body is None:
            self.auth.counters.reject("bad-mac")
            return
        self.inbox.put(k, body)


class AuthBus:
    """A Bus that signs what it publishes and verifies what it delivers.

    ``local_links=False`` authenticates robot-to-robot keys only and passes every other
    key unchanged.  ``counters`` is the inner bus's; any other attribute (``in_range``,
    ``filters_range``, ``watch``, ``declare_token``, ``peers``, ...) is the inner bus's."""

    _OWN = frozenset({"inner", "counters", "_key", "local_links", "_macs", "_last"})

    def __init__(self, inner: Bus, key: bytes, local_links: bool = True) -> None:
        if len(key) < MIN_KEY_LEN:
            raise ValueError(f"team key of {len(key)} bytes, at least {MIN_KEY_LEN} needed")
        self.inner = inner
        self.counters = inner.counters
        self._key = bytes(key)
        self.local_links = local_links
        self._macs: dict[str, hmac.HMAC] = {}     # per key: HMAC state after the key prefix
        # (key, sealed, body) of the last payload sealed or verified here: the in-memory bus
        # hands one bytes object to every receiver, so one check serves them all
        self._last: tuple[str, bytes, bytes] | None = None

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

    def _tag(self, k: str, body: bytes) -> bytes:
        base = self._macs.get(k)
        if base is None:
            kb = k.encode("utf-8")
            # length-prefixed key: the split between key and payload is unambiguous
            base = hmac.new(self._key, _CONTEXT + len(kb).to_bytes(2, "big") + kb, hashlib.sha256)
            if len(self._macs) < _MAX_CACHED_KEYS:     # forgers can make up keys: stay bounded
                self._macs[k] = base
        h = base.copy()
        h.update(body)
        return h.digest()[:TAG_LEN]

    def seal(self, k: str, payload: bytes) -> bytes:
        """``payload`` with its tag appended (unchanged for a key this bus does not cover)."""
        return payload + self._tag(k, payload) if self.covers(k) else payload

    def open(self, k: str, payload: bytes) -> bytes | None:
        """The payload without its tag, or None when the tag is missing or wrong."""
        if not self.covers(k):
            return payload
        last = self._last
        if last is not None and last[1] is payload and last[0] == k:
            return last[2]                             # this very object was checked (or made) here
        if len(payload) < TAG_LEN:
            return None
        body, tag = payload[:-TAG_LEN], payload[-TAG_LEN:]
        if not hmac.compare_digest(tag, self._tag(k, body)):
            return None
        self._last = (k, payload, body)
        return body

    # -- the Bus interface --
    def publish(self, k: str, payload: bytes) -> None:
        sealed = self.seal(k, payload)
        if sealed is not payload:
            self._last = (k, sealed, payload)
        self.inner.publish(k, sealed)

    def subscribe(self, pattern: str, inbox: Inbox, owner: int | None = None) -> Subscription:
        # both transports only ever call ``put`` on the inbox they are given
        return self.inner.subscribe(pattern, cast(Inbox, _Verifier(self, inbox)), owner)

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
