"""Replay tracking (``track_detections``) on cached per-scan detections (issue 11 item 5).

The per-scan search is the slow part (0.5-0.9 s a scan); tracking reuses its detections and
``explain`` records. ``--cache DIR`` keeps them per seed (pickle), so the tracking rules can be
read case by case: every detection tracking removes is printed with its per-scan judgement
(tp / fp / ignored / added), the rule and the contradicting view, and the tracked summary.

    python experiments/detect_tracking.py --seed 17 --every 5 --cache /tmp/detcache

The run is judged twice (stop 20): with the objects whose whole outline is inside the field
of view in view (the default, ``evaluate_detection(in_view="outline")``), and, under
``end_beams`` in the JSON, with those whose first and last beams miss them (stops 16-19).
"""

from __future__ import annotations

import argparse
import json
import math
import pickle
import time
from pathlib import Path


def per_scan(seed: int, every: int, cache: Path | None):
    from mcsmatch.detection import detect_objects
    from mcsmatch.objects import default_database
    from mcsmatch.simulator import object_world, simulate_run

    world = object_world(seed=seed)
    scans = simulate_run(seed=seed, world=world).scans[::every]
    f = None if cache is None else cache / f"seed{seed}_every{every}.pkl"
    timing = None
    if f is not None and f.exists():
        got = pickle.loads(f.read_bytes())
        dets, explains = got[:2]
        timing = got[2] if len(got) > 2 else None
    else:
        db = default_database()
        dets, explains = [], []
        w0, c0 = time.perf_counter(), time.process_time()
        for s in scans:
            ex: list = []
            dets.append(detect_objects(s, db, min_score=-math.inf, explain=ex))
            explains.append(ex)
        timing = ((time.perf_counter() - w0) / len(scans), (time.process_time() - c0)
                  / len(scans))
        if f is not None:
            f.parent.mkdir(parents=True, exist_ok=True)
            f.write_bytes(pickle.dumps((dets, explains, timing)))
    per_scan.timing = timing
    return world, scans, dets, explains


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, required=True, help="the simulator's seed (required)")
    p.add_argument("--every", type=int, default=5,
                   help="every K-th scan of the run is searched (default 5)")
    p.add_argument("--window", type=int, default=2,
                   help="tracking over the W searched scans either side (default 2)")
    p.add_argument("--cache", default=None,
                   help="folder of per-seed pickles of the per-scan detections, read when "
                   "present, written otherwise (default: none, always detect)")
    p.add_argument("--json", default=None,
                   help="write the summaries (per scan, tracked) here (default: none)")
    p.add_argument("--out", default=None,
                   help="also write what `mcsmatch detect --out DIR` writes (detect.json, "
                   "the precision-recall figure and a scan's detections; default: none)")
    args = p.parse_args(argv)

    from unittest import mock

    from mcsmatch import detection
    from mcsmatch.detection import evaluate_detection

    world, scans, dets, explains = per_scan(args.seed, args.every,
                                            Path(args.cache) if args.cache else None)

    def judged(in_view: str):
        it = iter(zip(dets, explains, strict=True))

        def replay(scan, database, params, *, min_score, explain):
            d, ex = next(it)
            explain.extend(ex)
            return d

        with mock.patch.object(detection, "detect_objects", replay):
            return evaluate_detection(scans, world, track_window=args.window, in_view=in_view)

    # the truth's "in view" both ways (stop 20): the object's whole outline inside the field
    # of view (the default), and neither end beam on it (stops 16-19)
    ev, old = judged("outline"), judged("end_beams")
    s, t = ev.summary(), ev.tracked.summary()
    so, to = old.summary(), old.tracked.summary()
    if args.out:
        from mcsmatch.cli.detect import jsonable, write_figures
        from mcsmatch.detection import DetectionParams
        from mcsmatch.objects import default_database

        folder = Path(args.out)
        folder.mkdir(parents=True, exist_ok=True)
        summary = {"log": f"sim:{args.seed}", **s, "curve": ev.curve(),
                   "tracked": {"window": args.window, **t, "curve": ev.tracked.curve()}}
        (folder / "detect.json").write_text(json.dumps(
            {"summary": summary, "detections": ev.detections, "truth": ev.truth,
             "tracked": {"detections": ev.tracked.detections, "truth": ev.tracked.truth,
                         "removed": ev.tracked.removed}}, indent=1, default=jsonable))
        write_figures(ev, scans, world, default_database(), DetectionParams(), folder)
    print(f"seed {args.seed}: per scan zero-FP recall {s['recall_at_zero_fp']:.3f} (max fp "
          f"{s['max_false_positive_score']}), tracked {t['recall_at_zero_fp']:.3f} (max fp "
          f"{t['max_false_positive_score']}); removed {t.get('removed')}")
    timing = per_scan.timing
    if timing is not None:
        print(f"  per-scan detection: {timing[0]:.2f} s wall, {timing[1]:.2f} s CPU a scan")
    print(f"  in view by the end beams (stops 16-19): per scan {so['recall_at_zero_fp']:.3f} "
          f"of {so['objects']}, tracked {to['recall_at_zero_fp']:.3f} (outline: "
          f"{s['objects']} objects)")
    if args.json:
        Path(args.json).write_text(json.dumps({
            "seed": args.seed, "every": args.every, "per_scan": s, "tracked": t,
            "end_beams": {"per_scan": so, "tracked": to},
            "removed": ev.tracked.removed, "timing": timing,
            "tracking_seconds": ev.tracked.seconds - ev.seconds}, indent=1))
    for r in ev.tracked.removed:
        print(f"  removed scan {r['scan']:3d} {r['model']:7s} score {r['score']:7.2f} "
              f"{r['outcome']:8s} rule {r['rule']} view {r['view']} pose "
              + " ".join(f"{v:.2f}" for v in r["pose"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
