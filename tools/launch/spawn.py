"""The launcher behind ``formation run --transport zenoh [--procs K]``: the world and the
agent processes of tools/launch/deploy.py started on this host over Zenoh on loopback,
the scenario's crashes, restarts and stalls done to real processes, and every child
ended on the way out, whatever happens.
"""

from __future__ import annotations

import os
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from formation.tools.launch.ids import ids_text
from formation.tools.launch.run import fault_schedule


def _ephemeral_low() -> int:
    """The lowest port the kernel hands out as a connection's source port (Linux)."""
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def free_port() -> int:
    """A loopback TCP port free now, for a process about to listen on it.  Taken below the
    ephemeral range: a port from bind(0) is one the kernel may give the very next outgoing
    connection as its source port (another robot connecting, say) before the listener
    binds it — "address already in use"."""
    low = _ephemeral_low()
    rng = random.SystemRandom()
    for _ in range(200):
        port = rng.randrange(max(1024, low // 2), low) if low > 2048 else 0
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return int(s.getsockname()[1])
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


WORLD_GRACE = 15.0      # s a terminated world may take to collect the robots' counters and write its files


def _end(procs: list[subprocess.Popen], grace: float) -> None:
    """SIGTERM to each process still running, SIGKILL to those not gone ``grace`` s later."""
    for c in procs:
        if c.poll() is None:
            c.terminate()
    t_end = time.monotonic() + grace
    for c in procs:
        try:
            c.wait(timeout=max(0.1, t_end - time.monotonic()))
        except subprocess.TimeoutExpired:
            c.kill()
            c.wait()


def _term_as_interrupt():
    """SIGTERM raises KeyboardInterrupt (as Ctrl-C does), so that the launcher still ends
    its children; returns what puts the previous handler back."""
    def interrupt(signum, frame):
        raise KeyboardInterrupt

    try:
        old = signal.signal(signal.SIGTERM, interrupt)
    except ValueError:                  # not the main thread: leave signals alone
        return lambda: None
    return lambda: signal.signal(signal.SIGTERM, old if old is not None else signal.SIG_DFL)


def spawn_run(scenario: Path, out: Path, seed: int | None, speed: float, wait: float = 60.0,
              extra_world: list[str] | None = None, quiet: bool = True, key_file: str | None = None,
              groups: list[list[int]] | None = None, ros2: bool = False) -> int:
    """World + agent processes on this host, over zenoh on loopback; returns the world's
    exit code.  ``groups``: the robots of each agent process (``ids.process_groups``;
    default one process per robot).  ``ros2``: the robot emulator (``formation
    ros2-sim``, on a port of its own as the robots' router), the recorder for the world
    and the agents with the ROS 2 adapter.  Every child is killed on the way out,
    whatever happens.  ``key_file`` is handed to every child (a key from the environment
    is inherited)."""
    from formation.scenarios.load import load

    sc = load(scenario)
    if groups is None:
        groups = [[i] for i in range(sc.robots.count)]
    port = free_port()
    hub = f"tcp/127.0.0.1:{port}"
    py = [sys.executable, "-m", "formation.tools.cli"]
    common = ["--speed", str(speed), "--wait", str(wait)]
    if key_file is not None:
        common += ["--key-file", str(Path(key_file).resolve())]
    seed_args = ["--seed", str(seed)] if seed is not None else []
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    children: list[subprocess.Popen] = []
    out.mkdir(parents=True, exist_ok=True)
    logs = open(out / "processes.log", "w")
    world_log_path = out / "world.log"
    world_log = open(world_log_path, "w")

    ros_hub = f"tcp/127.0.0.1:{free_port()}" if ros2 else None
    ros_args = ["--ros2", "--ros2-router", ros_hub] if ros_hub else []

    def agent(group: list[int]) -> subprocess.Popen:
        p = subprocess.Popen(py + ["agent", str(scenario), "--ids", ids_text(group), "--connect", hub,
                                   "--listen", "tcp/127.0.0.1:0"] + common + ros_args
                             + (seed_args if ros2 else []),
                             env=env, stdout=logs, stderr=subprocess.STDOUT)
        children.append(p)
        return p

    restore_term = _term_as_interrupt()
    try:
        world = subprocess.Popen(py + ["record" if ros2 else "world", str(scenario), "--listen", hub,
                                       "--out", str(out)] + common + ros_args + seed_args + (extra_world or []),
                                 env=env, stdout=world_log, stderr=subprocess.STDOUT)
        children.append(world)
        if ros_hub is not None:
            children.append(subprocess.Popen(py + ["ros2-sim", str(scenario), "--listen", ros_hub,
                                                   "--speed", str(speed)] + seed_args,
                                             env=env, stdout=logs, stderr=subprocess.STDOUT))
        agents = [agent(g) for g in groups]
        process_of = {i: j for j, g in enumerate(groups) for i in g}
        schedule = fault_schedule(sc)
        if schedule:
            # crashes kill a real process (SIGKILL), restarts start a new one, a stall stops
            # one (SIGSTOP) and continues it (SIGCONT); times are the world's clock, which
            # starts when the world says so
            while "starting the clock" not in world_log_path.read_text():
                if world.poll() is not None:
                    return world.wait()
                time.sleep(0.05)
            t0 = time.monotonic()
            for at, kind, robot in schedule:
                while time.monotonic() < t0 + at / speed:
                    if world.poll() is not None:
                        return world.wait()
                    time.sleep(0.02)
                j = process_of[robot]               # (a process of its own: ids.spread)
                if kind == "crash":
                    agents[j].kill()
                    agents[j].wait()
                elif kind == "restart":
                    agents[j] = agent(groups[j])
                elif agents[j].poll() is None:
                    agents[j].send_signal(signal.SIGSTOP if kind == "stall" else signal.SIGCONT)
        return world.wait()
    finally:
        for c in children[1:]:               # a process stopped by a stall must hear its SIGTERM
            if c.poll() is None:
                c.send_signal(signal.SIGCONT)
        # the world first: stopped, it tells the robots and waits for their counters, then
        # writes summary.json; then whatever is left
        if children and children[0].poll() is None:
            _end(children[:1], WORLD_GRACE)
        _end(children, 3.0)
        restore_term()
        logs.close()
        world_log.close()
        if world_log_path.exists():           # keep one log of everything, world first
            text = world_log_path.read_text()
            with open(out / "processes.log", "r+") as f:
                rest = f.read()
                f.seek(0)
                f.write(text + rest)
