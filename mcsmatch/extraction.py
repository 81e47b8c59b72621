"""Feature extraction from one 2D laser scan: clusters, foreground points and edges, lines (§3).

This is the second stage of the pipeline ``scan -> features -> matcher -> pose -> place decision``.
It implements §3 of Bailey, Nebot et al., "Robust Distinctive Place Recognition for Topological
Maps" (2000):

1. **Sequential clustering** (:func:`cluster_scan`). Consecutive valid readings ``R_i, R_{i+1}``
   stay in one cluster while ``|R_i - R_{i+1}| < C1 + C2 * min(R_i, R_{i+1})`` (the paper's
   ``Delta R_max``, ``C1 = 0.07 m``, ``C2 = 0.04 m/m``).
2. **Foreground edges and points.** Each cluster's two end readings are compared with the facing
   end readings of the two adjacent clusters. A *reasonably large* cluster whose end is nearer than
   the neighbour's facing end gives a foreground **EDGE** at that end reading; a *fairly small*
   cluster nearer than both neighbours gives a foreground **POINT** (a pole, a leg, a column).
3. **Lines**: split-and-merge (Nguyen et al. 2005, the paper's ref [5]) on each cluster, a total
   least-squares fit per segment, collinear neighbouring segments merged (also across clusters).

What lies beyond a cluster end is a :class:`Beyond` value, decided by the reading *adjacent* to the
end reading (or the first one past a dropout):

* a valid reading (the facing end of the neighbouring cluster): ``BEHIND`` if its range is larger,
  ``NEARER`` otherwise;
* a run of no-return readings (``+inf`` or at/above ``max_range``): ``FAR``, the background is
  far away, which counts as behind; except when the end reading is within ``Delta R_max`` of
  ``max_range`` (then ``UNKNOWN``: the surface may continue out of range, a receding wall), and
  except for a short run (at most ``max_no_return_gap``, a *dropout*): then the reading past it
  decides, as if the dropout were not there;
* an unknown reading (NaN, ``-inf``, below ``min_range``): ``UNKNOWN``, nothing is claimed there;
* the first/last beam of the field of view: ``BOUNDARY``, the object may continue outside the
  view, so nothing is claimed either (unless ``skip_fov_boundary=False``, then it counts as far).

Departures from the paper (each is a documented parameter):

* Gaps: runs of up to ``max_unknown_gap`` unknown readings and of up to ``max_no_return_gap``
  no-return readings (dropouts) are bridged when the range test passes across them. Across a
  bridged gap of ``g`` beams the ``C2`` term is multiplied by ``g + 1``, because the readings are
  ``g + 1`` beam steps apart. Without this, every dropout in a wall cuts it into pieces whose
  ends face "far background": on the simulated corridor with 2% dropouts, point precision
  falls from 0.97 to 0.62 (0.97 with the default ``max_no_return_gap = 2``).
* **Grazing walls.** With ``C2 = 0.04`` a wall seen at a steep incidence breaks into clusters
  (at 1 degree per beam, beyond about 66 degrees incidence); the near end of each piece would look
  like an occluding edge. An end is therefore *not* an edge when the neighbour's facing reading
  continues the end's local line (within ``edge_continuation_tol``): that is the same surface,
  not an occlusion.
* Points are placed at the centre of a round object (``point_center="arc"``): the centroid of the
  hits pushed back along its bearing by ``pi/4`` of the estimated radius (the mean depth of a
  semicircle sampled uniformly across its width); ``"centroid"`` keeps the plain centroid.
* "Fairly small" and "reasonably large" are made concrete: extents in metres and reading counts
  (``point_max_extent = 0.7`` m takes in columns; a lone reading can be a point).
* A no-return beside a reading within ``Delta R_max`` of ``max_range`` is not far background
  (see above): otherwise every wall receding out of range would end in a phantom edge.
* Lines: split-and-merge runs per cluster, but the merge step also joins collinear, nearby
  segments of neighbouring clusters (a wall broken by a pole's shadow or by grazing incidence is
  one line); ``edge_position="half_step"`` optionally moves edges half a beam outward.

Measured (``tests/test_extraction.py``; defaults): on the simulated corridor 85% of the planted
circles within 8 m (96% of the railing's thin poles) are found within 0.1 m, 97% of the points are
on a circle or a person, 97% of the lines lie on a wall, 88% of the door jambs within 8 m give an
edge. On Intel: 4.2 points, 2.5 edges and 4.2 lines per scan (means); 60% of point features
reappear within 0.2 m in the next keyframe (78% of those that should be visible there), 72% of
lines. About 0.5-0.7 ms per scan (median; 180-beam Intel, 361-beam simulated).

Units are metres and radians; everything is in the scan's own sensor frame.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from enum import IntEnum
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ScanError
from .features import FeatureSet, PointKind
from .scan import Scan

logger = logging.getLogger(__name__)

__all__ = [
    "Beyond",
    "Cluster",
    "ExtractionParams",
    "ExtractionParamsError",
    "LineFit",
    "cluster_scan",
    "extract_features",
    "extract_lines",
]


class ExtractionParamsError(ScanError):
    """An :class:`ExtractionParams` field is out of range (a ``ScanError``, so a ``ValueError``)."""


class Beyond(IntEnum):
    """What lies beyond one end of a cluster (decided by the adjacent reading, or by the first
    reading past a dropout of at most ``max_no_return_gap`` no-returns)."""

    NEARER = 0  #: that reading is valid and nearer than this end
    BEHIND = 1  #: that reading is valid and farther (the neighbour is behind)
    FAR = 2  #: a longer run of no-returns (far background: counts as behind)
    UNKNOWN = 3  #: that reading is unknown (NaN, error code, too close), or far is doubtful
    BOUNDARY = 4  #: the end (or the dropout beside it) touches the field of view's limit


@dataclass(frozen=True, slots=True)
class ExtractionParams:
    """Thresholds of the §3 feature extraction. Defaults suit 0.5 and 1 degree indoor lasers.

    Attributes
    ----------
    c1 : float
        m. ``Delta R_max = c1 + c2 * min(R_i, R_{i+1})`` (paper §3: 0.07 m).
    c2 : float
        m/m. Range-proportional part of ``Delta R_max`` (paper §3: 0.04).
    max_unknown_gap : int
        Longest run of unknown readings (NaN, error codes) bridged inside a cluster when the range
        test passes across it. Longer runs end the cluster and the side counts as unknown.
    max_no_return_gap : int
        Longest run of no-return readings treated as a dropout: bridged inside a cluster when the
        range test passes across it, and looked through when deciding what lies beyond a cluster
        end. Longer runs are far background. 0: the paper's reading, any no-return is far
        background (fragile: see the module notes).
    point_max_extent : float
        m. A "fairly small" cluster (point candidate) has an extent (largest distance from either
        end reading to any reading of the cluster) at most this. 0.7 m takes in poles, legs and
        columns up to 0.3 m radius: on the simulated corridor it finds 94% of the visible circles
        (0.3 m: 65%, columns and pillars missed) at the same precision, and on Intel it makes
        points slightly more stable between scans.
    point_min_readings, point_max_readings : int
        Reading counts of a point candidate. One reading is enough by default: at 1 degree per
        beam a chair or table leg often gets a single beam. On Intel this raises the point
        features per scan from 5.1 to 6.7 (scans with at least three: 76% to 85%) at the same
        scan-to-scan stability (0.59-0.60); on the simulated corridor point precision goes from
        0.98 to 0.975. A mixed pixel (a reading between a foreground edge and the background)
        is never a point: the foreground side is nearer.
    point_center : {"arc", "centroid"}
        Where the point goes: ``"arc"`` (default) is the centroid pushed back along its bearing
        by ``pi/4`` times the estimated radius, the centre of a round pole; ``"centroid"`` is the
        mean of the readings (the visible surface).
    edge_min_extent : float
        m. A "reasonably large" cluster (edge candidate) has an extent at least this.
    edge_min_readings : int
        Reading count of an edge candidate.
    edge_continuation_tol : float
        m. An end is not an edge when the neighbour's facing reading lies within this distance of
        the line through the last ``edge_continuation_readings`` readings, beyond the end (a wall
        broken at grazing incidence). ``0`` disables the test (the paper's rule).
    edge_continuation_readings : int
        Readings at each end used for that local line (at least 3).
    edge_position : {"reading", "half_step"}
        Where an EDGE goes: ``"reading"`` (default, the paper) is the end reading itself, up to
        one beam step (along the surface: long at grazing incidence) short of the true edge;
        ``"half_step"`` moves it along the end's local line to the ray half a beam beyond, which
        halves the expected sampling error (on the simulated corridor edges within 0.15 m of the
        true wall ends rise from 66% to 74%; on Intel scan-to-scan stability is unchanged,
        0.60 vs 0.60).
    skip_fov_boundary : bool
        The first/last beam of the field of view is never an edge, and a cluster touching it is
        never a point (default, the object may continue outside the view). ``False`` treats the
        boundary as far background.
    line_split_dist : float
        m. Split-and-merge: a segment is split at its reading farthest from the chord joining its
        end readings when that distance exceeds this.
    line_min_readings : int
        Fewest readings of a reported line.
    line_min_length : float
        m. Shortest reported segment (between the projected end readings).
    line_max_rms : float
        m. Largest RMS orthogonal residual of a reported line (also of a merge result).
    line_merge_angle : float
        rad. Neighbouring segments (in scan order, also of different clusters) merge when their
        directions differ by less than this...
    line_merge_dist : float
        m. ...each one's end points lie within this of the other's line...
    line_merge_max_gap : float
        m. ...and the gap between them (last reading of one to first of the next) is at most this.
        A doorway (about 0.8 m) is wider than the default, so the wall pieces stay two lines.
    """

    c1: float = 0.07
    c2: float = 0.04
    max_unknown_gap: int = 1
    max_no_return_gap: int = 2
    point_max_extent: float = 0.7
    point_min_readings: int = 1
    point_max_readings: int = 120
    point_center: Literal["arc", "centroid"] = "arc"
    edge_min_extent: float = 0.5
    edge_min_readings: int = 5
    edge_continuation_tol: float = 0.1
    edge_continuation_readings: int = 5
    skip_fov_boundary: bool = True
    edge_position: Literal["reading", "half_step"] = "reading"
    line_split_dist: float = 0.08
    line_min_readings: int = 6
    line_min_length: float = 0.5
    line_max_rms: float = 0.03
    line_merge_angle: float = math.radians(5.0)
    line_merge_dist: float = 0.08
    line_merge_max_gap: float = 0.5

    def __post_init__(self) -> None:
        def check(ok: bool, what: str) -> None:
            if not ok:
                raise ExtractionParamsError(f"ExtractionParams: {what}")

        nonneg = ("c1", "c2", "point_max_extent", "edge_min_extent", "edge_continuation_tol",
                  "line_min_length", "line_merge_dist", "line_merge_max_gap")
        for name in nonneg:
            value = getattr(self, name)
            check(isinstance(value, int | float) and math.isfinite(value) and value >= 0,
                  f"{name} must be finite and >= 0, got {value!r}")
        for name in ("line_split_dist", "line_max_rms"):
            value = getattr(self, name)
            check(isinstance(value, int | float) and math.isfinite(value) and value > 0,
                  f"{name} must be finite and > 0, got {value!r}")
        check(self.c1 > 0 or self.c2 > 0, "c1 and c2 cannot both be 0")
        check(isinstance(self.line_merge_angle, int | float)
              and 0 <= self.line_merge_angle < math.pi / 2,
              f"line_merge_angle must be in [0, pi/2) rad, got {self.line_merge_angle!r}")
        ints = {"max_unknown_gap": 0, "max_no_return_gap": 0, "point_min_readings": 1,
                "point_max_readings": 1, "edge_min_readings": 2, "edge_continuation_readings": 3,
                "line_min_readings": 2}
        for name, low in ints.items():
            value = getattr(self, name)
            check(isinstance(value, int | np.integer) and not isinstance(value, bool)
                  and value >= low, f"{name} must be an integer >= {low}, got {value!r}")
        check(self.point_min_readings <= self.point_max_readings,
              "point_min_readings must not exceed point_max_readings")
        check(self.point_center in ("arc", "centroid"),
              f"point_center must be 'arc' or 'centroid', got {self.point_center!r}")
        check(isinstance(self.skip_fov_boundary, bool), "skip_fov_boundary must be a bool")
        check(self.edge_position in ("reading", "half_step"),
              f"edge_position must be 'reading' or 'half_step', got {self.edge_position!r}")


_DEFAULT = ExtractionParams()


@dataclass(frozen=True, eq=False, slots=True)
class Cluster:
    """One cluster of consecutive readings (§3), in the sensor frame.

    Attributes
    ----------
    start, stop : int
        Beam index range ``[start, stop)``: first valid beam and one past the last valid beam.
        Bridged unknown and no-return readings inside it are not part of ``beam_indices``.
    beam_indices : ndarray of int, shape (k,)
        The valid beams of the cluster, increasing.
    ranges : ndarray, shape (k,)
        Their ranges, metres.
    points : ndarray, shape (k, 2)
        Their Cartesian end points, metres.
    extent : float
        Largest distance from either end reading to any reading of the cluster, metres.
    left, right : Beyond
        What lies beyond the first (lower-angle) and the last end.
    left_range, right_range : float
        Range of the reading that decided ``left`` / ``right`` (NaN unless NEARER or BEHIND),
        metres.
    """

    start: int
    stop: int
    beam_indices: NDArray[np.int64]
    ranges: NDArray[np.float64]
    points: NDArray[np.float64]
    extent: float
    left: Beyond
    right: Beyond
    left_range: float
    right_range: float

    @property
    def n_readings(self) -> int:
        return int(self.beam_indices.size)

    def __repr__(self) -> str:
        return (f"Cluster(beams=[{self.start}, {self.stop}), n={self.n_readings}, "
                f"extent={self.extent:.3f}, left={self.left.name}, right={self.right.name})")


class LineFit(NamedTuple):
    """Lines fitted by :func:`extract_lines` (unpacks as a 5-tuple).

    Attributes
    ----------
    rho : ndarray, shape (L,)
        Distance of the line from the origin, metres, ``>= 0``.
    alpha : ndarray, shape (L,)
        Normal direction in ``[-pi, pi)`` rad, pointing from the origin (the sensor) to the line.
    endpoints : ndarray, shape (L, 2, 2)
        Projections of each segment's first and last reading onto its line, metres.
    residual : ndarray, shape (L,)
        RMS orthogonal distance of the fitted readings from the line, metres.
    n_points : ndarray of int, shape (L,)
        Readings fitted.
    """

    rho: NDArray[np.float64]
    alpha: NDArray[np.float64]
    endpoints: NDArray[np.float64]
    residual: NDArray[np.float64]
    n_points: NDArray[np.int64]


# ---------------------------------------------------------------------------------------------
# clustering


class _Clusters(NamedTuple):
    """Vectorised clustering result; cluster ``c`` is readings ``first[c] .. last[c]`` of ``v``."""

    v: NDArray[np.int64]  # (k,) valid beam indices
    r: NDArray[np.float64]  # (k,) their ranges
    xy: NDArray[np.float64]  # (k, 2) their points
    first: NDArray[np.int64]  # (m,) index into v of each cluster's first reading
    last: NDArray[np.int64]  # (m,) ... last reading (inclusive)
    extent: NDArray[np.float64]  # (m,)
    left: NDArray[np.int64]  # (m,) Beyond values
    right: NDArray[np.int64]
    left_range: NDArray[np.float64]  # (m,) NaN when the adjacent reading is not valid
    right_range: NDArray[np.float64]


def _check_params(params: ExtractionParams | None) -> ExtractionParams:
    if params is None:
        return _DEFAULT
    if not isinstance(params, ExtractionParams):
        raise ExtractionParamsError(
            f"params must be an ExtractionParams or None, got {type(params).__name__}")
    return params


def _beyond(end_beam: NDArray[np.int64], step: int, end_range: NDArray[np.float64], scan: Scan,
            run: NDArray[np.int64], p: ExtractionParams
            ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Classify what lies beyond cluster ends at beams ``end_beam``, looking ``step`` (-1 or +1).

    ``run[i]`` is the length of the run of no-return readings that starts at beam ``i`` and goes
    in direction ``step`` (0 when beam ``i`` is not a no-return). A run of at most
    ``max_no_return_gap`` readings is a dropout: the reading past it decides. A longer run is
    FAR, except beside an end reading within ``Delta R_max`` of ``max_range`` (UNKNOWN: the
    surface may simply continue beyond the maximum range, a wall receding out of reach).
    """
    n = scan.n_beams
    adjacent = end_beam + step
    inside = (adjacent >= 0) & (adjacent < n)
    length = np.where(inside, run[np.clip(adjacent, 0, n - 1)], 0)
    dropout = length <= p.max_no_return_gap
    past = adjacent + step * length  # first beam past the no-return run
    past_inside = (past >= 0) & (past < n)
    idx = np.clip(past, 0, n - 1)
    valid = past_inside & scan.valid_mask[idx]
    adj_range = np.where(valid & dropout, scan.ranges[idx], np.nan)
    room = scan.max_range - end_range >= p.c1 + p.c2 * end_range
    kind = np.where(valid, np.where(adj_range > end_range, Beyond.BEHIND, Beyond.NEARER),
                    np.where(past_inside, Beyond.UNKNOWN, Beyond.BOUNDARY))
    kind = np.where(dropout, kind, np.where(room, Beyond.FAR, Beyond.UNKNOWN))
    kind = np.where(inside, kind, Beyond.BOUNDARY).astype(np.int64)
    return kind, adj_range


def _no_return_runs(no_return: NDArray[np.bool_]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Lengths of the no-return runs from each beam going left and going right: O(n)."""
    n = no_return.size
    i = np.arange(n)
    last_other = np.maximum.accumulate(np.where(no_return, -1, i))
    next_other = np.minimum.accumulate(np.where(no_return, n, i)[::-1])[::-1]
    return (i - last_other).astype(np.int64), (next_other - i).astype(np.int64)


def _cluster(scan: Scan, p: ExtractionParams) -> _Clusters:
    """Sequential §3 clustering, vectorised: O(n) in numpy."""
    valid = scan.valid_mask
    v = np.flatnonzero(valid).astype(np.int64)
    k = v.size
    r = scan.ranges[v]
    a = scan.angles[v]
    xy = np.column_stack([r * np.cos(a), r * np.sin(a)])
    if k == 0:
        e_i = np.zeros(0, dtype=np.int64)
        e_f = np.zeros(0)
        return _Clusters(v, r, xy.reshape(0, 2), e_i, e_i, e_f, e_i, e_i, e_f, e_f)
    no_return = scan.no_return_mask
    unknown = scan.unknown_mask
    c_nr = np.concatenate([[0], np.cumsum(no_return)])
    c_unk = np.concatenate([[0], np.cumsum(unknown)])
    gap = v[1:] - v[:-1] - 1
    gap_nr = c_nr[v[1:]] - c_nr[v[:-1] + 1]
    gap_unk = c_unk[v[1:]] - c_unk[v[:-1] + 1]
    d_r = np.abs(np.diff(r))
    d_r_max = p.c1 + p.c2 * np.minimum(r[:-1], r[1:]) * (gap + 1)
    brk = (d_r >= d_r_max) | (gap_nr > p.max_no_return_gap) | (gap_unk > p.max_unknown_gap)
    cuts = np.flatnonzero(brk)
    first = np.concatenate([[0], cuts + 1]).astype(np.int64)
    last = np.concatenate([cuts, [k - 1]]).astype(np.int64)
    label = np.concatenate([[0], np.cumsum(brk)])
    d_first = np.hypot(*(xy - xy[first[label]]).T)
    d_last = np.hypot(*(xy - xy[last[label]]).T)
    extent = np.maximum.reduceat(np.maximum(d_first, d_last), first)
    run_left, run_right = _no_return_runs(no_return)
    left, left_range = _beyond(v[first], -1, r[first], scan, run_left, p)
    right, right_range = _beyond(v[last], +1, r[last], scan, run_right, p)
    return _Clusters(v, r, xy, first, last, extent, left, right, left_range, right_range)


def cluster_scan(scan: Scan, params: ExtractionParams | None = None) -> list[Cluster]:
    """Cluster a scan's readings sequentially (paper §3).

    Parameters
    ----------
    scan : Scan
        The scan, ``n`` beams (any mix of valid, no-return and unknown readings).
    params : ExtractionParams, optional
        ``c1``, ``c2``, ``max_unknown_gap`` and ``max_no_return_gap`` are used.

    Returns
    -------
    list of Cluster
        In scan order; empty when the scan has no valid reading.

    Notes
    -----
    Consecutive valid readings stay together while ``|R_i - R_j| < c1 + c2 * min(R_i, R_j) *
    (g + 1)`` and the ``g`` readings between them (``g = 0`` for neighbouring beams) are at most
    ``max_unknown_gap`` unknown and ``max_no_return_gap`` no-return readings. O(n) numpy work plus
    one small object per cluster.

    Examples
    --------
    >>> s = Scan.from_fov([2.0, 2.0, 2.0, 5.0, 5.0, float("nan"), 5.0], fov=0.06)
    >>> [(c.start, c.stop, c.left.name, c.right.name) for c in cluster_scan(s)]
    [(0, 3, 'BOUNDARY', 'BEHIND'), (3, 7, 'NEARER', 'BOUNDARY')]
    """
    if not isinstance(scan, Scan):
        raise ScanError(f"cluster_scan needs a Scan, got {type(scan).__name__}")
    cl = _cluster(scan, _check_params(params))
    out = []
    for c in range(cl.first.size):
        i0, i1 = int(cl.first[c]), int(cl.last[c]) + 1
        out.append(Cluster(
            start=int(cl.v[i0]), stop=int(cl.v[i1 - 1]) + 1,
            beam_indices=_ro(cl.v[i0:i1]), ranges=_ro(cl.r[i0:i1]), points=_ro(cl.xy[i0:i1]),
            extent=float(cl.extent[c]), left=Beyond(int(cl.left[c])),
            right=Beyond(int(cl.right[c])), left_range=float(cl.left_range[c]),
            right_range=float(cl.right_range[c])))
    return out


def _ro(a: NDArray) -> NDArray:
    a = np.array(a)
    a.setflags(write=False)
    return a


# ---------------------------------------------------------------------------------------------
# lines: split-and-merge with total least squares from running moments


class _Seg:
    """Moments of a set of readings (indices ``i0 .. i1`` in scan order, maybe with holes)."""

    __slots__ = ("i0", "i1", "n", "sx", "sy", "sxx", "syy", "sxy")

    def __init__(self, i0, i1, n, sx, sy, sxx, syy, sxy):
        self.i0, self.i1, self.n = i0, i1, n
        self.sx, self.sy, self.sxx, self.syy, self.sxy = sx, sy, sxx, syy, sxy

    def merged(self, other: _Seg) -> _Seg:
        return _Seg(self.i0, other.i1, self.n + other.n, self.sx + other.sx, self.sy + other.sy,
                    self.sxx + other.sxx, self.syy + other.syy, self.sxy + other.sxy)

    def fit(self) -> tuple[float, float, float]:
        """Total least squares: ``(rho >= 0, alpha, rms)``."""
        n = self.n
        mx, my = self.sx / n, self.sy / n
        cxx = self.sxx - self.sx * mx
        cyy = self.syy - self.sy * my
        cxy = self.sxy - self.sx * my
        alpha = 0.5 * math.atan2(-2.0 * cxy, cyy - cxx)
        lam = 0.5 * (cxx + cyy) - math.hypot(0.5 * (cxx - cyy), cxy)
        c, s = math.cos(alpha), math.sin(alpha)
        rho = mx * c + my * s
        if rho < 0:
            rho, alpha = -rho, alpha + math.pi
        alpha = (alpha + math.pi) % (2.0 * math.pi) - math.pi
        return rho, alpha, math.sqrt(max(lam, 0.0) / n)


def _split(xy: NDArray[np.float64], i0: int, i1: int, p: ExtractionParams,
           out: list[tuple[int, int]]) -> None:
    """Iterative end-point-fit splitting of readings ``i0 .. i1`` (inclusive) into ``out``."""
    min_n = max(p.line_min_readings, 2)
    x, y = xy[:, 0], xy[:, 1]
    stack = [(i0, i1)]
    while stack:
        a, b = stack.pop()
        if b - a + 1 < min_n:
            continue
        x0, y0, dx, dy = x[a], y[a], x[b] - x[a], y[b] - y[a]
        length = math.hypot(dx, dy)
        if length > 1e-12:
            # |cross(p - p_a, d)| = |x dy - y dx - (x_a dy - y_a dx)|, compared with tol * |d|
            dist = np.abs(x[a:b + 1] * dy - y[a:b + 1] * dx - (x0 * dy - y0 * dx))
            tol = p.line_split_dist * length
        else:
            dist = np.hypot(x[a:b + 1] - x0, y[a:b + 1] - y0)
            tol = p.line_split_dist
        j = int(dist.argmax())
        if dist[j] > tol and 0 < j < b - a:
            stack.append((a + j, b))  # right half processed after the left: scan order kept
            stack.append((a, a + j))
        else:
            out.append((a, b))


def _lines(xy: NDArray[np.float64], runs: list[tuple[int, int]], p: ExtractionParams) -> LineFit:
    """Split each run, merge collinear neighbours (across runs too), fit, filter."""
    return _line_segments(xy, runs, p)[0]


def _line_segments(xy: NDArray[np.float64], runs: list[tuple[int, int]], p: ExtractionParams
                   ) -> tuple[LineFit, list[tuple[int, int]]]:
    """:func:`_lines` plus each line's reading span ``(i0, i1)`` (inclusive, indices into ``xy``).

    A span merged across clusters may include readings that were not fitted (a pole's shadow);
    the oriented features (:mod:`mcsmatch.oriented`) keep only the readings near the line.
    """
    pieces: list[tuple[int, int]] = []
    for a, b in runs:
        _split(xy, a, b, p, pieces)
    if not pieces:
        return _empty_lines(), []
    x, y = xy[:, 0], xy[:, 1]
    cums = [np.concatenate([[0.0], np.cumsum(q)]).tolist() for q in (x, y, x * x, y * y, x * y)]
    segs = []
    for a, b in pieces:
        segs.append(_Seg(a, b, b - a + 1, *(c[b + 1] - c[a] for c in cums)))
    xs, ys = x.tolist(), y.tolist()
    cos_merge = math.cos(p.line_merge_angle)

    def merge_pass(items: list[tuple[_Seg, tuple[float, float, float]]]
                   ) -> list[tuple[_Seg, tuple[float, float, float]]]:
        out: list[tuple[_Seg, tuple[float, float, float]]] = []
        cur, cur_fit = items[0]
        for nxt, nxt_fit in items[1:]:
            if _mergeable(cur, cur_fit, nxt, nxt_fit, xs, ys, cos_merge, p):
                both = cur.merged(nxt) if nxt.i0 > cur.i1 else _union(cur, nxt, cums)
                both_fit = both.fit()
                if both_fit[2] <= p.line_max_rms:
                    cur, cur_fit = both, both_fit
                    continue
            out.append((cur, cur_fit))
            cur, cur_fit = nxt, nxt_fit
        out.append((cur, cur_fit))
        return out

    def strong(item: tuple[_Seg, tuple[float, float, float]]) -> bool:
        seg, (r_, a_, rms) = item
        if seg.n < p.line_min_readings or rms > p.line_max_rms:
            return False
        return _length(seg, r_, a_, xs, ys) >= p.line_min_length

    # merge neighbours; drop pieces that cannot be lines (a pole in front of a wall, clutter);
    # merge again, so the wall pieces either side of such an occluder join up
    merged = merge_pass([(sg, sg.fit()) for sg in segs])
    merged = [item for item in merged if strong(item)]
    if not merged:
        return _empty_lines(), []
    merged = merge_pass(merged)

    rho, alpha, ends, resid, npts, spans = [], [], [], [], [], []
    for seg, (r_, a_, rms) in merged:
        spans.append((seg.i0, seg.i1))
        e = _ends(seg, r_, a_, xs, ys)
        rho.append(r_)
        alpha.append(a_)
        ends.append(e)
        resid.append(rms)
        npts.append(seg.n)
    if not rho:
        return _empty_lines(), []
    return LineFit(np.array(rho), np.array(alpha), np.array(ends, dtype=np.float64),
                   np.array(resid), np.array(npts, dtype=np.int64)), spans


def _ends(seg: _Seg, rho: float, alpha: float, xs: list[float], ys: list[float]
          ) -> list[tuple[float, float]]:
    """Projections of the segment's first and last readings onto its line."""
    c, s = math.cos(alpha), math.sin(alpha)
    out = []
    for i in (seg.i0, seg.i1):
        off = xs[i] * c + ys[i] * s - rho
        out.append((xs[i] - off * c, ys[i] - off * s))
    return out


def _length(seg: _Seg, rho: float, alpha: float, xs: list[float], ys: list[float]) -> float:
    e = _ends(seg, rho, alpha, xs, ys)
    return math.dist(e[0], e[1])


def _union(a: _Seg, b: _Seg, cums: list[list[float]]) -> _Seg:
    """Merge two pieces that share their split reading (``b.i0 == a.i1``): count it once."""
    shared = [c[a.i1 + 1] - c[a.i1] for c in cums]
    m = a.merged(b)
    return _Seg(m.i0, m.i1, m.n - 1, m.sx - shared[0], m.sy - shared[1], m.sxx - shared[2],
                m.syy - shared[3], m.sxy - shared[4])


def _mergeable(a: _Seg, fa, b: _Seg, fb, xs, ys, cos_merge: float, p: ExtractionParams) -> bool:
    """Collinearity test of two neighbouring pieces (undirected angle, mutual distances, gap)."""
    if abs(math.cos(fa[1] - fb[1])) < cos_merge:
        return False
    if math.hypot(xs[b.i0] - xs[a.i1], ys[b.i0] - ys[a.i1]) > p.line_merge_max_gap:
        return False
    for (rho, alpha, _), other in ((fa, b), (fb, a)):
        c, s = math.cos(alpha), math.sin(alpha)
        for i in (other.i0, other.i1):
            if abs(xs[i] * c + ys[i] * s - rho) > p.line_merge_dist:
                return False
    return True


def _empty_lines() -> LineFit:
    return LineFit(np.zeros(0), np.zeros(0), np.zeros((0, 2, 2)), np.zeros(0),
                   np.zeros(0, dtype=np.int64))


def extract_lines(points: ArrayLike, params: ExtractionParams | None = None) -> LineFit:
    """Fit line segments to ordered points of one cluster by split-and-merge (paper §3, ref [5]).

    Parameters
    ----------
    points : array_like, shape (n, 2)
        Readings in scan order, sensor frame, metres. Rows with a NaN or inf break the sequence:
        no segment spans them (so ``scan.points(include_invalid=True)`` works, without §3's
        range-jump clustering; :func:`extract_features` clusters first).
    params : ExtractionParams, optional
        ``line_*`` thresholds are used.

    Returns
    -------
    LineFit
        ``(rho, alpha, endpoints, residual, n_points)`` with shapes ``(L,)``, ``(L,)``,
        ``(L, 2, 2)``, ``(L,)``, ``(L,)``; ``rho >= 0``, the normal ``(cos alpha, sin alpha)``
        points from the origin (the sensor) to the line. ``L = 0`` when nothing qualifies.

    Raises
    ------
    ScanError
        When ``points`` is not ``(n, 2)`` numeric.

    Notes
    -----
    Split (iterative end-point fit): a run is split at the reading farthest from the chord of its
    end readings while that distance exceeds ``line_split_dist``; the split reading belongs to
    both halves. Merge: neighbouring pieces merge when collinear (``line_merge_*``) and the merged
    fit's RMS residual stays within ``line_max_rms``; pieces that fail the filters below are then
    dropped and a second merge pass joins the pieces they separated (a wall behind a pole).
    Each segment is a total least-squares fit (smallest eigenvector of the scatter matrix, from
    running moments); its end points are the
    projections of its first and last readings. Filters: ``line_min_readings``,
    ``line_min_length``, ``line_max_rms``. Cost O(n log n) for typical splits (O(n^2) worst case,
    a spiral), fits O(1) each from prefix sums.

    Examples
    --------
    >>> xs = np.linspace(-1.0, 1.0, 21)
    >>> rho, alpha, ends, resid, n = extract_lines(np.column_stack([np.full(21, 2.0), xs]))
    >>> float(rho[0].round(6)), float(alpha[0].round(6)), int(n[0])
    (2.0, 0.0, 21)
    """
    p = _check_params(params)
    try:
        xy = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ScanError(f"extract_lines: points must be numeric (n, 2), ({exc})") from exc
    if xy.size == 0:
        return _empty_lines()
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ScanError(f"extract_lines: points must have shape (n, 2), got {xy.shape}")
    finite = np.all(np.isfinite(xy), axis=1)
    keep = np.flatnonzero(finite)
    if keep.size == 0:
        return _empty_lines()
    brk = np.flatnonzero(np.diff(keep) > 1)
    starts = np.concatenate([[0], brk + 1])
    stops = np.concatenate([brk, [keep.size - 1]])
    return _lines(np.ascontiguousarray(xy[keep]), list(zip(starts.tolist(), stops.tolist(),
                                                           strict=True)), p)


# ---------------------------------------------------------------------------------------------
# points and edges


def _local_direction(xy: NDArray[np.float64], i_end: int, i_in: int) -> tuple[float, float]:
    """Unit direction of the TLS line through readings ``i_in .. i_end``, pointing to ``i_end``."""
    lo, hi = min(i_end, i_in), max(i_end, i_in)
    pts = xy[lo:hi + 1].tolist()
    n = len(pts)
    mx = sum(q[0] for q in pts) / n
    my = sum(q[1] for q in pts) / n
    cxx = sum((q[0] - mx) ** 2 for q in pts)
    cyy = sum((q[1] - my) ** 2 for q in pts)
    cxy = sum((q[0] - mx) * (q[1] - my) for q in pts)
    theta = 0.5 * math.atan2(2.0 * cxy, cxx - cyy)
    d = (math.cos(theta), math.sin(theta))
    out = (xy[i_end, 0] - xy[i_in, 0], xy[i_end, 1] - xy[i_in, 1])
    if d[0] * out[0] + d[1] * out[1] < 0:
        d = (-d[0], -d[1])
    return d


def _continues(xy: NDArray[np.float64], i_end: int, i_in: int, q: NDArray[np.float64],
               tol: float) -> bool:
    """Whether ``q`` continues the line through readings ``i_in .. i_end`` beyond ``xy[i_end]``."""
    d = _local_direction(xy, i_end, i_in)
    rx, ry = q[0] - xy[i_end, 0], q[1] - xy[i_end, 1]
    along = rx * d[0] + ry * d[1]
    across = abs(rx * d[1] - ry * d[0])
    return along > 0 and across <= tol


def _half_step(xy: NDArray[np.float64], i_end: int, i_in: int, bearing: float,
               edge: NDArray[np.float64]) -> NDArray[np.float64]:
    """Where the ray at ``bearing`` (half a beam beyond the end) meets the end's local line."""
    lo, hi = min(i_end, i_in), max(i_end, i_in)
    d = np.array(_local_direction(xy, i_end, i_in))
    u = (math.cos(bearing), math.sin(bearing))
    den = u[0] * d[1] - u[1] * d[0]
    if abs(den) < 1e-9:
        return edge
    s = -(u[0] * edge[1] - u[1] * edge[0]) / den
    if not 0.0 <= s <= 0.5 * float(np.linalg.norm(xy[hi] - xy[lo])) + 1e-12:
        return edge
    return edge + s * d


def _points_and_edges(scan: Scan, cl: _Clusters, p: ExtractionParams,
                      edge_meta: list[tuple[int, int, int]] | None = None
                      ) -> tuple[NDArray[np.float64], NDArray[np.int8]]:
    """Foreground points and edges from the cluster ends (§3). O(m) plus O(1) per candidate.

    When ``edge_meta`` is a list, one ``(feature_row, i_end, i_in)`` is appended per EDGE: its
    row in the returned arrays and the reading indices (into ``cl.xy``) of its end reading and of
    the innermost reading of its local line (what :mod:`mcsmatch.oriented` needs for the normal).
    """
    n_read = cl.last - cl.first + 1
    boundary_far = not p.skip_fov_boundary
    left_behind = ((cl.left == Beyond.BEHIND) | (cl.left == Beyond.FAR)
                   | (boundary_far & (cl.left == Beyond.BOUNDARY)))
    right_behind = ((cl.right == Beyond.BEHIND) | (cl.right == Beyond.FAR)
                    | (boundary_far & (cl.right == Beyond.BOUNDARY)))
    is_point = ((cl.extent <= p.point_max_extent) & (n_read >= p.point_min_readings)
                & (n_read <= p.point_max_readings) & left_behind & right_behind)
    is_large = (cl.extent >= p.edge_min_extent) & (n_read >= p.edge_min_readings) & ~is_point
    step = scan.angular_resolution
    m_end = p.edge_continuation_readings - 1
    out_xy: list[NDArray[np.float64]] = []
    out_kind: list[int] = []
    for c in np.flatnonzero(is_point | (is_large & (left_behind | right_behind))).tolist():
        i0, i1 = int(cl.first[c]), int(cl.last[c])
        if is_point[c]:
            pts = cl.xy[i0:i1 + 1]
            centre = pts.mean(axis=0)
            if p.point_center == "arc":
                dist = math.hypot(centre[0], centre[1])
                k = i1 - i0 + 1
                radius = 0.5 * (float(cl.extent[c]) + dist * step) if k > 1 else 0.5 * dist * step
                radius = min(radius, 0.5 * p.point_max_extent)
                if dist > 0:
                    centre = centre * (1.0 + 0.25 * math.pi * radius / dist)
            out_xy.append(centre)
            out_kind.append(PointKind.POINT)
            continue
        for side, behind, i_end, i_in, i_adj in ((cl.left, left_behind, i0, min(i0 + m_end, i1),
                                                  i0 - 1),
                                                 (cl.right, right_behind, i1, max(i1 - m_end, i0),
                                                  i1 + 1)):
            if not behind[c]:
                continue
            if (side[c] == Beyond.BEHIND and p.edge_continuation_tol > 0
                    and _continues(cl.xy, i_end, i_in, cl.xy[i_adj], p.edge_continuation_tol)):
                continue
            edge = cl.xy[i_end]
            if p.edge_position == "half_step" and step > 0:
                outward = -0.5 * step if i_end == i0 else 0.5 * step
                edge = _half_step(cl.xy, i_end, i_in, scan.angles[cl.v[i_end]] + outward, edge)
            if edge_meta is not None:
                edge_meta.append((len(out_xy), i_end, i_in))
            out_xy.append(edge)
            out_kind.append(PointKind.EDGE)
    if not out_xy:
        return np.zeros((0, 2)), np.zeros(0, dtype=np.int8)
    return np.array(out_xy, dtype=np.float64), np.array(out_kind, dtype=np.int8)


def extract_features(scan: Scan, params: ExtractionParams | None = None, *,
                     oriented: bool = False, oriented_params=None) -> FeatureSet:
    """Extract foreground points, foreground edges and lines from one scan (paper §3).

    Parameters
    ----------
    scan : Scan
        ``n`` beams; any mix of valid, no-return and unknown readings, ``n = 0`` included.
    params : ExtractionParams, optional
        Thresholds; the defaults when omitted.
    oriented : bool
        Also build the oriented features (corners, segments, edges with normals; issue 11,
        :mod:`mcsmatch.oriented`) into ``FeatureSet.oriented``. Off by default: the points and
        lines are the same either way, and the triad and MCS matchers do not use them.
    oriented_params : OrientedParams, optional
        Their thresholds (:class:`mcsmatch.oriented.OrientedParams`).

    Returns
    -------
    FeatureSet
        In the scan's sensor frame: points in scan order (POINT at the centre of a small
        foreground cluster, EDGE at the near end reading of an occluding large cluster), then
        lines with ``rho >= 0``. Empty (never an exception) for scans with too few valid readings.

    Raises
    ------
    ScanError
        When ``scan`` is not a :class:`Scan` or ``params`` not an :class:`ExtractionParams`.

    Notes
    -----
    Clustering as in :func:`cluster_scan`; a cluster that is fairly small (``point_*``) and has
    something behind it on both sides is a POINT; a reasonably large one (``edge_*``) gives an EDGE
    at each end that has something behind it and is not a grazing-wall continuation; lines are
    split-and-merge segments of each cluster (:func:`extract_lines`), merged across clusters when
    collinear and close. Cost O(n) numpy work plus O(1) Python work per cluster and per segment:
    about 0.5 ms for a 180-beam Intel scan and 0.7 ms for a 361-beam simulated one (median).

    Examples
    --------
    >>> wall = 3.0 / np.cos(np.linspace(-0.5, 0.5, 101))
    >>> extract_features(Scan.from_fov(wall, fov=1.0))
    FeatureSet(points=0, edges=0, lines=1)
    """
    if not isinstance(scan, Scan):
        raise ScanError(f"extract_features needs a Scan, got {type(scan).__name__}")
    p = _check_params(params)
    cl = _cluster(scan, p)
    if cl.first.size == 0:
        if oriented:
            from .features import OrientedFeatures

            return FeatureSet.empty().with_oriented(OrientedFeatures.empty())
        return FeatureSet.empty()
    edge_meta: list[tuple[int, int, int]] | None = [] if oriented else None
    pts, kinds = _points_and_edges(scan, cl, p, edge_meta)
    runs = [(a, b) for a, b in zip(cl.first.tolist(), cl.last.tolist(), strict=True)
            if b - a + 1 >= p.line_min_readings]
    lines, spans = _line_segments(cl.xy, runs, p) if runs else (_empty_lines(), [])
    logger.debug("scan %d: %d clusters, %d points/edges, %d lines", scan.index, cl.first.size,
                 pts.shape[0], lines.rho.size)
    fs = FeatureSet(points=pts, point_kinds=kinds, line_rho=lines.rho, line_alpha=lines.alpha,
                    line_endpoints=lines.endpoints, line_residual=lines.residual,
                    line_n_points=lines.n_points)
    if oriented:
        from .oriented import build_oriented

        fs = fs.with_oriented(build_oriented(scan, cl, fs, spans, edge_meta or [], p,
                                             oriented_params))
    return fs
