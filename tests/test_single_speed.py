"""The ``single`` matcher's fast paths give the answers of the straightforward computations.

Each reference below is the code the fast path replaced (issue 11, p95 per localisation query):
the raster look-ups with bounds masks (:meth:`_Grid.lookup`), the KD-tree index built eagerly,
the greedy loop of ``_distinct_best``. Equality is exact (``array_equal``), not approximate.
"""

import numpy as np
import pytest

import mcsmatch.matching.single as single_mod
from mcsmatch.extraction import extract_features
from mcsmatch.geometry import wrap_angle
from mcsmatch.localisation import GlobalMap
from mcsmatch.matching import SingleMatcher, SingleParams
from mcsmatch.matching.base import AcceptanceParams
from mcsmatch.matching.single import (
    Hypotheses,
    _apply,
    _count_verified,
    _distinct_best,
    _index,
    _sensor_score,
)
from mcsmatch.simulator import simulate_run


def _count_verified_lookup(ref, query, poses, acc):
    """The raster branch of ``_count_verified`` before the derived rasters."""
    h = poses.shape[0]
    count = np.zeros(h, dtype=np.int64)
    q = _apply(poses, query.points).reshape(-1, 2)
    d, _ = ref.grids["points"].lookup(q)
    d = np.where(d < acc.d_max, d, np.inf)
    count += np.isfinite(d).reshape(h, -1).sum(axis=1)
    mid = query.line_endpoints.mean(axis=1)
    q = _apply(poses, mid).reshape(-1, 2)
    d, j = ref.grids["lines"].lookup(q)
    d = np.where(d < acc.d_max, d, np.inf)
    ok = np.isfinite(d)
    jj = np.where(ok, j, 0)
    alpha_q = (query.line_alpha[None, :] + poses[:, 2:3]).reshape(-1)
    ok &= np.abs(wrap_angle(ref.line_sample_alpha[jj] - alpha_q)) < acc.line_angle_tolerance
    count += ok.reshape(h, -1).sum(axis=1)
    return count


def _sensor_score_lookup(ref, query_pts, poses, sigma):
    """The raster branch of ``_sensor_score`` before the likelihood raster."""
    q = _apply(poses, query_pts).reshape(-1, 2)
    d, _ = ref.grids["scan"].lookup(q)
    d = np.where(d < 4.0 * sigma, d, np.inf)
    lik = np.where(np.isfinite(d), np.exp(-0.5 * (np.minimum(d, 4 * sigma) / sigma) ** 2), 0.0)
    return lik.reshape(poses.shape[0], -1).mean(axis=1)


def _distinct_best_loop(hyps, comb, d_max, k=3):
    """``_distinct_best`` as a greedy Python loop over the sorted hypotheses."""
    chosen = []
    for i in np.argsort(-comb, kind="stable").tolist():
        if len(chosen) == k:
            break
        if all(np.hypot(*(hyps.poses[i, :2] - hyps.poses[j, :2])) > d_max
               or abs(wrap_angle(hyps.poses[i, 2] - hyps.poses[j, 2])) > 0.05 for j in chosen):
            chosen.append(i)
    return chosen


@pytest.fixture(scope="module")
def sim_map():
    run = simulate_run(seed=3, n_scans=160)
    gmap = GlobalMap.from_scans(run.scans, every=8)
    return run, gmap


def _poses(gmap, truth, rng, n=600):
    """Poses over the whole map, near the truth, and far outside the rasters."""
    lo, hi = gmap.positions.min(axis=0) - 3.0, gmap.positions.max(axis=0) + 3.0
    spread = np.column_stack([rng.uniform(lo[0], hi[0], n), rng.uniform(lo[1], hi[1], n),
                              rng.uniform(-np.pi, np.pi, n)])
    near = truth + rng.normal(0.0, [0.2, 0.2, 0.05], (n, 3))
    far = np.array([[1e3, -1e3, 0.3], [-500.0, 40.0, -2.0], [lo[0] - 1.4, hi[1] + 1.4, 1.0]])
    return np.vstack([spread, near, far])


@pytest.fixture(params=["numpy", "compiled"])
def kernel(request, monkeypatch):
    """Run a test with the numpy look-ups and with the compiled ones (``_raster.c``)."""
    if request.param == "numpy":
        monkeypatch.setattr(single_mod, "_native", None)
    elif single_mod._native is None:
        pytest.skip("mcsmatch.matching._raster is not built (no C compiler at install)")
    return request.param


def test_raster_fast_paths_equal_the_lookups(sim_map, kernel):
    run, gmap = sim_map
    p, acc = SingleParams(), AcceptanceParams()
    ri = _index(gmap.world, p)
    assert ri.grids is not None and {"scan", "points", "lines"} <= set(ri.grids)
    rng = np.random.default_rng(0)
    for k in (5, 61, 99):
        scan = run.scans[k]
        query = extract_features(scan, oriented=True)
        assert query.n_points and query.n_lines
        poses = _poses(gmap, np.array(scan.true_pose.as_xytheta()), rng)
        fast = _count_verified(ri, query, poses, acc)
        ref = _count_verified_lookup(ri, query, poses, acc)
        assert np.array_equal(fast, ref)
        assert fast[600:1200].mean() > fast[:600].mean()  # near the truth verifies more
        pts = query.oriented.scan_points[::3]
        s_fast = _sensor_score(ri, pts, poses, p.score_sigma)
        s_ref = _sensor_score_lookup(ri, pts, poses, p.score_sigma)
        assert s_fast.dtype == s_ref.dtype and np.array_equal(s_fast, s_ref)
        assert np.all(s_fast[-3:-1] == 0.0) and np.all(fast[-3:-1] == 0)  # outside the raster
    # another d_max and sigma get their own rasters (not the cached ones)
    acc2 = AcceptanceParams(d_max=0.12)
    assert np.array_equal(_count_verified(ri, query, poses, acc2),
                          _count_verified_lookup(ri, query, poses, acc2))
    assert np.array_equal(_sensor_score(ri, pts, poses, 0.05),
                          _sensor_score_lookup(ri, pts, poses, 0.05))


def test_distinct_best_equals_the_greedy_loop():
    rng = np.random.default_rng(1)
    for _trial in range(20):
        n = int(rng.integers(1, 300))
        # clusters of near-copies, angles near the wrap
        centres = rng.uniform(-5, 5, (max(1, n // 20), 3))
        centres[:, 2] = rng.choice([-np.pi + 0.01, np.pi - 0.01, 0.0], centres.shape[0])
        poses = centres[rng.integers(0, centres.shape[0], n)] + rng.normal(
            0, [0.3, 0.3, 0.04], (n, 3))
        comb = rng.integers(0, 6, n).astype(float)  # ties: the stable order decides
        hyps = Hypotheses(poses, np.zeros(n, np.int64), np.full(n, np.nan),
                          np.zeros(n, np.int64), np.zeros(n, np.int64), np.zeros(n, np.int64),
                          np.zeros(n, bool), False)
        for k, d_max in ((3, 0.3), (8, 1.0), (n + 1, 0.5)):
            assert _distinct_best(hyps, comb, d_max, k) == _distinct_best_loop(hyps, comb,
                                                                               d_max, k)


def test_a_query_index_builds_no_trees_until_it_is_a_ref(sim_map):
    run, _ = sim_map
    p = SingleParams()
    a = extract_features(run.scans[10], oriented=True)
    b = extract_features(run.scans[11], oriented=True)
    SingleMatcher(params=p).hypotheses(a, b)
    qi = _index(b, p)
    assert not {"trees", "point_tree", "line_tree", "scan_tree", "grids"} & set(vars(qi))
    r1 = SingleMatcher(params=p).match(a, b)
    r2 = SingleMatcher(params=p).match(b, a)  # b is the ref now: its trees are built
    assert {"trees", "point_tree", "scan_tree"} <= set(vars(qi))
    assert bool(r1) and bool(r2)
    assert r1.T_ref_query.isclose(r2.T_ref_query.inv(), atol=0.05, atol_theta=0.02)


def test_compiled_cells_equal_the_numpy_cells(sim_map):
    """The C loop's cells, counts and gathered values are numpy's, to the bit."""
    if single_mod._native is None:
        pytest.skip("mcsmatch.matching._raster is not built (no C compiler at install)")
    run, gmap = sim_map
    ri = _index(gmap.world, SingleParams())
    rng = np.random.default_rng(5)
    query = extract_features(run.scans[40], oriented=True)
    poses = _poses(gmap, np.array(run.scans[40].true_pose.as_xytheta()), rng, n=300)[:-3]
    # points on cell boundaries (half-cell offsets from the raster's origin) and random ones
    g = ri.grids["scan"]
    edge = g.lo + g.res * (rng.integers(-5, 40, (50, 2)) + 0.5)
    for pts in (query.points, query.oriented.scan_points, edge):
        for g in ri.grids.values():
            fast = g.cells_of(poses, pts)
            slow = g.flat_cells(*single_mod._apply_xy(poses, pts))
            assert np.array_equal(fast, slow)
            mask = g.within(0.3)
            assert np.array_equal(g.count(mask, poses, pts), mask[slow].sum(axis=1))
            lik = g.likelihood(0.1)
            assert np.array_equal(g.gather(lik, poses, pts), lik[slow])
    with pytest.raises(ValueError):
        single_mod._native.count(*g._args(poses, pts), np.zeros(3, bool),
                                 np.empty(poses.shape[0], np.int64))
