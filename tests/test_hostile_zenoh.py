"""Hostile traffic on the real transport: an outside zenoh session sends random, mutated
and forged payloads onto every key of the layout (transport/bus.py, ``LAYOUT``) of a
live run of four robot processes and the world, with and without a team key.

What is asserted, exactly: each payload reaches the subscribers its key has while the
clock runs (tests/hostile.py, ``targets``: radio range covers the team, so a robot's radio
key has the three other robot processes; pose/nbrs the robot's; control every robot;
cmd/report the world, for any id; hello nobody once the clock runs; alive nobody), and
summary.json's ``rejected_reasons`` equal, reason for reason, the sum over payloads and
receivers of what each receiver must make of it (``Attack.verdict``) — with a key every
one is ``bad-mac`` or ``replay``; without, the receivers' checks decide, and what
passes them is a well-formed forgery, counted apart (``Attack.accepted``).  The sum of
the reasons is ``messages.rejected``, over every process.  Nothing else is rejected, the
run completes and no process crashes.

The full size (100,000 payloads: 50,000 with a key, 50,000 without) is ``soak``, left out
of the default suite (``pytest -m soak`` runs it, about 13 min on 2 cores); the default
suite sends 3,000 per run.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import zenoh
from hostile import UPPER, Attack
from test_zenoh_runs import SMALL, Cluster, _verify

from formation.scenarios.load import load
from formation.transport.bus import LAYOUT
from formation.transport.zenoh import ZenohOptions, open_session

KEY = bytes(range(32))
# the small scenario, radio range over the whole team, and ``2 + 3 * laps`` formations:
# long enough that the attack and its handling end well before the run does
LAP = """
[[formations]]
name = "line{i}"
points = [[0.0, 0.0], [0.3, 0.0], [0.6, 0.0]]
[[formations]]
name = "triangle{i}"
points = [[0.0, 0.0], [0.4, 0.0], [0.2, 0.35]]
[[formations]]
name = "pair{i}"
points = [[0.0, 0.0], [0.35, 0.0]]
"""


def scenario_text(laps: int, duration: float) -> str:
    return (SMALL.format(duration=duration) + "".join(LAP.format(i=i) for i in range(laps))
            + "[radio]\nrange = 50.0\n")


@pytest.fixture
def run(tmp_path: Path):
    c = Cluster(tmp_path)
    try:
        yield c
    finally:
        c.stop()


def _start(cluster: Cluster, scenario: Path, out: Path, args: tuple[str, ...]):
    world = cluster.world(scenario, out, *args)
    for i in range(4):
        cluster.agent(scenario, i, *args)
    t_end = time.monotonic() + 90
    while "starting the clock" not in cluster.log("world"):
        assert time.monotonic() < t_end and world.poll() is None, cluster.log("world")
        time.sleep(0.1)
    return world


def attack(tmp_path: Path, cluster: Cluster, count: int, keyed: bool, seed: int = 1, laps: int = 1,
           speed: float = 2.0, duration: float = 200.0) -> tuple[dict, Attack]:
    scenario = tmp_path / "hostile.toml"
    scenario.write_text(scenario_text(laps, duration))
    sc = load(scenario)
    args: tuple[str, ...] = ("--speed", str(speed), "--wait", "90")
    if keyed:
        key_file = tmp_path / "team.key"
        key_file.write_text(KEY.hex())
        args += ("--key-file", str(key_file))
    out = tmp_path / "run"
    world = _start(cluster, scenario, out, args)
    outsider = open_session(ZenohOptions(connect=[cluster.hub], listen=["tcp/127.0.0.1:0"]))
    try:
        recorded: list[tuple[str, bytes]] = []
        sub = outsider.declare_subscriber("formation/team/**",
                                          lambda s: recorded.append((str(s.key_expr), s.payload.to_bytes())))
        time.sleep(2.0)                                  # the run's real payloads, and routes to every process
        sub.undeclare()
        kinds = {k.split("/")[2] for k, _ in list(recorded)}
        assert {"r2r", "pose", "nbrs", "cmd", "report", "hello"} <= kinds, kinds
        hostile = Attack(sc.robots.count, len(sc.formations), list(recorded), seed, KEY if keyed else None)
        t0 = time.monotonic()
        for k, p in hostile.payloads(count):
            outsider.put(k, p, congestion_control=zenoh.CongestionControl.BLOCK)   # none dropped here
        sent_in = time.monotonic() - t0
        time.sleep(3.0 + sent_in)                        # handled before the run ends
        assert world.poll() is None, "the run ended before every hostile payload was handled"
    finally:
        outsider.close()
    # with a key the run completes; without, forged messages can keep it from completing
    # (docs/security.md): it ends at its duration, and still writes its summary
    assert world.wait(timeout=600) in ((0,) if keyed else (0, 1)), cluster.log("world")
    for name, p in cluster.procs.items():
        assert name == "world" or p.wait(timeout=30) == 0, (name, cluster.log(name))
    for name in cluster.procs:
        assert "Traceback" not in cluster.log(name), cluster.log(name)
    s = json.loads((out / "summary.json").read_text())
    s["_attack"] = {"sent": hostile.sent, "deliveries": hostile.delivered, "accepted": hostile.accepted,
                    "seconds": round(sent_in, 1), "by_kind": hostile.by_kind}
    (tmp_path / "attack.json").write_text(json.dumps(s["_attack"]))
    return s, hostile


def _check(s: dict, hostile: Attack) -> None:
    assert s["stats_from"] == [0, 1, 2, 3], s
    reasons, expected = s["rejected_reasons"], hostile.expected
    assert sum(reasons.values()) == s["messages"]["rejected"], reasons
    exact = {r: k for r, k in reasons.items() if r not in UPPER}
    assert exact == {r: k for r, k in sorted(expected.items()) if r not in UPPER}, (reasons, expected)
    assert all(reasons.get(r, 0) <= expected.get(r, 0) for r in UPPER), (reasons, expected)
    assert set(hostile.by_kind) == {kk.kind for kk in LAYOUT}


@pytest.mark.parametrize("keyed", [True, False], ids=["key", "no-key"])
def test_hostile_payloads_on_every_key_are_each_counted_and_the_run_completes(
        tmp_path: Path, run: Cluster, keyed: bool) -> None:
    s, hostile = attack(tmp_path, run, 3_000, keyed)
    _check(s, hostile)
    if keyed:
        assert hostile.accepted == 0 and set(s["rejected_reasons"]) == {"bad-mac", "replay"}
        assert s["completed"] and s["collisions"] == 0
        _verify(tmp_path / "run")


@pytest.mark.soak
@pytest.mark.parametrize("keyed", [True, False], ids=["key", "no-key"])
def test_100000_hostile_payloads(tmp_path: Path, run: Cluster, keyed: bool) -> None:
    s, hostile = attack(tmp_path, run, 50_000, keyed, seed=2, laps=4, speed=1.0, duration=400.0)
    _check(s, hostile)
    print(json.dumps({"keyed": keyed, **s["_attack"], "completed": s["completed"],
                      "min_separation": s["min_separation"], "collisions": s["collisions"],
                      "completed_at": [f["completed_at"] for f in s["formations"]],
                      "rejected_reasons": s["rejected_reasons"]}))
    if keyed:
        assert hostile.accepted == 0 and s["completed"] and s["collisions"] == 0
        _verify(tmp_path / "run")
