"""The :class:`Recogniser`: one place where a map, a matcher, a candidate selector and a gate meet.

Every caller that recognises places goes through it: the sequential run (:func:`recognise_run`),
the evaluation's parallel workers (:func:`mcsmatch.evaluation.evaluate_run`) and live capture with
a map. :func:`match_places` is the one-scan form kept for existing callers.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from ..errors import MapFormatError, ScanError
from ..features import FeatureSet
from ..geometry import Pose2D
from ..scan import Scan
from .acceptance import DistinctParams, decide_distinct, implied_poses
from .candidates import AllPlaces, CandidateSelector, OdometryWindow, Query
from .gates import Gate, GateName, _CallerPrediction, make_gate
from .maps import Place, TopologicalMap, default_extractor
from .results import PlaceMatch, RankedCandidate

__all__ = ["DEFAULT_MIN_SCORE", "RESCUE_SCORE", "Recogniser", "match_places", "recognise_run",
           "member_scans"]


def _takes_scorer(matcher: Any) -> bool:
    """Whether ``matcher.match`` takes ``scorer=`` (:meth:`mcsmatch.matching.base.BaseMatcher.
    match`: the verified hypotheses scored by the caller, the best one kept). A matcher with its
    own ``match`` (``single``, plug-ins) is then scored on its one answer."""
    try:
        return "scorer" in inspect.signature(matcher.match).parameters
    except (TypeError, ValueError):
        return False


def member_scans(place: Place) -> tuple[int, ...]:
    """Run positions of the scans a place is made of: its own and its submap views' (``index``).

    >>> from mcsmatch.features import FeatureSet
    >>> f = FeatureSet.from_points([[1.0, 0.0], [0.0, 1.0], [2.0, 2.0]])
    >>> v = Scan.from_fov([1.0], index=7)
    >>> member_scans(Place("a", 5, f, views=((v, Pose2D()),)))
    (5, 7)
    """
    out = [place.scan_index]
    for scan, _ in place.views:
        i = getattr(scan, "index", -1)
        if i is not None and i >= 0 and i not in out:
            out.append(int(i))
    return tuple(out)

#: Default sensor-model acceptance where no odometry checks a recognition (``evaluate --gate
#: none``, ``mcsmatch recognise``): a matched pose must score at least this, in nats per beam in
#: view (:mod:`mcsmatch.scoring`; a perfect match scores 1.386, as many conflicts as hits 0).
#: Chosen from the precision-recall curves over the score threshold (docs/results.md, "Choosing
#: the score threshold"): the smallest threshold at which precision reaches 0.99 on the
#: simulated corridor and on the Intel log with single-scan places and the matchers' N = 3
#: (MCS: corridor 1.000 at recall 0.98, Intel 0.991 at recall 0.60; triad higher still); the
#: same value is then checked, not re-tuned, on the other logs, and it does **not** hold on all
#: of them: precision at 1.0 with the ``evaluate --gate none --shortlist 10`` defaults is 0.95
#: (mcs) and 0.94 (single) on seattle (0.99 needs 1.2 there), 0.996 (mcs) and 0.988 (triad) on
#: freiburg-101, 0.78 (mcs) on ACES and 0.77 on CSAIL (docs/results.md). A deployment that needs
#: precision 0.99 should calibrate it on its own building. :data:`mcsmatch.loops.DEFAULT_MIN_SCORE`
#: is the loop-closure counterpart (best candidate of a shortlist, scan to scan): a different
#: decision, so a different value.
DEFAULT_MIN_SCORE = 1.0
#: How far below ``min_score`` (nats per beam in view) a matched pose may score and still be
#: refined (``Recogniser(refine=True)``): 0.4, a third of a perfect match's score. Replayed on
#: ACES (``evaluate --gate none``), of the matches in 0.6-1.0 that refining lifts over 1.0, 7 in
#: 10 are true; below it a pose is seldom nearly right. ICP costs about 10 ms.
REFINE_BAND = 0.4
#: Sensor-model score (nats per beam in view) at which a match that the matcher's chance test
#: refused (``MatchResult.chance``: the verified count is what two unrelated scans of this
#: feature density give by chance) is taken as a candidate all the same
#: (``Recogniser(rescue=...)``, ``evaluate --rescue``): 1.2, 87 % of a perfect match's score.
#: The chance test judges the features alone; a pose whose beams agree with the place's rays
#: that well is evidence the features do not carry. Replayed on the records of ``evaluate
#: --gate none`` (every match with a pose that the chance test refused, labelled by the
#: ground truth; docs/results.md "Rescuing what the chance test refuses"): at 1.2 Intel true
#: 35 / false 0, ACES 16 / 2, CSAIL 23 / 0; at 1.1 Intel 61 / 3, ACES 26 / 11, CSAIL 34 / 1;
#: at 1.0 ACES 32 / 30. A rescued match still has to pass the distinctiveness rule.
RESCUE_SCORE = 1.2


class Recogniser:
    """Recognise the places of a map in scans (§4 step 5, §6).

    Parameters
    ----------
    tmap : TopologicalMap
    matcher : Matcher
        Any registered matcher (``matcher.match(ref, query, predicted=...)``, ``.acceptance``).
    gate : str or Gate
        ``"odometry"`` (default, the paper's), ``"anchored"``, ``"none"``, ``"mutual"``
        (:mod:`mcsmatch.recognition.gates`), or a :class:`~mcsmatch.recognition.gates.Gate`.
    candidates : CandidateSelector, optional
        Which places to try (default: all, or the odometry ``window``).
    window : float, optional
        Shorthand for ``candidates=OdometryWindow(window)`` (m).
    exclude_own : bool
        Do not match the scan at run position ``i`` against the places it is part of: defined by
        scan ``i`` (``place.scan_index == i``) or holding it as a submap view (a view's
        ``scan.index == i``; :func:`member_scans`): the map was built from this run, and a scan
        matched against a place that holds it finds itself.
    lengths : sequence of float, optional
        Path length of every scan of the run (for ``"anchored"``; :meth:`run` computes them).
    extractor : callable, optional
        ``Scan -> FeatureSet`` for :meth:`recognise_scan` (default
        :func:`mcsmatch.extraction.extract_features`).
    min_score : float, optional
        Sensor-model acceptance (issue 9): a recognition also needs a score of at least this
        (nats per beam in view, :mod:`mcsmatch.scoring`) of the matched pose against the place's
        rays. ``None`` (default here) does not test the score; a place without rays, or a query
        given without its scan, cannot pass a threshold. See :data:`DEFAULT_MIN_SCORE`.
    score : bool
        Score every matched pose when the rays are there (default True; the records then carry
        the score even when ``min_score`` is None).
    sensor : SensorModelParams, optional
        The sensor model of the score (its defaults by default).
    distinct : DistinctParams, optional
        The per-query distinctiveness rule (:mod:`mcsmatch.recognition.acceptance`): of the
        matches of one scan only the best-scoring one and those implying the same pose of the
        scan in the map frame (``place.pose @ T_place_scan`` within ``same_distance`` /
        ``same_angle``) are accepted, and only when the best beats every match implying a pose
        elsewhere by ``min_margin`` and has ``min_support`` corroborators. The competitors are
        every match with a pose that the matcher accepts (N, chance test) and that has a score,
        whatever ``min_score``; the accepted ones must also pass ``min_score`` and the gate.
        ``None`` (default here): every match is judged on its own, as before.
    learn : ViewStore or LearnParams, optional
        Places that learn views from every visit (:mod:`mcsmatch.recognition.learning`): a
        query at path length ``L`` is matched against each place with the views learned at
        least ``delay`` metres of path before it, and (with ``teach``) a confident recognition
        teaches its place a view. Needs the path lengths (``lengths``, or :meth:`run`, or the
        ``length=`` of :meth:`recognise`) and the distinctiveness rule (its margin). ``None``
        (default): places hold only their own visit's scans.
    teach : bool
        Whether :meth:`recognise` adds views to ``learn`` (default True; the evaluation's
        workers only read the views, the learning is done in run order by the caller).
    refine : bool or {"off", "band", "all"}
        A match the matcher accepts but whose score falls short of ``min_score`` by less than
        :data:`REFINE_BAND` gets its pose refined by ICP on the place's rays
        (:meth:`_refine`) and is scored again (True or ``"band"``; default False, ``"off"``).
        The features fix a pose to a few centimetres and a few hundredths of a radian; at 5-10
        m range such an error is enough to turn hits into conflicts under the sensor model's
        1 % range sigma. ``"all"`` also refines the matches already over ``min_score`` (the
        refined pose is kept only when it scores at least 0.02 better, as in the band): a pose
        a few centimetres and 0.1-0.2 rad off can score over the threshold and still be wrong
        (CSAIL's near misses, docs/results.md "Refining every pose").
    rescue : float, optional
        A match with a pose and at least N features that the matcher refused only because its
        chance test did (``MatchResult.chance``) is accepted by the matcher's side all the same
        when its score is at least this (nats per beam in view), and then judged like any
        other (``min_score``, the gate, the distinctiveness rule); its ``reason`` says so.
        ``None`` (default): the chance test stands. See :data:`RESCUE_SCORE`.
    peak : float, optional
        A match that passes ``min_score`` must also be a peak of the score: moved 1 m along
        either axis of the scan it must score at least this much less
        (:func:`~mcsmatch.recognition.acceptance.peak_drop`,
        :data:`~mcsmatch.recognition.acceptance.PEAK_DROP`); otherwise it is not accepted (it
        still competes as a rival in the distinctiveness rule) and its ``peaked`` is False.
        Needs ``min_score``. ``None`` (default): no peak test.
    view_check : float, optional
        The views' veto: a match that passes ``min_score`` (and the peak test) must not be
        contradicted by any one view of its place: every view overlapping the query by at
        least :data:`~mcsmatch.recognition.acceptance.VIEW_MIN_OVERLAP` must score at least
        this against the pose on its own
        (:func:`~mcsmatch.recognition.acceptance.worst_view_score`,
        :data:`~mcsmatch.recognition.acceptance.VIEW_VETO_SCORE`); otherwise it is not accepted
        (it still competes as a rival) and its ``viewed`` is False. Needs ``min_score``.
        ``None`` (default): no veto.
    score_hypotheses : bool
        Score every verified hypothesis of a match on the place's rays and keep the
        best-scoring one (seed 001 §III.B-E: every candidate transform scored, the best of each
        pair kept), instead of the one with the most verified features; the matcher's
        acceptance (N, the chance test) then judges that one. It needs the scan (scoring) and
        a matcher whose ``match`` takes ``scorer=``
        (:meth:`mcsmatch.matching.base.BaseMatcher.match`: ``mcs``, ``triad``); ``single``
        keeps its own choice. How many hypotheses there are is the matcher's (MCS:
        ``MCSParams.n_hypotheses``). Default False (the most verified features, as the paper).

    Examples
    --------
    >>> from mcsmatch.matching import get_matcher
    >>> from mcsmatch.synthetic import random_scene
    >>> scene = random_scene(15, rng=3)
    >>> m = TopologicalMap((Place("p0", 0, scene.ref),))
    >>> rec = Recogniser(m, get_matcher("triad"), gate="none")
    >>> [(pm.place_id, bool(pm)) for pm in rec.recognise(scene.query)]
    [('p0', True)]

    Raises
    ------
    MapFormatError
        When the map has no places (nothing could ever be recognised).
    TypeError, ValueError
        On a map that is not a TopologicalMap, an unknown gate, a negative or non-finite window.

    Notes
    -----
    O(candidates * matcher cost) per scan. Stateful only through the gate (``"anchored"``
    remembers the last recognition): call :meth:`reset` (or :meth:`run`) between runs.
    """

    def __init__(self, tmap: TopologicalMap, matcher: Any, *, gate: GateName | Gate = "odometry",
                 candidates: CandidateSelector | None = None, window: float | None = None,
                 exclude_own: bool = False, lengths: Sequence[float] | None = None,
                 extractor: Callable[[Scan], FeatureSet] | None = None,
                 min_score: float | None = None, score: bool = True,
                 sensor: Any = None, distinct: DistinctParams | None = None,
                 learn: Any = None, teach: bool = True, refine: bool | str = False,
                 rescue: float | None = None, peak: float | None = None,
                 view_check: float | None = None, score_hypotheses: bool = False) -> None:
        if not isinstance(tmap, TopologicalMap):
            raise TypeError(f"tmap must be a TopologicalMap, got {type(tmap).__name__}")
        if len(tmap) == 0:
            raise MapFormatError("the map has no places, so nothing can be recognised")
        if candidates is not None and window is not None:
            raise ValueError("give either candidates= or window=, not both")
        self.tmap = tmap
        self.matcher = matcher
        self.gate = make_gate(gate, tmap, lengths=lengths)
        self.candidates: CandidateSelector = candidates if candidates is not None else (
            OdometryWindow(window) if window is not None else AllPlaces())
        self.exclude_own = bool(exclude_own)
        self._own: dict[int, tuple[str, ...]] = {}
        if exclude_own:
            own: dict[int, list[str]] = {}
            for p in tmap.places:
                for i in member_scans(p):
                    own.setdefault(i, []).append(p.id)
            self._own = {k: tuple(v) for k, v in own.items()}
        self._extractor = extractor
        if min_score is not None and not (isinstance(min_score, (int, float))
                                          and math.isfinite(min_score)):
            raise ValueError(f"min_score must be a finite number or None, got {min_score!r}")
        self.min_score = None if min_score is None else float(min_score)
        self.score = bool(score) or self.min_score is not None or distinct is not None
        self.sensor = sensor
        if distinct is not None and not isinstance(distinct, DistinctParams):
            raise TypeError(f"distinct must be a DistinctParams or None, got "
                            f"{type(distinct).__name__}")
        self.distinct = distinct
        self._rays: dict[tuple[str, int], list] = {}
        self._points: dict[tuple[str, int], Any] = {}
        mode = {True: "band", False: "off", "on": "band"}.get(refine, refine)
        if mode not in ("off", "band", "all"):
            raise ValueError(f"refine must be a bool or 'off', 'band', 'all', got {refine!r}")
        self.refine = mode != "off"
        if rescue is not None and not (isinstance(rescue, (int, float))
                                       and math.isfinite(rescue)):
            raise ValueError(f"rescue must be a finite score or None, got {rescue!r}")
        self.rescue = None if rescue is None else float(rescue)
        if peak is not None and not (isinstance(peak, (int, float)) and math.isfinite(peak)):
            raise ValueError(f"peak must be a finite score drop or None, got {peak!r}")
        if peak is not None and self.min_score is None:
            raise ValueError("the peak test (peak=...) needs a score threshold (min_score=...)")
        self.peak = None if peak is None else float(peak)
        if view_check is not None and not (isinstance(view_check, (int, float))
                                           and math.isfinite(view_check)):
            raise ValueError(f"view_check must be a finite score or None, got {view_check!r}")
        if view_check is not None and self.min_score is None:
            raise ValueError("the views' veto (view_check=...) needs a score threshold "
                             "(min_score=...)")
        self.view_check = None if view_check is None else float(view_check)
        self.score = self.score or self.rescue is not None
        self.refine_all = mode == "all"
        from .learning import LearnParams, ViewStore

        if isinstance(learn, LearnParams):
            learn = ViewStore(learn)
        if learn is not None and not isinstance(learn, ViewStore):
            raise TypeError(f"learn must be a ViewStore, LearnParams or None, got "
                            f"{type(learn).__name__}")
        if learn is not None and distinct is None:
            raise ValueError("learning views needs the distinctiveness rule (distinct=...): "
                             "only a recognition with a margin over its rivals may teach")
        self.learn: ViewStore | None = learn
        self.teach = bool(teach)
        self.lengths = None if lengths is None else [float(v) for v in lengths]
        self.score_hypotheses = bool(score_hypotheses)
        self._takes_scorer = _takes_scorer(matcher)

    def __repr__(self) -> str:
        return (f"Recogniser({self.tmap!r}, {getattr(self.matcher, 'name', self.matcher)!r}, "
                f"gate={self.gate.name!r}, candidates={self.candidates!r})")

    def reset(self, scans: Sequence[Scan] | None = None) -> None:
        """Start a new run (the gate forgets its state)."""
        self.gate.begin_run(scans)

    def places_for(self, query: Query, exclude: Iterable[str] = ()) -> list[Place]:
        """The places the query would be matched against (candidates minus exclusions)."""
        skip = set(exclude)
        if query.index is not None:
            skip.update(self._own.get(query.index, ()))
        return self.candidates.select(self.tmap, query, frozenset(skip))

    def recognise(self, features: FeatureSet, *, odometry: Pose2D | None = None,
                  index: int | None = None, exclude: Iterable[str] = (),
                  scan: Scan | None = None, length: float | None = None) -> list[PlaceMatch]:
        """Match one scan's features against the candidate places and gate the results.

        Parameters
        ----------
        features : FeatureSet
            The scan's features (sensor frame).
        odometry : Pose2D, optional
            The scan's raw odometry, in the frame of the places' (same run).
        index : int, optional
            The scan's position in its run (own-place exclusion, the anchored gate).
        exclude : iterable of str
            Place ids not to try.
        scan : Scan, optional
            The scan itself (for candidate selectors that need it).
        length : float, optional
            The scan's path length (m) for learned views (default ``lengths[index]``).

        Returns
        -------
        list of PlaceMatch
            One per place tried, in the selector's order; ``[m for m in out if m]`` are the
            recognised places.
        """
        query = Query(features, odometry, index, scan)
        places = self.places_for(query, exclude)
        gate = self.gate
        gate.start(index)
        min_n = self.matcher.acceptance.min_matches
        q_image = None
        if (self.score or self.score_hypotheses) and scan is not None and scan.valid_mask.any():
            from ..scoring import RangeImage

            q_image = RangeImage(scan)
        if length is None and self.lengths is not None and index is not None \
                and 0 <= index < len(self.lengths):
            length = self.lengths[index]
        out: list[PlaceMatch] = []
        used: dict[str, Place] = {}
        for place in places:
            if self.learn is not None:
                place = self.learn.place_for(place, length)
            used[place.id] = place
            pred = gate.predict(place, odometry)
            extra = {}
            if (q_image is not None and self.score_hypotheses and self._takes_scorer
                    and self._rays_of(place)):
                # every verified hypothesis is scored on the place's rays, the best one kept
                extra["scorer"] = functools.partial(self._score_all, place, q_image)
            res = self.matcher.match(place.features, features,
                                     predicted=pred if gate.gives_prediction else None, **extra)
            candidate = res.T_ref_query is not None and res.n_matched >= min_n
            alignment = None
            if q_image is not None and res.T_ref_query is not None:
                alignment = res.score if res.score is not None else self._score(
                    place, q_image, res.T_ref_query)
                if (self.rescue is not None and alignment is not None and not res.accepted
                        and res.chance and res.n_matched >= min_n
                        and alignment.score >= self.rescue):
                    res = dataclasses.replace(res, accepted=True, reason=(
                        f"rescued by its score {alignment.score:.2f} >= {self.rescue:g} from: "
                        f"{res.reason}"))
                if (self.refine and alignment is not None and res.accepted
                        and self.min_score is not None
                        and self.min_score - REFINE_BAND <= alignment.score
                        and (self.refine_all or alignment.score < self.min_score)):
                    res, alignment = self._refine(place, scan, q_image, res, alignment)
            accepted = bool(res.accepted)
            if accepted and self.min_score is not None:
                accepted = alignment is not None and alignment.score >= self.min_score
            drop, peaked = math.nan, True
            if accepted and self.peak is not None:
                from .acceptance import peak_drop

                drop = peak_drop(self._rays_of(place), q_image, res.T_ref_query,
                                 sensor=self.sensor)
                peaked = accepted = drop >= self.peak
            worst, viewed = math.nan, True
            if accepted and self.view_check is not None:
                from .acceptance import worst_view_score

                worst = worst_view_score(self._rays_of(place), q_image, res.T_ref_query,
                                         sensor=self.sensor)
                viewed = accepted = worst >= self.view_check
            out.append(PlaceMatch(place.id, res, pred, candidate, accepted,
                                  alignment=alignment, peak=drop, peaked=peaked,
                                  worst_view=worst, viewed=viewed))
        out = gate.decide(out, self.tmap, self.matcher.acceptance)
        if self.distinct is not None:
            out = self._distinct(out, scan, used)
        if self.learn is not None and self.teach and scan is not None and length is not None:
            out = self.teach_views(out, scan, features, index=-1 if index is None else index,
                                   length=length)
        gate.observe(out, odometry)
        return out

    def teach_views(self, out: list[PlaceMatch], scan: Scan, features: FeatureSet, *,
                    index: int, length: float) -> list[PlaceMatch]:
        """Let the accepted matches of one scan teach their places a view
        (:meth:`~mcsmatch.recognition.learning.ViewStore.consider`); the matches that did are
        returned with ``learned=True``."""
        if self.learn is None:
            return out
        res = []
        for pm in out:
            if pm.accepted and pm.result.T_ref_query is not None:
                view = self.learn.consider(self.tmap[pm.place_id], pm.result.T_ref_query, scan,
                                           features, index=index, length=length,
                                           score=pm.score, margin=pm.margin,
                                           sensor=self.sensor)
                if view is not None:
                    pm = dataclasses.replace(pm, learned=True)
            res.append(pm)
        return res

    def _distinct(self, out: list[PlaceMatch], scan: Scan | None = None,
                  used: dict[str, Place] | None = None) -> list[PlaceMatch]:
        """Apply :attr:`distinct` to the matches of one scan (module ``acceptance``); with
        ``distinct.turned`` the best match's place fitted with the scan turned by pi is a rival
        too (:func:`~mcsmatch.recognition.acceptance.turned_score`; a query given without its
        scan cannot pass it)."""
        comp = [k for k, pm in enumerate(out)
                if pm.result.T_ref_query is not None and bool(pm.result.accepted)
                and math.isfinite(pm.score)]
        keep: set[int] = set()
        decision = None
        if comp:
            frames = [self.tmap[out[k].place_id].pose for k in comp]
            poses = implied_poses(frames, [out[k].result.T_ref_query for k in comp])
            decision = decide_distinct(poses, [out[k].score for k in comp], self.distinct)
            if self.distinct.alternatives:
                decision = self._alternatives_rival(decision, [out[k] for k in comp], frames,
                                                    poses)
            if decision.accepted and out[comp[decision.best]].accepted and self.distinct.turned:
                best = out[comp[decision.best]]
                place = (used or {}).get(best.place_id) or self.tmap[best.place_id]
                support = sum(1 for j in decision.same if j != decision.best
                              and out[comp[j]].accepted)
                decision = self._turned(decision, best, place, scan, support)
            if decision.accepted and out[comp[decision.best]].accepted:
                keep = {comp[j] for j in decision.same if out[comp[j]].accepted}
        same = set() if decision is None else {comp[j] for j in decision.same}
        res = []
        for k, pm in enumerate(out):
            if pm.accepted and k not in keep:
                pm = dataclasses.replace(pm, accepted=False, distinct=False)
            if k in same:
                pm = dataclasses.replace(pm, margin=float(decision.margin))
            res.append(pm)
        return res

    def _alternatives_rival(self, decision: Any, matches: list[PlaceMatch], frames: list,
                            poses: Any) -> Any:
        """With ``distinct.alternatives``: the decision with every scored alternative
        hypothesis of the competing matches
        (:attr:`~mcsmatch.matching.base.MatchResult.alternatives`, at least ``N`` verified
        features) that implies a pose elsewhere (beyond ``same_distance`` / ``same_angle`` of
        the best) as a rival: ``margin`` lowered to ``score - alternative`` when that is
        smaller, rejected below ``min_margin``. Each pair's answer is its best-scoring
        hypothesis, so the rivals' best-scoring ones compete: a place whose second clique
        explains the scan nearly as well as the best place's first is competition the largest
        clique alone would hide. An alternative never counts as support. O(alternatives)."""
        from ..geometry import wrap_angle

        if decision.best < 0:
            return decision
        p = self.distinct
        n_min = self.matcher.acceptance.min_matches
        bx, by, bt = (float(v) for v in np.asarray(poses)[decision.best])
        rival = -math.inf
        for frame, pm in zip(frames, matches):
            for T, n, score in pm.result.alternatives:
                if n < n_min or not math.isfinite(score) or score <= rival:
                    continue
                if frame is not None and math.isfinite(bx):  # unplaced: a rival, as in
                    P = frame @ T                              # decide_distinct
                    if (math.hypot(P.x - bx, P.y - by) <= p.same_distance
                            and abs(wrap_angle(P.theta - bt)) <= p.same_angle):
                        continue  # the same answer, not a rival
                rival = score
        if not math.isfinite(rival):
            return decision
        margin = min(decision.margin, decision.score - rival)
        return dataclasses.replace(decision, rival=max(decision.rival, rival), margin=margin,
                                   accepted=bool(decision.accepted and margin >= p.min_margin))

    def _turned(self, decision: Any, best: PlaceMatch, place: Place, scan: Scan | None,
                support: int = 0) -> Any:
        """The decision with the turned rival of the best match in ``place`` (as matched,
        learned views included): ``margin`` lowered to ``score - turned`` when that is smaller,
        rejected when ``score - turned`` is below ``min_margin``, or below
        ``turned_support_margin`` when ``support`` accepted matches corroborate the best one
        (:class:`~mcsmatch.recognition.acceptance.DistinctParams`)."""
        from .acceptance import turned_score

        turned = -math.inf
        if scan is not None and scan.valid_mask.any():
            rays = self._rays_of(place)
            if rays:
                turned = turned_score(rays, self._points_of(place), scan,
                                      best.result.T_ref_query, sensor=self.sensor)
        else:
            turned = math.inf
        over = decision.score - turned
        need = self.distinct.min_margin
        if support > 0 and self.distinct.turned_support_margin is not None:
            need = self.distinct.turned_support_margin
        margin = min(decision.margin, over)
        return dataclasses.replace(decision, rival=max(decision.rival, turned), margin=margin,
                                   accepted=bool(decision.accepted and over >= need))

    def _points_of(self, place: Place) -> Any:
        """The place's raw endpoints in its frame (cached)."""
        key = (place.id, len(place.rays))
        ref = self._points.get(key)
        if ref is None:
            parts = [T.apply(s.points()) for s, T in place.rays]
            ref = np.concatenate(parts) if parts else np.zeros((0, 2))
            self._points[key] = ref
        return ref

    def _rays_of(self, place: Place) -> list:
        """The place's range images with their poses (cached)."""
        from ..scoring import RangeImage

        key = (place.id, len(place.rays))
        rays = self._rays.get(key)
        if rays is None:
            rays = [(RangeImage(s), T) for s, T in place.rays if s.valid_mask.any()]
            self._rays[key] = rays
        return rays

    def _refine(self, place: Place, scan: Scan, q_image: Any, res: Any, alignment: Any
                ) -> tuple[Any, Any]:
        """ICP of the scan's endpoints on the place's, from the matched pose; the refined pose
        replaces it when it scores at least 0.02 better and moved at most 0.5 m / 0.35 rad (the
        rule of :func:`~mcsmatch.recognition.submaps.align_views`)."""
        from .submaps import icp_pose

        ref = self._points_of(place)
        T0 = res.T_ref_query
        T1 = icp_pose(ref, scan.points(), T0)
        if T1 is None:
            return res, alignment
        step = T0.inv() @ T1
        if step.distance > 0.5 or abs(step.theta) > 0.35:
            return res, alignment
        new = self._score(place, q_image, T1)
        if new is None or new.score < alignment.score + 0.02:
            return res, alignment
        return dataclasses.replace(res, T_ref_query=T1), new

    def _score_all(self, place: Place, q_image: Any, poses: Sequence[Pose2D]) -> list:
        """:meth:`_score` of each pose (the matcher's ``scorer``)."""
        return [self._score(place, q_image, T) for T in poses]

    def _score(self, place: Place, q_image: Any, T_place_query: Pose2D) -> Any:
        """Sensor-model score of a pose against the place's rays (cached range images)."""
        from ..scoring import score_views

        rays = self._rays_of(place)
        if not rays:
            return None
        return score_views(rays, q_image, T_place_query, self.sensor)

    def query(self, scan: Scan | FeatureSet, *, features: FeatureSet | None = None,
              odometry: Pose2D | None = None, index: int | None = None,
              exclude: Iterable[str] = (), k: int | None = None) -> list[RankedCandidate]:
        """The places ranked by how well the query matches them (seed 001, §III.B).

        Every candidate place is matched; each match with a pose becomes a
        :class:`~mcsmatch.recognition.RankedCandidate` ``(place, T_place_query, score,
        n_matched, accepted)``, sorted by score (best first; unscored last, then by features
        matched). ``k`` keeps the best ``k``. A :class:`~mcsmatch.scan.Scan` is scored with its
        rays (its ``features`` extracted unless given); a bare FeatureSet gives NaN scores
        (ranked by features matched). ``odometry`` defaults to the scan's.

        Examples
        --------
        >>> from mcsmatch.matching import get_matcher
        >>> from mcsmatch.synthetic import random_scene
        >>> a, b = random_scene(15, rng=3), random_scene(15, rng=4)
        >>> m = TopologicalMap((Place("a", 0, a.ref), Place("b", 1, b.ref)))
        >>> best = Recogniser(m, get_matcher("mcs"), gate="none").query(a.query)[0]
        >>> best.place.id, best.n_matched
        ('a', 8)
        """
        if isinstance(scan, Scan):
            if features is None:
                features = (self._extractor or default_extractor())(scan)
            pms = self.recognise(features, odometry=scan.odometry if odometry is None
                                 else odometry, index=index, exclude=exclude, scan=scan)
        else:
            pms = self.recognise(scan, odometry=odometry, index=index, exclude=exclude)
        return self.rank(pms, k)

    def rank(self, pms: Sequence[PlaceMatch], k: int | None = None) -> list[RankedCandidate]:
        """The matches of one scan (:meth:`recognise`) with a pose, as
        :class:`~mcsmatch.recognition.RankedCandidate`, best score first (unscored last, then
        by features matched); ``k`` keeps the best ``k``."""
        ranked = [RankedCandidate(self.tmap[pm.place_id], pm.result.T_ref_query, pm.score,
                                  int(pm.result.n_matched), bool(pm.accepted), pm)
                  for pm in pms if pm.result.T_ref_query is not None]
        ranked.sort(key=lambda c: (-c.score if math.isfinite(c.score) else math.inf,
                                   -c.n_matched))
        return ranked if k is None else ranked[:k]

    def recognise_scan(self, scan: Scan, *, index: int | None = None,
                       exclude: Iterable[str] = ()) -> list[PlaceMatch]:
        """:meth:`recognise` from a scan: features extracted, the scan's own odometry."""
        extract = self._extractor or default_extractor()
        return self.recognise(extract(scan), odometry=scan.odometry, index=index,
                              exclude=exclude, scan=scan)

    def run(self, scans: Sequence[Scan], features: Sequence[FeatureSet] | None = None
            ) -> list[list[PlaceMatch]]:
        """Recognise places along a whole run, scan by scan in run order (:meth:`reset` first).

        ``features`` (one per scan) are extracted when absent. Returns one list of
        :class:`PlaceMatch` per scan.
        """
        if features is None:
            extract = self._extractor or default_extractor()
            features = [extract(s) for s in scans]
        if len(features) != len(scans):
            raise ScanError(f"{len(features)} feature sets for {len(scans)} scans")
        self.reset(scans)
        lengths = None
        if self.learn is not None:
            from .selection import path_lengths

            lengths = path_lengths(scans)
        return [self.recognise(f, odometry=s.odometry, index=i, scan=s,
                               length=None if lengths is None else float(lengths[i]))
                for i, (s, f) in enumerate(zip(scans, features))]


def match_places(
    features: FeatureSet,
    tmap: TopologicalMap,
    matcher: Any,
    *,
    odometry: Pose2D | None = None,
    gate: GateName | Gate = "odometry",
    window: float | None = None,
    exclude: Iterable[str] = (),
    predict: Callable[[Place, Pose2D | None], Pose2D | None] | None = None,
) -> list[PlaceMatch]:
    """Match one scan's features against the places of a map (§4 step 5, §6).

    The one-call form of :meth:`Recogniser.recognise` (a fresh recogniser, so a stateful gate
    starts empty: ``"anchored"`` is then the odometry gate).

    Parameters
    ----------
    features : FeatureSet
        The scan's features (sensor frame).
    tmap : TopologicalMap
    matcher : Matcher
    odometry : Pose2D, optional
        The scan's raw odometry, in the same frame as the places' (same run).
    gate : {"odometry", "anchored", "none", "mutual"} or Gate
        See :mod:`mcsmatch.recognition.gates`. ``"odometry"`` needs odometry on the scan and the
        place; a place without a prediction is matched without the gate.
    window : float, optional
        Only places whose raw-odometry-predicted distance from the scan is at most this (m) are
        tried (places without a prediction are always tried). ``None`` tries every place.
    exclude : iterable of str
        Place ids not to try (e.g. the place defined by this very scan).
    predict : callable, optional
        ``predict(place, odometry) -> T_place_scan`` replacing the gate's prediction (e.g.
        :meth:`~mcsmatch.recognition.prediction.OdometryAnchor.predict`).

    Returns
    -------
    list of PlaceMatch
        One per place tried, in map order. O(places * matcher cost).
    """
    g = make_gate(gate, tmap)
    if predict is not None:
        g = _CallerPrediction(g, predict)
    return Recogniser(tmap, matcher, gate=g, window=window).recognise(
        features, odometry=odometry, exclude=exclude)


def recognise_run(
    scans: Sequence[Scan],
    tmap: TopologicalMap,
    matcher: Any,
    *,
    features: Sequence[FeatureSet] | None = None,
    gate: GateName | Gate = "odometry",
    window: float | None = None,
    exclude_own: bool = True,
) -> list[list[PlaceMatch]]:
    """Recognise places along a run, sequentially: :meth:`Recogniser.run`.

    ``features`` (one per scan) are extracted once when absent. With ``exclude_own`` the place
    defined by scan ``i`` (``place.scan_index == i``) is not matched against scan ``i``; this
    assumes the map was built from this run. For evaluation against ground truth and parallel
    runs use :func:`mcsmatch.evaluation.evaluate_run`.
    """
    rec = Recogniser(tmap, matcher, gate=gate, window=window, exclude_own=exclude_own)
    return rec.run(scans, features)
