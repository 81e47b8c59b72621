"""Accepting a recognition on the scans alone: the best candidate must be *distinctive*.

A threshold on one pair's sensor-model score cannot see geometric aliasing: a corridor seen 20 m
further along scores as well as the true place (3-4 features, 80-95 % of the beams agreeing).
What can see it is the competition among the candidates of **one query** (seed 001 §III.B-E
keeps the best-scoring candidate of a query; Bailey et al. are about *distinctive* places):

* every candidate ``c`` (a place or database scan matched with a pose) implies a pose of the
  query in the map frame, ``P_c = T_map_place @ T_place_query``;
* the best-scoring candidate ``b`` wins; the candidates whose implied pose lies within
  ``same_distance`` and ``same_angle`` of ``P_b`` **corroborate** it (they are the same answer
  seen from another place);
* every other candidate is a **rival**: the query would be elsewhere. The best candidate's
  **margin** is its score minus the best rival's (minus ``floor`` when there is no rival);
* the query is recognised when ``score_b >= min_score``, ``margin >= min_margin`` and at least
  ``min_support`` other candidates corroborate it (pose consensus, the §6 mutual idea done on
  the implied map pose); then the best candidate and its corroborators are accepted (seed
  001 §III.B-E keeps the best-scoring candidate of a query; the corroborators are the same
  answer, and accepting them keeps the recall of a scan near two places), nothing else. A
  candidate whose map pose is unknown (NaN) is never the same answer as another one: it could
  be anywhere, so it competes with every other candidate.

* **the turned rival** (``DistinctParams.turned``): a corridor that looks the same both ways
  fits a scan turned by pi as well as the right way round, and with single matches (no other
  place matched at all, ACES) nothing competes with the wrong one. The best candidate's place
  is therefore also fitted with the query turned by pi (:func:`turned_score`: ICP from the
  matched pose turned about the sensor and shifted along its heading, the best sensor-model
  score kept); that pose implies a pose elsewhere, so it is a rival like any other and the best
  must beat it by ``min_margin`` too.

* **the peak** (:func:`peak_drop`): a scan that sees a corridor's two walls and little else
  fixes its pose across the corridor but not along it; the sensor-model score of a pose 1 m
  further along is then nearly that of the matched one, and the matcher's pose, wherever the
  features put it, is as likely 1-2 m off as right (Intel's and ACES's "shifted" false
  recognitions, docs/results.md "The peak"). A recognised pose must be a peak of the score:
  moved :data:`PEAK_SHIFT` along either axis of the scan it must score at least
  :data:`PEAK_DROP` less (:class:`~mcsmatch.recognition.Recogniser` ``peak``).

* **the views' veto** (:func:`worst_view_score`): a 360° place is the union of its member
  scans (:mod:`mcsmatch.recognition.submaps`), and :func:`~mcsmatch.scoring.score_views`
  counts a query endpoint as a hit when *any* view hits it, so a pose that one view
  contradicts can still score well on the others. Each view that overlaps the query
  (:data:`VIEW_MIN_OVERLAP`) is therefore also scored on its own against the pose, and a
  recognised pose must not be contradicted by any of them: each must score at least
  :data:`VIEW_VETO_SCORE` (as many hits as conflicts). This is CSAIL's place p51, whose two
  submap views agree with each other but not with the place's own scan (docs/results.md "The
  views' veto"; :class:`~mcsmatch.recognition.Recogniser` ``view_check``).

The rule is per query, so it works live (one scan at a time) and in parallel runs alike; its
numbers (``DEFAULT_MIN_MARGIN`` etc.) are in the sensor model's units, nats per beam in view
(:mod:`mcsmatch.scoring`), so that one value means the same on every log. How each default was
chosen: ``experiments/acceptance.py`` and docs/results.md ("Accepting on the scans alone").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..geometry import wrap_angle

__all__ = [
    "DEFAULT_MIN_MARGIN",
    "DEFAULT_SAME_DISTANCE",
    "DEFAULT_SAME_ANGLE",
    "DEFAULT_FLOOR",
    "DEFAULT_MIN_SUPPORT",
    "DistinctParams",
    "Decision",
    "decide_distinct",
    "implied_poses",
    "TURN_SHIFTS",
    "TURNED_SUPPORT_MARGIN",
    "turned_score",
    "PEAK_SHIFT",
    "PEAK_DROP",
    "peak_drop",
    "VIEW_MIN_OVERLAP",
    "VIEW_VETO_SCORE",
    "worst_view_score",
]

#: Margin (nats per beam in view) by which the best candidate of a query must beat the best
#: candidate implying a pose elsewhere: 0.5. Chosen on Intel, ACES and CSAIL (``evaluate
#: --gate none --shortlist 10``, MCS, ``experiments/acceptance.py evaluate``, docs/results.md):
#: from margin 0 to 0.5 precision rises (ACES 0.881 to 0.911, CSAIL 0.869 to 0.933, Intel 0.994
#: throughout), from 0.5 to 0.7 by less (ACES +0.015, CSAIL and Intel 0) while recall at 1 m
#: keeps falling (Intel 0.473 to 0.457); then checked, not re-tuned, on seattle (0.950 to 0.979)
#: and freiburg-101.
DEFAULT_MIN_MARGIN = 0.5
#: Candidates whose implied query poses lie within this (m) of the best one's are the same
#: answer (corroboration), not competition. 2 m: more than the map's local pose error between
#: neighbouring places (odometry over a few metres, or a SLAM map), less than the spacing at
#: which a repeated corridor aliases (doors, pillars 3 m and more apart).
DEFAULT_SAME_DISTANCE = 2.0
#: The same in heading (rad): 0.5 rad (about 30 degrees).
DEFAULT_SAME_ANGLE = 0.5
#: Corroborating candidates needed besides the best one: 0. Requiring one (pose consensus)
#: cut recall at 1 m from 0.68 to 0.08 on the first 70 Intel scans against submap places 4 m
#: apart (a scan rarely matches two places), without a false match to remove there
#: (``experiments/acceptance.py evaluate``); it stays available (``min_support``).
DEFAULT_MIN_SUPPORT = 0
#: What a rival scores when a query has none: 0, the score of a pose with as many conflicts as
#: hits (:mod:`mcsmatch.scoring`), i.e. "nothing elsewhere explains the scan".
DEFAULT_FLOOR = 0.0
#: Where the turned rival is looked for (:func:`turned_score`), metres along the query's heading
#: from its matched position: -8 to 8 m in 1 m steps. A corridor turned by pi about a point
#: other than the sensor puts the turned scan up to twice that distance away along the corridor;
#: 1 m steps because ICP's first pairing gate (:func:`~mcsmatch.recognition.submaps.icp_pose`,
#: 1 m) pulls in a start that far off; 8 m because a 180° laser's scan seldom fits a corridor
#: with half of it 16 m further on (the false recognitions of ACES turned by pi were found at
#: shifts of -7 to 7 m, docs/results.md "The turned rival").
TURN_SHIFTS = tuple(float(x) for x in range(-8, 9))
#: The margin over the turned rival that a corroborated answer needs with ``--turned-rival
#: lone`` (:attr:`DistinctParams.turned_support_margin`): 0, its turned twin must not fit
#: better. Replayed on the accepted recognitions of ``evaluate --gate none`` (turned rival of
#: every one computed offline, docs/results.md "The turned rival for lone answers"): a
#: lone answer at the usual 0.5 and a corroborated one at 0 kept ACES true 196 / false 3
#: (all answers at 0.5: 174 / 3; none: 235 / 19), CSAIL 111 / 7 (99 / 5; 133 / 10), Intel 789
#: / 4 (672 / 2; 868 / 7); 0.1 and 0.2 cost true ones on all three and removed no false one.
TURNED_SUPPORT_MARGIN = 0.0
#: How far (m) a recognised pose is moved along each axis of the scan to test that it is a peak
#: of the score (:func:`peak_drop`): 1 m, two and a half times the 0.4 m a true recognition may
#: be off (§6's gate), so that a pose fixed to within that gate must score visibly worse there.
PEAK_SHIFT = 1.0
#: Least score drop (nats per beam in view) at :data:`PEAK_SHIFT` of a recognised pose
#: (``evaluate --peak``): 0.3. Replayed on the accepted recognitions of ``evaluate --gate none``
#: (defaults of stop 20, each pose moved by 1 m forward, back, left and right and scored against
#: its place; docs/results.md "The peak"), true / false kept: at 0.2 ACES 250 / 14, CSAIL
#: 156 / 10, Intel 889 / 6; **at 0.3 ACES 248 / 11, CSAIL 151 / 9, Intel 881 / 6**; at 0.4 241 /
#: 11, 149 / 9, 853 / 6 (of 253 / 19, 158 / 10, 903 / 8): 0.3 is where ACES stops losing false
#: ones while the true ones lost grow beyond it on all three; seattle (held out) 173 / 5 ->
#: 172 / 4. It is a third of the drop of a perfect match's score (1.386) to none (0).
PEAK_DROP = 0.3
#: Views of a place that share at least this fraction of their and the query's endpoints in
#: view (:attr:`~mcsmatch.scoring.AlignmentScore.overlap`) are judged on their own by the
#: views' veto (:func:`worst_view_score`): 0.3. Below it a view sees little of what the query
#: sees and its score is pulled towards 0 by the score's overlap floor (``min_overlap`` 0.2 of
#: :class:`~mcsmatch.scoring.SensorModelParams`). Replayed on the accepted recognitions of
#: ``evaluate --gate none`` (stop-21 defaults, main ``ef29f9a``; docs/results.md "The views'
#: veto"): 0.2 also vetoed one true recognition of Intel (scan 317 at p27: -0.07 at overlap
#: 0.23), 0.3 none; CSAIL's contradicted false one overlaps its view by 0.52.
VIEW_MIN_OVERLAP = 0.3
#: Least score (nats per beam in view) of every overlapping view of a place against a
#: recognised pose (``evaluate --view-check``): 0.0, as many conflicts as hits, i.e. that view
#: is evidence against the pose. Not fitted: it is the sensor model's own "no match" point. On
#: the replay above it vetoes CSAIL's scan 279 at p51 (-0.25) and no true recognition of Intel,
#: ACES, CSAIL, seattle or freiburg-101.
VIEW_VETO_SCORE = 0.0


@dataclass(frozen=True, slots=True)
class DistinctParams:
    """The distinctiveness rule (module docstring): its thresholds and the sameness radius.

    Attributes
    ----------
    min_margin : float
        Best score minus best rival score needed (nats per beam in view).
    same_distance : float
        Implied poses within this (m) and ``same_angle`` (rad) of the best are the same answer.
    same_angle : float
    floor : float
        The rival score when there is none (nats per beam in view).
    min_support : int
        Other candidates implying the best one's pose needed (0: none).
    min_score : float or None
        The best candidate's own score threshold (``None``: none).
    turned : bool
        Also make the query turned by pi in the best candidate's place a rival (module
        docstring; needs the rays: :class:`~mcsmatch.recognition.Recogniser` applies it,
        :func:`decide_distinct` does not). Default False here and in ``evaluate --gate
        none`` and ``recognise`` (``--turned-rival``).
    turned_support_margin : float or None
        With ``turned``, the margin over the turned rival that a best candidate needs when at
        least one accepted candidate corroborates it (another place implying the same pose of
        the query); ``None`` (default): ``min_margin``, as for a lone answer. A corroborated
        answer has evidence that a lone one lacks (a second place, seen from another pose,
        puts the query there too), so it need only not be beaten by its turned twin:
        :data:`TURNED_SUPPORT_MARGIN` (``--turned-rival lone``).
    alternatives : bool
        The other scored hypotheses of the competing matches
        (:attr:`mcsmatch.matching.base.MatchResult.alternatives`, at least ``N`` verified
        features, with ``Recogniser(score_hypotheses=True)``) that imply a pose elsewhere are
        rivals too (the recogniser lowers the margin to the best score less theirs): a place
        whose second clique explains the scan nearly as well as the best place's answer is
        competition, and so is the best place's own second clique elsewhere. Default False
        here and in ``evaluate`` / ``recognise`` (``--alternative-rivals``): with three
        hypotheses it raised ACES's precision 0.984 -> 0.988 but cost recall at 1 m 0.461 ->
        0.442 (below the 0.455 of one hypothesis) and changed nothing on CSAIL or seattle
        (docs/results.md, "Several hypotheses per pair").

    Examples
    --------
    >>> DistinctParams().min_margin, DistinctParams(min_support=1).min_support
    (0.5, 1)
    """

    min_margin: float = DEFAULT_MIN_MARGIN
    same_distance: float = DEFAULT_SAME_DISTANCE
    same_angle: float = DEFAULT_SAME_ANGLE
    floor: float = DEFAULT_FLOOR
    min_support: int = DEFAULT_MIN_SUPPORT
    min_score: float | None = None
    turned: bool = False
    turned_support_margin: float | None = None
    alternatives: bool = False

    def __post_init__(self) -> None:
        for name in ("min_margin", "same_distance", "same_angle", "floor"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"DistinctParams.{name} must be a finite number, got {v!r}")
        if self.same_distance < 0 or self.same_angle < 0:
            raise ValueError("DistinctParams: same_distance and same_angle must be >= 0")
        if (not isinstance(self.min_support, int) or isinstance(self.min_support, bool)
                or self.min_support < 0):
            raise ValueError(f"DistinctParams.min_support must be an integer >= 0, "
                             f"got {self.min_support!r}")
        if self.turned_support_margin is not None and not (
                isinstance(self.turned_support_margin, (int, float))
                and math.isfinite(self.turned_support_margin)):
            raise ValueError(f"DistinctParams.turned_support_margin must be finite or None, "
                             f"got {self.turned_support_margin!r}")
        if self.min_score is not None and not (isinstance(self.min_score, (int, float))
                                               and math.isfinite(self.min_score)):
            raise ValueError(f"DistinctParams.min_score must be finite or None, "
                             f"got {self.min_score!r}")


@dataclass(frozen=True, slots=True)
class Decision:
    """The outcome of :func:`decide_distinct` for one query.

    Attributes
    ----------
    best : int
        Index of the best-scoring candidate (-1 when no candidate has a finite score).
    score : float
        Its score (-inf when none).
    rival : float
        The best rival's score (``floor`` when there is none).
    margin : float
        ``score - rival`` (-inf when no candidate).
    same : ndarray of int
        Indices of the candidates that imply the best one's pose (the best included).
    accepted : bool
        Whether the query is recognised (score, margin and support met).
    """

    best: int
    score: float
    rival: float
    margin: float
    same: NDArray[np.int64]
    accepted: bool

    @property
    def support(self) -> int:
        """Corroborating candidates (the best one's own not counted)."""
        return max(int(self.same.size) - 1, 0)


def decide_distinct(poses: ArrayLike, scores: ArrayLike,
                    params: DistinctParams | None = None) -> Decision:
    """Decide one query from its candidates' implied map poses and scores.

    Parameters
    ----------
    poses : array_like, shape (K, 3)
        ``(x, y, theta)`` of the query in the map frame implied by each candidate (m, rad).
    scores : array_like, shape (K,)
        Each candidate's sensor-model score (nats per beam in view); NaN candidates are ignored.
    params : DistinctParams, optional

    Returns
    -------
    Decision

    Notes
    -----
    O(K). The best candidate is the first of the highest score (ties keep the order given).

    Examples
    --------
    Two places agree on the query's pose, a corridor 20 m on scores nearly as well:

    >>> d = decide_distinct([[0, 0, 0], [0.3, 0.1, 0.02], [20, 0, 0]], [1.2, 1.1, 1.15])
    >>> d.best, d.same.tolist(), d.support, round(d.margin, 2), d.accepted
    (0, [0, 1], 1, 0.05, False)
    >>> decide_distinct([[0, 0, 0], [0.3, 0, 0], [20, 0, 0]], [1.2, 1.1, 0.4]).accepted
    True

    A lone candidate is measured against the floor; with ``min_support=1`` it needs company:

    >>> decide_distinct([[0, 0, 0]], [1.3]).accepted
    True
    >>> decide_distinct([[0, 0, 0]], [1.3], DistinctParams(min_support=1)).accepted
    False
    """
    p = params or DistinctParams()
    P = np.asarray(poses, dtype=float).reshape(-1, 3)
    s = np.asarray(scores, dtype=float).reshape(-1)
    if P.shape[0] != s.shape[0]:
        raise ValueError(f"{P.shape[0]} poses for {s.shape[0]} scores")
    ok = np.isfinite(s)
    placed = np.all(np.isfinite(P), axis=1)
    if not ok.any():
        return Decision(-1, -math.inf, p.floor, -math.inf, np.zeros(0, np.int64), False)
    masked = np.where(ok, s, -np.inf)
    b = int(np.argmax(masked))
    d = np.hypot(P[:, 0] - P[b, 0], P[:, 1] - P[b, 1])
    a = np.abs(wrap_angle(P[:, 2] - P[b, 2]))
    same = ok & placed & placed[b] & (d <= p.same_distance) & (a <= p.same_angle)
    same[b] = True
    rivals = ok & ~same
    rival = float(max(p.floor, masked[rivals].max())) if rivals.any() else float(p.floor)
    score = float(s[b])
    margin = score - rival
    accepted = (margin >= p.min_margin and int(same.sum()) - 1 >= p.min_support
                and (p.min_score is None or score >= p.min_score))
    return Decision(b, score, rival, margin, np.flatnonzero(same).astype(np.int64),
                    bool(accepted))


def implied_poses(frames: Sequence, relative: Sequence) -> NDArray[np.float64]:
    """``(K, 3)`` poses ``frames[k] @ relative[k]`` as ``(x, y, theta)`` (NaN where either is None).

    >>> from mcsmatch.geometry import Pose2D
    >>> implied_poses([Pose2D(1, 0, math.pi / 2)], [Pose2D(1, 0, 0)]).round(3).tolist()
    [[1.0, 1.0, 1.571]]
    """
    out = np.full((len(frames), 3), np.nan)
    for k, (F, T) in enumerate(zip(frames, relative)):
        if F is None or T is None:
            continue
        out[k] = (F @ T).as_xytheta()
    return out


def turned_score(rays: Sequence, ref_points: NDArray[np.float64], query: object,
                 T_place_query: object, *, shifts: Sequence[float] = TURN_SHIFTS,
                 sensor: object = None) -> float:
    """The best sensor-model score of the query turned by pi in a place (the turned rival).

    Parameters
    ----------
    rays : sequence of (RangeImage, Pose2D)
        The place's views in its frame (:func:`mcsmatch.scoring.score_views`).
    ref_points : ndarray, shape (n, 2)
        The views' raw endpoints in the place frame (m).
    query : Scan
        The query scan.
    T_place_query : Pose2D
        The matched pose of the query in the place frame.
    shifts : sequence of float
        Starting offsets along the query's heading (m), :data:`TURN_SHIFTS`.
    sensor : SensorModelParams, optional

    Returns
    -------
    float
        The best score (nats per beam in view) over the ICP-refined starts
        ``T_place_query @ (dx, 0, pi)``; -inf when no start could be refined.

    Notes
    -----
    O(len(shifts) * ICP) (ICP: 15 rounds of KD-tree pairing), about 2-5 ms per start on 361
    beams against six views: applied to a query's best candidate only.

    Examples
    --------
    A corridor 2 m wide and 40 m long, seen from its middle: turned by pi it looks the same.

    >>> import math
    >>> from mcsmatch.geometry import Pose2D
    >>> from mcsmatch.scan import Scan
    >>> from mcsmatch.scoring import RangeImage
    >>> ang = np.linspace(-math.pi / 2, math.pi / 2, 181)
    >>> def corridor(x, th):  # ranges from (x, 0) heading th to the walls y = +-1, ends x = +-20
    ...     a = ang + th
    ...     with np.errstate(divide="ignore", invalid="ignore"):
    ...         ry = np.where(np.sin(a) != 0, 1 / np.abs(np.sin(a)), np.inf)
    ...         rx = np.where(np.cos(a) > 0, (20 - x) / np.cos(a), (-20 - x) / np.cos(a))
    ...     return Scan(ranges=np.minimum(np.minimum(ry, np.abs(rx)), 30.0), angles=ang)
    >>> place = [corridor(0.0, 0.0), corridor(0.0, math.pi)]
    >>> views = [(place[0], Pose2D()), (place[1], Pose2D(0, 0, math.pi))]
    >>> rays = [(RangeImage(s), T) for s, T in views]
    >>> ref = np.concatenate([T.apply(s.points()) for s, T in views])
    >>> q = corridor(3.0, 0.0)
    >>> turned_score(rays, ref, q, Pose2D(3.0, 0.0, 0.0)) > 1.2  # (-3, 0, pi) fits too
    True
    """
    from ..geometry import Pose2D
    from ..scoring import RangeImage, score_views
    from .submaps import icp_pose

    if not isinstance(query, RangeImage):
        pts = query.points()
        img = RangeImage(query)
    else:  # pragma: no cover - callers pass scans
        raise TypeError("turned_score needs the query Scan (its endpoints)")
    best = -math.inf
    for dx in shifts:
        T0 = T_place_query @ Pose2D(float(dx), 0.0, math.pi)
        T1 = icp_pose(ref_points, pts, T0)
        if T1 is None:
            continue
        best = max(best, float(score_views(rays, img, T1, sensor).score))
    return best


def peak_drop(rays: Sequence, query: object, T_place_query: object, *,
              shift: float = PEAK_SHIFT, sensor: object = None) -> float:
    """How much a pose's score falls when it is moved ``shift`` along the scan's axes.

    Parameters
    ----------
    rays : sequence of (RangeImage, Pose2D)
        The place's views in its frame (:func:`mcsmatch.scoring.score_views`).
    query : RangeImage or Scan
        The query (a Scan is prepared once).
    T_place_query : Pose2D
        The matched pose of the query in the place frame.
    shift : float
        Metres moved along the query's own x (its heading) and y axes, both ways:
        :data:`PEAK_SHIFT`.
    sensor : SensorModelParams, optional

    Returns
    -------
    float
        ``score(T) - max(score(T @ (+-shift, 0, 0)), score(T @ (0, +-shift, 0)))`` (nats per
        beam in view); small or negative where the scan does not fix the pose along some
        direction (a corridor seen along its length), large at a well-fixed pose.

    Notes
    -----
    Five sensor-model scores: about 0.3 ms at 361 beams against six views.

    Examples
    --------
    A corridor 4 m wide along x seen from its middle, walls only: moving 1 m along it changes
    almost nothing (below :data:`PEAK_DROP`); with an end wall 4 m ahead the pose is fixed.

    >>> import math
    >>> from mcsmatch.geometry import Pose2D
    >>> from mcsmatch.scan import Scan
    >>> from mcsmatch.scoring import RangeImage
    >>> ang = np.linspace(-math.pi / 2, math.pi / 2, 181)
    >>> def corridor(end):  # from (0, 0) heading +x; walls y = +-2, an end wall at x = end
    ...     with np.errstate(divide="ignore"):
    ...         ry = np.abs(2 / np.sin(ang))
    ...         rx = np.where(np.cos(ang) > 1e-9, end / np.maximum(np.cos(ang), 1e-9), np.inf)
    ...     return Scan(ranges=np.minimum(np.minimum(ry, rx), 30.0), angles=ang)
    >>> for end in (100.0, 4.0):
    ...     s = corridor(end)
    ...     print(round(peak_drop([(RangeImage(s), Pose2D())], s, Pose2D()), 2))
    0.05
    0.73
    """
    from ..geometry import Pose2D
    from ..scoring import as_range_image, score_views

    img = as_range_image(query)
    s0 = float(score_views(rays, img, T_place_query, sensor).score)
    best = -math.inf
    for dx, dy in ((shift, 0.0), (-shift, 0.0), (0.0, shift), (0.0, -shift)):
        T = T_place_query @ Pose2D(dx, dy, 0.0)
        best = max(best, float(score_views(rays, img, T, sensor).score))
    return s0 - best


def worst_view_score(rays: Sequence, query: object, T_place_query: object, *,
                     min_overlap: float = VIEW_MIN_OVERLAP, sensor: object = None) -> float:
    """The lowest score of a pose against any single view of a place that overlaps the query.

    Parameters
    ----------
    rays, query, T_place_query
        The place's views (range images with ``T_place_view``), the query (RangeImage or
        Scan) and its matched pose in the place frame, as for :func:`peak_drop`.
    min_overlap : float
        Views whose :attr:`~mcsmatch.scoring.AlignmentScore.overlap` with the query at this
        pose is below this are not judged (:data:`VIEW_MIN_OVERLAP`).
    sensor : SensorModelParams, optional

    Returns
    -------
    float
        ``min`` over the overlapping views of :func:`~mcsmatch.scoring.score_alignment` (view,
        query, ``T_place_view^-1 @ T_place_query``), nats per beam in view; ``+inf`` when no
        view overlaps enough (nothing to contradict the pose). Below 0 a view sees more of
        the query's endpoints (and the query more of its) in free space than on a surface.

    Notes
    -----
    One two-way score per view: O(V * (n_view + n_query)), about 0.1 ms per view at 361 beams.
    For a single-scan place it is the pose's own score (when it overlaps enough).

    Examples
    --------
    A place of two views of a closed room, the second one registered 0.6 m off (a submap fused
    askew): the pose that fits the first view is contradicted by the second.

    >>> import math
    >>> from mcsmatch.geometry import Pose2D
    >>> from mcsmatch.scoring import RangeImage, score_views
    >>> from mcsmatch.simulator import LaserModel, World, render_scan
    >>> box = [[[0, 0], [8, 0]], [[8, 0], [8, 5]], [[8, 5], [0, 5]], [[0, 5], [0, 0]]]
    >>> world = World(walls=box, circles=np.zeros((0, 3)), circle_labels=())
    >>> laser = LaserModel(range_sigma=0.0)
    >>> a = render_scan(world, Pose2D(3.0, 2.5, 0.0), laser, rng=0)
    >>> b = render_scan(world, Pose2D(4.0, 2.5, 0.8), laser, rng=1)
    >>> q = render_scan(world, Pose2D(3.5, 2.0, 0.3), laser, rng=2)
    >>> T_ab, T_aq = Pose2D(1.0, 0.0, 0.8), Pose2D(0.5, -0.5, 0.3)
    >>> good = [(RangeImage(a), Pose2D()), (RangeImage(b), T_ab)]
    >>> askew = [(RangeImage(a), Pose2D()), (RangeImage(b), T_ab @ Pose2D(0.6, 0.0, 0.0))]
    >>> round(worst_view_score(good, q, T_aq), 2) > 1.2
    True
    >>> score_views(askew, q, T_aq).score > 0.5 > 0.0 > worst_view_score(askew, q, T_aq)
    True
    """
    from ..scoring import as_range_image, score_alignment

    img = as_range_image(query)
    worst = math.inf
    for view, T_place_view in rays:
        a = score_alignment(view, img, T_place_view.inv() @ T_place_query, sensor)
        if a.overlap >= min_overlap:
            worst = min(worst, float(a.score))
    return worst
