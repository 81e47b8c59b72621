"""Tests of the Victoria Park reader (mcsmatch.io.victoria_park)."""

from __future__ import annotations

import math
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from mcsmatch.errors import LogFormatError
from mcsmatch.features import PointKind
from mcsmatch.geometry import Pose2D
from mcsmatch.io import read_victoria_park
from mcsmatch.io.victoria_park import (
    MAX_RANGE,
    VehicleModel,
    integrate_dead_reckoning,
    read_laser,
)

ROOT = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "victoria_park"


@pytest.fixture(scope="module")
def vp():
    if not (ROOT / "victoria_park_ascii.zip").exists():
        pytest.skip(f"real dataset not available: {ROOT}")
    return read_victoria_park(ROOT)


# ----------------------------------------------------------------------------------------------
# real data
# ----------------------------------------------------------------------------------------------
def test_scans_shape_angles_times(vp):
    scans = vp.scans
    assert len(scans) == 7230 and len(vp.tree_features) == 7230 == len(vp.tree_diameters)
    s = scans[0]
    assert s.n_beams == 361
    deg = np.degrees(s.angles)
    assert deg[0] == pytest.approx(-90.0) and deg[180] == pytest.approx(0.0)
    assert deg[-1] == pytest.approx(90.0)
    assert scans[0].timestamp == pytest.approx(0.852) and scans[-1].timestamp == pytest.approx(
        1545.182)
    t = np.array([x.timestamp for x in scans])
    assert np.all(np.diff(t) > 0)
    assert np.median(np.diff(t)) == pytest.approx(0.214, abs=0.002)
    assert [x.index for x in scans[:3]] == [0, 1, 2]
    assert all(x.true_pose is None and x.odometry is not None for x in scans[::500])


def test_no_return_code_is_no_return(vp):
    r = np.concatenate([s.ranges for s in vp.scans[::20]])
    nr = np.concatenate([s.no_return_mask for s in vp.scans[::20]])
    assert np.array_equal(nr, r >= MAX_RANGE)
    codes = np.isin(r[nr], [81.83, 81.87, 81.89, 81.91])
    assert codes.mean() > 0.999  # the no-return codes, hardly any 80..81.8 m reading
    assert np.mean(r == 81.91) == pytest.approx(0.77, abs=0.02)  # PROVENANCE: 77% are 81.91
    assert 0.75 < nr.mean() < 0.9


def test_tree_detections_lie_on_laser_returns_of_their_scan(vp):
    """The bearing convention: a detection coincides with a laser return within 0.5 m."""
    near, near_mirrored, total = 0, 0, 0
    for scan, trees in zip(vp.scans[::7], vp.tree_features[::7], strict=True):
        if trees.n_points == 0:
            continue
        pts = scan.points()
        assert pts.shape[0] > 0
        d = np.linalg.norm(trees.points[:, None, :] - pts[None, :, :], axis=2).min(axis=1)
        mirrored = trees.points * np.array([1.0, -1.0])  # the other bearing convention
        dm = np.linalg.norm(mirrored[:, None, :] - pts[None, :, :], axis=2).min(axis=1)
        near += int(np.sum(d < 0.5))
        near_mirrored += int(np.sum(dm < 0.5))
        total += trees.n_points
    assert total > 5000
    assert near / total > 0.95
    assert near_mirrored / total < 0.2


def test_tree_features_kinds_and_counts(vp):
    n = sum(f.n_points for f in vp.tree_features)
    # measurements.dat holds 52974 rows; 182 belong to the 19 scans LASER.txt lacks
    assert n == 52792
    assert all(f.n_lines == 0 for f in vp.tree_features[::100])
    kinds = np.concatenate([f.point_kinds for f in vp.tree_features[::50]])
    assert np.all(kinds == PointKind.POINT)
    diam = np.concatenate(vp.tree_diameters)
    assert diam.size == n and np.all(diam > 0) and np.median(diam) < 1.0
    # every detection is in front of the laser (the sensor sees -90..+90 degrees)
    pts = np.concatenate([f.points for f in vp.tree_features[::10]])
    assert np.all(pts[:, 0] > -1e-9)


def test_dead_reckoning_tracks_gps_early_in_the_run(vp):
    """The vehicle model (and its steering sign) agrees with GPS over the first 100 s."""
    gps_path = ROOT / "rfs_slam_derived" / "gps.dat"
    gps = np.loadtxt(gps_path)  # t, x, y in the dead-reckoning start frame
    t, poses = vp.dead_reckoning
    assert poses.shape == (t.size, 3) and t.size == 61945
    assert t[0] == pytest.approx(21.940 - 20.967)
    early = gps[(gps[:, 0] > 5) & (gps[:, 0] < 100)]
    x = np.interp(early[:, 0], t, poses[:, 0])
    y = np.interp(early[:, 0], t, poses[:, 1])
    err = np.hypot(x - early[:, 1], y - early[:, 2])
    assert np.median(err) < 3.0
    travelled = np.hypot(np.diff(x), np.diff(y)).sum()
    assert travelled > 50.0  # the check covers real motion
    # steering with the wrong sign would turn the other way
    mirrored = np.hypot(x - early[:, 1], -y - early[:, 2])
    assert np.median(mirrored) > 3 * np.median(err)


def test_odometry_is_consistent_with_consecutive_tree_detections(vp):
    """Trees of scan k+1, moved by the dead-reckoning motion, land on the trees of scan k."""
    scans, feats = vp.scans, vp.tree_features

    def median_miss(mirror: bool) -> float:
        out = []
        for k in range(0, len(scans) - 1, 5):
            fa, fb = feats[k], feats[k + 1]
            if fa.n_points == 0 or fb.n_points == 0:
                continue
            T = scans[k].odometry.inv() @ scans[k + 1].odometry
            if mirror:
                T = Pose2D(T.x, -T.y, -T.theta)
            q = T.apply(fb.points)
            out.append(np.median(np.linalg.norm(q[:, None] - fa.points[None], axis=2).min(1)))
        return float(np.median(out))

    good, bad = median_miss(False), median_miss(True)
    assert good < 0.25
    assert bad > 3 * good


def test_start_and_max_scans_select_a_window(vp):
    part = read_victoria_park(ROOT, start=100, max_scans=5)
    assert [s.index for s in part.scans] == list(range(100, 105))
    for a, b in zip(part.scans, vp.scans[100:105], strict=True):
        assert np.array_equal(a.ranges, b.ranges) and a.timestamp == b.timestamp
        assert a.odometry.isclose(b.odometry, atol=1e-9, atol_theta=1e-9)
    for fa, fb in zip(part.tree_features, vp.tree_features[100:105], strict=True):
        assert np.allclose(fa.points, fb.points)
    assert read_victoria_park(ROOT, start=7230).scans == []
    assert len(read_victoria_park(ROOT, start=7225, max_scans=100).scans) == 5


# ----------------------------------------------------------------------------------------------
# model and errors, without the data set
# ----------------------------------------------------------------------------------------------
def test_vehicle_model_straight_and_circle():
    t = np.arange(0.0, 10.0, 0.001)
    straight = integrate_dead_reckoning(t, np.full(t.size, 2.0), np.zeros(t.size))
    assert straight[-1] == pytest.approx([2.0 * t[-1], 0.0, 0.0], abs=1e-9)
    # constant steering: heading rate v_c tan(alpha) / L with v_c = v_e / (1 - tan(alpha) H / L)
    m = VehicleModel()
    alpha, v_e = 0.1, 3.0
    poses = integrate_dead_reckoning(t, np.full(t.size, v_e), np.full(t.size, alpha), m)
    v_c = v_e / (1 - math.tan(alpha) * m.H / m.L)
    omega = v_c * math.tan(alpha) / m.L
    assert poses[-1, 2] == pytest.approx(omega * t[-1], rel=1e-9)
    # the laser moves on a circle of radius sqrt((R - b)^2 + a^2)... about the turn centre,
    # which lies at distance R = L / tan(alpha) left of the rear axle
    R = m.L / math.tan(alpha)
    centre = np.array([-m.a, R - m.b])  # in the start laser frame (laser a ahead, b left)
    radius = np.linalg.norm(poses[:, :2] - centre, axis=1)
    assert np.ptp(radius) < 1e-2 * radius.mean()
    assert radius.mean() == pytest.approx(math.hypot(m.a, R - m.b), rel=1e-3)


def test_vehicle_model_rejects_bad_input():
    with pytest.raises(LogFormatError, match="differ in length"):
        integrate_dead_reckoning(np.zeros(3), np.zeros(2), np.zeros(3))
    with pytest.raises(LogFormatError, match="backwards"):
        integrate_dead_reckoning(np.array([0.0, 2.0, 1.0]), np.zeros(3), np.zeros(3))
    with pytest.raises(LogFormatError, match="non-finite"):
        integrate_dead_reckoning(np.arange(3.0), np.array([0, np.nan, 0]), np.zeros(3))
    assert integrate_dead_reckoning(np.zeros(0), np.zeros(0), np.zeros(0)).shape == (0, 3)


def test_missing_and_corrupt_files(tmp_path):
    with pytest.raises(LogFormatError, match="not a Victoria Park directory"):
        read_victoria_park(tmp_path / "nowhere")
    with pytest.raises(LogFormatError, match="missing Victoria Park file"):
        read_victoria_park(tmp_path)
    bad = tmp_path / "bad.zip"
    with zipfile.ZipFile(bad, "w") as z:
        z.writestr("LASER.txt", "0.1\t" + "\t".join(["1.0"] * 360))  # 361 numbers, not 362
    with pytest.raises(LogFormatError, match="multiple of 362"):
        read_laser(bad)
    with zipfile.ZipFile(bad, "w") as z:
        z.writestr("LASER.txt", "0.1\t" + "\t".join(["1.0"] * 200) + "\tx\t" + "\t".join(
            ["1.0"] * 160))
    with pytest.raises(LogFormatError, match="non-numeric"):
        read_laser(bad)
    with zipfile.ZipFile(bad, "w") as z:
        z.writestr("OTHER.txt", "1")
    with pytest.raises(LogFormatError, match="LASER.txt"):
        read_laser(bad)
    (tmp_path / "junk.zip").write_bytes(b"not a zip")
    with pytest.raises(LogFormatError, match="junk.zip"):
        read_laser(tmp_path / "junk.zip")
    with pytest.raises(ValueError, match="start"):
        read_victoria_park(tmp_path, start=-1)


def test_small_synthetic_root(tmp_path):
    """A hand-made root: two scans, one tree each, known dead reckoning."""
    if not (ROOT / "acfr_mat" / "aa3_dr.mat").exists():
        pytest.skip("real dataset not available")
    root = tmp_path / "vp"
    (root / "acfr_mat").mkdir(parents=True)
    (root / "rfs_slam_derived").mkdir()
    shutil.copy(ROOT / "acfr_mat" / "aa3_dr.mat", root / "acfr_mat" / "aa3_dr.mat")
    ranges = np.full((2, 361), 81.91)
    ranges[0, 180] = 10.0  # straight ahead
    ranges[1, 270] = 5.0  # 45 degrees left
    rows = np.column_stack([[0.852, 1.066], ranges])
    with zipfile.ZipFile(root / "victoria_park_ascii.zip", "w") as z:
        z.writestr("LASER.txt", "\t\t" + "\t".join(f"{v:g}" for v in rows.ravel()))
    (root / "rfs_slam_derived" / "measurements.dat").write_text(
        "0.852 10.15 1.5707963 0.3\n1.066 5.1 2.3561945 0.2\n99.0 3.0 1.0 0.1\n")
    vp = read_victoria_park(root)
    assert len(vp.scans) == 2
    assert vp.tree_features[0].points == pytest.approx(np.array([[10.15, 0.0]]), abs=1e-6)
    c = 5.1 / math.sqrt(2)
    assert vp.tree_features[1].points == pytest.approx(np.array([[c, c]]), abs=1e-6)
    assert vp.tree_diameters[1].tolist() == [0.2]
    assert vp.scans[1].points() == pytest.approx(np.array([[5 / math.sqrt(2)] * 2]), abs=1e-9)
    # before the first DR sample (0.973 s) the pose is held at the start
    assert vp.scans[0].odometry == Pose2D(0.0, 0.0, 0.0)
