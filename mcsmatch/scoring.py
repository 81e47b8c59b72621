"""A sensor-model score for a candidate pose between two laser scans (seed 001, §III.E).

The feature matchers propose poses; this module says how well a pose explains the **raw beams**.
Every valid endpoint of one scan is mapped into the other scan's frame and compared with the
beam of the other scan that looks in its direction (a range image comparison, as in Steder et
al., seed 001 §III.B and §III.E, brought to 2D):

* **hit**: the endpoint lies on the other scan's surface: its range agrees with the other beam's
  reading within ``tolerance(r) = k * (sigma_0 + sigma_rel * r)`` (``r``: the endpoint's range in
  the other scan);
* **conflict**: the endpoint lies in space the other scan saw as free: it is closer than the
  other beam's reading by more than the tolerance (a "no return" beam counts as free up to the
  maximum range). This is what exposes a chance match: a corridor shifted by one railing pole
  matches poles and walls, but puts the doorways and corridor ends where the other scan saw
  nothing;
* **occluded**: the endpoint lies behind the other scan's surface (further than the reading plus
  the tolerance): the other scan could not have seen it. It counts for neither side;
* **outside**: the endpoint is outside the other scan's field of view, beyond its maximum range,
  too close to its sensor, or its beam is unknown (NaN, error code). It counts for neither side.

To absorb the angular discretisation of the beams (and the small rotation errors of a matched
pose), an endpoint is compared with the ``window`` beams either side of its nearest beam: it is
a hit when any of them agrees, a conflict only when every one of them saw further.

The score
---------
Each compared endpoint is evidence for "the scans match at this pose" against "no match": a
hit has likelihood ratio ``p_hit / p_chance`` and a conflict ``(1 - p_hit) / (1 - p_chance)``;
occluded and outside endpoints are equally likely under both and add nothing. The **score** is
the log-likelihood ratio in nats **per beam in view**, both directions together::

    score = (H * log(p_hit / p_chance) + C * log((1 - p_hit) / (1 - p_chance))) / D
    D     = max(hits + conflicts + occluded, 2 * min_overlap * min(n_ref, n_query))

so it means the same for scans of 180 or 361 beams, and for 360° places made of several scans.
The floor on ``D`` keeps a pose that overlaps the other scan on a handful of beams from scoring
as high as one that explains half the scan. With the defaults a perfect match scores
``log(0.8 / 0.2) = 1.386``; a pose with as many conflicts as hits scores 0.

The classification of the endpoints runs in a small C loop (``mcsmatch/_sensor.c``, built at
install like the clique kernel) when it is built and in numpy otherwise, with the same codes
(``tests/test_scoring_speed.py``); the ranges, bearings and beam indices are numpy's either way.
One candidate at 361 beams with both scans prepared costs about 0.11 ms compiled and 0.19 ms in
numpy (0.30-0.35 ms before the per-beam windows were precomputed; CSAIL scans, the shared
2-core machine under load). Prepare each scan once with :class:`RangeImage` when it is scored
many times.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ScanError
from .geometry import Pose2D
from .scan import Scan

try:  # the compiled classification (_sensor.c); numpy gives the same codes without it
    import mcsmatch._sensor as _native
except ImportError:  # pragma: no cover - exercised by switching it off in the tests
    _native = None

__all__ = [
    "SensorModelParams",
    "AlignmentScore",
    "RangeImage",
    "as_range_image",
    "score_alignment",
    "score_alignments",
    "score_views",
]

_HIT, _CONFLICT, _OCCLUDED, _OUTSIDE = 0, 1, 2, 3


@dataclass(frozen=True, slots=True)
class SensorModelParams:
    """The sensor model behind :func:`score_alignment`.

    Attributes
    ----------
    sigma_0 : float
        Range-independent part of the endpoint uncertainty (m). 0.05 m: a laser's range noise
        (about 1-2 cm for a SICK LMS) plus the position error of a matched pose (median 3.4 cm
        on Intel consecutive keyframes, README "Real logs").
    sigma_rel : float
        Range-proportional part (m per m of range). 0.01: the lateral shift of an endpoint under
        the 0.0085 rad median heading error of a matched pose, which on an inclined surface
        becomes a range difference of the same order.
    k : float
        Tolerance in sigmas: an endpoint is a hit within ``k * sigma(r)`` of the other beam's
        reading. 2.0 (about 95 % of a Gaussian).
    window : int
        Beams either side of the nearest one that an endpoint is compared with. 1: the angular
        discretisation (half a beam step) and small rotation errors move an endpoint by up to
        one beam.
    p_hit : float
        Probability that an endpoint in view is a hit when the scans truly match at this pose.
        0.8: people, doors and glass change between visits, and pose errors cost a few beams at
        grazing incidence.
    p_chance : float
        Probability of a hit when the pose is wrong (the "no match" model). 0.2: in indoor
        scans most endpoints of a wrong pose land in free space or behind walls; walls shared
        by chance (a corridor) still make many hits.
    min_overlap : float
        Floor of the denominator as a fraction of the smaller scan's valid beams (per
        direction): 0.2. A pose explaining fewer beams than that is scored as if the rest were
        occluded (no evidence), not as a perfect match.
    min_range : float
        Endpoints closer than this to the other sensor are "outside" (m): 0.1 m (the robot
        itself).

    The paper (seed 001, §III.E) scores with a sensor model "point by point" but gives no
    constants; these are chosen from the sensor and the matched-pose accuracy above, not fitted
    to a log.
    """

    sigma_0: float = 0.05
    sigma_rel: float = 0.01
    k: float = 2.0
    window: int = 1
    p_hit: float = 0.8
    p_chance: float = 0.2
    min_overlap: float = 0.2
    min_range: float = 0.1

    def __post_init__(self) -> None:
        for name in ("sigma_0", "sigma_rel", "k", "p_hit", "p_chance", "min_overlap",
                     "min_range"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ValueError(f"SensorModelParams.{name} must be a finite number, got {value!r}")
        if self.sigma_0 <= 0 or self.sigma_rel < 0 or self.k <= 0:
            raise ValueError("SensorModelParams: sigma_0 and k must be positive, sigma_rel >= 0")
        if not 0 < self.p_chance < self.p_hit < 1:
            raise ValueError(
                f"SensorModelParams: need 0 < p_chance < p_hit < 1, got p_chance="
                f"{self.p_chance}, p_hit={self.p_hit}")
        if not 0 <= self.min_overlap <= 1:
            raise ValueError(f"SensorModelParams.min_overlap must be in [0, 1], got "
                             f"{self.min_overlap}")
        if not isinstance(self.window, int) or self.window < 0:
            raise ValueError(f"SensorModelParams.window must be an int >= 0, got {self.window!r}")
        if self.min_range < 0:
            raise ValueError("SensorModelParams.min_range must be >= 0")

    @property
    def hit_weight(self) -> float:
        """Log-likelihood ratio of a hit (nats): ``log(p_hit / p_chance)``."""
        return math.log(self.p_hit / self.p_chance)

    @property
    def conflict_weight(self) -> float:
        """Log-likelihood ratio of a conflict (nats, negative)."""
        return math.log((1.0 - self.p_hit) / (1.0 - self.p_chance))


@dataclass(frozen=True, slots=True)
class AlignmentScore:
    """How well a pose explains two scans' beams (see the module docstring).

    Attributes
    ----------
    score : float
        Log-likelihood ratio per beam in view (nats), both directions; higher is better.
        Comparable across scans of any size: one threshold serves a whole log.
    overlap : float
        Fraction of the valid endpoints (both directions) that are in view of the other scan
        (hit, conflict or occluded), in ``[0, 1]``.
    hits, conflicts, unknown : int
        Endpoint counts over both directions; ``unknown`` = occluded + outside.
    compared : int
        ``hits + conflicts``: endpoints that gave evidence.
    hits_query, conflicts_query : int
        The query's endpoints judged against the ref (the query -> ref direction).
    hits_ref, conflicts_ref : int
        The ref's endpoints judged against the query.
    n_valid : int
        Valid endpoints of both sides (the denominator of ``overlap``).
    """

    score: float
    overlap: float
    hits: int
    conflicts: int
    unknown: int
    compared: int
    hits_query: int = 0
    conflicts_query: int = 0
    hits_ref: int = 0
    conflicts_ref: int = 0
    n_valid: int = 0

    @property
    def hit_ratio(self) -> float:
        """``hits / compared`` (NaN when nothing was compared)."""
        return self.hits / self.compared if self.compared else float("nan")

    def to_dict(self) -> dict[str, float | int]:
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


class RangeImage:
    """A scan prepared for scoring: its endpoints and its beams as a lookup table.

    Build once per scan (O(n)); :func:`score_alignment` accepts it wherever it takes a
    :class:`~mcsmatch.scan.Scan`.

    Attributes
    ----------
    points : ndarray, shape (m, 2)
        Valid endpoints in the sensor frame (m).
    angles : ndarray, shape (n,)
        Beam angles (rad), strictly increasing.
    free_range : ndarray, shape (n,)
        How far each beam saw free space: the reading for a valid beam, ``max_range`` for a no
        return, NaN for an unknown beam (nothing known).
    surface : ndarray, shape (n,)
        The reading of a valid beam, NaN otherwise (nothing to hit).
    max_range : float
    """

    __slots__ = ("points", "angles", "free_range", "surface", "max_range", "_start", "_span",
                 "_uniform", "_step", "n_beams", "_windows")

    def __init__(self, scan: Scan) -> None:
        if not isinstance(scan, Scan):
            raise TypeError(f"RangeImage needs a Scan, got {type(scan).__name__}")
        self.points = scan.points()
        self.angles = scan.angles
        self.n_beams = scan.n_beams
        valid = scan.valid_mask
        self.surface = np.where(valid, scan.ranges, np.nan)
        self.free_range = np.where(valid, scan.ranges,
                                   np.where(scan.no_return_mask, scan.max_range, np.nan))
        self.max_range = float(scan.max_range)
        n = scan.n_beams
        step = scan.angular_resolution if n > 1 else 0.0
        self._step = step
        half = 0.5 * step
        self._start = float(self.angles[0]) - half if n else 0.0
        self._span = float(self.angles[-1] - self.angles[0]) + step if n else 0.0
        if n > 1:
            self._uniform = bool(np.allclose(np.diff(self.angles), step, rtol=1e-6,
                                             atol=1e-9))
        else:
            self._uniform = True
        self._windows: dict[int, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}

    def windows(self, w: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Per beam, the ``2 w + 1`` surfaces of its window ``(n, 2w+1)`` (beams past either end
        of the scan repeat the end beam) and the smallest free range in it ``(n,)`` (NaN when
        any beam of the window is unknown). Built once per ``w``."""
        hit = self._windows.get(w)
        if hit is None:
            n = self.n_beams
            cols = np.clip(np.arange(n)[:, None] + np.arange(-w, w + 1)[None, :], 0,
                           max(n - 1, 0))
            hit = self._windows[w] = (self.surface[cols], np.min(self.free_range[cols], axis=1)
                                      if n else np.zeros(0))
        return hit

    @property
    def n_valid(self) -> int:
        return int(self.points.shape[0])

    def beam_of(self, bearing: NDArray[np.float64]) -> NDArray[np.int64]:
        """Nearest beam index for bearings (rad, any wrap); -1 outside the field of view."""
        if self.n_beams == 0:
            return np.full(bearing.shape, -1, dtype=np.int64)
        if self.n_beams == 1:
            return np.zeros(bearing.shape, dtype=np.int64)
        rel = np.mod(bearing - self._start, 2.0 * math.pi)
        inside = rel < self._span
        if self._uniform:
            idx = np.floor(rel / self._step).astype(np.int64)
        else:
            a = self._start + rel
            idx = np.searchsorted(self.angles, a)
            idx = np.clip(idx, 1, self.n_beams - 1)
            left = self.angles[idx - 1]
            idx = np.where(np.abs(a - left) <= np.abs(self.angles[idx] - a), idx - 1, idx)
        idx = np.minimum(np.maximum(idx, 0), self.n_beams - 1)
        return np.where(inside, idx, -1)

    def classify(self, pts: NDArray[np.float64], params: SensorModelParams) -> NDArray[np.int8]:
        """Classify points given in this scan's frame ``(..., 2)``: hit/conflict/occluded/outside.

        Returns an int8 array of the points' leading shape with codes 0 hit, 1 conflict,
        2 occluded, 3 outside. O(points * (2 window + 1)).
        """
        return self.classify_xy(pts[..., 0], pts[..., 1], params)

    def classify_xy(self, x: NDArray[np.float64], y: NDArray[np.float64],
                    params: SensorModelParams) -> NDArray[np.int8]:
        """:meth:`classify` of the points ``(x, y)`` (coordinate arrays of one shape).

        A point is compared with the beams of its window (:meth:`windows`): a hit when one of
        their surfaces lies within the tolerance, a conflict when every one of them saw free
        space beyond it (the window's smallest free range minus the tolerance is beyond it:
        the same test, rounding being monotonic), occluded when its own beam's surface is in
        front of it. In C (``mcsmatch/_sensor.c``) after the numpy ranges and beams when it is
        built: the same codes.
        """
        rho = np.hypot(x, y)
        idx = self.beam_of(np.arctan2(y, x))
        if (_native is not None and rho.size and self.n_beams
                and self.free_range.dtype == np.float64 and self.surface.dtype == np.float64):
            surf, free_min = self.windows(params.window)
            code = np.empty(rho.shape, dtype=np.int8)
            _native.classify(np.ascontiguousarray(rho), np.ascontiguousarray(idx), surf,
                             free_min, self.free_range, int(params.window),
                             float(params.min_range), float(self.max_range), float(params.k),
                             float(params.sigma_0), float(params.sigma_rel), code)
            return code
        ok = (idx >= 0) & (rho >= params.min_range) & (rho < self.max_range)
        if not np.any(ok):
            return np.full(rho.shape, _OUTSIDE, dtype=np.int8)
        j = np.where(ok, idx, 0)
        surf, free_min = self.windows(params.window)
        tol = params.k * (params.sigma_0 + params.sigma_rel * rho)
        with np.errstate(invalid="ignore"):
            hit = np.any(np.abs(surf[j] - rho[..., None]) <= tol[..., None], axis=-1)
            # conflict: every neighbouring beam saw free space beyond the point (NaN -> False)
            conflict = free_min[j] - tol > rho
            # occluded: the nearest beam's surface is in front of the point
            occluded = self.free_range[j] + tol < rho
        code = np.where(occluded, _OCCLUDED, _OUTSIDE).astype(np.int8)
        code[conflict] = _CONFLICT
        code[hit] = _HIT
        code[~ok] = _OUTSIDE
        return code


def as_range_image(data: Scan | RangeImage) -> RangeImage:
    """``data`` as a :class:`RangeImage` (a Scan is prepared once; an image is returned as is)."""
    if isinstance(data, RangeImage):
        return data
    if isinstance(data, Scan):
        return RangeImage(data)
    raise TypeError(f"expected a Scan or a RangeImage, got {type(data).__name__}")


def _poses_array(poses: Sequence[Pose2D] | ArrayLike) -> NDArray[np.float64]:
    if isinstance(poses, Pose2D):
        return np.array([poses.as_xytheta()])
    items = list(poses) if not isinstance(poses, np.ndarray) else poses
    if len(items) and isinstance(items[0], Pose2D):
        arr = np.array([p.as_xytheta() for p in items], dtype=np.float64)
    else:
        arr = np.asarray(items, dtype=np.float64)
        if arr.size == 0:
            arr = arr.reshape(0, 3)
    if arr.ndim != 2 or arr.shape[1] != 3 or not np.all(np.isfinite(arr)):
        raise ScanError(f"poses must be Pose2D objects or a finite (P, 3) array, got shape "
                        f"{arr.shape}")
    return arr


def _transform(points: NDArray[np.float64], poses: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(P, m, 2)``: points mapped by each ``(x, y, theta)`` row of ``poses``."""
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    px, py = points[None, :, 0], points[None, :, 1]
    return np.stack([c * px - s * py + poses[:, 0:1], s * px + c * py + poses[:, 1:2]], axis=-1)


def _inverse(poses: NDArray[np.float64]) -> NDArray[np.float64]:
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    x, y = poses[:, 0], poses[:, 1]
    return np.column_stack([-(c * x + s * y), s * x - c * y, -poses[:, 2]])


def _transform_xy(points: NDArray[np.float64], poses: NDArray[np.float64]
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`_transform` as x and y coordinates, ``(P, m)`` each (the same arithmetic)."""
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    px, py = points[None, :, 0], points[None, :, 1]
    return c * px - s * py + poses[:, 0:1], s * px + c * py + poses[:, 1:2]


def _counts(codes: NDArray[np.int8]) -> NDArray[np.int64]:
    """``(P, 4)`` counts of each code per row of ``(P, m)`` codes."""
    p, m = codes.shape
    rows = np.arange(p, dtype=np.int64)[:, None] * 4
    return np.bincount((rows + codes).ravel(), minlength=4 * p).reshape(p, 4)


def _assemble(cq: NDArray[np.int64], cr: NDArray[np.int64], n_query: int, n_ref: int,
              n_floor: int, params: SensorModelParams) -> list[AlignmentScore]:
    out = []
    hw, cw = params.hit_weight, params.conflict_weight
    floor = 2.0 * params.min_overlap * n_floor
    n_valid = n_query + n_ref
    for q, r in zip(cq.tolist(), cr.tolist()):
        hits, conflicts = q[0] + r[0], q[1] + r[1]
        occluded, outside = q[2] + r[2], q[3] + r[3]
        in_view = hits + conflicts + occluded
        denom = max(in_view, floor)
        score = (hw * hits + cw * conflicts) / denom if denom > 0 else 0.0
        out.append(AlignmentScore(
            score=float(score), overlap=in_view / n_valid if n_valid else 0.0,
            hits=hits, conflicts=conflicts, unknown=occluded + outside,
            compared=hits + conflicts, hits_query=q[0], conflicts_query=q[1],
            hits_ref=r[0], conflicts_ref=r[1], n_valid=n_valid))
    return out


def score_alignments(ref: Scan | RangeImage, query: Scan | RangeImage,
                     poses: Sequence[Pose2D] | ArrayLike,
                     params: SensorModelParams | None = None) -> list[AlignmentScore]:
    """Score many candidate poses ``T_ref_query`` of one scan pair at once.

    Parameters
    ----------
    ref, query : Scan or RangeImage
        The two scans (prepare them with :class:`RangeImage` when scoring them often).
    poses : sequence of Pose2D or array_like, shape (P, 3)
        Candidate poses of the query in the ref frame, ``(x, y, theta)`` in metres and radians.
    params : SensorModelParams, optional

    Returns
    -------
    list of AlignmentScore
        One per pose, in order.

    Notes
    -----
    Vectorised over poses and beams: O(P * (n_ref + n_query) * (2 window + 1)) time and memory.
    """
    params = params or SensorModelParams()
    R, Q = as_range_image(ref), as_range_image(query)
    P = _poses_array(poses)
    if P.shape[0] == 0:
        return []
    cq = _counts(R.classify_xy(*_transform_xy(Q.points, P), params))           # query -> ref
    cr = _counts(Q.classify_xy(*_transform_xy(R.points, _inverse(P)), params))  # ref -> query
    return _assemble(cq, cr, Q.n_valid, R.n_valid, min(Q.n_valid, R.n_valid), params)


def score_alignment(ref: Scan | RangeImage, query: Scan | RangeImage, T_ref_query: Pose2D,
                    params: SensorModelParams | None = None) -> AlignmentScore:
    """Score the pose ``T_ref_query`` of ``query`` in ``ref``'s frame with the sensor model.

    Parameters
    ----------
    ref, query : Scan or RangeImage
        Raw scans (ranges, angles, max range, no returns are all used).
    T_ref_query : Pose2D
        Candidate pose of the query scan's sensor in the ref scan's sensor frame.
    params : SensorModelParams, optional
        The sensor model (defaults documented there).

    Returns
    -------
    AlignmentScore
        ``score`` (nats per beam in view; see the module docstring), ``overlap``, the counts.
        Symmetric: ``score_alignment(query, ref, T.inv())`` gives the same score with the
        directions swapped.

    Notes
    -----
    Seed 001, §III.E: each candidate transform is scored point by point with a sensor model,
    the points assumed independent. O(n_ref + n_query) per pose.

    Examples
    --------
    >>> import math
    >>> scan = Scan.from_fov([2.0] * 181, fov=math.pi)          # a half circle of radius 2 m
    >>> good = score_alignment(scan, scan, Pose2D.identity())
    >>> bad = score_alignment(scan, scan, Pose2D(0.5, 0.0, 0.0))
    >>> good.hits, good.conflicts, round(good.score, 3)
    (362, 0, 1.386)
    >>> bad.score < 0 < good.score
    True
    """
    if not isinstance(T_ref_query, Pose2D):
        T_ref_query = Pose2D.from_xytheta(T_ref_query)
    return score_alignments(ref, query, [T_ref_query], params)[0]


def score_views(views: Sequence[tuple[Scan | RangeImage, Pose2D]], query: Scan | RangeImage,
                T_place_query: Pose2D,
                params: SensorModelParams | None = None) -> AlignmentScore:
    """Score a query against a place made of several scans (a 360° local submap).

    Parameters
    ----------
    views : sequence of (Scan or RangeImage, Pose2D)
        The place's member scans with their poses ``T_place_view`` in the place frame (fused by
        the odometry between them).
    query : Scan or RangeImage
    T_place_query : Pose2D
        Candidate pose of the query in the place frame.
    params : SensorModelParams, optional

    Returns
    -------
    AlignmentScore
        As :func:`score_alignment`, with the place's side counted over all views.

    Notes
    -----
    Query -> place: a query endpoint is a hit when **any** view hits it, a conflict when no view
    hits it and at least one view saw through it, occluded when some view saw a surface in front
    of it, otherwise outside. Place -> query: every view's endpoints are judged against the query
    (an endpoint seen by several views counts once per view; the per-beam-in-view normalisation
    keeps the score's meaning). A single view gives exactly :func:`score_alignment`.
    O(V * (n_view + n_query)).
    """
    params = params or SensorModelParams()
    if not isinstance(T_place_query, Pose2D):
        T_place_query = Pose2D.from_xytheta(T_place_query)
    if len(views) == 0:
        raise ScanError("score_views needs at least one view")
    Q = as_range_image(query)
    codes_q = None
    cr = np.zeros(4, dtype=np.int64)
    n_ref = 0
    for scan, T_place_view in views:
        V = as_range_image(scan)
        if not isinstance(T_place_view, Pose2D):
            T_place_view = Pose2D.from_xytheta(T_place_view)
        T_view_query = T_place_view.inv() @ T_place_query
        P = np.array([T_view_query.as_xytheta()])
        c = V.classify_xy(*_transform_xy(Q.points, P), params)[0]
        if codes_q is None:
            codes_q = c
        else:  # precedence: hit < conflict < occluded < outside (smaller code wins)
            codes_q = np.minimum(codes_q, c)
        cr += _counts(Q.classify_xy(*_transform_xy(V.points, _inverse(P)), params))[0]
        n_ref += V.n_valid
    cq = _counts(codes_q[None, :])
    # the floor uses the query's size: a 360° place has about twice a single scan's beams
    return _assemble(cq, cr[None, :], Q.n_valid, n_ref, min(Q.n_valid, n_ref), params)[0]
