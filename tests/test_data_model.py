import math

import numpy as np
import pytest

from mcsmatch import FeatureSet, PointKind, Pose2D, Scan, ScanError


def test_scan_reading_classes():
    s = Scan.from_fov([1.0, np.nan, np.inf, 30.0, 0.01, 2.0], fov=math.pi, max_range=30.0,
                      min_range=0.02)
    assert s.valid_mask.tolist() == [True, False, False, False, False, True]
    assert s.no_return_mask.tolist() == [False, False, True, True, False, False]
    assert s.unknown_mask.tolist() == [False, True, False, False, True, False]
    assert s.points().shape == (2, 2)
    np.testing.assert_allclose(s.angles[[0, -1]], [-math.pi / 2, math.pi / 2])


def test_scan_is_read_only_and_validated():
    s = Scan.from_fov([1.0, 2.0, 3.0])
    with pytest.raises(ValueError):
        s.ranges[0] = 5.0
    with pytest.raises(ScanError, match="differ in length"):
        Scan(ranges=[1.0, 2.0], angles=[0.0])
    with pytest.raises(ScanError, match="increasing"):
        Scan(ranges=[1.0, 2.0], angles=[0.1, 0.0])
    with pytest.raises(ScanError, match="negative"):
        Scan.from_fov([1.0, -2.0])
    with pytest.raises(ScanError, match="finite"):
        Scan(ranges=[1.0], angles=[np.nan])


def test_scan_carries_poses():
    s = Scan.from_fov([1.0], odometry=(1, 2, 3), true_pose=Pose2D(0, 0, 1))
    assert isinstance(s.odometry, Pose2D) and s.odometry.x == 1.0
    assert s.with_poses(true_pose=Pose2D(5, 0, 0)).true_pose.x == 5.0


def test_empty_scan_is_valid():
    s = Scan.from_fov([])
    assert s.n_beams == 0 and s.points().shape == (0, 2)


def test_feature_set_from_points_and_transform():
    fs = FeatureSet.from_points([[1.0, 0.0], [0.0, 2.0]], kinds=[PointKind.POINT, PointKind.EDGE])
    assert (fs.n_points, fs.n_lines) == (2, 0)
    T = Pose2D(1.0, 1.0, math.pi / 2)
    np.testing.assert_allclose(fs.transformed(T).points, T.apply(fs.points))
    with pytest.raises(ValueError):
        fs.points[0, 0] = 3.0


def test_line_transform_keeps_signed_distances_invariant(rng):
    # a line 2 m ahead (normal +x), a point 0.5 m in front of it (sensor side)
    fs = FeatureSet.from_arrays(points=[[1.5, 0.3]], line_rho=[2.0], line_alpha=[0.0])
    signed = fs.line_rho[0] - fs.points[0] @ fs.line_normals[0]
    for _ in range(10):
        T = Pose2D(*rng.uniform(-5, 5, 2), rng.uniform(-math.pi, math.pi))
        ft = fs.transformed(T)
        assert math.isclose(ft.line_rho[0] - ft.points[0] @ ft.line_normals[0], signed,
                            abs_tol=1e-9)
        # the segment end points still lie on the transformed line
        ends = ft.line_endpoints[0]
        np.testing.assert_allclose(ends @ ft.line_normals[0], ft.line_rho[0], atol=1e-9)


def test_feature_set_validation():
    with pytest.raises(ScanError, match="finite"):
        FeatureSet.from_points([[np.nan, 0.0]])
    with pytest.raises(ScanError, match="shape"):
        FeatureSet.from_points([[1.0, 2.0, 3.0]])
    with pytest.raises(ScanError, match="PointKind"):
        FeatureSet.from_points([[1.0, 2.0]], kinds=[7])
    assert FeatureSet.from_points(np.empty((0, 2))).n_features == 0
