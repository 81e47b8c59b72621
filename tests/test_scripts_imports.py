"""The experiment scripts and benchmarks import only names that exist.

Nothing imports them in the suite (they run for minutes, on real logs), and most import
inside ``main()``: a rename in the package would break one silently, found only by the next
user who runs it. Every ``from mcsmatch... import name`` in them, at any depth, is resolved here.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted([*(ROOT / "experiments").glob("*.py"), *(ROOT / "benchmarks").glob("*.py")])


def _package_imports(path: Path) -> list[tuple[int, str, str | None]]:
    """``(line, module, name)`` for every import of the package in ``path`` (name None for
    ``import mcsmatch.x``)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module and (
                node.module == "mcsmatch" or node.module.startswith("mcsmatch.")):
            found += [(node.lineno, node.module, alias.name) for alias in node.names]
        elif isinstance(node, ast.Import):
            found += [(node.lineno, alias.name, None) for alias in node.names
                      if alias.name.split(".")[0] == "mcsmatch"]
    return found


def test_the_scripts_are_found():
    assert len(SCRIPTS) > 20 and any(p.name == "reproduce_figures.py" for p in SCRIPTS)


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_package_name_a_script_imports_exists(path):
    missing = []
    for line, module, name in _package_imports(path):
        try:
            mod = importlib.import_module(module)
        except ImportError as exc:
            missing.append(f"{path.name}:{line}: {module} ({exc})")
            continue
        if name is not None and name != "*" and not hasattr(mod, name):
            try:  # a submodule imported by name: from mcsmatch import io
                importlib.import_module(f"{module}.{name}")
            except ImportError:
                missing.append(f"{path.name}:{line}: {module}.{name}")
    assert not missing, "names the package no longer has: " + "; ".join(missing)
