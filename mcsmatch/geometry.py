"""Rigid 2D transforms.

:class:`Pose2D` is modelled on ``scipy.spatial.transform``: ``from_*`` constructors, ``as_*``
converters, :meth:`Pose2D.inv`, :meth:`Pose2D.apply` and composition with ``@``.

Frames in names: ``T_ref_query`` maps points expressed in the *query* frame into the *ref* frame,
so ``T_a_c = T_a_b @ T_b_c``. A robot's world pose is ``T_world_robot``; the pose of scan ``j`` in
scan ``i``'s frame is ``T_i_j = T_world_i.inv() @ T_world_j``.
Units: metres and radians throughout.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Pose2D", "wrap_angle", "as_pose", "recent_poses"]


_PI = float(np.pi)
_TWO_PI = 2.0 * _PI


def wrap_angle(angle: ArrayLike) -> NDArray[np.float64] | float:
    """Wrap angles (radians) into ``[-pi, pi)``. Scalars in, float out; arrays in, arrays out."""
    if type(angle) is float:  # the same IEEE operations as numpy's, without an array
        return (angle + _PI) % _TWO_PI - _PI
    wrapped = (np.asarray(angle, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi
    return float(wrapped) if np.ndim(wrapped) == 0 else wrapped


@dataclass(frozen=True, slots=True)
class Pose2D:
    """A rigid transform of the plane: rotation by ``theta`` then translation by ``(x, y)``.

    Parameters
    ----------
    x, y : float
        Translation in metres.
    theta : float
        Rotation in radians, stored wrapped into ``[-pi, pi)``.

    Examples
    --------
    >>> T_a_b = Pose2D(1.0, 0.0, math.pi / 2)
    >>> T_a_b.apply([[1.0, 0.0]]).round(12)
    array([[1., 1.]])
    >>> (T_a_b @ T_a_b.inv()).as_xytheta() == (0.0, 0.0, 0.0)
    True
    """

    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0

    def __post_init__(self) -> None:
        x, y, theta = float(self.x), float(self.y), float(self.theta)
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(theta)):
            from .errors import ScanError

            raise ScanError(f"Pose2D needs finite x, y, theta, got {(x, y, theta)}")
        object.__setattr__(self, "x", x + 0.0)
        object.__setattr__(self, "y", y + 0.0)
        object.__setattr__(self, "theta", wrap_angle(theta) + 0.0)

    # constructors -------------------------------------------------------------------------
    @classmethod
    def identity(cls) -> Pose2D:
        return cls(0.0, 0.0, 0.0)

    @classmethod
    def from_xytheta(cls, xytheta: ArrayLike) -> Pose2D:
        """From a sequence ``(x, y, theta)``."""
        x, y, theta = np.asarray(xytheta, dtype=np.float64).reshape(3)
        return cls(float(x), float(y), float(theta))

    @classmethod
    def from_matrix(cls, matrix: ArrayLike) -> Pose2D:
        """From a 3x3 homogeneous matrix (its rotation block is re-orthonormalised by atan2)."""
        m = np.asarray(matrix, dtype=np.float64)
        if m.shape != (3, 3):
            from .errors import ScanError

            raise ScanError(f"Pose2D.from_matrix needs a 3x3 matrix, got shape {m.shape}")
        return cls(float(m[0, 2]), float(m[1, 2]), math.atan2(m[1, 0], m[0, 0]))

    # converters ---------------------------------------------------------------------------
    def as_xytheta(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.theta)

    def as_matrix(self) -> NDArray[np.float64]:
        """The 3x3 homogeneous matrix."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        return np.array([[c, -s, self.x], [s, c, self.y], [0.0, 0.0, 1.0]])

    @property
    def rotation(self) -> NDArray[np.float64]:
        """The 2x2 rotation matrix."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        return np.array([[c, -s], [s, c]])

    @property
    def translation(self) -> NDArray[np.float64]:
        return np.array([self.x, self.y])

    # algebra ------------------------------------------------------------------------------
    def inv(self) -> Pose2D:
        """The inverse transform: ``T_b_a`` from ``T_a_b``."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        return Pose2D(-(c * self.x + s * self.y), s * self.x - c * self.y, -self.theta)

    def __matmul__(self, other: Pose2D) -> Pose2D:
        if not isinstance(other, Pose2D):
            return NotImplemented
        c, s = math.cos(self.theta), math.sin(self.theta)
        return Pose2D(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            self.theta + other.theta,
        )

    def apply(self, points: ArrayLike) -> NDArray[np.float64]:
        """Map ``(N, 2)`` points (metres) from this transform's source frame to its target frame."""
        p = np.asarray(points, dtype=np.float64)
        if p.ndim == 1:
            p = p.reshape(1, 2)
        if p.ndim != 2 or p.shape[1] != 2:
            from .errors import ScanError

            raise ScanError(f"Pose2D.apply needs (N, 2) points, got shape {p.shape}")
        return p @ self.rotation.T + self.translation

    def relative_to(self, other: Pose2D) -> Pose2D:
        """``other.inv() @ self``: this pose expressed in ``other``'s frame."""
        return as_pose(other, "other").inv() @ self

    @property
    def distance(self) -> float:
        """Length of the translation, metres."""
        return math.hypot(self.x, self.y)

    def __repr__(self) -> str:
        return f"Pose2D(x={self.x:.4f}, y={self.y:.4f}, theta={self.theta:.4f})"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Pose2D):
            return NotImplemented
        return self.as_xytheta() == other.as_xytheta()

    def __hash__(self) -> int:
        return hash(self.as_xytheta())

    def isclose(self, other: Pose2D, *, atol: float = 1e-9, atol_theta: float = 1e-9) -> bool:
        """Whether two poses agree within ``atol`` metres and ``atol_theta`` radians."""
        d = self.inv() @ as_pose(other, "other")
        return d.distance <= atol and abs(d.theta) <= atol_theta


def as_pose(value: Pose2D | ArrayLike, name: str = "pose") -> Pose2D:
    """A :class:`Pose2D` from a Pose2D or an ``(x, y, theta)`` tuple, list or array.

    Parameters
    ----------
    value : Pose2D or array_like of 3 floats
        Metres, metres, radians.
    name : str
        What the value is, for the error message (e.g. ``"predicted"``).

    Raises
    ------
    TypeError
        If ``value`` is neither a Pose2D nor three numbers; the message names ``name``.
    ScanError
        If the three numbers are not finite.

    Examples
    --------
    >>> as_pose((1.0, 2.0, 0.5))
    Pose2D(x=1.0000, y=2.0000, theta=0.5000)
    >>> as_pose(Pose2D(1.0, 0.0, 0.0)) == Pose2D(1.0, 0.0, 0.0)
    True
    """
    if isinstance(value, Pose2D):
        return value
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (3,):
        raise TypeError(f"{name} must be a Pose2D or an (x, y, theta) sequence of three numbers, "
                        f"got {type(value).__name__} {value!r}"[:300])
    return Pose2D(float(arr[0]), float(arr[1]), float(arr[2]))


def recent_poses(poses: Sequence[Pose2D | None], i: int, metres: float, *, max_poses: int,
                 skip: Callable[[int], bool] | None = None) -> list[tuple[int, Pose2D]]:
    """The poses before ``poses[i]`` within ``metres`` of path, each in the frame of pose ``i``.

    Walks back from ``i`` while the path (the sum of the steps between consecutive poses, e.g.
    odometry) stays within ``metres``, keeping at most ``max_poses``, nearest first; stops at a
    missing pose. ``skip(k)`` leaves pose ``k`` out (its step still counts). Returns
    ``[(k, T_i_k), ...]``; empty when pose ``i`` is missing or ``metres`` is 0. O(poses walked
    back).

    >>> p = [Pose2D(float(x), 0.0, 0.0) for x in range(5)]
    >>> [(k, T.x) for k, T in recent_poses(p, 4, 2.5, max_poses=10)]
    [(3, -1.0), (2, -2.0)]
    """
    T_i = poses[i]
    out: list[tuple[int, Pose2D]] = []
    if T_i is None or metres <= 0:
        return out
    walked, prev = 0.0, T_i
    for k in range(i - 1, -1, -1):
        o = poses[k]
        if o is None:
            break
        walked += (prev.inv() @ o).distance
        prev = o
        if walked > metres or len(out) >= max_poses:
            break
        if skip is None or not skip(k):
            out.append((k, T_i.inv() @ o))
    return out
