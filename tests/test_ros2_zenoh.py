"""Runs on emulated ROS 2 robots as separate processes over Zenoh on loopback: the emulator
(formation ros2-sim), the recorder (formation record --ros2) and the agents (formation
agent --ros2), watched from outside by a plain zenoh session on the robots' side, decoding
with rosbags — what a ROS 2 tool on that network would see."""

from __future__ import annotations

import json
import signal
import subprocess
import threading
import time
from pathlib import Path

from cluster import PY, ROOT, SMALL, Cluster
from rosbags.typesys import Stores, get_typestore

from formation.tools.cli.verify import text
from formation.tools.launch.spawn import free_port
from formation.tools.view.verify import verify
from formation.transport import rmw
from formation.transport.zenoh import ZenohOptions, open_session

ROS2 = """
[ros2]
cmd = {{ topic = "cmd_vel", type = "{cmd}" }}
"""


def test_the_paper_scenario_on_ros2_robots_completes_and_verifies(tmp_path: Path) -> None:
    out = tmp_path / "run"
    res = subprocess.run(PY + ["run", "paper_switching", "--out", str(out), "--transport", "ros2", "--speed", "4",
                               "--procs", "2", "--wait", "60"], cwd=ROOT, capture_output=True, text=True,
                         timeout=400)
    assert res.returncode == 0, res.stdout + res.stderr + (out / "processes.log").read_text()
    s = json.loads((out / "summary.json").read_text())
    assert s["transport"] == "ros2" and s["completed"] and s["collisions"] == 0
    assert s["stats_from"] == list(range(6)) and s["messages"]["rejected"] == 0
    report = verify(out)
    assert report.ok, "\n".join(text(report))


class Watch:
    """A plain zenoh session on the robots' side: every ROS 2 sample, with its arrival time."""

    def __init__(self, endpoint: str) -> None:
        self.session = open_session(ZenohOptions(connect=[endpoint]))
        self.samples: list[tuple[float, str, bytes, bytes | None]] = []
        self.lock = threading.Lock()
        self.sub = self.session.declare_subscriber("0/**", self._on)

    def _on(self, sample) -> None:
        att = sample.attachment
        with self.lock:
            self.samples.append((time.monotonic(), str(sample.key_expr), sample.payload.to_bytes(),
                                 None if att is None else att.to_bytes()))

    def tokens(self) -> list[str]:
        return [str(r.ok.key_expr) for r in self.session.liveliness().get("@ros2_lv/0/**", timeout=5.0) if r.ok]

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


def _wait_for(cond, what: str, bound: float = 90.0) -> None:
    t_end = time.monotonic() + bound
    while not cond():
        assert time.monotonic() < t_end, what
        time.sleep(0.05)


def test_ctrl_c_in_one_agent_stops_every_robot_and_ros2_tools_see_our_topics(tmp_path: Path) -> None:
    """Four robots on Humble-style ``Twist``: once they move, Ctrl-C in robot 2's agent.  Every
    robot's cmd_vel goes to zero and stays there, the recorder ends the run as interrupted
    with an ``estop`` in the trace, the emulator's robots never got a command over the
    limits, and every sample on the ROS 2 side carries rmw_zenoh's attachment and decodes
    with rosbags; the liveliness tokens list our topics as ``ros2 topic list`` would."""
    sc = tmp_path / "small.toml"
    sc.write_text(SMALL.format(duration=120.0) + ROS2.format(cmd="geometry_msgs/msg/Twist"))
    c = Cluster(tmp_path)
    ros = f"tcp/127.0.0.1:{free_port()}"
    watch: Watch | None = None
    out = tmp_path / "run"
    try:
        emu = c.start("emulator", ["ros2-sim", str(sc), "--listen", ros, "--log", str(tmp_path / "emu.json")])
        _wait_for(lambda: "robots up" in c.log("emulator") or emu.poll() is not None, "the emulator starts")
        watch = Watch(ros)
        c.start("world", ["record", str(sc), "--ros2", "--ros2-router", ros, "--listen", c.hub, "--out", str(out)])
        for i in range(4):
            c.agent(sc, i, "--ros2", "--ros2-router", ros)
        _wait_for(lambda: "starting the clock" in c.log("world"), "the recorder starts the run")
        twist = "geometry_msgs::msg::dds_::Twist_"

        def moving() -> set[str]:
            with watch.lock:
                return {k for _, k, p, _ in watch.samples if twist in k and rmw.decode_twist(
                    "geometry_msgs/msg/Twist", p) != (0.0, 0.0)}

        _wait_for(lambda: len(moving()) == 4, "every robot drives")
        tokens = watch.tokens()
        t_stop = time.monotonic()
        c.procs["agent2"].send_signal(signal.SIGINT)
        assert c.procs["world"].wait(timeout=60) == 1          # interrupted: not every formation done
        for i in range(4):
            assert c.procs[f"agent{i}"].wait(timeout=30) == 0
        time.sleep(1.0)
        emu.send_signal(signal.SIGINT)
        assert emu.wait(timeout=30) == 0
    finally:
        if watch is not None:
            watch.close()
        c.stop()
    # every robot's cmd_vel: zero from soon after the Ctrl-C, to the end
    samples = watch.samples
    types = get_typestore(Stores.ROS2_HUMBLE)
    last_moving: dict[str, float] = {}
    stopped_at: dict[str, float] = {}          # the first zero twist after the Ctrl-C, for good
    for t, k, payload, att in samples:
        assert att is not None and rmw.Attachment.decode(att).gid, k     # rmw_zenoh needs it
        name = "geometry_msgs/msg/Twist" if twist in k else "nav_msgs/msg/Odometry"
        msg = types.deserialize_cdr(payload, name)                        # what a ROS 2 node reads
        if twist not in k:
            continue
        if (msg.linear.x, msg.angular.z) != (0.0, 0.0):
            last_moving[k] = t
            stopped_at.pop(k, None)
        elif t >= t_stop:
            stopped_at.setdefault(k, t)
    assert len(last_moving) == 4 and set(stopped_at) == set(last_moving)   # each ends on zero
    late = max(stopped_at.values()) - t_stop
    print(f"e-stop: every cmd_vel at zero {late * 1000:.0f} ms after the SIGINT (as seen from outside)")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and summary["transport"] == "ros2"
    events = [json.loads(line) for line in (out / "trace.jsonl").read_text().splitlines()]
    assert any(e.get("kind") == "fault" and e.get("fault") == "estop" for e in events)
    counts = json.loads((tmp_path / "emu.json").read_text())
    assert counts["over_limit"] == 0 and counts["bad"] == 0 and min(counts["commands"]) > 0
    # `ros2 topic list`: the emulator's odom publishers and cmd_vel subscriptions, our cmd_vel
    # publishers and odom subscriptions, by rmw_zenoh's token layout
    for i in range(4):
        for kind, topic in (("MP", "odom"), ("MS", "cmd_vel")):
            entity = f"/{kind}/%/%robot{i}/diff_drive_emulator/%robot{i}%{topic}/"
            assert any(entity in t for t in tokens), (kind, topic)
        assert any("/MP/" in t and f"%robot{i}%cmd_vel/{twist}/" in t for t in tokens)


def test_unreachable_robots_and_missing_flags_are_one_clear_line(tmp_path: Path) -> None:
    def run(*argv: str) -> subprocess.CompletedProcess:
        return subprocess.run(PY + list(argv), cwd=ROOT, capture_output=True, text=True, timeout=120)

    nobody = f"tcp/127.0.0.1:{free_port()}"
    agent = run("agent", "paper_switching", "--id", "0", "--ros2", "--ros2-router", nobody, "--connect", nobody,
                "--wait", "2")
    assert agent.returncode == 1 and "Traceback" not in agent.stderr
    assert f"no pose from robot 0 on /robot0/odom (nav_msgs/msg/Odometry) via {nobody}" in agent.stderr
    rec = run("record", "paper_switching", "--ros2", "--ros2-router", nobody, "--out", str(tmp_path / "r"),
              "--wait", "2")
    assert rec.returncode == 1 and "no pose yet from [0, 1, 2, 3, 4, 5]" in rec.stderr, rec.stderr
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["transport"] == "ros2"
    bare = run("record", "paper_switching", "--out", str(tmp_path / "b"))
    assert bare.returncode == 2 and bare.stderr.count("\n") == 1 and "--ros2" in bare.stderr
    flag = run("agent", "paper_switching", "--id", "0", "--ros2-router", nobody)
    assert flag.returncode == 2 and "--ros2-router goes with --ros2" in flag.stderr
