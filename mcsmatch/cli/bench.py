"""``mcsmatch bench``: match time versus features and false matches versus outlier ratio.

Runs :func:`mcsmatch.evaluation.bench_matchers` on seeded synthetic scenes for every matcher (or
the one named), prints the Markdown table (or the rows as JSON Lines with ``--json``) and writes
``bench.csv``, ``bench.md``, ``bench.json`` and ``bench.png`` into ``--out``
(default ``results/bench``). This is the accuracy-and-speed table of the matchers; ``make bench``
is a different thing: pytest-benchmark timings of the code's stages (``benchmarks/``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _ints(text: str) -> list[int]:
    return [int(t) for t in text.split(",") if t.strip()]


def _floats(text: str) -> list[float]:
    return [float(t) for t in text.split(",") if t.strip()]


def register(sub) -> None:
    p = sub.add_parser("bench", help="benchmark the matchers on synthetic scenes",
                       description="Speed versus features and false-match rate versus outlier "
                       "ratio for every matcher, on seeded synthetic scenes. (Not 'make bench', "
                       "which times the code's stages with pytest-benchmark.)")
    p.add_argument("--matcher", default="all",
                   help="matcher name, comma-separated names, or 'all' (default)")
    p.add_argument("--features", type=_ints, default=[10, 20, 30, 40],
                   help="comma-separated features per scan (default 10,20,30,40)")
    p.add_argument("--outliers", type=_floats, default=[0.0, 0.25, 0.5, 0.75],
                   help="comma-separated outlier ratios (default 0,0.25,0.5,0.75)")
    p.add_argument("--repeats", type=int, default=5, help="scenes per cell (default 5)")
    p.add_argument("--lines", type=int, default=0, help="line features per scene (default 0)")
    p.add_argument("--min-matches", type=int, default=3, help="N (default 3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="results/bench", help="results folder")
    p.add_argument("--json", action="store_true", help="one JSON object per row per line")
    p.add_argument("--progress", action="store_true", help="force the progress line")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from ..errors import MCSMatchError
    from ..evaluation import bench_matchers, bench_table, resolve_matchers, write_bench
    from ._common import Progress, matcher_names

    if args.repeats < 1:
        raise MCSMatchError("--repeats must be at least 1")
    if not args.features or any(n < 0 for n in args.features):
        raise MCSMatchError("--features needs non-negative counts")
    if not args.outliers or any(not 0.0 <= r <= 1.0 for r in args.outliers):
        raise MCSMatchError("--outliers must lie in [0, 1]")
    try:
        matchers = resolve_matchers(matcher_names(args.matcher),
                                    min_matches=args.min_matches)
    except ValueError as exc:
        raise MCSMatchError(str(exc)) from None
    rows = bench_matchers(matchers, feature_counts=args.features, outlier_ratios=args.outliers,
                          repeats=args.repeats, seed=args.seed, n_lines=args.lines,
                          progress=Progress("bench", stream=sys.stderr, force=args.progress))
    config = {k: v for k, v in vars(args).items() if k != "run"}
    write_bench(rows, Path(args.out), config=config)
    if args.json:
        for r in rows:
            print(json.dumps(r))
    else:
        print(bench_table(rows), end="")
        print(f"written to {args.out}")
    return 0
