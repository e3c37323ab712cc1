"""Whole runs: the robots, the world and the bus together, judged from the run's files."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from formation.scenarios.load import from_dict, load
from formation.tools.cli.main import main as cli
from formation.tools.cli.verify import text
from formation.tools.launch.run import run
from formation.tools.view.verify import verify as check

ROOT = Path(__file__).resolve().parents[1]


def verify(run_dir: Path) -> str:
    """`formation verify`'s verdict line on the run (tools/view/verify.py); it must pass."""
    report = check(run_dir)
    assert report.ok, "\n".join(text(report))
    return text(report)[-1]


def read_trace(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "trace.jsonl").read_text().splitlines()]


def test_paper_scenario_completes_and_verifies(tmp_path: Path) -> None:
    sc = load(ROOT / "scenarios" / "paper_switching.toml")
    s = run(sc, seed=1, out=tmp_path)
    assert s["completed"] and s["collisions"] == 0
    assert [f["name"] for f in s["formations"]] == ["triangle", "X", "circle"]
    x = s["formations"][1]["assignment"]
    assert x.count(None) == 1 and sorted(r for r in x if r is not None) == [0, 1, 2, 3, 4]
    assert s["premature"]["switched_early"] == 0
    assert verify(tmp_path).startswith("ok")
    # airtime split by what the robots were doing: broadcasts at agree_rate (20 Hz) while
    # agreeing, at rate (10 Hz, plus Algorithm 1's messages) the rest of the time
    agreeing, moving = s["radio"]["agreeing"], s["radio"]["moving"]
    assert 0 < agreeing["share"] < 1 and agreeing["share"] + moving["share"] == pytest.approx(1, abs=2e-3)
    assert 18 < agreeing["messages_per_robot_s"] <= 20.5 and 9.5 < moving["messages_per_robot_s"] < 11
    whole = agreeing["share"] * agreeing["bytes_per_robot_s"] + moving["share"] * moving["bytes_per_robot_s"]
    assert whole == pytest.approx(s["radio"]["bytes_per_robot_s"], rel=1e-3)
    # the trace says how it happened: every robot agreed on one placement per formation
    events = [r for r in read_trace(tmp_path) if r["type"] == "event"]
    for k in range(3):
        places = {(round(e["cx"], 9), round(e["cy"], 9), round(e["qx"], 9), round(e["qy"], 9))
                  for e in events if e["kind"] == "placement" and e["epoch"] == k}
        assert len(places) >= 1
        spread = np.ptp(np.array(list(places)), axis=0) if len(places) > 1 else np.zeros(4)
        assert spread.max() < 1e-3, places


def test_on_a_channel_narrower_than_the_team_wants_the_robots_wait_for_it_and_finish(tmp_path: Path) -> None:
    """The paper scenario on a 100 kbit/s channel shared by all six robots, less than their
    broadcasts at 10-20 Hz want: a robot whose last broadcast still waits for the medium
    skips the next (agents/actor.py, ``_broadcast_due``), so nothing piles up in the queues
    — a message waits a fraction of a second, none is dropped at a full queue — and the
    team completes every formation, later than on an unlimited radio."""
    import tomllib

    data = tomllib.loads((ROOT / "scenarios" / "paper_switching.toml").read_text())
    data.setdefault("network", {})["capacity"] = 100_000.0
    s = run(from_dict(data, "narrow"), seed=1, out=tmp_path)
    assert s["completed"] and s["collisions"] == 0
    ch = s["channel"]
    assert ch["queue_dropped"] == 0 and ch["queue_max"] <= 2 and ch["wait_max"] < 0.5, ch
    assert 8 < s["radio"]["messages_per_robot_s"] < 14           # what the channel carries
    assert verify(tmp_path).startswith("ok")


def test_same_seed_gives_byte_identical_trace(tmp_path: Path) -> None:
    sc = load(ROOT / "scenarios" / "paper_switching.toml")
    run(sc, seed=3, out=tmp_path / "a")
    run(sc, seed=3, out=tmp_path / "b")
    assert (tmp_path / "a" / "trace.jsonl").read_bytes() == (tmp_path / "b" / "trace.jsonl").read_bytes()
    other = run(sc, seed=4, out=tmp_path / "c")
    assert other["completed"]
    assert (tmp_path / "a" / "trace.jsonl").read_bytes() != (tmp_path / "c" / "trace.jsonl").read_bytes()


def _generated(seed: int) -> dict:
    """A scenario nobody tuned for: 3-12 robots, random shapes, N > M, N = M and N < M."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 13))
    forms = []
    for _ in range(2):
        m = int(max(2, n + rng.choice([0, -1, -2, 1])))
        s = float(rng.uniform(0.3, 0.42))
        kind = ["ring", "grid", "random"][int(rng.integers(3))]
        if kind == "ring":
            r = s / (2 * math.sin(math.pi / m))
            pts = [[r * math.cos(2 * math.pi * k / m), r * math.sin(2 * math.pi * k / m)] for k in range(m)]
        elif kind == "grid":
            c = math.ceil(math.sqrt(m))
            pts = [[(k % c) * s, (k // c) * s] for k in range(m)]
        else:
            pts = []
            while len(pts) < m:
                p = rng.uniform(0, s * math.sqrt(m) * 1.5, 2)
                if all(math.dist(p, q) >= s for q in pts):
                    pts.append([float(p[0]), float(p[1])])
        forms.append({"name": f"{kind}{m}", "points": pts})
    side = 0.35 * math.sqrt(n) + 0.6
    return {"name": f"generated-{seed}", "robots": {"count": n, "spawn": [[0.0, side], [0.0, side]]},
            "network": {"delay": 0.03, "jitter": 0.01, "loss": 0.05},
            "sensing": {"position_noise": 0.003, "heading_noise": 0.01}, "formations": forms}


@pytest.mark.parametrize("seed", [11, 12, 13, 14])
def test_generated_scenarios_complete(tmp_path: Path, seed: int) -> None:
    sc = from_dict(_generated(seed))
    s = run(sc, seed=seed, out=tmp_path)
    assert s["completed"], s
    assert s["collisions"] == 0
    assert verify(tmp_path).startswith("ok")


GRID10 = [[0.4530295336198452 * (k % 4), 0.4530295336198452 * (k // 4)] for k in range(10)]


@pytest.mark.parametrize("case", [
    # five robots, one point: four without a role crowd its clearance circle — each must
    # find a spot another has not taken, or it never counts as done
    {"name": "one-point", "robots": {"count": 5, "spawn": [[0.0, 1.57], [0.0, 1.12]]}, "radio": {"range": 0.8},
     "placement": {"view": "team"}, "formations": [{"name": "point", "points": [[0.38, 0.0]]}]},
    # fourteen robots on a grid of ten through 30 % loss: two of the four left over wanted
    # the same spot between two points, and the formation never completed
    {"name": "grid-surplus", "robots": {"count": 14, "spawn": [[0.0, 2.619160170741759], [0.0, 1.8708286933869707]]},
     "network": {"delay": 0.1, "jitter": 0.005, "loss": 0.3}, "sensing": {"position_noise": 0.003},
     "formations": [{"name": "grid10", "points": GRID10}]},
], ids=["one-point", "grid-surplus"])
def test_robots_left_over_do_not_wait_for_each_other(tmp_path: Path, case: dict) -> None:
    """Found by a campaign of random scenarios (seeds 1316 and 1252 of that campaign)."""
    seed = {"one-point": 1316, "grid-surplus": 1252}[case["name"]]
    s = run(from_dict({**case, "duration": 300.0}), seed=seed, out=tmp_path)
    assert s["completed"], s
    assert s["collisions"] == 0
    assert verify(tmp_path).startswith("ok")


DATA = Path(__file__).parent / "data"


@pytest.mark.parametrize("name", [
    # 19 robots; a partition cuts three off: the majority gives their points to robots left
    # over and completes — the three, regrouping, must not claim their old points still
    "partition-majority",
    # 24 robots with a 0.8 m radio: a robot left over strays out of range of everyone, all
    # its board goes stale at once, and it must not take a point another robot drives to
    "surplus-out-of-range",
])
def test_no_role_is_held_twice_when_robots_lose_touch(tmp_path: Path, name: str) -> None:
    """Scenarios from a campaign of random ones (seeds 5024 and 5036 of it), trimmed."""
    data = json.loads((DATA / f"{name}.json").read_text())
    s = run(from_dict(data), seed=data["seed"], out=tmp_path)
    assert s["completed"], s
    assert s["collisions"] == 0
    for f in s["formations"]:
        roles = [r for r in f["assignment"] if r is not None]
        assert len(roles) == len(set(roles)), f
    assert verify(tmp_path).startswith("ok")


def test_a_side_that_counts_the_other_back_completes_only_with_every_role_held_once(tmp_path: Path) -> None:
    """Campaign case 8005 (8 robots, 6 roles, a 3 | 5 partition for 8.6 s): as it healed,
    the stale window ran out, a surplus robot of the 3 took the role of a robot of the 5,
    and a robot of the 3 that counted 5 robots done again switched on its board's word:
    a role empty, another held twice, a robot 63.8 cm off its point."""
    from formation.tools.study.campaign import problems, scenario
    from formation.tools.study.stress import _job

    fig = _job(("case8005", scenario(8005, faults=True), 8005, str(tmp_path)))
    assert problems(fig) == []


def test_a_majority_that_cannot_fill_the_formation_waits_for_the_side_cut_off(tmp_path: Path) -> None:
    """Campaign case 9638 (9 robots, 7 roles, a 4 | 5 partition from 13 s to 43 s): the
    five, a majority, held five roles of the vee and counted the four they no longer heard
    as dead — nobody in radio range had found them silent — and completed it two roles
    short at 36.6 s.  They wait for them now, and the healed team fills every role."""
    from formation.tools.study.campaign import scenario

    data = scenario(9638, faults=True)
    s = run(from_dict(data), seed=data["seed"], out=tmp_path)
    healed = data["faults"][0]["until"]
    vee = s["formations"][1]
    assert vee["completed_at"] > healed
    assert sum(r is not None for r in vee["assignment"]) == 7
    assert verify(tmp_path).startswith("ok")


def test_a_death_its_neighbours_find_reaches_the_robots_that_never_heard_it(tmp_path: Path) -> None:
    """Campaign case 10303 (13 robots, 9 roles, robot 4 crashes on its way to its point):
    robots out of its range counted its claim when their pulse stopped counting it, as a
    robot cut off keeps its point, and completed 3.9 s after the crash a role short.  Now
    its neighbours tell the team it is dead, the others forget it, and a robot left over
    takes its role before the formation completes."""
    from formation.tools.study.campaign import scenario

    data = scenario(10303, faults=True)
    dead = data["faults"][0]["robot"]
    s = run(from_dict(data), seed=data["seed"], out=tmp_path)
    events = [json.loads(line) for line in (tmp_path / "trace.jsonl").read_text().splitlines()]
    told = {e["robot"] for e in events if e.get("kind") == "peer_down" and e["peer"] == dead and "told" in e}
    assert len(told) >= 3
    second = s["formations"][1]
    assert sum(r is not None for r in second["assignment"]) == 9
    assert verify(tmp_path).startswith("ok")


def test_a_minority_robot_takes_no_point_of_a_robot_its_side_lost_a_moment_ago(tmp_path: Path) -> None:
    """Campaign case 10365 (21 robots, a ring of 19, a 7 | 14 partition from 18 s): the
    far side lapses robot by robot on a minority robot's board, as each robot's last bit
    crossed the cut or did not.  Still counting a majority, robot 20 took the point of
    robot 11, lapsed first, that had been done on it for 0.7 s; the majority completed
    with the role held twice.  A claim just lapsed now stands for TOLD_WITHIN s."""
    from formation.tools.study.campaign import scenario

    data = scenario(10365, faults=True)
    s = run(from_dict(data), seed=data["seed"], out=tmp_path)
    roles = [r for r in s["formations"][0]["assignment"] if r is not None]
    assert len(roles) == len(set(roles)) == 19
    assert verify(tmp_path).startswith("ok")


def test_a_body_that_blocks_a_point_without_filling_it_gets_the_formation_moved_onto_it(tmp_path: Path) -> None:
    """Campaign case 10130 (5 robots, a ring of 4): robot 3 died 9 cm from its point of the
    ring.  The body blocked the point, the team counted it held and completed, and the body
    was not on it (a role short).  Now a robot that senses the body moves the formation
    onto it, and the body holds its role within the tolerance."""
    from formation.tools.study.campaign import scenario

    data = scenario(10130, faults=True)
    s = run(from_dict(data), seed=data["seed"], out=tmp_path)
    events = [json.loads(line) for line in (tmp_path / "trace.jsonl").read_text().splitlines()]
    assert any(e.get("kind") == "revised" and e["epoch"] == 1 for e in events)
    ring = s["formations"][1]
    dead = data["faults"][0]["robot"]
    assert ring["assignment"][dead] is not None
    assert sum(r is not None for r in ring["assignment"]) == 4
    assert verify(tmp_path).startswith("ok")


def test_scenario_files_all_run(tmp_path: Path) -> None:
    """Every shipped scenario loads and runs (briefly) without error."""
    files = sorted((ROOT / "scenarios").rglob("*.toml"))
    assert files
    for f in files:
        sc = load(f)
        short = from_dict({**_as_dict(f), "duration": 5.0})
        s = run(short, seed=sc.seed, out=tmp_path / f.stem)
        assert s["sim_time"] == pytest.approx(5.0)
        assert (tmp_path / f.stem / "trace.jsonl").stat().st_size > 0


def _as_dict(path: Path) -> dict:
    import tomllib

    return tomllib.loads(path.read_text())


def test_cli_exit_codes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    paper = ROOT / "scenarios" / "paper_switching.toml"
    # a run that cannot finish in time: exit 1, summary still written, completed false
    short = tmp_path / "short.toml"
    short.write_text(paper.read_text().replace("duration = 600.0", "duration = 8.0"))
    assert cli(["run", str(short), "--out", str(tmp_path / "s"), "--quiet"]) == 1
    summary = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert summary["completed"] is False and summary["sim_time"] == pytest.approx(8.0)
    assert summary["formations"][0]["completed_at"] is None
    capsys.readouterr()
    # bad flags and bad values: exit 2, one line
    for argv in (["run", str(paper)], ["run", str(paper), "--out", str(tmp_path / "x"), "--transport", "carrier"],
                 ["run", str(paper), "--out", str(tmp_path / "x"), "--seed", "-3"], ["fly"]):
        assert cli(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "Traceback" not in err[0], (argv, err)


def test_a_formation_the_radio_cannot_hold_is_warned_about_and_run(tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    paper = ROOT / "scenarios" / "paper_switching.toml"
    wide = tmp_path / "wide.toml"
    wide.write_text(paper.read_text().replace("duration = 600.0", "duration = 3.0")
                    .replace("[0.0, 0.0], [0.35, 0.35], [-0.35, 0.35]", "[0.0, 0.0], [1.5, 1.5], [-0.35, 0.35]"))
    assert cli(["run", str(wide), "--out", str(tmp_path / "w"), "--quiet"]) == 1      # (too short to finish)
    warned = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert len(warned) == 1 and warned[0].startswith("formation run: warning: formation 'X'"), warned
    assert (tmp_path / "w" / "summary.json").is_file()


def test_garbage_and_forged_messages_are_rejected_and_the_run_completes(tmp_path: Path) -> None:
    """Hostile payloads on the radio keys: counted as rejected, the team still finishes."""
    import asyncio

    from formation.transport import messages as m
    from formation.transport.bus import key

    sc = load(ROOT / "scenarios" / "paper_switching.toml")
    rng = np.random.default_rng(0)

    async def chaos(bus) -> None:
        good = m.encode(m.Pose(0, 0.0, 1.0, 1.0, 0.0))
        forged = m.encode(m.Negotiate(2, sc.team, 0, 1, 0, 0.0, True, 1))   # claims to be robot 2
        wrong_team = m.encode(m.Verdict(3, "other", 0, 1, 0, 3, 1))
        nan_state = good.replace(b"\xcb?\xf0\x00\x00\x00\x00\x00\x00", b"\xcb\x7f\xf8\x00\x00\x00\x00\x00\x00")
        for i in range(200):
            await asyncio.sleep(0.05)
            junk = rng.bytes(int(rng.integers(0, 40)))
            bus.publish(key(sc.team, "r2r", 5), junk)
            bus.publish(key(sc.team, "r2r", 4), forged)
            bus.publish(key(sc.team, "r2r", 3), wrong_team)
            bus.publish(key(sc.team, "pose", i % 6), nan_state)

    s = run(sc, seed=2, out=tmp_path, chaos=chaos)
    assert s["completed"] and s["collisions"] == 0
    reasons = s["rejected_reasons"]
    assert reasons.get("undecodable", 0) > 0
    assert reasons.get("wrong-sender", 0) > 0
    assert reasons.get("wrong-team", 0) > 0
    assert reasons.get("non-finite", 0) > 0
    assert verify(tmp_path).startswith("ok")


def test_trace_is_identical_across_processes(tmp_path: Path) -> None:
    """Reproducible from the command line too: another process, another hash seed."""
    src = (ROOT / "scenarios" / "paper_switching.toml").read_text().replace("duration = 600.0", "duration = 20.0")
    (tmp_path / "s.toml").write_text(src)
    outs = []
    for hashseed in ("1", "987"):
        out = tmp_path / f"run{hashseed}"
        env = {**__import__("os").environ, "PYTHONHASHSEED": hashseed}
        res = subprocess.run([sys.executable, "-m", "formation.tools.cli", "run", str(tmp_path / "s.toml"),
                              "--out", str(out),
                              "--quiet", "--seed", "5"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
        assert res.returncode in (0, 1), res.stderr
        outs.append((out / "trace.jsonl").read_bytes())
    assert outs[0] == outs[1]


def _with_placement(**placement_keys: object) -> object:
    import msgspec

    data = msgspec.to_builtins(load(ROOT / "scenarios" / "paper_switching.toml"))
    data["placement"].update(placement_keys)
    return from_dict(data, "<paper variant>")


def test_the_team_choice_of_placement_and_the_baselines_on_the_paper_scenario(tmp_path: Path) -> None:
    """The same starts, four ways: the paper's placement, the team's choice among 12 turns
    (agents/placement.py), and the two baselines.  All complete without contact; the
    team's choice costs about what the all-knowing planner's does, the paper's more."""
    from formation.tools.study.bench import measure

    cost = {}
    for name, keys in {"paper": {}, "best": {"candidates": 12}, "optimal": {"rule": "optimal"},
                       "nearest": {"rule": "nearest"}}.items():
        out = tmp_path / name
        s = run(_with_placement(**keys), seed=1, out=out)
        assert s["completed"] and s["collisions"] == 0, name
        for f, m in zip(s["formations"], (6, 5, 6)):          # triangle, X (one robot surplus), circle
            roles = [r for r in f["assignment"] if r is not None]
            assert len(roles) == len(set(roles)) == m, name
        cost[name] = float(np.mean([f["cost_ratio"] for f in measure(out, 20.0)["formations"]]))
    # (robots stop anywhere within the 5 cm tolerance of their points: costs at the optimum differ a little)
    assert cost["optimal"] <= min(cost.values()) + 0.05
    assert cost["best"] <= 1.1 * cost["optimal"] < cost["paper"]
