"""Corridor simulator tests: exact ray casting, noise, determinism, odometry, people, truth."""

from __future__ import annotations

import doctest
import math

import numpy as np
import pytest

import mcsmatch.simulator as sim
from mcsmatch.errors import ScanError
from mcsmatch.geometry import Pose2D, wrap_angle
from mcsmatch.scan import Scan
from mcsmatch.simulator import (
    HIT_CIRCLE,
    HIT_NONE,
    HIT_PERSON,
    HIT_WALL,
    LaserModel,
    OdometryModel,
    Person,
    World,
    corridor_world,
    raycast,
    render_scan,
    simulate_run,
    trace_rays,
    visible_landmarks,
)


def _world(walls=(), circles=(), labels=None, **kw) -> World:
    circles = np.asarray(circles, dtype=float).reshape(-1, 3)
    labels = tuple("thing" for _ in range(len(circles))) if labels is None else labels
    walls = np.asarray(walls, dtype=float)
    return World(walls=walls.reshape(-1, 2, 2) if walls.size == 0 else walls, circles=circles,
                 circle_labels=labels, **kw)


@pytest.fixture(scope="module")
def default_run() -> sim.SimulatedRun:
    return simulate_run(seed=0)


# --------------------------------------------------------------------------------- laser model
def test_laser_default_is_the_papers():
    laser = LaserModel()
    a = laser.angles
    assert laser.n_beams == 361 and a.shape == (361,)
    assert a[0] == pytest.approx(-math.pi / 2, abs=1e-12)
    assert a[-1] == pytest.approx(math.pi / 2, abs=1e-12)
    np.testing.assert_allclose(np.diff(a), math.radians(0.5), atol=1e-12)
    assert laser.max_range == 30.0 and laser.rate_hz == 2.0 and laser.period == 0.5


@pytest.mark.parametrize("kwargs, match", [
    ({"resolution": 0.0}, "resolution"),
    ({"fov": -1.0}, "fov"),
    ({"fov": 7.0}, "fov"),
    ({"resolution": math.radians(0.7)}, "whole multiple"),
    ({"max_range": math.inf}, "max_range"),
    ({"range_sigma": -0.1}, "range_sigma"),
    ({"dropout": 1.5}, "dropout"),
    ({"rate_hz": 0.0}, "rate_hz"),
])
def test_laser_model_rejects_bad_parameters(kwargs, match):
    with pytest.raises(ScanError, match=match):
        LaserModel(**kwargs)


# ------------------------------------------------------------------------------------ raycast
def test_raycast_wall_at_known_distance():
    w = _world(walls=[[[5.0, -100.0], [5.0, 100.0]]])
    a = np.linspace(-1.2, 1.2, 25)
    np.testing.assert_allclose(raycast(w, Pose2D(), a), 5.0 / np.cos(a), rtol=1e-12)
    # behind the sensor: nothing; beyond max_range: inf
    assert np.isinf(raycast(w, Pose2D(), [math.pi])).all()
    assert np.isinf(raycast(w, Pose2D(), [0.0, 1.0], max_range=5.0)).all()
    assert raycast(w, Pose2D(), [0.0], max_range=5.0 + 1e-9)[0] == pytest.approx(5.0)
    # a moved, rotated sensor: at (1, 2) facing +y, a wall y = 7 is 5 m ahead
    w2 = _world(walls=[[[-10.0, 7.0], [10.0, 7.0]]])
    r = raycast(w2, Pose2D(1.0, 2.0, math.pi / 2), [0.0, math.pi / 4, -math.pi / 2])
    np.testing.assert_allclose(r[:2], [5.0, 5.0 * math.sqrt(2)], rtol=1e-12)
    assert np.isinf(r[2])  # parallel to the wall: no hit, no crash


def test_raycast_circle_straight_ahead():
    D, rad = 10.0, 0.5
    w = _world(circles=[[D, 0.0, rad]])
    a = np.array([0.0, 0.02, -0.045, math.asin(rad / D) + 1e-4])
    r = raycast(w, Pose2D(), a)
    expected = D * np.cos(a[:3]) - np.sqrt(rad ** 2 - (D * np.sin(a[:3])) ** 2)
    np.testing.assert_allclose(r[:3], expected, rtol=1e-12)
    assert r[0] == pytest.approx(D - rad, abs=1e-12)
    assert np.isinf(r[3])  # just past the tangent
    hits = trace_rays(w, Pose2D(), a)
    assert hits.kinds.tolist() == [HIT_CIRCLE] * 3 + [HIT_NONE]
    assert hits.indices.tolist() == [0, 0, 0, -1]


def test_raycast_near_circle_occludes_far_circle_and_wall():
    w = _world(walls=[[[20.0, -5.0], [20.0, 5.0]]], circles=[[10.0, 0.0, 0.3], [5.0, 0.0, 0.3]])
    hits = trace_rays(w, Pose2D(), [0.0, 0.2])
    assert hits.ranges[0] == pytest.approx(4.7, abs=1e-12)
    assert (hits.kinds[0], hits.indices[0]) == (HIT_CIRCLE, 1)
    assert hits.kinds[1] == HIT_WALL and hits.ranges[1] == pytest.approx(20.0 / math.cos(0.2))
    w_far = _world(walls=[[[20.0, -5.0], [20.0, 5.0]]], circles=[[10.0, 0.0, 0.3]])
    assert raycast(w_far, Pose2D(), [0.0])[0] == pytest.approx(9.7, abs=1e-12)
    w_none = _world(walls=[[[20.0, -5.0], [20.0, 5.0]]])
    assert raycast(w_none, Pose2D(), [0.0])[0] == pytest.approx(20.0, abs=1e-12)


def _orient(a, b, c) -> float:
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def _segments_cross(p1, p2, q1, q2) -> bool:
    return (_orient(p1, p2, q1) * _orient(p1, p2, q2) <= 0
            and _orient(q1, q2, p1) * _orient(q1, q2, p2) <= 0)


def _point_segment_distance(c, a, b) -> float:
    ab, ac = b - a, c - a
    t = np.clip(np.dot(ac, ab) / np.dot(ab, ab), 0.0, 1.0)
    return float(np.hypot(*(a + t * ab - c)))


def test_raycast_agrees_with_a_brute_force_oracle(rng):
    """Each hit lies on a primitive and nothing blocks the ray before it (independent tests)."""
    for _ in range(15):
        walls = rng.uniform(-8, 8, (6, 2, 2))
        centres = rng.uniform(-8, 8, (6, 2))
        radii = rng.uniform(0.05, 1.0, 6)
        keep = np.hypot(*centres.T) > radii + 0.1  # the sensor is outside every circle
        circles = np.column_stack([centres, radii])[keep]
        w = _world(walls=walls, circles=circles)
        pose = Pose2D(0.0, 0.0, rng.uniform(-math.pi, math.pi))
        angles = np.sort(rng.uniform(-math.pi, math.pi, 60))
        r = raycast(w, pose, angles)
        o = np.zeros(2)
        for a, rng_a in zip(angles, r, strict=True):
            d = np.array([math.cos(pose.theta + a), math.sin(pose.theta + a)])
            reach = rng_a - 1e-7 if np.isfinite(rng_a) else 100.0
            end = o + reach * d
            for s in walls:
                assert not _segments_cross(o, end, s[0], s[1])
            for c in circles:
                assert _point_segment_distance(c[:2], o, end) > c[2] - 1e-9
            if np.isfinite(rng_a):
                p = o + rng_a * d
                on_wall = min(_point_segment_distance(p, s[0], s[1]) for s in walls)
                on_circle = (np.min(np.abs(np.hypot(*(circles[:, :2] - p).T) - circles[:, 2]))
                             if len(circles) else np.inf)
                assert min(on_wall, on_circle) < 1e-7


def _dense_trace(w, pose, angles, time=0.0):
    """Reference: every ray against every primitive, ``(n, W + C + K)``, first minimum wins."""
    dx, dy = sim._ray_directions(pose, angles)
    t_all = np.hstack([sim._segment_hits(pose.x, pose.y, dx, dy, w.walls),
                       sim._circle_hits(pose.x, pose.y, dx, dy, w.circles),
                       sim._circle_hits(pose.x, pose.y, dx, dy, w.people_at(time))])
    col = np.argmin(t_all, axis=1)
    n_w, n_c = w.walls.shape[0], w.circles.shape[0]
    r = t_all[np.arange(dx.size), col]
    kinds = np.where(col < n_w, HIT_WALL, np.where(col < n_w + n_c, HIT_CIRCLE, HIT_PERSON))
    idx = np.where(col < n_w, col, np.where(col < n_w + n_c, col - n_w, col - n_w - n_c))
    hit = np.isfinite(r)
    return r, np.where(hit, kinds, HIT_NONE), np.where(hit, idx, -1)


def test_trace_rays_equals_the_dense_all_pairs_computation(rng):
    """The angular-window wall search and the circle culling change no range, kind or index."""
    w = corridor_world(n_people=4, seed=2)
    laser = LaserModel()
    run = simulate_run(seed=2, n_scans=80, world=w)
    cases = [(w, s.true_pose, laser.angles, s.timestamp) for s in run.scans[::2]]
    for k in range(60):
        walls = rng.uniform(-8, 8, (20, 2, 2))
        walls[0] = [[-3.0, 0.0], [3.0, 0.0]]  # the sensor on a wall
        walls[1] = [[0.0, 0.0], [2.0, 2.0]]  # the sensor at a wall's end point
        walls[2] = [[1.0, 0.0], [4.0, 0.0]]  # the sensor on a wall's line, outside it
        circles = np.column_stack([rng.uniform(-8, 8, (5, 2)), rng.uniform(0.05, 1.0, 5)])
        angles = (rng.uniform(-7.0, 7.0, 50) if k % 2 else np.linspace(-1.6, 1.6, 181))
        cases.append((_world(walls=walls, circles=circles), Pose2D(0.0, 0.0, rng.uniform(-4, 4)),
                      angles, 0.0))
    for world, pose, angles, t in cases:
        hits = trace_rays(world, pose, angles, time=t)
        r, kinds, idx = _dense_trace(world, pose, angles, t)
        np.testing.assert_array_equal(hits.ranges, r)
        np.testing.assert_array_equal(hits.kinds, kinds)
        np.testing.assert_array_equal(hits.indices, idx)


def test_raycast_rejects_bad_input():
    w = _world(walls=[[[5.0, -1.0], [5.0, 1.0]]])
    with pytest.raises(ScanError, match="finite"):
        raycast(w, Pose2D(), [0.0, float("nan")])
    with pytest.raises(ScanError, match="1-D"):
        raycast(w, Pose2D(), np.zeros((2, 2)))
    with pytest.raises(ScanError, match="Pose2D"):
        raycast(w, (0.0, 0.0, 0.0), [0.0])
    with pytest.raises(ScanError, match="World"):
        raycast("corridor", Pose2D(), [0.0])
    empty = _world()
    assert np.isinf(raycast(empty, Pose2D(), [0.0, 1.0])).all()


# -------------------------------------------------------------------------------- render_scan
def test_render_scan_noise_matches_range_sigma():
    w = _world(walls=[[[5.0, -1000.0], [5.0, 1000.0]]])
    laser = LaserModel(range_sigma=0.05)
    pose = Pose2D(0.0, 0.0, 0.0)
    exact = raycast(w, pose, laser.angles, max_range=laser.max_range)
    inside = np.isfinite(exact) & (exact < laser.max_range - 1.0)
    rng = np.random.default_rng(7)
    res = np.concatenate([render_scan(w, pose, laser, rng=rng).ranges[inside] - exact[inside]
                          for _ in range(20)])
    assert res.std() == pytest.approx(0.05, rel=0.05)
    assert abs(res.mean()) < 4 * 0.05 / math.sqrt(res.size)
    scan = render_scan(w, pose, laser, rng=rng, time=3.5, index=9)
    assert isinstance(scan, Scan) and scan.n_beams == 361
    assert scan.max_range == laser.max_range
    assert np.all(scan.ranges[~np.isfinite(exact)] == laser.max_range)
    assert scan.no_return_mask[~np.isfinite(exact)].all()
    assert scan.true_pose == pose and scan.timestamp == 3.5 and scan.index == 9


def test_render_scan_without_noise_equals_raycast_and_dropout_rate():
    w = corridor_world(n_people=2, seed=4)
    pose = Pose2D(6.0, 2.0, 0.1)
    exact = raycast(w, pose, LaserModel().angles, time=2.0, max_range=30.0)
    clean = render_scan(w, pose, LaserModel(range_sigma=0.0), time=2.0, rng=1)
    np.testing.assert_array_equal(clean.ranges, np.where(np.isfinite(exact), exact, 30.0))
    hit = np.isfinite(exact)
    rng = np.random.default_rng(3)
    drops = [render_scan(w, pose, LaserModel(dropout=0.3), time=2.0, rng=rng).ranges[hit] == 30.0
             for _ in range(10)]
    assert np.mean(drops) == pytest.approx(0.3, abs=0.03)


# ------------------------------------------------------------------------------ determinism
def test_same_seed_same_run_and_other_seed_differs():
    a = simulate_run(seed=3, n_scans=12)
    b = simulate_run(seed=3, n_scans=12)
    c = simulate_run(seed=4, n_scans=12)
    short = simulate_run(seed=3, n_scans=6)
    for sa, sb in zip(a.scans, b.scans, strict=True):
        np.testing.assert_array_equal(sa.ranges, sb.ranges)
        assert sa.odometry == sb.odometry and sa.true_pose == sb.true_pose
    for sa, ss in zip(a.scans[:6], short.scans, strict=True):
        np.testing.assert_array_equal(sa.ranges, ss.ranges)
        assert sa.odometry == ss.odometry
    assert not all(np.array_equal(sa.ranges, sc.ranges) for sa, sc in zip(a.scans, c.scans,
                                                                          strict=True))
    assert a.odometry_poses[-1] != c.odometry_poses[-1]
    assert a.true_poses == c.true_poses  # the route itself does not depend on the seed


def test_seed_moves_the_people_not_the_walls():
    w0, w1 = corridor_world(seed=0), corridor_world(seed=1)
    np.testing.assert_array_equal(w0.walls, w1.walls)
    np.testing.assert_array_equal(w0.circles, w1.circles)
    assert not np.allclose(w0.people_at(10.0), w1.people_at(10.0))
    np.testing.assert_array_equal(w0.people_at(10.0), corridor_world(seed=0).people_at(10.0))
    assert corridor_world(n_people=0).people_at(5.0).shape == (0, 3)


# ---------------------------------------------------------------------------------- odometry
def _path_length(poses) -> float:
    return sum((a.inv() @ b).distance for a, b in zip(poses[:-1], poses[1:], strict=True))


def _turned(poses) -> float:
    return sum(abs((a.inv() @ b).theta) for a, b in zip(poses[:-1], poses[1:], strict=True))


def test_noise_free_odometry_has_exactly_the_configured_bias():
    model = OdometryModel(wheel_radius_scale=1.02, wheelbase_scale=0.97, sigma_distance=0.0,
                          sigma_heading=0.0, sigma_turn=0.0)
    run = simulate_run(seed=0, n_scans=380, odometry=model)
    true, odo = run.true_poses, run.odometry_poses
    assert odo[0] == true[0]
    assert _path_length(odo) / _path_length(true) == pytest.approx(1.02, rel=1e-9)
    assert _turned(odo) / _turned(true) == pytest.approx(1.02 / 0.97, rel=1e-9)
    unbiased = OdometryModel(1.0, 1.0, 0.0, 0.0, 0.0).integrate(true)
    assert all(p.isclose(q, atol=1e-9, atol_theta=1e-9) for p, q in zip(unbiased, true,
                                                                        strict=True))


def test_default_odometry_bias_and_drift_growth(default_run):
    true, odo = default_run.true_poses, default_run.odometry_poses
    model = default_run.odometry_model
    assert _path_length(odo) / _path_length(true) == pytest.approx(model.wheel_radius_scale,
                                                                    abs=0.004)
    assert _turned(odo) / _turned(true) == pytest.approx(
        model.wheel_radius_scale / model.wheelbase_scale, abs=0.01)
    err = np.array([(t.inv() @ o).distance for t, o in zip(true, odo, strict=True)])
    assert err[0] < 1e-12
    assert err[20] < 0.2 < 1.0 < err[-1]  # drift grows with the distance travelled


def test_odometry_noise_magnitude_matches_sigma_distance():
    true = [Pose2D(0.3 * k, 0.0, 0.0) for k in range(4001)]
    model = OdometryModel(1.0, 1.0, sigma_distance=0.05, sigma_heading=0.0, sigma_turn=0.0)
    odo = model.integrate(true, rng=5)
    steps = np.array([(a.inv() @ b).x for a, b in zip(odo[:-1], odo[1:], strict=True)])
    assert (steps - 0.3).std() == pytest.approx(0.05 * math.sqrt(0.3), rel=0.05)
    assert all(abs(p.theta) < 1e-12 for p in odo)


@pytest.mark.parametrize("kwargs", [{"wheel_radius_scale": 0.0}, {"wheelbase_scale": -1.0},
                                    {"sigma_distance": -0.1}, {"sigma_turn": math.nan}])
def test_odometry_model_rejects_bad_parameters(kwargs):
    with pytest.raises(ScanError):
        OdometryModel(**kwargs)


# ------------------------------------------------------------------------------------ people
def test_people_move_and_occlude():
    walker = Person(waypoints=[[5.0, -3.0], [5.0, 3.0]], speed=1.0, radius=0.2, closed=False)
    w = _world(walls=[[[10.0, -5.0], [10.0, 5.0]]], people=(walker,))
    np.testing.assert_allclose(w.people_at(1.0), [[5.0, -2.0, 0.2]])
    np.testing.assert_allclose(w.people_at(2.0), [[5.0, -1.0, 0.2]])
    np.testing.assert_allclose(w.people_at(9.0), [[5.0, 0.0, 0.2]])  # on the way back
    assert raycast(w, Pose2D(), [0.0], time=0.0)[0] == pytest.approx(10.0)
    hits = trace_rays(w, Pose2D(), [0.0], time=3.0)
    assert hits.ranges[0] == pytest.approx(4.8, abs=1e-12) and hits.kinds[0] == HIT_PERSON
    legs = Person(waypoints=[[0.0, 0.0], [10.0, 0.0]], speed=1.0, legs=True, closed=False)
    c = legs.circles_at(2.0)
    assert c.shape == (2, 3) and np.all(c[:, 2] == legs.leg_radius)
    assert abs(c[0, 1] - c[1, 1]) == pytest.approx(2 * legs.leg_offset)
    assert c[:, 0].mean() == pytest.approx(2.0)


def test_corridor_people_walk_at_their_speed_and_block_beams():
    w = corridor_world(n_people=4, seed=2)
    for p in w.people:
        c0, _ = p.pose_at(10.0)
        c1, _ = p.pose_at(10.2)
        assert np.hypot(*(c1 - c0)) == pytest.approx(0.2 * p.speed, rel=1e-6, abs=0.05)
    empty = World(walls=w.walls, circles=w.circles, circle_labels=w.circle_labels)
    run = simulate_run(seed=2, n_scans=200, world=w)
    shortened = 0
    for s in run.scans:
        with_people = raycast(w, s.true_pose, s.angles, time=s.timestamp)
        without = raycast(empty, s.true_pose, s.angles)
        assert np.all(with_people <= without)  # people only ever occlude
        shortened += int(np.any(with_people < without - 0.1))
    assert shortened > 20


# ------------------------------------------------------------------------ visible landmarks
def _circle_ray_distance(centre, radius, angles) -> np.ndarray:
    """Analytic distance along sensor-frame rays to a circle (inf when missed)."""
    b = -(np.cos(angles) * centre[0] + np.sin(angles) * centre[1])
    disc = b * b - (centre @ centre - radius ** 2)
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    return np.where((disc >= 0) & (t > 0), t, np.inf)


def test_visible_circles_agree_with_raycast(default_run):
    w, laser = default_run.world, default_run.laser
    n_seen = 0
    for s in default_run.scans[::40]:
        truth = visible_landmarks(w, s.true_pose, laser, time=s.timestamp)
        exact = raycast(w, s.true_pose, laser.angles, time=s.timestamp, max_range=30.0)
        local = s.true_pose.inv().apply(w.circles[:, :2])
        visible = set(truth["circle_indices"].tolist())
        for i, (c, rad) in enumerate(zip(local, w.circles[:, 2], strict=True)):
            t = _circle_ray_distance(c, rad, laser.angles)
            on = np.isfinite(t) & (t < 30.0)
            if i in visible:
                k = int(np.flatnonzero(truth["circle_indices"] == i)[0])
                np.testing.assert_allclose(truth["circle_centres"][k], c, atol=1e-9)
                agree = on & (np.abs(exact - t) < 1e-9)
                assert agree.sum() == truth["circle_beams"][k] >= 1
                n_seen += 1
            else:
                assert np.all(exact[on] < t[on] - 1e-9)  # every beam at it stops short
    assert n_seen > 30


def test_visible_endpoints_agree_with_raycast(default_run):
    w, laser = default_run.world, default_run.laser
    for s in default_run.scans[5::60]:
        truth = visible_landmarks(w, s.true_pose, laser, time=s.timestamp)
        local = s.true_pose.inv().apply(w.endpoints)
        d, b = np.hypot(*local.T), np.arctan2(local[:, 1], local[:, 0])
        cand = (np.abs(b) <= math.pi / 2) & (d < 30.0)
        r = raycast(w, s.true_pose, b, time=s.timestamp)
        expected = np.flatnonzero(cand & (r >= d - 1e-7))
        np.testing.assert_array_equal(truth["endpoint_indices"], expected)
        assert set(truth["edge_indices"].tolist()) <= set(expected.tolist())
        np.testing.assert_allclose(truth["endpoint_points"], local[expected], atol=1e-12)


def test_occluded_endpoint_is_hidden_and_free_wall_end_is_an_edge():
    w = _world(walls=[[[10.0, -1.0], [10.0, 1.0]]], circles=[[5.0, 0.5, 0.2]])
    truth = visible_landmarks(w, Pose2D(), time=0.0)
    pts = w.endpoints[truth["endpoint_indices"]]
    np.testing.assert_allclose(pts, [[10.0, -1.0]])  # (10, 1) is behind the circle
    np.testing.assert_allclose(truth["edge_points"], [[10.0, -1.0]])
    assert truth["circle_indices"].tolist() == [0]


def test_end_point_in_the_shadow_of_a_nearer_object_is_not_an_edge():
    """A wall end right beside a nearer occluder is the far side of the jump: not foreground."""
    end = np.array([10.0, -1.0])
    beta, d, rad = math.atan2(end[1], end[0]), 5.0, 0.3
    phi = beta + math.asin(rad / d) + 1e-5  # the circle just clears the ray to the end point
    w = _world(walls=[[[10.0, -1.0], [10.0, 1.0]]],
               circles=[[d * math.cos(phi), d * math.sin(phi), rad]])
    truth = visible_landmarks(w, Pose2D())
    k = int(np.flatnonzero(np.all(w.endpoints == end, axis=1))[0])
    assert k in truth["endpoint_indices"].tolist()
    assert k not in truth["edge_indices"].tolist()
    free = visible_landmarks(_world(walls=[[[10.0, -1.0], [10.0, 1.0]]]), Pose2D())
    assert k in free["edge_indices"].tolist()  # without the occluder it is an edge


def test_concave_room_corner_is_visible_but_not_an_edge():
    w = _world(walls=[[[5.0, -5.0], [5.0, 5.0]], [[5.0, 5.0], [-5.0, 5.0]]])
    truth = visible_landmarks(w, Pose2D(0.0, 0.0, math.pi / 4))
    corner = int(np.flatnonzero(np.all(w.endpoints == [5.0, 5.0], axis=1))[0])
    assert corner in truth["endpoint_indices"].tolist()
    assert corner not in truth["edge_indices"].tolist()


def test_doorway_jambs_are_planted_foreground_edges():
    w = corridor_world(n_people=0)
    for pose in (Pose2D(6.0, 2.0, 0.0), Pose2D(13.0, 2.0, math.pi)):
        truth = visible_landmarks(w, pose)
        assert {0, 1} <= set(truth["jamb_indices"].tolist())  # doorway A
        seen = dict(zip(truth["jamb_indices"].tolist(), truth["jamb_is_edge"].tolist(),
                        strict=True))
        # the jamb nearer the sensor hides the room behind it
        near = 0 if pose.x < 9.5 else 1
        assert seen[near]
    truth = visible_landmarks(w, Pose2D(6.0, 2.0, 0.0))
    assert len(truth["circle_indices"]) >= 6  # several railing poles and the column
    labels = {w.circle_labels[i] for i in truth["circle_indices"]}
    assert {"pole", "column"} <= labels


# ------------------------------------------------------------------------------ world & run
def test_corridor_world_has_the_papers_features():
    w = corridor_world()
    poles = w.circles[w.circle_indices("pole")]
    assert 8 <= len(poles) <= 12
    np.testing.assert_allclose(poles[:, 2], 0.05)
    np.testing.assert_allclose(np.diff(np.sort(poles[:, 0])), 1.0)
    assert np.ptp(poles[:, 1]) == 0.0  # one straight railing
    assert len(w.circle_indices("column")) == 1
    assert w.jambs.shape == (22, 2) and len(w.people) == 3
    # doorways A and B in the main corridor's outer wall and C in the top corridor come first
    np.testing.assert_allclose(w.jambs[:6], [[9, 0], [10, 0], [15.5, 0], [16.5, 0], [22, 14],
                                             [23, 14]])
    for a, b in w.jambs.reshape(-1, 2, 2):  # each doorway: 1 m wide and open on both sides
        assert a[1] == b[1] and b[0] - a[0] == pytest.approx(1.0)
        cx, cy = (a + b) / 2
        assert raycast(w, Pose2D(cx, cy - 1.0, math.pi / 2), [0.0])[0] > 2.0
        assert raycast(w, Pose2D(cx, cy + 1.0, -math.pi / 2), [0.0])[0] > 2.0
    xmin, ymin, xmax, ymax = w.bounds
    assert xmin == 0.0 and xmax == 30.0 and ymin < 0 and ymax > 14


def test_default_run_revisits_places(default_run):
    run = default_run
    assert 300 <= len(run) <= 1000
    xy = run.positions()
    theta = np.array([p.theta for p in run.true_poses])
    steps = np.hypot(*np.diff(xy, axis=0).T)
    assert np.all((steps > 0.199) & (steps <= 0.2 + 1e-5))  # 0.4 m/s at 2 Hz along its path
    # heading follows the direction of motion (weave included)
    motion = np.arctan2(*np.diff(xy, axis=0).T[::-1])
    mid = theta[:-1] + wrap_angle(theta[1:] - theta[:-1]) / 2
    assert np.max(np.abs(wrap_angle(motion - mid))) < 0.05  # a sign slip would give 0.26
    revisited = 0
    for i in range(len(run)):
        later = np.arange(i + 120, len(run))  # at least a minute later
        if later.size == 0:
            break
        near = np.hypot(*(xy[later] - xy[i]).T) < 1.0
        same_way = np.abs(wrap_angle(theta[later] - theta[i])) < 0.3
        revisited += bool(np.any(near & same_way))
    assert revisited > 250


def test_default_run_scans_are_well_formed(default_run):
    run = default_run
    np.testing.assert_allclose(run.timestamps, np.arange(len(run)) * 0.5)
    assert [s.index for s in run.scans] == list(range(len(run)))
    assert all(s.n_beams == 361 and s.max_range == 30.0 for s in run.scans)
    assert all(s.odometry is not None and s.true_pose is not None for s in run.scans)
    # the robot never touches anything: every return is at least 0.3 m away
    assert min(float(s.ranges[s.valid_mask].min()) for s in run.scans) > 0.3
    assert np.mean([s.valid_mask.mean() for s in run.scans]) > 0.9  # indoors: few no-returns


def test_simulate_run_rejects_bad_arguments():
    with pytest.raises(ScanError, match="n_scans"):
        simulate_run(n_scans=0)
    with pytest.raises(ScanError, match="speed"):
        simulate_run(n_scans=2, speed=0.0)
    with pytest.raises(ScanError, match="seed"):
        simulate_run(seed=-1, n_scans=2)
    with pytest.raises(ScanError, match="route"):
        simulate_run(n_scans=2, world=_world(walls=[[[5.0, -1.0], [5.0, 1.0]]]))
    with pytest.raises(ScanError, match="n_people"):
        corridor_world(n_people=-1)


@pytest.mark.parametrize("kwargs, match", [
    ({"walls": np.zeros((2, 4))}, "walls"),
    ({"walls": [[[1.0, 1.0], [1.0, 1.0]]]}, "zero-length"),
    ({"circles": [[0.0, 0.0, -1.0]], "labels": ("x",)}, "radii"),
    ({"circles": [[0.0, 0.0, 1.0]], "labels": ()}, "labels"),
    ({"walls": [[[0.0, 0.0], [1.0, 0.0]]], "jambs": [[0.5, 0.0]]}, "jambs"),
])
def test_world_rejects_bad_input(kwargs, match):
    with pytest.raises(ScanError, match=match):
        _world(**kwargs)


def test_person_rejects_bad_input():
    with pytest.raises(ScanError, match="waypoints"):
        Person(waypoints=[[0.0, 0.0]])
    with pytest.raises(ScanError, match="speed"):
        Person(waypoints=[[0.0, 0.0], [1.0, 0.0]], speed=-1.0)


def test_docstring_examples_run():
    result = doctest.testmod(sim, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted >= 5 and result.failed == 0


# ------------------------------------------------------------------- richness and places
def _sampled_features(run, step=10):
    from mcsmatch.extraction import extract_features

    return run.scans[::step], [extract_features(s) for s in run.scans[::step]]


def test_default_scans_carry_paper_like_feature_counts(default_run):
    """§3 extraction on every 10th scan: ~12 foreground points + edges per scan, plus lines.

    The paper's scans had about 20 features; the previous world (3.5 m corridors, 0.04 m poles,
    little clutter) gave a median of 6 (mean 6.1), which fails the lower bound.
    """
    from mcsmatch.features import PointKind

    _, feats = _sampled_features(default_run)
    n_pts = np.array([int(np.sum(f.point_kinds == PointKind.POINT)) for f in feats])
    n_edg = np.array([int(np.sum(f.point_kinds == PointKind.EDGE)) for f in feats])
    n_lin = np.array([f.n_lines for f in feats])
    both = n_pts + n_edg
    assert 11 <= np.median(both) <= 25, np.median(both)  # measured 13 (mean 13.4)
    assert np.percentile(both, 10) >= 7  # measured 10: no starved stretch of corridor
    assert both.min() >= 5  # measured 8: a triad always has features to work with
    assert np.median(n_pts) >= 5 and np.median(n_edg) >= 3  # measured 7 and 5 (means 7.9, 5.5)
    assert np.median(n_lin) >= 5  # measured 8: the walls come out as lines


def test_railing_stretch_is_dominated_by_evenly_spaced_poles(default_run):
    """The paper's false-match source: one stretch where 1 m-spaced poles dominate the points."""
    from mcsmatch.features import PointKind

    run = default_run
    poles = run.world.circles[run.world.circle_indices("pole"), :2]
    scans, feats = _sampled_features(run)
    rich = 0
    for s, f in zip(scans, feats, strict=True):
        pts = f.points[f.point_kinds == PointKind.POINT]
        if len(pts) == 0:
            continue
        world_pts = s.true_pose.apply(pts)
        d = np.linalg.norm(world_pts[:, None] - poles[None], axis=2).min(axis=1)
        on_pole = world_pts[d < 0.1]
        if len(on_pole) < 4:
            continue
        rich += 1
        assert s.true_pose.y < 4.5 and s.true_pose.x < 18.0  # only from the main corridor
        assert len(on_pole) >= 0.35 * len(pts)  # measured 42-62% of the scan's points
        gaps = np.diff(np.sort(on_pole[:, 0]))
        np.testing.assert_allclose(gaps, np.round(gaps), atol=0.1)  # whole metres apart
    assert 0.1 <= rich / len(scans) <= 0.3  # measured 0.18: a stretch, not the whole loop


def test_places_differ_but_revisits_agree(default_run):
    """Ground-truth landmark sets (circles hit by >= 2 beams, foreground wall edges)."""
    run = default_run
    scans = run.scans[::10]
    sets, xy = [], []
    for s in scans:
        gt = visible_landmarks(run.world, s.true_pose, run.laser, time=s.timestamp)
        sets.append(set(gt["circle_indices"][gt["circle_beams"] >= 2].tolist())
                    | {-1 - e for e in gt["edge_indices"].tolist()})
        xy.append((s.true_pose.x, s.true_pose.y))
    xy = np.array(xy)
    far, near = [], []
    for i in range(len(sets)):
        for j in range(i + 1, len(sets)):
            jac = len(sets[i] & sets[j]) / max(len(sets[i] | sets[j]), 1)
            dist = float(np.hypot(*(xy[i] - xy[j])))
            if dist > 8.0:
                far.append(jac)
            elif dist < 0.5:
                near.append(jac)
    assert len(far) > 1000 and len(near) > 20
    assert max(far) <= 0.5  # measured 0.45: no two places 8 m apart look alike
    assert np.median(near) >= 0.7  # measured 0.85: a revisit sees the same landmarks


def test_clutter_is_clear_of_walls_robot_and_people():
    w = corridor_world(n_people=4, seed=3)

    def seg_dist(p, a, b):
        ab = b - a
        t = np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0)
        return float(np.hypot(*(a + t * ab - p)))

    def poly_dist(p, verts, closed):
        v = np.vstack([verts, verts[:1]]) if closed else verts
        return min(seg_dist(p, v[k], v[k + 1]) for k in range(len(v) - 1))

    path = np.array([[p.x, p.y] for p in sim.route_poses(w, np.arange(0.0, 80.0, 0.05))])
    for k, (x, y, r) in enumerate(w.circles):
        c = np.array([x, y])
        assert min(seg_dist(c, a, b) for a, b in w.walls) > r + 0.05, w.circle_labels[k]
        others = np.delete(w.circles, k, axis=0)
        assert np.all(np.hypot(*(others[:, :2] - c).T) > others[:, 2] + r)
        # the robot's weaving path keeps every return beyond 0.3 m
        assert np.min(np.hypot(*(path - c).T)) > r + 0.3, w.circle_labels[k]
        for person in w.people:  # lanes: body radius 0.2 m, legs reach 0.18 m
            assert poly_dist(c, person.waypoints, person.closed) > r + 0.2, w.circle_labels[k]


def test_axis_wall_builds_steps_and_rejects_overlaps():
    segs = np.array(sim._axis_wall("x", 0.0, 0.0, 10.0, +1,
                                   ((2.0, 3.0, 0.5), (5.0, 6.0, None), (7.0, 8.0, -0.25))))
    length = np.hypot(*(segs[:, 1] - segs[:, 0]).T).sum()
    assert length == pytest.approx(10.0 - 1.0 + 2 * 0.5 + 2 * 0.25)  # a gap, two steps
    assert segs[:, :, 1].max() == 0.5 and segs[:, :, 1].min() == -0.25
    assert not np.any((segs[:, :, 0] > 5.0) & (segs[:, :, 0] < 6.0))  # the doorway is open
    side = np.array(sim._axis_wall("y", 30.0, 0.0, 4.0, -1, ((1.0, 2.0, 0.3),)))
    assert side[:, :, 0].min() == pytest.approx(29.7)  # protrudes towards -x, the corridor
    with pytest.raises(ScanError, match="overlaps"):
        sim._axis_wall("x", 0.0, 0.0, 10.0, +1, ((2.0, 4.0, 0.2), (3.0, 5.0, 0.2)))
    with pytest.raises(ScanError, match="overlaps"):
        sim._axis_wall("x", 0.0, 0.0, 10.0, +1, ((9.0, 11.0, 0.2),))


def test_corridor_wall_profiles_keep_wall_pieces_long():
    """Steps >= 0.5 m wide and >= 0.5 m apart; doorways with >= 1 m of plain wall either side.

    Shorter pieces break into clusters too small for §3 edges and lines at grazing incidence.
    """
    doorways = {(axis, at, c0, c1) for axis, at, c0, c1 in sim._CORRIDOR_DOORWAYS}
    n_doors = 0
    for axis, at, lo, hi, _, steps in sim._CORRIDOR_WALLS:
        steps = sorted(steps)
        for k, (c0, c1, depth) in enumerate(steps):
            assert c1 - c0 >= 0.5 - 1e-9
            before = steps[k - 1][1] if k else lo
            after = steps[k + 1][0] if k + 1 < len(steps) else hi
            if depth is None and c1 - c0 <= 1.0 + 1e-9:  # a doorway (not the atrium opening)
                assert (axis, at, c0, c1) in doorways
                n_doors += 1
                assert c0 - before >= 1.0 - 1e-9 and after - c1 >= 1.0 - 1e-9, (axis, at, c0)
            else:
                assert c0 - before >= 0.5 - 1e-9 and after - c1 >= 0.5 - 1e-9, (axis, at, c0)
    assert n_doors == len(doorways) == corridor_world().jambs.shape[0] // 2


# ------------------------------------------------------------------------------------------
# objects at known poses (issue 11 item 5)
# ------------------------------------------------------------------------------------------
def test_objects_are_off_by_default_and_placed_deterministically():
    from mcsmatch.simulator import object_world

    assert corridor_world(seed=0).objects == ()
    a, b, c = object_world(seed=3), object_world(seed=3), object_world(seed=4)
    assert [o.pose for o in a.objects] == [o.pose for o in b.objects]
    assert [o.pose for o in a.objects] != [o.pose for o in c.objects]
    assert sorted(o.name for o in a.objects) == sorted(["chair", "table", "pillar", "bin"] * 3)
    base = corridor_world(seed=3)
    # the corridor's own walls and circles keep their indices; the objects are appended
    assert np.array_equal(a.walls[:base.walls.shape[0]], base.walls)
    assert np.array_equal(a.circles[:base.circles.shape[0]], base.circles)
    assert a.circle_labels[:len(base.circle_labels)] == base.circle_labels


def test_placed_objects_keep_their_clearances_and_their_primitives():
    from mcsmatch.simulator import object_world

    _assert_placed_with_clearances(object_world(seed=1), corridor_world(seed=1))


def _assert_placed_with_clearances(w, base):
    from mcsmatch.objects import default_database
    from mcsmatch.simulator import _footprint, _Route

    db = default_database()
    assert sorted(o.name for o in w.objects) == sorted(["chair", "table", "pillar", "bin"] * 3)
    route = _Route(w.route, w.route_corner_radius)
    path, _, _ = route.at(np.arange(0.0, route.length, 0.02))
    for obj in w.objects:
        model = db[obj.name]
        segs, circ = model.primitives(obj.pose)
        assert np.allclose(w.walls[obj.wall_indices], segs)
        assert np.allclose(w.circles[obj.circle_indices], circ)
        foot = obj.pose.apply(_footprint(model.outline(0.02)))
        assert np.min(np.hypot(*(foot[:, None, :] - path[None]).transpose(2, 0, 1))) >= 1.1
        ends = base.walls.reshape(-1, 2)
        d_circ = np.hypot(*(foot[:, None, :] - base.circles[None, :, :2]).transpose(2, 0, 1))
        assert np.min(d_circ - base.circles[None, :, 2]) >= 0.3 - 0.01
        assert np.min(np.hypot(*(foot[:, None, :] - ends[None]).transpose(2, 0, 1))) >= 0.3


def test_objects_change_only_the_beams_that_hit_them():
    """The noise draws are per beam, so adding objects leaves every other beam identical."""
    from mcsmatch.simulator import HIT_CIRCLE, HIT_WALL, object_world, trace_rays

    w = object_world(seed=0)
    plain = simulate_run(seed=0, n_scans=60)
    with_objects = simulate_run(seed=0, world=w, n_scans=60)
    n_w, n_c = corridor_world(seed=0).walls.shape[0], corridor_world(seed=0).circles.shape[0]
    changed_somewhere = False
    for a, b in zip(plain.scans, with_objects.scans, strict=True):
        hits = trace_rays(w, b.true_pose, b.angles, time=b.timestamp, max_range=30.0)
        on_object = ((hits.kinds == HIT_WALL) & (hits.indices >= n_w)) | (
            (hits.kinds == HIT_CIRCLE) & (hits.indices >= n_c))
        same = a.ranges == b.ranges
        assert np.all(same | on_object)
        # a beam can hit an object and still read the same only if it was a dropout/no return
        changed_somewhere |= bool(np.any(~same))
    assert changed_somewhere


def test_a_placement_without_room_is_restarted_and_other_seeds_are_unchanged():
    """Seed 12's third table finds no room once the objects before it stand (the first
    placement fails); the placement is drawn again whole, so the world still has three of each
    model with every clearance. A seed whose first placement succeeds is the world it always
    was (poses pinned from before the restart existed)."""
    from mcsmatch.objects import default_database
    from mcsmatch.simulator import object_world, place_objects

    with pytest.raises(ScanError, match="'table'.*in each of 1 placements"):
        place_objects(corridor_world(seed=12), default_database(), seed=12, max_restarts=0)
    w = object_world(seed=12)
    _assert_placed_with_clearances(w, corridor_world(seed=12))
    again = object_world(seed=12).objects  # deterministic through the restart
    assert [(o.name, o.pose) for o in w.objects] == [(o.name, o.pose) for o in again]
    first = object_world(seed=3).objects[:2]
    assert [(o.name, round(o.pose.x, 6), round(o.pose.y, 6), round(o.pose.theta, 6))
            for o in first] == [("chair", 25.128784, 10.443378, -2.634895),
                                ("table", 7.077904, 3.554269, -0.002966)]
    with pytest.raises(ScanError, match="max_restarts"):
        place_objects(corridor_world(), [], max_restarts=-1)
    with pytest.raises(ScanError, match="max_tries"):
        place_objects(corridor_world(), [], max_tries=0)


def test_place_objects_rejects_what_cannot_fit():
    from mcsmatch.objects import ObjectModel
    from mcsmatch.simulator import place_objects

    huge = ObjectModel("hall", polygons=(np.array([[-3, -3], [3, -3], [3, 3], [-3, 3.0]]),))
    with pytest.raises(ScanError, match="could not place"):
        place_objects(corridor_world(), [huge], per_model=1, max_tries=50)
    with pytest.raises(ScanError, match="per_model"):
        place_objects(corridor_world(), [], per_model=-1)
    no_route = World(walls=[[[0.0, 0.0], [1.0, 0.0]]], circles=np.zeros((0, 3)), circle_labels=())
    with pytest.raises(ScanError, match="no route"):
        place_objects(no_route, [])
