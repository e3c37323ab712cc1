"""Suite-wide isolation (a developer's shell settings must not change what a test sees), and
the ``cluster`` of processes a multi-process test starts (tests/cluster.py)."""

from __future__ import annotations

from pathlib import Path

import pytest
from cluster import Cluster


@pytest.fixture(autouse=True)
def _no_team_key_from_the_shell(monkeypatch: pytest.MonkeyPatch) -> None:
    # formation.tools.launch.run reads the team key from the environment when none is given (transport/auth.py)
    monkeypatch.delenv("FORMATION_TEAM_KEY", raising=False)
    monkeypatch.delenv("FORMATION_TEAM_KEY_FILE", raising=False)


@pytest.fixture
def cluster(tmp_path: Path):
    c = Cluster(tmp_path)     # (tests/cluster.py: processes killed at teardown)
    try:
        yield c
    finally:
        c.stop()
