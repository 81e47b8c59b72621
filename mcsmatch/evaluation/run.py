"""Running an evaluation: every scan of a run against the places of a map, for every matcher.

:func:`evaluate_run` extracts the features once per scan, splits the scans in chunks over an
optional executor (anything with ``.submit`` or ``.map``), recognises each chunk with one
:class:`~mcsmatch.recognition.Recogniser` per matcher, and gathers the records in scan order, so
the results do not depend on the executor (only the timings do).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._deadline import call_on_clock, clock_name
from ..errors import MapFormatError, ScanError
from ..features import FeatureSet
from ..geometry import Pose2D
from ..pose import pose_error
from ..recognition import (
    GATES,
    GateName,
    OdometryAnchor,
    OdometryWindow,
    Recogniser,
    TopologicalMap,
)
from ..recognition.gates import within_gate
from ..recognition.recogniser import member_scans
from ..recognition.selection import path_lengths
from ..scan import Scan
from .metrics import Evaluation
from .records import TRUE_GATE, MatchRecord, record_from_match

logger = logging.getLogger(__name__)

__all__ = ["resolve_matchers", "extract_all", "evaluate_run", "run_tasks", "truth_pairs"]

_NAN = float("nan")


def truth_pairs(scans: Sequence[Scan], tmap: TopologicalMap, *, exclude_own: bool = True
                ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64],
                           NDArray[np.float64]]:
    """Every (scan, place) pair with ground truth on both sides, the denominator of recall.

    Returns ``(scan, place, distance, heading)``, each of shape ``(n_pairs,)``: scan and place
    indices, and the true distance (m) and absolute heading difference (rad) between them. With
    ``exclude_own``, a place's own scans (its defining scan and submap views,
    :func:`~mcsmatch.recognition.recogniser.member_scans`) are left out, as the evaluation never
    matches them. O(scans x places).
    """
    ps, pp, pd, ph = [], [], [], []
    for k, place in enumerate(tmap.places):
        if place.true_pose is None:
            continue
        members = set(member_scans(place)) if exclude_own else set()
        for i, s in enumerate(scans):
            if s.true_pose is None or i in members:
                continue
            rel = place.true_pose.inv() @ s.true_pose
            ps.append(i)
            pp.append(k)
            pd.append(rel.distance)
            ph.append(abs(rel.theta))
    return (np.array(ps, dtype=np.int64), np.array(pp, dtype=np.int64),
            np.array(pd, dtype=float), np.array(ph, dtype=float))


def resolve_matchers(matchers: Any, **params: Any) -> dict[str, Any]:
    """Matcher objects by name from a name, ``"all"``, a list of names/objects or a mapping.

    Names go through :func:`mcsmatch.matching.get_matcher` with ``params`` (e.g.
    ``min_matches=5``); ``"all"`` is every registered matcher.
    """
    from .. import matching

    if isinstance(matchers, Mapping):
        return dict(matchers)
    if isinstance(matchers, str):
        matchers = sorted(matching.MATCHERS) if matchers == "all" else [matchers]
    out: dict[str, Any] = {}
    for m in matchers:
        if isinstance(m, str):
            out[m] = matching.get_matcher(m, **dict(params))
        else:
            out[getattr(m, "name", type(m).__name__)] = m
    if not out:
        raise ValueError("no matcher given")
    return out


def _extract_chunk(args: tuple[list[Scan], Any]) -> list[FeatureSet]:
    scans, params = args
    from ..extraction import extract_features

    return [extract_features(s, params) for s in scans]


def _chunks(n: int, size: int) -> list[range]:
    return [range(i, min(n, i + size)) for i in range(0, n, size)]


def run_tasks(fn: Callable, tasks: list, executor: Any, on_done: Callable[[int], None]) -> list:
    """Run ``fn`` over ``tasks`` in order: in process, or through ``.submit`` / ``.map``.

    Tasks sent to an executor run on the caller's deadline clock
    (:func:`mcsmatch.deadline_clock`), whatever the executor's own threads or processes use, so
    that a run's answers do not depend on the executor.
    """
    if executor is None:
        out = []
        for k, t in enumerate(tasks):
            out.append(fn(t))
            on_done(k)
        return out
    fn = functools.partial(call_on_clock, clock_name(), fn)
    if hasattr(executor, "submit"):
        futures = [executor.submit(fn, t) for t in tasks]
        out = []
        for k, f in enumerate(futures):
            out.append(f.result())
            on_done(k)
        return out
    if hasattr(executor, "map"):
        out = []
        for k, r in enumerate(executor.map(fn, tasks)):
            out.append(r.result() if hasattr(r, "result") and callable(r.result) else r)
            on_done(k)
        return out
    raise TypeError("executor must have .submit or .map (concurrent.futures.Executor-like)")


def extract_all(scans: Sequence[Scan], *, params: Any = None, executor: Any = None,
                chunk_size: int = 64,
                progress: Callable[[int, int], None] | None = None) -> list[FeatureSet]:
    """Features of every scan (§3), once, optionally spread over an executor. O(total beams).

    ``progress(done, total)``, when given, is called with the number of scans done after each
    chunk of ``chunk_size`` scans.
    """
    ranges = _chunks(len(scans), chunk_size)
    tasks = [([scans[i] for i in r], params) for r in ranges]

    def on_done(k: int) -> None:
        if progress is not None:
            progress(ranges[k].stop, len(scans))

    parts = run_tasks(_extract_chunk, tasks, executor, on_done)
    return [f for part in parts for f in part]


def _strip_scans(tmap: TopologicalMap) -> TopologicalMap:
    """The map without the defining scans (smaller to ship to worker processes)."""
    places = tuple(dataclasses.replace(p, scan=None) for p in tmap.places)
    return TopologicalMap(places, tmap.edges, tmap.meta)


def _anchored_pass(records: Sequence[MatchRecord], scans: Sequence[Scan], tmap: TopologicalMap,
                   acceptance: Any, min_score: float | None = None) -> list[MatchRecord]:
    """Re-gate ungated records in run order with :class:`~mcsmatch.recognition.OdometryAnchor`.

    Scan by scan: predict every match from the last recognition, accept candidates inside the
    gate, then anchor on the accepted match with the most features (what
    :class:`~mcsmatch.recognition.AnchoredGate` does in a sequential run). O(records).
    """
    anchor = OdometryAnchor(tmap, path_lengths(scans))
    out: list[MatchRecord] = []
    k = 0
    while k < len(records):
        scan = records[k].scan
        group = []
        while k < len(records) and records[k].scan == scan:
            group.append(records[k])
            k += 1
        odom = scans[scan].odometry
        anchor.current = scan
        regated = []
        for r in group:
            pred = anchor.predict(tmap[r.place], odom)
            if pred is None or not r.has_pose:
                gd = ga = _NAN
                ok = pred is None
            else:
                T = Pose2D(r.x, r.y, r.theta)
                gd, ga = pose_error(T, pred)
                ok = within_gate(T, pred, acceptance.gate_distance, acceptance.gate_angle)
            # N and the score threshold; the matcher's chance test ran without the gate in the
            # workers (stricter than with it), so it is not applied here, as before
            accepted = bool(r.candidate and ok
                            and (min_score is None or r.score >= min_score))
            reason = r.reason
            if r.candidate and not ok:
                reason = f"outside the anchored odometry gate ({gd:.2f} m, {ga:.3f} rad)"
            nan = pred is None
            regated.append(dataclasses.replace(
                r, pred_x=_NAN if nan else pred.x, pred_y=_NAN if nan else pred.y,
                pred_theta=_NAN if nan else pred.theta, gate_distance=gd, gate_angle=ga,
                gate_ok=bool(ok), accepted=accepted, reason=reason))
        best = max((r for r in regated if r.accepted), key=lambda r: r.n_matched, default=None)
        if best is not None:
            anchor.update(best.place, Pose2D(best.x, best.y, best.theta), odom)
        out.extend(regated)
    return out


def _match_chunk(task: dict[str, Any]) -> dict[str, list[MatchRecord]]:
    """Worker: every scan of a chunk against the places, for every matcher (one
    :class:`~mcsmatch.recognition.Recogniser` each, the same set-up as a sequential run)."""
    tmap: TopologicalMap = task["tmap"]
    out: dict[str, list[MatchRecord]] = {name: [] for name in task["matchers"]}
    shortlist = None
    if task.get("shortlist"):
        from ..recognition import Shortlist

        shortlist = Shortlist(tmap, k=task["shortlist"])
    learned = task.get("learned")
    stores = {}
    if learned is not None:
        from ..recognition.learning import ViewStore

        stores = {name: ViewStore.from_state(learned[name], task["learn"])
                  for name in task["matchers"]}
    recognisers = {name: Recogniser(tmap, matcher, gate=task["gate"],
                                    window=None if shortlist else task["window"],
                                    candidates=shortlist, exclude_own=task["exclude_own"],
                                    min_score=task["min_score"], score=task["score"],
                                    distinct=task.get("distinct"), learn=stores.get(name),
                                    teach=False, refine=task.get("refine", False),
                                    rescue=task.get("rescue"), peak=task.get("peak"),
                                    view_check=task.get("view_check"),
                                    score_hypotheses=task.get("score_hypotheses", False))
                   for name, matcher in task["matchers"].items()}
    lengths = task.get("lengths") or [None] * len(task["indices"])
    for i, f, scan, true, length in zip(task["indices"], task["features"], task["scans"],
                                        task["true_poses"], lengths):
        for name, rec in recognisers.items():
            for pm in rec.recognise(f, odometry=scan.odometry, index=i,
                                    scan=scan if task["score"] else None, length=length):
                out[name].append(record_from_match(
                    name, i, tmap[pm.place_id], pm, f.n_features, true, rec.gate,
                    rec.matcher.acceptance, task["true_gate"]))
    return out


def evaluate_run(
    scans: Sequence[Scan],
    tmap: TopologicalMap,
    matchers: Any,
    *,
    gate: GateName = "odometry",
    window: float | None = None,
    see_radii: Sequence[float] = (1.0, 2.0),
    see_angle: float | None = None,
    true_gate: tuple[float, float] = TRUE_GATE,
    executor: Any = None,
    progress: Callable[[int, int], None] | None = None,
    features: Sequence[FeatureSet] | None = None,
    extraction_params: Any = None,
    exclude_own: bool = True,
    chunk_size: int = 32,
    log: str = "",
    min_score: float | None = None,
    score: bool = True,
    shortlist: int | None = None,
    distinct: Any = None,
    learn: Any = None,
    confirm: float | None = None,
    refine: bool | str = False,
    rescue: float | None = None,
    peak: float | None = None,
    view_check: float | None = None,
    score_hypotheses: bool = False,
) -> dict[str, Evaluation]:
    """Match every scan of a run against the places of a map and judge it by the ground truth.

    Parameters
    ----------
    scans : sequence of Scan
        The run; ``true_pose`` is the ground truth (scans without it are matched but unlabelled),
        ``odometry`` the prediction for the gate and the window.
    tmap : TopologicalMap
        The places (built from this run: ``place.scan_index`` is a position in ``scans``).
    matchers : str, sequence or mapping
        Matcher name(s), ``"all"``, matcher objects, or ``{name: matcher}``
        (see :func:`resolve_matchers`).
    gate : {"odometry", "anchored", "none", "mutual"}
        How matches are accepted beyond the matcher's ``N`` (see :mod:`mcsmatch.recognition.gates`).
        ``"anchored"`` matches in parallel without a gate, then applies the gate in run order,
        predicting from the last recognised place (:class:`~mcsmatch.recognition.OdometryAnchor`).
    window : float, optional
        Only places within this odometry-predicted distance (m) are tried; ``None``: all. The
        window always uses the raw odometry prediction (also with ``"anchored"``), so it must
        exceed the odometry drift.
    see_radii : sequence of float
        Radii (m) at which recall is reported (a scan sees a place within them).
    see_angle : float, optional
        Also require the true headings within this (rad) for "sees" (``None``: radius only).
    true_gate : (float, float)
        Ground-truth agreement for a true match (m, rad); default (0.4, 0.1) as in §6.
    executor : Executor-like, optional
        Anything with ``.submit`` (``concurrent.futures`` executors, a ``dask.distributed``
        Client) or ``.map``. Extraction and matching are split into chunks of ``chunk_size``
        scans; records are gathered in scan order, so the results do not depend on it (only the
        timings do).
    progress : callable, optional
        ``progress(done_scans, total_scans)`` after each chunk (the library never prints).
    features : sequence of FeatureSet, optional
        Features of every scan, if already extracted (otherwise extracted once here).
    exclude_own : bool
        Do not match a place's own scans (its defining scan and its submap views: trivial, the
        scan finds itself), nor count those pairs in recall; documented in every summary.
    min_score : float, optional
        Sensor-model acceptance: a match also needs this score (nats per beam in view) against
        the place's rays (:class:`~mcsmatch.recognition.Recogniser`). ``None``: no score test.
    score : bool
        Score every matched pose (the records carry ``score``, ``overlap``, ``hits``,
        ``conflicts``, and the summary a precision-recall curve over the score threshold). Costs
        tens of microseconds per match and ships the place scans to the workers.
    shortlist : int, optional
        Try only the ``shortlist`` places nearest by the global signature
        (:class:`~mcsmatch.recognition.Shortlist`) instead of every place or the window; pairs
        left out count as missed in recall, as the window's do.
    distinct : DistinctParams, optional
        The per-query distinctiveness rule (:mod:`mcsmatch.recognition.acceptance`): of the
        matches of one scan only the best-scoring one is accepted, when it beats the matches
        implying a pose elsewhere by a margin. ``None``: every match judged on its own.
    learn : LearnParams, optional
        Places learn views from every visit (:mod:`mcsmatch.recognition.learning`; needs
        ``distinct``). The run is then matched in rounds of ``learn.delay`` metres of path:
        the scans of one round are matched in parallel against the places with the views
        learned in the earlier rounds (a view serves queries at least ``delay`` metres of
        path later, so a round never needs its own), then their recognitions teach views in
        run order. The views learned, and so the records, do not depend on the executor.
        ``None``: places hold only their own visit's scans.
    confirm : float, optional
        A recognition is kept only when a scan within this many metres of path recognised the
        same place at the pose the local odometry predicts
        (:func:`mcsmatch.recognition.confirmation.confirmed`); applied to the accepted records
        after matching (learning, done during matching, uses the unconfirmed acceptance and
        its own stricter tests). ``None``: no confirmation.
    refine : bool or {"off", "band", "all"}
        Refine by ICP the poses that score just short of ``min_score`` (True, ``"band"``),
        or also those over it (``"all"``) (:class:`~mcsmatch.recognition.Recogniser`
        ``refine``; default False).
    rescue : float, optional
        Matches the matcher's chance test refused are taken when they score at least this
        (:class:`~mcsmatch.recognition.Recogniser` ``rescue``,
        :data:`~mcsmatch.recognition.recogniser.RESCUE_SCORE`); ``None``: not.
    peak : float, optional
        A recognised pose must score at least this much more than the pose moved 1 m along
        either axis of the scan (:class:`~mcsmatch.recognition.Recogniser` ``peak``,
        :data:`~mcsmatch.recognition.acceptance.PEAK_DROP`; needs ``min_score``); ``None``:
        no peak test.
    view_check : float, optional
        The views' veto: every view of the place overlapping the query must score at least
        this against a recognised pose on its own (:class:`~mcsmatch.recognition.Recogniser`
        ``view_check``, :data:`~mcsmatch.recognition.acceptance.VIEW_VETO_SCORE`; needs
        ``min_score``); ``None``: no veto.
    score_hypotheses : bool
        Every verified hypothesis of a match scored on the place's rays, the best kept
        (:class:`~mcsmatch.recognition.Recogniser` ``score_hypotheses``; the scans are scored
        with it, as with ``score``).
        Default False: the hypothesis with the most verified features.

    Returns
    -------
    dict of str to Evaluation
        One per matcher, in the order given.

    Notes
    -----
    Cost: O(scans * places * matcher cost); the place features are shipped once per chunk.
    """
    t0 = time.perf_counter()
    if gate not in GATES:
        raise ValueError(f"gate must be one of {GATES}, got {gate!r}")
    if chunk_size < 1:
        raise ValueError("chunk_size must be at least 1")
    if len(tmap) == 0:
        raise MapFormatError("the map has no places, so nothing can be recognised")
    if window is not None:
        OdometryWindow(window)  # a negative or non-finite window: ValueError before any work
    if shortlist is not None and (not isinstance(shortlist, int) or shortlist < 1):
        raise ValueError(f"the shortlist length must be an integer >= 1, got {shortlist!r}")
    if distinct is not None and gate == "anchored":
        raise ValueError("the distinctiveness rule judges the matches of one scan together; "
                         "the anchored gate re-gates them in run order: use one or the other")
    if shortlist is not None and window is not None:
        raise ValueError("give either a shortlist or an odometry window, not both")
    if confirm is not None and not (isinstance(confirm, (int, float)) and confirm >= 0
                                    and np.isfinite(confirm)):
        raise ValueError(f"confirm must be a finite distance >= 0 or None, got {confirm!r}")
    if learn is not None:
        from ..recognition.learning import LearnParams

        if not isinstance(learn, LearnParams):
            raise TypeError(f"learn must be a LearnParams or None, got {type(learn).__name__}")
        if distinct is None:
            raise ValueError("learning views needs the distinctiveness rule (distinct=...)")
        if not learn.delay > 0:
            raise ValueError("learning views in an evaluation needs LearnParams.delay > 0")
    resolved = resolve_matchers(matchers)
    n = len(scans)
    for p in tmap.places:
        if not exclude_own:
            continue
        if not -1 <= p.scan_index < n:
            raise ScanError(f"place {p.id!r} has scan index {p.scan_index} outside the run "
                            f"of {n} scans: was the map built from another run? (the library "
                            "call takes exclude_own=False for that)")
        if p.scan_index >= 0 and not _same_scan_pose(p, scans[p.scan_index]):
            raise ScanError(f"place {p.id!r} was not built from this run: its pose differs "
                            f"from that of scan {p.scan_index}; evaluate a map on the run it "
                            "was built from")
    t_ex = time.perf_counter()
    if features is None:
        features = extract_all(scans, params=extraction_params, executor=executor,
                               chunk_size=max(chunk_size, 64))
        extraction_seconds = time.perf_counter() - t_ex
    elif len(features) != n:
        raise ScanError(f"{len(features)} feature sets for {n} scans")
    else:
        extraction_seconds = _NAN  # extracted by the caller: not timed here
    # scoring several hypotheses needs the scans' rays too: without them the matcher would
    # search K cliques and keep the one with the most features
    need_score = bool(score or score_hypotheses or min_score is not None or distinct is not None)
    light = (tmap if need_score
             else _strip_scans(tmap))
    def task_of(r) -> dict[str, Any]:
        return {"indices": list(r), "features": [features[i] for i in r],
                "scans": [scans[i] for i in r],
                "true_poses": [scans[i].true_pose for i in r],
                "tmap": light, "exclude_own": exclude_own,
                "matchers": resolved, "gate": "none" if gate == "anchored" else gate,
                "window": window, "min_score": min_score, "shortlist": shortlist,
                "score": need_score,
                "distinct": distinct,
                "refine": refine if isinstance(refine, str) else bool(refine),
                "rescue": rescue, "peak": peak, "view_check": view_check,
                "score_hypotheses": bool(score_hypotheses),
                "true_gate": tuple(true_gate)}

    done = [0]
    if learn is None:
        chunks = _chunks(n, chunk_size)
        tasks = [task_of(r) for r in chunks]

        def on_done(k: int) -> None:
            done[0] += len(chunks[k])
            if progress is not None:
                progress(done[0], n)

        parts = run_tasks(_match_chunk, tasks, executor, on_done)
        learned_views = None
    else:
        parts, learned_views = _learning_rounds(scans, features, tmap, resolved, learn,
                                                chunk_size, task_of, executor, progress)
    ps, pp, pd, ph = truth_pairs(scans, tmap, exclude_own=exclude_own)
    run_seconds = time.perf_counter() - t0
    config = {"gate": gate, "window": window, "min_score": min_score, "shortlist": shortlist,
              "distinct": None if distinct is None else dataclasses.asdict(distinct),
              "learn": None if learn is None else dataclasses.asdict(learn),
              "confirm": confirm,
              "refine": refine if isinstance(refine, str) else bool(refine),
              "rescue": rescue, "peak": peak, "view_check": view_check,
              "score_hypotheses": bool(score_hypotheses), "see_radii": list(see_radii),
              "see_angle": see_angle, "true_gate": list(true_gate), "exclude_own": exclude_own,
              "chunk_size": chunk_size, "places": list(tmap.ids),
              "place_scans": list(tmap.scan_indices), "log": log}
    out: dict[str, Evaluation] = {}
    for name, matcher in resolved.items():
        records = tuple(r for part in parts for r in part[name])
        if gate == "anchored":
            records = tuple(_anchored_pass(records, scans, tmap, matcher.acceptance, min_score))
        if confirm is not None:
            records = tuple(_confirm_pass(records, scans, confirm))
        cfg = dict(config, matcher=name, acceptance=dataclasses.asdict(matcher.acceptance),
                   params=_params_of(matcher))
        if learned_views is not None:
            cfg["learned_views"] = [
                {"place": v.place_id, "scan": v.index, "x": v.T_place_view.x,
                 "y": v.T_place_view.y, "theta": v.T_place_view.theta, "score": v.score,
                 "margin": v.margin}
                for vs in learned_views[name].views.values() for v in vs]
        out[name] = Evaluation(
            matcher=name, records=records,
            pair_scan=ps, pair_place=pp, pair_distance=pd, pair_heading=ph,
            place_ids=tmap.ids, n_scans=n, min_matches=int(matcher.acceptance.min_matches),
            gate=gate, see_radii=tuple(float(r) for r in see_radii), see_angle=see_angle,
            run_seconds=run_seconds, extraction_seconds=extraction_seconds, log=log,
            config=cfg, min_score=min_score)
    logger.info("evaluated %d scans x %d places with %s in %.1f s", n, len(tmap),
                list(resolved), run_seconds)
    if gate in ("odometry", "anchored"):
        first = next(iter(out.values()))
        blind = first.summary_counts_without_prediction()
        if blind:
            logger.warning("%d of %d matches had no odometry prediction (scan or place without "
                           "odometry) and were accepted without the %s gate; consider gate "
                           "'mutual', or 'none' with a larger N", blind, len(first.records), gate)
    return out


def _confirm_pass(records: Sequence[MatchRecord], scans: Sequence[Scan], distance: float
                  ) -> list[MatchRecord]:
    """Un-accept the records no neighbouring scan confirms (:mod:`~mcsmatch.recognition.
    confirmation`). O(accepted records of a place within ``distance``)."""
    from ..recognition.confirmation import confirmed

    acc = [k for k, r in enumerate(records) if r.accepted and r.has_pose]
    blind = sum(1 for k in acc if scans[records[k].scan].odometry is None)
    if blind:
        warnings.warn(f"{blind} of {len(acc)} accepted recognitions come from scans without "
                      "odometry: confirmation cannot judge them and drops them (confirm=None "
                      "to recognise on the scans alone)", UserWarning, stacklevel=3)
    ok = confirmed([records[k].scan for k in acc], [records[k].place for k in acc],
                   [Pose2D(records[k].x, records[k].y, records[k].theta) for k in acc],
                   path_lengths(scans), [s.odometry for s in scans],  # never the truth
                   distance=distance)
    drop = {k for k, good in zip(acc, ok) if not good}
    reason = (f"not confirmed: no scan within {distance:g} m of path recognised the place at "
              "the pose the odometry between them predicts")
    return [dataclasses.replace(r, accepted=False, reason=reason) if k in drop else r
            for k, r in enumerate(records)]


def _learning_rounds(scans, features, tmap, resolved, learn, chunk_size, task_of, executor,
                     progress) -> tuple[list, dict]:
    """Match the run in rounds of ``learn.delay`` metres of path, teaching views in between.

    Round ``b`` holds the scans with path length in ``[b * delay, (b + 1) * delay)``; a view
    from a scan at ``L_j`` serves queries at ``L_i >= L_j + delay``, i.e. only later rounds,
    so the scans of a round are independent and go to the executor together (in pieces of at
    most ``chunk_size``, at least two pieces when the round has 8 scans or more). After each
    round the recognitions teach views (:meth:`Recogniser.teach_views` in run order, one
    :class:`~mcsmatch.recognition.learning.ViewStore` per matcher).
    """
    import math as _math

    from ..recognition.learning import ViewStore

    L = path_lengths(scans)
    n = len(scans)
    stores = {name: ViewStore(learn) for name in resolved}
    rounds: list[list[int]] = []
    for i in range(n):
        b = int(L[i] // learn.delay)
        if not rounds or b != rounds[-1][0]:
            rounds.append([b])
        rounds[-1].append(i)
    parts: list = []
    done = 0
    for rnd in rounds:
        idx = rnd[1:]
        size = min(chunk_size, max(4, _math.ceil(len(idx) / 2)))
        pieces = [idx[k:k + size] for k in range(0, len(idx), size)]
        tasks = []
        for piece in pieces:
            t = task_of(piece)
            t["learn"] = learn
            t["learned"] = {name: st.state() for name, st in stores.items()}
            t["lengths"] = [float(L[i]) for i in piece]
            tasks.append(t)
        got = run_tasks(_match_chunk, tasks, executor, lambda k: None)
        for part in got:
            for name in resolved:
                by_scan: dict[int, list[MatchRecord]] = {}
                for r in part[name]:
                    by_scan.setdefault(r.scan, []).append(r)
                fixed = []
                for i in sorted(by_scan):
                    for r in by_scan[i]:
                        if r.accepted and r.has_pose:
                            view = stores[name].consider(
                                tmap[r.place], Pose2D(r.x, r.y, r.theta), scans[i],
                                features[i], index=i, length=float(L[i]), score=r.score,
                                margin=r.margin)
                            if view is not None:
                                r = dataclasses.replace(r, learned=True)
                        fixed.append(r)
                part[name] = fixed
            parts.append(part)
        done += len(idx)
        if progress is not None:
            progress(done, n)
    return parts, stores


def _same_scan_pose(place, scan: Scan) -> bool:
    """Whether a place's recorded poses are those of ``scan`` (the map came from this run)."""
    for mine, theirs in ((place.true_pose, scan.true_pose), (place.odometry, scan.odometry)):
        if mine is not None and theirs is not None:
            return mine.isclose(theirs, atol=1e-6, atol_theta=1e-6)
    return True


def _params_of(matcher: Any) -> Any:
    p = getattr(matcher, "params", None)
    if p is not None and dataclasses.is_dataclass(p):
        return json.loads(json.dumps(dataclasses.asdict(p), default=str))
    return None

