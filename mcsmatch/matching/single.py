"""The single-correspondence matcher (``single``): one oriented feature fixes the pose.

After Fraundorfer and Bischof, "Global localization from a single feature correspondence"
(seed 002, §3 and Algorithm 1), in 2D. A corner, a segment with real end points or a foreground
edge with its normal carries a full local frame (:mod:`mcsmatch.oriented`), so one correspondence
between a ref feature and a query feature gives the relative pose
``T_ref_query = T_ref_fr @ T_query_fq.inv()``. The matcher:

1. **Anchors.** Every oriented feature of each set is an anchor; so is every point feature paired
   with each of its ``pair_neighbours`` nearest points (frame at the point, heading to the
   neighbour, descriptor: their distance). Pairs make the matcher work on point-only sets (the
   contract suite's random scenes) and add hypotheses where oriented features are few.
2. **Candidate correspondences in order of descriptor distance.** Per kind, a KD-tree over the ref
   anchors' scaled descriptors (:attr:`SingleParams.descriptor_scale`); each query anchor's nearest
   ref anchors whose ``shape`` agrees within tolerance; all candidates sorted by distance and cut
   at ``max_hypotheses`` (2000, where the seed stops).
3. **Each gives a pose**, judged (vectorised over all of them) by how many *other* features it
   verifies: query points within ``d_max`` of a ref point, query lines whose midpoint lies within
   ``d_max`` of a ref line sample with the same direction.
4. **Sensor-model score** of the best ``n_scored``: a likelihood field, the mean over (up to
   ``n_score_points``) query readings of ``exp(-d^2 / 2 sigma^2)``, ``d`` the distance to the
   nearest ref reading (``score_sigma``). This is the "equivalent" the issue allows while the
   range-image sensor model (:mod:`mcsmatch.scoring`) is not in use here: it needs only the raw
   readings a :class:`~mcsmatch.features.OrientedFeatures` carries, so it also works against a
   global map made of many scans. Hypotheses are ranked by ``verified + score_weight * score``.
5. **Sub-sampling (Algorithm 1).** For the ``n_refine`` best correspondences of oriented
   features, ``n_subsamples`` random subsets of ``subsample_size`` supporting readings per line
   (the seed's n = 50, p = 10) re-estimate the query feature's frame; each gives one more
   hypothesis, judged the same way. The best of all goes to the shared verification
   (:func:`~mcsmatch.matching.base.verify_pose`: one-to-one nearest neighbours, least-squares
   refit).
6. **Acceptance.** The shared rule (``N`` verified features, ``min_constraint``, the odometry
   gate); *or*, when fewer than ``N`` features verify, **one oriented correspondence alone**: its
   query support readings lie on the ref feature's (``single_support`` of them within
   ``support_tol``) and the sensor-model score reaches ``single_min_score``. The result says so:
   ``reason`` starts with "accepted from one oriented correspondence", ``info["support"]`` is the
   number of verified features, ``info["single_correspondence"]`` is True.

Complexity: O(A log A) for ``A`` anchors (KD-trees, cached per feature set: a global map is
indexed once), then O(H (P + L) log) for ``H <= max_hypotheses`` hypotheses of ``P`` points and
``L`` lines, plus O(n_scored * n_score_points log n) for the score.

Speed (issue 11: p95 under 50 ms per localisation query). Against a map (a ref of more than
3000 readings) every look-up of steps 3 and 4 is one read of a raster of its answer ("a ref
point within ``d_max``", the line's angle, the likelihood term; :meth:`_Grid.derived`), done for
all poses and points in one C loop (``mcsmatch/matching/_raster.c``, built at install like the
clique kernel) or in numpy when it is not built, with the same cells, counts and values
(``tests/test_single_speed.py``). A query's index builds no KD-tree or raster (only a ref
needs them). Measured (``benchmarks/bench_localise.py``, one run, load 4-7; medians): on CSAIL
the 200-pose verification count takes 69 us compiled, 179 us in numpy, 333 us as before
(bounds-masked look-ups), the likelihood score 70 / 231 / 619 us; the hypotheses of every
25th query against the whole map 3.8 ms per query compiled, 4.8 ms in numpy. ``mcsmatch
localise LOG --matcher single`` (this code and the previous one side by side, the same
answers): median / p95 CPU ms per query csail 52.4 / 76.4 -> 44.5 / 72.4, aces 41.7 / 55.4
-> 36.4 / 49.8, intel 35.0 / 49.5 -> 31.9 / 47.1.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import cached_property
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from .._deadline import expired, now
from ..features import FeatureSet, OrientedKind
from ..geometry import Pose2D, wrap_angle
from ..scan import Scan
from .base import AcceptanceParams, BaseMatcher, MatchResult, position_constraint, verify_pose
from .protocol import Candidates, Hypothesis
from .registry import register_matcher

try:  # the compiled raster look-ups (_raster.c); numpy gives the same answers without them
    import mcsmatch.matching._raster as _native
except ImportError:  # pragma: no cover - exercised by switching it off in the tests
    _native = None

__all__ = ["SingleParams", "SingleMatcher", "Hypotheses", "PAIR_KIND", "anchor_votes"]

#: Anchor kind of a point pair (after the three :class:`~mcsmatch.features.OrientedKind`).
PAIR_KIND = 3
#: A line and a point: frame at the foot of the perpendicular, heading along the line's normal.
LINE_POINT_KIND = 4
#: Two non-parallel lines: frame at their intersection, heading along the first one's normal.
LINE_LINE_KIND = 5
_N_KINDS = 6


def _base_kind(code):
    """Anchor kind codes >= 10 carry sub-kinds (point kinds) in their tens: ``code % 10``."""
    return np.where(np.asarray(code) >= 10, np.asarray(code) % 10, np.asarray(code))


@dataclass(frozen=True, slots=True)
class SingleParams:
    """Parameters of the ``single`` matcher (module docstring for the algorithm).

    Attributes
    ----------
    max_hypotheses : int
        Candidate correspondences evaluated at most (the seed stops at 2000).
    batch_size : int
        Candidates are evaluated in batches of this many, in descriptor order...
    stop_fraction, stop_score : float
        ...and the search stops after a batch whose best hypothesis verifies at least this
        fraction of the query's features (and ``N``) with a sensor-model score of at least
        ``stop_score`` (when the sets carry raw readings): a later candidate, further down the
        descriptor order, would rarely beat it (RANSAC's adaptive stopping, in spirit). The
        result is then marked not optimal. ``stop_fraction > 1`` evaluates every candidate.
        0.8: on a third of Intel's queries against its whole map (``mcsmatch localise``),
        0.5 -> 0.8 raised the correct localisations from 91.4 to 93.0 % for 15 % more time.
    n_subsamples, subsample_size : int
        Algorithm 1's ``n`` and ``p`` (the seed's 50 and 10): subsets per refined correspondence
        and readings per line in each.
    n_refine : int
        Best oriented correspondences whose support is sub-sampled (3: 150 more hypotheses,
        a few ms against a whole map).
    n_scored : int
        Best hypotheses (by verified features) that get the sensor-model score.
    n_score_points : int
        Query readings the score uses at most (evenly spaced in scan order).
    score_sigma : float
        m. Likelihood-field width: 0.1 m covers the ref's own beam spacing at 5 m (9 cm at 1
        degree) and the 1-3 cm range noise.
    score_weight : float
        A perfect score weighs as much as this many verified features (10: about one scan's
        worth of features on Intel, 11 per scan, so both kinds of evidence count).
    pair_neighbours : int
        Nearest points each point is paired with as an anchor.
    pair_max_distance : float
        m. Longest anchor pair (longer pairs: more leverage, less chance both are seen).
    descriptor_scale : tuple of float
        Descriptor units per kind: ``(shape, context)`` for corners (0.1 rad, 0.5 m), segments
        (0.15 m, 0.5 m), edges (0.1, 0.5 m), point pairs (0.05 m), line-point anchors (signed
        distance, 0.05 m) and line-line anchors (angle between the normals, 0.03 rad);
        distances in the KD-tree are in these units. Roughly the measurement noise of each, so a
        difference of 1 is "one sigma".
    shape_tolerance : tuple of float
        Largest ``shape`` difference of a candidate, per kind: corners 0.25 rad, segments 0.3 m
        (plus 10 % of the length: end points are a beam spacing uncertain), edges 0.5 (the
        handedness must agree), pairs 0.15 m, line-point 0.15 m, line-line 0.1 rad.
    line_anchor_reach : float
        m. A line-point anchor needs the point's foot within this of the segment and the point
        within ``pair_max_distance`` / 2 of the line; a line-line anchor needs the intersection
        within this of both segments (3 m: a room's width; farther, a line's angle error moves
        the intersection too much).
    support_tol : float
        m. A query support reading agrees with the ref feature within this of a ref support
        reading (twice the ref's beam spacing at 3 m plus noise).
    single_support : float
        Fraction of the query feature's support that must agree for a one-correspondence match.
    single_min_score : float
        Sensor-model score a one-correspondence match needs (0.6: most of the scan explained).
    min_score : float
        Sensor-model score every accepted match needs, when both sets carry raw readings (0:
        off, the shared rule alone; the global localisation sets it).
    seed : int
        Seeds the subset draws (results are reproducible).
    time_limit : float or None
        Seconds for the whole match after feature extraction (issue 10: limits that hold). The
        search is not sized beforehand (it is at most ``max_hypotheses`` candidates); the
        deadline is a hard stop read between steps: after each batch of candidates (the first
        batch is always evaluated), before the sub-sampling, and before each verification
        after the first. At the stop the best so far goes on to verification and acceptance,
        ``info["timed_out"]`` says which step stopped and the result is not optimal. Default
        1.0 s, as for the other matchers: a scan pair takes a few ms and one query against a
        whole Intel map at most about 0.25 s on a loaded machine, so it binds only on a far
        larger map or a machine far slower than that. ``None``: unbounded. The one-time index
        of a feature set (its KD-trees, cached per set: a map is indexed once) is built before
        the clock can stop it.
    """

    max_hypotheses: int = 2000
    batch_size: int = 200
    stop_fraction: float = 0.8
    stop_score: float = 0.6
    n_subsamples: int = 50
    subsample_size: int = 10
    n_refine: int = 3
    n_scored: int = 40
    n_score_points: int = 60
    score_sigma: float = 0.1
    score_weight: float = 10.0
    pair_neighbours: int = 4
    pair_max_distance: float = 10.0
    descriptor_scale: tuple[tuple[float, float], ...] = ((0.1, 0.5), (0.15, 0.5), (0.1, 0.5),
                                                         (0.05, 1.0), (0.05, 1.0),
                                                         (0.03, 1.0))
    shape_tolerance: tuple[float, ...] = (0.25, 0.3, 0.5, 0.15, 0.15, 0.1)
    line_anchor_reach: float = 3.0
    support_tol: float = 0.1
    single_support: float = 0.8
    single_min_score: float = 0.6
    min_score: float = 0.0
    seed: int = 0
    time_limit: float | None = 1.0

    def __post_init__(self) -> None:
        t = self.time_limit
        if t is not None and (isinstance(t, bool) or not isinstance(t, (int, float))
                              or not (math.isfinite(t) and t > 0)):
            raise ValueError(f"SingleParams.time_limit must be positive (or None), got {t!r}")
        for name in ("max_hypotheses", "subsample_size", "n_scored", "n_score_points",
                     "pair_neighbours", "batch_size"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"SingleParams.{name} must be an integer >= 1, got {value!r}")
        for name in ("n_subsamples", "n_refine"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 0:
                raise ValueError(f"SingleParams.{name} must be an integer >= 0, got {value!r}")
        for name in ("score_sigma", "pair_max_distance", "support_tol"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"SingleParams.{name} must be finite and > 0, got {value!r}")
        for name in ("score_weight", "single_support", "single_min_score", "min_score",
                     "stop_fraction", "stop_score"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"SingleParams.{name} must be finite and >= 0, got {value!r}")
        if len(self.descriptor_scale) != _N_KINDS or len(self.shape_tolerance) != _N_KINDS:
            raise ValueError("descriptor_scale and shape_tolerance need one entry per anchor "
                             "kind (corner, segment, edge, pair, line-point, line-line)")


# ---------------------------------------------------------------------------------------------
# anchors and the per-feature-set index (cached: a global map is indexed once)


class _Index:
    """A feature set's anchors (eager) and its look-up structures (built on first use).

    The anchors (kinds, frames, descriptors) are needed on both sides of a match; the
    KD-trees and rasters only when the set is the ref. A query's index therefore builds none
    of them (about half of its cost), and a map builds each once (the index is cached).
    """

    def __init__(self, fs: FeatureSet, p: SingleParams, kinds, frames, shape, scaled,
                 oriented_row, pair_point, source_line) -> None:
        self._fs, self._p = fs, p
        self.kinds: NDArray[np.int64] = kinds  # (A,)
        self.frames: NDArray[np.float64] = frames  # (A, 3)
        self.shape: NDArray[np.float64] = shape  # (A,)
        self.scaled: NDArray[np.float64] = scaled  # (A, 3) descriptor in KD-tree units
        self.oriented_row: NDArray[np.int64] = oriented_row  # (A,) row in features.oriented
        self.pair_point: NDArray[np.int64] = pair_point  # (A,) point of a pair / line-point
        self.source_line: NDArray[np.int64] = source_line  # (A,) (first) line of a line anchor
        #: kind -> anchor indices of that kind
        self.selections: dict[int, NDArray[np.int64]] = {
            kind: np.flatnonzero(kinds == kind) for kind in np.unique(kinds).tolist()}
        o = fs.oriented
        self.scan_points: NDArray[np.float64] = o.scan_points if o is not None \
            else np.zeros((0, 2))

    @cached_property
    def trees(self) -> dict[int, Any]:
        """kind -> (cKDTree of the scaled descriptors, anchor indices)."""
        from scipy.spatial import cKDTree

        return {kind: (cKDTree(self.scaled[sel]), sel) for kind, sel in self.selections.items()}

    @cached_property
    def point_tree(self) -> Any:
        from scipy.spatial import cKDTree

        return cKDTree(self._fs.points) if self._fs.n_points else None

    @cached_property
    def _line_samples(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Points every <= 0.25 m along each line (end points included) and their lines' angle."""
        fs = self._fs
        if not fs.n_lines:
            return np.zeros((0, 2)), np.zeros(0)
        samples, alphas = [], []
        for (a, b), alpha in zip(fs.line_endpoints, fs.line_alpha, strict=True):
            m = max(2, int(math.ceil(float(np.hypot(*(b - a))) / 0.25)) + 1)
            t = np.linspace(0.0, 1.0, m)[:, None]
            samples.append(a + t * (b - a))
            alphas.append(np.full(m, alpha))
        return np.concatenate(samples), np.concatenate(alphas)

    @cached_property
    def line_tree(self) -> Any:
        from scipy.spatial import cKDTree

        return cKDTree(self._line_samples[0]) if self._fs.n_lines else None

    @property
    def line_sample_alpha(self) -> NDArray[np.float64]:
        return self._line_samples[1]

    @cached_property
    def scan_tree(self) -> Any:
        from scipy.spatial import cKDTree

        return cKDTree(self.scan_points) if self.scan_points.shape[0] else None

    @cached_property
    def grids(self) -> dict[str, _Grid] | None:
        """``"scan"``, ``"points"``, ``"lines"`` rasters for a large ref (a map), else None."""
        if self.scan_points.shape[0] <= _GRID_MIN_READINGS:
            return None
        fs = self._fs
        margin = 4.0 * self._p.score_sigma + 1.0
        grids = {"scan": _Grid(self.scan_points, _GRID_RES, margin)}
        if fs.n_points:
            grids["points"] = _Grid(fs.points, _GRID_RES, margin)
        if fs.n_lines:
            grids["lines"] = _Grid(self._line_samples[0], _GRID_RES, margin)
        return grids


class _Grid:
    """A raster over a large ref (a global map): O(1) look-ups instead of KD-tree queries.

    Built with a Euclidean distance transform (``scipy.ndimage.distance_transform_edt``) of the
    cells holding ref points: each cell knows its distance to the nearest ref point and which
    one it is. Look-ups are exact up to the cell size (``res``, 5 cm: half the likelihood
    field's sigma). Cells outside the raster count as far from everything.
    """

    def __init__(self, pts: NDArray[np.float64], res: float, margin: float,
                 max_cells: int = 6_000_000) -> None:
        from scipy.ndimage import distance_transform_edt

        lo = pts.min(axis=0) - margin
        hi = pts.max(axis=0) + margin
        while np.prod(np.ceil((hi - lo) / res)) > max_cells:
            res *= 1.5
        self.lo, self.res = lo, res
        self.shape = tuple(int(v) for v in np.ceil((hi - lo) / res) + 1)
        cell = self._cells(pts)
        occupied = np.ones(self.shape, dtype=bool)
        occupied[cell[:, 0], cell[:, 1]] = False
        owner = np.full(self.shape, -1, dtype=np.int64)
        owner[cell[:, 0], cell[:, 1]] = np.arange(pts.shape[0])
        dist, (ix, iy) = distance_transform_edt(occupied, sampling=res, return_indices=True)
        self.dist = dist.astype(np.float32)
        self.nearest = owner[ix, iy]
        self._derived: dict[Any, NDArray[Any]] = {}

    def _cells(self, pts: NDArray[np.float64]) -> NDArray[np.int64]:
        return np.floor((pts - self.lo) / self.res + 0.5).astype(np.int64)

    def lookup(self, pts: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """``(distance (K,), nearest ref point (K,))``; ``inf`` and -1 outside the raster."""
        c = self._cells(pts)
        inside = ((c[:, 0] >= 0) & (c[:, 0] < self.shape[0]) & (c[:, 1] >= 0)
                  & (c[:, 1] < self.shape[1]))
        cx, cy = np.where(inside, c[:, 0], 0), np.where(inside, c[:, 1], 0)
        d = np.where(inside, self.dist[cx, cy], np.inf)
        return d, np.where(inside, self.nearest[cx, cy], -1)

    def flat_cells(self, x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.int64]:
        """Flat indices into a :meth:`derived` raster of the points ``(x, y)`` (any shape).

        The cells :meth:`lookup` computes, shifted by the derived rasters' one-cell pad; a
        point outside the raster lands in the pad (clipped), which holds the "far" value. One
        gather instead of :meth:`lookup`'s bounds masks: the same answers, a third of the work.
        """
        n0, n1 = self.shape
        cx = np.floor((x - self.lo[0]) / self.res + 0.5).astype(np.int64)
        cy = np.floor((y - self.lo[1]) / self.res + 0.5).astype(np.int64)
        cx += 1
        cy += 1
        np.clip(cx, 0, n0 + 1, out=cx)
        np.clip(cy, 0, n1 + 1, out=cy)
        cx *= n1 + 2
        cx += cy
        return cx

    def _args(self, poses: NDArray[np.float64], pts: NDArray[np.float64]) -> tuple:
        poses = np.ascontiguousarray(poses, dtype=np.float64)
        return (np.ascontiguousarray(pts, dtype=np.float64), poses, np.cos(poses[:, 2]),
                np.sin(poses[:, 2]), float(self.lo[0]), float(self.lo[1]), float(self.res),
                int(self.shape[0]), int(self.shape[1]))

    def cells_of(self, poses: NDArray[np.float64], pts: NDArray[np.float64]
                 ) -> NDArray[np.int64]:
        """``(H, K)`` :meth:`flat_cells` of the points ``(K, 2)`` under each pose ``(H, 3)``
        (compiled when :mod:`._raster` is built: one pass, the same cells)."""
        if _native is None or not poses.shape[0] or not pts.shape[0]:
            return self.flat_cells(*_apply_xy(poses, pts))
        out = np.empty((poses.shape[0], pts.shape[0]), dtype=np.int64)
        _native.cells(*self._args(poses, pts), out)
        return out

    def count(self, mask: NDArray[np.bool_], poses: NDArray[np.float64],
              pts: NDArray[np.float64]) -> NDArray[np.int64]:
        """``(H,)``: per pose, the points whose cell is set in the :meth:`derived` ``mask``."""
        if _native is None or not poses.shape[0] or not pts.shape[0]:
            return mask[self.flat_cells(*_apply_xy(poses, pts))].sum(axis=1)
        out = np.empty(poses.shape[0], dtype=np.int64)
        _native.count(*self._args(poses, pts), mask, out)
        return out

    def gather(self, values: NDArray[np.float32], poses: NDArray[np.float64],
               pts: NDArray[np.float64]) -> NDArray[np.float32]:
        """``(H, K)``: the float32 :meth:`derived` raster ``values`` at each moved point."""
        if _native is None or not poses.shape[0] or not pts.shape[0]:
            return values[self.flat_cells(*_apply_xy(poses, pts))]
        out = np.empty((poses.shape[0], pts.shape[0]), dtype=np.float32)
        _native.gather_f32(*self._args(poses, pts), values, out)
        return out

    def icp_sums(self, dist: NDArray[np.float32], near: NDArray[np.int32],
                 map_x: NDArray[np.float64], map_y: NDArray[np.float64], gate: np.float32,
                 poses: NDArray[np.float64], pts: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(H, 7)``: one round of point-to-point ICP of the points ``(K, 2)`` under each pose
        ``(H, 3)`` against the map readings ``(map_x, map_y)`` (the sums of
        :meth:`mcsmatch.localisation.GlobalMap.refine_many`).

        ``dist`` (float32) and ``near`` (int32) are :meth:`derived` rasters of the distance to
        the nearest map reading and its index (the pad: ``inf`` and -1). A point is paired with
        its cell's nearest reading when the cell's distance is below ``gate`` (float32, the
        comparison numpy makes of a float32 distance) and the index is >= 0. Per pose:
        ``(wsum, pcx, pcy, qcx, qcy, dot, cross)``, the paired count, the centroids of the
        paired map and query points (``sum / max(wsum, 1)``) and ``sum w (dq . dp)``, ``sum w
        (dq x dp)`` about them. Each sum is sequential over the points in order (``cumsum``;
        compiled: the same additions in the same order, so the same values). O(H K).
        """
        h, k = poses.shape[0], pts.shape[0]
        if not h or not k:
            return np.zeros((h, 7))
        gate = np.float32(gate)
        # an extension built before icp_sums existed (a stale build) falls back to numpy
        if _native is not None and hasattr(_native, "icp_sums"):
            out = np.empty((h, 7))
            a = self._args(poses, pts)
            _native.icp_sums(*a, dist, near, np.ascontiguousarray(map_x, dtype=np.float64),
                             np.ascontiguousarray(map_y, dtype=np.float64), float(gate), out)
            return out
        cells = self.flat_cells(*_apply_xy(poses, pts))
        d, j = dist[cells], near[cells]
        ok = (d < gate) & (j >= 0)
        w = ok.astype(np.float64)
        jj = np.where(ok, j, 0)
        px, py = map_x[jj], map_y[jj]
        qx, qy = pts[None, :, 0], pts[None, :, 1]

        def seq(v: NDArray[np.float64]) -> NDArray[np.float64]:
            return np.cumsum(v, axis=1)[:, -1]

        wsum = seq(w)
        safe = np.maximum(wsum, 1.0)
        pcx, pcy = seq(w * px) / safe, seq(w * py) / safe
        qcx, qcy = seq(w * qx) / safe, seq(w * qy) / safe
        dp0, dp1 = px - pcx[:, None], py - pcy[:, None]
        dq0, dq1 = qx - qcx[:, None], qy - qcy[:, None]
        dot = seq(w * (dq0 * dp0 + dq1 * dp1))
        cross = seq(w * (dq0 * dp1 - dq1 * dp0))
        return np.column_stack([wsum, pcx, pcy, qcx, qcy, dot, cross])

    def derived(self, key: Any, make: Any, fill: Any) -> NDArray[Any]:
        """A per-cell raster ``make()`` (of :attr:`shape`), padded by one cell of ``fill`` on
        every side and flattened for :meth:`flat_cells`; built once per ``key``."""
        hit = self._derived.get(key)
        if hit is None:
            v = np.asarray(make())
            hit = np.full((self.shape[0] + 2, self.shape[1] + 2), fill, dtype=v.dtype)
            hit[1:-1, 1:-1] = v
            hit = self._derived[key] = hit.ravel()
        return hit

    def within(self, d_max: float) -> NDArray[np.bool_]:
        """:meth:`derived` raster of "a ref point lies nearer than ``d_max``" (the comparison
        :func:`_count_verified`'s look-ups make: the float32 distance against ``d_max``)."""
        return self.derived(("within", type(d_max), d_max), lambda: self.dist < d_max, False)

    def likelihood(self, sigma: float) -> NDArray[np.float32]:
        """:meth:`derived` raster of :func:`_sensor_score`'s per-reading term (float32, as the
        look-up computes it: 0 beyond ``4 sigma``)."""
        def make():
            d = np.where(self.dist < 4.0 * sigma, self.dist, np.inf)
            return np.where(np.isfinite(d), np.exp(-0.5 * (np.minimum(d, 4 * sigma) / sigma)
                                                   ** 2), 0.0)

        return self.derived(("likelihood", type(sigma), sigma), make, 0.0)


#: A ref with more raw readings than this (a map, not a scan) gets rasters (:class:`_Grid`).
_GRID_MIN_READINGS = 3000
_GRID_RES = 0.05


_CACHE: dict[int, tuple[FeatureSet, SingleParams, _Index]] = {}
_CACHE_SIZE = 8


def _index(fs: FeatureSet, p: SingleParams) -> _Index:
    hit = _CACHE.get(id(fs))
    if hit is not None and hit[0] is fs and hit[1] == p:
        _CACHE[id(fs)] = _CACHE.pop(id(fs))  # least recently used goes first
        return hit[2]
    idx = _build_index(fs, p)
    if len(_CACHE) >= _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[id(fs)] = (fs, p, idx)
    return idx


#: Shortest anchor pair (m): nearer points are one object seen twice (a map of overlapping
#: scans) or too close for a stable heading; the shared verification radius d_max.
_PAIR_MIN = 0.3


def _pair_anchors(fs: FeatureSet, p: SingleParams):
    """Point-pair anchors: ``(frames (A, 3), distance (A,), kinds (A,), point (A,))``."""
    from scipy.spatial import cKDTree

    pts = fs.points
    n = pts.shape[0]
    if n < 2:
        return np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64)
    k = min(3 * p.pair_neighbours + 1, n)
    d, j = cKDTree(pts).query(pts, k=k)
    d, j = d.reshape(n, -1), j.reshape(n, -1)
    i = np.repeat(np.arange(n)[:, None], d.shape[1], axis=1)
    ok = (j != i) & (d >= _PAIR_MIN) & (d <= p.pair_max_distance)
    # keep each point's pair_neighbours nearest admissible partners
    ok &= np.cumsum(ok, axis=1) <= p.pair_neighbours
    i, j, d = i[ok], j[ok], d[ok]
    v = pts[j] - pts[i]
    frames = np.column_stack([pts[i], np.arctan2(v[:, 1], v[:, 0])])
    # pairs of different point kinds never match: encode the kinds in the anchor kind
    sub = fs.point_kinds[i].astype(np.int64) * 2 + fs.point_kinds[j].astype(np.int64)
    return frames, d, sub, i.astype(np.int64)


def _line_anchors(fs: FeatureSet, p: SingleParams):
    """Line-point and line-line anchors (module docstring): frames, shapes, kinds, sources."""
    L = fs.n_lines
    out_f, out_s, out_k, out_p, out_l = [], [], [], [], []
    if L == 0:
        return out_f, out_s, out_k, out_p, out_l
    n = fs.line_normals
    a, b = fs.line_endpoints[:, 0], fs.line_endpoints[:, 1]
    u = b - a
    length = np.maximum(np.hypot(u[:, 0], u[:, 1]), 1e-9)
    u = u / length[:, None]
    heading = wrap_angle(fs.line_alpha + np.pi)
    reach = p.line_anchor_reach
    if fs.n_points:
        pts = fs.points
        sdist = fs.line_rho[:, None] - n @ pts.T  # (L, P), > 0 on the observed side
        along = np.einsum("lk,lpk->lp", u, pts[None, :, :] - a[:, None, :])
        ok = ((np.abs(sdist) <= 0.5 * p.pair_max_distance) & (np.abs(sdist) >= 0.1)
              & (along >= -reach) & (along <= length[:, None] + reach))
        lj, pi = np.nonzero(ok)
        foot = pts[pi] + sdist[lj, pi][:, None] * n[lj]
        out_f.append(np.column_stack([foot, heading[lj]]))
        out_s.append(sdist[lj, pi])
        out_k.append(LINE_POINT_KIND + 10 * (1 + fs.point_kinds[pi].astype(np.int64)))
        out_p.append(pi.astype(np.int64))
        out_l.append(lj.astype(np.int64))
    if L >= 2:
        j, k = np.nonzero(~np.eye(L, dtype=bool))
        det = n[j, 0] * n[k, 1] - n[j, 1] * n[k, 0]
        ok = np.abs(det) >= math.sin(math.radians(30.0))
        j, k, det = j[ok], k[ok], det[ok]
        rj, rk = fs.line_rho[j], fs.line_rho[k]
        x = np.column_stack([(rj * n[k, 1] - rk * n[j, 1]) / det,
                             (n[j, 0] * rk - n[k, 0] * rj) / det])

        def seg_dist(m):
            t = np.clip(np.einsum("ij,ij->i", x - a[m], u[m]), 0.0, length[m])
            return np.hypot(*(x - (a[m] + t[:, None] * u[m])).T)

        ok = (seg_dist(j) <= reach) & (seg_dist(k) <= reach)
        j, k, x = j[ok], k[ok], x[ok]
        out_f.append(np.column_stack([x, heading[j]]))
        out_s.append(wrap_angle(fs.line_alpha[k] - fs.line_alpha[j]))
        out_k.append(np.full(j.size, LINE_LINE_KIND, dtype=np.int64))
        out_p.append(np.full(j.size, -1, dtype=np.int64))
        out_l.append(j.astype(np.int64))
    return out_f, out_s, out_k, out_p, out_l


def _build_index(fs: FeatureSet, p: SingleParams) -> _Index:
    kinds, frames, shape, ctx, orow = [], [], [], [], []
    o = fs.oriented
    if o is not None and len(o):
        kinds.append(o.kinds.astype(np.int64))
        frames.append(o.frames)
        shape.append(o.descriptors[:, 0])
        ctx.append(o.descriptors[:, 1:])
        orow.append(np.arange(len(o)))
    n_o = len(o) if o is not None else 0
    pair_point = [np.full(n_o, -1, dtype=np.int64)]
    src_line = [np.full(n_o, -1, dtype=np.int64)]
    pf, pd, psub, ppt = _pair_anchors(fs, p)
    if pf.shape[0]:
        kinds.append(PAIR_KIND + 10 * (1 + psub))  # 13, 23, 33, 43: pairs by point kinds
        frames.append(pf)
        shape.append(pd)
        ctx.append(np.zeros((pd.size, 2)))
        orow.append(np.full(pd.size, -1))
        pair_point.append(ppt)
        src_line.append(np.full(pd.size, -1, dtype=np.int64))
    for f_, s_, k_, p_, l_ in zip(*_line_anchors(fs, p), strict=True):
        kinds.append(k_)
        frames.append(f_)
        shape.append(s_)
        ctx.append(np.zeros((s_.size, 2)))
        orow.append(np.full(s_.size, -1))
        pair_point.append(p_)
        src_line.append(l_)
    if kinds:
        k_arr = np.concatenate(kinds)
        f_arr = np.concatenate(frames)
        s_arr = np.concatenate(shape)
        c_arr = np.concatenate(ctx)
        o_arr = np.concatenate(orow)
    else:
        k_arr = np.zeros(0, np.int64)
        f_arr = np.zeros((0, 3))
        s_arr = np.zeros(0)
        c_arr = np.zeros((0, 2))
        o_arr = np.zeros(0, np.int64)
    base = _base_kind(k_arr)
    scale = np.array(p.descriptor_scale)[base] if k_arr.size else np.zeros((0, 2))
    scaled = np.column_stack([s_arr / scale[:, 0], c_arr / scale[:, 1:2]]) if k_arr.size \
        else np.zeros((0, 3))
    return _Index(fs, p, k_arr, f_arr, s_arr, scaled, o_arr, np.concatenate(pair_point),
                  np.concatenate(src_line))


# ---------------------------------------------------------------------------------------------
# hypotheses


@dataclass(frozen=True, eq=False)
class Hypotheses:
    """The pose hypotheses one match evaluated (for inspection and tests).

    Attributes
    ----------
    poses : ndarray, shape (H, 3)
        ``(x, y, theta)`` of each ``T_ref_query`` hypothesis.
    verified : ndarray of int, shape (H,)
        Other features each verifies (the fast count of the module docstring, step 3).
    score : ndarray, shape (H,)
        Sensor-model score (NaN where not computed).
    ref_anchor, query_anchor : ndarray of int, shape (H,)
        The correspondence each came from (anchor indices).
    kind : ndarray of int, shape (H,)
        Anchor kind (0 corner, 1 segment, 2 edge, >= 10 point pair).
    subsampled : ndarray of bool, shape (H,)
        True for the hypotheses from sub-sampled support (Algorithm 1), False for the raw
        frame-to-frame one.
    capped : bool
        Whether ``max_hypotheses``, the stopping rule or the deadline cut the candidate list.
    timed_out : str
        Which steps the deadline cut (``""``: none).
    """

    poses: NDArray[np.float64]
    verified: NDArray[np.int64]
    score: NDArray[np.float64]
    ref_anchor: NDArray[np.int64]
    query_anchor: NDArray[np.int64]
    kind: NDArray[np.int64]
    subsampled: NDArray[np.bool_]
    capped: bool
    timed_out: str = ""

    def __len__(self) -> int:
        return int(self.poses.shape[0])

    def combined(self, weight: float) -> NDArray[np.float64]:
        """``verified + weight * score`` (score 0 where not computed)."""
        return self.verified + weight * np.nan_to_num(self.score, nan=0.0)


def _compose(fr: NDArray[np.float64], fq: NDArray[np.float64]) -> NDArray[np.float64]:
    """``T_ref_query = F_r @ F_q^-1`` for rows of frames ``(H, 3)``."""
    th = wrap_angle(fr[:, 2] - fq[:, 2])
    c, s = np.cos(th), np.sin(th)
    tx = fr[:, 0] - (c * fq[:, 0] - s * fq[:, 1])
    ty = fr[:, 1] - (s * fq[:, 0] + c * fq[:, 1])
    return np.column_stack([tx, ty, th])


def _apply(poses: NDArray[np.float64], pts: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(H, K, 2)``: points ``(K, 2)`` under each pose ``(H, 3)``."""
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    x = c * pts[None, :, 0] - s * pts[None, :, 1] + poses[:, 0:1]
    y = s * pts[None, :, 0] + c * pts[None, :, 1] + poses[:, 1:2]
    return np.stack([x, y], axis=-1)


def _apply_xy(poses: NDArray[np.float64], pts: NDArray[np.float64]
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`_apply` without the stacking: the x and y coordinates, ``(H, K)`` each (the same
    arithmetic, so the same values)."""
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    x = c * pts[None, :, 0] - s * pts[None, :, 1] + poses[:, 0:1]
    y = s * pts[None, :, 0] + c * pts[None, :, 1] + poses[:, 1:2]
    return x, y


def _count_verified(ref: _Index, query: FeatureSet, poses: NDArray[np.float64],
                    acc: AcceptanceParams) -> NDArray[np.int64]:
    """Fast verification count per pose (module docstring, step 3). O(H (P + L) log).

    Against a ref with rasters (a map) each look-up is one gather from a raster of the answer
    (:meth:`_Grid.within`; the line's angle from :meth:`_Grid.derived`): O(H (P + L)).
    """
    h = poses.shape[0]
    count = np.zeros(h, dtype=np.int64)
    if h == 0:
        return count
    grids = ref.grids or {}
    if query.n_points and "points" in grids:
        g = grids["points"]
        count += g.count(g.within(acc.d_max), poses, query.points)
    elif ref.point_tree is not None and query.n_points:
        q = _apply(poses, query.points).reshape(-1, 2)
        d, _ = ref.point_tree.query(q, k=1, distance_upper_bound=acc.d_max)
        count += np.isfinite(d).reshape(h, -1).sum(axis=1)
    if query.n_lines and "lines" in grids:
        g = grids["lines"]
        flat = g.cells_of(poses, query.line_endpoints.mean(axis=1))
        ok = g.within(acc.d_max)[flat]
        alpha = g.derived("alpha", lambda: ref.line_sample_alpha[g.nearest], 0.0)[flat]
        alpha_q = query.line_alpha[None, :] + poses[:, 2:3]
        ok &= np.abs(wrap_angle(alpha - alpha_q)) < acc.line_angle_tolerance
        count += ok.sum(axis=1)
    elif ref.line_tree is not None and query.n_lines:
        mid = query.line_endpoints.mean(axis=1)
        q = _apply(poses, mid).reshape(-1, 2)
        d, j = ref.line_tree.query(q, k=1, distance_upper_bound=acc.d_max)
        ok = np.isfinite(d)
        jj = np.where(ok, j, 0)
        alpha_q = (query.line_alpha[None, :] + poses[:, 2:3]).reshape(-1)
        da = np.abs(wrap_angle(ref.line_sample_alpha[jj] - alpha_q)) if ref.line_sample_alpha.size \
            else np.zeros_like(alpha_q)
        ok &= da < acc.line_angle_tolerance
        count += ok.reshape(h, -1).sum(axis=1)
    return count


def _sensor_score(ref: _Index, query_pts: NDArray[np.float64], poses: NDArray[np.float64],
                  sigma: float) -> NDArray[np.float64]:
    """Likelihood-field score in [0, 1] per pose (module docstring, step 4); NaN without data.

    Against a ref with rasters, one gather per reading from the raster of the terms
    (:meth:`_Grid.likelihood`, float32 as the look-up computed them).
    """
    if ref.scan_tree is None or query_pts.shape[0] == 0 or poses.shape[0] == 0:
        return np.full(poses.shape[0], np.nan)
    if ref.grids is not None:
        g = ref.grids["scan"]
        return g.gather(g.likelihood(sigma), poses, query_pts).mean(axis=1)
    q = _apply(poses, query_pts).reshape(-1, 2)
    d, _ = ref.scan_tree.query(q, k=1, distance_upper_bound=4.0 * sigma)
    lik = np.where(np.isfinite(d), np.exp(-0.5 * (np.minimum(d, 4 * sigma) / sigma) ** 2), 0.0)
    return lik.reshape(poses.shape[0], -1).mean(axis=1)


def _score_points(fs: FeatureSet, n: int) -> NDArray[np.float64]:
    if fs.oriented is None or fs.oriented.scan_points.shape[0] == 0:
        return np.zeros((0, 2))
    pts = fs.oriented.scan_points
    if pts.shape[0] <= n:
        return pts
    return pts[np.linspace(0, pts.shape[0] - 1, n).round().astype(np.int64)]


def _candidates_by_descriptor(ri: _Index, qi: _Index, p: SingleParams
                              ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """Candidate anchor correspondences ``(ref, query, distance)`` (module docstring, step 2)."""
    dist, ra, qa = [], [], []
    n_q = max(qi.kinds.size, 1)
    per_query = max(4, int(math.ceil(2.0 * p.max_hypotheses / n_q)))
    for kind, qsel in qi.selections.items():
        if kind not in ri.trees:
            continue
        rtree, rsel = ri.trees[kind]
        k = min(per_query, rsel.size)
        d, j = rtree.query(qi.scaled[qsel], k=k)
        d, j = d.reshape(qsel.size, -1), j.reshape(qsel.size, -1)
        r_idx = rsel[j]
        q_idx = np.repeat(qsel[:, None], k, axis=1)
        base = int(_base_kind(kind))
        tol = p.shape_tolerance[base]
        if base == OrientedKind.SEGMENT:
            tol = tol + 0.1 * qi.shape[q_idx]
        diff = ri.shape[r_idx] - qi.shape[q_idx]
        if base == LINE_LINE_KIND:
            diff = wrap_angle(diff)
        ok = np.abs(diff) <= tol
        dist.append(d[ok])
        ra.append(r_idx[ok])
        qa.append(q_idx[ok])
    if not dist:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    return np.concatenate(ra), np.concatenate(qa), np.concatenate(dist)


def anchor_votes(ref: FeatureSet, query: FeatureSet, params: SingleParams | None = None
                 ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """Candidate anchor correspondences of ``query`` in ``ref``: ``(ref, query, distance)``.

    What the ``single`` matcher draws its hypotheses from (module docstring, step 2), for
    indexing uses such as the global map's place shortlist
    (:meth:`mcsmatch.localisation.GlobalMap.shortlist`).
    """
    p = params or SingleParams()
    return _candidates_by_descriptor(_index(ref, p), _index(query, p), p)


# ---------------------------------------------------------------------------------------------
# the matcher


@register_matcher("single")
class SingleMatcher(BaseMatcher):
    """Single-correspondence matcher (module docstring; issue 11, seed 002 Algorithm 1).

    Parameters
    ----------
    acceptance : AcceptanceParams, optional
        The shared verification and acceptance rules.
    params : SingleParams, optional
        The matcher's own parameters; keyword fields of :class:`SingleParams` may be given
        directly instead (``SingleMatcher(max_hypotheses=500)``).

    Examples
    --------
    >>> from mcsmatch.synthetic import random_scene
    >>> s = random_scene(20, outlier_ratio=0.3, sigma=0.02, rng=1)
    >>> r = SingleMatcher().match(s.ref, s.query)
    >>> bool(r), r.T_ref_query.isclose(s.T_ref_query, atol=0.1, atol_theta=0.02)
    (True, True)
    """

    name: ClassVar[str] = "single"

    def __init__(self, acceptance: AcceptanceParams | None = None,
                 params: SingleParams | None = None, **fields: Any) -> None:
        super().__init__(acceptance)
        if params is not None and fields:
            raise TypeError("pass either params= or SingleParams fields, not both")
        self.params = params if params is not None else SingleParams(**fields)

    @property
    def time_limit(self) -> float | None:
        return self.params.time_limit

    def candidates(self, ref: FeatureSet, query: FeatureSet, *,
                   deadline: float | None = None) -> Candidates:
        """The three best distinct hypotheses (module docstring, steps 1-5), best first.

        :meth:`match` does more than the shared verification (one-correspondence acceptance,
        the sensor-model score); this is the protocol's search alone.
        """
        timings: dict[str, float] = {}
        hyps = self.hypotheses(ref, query, timings=timings, deadline=deadline)
        order = _distinct_best(hyps, hyps.combined(self.params.score_weight),
                               self.acceptance.d_max)
        stats: dict[str, Any] = {"hypotheses": len(hyps)}
        if hyps.timed_out:
            stats["timed_out"] = hyps.timed_out
        return Candidates(tuple(Hypothesis(Pose2D.from_xytheta(hyps.poses[i]),
                                           support=int(hyps.verified[i])) for i in order),
                          optimal=not hyps.capped, timings=timings, stats=stats,
                          n_tried=len(hyps))

    def hypotheses(self, ref: FeatureSet, query: FeatureSet, *,
                   timings: dict[str, float] | None = None,
                   deadline: float | None = None) -> Hypotheses:
        """Every pose hypothesis the match evaluates, with its verification count and score.

        Steps 1-5 of the module docstring, without the final verification and acceptance.
        ``deadline`` (an instant of :func:`~mcsmatch._deadline.now`): no batch of candidates
        after the first, and no sub-sampling, starts after it (``timed_out`` and ``capped`` say so).
        """
        p = self.params
        acc = self.acceptance
        timings = {} if timings is None else timings
        t0 = time.perf_counter()
        ri, qi = _index(ref, p), _index(query, p)
        t1 = time.perf_counter()
        timings["index"] = t1 - t0
        # --- candidate correspondences in order of descriptor distance -------------------
        ra_a, qa_a, dist_a = _candidates_by_descriptor(ri, qi, p)
        order = np.argsort(dist_a, kind="stable")
        capped = order.size > p.max_hypotheses
        order = order[:p.max_hypotheses]
        q_pts = _score_points(query, p.n_score_points)
        # in batches, in descriptor order; stop once one hypothesis explains most of the query
        n_q_feat = max(query.n_features, 1)
        stop_verified = max(acc.min_matches, math.ceil(p.stop_fraction * n_q_feat))
        parts_p, parts_v, parts_s, done = [], [], [], 0
        t_score = 0.0
        timed_out: list[str] = []
        for start in range(0, order.size, p.batch_size):
            if start and expired(deadline):
                timed_out.append("candidate batches")
                break
            b = order[start:start + p.batch_size]
            poses_b = _compose(ri.frames[ra_a[b]], qi.frames[qa_a[b]])
            ver_b = _count_verified(ri, query, poses_b, acc)
            sc_b = np.full(b.size, np.nan)
            ts = time.perf_counter()
            n_top = max(1, math.ceil(p.n_scored * b.size / p.max_hypotheses))
            top = np.argsort(-ver_b, kind="stable")[:n_top]
            sc_b[top] = _sensor_score(ri, q_pts, poses_b[top], p.score_sigma)
            t_score += time.perf_counter() - ts
            parts_p.append(poses_b)
            parts_v.append(ver_b)
            parts_s.append(sc_b)
            done = start + b.size
            best = int(np.argmax(ver_b + p.score_weight * np.nan_to_num(sc_b, nan=0.0)))
            good_score = math.isnan(sc_b[best]) or sc_b[best] >= p.stop_score
            if ver_b[best] >= stop_verified and good_score:
                break
        capped = capped or done < order.size
        order = order[:done]
        ra_a, qa_a = ra_a[order], qa_a[order]
        poses = np.concatenate(parts_p) if parts_p else np.zeros((0, 3))
        verified = np.concatenate(parts_v) if parts_v else np.zeros(0, np.int64)
        score = np.concatenate(parts_s) if parts_s else np.zeros(0)
        t3 = time.perf_counter()
        timings["hypotheses"] = t3 - t1 - t_score
        timings["score"] = t_score
        kinds = ri.kinds[ra_a]
        sub = np.zeros(poses.shape[0], dtype=bool)
        # --- Algorithm 1: sub-sample the support of the best oriented correspondences -------
        if p.n_subsamples and query.oriented is not None and poses.shape[0] \
                and expired(deadline):
            timed_out.append("sub-sampling")
            capped = True
        elif p.n_subsamples and query.oriented is not None and poses.shape[0]:
            comb = verified + p.score_weight * np.nan_to_num(score, nan=0.0)
            by_comb = np.argsort(-comb, kind="stable")
            cand = by_comb[kinds[by_comb] < PAIR_KIND].tolist()
            rng = np.random.default_rng(p.seed)
            new_poses, new_r, new_q = [], [], []
            for i in cand[:p.n_refine]:
                row = int(qi.oriented_row[qa_a[i]])
                frames = _subsample_frames(query, row, p, rng)
                if frames is None:
                    continue
                fr = np.repeat(ri.frames[ra_a[i]][None, :], frames.shape[0], axis=0)
                new_poses.append(_compose(fr, frames))
                new_r.append(np.full(frames.shape[0], ra_a[i]))
                new_q.append(np.full(frames.shape[0], qa_a[i]))
            if new_poses:
                np_ = np.concatenate(new_poses)
                v_new = _count_verified(ri, query, np_, acc)
                s_new = _sensor_score(ri, q_pts, np_, p.score_sigma)
                poses = np.concatenate([poses, np_])
                verified = np.concatenate([verified, v_new])
                score = np.concatenate([score, s_new])
                ra_a = np.concatenate([ra_a, np.concatenate(new_r)])
                qa_a = np.concatenate([qa_a, np.concatenate(new_q)])
                kinds = np.concatenate([kinds, ri.kinds[np.concatenate(new_r)]])
                sub = np.concatenate([sub, np.ones(np_.shape[0], dtype=bool)])
        timings["subsample"] = time.perf_counter() - t3
        return Hypotheses(poses, verified, score, ra_a, qa_a, kinds, sub, bool(capped),
                          ", ".join(timed_out))

    def _usable_pair(self, ref: FeatureSet, query: FeatureSet) -> bool:
        if ref.oriented is not None and query.oriented is not None and len(ref.oriented) \
                and len(query.oriented):
            return True
        return min(ref.n_features, query.n_features) >= 3

    def match(self, ref: FeatureSet | Scan, query: FeatureSet | Scan, *,
              predicted: Pose2D | Any = None, ref_scan: Scan | None = None,
              query_scan: Scan | None = None) -> MatchResult:
        """Match ``query`` against ``ref`` (module docstring); falsy when not accepted.

        A :class:`~mcsmatch.scan.Scan` is turned into features with the oriented ones
        (``extract_features(scan, oriented=True)``). Needs at least three features on each side,
        or one oriented feature on each side.
        """
        from ..geometry import as_pose
        from ..pose import pose_error

        if predicted is not None:
            predicted = as_pose(predicted, "predicted")
        warm = self.warm_up()
        t0 = time.perf_counter()
        ref_f, query_f = _as_oriented(ref), _as_oriented(query)
        empty = np.empty((0, 2), dtype=np.int64)
        timings: dict[str, float] = {}
        if not self._usable_pair(ref_f, query_f):
            timings["total"] = time.perf_counter() - t0
            return MatchResult(self.name, False, empty, None, 0, True, timings,
                               reason="fewer than 3 usable features and no oriented feature")
        p, acc = self.params, self.acceptance
        deadline = None if p.time_limit is None else now() + p.time_limit
        hyps = self.hypotheses(ref_f, query_f, timings=timings, deadline=deadline)
        info: dict[str, Any] = {"hypotheses": len(hyps), "capped": hyps.capped}
        timed_out = [hyps.timed_out] if hyps.timed_out else []
        if not len(hyps):
            timings["total"] = time.perf_counter() - t0
            return MatchResult(self.name, False, empty, None, 0, not hyps.capped, timings,
                               reason="no candidate pose", info=info)
        t1 = time.perf_counter()
        comb = hyps.combined(p.score_weight)
        ri = _index(ref_f, p)
        q_pts = _score_points(query_f, p.n_score_points)
        best = None
        reach = _reach(query_f) + acc.d_max
        chosen = _distinct_best(hyps, comb, acc.d_max)
        for n_done, i in enumerate(chosen):
            if n_done and expired(deadline):   # the first is always verified
                timed_out.append(f"{len(chosen) - n_done} hypotheses not verified")
                chosen = chosen[:n_done]
                break
            T0 = Pose2D.from_xytheta(hyps.poses[i])
            local, keep_p, keep_l = _crop(ref_f, T0, reach)
            T, corr, rms = verify_pose(local, query_f, T0, acc)
            if local is not ref_f and corr.shape[0]:  # back to the ref's own indices
                is_l = corr[:, 0] >= local.n_points
                corr = corr.copy()
                corr[~is_l, 0] = keep_p[corr[~is_l, 0]]
                corr[is_l, 0] = keep_l[corr[is_l, 0] - local.n_points] + ref_f.n_points
            s = float(_sensor_score(ri, q_pts, np.array([T.as_xytheta()]), p.score_sigma)[0])
            key = corr.shape[0] + p.score_weight * (0.0 if math.isnan(s) else s)
            if best is None or key > best[0]:
                best = (key, T, corr, rms, s, i)
        timings["verify"] = time.perf_counter() - t1
        _, T, corr, rms, s, i = best
        n = int(corr.shape[0])
        info.update(support=n, sensor_score=None if math.isnan(s) else s,
                    anchor_kind=int(hyps.kind[i]), subsampled=bool(hyps.subsampled[i]),
                    single_correspondence=False)
        constraint = position_constraint(ref_f, corr)
        info["position_constraint"] = constraint
        have_score = not math.isnan(s)
        accepted, reason = False, ""
        if n >= acc.min_matches and constraint >= acc.min_constraint - 1e-9:
            accepted, reason = True, "accepted"
            if have_score and s < p.min_score:
                accepted, reason = False, f"sensor-model score {s:.2f} < {p.min_score:g}"
        elif n >= acc.min_matches:
            reason = (f"{n} verified features fix the position only as well as "
                      f"{constraint:.1f} points (< {acc.min_constraint:g})")
        else:
            reason = f"{n} verified features < N={acc.min_matches}"
            kind = int(hyps.kind[i])
            if kind < PAIR_KIND and have_score:
                agree = _support_agreement(ref_f, query_f, ri, int(hyps.ref_anchor[i]),
                                           int(hyps.query_anchor[i]), T, p)
                info["support_agreement"] = agree
                if agree >= p.single_support and s >= max(p.single_min_score, p.min_score):
                    accepted = True
                    info["single_correspondence"] = True
                    reason = (f"accepted from one oriented correspondence "
                              f"({OrientedKind(kind).name.lower()}, {n} features verified, "
                              f"score {s:.2f})")
        gate = None
        if predicted is not None:
            d, a = pose_error(T, predicted)
            gate = (d, a)
            if accepted and (d > acc.gate_distance or a > acc.gate_angle):
                accepted = False
                reason = f"outside the odometry gate ({d:.2f} m, {a:.3f} rad)"
        # the shared chance test (issue 10.4, AcceptanceParams.max_nfa; added by "core")
        nfa, chance = self._chance_test(ref_f, query_f, corr, predicted)
        if accepted and chance and not info["single_correspondence"]:
            accepted = False
            reason = (f"{n} verified features could be chance at this feature density "
                      f"(NFA {nfa:.2g} > {acc.max_nfa:g})")
        timings["total"] = time.perf_counter() - t0
        if warm:
            timings["warmup"] = warm
        if timed_out:
            info["timed_out"] = ", ".join(timed_out)
        return MatchResult(self.name, accepted, corr, T, n,
                           not hyps.capped and not timed_out, timings,
                           reason=reason, rms=rms, gate=gate, info=info,
                           n_hypotheses=len(chosen), nfa=nfa, chance=chance)


def _distinct_best(hyps: Hypotheses, comb: NDArray[np.float64], d_max: float,
                   k: int = 3) -> list[int]:
    """The ``k`` best hypotheses by ``comb`` that differ by more than ``d_max`` or 0.05 rad
    (near-copies of one pose verify the same pairs).

    Greedy in ``comb`` order; each pick rules out, in one vectorised test over all hypotheses,
    those within ``d_max`` and 0.05 rad of it. O(k H).
    """
    order = np.argsort(-comb, kind="stable")
    poses = hyps.poses[order]
    free = np.ones(order.size, dtype=bool)
    chosen: list[int] = []
    at = 0
    while len(chosen) < k:
        rest = np.flatnonzero(free[at:])
        if not rest.size:
            break
        i = at + int(rest[0])
        chosen.append(int(order[i]))
        free &= ((np.hypot(poses[:, 0] - poses[i, 0], poses[:, 1] - poses[i, 1]) > d_max)
                 | (np.abs(wrap_angle(poses[:, 2] - poses[i, 2])) > 0.05))
        at = i + 1
    return chosen


def _reach(fs: FeatureSet) -> float:
    """Farthest point or line end point from the set's origin (m)."""
    r = 0.0
    if fs.n_points:
        r = float(np.max(np.hypot(fs.points[:, 0], fs.points[:, 1])))
    if fs.n_lines:
        e = fs.line_endpoints.reshape(-1, 2)
        r = max(r, float(np.max(np.hypot(e[:, 0], e[:, 1]))))
    return r


def _crop(ref: FeatureSet, T: Pose2D, radius: float):
    """The ref features that can verify a query at ``T`` (within ``radius`` of its origin).

    Exact: a ref feature farther than every query feature plus ``d_max`` pairs with none.
    Returns ``(features, point_indices, line_indices)``; the ref itself when nothing is cut.
    """
    c = np.array([T.x, T.y])
    keep_p = np.flatnonzero(np.hypot(*(ref.points - c).T) <= radius) if ref.n_points \
        else np.zeros(0, np.int64)
    if ref.n_lines:
        a, b = ref.line_endpoints[:, 0], ref.line_endpoints[:, 1]
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", c - a, ab) / np.maximum(
            np.einsum("ij,ij->i", ab, ab), 1e-12), 0.0, 1.0)
        near = a + t[:, None] * ab
        keep_l = np.flatnonzero(np.hypot(*(near - c).T) <= radius)
    else:
        keep_l = np.zeros(0, np.int64)
    if keep_p.size == ref.n_points and keep_l.size == ref.n_lines:
        return ref, keep_p, keep_l
    return ref.subset(keep_p, keep_l), keep_p, keep_l


def _as_oriented(data: FeatureSet | Scan) -> FeatureSet:
    if isinstance(data, FeatureSet):
        return data
    if isinstance(data, Scan):
        from ..extraction import extract_features

        return extract_features(data, oriented=True)
    raise TypeError(f"expected a FeatureSet or a Scan, got {type(data).__name__}")


def _subsample_frames(query: FeatureSet, row: int, p: SingleParams,
                      rng: np.random.Generator) -> NDArray[np.float64] | None:
    """Algorithm 1's subsets of one query feature's support, refitted to ``(n, 3)`` frames."""
    from ..oriented import refit_frames

    o = query.oriented
    sup = o.support_of(row)
    lines = o.support_line[o.support_offsets[row]:o.support_offsets[row + 1]]
    kind = int(o.kinds[row])
    n_arms = 2 if kind == OrientedKind.CORNER else 1
    cols = []
    for arm in range(n_arms):
        idx = np.flatnonzero(lines == arm)
        if idx.size < 3:
            return None
        size = min(p.subsample_size, idx.size)
        draws = np.argsort(rng.random((p.n_subsamples, idx.size)), axis=1)[:, :size]
        cols.append(idx[draws])
    subsets = np.concatenate(cols, axis=1)
    return refit_frames(kind, sup, lines, o.frames[row], subsets)


def _support_agreement(ref: FeatureSet, query: FeatureSet, ri: _Index, r_anchor: int,
                       q_anchor: int, T: Pose2D, p: SingleParams) -> float:
    """Fraction of the query feature's support within ``support_tol`` of the ref feature's."""
    from scipy.spatial import cKDTree

    r_row, q_row = int(ri.oriented_row[r_anchor]), int(_index(query, p).oriented_row[q_anchor])
    if r_row < 0 or q_row < 0:
        return 0.0
    rs, qs = ref.oriented.support_of(r_row), query.oriented.support_of(q_row)
    if rs.shape[0] == 0 or qs.shape[0] == 0:
        return 0.0
    d, _ = cKDTree(rs).query(T.apply(qs), k=1)
    return float(np.mean(d <= p.support_tol))

