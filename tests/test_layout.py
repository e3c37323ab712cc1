"""The package's layering: who may import whom (docs/design.md, Architecture)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _imports(folder: str) -> list[tuple[str, str]]:
    """(file, module) for every import in a folder's modules, absolute names."""
    out = []
    for f in sorted((ROOT / folder).rglob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                out += [(f.name, a.name) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                assert node.level == 0, f"{f}: relative import"
                out.append((f.name, node.module or ""))
    return out


def test_agents_know_the_world_only_through_messages() -> None:
    """A robot imports nothing of the world, the tools or the scenario loader; of the scenarios
    it imports only the reference path (pure geometry, the robots' configuration)."""
    for f, mod in _imports("agents"):
        assert not mod.startswith(("formation.world", "formation.tools")), (f, mod)
        assert not mod.startswith("formation.scenarios") or mod == "formation.scenarios.path", (f, mod)


def test_world_imports_nothing_of_the_agents_or_tools() -> None:
    for folder in ("world", "scenarios", "transport"):
        for f, mod in _imports(folder):
            assert not mod.startswith(("formation.agents", "formation.tools")), (folder, f, mod)


def test_the_code_imports_itself_under_one_name() -> None:
    """No ``import agents`` / ``from tools.x``: every module of the project is ``formation.*``."""
    tops = {"agents", "transport", "world", "scenarios", "tools"}
    for folder in (*tops, "tests"):
        for f, mod in _imports(folder):
            assert mod.split(".")[0] not in tops, (folder, f, mod)


def test_the_reference_path_is_geometry_only() -> None:
    for f, mod in _imports("scenarios"):
        if f == "path.py":
            assert not mod.startswith("formation"), mod
