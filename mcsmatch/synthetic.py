"""Synthetic feature scenes with a known relative pose, for tests, benchmarks and experiments.

A scene is two feature sets of the same layout seen from two poses: the *ref* set and the *query*
set, where a chosen fraction of each set are outliers (features the other scan does not have, like
the paper's dynamic objects, occlusions and false features). The inlier correspondences are known,
so matchers can be checked against the truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .features import FeatureSet, PointKind
from .geometry import Pose2D

__all__ = ["Scene", "random_scene"]


@dataclass(frozen=True, eq=False)
class Scene:
    """Two feature sets and the truth relating them.

    Attributes
    ----------
    ref, query : FeatureSet
        Each in its own sensor frame.
    T_ref_query : Pose2D
        True pose of the query sensor in the ref frame (maps query-frame points into the ref frame).
    correspondences : ndarray, shape (K, 2)
        True ``[ref_index, query_index]`` pairs (combined feature indices: points, then lines).
    """

    ref: FeatureSet
    query: FeatureSet
    T_ref_query: Pose2D
    correspondences: NDArray[np.int64]


def random_scene(
    n_features: int,
    *,
    outlier_ratio: float = 0.5,
    sigma: float = 0.03,
    extent: float = 20.0,
    n_lines: int = 0,
    line_sigma_angle: float = 0.005,
    max_rotation: float = math.pi,
    max_translation: float = 2.0,
    min_separation: float = 0.3,
    rng: np.random.Generator | int | None = None,
) -> Scene:
    """A random point (and optionally line) scene with a known relative pose.

    Parameters
    ----------
    n_features : int
        Number of point features in *each* scan (the benchmark's "30x30" is ``n_features=30``).
    outlier_ratio : float
        Fraction of each scan's points that are outliers (present in that scan only), in [0, 1].
    sigma : float
        Standard deviation (m) of the Gaussian noise added to each coordinate of every point.
    extent : float
        Side of the square (m) the points are drawn in, centred on the ref sensor.
    n_lines : int
        Number of line features shared by both scans (lines are never outliers here).
    line_sigma_angle : float
        Angular noise (rad) of the line normals; the offsets get ``sigma``.
    max_rotation, max_translation : float
        Bounds of the uniformly drawn relative pose (rad, m).
    min_separation : float
        Minimum distance (m) between drawn points, so that features stay distinguishable.
    rng : Generator or int, optional
        Random generator or seed.

    Returns
    -------
    Scene
        With the true correspondences; inliers are shuffled among outliers in both scans.

    Examples
    --------
    >>> s = random_scene(30, rng=1)
    >>> s.ref.n_points, s.query.n_points, len(s.correspondences)
    (30, 30, 15)
    """
    if n_features < 0:
        raise ValueError("n_features must be non-negative")
    if not 0.0 <= outlier_ratio <= 1.0:
        raise ValueError("outlier_ratio must be in [0, 1]")
    rng = np.random.default_rng(rng)
    n_in = int(round(n_features * (1.0 - outlier_ratio)))
    n_out = n_features - n_in
    total = n_in + 2 * n_out
    pts = _separated_points(total, extent, min_separation, rng)
    common, ref_only, query_only = pts[:n_in], pts[n_in:n_in + n_out], pts[n_in + n_out:]
    T = Pose2D(*(rng.uniform(-max_translation, max_translation, 2)),
               rng.uniform(-max_rotation, max_rotation))
    ref_world = np.vstack([common, ref_only])
    query_world = np.vstack([common, query_only])
    ref_perm = rng.permutation(n_features)
    query_perm = rng.permutation(n_features)
    ref_pts = ref_world[ref_perm] + rng.normal(0.0, sigma, (n_features, 2))
    query_pts = T.inv().apply(query_world[query_perm]) if n_features else query_world
    query_pts = query_pts + rng.normal(0.0, sigma, (n_features, 2))
    # inverse permutations: position of world point w in each scan
    ref_pos = np.argsort(ref_perm)
    query_pos = np.argsort(query_perm)
    corr = np.column_stack([ref_pos[:n_in], query_pos[:n_in]]).astype(np.int64)

    kinds = np.full(n_features, PointKind.POINT, dtype=np.int8)
    if n_lines:
        # lines seen from the same side by both sensors (a wall shows one face): rho > 0.5 m in
        # both frames, so the normals point away from both sensors
        alpha_w, rho_w = np.empty(0), np.empty(0)
        while alpha_w.size < n_lines:
            a = rng.uniform(-math.pi, math.pi, 4 * n_lines)
            r = rng.uniform(1.0, extent / 2.0, 4 * n_lines)
            rho_q = r - (np.cos(a) * T.x + np.sin(a) * T.y)
            keep = rho_q > 0.5
            alpha_w = np.concatenate([alpha_w, a[keep]])[:n_lines]
            rho_w = np.concatenate([rho_w, r[keep]])[:n_lines]
        ref_set = FeatureSet.from_arrays(
            points=ref_pts, point_kinds=kinds,
            line_rho=rho_w + rng.normal(0, sigma, n_lines),
            line_alpha=alpha_w + rng.normal(0, line_sigma_angle, n_lines),
        )
        lines_world = FeatureSet.from_arrays(line_rho=rho_w, line_alpha=alpha_w)
        lines_q = lines_world.transformed(T.inv())
        query_set = FeatureSet.from_arrays(
            points=query_pts, point_kinds=kinds,
            line_rho=lines_q.line_rho + rng.normal(0, sigma, n_lines),
            line_alpha=lines_q.line_alpha + rng.normal(0, line_sigma_angle, n_lines),
        )
        line_corr = np.column_stack([np.arange(n_lines) + n_features,
                                     np.arange(n_lines) + n_features])
        corr = np.vstack([corr, line_corr]).astype(np.int64)
    else:
        ref_set = FeatureSet.from_points(ref_pts, kinds)
        query_set = FeatureSet.from_points(query_pts, kinds)
    return Scene(ref=ref_set, query=query_set, T_ref_query=T, correspondences=corr)


def _separated_points(n: int, extent: float, min_sep: float,
                      rng: np.random.Generator) -> NDArray[np.float64]:
    """``n`` uniform points in a square of side ``extent``, ``min_sep`` apart (rejection)."""
    out = np.empty((0, 2))
    while out.shape[0] < n:
        cand = rng.uniform(-extent / 2.0, extent / 2.0, (2 * (n - out.shape[0]) + 4, 2))
        for p in cand:
            if out.shape[0] == n:
                break
            if out.shape[0] == 0 or np.min(np.hypot(*(out - p).T)) >= min_sep:
                out = np.vstack([out, p])
    return out
