"""Claim: with the chance test (``AcceptanceParams.max_nfa``), no matcher accepts unrelated scenes.

Issue 10.4: with the paper's N = 3 alone, both matchers accepted 86 of 100 pairs of unrelated
random point sets. This script matches 200 unrelated pairs (20-200 random points each in a 20 m
square, fresh seeds) with every registered matcher, with and without the test, saves every
result to ``OUT/chance_matches.csv`` and plots the verified count and the NFA of each pair into
``OUT/chance_matches.png``.

    python experiments/chance_matches.py [--pairs 200] [--out results/chance]
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import numpy as np

from mcsmatch.matching import available_matchers, get_matcher
from mcsmatch.synthetic import random_scene


def run(pairs: int, out: Path, seed: int = 2026) -> list[dict]:
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in available_matchers():
        rng = np.random.default_rng(seed)
        with_test, without = get_matcher(name), get_matcher(name, max_nfa=None)
        for k in range(pairs):
            n1, n2 = (int(v) for v in rng.integers(20, 201, 2))
            a, b = random_scene(n1, rng=rng).ref, random_scene(n2, rng=rng).ref
            r, r0 = with_test.match(a, b), without.match(a, b)
            rows.append({"matcher": name, "pair": k, "n_ref": n1, "n_query": n2,
                         "n_matched": r.n_matched, "nfa": r.nfa, "accepted": bool(r),
                         "accepted_without_test": bool(r0), "match_ms": r.match_ms})
    with open(out / "chance_matches.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return rows


def plot(rows: list[dict], out: Path) -> None:
    from matplotlib.figure import Figure

    names = sorted({r["matcher"] for r in rows})
    fig = Figure(figsize=(5.5 * len(names), 4.2))
    for i, name in enumerate(names):
        ax = fig.add_subplot(1, len(names), i + 1)
        rs = [r for r in rows if r["matcher"] == name and math.isfinite(r["nfa"])]
        n = np.array([r["n_matched"] for r in rs])
        nfa = np.array([r["nfa"] for r in rs])
        ax.scatter(n, np.log10(np.maximum(nfa, 1e-300)), s=10, alpha=0.6)
        ax.axhline(0.0, color="k", lw=1, ls="--", label="max_nfa = 1 (accept below)")
        fa = sum(r["accepted"] for r in rows if r["matcher"] == name)
        fa0 = sum(r["accepted_without_test"] for r in rows if r["matcher"] == name)
        total = sum(1 for r in rows if r["matcher"] == name)
        ax.set_title(f"{name}: {fa}/{total} unrelated pairs accepted ({fa0} without the test)")
        ax.set_xlabel("verified features (chance match)")
        ax.set_ylabel("log10 NFA")
        ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(out / "chance_matches.png", dpi=110)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--pairs", type=int, default=200, help="unrelated pairs matched")
    ap.add_argument("--out", type=Path, default=Path("results/chance"),
                    help="folder of chance_matches.csv and .png")
    args = ap.parse_args(argv)
    rows = run(args.pairs, args.out)
    plot(rows, args.out)
    for name in sorted({r["matcher"] for r in rows}):
        rs = [r for r in rows if r["matcher"] == name]
        print(f"{name}: {sum(r['accepted'] for r in rs)}/{len(rs)} accepted with the test, "
              f"{sum(r['accepted_without_test'] for r in rs)} without")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
