"""docs/wire.md, rendered from the message definitions themselves (``formation wire``).

The field order, types and defaults come from the msgspec Structs of transport/messages.py
(``msgspec.structs.fields``, ``msgspec.inspect``); a field's meaning and units from its
comment in that file's source (read with ``tokenize``: the comment on its line, the
comment lines right above it at its indentation, and those below it indented further);
the key layout from ``transport.bus.LAYOUT`` and ``KINDS_ON_KEY``; the limits from the
module's constants; the signed envelope from transport/auth.py's.  Which floats the
receiver checks is not read from the checking code but found by trying it: every float
of a sample message is made NaN in turn and handed to ``decode`` (``probe``).  So the
page cannot drift from the code without tests/test_wire_doc.py failing.
"""

from __future__ import annotations

import ast
import io
import itertools
import tokenize
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgspec
from msgspec import inspect as mi

from formation.tools.view import wiretext
from formation.transport import messages as m

MESSAGES: tuple[type, ...] = m.Message.__args__        # every tagged message, in the union's order


def tag(cls: type) -> str:
    return cls.__struct_config__.tag


def field_comments(source: str) -> dict[tuple[str, str], str]:
    """(class, field) -> its comment in ``source``, the ``#`` and line breaks dropped."""
    code, comments = set(), {}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            comments[tok.start[0]] = (tok.start[1], tok.string.lstrip("#").strip())
        elif tok.type not in (tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT, tokenize.ENDMARKER):
            code.update(range(tok.start[0], tok.end[0] + 1))

    def run(ln: int, step: int, same_col: bool, col: int) -> list[int]:
        """The comment-only lines from ``ln`` on, one by one: at ``col`` or indented past it."""
        lines = []
        while ln in comments and ln not in code and (comments[ln][0] == col if same_col else comments[ln][0] > col):
            lines.append(ln)
            ln += step
        return lines

    out = {}
    for cls in ast.parse(source).body:
        for st in cls.body if isinstance(cls, ast.ClassDef) else ():
            if not (isinstance(st, ast.AnnAssign) and isinstance(st.target, ast.Name)):
                continue
            lines = [*reversed(run(st.lineno - 1, -1, True, st.col_offset)),
                     *(ln for ln in range(st.lineno, st.end_lineno + 1) if ln in comments),
                     *run(st.end_lineno + 1, 1, False, st.col_offset)]
            out[(cls.name, st.target.id)] = " ".join(comments[ln][1] for ln in lines)
    return out


def nested(classes: tuple[type, ...] = MESSAGES) -> list[type]:
    """The untagged structs inside the messages, in order of first appearance."""
    found: list[type] = []

    def walk(t: mi.Type) -> None:
        if isinstance(t, mi.StructType):
            if t.cls not in classes and t.cls not in found:
                found.append(t.cls)
            for f in t.fields:
                walk(f.type)
        for sub in (getattr(t, "item_type", None), getattr(t, "value_type", None),
                    *getattr(t, "item_types", ()), *getattr(t, "types", ())):
            if sub is not None:
                walk(sub)

    for cls in classes:
        walk(mi.type_info(cls))
    return found


def wire_type(t: mi.Type) -> str:
    """A field's MessagePack type, in words (nested structs as links to their section)."""
    simple = {mi.IntType: "int", mi.FloatType: "float64", mi.StrType: "str", mi.BoolType: "bool",
              mi.BytesType: "bin", mi.NoneType: "nil"}
    if type(t) in simple:
        return simple[type(t)]
    if isinstance(t, mi.StructType):
        return f"[{t.cls.__name__}](#{t.cls.__name__.lower()})"
    if isinstance(t, mi.ListType):
        return f"array of {wire_type(t.item_type)}"
    if isinstance(t, mi.TupleType):
        return "[" + ", ".join(wire_type(x) for x in t.item_types) + "]"
    if isinstance(t, mi.UnionType):
        return " or ".join(wire_type(x) for x in t.types)
    if isinstance(t, mi.DictType):
        return f"map of {wire_type(t.key_type)} to ({wire_type(t.value_type)})"
    raise TypeError(f"no wire type for {t!r}")


def default_text(f: msgspec.structs.FieldInfo) -> str:
    if f.default_factory is not msgspec.NODEFAULT:
        return {list: "[] (empty array)", dict: "{} (empty map)"}[f.default_factory]
    if f.default is msgspec.NODEFAULT:
        return ""
    return "nil" if f.default is None else repr(f.default)


# ---------------------------------------------------------------------------- samples
def sample(cls: type, variant: int = 0) -> Any:
    """An instance of ``cls`` with every field set and every value distinct — each list
    one element, each optional present, a map with one entry per value type — that
    ``decode`` accepts (a control's kind is a known one).  Booleans, having two values,
    are told apart by ``variant``: the k-th is bit ``variant`` of k."""
    n, b = itertools.count(1), itertools.count(1)

    def val(t: mi.Type) -> Any:
        if isinstance(t, mi.IntType):
            return 100 + next(n)
        if isinstance(t, mi.FloatType):
            return next(n) + 0.25
        if isinstance(t, mi.StrType):
            return f"s{next(n)}"
        if isinstance(t, mi.BoolType):
            return bool(next(b) >> variant & 1)
        if isinstance(t, mi.BytesType):
            return bytes([next(n) % 256])
        if isinstance(t, mi.StructType):
            return t.cls(*(val(f.type) for f in t.fields))
        if isinstance(t, mi.ListType):
            return [val(t.item_type)]
        if isinstance(t, mi.TupleType):
            return tuple(val(x) for x in t.item_types)
        if isinstance(t, mi.UnionType):
            return val(next(x for x in t.types if not isinstance(x, mi.NoneType)))
        if isinstance(t, mi.DictType):
            vt = t.value_type.types if isinstance(t.value_type, mi.UnionType) else (t.value_type,)
            return {f"k{i}": None if isinstance(x, mi.NoneType) else val(x) for i, x in enumerate(vt)}
        raise TypeError(f"no sample for {t!r}")

    msg = val(mi.type_info(cls))
    return msgspec.structs.replace(msg, kind=m.CONTROL_KINDS[variant % len(m.CONTROL_KINDS)]) \
        if cls is m.Control else msg


def _floats(t: mi.Type, v: Any, name: str, at: tuple) -> Iterator[tuple[str, tuple]]:
    """(name, index path) of every float in ``v``, the wire form (plain MessagePack) of type ``t``."""
    if isinstance(t, mi.FloatType) and isinstance(v, float):
        yield name, at
    elif isinstance(t, mi.StructType):
        first = 1 if t.tag is not None else 0
        for i, f in enumerate(t.fields):
            yield from _floats(f.type, v[first + i], f"{name}.{f.name}" if name else f.name, (*at, first + i))
    elif isinstance(t, mi.ListType):
        for i, x in enumerate(v):
            yield from _floats(t.item_type, x, f"{name}[]", (*at, i))
    elif isinstance(t, mi.TupleType):
        for i, (xt, x) in enumerate(zip(t.item_types, v)):
            yield from _floats(xt, x, f"{name}[{i}]", (*at, i))
    elif isinstance(t, mi.UnionType) and v is not None:
        for xt in t.types:
            yield from _floats(xt, v, name, at)
    elif isinstance(t, mi.DictType):
        for k, x in v.items():
            yield from _floats(t.value_type, x, f"{name}{{}}", (*at, k))


def probe(cls: type) -> tuple[list[str], list[str]]:
    """(floats checked, floats not checked) of a message: each float of ``sample(cls)``,
    in turn NaN on the wire, is refused by ``decode`` as "non-finite" or is not."""
    wire = msgspec.msgpack.decode(m.encode(sample(cls)))
    checked: list[str] = []
    unchecked: list[str] = []
    for name, at in _floats(mi.type_info(cls), wire, "", ()):
        bad = msgspec.msgpack.decode(msgspec.msgpack.encode(wire))
        inner = bad
        for i in at[:-1]:
            inner = inner[i]
        inner[at[-1]] = float("nan")
        try:
            m.decode(msgspec.msgpack.encode(bad))
        except m.Rejected as exc:
            ok = exc.reason == "non-finite"
        else:
            ok = False
        group = checked if ok else unchecked
        if name not in group:
            group.append(name)
    return checked, unchecked


# ---------------------------------------------------------------------------- the page
def fields_table(cls: type, notes: dict[tuple[str, str], str], tagged: bool) -> list[str]:
    rows = ["| # | field | type | default | meaning, units |", "|---|---|---|---|---|"]
    if tagged:
        rows.append(f'| 0 | (tag) | str | | `"{tag(cls)}"` |')
    owner = {name: k.__name__ for k in reversed(cls.__mro__) for name in vars(k).get("__annotations__", {})}
    for i, (f, info) in enumerate(zip(msgspec.structs.fields(cls), mi.type_info(cls).fields), start=int(tagged)):
        note = wiretext.markdown(notes.get((owner[f.name], f.name), ""))
        rows.append(f"| {i} | `{f.name}` | {wire_type(info.type)} | {default_text(f)} | {note} |")
    return rows


def render(source: str | None = None) -> str:
    """The page, from transport/messages.py's source (``source``: that file's text)."""
    if source is None:
        source = Path(m.__file__).read_text(encoding="utf-8")
    notes = field_comments(source)
    out = wiretext.opening() + wiretext.keys() + wiretext.encoding() + wiretext.validation()
    out += ["## Messages", ""]
    for cls in MESSAGES:
        out += [f"### `{tag(cls)}`", "", f"`{cls.__name__}`, {wiretext.where(cls)}.", "",
                wiretext.markdown(cls.__doc__ or ""), ""]
        if issubclass(cls, m.Header):
            out += [f"Fields 1 to {len(msgspec.structs.fields(m.Header))} are `Header`'s, the fields every "
                    "periodic broadcast opens with.", ""]
        out += fields_table(cls, notes, tagged=True) + [""] + wiretext.checks(cls, probe(cls)) + [""]
    out += ["## Nested structs", "", "Arrays too, without a tag: field 0 is the first field.", ""]
    for cls in nested():
        out += [f"### {cls.__name__}", "", wiretext.markdown(cls.__doc__ or ""), ""]
        out += fields_table(cls, notes, tagged=False) + [""]
    out += wiretext.envelope()
    return "\n".join(out).rstrip("\n") + "\n"
