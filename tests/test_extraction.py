"""Feature extraction (§3): clustering, foreground points and edges, split-and-merge lines.

Synthetic scans are ray-cast analytically here (segments and circles, Gaussian range noise of
``SIGMA``), so every planted wall, pole, wall end and door jamb is known exactly. Then the
simulated corridor (recall and precision against the simulator's ground truth) and the real Intel
log (feature counts and scan-to-scan stability under the SLAM-corrected poses).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mcsmatch import FeatureSet, PointKind, Pose2D, Scan, ScanError
from mcsmatch.extraction import (
    Beyond,
    ExtractionParams,
    ExtractionParamsError,
    cluster_scan,
    extract_features,
    extract_lines,
)

SIGMA = 0.01  # m, range noise of the synthetic scans (a SICK-like indoor laser)
STEP = math.radians(0.5)  # the paper's resolution


# ---------------------------------------------------------------------------------------------
# an analytic ray caster for the synthetic scenes


def cast(angles, segments=(), circles=(), max_range=30.0):
    """Exact ranges ``(n,)`` from the origin to the first of the segments / circles (inf: none)."""
    angles = np.asarray(angles, dtype=float)
    d = np.column_stack([np.cos(angles), np.sin(angles)])
    best = np.full(angles.size, np.inf)
    for (ax, ay), (bx, by) in segments:
        e = np.array([bx - ax, by - ay])
        den = d[:, 0] * (-e[1]) - d[:, 1] * (-e[0])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (ax * (-e[1]) - ay * (-e[0])) / den
            u = (d[:, 0] * ay - d[:, 1] * ax) / den
        ok = (np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
        best = np.where(ok & (t < best), t, best)
    for cx, cy, r in circles:
        b = d @ np.array([cx, cy])
        disc = b * b - (cx * cx + cy * cy - r * r)
        with np.errstate(invalid="ignore"):
            t = b - np.sqrt(disc)
        ok = (disc >= 0) & (t > 0)
        best = np.where(ok & (t < best), t, best)
    return np.where(best < max_range, best, np.inf)


def make_scan(segments=(), circles=(), *, fov=math.pi, step=STEP, rng=None, sigma=SIGMA,
              max_range=30.0, centre=0.0):
    """A scan of the scene over ``fov`` centred on bearing ``centre`` (rad)."""
    n = int(round(fov / step)) + 1
    angles = centre + np.linspace(-fov / 2, fov / 2, n)
    r = cast(angles, segments, circles, max_range)
    if rng is not None:
        r = np.where(np.isfinite(r), r + rng.normal(0.0, sigma, n), r)
    return Scan(ranges=np.where(np.isfinite(r), r, max_range), angles=angles, max_range=max_range)


def wall(rho, alpha, half_length=50.0):
    """A segment on the line ``x cos(alpha) + y sin(alpha) = rho``."""
    n = np.array([math.cos(alpha), math.sin(alpha)])
    t = np.array([-n[1], n[0]])
    return (tuple(rho * n - half_length * t), tuple(rho * n + half_length * t))


def room(back=6.0, half_width=6.0, near=-2.0):
    """A closed room around the sensor's 180 degree view: back wall ``x = back``, side walls
    ``y = +-half_width`` from ``x = near``. Its corners are concave: no edges, no points."""
    return [((back, -half_width), (back, half_width)),
            ((near, -half_width), (back, -half_width)), ((near, half_width), (back, half_width))]


def edges_of(fs):
    return fs.points[fs.point_kinds == PointKind.EDGE]


def points_of(fs):
    return fs.points[fs.point_kinds == PointKind.POINT]


# ---------------------------------------------------------------------------------------------
# parameters


def test_defaults_are_the_papers_constants():
    p = ExtractionParams()
    assert (p.c1, p.c2) == (0.07, 0.04)


@pytest.mark.parametrize("field, value, match", [
    ("c1", -0.1, "c1 must be finite"),
    ("c2", float("nan"), "c2 must be finite"),
    ("line_split_dist", 0.0, "line_split_dist must be finite and > 0"),
    ("max_unknown_gap", -1, "max_unknown_gap must be an integer >= 0"),
    ("point_min_readings", 1.5, "point_min_readings must be an integer"),
    ("edge_continuation_readings", 2, "edge_continuation_readings must be an integer >= 3"),
    ("point_center", "median", "point_center must be 'arc' or 'centroid'"),
    ("line_merge_angle", 2.0, "line_merge_angle must be in"),
    ("skip_fov_boundary", 1, "skip_fov_boundary must be a bool"),
    ("edge_position", "corner", "edge_position must be 'reading' or 'half_step'"),
])
def test_bad_params_raise_a_clear_error(field, value, match):
    with pytest.raises(ExtractionParamsError, match=match):
        ExtractionParams(**{field: value})
    assert issubclass(ExtractionParamsError, ScanError)


def test_point_reading_bounds_must_be_ordered():
    with pytest.raises(ExtractionParamsError, match="point_min_readings must not exceed"):
        ExtractionParams(point_min_readings=5, point_max_readings=3)


def test_wrong_argument_types_raise_scan_error():
    with pytest.raises(ScanError, match="needs a Scan"):
        extract_features(np.ones(10))
    with pytest.raises(ScanError, match="needs a Scan"):
        cluster_scan([1.0, 2.0])
    with pytest.raises(ScanError, match="ExtractionParams or None"):
        extract_features(Scan.from_fov([1.0, 1.0]), {"c1": 0.1})


# ---------------------------------------------------------------------------------------------
# clustering


def reference_clusters(ranges, c1=0.07, c2=0.04):
    """The paper's rule as a plain loop over neighbouring beams (all readings valid)."""
    clusters, start = [], 0
    for i in range(len(ranges) - 1):
        if abs(ranges[i] - ranges[i + 1]) >= c1 + c2 * min(ranges[i], ranges[i + 1]):
            clusters.append((start, i + 1))
            start = i + 1
    clusters.append((start, len(ranges)))
    return clusters


def test_clustering_follows_the_papers_rule(rng):
    for _ in range(20):
        # piecewise-constant ranges plus noise: many breaks, some near the threshold
        r = np.repeat(rng.uniform(0.5, 15.0, 30), rng.integers(1, 8, 30))
        r = r + rng.normal(0.0, 0.05, r.size)
        r = np.clip(r, 0.1, 29.0)
        got = [(c.start, c.stop) for c in cluster_scan(Scan.from_fov(r))]
        assert got == reference_clusters(r)


def test_cluster_contents_and_sides():
    inf, nan = np.inf, np.nan
    r = [2.0, 2.0, 2.0, 5.0, 5.0, 5.0, inf, 3.0, 3.0, inf, inf, inf, 4.0, 4.0, nan, nan, 4.0]
    s = Scan.from_fov(r, fov=0.2)
    cl = cluster_scan(s)
    assert [(c.start, c.stop) for c in cl] == [(0, 3), (3, 6), (7, 9), (12, 14), (16, 17)]
    a, b, c, d, e = cl
    assert (a.left, a.right) == (Beyond.BOUNDARY, Beyond.BEHIND)
    # one no-return is a dropout: the reading past it (3 m, nearer than 5 m) decides
    assert (b.left, b.right) == (Beyond.NEARER, Beyond.NEARER)
    assert (c.left, c.right) == (Beyond.BEHIND, Beyond.FAR)  # three no-returns: far background
    assert (d.left, d.right) == (Beyond.FAR, Beyond.UNKNOWN)  # two NaNs exceed max_unknown_gap
    assert (e.left, e.right) == (Beyond.UNKNOWN, Beyond.BOUNDARY)
    assert a.right_range == 5.0 and b.right_range == 3.0 and math.isnan(c.right_range)
    paper = cluster_scan(s, ExtractionParams(max_no_return_gap=0))
    assert (paper[1].right, paper[2].left) == (Beyond.FAR, Beyond.FAR)
    np.testing.assert_allclose(a.points, s.points()[:3])
    assert a.extent == pytest.approx(np.linalg.norm(a.points[0] - a.points[2]))
    assert a.n_readings == 3 and not a.ranges.flags.writeable
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.start = 1


def test_a_single_dropout_is_bridged_but_not_two():
    r = np.full(40, 4.0)
    r[20] = np.nan
    s = Scan.from_fov(r, fov=math.radians(20))
    (c,) = cluster_scan(s)
    assert (c.start, c.stop, c.n_readings) == (0, 40, 39)
    assert len(cluster_scan(s, ExtractionParams(max_unknown_gap=0))) == 2
    r[21] = np.nan
    assert len(cluster_scan(Scan.from_fov(r, fov=math.radians(20)))) == 2


def test_no_return_dropouts_are_bridged_longer_runs_break():
    r = np.full(30, 4.0)
    r[15] = np.inf
    s = Scan.from_fov(r, fov=math.radians(15))
    assert len(cluster_scan(s)) == 1
    assert len(cluster_scan(s, ExtractionParams(max_no_return_gap=0))) == 2
    r[14:17] = np.inf
    assert len(cluster_scan(Scan.from_fov(r, fov=math.radians(15)))) == 2


def test_dropouts_do_not_fragment_walls_into_points(rng):
    pole = (2.0, 0.3, 0.05)
    clean = make_scan(room(back=4.0), [pole], rng=rng)
    r = clean.ranges.copy()
    # about 5% of the beams read "no return": singles every 23 beams, pairs every 61
    single = np.arange(5, r.size, 23)
    pair = np.arange(17, r.size - 1, 61)
    r[single] = r[pair] = r[pair + 1] = np.inf
    s = Scan(ranges=r, angles=clean.angles)
    ref, fs = extract_features(clean), extract_features(s)
    assert fs.n_points == ref.n_points == 1 and fs.n_lines == ref.n_lines == 3
    assert np.linalg.norm(fs.points[0] - pole[:2]) < 0.05
    # reading every no-return as far background (the paper's rule) makes wall pieces "points"
    assert extract_features(s, ExtractionParams(max_no_return_gap=0)).n_points > 3


def test_a_dropout_beside_a_far_cluster_is_looked_through(rng):
    # near wall ending at (2, 0), back wall behind: the first back-wall reading past the end
    # is a dropout; the back wall's piece must not claim an edge against "far background"
    s = make_scan([((2.0, -6.0), (2.0, 0.0))] + room(), rng=rng)
    end = int(np.flatnonzero(s.ranges < 3.0).max())
    r = s.ranges.copy()
    r[end + 1] = np.inf
    s = Scan(ranges=r, angles=s.angles)
    e = edges_of(extract_features(s))
    assert e.shape == (1, 2) and np.linalg.norm(e[0] - [2.0, 0.0]) < 0.05
    assert len(edges_of(extract_features(s, ExtractionParams(max_no_return_gap=0)))) == 2


# ---------------------------------------------------------------------------------------------
# degenerate scans: always a valid (maybe empty) FeatureSet


@pytest.mark.parametrize("ranges", [
    [],
    [2.0],
    [np.nan] * 50,
    [np.inf] * 50,
    [30.0] * 50,  # at max_range: no return
    [-np.inf, np.nan, np.inf, 0.01] * 10,  # 0.01 is below min_range
    [2.0, np.nan, np.inf, 2.0, np.nan],
])
def test_degenerate_scans_give_empty_feature_sets(ranges):
    s = Scan.from_fov(ranges, min_range=0.02)
    fs = extract_features(s)
    assert isinstance(fs, FeatureSet)
    assert fs.n_features == 0
    assert isinstance(cluster_scan(s), list)


def test_isolated_readings_among_no_returns():
    # a lone reading and a pair in empty space: each is a tiny cluster with far background on
    # both sides, so a point; with point_min_readings=2 the lone reading is not
    r = np.full(60, np.inf)
    r[10] = 3.0
    r[30:32] = 3.0
    s = Scan.from_fov(r)
    fs = extract_features(s)
    assert fs.n_points == 2 and np.all(fs.point_kinds == PointKind.POINT)
    assert fs.n_lines == 0
    # the lone reading's point is pushed back by pi/4 of half a beam footprint
    lone = s.points()[0]
    assert np.linalg.norm(fs.points[0]) - 3.0 == pytest.approx(
        math.pi / 4 * 0.5 * 3.0 * s.angular_resolution, rel=1e-6)
    np.testing.assert_allclose(fs.points[0] / np.linalg.norm(fs.points[0]), lone / 3.0)
    fs2 = extract_features(s, ExtractionParams(point_min_readings=2))
    assert fs2.n_points == 1


@settings(max_examples=60, deadline=None)
@given(st.lists(st.one_of(st.floats(0.0, 40.0), st.sampled_from([np.nan, np.inf, -np.inf])),
                min_size=0, max_size=200))
def test_any_readings_give_a_consistent_feature_set(ranges):
    s = Scan.from_fov(ranges, min_range=0.05)
    fs = extract_features(s)
    assert np.all(np.isfinite(fs.points))
    assert np.all(fs.line_rho >= 0)
    assert np.all(fs.line_n_points >= ExtractionParams().line_min_readings)
    assert sum(c.n_readings for c in cluster_scan(s)) == int(s.valid_mask.sum())


# ---------------------------------------------------------------------------------------------
# lines


@pytest.mark.parametrize("rho, alpha", [(3.0, 0.0), (2.0, 0.6), (5.0, -0.9), (1.5, math.pi / 2),
                                        (4.0, 3.0), (2.5, -2.5)])
def test_a_wall_gives_one_line_at_its_rho_alpha(rho, alpha, rng):
    # a 100 degree view facing the wall (incidence <= 50 degrees); the wall crosses both limits
    s = make_scan([wall(rho, alpha)], fov=math.radians(100), centre=alpha, rng=rng)
    fs = extract_features(s)
    assert fs.n_lines == 1 and fs.n_points == 0
    assert fs.line_rho[0] == pytest.approx(rho, abs=0.02)
    assert abs(math.remainder(fs.line_alpha[0] - alpha, 2 * math.pi)) < math.radians(1.0)
    # every reading of the wall is fitted and the RMS residual is the noise level
    assert fs.line_n_points[0] == int(s.valid_mask.sum())
    assert 0.5 * SIGMA < fs.line_residual[0] < 2.0 * SIGMA
    # the end points are the projections of the first and last readings onto the line
    pts = s.points()
    n = fs.line_normals[0]
    ends = fs.line_endpoints[0]
    np.testing.assert_allclose(ends @ n, fs.line_rho[0], atol=1e-9)
    for end, reading in zip(ends, pts[[0, -1]], strict=True):
        assert np.linalg.norm(end - reading) < 5 * SIGMA


def test_line_normal_points_from_the_sensor_to_the_line(rng):
    for _ in range(10):
        rho, alpha = rng.uniform(0.5, 8.0), rng.uniform(-math.pi, math.pi)
        view = alpha + rng.uniform(-0.3, 0.3)
        fs = extract_features(make_scan([wall(rho, alpha)], fov=math.radians(90), centre=view,
                                        rng=rng))
        assert fs.n_lines == 1
        assert fs.line_rho[0] > 0
        mid = fs.line_endpoints[0].mean(axis=0)
        assert mid @ fs.line_normals[0] > 0  # the normal points the same way as the line's points


def test_corner_gives_two_perpendicular_lines_meeting_at_the_corner(rng):
    s = make_scan([((3.0, -4.0), (3.0, 1.0)), ((3.0, 1.0), (-3.0, 1.0))], rng=rng)
    fs = extract_features(s)
    assert fs.n_lines == 2
    order = np.argsort(np.abs(fs.line_alpha))
    np.testing.assert_allclose(fs.line_rho[order], [3.0, 1.0], atol=0.02)
    np.testing.assert_allclose(fs.line_alpha[order], [0.0, math.pi / 2], atol=math.radians(1))
    gap = np.linalg.norm(fs.line_endpoints[order[0], 1] - fs.line_endpoints[order[1], 0])
    assert gap < 0.1


def test_extract_lines_contract(rng):
    y = np.linspace(-2.0, 2.0, 81)
    pts = np.column_stack([2.0 + rng.normal(0, SIGMA, y.size), y])
    rho, alpha, ends, resid, n = extract_lines(pts)
    assert rho.shape == alpha.shape == resid.shape == n.shape == (1,) and ends.shape == (1, 2, 2)
    assert n[0] == 81 and rho[0] == pytest.approx(2.0, abs=0.01)
    # reversed order: same line, end points swapped
    rho2, alpha2, ends2, _, _ = extract_lines(pts[::-1])
    assert rho2[0] == pytest.approx(rho[0]) and alpha2[0] == pytest.approx(alpha[0])
    np.testing.assert_allclose(ends2[0], ends[0][::-1])
    # NaN rows break the run; with a wide gap the two pieces stay separate lines
    gapped = pts.copy()
    gapped[30:50] = np.nan
    assert extract_lines(gapped)[0].size == 2
    assert extract_lines(gapped, ExtractionParams(line_merge_max_gap=2.0))[0].size == 1
    # too few points or too short: no line
    assert extract_lines(pts[:4])[0].size == 0
    assert extract_lines(pts[:8])[0].size == 0  # 8 readings over 0.35 m < line_min_length
    assert extract_lines(np.zeros((0, 2)))[0].size == 0
    with pytest.raises(ScanError, match=r"shape \(n, 2\)"):
        extract_lines(np.zeros((5, 3)))
    with pytest.raises(ScanError, match="numeric"):
        extract_lines([["a", "b"]])


def test_noisy_outlier_reading_splits_but_does_not_spoil_the_wall(rng):
    y = np.linspace(-3.0, 3.0, 121)
    pts = np.column_stack([4.0 + rng.normal(0, SIGMA, y.size), y])
    pts[60, 0] = 3.7  # one reading 0.3 m off the wall
    rho, alpha, _, resid, n = extract_lines(pts)
    # the outlier is cut out as its own tiny piece; the two halves are fitted without it
    assert rho.size >= 1
    assert np.all(np.abs(rho - 4.0) < 0.02) and np.all(resid < 3 * SIGMA)
    assert n.sum() >= 118


# ---------------------------------------------------------------------------------------------
# foreground points and edges


def test_thin_pole_in_front_of_a_wall_is_one_point(rng):
    pole = (2.0, 0.3, 0.05)
    s = make_scan(room(back=4.0), [pole], rng=rng)
    fs = extract_features(s)
    assert fs.n_points == 1 and fs.point_kinds[0] == PointKind.POINT
    assert np.linalg.norm(fs.points[0] - pole[:2]) < 0.03
    # the wall ends beside the pole's shadow are farther than the pole: no edges; the two wall
    # pieces are collinear and close, so they merge into one line (plus the two side walls)
    assert fs.n_lines == 3
    back = np.flatnonzero(np.abs(fs.line_alpha) < 0.1)
    assert back.size == 1 and fs.line_rho[back[0]] == pytest.approx(4.0, abs=0.02)
    assert fs.line_n_points[back[0]] > 100


def test_arc_offset_finds_the_centre_of_a_round_column(rng):
    col = np.array([3.0, -0.5, 0.25])
    s = make_scan(room(), [tuple(col)], rng=rng)
    arc = points_of(extract_features(s))
    cen = points_of(extract_features(s, ExtractionParams(point_center="centroid")))
    assert arc.shape == cen.shape == (1, 2)
    err_arc = np.linalg.norm(arc[0] - col[:2])
    err_cen = np.linalg.norm(cen[0] - col[:2])
    assert err_arc < 0.05 < err_cen  # the centroid sits on the visible surface, ~0.2 m short


def test_wall_end_in_front_of_a_far_wall_is_an_edge(rng):
    s = make_scan([((2.0, -6.0), (2.0, 0.0))] + room(), rng=rng)
    fs = extract_features(s)
    e = edges_of(fs)
    assert fs.n_points == 1 and e.shape == (1, 2)
    # the edge is the last reading on the near wall: within one beam step of the true end
    assert np.linalg.norm(e[0] - [2.0, 0.0]) < 2.0 * STEP + 3 * SIGMA
    assert fs.n_lines == 4  # near wall, back wall, two side walls


def test_half_step_edges_are_nearer_the_true_wall_end(rng):
    # the wall end lies at a random place between two beams; the end reading is on average
    # half a beam spacing short of it, the half-step estimate much nearer
    err = {"reading": [], "half_step": []}
    for _ in range(40):
        y_end = rng.uniform(-0.2, 0.2)
        s = make_scan([((3.0, -8.0), (3.0, y_end))] + room(back=8.0, half_width=8.0),
                      step=math.radians(1.0), rng=rng, sigma=0.003)
        for mode in err:
            e = edges_of(extract_features(s, ExtractionParams(edge_position=mode)))
            assert e.shape == (1, 2)
            err[mode].append(np.linalg.norm(e[0] - [3.0, y_end]))
    spacing = 3.0 * math.radians(1.0)
    assert np.mean(err["reading"]) == pytest.approx(spacing / 2, rel=0.3)
    assert np.mean(err["half_step"]) < 0.6 * np.mean(err["reading"])


def test_doorway_gives_two_edges_at_the_jambs(rng):
    jambs = np.array([[3.0, -0.45], [3.0, 0.45]])
    s = make_scan([((3.0, -6.0), tuple(jambs[0])), (tuple(jambs[1]), (3.0, 6.0))] + room(),
                  rng=rng)
    fs = extract_features(s)
    e = edges_of(fs)
    assert fs.n_points == 2 and e.shape == (2, 2)
    tol = 3.2 * STEP / math.cos(math.atan(0.45 / 3.0)) ** 2 + 3 * SIGMA  # one beam along the wall
    assert np.linalg.norm(e - jambs, axis=1).max() < tol
    # the two wall pieces (0.9 m apart, wider than line_merge_max_gap) stay two lines, then the
    # room's back wall seen through the door, and the side walls
    front = np.abs(fs.line_alpha) < 0.1
    np.testing.assert_allclose(np.sort(fs.line_rho[front]), [3.0, 3.0, 6.0], atol=0.02)
    assert fs.n_lines == 5


def test_unknown_reading_beside_a_cluster_does_not_create_an_edge(rng):
    base = make_scan([((2.0, -6.0), (2.0, 0.0))] + room(), rng=rng)
    r = base.ranges.copy()
    end = int(np.flatnonzero(base.ranges < 3.0).max())  # last beam on the near wall
    assert len(edges_of(extract_features(base))) == 1
    for filler in (np.nan, -np.inf, 0.0):  # 0.0 is below min_range: unknown too
        r2 = r.copy()
        r2[end + 1:end + 3] = filler
        s = Scan(ranges=r2, angles=base.angles, min_range=0.05)
        assert len(edges_of(extract_features(s))) == 0, filler
    # a gap of no-return readings longer than a dropout is far background: the edge is claimed
    r2 = r.copy()
    r2[end + 1:end + 4] = np.inf
    e = edges_of(extract_features(Scan(ranges=r2, angles=base.angles)))
    assert np.linalg.norm(e - [2.0, 0.0], axis=1).min() < 0.1


def test_unknown_beside_a_small_cluster_is_not_a_point(rng):
    pole = (2.0, 0.3, 0.05)
    s = make_scan(room(back=4.0), [pole], rng=rng)
    assert extract_features(s).n_points == 1
    cl = next(c for c in cluster_scan(s) if c.extent < 0.2)
    r = s.ranges.copy()
    r[cl.stop:cl.stop + 2] = np.nan
    assert extract_features(Scan(ranges=r, angles=s.angles)).n_points == 0


def test_fov_boundary_is_not_an_edge(rng):
    # an object cut by the field of view's edge: a wall in front of a far wall, seen partly
    s = make_scan([((2.0, -1.0), (2.0, 8.0))] + room(), fov=math.radians(120), rng=rng)
    assert abs(s.points()[-1, 0] - 2.0) < 0.05  # the near wall touches the last beam
    fs = extract_features(s)
    assert len(edges_of(fs)) == 1  # only the real end at (2, -1)
    assert np.linalg.norm(edges_of(fs)[0] - [2.0, -1.0]) < 0.1
    loose = extract_features(s, ExtractionParams(skip_fov_boundary=False))
    assert len(edges_of(loose)) >= 2


def test_grazing_wall_pieces_are_not_edges(rng):
    # a wall 1 m to the right seen at 1 degree per beam: beyond ~66 degrees incidence the range
    # steps exceed Delta R_max, and the wall falls apart into clusters
    # (it starts behind the sensor and recedes beyond the 30 m maximum range: no real end)
    s = make_scan([((-5.0, -1.0), (40.0, -1.0))], fov=math.pi, step=math.radians(1.0), rng=rng)
    assert len(cluster_scan(s)) > 3
    fs = extract_features(s)
    assert len(edges_of(fs)) == 0
    naive = extract_features(s, ExtractionParams(edge_continuation_tol=0.0))
    assert len(edges_of(naive)) > 0  # the paper's rule alone would claim them
    assert fs.n_lines >= 1
    assert np.all(np.abs(fs.line_rho - 1.0) < 0.03)


def test_points_edges_and_lines_move_with_the_sensor(rng):
    # the same scene from two poses: features mapped by the true relative pose coincide
    world = [((3.0, -6.0), (3.0, -0.5)), ((3.0, 0.5), (3.0, 6.0))] + room(near=-3.0)
    pole = (1.8, 1.2, 0.05)
    T_world_a = Pose2D(0.0, 0.0, 0.0)
    T_world_b = Pose2D(-0.4, 0.3, 0.15)
    feats = []
    for T in (T_world_a, T_world_b):
        inv = T.inv()
        segs = [tuple(map(tuple, inv.apply(np.array(sg)))) for sg in world]
        c = inv.apply([pole[:2]])[0]
        feats.append(extract_features(make_scan(segs, [(c[0], c[1], pole[2])], rng=rng)))
    fa, fb = feats
    fb_in_a = fb.transformed(T_world_a.inv() @ T_world_b)
    assert fa.n_points == fb.n_points == 3
    d = np.linalg.norm(fa.points[:, None] - fb_in_a.points[None], axis=2)
    assert d.min(axis=1).max() < 0.1
    assert fa.n_lines == fb.n_lines == 5
    for i in range(fa.n_lines):
        j = np.argmin(np.abs(np.cos(fb_in_a.line_alpha - fa.line_alpha[i]) - 1)
                      + np.abs(fb_in_a.line_rho - fa.line_rho[i]))
        assert abs(fb_in_a.line_rho[j] - fa.line_rho[i]) < 0.03


def test_a_free_standing_board_gives_two_edges_and_no_point(rng):
    # a 1.2 m board in front of the back wall: too large for a point (point_max_extent), so its
    # two ends are foreground edges
    s = make_scan([((2.0, -0.6), (2.0, 0.6))] + room(), rng=rng)
    fs = extract_features(s)
    assert points_of(fs).shape == (0, 2)
    e = edges_of(fs)
    assert e.shape == (2, 2)
    assert np.linalg.norm(e - [[2.0, -0.6], [2.0, 0.6]], axis=1).max() < 0.05


# ---------------------------------------------------------------------------------------------
# the simulated corridor (mcsmatch.simulator, ground truth from visible_landmarks)


def _match_rate(found, truth, tol):
    """Fraction of ``truth`` rows with a ``found`` row within ``tol``."""
    if len(truth) == 0:
        return 1.0
    if len(found) == 0:
        return 0.0
    d = np.linalg.norm(truth[:, None] - found[None], axis=2)
    return float(np.mean(d.min(axis=1) <= tol))


@pytest.fixture(scope="module")
def corridor_run():
    sim = pytest.importorskip("mcsmatch.simulator")
    return sim, sim.simulate_run(seed=0)


def test_simulated_poles_points_and_walls(corridor_run):
    sim, run = corridor_run
    world = run.world
    tol = 0.1  # m: points within 0.1 m of a planted circle's (pole, column...) centre
    found = truth = tp = fp = poles = poles_found = 0
    lines_ok = lines = 0
    for s in run.scans[::5]:
        fs = extract_features(s)
        gt = sim.visible_landmarks(world, s.true_pose, run.laser, time=s.timestamp)
        pts = points_of(fs)
        # planted circles hit by at least 2 beams, within 8 m (farther, a bin beside a wall is
        # seen at grazing incidence, the wall beside it is nearer: not a §3 foreground point)
        centres = gt["circle_centres"]
        near = (gt["circle_beams"] >= 2) & (np.linalg.norm(centres, axis=1) < 8.0)
        planted = centres[near]
        truth += len(planted)
        found += _match_rate(pts, planted, tol) * len(planted)
        is_pole = np.isin(gt["circle_indices"][near], world.circle_indices("pole"))
        poles += int(is_pole.sum())
        poles_found += _match_rate(pts, planted[is_pole], tol) * int(is_pole.sum())
        # precision: a POINT is right if it is on a static circle or on a person (a real
        # foreground object, though dynamic)
        targets = np.vstack([gt["circle_centres"], gt["people_centres"], [[1e9, 1e9]]])
        if len(pts):
            d = np.linalg.norm(pts[:, None] - targets[None], axis=2).min(axis=1)
            tp += int(np.sum(d <= tol))
            fp += int(np.sum(d > tol))
        # every line lies on a wall of the world: within 2 degrees and 5 cm
        fw = fs.transformed(s.true_pose)
        for mid, n in zip(fw.line_endpoints.mean(axis=1), fw.line_normals, strict=True):
            lines += 1
            for a, b in world.walls:
                u = (b - a) / np.linalg.norm(b - a)
                off = mid - a
                if (abs(u @ n) < math.sin(math.radians(2))
                        and abs(u[0] * off[1] - u[1] * off[0]) < 0.05
                        and -0.1 <= off @ u <= np.linalg.norm(b - a) + 0.1):
                    lines_ok += 1
                    break
    assert truth > 200 and poles > 50 and lines > 500
    recall, precision = found / truth, tp / (tp + fp)
    # measured on the corridor world of 2026-12-13 (seed 0, every 5th scan); the world's clutter
    # is still changing, so the bounds leave room: recall 0.85-0.89, poles 0.96-0.99,
    # precision 0.97-0.98, lines 0.97-0.98
    assert recall >= 0.75, recall
    assert poles_found / poles >= 0.9, poles_found / poles  # the railing's thin poles
    assert precision >= 0.93, precision
    assert lines_ok / lines >= 0.93


def test_simulated_door_jambs_are_edges(corridor_run):
    sim, run = corridor_run
    step = run.laser.resolution
    found = truth = 0
    for s in run.scans[::5]:
        gt = sim.visible_landmarks(run.world, s.true_pose, run.laser, time=s.timestamp)
        jambs = gt["jamb_points"][gt["jamb_is_edge"]]
        rng_ = np.linalg.norm(jambs, axis=1)
        jambs = jambs[rng_ < 8.0]
        if not len(jambs):
            continue
        e = edges_of(extract_features(s))
        for j in jambs:
            truth += 1
            # the edge is the last reading on the jamb's wall: one beam step along that wall,
            # which is long at grazing incidence; allow 3 steps at the jamb's range, at least 0.15
            tol = max(0.15, 3.0 * step * float(np.linalg.norm(j)) * 3.0)
            found += bool(len(e)) and float(np.linalg.norm(e - j, axis=1).min()) <= tol
    assert truth > 30
    assert found / truth >= 0.75, found / truth  # measured 0.88-0.92


# ---------------------------------------------------------------------------------------------
# the real Intel log


@pytest.fixture(scope="module")
def intel_scans():
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "carmen" / \
        "intel-corrected.log.gz"
    if not path.exists():
        pytest.skip(f"real data not found at {path}")
    carmen = pytest.importorskip("mcsmatch.io.carmen")
    return carmen.read_carmen(path).scans


def _visible_in(scan, q, margin=0.3):
    """Which points ``q`` (scan frame) lie inside the view, not behind ``scan``'s readings."""
    bearing = np.arctan2(q[:, 1], q[:, 0])
    j = np.round((bearing - scan.angles[0]) / scan.angular_resolution).astype(int)
    inside = (j >= 1) & (j < scan.n_beams - 1)
    r = np.where(scan.valid_mask, scan.ranges, np.inf)
    jj = np.clip(j, 1, scan.n_beams - 2)
    nearest = np.minimum(np.minimum(r[jj - 1], r[jj]), r[jj + 1])
    return inside & (nearest > np.linalg.norm(q, axis=1) - margin)


def _stability(scans, feats, pairs, radius=0.2, visible_only=False):
    """Fraction of points of scan a, mapped by the corrected relative pose, near a point of b."""
    hit = total = 0
    for a, b in pairs:
        pa, pb = feats[a].points, feats[b].points
        if not len(pa):
            continue
        T_b_a = scans[b].true_pose.inv() @ scans[a].true_pose
        q = T_b_a.apply(pa)
        if visible_only:
            q = q[_visible_in(scans[b], q)]
        total += len(q)
        if len(pb):
            hit += int(np.sum(np.linalg.norm(q[:, None] - pb[None], axis=2).min(axis=1) <= radius))
    return hit / total


@pytest.mark.slow
def test_intel_features_are_plentiful_and_stable(intel_scans):
    scans = intel_scans
    feats = [extract_features(s) for s in scans]
    n_pts = np.array([np.sum(f.point_kinds == PointKind.POINT) for f in feats])
    n_edg = np.array([np.sum(f.point_kinds == PointKind.EDGE) for f in feats])
    n_lin = np.array([f.n_lines for f in feats])
    # typical scan (measured means over the 910 scans): 4.17 points, 2.52 edges, 4.17 lines
    assert 3.5 <= n_pts.mean() <= 5.0 and 2.0 <= n_edg.mean() <= 3.2 and 3.5 <= n_lin.mean() <= 5.0
    assert np.mean(n_pts + n_edg >= 3) > 0.75  # the triad matcher needs three points: 0.85
    consecutive = [(k, k + 1) for k in range(len(scans) - 1)]
    stab = _stability(scans, feats, consecutive)
    assert stab >= 0.5, stab  # measured 0.60 (scans are 0.5-1 m apart, features leave the view)
    # restricted to the features scan k+1 should see (in its view, not occluded)
    visible = _stability(scans, feats, consecutive, visible_only=True)
    assert visible >= 0.7, visible  # measured 0.78
    # control: the same metric between scans about 30 keyframes apart (different places)
    far = [(k, k + 30) for k in range(0, len(scans) - 30, 3)]
    assert _stability(scans, feats, far) < 0.5 * stab  # measured 0.05
    # lines: the corrected pose maps most lines onto a line of the next scan
    ok = total = 0
    for a, b in consecutive:
        fa = feats[a].transformed(scans[b].true_pose.inv() @ scans[a].true_pose)
        fb = feats[b]
        for rho, alpha in zip(fa.line_rho, fa.line_alpha, strict=True):
            total += 1
            same = (np.cos(fb.line_alpha - alpha) > math.cos(math.radians(3))) & \
                (np.abs(fb.line_rho - rho) < 0.1)
            ok += bool(same.any())
    assert ok / total >= 0.6, ok / total  # measured 0.72


@pytest.mark.parametrize("mode", ["reading", "half_step"])
def test_mirrored_scan_gives_mirrored_features(rng, mode):
    # left/right symmetry of the whole pipeline: reversing the beam order (y -> -y) mirrors
    # every point and edge, and every line (alpha -> -alpha, same rho)
    scene = [((3.0, -6.0), (3.0, -0.7)), ((3.0, 0.2), (3.0, 6.0))] + room()
    s = make_scan(scene, [(1.5, -1.5, 0.05), (2.0, 2.5, 0.2)], rng=rng)
    r = s.ranges.copy()
    r[[40, 41, 200]] = np.inf  # dropouts
    r[300] = np.nan
    s = Scan(ranges=r, angles=s.angles)
    mirror = Scan(ranges=r[::-1], angles=-s.angles[::-1])
    p = ExtractionParams(edge_position=mode)
    fa, fb = extract_features(s, p), extract_features(mirror, p)
    assert fa.n_points == fb.n_points >= 4 and fa.n_lines == fb.n_lines >= 4
    np.testing.assert_allclose(fb.points[::-1] * [1, -1], fa.points, atol=1e-9)
    np.testing.assert_array_equal(fb.point_kinds[::-1], fa.point_kinds)
    np.testing.assert_allclose(fb.line_rho[::-1], fa.line_rho, atol=1e-9)
    np.testing.assert_allclose(np.cos(fb.line_alpha[::-1] + fa.line_alpha), 1.0, atol=1e-9)
