"""Global localisation (the kidnapped robot): where am I in the whole map, with no prior pose?

Issue 11 item 3. A :class:`GlobalMap` holds the places of a whole run (every ``K``-th scan of a
log, with its corrected pose, or a saved map), their features in their own frames and all of
them together in the world frame, and a KD-tree index of the places' oriented-feature
descriptors. :class:`Localiser` localises a scan in it without any prior pose:

* ``single`` (:mod:`mcsmatch.matching.single`): the query is matched against the **whole map at
  once**, the map's features in the world frame being one big ref feature set. Candidate
  correspondences come from the KD-trees over the map's descriptors (built once), so the cost
  grows with the number of candidates kept (``max_hypotheses``), not with the number of places.
* ``mcs`` and ``triad``: they need a place to match against. The descriptor index shortlists
  ``n_shortlist`` places (votes of each query oriented feature's nearest map descriptors, plus
  each query point pair's); each shortlisted place is matched and the result with most verified
  features wins.

Every matcher's answer is then checked the same way, by the range-image sensor model
(:func:`mcsmatch.scoring.score_views`) against the ``n_views`` map scans nearest the estimated
pose: accepted when the score reaches ``min_score``. This is what keeps the false rate low in a
map of many look-alike offices: a wrong pose puts the query's readings where the map saw free
space (conflicts).

**The recent path** (:attr:`LocaliseParams.history`, default 16 m; a departure from "a scan",
explained there): a robot that is lost keeps driving. The scans of its last metres of odometry
path join the query: each proposes candidate poses of its own (computed once, when it was the
newest scan), and every pooled pose is fitted with the readings of the whole path. One 180° scan
of a symmetric corridor cannot tell the truth from the same corridor turned round or shifted
along its length; the path behind it usually can. **The path picks the place, the scan fixes
the pose** (:attr:`LocaliseParams.settle_turn`, :meth:`Localiser.settle`): the path's scans are
placed by odometry, which drifts, so the chosen pose is settled with the query scan's own
readings before it is scored and judged, unless the scan fits the path's pose about as well
(:attr:`LocaliseParams.settle_keep`: then a coin toss of the scan does not overrule the path).
A query that has no path (no odometry before it) is
judged by the scan alone, strictly (:attr:`LocaliseParams.nopath_min_fit`).

A localisation is **correct** when it is within 0.5 m and 0.2 rad of the query's true (corrected)
pose (the issue's definition); ``false`` when accepted but not correct.

**Cost.** Every fit of readings against the map reads rasters of the map's readings (built
once per map: the distance to the nearest reading, which one, and its :func:`likelihood_fit`
term; :func:`_padded`), the cells of all the moved readings of all the poses in one compiled
pass (``mcsmatch/matching/_raster.c``; numpy gives the same cells without it); an ICP round of
many poses is one more such pass (:meth:`GlobalMap.refine_many`). A query then costs its own
``single`` hypotheses (the largest part), the ICP of the pooled candidates with the path's
readings, the piecewise fits of the contenders on the longer path, and the sensor model:
``experiments/localise_profile.py LOG`` prints where the CPU time goes.
"""

from __future__ import annotations

import logging
import math
import time
import zipfile
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import MapFormatError, MCSMatchError
from .features import FeatureSet, OrientedFeatures
from .geometry import Pose2D
from .scan import Scan

logger = logging.getLogger(__name__)

__all__ = ["MapPlace", "GlobalMap", "LocaliseParams", "CandidatePose", "Localisation", "Localiser",
           "concatenate_features", "evaluate_localisation", "LOCALISE_MATCHERS",
           "plot_success_vs_distance", "plot_localisation_map", "mask_scan", "recent_path",
           "likelihood_fit", "query_paths", "query_tasks", "distinct_candidates", "path_pieces",
           "icp_refine", "different_answers"]

#: The matchers the localiser knows how to drive.
LOCALISE_MATCHERS = ("single", "mcs", "triad")
#: Beams with evidence (hit or conflict) a map scan must share with the query to be one of its
#: views: 20 of a scan's 180-361 (a wall segment); fewer is not a view of the same place.
_MIN_VIEW_EVIDENCE = 20
_MAP_VERSION = 1


def likelihood_fit(d: NDArray[np.float64], sigma: float) -> NDArray[np.float64]:
    """Per reading, ``exp(-d^2 / 2 sigma^2)`` for a distance ``d`` (m) to the nearest map
    reading, 0 beyond 4 sigma: the terms of every map fit here (and of
    :func:`mcsmatch.loops.path_fit`). Same shape as ``d``."""
    return np.where(d < 4 * sigma, np.exp(-0.5 * (np.minimum(d, 4 * sigma) / sigma) ** 2), 0.0)


def _icp_gate(k: int, iterations: int, sigma: float) -> float:
    """The pairing distance (m) of ICP round ``k``: 0.3 m shrinking to ``3 sigma``."""
    return max(3 * sigma, 0.3 * (1 - k / max(iterations - 1, 1)) + 3 * sigma * k
               / max(iterations - 1, 1))


def icp_refine(lookup, map_points: NDArray[np.float64], points: NDArray[np.float64],
               T: Pose2D, *, iterations: int = 8, sigma: float = 0.1) -> tuple[Pose2D, float]:
    """Point-to-point ICP of readings against map readings, with a shrinking pairing gate.

    ``lookup(xy)`` gives, for readings ``xy`` (n, 2) in the map frame, the distance to the
    nearest map reading and its index into ``map_points`` (m, 2) (a raster's
    :func:`_raster_lookup` or a KD-tree's ``query``; no reading within reach: an infinite
    distance). Round ``k`` pairs the readings within :func:`_icp_gate` (0.3 m shrinking to
    ``3 sigma``) and fits the rigid transform; a round that lowers the fit (the mean
    :func:`likelihood_fit`) is not taken and ends the refinement. Returns the refined pose (the
    given one if nothing improves it) and its fit. O(iterations n) look-ups.
    """
    from .pose import fit_rigid_transform

    def fit_of(T_: Pose2D):
        d, j = lookup(T_.apply(points))
        return float(likelihood_fit(d, sigma).mean()), d, j

    best_fit, d, j = fit_of(T)
    for k in range(iterations):
        ok = (d < _icp_gate(k, iterations, sigma)) & (j >= 0)
        if ok.sum() < 3:
            break
        T_new = fit_rigid_transform(map_points[j[ok]], points[ok])
        if T_new is None:
            break
        f_new, d_new, j_new = fit_of(T_new)
        if f_new < best_fit - 1e-9:
            break
        T, best_fit, d, j = T_new, f_new, d_new, j_new
    return T, best_fit


def _apply_many(xyt: NDArray[np.float64], points: NDArray[np.float64]
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``points`` (n, 2) under each pose ``xyt`` (P, 3): the x and y coordinates, (P, n) each."""
    c, s = np.cos(xyt[:, 2])[:, None], np.sin(xyt[:, 2])[:, None]
    return (c * points[:, 0] - s * points[:, 1] + xyt[:, :1],
            s * points[:, 0] + c * points[:, 1] + xyt[:, 1:2])


def _raster_lookup(grid, x: NDArray[np.float64], y: NDArray[np.float64], *,
                   nearest: bool = True) -> tuple[NDArray, NDArray | None]:
    """``grid.lookup`` (:class:`mcsmatch.matching.single._Grid`) of the points ``(x, y)`` (any
    shape), without stacking them: the same cells and values, on flat indices. The nearest map
    reading's index (-1 outside the raster) only when ``nearest``. O(size)."""
    cx = np.floor((x - grid.lo[0]) / grid.res + 0.5).astype(np.int64)
    cy = np.floor((y - grid.lo[1]) / grid.res + 0.5).astype(np.int64)
    nx, ny = grid.shape
    inside = (cx >= 0) & (cx < nx) & (cy >= 0) & (cy < ny)
    flat = np.where(inside, cx * ny + cy, 0)
    d = np.where(inside, grid.dist.ravel().take(flat), np.inf)
    j = np.where(inside, grid.nearest.ravel().take(flat), -1) if nearest else None
    return d, j


def _padded(grid, sigma: float) -> tuple[NDArray[np.float32], NDArray[np.int32],
                                          NDArray[np.float32]]:
    """The map raster's distances, nearest readings and :func:`likelihood_fit` terms as
    :meth:`~mcsmatch.matching.single._Grid.derived` rasters (padded by one cell, flat: what
    :meth:`~mcsmatch.matching.single._Grid.cells_of` indexes), each built once per map.

    The pad holds what :func:`_raster_lookup` gives outside the raster: an infinite distance,
    nearest -1 and a likelihood term of 0. The likelihood raster is :func:`likelihood_fit` of
    the float32 distances, the same elementwise arithmetic the look-up then did on each
    gathered distance, so a gathered term equals the term computed after the gather
    (``tests/test_localisation_speed.py`` checks it on a real map). The nearest readings are
    stored as int32 (a map has far fewer than 2^31 readings), the same indices.
    """
    dist = grid.derived(("localise-dist",), lambda: grid.dist, np.float32(np.inf))
    near = grid.derived(("localise-nearest",), lambda: grid.nearest.astype(np.int32), -1)
    like = grid.derived(("localise-likelihood", type(sigma), sigma),
                        lambda: likelihood_fit(grid.dist, sigma), np.float32(0.0))
    return dist, near, like


#: The identity as the (1, 3) pose array of :meth:`~mcsmatch.matching.single._Grid.cells_of`:
#: ``1 * x - 0 * y + 0`` is ``x`` exactly, so the cells are those of the points themselves.
_IDENTITY = np.zeros((1, 3))


def _spun(poses: Sequence[Pose2D], thetas: NDArray[np.float64]) -> NDArray[np.float64]:
    """``[(W @ Pose2D(0, 0, t)).as_xytheta() for W in poses for t in thetas]`` as a
    ``(len(poses) * len(thetas), 3)`` array, without the Pose2D objects: the same numbers
    (``W.x + c * 0 - s * 0`` is ``W.x``; the angle is wrapped as :class:`Pose2D` wraps it, the
    turn first, then the sum). O(P T)."""
    return _spun_rows(np.array([T.as_xytheta() for T in poses], dtype=np.float64), thetas)


def _spun_rows(xyt: NDArray[np.float64], thetas: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`_spun` of poses given as ``(P, 3)`` rows as :class:`Pose2D` stores them."""
    from .geometry import wrap_angle

    turn = np.asarray(wrap_angle(np.asarray(thetas, dtype=np.float64)), dtype=np.float64) + 0.0
    xyt = np.asarray(xyt, dtype=np.float64).reshape(-1, 3)
    out = np.empty((xyt.shape[0], turn.size, 3))
    out[:, :, 0] = xyt[:, :1]
    out[:, :, 1] = xyt[:, 1:2]
    out[:, :, 2] = np.asarray(wrap_angle(xyt[:, 2:3] + turn[None, :]), dtype=np.float64) + 0.0
    return out.reshape(-1, 3)


def _stored(raw: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(P, 3)`` poses as computed, as :class:`Pose2D` stores them (``x + 0.0``, ``y + 0.0``,
    the angle wrapped into ``[-pi, pi)``, then ``+ 0.0``): ``[Pose2D(*r).as_xytheta() for r in
    raw]`` without the objects, the same numbers.

    Raises
    ------
    ScanError
        As :class:`Pose2D` does, for a pose that is not finite.
    """
    from .geometry import wrap_angle

    if not np.isfinite(raw).all():
        from .errors import ScanError

        bad = raw[~np.isfinite(raw).all(axis=1)][0]
        raise ScanError(f"Pose2D needs finite x, y, theta, got {tuple(float(v) for v in bad)}")
    out = np.empty_like(raw)
    out[:, 0] = raw[:, 0] + 0.0
    out[:, 1] = raw[:, 1] + 0.0
    out[:, 2] = np.asarray(wrap_angle(raw[:, 2]), dtype=np.float64) + 0.0
    return out


def _composed(rows: NDArray[np.float64], T: Pose2D) -> NDArray[np.float64]:
    """``[W @ T for W in rows]`` as computed, before :class:`Pose2D` stores it
    (:func:`_stored`): the arithmetic of :meth:`Pose2D.__matmul__` in the same order, the cosine
    and sine of each angle by :mod:`math` as there. O(P)."""
    c = np.array([math.cos(t) for t in rows[:, 2].tolist()], dtype=np.float64)
    s = np.array([math.sin(t) for t in rows[:, 2].tolist()], dtype=np.float64)
    return np.column_stack([rows[:, 0] + c * T.x - s * T.y, rows[:, 1] + s * T.x + c * T.y,
                            rows[:, 2] + T.theta])


def concatenate_features(parts: Sequence[FeatureSet]) -> FeatureSet:
    """One feature set holding every point and line of ``parts`` (all in one frame), in order.

    Oriented features are concatenated too when every part has them. O(total size).
    """
    if not parts:
        return FeatureSet.empty()
    oriented = None
    if all(p.oriented is not None for p in parts):
        oriented = OrientedFeatures.concatenate([p.oriented for p in parts])
    return FeatureSet(
        points=np.concatenate([p.points for p in parts]),
        point_kinds=np.concatenate([p.point_kinds for p in parts]),
        line_rho=np.concatenate([p.line_rho for p in parts]),
        line_alpha=np.concatenate([p.line_alpha for p in parts]),
        line_endpoints=np.concatenate([p.line_endpoints for p in parts]),
        line_residual=np.concatenate([p.line_residual for p in parts]),
        line_n_points=np.concatenate([p.line_n_points for p in parts]),
        oriented=oriented)


@dataclass(frozen=True, eq=False)
class MapPlace:
    """One place of a global map.

    Attributes
    ----------
    scan_index : int
        Index of the place's scan in its log.
    T_world_place : Pose2D
        The place's pose in the map frame (corrected pose of its scan).
    features : FeatureSet
        Its features (with the oriented ones) in the place's own frame.
    scan : Scan
        The raw scan (the sensor model compares beams).
    """

    scan_index: int
    T_world_place: Pose2D
    features: FeatureSet
    scan: Scan


class GlobalMap:
    """Places of a whole run in one frame, with a KD-tree index of their descriptors.

    Build with :meth:`from_scans` (corrected poses) or :meth:`load` (a saved map).

    Attributes
    ----------
    places : tuple of MapPlace
    world : FeatureSet
        Every place's features in the map frame, place after place (``place_of_point``,
        ``place_of_line``, ``place_of_oriented`` say which place each came from).
    positions : ndarray, shape (P, 2)
        The places' positions (m).
    """

    def __init__(self, places: Sequence[MapPlace]) -> None:
        from scipy.spatial import cKDTree

        self.places = tuple(places)
        if not self.places:
            raise MCSMatchError("a global map needs at least one place")
        world_parts = [p.features.transformed(p.T_world_place) for p in self.places]
        self.world = concatenate_features(world_parts)
        self.place_of_point = np.concatenate(
            [np.full(f.n_points, i) for i, f in enumerate(world_parts)]).astype(np.int64)
        self.place_of_line = np.concatenate(
            [np.full(f.n_lines, i) for i, f in enumerate(world_parts)]).astype(np.int64)
        self.place_of_oriented = np.concatenate(
            [np.full(len(f.oriented) if f.oriented is not None else 0, i)
             for i, f in enumerate(world_parts)]).astype(np.int64)
        self.positions = np.array([[p.T_world_place.x, p.T_world_place.y] for p in self.places])
        self._position_tree = cKDTree(self.positions)
        self._images: dict[int, Any] = {}

    def __len__(self) -> int:
        return len(self.places)

    def __getstate__(self) -> dict[str, Any]:  # KD-trees and range images are rebuilt
        return {"places": self.places}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["places"])

    def __repr__(self) -> str:
        o = self.world.oriented
        return (f"GlobalMap(places={len(self)}, points={self.world.n_points}, "
                f"lines={self.world.n_lines}, oriented={0 if o is None else len(o)})")

    # construction ------------------------------------------------------------------------------
    @classmethod
    def from_scans(cls, scans: Sequence[Scan], *, every: int = 10,
                   poses: Sequence[Pose2D] | None = None, extraction_params=None) -> GlobalMap:
        """A map of every ``every``-th scan (0, K, 2K...), at its corrected pose.

        Parameters
        ----------
        scans : sequence of Scan
            The run. ``poses`` defaults to each scan's ``true_pose`` (a SLAM-corrected log).
        every : int
            ``K`` of ``mcsmatch localise --map-every K`` (>= 1).
        poses : sequence of Pose2D, optional
            One per scan (the map frame); overrides ``true_pose``.

        Raises
        ------
        MCSMatchError
            When ``every < 1``, the run is empty, or a map scan has no pose.
        """
        from .extraction import extract_features

        if not isinstance(every, int) or every < 1:
            raise MCSMatchError(f"--map-every must be an integer >= 1, got {every!r}")
        if len(scans) == 0:
            raise MCSMatchError("cannot build a map from an empty run")
        if poses is not None and len(poses) != len(scans):
            raise MCSMatchError(f"{len(poses)} poses for {len(scans)} scans")
        places = []
        for i in range(0, len(scans), every):
            T = poses[i] if poses is not None else scans[i].true_pose
            if T is None:
                raise MCSMatchError(f"scan {i} has no corrected pose: cannot place it in a map")
            f = extract_features(scans[i], extraction_params, oriented=True)
            places.append(MapPlace(i, T, f, scans[i]))
        return cls(places)

    def save(self, path: str | Path) -> None:
        """Save the map (its scans and poses; features are re-extracted on load) as ``.npz``."""
        n = [p.scan.n_beams for p in self.places]
        np.savez_compressed(
            Path(path), version=np.array(_MAP_VERSION),
            scan_index=np.array([p.scan_index for p in self.places]),
            poses=np.array([p.T_world_place.as_xytheta() for p in self.places]),
            n_beams=np.array(n), ranges=np.concatenate([p.scan.ranges for p in self.places]),
            angles=np.concatenate([p.scan.angles for p in self.places]),
            max_range=np.array([p.scan.max_range for p in self.places]),
            min_range=np.array([p.scan.min_range for p in self.places]))

    @classmethod
    def load(cls, path: str | Path, *, extraction_params=None) -> GlobalMap:
        """Load a map saved by :meth:`save`.

        Raises
        ------
        MapFormatError
            When the file is not such a map (or of another version).
        """
        from .extraction import extract_features

        try:
            with np.load(Path(path), allow_pickle=False) as z:
                if int(z["version"]) != _MAP_VERSION:
                    raise MapFormatError(f"{path}: map version {int(z['version'])}, this "
                                         f"mcsmatch reads {_MAP_VERSION}")
                data = {k: z[k] for k in ("scan_index", "poses", "n_beams", "ranges",
                                          "angles", "max_range", "min_range")}
        except (KeyError, ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
            if isinstance(exc, FileNotFoundError):
                raise
            if isinstance(exc, EOFError):
                why = "empty or cut short"
            elif isinstance(exc, (zipfile.BadZipFile, zlib.error)):
                why = f"a damaged archive: {exc}"
            elif "pickle" in str(exc):  # numpy's advice to unpickle is not ours to give
                why = "not an .npz archive"
            else:
                why = str(exc)
            raise MapFormatError(f"{path}: not a global map saved by `mcsmatch localise "
                                 f"--save-map` ({why})") from exc
        ends = np.concatenate([[0], np.cumsum(data["n_beams"])])
        if ends[-1] != data["ranges"].size or data["poses"].shape != (len(data["n_beams"]), 3):
            raise MapFormatError(f"{path}: inconsistent array sizes")
        places = []
        for k, i in enumerate(data["scan_index"].tolist()):
            T = Pose2D.from_xytheta(data["poses"][k])
            scan = Scan(data["ranges"][ends[k]:ends[k + 1]], data["angles"][ends[k]:ends[k + 1]],
                        max_range=float(data["max_range"][k]),
                        min_range=float(data["min_range"][k]), index=int(i), true_pose=T)
            places.append(MapPlace(int(i), T, extract_features(scan, extraction_params,
                                                               oriented=True), scan))
        return cls(places)

    # queries -----------------------------------------------------------------------------------
    def nearest_places(self, xy: Sequence[float], k: int = 1) -> NDArray[np.int64]:
        """Indices of the ``k`` places nearest a position (nearest first)."""
        k = min(k, len(self))
        _, idx = self._position_tree.query(np.asarray(xy, dtype=np.float64), k=k)
        return np.atleast_1d(idx).astype(np.int64)

    def refine(self, T_world_query: Pose2D, points: NDArray[np.float64], *,
               iterations: int = 8, sigma: float = 0.1) -> tuple[Pose2D, float]:
        """Refine a pose by point-to-point ICP of raw readings against the map's readings.

        Parameters
        ----------
        T_world_query : Pose2D
            The pose to refine.
        points : ndarray, shape (n, 2)
            The query's valid readings in its own frame (m).
        iterations : int
            ICP rounds; pairs within ``max(3 sigma, 0.3 m)`` in the first round, ``3 sigma`` in
            the last (a shrinking gate: the first rounds pull in a pose up to 0.3 m off).
        sigma : float
            m. Width of the likelihood field of the returned fit.

        Returns
        -------
        (Pose2D, float)
            The refined pose (the given one if ICP cannot improve it) and its **fit**: the mean
            over the readings of ``exp(-d^2 / 2 sigma^2)``, ``d`` the distance to the nearest map
            reading (1: every reading on the map, 0: none within 4 sigma). O(iterations * n).
        """
        grid = self._raster()
        if points.shape[0] < 3 or grid is None:
            return T_world_query, float("nan")
        dist, near, _ = _padded(grid, sigma)

        def lookup(q: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
            # _raster_lookup(grid, q[:, 0], q[:, 1]): the same cells and values, one pass
            cells = grid.cells_of(_IDENTITY, q).reshape(-1)
            return dist.take(cells), near.take(cells)

        return icp_refine(lookup, self.world.oriented.scan_points, points, T_world_query,
                          iterations=iterations, sigma=sigma)

    def refine_many(self, poses: Sequence[Pose2D], points: NDArray[np.float64], *,
                    iterations: int = 8, sigma: float = 0.1) -> list[tuple[Pose2D, float]]:
        """:meth:`refine` of many poses with the same readings at once: the same rounds, gates
        and stopping rules per pose (the same answers up to rounding), one pass over the
        readings per round for all the poses still moving.

        A round pairs each reading with the map reading nearest its cell when that is within
        the round's gate (:func:`_icp_gate`, compared in float32 as the raster stores the
        distances) and fits the rigid transform in closed form (that of
        :func:`mcsmatch.pose.fit_rigid_transform`); the sums of the closed form are
        sequential over the readings (:meth:`~mcsmatch.matching.single._Grid.icp_sums`,
        compiled when built: the same values either way). A pose whose fit (the mean
        :func:`likelihood_fit`, :meth:`fits`) would drop keeps its last pose and stops.

        Returns
        -------
        list of (Pose2D, float)
            One ``(pose, fit)`` per pose, as :meth:`refine` gives (the given pose object when
            ICP cannot improve it). O(iterations * P * n).
        """
        grid = self._raster()
        if points.shape[0] < 3 or grid is None or not len(poses):
            return [(T, float("nan")) for T in poses]
        last, final = self._refine_rows(np.array([T.as_xytheta() for T in poses],
                                                 dtype=np.float64), points,
                                        iterations=iterations, sigma=sigma)
        return [(T if np.isnan(xyt[0]) else Pose2D(*xyt), float(f))
                for T, xyt, f in zip(poses, last, final, strict=True)]

    def _refine_rows(self, cur: NDArray[np.float64], points: NDArray[np.float64], *,
                     iterations: int = 8, sigma: float = 0.1
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`refine_many` of poses given as a ``(P, 3)`` array (at least 3 points and a
        raster): per pose the last ICP pose taken, as computed (not yet wrapped as
        :class:`Pose2D` wraps it; NaN where ICP did not move the pose), and the final fit."""
        grid = self._raster()
        dist, near, like = _padded(grid, sigma)
        map_x, map_y = self._map_columns()
        pts = np.ascontiguousarray(points, dtype=np.float64)
        last = np.full((cur.shape[0], 3), np.nan)  # the last pose taken, per pose
        fit = grid.gather(like, cur, pts).mean(axis=1)
        final = fit.copy()
        active = np.arange(cur.shape[0])
        for k in range(iterations):
            gate = np.float32(_icp_gate(k, iterations, sigma))
            wsum, pcx, pcy, qcx, qcy, dot, cross = grid.icp_sums(
                dist, near, map_x, map_y, gate, cur, pts).T
            theta = np.arctan2(cross, dot)
            c, s = np.cos(theta), np.sin(theta)
            new = np.column_stack([pcx - (c * qcx - s * qcy), pcy - (s * qcx + c * qcy), theta])
            go = (wsum >= 3) & (np.hypot(dot, cross) >= 1e-12)
            f_new = grid.gather(like, new[go], pts).mean(axis=1) if go.any() else np.zeros(0)
            better = np.zeros_like(go)
            better[go] = ~(f_new < fit[go] - 1e-9)
            last[active[better]] = new[better]
            final[active[better]] = f_new[better[go]]
            active, fit, cur = active[better], f_new[better[go]], new[better]
            if not active.size:
                break
        return last, final

    def _map_columns(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The map readings' x and y (contiguous, for :meth:`refine_many`), made once."""
        if getattr(self, "_columns", None) is None:
            pts = self.world.oriented.scan_points
            self._columns = (np.ascontiguousarray(pts[:, 0], dtype=np.float64),
                             np.ascontiguousarray(pts[:, 1], dtype=np.float64))
        return self._columns

    def fits(self, poses: Sequence[Pose2D], points: NDArray[np.float64], *,
             sigma: float = 0.1) -> NDArray[np.float64]:
        """The map fit of :meth:`refine` (without refining) of many poses at once.

        Parameters
        ----------
        poses : sequence of Pose2D, length P
        points : ndarray, shape (n, 2)
            Readings in the query frame (m).

        Returns
        -------
        ndarray, shape (P,)
            Fits in [0, 1] (NaN for all when there are fewer than 3 points or no map raster).
            O(P n), one raster lookup.
        """
        grid = self._raster()
        if points.shape[0] < 3 or grid is None or not len(poses):
            return np.full(len(poses), np.nan)
        return self.fits_xyt(np.array([T.as_xytheta() for T in poses], dtype=np.float64),
                             points, sigma=sigma)

    def fits_xyt(self, xyt: NDArray[np.float64], points: NDArray[np.float64], *,
                 sigma: float = 0.1) -> NDArray[np.float64]:
        """:meth:`fits` of poses given as an ``(P, 3)`` array of ``(x, y, theta)``.

        The readings' cells under every pose in one pass (the compiled
        :meth:`~mcsmatch.matching.single._Grid.cells_of` when built, numpy otherwise), their
        :func:`likelihood_fit` terms gathered from a raster of them (:func:`_padded`), the mean
        per pose: the same values as the look-up of each moved reading then its term. O(P n).
        """
        grid = self._raster()
        if points.shape[0] < 3 or grid is None or not xyt.shape[0]:
            return np.full(xyt.shape[0], np.nan)
        _, _, like = _padded(grid, sigma)
        cells = grid.cells_of(np.ascontiguousarray(xyt, dtype=np.float64),
                              np.ascontiguousarray(points, dtype=np.float64))
        return like.take(cells).mean(axis=1)

    def _raster(self):
        """The map's readings as a distance raster (:class:`mcsmatch.matching.single._Grid`)."""
        from .matching.single import _GRID_RES, _Grid

        if getattr(self, "_grid", None) is None:
            o = self.world.oriented
            if o is None or o.scan_points.shape[0] == 0:
                return None
            self._grid = _Grid(o.scan_points, _GRID_RES, 2.0)
        return self._grid

    def range_image(self, place: int):
        """The place's scan prepared for the sensor model (cached)."""
        from .scoring import RangeImage

        img = self._images.get(place)
        if img is None:
            img = self._images[place] = RangeImage(self.places[place].scan)
        return img

    def shortlist(self, query: FeatureSet, n: int, *, params=None) -> NDArray[np.int64]:
        """The ``n`` places whose descriptors the query's anchors vote for most (best first).

        Each query anchor (oriented feature or point pair, :mod:`mcsmatch.matching.single`)
        votes ``1 / (1 + d)`` for the place of each of its nearest map anchors of the same kind
        whose shape agrees, ``d`` the scaled descriptor distance. O(A_q k log A_map).
        """
        from .matching.single import SingleParams, anchor_votes

        p = params or SingleParams()
        ra, qa, dist = anchor_votes(self.world, query, p)
        votes = np.zeros(len(self))
        if ra.size:
            place = self.anchor_place(ra, p)
            np.add.at(votes, place, 1.0 / (1.0 + dist))
        order = np.argsort(-votes, kind="stable")
        return order[:min(n, len(self))].astype(np.int64)

    def anchor_place(self, anchors: NDArray[np.int64], params=None) -> NDArray[np.int64]:
        """The place each anchor of :attr:`world` comes from."""
        from .matching.single import SingleParams, _index

        idx = _index(self.world, params or SingleParams())
        out = np.empty(anchors.size, dtype=np.int64)
        orow = idx.oriented_row[anchors]
        is_o = orow >= 0
        out[is_o] = self.place_of_oriented[orow[is_o]]
        pt = idx.pair_point[anchors]
        ln = idx.source_line[anchors]
        by_point = ~is_o & (pt >= 0)
        by_line = ~is_o & (pt < 0)
        out[by_point] = self.place_of_point[pt[by_point]]
        out[by_line] = self.place_of_line[ln[by_line]]
        return out


@dataclass(frozen=True, slots=True)
class LocaliseParams:
    """How :class:`Localiser` decides (module docstring).

    Attributes
    ----------
    n_shortlist : int
        Places the descriptor index proposes to the ``mcs`` and ``triad`` matchers (5).
    n_candidates : int
        ``single``: distinct hypotheses (more than 1 m apart) refined by ICP against the map's
        readings (:meth:`GlobalMap.refine`); the best fit wins.
    n_views : int
        Map scans that see what the query sees (of the nearest places) that the range-image
        sensor model compares with (3).
    min_fit : float
        Map fit (:meth:`GlobalMap.refine`: mean likelihood of the query's readings against the
        map's, sigma 0.1 m) an answer needs. 0.7: measured on a third of Intel's queries, 5 % of
        the correct poses fit below 0.79 while half of the wrong ones fit below 0.65 (the
        remaining wrong ones are look-alikes that the other tests must catch). It does not
        carry over to every building: on seattle (not tuned on) the correct poses' 5th
        percentile is 0.73 but the wrong ones' median is 0.75 (single), and the false rate is
        12.9 % (single) and 18.1 % (mcs); on freiburg-101 it is 0.4 % and 0 %.
        ``experiments/localise_acceptance.py`` searched rules over the fit, the score and the
        ambiguity margin (answer by best fit or best score) on Intel, ACES and CSAIL: none keeps
        the false rate at 1 % on all three (at 5 %: success 0.49 / 0.25 / 0.08), so the defaults
        were kept. ACES and CSAIL's wrong answers score like right ones: corridors shifted along
        their length, or turned 180° in a symmetric building, which one 180° scan cannot tell
        apart; only 0.63 and 0.55 of their queries have a correct candidate at all.
    min_score : float
        Range-image sensor-model score (nats per beam in view, :mod:`mcsmatch.scoring`) an
        answer needs: 0, no more evidence against the pose (readings where the map saw free
        space) than for it. The fit above already demands hits; this catches see-through
        conflicts. Not applied to an answer judged on the longer path (``far_history``).
    ambiguity_margin : float
        An answer is ambiguous, and rejected, when another candidate pose more than 1 m or
        0.2 rad away fits the map within this of the best (a corridor's look-alike offices).
    history : float
        Metres of the robot's recent path (odometry) whose scans join the query
        (:func:`recent_path`, :meth:`Localiser.candidates`) when the caller passes them
        (``mcsmatch localise`` and :func:`evaluate_localisation` do); 0: the query scan alone.
        16 m. **A departure from the issue's "a scan localised"**, in the spirit of seed 001's
        360° scans (the robot turns to see more) and of any lost robot, which keeps driving: one
        180° scan of a corridor in a symmetric building has look-alikes that score like the
        truth (turned 180°, shifted along the corridor), and only 0.63 (ACES) and 0.55 (CSAIL)
        of the queries have a correct candidate at all. Pooling the candidates of the scans of
        the last 8 / 16 m and fitting every pose with all their readings raises that to 0.93 /
        0.99 (ACES) and 0.79 / 0.94 (CSAIL), and the best fit is correct for 0.83 / 0.92 and
        0.72 / 0.86 (``experiments/localise_acceptance.py --history``; Intel 0.996 at 8 m).
        Odometry alone places the path's scans: registering them by ICP first
        (:func:`~mcsmatch.recognition.submaps.align_views`) was tried and made the best fit
        correct less often (ACES 0.83 -> 0.78, CSAIL 0.72 -> 0.52 at 8 m: ICP slides along
        corridors). 16 m was chosen over 8 m on Intel, ACES and CSAIL, and checked without
        re-tuning (``mcsmatch localise LOG --history 16`` against ``--history 0``, single):
        seattle 71.8 -> 99.1 % correct, 13.9 -> 0.5 % false; belgioioso 72.7 -> 89.0 %, 5.8 ->
        0.6 %; freiburg-101 97.7 -> 93.1 %, 0.4 -> 0.0 % (fewer answers there: the scan alone
        was already good). With the path's pose settled by the scan (``settle_turn``) and the
        scored rival rules, run once on them with nothing re-tuned: seattle 99.1 % / 0.5 %,
        belgioioso 96.6 % / 0.0 %, freiburg-101 100.0 % / 0.0 % (now better than the scan
        alone). A log without odometry (orebro) gets no path: the scan alone.
    nopath_min_fit : float
        With ``history > 0``, for a query that has **no path** (no odometry before it: every
        query of a log without odometry, such as orebro, and the first scan of a run): the map
        fit the scan alone needs, in place of ``min_fit`` (the other scan-alone rules are
        unchanged). 0.92. Why: one scan's look-alikes (a corridor turned 180° or shifted along
        its length, another wing) fit the map as well as the truth, and the scan-alone rules
        let 2.2 % (Intel), 14.7 % (ACES) and 16.5 % (CSAIL) false answers through
        (``--history 0``); no rule over the fit, the rival's fit, the sensor-model score and
        the verified features keeps them at 1 % with more than 5 % of ACES's or CSAIL's queries
        localised (searched over the per-query records of ``--history 0`` runs of the three
        logs; ``experiments/localise_nopath.py``). 0.92 is the rule of that search with the
        most correct answers whose false rate stays at most 1 % on each of the three logs (it
        only raises the fit; margin, score and features stay): Intel 86.1 % -> 54.5 % correct
        at 2.2 % -> 0.0 % false, ACES 40.9 -> 1.0 % at 14.7 -> 0.0 %, CSAIL 38.9 -> 5.2 % at
        16.5 -> 0.0 %. A robot without odometry is then told "not localised" far more often,
        and wrongly far less: held-out orebro (no odometry), run once, 30.5 % -> 0.9 % correct
        at 7.1 % -> 0.0 % false. Weak, and said so: at a 5 % limit the search picks fit 0.72,
        margin 0.11, 5 features (orebro 21.6 % / 2.1 %). The first scan of a run has no path
        either (ACES and CSAIL lose it: 383 -> 382 and 345 -> 344 correct). ``--history 0``
        (the scan alone asked for: the occlusion experiment, ``LocaliseParams(history=0)``)
        keeps ``min_fit``, its results unchanged.
    history_scans : int
        At most this many earlier scans join it (20: the median odometry step between scans is
        0.68 m on Intel, 0.97 m on ACES and 1.03 m on CSAIL, so on Intel the cap ends the path at
        about 14 m).
    path_min_fit : float
        With a path: the map fit of all its readings an answer needs (0.3, in place of
        ``min_fit``: readings of the path that the map's scans never saw lower the fit of the
        true pose too; the rival test below does the discriminating).
    path_ambiguity_ratio : float
        With a path: the answer is ambiguous when a candidate more than 1 m or 0.2 rad away
        fits at least this fraction of the best fit (0.9, in place of ``ambiguity_margin``). With
        a path the ``n >= 3`` verified-features test is not applied: the path's readings are the
        evidence (it rejected 0.2 of the correct answers on ACES and CSAIL).
    path_readings : int
        With a path: the readings of the path's scans (beyond the query's own) that the map
        fit and its ICP use, evenly thinned: 1,500, about four scans' worth (20 scans of 361
        beams would make each ICP round 5x dearer).
    path_refined : int
        With a path: of the pooled candidate poses, those with the best quick fit (a quarter of
        the readings, no ICP) that are refined by ICP with the path's readings (8, as
        ``n_candidates``).
    settle_turn : float
        With a path: rad. The path chooses the place, the **query scan's own readings** then
        fix the pose (:meth:`Localiser.settle`: the best of the scan's fits over turns of the
        path's pose by up to this, then ICP with the scan's readings); negative: the path's
        pose is the answer (as before). 0.3. Why: the path's scans are placed by odometry,
        which drifts (CSAIL: 0.24 m / 0.11 rad over 8 m at the median), and the fit of all
        their readings settles between them: most of CSAIL's wrong answers were the right
        place 0.2-0.3 rad off. Measured with ``experiments/localise_drift.py`` (16 m of path,
        the other rules unchanged), the best-fitting candidate's pose is correct for 0.849 ->
        0.885 (ICP of the scan only, turn 0) -> 0.937 (turn 0.3) of CSAIL's queries, 0.932 ->
        0.937 on ACES and 1.0 on Intel; the
        turns cover the drift's tail at 16 m. Costs about 2 ms CPU per query.
    settle_keep : float
        With a path and ``settle_turn >= 0``: the **path's pose stays the answer** when the
        query scan's own readings fit it at least this fraction of their fit at the settled
        pose (:meth:`Localiser.answer_pose`); only a clearly better fit of the scan moves it. 0:
        the settled pose always (as before). 0.9, the localiser's own number for "fits as
        well" (``path_ambiguity_ratio``: a rival within 10 % of the best fit is as good). Why:
        where the scan sees little that the map saw (CSAIL 243: the scan fits 0.21 at the
        path's pose, 0.22 settled), the settle's best turn is a coin toss, and it turned 243
        0.24 rad away from a path's pose within 0.11 m / 0.196 rad of the corrected pose (the
        16 m path's own fit dropping 0.40 -> 0.15 there). Measured on every accepted answer of
        Intel, ACES and CSAIL (``mcsmatch localise`` records; the path's pose, the settled pose
        and both scan fits recorded per answer): 0.8-0.95 lose no correct answer on ACES (235 of
        385 answers at 0.9 keep the path's pose) and Intel (389 of 819); on CSAIL 0.9 and 0.95
        lose none and 0.8-0.85 lose one (58); 0.8-0.9 make 42 and 243 correct (42: the path's
        pose 0.193 rad from the corrected one, the settled 0.205; a "log?" case of
        ``docs/localisation/cases.md``). Costs one map fit of the scan per answer.
    path_scored_ratio : float
        With a path and ``settle_turn >= 0``: a rival (a candidate more than 1 m or 0.2 rad
        from both the path's pose and the settled pose) fitting at least this fraction of the
        best fit, but less than ``path_ambiguity_ratio``, makes the answer ambiguous when its
        own settled pose scores at least as well with the sensor model (0.85). Chosen on
        ACES, whose early queries (3-5 scans of path) fitted the corridor turned 180° at
        0.84-0.88 of the truth's fit but scored less: false 1.5 % -> 0.6 % at success 0.813
        -> 0.806 (CSAIL 0.841 / 2.5 % either way; ``experiments/localise_drift.py``).
    path_score_margin : float
        With a path and ``settle_turn >= 0``: a rival fitting at least ``path_ambiguity_ratio``
        of the best does not make the answer ambiguous when the answer's sensor-model score
        beats the rival's (at its own settled pose) by at least this many nats per beam (0.5).
        The path's fit weighs every reading alike, and a corridor turned 180° explains most of
        them; the scan's own beams, compared with the map scans that see it, tell the two apart
        more often (ACES: the truth scored 0.8-1.1, the turned corridor 0.1-0.5). Measured with
        ``experiments/localise_drift.py`` (the rule applied to every candidate's record):
        margins 0.4-0.6 give ACES 0.848-0.831 success at 0.9 % false (0.806 / 0.6 % without),
        CSAIL 0.858-0.852 at 2.5 % (0.841 / 2.5 %), Intel 0.999 / 0 % either way; 0.5, the middle
        of that plateau.
    far_history : float
        With a path and ``settle_turn >= 0``: metres of the robot's path (odometry) on which
        the contending candidates are judged (:meth:`Localiser.localise`'s ``far``,
        :meth:`Localiser.chain_fits`), when it reaches further back than ``history``; 0: never
        (the path's rules above decide, as before). 48 m. Why: in a symmetric building 16 m of
        path still leave a corridor turned 180° (ACES) or another wing (CSAIL) fitting within
        10 % of the truth, and odometry drift lowers the true pose's fit of the path below
        ``path_min_fit`` (CSAIL). Fitted **piecewise** (8 m pieces, each settled where the
        next left off), the correct contenders fit 0.47 / 0.53 (5th percentile / median) over
        48 m on ACES and 0.35 / 0.44 on CSAIL, the wrong ones 0.33 / 0.18 at the median (95th
        percentile 0.62 / 0.37; those the ambiguity ratio rejects). The rules are the
        path's own numbers (``path_scored_ratio`` picks the contenders, ``path_min_fit`` and
        ``path_ambiguity_ratio`` judge their piecewise fits), nothing new was tuned: measured
        with ``experiments/localise_far.py`` (every query's contenders recorded, the rule
        applied afterwards), ACES 0.846 -> 0.967 correct at 0.9 % -> 0.3 % false, CSAIL
        0.858 -> 0.923 at 2.5 % -> 1.5 %; the contender ratio 0.8-0.9, the ambiguity ratio
        0.9 and the minimum fit 0.25-0.3 give the same on ACES and within 0.01 on CSAIL (an
        ambiguity ratio of 0.8 costs ACES 0.06). Then two consistency fixes (see
        :meth:`Localiser._judge_far`): the sensor-model score is not required on the longer
        path (it rejected only correct answers there) and a contender the scan settles onto
        the answer's pose is no runner-up: ``mcsmatch localise`` CSAIL 0.945 / 1.7 %, ACES
        0.967 / 0.3 %, Intel 1.000 / 0 %. 48 m (3x ``history``) is the one length tried,
        not tuned.
    far_history_scans : int
        At most this many earlier scans on that path (60, 3x ``history_scans``).
    far_segment : float
        m of odometry path per piece of the piecewise fit (8: CSAIL's median drift over 8 m is
        0.24 m / 0.11 rad, within what one settling, +-``settle_turn`` and ICP, recovers).
    far_readings : int
        Readings per piece, evenly thinned (750, half of ``path_readings``: a piece is half
        the path's length).
    far_candidates : int
        At most this many distinct candidates contend on the longer path (4; the rest of the
        8 refined ones have not fitted the path within ``path_scored_ratio`` of the best in
        the queries recorded).
    far_shift : float
        m; 0: off. When the answer judged on the longer path is rejected (its piecewise fit below
        ``path_min_fit``, or a runner-up within ``path_ambiguity_ratio``) or its fit is below
        ``path_min_fit / path_ambiguity_ratio`` (0.33: there a pose that merely reaches
        ``path_min_fit`` would be a runner-up, so the answer is only as good as the search that did
        not find one), a **second search**: every contender is also tried shifted along its own
        heading by every multiple of ``far_shift_step`` up to this
        (:meth:`Localiser.shifted_contenders`), the best shift of each that fits the longer path
        better than the contender joins them, and the same rules judge again; an answer from a
        shifted pose is placed by the recent path's readings (the best of their fits at the pose
        and half a step either way along the heading, then ICP), then settled by the scan. 3 m.
        Why: the rejected queries of CSAIL were mostly the right corridor 0.5-3.2 m along its
        length (queries 183-188, 337; ICP's 0.3 m gates cannot move them, and there the truth's
        piecewise fit was 0.41-0.47 against 0.19-0.28 for the contenders), or the right corridor's
        pose lost among contenders turned 180° (336; and 339, accepted wrong at fit 0.32: the block
        turned 180°, 8 m off, while the right corridor's contender lay 1.4 m along it). 3 m covers
        those (the furthest was 3.2 m, within one step); it is the one reach tried, chosen on
        CSAIL's drawn cases and measured on Intel, ACES and CSAIL (``mcsmatch localise``; figures in
        the README): CSAIL 344 -> 353 correct of 365 (94.2 -> 96.7 %) with 6 -> 5 wrong, ACES 382 ->
        384 of 396 with the same 1 wrong, Intel 819 of 819 either way. Only answers rejected or
        below 0.33 are searched again (21 of CSAIL's 365 queries), so every other answer is
        unchanged; how much CPU that costs is in the README (p95 per query). ``single``
        only: the contenders of ``mcs`` and ``triad`` come from the 5 shortlisted places (often
        all of them wrong, with no true contender left to be the runner-up), and a shift lifted
        wrong places 30 m off from a piecewise fit of 0.2 over 0.3 (ACES, ``mcs``: 7 -> 23 wrong
        answers, none gained; ``experiments/localise_params.py LOG --matcher mcs --set
        far_shift=0``).
    far_shift_step : float
        m between the shifts (1.0). The screen only has to find the right stretch of
        corridor: the answer is then placed by the path's fit half a step either way and
        ICP. Tried: 0.5 m without that placement landed shifted answers up to 0.6 m off along
        the corridor (CSAIL: 3 of 10 beyond 0.5 m); with it, 0.5 m and 1.0 m give the same
        decisions on CSAIL (353 correct, 5 wrong) and ACES (384, 1), and 1.0 m halves the
        second search's cost (CSAIL: 48 against 56-64 ms CPU at the median of the queries
        searched again, load 8; ``experiments/localise_params.py LOG --set
        far_shift_step=1.0``).
    matcher_params : dict
        Extra keyword parameters for the matcher (``get_matcher(name, **matcher_params)``).
    """

    n_shortlist: int = 5
    n_candidates: int = 8
    n_views: int = 3
    min_fit: float = 0.7
    min_score: float = 0.0
    ambiguity_margin: float = 0.03
    history: float = 16.0
    nopath_min_fit: float = 0.92
    history_scans: int = 20
    path_min_fit: float = 0.3
    path_ambiguity_ratio: float = 0.9
    path_readings: int = 1500
    path_refined: int = 8
    settle_turn: float = 0.3
    settle_keep: float = 0.9
    path_scored_ratio: float = 0.85
    path_score_margin: float = 0.5
    far_history: float = 48.0
    far_history_scans: int = 60
    far_segment: float = 8.0
    far_readings: int = 750
    far_candidates: int = 4
    far_shift: float = 3.0
    far_shift_step: float = 1.0
    matcher_params: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.history) and self.history >= 0):
            raise ValueError("LocaliseParams.history must be a finite number of metres >= 0")
        if not isinstance(self.history_scans, int) or self.history_scans < 0:
            raise ValueError("LocaliseParams.history_scans must be an integer >= 0")
        if not isinstance(self.n_shortlist, int) or self.n_shortlist < 1:
            raise ValueError("LocaliseParams.n_shortlist must be an integer >= 1")
        if not (math.isfinite(self.far_history) and self.far_history >= 0):
            raise ValueError("LocaliseParams.far_history must be a finite number of metres >= 0")
        if not (math.isfinite(self.far_segment) and self.far_segment > 0):
            raise ValueError("LocaliseParams.far_segment must be a finite number of metres > 0")
        if not (math.isfinite(self.far_shift) and self.far_shift >= 0):
            raise ValueError("LocaliseParams.far_shift must be a finite number of metres >= 0")
        if not (math.isfinite(self.far_shift_step) and self.far_shift_step > 0):
            raise ValueError("LocaliseParams.far_shift_step must be a finite number of "
                             "metres > 0")
        for name in ("path_readings", "path_refined", "far_history_scans", "far_readings",
                     "far_candidates"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ValueError(f"LocaliseParams.{name} must be an integer >= 1")
        if not isinstance(self.n_candidates, int) or self.n_candidates < 1:
            raise ValueError("LocaliseParams.n_candidates must be an integer >= 1")
        if not isinstance(self.n_views, int) or self.n_views < 1:
            raise ValueError("LocaliseParams.n_views must be an integer >= 1")
        if not math.isfinite(self.settle_turn) or self.settle_turn > math.pi:
            raise ValueError("LocaliseParams.settle_turn must be finite and at most pi rad")
        if not math.isfinite(self.min_score):
            raise ValueError("LocaliseParams.min_score must be finite")
        if not (math.isfinite(self.settle_keep) and 0.0 <= self.settle_keep <= 1.0):
            raise ValueError("LocaliseParams.settle_keep must be in [0, 1]")


@dataclass(frozen=True, eq=False)
class CandidatePose:
    """One candidate answer of :meth:`Localiser.candidates`.

    Attributes
    ----------
    T_world_query : Pose2D
        The query's pose in the map frame, refined by ICP.
    fit : float
        Its map fit (:meth:`GlobalMap.refine`; 0 when it cannot be computed).
    n_matched : int
        Features the matcher matched (``mcs`` / ``triad``; 0 for ``single``, which counts them
        for the answer only).
    place : int
        Map place matched against (-1 for ``single``, which matches the whole map).
    one_correspondence : bool
        ``single``: the hypothesis came from one oriented correspondence.
    """

    T_world_query: Pose2D
    fit: float
    n_matched: int
    place: int
    one_correspondence: bool


@dataclass(frozen=True, eq=False)
class Localisation:
    """The answer to "where is this scan in the map?".

    Attributes
    ----------
    matcher : str
    accepted : bool
        ``bool(result)``.
    T_world_query : Pose2D or None
        The estimated pose in the map frame (``None`` when no candidate was found); with a
        recent path, the path's best pose settled by the query scan's own readings
        (:meth:`Localiser.settle`), or the path's pose itself where the scan fits it about as
        well (:meth:`Localiser.answer_pose`, :attr:`LocaliseParams.settle_keep`).
    place : int
        Map place the answer was matched against (``single``: the place nearest the pose);
        -1 without a pose.
    n_matched : int
        Verified features (``single``: the "support" its result reports).
    score : float
        Sensor-model score against the nearest map scans (NaN without a pose).
    reason : str
    seconds : float
        Wall time of the whole localisation, feature extraction included.
    cpu_seconds : float
        Its process CPU time (what a shared, loaded machine does not inflate).
    single_correspondence : bool
        ``single`` only: accepted from one oriented correspondence.
    fit : float
        Map fit of the answer (:meth:`GlobalMap.refine`; over the readings of the query and of
        its recent path when one was given, at the path's pose before it was settled; NaN
        without a pose).
    rival_fit : float
        Map fit of the best candidate pose more than 1 m or 0.2 rad from the answer (NaN when
        there is none): how ambiguous the answer is.
    far_fit, far_rival_fit : float
        When the answer was judged on the longer path (:attr:`LocaliseParams.far_history`):
        the answer's piecewise fit over it (:meth:`Localiser.chain_fits`) and the runner-up
        contender's (NaN otherwise, or without a runner-up).
    shift : float
        m: when the answer came from the longer path's second search
        (:attr:`LocaliseParams.far_shift`), how far its contender was moved along its heading;
        0 otherwise.
    """

    matcher: str
    accepted: bool
    T_world_query: Pose2D | None
    place: int
    n_matched: int
    score: float
    reason: str
    seconds: float
    single_correspondence: bool = False
    fit: float = float("nan")
    cpu_seconds: float = float("nan")
    rival_fit: float = float("nan")
    far_fit: float = float("nan")
    far_rival_fit: float = float("nan")
    shift: float = 0.0

    def __bool__(self) -> bool:
        return self.accepted


class Localiser:
    """Localise scans in a :class:`GlobalMap` with one matcher (module docstring).

    Parameters
    ----------
    gmap : GlobalMap
    matcher : {"single", "mcs", "triad"}
    params : LocaliseParams, optional
    """

    def __init__(self, gmap: GlobalMap, matcher: str = "single",
                 params: LocaliseParams | None = None) -> None:
        from .matching import get_matcher

        if matcher not in LOCALISE_MATCHERS:
            raise ValueError(f"unknown localisation matcher {matcher!r}; choose one of "
                             f"{list(LOCALISE_MATCHERS)}")
        self.gmap = gmap
        self.params = params or LocaliseParams()
        self.matcher_name = matcher
        self.matcher = get_matcher(matcher, **dict(self.params.matcher_params))
        # features and unrefined candidates of recent scans (by identity)
        self._raw_cache: dict[tuple[int, ...], tuple[tuple, Any]] = {}
        self._feature_cache: dict[tuple[int, ...], tuple[tuple, Any]] = {}
        # the readings of a path's pieces (chain_fits), per path object and (segment, readings)
        self._piece_cache: dict[tuple[int, ...], tuple[tuple, Any]] = {}

    def localise(self, query: Scan, history: Sequence[tuple[Scan, Pose2D]] = (),
                 far: Sequence[tuple[Scan, Pose2D]] = ()) -> Localisation:
        """Localise one scan with no prior pose. Never raises for a scan without features.

        Parameters
        ----------
        query : Scan
        history : sequence of (Scan, Pose2D)
            Earlier scans of the robot's recent path and their poses in the query's frame
            (``T_query_scan``, from odometry; :func:`recent_path`), or nothing: the query alone.
            Their candidates and readings join the query's (:meth:`candidates`); features and
            candidates of scans seen in earlier calls are reused, as a robot localising scan
            after scan computes them once.
        far : sequence of (Scan, Pose2D)
            The longer path (:attr:`LocaliseParams.far_history`, nearest first, the scans of
            ``history`` included; :func:`recent_path`), or nothing. When it reaches further
            back than ``history`` (and ``history`` is given, ``settle_turn >= 0``), the
            contending candidates are judged on it, fitted piecewise (:meth:`chain_fits`),
            in place of the path's fit and rival rules.
        """
        from .scoring import RangeImage

        if not isinstance(query, Scan):
            raise MCSMatchError(f"localise needs a Scan, got {type(query).__name__}")
        t0, c0 = time.perf_counter(), time.process_time()
        name = self.matcher_name
        feats = self.features(query)
        h_feats = [(self.features(h), T) for h, T in history]
        cands, reason = self.candidates(feats, history=h_feats)
        T_world: Pose2D | None = None
        place, n, single = -1, 0, False
        score = fit = rival_fit = float("nan")
        accepted = False
        p = self.params
        settle = bool(history) and p.settle_turn >= 0
        far_fit = far_rival = float("nan")
        if cands and settle and p.far_history > 0 and len(far) > len(history):
            return self._judge_far(query, feats, cands, far, name, t0, c0, h_feats)
        if cands:
            best = cands[0]
            fit, T_world, n, place, single = (best.fit, best.T_world_query, best.n_matched,
                                              best.place, best.one_correspondence)
            if settle:  # the path chose the place; the scan's own readings fix the pose
                T_world = self.answer_pose(T_world, feats.oriented.scan_points)
            # a different pose that fits almost as well makes the answer ambiguous (one near
            # the path's pose or the settled pose is the same answer)
            rival = next((c for c in cands[1:]
                          if different_answers(c.T_world_query, best.T_world_query)
                          and different_answers(c.T_world_query, T_world)), None)
            if rival is not None:
                rival_fit = rival.fit
            if name == "single":
                n = int(self.verified(feats, [T_world])[0])
            q_img = RangeImage(query)
            score, views = self.score_pose(T_world, q_img)
            if place < 0:
                place = views[0]
            # with a path, the fit is over the path's readings too (LocaliseParams.path_*);
            # a query that should have brought a path and has none (no odometry) is judged
            # strictly (LocaliseParams.nopath_min_fit)
            min_fit = (p.path_min_fit if history
                       else p.nopath_min_fit if p.history > 0 else p.min_fit)
            rival_limit = (fit * p.path_ambiguity_ratio if history
                           else fit - p.ambiguity_margin)
            # with a path, a near rival's own settled pose is scored too (path_scored_ratio)
            rival_score = float("nan")
            if settle and rival is not None and rival.fit >= fit * min(p.path_scored_ratio,
                                                                       p.path_ambiguity_ratio):
                T_r, _ = self.settle(rival.T_world_query, feats.oriented.scan_points,
                                     turn=p.settle_turn)
                rival_score = self.score_pose(T_r, q_img)[0]
            if n < 3 and not single and not history:
                reason = f"{n} features verified (< 3)"
            elif fit < min_fit:
                reason = f"map fit {fit:.2f} < {min_fit:g}"
            elif score < p.min_score:
                reason = f"sensor-model score {score:.2f} < {p.min_score:g}"
            elif (rival is not None and rival.fit >= rival_limit
                  and not score - rival_score >= p.path_score_margin):
                reason = (f"ambiguous: another pose {rival.T_world_query} fits {rival.fit:.2f} "
                          f"(best {fit:.2f})")
            elif (settle and rival is not None and rival.fit >= fit * p.path_scored_ratio
                  and rival_score >= score):
                reason = (f"ambiguous: another pose {rival.T_world_query} fits {rival.fit:.2f} "
                          f"(best {fit:.2f}) and its scan scores at least as well")
            else:
                accepted = True
                reason = (f"accepted: {n} features verified, fit {fit:.2f}, score {score:.2f}"
                          + (" (from one oriented correspondence)" if single and n < 3 else ""))
            single = single and n < 3
        return Localisation(name, accepted, T_world, place, n, score, reason,
                            time.perf_counter() - t0, single, fit, time.process_time() - c0,
                            rival_fit, far_fit, far_rival)

    def localise_along(self, query: Scan, history: Sequence[tuple[Scan, Pose2D]] = (),
                       far: Sequence[tuple[Scan, Pose2D]] = ()) -> Localisation:
        """:meth:`localise` as a robot driving along its path calls it: the features and
        candidates of the earlier scans of ``history`` are what their own steps computed
        (cached, and computed first when missing, outside the timed localisation), then the
        query is localised (:func:`query_tasks` gives the arguments)."""
        for h, _ in history:
            self.raw_candidates(self.features(h))
        return self.localise(query, history, far)

    def _judge_far(self, query: Scan, feats: FeatureSet, cands: list[CandidatePose],
                   far: Sequence[tuple[Scan, Pose2D]], name: str, t0: float, c0: float,
                   history: Sequence[tuple[FeatureSet, Pose2D]] = ()) -> Localisation:
        """The answer judged on the longer path (:attr:`LocaliseParams.far_history`).

        The contenders are the distinct candidates (more than 1 m or 0.2 rad apart, best path
        fit first, at most ``far_candidates``) whose path fit is at least
        ``path_scored_ratio`` of the best; each is fitted piecewise over the longer path
        (:meth:`chain_fits`). The best of those fits answers, at its pose settled by the query
        scan (:meth:`settle`); it is accepted when that fit reaches ``path_min_fit`` and the
        runner-up's stays below ``path_ambiguity_ratio`` of it (the same numbers as the path's
        rules, on a longer path). A contender whose own pose, settled by the scan, is within
        1 m and 0.2 rad of the answer's is the same answer, not a runner-up. The sensor-model
        score is computed and reported but **not required** here (``min_score`` is not
        applied): over seven logs (Intel, ACES, CSAIL, seattle, freiburg-101, belgioioso,
        edmonton) the 8 answers judged on the longer path that scored below 0 were all within
        0.5 m / 0.2 rad of the truth (7 on CSAIL, where the scan itself fitted the map only
        0.15-0.59 at the answer), and no wrong answer scored below 0.

        When that answer is rejected (its fit below ``path_min_fit``, or ambiguous), or its fit is
        so low that a pose merely reaching ``path_min_fit`` would make it ambiguous (below
        ``path_min_fit / path_ambiguity_ratio``, 0.33: the first search is not conclusive there), a
        **second search** (:attr:`LocaliseParams.far_shift`, :meth:`shifted_contenders`) adds each
        contender's best shift along its own heading and judges again by the same rules; an answer
        taken from a shifted pose is refined by ICP with the readings of the recent path
        (``history``, as :meth:`candidates` fits them) and then settled by the scan; ``single`` only
        (:attr:`LocaliseParams.far_shift` says why). O(contenders *
        (shifts + 1) * far pieces * readings) for the second search.
        """
        from .scoring import RangeImage

        p = self.params
        kept = distinct_candidates(cands, p.far_candidates)
        cont = [c for c in kept if c.fit >= p.path_scored_ratio * kept[0].fit]
        points = feats.oriented.scan_points
        chains = self.chain_means([c.T_world_query for c in cont], far)
        win, T_world, far_fit, far_rival, ok = self._far_verdict(cont, chains, points)
        shift = 0.0
        if ((not ok or far_fit < p.path_min_fit / p.path_ambiguity_ratio) and p.far_shift > 0
                and self.matcher_name == "single"):
            more = self.shifted_contenders(cont, far)
            if more:
                chains += self.chain_means([c.T_world_query for c, _ in more], far)
                verdict = self._far_verdict(cont + [c for c, _ in more], chains, points)
                if verdict[0] not in cont:  # the answer is a shifted pose: the path places it
                    win, T_world, far_fit, far_rival, ok = verdict
                    shift = next(d for c, d in more if c is win)
                    path_pts = self.path_points(points, history)
                    half = 0.5 * p.far_shift_step  # between the steps, the path's fit picks
                    near = [T_world @ Pose2D(d, 0.0, 0.0) for d in (-half, 0.0, half)]
                    f_n = np.nan_to_num(self.gmap.fits(near, path_pts), nan=-1.0)
                    T_p, f_p = self.gmap.refine(near[int(np.argmax(f_n))], path_pts)
                    if not math.isnan(f_p):
                        T_world = self.answer_pose(T_p, points)
        rival = next((c for c in cands if c is not win
                      and different_answers(c.T_world_query, win.T_world_query)
                      and different_answers(c.T_world_query, T_world)), None)
        rival_fit = rival.fit if rival is not None else float("nan")
        n, place, single = win.n_matched, win.place, win.one_correspondence
        if name == "single":
            n = int(self.verified(feats, [T_world])[0])
        score, views = self.score_pose(T_world, RangeImage(query))
        if place < 0:
            place = views[0]
        accepted = False
        after = f" after a {shift:+.1f} m shift along the heading" if shift else ""
        if not far_fit >= p.path_min_fit:
            reason = (f"fit over {len(far)} scans of path {far_fit:.2f} < {p.path_min_fit:g}"
                      + after)
        elif not ok:
            reason = (f"ambiguous over {len(far)} scans of path: another pose fits "
                      f"{far_rival:.2f} (best {far_fit:.2f})" + after)
        else:
            accepted = True
            reason = (f"accepted: {n} features verified, fit over {len(far)} scans of path "
                      f"{far_fit:.2f}, score {score:.2f}" + after
                      + (" (from one oriented correspondence)" if single and n < 3 else ""))
        return Localisation(name, accepted, T_world, place, n, score, reason,
                            time.perf_counter() - t0, single and n < 3, win.fit,
                            time.process_time() - c0, rival_fit, far_fit, far_rival, shift)

    def _far_verdict(self, cont: Sequence[CandidatePose], chains: Sequence[float],
                     points: NDArray[np.float64]
                     ) -> tuple[CandidatePose, Pose2D, float, float, bool]:
        """The rules of :meth:`_judge_far` applied to contenders and their piecewise fits
        (:meth:`chain_means`): ``(winner, its answer pose (:meth:`answer_pose`), its piecewise
        fit, the runner-up's, accepted)``."""
        p = self.params
        order = sorted(range(len(cont)), key=lambda i: -np.nan_to_num(chains[i], nan=-1.0))
        win = cont[order[0]]
        far_fit = chains[order[0]]
        T_world, _ = self.settle(win.T_world_query, points, turn=p.settle_turn)
        T_answer = self.answer_pose(win.T_world_query, points, settled=T_world)
        # the runner-up: the best other contender whose own settled pose is another answer (two
        # path poses the scan settles onto the same pose are one answer)
        far_rival = float("nan")
        for i in order[1:]:
            f_i = chains[i]
            if f_i >= p.path_ambiguity_ratio * far_fit and not different_answers(
                    self.settle(cont[i].T_world_query, points, turn=p.settle_turn)[0], T_world):
                continue
            far_rival = f_i
            break
        ok = far_fit >= p.path_min_fit and not far_rival >= p.path_ambiguity_ratio * far_fit
        return win, T_answer, far_fit, far_rival, bool(ok)

    def shifted_contenders(self, cont: Sequence[CandidatePose],
                            far: Sequence[tuple[Scan, Pose2D]]
                            ) -> list[tuple[CandidatePose, float]]:
        """The second search of :meth:`_judge_far`: per contender, its pose shifted along its
        own heading by every multiple of ``far_shift_step`` up to ``+-far_shift`` m, all fitted
        piecewise over the longer path at once (:meth:`chain_fits`, with a third of
        ``far_readings`` per piece: a screen, the judging that follows uses them all); the
        best shift of each
        contender, kept when it fits better than the contender itself, as ``(contender
        moved there, shift in m)``.

        Why along the heading: in a corridor the scan and the path's ICP (gates of 0.3 m) fix
        the pose across it but not along it, and the path's pose lands where the odometry's
        drift puts it (CSAIL queries 183-188: 0.5-3.2 m along the corridor, the truth's
        piecewise fit 0.41-0.47 against 0.19-0.24 for the contenders); the robot drives along
        its corridor, so its heading is the corridor's direction.
        """
        p = self.params
        k = int(math.floor(p.far_shift / p.far_shift_step + 1e-9))
        steps = [i * p.far_shift_step for i in range(-k, k + 1) if i]
        if not steps or not cont:
            return []
        moved = [c.T_world_query @ Pose2D(d, 0.0, 0.0) for c in cont for d in steps]
        fits = np.array([np.nan_to_num(f, nan=-1.0) for f in self.chain_means(
            [c.T_world_query for c in cont] + moved, far, readings=max(p.far_readings // 3, 3))])
        out = []
        for j, c in enumerate(cont):
            block = fits[len(cont) + j * len(steps):len(cont) + (j + 1) * len(steps)]
            b = int(np.argmax(block))
            if block[b] > fits[j]:
                out.append((CandidatePose(moved[j * len(steps) + b], c.fit, c.n_matched,
                                          c.place, c.one_correspondence), steps[b]))
        return out

    def verified(self, feats: FeatureSet, poses: Sequence[Pose2D]) -> NDArray[np.int64]:
        """``single``: the query's features verified at each pose (its result's support), one
        raster pass for all the poses. O(len(poses) * features)."""
        from .matching.single import _count_verified, _index

        ri = _index(self.gmap.world, self.matcher.params)
        xyt = np.array([T.as_xytheta() for T in poses], dtype=np.float64).reshape(-1, 3)
        return np.asarray(_count_verified(ri, feats, xyt, self.matcher.acceptance),
                          dtype=np.int64)

    def path_points(self, points: NDArray[np.float64],
                     history: Sequence[tuple[FeatureSet, Pose2D]]) -> NDArray[np.float64]:
        """The readings a path's fit uses (:meth:`candidates`): the query's ``points`` and the
        path's scans' readings in the query's frame, those thinned evenly to at most
        ``path_readings``. O(path readings)."""
        if not history:
            return points
        extra = np.concatenate([T_q_h.apply(h.oriented.scan_points) for h, T_q_h in history])
        step = max(1, math.ceil(extra.shape[0] / self.params.path_readings))
        return np.concatenate([points, extra[::step]])

    def settle(self, T_world: Pose2D, points: NDArray[np.float64], *, turn: float = 0.3,
               step: float = 0.025) -> tuple[Pose2D, float]:
        """The pose the query scan's own readings fit best, near a pose the path chose.

        The path's pose carries the odometry's drift: the scans behind the query are placed by
        odometry, and the fit of all their readings settles between them. Turns of
        ``T_world`` about its position by up to ``+-turn`` rad (steps of ``step``) are fitted
        with ``points`` (one raster lookup, :meth:`GlobalMap.fits`), and the best is refined by
        ICP (:meth:`GlobalMap.refine`) with the same readings.

        Parameters
        ----------
        T_world : Pose2D
            The path's pose of the query in the map frame.
        points : ndarray, shape (n, 2)
            The query scan's readings in its own frame (m).
        turn, step : float
            rad. ``turn`` 0: ICP from ``T_world`` only.

        Returns
        -------
        (Pose2D, float)
            The settled pose and the fit of ``points`` there (NaN when it cannot be computed:
            then ``T_world`` unchanged). O((2 turn / step) n + iterations n).
        """
        T0 = T_world
        if turn > 0:
            k = int(round(turn / step))
            f = self.gmap.fits_xyt(_spun([T_world], np.arange(-k, k + 1) * step), points)
            if np.isfinite(f).any():
                T0 = T_world @ Pose2D(0.0, 0.0, (int(np.nanargmax(f)) - k) * step)
        T, fit = self.gmap.refine(T0, points)
        return (T_world, fit) if math.isnan(fit) else (T, fit)

    def answer_pose(self, T_path: Pose2D, points: NDArray[np.float64], *,
                    settled: Pose2D | None = None) -> Pose2D:
        """The answer's pose from the path's pose: :meth:`settle`'d by the query scan's own
        readings, unless the scan fits the path's pose about as well
        (:attr:`LocaliseParams.settle_keep` of its fit at the settled pose): then the path's
        pose. ``settled``: the settled pose when already computed. O(n) beyond the settle."""
        p = self.params
        if settled is None:
            settled, _ = self.settle(T_path, points, turn=p.settle_turn)
        if p.settle_keep <= 0 or settled is T_path:
            return settled
        f_path, f_settled = self.gmap.fits([T_path, settled], points)
        return T_path if f_path >= p.settle_keep * f_settled else settled

    def chain_fits(self, poses: Sequence[Pose2D], path: Sequence[tuple[Scan, Pose2D]], *,
                   segment: float | None = None, readings: int | None = None,
                   turn: float | None = None
                   ) -> list[tuple[float, list[tuple[int, float, Pose2D]]]]:
        """The map fit of a long path fitted piecewise, for each of several poses of the query:
        each piece is settled where the piece after it left off, so that the odometry's drift
        does not add up over the path (:attr:`LocaliseParams.far_history`).

        The path (nearest scan first) is cut into pieces of about ``segment`` metres (of the
        scans' odometry positions); each piece's readings, in the frame of its newest scan,
        are placed by odometry from the settled pose of the piece after it (the query, at
        the given pose, for the first) and settled as :meth:`settle` does (the best of the
        fits over turns of up to ``+-turn`` rad about that scan, then ICP). All the poses are
        fitted at once, piece by piece (one raster lookup for all their turns).

        Parameters
        ----------
        poses : sequence of Pose2D, length C
            Poses of the query in the map frame (the candidates judged).
        path : sequence of (Scan, Pose2D)
            Earlier scans and their poses in the query's frame (:func:`recent_path`).
        segment, readings, turn : optional
            m of path per piece, readings per piece (evenly thinned), rad of turn; default
            :attr:`LocaliseParams.far_segment`, ``far_readings`` and ``settle_turn``.

        Returns
        -------
        list of (float, list of (int, float, Pose2D))
            Per pose: the readings-weighted mean fit over the pieces (NaN without a piece that
            can be fitted) and each piece's (readings, fit, settled map pose of its newest
            scan), nearest first.
            O(pieces * C * (2 turn / 0.025 + iterations) * readings).
        """
        xyt = np.array([T.as_xytheta() for T in poses], dtype=np.float64).reshape(-1, 3)
        means, pieces = self._chain(xyt, path, segment=segment, readings=readings, turn=turn)
        return [(m, [(n, f, Pose2D(*raw)) for n, f, raw in pc])
                for m, pc in zip(means, pieces, strict=True)]

    def chain_means(self, poses: Sequence[Pose2D], path: Sequence[tuple[Scan, Pose2D]], *,
                    segment: float | None = None, readings: int | None = None,
                    turn: float | None = None) -> list[float]:
        """The mean fits of :meth:`chain_fits` alone (the same numbers), one per pose, without
        building the pieces' poses. O(as chain_fits)."""
        xyt = np.array([T.as_xytheta() for T in poses], dtype=np.float64).reshape(-1, 3)
        return self._chain(xyt, path, segment=segment, readings=readings, turn=turn)[0]

    def _chain(self, xyt: NDArray[np.float64], path: Sequence[tuple[Scan, Pose2D]], *,
               segment: float | None = None, readings: int | None = None,
               turn: float | None = None
               ) -> tuple[list[float], list[list[tuple[int, float, NDArray[np.float64]]]]]:
        """:meth:`chain_fits` of poses given as ``(C, 3)`` rows, without :class:`Pose2D`
        objects (the same numbers: :func:`_composed`, :func:`_stored`,
        :meth:`GlobalMap._refine_rows`): per pose the mean fit, and each piece's (readings,
        fit, settled pose of its newest scan as computed, before :class:`Pose2D` stores it).
        :meth:`_judge_far` and :meth:`shifted_contenders` read only the means."""
        from .geometry import wrap_angle

        p = self.params
        segment = p.far_segment if segment is None else segment
        readings = p.far_readings if readings is None else readings
        turn = max(p.settle_turn, 0.0) if turn is None else turn
        step = 0.025
        k = int(round(turn / step)) if turn > 0 else 0
        thetas = np.arange(-k, k + 1) * step
        # the turns as Pose2D(0, 0, i * step) stores them
        spin = np.asarray(wrap_angle(thetas), dtype=np.float64) + 0.0
        W_prev = xyt
        A_prev = Pose2D(0.0, 0.0, 0.0)
        pieces: list[list[tuple[int, float, NDArray[np.float64]]]] = [[] for _ in range(len(xyt))]
        grid = self.gmap._raster()
        for A, pts in self._pieces(path, segment, readings):
            if pts.shape[0] < 3 or not len(xyt) or grid is None:
                continue
            raw = _composed(W_prev, A_prev.inv() @ A)
            preds = _stored(raw)
            if thetas.size > 1:
                f = self.gmap.fits_xyt(_spun_rows(preds, thetas), pts)
                f = np.nan_to_num(f, nan=-1.0).reshape(len(preds), thetas.size)
                # W @ Pose2D(0, 0, turn): x and y unchanged (x + c * 0 - s * 0 is x), the
                # angles summed
                raw = preds.copy()
                raw[:, 2] = preds[:, 2] + spin[np.argmax(f, axis=1)]
                preds = _stored(raw)
            last, fits = self.gmap._refine_rows(preds, pts)
            if np.isnan(fits).any():
                continue
            moved = ~np.isnan(last[:, 0])
            raw = np.where(moved[:, None], last, raw)
            settled = preds.copy()
            if moved.any():
                settled[moved] = _stored(last[moved])
            n = int(pts.shape[0])
            for c in range(len(xyt)):
                pieces[c].append((n, float(fits[c]), raw[c]))
            W_prev = settled
            A_prev = A
        means = []
        for pc in pieces:
            if not pc:
                means.append(float("nan"))
                continue
            n = np.array([m for m, *_ in pc], dtype=np.float64)
            means.append(float(np.dot(n, [f for _, f, _ in pc]) / n.sum()))
        return means, pieces

    def _pieces(self, path: Sequence[tuple[Scan, Pose2D]], segment: float, readings: int
                ) -> list[tuple[Pose2D, NDArray[np.float64]]]:
        """The pieces of ``path`` (:func:`path_pieces`) as :meth:`_chain` fits them: per piece
        the pose of its newest scan in the query's frame and its readings in that scan's
        frame, evenly thinned to at most ``readings``. Computed once per path object, segment
        and readings (one query's second search fits the same path three times), for the last
        64 paths."""
        def build(path_):
            return {}

        per_path = _cached(self._piece_cache, (path,), build)
        key = (segment, readings)
        if key not in per_path:
            out = []
            for g in path_pieces(path, segment):
                A = g[0][1]
                A_inv = A.inv()
                pts = np.concatenate([(A_inv @ T).apply(s.points()) for s, T in g])
                out.append((A, pts[::max(1, math.ceil(pts.shape[0] / readings))]))
            per_path[key] = out
        return per_path[key]

    def features(self, scan: Scan) -> FeatureSet:
        """``extract_features(scan, oriented=True)``, remembered for the last 64 scans."""
        from .extraction import extract_features

        return _cached(self._feature_cache, (scan,),
                       lambda s: extract_features(s, oriented=True))

    def forget(self, scan: Scan) -> None:
        """Drop the remembered features of ``scan`` (:meth:`features`), so that the next
        :meth:`localise` of it extracts them again (a profiler timing a cold query)."""
        self._feature_cache.pop((id(scan),), None)

    def candidates(self, feats: FeatureSet, *,
                   history: Sequence[tuple[FeatureSet, Pose2D]] = ()
                   ) -> tuple[list[CandidatePose], str]:
        """The candidate poses of a query in the map frame, refined, best map fit first.

        ``single``: its ``n_candidates`` best distinct hypotheses against the whole map;
        ``mcs`` / ``triad``: one per shortlisted place the matcher accepts. Each is refined by
        ICP against the map's readings (:meth:`GlobalMap.refine`).

        With a ``history`` (the robot's recent path, :attr:`LocaliseParams.history`), every
        earlier scan's candidates also propose a pose of the query (through the odometry
        between them), and every pose is refined and fitted with the readings of the query and
        of the earlier scans together: a look-alike of one scan's view (a corridor shifted along
        its length) rarely also explains the metres of path before it. Of the pooled poses, the
        ``path_refined`` with the best unrefined fit (one raster lookup for all,
        :meth:`GlobalMap.fits`, on a quarter of the readings) are refined; the path's readings
        are thinned to ``path_readings``. O(H * n_candidates * n) for H scans of n readings.

        Parameters
        ----------
        feats : FeatureSet
            The query's features, with oriented features (``extract_features(scan,
            oriented=True)``).
        history : sequence of (FeatureSet, Pose2D)
            Earlier scans' features (with oriented features) and their poses in the query's
            frame, ``T_query_scan`` (odometry).

        Returns
        -------
        (list of CandidatePose, str)
            The candidates and, when there are none, why ("no candidate pose" or the
            matcher's reason).
        """
        raw, reason = self.raw_candidates(feats)
        raw = list(raw)
        for h_feats, T_q_h in history:
            T_h_q = T_q_h.inv()
            raw += [(T @ T_h_q, n_c, k, one)
                    for T, n_c, k, one in self.raw_candidates(h_feats)[0]]
        # the path's readings thinned to at most path_readings (the fit is a mean)
        points = self.path_points(feats.oriented.scan_points, history)
        if history and len(raw) > self.params.path_refined:
            quick = self.gmap.fits([T for T, *_ in raw], points[::4])
            order = np.argsort(-np.nan_to_num(quick, nan=0.0), kind="stable")
            raw = [raw[i] for i in order[:self.params.path_refined]]
        refined = []
        for (T_r, f), (_, n_c, k, one) in zip(self.gmap.refine_many([T for T, *_ in raw], points),
                                              raw, strict=True):
            refined.append(CandidatePose(T_r, 0.0 if math.isnan(f) else f, n_c, k, one))
        refined.sort(key=lambda c: -c.fit)
        return refined, reason

    def raw_candidates(self, feats: FeatureSet
                       ) -> tuple[list[tuple[Pose2D, int, int, bool]], str]:
        """The matcher's unrefined candidate poses of one scan, ``(T_world_query, n_matched,
        place, one_correspondence)`` each, and the reason when there are none; computed once
        per feature set.

        A robot localising scan after scan has each scan's candidates from its own step; the
        cache (the last 64 feature sets, by identity) keeps them.
        """
        return _cached(self._raw_cache, (feats,), self._compute_raw)

    def _compute_raw(self, feats: FeatureSet) -> tuple[list[tuple[Pose2D, int, int, bool]],
                                                        str]:
        """Unrefined candidate poses ``(T_world_query, n_matched, place, one)`` and a reason."""
        raw: list[tuple[Pose2D, int, int, bool]] = []
        reason = "no candidate pose"
        if self.matcher_name == "single":
            from .matching.single import _distinct_best

            hyps = self.matcher.hypotheses(self.gmap.world, feats)
            if len(hyps):
                comb = hyps.combined(self.matcher.params.score_weight)
                for i in _distinct_best(hyps, comb, 1.0, k=self.params.n_candidates):
                    raw.append((Pose2D.from_xytheta(hyps.poses[i]), 0, -1,
                                int(hyps.kind[i]) < 3))
        else:
            for k in self.gmap.shortlist(feats, self.params.n_shortlist).tolist():
                r = self.matcher.match(self.gmap.places[k].features, feats)
                if r:
                    raw.append((self.gmap.places[k].T_world_place @ r.T_ref_query,
                                r.n_matched, k, False))
                elif not raw:
                    reason = r.reason
        return raw, reason

    def score_pose(self, T_world: Pose2D, q_img) -> tuple[float, list[int]]:
        """Sensor-model score of the query at ``T_world`` against the map scans that see it.

        Parameters
        ----------
        T_world : Pose2D
            The query's pose in the map frame.
        q_img : mcsmatch.scoring.RangeImage
            The query prepared for the sensor model.

        Returns
        -------
        (float, list of int)
            :func:`mcsmatch.scoring.score_views` score (nats per beam in view) and the views
            (map places) it was computed against, best first (:meth:`_views`).
        """
        from .scoring import score_views

        views = self._views(T_world, q_img)
        T0 = self.gmap.places[views[0]].T_world_place
        s = score_views([(self.gmap.range_image(v), T0.inv() @ self.gmap.places[v].T_world_place)
                         for v in views], q_img, T0.inv() @ T_world)
        return float(s.score), views

    def _views(self, T_world: Pose2D, q_img) -> list[int]:
        """The map scans that see what the query sees, best first (``n_views`` at most).

        Of the ``3 * n_views`` places nearest the pose, those whose own comparison with the
        query has most evidence: beams that hit or conflict (``compared``). A place 1 m away
        facing the other way shares nothing; a place 15 m down the same corridor has most of
        the query's beams "in view" but hits few of them, so ranking by the in-view fraction
        (``overlap``, what this did first) let far views outvote the near ones (ACES scan 93:
        score 0.10 at its true pose, 1.35 against the place 0.1 m away).
        """
        from .scoring import score_alignment

        near = self.gmap.nearest_places((T_world.x, T_world.y), 3 * self.params.n_views)
        rated = []
        for v in near.tolist():
            T_v = self.gmap.places[v].T_world_place
            a = score_alignment(self.gmap.range_image(v), q_img, T_v.inv() @ T_world)
            rated.append((a.compared, v))
        rated.sort(key=lambda t: -t[0])
        good = [v for c, v in rated if c >= _MIN_VIEW_EVIDENCE][:self.params.n_views]
        return good or [rated[0][1]]


def recent_path(scans: Sequence[Scan], i: int, metres: float, *, max_scans: int = 10,
                skip: Callable[[int], bool] | None = None) -> list[tuple[Scan, Pose2D]]:
    """The scans before ``scans[i]`` within ``metres`` of odometry path, with their poses in its
    frame: the ``history`` of :meth:`Localiser.localise` (:func:`mcsmatch.geometry.recent_poses`
    of the scans' odometry).

    Walks back from ``i`` while the path (the sum of the odometry steps between consecutive
    scans) stays within ``metres``, keeping at most ``max_scans`` scans, nearest first. Stops at
    a scan without odometry. ``skip(k)`` leaves scan ``k`` out (the evaluation skips the map's
    own scans: a query must not bring the map's readings with it) but its steps still count.
    O(number of scans walked back).
    """
    from .geometry import recent_poses

    class _Odometry:  # the scans' odometry, read only where the walk goes
        def __getitem__(self, k: int) -> Pose2D | None:
            return scans[k].odometry

        def __len__(self) -> int:
            return len(scans)

    return [(scans[k], T) for k, T in recent_poses(_Odometry(), i, metres, max_poses=max_scans,
                                                    skip=skip)]


def path_pieces(path: Sequence[tuple[Scan, Pose2D]], segment: float
                ) -> list[list[tuple[Scan, Pose2D]]]:
    """A path (nearest scan first, poses in the query's frame) cut into pieces of about
    ``segment`` metres of the scans' positions, walked from the query (the pieces of
    :meth:`Localiser.chain_fits`). O(len(path)).

    >>> p = [(None, Pose2D(-float(k), 0.0, 0.0)) for k in range(1, 8)]
    >>> [[T.x for _, T in g] for g in path_pieces(p, 2.5)]
    [[-1.0, -2.0, -3.0], [-4.0, -5.0, -6.0], [-7.0]]
    """
    groups: list[list[tuple[Scan, Pose2D]]] = []
    walked, prev, start = 0.0, Pose2D(0.0, 0.0, 0.0), 0.0
    for s, T in path:
        walked += math.hypot(T.x - prev.x, T.y - prev.y)
        prev = T
        if not groups or walked - start > segment:
            groups.append([])
            start = walked
        groups[-1].append((s, T))
    return groups


def query_paths(scans: Sequence[Scan], gmap: GlobalMap, metres: float, *, max_scans: int
                ) -> list[tuple[Scan, list[tuple[Scan, Pose2D]]]]:
    """The queries of a run against a map built from it, each with its :func:`recent_path`.

    A query is every scan with a true pose that is not a map place (a scan is known by its
    index in its log, its position when the index is unknown); the map's scans are left out of
    every path (a query must not bring the map's readings with it). O(scans * path).
    """
    in_map = {p.scan_index for p in gmap.places}

    def key(i: int) -> int:
        return scans[i].index if scans[i].index >= 0 else i

    return [(s, recent_path(scans, i, metres, max_scans=max_scans,
                            skip=lambda k: key(k) in in_map))
            for i, s in enumerate(scans) if key(i) not in in_map and s.true_pose is not None]


def query_tasks(scans: Sequence[Scan], gmap: GlobalMap, params: LocaliseParams | None = None
                ) -> list[tuple[Scan, list[tuple[Scan, Pose2D]], list[tuple[Scan, Pose2D]]]]:
    """The queries of a run against a map built from it, each with its recent path
    (:attr:`LocaliseParams.history`) and its longer path (:attr:`LocaliseParams.far_history`;
    empty when ``history`` is 0 or ``far_history`` does not reach further): the arguments of
    :meth:`Localiser.localise_along`, in the order of :func:`evaluate_localisation`
    (:func:`query_paths`). O(scans * path).
    """
    params = params or LocaliseParams()
    near = query_paths(scans, gmap, params.history, max_scans=params.history_scans)
    if params.history > 0 and params.far_history > params.history:
        far = [f for _, f in query_paths(scans, gmap, params.far_history,
                                         max_scans=params.far_history_scans)]
    else:
        far = [[] for _ in near]
    return [(q, h, f) for (q, h), f in zip(near, far, strict=True)]


def distinct_candidates(cands: Sequence[CandidatePose], n: int | None = None
                        ) -> list[CandidatePose]:
    """The candidates more than 1 m or 0.2 rad from every better one (in the given order, best
    first), at most ``n`` of them (``None``: all): the contenders of
    :meth:`Localiser._judge_far`. O(len(cands) * n).
    """
    kept: list[CandidatePose] = []
    for c in cands:
        if n is not None and len(kept) >= n:
            break
        if all(different_answers(c.T_world_query, k.T_world_query) for k in kept):
            kept.append(c)
    return kept


def _cached(cache: dict[tuple[int, ...], tuple[tuple, Any]], objs: tuple,
            fn: Callable[..., Any], size: int = 64) -> Any:
    """``fn(*objs)``, remembered for the last ``size`` tuples of objects, by identity (the
    objects are kept, so their ids cannot be reused while cached)."""
    key = tuple(id(o) for o in objs)
    hit = cache.get(key)
    if hit is None or any(a is not b for a, b in zip(hit[0], objs, strict=True)):
        hit = (objs, fn(*objs))
        cache[key] = hit
        while len(cache) > size:
            cache.pop(next(iter(cache)))
    return hit[1]


def mask_scan(scan: Scan, visible: float, rng: np.random.Generator | int | None = None) -> Scan:
    """The scan with all but one contiguous sector of its beams hidden (set to NaN: unknown).

    The occlusion experiment's model of a robot boxed in by people or furniture: a fraction
    ``visible`` of the beams (one sector at a random start, ``rng``) keeps its readings, the rest
    read "unknown", so feature extraction claims nothing there (no phantom edges at the mask).

    Raises
    ------
    MCSMatchError
        When ``visible`` is not in [0, 1].
    """
    if not (isinstance(visible, int | float) and 0.0 <= visible <= 1.0):
        raise MCSMatchError(f"visible fraction must be in [0, 1], got {visible!r}")
    n = scan.n_beams
    keep = int(round(visible * n))
    if keep >= n:
        return scan
    gen = np.random.default_rng(rng)
    start = int(gen.integers(0, n - keep + 1))
    ranges = np.full(n, np.nan)
    ranges[start:start + keep] = scan.ranges[start:start + keep]
    return Scan(ranges, scan.angles, timestamp=scan.timestamp, odometry=scan.odometry,
                true_pose=scan.true_pose, max_range=scan.max_range, min_range=scan.min_range,
                index=scan.index)


def different_answers(a: Pose2D, b: Pose2D) -> bool:
    """Two poses are different answers: more than 1 m or 0.2 rad apart (the localiser's test
    of a rival, a contender and a distinct candidate).

    >>> different_answers(Pose2D(0, 0, 0), Pose2D(0.9, 0, 0.1))
    False
    >>> different_answers(Pose2D(0, 0, 0), Pose2D(0, 0, 0.3))
    True
    """
    from .pose import pose_error

    d, t = pose_error(a, b)
    return d > 1.0 or t > 0.2


_WARMED: set[str] = set()


def _localise_chunk(task: tuple[GlobalMap, str, LocaliseParams,
                                 list[tuple[Scan, list[tuple[Scan, Pose2D]],
                                            list[tuple[Scan, Pose2D]]]]]
                    ) -> list[Localisation]:
    gmap, name, params, queries = task
    loc = Localiser(gmap, name, params)
    if queries and name not in _WARMED:  # pay the one-time imports outside the timed queries
        Localiser(gmap, name, params).localise(queries[0][0])
        _WARMED.add(name)
    out = []
    for q, history, far in queries:
        out.append(loc.localise_along(q, history, far))
    return out


def evaluate_localisation(scans: Sequence[Scan], *, every: int = 10,
                          matchers: Sequence[str] = LOCALISE_MATCHERS,
                          params: LocaliseParams | None = None, executor=None,
                          jobs: int = 1, log: str = "",
                          distance_tol: float = 0.5, angle_tol: float = 0.2,
                          gmap: GlobalMap | None = None,
                          progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Build the map from every ``every``-th scan and localise every other scan against it.

    Each query brings the scans of its last :attr:`LocaliseParams.history` metres of path
    (:func:`recent_path`; the map's own scans left out, so that no query carries the map's
    readings), as a robot that keeps driving would, and the scans of its last
    :attr:`LocaliseParams.far_history` metres (the longer path its contenders are judged on;
    none with ``history`` 0).

    The queries go in chunks (about four per worker, at least 16 queries each) through
    ``executor`` (anything with ``.submit`` or ``.map``; ``None``: in this process), in order,
    with the same results either way. ``progress(done, total)``, when given, is called after
    each chunk with the queries done over all matchers (the library never prints).

    Returns
    -------
    dict
        ``{"map": {...}, "results": [summary per matcher], "records": {matcher: [...]}}``. A
        summary has the keys of ``mcsmatch localise --json``: ``matcher``, ``log``, ``queries``,
        ``map_places``, ``localised``, ``correct``, ``success_rate`` (correct / queries),
        ``false_rate`` (wrong / localised), ``median_ms``, ``p95_ms`` (wall time per query),
        plus ``median_cpu_ms``, ``p95_cpu_ms`` (process CPU time) and ``single_correspondence``
        (accepted from one oriented correspondence), ``history_m`` (metres of recent path
        that joined each query, :attr:`LocaliseParams.history`) and ``with_path`` (queries
        that had at least one earlier scan on it: none in a log without odometry, such as
        orebro, where every query is the scan alone). A record per query: scan
        index, the earlier scans that joined it (``path_scans``), distance to the nearest map
        place, accepted, correct, errors, ms, fit, rival fit, reason, the scans of the longer
        path (``far_scans``), the fits over it (``far_fit``, ``far_rival_fit``), the second
        search's shift of the answer along its heading (``shift_m``, 0 without), the answer's
        ``pose`` and the corrected one (``true_pose``; x, y in m, theta in rad).
    """
    from .pose import pose_error

    gmap = gmap or GlobalMap.from_scans(scans, every=every)
    params = params or LocaliseParams()
    out: dict[str, Any] = {"map": {"places": len(gmap), "every": every,
                                   "place_scans": sorted(p.scan_index for p in gmap.places)},
                           "results": [], "records": {}}
    from .evaluation.run import run_tasks

    tasks = query_tasks(scans, gmap, params)
    queries = [q for q, *_ in tasks]
    size = max(16, math.ceil(len(queries) / (4 * max(jobs, 1))))
    chunks = [tasks[i:i + size] for i in range(0, len(tasks), size)]
    total = len(queries) * len(matchers)
    for m, name in enumerate(matchers):
        def on_done(k: int, m: int = m) -> None:
            if progress is not None:
                progress(m * len(queries) + min((k + 1) * size, len(queries)), total)

        parts = run_tasks(_localise_chunk, [(gmap, name, params, c) for c in chunks],
                          None if jobs <= 1 else executor, on_done)
        results = [res for part in parts for res in part]
        records = []
        for (q, history, far), res in zip(tasks, results, strict=True):
            near = float(np.min(np.hypot(*(gmap.positions - [q.true_pose.x, q.true_pose.y]).T)))
            rec: dict[str, Any] = {"scan": q.index, "path_scans": len(history),
                                   "nearest_place_m": near,
                                   "accepted": bool(res.accepted), "ms": 1000.0 * res.seconds,
                                   "cpu_ms": 1000.0 * res.cpu_seconds,
                                   "score": None if math.isnan(res.score) else res.score,
                                   "n_matched": res.n_matched,
                                   "single_correspondence": res.single_correspondence,
                                   "fit": None if math.isnan(res.fit) else res.fit,
                                   "rival_fit": (None if math.isnan(res.rival_fit)
                                                 else res.rival_fit),
                                   "reason": res.reason, "far_scans": len(far),
                                   "far_fit": (None if math.isnan(res.far_fit)
                                               else res.far_fit),
                                   "far_rival_fit": (None if math.isnan(res.far_rival_fit)
                                                     else res.far_rival_fit),
                                   "shift_m": res.shift,
                                   "correct": False, "error_m": None, "error_rad": None,
                                   "pose": None,
                                   "true_pose": list(q.true_pose.as_xytheta())}
            if res.T_world_query is not None:
                d, a = pose_error(res.T_world_query, q.true_pose)
                rec.update(error_m=d, error_rad=a, pose=list(res.T_world_query.as_xytheta()),
                           correct=bool(res.accepted and d <= distance_tol and a <= angle_tol))
            records.append(rec)
        ms = np.array([r["ms"] for r in records]) if records else np.zeros(0)
        cpu = np.array([r["cpu_ms"] for r in records]) if records else np.zeros(0)
        localised = sum(r["accepted"] for r in records)
        correct = sum(r["correct"] for r in records)
        out["results"].append({
            "matcher": name, "log": log, "history_m": params.history,
            "queries": len(records), "map_places": len(gmap),
            "localised": localised, "correct": correct,
            "success_rate": correct / len(records) if records else float("nan"),
            "false_rate": (localised - correct) / localised if localised else 0.0,
            "median_ms": float(np.median(ms)) if ms.size else float("nan"),
            "p95_ms": float(np.percentile(ms, 95)) if ms.size else float("nan"),
            "median_cpu_ms": float(np.median(cpu)) if cpu.size else float("nan"),
            "p95_cpu_ms": float(np.percentile(cpu, 95)) if cpu.size else float("nan"),
            "single_correspondence": sum(r["single_correspondence"] and r["accepted"]
                                         for r in records),
            "with_path": sum(r["path_scans"] > 0 for r in records)})
        out["records"][name] = records
    return out


# ---------------------------------------------------------------------------------------------
# figures (drawn into an Axes the caller passes; the library never picks a backend)

_COLOURS = {"single": "tab:green", "mcs": "tab:blue", "triad": "tab:orange"}
#: Marker and line style per matcher: where two matchers have the same rate (both 1.0), the
#: larger open ring, the square and the dashes keep both visible.
_STYLES = {"single": dict(marker="o", ms=10, mfc="none", mew=2, ls="-"),
           "mcs": dict(marker="s", ms=5, ls="--"), "triad": dict(marker="^", ms=6, ls=":")}


def plot_success_vs_distance(out: dict[str, Any], ax, *, bins: Sequence[float] = (
        0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 5.0)) -> None:
    """Success rate against distance to the nearest map place, one line per matcher.

    The number of queries in each distance bin (the same for every matcher) is written above the
    x axis: a bin of a few queries is not a trend. Queries beyond the last edge are not drawn.
    """
    edges = np.asarray(bins, dtype=np.float64)
    centres = 0.5 * (edges[:-1] + edges[1:])
    count: list[int] = []
    for name, records in out["records"].items():
        near = np.array([r["nearest_place_m"] for r in records])
        ok = np.array([r["correct"] for r in records], dtype=float)
        rate, count = [], []
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            m = (near >= lo) & (near < hi)
            rate.append(ok[m].mean() if m.any() else np.nan)
            count.append(int(m.sum()))
        ax.plot(centres, rate, color=_COLOURS.get(name), label=name,
                **_STYLES.get(name, dict(marker="o", ls="-")))
    for x, c in zip(centres, count):  # in a strip below 0, clear of the curves
        ax.annotate(str(c), (x, -0.06), ha="center", va="center", fontsize=7, color="0.35")
    ax.axhline(0.0, color="0.7", lw=0.8)
    ax.set_xlabel("distance to the nearest map place (m; numbers: queries in the bin)")
    ax.set_ylabel("correctly localised (0.5 m, 0.2 rad)")
    ax.set_ylim(-0.11, 1.06)  # room above 1.0 for the markers
    ax.set_yticks(np.linspace(0.0, 1.0, 6))
    ax.grid(alpha=0.3)
    log = out["results"][0]["log"] if out["results"] else ""
    ax.set_title(f"global localisation, {log}\nmap every {out['map']['every']} scans", fontsize=10)
    ax.legend()


def plot_localisation_map(out: dict[str, Any], gmap: GlobalMap, matcher: str, ax) -> None:
    """The map's readings (grey), its places (black), and every query of a matcher: correct
    (green dot, at the estimate), wrong (red cross at the estimate, joined by a red line to a
    red ring at the corrected pose) and not localised (open grey-blue square at the corrected
    pose, where the robot really was). Every query the title counts is drawn; a record without
    ``true_pose`` (written before it was recorded) draws only its estimate.
    """
    pts = gmap.world.oriented.scan_points if gmap.world.oriented is not None else np.zeros((0, 2))
    ax.plot(pts[::3, 0], pts[::3, 1], ",", color="0.6")
    ax.plot(gmap.positions[:, 0], gmap.positions[:, 1], "k.", ms=3, label="map places")
    recs = out["records"][matcher]
    good = np.array([r["pose"][:2] for r in recs if r["correct"]]).reshape(-1, 2)
    bad = [r for r in recs if r["accepted"] and not r["correct"]]
    none = [r for r in recs if not r["accepted"]]
    ax.plot(good[:, 0], good[:, 1], ".", color="tab:green", ms=4,
            label=f"correct ({len(good)})")
    lost = np.array([r["true_pose"][:2] for r in none if r.get("true_pose")]).reshape(-1, 2)
    ax.plot(lost[:, 0], lost[:, 1], "s", mfc="none", mec="tab:blue", ms=5, mew=1.2,
            label=f"not localised ({len(none)}), at the truth")
    for r in bad:
        if r.get("true_pose"):
            ax.plot([r["pose"][0], r["true_pose"][0]], [r["pose"][1], r["true_pose"][1]], "-",
                    color="tab:red", lw=0.9)
            ax.plot(r["true_pose"][0], r["true_pose"][1], "o", mfc="none", mec="tab:red", ms=6)
        ax.plot(r["pose"][0], r["pose"][1], "x", color="tab:red", ms=7, mew=1.5)
    if bad:
        ax.plot([], [], "x-", color="tab:red", lw=0.9,
                label=f"wrong ({len(bad)}): estimate, line to the truth (ring)")
    ax.set_title(f"{matcher}: {len(good)} correct, {len(bad)} wrong, {len(none)} not localised "
                 f"of {len(recs)}")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="best", fontsize=8)
