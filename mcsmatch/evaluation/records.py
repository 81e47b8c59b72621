"""Judging matches by the ground truth: :func:`label_match` and the :class:`MatchRecord` of every
(scan, place) pair matched (a row of ``matches.csv``).

The paper judged each match by the corrected (SLAM) poses (§6): a match is **true** when its
relative pose agrees with the ground-truth relative pose within the gate (0.4 m, 0.1 rad), **false**
otherwise (Figure 9 shows a false match 1.8 m off).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from ..geometry import Pose2D
from ..pose import pose_error

__all__ = ["TRUE_GATE", "MatchRecord", "FIELDS", "label_match", "record_from_match"]

#: Default ground-truth gate (m, rad): a match is true within it (§6).
TRUE_GATE = (0.4, 0.1)

_NAN = float("nan")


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
    d, a = pose_error(T_place_scan, place_true.inv() @ scan_true)
    return bool(d <= gate_distance and a <= gate_angle)



@dataclass(frozen=True, slots=True)
class MatchRecord:
    """One scan matched against one place (a row of ``matches.csv``).

    Poses are the scan's pose in the place frame (m, rad); NaN where unknown. ``error_*`` compare
    the matched pose with the ground truth, ``gate_*`` with the odometry prediction.
    ``label`` is ``"true"``, ``"false"`` or ``"unknown"`` (no ground truth) for a match with a
    pose, ``""`` without one. ``gate_ok`` says whether the chosen gate passes (always True with
    ``gate="none"``; the mutual validation with ``gate="mutual"``). ``score``, ``overlap``,
    ``hits``, ``conflicts`` are the sensor-model score of the matched pose against the place's
    rays (:mod:`mcsmatch.scoring`; NaN and -1 when not scored).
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
    score: float = _NAN
    overlap: float = _NAN
    hits: int = -1
    conflicts: int = -1
    chance: bool = False  # the matcher judged the verified count chance (MatchResult.chance)
    margin: float = _NAN  # distinctiveness margin of the scan's best answer (nats per beam)
    learned: bool = False  # the recognition taught its place a view (recognition.learning)

    def key(self) -> tuple:
        """Every field but the timing (NaN as None, so keys compare equal): what must not
        change between runs (``--jobs``)."""
        vals = (getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "match_ms")
        return tuple(None if isinstance(v, float) and math.isnan(v) else v for v in vals)




#: The record fields, in ``matches.csv`` column order.
FIELDS = tuple(f.name for f in dataclasses.fields(MatchRecord))


def record_from_match(matcher: str, scan_index: int, place: Any, pm: Any, n_scan_features: int,
                      scan_true: Pose2D | None, gate: Any, acceptance: Any,
                      true_gate: tuple[float, float] = TRUE_GATE) -> MatchRecord:
    """The record of one :class:`~mcsmatch.recognition.PlaceMatch` of scan ``scan_index``.

    ``place`` is the map's :class:`~mcsmatch.recognition.Place`, ``gate`` the
    :class:`~mcsmatch.recognition.gates.Gate` used (``gate_ok`` is :meth:`Gate.passes`),
    ``acceptance`` the matcher's acceptance parameters, ``true_gate`` the ground-truth agreement
    for a true match (m, rad).
    """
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
        err_d, err_a = pose_error(T, truth)
    if T is not None and pred is not None:
        gate_d, gate_a = pose_error(T, pred)
    gate_ok = gate.passes(pm, acceptance)
    al = getattr(pm, "alignment", None)
    reason = str(res.reason)
    if res.accepted and not pm.accepted and not getattr(pm, "peaked", True):
        reason = (f"not a peak of the score: moved 1 m it scores only "
                  f"{getattr(pm, 'peak', _NAN):.3f} less")
    elif res.accepted and not pm.accepted and not getattr(pm, "viewed", True):
        reason = (f"contradicted by a view of the place: against one of its member scans it "
                  f"scores {getattr(pm, 'worst_view', _NAN):.3f}")
    elif res.accepted and not pm.accepted and not getattr(pm, "distinct", True):
        reason = ("not distinctive: another place implies a pose elsewhere and scores nearly "
                  "as well, or no other place corroborates the pose")
    elif res.accepted and not pm.accepted and gate.name not in ("mutual",) and al is not None:
        reason = f"sensor-model score {al.score:.3f} below the threshold"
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
        match_ms=float(res.match_ms), optimal=bool(res.optimal), reason=reason,
        score=_NAN if al is None else float(al.score),
        overlap=_NAN if al is None else float(al.overlap),
        hits=-1 if al is None else int(al.hits), conflicts=-1 if al is None else int(al.conflicts),
        chance=bool(getattr(res, "chance", False)),
        margin=float(getattr(pm, "margin", _NAN)), learned=bool(getattr(pm, "learned", False)))
