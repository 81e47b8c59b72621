"""How often a true scan survives the loop-closure shortlist: signatures, descriptor votes, both.

Claim measured (issue 9, loops task 22): with every scan a query against the scans at least
10 m of travel before it (the database of ``mcsmatch loops``), how often a true scan ranks in
the top k (k = 5, 10, 20, 40) of

(a) the global signatures (:mod:`mcsmatch.signature`, what ``loops`` shortlists by today),
(b) the descriptor votes of the query's anchors restricted to the database
    (:class:`mcsmatch.loops.AnchorVotes`, the retrieval of the global localiser),
(c) the union of the signature top k/2 and the votes top k/2 (the same number of matches),

among the queries for which a true scan exists: "1 m" (a database scan within 1 m, as
``experiments/shortlist_survival.py``) and "loop" (within 3 m and 1 rad, the FLIRT rule that
``loops`` counts recall on). Also the time of one vote query. Candidate lists are cached with
pickle in ``--cache`` for the replays.

    python experiments/loops_retrieval.py [LOG ...] [--cache /work/tmp/loops22]
"""

from __future__ import annotations

import argparse
import json
import pickle
import time
from pathlib import Path

import numpy as np

from mcsmatch.extraction import extract_features
from mcsmatch.io.carmen import read_carmen
from mcsmatch.loops import AnchorVotes, LoopParams, travel_distances
from mcsmatch.signature import SignatureIndex, scan_signature

DATA = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "carmen"
LOGS = ["intel", "aces", "csail"]
KS = (5, 10, 20, 40)


def union(a, b, k):
    """The first k/2 of ``a`` then ``b``'s not yet in, filled from both alternately to k."""
    out: list[int] = []
    for r in list(a[:k // 2]) + list(b[:k - k // 2]) + [x for pair in zip(a, b) for x in pair]:
        if r not in out:
            out.append(int(r))
        if len(out) == k:
            break
    return out


def ranks(path: Path, min_travel: float = LoopParams().min_travel) -> dict:
    """Per query: the signature and vote rankings (40 each) and the true scans."""
    scans = read_carmen(path).scans
    feats = [extract_features(s, oriented=True) for s in scans]
    sigs = np.array([scan_signature(s, f) for s, f in zip(scans, feats, strict=True)])
    index = SignatureIndex(sigs)
    votes = AnchorVotes(feats)
    travel = travel_distances(scans)
    xy = np.array([[s.true_pose.x, s.true_pose.y] for s in scans])
    th = np.array([s.true_pose.theta for s in scans])
    p = LoopParams()
    rows, times = [], []
    for q in range(len(scans)):
        allowed = travel <= travel[q] - min_travel
        allowed[q:] = False
        if not allowed.any():
            continue
        m = int(np.flatnonzero(allowed)[-1]) + 1
        d = np.hypot(*(xy - xy[q]).T)
        dh = np.abs((th - th[q] + np.pi) % (2 * np.pi) - np.pi)
        near = np.flatnonzero(allowed & (d <= 1.0))
        loop = np.flatnonzero(allowed & (d <= p.loop_distance) & (dh <= p.loop_angle))
        s_idx, _ = index.query(sigs[q], max(KS), allowed=allowed)
        t = time.perf_counter()
        v_idx, v_val = votes.shortlist(feats[q], m, max(KS))
        times.append(time.perf_counter() - t)
        rows.append({"q": q, "m": m, "sig": s_idx.tolist(), "votes": v_idx.tolist(),
                     "vote_values": v_val.tolist(), "near": near.tolist(), "loop": loop.tolist(),
                     "all_votes": votes.votes(feats[q], m).astype(np.float32)})
    return {"log": path.name, "scans": len(scans), "rows": rows, "travel": travel,
            "anchors": np.array([votes.anchors(i) for i in range(len(scans))]),
            "vote_ms_median": 1000 * float(np.median(times)),
            "vote_ms_p95": 1000 * float(np.percentile(times, 95))}


def survival(res: dict) -> dict:
    out = {}
    for truth in ("near", "loop"):
        rows = [r for r in res["rows"] if r[truth]]
        tab = {}
        for k in KS:
            for name, get in (("sig", lambda r, k=k: r["sig"][:k]),
                              ("votes", lambda r, k=k: r["votes"][:k]),
                              ("union", lambda r, k=k: union(r["sig"], r["votes"], k))):
                hit = sum(bool(set(get(r)) & set(r[truth])) for r in rows)
                tab[f"{name}@{k}"] = hit / len(rows) if rows else None
        out[truth] = {"queries": len(rows), **tab}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("logs", nargs="*", default=[str(DATA / f"{n}-corrected.log.gz") for n in LOGS])
    ap.add_argument("--cache", default="/work/tmp/loops22", help="folder of the pickled ranks")
    args = ap.parse_args()
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    for log in args.logs:
        f = cache / (Path(log).name + ".ranks.pkl")
        if f.exists():
            res = pickle.loads(f.read_bytes())
        else:
            res = ranks(Path(log))
            f.write_bytes(pickle.dumps(res))
        s = survival(res)
        print(res["log"], f"vote query median {res['vote_ms_median']:.1f} ms "
              f"p95 {res['vote_ms_p95']:.1f} ms")
        for truth, tab in s.items():
            print(f"  {truth:<5} {tab['queries']:>4} queries  " + "  ".join(
                f"{name}: " + " ".join(f"{tab[f'{name}@{k}']:.3f}" for k in KS)
                for name in ("sig", "votes", "union")))
        print(json.dumps({"log": res["log"], **s}))


if __name__ == "__main__":
    main()
