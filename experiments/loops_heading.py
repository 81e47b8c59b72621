"""How far the odometry's heading drifts across a log's loops, and what the heading test keeps.

The loop closure's heading test (``LoopParams.heading_check``, ``mcsmatch loops
--heading-check RAD``) drops a candidate whose heading differs from the odometry's heading
between its scan and the query by more than a tolerance. This script measures what that
rests on and what it does, on one log with corrected poses:

1. **the odometry's heading error across loops**: for every loop query (a database scan within
   3 m and 1 rad, the FLIRT protocol) and its nearest true scan, the difference between the
   odometry's relative heading and the corrected poses' one (rad), with the travel between
   the two scans (m);
2. **a run with the test off** (``find_loops`` with ``heading_check=0``, the other defaults),
   and for each tolerance given, an **offline replay**: the candidates the tolerance drops are
   removed, the sequence votes re-counted (``sequence_support``), the answers judged again.
   The propagation and the lending are not re-run (they would see the filtered answers in a
   full run), so the replay approximates ``mcsmatch loops LOG --heading-check TOL``; it tells
   how many correct and wrong best answers a tolerance drops.

Usage (from the repository, the data in ``../shared``)::

    python experiments/loops_heading.py ../shared/datasets/carmen/aces-corrected.log.gz \\
        --jobs 2 --tolerances 0.5,1.0,1.5708

Prints one block per log; a run of the test-off loops costs what ``mcsmatch loops`` does
(about a minute on ACES with 2 workers).
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np


def odometry_heading_errors(scans, result) -> np.ndarray:
    """Rows ``(query, nearest true scan, |heading error| rad, travel m)`` for every loop query.

    The nearest true scan is the database scan (at least ``min_travel`` before the query)
    nearest the query among those facing within ``loop_angle`` (the corrected poses); the error
    is ``wrap_angle((odo_r^-1 odo_q).theta - (true_r^-1 true_q).theta)``. Queries or scans without
    odometry are left out.
    """
    from mcsmatch.geometry import wrap_angle
    from mcsmatch.loops import _database_mask

    params, travel = result.params, result.travel
    xy = np.array([[s.true_pose.x, s.true_pose.y] for s in scans])
    th = np.array([s.true_pose.theta for s in scans])
    rows = []
    for q in np.flatnonzero(result.exists).tolist():
        allowed = np.flatnonzero(_database_mask(travel, q, params.min_travel))
        d = np.hypot(*(xy[allowed] - xy[q]).T)
        facing = np.abs(wrap_angle(th[allowed] - th[q])) <= params.loop_angle
        d[~facing] = np.inf
        r = int(allowed[int(np.argmin(d))])
        oq, orf = scans[q].odometry, scans[r].odometry
        if oq is None or orf is None:
            continue
        true_turn = (scans[r].true_pose.inv() @ scans[q].true_pose).theta
        e = wrap_angle((orf.inv() @ oq).theta - true_turn)
        rows.append((q, r, abs(e), travel[q] - travel[r]))
    return np.array(rows).reshape(-1, 4)


def replay(result, scans, tolerance: float):
    """The result with the candidates ``heading_gate(tolerance)`` drops removed, the votes
    re-counted and the answers judged again (the lending and the propagation not re-run)."""
    from mcsmatch.loops import LoopResult, heading_gate, sequence_support

    odometry = [s.odometry for s in scans]
    params = replace(result.params, heading_check=tolerance)
    outs = [replace(o, candidates=tuple(heading_gate(o.candidates, odometry, o.query,
                                                     tolerance)[0]), chosen=-1)
            for o in result.outcomes]
    outs = sequence_support(outs, odometry, result.travel, params)
    correct = np.zeros(len(outs), dtype=bool)
    for o in outs:
        b = o.best
        if b is not None:
            err = (scans[b.ref].true_pose.inv() @ scans[o.query].true_pose).inv() @ b.T_ref_query
            correct[o.query] = (err.distance <= params.correct_distance
                                and abs(err.theta) <= params.correct_angle)
    return LoopResult(matcher=result.matcher, log=result.log, outcomes=outs, params=params,
                      exists=result.exists, nearest=result.nearest, correct=correct,
                      travel=result.travel)


def dropped_answers(result, scans, tolerance: float) -> tuple[int, int]:
    """How many correct and wrong best answers (test off) the tolerance drops."""
    from mcsmatch.loops import heading_gate

    odometry = [s.odometry for s in scans]
    good = bad = 0
    for o in result.outcomes:
        b = o.best
        if b is not None and not heading_gate([b], odometry, o.query, tolerance)[0]:
            if result.correct[o.query]:
                good += 1
            else:
                bad += 1
    return good, bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("log", help="a log with corrected poses (a CARMEN -corrected.log.gz)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--matcher", default="mcs")
    ap.add_argument("--tolerances", default="0.5,1.0,1.5708",
                    help="comma-separated tolerances (rad) to replay")
    args = ap.parse_args(argv)

    import os

    import mcsmatch
    from mcsmatch.cli._common import load_scans
    from mcsmatch.loops import LoopParams, find_loops

    scans = load_scans(args.log)
    name = os.path.basename(args.log)
    if any(s.true_pose is None for s in scans):   # before the minute-long run, not after it
        raise SystemExit(f"{name}: no corrected poses, nothing to measure")
    with mcsmatch.deadline_clock("cpu"):     # as the mcsmatch commands run
        off = find_loops(scans, matcher=args.matcher, params=LoopParams(heading_check=0.0),
                         jobs=args.jobs, log=name)
    e = odometry_heading_errors(scans, off)
    print(f"{name}: {len(scans)} scans, {int(off.exists.sum())} loop queries, "
          f"{e.shape[0]} with odometry on the query and its nearest true scan")
    if e.shape[0]:
        print(f"  odometry heading error across loops: median {np.median(e[:, 2]):.3f}, "
              f"p95 {np.percentile(e[:, 2], 95):.3f}, max {e[:, 2].max():.3f} rad "
              f"(travel between the scans {e[:, 3].min():.0f}-{e[:, 3].max():.0f} m)")
    s = off.summary()
    print(f"  test off (full run): recall at precision 0.99 {s['recall_at_precision_0.99']:.3f}, "
          f"best correct at any threshold {s['recall_any_threshold']:.3f}")
    for tol in (float(t) for t in args.tolerances.split(",")):
        good, bad = dropped_answers(off, scans, tol)
        t = replay(off, scans, tol).summary()
        print(f"  tolerance {tol:.3f} rad: drops {good} correct and {bad} wrong best answers; "
              f"replayed recall at precision 0.99 {t['recall_at_precision_0.99']:.3f}, "
              f"at precision 1 {t['recall_at_precision_1']:.3f}, "
              f"any threshold {t['recall_any_threshold']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
