import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mcsmatch import FeatureSet, Pose2D
from mcsmatch.pose import fit_pose, fit_rigid_transform, pose_error
from mcsmatch.synthetic import random_scene


@settings(max_examples=50)
@given(st.floats(-10, 10), st.floats(-10, 10), st.floats(-math.pi, math.pi),
       st.integers(0, 2**31 - 1))
def test_rigid_fit_recovers_random_transform(x, y, theta, seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-10, 10, (6, 2))
    T = Pose2D(x, y, theta)
    est = fit_rigid_transform(T.apply(q), q)
    assert est is not None and est.isclose(T, atol=1e-7, atol_theta=1e-9)


def test_rigid_fit_never_reflects():
    q = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 1.0]])
    mirrored = q * np.array([1.0, -1.0])
    T = fit_rigid_transform(mirrored, q)
    # a proper rotation cannot map a triangle onto its mirror image: the residual stays large
    assert np.max(np.linalg.norm(T.apply(q) - mirrored, axis=1)) > 0.3


def test_degenerate_inputs_give_none():
    assert fit_rigid_transform(np.zeros((1, 2)), np.zeros((1, 2))) is None
    assert fit_rigid_transform(np.zeros((3, 2)), np.zeros((3, 2))) is None
    fs = FeatureSet.from_arrays(line_rho=[1.0, 2.0], line_alpha=[0.0, 0.0])
    # two parallel lines leave the translation along them free
    assert fit_pose(fs, fs, [[0, 0], [1, 1]]) is None


def test_points_and_lines_fit_within_noise():
    errs = []
    for seed in range(10):
        s = random_scene(12, outlier_ratio=0.0, sigma=0.02, n_lines=4, rng=seed)
        T = fit_pose(s.ref, s.query, s.correspondences)
        errs.append(pose_error(T, s.T_ref_query))
    d, a = np.array(errs).T
    assert np.median(d) < 0.03 and np.median(a) < 0.01


def test_lines_alone_fix_the_pose():
    s = random_scene(0, n_lines=4, sigma=0.0, line_sigma_angle=0.0, rng=4)
    T = fit_pose(s.ref, s.query, s.correspondences)
    assert T.isclose(s.T_ref_query, atol=1e-6, atol_theta=1e-8)
