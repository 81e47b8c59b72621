"""The per-query acceptance rule: a recognition must be distinctive (recognition/acceptance.py).

The planted case: two identical closed rooms 20 m apart (geometric aliasing at its purest: the
same scan is seen in both) and a third room of another shape. A threshold on one pair's score
accepts the query in both identical rooms (one of them false); the distinctiveness rule rejects
both, and still accepts the query in the distinctive room.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mcsmatch.extraction import extract_features
from mcsmatch.geometry import Pose2D
from mcsmatch.loops import LoopCandidate, LoopParams, QueryOutcome, decide_outcomes
from mcsmatch.matching import get_matcher
from mcsmatch.recognition import DEFAULT_MIN_SCORE, Place, Recogniser, TopologicalMap
from mcsmatch.recognition.acceptance import (
    DEFAULT_MIN_MARGIN,
    PEAK_DROP,
    DistinctParams,
    decide_distinct,
    implied_poses,
)
from mcsmatch.recognition.recogniser import RESCUE_SCORE
from mcsmatch.scan import Scan
from mcsmatch.scoring import RangeImage
from mcsmatch.simulator import LaserModel, World, render_scan


def _room(x0: float, walls: list, circles: list, *, other: bool = False) -> None:
    """A closed 10 m x 6 m room at ``x0`` with a notch and three pillars (``other``: an
    L-shaped room with its pillars elsewhere)."""
    pts = ([(0, 0), (10, 0), (10, 2.5), (7, 2.5), (7, 6), (0, 6)] if other else
           [(0, 0), (10, 0), (10, 6), (6, 6), (6, 4.5), (4.5, 4.5), (4.5, 6), (0, 6)])
    for a, b in zip(pts, pts[1:] + pts[:1]):
        walls.append([[a[0] + x0, a[1]], [b[0] + x0, b[1]]])
    for cx, cy in ([(2, 4), (5, 1.5), (3.5, 3)] if other else [(2, 1.5), (7.5, 1.2), (3, 4.2)]):
        circles.append([cx + x0, cy, 0.15])


@pytest.fixture(scope="module")
def aliased():
    walls: list = []
    circles: list = []
    _room(0.0, walls, circles)
    _room(20.0, walls, circles)            # the same room again, 20 m on
    _room(40.0, walls, circles, other=True)
    world = World(walls=walls, circles=circles, circle_labels=("pillar",) * len(circles))
    laser = LaserModel()
    poses = [Pose2D(2.5, 3.0, 0.3), Pose2D(22.5, 3.0, 0.3), Pose2D(42.5, 3.2, 0.2)]
    scans = [render_scan(world, p, laser, rng=k, index=k, odometry=p)
             for k, p in enumerate(poses)]
    feats = [extract_features(s) for s in scans]
    tmap = TopologicalMap.from_run(scans, [0, 1, 2], features=feats, pose_source="true_pose")
    q_alias = render_scan(world, Pose2D(2.8, 2.9, 0.35), laser, rng=10, index=9)
    q_unique = render_scan(world, Pose2D(42.8, 3.0, 0.25), laser, rng=11, index=10)
    return tmap, q_alias, q_unique


def _accepted(rec: Recogniser, scan: Scan) -> list[str]:
    return [pm.place_id for pm in rec.recognise(extract_features(scan), scan=scan) if pm]


def test_the_score_alone_accepts_the_aliased_room_and_the_rule_rejects_it(aliased):
    tmap, q_alias, q_unique = aliased
    matcher = get_matcher("mcs")
    each = Recogniser(tmap, matcher, gate="none", min_score=DEFAULT_MIN_SCORE)
    rule = Recogniser(tmap, matcher, gate="none", min_score=DEFAULT_MIN_SCORE,
                      distinct=DistinctParams())
    # the old rule: both identical rooms pass the score threshold, one of them is false
    assert _accepted(each, q_alias) == ["p0", "p1"]
    # the new rule sees the competition: the pose 20 m on scores as well, so neither is taken
    pms = rule.recognise(extract_features(q_alias), scan=q_alias)
    assert not any(pms)
    assert [pm.distinct for pm in pms[:2]] == [False, False]
    assert abs(pms[0].score - pms[1].score) < DEFAULT_MIN_MARGIN
    # a true revisit of the distinctive room is still accepted, by both rules
    assert _accepted(each, q_unique) == ["p2"]
    assert _accepted(rule, q_unique) == ["p2"]


def test_the_record_says_why_a_match_was_rejected(aliased):
    from mcsmatch.evaluation.records import record_from_match

    tmap, q_alias, _ = aliased
    rec = Recogniser(tmap, get_matcher("mcs"), gate="none", min_score=DEFAULT_MIN_SCORE,
                     distinct=DistinctParams())
    f = extract_features(q_alias)
    pm = rec.recognise(f, scan=q_alias)[0]
    r = record_from_match("mcs", 9, tmap["p0"], pm, f.n_features, None, rec.gate,
                          rec.matcher.acceptance)
    assert not r.accepted and r.reason.startswith("not distinctive")


def test_corroboration_is_not_competition():
    # two places implying the same pose (within 2 m, 0.5 rad) corroborate; 20 m on competes
    d = decide_distinct([[0, 0, 0], [1.5, 0, 0.4], [20, 0, 0]], [1.3, 1.25, 0.5],
                        DistinctParams(min_support=1))
    assert d.accepted and d.same.tolist() == [0, 1] and d.support == 1
    assert math.isclose(d.rival, 0.5) and math.isclose(d.margin, 0.8)
    # moved beyond the sameness radius, the second place becomes the rival
    d = decide_distinct([[0, 0, 0], [2.5, 0, 0], [20, 0, 0]], [1.3, 1.25, 0.5])
    assert not d.accepted and math.isclose(d.margin, 0.05)
    # or turned beyond the sameness angle
    assert not decide_distinct([[0, 0, 0], [0, 0, 0.6]], [1.3, 1.25]).accepted


def test_degenerate_inputs_have_a_defined_outcome():
    d = decide_distinct(np.zeros((0, 3)), [])
    assert d.best == -1 and not d.accepted and d.support == 0
    # NaN scores are ignored; a lone candidate is measured against the floor (0)
    d = decide_distinct([[0, 0, 0], [5, 0, 0]], [float("nan"), 0.2])
    assert d.best == 1 and math.isclose(d.margin, 0.2) and not d.accepted
    assert decide_distinct([[0, 0, 0]], [1.0], DistinctParams(min_support=0)).accepted
    # a candidate without a map pose is never the same answer as another: it competes
    d = decide_distinct([[0, 0, 0], [np.nan, np.nan, np.nan]], [1.3, 1.2],
                        DistinctParams(min_support=0))
    assert not d.accepted and d.support == 0
    # the best one's own score threshold
    assert not decide_distinct([[0, 0, 0]], [0.9], DistinctParams(min_support=0,
                                                                  min_score=1.0)).accepted
    with pytest.raises(ValueError):
        decide_distinct([[0, 0, 0]], [1.0, 2.0])
    for bad in ({"min_margin": float("nan")}, {"same_distance": -1.0},
                {"min_support": -1}, {"min_support": 1.5}, {"min_score": float("inf")}):
        with pytest.raises(ValueError):
            DistinctParams(**bad)


def test_implied_poses_compose_the_map_frame_with_the_match():
    P = implied_poses([Pose2D(1, 2, math.pi / 2), None], [Pose2D(1, 0, 0.1), Pose2D()])
    assert np.allclose(P[0], [1, 3, math.pi / 2 + 0.1]) and np.isnan(P[1]).all()


def test_the_recogniser_refuses_a_wrong_rule_type(aliased):
    with pytest.raises(TypeError):
        Recogniser(aliased[0], get_matcher("mcs"), gate="none", distinct={"min_margin": 0.3})


def _cand(q, ref, x, score):
    return LoopCandidate(q, ref, Pose2D(x, 0.0, 0.0), score, 0.8, 5, 100, 5, 1.0)


def test_loops_decide_each_query_on_its_candidates():
    scans = [Scan.from_fov([1.0], odometry=Pose2D(float(i), 0.0, 0.0), index=i)
             for i in range(30)]
    # query 25: refs 0 and 1 imply the same pose (x = 10), ref 20 implies x = 20.5 scoring
    # nearly as well; query 26: refs 2 and 3 agree, the rival scores far lower
    outs = [QueryOutcome(25, (0, 1, 20), (_cand(25, 0, 10.0, 1.3), _cand(25, 1, 9.0, 1.2),
                                           _cand(25, 20, 0.5, 1.25)), 1.0),
            QueryOutcome(26, (2, 3, 20), (_cand(26, 2, 8.0, 1.3), _cand(26, 3, 7.0, 1.2),
                                           _cand(26, 20, 0.5, 0.6)), 1.0),
            QueryOutcome(27, (), (), 1.0)]
    a, b, c = decide_outcomes(outs, scans, LoopParams())
    assert not a.distinct and a.answer is None and a.best.ref == 0
    assert math.isclose(a.margin, 0.05)
    assert b.distinct and b.answer.ref == 2 and b.support == 1 and math.isclose(b.margin, 0.7)
    assert not c.distinct and c.answer is None
    # the rule off: the best candidate is the answer
    a2 = decide_outcomes(outs, scans, LoopParams(min_margin=0.0))[0]
    assert a2.distinct and a2.answer.ref == 0


def test_the_live_recogniser_applies_the_score_and_the_rule(aliased, tmp_path):
    from mcsmatch.cli.devices import live_recogniser

    tmap, q_alias, q_unique = aliased
    path = tmp_path / "rooms.json.gz"
    tmap.save(path)
    fn = live_recogniser(str(path), "mcs", 3, "none")
    assert fn.recogniser.min_score == DEFAULT_MIN_SCORE
    assert fn.recogniser.distinct == DistinctParams()
    # the defaults of evaluate --gate none: every pose refined, refusals rescued, the peak test
    r = fn.recogniser
    assert (r.refine_all, r.rescue, r.peak) == (True, RESCUE_SCORE, PEAK_DROP)
    assert live_recogniser(str(path), "mcs", 3, "none", peak=None).recogniser.peak is None
    assert fn(q_alias) == []
    lines = fn(q_unique)
    assert len(lines) == 1 and "place p2, score 1." in lines[0]


def test_submap_views_are_registered_where_the_odometry_is_off(aliased):
    from mcsmatch.recognition.submaps import align_views

    tmap, _, q_unique = aliased
    place = tmap["p2"].scan
    truth = place.true_pose.inv() @ q_unique.true_pose
    off = truth @ Pose2D(0.3, -0.2, 0.15)         # odometry 0.36 m and 0.15 rad off
    T0, T1 = align_views([(place, Pose2D()), (q_unique, off)])
    assert T0 == Pose2D()
    err = truth.inv() @ T1
    assert err.distance < 0.05 and abs(err.theta) < 0.01
    # a good odometry pose stays good; a step beyond the limits is not taken
    err = truth.inv() @ align_views([(place, Pose2D()), (q_unique, truth)])[1]
    assert err.distance < 0.05 and abs(err.theta) < 0.01
    far = truth @ Pose2D(0.0, 0.0, 0.6)
    assert align_views([(place, Pose2D()), (q_unique, far)], max_turn=0.1)[1] == far


def test_a_scan_is_not_matched_against_a_place_that_holds_it_as_a_view(aliased):
    import dataclasses

    from mcsmatch.recognition import Query
    from mcsmatch.recognition.recogniser import member_scans

    tmap, q_alias, q_unique = aliased
    p2 = tmap["p2"]
    view = dataclasses.replace(q_unique, index=10)
    truth = p2.true_pose.inv() @ q_unique.true_pose
    holder = dataclasses.replace(p2, views=((p2.scan, Pose2D()), (view, truth)))
    m = TopologicalMap((tmap["p0"], tmap["p1"], holder))
    assert member_scans(holder) == (2, 10)
    rec = Recogniser(m, get_matcher("mcs"), gate="none", exclude_own=True)
    f = extract_features(q_unique)
    assert [p.id for p in rec.places_for(Query(f, index=10))] == ["p0", "p1"]
    assert [p.id for p in rec.places_for(Query(f, index=11))] == ["p0", "p1", "p2"]
    # without the exclusion the scan is scored against itself among the place's views
    own = Recogniser(m, get_matcher("mcs"), gate="none", min_score=DEFAULT_MIN_SCORE)
    pm = own.recognise(f, scan=q_unique)[2]
    alone = Recogniser(tmap, get_matcher("mcs"), gate="none").recognise(f, scan=q_unique)[2]
    assert pm.score > alone.score


def _hall(symmetric: bool):
    """A closed 16 m x 5 m hall centred on the origin, with a 3 m x 2 m alcove off its top wall
    and four pillars. ``symmetric``: a second alcove off the bottom wall and the pillars placed
    so that turning the hall by pi about its centre maps it onto itself (a corridor that looks
    the same both ways); otherwise the hall has one alcove."""
    c = [(-8, -2.5), (-4.5, -2.5), (-4.5, -4.5), (-1.5, -4.5), (-1.5, -2.5), (8, -2.5),
         (8, 2.5), (4.5, 2.5), (4.5, 4.5), (1.5, 4.5), (1.5, 2.5), (-8, 2.5)]
    if not symmetric:
        c = c[:1] + c[5:]
    walls = [[list(a), list(b)] for a, b in zip(c, c[1:] + c[:1])]
    pillars = [(3.0, 1.2), (-3.0, -1.2), (5.5, -1.0), (-5.5, 1.0)]
    circles = [[x, y, 0.15] for x, y in pillars]
    world = World(walls=walls, circles=circles, circle_labels=("pillar",) * len(circles))
    laser = LaserModel()
    views = [render_scan(world, Pose2D(0.0, 0.0, th), laser, rng=k, index=k,
                         odometry=Pose2D(0.0, 0.0, th))
             for k, th in enumerate((0.0, math.pi / 2, math.pi, -math.pi / 2))]
    tmap = TopologicalMap.from_run(views, [0], features=[extract_features(s) for s in views],
                                   pose_source="true_pose", submap=True)
    query = render_scan(world, Pose2D(1.5, 0.3, 0.1), laser, rng=7, index=9)
    return tmap, query


def test_the_turned_rival_rejects_a_scan_that_fits_its_place_turned_by_pi():
    """ACES's false recognitions were mostly corridors turned by pi, with no other place to
    compete. In a hall that looks the same turned by pi, the query at (1.5, 0.3) fits the place
    as well at (-1.5, -0.3) facing the other way: the score and the plain rule accept it (right
    here, but only by luck: nothing in the scan says which way it faces); the turned rival finds
    the twin and rejects it. With one alcove only, the twin no longer fits and the query is
    accepted with the rival on (the twin's view of the plain bottom wall conflicts with the
    beams that enter the alcove)."""
    from mcsmatch.recognition.acceptance import turned_score

    matcher = get_matcher("mcs")
    for symmetric in (True, False):
        tmap, q = _hall(symmetric)
        assert len(tmap["p0"].views) == 4
        plain = Recogniser(tmap, matcher, gate="none", min_score=DEFAULT_MIN_SCORE,
                           distinct=DistinctParams())
        rival = Recogniser(tmap, matcher, gate="none", min_score=DEFAULT_MIN_SCORE,
                           distinct=DistinctParams(turned=True))
        pm = plain.recognise(extract_features(q), scan=q)[0]
        assert pm.accepted and pm.score >= DEFAULT_MIN_SCORE
        T = pm.result.T_ref_query
        assert T.isclose(Pose2D(1.5, 0.3, 0.1), atol=0.1, atol_theta=0.03)
        rays = rival._rays_of(tmap["p0"])
        turned = turned_score(rays, rival._points_of(tmap["p0"]), q, T)
        got = rival.recognise(extract_features(q), scan=q)[0]
        if symmetric:
            assert turned > pm.score - DEFAULT_MIN_MARGIN
            assert not got.accepted and not got.distinct
            assert got.margin == pytest.approx(pm.score - turned, abs=0.05)
        else:
            assert turned < pm.score - DEFAULT_MIN_MARGIN
            assert got.accepted and got.margin >= DEFAULT_MIN_MARGIN


def test_a_corroborated_answer_need_only_not_be_beaten_by_its_turned_twin():
    """``turned_support_margin`` (``--turned-rival lone``): in the one-alcove hall a query at
    (-2, 0) facing +x has a turned twin 0.24 below its score (the alcove is barely in view).
    Alone in the map (one place) it lacks the 0.5 margin and is rejected; with a second place
    (a single scan 3 m ahead of it) putting the query at the same pose, the corroborated
    answer needs only to beat its twin (margin 0) and is accepted; with the margin for every
    answer (``None``, ``--turned-rival on``) it is rejected again."""
    from mcsmatch.recognition.acceptance import TURNED_SUPPORT_MARGIN

    tmap, _ = _hall(False)
    c = [(-8, -2.5), (8, -2.5), (8, 2.5), (4.5, 2.5), (4.5, 4.5), (1.5, 4.5), (1.5, 2.5),
         (-8, 2.5)]
    walls = [[list(a), list(b)] for a, b in zip(c, c[1:] + c[:1])]
    pillars = [(3.0, 1.2), (-3.0, -1.2), (5.5, -1.0), (-5.5, 1.0)]
    world = World(walls=walls, circles=[[x, y, 0.15] for x, y in pillars],
                  circle_labels=("pillar",) * len(pillars))
    laser = LaserModel()
    other = render_scan(world, Pose2D(1.0, 0.0, 0.0), laser, rng=3, index=5)
    p1 = Place("p1", 5, extract_features(other), pose=Pose2D(1.0, 0.0, 0.0), scan=other)
    two = TopologicalMap((tmap["p0"], p1))
    q = render_scan(world, Pose2D(-2.0, 0.0, 0.0), laser, rng=7, index=9)
    f = extract_features(q)
    matcher = get_matcher("mcs")

    def run(m, tsm):
        rec = Recogniser(m, matcher, gate="none", min_score=DEFAULT_MIN_SCORE,
                         distinct=DistinctParams(turned=True, turned_support_margin=tsm))
        return rec.recognise(f, scan=q)

    alone = run(tmap, TURNED_SUPPORT_MARGIN)
    assert len(alone) == 1 and not alone[0].accepted
    assert 0 < alone[0].margin < DEFAULT_MIN_MARGIN
    both = run(two, TURNED_SUPPORT_MARGIN)
    assert [pm.place_id for pm in both if pm.accepted] == ["p0", "p1"]
    assert all(pm.result.T_ref_query is not None for pm in both)
    assert not any(pm.accepted for pm in run(two, None))


class _Fixed:
    """A matcher that puts every query at one pose with 4 features: the features alone fix
    nothing here, so the test is of what the sensor model says about that pose."""

    def __init__(self, pose):
        self.pose = pose
        self.inner = get_matcher("mcs")
        self.name, self.acceptance = "fixed", self.inner.acceptance

    def match(self, ref, query, **kw):
        import dataclasses

        res = self.inner.match(ref, ref, **kw)  # a well-formed accepted result
        return dataclasses.replace(res, T_ref_query=self.pose, n_matched=4, accepted=True,
                                   chance=False, reason="accepted")


def _corridor(x: float, end: float) -> Scan:
    """A 180° scan from (x, 0) heading +x in a corridor 4 m wide (walls y = +-2) with an end
    wall at x = end (beyond the 30 m range: none seen)."""
    ang = np.linspace(-math.pi / 2, math.pi / 2, 181)
    with np.errstate(divide="ignore"):
        ry = np.abs(2.0 / np.sin(ang))
        rx = np.where(np.cos(ang) > 1e-9, (end - x) / np.maximum(np.cos(ang), 1e-9), np.inf)
    return Scan(ranges=np.minimum(np.minimum(ry, rx), 30.0), angles=ang)


@pytest.mark.parametrize("end, flat", [(100.0, True), (5.5, False)])
def test_the_peak_test_refuses_a_pose_a_corridor_does_not_fix(end, flat):
    """A scan seeing only a corridor's two walls fits 1.5 m further along it as well as where
    it was taken (score over the threshold either way): the recognition is refused with the
    peak test (``peak=PEAK_DROP``: moved 1 m it scores the same) and accepted without it
    (the shifted false recognitions of Intel and ACES, docs/results.md "The peak"). With an
    end wall 5.5 m ahead the same 1.5 m error shows in the beams (score under the threshold),
    and the true pose is a peak, accepted with the test on."""
    from mcsmatch.recognition.acceptance import PEAK_DROP, peak_drop

    place_scan = _corridor(0.0, end)
    feats = extract_features(place_scan)
    tmap = TopologicalMap((Place("p0", 0, feats, scan=place_scan, pose=Pose2D()),))
    query = _corridor(1.5, end)
    truth, wrong = Pose2D(1.5, 0.0, 0.0), Pose2D(0.0, 0.0, 0.0)
    got = {}
    for pose in (truth, wrong):
        for peak in (None, PEAK_DROP):
            rec = Recogniser(tmap, _Fixed(pose), gate="none", min_score=DEFAULT_MIN_SCORE,
                             distinct=DistinctParams(), peak=peak)
            [got[pose is truth, peak]] = rec.recognise(feats, scan=query)
    if flat:
        wrong_off, wrong_on = got[False, None], got[False, PEAK_DROP]
        assert wrong_off.score >= DEFAULT_MIN_SCORE and wrong_off.accepted
        assert not wrong_on.accepted and not wrong_on.peaked and wrong_on.peak < PEAK_DROP
        assert math.isnan(wrong_off.peak) and wrong_off.peaked
    else:
        assert got[False, None].score < DEFAULT_MIN_SCORE and not got[False, None].accepted
        on = got[True, PEAK_DROP]
        assert on.accepted and on.peaked and on.peak >= PEAK_DROP
        img_rays = [(RangeImage(place_scan), Pose2D())]
        assert on.peak == pytest.approx(peak_drop(img_rays, query, truth))
    with pytest.raises(ValueError, match="needs a score threshold"):
        Recogniser(tmap, _Fixed(truth), gate="none", peak=PEAK_DROP)
    with pytest.raises(ValueError, match="peak must be"):
        Recogniser(tmap, _Fixed(truth), gate="none", min_score=1.0, peak=float("inf"))


def test_the_views_veto_refuses_a_pose_one_member_scan_of_its_place_contradicts():
    """CSAIL's place p51 (docs/results.md "The views' veto"): a 360° place whose member scans
    were fused askew. Here a room is seen from its middle in four directions, and the view
    facing +y is put 0.8 m off where it was taken. The query's true pose still scores over
    the threshold against the place as a whole (the other views hit what the askew one
    misses), so without the veto it is accepted; on its own the askew view sees more
    conflicts than hits (score < 0), and with the veto (``view_check=VIEW_MIN_SCORE``) the
    recognition is refused, its record saying why. With the views where they were taken the
    same pose passes the veto."""
    from mcsmatch.evaluation.records import record_from_match
    from mcsmatch.recognition.acceptance import VIEW_MIN_SCORE, worst_view_score
    from mcsmatch.recognition.gates import make_gate

    c = [(0, 0), (10, 0), (10, 6), (6, 6), (6, 4.5), (4.5, 4.5), (4.5, 6), (0, 6)]
    walls = [[list(a), list(b)] for a, b in zip(c, c[1:] + c[:1])]
    circles = [[2, 1.5, 0.15], [7.5, 1.2, 0.15], [3, 4.2, 0.15]]
    world = World(walls=walls, circles=circles, circle_labels=("pillar",) * 3)
    laser = LaserModel()
    origin = Pose2D(5.0, 3.0, 0.0)
    turns = (0.0, math.pi / 2, math.pi, -math.pi / 2)
    scans = [render_scan(world, origin @ Pose2D(0, 0, th), laser, rng=k, index=k)
             for k, th in enumerate(turns)]
    query = render_scan(world, Pose2D(5.5, 2.8, 0.3), laser, rng=9, index=9)
    truth = origin.inv() @ Pose2D(5.5, 2.8, 0.3)
    feats = extract_features(scans[0])
    got = {}
    for askew in (False, True):
        views = tuple((s, Pose2D(0, 0, th) @ Pose2D(0.8 if askew and k == 1 else 0.0, 0, 0))
                      for k, (s, th) in enumerate(zip(scans, turns)))
        tmap = TopologicalMap((Place("p0", 0, feats, scan=scans[0], pose=Pose2D(),
                                     views=views),))
        rays = [(RangeImage(s), T) for s, T in tmap["p0"].rays]
        assert (worst_view_score(rays, query, truth) < VIEW_MIN_SCORE) == askew
        for veto in (None, VIEW_MIN_SCORE):
            rec = Recogniser(tmap, _Fixed(truth), gate="none", min_score=DEFAULT_MIN_SCORE,
                             distinct=DistinctParams(), view_check=veto)
            [got[askew, veto]] = rec.recognise(feats, scan=query)
            if askew and veto is not None:
                rec_ = record_from_match("fixed", 9, tmap["p0"], got[askew, veto], 1,
                                         Pose2D(5.5, 2.8, 0.3), make_gate("none", tmap),
                                         rec.matcher.acceptance)
                assert rec_.reason.startswith("contradicted by a view of the place")
    off, on = got[True, None], got[True, VIEW_MIN_SCORE]
    assert off.score >= DEFAULT_MIN_SCORE and off.accepted and off.viewed
    assert math.isnan(off.worst_view)
    assert on.score == pytest.approx(off.score)
    assert not on.accepted and not on.viewed and on.worst_view < VIEW_MIN_SCORE
    right = got[False, VIEW_MIN_SCORE]
    assert right.accepted and right.viewed and right.worst_view > 1.0
    with pytest.raises(ValueError, match="needs a score threshold"):
        Recogniser(tmap, _Fixed(truth), gate="none", view_check=VIEW_MIN_SCORE)
    with pytest.raises(ValueError, match="view_check must be"):
        Recogniser(tmap, _Fixed(truth), gate="none", min_score=1.0, view_check=float("nan"))
