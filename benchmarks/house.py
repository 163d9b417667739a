"""Counts about the code's house (issue 12), in one run: ``python benchmarks/house.py [ROOT]``.

Not a speed figure: what a newcomer meets. Prints

- imports across packages in the package code (``from shadingrig.X… import``, ``from ..X… import``
  from another package), and how many of them reach a private ``_module`` of that package (the
  import contract in pyproject.toml allows none; tests/test_house.py holds it);
- lines per package, and the functions longer than 60 lines;
- comment lines against code lines per package (docstrings count as neither);
- the files outside tests that write a per-key parameter's name (``normal_smoothing``): the table,
  the schemas and the typed records that a test holds to it, and the shader ports.

``ROOT`` is a checkout (default: this one), so an older tree can be counted the same way.
"""

from __future__ import annotations

import ast
import io
import sys
import tokenize
from pathlib import Path

PACKAGES = {"rigs": "rigs", "render": "render", "fit": "fit", "batch": "batch", "cli": "shadingrig"}
"""Folder → the package's name after ``shadingrig.`` (the CLI is the top package itself)."""


def _package_of_module(module: str, here: str, level: int) -> tuple[str | None, list[str]]:
    """The package an import names (``rigs``, ``fit``, …, ``cli``) and the module path inside it."""
    if level:
        parts = [here] + (module.split(".") if module else []) if level >= 2 else []
        return (parts[1], parts[2:]) if len(parts) > 1 and parts[1] in PACKAGES else (None, [])
    parts = module.split(".")
    if parts[0] != "shadingrig":
        return None, []
    if len(parts) > 1 and parts[1] in PACKAGES:
        return parts[1], parts[2:]
    return "cli", parts[1:]


def _modules(root: Path, folder: str) -> list[Path]:
    return [p for p in (root / folder).rglob("*.py") if "templates" not in p.parts and "__pycache__" not in p.parts]


def imports(root: Path) -> tuple[int, int, list[str]]:
    """(imports across packages, of those into a private ``_module``, the private ones as text)."""
    cross, private, where = 0, 0, []
    for folder in PACKAGES:
        for path in _modules(root, folder):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if not isinstance(node, ast.ImportFrom):
                    continue
                target, inner = _package_of_module(node.module or "", "shadingrig", node.level)
                if node.level == 1:
                    continue  # from .x: inside the package
                if target is None or target == folder or (target == "cli" and folder == "cli"):
                    continue
                cross += 1
                if any(part.startswith("_") for part in inner):
                    private += 1
                    where.append(f"{path.relative_to(root)}:{node.lineno} from {'.' * node.level}{node.module}")
    return cross, private, where


def long_functions(root: Path, limit: int = 60) -> list[tuple[int, str]]:
    out = []
    for folder in PACKAGES:
        for path in _modules(root, folder):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    n = node.end_lineno - node.lineno + 1
                    if n > limit:
                        out.append((n, f"{path.relative_to(root)}:{node.name}"))
    return sorted(out, reverse=True)


def comment_share(root: Path, folder: str) -> tuple[int, int]:
    """(comment lines, code lines) of a package: lines with a ``#`` comment, lines with code tokens."""
    comments = code = 0
    skip = {tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT, tokenize.ENDMARKER, tokenize.STRING,
            tokenize.COMMENT}
    for path in _modules(root, folder):
        tokens = list(tokenize.generate_tokens(io.StringIO(path.read_text(encoding="utf-8")).readline))
        comments += len({t.start[0] for t in tokens if t.type == tokenize.COMMENT})
        code += len({t.start[0] for t in tokens if t.type not in skip})
    return comments, code


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    root = Path(args[0] if args else Path(__file__).resolve().parents[1])
    cross, private, where = imports(root)
    print(f"imports across packages (package code): {cross}; into another package's private _module: {private}")
    for w in where:
        print(f"  {w}")
    for folder in PACKAGES:
        if (root / folder).is_dir():
            lines = sum(len(p.read_text(encoding="utf-8").splitlines()) for p in _modules(root, folder))
            c, k = comment_share(root, folder)
            print(f"{folder + '/':8s} {lines:6d} lines, comments {c}/{k} code lines = {100 * c / max(k, 1):.1f} %")
    longs = long_functions(root)
    print(f"functions over 60 lines: {len(longs)}" + ("; " + ", ".join(f"{n} {w}" for n, w in longs[:10]) if longs else ""))
    writers = sorted(str(p.relative_to(root)) for folder in ("rigs", "render", "fit", "batch", "cli")
                     for p in list((root / folder).rglob("*")) if p.is_file() and p.suffix in (".py", ".json", ".glsl", ".js")
                     and "__pycache__" not in p.parts and "normal_smoothing" in p.read_text(encoding="utf-8", errors="replace"))
    print(f"files (package code) that write normal_smoothing: {len(writers)}: {', '.join(writers)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
