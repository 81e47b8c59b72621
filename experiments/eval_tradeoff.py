"""What precision costs in recall without odometry: the accepted recognitions re-judged offline.

Usage::

    mcsmatch evaluate ../shared/datasets/carmen/LOG-corrected.log.gz --matcher mcs --gate none \\
        --jobs 2 --json --no-figures --out DIR/LOG --save-map DIR/LOG.map.json.gz
    python experiments/eval_tradeoff.py DIR --logs aces,csail,seattle,intel --out FIG.png

Every recognition the run accepted (``DIR/LOG/matches.csv``) is scored again against its place
in the saved map (``DIR/LOG.map.json.gz``), from the scans alone, for the rules below; a rule
can only remove recognitions, so its true / false kept are read off directly (the learned views
a removed recognition would not have taught are not replayed: a few tenths of a percent):

* ``score``: the score threshold raised (``--min-score``);
* ``margin``: the distinctiveness margin raised (``--min-margin``);
* ``turned``: the best score of the scan turned by pi in the same place
  (:func:`mcsmatch.recognition.acceptance.turned_score`) must be beaten by the threshold
  (``--turned-rival`` with every answer's margin);
* ``shifted``: the same for the scan moved 2-12 m along its heading, ICP-refined and at least
  1.5 m from the recognised pose (a repeated corridor further on);
* ``turned+shifted``: both rivals;
* ``view``: the views' veto (:func:`mcsmatch.recognition.acceptance.worst_view_score`, its
  threshold swept).

It prints, per log and rule, the true / false kept at each threshold, and draws precision
against the true recognitions kept, one panel per log (the dashed line: precision 0.99). The
per-recognition values are cached in ``DIR/LOG.tradeoff.npz`` (``--fresh`` recomputes them).
"""

from __future__ import annotations

import argparse
import csv
import math
import os

import numpy as np

DATA = os.environ.get("MCSMATCH_DATA", "/work/shared/datasets/carmen")

#: rule -> (threshold values swept, what the threshold is compared with)
RULES = {
    "score": (np.round(np.arange(1.0, 1.31, 0.05), 2), "score"),
    "margin": (np.round(np.arange(0.5, 1.21, 0.1), 2), "margin"),
    "turned": (np.round(np.arange(-0.2, 0.61, 0.1), 2), "score - turned"),
    "shifted": (np.round(np.arange(-0.2, 0.61, 0.1), 2), "score - shifted"),
    "turned+shifted": (np.round(np.arange(-0.2, 0.61, 0.1), 2), "score - max(turned, shifted)"),
    "view": (np.round(np.arange(-0.3, 0.61, 0.1), 2), "worst view"),
}
SHIFTS = tuple(float(d) for d in range(-12, 13) if abs(d) >= 2)


def shifted_score(rays, ref_points, query, T) -> float:
    """Best score of the query moved ``SHIFTS`` metres along its heading in the place and
    refined by ICP, among the poses ending at least 1.5 m from ``T`` (-inf: none)."""
    from mcsmatch.geometry import Pose2D
    from mcsmatch.recognition.submaps import icp_pose
    from mcsmatch.scoring import RangeImage, score_views

    img, pts = RangeImage(query), query.points()
    best = -math.inf
    for dx in SHIFTS:
        T1 = icp_pose(ref_points, pts, T @ Pose2D(dx, 0.0, 0.0))
        if T1 is None or (T.inv() @ T1).distance < 1.5:
            continue
        best = max(best, float(score_views(rays, img, T1).score))
    return best


def features(folder: str, log: str, fresh: bool = False) -> dict[str, np.ndarray]:
    """Per accepted recognition of ``folder/log``: label (True: true), score, margin, turned,
    shifted, worst view (cached in ``folder/log.tradeoff.npz``)."""
    cache = os.path.join(folder, f"{log}.tradeoff.npz")
    if os.path.exists(cache) and not fresh:
        return dict(np.load(cache))
    from mcsmatch.geometry import Pose2D
    from mcsmatch.io import open_scans
    from mcsmatch.recognition import TopologicalMap
    from mcsmatch.recognition.acceptance import turned_score, worst_view_score
    from mcsmatch.scoring import RangeImage

    scans = open_scans(os.path.join(DATA, f"{log}-corrected.log.gz")).scans
    tmap = TopologicalMap.load(os.path.join(folder, f"{log}.map.json.gz"))
    with open(os.path.join(folder, log, "matches.csv"), newline="") as fh:
        rows = [r for r in csv.DictReader(fh)
                if r["accepted"] == "True" and r["label"] in ("true", "false")]
    places: dict[str, tuple] = {}
    out = {k: [] for k in ("true", "score", "margin", "turned", "shifted", "view", "scan")}
    for r in rows:
        pid = r["place"]
        if pid not in places:
            rays = [(RangeImage(s), T) for s, T in tmap[pid].rays if s.valid_mask.any()]
            pts = np.concatenate([T.apply(s.points()) for s, T in tmap[pid].rays])
            places[pid] = (rays, pts)
        rays, pts = places[pid]
        q = scans[int(r["scan"])]
        T = Pose2D(float(r["x"]), float(r["y"]), float(r["theta"]))
        out["true"].append(r["label"] == "true")
        out["score"].append(float(r["score"]))
        out["margin"].append(float(r["margin"]))
        out["turned"].append(turned_score(rays, pts, q, T))
        out["shifted"].append(shifted_score(rays, pts, q, T))
        out["view"].append(worst_view_score(rays, q, T))
        out["scan"].append(int(r["scan"]))
    arrays = {k: np.asarray(v) for k, v in out.items()}
    np.savez(cache, **arrays)
    return arrays


def statistic(f: dict[str, np.ndarray], rule: str) -> np.ndarray:
    """The value a rule thresholds (module docstring), per recognition."""
    if rule == "score":
        return f["score"]
    if rule == "margin":
        return f["margin"]
    if rule == "turned":
        return f["score"] - f["turned"]
    if rule == "shifted":
        return f["score"] - f["shifted"]
    if rule == "turned+shifted":
        return f["score"] - np.maximum(f["turned"], f["shifted"])
    return f["view"]


def kept(f: dict[str, np.ndarray], rule: str, threshold: float) -> tuple[int, int]:
    """True and false recognitions a rule keeps at a threshold.

    >>> f = {"true": np.array([True, True, False]), "score": np.array([1.3, 1.0, 1.1]),
    ...      "margin": np.zeros(3), "turned": np.zeros(3), "shifted": np.zeros(3),
    ...      "view": np.zeros(3)}
    >>> kept(f, "score", 1.05), kept(f, "view", 0.0)
    ((1, 1), (2, 1))
    """
    k = statistic(f, rule) >= threshold - 1e-12
    return int((k & f["true"]).sum()), int((k & ~f["true"]).sum())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder")
    ap.add_argument("--logs", default="aces,csail,seattle,intel")
    ap.add_argument("--out", default=None, help="PNG to write")
    ap.add_argument("--fresh", action="store_true", help="recompute the cached values")
    a = ap.parse_args(argv)
    logs = [s for s in a.logs.split(",") if s]
    data = {log: features(a.folder, log, a.fresh) for log in logs}
    for rule, (values, what) in RULES.items():
        print(f"\n{rule} ({what} >= t): true / false kept, precision")
        print("t      " + "".join(f"{log:>24}" for log in logs))
        for t in values:
            cells = []
            for log in logs:
                nt, nf = kept(data[log], rule, float(t))
                cells.append(f"{nt:>5} / {nf:<3} {nt / max(nt + nf, 1):.3f}")
            print(f"{t:<6} " + "".join(f"{c:>24}" for c in cells))
    if a.out:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, len(logs), figsize=(4.2 * len(logs), 4.0), squeeze=False)
        for ax, log in zip(axes[0], logs):
            f = data[log]
            n_true = int(f["true"].sum())
            for rule, (values, _) in RULES.items():
                pts = [kept(f, rule, float(t)) for t in values]
                x = [nt / max(n_true, 1) for nt, _ in pts]
                y = [nt / max(nt + nf, 1) for nt, nf in pts]
                ax.plot(x, y, "o-", ms=3, label=rule)
            ax.axhline(0.99, ls="--", color="0.4", lw=1)
            ax.set_title(f"{log}: {n_true} true / {int((~f['true']).sum())} false accepted",
                         fontsize=9)
            ax.set_xlabel("true recognitions kept (fraction)")
            ax.set_ylabel("precision")
            ax.grid(alpha=0.3)
        axes[0, 0].legend(fontsize=7, loc="lower left")
        fig.suptitle("evaluate --gate none, mcs: each rule's threshold swept (dashed: 0.99)",
                     fontsize=10)
        fig.tight_layout()
        fig.savefig(a.out, dpi=110)
        print(f"\nwrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
