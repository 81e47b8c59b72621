"""Look at each wrong and each rejected query of a localisation run (issue 11, CSAIL).

Reads the per-query records of ``mcsmatch localise LOG --out DIR`` (``DIR/localise.json``) and,
for every wrong answer (accepted, but more than 0.5 m or 0.2 rad from the corrected pose) and
every rejected query, compares the query scan with the map **at the answer and at the corrected
pose**: the scan's own map fit (:meth:`mcsmatch.localisation.GlobalMap.fits`, the mean
likelihood of its readings against the map's, sigma 0.1 m) and its range-image sensor-model
score (:meth:`mcsmatch.localisation.Localiser.score_pose`, nats per beam against the map scans
that see it). A wrong answer where the scan fits the map clearly better at the answer than at
the corrected pose (score higher by at least ``--margin`` nats per beam, the localiser's own
``path_score_margin``, and a higher fit) is listed as "the corrected log looks wrong here": it is
still counted as wrong (``correct`` is not redefined), and the run's figures are printed both
ways. ``--figure PNG`` draws the queries (the scan's readings over the map's, at the answer and at
the corrected pose).

    mcsmatch localise ../shared/datasets/carmen/csail-corrected.log.gz --json --out DIR
    python experiments/localise_cases.py ../shared/datasets/carmen/csail-corrected.log.gz \\
        DIR/localise.json --figure docs/localisation/csail_wrong.png --which wrong
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from mcsmatch.cli.localise import load_scans
from mcsmatch.geometry import Pose2D
from mcsmatch.localisation import GlobalMap, LocaliseParams, Localiser
from mcsmatch.scoring import RangeImage


def compare(log: str, records: list[dict], every: int = 10) -> list[dict]:
    """Per wrong or rejected record: the scan's fit and score at the answer and at the truth."""
    scans = load_scans(log)
    gmap = GlobalMap.from_scans(scans, every=every)
    loc = Localiser(gmap, "single", LocaliseParams())
    by_index = {s.index: s for s in scans}
    out = []
    for r in records:
        if r["correct"]:
            continue
        q = by_index[r["scan"]]
        pts = loc.features(q).oriented.scan_points
        img = RangeImage(q)
        row = {"scan": r["scan"], "accepted": r["accepted"], "reason": r["reason"],
               "error_m": r["error_m"], "error_rad": r["error_rad"], "pose": r["pose"],
               "true_pose": list(q.true_pose.as_xytheta())}
        for name, T in (("answer", None if r["pose"] is None else Pose2D(*r["pose"])),
                        ("truth", q.true_pose)):
            if T is None:
                row[f"{name}_fit"] = row[f"{name}_score"] = None
                continue
            row[f"{name}_fit"] = float(gmap.fits([T], pts)[0])
            row[f"{name}_score"] = float(loc.score_pose(T, img)[0])
        out.append(row)
    return out


def log_looks_wrong(row: dict, margin: float) -> bool:
    """The scan fits the map better at the wrong answer than at the corrected pose, by the
    sensor model (score higher by ``margin`` nats per beam) and by the map fit."""
    return (row["accepted"] and row["answer_score"] is not None
            and row["answer_score"] >= row["truth_score"] + margin
            and row["answer_fit"] > row["truth_fit"])


def figure(log: str, rows: list[dict], path_png: str, every: int = 10) -> None:
    """Each query's scan over the map's readings at the answer (left) and at the corrected
    pose (right), each panel 18 m wide about its pose, two queries a row."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scans = {s.index: s for s in load_scans(log)}
    gmap = GlobalMap.from_scans(list(scans.values()), every=every)
    mp = gmap.world.oriented.scan_points
    n = len(rows)
    ncols = 4 if n > 1 else 2
    nrows = int(np.ceil(2 * n / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.3 * ncols, 3.8 * nrows), squeeze=False)
    for ax in axes.flat:
        ax.set_axis_off()
    for k, row in enumerate(rows):
        q = scans[row["scan"]]
        pts = q.points()
        for j, (what, xyt) in enumerate((("answer", row["pose"]), ("truth", row["true_pose"]))):
            ax = axes.flat[2 * k + j]
            ax.set_axis_on()
            if xyt is None:
                ax.set_title(f"query {row['scan']}: no answer", fontsize=8)
                continue
            T = Pose2D(*xyt)
            near = np.hypot(mp[:, 0] - T.x, mp[:, 1] - T.y) < 12.0
            ax.plot(mp[near, 0], mp[near, 1], ".", ms=0.8, color="0.55")
            w = T.apply(pts)
            colour = "tab:red" if what == "answer" else "tab:green"
            ax.plot(w[:, 0], w[:, 1], ".", ms=1.6, color=colour)
            ax.plot([T.x], [T.y], "k^", ms=5)
            state = ("corrected" if what == "truth"
                     else "wrong" if row["accepted"] else "rejected")
            ax.set_title(f"query {row['scan']}, {state} pose\nscan fit "
                         f"{row[what + '_fit']:.2f}, score {row[what + '_score']:.2f}",
                         fontsize=8)
            ax.set_xlim(T.x - 9, T.x + 9)
            ax.set_ylim(T.y - 9, T.y + 9)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=6)
    fig.suptitle(f"{Path(log).name}: each query's scan (red: at the answer, green: at the "
                 "corrected pose) over the map's readings (grey)", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    fig.savefig(path_png, dpi=80)
    plt.close(fig)


def _fmt(v) -> str:
    return "  -  " if v is None else f"{v:5.2f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", help="the CARMEN log with corrected poses that was localised")
    ap.add_argument("records", help="localise.json written by mcsmatch localise --out")
    ap.add_argument("--matcher", default="single",
                    help="whose records in RECORDS: single, mcs or triad (default single)")
    ap.add_argument("--map-every", type=int, default=10,
                    help="map places: every K-th scan (default 10, as mcsmatch localise)")
    ap.add_argument("--margin", type=float, default=LocaliseParams().path_score_margin,
                    help="nats per beam (default: LocaliseParams().path_score_margin)")
    ap.add_argument("--which", choices=("wrong", "rejected", "all"), default="all",
                    help="the queries --figure draws (default all: wrong and rejected)")
    ap.add_argument("--figure", default=None, metavar="PNG",
                    help="draw the queries into PNG (default: no figure)")
    ap.add_argument("--json", default=None, metavar="PATH",
                    help="write the comparisons here (default: not written)")
    a = ap.parse_args(argv)
    recs = json.loads(Path(a.records).read_text())["records"][a.matcher]
    rows = compare(a.log, recs, a.map_every)
    for row in rows:
        verdict = "corrected log looks wrong here" if log_looks_wrong(row, a.margin) else ""
        print(f"{row['scan']:5d} {'wrong   ' if row['accepted'] else 'rejected'} "
              f"error {_fmt(row['error_m'])} m {_fmt(row['error_rad'])} rad | answer fit "
              f"{_fmt(row['answer_fit'])} score {_fmt(row['answer_score'])} | truth fit "
              f"{_fmt(row['truth_fit'])} score {_fmt(row['truth_score'])} {verdict}")
    n, acc = len(recs), sum(r["accepted"] for r in recs)
    right = sum(r["correct"] for r in recs)
    odd = sum(log_looks_wrong(r, a.margin) for r in rows)
    print(f"as counted: {right}/{n} correct ({100 * right / n:.1f} %), false "
          f"{100 * (acc - right) / max(acc, 1):.2f} %; the {odd} answers where the corrected log "
          f"looks wrong counted as right instead: {100 * (right + odd) / n:.1f} %, false "
          f"{100 * (acc - right - odd) / max(acc, 1):.2f} %")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    if a.figure:
        pick = [r for r in rows if a.which == "all"
                or (a.which == "wrong") == bool(r["accepted"])]
        figure(a.log, pick, a.figure, a.map_every)
    return 0


if __name__ == "__main__":
    sys.exit(main())
