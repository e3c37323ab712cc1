"""Scenario files (scenarios/load.py): the shipped scenario, one-line errors for malformed
input (also through the CLI), and seeded start poses."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from formation.scenarios.load import ScenarioError, cautions, connected, from_dict, load, starts
from formation.scenarios.schema import Scenario
from formation.tools.cli.main import main

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
PAPER = SCENARIOS / "paper_switching.toml"
PAPER_PATH = SCENARIOS / "paper_path_following.toml"

BASE = """\
name = "small"
seed = 3

[robots]
count = 3
diameter = 0.12
start = [[0.0, 0.0, 0.0], [0.5, 0.0, 1.0], [1.0, 0.0]]

[radio]
range = 1.2

[sequencing]
confirm = true

[[formations]]
name = "line"
points = [[0.0, 0.0], [0.3, 0.0], [0.6, 0.0]]
"""
START = "start = [[0.0, 0.0, 0.0], [0.5, 0.0, 1.0], [1.0, 0.0]]"


def test_paper_scenario_loads() -> None:
    sc = load(PAPER)
    assert sc.name == "paper-switching"
    assert sc.seed == 1
    assert sc.robots.count == 6
    assert sc.robots.diameter == 0.12
    assert sc.robots.spawn == [[0.5, 2.5], [-1.0, 1.0]]
    assert sc.radio.range == 1.2
    assert sc.network.delay == 0.02
    assert [f.name for f in sc.formations] == ["triangle", "X", "circle"]
    assert [len(f.points) for f in sc.formations] == [6, 5, 6]
    assert sc.sequencing.threshold == 0.1


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("**/*.toml")), ids=lambda p: p.name)
def test_every_shipped_scenario_loads(path: Path) -> None:
    sc = load(path)
    assert len(starts(sc, sc.seed)) == sc.robots.count


def test_defaults_fill_in(tmp_path: Path) -> None:
    sc = load_text(BASE, tmp_path)
    assert sc.duration == 600.0
    assert sc.network.loss == 0.0
    assert sc.sensing.rate == 25.0
    assert sc.robots.v_max == 0.2
    assert sc.omega_max == pytest.approx(math.pi + 0.1)


def test_network_channel_keys_default_to_an_unlimited_channel(tmp_path: Path) -> None:
    net = load_text(BASE, tmp_path).network
    assert (net.frame_bytes, net.capacity, net.queue) == (1500, 0.0, 32)
    net = load_text(BASE + "[network]\nloss = 0.1\nframe_bytes = 100\ncapacity = 250000\nqueue = 0\n",
                    tmp_path).network
    assert (net.loss, net.frame_bytes, net.capacity, net.queue) == (0.1, 100, 250000.0, 0)


def test_the_channel_stress_scenario_is_what_its_generator_writes() -> None:
    """scenarios/stress/channel100.toml is made by tools/study/scale.py (its opening comment
    says how), byte for byte: 100 robots, 1 Mbit/s, 10 % frame loss."""
    from formation.tools.study.scale import channel_file

    path = SCENARIOS / "stress" / "channel100.toml"
    assert path.read_text() == channel_file()
    sc = load(path)
    assert sc.robots.count == 100 and len(sc.formations) == 3
    assert (sc.network.capacity, sc.network.loss, sc.network.frame_bytes, sc.network.queue) == (1e6, 0.1, 1500, 32)


def test_a_stall_takes_at_until_and_robot(tmp_path: Path) -> None:
    sc = load_text(BASE + _STALL.format(until="until = 8.0", robot="robot = 1")
                   + _STALL.replace("5.0", "8.0").format(until="until = 9.0", robot="robot = 1"), tmp_path)
    assert [(f.kind, f.at, f.until, f.robot) for f in sc.faults] == [("stall", 5.0, 8.0, 1), ("stall", 8.0, 9.0, 1)]


def test_an_integer_where_a_float_is_expected_is_fine(tmp_path: Path) -> None:
    assert load_text(BASE.replace("range = 1.2", "range = 2"), tmp_path).radio.range == 2.0


def load_text(text: str, tmp: Path) -> Scenario:
    p = tmp / "s.toml"
    p.write_text(text)
    return load(p)


_STALL = '[[faults]]\nat = 5.0\n{until}\nkind = "stall"\n{robot}\n'

MALFORMED = {
    "unknown-top-level-key": (BASE.replace('seed = 3', 'seed = 3\ncolour = "red"'), "colour"),
    "unknown-nested-key": (BASE.replace("count = 3", "count = 3\nwheels = 2"), "robots.wheels"),
    "unknown-formation-key": (BASE + 'colour = "red"\n', "formations[0].colour"),
    "unknown-section": (BASE + "[lighting]\nlux = 3\n", "lighting"),
    "wrong-type-int": (BASE.replace("count = 3", 'count = "three"'), "robots.count"),
    "wrong-type-float": (BASE.replace("range = 1.2", 'range = [1.2]'), "radio.range"),
    "float-for-int": (BASE.replace("count = 3", "count = 3.5"), "robots.count"),
    "fewer-start-poses": (BASE.replace("count = 3", "count = 4"), "robots.start"),
    "bad-start-pose": (BASE.replace("[1.0, 0.0]]", "[1.0]]"), "robots.start[2]"),
    "start-and-spawn": (BASE.replace("count = 3", "count = 3\nspawn = [[0, 1], [0, 1]]"), "robots"),
    "formation-no-points": (BASE.replace("points = [[0.0, 0.0], [0.3, 0.0], [0.6, 0.0]]", "points = []"),
                            "formations[0].points"),
    "formation-missing-points": (BASE.replace("points = [[0.0, 0.0], [0.3, 0.0], [0.6, 0.0]]", ""),
                                 "formations[0]"),
    "points-too-close": (BASE.replace("[0.3, 0.0], [0.6, 0.0]", "[0.05, 0.0], [0.6, 0.0]"),
                         "formations[0].points"),
    "no-formations": (BASE.split("[[formations]]")[0], "formations"),
    "negative-radio-range": (BASE.replace("range = 1.2", "range = -1.2"), "radio.range"),
    "nan-radio-range": (BASE.replace("range = 1.2", "range = nan"), "radio.range"),
    "loss-out-of-range": (BASE + "[network]\nloss = 1.0\n", "network.loss"),
    "missing-name": (BASE.replace('name = "small"\n', "", 1), "name"),
    "missing-count": (BASE.replace("count = 3\n", ""), "robots.count"),
    "missing-formation-name": (BASE.replace('name = "line"\n', ""), "formations[0].name"),
    "zero-robots": (BASE.replace("count = 3", "count = 0"), "robots.count"),
    "threshold-one": (BASE.replace("confirm = true", "threshold = 1.0"), "sequencing.threshold"),
    "one-candidate": (BASE + "[placement]\ncandidates = 1\n", "placement.candidates"),
    "negative-candidates": (BASE + "[placement]\ncandidates = -3\n", "placement.candidates"),
    "unknown-rule": (BASE + '[placement]\nrule = "auction"\n', "placement.rule"),
    "zero-frame-bytes": (BASE + "[network]\nframe_bytes = 0\n", "network.frame_bytes"),
    "negative-frame-bytes": (BASE + "[network]\nframe_bytes = -1500\n", "network.frame_bytes"),
    "float-frame-bytes": (BASE + "[network]\nframe_bytes = 1500.5\n", "network.frame_bytes"),
    "str-frame-bytes": (BASE + '[network]\nframe_bytes = "1500"\n', "network.frame_bytes"),
    "negative-capacity": (BASE + "[network]\ncapacity = -1e6\n", "network.capacity"),
    "inf-capacity": (BASE + "[network]\ncapacity = inf\n", "network.capacity"),
    "str-capacity": (BASE + '[network]\ncapacity = "1 Mbit/s"\n', "network.capacity"),
    "negative-queue": (BASE + "[network]\nqueue = -1\n", "network.queue"),
    "float-queue": (BASE + "[network]\nqueue = 3.5\n", "network.queue"),
    "stall-without-until": (BASE + _STALL.format(until="", robot="robot = 1"), "faults[0].until"),
    "stall-until-before-at": (BASE + _STALL.format(until="until = 4.0", robot="robot = 1"), "faults[0].until"),
    "stall-without-robot": (BASE + _STALL.format(until="until = 8.0", robot=""), "faults[0].robot"),
    "stall-of-no-robot": (BASE + _STALL.format(until="until = 8.0", robot="robot = 3"), "faults[0].robot"),
    "stall-with-groups": (BASE + _STALL.format(until="until = 8.0", robot="robot = 1\ngroups = [[0], [1, 2]]"),
                          "faults[0].groups"),
    "stalls-overlapping": (BASE + _STALL.format(until="until = 8.0", robot="robot = 1")
                           + _STALL.replace("5.0", "7.0").format(until="until = 9.0", robot="robot = 1"), "faults[1]"),
    "crash-during-a-stall": (BASE + _STALL.format(until="until = 8.0", robot="robot = 1")
                             + '[[faults]]\nat = 6.0\nkind = "crash"\nrobot = 1\n', "faults[1]"),
    "stall-while-crashed": (BASE + '[[faults]]\nat = 1.0\nkind = "crash"\nrobot = 1\n'
                            + _STALL.format(until="until = 8.0", robot="robot = 1"), "faults[1]"),
}


@pytest.mark.parametrize("text, key", MALFORMED.values(), ids=MALFORMED.keys())
def test_malformed_scenarios_name_the_file_and_key(tmp_path: Path, text: str, key: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as exc:
        load(path)
    msg = str(exc.value)
    assert "\n" not in msg
    assert str(path) in msg
    assert f"'{key}'" in msg


@pytest.mark.parametrize("old, new, key", [
    ("range = 1.2", 'range = "1.5"', "radio.range"),
    ("count = 3", 'count = "3"', "robots.count"),
    ("confirm = true", 'confirm = "true"', "sequencing.confirm"),
    ("confirm = true", "confirm = 1", "sequencing.confirm"),
], ids=["str-for-float", "str-for-int", "str-for-bool", "int-for-bool"])
def test_strings_are_not_numbers(tmp_path: Path, old: str, new: str, key: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(BASE.replace(old, new))
    with pytest.raises(ScenarioError, match=f"'{key}'"):
        load(path)


def test_invalid_toml(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(BASE.replace("count = 3", "count = = 3"))
    with pytest.raises(ScenarioError) as exc:
        load(path)
    msg = str(exc.value)
    assert str(path) in msg and "TOML" in msg and "line 5" in msg
    assert "\n" not in msg


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.toml"
    with pytest.raises(ScenarioError) as exc:
        load(path)
    assert str(path) in str(exc.value)
    assert "\n" not in str(exc.value)


CLI_CASES = {
    "unknown-key": BASE.replace("count = 3", "count = 3\nwheels = 2"),
    "wrong-type": BASE.replace("count = 3", 'count = "three"'),
    "fewer-start-poses": BASE.replace("count = 3", "count = 4"),
    "formation-no-points": BASE.replace("points = [[0.0, 0.0], [0.3, 0.0], [0.6, 0.0]]", "points = []"),
    "negative-radio-range": BASE.replace("range = 1.2", "range = -1.2"),
    "missing-name": BASE.replace('name = "small"\n', "", 1),
    "invalid-toml": "name = \n",
}


@pytest.mark.parametrize("text", CLI_CASES.values(), ids=CLI_CASES.keys())
def test_cli_bad_scenario_exits_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                text: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    code = main(["run", str(path), "--out", str(tmp_path / "o")])
    out, err = capsys.readouterr()
    assert code == 2
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert str(path) in lines[0]
    assert "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_cli_missing_file_exits_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["run", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")])
    _, err = capsys.readouterr()
    assert code == 2
    assert len(err.splitlines()) == 1 and "missing.toml" in err
    assert "Traceback" not in err


# -- start poses --

def test_explicit_start_poses(tmp_path: Path) -> None:
    sc = load_text(BASE, tmp_path)
    s = starts(sc, 0)
    assert s.shape == (3, 3)
    assert s.tolist() == [[0.0, 0.0, 0.0], [0.5, 0.0, 1.0], [1.0, 0.0, 0.0]]   # theta defaults to 0
    assert (starts(sc, 5) == s).all()


@pytest.mark.parametrize("seed", range(8))
def test_spawn_is_seeded_separated_and_connected(seed: int) -> None:
    sc = load(PAPER)
    s = starts(sc, seed)
    assert s.shape == (6, 3)
    assert np.array_equal(s, starts(sc, seed))                     # deterministic per seed
    assert not np.array_equal(s, starts(sc, seed + 100))
    (x0, x1), (y0, y1) = sc.robots.spawn
    assert ((x0 <= s[:, 0]) & (s[:, 0] <= x1) & (y0 <= s[:, 1]) & (s[:, 1] <= y1)).all()
    assert ((-math.pi <= s[:, 2]) & (s[:, 2] <= math.pi)).all()
    d = np.linalg.norm(s[:, None, :2] - s[None, :, :2], axis=-1)[np.triu_indices(6, 1)]
    assert d.min() >= 2 * sc.robots.diameter
    assert connected(s[:, :2], sc.radio.range)


def test_spawn_many_robots_in_a_crowded_area(tmp_path: Path) -> None:
    text = BASE.replace(START, "spawn = [[0, 1.5], [0, 1.5]]")
    sc = load_text(text.replace("count = 3", "count = 12"), tmp_path)
    s = starts(sc, 1)
    d = np.linalg.norm(s[:, None, :2] - s[None, :, :2], axis=-1)[np.triu_indices(12, 1)]
    assert d.min() >= 0.24
    assert connected(s[:, :2], 1.2)


def test_spawn_that_cannot_be_connected_is_a_scenario_error(tmp_path: Path) -> None:
    text = BASE.replace(START, "spawn = [[0, 100], [0, 100]]")
    sc = load_text(text.replace("range = 1.2", "range = 0.35").replace("count = 3", "count = 8"), tmp_path)
    with pytest.raises(ScenarioError, match="robots.spawn"):
        starts(sc, 0)


def test_a_formation_the_radio_cannot_hold_is_cautioned_about_not_refused(tmp_path: Path) -> None:
    """Any placement keeps the template's distances: a formation whose points fall apart
    in groups farther apart than the radio range gets one line naming it and the gap —
    and loads (robots left over may bridge the gap); one bridged within range (a chain,
    not a clique) gets none."""
    bad = BASE.replace("[[0.0, 0.0], [0.3, 0.0], [0.6, 0.0]]", "[[0.0, 0.0], [0.3, 0.0], [1.6, 0.0]]")
    (line,) = cautions(load_text(bad, tmp_path))
    assert "'line'" in line and "radio.range 1.2 m" in line and "1.300 m" in line and "no robot left over" in line
    assert "\n" not in line
    spare = bad.replace("count = 3", "count = 4").replace(START, "spawn = [[0.0, 1.0], [0.0, 1.0]]")
    assert "1 robot(s) left over" in cautions(load_text(spare, tmp_path))[0]
    chain = BASE.replace("[[0.0, 0.0], [0.3, 0.0], [0.6, 0.0]]", "[[0.0, 0.0], [1.1, 0.0], [2.2, 0.0]]")
    assert cautions(load_text(chain, tmp_path)) == []
    assert cautions(load(PAPER)) == []


def test_connected() -> None:
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    assert connected(xy, 1.1)
    assert not connected(xy, 0.9)
    assert connected(xy[:1], 0.1)


@pytest.mark.parametrize("command", [["run", "--transport", "zenoh", "--out", "OUT"], ["world", "--out", "OUT"],
                                     ["agent", "--id", "0"]])
def test_the_central_planner_baseline_is_refused_across_processes(tmp_path: Path, command: list[str],
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """A central planner needs the whole world in one process: over zenoh it is a usage
    error, said in one line, before anything starts."""
    from formation.tools.cli.main import main

    path = tmp_path / "s.toml"
    path.write_text(BASE + '[placement]\nrule = "optimal"\n')
    argv = [command[0], str(path), *[str(tmp_path / "o") if a == "OUT" else a for a in command[1:]]]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "in-process only" in err


def test_a_path_formation_that_cannot_be_held_is_cautioned_about() -> None:
    """A robot far out on the outside of a bend must go faster than v_max (it falls
    behind); offsets the radio cannot hold; a path too short for the hold times."""
    data = tomllib.loads(PAPER_PATH.read_text())
    assert cautions(from_dict(data)) == []
    data["path"] = {"kind": "sine", "amplitude": 0.27, "wavelength": 3.0, "length": 30.0, "speed": 0.15}
    data["formations"][0]["offsets"] = [[0.0, 0.0], [0.0, 0.65], [0.0, -0.65]]
    (line,) = cautions(from_dict(data))
    assert "'line'" in line and "0.65 m sideways" in line and "robots.v_max (0.2)" in line
    data["formations"][0]["offsets"] = [[0.0, 0.3], [0.0, 0.0], [0.0, -0.3]]
    data["radio"] = {"range": 0.25}
    assert [c for c in cautions(from_dict(data)) if "not connected" in c][0] == (
        "formation 'line' (formations[0]) is not connected within radio.range 0.25 m: its offsets fall apart "
        "in groups 0.300 m or more apart")
    data["radio"] = {"range": 1.2}
    data["path"] = {"waypoints": [[0.0, 0.0], [3.0, 0.0]], "speed": 0.1}
    (line,) = cautions(from_dict(data))
    assert line.startswith("the path ends after 30 s") and "3 formation(s) need at least 80 s" in line
