"""Benchmarks of the sensor-model score (issue 9 item 1: well under 1 ms a candidate, 361 beams).

Run with ``pytest benchmarks/bench_scoring.py --benchmark-enable --benchmark-only``. The scans are
rendered by the simulator (180 degrees at 0.5 degrees: 361 beams) outside the timed region; the
score of the true pose is recorded in ``benchmark.extra_info``. Compare the per-candidate time of
the single call with the batched one (``per_candidate_ms``) measured in the same run.
"""

from __future__ import annotations

import math

import pytest

from mcsmatch.geometry import Pose2D
from mcsmatch.scoring import RangeImage, score_alignment, score_alignments, score_views
from mcsmatch.simulator import corridor_world, render_scan


@pytest.fixture(scope="module")
def pair():
    world = corridor_world(n_people=0)
    a = render_scan(world, Pose2D(12.0, 2.0, 0.0), rng=1)
    b = render_scan(world, Pose2D(12.6, 2.2, 0.1), rng=2)
    return a, b, a.true_pose.inv() @ b.true_pose


def test_score_one_candidate_361_beams(benchmark, pair):
    a, b, T = pair
    ra, rb = RangeImage(a), RangeImage(b)
    result = benchmark(score_alignment, ra, rb, T)
    benchmark.extra_info.update(n_beams=a.n_beams, score=result.score, overlap=result.overlap)
    assert result.score > 1.0


def test_score_one_candidate_from_raw_scans(benchmark, pair):
    """Including the O(n) preparation of both range images (a caller that does not cache)."""
    a, b, T = pair
    result = benchmark(score_alignment, a, b, T)
    benchmark.extra_info.update(n_beams=a.n_beams, score=result.score)


@pytest.mark.parametrize("n_poses", [10, 100])
def test_score_batched_candidates(benchmark, pair, n_poses):
    a, b, T = pair
    ra, rb = RangeImage(a), RangeImage(b)
    poses = [T @ Pose2D(0.01 * k, -0.005 * k, 0.001 * k) for k in range(n_poses)]
    results = benchmark(score_alignments, ra, rb, poses)
    if not benchmark.disabled:  # a smoke run (`--benchmark-disable`) has no timings
        benchmark.extra_info.update(
            n_poses=n_poses, per_candidate_ms=1000.0 * benchmark.stats.stats.median / n_poses)
    assert len(results) == n_poses


def test_score_360_place_two_views(benchmark, pair):
    a, b, T = pair
    world = corridor_world(n_people=0)
    back = render_scan(world, Pose2D(12.0, 2.0, math.pi), rng=3)
    views = [(RangeImage(a), Pose2D.identity()), (RangeImage(back), Pose2D(0.0, 0.0, math.pi))]
    result = benchmark(score_views, views, RangeImage(b), T)
    benchmark.extra_info.update(score=result.score)


@pytest.fixture(scope="module")
def signature_index():
    """Signatures of a simulated two-lap run (701 places), built outside the timed region."""
    from mcsmatch.signature import SignatureIndex, scan_signature
    from mcsmatch.simulator import simulate_run

    scans = simulate_run(seed=0).scans
    sigs = [scan_signature(s) for s in scans]
    return scans, sigs, SignatureIndex(sigs)


def test_signature_of_one_scan(benchmark, signature_index):
    from mcsmatch.extraction import extract_features
    from mcsmatch.signature import scan_signature

    scans, _, _ = signature_index
    features = extract_features(scans[100])
    benchmark(scan_signature, scans[100], features)


@pytest.mark.parametrize("k", [5, 20])
def test_shortlist_query(benchmark, signature_index, k):
    scans, sigs, index = signature_index
    import numpy as np

    allowed = np.arange(len(scans)) < 600                 # the earlier part of the run
    idx, _ = benchmark(index.query, sigs[650], k, allowed=allowed)
    benchmark.extra_info.update(places=len(scans), k=k)
    assert idx.size == k
