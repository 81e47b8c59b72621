"""Types, input handling and the backend registry shared by every clique backend.

A backend is one function registered with :func:`register`::

    @register("name", requires="module")          # requires: an optional import, checked lazily
    def solve(g: Graph, *, deadline, seed, workers, initial, avoid, shared):
        return clique_ids, optimal, upper_bound, stats

``g`` is a validated, canonical CSR view (:class:`Graph`); ``deadline`` an
instant of :func:`mcsmatch._deadline.now` (``math.inf`` without a limit); ``initial`` and ``avoid``
vertex-id arrays; ``shared`` the number of ``avoid`` vertices the answer may hold. The backend
returns vertex ids, whether they are proven maximum, an upper bound when not (``None`` when
unknown) and a dict of figures. :func:`mcsmatch.clique.max_clique` validates the arguments,
dispatches and builds the :class:`CliqueResult`.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..errors import SolverError

__all__ = ["CliqueResult", "Graph", "Backend", "register", "backends", "get_backend",
           "is_clique", "as_graph"]


@dataclass(frozen=True, eq=False)
class CliqueResult:
    """The answer of :func:`~mcsmatch.clique.max_clique`.

    Attributes
    ----------
    vertices : ndarray of int64, shape (K,)
        Sorted vertex ids of the clique (row indices of the CSR input; positions in
        ``list(G.nodes)`` for a networkx input).
    optimal : bool
        Whether the clique is proven maximum (under the ``avoid``/``max_shared`` constraint).
    solver : str
        The backend actually used (``"auto"`` resolved).
    upper_bound : int or None
        Best proven upper bound on the clique size when not optimal (``None`` when unknown);
        equal to ``len(vertices)`` when optimal.
    stats : dict
        Backend figures: branch-and-bound nodes, vertices removed by each reduction, CP-SAT
        status and wall time, model size...
    elapsed : float
        Wall time of the whole call, seconds.
    nodes : tuple or None
        For a networkx input, the node labels of the clique (in ``vertices`` order).
    """

    vertices: NDArray[np.int64]
    optimal: bool
    solver: str
    upper_bound: int | None
    stats: dict = field(default_factory=dict)
    elapsed: float = 0.0
    nodes: tuple | None = None

    def __len__(self) -> int:
        return int(self.vertices.shape[0])

    def __repr__(self) -> str:
        return (f"CliqueResult(size={len(self)}, optimal={self.optimal}, solver={self.solver!r}, "
                f"upper_bound={self.upper_bound}, elapsed={self.elapsed * 1e3:.2f} ms)")


class Timeout(Exception):
    """Raised inside a search when the deadline passed (caught by the backend)."""


@dataclass
class Graph:
    """A validated, canonical CSR view of the input (sorted rows, symmetric, no self loops).

    ``groups``: arrays ``(n,)`` whose equal values mark mutually non-adjacent vertices (the ref
    and query feature of an association graph), or ``None``; ``labels``: the node labels of a
    networkx input, or ``None``.
    """

    n: int
    indptr: NDArray[np.int64]
    indices: NDArray
    groups: tuple[NDArray[np.int64], ...] | None
    labels: list | None


# ==============================================================================================
# the registry
# ==============================================================================================
@dataclass(frozen=True)
class Backend:
    """A registered clique backend: its name, solve function and optional dependency."""

    name: str
    solve: Callable
    requires: str | None = None      # module imported on first use
    install: str | None = None       # what to pip install for it

    def check(self) -> None:
        """Raise :class:`SolverError` when the backend's optional dependency is missing."""
        if self.requires is None:
            return
        try:
            importlib.import_module(self.requires)
        except ImportError as exc:
            valid = ", ".join(b.name for b in _REGISTRY.values() if b.requires is None)
            what = self.install or self.requires
            raise SolverError(f"the {self.name!r} clique solver needs {what} (pip install "
                              f"{what}); valid solvers without it: auto, {valid}") from exc


_REGISTRY: dict[str, Backend] = {}


def register(name: str, *, requires: str | None = None, install: str | None = None):
    """Decorator registering a backend function under ``name`` (one line per backend)."""
    def deco(fn: Callable) -> Callable:
        if name in _REGISTRY or name == "auto":
            raise ValueError(f"clique backend {name!r} is already registered")
        _REGISTRY[name] = Backend(name, fn, requires, install)
        return fn
    return deco


def backends() -> tuple[str, ...]:
    """Names of the registered backends, in registration order."""
    return tuple(_REGISTRY)


def get_backend(name: str) -> Backend:
    """The registered backend ``name``; ``ValueError`` listing the valid names otherwise."""
    try:
        return _REGISTRY[name]
    except KeyError:
        valid = ", ".join(("auto",) + backends())
        raise ValueError(f"unknown clique solver {name!r}; valid solvers: {valid}") from None


# ==============================================================================================
# input handling
# ==============================================================================================
def _is_networkx(graph) -> bool:
    nx = sys.modules.get("networkx")   # a networkx graph implies networkx is imported
    return nx is not None and isinstance(graph, nx.Graph)


def canonical_csr(n: int, rows: NDArray[np.int64], cols: NDArray[np.int64]
                  ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Sorted, duplicate-free, self-loop-free CSR of the given directed entries."""
    keep = rows != cols
    rows, cols = rows[keep], cols[keep]
    keys = rows * max(n, 1) + cols
    if keys.size > 1 and not np.all(keys[1:] > keys[:-1]):
        # sort and drop duplicates (not np.unique: numpy >= 2.3 hashes int64 keys first, 5 s
        # against 0.06 s for the 1.1 million entries of a 100x100 graph)
        keys = np.sort(keys)
        keys = keys[np.concatenate(([True], keys[1:] != keys[:-1]))]
    r = keys // max(n, 1)
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(r, minlength=n), out=indptr[1:])
    return indptr, (keys - r * max(n, 1)).astype(np.int64)


def as_graph(graph) -> Graph:
    """Normalise any accepted input to :class:`Graph` (validating generic CSR inputs)."""
    from ..association import AssociationGraph

    if isinstance(graph, AssociationGraph):  # canonical by construction
        return Graph(graph.n_vertices, graph.indptr, graph.indices, graph.groups, None)
    if _is_networkx(graph):
        if graph.is_directed():
            raise TypeError("max_clique needs an undirected graph, got a directed networkx graph")
        labels = list(graph.nodes)
        index = {lab: i for i, lab in enumerate(labels)}
        n = len(labels)
        if graph.number_of_edges():
            e = np.array([(index[a], index[b]) for a, b in graph.edges()], dtype=np.int64)
            rows = np.concatenate([e[:, 0], e[:, 1]])
            cols = np.concatenate([e[:, 1], e[:, 0]])
        else:
            rows = cols = np.empty(0, np.int64)
        indptr, indices = canonical_csr(n, rows, cols)
        return Graph(n, indptr, indices, None, labels)
    if not all(hasattr(graph, a) for a in ("n_vertices", "indptr", "indices")):
        raise TypeError("max_clique expects an AssociationGraph, an object with n_vertices/"
                        f"indptr/indices, or a networkx.Graph; got {type(graph).__name__}")
    n = int(graph.n_vertices)
    indptr = np.asarray(graph.indptr, dtype=np.int64).reshape(-1)
    indices = np.asarray(graph.indices, dtype=np.int64).reshape(-1)
    if n < 0 or indptr.shape != (n + 1,) or indptr[0] != 0 or indptr[-1] != indices.size \
            or np.any(np.diff(indptr) < 0):
        raise ValueError("invalid CSR graph: indptr must be non-decreasing, shape (n+1,), from 0 "
                         "to len(indices)")
    if indices.size and (indices.min() < 0 or indices.max() >= n):
        raise ValueError("invalid CSR graph: indices out of range [0, n_vertices)")
    rows = np.repeat(np.arange(n, dtype=np.int64), np.diff(indptr))
    indptr_c, indices_c = canonical_csr(n, rows, indices)
    rows_c = np.repeat(np.arange(n, dtype=np.int64), np.diff(indptr_c))
    fwd = rows_c * max(n, 1) + indices_c
    bwd = np.sort(indices_c * max(n, 1) + rows_c)
    if not np.array_equal(fwd, bwd):
        raise ValueError("invalid CSR graph: the adjacency is not symmetric")
    groups = getattr(graph, "groups", None)
    if groups is not None:
        groups = tuple(np.asarray(g, dtype=np.int64).reshape(-1) for g in groups)
        for g in groups:
            if g.shape != (n,):
                raise ValueError(f"graph.groups arrays must have shape ({n},)")
            if np.any(g[rows_c] == g[indices_c]):
                raise ValueError("graph.groups: an edge joins two vertices of the same group")
    return Graph(n, indptr_c, indices_c, groups, None)


def vertex_ids(values, g: Graph, name: str) -> NDArray[np.int64]:
    """Sorted unique vertex ids of ``values`` (ids, or node labels for a networkx input)."""
    if values is None:
        return np.empty(0, np.int64)
    values = list(values)
    if g.labels is not None:
        index = {lab: i for i, lab in enumerate(g.labels)}
        try:
            ids = [index[v] for v in values]
        except KeyError as exc:
            raise ValueError(f"{name}: unknown node {exc.args[0]!r}") from None
        return np.unique(np.asarray(ids, dtype=np.int64))
    try:
        arr = np.asarray(values, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a sequence of vertex ids") from None
    if arr.size and (np.any(arr != np.round(arr)) or arr.min() < 0 or arr.max() >= g.n):
        raise ValueError(f"{name}: vertex ids must be integers in [0, {g.n})")
    return np.unique(arr.astype(np.int64))


def is_clique(graph, vertices: Sequence[int]) -> bool:
    """Whether ``vertices`` (ids) are pairwise adjacent in ``graph`` (any accepted input type).

    ``O(K^2 log d)`` for ``K`` vertices of degree ``d``.
    """
    g = as_graph(graph)
    v = vertex_ids(vertices, g, "vertices")
    return is_clique_ids(g, v)


def is_clique_ids(g: Graph, v: NDArray[np.int64]) -> bool:
    """:func:`is_clique` on a :class:`Graph` and sorted vertex ids."""
    for a in range(v.size):
        row = g.indices[g.indptr[v[a]]:g.indptr[v[a] + 1]]
        others = np.delete(v, a)
        pos = np.searchsorted(row, others)
        if np.any(pos >= row.size) or np.any(row[np.minimum(pos, row.size - 1)] != others):
            return False
    return True


def trivial_upper(g: Graph) -> int:
    """``min(max degree + 1, #ref groups, #query groups)``: a cheap clique-size bound."""
    if g.n == 0:
        return 0
    ub = int(np.diff(g.indptr).max()) + 1
    if g.groups is not None:
        for grp in g.groups:
            if grp.size > 1 and np.all(grp[1:] >= grp[:-1]):    # sorted (the ref feature)
                distinct = 1 + int(np.count_nonzero(grp[1:] != grp[:-1]))
            else:
                distinct = int(np.count_nonzero(np.bincount(grp - grp.min()))) if grp.size else 0
            ub = min(ub, distinct)
    return ub
