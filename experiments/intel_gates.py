"""Which gate on the Intel log? Odometry, anchored, none, or the §6 mutual validation.

Claim to check (§6): gating by the raw-odometry prediction separates true from false matches;
the alternative that needs no encoders, several places recognised in one scan validating each
other, could replace it. On a real log the raw odometry drifts and jitters, so the gate also
rejects true matches. This runs both matchers on the Intel log under each gate: raw odometry
(with and without the 5 m odometry window), anchored on the last recognised place (with the
map's place poses from odometry, or from the corrected poses: ``anchored@surveyed``, a
SLAM-built map), no gate, and mutual validation. It reports precision, recall at 1 m and 2 m
(also with a 90 degree heading limit on "sees", since a 180 degree laser facing the other way
cannot see the place), the fraction of scans within 1 m of a place that recognise one
(scans R@1m), the threshold N reaching precision 0.99, and the run time. Writes
``OUT/table.md`` and ``OUT/rows.json``. Run::

    .venv/bin/python experiments/intel_gates.py --jobs 2
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from mcsmatch.evaluation import evaluate_run, extract_all, resolve_matchers
from mcsmatch.io import open_scans
from mcsmatch.recognition import TopologicalMap, choose_places

INTEL = (Path(__file__).resolve().parents[2] / "shared" / "datasets" / "carmen"
         / "intel-corrected.log.gz")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--log", default=str(INTEL), help="any scan source")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes")
    ap.add_argument("--spacing", type=float, default=4.0,
                    help="metres of path between places (choose_places)")
    ap.add_argument("--out", default="results/experiments/intel_gates", help="results folder")
    ap.add_argument("--configs",
                    default="odometry:5,odometry:0,anchored:5,anchored@surveyed:5,none:5,mutual:5",
                    help="gate:window pairs (window 0 = every place); gate@surveyed gives the "
                    "places the corrected poses (a surveyed map)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scans = open_scans(args.log).scans  # any scan source: a CARMEN log, a ROS bag ...
    rows = []
    with ProcessPoolExecutor(args.jobs) as ex:
        features = extract_all(scans, executor=ex)
        idx, scores = choose_places(scans, features, spacing=args.spacing, return_scores=True)
        maps = {
            "": TopologicalMap.from_run(scans, idx, features=features, scores=scores),
            "surveyed": TopologicalMap.from_run(scans, idx, features=features, scores=scores,
                                                pose_source="true_pose")}
        tmap = maps[""]
        for item in args.configs.split(","):
            label, win = item.split(":")
            gate, _, which = label.partition("@")
            window = float(win) or None
            t0 = time.perf_counter()
            evs = evaluate_run(scans, maps[which], resolve_matchers("all"), gate=gate,
                               window=window, features=features, executor=ex)
            secs = time.perf_counter() - t0
            for e in evs.values():
                s = e.summary()
                wide = dataclasses.replace(e, see_angle=math.pi / 2, _cache={})
                n99 = next((r["min_matches"] for r in s["precision_recall"]
                            if r["precision"] is not None and r["precision"] >= 0.99), None)
                rows.append({"matcher": e.matcher, "gate": label, "window": window,
                             "matches": s["matches_attempted"], "accepted": s["accepted"],
                             "precision": s["precision"], "recall_at_1m": s["recall_at_1m"],
                             "recall_at_2m": s["recall_at_2m"],
                             "scan_recall_at_1m": s["scan_recall_at_1m"],
                             "recall_at_1m_90deg": wide.recall(1.0),
                             "recall_at_2m_90deg": wide.recall(2.0),
                             "N_for_precision_0.99": n99, "median_ms": s["median_match_ms"],
                             "p95_ms": s["p95_match_ms"], "seconds": secs,
                             "places": len(tmap)})
                print(rows[-1], file=sys.stderr, flush=True)
    lines = ["| matcher | gate | window m | matches | accepted | precision | R@1m | R@2m | "
             "scans R@1m | R@1m (90°) | R@2m (90°) | N for P>=0.99 | median ms | p95 ms | run s |",
             "|" + "---|" * 15]
    for r in rows:
        def f(v):
            return "-" if v is None else f"{v:.3f}"

        lines.append(f"| {r['matcher']} | {r['gate']} | {r['window'] or 'all'} | {r['matches']} "
                     f"| {r['accepted']} | {f(r['precision'])} | {f(r['recall_at_1m'])} | "
                     f"{f(r['recall_at_2m'])} | {f(r['scan_recall_at_1m'])} | "
                     f"{f(r['recall_at_1m_90deg'])} | "
                     f"{f(r['recall_at_2m_90deg'])} | {r['N_for_precision_0.99'] or '-'} | "
                     f"{r['median_ms']:.2f} | {r['p95_ms']:.2f} | {r['seconds']:.1f} |")
    text = "\n".join(lines) + "\n"
    (out / "table.md").write_text(text, encoding="utf-8")
    (out / "rows.json").write_text(json.dumps(rows, indent=1), encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
