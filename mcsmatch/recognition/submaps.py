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
* :func:`align_views`: the odometry poses of the views refined by registering each view's raw
  endpoints on the views already placed (:func:`icp_pose`), kept only where the sensor-model
  score says the refined pose explains the beams better. Odometry over 4 m is *not* always
  accurate to centimetres: on CSAIL five scans of odometry are off by 0.36 m and 0.11 rad at
  the median (1.2 m and 0.34 rad at the 95th percentile; Intel 0.13 m / 0.05 rad, ACES
  0.10 m / 0.03 rad), and a place fused from such views gives its recognitions a pose that far
  off;
* :func:`check_views`: every registered view scored against the other views of its place with
  the sensor model; one that disagrees (a view fused askew by odometry that ICP could not pull
  back, e.g. freiburg-101's place p0, turned 0.14 rad) is re-registered from turned starting
  poses or dropped, so that the place is not recognised consistently wrong;
* :func:`fuse_features`: the features of the views in the place frame, duplicates merged (a
  point within ``merge_distance`` of one already kept, a line within ``merge_distance`` and
  ``merge_angle`` of one already kept, is the same feature seen again).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..features import FeatureSet
from ..geometry import Pose2D, wrap_angle
from ..scan import Scan

__all__ = ["SUBMAP_RADIUS", "SUBMAP_MIN_TURN", "SUBMAP_MAX_VIEWS", "VIEW_MIN_SCORE",
           "VIEW_KEEP_SCORE", "submap_members", "fuse_features", "align_views", "check_views",
           "icp_pose"]

#: Default stretch (m of path either side of the place scan): 4 m, the own-visit distance of the
#: issue's recall bound; odometry over 4 m drifts a few centimetres, well inside ``d_max``.
SUBMAP_RADIUS = 4.0
#: Default heading a view must add (rad): 60°, a third of a 180° laser's field of view, so that
#: views overlap but each adds unseen directions.
SUBMAP_MIN_TURN = math.radians(60.0)
#: Default cap on views per place: 6 covers 360° at 60° steps.
SUBMAP_MAX_VIEWS = 6

#: A registered view must score at least this (nats per beam in view, :mod:`mcsmatch.scoring`)
#: against the other views of its place (:func:`check_views`): 0.5, half the recognition
#: threshold (:data:`mcsmatch.recognition.DEFAULT_MIN_SCORE`, 1.0). Views 60° apart share only
#: part of their beams, so a correctly placed view often scores below 1.0 against the others
#: (0.6-0.9 for views placed within 0.01 rad of the corrected poses on freiburg-101 and CSAIL);
#: the views that score below 0.5 were the ones fused askew (freiburg-101: the three views off by
#: 0.05-0.14 rad, scores -0.04 to 0.12; CSAIL: views off by 0.2-0.58 rad score -0.6 to 0.3).
#: Chosen on the views of freiburg-101 and CSAIL against their corrected poses (docs/results.md,
#: "Submap views checked"), a property of the sensor model, not of one log.
VIEW_MIN_SCORE = 0.5
#: A view re-registered from a turned start (:func:`check_views`) is kept only when it then
#: scores at least this against the others: 1.0, the recognition threshold itself, since a search
#: over turns can find a chance fit that a single ICP from odometry would not (on CSAIL a view
#: re-registered to 0.65 was turned by pi).
VIEW_KEEP_SCORE = 1.0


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


def icp_pose(ref_points: NDArray[np.float64], query_points: NDArray[np.float64],
             T0: Pose2D, *, iterations: int = 15, start_gate: float = 1.0,
             end_gate: float = 0.2, min_pairs: int = 10) -> Pose2D | None:
    """Point-to-point ICP: ``T_ref_query`` refined from ``T0`` (nearest neighbours, KD-tree).

    Parameters
    ----------
    ref_points, query_points : ndarray, shape (n, 2), (m, 2)
        Raw endpoints in their own frames (m).
    T0 : Pose2D
        Starting pose of the query frame in the ref frame.
    iterations : int
        Rounds; the pairing gate shrinks linearly from ``start_gate`` to ``end_gate`` (m), so
        the first rounds pull in a pose up to about a metre off and the last ones keep only
        close pairs.
    min_pairs : int
        Fewer pairs within the gate stop the refinement (``None`` when it stops at the start).

    Returns
    -------
    Pose2D or None

    Notes
    -----
    O(iterations * m log n). The caller judges the result (:func:`align_views` keeps it only
    when the sensor-model score improves).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> ref = rng.uniform(-5, 5, (200, 2))
    >>> T = Pose2D(0.3, -0.2, 0.08)
    >>> query = T.inv().apply(ref)
    >>> icp_pose(ref, query, Pose2D()).isclose(T, atol=1e-6, atol_theta=1e-6)
    True
    """
    from scipy.spatial import cKDTree

    from ..pose import fit_rigid_transform

    if ref_points.shape[0] < min_pairs or query_points.shape[0] < min_pairs:
        return None
    tree = cKDTree(ref_points)
    T = T0
    for k in range(iterations):
        gate = start_gate + (end_gate - start_gate) * k / max(iterations - 1, 1)
        q = T.apply(query_points)
        d, j = tree.query(q, distance_upper_bound=gate)
        ok = np.isfinite(d)
        if int(ok.sum()) < min_pairs:
            return None if k == 0 else T
        T_new = fit_rigid_transform(ref_points[j[ok]], query_points[ok])
        if T_new is None:
            return None if k == 0 else T
        step = T.inv() @ T_new
        T = T_new
        if step.distance < 1e-4 and abs(step.theta) < 1e-5 and gate <= end_gate + 1e-9:
            break
    return T


def align_views(views: Sequence[tuple[Scan, Pose2D]], *, max_shift: float = 0.5,
                max_turn: float = 0.35) -> list[Pose2D]:
    """The views' poses in the place frame, each refined on the views placed before it.

    ``views`` are ``(scan, T_place_view)`` with the place's own scan first (identity, kept). For
    every later view, :func:`icp_pose` registers its endpoints on the endpoints of the views
    already placed, starting from the odometry pose; the refined pose is kept when its
    sensor-model score (:func:`mcsmatch.scoring.score_views` against those views) beats the
    odometry pose's by at least 0.02 nats per beam and moves it by at most ``max_shift`` (m) and
    ``max_turn`` (rad), else the odometry pose stays. The limits are about the 95th percentile
    of the odometry's error over such a stretch on the worst log (CSAIL, 0.6 m and 0.42 rad):
    a larger step is more often ICP sliding along a corridor than odometry that far off.
    O(V^2 n log n) for V views of n beams.
    """
    from ..scoring import RangeImage, score_views

    out: list[Pose2D] = []
    placed: list[tuple[Any, Pose2D]] = []
    pts: list[NDArray[np.float64]] = []
    for k, (scan, T) in enumerate(views):
        img = RangeImage(scan)
        own = scan.points()
        if k == 0 or not pts or own.shape[0] == 0:
            out.append(T)
        else:
            ref = np.concatenate(pts)
            T_new = icp_pose(ref, own, T)
            step = None if T_new is None else T.inv() @ T_new
            if step is not None and step.distance <= max_shift and abs(step.theta) <= max_turn:
                s_old = score_views(placed, img, T).score
                s_new = score_views(placed, img, T_new).score
                if s_new >= s_old + 0.02:
                    T = T_new
            out.append(T)
        if own.shape[0]:
            placed.append((img, out[-1]))
            pts.append(out[-1].apply(own))
    return out


def check_views(views: Sequence[tuple[Scan, Pose2D]], *, min_score: float = VIEW_MIN_SCORE,
                keep_score: float = VIEW_KEEP_SCORE, max_turn: float = 0.3,
                turn_step: float = 0.05, max_shift: float = 0.5,
                sensor: Any = None) -> list[Pose2D | None]:
    """Check the registration of a place's views on each other; re-register or drop the odd ones.

    ``views`` are ``(scan, T_place_view)`` after :func:`align_views`, the place's own scan first
    (never dropped: it defines the place frame). Repeatedly the kept view scoring worst against
    the other kept views (:func:`mcsmatch.scoring.score_views`) is judged: at ``min_score`` or
    more all views agree and the check ends; below, the view is re-registered by ICP of its
    endpoints on the others' (:func:`icp_pose`) from its pose turned by every multiple of
    ``turn_step`` up to ``max_turn`` (rad; odometry that turns too far between two scans leaves
    a view turned, and ICP from the turned pose alone does not turn it back) and the best-scoring
    result within ``max_shift`` (m) of its pose is kept when it scores at least ``keep_score``;
    otherwise the view is dropped. The place model is built from the map run, whose odometry
    and scans are both allowed; no query's odometry is used.

    Parameters
    ----------
    views : sequence of (Scan, Pose2D)
    min_score, keep_score : float
        Nats per beam in view; :data:`VIEW_MIN_SCORE`, :data:`VIEW_KEEP_SCORE`.
    max_turn, turn_step, max_shift : float
        The re-registration's search: ±0.3 rad in 0.05 rad steps covers the odometry's turn error
        over a submap's few metres on the worst log (CSAIL, 0.34 rad at the 95th percentile);
        0.5 m is :func:`align_views`'s step limit.
    sensor : SensorModelParams, optional

    Returns
    -------
    list of Pose2D or None
        One per view: its (possibly re-registered) pose, ``None`` where it is dropped.

    Notes
    -----
    O(V^2) scores of V views, plus up to ``2 * max_turn / turn_step + 1`` ICP runs per odd view.

    Examples
    --------
    A room seen from its middle, and a second view of it placed 0.25 rad askew:

    >>> from mcsmatch.scan import Scan
    >>> ang = np.linspace(-math.pi / 2, math.pi / 2, 181)
    >>> def room(th):  # ranges to the walls of a 6 x 4 m room from its centre, heading th
    ...     a = ang + th
    ...     with np.errstate(divide="ignore"):
    ...         r = np.minimum(np.abs(3 / np.cos(a)), np.abs(2 / np.sin(a)))
    ...     return Scan(ranges=r, angles=ang)
    >>> views = [(room(0.0), Pose2D()), (room(1.2), Pose2D(0, 0, 1.2 + 0.25))]
    >>> T0, T1 = check_views(views)
    >>> T0 == Pose2D(), abs(T1.theta - 1.2) < 0.05
    (True, True)

    A view of something else (random ranges) cannot be registered and is dropped:

    >>> other = Scan(ranges=np.random.default_rng(1).uniform(0.5, 8.0, 181), angles=ang)
    >>> check_views([(room(0.0), Pose2D()), (other, Pose2D(0, 0, 1.0))])[1] is None
    True
    """
    from ..scoring import RangeImage, score_views

    poses: list[Pose2D | None] = [T for _, T in views]
    imgs = [RangeImage(s) if s.valid_mask.any() else None for s, _ in views]
    pts = [s.points() for s, _ in views]
    judged: set[int] = set()
    while True:
        kept = [k for k in range(len(views)) if poses[k] is not None and imgs[k] is not None]
        if len(kept) < 2:
            break
        worst, worst_score = -1, math.inf
        for k in kept:
            if k == 0 or k in judged:
                continue
            others = [(imgs[j], poses[j]) for j in kept if j != k]
            sc = score_views(others, imgs[k], poses[k], sensor).score
            if sc < worst_score:
                worst, worst_score = k, sc
        if worst < 0 or worst_score >= min_score:
            break
        judged.add(worst)
        T = poses[worst]
        others = [(imgs[j], poses[j]) for j in kept if j != worst]
        ref = np.concatenate([poses[j].apply(pts[j]) for j in kept if j != worst])
        best, best_T = -math.inf, None
        n = int(round(max_turn / turn_step))
        turns = sorted(np.arange(-n, n + 1) * turn_step, key=abs)  # ties keep the smallest turn
        for d in turns:
            T1 = icp_pose(ref, pts[worst], T @ Pose2D(0.0, 0.0, float(d)))
            if T1 is None or (T.inv() @ T1).distance > max_shift:
                continue
            sc = score_views(others, imgs[worst], T1, sensor).score
            if sc > best:
                best, best_T = sc, T1
        poses[worst] = best_T if best >= keep_score else None
    return poses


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
