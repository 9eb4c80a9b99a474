"""The package graph runs one way: read every import (Python `ast`) and fail on the forbidden directions.

Areas are the top-level folders that pyproject.toml maps to `mimicam.<area>`. Allowed: anything not
listed below is allowed (eval → datasets/models/export/core, train → datasets/models, ...).
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

#: area → areas of mimicam it must not import
FORBIDDEN: dict[str, set[str]] = {
    "models": {"datasets", "train", "eval"},
    "datasets": {"train", "eval", "export"},
    "export": {"train", "eval"},
    "train": {"eval"},
    "eval": {"train"},  # evaluation reads checkpoints (core), it never trains (issue #12 "Done when")
    "core": {"configs", "datasets", "models", "train", "eval", "export"},  # core imports only core
}


def package_folders() -> dict[str, Path]:
    """area → folder, from pyproject's `[tool.setuptools] package-dir` ("mimicam.<area>" = "<folder>")."""
    cfg = tomllib.loads((REPO / "pyproject.toml").read_text())
    mapping = cfg["tool"]["setuptools"]["package-dir"]
    return {name.split(".", 1)[1]: REPO / folder for name, folder in mapping.items() if name.count(".") == 1}


def module_name(path: Path, area: str, folder: Path) -> str:
    parts = path.relative_to(folder).with_suffix("").parts
    return ".".join(("mimicam", area, *parts))


def imported_modules(source: str, module: str, is_package: bool = False) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in `source` (module-, class- and function-level).

    `from X import y` yields both `X` and `X.y` (y may be a submodule: `from mimicam import train`);
    relative imports are resolved against `module`.
    """
    found: list[tuple[int, str]] = []
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            found.append((node.lineno, target))
            found += [(node.lineno, f"{target}.{alias.name}") for alias in node.names if alias.name != "*"]
        elif (isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", None))
              in ("import_module", "__import__") and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)):
            found.append((node.lineno, node.args[0].value))  # importlib.import_module("mimicam.x")
    return found


def area_of(module: str, areas: set[str]) -> str | None:
    parts = module.split(".")
    if len(parts) >= 2 and parts[0] == "mimicam" and parts[1] in areas:
        return parts[1]
    return None


def violations_in(source: str, module: str, areas: set[str], where: str = "<string>",
                  is_package: bool = False) -> list[str]:
    """'file:line: mimicam.<a>... imports mimicam.<b>...' for every forbidden import in `source`."""
    own = area_of(module, areas)
    banned = FORBIDDEN.get(own, set())
    out = []
    seen = set()
    for line, target in imported_modules(source, module, is_package):
        other = area_of(target, areas)
        if other in banned and (line, other) not in seen:
            seen.add((line, other))
            out.append(f"{where}:{line}: {own} → {other} ({target})")
    return out


def all_violations() -> list[str]:
    folders = package_folders()
    areas = set(folders)
    out = []
    for area, folder in sorted(folders.items()):
        for path in sorted(folder.rglob("*.py")):
            mod = module_name(path, area, folder)
            out += violations_in(path.read_text(), mod, areas, where=str(path.relative_to(REPO)))
    return out


def test_rules_name_real_areas():
    areas = set(package_folders())
    assert set(FORBIDDEN) <= areas, set(FORBIDDEN) - areas
    for banned in FORBIDDEN.values():
        assert banned <= areas, banned - areas
    assert FORBIDDEN["core"] == areas - {"core"}, "core imports nothing of mimicam but core"


def test_import_directions():
    found = all_violations()
    assert not found, f"{len(found)} forbidden import(s):\n" + "\n".join(found)


AREAS = {"configs", "core", "datasets", "models", "train", "eval", "export"}


@pytest.mark.parametrize("source,module,expect", [
    ("from mimicam.train.loop import train\n", "mimicam.models.x", ["models → train"]),
    ("import os\n\ndef f():\n    import mimicam.eval.runs as r\n", "mimicam.datasets.w", ["datasets → eval"]),
    ("from mimicam import train\n", "mimicam.export.main", ["export → train"]),
    ("class A:\n    def f(self):\n        from mimicam.models import m\n", "mimicam.core.ck", ["core → models"]),
    ("import importlib\nimportlib.import_module('mimicam.eval.flight')\n", "mimicam.train.main",
     ["train → eval"]),
    ("from ..train import loop\n", "mimicam.export.runtime.policy", []),  # resolves to mimicam.export.train
    ("from ...train import loop\n", "mimicam.export.runtime.policy", ["export → train"]),
    ("from mimicam.core.checkpoint import load_model\nfrom mimicam.models.m import M\n",
     "mimicam.export.main", []),
    ("from mimicam.train.loop import train\n", "mimicam.eval.runs", ["eval → train"]),
    ("from mimicam.export.torchscript import x\nimport mimicam.datasets.windows\n", "mimicam.eval.runs", []),
    ("import datasets\nfrom train import x\n", "mimicam.models.x", []),  # not mimicam's
])
def test_checker_flags_forbidden_imports(source, module, expect):
    got = violations_in(source, module, AREAS)
    assert [g.split(": ", 1)[1].split(" (")[0] for g in got] == expect, got


def test_checker_reports_file_and_line():
    src = "import torch\n\n\ndef f():\n    from mimicam.eval.runs import x\n"
    assert violations_in(src, "mimicam.train.loop", AREAS, where="train/loop.py") == [
        "train/loop.py:5: train → eval (mimicam.eval.runs)"]
