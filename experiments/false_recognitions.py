"""Draw and classify the false recognitions of an ``evaluate --gate none`` run.

Usage::

    mcsmatch evaluate LOG --matcher mcs --gate none --out DIR --no-figures
    python experiments/false_recognitions.py LOG DIR/matches.csv OUT.png

The map is rebuilt from LOG with the evaluation's defaults (``mcsmatch.cli.evaluate.build_map``;
give ``--places MAP.json`` when the run used a saved map). Every accepted false recognition is
drawn in its place's frame: the place's rays' endpoints (grey, the place's views, its learned
ones left out), the query's endpoints at the matched pose (red) and at the true pose (green),
with the two poses as arrows. Each is classified by its pose error against the truth:

* ``turned``: heading off by more than 2.5 rad (a corridor seen the other way round);
* ``shifted``: heading within 0.3 rad but more than 1 m off (aliasing along a corridor);
* ``rotated``: heading off by 0.3-2.5 rad and more than 1 m off;
* ``near``: the rest (a few tenths of a metre or radian outside the 0.4 m / 0.1 rad gate).

The view is the place's extent (its endpoints) with a margin: a true pose far away lies
outside it (its distance is in the panel's title).

It prints one line per false recognition (scan, place, class, errors, score, margin, how many
places the scan was accepted at) and the counts per class.
"""

from __future__ import annotations

import argparse
import csv
import math

import numpy as np

from mcsmatch.cli import build_parser
from mcsmatch.cli._common import load_scans_from_args
from mcsmatch.cli.evaluate import build_map
from mcsmatch.evaluation import extract_all
from mcsmatch.geometry import Pose2D


def classify(error_distance: float, error_angle: float) -> str:
    """``turned``, ``shifted``, ``rotated`` or ``near`` (module docstring).

    >>> classify(48.0, 3.1), classify(2.5, 0.01), classify(33.0, 1.56), classify(0.44, 0.08)
    ('turned', 'shifted', 'rotated', 'near')
    """
    if error_angle > 2.5:
        return "turned"
    if error_distance > 1.0:
        return "shifted" if error_angle < 0.3 else "rotated"
    return "near"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log")
    ap.add_argument("matches", help="matches.csv of the run")
    ap.add_argument("out", help="PNG to write")
    ap.add_argument("--places", default=None, help="the run's saved map, if it used one")
    ap.add_argument("--columns", type=int, default=5)
    a = ap.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cli = ["evaluate", a.log, "--gate", "none", "--matcher", "mcs"]
    if a.places:
        cli += ["--places", a.places]
    args = build_parser().parse_args(cli)
    scans = load_scans_from_args(args)
    tmap = build_map(args, scans, extract_all(scans))
    with open(a.matches, newline="") as fh:
        rows = list(csv.DictReader(fh))
    accepted = [r for r in rows if r["accepted"] == "True"]
    per_scan: dict[str, int] = {}
    for r in accepted:
        per_scan[r["scan"]] = per_scan.get(r["scan"], 0) + 1
    false = [r for r in accepted if r["label"] == "false"]
    counts: dict[str, int] = {}
    n = max(len(false), 1)
    cols = min(a.columns, n)
    rws = math.ceil(n / cols)
    fig, axes = plt.subplots(rws, cols, figsize=(3.2 * cols, 3.2 * rws), squeeze=False)
    for ax in axes.ravel()[len(false):]:
        ax.axis("off")
    for ax, r in zip(axes.ravel(), false):
        place = tmap[r["place"]]
        q = scans[int(r["scan"])]
        T = Pose2D(float(r["x"]), float(r["y"]), float(r["theta"]))
        Tt = Pose2D(float(r["true_x"]), float(r["true_y"]), float(r["true_theta"]))
        kind = classify(float(r["error_distance"]), float(r["error_angle"]))
        counts[kind] = counts.get(kind, 0) + 1
        ref = np.concatenate([Tv.apply(s.points()) for s, Tv in place.rays])
        ax.plot(ref[:, 0], ref[:, 1], ".", ms=1, color="0.6", label="place")
        for pose, colour, name in ((T, "tab:red", "matched"), (Tt, "tab:green", "true")):
            pts = pose.apply(q.points())
            ax.plot(pts[:, 0], pts[:, 1], ".", ms=1, color=colour, label=f"query, {name}")
            ax.annotate("", xy=(pose.x + math.cos(pose.theta), pose.y + math.sin(pose.theta)),
                        xytext=(pose.x, pose.y),
                        arrowprops={"arrowstyle": "->", "color": colour, "lw": 1.5})
        ax.set_title(f"scan {r['scan']} at {r['place']}: {kind}\n"
                     f"{float(r['error_distance']):.2f} m, {float(r['error_angle']):.2f} rad off,"
                     f" score {float(r['score']):.2f}", fontsize=8)
        lo, hi = np.percentile(ref, 1, axis=0) - 3.0, np.percentile(ref, 99, axis=0) + 3.0
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.tick_params(labelsize=6)
        print(f"scan {r['scan']:>5} place {r['place']:>5} {kind:8s} "
              f"{float(r['error_distance']):7.2f} m {float(r['error_angle']):5.2f} rad "
              f"score {float(r['score']):.3f} margin {float(r['margin']):.3f} "
              f"accepted at {per_scan[r['scan']]} place(s)")
    if false:
        axes[0, 0].legend(fontsize=6, markerscale=6, loc="best")
    fig.suptitle(f"{a.log.split('/')[-1]}: {len(false)} false of {len(accepted)} accepted "
                 "(grey place, red query as matched, green as true; place frame, m)", fontsize=9)
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)
    print("false by class:", dict(sorted(counts.items())))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
