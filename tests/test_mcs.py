"""The MCS matcher (§5): agreement with triad, lines, mirror images, ambiguity, real scans."""

import math
import time

import numpy as np
import pytest

from mcsmatch import FeatureSet, Pose2D, ScanError, get_matcher
from mcsmatch.matching import MCSMatcher, TriadMatcher
from mcsmatch.pose import pose_error
from mcsmatch.synthetic import random_scene


@pytest.mark.parametrize("seed", range(8))
def test_agrees_with_triad_on_small_point_scans(seed):
    s = random_scene(12, outlier_ratio=0.3, sigma=0.02, rng=seed)
    a = TriadMatcher().match(s.ref, s.query)
    b = MCSMatcher().match(s.ref, s.query)
    assert a and b
    ca = {tuple(c) for c in a.correspondences}
    cb = {tuple(c) for c in b.correspondences}
    truth = {tuple(c) for c in s.correspondences}
    # both find every true pair; a chance outlier within d_max may tip one of them by one
    assert truth <= ca and truth <= cb and len(ca ^ cb) <= 1
    assert a.T_ref_query.isclose(b.T_ref_query, atol=0.06, atol_theta=0.01)


def test_lines_succeed_where_points_are_too_few():
    hits = 0
    for seed in range(6):
        s = random_scene(2, outlier_ratio=0.0, n_lines=5, sigma=0.02, rng=seed)
        assert not TriadMatcher().match(s.ref, s.query)  # two points: no triad at all
        r = MCSMatcher().match(s.ref, s.query)
        d, a = pose_error(r.T_ref_query, s.T_ref_query) if r.T_ref_query else (9, 9)
        hits += bool(r) and r.n_matched >= 5 and d < 0.1 and a < 0.02
    assert hits == 6


def test_lines_are_ignored_when_disabled():
    s = random_scene(2, outlier_ratio=0.0, n_lines=5, rng=1)
    assert not MCSMatcher(use_lines=False).match(s.ref, s.query)


@pytest.mark.parametrize("with_lines", [False, True])
def test_mirror_images_are_rejected(with_lines, rng):
    for _ in range(5):
        pts = rng.uniform(-8, 8, (14, 2))
        ref = FeatureSet.from_points(pts)
        mirrored = FeatureSet.from_points(pts * [1.0, -1.0])
        if with_lines:
            alpha = rng.uniform(-math.pi, math.pi, 3)
            rho = rng.uniform(1, 6, 3)
            ref = FeatureSet.from_arrays(points=pts, line_rho=rho, line_alpha=alpha)
            mirrored = FeatureSet.from_arrays(points=pts * [1.0, -1.0], line_rho=rho,
                                              line_alpha=-alpha)
        r = MCSMatcher().match(ref, mirrored)
        # every pairwise distance agrees, so the clique is complete, but no proper rotation fits
        assert r.info["first_clique_size"] >= 14
        assert not r and r.n_matched < 5


def _railing_scene():
    """Ten evenly spaced poles plus three distinct features; the query is shifted by one pole."""
    poles = np.column_stack([np.arange(10.0), np.full(10, 3.0)])
    extras = np.array([[1.3, -2.0], [6.1, -1.2], [3.7, 6.5]])
    ref = FeatureSet.from_points(np.vstack([poles, extras]))
    return ref, poles


def test_ambiguity_reported_for_railing_without_distinct_features():
    _, poles = _railing_scene()
    ref = FeatureSet.from_points(poles)
    query = FeatureSet.from_points(poles[1:] - [1.0, 0.0] + [0.3, 0.0])  # one pole fewer
    r = MCSMatcher(check_ambiguity=True).match(ref, query)
    assert r.ambiguous is True
    assert r.ambiguity is not None and r.ambiguity.ambiguous is True
    assert r.ambiguity.alternative_size >= r.info["clique_size"]
    d, _ = r.ambiguity.pose_difference
    assert d > 0.4  # the alternative is a pole or more away
    assert r.to_dict()["ambiguity"]["ambiguous"] is True


def test_no_ambiguity_for_a_distinctive_scene():
    s = random_scene(20, outlier_ratio=0.3, rng=4)
    r = MCSMatcher(check_ambiguity=True).match(s.ref, s.query)
    assert r and r.ambiguous is False
    plain = MCSMatcher().match(s.ref, s.query)
    assert plain.ambiguous is None  # not asked


def test_time_limit_gives_anytime_answer_marked_not_optimal():
    s = random_scene(150, outlier_ratio=0.5, rng=11)
    # the one-time import of CP-SAT (up to 5.6 s on a loaded machine, measured) is not the
    # limit's business
    import ortools.sat.python.cp_model  # noqa: F401
    for solver in ("bitset", "cpsat"):
        r = MCSMatcher(time_limit=0.2, solver=solver).match(s.ref, s.query)
        assert r.timings["clique"] < 0.2 + 1.0, solver  # the limit, plus solver start-up
        assert r.optimal is False, solver
        if r:  # whatever comes back within the limit is still verified geometry
            d, a = pose_error(r.T_ref_query, s.T_ref_query)
            assert d < 0.2 and a < 0.05


def test_feature_sets_with_nan_are_rejected_clearly():
    with pytest.raises(ScanError, match="finite"):
        FeatureSet.from_points([[0.0, np.nan], [1.0, 1.0], [2.0, 0.0]])


def test_params_validation():
    with pytest.raises(TypeError):
        MCSMatcher(no_such_parameter=1)
    with pytest.raises(ValueError, match="matcher"):
        get_matcher("mcs-typo")


@pytest.mark.slow
def test_real_intel_pairs_recover_corrected_relative_pose(intel_path):
    """Consecutive Intel keyframes (~0.7 m apart): both matchers against the corrected poses."""
    from mcsmatch.extraction import extract_features
    from mcsmatch.io.carmen import read_carmen

    scans = read_carmen(intel_path).scans
    feats = [extract_features(s) for s in scans]
    rates = {}
    for name in ("triad", "mcs"):
        m = get_matcher(name)
        correct = wrong = 0
        pairs = range(0, len(scans) - 1, 4)
        for i in pairs:
            r = m.match(feats[i], feats[i + 1])
            if not r:
                continue
            truth = scans[i + 1].true_pose.relative_to(scans[i].true_pose)
            d, a = pose_error(r.T_ref_query, truth)
            if d < 0.4 and a < 0.1:
                correct += 1
            else:
                wrong += 1
        rates[name] = (correct / len(pairs), wrong / len(pairs))
    # measured on these 228 pairs, no gate: with the chance test (max_nfa=1, the default) mcs
    # 0.807 correct / 0.013 wrong, triad 0.364 / 0.000; without it (max_nfa=None) mcs 0.877 /
    # 0.026, triad 0.601 / 0.026. Without a prediction a 3-4 point match among Intel's ~7 points
    # per scan is what chance gives; the odometry gate (evaluate) restores those.
    assert rates["mcs"][0] >= 0.75 and rates["triad"][0] >= 0.3
    assert rates["mcs"][0] > rates["triad"][0]
    assert rates["mcs"][1] <= 0.03 and rates["triad"][1] <= 0.03


def test_min_constraint_rejects_matches_only_parallel_walls_support():
    # a corridor: three parallel walls and one point; the position along the walls rests on it
    walls = dict(line_rho=[1.0, 3.0, 2.0], line_alpha=[math.pi / 2] * 2 + [-math.pi / 2])
    ref = FeatureSet.from_arrays(points=[[2.0, 0.5], [5.0, -1.0]], **walls)
    query = ref.transformed(Pose2D(-0.3, 0.1, 0.05).inv())
    loose = MCSMatcher().match(ref, query)
    strict = get_matcher("mcs", min_constraint=3).match(ref, query)
    assert loose and loose.n_matched == 5
    assert loose.info["position_constraint"] == pytest.approx(2.0, abs=0.01)
    assert not strict and "as well as 2.0 points" in strict.reason
    with pytest.raises(ValueError, match="min_constraint"):
        get_matcher("mcs", min_constraint=-1)


def test_true_match_found_behind_a_larger_mirrored_clique():
    """Half the scene mirrored: the reflection's clique is rejected and the true part found."""
    rng = np.random.default_rng(3)
    a = rng.uniform(-8, 8, (5, 2))
    b = rng.uniform(-8, 8, (5, 2)) + [20.0, 0.0]
    ref = FeatureSet.from_points(np.vstack([a, b]))
    query = FeatureSet.from_points(np.vstack([a * [1.0, -1.0], b]))
    r = MCSMatcher().match(ref, query)
    assert r.info["mirror_rejected"] >= 1
    assert r and r.T_ref_query.isclose(Pose2D(), atol=1e-6, atol_theta=1e-6)
    assert {tuple(c) for c in r.correspondences} == {(k, k) for k in range(5, 10)}


def test_time_limit_covers_the_whole_match():
    s = random_scene(120, outlier_ratio=0.5, rng=5)
    r = MCSMatcher(time_limit=0.3).match(s.ref, s.query)
    spent = r.timings["graph"] + r.timings["clique"] + r.timings.get("pose", 0.0)
    assert spent < 0.3 + 1.0  # the graph cannot be interrupted; the clique gets what is left


# --- issue 10: limits that hold, degenerate input, no chance match --------------------------
def _timed(matcher, a, b, **kw):
    t0 = time.perf_counter()
    r = matcher.match(a, b, **kw)
    return r, time.perf_counter() - t0


@pytest.mark.parametrize("name", ["mcs", "triad"])
@pytest.mark.parametrize("n", [500, 1000])
def test_large_dense_clouds_return_within_the_time_limit_and_never_accept_a_wrong_pose(name, n):
    """1,000 points were a 51 GiB MemoryError (mcs) or 499 "matched" at a wrong pose (triad)."""
    s = random_scene(n, outlier_ratio=0.5, rng=n)
    m = get_matcher(name, time_limit=0.5)
    m.warm_up()
    for query in (s.query, random_scene(n, rng=n + 1).ref):  # the related and an unrelated cloud
        r, spent = _timed(m, s.ref, query)
        # 0.5 s limit; the margin covers a shared, loaded machine (measured 1.0-2.0 s at load 9)
        assert spent < 0.5 + 2.5, (spent, dict(r.timings))
        assert "reduced" in r.info and r.optimal is False
        if r:
            d, a = pose_error(r.T_ref_query, s.T_ref_query)
            assert query is s.query and d < 0.2 and a < 0.05


@pytest.mark.parametrize("name", ["mcs", "triad"])
@pytest.mark.parametrize("n", [30, 100])
def test_identical_points_answered_quickly(name, n):
    fs = FeatureSet.from_points(np.ones((n, 2)))
    m = get_matcher(name)
    m.warm_up()
    r, spent = _timed(m, fs, fs)
    assert not r and spent < 1.0 + 2.0  # within a second (measured 0.1-0.9 s at load 9)


def test_collinear_repeated_points_give_a_defined_answer():
    line = FeatureSet.from_points(np.column_stack([np.arange(40.0) * 0.5, np.zeros(40)]))
    shifted = FeatureSet.from_points(line.points + [0.5, 0.0])  # one spacing along the line
    for name in ("mcs", "triad"):
        r, spent = _timed(get_matcher(name), line, shifted)
        assert spent < 3.0
        # evenly spaced collinear points fit many shifts; any accepted pose aligns them
        if r:
            assert abs(r.T_ref_query.y) < 0.1 and abs(r.T_ref_query.theta) < 0.05


@pytest.mark.parametrize("seed", range(3))
def test_150_points_75_percent_outliers_true_pose_or_reject(seed):
    """Was: a 13-feature match accepted at a wrong pose, while 40 true correspondences exist."""
    s = random_scene(150, outlier_ratio=0.75, rng=seed)
    for name in ("mcs", "triad"):
        r = get_matcher(name).match(s.ref, s.query)
        if r:
            d, a = pose_error(r.T_ref_query, s.T_ref_query)
            assert d < 0.1 and a < 0.02, (name, r)


def test_dense_unrelated_scenes_rejected_by_the_chance_test():
    rng = np.random.default_rng(4)
    a = FeatureSet.from_points(rng.uniform(-10, 10, (400, 2)))
    b = FeatureSet.from_points(rng.uniform(-10, 10, (400, 2)))
    for name in ("mcs", "triad"):
        r = get_matcher(name).match(a, b)
        assert not r
        if r.n_matched >= 3:  # many "verified" features, and the test says it is chance
            assert r.chance and "could be chance" in r.reason
        # a generous limit: under load (9-12 on 2 cores) the hard stop ended a 5 s search with
        # no candidate; a quiet machine finds one in well under a second
        plain = get_matcher(name, max_nfa=None, time_limit=20.0).match(a, b)
        if not plain and "timed_out" in plain.info:  # seen at load 12: 3 s of CPU in 20 s
            pytest.skip(f"{name} ran out of its 20 s on this loaded machine: {plain.info}")
        assert plain and plain.n_matched >= 20  # what N = 3 alone accepts


def test_several_hypotheses_and_the_sensor_model_keeps_the_right_one():
    """Raw scans given: the verified hypotheses are scored, the result carries the score."""
    from mcsmatch.extraction import extract_features
    from mcsmatch.simulator import simulate_run

    run = simulate_run(seed=2, n_scans=40)
    a, b = run.scans[10], run.scans[13]
    fa, fb = extract_features(a), extract_features(b)
    truth = b.true_pose.relative_to(a.true_pose)
    m = get_matcher("mcs", n_hypotheses=3)
    cand = m.candidates(fa, fb)
    assert 1 <= len(cand) <= 3 and cand.n_tried >= len(cand)
    plain = m.match(fa, fb)
    scored = m.match(fa, fb, ref_scan=a, query_scan=b)
    assert plain.score is None and scored.score is not None
    assert "score" in scored.timings and scored.to_dict()["score"]["score"] == scored.score.score
    if scored:
        d, ang = pose_error(scored.T_ref_query, truth)
        assert d < 0.2 and ang < 0.05
    # the same with Scan inputs, and min_score rejects what scores below it
    assert mcsmatch_match(a, b).score is not None
    strict = get_matcher("mcs", min_score=scored.score.score + 10.0).match(a, b)
    assert not strict and "min_score" in strict.reason
    with pytest.raises(ValueError, match="n_hypotheses"):
        get_matcher("mcs", n_hypotheses=0)
    with pytest.raises(TypeError, match="ref_scan must be a Scan"):
        m.match(fa, fb, ref_scan=fa, query_scan=b)


def mcsmatch_match(a, b):
    from mcsmatch import match

    return match(a, b, method="mcs")


def test_verification_skips_only_a_refit_that_would_change_nothing():
    """A clique pose is fit_pose of its members: when verification pairs exactly those, the
    refit is skipped (Hypothesis.fitted); pose, pairs and RMS are the same as without it."""
    from mcsmatch.matching.base import AcceptanceParams, verify_pose
    from mcsmatch.matching.mcs import MCSMatcher
    from mcsmatch.synthetic import random_scene

    matcher, acc = MCSMatcher(), AcceptanceParams()
    skipped = 0
    for seed in range(12):
        s = random_scene(12 + 4 * seed, outlier_ratio=(0.0, 0.5, 0.75)[seed % 3],
                         n_lines=seed % 4, rng=seed)
        for h in matcher.candidates(s.ref, s.query).hypotheses:
            assert h.fitted
            fast = verify_pose(s.ref, s.query, h.T_ref_query, acc, fitted_to=h.correspondences)
            slow = verify_pose(s.ref, s.query, h.T_ref_query, acc)
            assert fast[0].as_xytheta() == slow[0].as_xytheta()
            assert np.array_equal(fast[1], slow[1])
            assert fast[2] == slow[2] or (np.isnan(fast[2]) and np.isnan(slow[2]))
            skipped += np.array_equal(fast[1], h.correspondences)
    assert skipped >= 6          # the shortcut is taken on most of these scenes


@pytest.mark.slow
def test_verification_shortcut_keeps_an_oscillating_refit(intel_path):
    """Intel scans 65 and 887: the clique's pairs verify differently, the refit's pairs are the
    clique's again (an oscillation). The shortcut applies to the candidate pose only, so the
    result is the plain refit's (this pair once came out different when it did not)."""
    from mcsmatch.extraction import extract_features
    from mcsmatch.io.carmen import read_carmen
    from mcsmatch.matching.base import AcceptanceParams, verify_pose
    from mcsmatch.matching.mcs import MCSMatcher

    scans = read_carmen(intel_path).scans
    ref, query = extract_features(scans[65]), extract_features(scans[887])
    h = MCSMatcher().candidates(ref, query).hypotheses[0]
    acc = AcceptanceParams()
    fast = verify_pose(ref, query, h.T_ref_query, acc, fitted_to=h.correspondences)
    slow = verify_pose(ref, query, h.T_ref_query, acc)
    assert fast[0].as_xytheta() == slow[0].as_xytheta()
    assert np.array_equal(fast[1], slow[1])


def test_graph_hard_stop_holds_the_limit_on_a_machine_slower_than_planned(monkeypatch):
    """The graph is sized from a fixed rate; with the rate 100x too high (a machine 100x slower
    than planned) the sized graph would take seconds: the join stops at its hard share and the
    edges are cut before the CSR, and the clique search gets the rest of the limit."""
    import mcsmatch.matching.mcs as mcs

    monkeypatch.setattr(mcs, "GRAPH_EDGES_PER_SECOND", 100 * mcs.GRAPH_EDGES_PER_SECOND)
    s = random_scene(150, outlier_ratio=0.5, rng=21)
    m = MCSMatcher(time_limit=0.3)
    m.warm_up()
    r, spent = _timed(m, s.ref, s.query)
    # the full graph: 7 million edges, 0.5 s to build on a quiet machine; measured 0.20-0.21 s
    # at load 11 on 2 cores (there the join overran its share and every edge was cut: a
    # rejection, marked); the margin is for two test suites sharing the cores
    assert spent < 0.3 + 0.6, (spent, dict(r.timings))
    assert "graph" in r.info["timed_out"] and r.optimal is False
    assert r.info["n_edges"] < 7_000_000
    if r:
        d, a = pose_error(r.T_ref_query, s.T_ref_query)
        assert d < 0.2 and a < 0.05
