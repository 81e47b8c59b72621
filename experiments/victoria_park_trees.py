"""Outdoor data (the paper's §2 "outdoor data" case): matching tree features in Victoria Park.

Claim tested: on real outdoor point features (ACFR's tree detections, 0 to ~10 per scan), both
matchers recover the relative pose of scans a few metres apart, MCS at least as often as triad.
There is no SLAM-corrected ground truth in this data set; over a few metres the dead reckoning
(speed and steering integrated with the ACFR vehicle model) drifts by centimetres, so it serves as
the reference relative pose here (its error over 5-10 m is part of what is measured).

For every ``--step``-th scan ``i`` with at least 3 trees, scan ``i + gap`` is matched against it;
a match is correct when its pose agrees with the dead-reckoning relative pose within the paper's
gate (0.4 m, 0.1 rad). Writes ``OUT/victoria_park.json`` and prints a table.

    .venv/bin/python experiments/victoria_park_trees.py [--gaps 2,5,10] [--step 10]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from mcsmatch.io.victoria_park import read_victoria_park
from mcsmatch.matching import get_matcher
from mcsmatch.pose import pose_error

ROOT = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "victoria_park"


def run(gaps: list[int], step: int, matchers: list[str]) -> list[dict]:
    vp = read_victoria_park(ROOT)
    trees = vp.tree_features
    scans = vp.scans
    rows = []
    for gap in gaps:
        starts = [i for i in range(0, len(scans) - gap, step)
                  if trees[i].n_points >= 3 and trees[i + gap].n_points >= 3]
        for name in matchers:
            m = get_matcher(name)
            correct = wrong = 0
            times, moved = [], []
            for i in starts:
                truth = scans[i + gap].odometry.relative_to(scans[i].odometry)
                moved.append(truth.distance)
                r = m.match(trees[i], trees[i + gap])
                times.append(r.match_ms)
                if not r:
                    continue
                d, a = pose_error(r.T_ref_query, truth)
                if d < 0.4 and a < 0.1:
                    correct += 1
                else:
                    wrong += 1
            n = len(starts)
            rows.append({"matcher": name, "gap_scans": gap, "pairs": n,
                         "median_distance_m": float(np.median(moved)),
                         "correct": correct / n, "wrong": wrong / n,
                         "median_ms": float(np.median(times)),
                         "mean_trees": float(np.mean([trees[i].n_points for i in starts]))})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--gaps", default="2,5,10",
                    help="comma list: scan i + GAP is matched against i")
    ap.add_argument("--step", type=int, default=10, help="every STEP-th scan i is a start")
    ap.add_argument("--matchers", default="triad,mcs", help="comma list of matchers")
    ap.add_argument("--out", default="results/experiments", help="folder of victoria_park.json")
    args = ap.parse_args()
    t0 = time.perf_counter()
    rows = run([int(g) for g in args.gaps.split(",")], args.step, args.matchers.split(","))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "victoria_park.json").write_text(json.dumps(rows, indent=2))
    print("| matcher | gap (scans) | pairs | median DR distance m | mean trees | correct | "
          "wrong | median ms |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['matcher']} | {r['gap_scans']} | {r['pairs']} | "
              f"{r['median_distance_m']:.2f} | {r['mean_trees']:.1f} | {r['correct']:.3f} | "
              f"{r['wrong']:.3f} | {r['median_ms']:.2f} |")
    print(f"({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
