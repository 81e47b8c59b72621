"""What recognition returns: one :class:`PlaceMatch` per place tried for a scan."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..geometry import Pose2D

__all__ = ["PlaceMatch", "RankedCandidate"]


@dataclass(frozen=True, eq=False, slots=True)
class PlaceMatch:
    """The outcome of matching one scan against one place.

    Attributes
    ----------
    place_id : str
    result : MatchResult
        The matcher's result (``result.T_ref_query`` is ``T_place_scan``).
    predicted : Pose2D or None
        Odometry-predicted ``T_place_scan`` (when both have odometry).
    candidate : bool
        At least ``N`` verified features (the matcher's rule before any gate).
    accepted : bool
        Recognised under the chosen gate.
    validated_by : tuple of str
        With the mutual gate, the ids of the places that agree with this match.
    alignment : AlignmentScore or None
        The sensor-model score of the matched pose against the place's rays
        (:func:`mcsmatch.scoring.score_views`): ``alignment.score`` (nats per beam in view),
        overlap, hits and conflicts. ``None`` without a pose, or without the raw scans on either
        side.
    distinct : bool
        False when the match passed every other test but the per-query distinctiveness rule
        rejected it (:mod:`mcsmatch.recognition.acceptance`: another match of the scan implies
        a pose elsewhere and scores nearly as well, or nothing corroborates it).
    margin : float
        With the distinctiveness rule, the scan's best score minus the best rival's (nats per
        beam in view), on the matches that are the best answer (NaN otherwise).
    learned : bool
        The recognition taught its place a view (:mod:`mcsmatch.recognition.learning`).
    peak : float
        With the peak test (``Recogniser(peak=...)``), how much the pose's score falls when it
        is moved 1 m along the scan's axes (:func:`~mcsmatch.recognition.acceptance.
        peak_drop`, nats per beam in view); NaN when not tested.
    peaked : bool
        False when the match passed the score threshold but the peak test rejected it.
    worst_view : float
        With the views' veto (``Recogniser(view_check=...)``), the lowest score of the pose
        against one overlapping view of the place on its own
        (:func:`~mcsmatch.recognition.acceptance.worst_view_score`, nats per beam in view;
        ``inf`` when no view overlaps enough); NaN when not tested.
    viewed : bool
        False when the match passed the score threshold and the peak test but a view of its
        place contradicted it (the views' veto).
    """

    place_id: str
    result: Any
    predicted: Pose2D | None
    candidate: bool
    accepted: bool
    validated_by: tuple[str, ...] = ()
    alignment: Any = None
    distinct: bool = True
    margin: float = float("nan")
    learned: bool = False
    peak: float = float("nan")
    peaked: bool = True
    worst_view: float = float("nan")
    viewed: bool = True

    def __bool__(self) -> bool:
        return self.accepted

    @property
    def score(self) -> float:
        """The sensor-model score (NaN when not scored)."""
        return float("nan") if self.alignment is None else float(self.alignment.score)


@dataclass(frozen=True, eq=False, slots=True)
class RankedCandidate:
    """One entry of :meth:`~mcsmatch.recognition.Recogniser.query`: a place, the pose of the query
    in it, how well the pose explains the beams, and how many features matched (seed 001, §III.B:
    the candidate triple ``<z_i, T_i, s_i>``).

    Attributes
    ----------
    place : Place
    T_place_query : Pose2D
        Pose of the query scan in the place frame (m, rad).
    score : float
        Sensor-model score (nats per beam in view; NaN when the rays are missing).
    n_matched : int
        Verified features.
    accepted : bool
        Whether it passes the recogniser's acceptance (score threshold, ``N``, gate).
    match : PlaceMatch
        The full record (matcher result, alignment counts).
    """

    place: Any
    T_place_query: Pose2D
    score: float
    n_matched: int
    accepted: bool
    match: PlaceMatch

    def __bool__(self) -> bool:
        return self.accepted

    def __repr__(self) -> str:
        return (f"RankedCandidate({self.place.id!r}, {self.T_place_query}, score={self.score:.3f}, "
                f"n_matched={self.n_matched}, accepted={self.accepted})")


