"""Processes of a multi-process run, started by a test and killed at its teardown."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from formation.tools.launch.spawn import free_port

ROOT = Path(__file__).resolve().parents[1]
PY = [sys.executable, "-m", "formation.tools.cli"]

# four robots, two formations: the live runs' scenario ({duration}: s of sim time allowed)
SMALL = """
name = "small"
seed = 1
duration = {duration}
[robots]
count = 4
start = [[0.0, 0.0, 0.0], [0.5, 0.1, 1.0], [0.2, 0.6, 2.0], [0.7, 0.5, -1.0]]
[sensing]
position_noise = 0.002
[[formations]]
name = "triangle"
points = [[0.0, 0.0], [0.4, 0.0], [0.2, 0.35]]
[[formations]]
name = "pair"
points = [[0.0, 0.0], [0.35, 0.0]]
"""


class Cluster:
    """World + agents as child processes; every one is killed at teardown."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs: dict[str, subprocess.Popen] = {}
        self.hub = f"tcp/127.0.0.1:{free_port()}"

    def start(self, name: str, argv: list[str]) -> subprocess.Popen:
        log = open(self.tmp / f"{name}.log", "w")
        p = subprocess.Popen(PY + argv, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                             env={**os.environ, "PYTHONUNBUFFERED": "1"})
        log.close()
        self.procs[name] = p
        return p

    def world(self, scenario: Path, out: Path, *extra: str) -> subprocess.Popen:
        return self.start("world", ["world", str(scenario), "--listen", self.hub, "--out", str(out), *extra])

    def agent(self, scenario: Path, i: int, *extra: str) -> subprocess.Popen:
        return self.start(f"agent{i}", ["agent", str(scenario), "--id", str(i), "--connect", self.hub,
                                        "--listen", "tcp/127.0.0.1:0", *extra])

    def log(self, name: str) -> str:
        return (self.tmp / f"{name}.log").read_text()

    def stop(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.kill()
            p.wait(timeout=10)
