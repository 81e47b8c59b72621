"""Place recognition with topological maps (§6-§7 of Bailey et al.), one job per module:

* :mod:`~mcsmatch.recognition.maps`: the map model (:class:`Place`, :class:`Edge`,
  :class:`TopologicalMap`) and its versioned JSON file format;
* :mod:`~mcsmatch.recognition.selection`: choosing places along a run (by hand, evenly, or by
  distinctiveness, §7);
* :mod:`~mcsmatch.recognition.candidates`: which places a scan is matched against (a small
  protocol: :class:`AllPlaces`, :class:`OdometryWindow`, the signature :class:`Shortlist`);
* :mod:`~mcsmatch.recognition.prediction`: odometry predictions of a scan's pose in a place
  (:func:`predicted_pose`, :class:`OdometryAnchor`);
* :mod:`~mcsmatch.recognition.gates`: acceptance gates as strategy objects (odometry, anchored,
  none, mutual);
* :mod:`~mcsmatch.recognition.submaps`: local submap (360°) places, the scans of a short stretch
  fused by odometry;
* :mod:`~mcsmatch.recognition.recogniser`: the :class:`Recogniser` tying map, matcher, candidates,
  gate and the sensor-model score, used by the sequential run, the evaluation and live capture;
  :meth:`Recogniser.query` ranks the places for a scan;
* :mod:`~mcsmatch.recognition.learning`: places that learn views from every visit (a confident
  recognition becomes a view of its place, :class:`ViewStore`).

Examples
--------
>>> from mcsmatch.matching import get_matcher
>>> from mcsmatch.synthetic import random_scene
>>> scene = random_scene(15, rng=3)
>>> tmap = TopologicalMap((Place("p0", 0, scene.ref),))
>>> [bool(pm) for pm in Recogniser(tmap, get_matcher("mcs"), gate="none").recognise(scene.query)]
[True]
"""

from __future__ import annotations

from .candidates import AllPlaces, CandidateSelector, OdometryWindow, Query, Shortlist
from .gates import (
    GATES,
    AnchoredGate,
    Gate,
    GateName,
    MutualGate,
    NoGate,
    OdometryGate,
    make_gate,
    mutual_validation,
    within_gate,
)
from .learning import LearnedView, LearnParams, ViewStore
from .maps import MAP_FORMAT, MAP_VERSION, Edge, Place, TopologicalMap
from .prediction import OdometryAnchor, predicted_pose
from .recogniser import DEFAULT_MIN_SCORE, Recogniser, match_places, recognise_run
from .results import PlaceMatch, RankedCandidate
from .selection import (
    Distinctiveness,
    choose_places,
    choose_places_evenly,
    distinctiveness,
    information_matrix,
    path_lengths,
)
from .submaps import fuse_features, submap_members

__all__ = [
    "MAP_FORMAT", "MAP_VERSION", "Place", "Edge", "TopologicalMap",
    "Distinctiveness", "distinctiveness", "information_matrix", "path_lengths",
    "choose_places_evenly", "choose_places",
    "Query", "CandidateSelector", "AllPlaces", "OdometryWindow", "Shortlist",
    "predicted_pose", "OdometryAnchor",
    "GateName", "GATES", "Gate", "NoGate", "OdometryGate", "AnchoredGate", "MutualGate",
    "make_gate", "within_gate", "mutual_validation",
    "PlaceMatch", "RankedCandidate", "Recogniser", "match_places", "recognise_run",
    "DEFAULT_MIN_SCORE", "fuse_features", "submap_members",
    "LearnParams", "LearnedView", "ViewStore",
]
