"""Submap (360°) places, sensor-model acceptance and ranked queries on rendered corridor scans."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mcsmatch.extraction import extract_features
from mcsmatch.geometry import Pose2D
from mcsmatch.matching import get_matcher
from mcsmatch.recognition import (
    DEFAULT_MIN_SCORE,
    Place,
    Recogniser,
    TopologicalMap,
    fuse_features,
    path_lengths,
    submap_members,
)
from mcsmatch.simulator import corridor_world, render_scan


@pytest.fixture(scope="module")
def world():
    return corridor_world(n_people=0, seed=0)


def _scan(world, pose, k, rng):
    return render_scan(world, pose, rng=rng, index=k, odometry=pose)


@pytest.fixture(scope="module")
def turn_run(world):
    """Along the bottom corridor facing +x, a 180° turn in place at x = 14, and back facing -x."""
    rng = np.random.default_rng(5)
    poses = [Pose2D(x, 2.0, 0.0) for x in np.arange(8.0, 14.01, 0.5)]
    poses += [Pose2D(14.0, 2.0, th) for th in np.linspace(0.0, math.pi, 7)[1:]]
    poses += [Pose2D(x, 2.0, math.pi) for x in np.arange(13.5, 11.9, -0.5)]
    return [_scan(world, T, k, rng) for k, T in enumerate(poses)]


def _place_at(scans, i, *, views):
    f_all = [extract_features(s) for s in scans]
    if not views:
        return TopologicalMap((Place("p", i, f_all[i], pose=scans[i].odometry,
                                     odometry=scans[i].odometry, true_pose=scans[i].true_pose,
                                     scan=scans[i]),))
    members = submap_members(scans, i, lengths=path_lengths(scans), radius=1.0)
    T = [scans[i].odometry.inv() @ scans[j].odometry for j in members]
    fused = fuse_features([(f_all[j], t) for j, t in zip(members, T)])
    place = Place("p", i, fused, pose=scans[i].odometry, odometry=scans[i].odometry,
                  true_pose=scans[i].true_pose, scan=scans[i],
                  views=tuple((scans[j], t) for j, t in zip(members, T)))
    return TopologicalMap((place,))


def test_submap_members_add_headings(turn_run):
    i = 12  # at x = 14, facing +x, before the turn
    members = submap_members(turn_run, i, lengths=path_lengths(turn_run), radius=1.0)
    assert members[0] == i and len(members) >= 3
    headings = [turn_run[j].odometry.theta for j in members]
    assert max(abs(math.remainder(h, 2 * math.pi)) for h in headings) > 2.5  # turned round
    assert all(abs(turn_run[j].odometry.x - 14.0) <= 1.0 + 1e-9 for j in members)


def test_a_submap_place_is_recognised_from_the_opposite_direction(world, turn_run):
    rng = np.random.default_rng(11)
    # a later visit, driving the other way (facing -x) past the place at x = 14
    queries = [_scan(world, Pose2D(x, 2.1, math.pi + 0.03), 100 + k, rng)
               for k, x in enumerate((14.4, 14.0, 13.6))]
    single = _place_at(turn_run, 12, views=False)
    submap = _place_at(turn_run, 12, views=True)
    assert len(submap["p"].views) >= 3 and len(single["p"].rays) == 1
    matcher = get_matcher("mcs")
    for tmap, expect in ((single, False), (submap, True)):
        rec = Recogniser(tmap, matcher, gate="none", min_score=DEFAULT_MIN_SCORE)
        for q in queries:
            best = rec.query(q)
            hit = [c for c in best if c.accepted]
            if not expect:
                assert not hit  # the single forward-facing scan shares nothing with the query
                continue
            assert hit, f"query at x={q.true_pose.x} not recognised"
            truth = tmap["p"].true_pose.inv() @ q.true_pose
            assert hit[0].T_place_query.isclose(truth, atol=0.3, atol_theta=0.05)
            assert hit[0].score >= DEFAULT_MIN_SCORE


def test_fuse_features_merges_repeated_features(turn_run):
    f = extract_features(turn_run[0])
    T = Pose2D.identity()
    twice = fuse_features([(f, T), (f, T)])
    assert twice.n_points == f.n_points and twice.n_lines == f.n_lines
    moved = fuse_features([(f, T), (f, Pose2D(5.0, 0.0, 0.0))])
    assert moved.n_points > f.n_points


def test_submap_map_round_trips_its_views(turn_run, tmp_path):
    tmap = _place_at(turn_run, 12, views=True)
    tmap.save(tmp_path / "m.json.gz")
    back = TopologicalMap.load(tmp_path / "m.json.gz")
    p, q = tmap["p"], back["p"]
    assert len(p.views) == len(q.views)
    for (a, Ta), (b, Tb) in zip(p.views, q.views):
        assert Ta.isclose(Tb, atol=1e-12) and np.array_equal(a.ranges, b.ranges,
                                                              equal_nan=True)
    assert q.features.n_features == p.features.n_features


FREIBURG = (Path(__file__).resolve().parents[2] / "shared" / "datasets" / "carmen"
            / "freiburg-101-corrected.log.gz")


@pytest.mark.slow
@pytest.mark.skipif(not FREIBURG.exists(), reason="real data not found")
def test_check_views_drops_or_reregisters_a_view_fused_askew_freiburg():
    """freiburg-101's first place (scan 6): the odometry turns 0.13 rad too far between scans,
    align_views keeps view 10 0.14 rad off the corrected poses, and every recognition of the
    place inherited that error. The check scores view 10 against the place's scan (-0.04 nats),
    cannot re-register it to 1.0, and drops it (the place is then its scan alone); without the
    check the askew view stays. A view that agrees is kept (freiburg-101's place at scan 146:
    view 149, 0.09 rad off, is re-registered to within 0.01 rad)."""
    from mcsmatch.cli._common import load_scans
    from mcsmatch.recognition.submaps import VIEW_MIN_SCORE, check_views
    from mcsmatch.scoring import RangeImage, score_views

    scans = load_scans(str(FREIBURG))[:30]
    feats = [extract_features(s) for s in scans]

    def worst(tmap):
        p = tmap.places[0]
        errs = {}
        for s, T in p.views[1:]:
            truth = scans[6].true_pose.inv() @ scans[s.index].true_pose
            errs[s.index] = abs((T.inv() @ truth).theta)
        return errs

    off = worst(TopologicalMap.from_run(scans, [6], features=feats, submap=True,
                                        submap_check=False))
    on = worst(TopologicalMap.from_run(scans, [6], features=feats, submap=True))
    assert off == {10: pytest.approx(0.141, abs=0.01)}  # kept by the registration alone
    assert on == {}  # dropped: the place is its own scan, as a single-scan place

    scans = load_scans(str(FREIBURG))[130:160]
    feats = [extract_features(s) for s in scans]
    tm = [TopologicalMap.from_run(scans, [16], features=feats, submap=True, submap_check=c)
          for c in (False, True)]

    def errors(tmap):
        p = tmap.places[0]
        return {s.index: abs((T.inv() @ (p.true_pose.inv() @ s.true_pose)).theta)
                for s, T in p.views[1:]}

    off, on = errors(tm[0]), errors(tm[1])
    assert off[149] > 0.08 and on[149] < 0.01  # re-registered from a turned start
    assert set(on) == set(off)
    # every view kept agrees with the others under the sensor model, and is left as it is
    views = tm[1].places[0].views
    for k, (s, T) in enumerate(views[1:], 1):
        others = [(RangeImage(v), Tv) for j, (v, Tv) in enumerate(views) if j != k]
        assert score_views(others, RangeImage(s), T).score >= VIEW_MIN_SCORE
    assert check_views(list(views)) == [T for _, T in views]  # a checked place stays as it is
