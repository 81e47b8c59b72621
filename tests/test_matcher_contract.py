"""One contract suite, run against every registered matcher (networkx-style)."""

import json

import numpy as np
import pytest

import mcsmatch
from mcsmatch import FeatureSet, Pose2D
from mcsmatch.matching import MATCHERS, MatchResult, get_matcher, match
from mcsmatch.pose import pose_error
from mcsmatch.synthetic import random_scene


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


def test_min_matches_validated(matcher_name):
    with pytest.raises(ValueError, match="at least 3"):
        get_matcher(matcher_name, min_matches=2)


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
