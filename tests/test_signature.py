"""The global place signature and the KD-tree shortlist (mcsmatch.signature)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mcsmatch.errors import ScanError
from mcsmatch.features import FeatureSet
from mcsmatch.geometry import Pose2D
from mcsmatch.scan import Scan
from mcsmatch.signature import (
    SignatureIndex,
    SignatureParams,
    place_signature,
    scan_signature,
)
from mcsmatch.simulator import LaserModel, corridor_world, render_scan


def test_a_360_scan_turned_on_the_spot_keeps_its_signature():
    world = corridor_world(n_people=0)
    laser = LaserModel(fov=2 * math.pi - math.radians(0.5))
    a = render_scan(world, Pose2D(13.0, 2.0, 0.0), laser, rng=1)
    # the same readings, the sensor turned by 90 degrees (a quarter of the beams shifted)
    shift = a.n_beams // 4
    b = Scan(ranges=np.roll(a.ranges, shift), angles=a.angles, max_range=a.max_range)
    # exact for the ranges; the resampled endpoints and the features start at another beam
    sa, sb = scan_signature(a), scan_signature(b)
    n = SignatureParams().n_range_bins
    np.testing.assert_allclose(sa[:n], sb[:n], atol=1e-12)
    for x, y in ((13.8, 2.3), (25.0, 12.0), (4.0, 12.0)):
        other = scan_signature(render_scan(world, Pose2D(x, y, 0.0), laser, rng=2))
        assert np.linalg.norm(sa - sb) < 0.25 * np.linalg.norm(sa - other)


def test_nearby_viewpoints_are_nearer_than_far_ones():
    world = corridor_world(n_people=0)
    a = render_scan(world, Pose2D(13.0, 2.0, 0.0), rng=1)
    near = render_scan(world, Pose2D(13.4, 2.1, 0.1), rng=2)
    far = render_scan(world, Pose2D(27.5, 8.0, math.pi / 2), rng=3)
    sa, sn, sf = (scan_signature(s) for s in (a, near, far))
    assert np.linalg.norm(sa - sn) < np.linalg.norm(sa - sf)


def test_index_equals_brute_force_and_honours_allowed(rng):
    sig = rng.random((200, 12))
    index = SignatureIndex(sig)
    q = rng.random(12)
    order = np.argsort(np.linalg.norm(sig - q, axis=1))
    i, d = index.query(q, k=7)
    assert i.tolist() == order[:7].tolist()
    np.testing.assert_allclose(d, np.linalg.norm(sig[i] - q, axis=1))
    allowed = np.zeros(200, dtype=bool)
    allowed[::37] = True                                  # 6 places allowed, most excluded
    i, _ = index.query(q, k=10, allowed=allowed)
    assert i.tolist() == [j for j in order if allowed[j]]
    assert index.query(q, k=3, allowed=np.zeros(200, dtype=bool))[0].size == 0


def test_degenerate_and_bad_input():
    empty = Scan.from_fov([math.inf] * 181)               # nothing seen at all
    sig = scan_signature(empty, FeatureSet.empty())
    assert sig.shape == (SignatureParams().size,) and np.all(np.isfinite(sig))
    assert sig[-1] == pytest.approx(1.0)                  # all no return
    with pytest.raises(ValueError, match="positive"):
        SignatureIndex([[0.0]]).query([0.0], k=0)
    with pytest.raises(ScanError, match="entries"):
        SignatureIndex([[0.0, 1.0]]).query([0.0], k=1)
    with pytest.raises(ScanError, match="finite"):
        SignatureIndex([[np.nan, 1.0]])
    with pytest.raises(ValueError, match="weights"):
        SignatureParams(weights=(1.0, 1.0))
    with pytest.raises(ScanError, match="at least one view"):
        place_signature([])
    assert len(SignatureIndex(np.empty((0, 3)))) == 0
    assert SignatureIndex(np.empty((0, 3))).query([0, 0, 0], k=2)[0].size == 0


def test_place_signature_of_one_view_is_the_scan_signature():
    world = corridor_world(n_people=0)
    a = render_scan(world, Pose2D(13.0, 2.0, 0.0), rng=1)
    np.testing.assert_allclose(place_signature([(a, Pose2D.identity())]), scan_signature(a))
    back = render_scan(world, Pose2D(13.0, 2.0, math.pi), rng=2)
    both = place_signature([(a, Pose2D.identity()), (back, Pose2D(0.0, 0.0, math.pi))])
    assert both.shape == scan_signature(a).shape and not np.allclose(both, scan_signature(a))


@pytest.mark.slow
def test_shortlist_keeps_the_true_place_on_intel(intel_path):
    from mcsmatch.io.carmen import read_carmen
    from mcsmatch.loops import travel_distances

    scans = read_carmen(intel_path).scans
    sigs = np.array([scan_signature(s) for s in scans])
    index = SignatureIndex(sigs)
    travel = travel_distances(scans)
    xy = np.array([[s.true_pose.x, s.true_pose.y] for s in scans])
    kept = chance = total = 0
    for q in range(0, len(scans), 3):
        allowed = travel <= travel[q] - 10.0
        near = allowed & (np.hypot(*(xy - xy[q]).T) <= 1.0)
        if not near.any():
            continue
        idx, _ = index.query(sigs[q], 20, allowed=allowed)
        total += 1
        kept += bool(near[idx].any())
        # a shortlist of 20 drawn at random keeps a true place this often (expected)
        n_allowed, n_near = int(allowed.sum()), int(near.sum())
        chance += 1.0 - math.prod((n_allowed - n_near - t) / (n_allowed - t)
                                  for t in range(min(20, n_allowed)))
    assert total > 100
    # measured 0.74 at k = 20 over every query (experiments/shortlist_survival.py)
    assert kept / total > 0.65
    assert kept / total > 2.0 * chance / total
