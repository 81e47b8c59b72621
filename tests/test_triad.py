import itertools
import math
import time

import numpy as np
import pytest

from mcsmatch import FeatureSet, Pose2D
from mcsmatch.matching import TriadMatcher, TriadParams, get_matcher
from mcsmatch.matching.triad import match_triads, match_triads_bruteforce, triad_list
from mcsmatch.pose import pose_error
from mcsmatch.synthetic import random_scene


def test_triad_list_is_the_papers():
    pts = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 1.0], [5.0, 5.0]])
    tl = triad_list(pts)
    assert len(tl) == math.comb(4, 3)
    assert np.all(np.diff(tl.sides, axis=1) >= 0)  # D_ij <= D_ik <= D_jk
    assert np.all(np.diff(tl.sides[:, 0]) >= 0)  # sorted by the shortest side
    # the right triangle (0,1,2): shortest side 0-2 (1 m), middle 0-1 (3 m): i = 0, j = 2, k = 1
    row = [v.tolist() for v in tl.vertices].index([0, 2, 1])
    np.testing.assert_allclose(tl.sides[row], [1.0, 3.0, math.sqrt(10)])
    assert math.isclose(abs(tl.angle[row]), math.pi / 2)


def test_signed_angle_tells_mirror_images_apart():
    pts = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 1.0]])
    a = triad_list(pts).angle[0]
    b = triad_list(pts * [1, -1]).angle[0]
    assert math.isclose(a, -b) and abs(a) > 1


@pytest.mark.parametrize("seed", range(12))
def test_kdtree_search_is_exhaustive(seed):
    """Every pair of triads within tolerance, exactly as the explicit double loop finds them."""
    s = random_scene(9, outlier_ratio=0.3, sigma=0.05, rng=seed, extent=6.0)
    p = TriadParams()
    ref = triad_list(s.ref.points, tie_tolerance=p.distance_tolerance)
    query = triad_list(s.query.points)
    fast = {tuple(x) for x in match_triads(ref, query, p)}
    slow = {tuple(x) for x in match_triads_bruteforce(ref, query, p)}
    assert fast == slow


def test_tie_labellings_cover_noisy_swaps():
    # an almost isosceles triangle: sides 2.00 and 2.05; noise swaps their order in the query
    ref = np.array([[0.0, 0.0], [2.0, 0.0], [0.3, 2.03]])
    query = ref.copy()
    query[2] = [0.3, 1.96]
    p = TriadParams(distance_tolerance=0.15)
    exact = match_triads(triad_list(ref), triad_list(query), p)
    with_ties = match_triads(triad_list(ref, tie_tolerance=0.15), triad_list(query), p)
    assert len(with_ties) >= 1 and len(with_ties) >= len(exact)


@pytest.mark.parametrize("n", [10, 20, 30])
def test_recovers_known_pose_with_outliers(n):
    hits = 0
    for seed in range(8):
        s = random_scene(n, outlier_ratio=0.5, sigma=0.03, rng=seed)
        r = TriadMatcher().match(s.ref, s.query)
        d, a = pose_error(r.T_ref_query, s.T_ref_query)
        truth = {tuple(c) for c in s.correspondences}
        found = {tuple(c) for c in r.correspondences}
        assert d < 0.1 and a < 0.02  # the pose is right whether or not it is accepted
        if r and len(found & truth) >= 0.8 * len(truth):
            hits += 1
        elif not r:  # only the chance test may reject it: 5 of 10 points is borderline
            assert n == 10 and "could be chance" in r.reason and r.nfa < 0.05
    # measured: 10 points, 5 true pairs: NFA 0.0015-0.011, one of eight above 0.01
    assert hits >= (7 if n == 10 else 8)


def test_mirror_image_is_not_matched():
    rng = np.random.default_rng(5)
    pts = rng.uniform(-8, 8, (12, 2))
    mirrored = pts * np.array([1.0, -1.0])
    r = TriadMatcher().match(FeatureSet.from_points(pts), FeatureSet.from_points(mirrored))
    # (a symmetric subset could match; a generic random layout has none)
    assert not r


def test_uses_points_only_and_needs_three():
    lines_only = FeatureSet.from_arrays(line_rho=[1, 2, 3, 4], line_alpha=[0, 1, 2, 3])
    r = get_matcher("triad").match(lines_only, lines_only)
    assert not r and "fewer than 3" in r.reason


def test_identical_features_do_not_crash():
    same = FeatureSet.from_points(np.zeros((5, 2)))
    r = TriadMatcher().match(same, same)
    assert not r  # all triads degenerate: no pose can be fitted


def test_triples_of_features_brute_force_labelling():
    """Each unordered triple of points appears once in the triad list (tie_tolerance 0)."""
    rng = np.random.default_rng(1)
    pts = rng.uniform(0, 10, (7, 2))
    tl = triad_list(pts)
    seen = sorted(tuple(sorted(v)) for v in tl.vertices.tolist())
    assert seen == sorted(itertools.combinations(range(7), 3))


def test_odometry_gate():
    s = random_scene(20, outlier_ratio=0.25, rng=2)
    m = TriadMatcher()
    good = m.match(s.ref, s.query, predicted=s.T_ref_query @ Pose2D(0.2, 0.0, 0.05))
    bad = m.match(s.ref, s.query, predicted=s.T_ref_query @ Pose2D(1.0, 0.0, 0.0))
    assert good and good.gate[0] < 0.4
    assert not bad and "gate" in bad.reason and bad.n_matched >= 10


# --- issue 10: the hard stop (limits that hold under load) ----------------------------------
def test_chunked_listing_counting_and_matching_equal_one_pass(monkeypatch):
    import mcsmatch.matching.triad as triad

    s = random_scene(40, outlier_ratio=0.3, rng=8)
    p = TriadParams()
    one = (triad_list(s.ref.points, tie_tolerance=p.distance_tolerance),
           triad_list(s.query.points))
    pairs = match_triads(*one, p)
    count = triad.count_triad_matches(*one, p)
    monkeypatch.setattr(triad, "TRIAD_CHUNK", 97)       # many chunks of every step
    later = time.perf_counter() + 60.0                  # a deadline: chunks, sized by time
    many = (triad._triad_list(s.ref.points, p.distance_tolerance, later)[0],
            triad._triad_list(s.query.points, 0.0, later)[0])
    assert len(one[1]) > 10 * 97
    for a, b in zip(one, many, strict=True):
        for name in ("vertices", "sides", "angle"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert triad._count_triad_matches(*many, p, later) == (count, True)
    assert count >= pairs.shape[0] > 0
    chunked = match_triads(*many, p, deadline=later)
    assert {tuple(x) for x in chunked} == {tuple(x) for x in pairs}
    assert match_triads(*many, p, deadline=time.perf_counter() - 1.0).shape == (0, 2)


@pytest.mark.parametrize("n", [150, 1000])
def test_hard_stop_holds_the_limit_on_a_machine_slower_than_planned(n, monkeypatch):
    """The triad sizes its problem from fixed rates; pretend the machine is 100x slower than
    they say (the rates 100x too high), as a loaded machine is: the hard stop holds the limit."""
    import mcsmatch.matching.triad as triad

    monkeypatch.setattr(triad, "TRIADS_PER_SECOND", 100 * triad.TRIADS_PER_SECOND)
    monkeypatch.setattr(triad, "TRIAD_MATCHES_PER_SECOND", 100 * triad.TRIAD_MATCHES_PER_SECOND)
    s = random_scene(n, outlier_ratio=0.5, rng=n)
    m = TriadMatcher(time_limit=0.5)
    m.warm_up()
    t0 = time.process_time()
    r = m.match(s.ref, s.query)
    cpu = time.process_time() - t0
    # measured 0.50-0.65 s wall at load 4-8 on 2 cores (a first version of the stop, which did
    # not chunk the listing, took 1.45 s with the rates 10x too high and 14.6 s at 100x). Alone
    # on a quiet machine this case takes 0.61 s; inside a whole-suite run it took 1.27 s wall
    # (load 10-12) and 1.58 s (fresh clone, load 1). CPU time, not wall: the limit is a wall
    # deadline, so CPU time is at most the limit plus the work between clock checks, while the
    # wall time of a loaded machine also counts other processes; it still fails without the
    # hard stop (seconds of CPU)
    assert cpu < 0.5 + 2.5, (cpu, dict(r.timings))
    assert "timed_out" in r.info and r.optimal is False
    if r:
        d, a = pose_error(r.T_ref_query, s.T_ref_query)
        assert d < 0.2 and a < 0.05


def test_time_sized_chunks_cover_the_range_and_stop_at_the_deadline():
    from mcsmatch._deadline import Chunks

    chunks = Chunks(10_000, time.perf_counter() + 60.0, first=7)
    ranges = list(chunks)
    assert chunks.complete and ranges[0] == (0, 7) and ranges[-1][1] == 10_000
    assert all(a[1] == b[0] for a, b in zip(ranges, ranges[1:]))
    assert len(ranges) < 30                     # fast chunks double
    assert list(Chunks(5, None)) == [(0, 5)]    # no deadline: one range
    stopped = Chunks(100, time.perf_counter() - 1.0)
    assert list(stopped) == [] and not stopped.complete


@pytest.mark.parametrize(("n", "max_pairs"), [(10, 5_000_000), (30, 5_000_000), (30, 500),
                                              (45, 125_000), (45, 2_000)])
def test_listing_while_counting_equals_counting_then_listing(n, max_pairs, monkeypatch):
    """One pass (few matches predicted) gives the pairs and the count of the two passes; past
    the budget it lists nothing and counts exactly, sampled estimate right or wrong."""
    import mcsmatch.matching.triad as triad

    s = random_scene(n, outlier_ratio=0.5, rng=n)
    p = TriadParams()
    tri_r = triad_list(s.ref.points, tie_tolerance=p.distance_tolerance)
    tri_q = triad_list(s.query.points)
    count = triad.count_triad_matches(tri_r, tri_q, p)
    pairs = triad.match_triads(tri_r, tri_q, p)
    for step in (triad.TRIAD_SAMPLE_STEP, 10**9):  # 10**9: the estimate sees one triad only
        monkeypatch.setattr(triad, "TRIAD_SAMPLE_STEP", step)
        monkeypatch.setattr(triad, "TRIAD_CHUNK", 97)  # the budget crossed mid-way
        got, n_pairs, complete = triad._match_within(tri_r, tri_q, p, None, max_pairs)
        assert complete and n_pairs == count
        if got is not None:  # listed: all of them, and only within the budget
            assert count <= max_pairs and np.array_equal(got, pairs)
        assert got is not None or count > max_pairs or step != triad.TRIAD_SAMPLE_STEP \
            or count > max_pairs / 4  # the default estimate lists what is clearly in budget
    matcher = TriadMatcher(time_limit=None)
    found = matcher.candidates(s.ref, s.query)
    monkeypatch.setattr(triad, "TRIAD_SAMPLE_STEP", 1)
    monkeypatch.setattr(triad, "_match_within", lambda r, q, prm, d, m: (
        None, *triad._count_triad_matches(r, q, prm, d)))  # the old way: count, then list
    old = matcher.candidates(s.ref, s.query)
    assert [(h.T_ref_query, h.correspondences.tolist(), h.support) for h in found.hypotheses] == \
        [(h.T_ref_query, h.correspondences.tolist(), h.support) for h in old.hypotheses]
    assert found.optimal == old.optimal and found.stats == old.stats
