"""`formation verify`: real runs pass, tampered ones fail, unreadable folders are exit 2."""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import pytest

from formation.scenarios.load import load
from formation.tools.cli.main import UsageError
from formation.tools.cli.verify import register
from formation.tools.launch.run import run
from formation.tools.view.verify import PathLimits, RunError, verify

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


def cli(argv: list[str]) -> int:
    """`formation verify ...` as the command runs it: register on a parser, UsageError -> 2."""
    p = argparse.ArgumentParser(prog="formation")
    register(p.add_subparsers(dest="cmd", required=True))
    args = p.parse_args(argv)
    try:
        return args.func(args)
    except UsageError as exc:
        print(exc, file=__import__("sys").stderr)
        return 2


@pytest.fixture(scope="module")
def paper(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("verify") / "paper"
    assert run(load(SCENARIOS / "paper_switching.toml"), seed=1, out=out)["completed"]
    return out


@pytest.fixture(scope="module")
def path_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("verify") / "path"
    assert run(load(SCENARIOS / "paper_path_following.toml"), seed=1, out=out)["completed"]
    return out


@pytest.fixture(scope="module")
def path_report(path_run: Path):
    return verify(path_run)


@pytest.fixture(scope="module")
def crashed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Five robots, five points, robot 2 crashes at 12 s: the four others complete."""
    out = tmp_path_factory.mktemp("verify") / "crash"
    assert run(load(SCENARIOS / "stress" / "crash_exact.toml"), seed=1, out=out)["completed"]
    return out


def copy(run_dir: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(run_dir, tmp_path / "copy"))


def summary(run_dir: Path) -> dict:
    return json.loads((run_dir / "summary.json").read_text())


def write_summary(run_dir: Path, s: dict) -> None:
    (run_dir / "summary.json").write_text(json.dumps(s))


def trace(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "trace.jsonl").read_text().splitlines()]


def write_trace(run_dir: Path, records: list[dict]) -> None:
    (run_dir / "trace.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))


def last_frame_at(records: list[dict], t: float) -> dict:
    return [r for r in records if r["type"] == "frame" and r["t"] <= t][-1]


def test_the_paper_run_passes(paper: Path, capsys: pytest.CaptureFixture[str]) -> None:
    r = verify(paper)
    assert r.ok and r.failures == [] and r.kind == "switching"
    assert [f["name"] for f in r.formations] == ["triangle", "X", "circle"]
    assert r.tolerance == pytest.approx(0.05 + 0.02)
    s = summary(paper)
    for row, rec in zip(r.formations, s["formations"]):
        assert row["completed_at"] == rec["completed_at"]
        assert 0 < row["max_error"] <= r.tolerance
        assert row["cost_ratio"] > 0.5
        assert row["time_ratio"] >= 1.0            # a lower bound on the time holds
    # the trace's frames are a subset of the world's steps (rounded to 10 um)
    assert r.min_separation >= s["min_separation"] - 1e-5
    assert cli(["verify", str(paper)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 4 and out[0].startswith("formation 0 triangle: done at")
    assert out[-1].startswith("ok: 3/3 formations, worst error")


def test_json_report(paper: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli(["verify", str(paper), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["ok"] is True and got["failures"] == [] and len(got["formations"]) == 3
    assert got["formations"][1]["max_error"] == pytest.approx(verify(paper).formations[1]["max_error"])


def test_a_tighter_tolerance_fails(paper: Path, capsys: pytest.CaptureFixture[str]) -> None:
    worst = max(f["max_error"] for f in verify(paper).formations)
    assert verify(paper, tol=worst + 1e-9).ok
    r = verify(paper, tol=worst - 1e-6)
    assert not r.ok and any("off its point" in f for f in r.failures)
    assert cli(["verify", str(paper), "--tol", f"{worst - 1e-6!r}"]) == 1
    assert capsys.readouterr().out.splitlines()[-1].startswith("FAIL: 3/3 formations")
    assert cli(["verify", str(paper), "--tol", "-1"]) == 2


def test_a_role_held_twice_fails(paper: Path, tmp_path: Path) -> None:
    run_dir = copy(paper, tmp_path)
    s = summary(run_dir)
    asg = s["formations"][1]["assignment"]
    a, b = [i for i, r in enumerate(asg) if r is not None][:2]
    asg[b] = asg[a]
    write_summary(run_dir, s)
    r = verify(run_dir)
    assert not r.ok and r.failures == [f"formation 1: a role is held twice: {asg}"]
    assert cli(["verify", str(run_dir)]) == 1


def test_too_few_roles_fail(paper: Path, tmp_path: Path) -> None:
    run_dir = copy(paper, tmp_path)
    s = summary(run_dir)
    s["formations"][0]["assignment"][0] = None          # six robots up, five of the six roles held
    write_summary(run_dir, s)
    assert verify(run_dir).failures == ["formation 0: 5 valid roles held, 6 wanted (6 robots up)"]


def test_a_robot_off_its_point_at_completion_fails(paper: Path, tmp_path: Path) -> None:
    run_dir = copy(paper, tmp_path)
    records = trace(run_dir)
    at = summary(run_dir)["formations"][0]["completed_at"]
    last_frame_at(records, at)["poses"][0][0] += 5.0    # robot 0, 5 m away in that frame only
    write_trace(run_dir, records)
    r = verify(run_dir)
    assert not r.ok and len(r.failures) == 1
    assert r.failures[0].startswith("formation 0 (triangle): a robot stood") and "off its point" in r.failures[0]


def test_two_robots_within_a_diameter_fail(paper: Path, tmp_path: Path) -> None:
    run_dir = copy(paper, tmp_path)
    records = trace(run_dir)
    frame = [r for r in records if r["type"] == "frame"][50]
    x, y, th = frame["poses"][0]
    frame["poses"][1] = [x + 0.05, y, th]
    write_trace(run_dir, records)
    r = verify(run_dir)
    assert r.min_separation == pytest.approx(0.05, abs=1e-9)
    assert r.failures == ["robots came within 0.050 m of each other (diameter 0.12)"]


def test_a_formation_not_completed_fails(paper: Path, tmp_path: Path) -> None:
    run_dir = copy(paper, tmp_path)
    s = summary(run_dir)
    s["completed"] = False
    s["formations"][2]["completed_at"] = None
    write_summary(run_dir, s)
    r = verify(run_dir)
    assert r.failures == ["summary says the run did not complete", "formation 2 (circle) never completed"]
    assert len(r.formations) == 2 and r.formations_total == 3


def test_formations_out_of_order_fail(paper: Path, tmp_path: Path) -> None:
    run_dir = copy(paper, tmp_path)
    s = summary(run_dir)
    s["formations"][1]["completed_at"] = s["formations"][0]["completed_at"] - 1.0
    write_summary(run_dir, s)
    assert any(f.startswith("formation 1 completed at") and "before formation 0" in f for f in verify(run_dir).failures)


@pytest.mark.parametrize("damage", ["truncated", "garbage", "no-trace", "summary-garbage", "no-header",
                                    "frames-disagree", "bad-assignment"])
def test_an_unreadable_run_is_exit_2_in_one_line(paper: Path, tmp_path: Path, damage: str,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    run_dir = copy(paper, tmp_path)
    tr = run_dir / "trace.jsonl"
    data = tr.read_bytes()
    if damage == "truncated":
        tr.write_bytes(data[: len(data) // 2 + 7])             # cut mid-line
    elif damage == "garbage":
        tr.write_bytes(bytes(range(256)) * 10)
    elif damage == "no-trace":
        tr.unlink()
    elif damage == "summary-garbage":
        (run_dir / "summary.json").write_text("{\"formations\": [")
    elif damage == "no-header":
        tr.write_bytes(data.split(b"\n", 1)[1])
    elif damage == "frames-disagree":
        records = trace(run_dir)
        records[0]["robots"] = 5
        write_trace(run_dir, records)
    else:
        s = summary(run_dir)
        s["formations"][0]["assignment"] = ["zero", 1, 2, 3, 4, 5]
        write_summary(run_dir, s)
    with pytest.raises(RunError):
        verify(run_dir)
    capsys.readouterr()
    assert cli(["verify", str(run_dir)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("formation verify: cannot read") and "Traceback" not in err[0]


def test_a_missing_folder_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli(["verify", str(tmp_path / "nowhere")]) == 2
    assert "is not a run folder" in capsys.readouterr().err


def test_a_robot_down_at_completion_holds_no_role(crashed: Path, tmp_path: Path) -> None:
    """The dead robot's body still counts for the separation, not for the roles wanted:
    without the trace's robot_down the four roles held would be one short of five."""
    r = verify(crashed)
    assert r.ok, r.failures
    assert all(f["assignment"].count(None) == 1 for f in summary(crashed)["formations"])
    run_dir = copy(crashed, tmp_path)
    write_trace(run_dir, [e for e in trace(run_dir) if e.get("fault") != "robot_down"])
    assert verify(run_dir).failures == [f"formation {k}: 4 valid roles held, 5 wanted (5 robots up)"
                                        for k in range(3)]


def test_the_path_run_passes_with_the_summary_s_figures(path_run: Path, path_report,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    r = path_report
    assert r.ok and r.kind == "path" and r.tolerance is None
    for row, rec in zip(r.formations, summary(path_run)["formations"]):
        for k, v in rec["steady_state"].items():           # recomputed from the trace: the world's figures
            assert row[k] == pytest.approx(v, rel=1e-9, abs=1e-12), k
    assert cli(["verify", str(path_run)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("formation 0 line: distance") and out[-1].startswith("ok: 3/3 formations; worst")


@pytest.mark.parametrize("limit, key", [("distance", "distance_max"), ("coordination", "coordination_max"),
                                        ("orientation", "orientation_max_deg")])
def test_path_limits_are_the_line(path_run: Path, path_report, limit: str, key: str) -> None:
    worst = max(f[key] for f in path_report.formations)
    assert verify(path_run, limits=PathLimits(**{limit: worst + 1e-9})).ok
    r = verify(path_run, limits=PathLimits(**{limit: worst - 1e-9}))
    assert not r.ok and len(r.failures) == 1 and limit in r.failures[0]


def test_a_robot_off_the_path_in_the_steady_state_fails(path_run: Path, tmp_path: Path) -> None:
    run_dir = copy(path_run, tmp_path)
    records = trace(run_dir)
    at = summary(run_dir)["formations"][0]["completed_at"]
    frame = last_frame_at(records, at - 1.0)
    frame["poses"][0][1] += 0.04                             # 4 cm sideways on a path heading east-ish
    write_trace(run_dir, records)
    r = verify(run_dir)
    assert not r.ok and any(f.startswith("formation 0: distance error") for f in r.failures), r.failures
