"""Maximum clique: one contract suite over every backend, networkx's exact answer as the oracle."""

from __future__ import annotations

import importlib.util
import sys
import time
from dataclasses import dataclass

import networkx as nx
import numpy as np
import pytest

from mcsmatch.association import build_association_graph
from mcsmatch.clique import SOLVERS, CliqueResult, is_clique, max_clique
from mcsmatch.errors import SolverError
from mcsmatch.synthetic import random_scene

HAVE_IGRAPH = importlib.util.find_spec("igraph") is not None
HAVE_KERNEL = importlib.util.find_spec("mcsmatch.clique._kernel") is not None
needs_kernel = pytest.mark.skipif(not HAVE_KERNEL, reason="compiled kernel not built")
BACKENDS = ["bitset", pytest.param("native", marks=needs_kernel), "cpsat", "networkx",
            pytest.param("igraph", marks=pytest.mark.skipif(not HAVE_IGRAPH,
                                                            reason="igraph not installed"))]


@pytest.fixture(params=BACKENDS)
def solver(request) -> str:
    return request.param


def _omega(G: nx.Graph) -> int:
    return len(nx.max_weight_clique(G, weight=None)[0])


def _omega_avoid(G: nx.Graph, avoid: set, shared: int) -> int:
    """Largest clique with at most `shared` vertices of `avoid` (each lies in a maximal clique)."""
    best = 0
    for k in nx.find_cliques(G):
        inside = sum(v in avoid for v in k)
        best = max(best, len(k) - inside + min(inside, shared))
    return best


def _random_graphs():
    rng = np.random.default_rng(2024)
    for n in (1, 2, 5, 12, 25, 40):
        for p in (0.1, 0.3, 0.6, 0.9):
            if n == 40 and p == 0.9:
                continue
            yield nx.gnp_random_graph(n, p, seed=int(rng.integers(2**31)))


RANDOM_GRAPHS = list(_random_graphs())


@dataclass
class _Csr:
    """A bare CSR object (duck-typed input)."""

    n_vertices: int
    indptr: np.ndarray
    indices: np.ndarray


def _to_csr(G: nx.Graph) -> _Csr:
    n = G.number_of_nodes()
    rows = [sorted(G.adj[v]) for v in range(n)]
    indptr = np.cumsum([0] + [len(r) for r in rows])
    indices = np.array([u for r in rows for u in r], dtype=np.int64)
    return _Csr(n, indptr, indices)


# ----------------------------------------------------------------------------------------------
def test_random_graphs_match_networkx(solver):
    for G in RANDOM_GRAPHS:
        r = max_clique(G, solver=solver)
        assert len(r) == _omega(G), (G, solver)
        assert r.optimal and r.upper_bound == len(r)
        assert is_clique(G, r.nodes)
        assert r.solver == solver
        assert list(r.vertices) == sorted(r.vertices)


def test_csr_input_matches_networkx(solver):
    for G in RANDOM_GRAPHS[::3]:
        r = max_clique(_to_csr(G), solver=solver)
        assert len(r) == _omega(G)
        assert r.nodes is None
        assert all(G.has_edge(int(a), int(b)) for a in r.vertices for b in r.vertices if a < b)


@pytest.mark.parametrize("seed", range(5))
def test_association_graphs_match_networkx(solver, seed):
    scene = random_scene(9 + seed, outlier_ratio=0.4, sigma=0.05, n_lines=seed % 2 * 2, rng=seed)
    g = build_association_graph(scene.ref, scene.query)
    r = max_clique(g, solver=solver)
    assert len(r) == _omega(g.to_networkx())
    assert r.optimal
    assert is_clique(g, r.vertices)
    corr = g.correspondences(r.vertices)
    assert len(set(corr[:, 0])) == len(r) and len(set(corr[:, 1])) == len(r)  # one-to-one


def test_avoid_max_shared(solver):
    rng = np.random.default_rng(7)
    for G in RANDOM_GRAPHS[6:]:
        K = max(nx.find_cliques(G), key=len)
        for shared in {0, len(K) // 2, len(K) - 1}:
            r = max_clique(G, solver=solver, avoid=K, max_shared=shared)
            assert len(r) == _omega_avoid(G, set(K), shared)
            assert len(set(r.nodes) & set(K)) <= shared
            assert is_clique(G, r.nodes) and r.optimal
        # a random avoid set, default max_shared = 0
        A = rng.choice(G.number_of_nodes(), size=G.number_of_nodes() // 3, replace=False).tolist()
        r = max_clique(G, solver=solver, avoid=A)
        assert len(r) == _omega_avoid(G, set(A), 0) and not set(r.nodes) & set(A)


def test_avoid_on_association_graph(solver):
    scene = random_scene(12, outlier_ratio=0.25, sigma=0.03, rng=3)
    g = build_association_graph(scene.ref, scene.query)
    first = max_clique(g, solver=solver)
    alt = max_clique(g, solver=solver, avoid=first.vertices, max_shared=len(first) // 2)
    G = g.to_networkx()
    assert len(alt) == _omega_avoid(G, set(first.vertices.tolist()), len(first) // 2)
    assert len(np.intersect1d(alt.vertices, first.vertices)) <= len(first) // 2


def test_noise_free_scene_contains_truth(solver):
    if solver == "networkx":
        pytest.skip("networkx is the slow reference; exactness is checked above")
    for seed in range(3):
        scene = random_scene(20, outlier_ratio=0.5, sigma=0.0, rng=seed)
        g = build_association_graph(scene.ref, scene.query)
        r = max_clique(g, solver=solver)
        found = {tuple(c) for c in g.correspondences(r.vertices).tolist()}
        truth = {tuple(c) for c in scene.correspondences.tolist()}
        assert truth <= found
        assert r.optimal


def test_degenerate_graphs(solver):
    assert len(max_clique(nx.Graph(), solver=solver)) == 0
    assert not max_clique(nx.Graph(), solver=solver)  # falsy
    r = max_clique(nx.empty_graph(5), solver=solver)
    assert len(r) == 1 and r.optimal
    r = max_clique(nx.complete_graph(7), solver=solver)
    assert len(r) == 7 and r.optimal
    G = nx.Graph([("a", "b"), ("b", "c"), ("a", "c"), ("c", "d")])
    r = max_clique(G, solver=solver)
    assert set(r.nodes) == {"a", "b", "c"}
    # every vertex avoided, none may be shared: the empty clique is the (optimal) answer
    r = max_clique(G, solver=solver, avoid=list(G.nodes))
    assert len(r) == 0 and r.optimal


def test_initial_clique(solver):
    G = RANDOM_GRAPHS[14]
    K = max(nx.find_cliques(G), key=len)
    r = max_clique(G, solver=solver, initial=K)
    assert len(r) == len(K) and r.optimal
    small = K[:2]
    assert len(max_clique(G, solver=solver, initial=small)) == len(K)


def test_degenerate_association_graphs(solver):
    from mcsmatch.features import FeatureSet

    same = FeatureSet.from_points(np.zeros((4, 2)))
    g = build_association_graph(same, FeatureSet.from_points(np.zeros((6, 2))))
    r = max_clique(g, solver=solver)
    assert len(r) == 4 and r.optimal        # all distances 0: any one-to-one map is a clique
    one = FeatureSet.from_points([[1.0, 1.0]])
    assert len(max_clique(build_association_graph(one, one), solver=solver)) == 1
    assert len(max_clique(build_association_graph(FeatureSet.empty(), one), solver=solver)) == 0


# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("backend", ["bitset", pytest.param("native", marks=needs_kernel),
                                     "cpsat", "networkx"])
def test_time_limit_on_hard_instance(backend):
    G = nx.gnp_random_graph(200, 0.9, seed=1)
    if backend == "cpsat":   # its one-time import (5.6 s measured under load) is not the limit's
        import ortools.sat.python.cp_model  # noqa: F401
    limit = 0.3
    t, cpu = time.perf_counter(), time.process_time()
    r = max_clique(G, solver=backend, time_limit=limit)
    wall, cpu = time.perf_counter() - t, time.process_time() - cpu
    # a few ms plus solver start-up; on a loaded machine the wall clock also counts the time
    # the process waited for a core (1.15 s seen at load 9), so the CPU it used may show that
    # it stopped: a search that ignored the limit would use seconds of CPU on this instance
    assert wall < limit + 0.25 or cpu < limit + 0.25, (wall, cpu)
    assert not r.optimal
    assert len(r) >= 20 and is_clique(G, r.nodes)
    assert r.upper_bound is not None and r.upper_bound >= len(r)


def test_bitset_anytime_bound_is_valid():
    G = nx.gnp_random_graph(60, 0.8, seed=3)
    exact = _omega(G)
    r = max_clique(G, solver="bitset", time_limit=0.002)
    assert len(r) <= exact <= r.upper_bound


def test_auto_is_the_kernel_or_bitset_and_deterministic():
    scene = random_scene(30, outlier_ratio=0.5, sigma=0.03, rng=4)
    g = build_association_graph(scene.ref, scene.query)
    a = max_clique(g)
    b = max_clique(g)
    assert a.solver == ("native" if HAVE_KERNEL else "bitset")
    assert np.array_equal(a.vertices, b.vertices)
    assert len(a) >= 15 and a.optimal
    assert isinstance(a, CliqueResult) and a.elapsed > 0 and "greedy_size" in a.stats


def test_cpsat_runs_the_solver_on_a_residual_model():
    # a graph whose colouring bound is loose, so that CP-SAT has to prove the optimum
    G = nx.gnp_random_graph(40, 0.5, seed=11)
    r = max_clique(G, solver="cpsat", seed=3, workers=1)
    assert len(r) == _omega(G) and r.optimal
    assert r.stats["cpsat_status"] in {"OPTIMAL", "INFEASIBLE"}
    assert r.stats["proof"].startswith("cpsat") and r.stats["model_vertices"] <= 40


def test_bad_arguments():
    G = nx.complete_graph(3)
    with pytest.raises(ValueError, match="bitset.*cpsat.*networkx.*igraph"):
        max_clique(G, solver="gurobi")
    with pytest.raises(ValueError, match="time_limit"):
        max_clique(G, time_limit=-1)
    with pytest.raises(ValueError, match="time_limit"):
        max_clique(G, time_limit=float("nan"))
    with pytest.raises(ValueError, match="workers"):
        max_clique(G, solver="cpsat", workers=0)
    with pytest.raises(ValueError, match="max_shared"):
        max_clique(G, avoid=[0], max_shared=-1)
    with pytest.raises(ValueError, match="unknown node"):
        max_clique(G, avoid=[17])
    with pytest.raises(ValueError, match="not a clique"):
        max_clique(nx.path_graph(3), initial=[0, 2])
    with pytest.raises(TypeError):
        max_clique([[0, 1], [1, 0]])
    with pytest.raises(TypeError, match="undirected"):
        max_clique(nx.DiGraph([(0, 1)]))
    with pytest.raises(ValueError, match="vertex ids"):
        max_clique(_Csr(3, np.array([0, 1, 2, 2]), np.array([1, 0])), avoid=[5])
    with pytest.raises(ValueError, match="symmetric"):
        max_clique(_Csr(3, np.array([0, 1, 1, 1]), np.array([1])))
    with pytest.raises(ValueError, match="range"):
        max_clique(_Csr(2, np.array([0, 1, 2]), np.array([1, 9])))


def test_bad_groups_rejected():
    @dataclass
    class Grouped(_Csr):
        groups: tuple = ()

    g = Grouped(2, np.array([0, 1, 2]), np.array([1, 0]), (np.array([0, 0]),))
    with pytest.raises(ValueError, match="groups"):
        max_clique(g, solver="cpsat")


def test_igraph_missing(monkeypatch):
    monkeypatch.setitem(sys.modules, "igraph", None)   # makes `import igraph` fail
    with pytest.raises(SolverError, match="igraph"):
        max_clique(nx.complete_graph(3), solver="igraph")
    assert max_clique(nx.complete_graph(3)).solver in ("native", "bitset")


def test_kernel_missing_falls_back_to_bitset(monkeypatch):
    import mcsmatch.clique.native as native

    monkeypatch.setattr(native, "_kernel_max_clique", None)
    monkeypatch.setitem(sys.modules, "mcsmatch.clique._kernel", None)
    assert not native.available()
    r = max_clique(RANDOM_GRAPHS[14])
    assert r.solver == "bitset" and len(r) == _omega(RANDOM_GRAPHS[14])
    with pytest.raises(SolverError, match="compiled kernel"):
        max_clique(nx.complete_graph(3), solver="native")


def test_solvers_tuple():
    assert SOLVERS == ("auto", "bitset", "cpsat", "networkx", "igraph", "native")


@pytest.mark.parametrize("limit", [0.02, 0.1, 0.5])
def test_time_limit_on_large_scene(limit):
    # 150x150 features, 22,500 vertices: a tight limit is met with the CSR greedy clique (which
    # stops growing at the limit: on this shared machine, under load, 0.1 s may not be enough
    # for a full greedy clique; 0.5 s is)
    scene = random_scene(150, outlier_ratio=0.5, sigma=0.03, rng=5)
    g = build_association_graph(scene.ref, scene.query)
    t = time.perf_counter()
    r = max_clique(g, time_limit=limit)
    assert time.perf_counter() - t < limit + 0.1
    assert not r.optimal and r.upper_bound >= len(r) >= 1
    assert is_clique(g, r.vertices)
    if limit >= 0.5:
        assert len(r) >= 50


def test_relabelling_invariance(solver):
    # the clique number does not depend on vertex labels (the bitset order is the label order)
    rng = np.random.default_rng(5)
    for G in RANDOM_GRAPHS[10::4]:
        perm = rng.permutation(G.number_of_nodes())
        H = nx.relabel_nodes(G, {v: int(perm[v]) for v in G.nodes})
        H2 = nx.Graph()
        H2.add_nodes_from(sorted(H.nodes))
        H2.add_edges_from(H.edges)
        a, b = max_clique(G, solver=solver), max_clique(H2, solver=solver)
        assert len(a) == len(b) and is_clique(H2, b.nodes)
    r = max_clique(nx.complete_graph(3), solver=solver)
    assert not r.vertices.flags.writeable


@pytest.mark.parametrize("n", [1, 8, 63, 64, 65, 300])
def test_bitsets_match_adjacency(n):
    # the Python-int rows and the uint64 word matrix both hold exactly the CSR adjacency
    from mcsmatch.clique._bitops import _bitsets
    from mcsmatch.clique.base import as_graph as _as_graph

    G = nx.gnp_random_graph(n, 0.3, seed=n)
    g = _as_graph(G)
    rows, words = _bitsets(g.n, g.indptr, g.indices)
    assert len(rows) == n and words.shape == (n, max((n + 63) // 64, 1))
    for v in range(n):
        expected = {int(u) for u in g.indices[g.indptr[v]:g.indptr[v + 1]]}
        assert {u for u in range(n) if (rows[v] >> u) & 1} == expected
        assert rows[v] >> n == 0
        bits = np.unpackbits(words[v].view(np.uint8), bitorder="little")
        assert set(np.flatnonzero(bits).tolist()) == expected


@pytest.mark.parametrize("seed", [3, 60050])
def test_vectorised_greedy_scores_like_the_scan(monkeypatch, seed):
    # the numpy scoring of many candidates picks the same vertex (first maximum) as the big-int
    # scan, so the incumbent does not depend on the switch-over threshold
    import mcsmatch.clique._bitops as clique_mod

    s = random_scene(60, outlier_ratio=0.5, sigma=0.03, rng=seed)
    g = build_association_graph(s.ref, s.query)
    adj, words = clique_mod._bitsets(g.n_vertices, g.indptr, g.indices)
    starts = [int(v) for v in np.argsort(-g.degree, kind="stable")[:8]]
    found = []
    for threshold in (10**9, 0):
        monkeypatch.setattr(clique_mod, "_GREEDY_VECTOR", threshold)
        search = clique_mod._Search(adj, words, np.zeros(g.n_vertices, bool), 0, float("inf"))
        search.greedy(starts, (1 << g.n_vertices) - 1)
        assert is_clique(g, search.best)
        found.append(search.best)
    assert found[0] == found[1] and len(found[0]) >= 20


@pytest.mark.parametrize("seed", range(4))
def test_colour_sort_from_rows_equals_complement_version(seed):
    # the root colouring from the adjacency rows returns the same order and colours as the one
    # from the complemented rows, for every kmin and for a sub-universe
    from mcsmatch.clique._bitops import _bitsets, _colour_sort, _colour_sort_adj
    from mcsmatch.clique.base import as_graph as _as_graph

    G = nx.gnp_random_graph(90, 0.1 + 0.2 * seed, seed=seed)
    g = _as_graph(G)
    adj, _ = _bitsets(g.n, g.indptr, g.indices)
    nadj = [~(a | (1 << v)) for v, a in enumerate(adj)]
    rng = np.random.default_rng(seed)
    for P in ((1 << g.n) - 1, int(sum(1 << int(v) for v in rng.choice(g.n, 50, replace=False)))):
        for kmin in (1, 3, 8, 100):
            expected = _colour_sort(P, nadj, kmin)
            assert _colour_sort_adj(P, adj, kmin) == expected
            order, colours = expected
            assert colours == sorted(colours) and all(c >= kmin for c in colours)


def _identical_points_graph(m: int):
    """The association graph of ``m`` identical points against ``m`` identical points, built
    directly: every distance is 0, so ``(i, j) ~ (k, l)`` iff ``i != k`` and ``j != l`` (the
    complement of the rook's graph; degree ``(m - 1)^2``, the maximum cliques are the ``m!``
    permutations)."""
    from mcsmatch.association import AssociationGraph

    ids = np.arange(m * m, dtype=np.int32).reshape(m, m)
    rows = []
    for i in range(m):
        others = np.delete(ids, i, axis=0)
        for j in range(m):
            rows.append(np.delete(others, j, axis=1).ravel())
    indptr = np.zeros(m * m + 1, dtype=np.int64)
    indptr[1:] = np.cumsum([r.size for r in rows])
    ref, qry = np.divmod(np.arange(m * m), m)
    return AssociationGraph(m * m, ref, qry, indptr, np.concatenate(rows), m, m)


def test_identical_points_graph_is_the_association_graph():
    from mcsmatch.features import FeatureSet

    same = FeatureSet.from_points(np.zeros((7, 2)))
    g = build_association_graph(same, same)
    h = _identical_points_graph(7)
    assert np.array_equal(g.indptr, h.indptr) and np.array_equal(g.indices, h.indices)


@pytest.mark.parametrize("limit", [0.05, 0.5, 1.0])
def test_identical_points_answer_within_the_limit(limit):
    # 60 identical points: 3,600 vertices of degree 3,481 (12.5 million CSR entries). The CSR
    # greedy used to score each candidate by its neighbours among the candidates: 10^7 entries
    # per step, minutes for 100 points. It must now return within its limit, with a full clique
    # CPU time, not wall: the limit is a wall-clock deadline, so the search's CPU time is at
    # most the limit plus what it spends between clock checks; on a loaded machine the wall
    # time also counts the time other processes ran (it failed this bound at load 9), while
    # a search that ignored the limit would spend minutes of CPU either way.
    g = _identical_points_graph(60)
    t = time.process_time()
    r = max_clique(g, time_limit=limit)
    cpu = time.process_time() - t
    assert cpu < limit + 0.3, cpu
    assert is_clique(g, r.vertices) and len(r) >= 10
    assert r.optimal == (len(r) == 60)         # 60 = the number of ref features


def test_registry():
    from mcsmatch.clique import backends
    from mcsmatch.clique.base import get_backend, register

    assert set(backends()) <= set(SOLVERS) and SOLVERS[0] == "auto"
    with pytest.raises(ValueError, match="already registered"):
        register("bitset")(lambda g, **kw: ([], True, 0, {}))
    with pytest.raises(ValueError, match="valid solvers: auto, bitset"):
        get_backend("nope")


def _map_scale_graph(n_scan: int, n_map: int, mean_degree: int, planted: int, seed: int):
    """A sparse association graph of global-localisation size: every pair (scan feature i, map
    feature j), ``n_scan * n_map`` vertices, random consistency edges (mean degree
    ``mean_degree``) between pairs of distinct scan and map features, and a planted clique of
    ``planted`` pairs with distinct scan and map features (the true correspondences).
    Built directly in CSR, without any dense structure."""
    from mcsmatch.association import AssociationGraph

    rng = np.random.default_rng(seed)
    n = n_scan * n_map
    m = n * mean_degree // 2
    a, b = rng.integers(0, n, m), rng.integers(0, n, m)
    truth = rng.choice(n_scan, planted, replace=False) * n_map \
        + rng.choice(n_map, planted, replace=False)
    ka, kb = np.triu_indices(planted, 1)
    a, b = np.concatenate([a, truth[ka]]), np.concatenate([b, truth[kb]])
    keep = (a // n_map != b // n_map) & (a % n_map != b % n_map)   # one-to-one structure
    a, b = a[keep], b[keep]
    keys = np.sort(np.concatenate([a * n + b, b * n + a]))
    keys = keys[np.concatenate(([True], keys[1:] != keys[:-1]))]
    rows = keys // n
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=n), out=indptr[1:])
    ref, qry = np.divmod(np.arange(n), n_map)
    g = AssociationGraph(n, ref, qry, indptr, (keys - rows * n).astype(np.int32), n_scan, n_map)
    return g, np.sort(truth)


@needs_kernel
@pytest.mark.slow
@pytest.mark.parametrize(("n_map", "planted"), [(10_000, 30), (10_000, 20), (20_000, 20)])
def test_map_scale_sparse_graph_within_a_second(n_map, planted):
    # 30 scan features against a map of 10,000 / 20,000: 3 x 10^5 and 6 x 10^5 vertices, mean
    # degree 20 (1.2 x 10^6 in benchmarks/bench_clique.py: building that graph takes too long
    # for a test). No dense n x n structure may be built (11 GB / 45 GB); the planted clique
    # must come back, proven maximum, within the 1 s limit
    g, truth = _map_scale_graph(30, n_map, 20, planted, seed=n_map + planted)
    t = time.perf_counter()
    r = max_clique(g, time_limit=1.0)
    wall = time.perf_counter() - t
    assert wall < 1.0 + 0.2, wall
    assert np.array_equal(r.vertices, truth)
    assert r.optimal and r.solver == "native" and not r.stats["global_bitsets"]


@needs_kernel
@pytest.mark.parametrize("budget", [0, None])
@pytest.mark.parametrize(("n", "outliers"), [(30, 0.5), (60, 0.5), (60, 0.75)])
def test_kernel_and_fallback_agree(monkeypatch, budget, n, outliers):
    # the compiled kernel (with global bitsets when the search needs them, and on the CSR rows
    # alone: budget 0) and the pure-Python fallback find cliques of the same, proven maximum size
    import mcsmatch.clique.native as native

    if budget is not None:
        monkeypatch.setattr(native, "BITSET_BUDGET", budget)
    scene = random_scene(n, outlier_ratio=outliers, sigma=0.03, rng=n + int(100 * outliers))
    g = build_association_graph(scene.ref, scene.query)
    a = max_clique(g, solver="native")
    b = max_clique(g, solver="bitset")
    assert a.optimal and b.optimal and len(a) == len(b)
    assert is_clique(g, a.vertices)
    # the bitsets are built when the top-level search first needs them: never with budget 0,
    # and not when the colouring already proves the greedy clique maximum
    assert a.stats["global_bitsets"] == (budget is None and a.stats["high_colour_vertices"] > 0)
    truth = {tuple(c) for c in scene.correspondences.tolist()}
    assert len(truth & {tuple(c) for c in g.correspondences(a.vertices).tolist()}) \
        >= 0.9 * len(truth)


@needs_kernel
def test_kernel_csr_path_matches_networkx(monkeypatch):
    import mcsmatch.clique.native as native

    monkeypatch.setattr(native, "BITSET_BUDGET", 0)
    for G in RANDOM_GRAPHS:
        r = max_clique(G, solver="native")
        assert len(r) == _omega(G) and r.optimal and not r.stats.get("global_bitsets", False)
