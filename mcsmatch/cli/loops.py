"""``mcsmatch loops LOG``: loop closure over a whole log, judged by the FLIRT protocol.

Every scan is a query against the scans at least 10 m of travel before it (signature shortlist,
matcher, sensor-model score); with the log's corrected poses the precision-recall of the best
candidates is measured. ``--out`` writes the figures, the closures as g2o ``EDGE_SE2`` lines
and CSV, and the summary.
"""

from __future__ import annotations

import argparse
import json

from ._common import add_max_scans_argument, add_source_arguments
from .evaluate import add_accept_arguments, distinct_from_args


def register(sub) -> None:
    p = sub.add_parser(
        "loops", help="close loops over a whole log (every scan against the earlier run)",
        description="Loop closure over a whole log: every scan is a query against the scans at "
        "least --min-travel metres of travel before it (signature shortlist, matcher, "
        "sensor-model score). With true poses (a corrected CARMEN log, the simulator) it "
        "reports the FLIRT protocol: a loop exists within 3 m and 1 rad, the best candidate is "
        "correct within 0.5 m and 0.2 rad, precision and recall over the score threshold. "
        "LOG is any scan source (a CARMEN log, a ROS bag, 'sim[:SEED]').")
    p.add_argument("log")
    add_source_arguments(p)
    p.add_argument("--matcher", default="mcs",
                   help="registered matcher name, comma-separated names or 'all' (default: mcs)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object per matcher (one per line)")
    p.add_argument("--jobs", type=int, default=1,
                   help="worker processes of a local dask cluster (default 1: in process)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="use an existing dask scheduler, e.g. tcp://host:8786 (overrides --jobs)")
    p.add_argument("--out", metavar="DIR",
                   help="write figures, loops.g2o, loops.csv, candidates.csv, summary.json here "
                   "(one sub-folder per matcher when several)")
    p.add_argument("--shortlist", type=int, default=None,
                   help="signature neighbours matched per query (default 20)")
    p.add_argument("--shortlist-more", type=int, default=None, metavar="M",
                   help="second stage: queries whose best candidate scores below --more-below "
                   "also match the next M signature neighbours (default 0: off)")
    p.add_argument("--rerank", type=int, default=None, metavar="K",
                   help="order the K nearest signatures by the query's descriptor votes and "
                   "match the first --shortlist of them (default 0: off)")
    p.add_argument("--chance-test", choices=("on", "off"), default=None,
                   help="the matcher's chance test (max_nfa 1): 'on' refuses matches whose "
                   "verified features could be chance at the scans' feature density before "
                   "they are scored; 'off' lets the sensor-model score, the path test and the "
                   "votes judge every match (default: on)")
    p.add_argument("--more-below", type=float, default=None,
                   help="best score below which the second stage runs (default 0.5)")
    p.add_argument("--min-travel", type=float, default=None,
                   help="leave out scans less than this much travel before the query (m, "
                   "default 10)")
    p.add_argument("--min-score", type=float, default=None,
                   help="report closures at or above this confidence when the log has no "
                   "ground truth (default 1.19)")
    p.add_argument("--path", type=float, default=None, metavar="METRES",
                   help="metres of the query's recent path (odometry) whose readings must also "
                   "fit the database around a candidate (default 8; 0: the scan alone)")
    p.add_argument("--pool", type=float, default=None, metavar="METRES",
                   help="metres of the recent path whose queries' confident answers, composed "
                   "with the odometry, are also candidates (default 8; 0: off)")
    p.add_argument("--sequence", type=float, default=None, metavar="METRES",
                   help="metres of travel either side of a query whose queries vote on its "
                   "answer; the threshold applies to the score discounted by the votes against "
                   "(default 8; 0: the score alone)")
    p.add_argument("--heading-check", type=float, default=None, metavar="RAD",
                   help="drop a candidate whose heading differs by more than RAD from the "
                   "heading the odometry gives between its scan and the query (a twin corridor "
                   "turned by pi); scans without odometry are not tested (default 1.0; 0: off)")
    p.add_argument("--answer", choices=("score", "confidence"), default=None,
                   help="the query's answer: the candidate with the highest confidence (every "
                   "candidate voted on; default), or its best-scoring candidate")
    p.add_argument("--votes", choices=("query", "origin"), default=None,
                   help="count the neighbours' votes per origin of evidence (copies of one "
                   "lent answer are one vote; default) or per neighbouring query")
    p.add_argument("--pool-direction", choices=("earlier", "both"), default=None,
                   help="queries that lend their answers: those of --pool metres before and "
                   "after the query (default 'both'), or the earlier ones only (causal)")
    add_accept_arguments(p, "", default="each")
    add_max_scans_argument(p)
    p.add_argument("--progress", action="store_true",
                   help="show a progress line per pass on stderr even when it is not a terminal "
                   "or with --json (default: on a terminal without --json)")
    p.add_argument("--every", type=int, default=1,
                   help="use every Nth scan (keyframes; default 1: all)")
    p.set_defaults(run=run)


def _params(args: argparse.Namespace):
    from ..loops import LoopParams

    kw = {}
    if args.shortlist is not None:
        kw["shortlist"] = args.shortlist
    if args.shortlist_more is not None:
        kw["shortlist_more"] = args.shortlist_more
    if args.more_below is not None:
        kw["more_below"] = args.more_below
    if args.rerank is not None:
        kw["rerank"] = args.rerank
    if args.chance_test is not None:
        kw["chance_test"] = args.chance_test == "on"
    if args.min_travel is not None:
        kw["min_travel"] = args.min_travel
    if args.min_score is not None:
        kw["min_score"] = args.min_score
    if args.path is not None:
        kw["path"] = args.path
    if args.pool is not None:
        kw["pool"] = args.pool
    if args.sequence is not None:
        kw["sequence"] = args.sequence
    if args.heading_check is not None:
        kw["heading_check"] = args.heading_check
    if args.answer is not None:
        kw["answer"] = args.answer
    if args.votes is not None:
        kw["votes"] = args.votes
    if args.pool_direction is not None:
        kw["pool_direction"] = args.pool_direction
    distinct = distinct_from_args(args, False)
    if distinct is None:
        kw["accept"] = "each"
    else:
        kw.update(accept="distinct", min_margin=distinct.min_margin,
                  min_support=distinct.min_support)
    return LoopParams(**kw)


def run(args: argparse.Namespace) -> int:
    import os

    from ..errors import MCSMatchError
    from ..loops import find_loops
    from ..parallel import Runner
    from ._common import load_scans_from_args, matcher_names

    names = matcher_names(args.matcher)
    params = _params(args)
    if args.jobs < 1:
        raise MCSMatchError(f"--jobs must be at least 1, got {args.jobs}")
    if args.every < 1:
        raise MCSMatchError(f"--every must be at least 1, got {args.every}")
    scans = load_scans_from_args(args)
    scans = scans[::args.every]
    if len(scans) < 2:
        raise MCSMatchError(f"{args.log}: loop closure needs at least 2 scans, got {len(scans)}")
    log_name = os.path.basename(args.log)
    with Runner(args.jobs, args.scheduler) as runner:
        for name in names:
            progress = None
            if args.progress or not args.json:   # on a terminal, or forced
                progress = _StageProgress(f"loops {log_name} {name}", force=args.progress)
            result = find_loops(scans, matcher=name, params=params, runner=runner, log=log_name,
                                progress=progress)
            if args.out:
                out = args.out if len(names) == 1 else os.path.join(args.out, name)
                import matplotlib

                matplotlib.use("Agg")
                result.write(out)
            summary = result.summary()
            if args.json:
                print(json.dumps(summary), flush=True)
                continue
            _print(summary, result, out if args.out else None)
    return 0


def _print(s: dict, result, out: str | None) -> None:
    if not s["queries"]:
        print(f"{s['matcher']} on {s['log']}: 0 queries: no scan has {s['min_travel_m']:g} m of "
              "travel before it (a longer log, or a smaller --min-travel)")
        return
    print(f"{s['matcher']} on {s['log']}: {s['queries']} queries, shortlist {s['shortlist']}, "
          f"{s['wall_s']:.1f} s wall, median {s['median_query_ms']:.1f} ms per query "
          f"(p95 {s['p95_query_ms']:.1f})"
          + (f"; {s['heading_rejected']} candidates dropped: the odometry's heading "
             "contradicts them" if s["heading_rejected"] else "")
          + (f"; {s['path_rejected']} candidates dropped: the last {s['path_m']:g} m of path "
             "did not fit" if s["path_rejected"] else "")
          + (f"; {s['pooled_answers']} answers lent by the queries of the "
             + ("last" if s["pool_direction"] == "earlier" else "surrounding")
             + f" {s['pool_m']:g} m" if s["pooled_answers"] else ""))
    if s["loops_existing"] is None:
        print(f"  no ground truth: {s['reported']} closures reported at "
              f"{_what(s)} >= {result.params.min_score:g}")
    elif not s["loops_existing"]:
        print("  loops existing: 0 (no query has an earlier scan within "
              f"{result.params.loop_distance:g} m and {result.params.loop_angle:g} rad): recall "
              "is undefined")
    else:
        t = s["threshold_at_precision_0.99"]
        print(f"  loops existing: {s['loops_existing']}; recall at precision 0.99: "
              f"{s['recall_at_precision_0.99']:.3f}"
              + ("" if t is None else f" ({_what(s)} >= {t:.3f})")
              + f", at precision 1: {s['recall_at_precision_1']:.3f}, "
              f"at 0.95: {s['recall_at_precision_0.95']:.3f}; best candidate correct at any "
              f"score: {s['recall_any_threshold']:.3f}")
    if out:
        print(f"  written to {out}")


class _StageProgress:
    """``find_loops``'s ``progress(stage, done, total)`` as one progress line per pass on stderr
    (:class:`~mcsmatch.cli._common.Progress`: only on a terminal unless forced)."""

    def __init__(self, label: str, *, force: bool) -> None:
        self.label, self.force = label, force
        self._bars: dict = {}

    def __call__(self, stage: str, done: int, total: int) -> None:
        import sys

        from ._common import Progress

        bar = self._bars.get(stage)
        if bar is None:
            bar = self._bars[stage] = Progress(f"{self.label}: {stage}", stream=sys.stderr,
                                               force=self.force)
        bar(done, total)


def _what(s: dict) -> str:
    """What the threshold applies to: the score, or the score discounted by the votes."""
    return "confidence" if s.get("sequence_m") else "score"
