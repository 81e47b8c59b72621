"""Relative pose from feature correspondences (§4 "relative pose calculation", step 2 and beyond).

The paper fits the pose to the three strongest triad mappings; mcsmatch fits it by least squares to
*all* verified correspondences, points and lines together:

* a point pair contributes ``p_ref - (R q + t)`` (2 residuals, metres);
* a line pair contributes its offset residual ``rho_ref - (rho_q + n_ref . t)`` (metres) and its
  angle residual ``wrap(alpha_ref - alpha_q - theta) * line_angle_scale`` (radians scaled to
  metres).

Point-only problems are solved in closed form (2D Kabsch/Umeyama with a proper rotation, so a
mirror image is never "fitted"); mixed problems start from the closed form (or from the lines) and
take a few Gauss-Newton steps. Complexity O(K) for K correspondences.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .features import FeatureSet
from .geometry import Pose2D, as_pose, wrap_angle

__all__ = ["fit_rigid_transform", "fit_pose", "pose_error", "alignment_residuals"]


def fit_rigid_transform(ref_points: ArrayLike, query_points: ArrayLike,
                        weights: ArrayLike | None = None) -> Pose2D | None:
    """Least-squares rigid transform ``T_ref_query`` with ``ref ≈ T.apply(query)``.

    Parameters
    ----------
    ref_points, query_points : array_like, shape (K, 2)
        Corresponding points (metres) in the ref and query frames.
    weights : array_like, shape (K,), optional
        Non-negative weights.

    Returns
    -------
    Pose2D or None
        ``None`` when fewer than two points (or all coincident) leave the rotation undetermined.

    Notes
    -----
    Closed form: the rotation angle is ``atan2`` of the cross/dot sums of the centred points, which
    is the 2D Kabsch solution restricted to proper rotations (det = +1). O(K).

    Examples
    --------
    >>> T = Pose2D(1.0, -2.0, 0.3)
    >>> q = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    >>> fit_rigid_transform(T.apply(q), q).isclose(T)
    True
    """
    p = np.asarray(ref_points, dtype=np.float64).reshape(-1, 2)
    q = np.asarray(query_points, dtype=np.float64).reshape(-1, 2)
    if p.shape != q.shape or p.shape[0] < 2:
        return None
    w = np.ones(p.shape[0]) if weights is None else np.asarray(weights, dtype=np.float64)
    wsum = w.sum()
    if not wsum > 0:
        return None
    pc = (w @ p) / wsum
    qc = (w @ q) / wsum
    dp, dq = p - pc, q - qc
    dot = np.sum(w * (dq[:, 0] * dp[:, 0] + dq[:, 1] * dp[:, 1]))
    cross = np.sum(w * (dq[:, 0] * dp[:, 1] - dq[:, 1] * dp[:, 0]))
    if math.hypot(dot, cross) < 1e-12:
        return None
    theta = math.atan2(cross, dot)
    c, s = math.cos(theta), math.sin(theta)
    t = pc - np.array([c * qc[0] - s * qc[1], s * qc[0] + c * qc[1]])
    return Pose2D(float(t[0]), float(t[1]), theta)


_NO_PAIRS = np.empty((0, 2), dtype=np.int64)
_NO_PAIRS.setflags(write=False)


def _split(corr: NDArray[np.int64], ref: FeatureSet, query: FeatureSet):
    if ref.n_lines == 0 and query.n_lines == 0:    # points only (the split below, shortcut)
        return corr, _NO_PAIRS
    ref_is_line = corr[:, 0] >= ref.n_points
    q_is_line = corr[:, 1] >= query.n_points
    if np.any(ref_is_line != q_is_line):
        raise ValueError("correspondences pair a point with a line")
    pts = corr[~ref_is_line]
    lines = corr[ref_is_line] - np.array([ref.n_points, query.n_points])
    return pts, lines


def fit_pose(ref: FeatureSet, query: FeatureSet, correspondences: ArrayLike, *,
             line_angle_scale: float = 5.0, iterations: int = 5) -> Pose2D | None:
    """Least-squares pose ``T_ref_query`` from point and line correspondences.

    Parameters
    ----------
    ref, query : FeatureSet
    correspondences : array_like, shape (K, 2)
        ``[ref_index, query_index]`` combined feature indices (points first, then lines).
    line_angle_scale : float
        Metres per radian weighting a line's angle residual against offset residuals.
    iterations : int
        Gauss-Newton steps for mixed point/line problems.

    Returns
    -------
    Pose2D or None
        ``None`` when the correspondences do not determine a pose (fewer than 2 points and fewer
        than 2 non-parallel lines, or one point and only parallel lines...).
    """
    corr = np.asarray(correspondences, dtype=np.int64).reshape(-1, 2)
    if corr.shape[0] == 0:
        return None
    pts, lines = _split(corr, ref, query)
    P = ref.points[pts[:, 0]]
    Q = query.points[pts[:, 1]]
    if lines.shape[0] == 0:
        return fit_rigid_transform(P, Q)
    a_r, a_q = ref.line_alpha[lines[:, 0]], query.line_alpha[lines[:, 1]]
    r_r, r_q = ref.line_rho[lines[:, 0]], query.line_rho[lines[:, 1]]
    init = fit_rigid_transform(P, Q) if P.shape[0] >= 2 else None
    if init is None:
        theta = math.atan2(np.mean(np.sin(a_r - a_q)), np.mean(np.cos(a_r - a_q)))
        n_r = np.column_stack([np.cos(a_r), np.sin(a_r)])
        # translation from line offsets (and the single point, if any)
        A = [n_r]
        b = [r_r - r_q]
        if P.shape[0] == 1:
            c, s = math.cos(theta), math.sin(theta)
            A.append(np.eye(2))
            b.append(P[0] - np.array([c * Q[0, 0] - s * Q[0, 1], s * Q[0, 0] + c * Q[0, 1]]))
        A_m, b_v = np.vstack(A), np.concatenate(b)
        if np.linalg.matrix_rank(A_m, tol=1e-3) < 2:
            return None
        t = np.linalg.lstsq(A_m, b_v, rcond=None)[0]
        init = Pose2D(float(t[0]), float(t[1]), theta)
    x = np.array(init.as_xytheta())
    n_r = np.column_stack([np.cos(a_r), np.sin(a_r)])
    # the Jacobian, rows: point residuals (x, y interleaved), line offsets, line angles; all
    # constant but the points' theta column, rewritten in place each step
    n_p2, n_l = 2 * P.shape[0], len(a_r)
    J = np.zeros((n_p2 + 2 * n_l, 3))
    J[0:n_p2:2, 0] = -1.0
    J[1:n_p2:2, 1] = -1.0
    J[n_p2:n_p2 + n_l, :2] = -n_r
    J[n_p2 + n_l:, 2] = -line_angle_scale
    for _ in range(iterations):
        c, s = math.cos(x[2]), math.sin(x[2])
        Rq = Q @ np.array([[c, s], [-s, c]])  # rows: R @ q
        J[:n_p2, 2] = -(Q @ np.array([[-s, c], [-c, -s]])).reshape(-1)  # -dR/dtheta @ q
        r = np.concatenate([(P - Rq - x[:2]).reshape(-1), r_r - (r_q + n_r @ x[:2]),
                            np.atleast_1d(wrap_angle(a_r - a_q - x[2])) * line_angle_scale])
        # Gauss-Newton on the 3x3 normal equations; a (near-)singular system means the
        # correspondences leave a direction free (e.g. only parallel lines and no point)
        H = J.T @ J
        eig = np.linalg.eigvalsh(H)
        if eig[0] <= 1e-9 * max(eig[-1], 1e-12):
            return None
        step = np.linalg.solve(H, -(J.T @ r))
        x = x + step
        if np.max(np.abs(step)) < 1e-10:
            break
    return Pose2D(float(x[0]), float(x[1]), float(x[2]))


def alignment_residuals(ref: FeatureSet, query: FeatureSet, correspondences: ArrayLike,
                        T_ref_query: Pose2D, *, line_angle_scale: float = 5.0
                        ) -> NDArray[np.float64]:
    """Per-correspondence misfit in metres: point distance, or line offset and angle misfit.

    Shape ``(K,)``. Lines use ``|rho_ref - rho_q'| + line_angle_scale * |alpha_ref - alpha_q'|``
    with the query line mapped into the ref frame (the weighting of :func:`fit_pose`).
    """
    corr = np.asarray(correspondences, dtype=np.int64).reshape(-1, 2)
    if ref.n_lines == 0:     # points only: the point branch below, without the masks
        d = ref.points[corr[:, 0]] - T_ref_query.apply(query.points[corr[:, 1]])
        return np.hypot(d[:, 0], d[:, 1])
    out = np.empty(corr.shape[0])
    is_line = corr[:, 0] >= ref.n_points
    pts = corr[~is_line]
    if pts.size:
        d = ref.points[pts[:, 0]] - T_ref_query.apply(query.points[pts[:, 1]])
        out[~is_line] = np.hypot(d[:, 0], d[:, 1])
    if np.any(is_line):
        rho_q, alpha_q, _ = query.lines_in(T_ref_query)
        li = corr[is_line] - np.array([ref.n_points, query.n_points])
        out[is_line] = (np.abs(ref.line_rho[li[:, 0]] - rho_q[li[:, 1]])
                        + line_angle_scale * np.abs(wrap_angle(ref.line_alpha[li[:, 0]]
                                                               - alpha_q[li[:, 1]])))
    return out


def pose_error(T_est: Pose2D | ArrayLike, T_true: Pose2D | ArrayLike) -> tuple[float, float]:
    """Translation (m) and absolute rotation (rad) discrepancy between two relative poses.

    The translation discrepancy is ``|t_est - t_true|`` — the paper's "distance discrepancy" of
    Figures 10 and 11 — and the rotation discrepancy is ``|wrap(theta_est - theta_true)|``. Both
    poses may be :class:`Pose2D` or ``(x, y, theta)`` sequences. This is also the odometry gate's
    measure (§6): a match passes when both values are within the gate.

    Examples
    --------
    >>> d, a = pose_error(Pose2D(1.0, 1.0, 0.1), (1.0, 0.0, -0.1))
    >>> round(d, 9), round(a, 9)
    (1.0, 0.2)
    """
    T_est, T_true = as_pose(T_est, "T_est"), as_pose(T_true, "T_true")
    dist = math.hypot(T_est.x - T_true.x, T_est.y - T_true.y)
    return dist, abs(float(wrap_angle(T_est.theta - T_true.theta)))
