"""A multi-process run across separate network hosts: Linux network namespaces.

One namespace holds the world and a Linux bridge (10.213.7.1/24); each robot gets its own
namespace joined to the bridge by a veth pair (10.213.7.(10+i)/24).  The test range exists
only inside these namespaces and none of them has a route anywhere else, so nothing the
run sends can leave them.  The world listens on tcp/10.213.7.1:7447; every agent connects
to it and listens on its own address, so the robots mesh with each other through gossip
and talk robot to robot across the bridge, as they would on a WLAN.

Needs root and iproute2 (``ip netns``); skipped otherwise.  The namespaces are named
after the pid plus a random tag, so parallel or aborted runs never collide, and are
always deleted on the way out (after every child process is killed).
"""

from __future__ import annotations

import os
import re
import secrets
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from formation.tools.cli.verify import text
from formation.tools.view.verify import verify

ROOT = Path(__file__).resolve().parents[1]
NET = "10.213.7"                  # private test range, only inside the namespaces below
PORT = 7447
PREFIX = "fmtest"                 # namespace names: fmtest-<pid>-<tag>-<role>
N_ROBOTS = 3
SPEED = 4.0
WAIT = 60.0                       # --wait of every process (s)
TIMEOUT = 120.0                   # wall-clock bound on the whole run (s)

SCENARIO = f"""\
# three robots close together; a triangle of side 0.4 m, then a line
name = "netns-tiny"
seed = 7
duration = 120.0

[robots]
count = {N_ROBOTS}
start = [[0.0, 0.0, 0.0], [0.3, 0.0, 1.5], [0.15, 0.3, 3.0]]

[radio]
range = 1.2

[[formations]]
name = "triangle"
points = [[0.0, 0.0], [0.4, 0.0], [0.2, 0.3464]]

[[formations]]
name = "line"
points = [[0.0, 0.0], [0.4, 0.0], [0.8, 0.0]]
"""


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    res = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20)
    if check and res.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)} failed ({res.returncode}): {res.stderr.strip()}")
    return res


def _namespaces() -> set[str]:
    res = _ip("netns", "list", check=False)
    return {line.split()[0] for line in res.stdout.splitlines() if line.strip()}


def _delete(names: list[str]) -> None:
    for ns in names:
        _ip("netns", "del", ns, check=False)     # also removes the veths and the bridge in it


def _reap_stale() -> None:
    """Namespaces left by an earlier test process that was killed before its teardown."""
    for ns in _namespaces():
        m = re.fullmatch(rf"{PREFIX}-(\d+)-[0-9a-f]+-\w+", ns)
        if m is None or int(m.group(1)) == os.getpid():
            continue
        try:
            os.kill(int(m.group(1)), 0)
        except ProcessLookupError:
            _delete([ns])
        except PermissionError:
            pass


def _skip_unless_netns(tag: str) -> None:
    """Skip unless we may create a namespace with a veth pair and a bridge in it."""
    if not sys.platform.startswith("linux"):
        pytest.skip("network namespaces are Linux only")
    if os.geteuid() != 0:
        pytest.skip("creating network namespaces needs root")
    if shutil.which("ip") is None:
        pytest.skip("iproute2 `ip` not found")
    probe = f"{PREFIX}-{os.getpid()}-{tag}-probe"
    try:
        _ip("netns", "add", probe)
        _ip("-n", probe, "link", "add", "pa", "type", "veth", "peer", "name", "pb")
        _ip("-n", probe, "link", "add", "pbr", "type", "bridge")
    except (RuntimeError, OSError, subprocess.TimeoutExpired) as exc:
        pytest.skip(f"cannot create network namespaces with veth and bridge: {exc}")
    finally:
        _delete([probe])


class Hosts:
    """The world's namespace and one per robot, wired to one bridge."""

    def __init__(self, tag: str, n: int) -> None:
        base = f"{PREFIX}-{os.getpid()}-{tag}"
        self.world = f"{base}-w"
        self.robots = [f"{base}-r{i}" for i in range(n)]
        self.created: list[str] = []

    @property
    def all(self) -> list[str]:
        return [self.world, *self.robots]

    def build(self) -> None:
        for ns in self.all:
            _ip("netns", "add", ns)
            self.created.append(ns)
            _ip("-n", ns, "link", "set", "lo", "up")
        w = self.world
        _ip("-n", w, "link", "add", "br0", "type", "bridge")
        _ip("-n", w, "addr", "add", f"{NET}.1/24", "dev", "br0")
        _ip("-n", w, "link", "set", "br0", "up")
        for i, ns in enumerate(self.robots):
            # created inside the world's namespace, the peer end moved straight into the
            # robot's: nothing is ever created in (or visible from) the host's namespace
            _ip("-n", w, "link", "add", f"vr{i}", "type", "veth", "peer", "name", "eth0", "netns", ns)
            _ip("-n", w, "link", "set", f"vr{i}", "master", "br0")
            _ip("-n", w, "link", "set", f"vr{i}", "up")
            _ip("-n", ns, "addr", "add", f"{NET}.{10 + i}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")

    def teardown(self) -> None:
        _delete(self.created)
        self.created.clear()


class Children:
    """Every process the test started; all of them are ended on close()."""

    def __init__(self, logdir: Path) -> None:
        self.logdir = logdir
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.logs: list = []
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self.env = env

    def start(self, name: str, ns: str, args: list[str]) -> subprocess.Popen[bytes]:
        log = open(self.logdir / f"{name}.log", "wb")
        self.logs.append(log)
        # `ip netns exec` execs the command, so the Popen pid is the python process itself
        p = subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, "-m", "formation.tools.cli", *args],
                             cwd=ROOT, env=self.env, stdout=log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL)
        self.procs[name] = p
        return p

    def log(self, name: str, tail: int = 3000) -> str:
        path = self.logdir / f"{name}.log"
        return path.read_text(errors="replace")[-tail:] if path.is_file() else ""

    def logs_text(self) -> str:
        return "\n".join(f"--- {name} (exit {p.poll()}):\n{self.log(name)}" for name, p in self.procs.items())

    def close(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.terminate()
        t_end = time.monotonic() + 5.0
        for p in self.procs.values():
            try:
                p.wait(timeout=max(0.1, t_end - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                try:
                    p.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    pass
        for log in self.logs:
            log.close()


@pytest.fixture
def hosts() -> Iterator[Hosts]:
    tag = secrets.token_hex(3)
    _skip_unless_netns(tag)
    _reap_stale()
    h = Hosts(tag, N_ROBOTS)
    try:
        h.build()
        yield h
    finally:
        h.teardown()


@pytest.fixture
def children(tmp_path: Path, hosts: Hosts) -> Iterator[Children]:
    c = Children(tmp_path)
    try:
        yield c
    finally:
        c.close()          # before `hosts` is torn down (it depends on it): no child outlives its namespace


def test_run_across_network_namespaces(tmp_path: Path, hosts: Hosts, children: Children) -> None:
    scenario = tmp_path / "netns.toml"
    scenario.write_text(SCENARIO)
    out = tmp_path / "run"
    common = ["--speed", str(SPEED), "--wait", str(WAIT)]
    hub = f"tcp/{NET}.1:{PORT}"

    t0 = time.monotonic()
    world = children.start("world", hosts.world, ["world", str(scenario), "--listen", hub, "--out", str(out)] + common)
    for i, ns in enumerate(hosts.robots):
        children.start(f"agent{i}", ns, ["agent", str(scenario), "--id", str(i), "--connect", hub,
                                         "--listen", f"tcp/{NET}.{10 + i}:{PORT}"] + common)
    try:
        code = world.wait(timeout=TIMEOUT)
    except subprocess.TimeoutExpired:
        pytest.fail(f"the world did not finish within {TIMEOUT:g} s\n{children.logs_text()}")
    wall = time.monotonic() - t0
    assert code == 0, f"world exited {code}\n{children.logs_text()}"
    assert f"all {N_ROBOTS} robots up" in children.log("world"), children.logs_text()

    # the agents end by themselves once the world has stopped them
    for i in range(N_ROBOTS):
        p = children.procs[f"agent{i}"]
        try:
            rc = p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            pytest.fail(f"agent {i} did not exit after the run\n{children.logs_text()}")
        assert rc == 0, f"agent {i} exited {rc}\n{children.logs_text()}"

    assert (out / "summary.json").is_file() and (out / "trace.jsonl").is_file()
    print(f"netns run: {wall:.1f} s wall")
    report = verify(out)
    assert report.ok, "\n".join(text(report))
