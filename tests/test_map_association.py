"""Scan-to-map association (issue 10 item 5): the sparse graph, its exact limit, localisation."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

import mcsmatch.association as assoc
import mcsmatch.map_association as mapa
from mcsmatch.association import AssociationParams, build_association_graph
from mcsmatch.errors import ResourceLimitError
from mcsmatch.features import FeatureSet
from mcsmatch.geometry import Pose2D
from mcsmatch.map_association import (
    MapAssociationParams,
    MapMatcher,
    build_map_association_graph,
    match_to_map,
    triangle_support,
)


def map_scene(n_map: int, n_scan: int = 30, outliers: float = 0.5, density: float = 0.075,
              sigma: float = 0.03, rng: int = 0):
    """A random map and a scan of it: ``n_map`` points uniform in a square at ``density`` points
    per m^2 (that of the benchmark scenes: 30 points in a 20 m square); the scan sees the
    ``n_scan (1 - outliers)`` map points nearest a random sensor pose in the middle of the map,
    in its own frame, with ``sigma`` noise, plus ``n_scan outliers`` clutter points in the same
    disc; shuffled. Returns ``(map FeatureSet, scan FeatureSet, T_map_scan, {scan i: map a})``.
    """
    g = np.random.default_rng(rng)
    side = math.sqrt(n_map / density)
    world = g.uniform(0.0, side, (n_map, 2))
    centre = g.uniform(0.3 * side, 0.7 * side, 2)
    n_in = n_scan - int(round(outliers * n_scan))
    dist = np.hypot(*(world - centre).T)
    seen = np.argsort(dist, kind="stable")[:n_in]
    radius = float(dist[seen].max())
    T = Pose2D(float(centre[0]), float(centre[1]), float(g.uniform(-math.pi, math.pi)))
    inliers = T.inv().apply(world[seen]) + g.normal(0.0, sigma, (n_in, 2))
    r = radius * np.sqrt(g.uniform(0.0, 1.0, n_scan - n_in))
    t = g.uniform(0.0, 2 * math.pi, n_scan - n_in)
    scan = np.vstack([inliers, np.column_stack([r * np.cos(t), r * np.sin(t)])])
    perm = g.permutation(n_scan)
    truth = {int(np.flatnonzero(perm == k)[0]): int(seen[k]) for k in range(n_in)}
    return FeatureSet.from_points(world), FeatureSet.from_points(scan[perm]), T, truth


def _same_graph(a, b) -> None:
    for name in ("ref_feature", "query_feature", "indptr", "indices"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and np.array_equal(x, y), name


@pytest.mark.parametrize("native", [True, False], ids=["compiled", "numpy"])
def test_without_pruning_it_is_the_dense_association_graph(native, monkeypatch):
    """min_support=0: every candidate, and exactly the edges of build_association_graph."""
    if native and not assoc.USE_NATIVE:
        pytest.skip("compiled kernel not built")
    monkeypatch.setattr(assoc, "USE_NATIVE", native)
    monkeypatch.setattr(mapa, "_NUMPY_EDGE_CHUNK", 997)   # several chunks on the numpy path
    world, scan, _, _ = map_scene(400, n_scan=20, rng=4)
    sparse = build_map_association_graph(world, scan, MapAssociationParams(min_support=0))
    dense = build_association_graph(world, scan, AssociationParams(use_lines=False))
    assert sparse.n_vertices == 400 * 20 and sparse.n_edges == dense.n_edges > 1000
    _same_graph(sparse, dense)
    # under a (distant) deadline the join goes in chunks on both paths: the same graph
    monkeypatch.setattr(mapa, "_EDGE_CHUNK_CELLS", 5_000)
    chunked = build_map_association_graph(world, scan, MapAssociationParams(min_support=0),
                                          deadline=time.perf_counter() + 60.0)
    assert chunked.complete
    _same_graph(chunked, dense)


@pytest.mark.skipif(mapa._native_triangle_support is None, reason="compiled kernel not built")
def test_compiled_triangle_support_equals_the_numpy_code(monkeypatch):
    for seed, outliers in ((1, 0.5), (2, 0.0), (3, 0.75)):
        world, scan, _, _ = map_scene(800, outliers=outliers, rng=seed)
        monkeypatch.setattr(mapa, "USE_NATIVE_SUPPORT", True)
        fast = triangle_support(world, scan)
        monkeypatch.setattr(mapa, "USE_NATIVE_SUPPORT", False)
        slow = triangle_support(world, scan)
        assert fast.shape == (800, 30) and fast.sum() > 100
        np.testing.assert_array_equal(fast, slow)


def test_true_correspondences_are_supported_and_random_ones_rarely():
    world, scan, _, truth = map_scene(3000, rng=5)
    support = triangle_support(world, scan)
    true = np.array([support[a, i] for i, a in truth.items()])
    mask = np.ones(support.shape, dtype=bool)
    for i, a in truth.items():
        mask[a, i] = False
    assert np.mean(true >= 1) >= 0.8            # 15 inliers among 15 outliers
    assert np.mean(support[mask] >= 1) < 0.4    # measured 0.26-0.28 on such maps
    assert np.median(true) > 10 * np.median(support[mask]) or np.median(support[mask]) == 0


@pytest.mark.parametrize("n_map", [1000, 3000])
def test_scan_is_localised_in_a_map_of_thousands(n_map):
    # correctness, not speed (benchmarks/bench_map.py times it): a limit that neither a loaded
    # machine nor the numpy fallback (no compiled kernel; 1-3 s here) runs into
    world, scan, T, truth = map_scene(n_map, rng=n_map + 1)
    result = match_to_map(scan, world, time_limit=30.0)
    assert result, result.reason
    assert result.T_ref_query.isclose(T, atol=0.1, atol_theta=0.02)
    pairs = {(int(a), int(i)) for a, i in result.correspondences}
    assert len(pairs & {(a, i) for i, a in truth.items()}) >= 12    # of 15 inliers
    assert result.n_matched <= 16 and result.nfa < 1e-3
    graph = result.info["map_graph"]
    assert graph["vertices"] < 0.4 * graph["candidates"]          # pruned, not dense
    assert result.optimal is False                                # optimal on the pruned graph


def test_a_scan_from_elsewhere_is_rejected():
    world, _, _, _ = map_scene(3000, rng=7)
    _, elsewhere, _, _ = map_scene(3000, rng=8)        # another random world
    result = match_to_map(elsewhere, world)
    assert not result
    assert result.T_ref_query is None or result.chance or result.n_matched < 3


def test_prediction_gates_the_pose():
    world, scan, T, _ = map_scene(1000, rng=9)
    assert match_to_map(scan, world, predicted=T)
    far = T @ Pose2D(3.0, 0.0, 0.0)
    result = match_to_map(scan, world, predicted=far)
    assert not result and "gate" in result.reason


def test_memory_budget_is_refused_with_resource_limit_error():
    world, scan, _, _ = map_scene(3000, rng=10)
    tight = MapAssociationParams(association=AssociationParams(memory_budget=2**20))
    with pytest.raises(ResourceLimitError, match="memory budget of 1 MiB"):
        build_map_association_graph(world, scan, tight)
    with pytest.raises(ResourceLimitError, match="memory_budget"):
        match_to_map(scan, world, memory_budget=2**20)


def test_degenerate_maps_and_scans_have_defined_outcomes():
    world, scan, _, _ = map_scene(500, rng=11)
    empty = FeatureSet.from_points(np.empty((0, 2)))
    assert build_map_association_graph(empty, scan).n_vertices == 0
    assert build_map_association_graph(world, empty).n_vertices == 0
    assert not match_to_map(empty, world) and not match_to_map(scan, empty)
    two = FeatureSet.from_points(scan.points[:2])
    assert not match_to_map(two, world)                 # fewer than 3 usable features
    same = FeatureSet.from_points(np.ones((200, 2)))    # every map point at one place
    g = build_map_association_graph(same, scan)
    assert g.n_edges == 0
    result = match_to_map(scan, same)
    assert not result


def test_parameters_are_validated():
    with pytest.raises(ValueError, match="neighbours"):
        MapAssociationParams(neighbours=1)
    with pytest.raises(ValueError, match="min_support"):
        MapAssociationParams(min_support=-1)
    with pytest.raises(ValueError, match="max_vertices"):
        MapAssociationParams(max_vertices=True)
    with pytest.raises(TypeError):
        MapAssociationParams(association={"distance_tolerance": 0.1})
    world, scan, _, _ = map_scene(200, rng=12)
    with pytest.raises(TypeError):
        build_map_association_graph(world.points, scan)
    with pytest.raises(TypeError):
        MapMatcher(map_params={"neighbours": 4})


def test_vertex_cap_keeps_the_best_supported_levels():
    world, scan, _, _ = map_scene(1000, rng=13)
    support = triangle_support(world, scan)
    cap = int((support >= 3).sum())
    g = build_map_association_graph(world, scan, MapAssociationParams(max_vertices=cap))
    assert g.n_vertices == cap
    assert support[g.ref_feature, g.query_feature].min() == 3


def test_time_limit_covers_the_map_graph_construction():
    """The dense graph of a 3,000-point map (min_support=0: 2.2 million edges) took 1.0 s to
    build before the clock could stop anything; under a 0.2 s limit the join stops at its
    share and the edges are cut before the CSR: the match returns in time, marked."""
    world, scan, T, _ = map_scene(3000, rng=3001)
    dense = MapAssociationParams(min_support=0)
    matcher = MapMatcher(time_limit=0.2, map_params=dense)
    matcher.warm_up()
    t0 = time.perf_counter()
    result = matcher.match(world, scan)
    wall = time.perf_counter() - t0
    # measured 0.14 s at load 4-7 on 2 cores (the same match without a limit: 0.40 s, 2.2
    # million edges); the margin is for two suites sharing the cores
    assert wall < 0.2 + 0.6, (wall, dict(result.timings))
    assert "graph" in result.info["timed_out"] and result.optimal is False
    assert result.info["map_graph"]["timed_out"]
    if result:
        assert result.T_ref_query.isclose(T, atol=0.1, atol_theta=0.02)
    # an instant already past: the vertices, no edge, marked incomplete
    g = build_map_association_graph(world, scan, dense, deadline=time.perf_counter() - 1.0)
    assert not g.complete and g.n_vertices == 3000 * 30 and g.n_edges == 0


def test_map_with_lines_is_cut_to_its_points_once_per_match(monkeypatch):
    """The graph and the verification both use the points alone: one subset of the map."""
    world, scan, T, _ = map_scene(1000, rng=1001)
    walls = FeatureSet.from_arrays(points=world.points, line_rho=[5.0, 7.0],
                                   line_alpha=[0.3, 1.9])
    calls = []
    original = FeatureSet.points_only

    def counted(self):
        calls.append(self)
        return original(self)

    monkeypatch.setattr(FeatureSet, "points_only", counted)
    result = match_to_map(scan, walls, time_limit=30.0)
    assert result and result.T_ref_query.isclose(T, atol=0.1, atol_theta=0.02)
    assert sum(fs is walls for fs in calls) == 1
