"""Every third-party module the project imports comes from a distribution it declares."""

from __future__ import annotations

import ast
import re
import sys
import tomllib
from importlib.metadata import packages_distributions
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = {"agent", "control", "gesture", "prompts"}


def _imported_modules(folders: list[str]) -> dict[str, str]:
    """Top-level module -> one file importing it (imports inside functions included)."""
    found: dict[str, str] = {}
    for folder in folders:
        for path in sorted((ROOT / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                    names = [node.module]
                for name in names:
                    found.setdefault(name.split(".")[0], str(path.relative_to(ROOT)))
    return found


def _declared(extra: str | None = None) -> set[str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = list(project["dependencies"])
    if extra:
        reqs += project["optional-dependencies"][extra]
    return {re.split(r"[<>=!~\[; ]", r, maxsplit=1)[0].strip().lower().replace("_", "-")
            for r in reqs}  # fmt: skip


def _undeclared(folders: list[str], declared: set[str]) -> list[str]:
    dists = packages_distributions()
    problems = []
    for module, where in sorted(_imported_modules(folders).items()):
        local = any((ROOT / f / f"{module}.py").is_file() for f in folders)  # test helpers
        if module in OURS or module in sys.stdlib_module_names or module.startswith("_") or local:
            continue
        owners = {d.lower().replace("_", "-") for d in dists.get(module, [])}
        if not owners & declared:
            problems.append(f"{module} ({where}) from {sorted(owners) or 'nothing installed'}")
    return problems


@pytest.mark.slow
def test_package_imports_resolve_to_declared_dependencies():
    assert _undeclared(["agent", "control", "gesture", "prompts"], _declared()) == []


def test_test_and_script_imports_resolve_to_declared_or_dev_dependencies():
    assert _undeclared(["tests", "scripts"], _declared("dev")) == []
