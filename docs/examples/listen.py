"""Listen to a formation run over Zenoh and decode every message by docs/wire.md alone.

Nothing of the formation project is imported: zenoh-python (``pip install eclipse-zenoh``),
msgpack (``pip install msgpack``) and the field tables below, copied from docs/wire.md.

    python listen.py tcp/192.168.1.10:7447                  # one line per message
    python listen.py tcp/127.0.0.1:7447 --count --seconds 10  # how many of each tag

A line is the message's tag, its key, then ``field=value`` in wire order (a nested struct
as ``{field=value ...}``).  It stops after ``--seconds``, after ``--messages``, or on Ctrl-C
(or SIGTERM); with ``--count`` it then prints one line per tag.  Its last line, on stderr,
says how many messages it read and how many it could not decode (the exit code is 1 if any).
With ``--key-file``, the team key's envelope is checked and stripped (docs/wire.md, "The
signed envelope").
"""

from __future__ import annotations

import argparse
import hashlib
import hmac
import json
import queue
import signal
import string
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import msgpack
import zenoh

# docs/wire.md, each message's fields after its tag: "name", "name:Struct" (a nested struct
# or nil), "name:[Struct]" (an array of them); "=DEFAULT" marks a field a sender may leave off
# the end (nil, [] or {}).  Elements past the last field are a newer sender's: ignored.
HEADER = "sender team epoch seq t x y theta v"
MESSAGES = {
    "state": f"{HEADER} round mass:Mass placement placement_origin z eta board:[Entry] pulse:Pulse=nil",
    "negotiate": "sender team epoch to role d done nonce",
    "swap": "sender team epoch to mine yours gain nonce stuck=false",
    "verdict": "sender team epoch to role winner nonce",
    "pose": "robot t x y theta nearby=[]",
    "nbrs": "robot t ids",
    "cmd": "sender t v omega",
    "report": "sender t kind epoch data={}",
    "hello": "sender t speed pid",
    "control": "kind t",
    "path_state": f"{HEADER} s s_dot started z eta board:[Entry] pulse:Pulse=nil",
}
STRUCTS = {
    "Mass": "values weight to off:[Sums]",
    "Sums": "to values weight",
    "Entry": "robot version epoch round stable more role done start=nil",
    "Pulse": "period digests sets dead=[]",
}
CONTEXT = b"formation-auth-v2\x00"      # the envelope: body | counter (8 bytes) | tag (16 bytes)
CTR_LEN, TAG_LEN = 8, 16


class Undecodable(ValueError):
    pass


def fields(spec: str) -> list[tuple[str, str | None, bool, str | None]]:
    """A table line as (name, struct or None, an array of it, default literal or None)."""
    out = []
    for item in spec.split():
        item, _, default = item.partition("=")
        name, _, struct = item.partition(":")
        many = struct.startswith("[")
        out.append((name, struct.strip("[]") or None, many, default or None))
    return out


TABLES = {name: fields(spec) for name, spec in {**MESSAGES, **STRUCTS}.items()}


def decode_array(table: str, arr: object) -> dict:
    """An array (a message without its tag, or a nested struct) as {field: value}."""
    spec = TABLES[table]
    if not isinstance(arr, list):
        raise Undecodable(f"{table}: not an array")
    required = sum(1 for f in spec if f[3] is None)
    if len(arr) < required:
        raise Undecodable(f"{table}: {len(arr)} fields, {required} needed")
    out = {}
    for i, (name, struct, many, default) in enumerate(spec):
        value = arr[i] if i < len(arr) else json.loads(default.replace("nil", "null"))
        if struct is not None and value is not None:
            if many and not isinstance(value, list):
                raise Undecodable(f"{table}.{name}: not an array")
            value = [decode_array(struct, x) for x in value] if many else decode_array(struct, value)
        out[name] = value
    return out


def decode(payload: bytes) -> tuple[str, dict]:
    try:
        arr = msgpack.unpackb(payload)
    except Exception as exc:              # msgpack's own errors, and trailing bytes (ExtraData)
        raise Undecodable(f"not one MessagePack object: {exc}") from None
    if not isinstance(arr, list) or not arr or arr[0] not in MESSAGES:
        raise Undecodable(f"no known tag: {arr[0] if isinstance(arr, list) and arr else arr!r:.40}")
    return arr[0], decode_array(arr[0], arr[1:])


def read_key(path: str) -> bytes:
    """The team key as formation reads it: hex text decoded, other text as UTF-8, else binary."""
    raw = Path(path).read_bytes()
    try:
        text = raw.decode("utf-8").strip()
    except UnicodeDecodeError:
        return raw
    if text and len(text) % 2 == 0 and all(c in string.hexdigits for c in text):
        return bytes.fromhex(text)
    return text.encode("utf-8")


def open_envelope(key: bytes, keyexpr: str, payload: bytes) -> bytes:
    """The message inside a sealed payload, once its tag checks."""
    if len(payload) < CTR_LEN + TAG_LEN:
        raise Undecodable("too short for the envelope")
    signed, tag = payload[:-TAG_LEN], payload[-TAG_LEN:]
    k = keyexpr.encode("utf-8")
    mac = hmac.new(key, CONTEXT + len(k).to_bytes(2, "big") + k + signed, hashlib.sha256).digest()
    if not hmac.compare_digest(mac[:TAG_LEN], tag):
        raise Undecodable("bad tag (another team key?)")
    return signed[:-CTR_LEN]


def show(v: object) -> str:
    if isinstance(v, dict):
        return "{" + " ".join(f"{k}={show(x)}" for k, x in v.items()) + "}"
    if isinstance(v, list):
        return "[" + ", ".join(show(x) for x in v) + "]"
    return repr(v)


def main() -> int:
    p = argparse.ArgumentParser(description="Decode every message of a formation run (docs/wire.md).")
    p.add_argument("connect", help="a zenoh endpoint of the run, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--team", default="team", help="the team name (default: team)")
    p.add_argument("--listen", default=None, help="an endpoint to listen on too, e.g. tcp/127.0.0.1:0")
    p.add_argument("--seconds", type=float, default=None, help="stop after this many seconds")
    p.add_argument("--messages", type=int, default=None, help="stop after this many messages")
    p.add_argument("--count", action="store_true", help="print how many of each tag at the end, not each message")
    p.add_argument("--key-file", default=None, help="the team key: check and strip the envelope")
    args = p.parse_args()
    key = read_key(args.key_file) if args.key_file else None

    conf = zenoh.Config()
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    if args.listen:
        conf.insert_json5("listen/endpoints", json.dumps([args.listen]))
    conf.insert_json5("scouting/multicast/enabled", "false")     # the endpoints given, nothing else
    samples: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
    session = zenoh.open(conf)
    sub = session.declare_subscriber(f"formation/{args.team}/**",
                                     lambda s: samples.put((str(s.key_expr), s.payload.to_bytes())))
    print(f"listen: subscribed to formation/{args.team}/** via {args.connect}", file=sys.stderr, flush=True)
    stop = threading.Event()           # Ctrl-C or SIGTERM: stop after the message in hand
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    counts: Counter[str] = Counter()
    failed = 0
    t_end = time.perf_counter() + args.seconds if args.seconds is not None else float("inf")
    try:
        while not stop.is_set() and (args.messages is None or sum(counts.values()) + failed < args.messages):
            left = t_end - time.perf_counter()
            if left <= 0:
                break
            try:
                k, payload = samples.get(timeout=min(left, 0.2))
            except queue.Empty:
                continue
            try:
                tag, msg = decode(open_envelope(key, k, payload) if key is not None else payload)
            except Undecodable as exc:
                failed += 1
                print(f"listen: {k}: cannot decode: {exc}", file=sys.stderr, flush=True)
                continue
            counts[tag] += 1
            if not args.count:
                print(tag, k, " ".join(f"{name}={show(v)}" for name, v in msg.items()), flush=True)
    finally:
        sub.undeclare()
        session.close()
    if args.count:
        for tag, n in sorted(counts.items()):
            print(tag, n)
    print(f"listen: {sum(counts.values())} messages decoded, {failed} not", file=sys.stderr, flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
