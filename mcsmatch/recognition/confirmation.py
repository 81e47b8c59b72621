"""Confirming a recognition by a neighbouring scan of the same stretch (issue 9, precision).

The sensor-model score and the distinctiveness margin judge one scan. What they cannot see is a
corridor elsewhere that, from one position, explains the beams as well as the true place and
better than every other place (the true place may not even be in the map: the scan's own visit
is never a candidate in an evaluation). Such a chance match rarely survives the next metre:
the scans around it see more of the corridor elsewhere. A true recognition usually does: the
robot was near the place for more than one scan.

So a recognition of place ``p`` by scan ``i`` at ``T_p_i`` is **confirmed** when another scan
``j`` within ``distance`` metres of path (either side: a decision delayed by at most that much
travel, a fixed lag) recognised the same place at the pose the local odometry between the two
scans predicts: ``T_p_j @ (odom_j^-1 @ odom_i)`` within ``max_shift`` / ``max_turn`` of
``T_p_i``. The odometry used is the same locally accurate odometry over a few metres that
submap places are fused with (:mod:`mcsmatch.recognition.submaps`); no odometry prediction
across visits is involved. Seed 001 keeps only the best candidate of each query; this is the
sequence counterpart of the §6 mutual validation (places agreeing on a pose), done along the
query's stretch instead of across places.

How the defaults were chosen: replayed on the accepted records of ``evaluate --gate none
--learn-views on --confirm off --refine off`` (MCS) with ``experiments/confirm_replay.py``
(docs/results.md, "Confirmation by a neighbouring scan"). The neighbourhood is 3 m of path:
at 0.3 rad, 2 m kept 63 of CSAIL's 105 true recognitions (its scans are 1.03 m of path apart
at the median; Intel 0.68 m, ACES 0.97 m), 3 m 79, 4 m 80; Intel keeps 771 of 797 at 3 m
(752 at 2 m), ACES 177 of 204 (170); the false ones kept are the same at 2, 3 and 4 m (Intel
0 of 7, ACES 4 of 17, CSAIL 7 of 15). The tolerance is 0.5 m, a little more than the
ground-truth gate of a true recognition (0.4 m), and 0.3 rad, about the 95th percentile of
CSAIL's odometry heading error over five scans (0.34 rad, :mod:`mcsmatch.recognition.submaps`):
0.2 rad kept 4 fewer true ones on CSAIL and the same elsewhere; 0.8 m let a false Intel
recognition confirm another.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..geometry import Pose2D

__all__ = ["CONFIRM_DISTANCE", "CONFIRM_SHIFT", "CONFIRM_TURN", "confirmed"]

#: Path (m) either side of a scan within which a neighbour may confirm its recognition.
CONFIRM_DISTANCE = 3.0
#: Largest disagreement (m, rad) between a recognition and a neighbour's, carried by odometry.
CONFIRM_SHIFT = 0.5
CONFIRM_TURN = 0.3


def confirmed(scan: Sequence[int], place: Sequence[str], T: Sequence[Pose2D | None],
              lengths: Sequence[float], odometry: Sequence[Pose2D | None], *,
              distance: float = CONFIRM_DISTANCE, max_shift: float = CONFIRM_SHIFT,
              max_turn: float = CONFIRM_TURN) -> NDArray[np.bool_]:
    """Which of a run's accepted recognitions a neighbouring scan confirms (module docstring).

    Parameters
    ----------
    scan, place, T : sequences of length K
        The accepted recognitions: run position of the scan, place id, ``T_place_scan``.
    lengths, odometry : sequences over the run
        Path length (m) and odometry pose of every scan of the run (``None``: no odometry; such
        a scan can neither confirm nor be confirmed).
    distance, max_shift, max_turn : float
        The neighbourhood (m of path) and the tolerance (m, rad).

    Returns
    -------
    ndarray of bool, shape (K,)

    Notes
    -----
    O(K * recognitions of the same place within ``distance``).

    Examples
    --------
    Two scans 0.5 m apart recognise the place consistently, a third one 30 m on does not:

    >>> odo = [Pose2D(0, 0, 0), Pose2D(0.5, 0, 0), Pose2D(30, 0, 0)]
    >>> T = [Pose2D(1, 0, 0), Pose2D(1.5, 0, 0), Pose2D(0, 0, 0)]
    >>> confirmed([0, 1, 2], ["p", "p", "p"], T, [0, 0.5, 30], odo).tolist()
    [True, True, False]
    """
    if not (distance >= 0 and max_shift >= 0 and max_turn >= 0):
        raise ValueError("distance, max_shift and max_turn must be >= 0")
    K = len(scan)
    if not (len(place) == len(T) == K):
        raise ValueError("scan, place and T must have the same length")
    L = np.asarray(lengths, dtype=float)
    by_place: dict[str, list[int]] = {}
    for k in range(K):
        if T[k] is not None:
            by_place.setdefault(place[k], []).append(k)
    out = np.zeros(K, dtype=bool)
    for ks in by_place.values():
        for a in ks:
            i = scan[a]
            if odometry[i] is None:
                continue
            for b in ks:
                j = scan[b]
                if j == i or odometry[j] is None or not abs(L[i] - L[j]) <= distance:
                    continue
                pred = T[b] @ (odometry[j].inv() @ odometry[i])
                e = pred.inv() @ T[a]
                if e.distance <= max_shift and abs(e.theta) <= max_turn:
                    out[a] = True
                    break
    return out
