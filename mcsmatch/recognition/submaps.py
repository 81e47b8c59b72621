"""Submap places: the scans of a short stretch of a run fused by odometry into one place (issue 9).

A 180° laser facing away from a place shares almost nothing with it. Seed 001 (§III.A) turns the
robot by 180° to make 360° scans; a run that drives through a place and turns there (a room, a
corner, a dead end) records the same thing over a few metres of path. A **submap place** keeps
the member scans of that stretch with their poses in the place frame, ``T_place_view``, from the
odometry between them (locally accurate: a few metres of odometry drift centimetres), and the
union of their features, so that it can be recognised from any direction one of its views faced.

* :func:`submap_members`: which scans of the run around a place scan become its views (within
  ``radius`` metres of path, and only those that add a heading: at least ``min_turn`` away from
  every view kept, up to ``max_views``);
* :func:`fuse_features`: the features of the views in the place frame, duplicates merged (a
  point within ``merge_distance`` of one already kept, a line within ``merge_distance`` and
  ``merge_angle`` of one already kept, is the same feature seen again).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..features import FeatureSet
from ..geometry import Pose2D, wrap_angle
from ..scan import Scan

__all__ = ["SUBMAP_RADIUS", "SUBMAP_MIN_TURN", "SUBMAP_MAX_VIEWS", "submap_members",
           "fuse_features"]

#: Default stretch (m of path either side of the place scan): 4 m, the own-visit distance of the
#: issue's recall bound; odometry over 4 m drifts a few centimetres, well inside ``d_max``.
SUBMAP_RADIUS = 4.0
#: Default heading a view must add (rad): 60°, a third of a 180° laser's field of view, so that
#: views overlap but each adds unseen directions.
SUBMAP_MIN_TURN = math.radians(60.0)
#: Default cap on views per place: 6 covers 360° at 60° steps.
SUBMAP_MAX_VIEWS = 6


def _poses(scans: Sequence[Scan]) -> list[Pose2D | None]:
    from .selection import run_poses

    return run_poses(scans)


def submap_members(scans: Sequence[Scan], index: int, *, lengths: Sequence[float],
                   radius: float = SUBMAP_RADIUS, min_turn: float = SUBMAP_MIN_TURN,
                   max_views: int = SUBMAP_MAX_VIEWS) -> list[int]:
    """Scan positions of the views of the place at ``index`` (itself first).

    Candidates are the scans within ``radius`` metres of path (``lengths``, cumulative path length
    of every scan) on either side, taken nearest first; one is kept when its heading (odometry,
    else true pose) is at least ``min_turn`` away from every view kept. O(scans in the stretch *
    views).

    Examples
    --------
    >>> scans = [Scan.from_fov([1.0] * 3, odometry=Pose2D(0.1 * i, 0.0, 0.35 * i))
    ...          for i in range(10)]
    >>> submap_members(scans, 0, lengths=[0.1 * i for i in range(10)], radius=1.0)
    [0, 3, 6, 9]
    """
    if not radius >= 0 or not min_turn >= 0 or max_views < 1:
        raise ValueError("radius and min_turn must be >= 0, max_views >= 1")
    L = np.asarray(lengths, dtype=float)
    poses = _poses(scans)
    if poses[index] is None:
        return [index]
    near = np.nonzero(np.abs(L - L[index]) <= radius)[0]
    order = sorted((int(j) for j in near if j != index), key=lambda j: abs(L[j] - L[index]))
    kept = [index]
    for j in order:
        if len(kept) >= max_views:
            break
        if poses[j] is None or not scans[j].valid_mask.any():
            continue
        th = poses[j].theta
        if all(abs(float(wrap_angle(th - poses[k].theta))) >= min_turn for k in kept):
            kept.append(j)
    return kept


def fuse_features(parts: Sequence[tuple[FeatureSet, Pose2D]], *, merge_distance: float = 0.2,
                  merge_angle: float = math.radians(5.0)) -> FeatureSet:
    """The union of several views' features in one frame, repeated features merged.

    ``parts`` are ``(features, T_place_view)`` pairs, the first kept whole. A point of a later
    view is dropped when it lies within ``merge_distance`` (m) of a point of an earlier view; a
    line when a line of an earlier view has its normal within ``merge_angle`` (rad) and its
    offset within ``merge_distance`` (a wall seen again). O(F^2) for F features.
    """
    pts, kinds = [], []
    rho, alpha, ends, resid, npts = [], [], [], [], []
    for feats, T in parts:
        f = feats.transformed(T)
        # compare with the features of the earlier views only (one view's own features, such as
        # two segments of one wall, are all kept)
        kept_pts = np.asarray(pts, float).reshape(-1, 2)
        kept_rho, kept_alpha = np.asarray(rho, float), np.asarray(alpha, float)
        for k in range(f.n_points):
            p = f.points[k]
            if len(kept_pts) and np.min(np.hypot(*(kept_pts - p).T)) < merge_distance:
                continue
            pts.append(p)
            kinds.append(int(f.point_kinds[k]))
        for k in range(f.n_lines):
            a, r = float(f.line_alpha[k]), float(f.line_rho[k])
            if len(kept_alpha) and np.any((np.abs(wrap_angle(kept_alpha - a)) < merge_angle)
                                          & (np.abs(kept_rho - r) < merge_distance)):
                continue
            rho.append(r)
            alpha.append(a)
            ends.append(f.line_endpoints[k])
            resid.append(float(f.line_residual[k]))
            npts.append(int(f.line_n_points[k]))
    return FeatureSet.from_arrays(
        points=np.asarray(pts, float).reshape(-1, 2), point_kinds=np.asarray(kinds, int),
        line_rho=np.asarray(rho, float), line_alpha=np.asarray(alpha, float),
        line_endpoints=np.asarray(ends, float).reshape(-1, 2, 2),
        line_residual=np.asarray(resid, float), line_n_points=np.asarray(npts, int))
