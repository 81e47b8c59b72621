"""``mcsmatch match LOG I J``: match scan J of a log against scan I and print the result."""

from __future__ import annotations

import argparse
import json

from ._common import add_source_arguments


def register(sub) -> None:
    p = sub.add_parser("match", help="match scan J of a log against scan I",
                       description="Match scan J against scan I (the reference). LOG is a CARMEN "
                       "log (plain or gzip) or 'sim[:SEED]' for the simulated corridor.")
    p.add_argument("log")
    add_source_arguments(p)
    p.add_argument("i", type=int, help="index of the reference scan")
    p.add_argument("j", type=int, help="index of the query scan")
    p.add_argument("--matcher", default="triad",
                   help="one registered matcher: triad (default, the paper's), mcs or single")
    p.add_argument("--min-matches", type=int, default=3, help="N: features needed (default 3)")
    p.add_argument("--gate", nargs="?", const="odometry", default="none",
                   choices=("none", "odometry"),
                   help="'odometry': apply the odometry gate with the log's odometry as the "
                   "prediction (a bare --gate means this); 'none' (default): the scans alone, "
                   "as the other commands spell it")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="PNG", help="draw the match into this PNG file")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from ..errors import MCSMatchError
    from ..extraction import extract_features
    from ..matching import get_matcher
    from ..pose import pose_error
    from ._common import load_scans_from_args, pick

    scans = load_scans_from_args(args)
    ref_scan, query_scan = pick(scans, args.i, "I"), pick(scans, args.j, "J")
    ref, query = extract_features(ref_scan), extract_features(query_scan)
    matcher = get_matcher(args.matcher, min_matches=args.min_matches)
    predicted = None
    if args.gate == "odometry":
        missing = [w for w, sc in (("I", ref_scan), ("J", query_scan)) if sc.odometry is None]
        if missing:  # no prediction, so no gate: an error, not a match silently ungated
            raise MCSMatchError(f"--gate needs odometry on both scans; "
                                f"{'scans' if len(missing) > 1 else 'scan'} "
                                f"{' and '.join(missing)} of {args.log} "
                                f"{'have' if len(missing) > 1 else 'has'} none (drop --gate "
                                "to match on the scans alone)")
        predicted = query_scan.odometry.relative_to(ref_scan.odometry)
    result = matcher.match(ref, query, predicted=predicted, ref_scan=ref_scan,
                           query_scan=query_scan)  # raw scans: the sensor-model score
    out = result.to_dict()
    out.update(log=args.log, i=args.i, j=args.j, ref_features=ref.n_features,
               query_features=query.n_features)
    if ref_scan.true_pose is not None and query_scan.true_pose is not None:
        truth = query_scan.true_pose.relative_to(ref_scan.true_pose)
        out["true"] = {"x": truth.x, "y": truth.y, "theta": truth.theta}
        if result.T_ref_query is not None:
            d, a = pose_error(result.T_ref_query, truth)
            out["error"] = {"distance": d, "angle": a}
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from ..plotting import plot_match

        fig, ax = plt.subplots(figsize=(8, 7))
        plot_match(ax, ref, query, result, ref_scan=ref_scan, query_scan=query_scan)
        fig.savefig(args.plot, dpi=120, bbox_inches="tight")
        plt.close(fig)
    if args.json:
        out.pop("correspondences")
        out["correspondences"] = result.correspondences.tolist()
        print(json.dumps(out))
        return 0
    verdict = "ACCEPTED" if result else "rejected"
    print(f"{args.matcher}: scan {args.j} against scan {args.i}: {verdict} ({result.reason})")
    print(f"  features: ref {ref.n_features} ({ref}), query {query.n_features} ({query})")
    print(f"  matched features: {result.n_matched}, optimal search: {result.optimal}, "
          f"time {result.match_ms:.2f} ms")
    if result.T_ref_query is not None:
        T = result.T_ref_query
        print(f"  pose of J in I: x={T.x:+.3f} m  y={T.y:+.3f} m  theta={T.theta:+.4f} rad")
    if result.score is not None:
        sc = result.score
        print(f"  sensor-model score: {sc.score:.3f} (overlap {sc.overlap:.2f}, {sc.hits} hits, "
              f"{sc.conflicts} conflicts)")
    if "true" in out:
        t = out["true"]
        print(f"  true pose:      x={t['x']:+.3f} m  y={t['y']:+.3f} m  "
              f"theta={t['theta']:+.4f} rad")
        if "error" in out:
            print(f"  error: {out['error']['distance']:.3f} m, {out['error']['angle']:.4f} rad")
    return 0
