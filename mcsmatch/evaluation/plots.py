"""Evaluation figures: the paper's Figures 5, 7, 10, 11 and 12 style plots, and more.

Every function draws into a matplotlib ``Axes`` you pass and returns it (no ``plt.show()``, no
files, no backend chosen; :mod:`mcsmatch.evaluation.figures` lays them out and saves them):

* :func:`plot_discrepancy_histogram`: Figure 10 (inside the gate) and Figure 11 (outside);
* :func:`plot_false_rate_by_features`: Figure 12, percentage of false matches versus features
  matched, one bar group per matcher;
* :func:`plot_precision_recall`: precision versus recall over the acceptance threshold ``N``;
* :func:`plot_recall_vs_distance`: recall versus the true distance between scan and place;
* :func:`plot_map`: the run and its places (Figure 5), :func:`plot_place_recognitions`: where a
  place was recognised truly and falsely (Figure 7);
* :func:`plot_bench_speed`, :func:`plot_bench_false`: the synthetic benchmark.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes

from ..geometry import Pose2D
from ..recognition import TopologicalMap
from ..scan import Scan
from .metrics import Evaluation
from .records import TRUE_GATE

__all__ = [
    "plot_discrepancy_histogram",
    "plot_false_rate_by_features",
    "plot_precision_recall",
    "plot_recall_vs_distance",
    "plot_map",
    "plot_place_recognitions",
    "plot_bench_speed",
    "plot_bench_false",
]

_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")


def plot_discrepancy_histogram(ax: Axes, evaluation: Evaluation, *, inside: bool = True,
                               against: str = "predicted", gate: float = TRUE_GATE[0],
                               bin_width: float | None = None) -> Axes:
    """Figure 10 (``inside=True``) or 11: frequency of the distance discrepancies of matches.

    The candidates (pose with at least 3 matched features) of one matcher; bars stacked by the
    ground-truth label (true / false / unknown). ``against`` is ``"predicted"`` (the odometry
    prediction, the paper's gate) or ``"truth"``. Bins of 0.025 m inside the gate, 0.25 m outside.
    """
    d, label = evaluation.discrepancies(against)
    sel = d <= gate if inside else d > gate
    d, label = d[sel], label[sel]
    if inside:
        bins = np.arange(0.0, gate + 1e-9, bin_width or 0.025)
    else:
        hi = max(float(d.max()) if d.size else gate + 1.0, gate + 0.5)
        hi = min(hi, 20.0)
        bins = np.arange(gate, hi + 1e-9, bin_width or 0.25)
        d = np.minimum(d, hi)
    groups = [("true", "tab:green"), ("false", "tab:red"), ("unknown", "0.6")]
    data = [d[label == g] for g, _ in groups]
    ax.hist(data, bins=bins, stacked=True, color=[c for _, c in groups],
            label=[f"{g} ({len(x)})" for (g, _), x in zip(groups, data)])
    what = "odometry prediction" if against == "predicted" else "ground truth"
    side = "<=" if inside else ">"
    ax.set_title(f"{evaluation.matcher}: discrepancy {side} {gate:g} m ({len(d)} matches)",
                 fontsize=9)
    ax.set_xlabel(f"distance discrepancy to the {what} (m)")
    ax.set_ylabel("matches")
    ax.legend(fontsize=7)
    return ax


def plot_false_rate_by_features(ax: Axes, evaluations: Sequence[Evaluation], *,
                                accepted_only: bool = False, max_features: int = 20) -> Axes:
    """Figure 12: percentage of false matches versus the number of features matched.

    One bar group per matcher; the count of matches is written above each bar.
    """
    evs = list(evaluations)
    width = 0.8 / max(len(evs), 1)
    for k, e in enumerate(evs):
        rates = e.false_rate_by_features(accepted_only=accepted_only)
        xs = np.array([n for n in rates if n <= max_features])
        if xs.size == 0:
            continue
        ys = np.array([100.0 * rates[n][1] for n in xs])
        cnt = [rates[n][0] for n in xs]
        pos = xs + (k - (len(evs) - 1) / 2) * width
        ax.bar(pos, ys, width=width, color=_COLORS[k % len(_COLORS)], label=e.matcher)
        for x, y, c in zip(pos, ys, cnt):
            ax.annotate(str(c), (x, y), ha="center", va="bottom", fontsize=6)
    ax.set_xlabel("number of features matched")
    ax.set_ylabel("false matches (%)")
    ax.set_title("false matches versus features matched (counts above bars)", fontsize=9)
    ax.set_ylim(0, 105)
    if evs:
        ax.legend(fontsize=8)
    return ax


def plot_precision_recall(ax: Axes, evaluations: Sequence[Evaluation], *,
                          radius: float = 1.0) -> Axes:
    """Precision versus recall at ``radius`` over the acceptance threshold N (annotated)."""
    key = f"recall_at_{radius:g}m"
    lowest = 1.0
    for k, e in enumerate(evaluations):
        rows = e.precision_recall(range(3, 16))
        r = np.array([np.nan if row.get(key) is None else row[key] for row in rows], float)
        p = np.array([np.nan if row["precision"] is None else row["precision"] for row in rows],
                     float)
        c = _COLORS[k % len(_COLORS)]
        if np.isfinite(p).any():
            lowest = min(lowest, float(np.nanmin(p)))
        ax.plot(r, p, "o-", color=c, label=e.matcher, ms=4)
        for row, x, y in zip(rows, r, p):
            if np.isfinite(x) and np.isfinite(y):
                ax.annotate(str(row["min_matches"]), (x, y), fontsize=6, xytext=(3, 2),
                            textcoords="offset points", color=c)
        pr, rr = e.precision(), e.recall(radius)
        if np.isfinite(pr) and np.isfinite(rr):
            ax.plot([rr], [pr], "*", color=c, ms=12, mec="k")
    ax.set_xlabel(f"recall at {radius:g} m")
    ax.set_ylabel("precision")
    ax.set_title("precision-recall over the threshold N (star: default)", fontsize=9)
    ax.set_xlim(0, 1.02)
    # zoom on the precisions reached (a curve pinned at 1.0 is otherwise a flat line)
    bottom = max(0.0, lowest - 0.05 * max(1.0 - lowest, 0.1)) if lowest < 1 else 0.9
    ax.set_ylim(bottom, 1.0 + 0.08 * (1.0 - bottom))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return ax


def plot_recall_vs_distance(ax: Axes, evaluations: Sequence[Evaluation],
                            edges: Sequence[float] | None = None) -> Axes:
    """Recall (true recognition of a place) versus the true distance scan-place (m)."""
    for k, e in enumerate(evaluations):
        ed, rec, cnt = e.recall_vs_distance(edges)
        mid = 0.5 * (ed[:-1] + ed[1:])
        ax.plot(mid, rec, "o-", color=_COLORS[k % len(_COLORS)], label=e.matcher, ms=4)
    ax.set_xlabel("true distance between scan and place (m)")
    ax.set_ylabel("recall")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.set_title("recall versus distance to the place", fontsize=9)
    ax.legend(fontsize=8)
    return ax


def _triangle(ax: Axes, T: Pose2D, *, color: str, size: float = 0.6, label: str | None = None,
              fill: bool = True) -> None:
    tri = np.array([[size, 0.0], [-size / 2, size / 2], [-size / 2, -size / 2]])
    w = T.apply(tri)
    ax.fill(w[:, 0], w[:, 1], color=color, alpha=0.9 if fill else 0.0, ec="k", lw=0.6,
            zorder=6, label=label)


def plot_map(ax: Axes, tmap: TopologicalMap, scans: Sequence[Scan] | None = None, *,
             pose: str = "true_pose", label_places: bool = True) -> Axes:
    """Figure 5: the run (true poses, else odometry) and the places as triangles, with edges."""
    def get(obj) -> Pose2D | None:
        return getattr(obj, pose, None) or getattr(obj, "odometry", None) or \
            getattr(obj, "pose", None)

    if scans is not None:
        xy = np.array([get(s).as_xytheta()[:2] for s in scans if get(s) is not None])
        if xy.size:
            ax.plot(xy[:, 0], xy[:, 1], "-", color="0.7", lw=0.8, label="path")
    for k, p in enumerate(tmap.places):
        T = get(p)
        if T is None:
            continue
        _triangle(ax, T, color="tab:blue", label="places" if k == 0 else None)
        if label_places:
            ax.annotate(p.id, (T.x, T.y), fontsize=7, xytext=(4, 4), textcoords="offset points")
    for e in tmap.edges:
        a, b = get(tmap[e.a]), get(tmap[e.b])
        if a is not None and b is not None:
            ax.plot([a.x, b.x], [a.y, b.y], ":", color="tab:blue", lw=0.6)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"{len(tmap)} places, {len(tmap.edges)} edges", fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=7, loc="best")
    return ax


def plot_place_recognitions(ax: Axes, evaluation: Evaluation, tmap: TopologicalMap,
                            scans: Sequence[Scan], place_id: str) -> Axes:
    """Figure 7: the positions from which a place was recognised truly (dark) or falsely (light).

    Features of the place are drawn at its true pose; recognitions are the accepted matches.
    """
    place = tmap[place_id]
    xy = np.array([s.true_pose.as_xytheta()[:2] for s in scans if s.true_pose is not None])
    if xy.size:
        ax.plot(xy[:, 0], xy[:, 1], "-", color="0.85", lw=0.8)
    true_xy, false_xy = [], []
    for r in evaluation.records:
        if r.place != place_id or not r.accepted or scans[r.scan].true_pose is None:
            continue
        if r.label not in ("true", "false"):  # no ground truth to judge it: not drawn
            continue
        p = scans[r.scan].true_pose
        (true_xy if r.label == "true" else false_xy).append((p.x, p.y))
    if true_xy:
        a = np.array(true_xy)
        ax.plot(a[:, 0], a[:, 1], "o", color="navy", ms=4, label=f"true ({len(a)})")
    if false_xy:
        a = np.array(false_xy)
        ax.plot(a[:, 0], a[:, 1], "o", color="orange", ms=4, label=f"false ({len(a)})")
    T = place.true_pose or place.pose
    if T is not None:
        if place.features.n_points:
            f = T.apply(place.features.points)
            ax.plot(f[:, 0], f[:, 1], "k+", ms=6, label="place features")
        _triangle(ax, T, color="tab:red", label=f"place {place_id}")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"{evaluation.matcher}: recognitions of {place_id}", fontsize=9)
    ax.legend(fontsize=7)
    return ax


def _by(rows: Sequence[Mapping[str, Any]], key: str) -> dict[Any, list[Mapping[str, Any]]]:
    out: dict[Any, list[Mapping[str, Any]]] = {}
    for r in rows:
        out.setdefault(r[key], []).append(r)
    return out


def plot_bench_speed(ax: Axes, rows: Sequence[Mapping[str, Any]], *,
                     outlier_ratio: float | None = None) -> Axes:
    """Median match time (ms, log scale) versus features per scan, one line per matcher.

    At one outlier ratio (default: the middle one of the rows).
    """
    ratios = sorted({r["outlier_ratio"] for r in rows})
    ratio = ratios[len(ratios) // 2] if outlier_ratio is None else outlier_ratio
    for k, (name, rs) in enumerate(_by(rows, "matcher").items()):
        rs = sorted((r for r in rs if r["outlier_ratio"] == ratio), key=lambda r: r["n_features"])
        ax.plot([r["n_features"] for r in rs], [r["median_ms"] for r in rs], "o-",
                color=_COLORS[k % len(_COLORS)], label=name)
    ax.set_yscale("log")
    ax.set_xlabel("features per scan")
    ax.set_ylabel("median match time (ms)")
    ax.set_title(f"speed versus features (outlier ratio {ratio:g})", fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return ax


def plot_bench_false(ax: Axes, rows: Sequence[Mapping[str, Any]], *,
                     n_features: int | None = None) -> Axes:
    """False-match rate and recovery rate versus outlier ratio, one colour per matcher."""
    counts = sorted({r["n_features"] for r in rows})
    n = counts[len(counts) // 2] if n_features is None else n_features
    for k, (name, rs) in enumerate(_by(rows, "matcher").items()):
        rs = sorted((r for r in rs if r["n_features"] == n), key=lambda r: r["outlier_ratio"])
        c = _COLORS[k % len(_COLORS)]
        x = [r["outlier_ratio"] for r in rs]
        ax.plot(x, [r["false_match_rate"] for r in rs], "o-", color=c, label=f"{name} false")
        ax.plot(x, [r["recovered"] for r in rs], "s--", color=c, alpha=0.6,
                label=f"{name} recovered")
    ax.set_xlabel("outlier ratio")
    ax.set_ylabel("rate")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(f"false matches and recovery versus outliers ({n} features)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return ax
