"""``mcsmatch demo``: the paper's experiment (§6) on the simulated corridor, both matchers.

A simulated run through the corridor (two laps), six distinctive places picked evenly along the
first lap (the paper's Figure 5: "six distinctive places chosen at arbitrary locations"), every
scan matched against every place with each matcher and accepted with the odometry gate (0.4 m,
0.1 rad), judged by the simulator's ground truth. Writes Figure 10, 11 and 12 style histograms,
the precision-recall and recall-versus-distance curves, the map, the CSV of every match and the
JSON summary into the output folder.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from ..recognition.gates import GATES


def register(sub) -> None:
    p = sub.add_parser("demo", help="the paper's experiment on the simulated corridor",
                       description=__doc__.split("\n\n", 1)[1])
    p.add_argument("--out", default="results/demo", help="results folder (default results/demo)")
    p.add_argument("--seed", type=int, default=0, help="simulator seed (default 0)")
    p.add_argument("--places", type=int, default=6, help="number of places (default 6)")
    p.add_argument("--matcher", default="all",
                   help="matcher name, comma-separated names, or 'all' (default)")
    p.add_argument("--scans", type=int, default=None,
                   help="number of scans to simulate (default: two laps)")
    p.add_argument("--gate", default="odometry",
                   choices=GATES,
                   help="acceptance gate (default: odometry, as in the paper; see "
                   "mcsmatch/recognition/gates.py)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--json", action="store_true", help="print the summaries as JSON")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from ..evaluation import evaluate_run, extract_all, write_results
    from ..recognition import TopologicalMap, choose_places_evenly
    from ..simulator import simulate_run
    from ._common import Progress, executor_for, matcher_names

    t0 = time.perf_counter()
    sim = simulate_run(seed=args.seed, n_scans=args.scans, progress=Progress("simulating"))
    scans = sim.scans
    first_lap = scans[: max(len(scans) // 2, 1)]
    place_idx = choose_places_evenly(first_lap, args.places)
    names = matcher_names(args.matcher)
    with executor_for(args.jobs) as executor:
        features = extract_all(scans, executor=executor, progress=Progress("features"))
        tmap = TopologicalMap.from_run(scans, place_idx, features=features,
                                       pose_source="odometry")
        evaluations = evaluate_run(scans, tmap, names, gate=args.gate, features=features,
                                   executor=executor, progress=Progress("matching"),
                                   log=f"simulated corridor, seed {args.seed}")
    config = {"command": "mcsmatch demo", "seed": args.seed, "scans": len(scans),
              "places": place_idx, "matchers": names, "gate": args.gate}
    out = Path(args.out)
    written = write_results(evaluations, out, config, tmap=tmap, scans=scans, world=sim.world)
    summaries = [e.summary() for e in evaluations.values()]
    if args.json:
        print(json.dumps(summaries))
        return 0
    print(f"mcsmatch demo: {len(scans)} simulated scans, {len(tmap)} places at scans "
          f"{place_idx}, {time.perf_counter() - t0:.1f} s")
    print(summary_table(summaries))
    print(recall_note(summaries))
    print(f"results written to {out}/: " + ", ".join(sorted(p.name for p in written.values())))
    return 0


def summary_table(summaries: list[dict]) -> str:
    """A fixed-width table of the headline figures, one row per matcher."""
    cols = [("matcher", "matcher", "{}"), ("matches", "matches_attempted", "{}"),
            ("accepted", "accepted", "{}"), ("true", "true_accepted", "{}"),
            ("false", "false_accepted", "{}"), ("precision", "precision", "{:.3f}"),
            ("recall@1m", "recall_at_1m", "{:.3f}"), ("recall@2m", "recall_at_2m", "{:.3f}"),
            ("median ms", "median_match_ms", "{:.2f}"), ("p95 ms", "p95_match_ms", "{:.2f}")]
    rows = [[h for h, _, _ in cols]]
    for s in summaries:
        rows.append(["-" if s.get(k) is None else f.format(s[k]) for _, k, f in cols])
    widths = [max(len(r[i]) for r in rows) for i in range(len(cols))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def recall_note(summaries: list[dict]) -> str:
    """The footnote explaining why recall@2m can be below recall@1m (it is not cumulative
    success: it is recall over more, and harder, pairs)."""
    bands = ", ".join(f"{s['matcher']} {s['recall_1m_to_2m']:.3f}" for s in summaries
                      if s.get("recall_1m_to_2m") is not None)
    return ("recall@r: fraction of the (scan, place) pairs within r metres (true poses) that were "
            "recognised truly.\nrecall@2m counts the pairs within 1 m and those 1-2 m apart; the "
            "farther ones overlap less and are recognised less often"
            + (f" (recall 1-2 m: {bands})" if bands else "")
            + ", so recall@2m can be below recall@1m; recall_vs_distance.png shows each band.")
