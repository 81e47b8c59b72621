"""Metrics over the records of one matcher along one run: :class:`Evaluation`.

* **precision**: true accepted matches over accepted matches (matches whose truth is unknown are
  left out);
* **recall at r**: over every (scan, place) pair whose true poses lie within ``r`` metres (the scan
  "sees" the place; optionally also within ``see_angle`` of heading), the fraction with a true
  accepted match. Pairs skipped by the odometry window count as missed. The place's own scan is
  excluded from every count (matching a scan with itself is trivial);
* **false-match rate by the number of matched features** (Figure 12): over every candidate (a
  pose with at least 3 verified features, before any gate), the fraction that is false;
* the **precision-recall curve over the acceptance threshold** ``N`` (minimum matched features),
  **recall versus distance** between the scan and the place, and the Figure 10/11 discrepancies;
* time per match (median, 95th percentile) and the whole run's time.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .records import FIELDS, TRUE_GATE, MatchRecord

__all__ = ["Evaluation", "json_float"]

_NAN = float("nan")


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
    min_score : float or None
        The sensor-model score threshold of the run (``None``: the score was not a criterion).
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
    min_score: float | None = None
    _cache: dict[str, Any] = field(default_factory=dict, repr=False)

    # column views -------------------------------------------------------------------------
    def column(self, name: str) -> NDArray:
        """One field of every record as an array (e.g. ``"n_matched"``, ``"error_distance"``)."""
        if name not in FIELDS:
            raise KeyError(f"no record field {name!r}; fields are {list(FIELDS)}")
        if name not in self._cache:
            col = np.array([getattr(r, name) for r in self.records])
            col.setflags(write=False)
            self._cache[name] = col
        return self._cache[name]

    def _accepted_at(self, n_min: int | None, min_score: float | None = None
                     ) -> NDArray[np.bool_]:
        """Accepted with threshold ``n_min`` (>= 3; default the run's N) and score threshold
        ``min_score`` (default the run's): pose, ``n_matched >= n_min``, gate passes, score at
        least ``min_score``."""
        if not self.records:
            return np.zeros(0, dtype=bool)
        n = self.min_matches if n_min is None else n_min
        s = self.min_score if min_score is None else min_score
        acc = (self.column("has_pose") & (self.column("n_matched") >= n) & self.column("gate_ok")
               & ~self.column("chance").astype(bool))
        if s is not None:
            acc &= self.column("score") >= s  # NaN (not scored) fails
        return acc

    def _mask(self, n_min: int | None, min_score: float | None) -> NDArray[np.bool_]:
        if n_min is None and min_score is None:
            return self.column("accepted")
        return self._accepted_at(n_min, min_score)

    def _seen(self, radius: float) -> NDArray[np.bool_]:
        seen = self.pair_distance <= radius
        if self.see_angle is not None:
            seen &= self.pair_heading <= self.see_angle
        return seen

    def counts(self, n_min: int | None = None,
               min_score: float | None = None) -> dict[str, int]:
        """Accepted, true and false accepted, unknown, for threshold ``n_min`` (default ``N``)
        and score threshold ``min_score`` (default: the run's acceptance)."""
        acc = self._mask(n_min, min_score) if self.records else np.zeros(0, bool)
        if not self.records:
            return {"accepted": 0, "true_accepted": 0, "false_accepted": 0,
                    "unknown_accepted": 0}
        label = self.column("label")
        return {"accepted": int(acc.sum()), "true_accepted": int((acc & (label == "true")).sum()),
                "false_accepted": int((acc & (label == "false")).sum()),
                "unknown_accepted": int((acc & (label == "unknown")).sum())}

    def precision(self, n_min: int | None = None, min_score: float | None = None) -> float:
        """True over true-plus-false accepted matches (NaN when none is labelled)."""
        c = self.counts(n_min, min_score)
        judged = c["true_accepted"] + c["false_accepted"]
        return c["true_accepted"] / judged if judged else _NAN

    def _record_pair_codes(self) -> NDArray[np.int64]:
        """``scan * (P + 1) + place position + 1`` per record (``+ 0`` for a place not in
        ``place_ids``), the code :meth:`_pair_hits` compares with the pairs'. Cached."""
        if "_pair_codes" not in self._cache:
            pos = {pid: k for k, pid in enumerate(self.place_ids)}
            place = np.array([pos.get(r.place, -1) for r in self.records], dtype=np.int64)
            code = self.column("scan").astype(np.int64) * (len(self.place_ids) + 1) + place + 1
            code.setflags(write=False)
            self._cache["_pair_codes"] = code
        return self._cache["_pair_codes"]

    def _pair_hits(self, n_min: int | None = None,
                   min_score: float | None = None) -> NDArray[np.bool_]:
        """``(Q,)`` bool: the (scan, place) pairs recognised by a true accepted match.

        Vectorised over the records and pairs (O((R + Q) log R)); the summary calls it about a
        hundred times (every threshold of the two precision-recall curves, each radius).
        """
        if not self.records:
            return np.zeros(self.pair_scan.shape, dtype=bool)
        true_acc = self._mask(n_min, min_score) & (self.column("label") == "true")
        hits = np.unique(self._record_pair_codes()[true_acc])
        pairs = self.pair_scan.astype(np.int64) * (len(self.place_ids) + 1) + self.pair_place + 1
        return np.isin(pairs, hits)

    def recall(self, radius: float, n_min: int | None = None,
               min_score: float | None = None) -> float:
        """Fraction of (scan, place) pairs within ``radius`` recognised by a true match."""
        seen = self._seen(radius)
        if not seen.any():
            return _NAN
        return float(self._pair_hits(n_min, min_score)[seen].mean())

    def recall_band(self, inner: float, outer: float, n_min: int | None = None) -> float:
        """Recall over the pairs between ``inner`` (exclusive) and ``outer`` (inclusive) metres.

        :meth:`recall` at ``outer`` counts every pair within ``outer``, the nearer ones too, so it
        mixes this band with the pairs within ``inner``; the farther pairs are harder (less
        overlap), which is why recall at 2 m can be *below* recall at 1 m. This band is the part
        that pulls it down.
        """
        band = self._seen(outer) & ~self._seen(inner)
        if not band.any():
            return _NAN
        return float(self._pair_hits(n_min)[band].mean())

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
                                   "precision": json_float(self.precision(int(t)))}
            for r in self.see_radii:
                row[f"recall_at_{r:g}m"] = json_float(self.recall(r, int(t)))
            rows.append(row)
        return rows

    def precision_recall_by_score(self, thresholds: Iterable[float] | None = None
                                  ) -> list[dict[str, Any]]:
        """Precision and recall for each sensor-model score threshold (at the run's ``N``).

        Default thresholds -0.5 to 1.4 nats per beam in steps of 0.05 (a perfect match scores
        ``log(p_hit / p_chance)`` = 1.386 with the default sensor model).
        """
        ths = np.round(np.arange(-0.5, 1.4001, 0.05), 2) if thresholds is None else thresholds
        rows = []
        for t in ths:
            t = float(t)
            c = self.counts(self.min_matches, t)
            row: dict[str, Any] = {"min_score": t, **c,
                                   "precision": json_float(self.precision(self.min_matches, t))}
            for r in self.see_radii:
                row[f"recall_at_{r:g}m"] = json_float(self.recall(r, self.min_matches, t))
            rows.append(row)
        return rows

    def discrepancies(self, against: str = "predicted") -> tuple[NDArray, NDArray]:
        """Distance discrepancies (m) of the candidates (Figures 10-11) and their labels.

        ``against="predicted"``: matched pose versus the odometry prediction (the paper's gate);
        ``"truth"``: versus the ground truth. Returns ``(discrepancy (M,), label (M,))``.
        """
        d, _, label = self.pose_discrepancies(against)
        return d, label

    def pose_discrepancies(self, against: str = "predicted") -> tuple[NDArray, NDArray, NDArray]:
        """Distance (m) and angle (rad) discrepancies of the candidates, and their labels.

        The candidates are the records with a pose and at least 3 matched features (before any
        gate) whose discrepancy is known. Returns ``(distance (M,), angle (M,), label (M,))``;
        a candidate is inside the paper's gate when both are within it (Figure 10).
        """
        if not self.records:
            return np.zeros(0), np.zeros(0), np.zeros(0, dtype=str)
        dcol, acol = {"predicted": ("gate_distance", "gate_angle"),
                      "truth": ("error_distance", "error_angle")}[against]
        d, a = self.column(dcol), self.column(acol)
        m = (self.column("has_pose") & (self.column("n_matched") >= 3) & np.isfinite(d)
             & np.isfinite(a))
        return d[m], a[m], self.column("label")[m]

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
            "precision": json_float(self.precision()),
        }
        for r in self.see_radii:
            out[f"recall_at_{r:g}m"] = json_float(self.recall(r))
        for r in self.see_radii:
            out[f"scan_recall_at_{r:g}m"] = json_float(self.scan_recall(r))
            out[f"pairs_seen_at_{r:g}m"] = int(self._seen(r).sum())
        if self.see_angle is None and self.pair_heading.size:
            # the issue-9 figure: pairs facing within 90 degrees (what a 180-degree laser shares)
            face = (self.pair_distance <= 1.0) & (self.pair_heading <= np.pi / 2)
            out["recall_at_1m_within_90deg"] = (
                json_float(float(self._pair_hits()[face].mean())) if face.any() else None)
            out["pairs_seen_at_1m_within_90deg"] = int(face.sum())
        radii = sorted(self.see_radii)
        for a, b in zip(radii[:-1], radii[1:]):
            out[f"recall_{a:g}m_to_{b:g}m"] = json_float(self.recall_band(a, b))
        out["false_match_rate_by_features"] = {
            str(k): v[1] for k, v in self.false_rate_by_features().items()}
        out["candidates_by_features"] = {
            str(k): v[0] for k, v in self.false_rate_by_features().items()}
        out["false_accepted_rate_by_features"] = {
            str(k): v[1] for k, v in self.false_rate_by_features(accepted_only=True).items()}
        out.update({
            "median_match_ms": json_float(float(np.median(ms)) if ms.size else _NAN),
            "p95_match_ms": json_float(float(np.percentile(ms, 95)) if ms.size else _NAN),
            "mean_match_ms": json_float(float(np.mean(ms)) if ms.size else _NAN),
            "total_match_s": float(ms.sum() / 1000.0),
            "run_seconds": json_float(self.run_seconds),
            "extraction_seconds": json_float(self.extraction_seconds),
            "gate": self.gate,
            "min_matches": self.min_matches,
            "true_gate": list(self.config.get("true_gate", TRUE_GATE)),
            "see_angle": self.see_angle,
            "window": self.config.get("window"),
            "shortlist": self.config.get("shortlist"),
            "own_scan_excluded": bool(self.config.get("exclude_own", True)),
            "precision_recall": self.precision_recall(),
            "min_score": self.min_score,
            "scored": int(np.isfinite(self.column("score")).sum()) if self.records else 0,
        })
        if out["scored"]:
            out["precision_recall_by_score"] = self.precision_recall_by_score()
        return out

    def __repr__(self) -> str:
        s = self.summary()
        return (f"Evaluation({self.matcher}: {s['matches_attempted']} matches, "
                f"{s['accepted']} accepted, precision={s['precision']}, "
                f"recall@1m={s.get('recall_at_1m')})")


def json_float(v: float) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)

