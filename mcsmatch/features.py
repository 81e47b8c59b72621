"""Feature sets: the point and line features extracted from one scan (§3 of Bailey et al.).

A :class:`FeatureSet` holds, in the frame of the scan it came from (metres, radians):

* ``points`` ``(P, 2)`` with ``point_kinds`` ``(P,)``: :attr:`PointKind.POINT` (a small
  foreground cluster: pole, leg, column) or :attr:`PointKind.EDGE` (the near end of a large
  cluster that occludes what lies behind it);
* lines in normal form ``x cos(alpha) + y sin(alpha) = rho`` with the segment end points
  ``(L, 2, 2)``, the RMS orthogonal fit residual (m) and the number of readings fitted.

**Line orientation.** In the frame of the observing sensor the normal points from the sensor
towards the line, so ``rho >= 0``. :meth:`FeatureSet.transformed` keeps that orientation (the
normal still points away from the sensor that saw the line), so ``rho`` may become negative in
another frame. The signed point-line distance ``rho - p . n`` is positive on the sensor's side of
the line and is invariant under rigid motion, which is what the MCS matcher relies on.

**Feature indices.** Matchers address features by one index: points first (``0 .. P-1``), then
lines (``P .. P+L-1``); correspondences are ``(K, 2)`` arrays of ``[ref_index, query_index]``.

**Oriented features** (issue 11, after Fraundorfer and Bischof's single-correspondence
localisation, seed 002 §3) are optional: ``FeatureSet.oriented`` holds an
:class:`OrientedFeatures` when extraction was asked for them
(``extract_features(scan, oriented=True)``, built by :mod:`mcsmatch.oriented`). Each carries a
full local frame ``(x, y, theta)``, so one correspondence fixes the relative pose:

* :attr:`OrientedKind.CORNER`: two fitted lines and their intersection; frame at the
  intersection, heading along the bisector into free space;
* :attr:`OrientedKind.SEGMENT`: a line segment whose both end points are real ends of the
  surface (not occlusions or the field of view's limit); frame at its midpoint, heading along its
  normal into free space;
* :attr:`OrientedKind.EDGE`: a foreground edge with the surface normal; frame at the edge point,
  heading along the surface, outward past its end.

They are not addressed by the combined point/line indices (the matchers' correspondences refer
to points and lines only); :meth:`FeatureSet.subset` therefore drops them.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._arrays import frozen_array
from .errors import ScanError
from .geometry import Pose2D, wrap_angle

__all__ = ["PointKind", "FeatureSet", "OrientedKind", "OrientedFeatures"]


class PointKind(IntEnum):
    """Kind of a point feature (§3): a foreground point or a foreground edge."""

    POINT = 0
    EDGE = 1


class OrientedKind(IntEnum):
    """Kind of an oriented feature (one with a full local frame)."""

    CORNER = 0
    SEGMENT = 1
    EDGE = 2


#: Length of every oriented feature's descriptor (see :class:`OrientedFeatures`).
DESCRIPTOR_SIZE = 3


@dataclass(frozen=True, eq=False, slots=True)
class OrientedFeatures:
    """Oriented features of one scan (corners, segments, edges with normals), in one frame.

    All arrays are read-only float64 (int8 kinds, int64 offsets). ``M`` features; ``S`` support
    readings in all; ``n`` valid readings of the scan.

    Attributes
    ----------
    kinds : ndarray of int8, shape (M,)
        :class:`OrientedKind` values.
    frames : ndarray, shape (M, 3)
        Local frame ``(x, y, theta)`` of each feature (metres, radians): the pose of the
        feature's frame in this set's frame, ``T_set_feature``. The frame is defined by the
        geometry alone (see the module docstring), so the same physical feature seen from two
        poses gives ``T_a_b = T_a_fa @ T_b_fb.inv()``.
    covariances : ndarray, shape (M, 3, 3)
        Covariance of ``(x, y, theta)`` (m², m·rad, rad²), from the line-fit residuals and the
        beam spacing (:mod:`mcsmatch.oriented` says how).
    descriptors : ndarray, shape (M, 3)
        Pose-invariant descriptor: ``[shape, nx, ny]``. ``shape`` is the corner's free-space
        angle (rad, in (0, 2 pi)), the segment's length (m) or the edge's handedness (+1: the
        surface lies to the left of the outward heading, -1: to the right); ``(nx, ny)`` is the
        nearest other landmark (point, edge, corner, segment midpoint) within
        ``context_radius`` in the feature's own frame (m), ``(0, 0)`` when there is none.
    support_offsets : ndarray of int64, shape (M + 1,)
        Feature ``i``'s raw supporting readings are ``support[support_offsets[i]:
        support_offsets[i + 1]]``.
    support : ndarray, shape (S, 2)
        Raw readings (metres) that support the features (the fitted lines' readings).
    support_line : ndarray of int8, shape (S,)
        Which of the feature's lines a support reading belongs to (0 or 1: a corner has two
        arms; segments and edges use 0).
    scan_points : ndarray, shape (n, 2)
        Every valid reading of the scan (the raw measurements the sensor-model score compares).
    """

    kinds: NDArray[np.int8]
    frames: NDArray[np.float64]
    covariances: NDArray[np.float64]
    descriptors: NDArray[np.float64]
    support_offsets: NDArray[np.int64]
    support: NDArray[np.float64]
    support_line: NDArray[np.int8]
    scan_points: NDArray[np.float64]

    def __post_init__(self) -> None:
        kinds = frozen_array(self.kinds, name="OrientedFeatures.kinds", dtype=np.int8,
                             shape=(None,))
        m = kinds.shape[0]
        if np.any((kinds < 0) | (kinds > max(OrientedKind))):
            raise ScanError("OrientedFeatures.kinds must hold OrientedKind values (0, 1, 2)")
        frames = frozen_array(self.frames, name="OrientedFeatures.frames", shape=(m, 3))
        cov = frozen_array(self.covariances, name="OrientedFeatures.covariances",
                           shape=(m, 3, 3))
        desc = frozen_array(self.descriptors, name="OrientedFeatures.descriptors",
                            shape=(m, DESCRIPTOR_SIZE))
        offs = frozen_array(self.support_offsets, name="OrientedFeatures.support_offsets",
                            dtype=np.int64, shape=(m + 1,))
        sup = frozen_array(self.support, name="OrientedFeatures.support", shape=(None, 2))
        sline = frozen_array(self.support_line, name="OrientedFeatures.support_line",
                             dtype=np.int8, shape=(sup.shape[0],))
        scan_pts = frozen_array(self.scan_points, name="OrientedFeatures.scan_points",
                                shape=(None, 2))
        if offs[0] != 0 or offs[-1] != sup.shape[0] or np.any(np.diff(offs) < 0):
            raise ScanError("OrientedFeatures.support_offsets must rise from 0 to len(support)")
        for name, arr in (("frames", frames), ("covariances", cov), ("descriptors", desc),
                          ("support", sup), ("scan_points", scan_pts)):
            if not np.all(np.isfinite(arr)):
                raise ScanError(f"OrientedFeatures.{name} must be finite")
        for name, value in (("kinds", kinds), ("frames", frames), ("covariances", cov),
                            ("descriptors", desc), ("support_offsets", offs), ("support", sup),
                            ("support_line", sline), ("scan_points", scan_pts)):
            object.__setattr__(self, name, value)

    @classmethod
    def empty(cls, scan_points: ArrayLike = ()) -> OrientedFeatures:
        """No oriented feature (a scan of clutter), optionally with the scan's readings."""
        pts = np.asarray(scan_points, dtype=np.float64).reshape(-1, 2)
        return cls(np.zeros(0, np.int8), np.zeros((0, 3)), np.zeros((0, 3, 3)),
                   np.zeros((0, DESCRIPTOR_SIZE)), np.zeros(1, np.int64), np.zeros((0, 2)),
                   np.zeros(0, np.int8), pts)

    def __len__(self) -> int:
        return int(self.kinds.shape[0])

    def frame(self, i: int) -> Pose2D:
        """Feature ``i``'s local frame as a :class:`Pose2D` (``T_set_feature``)."""
        return Pose2D.from_xytheta(self.frames[i])

    def support_of(self, i: int) -> NDArray[np.float64]:
        """``(k, 2)`` raw readings supporting feature ``i``."""
        return self.support[self.support_offsets[i]:self.support_offsets[i + 1]]

    def transformed(self, T_target_self: Pose2D) -> OrientedFeatures:
        """The same features in another frame: frames composed, covariances rotated. O(M+S+n)."""
        R = T_target_self.rotation
        frames = self.frames.copy()
        if len(self):
            frames[:, :2] = T_target_self.apply(self.frames[:, :2])
            frames[:, 2] = wrap_angle(self.frames[:, 2] + T_target_self.theta)
        J = np.eye(3)
        J[:2, :2] = R
        cov = J @ self.covariances @ J.T if len(self) else self.covariances
        sup = T_target_self.apply(self.support) if self.support.shape[0] else self.support
        scan_pts = (T_target_self.apply(self.scan_points) if self.scan_points.shape[0]
                    else self.scan_points)
        return OrientedFeatures(self.kinds, frames, cov, self.descriptors, self.support_offsets,
                                sup, self.support_line, scan_pts)

    @staticmethod
    def concatenate(parts: list[OrientedFeatures]) -> OrientedFeatures:
        """One set holding every feature of ``parts`` (all in one frame), in order. O(total)."""
        if not parts:
            return OrientedFeatures.empty()
        offs = [np.zeros(1, np.int64)]
        base = 0
        for part in parts:
            offs.append(part.support_offsets[1:] + base)
            base += part.support.shape[0]
        return OrientedFeatures(
            np.concatenate([q.kinds for q in parts]),
            np.concatenate([q.frames for q in parts]),
            np.concatenate([q.covariances for q in parts]),
            np.concatenate([q.descriptors for q in parts]),
            np.concatenate(offs),
            np.concatenate([q.support for q in parts]),
            np.concatenate([q.support_line for q in parts]),
            np.concatenate([q.scan_points for q in parts]))

    def __repr__(self) -> str:
        counts = np.bincount(self.kinds, minlength=3)
        return (f"OrientedFeatures(corners={counts[0]}, segments={counts[1]}, "
                f"edges={counts[2]}, support={self.support.shape[0]})")


@dataclass(frozen=True, eq=False, slots=True)
class FeatureSet:
    """Point and line features of one scan, in that scan's frame.

    Build one with :meth:`from_points` (point-only) or :meth:`from_arrays`; feature extraction
    (:func:`mcsmatch.extract_features`) returns one too. All arrays are read-only float64
    (int for kinds and counts).

    Examples
    --------
    >>> fs = FeatureSet.from_points([[1.0, 2.0], [3.0, 4.0], [0.0, 5.0]])
    >>> fs.n_points, fs.n_lines, fs.n_features
    (3, 0, 3)
    """

    points: NDArray[np.float64]
    point_kinds: NDArray[np.int8]
    line_rho: NDArray[np.float64]
    line_alpha: NDArray[np.float64]
    line_endpoints: NDArray[np.float64]
    line_residual: NDArray[np.float64]
    line_n_points: NDArray[np.int64]
    oriented: OrientedFeatures | None = None

    def __post_init__(self) -> None:
        if self.oriented is not None and not isinstance(self.oriented, OrientedFeatures):
            raise ScanError("FeatureSet.oriented must be an OrientedFeatures or None, got "
                            f"{type(self.oriented).__name__}")
        pts = frozen_array(self.points, name="FeatureSet.points", shape=(None, 2))
        if not np.all(np.isfinite(pts)):
            raise ScanError("FeatureSet.points must be finite (no NaN or inf)")
        kinds = frozen_array(self.point_kinds, name="FeatureSet.point_kinds", dtype=np.int8,
                             shape=(pts.shape[0],))
        if np.any((kinds != PointKind.POINT) & (kinds != PointKind.EDGE)):
            raise ScanError("FeatureSet.point_kinds must hold PointKind values (0 or 1)")
        rho = frozen_array(self.line_rho, name="FeatureSet.line_rho", shape=(None,))
        n_lines = rho.shape[0]
        alpha = frozen_array(self.line_alpha, name="FeatureSet.line_alpha", shape=(n_lines,))
        ends = frozen_array(self.line_endpoints, name="FeatureSet.line_endpoints",
                            shape=(n_lines, 2, 2))
        resid = frozen_array(self.line_residual, name="FeatureSet.line_residual", shape=(n_lines,))
        npts = frozen_array(self.line_n_points, name="FeatureSet.line_n_points", dtype=np.int64,
                            shape=(n_lines,))
        for name, arr in (("line_rho", rho), ("line_alpha", alpha), ("line_endpoints", ends),
                          ("line_residual", resid)):
            if not np.all(np.isfinite(arr)):
                raise ScanError(f"FeatureSet.{name} must be finite")
        for name, value in (("points", pts), ("point_kinds", kinds), ("line_rho", rho),
                            ("line_alpha", alpha), ("line_endpoints", ends),
                            ("line_residual", resid), ("line_n_points", npts)):
            object.__setattr__(self, name, value)

    # constructors -------------------------------------------------------------------------
    @classmethod
    def from_points(cls, xy: ArrayLike, kinds: ArrayLike | None = None) -> FeatureSet:
        """A point-only feature set from ``(P, 2)`` coordinates (metres); kinds default to POINT."""
        pts = np.asarray(xy, dtype=np.float64)
        if pts.size == 0:
            pts = pts.reshape(0, 2)
        n = pts.shape[0] if pts.ndim == 2 else -1
        k = np.full(max(n, 0), PointKind.POINT, dtype=np.int8) if kinds is None else kinds
        return cls.from_arrays(points=pts, point_kinds=k)

    @classmethod
    def from_arrays(
        cls,
        *,
        points: ArrayLike = (),
        point_kinds: ArrayLike | None = None,
        line_rho: ArrayLike = (),
        line_alpha: ArrayLike = (),
        line_endpoints: ArrayLike | None = None,
        line_residual: ArrayLike | None = None,
        line_n_points: ArrayLike | None = None,
        oriented: OrientedFeatures | None = None,
    ) -> FeatureSet:
        """Build from arrays; missing line end points, residuals and counts get neutral values.

        Lines given only by ``(rho, alpha)`` get a 2 m segment centred on the foot of the normal.
        """
        pts = np.asarray(points, dtype=np.float64)
        if pts.size == 0:
            pts = pts.reshape(0, 2)
        n_pts = pts.shape[0] if pts.ndim == 2 else 0
        if point_kinds is None:
            point_kinds = np.full(n_pts, PointKind.POINT, dtype=np.int8)
        rho = np.asarray(line_rho, dtype=np.float64).reshape(-1)
        alpha = np.asarray(line_alpha, dtype=np.float64).reshape(-1)
        if line_endpoints is None and rho.shape == alpha.shape:
            n = np.column_stack([np.cos(alpha), np.sin(alpha)])
            d = np.column_stack([-n[:, 1], n[:, 0]])
            foot = n * rho[:, None]
            line_endpoints = np.stack([foot - d, foot + d], axis=1)
        if line_endpoints is None:
            line_endpoints = np.zeros((rho.size, 2, 2))
        ends = np.asarray(line_endpoints, dtype=np.float64)
        if ends.size == 0:
            ends = ends.reshape(0, 2, 2)
        return cls(
            points=pts,
            point_kinds=point_kinds,
            line_rho=rho,
            line_alpha=alpha,
            line_endpoints=ends,
            line_residual=np.zeros(rho.size) if line_residual is None else line_residual,
            line_n_points=np.zeros(rho.size, dtype=np.int64) if line_n_points is None
            else line_n_points,
            oriented=oriented,
        )

    @classmethod
    def empty(cls) -> FeatureSet:
        return cls.from_arrays()

    # sizes --------------------------------------------------------------------------------
    @property
    def n_points(self) -> int:
        return int(self.points.shape[0])

    @property
    def n_lines(self) -> int:
        return int(self.line_rho.shape[0])

    @property
    def n_features(self) -> int:
        return self.n_points + self.n_lines

    def __len__(self) -> int:
        return self.n_features

    @property
    def line_normals(self) -> NDArray[np.float64]:
        """``(L, 2)`` unit normals ``(cos alpha, sin alpha)``."""
        return np.column_stack([np.cos(self.line_alpha), np.sin(self.line_alpha)])

    @property
    def line_lengths(self) -> NDArray[np.float64]:
        """``(L,)`` segment lengths in metres."""
        return np.linalg.norm(self.line_endpoints[:, 1] - self.line_endpoints[:, 0], axis=1)

    # transforms and selections ------------------------------------------------------------
    def transformed(self, T_target_self: Pose2D) -> FeatureSet:
        """The same features expressed in another frame (``T_target_self`` maps this frame there).

        Line normals keep their orientation (see the module docstring), so ``rho`` may be negative.
        """
        pts = T_target_self.apply(self.points) if self.n_points else self.points
        rho, alpha, ends = self.lines_in(T_target_self)
        return FeatureSet(
            points=pts,
            point_kinds=self.point_kinds,
            line_rho=rho,
            line_alpha=alpha,
            line_endpoints=ends,
            line_residual=self.line_residual,
            line_n_points=self.line_n_points,
            oriented=None if self.oriented is None else self.oriented.transformed(T_target_self),
        )

    def with_oriented(self, oriented: OrientedFeatures | None) -> FeatureSet:
        """The same points and lines with these oriented features attached (or none)."""
        return FeatureSet(self.points, self.point_kinds, self.line_rho, self.line_alpha,
                          self.line_endpoints, self.line_residual, self.line_n_points, oriented)

    def lines_in(self, T_target_self: Pose2D) -> tuple[NDArray, NDArray, NDArray]:
        """The lines' ``(rho (L,), alpha (L,), endpoints (L, 2, 2))`` in another frame.

        What :meth:`transformed` does to lines, as plain arrays (no validation, no copy of the
        points): the matchers' verification calls it in their inner loop.
        """
        alpha = self.line_alpha + T_target_self.theta
        normals = np.column_stack([np.cos(alpha), np.sin(alpha)])
        rho = self.line_rho + normals @ T_target_self.translation
        ends = self.line_endpoints
        if self.n_lines:
            ends = T_target_self.apply(ends.reshape(-1, 2)).reshape(-1, 2, 2)
        return rho, np.arctan2(normals[:, 1], normals[:, 0]), ends

    def subset(self, point_indices: ArrayLike = (), line_indices: ArrayLike = ()) -> FeatureSet:
        """A feature set holding the chosen points and lines (in the order given).

        Oriented features are dropped: they are not addressed by point or line indices.
        """
        pi = np.asarray(point_indices, dtype=np.int64).reshape(-1)
        li = np.asarray(line_indices, dtype=np.int64).reshape(-1)
        return FeatureSet(
            points=self.points[pi],
            point_kinds=self.point_kinds[pi],
            line_rho=self.line_rho[li],
            line_alpha=self.line_alpha[li],
            line_endpoints=self.line_endpoints[li],
            line_residual=self.line_residual[li],
            line_n_points=self.line_n_points[li],
        )

    def points_only(self) -> FeatureSet:
        """The point features alone (what the paper's triad matcher uses)."""
        return self.subset(np.arange(self.n_points), ())

    def is_line(self, feature_index: ArrayLike) -> NDArray[np.bool_]:
        """Whether combined feature indices (points first, then lines) refer to lines."""
        return np.asarray(feature_index) >= self.n_points

    def __repr__(self) -> str:
        n_edges = int(np.sum(self.point_kinds == PointKind.EDGE))
        extra = "" if self.oriented is None else f", oriented={len(self.oriented)}"
        return (f"FeatureSet(points={self.n_points - n_edges}, edges={n_edges}, "
                f"lines={self.n_lines}{extra})")
