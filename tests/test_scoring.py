"""The sensor-model score (mcsmatch.scoring): hits, conflicts, unknowns, both directions."""

from __future__ import annotations

import math

import numpy as np
import pytest

import mcsmatch
from mcsmatch.errors import ScanError
from mcsmatch.extraction import extract_features
from mcsmatch.geometry import Pose2D
from mcsmatch.scan import Scan
from mcsmatch.scoring import (
    AlignmentScore,
    RangeImage,
    SensorModelParams,
    score_alignment,
    score_alignments,
    score_views,
)
from mcsmatch.simulator import corridor_world, render_scan, simulate_run


def _circle(radius: float = 2.0, n: int = 181, fov: float = math.pi, **kw) -> Scan:
    return Scan.from_fov([radius] * n, fov=fov, **kw)


# --- the model on hand-made scans ------------------------------------------------------------
def test_identity_is_all_hits_and_shift_makes_conflicts():
    s = _circle()
    good = score_alignment(s, s, Pose2D.identity())
    assert (good.hits, good.conflicts, good.unknown) == (362, 0, 0)
    assert good.overlap == 1.0
    assert good.score == pytest.approx(math.log(0.8 / 0.2))
    # moved 0.5 m forward inside a circle: the query's side points land in the ref's free space
    bad = score_alignment(s, s, Pose2D(0.5, 0.0, 0.0))
    assert bad.conflicts > 50 and bad.score < 0


def test_no_return_beams_are_free_space_and_unknown_beams_give_no_evidence():
    ref_free = Scan.from_fov([math.inf] * 181, fov=math.pi, max_range=10.0)
    ref_unknown = Scan.from_fov([math.nan] * 181, fov=math.pi, max_range=10.0)
    query = _circle(3.0, max_range=10.0)
    free = score_alignment(ref_free, query, Pose2D.identity())
    # every query endpoint lies where the ref saw nothing up to 10 m: all conflicts
    assert free.conflicts_query == 181 and free.hits == 0
    # the ref has no endpoints, so nothing is judged the other way
    assert free.hits_ref == free.conflicts_ref == 0
    unknown = score_alignment(ref_unknown, query, Pose2D.identity())
    assert unknown.compared == 0 and unknown.unknown == 181 and unknown.score == 0.0


def test_outside_field_of_view_is_unknown():
    # the query looks backwards: none of its endpoints falls inside the ref's 90 degree wedge
    ref = _circle(2.0, fov=math.pi / 2)
    query = _circle(2.0, fov=math.pi / 2)
    behind = score_alignment(ref, query, Pose2D(0.0, 0.0, math.pi))
    assert behind.compared == 0 and behind.overlap == 0.0
    assert behind.unknown == ref.n_beams + query.n_beams
    # beyond the ref's maximum range: unknown too
    far = score_alignment(_circle(2.0, max_range=5.0), _circle(2.0, max_range=5.0),
                          Pose2D(10.0, 0.0, 0.0))
    assert far.compared == 0


def test_occluded_points_count_for_neither():
    # ref sees a wall at 1 m; the query's wall at 3 m straight ahead is behind it
    ref = _circle(1.0, n=91, fov=math.pi / 4)
    query = _circle(3.0, n=91, fov=math.pi / 4)
    s = score_alignment(ref, query, Pose2D.identity())
    assert s.hits_query == s.conflicts_query == 0          # query points hidden behind the ref
    assert s.conflicts_ref == 91                           # ref's points are in query free space


def test_symmetric_in_the_two_directions(rng):
    world = corridor_world(n_people=0)
    a = render_scan(world, Pose2D(10.0, 2.0, 0.1), rng=1)
    b = render_scan(world, Pose2D(10.7, 2.2, 0.25), rng=2)
    T = a.true_pose.inv() @ b.true_pose
    for _ in range(5):
        Tp = T @ Pose2D(*rng.normal(0.0, [0.3, 0.3, 0.1]))
        ab, ba = score_alignment(a, b, Tp), score_alignment(b, a, Tp.inv())
        assert ab.score == pytest.approx(ba.score)
        assert (ab.hits, ab.conflicts, ab.unknown) == (ba.hits, ba.conflicts, ba.unknown)
        assert (ab.hits_query, ab.conflicts_query) == (ba.hits_ref, ba.conflicts_ref)


def test_batched_equals_single_and_accepts_arrays():
    world = corridor_world(n_people=0)
    a = render_scan(world, Pose2D(10.0, 2.0, 0.0), rng=1)
    b = render_scan(world, Pose2D(10.5, 2.0, 0.1), rng=2)
    T = a.true_pose.inv() @ b.true_pose
    poses = [T, T @ Pose2D(0.3, 0, 0), T @ Pose2D(0, 0.3, 0.05)]
    batch = score_alignments(RangeImage(a), RangeImage(b), poses)
    assert [x.score for x in batch] == [score_alignment(a, b, p).score for p in poses]
    as_array = score_alignments(a, b, np.array([p.as_xytheta() for p in poses]))
    assert [x.score for x in as_array] == [x.score for x in batch]
    assert score_alignments(a, b, []) == []
    assert isinstance(batch[0], AlignmentScore) and batch[0].score > batch[1].score


def test_score_means_the_same_at_another_resolution():
    world = corridor_world(n_people=0)
    from mcsmatch.simulator import LaserModel

    for laser in (LaserModel(), LaserModel(resolution=math.radians(1.0))):
        a = render_scan(world, Pose2D(12.0, 2.0, 0.0), laser, rng=3)
        b = render_scan(world, Pose2D(12.4, 2.1, 0.05), laser, rng=4)
        s = score_alignment(a, b, a.true_pose.inv() @ b.true_pose)
        assert 1.0 < s.score <= math.log(4.0) + 1e-12


def test_bad_input_is_refused():
    s = _circle()
    with pytest.raises(ValueError, match="p_chance < p_hit"):
        SensorModelParams(p_hit=0.2, p_chance=0.5)
    with pytest.raises(ValueError, match="window"):
        SensorModelParams(window=-1)
    with pytest.raises(ValueError, match="sigma_0"):
        SensorModelParams(sigma_0=float("nan"))
    with pytest.raises(ScanError, match=r"\(P, 3\)"):
        score_alignments(s, s, np.zeros((2, 2)))
    with pytest.raises(TypeError, match="Scan or a RangeImage"):
        score_alignment(s, s.points(), Pose2D())
    with pytest.raises(ScanError, match="at least one view"):
        score_views([], s, Pose2D())


# --- 360 degree places: several views ---------------------------------------------------------
def test_multi_view_place_is_recognised_from_the_opposite_direction():
    world = corridor_world(n_people=0)
    here = Pose2D(14.0, 2.0, 0.0)
    fwd = render_scan(world, here, rng=5)
    back = render_scan(world, here @ Pose2D(0.0, 0.0, math.pi), rng=6)
    # the place frame is the forward scan's; the backward view sits at the same spot, turned
    views = [(fwd, Pose2D.identity()), (back, Pose2D(0.0, 0.0, math.pi))]
    q_true = Pose2D(14.5, 2.2, math.pi - 0.1)
    query = render_scan(world, q_true, rng=7)
    T = here.inv() @ q_true
    single = score_alignment(fwd, query, T)
    place = score_views(views, query, T)
    wrong = score_views(views, query, T @ Pose2D(1.0, 0.3, 0.2))
    assert single.compared < 0.2 * place.compared      # a 180 degree scan barely sees it
    assert place.score > 1.0 > wrong.score
    # one view is exactly the pairwise score
    one = score_views([(fwd, Pose2D.identity())], query, T)
    assert one == single


# --- real data and the simulator's chance matches -----------------------------------------------
@pytest.mark.slow
def test_true_pose_scores_far_above_shifted_poses_on_intel(intel_path):
    from mcsmatch.io.carmen import read_carmen

    scans = read_carmen(intel_path).scans
    rng = np.random.default_rng(0)
    true_scores, shifted = [], []
    for i in range(0, len(scans) - 1, 15):
        a, b = scans[i], scans[i + 1]
        T = a.true_pose.inv() @ b.true_pose
        true_scores.append(score_alignment(a, b, T).score)
        ang = rng.uniform(0, 2 * math.pi)
        dT = Pose2D(0.5 * math.cos(ang), 0.5 * math.sin(ang), rng.choice([-0.15, 0.15]))
        shifted.append(score_alignment(a, b, T @ dT).score)
    true_scores, shifted = np.array(true_scores), np.array(shifted)
    assert np.median(true_scores) > 1.1
    assert np.median(shifted) < 0.5
    assert np.mean(true_scores > shifted + 0.3) > 0.9


@pytest.mark.slow
def test_score_rejects_the_railing_chance_matches_that_n_accepts():
    run = simulate_run(seed=0, n_scans=350)
    scans = run.scans
    feats = [extract_features(s) for s in scans]
    images = [RangeImage(s) for s in scans]
    matcher = mcsmatch.get_matcher("mcs")       # N = 3, no gate
    true_scores, false_scores, false_n = [], [], []
    for i in range(0, len(scans), 7):
        p = scans[i].true_pose
        if not (5.0 <= p.x <= 21.0 and p.y <= 4.0):   # the main corridor with the railing
            continue
        for j in range(0, len(scans), 3):
            q = scans[j].true_pose
            if j == i or math.hypot(p.x - q.x, p.y - q.y) > 6.0:
                continue
            r = matcher.match(feats[i], feats[j])
            if not r:
                continue
            err = (p.inv() @ q).inv() @ r.T_ref_query
            s = score_alignment(images[i], images[j], r.T_ref_query).score
            if err.distance < 0.4 and abs(err.theta) < 0.1:
                true_scores.append(s)
            else:
                false_scores.append(s)
                false_n.append(r.n_matched)
    # chance matches exist that N accepts even at the default N = 7 of the demo
    assert len(false_scores) >= 5 and max(false_n) >= 7
    # the score keeps the true ones and rejects every planted chance match
    assert max(false_scores) < 0.5
    assert np.mean(np.array(true_scores) >= 0.5) > 0.95
