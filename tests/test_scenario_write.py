"""A scenario dict written as TOML (scenarios/write.py) loads back as the same scenario,
and ``formation scenarios --bench N:VARIANT`` prints one."""

from __future__ import annotations

import math
import tomllib

import pytest

from formation.scenarios.load import from_dict
from formation.scenarios.write import dumps
from formation.tools.cli.main import main
from formation.tools.study.bench import variant_scenario


@pytest.mark.parametrize("variant", ["paper", "moments", "team", "choice", "nearest"])
def test_bench_scenarios_read_back(variant: str) -> None:
    data = variant_scenario(30, variant, 4)
    assert from_dict(tomllib.loads(dumps(data))) == from_dict(data)


def test_values_tables_and_comments() -> None:
    data = {"name": 'a "quoted"\nname', "seed": 3, "duration": math.inf, "team": None,
            "robots": {"count": 2, "start": [[0.0, 0.0, 0.0], [1e-05, 2.5, -3.0]]},
            "placement": {"method": "power"}, "flag": True,
            "faults": [{"at": 1.0, "kind": "crash", "robot": 1}, {"at": 2.0, "kind": "restart", "robot": 1}]}
    text = dumps(data, "first line\nsecond line")
    assert text.startswith("# first line\n# second line\n")
    back = tomllib.loads(text)
    assert back == {k: v for k, v in data.items() if v is not None}
    with pytest.raises(ValueError, match="robots.count: set has no TOML form"):
        dumps({"robots": {"count": {1}}})


def test_the_bench_command_prints_a_scenario(capsys: pytest.CaptureFixture[str], tmp_path) -> None:
    assert main(["scenarios", "--bench", "12:team", "--seed", "2"]) == 0
    text = capsys.readouterr().out
    assert text.startswith("# formation scenarios --bench 12:team --seed 2")
    assert from_dict(tomllib.loads(text)) == from_dict(variant_scenario(12, "team", 2))
    for bad in ("12", "x:paper", "1:paper", "12:best"):
        assert main(["scenarios", "--bench", bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "want N:VARIANT" in err[0]
