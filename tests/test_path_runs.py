"""Whole path-following runs (Section V): robots, world and bus together, judged from the
run's files by `formation verify` (tools/view/verify.py)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from formation.scenarios.load import ScenarioError, from_dict, load
from formation.tools.cli.main import main as cli
from formation.tools.cli.verify import text
from formation.tools.launch.run import run
from formation.tools.view.verify import PathLimits
from formation.tools.view.verify import verify as check

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper_path_following.toml"
PY = [sys.executable, "-m", "formation.tools.cli"]
LIMITS = {"distance": 0.02, "coordination": 0.02, "orientation": 5.0}          # the issue: noisy
CLEAN = {"distance": 0.005, "coordination": 0.005, "orientation": 1.0}        # noise-free
KEYS = {"distance": "distance_max", "coordination": "coordination_max", "orientation": "orientation_max_deg"}


def paper(**over) -> dict:
    data = tomllib.loads(PAPER.read_text())
    for k, v in over.items():
        section, _, name = k.partition("__")
        if name:
            data.setdefault(section, {})[name] = v
        else:
            data[section] = v
    return data


def verify(run_dir: Path, **limits: float) -> tuple[int, str]:
    """`formation verify` on the run, with these path limits: its exit code and report."""
    report = check(run_dir, limits=PathLimits(**limits))
    return (0 if report.ok else 1), "\n".join(text(report))


@pytest.fixture(scope="module")
def noisy(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("path") / "noisy"
    return out, run(load(PAPER), seed=1, out=out)


def test_paper_path_scenario_completes_within_the_issue_s_limits(noisy: tuple[Path, dict]) -> None:
    _, s = noisy
    assert s["completed"] and s["collisions"] == 0
    assert s["min_separation"] > 1.5 * 0.12
    assert [f["name"] for f in s["formations"]] == ["line", "column", "triangle"]
    assert s["premature"] == {"estimate_crossed_early": 0, "switched_early": 0}
    prev = 0.0
    for f in s["formations"]:
        assert f["started_at"] == prev and f["completed_at"] > prev + 25.0     # transition + hold
        prev = f["completed_at"]
        assert sorted(f["assignment"]) == [0, 1, 2]
        ss = f["steady_state"]
        for limit, k in KEYS.items():
            assert ss[k] < LIMITS[limit], (f["name"], k, ss[k])
        assert ss["distance_rms"] <= ss["distance_max"] and ss["orientation_rms_deg"] <= ss["orientation_max_deg"]
    assert s["formations"][0]["assignment"] == [0, 1, 2]


def test_verify_passes_and_agrees_with_the_summary(noisy: tuple[Path, dict]) -> None:
    """summary.json's worst errors are what `formation verify` computes from the trace
    alone: it passes just above each and fails just below it."""
    run_dir, s = noisy
    code, outp = verify(run_dir)
    assert code == 0, outp
    assert outp.splitlines()[-1].startswith("ok: 3/3 formations")
    loose = {"distance": 1.0, "coordination": 1.0, "orientation": 180.0}
    for limit, k in KEYS.items():
        worst = max(f["steady_state"][k] for f in s["formations"])
        eps = 1e-9 * max(1.0, worst)
        assert verify(run_dir, **{**loose, limit: worst + eps})[0] == 0, limit
        assert verify(run_dir, **{**loose, limit: worst - eps})[0] == 1, limit
    # and formation by formation, as printed (2 decimals)
    lines = [ln for ln in outp.splitlines() if ln.startswith("formation ")]
    assert len(lines) == 3
    for ln, f in zip(lines, s["formations"]):
        ss = f["steady_state"]
        assert f"distance {ss['distance_max'] * 100:.2f} cm" in ln
        assert f"coordination {ss['coordination_max'] * 100:.2f} cm" in ln
        assert f"orientation {ss['orientation_max_deg']:.2f} deg" in ln


def test_the_trace_header_carries_the_path_and_the_offsets(noisy: tuple[Path, dict]) -> None:
    run_dir, _ = noisy
    with open(run_dir / "trace.jsonl") as fh:
        header = json.loads(fh.readline())
    pts = header["path"]["points"]
    steps = [math.dist(a, b) for a, b in zip(pts, pts[1:])]
    assert max(steps) <= 0.01 + 1e-6 and len(pts) > 1000
    assert pts[0] == [-0.5, 0.0] and pts[-1] == [13.5, -0.6]          # first and last waypoint
    assert [f["offsets"] for f in header["formations"]][0] == [[0.0, 0.3], [0.0, 0.0], [0.0, -0.3]]


def test_noise_free_run_is_an_order_of_magnitude_better(tmp_path: Path) -> None:
    sc = from_dict(paper(sensing__position_noise=0.0, sensing__heading_noise=0.0))
    s = run(sc, seed=2, out=tmp_path)
    assert s["completed"] and s["collisions"] == 0
    code, outp = verify(tmp_path, **CLEAN)
    assert code == 0, outp
    for f in s["formations"]:
        for limit, k in KEYS.items():
            assert f["steady_state"][k] < CLEAN[limit]


def test_the_team_runs_at_v_d(tmp_path: Path) -> None:
    """Held in its formation on a straight-ish stretch, the team moves along the path at
    v_d: every broadcast says where its sender's centre is at the broadcast's own time,
    and a centre is carried on over the whole age of its last broadcast (a centre read
    behind, by a camera period or by lost broadcasts, pulls the consensus back, and the
    team runs a few per cent slow — and a part cut off, going on at v_d, drifts from it)."""
    from formation.world.pathmetrics import Polyline

    data = paper(sensing__position_noise=0.0, sensing__heading_noise=0.0, network__loss=0.3)
    s = run(from_dict(data), seed=1, out=tmp_path)
    assert s["completed"]
    frames = [json.loads(line) for line in (tmp_path / "trace.jsonl").read_text().splitlines()]
    line = Polyline(np.asarray(frames[0]["path"]["points"], dtype=float))
    poses = [f for f in frames if f["type"] == "frame"]
    end = s["formations"][2]["completed_at"]            # the last 10 s of the triangle, held
    a, b = (min(poses, key=lambda f: abs(f["t"] - t)) for t in (end - 10.0, end))
    (s0, _, _), (s1, _, _) = (line.project(np.asarray(f["poses"], dtype=float)[:, :2]) for f in (a, b))
    speed = (s1 - s0) / (b["t"] - a["t"])
    assert np.all(np.abs(speed - data["path"]["speed"]) < 0.002 * data["path"]["speed"]), speed


def test_same_seed_gives_byte_identical_trace(tmp_path: Path) -> None:
    sc = from_dict(paper(duration=45.0))
    a = run(sc, seed=3, out=tmp_path / "a")
    run(sc, seed=3, out=tmp_path / "b")
    run(sc, seed=4, out=tmp_path / "c")
    assert a["formations"][0]["completed_at"] is not None
    assert (tmp_path / "a" / "trace.jsonl").read_bytes() == (tmp_path / "b" / "trace.jsonl").read_bytes()
    assert (tmp_path / "a" / "trace.jsonl").read_bytes() != (tmp_path / "c" / "trace.jsonl").read_bytes()
    assert (tmp_path / "a" / "summary.json").read_text().split('"wall_time"')[0] == \
        (tmp_path / "b" / "summary.json").read_text().split('"wall_time"')[0]


def test_a_schedule_switches_at_its_times(tmp_path: Path) -> None:
    sc = from_dict(paper(path__schedule=[25.0, 50.0, 75.0]))
    s = run(sc, seed=1, out=tmp_path)
    assert s["completed"]
    assert [f["completed_at"] for f in s["formations"]] == pytest.approx([25.0, 50.0, 75.0], abs=0.11)
    events = [json.loads(ln) for ln in (tmp_path / "trace.jsonl").read_text().splitlines() if '"switch"' in ln]
    assert {e["by"] for e in events} <= {"schedule", "follow"}
    code, outp = verify(tmp_path)
    assert code == 0, outp


def test_a_sine_path_with_quick_switches(tmp_path: Path) -> None:
    """An analytic path and short transition and hold: still verified, still no contact."""
    data = paper(duration=120.0)
    data["path"] = {"kind": "sine", "amplitude": 0.5, "wavelength": 5.0, "length": 12.0, "origin": [-0.5, 0.0],
                    "speed": 0.12, "transition": 6.0, "hold": 10.0}
    s = run(from_dict(data), seed=5, out=tmp_path)
    assert s["completed"] and s["collisions"] == 0
    code, outp = verify(tmp_path)
    assert code == 0, outp


def test_plot_draws_fig_5_and_the_errors(noisy: tuple[Path, dict], tmp_path: Path) -> None:
    run_dir, s = noisy
    from formation.tools.view.plot import plot_run

    out = plot_run(run_dir, tmp_path / "fig.png")
    assert out == tmp_path / "fig.png"
    for p in (out, tmp_path / "fig-errors.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert cli(["plot", str(run_dir)]) == 0
    assert (run_dir / "snapshots.png").is_file() and (run_dir / "errors.png").is_file()


BAD = {
    "points-in-path-scenario": ({"formations": [{"name": "x", "points": [[0, 0], [0.3, 0], [0.6, 0]]}]},
                                "formations[0].offsets"),
    "too-few-offsets": ({"formations": [{"name": "x", "offsets": [[0, 0.3], [0, 0]]}]}, "formations[0].offsets"),
    "offsets-too-close": ({"formations": [{"name": "x", "offsets": [[0, 0.05], [0, 0], [0, -0.3]]}]},
                          "formations[0].offsets"),
    "too-wide-for-the-bend": ({"formations": [{"name": "x", "offsets": [[0, 2.0], [0, 0], [0, -0.3]]}]},
                              "formations[0].offsets"),
    "speed-over-v-max": ({"path__speed": 0.25}, "path.speed"),
    "zero-gain": ({"path__k3": 0.0}, "path.k3"),
    "zero-tolerance": ({"path__tolerance": 0.0}, "path.tolerance"),
    "schedule-length": ({"path__schedule": [10.0, 20.0]}, "path.schedule"),
    "schedule-order": ({"path__schedule": [10.0, 30.0, 20.0]}, "path.schedule"),
    "one-waypoint": ({"path__waypoints": [[0.0, 0.0]]}, "path.waypoints"),
    "repeated-waypoint": ({"path__waypoints": [[0.0, 0.0], [0.0, 0.0], [1.0, 0.0]]}, "path"),
    "waypoints-for-a-sine": ({"path__kind": "sine"}, "path.waypoints"),
    "unknown-kind": ({"path__kind": "spiral"}, "path.kind"),
    "unknown-key": ({"path__colour": "red"}, "path.colour"),
}


@pytest.mark.parametrize("over, key", BAD.values(), ids=BAD.keys())
def test_bad_path_scenario_is_one_line_naming_the_key(over: dict, key: str) -> None:
    with pytest.raises(ScenarioError) as exc:
        from_dict(paper(**over), "bad.toml")
    msg = str(exc.value)
    assert "\n" not in msg and "bad.toml" in msg and f"'{key}'" in msg, msg


def test_offsets_without_a_path_are_an_error() -> None:
    data = paper()
    del data["path"]
    with pytest.raises(ScenarioError, match=r"'formations\[0\].offsets'.*\[path\]"):
        from_dict(data, "x.toml")


def test_run_over_zenoh_completes_and_verifies(tmp_path: Path) -> None:
    """The same robots as OS processes over Zenoh (a shorter hold to keep it quick; at
    speed 2, so that a loaded machine's scheduling hiccups stay small in sim time)."""
    src = PAPER.read_text().replace("hold = 20.0", "hold = 6.0").replace("transition = 10.0", "transition = 5.0")
    scen = tmp_path / "p.toml"
    scen.write_text(src)
    out = tmp_path / "run"
    res = subprocess.run(PY + ["run", str(scen), "--out", str(out), "--transport", "zenoh", "--speed", "2",
                               "--wait", "60", "--quiet"], cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stdout + res.stderr + (out / "processes.log").read_text()
    s = json.loads((out / "summary.json").read_text())
    assert s["transport"] == "zenoh" and s["completed"] and s["collisions"] == 0
    assert s["stats_from"] == [0, 1, 2]
    code, outp = verify(out)
    assert code == 0, outp


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(1, 11))
def test_seeds_1_to_10_meet_the_issue_s_targets(tmp_path: Path, seed: int) -> None:
    """Done means: every seed passes formation verify's path limits (2 cm, 2 cm, 5 deg), no contact."""
    s = run(load(PAPER), seed=seed, out=tmp_path)
    assert s["completed"] and s["collisions"] == 0
    for f in s["formations"]:
        for limit, k in KEYS.items():
            assert f["steady_state"][k] < LIMITS[limit], (seed, f["name"], k)
    code, outp = verify(tmp_path)
    assert code == 0, outp


# Random path-following scenarios that failed before the run-up, the approach avoidance
# and the first-pass join (scenarios/path.py, agents/path_robot.py): robots spawned at random
# behind the path's start, whose places (robot i: role i) lie across each other's way.
DATA = ROOT / "tests" / "data"


@pytest.mark.parametrize("name, verified", [
    ("path-behind-start", True),        # a place behind the centre, robots behind the start: stood still for ever
    ("path-crossing-start", True),      # places across each other's way: three contacts
    ("path-figure8-two-laps", False),   # started at the crossing of a two-lap figure-eight: robots a lap apart
])
def test_random_starts_complete_without_contact(tmp_path: Path, name: str, verified: bool) -> None:
    s = run(from_dict(json.loads((DATA / f"{name}.json").read_text()), name), out=tmp_path)
    assert s["completed"] and s["collisions"] == 0
    # formation verify projects every robot onto the closest point of the whole path: on a path
    # that passes the same place twice that is ambiguous, so the two-lap case is not judged
    if verified:
        code, outp = verify(tmp_path)
        assert code == 0, outp


def test_a_crash_does_not_hold_the_team_up(tmp_path: Path) -> None:
    """A robot that dies stops counting once its board line is stale: the others switch
    without it (a majority), drive round its body, and its places are empty in the record."""
    data = paper(faults=[{"at": 40.0, "kind": "crash", "robot": 2}])
    s = run(from_dict(data), seed=1, out=tmp_path)
    assert s["completed"] and s["collisions"] == 0
    assert [f["assignment"][2] for f in s["formations"]] == [2, None, None]
    from formation.tools.view.plot import plot_run
    plot_run(tmp_path)                                   # (a robot without a role in the errors plot)
    assert (tmp_path / "errors.png").stat().st_size > 10_000
    code, outp = verify(tmp_path)
    assert code == 0, outp


def test_a_robot_cut_off_is_not_settled_until_it_hears_the_team_again(tmp_path: Path) -> None:
    """Alone, a robot's coordination error is unknown: it does not count as done, so the
    formation completes only once the team has held it together after the partition."""
    plain = run(from_dict(paper()), seed=1, out=tmp_path / "plain")
    data = paper(faults=[{"at": 40.0, "until": 60.0, "kind": "partition", "groups": [[0, 1], [2]]}])
    s = run(from_dict(data), seed=1, out=tmp_path / "cut")
    assert s["completed"] and s["collisions"] == 0
    assert s["formations"][1]["completed_at"] >= 60.0 + data["path"]["hold"]
    assert s["formations"][1]["completed_at"] > plain["formations"][1]["completed_at"]
    code, outp = verify(tmp_path / "cut")
    assert code == 0, outp


@pytest.mark.parametrize("case, faults, what", [
    (7, True, "a robot that died done on its place held it in the record: the formation moves on, its body does not"),
    (14, True, "a robot cut off by a partition drifted off the team for ever (no neighbour to coordinate with)"),
    (12, False, "a robot 0.69 m out on the outside of the bends needed 0.27 m/s: fell behind, never completed"),
    (16, True, "restarted far behind: a 100 s interval, whose last 30 % outgrew the 20 s the team had held it"),
    (193, False, "a robot backing onto its reference point, near it, backed into the robot behind: a contact"),
    (7012, True, "two halves apart 31 s drifted 4 cm along the path, and completed the moment they met again"),
    (7042, True, "a robot done before the one ahead of it died stayed done, stuck 9 cm behind its body"),
    (7048, True, "two robots cut off together drifted 2.7 cm from the rest, who completed without them"),
    (7051, True, "a robot cut off coordinated with robots last heard when the team gathered: 13.9 cm"),
    (8004, True, "a column's robot up against a dead robot's body, stepping straight across, was held still for ever"),
    (8027, True, "a robot cut off went on at the team's speed, its team at the robot's rate of that moment: 3 cm"),
    (56, True, "a column cut in two by a body, the part ahead gone on out of range: neither a majority, for ever"),
    (10147, True, "the team ran 2 % under v_d (centres read behind); the robot cut off, at v_d, drifted 7.8 cm"),
    (10120, True, "a robot cut off during a switch stood 15 cm off; the majority completed without it"),
    (10138, True, "robots settled within 5 cm behind a body: the team completed with 3.1 cm in the judged window"),
    (10170, True, "at 30 % loss, a neighbour's centre not carried on past 0.5 s: errors over 2 cm, never done"),
    (10181, True, "a robot coordinated with a restarted one still standing at its start: held back, never met"),
    (10212, True, "back in range at a heal, a robot last heard 37 s ago was found dead at once: completed without it"),
])
def test_random_path_cases_that_failed(tmp_path: Path, case: int, faults: bool, what: str) -> None:
    from formation.tools.study.campaign import path_scenario, problems
    from formation.tools.study.stress import _job

    fig = _job((f"case{case}", path_scenario(case, faults=faults), case, str(tmp_path)))
    assert problems(fig) == [], what


def test_a_robot_restarted_out_of_range_chases_the_team_and_rejoins(tmp_path: Path) -> None:
    """Path campaign case 10216: robot 2 crashes at 8 s and restarts at 18 s, by then out of
    everyone's radio range (1.2 m) — the team went on along the path. Standing at its
    start it would never be heard again, up but holding no role in any formation; it runs
    after the team along the path and takes the role left free, in time for the first."""
    from formation.tools.study.campaign import path_scenario

    s = run(from_dict(path_scenario(10216, faults=True)), seed=10216, out=tmp_path)
    assert s["completed"] and s["collisions"] == 0
    events = [json.loads(line) for line in (tmp_path / "trace.jsonl").read_text().splitlines()]
    assert [e["robot"] for e in events if e.get("kind") == "chase"] == [2]
    assert all(f["assignment"][2] is not None for f in s["formations"])      # it holds a role in each
    code, outp = verify(tmp_path)
    assert code == 0, outp


def test_the_team_slows_in_a_bend_only_where_a_place_needs_it() -> None:
    """The speed table: v_d where every place keeps within v_max (the paper's scenario:
    no table at all, so its runs are as before), less on the bends of a sine where the
    outer place of a wide line would need more."""
    from formation.agents.bends import BEND_MARGIN, speed_tables
    from formation.tools.launch.run import agent_config

    sc = load(PAPER)
    assert all(t is None for t in speed_tables(agent_config(sc)))
    data = paper()
    data["path"] = {"kind": "sine", "amplitude": 0.27, "wavelength": 3.0, "length": 30.0, "speed": 0.15}
    data["formations"][0]["offsets"] = [[0.0, 0.0], [0.0, 0.65], [0.0, -0.65]]
    cfg = agent_config(from_dict(data))
    lo, table = speed_tables(cfg)[0]
    assert min(table) < 0.15 and max(table) == 0.15
    for i in range(0, len(table), 7):     # wherever the table says, every place keeps within the margin
        s_hat = lo + i * 0.05
        g = max(1.0 - cfg.path.frame(s_hat + a).kappa * la for a, la in cfg.formations[0][1])
        assert g * table[i] <= BEND_MARGIN * cfg.v_max + 1e-9
