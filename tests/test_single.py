"""The single-correspondence matcher (issue 11): one oriented feature fixes the pose."""

import time

import numpy as np
import pytest

from mcsmatch.extraction import extract_features
from mcsmatch.geometry import Pose2D
from mcsmatch.matching import SingleMatcher, SingleParams, get_matcher
from mcsmatch.pose import pose_error
from mcsmatch.simulator import LaserModel, World, render_scan

NO_CIRCLES = {"circles": np.zeros((0, 3)), "circle_labels": ()}


def _corner_only(pose, seed):
    # two walls meeting at (6, 2), running out of an 8 m laser's range: one corner, two lines,
    # nothing else; the triad and MCS matchers have fewer than three features to work with
    w = World(walls=[[[6.0, 2.0], [6.0, -40.0]], [[6.0, 2.0], [-40.0, 2.0]]], **NO_CIRCLES)
    return extract_features(render_scan(w, pose, LaserModel(max_range=8.0), rng=seed),
                            oriented=True)


def test_one_oriented_correspondence_recovers_a_known_pose():
    A, B = Pose2D(0.0, 0.0, 0.1), Pose2D(0.8, -0.5, -0.25)
    fa, fb = _corner_only(A, 1), _corner_only(B, 2)
    assert fa.n_features == 2 and fb.n_features == 2
    r = get_matcher("single").match(fa, fb)
    assert r, r.reason
    d, a = pose_error(r.T_ref_query, B.relative_to(A))
    assert d < 0.02 and a < 0.005
    assert r.info["single_correspondence"] is True and r.info["support"] == r.n_matched == 2
    assert r.reason.startswith("accepted from one oriented correspondence (corner")
    for other in ("mcs", "triad"):
        assert not get_matcher(other).match(fa, fb)


def test_one_correspondence_still_obeys_the_gate_and_the_score():
    A, B = Pose2D(0.0, 0.0, 0.1), Pose2D(0.8, -0.5, -0.25)
    fa, fb = _corner_only(A, 1), _corner_only(B, 2)
    truth = B.relative_to(A)
    m = get_matcher("single")
    assert not m.match(fa, fb, predicted=truth @ Pose2D(1.0, 0.0, 0.0))
    strict = SingleMatcher(single_min_score=0.999)
    r = strict.match(fa, fb)
    assert not r and "verified features < N" in r.reason


def test_subsampling_beats_the_raw_hypothesis_on_noisy_data():
    """Algorithm 1: over 20 noisy views, the best sub-sampled corner hypothesis (judged by the
    other features and the sensor-model score) is nearer the truth than the raw frame-to-frame
    pose. Measured: mean translation error 0.009 m vs 0.025 m, heading 0.003 vs 0.007 rad."""
    w = World(walls=[[[4.0, 1.0], [4.0, -2.0]], [[4.0, 1.0], [1.5, 1.0]]],
              circles=[[9.0, -6.0, 0.1], [10.0, 5.0, 0.1], [12.0, -1.0, 0.1], [8.0, 7.0, 0.1]],
              circle_labels=("pole",) * 4)
    m = SingleMatcher(n_refine=20, stop_fraction=2.0)  # refine every oriented correspondence
    A, B = Pose2D(), Pose2D(0.3, -0.2, 0.15)
    truth = B.relative_to(A)
    raw_err, sub_err = [], []
    for seed in range(20):
        fa = extract_features(render_scan(w, A, LaserModel(range_sigma=0.005), rng=seed),
                              oriented=True)
        fb = extract_features(render_scan(w, B, LaserModel(range_sigma=0.025), rng=100 + seed),
                              oriented=True)
        h = m.hypotheses(fa, fb)
        corner = h.kind == 0
        if not corner.any():
            continue
        comb = h.combined(m.params.score_weight)
        raw = np.flatnonzero(corner & ~h.subsampled)
        sub = np.flatnonzero(corner & h.subsampled)
        assert sub.size and sub.size % m.params.n_subsamples == 0
        best_raw, best_sub = raw[np.argmax(comb[raw])], sub[np.argmax(comb[sub])]
        raw_err.append(pose_error(Pose2D.from_xytheta(h.poses[best_raw]), truth))
        sub_err.append(pose_error(Pose2D.from_xytheta(h.poses[best_sub]), truth))
    assert len(raw_err) >= 15
    raw_err, sub_err = np.array(raw_err), np.array(sub_err)
    assert sub_err[:, 0].mean() < 0.6 * raw_err[:, 0].mean()
    assert sub_err[:, 1].mean() < 0.6 * raw_err[:, 1].mean()
    assert sub_err[:, 0].max() < raw_err[:, 0].max()


def test_hypotheses_are_capped_and_in_descriptor_order():
    from mcsmatch.synthetic import random_scene

    s = random_scene(40, outlier_ratio=0.3, rng=4)
    m = SingleMatcher(max_hypotheses=50, n_refine=0)
    h = m.hypotheses(s.ref, s.query)
    assert len(h) == 50 and h.capped
    r = m.match(s.ref, s.query)
    assert r and r.info["capped"] and not r.optimal


def test_params_are_validated():
    with pytest.raises(ValueError, match="max_hypotheses"):
        SingleParams(max_hypotheses=0)
    with pytest.raises(TypeError, match="not both"):
        SingleMatcher(params=SingleParams(), n_refine=3)
    with pytest.raises(TypeError, match="FeatureSet or a Scan"):
        SingleMatcher().match("scan", "scan")


def test_scans_are_accepted_directly():
    from mcsmatch.simulator import simulate_run

    run = simulate_run(seed=3, n_scans=12)
    r = SingleMatcher().match(run.scans[0], run.scans[2])
    truth = run.scans[2].true_pose.relative_to(run.scans[0].true_pose)
    assert r and r.T_ref_query.isclose(truth, atol=0.1, atol_theta=0.02)
    assert r.info["sensor_score"] > 0.5


def test_time_limit_stops_the_batches_and_the_verification():
    """Issue 10: ``time_limit`` bounds the single matcher too. A limit already spent when the
    search starts: one batch of candidates, no sub-sampling, one verification, marked."""
    from mcsmatch.synthetic import random_scene

    s = random_scene(60, outlier_ratio=0.5, rng=6)
    full = SingleMatcher(stop_fraction=2.0)              # every candidate: many batches
    free = full.match(s.ref, s.query)
    assert free and "timed_out" not in free.info and free.info["hypotheses"] > 400
    spent = SingleMatcher(stop_fraction=2.0, time_limit=1e-9)
    h = spent.hypotheses(s.ref, s.query, deadline=time.perf_counter() - 1.0)
    assert len(h) == SingleParams().batch_size and h.capped
    assert h.timed_out == "candidate batches"
    r = spent.match(s.ref, s.query)
    assert r.optimal is False and "candidate batches" in r.info["timed_out"]
    assert r.n_hypotheses == 1
    if r:   # the first batch is the best by descriptor: still verified geometry
        d, a = pose_error(r.T_ref_query, s.T_ref_query)
        assert d < 0.2 and a < 0.05
    # no limit and the default limit give the same answer on a scan pair (milliseconds)
    unlimited = SingleMatcher(stop_fraction=2.0, time_limit=None).match(s.ref, s.query)
    assert np.array_equal(unlimited.correspondences, free.correspondences)
    with pytest.raises(ValueError, match="time_limit"):
        SingleParams(time_limit=0)
