"""Oriented features: corners, segments with real end points, foreground edges with normals.

Issue 11, after Fraundorfer and Bischof, "Global localization from a single feature
correspondence" (seed 002, §3): when one feature carries a full local frame, one correspondence
gives a pose hypothesis. In 2D each of these fixes ``x``, ``y`` and ``theta``:

* **CORNER**: two fitted lines (:func:`mcsmatch.extraction.extract_lines`) that are at least
  ``corner_min_angle`` from parallel and whose nearer end points lie within ``corner_max_gap`` of
  their intersection. Frame at the intersection, heading along the bisector of the two arms,
  pointing into free space. Descriptor ``shape``: the free-space angle between the arms (a room
  corner seen from inside about pi/2, a pillar's corner seen from outside about 3 pi/2).
* **SEGMENT**: a line whose two end readings are *real* ends of the surface: a cluster end with
  the background behind it (an occluding end, not a grazing-wall continuation), or a reading
  where the surface bends away inside a cluster. An end next to a nearer object (occluded), an
  unknown reading or the field of view's limit is not real. Frame at the midpoint, heading
  along the normal into free space; ``shape``: the length (m).
* **EDGE**: a foreground edge (§3 of Bailey et al., :class:`~mcsmatch.features.PointKind.EDGE`)
  with the direction of the surface that ends there: the fitted line ending at that reading when
  there is one, otherwise a total least-squares fit to the ``edge_continuation_readings`` end
  readings. Frame at the edge, heading along the surface outward past its end; ``shape``: +1
  when free space lies to the left of that heading, -1 to the right.

Every feature also gets ``(nx, ny)``: the nearest other landmark (points, edges, corners,
segment midpoints) within ``context_radius``, in the feature's own frame: pose-invariant, and
what separates two right-angled corners of one room. Its raw supporting readings are kept, and
the scan's valid readings for the sensor-model score (:class:`~mcsmatch.features.
OrientedFeatures`).

Covariances are first-order: a line fitted to ``n`` readings with RMS residual ``s`` (floored at
``sigma_floor``) has ``var(rho) = s^2 / n`` and ``var(alpha) = 12 s^2 / (n L^2)``; a corner's
position is the intersection's (the inverse of ``sum n n^T / var(rho)``), its heading variance the
mean of the arms'; an end point along its line is uniform over one beam spacing on the surface
(``r dphi / |cos(incidence)|``, variance spacing^2 / 12).

Measured (every 10th scan, defaults): per scan on Intel 0.53 corners, 0.73 segments and 2.5
edges (means); ACES 0.41, 1.3, 2.5; CSAIL 0.32, 0.98, 2.6. These cluttered labs have few clean
corners: most wall pairs do not meet within 0.5 m in a scan. About 0.7 ms per Intel scan on top
of :func:`~mcsmatch.extraction.extract_features` (1.3 ms vs 0.6 ms median, Python loops over
lines and edges).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .errors import ScanError
from .features import DESCRIPTOR_SIZE, FeatureSet, OrientedFeatures, OrientedKind

__all__ = ["OrientedParams", "build_oriented", "refit_frames"]


@dataclass(frozen=True, slots=True)
class OrientedParams:
    """Thresholds of the oriented features (none is in a paper: chosen as stated).

    Attributes
    ----------
    corner_min_angle : float
        rad. Two lines closer than this to parallel make no corner: the intersection's error
        grows as ``1 / sin(angle)``; 30 degrees keeps it within twice the lines' own.
    corner_max_gap : float
        m. Each line's nearer end must lie within this of the intersection, and the intersection
        must not lie more than this inside either segment. 0.5 m lets a corner hidden by a bin or
        a chair leg still count (a quarter of the scan-to-scan corridor width in Intel) while two
        walls of different rooms do not meet.
    segment_min_length : float
        m. Shortest SEGMENT (the extraction's ``line_min_length`` default).
    context_radius : float
        m. The descriptor's neighbour is searched within this (5 m: a room).
    sigma_floor : float
        m. Floor on the per-reading noise in the covariances (1 cm, the simulated range noise
        and about what the Intel SICK shows on flat walls).
    support_tol : float
        m. A reading of a line's span supports the line within this distance (the extraction's
        ``line_split_dist`` default).
    """

    corner_min_angle: float = math.radians(30.0)
    corner_max_gap: float = 0.5
    segment_min_length: float = 0.5
    context_radius: float = 5.0
    sigma_floor: float = 0.01
    support_tol: float = 0.08

    def __post_init__(self) -> None:
        if not 0 < self.corner_min_angle < math.pi / 2:
            raise ScanError("OrientedParams.corner_min_angle must be in (0, pi/2) rad")
        for name in ("corner_max_gap", "segment_min_length", "context_radius", "sigma_floor",
                     "support_tol"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ScanError(f"OrientedParams.{name} must be finite and > 0, got {value!r}")


_DEFAULT = OrientedParams()


def _rot_cov(var_normal: float, var_along: float, normal_angle: float, var_theta: float
             ) -> NDArray[np.float64]:
    c, s = math.cos(normal_angle), math.sin(normal_angle)
    R = np.array([[c, -s], [s, c]])
    cov = np.zeros((3, 3))
    cov[:2, :2] = R @ np.diag([var_normal, var_along]) @ R.T
    cov[2, 2] = var_theta
    return cov


def _tls(pts: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Centroid, unit direction and RMS residual of a total least-squares line fit."""
    c = pts.mean(axis=0)
    d = pts - c
    cxx, cyy, cxy = float(d[:, 0] @ d[:, 0]), float(d[:, 1] @ d[:, 1]), float(d[:, 0] @ d[:, 1])
    theta = 0.5 * math.atan2(2.0 * cxy, cxx - cyy)
    u = np.array([math.cos(theta), math.sin(theta)])
    lam = 0.5 * (cxx + cyy) - math.hypot(0.5 * (cxx - cyy), cxy)
    return c, u, math.sqrt(max(lam, 0.0) / pts.shape[0])


def _spacing(point: NDArray[np.float64], normal: NDArray[np.float64], dphi: float) -> float:
    """Beam spacing (m) on a surface with unit ``normal`` at ``point`` (sensor at the origin)."""
    r = float(np.hypot(*point))
    if r <= 0:
        return 0.0
    cos_inc = abs(float(point @ normal)) / r
    return r * dphi / max(cos_inc, 0.1)


def build_oriented(scan, cl, features: FeatureSet, spans: list[tuple[int, int]],
                   edge_meta: list[tuple[int, int, int]], p, params: OrientedParams | None = None
                   ) -> OrientedFeatures:
    """Oriented features of one scan from its clustering, lines and edges (module docstring).

    Called by :func:`mcsmatch.extraction.extract_features` with ``oriented=True``; ``cl``,
    ``spans`` and ``edge_meta`` are its internal clustering, the lines' reading spans and the
    edges' end readings. O(L^2 + n) for ``L`` lines and ``n`` readings (L is 5-20 per scan).
    """
    from .extraction import Beyond

    op = _DEFAULT if params is None else params
    if not isinstance(op, OrientedParams):
        raise ScanError(f"oriented params must be an OrientedParams, got {type(op).__name__}")
    xy = cl.xy
    n_read = xy.shape[0]
    dphi = float(scan.angular_resolution) if scan.n_beams > 1 else 0.0
    label = np.searchsorted(cl.first, np.arange(n_read), side="right") - 1

    # --- each line's supporting readings, direction, variances, end realness -------------
    L = features.n_lines
    normals = features.line_normals
    lines_sup: list[NDArray[np.float64]] = []
    var_rho = np.zeros(L)
    var_alpha = np.zeros(L)
    real = np.zeros((L, 2), dtype=bool)
    line_at_end: dict[int, tuple[int, int]] = {}
    for j, (i0, i1) in enumerate(spans):
        pts = xy[i0:i1 + 1]
        dist = pts @ normals[j] - features.line_rho[j]
        sup = pts[np.abs(dist) <= op.support_tol]
        lines_sup.append(sup)
        n = max(int(features.line_n_points[j]), 2)
        s2 = max(float(features.line_residual[j]), op.sigma_floor) ** 2
        length = max(float(features.line_lengths[j]), 1e-3)
        var_rho[j] = s2 / n
        var_alpha[j] = 12.0 * s2 / (n * length * length)
        for side, (ie, step) in enumerate(((i0, -1), (i1, +1))):
            line_at_end[ie] = (j, side)
            c = int(label[ie])
            at_start, at_stop = ie == int(cl.first[c]), ie == int(cl.last[c])
            if (step < 0 and at_start) or (step > 0 and at_stop):
                beyond = int(cl.left[c] if step < 0 else cl.right[c])
                ok = beyond in (Beyond.BEHIND, Beyond.FAR)
                if ok and beyond == Beyond.BEHIND and 0 <= ie + step < n_read:
                    q = xy[ie + step]
                    along = (q - xy[ie]) @ (xy[ie] - xy[i1 if step < 0 else i0])
                    if abs(q @ normals[j] - features.line_rho[j]) <= p.edge_continuation_tol \
                            and along > 0:
                        ok = False  # grazing wall: the surface continues
                real[j, side] = ok
            else:
                # inside a cluster: real where the surface bends away from the line within the
                # next few readings (the one right past a corner is still close to the line)
                lo, hi = int(cl.first[c]), int(cl.last[c])
                far = min(max(ie + 5 * step, lo), hi)
                q = xy[min(ie + step, far):max(ie + step, far) + 1]
                real[j, side] = bool(np.any(np.abs(q @ normals[j] - features.line_rho[j])
                                            > op.support_tol))

    kinds: list[int] = []
    frames: list[tuple[float, float, float]] = []
    covs: list[NDArray[np.float64]] = []
    shapes: list[float] = []
    supports: list[tuple[NDArray[np.float64], ...]] = []
    ends = features.line_endpoints

    # --- corners ----------------------------------------------------------------------------
    sin_min = math.sin(op.corner_min_angle)
    for j in range(L):
        for k in range(j + 1, L):
            nj, nk = normals[j], normals[k]
            det = nj[0] * nk[1] - nj[1] * nk[0]
            if abs(det) < sin_min:
                continue
            rj, rk = features.line_rho[j], features.line_rho[k]
            x = np.array([(rj * nk[1] - rk * nj[1]) / det, (nj[0] * rk - nk[0] * rj) / det])
            arms = []
            for m in (j, k):
                e0, e1 = ends[m]
                d0, d1 = np.hypot(*(e0 - x)), np.hypot(*(e1 - x))
                near, far = (e0, e1) if d0 <= d1 else (e1, e0)
                seg = far - near
                seg_len = float(np.hypot(*seg))
                if min(d0, d1) > op.corner_max_gap or seg_len < 1e-6:
                    break
                # the intersection must not lie inside the segment beyond the gap
                inside = float((x - near) @ seg) / seg_len
                if inside > op.corner_max_gap:
                    break
                u = far - x
                arms.append(u / max(float(np.hypot(*u)), 1e-12))
            if len(arms) < 2:
                continue
            uj, uk = arms
            b = uj + uk
            bn = float(np.hypot(*b))
            if bn < 1e-9:
                continue
            b = b / bn
            beta = math.acos(max(-1.0, min(1.0, float(uj @ uk))))
            concave = float(-x @ b) > 0
            heading = b if concave else -b
            free_angle = beta if concave else 2.0 * math.pi - beta
            info = (np.outer(nj, nj) / var_rho[j]) + (np.outer(nk, nk) / var_rho[k])
            cov = np.zeros((3, 3))
            cov[:2, :2] = np.linalg.inv(info)
            cov[2, 2] = 0.25 * (var_alpha[j] + var_alpha[k])
            kinds.append(OrientedKind.CORNER)
            frames.append((float(x[0]), float(x[1]), math.atan2(heading[1], heading[0])))
            covs.append(cov)
            shapes.append(free_angle)
            supports.append((lines_sup[j], lines_sup[k]))

    # --- segments -----------------------------------------------------------------------------
    for j in range(L):
        length = float(features.line_lengths[j])
        if not (real[j, 0] and real[j, 1]) or length < op.segment_min_length:
            continue
        e0, e1 = ends[j]
        mid = 0.5 * (e0 + e1)
        n = normals[j]
        var_along = (_spacing(e0, n, dphi) ** 2 + _spacing(e1, n, dphi) ** 2) / 48.0
        heading = float(features.line_alpha[j]) + math.pi
        kinds.append(OrientedKind.SEGMENT)
        frames.append((float(mid[0]), float(mid[1]), math.atan2(math.sin(heading),
                                                                math.cos(heading))))
        covs.append(_rot_cov(var_rho[j], var_along, float(features.line_alpha[j]),
                             var_alpha[j]))
        shapes.append(length)
        supports.append((lines_sup[j],))

    # --- edges with normals ---------------------------------------------------------------------
    for row, i_end, i_in in edge_meta:
        e = features.points[row]
        hit = line_at_end.get(i_end)
        if hit is not None:
            j, side = hit
            sup = lines_sup[j]
            u = ends[j][side] - ends[j][1 - side]
            n_line = normals[j]
            var_u = var_alpha[j]
            var_n = var_rho[j]
        else:
            lo, hi = min(i_end, i_in), max(i_end, i_in)
            sup = xy[lo:hi + 1]
            if sup.shape[0] < 3:
                continue
            _, u, resid = _tls(sup)
            if float(u @ (xy[i_end] - xy[i_in])) < 0:
                u = -u
            n_line = np.array([-u[1], u[0]])
            span = max(float(np.hypot(*(xy[hi] - xy[lo]))), 1e-3)
            s2 = max(resid, op.sigma_floor) ** 2
            var_u = 12.0 * s2 / (sup.shape[0] * span * span)
            var_n = s2 / sup.shape[0]
        un = float(np.hypot(*u))
        if un < 1e-9:
            continue
        u = u / un
        free = np.array([-u[1], u[0]])  # left of the outward heading
        hand = 1.0 if float(free @ (-e)) > 0 else -1.0
        var_along = _spacing(e, n_line, dphi) ** 2 / 12.0
        kinds.append(OrientedKind.EDGE)
        frames.append((float(e[0]), float(e[1]), math.atan2(u[1], u[0])))
        covs.append(_rot_cov(var_n, var_along, math.atan2(n_line[1], n_line[0]), var_u))
        shapes.append(hand)
        supports.append((sup,))

    scan_points = xy
    if not kinds:
        return OrientedFeatures.empty(scan_points)
    fr = np.array(frames, dtype=np.float64)
    desc = np.zeros((fr.shape[0], DESCRIPTOR_SIZE))
    desc[:, 0] = shapes
    desc[:, 1:] = _context(fr, features, op.context_radius)
    offsets = [0]
    sup_pts, sup_line = [], []
    for parts in supports:
        for arm, pts in enumerate(parts):
            sup_pts.append(pts)
            sup_line.append(np.full(pts.shape[0], arm, dtype=np.int8))
        offsets.append(offsets[-1] + sum(q.shape[0] for q in parts))
    return OrientedFeatures(
        kinds=np.array(kinds, dtype=np.int8), frames=fr, covariances=np.array(covs),
        descriptors=desc, support_offsets=np.array(offsets, dtype=np.int64),
        support=np.concatenate(sup_pts) if sup_pts else np.zeros((0, 2)),
        support_line=np.concatenate(sup_line) if sup_line else np.zeros(0, np.int8),
        scan_points=scan_points)


def _context(frames: NDArray[np.float64], features: FeatureSet, radius: float
             ) -> NDArray[np.float64]:
    """``(M, 2)``: each frame's nearest other landmark within ``radius``, in its own frame."""
    land = [features.points, frames[:, :2]]
    landmarks = np.concatenate(land) if features.n_points else frames[:, :2]
    out = np.zeros((frames.shape[0], 2))
    for i, (x, y, th) in enumerate(frames):
        d = np.hypot(landmarks[:, 0] - x, landmarks[:, 1] - y)
        d = np.where(d < 0.05, np.inf, d)  # itself (an edge is also a point)
        k = int(np.argmin(d))
        if not d[k] <= radius:
            continue
        c, s = math.cos(th), math.sin(th)
        rx, ry = landmarks[k, 0] - x, landmarks[k, 1] - y
        out[i] = (c * rx + s * ry, -s * rx + c * ry)
    return out


def refit_frames(kind: int, support: NDArray[np.float64], support_line: NDArray[np.int8],
                 frame: NDArray[np.float64], subsets: NDArray[np.int64]) -> NDArray[np.float64]:
    """Local frames re-estimated from subsets of a feature's supporting readings (Algorithm 1).

    Parameters
    ----------
    kind : OrientedKind
        The feature's kind.
    support : ndarray, shape (S, 2)
        Its supporting readings; ``support_line`` ``(S,)`` says which arm each belongs to.
    frame : ndarray, shape (3,)
        Its frame from all readings (kept for what a subset cannot fix: a segment's midpoint
        along the line and an edge's position come from the end readings, which a subset of the
        interior readings does not move).
    subsets : ndarray of int, shape (n, p)
        Row ``i`` lists the support indices of subset ``i`` (indices may repeat).

    Returns
    -------
    ndarray, shape (n, 3)
        One frame per subset. Each arm is refitted by total least squares to the subset's
        readings on it (vectorised over subsets); a corner is re-intersected and its bisector
        recomputed; a segment and an edge keep their origin's position along the refitted line
        (projected onto it) and take its direction. O(n p).
    """
    pts = support[subsets]  # (n, p, 2)
    arm = support_line[subsets]
    x0, y0, th0 = (float(v) for v in frame)

    def fit(mask: NDArray[np.bool_]) -> tuple[NDArray, NDArray]:
        w = mask.astype(np.float64)
        cnt = np.maximum(w.sum(axis=1), 1.0)
        c = (pts * w[..., None]).sum(axis=1) / cnt[:, None]
        d = (pts - c[:, None, :]) * w[..., None]
        cxx = (d[..., 0] ** 2).sum(axis=1)
        cyy = (d[..., 1] ** 2).sum(axis=1)
        cxy = (d[..., 0] * d[..., 1]).sum(axis=1)
        th = 0.5 * np.arctan2(2.0 * cxy, cxx - cyy)
        return c, np.column_stack([np.cos(th), np.sin(th)])

    if kind == OrientedKind.CORNER:
        (c0, u0), (c1, u1) = fit(arm == 0), fit(arm == 1)
        # orient each arm away from the old corner, then intersect
        o = np.array([x0, y0])
        u0 = np.where(((c0 - o) * u0).sum(axis=1, keepdims=True) < 0, -u0, u0)
        u1 = np.where(((c1 - o) * u1).sum(axis=1, keepdims=True) < 0, -u1, u1)
        den = u0[:, 0] * u1[:, 1] - u0[:, 1] * u1[:, 0]
        den = np.where(np.abs(den) < 1e-9, 1e-9, den)
        dc = c1 - c0
        s = (dc[:, 0] * u1[:, 1] - dc[:, 1] * u1[:, 0]) / den
        xs = c0 + s[:, None] * u0
        b = u0 + u1
        b = b / np.maximum(np.hypot(b[:, 0], b[:, 1]), 1e-12)[:, None]
        h0 = np.array([math.cos(th0), math.sin(th0)])
        b = np.where((b @ h0)[:, None] < 0, -b, b)  # convex corner: heading opposite the wedge
        return np.column_stack([xs, np.arctan2(b[:, 1], b[:, 0])])
    c, u = fit(np.ones(arm.shape, dtype=bool))
    h0 = np.array([math.cos(th0), math.sin(th0)])
    o = np.array([x0, y0])
    if kind == OrientedKind.SEGMENT:
        # heading is the normal into free space: the line's normal, signed like the old heading
        nrm = np.column_stack([-u[:, 1], u[:, 0]])
        nrm = np.where((nrm @ h0)[:, None] < 0, -nrm, nrm)
        t = ((o - c) * u).sum(axis=1)
        pos = c + t[:, None] * u
        return np.column_stack([pos, np.arctan2(nrm[:, 1], nrm[:, 0])])
    u = np.where((u @ h0)[:, None] < 0, -u, u)
    t = ((o - c) * u).sum(axis=1)
    pos = c + t[:, None] * u
    return np.column_stack([pos, np.arctan2(u[:, 1], u[:, 0])])
