"""Team-key authentication (transport/auth.py): AuthBus over both buses, whole runs and the
command line (loading a key: tests/test_auth_keys.py).

Every wait is a failure bound only; every zenoh session a test opens is closed in a
``finally`` (an AsyncExitStack), every child process killed at teardown.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import msgspec
import pytest
from livebus import sync, wait_until, zenoh_pair

from formation.agents.robot import Robot
from formation.scenarios.load import from_dict, load
from formation.tools.launch.run import agent_config, run
from formation.tools.launch.spawn import free_port
from formation.transport import messages as m
from formation.transport.auth import (
    CTR_LEN,
    ENV_KEY,
    ENV_KEY_FILE,
    OVERHEAD,
    TAG_LEN,
    WINDOW,
    AuthBus,
    secure,
)
from formation.transport.bus import Inbox, key
from formation.transport.memory import MemoryBus

ROOT = Path(__file__).resolve().parents[1]
KEY = bytes(range(32))
OTHER = b"another team's key, 32 bytes...."
TEAM = "team"
SIDE = 0.4                         # m, the triangle's side


@pytest.fixture(autouse=True)
def no_env_key(monkeypatch: pytest.MonkeyPatch) -> None:
    """Tests choose their key explicitly: a key in the developer's shell must not leak in."""
    monkeypatch.delenv(ENV_KEY, raising=False)
    monkeypatch.delenv(ENV_KEY_FILE, raising=False)


def small(duration: float = 60.0) -> dict:
    """3 robots at explicit starts, one equilateral triangle of side 0.4 m."""
    h = SIDE * math.sqrt(3.0) / 2.0
    return {"name": "auth-small", "seed": 1, "duration": duration, "team": TEAM,
            "robots": {"count": 3, "start": [[0.0, 0.0, 0.0], [0.5, 0.1, 1.0], [0.2, 0.6, 2.0]]},
            "formations": [{"name": "triangle", "points": [[0.0, 0.0], [SIDE, 0.0], [SIDE / 2, h]]}]}


def state(sender: int, team: str = TEAM, x: float = 0.0, seq: int = 1) -> bytes:
    return m.encode(m.State(sender, team, 0, seq, 0.0, x, 0.0, 0.0, 0.0, 0, None, [], -1, 1.0, 0.0, []))


def r2r(sender: int, team: str = TEAM) -> str:
    return key(team, "r2r", sender)



def items(inbox: Inbox) -> list[tuple[str, bytes]]:
    return inbox.drain()


# --------------------------------------------------------------------------- over MemoryBus


async def test_valid_mac_passes_and_the_tag_is_stripped() -> None:
    mem = MemoryBus()
    a, b = AuthBus(mem, KEY), AuthBus(mem, KEY)
    try:
        rx, wire = Inbox(), Inbox()
        b.subscribe(key(TEAM, "r2r") + "/*", rx, owner=2)
        mem.subscribe(r2r(1), wire)                        # what travels on the inner bus
        payload = state(1)
        a.publish(r2r(1), payload)
        assert items(rx) == [(r2r(1), payload)]
        (k, sealed), = items(wire)
        assert len(sealed) == len(payload) + CTR_LEN + TAG_LEN == len(payload) + OVERHEAD
        assert sealed.startswith(payload)
        assert mem.counters.rejected == 0 and b.counters is mem.counters
    finally:
        await a.close()


def _tamper_body(sealed: bytes) -> bytes:
    return bytes([sealed[0] ^ 1]) + sealed[1:]


def _tamper_tag(sealed: bytes) -> bytes:
    return sealed[:-1] + bytes([sealed[-1] ^ 0x80])


@pytest.mark.parametrize("forge", [
    pytest.param(lambda sealed, plain: _tamper_body(sealed), id="tampered-payload"),
    pytest.param(lambda sealed, plain: _tamper_tag(sealed), id="tampered-tag"),
    pytest.param(lambda sealed, plain: plain, id="missing-tag"),
    pytest.param(lambda sealed, plain: sealed[:-1], id="truncated-tag"),
    pytest.param(lambda sealed, plain: sealed[:TAG_LEN - 1], id="shorter-than-a-tag"),
    pytest.param(lambda sealed, plain: b"", id="empty"),
    pytest.param(lambda sealed, plain: AuthBus(MemoryBus(), OTHER).seal(r2r(1), plain), id="wrong-key"),
])
async def test_bad_tags_are_rejected_and_counted(forge: Callable[[bytes, bytes], bytes]) -> None:
    mem = MemoryBus()
    bus = AuthBus(mem, KEY)
    try:
        rx = Inbox()
        bus.subscribe(key(TEAM, "r2r") + "/*", rx, owner=0)
        plain = state(1)
        mem.publish(r2r(1), forge(bus.seal(r2r(1), plain), plain))    # raw, past the signer
        assert items(rx) == []
        assert mem.counters.reasons == {"bad-mac": 1} and mem.counters.rejected == 1
    finally:
        await bus.close()


async def test_a_tag_does_not_fit_another_key() -> None:
    """The key expression is authenticated: no replay onto another sender's or team's key."""
    mem = MemoryBus()
    bus = AuthBus(mem, KEY)
    try:
        rx = Inbox()
        bus.subscribe("formation/*/r2r/*", rx, owner=0)
        sealed = bus.seal(r2r(1), state(1))
        for k in (r2r(3), r2r(1, team="blue"), r2r(11)):
            mem.publish(k, sealed)
        assert items(rx) == []
        assert mem.counters.reasons == {"bad-mac": 3}
        mem.publish(r2r(1), sealed)                        # on its own key it is fine
        assert items(rx) == [(r2r(1), state(1))]
    finally:
        await bus.close()


async def test_a_sender_without_the_key_cannot_inject_into_a_robot() -> None:
    mem = MemoryBus()
    robot_bus, peer, intruder = AuthBus(mem, KEY), AuthBus(mem, KEY), AuthBus(mem, OTHER)
    robot = Robot(0, agent_config(from_dict(small())), robot_bus)
    try:
        peer.publish(r2r(1), state(1, x=0.5))
        intruder.publish(r2r(2), state(2, x=9.0))          # a well-formed State, wrong key
        mem.publish(r2r(2), state(2, x=9.0, seq=2))        # no tag at all
        intruder.publish(key(TEAM, "pose", 0), m.encode(m.Pose(0, 0.0, 9.0, 9.0, 0.0)))
        await asyncio.sleep(0.01)        # a local link is delivered from the bus's timer, as without a key
        for k, payload in items(robot.inbox):
            robot._dispatch(k, payload)
        assert set(robot.peers) == {1} and robot.peers[1].x == 0.5
        assert robot.pose is None
        assert mem.counters.reasons == {"bad-mac": 3}
    finally:
        robot.stop()
        await robot_bus.close()


async def test_local_links_are_authenticated_too_unless_asked_not_to() -> None:
    mem = MemoryBus()
    every, r2r_only = AuthBus(mem, KEY), AuthBus(mem, KEY, local_links=False)
    try:
        cmd = key(TEAM, "cmd", 1)
        forged = m.encode(m.Command(1, 0.0, 0.2, 3.0))
        rx_all, rx_r2r, wire = Inbox(), Inbox(), Inbox()
        every.subscribe(key(TEAM, "cmd") + "/*", rx_all)
        r2r_only.subscribe(key(TEAM, "cmd") + "/*", rx_r2r)
        mem.subscribe(cmd, wire)
        mem.publish(cmd, forged)                            # a forged Command would move robot 1
        assert items(rx_all) == [] and mem.counters.reasons == {"bad-mac": 1}
        assert items(rx_r2r) == [(cmd, forged)]             # r2r only: local keys pass unchanged
        r2r_only.publish(cmd, forged)
        assert items(wire)[-1] == (cmd, forged)             # ... and are published unchanged
        every.publish(cmd, forged)
        assert items(rx_all) == [(cmd, forged)]
    finally:
        await every.close()


async def test_attributes_are_the_inner_bus() -> None:
    mem = MemoryBus()
    bus = AuthBus(mem, KEY)
    assert secure(mem, None) is mem and isinstance(secure(mem, KEY), AuthBus)
    bus.in_range = lambda i, j: False                     # as tools/launch/run.py sets it
    assert mem.in_range is bus.in_range and mem.in_range(0, 1) is False
    assert getattr(bus, "filters_range", False) is False  # the in-memory bus filters at send time
    assert bus.network is mem.network and bus.counters is mem.counters
    with pytest.raises(ValueError):
        AuthBus(mem, b"too short")
    await bus.close()
    assert mem._closed


# --------------------------------------------------------------------------- replays


def _counter(sealed: bytes) -> int:
    return int.from_bytes(sealed[-OVERHEAD:-TAG_LEN], "big")


@contextlib.asynccontextmanager
async def _listening():
    """(in-memory bus, a sender's AuthBus, robot 0's inbox): robot 0, on an AuthBus of its
    own, listens to every radio key; the bus is closed at the end."""
    mem = MemoryBus()
    tx, rx_bus = AuthBus(mem, KEY), AuthBus(mem, KEY)
    rx = Inbox()
    rx_bus.subscribe(key(TEAM, "r2r") + "/*", rx, owner=0)
    try:
        yield mem, tx, rx
    finally:
        await mem.close()


async def test_a_replayed_payload_is_refused_and_counted_as_replay() -> None:
    async with _listening() as (mem, tx, rx):
        sealed = [tx.seal(r2r(1), state(1, seq=i)) for i in range(1, 4)]
        assert [_counter(p) for p in sealed] == [_counter(sealed[0]) + i for i in range(3)]
        for p in sealed:
            mem.publish(r2r(1), p)
        assert [p for _, p in items(rx)] == [state(1, seq=i) for i in range(1, 4)]
        for p in sealed + [bytes(sealed[1])]:               # the very objects, and a copy
            mem.publish(r2r(1), p)
        assert items(rx) == []
        assert mem.counters.reasons == {"replay": 4} and mem.counters.rejected == 4
        # the counter is inside the MAC: a replay with its counter moved up is a forgery
        c = _counter(sealed[2]) + 1
        moved = sealed[2][:-OVERHEAD] + c.to_bytes(CTR_LEN, "big") + sealed[2][-TAG_LEN:]
        mem.publish(r2r(1), moved)
        assert items(rx) == [] and mem.counters.reasons == {"replay": 4, "bad-mac": 1}


async def test_reordering_inside_the_window_is_accepted_once_each_older_is_refused() -> None:
    async with _listening() as (mem, tx, rx):
        sealed = [tx.seal(r2r(1), state(1, seq=i)) for i in range(WINDOW + 10)]
        top = WINDOW + 5
        mem.publish(r2r(1), sealed[top])
        late = [top - 1, 10, top - WINDOW + 1, top + 1, 20]   # all inside the window
        for i in late + late:                                 # ... each twice
            mem.publish(r2r(1), sealed[i])
        assert [p for _, p in items(rx)] == [state(1, seq=top)] + [state(1, seq=i) for i in late]
        assert mem.counters.reasons == {"replay": len(late)}
        # top + 1 moved the window up: top + 2 - WINDOW is its oldest, those below are too old
        for i in (top + 1 - WINDOW, top - WINDOW, 0, 5):
            mem.publish(r2r(1), sealed[i])
        assert items(rx) == [] and mem.counters.reasons == {"replay": len(late) + 4}
        mem.publish(r2r(1), sealed[top + 2 - WINDOW])        # the window's oldest, not seen yet
        assert [p for _, p in items(rx)] == [state(1, seq=top + 2 - WINDOW)]
        # a jump far ahead empties the window
        far = [tx.seal(r2r(1), state(1, seq=1000 + i)) for i in range(3 * WINDOW)]
        mem.publish(r2r(1), far[-1])
        mem.publish(r2r(1), far[0])                          # new, but far older than the window
        mem.publish(r2r(1), far[-2])                         # new, just below
        assert [p for _, p in items(rx)] == [state(1, seq=1000 + 3 * WINDOW - 1), state(1, seq=1000 + 3 * WINDOW - 2)]
        assert mem.counters.reasons == {"replay": len(late) + 5}


async def test_a_restarted_sender_is_accepted_after_its_old_incarnation() -> None:
    async with _listening() as (mem, old, rx):
        recorded = []
        for i in range(1, 1001):                              # a long life, then a crash
            recorded.append(old.seal(r2r(1), state(1, seq=i)))
        for p in recorded[-3:]:
            mem.publish(r2r(1), p)
        new = AuthBus(mem, KEY)                               # the same robot, a new process
        new.publish(r2r(1), state(1, seq=1))
        new.publish(r2r(1), state(1, seq=2))
        assert [p for _, p in items(rx)] == [state(1, seq=i) for i in (998, 999, 1000, 1, 2)]
        for p in recorded[-1:] + recorded[:2]:                # the old incarnation, replayed
            mem.publish(r2r(1), p)
        assert items(rx) == [] and mem.counters.reasons == {"replay": 3}


async def test_every_receiver_of_one_in_memory_payload_accepts_it_once() -> None:
    """The in-memory bus hands one object to every receiver, all on one AuthBus (run.py):
    each robot judges it for itself, and a replay of that object is refused by each."""
    mem = MemoryBus()
    bus = AuthBus(mem, KEY)                                   # world and robots share it
    try:
        inboxes = [Inbox() for _ in range(3)]
        for i, ib in enumerate(inboxes):
            bus.subscribe(key(TEAM, "r2r") + "/*", ib, owner=i + 2)   # not 1: no echo to the sender
        wire = Inbox()
        mem.subscribe(r2r(1), wire)
        bus.publish(r2r(1), state(1))
        assert [items(ib) for ib in inboxes] == [[(r2r(1), state(1))]] * 3
        (_, sealed), = items(wire)
        mem.publish(r2r(1), sealed)                           # the cached object, again
        assert [items(ib) for ib in inboxes] == [[]] * 3
        assert mem.counters.reasons == {"replay": 3}
        # a second AuthBus on that bus (another process's view): it never saw the object
        other = AuthBus(mem, KEY)
        late = Inbox()
        other.subscribe(key(TEAM, "r2r") + "/*", late, owner=7)
        mem.publish(r2r(1), sealed)
        assert items(late) == [(r2r(1), state(1))] and mem.counters.reasons == {"replay": 6}
        mem.publish(r2r(1), sealed)
        assert items(late) == [] and mem.counters.reasons == {"replay": 10}
    finally:
        await bus.close()


async def test_a_subscription_declared_again_keeps_its_memory() -> None:
    """transport/hosted.py closes and declares a sender's subscription as the topology
    changes: a replay right after it is declared again is still refused."""
    mem = MemoryBus()
    tx, rx_bus = AuthBus(mem, KEY), AuthBus(mem, KEY)
    try:
        rx = Inbox()
        sub = rx_bus.subscribe(r2r(1), rx)
        sealed = tx.seal(r2r(1), state(1))
        mem.publish(r2r(1), sealed)
        sub.close()
        sub.close()                                           # twice is fine
        rx_bus.subscribe(r2r(1), rx)
        other = Inbox()
        rx_bus.subscribe(r2r(1), other)                       # a second one: a state of its own
        mem.publish(r2r(1), sealed)
        assert items(rx) == [(r2r(1), state(1))] and items(other) == [(r2r(1), state(1))]
        assert mem.counters.reasons == {"replay": 1}
    finally:
        await tx.close()


async def test_garbage_and_forgeries_make_no_receiver_state() -> None:
    mem = MemoryBus()
    bus = AuthBus(mem, KEY)
    try:
        rx = Inbox()
        bus.subscribe("formation/*/r2r/*", rx, owner=0)
        for i in range(1, 51):                                # not 0: no echo to the owner
            mem.publish(r2r(i), bytes(OVERHEAD + i))
            mem.publish(r2r(i), AuthBus(MemoryBus(), OTHER).seal(r2r(i), state(i)))
        assert items(rx) == [] and mem.counters.reasons == {"bad-mac": 100}
        assert sum(len(seen) for slot in bus._free.values() for seen in slot) == 0
        verifier = mem._subs[0].inbox
        assert verifier.seen == {}
    finally:
        await bus.close()


# --------------------------------------------------------------------------- over Zenoh



async def test_over_zenoh_forged_radio_messages_are_rejected_and_counted() -> None:
    async with zenoh_pair() as (a, b):
        rx_bus = AuthBus(a, KEY)                 # a robot process with the team key
        good = AuthBus(b, KEY)                   # another robot of the team ...
        stranger = b                             # ... and, beside it, a bus without the key
        wrong = AuthBus(b, OTHER)                # ... and one with another team's key
        assert rx_bus.filters_range is True and rx_bus.peers() >= 1   # forwarded to ZenohBus
        rx = Inbox()
        rx_bus.subscribe(key(TEAM, "r2r") + "/*", rx, owner=0)
        await sync(good, rx_bus)
        forged = [state(i % 3 + 1, x=9.0, seq=100 + i) for i in range(20)]
        for i, p in enumerate(forged):
            (stranger if i % 2 else wrong).publish(r2r(i % 3 + 1), p)
        valid = [state(1, seq=i) for i in range(1, 11)]
        for p in valid:
            good.publish(r2r(1), p)
        await wait_until(lambda: len(rx) >= len(valid), f"{len(valid)} valid messages")
        await wait_until(lambda: a.counters.reasons.get("bad-mac", 0) >= len(forged), "forged ones counted")
        got = items(rx)
        assert [p for _, p in got] == valid and {k for k, _ in got} == {r2r(1)}
        assert a.counters.reasons == {"bad-mac": len(forged)}


# --------------------------------------------------------------------------- whole runs


def test_a_keyed_run_completes_while_forgers_without_the_key_are_rejected(tmp_path: Path) -> None:
    sc = from_dict(small())

    async def chaos(bus: AuthBus) -> None:
        raw = bus.inner                           # below the signer: no tag
        wrong = AuthBus(raw, OTHER)               # signed with another key
        for i in range(200):
            await asyncio.sleep(0.05)
            # well-formed, right sender on the right key, right team: only the tag is wrong
            raw.publish(r2r(1), state(1, x=5.0, seq=10_000 + i))
            wrong.publish(r2r(2), state(2, x=-5.0, seq=10_000 + i))
            raw.publish(r2r(0), m.encode(m.Negotiate(0, TEAM, 0, 1, 0, 0.0, True, 7)))
            wrong.publish(r2r(2), m.encode(m.Verdict(2, TEAM, 0, 1, 0, 2, 7)))
            raw.publish(key(TEAM, "cmd", i % 3), m.encode(m.Command(i % 3, 0.0, 0.2, 3.0)))

    s = run(sc, out=tmp_path, chaos=chaos, key=KEY)
    assert s["completed"] and s["collisions"] == 0
    reasons = s["rejected_reasons"]
    assert reasons.get("bad-mac", 0) > 0
    assert set(reasons) == {"bad-mac"}            # nothing forged got as far as decoding


def test_the_key_does_not_change_a_run(tmp_path: Path) -> None:
    """Signing is transparent: the same seed gives the same trace with and without a key."""
    sc = from_dict(small(duration=20.0))
    run(sc, out=tmp_path / "plain")
    s = run(sc, out=tmp_path / "keyed", key=KEY)
    assert s["messages"]["rejected"] == 0
    assert (tmp_path / "plain" / "trace.jsonl").read_bytes() == (tmp_path / "keyed" / "trace.jsonl").read_bytes()


def test_the_key_does_not_change_a_run_on_a_network_that_delays_reorders_and_duplicates(tmp_path: Path) -> None:
    """The network model's copies ([network] duplicate) are not replays: they reach the
    actor as without a key (transport/memory.py, ``put_copy``), and every delivery is
    handled when it would be without a key (``_HandlingVerifier``): the same trace.  The
    first 10 s of the stress scenario dup20 (delay, jitter, 20 % duplicates) tell both
    apart: refusing the copies, or delivering through ``put``, changes its trace."""
    sc = msgspec.structs.replace(load(ROOT / "scenarios" / "stress" / "dup20.toml"), duration=10.0)
    plain = run(sc, seed=1, out=tmp_path / "plain")
    s = run(sc, seed=1, out=tmp_path / "keyed", key=KEY)
    assert s["messages"] == plain["messages"] and s["messages"]["rejected"] == 0
    assert s["messages"]["delivered"] > 1.1 * (s["messages"]["sent"] - s["messages"]["dropped"])   # copies
    assert (tmp_path / "plain" / "trace.jsonl").read_bytes() == (tmp_path / "keyed" / "trace.jsonl").read_bytes()


async def test_a_copy_of_the_network_model_is_not_a_replay_but_a_payload_sent_again_is() -> None:
    async with _listening() as (mem, tx, rx):
        verifier = mem._subs[0].inbox
        sealed = tx.seal(r2r(1), state(1))
        verifier.put_copy(r2r(1), sealed)                # the model's copy, first: no memory of it
        mem.publish(r2r(1), sealed)
        verifier.put_copy(r2r(1), sealed)                # ... and after
        verifier.put_copy(r2r(1), _tamper_tag(sealed))   # a copy is still checked for its MAC
        assert items(rx) == [(r2r(1), state(1))] * 3 and mem.counters.reasons == {"bad-mac": 1}
        mem.publish(r2r(1), sealed)                      # sent again: a replay
        assert items(rx) == [] and mem.counters.reasons == {"bad-mac": 1, "replay": 1}


def test_run_takes_the_key_from_the_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(ENV_KEY, KEY.hex())
    seen: list[object] = []

    async def chaos(bus: object) -> None:
        seen.append(bus)

    run(from_dict(small(duration=2.0)), out=tmp_path, chaos=chaos)
    assert isinstance(seen[0], AuthBus) and seen[0]._key == KEY


# --------------------------------------------------------------------------- command line


def _scenario_file(tmp_path: Path, duration: float = 60.0) -> Path:
    sc = small(duration)
    lines = [f'name = "{sc["name"]}"', f"seed = {sc['seed']}", f"duration = {duration}", f'team = "{TEAM}"',
             "[robots]", "count = 3", f"start = {json.dumps(sc['robots']['start'])}",
             "[[formations]]", 'name = "triangle"', f"points = {json.dumps(sc['formations'][0]['points'])}"]
    p = tmp_path / "small.toml"
    p.write_text("\n".join(lines) + "\n")
    return p


def test_cli_missing_key_file_is_exit_2_and_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from formation.tools.cli.main import main

    scenario, missing = _scenario_file(tmp_path), str(tmp_path / "nope.key")
    for argv in (["run", str(scenario), "--out", str(tmp_path / "o"), "--key-file", missing],
                 ["run", str(scenario), "--out", str(tmp_path / "o"), "--transport", "zenoh", "--key-file", missing],
                 ["world", str(scenario), "--out", str(tmp_path / "o"), "--key-file", missing],
                 ["agent", str(scenario), "--id", "0", "--key-file", missing]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "no such file" in err[0] and "Traceback" not in err[0], (argv, err)


def test_cli_run_with_a_key_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from formation.tools.cli.main import main

    f = tmp_path / "team.key"
    f.write_text(KEY.hex())
    assert main(["run", str(_scenario_file(tmp_path)), "--out", str(tmp_path / "o"), "--key-file", str(f),
                 "--quiet"]) == 0
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["completed"] and s["messages"]["rejected"] == 0


# --------------------------------------------------------------------------- processes over zenoh


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in (ENV_KEY, ENV_KEY_FILE)}
    return {**env, "PYTHONUNBUFFERED": "1"}


def test_keyed_run_over_zenoh_processes_completes(tmp_path: Path) -> None:
    """World and agents as processes, every one given the key file (tools/launch/deploy.py)."""
    f = tmp_path / "team.key"
    f.write_text(KEY.hex())
    out = tmp_path / "run"
    res = subprocess.run([sys.executable, "-m", "formation.tools.cli", "run", str(_scenario_file(tmp_path)),
                          "--out", str(out), "--transport", "zenoh", "--speed", "4", "--wait", "60",
                          "--key-file", str(f), "--quiet"],
                         cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=240)
    log = (out / "processes.log").read_text() if (out / "processes.log").is_file() else ""
    assert res.returncode == 0, res.stdout + res.stderr + log
    s = json.loads((out / "summary.json").read_text())
    assert s["completed"] and s["stats_from"] == [0, 1, 2]
    assert s["messages"]["delivered"] > 0 and s["messages"]["rejected"] == 0


def test_a_process_with_another_key_is_not_let_in(tmp_path: Path) -> None:
    """The world refuses the hello of an agent signed with another key and says why."""

    scenario = _scenario_file(tmp_path)
    good, bad = tmp_path / "team.key", tmp_path / "other.key"
    good.write_text(KEY.hex())
    bad.write_text(OTHER.hex())
    hub = f"tcp/127.0.0.1:{free_port()}"
    py = [sys.executable, "-m", "formation.tools.cli"]
    procs: list[subprocess.Popen] = []
    try:
        world = subprocess.Popen(py + ["world", str(scenario), "--listen", hub, "--out", str(tmp_path / "run"),
                                       "--wait", "3", "--key-file", str(good)],
                                 cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        procs.append(world)
        procs.append(subprocess.Popen(py + ["agent", str(scenario), "--id", "0", "--connect", hub, "--listen",
                                            "tcp/127.0.0.1:0", "--wait", "30", "--key-file", str(bad)],
                                      cwd=ROOT, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        out, _ = world.communicate(timeout=60)
        assert world.returncode == 1, out
        last = out.strip().splitlines()[-1]
        assert "did not come up" in last and "bad MAC" in last and "Traceback" not in out
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=10)
