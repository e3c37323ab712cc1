"""Latency of one robot-to-robot message between two processes on loopback (a benchmark,
not a test).

Two paths are measured in the same run, in alternating blocks so that a change in machine
load hits both alike:

* ``ours``: this process publishes an encoded ``transport.messages.State`` on
  ``formation/bench/r2r/1`` through a ``ZenohBus``; the echo process receives it through its
  own ``ZenohBus`` into an ``Inbox`` on an asyncio loop and republishes it on
  ``formation/bench/r2r/2``; this process receives that through its ``ZenohBus`` inbox.
* ``raw``: the same payloads with plain zenoh-python: declared publishers, callback
  subscribers; the echo's callback puts the sample straight back, this process waits on
  a ``queue.SimpleQueue`` fed by its callback (keys ``formation/benchraw/r2r/1`` and ``/2``).

One ping at a time: the next is sent once the previous reply arrived (or timed out, counted
as lost).  The latency reported is round trip / 2, in microseconds.

The echo process is started with ``subprocess`` before this process opens any zenoh
session (never fork after opening one); it listens on a free loopback port, this process
connects to it.  The echo process stops when its stdin closes; it is killed in ``finally``
if it has not.

    formation latency [--count 2000] [--warmup 200] [--wall 60] [--json FILE]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import platform
import queue
import select
import statistics
import subprocess
import sys
import time
from importlib.metadata import version as _version
from pathlib import Path

import zenoh

from formation.tools.launch.spawn import free_port
from formation.transport import messages as m
from formation.transport.bus import Inbox
from formation.transport.zenoh import ZenohBus, ZenohOptions, open_session

OURS_PING, OURS_PONG = "formation/bench/r2r/1", "formation/bench/r2r/2"
RAW_PING, RAW_PONG = "formation/benchraw/r2r/1", "formation/benchraw/r2r/2"
READY = "echo-ready"


# --------------------------------------------------------------------------- payloads


def make_payloads(n: int, robots: int = 6, neighbours: int = 3) -> list[bytes]:
    """``n`` distinct encoded States of one size: a robot of a ``robots`` team in the
    agreement phase, with running sums (3 values) for ``neighbours`` links, a placement and
    a full team board.  ``seq`` makes each one distinct (replies are matched by bytes)."""
    board = [m.Entry(j, 40 + j, 1, 2, j % 2 == 0, False, j, False) for j in range(robots)]
    sums = [m.Sums(j + 2, [0.123456789 * (j + 1), -1.23456789, 0.0456789], 0.3333333)
            for j in range(neighbours)]
    out = []
    for i in range(n):
        s = m.State(1, "bench", 1, 1_000_000 + i, 123.456 + i * 0.04, 0.51234, 1.73456, -2.345678,
                    0.19876, 2, sums, [0.8123, 1.9234, 0.31415926], 0, 0.83333, 0.0123456, board)
        out.append(m.encode(s))
    sizes = {len(p) for p in out}
    assert len(sizes) == 1, f"payload sizes differ: {sizes}"
    return out



def _undeclare(*entities: object) -> None:
    """Undeclare zenoh publishers/subscribers that were made (None: not yet), come what may."""
    for ent in entities:
        if ent is not None:
            try:
                ent.undeclare()  # type: ignore[attr-defined]
            except Exception:
                pass


# --------------------------------------------------------------------------- echo process


async def _echo(port: int, wall: float) -> int:
    loop = asyncio.get_running_loop()
    opts = ZenohOptions(mode="peer", listen=[f"tcp/127.0.0.1:{port}"], multicast=False)
    bus = ZenohBus.open(opts, loop)
    raw_sub = raw_pub = None
    stop = asyncio.Event()
    inbox = Inbox()
    echoed = 0
    stdin = sys.stdin.fileno()
    try:
        # raw: the callback puts the sample straight back (re-entering put is fine; only
        # closing from a callback is not)
        raw_pub = bus.session.declare_publisher(RAW_PONG)
        pub = raw_pub
        raw_sub = bus.session.declare_subscriber(RAW_PING, lambda s: pub.put(s.payload))
        # ours: ZenohBus -> Inbox -> asyncio loop -> ZenohBus
        bus.subscribe(OURS_PING, inbox, owner=2)

        def on_stdin() -> None:
            if not os.read(stdin, 4096):       # EOF: the parent is done (or gone)
                stop.set()

        loop.add_reader(stdin, on_stdin)
        stopper = loop.create_task(stop.wait())
        loop.call_later(wall, stop.set)        # safety bound if the parent never closes stdin
        stopper.add_done_callback(lambda _: inbox.close())
        print(READY, flush=True)
        async for _, payload in inbox:
            bus.publish(OURS_PONG, payload)
            echoed += 1
        await stopper
    finally:
        loop.remove_reader(stdin)
        _undeclare(raw_sub, raw_pub)
        await bus.close()
    print(f"echoed {echoed}", flush=True)
    return 0


# --------------------------------------------------------------------------- measuring side


def _raw_block(pub: zenoh.Publisher, q: queue.SimpleQueue[bytes], payloads: list[bytes],
               timeout: float, deadline: float) -> tuple[list[int], int]:
    """Runs on a worker thread (the event loop idles meanwhile): ns round trips, lost."""
    rtts: list[int] = []
    lost = 0
    clock = time.perf_counter_ns
    for p in payloads:
        if time.perf_counter() > deadline:
            break
        t0 = clock()
        pub.put(p)
        limit = time.perf_counter() + timeout
        while True:
            try:
                got = q.get(timeout=max(0.0, limit - time.perf_counter()))
            except queue.Empty:
                lost += 1
                break
            if got == p:
                rtts.append(clock() - t0)
                break                          # anything else: a late reply to a lost ping
    return rtts, lost


async def _ours_block(bus: ZenohBus, inbox: Inbox, payloads: list[bytes], timeout: float,
                      deadline: float) -> tuple[list[int], int]:
    rtts: list[int] = []
    lost = 0
    clock = time.perf_counter_ns
    for p in payloads:
        if time.perf_counter() > deadline:
            break
        t0 = clock()
        bus.publish(OURS_PING, p)
        try:
            async with asyncio.timeout(timeout):
                while True:
                    item = await inbox.get()
                    if item is not None and item[1] == p:
                        rtts.append(clock() - t0)
                        break
        except TimeoutError:
            lost += 1
    return rtts, lost


async def _handshake(ping, what: str, bound: float) -> None:
    """Ping until one reply comes back: both sides know each other's subscriptions."""
    loop = asyncio.get_running_loop()
    end = loop.time() + bound
    while loop.time() < end:
        if await ping():
            return
    raise RuntimeError(f"no {what} echo within {bound} s")


async def _measure(args: argparse.Namespace, port: int, payloads: list[bytes],
                   deadline: float) -> dict[str, dict[str, object]]:
    loop = asyncio.get_running_loop()
    opts = ZenohOptions(mode="peer", connect=[f"tcp/127.0.0.1:{port}"], multicast=False)
    session = await loop.run_in_executor(None, open_session, opts)
    bus = ZenohBus(session, loop)
    raw_sub = raw_pub = None
    try:
        end = loop.time() + 10.0
        while bus.peers() < 1:
            if loop.time() > end:
                raise RuntimeError("the echo process's session was not seen within 10 s")
            await asyncio.sleep(0.01)
        inbox = Inbox()
        bus.subscribe(OURS_PONG, inbox, owner=1)
        q: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        raw_pub = session.declare_publisher(RAW_PING)
        raw_sub = session.declare_subscriber(RAW_PONG, lambda s: q.put(s.payload.to_bytes()))

        probe = payloads[0]
        no_deadline = math.inf

        async def ping_ours() -> bool:
            return bool((await _ours_block(bus, inbox, [probe], 0.2, no_deadline))[0])

        async def ping_raw() -> bool:
            rtts, _ = await loop.run_in_executor(None, _raw_block, raw_pub, q, [probe], 0.2, no_deadline)
            return bool(rtts)

        await _handshake(ping_ours, "ours", 10.0)
        await _handshake(ping_raw, "raw", 10.0)

        # warm-up (not recorded), then alternating blocks
        warm = payloads[: args.warmup]
        await _ours_block(bus, inbox, warm, args.timeout, deadline)
        await loop.run_in_executor(None, _raw_block, raw_pub, q, warm, args.timeout, deadline)
        res = {name: {"rtt_ns": [], "lost": 0} for name in ("ours", "raw")}
        todo = payloads[args.warmup:]
        for start in range(0, len(todo), args.block):
            if time.perf_counter() > deadline:
                break
            chunk = todo[start:start + args.block]
            rtts, lost = await _ours_block(bus, inbox, chunk, args.timeout, deadline)
            res["ours"]["rtt_ns"] += rtts
            res["ours"]["lost"] += lost
            rtts, lost = await loop.run_in_executor(None, _raw_block, raw_pub, q, chunk, args.timeout, deadline)
            res["raw"]["rtt_ns"] += rtts
            res["raw"]["lost"] += lost
        return res
    finally:
        _undeclare(raw_sub, raw_pub)
        await bus.close()


def _wait_ready(proc: subprocess.Popen[str], bound: float) -> None:
    assert proc.stdout is not None
    end = time.perf_counter() + bound
    while True:
        left = end - time.perf_counter()
        if left <= 0:
            raise RuntimeError(f"echo process not ready within {bound} s")
        r, _, _ = select.select([proc.stdout], [], [], left)
        if r:
            line = proc.stdout.readline()
            if not line:
                raise RuntimeError(f"echo process exited early (rc {proc.poll()})")
            if line.strip() == READY:
                return


def _stop(proc: subprocess.Popen[str]) -> str:
    out = ""
    try:
        # communicate() closes stdin first: EOF, the echo closes its session and exits
        out, _ = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        pass
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return out or ""


def _stats(rtt_ns: list[int], lost: int) -> dict[str, float | int]:
    one_way = sorted(x / 2000.0 for x in rtt_ns)      # ns round trip -> us one way
    n = len(one_way)
    if not n:
        return {"n": 0, "lost": lost}
    stats = {"median_us": statistics.median(one_way),
             "p99_us": one_way[max(0, math.ceil(0.99 * n) - 1)],   # nearest rank
             "mean_us": statistics.fmean(one_way),
             "min_us": one_way[0], "max_us": one_way[-1]}
    return {"n": n, "lost": lost, **{k: round(v, 2) for k, v in stats.items()}}


def _table(report: dict) -> str:
    head = f"{'path':<6}{'n':>7}{'lost':>6}{'median':>10}{'p99':>10}{'mean':>10}{'min':>10}{'max':>10}"
    lines = [f"one-way latency = round trip / 2, microseconds; payload {report['payload_bytes']} B "
             f"(encoded State), loopback, 2 processes", head, "-" * len(head)]
    for name in ("ours", "raw"):
        s = report[name]
        if not s["n"]:
            lines.append(f"{name:<6}{0:>7}{s['lost']:>6}   (no samples)")
            continue
        lines.append(f"{name:<6}{s['n']:>7}{s['lost']:>6}{s['median_us']:>10.1f}{s['p99_us']:>10.1f}"
                     f"{s['mean_us']:>10.1f}{s['min_us']:>10.1f}{s['max_us']:>10.1f}")
    if report.get("ratio_median") is not None:
        lines.append(f"ratio of medians ours/raw: {report['ratio_median']:.2f}")
    if report["truncated"]:
        lines.append(f"stopped by the wall limit ({report['wall_limit_s']} s)")
    return "\n".join(lines)


def run(args) -> int:
    """``formation latency``: both paths measured, the table printed (and written with --json)."""
    if args.echo is not None:
        return asyncio.run(_echo(args.echo, args.wall + 60.0))
    if args.count < 1 or args.warmup < 0 or args.block < 1:
        raise ValueError("--count and --block must be >= 1, --warmup >= 0")

    payloads = make_payloads(args.warmup + args.count)
    port = free_port()
    t_start = time.perf_counter()
    # started before this process opens any zenoh session
    proc = subprocess.Popen([sys.executable, "-m", "formation.tools.cli", "latency", "--echo", str(port),
                             "--wall", str(args.wall)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    child_out = ""
    try:
        _wait_ready(proc, 20.0)
        deadline = time.perf_counter() + args.wall
        res = asyncio.run(_measure(args, port, payloads, deadline))
    finally:
        child_out = _stop(proc)
    wall = time.perf_counter() - t_start
    ours, raw = _stats(**res["ours"]), _stats(**res["raw"])
    report = {
        "payload_bytes": len(payloads[0]),
        "metric": "one-way latency = round trip / 2, microseconds",
        "count": args.count, "warmup": args.warmup, "block": args.block,
        "ours": ours, "raw": raw,
        "ratio_median": (ours["median_us"] / raw["median_us"]) if ours["n"] and raw["n"] else None,
        "truncated": ours["n"] + ours["lost"] < args.count or raw["n"] + raw["lost"] < args.count,
        "wall_limit_s": args.wall, "wall_s": round(wall, 3),
        "echo_process": child_out.strip(),
        "python": platform.python_version(), "zenoh": _version("eclipse-zenoh"),
        "cpus": os.cpu_count(),
    }
    print(_table(report))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    return 0
