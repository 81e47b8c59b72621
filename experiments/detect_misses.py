"""The per-scan misses of a simulated run, each with the verdict that dropped it (issue 11 item 5).

Replays the cached per-scan detections and ``explain`` records of
``experiments/detect_tracking.py --cache DIR`` (the same pickles), judges them by the truth
(``evaluate_detection``, objects in view by their outline, at least 10 beams), and prints every
object in view not found at the per-scan zero-false-positive threshold: its scan, model,
range and beams, the verdict of the best-scoring explain record of its model within 0.3 m of
its true pose ("never proposed" when there is none), that record's score, and the other models'
records there (a rival within the margin names them). A count per (model, verdict) ends it.

    python experiments/detect_misses.py --seed 5 --every 5 --cache DIR

Stop 22: the pillar-bin ties of seed 5 (docs/objects.md, "Measured (stop 22)").
"""

from __future__ import annotations

import argparse
import collections
import math
import pickle
from pathlib import Path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, required=True, help="the simulator's seed (required)")
    p.add_argument("--every", type=int, default=5,
                   help="every K-th scan of the run was searched (default 5)")
    p.add_argument("--cache", required=True,
                   help="folder of detect_tracking.py's per-seed pickles (required)")
    p.add_argument("--near", type=float, default=0.3,
                   help="explain records within this (m) of the true pose are read (default 0.3)")
    args = p.parse_args(argv)

    from unittest import mock

    from mcsmatch import detection
    from mcsmatch.detection import evaluate_detection
    from mcsmatch.simulator import object_world, simulate_run, visible_objects

    f = Path(args.cache) / f"seed{args.seed}_every{args.every}.pkl"
    if not f.exists():
        raise SystemExit(f"{f}: no cached detections (run experiments/detect_tracking.py "
                         f"--seed {args.seed} --every {args.every} --cache {args.cache} first)")
    dets, explains = pickle.loads(f.read_bytes())[:2]
    world = object_world(seed=args.seed)
    scans = simulate_run(seed=args.seed, world=world).scans[::args.every]
    it = iter(zip(dets, explains, strict=True))

    def replay(scan, database, params, *, min_score, explain):
        d, ex = next(it)
        if explain is not None:
            explain.extend(ex)
        return d

    with mock.patch.object(detection, "detect_objects", replay):
        ev = evaluate_detection(scans, world)
    s = ev.summary()
    thr = s["threshold_at_zero_fp"]
    thr = -math.inf if thr is None else thr
    print(f"seed {args.seed}: recall at zero false positives {s['recall_at_zero_fp']:.3f} "
          f"(threshold {thr:.2f}) of {s['objects']} objects in view")
    counts: collections.Counter = collections.Counter()
    for r in ev.truth:
        if r["score"] is not None and r["score"] >= thr:
            continue
        k = r["scan"]
        scan = scans[k]
        truth = {t["index"]: t for t in visible_objects(world, scan.true_pose,
                                                         time=scan.timestamp)}
        at = truth[r["object"]]["pose"]
        near = [e for e in explains[k]
                if math.hypot(e["pose"].x - at.x, e["pose"].y - at.y) < args.near]
        best = max((e for e in near if e["model"] == r["model"]),
                   key=lambda e: e["evidence"].score, default=None)
        verdict = "never proposed" if best is None else best["verdict"]
        kind = "under the threshold" if r["score"] is not None else verdict.split(":")[0]
        counts[(r["model"], kind)] += 1
        others = "; ".join(f"{e['model']} {e['evidence'].score:.1f}" for e in near
                           if e["model"] != r["model"])
        score = "-" if best is None else f"{best['evidence'].score:.2f}"
        print(f"  scan {k:3d} {r['model']:6s} {r['distance']:.2f} m, {r['beams']:2d} beams: "
              f"{verdict} (score {score}); others there: {others or '-'}")
    for (model, kind), n in sorted(counts.items()):
        print(f"{n:3d} {model:6s} {kind}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
