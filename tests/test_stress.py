"""Bad networks and failing robots (scenarios/stress/): the required behaviours, on a few seeds.

The whole matrix (20 seeds, each with its fault-free twin) is `formation stress`, not CI."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from formation.scenarios.load import load
from formation.tools.cli.main import main as cli
from formation.tools.launch.run import run
from formation.tools.study.analysis import analyse

STRESS = Path(__file__).resolve().parents[1] / "scenarios" / "stress"


def _run(name: str, seed: int, tmp: Path) -> dict:
    out = tmp / f"{name}-{seed}"
    run(load(STRESS / f"{name}.toml"), seed=seed, out=out)
    return analyse(out)


def _events(a_dir: Path) -> list[dict]:
    return [json.loads(x) for x in (a_dir / "trace.jsonl").read_text().splitlines() if '"event"' in x]


@pytest.mark.parametrize("name,seed", [("loss30", 1), ("loss30", 2), ("all", 3)])
def test_up_to_30_percent_loss_with_100ms_delay(tmp_path: Path, name: str, seed: int) -> None:
    a = _run(name, seed, tmp_path)
    s = a["summary"]
    assert s["completed"] and s["collisions"] == 0
    for f in a["formations"]:
        assert f["max_error"] < 0.05, f
        assert f["roles_unique"]
        assert f["centroid_error"] < 0.01, f              # agreed centroid against the true one
        if f["axis_conditioning"] < 0.5:                  # an axis the positions actually define
            assert f["axis_error_deg"] < 1.0, f


def test_half_the_messages_lost(tmp_path: Path) -> None:
    a = _run("loss50", 1, tmp_path)
    assert a["summary"]["completed"] and a["summary"]["collisions"] == 0


def test_partition_heals_into_one_formation_with_unique_roles(tmp_path: Path) -> None:
    a = _run("partition", 1, tmp_path)
    s = a["summary"]
    assert s["completed"] and s["collisions"] == 0
    assert all(f["roles_unique"] for f in a["formations"])
    assert len(set(a["epochs_at_end"])) == 1                 # every robot ended on the same formation
    kinds = [e.get("fault") for e in _events(tmp_path / "partition-1") if e["kind"] == "fault"]
    assert kinds == ["partition", "partition_healed"]


def test_crash_with_a_surplus_robot_to_take_over(tmp_path: Path) -> None:
    a = _run("crash_surplus", 1, tmp_path)
    s = a["summary"]
    assert s["completed"] and s["collisions"] == 0
    for f in s["formations"][1:]:                          # after the crash: five roles, the dead robot none
        assert f["assignment"][2] is None
        assert sorted(r for r in f["assignment"] if r is not None) == [0, 1, 2, 3, 4]
    assert [e.get("fault") for e in _events(tmp_path / "crash_surplus-1") if e["kind"] == "fault"] == ["robot_down"]


def test_crash_without_a_spare_completes_without_it(tmp_path: Path) -> None:
    """N = M: eq. 11 must not wait forever for a dead robot."""
    a = _run("crash_exact", 1, tmp_path)
    s = a["summary"]
    assert s["completed"] and s["collisions"] == 0
    for f in s["formations"][1:]:
        assert f["assignment"][2] is None and sum(r is not None for r in f["assignment"]) == 4


@pytest.mark.parametrize("name,seed", [("crash_exact", 4), ("crash_surplus", 6)])
def test_a_death_in_the_middle_of_an_agreement_does_not_bias_it(tmp_path: Path, name: str, seed: int) -> None:
    """Robot 2 dies half-way through the second formation's agreement (timed on the
    fault-free run, which is the same run until then): the survivors take back the mass
    on their links to it, and the placement is theirs — the agreed centroid within 1 cm
    of the survivors' true centroid, the axis within 1° where their positions define one."""
    import tomllib

    from formation.scenarios.load import from_dict

    data = tomllib.loads((STRESS / f"{name}.toml").read_text())
    faults, data["faults"] = data["faults"], []
    free = tmp_path / "fault-free"
    s = run(from_dict(data, name), seed=seed, out=free)
    began = s["formations"][0]["completed_at"]
    placed = min(e["t"] for e in _events(free) if e["kind"] == "placement" and e["epoch"] == 1)
    data["faults"] = [{**faults[0], "at": (began + placed) / 2}]
    out = tmp_path / "crash"
    run(from_dict(data, name), seed=seed, out=out)
    a = analyse(out)
    assert a["summary"]["completed"] and a["summary"]["collisions"] == 0
    died = next(e["t"] for e in _events(out) if e["kind"] == "fault" and e["robot"] == 2)
    f = a["formations"][1]
    assert began < died < min(e["t"] for e in _events(out) if e["kind"] == "placement" and e["epoch"] == 1)
    assert f["centroid_error"] < 0.01
    assert f["axis_conditioning"] >= 0.5 or f["axis_error_deg"] < 1.0


def test_restarted_robot_rejoins_the_current_formation(tmp_path: Path) -> None:
    a = _run("restart", 1, tmp_path)
    s = a["summary"]
    assert s["completed"] and s["collisions"] == 0
    events = _events(tmp_path / "restart-1")
    up = next(e["t"] for e in events if e["kind"] == "fault" and e.get("fault") == "robot_up")
    current = sum(1 for f in s["formations"] if f["completed_at"] is not None and f["completed_at"] < up)
    # after it came back, robot 2 worked on no formation before the one the team was on
    later = [e for e in events if e["robot"] == 2 and e["t"] > up and e["kind"] in ("role", "placement", "done")]
    assert later and min(e["epoch"] for e in later) >= current
    assert s["formations"][-1]["assignment"][2] is not None      # and it holds a role at the end


def test_stress_command_writes_results(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "stress"
    assert cli(["stress", str(STRESS / "dup20.toml"), "--seeds", "1", "--out", str(out), "--jobs", "1"]) == 0
    report = json.loads((out / "results.json").read_text())
    row = report["scenarios"][0]
    assert row["scenario"] == "dup20" and row["runs"] == 1 and row["completion_rate"] == 1.0
    assert row["finish_ratio_median"] is not None and (out / "stress.png").stat().st_size > 0
    assert "dup20" in capsys.readouterr().out
    assert cli(["stress", str(STRESS), "--seeds", "5-2", "--out", str(out)]) == 2


def test_a_done_robot_that_leaves_its_point_to_regroup_is_no_longer_done(tmp_path: Path) -> None:
    """A 3 | 3 partition leaves neither half a majority, and after a while both drive
    towards the others to rejoin (a robot done on its point after REGROUP_DONE_AFTER: the
    cut lasts 55 s here).  With the team's quick placement (gather) every robot is done on
    the triangle before that: leaving its point must take its "done" back, or the team
    completes the triangle at the heal with robots 0.7 m off their points."""
    import tomllib

    from formation.scenarios.load import from_dict

    data = tomllib.loads((STRESS / "partition.toml").read_text())
    data["placement"] = {"method": "gather", "view": "team", "candidates": 12}
    data["faults"][0]["until"] = 60.0
    out = tmp_path / "partition-team"
    run(from_dict(data, "partition-team"), seed=1, out=out)
    a = analyse(out)
    assert a["summary"]["completed"] and a["summary"]["collisions"] == 0
    for f in a["formations"]:
        assert f["max_error"] < 0.05 + 0.02, f               # tolerance, and what formation verify allows more
    assert [e for e in _events(out) if e["kind"] == "undone" and e.get("reason") == "regroup"]


def test_a_folder_stands_for_its_small_team_scenarios(tmp_path: Path) -> None:
    """scenarios/stress/ is the default matrix: its 100-robot channel scenario (minutes a
    run) is left out of the folder and runs when its file is named."""
    from formation.tools.study.stress import scenario_files

    left: list[Path] = []
    files = scenario_files([str(STRESS)], left)
    assert left == [STRESS / "channel100.toml"]
    assert STRESS / "loss30.toml" in files and len(files) == len(list(STRESS.glob("*.toml"))) - 1
    assert scenario_files([str(STRESS / "channel100.toml")]) == [STRESS / "channel100.toml"]
    big = tmp_path / "big"
    big.mkdir()
    (big / "channel100.toml").write_text((STRESS / "channel100.toml").read_text())
    with pytest.raises(ValueError, match="name the file of a larger one"):
        scenario_files([str(big)])


_SWEEP = """
import multiprocessing as mp, os, sys, time
from concurrent.futures import ProcessPoolExecutor
from formation.tools.study.stress import die_with_parent
if __name__ == "__main__":
    with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"), initializer=die_with_parent,
                             initargs=(os.getpid(),)) as pool:
        print(pool.submit(os.getpid).result(), flush=True)
        pool.submit(time.sleep, 600)
        time.sleep(600)
"""


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the parent-death signal is Linux's")
def test_a_sweep_killed_outright_takes_its_workers_with_it(tmp_path: Path) -> None:
    """A sweep's workers (the pool of ``formation stress`` and ``campaign``) end when the
    sweep's process is killed, SIGKILL included, instead of running their cases on."""
    script = tmp_path / "sweep.py"
    script.write_text(_SWEEP)
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    worker = None
    try:
        assert parent.stdout is not None
        worker = int(parent.stdout.readline())
        assert _running(worker)
        parent.kill()
        parent.wait(timeout=30)
        deadline = time.monotonic() + 30
        while _running(worker) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _running(worker)
    finally:
        parent.kill()
        parent.wait(timeout=30)
        if parent.stdout is not None:
            parent.stdout.close()
        if worker is not None and _running(worker):
            os.kill(worker, signal.SIGKILL)
