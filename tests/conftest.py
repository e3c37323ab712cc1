"""Suite-wide isolation: a developer's shell settings must not change what a test sees."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _no_team_key_from_the_shell(monkeypatch: pytest.MonkeyPatch) -> None:
    # formation.tools.launch.run reads the team key from the environment when none is given (transport/auth.py)
    monkeypatch.delenv("FORMATION_TEAM_KEY", raising=False)
    monkeypatch.delenv("FORMATION_TEAM_KEY_FILE", raising=False)
