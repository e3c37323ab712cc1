"""A scenario dict (``scenarios.load.from_dict``'s input) as a TOML file the loader reads back.

Enough TOML for scenarios: top-level keys first, then each table (``[robots]``, nested
``[placement.x]``), then each array of tables (``[[formations]]``, ``[[faults]]``); values
are strings, booleans, integers, floats (shortest repr, ``inf`` and ``nan`` as TOML
spells them) and arrays of them.  None has no TOML form: a key set to None is left out
(the loader then takes its default).
"""

from __future__ import annotations

import json
import math
from typing import Any


def _value(v: Any, where: str) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)          # a JSON string is a TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x, where) for x in v) + "]"
    raise ValueError(f"{where}: {type(v).__name__} has no TOML form here")


def _is_tables(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def _body(data: dict[str, Any], prefix: str, out: list[str]) -> None:
    for k, v in data.items():
        if v is not None and not isinstance(v, dict) and not _is_tables(v):
            out.append(f"{k} = {_value(v, prefix + k)}")
    for k, v in data.items():
        if isinstance(v, dict):
            out.append(f"\n[{prefix}{k}]")
            _body(v, f"{prefix}{k}.", out)
    for k, v in data.items():
        if _is_tables(v):
            for item in v:
                out.append(f"\n[[{prefix}{k}]]")
                _body(item, f"{prefix}{k}.", out)


def dumps(data: dict[str, Any], comment: str | None = None) -> str:
    """``data`` as TOML text, after ``comment`` (each line as a ``#`` comment)."""
    out = [f"# {line}" for line in (comment or "").splitlines()]
    _body(data, "", out)
    return "\n".join(out).lstrip("\n") + "\n"
