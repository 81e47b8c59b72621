"""What recognition returns: one :class:`PlaceMatch` per place tried for a scan."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..geometry import Pose2D

__all__ = ["PlaceMatch"]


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
    """

    place_id: str
    result: Any
    predicted: Pose2D | None
    candidate: bool
    accepted: bool
    validated_by: tuple[str, ...] = ()

    def __bool__(self) -> bool:
        return self.accepted


