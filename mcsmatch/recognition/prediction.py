"""Predicting a scan's pose in a place from odometry: raw (one frame) or anchored (§6).

:func:`predicted_pose` is the prediction of the paper's odometry gate (§4 step 5, §6): the scan
and the place come from the same run, so their raw odometry poses share one frame.
:class:`OdometryAnchor` predicts from the last place recognised instead, which is what the paper's
remark that "the error accumulation between nodes would be small if distances between nodes were
small" asks for: raw odometry drifts over a long loop, the odometry since the last node does not.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..geometry import Pose2D
from .maps import Place, TopologicalMap
from .results import PlaceMatch

__all__ = ["predicted_pose", "OdometryAnchor"]


def predicted_pose(place: Place, odometry: Pose2D | None) -> Pose2D | None:
    """Odometry prediction of a scan's pose in a place's frame: ``T_odom_place^-1 @ T_odom_scan``.

    Valid when the place was taken from the same run (one odometry frame); ``None`` without
    odometry on either side.
    """
    if place.odometry is None or odometry is None:
        return None
    return place.odometry.inv() @ odometry




class OdometryAnchor:
    """Predicts a scan's pose in a place from the last place recognised (the ``anchored`` gate).

    After a recognition of place ``a`` at scan ``k`` (pose ``T_a_k``), the pose of a later scan
    ``i`` in place ``p`` is predicted as ``T_p_a @ T_a_k @ T_k_i``, where ``T_p_a`` comes from the
    map poses of the two places and ``T_k_i`` from the odometry since scan ``k``. Before the
    first recognition (or for places without a map pose) it falls back to
    :func:`predicted_pose` (raw odometry in one frame). O(1) per prediction.

    Odometry error grows with the distance travelled, so with ``lengths`` (the cumulative path
    length of every scan of the run, :func:`path_lengths`; the map built from the same run) and
    ``current`` (the index of the scan being predicted) it takes whichever prediction rests on
    less odometry: the raw one (path between the place's scan and this one) or the anchored one
    (path since the anchor plus the path between the two places when the map was built).

    Examples
    --------
    >>> from mcsmatch.features import FeatureSet
    >>> f = FeatureSet.from_points([[1.0, 0.0], [0.0, 1.0], [2.0, 2.0]])
    >>> m = TopologicalMap((Place("a", 0, f, pose=Pose2D(0, 0, 0), odometry=Pose2D(0, 0, 0)),
    ...                     Place("b", 5, f, pose=Pose2D(4, 0, 0), odometry=Pose2D(4, 0, 0))))
    >>> anchor = OdometryAnchor(m)
    >>> anchor.update("a", Pose2D(0.5, 0.0, 0.0), odometry=Pose2D(30.0, 1.0, 0.0))  # drifted
    >>> anchor.predict(m["b"], Pose2D(33.0, 1.0, 0.0)).as_xytheta()  # 3 m further by odometry
    (-0.5, 0.0, 0.0)
    """

    def __init__(self, tmap: TopologicalMap, lengths: Sequence[float] | None = None) -> None:
        self.tmap = tmap
        self.lengths = None if lengths is None else np.asarray(lengths, dtype=float)
        self.current: int | None = None
        self.anchor: tuple[str, Pose2D, Pose2D, int | None] | None = None

    def _length(self, i: int | None) -> float:
        L = self.lengths
        if L is None or i is None or not 0 <= i < len(L):
            return math.nan
        return float(L[i])

    def predict(self, place: Place, odometry: Pose2D | None) -> Pose2D | None:
        """Predicted ``T_place_scan`` for a scan with this odometry (``None`` if unknown)."""
        raw = predicted_pose(place, odometry)
        if self.anchor is None or odometry is None:
            return raw
        a_id, T_a_k, odom_k, k = self.anchor
        a = self.tmap[a_id]
        if a.pose is None or place.pose is None:
            return raw
        anchored = (place.pose.inv() @ a.pose) @ T_a_k @ (odom_k.inv() @ odometry)
        if raw is None or self.lengths is None:
            return anchored
        here, at_p = self._length(self.current), self._length(place.scan_index)
        raw_cost = abs(here - at_p)
        anc_cost = abs(here - self._length(k)) + abs(self._length(a.scan_index) - at_p)
        if math.isnan(raw_cost) or math.isnan(anc_cost):
            return anchored
        return anchored if anc_cost < raw_cost else raw

    def update(self, place_id: str, T_place_scan: Pose2D, odometry: Pose2D | None) -> None:
        """Anchor on a recognition of ``place_id`` at a scan with this odometry."""
        if odometry is not None:
            self.anchor = (place_id, T_place_scan, odometry, self.current)

    def update_from(self, matches: Sequence[PlaceMatch], odometry: Pose2D | None) -> None:
        """Anchor on the accepted match with the most features, if any."""
        best = max((m for m in matches if m.accepted and m.result.T_ref_query is not None),
                   key=lambda m: m.result.n_matched, default=None)
        if best is not None:
            self.update(best.place_id, best.result.T_ref_query, odometry)


