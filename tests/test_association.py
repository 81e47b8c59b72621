"""Association graph: brute-force agreement, one-to-one structure, CSR form, degenerate input."""

from __future__ import annotations

import itertools
import math
import time

import numpy as np
import pytest

from mcsmatch.association import AssociationGraph, AssociationParams, build_association_graph
from mcsmatch.clique import max_clique
from mcsmatch.errors import ScanError
from mcsmatch.features import FeatureSet, PointKind
from mcsmatch.geometry import Pose2D
from mcsmatch.synthetic import random_scene


# ----------------------------------------------------------------------------------------------
# brute-force reference: O((n m)^2) over every pair of candidate correspondences
# ----------------------------------------------------------------------------------------------
def _relation(fs: FeatureSet, a: int, b: int, line_relation: str = "acute"):
    """("pp", distance) / ("pl", signed distance) / ("ll", angle...) between features a, b."""
    p = fs.n_points
    if a < p and b < p:
        return "pp", float(np.hypot(*(fs.points[a] - fs.points[b])))
    if a >= p and b >= p:
        if line_relation == "oriented":  # signed normal angle b - a, separation
            d = math.remainder(fs.line_alpha[b - p] - fs.line_alpha[a - p], 2 * math.pi)
            ra, rb = fs.line_rho[a - p], fs.line_rho[b - p]
            return "ll", (d, rb - ra if math.cos(d) > 0 else rb + ra)
        t = abs(fs.line_alpha[a - p] - fs.line_alpha[b - p]) % math.pi
        return "ll", min(t, math.pi - t)
    if a >= p:
        a, b = b, a
    n = np.array([math.cos(fs.line_alpha[b - p]), math.sin(fs.line_alpha[b - p])])
    return "pl", float(fs.line_rho[b - p] - fs.points[a] @ n)


def _lines_agree(dr, dq, prm: AssociationParams) -> bool:
    if prm.line_relation == "acute":
        return abs(dr - dq) <= prm.angle_tolerance
    (ar, sr), (aq, sq) = dr, dq
    if abs(math.remainder(ar - aq, 2 * math.pi)) > prm.angle_tolerance:
        return False
    if abs(math.sin(ar)) <= math.sin(prm.parallel_angle):
        return abs(sr - sq) <= prm.line_separation_tolerance
    return True


def _brute_force(ref: FeatureSet, query: FeatureSet, prm: AssociationParams):
    def kind(fs, i):
        if i >= fs.n_points:
            return "line"
        return "edge" if fs.point_kinds[i] == PointKind.EDGE else "point"

    n_r = ref.n_points + (ref.n_lines if prm.use_lines else 0)
    n_q = query.n_points + (query.n_lines if prm.use_lines else 0)
    verts = []
    for i in range(n_r):
        for k in range(n_q):
            ki, kk = kind(ref, i), kind(query, k)
            if (ki == "line") != (kk == "line"):
                continue
            if ki != "line" and ki != kk and not prm.allow_edge_point:
                continue
            verts.append((i, k))
    edges = set()
    for (a, (i, k)), (b, (j, l)) in itertools.combinations(enumerate(verts), 2):
        if i == j or k == l:
            continue
        rk, dr = _relation(ref, i, j, prm.line_relation)
        qk, dq = _relation(query, k, l, prm.line_relation)
        assert rk == qk
        if rk == "pp":
            tol = prm.distance_tolerance + prm.distance_tolerance_rate * (dr + dq) / 2
            ok = abs(dr - dq) <= tol
        elif rk == "pl":
            ok = abs(dr - dq) <= prm.point_line_tolerance
        else:
            ok = _lines_agree(dr, dq, prm)
        if ok:
            edges.add((a, b))
    return verts, edges


def _edges(g: AssociationGraph) -> set[tuple[int, int]]:
    return {tuple(e) for e in g.edge_list().tolist()}


def _check_csr(g: AssociationGraph) -> None:
    n = g.n_vertices
    assert g.indptr.shape == (n + 1,) and g.indptr[0] == 0 and g.indptr[-1] == g.indices.size
    rows = np.repeat(np.arange(n), g.degree)
    assert not np.any(rows == g.indices), "self loop"
    for v in range(n):
        nb = g.neighbours(v)
        assert np.all(np.diff(nb) > 0), "row not sorted / duplicate"
    fwd = set(zip(rows.tolist(), g.indices.tolist()))
    assert fwd == {(b, a) for a, b in fwd}, "not symmetric"
    # one-to-one: no edge between vertices sharing a ref or a query feature
    assert not np.any(g.ref_feature[rows] == g.ref_feature[g.indices])
    assert not np.any(g.query_feature[rows] == g.query_feature[g.indices])


@pytest.mark.parametrize("line_relation", ["acute", "oriented"])
@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("n_lines", [0, 3])
def test_edges_match_brute_force(seed, n_lines, line_relation):
    scene = random_scene(7, outlier_ratio=0.3, sigma=0.05, n_lines=n_lines, rng=seed)
    # loose tolerances so that every relation kind produces both edges and non-edges
    prm = AssociationParams(distance_tolerance=0.4, point_line_tolerance=0.4,
                            angle_tolerance=math.radians(10), line_relation=line_relation,
                            parallel_angle=math.radians(60))
    g = build_association_graph(scene.ref, scene.query, prm)
    verts, edges = _brute_force(scene.ref, scene.query, prm)
    assert list(zip(g.ref_feature.tolist(), g.query_feature.tolist())) == verts
    assert _edges(g) == edges
    assert len(edges) > 0
    _check_csr(g)
    if n_lines:
        # all three relation kinds are present among the edges
        lines_r = g.ref_feature >= scene.ref.n_points
        e = g.edge_list()
        kinds = {int(lines_r[a]) + int(lines_r[b]) for a, b in e}
        # (with parallel_angle 60 degrees the oriented separation test rejects the few line
        # pairs here; the corridor test below covers oriented line-line edges)
        assert kinds == {0, 1, 2} if line_relation == "acute" else {0, 1} <= kinds


def test_edge_point_kinds_and_use_lines():
    scene = random_scene(6, outlier_ratio=0.0, sigma=0.02, n_lines=2, rng=7)
    kinds_r = np.array([0, 1, 0, 1, 0, 0], dtype=np.int8)
    kinds_q = np.array([1, 0, 0, 0, 1, 0], dtype=np.int8)
    ref = FeatureSet.from_arrays(points=scene.ref.points, point_kinds=kinds_r,
                                 line_rho=scene.ref.line_rho, line_alpha=scene.ref.line_alpha)
    query = FeatureSet.from_arrays(points=scene.query.points, point_kinds=kinds_q,
                                   line_rho=scene.query.line_rho,
                                   line_alpha=scene.query.line_alpha)
    for prm in (AssociationParams(allow_edge_point=False),
                AssociationParams(allow_edge_point=True, use_lines=False),
                AssociationParams(allow_edge_point=False, use_lines=False)):
        g = build_association_graph(ref, query, prm)
        verts, edges = _brute_force(ref, query, prm)
        assert list(zip(g.ref_feature.tolist(), g.query_feature.tolist())) == verts
        assert _edges(g) == edges
        _check_csr(g)
        if not prm.allow_edge_point:
            pts = g.ref_feature < ref.n_points
            assert np.all(kinds_r[g.ref_feature[pts]] == kinds_q[g.query_feature[pts]])
        if not prm.use_lines:
            assert g.ref_feature.max() < ref.n_points


def test_distance_tolerance_boundary():
    prm = AssociationParams(distance_tolerance=0.1, distance_tolerance_rate=0.02)
    ref = FeatureSet.from_points([[0.0, 0.0], [10.0, 0.0]])
    # tol = 0.1 + 0.02 * (10 + 10 + delta) / 2 ~= 0.3 + 0.01 delta
    inside = FeatureSet.from_points([[0.0, 0.0], [10.29, 0.0]])
    outside = FeatureSet.from_points([[0.0, 0.0], [10.32, 0.0]])
    assert build_association_graph(ref, inside, prm).n_edges == 2     # (0,0)-(1,1), (0,1)-(1,0)
    assert build_association_graph(ref, outside, prm).n_edges == 0


def test_point_line_distance_is_signed():
    # a point 1 m in front of a wall vs a point 1 m behind it: same |distance|, opposite sign
    line = dict(line_rho=[3.0], line_alpha=[0.0])
    ref = FeatureSet.from_arrays(points=[[2.0, 0.0]], **line)
    same_side = FeatureSet.from_arrays(points=[[2.0, 5.0]], **line)
    other_side = FeatureSet.from_arrays(points=[[4.0, 0.0]], **line)
    assert build_association_graph(ref, same_side).n_edges == 1
    assert build_association_graph(ref, other_side).n_edges == 0


def test_line_angle_is_acute():
    ref = FeatureSet.from_arrays(line_rho=[1.0, 1.0], line_alpha=[0.0, math.radians(10)])
    # 170 degrees between the normals is a 10 degree acute angle between the lines
    query = FeatureSet.from_arrays(line_rho=[1.0, 2.0], line_alpha=[0.5, 0.5 + math.radians(170)])
    far = FeatureSet.from_arrays(line_rho=[1.0, 2.0], line_alpha=[0.5, 0.5 + math.radians(30)])
    acute = AssociationParams(line_relation="acute")
    assert build_association_graph(ref, query, acute).n_edges == 2
    assert build_association_graph(ref, far, acute).n_edges == 0


def test_oriented_lines_tell_parallel_walls_apart():
    # a corridor: two parallel walls 1 m and 3 m to the left, one 2 m to the right
    ref = FeatureSet.from_arrays(line_rho=[1.0, 3.0, 2.0],
                                 line_alpha=[math.pi / 2] * 2 + [-math.pi / 2])
    moved = ref.transformed(Pose2D(0.5, -0.4, 0.2))
    oriented = build_association_graph(ref, moved)
    acute = build_association_graph(ref, moved, AssociationParams(line_relation="acute"))
    # acute angles: every pair of lines matches every other pair (all angles 0)
    assert acute.n_edges == 36 - 9 - 9  # 9 vertices; pairs not sharing a feature
    # oriented: far fewer consistent pairs (an anti-parallel pair alone stays symmetric: the
    # swap is a half turn), and the true correspondences are the one maximum clique
    assert oriented.n_edges < acute.n_edges // 3
    best = max_clique(oriented)
    assert len(best) == 3 and best.optimal
    assert oriented.correspondences(best.vertices).tolist() == [[0, 0], [1, 1], [2, 2]]
    with pytest.raises(ValueError, match="line_relation"):
        AssociationParams(line_relation="signed")


def test_rigid_motion_invariance():
    scene = random_scene(12, outlier_ratio=0.25, sigma=0.03, n_lines=3, rng=3)
    g = build_association_graph(scene.ref, scene.query)
    moved = scene.query.transformed(Pose2D(5.0, -3.0, 2.0))
    g2 = build_association_graph(scene.ref, moved)
    assert _edges(g) == _edges(g2)


def test_true_correspondences_form_a_clique():
    scene = random_scene(20, outlier_ratio=0.5, sigma=0.0, n_lines=3, rng=11)
    g = build_association_graph(scene.ref, scene.query)
    vid = {(r, q): v for v, (r, q) in enumerate(zip(g.ref_feature.tolist(),
                                                     g.query_feature.tolist()))}
    ids = [vid[tuple(c)] for c in scene.correspondences.tolist()]
    for a, b in itertools.combinations(ids, 2):
        assert b in g.neighbours(a)


def test_empty_and_single_feature():
    empty = FeatureSet.empty()
    one = FeatureSet.from_points([[1.0, 2.0]])
    for a, b in ((empty, empty), (empty, one), (one, empty)):
        g = build_association_graph(a, b)
        assert g.n_vertices == 0 and g.n_edges == 0 and g.density == 0.0
        _check_csr(g)
    g = build_association_graph(one, one)
    assert g.n_vertices == 1 and g.n_edges == 0
    assert g.correspondences([0]).tolist() == [[0, 0]]


def test_identical_features():
    # every pairwise distance is 0: every (i,k)-(j,l) with i != j and k != l is an edge
    n, m = 4, 5
    g = build_association_graph(FeatureSet.from_points(np.zeros((n, 2))),
                                FeatureSet.from_points(np.ones((m, 2))))
    assert g.n_vertices == n * m
    assert g.n_edges == n * (n - 1) * m * (m - 1) // 2
    _check_csr(g)


def test_graph_accessors_and_networkx():
    scene = random_scene(8, outlier_ratio=0.25, rng=5)
    g = build_association_graph(scene.ref, scene.query)
    assert g.n_vertices == 64
    assert g.degree.sum() == 2 * g.n_edges
    assert math.isclose(g.density, 2 * g.n_edges / (64 * 63))
    G = g.to_networkx()
    assert G.number_of_nodes() == 64 and G.number_of_edges() == g.n_edges
    assert {tuple(sorted(e)) for e in G.edges()} == _edges(g)
    assert G.nodes[10]["ref"] == g.ref_feature[10] and G.nodes[10]["query"] == g.query_feature[10]
    ref_g, query_g = g.groups
    assert ref_g is g.ref_feature and query_g is g.query_feature
    with pytest.raises(IndexError):
        g.neighbours(64)
    with pytest.raises(IndexError):
        g.correspondences([70])
    assert not g.indices.flags.writeable and not g.indptr.flags.writeable


def test_bad_input():
    fs = FeatureSet.from_points([[0.0, 0.0]])
    with pytest.raises(TypeError):
        build_association_graph(np.zeros((3, 2)), fs)
    with pytest.raises(TypeError):
        build_association_graph(fs, fs, {"distance_tolerance": 0.1})
    with pytest.raises(ValueError, match="distance_tolerance"):
        AssociationParams(distance_tolerance=-0.1)
    with pytest.raises(ValueError, match="angle_tolerance"):
        AssociationParams(angle_tolerance=float("nan"))
    with pytest.raises(ValueError, match="rate"):
        AssociationParams(distance_tolerance_rate=1.5)
    with pytest.raises(ScanError, match="indices"):
        AssociationGraph(n_vertices=2, ref_feature=[0, 1], query_feature=[0, 1],
                         indptr=[0, 1, 2], indices=[1, 5])
    with pytest.raises(ScanError, match="indptr"):
        AssociationGraph(n_vertices=2, ref_feature=[0, 1], query_feature=[0, 1],
                         indptr=[0, 1], indices=[1])


def test_sparse_size_at_100x100():
    # the build must stay sparse: memory ~ edges, never (n m)^2 (10^8 pairs here)
    scene = random_scene(100, outlier_ratio=0.5, sigma=0.03, rng=2)
    g = build_association_graph(scene.ref, scene.query)
    assert g.n_vertices == 10_000
    assert 0.005 < g.density < 0.06
    assert g.indices.dtype == np.int32


def test_incompatible_point_kinds_with_many_lines():
    # one incompatible point pair and many line vertices: no vertex id may be invalid
    scene = random_scene(3, outlier_ratio=0.0, sigma=0.0, n_lines=6, rng=9)
    ref = FeatureSet.from_arrays(points=scene.ref.points, point_kinds=[0, 0, 1],
                                 line_rho=scene.ref.line_rho, line_alpha=scene.ref.line_alpha)
    query = FeatureSet.from_arrays(points=scene.query.points, point_kinds=[0, 0, 0],
                                   line_rho=scene.query.line_rho,
                                   line_alpha=scene.query.line_alpha)
    prm = AssociationParams(allow_edge_point=False)
    g = build_association_graph(ref, query, prm)
    verts, edges = _brute_force(ref, query, prm)
    assert g.n_vertices == len(verts) == 6 + 36
    assert _edges(g) == edges
    _check_csr(g)


@pytest.mark.parametrize("native", [False, True], ids=["numpy", "compiled"])
@pytest.mark.parametrize("n", [7, 300, 46_341])
def test_csr_from_edges_matches_reference(n, native, monkeypatch):
    # 46,341^2 >= 2^31 takes the int64-key path of the numpy code; the others the int32 one
    import mcsmatch.association as assoc
    from mcsmatch.association import _csr_from_edges

    if native and assoc._native_csr is None:
        pytest.skip("compiled kernel not built")
    monkeypatch.setattr(assoc, "USE_NATIVE", native)

    rng = np.random.default_rng(n)
    pairs = {tuple(sorted(p)) for p in rng.integers(0, n, size=(400, 2)).tolist() if p[0] != p[1]}
    edges = np.array(sorted(pairs), dtype=np.int32)
    half = edges.shape[0] // 2
    us = [edges[:half, 1], edges[half:, 0]]          # mixed orientations, two chunks
    vs = [edges[:half, 0], edges[half:, 1]]
    indptr, indices = _csr_from_edges(n, us, vs)
    rows: list[list[int]] = [[] for _ in range(n)]
    for a, b in pairs:
        rows[a].append(b)
        rows[b].append(a)
    assert indptr.dtype == np.int64 and indptr.shape == (n + 1,)
    assert indices.dtype == np.int32
    expected = np.array([c for r in rows for c in sorted(r)], dtype=np.int64)
    np.testing.assert_array_equal(indptr, np.concatenate([[0], np.cumsum([len(r) for r in rows])]))
    np.testing.assert_array_equal(indices, expected)
    empty_ptr, empty_idx = _csr_from_edges(n, [], [])
    assert empty_ptr.shape == (n + 1,) and not empty_ptr.any() and empty_idx.size == 0


# --- issue 10: a documented memory budget, exact edge estimate, sparse construction ----------
def test_edge_estimate_is_exact_for_points_and_bounds_lines():
    from mcsmatch.association import estimate_association_edges
    from mcsmatch.synthetic import random_scene

    for seed, n_lines in ((1, 0), (2, 0), (3, 4)):
        s = random_scene(40, outlier_ratio=0.5, n_lines=n_lines, rng=seed)
        est = estimate_association_edges(s.ref, s.query)
        real = build_association_graph(s.ref, s.query).n_edges
        assert est == real if n_lines == 0 else est >= real


def test_over_budget_graph_is_refused_before_allocating():
    from mcsmatch.errors import ResourceLimitError

    same = FeatureSet.from_points(np.ones((300, 2)))       # every pair matches every pair
    with pytest.raises(ResourceLimitError, match=r"about 4,023,045,000 edges.*memory_budget"):
        build_association_graph(same, same)
    small = AssociationParams(memory_budget=1000)
    a = FeatureSet.from_points([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0], [5.0, 5.0]])
    with pytest.raises(ResourceLimitError, match="1 MiB|0 MiB"):
        build_association_graph(a, a, small)
    with pytest.raises(ValueError, match="memory_budget"):
        AssociationParams(memory_budget=0)


def test_kdtree_pairs_of_a_large_map_give_the_same_graph(monkeypatch):
    """A map of many points: its pairs come from a KD-tree bounded by the scan's longest pair."""
    import mcsmatch.association as assoc

    rng = np.random.default_rng(8)
    world = rng.uniform(0, 60, (700, 2))
    scan = FeatureSet.from_points(world[np.hypot(*(world - 30).T) < 6] - 30)  # a local view
    ref = FeatureSet.from_points(world - 30)
    sparse = build_association_graph(ref, scan)
    monkeypatch.setattr(assoc, "_KDTREE_PAIRS", 10**12)   # all pairs, the plain way
    dense = build_association_graph(ref, scan)
    assert sparse.n_edges == dense.n_edges > 0
    assert np.array_equal(sparse.indptr, dense.indptr)
    assert np.array_equal(sparse.indices, dense.indices)


@pytest.mark.skipif(not __import__("mcsmatch.association").association.USE_NATIVE,
                    reason="compiled kernel not built")
def test_compiled_and_numpy_construction_give_the_same_graph(monkeypatch):
    """The compiled point-edge join and CSR assembly reproduce the numpy code array for array:
    random scenes, points with lines, incompatible point kinds, coincident points."""
    import mcsmatch.association as assoc

    rng = np.random.default_rng(10)
    cases = [(random_scene(n, outlier_ratio=o, rng=n + int(10 * o)).ref,
              random_scene(n, outlier_ratio=o, rng=n + int(10 * o)).query, None)
             for n in (3, 30, 60) for o in (0.0, 0.5, 0.75)]
    for _ in range(12):
        def features():
            k = int(rng.integers(0, 40))
            return FeatureSet.from_arrays(points=rng.uniform(-10, 10, (k, 2)),
                                          point_kinds=rng.integers(0, 2, k),
                                          line_rho=rng.uniform(0, 5, 4),
                                          line_alpha=rng.uniform(-3, 3, 4))
        cases.append((features(), features(),
                      AssociationParams(allow_edge_point=bool(rng.integers(0, 2)))))
    same = FeatureSet.from_points(np.ones((12, 2)))
    cases.append((same, same, None))
    n_edges = 0
    for ref, query, prm in cases:
        monkeypatch.setattr(assoc, "USE_NATIVE", True)
        fast = build_association_graph(ref, query, prm)
        monkeypatch.setattr(assoc, "USE_NATIVE", False)
        slow = build_association_graph(ref, query, prm)
        for name in ("ref_feature", "query_feature", "indptr", "indices"):
            a, b = getattr(fast, name), getattr(slow, name)
            assert a.dtype == b.dtype and np.array_equal(a, b), name
        n_edges += fast.n_edges
    assert n_edges > 10_000


def test_given_edge_count_is_used_by_the_budget_check_and_the_matcher_counts_once(monkeypatch):
    """The MCS matcher sizes the graph at most once (none when the O(1) bound already fits the
    budget, as at 30 x 30 points; else the exact count) and hands that size to the build."""
    import mcsmatch.association as assoc
    import mcsmatch.matching.mcs as mcs
    from mcsmatch.errors import ResourceLimitError
    from mcsmatch.synthetic import random_scene

    a = FeatureSet.from_points([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0]])
    with pytest.raises(ResourceLimitError):   # a count over the budget is refused as such
        build_association_graph(a, a, n_edges=10**9)
    calls = []
    real = assoc.estimate_association_edges

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(assoc, "estimate_association_edges", counting)
    monkeypatch.setattr(mcs, "estimate_association_edges", counting)
    matcher = mcs.MCSMatcher()
    matcher.warm_up()   # the first match of a process also matches a warm-up scene
    for n, expected in ((30, 0), (100, 2)):   # 100 points: a 64-point sample, then the count
        calls.clear()
        s = random_scene(n, outlier_ratio=0.5, sigma=0.03, rng=n)
        r = matcher.match(s.ref, s.query)
        assert r and len(calls) == expected, (n, len(calls))


@pytest.mark.parametrize("native", [True, False], ids=["compiled", "numpy"])
def test_deadline_chunks_give_the_same_graph_or_a_marked_subgraph(native, monkeypatch):
    """Under a deadline the point-point join goes in chunks (the same graph when there is
    time) and stops at it: then the graph keeps a subset of the edges and says so."""
    import mcsmatch.association as assoc

    if native and not assoc.USE_NATIVE:
        pytest.skip("compiled kernel not built")
    monkeypatch.setattr(assoc, "USE_NATIVE", native)
    s = random_scene(60, outlier_ratio=0.5, rng=12)
    full = build_association_graph(s.ref, s.query)
    monkeypatch.setattr(assoc, "EDGES_PER_CHUNK", 5_000)       # many chunks
    chunked = build_association_graph(s.ref, s.query, deadline=time.perf_counter() + 60.0)
    assert full.complete and chunked.complete and full.n_edges > 50_000
    for name in ("ref_feature", "query_feature", "indptr", "indices"):
        assert np.array_equal(getattr(full, name), getattr(chunked, name)), name
    late = build_association_graph(s.ref, s.query, deadline=time.perf_counter() - 1.0)
    assert not late.complete and late.n_vertices == full.n_vertices
    assert late.n_edges < full.n_edges
    _check_csr(late)
    assert _edges(late) <= _edges(full)       # a subgraph: its cliques are cliques of the full
