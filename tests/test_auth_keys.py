"""Loading a team key (transport/auth.py, load_team_key): from a file or the environment,
and a bad one refused in one clear line."""

from __future__ import annotations

from pathlib import Path

import pytest

from formation.transport.auth import ENV_KEY, ENV_KEY_FILE, TeamKeyError, load_team_key

KEY = bytes(range(32))


@pytest.fixture(autouse=True)
def no_env_key(monkeypatch: pytest.MonkeyPatch) -> None:
    """Tests choose their key explicitly: a key in the developer's shell must not leak in."""
    monkeypatch.delenv(ENV_KEY, raising=False)
    monkeypatch.delenv(ENV_KEY_FILE, raising=False)


def test_key_from_a_file(tmp_path: Path) -> None:
    hexfile = tmp_path / "hex.key"
    hexfile.write_text(KEY.hex() + "\n")                       # `openssl rand -hex 32 > team.key`
    assert load_team_key(str(hexfile)) == KEY
    text = tmp_path / "text.key"
    text.write_text("  correct horse battery staple\n")
    assert load_team_key(str(text)) == b"correct horse battery staple"
    binary = tmp_path / "bin.key"
    binary.write_bytes(b"\xff\xfe" + bytes(30) + b"\n")        # not text: used byte for byte
    assert load_team_key(str(binary)) == b"\xff\xfe" + bytes(30) + b"\n"


def test_key_from_the_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert load_team_key(None) is None
    monkeypatch.setenv(ENV_KEY, KEY.hex().upper())
    assert load_team_key(None) == KEY
    monkeypatch.setenv(ENV_KEY, "a passphrase that is long enough")
    assert load_team_key(None) == b"a passphrase that is long enough"
    f = tmp_path / "team.key"
    f.write_text(KEY.hex())
    assert load_team_key(str(f)) == KEY                       # --key-file wins over the environment
    monkeypatch.setenv(ENV_KEY_FILE, str(f))
    with pytest.raises(TeamKeyError, match="both"):
        load_team_key(None)
    monkeypatch.delenv(ENV_KEY)
    assert load_team_key(None) == KEY


@pytest.mark.parametrize("content, match", [
    (None, "no such file"),
    (b"", "empty"),
    (b"\n  \n", "empty"),
    (b"00112233", "4 bytes, at least 16"),
    (b"short text", "10 bytes, at least 16"),
])
def test_bad_keys_are_one_clear_line(tmp_path: Path, content: bytes | None, match: str) -> None:
    f = tmp_path / "team.key"
    if content is not None:
        f.write_bytes(content)
    with pytest.raises(TeamKeyError, match=match) as exc:
        load_team_key(str(f))
    assert "\n" not in str(exc.value) and str(f) in str(exc.value)


def test_bad_key_in_the_environment(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv(ENV_KEY, "")
    with pytest.raises(TeamKeyError, match=f"\\${ENV_KEY} is empty"):
        load_team_key(None)
    monkeypatch.delenv(ENV_KEY)
    monkeypatch.setenv(ENV_KEY_FILE, str(tmp_path / "missing.key"))
    with pytest.raises(TeamKeyError, match="no such file"):
        load_team_key(None)
