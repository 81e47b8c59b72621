"""ACFR Victoria Park (Sydney): laser scans, dead reckoning and tree detections as point features.

The data set of Guivant and Nebot (ACFR, the group of Bailey et al.): a utility car with a SICK
laser drives about 4 km through a park; tree trunks are natural point features, so the data set
exercises the point-feature matchers (§4 triads, §5 MCS) with real, cluttered detections.

Files read (``root`` is the ``victoria_park`` directory of the shared datasets):

* ``victoria_park_ascii.zip`` -> ``LASER.txt`` (read from the zip, never extracted): one line of
  7230 x 362 numbers ``[t, r_0 .. r_360]``; beam ``k`` points at ``k * 0.5`` degrees with 90
  degrees straight ahead, so in the sensor frame (x ahead, y left) its angle is
  ``k * 0.5 - 90`` degrees, ``-90 .. +90``; ranges in metres; 81.91 m means no return.
* ``acfr_mat/aa3_dr.mat``: ``speed`` (m/s, measured at the rear left wheel), ``steering`` (rad),
  ``time`` (ms, 40 Hz) - integrated into the dead-reckoning trajectory, see
  :func:`integrate_dead_reckoning`.
* ``rfs_slam_derived/measurements.dat``: ``time range bearing diameter`` tree detections made by
  ACFR's ``detectTrees`` from the same laser frames.

Clocks: ASCII time = .mat time / 1000 - 20.967 s (PROVENANCE.txt). Everything returned is on the
ASCII clock (the clock of ``LASER.txt`` and ``measurements.dat``).
"""

from __future__ import annotations

import logging
import math
import os
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import LogFormatError
from ..features import FeatureSet
from ..geometry import Pose2D
from ..scan import Scan

__all__ = [
    "VictoriaPark",
    "VehicleModel",
    "read_victoria_park",
    "read_laser",
    "read_tree_detections",
    "read_dead_reckoning",
    "integrate_dead_reckoning",
    "MAT_TO_ASCII_OFFSET",
    "MAX_RANGE",
    "TREE_TIME_TOLERANCE",
]

logger = logging.getLogger(__name__)

#: ASCII time = .mat time (s) - this (PROVENANCE.txt; checked against lasersampling.txt).
MAT_TO_ASCII_OFFSET = 20.967
#: Readings at or above this are "no reflexion" (acfr_mat/info.txt: above 8000 cm); the no-return
#: code in LASER.txt is 81.91 m (a few 81.87 m).
MAX_RANGE = 80.0
#: A tree detection belongs to the scan whose time is within this many seconds (the laser period
#: is 0.214 s; detections and scans share printed 1 ms stamps, so matches are exact in practice).
TREE_TIME_TOLERANCE = 0.01
N_BEAMS = 361
_ANGLES = np.radians(np.arange(N_BEAMS) * 0.5 - 90.0)
_ANGLES.setflags(write=False)


@dataclass(frozen=True, slots=True)
class VehicleModel:
    """ACFR utility-car geometry (acfr_mat/info.txt, car.bmp), metres.

    Attributes
    ----------
    a : float
        Laser ahead of the rear axle (0.95 m).
    b : float
        Laser to the side of the vehicle centre line (0.5 m).
    H : float
        Rear-axle centre to the left rear wheel carrying the speed encoder (0.76 m).
    L : float
        Wheel base (2.83 m).
    """

    a: float = 0.95
    b: float = 0.5
    H: float = 0.76
    L: float = 2.83


@dataclass(frozen=True, eq=False)
class VictoriaPark:
    """Scans, tree features and dead reckoning of the Victoria Park run (ASCII clock).

    Attributes
    ----------
    scans : list of Scan
        Laser scans, 361 beams from -90 to +90 degrees (0.5 degree step), ``max_range`` 80 m,
        ``odometry`` the dead-reckoning laser pose at the scan time, ``true_pose`` None (the
        data set has no ground truth), ``index`` the scan's position in ``LASER.txt``.
    tree_features : list of FeatureSet
        One per scan: the tree detections of that scan as :attr:`PointKind.POINT` features,
        ``(P, 2)`` points in the laser frame (metres). Empty when no tree was detected.
    tree_diameters : list of ndarray
        One ``(P,)`` array per scan, the detected trunk diameters (metres).
    dead_reckoning : tuple of (ndarray, ndarray)
        ``(times (M,) s, poses (M, 3) [x m, y m, theta rad])``: the laser pose ``T_odom_laser``
        integrated from ``aa3_dr.mat``, starting at the identity.
    """

    scans: list[Scan]
    tree_features: list[FeatureSet]
    tree_diameters: list[NDArray[np.float64]]
    dead_reckoning: tuple[NDArray[np.float64], NDArray[np.float64]]

    def __len__(self) -> int:
        return len(self.scans)

    def __repr__(self) -> str:
        n_trees = sum(f.n_points for f in self.tree_features)
        return (f"VictoriaPark(scans={len(self.scans)}, tree_detections={n_trees}, "
                f"dead_reckoning={self.dead_reckoning[0].size} samples)")


def _frozen(a: NDArray) -> NDArray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def _need(path: Path) -> Path:
    if not path.exists():
        raise LogFormatError("missing Victoria Park file", path=str(path))
    return path


# ----------------------------------------------------------------------------------------------
# laser
# ----------------------------------------------------------------------------------------------
def read_laser(zip_path: str | os.PathLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Read ``LASER.txt`` from the ACFR ASCII zip without extracting it.

    Returns
    -------
    times : ndarray, shape (N,)
        Scan times, seconds (ASCII clock).
    ranges : ndarray, shape (N, 361)
        Ranges in metres, beam ``k`` at ``k * 0.5 - 90`` degrees in the sensor frame.

    Raises
    ------
    LogFormatError
        Missing or corrupt zip, no ``LASER.txt``, or a number count that is not a multiple of 362.

    Notes
    -----
    One vectorised parse (``numpy.fromstring``) of the 15.5 MB line: about 0.25 s. O(N).
    """
    zp = _need(Path(zip_path))
    try:
        with zipfile.ZipFile(zp) as z:
            data = z.read("LASER.txt")
    except (zipfile.BadZipFile, KeyError, OSError) as exc:
        raise LogFormatError(f"cannot read LASER.txt from the zip ({exc})", path=str(zp)) from exc
    text = data.decode("ascii", errors="replace")
    try:
        with warnings.catch_warnings():
            # older numpy warns (DeprecationWarning) instead of raising on a non-numeric token
            warnings.simplefilter("error", DeprecationWarning)
            values = np.fromstring(text, sep=" ")  # any whitespace (the file is tab-separated)
    except (ValueError, DeprecationWarning) as exc:
        raise LogFormatError(f"LASER.txt holds a non-numeric token ({exc})", path=str(zp)) from exc
    if values.size == 0 or values.size % (N_BEAMS + 1):
        raise LogFormatError(f"LASER.txt: expected a multiple of {N_BEAMS + 1} numbers, got "
                             f"{values.size}", path=str(zp))
    table = values.reshape(-1, N_BEAMS + 1)
    if not np.all(np.isfinite(table)):
        raise LogFormatError("LASER.txt holds non-finite values", path=str(zp))
    return _frozen(table[:, 0]), _frozen(table[:, 1:])


# ----------------------------------------------------------------------------------------------
# dead reckoning
# ----------------------------------------------------------------------------------------------
def integrate_dead_reckoning(
    times: NDArray[np.float64],
    speed: NDArray[np.float64],
    steering: NDArray[np.float64],
    model: VehicleModel = VehicleModel(),
    start: Pose2D | None = None,
) -> NDArray[np.float64]:
    """Integrate the ACFR vehicle model: the laser pose over time from wheel speed and steering.

    Parameters
    ----------
    times : ndarray, shape (M,)
        Sample times, seconds, non-decreasing.
    speed : ndarray, shape (M,)
        Speed of the rear left wheel ``v_e`` (m/s).
    steering : ndarray, shape (M,)
        Steering angle ``alpha`` (rad).
    model : VehicleModel
        Vehicle geometry.
    start : Pose2D, optional
        Laser pose at ``times[0]`` (default: the identity).

    Returns
    -------
    ndarray, shape (M, 3)
        ``[x, y, theta]`` of the laser (metres, radians, theta unwrapped).

    Notes
    -----
    Guivant and Nebot's model (IEEE T-RA 17(3), 2001): the rear-axle centre speed is
    ``v_c = v_e / (1 - tan(alpha) H / L)`` and the laser, ``a`` ahead and ``b`` to the side of it,
    moves as

    .. math::
        \\dot x = v_c \\cos\\phi - \\frac{v_c}{L}\\tan\\alpha\\,(a\\sin\\phi + b\\cos\\phi),\\quad
        \\dot y = v_c \\sin\\phi + \\frac{v_c}{L}\\tan\\alpha\\,(a\\cos\\phi - b\\sin\\phi),\\quad
        \\dot\\phi = \\frac{v_c}{L}\\tan\\alpha .

    Euler steps with sample ``k``'s inputs held over ``[t_k, t_{k+1})``; vectorised with cumulative
    sums, O(M).
    """
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    v_e = np.asarray(speed, dtype=np.float64).reshape(-1)
    alpha = np.asarray(steering, dtype=np.float64).reshape(-1)
    if not (t.shape == v_e.shape == alpha.shape):
        raise LogFormatError(f"dead reckoning: times, speed, steering differ in length "
                             f"({t.size}, {v_e.size}, {alpha.size})")
    if t.size and not (np.all(np.isfinite(t)) and np.all(np.isfinite(v_e))
                       and np.all(np.isfinite(alpha))):
        raise LogFormatError("dead reckoning: non-finite samples")
    if t.size > 1 and np.any(np.diff(t) < 0):
        raise LogFormatError("dead reckoning: times go backwards")
    start = Pose2D.identity() if start is None else start
    poses = np.empty((t.size, 3))
    if t.size == 0:
        return poses
    tan_a = np.tan(alpha)
    v_c = v_e / (1.0 - tan_a * model.H / model.L)
    omega = v_c / model.L * tan_a
    dt = np.diff(t)
    phi = start.theta + np.concatenate([[0.0], np.cumsum(omega[:-1] * dt)])
    p = phi[:-1]
    w = omega[:-1]
    vc = v_c[:-1]
    dx = (vc * np.cos(p) - w * (model.a * np.sin(p) + model.b * np.cos(p))) * dt
    dy = (vc * np.sin(p) + w * (model.a * np.cos(p) - model.b * np.sin(p))) * dt
    poses[:, 0] = start.x + np.concatenate([[0.0], np.cumsum(dx)])
    poses[:, 1] = start.y + np.concatenate([[0.0], np.cumsum(dy)])
    poses[:, 2] = phi
    return poses


def read_dead_reckoning(
    mat_path: str | os.PathLike, model: VehicleModel = VehicleModel()
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Read ``aa3_dr.mat`` and integrate it: ``(times (M,) s ASCII clock, poses (M, 3))``.

    Poses as :func:`integrate_dead_reckoning` (theta unwrapped), starting at the identity. O(M).
    """
    import scipy.io

    mp = _need(Path(mat_path))
    try:
        mat = scipy.io.loadmat(mp)
        t_ms = np.asarray(mat["time"], dtype=np.float64).reshape(-1)
        speed = np.asarray(mat["speed"], dtype=np.float64).reshape(-1)
        steering = np.asarray(mat["steering"], dtype=np.float64).reshape(-1)
    except (KeyError, ValueError, OSError, NotImplementedError) as exc:
        raise LogFormatError(f"cannot read speed/steering/time ({exc})", path=str(mp)) from exc
    times = t_ms / 1000.0 - MAT_TO_ASCII_OFFSET
    return _frozen(times), _frozen(integrate_dead_reckoning(times, speed, steering, model))


def _pose_at(times: NDArray, poses: NDArray, t: NDArray) -> NDArray:
    """Linear interpolation of ``(M, 3)`` poses (theta unwrapped) at times ``t``, clamped."""
    return np.column_stack([np.interp(t, times, poses[:, j]) for j in range(3)])


# ----------------------------------------------------------------------------------------------
# trees
# ----------------------------------------------------------------------------------------------
def read_tree_detections(path: str | os.PathLike) -> NDArray[np.float64]:
    """Read ``measurements.dat``: ``(D, 4)`` rows ``[time s, range m, bearing rad, diameter m]``.

    The bearing is in the laser's own convention (0 .. pi, pi/2 straight ahead); subtract
    ``pi/2`` for the sensor frame. O(D).
    """
    mp = _need(Path(path))
    try:
        rows = np.loadtxt(mp, dtype=np.float64, ndmin=2)
    except ValueError as exc:
        raise LogFormatError(f"cannot parse tree detections ({exc})", path=str(mp)) from exc
    if rows.size == 0:
        return _frozen(rows.reshape(0, 4))
    if rows.shape[1] != 4 or not np.all(np.isfinite(rows)):
        raise LogFormatError(f"expected finite rows of 4 numbers, got shape {rows.shape}",
                             path=str(mp))
    return _frozen(rows)


def _assign_trees(scan_times: NDArray, rows: NDArray, tolerance: float) -> NDArray[np.int64]:
    """Index of the scan each detection belongs to (nearest time within tolerance), else -1."""
    if scan_times.size == 0 or rows.shape[0] == 0:
        return np.full(rows.shape[0], -1, dtype=np.int64)
    t = rows[:, 0]
    j = np.clip(np.searchsorted(scan_times, t), 1, scan_times.size - 1) if scan_times.size > 1 \
        else np.zeros(t.size, dtype=np.int64)
    if scan_times.size > 1:
        left = np.abs(t - scan_times[j - 1]) <= np.abs(t - scan_times[j])
        j = np.where(left, j - 1, j)
    ok = np.abs(t - scan_times[j]) <= tolerance
    return np.where(ok, j, -1).astype(np.int64)


# ----------------------------------------------------------------------------------------------
# everything
# ----------------------------------------------------------------------------------------------
def read_victoria_park(
    root: str | os.PathLike,
    *,
    max_scans: int | None = None,
    start: int = 0,
    model: VehicleModel = VehicleModel(),
    tree_time_tolerance: float = TREE_TIME_TOLERANCE,
) -> VictoriaPark:
    """Read the Victoria Park run: scans with dead-reckoning odometry and per-scan tree features.

    Parameters
    ----------
    root : str or os.PathLike
        The ``victoria_park`` directory (with ``victoria_park_ascii.zip``, ``acfr_mat/`` and
        ``rfs_slam_derived/``).
    max_scans : int, optional
        Keep at most this many scans (from ``start``).
    start : int
        Index of the first scan kept (0 .. 7229).
    model : VehicleModel
        Vehicle geometry for the dead reckoning.
    tree_time_tolerance : float
        Seconds between a detection's time and its scan's time (default
        :data:`TREE_TIME_TOLERANCE`, 10 ms; the stamps agree exactly). Detections farther from
        every kept scan are dropped (the 19 scans at the end of the run that ``LASER.txt`` lacks
        still have detections in ``measurements.dat``).

    Returns
    -------
    VictoriaPark

    Raises
    ------
    LogFormatError
        A file is missing or corrupt.
    ValueError
        Bad ``start`` / ``max_scans``.

    Notes
    -----
    Tree ``(range r, bearing b)`` becomes the sensor-frame point
    ``r (cos(b - pi/2), sin(b - pi/2))``: the laser's bearing 0 is its right-hand side, pi/2
    straight ahead (checked: detections lie on laser returns of their own scan). Dead-reckoning
    poses are interpolated linearly at the scan times (held at the first sample for the scans
    before the first DR sample at 0.973 s; the car is standing still then). Measured: 1.0 s for
    all 7230 scans, 0.28 s with ``max_scans=100`` (the laser parse, 0.25 s, and the dead
    reckoning are always done in full; building Scans and FeatureSets is the rest). O(N + M + D).

    Examples
    --------
    >>> vp = read_victoria_park(DATA / "victoria_park", max_scans=3)  # doctest: +SKIP
    >>> len(vp.scans), vp.scans[0].n_beams  # doctest: +SKIP
    (3, 361)
    """
    if not isinstance(start, int) or start < 0:
        raise ValueError(f"start must be a non-negative int, got {start!r}")
    if max_scans is not None and (not isinstance(max_scans, int) or max_scans < 0):
        raise ValueError(f"max_scans must be a non-negative int or None, got {max_scans!r}")
    if not (math.isfinite(tree_time_tolerance) and tree_time_tolerance >= 0):
        raise ValueError(f"tree_time_tolerance must be >= 0, got {tree_time_tolerance!r}")
    base = Path(root)
    if not base.is_dir():
        raise LogFormatError("not a Victoria Park directory", path=str(base))
    times, ranges = read_laser(base / "victoria_park_ascii.zip")
    dr_times, dr_poses = read_dead_reckoning(base / "acfr_mat" / "aa3_dr.mat", model)
    rows = read_tree_detections(base / "rfs_slam_derived" / "measurements.dat")
    stop = times.size if max_scans is None else min(times.size, start + max_scans)
    keep = np.arange(min(start, times.size), stop)
    scan_times = times[keep]
    odo = _pose_at(dr_times, dr_poses, scan_times) if dr_times.size else None
    owner = _assign_trees(scan_times, rows, tree_time_tolerance)
    n_dropped = int(np.sum(owner < 0))
    if n_dropped:
        logger.info("Victoria Park: %d of %d tree detections match no kept scan within %.3f s",
                    n_dropped, rows.shape[0], tree_time_tolerance)
    order = np.argsort(owner, kind="stable")
    owner_sorted = owner[order]
    bounds = np.searchsorted(owner_sorted, np.arange(keep.size + 1))
    scans, features, diameters = [], [], []
    for i, k in enumerate(keep):
        scans.append(Scan(
            ranges=ranges[k],
            angles=_ANGLES,
            timestamp=float(times[k]),
            odometry=None if odo is None else Pose2D(*odo[i]),
            true_pose=None,
            max_range=MAX_RANGE,
            min_range=0.0,
            index=int(k),
        ))
        sel = order[bounds[i]:bounds[i + 1]]
        r, b = rows[sel, 1], rows[sel, 2] - math.pi / 2
        features.append(FeatureSet.from_points(np.column_stack([r * np.cos(b), r * np.sin(b)])))
        diameters.append(_frozen(rows[sel, 3]))
    logger.debug("Victoria Park: %d scans, %d tree detections", len(scans),
                 rows.shape[0] - n_dropped)
    return VictoriaPark(scans=scans, tree_features=features, tree_diameters=diameters,
                        dead_reckoning=(dr_times, dr_poses))
