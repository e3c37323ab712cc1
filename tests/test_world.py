"""The world's lazy integration: commands held and timed out exactly, contacts found
between two checks, radio range judged at the present (world/world.py, world/radio.py);
how far it falls behind its clock (world/overload.py)."""

from __future__ import annotations

import asyncio
import json
import math

import numpy as np
import pytest

from formation.scenarios.load import from_dict
from formation.transport import messages as m
from formation.transport import vtime
from formation.transport.memory import MemoryBus
from formation.world import dynamics, radio
from formation.world.overload import Overload
from formation.world.world import World


def _world(starts: list[list[float]], points: list[list[float]] | None = None, **robots: float) -> World:
    sc = from_dict({"name": "w", "robots": {"count": len(starts), "start": starts, **robots},
                    "formations": [{"name": "f", "points": points or [[0.0, 0.0]]}]})
    return World(sc, MemoryBus(), np.random.default_rng(0), np.array(starts, dtype=float), None)


def _command(w: World, i: int, t: float, v: float, omega: float) -> None:
    """What World._read does with a Command arriving at t."""
    w._advance(t)
    w.v[i], w.omega[i], w.last_cmd[i] = v, omega, t


def test_a_command_holds_for_the_timeout_then_the_robot_stops() -> None:
    w = _world([[0.0, 0.0, 0.0]])
    _command(w, 0, 1.0, 0.2, 0.0)
    w._advance(1.2)
    assert math.isclose(w.poses[0, 0], 0.04, abs_tol=1e-12)
    w._advance(5.0)                       # timeout 0.5 s: it moved 0.1 m, then stopped
    assert math.isclose(w.poses[0, 0], 0.1, abs_tol=1e-12)
    assert w.v[0] == 0.0 and w.omega[0] == 0.0
    _command(w, 0, 6.0, 0.1, 0.0)         # a fresh command moves it again
    w._advance(6.3)
    assert math.isclose(w.poses[0, 0], 0.13, abs_tol=1e-12)


def test_lazy_integration_matches_fine_steps() -> None:
    w = _world([[0.0, 0.0, 0.3], [1.0, 0.0, 2.0]])
    _command(w, 0, 0.0, 0.15, 0.7)
    _command(w, 1, 0.0, -0.1, -1.3)
    w._advance(0.37)
    fine = np.array([[0.0, 0.0, 0.3], [1.0, 0.0, 2.0]])
    for _ in range(37):
        fine = dynamics.step(fine, w.v, w.omega, 0.01)
    assert np.allclose(w.poses, fine, atol=1e-12)
    assert w.position_at(0, 0.37) == (w.poses[0, 0], w.poses[0, 1])


def test_a_step_is_the_c_librarys_arithmetic_bit_for_bit() -> None:
    """The same floats on any processor (world/dynamics.py): every robot's step equals the
    one-robot step in plain ``math``, and its heading atan2(sin, cos) — which numpy's own
    SIMD sines and angles (AVX-512) do not always give."""
    rng = np.random.default_rng(5)
    n = 200
    poses = np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-5, 5, n), rng.uniform(-math.pi, math.pi, n)])
    v, omega = rng.uniform(-0.2, 0.2, n), np.where(rng.random(n) < 0.2, 0.0, rng.uniform(-2.0, 2.0, n))
    dt = rng.uniform(0.0, 3.0, n)
    out = dynamics.step(poses, v, omega, dt)
    for i in range(n):
        x, y, th = poses[i].tolist()
        assert (out[i, 0], out[i, 1]) == dynamics.position_at(x, y, th, float(v[i]), float(omega[i]), float(dt[i]))
        t = th + float(omega[i]) * float(dt[i])
        assert out[i, 2] == math.atan2(math.sin(t), math.cos(t))


def test_contact_between_two_checks_is_seen() -> None:
    # head-on, 5 cm apart sideways: at both ends of one interval the two are 80 cm apart,
    # half way through they pass within 5 cm of each other
    w = _world([[-0.4, 0.0, 0.0], [0.4, 0.05, math.pi]], v_max=2.0)
    _command(w, 0, 0.0, 2.0, 0.0)
    _command(w, 1, 0.0, 2.0, 0.0)
    w._advance(0.4)
    assert np.allclose(w.poses[:, :2], [[0.4, 0.0], [-0.4, 0.05]], atol=1e-12)
    assert w.contacts == 1
    assert math.isclose(w.min_separation, 0.05, abs_tol=1e-9)


def test_swept_pairs_find_the_closest_approach() -> None:
    xy0 = np.array([[0.0, 0.0], [1.0, 0.1], [5.0, 5.0]])
    xy1 = np.array([[1.0, 0.0], [0.0, 0.1], [5.0, 5.0]])
    pairs, d = radio.swept_close_pairs(xy0, xy1, 0.2)
    assert pairs.tolist() == [[0, 1]] and np.allclose(d, [0.1])
    many0 = np.vstack([xy0, np.column_stack([np.arange(60) * 3.0 + 20.0, np.zeros(60)])])
    many1 = np.vstack([xy1, many0[3:]])
    pairs, d = radio.swept_close_pairs(many0, many1, 0.2)       # the k-d tree path
    assert pairs.tolist() == [[0, 1]] and np.allclose(d, [0.1])


def test_receivers_are_who_is_in_range_now() -> None:
    rng = np.random.default_rng(7)
    n = 80                                  # above radio.DENSE_MAX: candidate lists
    starts = np.column_stack([rng.uniform(0, 4, (n, 2)), rng.uniform(-3, 3, n)]).tolist()
    w = _world(starts)
    for i in range(n):
        _command(w, i, 0.0, float(rng.uniform(-0.2, 0.2)), float(rng.uniform(-2, 2)))
    r = w.sc.radio.range
    checked = 0
    for t in np.arange(0.013, 1.4, 0.037):
        if round(t / 0.037) % 3 == 0:
            w._advance(float(t) - 0.02)     # the world moves on now and then, not at every send
        w.now = lambda t=float(t): t        # type: ignore[method-assign]
        truth = np.array([w.position_at(i, float(t)) for i in range(n)])
        for a in range(0, n, 7):
            d = np.hypot(*(truth - truth[a]).T)
            expect = [b for b in range(n) if b != a and d[b] < r]
            assert w.in_range.receivers(a) == expect
            assert all(w.in_range(a, b) == (b in expect) for b in range(n) if b != a)
            checked += len(expect)
    assert checked > 500


def _report(w: World, robot: int, kind: str, **data: object) -> None:
    w._on_report(0.0, m.Report(robot, 0.0, kind, 0, data))


def test_a_robot_that_died_done_on_its_point_still_holds_it_when_the_formation_completes() -> None:
    """Its body stands on the point and the others count it as filled (agents/bodies.py,
    Bodies.roles): the record says so.  One that died on its way holds nothing."""
    w = _world([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    for i in range(3):
        _report(w, i, "role", role=i)
    _report(w, 0, "done", role=0)
    _report(w, 1, "done", role=1)
    _report(w, 1, "undone", role=1, reason="regroup")      # it left its point again
    w.fault(0, "robot_down")
    w.fault(1, "robot_down")
    _report(w, 2, "switch", **{"from": 0, "to": 1, "by": "estimate"})
    assert w.formations[0].assignment == [0, None, 2]


def test_a_robot_gone_silent_holds_what_a_dead_one_would_when_the_formation_completes() -> None:
    """Its process hangs (stopped, starved): the world stopped it after command_timeout and
    the others take it for dead, so its last report may name a role another holds by now.
    Done on its point, its body holds the point (unless a live robot holds it now)."""
    w = _world([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    for i in range(4):
        _report(w, i, "role", role=i)
    _report(w, 0, "done", role=0)
    _command(w, 0, 1.0, 0.0, 0.0)          # robots 0 and 1 go silent at 1 s, 2 and 3 talk on
    _command(w, 1, 1.0, 0.0, 0.0)
    for i in (2, 3):
        _command(w, i, 1.8, 0.0, 0.0)
    w._on_report(2.0, m.Report(3, 2.0, "switch", 0, {"from": 0, "to": 1, "by": "estimate"}))
    assert w.formations[0].assignment == [0, None, 2, 3]


@pytest.mark.parametrize("restarted", [False, True])
@pytest.mark.parametrize(("off", "credited"), [(0.03, True), (0.07, False)])
def test_a_body_within_the_tolerance_of_a_point_nobody_holds_fills_it(off: float, credited: bool,
                                                                      restarted: bool) -> None:
    """Robot 2 died on its way, never done, its body ``off`` the point of role 2 (world/
    ledger.py): within the tolerance it fills the point, as the robots count it (agents/
    bodies.py) and as an observer fitting the formation onto the robots sees it; beyond,
    it holds nothing.  The point is where the robots on the others stand it (robot 1 a
    centimetre off its own): the template fitted onto them.  ``restarted``: robot 2 came
    back as a new process that has claimed nothing yet when the others complete (they
    counted its old body on the point): the same."""
    points = [[0.0, 0.0], [1.0, 0.0], [0.5, 0.8]]
    w = _world([[0.0, 0.0, 0.0], [1.01, 0.0, 0.0], [0.5 + off, 0.8, 0.0]], points)
    for i in range(3):
        _report(w, i, "role", role=i)
    _report(w, 0, "done", role=0)
    _report(w, 1, "done", role=1)
    w.fault(2, "robot_down")
    if restarted:
        w.fault(2, "robot_up")
    _report(w, 0, "switch", **{"from": 0, "to": 1, "by": "estimate"})
    assert w.formations[0].assignment == [0, 1, 2 if credited else None]


def test_overload_episodes_begin_past_the_threshold_and_end_within_half_of_it() -> None:
    o = Overload(0.1)
    assert o.observe(1.0, 0.0) is None and o.observe(1.1, 0.1) is None      # at the threshold: not yet
    assert o.observe(1.2, 0.15) == ("overload", {"lag": 0.15})
    assert o.observe(1.3, 0.3) is None and o.observe(1.4, 0.07) is None    # still over half of it
    assert o.observe(1.5, 0.04) == ("overload_end", {"max_lag": 0.3, "behind": pytest.approx(0.3)})
    assert o.observe(2.0, 0.2) == ("overload", {"lag": 0.2})
    assert o.end(2.5) == ("overload_end", {"max_lag": 0.2, "behind": 0.5}) and o.end(2.6) is None
    assert o.summary() == {"lag_threshold_s": 0.1, "max_lag_s": 0.3, "time_behind_s": pytest.approx(0.8),
                           "events": 2}


def test_a_world_that_falls_behind_its_clock_says_so_once(tmp_path) -> None:
    """Two stalls of the world's loop (on the virtual clock: the clock moves on while
    nothing runs, as for a process stopped and continued): two episodes in the trace and
    the summary, one line for the operator, and frames stamped when their poses are."""
    sc = from_dict({"name": "w", "duration": 4.0, "robots": {"count": 1, "start": [[0.0, 0.0, 0.0]]},
                    "formations": [{"name": "f", "points": [[0.0, 0.0]]}]})
    lines: list[str] = []

    async def main() -> World:
        w = World(sc, MemoryBus(), np.random.default_rng(0), np.array([[0.0, 0.0, 0.0]]), tmp_path,
                  warn=lines.append)
        loop = asyncio.get_running_loop()

        async def stall() -> None:
            await asyncio.sleep(1.0)
            loop._now += 0.5                      # type: ignore[attr-defined]  # transport/vtime.py's clock
            await asyncio.sleep(1.0)
            loop._now += 0.3                      # type: ignore[attr-defined]

        staller = asyncio.create_task(stall())
        await w.run()
        await staller
        w.close_trace()
        return w

    w = vtime.run(main())
    assert len(lines) == 1 and "falling behind the clock" in lines[0] and "lower --speed" in lines[0]
    events = [json.loads(r) for r in (tmp_path / "trace.jsonl").read_text().splitlines() if '"event"' in r]
    assert [e["kind"] for e in events] == ["overload", "overload_end"] * 2
    assert [e["robot"] for e in events] == [None] * 4
    o = w.overload.summary()
    assert o["events"] == 2 and 0.49 < o["max_lag_s"] <= 0.5 and o["lag_threshold_s"] == 0.1
    # a frame is stamped with the time of its poses, which is later than the grid's when behind
    ts = [json.loads(r)["t"] for r in (tmp_path / "trace.jsonl").read_text().splitlines() if '"frame"' in r]
    assert ts == sorted(ts) and 1.0 not in ts and ts[ts.index(0.9) + 1] == 1.5 and ts[-1] == 4.0
