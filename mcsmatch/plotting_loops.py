"""Figures of a loop-closure run (``mcsmatch loops --out DIR``), after seed 001's Figure 4.

* ``loops_pr.png``: precision against recall as the score threshold sweeps (FLIRT's plot);
* ``loops_recall_vs_distance.png``: the fraction of queries closed correctly at the reporting
  threshold, among those whose nearest earlier scan (facing within 1 rad) lies within a given
  distance (seed 001, Figure 4 right: "recall rate for different maximum distances");
* ``loops_confusion.png``: the ground-truth and the estimated confusion matrices side by side
  (seed 001, Figure 4: dark is similar).

Every function draws on a ``matplotlib.figure.Figure`` of its own (no pyplot, no backend
selection), so the library never touches global matplotlib state.
"""

from __future__ import annotations

import os

import numpy as np

# ``result`` is a mcsmatch.loops.LoopResult, not imported here so that the loops module
# (which calls write_loop_figures lazily) and this one form no import cycle

__all__ = ["plot_pr", "plot_recall_vs_distance", "plot_confusion", "write_loop_figures"]


def _figure(w: float, h: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), dpi=110, layout="constrained")


def plot_pr(result, ax) -> None:
    """Precision against recall over the score thresholds, with the 0.99 point marked."""
    t, p, r = result.pr_curve()
    ax.plot(r, p, "-", color="C0", lw=1.8, label=f"{result.matcher}")
    r99, t99 = result.recall_at_precision(0.99)
    if t99 is not None and result.exists.any():  # the curve's own point, not a line at 0.99
        p99 = float(p[np.flatnonzero(t == t99)[0]])
        ax.plot([r99], [p99], "o", color="C3",
                label=f"precision >= 0.99: recall {r99:.2f} ({_what(result)} >= {t99:.2f}, "
                f"precision {p99:.3f})")
    if not result.exists.any():
        ax.text(0.5, 0.5, "no query has a loop (a database scan within "
                f"{result.params.loop_distance:g} m and {result.params.loop_angle:g} rad):\n"
                "recall is undefined", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlim(0, 1.0)
    ax.set_ylim(min(0.5, float(np.min(p)) - 0.02) if p.size else 0.5, 1.005)
    ax.set_xlabel("recall (correct best candidates / queries with a loop)")
    ax.set_ylabel("precision (correct / reported)")
    ax.set_title(f"Loop closure on {result.log}: {int(result.exists.sum())} queries with a loop")
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="lower left", fontsize=8)


def plot_recall_vs_distance(result, ax, *, threshold: float | None = None) -> None:
    """Cumulative recall against the distance to the nearest earlier scan (seed Fig. 4 right)."""
    t = result.threshold() if threshold is None else threshold
    s = result.best_scores()
    closed = result.correct & (s >= t)
    closed_any = result.correct
    d = result.nearest
    grid = np.arange(0.5, 5.01, 0.5)
    rec, rec_any, counts = [], [], []
    for g in grid:
        sel = d <= g
        counts.append(int(sel.sum()))
        rec.append(closed[sel].mean() if sel.any() else np.nan)
        rec_any.append(closed_any[sel].mean() if sel.any() else np.nan)
    ax.plot(grid, rec, "o-", color="C0", label=f"at the threshold ({_what(result)} >= {t:.2f})")
    ax.plot(grid, rec_any, "s--", color="C7", label="best candidate correct, any score")
    for g, r, c in zip(grid, rec, counts):
        if np.isfinite(r):
            ax.annotate(str(c), (g, r), textcoords="offset points", xytext=(0, -13),
                        ha="center", fontsize=7, color="C0")
    ax.set_ylim(0, 1.05)
    ax.set_xlabel("nearest earlier scan (facing within 1 rad) within ... m")
    ax.set_ylabel("fraction of those queries closed correctly")
    ax.set_title("Recall against the distance between scans (numbers: queries)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower left", fontsize=8)


def _truth_matrix(result) -> np.ndarray:
    """``(n, n)``: ``1 - d / loop_distance`` for revisits within the loop condition, else 0."""
    poses = result.true_poses
    n = len(poses)
    xy = np.array([[p.x, p.y] for p in poses]).reshape(-1, 2)
    th = np.array([p.theta for p in poses])
    d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    dh = np.abs((th[:, None] - th[None, :] + np.pi) % (2 * np.pi) - np.pi)
    prm = result.params
    near = (d <= prm.loop_distance) & (dh <= prm.loop_angle)
    if result.travel is not None:  # only revisits: pairs at least min_travel of path apart
        tr = np.asarray(result.travel)
        near &= np.abs(tr[:, None] - tr[None, :]) >= prm.min_travel
    m = np.where(near, 1.0 - d / prm.loop_distance, 0.0)
    np.fill_diagonal(m, 0.0)
    return m[:n, :n]


def plot_confusion(result, ax_truth, ax_est, *, threshold: float | None = None,
                   max_size: int = 300) -> None:
    """Ground truth (left) and estimated (right) confusion matrices, dark = similar.

    Truth: revisits (at least ``min_travel`` of path apart) within 3 m and 1 rad, darker
    when nearer. Estimated: the reported closures
    (best candidates at or above the threshold), darker with higher score, mirrored so both are
    symmetric. Large runs are binned down to ``max_size`` pixels a side (maximum per bin).
    """
    t = result.threshold() if threshold is None else threshold
    n = len(result.outcomes)
    truth = _truth_matrix(result)
    est = np.zeros((n, n))
    smax = 0.0
    for c in result.closures(t):
        est[c.query, c.ref] = est[c.ref, c.query] = max(c.score, 1e-3)
        smax = max(smax, c.score)
    f = max(1, int(np.ceil(n / max_size)))
    if f > 1:
        m = (n + f - 1) // f * f

        def shrink(a):
            b = np.zeros((m, m))
            b[:n, :n] = a
            return b.reshape(m // f, f, m // f, f).max(axis=(1, 3))

        truth, est = shrink(truth), shrink(est)
    ids = result.scan_ids
    step = (ids[-1] - ids[0]) / (n - 1) if ids is not None and n > 1 else 1.0
    if ids is not None and n > 1 and np.allclose(np.diff(ids), step):  # the log's indices
        lo, hi, label = ids[0], ids[0] + n * step, "scan index in the log"
    else:
        lo, hi, label = 0, n, "scan (position in the run)"
    extent = (lo, hi, hi, lo)
    ax_truth.imshow(truth, cmap="gray_r", vmin=0, vmax=1, extent=extent,
                    interpolation="nearest")
    ax_truth.set_title(f"ground truth: revisits within {result.params.loop_distance:g} m and "
                       f"{result.params.loop_angle:g} rad")
    ax_est.imshow(est, cmap="gray_r", vmin=0, vmax=max(smax, 1e-3), extent=extent,
                  interpolation="nearest")
    ax_est.set_title(f"estimated: {len(result.closures(t))} closures, {_what(result)} >= {t:.2f}")
    for ax in (ax_truth, ax_est):
        ax.set_xlabel(label)
        ax.set_ylabel(label)


def write_loop_figures(result, out: str | os.PathLike) -> list[str]:
    """Write the three figures into ``out``; returns their file names."""
    names = []
    fig = _figure(6.0, 4.5)
    plot_pr(result, fig.add_subplot(1, 1, 1))
    fig.savefig(os.path.join(out, "loops_pr.png"))
    names.append("loops_pr.png")
    fig = _figure(6.5, 4.5)
    plot_recall_vs_distance(result, fig.add_subplot(1, 1, 1))
    fig.savefig(os.path.join(out, "loops_recall_vs_distance.png"))
    names.append("loops_recall_vs_distance.png")
    fig = _figure(11.0, 5.4)
    a, b = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    plot_confusion(result, a, b)
    fig.suptitle(f"Loop closures on {result.log} ({result.matcher})")
    fig.savefig(os.path.join(out, "loops_confusion.png"))
    names.append("loops_confusion.png")
    return names


def _what(result) -> str:
    """What the threshold applies to (:attr:`mcsmatch.loops.QueryOutcome.confidence`)."""
    return "confidence" if result.params.sequence else "score"
