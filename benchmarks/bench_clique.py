"""Association-graph and maximum-clique benchmarks over feature count x outlier ratio x backend.

Run with ``.venv/bin/pytest benchmarks/bench_clique.py --benchmark-enable --benchmark-only``.
Scenes and graphs are built outside the timed region (except in the graph-build benchmark); the
clique size, whether it is proven optimal, whether it contains the true correspondences and the
graph size are recorded in ``benchmark.extra_info``. Budgets (issue text, graph + clique): about
3.5 ms / 45 ms / 240 ms at 30 / 60 / 100 features, and no slower than igraph's clique search
alone from 60x60 up. They are read from the report, never asserted on time.

The slow backends only run where they finish in reasonable time: networkx up to 30x30, igraph up
to 100x100 (it takes seconds there), CP-SAT up to 100x100.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest
from ortools.sat.python import cp_model  # noqa: F401  (imported here, not in a timed round)

from mcsmatch.association import build_association_graph
from mcsmatch.clique import max_clique
from mcsmatch.synthetic import random_scene

try:
    import igraph  # noqa: F401
    HAVE_IGRAPH = True
except ImportError:  # pragma: no cover
    HAVE_IGRAPH = False

SIZES = [10, 20, 30, 60, 100, 150]
OUTLIERS = [0.25, 0.5, 0.75]
MAX_SIZE = {"bitset": 150, "cpsat": 100, "igraph": 100, "networkx": 30}
TIME_LIMIT = 120.0  # s, a safety net only: a run that hits it is recorded as optimal=False


def _rounds(n: int) -> int:
    return 20 if n <= 30 else (5 if n <= 60 else (3 if n <= 100 else 1))


@lru_cache(maxsize=4)
def _scene_and_graph(n: int, outliers: float):
    scene = random_scene(n, outlier_ratio=outliers, sigma=0.03, rng=n * 1000 + int(outliers * 100))
    return scene, build_association_graph(scene.ref, scene.query)


def _record(benchmark, scene, graph, result) -> None:
    truth = {tuple(c) for c in scene.correspondences.tolist()}
    found = {tuple(c) for c in graph.correspondences(result.vertices).tolist()}
    benchmark.extra_info.update(
        n_vertices=graph.n_vertices, n_edges=graph.n_edges, density=round(graph.density, 4),
        clique_size=len(result), optimal=result.optimal, n_inliers=len(truth),
        truth_in_clique=len(truth & found), solver=result.solver,
        stats={k: (round(v, 4) if isinstance(v, float) else v) for k, v in result.stats.items()
               if isinstance(v, (int, float, str, bool))},
    )


@pytest.mark.parametrize("outliers", OUTLIERS)
@pytest.mark.parametrize("n", SIZES)
def test_graph_build(benchmark, n, outliers):
    scene, _ = _scene_and_graph(n, outliers)
    g = benchmark.pedantic(build_association_graph, args=(scene.ref, scene.query),
                           rounds=_rounds(n), iterations=1, warmup_rounds=1 if n <= 60 else 0)
    benchmark.extra_info.update(n_vertices=g.n_vertices, n_edges=g.n_edges,
                                density=round(g.density, 4))
    assert g.n_vertices == n * n


def _clique_cases():
    for solver in ("bitset", "cpsat", "igraph", "networkx"):
        for n in SIZES:
            if n > MAX_SIZE[solver]:
                continue
            for outliers in OUTLIERS:
                marks = [pytest.mark.skipif(not HAVE_IGRAPH, reason="no igraph")] \
                    if solver == "igraph" else []
                yield pytest.param(solver, n, outliers, marks=marks,
                                   id=f"{solver}-{n}x{n}-out{outliers}")


@pytest.mark.parametrize(("solver", "n", "outliers"), list(_clique_cases()))
def test_clique(benchmark, solver, n, outliers):
    scene, graph = _scene_and_graph(n, outliers)
    rounds = _rounds(n) if solver in ("bitset", "cpsat") else (3 if n <= 60 else 1)
    result = benchmark.pedantic(max_clique, args=(graph,),
                                kwargs=dict(solver=solver, time_limit=TIME_LIMIT, seed=0),
                                rounds=rounds, iterations=1, warmup_rounds=0)
    _record(benchmark, scene, graph, result)
    assert len(result) >= 1


@pytest.mark.parametrize("outliers", OUTLIERS)
@pytest.mark.parametrize("n", SIZES)
def test_graph_and_clique(benchmark, n, outliers):
    """What the MCS matcher pays before pose fitting: graph build + auto clique search."""
    scene, _ = _scene_and_graph(n, outliers)

    def run():
        g = build_association_graph(scene.ref, scene.query)
        return g, max_clique(g, time_limit=TIME_LIMIT)

    graph, result = benchmark.pedantic(run, rounds=_rounds(n), iterations=1,
                                       warmup_rounds=1 if n <= 60 else 0)
    _record(benchmark, scene, graph, result)
    assert np.all(np.diff(result.vertices) > 0)
