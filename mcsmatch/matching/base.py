"""What every matcher shares: the result type, nearest-neighbour verification and acceptance.

A matcher is built with its parameters and called with data (``matcher.match(ref, query)``); both
the triad matcher (§4) and the MCS matcher (§5) end the same way, implemented here once:

1. a candidate pose ``T_ref_query`` (from three triad mappings, or from a clique);
2. **verification** (§4 "relative pose calculation", step 4): the query features are mapped into
   the ref frame and paired one-to-one with ref features closer than ``d_max`` (the paper pairs
   each with its nearest neighbour; the assignment keeps one map feature from counting twice);
   the pose is then refitted by least squares to all verified pairs and verification repeated;
3. **acceptance** (§4 step 5): at least ``min_matches`` verified features and, when a predicted
   pose is given (odometry), the pose within the gate (0.4 m and 0.1 rad by default, §6).

"No match" is a normal :class:`MatchResult` that tests false; exceptions are for bad input.
"""

from __future__ import annotations

import functools
import math
import numbers
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from .._deadline import expired, note_timeout, now
from ..features import FeatureSet
from ..geometry import Pose2D, as_pose, wrap_angle
from ..pose import fit_pose, pose_error
from ..scan import Scan
from .protocol import Ambiguity, Candidates, Hypothesis
from .significance import chance_model, number_of_false_alarms

__all__ = ["AcceptanceParams", "MatchResult", "BaseMatcher", "verify_pose", "as_features",
           "position_constraint", "Candidates", "Hypothesis", "Ambiguity"]


@dataclass(frozen=True, slots=True)
class AcceptanceParams:
    """Verification and acceptance rules shared by every matcher (§4 step 4-5, §6).

    Attributes
    ----------
    d_max : float
        Nearest-neighbour verification distance (m). The paper names ``D_max`` without a value;
        0.3 m is about ten times the simulated range noise and below the railing pole spacing.
    min_matches : int
        ``N`` of §4: a place is recognised with at least this many verified features (N >= 3).
    gate_distance, gate_angle : float
        The odometry gate of §6 (0.4 m, 0.1 rad): applied only when a predicted pose is given.
    line_angle_tolerance : float
        Verification of a line pair: normals within this angle (rad) ...
    refine_iterations : int
        Refit-and-verify rounds after the first verification (the paper does none; one or two
        make the pose use every verified pair, as the issue's least-squares step asks).
    max_nfa : float or None
        An acceptance rule beyond the paper (issue 10.4): the match must not be one that
        unrelated scans give by chance. Its number of false alarms (NFA: the expected number of
        chance matches at least as good, from the two scans' feature densities, ``d_max`` and
        the poses the search could choose from, all of them or only those inside the odometry
        gate when a prediction is given; :mod:`mcsmatch.matching.significance`) must be at most
        this. Default 1.0, the a-contrario convention (Desolneux, Moisan and Morel; ORSA): at
        most one chance match this good expected per scan pair. The bound is conservative:
        measured with ``experiments/chance_matches.py``, no unrelated random scene pair of
        20-200 points came within a factor 10 of it (smallest NFA 22 for MCS, 69 for triad over
        200 pairs), while on six CARMEN logs without a gate the MCS matcher keeps 91-99 % of its
        true consecutive-scan matches and still accepts 2-12 % of the scan pairs more than 15 m
        apart (``experiments/chance_on_logs.py``; the weak case, line-rich Seattle, in
        :mod:`~mcsmatch.matching.significance`). ``None`` turns it off (the paper's rule:
        ``N`` alone). Why: with the paper's N = 3, 86 of 100 unrelated random scene pairs were
        accepted; in a dense cloud one random pose verifies most features, and a fixed N cannot
        adapt to the density.
    min_score : float or None
        Beyond the paper (issue 9): when both raw scans are available (``Scan`` inputs, or
        ``ref_scan=``/``query_scan=``), the verified hypotheses are scored with the sensor model
        (:func:`mcsmatch.scoring.score_alignments`), the best-scoring one is kept, and a match
        whose score is below this is rejected. Default None: scores are reported, not required
        (the default is to come from precision-recall curves over the simulator and the logs).
        Ignored when no scans are given.
    min_constraint : float
        An option beyond the paper (default 0: off). The verified features must pin the
        position down in every direction at least as well as this many points would: the
        smallest eigenvalue of ``sum(I)`` over point pairs plus ``sum(n n^T)`` over line pairs
        (ref normals); K points give K. It only bites when lines are matched, since parallel
        walls say nothing about the position along them and a corridor has many. Measured on
        600 Intel scan pairs within 1 m without any gate (MCS): 0 -> 86 % of same-heading
        pairs correct, 4.5 % wrong; 2 -> 78 % / 2.9 %; 3 -> 67 % / 1.0 %. With the odometry
        gate, which removes most false matches anyway, the default keeps the recall.
    """

    d_max: float = 0.3
    min_matches: int = 3
    gate_distance: float = 0.4
    gate_angle: float = 0.1
    line_angle_tolerance: float = math.radians(5.0)
    refine_iterations: int = 2
    min_constraint: float = 0.0
    max_nfa: float | None = 1.0
    min_score: float | None = None

    def __post_init__(self) -> None:
        for name in ("d_max", "gate_distance", "gate_angle", "line_angle_tolerance",
                     "min_constraint"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"AcceptanceParams.{name} must be finite")
        n = self.min_matches
        if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 3:
            raise ValueError("min_matches (N) must be a whole number of features, at least 3 (a "
                             f"pose needs three features), got {n!r}")
        object.__setattr__(self, "min_matches", int(n))
        if not self.d_max > 0:
            raise ValueError("d_max must be positive")
        if not (self.gate_distance > 0 and self.gate_angle > 0):
            raise ValueError("the odometry gate must be positive")
        if not self.min_constraint >= 0:
            raise ValueError("min_constraint must be >= 0")
        if not self.line_angle_tolerance > 0:
            raise ValueError("line_angle_tolerance must be positive")
        if self.min_score is not None and not (isinstance(self.min_score, numbers.Real)
                                               and math.isfinite(self.min_score)):
            raise ValueError(f"min_score must be a finite number or None, got {self.min_score!r}")
        m = self.max_nfa
        if m is not None and (isinstance(m, bool) or not isinstance(m, numbers.Real)
                              or not (m > 0.0 and math.isfinite(m))):
            raise ValueError(f"max_nfa must be a finite number > 0 or None, got {m!r}")
        k = self.refine_iterations
        if isinstance(k, bool) or not isinstance(k, numbers.Integral) or k < 0:
            raise ValueError(f"refine_iterations must be a whole number >= 0, got {k!r}")
        object.__setattr__(self, "refine_iterations", int(k))


@dataclass(frozen=True, eq=False)
class MatchResult:
    """The outcome of matching a query scan against a ref scan (a place).

    Attributes
    ----------
    matcher : str
        Registry name of the matcher that produced it.
    accepted : bool
        Whether the acceptance rules passed; ``bool(result)`` is this.
    correspondences : ndarray, shape (K, 2)
        Verified ``[ref_index, query_index]`` pairs (combined feature indices: points, then lines).
    T_ref_query : Pose2D or None
        Pose of the query scan in the ref frame (refitted to all verified pairs); ``None`` when
        no candidate pose was found.
    n_matched : int
        ``K``, the number of verified features (Figure 12's x axis).
    optimal : bool
        Whether the search behind the candidate is proven optimal (exhaustive triads: True; the
        clique solver at its time limit: False).
    timings : dict
        Seconds per stage (e.g. ``{"triads": ..., "votes": ..., "pose": ..., "verify": ...}``)
        and ``"total"`` (what :attr:`match_ms` reports). A ``"warmup"`` entry, present only on
        the first match of a matcher class in a process, is the one-time cost of lazy imports
        and first calls (:meth:`BaseMatcher.warm_up`); it is *not* part of ``"total"``.
    reason : str
        Why it was accepted or rejected, in a few words.
    rms : float
        RMS residual (m) of the verified pairs under the pose (NaN without a pose).
    gate : tuple or None
        ``(distance, angle)`` discrepancy to the predicted pose, when one was given.
    ambiguous : bool or None
        MCS only, when asked: whether another, different solution of the same size exists
        (``ambiguity.ambiguous``).
    info : Mapping
        Read-only diagnostics: the matcher's own statistics (``Candidates.stats``: vote counts,
        clique size, solver statistics...) and ``position_constraint``. Informative only.
    ambiguity : Ambiguity or None
        The full ambiguity report, when the matcher was asked for one.
    n_hypotheses : int
        How many candidate poses were verified.
    nfa : float
        Number of false alarms of the verified count: how many matches this good two unrelated
        scans would give by chance (:mod:`mcsmatch.matching.significance`); NaN when not
        computed (no pose, fewer than 3 verified features, or ``max_nfa=None``).
    score : AlignmentScore or None
        The sensor-model score of the chosen pose (:mod:`mcsmatch.scoring`) when both raw scans
        were available; None otherwise.
    alternatives : tuple of (Pose2D, int, float)
        The other verified hypotheses that were scored with it (``scorer`` or raw scans):
        ``(T_ref_query, verified features, score)`` each, in the search's order; empty when
        only one was scored. What the query could also be in this ref (issue 9: an
        alternative implying a pose elsewhere is a rival in the distinctiveness rule).
    chance : bool
        Whether ``nfa > max_nfa``: the verified count is what chance gives, so the match is not
        accepted whatever ``N`` says (independent of ``N``, so an ``N`` sweep can use it).
    """

    matcher: str
    accepted: bool
    correspondences: NDArray[np.int64]
    T_ref_query: Pose2D | None
    n_matched: int
    optimal: bool
    timings: dict[str, float]
    reason: str = ""
    rms: float = float("nan")
    gate: tuple[float, float] | None = None
    ambiguous: bool | None = None
    info: Mapping[str, Any] = field(default_factory=dict)
    ambiguity: Ambiguity | None = None
    n_hypotheses: int = 0
    nfa: float = float("nan")
    chance: bool = False
    score: Any = None
    alternatives: tuple[tuple[Pose2D, int, float], ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "info", MappingProxyType(dict(self.info)))
        object.__setattr__(self, "alternatives", tuple(self.alternatives))
        if self.ambiguity is not None and self.ambiguous is None:
            object.__setattr__(self, "ambiguous", bool(self.ambiguity.ambiguous))

    def __bool__(self) -> bool:
        return self.accepted

    @property
    def match_ms(self) -> float:
        """Total matching time in milliseconds."""
        return 1000.0 * self.timings.get("total", float("nan"))

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary (``x``, ``y``, ``theta`` of the query in the ref frame...)."""
        T = self.T_ref_query
        return {
            "matcher": self.matcher,
            "accepted": bool(self.accepted),
            "n_matched": int(self.n_matched),
            "x": None if T is None else T.x,
            "y": None if T is None else T.y,
            "theta": None if T is None else T.theta,
            "optimal": bool(self.optimal),
            "ambiguous": self.ambiguous,
            "rms": None if not math.isfinite(self.rms) else self.rms,
            "nfa": None if math.isnan(self.nfa) else self.nfa,
            "chance": bool(self.chance),
            "score": None if self.score is None else self.score.to_dict(),
            "reason": self.reason,
            "match_ms": self.match_ms,
            "timings_ms": {k: 1000.0 * v for k, v in self.timings.items()},
            "ambiguity": None if self.ambiguity is None else self.ambiguity.to_dict(),
            "correspondences": self.correspondences.tolist(),
        }

    def __repr__(self) -> str:
        return (f"MatchResult({self.matcher}, accepted={self.accepted}, "
                f"n_matched={self.n_matched}, "
                f"T_ref_query={self.T_ref_query}, reason={self.reason!r}, "
                f"{self.match_ms:.2f} ms)")


def as_features(data: FeatureSet | Scan) -> FeatureSet:
    """Accept a FeatureSet as is, or extract features (default parameters) from a Scan."""
    if isinstance(data, FeatureSet):
        return data
    if isinstance(data, Scan):
        from ..extraction import extract_features

        return extract_features(data)
    raise TypeError(f"expected a FeatureSet or a Scan, got {type(data).__name__}")


@functools.lru_cache(maxsize=1)
def _lsap():
    """``scipy.optimize.linear_sum_assignment``, imported on first use (scipy.optimize is slow
    to import) and then looked up once, not at every verification."""
    from scipy.optimize import linear_sum_assignment

    return linear_sum_assignment


def _verify_once(ref: FeatureSet, query: FeatureSet, T: Pose2D,
                 params: AcceptanceParams) -> NDArray[np.int64]:
    """One-to-one nearest-neighbour pairs under ``T`` (points: d_max; lines: angle and offset)."""
    linear_sum_assignment = _lsap()
    pairs = []
    if ref.n_points and query.n_points:
        q = T.apply(query.points)
        if ref.n_points * query.n_points > _ASSIGNMENT_CELLS:
            pairs.append(_greedy_point_pairs(ref.points, q, params.d_max))
        else:
            d = np.hypot(ref.points[:, None, 0] - q[None, :, 0],
                         ref.points[:, None, 1] - q[None, :, 1])
            cost = np.where(d < params.d_max, d, 1e6)
            rows, cols = linear_sum_assignment(cost)
            ok = cost[rows, cols] < params.d_max
            pairs.append(np.column_stack([rows[ok], cols[ok]]))
    if ref.n_lines and query.n_lines:
        rho_q, alpha_q, ends_q = query.lines_in(T)
        dalpha = np.abs(wrap_angle(ref.line_alpha[:, None] - alpha_q[None, :]))
        drho = np.abs(ref.line_rho[:, None] - rho_q[None, :])
        overlap = _segment_overlap(ref.line_endpoints, ends_q)
        good = (dalpha < params.line_angle_tolerance) & (drho < params.d_max) & overlap
        cost = np.where(good, drho + dalpha, 1e6)
        rows, cols = linear_sum_assignment(cost)
        ok = good[rows, cols]
        pairs.append(np.column_stack([rows[ok] + ref.n_points, cols[ok] + query.n_points]))
    if not pairs:
        return np.empty((0, 2), dtype=np.int64)
    if len(pairs) == 1:
        return pairs[0].astype(np.int64, copy=False)
    return np.vstack(pairs).astype(np.int64)


# above this many (ref point, query point) cells the one-to-one assignment is greedy (O(K log K)
# over the K pairs within d_max) instead of optimal (O(n^3)): 300 x 300 points, far beyond a
# laser scan's features, where the assignment took over a second on a 1,000-point cloud
_ASSIGNMENT_CELLS = 90_000


def _greedy_point_pairs(ref_xy: NDArray, query_xy: NDArray, d_max: float) -> NDArray[np.int64]:
    """One-to-one point pairs within ``d_max``, closest first (large problems only)."""
    from scipy.spatial import cKDTree

    sm = cKDTree(ref_xy).sparse_distance_matrix(cKDTree(query_xy), d_max,
                                                output_type="ndarray")
    sm = sm[sm["v"] < d_max]
    order = np.argsort(sm["v"], kind="stable")
    used_r = np.zeros(ref_xy.shape[0], bool)
    used_q = np.zeros(query_xy.shape[0], bool)
    out = []
    for i, j in zip(sm["i"][order].tolist(), sm["j"][order].tolist()):
        if not used_r[i] and not used_q[j]:
            used_r[i] = used_q[j] = True
            out.append((i, j))
    arr = np.array(out, dtype=np.int64).reshape(-1, 2)
    return arr[np.argsort(arr[:, 0], kind="stable")]


def _segment_overlap(a: NDArray, b: NDArray, *, margin: float = 0.5) -> NDArray[np.bool_]:
    """``(La, Lb)`` bool: whether segments of ``b`` projected on each line of ``a`` overlap it."""
    da = a[:, 1] - a[:, 0]
    la = np.linalg.norm(da, axis=1)
    u = da / np.maximum(la, 1e-12)[:, None]
    # projections of b's end points on a's direction, relative to a's first end point
    rel0 = b[None, :, 0, :] - a[:, None, 0, :]
    rel1 = b[None, :, 1, :] - a[:, None, 0, :]
    s0 = np.einsum("ijk,ik->ij", rel0, u)
    s1 = np.einsum("ijk,ik->ij", rel1, u)
    lo, hi = np.minimum(s0, s1), np.maximum(s0, s1)
    return (hi >= -margin) & (lo <= la[:, None] + margin)


def position_constraint(ref: FeatureSet, correspondences: NDArray[np.int64]) -> float:
    """How well correspondences fix the position: smallest eigenvalue of the 2x2 information.

    Each point pair adds the identity, each line pair ``n n^T`` (its ref normal): ``K`` points
    give ``K``; any number of parallel lines give 0 along them. O(K).
    """
    corr = np.asarray(correspondences, dtype=np.int64).reshape(-1, 2)
    is_line = corr[:, 0] >= ref.n_points
    n_lines = int(np.count_nonzero(is_line))
    if n_lines == 0:       # K points: K times the identity, whose eigenvalues are exactly K
        return float(corr.shape[0])
    info = np.eye(2) * float(corr.shape[0] - n_lines)
    n = ref.line_normals[corr[is_line, 0] - ref.n_points]
    info = info + n.T @ n
    return float(np.linalg.eigvalsh(info)[0])


def verify_pose(ref: FeatureSet, query: FeatureSet, T_candidate: Pose2D,
                params: AcceptanceParams, *, fitted_to: NDArray[np.int64] | None = None
                ) -> tuple[Pose2D, NDArray[np.int64], float]:
    """Verify a candidate pose and refit it to every verified pair (§4 steps 3-4, §6 of the issue).

    fitted_to : ndarray, shape (K, 2), optional
        Correspondences ``T_candidate`` is exactly ``fit_pose(ref, query, fitted_to)`` of. When
        the first verification pairs exactly these, the refit would reproduce ``T_candidate``
        and the same pairs, so it is skipped (same result, one fit and one assignment fewer).

    Returns
    -------
    (T_ref_query, correspondences, rms)
        The refitted pose, the verified ``(K, 2)`` pairs and their RMS misfit (m). When a refit is
        impossible the candidate pose is kept.

    Notes
    -----
    Point pairs are chosen one-to-one by minimum total distance (``linear_sum_assignment``) among
    pairs closer than ``d_max``; the paper's plain nearest neighbour may pair two query features
    with one map feature, which would count one feature twice. O(P_ref · P_query) per round.
    """
    T = as_pose(T_candidate, "T_candidate")
    corr = _verify_once(ref, query, T, params)
    # T (still the candidate) is fit_pose of exactly these pairs: a refit would change nothing
    settled = fitted_to is not None and np.array_equal(corr, fitted_to)
    for _ in range(0 if settled else params.refine_iterations):
        if corr.shape[0] < 2:
            break
        T_new = fit_pose(ref, query, corr)
        if T_new is None:
            break
        corr_new = _verify_once(ref, query, T_new, params)
        if corr_new.shape[0] < corr.shape[0]:
            break
        settled = np.array_equal(corr_new, corr)  # refitting the same pairs changes nothing
        T, corr = T_new, corr_new
        if settled:
            break
    rms = float("nan")
    if corr.shape[0]:
        from ..pose import alignment_residuals

        rms = float(np.sqrt(np.mean(alignment_residuals(ref, query, corr, T) ** 2)))
    return T, corr, rms


# classes whose one-time costs (lazy imports, first calls) this process has already paid
_WARM: set[type] = set()


def _warm_up_features() -> FeatureSet:
    """A small fixed scene with points and lines (warm-up only: exercises every code path)."""
    pts = np.array([[0.0, 0.0], [3.1, 0.4], [0.7, 4.2], [5.3, 2.9], [-2.4, 3.3], [1.9, -2.8],
                    [-3.6, -1.5], [4.4, -3.9]])
    return FeatureSet.from_arrays(points=pts, line_rho=np.array([2.0, 3.5, 6.0]),
                                  line_alpha=np.array([0.3, 1.9, -2.2]))


class BaseMatcher(ABC):
    """Base class of the matchers: parameters at construction, data at call.

    A subclass implements :meth:`candidates` (its own search) and registers itself with
    ``@register_matcher("name")``; :meth:`match` adds what every matcher shares: feature
    extraction for :class:`~mcsmatch.scan.Scan` inputs, verification of each hypothesis
    (:func:`verify_pose`), and acceptance (``N``, ``min_constraint``, the odometry gate). It
    satisfies the :class:`~mcsmatch.matching.protocol.Matcher` protocol.

    Override, when needed:

    * :meth:`_usable` / :meth:`_verification_features`: which features the matcher can use and
      verification may pair (the triad matcher: points only, as in §4);
    * :attr:`time_limit`: seconds for the search and verification (``None``: no limit);
    * :meth:`_warm_up`: the one-time first-call costs to pay outside timed matches.

    Parameters
    ----------
    acceptance : AcceptanceParams, optional
    """

    name: ClassVar[str] = "base"

    def __init__(self, acceptance: AcceptanceParams | None = None) -> None:
        if acceptance is not None and not isinstance(acceptance, AcceptanceParams):
            raise TypeError("acceptance must be an AcceptanceParams, got "
                            f"{type(acceptance).__name__}")
        self.acceptance = acceptance or AcceptanceParams()

    @property
    def time_limit(self) -> float | None:
        """Seconds a match may take after feature extraction (``None``: unbounded)."""
        return None

    # --- the search, to implement --------------------------------------------------------
    @abstractmethod
    def candidates(self, ref: FeatureSet, query: FeatureSet, *,
                   deadline: float | None = None) -> Candidates:
        """Candidate poses of ``query`` in ``ref``'s frame, best first.

        Parameters
        ----------
        ref, query : FeatureSet
            At least three usable features each (:meth:`match` checks it first).
        deadline : float, optional
            An instant of :func:`~mcsmatch._deadline.now` by which the search should return its
            best so far (marking the result not optimal).
        """

    # --- shared ----------------------------------------------------------------------------
    def warm_up(self) -> float:
        """Pay the one-time costs of this matcher class in this process (imports, first calls).

        :meth:`match` calls it before starting its clock, so that the first match of a process
        reports its matching time, not the import of ``scipy.optimize`` (about 70-270 ms
        measured here). Returns the seconds spent: 0.0 when already warm.
        """
        cls = type(self)
        if cls in _WARM:
            return 0.0
        _WARM.add(cls)
        t0 = time.perf_counter()
        import scipy.optimize  # noqa: F401  (verification's assignment)

        from .. import extraction  # noqa: F401  (Scan inputs)

        try:
            self._warm_up()
        except Exception as exc:  # best effort: a real failure shows in the real call
            import logging

            logging.getLogger(__name__).debug("warm-up of %s failed: %s", cls.__name__, exc)
        return time.perf_counter() - t0

    def _warm_up(self) -> None:
        """Run the search and one verification on a tiny fixed scene (lazy imports, caches)."""
        fs = _warm_up_features()
        cand = self.candidates(fs, fs, deadline=now() + 1.0)
        for h in cand.hypotheses[:1]:
            verify_pose(self._verification_features(fs), self._verification_features(fs),
                        h.T_ref_query, self.acceptance)

    def match(self, ref: FeatureSet | Scan, query: FeatureSet | Scan, *,
              predicted: Pose2D | Any = None, ref_scan: Scan | None = None,
              query_scan: Scan | None = None,
              scorer: Callable[[list[Pose2D]], Sequence[Any]] | None = None) -> MatchResult:
        """Match ``query`` against ``ref``.

        Parameters
        ----------
        ref, query : FeatureSet or Scan
            Features (or scans, whose features are extracted with default parameters).
        ref_scan, query_scan : Scan, optional
            The raw scans behind FeatureSet inputs. When both raw scans are known, every
            verified hypothesis with at least ``N`` features is scored with the sensor model and
            the best-scoring one is kept (else the one with the most verified features); the
            result carries its ``score``.
        scorer : callable, optional
            ``scorer(poses) -> scores``: the sensor-model scores
            (:class:`~mcsmatch.scoring.AlignmentScore`, or None where a pose cannot be scored)
            of candidate poses of the query in the ref frame, for a ref that is more than one
            scan (a place's views: :func:`mcsmatch.scoring.score_views`). It replaces the
            scoring of ``ref_scan``/``query_scan``: every verified hypothesis with at least
            ``N`` features is scored with it and the best-scoring one kept (seed 001 §III.B-E:
            the best-scoring transform of each pair). One call per match.
        predicted : Pose2D or (x, y, theta), optional
            Predicted pose of the query in the ref frame (e.g. from odometry). When given, the
            odometry gate applies (:func:`mcsmatch.pose.pose_error` within ``gate_distance``
            and ``gate_angle``).

        Returns
        -------
        MatchResult
            Falsy when not accepted; never raises for too few features.

        Raises
        ------
        TypeError
            If ``ref``/``query`` are not FeatureSet or Scan, or ``predicted`` is not a pose.
        """
        if predicted is not None:
            predicted = as_pose(predicted, "predicted")
        ref_scan = ref if isinstance(ref, Scan) else ref_scan
        query_scan = query if isinstance(query, Scan) else query_scan
        for what, sc in (("ref_scan", ref_scan), ("query_scan", query_scan)):
            if sc is not None and not isinstance(sc, Scan):
                raise TypeError(f"{what} must be a Scan, got {type(sc).__name__}")
        warm = self.warm_up()
        t0 = time.perf_counter()
        ref_f, query_f = as_features(ref), as_features(query)
        if min(self._usable(ref_f), self._usable(query_f)) < 3:
            timings = {"total": time.perf_counter() - t0}
            if warm:
                timings["warmup"] = warm
            return MatchResult(self.name, False, np.empty((0, 2), dtype=np.int64), None, 0,
                               True, timings, reason="fewer than 3 usable features")
        limit = self.time_limit
        deadline = None if limit is None else now() + limit
        cand = self.candidates(ref_f, query_f, deadline=deadline)
        if not isinstance(cand, Candidates):
            raise TypeError(f"{type(self).__name__}.candidates must return Candidates, got "
                            f"{type(cand).__name__}")
        timings = dict(cand.timings)
        ref_v, query_v = self._verification_features(ref_f), self._verification_features(query_f)
        t1 = time.perf_counter()
        best: tuple[Pose2D, NDArray[np.int64], float] | None = None
        verified = []
        skipped = 0
        for h in cand.hypotheses:
            if verified and expired(deadline):  # the hard stop: the first is always verified
                skipped = len(cand.hypotheses) - len(verified)
                break
            T, corr, rms = verify_pose(ref_v, query_v, h.T_ref_query, self.acceptance,
                                       fitted_to=h.correspondences if h.fitted else None)
            verified.append((T, corr, rms))
            if best is None or corr.shape[0] > best[1].shape[0]:
                best = (T, corr, rms)
        timings["verify"] = time.perf_counter() - t1
        score = None
        alternatives: tuple = ()
        if verified and (scorer is not None or (ref_scan is not None and query_scan is not None)):
            ts = time.perf_counter()
            if scorer is None:
                from ..scoring import score_alignments  # deferred: only when raw scans are given

                def scorer(poses: list[Pose2D]) -> Sequence[Any]:
                    return score_alignments(ref_scan, query_scan, poses)

            best, score, alternatives = self._best_scored(scorer, verified, best)
            timings["score"] = time.perf_counter() - ts
        fields = self._decide(ref_v, query_v, best, predicted)
        if score is not None and fields["accepted"] and self.acceptance.min_score is not None \
                and not score.score >= self.acceptance.min_score:
            fields["accepted"] = False
            fields["reason"] = (f"sensor-model score {score.score:.3f} < min_score "
                                f"{self.acceptance.min_score:g}")
        timings["total"] = time.perf_counter() - t0
        if warm:
            timings["warmup"] = warm
        info = dict(cand.stats)
        optimal = cand.optimal
        if skipped:
            note_timeout(info, f"{skipped} hypotheses not verified")
            optimal = False
        if "position_constraint" in fields:
            info["position_constraint"] = fields.pop("position_constraint")
        return MatchResult(self.name, optimal=optimal, timings=timings, info=info,
                           ambiguity=cand.ambiguity, n_hypotheses=len(cand.hypotheses),
                           score=score, alternatives=alternatives, **fields)

    def _best_scored(self, scorer: Callable[[list[Pose2D]], Sequence[Any]], verified: list,
                     best):
        """The verified hypothesis with the best sensor-model score (``scorer``) among those
        with at least ``N`` features (the most-features one when none has), and its score (None
        when none could be scored), and the others as ``(pose, verified features, score)``
        (:attr:`MatchResult.alternatives`). Ties go to more verified features, then to the
        earlier hypothesis (the search's order). O(hypotheses x scorer cost)."""
        n_min = self.acceptance.min_matches
        eligible = [v for v in verified if v[1].shape[0] >= n_min] or [best]
        scores = list(scorer([v[0] for v in eligible]))
        if len(scores) != len(eligible):
            raise ValueError(f"the scorer returned {len(scores)} scores for "
                             f"{len(eligible)} poses")
        value = [-math.inf if s is None or not math.isfinite(s.score) else s.score
                 for s in scores]
        k = max(range(len(eligible)), key=lambda i: (value[i], eligible[i][1].shape[0], -i))
        others = tuple((eligible[i][0], int(eligible[i][1].shape[0]), float(value[i]))
                       for i in range(len(eligible)) if i != k)
        return eligible[k], scores[k], others

    # --- to override ---------------------------------------------------------------------
    def _usable(self, features: FeatureSet) -> int:
        """Number of features this matcher can use (the triad matcher: points only)."""
        return features.n_features

    def _verification_features(self, features: FeatureSet) -> FeatureSet:
        """The features verification may pair (the triad matcher: points only, as in §4)."""
        return features

    # --- acceptance (§4 step 5, §6) --------------------------------------------------------
    def _chance_test(self, ref: FeatureSet, query: FeatureSet, corr: NDArray[np.int64],
                     predicted: Pose2D | None) -> tuple[float, bool]:
        """``(nfa, chance)`` of verified pairs ``corr`` (``ref``/``query``: the features
        verification paired); ``(nan, False)`` below 3 pairs or with ``max_nfa=None``. For
        matchers that write their own ``match``: call it to keep the chance test."""
        p = self.acceptance
        corr = np.asarray(corr).reshape(-1, 2)
        n = int(corr.shape[0])
        if n < 3 or p.max_nfa is None:
            return float("nan"), False
        model = chance_model(ref, query, p.d_max, p.line_angle_tolerance)
        n_lines = int(np.count_nonzero(corr[:, 0] >= ref.n_points)) if ref.n_lines else 0
        nfa = number_of_false_alarms(
            model, n - n_lines, n_lines, p.d_max,
            gate=None if predicted is None else (p.gate_distance, p.gate_angle))
        return nfa, bool(nfa > p.max_nfa)

    def _decide(self, ref: FeatureSet, query: FeatureSet,
                best: tuple[Pose2D, NDArray[np.int64], float] | None,
                predicted: Pose2D | None) -> dict[str, Any]:
        """The accept/reject decision on the best verified hypothesis, as MatchResult fields."""
        p = self.acceptance
        if best is None:
            return {"accepted": False, "correspondences": np.empty((0, 2), dtype=np.int64),
                    "T_ref_query": None, "n_matched": 0, "reason": "no candidate pose"}
        T, corr, rms = best
        n = int(corr.shape[0])
        gate = None
        reason = "accepted"
        constraint = position_constraint(ref, corr)
        accepted = n >= p.min_matches
        if not accepted:
            reason = f"{n} verified features < N={p.min_matches}"
        elif constraint < p.min_constraint - 1e-9:
            accepted = False
            reason = (f"{n} verified features fix the position only as well as "
                      f"{constraint:.1f} points (< {p.min_constraint:g})")
        if predicted is not None:
            d, a = pose_error(T, predicted)
            gate = (d, a)
            if accepted and (d > p.gate_distance or a > p.gate_angle):
                accepted = False
                reason = f"outside the odometry gate ({d:.2f} m, {a:.3f} rad)"
        nfa, chance = self._chance_test(ref, query, corr, predicted)
        if accepted and chance:
            accepted = False
            reason = (f"{n} verified features could be chance at this feature density "
                      f"(NFA {nfa:.2g} > {p.max_nfa:g})")
        return {"accepted": accepted, "correspondences": corr, "T_ref_query": T, "n_matched": n,
                "reason": reason, "rms": rms, "gate": gate, "nfa": nfa, "chance": chance,
                "position_constraint": constraint}
