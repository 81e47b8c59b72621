"""Oriented features (issue 11): corners, segments with real ends, edges with normals."""

import math

import numpy as np
import pytest

from mcsmatch.errors import ScanError
from mcsmatch.extraction import extract_features
from mcsmatch.features import FeatureSet, OrientedFeatures, OrientedKind
from mcsmatch.geometry import Pose2D, wrap_angle
from mcsmatch.oriented import OrientedParams, refit_frames
from mcsmatch.simulator import LaserModel, World, render_scan

NO_CIRCLES = {"circles": np.zeros((0, 3)), "circle_labels": ()}


def _room_corner_world() -> World:
    # a room corner at (6, 2) whose walls run out of an 8 m laser's range, and a free-standing
    # 2 m wall (a segment with two real ends) at x = 4, y in [-3, -1]
    return World(walls=[[[6.0, 2.0], [6.0, -40.0]], [[6.0, 2.0], [-40.0, 2.0]]], **NO_CIRCLES)


def _features(world, pose, seed=0, **laser):
    scan = render_scan(world, pose, LaserModel(**{"max_range": 8.0, **laser}), rng=seed)
    return extract_features(scan, oriented=True)


def test_oriented_is_optional_and_leaves_points_and_lines_unchanged():
    from mcsmatch.simulator import simulate_run

    for scan in simulate_run(seed=2, n_scans=30).scans[::3]:
        plain, rich = extract_features(scan), extract_features(scan, oriented=True)
        assert plain.oriented is None and isinstance(rich.oriented, OrientedFeatures)
        np.testing.assert_array_equal(plain.points, rich.points)
        np.testing.assert_array_equal(plain.line_endpoints, rich.line_endpoints)
        assert rich.oriented.scan_points.shape[0] == int(scan.valid_mask.sum())


def test_room_corner_frame_angle_and_invariance():
    w = _room_corner_world()
    A, B = Pose2D(0.0, 0.0, 0.1), Pose2D(0.8, -0.5, -0.25)
    fa, fb = _features(w, A, 1), _features(w, B, 2)
    for f, T_world_sensor in ((fa, A), (fb, B)):
        o = f.oriented
        corners = np.flatnonzero(o.kinds == OrientedKind.CORNER)
        assert corners.size == 1
        i = int(corners[0])
        # the corner is at the true wall corner, its heading points into the room (-x, -y)
        x, y, th = o.frames[i]
        world = T_world_sensor.apply([[x, y]])[0]
        assert np.hypot(*(world - [6.0, 2.0])) < 0.03
        heading = wrap_angle(th + T_world_sensor.theta)
        assert abs(wrap_angle(heading - math.atan2(-1.0, -1.0))) < 0.02
        assert abs(o.descriptors[i, 0] - math.pi / 2) < 0.02  # concave, right-angled
        assert np.all(np.linalg.eigvalsh(o.covariances[i]) > 0)
        assert o.support_of(i).shape[0] > 50
        assert set(np.unique(o.support_line[o.support_offsets[i]:o.support_offsets[i + 1]])) \
            == {0, 1}
    # one correspondence gives the relative pose
    T = fa.oriented.frame(0) @ fb.oriented.frame(0).inv()
    truth = B.relative_to(A)
    assert T.isclose(truth, atol=0.03, atol_theta=0.01)


def test_convex_corner_segment_and_edges():
    # a box (a pillar, 1 x 1 m) in front of a far wall: two of its faces seen, a convex corner
    box = [[[3.0, 0.0], [4.0, 0.0]], [[4.0, 0.0], [4.0, 1.0]], [[4.0, 1.0], [3.0, 1.0]],
           [[3.0, 1.0], [3.0, 0.0]]]
    wall = [[[9.0, -6.0], [9.0, 6.0]]]
    w = World(walls=box + wall, **NO_CIRCLES)
    f = _features(w, Pose2D(0.0, -2.0, 0.0), 3, max_range=30.0)
    o = f.oriented
    corners = np.flatnonzero(o.kinds == OrientedKind.CORNER)
    assert corners.size >= 1
    x, y, th = o.frames[corners[0]]
    assert np.hypot(x - 3.0, y - 2.0) < 0.05  # the box corner nearest the sensor, (3, 0)
    assert abs(o.descriptors[corners[0], 0] - 1.5 * math.pi) < 0.03  # convex: 270 deg free
    assert abs(wrap_angle(th - math.atan2(-1.0, -1.0))) < 0.03
    # the box's two visible faces end at occluding edges: edges with normals, handedness +-1
    edges = np.flatnonzero(o.kinds == OrientedKind.EDGE)
    assert edges.size >= 2 and set(o.descriptors[edges, 0]) <= {-1.0, 1.0}
    assert len(set(o.descriptors[edges, 0])) == 2  # one left end, one right end
    # each face runs from the corner to an occluding edge: two real ends, a SEGMENT each
    segs = np.flatnonzero(o.kinds == OrientedKind.SEGMENT)
    assert segs.size >= 2
    assert np.all(np.abs(o.descriptors[segs[:2], 0] - 1.0) < 0.1)


def test_occluded_end_is_not_a_segment():
    # a wall whose right end is hidden behind a nearer pole-like box: not a SEGMENT
    w = World(walls=[[[5.0, -1.0], [5.0, 1.5]], [[2.0, -0.6], [2.0, -0.2]]], **NO_CIRCLES)
    f = _features(w, Pose2D(), 4, max_range=30.0)
    o = f.oriented
    long_segs = [i for i in np.flatnonzero(o.kinds == OrientedKind.SEGMENT)
                 if o.descriptors[i, 0] > 1.0]
    assert long_segs == []


def test_transformed_keeps_relative_geometry():
    f = _features(_room_corner_world(), Pose2D(0.3, 0.2, 0.4), 5)
    T = Pose2D(2.0, -1.0, 1.2)
    g = f.transformed(T).oriented
    o = f.oriented
    for i in range(len(o)):
        assert g.frame(i).isclose(T @ o.frame(i), atol=1e-9, atol_theta=1e-9)
    np.testing.assert_allclose(g.descriptors, o.descriptors)
    np.testing.assert_allclose(np.linalg.eigvalsh(g.covariances), np.linalg.eigvalsh(o.covariances),
                               atol=1e-12)
    assert f.subset([], []).oriented is None


def test_refit_frames_from_all_support_is_the_frame():
    f = _features(_room_corner_world(), Pose2D(), 6)
    o = f.oriented
    i = int(np.flatnonzero(o.kinds == OrientedKind.CORNER)[0])
    sup = o.support_of(i)
    lines = o.support_line[o.support_offsets[i]:o.support_offsets[i + 1]]
    frames = refit_frames(OrientedKind.CORNER, sup, lines, o.frames[i],
                          np.arange(sup.shape[0])[None, :])
    np.testing.assert_allclose(frames[0, :2], o.frames[i, :2], atol=0.01)
    assert abs(wrap_angle(frames[0, 2] - o.frames[i, 2])) < 0.005


def test_bad_input_is_a_clear_error():
    with pytest.raises(ScanError, match="OrientedFeatures"):
        FeatureSet.from_points([[1.0, 2.0]]).with_oriented("corner")
    with pytest.raises(ScanError, match="corner_min_angle"):
        OrientedParams(corner_min_angle=2.0)
    bad = OrientedFeatures.empty()
    with pytest.raises(ScanError, match="support_offsets"):
        OrientedFeatures(bad.kinds, bad.frames, bad.covariances, bad.descriptors,
                         np.array([1]), bad.support, bad.support_line, bad.scan_points)


def test_empty_and_clutter_scans_have_no_oriented_feature():
    from mcsmatch.scan import Scan

    empty = extract_features(Scan.from_fov(np.full(181, np.inf)), oriented=True)
    assert empty.oriented is not None and len(empty.oriented) == 0
    poles = World(walls=np.zeros((0, 2, 2)), circles=[[3.0, 0.0, 0.1], [4.0, 2.0, 0.1]],
                  circle_labels=("pole", "pole"))
    f = _features(poles, Pose2D(), 7)
    assert f.n_points == 2 and len(f.oriented) == 0


@pytest.mark.slow
def test_intel_oriented_feature_counts(intel_path):
    from mcsmatch.io.carmen import read_carmen

    scans = read_carmen(intel_path).scans[::10]
    counts = np.array([np.bincount(extract_features(s, oriented=True).oriented.kinds,
                                   minlength=3) for s in scans])
    mean = counts.mean(axis=0)
    # measured: 0.53 corners, 0.73 segments, 2.5 edges per scan (Intel is cluttered)
    assert 0.3 < mean[0] < 0.8 and 0.5 < mean[1] < 1.0 and 2.0 < mean[2] < 3.0
