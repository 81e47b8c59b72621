"""Places that learn views from every visit (issue 9): a confident recognition becomes a view.

A place holds the scans of its own visit (a submap, :mod:`mcsmatch.recognition.submaps`). A
180° laser that comes back facing another way shares little with those scans, so the place
cannot be recognised from there, although the run may well have seen the place from that
direction on an earlier visit. Seed 001 (§III.A) makes 360° scans by turning the robot; here a
place **learns** the view instead: a scan recognised very confidently as the place (from 60° or
more away from every view the place holds, say) is registered onto the place and kept as one
more view, with its features fused into the place's and its rays used by the sensor-model score.
Later queries can then be recognised through it.

The rules (one :class:`LearnParams`):

* **causal**: a view learned from the scan at path length ``L_j`` serves a query at ``L_i``
  only when ``L_j <= L_i - delay`` (5 m): the query's own approach never counts, exactly the
  rule of the recall bound (:func:`mcsmatch.evaluation.bound.recall_bound`);
* **very likely right**: only a recognition that was accepted, scores at least ``min_score``
  and beats every candidate implying a pose elsewhere by ``min_margin``
  (:mod:`mcsmatch.recognition.acceptance`) teaches; both are stricter than acceptance, because
  a wrong view would go on to teach wrong recognitions;
* **adds something**: the view lies within ``radius`` of the place frame and faces at least
  ``min_turn`` away from every view the place holds (submap views and learned ones), at most
  ``max_views`` learned views per place;
* **agrees with the place's geometry**: its endpoints are registered onto the place's
  (:func:`~mcsmatch.recognition.submaps.icp_pose` from the recognised pose); the registration
  must move the pose by at most ``max_shift`` / ``max_turn`` (a larger step means the matched
  pose and the geometry disagree), and the sensor-model score of the registered pose against
  the place's rays must still be at least ``min_score``.

:class:`ViewStore` holds the learned views of a run, decides (:meth:`ViewStore.consider`) and
builds the place a query at a given path length sees (:meth:`ViewStore.place_for`). Decisions
are made in run order, one scan after the other, so a sequential run
(:meth:`~mcsmatch.recognition.Recogniser.run`) and the evaluation's parallel rounds
(:func:`mcsmatch.evaluation.evaluate_run`) learn the same views.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..features import FeatureSet
from ..geometry import Pose2D, wrap_angle
from ..scan import Scan
from .maps import Place

__all__ = ["LEARN_DELAY", "LEARN_MIN_SCORE", "LEARN_MIN_MARGIN", "LearnParams", "LearnedView",
           "ViewStore"]

#: Path (m) between the scan a view is learned from and the first query it serves: 5 m, the
#: ``before`` of the issue's recall bound (the query's own approach is not a view of the place).
LEARN_DELAY = 5.0
#: Score (nats per beam in view) a recognition needs to teach a view: 1.1, above the acceptance
#: threshold (:data:`~mcsmatch.recognition.DEFAULT_MIN_SCORE`, 1.0) by about the spread of the
#: scores of true recognitions' poses (0.1), so that a borderline recognition does not teach.
LEARN_MIN_SCORE = 1.1
#: Margin (nats per beam in view) over the best rival needed to teach: 0.7, above the
#: acceptance margin (:data:`~mcsmatch.recognition.acceptance.DEFAULT_MIN_MARGIN`, 0.5), the
#: value from which precision stopped rising on Intel, ACES and CSAIL (docs/results.md).
LEARN_MIN_MARGIN = 0.7


@dataclass(frozen=True, slots=True)
class LearnParams:
    """When a recognition teaches its place a view (module docstring).

    Attributes
    ----------
    delay : float
        Path (m) between the learned scan and the queries it serves, 5 m.
    min_score, min_margin : float
        Score and distinctiveness margin the recognition needs (nats per beam in view).
    radius : float
        The view's position in the place frame within this (m): 2 m, twice the recall radius,
        so that the view sees what a query within 1 m of the place sees.
    min_turn : float
        Heading (rad) the view must add over every view held: 60°, the submap views' rule
        (:data:`~mcsmatch.recognition.submaps.SUBMAP_MIN_TURN`).
    max_views : int
        Learned views per place at most: 6, the submap cap (360° at 60° steps).
    max_shift, max_turn : float
        Largest registration step (m, rad) that still counts as agreement: 0.3 m and 0.1 rad,
        the ground-truth gate of a correct recognition (0.4 m, 0.1 rad) less a margin: a
        recognition that far off is wrong by the evaluation's own rule.
    """

    delay: float = LEARN_DELAY
    min_score: float = LEARN_MIN_SCORE
    min_margin: float = LEARN_MIN_MARGIN
    radius: float = 2.0
    min_turn: float = math.radians(60.0)
    max_views: int = 6
    max_shift: float = 0.3
    max_turn: float = 0.1

    def __post_init__(self) -> None:
        for name in ("delay", "min_score", "min_margin", "radius", "min_turn", "max_shift",
                     "max_turn"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"LearnParams.{name} must be a finite number, got {v!r}")
        for name in ("delay", "radius", "min_turn", "max_shift", "max_turn"):
            if getattr(self, name) < 0:
                raise ValueError(f"LearnParams.{name} must be >= 0")
        if not isinstance(self.max_views, int) or self.max_views < 1:
            raise ValueError(f"LearnParams.max_views must be an integer >= 1, "
                             f"got {self.max_views!r}")


@dataclass(frozen=True, eq=False, slots=True)
class LearnedView:
    """One view a place learned: the scan, its features, its pose in the place frame.

    Attributes
    ----------
    place_id : str
    index : int
        The scan's position in its run.
    length : float
        Its path length (m), for the causal rule.
    scan : Scan
    features : FeatureSet
        In the scan's own frame.
    T_place_view : Pose2D
        Registered pose of the scan in the place frame (m, rad).
    score, margin : float
        The teaching recognition's score and margin (nats per beam in view).
    """

    place_id: str
    index: int
    length: float
    scan: Scan
    features: FeatureSet
    T_place_view: Pose2D
    score: float
    margin: float


class ViewStore:
    """The views learned along a run, per place, in the order they were learned.

    Parameters
    ----------
    params : LearnParams, optional

    Notes
    -----
    :meth:`place_for` fuses the features of the admissible views once per (place, number of
    views) and caches it: O(F^2) per new view (:func:`~mcsmatch.recognition.submaps.
    fuse_features`). :meth:`consider` costs one ICP and two scores (milliseconds).
    """

    def __init__(self, params: LearnParams | None = None) -> None:
        if params is not None and not isinstance(params, LearnParams):
            raise TypeError(f"params must be a LearnParams, got {type(params).__name__}")
        self.params = params or LearnParams()
        self.views: dict[str, list[LearnedView]] = {}
        self._cache: dict[tuple[str, int], Place] = {}

    def __len__(self) -> int:
        return sum(len(v) for v in self.views.values())

    def __repr__(self) -> str:
        return f"ViewStore({len(self)} views in {len(self.views)} places)"

    def state(self) -> dict[str, tuple[LearnedView, ...]]:
        """The learned views (picklable, for worker processes): ``{place_id: views}``."""
        return {k: tuple(v) for k, v in self.views.items()}

    @classmethod
    def from_state(cls, state: dict[str, Sequence[LearnedView]],
                   params: LearnParams | None = None) -> ViewStore:
        store = cls(params)
        store.views = {k: list(v) for k, v in state.items()}
        return store

    def admissible(self, place_id: str, length: float | None) -> int:
        """How many of the place's learned views a query at path length ``length`` may use
        (those learned at least ``delay`` metres of path before it; none without a length)."""
        views = self.views.get(place_id)
        if not views or length is None or not math.isfinite(length):
            return 0
        limit = float(length) - self.params.delay
        return sum(1 for v in views if v.length <= limit)

    def place_for(self, place: Place, length: float | None) -> Place:
        """The place as a query at path length ``length`` sees it: its own views plus the
        admissible learned ones (features fused, rays appended). The place itself when none."""
        k = self.admissible(place.id, length)
        if k == 0:
            return place
        key = (place.id, k)
        out = self._cache.get(key)
        if out is None:
            from .submaps import fuse_features

            learned = [v for v in self.views[place.id] if v.length <= float(length)
                       - self.params.delay][:k]
            feats = fuse_features([(place.features, Pose2D.identity())]
                                  + [(v.features, v.T_place_view) for v in learned])
            rays = tuple(place.rays) + tuple((v.scan, v.T_place_view) for v in learned)
            out = dataclasses.replace(place, features=feats, views=rays)
            self._cache[key] = out
        return out

    def _held(self, place: Place) -> tuple[list[tuple[Scan, Pose2D]], list[float]]:
        rays = list(place.rays) + [(v.scan, v.T_place_view) for v in self.views.get(place.id, ())]
        return rays, [T.theta for _, T in rays]

    def consider(self, place: Place, T_place_scan: Pose2D, scan: Scan, features: FeatureSet, *,
                 index: int, length: float, score: float, margin: float,
                 sensor: Any = None) -> LearnedView | None:
        """Learn ``scan`` as a view of ``place`` if the recognition qualifies (module docstring).

        Parameters
        ----------
        place : Place
            The map's place (its own views; the learned ones are added here).
        T_place_scan : Pose2D
            The recognised pose of the scan in the place frame.
        scan, features : Scan, FeatureSet
        index, length : int, float
            The scan's run position and path length (m).
        score, margin : float
            The recognition's sensor-model score and distinctiveness margin.

        Returns
        -------
        LearnedView or None
            The view learned (also stored), or None.
        """
        from ..scoring import RangeImage, score_views
        from .submaps import icp_pose

        p = self.params
        if T_place_scan is None or not (math.isfinite(score) and math.isfinite(margin)):
            return None
        if score < p.min_score or margin < p.min_margin:
            return None
        if T_place_scan.distance > p.radius or len(self.views.get(place.id, ())) >= p.max_views:
            return None
        rays, headings = self._held(place)
        if not rays or not scan.valid_mask.any():
            return None
        if any(abs(float(wrap_angle(T_place_scan.theta - h))) < p.min_turn for h in headings):
            return None
        ref = np.concatenate([T.apply(s.points()) for s, T in rays])
        T_new = icp_pose(ref, scan.points(), T_place_scan)
        if T_new is None:
            return None
        step = T_place_scan.inv() @ T_new
        if step.distance > p.max_shift or abs(step.theta) > p.max_turn:
            return None
        images = [(RangeImage(s), T) for s, T in rays if s.valid_mask.any()]
        q = RangeImage(scan)
        s_new = score_views(images, q, T_new, sensor).score
        s_old = score_views(images, q, T_place_scan, sensor).score
        T = T_new if s_new >= s_old else T_place_scan
        if max(s_new, s_old) < p.min_score:
            return None
        if any(abs(float(wrap_angle(T.theta - h))) < p.min_turn for h in headings):
            return None
        view = LearnedView(place.id, int(index), float(length), scan, features, T,
                           float(score), float(margin))
        self.views.setdefault(place.id, []).append(view)
        return view
