"""Object models, their database file, and detection by rendering (issue 11 item 5)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mcsmatch.detection import (
    DetectionParams,
    detect_objects,
    evaluate_detection,
    refine_pose,
    score_object,
)
from mcsmatch.errors import ScanError
from mcsmatch.geometry import Pose2D
from mcsmatch.objects import ModelDatabase, ModelFormatError, ObjectModel, default_database
from mcsmatch.simulator import (
    LaserModel,
    World,
    object_world,
    render_scan,
    simulate_run,
    visible_objects,
)

DB = default_database()


def _scene(placements, walls=(), rng=0, extra_circles=()):
    """A world of the given ``(model_name, T_world_object)`` placements (sensor at the origin)."""
    segs, circles = [np.zeros((0, 2, 2))], [np.zeros((0, 3))]
    if walls:
        segs.append(np.asarray(walls, dtype=float))
    for name, T in placements:
        s, c = DB[name].primitives(T)
        segs.append(s)
        circles.append(c)
    if extra_circles:
        circles.append(np.asarray(extra_circles, dtype=float))
    circ = np.concatenate(circles)
    world = World(walls=np.concatenate(segs), circles=circ, circle_labels=("x",) * len(circ))
    return render_scan(world, Pose2D(), rng=rng)


BACK_WALL = [[[7.0, -6.0], [7.0, 6.0]]]


# ------------------------------------------------------------------------------ the models
def test_default_database_holds_the_four_models_with_their_features():
    assert DB.names == ("chair", "table", "pillar", "bin")
    assert DB["chair"].features().n_points == 4       # one point per leg
    assert DB["table"].features().n_points == 4
    assert DB["pillar"].features().n_points == 1      # one compact body: one point
    # the pillar's diagonal stays within the extraction's point extent (0.7 m)
    assert 2 * DB["pillar"].radius <= 0.7


def test_render_is_exact_and_parts_occlude_each_other():
    chair = DB["chair"]
    T = Pose2D(3.0, 0.0, 0.0)                         # legs at x = 2.79 and 3.21, y = +-0.21
    r = chair.render(T, [math.atan2(0.21, 2.79), 0.0])
    assert r[0] == pytest.approx(math.hypot(2.79, 0.21) - 0.025, abs=1e-9)
    assert np.isinf(r[1])                             # between the legs
    # turned 45 degrees, one leg stands straight behind another: the beam stops at the first
    turned = Pose2D(3.0, 0.0, math.pi / 4)
    assert chair.render(turned, [0.0])[0] == pytest.approx(3.0 - 0.21 * math.sqrt(2) - 0.025)


def test_database_json_round_trip(tmp_path):
    path = tmp_path / "db.json"
    DB.save(path)
    back = ModelDatabase.load(path)
    assert back.names == DB.names
    for a, b in zip(DB, back, strict=True):
        assert np.array_equal(a.circles, b.circles)
        assert all(np.array_equal(p, q) for p, q in zip(a.polygons, b.polygons, strict=True))
        assert (a.symmetry, a.clearance) == (b.symmetry, b.clearance)


@pytest.mark.parametrize("text, message", [
    ("{not json", "not valid JSON"),
    ('{"models": []}', "at least one model"),
    ('{"version": 7, "models": []}', "version 7"),
    ('{"models": [{"name": "x"}]}', "empty outline"),
    ('{"models": [{"name": "x", "circles": [[0, 0, -1]]}]}', "positive radii"),
    ('{"models": [{"name": "x", "polygons": [[[0, 0], [1, 1]]]}]}', "three"),
    ('{"models": [{"name": "x", "circles": [[0, 0, 1]], "colour": 3}]}', "unknown keys"),
    ('{"models": [{"name": "a", "circles": [[0, 0, 1]]}, {"name": "a", "circles": '
     '[[0, 0, 1]]}]}', "duplicate"),
])
def test_bad_database_files_say_what_is_wrong(tmp_path, text, message):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(ModelFormatError, match=message):
        ModelDatabase.load(path)


def test_missing_database_file_is_a_clear_error(tmp_path):
    with pytest.raises(ModelFormatError, match="cannot read"):
        ModelDatabase.load(tmp_path / "nope.json")


def test_heading_error_respects_symmetry():
    assert DB["pillar"].heading_error(0.0, math.pi / 2) == pytest.approx(0.0, abs=1e-12)
    assert DB["bin"].heading_error(0.0, math.pi / 2) == pytest.approx(math.pi / 2)
    assert DB["bin"].heading_error(0.1, math.pi + 0.1) == pytest.approx(0.0, abs=1e-12)
    round_bin = ObjectModel("round", circles=[[0.0, 0.0, 0.2]], symmetry=0)
    assert round_bin.heading_error(0.0, 2.0) == 0.0


# ------------------------------------------------------------------------------ the score
def test_score_counts_hits_conflicts_and_occlusion_beam_by_beam():
    pillar = DB["pillar"]
    at = Pose2D(3.0, 0.3, 0.2)
    scan = _scene([("pillar", at)], BACK_WALL)
    good = score_object(scan, pillar, at)
    assert good.hits >= 10 and good.conflicts == 0 and good.clutter == 0
    assert good.free_sides == 2 and good.attached_sides == 0
    # 0.4 m to the side: its beams see the wall behind where the model would be
    off = score_object(scan, pillar, Pose2D(3.0, 1.2, 0.2))
    assert off.conflicts >= 10 and off.hits == 0 and off.score < 0
    # behind the pillar (further away, same bearing): hidden, so no evidence either way
    behind = score_object(scan, DB["chair"], Pose2D(5.0, 0.5, 0.0))
    assert behind.hits == 0 and behind.conflicts == 0 and behind.occluded > 0


def test_refine_pose_recovers_the_true_pose_from_an_offset_start():
    at = Pose2D(2.5, -0.4, 0.3)
    scan = _scene([("bin", at)], BACK_WALL, rng=3)
    pts = scan.points()
    near = pts[np.hypot(*(pts - at.translation).T) < 0.5]
    T = refine_pose(DB["bin"], Pose2D(2.58, -0.35, 0.45), near)
    assert math.hypot(T.x - at.x, T.y - at.y) < 0.02
    assert DB["bin"].heading_error(T.theta, at.theta) < 0.03


# ------------------------------------------------------------------------------ detection
@pytest.mark.parametrize("name, at", [
    ("chair", Pose2D(2.0, 0.6, 0.4)),
    ("table", Pose2D(2.5, -0.8, -0.3)),
    ("pillar", Pose2D(3.0, 0.5, 0.7)),
    ("bin", Pose2D(2.2, -0.5, 1.1)),
])
def test_a_model_at_a_known_pose_is_detected_at_that_pose(name, at):
    scan = _scene([(name, at)], BACK_WALL, rng=5)
    found = detect_objects(scan, DB)
    assert found, f"no detection of the {name}"
    best = found[0]
    assert best.model == name
    assert math.hypot(best.pose.x - at.x, best.pose.y - at.y) < 0.05
    assert DB[name].heading_error(best.pose.theta, at.theta) < 0.05
    assert best.score >= DetectionParams().min_score
    # nothing else is claimed in this scene
    assert [d.model for d in found] == [name]


def test_an_object_hidden_behind_another_is_not_claimed():
    pillar_at, chair_at = Pose2D(2.0, 0.0, 0.0), Pose2D(4.0, 0.0, 0.0)
    scan = _scene([("pillar", pillar_at), ("chair", chair_at)], BACK_WALL, rng=2)
    # the truth agrees the chair is hidden: no beam reaches it
    found = detect_objects(scan, DB, min_score=-math.inf)
    assert found[0].model == "pillar"
    assert not [d for d in found if d.model == "chair"
                and math.hypot(d.pose.x - chair_at.x, d.pose.y - chair_at.y) < 0.5]
    # at its true pose it is all occluded: no evidence, far below the threshold
    ev = score_object(scan, DB["chair"], chair_at)
    assert ev.hits == 0 and ev.conflicts == 0 and ev.occluded == ev.rendered > 0
    assert ev.score < DetectionParams().min_score


def test_an_empty_scene_gives_no_detection():
    walls = [[[0.5, -2.0], [8.0, -2.0]], [[0.5, 2.0], [8.0, 2.0]], [[8.0, -2.0], [8.0, 2.0]]]
    assert detect_objects(_scene([], walls), DB) == []
    # nothing at all in range: every beam a no-return
    assert detect_objects(_scene([]), DB, min_score=-math.inf) == []


def test_round_clutter_is_not_taken_for_the_box_models():
    # a round bin and a post, the size of the box models: flat sides do not fit them
    scan = _scene([], BACK_WALL, extra_circles=[[2.0, 0.5, 0.15], [2.5, -0.8, 0.2]])
    assert detect_objects(scan, DB) == []


def test_detect_objects_rejects_bad_input():
    from mcsmatch.errors import ScanError

    with pytest.raises(ScanError, match="needs a Scan"):
        detect_objects(np.zeros(5), DB)
    with pytest.raises(ScanError, match="min_score"):
        DetectionParams(min_score=float("nan"))


# ------------------------------------------------------------------------------ evaluation
@pytest.mark.slow
def test_evaluation_on_the_simulated_corridor_finds_the_objects_in_view():
    world = object_world(seed=0)
    run = simulate_run(seed=0, world=world, n_scans=150)
    ev = evaluate_detection(run.scans[::6], world)
    s = ev.summary()
    assert s["objects"] > 10
    # every object in view matched at most once per scan; recall over the curve is monotone
    curve = ev.curve()
    assert all(a["recall"] <= b["recall"] for a, b in zip(curve, curve[1:]))
    assert curve[-1]["recall"] >= 0.75  # 0.79 measured on this stretch (0.87 on every 5th scan)
    # the zero-false-positive point is on the curve and above every false positive
    if s["threshold_at_zero_fp"] is not None and s["max_false_positive_score"] is not None:
        assert s["threshold_at_zero_fp"] > s["max_false_positive_score"]
    truth_by_scan = {}
    for t in ev.truth:
        truth_by_scan.setdefault(t["scan"], set()).add(t["object"])
    for d in ev.detections:
        if d["outcome"] == "tp":
            assert d["object"] in truth_by_scan[d["scan"]]
            assert d["position_error"] <= 0.2


def test_visible_objects_counts_the_beams_on_each_object():
    world = object_world(seed=0)
    laser = LaserModel()
    for k in (0, 40, 80):
        pose = simulate_run(seed=0, world=world, n_scans=k + 1).scans[k].true_pose
        vis = visible_objects(world, pose, laser, time=k / laser.rate_hz)
        assert len(vis) == len(world.objects)
        assert all(v["beams"] >= 0 and v["parts_seen"] <= DB[v["name"]].n_parts for v in vis)
    json.dumps([{k: v for k, v in row.items() if k != "pose"} for row in vis])


def test_an_object_cut_by_the_field_of_view_is_not_claimed_nor_counted_in_view():
    from mcsmatch.simulator import PlacedObject

    at = Pose2D(0.0, -2.0, 0.0)                    # straddles the first beam (-90 degrees)
    segs, _ = DB["pillar"].primitives(at)
    world = World(walls=segs, circles=np.zeros((0, 3)), circle_labels=(),
                  objects=(PlacedObject("pillar", at, np.arange(segs.shape[0])),))
    scan = render_scan(world, Pose2D(), rng=0)
    (truth,) = visible_objects(world, Pose2D())
    assert truth["beams"] > 10 and truth["at_fov_edge"]
    assert detect_objects(scan, DB) == []
    ev = evaluate_detection([scan.with_poses(true_pose=Pose2D())], world)
    assert ev.truth == []                          # not in view: the recall does not count it


def test_a_chair_showing_two_legs_is_found_from_that_pair():
    from mcsmatch.extraction import extract_features

    # square to the beam at 3 m: the back legs hide (all but a reading) behind the front ones
    at = Pose2D(3.0, 0.0, 0.0)
    scan = _scene([("chair", at)], BACK_WALL, rng=4)
    pts = extract_features(scan).points
    assert np.sum(np.hypot(*(pts - at.translation).T) < 0.4) == 2   # two point features
    found = detect_objects(scan, DB)
    assert [d.model for d in found] == ["chair"]
    assert math.hypot(found[0].pose.x - at.x, found[0].pose.y - at.y) < 0.05
    assert found[0].support == 2


# ------------------------------------------------------------------------ partly hidden objects
def _beams_on(scan, at, model):
    """Beams of ``scan`` that measured ``model`` at ``at`` (within 3 cm), and beams its
    outline covers."""
    from mcsmatch.scoring import RangeImage

    img = RangeImage(scan)
    exp = DB[model].render(at, img.angles)
    on = np.isfinite(exp) & (np.abs(img.surface - exp) < 0.03)
    return int(on.sum()), int(np.isfinite(exp).sum())


def test_a_pillar_half_hidden_behind_another_object_is_found_at_its_pose():
    # a pillar turned to show a corner, a round post nearer the robot hiding about half of it:
    # one side of the silhouette is free, the other in the post's shadow, past which the
    # beams see the far wall
    at, post = Pose2D(2.5, 0.1, 0.6), [1.3, -0.15, 0.1]
    scan = _scene([("pillar", at)], BACK_WALL, rng=3, extra_circles=[post])
    seen, rendered = _beams_on(scan, at, "pillar")
    assert 10 <= seen < rendered                             # partly hidden, not wholly
    ev = score_object(scan, DB["pillar"], at)
    assert ev.free_sides == 1 and ev.occluded_sides == 1 and ev.clear_sides == 1
    found = detect_objects(scan, DB)
    assert [d.model for d in found] == ["pillar"]
    assert math.hypot(found[0].pose.x - at.x, found[0].pose.y - at.y) < 0.05
    assert DB["pillar"].heading_error(found[0].pose.theta, at.theta) < 0.05
    # before occlusion was neutral in the free-standing check, this was not reported: the same
    # pose with the hidden side counted as not free is not free-standing
    from mcsmatch.detection import ObjectScore, stands_free

    assert not stands_free(ObjectScore(ev.score, ev.hits, 0, ev.occluded, 0, 0, ev.rendered,
                                       free_sides=1))


def test_a_bin_with_one_end_hidden_is_found_with_the_right_heading():
    # a corner and both faces of the bin seen, a post nearer the robot hiding the end of one:
    # the readings' centre is not the bin's, and which face is which is for the seen corner
    # (an anchored candidate) and the rival poses of the bin on the same cluster to settle
    at, post = Pose2D(2.2, -0.2, 0.9), [1.3, 0.05, 0.1]
    scan = _scene([("bin", at)], BACK_WALL, rng=3, extra_circles=[post])
    seen, rendered = _beams_on(scan, at, "bin")
    assert 10 <= seen < rendered
    ev = score_object(scan, DB["bin"], at)
    assert ev.occluded_sides == 1 and ev.clear_sides == 1
    found = detect_objects(scan, DB)
    assert [d.model for d in found] == ["bin"]
    assert math.hypot(found[0].pose.x - at.x, found[0].pose.y - at.y) < 0.05
    assert DB["bin"].heading_error(found[0].pose.theta, at.theta) < 0.05


def test_a_wall_end_beside_a_nearer_thing_is_not_claimed():
    # the end of a wall at an opening (the far wall behind), a post in front hiding the wall a
    # little further along: the visible end is a face of the pillar's width with one free end.
    # Past the post's shadow the wall resumes at the same range, so the hidden side does not
    # count as standing free and nothing is claimed (counting the occluded side whatever lies
    # past the shadow claims a pillar here, 32 nats)
    stub = [[[3.0, -3.0], [3.0, 0.4]]]
    scan = _scene([], BACK_WALL + stub, rng=1, extra_circles=[[1.5, -0.15, 0.1]])
    assert detect_objects(scan, DB) == []
    # a piece of wall between two openings, a post hiding one end: one straight face, free on
    # one side, the far wall past the shadow on the other. A bin standing there would show
    # the same, and so would any wall's end: without a seen corner it is not claimed (a bin at
    # 10 nats otherwise)
    piece = [[[3.0, -0.25], [3.0, 0.2]]]
    scan = _scene([], BACK_WALL + piece, rng=1, extra_circles=[[1.5, -0.08, 0.1]])
    assert detect_objects(scan, DB) == []


def test_a_lone_arc_of_clutter_of_the_wrong_radius_is_not_claimed():
    # round columns (radius 0.18, 0.25 and 0.35 m), each partly hidden behind a post nearer the
    # robot: an arc with one end free and one in the shadow, which the bin's corner fits within
    # the tolerance on a handful of beams. A round thing of the arc's radius explains it
    # better, so nothing is claimed (without the round rival a bin at 11-15 nats each)
    for column, post in (([3.5, 0.0, 0.18], [1.4, -0.2, 0.1]), ([2.5, 0.0, 0.25], [1.4, 0.1, 0.1]),
                         ([2.5, 0.0, 0.35], [1.4, -0.1, 0.1])):
        scan = _scene([], BACK_WALL, rng=2, extra_circles=[column, post])
        assert detect_objects(scan, DB) == [], column


# ------------------------------------------------------- the rules added at stop 16 (obj16)
# Each was found on the simulated corridor's seeds 0-5 (every 5th scan, each miss and false
# positive drawn); each test below fails with its rule turned off (the patched lines).
def _corner_scene(rng):
    # a wall's outer corner: a stub of the pillar's width (x = 0.8, y 2.33 to 2.78) and a wall
    # running away along y = 2.33 behind a round thing nearer the robot; a far wall behind
    # the stub's free end. Seen from the origin it is a pillar's corner with one side hidden
    far = [[[-3.0, 3.73], [5.0, 3.73]]]
    walls = far + [[[0.8, 2.33], [3.5, 2.33]], [[0.8, 2.33], [0.8, 2.78]]]
    return _scene([], walls, rng=rng, extra_circles=[[0.9, 1.3, 0.3]])


def test_a_wall_corner_whose_wall_goes_on_behind_a_nearer_thing_is_not_claimed():
    # past the nearer thing's shadow the readings go on along the line of the face the
    # silhouette ends on: one straight surface runs behind it, so the pillar-sized corner may
    # be a piece of a longer wall (seed 5's false positive at 31 nats, the same scene)
    from unittest import mock

    from mcsmatch import detection

    at = Pose2D(1.025, 2.555, 0.0)                  # the pillar that fits the corner
    for rng in (0, 1, 2):
        scan = _corner_scene(rng)
        ev = score_object(scan, DB["pillar"], at)
        assert ev.continued_sides == 1 and ev.occluded_sides == 0 and ev.free_sides == 1
        assert detect_objects(scan, DB) == []
    # the rule off: the hidden side counts as occluded and the corner stands free as a pillar
    # at 30 nats (what let seed 5's false positive through; here a bin fitted to the same
    # corner happens to tie with it, so neither is reported, which seed 5's scan did not offer)
    explain: list = []
    with mock.patch.object(detection, "_face_continues", lambda *a: False):
        detect_objects(_corner_scene(0), DB, explain=explain)
    pillars = [e for e in explain if e["model"] == "pillar"
               and math.hypot(e["pose"].x - at.x, e["pose"].y - at.y) < 0.05]
    assert pillars and detection.stands_free(pillars[0]["evidence"])
    assert pillars[0]["evidence"].score > 20


def test_a_pillar_half_hidden_behind_a_post_is_still_found_past_a_face_continuing_check():
    # the half-hidden pillar of the test above: past the post's shadow the far wall is not on
    # the line of the pillar's face, so its hidden side stays occluded (neutral)
    at, post = Pose2D(2.5, 0.1, 0.6), [1.3, -0.15, 0.1]
    for rng in (3, 4, 5):
        scan = _scene([("pillar", at)], BACK_WALL, rng=rng, extra_circles=[post])
        ev = score_object(scan, DB["pillar"], at)
        assert ev.continued_sides == 0 and ev.occluded_sides == 1


# ----------------------------------------------------------- the rules added at stop 18 (obj18)
_GRAZING_PILLAR = Pose2D(0.8, 2.54, 1.49)


def _grazing_wall_scene(rng, *, long_wall=True):
    # seed 14, scan 5 (every 5th scan), redrawn: a pillar-sized step seen from the origin at
    # 66-78 degrees; with ``long_wall`` a wall runs on from its left face along the same line
    # for 1.6 m, seen at a grazing angle (6 degrees): its readings beside the step lie 0.3 m
    # apart, the first outside the clearance, so that side looked free (a wall's outer corner
    # claimed as a pillar at 38.4 nats). Without it, a wall behind crosses the face's line
    # square, 0.3 m behind the pillar
    corners = _GRAZING_PILLAR.apply(DB["pillar"].polygons[0])
    c0 = corners[3]                                   # the near end of the left face
    u = (corners[2] - c0) / np.hypot(*(corners[2] - c0))
    n = np.array([-u[1], u[0]])                       # away from the pillar
    other = ([[c0, c0 + 1.6 * u]] if long_wall
             else [[c0 + 0.75 * u - 0.1 * n, c0 + 0.75 * u + 2.5 * n]])
    return _scene([("pillar", _GRAZING_PILLAR)], other, rng=rng)


def test_a_face_running_on_as_a_grazing_wall_past_a_free_side_is_not_claimed():
    # the readings beside the free side lie on the line of the face it ends on and spread
    # along it over more than the clearance: the surface goes on, the step may be a piece of it
    from unittest import mock

    from mcsmatch import detection

    for rng in (0, 2, 4):                  # noise draws where the detector claimed the step
        scan = _grazing_wall_scene(rng)
        assert detect_objects(scan, DB) == [], rng
        explain: list = []
        detect_objects(scan, DB, explain=explain)
        near = [e["evidence"] for e in explain if e["model"] == "pillar"
                and math.hypot(e["pose"].x - 0.8, e["pose"].y - 2.54) < 0.1]
        assert near and all(ev.continued_sides or ev.attached_sides for ev in near)
        # the rule off: the side counts as free and the step is a pillar at about 40 nats
        with mock.patch.object(detection, "_RUN_ON_FREE", False):
            found = detect_objects(scan, DB)
        assert [d.model for d in found] == ["pillar"] and found[0].score > 20, rng


def test_a_wall_crossing_the_line_of_a_free_side_does_not_make_it_run_on():
    # a wall behind crosses the face's line at one place only (the readings on the line
    # spread a few centimetres along it, not the clearance): the side stays free and the
    # pillar is found
    for rng in (0, 1, 2):
        scan = _grazing_wall_scene(rng, long_wall=False)
        ev = score_object(scan, DB["pillar"], _GRAZING_PILLAR)
        assert ev.continued_sides == 0 and ev.free_sides == 2, ev
        found = detect_objects(scan, DB)
        assert [d.model for d in found] == ["pillar"], rng
        assert math.hypot(found[0].pose.x - 0.8, found[0].pose.y - 2.54) < 0.05


@pytest.mark.slow
def test_two_surfaces_crossing_a_free_sides_line_one_after_the_other_do_not_run_on():
    # seed 9, scan 605 (the corridor, every 5th scan: the 122nd): beside a true pillar at 5.6 m
    # the readings within the band of its face's line come from two surfaces crossing that
    # line one after the other (at about 33 and 43 degrees), 0.96 m apart along it; taken as
    # one run they called the side continued (and tracking then removed the same pillar's
    # detection in scan 615). Their offsets drift across the line: not the surface going on
    from unittest import mock

    from mcsmatch import detection

    world = object_world(seed=9)
    scan = simulate_run(seed=9, world=world, n_scans=606).scans[605]
    true = [t for t in visible_objects(world, scan.true_pose, time=scan.timestamp)
            if t["name"] == "pillar" and abs(t["pose"].x - 5.59) < 0.05
            and abs(t["pose"].y - 2.26) < 0.05]
    assert len(true) == 1 and true[0]["beams"] >= 10
    fitted = Pose2D(5.5794, 2.2622, 0.1109)         # the detector's polished pose there
    for T in (true[0]["pose"], fitted):
        ev = score_object(scan, DB["pillar"], T)
        assert ev.continued_sides == 0 and ev.free_sides == 1 and ev.hits >= 9, ev
        with mock.patch.object(detection, "_RUN_ON_PARALLEL", False):
            off = score_object(scan, DB["pillar"], T)
        assert off.continued_sides == 1 and off.free_sides == 0, off


@pytest.mark.slow
def test_a_pillar_stuck_a_beam_short_slides_to_its_face_and_the_bin_cut_from_it_is_dropped():
    # seed 22, scan 90: a pillar seen by one face (13 beams at 3.7 m, one side hidden). Its
    # best candidate was left 2.1 cm along the face with one conflict (19.8 nats; the true pose
    # 23.9): every 1 cm move scores a little less until the edge crosses the next beam, so the
    # polish stopped, and a bin fitted to the same face (23.9) beat it by more than the margin
    # and was claimed. Sliding by up to a beam spacing when a conflict is left reaches it
    from unittest import mock

    from mcsmatch import detection
    from mcsmatch.detection import DetectionParams, _polish
    from mcsmatch.scoring import RangeImage

    world = object_world(seed=22)
    scan = simulate_run(seed=22, world=world, n_scans=91).scans[90]
    image, params = RangeImage(scan), DetectionParams()
    stuck = Pose2D(3.4819, 1.7613, -0.8740)
    ev = score_object(image, DB["pillar"], stuck)
    assert ev.conflicts == 1 and ev.score < 20.5
    T, got = _polish(image, DB["pillar"], stuck, ev, params)
    assert got.conflicts == 0 and got.score > 23.5
    assert math.hypot(T.x - 3.4535, T.y - 1.7923) < 0.02   # the true pose
    with mock.patch.object(detection, "_LONG_SLIDES", False):
        assert _polish(image, DB["pillar"], stuck, ev, params)[1].score < 20.5
        before = detect_objects(scan, DB)
    assert any(d.model == "bin" and d.score > 20 for d in before)
    after = detect_objects(scan, DB)
    assert not any(d.model == "bin" and abs(d.pose.x - 3.40) < 0.2 for d in after)


def test_two_legs_at_the_side_of_the_field_of_view_are_not_half_a_table():
    # two chair legs beside the robot, at the 180-degree scan's edge: a table standing with its
    # other two legs behind the scanner, where no beam looks, explains them without a conflict
    # (the corridor: tables and a chair at 13-17.5 nats on seeds 12, 15, 17, 20 and 22). A
    # candidate reaching outside the field of view is not claimed
    from unittest import mock

    from mcsmatch import detection

    at = Pose2D(-0.26, 1.65, -0.32)
    legs = DB["table"].primitives(at)[1]
    seen = legs[legs[:, 0] > 0.05]                   # the legs inside the field of view
    assert len(seen) == 2
    world = World(walls=np.zeros((0, 2, 2)), circles=seen, circle_labels=("leg",) * 2)
    found = []
    for rng in range(3):
        scan = render_scan(world, Pose2D(), rng=rng)
        assert not any(d.model == "table" for d in detect_objects(scan, DB)), rng
        with mock.patch.object(detection, "_FOV_CUT", False):
            found += [d for d in detect_objects(scan, DB) if d.model == "table"]
    assert found and max(d.score for d in found) > 10   # claimed with the rule off
    # the whole table inside the field of view is still found
    inside = Pose2D(2.0, 1.2, -0.32)
    segs, legs = DB["table"].primitives(inside)
    scan = render_scan(World(walls=segs, circles=legs, circle_labels=("leg",) * 4), Pose2D(),
                       rng=0)
    assert [d.model for d in detect_objects(scan, DB)][:1] == ["table"]


def _plant_behind_chair(rng):
    # a round plant pot (radius 0.2 m) behind a chair: two of the chair's legs cut the pot's
    # arc into three short clusters (seed 2, every 5th scan, scan 41)
    chair = Pose2D(2.95, 1.56, -0.04)
    return _scene([("chair", chair)], [[[3.6, 2.17], [4.5, 2.15]]], rng=rng,
                  extra_circles=[[3.86, 1.63, 0.2]])


def test_a_round_pot_cut_by_chair_legs_is_not_taken_for_a_bin():
    # the round alternative is fitted the way the bin was: to every reading near the bin's
    # pose (the whole arc), polished; fitted to one of the arc's short clusters only, the
    # best circle scores below the bin and a bin is claimed on the pot (with ICP fits only:
    # since stop 21 the least-squares circle fit settles this scene from the short cluster
    # too, a second reason the pot is not a bin)
    from unittest import mock

    from mcsmatch import detection

    pot = (3.86, 1.63)

    def bins_on_pot(found):
        return [d for d in found if d.model == "bin"
                and math.hypot(d.pose.x - pot[0], d.pose.y - pot[1]) < 0.3]

    claimed_before = claimed_icp_only = 0
    original = detection._round_alternative
    cluster_only = mock.patch.object(detection, "_round_alternative",
                                     lambda image, cl, model, params, T=None, memo=None:
                                     original(image, cl, model, params, memo=memo))
    for rng in (0, 1, 2, 3):
        scan = _plant_behind_chair(rng)
        assert bins_on_pot(detect_objects(scan, DB)) == []
        with cluster_only:
            assert bins_on_pot(detect_objects(scan, DB)) == []
        with mock.patch.object(detection, "_ROUND_GEOMETRIC", False):
            claimed_icp_only += len(bins_on_pot(detect_objects(scan, DB)))
            with cluster_only:
                claimed_before += len(bins_on_pot(detect_objects(scan, DB)))
    assert claimed_before >= 1 and claimed_icp_only == 0


def test_a_pillar_seen_face_on_far_away_is_placed_by_the_ends_of_its_face():
    # a free end of a face is the object's corner: anchored candidates on every cluster, not
    # only on one with a hidden end. From the readings' centre, ICP slides a face seen
    # nearly head-on along itself and the pose scores near zero (seed 2, scans 37 and 107)
    from unittest import mock

    from mcsmatch import detection

    for r, bearing, turn in ((5.0, -0.3, 0.2), (5.5, 0.0, 0.2)):
        at = Pose2D(r * math.cos(bearing), r * math.sin(bearing), bearing + turn)
        scan = _scene([("pillar", at)], BACK_WALL, rng=1)
        found = detect_objects(scan, DB)
        assert [d.model for d in found] == ["pillar"], at
        assert math.hypot(found[0].pose.x - at.x, found[0].pose.y - at.y) < 0.03
        assert DB["pillar"].heading_error(found[0].pose.theta, at.theta) < 0.1
        explain: list = []
        with mock.patch.object(detection, "_ANCHOR_ALL", False):
            assert detect_objects(scan, DB, explain=explain) == []
        best = max(e["evidence"].score for e in explain if e["model"] == "pillar")
        assert best < DetectionParams().min_score < found[0].score


@pytest.mark.slow
def test_a_bin_the_scan_contradicts_is_no_rival_to_the_pillar_it_is_cut_from():
    # seed 5's corridor, scan 415 (every 5th scan: scan 83): a pillar at 4.9 m. A bin fitted
    # to most of its faces scores within 3 nats of it, but a side of the bin's silhouette shows
    # the pillar's face going on within the bin's clearance (attached): the scan contradicts
    # the bin, so it is no rival and the pillar is claimed (before: neither, "cannot tell")
    from unittest import mock

    from mcsmatch import detection

    world = object_world(seed=5)
    scan = simulate_run(seed=5, world=world, n_scans=416).scans[415]
    truth = [t for t in visible_objects(world, scan.true_pose, time=scan.timestamp)
             if t["index"] == 10][0]
    assert truth["name"] == "pillar" and truth["beams"] >= 10
    at = truth["pose"]

    def near(found):
        return [d for d in found if math.hypot(d.pose.x - at.x, d.pose.y - at.y) < 0.3]

    explain: list = []
    found = near(detect_objects(scan, DB, explain=explain))
    assert [d.model for d in found] == ["pillar"]
    assert math.hypot(found[0].pose.x - at.x, found[0].pose.y - at.y) < 0.05
    bins = [e for e in explain if e["model"] == "bin"
            and math.hypot(e["pose"].x - at.x, e["pose"].y - at.y) < 0.3]
    assert bins and all(e["evidence"].attached_sides >= 1 for e in bins)
    assert max(e["evidence"].score for e in bins) > found[0].score - 3.0   # a close score
    with mock.patch.object(detection, "_VIABLE_RIVALS", False):
        assert near(detect_objects(scan, DB)) == []


# ------------------------------------------------------- the rules added at stop 17 (obj17)
def _rec(model, T, verdict, score=20.0, attached=0, continued=0):
    from mcsmatch.detection import ObjectScore

    ev = ObjectScore(score, 12, 0, 2, 0, 0, 14, free_sides=1, attached_sides=attached,
                     continued_sides=continued, occluded_sides=0, clear_sides=1)
    return {"model": model, "group": 3, "pose": T, "evidence": ev, "verdict": verdict,
            "support": 1}


def test_tracking_adds_what_a_neighbouring_view_settles_and_nothing_it_contradicts():
    # three views 1 m apart along x of a pillar at world (4, 2): view 0 cannot tell (one side
    # hidden, no corner seen), view 1 reports it, view 2 shows it too
    from mcsmatch.detection import Detection, track_detections
    from mcsmatch.errors import ScanError

    poses = [Pose2D(float(i), 0.0, 0.0) for i in range(3)]
    world_T = Pose2D(4.0, 2.0, 0.3)
    local = [p.inv() @ world_T for p in poses]
    undecided = "one side hidden and no corner seen"
    explains = [[_rec("pillar", local[0], undecided)],
                [_rec("pillar", local[1], "candidate", 25.0)],
                [_rec("pillar", local[2], undecided, 22.0)]]
    dets = [[], [Detection("pillar", local[1], 25.0, explains[1][0]["evidence"], 1)], []]
    out = track_detections(dets, explains, poses, DB, window=2)
    assert [[d.model for d in ds] for ds in out] == [["pillar"], ["pillar"], ["pillar"]]
    assert out[0][0].score == 20.0                      # its own view's score
    # no view reports it: nothing added
    out = track_detections([[], [], []], explains, poses, DB, window=2)
    assert out == [[], [], []]
    # out of the window: nothing added to view 0 from a report two views away
    assert track_detections([[], [], dets[1]], [explains[0], [], explains[1]],
                            [poses[0], poses[1], poses[1]], DB, window=1)[0] == []
    # a view that shows a surface going on past its outline rules it out (the object stays)
    contra = [explains[0], explains[1], [_rec("pillar", local[2], undecided, attached=1)]]
    assert track_detections(dets, contra, poses, DB, window=2)[0] == []
    # a bin the views do not contradict, summed over the views within the margin: not settled
    tied = [explains[0] + [_rec("bin", local[0], "within the margin of a rival", 19.0)],
            explains[1] + [_rec("bin", local[1], "does not stand free", 24.0)],
            explains[2] + [_rec("bin", local[2], "within the margin of a rival", 21.5)]]
    assert track_detections(dets, tied, poses, DB, window=2)[0] == []
    # ...unless one view contradicts the bin: then it is no rival
    tied[2][1] = _rec("bin", local[2], "does not stand free", 21.5, continued=1)
    assert [d.model for d in track_detections(dets, tied, poses, DB, window=2)[0]] == ["pillar"]
    # a record dropped for a "no" (attached side) is never added
    no = [[_rec("pillar", local[0], "does not stand free", attached=1)], *explains[1:]]
    assert track_detections(dets, no, poses, DB, window=2)[0] == []
    with pytest.raises(ScanError):
        track_detections(dets, explains[:2], poses, DB)


# ------------------------------------------------------- the rules added at stop 18 (obj18)
def _views(at_world, present, *, odometry_error=None):
    """Three scans 1 m apart along x (sensor poses by "odometry": the true ones, the last two
    times ``odometry_error``) of a far wall, with a pillar at ``at_world`` in the scans whose
    ``present`` flag is set (a thing that is there in one view and gone in the next: a person
    taken for a pillar)."""
    truth = [Pose2D(float(i), 0.0, 0.0) for i in range(3)]
    wall = np.array([[[8.0, -6.0], [8.0, 6.0]]])
    scans = []
    for i, T in enumerate(truth):
        segs = [wall] + ([DB["pillar"].primitives(at_world)[0]] if present[i] else [])
        world = World(walls=np.concatenate(segs), circles=np.zeros((0, 3)), circle_labels=())
        scans.append(render_scan(world, T, rng=i))
    odometry_error = Pose2D() if odometry_error is None else odometry_error
    odo = [truth[0]] + [T @ odometry_error for T in truth[1:]]
    return scans, odo


def test_tracking_removes_a_detection_whose_place_a_neighbouring_view_sees_free():
    from unittest import mock

    from mcsmatch import detection
    from mcsmatch.detection import track_detections

    at = Pose2D(4.0, 1.5, 1.0)
    scans, poses = _views(at, (False, True, False))      # there in the middle view only
    dets, explains = [], []
    for s in scans:
        ex: list = []
        dets.append(detect_objects(s, DB, min_score=-math.inf, explain=ex))
        explains.append(ex)
    assert [d.model for d in dets[1] if d.score >= 8] == ["pillar"]
    removed: list = []
    out = track_detections(dets, explains, poses, DB, window=2, scans=scans, removed=removed)
    assert not [d for d in out[1] if d.model == "pillar"]
    assert [(k, r) for k, d, r, j in removed if d.model == "pillar"] == [(1, "free")]
    with mock.patch.object(detection, "_REMOVE_FREE", False):         # the rule off
        out = track_detections(dets, explains, poses, DB, window=2, scans=scans)
    assert [d.model for d in out[1] if d.score >= 8] == ["pillar"]
    # a pillar that stays is kept, though odometry is 3 cm and 0.015 rad off in the other
    # views (at 3.5 m the carried pillar is 6 cm beside the true one: ICP and the polish put
    # it back before the view is judged)
    scans, poses = _views(at, (True, True, True), odometry_error=Pose2D(0.03, -0.02, 0.015))
    dets = [detect_objects(s, DB, min_score=-math.inf) for s in scans]
    removed = []
    out = track_detections(dets, [[], [], []], poses, DB, window=2, scans=scans,
                           removed=removed)
    assert removed == []
    assert all([d.model for d in o if d.score >= 8] == ["pillar"] for o in out)
    with pytest.raises(ScanError, match="scans"):
        track_detections(dets, [[], [], []], poses, DB, scans=scans[:2])


def test_tracking_removes_a_detection_a_neighbouring_view_shows_a_side_of_going_on():
    from unittest import mock

    from mcsmatch import detection
    from mcsmatch.detection import Detection, track_detections

    poses = [Pose2D(float(i), 0.0, 0.0) for i in range(3)]
    world_T = Pose2D(4.0, 2.0, 0.3)
    local = [p.inv() @ world_T for p in poses]
    explains = [[_rec("pillar", local[0], "candidate", 25.0)], [],
                [_rec("pillar", local[2], "does not stand free", 22.0, attached=1)]]
    dets = [[Detection("pillar", local[0], 25.0, explains[0][0]["evidence"], 1)], [], []]
    scans = [render_scan(World(walls=np.zeros((0, 2, 2)), circles=np.zeros((0, 3)),
                               circle_labels=()), p, rng=0) for p in poses]
    with mock.patch.object(detection, "_REMOVE_FREE", False):   # the empty scans see it free
        removed: list = []
        out = track_detections(dets, explains, poses, DB, window=2, scans=scans,
                               removed=removed)
        assert out[0] == [] and [(k, r, j) for k, _, r, j in removed] == [(0, "sides", 2)]
        # beyond the window, or the rule off: kept
        assert [d.model for d in track_detections(dets, explains, poses, DB, window=1,
                                                  scans=scans)[0]] == ["pillar"]
        with mock.patch.object(detection, "_REMOVE_SIDES", False):
            assert [d.model for d in track_detections(dets, explains, poses, DB, window=2,
                                                      scans=scans)[0]] == ["pillar"]


@pytest.mark.slow
def test_tracking_settles_a_pillar_one_view_cannot_on_the_corridor():
    # seed 5's corridor, scans 50-80 every 5th (the CLI's --every 5 views, 1 m apart): the
    # pillar (object 10) at scans 60 and 70 is not claimed in its own scan (at 60 one side
    # hidden and no corner seen; at 70 a bin within the margin), while scan 65 reports it;
    # tracking over two views either side adds both, with their own scores, and no false
    # positive at the default threshold
    from mcsmatch.errors import ScanError

    world = object_world(seed=5)
    scans = simulate_run(seed=5, world=world, n_scans=81).scans[50:81:5]
    with pytest.raises(ScanError, match="track_window"):
        evaluate_detection(scans, world, track_window=-1)
    ev = evaluate_detection(scans, world, track_window=2)
    rows = {(t["scan"], t["object"]): t for t in ev.truth}
    tracked = {(t["scan"], t["object"]): t for t in ev.tracked.truth}
    for k in (2, 4):                                     # scans 60 and 70
        assert rows[(k, 10)]["model"] == "pillar" and rows[(k, 10)]["score"] is None
        assert tracked[(k, 10)]["score"] >= DetectionParams().min_score
    assert rows[(3, 10)]["score"] is not None            # scan 65 reports it
    s, t = ev.summary(), ev.tracked.summary()
    assert t["detected"] > s["detected"] and t["false_positives"] == 0
    assert t["objects"] == s["objects"]


def _corridor_false_positive_removed(seed, first, k, model, rule):
    """Seed ``seed``'s corridor, scans ``first``-``first + 20`` every 5th: the per-scan false
    positive of ``model`` in the ``k``-th is removed by tracking by ``rule``, and kept with
    that rule off; no true detection is removed."""
    from unittest import mock

    from mcsmatch import detection

    world = object_world(seed=seed)
    scans = simulate_run(seed=seed, world=world, n_scans=first + 21).scans[first:first + 21:5]
    recorded: list = []
    real = detection.detect_objects

    def record(*a, **kw):
        recorded.append((real(*a, **kw), list(kw["explain"])))
        return recorded[-1][0]

    def replay(*a, explain, **kw):
        dets, ex = recorded.pop(0)
        explain.extend(ex)
        return dets

    with mock.patch.object(detection, "detect_objects", record):
        ev = evaluate_detection(scans, world, track_window=2)
    fps = [d for d in ev.detections if d["outcome"] == "fp" and d["score"] >= 8]
    assert [(d["scan"], d["model"]) for d in fps] == [(k, model)]
    assert [(r["scan"], r["model"], r["rule"], r["outcome"]) for r in ev.tracked.removed] == [
        (k, model, rule, "fp")]
    assert ev.tracked.summary()["false_positives"] == 0
    assert ev.tracked.summary()["detected"] >= ev.summary()["detected"]
    switch = {"free": "_REMOVE_FREE", "sides": "_REMOVE_SIDES"}[rule]
    with mock.patch.object(detection, switch, False), \
            mock.patch.object(detection, "detect_objects", replay):   # the same scans' results
        off = evaluate_detection(scans, world, track_window=2)
    assert off.tracked.removed == [] and off.tracked.summary()["false_positives"] == 1


@pytest.mark.slow
def test_tracking_removes_seed_15s_table_whose_place_the_view_before_sees_free():
    # scan 195: a table at 17.5 nats on two legs of other things (the run's highest false
    # positive, every 5th scan); scan 185 sees through where its other legs would stand.
    # Since stop 19 the per-scan detector no longer claims it (its other legs stand outside
    # the field of view, _cut_by_fov; tested above): the tracking rule is tested with that
    # per-scan rule off, on the false positive it was made against
    from unittest import mock

    from mcsmatch import detection

    with mock.patch.object(detection, "_FOV_CUT", False):
        _corridor_false_positive_removed(15, 180, 3, "table", "free")
    world = object_world(seed=15)
    scan = simulate_run(seed=15, world=world, n_scans=196).scans[195]
    assert not any(d.model == "table" and abs(d.pose.x + 0.26) < 0.2
                   for d in detect_objects(scan, DB))


@pytest.mark.slow
def test_tracking_removes_seed_17s_bin_whose_side_the_next_view_sees_going_on():
    # scan 90: a bin at 18.3 nats half hidden (the run's highest false positive, every 5th
    # scan); from scan 95 a surface goes on past its outline at its best fitted pose. Since
    # stop 21 the per-scan detector no longer claims it (a round thing fits it within the
    # margin, _fit_circle_centre; tested below): the tracking rule is tested with that
    # per-scan rule off, on the false positive it was made against
    from unittest import mock

    from mcsmatch import detection

    with mock.patch.object(detection, "_ROUND_GEOMETRIC", False):
        _corridor_false_positive_removed(17, 80, 2, "bin", "sides")


# ----------------------------------------------------------- the rules added at stop 20 (obj20)
@pytest.mark.slow
def test_a_wall_crossing_a_hidden_sides_line_past_the_shadow_does_not_make_it_continue():
    # seed 26, scan 140 (held out at stop 19, the run's one false positive): a true bin at
    # 2.5 m seen across its corner, one side hidden by a nearer thing's 17-beam shadow; past
    # the shadow a wall crosses the line of the bin's face at about 45 degrees: three readings
    # within the band over 3.4 cm, the next ones drifting across it. Taken for the face going
    # on, the side was "continued", the bin (36.2 nats) dropped and a pillar fitted over it
    # (31.7) claimed. The readings must run along the line over the clearance
    from unittest import mock

    from mcsmatch import detection

    world = object_world(seed=26)
    scan = simulate_run(seed=26, world=world, n_scans=141).scans[140]
    (true,) = [t for t in visible_objects(world, scan.true_pose, time=scan.timestamp)
               if t["name"] == "bin" and t["beams"] >= 10
               and math.hypot(t["pose"].x - 1.454, t["pose"].y - 2.106) < 0.05]
    ev = score_object(scan, DB["bin"], true["pose"])
    assert ev.continued_sides == 0 and ev.occluded_sides == 1 and ev.score > 30, ev
    found = [d for d in detect_objects(scan, DB)
             if math.hypot(d.pose.x - 1.454, d.pose.y - 2.106) < 0.3]
    assert [d.model for d in found] == ["bin"], found
    assert DB["bin"].heading_error(found[0].pose.theta, true["pose"].theta) < 0.05
    with mock.patch.object(detection, "_CONTINUE_RUN", False):
        off = score_object(scan, DB["bin"], true["pose"])
        before = [d for d in detect_objects(scan, DB)
                  if math.hypot(d.pose.x - 1.454, d.pose.y - 2.106) < 0.3]
    assert off.continued_sides == 1, off
    assert [d.model for d in before] == ["pillar"] and before[0].score > 30


def test_a_far_pillar_left_a_few_centiradians_off_turns_until_its_corner_leaves_the_beam():
    # a pillar seen face-on at 4.7 m fixes its heading poorly (ICP on one face); 0.05 rad off,
    # its far corner overhangs a beam that saw past it (a conflict), and every 10 mrad turn
    # back scores less until the corner leaves that beam: the polish's 1-step turns stall
    # there (seed 28 scan 225: a pillar left at 17.3 nats with a conflict, its true pose 20.6,
    # so a bin fitted to its face was claimed at 21.7). Turns up to a beam spacing at the
    # object's range free it
    from unittest import mock

    from mcsmatch import detection
    from mcsmatch.detection import _polish
    from mcsmatch.scoring import as_range_image

    at = Pose2D(4.2, 2.1, 0.3)
    segs, _ = DB["pillar"].primitives(at)
    world = World(walls=segs, circles=np.zeros((0, 3)), circle_labels=())
    stuck = 0
    for rng in range(6):
        image = as_range_image(render_scan(world, Pose2D(), rng=rng))
        start = at @ Pose2D(0.0, 0.0, -0.05)
        ev = score_object(image, DB["pillar"], start)
        assert ev.conflicts >= 1
        T, got = _polish(image, DB["pillar"], start, ev, DetectionParams())
        assert got.conflicts == 0 and abs(T.theta - at.theta) <= 0.02, (rng, got)
        with mock.patch.object(detection, "_LONG_TURNS", False):
            _, off = _polish(image, DB["pillar"], start, ev, DetectionParams())
        stuck += off.conflicts >= 1
    assert stuck >= 2


@pytest.mark.slow
def test_seed_28s_bin_on_a_far_pillars_face_is_not_claimed_once_the_pillar_turns_free():
    # seed 28, scan 225 (held out at stop 19): a bin at 21.7 nats on a true pillar seen
    # face-on at 4.7 m, the run's highest false positive; the pillar's own candidate was
    # left 0.05 rad off with a conflict (17.3). Polished with the long turns it scores 18.9,
    # within the 3-nat margin of the bin: neither is claimed (one face cannot tell them)
    from unittest import mock

    from mcsmatch import detection

    world = object_world(seed=28)
    scan = simulate_run(seed=28, world=world, n_scans=226).scans[225]

    def bins(found):
        return [d for d in found if d.model == "bin" and abs(d.pose.x - 4.12) < 0.2
                and abs(d.pose.y - 2.04) < 0.2]

    assert bins(detect_objects(scan, DB)) == []
    with mock.patch.object(detection, "_LONG_TURNS", False):
        assert [d.score > 20 for d in bins(detect_objects(scan, DB))] == [True]


def test_the_truth_counts_an_object_with_a_leg_behind_the_scanner_as_cut_by_the_view():
    # a table beside the robot at the 180-degree scan's edge: its first and last beams pass
    # between its legs, so by the end beams (stops 16-19) it was "in view", though one leg
    # stands behind the scanner, where no beam looks. By its outline it is cut, as the
    # detector's own field-of-view rule says of a candidate there
    from mcsmatch.simulator import PlacedObject

    at = Pose2D(0.4, 1.9, 0.7)
    segs, legs = DB["table"].primitives(at)
    assert np.sum(legs[:, 0] < 0) == 1                  # one leg behind the scanner's line
    world = World(walls=segs, circles=legs, circle_labels=("leg",) * 4,
                  objects=(PlacedObject("table", at, circle_indices=np.arange(4)),))
    (truth,) = visible_objects(world, Pose2D())
    assert truth["beams"] >= 10 and not truth["at_fov_edge"] and truth["outside_fov"], truth
    scan = render_scan(world, Pose2D(), rng=0).with_poses(true_pose=Pose2D())
    assert len(evaluate_detection([scan], world, in_view="end_beams").truth) == 1
    assert evaluate_detection([scan], world).truth == []
    with pytest.raises(ScanError, match="in_view"):
        evaluate_detection([scan], world, in_view="beams")
    # the same table well inside the view is in view both ways
    inside = Pose2D(2.5, 0.5, 0.1)
    segs, legs = DB["table"].primitives(inside)
    world = World(walls=segs, circles=legs, circle_labels=("leg",) * 4,
                  objects=(PlacedObject("table", inside, circle_indices=np.arange(4)),))
    (truth,) = visible_objects(world, Pose2D())
    assert truth["beams"] >= 10 and not truth["outside_fov"]
    # a 360-degree laser cuts nothing
    (full,) = visible_objects(world, Pose2D(), LaserModel(fov=2 * math.pi))
    assert not full["outside_fov"]


# ----------------------------------------------------------- the rules added at stop 21 (obj21)
def test_the_geometric_circle_fit_recovers_a_short_arcs_centre_where_icp_creeps():
    # a 0.2 m circle seen over 9 beams (a fifth of its width) at 2.9 m, ICP started 6 cm off
    # along the arc: point-to-outline ICP moves by the mean residual and creeps along the
    # barely constrained tangent, stopping 2 cm short; the least-squares fit of the centre
    # on the geometric distance does not
    from mcsmatch import detection

    centre = np.array([2.40, 1.59])
    a = math.atan2(centre[1], centre[0]) + np.linspace(-0.035, 0.035, 9)
    b = np.column_stack([np.cos(a), np.sin(a)])
    proj = b @ centre
    near_side = proj - np.sqrt(proj ** 2 - (centre @ centre - 0.04))
    circle = ObjectModel("round", circles=[[0.0, 0.0, 0.2]], symmetry=0, clearance=0.2)
    for noise in (0.0, 0.01):
        r = near_side + np.random.default_rng(3).normal(0, noise, a.size)
        pts = b * r[:, None]
        m = pts.mean(axis=0)
        out = m / np.hypot(*m)
        start = m + 0.2 * out + 0.06 * np.array([-out[1], out[0]])
        T_icp = refine_pose(circle, Pose2D(float(start[0]), float(start[1]), 0.0), pts)
        T_fit = detection._fit_circle_centre(pts, 0.2, T_icp)

        def sq(c, pts=pts):
            return float(np.sum((np.hypot(*(pts - c).T) - 0.2) ** 2))

        if noise == 0:
            assert math.hypot(T_icp.x - centre[0], T_icp.y - centre[1]) > 0.015
            assert math.hypot(T_fit.x - centre[0], T_fit.y - centre[1]) < 1e-6
        # the fit is the least-squares optimum: no worse than the true centre, nor than
        # where ICP stopped
        assert sq([T_fit.x, T_fit.y]) <= sq(centre) + 1e-12
        assert sq([T_fit.x, T_fit.y]) < sq([T_icp.x, T_icp.y])
    # too few readings near the circle, or a centre on the sensor's side: no fit
    assert detection._fit_circle_centre(pts[:2], 0.2, T_icp) is None
    assert detection._fit_circle_centre(pts, 0.2, Pose2D(50.0, 0.0, 0.0)) is None
    flipped = Pose2D(*(m - 0.2 * out), 0.0)          # the circle on the sensor's side
    assert detection._fit_circle_centre(pts, 0.2, flipped) is None


@pytest.mark.slow
def test_seed_17s_bin_on_a_round_thing_half_hidden_by_a_person_is_not_claimed():
    # seed 17 scan 90 (the run's highest per-scan false positive at stop 20, every 5th scan):
    # a bin at 18.3 nats fitted to nine readings of a 0.2 m round object a person hides half
    # of. The true circle scores 16.9 there, but the round alternative stopped at 14.5 (ICP
    # 2.5 cm off along the arc): a 3.8-nat "margin" over a round thing the scan cannot tell
    # from it. Fitted by least squares, the circle scores 16.8 and the bin is not claimed
    from unittest import mock

    from mcsmatch import detection

    world = object_world(seed=17)
    scan = simulate_run(seed=17, world=world, n_scans=91).scans[90]

    def bins_there(found):
        return [d for d in found if d.model == "bin" and d.score >= 8
                and math.hypot(d.pose.x - 2.38, d.pose.y - 1.61) < 0.2]

    assert bins_there(detect_objects(scan, DB)) == []
    with mock.patch.object(detection, "_ROUND_GEOMETRIC", False):
        before = bins_there(detect_objects(scan, DB))
    assert len(before) == 1 and before[0].score > 18, before


def test_walk_line_is_one_walk_for_both_face_rules():
    # the readings from a beam outwards along a face's line: those within the band, and the
    # beam that ended the walk (None: the field of view); with parallel, a drift across the
    # line ends it too
    from mcsmatch import detection
    from mcsmatch.scan import Scan
    from mcsmatch.scoring import RangeImage

    angles = np.linspace(-0.2, 0.2, 41)
    # a wall 3 cm before the line x = 3 (along y), then from beam 30 the readings drift
    # across the line by 2.5 cm a beam
    x = np.full(41, 2.97)
    x[30:] = 2.97 + 0.025 * np.arange(1, 12)
    ranges = x / np.cos(angles)
    image = RangeImage(Scan(ranges=ranges, angles=angles))
    line = (np.array([3.0, 0.0]), np.array([0.0, 1.0]), np.array([1.0, 0.0]))
    band = 0.055
    along, stop = detection._walk_line(image, line, 20, 1, band, parallel=False)
    assert stop == 33 and len(along) == 13            # beam 33 is 7 cm off the line
    along, stop = detection._walk_line(image, line, 20, 1, band, parallel=True)
    assert stop == 32 and len(along) == 12            # the offsets spread 7.5 cm at beam 32
    along, stop = detection._walk_line(image, line, 20, -1, band, parallel=True)
    assert stop is None and len(along) == 21          # to the field of view's end
    assert along == sorted(along, reverse=True)       # walking down the line
    along, stop = detection._walk_line(image, line, 20, 1, band, parallel=True,
                                       max_readings=3)
    assert stop is None and len(along) == 3


def test_detect_scans_gives_the_same_detections_on_two_workers_as_in_process():
    from mcsmatch.detection import detect_scans
    from mcsmatch.parallel import Runner

    world = object_world(seed=3)
    scans = simulate_run(seed=3, world=world, n_scans=200).scans[::40]
    calls: list = []
    serial, ex1 = detect_scans(scans, DB, explain=True, progress=lambda d, n: calls.append(d))
    assert calls == [1, 2, 3, 4, 5] and len(serial) == len(ex1) == 5
    assert sum(len(d) for d in serial) > 0 and all(ex1)
    with Runner(jobs=2) as runner:
        calls.clear()
        par, ex2 = detect_scans(scans, DB, explain=True, runner=runner, chunk_size=2,
                                progress=lambda d, n: calls.append(d))
    assert calls[-1] == 5
    assert [[d.to_dict() for d in s] for s in par] == [[d.to_dict() for d in s] for s in serial]
    assert [[r["verdict"] for r in e] for e in ex2] == [[r["verdict"] for r in e] for e in ex1]
    with pytest.raises(ScanError, match="chunk_size"):
        detect_scans(scans, DB, chunk_size=0)



# ------------------------------------------------------------------------------ the memo (stop 22)
def _canon(dets, explain):
    return ([(d.model, d.pose.as_xytheta(), d.score, d.evidence, d.support) for d in dets],
            [(r["model"], r["group"], r["pose"].as_xytheta(), r["evidence"], r["verdict"],
              r["support"]) for r in explain])


def test_the_memo_changes_no_detection_and_no_explain_record_and_saves_scores(monkeypatch):
    from mcsmatch import detection

    # a corridor scan with objects in view: every model, polish and round alternatives run
    world = object_world(seed=0)
    scans = simulate_run(seed=0, world=world, n_scans=300).scans[175::125]
    calls = {"n": 0}
    real = detection.score_object

    def counted(*args, **kwargs):
        calls["n"] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(detection, "score_object", counted)
    with_memo, n_memo = [], 0
    for s in scans:
        ex: list = []
        with_memo.append(_canon(detect_objects(s, DB, min_score=-math.inf, explain=ex), ex))
    n_memo, calls["n"] = calls["n"], 0

    class NoMemo(detection._Memo):
        # the same interface, computing every call again
        def score(self, model, T):
            return detection.score_object(self.image, model, T, self.params)

        def refine(self, model, T0, points):
            return detection.refine_pose(model, T0, points, self.params)

    monkeypatch.setattr(detection, "_Memo", NoMemo)
    without = []
    for s in scans:
        ex = []
        without.append(_canon(detect_objects(s, DB, min_score=-math.inf, explain=ex), ex))
    assert with_memo == without                      # every float, every verdict
    assert sum(len(d) for d, _ in with_memo) >= 2     # something was detected
    # exact repeats are common (cancelling polish moves, the same circles for two models)
    assert n_memo < 0.95 * calls["n"]


def test_the_memo_keys_a_model_by_its_shape_and_a_pose_by_its_numbers():
    from mcsmatch.detection import _Memo
    from mcsmatch.scoring import RangeImage

    at = Pose2D(3.0, 0.5, 0.3)
    image = RangeImage(_scene([("pillar", at)], walls=BACK_WALL))
    memo = _Memo(image, DetectionParams())
    a = memo.score(DB["pillar"], at)
    assert a == score_object(image, DB["pillar"], at)
    # the same numbers: looked up (the very object); another pose: scored
    assert memo.score(DB["pillar"], Pose2D(3.0, 0.5, 0.3)) is a
    assert memo.score(DB["pillar"], Pose2D(3.0, 0.5, 0.31)) is not a
    # a circle model built again with the same radius shares its entries; another radius not
    round_a = ObjectModel("round", circles=[[0.0, 0.0, 0.1]], symmetry=0)
    round_b = ObjectModel("round", circles=[[0.0, 0.0, 0.1]], symmetry=0)
    round_c = ObjectModel("round", circles=[[0.0, 0.0, 0.15]], symmetry=0)
    e = memo.score(round_a, at)
    assert memo.score(round_b, at) is e and memo.score(round_c, at) is not e
    pts = image.points[:20]
    T = memo.refine(DB["pillar"], at, pts)
    assert T == refine_pose(DB["pillar"], at, pts) and memo.refine(DB["pillar"], at,
                                                                     pts.copy()) is T


def test_closest_points_are_the_nearest_on_the_outline_for_every_kind_of_model():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-1.0, 1.0, size=(300, 2))
    box = ObjectModel("box", polygons=[[[-0.2, -0.1], [0.2, -0.1], [0.2, 0.1], [-0.2, 0.1]]],
                      symmetry=2)
    disc = ObjectModel("disc", circles=[[0.1, 0.0, 0.15]], symmetry=0)
    both = ObjectModel("both", circles=[[0.5, 0.0, 0.05], [-0.5, 0.0, 0.05]],
                       polygons=[[[-0.3, -0.3], [0.3, -0.3], [0.0, 0.3]]])
    for model in (box, disc, both, DB["chair"], DB["pillar"]):
        cp, d = model.closest_points(pts)
        assert cp.shape == pts.shape and d.shape == (pts.shape[0],)
        np.testing.assert_allclose(np.hypot(*(pts - cp).T), d, atol=1e-12)
        # no point of a dense sampling of the outline is nearer than the one returned
        outline = model.outline(0.002)
        dense = np.min(np.hypot(*(pts[:, None, :] - outline[None, :, :]).transpose(2, 0, 1)),
                       axis=1)
        assert np.all(d <= dense + 1e-12) and np.all(dense - d < 0.002)
    # the sides' fast path (a polygon model) keeps the general path's answer for a bad point
    cp, d = box.closest_points([[np.nan, 0.0], [0.3, 0.0]])
    assert d[0] == np.inf and cp[0].tolist() == [0.0, 0.0]
    assert d[1] == pytest.approx(0.1) and cp[1].tolist() == pytest.approx([0.2, 0.0])
    # a point at a circle's centre takes the circle's point along +x
    cp, d = disc.closest_points([[0.1, 0.0]])
    assert cp[0].tolist() == pytest.approx([0.25, 0.0]) and d[0] == pytest.approx(0.15)
