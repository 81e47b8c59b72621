"""What recall a run allows: the share of (scan, place) pairs a place could be recognised in.

A 180° laser facing away from a place shares almost nothing with it: even a perfect matcher on
single-scan places cannot recognise those pairs. Issue 9 asks for the **bound** this puts on
recall at 1 m, counting a place as able to hold every view the run offers before the query:

a pair (query ``i``, place ``p``) within ``radius`` (true poses) is *reachable* when the query
faces within ``see_angle`` of the place, or when some other scan ``j`` lies within ``radius`` of
the place and faces within ``see_angle`` of the query, and ``j`` is a view the place could hold
by then: from the place's own visit (within ``own_visit`` metres of path of the place scan) or
from at least ``before`` metres of path before the query. Scans within ``before`` metres of path
of the query never count (the query's own approach is not a view of the place).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..recognition import TopologicalMap
from ..recognition.selection import path_lengths
from ..scan import Scan

__all__ = ["recall_bound"]


def recall_bound(scans: Sequence[Scan], tmap: TopologicalMap, *, radius: float = 1.0,
                 see_angle: float = math.pi / 2, own_visit: float = 4.0, before: float = 5.0,
                 exclude_own: bool = True) -> tuple[float, int]:
    """The fraction of pairs within ``radius`` that some admissible view makes recognisable.

    Parameters
    ----------
    scans : sequence of Scan
        The run, with true poses (scans without are left out).
    tmap : TopologicalMap
        Places built from this run (``scan_index``, ``true_pose``).
    radius : float
        Pair and view distance (m), 1 m.
    see_angle : float
        Heading agreement (rad), 90°: what a 180° laser shares with another scan.
    own_visit, before : float
        Path lengths (m) of the place's own visit and of the query's own approach.
    exclude_own : bool
        Leave out the place's own scan as a query (as the evaluation does).

    Returns
    -------
    (bound, pairs) : (float, int)
        The reachable fraction (NaN without pairs) and the number of pairs within ``radius``.

    Notes
    -----
    O(pairs * scans within ``radius`` of a place).
    """
    L = path_lengths(scans)
    ok = np.array([s.true_pose is not None for s in scans])
    xy = np.array([[s.true_pose.x, s.true_pose.y] if s.true_pose is not None else [np.nan] * 2
                   for s in scans]).reshape(-1, 2)
    th = np.array([s.true_pose.theta if s.true_pose is not None else np.nan for s in scans])

    def turn(a, b):
        return np.abs((np.asarray(a) - b + np.pi) % (2 * np.pi) - np.pi)

    reachable = total = 0
    for p in tmap.places:
        if p.true_pose is None:
            continue
        d = np.hypot(xy[:, 0] - p.true_pose.x, xy[:, 1] - p.true_pose.y)
        near = np.nonzero(ok & (d <= radius))[0]
        if near.size == 0:
            continue
        Lp = L[p.scan_index] if 0 <= p.scan_index < len(L) else math.nan
        for i in near:
            if exclude_own and i == p.scan_index:
                continue
            total += 1
            if turn(th[i], p.true_pose.theta) <= see_angle:
                reachable += 1
                continue
            j = near[near != i]
            far_from_query = np.abs(L[j] - L[i]) >= before
            admissible = far_from_query & ((np.abs(L[j] - Lp) <= own_visit) | (L[j] <= L[i]))
            if np.any(admissible & (turn(th[j], th[i]) <= see_angle)):
                reachable += 1
    return (reachable / total if total else math.nan), total
