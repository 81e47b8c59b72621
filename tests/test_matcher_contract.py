"""One contract suite, run against every registered matcher (networkx-style).

The suite also runs over a toy matcher defined and registered in this module alone (pose
clustering: every pair of point pairs of equal length votes for a pose), which is the proof that
``docs/adding_a_matcher.md`` is all a new matcher needs: one class, one registration line.
"""

import json
import subprocess
import sys
import time

import numpy as np
import pytest

import mcsmatch
from mcsmatch import FeatureSet, Pose2D
from mcsmatch.matching import (
    MATCHERS,
    BaseMatcher,
    Candidates,
    Hypothesis,
    Matcher,
    MatchResult,
    available_matchers,
    get_matcher,
    match,
    register_matcher,
    unregister_matcher,
)
from mcsmatch.pose import fit_rigid_transform, pose_error
from mcsmatch.synthetic import random_scene

TOY = "toy-pose-vote"


class PoseVoteMatcher(BaseMatcher):
    """Toy matcher: pose clustering over pairs of equally long point pairs (points only).

    Every ref pair ``(i, j)`` and query pair ``(k, l)`` whose lengths agree within 0.15 m gives
    two poses (``k->i, l->j`` and ``k->j, l->i``); the poses are binned (0.3 m, 0.06 rad) and the
    mean poses of the three fullest bins are the hypotheses. At most the 30 nearest points of
    each scan: O(30^4) pose votes at worst.
    """

    def _usable(self, features):
        return features.n_points

    def _verification_features(self, features):
        return features.points_only()

    def candidates(self, ref, query, *, deadline=None):
        t0 = time.perf_counter()
        P, Q = (fs.points[np.argsort(np.hypot(*fs.points.T))[:30]] for fs in (ref, query))
        i, j = np.triu_indices(len(P), 1)
        k, l = np.triu_indices(len(Q), 1)
        dr, dq = np.hypot(*(P[j] - P[i]).T), np.hypot(*(Q[l] - Q[k]).T)
        a, b = np.nonzero(np.abs(dr[:, None] - dq[None, :]) <= 0.15)
        if a.size == 0:
            return Candidates(timings={"votes": time.perf_counter() - t0})
        ri = np.concatenate([i[a], j[a]])
        rj = np.concatenate([j[a], i[a]])
        qk, ql = np.tile(k[b], 2), np.tile(l[b], 2)
        vr, vq = P[rj] - P[ri], Q[ql] - Q[qk]
        theta = np.arctan2(vr[:, 1], vr[:, 0]) - np.arctan2(vq[:, 1], vq[:, 0])
        c, s = np.cos(theta), np.sin(theta)
        mq = (Q[qk] + Q[ql]) / 2
        t = (P[ri] + P[rj]) / 2 - np.column_stack([c * mq[:, 0] - s * mq[:, 1],
                                                   s * mq[:, 0] + c * mq[:, 1]])
        key = np.column_stack([np.floor(t / 0.3), np.floor((np.angle(np.exp(1j * theta))
                                                            + np.pi) / 0.06)]).astype(np.int64)
        bins, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        hyps = []
        for bin_id in np.argsort(-counts, kind="stable")[:3]:
            sel = inverse.reshape(-1) == bin_id
            T = fit_rigid_transform(np.vstack([P[ri[sel]], P[rj[sel]]]),
                                    np.vstack([Q[qk[sel]], Q[ql[sel]]]))
            if T is not None:
                hyps.append(Hypothesis(T, support=int(counts[bin_id])))
        return Candidates(tuple(hyps), optimal=True, timings={"votes": time.perf_counter() - t0},
                          stats={"n_votes": int(ri.size)}, n_tried=len(bins))


@pytest.fixture(params=[*available_matchers(), TOY])
def matcher_name(request):
    """Every registered matcher, and the toy, registered here for the duration of one test."""
    if request.param != TOY:
        yield request.param
        return
    register_matcher(TOY)(PoseVoteMatcher)          # the one registration line
    try:
        yield TOY
    finally:
        unregister_matcher(TOY)


def test_registration_is_one_decorator_and_undone_cleanly():
    assert TOY not in MATCHERS                        # the toy is registered per test only
    cls = register_matcher(TOY)(PoseVoteMatcher)
    try:
        assert cls is PoseVoteMatcher and cls.name == TOY and MATCHERS[TOY] is cls
        assert TOY in available_matchers()
        with pytest.raises(ValueError, match="already registered"):
            register_matcher(TOY)(type("Other", (PoseVoteMatcher,), {}))
    finally:
        unregister_matcher(TOY)
    assert TOY not in MATCHERS
    with pytest.raises(ValueError, match="no matcher registered"):
        unregister_matcher(TOY)


def test_register_matcher_refuses_bad_use():
    with pytest.raises(TypeError, match="register_matcher\\('name'\\)"):
        register_matcher(PoseVoteMatcher)
    for bad in ("", "all", "a,b", "two words"):
        with pytest.raises(ValueError, match="invalid matcher name"):
            register_matcher(bad)
    with pytest.raises(TypeError, match="lacks"):
        register_matcher("incomplete")(type("Incomplete", (), {"match": lambda self: None}))
    assert "incomplete" not in MATCHERS


def test_satisfies_protocol_and_candidates_are_frozen(matcher_name):
    m = get_matcher(matcher_name)
    assert isinstance(m, Matcher) and m.name == matcher_name
    s = random_scene(20, outlier_ratio=0.3, rng=2)
    cand = m.candidates(s.ref, s.query)
    assert isinstance(cand, Candidates) and len(cand) >= 1
    assert all(isinstance(h, Hypothesis) for h in cand.hypotheses)
    assert isinstance(cand.hypotheses, tuple) and cand.n_tried >= 1
    best = cand.hypotheses[0].T_ref_query
    assert best.isclose(s.T_ref_query, atol=0.3, atol_theta=0.05)  # before verification
    with pytest.raises((TypeError, AttributeError)):
        cand.timings["x"] = 1.0
    with pytest.raises(AttributeError):
        cand.optimal = False
    with pytest.raises(ValueError):
        cand.hypotheses[0].correspondences[...] = 0
    r = m.match(s.ref, s.query)
    assert r.n_hypotheses == len(cand)
    assert set(cand.timings) <= set(r.timings) and {"verify", "total"} <= set(r.timings)
    with pytest.raises(TypeError):
        r.info["x"] = 1


def test_predicted_pose_as_tuple_or_array(matcher_name):
    s = random_scene(20, outlier_ratio=0.3, rng=3)
    m = get_matcher(matcher_name)
    xyt = s.T_ref_query.as_xytheta()
    for predicted in (xyt, list(xyt), np.array(xyt)):
        r = m.match(s.ref, s.query, predicted=predicted)
        assert r and r.gate is not None and r.gate[0] < 0.1
    far = match(s.ref, s.query, method=matcher_name, predicted=(xyt[0] + 2.0, xyt[1], xyt[2]))
    assert not far and "odometry gate" in far.reason
    for bad in ((0.0, 0.0), "pose", (0.0, 0.0, 0.0, 0.0)):
        with pytest.raises(TypeError, match="predicted must be a Pose2D or an \\(x, y, theta\\)"):
            m.match(s.ref, s.query, predicted=bad)


@pytest.mark.parametrize("bad", [3.5, 2, "3", True, None])
def test_min_matches_must_be_a_whole_number(matcher_name, bad):
    with pytest.raises(ValueError, match=f"min_matches .*at least 3.*got {bad!r}"):
        get_matcher(matcher_name, min_matches=bad)
    assert get_matcher(matcher_name, min_matches=np.int64(4)).acceptance.min_matches == 4


def test_first_match_time_excludes_warm_up(matcher_name):
    """Issue 12.9: a fresh process's first match must not time the lazy imports."""
    if matcher_name == TOY:
        pytest.skip("the toy lives in this test module only")
    code = (
        "import json, mcsmatch\n"
        "from mcsmatch.synthetic import random_scene\n"
        "s = random_scene(20, outlier_ratio=0.3, rng=1)\n"
        f"rs = [mcsmatch.match(s.ref, s.query, method={matcher_name!r}) for _ in range(6)]\n"
        "print(json.dumps([r.timings for r in rs]))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120).stdout
    timings = json.loads(out)
    assert timings[0]["warmup"] > 0 and all("warmup" not in t for t in timings[1:])
    rest = np.median([t["total"] for t in timings[1:]])
    # before the fix the first total was 30-60x the median (the scipy.optimize import)
    assert timings[0]["total"] < 3 * rest + 0.05, timings


def test_registry_lists_valid_names():
    with pytest.raises(ValueError, match="triad"):
        get_matcher("no-such-matcher")
    assert "triad" in MATCHERS


def test_recovers_pose_and_correspondences(matcher_name):
    for seed in range(5):
        s = random_scene(20, outlier_ratio=0.5, sigma=0.03, rng=seed)
        r = match(s.ref, s.query, method=matcher_name)
        assert isinstance(r, MatchResult) and r.matcher == matcher_name
        assert r, r.reason
        d, a = pose_error(r.T_ref_query, s.T_ref_query)
        assert d < 0.1 and a < 0.02
        truth = {tuple(c) for c in s.correspondences}
        found = {tuple(c) for c in r.correspondences}
        assert len(found & truth) >= 8 and len(found - truth) <= 2
        assert r.n_matched == len(r.correspondences)
        assert r.correspondences.shape[1] == 2 and r.timings["total"] > 0


@pytest.mark.parametrize("n", [0, 1, 2])
def test_too_few_features_is_no_match(matcher_name, n):
    fs = FeatureSet.from_points(np.arange(2 * n, dtype=float).reshape(n, 2))
    r = get_matcher(matcher_name).match(fs, fs)
    assert not r and r.n_matched == 0 and r.T_ref_query is None


def test_identical_points_no_crash(matcher_name):
    fs = FeatureSet.from_points(np.ones((6, 2)))
    r = get_matcher(matcher_name).match(fs, fs)
    assert not r


def test_unrelated_scenes_rarely_match(matcher_name):
    false = 0
    for seed in range(6):
        a = random_scene(20, rng=100 + seed).ref
        b = random_scene(20, rng=200 + seed).ref
        r = get_matcher(matcher_name, min_matches=5).match(a, b)
        false += bool(r)
    assert false <= 1


def test_unrelated_random_scenes_are_not_accepted_with_defaults(matcher_name):
    """Issue 10.4: with the defaults (N = 3) chance matches were accepted 86 times in 100."""
    rng = np.random.default_rng(77)
    m = get_matcher(matcher_name)
    n_pairs, false, nfas = 40, 0, []
    for _ in range(n_pairs):
        n1, n2 = (int(v) for v in rng.integers(20, 61, 2))
        r = m.match(random_scene(n1, rng=rng).ref, random_scene(n2, rng=rng).ref)
        false += bool(r)
        if r.n_matched >= 3:
            assert r.chance or not np.isfinite(r.nfa) or r.nfa <= 1.0
            nfas.append(r.nfa)
    assert false <= 0.01 * n_pairs
    # the same matcher without the test accepts many of them: the test is what rejects them
    off = get_matcher(matcher_name, max_nfa=None)
    rng = np.random.default_rng(77)
    plain = 0
    for _ in range(10):
        n1, n2 = (int(v) for v in rng.integers(20, 61, 2))
        plain += bool(off.match(random_scene(n1, rng=rng).ref, random_scene(n2, rng=rng).ref))
    assert plain >= 3


def test_true_match_is_significant_and_chance_flag_serialises(matcher_name):
    s = random_scene(30, outlier_ratio=0.5, rng=5)
    r = get_matcher(matcher_name).match(s.ref, s.query)
    assert r and not r.chance and r.nfa < 1e-3
    d = r.to_dict()
    assert d["chance"] is False and d["nfa"] == pytest.approx(r.nfa)
    with pytest.raises(ValueError, match="max_nfa"):
        get_matcher(matcher_name, max_nfa=0)


def test_result_serialises(matcher_name):
    s = random_scene(15, outlier_ratio=0.2, rng=9)
    r = mcsmatch.matching.match(s.ref, s.query, method=matcher_name)
    d = json.loads(json.dumps(r.to_dict()))
    assert d["accepted"] is True and d["matcher"] == matcher_name
    assert Pose2D(d["x"], d["y"], d["theta"]).isclose(r.T_ref_query, atol=1e-9)


def test_gate_rejects_wrong_prediction(matcher_name):
    s = random_scene(20, outlier_ratio=0.3, rng=3)
    m = get_matcher(matcher_name)
    assert m.match(s.ref, s.query, predicted=s.T_ref_query)
    far = m.match(s.ref, s.query, predicted=s.T_ref_query @ Pose2D(0.0, 0.0, 0.3))
    assert not far and far.gate[1] > 0.1


def test_recovers_relative_poses_on_simulated_corridor_scans(matcher_name):
    """Real extraction on simulated scans: occlusions, walking people, clutter, 1 cm range noise.

    Scans 3 apart (0.6 m, up to 0.3 rad): the pose must agree with the simulator's truth within
    0.1 m / 0.02 rad (5-10 times the noise) on at least 90 % of pairs, with a median error of a
    few centimetres.
    """
    from mcsmatch.extraction import extract_features
    from mcsmatch.simulator import simulate_run

    run = simulate_run(seed=1, n_scans=120)
    feats = [extract_features(s) for s in run.scans]
    m = get_matcher(matcher_name)
    good, errors = 0, []
    pairs = range(0, 117, 6)
    for i in pairs:
        r = m.match(feats[i], feats[i + 3])
        truth = run.scans[i + 3].true_pose.relative_to(run.scans[i].true_pose)
        if r:
            d, a = pose_error(r.T_ref_query, truth)
            good += d < 0.1 and a < 0.02
            errors.append(d)
    assert good >= 0.9 * len(pairs)
    assert np.median(errors) < 0.03


def test_verification_stops_at_the_deadline_after_the_first_hypothesis():
    """Issue 10: verification is one of the long loops the hard stop covers. A search that
    returns three hypotheses after the limit: the first is verified, the other two are not,
    and the result says so and is not optimal."""

    class Late(PoseVoteMatcher):
        time_limit = 0.05

        def candidates(self, ref, query, *, deadline=None):
            cand = super().candidates(ref, query, deadline=deadline)
            while time.perf_counter() <= deadline:
                time.sleep(0.005)
            return cand

    s = random_scene(25, outlier_ratio=0.2, rng=5)
    on_time = PoseVoteMatcher().match(s.ref, s.query)
    late = Late().match(s.ref, s.query)
    assert on_time.n_hypotheses == 3 and "timed_out" not in on_time.info
    assert late.n_hypotheses == 3 and late.info["timed_out"] == "2 hypotheses not verified"
    assert late.optimal is False and on_time.optimal is True
    # the first hypothesis (the fullest pose bin) is the true pose: still found and verified
    assert late and np.array_equal(late.correspondences, on_time.correspondences)
