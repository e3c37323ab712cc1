"""docs/wire.md: up to date with the code, and right — plain msgpack, reading by the page's
tables alone, gets back every field of every message msgspec encodes."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import msgpack
import msgspec
import pytest

from formation.tools.view import wiredoc
from formation.transport import messages as m

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "wire.md"
_STRUCT = re.compile(r"^\[(\w+)\]\(#\w+\)$")


def test_docs_wire_md_is_up_to_date() -> None:
    assert PAGE.read_text(encoding="utf-8") == wiredoc.render(), \
        "docs/wire.md is out of date: run `formation wire --out docs/wire.md`"


def tables(text: str) -> dict[str, list[tuple[str, str, str]]]:
    """Each section's table as (field, type, default) in wire order: messages by tag
    (the tag row left out), nested structs by name."""
    out: dict[str, list[tuple[str, str, str]]] = {}
    name = None
    for line in text.splitlines():
        if line.startswith("### "):
            name = line[4:].strip("`")
            out[name] = []
        elif name is not None and re.match(r"^\| \d+ \| `", line):
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
            out[name].append((cells[1].strip("`"), cells[2], cells[3]))
    return out


DOC = tables(PAGE.read_text(encoding="utf-8"))


def _split(text: str, sep: str) -> list[str]:
    """``text`` split at ``sep`` outside brackets and parentheses."""
    parts, depth, start, i = [], 0, 0, 0
    while i < len(text):
        if text[i] in "[(":
            depth += 1
        elif text[i] in "])":
            depth -= 1
        if depth == 0 and text.startswith(sep, i):
            parts.append(text[start:i])
            start = i = i + len(sep)
            continue
        i += 1
    return parts + [text[start:]]


def read(t: str, v: Any) -> Any:
    """A wire value of documented type ``t`` as a plain tree (a struct as {field: value}),
    checking its MessagePack type on the way."""
    if len(alts := _split(t, " or ")) > 1:
        for alt in alts:
            try:
                return read(alt, v)
            except AssertionError:
                pass
        raise AssertionError(f"{v!r} is none of {t}")
    if (s := _STRUCT.match(t)) is not None:
        return read_struct(s.group(1), v)
    if t.startswith("array of "):
        assert isinstance(v, list), (t, v)
        return [read(t[len("array of "):], x) for x in v]
    if t.startswith("map of str to ("):
        assert isinstance(v, dict) and all(isinstance(k, str) for k in v), (t, v)
        return {k: read(t[len("map of str to ("):-1], x) for k, x in v.items()}
    if t.startswith("["):
        items = _split(t[1:-1], ", ")
        assert isinstance(v, list) and len(v) == len(items), (t, v)
        return [read(it, x) for it, x in zip(items, v)]
    kinds = {"int": int, "float64": float, "str": str, "bool": bool, "bin": bytes, "nil": type(None)}
    assert type(v) is kinds[t], (t, v)
    return v


def read_struct(name: str, arr: Any) -> dict:
    rows = DOC[name]
    assert isinstance(arr, list) and len(arr) == len(rows), (name, arr)
    return {f: read(t, v) for (f, t, _), v in zip(rows, arr)}


def tree(v: Any) -> Any:
    """What msgspec holds, as the same plain tree, by the Structs' own field names."""
    if isinstance(v, msgspec.Struct):
        return {f.name: tree(getattr(v, f.name)) for f in msgspec.structs.fields(v)}
    if isinstance(v, (list, tuple)):
        return [tree(x) for x in v]
    if isinstance(v, dict):
        return {k: tree(x) for k, x in v.items()}
    return v


def test_the_page_documents_every_message_and_nested_struct() -> None:
    assert [s for s in DOC if s.islower()] == [wiredoc.tag(c) for c in wiredoc.MESSAGES]
    assert [s for s in DOC if not s.islower()] == [c.__name__ for c in wiredoc.nested()]
    assert {"Entry", "Pulse", "Sums", "Mass"} <= set(DOC)


@pytest.mark.parametrize("cls", wiredoc.MESSAGES, ids=wiredoc.tag)
def test_plain_msgpack_reads_every_field_by_the_documented_order(cls: type) -> None:
    """A sample with every field set to a value of its own (a boolean told apart over
    three variants) comes back field for field: an order or a type wrong on the page fails."""
    for variant in range(3):
        msg = wiredoc.sample(cls, variant)
        arr = msgpack.unpackb(m.encode(msg))
        assert arr[0] == wiredoc.tag(cls)
        assert read_struct(arr[0], arr[1:]) == tree(msg)


def test_the_encoding_rules_the_page_gives_hold() -> None:
    for cls in wiredoc.MESSAGES:
        msg = wiredoc.sample(cls)
        arr = msgpack.unpackb(m.encode(msg))
        assert m.decode(msgpack.packb(arr + ["a newer sender's field"])) == msg      # ignored
        fields = msgspec.structs.fields(cls)
        kept = len(fields)
        while kept and DOC[wiredoc.tag(cls)][kept - 1][2]:         # the trailing fields with a default
            kept -= 1
        defaults = {f.name: f.default_factory() if f.default is msgspec.NODEFAULT else f.default
                    for f in fields[kept:]}
        assert m.decode(msgpack.packb(arr[:kept + 1])) == msgspec.structs.replace(msg, **defaults)
        with pytest.raises(m.Rejected, match="undecodable"):
            m.decode(msgpack.packb(arr[:kept]))                    # a field without a default missing
        # a float 32 where a float64 is documented (the samples' floats are exact in 32 bits)
        assert m.decode(msgpack.packb(arr, use_single_float=True)) == msg
    c = m.decode(msgpack.packb(["control", "stop", 3]))                    # an integer for a float
    assert c == m.Control("stop", 3.0) and type(c.t) is float
    for bad in (["negotiate", 1, "t", 0, 2, 0, 0.5, 1, 7], ["negotiate", 1, "t", 0, 2, True, 0.5, False, 7]):
        with pytest.raises(m.Rejected, match="undecodable"):                 # no int for a bool, nor back
            m.decode(msgpack.packb(bad))


def test_the_probe_finds_a_float_that_decode_does_not_check(monkeypatch: pytest.MonkeyPatch) -> None:
    assert wiredoc.probe(m.Command) == (["t", "v", "omega"], [])
    monkeypatch.setitem(m._FINITE, m.Command, lambda c: m._ok(c.t * c.t))
    assert wiredoc.probe(m.Command) == (["t"], ["v", "omega"])


def test_a_fields_comment_is_its_line_the_lines_above_at_its_indent_and_those_below_further_in() -> None:
    src = '''
class A:
    """Doc."""

    a: int            # one
                      # and two
    # above b
    b: float
    c: str = "x"      # three
'''
    assert wiredoc.field_comments(src) == {("A", "a"): "one and two", ("A", "b"): "above b", ("A", "c"): "three"}
