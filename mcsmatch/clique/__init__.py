"""Exact maximum-clique search on association graphs (§5 of Bailey et al.).

The maximal common subgraph of two feature graphs is the maximum clique of their association
graph (:mod:`mcsmatch.association`). :func:`max_clique` finds it with one of several backends,
one module each, registered by name (:func:`mcsmatch.clique.base.register`):

``"native"`` (:mod:`.native`)
    The same exact search restructured for large sparse graphs and compiled (``_kernel.c``, a
    plain C extension built at ``pip install`` when a C compiler is there): per-vertex
    decomposition, BBMC on small local bitsets; ``O(V + E)`` memory plus bounded budgets.
``"bitset"`` (:mod:`.bitset`)
    Exact branch and bound over Python ``int`` bitsets (MCQ/BBMC with colouring bounds, greedy
    incumbent and core reduction). Pure Python; dense ``O(V^2 / 8)`` bytes.
``"cpsat"`` (:mod:`.cpsat`)
    OR-Tools CP-SAT on shrunken, tightened models; proves optimality.
``"networkx"`` (:mod:`.networkx_backend`)
    :func:`networkx.max_weight_clique`: the reference used by the tests.
``"igraph"`` (:mod:`.igraph_backend`)
    ``igraph.Graph.largest_cliques`` (optional dependency): an external C yardstick.
``"auto"``
    ``"native"`` when the kernel is built, else ``"bitset"``: the fastest of ours on association
    graphs of random scenes (``pytest benchmarks/bench_clique.py --benchmark-enable
    --benchmark-only -k test_backends``, one run on a loaded machine, so ratios only: medians at
    30 / 60 / 100 features with 50 % outliers native 0.4 / 15 / 619 ms, bitset 5.5 / 33 / 988
    ms, CP-SAT backend 31 / 45 / 1,011 ms; at 60 features with 75 % outliers 49, 119 and 161 ms).

All backends accept an :class:`~mcsmatch.association.AssociationGraph`, any object with
``n_vertices``/``indptr``/``indices`` (CSR, symmetric; optional ``groups``), or a
:class:`networkx.Graph`.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence

import numpy as np

from .._deadline import now

# the backends register themselves on import, in this order (the order of SOLVERS)
# isort: off
from . import bitset, cpsat, networkx_backend, igraph_backend, native  # noqa: F401
# isort: on
from .base import (
    CliqueResult,
    as_graph,
    backends,
    get_backend,
    is_clique,
    is_clique_ids,
    vertex_ids,
)

__all__ = ["CliqueResult", "max_clique", "is_clique", "SOLVERS", "backends"]

logger = logging.getLogger(__name__)

#: every valid ``solver`` argument: ``"auto"`` and the registered backends
SOLVERS: tuple[str, ...] = ("auto",) + backends()


def _resolve_auto() -> str:
    return "native" if native.available() else "bitset"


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
    solver : str
        ``"auto"`` or a registered backend (:data:`SOLVERS`; see the module docstring).
    time_limit : float, optional
        Seconds, on the deadline clock in force (wall by default; the CPU seconds of this
        thread inside :func:`mcsmatch._deadline.deadline_clock` ``("cpu")``). At the limit the
        best clique found so far is returned with ``optimal=False``.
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
        A backend whose optional dependency is not installed (igraph), or CP-SAT fails.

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
    t0, start = time.perf_counter(), now()  # elapsed (reported); the deadline's clock
    if solver != "auto":
        backend = get_backend(solver)       # unknown names: ValueError listing the valid ones
    if time_limit is not None:
        if not isinstance(time_limit, (int, float)) or not math.isfinite(time_limit) \
                or time_limit <= 0:
            raise ValueError(f"time_limit must be a positive number of seconds, got {time_limit!r}")
    if workers is not None and (not isinstance(workers, int) or workers < 1):
        raise ValueError(f"workers must be a positive int, got {workers!r}")
    if max_shared is not None and (not isinstance(max_shared, (int, np.integer)) or max_shared < 0):
        raise ValueError(f"max_shared must be a non-negative int, got {max_shared!r}")
    g = as_graph(graph)
    avoid_ids = vertex_ids(avoid, g, "avoid")
    shared = int(max_shared) if max_shared is not None else 0
    if avoid_ids.size == 0 or shared >= avoid_ids.size:
        avoid_ids, shared = np.empty(0, np.int64), 0   # no effective constraint
    init_ids = vertex_ids(initial, g, "initial")
    if init_ids.size:
        if not is_clique_ids(g, init_ids):
            raise ValueError("initial is not a clique of the graph")
        if avoid_ids.size and np.isin(init_ids, avoid_ids).sum() > shared:
            raise ValueError("initial shares more than max_shared vertices with avoid")
    deadline = start + time_limit if time_limit is not None else math.inf

    if solver == "auto":
        solver = _resolve_auto()
        backend = get_backend(solver)
    backend.check()
    clique, optimal, upper, stats = backend.solve(g, deadline=deadline, seed=seed,
                                                  workers=workers, initial=init_ids,
                                                  avoid=avoid_ids, shared=shared)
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
