"""Places that learn views from every visit (issue 9, mcsmatch.recognition.learning), on rendered
corridor scans: a place recognised from a turned direction learns the view and then recognises
a query it could not before; only 5 m of path later; a wrong or weak recognition teaches nothing;
the evaluation's parallel rounds learn exactly what a sequential run learns."""

from __future__ import annotations

import json
import math
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from mcsmatch.extraction import extract_features
from mcsmatch.geometry import Pose2D
from mcsmatch.matching import get_matcher
from mcsmatch.recognition import (
    DEFAULT_MIN_SCORE,
    LearnParams,
    Place,
    Recogniser,
    TopologicalMap,
    ViewStore,
)
from mcsmatch.recognition.acceptance import DistinctParams
from mcsmatch.simulator import corridor_world, render_scan

PLACE = Pose2D(14.0, 2.0, 0.0)  # bottom corridor, facing +x
TEACHER = Pose2D(14.1, 2.05, math.radians(80.0))  # turned 80° at the place: shares half
QUERY = Pose2D(13.9, 2.0, math.radians(165.0))  # facing back: shares little with the place


@pytest.fixture(scope="module")
def scene():
    world = corridor_world(n_people=0, seed=0)
    rng = np.random.default_rng(3)

    def scan(pose, k):
        return render_scan(world, pose, rng=rng, index=k, odometry=pose)

    place_scan = scan(PLACE, 0)
    place = Place("p", 0, extract_features(place_scan), pose=PLACE, odometry=PLACE,
                  true_pose=PLACE, scan=place_scan)
    teacher, query = scan(TEACHER, 1), scan(QUERY, 2)
    return TopologicalMap((place,)), teacher, query


def _recogniser(tmap, learn):
    return Recogniser(tmap, get_matcher("mcs"), gate="none", min_score=DEFAULT_MIN_SCORE,
                      distinct=DistinctParams(), learn=learn)


def _correct(pm, tmap, scan):
    truth = tmap[pm.place_id].true_pose.inv() @ scan.true_pose
    return pm.result.T_ref_query.isclose(truth, atol=0.3, atol_theta=0.1)


def test_a_turned_recognition_teaches_a_view_that_recognises_the_query(scene):
    tmap, teacher, query = scene
    fq = extract_features(query)
    # without learning, the query facing back is not recognised
    plain = _recogniser(tmap, None)
    assert not any(plain.recognise(fq, scan=query, index=2))
    rec = _recogniser(tmap, LearnParams())
    [pm] = rec.recognise(extract_features(teacher), scan=teacher, index=1, length=10.0)
    assert pm.accepted and _correct(pm, tmap, teacher)
    assert pm.learned and len(rec.learn) == 1
    view = rec.learn.views["p"][0]
    truth = PLACE.inv() @ TEACHER
    assert view.T_place_view.isclose(truth, atol=0.1, atol_theta=0.03)
    # causal: 4 m of path after the teacher the view is not there yet ...
    assert not any(rec.recognise(fq, scan=query, index=2, length=14.0))
    # ... 5 m after it is, and the query is recognised, at the right pose
    [pm] = rec.recognise(fq, scan=query, index=2, length=15.0)
    assert pm.accepted and _correct(pm, tmap, query)
    # it faces 85° from the learned view and 165° from the place scan: it teaches a third view
    assert pm.learned and len(rec.learn) == 2
    # a second query facing like it adds no heading: nothing more is learned
    [pm] = rec.recognise(fq, scan=query, index=3, length=30.0)
    assert pm.accepted and not pm.learned and len(rec.learn) == 2


def test_a_weak_or_wrong_recognition_teaches_nothing(scene):
    tmap, teacher, query = scene
    place, f = tmap["p"], extract_features(teacher)
    truth = PLACE.inv() @ TEACHER
    store = ViewStore()
    # right pose, but a score or a margin below the learning thresholds
    assert store.consider(place, truth, teacher, f, index=1, length=0.0, score=1.05,
                          margin=2.0) is None
    assert store.consider(place, truth, teacher, f, index=1, length=0.0, score=1.3,
                          margin=0.6) is None
    # a wrong pose claimed with a high score: the registration does not agree with the place
    wrong = truth @ Pose2D(0.0, 0.0, 0.3)
    assert store.consider(place, wrong, teacher, f, index=1, length=0.0, score=1.3,
                          margin=2.0) is None
    # too far from the place, or adding no heading (the place's own direction)
    far = Pose2D(3.0, 0.0, truth.theta)
    assert store.consider(place, far, teacher, f, index=1, length=0.0, score=1.3,
                          margin=2.0) is None
    assert len(store) == 0
    rec = _recogniser(tmap, LearnParams(min_score=5.0))  # a threshold nothing reaches
    [pm] = rec.recognise(f, scan=teacher, index=1, length=10.0)
    assert pm.accepted and not pm.learned and len(rec.learn) == 0
    assert not any(rec.recognise(extract_features(query), scan=query, index=2, length=20.0))


def test_learning_needs_the_distinctiveness_rule(scene):
    tmap, _, _ = scene
    with pytest.raises(ValueError, match="distinct"):
        Recogniser(tmap, get_matcher("mcs"), gate="none", learn=LearnParams())
    with pytest.raises(TypeError):
        Recogniser(tmap, get_matcher("mcs"), gate="none", distinct=DistinctParams(),
                   learn="yes")
    with pytest.raises(ValueError, match="delay"):
        LearnParams(delay=-1.0)
    with pytest.raises(ValueError, match="max_views"):
        LearnParams(max_views=0)


@pytest.fixture(scope="module")
def back_and_forth(back_and_forth_poses):
    """Out along the bottom corridor facing +x, a turn at x = 14, back facing -x, out again,
    and a last pass facing about -x: places at the first scan and at x = 14 (single scans)."""
    world = corridor_world(n_people=0, seed=0)
    rng = np.random.default_rng(5)
    poses = back_and_forth_poses
    scans = [render_scan(world, T, rng=rng, index=k, odometry=T) for k, T in enumerate(poses)]
    from mcsmatch.evaluation import extract_all

    feats = extract_all(scans)
    return scans, feats, TopologicalMap.from_run(scans, [0, 12], features=feats, submap=False)


def test_evaluation_rounds_learn_what_a_sequential_run_learns(back_and_forth):
    from mcsmatch.evaluation import evaluate_run
    from mcsmatch.recognition.selection import path_lengths

    scans, feats, tmap = back_and_forth
    kw = dict(gate="none", features=feats, min_score=DEFAULT_MIN_SCORE,
              distinct=DistinctParams())
    plain = evaluate_run(scans, tmap, "mcs", **kw)["mcs"]
    serial = evaluate_run(scans, tmap, "mcs", learn=LearnParams(), **kw)["mcs"]
    with ProcessPoolExecutor(max_workers=2) as ex:
        par = evaluate_run(scans, tmap, "mcs", learn=LearnParams(), executor=ex, chunk_size=3,
                           **kw)["mcs"]
    keys = [r.key() for r in serial.records]
    assert [r.key() for r in par.records] == keys  # the executor changes nothing
    taught = [(r.scan, r.place) for r in serial.records if r.learned]
    assert taught and all(p == "p1" for _, p in taught)
    assert [(v["scan"], v["place"]) for v in serial.config["learned_views"]] == taught
    # learning adds recognitions, all of them true (a place with more views can also match a
    # scan it recognised before a little differently: a few may be lost, fewer than gained)
    s0, s1 = plain.summary(), serial.summary()
    assert s1["false_accepted"] == s0["false_accepted"] == 0
    assert s1["recall_at_1m"] > s0["recall_at_1m"]
    before = {(r.scan, r.place) for r in plain.records if r.accepted}
    after = {(r.scan, r.place) for r in serial.records if r.accepted}
    assert len(after - before) >= 2 * max(len(before - after), 1)
    # causal: every recognition gained comes 5 m of path or more after the first view taught
    L = path_lengths(scans)
    first = min(L[i] for i, _ in taught)
    assert all(L[i] >= first + 5.0 for i, _ in after - before)
    # the sequential recogniser learns the same views and accepts the same matches
    rec = Recogniser(tmap, get_matcher("mcs"), gate="none", min_score=DEFAULT_MIN_SCORE,
                     distinct=DistinctParams(), learn=LearnParams(), exclude_own=True)
    seq = rec.run(scans, feats)
    assert {(i, pm.place_id) for i, pms in enumerate(seq) for pm in pms if pm.accepted} == after
    assert [(i, pm.place_id) for i, pms in enumerate(seq) for pm in pms if pm.learned] == taught


def test_confirmation_keeps_what_a_neighbour_confirms(back_and_forth):
    from mcsmatch.evaluation import evaluate_run
    from mcsmatch.recognition.confirmation import confirmed
    from mcsmatch.recognition.selection import path_lengths

    scans, feats, tmap = back_and_forth
    kw = dict(gate="none", features=feats, min_score=DEFAULT_MIN_SCORE,
              distinct=DistinctParams(), learn=LearnParams())
    base = evaluate_run(scans, tmap, "mcs", **kw)["mcs"]
    # scans 0.5 m apart: with 0.3 m of path only the scans turning on the spot have neighbours
    conf = evaluate_run(scans, tmap, "mcs", confirm=0.3, **kw)["mcs"]
    assert conf.config["confirm"] == 0.3
    acc = [r for r in base.records if r.accepted]
    expect = confirmed([r.scan for r in acc], [r.place for r in acc],
                       [Pose2D(r.x, r.y, r.theta) for r in acc], path_lengths(scans),
                       [s.odometry for s in scans], distance=0.3)
    kept = {(r.scan, r.place) for r, ok in zip(acc, expect) if ok}
    assert 0 < len(kept) < len(acc)
    assert {(r.scan, r.place) for r in conf.records if r.accepted} == kept
    dropped = [r for r in conf.records if not r.accepted and r.reason.startswith("not confirmed")]
    assert len(dropped) == len(acc) - len(kept)
    with pytest.raises(ValueError, match="confirm"):
        evaluate_run(scans, tmap, "mcs", confirm=-1.0, **kw)


class _Perturbed:
    """A matcher whose poses are off by ``offset`` (the features fixing a pose loosely)."""

    def __init__(self, offset):
        self.inner = get_matcher("mcs")
        self.offset = offset
        self.name, self.acceptance = "perturbed", self.inner.acceptance

    def match(self, ref, query, **kw):
        import dataclasses

        res = self.inner.match(ref, query, **kw)
        if res.T_ref_query is None:
            return res
        return dataclasses.replace(res, T_ref_query=res.T_ref_query @ self.offset)


def _query_near_place():
    """The corridor scanned 0.4 m, 0.1 m, 0.05 rad from PLACE (scan 5): ``(scan, features, the
    true pose in PLACE's frame)``; the refinement and rescue tests' query."""
    truth_pose = PLACE @ Pose2D(0.4, 0.1, 0.05)
    q = render_scan(corridor_world(n_people=0, seed=0), truth_pose,
                    rng=np.random.default_rng(9), index=5, odometry=truth_pose)
    return q, extract_features(q), PLACE.inv() @ truth_pose


def test_refine_lifts_a_pose_just_short_of_the_threshold(scene):
    tmap, _, _ = scene
    q, fq, truth = _query_near_place()
    off = Pose2D(0.15, -0.1, 0.04)
    runs = {}
    for refine in (False, True):
        rec = Recogniser(tmap, _Perturbed(off), gate="none", min_score=DEFAULT_MIN_SCORE,
                         refine=refine)
        [runs[refine]] = rec.recognise(fq, scan=q, index=5)
    plain, refined = runs[False], runs[True]
    assert DEFAULT_MIN_SCORE - 0.4 <= plain.score < DEFAULT_MIN_SCORE and not plain.accepted
    assert refined.accepted and refined.score >= DEFAULT_MIN_SCORE
    err = lambda pm: (truth.inv() @ pm.result.T_ref_query).distance  # noqa: E731
    assert err(refined) < 0.03 < err(plain)


def test_refine_all_polishes_a_pose_already_over_the_threshold(scene):
    """``refine="all"``: a pose 6 cm and 0.02 rad off scores 1.18, over the threshold, so the
    band (``refine=True``) leaves it as it is; refining every pose brings it to 1 cm (score
    1.34, kept because it scores better). CSAIL's near misses were such poses, 0.1-0.4 m or
    0.1-0.2 rad off and scoring over 1.0."""
    tmap, _, _ = scene
    q, fq, truth = _query_near_place()
    got = {}
    for refine in ("band", "all"):
        rec = Recogniser(tmap, _Perturbed(Pose2D(0.05, -0.03, 0.02)), gate="none",
                         min_score=DEFAULT_MIN_SCORE, refine=refine)
        [got[refine]] = rec.recognise(fq, scan=q, index=5)
    err = lambda pm: truth.inv() @ pm.result.T_ref_query  # noqa: E731
    assert got["band"].accepted and got["band"].score >= DEFAULT_MIN_SCORE
    assert err(got["band"]).distance > 0.05 and abs(err(got["band"]).theta) > 0.015
    assert got["all"].accepted and got["all"].score > got["band"].score + 0.1
    assert err(got["all"]).distance < 0.03 and abs(err(got["all"]).theta) < 0.01
    with pytest.raises(ValueError, match="refine must be"):
        Recogniser(tmap, get_matcher("mcs"), gate="none", refine="sometimes")


class _Chance(_Perturbed):
    """The inner matcher's result, refused as its chance test refuses one (``chance``)."""

    def match(self, ref, query, **kw):
        import dataclasses

        res = super().match(ref, query, **kw)
        return dataclasses.replace(res, accepted=False, chance=True,
                                   reason="3 verified features could be chance")


def test_rescue_takes_a_well_scoring_match_the_chance_test_refused(scene):
    """``rescue``: a true pose the chance test refused (here by decree: the wrapper marks it
    ``chance``) and scoring 1.34 is accepted at the rescue score 1.2, with the reason saying so;
    without the rescue, or with a rescue score over its score, it stays refused; a rescued
    match still passes the distinctiveness rule (it is the only candidate here)."""
    from mcsmatch.recognition.recogniser import RESCUE_SCORE

    tmap, _, _ = scene
    q, fq, _ = _query_near_place()
    got = {}
    for rescue in (None, RESCUE_SCORE, 1.38):
        rec = Recogniser(tmap, _Chance(Pose2D()), gate="none", min_score=DEFAULT_MIN_SCORE,
                         distinct=DistinctParams(), rescue=rescue)
        [got[rescue]] = rec.recognise(fq, scan=q, index=5)
    assert got[None].score > 1.3 and not got[None].accepted
    assert not got[1.38].accepted
    assert got[RESCUE_SCORE].accepted and got[RESCUE_SCORE].distinct
    assert got[RESCUE_SCORE].result.reason.startswith("rescued by its score 1.3")
    with pytest.raises(ValueError, match="rescue must be"):
        Recogniser(tmap, get_matcher("mcs"), gate="none", rescue=float("nan"))


def test_confirmation_without_odometry_warns_and_is_off_by_default(back_and_forth, tmp_path,
                                                                    capsys):
    """Confirmation needs the query run's odometry: asked for on scans without it, it says so;
    ``evaluate --gate none`` does not ask for it (issue 9: no odometry at all)."""
    from mcsmatch.cli import main
    from mcsmatch.evaluation import evaluate_run
    from mcsmatch.scan import Scan

    scans, feats, tmap = back_and_forth
    blind = [Scan(ranges=s.ranges, angles=s.angles, timestamp=s.timestamp, odometry=None,
                  true_pose=s.true_pose, max_range=s.max_range, index=s.index) for s in scans]
    kw = dict(gate="none", features=feats, min_score=DEFAULT_MIN_SCORE,
              distinct=DistinctParams())
    with pytest.warns(UserWarning, match="come from scans without odometry: confirmation"):
        conf = evaluate_run(blind, tmap, "mcs", confirm=3.0, **kw)["mcs"]
    assert not any(r.accepted for r in conf.records)
    plain = evaluate_run(blind, tmap, "mcs", **kw)["mcs"]
    assert any(r.accepted for r in plain.records)
    assert main(["evaluate", "sim", "--max-scans", "40", "--matcher", "mcs", "--gate", "none",
                 "--json", "--no-figures", "--out", str(tmp_path)]) == 0
    summary = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert summary["confirm"] is None
    from mcsmatch.recognition.recogniser import RESCUE_SCORE

    # the stop-20 defaults without odometry: every pose refined, the chance test's refusals
    # rescued at RESCUE_SCORE, the turned rival off
    assert summary["refine"] == "all" and summary["rescue"] == RESCUE_SCORE
    assert summary["turned_rival"] is False
