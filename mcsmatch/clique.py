"""Exact maximum-clique search on association graphs (§5 of Bailey et al.).

The maximal common subgraph of two feature graphs is the maximum clique of their association
graph (:mod:`mcsmatch.association`). :func:`max_clique` finds it with one of several backends:

``"bitset"``
    Exact branch and bound over Python ``int`` bitsets (Tomita's MCQ with San Segundo's bitset
    encoding, BBMC): greedy sequential colouring gives the bound, vertices are branched in
    decreasing colour order. Before branching, a greedy incumbent (grown from the highest-degree
    vertices, each step adding the candidate with the most candidate neighbours) discards every
    vertex of degree below the incumbent size (iterated: a core reduction against the
    incumbent). The colouring of the whole graph then leaves as top-level branches only the
    vertices whose colour exceeds the incumbent size (0 to 7 of 900 or 3,600 vertices at 30x30
    and 60x60 with 50 % outliers; 3, 850 and 4,585 of 10,000 at 100x100 with 25, 50 and 75 %
    outliers: the greedy colouring needs ~60 colours whatever the clique size, so the fewer the
    inliers, the more branches); their candidate sets are peeled to the ``(best - 1)``-core with
    vectorised popcounts over a ``uint64`` copy of the adjacency, in batches, before any bitset
    branching. Under an ``avoid``/``max_shared`` constraint the bound adds the colouring of the
    non-avoid candidates and ``min(max_shared - shared so far, avoid candidates)``. Anytime: the
    clock is read every 64 nodes and the best clique so far is returned at the limit.
``"cpsat"``
    OR-Tools CP-SAT on shrunken, tightened models: the same incumbent and core reduction, then
    the colouring of the whole graph proves that no larger clique avoids the vertices whose
    colour exceeds the incumbent size. If those vertices and their neighbourhoods are few
    (<= 300), one model over them ("at least one high-colour vertex", "larger than the
    incumbent"); otherwise each high-colour vertex that the neighbourhood bounds (core peeling,
    colouring) cannot close gets its own model over its remaining neighbourhood. Models are
    exact and tight: ``AddAtMostOne`` per ref feature, per query feature and per colour class,
    and lifted ``AddAtMostOne({v} + S minus N(v))`` for every remaining non-edge; infeasible
    means the incumbent is optimal. When the bounds close everything CP-SAT is not called
    (``stats["cpsat_status"] == "NOT_NEEDED"``), which is the common case on scene graphs.
``"networkx"``
    :func:`networkx.max_weight_clique` (or maximal-clique enumeration when a time limit or an
    ``avoid`` set is given): the reference used by the tests.
``"igraph"``
    ``igraph.Graph.largest_cliques`` (optional dependency): an external C yardstick.
``"auto"``
    ``"bitset"``, which measured fastest on association graphs of random scenes
    (``benchmarks/bench_clique.py``, medians at 30 / 60 / 100 features with 50 % outliers:
    bitset 1.5 / 6.5 / 114 ms, CP-SAT backend 5.0 / 6.9 / 120 ms, igraph 7.7 / 271 / 5,344 ms,
    networkx 52 ms at 30; the bitset and CP-SAT figures after the bitset-build and root
    colouring speed-ups, the igraph and networkx ones from an earlier run).

All backends accept an :class:`~mcsmatch.association.AssociationGraph`, any object with
``n_vertices``/``indptr``/``indices`` (CSR, symmetric; optional ``groups``), or a
:class:`networkx.Graph`.
"""

from __future__ import annotations

import logging
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .errors import SolverError

__all__ = ["CliqueResult", "max_clique", "is_clique", "SOLVERS"]

logger = logging.getLogger(__name__)

SOLVERS: tuple[str, ...] = ("auto", "bitset", "cpsat", "networkx", "igraph")

# number of greedy starts (highest-degree vertices) for the initial incumbent
_GREEDY_STARTS = 8
# the CP-SAT backend builds one model over all high-colour vertices and their neighbourhoods when
# that holds at most this many vertices, else one model per high-colour vertex left open by the
# neighbourhood bounds (a single model over thousands of vertices is too large to build)
_CPSAT_SINGLE_MODEL = 300
# relabel the vertices by decreasing degree before the search (see _relabel). Off: measured on
# 30x30 / 60x60 / 100x100 scenes (medians 1.3 / 22.6 / 265 ms natural against 2.0 / 38.4 / 342 ms
# by degree), the sort costs more than the fewer colours save.
_ORDER_BY_DEGREE = False
# always start with a greedy clique on the CSR (otherwise only at tight time limits); off:
# measured 0.4 ms slower at 30x30, 1 ms at 60x60, no faster at 100x100
_CSR_GREEDY = False
_BATCH_SCREEN = True
# the greedy incumbent scores its candidates with one vectorised popcount over the uint64 rows
# when there are more than this many of them (its first steps), else with Python big-int ANDs
_GREEDY_VECTOR = 32
# check the clock every this many branch-and-bound nodes (a power of two minus one)
_CLOCK_MASK = 63


@dataclass(frozen=True, eq=False)
class CliqueResult:
    """The answer of :func:`max_clique`.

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


class _Timeout(Exception):
    """Raised inside a search when the deadline passed (caught by the backend)."""


@dataclass
class _Graph:
    """A validated, canonical CSR view of the input (sorted rows, symmetric, no self loops)."""

    n: int
    indptr: NDArray[np.int64]
    indices: NDArray
    groups: tuple[NDArray[np.int64], ...] | None
    labels: list | None


# ==============================================================================================
# input handling
# ==============================================================================================
def _is_networkx(graph) -> bool:
    nx = sys.modules.get("networkx")   # a networkx graph implies networkx is imported
    return nx is not None and isinstance(graph, nx.Graph)


def _canonical_csr(n: int, rows: NDArray[np.int64], cols: NDArray[np.int64]
                   ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Sorted, duplicate-free, self-loop-free CSR of the given directed entries."""
    keep = rows != cols
    rows, cols = rows[keep], cols[keep]
    keys = np.unique(rows * max(n, 1) + cols)
    r = keys // max(n, 1)
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(r, minlength=n), out=indptr[1:])
    return indptr, (keys - r * max(n, 1)).astype(np.int64)


def _as_graph(graph) -> _Graph:
    """Normalise any accepted input to :class:`_Graph` (validating generic CSR inputs)."""
    from .association import AssociationGraph

    if isinstance(graph, AssociationGraph):  # canonical by construction
        return _Graph(graph.n_vertices, graph.indptr, graph.indices, graph.groups, None)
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
        indptr, indices = _canonical_csr(n, rows, cols)
        return _Graph(n, indptr, indices, None, labels)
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
    indptr_c, indices_c = _canonical_csr(n, rows, indices)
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
    return _Graph(n, indptr_c, indices_c, groups, None)


def _vertex_ids(values, g: _Graph, name: str) -> NDArray[np.int64]:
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
    g = _as_graph(graph)
    v = _vertex_ids(vertices, g, "vertices")
    return _is_clique_ids(g, v)


def _is_clique_ids(g: _Graph, v: NDArray[np.int64]) -> bool:
    for a in range(v.size):
        row = g.indices[g.indptr[v[a]]:g.indptr[v[a] + 1]]
        others = np.delete(v, a)
        pos = np.searchsorted(row, others)
        if np.any(pos >= row.size) or np.any(row[np.minimum(pos, row.size - 1)] != others):
            return False
    return True


# ==============================================================================================
# public entry point
# ==============================================================================================
def max_clique(graph, *, solver: str = "auto", time_limit: float | None = None, seed: int = 0,
               workers: int | None = None, initial: Sequence[int] | None = None,
               avoid: Sequence[int] | None = None, max_shared: int | None = None
               ) -> CliqueResult:
    """Find a maximum clique, optionally one that shares few vertices with a given set.

    Parameters
    ----------
    graph : AssociationGraph, CSR-like object or networkx.Graph
        ``V`` vertices. A CSR-like object has ``n_vertices``, ``indptr`` ``(V+1,)`` and
        ``indices`` (symmetric adjacency) and optionally ``groups``: arrays ``(V,)`` whose equal
        values mark mutually non-adjacent vertices (used as constraints by CP-SAT).
    solver : {"auto", "bitset", "cpsat", "networkx", "igraph"}
        Backend (see the module docstring).
    time_limit : float, optional
        Seconds. At the limit the best clique found so far is returned with ``optimal=False``.
        ``None``: run to optimality. The igraph backend cannot be interrupted and checks the
        limit only after its search.
    seed : int
        Random seed (CP-SAT; the other backends are deterministic).
    workers : int, optional
        CP-SAT search workers (default ``min(2, cpu_count)``).
    initial : sequence of int, optional
        A known clique (vertex ids, or node labels for networkx input) used as the starting
        incumbent; it must be a clique satisfying the ``avoid`` constraint.
    avoid : sequence of int, optional
        Vertices (ids or labels) the answer may share at most ``max_shared`` of.
    max_shared : int, optional
        With ``avoid``: the number of its vertices the answer may contain (default 0).

    Returns
    -------
    CliqueResult
        Falsy (empty) only for a graph without (admissible) vertices.

    Raises
    ------
    ValueError
        Unknown solver (the message lists the valid ones), bad time limit, bad vertex ids, an
        ``initial`` set that is not an admissible clique, an invalid CSR graph.
    TypeError
        Unsupported graph type.
    SolverError
        The igraph backend is asked for but igraph is not installed, or CP-SAT fails.

    Notes
    -----
    Maximum clique is NP-hard; the branch and bound is exponential in the worst case. On
    association graphs of random scenes (density ~3 %, clique = the inliers) its cost is
    dominated by the colouring of the whole graph and of the top-level candidate sets,
    ``O(V d)`` bitset operations on ``V``-bit integers for degree ``d``.

    Examples
    --------
    >>> import networkx as nx
    >>> r = max_clique(nx.complete_graph(4), solver="bitset")
    >>> len(r), r.optimal
    (4, True)
    """
    t0 = time.perf_counter()
    if solver not in SOLVERS:
        raise ValueError(f"unknown clique solver {solver!r}; valid solvers: {', '.join(SOLVERS)}")
    if time_limit is not None:
        if not isinstance(time_limit, (int, float)) or not math.isfinite(time_limit) \
                or time_limit <= 0:
            raise ValueError(f"time_limit must be a positive number of seconds, got {time_limit!r}")
    if workers is not None and (not isinstance(workers, int) or workers < 1):
        raise ValueError(f"workers must be a positive int, got {workers!r}")
    if max_shared is not None and (not isinstance(max_shared, (int, np.integer)) or max_shared < 0):
        raise ValueError(f"max_shared must be a non-negative int, got {max_shared!r}")
    g = _as_graph(graph)
    avoid_ids = _vertex_ids(avoid, g, "avoid")
    shared = int(max_shared) if max_shared is not None else 0
    if avoid_ids.size == 0 or shared >= avoid_ids.size:
        avoid_ids, shared = np.empty(0, np.int64), 0   # no effective constraint
    init_ids = _vertex_ids(initial, g, "initial")
    if init_ids.size:
        if not _is_clique_ids(g, init_ids):
            raise ValueError("initial is not a clique of the graph")
        if avoid_ids.size and np.isin(init_ids, avoid_ids).sum() > shared:
            raise ValueError("initial shares more than max_shared vertices with avoid")
    deadline = t0 + time_limit if time_limit is not None else math.inf

    if solver == "auto":
        solver = "bitset"
    if solver == "igraph":
        try:
            import igraph  # noqa: F401
        except ImportError as exc:
            raise SolverError("the 'igraph' clique solver needs python-igraph "
                              "(pip install python-igraph); valid solvers without it: "
                              "auto, bitset, cpsat, networkx") from exc
    backend = {"bitset": _solve_bitset, "cpsat": _solve_cpsat, "networkx": _solve_networkx,
               "igraph": _solve_igraph}[solver]
    clique, optimal, upper, stats = backend(g, deadline=deadline, seed=seed, workers=workers,
                                            initial=init_ids, avoid=avoid_ids, shared=shared)
    clique = np.sort(np.asarray(clique, dtype=np.int64))
    clique.setflags(write=False)
    if optimal:
        upper = int(clique.size)
    elif upper is not None:
        upper = max(int(upper), int(clique.size))
    nodes = tuple(g.labels[i] for i in clique) if g.labels is not None else None
    result = CliqueResult(vertices=clique, optimal=bool(optimal), solver=solver,
                          upper_bound=upper, stats=stats, elapsed=time.perf_counter() - t0,
                          nodes=nodes)
    logger.debug("max_clique(V=%d): %r", g.n, result)
    return result


# ==============================================================================================
# shared reductions and bitset machinery
# ==============================================================================================
def _degree_prune(g: _Graph, alive: NDArray[np.bool_], k: int, deadline: float) -> int:
    """Iteratively drop vertices with fewer than ``k`` alive neighbours (in place).

    A clique of size ``k + 1`` lives in the ``k``-core. ``O(E)`` per round; stops when a round
    removes fewer than 1 % of the alive vertices (not pruning is always safe). Returns the number
    of vertices removed.
    """
    if k <= 0 or g.n == 0:
        return 0
    removed = 0
    full = bool(alive.all())
    rows = None if full else np.repeat(np.arange(g.n, dtype=np.int64), np.diff(g.indptr))
    while True:
        if rows is None:
            deg = np.diff(g.indptr)
        else:
            deg = np.bincount(rows[alive[g.indices]], minlength=g.n)
        drop = alive & (deg < k)
        nd = int(drop.sum())
        if nd == 0:
            break
        alive &= ~drop
        removed += nd
        if nd < 0.01 * max(int(alive.sum()), 1) or time.perf_counter() > deadline:
            break
        if rows is None:
            rows = np.repeat(np.arange(g.n, dtype=np.int64), np.diff(g.indptr))
    return removed


def _relabel(g: _Graph, alive: NDArray[np.bool_], by_degree: bool
             ) -> tuple[NDArray[np.int64], NDArray, NDArray]:
    """CSR of the subgraph induced by ``alive``, relabelled.

    ``by_degree``: new ids by decreasing degree (one ``O(E log E)`` sort). The greedy colourings
    take vertices in bit order, and high-degree vertices first need fewer colours: on a 100x100
    association graph 60 colours and 678 vertices above the clique size, against 63 and 920 in
    the natural order. Otherwise the relabelling is monotone (``O(E)``, rows stay sorted).
    Returns ``(old_ids, indptr, indices)`` with ``old_ids[new] = old``.
    """
    deg = np.diff(g.indptr)
    alive_ids = np.flatnonzero(alive)
    if by_degree:
        old = alive_ids[np.argsort(-deg[alive_ids], kind="stable")]
    else:
        old = alive_ids
    n_new = old.size
    if n_new == 0:
        return old, np.zeros(1, np.int64), np.empty(0, np.int64)
    if not by_degree and n_new == g.n:
        return old, g.indptr, g.indices
    new_id = np.full(g.n, -1, dtype=np.int64)
    new_id[old] = np.arange(n_new)
    if not by_degree:
        keep = np.repeat(alive, deg) & alive[g.indices]
        cols = new_id[g.indices[keep]]
        rows = np.repeat(np.arange(g.n, dtype=np.int64), deg)[keep]
        indptr = np.zeros(n_new + 1, dtype=np.int64)
        np.cumsum(np.bincount(new_id[rows], minlength=n_new), out=indptr[1:])
        return old, indptr, cols
    rows = np.repeat(new_id, deg)
    cols = new_id[g.indices]
    keep = (rows >= 0) & (cols >= 0)
    keys = (rows[keep] << 32) | cols[keep]
    keys.sort()
    indices = keys & 0xFFFFFFFF
    indptr = np.searchsorted(keys, np.arange(n_new + 1, dtype=np.int64) << 32).astype(np.int64)
    return old, indptr, indices


def _bitsets(n: int, indptr: NDArray, indices: NDArray) -> tuple[list[int], NDArray[np.uint64]]:
    """Adjacency rows as Python ints (bit ``u`` of row ``v`` set iff ``u ~ v``) and as words.

    Needs duplicate-free rows. Vectorised: the bits of each byte are OR-ed with one unbuffered
    ``np.add.at`` over the CSR entries (distinct bits: their sum is their OR). Returns the ints
    and the same rows as a ``(n, W)`` uint64 matrix (little-endian bit order,
    ``W = ceil(n / 64)``). ``O(E + n^2 / 8)``.
    """
    words = max((n + 63) // 64, 1)
    nbytes = 8 * words
    buf = np.zeros(n * nbytes, dtype=np.uint8)
    if n and indices.size:
        cols = np.asarray(indices)
        itype = np.int32 if n * nbytes < 2**31 else np.int64
        byte = np.repeat(np.arange(0, n * nbytes, nbytes, dtype=itype), np.diff(indptr))
        byte += (cols >> 3).astype(itype, copy=False)
        weights = np.left_shift(np.uint8(1), (cols & 7).astype(np.uint8))
        # OR the bits of each byte: a row has no duplicate entry, so the bits added to one byte
        # are distinct and their sum is their OR (numpy >= 2 runs the unbuffered add 4x faster
        # than a reduceat over byte runs: 11 against 43 ms for the 2.7 million entries of a
        # 100x100 association graph)
        np.add.at(buf, byte, weights)
    raw = memoryview(buf)   # slices of a view: no copy of the whole buffer (6 ms at V = 10^4)
    fb = int.from_bytes
    rows = [fb(raw[i:i + nbytes], "little") for i in range(0, n * nbytes, nbytes)]
    return rows, buf.view(np.uint64).reshape(n, words)


if hasattr(np, "bitwise_count"):
    def _popcount_rows(x: NDArray[np.uint64]) -> NDArray[np.int64]:
        # int32 sums are enough (a row has fewer than 2^31 bits) and faster than int64 ones
        return np.bitwise_count(x).sum(axis=1, dtype=np.int32)
else:  # pragma: no cover - numpy < 2.0
    _POP8 = np.array([bin(i).count("1") for i in range(256)], dtype=np.uint8)

    def _popcount_rows(x: NDArray[np.uint64]) -> NDArray[np.int64]:
        return _POP8[x.view(np.uint8)].reshape(x.shape[0], -1).sum(axis=1, dtype=np.int64)


def _bits_to_list(x: int) -> list[int]:
    out = []
    while x:
        low = x & -x
        out.append(low.bit_length() - 1)
        x ^= low
    return out


def _colour_sort(P: int, nadj: list[int], kmin: int) -> tuple[list[int], list[int]]:
    """Greedy sequential colouring of the bitset ``P`` (BBMC's colour sort).

    Returns the vertices of colour ``>= kmin`` and their colours, in non-decreasing colour order
    (colour classes are maximal independent sets built in bit order). ``nadj[v]`` is
    ``~(adj[v] | 1 << v)``. ``O(|P|)`` bitset operations.
    """
    order: list[int] = []
    colours: list[int] = []
    k = 0
    while P:
        k += 1
        Q = P
        if k >= kmin:
            while Q:
                low = Q & -Q
                v = low.bit_length() - 1
                Q &= nadj[v]
                P ^= low
                order.append(v)
                colours.append(k)
        else:
            while Q:
                low = Q & -Q
                Q &= nadj[low.bit_length() - 1]
                P ^= low
    return order, colours


def _colour_sort_adj(P: int, adj: list[int], kmin: int) -> tuple[list[int], list[int]]:
    """:func:`_colour_sort` (same answer) from the adjacency rows instead of their complements.

    ``Q ^= (Q & adj[v]) | low`` takes out ``v`` and its neighbours with non-negative ints only:
    about 15 % slower per vertex than ``Q &= nadj[v]``, but the root colouring is then the only
    user of the rows, and it spares building ``nadj`` (:attr:`_Search.nadj`) when the root bounds
    settle the search. ``O(|P|)`` bitset operations.
    """
    order: list[int] = []
    colours: list[int] = []
    k = 0
    while P:
        k += 1
        Q = P
        if k >= kmin:
            while Q:
                low = Q & -Q
                v = low.bit_length() - 1
                Q ^= (Q & adj[v]) | low
                P ^= low
                order.append(v)
                colours.append(k)
        else:
            while Q:
                low = Q & -Q
                Q ^= (Q & adj[low.bit_length() - 1]) | low
                P ^= low
    return order, colours


def _colour_count(P: int, nadj: list[int]) -> int:
    """Number of colours of the greedy sequential colouring of ``P`` (an upper bound on its
    clique number). ``O(|P|)`` bitset operations."""
    k = 0
    while P:
        k += 1
        Q = P
        while Q:
            low = Q & -Q
            Q &= nadj[low.bit_length() - 1]
            P ^= low
    return k


def _core_filter_words(cand: NDArray[np.int64], words: NDArray[np.uint64], need: int
                       ) -> NDArray[np.int64]:
    """Iterated core filter on the uint64 row matrix: vectorised popcounts, one call per round.

    Used at the top level, where candidate sets are large (the neighbourhood of a vertex): one
    ``(|cand|, W)`` AND and popcount per round instead of ``|cand|`` Python big-int operations.
    """
    if need <= 0:
        return cand
    while cand.size > need:
        mask = np.zeros(words.shape[1] * 64, dtype=bool)
        mask[cand] = True
        P = np.packbits(mask, bitorder="little").view(np.uint64)
        support = _popcount_rows(words[cand] & P)
        keep = cand[support >= need]
        if keep.size == cand.size:
            return cand
        cand = keep
    return cand[:0]


def _screen(vs: list[int], in_R: NDArray[np.bool_], indptr: NDArray, indices: NDArray,
            words: NDArray[np.uint64], need: int) -> NDArray[np.bool_]:
    """For each top-level vertex ``v`` in ``vs``: can ``N(v) & R`` hold a clique of ``need + 1``?

    One vectorised round of :func:`_core_filter_words` for the whole batch: ``False`` means at
    most ``need`` neighbours of ``v`` in ``R`` have ``need`` neighbours in ``N(v) & R``, so no
    such clique exists. ``O(sum deg(v) * V / 64)`` word operations.
    """
    if need <= 0:
        return np.ones(len(vs), dtype=bool)
    va = np.asarray(vs, dtype=np.int64)
    starts, ends = indptr[va], indptr[va + 1]
    lens = ends - starts
    total = int(lens.sum())
    if total == 0:
        return np.zeros(len(vs), dtype=bool)
    owner = np.repeat(np.arange(len(vs)), lens)
    pos = np.arange(total) - np.repeat(np.cumsum(lens) - lens, lens) + np.repeat(starts, lens)
    u = indices[pos]
    inside = in_R[u]
    u, owner = u[inside], owner[inside]
    mask = np.zeros(words.shape[1] * 64, dtype=bool)
    mask[:in_R.size] = in_R
    R_words = np.packbits(mask, bitorder="little").view(np.uint64)
    P_words = words[va] & R_words
    bounds = np.searchsorted(owner, np.arange(len(vs) + 1))
    out = np.zeros(len(vs), dtype=bool)
    for b in range(len(vs)):
        ub = u[bounds[b]:bounds[b + 1]]
        if ub.size > need:
            # all but the last `need` neighbours first: if none of them has the support, the
            # last `need` cannot make more than `need` (the common case, ~20 % less work)
            passed = 0
            for part in (ub[:ub.size - need], ub[ub.size - need:]):
                rows = words[part]                  # a copy: AND in place, no temporary
                np.bitwise_and(rows, P_words[b], out=rows)
                passed += int(np.count_nonzero(_popcount_rows(rows) >= need))
                if not passed:
                    break
            out[b] = passed > need
    return out


def _list_to_bits(vertices: list[int]) -> int:
    x = 0
    for v in vertices:
        x |= 1 << v
    return x


def _bits_to_mask(x: int, n: int) -> NDArray[np.bool_]:
    """``(n,)`` bool array of the bits of ``x``."""
    if n == 0:
        return np.zeros(0, dtype=bool)
    raw = np.frombuffer(x.to_bytes((n + 7) // 8, "little"), dtype=np.uint8)
    return np.unpackbits(raw, bitorder="little")[:n].astype(bool)


def _mask_to_bits(mask: NDArray[np.bool_]) -> int:
    return int.from_bytes(np.packbits(mask, bitorder="little").tobytes(), "little")


class _Search:
    """State of one bitset branch and bound (MCQ/BBMC with an avoid-set side constraint)."""

    def __init__(self, adj: list[int], words: NDArray[np.uint64], avoid_mask: NDArray[np.bool_],
                 shared: int, deadline: float):
        self.adj = adj
        self.words = words
        self.avoid_mask = avoid_mask
        avoid_bits = _mask_to_bits(avoid_mask) if avoid_mask.any() else 0
        self._nadj: list[int] | None = None
        self.avoid = avoid_bits
        self.navoid = ~avoid_bits
        self.shared = shared
        self.deadline = deadline
        self.best: list[int] = []
        self.nodes = 0
        self.top_bound: int | None = None

    @property
    def nadj(self) -> list[int]:
        """``nadj[v] = ~(adj[v] | 1 << v)``, built on first use (``O(V^2 / 64)``, 7 ms at
        ``V = 10^4``): when the root bounds settle the search, nothing needs it."""
        if self._nadj is None:
            self._nadj = [~(a | (1 << v)) for v, a in enumerate(self.adj)]
        return self._nadj

    # candidates after adding v to a clique holding `na` avoid vertices
    def _restrict(self, P: int, v: int, na: int) -> tuple[int, int]:
        P &= self.adj[v]
        if self.avoid and (self.avoid >> v) & 1:
            na += 1
        if self.avoid and na >= self.shared:
            P &= self.navoid
        return P, na

    def greedy(self, starts: list[int], universe: int) -> None:
        """Grow a clique from each start, adding the candidate with most candidate neighbours."""
        adj = self.adj
        n, n_words = len(adj), self.words.shape[1]
        for i, s in enumerate(starts):
            if i and time.perf_counter() > self.deadline:
                break   # the first start always runs, so that there is an answer
            if s in self.best or adj[s].bit_count() < len(self.best):
                continue   # already in the incumbent, or cannot be in a larger clique
            na0 = 0
            if self.avoid and (self.avoid >> s) & 1:
                if self.shared == 0:
                    continue
                na0 = 1
            C = [s]
            P, na = self._restrict(universe, s, 0)
            na = max(na, na0)
            while P:
                if P.bit_count() > _GREEDY_VECTOR:
                    # many candidates (the first steps): score them all with one popcount over
                    # the word rows; argmax takes the first maximum, like the scan below
                    cand = np.flatnonzero(_bits_to_mask(P, n))
                    P_words = np.frombuffer(P.to_bytes(8 * n_words, "little"), dtype=np.uint64)
                    rows = self.words[cand]
                    np.bitwise_and(rows, P_words, out=rows)
                    best_u = int(cand[int(np.argmax(_popcount_rows(rows)))])
                else:
                    best_u, best_s = -1, -1
                    Q = P
                    while Q:
                        low = Q & -Q
                        Q ^= low
                        u = low.bit_length() - 1
                        sc = (adj[u] & P).bit_count()
                        if sc > best_s:
                            best_s, best_u = sc, u
                C.append(best_u)
                P, na = self._restrict(P, best_u, na)
            if len(C) > len(self.best):
                self.best = C

    def run(self, universe: int, indptr: NDArray, indices: NDArray) -> None:
        """Exact search for a clique larger than ``self.best`` inside ``universe``.

        ``indptr``/``indices`` are the CSR of the same (relabelled) graph: at the top level the
        candidate lists come from it instead of from bit scans.
        """
        adj = self.adj
        P0 = universe & self.navoid if (self.avoid and self.shared == 0) else universe
        order, colours = _colour_sort_adj(P0, adj, len(self.best) + 1)
        self.top_bound = colours[-1] if colours else len(self.best)
        in_R = _bits_to_mask(P0, len(adj))
        survives: dict[int, bool] = {}
        mean_deg = max(float(np.diff(indptr).mean()) if len(adj) else 1.0, 1.0)
        batch = int(min(64, max(1, 1_500_000 // (mean_deg * self.words.shape[1]))))
        for idx in range(len(order) - 1, -1, -1):
            best = len(self.best)
            if colours[idx] <= best:
                break
            if time.perf_counter() > self.deadline:
                raise _Timeout
            self.top_bound = colours[idx]
            v = order[idx]
            if _BATCH_SCREEN and v not in survives:
                # vectorised first peeling round for the next few top-level vertices at once,
                # against the current R (a superset of theirs when their turn comes: safe)
                vs = order[max(0, idx - batch + 1):idx + 1]
                ok = _screen(vs, in_R, indptr, indices, self.words, best - 1)
                survives.update(zip(vs, ok.tolist()))
            if not _BATCH_SCREEN or survives[v]:
                row = indices[indptr[v]:indptr[v + 1]]
                na = 1 if self.avoid and (self.avoid >> v) & 1 else 0
                if self.avoid and na >= self.shared:
                    cand = row[in_R[row] & ~self.avoid_mask[row]]
                else:
                    cand = row[in_R[row]]
                cand = _core_filter_words(cand, self.words, best - 1)
                if cand.size >= best:
                    self._expand([v], _list_to_bits(cand.tolist()), na)
            in_R[v] = False
        self.top_bound = None

    def _expand(self, C: list[int], P: int, na: int) -> None:
        self.nodes += 1
        if not self.nodes & _CLOCK_MASK and time.perf_counter() > self.deadline:
            raise _Timeout
        if not P:
            if len(C) > len(self.best):
                self.best = list(C)
            return
        size = len(C)
        if self.avoid and na < self.shared:
            # a clique in P has at most (shared - na) avoid vertices: bound the two parts apart
            PN = P & self.navoid
            if PN != P:
                extra = min(self.shared - na, (P & self.avoid).bit_count())
                if size + extra + _colour_count(PN, self.nadj) <= len(self.best):
                    return
        order, colours = _colour_sort(P, self.nadj, len(self.best) - size + 1)
        for idx in range(len(order) - 1, -1, -1):
            if size + colours[idx] <= len(self.best):
                return
            v = order[idx]
            NP, nna = self._restrict(P, v, na)
            C.append(v)
            if NP:
                self._expand(C, NP, nna)
            elif size + 1 > len(self.best):
                self.best = list(C)
            C.pop()
            P ^= 1 << v


def _csr_greedy(g: _Graph, start: int, avoid_mask: NDArray[np.bool_], shared: int
                ) -> list[int]:
    """A greedy clique grown on the CSR arrays alone (no bitsets), from ``start``.

    Each step adds the candidate with the most neighbours among the candidates (one vectorised
    count over the candidates' rows), honouring the avoid constraint. ``O(sum of candidate
    degrees)`` per step; about 1 ms on a 100x100 association graph.
    """
    use_avoid = bool(avoid_mask.any())
    if use_avoid and avoid_mask[start] and shared == 0:
        return []
    clique = [start]
    na = int(avoid_mask[start]) if use_avoid else 0
    cand = np.asarray(g.indices[g.indptr[start]:g.indptr[start + 1]], dtype=np.int64)
    inside = np.zeros(g.n, dtype=bool)
    while cand.size:
        if use_avoid and na >= shared:
            cand = cand[~avoid_mask[cand]]
            if not cand.size:
                break
        inside[cand] = True
        starts, lens = g.indptr[cand], np.diff(g.indptr)[cand]
        total = int(lens.sum())
        if total:
            pos = np.arange(total) - np.repeat(np.cumsum(lens) - lens - starts, lens)
            hits = inside[g.indices[pos]]
            score = np.add.reduceat(hits, np.cumsum(lens) - lens) if cand.size else hits
            score = np.where(lens > 0, score, 0)
        else:
            score = np.zeros(cand.size, dtype=np.int64)
        u = int(cand[int(np.argmax(score))])
        inside[cand] = False
        clique.append(u)
        na += int(use_avoid and avoid_mask[u])
        row = g.indices[g.indptr[u]:g.indptr[u + 1]]
        cand = cand[np.isin(cand, row, assume_unique=True)]
    return clique


def _prepare(g: _Graph, initial: NDArray, avoid: NDArray, shared: int, deadline: float,
             stats: dict):
    """Incumbent, core reduction and bitsets shared by the bitset and CP-SAT backends.

    0. a greedy clique on the CSR (cheap) improves ``initial``;
    1. drop the vertices of degree < ``len(initial)`` (iterated), compact the rest and build
       the bitsets (raises :class:`_Timeout` carrying the incumbent when the time limit leaves
       no time for that);
    2. grow greedy cliques from the highest-degree vertices; the incumbent is the larger of
       that and ``initial``;
    3. drop the vertices of degree < incumbent size (they cannot be in a larger clique): they
       leave the search universe.

    Returns ``(search, old_ids, universe, (indptr, indices), incumbent_ids)``: ``search`` works
    on the relabelled graph (bit ``i`` is vertex ``old_ids[i]``) and knows the incumbent size;
    ``incumbent_ids`` are original vertex ids.
    """
    t = time.perf_counter()
    n = g.n
    avoid_mask = np.zeros(n, dtype=bool)
    avoid_mask[avoid] = True
    deg = np.diff(g.indptr)
    # bitsets and root colouring take ~13 ns per CSR entry on an idle machine (measured at
    # 100x100 and 150x150; about twice that under load): when the time limit is that close,
    # first grow a greedy clique on the CSR alone, and
    # answer with it if no time is left
    initial = [int(v) for v in initial]
    bitset_cost = 3e-8 * float(g.indices.size) + 4e-6 * n
    if n and (_CSR_GREEDY or deadline - time.perf_counter() < 2.0 * bitset_cost):
        # several starts, as the bitset greedy does, while the time allows
        quick: list[int] = []
        for start in np.argsort(-deg, kind="stable")[:_GREEDY_STARTS]:
            grown = _csr_greedy(g, int(start), avoid_mask, shared)
            if len(grown) > len(quick):
                quick = grown
            if time.perf_counter() > deadline:
                break
        stats["csr_greedy_size"] = len(quick)
        if len(quick) > len(initial):
            initial = quick
    alive = np.ones(n, dtype=bool)
    removed = _degree_prune(g, alive, len(initial), deadline)
    if deadline - time.perf_counter() < bitset_cost:
        raise _Timeout(initial)
    if _ORDER_BY_DEGREE or alive.sum() < 0.5 * n:
        old, indptr, indices = _relabel(g, alive, _ORDER_BY_DEGREE)
        universe = (1 << old.size) - 1
    else:   # compacting costs more than the smaller bitsets save: mask the universe instead
        old, indptr, indices = np.arange(n), g.indptr, g.indices
        universe = _mask_to_bits(alive)
    search = _Search(*_bitsets(old.size, indptr, indices), avoid_mask[old], shared, deadline)
    stats["bitset_time"] = time.perf_counter() - t
    if old.size:
        starts = np.argsort(-deg[old], kind="stable")[:_GREEDY_STARTS]
        search.greedy([int(v) for v in starts if (universe >> int(v)) & 1], universe)
    stats["greedy_size"] = len(search.best)
    if len(search.best) > len(initial):
        best_ids = [int(old[v]) for v in search.best]
        sub = _Graph(old.size, indptr, indices, None, None)
        alive_sub = _bits_to_mask(universe, old.size)
        more = _degree_prune(sub, alive_sub, len(best_ids), deadline)
        removed += more
        if more:
            universe = _mask_to_bits(alive_sub)
    else:
        best_ids = list(initial)
    stats["core_removed"] = removed
    stats["reduced_vertices"] = universe.bit_count()
    # the search needs the incumbent's size only; -1 marks "not found by the search"
    search.best = [-1] * len(best_ids)
    stats["prepare_time"] = time.perf_counter() - t
    return search, old, universe, (indptr, indices), best_ids


def _result_ids(search: _Search, old: NDArray, best_ids: list[int]) -> list[int]:
    if search.best and search.best[0] >= 0:
        return [int(old[v]) for v in search.best]
    return list(best_ids)


def _trivial_upper(g: _Graph) -> int:
    """``min(max degree + 1, #ref groups, #query groups)``: a cheap clique-size bound."""
    if g.n == 0:
        return 0
    ub = int(np.diff(g.indptr).max()) + 1
    if g.groups is not None:
        for grp in g.groups:
            ub = min(ub, int(np.unique(grp).size))
    return ub


# ==============================================================================================
# backends
# ==============================================================================================
def _solve_bitset(g: _Graph, *, deadline, seed, workers, initial, avoid, shared):
    stats: dict = {}
    if g.n == 0:
        return [], True, 0, stats
    upper_cap = _trivial_upper(g)
    try:
        search, old, universe, csr, best_ids = _prepare(g, initial, avoid, shared, deadline,
                                                         stats)
    except _Timeout as stop:   # the time limit is too close to build the bitsets
        quick = stop.args[0]
        return quick, len(quick) >= upper_cap, upper_cap, stats
    if time.perf_counter() > deadline:
        return best_ids, len(best_ids) >= upper_cap, upper_cap, stats
    t = time.perf_counter()
    optimal = True
    try:
        search.run(universe, *csr)
    except _Timeout:
        optimal = False
    stats["nodes"] = search.nodes
    stats["search_time"] = time.perf_counter() - t
    clique = _result_ids(search, old, best_ids)
    upper = None
    if not optimal:
        upper = min(upper_cap, search.top_bound if search.top_bound is not None else upper_cap)
        optimal = len(clique) >= upper
    return clique, optimal, upper, stats


def _solve_networkx(g: _Graph, *, deadline, seed, workers, initial, avoid, shared):
    import networkx as nx

    G = nx.Graph()
    G.add_nodes_from(range(g.n))
    rows = np.repeat(np.arange(g.n, dtype=np.int64), np.diff(g.indptr))
    cols = np.asarray(g.indices, dtype=np.int64)
    keep = rows < cols
    G.add_edges_from(zip(rows[keep].tolist(), cols[keep].tolist()))
    stats: dict = {}
    if avoid.size == 0 and math.isinf(deadline):
        clique, _ = nx.max_weight_clique(G, weight=None)
        return list(clique), True, None, stats
    avoid_set = set(avoid.tolist())
    best: list[int] = list(initial)
    count = 0
    for k in nx.find_cliques(G):
        count += 1
        if time.perf_counter() > deadline:
            stats["maximal_cliques"] = count
            return best, False, _trivial_upper(g), stats
        if avoid_set:
            inside = [v for v in k if v in avoid_set]
            k = [v for v in k if v not in avoid_set] + inside[:shared]
        if len(k) > len(best):
            best = k
    stats["maximal_cliques"] = count
    return best, True, None, stats


def _solve_igraph(g: _Graph, *, deadline, seed, workers, initial, avoid, shared):
    import igraph as ig

    rows = np.repeat(np.arange(g.n, dtype=np.int64), np.diff(g.indptr))
    cols = np.asarray(g.indices, dtype=np.int64)
    keep = rows < cols
    G = ig.Graph(n=g.n, edges=np.column_stack([rows[keep], cols[keep]]).tolist())
    stats: dict = {}
    if g.n == 0:
        return [], True, None, stats
    if avoid.size == 0:
        cliques = G.largest_cliques()
        best = list(cliques[0]) if cliques else []
        stats["n_largest"] = len(cliques)
    else:
        avoid_set = set(avoid.tolist())
        best = list(initial)
        for k in G.maximal_cliques():
            inside = [v for v in k if v in avoid_set]
            k = [v for v in k if v not in avoid_set] + inside[:shared]
            if len(k) > len(best):
                best = k
    if len(initial) > len(best):
        best = list(initial)
    late = time.perf_counter() > deadline
    stats["past_time_limit"] = late
    return best, True, None, stats


def _cpsat_max_clique(verts: list[int], search: _Search, groups: list[NDArray] | None,
                      at_least: int, require: list[int], avoid_budget: int | None,
                      deadline: float, seed: int, workers: int | None, stats: dict):
    """One CP-SAT model: a maximum clique of at least ``at_least`` vertices among ``verts``.

    Exactness: every non-adjacent pair of ``verts`` is covered by an at-most-one constraint,
    built tight rather than pairwise: one per ref feature and per query feature (``groups``), one
    per colour class of a greedy colouring, and for each vertex ``v`` and each later class ``S``
    the lifted ``AtMostOne({v} + S \\ N(v))`` (an independent set). ``require``: at least one
    of these must be chosen; ``avoid_budget``: at most that many avoid vertices.

    Returns ``(status_name, chosen_vertices, best_bound)``.
    """
    from ortools.sat.python import cp_model

    nadj = search.nadj
    pos = {v: i for i, v in enumerate(verts)}
    model = cp_model.CpModel()
    x = [model.new_bool_var(f"x{v}") for v in verts]
    if require:
        model.add_bool_or([x[pos[v]] for v in require])
    model.add(sum(x) >= at_least)
    if avoid_budget is not None:
        av = [x[i] for i, v in enumerate(verts) if (search.avoid >> v) & 1]
        if len(av) > avoid_budget:
            model.add(sum(av) <= avoid_budget)
    n_amo = n_lits = 0
    covered = []
    if groups is not None:
        idx = np.asarray(verts, dtype=np.int64)
        for grp in groups:
            gm = grp[idx]
            covered.append(gm)
            order_g = np.argsort(gm, kind="stable")
            splits = np.flatnonzero(np.diff(gm[order_g])) + 1
            for block in np.split(order_g, splits):
                if block.size >= 2:
                    model.add_at_most_one([x[i] for i in block.tolist()])
                    n_amo += 1
                    n_lits += block.size
    classes: list[int] = []
    P = _list_to_bits(verts)
    while P:
        Q, cls = P, 0
        while Q:
            low = Q & -Q
            Q &= nadj[low.bit_length() - 1]
            cls |= low
        P ^= cls
        classes.append(cls)
    for cls in classes:
        members = _bits_to_list(cls)
        if len(members) >= 2:
            model.add_at_most_one([x[pos[v]] for v in members])
            n_amo += 1
            n_lits += len(members)
    for ci, cls in enumerate(classes):
        for v in _bits_to_list(cls):
            i = pos[v]
            for cls2 in classes[ci + 1:]:
                T = cls2 & nadj[v]
                if not T:
                    continue
                js = [pos[u] for u in _bits_to_list(T)]
                if covered:   # pairs sharing a feature are covered by the group constraints
                    js = [j for j in js if all(gm[i] != gm[j] for gm in covered)]
                if js:
                    model.add_at_most_one([x[i]] + [x[j] for j in js])
                    n_amo += 1
                    n_lits += len(js) + 1
    model.maximize(sum(x))
    solver = cp_model.CpSolver()
    remaining = deadline - time.perf_counter()
    if math.isfinite(remaining):
        solver.parameters.max_time_in_seconds = max(remaining, 1e-3)
    solver.parameters.num_workers = workers or min(2, os.cpu_count() or 1)
    solver.parameters.random_seed = int(seed)
    status = solver.solve(model)
    name = solver.status_name(status)
    stats["cpsat_calls"] = stats.get("cpsat_calls", 0) + 1
    stats["cpsat_wall_time"] = stats.get("cpsat_wall_time", 0.0) + solver.wall_time
    stats["model_vertices"] = max(stats.get("model_vertices", 0), len(verts))
    stats["model_at_most_one"] = stats.get("model_at_most_one", 0) + n_amo
    stats["model_literals"] = stats.get("model_literals", 0) + n_lits
    chosen = []
    if status in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        chosen = [v for i, v in enumerate(verts) if solver.boolean_value(x[i])]
    elif status not in (cp_model.INFEASIBLE, cp_model.UNKNOWN):
        raise SolverError(f"CP-SAT failed on the clique model: {name}")
    # UNKNOWN (time out before any solution) carries no usable bound: the caller then falls
    # back to the colouring bound
    bound = (solver.best_objective_bound
             if status in (cp_model.OPTIMAL, cp_model.FEASIBLE) else None)
    return name, chosen, bound


def _solve_cpsat(g: _Graph, *, deadline, seed, workers, initial, avoid, shared):
    stats: dict = {}
    if g.n == 0:
        return [], True, 0, stats
    upper_cap = _trivial_upper(g)
    try:
        search, old, universe, csr, best_ids = _prepare(g, initial, avoid, shared, deadline,
                                                         stats)
    except _Timeout as stop:
        quick = stop.args[0]
        stats["cpsat_status"] = "NOT_RUN (time limit)"
        return quick, len(quick) >= upper_cap, upper_cap, stats
    adj, nadj = search.adj, search.nadj
    groups = None if g.groups is None else [grp[old] for grp in g.groups]
    if search.avoid and shared == 0:
        universe &= search.navoid
    best = len(best_ids)
    found: list[int] | None = None          # a larger clique found by CP-SAT (relabelled ids)
    # colouring bound: the vertices of colour <= best cannot hold a larger clique together
    order, colours = _colour_sort(universe, nadj, best + 1)
    stats["root_colours"] = colours[-1] if colours else best
    high = [v for v, c in zip(order, colours) if c > best]
    stats["high_colour_vertices"] = len(high)
    statuses: list[str] = []
    M_bits = _list_to_bits(high)
    for v in high:
        M_bits |= adj[v] & universe
    if high and M_bits.bit_count() <= _CPSAT_SINGLE_MODEL:
        # one model: a larger clique holds at least one high-colour vertex
        name, chosen, bound = _cpsat_max_clique(
            _bits_to_list(M_bits), search, groups, best + 1, high,
            shared if search.avoid and shared else None, deadline, seed, workers, stats)
        statuses.append(name)
        if chosen:
            found = chosen
        optimal = name in ("OPTIMAL", "INFEASIBLE")
        upper = None if optimal else (int(math.floor(bound + 1e-6)) if bound is not None
                                      else stats["root_colours"])
    else:
        # one model per high-colour vertex u that the cheap bounds cannot close, highest colour
        # first, each on N(u) within the vertices not yet closed (MCQ's top level, CP-SAT below)
        indptr, indices = csr
        in_R = _bits_to_mask(universe, len(adj))
        optimal, upper = True, None
        for idx in range(len(high) - 1, -1, -1):
            u = high[idx]
            cu = colours[len(colours) - len(high) + idx]
            if cu <= best:
                break
            if time.perf_counter() > deadline:
                optimal, upper = False, cu
                break
            row = indices[indptr[u]:indptr[u + 1]]
            na = 1 if search.avoid and (search.avoid >> u) & 1 else 0
            cand = row[in_R[row]]
            if search.avoid and na >= shared:
                cand = cand[~search.avoid_mask[cand]]
            cand = _core_filter_words(cand, search.words, best - 1)
            closed = cand.size < best
            if not closed:
                P = _list_to_bits(cand.tolist())
                closed = _colour_count(P, nadj) < best
            if not closed:
                budget = shared - na if search.avoid and shared and na < shared else None
                name, chosen, bound = _cpsat_max_clique(
                    cand.tolist(), search, groups, best, [], budget, deadline, seed, workers,
                    stats)
                statuses.append(name)
                if chosen:
                    found = [u] + chosen
                    best = len(found)
                if name not in ("OPTIMAL", "INFEASIBLE"):
                    optimal, upper = False, cu
                    break
            in_R[u] = False
    stats["cpsat_status"] = ",".join(sorted(set(statuses))) if statuses else "NOT_NEEDED"
    stats["proof"] = "cpsat" if statuses else "colouring and neighbourhood bounds"
    clique = [int(old[v]) for v in found] if found is not None else best_ids
    if upper is not None:
        upper = min(upper_cap, max(int(upper), len(clique)))
    return clique, optimal, upper, stats
