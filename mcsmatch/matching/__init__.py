"""Matchers behind one interface, and their registry.

``get_matcher(name, **params)`` builds a matcher by registry name; ``match(ref, query,
method=...)`` is the one-call form. Every matcher returns a :class:`MatchResult`.

Layout, lowest first (no import cycle): :mod:`.protocol` (the :class:`Matcher` protocol,
:class:`Candidates`, :class:`Hypothesis`, :class:`Ambiguity`), :mod:`.base` (acceptance,
verification, :class:`MatchResult`, :class:`BaseMatcher`), :mod:`.registry`
(``@register_matcher("name")``), then one module per matcher, each registering itself on import.
Adding a matcher: ``docs/adding_a_matcher.md``.
"""

from __future__ import annotations

from typing import Any

from ..features import FeatureSet
from ..geometry import Pose2D
from ..scan import Scan
from .base import AcceptanceParams, BaseMatcher, MatchResult, verify_pose
from .mcs import MCSMatcher, MCSParams
from .protocol import Ambiguity, Candidates, Hypothesis, Matcher
from .registry import (
    MATCHERS,
    available_matchers,
    get_matcher,
    register_matcher,
    unregister_matcher,
)
from .single import SingleMatcher, SingleParams
from .triad import TriadMatcher, TriadParams

# importing .mcs, .single and .triad above registered the built-in matchers (one import each)

__all__ = ["MATCHERS", "get_matcher", "match", "available_matchers", "register_matcher",
           "unregister_matcher", "AcceptanceParams", "Matcher", "BaseMatcher", "MatchResult",
           "Candidates", "Hypothesis", "Ambiguity", "verify_pose", "TriadMatcher", "TriadParams",
           "MCSMatcher", "MCSParams", "SingleMatcher", "SingleParams"]


def match(ref: FeatureSet | Scan, query: FeatureSet | Scan, method: str = "triad", *,
          predicted: Pose2D | Any = None, ref_scan: Scan | None = None,
          query_scan: Scan | None = None, **params: Any) -> MatchResult:
    """Match ``query`` against ``ref`` with the named matcher (see :func:`get_matcher`).

    ``predicted`` may be a :class:`~mcsmatch.geometry.Pose2D` or an ``(x, y, theta)`` sequence;
    ``ref_scan``/``query_scan`` (or Scan inputs) enable the sensor-model score.
    """
    return get_matcher(method, **params).match(ref, query, predicted=predicted,
                                               ref_scan=ref_scan, query_scan=query_scan)
