"""mcsmatch: distinctive place recognition in 2D laser scans by the geometry of their features.

Implements Bailey, Nebot, Rosenblatt and Durrant-Whyte, "Robust Distinctive Place Recognition for
Topological Maps" (2000): feature extraction (§3), the exhaustive triad matcher (§4), and the
maximal-common-subgraph matcher the paper proposed but never tested (§5).

The pipeline, one module per stage::

    scan.Scan -> extraction.extract_features -> FeatureSet -> matching (triad | mcs)
              -> pose.fit_rigid_transform -> MatchResult -> places (recognition along a run)
"""

from __future__ import annotations

import logging

from .association import AssociationGraph, AssociationParams, build_association_graph
from .clique import CliqueResult, max_clique
from .errors import (
    DeviceError,
    DeviceTimeout,
    LogFormatError,
    MapFormatError,
    MCSMatchError,
    ProtocolError,
    ScanError,
    SolverError,
)
from .extraction import ExtractionParams, extract_features
from .features import FeatureSet, PointKind
from .geometry import Pose2D, wrap_angle
from .map_association import match_to_map
from .matching import MATCHERS, MatchResult, get_matcher, match
from .scan import Scan

__version__ = "0.1.0"

logging.getLogger(__name__).addHandler(logging.NullHandler())

__all__ = [
    "__version__",
    "Scan",
    "FeatureSet",
    "PointKind",
    "Pose2D",
    "wrap_angle",
    "extract_features",
    "ExtractionParams",
    "MATCHERS",
    "MatchResult",
    "get_matcher",
    "match",
    "match_to_map",
    "AssociationGraph",
    "AssociationParams",
    "build_association_graph",
    "max_clique",
    "CliqueResult",
    "MCSMatchError",
    "ScanError",
    "LogFormatError",
    "MapFormatError",
    "DeviceError",
    "DeviceTimeout",
    "ProtocolError",
    "SolverError",
]
