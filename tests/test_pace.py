"""The speed a multi-process run can hold on this machine (tools/launch/pace.py)."""

from __future__ import annotations

import pytest

from formation.tools.launch.pace import SHARE, SLOWEST, auto_speed, cores_needed, overload


@pytest.mark.parametrize(("n", "procs", "ncores"), [(4, 2, 2), (25, 4, 2), (100, 4, 2), (250, 4, 2), (100, 4, 16)])
def test_auto_holds_its_share_of_the_machine_and_never_beats_real_time(n: int, procs: int, ncores: int) -> None:
    speed, why = auto_speed(n, procs, ncores)
    assert SLOWEST <= speed <= 1.0 and "\n" not in why and f"--speed {speed:g}" in why
    assert cores_needed(n, procs + 1, speed) <= SHARE * ncores + 1e-9
    assert speed == 1.0 or cores_needed(n, procs + 1, speed * 1.1) > SHARE * ncores
    assert overload(n, procs, speed, ncores) is None


def test_more_robots_or_fewer_cores_run_slower() -> None:
    assert auto_speed(100, 4, 2)[0] < auto_speed(25, 4, 2)[0] <= 1.0
    assert auto_speed(100, 4, 2)[0] < auto_speed(100, 4, 4)[0]


def test_too_many_processes_for_the_machine_is_said() -> None:
    speed, why = auto_speed(100, 100, 2)
    assert speed == SLOWEST and "give fewer --procs" in why
    warning = overload(100, 4, 1.0, 2)
    assert warning is not None and "fall behind the clock" in warning and "--speed auto picks" in warning
