"""Do a matcher's answers depend on the machine's load? The wall clock against the CPU clock.

Usage::

    python experiments/time_limit_clock.py LOG [--matcher triad] [--pairs 150] [--busy 4]

Picks ``--pairs`` revisit pairs of LOG (scans within 2 m of each other by the corrected poses,
more than 50 scans apart; a fixed seed) and matches each with the matcher's default time limit:
first on the CPU clock with nothing beside it (the reference: the work the limit plans, sized
from fixed rates), then on the wall clock and on the CPU clock (:func:`mcsmatch.deadline_clock`)
while ``--busy`` processes spin beside it (a loaded machine). Prints, per run, how many matches
the hard stop cut (``info["timed_out"]``) and how many answers (accepted, features matched,
pose, correspondences) differ from the reference.
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time

import numpy as np
from scipy.spatial import cKDTree

import mcsmatch
from mcsmatch import extract_features, get_matcher


def _spin(stop_at: float) -> None:
    while time.time() < stop_at:
        pass


def _answer(r) -> tuple:
    T = None if r.T_ref_query is None else (r.T_ref_query.x, r.T_ref_query.y, r.T_ref_query.theta)
    return r.accepted, r.n_matched, T, r.correspondences.tolist()


def revisit_pairs(scans, n: int, seed: int = 0) -> list[tuple[int, int]]:
    """Up to ``n`` pairs (i, j) within 2 m (true poses, else odometry), > 50 scans apart."""
    xy = np.array([[p.x, p.y] for p in
                   ((s.true_pose if s.true_pose is not None else s.pose) for s in scans)])
    tree = cKDTree(xy)
    rng = np.random.default_rng(seed)
    pairs = []
    for i in rng.permutation(len(scans)):
        near = [j for j in tree.query_ball_point(xy[i], 2.0) if abs(j - i) > 50]
        if near:
            pairs.append((int(i), int(rng.choice(near))))
        if len(pairs) >= n:
            break
    return pairs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("log", help="a CARMEN log with corrected poses (or sim[:SEED])")
    ap.add_argument("--matcher", default="triad", help="a registered matcher (default triad)")
    ap.add_argument("--pairs", type=int, default=150, help="revisit pairs to match (default 150)")
    ap.add_argument("--busy", type=int, default=4,
                    help="busy processes beside the limited runs (default 4; 0: none)")
    args = ap.parse_args(argv)
    scans = list(mcsmatch.open_scans(args.log))
    pairs = revisit_pairs(scans, args.pairs)
    feats = {k: extract_features(scans[k]) for k in {k for p in pairs for k in p}}

    def run(matcher):
        return [matcher.match(feats[i], feats[j], ref_scan=scans[i], query_scan=scans[j])
                for i, j in pairs]

    limited = get_matcher(args.matcher)
    with mcsmatch.deadline_clock("cpu"):
        reference = [_answer(r) for r in run(limited)]
    print(f"{args.log}: {len(pairs)} revisit pairs, {args.matcher} (time limit "
          f"{limited.time_limit} s), {args.busy} busy processes beside the limited runs")
    for clock in ("wall", "cpu"):
        spinners = [multiprocessing.Process(target=_spin, args=(time.time() + 600,), daemon=True)
                    for _ in range(args.busy)]
        for p in spinners:
            p.start()
        try:
            t0 = time.perf_counter()
            with mcsmatch.deadline_clock(clock):
                results = run(limited)
            wall = time.perf_counter() - t0
        finally:
            for p in spinners:
                p.terminate()
        cut = sum(1 for r in results if "timed_out" in r.info)
        differ = sum(1 for r, ref in zip(results, reference, strict=True) if _answer(r) != ref)
        print(f"  {clock:4s} clock: {cut} cut by the hard stop, {differ} answers differ from "
              f"the reference ({wall:.1f} s wall)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
