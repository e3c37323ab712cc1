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


def describe(path: Path, width: int = 88) -> str:
    """The scenario's one-line description: its size and the first sentence of its opening comment."""
    try:
        text = path.read_text()
        data = tomllib.loads(text)
    except (OSError, tomllib.TOMLDecodeError):
        return "(unreadable)"
    comment = " ".join(line.lstrip("# ").strip() for line in text.splitlines()
                       if line.startswith("#")) if text.startswith("#") else ""
    first = comment.split(". ")[0].rstrip(".")
    n = data.get("robots", {}).get("count", "?")
    line = f"{n} robots" + (f"; {first}" if first else "")
    return line if len(line) <= width else line[: width - 3].rstrip() + "..."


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
