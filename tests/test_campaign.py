"""`formation campaign` (tools/study/campaign.py): seeded random scenarios, run and checked."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from formation.scenarios.load import from_dict
from formation.tools.cli.main import main as cli
from formation.tools.study.campaign import path_scenario, problems, scenario


def test_every_case_is_a_valid_scenario_and_the_same_case_the_same_scenario() -> None:
    for case in range(300):
        for faults in (False, True):
            data = scenario(case, faults)
            assert data == scenario(case, faults)
            sc = from_dict(data, f"case {case}")
            assert 2 <= sc.robots.count <= 30
            if faults and any(f["kind"] == "crash" for f in data["faults"]):
                assert all(len(f.points) < sc.robots.count for f in sc.formations)    # a robot to spare
    assert scenario(1, False) != scenario(2, False)


def test_every_path_case_is_a_valid_scenario_and_the_same_case_the_same_scenario() -> None:
    for case in range(40):
        for faults in (False, True):
            data = path_scenario(case, faults)
            assert data == path_scenario(case, faults)
            sc = from_dict(data, f"path case {case}")        # offsets inside the sharpest bend, etc.
            assert sc.path is not None and (3 if faults else 2) <= sc.robots.count <= 7
    assert path_scenario(1) != path_scenario(2)


def test_the_checks_name_what_failed() -> None:
    good = {"completed": True, "sim_time": 40.0, "collisions": 0, "roles_unique": True, "max_error": 0.04}
    assert problems(good) == []
    assert problems({**good, "completed": False}) == ["not completed in 40 s"]
    assert problems({**good, "roles_unique": False}) == ["a role held twice"]
    assert problems({**good, "collisions": 2}) == ["2 contact(s)"]
    assert problems({**good, "max_error": 0.09}) == ["a robot 9.0 cm off its point"]
    assert problems({"error": "ValueError: x"}) == ["error: ValueError: x"]
    steady = {"distance_max": 0.004, "coordination_max": 0.031, "orientation_max_deg": 1.0}
    path = {**good, "max_error": None, "steady_state": steady}
    assert problems(path) == ["coordination error 3.1 cm in a steady state"]
    assert problems({**path, "steady_state": {**steady, "coordination_max": 0.01}}) == []


def test_a_short_campaign_runs_writes_its_results_and_says_how_it_went(tmp_path: Path,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    code = cli(["campaign", "--cases", "1169,1051", "--out", str(tmp_path), "--jobs", "1"])
    report = json.loads((tmp_path / "results.json").read_text())
    assert [r["case"] for r in report["results"]] == [1051, 1169]
    assert code == (0 if report["passed"] == 2 else 1)
    assert report["passed"] == 2, report["results"]
    assert (tmp_path / "case1169" / "trace.jsonl").is_file()
    assert json.loads((tmp_path / "case1169" / "scenario.json").read_text()) == scenario(1169)
    assert "2/2 cases passed" in capsys.readouterr().out


def test_a_short_path_campaign_checks_the_steady_state(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = cli(["campaign", "--path", "--cases", "2,55", "--out", str(tmp_path), "--jobs", "1"])
    report = json.loads((tmp_path / "results.json").read_text())
    assert report["path"] and report["passed"] == 2 and code == 0, report["results"]
    for r in report["results"]:
        assert r["cautions"] == 0 and r["collisions"] == 0
        assert set(r["steady_state"]) == {"distance_max", "coordination_max", "orientation_max_deg"}
        assert r["steady_state"]["coordination_max"] < 0.02
    assert json.loads((tmp_path / "case55" / "scenario.json").read_text()) == path_scenario(55)
    assert "2/2 cases passed" in capsys.readouterr().out


@pytest.mark.parametrize("argv", [["campaign", "--cases", "9-3", "--out", "X"],
                                  ["campaign", "--cases", "a", "--out", "X"],
                                  ["campaign", "--jobs", "0", "--out", "X"]])
def test_bad_flags_are_one_line(tmp_path: Path, argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    argv = [str(tmp_path / "o") if a == "X" else a for a in argv]
    assert cli(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("formation campaign:"), err
