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
    "plot_precision_recall_by_score",
    "plot_map",
    "plot_place_recognitions",
    "plot_bench_speed",
    "plot_bench_false",
]

_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")


def plot_discrepancy_histogram(ax: Axes, evaluation: Evaluation, *, inside: bool = True,
                               against: str = "predicted", gate: float = TRUE_GATE[0],
                               gate_angle: float = TRUE_GATE[1], bin_width: float | None = None,
                               max_distance: float = 20.0) -> Axes:
    """Figure 10 (``inside=True``) or 11: frequency of the distance discrepancies of candidates.

    The candidates (pose with at least 3 matched features, before any gate) of one matcher whose
    discrepancy is known, bars stacked by the ground-truth label (true / false / unknown).
    **Inside** the gate means both within ``gate`` (m) and ``gate_angle`` (rad) of the reference
    pose, as the paper's gate (§6; default 0.4 m, 0.1 rad); Figure 11 shows every other candidate,
    so a candidate close in distance but turned more than ``gate_angle`` is drawn there. With the
    odometry gate and ``N = 3`` Figure 10 is exactly the accepted matches. ``against`` is
    ``"predicted"`` (the odometry prediction, the paper's figure) or ``"truth"``.

    Bins of 0.025 m inside the gate, 0.25 m outside. Figure 11 is cut at ``max_distance`` (m,
    default 20, a building-sized error): every candidate beyond goes into one **overflow bin**,
    drawn hatched at the right end and counted in the title, so the bars always add up to the
    count in the title.
    """
    d, a, label = evaluation.pose_discrepancies(against)
    in_gate = (d <= gate) & (a <= gate_angle)
    sel = in_gate if inside else ~in_gate
    d, label = d[sel], label[sel]
    overflow, hi = 0, None
    if inside:
        bins = np.arange(0.0, gate + 1e-9, bin_width or 0.025)
    else:
        w = bin_width or 0.25
        top = min(max(float(d.max()) if d.size else gate + 0.5, gate + 0.5), max_distance)
        nb = int(np.ceil(top / w - 1e-9))
        hi = nb * w
        over = d > hi
        overflow = int(over.sum())
        bins = np.arange(nb + (2 if overflow else 1)) * w
        d = np.where(over, hi + 0.5 * w, d)
    groups = [("true", "tab:green"), ("false", "tab:red"), ("unknown", "0.6")]
    data = [d[label == g] for g, _ in groups]
    ax.hist(data, bins=bins, stacked=True, color=[c for _, c in groups],
            label=[f"{g} ({len(x)})" for (g, _), x in zip(groups, data)])
    what = "odometry prediction" if against == "predicted" else "ground truth"
    where = "inside" if inside else "outside"
    title = (f"{evaluation.matcher}: {len(d)} candidates {where} the {gate:g} m, "
             f"{gate_angle:g} rad gate")
    if overflow:
        w = bins[1] - bins[0]
        ax.axvspan(hi, hi + w, color="none", ec="k", hatch="///", lw=0.0, zorder=0)
        ax.annotate(f"> {hi:g} m\n{overflow}", (hi + 0.5 * w, 1.0),
                    xycoords=("data", "axes fraction"), xytext=(0, -4),
                    textcoords="offset points", ha="center", va="top", fontsize=7)
        title += f"\n({overflow} beyond {hi:g} m in the last bin)"
        lo, up = ax.get_ylim()
        ax.set_ylim(lo, up * 1.15)  # room for the overflow note above its bar
    ax.set_title(title, fontsize=9)
    ax.set_xlabel(f"distance discrepancy to the {what} (m)")
    ax.set_ylabel("candidates")
    ax.legend(fontsize=7, loc="upper center" if overflow else "best")
    return ax


def plot_false_rate_by_features(ax: Axes, evaluations: Sequence[Evaluation], *,
                                accepted_only: bool = False, max_features: int = 20) -> Axes:
    """Figure 12: percentage of false matches versus the number of features matched.

    One bar group per matcher at every whole number of features (integer ticks); the count of
    candidates behind each bar is written vertically above it.
    """
    from matplotlib.ticker import MaxNLocator

    evs = list(evaluations)
    width = 0.8 / max(len(evs), 1)
    seen: set[int] = set()
    for k, e in enumerate(evs):
        rates = e.false_rate_by_features(accepted_only=accepted_only)
        xs = np.array([n for n in rates if n <= max_features])
        if xs.size == 0:
            continue
        seen.update(int(x) for x in xs)
        ys = np.array([100.0 * rates[n][1] for n in xs])
        cnt = [rates[n][0] for n in xs]
        pos = xs + (k - (len(evs) - 1) / 2) * width
        ax.bar(pos, ys, width=width, color=_COLORS[k % len(_COLORS)], label=e.matcher)
        for x, y, c in zip(pos, ys, cnt):
            ax.annotate(str(c), (x, y), xytext=(0, 2), textcoords="offset points", ha="center",
                        va="bottom", fontsize=7, rotation=90)
    if seen:
        ax.set_xticks(sorted(seen))
    else:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("number of features matched")
    ax.set_ylabel("false matches (%)")
    ax.set_title("false matches versus features matched (candidates above the bars)",
                 fontsize=9)
    ax.set_ylim(0, 122)
    ax.set_yticks(np.arange(0, 101, 20))
    if evs:
        ax.legend(fontsize=8, loc="upper right")
    return ax


_MARKERS = ("o", "s", "^", "D", "v")
_STYLES = ("-", "--", "-.", ":", "-")


def plot_precision_recall(ax: Axes, evaluations: Sequence[Evaluation], *,
                          radius: float = 1.0) -> Axes:
    """Precision versus recall at ``radius`` over the acceptance threshold N.

    One curve per matcher, each with its own marker and line style; the first is drawn on top,
    later ones hollow and dashed, so coinciding curves stay visible. Points are labelled with
    their N where the label does not collide with one already placed (N = 3 always); the star
    marks the run's own threshold.
    """
    key = f"recall_at_{radius:g}m"
    evs = list(evaluations)
    curves = []
    lowest = 1.0
    for e in evs:
        rows = e.precision_recall(range(3, 16))
        r = np.array([np.nan if row.get(key) is None else row[key] for row in rows], float)
        p = np.array([np.nan if row["precision"] is None else row["precision"] for row in rows],
                     float)
        if np.isfinite(p).any():
            lowest = min(lowest, float(np.nanmin(p)))
        curves.append((e, rows, r, p))
    # zoom on the precisions reached (a curve pinned at 1.0 is otherwise a flat line)
    bottom = max(0.0, lowest - 0.05 * max(1.0 - lowest, 0.1)) if lowest < 1 else 0.9
    top = 1.0 + 0.08 * (1.0 - bottom)
    placed: list[tuple[float, float]] = []
    for k, (e, rows, r, p) in enumerate(curves):
        c = _COLORS[k % len(_COLORS)]
        ax.plot(r, p, linestyle=_STYLES[k % len(_STYLES)], marker=_MARKERS[k % len(_MARKERS)],
                color=c, label=e.matcher, ms=6 if k == 0 else 5, lw=1.6 if k == 0 else 1.2,
                mfc=c if k == 0 else "none", zorder=10 - k)
        dx, dy = (5, 4) if k % 2 == 0 else (-5, -11)
        for row, x, y in zip(rows, r, p):
            if not (np.isfinite(x) and np.isfinite(y)):
                continue
            fx, fy = x / 1.02, (y - bottom) / (top - bottom)  # axes fractions
            if row["min_matches"] != 3 and any(abs(fx - u) < 0.045 and abs(fy - v) < 0.05
                                               for u, v in placed):
                continue
            placed.append((fx, fy))
            ax.annotate(f"N={row['min_matches']}" if row["min_matches"] == 3
                        else str(row["min_matches"]), (x, y), fontsize=7, xytext=(dx, dy),
                        textcoords="offset points", color=c, ha="left" if dx > 0 else "right")
        pr, rr = e.precision(), e.recall(radius)
        if np.isfinite(pr) and np.isfinite(rr):
            ax.plot([rr], [pr], "*", color=c, ms=16 - 4 * min(k, 2), mec="k", zorder=20 + k)
    ax.set_xlabel(f"recall at {radius:g} m")
    ax.set_ylabel("precision")
    ax.set_title("precision-recall over the threshold N (star: this run's N)", fontsize=9)
    ax.set_xlim(0, 1.02)
    ax.set_ylim(bottom, top)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    return ax


def plot_precision_recall_by_score(ax: Axes, evaluations: Sequence[Evaluation], *,
                                   radius: float = 1.0,
                                   mark: float | None = None) -> Axes:
    """Precision and recall at ``radius`` versus the sensor-model score threshold (issue 9).

    One solid (precision) and one dashed (recall) curve per matcher over the thresholds of
    :meth:`~mcsmatch.evaluation.Evaluation.precision_recall_by_score`; ``mark`` draws a vertical
    line at a threshold (e.g. the default), and a dotted line marks precision 0.99. Each
    matcher's curves are drawn thinner than the previous one's and with their own marker, so
    curves that coincide (several matchers at precision 1.0) all stay visible.
    """
    key = f"recall_at_{radius:g}m"
    markers = "osD^v"
    for k, e in enumerate(evaluations):
        rows = e.precision_recall_by_score()
        t = np.array([r["min_score"] for r in rows], float)
        p = np.array([np.nan if r["precision"] is None else r["precision"] for r in rows], float)
        rc = np.array([np.nan if r.get(key) is None else r[key] for r in rows], float)
        c = _COLORS[k % len(_COLORS)]
        lw = max(0.8, 2.8 - 0.8 * k)
        style = dict(color=c, marker=markers[k % len(markers)], ms=4, mfc="none",
                     markevery=max(1, len(t) // 8))
        ax.plot(t, p, "-", lw=lw, label=f"{e.matcher} precision", **style)
        ax.plot(t, rc, "--", lw=0.75 * lw, label=f"{e.matcher} recall at {radius:g} m", **style)
    ax.axhline(0.99, color="0.5", lw=0.8, ls=":", label="precision 0.99")
    if mark is not None:
        ax.axvline(mark, color="k", lw=0.8)
        ax.annotate(f"threshold {mark:g}", (mark, 0.02), xytext=(3, 0),
                    textcoords="offset points", fontsize=7)
    ax.set_xlabel("sensor-model score threshold (nats per beam in view)")
    ax.set_ylabel("precision, recall")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.set_title("precision and recall versus the score threshold", fontsize=9)
    ax.legend(fontsize=7, loc="lower left")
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
             pose: str = "true_pose", label_places: bool = True, world: Any = None,
             max_world_scans: int = 400) -> Axes:
    """Figure 5: the world, the run (true poses, else odometry) and the places as triangles.

    The world under them is ``world``'s wall segments and circles when given (anything with
    ``walls (W, 2, 2)`` and ``circles (C, 3)`` in metres, e.g. the simulator's
    :class:`~mcsmatch.simulator.World`), else the returns of up to ``max_world_scans`` scans
    (evenly spaced along the run) drawn at their poses: on a corrected log, the building's plan.
    """
    def get(obj) -> Pose2D | None:
        return getattr(obj, pose, None) or getattr(obj, "odometry", None) or \
            getattr(obj, "pose", None)

    if world is not None:
        walls = np.asarray(getattr(world, "walls", np.zeros((0, 2, 2))), float).reshape(-1, 2, 2)
        for k, seg in enumerate(walls):
            ax.plot(seg[:, 0], seg[:, 1], "-", color="0.25", lw=1.0, zorder=1,
                    label="walls" if k == 0 else None)
        circles = np.asarray(getattr(world, "circles", np.zeros((0, 3))), float).reshape(-1, 3)
        if len(circles):
            t = np.linspace(0, 2 * np.pi, 13)
            for k, (cx, cy, r) in enumerate(circles):
                ax.fill(cx + r * np.cos(t), cy + r * np.sin(t), color="0.25", lw=0, zorder=1,
                        label="poles, columns" if k == 0 else None)
    elif scans is not None:
        posed = [s for s in scans if get(s) is not None and s.valid_mask.any()]
        if posed:
            step = max(1, int(np.ceil(len(posed) / max_world_scans)))
            pts = np.vstack([get(s).apply(s.points()) for s in posed[::step]])
            ax.scatter(pts[:, 0], pts[:, 1], s=0.3, color="0.35", lw=0, zorder=1,
                       label="scans at their poses", rasterized=True)
    if scans is not None:
        xy = np.array([get(s).as_xytheta()[:2] for s in scans if get(s) is not None])
        if xy.size:
            ax.plot(xy[:, 0], xy[:, 1], "-", color="tab:orange", lw=0.8, alpha=0.8, zorder=2,
                    label="path")
    for k, p in enumerate(tmap.places):
        T = get(p)
        if T is None:
            continue
        _triangle(ax, T, color="tab:blue", label="places" if k == 0 else None)
        if label_places:
            ax.annotate(p.id, (T.x, T.y), fontsize=7, xytext=(4, 4), textcoords="offset points",
                        zorder=7)
    for e in tmap.edges:
        a, b = get(tmap[e.a]), get(tmap[e.b])
        if a is not None and b is not None:
            ax.plot([a.x, b.x], [a.y, b.y], ":", color="tab:blue", lw=0.6, zorder=3)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"{len(tmap)} places, {len(tmap.edges)} edges", fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=7, loc="best", markerscale=4)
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
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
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
