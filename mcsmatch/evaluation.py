"""Place recognition evaluated against ground truth along a run (§6 of Bailey et al.).

The paper matched every scan of a run against six places and judged each match by the corrected
(SLAM) poses: a match is **true** when its relative pose agrees with the ground-truth relative pose
within the gate (0.4 m, 0.1 rad), **false** otherwise (Figure 9 shows a false match 1.8 m off).
This module does the same for any run whose scans carry ``true_pose`` (CARMEN corrected logs, the
simulator), for any registered matcher, and measures:

* **precision**: true accepted matches over accepted matches (matches whose truth is unknown are
  left out);
* **recall at r**: over every (scan, place) pair whose true poses lie within ``r`` metres (the scan
  "sees" the place; optionally also within ``see_angle`` of heading), the fraction with a true
  accepted match. Pairs skipped by the odometry window count as missed. The place's own scan is
  excluded from every count (matching a scan with itself is trivial);
* **false-match rate by the number of matched features** (Figure 12): over every candidate (a
  pose with at least 3 verified features, before any gate), the fraction that is false;
* the **precision-recall curve over the acceptance threshold** ``N`` (minimum matched features),
  **recall versus distance** between the scan and the place, and the Figure 10/11 histograms of
  the distance discrepancy inside and outside the gate;
* time per match (median, 95th percentile) and the whole run's time.

:func:`evaluate_run` runs it (features extracted once per scan, work split in chunks of scans over
an optional executor), :func:`write_results` writes figures, a CSV of every match, a JSON summary
and the configuration. :func:`bench_matchers` is the synthetic speed-versus-features and
false-match-versus-outlier-ratio harness.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import math
import os
import platform
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import ScanError
from .features import FeatureSet
from .geometry import Pose2D, wrap_angle
from .places import Gate, OdometryAnchor, TopologicalMap, match_places
from .scan import Scan

logger = logging.getLogger(__name__)

__all__ = [
    "TRUE_GATE",
    "MatchRecord",
    "Evaluation",
    "label_match",
    "resolve_matchers",
    "extract_all",
    "evaluate_run",
    "write_results",
    "bench_matchers",
    "write_bench",
]

#: Default ground-truth gate (m, rad): a match is true within it (§6).
TRUE_GATE = (0.4, 0.1)

_NAN = float("nan")


# --------------------------------------------------------------------------------------------
# ground truth
# --------------------------------------------------------------------------------------------
def label_match(T_place_scan: Pose2D | None, place_true: Pose2D | None, scan_true: Pose2D | None,
                *, gate_distance: float = TRUE_GATE[0],
                gate_angle: float = TRUE_GATE[1]) -> bool | None:
    """Whether a match is true: its relative pose agrees with the ground-truth relative pose.

    Parameters
    ----------
    T_place_scan : Pose2D or None
        The matched pose of the scan in the place's frame (``MatchResult.T_ref_query``).
    place_true, scan_true : Pose2D or None
        Ground-truth world poses ``T_world_place``, ``T_world_scan``.
    gate_distance, gate_angle : float
        Agreement needed: ``|t_matched - t_true| <= gate_distance`` (m) and
        ``|wrap(theta_matched - theta_true)| <= gate_angle`` (rad). Default 0.4 m, 0.1 rad (§6).

    Returns
    -------
    bool or None
        ``None`` when the match has no pose or either ground-truth pose is missing.

    Examples
    --------
    >>> place, scan = Pose2D(1.0, 2.0, 0.5), Pose2D(2.0, 2.5, 0.6)
    >>> truth = place.inv() @ scan
    >>> label_match(truth, place, scan), label_match(truth @ Pose2D(1.8, 0, 0), place, scan)
    (True, False)
    >>> label_match(truth, None, scan) is None
    True
    """
    if T_place_scan is None or place_true is None or scan_true is None:
        return None
    truth = place_true.inv() @ scan_true
    d = math.hypot(T_place_scan.x - truth.x, T_place_scan.y - truth.y)
    a = abs(float(wrap_angle(T_place_scan.theta - truth.theta)))
    return bool(d <= gate_distance and a <= gate_angle)


# --------------------------------------------------------------------------------------------
# records
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class MatchRecord:
    """One scan matched against one place (a row of ``matches.csv``).

    Poses are the scan's pose in the place frame (m, rad); NaN where unknown. ``error_*`` compare
    the matched pose with the ground truth, ``gate_*`` with the odometry prediction.
    ``label`` is ``"true"``, ``"false"`` or ``"unknown"`` (no ground truth) for a match with a
    pose, ``""`` without one. ``gate_ok`` says whether the chosen gate passes (always True with
    ``gate="none"``; the mutual validation with ``gate="mutual"``).
    """

    matcher: str
    scan: int
    place: str
    place_scan: int
    n_scan_features: int
    n_place_features: int
    n_matched: int
    has_pose: bool
    candidate: bool
    accepted: bool
    gate_ok: bool
    label: str
    x: float
    y: float
    theta: float
    pred_x: float
    pred_y: float
    pred_theta: float
    true_x: float
    true_y: float
    true_theta: float
    true_distance: float
    error_distance: float
    error_angle: float
    gate_distance: float
    gate_angle: float
    match_ms: float
    optimal: bool
    reason: str

    def key(self) -> tuple:
        """Every field but the timing (NaN as None, so keys compare equal): what must not
        change between runs (``--jobs``)."""
        vals = (getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "match_ms")
        return tuple(None if isinstance(v, float) and math.isnan(v) else v for v in vals)


_FIELDS = tuple(f.name for f in dataclasses.fields(MatchRecord))


def _record(matcher: str, scan_index: int, place, pm, n_scan_features: int,
            scan_true: Pose2D | None, gate: str, acceptance, true_gate) -> MatchRecord:
    res = pm.result
    T = res.T_ref_query
    pred = pm.predicted
    truth = None
    if place.true_pose is not None and scan_true is not None:
        truth = place.true_pose.inv() @ scan_true
    lab = label_match(T, place.true_pose, scan_true, gate_distance=true_gate[0],
                      gate_angle=true_gate[1])
    label = "" if T is None else ("unknown" if lab is None else ("true" if lab else "false"))
    err_d = err_a = gate_d = gate_a = _NAN
    if T is not None and truth is not None:
        err_d = math.hypot(T.x - truth.x, T.y - truth.y)
        err_a = abs(float(wrap_angle(T.theta - truth.theta)))
    if T is not None and pred is not None:
        gate_d = math.hypot(T.x - pred.x, T.y - pred.y)
        gate_a = abs(float(wrap_angle(T.theta - pred.theta)))
    if gate == "odometry":
        gate_ok = pred is None or (gate_d <= acceptance.gate_distance
                                   and gate_a <= acceptance.gate_angle)
    elif gate == "mutual":
        gate_ok = bool(pm.accepted)
    else:
        gate_ok = True
    return MatchRecord(
        matcher=matcher, scan=scan_index, place=place.id, place_scan=place.scan_index,
        n_scan_features=n_scan_features, n_place_features=place.features.n_features,
        n_matched=int(res.n_matched), has_pose=T is not None, candidate=bool(pm.candidate),
        accepted=bool(pm.accepted), gate_ok=bool(gate_ok), label=label,
        x=_NAN if T is None else T.x, y=_NAN if T is None else T.y,
        theta=_NAN if T is None else T.theta,
        pred_x=_NAN if pred is None else pred.x, pred_y=_NAN if pred is None else pred.y,
        pred_theta=_NAN if pred is None else pred.theta,
        true_x=_NAN if truth is None else truth.x, true_y=_NAN if truth is None else truth.y,
        true_theta=_NAN if truth is None else truth.theta,
        true_distance=_NAN if truth is None else truth.distance,
        error_distance=err_d, error_angle=err_a, gate_distance=gate_d, gate_angle=gate_a,
        match_ms=float(res.match_ms), optimal=bool(res.optimal), reason=str(res.reason))


# --------------------------------------------------------------------------------------------
# the evaluation result
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Evaluation:
    """Every match of one matcher along one run, with the ground truth to judge them.

    Attributes
    ----------
    matcher : str
    records : tuple of MatchRecord
        Every (scan, place) pair matched, ordered by scan then map order.
    pair_scan, pair_place : ndarray, shape (Q,)
        Every (scan, place) pair with ground truth on both sides (own scans excluded), matched
        or not: scan positions and place positions in the map.
    pair_distance, pair_heading : ndarray, shape (Q,)
        True distance (m) and absolute heading difference (rad) of those pairs.
    place_ids : tuple of str
    n_scans : int
    min_matches : int
        The matcher's acceptance threshold ``N``.
    gate : str
    see_radii : tuple of float
        The radii (m) at which recall is reported.
    see_angle : float or None
        Heading limit (rad) for "sees" (``None``: radius only).
    run_seconds : float
        Wall time of the whole :func:`evaluate_run` call (extraction, when it extracted the
        features, and every matcher).
    extraction_seconds : float
        Time spent extracting features inside :func:`evaluate_run`; NaN (``null`` in JSON) when
        the features were passed in.
    log : str
    config : dict
    """

    matcher: str
    records: tuple[MatchRecord, ...]
    pair_scan: NDArray[np.int64]
    pair_place: NDArray[np.int64]
    pair_distance: NDArray[np.float64]
    pair_heading: NDArray[np.float64]
    place_ids: tuple[str, ...]
    n_scans: int
    min_matches: int
    gate: str
    see_radii: tuple[float, ...] = (1.0, 2.0)
    see_angle: float | None = None
    run_seconds: float = _NAN
    extraction_seconds: float = _NAN
    log: str = ""
    config: dict[str, Any] = field(default_factory=dict)
    _cache: dict[str, Any] = field(default_factory=dict, repr=False)

    # column views -------------------------------------------------------------------------
    def column(self, name: str) -> NDArray:
        """One field of every record as an array (e.g. ``"n_matched"``, ``"error_distance"``)."""
        if name not in _FIELDS:
            raise KeyError(f"no record field {name!r}; fields are {list(_FIELDS)}")
        if name not in self._cache:
            col = np.array([getattr(r, name) for r in self.records])
            col.setflags(write=False)
            self._cache[name] = col
        return self._cache[name]

    def _accepted_at(self, n_min: int) -> NDArray[np.bool_]:
        """Accepted with threshold ``n_min`` (>= 3): pose, ``n_matched >= n_min``, gate passes."""
        if not self.records:
            return np.zeros(0, dtype=bool)
        return (self.column("has_pose") & (self.column("n_matched") >= n_min)
                & self.column("gate_ok"))

    def _seen(self, radius: float) -> NDArray[np.bool_]:
        seen = self.pair_distance <= radius
        if self.see_angle is not None:
            seen &= self.pair_heading <= self.see_angle
        return seen

    def counts(self, n_min: int | None = None) -> dict[str, int]:
        """Accepted, true and false accepted, unknown, for threshold ``n_min`` (default ``N``)."""
        acc = self.column("accepted") if n_min is None else self._accepted_at(n_min)
        if not self.records:
            return {"accepted": 0, "true_accepted": 0, "false_accepted": 0,
                    "unknown_accepted": 0}
        label = self.column("label")
        return {"accepted": int(acc.sum()), "true_accepted": int((acc & (label == "true")).sum()),
                "false_accepted": int((acc & (label == "false")).sum()),
                "unknown_accepted": int((acc & (label == "unknown")).sum())}

    def precision(self, n_min: int | None = None) -> float:
        """True over true-plus-false accepted matches (NaN when none is labelled)."""
        c = self.counts(n_min)
        judged = c["true_accepted"] + c["false_accepted"]
        return c["true_accepted"] / judged if judged else _NAN

    def _recognised_pairs(self, n_min: int | None = None) -> set[tuple[int, str]]:
        if not self.records:
            return set()
        acc = self.column("accepted") if n_min is None else self._accepted_at(n_min)
        label = self.column("label")
        return {(r.scan, r.place) for r, a, lab in zip(self.records, acc, label)
                if a and lab == "true"}

    def _pair_hits(self, n_min: int | None = None) -> NDArray[np.bool_]:
        hits = self._recognised_pairs(n_min)
        return np.array([(int(s), self.place_ids[int(p)]) in hits
                         for s, p in zip(self.pair_scan, self.pair_place)], dtype=bool)

    def recall(self, radius: float, n_min: int | None = None) -> float:
        """Fraction of (scan, place) pairs within ``radius`` recognised by a true match."""
        seen = self._seen(radius)
        if not seen.any():
            return _NAN
        return float(self._pair_hits(n_min)[seen].mean())

    def scan_recall(self, radius: float, n_min: int | None = None) -> float:
        """Fraction of scans that see at least one place within ``radius`` and recognise one."""
        seen = self._seen(radius)
        if not seen.any():
            return _NAN
        hits = self._pair_hits(n_min)
        scans = np.unique(self.pair_scan[seen])
        got = {int(s) for s in self.pair_scan[seen & hits]}
        return float(np.mean([int(s) in got for s in scans]))

    def recall_vs_distance(self, edges: Sequence[float] | None = None,
                           n_min: int | None = None) -> tuple[NDArray, NDArray, NDArray]:
        """Recall in bins of true distance between scan and place.

        Returns ``(edges (B+1,), recall (B,), pairs (B,))``; recall is NaN in empty bins.
        """
        e = np.asarray(np.arange(0.0, 5.01, 0.25) if edges is None else edges, dtype=float)
        hits = self._pair_hits(n_min)
        ok = np.ones_like(hits) if self.see_angle is None else self.pair_heading <= self.see_angle
        idx = np.digitize(self.pair_distance, e) - 1
        rec = np.full(len(e) - 1, _NAN)
        cnt = np.zeros(len(e) - 1, dtype=int)
        for b in range(len(e) - 1):
            m = (idx == b) & ok
            cnt[b] = int(m.sum())
            if cnt[b]:
                rec[b] = float(hits[m].mean())
        return e, rec, cnt

    def false_rate_by_features(self, *,
                               accepted_only: bool = False) -> dict[int, tuple[int, float]]:
        """Figure 12: for each number of matched features, ``(count, fraction false)``.

        Over every labelled candidate (pose with ``n_matched >= 3``, before any gate) or, with
        ``accepted_only``, over the accepted matches.
        """
        out: dict[int, tuple[int, float]] = {}
        if not self.records:
            return out
        n = self.column("n_matched")
        label = self.column("label")
        base = self.column("has_pose") & (n >= 3) & np.isin(label, ["true", "false"])
        if accepted_only:
            base &= self.column("accepted")
        for k in np.unique(n[base]):
            m = base & (n == k)
            out[int(k)] = (int(m.sum()), float(np.mean(label[m] == "false")))
        return out

    def precision_recall(self, thresholds: Iterable[int] | None = None) -> list[dict[str, Any]]:
        """Precision and recall for each acceptance threshold ``N`` (minimum matched features)."""
        ths = range(3, 16) if thresholds is None else thresholds
        rows = []
        for t in ths:
            c = self.counts(int(t))
            row: dict[str, Any] = {"min_matches": int(t), **c,
                                   "precision": _json_float(self.precision(int(t)))}
            for r in self.see_radii:
                row[f"recall_at_{r:g}m"] = _json_float(self.recall(r, int(t)))
            rows.append(row)
        return rows

    def discrepancies(self, against: str = "predicted") -> tuple[NDArray, NDArray]:
        """Distance discrepancies (m) of the candidates (Figures 10-11) and their labels.

        ``against="predicted"``: matched pose versus the odometry prediction (the paper's gate);
        ``"truth"``: versus the ground truth. Returns ``(discrepancy (M,), label (M,))``.
        """
        if not self.records:
            return np.zeros(0), np.zeros(0, dtype=str)
        col = {"predicted": "gate_distance", "truth": "error_distance"}[against]
        d = self.column(col)
        m = self.column("has_pose") & (self.column("n_matched") >= 3) & np.isfinite(d)
        return d[m], self.column("label")[m]

    def summary_counts_without_prediction(self) -> int:
        """Matches that had no odometry prediction (so no odometry gate could apply)."""
        return int(np.isnan(self.column("pred_x")).sum()) if self.records else 0

    def match_ms(self) -> NDArray[np.float64]:
        """Time per match (ms) of every match attempted."""
        return self.column("match_ms").astype(float) if self.records else np.zeros(0)

    # summary ------------------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        """The JSON summary (keys as issue 4 lists, and more). NaN becomes ``None``."""
        c = self.counts()
        ms = self.match_ms()
        out: dict[str, Any] = {
            "matcher": self.matcher,
            "log": self.log,
            "scans": self.n_scans,
            "places": len(self.place_ids),
            "matches_attempted": len(self.records),
            "candidates": int(self.column("candidate").sum()) if self.records else 0,
            "matches_without_prediction": self.summary_counts_without_prediction(),
            **c,
            "precision": _json_float(self.precision()),
        }
        for r in self.see_radii:
            out[f"recall_at_{r:g}m"] = _json_float(self.recall(r))
        for r in self.see_radii:
            out[f"scan_recall_at_{r:g}m"] = _json_float(self.scan_recall(r))
            out[f"pairs_seen_at_{r:g}m"] = int(self._seen(r).sum())
        out["false_match_rate_by_features"] = {
            str(k): v[1] for k, v in self.false_rate_by_features().items()}
        out["candidates_by_features"] = {
            str(k): v[0] for k, v in self.false_rate_by_features().items()}
        out["false_accepted_rate_by_features"] = {
            str(k): v[1] for k, v in self.false_rate_by_features(accepted_only=True).items()}
        out.update({
            "median_match_ms": _json_float(float(np.median(ms)) if ms.size else _NAN),
            "p95_match_ms": _json_float(float(np.percentile(ms, 95)) if ms.size else _NAN),
            "mean_match_ms": _json_float(float(np.mean(ms)) if ms.size else _NAN),
            "total_match_s": float(ms.sum() / 1000.0),
            "run_seconds": _json_float(self.run_seconds),
            "extraction_seconds": _json_float(self.extraction_seconds),
            "gate": self.gate,
            "min_matches": self.min_matches,
            "true_gate": list(self.config.get("true_gate", TRUE_GATE)),
            "see_angle": self.see_angle,
            "window": self.config.get("window"),
            "own_scan_excluded": bool(self.config.get("exclude_own", True)),
            "precision_recall": self.precision_recall(),
        })
        return out

    def __repr__(self) -> str:
        s = self.summary()
        return (f"Evaluation({self.matcher}: {s['matches_attempted']} matches, "
                f"{s['accepted']} accepted, precision={s['precision']}, "
                f"recall@1m={s.get('recall_at_1m')})")


def _json_float(v: float) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


# --------------------------------------------------------------------------------------------
# running the evaluation
# --------------------------------------------------------------------------------------------
def resolve_matchers(matchers: Any, **params: Any) -> dict[str, Any]:
    """Matcher objects by name from a name, ``"all"``, a list of names/objects or a mapping.

    Names go through :func:`mcsmatch.matching.get_matcher` with ``params`` (e.g.
    ``min_matches=5``); ``"all"`` is every registered matcher.
    """
    from . import matching

    _ensure_builtin_matchers()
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


def _ensure_builtin_matchers() -> None:
    """Import the optional built-in matcher modules so that they register themselves."""
    import importlib

    for mod in ("mcsmatch.matching.mcs",):
        try:
            importlib.import_module(mod)
        except ImportError as exc:  # pragma: no cover - only while a matcher is missing
            logger.debug("matcher module %s unavailable: %s", mod, exc)


def _extract_chunk(args: tuple[list[Scan], Any]) -> list[FeatureSet]:
    scans, params = args
    from .extraction import extract_features

    return [extract_features(s, params) for s in scans]


def _chunks(n: int, size: int) -> list[range]:
    return [range(i, min(n, i + size)) for i in range(0, n, size)]


def _run_tasks(fn: Callable, tasks: list, executor: Any, on_done: Callable[[int], None]) -> list:
    """Run ``fn`` over ``tasks`` in order: in process, or through ``.submit`` / ``.map``."""
    if executor is None:
        out = []
        for k, t in enumerate(tasks):
            out.append(fn(t))
            on_done(k)
        return out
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
                chunk_size: int = 64) -> list[FeatureSet]:
    """Features of every scan (§3), once, optionally spread over an executor. O(total beams)."""
    tasks = [([scans[i] for i in r], params) for r in _chunks(len(scans), chunk_size)]
    parts = _run_tasks(_extract_chunk, tasks, executor, lambda k: None)
    return [f for part in parts for f in part]


def _strip_scans(tmap: TopologicalMap) -> TopologicalMap:
    """The map without the defining scans (smaller to ship to worker processes)."""
    places = tuple(dataclasses.replace(p, scan=None) for p in tmap.places)
    return TopologicalMap(places, tmap.edges, tmap.meta)


def _anchored_pass(records: Sequence[MatchRecord], scans: Sequence[Scan], tmap: TopologicalMap,
                   acceptance: Any) -> list[MatchRecord]:
    """Re-gate ungated records in run order with :class:`~mcsmatch.places.OdometryAnchor`.

    Scan by scan: predict every match from the last recognition, accept candidates inside the
    gate, then anchor on the accepted match with the most features. O(records).
    """
    from .places import path_lengths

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
                gd = math.hypot(r.x - pred.x, r.y - pred.y)
                ga = abs(float(wrap_angle(r.theta - pred.theta)))
                ok = gd <= acceptance.gate_distance and ga <= acceptance.gate_angle
            accepted = bool(r.candidate and ok)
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
    """Worker: every scan of a chunk against the places, for every matcher."""
    tmap: TopologicalMap = task["tmap"]
    own: dict[int, list[str]] = task["own"]
    out: dict[str, list[MatchRecord]] = {name: [] for name in task["matchers"]}
    for i, f, odom, true in zip(task["indices"], task["features"], task["odometry"],
                                task["true_poses"]):
        for name, matcher in task["matchers"].items():
            pms = match_places(f, tmap, matcher, odometry=odom, gate=task["gate"],
                               window=task["window"], exclude=own.get(i, ()))
            for pm in pms:
                out[name].append(_record(name, i, tmap[pm.place_id], pm, f.n_features, true,
                                         task["gate"], matcher.acceptance, task["true_gate"]))
    return out


def evaluate_run(
    scans: Sequence[Scan],
    tmap: TopologicalMap,
    matchers: Any,
    *,
    gate: Gate = "odometry",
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
        How matches are accepted beyond the matcher's ``N`` (see :mod:`mcsmatch.places`).
        ``"anchored"`` matches in parallel without a gate, then applies the gate in run order,
        predicting from the last recognised place (:class:`~mcsmatch.places.OdometryAnchor`).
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
        Do not match a place's own scan (trivial); documented in every summary.

    Returns
    -------
    dict of str to Evaluation
        One per matcher, in the order given.

    Notes
    -----
    Cost: O(scans * places * matcher cost); the place features are shipped once per chunk.
    """
    t0 = time.perf_counter()
    if gate not in ("odometry", "anchored", "none", "mutual"):
        raise ValueError(f"gate must be 'odometry', 'anchored', 'none' or 'mutual', got {gate!r}")
    if chunk_size < 1:
        raise ValueError("chunk_size must be at least 1")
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
    own: dict[int, list[str]] = {}
    if exclude_own:
        for p in tmap.places:
            own.setdefault(p.scan_index, []).append(p.id)
    light = _strip_scans(tmap)
    chunks = _chunks(n, chunk_size)
    tasks = [{"indices": list(r), "features": [features[i] for i in r],
              "odometry": [scans[i].odometry for i in r],
              "true_poses": [scans[i].true_pose for i in r],
              "tmap": light, "own": {i: own[i] for i in r if i in own},
              "matchers": resolved, "gate": "none" if gate == "anchored" else gate,
              "window": window,
              "true_gate": tuple(true_gate)} for r in chunks]
    done = [0]

    def on_done(k: int) -> None:
        done[0] += len(chunks[k])
        if progress is not None:
            progress(done[0], n)

    parts = _run_tasks(_match_chunk, tasks, executor, on_done)
    # every (scan, place) pair with ground truth, for recall
    ps, pp, pd, ph = [], [], [], []
    for k, place in enumerate(tmap.places):
        if place.true_pose is None:
            continue
        for i, s in enumerate(scans):
            if s.true_pose is None or (exclude_own and i == place.scan_index):
                continue
            rel = place.true_pose.inv() @ s.true_pose
            ps.append(i)
            pp.append(k)
            pd.append(rel.distance)
            ph.append(abs(rel.theta))
    run_seconds = time.perf_counter() - t0
    config = {"gate": gate, "window": window, "see_radii": list(see_radii),
              "see_angle": see_angle, "true_gate": list(true_gate), "exclude_own": exclude_own,
              "chunk_size": chunk_size, "places": list(tmap.ids),
              "place_scans": list(tmap.scan_indices), "log": log}
    out: dict[str, Evaluation] = {}
    for name, matcher in resolved.items():
        records = tuple(r for part in parts for r in part[name])
        if gate == "anchored":
            records = tuple(_anchored_pass(records, scans, tmap, matcher.acceptance))
        cfg = dict(config, matcher=name, acceptance=dataclasses.asdict(matcher.acceptance),
                   params=_params_of(matcher))
        out[name] = Evaluation(
            matcher=name, records=records,
            pair_scan=np.array(ps, dtype=np.int64), pair_place=np.array(pp, dtype=np.int64),
            pair_distance=np.array(pd, dtype=float), pair_heading=np.array(ph, dtype=float),
            place_ids=tmap.ids, n_scans=n, min_matches=int(matcher.acceptance.min_matches),
            gate=gate, see_radii=tuple(float(r) for r in see_radii), see_angle=see_angle,
            run_seconds=run_seconds, extraction_seconds=extraction_seconds, log=log,
            config=cfg)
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


# --------------------------------------------------------------------------------------------
# writing results
# --------------------------------------------------------------------------------------------
def write_results(evaluations: Mapping[str, Evaluation], out_dir: str | os.PathLike,
                  config: Mapping[str, Any] | None = None, *, figures: bool = True,
                  against: str = "auto", tmap: TopologicalMap | None = None,
                  scans: Sequence[Scan] | None = None) -> dict[str, Path]:
    """Write the figures, the CSV of every match, the JSON summary and the configuration.

    Files in ``out_dir`` (created): ``config.json`` (``config`` plus each evaluation's own
    configuration and the versions), ``summary.json`` (a list, one summary per matcher),
    ``matches.csv`` (every :class:`MatchRecord` of every matcher), ``precision_recall.csv``,
    and with ``figures``: ``fig10_within_gate.png``, ``fig11_outside_gate.png``,
    ``fig12_false_vs_features.png``, ``precision_recall.png``, ``recall_vs_distance.png``
    (matchers side by side) and, given ``tmap`` and ``scans``, ``map.png`` (Figure 5) and
    ``fig7_place_recognitions.png`` (Figure 7, the most often recognised place).

    ``against`` chooses the discrepancy of Figures 10-11: ``"predicted"`` (odometry, as in the
    paper), ``"truth"``, or ``"auto"`` (predicted when the records have predictions).

    Returns
    -------
    dict of str to Path
        The files written, by short name.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    import numpy
    import scipy

    from . import __version__

    cfg = {"config": _jsonable(dict(config or {})),
           "evaluations": {k: _jsonable(e.config) for k, e in evaluations.items()},
           "versions": {"mcsmatch": __version__, "numpy": numpy.__version__,
                        "scipy": scipy.__version__, "python": platform.python_version()},
           "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    written["config"] = _write_json(out / "config.json", cfg)
    written["summary"] = _write_json(out / "summary.json",
                                     [e.summary() for e in evaluations.values()])
    path = out / "matches.csv"
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(_FIELDS)
        for e in evaluations.values():
            for r in e.records:
                w.writerow([_csv_value(getattr(r, f)) for f in _FIELDS])
    written["matches"] = path
    path = out / "precision_recall.csv"
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = None
        for e in evaluations.values():
            for row in e.precision_recall():
                row = {"matcher": e.matcher, **row}
                if w is None:
                    w = csv.DictWriter(fh, fieldnames=list(row))
                    w.writeheader()
                w.writerow(row)
    written["precision_recall_csv"] = path
    if figures:
        written.update(_write_figures(evaluations, out, against=against, tmap=tmap,
                                      scans=scans))
    return written


def _csv_value(v: Any) -> Any:
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    return v


def _jsonable(v: Any) -> Any:
    return json.loads(json.dumps(v, default=str))


def _write_json(path: Path, doc: Any) -> Path:
    text = json.dumps(_jsonable(doc), indent=2, allow_nan=False)  # fails before the file exists
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)
    return path


def _write_figures(evaluations: Mapping[str, Evaluation], out: Path, *, against: str,
                   tmap: TopologicalMap | None, scans: Sequence[Scan] | None) -> dict[str, Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from . import plotting_eval as pe

    evs = list(evaluations.values())
    if against == "auto":
        has_pred = any(np.isfinite(e.column("gate_distance")).any() for e in evs if e.records)
        against = "predicted" if has_pred else "truth"
    written: dict[str, Path] = {}
    k = len(evs)

    def save(fig, name: str) -> None:
        fig.tight_layout()
        path = out / name
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written[name.rsplit(".", 1)[0]] = path

    for name, inside in (("fig10_within_gate.png", True), ("fig11_outside_gate.png", False)):
        fig, axes = plt.subplots(1, k, figsize=(4.5 * k, 3.6), squeeze=False)
        for ax, e in zip(axes[0], evs):
            pe.plot_discrepancy_histogram(ax, e, inside=inside, against=against)
        save(fig, name)
    fig, ax = plt.subplots(figsize=(6, 3.8))
    pe.plot_false_rate_by_features(ax, evs)
    save(fig, "fig12_false_vs_features.png")
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    pe.plot_precision_recall(ax, evs)
    save(fig, "precision_recall.png")
    fig, ax = plt.subplots(figsize=(6, 3.8))
    pe.plot_recall_vs_distance(ax, evs)
    save(fig, "recall_vs_distance.png")
    if tmap is not None and scans is not None:
        fig, ax = plt.subplots(figsize=(7, 6))
        pe.plot_map(ax, tmap, scans)
        save(fig, "map.png")
        # Figure 7: where the most often recognised place was recognised from, per matcher
        fig, axes = plt.subplots(1, k, figsize=(5.5 * k, 5), squeeze=False)
        for ax, e in zip(axes[0], evs):
            counts: dict[str, int] = {}
            for r in e.records:
                if r.accepted and r.label == "true":
                    counts[r.place] = counts.get(r.place, 0) + 1
            if counts:
                pe.plot_place_recognitions(ax, e, tmap, scans, max(counts, key=counts.get))
            else:
                ax.set_title(f"{e.matcher}: no true recognition to show", fontsize=9)
        save(fig, "fig7_place_recognitions.png")
    return written


# --------------------------------------------------------------------------------------------
# the synthetic benchmark harness
# --------------------------------------------------------------------------------------------
def bench_matchers(
    matchers: Any = "all",
    *,
    feature_counts: Sequence[int] = (10, 20, 30, 40),
    outlier_ratios: Sequence[float] = (0.0, 0.25, 0.5, 0.75),
    repeats: int = 5,
    seed: int = 0,
    sigma: float = 0.03,
    n_lines: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Speed versus feature count and false matches versus outlier ratio, on synthetic scenes.

    For every (feature count, outlier ratio) ``repeats`` random scenes
    (:func:`mcsmatch.synthetic.random_scene`, seeded from ``seed``) are matched by every matcher:
    the related pair (query and ref share the inliers) and an unrelated pair (the query of another
    scene: any acceptance is false). Scenes are built outside the timed region.

    Returns
    -------
    list of dict
        One row per (matcher, n_features, outlier_ratio): ``median_ms``, ``p95_ms`` (related
        pairs), ``recovered`` (accepted with the true pose within 0.1 m / 0.02 rad), ``wrong_pose``
        (accepted with another pose), ``false_on_unrelated`` (accepted on unrelated pairs),
        ``false_match_rate`` (all false acceptances over all pairs), ``mean_matched``,
        ``optimal`` (fraction proven optimal), ``unrelated_max_matched`` (the most features
        matched on an unrelated pair: a threshold N above it rejects every such false match).
    """
    from .synthetic import random_scene

    resolved = resolve_matchers(matchers)
    rows: list[dict[str, Any]] = []
    total = len(feature_counts) * len(outlier_ratios)
    done = 0
    for n in feature_counts:
        for ratio in outlier_ratios:
            ss = np.random.SeedSequence([seed, int(n), int(round(ratio * 1000))])
            gens = [np.random.default_rng(s) for s in ss.spawn(repeats + 1)]
            scenes = [random_scene(int(n), outlier_ratio=float(ratio), sigma=sigma,
                                   n_lines=n_lines, rng=g) for g in gens]
            for name, matcher in resolved.items():
                ms, rec, wrong, unrel, matched, optimal = [], 0, 0, 0, [], 0
                unrel_matched = []
                for k in range(repeats):
                    sc, other = scenes[k], scenes[k + 1]
                    t = time.perf_counter()
                    res = matcher.match(sc.ref, sc.query)
                    ms.append(1000.0 * (time.perf_counter() - t))
                    matched.append(res.n_matched)
                    optimal += bool(res.optimal)
                    if res:
                        if res.T_ref_query.isclose(sc.T_ref_query, atol=0.1, atol_theta=0.02):
                            rec += 1
                        else:
                            wrong += 1
                    res_u = matcher.match(sc.ref, other.query)
                    unrel_matched.append(res_u.n_matched if res_u.T_ref_query is not None else 0)
                    if res_u:
                        unrel += 1
                rows.append({
                    "matcher": name, "n_features": int(n), "outlier_ratio": float(ratio),
                    "repeats": repeats, "median_ms": float(np.median(ms)),
                    "p95_ms": float(np.percentile(ms, 95)), "recovered": rec / repeats,
                    "wrong_pose": wrong / repeats, "false_on_unrelated": unrel / repeats,
                    "false_match_rate": (wrong + unrel) / (2 * repeats),
                    "mean_matched": float(np.mean(matched)), "optimal": optimal / repeats,
                    "unrelated_max_matched": int(max(unrel_matched))})
            done += 1
            if progress is not None:
                progress(done, total)
    return rows


def write_bench(rows: Sequence[Mapping[str, Any]], out_dir: str | os.PathLike, *,
                config: Mapping[str, Any] | None = None) -> dict[str, Path]:
    """Write the benchmark table (``bench.csv``, ``bench.md``), ``bench.json`` and
    ``bench.png`` (time versus features; false-match rate versus outlier ratio)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    if not rows:
        raise ValueError("no benchmark rows to write")
    cols = list(rows[0])
    with open(out / "bench.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)
    written["csv"] = out / "bench.csv"
    (out / "bench.md").write_text(bench_table(rows), encoding="utf-8")
    written["md"] = out / "bench.md"
    written["json"] = _write_json(out / "bench.json", {"config": dict(config or {}),
                                                       "rows": list(rows)})
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plotting_eval import plot_bench_false, plot_bench_speed

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    plot_bench_speed(axes[0], rows)
    plot_bench_false(axes[1], rows)
    fig.tight_layout()
    fig.savefig(out / "bench.png", dpi=100)
    plt.close(fig)
    written["png"] = out / "bench.png"
    return written


def bench_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The benchmark rows as a Markdown table."""
    head = ["matcher", "features", "outliers", "median ms", "p95 ms", "recovered",
            "wrong pose", "false (unrelated)", "matched", "max matched (unrelated)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        lines.append(
            f"| {r['matcher']} | {r['n_features']} | {r['outlier_ratio']:.2f} | "
            f"{r['median_ms']:.2f} | {r['p95_ms']:.2f} | {r['recovered']:.2f} | "
            f"{r['wrong_pose']:.2f} | {r['false_on_unrelated']:.2f} | {r['mean_matched']:.1f} | "
            f"{r['unrelated_max_matched']} |")
    return "\n".join(lines) + "\n"
