"""The scenarios shipped with the package, by name: ``paper_switching``, ``stress/loss30``, ...

A command's SCENARIO argument is a file if one is there, else the name of a shipped scenario
(``formation scenarios`` lists them), so ``formation run paper_switching --out DIR`` works from
any directory of an installed copy.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

HERE = Path(__file__).resolve().parent


def shipped() -> dict[str, Path]:
    """Every shipped scenario: its name (the path below this folder, no suffix) -> its file."""
    return {p.relative_to(HERE).with_suffix("").as_posix(): p for p in sorted(HERE.rglob("*.toml"))}


def describe(path: Path) -> str:
    """The scenario's one-line description (its ``name`` key and size), for listings."""
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError):
        return "(unreadable)"
    n = data.get("robots", {}).get("count", "?")
    kind = "path following" if "path" in data else f"{len(data.get('formations', []))} formations"
    faults = len(data.get("faults", []))
    return f"{n} robots, {kind}" + (f", {faults} faults" if faults else "")


def resolve(arg: str | Path) -> Path:
    """A file or folder given on the command line, else the shipped scenario (or folder) of that name.

    What is neither comes back as given, so that the caller's "cannot read" names it."""
    path = Path(arg)
    if path.exists():
        return path
    name = path.as_posix().removesuffix(".toml").removeprefix("scenarios/")
    found = shipped().get(name)
    if found is not None:
        return found
    if (HERE / name).is_dir() and name not in ("", "."):
        return HERE / name
    return path
