"""A rotation-invariant global signature per place, and a KD-tree shortlist over them.

A map of hundreds of places must not cost hundreds of full matches per query (issue 9 item 2).
Each place (a scan, or several) is summarised by a short vector that does not change when the
robot turns on the spot, and a :class:`SignatureIndex` (``scipy.spatial.cKDTree``) returns the
``k`` places whose signatures are nearest: only those are matched and scored.

The signature concatenates normalised histograms, each block square-rooted so that the
Euclidean distance between two signatures is (up to the block weights) the Hellinger distance
between their histograms:

1. **ranges** of the valid beams (how open the place is);
2. **pairwise distances between scan endpoints**, the endpoints resampled every ``spacing``
   metres along the scan so that the density of beams (near walls are over-sampled) does not
   dominate: the shape of the room, rotation invariant;
3. **pairwise distances between point features** (corners, edges, poles), the feature geometry
   the matchers use;
4. **pairwise angles between line features** (folded into ``[0, pi/2]``), weighted by the
   product of the lines' lengths: a corridor has many 0s, a room 0s and 90s;
5. the fraction of **no-return** beams (open space, doors, glass), one scalar.

Seed 001 (§III.B, step 1) names a bag-of-words pre-selection as the way to scale the candidate
list and checks all pairs instead because its database is small; ours are hundreds of places.

Complexity: a signature costs O(n + m^2) for n beams and m resampled endpoints (about 150); a
query O(log P) for P places (KD-tree), plus the filtering of excluded places.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ScanError
from .features import FeatureSet
from .geometry import Pose2D
from .scan import Scan

__all__ = ["SignatureParams", "scan_signature", "place_signature", "SignatureIndex"]


@dataclass(frozen=True, slots=True)
class SignatureParams:
    """Bins and weights of the global signature.

    Attributes
    ----------
    max_distance : float
        Ranges and pairwise distances above this (m) fall into the last bin: 20 m, the size of
        a large room or a corridor's visible stretch indoors (the papers' lasers see 30-80 m,
        but the structure that makes a place distinctive is nearer).
    n_range_bins, n_distance_bins, n_angle_bins : int
        Histogram sizes: 16, 24 and 9 (10 degrees each). Coarse enough that a viewpoint 1 m
        away fills the same bins, fine enough to tell a 2 m corridor from a 6 m room.
    spacing : float
        Arc-length spacing (m) of the resampled scan endpoints for the pairwise distances:
        0.25 m (a scan of 40 m of wall gives 160 points, 12,720 pairs).
    weights : tuple of 5 floats
        Weights of the blocks (ranges, endpoint distances, feature distances, line angles,
        no-return fraction). All 1: no block is favoured; chosen a priori, not fitted to a log.

    Bins are spaced by the square root of the distance (finer near the sensor, where the
    readings are denser and more accurate).
    """

    max_distance: float = 20.0
    n_range_bins: int = 16
    n_distance_bins: int = 24
    n_angle_bins: int = 9
    spacing: float = 0.25
    weights: tuple[float, float, float, float, float] = (1.0, 1.0, 1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_distance) and self.max_distance > 0):
            raise ValueError("SignatureParams.max_distance must be finite and positive")
        for name in ("n_range_bins", "n_distance_bins", "n_angle_bins"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"SignatureParams.{name} must be a positive int, got {v!r}")
        if not (math.isfinite(self.spacing) and self.spacing > 0):
            raise ValueError("SignatureParams.spacing must be finite and positive")
        w = tuple(float(x) for x in self.weights)
        if len(w) != 5 or not all(math.isfinite(x) and x >= 0 for x in w):
            raise ValueError("SignatureParams.weights must be 5 finite non-negative numbers")
        object.__setattr__(self, "weights", w)

    @property
    def size(self) -> int:
        """Length of a signature vector."""
        return self.n_range_bins + 2 * self.n_distance_bins + self.n_angle_bins + 1


def _sqrt_edges(n: int, top: float) -> NDArray[np.float64]:
    return (np.linspace(0.0, math.sqrt(top), n + 1)) ** 2


def _hist(values: NDArray[np.float64], edges: NDArray[np.float64],
          weights: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """Normalised, square-rooted histogram; values beyond the last edge go to the last bin."""
    n = edges.size - 1
    if values.size == 0:
        return np.zeros(n)
    v = np.minimum(values, edges[-1] * (1 - 1e-12))
    h, _ = np.histogram(v, bins=edges, weights=weights)
    total = h.sum()
    return np.sqrt(h / total) if total > 0 else np.zeros(n)


def _resample(points: NDArray[np.float64], spacing: float) -> NDArray[np.float64]:
    """Endpoints kept every ``spacing`` metres of path along the scan (in beam order)."""
    if points.shape[0] <= 2:
        return points
    step = np.hypot(*np.diff(points, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(np.minimum(step, 5.0 * spacing))])
    keep = np.unique(np.floor(s / spacing).astype(np.int64), return_index=True)[1]
    return points[keep]


def _pairwise(points: NDArray[np.float64]) -> NDArray[np.float64]:
    if points.shape[0] < 2:
        return np.empty(0)
    from scipy.spatial.distance import pdist

    return pdist(points)


def _signature(resampled: NDArray[np.float64], ranges: NDArray[np.float64], no_return: float,
               features: FeatureSet | None, params: SignatureParams) -> NDArray[np.float64]:
    w = params.weights
    dist_edges = _sqrt_edges(params.n_distance_bins, params.max_distance)
    blocks = [
        w[0] * _hist(ranges, _sqrt_edges(params.n_range_bins, params.max_distance)),
        w[1] * _hist(_pairwise(resampled), dist_edges),
    ]
    if features is not None and features.n_points >= 2:
        blocks.append(w[2] * _hist(_pairwise(features.points), dist_edges))
    else:
        blocks.append(np.zeros(params.n_distance_bins))
    angle_edges = np.linspace(0.0, math.pi / 2, params.n_angle_bins + 1)
    if features is not None and features.n_lines >= 2:
        alpha = features.line_alpha
        length = features.line_lengths
        i, j = np.triu_indices(alpha.size, 1)
        d = np.abs(np.mod(alpha[i] - alpha[j], math.pi))
        d = np.minimum(d, math.pi - d)
        blocks.append(w[3] * _hist(d, angle_edges, weights=length[i] * length[j]))
    else:
        blocks.append(np.zeros(params.n_angle_bins))
    blocks.append(np.array([w[4] * math.sqrt(no_return)]))
    return np.concatenate(blocks)


def scan_signature(scan: Scan, features: FeatureSet | None = None,
                   params: SignatureParams | None = None) -> NDArray[np.float64]:
    """The global signature of one scan.

    Parameters
    ----------
    scan : Scan
    features : FeatureSet, optional
        The scan's features (extracted with default parameters when omitted).
    params : SignatureParams, optional

    Returns
    -------
    ndarray, shape (params.size,)
        Non-negative; invariant to a rotation of the sensor on the spot (for a 360° scan
        exactly; for a 180° scan up to what the turn brings into view).

    Examples
    --------
    >>> import math
    >>> s = Scan.from_fov([2.0] * 181, fov=math.pi)
    >>> sig = scan_signature(s, FeatureSet.empty())
    >>> sig.shape, bool(sig.min() >= 0)
    ((74,), True)
    """
    params = params or SignatureParams()
    if not isinstance(scan, Scan):
        raise TypeError(f"scan_signature needs a Scan, got {type(scan).__name__}")
    if features is None:
        from .extraction import extract_features

        features = extract_features(scan)
    no_return = float(np.mean(scan.no_return_mask)) if scan.n_beams else 0.0
    return _signature(_resample(scan.points(), params.spacing), scan.ranges[scan.valid_mask],
                      no_return, features, params)


def place_signature(views: Sequence[tuple[Scan, Pose2D]], features: FeatureSet | None = None,
                    params: SignatureParams | None = None) -> NDArray[np.float64]:
    """The signature of a place made of several scans (a 360° local submap).

    ``views`` are the member scans with their poses ``T_place_view``; their endpoints are fused
    in the place frame (each view resampled on its own, then concatenated) and ``features`` are
    the place's fused features (the first view's are extracted when omitted). A single view at
    the identity gives :func:`scan_signature`.
    """
    params = params or SignatureParams()
    if len(views) == 0:
        raise ScanError("place_signature needs at least one view")
    if len(views) == 1 and Pose2D.from_xytheta(views[0][1].as_xytheta()) == Pose2D.identity():
        return scan_signature(views[0][0], features, params)
    pts, ranges, nr, nb = [], [], 0, 0
    for scan, T in views:
        pts.append(_resample(T.apply(scan.points()), params.spacing) if scan.valid_mask.any()
                   else np.empty((0, 2)))
        ranges.append(scan.ranges[scan.valid_mask])
        nr += int(scan.no_return_mask.sum())
        nb += scan.n_beams
    if features is None:
        from .extraction import extract_features

        features = extract_features(views[0][0]).transformed(views[0][1])
    return _signature(np.vstack(pts), np.concatenate(ranges), nr / max(nb, 1), features, params)


class SignatureIndex:
    """A KD-tree over place signatures: the ``k`` nearest places of a query signature.

    Parameters
    ----------
    signatures : array_like, shape (P, D)
        One signature per place (rows of :func:`scan_signature` / :func:`place_signature`).

    Examples
    --------
    >>> idx = SignatureIndex([[0.0, 0.0], [1.0, 0.0], [5.0, 5.0]])
    >>> i, d = idx.query([0.9, 0.1], k=2)
    >>> i.tolist(), d.round(3).tolist()
    ([1, 0], [0.141, 0.906])
    >>> idx.query([0.9, 0.1], k=2, allowed=[False, False, True])[0].tolist()
    [2]

    Notes
    -----
    Build O(P log P); a query O(k log P) while few places are excluded. When ``allowed``
    excludes places, the tree is asked for more neighbours until ``k`` allowed ones are found
    (worst case: all P).
    """

    def __init__(self, signatures: ArrayLike) -> None:
        from scipy.spatial import cKDTree

        sig = np.asarray(signatures, dtype=np.float64)
        if sig.ndim != 2 or not np.all(np.isfinite(sig)):
            raise ScanError(f"SignatureIndex needs a finite (P, D) array, got shape {sig.shape}")
        self.signatures = sig
        self._tree = cKDTree(sig) if sig.shape[0] else None

    def __len__(self) -> int:
        return int(self.signatures.shape[0])

    def query(self, signature: ArrayLike, k: int, *,
              allowed: ArrayLike | None = None) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """The up-to-``k`` nearest places, nearest first.

        Parameters
        ----------
        signature : array_like, shape (D,)
        k : int
            Shortlist length (>= 1). Fewer are returned when fewer places are allowed.
        allowed : array_like of bool, shape (P,), optional
            Places that may be returned (e.g. those at least 10 m of travel before the query).

        Returns
        -------
        (indices, distances) : ndarray of int64, ndarray of float64, shape (<= k,)
        """
        if not isinstance(k, (int, np.integer)) or k < 1:
            raise ValueError(f"k must be a positive integer, got {k!r}")
        q = np.asarray(signature, dtype=np.float64).reshape(-1)
        P = len(self)
        if P and q.size != self.signatures.shape[1]:
            raise ScanError(f"signature has {q.size} entries, the index {self.signatures.shape[1]}")
        mask = None if allowed is None else np.asarray(allowed, dtype=bool).reshape(-1)
        if mask is not None and mask.size != P:
            raise ScanError(f"allowed has {mask.size} entries for {P} places")
        n_allowed = P if mask is None else int(mask.sum())
        want = min(int(k), n_allowed)
        if want == 0 or self._tree is None:
            return np.empty(0, dtype=np.int64), np.empty(0)
        ask = want if mask is None else min(P, 2 * want + 8)
        while True:
            d, i = self._tree.query(q, k=ask)
            d, i = np.atleast_1d(d), np.atleast_1d(i)
            if mask is not None:
                keep = mask[i]
                d, i = d[keep], i[keep]
            if i.size >= want or ask >= P:
                return i[:want].astype(np.int64), d[:want]
            ask = min(P, 4 * ask)
