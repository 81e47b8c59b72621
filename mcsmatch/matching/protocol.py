"""The public matcher extension point: the :class:`Matcher` protocol and what it returns.

A matcher is anything with a registry ``name``, an ``acceptance`` rule set
(:class:`~mcsmatch.matching.base.AcceptanceParams`) and two methods:

* ``candidates(ref, query, *, deadline=None) -> Candidates``: the matcher's own search (triads and
  votes for §4, association graph and maximum clique for §5...), returning candidate poses best
  first, each a :class:`Hypothesis`;
* ``match(ref, query, *, predicted=None) -> MatchResult``: candidates, then the verification and
  acceptance every matcher shares (§4 steps 4-5, §6).

Subclass :class:`~mcsmatch.matching.base.BaseMatcher`, implement ``candidates``, and register the
class with :func:`~mcsmatch.matching.registry.register_matcher` (``docs/adding_a_matcher.md``):
``match`` then comes for free, and the contract suite (``tests/test_matcher_contract.py``) runs
over the new matcher.

Everything here is a small frozen value: nothing a matcher returns is mutated afterwards, and
nothing is signalled through magic dictionary keys.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from ..errors import ScanError
from ..geometry import Pose2D

if TYPE_CHECKING:  # pragma: no cover - annotations only
    from ..features import FeatureSet
    from ..scan import Scan
    from .base import AcceptanceParams, MatchResult

__all__ = ["Hypothesis", "Ambiguity", "Candidates", "Matcher"]


def _frozen_pairs(values: Any) -> NDArray[np.int64]:
    """A read-only ``(K, 2)`` int64 copy."""
    arr = np.array(values, dtype=np.int64).reshape(-1, 2)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False, slots=True)
class Hypothesis:
    """One candidate pose and the evidence the search found for it.

    Attributes
    ----------
    T_ref_query : Pose2D
        Candidate pose of the query in the ref frame (maps query points into the ref frame).
    correspondences : ndarray of int64, shape (K, 2)
        ``[ref_index, query_index]`` pairs (combined feature indices: points first, then lines)
        the pose was computed from: a clique's members, a triad's three mappings. Read-only.
        Verification (``verify_pose``) re-pairs the features under the pose; these are the
        search's evidence, not the verified result.
    support : int
        Size of that evidence in the matcher's own unit: clique members a proper rotation aligns
        (MCS), votes of the weakest of the three mappings (triad). Only comparable within one
        matcher.
    fitted : bool
        Whether ``T_ref_query`` is exactly ``fit_pose(ref, query, correspondences)`` on the
        features verification pairs (the MCS matcher's clique poses). Verification then skips
        the refit when it pairs exactly these correspondences: the refit would return the same
        pose and the same pairs (a saving of one fit and one assignment, the same result).
        Default False.
    """

    T_ref_query: Pose2D
    correspondences: NDArray[np.int64] = field(
        default_factory=lambda: np.empty((0, 2), dtype=np.int64))
    support: int = 0
    fitted: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.T_ref_query, Pose2D):
            raise TypeError("Hypothesis.T_ref_query must be a Pose2D, got "
                            f"{type(self.T_ref_query).__name__}")
        object.__setattr__(self, "correspondences",
                           _frozen_pairs(self.correspondences))
        object.__setattr__(self, "support", int(self.support))
        object.__setattr__(self, "fitted", bool(self.fitted))


@dataclass(frozen=True, eq=False, slots=True)
class Ambiguity:
    """The answer to "is there another, different solution as good?" (MCS, ``check_ambiguity``).

    Attributes
    ----------
    ambiguous : bool
        True when an alternative as large as the best, sharing at most half of its members, has a
        pose outside the odometry gate of the best one (the look-alike railing poles of §6 make).
    alternative_size : int
        Size of the best alternative found (0 when none).
    alternative_optimal : bool
        Whether the alternative search was proven optimal.
    alternative_consistent : int or None
        Members of the alternative a proper rotation aligns within ``d_max``.
    alternative_pose : Pose2D or None
        The alternative's pose.
    pose_difference : tuple of float or None
        ``(distance m, angle rad)`` between the alternative and the best pose
        (:func:`mcsmatch.pose.pose_error`).
    """

    ambiguous: bool
    alternative_size: int = 0
    alternative_optimal: bool = True
    alternative_consistent: int | None = None
    alternative_pose: Pose2D | None = None
    pose_difference: tuple[float, float] | None = None

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready form."""
        T = self.alternative_pose
        return {"ambiguous": bool(self.ambiguous), "alternative_size": int(self.alternative_size),
                "alternative_optimal": bool(self.alternative_optimal),
                "alternative_consistent": self.alternative_consistent,
                "alternative_pose": None if T is None else list(T.as_xytheta()),
                "pose_difference": None if self.pose_difference is None
                else list(self.pose_difference)}


@dataclass(frozen=True, eq=False, slots=True)
class Candidates:
    """What a matcher's search returns: candidate poses best first, and how it got them.

    Attributes
    ----------
    hypotheses : tuple of Hypothesis
        Best first; may be empty ("no candidate pose").
    optimal : bool
        Whether the search behind the first hypothesis is proven optimal (exhaustive triads: True;
        a clique search stopped by its time limit: False).
    timings : Mapping[str, float]
        Seconds per stage of the search (e.g. ``graph``, ``clique``, ``pose``); read-only. The
        shared stages (``verify``, ``total``) are added by ``match``.
    ambiguity : Ambiguity or None
        The ambiguity report, when the matcher was asked for one.
    stats : Mapping[str, Any]
        Matcher-specific diagnostics (graph size, solver statistics, vote counts...), read-only.
        Informative only: nothing in the shared verification or acceptance reads them.
    n_tried : int
        How many distinct candidate poses the search examined to choose these (for a
        significance correction over multiple hypotheses); 0 when unknown.
    """

    hypotheses: tuple[Hypothesis, ...] = ()
    optimal: bool = True
    timings: Mapping[str, float] = field(default_factory=dict)
    ambiguity: Ambiguity | None = None
    stats: Mapping[str, Any] = field(default_factory=dict)
    n_tried: int = 0

    def __post_init__(self) -> None:
        hyps = tuple(self.hypotheses)
        for h in hyps:
            if not isinstance(h, Hypothesis):
                raise TypeError(f"Candidates.hypotheses must hold Hypothesis objects, got "
                                f"{type(h).__name__}")
        object.__setattr__(self, "hypotheses", hyps)
        object.__setattr__(self, "optimal", bool(self.optimal))
        timings = {str(k): float(v) for k, v in dict(self.timings).items()}
        for k, v in timings.items():
            if not v >= 0.0:
                raise ScanError(f"Candidates.timings[{k!r}] must be >= 0 seconds, got {v}")
        object.__setattr__(self, "timings", MappingProxyType(timings))
        object.__setattr__(self, "stats", MappingProxyType(dict(self.stats)))
        if self.ambiguity is not None and not isinstance(self.ambiguity, Ambiguity):
            raise TypeError("Candidates.ambiguity must be an Ambiguity or None")
        n = int(self.n_tried)
        if n < 0:
            raise ValueError(f"Candidates.n_tried must be >= 0, got {n}")
        object.__setattr__(self, "n_tried", n)

    def __len__(self) -> int:
        return len(self.hypotheses)

    @property
    def poses(self) -> list[Pose2D]:
        """The hypotheses' poses, best first."""
        return [h.T_ref_query for h in self.hypotheses]


@runtime_checkable
class Matcher(Protocol):
    """What every matcher offers (structural: subclassing is not required).

    Build with parameters, call with data. ``candidates`` is the matcher's own search; ``match``
    adds the verification and acceptance that :class:`~mcsmatch.matching.base.BaseMatcher`
    implements once for every matcher.
    """

    name: ClassVar[str]
    acceptance: AcceptanceParams

    def candidates(self, ref: FeatureSet, query: FeatureSet, *,
                   deadline: float | None = None) -> Candidates:
        """Candidate poses, best first.

        ``deadline``: an instant of :func:`mcsmatch._deadline.now`, or None."""
        ...  # pragma: no cover

    def match(self, ref: FeatureSet | Scan, query: FeatureSet | Scan, *,
              predicted: Pose2D | Any = None, ref_scan: Scan | None = None,
              query_scan: Scan | None = None) -> MatchResult:
        """Match ``query`` against ``ref``: a falsy result when not accepted."""
        ...  # pragma: no cover
