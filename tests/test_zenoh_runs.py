"""Robots and world as separate OS processes over Zenoh on loopback."""

from __future__ import annotations

import contextlib
import json
import math
import signal
import subprocess
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from cluster import PY, ROOT, SMALL, Cluster
from mcap.reader import make_reader

from formation.tools.cli.verify import text
from formation.tools.launch.ids import parse_ids
from formation.tools.view.verify import verify
from formation.transport import messages as m
from formation.transport.bus import key
from formation.transport.zenoh import ZenohOptions, open_session


@pytest.fixture
def scenario(tmp_path: Path) -> Path:
    p = tmp_path / "small.toml"
    p.write_text(SMALL.format(duration=120.0))
    return p


def _verify(run: Path) -> None:
    """`formation verify` on the run (tools/view/verify.py): it must pass."""
    report = verify(run)
    assert report.ok, "\n".join(text(report))


def test_run_over_zenoh_completes_and_verifies(tmp_path: Path, scenario: Path) -> None:
    out = tmp_path / "run"
    res = subprocess.run(PY + ["run", str(scenario), "--out", str(out), "--transport", "zenoh", "--speed", "4",
                               "--wait", "60", "--record", "mcap"], cwd=ROOT, capture_output=True, text=True,
                         timeout=240)
    assert res.returncode == 0, res.stdout + res.stderr + (out / "processes.log").read_text()
    s = json.loads((out / "summary.json").read_text())
    assert s["transport"] == "zenoh" and s["completed"] and s["collisions"] == 0
    assert s["stats_from"] == [0, 1, 2, 3]          # every robot process reported its counters
    assert s["messages"]["delivered"] > 0 and s["messages"]["rejected"] == 0
    # airtime, counted by every robot process as it transmitted: each robot broadcasts at
    # its protocol's rates (10-20 Hz), a few hundred bytes at most for four robots
    radio = s["radio"]
    assert 5 < radio["messages_per_robot_s"] < 40 and 0 < radio["max_message_bytes"] < 1200
    assert radio["bytes_per_robot_s"] <= radio["bytes_per_robot_s_max"]
    # ... split by what they were doing, the parts adding up to the whole (that agreeing
    # goes at twice the rate of the rest is test_runs.py's, in memory: here, on the wall
    # clock, a loaded machine holds back the faster loop more)
    agreeing, moving = radio["agreeing"], radio["moving"]
    assert 0 < agreeing["share"] < 1 and agreeing["share"] + moving["share"] == pytest.approx(1, abs=0.01)
    assert agreeing["messages_per_robot_s"] > 5 and moving["messages_per_robot_s"] > 5
    assert agreeing["share"] * agreeing["messages_per_robot_s"] + moving["share"] * moving["messages_per_robot_s"] \
        == pytest.approx(radio["messages_per_robot_s"], rel=0.05)
    # --record mcap: the world's trace, every frame of it, as MCAP (tools/view/export.py)
    frames = sum(1 for line in (out / "trace.jsonl").read_text().splitlines() if '"frame"' in line)
    with open(out / "run.mcap", "rb") as f:
        stats = make_reader(f).get_summary()
    tf = next(c for c in stats.channels.values() if c.topic == "/tf")
    assert stats.statistics.channel_message_counts[tf.id] == frames
    _verify(out)


def test_six_robots_over_two_processes_complete_verify_and_report_each(tmp_path: Path) -> None:
    """--procs 2: two agent processes of three robots each, one session each; every robot
    still reports its own counters, and a process keeps almost all it receives."""
    out = tmp_path / "run"
    res = subprocess.run(PY + ["run", "paper_switching", "--out", str(out), "--transport", "zenoh", "--procs", "2",
                               "--speed", "4", "--wait", "60"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    log = (out / "processes.log").read_text() if (out / "processes.log").exists() else ""
    assert res.returncode == 0, res.stdout + res.stderr + log
    agents = sorted(line.split(":")[0] for line in log.splitlines() if "up, waiting for the world" in line)
    assert len(agents) == 2 and all(a.startswith("formation agent ") for a in agents), agents
    hosted = sorted(i for a in agents for i in parse_ids(a.removeprefix("formation agent "), 6))
    assert hosted == list(range(6))                 # three robots in each, every robot once
    s = json.loads((out / "summary.json").read_text())
    assert s["completed"] and s["collisions"] == 0 and s["stats_from"] == list(range(6))
    msgs = s["messages"]
    assert msgs["sent"] == s["publications"] * 5 and msgs["dropped"] == msgs["sent"] - msgs["delivered"]
    assert msgs["delivered"] > 0 and msgs["rejected"] == 0
    assert 0 <= s["radio_filtered"] <= 0.1 * msgs["delivered"]
    subs = s["radio_subscriptions"]                 # a few per robot: no churn
    assert 0 < subs["declared"] <= 6 * 5 * 4 and subs["undeclared"] <= subs["declared"]
    assert set(s["radio"]) == {"bytes_per_robot_s", "bytes_per_robot_s_max", "messages_per_robot_s",
                               "max_message_bytes", "agreeing", "moving"} and s["radio"]["messages_per_robot_s"] > 5
    _verify(out)


def test_speed_auto_is_chosen_said_and_kept_in_the_summary(tmp_path: Path, scenario: Path) -> None:
    out = tmp_path / "run"
    res = subprocess.run(PY + ["run", str(scenario), "--out", str(out), "--transport", "zenoh", "--procs", "2",
                               "--speed", "auto", "--wait", "60"], cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    said = [line for line in res.stderr.splitlines() if line.startswith("formation run: --speed auto: ")]
    assert len(said) == 1, res.stderr
    s = json.loads((out / "summary.json").read_text())
    assert said[0] == f"formation run: --speed auto: {s['speed']:g}: {s['speed_auto']}"
    assert 0 < s["speed"] <= 1.0 and s["completed"] and s["stats_from"] == [0, 1, 2, 3]


def test_kill_9_of_a_robot_is_a_fault_and_the_rest_finish(tmp_path: Path, scenario: Path, cluster: Cluster) -> None:
    out = tmp_path / "run"
    world = cluster.world(scenario, out, "--speed", "4", "--wait", "60")
    agents = [cluster.agent(scenario, i, "--speed", "4", "--wait", "60") for i in range(4)]
    # wait until the clock runs (the world says so), then a little more, then kill robot 3
    t_end = time.monotonic() + 60
    while "starting the clock" not in cluster.log("world"):
        assert time.monotonic() < t_end and world.poll() is None, cluster.log("world")
        time.sleep(0.1)
    time.sleep(1.5)
    agents[3].send_signal(signal.SIGKILL)
    assert world.wait(timeout=180) in (0, 1)
    s = json.loads((out / "summary.json").read_text())
    events = [json.loads(line) for line in (out / "trace.jsonl").read_text().splitlines() if '"event"' in line]
    downs = [e for e in events if e["kind"] == "fault" and e.get("fault") == "robot_down"]
    assert [e["robot"] for e in downs] == [3]
    told = {e["robot"] for e in events if e["kind"] == "peer_down" and e["peer"] == 3}
    assert told == {0, 1, 2}                          # the others learnt it through liveliness
    # three robots can fill both formations: they do, and the dead robot holds no role —
    # unless its body blocked a point and the team moved the formation onto it (the body
    # fills that point: agents/robot.py, ``_revise``)
    assert s["completed"], s
    moved = {e["epoch"] for e in events if e["kind"] == "revised"}
    for k, f in enumerate(s["formations"]):
        assert f["assignment"][3] is None or k in moved, (k, f)
        roles = [r for r in f["assignment"] if r is not None]
        assert len(roles) == len(set(roles))
    _verify(out)                                      # (three robots up: three roles wanted)


def test_every_rejection_over_zenoh_is_counted_under_its_reason(tmp_path: Path, scenario: Path,
                                                                 cluster: Cluster) -> None:
    """Garbage, and well-formed broadcasts on another robot's key, from a session outside
    the team: summary.json's ``rejected_reasons`` add up to ``messages.rejected`` over every
    process (the world and each robot's), and the run still completes."""
    out = tmp_path / "run"
    world = cluster.world(scenario, out, "--speed", "4", "--wait", "60")
    for i in range(4):
        cluster.agent(scenario, i, "--speed", "4", "--wait", "60")
    t_end = time.monotonic() + 60
    while "starting the clock" not in cluster.log("world"):
        assert time.monotonic() < t_end and world.poll() is None, cluster.log("world")
        time.sleep(0.1)
    outsider = open_session(ZenohOptions(connect=[cluster.hub], listen=["tcp/127.0.0.1:0"]))
    try:
        time.sleep(1.0)                                   # its routes to the robots
        for i in range(100):
            outsider.put(key("team", "r2r", i % 4), b"\xc1 not msgpack" + bytes([i]))
            # robot (i+1) % 4's broadcast, published on robot i % 4's key
            forged = m.State((i + 1) % 4, "team", 0, 10_000 + i, 0.0, 9.0, 9.0, 0.0, 0.0, 0, None, [], -1,
                             1.0, 0.0, [])
            outsider.put(key("team", "r2r", i % 4), m.encode(forged))
            time.sleep(0.01)
    finally:
        outsider.close()
    assert world.wait(timeout=180) in (0, 1)
    s = json.loads((out / "summary.json").read_text())
    assert s["completed"] and s["collisions"] == 0
    reasons, rejected = s["rejected_reasons"], s["messages"]["rejected"]
    assert sum(reasons.values()) == rejected > 0, (reasons, rejected)
    assert reasons.get("undecodable", 0) > 0 and reasons.get("wrong-sender", 0) > 0, reasons


def test_sigterm_ends_the_world_and_it_still_writes_the_summary(tmp_path: Path, scenario: Path,
                                                                cluster: Cluster) -> None:
    out = tmp_path / "run"
    world = cluster.world(scenario, out, "--wait", "60")
    agents = [cluster.agent(scenario, i, "--wait", "60") for i in range(4)]
    t_end = time.monotonic() + 60
    while "starting the clock" not in cluster.log("world"):
        assert time.monotonic() < t_end and world.poll() is None, cluster.log("world")
        time.sleep(0.1)
    time.sleep(1.0)
    world.send_signal(signal.SIGTERM)
    assert world.wait(timeout=30) == 1
    s = json.loads((out / "summary.json").read_text())
    assert s["completed"] is False and s["interrupted"] is True
    # the robots hear "stop" and leave on their own
    for a in agents:
        assert a.wait(timeout=30) == 0


def test_sigint_ends_an_agent(tmp_path: Path, scenario: Path, cluster: Cluster) -> None:
    agent = cluster.agent(scenario, 0, "--wait", "60")
    t_end = time.monotonic() + 60
    while "waiting for the world" not in cluster.log("agent0"):
        assert time.monotonic() < t_end and agent.poll() is None, cluster.log("agent0")
        time.sleep(0.1)
    agent.send_signal(signal.SIGINT)
    assert agent.wait(timeout=30) == 0


def test_world_without_robots_gives_up_with_a_clear_line(tmp_path: Path, scenario: Path, cluster: Cluster) -> None:
    out = tmp_path / "run"
    world = cluster.world(scenario, out, "--wait", "2")
    assert world.wait(timeout=60) == 1
    last = cluster.log("world").strip().splitlines()[-1]
    assert "did not come up within 2 s" in last and "Traceback" not in cluster.log("world")
    assert json.loads((out / "summary.json").read_text())["completed"] is False


def test_agent_of_several_robots_with_unreachable_world_gives_up(tmp_path: Path, scenario: Path,
                                                                 cluster: Cluster) -> None:
    agent = cluster.start("agents", ["agent", str(scenario), "--ids", "0,2-3", "--connect", cluster.hub,
                                     "--listen", "tcp/127.0.0.1:0", "--wait", "2"])
    assert agent.wait(timeout=60) == 1
    log = cluster.log("agents")
    assert "formation agent 0,2-3: no world within 2 s" in log and "Traceback" not in log


def test_agent_with_unreachable_world_gives_up(tmp_path: Path, scenario: Path, cluster: Cluster) -> None:
    agent = cluster.agent(scenario, 1, "--wait", "2")
    assert agent.wait(timeout=60) == 1
    log = cluster.log("agent1")
    assert "no world within 2 s" in log and "Traceback" not in log


def test_world_refuses_robots_at_another_speed(tmp_path: Path, scenario: Path, cluster: Cluster) -> None:
    world = cluster.world(scenario, tmp_path / "run", "--speed", "2", "--wait", "60")
    cluster.agent(scenario, 0, "--speed", "3", "--wait", "60")
    assert world.wait(timeout=60) == 2
    assert "runs at --speed 3" in cluster.log("world")


def test_bad_process_flags_are_one_line(tmp_path: Path, scenario: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    from formation.tools.cli.main import main

    for argv in (["agent", str(scenario), "--id", "9", "--connect", "tcp/127.0.0.1:1"],
                 ["agent", str(scenario), "--ids", "0-4", "--connect", "tcp/127.0.0.1:1"],
                 ["agent", str(scenario), "--ids", "", "--connect", "tcp/127.0.0.1:1"],
                 ["agent", str(scenario), "--ids", "0,x", "--connect", "tcp/127.0.0.1:1"],
                 ["agent", str(scenario), "--ids", "3-1", "--connect", "tcp/127.0.0.1:1"],
                 ["agent", str(scenario), "--ids", "1", "--id", "1", "--connect", "tcp/127.0.0.1:1"],
                 ["run", str(scenario), "--out", str(tmp_path / "o"), "--transport", "zenoh", "--procs", "5"],
                 ["run", str(scenario), "--out", str(tmp_path / "o"), "--procs", "2"],
                 ["world", str(scenario), "--out", str(tmp_path / "o"), "--config", str(tmp_path / "none.json5")],
                 ["world", str(scenario), "--out", str(tmp_path / "o"), "--speed", "0"],
                 ["agent", str(scenario), "--id", "1", "--connect", "nonsense-endpoint", "--wait", "1"]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "Traceback" not in err[0], (argv, err)


def test_crash_and_restart_of_a_real_process(tmp_path: Path) -> None:
    """[[faults]] over zenoh: the launcher SIGKILLs robot 3's process and starts a new one."""
    sc = tmp_path / "restart.toml"
    sc.write_text(SMALL.format(duration=160.0) + """
[[formations]]
name = "line"
points = [[0.0, 0.0], [0.3, 0.0], [0.6, 0.0]]
[[faults]]
at = 6.0
kind = "crash"
robot = 3
[[faults]]
at = 20.0
kind = "restart"
robot = 3
""")
    out = tmp_path / "run"
    res = subprocess.run(PY + ["run", str(sc), "--out", str(out), "--transport", "zenoh", "--speed", "4",
                               "--wait", "60"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    log = (out / "processes.log").read_text() if (out / "processes.log").exists() else ""
    assert res.returncode == 0, res.stdout + res.stderr + log
    s = json.loads((out / "summary.json").read_text())
    events = [json.loads(line) for line in (out / "trace.jsonl").read_text().splitlines() if '"event"' in line]
    faults = [(e["robot"], e["fault"]) for e in events if e["kind"] == "fault"]
    assert faults == [(3, "robot_down"), (3, "robot_up")]
    up = next(e["t"] for e in events if e["kind"] == "fault" and e["fault"] == "robot_up")
    # the new process took part in formations after it came back, and no role was held twice
    assert any(e["robot"] == 3 and e["kind"] == "role" and e["t"] > up for e in events)
    for f in s["formations"]:
        roles = [r for r in f["assignment"] if r is not None]
        assert len(roles) == len(set(roles))
    assert s["completed"]


def _events(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "trace.jsonl").read_text().splitlines() if '"event"' in line]


@contextlib.contextmanager
def _reports(hub: str, robot: int) -> Iterator[Callable[[str], m.Report]]:
    """Listen to a robot's reports to the world, from a session of this process (joined
    to the run's mesh through the world's endpoint); ``wait(kind)``: the first report of
    that kind, within a bound.  Undeclared and closed on the way out (a subscriber left
    declared keeps a process from exiting)."""
    session = open_session(ZenohOptions(connect=[hub], listen=["tcp/127.0.0.1:0"]))
    sub = session.declare_subscriber(f"formation/team/report/{robot}")

    def wait(kind: str, bound: float = 120.0) -> m.Report:
        t_end = time.monotonic() + bound
        while time.monotonic() < t_end:
            sample = sub.try_recv()
            if sample is None:
                time.sleep(0.005)
                continue
            msg = m.decode(sample.payload.to_bytes())
            if isinstance(msg, m.Report) and msg.kind == kind:
                return msg
        raise AssertionError(f"robot {robot} did not report {kind!r} within {bound} s")
    try:
        yield wait
    finally:
        sub.undeclare()
        session.close()


def test_a_stopped_agent_process_is_kept_clear_of_and_rejoins_without_harm(tmp_path: Path,
                                                                          cluster: Cluster) -> None:
    """Robot 3's process is stopped (SIGSTOP) as robot 3 takes its role in the triangle and
    drives off, for 3 s of wall time — 12 s of the run's clock at --speed 4, three times the
    board's stale window —, then continued (SIGCONT).  Stopped, it sends nothing: the world stops its
    robot (command timeout) and the others keep clear of its body (proximity sensing; after
    4 s of silence they take it for dead, its body where it was last heard).  Continued
    with a view 12 s old, it finds its loop ran late, stands still and listens before its
    logic decides again (agents/freshness.py): it takes nobody for dead, and whoever took
    it for dead takes it back on hearing it.  Nobody touches anybody, no role is held
    twice, and the run completes."""
    sc = tmp_path / "small.toml"
    sc.write_text(SMALL.format(duration=300.0))         # room for a slow, loaded machine
    out = tmp_path / "run"
    world = cluster.world(sc, out, "--speed", "4", "--wait", "60")
    with _reports(cluster.hub, 3) as wait:
        agents = [cluster.agent(sc, i, "--speed", "4", "--wait", "60") for i in range(4)]
        wait("role")
    agents[3].send_signal(signal.SIGSTOP)
    try:
        time.sleep(3.0)
    finally:
        agents[3].send_signal(signal.SIGCONT)
    assert world.wait(timeout=240) == 0, cluster.log("world")
    s = json.loads((out / "summary.json").read_text())
    assert s["completed"] and s["collisions"] == 0, s
    assert s["faults"] == 0                           # a stopped process is not a dead one (its token stays)
    events = _events(out)
    # continued, it knew it had been away: a loop late by more than the stale window
    stall = max((e for e in events if e["robot"] == 3 and e["kind"] == "late_loop"), key=lambda e: e["late"])
    assert stall["late"] > 4.0, stall
    back = stall["t"]
    # its robot stood where the world stopped it while its process was stopped
    frames = [json.loads(line) for line in (out / "trace.jsonl").read_text().splitlines() if '"frame"' in line]
    held = [f["poses"][3][:2] for f in frames if back - stall["late"] + 0.6 < f["t"] < back - 0.05]
    # (within a centimetre: driving on, it would have gone metres; a loaded machine may run
    # the continued process's first command, on its old pose, before its loop notices the stall)
    assert held and max(math.hypot(x - held[0][0], y - held[0][1]) for x, y in held) < 0.01, held
    # ... and the others kept clear of it
    nearest = min(math.dist(f["poses"][3][:2], f["poses"][j][:2]) for f in frames for j in range(3)
                  if back - stall["late"] <= f["t"] <= back)
    assert nearest > 0.12, nearest                    # a diameter
    # with its stale view it took nobody for dead (until the run's end, when the processes
    # leave); who took it for dead took it back
    end = s["formations"][-1]["completed_at"]
    assert not [e for e in events if e["robot"] == 3 and e["kind"] == "peer_down" and e["t"] < end]
    downs = {e["robot"] for e in events if e["kind"] == "peer_down" and e["peer"] == 3}
    ups = {e["robot"] for e in events if e["kind"] == "peer_up" and e["peer"] == 3 and e["t"] >= back}
    if back + 2.0 < end:
        # (three robots can finish without it: on a loaded machine they may, before it is
        # back and has listened, and then there is nobody left to take it back)
        assert downs <= ups, (downs, ups)
        assert any(e["robot"] == 3 and e["kind"] == "resumed" and e["t"] > back for e in events)
    _verify(out)                                      # every role held once, every formation complete


def test_a_world_too_slow_for_its_speed_says_so_once(tmp_path: Path, cluster: Cluster) -> None:
    """At --speed 400 a millisecond of wall time is 0.4 s of the run's clock: the world
    cannot wake on time.  It records the lag (trace, summary.json) and says what to do,
    once, on stderr."""
    out = tmp_path / "run"
    sc = tmp_path / "short.toml"
    sc.write_text(SMALL.format(duration=40.0))
    world = cluster.world(sc, out, "--speed", "400", "--wait", "60")
    for i in range(4):
        cluster.agent(sc, i, "--speed", "400", "--wait", "60")
    assert world.wait(timeout=120) in (0, 1), cluster.log("world")
    lines = [line for line in cluster.log("world").splitlines() if "falling behind the clock" in line]
    assert len(lines) == 1 and "lower --speed, or spread the robots over more processes or machines" in lines[0]
    s = json.loads((out / "summary.json").read_text())
    o = s["overload"]
    assert o["events"] >= 1 and o["max_lag_s"] > o["lag_threshold_s"] == 0.1 and o["time_behind_s"] > 0
    kinds = [e["kind"] for e in _events(out) if e["robot"] is None and e["kind"].startswith("overload")]
    assert kinds and kinds[0] == "overload" and kinds.count("overload") == o["events"]


KEY = bytes(range(32))
REPLAYS = 10_000


def test_replays_of_a_recorded_keyed_run_are_every_one_refused(tmp_path: Path, cluster: Cluster) -> None:
    """A session outside the team records the radio of a keyed run for two seconds, then
    sends 10,000 of the recorded payloads again, each on its own key.  The radio range
    covers the team all run long, so each robot process subscribes to the three other
    robots' keys (transport/hosted.py) and each replay on ``r2r/<s>`` reaches exactly the
    three processes that are not s's: every one of the 3 x 10,000 is refused as a replay
    (transport/auth.py) — there is no other rejection — and the run completes and verifies."""
    import zenoh

    scenario = tmp_path / "small.toml"
    scenario.write_text(SMALL.format(duration=120.0) + "[radio]\nrange = 50.0\n")
    key_file = tmp_path / "team.key"
    key_file.write_text(KEY.hex())
    keyed = ("--speed", "4", "--wait", "60", "--key-file", str(key_file))
    out = tmp_path / "run"
    world = cluster.world(scenario, out, *keyed)
    for i in range(4):
        cluster.agent(scenario, i, *keyed)
    t_end = time.monotonic() + 60
    while "starting the clock" not in cluster.log("world"):
        assert time.monotonic() < t_end and world.poll() is None, cluster.log("world")
        time.sleep(0.1)
    recorded: list[tuple[str, bytes]] = []
    outsider = open_session(ZenohOptions(connect=[cluster.hub], listen=["tcp/127.0.0.1:0"]))
    try:
        sub = outsider.declare_subscriber("formation/team/**",
                                          lambda s: recorded.append((str(s.key_expr), s.payload.to_bytes())))
        time.sleep(2.0)
        sub.undeclare()
        radio = [(k, p) for k, p in list(recorded) if k.startswith("formation/team/r2r/")]
        assert {k for k, _ in radio} == {key("team", "r2r", i) for i in range(4)}, {k for k, _ in recorded}
        assert world.poll() is None, "the run ended before the replays"
        for i in range(REPLAYS):
            k, p = radio[i % len(radio)]
            outsider.put(k, p, congestion_control=zenoh.CongestionControl.BLOCK)   # none dropped here
        time.sleep(2.0)                                   # handled before the run ends
        assert world.poll() is None, "the run ended before every replay was handled"
    finally:
        outsider.close()
    assert world.wait(timeout=180) == 0, cluster.log("world")
    s = json.loads((out / "summary.json").read_text())
    assert s["completed"] and s["collisions"] == 0 and s["stats_from"] == [0, 1, 2, 3]
    assert s["rejected_reasons"] == {"replay": 3 * REPLAYS}, s["rejected_reasons"]
    assert s["messages"]["rejected"] == 3 * REPLAYS
    _verify(out)


def test_a_forged_liveliness_token_makes_no_fault(tmp_path: Path, scenario: Path, cluster: Cluster) -> None:
    """An outside session declares liveliness tokens on the robots' keys: for robot 3 after
    it was killed (a forged "up"), and for live robot 1, declared and dropped again and
    again (a forged "gone").  Tokens carry no key, so they are hints: the world's only
    ``fault`` is robot 3's real death, nobody takes robot 1 for gone, nobody takes dead
    robot 3 back, and the run completes and verifies."""
    out = tmp_path / "run"
    world = cluster.world(scenario, out, "--speed", "2", "--wait", "60")
    agents = [cluster.agent(scenario, i, "--speed", "2", "--wait", "60") for i in range(4)]
    t_end = time.monotonic() + 60
    while "starting the clock" not in cluster.log("world"):
        assert time.monotonic() < t_end and world.poll() is None, cluster.log("world")
        time.sleep(0.1)
    outsider = open_session(ZenohOptions(connect=[cluster.hub], listen=["tcp/127.0.0.1:0"]))
    tokens = []
    try:
        time.sleep(1.0)
        agents[3].send_signal(signal.SIGKILL)
        time.sleep(2.0)
        tokens.append(outsider.liveliness().declare_token(key("team", "alive", 3)))
        for _ in range(5):
            t = outsider.liveliness().declare_token(key("team", "alive", 1))
            time.sleep(0.2)
            t.undeclare()
            time.sleep(0.2)
        assert world.wait(timeout=180) in (0, 1)
    finally:
        for t in tokens:
            t.undeclare()
        outsider.close()
    s = json.loads((out / "summary.json").read_text())
    events = [json.loads(line) for line in (out / "trace.jsonl").read_text().splitlines() if '"event"' in line]
    faults = [(e["robot"], e["fault"]) for e in events if e["kind"] == "fault"]
    assert faults == [(3, "robot_down")], faults
    assert not [e for e in events if e["kind"] == "peer_down" and e["peer"] == 1]
    assert not [e for e in events if e["kind"] == "peer_up" and e["peer"] == 3]
    assert s["completed"], s
    _verify(out)
def test_a_scenario_stall_stops_and_continues_the_robots_process(tmp_path: Path) -> None:
    """A ``[[faults]]`` stall over Zenoh: ``formation run`` stops robot 3's agent process
    (SIGSTOP) at 8 s of the run's clock and continues it (SIGCONT) at 20 s — 3 s of wall
    time at --speed 4, three times the board's stale window.  The world records the robot
    silent (its command timed out) and heard again; continued with its old incarnation,
    a backlog and overdue timers, the robot finds its loop late and listens before it
    decides.  No role is held twice, nobody touches anybody, the run completes and
    verifies, and every process the launcher started is gone at the end."""
    sc = tmp_path / "stall.toml"
    sc.write_text(SMALL.format(duration=300.0)
                  + '[[faults]]\nat = 8.0\nuntil = 20.0\nkind = "stall"\nrobot = 3\n')
    out = tmp_path / "run"
    res = subprocess.run(PY + ["run", str(sc), "--out", str(out), "--transport", "zenoh", "--procs", "2",
                               "--speed", "4", "--wait", "60"], cwd=ROOT, capture_output=True, text=True,
                         timeout=400)
    log = (out / "processes.log").read_text() if (out / "processes.log").exists() else ""
    assert res.returncode == 0, res.stdout + res.stderr + log
    # robot 3 had a process of its own (a stall stops a whole process): two processes, {3} one
    agents = sorted(line.split(":")[0].removeprefix("formation agent ") for line in log.splitlines()
                    if "up, waiting for the world" in line)
    assert sorted(agents) == ["0-2", "3"], agents
    s = json.loads((out / "summary.json").read_text())
    assert s["completed"] and s["collisions"] == 0 and s["faults"] == 0, s
    events = _events(out)
    silent = [e for e in events if e["robot"] == 3 and e["kind"] == "silent"]
    heard = [e for e in events if e["robot"] == 3 and e["kind"] == "heard"]
    assert silent and heard and silent[0]["since"] < heard[0]["t"], (silent, heard)
    stall = max((e for e in events if e["robot"] == 3 and e["kind"] == "late_loop"), key=lambda e: e["late"])
    assert stall["late"] > 4.0, stall
    for f in s["formations"]:
        roles = [r for r in f["assignment"] if r is not None]
        assert len(roles) == len(set(roles)), f
    _verify(out)
    ps = subprocess.run(["ps", "-eo", "pid,args"], capture_output=True, text=True).stdout
    assert str(sc) not in ps, ps
