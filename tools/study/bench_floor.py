"""The floor under a scenario's in-memory speed: ``formation bench-floor [SCENARIO | N:VARIANT]``.

The same world (unicycles, camera, radio topology, contact checks), the same bus and
network model, the same actors and typed messages — with robots that think nothing: a
pose observation is answered with a standing command, a radio message is decoded and
checked then dropped, and every tick broadcasts the robot's State at a fixed rate.  What
is left is the cost of the architecture itself (actor per robot, one message per pose
and per radio delivery, jittered per-link delivery on the virtual clock).  The real run
cannot be faster than this floor at the same message count, so a speed target above it
takes fewer messages or a different architecture, not tuning.

Prints the real run and the floor at the two broadcast rates of the protocol (moving,
agreeing), median wall time of ``--repeats`` runs each, over the real run's sim time.
"""

from __future__ import annotations

import statistics
import sys
from typing import Any
from unittest import mock

import msgspec

from formation.agents.robot import Robot
from formation.scenarios.load import ScenarioError, load
from formation.scenarios.shipped import resolve
from formation.tools.study.bench import VARIANTS, run_timed, variant_scenario
from formation.transport import messages as m


def idle_robot(rate: float) -> type[Robot]:
    class IdleRobot(Robot):
        """A robot that only receives and broadcasts (see the module's docstring)."""

        def _on_state(self, s: m.State, now: float) -> None:
            return                              # decoded and checked by the actor: dropped

        def _on_pose(self, p: m.Pose, now: float) -> None:
            self.pose = (p.x, p.y, p.theta)
            self._command(now, 0.0, 0.0)

        def _tick(self, now: float) -> None:
            self._broadcast(now)

        def _tick_rate(self) -> float:
            return rate

    return IdleRobot


def timed(sc: Any, repeats: int) -> tuple[float, dict[str, Any]]:
    walls, s = run_timed(sc, repeats)
    return statistics.median(walls), s


def scenario(spec: str) -> Any:
    """A scenario file or shipped name, or ``N:VARIANT`` for a generated bench scenario (study/bench.py)."""
    n, _, variant = spec.partition(":")
    if not n.isdigit():
        return load(resolve(spec))
    from formation.scenarios.load import from_dict
    if variant not in VARIANTS or int(n) < 2:
        raise ScenarioError(f"{spec}: want N:VARIANT with N >= 2 and VARIANT one of {', '.join(VARIANTS)}")
    return from_dict(variant_scenario(int(n), variant, 1, None), f"<bench {variant} {n}>")


def floor(spec: str, repeats: int = 3, sim: float | None = None) -> list[dict[str, Any]]:
    """Rows of (what, sim, wall, delivered): the real run, then the floor at the two
    rates for the real run's sim time.  Given ``sim`` (the real run's, measured by the
    caller), the real run is not repeated here."""
    sc = scenario(spec)
    rows = []
    if sim is None:
        wall, s = timed(sc, repeats)
        sim = float(s["sim_time"])
        rows.append({"what": "real run", "sim": sim, "wall": wall, "delivered": s["messages"]["delivered"]})
    fixed = msgspec.structs.replace(sc, duration=sim)      # the same sim time, run out
    for what, rate in (("floor, moving rate", sc.protocol.rate), ("floor, agreeing rate", sc.protocol.agree_rate)):
        with mock.patch("formation.tools.launch.run.Robot", idle_robot(rate)):
            wall, f = timed(fixed, repeats)
        rows.append({"what": f"{what} ({rate:g} Hz)", "sim": f["sim_time"], "wall": wall,
                     "delivered": f["messages"]["delivered"]})
    return rows


def run(args) -> int:
    """``formation bench-floor``: the table of the real run against its floors."""
    if args.repeats < 1:
        raise ValueError("--repeats must be at least 1")
    try:
        rows = floor(str(args.scenario), args.repeats)
    except (ScenarioError, OSError) as exc:
        print(f"formation bench-floor: {exc}", file=sys.stderr)
        return 2
    print(f"{'':28s} {'sim s':>7s} {'wall s':>7s} {'x real':>7s} {'radio msgs':>10s}")
    for r in rows:
        print(f"{r['what']:28s} {r['sim']:7.1f} {r['wall']:7.3f} {r['sim'] / r['wall']:7.1f} {r['delivered']:10d}")
    return 0
