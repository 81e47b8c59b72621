"""mcsmatch: distinctive place recognition in 2D laser scans by the geometry of their features.

Implements Bailey, Nebot, Rosenblatt and Durrant-Whyte, "Robust Distinctive Place Recognition for
Topological Maps" (2000): feature extraction (§3), the exhaustive triad matcher (§4), and the
maximal-common-subgraph matcher the paper proposed but never tested (§5).

The pipeline, one module per stage::

    scan.Scan -> extraction.extract_features -> FeatureSet -> matching (triad | mcs | single)
              -> pose.fit_rigid_transform -> MatchResult -> scoring (sensor model)
              -> recognition (places of a map) | loops | localisation | detection

The stages' subpackages (``mcsmatch.io``, ``mcsmatch.recognition``, ``mcsmatch.loops``, ...)
and the entry points a notebook reaches for first (:func:`open_scans`, :func:`simulate_run`,
:class:`Recogniser`, :func:`find_loops`, ...) are attributes of the package too, imported on
first use so that ``import mcsmatch`` stays quick.
"""

import importlib as _importlib
import logging as _logging

from ._deadline import deadline_clock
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

_logging.getLogger(__name__).addHandler(_logging.NullHandler())

#: Subpackages and modules loaded on first attribute access (``mcsmatch.io.open_scans``).
_LAZY_MODULES = frozenset({
    "io", "recognition", "evaluation", "loops", "localisation", "detection", "objects",
    "scoring", "signature", "simulator", "devices", "parallel", "plotting",
})
#: Entry points loaded on first use: name -> module (relative to the package).
_LAZY_NAMES = {
    "open_scans": "io", "read_carmen": "io.carmen", "simulate_run": "simulator",
    "register_matcher": "matching.registry", "score_alignment": "scoring",
    "TopologicalMap": "recognition", "Recogniser": "recognition", "evaluate_run": "evaluation.run",
    "find_loops": "loops", "GlobalMap": "localisation", "Localiser": "localisation",
    "ModelDatabase": "objects", "detect_objects": "detection",
}


def __getattr__(name: str):
    if name in _LAZY_MODULES:
        return _importlib.import_module(f".{name}", __name__)
    if name in _LAZY_NAMES:
        value = getattr(_importlib.import_module(f".{_LAZY_NAMES[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(__all__) | _LAZY_MODULES)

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
    "deadline_clock",
    "MCSMatchError",
    "ScanError",
    "LogFormatError",
    "MapFormatError",
    "DeviceError",
    "DeviceTimeout",
    "ProtocolError",
    "SolverError",
    *_LAZY_NAMES,
]
