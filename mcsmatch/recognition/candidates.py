"""Candidate selection: which places of the map a scan is matched against.

A candidate selector is anything with ``select(tmap, query, exclude) -> list[Place]``
(:class:`CandidateSelector`); the :class:`~mcsmatch.recognition.Recogniser` matches the scan
against exactly those places, in the order returned. Two are built in:

* :class:`AllPlaces`: every place of the map, in map order (the paper's way);
* :class:`OdometryWindow`: only places whose raw-odometry prediction puts the scan within a radius
  (places or scans without odometry are always tried).

A shortlist by a global place signature, or any descriptor index, is a third implementation of the
same protocol.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from ..features import FeatureSet
from ..geometry import Pose2D
from ..scan import Scan
from .maps import Place, TopologicalMap
from .prediction import predicted_pose

__all__ = ["Query", "CandidateSelector", "AllPlaces", "OdometryWindow"]


@dataclass(frozen=True, eq=False, slots=True)
class Query:
    """One scan to recognise.

    Attributes
    ----------
    features : FeatureSet
        The scan's features (sensor frame, metres).
    odometry : Pose2D or None
        Its raw odometry, in the frame of the places' odometry (same run); ``None`` live.
    index : int or None
        Its position in the run (``None`` when unknown).
    scan : Scan or None
        The scan itself, for selectors or scores that need the rays.
    """

    features: FeatureSet
    odometry: Pose2D | None = None
    index: int | None = None
    scan: Scan | None = None


@runtime_checkable
class CandidateSelector(Protocol):
    """Chooses the places to try for a query (``select`` must not modify the map)."""

    def select(self, tmap: TopologicalMap, query: Query,
               exclude: Collection[str] = ()) -> list[Place]:
        """The places to match ``query`` against, best first or in map order; none whose id is
        in ``exclude``."""
        ...


@dataclass(frozen=True, slots=True)
class AllPlaces:
    """Every place of the map, in map order. O(places)."""

    def select(self, tmap: TopologicalMap, query: Query,
               exclude: Collection[str] = ()) -> list[Place]:
        return [p for p in tmap.places if p.id not in exclude]


@dataclass(frozen=True, slots=True)
class OdometryWindow:
    """Places whose raw-odometry prediction of the scan lies within ``radius`` metres.

    The prediction is always the raw one (:func:`~mcsmatch.recognition.predicted_pose`), whatever
    the gate, so that a sequential and a parallel run try the same places; it must therefore
    exceed the odometry drift. Places (or a query) without odometry are always tried. O(places).

    Examples
    --------
    >>> from mcsmatch.features import FeatureSet
    >>> f = FeatureSet.from_points([[1.0, 0.0], [0.0, 1.0], [2.0, 2.0]])
    >>> m = TopologicalMap((Place("a", 0, f, odometry=Pose2D(0, 0, 0)),
    ...                     Place("b", 9, f, odometry=Pose2D(9, 0, 0))))
    >>> [p.id for p in OdometryWindow(5.0).select(m, Query(f, odometry=Pose2D(2, 0, 0)))]
    ['a']
    """

    radius: float

    def __post_init__(self) -> None:
        if not (isinstance(self.radius, (int, float)) and math.isfinite(self.radius)
                and self.radius >= 0):
            raise ValueError(f"the odometry window must be a finite radius >= 0 m, "
                             f"got {self.radius!r}")

    def select(self, tmap: TopologicalMap, query: Query,
               exclude: Collection[str] = ()) -> list[Place]:
        out = []
        for p in tmap.places:
            if p.id in exclude:
                continue
            raw = predicted_pose(p, query.odometry)
            if raw is not None and raw.distance > self.radius:
                continue
            out.append(p)
        return out
