"""How the localiser's acceptance defaults were chosen (issue 11): every candidate of every query.

For every query of a log (map: every ``--map-every``-th scan), the candidate poses of
:meth:`mcsmatch.localisation.Localiser.candidates` are kept with their map fit, their verified
features, their sensor-model score (:meth:`~mcsmatch.localisation.Localiser.score_pose`) and their
error against the corrected pose. A grid of decision rules is then applied to these records:

* ``by`` - which candidate answers: the best map fit (``fit``) or the best score (``score``);
* ``fit >= a`` (the query scan's own fit, ``scan_fit``, when its recent path joined it),
  ``score >= b``;
* ``margin >= c`` - the answer's fit (or score, with ``by score``) minus that of the best
  candidate more than 1 m or 0.2 rad away (ambiguity).

It prints, per log, the success rate (correct / queries) and the false rate (wrong / accepted)
each rule gives, best rules first among those with a false rate of at most ``--max-false`` on
every log, and the bound (queries with a correct candidate at all).

    python experiments/localise_acceptance.py LOG [LOG ...] --matcher single --out DIR
    python experiments/localise_acceptance.py LOG [LOG ...] --from-json --out DIR   # grid only

Records are written to ``DIR/<log>_<matcher>.json``.
"""

from __future__ import annotations

import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np


def collect(log: str, matcher: str, every: int, n_candidates: int,
            history: float = 0.0, history_scans: int = 10) -> list[dict]:
    """One record per query: its candidates with fit, score, features verified and error.

    With ``history`` (metres), the query's recent path joins it as in ``mcsmatch localise
    --history``: ``fit`` is then the fit of all those readings and ``scan_fit`` that of the
    query's own readings at the same pose.
    """
    from mcsmatch.cli.localise import load_scans
    from mcsmatch.localisation import GlobalMap, LocaliseParams, Localiser, query_paths
    from mcsmatch.pose import pose_error
    from mcsmatch.scoring import RangeImage

    scans = load_scans(log)
    gmap = GlobalMap.from_scans(scans, every=every)
    loc = Localiser(gmap, matcher, LocaliseParams(n_candidates=n_candidates, history=history,
                                                  history_scans=history_scans))
    out = []
    queries = query_paths(scans, gmap, history, max_scans=history_scans)
    for j, (q, path) in enumerate(queries):
        if j % 100 == 0:
            print(f"  {j}/{len(queries)}", file=sys.stderr, flush=True)
        feats = loc.features(q)
        cands, _ = loc.candidates(feats, history=[(loc.features(h), T) for h, T in path])
        img = RangeImage(q)
        poses = [c.T_world_query for c in cands]
        scan_fits = gmap.fits(poses, feats.oriented.scan_points)
        counts = [c.n_matched for c in cands]
        if matcher == "single" and cands:
            counts = loc.verified(feats, poses).tolist()
        rec = []
        for c, n, scan_fit in zip(cands, counts, scan_fits.tolist(), strict=True):
            score, _ = loc.score_pose(c.T_world_query, img)
            d, a = pose_error(c.T_world_query, q.true_pose)
            rec.append({"pose": list(c.T_world_query.as_xytheta()), "fit": c.fit,
                        "scan_fit": scan_fit, "score": score, "n": int(n),
                        "one": bool(c.one_correspondence), "error_m": d, "error_rad": a})
        out.append({"scan": q.index, "candidates": rec})
    return out


def decide(cands: list[dict], by: str, fit: float, score: float, margin: float):
    """The accepted candidate of one query under a rule, or None."""
    if not cands:
        return None
    order = sorted(cands, key=lambda c: -c[by])
    best = order[0]
    if best["n"] < 3 and not best["one"]:
        return None
    if best.get("scan_fit", best["fit"]) < fit or best["score"] < score:
        return None
    # the localiser's own "different answer" test
    from mcsmatch.localisation import different_answers

    rival = next((c for c in order[1:] if different_answers(c["pose"], best["pose"])), None)
    if rival is not None and best[by] - rival[by] < margin:
        return None
    return best


def outcome(records: list[dict], rule, tol=(0.5, 0.2)) -> tuple[float, float, int]:
    """(success rate, false rate, accepted) of one rule over one log's records."""
    acc = right = 0
    for r in records:
        c = decide(r["candidates"], *rule)
        if c is None:
            continue
        acc += 1
        right += c["error_m"] <= tol[0] and c["error_rad"] <= tol[1]
    n = len(records)
    return right / n if n else math.nan, (acc - right) / acc if acc else 0.0, acc


def bound(records: list[dict], tol=(0.5, 0.2)) -> float:
    """Fraction of the queries with a correct candidate at all."""
    ok = sum(any(c["error_m"] <= tol[0] and c["error_rad"] <= tol[1] for c in r["candidates"])
             for r in records)
    return ok / len(records) if records else math.nan


def main(argv=None) -> int:
    from mcsmatch.cli.localise import experiment_parser

    ap = experiment_parser(__doc__.splitlines()[0], out="results/localise_acceptance")
    ap.add_argument("--matcher", default="single", help="single, mcs or triad (default single)")
    ap.add_argument("--candidates", type=int, default=8,
                    help="LocaliseParams.n_candidates (single; default 8)")
    ap.add_argument("--history", type=float, default=0.0,
                    help="metres of the recent path that join each query (default 0)")
    ap.add_argument("--history-scans", type=int, default=10,
                    help="at most this many earlier scans join (default 10)")
    ap.add_argument("--max-false", type=float, default=0.01,
                    help="false rate a rule may reach on every log (default 0.01, the issue's)")
    ap.add_argument("--rule", nargs=4, metavar=("BY", "FIT", "SCORE", "MARGIN"),
                    help="print only this rule's figures (BY: fit or score; default: search "
                    "them all)")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    recs = {}
    for log in a.logs:
        f = out / f"{Path(log).name.split('.')[0]}_{a.matcher}.json"
        if a.from_json:
            recs[log] = json.loads(f.read_text())
        else:
            print(f"localising {log} ...", file=sys.stderr, flush=True)
            recs[log] = collect(log, a.matcher, a.map_every, a.candidates, a.history,
                                a.history_scans)
            f.write_text(json.dumps(recs[log]))
    names = [Path(log).name.split(".")[0] for log in a.logs]
    print("bound (a correct candidate exists): "
          + ", ".join(f"{n} {bound(recs[log]):.3f}" for n, log in zip(names, a.logs)))
    if a.rule:
        rule = (a.rule[0], float(a.rule[1]), float(a.rule[2]), float(a.rule[3]))
        for n, log in zip(names, a.logs):
            s, fr, acc = outcome(recs[log], rule)
            print(f"{n}: success {s:.3f}, false {fr:.3f} ({acc} accepted)")
        return 0
    fits = np.round(np.arange(0.0, 0.85, 0.05), 2)
    scores = np.round(np.arange(-0.2, 1.3, 0.1), 2)
    margins = (-1e9, 0.0, 0.02, 0.05, 0.1, 0.2, 0.3)
    rows = []
    for rule in itertools.product(("fit", "score"), fits, scores, margins):
        rows.append((rule, [outcome(recs[log], rule) for log in a.logs]))
    for max_false in (a.max_false, 0.02, 0.05):
        ok = [r for r in rows if all(fr <= max_false for _, fr, _ in r[1])]
        ok.sort(key=lambda r: -min(s for s, _, _ in r[1]))
        print(f"best rules with false <= {max_false} on every log "
              "(by, fit, score, margin -> success/false per log):")
        for (by, fit, score, margin), res in ok[:8]:
            m = f"{margin:.2f}" if margin > -1 else "-"
            print(f"  {by:>5} fit>={fit:.2f} score>={score:+.1f} margin>={m:>5}: "
                  + ", ".join(f"{n} {s:.3f}/{fr:.3f}" for n, (s, fr, _) in zip(names, res)))
        if ok:
            break
    return 0


if __name__ == "__main__":
    sys.exit(main())
