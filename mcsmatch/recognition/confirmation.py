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

How the defaults were chosen (``experiments`` not needed: replayed on the accepted records of
``evaluate --gate none``, docs/results.md "Confirmation by a neighbouring scan"): 2 m of path
keeps 94 % of the true recognitions on Intel and 83 % on ACES and drops every Intel false one
and 13 of the 17 on ACES; 1 m keeps 74 % / 68 %, 3 m no more false dropped. The tolerance
(0.5 m, 0.2 rad) is a little more than the ground-truth gate of a true recognition (0.4 m,
0.1 rad) in distance, twice it in angle (two true recognitions may each be off by the gate);
0.3 m / 0.1 rad loses 6 % of the true ones, 1.0 m / 0.3 rad lets false ones confirm each other.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..geometry import Pose2D

__all__ = ["CONFIRM_DISTANCE", "CONFIRM_SHIFT", "CONFIRM_TURN", "confirmed"]

#: Path (m) either side of a scan within which a neighbour may confirm its recognition.
CONFIRM_DISTANCE = 2.0
#: Largest disagreement (m, rad) between a recognition and a neighbour's, carried by odometry.
CONFIRM_SHIFT = 0.5
CONFIRM_TURN = 0.2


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
