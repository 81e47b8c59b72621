"""The laser scan: one sweep of range readings, with optional odometry and ground-truth poses.

This is the first stage of the pipeline ``scan -> features -> matcher -> pose -> place decision``.
Readings are classified into three kinds, which feature extraction (§3 of Bailey et al.) needs:

* **valid**: finite and within ``[min_range, max_range)``;
* **no return**: ``+inf`` or at/above ``max_range`` (nothing within range: the background is far);
* **unknown**: NaN, ``-inf`` or below ``min_range`` (an error code, dazzle, too close: nothing is
  known about that direction).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._arrays import frozen_array
from .errors import ScanError
from .geometry import Pose2D

__all__ = ["Scan"]


@dataclass(frozen=True, eq=False, slots=True)
class Scan:
    """One 2D laser scan in the sensor frame (x forward, y left, angles counter-clockwise).

    Parameters
    ----------
    ranges : array_like, shape (n,)
        Range readings in metres. NaN and infinities are allowed (see the module docstring).
        Finite negative ranges are rejected.
    angles : array_like, shape (n,)
        Beam angles in radians, finite and strictly increasing.
    timestamp : float
        Acquisition time in seconds (host clock for live devices, log time for files).
    odometry : Pose2D, optional
        Raw odometry pose ``T_odom_robot`` at the scan (drifts; used for the predicted pose).
    true_pose : Pose2D, optional
        Ground-truth pose ``T_world_robot`` (simulator or SLAM-corrected log); for evaluation only.
    max_range : float
        Readings at or above this are "no return" (metres). Default 30 m, the paper's laser.
    min_range : float
        Readings below this are "unknown" (metres).
    device_timestamp : float, optional
        The device's own clock (seconds) for live captures; ``timestamp`` is then the host's
        monotonic clock.
    index : int
        Position of the scan in its run or log (-1 when unknown).

    Examples
    --------
    >>> s = Scan.from_fov([1.0, 2.0, float("inf")], fov=math.pi / 2)
    >>> s.n_beams, int(s.valid_mask.sum()), s.points().shape
    (3, 2, (2, 2))
    """

    ranges: NDArray[np.float64]
    angles: NDArray[np.float64]
    timestamp: float = 0.0
    odometry: Pose2D | None = None
    true_pose: Pose2D | None = None
    max_range: float = 30.0
    min_range: float = 0.0
    device_timestamp: float | None = None
    index: int = -1
    _valid: NDArray[np.bool_] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        ranges = frozen_array(self.ranges, name="Scan.ranges", shape=(None,))
        angles = frozen_array(self.angles, name="Scan.angles", shape=(None,))
        if ranges.shape != angles.shape:
            raise ScanError(
                f"Scan: ranges and angles differ in length ({ranges.size} vs {angles.size})"
            )
        if not np.all(np.isfinite(angles)):
            raise ScanError("Scan.angles must all be finite")
        if angles.size > 1 and not np.all(np.diff(angles) > 0):
            raise ScanError("Scan.angles must be strictly increasing")
        finite = np.isfinite(ranges)
        if np.any(ranges[finite] < 0):
            raise ScanError("Scan.ranges has negative finite readings")
        if not (math.isfinite(self.max_range) and self.max_range > 0):
            raise ScanError(f"Scan.max_range must be finite and positive, got {self.max_range}")
        if not (math.isfinite(self.min_range) and 0 <= self.min_range < self.max_range):
            raise ScanError(f"Scan.min_range must be in [0, max_range), got {self.min_range}")
        if not math.isfinite(float(self.timestamp)):
            raise ScanError("Scan.timestamp must be finite")
        for name in ("odometry", "true_pose"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, Pose2D):
                object.__setattr__(self, name, Pose2D.from_xytheta(value))
        valid = finite & (ranges >= self.min_range) & (ranges < self.max_range)
        valid.setflags(write=False)
        object.__setattr__(self, "ranges", ranges)
        object.__setattr__(self, "angles", angles)
        object.__setattr__(self, "timestamp", float(self.timestamp))
        object.__setattr__(self, "_valid", valid)

    @classmethod
    def from_fov(
        cls,
        ranges: ArrayLike,
        *,
        fov: float = math.pi,
        start_angle: float | None = None,
        inclusive: bool = True,
        **kwargs,
    ) -> Scan:
        """Build a scan whose beams are evenly spread over ``fov`` radians.

        ``start_angle`` defaults to ``-fov / 2`` (the scan is centred on the x axis). With
        ``inclusive`` the last beam lies at ``start_angle + fov`` (181 beams over 180 degrees);
        otherwise the step is ``fov / n`` (180 beams over 180 degrees, CARMEN's convention).
        """
        r = np.asarray(ranges, dtype=np.float64).reshape(-1)
        n = r.size
        start = -fov / 2.0 if start_angle is None else start_angle
        if n <= 1:
            angles = np.full(n, start)
        else:
            step = fov / (n - 1) if inclusive else fov / n
            angles = start + step * np.arange(n)
        return cls(ranges=r, angles=angles, **kwargs)

    # readings -----------------------------------------------------------------------------
    @property
    def n_beams(self) -> int:
        return int(self.ranges.size)

    @property
    def valid_mask(self) -> NDArray[np.bool_]:
        """``(n,)`` bool: finite readings within ``[min_range, max_range)``."""
        return self._valid

    @property
    def no_return_mask(self) -> NDArray[np.bool_]:
        """``(n,)`` bool: ``+inf`` or at/above ``max_range`` (background is far away)."""
        r = self.ranges
        return (r >= self.max_range) | (r == np.inf)

    @property
    def unknown_mask(self) -> NDArray[np.bool_]:
        """``(n,)`` bool: neither valid nor no-return (NaN, -inf, below ``min_range``)."""
        return ~(self._valid | self.no_return_mask)

    def points(self, *, include_invalid: bool = False) -> NDArray[np.float64]:
        """Cartesian end points ``(k, 2)`` of the valid readings (or all, NaN where invalid)."""
        if include_invalid:
            r = np.where(self._valid, self.ranges, np.nan)
            return np.column_stack([r * np.cos(self.angles), r * np.sin(self.angles)])
        r = self.ranges[self._valid]
        a = self.angles[self._valid]
        return np.column_stack([r * np.cos(a), r * np.sin(a)])

    @property
    def angular_resolution(self) -> float:
        """Median beam spacing in radians (0 for fewer than two beams)."""
        return float(np.median(np.diff(self.angles))) if self.n_beams > 1 else 0.0

    def with_poses(self, *, odometry: Pose2D | None = None,
                   true_pose: Pose2D | None = None) -> Scan:
        """A copy with the given poses replaced (``None`` keeps the current one)."""
        return Scan(
            ranges=self.ranges,
            angles=self.angles,
            timestamp=self.timestamp,
            odometry=self.odometry if odometry is None else odometry,
            true_pose=self.true_pose if true_pose is None else true_pose,
            max_range=self.max_range,
            min_range=self.min_range,
            device_timestamp=self.device_timestamp,
            index=self.index,
        )

    def __repr__(self) -> str:
        return (
            f"Scan(index={self.index}, n_beams={self.n_beams}, valid={int(self._valid.sum())}, "
            f"t={self.timestamp:.3f}, odometry={self.odometry}, true_pose={self.true_pose})"
        )
