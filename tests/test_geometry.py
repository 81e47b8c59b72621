import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mcsmatch import Pose2D, ScanError, wrap_angle

coord = st.floats(-100, 100, allow_nan=False)
angle = st.floats(-10, 10, allow_nan=False)
poses = st.builds(Pose2D, coord, coord, angle)


@given(poses, poses)
def test_compose_matches_matrix_product(a, b):
    np.testing.assert_allclose((a @ b).as_matrix(), a.as_matrix() @ b.as_matrix(), atol=1e-9)


@given(poses)
def test_inverse_round_trip(T):
    assert (T @ T.inv()).isclose(Pose2D.identity(), atol=1e-9, atol_theta=1e-9)
    assert Pose2D.from_matrix(T.as_matrix()).isclose(T, atol=1e-9, atol_theta=1e-9)
    assert Pose2D.from_xytheta(T.as_xytheta()) == T


@given(poses, st.lists(st.tuples(coord, coord), min_size=1, max_size=5))
def test_apply_then_inverse_restores_points(T, pts):
    p = np.array(pts)
    np.testing.assert_allclose(T.inv().apply(T.apply(p)), p, atol=1e-8)
    # distances are preserved by a rigid transform
    q = T.apply(p)
    np.testing.assert_allclose(np.linalg.norm(q - q[0], axis=1), np.linalg.norm(p - p[0], axis=1),
                               atol=1e-8)


def test_frames_naming_convention():
    T_world_a = Pose2D(1.0, 2.0, math.pi / 2)
    T_world_b = Pose2D(1.0, 3.0, math.pi / 2)
    T_a_b = T_world_b.relative_to(T_world_a)
    # b is 1 m ahead of a (a faces +y in the world)
    assert T_a_b.isclose(Pose2D(1.0, 0.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(T_world_a.apply(T_a_b.apply([[0.0, 0.0]])), [[1.0, 3.0]])


def test_wrap_angle_range():
    a = wrap_angle(np.array([math.pi, -math.pi, 3 * math.pi, 0.1]))
    assert np.all(a >= -math.pi) and np.all(a < math.pi)
    assert math.isclose(wrap_angle(2 * math.pi + 0.1), 0.1)


def test_bad_pose_input():
    with pytest.raises(ScanError, match="finite"):
        Pose2D(float("nan"), 0, 0)
    with pytest.raises(ScanError, match="3x3"):
        Pose2D.from_matrix(np.eye(2))
    with pytest.raises(ScanError, match=r"\(N, 2\)"):
        Pose2D().apply(np.zeros((3, 3)))
