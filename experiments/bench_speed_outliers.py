"""Speed versus features and false matches versus outlier ratio, for every matcher.

Claim (§4, §5, §7): the exhaustive triad matcher copes with about 30 features in real time and
grows as N^3 in triads; the MCS formulation is proposed as the faster alternative. Both must keep
false matches rare as the fraction of outliers (dynamic objects, occlusions, false features)
grows. Measured on seeded synthetic scenes (:func:`mcsmatch.synthetic.random_scene`, 0.03 m
noise): for each feature count and outlier ratio, ``--repeats`` related pairs (recovered? wrong
pose?) and as many unrelated pairs (any acceptance is false). Writes ``bench.csv``, ``bench.md``,
``bench.json`` and ``bench.png`` into ``--out``. Run::

    .venv/bin/python experiments/bench_speed_outliers.py
    .venv/bin/python experiments/bench_speed_outliers.py --features 10,20,30,40,60 --repeats 10

(the same harness is ``mcsmatch bench``).
"""

from __future__ import annotations

import argparse
import sys
import time

from mcsmatch.evaluation import bench_matchers, bench_table, resolve_matchers, write_bench


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--matcher", default="all", help="matcher name, comma list or 'all'")
    ap.add_argument("--features", default="10,20,30,40", help="comma list of features per scan")
    ap.add_argument("--outliers", default="0,0.25,0.5,0.75",
                    help="comma list of outlier ratios (share of features with no true partner)")
    ap.add_argument("--repeats", type=int, default=8,
                    help="related and as many unrelated pairs per cell")
    ap.add_argument("--lines", type=int, default=0,
                    help="line features per scene, besides the points")
    ap.add_argument("--seed", type=int, default=0, help="the scenes' random seed")
    ap.add_argument("--out", default="results/experiments/bench",
                    help="folder of bench.csv/.md/.json/.png")
    args = ap.parse_args(argv)
    counts = [int(x) for x in args.features.split(",")]
    ratios = [float(x) for x in args.outliers.split(",")]
    t0 = time.perf_counter()
    rows = bench_matchers(resolve_matchers(args.matcher), feature_counts=counts,
                          outlier_ratios=ratios, repeats=args.repeats, seed=args.seed,
                          n_lines=args.lines)
    config = dict(vars(args), seconds=time.perf_counter() - t0, command=" ".join(sys.argv))
    write_bench(rows, args.out, config=config)
    print(bench_table(rows), end="")
    print(f"{time.perf_counter() - t0:.1f} s; written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
