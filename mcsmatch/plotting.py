"""Drawing scans, features and matches into a matplotlib ``Axes`` you pass (nothing is shown).

Every function takes the target ``ax`` first, draws in metres with equal aspect, and returns the
``ax``. Colours: grey laser returns, blue foreground points, orange edges, green lines; the ref
scan in black/blue, the query in red.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .features import FeatureSet, PointKind
from .geometry import Pose2D
from .scan import Scan

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes

    from .matching.base import MatchResult

__all__ = ["plot_scan", "plot_features", "plot_match"]


def plot_scan(ax: Axes, scan: Scan, *, pose: Pose2D | None = None, color: str = "0.6",
              label: str | None = "returns", show_rays: bool = False) -> Axes:
    """Draw a scan's valid returns, mapped by ``pose`` (sensor frame if ``None``)."""
    T = pose or Pose2D.identity()
    pts = T.apply(scan.points()) if scan.valid_mask.any() else np.empty((0, 2))
    if show_rays and len(pts):
        origin = T.translation
        for p in pts[::4]:
            ax.plot([origin[0], p[0]], [origin[1], p[1]], color="0.9", lw=0.3, zorder=0)
    ax.scatter(pts[:, 0], pts[:, 1], s=2, color=color, label=label, zorder=1)
    _draw_sensor(ax, T, color="k", label=None if label is None else "sensor (pointing along x)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return ax


def plot_features(ax: Axes, features: FeatureSet, *, pose: Pose2D | None = None,
                  point_color: str = "tab:blue", edge_color: str = "tab:orange",
                  line_color: str = "tab:green", numbers: bool = False,
                  label_prefix: str = "") -> Axes:
    """Draw points (circles), edges (triangles) and line segments, mapped by ``pose``."""
    fs = features if pose is None else features.transformed(pose)
    is_edge = fs.point_kinds == PointKind.EDGE
    for mask, marker, color, name in ((~is_edge, "o", point_color, "points"),
                                      (is_edge, "^", edge_color, "edges")):
        p = fs.points[mask]
        if len(p):
            ax.scatter(p[:, 0], p[:, 1], marker=marker, s=36, facecolors="none",
                       edgecolors=color, linewidths=1.5, label=label_prefix + name, zorder=3)
    for k, seg in enumerate(fs.line_endpoints):
        ax.plot(seg[:, 0], seg[:, 1], color=line_color, lw=2.5, alpha=0.8, zorder=2,
                label=label_prefix + "lines" if k == 0 else None)
    if numbers:
        for k, p in enumerate(fs.points):
            ax.annotate(str(k), p, fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set_aspect("equal", adjustable="datalim")
    return ax


def plot_match(ax: Axes, ref: FeatureSet, query: FeatureSet, result: MatchResult, *,
               ref_scan: Scan | None = None, query_scan: Scan | None = None,
               T_world_ref: Pose2D | None = None) -> Axes:
    """Draw a match: both scans in the ref frame (or the world, via ``T_world_ref``).

    The query is placed by the matched pose ``result.T_ref_query``; correspondences are joined by
    thin lines. Without a pose, only the ref scan is drawn.
    """
    T_w_r = T_world_ref or Pose2D.identity()
    if ref_scan is not None:
        plot_scan(ax, ref_scan, pose=T_w_r, color="0.55", label="ref returns")
    plot_features(ax, ref, pose=T_w_r, label_prefix="ref ")
    T = result.T_ref_query
    if T is not None:
        T_w_q = T_w_r @ T
        if query_scan is not None:
            plot_scan(ax, query_scan, pose=T_w_q, color="salmon", label="query returns")
        plot_features(ax, query, pose=T_w_q, point_color="tab:red", edge_color="tab:purple",
                      line_color="tab:olive", label_prefix="query ")
        ref_w, q_w = ref.transformed(T_w_r), query.transformed(T_w_q)
        for k, (i, j) in enumerate(result.correspondences):
            a = _feature_anchor(ref_w, int(i))
            b = _feature_anchor(q_w, int(j))
            ax.plot([a[0], b[0]], [a[1], b[1]], color="k", lw=0.8, zorder=4,
                    label="matched pair (line: its midpoint)" if k == 0 else None)
    verdict = "accepted" if result else "rejected"
    ax.set_title(f"{result.matcher}: {verdict}, {result.n_matched} features matched")
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles))  # one sensor entry for both scans
    ax.legend(unique.values(), unique.keys(), loc="best", fontsize=7)
    return ax


def _feature_anchor(fs: FeatureSet, index: int) -> np.ndarray:
    if index < fs.n_points:
        return fs.points[index]
    return fs.line_endpoints[index - fs.n_points].mean(axis=0)


def _draw_sensor(ax: Axes, T: Pose2D, *, color: str, size: float = 0.4,
                 label: str | None = None) -> None:
    tri = np.array([[size, 0.0], [-size / 2, size / 2.5], [-size / 2, -size / 2.5], [size, 0.0]])
    w = T.apply(tri)
    ax.plot(w[:, 0], w[:, 1], color=color, lw=1.2, zorder=5, label=label)
