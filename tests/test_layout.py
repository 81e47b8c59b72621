"""The package's layering: no import cycle inside ``mcsmatch/``, no ``matplotlib.use`` in library
code (issue 8.2: "No import cycle, and no ``matplotlib.use`` in library code").

Read from the source with :mod:`ast`, nothing is imported. Two import graphs:

* module level: the imports that run when a module is imported (inside ``if``/``try``/``with`` at
  the top level too; not under ``if TYPE_CHECKING:``, not inside functions or classes). A cycle
  here means some import order meets a half-initialised module: none is allowed;
* every import, deferred ones inside functions included: issue 8 counted
  ``evaluation.py`` <-> ``plotting_eval.py`` (a deferred import one way) as a cycle. Only that
  named pair is checked in this graph; lazy imports of heavy dependencies stay allowed.

An import of ``a.b`` is an edge to ``a.b`` only (not to the package ``a``, which Python initialises
first anyway); ``from . import x`` is an edge to the submodule ``x`` when there is one, else to the
package that defines ``x``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "mcsmatch"

def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _module_level(body: list[ast.stmt]):
    """The statements that run at import: top level, through if/try/with, not into defs."""
    for stmt in body:
        if isinstance(stmt, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            continue
        yield stmt
        if isinstance(stmt, ast.If):
            if not _is_type_checking(stmt.test):
                yield from _module_level(stmt.body)
            yield from _module_level(stmt.orelse)
        elif isinstance(stmt, ast.Try):
            for block in (stmt.body, stmt.orelse, stmt.finalbody,
                          *[h.body for h in stmt.handlers]):
                yield from _module_level(block)
        elif isinstance(stmt, (ast.With, ast.For, ast.While)):
            yield from _module_level(stmt.body)


def _targets(name: str, path: Path, stmt: ast.stmt) -> list[str]:
    """The package modules that ``stmt`` (in module ``name``) imports."""
    if isinstance(stmt, ast.Import):
        return [a.name for a in stmt.names if a.name.split(".")[0] == "mcsmatch"]
    if not isinstance(stmt, ast.ImportFrom):
        return []
    if stmt.level:
        base = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        base = base[: len(base) - (stmt.level - 1)]
        module = ".".join(base + ([stmt.module] if stmt.module else []))
    else:
        module = stmt.module or ""
    if module.split(".")[0] != "mcsmatch":
        return []
    return [f"{module}.{a.name}" if f"{module}.{a.name}" in MODULES else module
            for a in stmt.names]


def import_graph(*, deferred: bool) -> nx.DiGraph:
    """Module -> imported module, within the package (``deferred``: imports in functions too)."""
    graph = nx.DiGraph()
    graph.add_nodes_from(MODULES)
    for name, path in MODULES.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        stmts = ast.walk(tree) if deferred else _module_level(tree.body)
        for stmt in stmts:
            for target in _targets(name, path, stmt):
                if target != name:
                    graph.add_edge(name, target)
    return graph


def _cycles(graph: nx.DiGraph) -> set[frozenset[str]]:
    """The strongly connected components with more than one module (each holds a cycle)."""
    return {frozenset(c) for c in nx.strongly_connected_components(graph) if len(c) > 1}


def test_the_graph_sees_the_package():
    """The walk is not vacuous: it finds the modules and the edges everybody knows exist."""
    graph = import_graph(deferred=False)
    assert {"mcsmatch", "mcsmatch.scan", "mcsmatch.matching.mcs", "mcsmatch.cli"} <= set(graph)
    assert graph.has_edge("mcsmatch", "mcsmatch.scan")  # from .scan import Scan
    assert graph.has_edge("mcsmatch.matching.mcs", "mcsmatch.pose")  # from ..pose import ...


def test_the_cycle_finder_finds_a_planted_cycle():
    graph = nx.DiGraph([("a", "b"), ("b", "c"), ("c", "a"), ("c", "d")])
    assert _cycles(graph) == {frozenset({"a", "b", "c"})}


def test_no_import_cycle_at_module_level():
    cycles = _cycles(import_graph(deferred=False))
    assert not cycles, f"import cycles: {[sorted(c) for c in cycles]}"


def test_no_evaluation_plotting_cycle_even_through_deferred_imports():
    """Issue 8.2's cycle (evaluation.py and plotting_eval.py, gone with mcsmatch/evaluation/)."""
    graph = import_graph(deferred=True)
    plotting = {m for m in graph if "plotting" in m.split(".")[-1] or m.endswith(".figures")}
    evaluation = {m for m in graph if m.startswith("mcsmatch.evaluation")}
    assert plotting and evaluation
    for c in _cycles(graph):
        assert not (c & plotting and c & evaluation), sorted(c)


def _matplotlib_use_calls(path: Path) -> list[int]:
    """Line numbers of ``matplotlib.use(...)`` (any alias) or a bare ``use`` imported from it."""
    tree = ast.parse(path.read_text(), filename=str(path))
    aliases, bare = {"matplotlib"}, set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            aliases |= {a.asname or a.name for a in node.names if a.name == "matplotlib"}
        elif isinstance(node, ast.ImportFrom) and node.module == "matplotlib":
            bare |= {a.asname or a.name for a in node.names if a.name == "use"}
    lines = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            if (isinstance(f, ast.Attribute) and f.attr == "use"
                    and isinstance(f.value, ast.Name) and f.value.id in aliases) or (
                    isinstance(f, ast.Name) and f.id in bare):
                lines.append(node.lineno)
    return lines


def _library_files() -> list[Path]:
    cli = PACKAGE / "cli"
    return [p for p in MODULES.values() if cli not in p.parents]


def test_the_matplotlib_use_finder_finds_calls(tmp_path):
    planted = tmp_path / "m.py"
    planted.write_text("import matplotlib as mpl\nfrom matplotlib import use as u\n"
                       "def f():\n    mpl.use('Agg')\n    u('Agg')\n    plt.use('x')\n")
    assert _matplotlib_use_calls(planted) == [4, 5]


def test_no_matplotlib_use_in_library_code():
    """The backend is the application's choice (CLI, scripts, notebooks), never the library's."""
    found = {str(p.relative_to(ROOT)): _matplotlib_use_calls(p) for p in _library_files()}
    offenders = {p: lines for p, lines in found.items() if lines}
    assert not offenders, f"matplotlib.use in library code: {offenders}"
