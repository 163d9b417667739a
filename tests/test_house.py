"""The house's import rules hold (issue 12): import-linter's contracts in pyproject.toml, on the installed package.

The package's folders (cli/ is ``shadingrig``, rigs/ ``shadingrig.rigs``, …) sit side by side in the
repository, which import-linter cannot walk, so the test copies the package's modules into one tree as
it is installed (found through the import system) and runs ``lint-imports`` on that copy.
"""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SUBPACKAGES = ("rigs", "render", "fit", "batch", "examples")


def _package_dir(name: str) -> Path:
    spec = importlib.util.find_spec(name)
    assert spec is not None and spec.submodule_search_locations, f"{name} is not installed: run install.sh"
    return Path(next(iter(spec.submodule_search_locations)))


def _installed_tree(dest: Path) -> Path:
    """``dest/shadingrig/…``: every ``.py`` module of the installed package, laid out by module name."""
    top = dest / "shadingrig"
    top.mkdir(parents=True)
    for f in _package_dir("shadingrig").glob("*.py"):
        shutil.copy(f, top / f.name)
    for sub in SUBPACKAGES:
        src = _package_dir(f"shadingrig.{sub}")
        for f in src.rglob("*.py"):
            rel = f.relative_to(src)
            if "templates" in rel.parts or "__pycache__" in rel.parts:  # the Blender add-on is data, not a module
                continue
            (top / sub / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(f, top / sub / rel)
    return dest


def _contracts() -> dict[str, dict]:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    return {c["id"]: c for c in cfg["tool"]["importlinter"]["contracts"]}


def test_import_contracts_hold(tmp_path: Path) -> None:
    lint = Path(sys.executable).with_name("lint-imports")
    if not lint.exists():
        pytest.fail("lint-imports is missing: install the test extra (bash install.sh --extras=test)")
    tree = _installed_tree(tmp_path / "tree")
    out = subprocess.run(
        [str(lint), str(ROOT / "pyproject.toml"), "--no-cache"],
        cwd=tmp_path, env={"PYTHONPATH": str(tree), "PATH": "/usr/bin:/bin"},
        capture_output=True, text=True, timeout=300,
    )
    assert out.returncode == 0, out.stdout[-6000:] + out.stderr[-2000:]
    kept = [ln for ln in out.stdout.splitlines() if ln.rstrip().endswith("KEPT")]
    assert len(kept) == len(_contracts()), out.stdout


def test_the_cli_contract_names_every_module_of_the_cli() -> None:
    modules = {f"shadingrig.{f.stem}" for f in _package_dir("shadingrig").glob("*.py") if f.stem != "__init__"}
    assert set(_contracts()["cli-on-top"]["forbidden_modules"]) == modules


def test_the_contracts_catch_a_private_import_across_packages(tmp_path: Path) -> None:
    """The check can fail: a render module that reaches into ``rigs._limits`` breaks the private contract."""
    lint = Path(sys.executable).with_name("lint-imports")
    tree = _installed_tree(tmp_path / "tree")
    with open(tree / "shadingrig" / "render" / "_gbuffer.py", "a", encoding="utf-8") as f:
        f.write("\nfrom shadingrig.rigs._limits import COORD_MAX as _X  # noqa: E402\n")
    with open(tree / "shadingrig" / "rigs" / "_lights.py", "a", encoding="utf-8") as f:
        f.write("\nimport shadingrig.fit as _up  # noqa: E402\n")
    out = subprocess.run(
        [str(lint), str(ROOT / "pyproject.toml"), "--no-cache"],
        cwd=tmp_path, env={"PYTHONPATH": str(tree), "PATH": "/usr/bin:/bin"},
        capture_output=True, text=True, timeout=300,
    )
    assert out.returncode != 0
    assert "shadingrig.render._gbuffer -> shadingrig.rigs._limits" in out.stdout
    assert "shadingrig.rigs._lights -> shadingrig.fit" in out.stdout
