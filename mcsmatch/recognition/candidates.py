"""Candidate selection: which places of the map a scan is matched against.

A candidate selector is anything with ``select(tmap, query, exclude) -> list[Place]``
(:class:`CandidateSelector`); the :class:`~mcsmatch.recognition.Recogniser` matches the scan
against exactly those places, in the order returned. Two are built in:

* :class:`AllPlaces`: every place of the map, in map order (the paper's way);
* :class:`OdometryWindow`: only places whose raw-odometry prediction puts the scan within a radius
  (places or scans without odometry are always tried).

* :class:`Shortlist`: the ``k`` places nearest the query by a rotation-invariant global signature
  in a KD-tree (:mod:`mcsmatch.signature`), for maps of hundreds of places.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ..features import FeatureSet
from ..geometry import Pose2D
from ..scan import Scan
from .maps import Place, TopologicalMap
from .prediction import predicted_pose

__all__ = ["Query", "CandidateSelector", "AllPlaces", "OdometryWindow", "Shortlist"]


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


class Shortlist:
    """The ``k`` places whose global signatures are nearest the query's (issue 9 item 2).

    A rotation-invariant signature per place (:func:`mcsmatch.signature.place_signature`, over
    the place's rays and features) in a KD-tree (:class:`mcsmatch.signature.SignatureIndex`);
    a query costs one signature of the scan and O(k log P), so a map of hundreds of places costs
    ``k`` full matches per scan, not hundreds. The query needs its scan (``Query.scan``); without
    it every place is returned (no shortlist possible). Places without rays are always tried.

    Parameters
    ----------
    tmap : TopologicalMap
    k : int
        Shortlist length. Default 10: on the simulated corridor (18 places, second lap against
        the first, ``tests/test_shortlist.py``) the true place is among the 10 nearest
        signatures for 60 of 60 queries (5: 59, 3: 56, 1: 46); the matcher and the score then
        decide among them.
    params : SignatureParams, optional

    Notes
    -----
    Build O(P (n + m^2)) once for P places; ``select`` returns the shortlist nearest first.
    """

    def __init__(self, tmap: TopologicalMap, k: int = 10, params: object = None) -> None:
        from ..signature import SignatureIndex, place_signature

        if not isinstance(k, int) or isinstance(k, bool) or k < 1:
            raise ValueError(f"the shortlist length k must be an integer >= 1, got {k!r}")
        self.k = k
        self.params = params
        self._with_rays = [p for p in tmap.places if p.rays]
        self._without = [p for p in tmap.places if not p.rays]
        sigs = [place_signature(p.rays, p.features, params) for p in self._with_rays]
        self.index = SignatureIndex(np.asarray(sigs, float).reshape(len(sigs), -1)
                                    if sigs else np.zeros((0, 1)))

    def __repr__(self) -> str:
        return f"Shortlist(k={self.k}, places={len(self.index)})"

    def select(self, tmap: TopologicalMap, query: Query,
               exclude: Collection[str] = ()) -> list[Place]:
        rest = [p for p in self._without if p.id not in exclude]
        if query.scan is None or not query.scan.valid_mask.any() or len(self.index) == 0:
            return [p for p in self._with_rays if p.id not in exclude] + rest
        from ..signature import scan_signature

        allowed = np.array([p.id not in exclude for p in self._with_rays], dtype=bool)
        sig = scan_signature(query.scan, query.features, self.params)
        idx, _ = self.index.query(sig, self.k, allowed=allowed)
        return [self._with_rays[int(i)] for i in idx] + rest
