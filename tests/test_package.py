"""The package as a user installs it: one import root, package data, cheap process start.

A wheel is built from this checkout and installed into a fresh venv (its dependencies are
borrowed from the test environment's site-packages through a .pth line, so nothing is
downloaded); then the installed copy is used from a folder that is not the checkout.
"""

from __future__ import annotations

import importlib
import pkgutil
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

import formation

ROOT = Path(__file__).resolve().parents[1]
TOPS = ("agents", "transport", "world", "scenarios", "tools")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    src = tmp_path_factory.mktemp("src") / "formation"      # a copy: the build writes build/ into its tree
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".git", ".venv", "runs", "build", "*.egg-info",
                                                             "__pycache__", ".*_cache", ".hypothesis"))
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                          "-w", str(out), str(src)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    (whl,) = out.glob("formation-*.whl")
    return whl


@pytest.fixture(scope="module")
def installed(wheel: Path, tmp_path_factory) -> Path:
    """A fresh venv with the wheel installed; returns its bin/ folder."""
    venv = tmp_path_factory.mktemp("venv")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    (site / "_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    res = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "--no-index",
                          "-q", str(wheel)], capture_output=True, text=True, timeout=300)
    if res.returncode != 0 and "no such option: --python" in res.stderr:   # pip < 22.3
        pytest.skip("pip too old for --python")
    assert res.returncode == 0, res.stderr
    return venv / "bin"


def test_the_wheel_holds_one_top_level_package_and_its_data(wheel: Path) -> None:
    names = zipfile.ZipFile(wheel).namelist()
    assert {n.split("/")[0] for n in names if ".dist-info/" not in n} == {"formation"}
    assert "formation/__init__.py" in names
    assert "formation/scenarios/paper_switching.toml" in names
    assert "formation/scenarios/stress/loss30.toml" in names
    assert any(n.startswith("formation/tools/launch/zenoh-examples/") and n.endswith(".json5") for n in names)
    assert not any(n.startswith("formation/tests/") for n in names)
    (top_level,) = [n for n in names if n.endswith("top_level.txt")] or [None]
    if top_level:
        assert zipfile.ZipFile(wheel).read(top_level).decode().split() == ["formation"]


def test_the_installed_copy_runs_a_shipped_scenario_by_name_from_anywhere(installed: Path, tmp_path) -> None:
    listing = subprocess.run([str(installed / "formation"), "scenarios"], capture_output=True, text=True,
                             cwd=tmp_path, timeout=60)
    assert listing.returncode == 0, listing.stderr
    assert "paper_switching " in listing.stdout and "stress/loss30 " in listing.stdout
    where = subprocess.run([str(installed / "python"), "-c", "import formation; print(formation.__file__)"],
                           capture_output=True, text=True, cwd=tmp_path, timeout=60)
    assert str(ROOT) not in where.stdout and "site-packages" in where.stdout, where.stdout
    out = tmp_path / "paper"
    res = subprocess.run([str(installed / "formation"), "run", "paper_switching", "--out", str(out), "--quiet"],
                         capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert res.returncode == 0, res.stderr
    assert (out / "summary.json").is_file() and (out / "trace.jsonl").is_file()


def test_agent_help_starts_without_scipy_or_matplotlib(installed: Path, tmp_path) -> None:
    code = ("import sys\nfrom formation.tools.cli import main\n"
            "try:\n    main(['agent', '--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'scipy', 'matplotlib', 'imageio', 'mcap'}))")
    res = subprocess.run([str(installed / "python"), "-c", code], capture_output=True, text=True, cwd=tmp_path,
                         timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().splitlines()[-1] == "[]"


def test_every_module_is_loaded_under_one_name() -> None:
    """Import every module of the package; none is also loaded as agents.x, tools.x, ..."""
    for info in pkgutil.walk_packages(formation.__path__, "formation."):
        if info.name.endswith("__main__"):
            continue
        importlib.import_module(info.name)
    assert not [m for m in sys.modules if m.split(".")[0] in TOPS]
    files: dict[str, list[str]] = {}
    for name, mod in list(sys.modules.items()):
        f = getattr(mod, "__file__", None)
        if f and any(Path(f).resolve().is_relative_to(ROOT / top) for top in TOPS):
            files.setdefault(str(Path(f).resolve()), []).append(name)
    assert files and all(len(names) == 1 for names in files.values()), \
        {f: n for f, n in files.items() if len(n) > 1}


def test_a_viz_command_without_the_extra_says_what_to_install(monkeypatch, capsys, tmp_path) -> None:
    from formation.tools.cli import main

    (tmp_path / "trace.jsonl").write_text("")
    (tmp_path / "summary.json").write_text("{}")
    for mod in [m for m in sys.modules if m.startswith(("formation.tools.view", "matplotlib", "mcap"))]:
        monkeypatch.delitem(sys.modules, mod)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "mcap", None)
    for cmd in ("plot", "animate", "export"):
        assert main([cmd, str(tmp_path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "pip install 'formation[viz]'" in err[0], (cmd, err)


def test_a_study_without_the_extra_writes_its_results_and_skips_its_figure(monkeypatch, capsys, tmp_path) -> None:
    from formation.tools.view.figures import draw, stress_figure

    monkeypatch.setitem(sys.modules, "matplotlib", None)
    assert draw(stress_figure, [], tmp_path / "stress.png") is None
    assert not (tmp_path / "stress.png").exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "stress.png" in err[0] and "formation[viz]" in err[0]


def test_a_cluster_sweep_without_the_extra_says_what_to_install(monkeypatch, capsys, tmp_path) -> None:
    from formation.tools.cli import main

    monkeypatch.setitem(sys.modules, "distributed", None)
    assert main(["campaign", "--cases", "1", "--out", str(tmp_path), "--scheduler", "tcp://127.0.0.1:8786"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'formation[cluster]'" in err[0], err
