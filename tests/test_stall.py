"""A robot that stalls (scenarios' ``[[faults]] kind = "stall"``, in memory): its actor
neither runs nor reads its inbox from ``at`` to ``until`` (tools/launch/stall.py), its
body stops at the world's command timeout, and it comes back with its old incarnation, a
backlog and overdue timers.  The team survives it: every run completes and passes
`formation verify`, no role is held twice, nobody touches anybody.  The 1-3-10 s x seeds
1-10 matrix is measured in docs/stress.md; here a few of its runs."""

from __future__ import annotations

import asyncio
import hashlib
import json
import math
import tomllib
from pathlib import Path

import pytest

from formation.scenarios.load import from_dict
from formation.tools.cli.verify import text
from formation.tools.launch.run import run
from formation.tools.view.verify import verify
from formation.transport.bus import HandlingInbox, Inbox

STALL = Path(__file__).resolve().parents[1] / "scenarios" / "stress" / "stall.toml"


def _scenario(at: float, length: float, robot: int = 2, start: str = "moments"):
    data = tomllib.loads(STALL.read_text())
    data["faults"] = [{"at": at, "until": at + length, "kind": "stall", "robot": robot}]
    data.setdefault("placement", {})["power_start"] = start
    return from_dict(data, f"stall {length:g} s at {at:g} s")


def _run(tmp: Path, at: float, length: float, seed: int, robot: int = 2,
         start: str = "moments") -> tuple[dict, list[dict], list[dict]]:
    """``start = "fixed"``: the power method from (1, 0), the X reached later — the timeline
    the cases of a stall on the way to the X below were found on."""
    out = tmp / f"stall-{at:g}-{length:g}-{seed}"
    s = run(_scenario(at, length, robot, start), seed=seed, out=out)
    report = verify(out)
    assert report.ok, "\n".join(text(report))
    lines = [json.loads(x) for x in (out / "trace.jsonl").read_text().splitlines()]
    events = [e for e in lines if e["type"] == "event"]
    frames = [e for e in lines if e["type"] == "frame"]
    assert s["completed"] and s["collisions"] == 0
    for f in s["formations"]:
        roles = [r for r in f["assignment"] if r is not None]
        assert len(roles) == len(set(roles)), f
    return s, events, frames


@pytest.mark.parametrize("length,seed", [(1.0, 1), (3.0, 2), (10.0, 1), (10.0, 4)])
def test_a_stall_mid_triangle_is_survived(tmp_path: Path, length: float, seed: int) -> None:
    """Robot 2 stops 12 s in, driving to its point of the triangle (N = M): it says
    nothing while stopped, its body stops at the command timeout, the world calls it
    silent; continued, its loop is late by the stall and it listens before it decides."""
    at = 12.0
    s, events, frames = _run(tmp_path, at, length, seed)
    until = at + length
    assert s["formations"][0]["completed_at"] > at                 # (on its way, not done)
    mine = [e for e in events if e["robot"] == 2 and at < e["t"] < until]
    assert {e["kind"] for e in mine} <= {"silent"}, mine          # a stopped process says nothing
    faults = [(e["t"], e["fault"]) for e in events if e["kind"] == "fault"]
    assert faults == [(at, "stall"), (until, "stall_end")]
    silent = next(e for e in events if e["robot"] == 2 and e["kind"] == "silent")
    assert at <= silent["since"] <= at + 0.5 + 1e-9                # its last command, plus the world's timeout
    assert any(e["robot"] == 2 and e["kind"] == "heard" and e["t"] >= until for e in events)
    late = next(e for e in events if e["robot"] == 2 and e["kind"] == "late_loop")
    assert late["t"] == until and late["late"] == pytest.approx(length, abs=0.11)
    # its body stood still from the world's command timeout until it came back
    held = [f["poses"][2][:2] for f in frames if at + 0.6 <= f["t"] <= until]
    assert max(math.dist(held[0], q) for q in held) < 1e-9, held


def test_a_stall_of_a_robot_the_team_cannot_do_without_for_the_x(tmp_path: Path) -> None:
    """Robot 2 stops 50 s in for 10 s, on its way to its point of the X (five points, six
    robots; seed 10): the team takes it for dead, and its body, 10 cm from the point,
    blocks it without standing on it (agents/bodies.py, ``holding``).  The surplus robot,
    which senses the body, moves the X onto it (``revised``); robot 2, back, stands on
    its point, and the X completes with all five roles held."""
    s, events, _ = _run(tmp_path, 50.0, 10.0, 10, start="fixed")
    x = s["formations"][1]
    moved = [e for e in events if e["kind"] == "revised" and e["epoch"] == 1]
    assert moved and 50.0 < moved[0]["t"] < 60.0
    assert any(e["kind"] == "peer_down" and e["peer"] == 2 for e in events)
    assert any(e["kind"] == "peer_up" and e["peer"] == 2 and e["t"] >= 60.0 for e in events)
    assert x["completed_at"] > 60.0 and x["assignment"][2] is not None
    assert sorted(r for r in x["assignment"] if r is not None) == [0, 1, 2, 3, 4]


def test_a_body_beyond_blocking_range_of_a_point_leaves_it_to_the_surplus_robot(tmp_path: Path) -> None:
    """The same stall on seed 1 leaves robot 2's body 13.2 cm from its point, just beyond
    ``blocking``: the surplus robot 5, out of robot 2's radio range, takes the point once
    its neighbours' word that robot 2 is dead reaches it (agents/deaths.py), and drives
    onto it round the body; robot 2, back before robot 5 got there and nearer, wins it
    back by Algorithm 1.  The X completes with all five roles held once."""
    s, events, _ = _run(tmp_path, 50.0, 10.0, 1, start="fixed")
    x = s["formations"][1]
    told = next(e["t"] for e in events if e["kind"] == "peer_down" and e["robot"] == 5 and e["peer"] == 2)
    took = next(e["t"] for e in events if e["kind"] == "role" and e["robot"] == 5 and e["t"] > 50.0
                and e["reason"] == "available")
    assert 50.0 < told <= took < 60.0
    assert sorted(r for r in x["assignment"] if r is not None) == [0, 1, 2, 3, 4]
    assert [x["assignment"][2], x["assignment"][5]].count(3) == 1
    took = next(e for e in events if e["robot"] == 5 and e["kind"] == "role" and e["epoch"] == 1
                and 50.0 < e["t"] < 60.0)
    assert (took["role"], took["reason"]) == (3, "available")


def test_a_robot_back_from_a_stall_gives_up_the_role_another_took_meanwhile(tmp_path: Path) -> None:
    """Robot 2 stops 44.6 s in, 25 cm from its point of the X; the surplus robot 5 takes
    that role while robot 2 is away (its line stale, its body not on the point).
    Continued with its old line, robot 2 still claims the role: the two settle it by
    Algorithm 1 — robot 5, nearer, wins — and robot 2 becomes the surplus.  The X
    completes with every role held once."""
    s, events, _ = _run(tmp_path, 44.6, 10.0, 1, start="fixed")
    took = [e for e in events if e["robot"] == 5 and e["kind"] == "role" and e["epoch"] == 1
            and 44.6 < e["t"] < 54.6]
    assert [e["role"] for e in took] == [3]     # (by "available" or its own Hungarian: the same claim)
    # back, it claims its old role again (its old line), then loses it to robot 5
    lost = next(e for e in events if e["robot"] == 2 and e["kind"] == "role" and e["t"] > 54.6
                and e["reason"] == "lost")
    assert (lost["lost"], lost["to"]) == (3, 5)
    assert s["formations"][1]["assignment"][5] == 3 and s["formations"][1]["assignment"][2] is None


def test_a_stalled_run_is_the_same_run_every_time(tmp_path: Path) -> None:
    digests = []
    for k in range(2):
        out = tmp_path / f"r{k}"
        run(_scenario(20.0, 3.0), seed=3, out=out)
        digests.append(hashlib.sha256((out / "trace.jsonl").read_bytes()).hexdigest())
    assert digests[0] == digests[1]


async def test_a_held_inbox_queues_in_order_and_wakes_nobody_until_released() -> None:
    handled: list[str] = []
    inbox = HandlingInbox(lambda k, p: handled.append(k))
    got: list[str] = []

    async def reader(box: Inbox) -> None:
        async for k, _ in box:
            got.append(k)

    task = asyncio.create_task(reader(inbox))
    await asyncio.sleep(0)
    inbox.hold()
    inbox.deliver("a", b"")                  # idle, but held: queued, not handled
    inbox.put("b", b"")
    await asyncio.sleep(0.01)
    assert handled == [] and got == [] and len(inbox) == 2 and inbox.held
    inbox.release()
    await asyncio.sleep(0.01)
    assert got == ["a", "b"] and not inbox.held
    inbox.hold()
    inbox.put("c", b"")
    inbox.close()                            # a stop during a stall ends the reader
    await asyncio.wait_for(task, 1.0)
    assert got == ["a", "b", "c"]
