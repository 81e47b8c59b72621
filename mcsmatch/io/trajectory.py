"""Pose trajectories: TUM files, planar quaternions, and poses at scan times.

Ground truth often comes apart from the scans: a TUM trajectory file from a motion-capture system
or a SLAM run (``timestamp tx ty tz qx qy qz qw`` per line, seconds, metres, a unit quaternion),
or a second odometry topic in a ROS bag. This module reads and writes TUM files and finds the pose
at each scan's timestamp, so any scan source can take ``truth=PATH``
(:func:`~mcsmatch.io.sources.open_scans`).

Conventions
-----------
* **Planar poses.** ``(x, y, theta)``: ``z`` is ignored; the heading is the yaw of the
  quaternion, ``2 atan2(qz, qw)`` when ``qx = qy = 0`` (exact for planar poses), else
  ``atan2(2 (qw qz + qx qy), 1 - 2 (qy^2 + qz^2))``.
* **Lossless yaw.** :func:`quaternion_from_yaw` writes ``(0, 0, sin(theta/2), cos(theta/2))``,
  nudged by at most a few units in the last place so that :func:`yaw_from_quaternion` gives
  ``theta`` back bit for bit (the plain formula misses by one ulp for about 8 % of angles; the
  nudge changes the quaternion by ~1e-16, far below any sensor's precision).
* **Pose at a time** (:func:`poses_at`): a sample stamped exactly at the time (within 1 ns) is
  taken as it is; otherwise the pose is interpolated linearly (heading along the shorter arc)
  between the samples just before and after, when they are at most ``max_gap`` seconds apart;
  otherwise there is no pose (``None``). A sample whose pose is NaN means "unknown at this time"
  (the ROS bag writer's way of saying so) and is never interpolated across.
  ``max_gap`` defaults to :data:`MAX_GAP` = 0.5 s: odometry and ground truth are published at
  10-100 Hz on today's robots and at 5-20 Hz in the CARMEN-era logs, so 0.5 s spans several
  missed samples but never a stop-and-go of a moving robot.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..errors import LogFormatError
from ..geometry import Pose2D
from ..scan import Scan

__all__ = [
    "MAX_GAP",
    "read_tum",
    "write_tum",
    "poses_at",
    "apply_truth",
    "without_truth",
    "yaw_from_quaternion",
    "quaternion_from_yaw",
    "stamp_to_ns",
    "ns_to_stamp",
]

#: Longest gap (seconds) between two trajectory samples that a pose is interpolated across.
MAX_GAP = 0.5
_EXACT_NS = 1  # a sample within 1 ns of the time is "at" the time


def stamp_to_ns(t: float) -> int:
    """Seconds (float) to integer nanoseconds, rounded to the nearest ns.

    ``ns_to_stamp(stamp_to_ns(t)) == t`` for every timestamp with at most 9 decimals (all log
    formats mcsmatch reads), because Python's integer division is correctly rounded.
    """
    p, q = float(t).as_integer_ratio()
    return (2 * p * 10**9 + q) // (2 * q)  # exact rational arithmetic, rounded half up


def ns_to_stamp(ns: int) -> float:
    """Integer nanoseconds to seconds, correctly rounded (``ns / 10**9`` on Python ints)."""
    return int(ns) / 10**9


def yaw_from_quaternion(qx: float, qy: float, qz: float, qw: float) -> float:
    """Yaw (radians) of a unit quaternion; ``2 atan2(qz, qw)`` for a planar one. O(1)."""
    if qx == 0.0 and qy == 0.0:
        return 2.0 * math.atan2(qz, qw)
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def quaternion_from_yaw(theta: float) -> tuple[float, float, float, float]:
    """``(qx, qy, qz, qw)`` of a rotation by ``theta`` about z, exact under the inverse.

    The result satisfies ``yaw_from_quaternion(*q) == theta`` bit for bit for every finite
    ``theta`` in ``[-2 pi, 2 pi]`` (a search over at most 9 x 9 ulp nudges of ``qz``, ``qw``;
    usually none is needed). O(1).

    >>> q = quaternion_from_yaw(0.1)
    >>> yaw_from_quaternion(*q) == 0.1
    True
    """
    z, w = math.sin(theta / 2.0), math.cos(theta / 2.0)
    if 2.0 * math.atan2(z, w) == theta:
        return (0.0, 0.0, z, w)
    for dz in (0, 1, -1, 2, -2, 3, -3, 4, -4):
        zz = _nudge(z, dz)
        for dw in (0, 1, -1, 2, -2, 3, -3, 4, -4):
            ww = _nudge(w, dw)
            if 2.0 * math.atan2(zz, ww) == theta:
                return (0.0, 0.0, zz, ww)
    return (0.0, 0.0, z, w)


def _nudge(x: float, steps: int) -> float:
    toward = math.inf if steps > 0 else -math.inf
    for _ in range(abs(steps)):
        x = math.nextafter(x, toward)
    return x


# ----------------------------------------------------------------------------------------------
# TUM files
# ----------------------------------------------------------------------------------------------
def read_tum(path: str | os.PathLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Read a TUM trajectory file: ``(times (M,) s, poses (M, 3) [x m, y m, theta rad])``.

    Lines are ``timestamp tx ty tz qx qy qz qw``; ``#`` comments and blank lines are skipped.
    Samples are returned sorted by time (stable). O(M log M).

    Raises
    ------
    LogFormatError
        Missing file, a line with other than 8 numbers (naming ``file:line``), or no sample.
    """
    name = os.fspath(path)
    try:
        with open(name, encoding="utf-8", errors="replace") as fh:
            lines = fh.readlines()
    except OSError as exc:
        raise LogFormatError(f"cannot read TUM trajectory ({exc.strerror or exc})",
                             path=name) from exc
    times, poses = [], []
    for k, line in enumerate(lines, start=1):
        tokens = line.split()
        if not tokens or tokens[0].startswith("#"):
            continue
        if len(tokens) != 8:
            raise LogFormatError(f"TUM line needs 8 numbers (t x y z qx qy qz qw), got "
                                 f"{len(tokens)}", path=name, line=k)
        try:
            t, x, y, _z, qx, qy, qz, qw = (float(v) for v in tokens)
        except ValueError:
            raise LogFormatError("TUM line has a non-numeric value", path=name, line=k) from None
        if not all(math.isfinite(v) for v in (t, x, y, qx, qy, qz, qw)):
            raise LogFormatError("TUM line has a non-finite value", path=name, line=k)
        times.append(t)
        poses.append((x, y, yaw_from_quaternion(qx, qy, qz, qw)))
    if not times:
        raise LogFormatError("TUM trajectory has no pose", path=name)
    t_arr = np.asarray(times, dtype=np.float64)
    order = np.argsort(t_arr, kind="stable")
    return t_arr[order], np.asarray(poses, dtype=np.float64)[order]


def write_tum(path: str | os.PathLike, times: Sequence[float],
              poses: Sequence[Pose2D | Sequence[float]]) -> int:
    """Write a planar trajectory as a TUM file (``%.9f`` time, ``repr`` values); return M.

    The yaw is written through :func:`quaternion_from_yaw`, so :func:`read_tum` gives back
    exactly the ``(x, y, theta)`` written. O(M).
    """
    with open(os.fspath(path), "w", encoding="utf-8") as fh:
        fh.write("# timestamp tx ty tz qx qy qz qw (mcsmatch: planar poses)\n")
        n = 0
        for t, p in zip(times, poses, strict=True):
            x, y, theta = p.as_xytheta() if isinstance(p, Pose2D) else (float(v) for v in p)
            q = quaternion_from_yaw(theta)
            fh.write(f"{t:.9f} {x!r} {y!r} 0.0 {q[0]!r} {q[1]!r} {q[2]!r} {q[3]!r}\n")
            n += 1
    return n


# ----------------------------------------------------------------------------------------------
# poses at scan times
# ----------------------------------------------------------------------------------------------
def poses_at(times: NDArray[np.float64], poses: NDArray[np.float64], query: Sequence[float], *,
             max_gap: float = MAX_GAP) -> list[Pose2D | None]:
    """The pose at each query time (see the module notes): exact sample, interpolation or None.

    Parameters
    ----------
    times : ndarray, shape (M,)
        Sample times (seconds), sorted ascending.
    poses : ndarray, shape (M, 3)
        ``[x, y, theta]`` per sample; a NaN row is "unknown".
    query : sequence of float
        The times wanted (seconds).
    max_gap : float
        Longest span (seconds) interpolated across.

    Returns
    -------
    list of Pose2D or None
        One per query time. O((M + Q) log M).
    """
    if not (math.isfinite(max_gap) and max_gap >= 0):
        raise ValueError(f"max_gap must be finite and >= 0, got {max_gap!r}")
    times = np.asarray(times, dtype=np.float64)
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    out: list[Pose2D | None] = []
    if times.size == 0:
        return [None] * len(query)
    t_ns = np.array([stamp_to_ns(float(t)) for t in times], dtype=np.int64)
    for q in query:
        q_ns = stamp_to_ns(float(q))
        i = int(np.searchsorted(t_ns, q_ns, side="left"))
        exact = [j for j in (i, i - 1) if 0 <= j < t_ns.size and abs(t_ns[j] - q_ns) <= _EXACT_NS]
        if exact:
            row = poses[exact[0]]
            out.append(Pose2D(*row) if np.all(np.isfinite(row)) else None)
            continue
        if i == 0 or i >= t_ns.size:
            out.append(None)
            continue
        a, b = poses[i - 1], poses[i]
        ta, tb = float(times[i - 1]), float(times[i])
        if tb - ta > max_gap or not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            out.append(None)
            continue
        f = (float(q) - ta) / (tb - ta)
        dtheta = math.remainder(b[2] - a[2], 2.0 * math.pi)
        out.append(Pose2D(a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]),
                          a[2] + f * dtheta))
    return out


def apply_truth(scans: Sequence[Scan], path: str | os.PathLike, *,
                max_gap: float = MAX_GAP) -> list[Scan]:
    """Copies of ``scans`` whose ``true_pose`` is the TUM trajectory's pose at their timestamp.

    A scan with no pose in the trajectory (outside it, or in a gap over ``max_gap``) gets
    ``true_pose=None``. O((M + N) log M).

    Raises
    ------
    LogFormatError
        The TUM file is missing or malformed, or not one scan falls within the trajectory (the
        clocks differ, most likely: the message gives both time ranges).
    """
    times, poses = read_tum(path)
    truth = poses_at(times, poses, [s.timestamp for s in scans], max_gap=max_gap)
    if scans and all(p is None for p in truth):
        raise LogFormatError(
            f"no scan time falls within the trajectory ({times[0]:.3f}..{times[-1]:.3f} s; the "
            f"scans span {scans[0].timestamp:.3f}..{scans[-1].timestamp:.3f} s)",
            path=os.fspath(path))
    return [_with_truth(s, p) for s, p in zip(scans, truth, strict=True)]


def without_truth(scans: Sequence[Scan]) -> list[Scan]:
    """Copies of ``scans`` without ground truth (``true_pose=None``): a raw log's own poses
    are its odometry, not a truth to judge against. O(N)."""
    return [_with_truth(s, None) for s in scans]


def _with_truth(scan: Scan, pose: Pose2D | None) -> Scan:
    return Scan(ranges=scan.ranges, angles=scan.angles, timestamp=scan.timestamp,
                odometry=scan.odometry, true_pose=pose, max_range=scan.max_range,
                min_range=scan.min_range, device_timestamp=scan.device_timestamp,
                index=scan.index)
