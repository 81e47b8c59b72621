"""Loop closure over a whole log (issue 9 item 5): every scan a query against the earlier run.

(Work in progress: the protocol helpers first.)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from .errors import ScanError
from .scan import Scan

__all__ = ["travel_distances"]


def travel_distances(scans: Sequence[Scan], *, source: str = "auto") -> NDArray[np.float64]:
    """Cumulative path length (m) at each scan, from the odometry or the true poses.

    ``source="auto"`` uses the odometry when every scan has it (what the robot knows), else the
    true poses; ``"odometry"`` or ``"true"`` force one. Raises ScanError when it is missing.
    """
    if source not in ("auto", "odometry", "true"):
        raise ValueError(f"source must be 'auto', 'odometry' or 'true', got {source!r}")
    if source == "auto":
        source = "odometry" if all(s.odometry is not None for s in scans) else "true"
    attr = "odometry" if source == "odometry" else "true_pose"
    poses = [getattr(s, attr) for s in scans]
    if any(p is None for p in poses):
        raise ScanError(f"travel distances need a {attr} on every scan")
    if not poses:
        return np.zeros(0)
    xy = np.array([[p.x, p.y] for p in poses])
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
