"""Acceptance gates: how a recognition is accepted beyond the matcher's ``N`` (§4 step 5, §6).

A gate is a small strategy object that a :class:`~mcsmatch.recognition.Recogniser` consults for
every scan: what pose to predict for each place tried (:meth:`Gate.predict`), whether the matcher
gets that prediction (and so applies the odometry gate itself), which matches to accept once every
place has been tried (:meth:`Gate.decide`), and what to remember for the next scan
(:meth:`Gate.observe`). The four built in, by name (:data:`GATES`, :func:`make_gate`):

* ``"odometry"`` (:class:`OdometryGate`): the matched pose must agree with the odometry-predicted
  pose of the scan in the place's frame within the matcher's gate (0.4 m, 0.1 rad by default;
  §4 step 5, §6);
* ``"anchored"`` (:class:`AnchoredGate`): the same gate, but the prediction starts from the last
  place recognised (:class:`~mcsmatch.recognition.prediction.OdometryAnchor`): the map's relative
  pose from that place to this one, composed with the odometry since that recognition;
* ``"none"`` (:class:`NoGate`): the matcher's rules only (at least ``N`` verified features);
* ``"mutual"`` (:class:`MutualGate`): the §6 alternative that needs no encoders: a place is
  accepted only when another place matched in the same scan agrees with it, i.e. the relative pose
  of the two places implied by the two matches agrees with their relative pose in the map within
  the gate (:func:`mutual_validation`).

Every pose comparison goes through :func:`mcsmatch.pose.pose_error`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, ClassVar, Literal

import numpy as np

from ..geometry import Pose2D
from ..pose import pose_error
from ..scan import Scan
from .maps import Place, TopologicalMap
from .prediction import OdometryAnchor, predicted_pose
from .results import PlaceMatch

__all__ = ["GateName", "GATES", "Gate", "NoGate", "OdometryGate", "AnchoredGate", "MutualGate",
           "make_gate", "within_gate", "mutual_validation"]

GateName = Literal["odometry", "anchored", "none", "mutual"]

#: The names of the built-in gates, in the order the CLI lists them.
GATES: tuple[str, ...] = ("odometry", "anchored", "none", "mutual")


def within_gate(T: Pose2D, predicted: Pose2D, gate_distance: float, gate_angle: float) -> bool:
    """Whether ``T`` agrees with ``predicted`` within ``gate_distance`` (m) and ``gate_angle``
    (rad), by :func:`~mcsmatch.pose.pose_error`.

    Examples
    --------
    >>> within_gate(Pose2D(1.0, 0.0, 0.05), Pose2D(1.3, 0.0, 0.0), 0.4, 0.1)
    True
    >>> within_gate(Pose2D(1.0, 0.0, 0.2), Pose2D(1.0, 0.0, 0.0), 0.4, 0.1)
    False
    """
    d, a = pose_error(T, predicted)
    return bool(d <= gate_distance and a <= gate_angle)


def mutual_validation(matches: Sequence[PlaceMatch], tmap: TopologicalMap, *,
                      gate_distance: float = 0.4, gate_angle: float = 0.1,
                      min_support: int = 1) -> dict[str, tuple[str, ...]]:
    """The §6 check that needs no encoders: places recognised in one scan validate each other.

    Two candidate matches of one scan to places ``A`` and ``B`` give ``T_A_s`` and ``T_B_s``, so
    ``T_A_B = T_A_s @ T_B_s^-1``; they agree when that is within the gate of the map's
    ``T_map_A^-1 @ T_map_B`` (both places need a map pose).

    Returns
    -------
    dict
        For each candidate place id, the ids that agree with it; a place is validated when it has
        at least ``min_support`` of them (only validated places are keys). O(C^2) for C candidates.
    """
    cands = [m for m in matches if m.candidate and m.result.T_ref_query is not None
             and tmap[m.place_id].pose is not None]
    support: dict[str, list[str]] = {m.place_id: [] for m in cands}
    for i, a in enumerate(cands):
        for b in cands[i + 1:]:
            T_A_B_seen = a.result.T_ref_query @ b.result.T_ref_query.inv()
            T_A_B_map = tmap[a.place_id].pose.inv() @ tmap[b.place_id].pose
            if within_gate(T_A_B_seen, T_A_B_map, gate_distance, gate_angle):
                support[a.place_id].append(b.place_id)
                support[b.place_id].append(a.place_id)
    return {k: tuple(v) for k, v in support.items() if len(v) >= min_support}


class Gate:
    """Base gate: accept whatever the matcher accepts (subclasses narrow it).

    The hooks, in the order a :class:`~mcsmatch.recognition.Recogniser` calls them:
    :meth:`begin_run` once per run, then for every scan :meth:`start`, :meth:`predict` per place
    tried, :meth:`decide` over all the matches of the scan, :meth:`observe`.
    """

    #: Registry name (``"none"``, ``"odometry"``...).
    name: ClassVar[str] = "none"
    #: Whether the matcher gets the prediction, so that it applies the odometry gate itself
    #: (:class:`~mcsmatch.matching.AcceptanceParams` ``gate_distance``, ``gate_angle``).
    gives_prediction: ClassVar[bool] = False

    def begin_run(self, scans: Sequence[Scan] | None = None) -> None:
        """Forget any state: a new run starts (``scans`` when the whole run is known)."""

    def start(self, index: int | None) -> None:
        """A new scan, at position ``index`` of its run (``None`` when unknown, e.g. live)."""

    def predict(self, place: Place, odometry: Pose2D | None) -> Pose2D | None:
        """The predicted ``T_place_scan`` (recorded on every match; raw odometry by default)."""
        return predicted_pose(place, odometry)

    def decide(self, matches: list[PlaceMatch], tmap: TopologicalMap,
               acceptance: Any) -> list[PlaceMatch]:
        """The matches of one scan with their final ``accepted`` flags."""
        return matches

    def observe(self, matches: Sequence[PlaceMatch], odometry: Pose2D | None) -> None:
        """Remember what this scan recognised (for stateful gates)."""

    def passes(self, match: PlaceMatch, acceptance: Any) -> bool:
        """Whether the gate alone passes ``match`` (whatever ``N`` says): ``gate_ok`` of the
        evaluation records."""
        return True

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class NoGate(Gate):
    """``"none"``: the matcher's rules only (at least ``N`` verified features, its own checks)."""

    name = "none"


class OdometryGate(Gate):
    """``"odometry"``: the matched pose within the gate of the raw-odometry prediction (§6).

    A place or scan without odometry has no prediction and is matched without the gate.
    """

    name = "odometry"
    gives_prediction = True

    def passes(self, match: PlaceMatch, acceptance: Any) -> bool:
        pred, T = match.predicted, match.result.T_ref_query
        if pred is None:
            return True
        return T is not None and within_gate(T, pred, acceptance.gate_distance,
                                             acceptance.gate_angle)


class AnchoredGate(OdometryGate):
    """``"anchored"``: the odometry gate, predicting from the last place recognised.

    Stateful: :meth:`observe` anchors on the accepted match with the most features
    (:meth:`~mcsmatch.recognition.prediction.OdometryAnchor.update_from`). With ``lengths`` (the
    cumulative path length of every scan, :func:`~mcsmatch.recognition.path_lengths`), or after
    :meth:`begin_run` with the run's scans, each prediction rests on whichever odometry path is
    shorter (raw or anchored). Before the first recognition it is the odometry gate.
    """

    name = "anchored"

    def __init__(self, tmap: TopologicalMap, lengths: Sequence[float] | None = None) -> None:
        self.tmap = tmap
        self._lengths = lengths
        self.anchor = OdometryAnchor(tmap, lengths)

    def begin_run(self, scans: Sequence[Scan] | None = None) -> None:
        lengths = self._lengths
        if lengths is None and scans is not None:
            from .selection import path_lengths

            lengths = path_lengths(scans)
        self.anchor = OdometryAnchor(self.tmap, lengths)

    def start(self, index: int | None) -> None:
        self.anchor.current = index

    def predict(self, place: Place, odometry: Pose2D | None) -> Pose2D | None:
        return self.anchor.predict(place, odometry)

    def observe(self, matches: Sequence[PlaceMatch], odometry: Pose2D | None) -> None:
        self.anchor.update_from(matches, odometry)

    def __repr__(self) -> str:
        return f"AnchoredGate({self.tmap!r})"


class MutualGate(Gate):
    """``"mutual"``: a candidate is accepted when another place of the same scan agrees (§6).

    Uses the acceptance's ``gate_distance``/``gate_angle`` to compare the two relative poses
    (:func:`mutual_validation`); needs no odometry, but at least two places in view.
    """

    name = "mutual"

    def __init__(self, min_support: int = 1) -> None:
        if min_support < 1:
            raise ValueError(f"min_support must be at least 1, got {min_support}")
        self.min_support = int(min_support)

    def decide(self, matches: list[PlaceMatch], tmap: TopologicalMap,
               acceptance: Any) -> list[PlaceMatch]:
        valid = mutual_validation(matches, tmap, gate_distance=acceptance.gate_distance,
                                  gate_angle=acceptance.gate_angle, min_support=self.min_support)
        return [PlaceMatch(m.place_id, m.result, m.predicted, m.candidate,
                           m.accepted and m.place_id in valid, valid.get(m.place_id, ()),
                           m.alignment) for m in matches]

    def passes(self, match: PlaceMatch, acceptance: Any) -> bool:
        return bool(match.accepted)


class _CallerPrediction(Gate):
    """A gate with the caller's prediction function (``match_places(predict=...)``)."""

    def __init__(self, base: Gate, predict: Callable[[Place, Pose2D | None], Pose2D | None]):
        self.base, self._predict = base, predict
        self.name = base.name  # type: ignore[misc]
        self.gives_prediction = base.gives_prediction  # type: ignore[misc]

    def predict(self, place: Place, odometry: Pose2D | None) -> Pose2D | None:
        return self._predict(place, odometry)

    def decide(self, matches, tmap, acceptance):
        return self.base.decide(matches, tmap, acceptance)

    def passes(self, match, acceptance):
        return self.base.passes(match, acceptance)


def make_gate(gate: str | Gate, tmap: TopologicalMap | None = None, *,
              lengths: Sequence[float] | None = None) -> Gate:
    """A gate from its name (:data:`GATES`), or ``gate`` itself when it is already a Gate.

    ``tmap`` (and optionally ``lengths``) are needed by ``"anchored"``.

    Raises
    ------
    ValueError
        On an unknown name.

    Examples
    --------
    >>> make_gate("odometry").gives_prediction, make_gate("none").name
    (True, 'none')
    """
    if isinstance(gate, Gate):
        return gate
    if gate == "none":
        return NoGate()
    if gate == "odometry":
        return OdometryGate()
    if gate == "mutual":
        return MutualGate()
    if gate == "anchored":
        if tmap is None:
            raise ValueError("the anchored gate needs the map")
        return AnchoredGate(tmap, None if lengths is None else np.asarray(lengths, float))
    raise ValueError(f"gate must be one of {GATES}, got {gate!r}")
