"""Which acceptance rule holds on every log? Post hoc, on runs made with the acceptance off.

Two kinds of run are read (their commands are in docs/results.md, "Accepting on the scans
alone"):

* ``loops``: ``mcsmatch loops LOG --matcher mcs,triad --out DIR`` writes every scored candidate
  of every query (``DIR/<matcher>/candidates.csv``);
* ``evaluate``: ``mcsmatch evaluate LOG --gate none --min-score off --shortlist 10 --out DIR
  --save-map MAP`` writes every (scan, place) match with its score (``DIR/matches.csv``).

For each query the candidates' implied poses of the query in the map frame are formed
(``T_map_ref @ T_ref_query``; the map frame is the scans' raw odometry by default, what a robot
has, or ``--frame true``), and decision rules are compared
(:func:`mcsmatch.recognition.acceptance.decide_distinct`):

* ``score``: the best candidate's score alone (today's rule);
* ``margin``: the best candidate's score minus the best rival's (a candidate implying a pose
  more than 2 m / 0.5 rad away), the rival being 0 when there is none;
* ``m>=M``: the score threshold swept over the queries whose margin is at least ``M`` (the
  distinctiveness rule of ``mcsmatch loops`` with ``--min-margin M``).

For every rule the precision-recall curve over its threshold is computed per log and matcher,
and the threshold at which precision reaches 0.99 is printed: a rule whose threshold is the same
on every log is what one default can stand on.

    python experiments/acceptance.py loops /work/tmp/accept/loops0 --logs intel,aces,csail
    python experiments/acceptance.py evaluate /work/tmp/accept/eval0 --logs intel,aces,csail
    python experiments/acceptance.py ambiguity aces /work/tmp/accept/eval0/aces.map.json.gz
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import os
import sys
from collections import defaultdict

import numpy as np

from mcsmatch.geometry import Pose2D
from mcsmatch.recognition.acceptance import DistinctParams, decide_distinct

DATA = os.environ.get("MCSMATCH_DATA", "/work/shared/datasets/carmen")


def load_log(name: str):
    from mcsmatch.io import open_scans

    return open_scans(os.path.join(DATA, f"{name}-corrected.log.gz")).scans


def _frame(scans, frame: str):
    return [s.odometry if frame == "odometry" else s.true_pose for s in scans]


def _pr(stat: np.ndarray, correct: np.ndarray, exists: np.ndarray | None, n_pos: int):
    """Thresholds (descending), precision, recall over a per-query statistic."""
    has = np.isfinite(stat)
    order = np.argsort(-stat[has], kind="stable")
    st = stat[has][order]
    c = correct[has][order]
    rc = (c & exists[has][order]) if exists is not None else c
    n = np.arange(1, st.size + 1)
    last = np.r_[st[1:] != st[:-1], True] if st.size else np.zeros(0, bool)
    return st[last], (np.cumsum(c) / n)[last], (np.cumsum(rc) / max(n_pos, 1))[last]


def _at_precision(t, p, r, target):
    ok = p >= target - 1e-12
    if not ok.any():
        return 0.0, None
    k = int(np.flatnonzero(ok)[np.argmax(r[ok])])
    return float(r[k]), float(t[k])


def _recall_at(t, p, r, thr):
    """Precision and recall when reporting at ``stat >= thr``."""
    k = np.flatnonzero(t >= thr)
    if not k.size:
        return float("nan"), 0.0
    k = k[-1]
    return float(p[k]), float(r[k])


# --- loops ------------------------------------------------------------------------------------
def loops_queries(folder: str, log: str, matcher: str, frame: str, params: DistinctParams):
    """Per query: best score, margin, whether the best is correct, whether a loop exists."""
    from mcsmatch.loops import LoopParams, loop_ground_truth, travel_distances

    scans = load_log(log)
    lp = LoopParams()
    travel = travel_distances(scans)
    exists, _ = loop_ground_truth(scans, travel, lp)
    frames = _frame(scans, frame)
    by_q: dict[int, list] = defaultdict(list)
    with open(os.path.join(folder, log, matcher, "candidates.csv"), newline="") as fh:
        for row in csv.DictReader(fh):
            by_q[int(row["query"])].append(row)
    n = len(scans)
    best = np.full(n, -np.inf)
    margin = np.full(n, -np.inf)
    correct = np.zeros(n, bool)
    for q, rows in by_q.items():
        T = [Pose2D(float(r["x"]), float(r["y"]), float(r["theta"])) for r in rows]
        refs = [int(r["ref"]) for r in rows]
        P = np.array([(frames[ref] @ t).as_xytheta() for ref, t in zip(refs, T)])
        s = np.array([float(r["score"]) for r in rows])
        d = decide_distinct(P, s, params)
        if d.best < 0:
            continue
        best[q], margin[q] = d.score, d.margin
        ref = refs[d.best]
        err = (scans[ref].true_pose.inv() @ scans[q].true_pose).inv() @ T[d.best]
        correct[q] = err.distance <= lp.correct_distance and abs(err.theta) <= lp.correct_angle
    return best, margin, correct, exists


def run_loops(args) -> int:
    params = DistinctParams(same_distance=args.same_distance, same_angle=args.same_angle,
                            floor=args.floor)
    print(f"loops: frame {args.frame}, same pose within {args.same_distance} m / "
          f"{args.same_angle} rad, rival floor {args.floor}")
    print(f"{'log':<14}{'matcher':<8}{'loops':>6} | {'score: R@.99':>12} {'thr':>6} "
          f"{'R@1':>6} | {'margin: R@.99':>13} {'thr':>6} {'R@1':>6} | "
          + " ".join(f"{'m>=' + format(t, 'g') + ' R.99@t/R1':>16}" for t in args.margins))
    for log in args.logs.split(","):
        for matcher in args.matchers.split(","):
            if not os.path.exists(os.path.join(args.folder, log, matcher, "candidates.csv")):
                continue
            best, margin, correct, exists = loops_queries(args.folder, log, matcher,
                                                          args.frame, params)
            n_pos = int(exists.sum())
            cols = []
            for stat in (best, margin):
                t, p, r = _pr(stat, correct, exists, n_pos)
                r99, t99 = _at_precision(t, p, r, 0.99)
                r1, _ = _at_precision(t, p, r, 1.0)
                cols.append(f"{r99:>12.3f} {('-' if t99 is None else f'{t99:.3f}'):>6} "
                            f"{r1:>6.3f}")
            parts = []
            for m in args.margins:
                t, p, r = _pr(np.where(margin >= m, best, -np.inf), correct, exists, n_pos)
                r99, t99 = _at_precision(t, p, r, 0.99)
                r1, _ = _at_precision(t, p, r, 1.0)
                parts.append(f"{r99:.3f}@{'-' if t99 is None else f'{t99:.2f}'}/{r1:.3f}")
            fixed = " ".join(f"{x:>16}" for x in parts)
            print(f"{log:<14}{matcher:<8}{n_pos:>6} | {cols[0]} | {cols[1]:>13} | {fixed}")
    return 0


def run_ambiguity(args) -> int:
    """The matcher's second-best pose of a pair as one more rival (measured, not chosen).

    Every scan of the log against the saved map's shortlist with ``mcs`` and
    ``check_ambiguity=True``; the alternative clique's pose, scored with the sensor model, joins
    the query's candidates as a rival that can never be accepted itself.
    """
    from mcsmatch.evaluation.records import label_match
    from mcsmatch.extraction import extract_features
    from mcsmatch.matching import get_matcher
    from mcsmatch.recognition import Recogniser, Shortlist, TopologicalMap
    from mcsmatch.scoring import RangeImage

    scans = load_log(args.log)
    tmap = TopologicalMap.load(args.map)
    rec = Recogniser(tmap, get_matcher("mcs", check_ambiguity=True), gate="none",
                     candidates=Shortlist(tmap, k=10), exclude_own=True)
    by_scan: dict[int, list] = defaultdict(list)
    for i, s in enumerate(scans):
        img = RangeImage(s)
        for pm in rec.recognise(extract_features(s), index=i, scan=s):
            res = pm.result
            if res.T_ref_query is None or not res.accepted or not math.isfinite(pm.score):
                continue
            place = tmap[pm.place_id]
            alt = None if res.ambiguity is None else res.ambiguity.alternative_pose
            by_scan[i].append({
                "P": (place.pose @ res.T_ref_query).as_xytheta(), "score": pm.score,
                "alt": None if alt is None else (place.pose @ alt).as_xytheta(),
                "alt_score": float("nan") if alt is None else rec._score(place, img, alt).score,
                "true": bool(label_match(res.T_ref_query, place.true_pose, s.true_pose))})
    for margin in args.margins:
        for use_alt in (False, True):
            t = f = 0
            for rows in by_scan.values():
                P = [r["P"] for r in rows]
                S = [r["score"] for r in rows]
                owner = list(range(len(rows)))
                if use_alt:
                    for r in rows:
                        if r["alt"] is not None and math.isfinite(r["alt_score"]):
                            P.append(r["alt"])
                            S.append(r["alt_score"])
                            owner.append(-1)
                d = decide_distinct(np.array(P), S, DistinctParams(min_margin=margin))
                if not d.accepted or owner[d.best] < 0:
                    continue
                for j in d.same:
                    if owner[j] >= 0 and rows[owner[j]]["score"] >= args.min_score:
                        t += rows[owner[j]]["true"]
                        f += not rows[owner[j]]["true"]
            print(f"{args.log} margin {margin:g}, alternative poses as rivals {use_alt}: "
                  f"true {t}, false {f}, precision {t / max(t + f, 1):.3f}")
    return 0


def main(argv=None) -> int:
    fmt = argparse.ArgumentDefaultsHelpFormatter
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=fmt)
    sub = ap.add_subparsers(dest="what", required=True)
    floats = lambda s: [float(x) for x in s.split(",")]  # noqa: E731
    for name, what in (("loops", "the candidates of `mcsmatch loops --out FOLDER` runs"),
                       ("evaluate", "the matches of `mcsmatch evaluate --out FOLDER` runs")):
        p = sub.add_parser(name, formatter_class=fmt, help=f"compare acceptance rules on {what}")
        p.add_argument("folder", help="the runs' folder: FOLDER/LOG/... per log (module docstring)")
        p.add_argument("--logs", default="intel,aces,csail", help="comma list of the logs' names")
        p.add_argument("--matchers", default="mcs,triad", help="loops: comma list of matchers")
        p.add_argument("--frame", choices=("odometry", "true"), default="odometry",
                       help="loops: the frame the candidates' implied poses are formed in "
                       "(the raw odometry a robot has, or the corrected poses)")
        p.add_argument("--same-distance", type=float, default=2.0,
                       help="metres within which two implied poses are one answer (no rival)")
        p.add_argument("--same-angle", type=float, default=0.5,
                       help="radians within which two implied poses are one answer")
        p.add_argument("--floor", type=float, default=0.0,
                       help="a rival's score counts from this floor (DistinctParams.floor)")
        p.add_argument("--margins", type=floats, default=[0.2, 0.3, 0.4, 0.5],
                       help="comma list of margins M of the 'm>=M' rules")
        p.add_argument("--rules", type=_rules, default=_rules(
            "each:1.0;each:1.2;distinct:1.0:0:0;distinct:1.0:0:0.3;distinct:1.0:0:0.5;"
            "distinct:1.0:0:0.7;distinct:1.0:1:0.5;best:1.0:0:0.5"),
            help="evaluate: rule:min_score[:min_support:min_margin];... (each, distinct, best)")
        p.add_argument("--max-scans", type=int, default=None,
                       help="evaluate: only the first N scans of each log")
        p.add_argument("--keep-views", action="store_true",
                       help="evaluate: keep the pairs of a scan and a place holding it as a view")
    p = sub.add_parser("ambiguity", formatter_class=fmt,
                       help="the matcher's second-best pose as a rival")
    p.add_argument("log", help="the log's name: ../shared/datasets/carmen/LOG-corrected.log.gz")
    p.add_argument("map", help="the map saved by the evaluate run (--save-map)")
    p.add_argument("--min-score", type=float, default=1.0, help="score a recognition needs")
    p.add_argument("--margins", type=floats, default=[0.3, 0.5, 0.7],
                   help="comma list of margins over the second-best pose")
    args = ap.parse_args(argv)
    if args.what == "ambiguity":
        return run_ambiguity(args)
    return run_loops(args) if args.what == "loops" else run_evaluate(args)


def _record(row: dict):
    from mcsmatch.evaluation.records import MatchRecord

    kw = {}
    for f in dataclasses.fields(MatchRecord):
        v = row[f.name]
        if f.type in ("bool",):
            kw[f.name] = v in ("True", "true", "1")
        elif f.type == "int":
            kw[f.name] = int(float(v)) if v not in ("", "nan") else -1
        elif f.type == "float":
            kw[f.name] = float(v) if v != "" else float("nan")
        else:
            kw[f.name] = v
    return MatchRecord(**kw)


def evaluation_with(records, scans, tmap, matcher, see_angle, min_score):
    """An :class:`~mcsmatch.evaluation.Evaluation` of ``records`` (pairs as in evaluate_run)."""
    from mcsmatch.evaluation import Evaluation
    from mcsmatch.evaluation.run import truth_pairs

    ps, pp, pd, ph = truth_pairs(scans, tmap, exclude_own=True)
    return Evaluation(matcher=matcher, records=tuple(records), pair_scan=ps, pair_place=pp,
                      pair_distance=pd, pair_heading=ph, place_ids=tmap.ids, n_scans=len(scans),
                      min_matches=3, gate="none", see_angle=see_angle, min_score=min_score)


def apply_rule(records, tmap, rule: str, min_score: float, params: DistinctParams):
    """Records with ``accepted`` recomputed by ``rule`` ("each", "distinct" or "best")."""
    by_scan: dict[int, list[int]] = defaultdict(list)
    for k, r in enumerate(records):
        by_scan[r.scan].append(k)
    acc = np.zeros(len(records), bool)
    for ks in by_scan.values():
        # what the Recogniser's rule sees: every match the matcher accepted (run with the score
        # and the rule off, ``accepted`` is the matcher's own decision) that has a score
        own = [k for k in ks if records[k].has_pose and records[k].accepted
               and math.isfinite(records[k].score)]
        ok = {k for k in own if records[k].score >= min_score}
        if rule == "each":
            for k in ok:
                acc[k] = True
            continue
        if not own:
            continue
        P = np.array([(tmap[records[k].place].pose
                       @ Pose2D(records[k].x, records[k].y, records[k].theta)).as_xytheta()
                      for k in own])
        d = decide_distinct(P, [records[k].score for k in own], params)
        if d.accepted and own[d.best] in ok:
            # "distinct" is the library's rule (the best one and the candidates implying its
            # pose); "best" accepts the best one only (a variant measured and not chosen)
            for j in ([d.best] if rule == "best" else d.same):
                if own[j] in ok:
                    acc[own[j]] = True
    return [dataclasses.replace(r, accepted=bool(a)) for r, a in zip(records, acc)]


def run_evaluate(args) -> int:
    from mcsmatch.recognition import TopologicalMap

    print(f"evaluate: same pose within {args.same_distance} m / {args.same_angle} rad, "
          f"rival floor {args.floor}")
    print(f"{'log':<14}{'matcher':<8}{'rule':<26}{'acc':>6}{'false':>6}{'prec':>7}"
          f"{'R@1m':>7}{'R@1m<90':>8}{'bound':>7}{'R/bound':>8}")
    for log in args.logs.split(","):
        folder = os.path.join(args.folder, log)
        if not os.path.exists(os.path.join(folder, "matches.csv")):
            continue
        scans = load_log(log)
        if args.max_scans:
            scans = scans[:args.max_scans]
        tmap = TopologicalMap.load(os.path.join(args.folder, f"{log}.map.json.gz"))
        bound = float("nan")
        summary = os.path.join(args.folder, f"{log}.json")
        if os.path.exists(summary) and os.path.getsize(summary):
            import json

            with open(summary, encoding="utf-8") as fh:
                bound = json.loads(fh.readline()).get("recall_bound_at_1m") or float("nan")
        from mcsmatch.recognition.recogniser import member_scans

        members = {p.id: set(member_scans(p)) for p in tmap.places}
        by_m: dict[str, list] = defaultdict(list)
        with open(os.path.join(folder, "matches.csv"), newline="") as fh:
            for row in csv.DictReader(fh):
                r = _record(row)
                # a scan matched against a place that holds it as a submap view finds itself:
                # the library leaves these pairs out (``exclude_own``); runs made before it did
                # are read the same way
                if not args.keep_views and r.scan in members[r.place]:
                    continue
                by_m[row["matcher"]].append(r)
        for matcher, recs in by_m.items():
            for rule, ms, msup, mm in args.rules:
                prm = DistinctParams(same_distance=args.same_distance,
                                     same_angle=args.same_angle, floor=args.floor,
                                     min_support=msup, min_margin=mm)
                new = apply_rule(recs, tmap, rule, ms, prm)
                e = evaluation_with(new, scans, tmap, matcher, None, None)
                e90 = evaluation_with(new, scans, tmap, matcher, math.radians(90), None)
                c = e.counts()
                name = f"{rule} s{ms:g}" + ("" if rule == "each" else f" k{msup} m{mm:g}")
                print(f"{log:<14}{matcher:<8}{name:<26}{c['accepted']:>6}{c['false_accepted']:>6}"
                      f"{e.precision():>7.3f}{e.recall(1.0):>7.3f}{e90.recall(1.0):>8.3f}"
                      f"{bound:>7.3f}{e.recall(1.0) / bound:>8.2f}")
    return 0


def _rules(text: str):
    """``each:1.0;distinct:1.0:0:0.3`` -> [(rule, min_score, min_support, min_margin)]."""
    out = []
    for part in text.split(";"):
        f = part.split(":")
        if f[0] == "each":
            out.append(("each", float(f[1]), 0, 0.0))
        else:
            out.append((f[0], float(f[1]), int(f[2]), float(f[3])))
    return out


if __name__ == "__main__":
    sys.exit(main())
