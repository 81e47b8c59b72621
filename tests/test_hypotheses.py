"""Several hypotheses per (scan, place) pair, scored with the sensor model, the best kept (issue 9;
seed 001 §III.B-E): ``BaseMatcher.match(scorer=)``, ``Recogniser(score_hypotheses=)``."""

from __future__ import annotations

import pytest
from conftest import INTEL

from mcsmatch.extraction import extract_features
from mcsmatch.io import open_scans
from mcsmatch.matching import get_matcher
from mcsmatch.pose import pose_error
from mcsmatch.recognition import DEFAULT_MIN_SCORE, Recogniser, TopologicalMap
from mcsmatch.recognition.recogniser import RESCUE_SCORE
from mcsmatch.synthetic import random_scene


class _Score:
    def __init__(self, value: float) -> None:
        self.score = value


def test_the_scorer_chooses_among_the_verified_hypotheses():
    scene = random_scene(30, outlier_ratio=0.5, rng=3)
    m = get_matcher("mcs", n_hypotheses=3)
    seen: list[int] = []

    def last_best(poses):
        seen.append(len(poses))
        return [_Score(float(k)) for k in range(len(poses))]

    r = m.match(scene.ref, scene.query, scorer=last_best)
    assert seen == [r.n_hypotheses] and r.n_hypotheses >= 2  # one call, every hypothesis
    assert r.score.score == r.n_hypotheses - 1  # the one it scored best is kept
    # unscoreable poses (None) lose to any scored one; all None: the most features, no score
    r = m.match(scene.ref, scene.query,
                scorer=lambda poses: [None] * (len(poses) - 1) + [_Score(-5.0)])
    assert r.score.score == -5.0
    plain = m.match(scene.ref, scene.query)
    r = m.match(scene.ref, scene.query, scorer=lambda poses: [None] * len(poses))
    assert r.score is None and r.T_ref_query.isclose(plain.T_ref_query)
    with pytest.raises(ValueError, match="scores for"):
        m.match(scene.ref, scene.query, scorer=lambda poses: [])


@pytest.fixture(scope="module")
def intel_p1():
    """Intel's place p1 (scan 17, the evaluation's automatic place there) and scan 232, 0.4 m
    from it: the maximum clique of the pair is a wrong pose (2.1 m, 1.4 rad off), the second
    clique the true one."""
    if not INTEL.exists():
        pytest.skip(f"real data not found at {INTEL}")
    scans = open_scans(INTEL).scans[:233]
    tmap = TopologicalMap.from_run(scans, [17], features=None, submap=True)
    return tmap, scans[232]


def test_the_best_scoring_clique_is_the_true_pose_the_largest_is_not(intel_p1):
    tmap, q = intel_p1
    place = tmap.places[0]
    truth = place.true_pose.inv() @ q.true_pose
    f = extract_features(q)
    kw = dict(gate="none", min_score=DEFAULT_MIN_SCORE, rescue=RESCUE_SCORE)
    one = Recogniser(tmap, get_matcher("mcs"), score_hypotheses=True, **kw).recognise(f, scan=q)
    three = Recogniser(tmap, get_matcher("mcs", n_hypotheses=3), score_hypotheses=True,
                       **kw).recognise(f, scan=q)
    most = Recogniser(tmap, get_matcher("mcs", n_hypotheses=3), **kw).recognise(f, scan=q)
    d, a = pose_error(one[0].result.T_ref_query, truth)
    assert d > 1.0 and not one[0]  # the largest clique alone: wrong, refused
    assert most[0].result.T_ref_query.isclose(one[0].result.T_ref_query)  # most features
    d, a = pose_error(three[0].result.T_ref_query, truth)
    assert d < 0.2 and a < 0.05
    assert three[0].score >= RESCUE_SCORE and three[0]  # the chance test refused, the score rescues
    assert three[0].result.n_hypotheses >= 2


def test_an_alternative_hypothesis_elsewhere_is_a_rival_in_the_distinctiveness_rule():
    """The best place's answer scores 1.3; the other place's best answer 0.6 implies the same
    map pose (support, no rival: margin 1.3 over the floor 0). A scored alternative of either
    implying a pose 20 m away at 1.1 leaves a margin of 0.2 < 0.5: not distinctive; one
    implying the same pose is no rival."""
    import numpy as np

    from mcsmatch.features import FeatureSet
    from mcsmatch.geometry import Pose2D
    from mcsmatch.matching.base import MatchResult
    from mcsmatch.recognition import Place, PlaceMatch
    from mcsmatch.recognition.acceptance import DistinctParams
    from mcsmatch.scoring import AlignmentScore

    f = FeatureSet.from_points([[1.0, 0.0], [0.0, 1.0], [2.0, 2.0]])
    tmap = TopologicalMap((Place("a", 0, f, pose=Pose2D()),
                           Place("b", 1, f, pose=Pose2D(5.0, 0.0, 0.0))))
    rec = Recogniser(tmap, get_matcher("mcs"), gate="none", min_score=1.0,
                     distinct=DistinctParams(alternatives=True), score_hypotheses=True)

    def pm(place, T, score, alternatives=()):
        res = MatchResult("mcs", True, np.zeros((5, 2), dtype=np.int64), T, 5, True, {},
                          alternatives=alternatives)
        al = AlignmentScore(score=score, overlap=1.0, hits=100, conflicts=0, unknown=0,
                            compared=100)
        return PlaceMatch(place, res, None, True, score >= 1.0, alignment=al)

    here, there = Pose2D(1.0, 0.0, 0.0), Pose2D(-4.0, 0.0, 0.0)  # the same map pose (1, 0, 0)
    far = Pose2D(21.0, 0.0, 0.0)
    plain = rec._distinct([pm("a", here, 1.3), pm("b", there, 0.6)])
    assert plain[0].accepted and plain[0].margin == pytest.approx(1.3)
    for k in (0, 1):  # the best place's own alternative, or the other place's
        out = [pm("a", here, 1.3), pm("b", there, 0.6)]
        out[k] = pm(out[k].place_id, out[k].result.T_ref_query, out[k].score,
                    alternatives=((far, 5, 1.1),))
        got = rec._distinct(out)
        assert not got[0].accepted and got[0].margin == pytest.approx(0.2)
    same = rec._distinct([pm("a", here, 1.3, alternatives=((Pose2D(1.2, 0, 0), 5, 1.25),)),
                          pm("b", there, 0.6)])
    assert same[0].accepted and same[0].margin == pytest.approx(1.3)
    few = rec._distinct([pm("a", here, 1.3, alternatives=((far, 2, 1.25),)),
                         pm("b", there, 0.6)])  # fewer than N verified: not a rival
    assert few[0].accepted
    off = Recogniser(tmap, get_matcher("mcs"), gate="none", min_score=1.0,
                     distinct=DistinctParams(), score_hypotheses=True)  # off: not consulted
    assert off._distinct([pm("a", here, 1.3, alternatives=((far, 5, 1.1),)),
                          pm("b", there, 0.6)])[0].accepted


def test_hypotheses_are_scored_without_a_score_threshold(intel_p1):
    # score_hypotheses needs the scan's rays whether or not a threshold judges the score: without
    # it (score off, no min_score) the matcher searched three cliques and kept the largest
    tmap, q = intel_p1
    truth = tmap.places[0].true_pose.inv() @ q.true_pose
    f = extract_features(q)
    three = Recogniser(tmap, get_matcher("mcs", n_hypotheses=3), gate="none", score=False,
                       rescue=None, score_hypotheses=True).recognise(f, scan=q)
    d, a = pose_error(three[0].result.T_ref_query, truth)
    assert d < 0.2 and a < 0.05
