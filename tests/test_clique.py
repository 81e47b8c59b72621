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
BACKENDS = ["bitset", "cpsat", "networkx",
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
@pytest.mark.parametrize("backend", ["bitset", "cpsat", "networkx"])
def test_time_limit_on_hard_instance(backend):
    G = nx.gnp_random_graph(200, 0.9, seed=1)
    limit = 0.3
    t = time.perf_counter()
    r = max_clique(G, solver=backend, time_limit=limit)
    wall = time.perf_counter() - t
    assert wall < limit + 0.25, wall          # a few ms plus solver start-up
    assert not r.optimal
    assert len(r) >= 20 and is_clique(G, r.nodes)
    assert r.upper_bound is not None and r.upper_bound >= len(r)


def test_bitset_anytime_bound_is_valid():
    G = nx.gnp_random_graph(60, 0.8, seed=3)
    exact = _omega(G)
    r = max_clique(G, solver="bitset", time_limit=0.002)
    assert len(r) <= exact <= r.upper_bound


def test_auto_is_bitset_and_deterministic():
    scene = random_scene(30, outlier_ratio=0.5, sigma=0.03, rng=4)
    g = build_association_graph(scene.ref, scene.query)
    a = max_clique(g)
    b = max_clique(g)
    assert a.solver == "bitset" and np.array_equal(a.vertices, b.vertices)
    assert len(a) >= 15 and a.optimal
    assert isinstance(a, CliqueResult) and a.elapsed > 0 and "reduced_vertices" in a.stats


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
    assert max_clique(nx.complete_graph(3)).solver == "bitset"


def test_solvers_tuple():
    assert SOLVERS == ("auto", "bitset", "cpsat", "networkx", "igraph")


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
    g = _identical_points_graph(60)
    t = time.perf_counter()
    r = max_clique(g, time_limit=limit)
    wall = time.perf_counter() - t
    assert wall < limit + 0.3, wall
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
