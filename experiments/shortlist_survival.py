"""How often the true place survives the signature shortlist (issue 9 item 2).

Claim measured: on real logs, with every scan a query against the scans at least 10 m of travel
before it (the loop-closure protocol of ``mcsmatch loops``), how often a scan within 1 m of the
query (corrected poses) is among the ``k`` nearest signatures, for k = 5, 10, 20; among queries
for which such a scan exists. Also with a heading condition (within 1 rad, the FLIRT loop
protocol), and the time of one shortlist query.

    python experiments/shortlist_survival.py [LOG ...] [--out results/shortlist]

Prints a table and writes ``shortlist_survival.json`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from mcsmatch.io.carmen import read_carmen
from mcsmatch.loops import travel_distances
from mcsmatch.signature import SignatureIndex, scan_signature

DATA = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "carmen"
LOGS = ["intel", "aces", "csail"]


def survival(path: Path, ks=(5, 10, 20), min_travel: float = 10.0) -> dict:
    scans = read_carmen(path).scans
    t0 = time.perf_counter()
    sigs = np.array([scan_signature(s) for s in scans])
    t_sig = (time.perf_counter() - t0) / len(scans)
    index = SignatureIndex(sigs)
    travel = travel_distances(scans)
    xy = np.array([[s.true_pose.x, s.true_pose.y] for s in scans])
    th = np.array([s.true_pose.theta for s in scans])
    found = {k: [0, 0] for k in ks}
    found_h = {k: [0, 0] for k in ks}
    times = []
    for q in range(len(scans)):
        allowed = travel <= travel[q] - min_travel
        allowed[q:] = False
        if not allowed.any():
            continue
        d = np.hypot(*(xy - xy[q]).T)
        dh = np.abs((th - th[q] + np.pi) % (2 * np.pi) - np.pi)
        near = allowed & (d <= 1.0)
        near_h = allowed & (d <= 3.0) & (dh <= 1.0)
        t = time.perf_counter()
        idx, _ = index.query(sigs[q], max(ks), allowed=allowed)
        times.append(time.perf_counter() - t)
        for k in ks:
            if near.any():
                found[k][1] += 1
                found[k][0] += bool(near[idx[:k]].any())
            if near_h.any():
                found_h[k][1] += 1
                found_h[k][0] += bool(near_h[idx[:k]].any())
    return {
        "log": path.name, "scans": len(scans),
        "survival_1m": {k: v[0] / v[1] if v[1] else None for k, v in found.items()},
        "queries_1m": found[ks[0]][1],
        "survival_loop_3m_1rad": {k: v[0] / v[1] if v[1] else None for k, v in found_h.items()},
        "queries_loop": found_h[ks[0]][1],
        "signature_ms": 1000 * t_sig,
        "median_query_ms": 1000 * float(np.median(times)) if times else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("logs", nargs="*", default=[str(DATA / f"{n}-corrected.log.gz") for n in LOGS],
                    help="CARMEN logs with corrected poses")
    ap.add_argument("--out", default="results/shortlist", help="results folder")
    args = ap.parse_args()
    rows = [survival(Path(p)) for p in args.logs]
    print("log                 queries(1m)  k=5    k=10   k=20  | loops(3m,1rad) k=5  k=10  k=20"
          "  | sig ms  query ms")
    for r in rows:
        a, b = r["survival_1m"], r["survival_loop_3m_1rad"]
        print(f"{r['log']:<20} {r['queries_1m']:>6}   {a[5]:.3f}  {a[10]:.3f}  {a[20]:.3f}  | "
              f"{r['queries_loop']:>6}   {b[5]:.3f} {b[10]:.3f} {b[20]:.3f}  | "
              f"{r['signature_ms']:.2f}    {r['median_query_ms']:.3f}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "shortlist_survival.json").write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
