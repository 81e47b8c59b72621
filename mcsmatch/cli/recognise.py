"""``mcsmatch recognise LOG --map MAP``: recognise the places of a saved map in any run.

A new run (any log, or ``sim[:SEED]``) is matched scan by scan against a map saved earlier
(``mcsmatch evaluate --save-map``, or the library's :meth:`TopologicalMap.save`). No odometry is
needed: the scans of another run share no odometry frame with the map, so by default a place is
recognised by the sensor-model score of the matched pose (:mod:`mcsmatch.scoring`, at least
``--min-score``, default :data:`mcsmatch.recognition.DEFAULT_MIN_SCORE`) with at least ``N``
features matched, and it must be distinctive (``--accept distinct``, the default;
:mod:`mcsmatch.recognition.acceptance`): the best place of the scan beats every place implying a
pose elsewhere in the map by ``--min-margin``. As in ``evaluate --gate none`` (stop 20), every
matched pose is refined by ICP and kept when it scores better (``--refine all``), and a match
the matcher's chance test refused is taken when it scores at least 1.2 (``--rescue``); as
there since stop 21, a recognised pose must be a peak of the score (``--peak``), since
stop 22 no single view of its place may contradict it (``--view-check``). ``--hypotheses K``
(default 1, as ``evaluate``) scores K hypotheses of each pair (MCS: K cliques) and keeps the
best. For every scan the best-scoring accepted place is reported.

``--learn-views on`` (off by default) lets the places learn views from this run
(:mod:`mcsmatch.recognition.learning`): a very confident recognition becomes a view of its place
for the scans at least 5 m of this run's path later. The path is measured with the run's
odometry (else its true poses), so this option uses the run's odometry; with it the scans are
recognised one after another in run order (``--jobs`` then only extracts the features).

When both the run and the map carry ground-truth poses, every recognition is also judged (0.4 m,
0.1 rad) and the precision printed: the two must be in one frame (the map's own run, or two logs
corrected together). Nothing can check that; when nearly every judged recognition disagrees, a
warning asks, and ``--truth none`` reads the run without its truth (nothing judged).

With ``--json`` one JSON object is printed: the summary keys (``scans``, ``recognised``,
``precision`` ...) and ``recognitions``, one entry per recognised scan.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

from ._common import add_max_scans_argument, add_source_arguments
from .evaluate import (
    add_accept_arguments,
    add_alternatives_argument,
    add_hypotheses_argument,
    add_peak_argument,
    add_refine_arguments,
    add_turned_argument,
    add_view_check_argument,
    distinct_from_args,
    hypotheses_from_args,
    peak_from_args,
    refine_from_args,
    view_check_from_args,
    with_hypotheses,
)


def register(sub) -> None:
    p = sub.add_parser(
        "recognise", help="recognise the places of a saved map in a run (no odometry needed)",
        description="Match every scan of LOG (a CARMEN log or 'sim[:SEED]') against the places "
        "of a saved map and report, per scan, the best place recognised by the sensor-model "
        "score. With --json: one JSON object.")
    p.add_argument("log")
    add_source_arguments(p)
    p.add_argument("--map", required=True, metavar="MAP",
                   help="a saved map (.json or .json.gz, e.g. from evaluate --save-map)")
    p.add_argument("--matcher", default="mcs", help="registered matcher name (default: mcs)")
    p.add_argument("--min-score", type=float, default=None, metavar="S",
                   help="sensor-model score needed, nats per beam in view (default: the "
                   "library's DEFAULT_MIN_SCORE)")
    p.add_argument("--min-matches", type=int, default=3,
                   help="N: matched features needed (default 3)")
    p.add_argument("--gate", choices=("none", "mutual"), default="none",
                   help="extra check beyond the score: 'mutual' needs another place of the same "
                   "scan to agree (default none)")
    add_accept_arguments(p, "")
    add_turned_argument(p)
    add_refine_arguments(p, " as evaluate --gate none")
    add_peak_argument(p, " as evaluate --gate none")
    add_view_check_argument(p, " as evaluate --gate none")
    add_hypotheses_argument(p)
    add_alternatives_argument(p)
    p.add_argument("--learn-views", choices=("on", "off"), default="off",
                   help="places learn views from this run: a very confident recognition becomes "
                   "a view of its place for scans 5 m of path later (measured by the run's "
                   "odometry; mcsmatch.recognition.learning; default off)")
    add_max_scans_argument(p)
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--progress", action="store_true",
                   help="show progress on stderr even when it is not a terminal")
    p.set_defaults(run=run)


def _chunk(task: dict) -> list[list[dict]]:
    """Worker: the accepted candidates of every scan of a chunk, best first, as plain dicts."""
    from ..evaluation.records import label_match
    from ..recognition import Recogniser

    rec = Recogniser(task["tmap"], task["matcher"], gate=task["gate"],
                     min_score=task["min_score"], distinct=task.get("distinct"),
                     learn=task.get("learn"), refine=task.get("refine", False),
                     rescue=task.get("rescue"), peak=task.get("peak"),
                     view_check=task.get("view_check"),
                     score_hypotheses=task.get("hypotheses", 1) > 1)
    lengths = task.get("lengths") or [None] * len(task["scans"])
    out = []
    for scan, f, length in zip(task["scans"], task["features"], lengths):
        rows = []
        if length is None:
            ranked = rec.query(scan, features=f)
        else:  # learning: the scan's path length says which learned views it may use
            ranked = rec.rank(rec.recognise(f, scan=scan, length=length))
        for c in ranked:
            if not c.accepted:
                continue
            T = c.T_place_query
            lab = label_match(T, c.place.true_pose, scan.true_pose)
            rows.append({"scan": scan.index, "place": c.place.id, "x": T.x, "y": T.y,
                         "theta": T.theta, "score": c.score, "n_matched": c.n_matched,
                         "overlap": c.match.alignment.overlap if c.match.alignment else None,
                         "learned": bool(c.match.learned),
                         "label": "unknown" if lab is None else ("true" if lab else "false")})
        out.append(rows)
    return out


def run(args: argparse.Namespace) -> int:
    from ..errors import MCSMatchError
    from ..evaluation.run import extract_all, run_tasks
    from ..matching import get_matcher
    from ..recognition import DEFAULT_MIN_SCORE, TopologicalMap
    from ._common import Progress, executor_for, load_scans_from_args

    if args.jobs < 1:
        raise MCSMatchError("--jobs must be at least 1")
    min_score = DEFAULT_MIN_SCORE if args.min_score is None else args.min_score
    if not math.isfinite(min_score):
        raise MCSMatchError(f"--min-score must be a finite number, got {args.min_score}")
    distinct = distinct_from_args(args, True)
    refine, rescue = refine_from_args(args, True)
    peak = peak_from_args(args, True, min_score)
    view_check = view_check_from_args(args, True, min_score)
    hypotheses = hypotheses_from_args(args)
    t0 = time.perf_counter()
    tmap = TopologicalMap.load(args.map)
    if len(tmap) == 0:
        raise MCSMatchError(f"{args.map}: the map has no places, so nothing can be recognised")
    if not any(p.rays for p in tmap.places):
        raise MCSMatchError(f"{args.map}: the map keeps no scans of its places, so no "
                            "sensor-model score can be computed (save it with its scans)")
    try:
        matcher = get_matcher(args.matcher, min_matches=args.min_matches)
        matcher = with_hypotheses({args.matcher: matcher}, hypotheses,
                                  min_matches=args.min_matches)[args.matcher]
    except (ValueError, TypeError) as exc:
        raise MCSMatchError(str(exc)) from None
    scans = load_scans_from_args(args)
    # positions in this run (a scan's own index may come from another numbering)
    scans = [s if s.index == k else _reindexed(s, k) for k, s in enumerate(scans)]
    progress = Progress("recognise", stream=sys.stderr, force=args.progress)
    size = 32
    learn = None
    if args.learn_views == "on":
        from ..recognition import LearnParams
        from ..recognition.selection import path_lengths

        if distinct is None:
            raise MCSMatchError("--learn-views on needs --accept distinct: only a recognition "
                                "with a margin over its rivals may teach")
        learn = LearnParams()
        size = len(scans)  # one task, in run order: each scan may teach the later ones
        lengths = [float(v) for v in path_lengths(scans)]
    with executor_for(args.jobs) as executor:
        features = extract_all(scans, executor=executor)
        chunks = [range(i, min(len(scans), i + size)) for i in range(0, len(scans), size)]
        tasks = [{"tmap": tmap, "matcher": matcher, "gate": args.gate, "min_score": min_score,
                  "distinct": distinct, "learn": learn, "refine": refine, "rescue": rescue,
                  "peak": peak, "view_check": view_check, "hypotheses": hypotheses,
                  "lengths": None if learn is None else [lengths[i] for i in r],
                  "scans": [scans[i] for i in r], "features": [features[i] for i in r]}
                 for r in chunks]
        done = [0]

        def on_done(k: int) -> None:
            done[0] += len(chunks[k])
            progress(done[0], len(scans))

        parts = run_tasks(_chunk, tasks, executor, on_done)
    per_scan = [rows for part in parts for rows in part]
    best = [rows[0] for rows in per_scan if rows]
    judged = [r for r in best if r["label"] in ("true", "false")]
    n_true = sum(r["label"] == "true" for r in judged)
    wall = time.perf_counter() - t0
    summary = {"log": args.log, "map": args.map, "matcher": args.matcher, "scans": len(scans),
               "places": len(tmap), "gate": args.gate, "min_score": min_score,
               "min_matches": args.min_matches,
               "accept": "each" if distinct is None else "distinct",
               "min_margin": None if distinct is None else distinct.min_margin,
               "min_support": None if distinct is None else distinct.min_support,
               "turned_rival": None if distinct is None else distinct.turned,
               "refine": refine if isinstance(refine, str) else bool(refine), "rescue": rescue,
               "peak": peak, "view_check": view_check, "hypotheses": hypotheses,
               "alternative_rivals": None if distinct is None else distinct.alternatives,
               "learn_views": learn is not None,
               "views_learned": sum(bool(r.get("learned")) for rows in per_scan for r in rows),
               "recognised": len(best),
               "recognised_fraction": len(best) / len(scans),
               "judged": len(judged), "true": n_true, "false": len(judged) - n_true,
               "precision": (n_true / len(judged)) if judged else None,
               "wall_seconds": wall}
    if len(judged) >= 10 and n_true <= 0.1 * len(judged):
        # no frame check is possible: the run's truth and the map's share no scan
        print(f"mcsmatch recognise: warning: {len(judged) - n_true} of {len(judged)} "
              "recognitions disagree with the ground truth: is the run's truth in another frame "
              "than the map's (two separately corrected logs)? --truth none reads the run "
              "without it, and nothing is judged", file=sys.stderr, flush=True)
    if args.json:
        print(json.dumps({**summary, "recognitions": best}, allow_nan=False,
                         default=lambda v: None))
        return 0
    for r in best:
        judged_as = "" if r["label"] == "unknown" else f"  [{r['label']}]"
        print(f"scan {r['scan']}: place {r['place']}, score {r['score']:.3f}, "
              f"{r['n_matched']} features, pose x={r['x']:+.2f} y={r['y']:+.2f} "
              f"theta={r['theta']:+.3f}{judged_as}")
    prec = "-" if summary["precision"] is None else f"{summary['precision']:.3f}"
    print(f"{args.log}: {len(scans)} scans against {len(tmap)} places of {args.map}: "
          f"{len(best)} recognised (score >= {min_score:g}, N >= {args.min_matches}); "
          f"judged {len(judged)}, precision {prec}; {wall:.1f} s")
    return 0


def _reindexed(scan, k: int):
    import dataclasses

    return dataclasses.replace(scan, index=k)
