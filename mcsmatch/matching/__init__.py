"""Matchers behind one interface, and their registry.

``get_matcher(name, **params)`` builds a matcher by registry name; ``match(ref, query,
method=...)`` is the one-call form. Every matcher returns a :class:`MatchResult`.
"""

from __future__ import annotations

from typing import Any

from ..features import FeatureSet
from ..geometry import Pose2D
from ..scan import Scan
from .base import AcceptanceParams, Matcher, MatchResult, verify_pose
from .triad import TriadMatcher, TriadParams

__all__ = ["MATCHERS", "get_matcher", "match", "AcceptanceParams", "Matcher", "MatchResult",
           "TriadMatcher", "TriadParams", "verify_pose", "register_matcher"]

MATCHERS: dict[str, type[Matcher]] = {"triad": TriadMatcher}


def register_matcher(cls: type[Matcher]) -> type[Matcher]:
    """Add a matcher class to the registry under its ``name``."""
    MATCHERS[cls.name] = cls
    return cls


def _acceptance_fields() -> set[str]:
    return set(AcceptanceParams.__dataclass_fields__)


def get_matcher(name: str, **params: Any) -> Matcher:
    """Build a registered matcher.

    Keyword parameters that belong to :class:`AcceptanceParams` (``d_max``, ``min_matches``,
    ``gate_distance``, ``gate_angle``...) go there; the rest go to the matcher's own parameters.
    An unknown name raises ``ValueError`` listing the valid ones.
    """
    try:
        cls = MATCHERS[name]
    except KeyError:
        raise ValueError(f"unknown matcher {name!r}; choose one of {sorted(MATCHERS)}") from None
    acc = {k: params.pop(k) for k in list(params) if k in _acceptance_fields()}
    acceptance = params.pop("acceptance", None)
    if acceptance is not None and acc:
        raise TypeError(f"pass either acceptance= or its fields {sorted(acc)}, not both")
    acceptance = acceptance or AcceptanceParams(**acc)
    return cls(acceptance=acceptance, **params)


def match(ref: FeatureSet | Scan, query: FeatureSet | Scan, method: str = "triad", *,
          predicted: Pose2D | None = None, **params: Any) -> MatchResult:
    """Match ``query`` against ``ref`` with the named matcher (see :func:`get_matcher`)."""
    return get_matcher(method, **params).match(ref, query, predicted=predicted)

# the MCS matcher registers itself (imported last: it uses register_matcher)
from .mcs import MCSMatcher, MCSParams  # noqa: E402

__all__ += ["MCSMatcher", "MCSParams"]

# the single-correspondence matcher (issue 11) registers itself the same way
from .single import SingleMatcher, SingleParams  # noqa: E402

__all__ += ["SingleMatcher", "SingleParams"]
