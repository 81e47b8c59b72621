"""Why are pairs facing within 90 degrees missed? Causes, and whether more hypotheses would help.

Usage::

    mcsmatch evaluate LOG --matcher mcs --gate none --jobs 2 --json --no-figures \\
        --out DIR --save-map DIR.map.json.gz
    python experiments/recall_misses.py LOG DIR --map DIR.map.json.gz [--hypotheses 5]

Every (scan, place) pair within 1 m whose true headings are within 90 degrees (the issue-9
"within 90°" denominator, the place's own scans left out as the evaluation does) that no true
accepted record recognises is put down to the first cause its record shows
(``DIR/matches.csv``):

* ``few features``: the scan or the place has fewer than 3 usable features;
* ``no pose``: the matcher returned no pose (no clique survived);
* ``wrong pose``: the matcher's pose is outside the true gate (0.4 m / 0.1 rad);
* ``chance``: a true pose the matcher's chance test refused, and the score did not rescue;
* ``under threshold``: a true pose scoring under the run's ``min_score``;
* ``not a peak``, ``view veto``, ``not distinctive``: the later tests of the recogniser;
* ``other``: anything else (the reason is printed).

With ``--hypotheses K`` the ``no pose`` and ``wrong pose`` pairs are matched again with the MCS
matcher offering ``K`` cliques (``MCSParams.n_hypotheses``), each verified as
:meth:`~mcsmatch.matching.base.BaseMatcher.match` does and scored against the place's rays
(:func:`mcsmatch.scoring.score_views`): it prints how many have a true hypothesis among the
``K``, how many of those score at least ``min_score``, and whether the true one scores best.
The map is the saved one, without the views learned during the run.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
from collections import Counter

import numpy as np

from mcsmatch.evaluation import extract_all
from mcsmatch.evaluation.run import truth_pairs
from mcsmatch.io import open_scans
from mcsmatch.recognition import TopologicalMap

CAUSES = ("few features", "no pose", "wrong pose", "chance", "under threshold", "not a peak",
          "view veto", "not distinctive", "other")


def cause_of(rec: dict, min_score: float) -> str:
    """The first cause a missed pair's record shows (module docstring).

    >>> cause_of({"has_pose": "False", "reason": "no candidate pose"}, 1.0)
    'no pose'
    >>> cause_of({"has_pose": "True", "label": "true", "reason": "x", "chance": "True",
    ...           "score": "0.9", "accepted": "False"}, 1.0)
    'chance'
    """
    reason = rec.get("reason", "")
    if "usable features" in reason:
        return "few features"
    if rec.get("has_pose") != "True":
        return "no pose"
    if rec.get("label") != "true":
        return "wrong pose"
    if "could be chance" in reason:
        return "chance"
    if "verified features <" in reason:
        return "few features"
    if reason.startswith("not a peak"):
        return "not a peak"
    if reason.startswith("contradicted by a view"):
        return "view veto"
    if reason.startswith("not distinctive"):
        return "not distinctive"
    score = float(rec.get("score", "nan"))
    if not score >= min_score:
        return "under threshold"
    return "other"


def rematch(place, scan, features, k: int, min_score: float) -> dict:
    """The pair matched with ``k`` MCS cliques; every verified hypothesis scored."""
    from mcsmatch.matching import get_matcher
    from mcsmatch.matching.base import verify_pose
    from mcsmatch.pose import pose_error
    from mcsmatch.scoring import RangeImage, score_views

    m = get_matcher("mcs", n_hypotheses=k)
    cand = m.candidates(place.features, features)
    rays = [(RangeImage(s), T) for s, T in place.rays if s.valid_mask.any()]
    q = RangeImage(scan)
    truth = place.true_pose.inv() @ scan.true_pose
    out = []
    for h in cand.hypotheses:
        T, corr, _ = verify_pose(place.features, features, h.T_ref_query, m.acceptance,
                                 fitted_to=h.correspondences if h.fitted else None)
        d, a = pose_error(T, truth)
        s = score_views(rays, q, T).score if rays else math.nan
        out.append((corr.shape[0], d <= 0.4 and a <= 0.1, s))
    true_scores = [s for n, ok, s in out if ok and n >= 3]
    best = max(out, key=lambda v: (v[2], v[0]), default=None)
    return {"n": len(out), "true": bool(true_scores),
            "true_over": any(s >= min_score for s in true_scores),
            "true_best": best is not None and best[1] and best[0] >= 3,
            "true_score": max(true_scores, default=math.nan)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log")
    ap.add_argument("dir", help="the evaluate run's --out folder (matches.csv)")
    ap.add_argument("--map", required=True, help="the run's --save-map file")
    ap.add_argument("--min-score", type=float, default=1.0)
    ap.add_argument("--hypotheses", type=int, default=0,
                    help="re-match no-pose / wrong-pose misses with this many MCS cliques")
    ap.add_argument("--limit", type=int, default=0, help="re-match at most this many (0: all)")
    args = ap.parse_args(argv)
    scans = open_scans(args.log).scans
    tmap = TopologicalMap.load(args.map)
    with open(os.path.join(args.dir, "matches.csv"), newline="") as fh:
        recs = {(int(r["scan"]), r["place"]): r for r in csv.DictReader(fh)
                if r["matcher"] == "mcs"}
    ps, pp, pd, ph = truth_pairs(scans, tmap)
    face = (pd <= 1.0) & (ph <= math.pi / 2)
    hit = np.array([recs.get((int(s), tmap.places[p].id), {}).get("accepted") == "True"
                    and recs[(int(s), tmap.places[p].id)].get("label") == "true"
                    for s, p in zip(ps, pp)])
    print(f"{args.log}: {int(face.sum())} pairs within 1 m and 90 deg, "
          f"{int((face & hit).sum())} recognised ({(face & hit).sum() / max(face.sum(), 1):.3f})")
    causes: Counter = Counter()
    missed = []
    for s, p in zip(ps[face & ~hit], pp[face & ~hit]):
        rec = recs.get((int(s), tmap.places[p].id))
        c = "not tried" if rec is None else cause_of(rec, args.min_score)
        causes[c] += 1
        missed.append((int(s), int(p), c, rec))
    for c in (*CAUSES, "not tried"):
        if causes[c]:
            print(f"  {c:<16} {causes[c]:>4}")
    others = Counter(r["reason"][:70] for _, _, c, r in missed if c == "other" and r)
    for reason, n in others.most_common(5):
        print(f"    other: {n} x {reason}")
    if args.hypotheses:
        features = extract_all(scans)
        todo = [m for m in missed if m[2] in ("no pose", "wrong pose")]
        if args.limit:
            todo = todo[:args.limit]
        tally: Counter = Counter()
        for s, p, c, _ in todo:
            place = tmap.places[p]
            r = rematch(place, scans[s], features[s], args.hypotheses, args.min_score)
            tally[(c, "pairs")] += 1
            tally[(c, "true among")] += r["true"]
            tally[(c, "true scores >= min")] += r["true_over"]
            tally[(c, "true scores best")] += r["true_best"]
            print(f"    scan {s} place {place.id} ({c}): {r['n']} hypotheses, true among "
                  f"{r['true']}, best true score {r['true_score']:.3f}, true best "
                  f"{r['true_best']}", file=sys.stderr)
        for c in ("no pose", "wrong pose"):
            if tally[(c, "pairs")]:
                print(f"  {c} with {args.hypotheses} cliques: " + ", ".join(
                    f"{key} {tally[(c, key)]}" for key in
                    ("pairs", "true among", "true scores >= min", "true scores best")))
    return 0


if __name__ == "__main__":
    sys.exit(main())
