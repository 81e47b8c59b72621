"""Check: the chance test's default (``AcceptanceParams.max_nfa = 1``) on real logs, no gate.

The default was chosen on random scenes and checked on Intel. This script asks what it does on
every CARMEN log given, with and without the test (``max_nfa=None``: the paper's N alone):

* **consecutive**: every ``--step``-th pair of consecutive keyframes (about 0.5-1 m apart),
  scored against the corrected poses (correct within 0.4 m and 0.1 rad, the odometry gate);
* **far**: ``--far`` seeded random scan pairs more than 15 m apart by corrected pose; an accepted
  match there whose pose disagrees with the corrected one is a chance match.

    python experiments/chance_on_logs.py ../shared/datasets/carmen/seattle-corrected.log.gz ...

Prints one Markdown row per log, matcher and setting.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from mcsmatch.extraction import extract_features
from mcsmatch.io.carmen import read_carmen
from mcsmatch.matching import get_matcher
from mcsmatch.pose import pose_error

FAR = 15.0                      # m: pairs at least this far apart are "unrelated"
GATE = (0.4, 0.1)               # m, rad: a pose this close to the corrected one is correct


def _far_pairs(xy: np.ndarray, n: int, seed: int) -> list[tuple[int, int]]:
    rng = np.random.default_rng(seed)
    out: list[tuple[int, int]] = []
    for _ in range(1000 * n):   # bounded: a small log may hold fewer far pairs than asked
        if len(out) == n:
            break
        i, j = (int(v) for v in rng.integers(0, len(xy), 2))
        if np.hypot(*(xy[i] - xy[j])) > FAR:
            out.append((i, j))
    return out


def run(path: Path, step: int, far: int, seed: int = 0) -> list[dict]:
    scans = read_carmen(path).scans
    feats = [extract_features(s) for s in scans]
    xy = np.array([[s.true_pose.x, s.true_pose.y] for s in scans])
    consecutive = [(i, i + 1) for i in range(0, len(scans) - 1, step)]
    far_pairs = _far_pairs(xy, far, seed)
    rows = []
    for name in ("mcs", "triad"):
        for max_nfa in (1.0, None):
            m = get_matcher(name, max_nfa=max_nfa)
            counts = {}
            for kind, pairs in (("consecutive", consecutive), ("far", far_pairs)):
                right = wrong = 0
                for i, j in pairs:
                    r = m.match(feats[i], feats[j])
                    if not r:
                        continue
                    truth = scans[j].true_pose.relative_to(scans[i].true_pose)
                    d, a = pose_error(r.T_ref_query, truth)
                    if d < GATE[0] and a < GATE[1]:
                        right += 1
                    else:
                        wrong += 1
                counts[kind] = (right, wrong, len(pairs))
            rows.append({"log": path.name.split("-corrected")[0], "matcher": name,
                         "max_nfa": max_nfa, "points": np.mean([f.n_points for f in feats]),
                         "lines": np.mean([f.n_lines for f in feats]), **counts})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("logs", nargs="+", type=Path, help="CARMEN logs with corrected poses")
    ap.add_argument("--step", type=int, default=2, help="every STEP-th consecutive pair")
    ap.add_argument("--far", type=int, default=300, help="far pairs per log")
    args = ap.parse_args(argv)
    print("| log | points, lines per scan | matcher | max_nfa | consecutive correct | "
          "consecutive wrong | far pairs accepted with a wrong pose |")
    print("|---|---|---|---|---|---|---|")
    for path in args.logs:
        for r in run(path, args.step, args.far):
            c, f = r["consecutive"], r["far"]
            print(f"| {r['log']} | {r['points']:.1f}, {r['lines']:.1f} | {r['matcher']} | "
                  f"{r['max_nfa']} | {c[0] / c[2]:.3f} | {c[1] / c[2]:.3f} | {f[1]}/{f[2]} |",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
