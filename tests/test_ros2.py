"""The ROS 2 adapter, emulator and recorder in one process, on the virtual clock
(tests/ros2_local.py): a run completes and verifies, and the safety rules of a real robot
hold — limits, e-stop, no pose, a dead agent."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from ros2_local import LocalRun, run_local

from formation.scenarios.load import from_dict, load, ros_topic
from formation.scenarios.schema import Ros2
from formation.scenarios.shipped import shipped
from formation.tools.launch.ros2sim import Emulator
from formation.tools.view.verify import verify
from formation.transport import messages as m
from formation.transport import rmw, vtime
from formation.transport.bus import Counters, Handler, Inbox, key
from formation.transport.memory import MemoryBus
from formation.transport.ros2 import Frames, LocalWire, Node, cmd_topic, pose_topic
from formation.transport.ros2_robot import PoseFeed, adapt
from formation.world.observed import Recorder

PAPER = load(shipped()["paper_switching"])
THREE = from_dict({"name": "three", "robots": {"count": 3, "start": [[0, 0, 0], [0.3, 0, 0], [0.6, 0, 0]]},
                   "formations": [{"name": "a", "points": [[0, 0], [0.3, 0], [0.6, 0]]}]})
CFG = Ros2()


class _Inner:
    """A robot's own bus, recording what it publishes."""

    filters_range = True

    def __init__(self) -> None:
        self.counters = Counters()
        self.sent: list[tuple[str, bytes]] = []

    def publish(self, k: str, payload: bytes) -> None:
        self.sent.append((k, payload))

    def subscribe(self, pattern, inbox, owner=None):
        raise AssertionError("not in these tests")

    async def close(self) -> None:
        pass


def _adapter(proximity: float = 0.5, origin: str | None = None, n: int = 3):
    cfg = Ros2(origin=origin)
    wire = LocalWire()
    starts = np.array([[1.0, 2.0, math.pi / 2], [1.3, 2.0, 0.0], [5.0, 5.0, 0.0]][:n])
    inner = {0: _Inner()}
    feed, buses = adapt(Node(wire, cfg, "/", "t"), cfg, "team", n, Frames(cfg.pose_origin, starts), proximity,
                        inner, v_max=0.2, omega_max=3.0)
    return cfg, wire, feed, buses[0], inner[0]


def _twists(wire: LocalWire, cfg: Ros2, robot: int) -> list[tuple[float, float]]:
    k = rmw.data_key(cfg.domain_id, cmd_topic(cfg, robot), cfg.cmd.type, cfg.distro)
    return [rmw.decode_twist(cfg.cmd.type, p) for kk, p, _ in wire.puts if kk == k]


@settings(max_examples=200, deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True, allow_infinity=True))
def test_every_command_on_cmd_vel_is_within_the_robots_limits(v: float, w: float) -> None:
    cfg, wire, _, bus, inner = _adapter()
    bus.twist(v, w)
    (tv, tw), = _twists(wire, cfg, 0)
    assert abs(tv) <= 0.2 and abs(tw) <= 3.0
    if math.isfinite(v) and abs(v) <= 0.2:
        assert tv == v


def test_a_command_goes_to_cmd_vel_with_rmw_zenohs_attachment_and_to_our_key() -> None:
    cfg, wire, _, bus, inner = _adapter()
    bus.publish(key("team", "cmd", 0), m.encode(m.Command(0, 1.0, 0.5, -9.0)))
    assert _twists(wire, cfg, 0) == [(0.2, -3.0)]
    att = rmw.Attachment.decode(wire.puts[-1][2])
    assert att.seq == 1 and len(att.gid) == 16
    assert [k for k, _ in inner.sent] == [key("team", "cmd", 0)]       # the recorder hears it too
    # the tokens that make `ros2 topic list` list our topics
    assert any("/MP/" in t and "cmd_vel" in t for t in wire.tokens)
    assert any("/MS/" in t and "odom" in t for t in wire.tokens)


def test_a_pose_from_odometry_is_given_in_the_worlds_frame_with_the_robots_nearby() -> None:
    async def go() -> list[tuple[str, bytes]]:
        cfg, wire, feed, bus, inner = _adapter()
        inbox = Inbox()
        bus.subscribe(key("team", "pose", 0), inbox)
        odom = lambda i, x, y, th: wire.put(rmw.data_key(0, pose_topic(cfg, i), cfg.pose.type),  # noqa: E731
                                            rmw.encode_odometry(0, "odom", "base_link", x, y, th, 0.0, 0.0), b"")
        odom(1, 0.0, 0.1, 0.0)            # robot 1 from its start (1.3, 2.0, 0): at (1.3, 2.1)
        odom(2, 0.0, 0.0, 0.0)            # robot 2 at (5, 5): out of proximity
        await asyncio.sleep(0)
        odom(0, 0.5, 0.0, 0.1)            # robot 0 from (1, 2, pi/2): 0.5 m ahead is (1, 2.5)
        await asyncio.sleep(0)
        return inbox.drain()

    (k, payload), = vtime.run(go())
    p = m.decode(payload)
    assert k == key("team", "pose", 0) and p.robot == 0
    assert (p.x, p.y) == (1.0 + 0.5 * math.cos(math.pi / 2), 2.5) and math.isclose(p.theta, math.pi / 2 + 0.1)
    assert [[round(a, 9) for a in xy] for xy in p.nearby] == [[1.3, 2.1]]


def test_a_pose_sample_that_does_not_decode_is_refused_and_counted() -> None:
    async def go():
        cfg, wire, feed, bus, inner = _adapter()
        inbox = Inbox()
        bus.subscribe(key("team", "pose", 0), inbox)
        k = rmw.data_key(0, pose_topic(cfg, 0), cfg.pose.type)
        for junk in (b"", b"\x00\x01\x00\x00" + b"\xff" * 9, rmw.encode_twist(cfg.cmd.type, 0, "odom", 0.1, 0.0)):
            wire.put(k, junk, b"")
        await asyncio.sleep(0)
        return inbox.drain(), inner.counters.reasons

    got, reasons = vtime.run(go())
    assert got == [] and reasons == {"bad-ros2": 3}


@given(st.floats(-50, 50), st.floats(-50, 50), st.floats(-3.1, 3.1), st.floats(-3.1, 3.1))
def test_odometry_frames_turn_back_into_the_world(x: float, y: float, th: float, th0: float) -> None:
    f = Frames("start", np.array([[2.0, -1.0, th0]]))
    xw, yw, tw = f.to_world(0, *f.from_world(0, x, y, th))
    assert math.isclose(xw, x, abs_tol=1e-9) and math.isclose(yw, y, abs_tol=1e-9)
    assert abs(math.remainder(tw - th, math.tau)) < 1e-9


def test_the_emulators_robot_stops_when_its_cmd_vel_falls_silent() -> None:
    """A robot whose agent dies stops at its own command timeout (0.5 s)."""
    async def go():
        wire = LocalWire()
        emu = Emulator(PAPER, CFG, wire, 1)
        loop = asyncio.get_running_loop()
        start = emu.poses[0].copy()
        emu.publish(loop.time())
        wire.put(rmw.data_key(0, cmd_topic(CFG, 0), CFG.cmd.type),
                 rmw.encode_twist(CFG.cmd.type, 0, "odom", 0.2, 0.0), b"")
        await asyncio.sleep(0.0001)
        for _ in range(40):                   # 2 s at 20 Hz, no further command
            await asyncio.sleep(0.05)
            emu.publish(loop.time())
        return start, emu.poses[0].copy(), emu.counts

    start, end, counts = vtime.run(go())
    assert math.isclose(math.dist(start[:2], end[:2]), 0.2 * CFG.command_timeout, rel_tol=1e-3)
    assert counts["timeouts"] == 1 and counts["commands"][0] == 1


def test_the_paper_scenario_on_emulated_ros2_robots_completes_and_verifies(tmp_path: Path) -> None:
    run = run_local(PAPER, 1, tmp_path)
    assert run.world.completed and run.world.contacts == 0
    report = verify(tmp_path)
    assert report.ok, report.failures
    assert run.emulator.counts["over_limit"] == 0 and run.emulator.counts["bad"] == 0
    assert all(b.last == (0.0, 0.0) for b in run.buses.values())       # every robot left standing


def test_an_estop_puts_zero_on_every_cmd_vel_at_once_and_the_robots_stand() -> None:
    at: dict[str, float] = {}

    async def estop(run: LocalRun) -> None:
        loop = asyncio.get_running_loop()
        await asyncio.sleep(10.0)
        assert any(b.last not in (None, (0.0, 0.0)) for b in run.buses.values())    # they were moving
        at["t"] = loop.time()
        run.bus.publish(key(run.sc.team, "control"), m.encode(m.Control("estop", loop.time())))
        await asyncio.sleep(0.2)
        at["moving"] = sum(b.last != (0.0, 0.0) for b in run.buses.values())
        at["v"] = float(np.abs(run.emulator.v).max() + np.abs(run.emulator.omega).max())
        run.world.stop()

    run_local(PAPER, 1, None, during=estop)
    assert at["moving"] == 0 and at["v"] == 0.0


def test_a_robot_with_no_pose_for_half_a_second_commands_zero() -> None:
    seen: dict[str, object] = {}

    async def cut(run: LocalRun) -> None:
        loop = asyncio.get_running_loop()
        await asyncio.sleep(8.0)
        bus = run.buses[2]
        assert bus.last not in (None, (0.0, 0.0))
        run.silent_poses.add(2)
        t_cut = loop.time()
        await asyncio.sleep(0.5)
        seen["at_half_second"] = bus.last
        await asyncio.sleep(2.0)
        seen["later"] = bus.last
        seen["v"] = float(abs(run.emulator.v[2]) + abs(run.emulator.omega[2]))
        seen["t_cut"] = t_cut
        run.world.stop()

    run_local(PAPER, 1, None, during=cut)
    assert seen["at_half_second"] == (0.0, 0.0) and seen["later"] == (0.0, 0.0) and seen["v"] == 0.0


def test_a_ros2_section_is_checked_with_one_line_errors() -> None:
    base = {"name": "r", "robots": {"count": 2, "start": [[0, 0, 0], [0.3, 0, 0]]},
            "formations": [{"name": "a", "points": [[0, 0], [0.3, 0]]}]}
    for ros2, words in (({"namespace": "/robot"}, "{id}"), ({"pose": {"topic": "odom", "type": "std_msgs/msg/String"}},
                                                            "ros2.pose.type"),
                        ({"domain_id": 300}, "ros2.domain_id"), ({"router": "localhost"}, "ros2.router"),
                        ({"cmd": {"topic": "cmd vel", "type": "geometry_msgs/msg/Twist"}}, "ros2.cmd.topic")):
        try:
            from_dict({**base, "ros2": ros2}, "<t>")
        except Exception as exc:           # ScenarioError
            assert words in str(exc) and "\n" not in str(exc), (ros2, exc)
        else:
            raise AssertionError(f"accepted {ros2}")
    mocap = {"topic": "/mocap/robot{id}/pose", "type": "geometry_msgs/msg/PoseStamped"}
    sc = from_dict({**base, "ros2": {"pose": mocap}})
    assert sc.ros2.pose_origin == "world" and ros_topic(sc.ros2.namespace, "cmd_vel", 1) == "/robot1/cmd_vel"


def test_the_recorders_feed_sees_every_robot() -> None:
    async def go():
        wire = LocalWire()
        emu = Emulator(PAPER, CFG, wire, 1)
        feed = PoseFeed(Node(wire, CFG, "/", "rec"), CFG, PAPER.team, Frames(CFG.pose_origin, emu.poses),
                        range(PAPER.robots.count), (), 0.0, lambda r, why: None)
        emu.publish(asyncio.get_running_loop().time())
        await asyncio.sleep(0)
        return feed.latest, emu.poses

    latest, poses = vtime.run(go())
    for i, row in enumerate(poses.tolist()):
        noise = PAPER.sensing
        assert math.dist(latest[i][:2], row[:2]) < 8 * noise.position_noise
        assert abs(math.remainder(latest[i][2] - row[2], math.tau)) < 8 * noise.heading_noise


def test_the_recorder_takes_every_robot_in_range_when_the_real_radio_is_the_filter() -> None:
    """``[ros2] radio = "all"``: the recorder's topology is everybody, however far apart the
    poses say the robots are; by default it is radio.range over the observed poses."""
    async def topologies(radio: str) -> dict[int, list[int]]:
        bus = MemoryBus()
        got: dict[int, list[int]] = {}
        bus.subscribe("formation/team/nbrs/*", Handler(lambda k, p: got.__setitem__(m.decode(p).robot,
                                                                                      m.decode(p).ids)))
        far = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [9.0, 9.0, 0.0]])
        world = Recorder(THREE, bus, np.random.default_rng(1), far, None, all_in_range=radio == "all")
        world._publish_topology(0.0, force=True)
        await asyncio.sleep(0.01)
        await bus.close()
        return got

    assert vtime.run(topologies("all")) == {0: [1, 2], 1: [0, 2], 2: [0, 1]}
    assert vtime.run(topologies("range")) == {0: [1], 1: [0], 2: []}
