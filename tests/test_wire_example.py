"""docs/examples/listen.py, the listener that imports nothing of the project: its tables are
docs/wire.md's, it decodes what msgspec encodes and opens what AuthBus seals, and on a live
Zenoh run on loopback it decodes a message of every kind, none failing."""

from __future__ import annotations

import ast
import importlib.util
import os
import re
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from types import SimpleNamespace

import msgspec
import pytest
from test_wire_doc import DOC, tree

from formation.tools.launch.spawn import free_port
from formation.tools.view import wiredoc
from formation.transport import messages as m
from formation.transport.auth import AuthBus, load_team_key
from formation.transport.bus import Counters, key

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "docs" / "examples" / "listen.py"
PY = [sys.executable, "-m", "formation.tools.cli"]
# a message of each kind the paper's run sends: its broadcast on r2r, one per local link
KINDS = {"state", "pose", "nbrs", "cmd", "report", "hello", "control"}


def _load():
    spec = importlib.util.spec_from_file_location("listen_example", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


listen = _load()


def test_the_example_imports_nothing_of_the_project() -> None:
    names = [a.name for n in ast.walk(ast.parse(EXAMPLE.read_text())) if isinstance(n, ast.Import) for a in n.names]
    names += [n.module for n in ast.walk(ast.parse(EXAMPLE.read_text())) if isinstance(n, ast.ImportFrom)]
    assert names and not any(str(n).startswith("formation") for n in names), names


def test_the_examples_tables_are_the_pages() -> None:
    assert list(listen.MESSAGES) == [s for s in DOC if s.islower()]
    assert list(listen.STRUCTS) == [s for s in DOC if not s.islower()]
    for name, fields in listen.TABLES.items():
        rows = DOC[name]
        assert [f[0] for f in fields] == [r[0] for r in rows], name
        for (field, struct, many, default), (_, t, doc_default) in zip(fields, rows):
            refs = re.findall(r"\[(\w+)\]\(#", t)              # the nested structs the page links
            assert refs == ([struct] if struct else []), (name, field, t)
            assert many == t.startswith(f"array of [{struct}]"), (name, field, t)
            assert (default is not None) == bool(doc_default), (name, field)


@pytest.mark.parametrize("cls", wiredoc.MESSAGES, ids=wiredoc.tag)
def test_the_example_decodes_what_msgspec_encodes(cls: type) -> None:
    for variant in range(3):
        msg = wiredoc.sample(cls, variant)
        assert listen.decode(m.encode(msg)) == (wiredoc.tag(cls), tree(msg))
    # an older sender, which leaves the trailing fields with a default off: filled in
    wire = msgspec.msgpack.decode(m.encode(msg))
    kept = [f for f in msgspec.structs.fields(cls) if f.required]
    short = msgspec.msgpack.encode(wire[:len(kept) + 1])
    assert listen.decode(short) == (wiredoc.tag(cls), tree(m.decode(short)))
    with pytest.raises(listen.Undecodable):
        listen.decode(m.encode(msg)[:-1])


def test_the_example_opens_what_authbus_seals_and_reads_the_key_as_formation_does(tmp_path: Path) -> None:
    team_key = bytes(range(32))
    bus = AuthBus(SimpleNamespace(counters=Counters()), team_key)
    k = key("team", "r2r", 3)
    body = m.encode(wiredoc.sample(m.State))
    sealed = bus.seal(k, body)
    assert listen.open_envelope(team_key, k, sealed) == body
    for bad_key, bad in ((k, sealed[:-1] + bytes([sealed[-1] ^ 1])), (key("team", "r2r", 4), sealed),
                         (k, sealed[:20])):
        with pytest.raises(listen.Undecodable):
            listen.open_envelope(team_key, bad_key, bad)
    for i, raw in enumerate((team_key.hex().encode() + b"\n", b"a team key of plain text\n",
                             b"\xff" + bytes(range(31)), b"ab cd ef 01 23 45 67 89 ab cd ef 01 23 45")):
        f = tmp_path / f"key{i}"
        f.write_bytes(raw)
        assert listen.read_key(str(f)) == load_team_key(str(f)), raw


def _wait_for(path: Path, text: str, proc: subprocess.Popen, bound: float) -> None:
    t_end = time.monotonic() + bound
    while text not in (path.read_text() if path.exists() else ""):
        assert time.monotonic() < t_end and proc.poll() is None, path.read_text()
        time.sleep(0.1)


def test_the_example_decodes_every_kind_of_a_live_run(tmp_path: Path) -> None:
    """The paper's scenario at --speed 4, world and two agent processes on loopback; the
    example (one line per message) and a second one (--count --messages) listen from the
    start. Once the first has printed a message of every kind, everything is stopped."""
    hub = f"tcp/127.0.0.1:{free_port()}"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    procs: list[subprocess.Popen] = []

    def start(name: str, argv: list[str]) -> subprocess.Popen:
        with open(tmp_path / f"{name}.out", "w") as out, open(tmp_path / f"{name}.err", "w") as err:
            procs.append(subprocess.Popen(argv, cwd=ROOT, stdout=out, stderr=err, env=env))
        return procs[-1]

    common = ["--speed", "4", "--wait", "60"]
    ear = [sys.executable, str(EXAMPLE), hub, "--listen", "tcp/127.0.0.1:0"]
    try:
        world = start("world", PY + ["world", "paper_switching", "--listen", hub, "--out", str(tmp_path / "run")]
                      + common)
        lines = start("lines", ear + ["--seconds", "180"])
        counts = start("counts", ear + ["--count", "--messages", "3000", "--seconds", "180"])
        for name, p in (("lines", lines), ("counts", counts)):
            _wait_for(tmp_path / f"{name}.err", "listen: subscribed", p, 60)
        for ids in ("0-2", "3-5"):
            start(f"agents{ids}", PY + ["agent", "paper_switching", "--ids", ids, "--connect", hub,
                                        "--listen", "tcp/127.0.0.1:0"] + common)
        seen: set[str] = set()
        t_end = time.monotonic() + 150
        while not KINDS <= seen and time.monotonic() < t_end and world.poll() is None:
            time.sleep(0.5)
            seen = {line.split(" ", 1)[0] for line in (tmp_path / "lines.out").read_text().splitlines()}
        lines.send_signal(signal.SIGINT)
        assert lines.wait(timeout=30) == 0, (tmp_path / "lines.err").read_text()[-2000:]
        assert counts.wait(timeout=120) == 0, (tmp_path / "counts.err").read_text()[-2000:]
    finally:
        for p in procs:                  # the world first: it tells the robots to stop
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    printed = (tmp_path / "lines.out").read_text().splitlines()
    tags = Counter(line.split(" ", 1)[0] for line in printed)
    assert KINDS <= set(tags), (tags, (tmp_path / "world.err").read_text()[-2000:])
    last = (tmp_path / "lines.err").read_text().strip().splitlines()[-1]
    assert last == f"listen: {len(printed)} messages decoded, 0 not", last
    for line in printed:                  # each on a key its kind may travel on, every field named
        tag, k, fields = line.split(" ", 2)
        assert any(wiredoc.tag(c) == tag for c in m.kinds_on(k)), line
        assert fields.startswith(DOC[tag][0][0] + "="), line
    counted = dict(line.split() for line in (tmp_path / "counts.out").read_text().splitlines())
    assert sum(map(int, counted.values())) == 3000 and set(counted) <= set(listen.MESSAGES), counted
    assert (tmp_path / "counts.err").read_text().strip().splitlines()[-1] == "listen: 3000 messages decoded, 0 not"
