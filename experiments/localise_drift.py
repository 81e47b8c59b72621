"""The path picks the place, the scan fixes the pose (issue 11, localisation with odometry drift).

For every query of a log (map: every ``--map-every``-th scan; the query's recent path joined
as in ``mcsmatch localise``), the candidate poses of
:meth:`mcsmatch.localisation.Localiser.candidates` (refined and ranked with the readings of the
whole path) are kept, and each is refined once more with the **query scan's own readings**
(:meth:`mcsmatch.localisation.Localiser.settle`, the variants below). Per candidate the record
holds its path fit, its pose and error before and after, the scan's fit and the sensor-model
score at both poses. ``--from-json`` then prints, per variant, how often the best-path-fit
candidate is correct before and after, and the outcome of the localiser's acceptance rules.

    python experiments/localise_drift.py LOG [LOG ...] --out DIR
    python experiments/localise_drift.py LOG [LOG ...] --from-json --out DIR
    python experiments/localise_drift.py LOG --figure SCAN PNG   # one query, before and after

Variants (``settle(T, points, turn=...)``): ``none`` (the path's pose), ``icp`` (ICP of the
scan from the path's pose), ``turn`` (the best of the scan's fits over turns of the path's pose
by up to +-``turn`` rad, then ICP).
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

VARIANTS = {"none": None, "icp": 0.0, "turn": 0.3}


def collect(log: str, every: int, history: float, history_scans: int) -> list[dict]:
    """One record per query: its candidates, each settled by every variant."""
    from mcsmatch.cli.localise import load_scans
    from mcsmatch.localisation import GlobalMap, LocaliseParams, Localiser, query_paths
    from mcsmatch.pose import pose_error
    from mcsmatch.scoring import RangeImage

    scans = load_scans(log)
    gmap = GlobalMap.from_scans(scans, every=every)
    loc = Localiser(gmap, "single", LocaliseParams(history=history,
                                                   history_scans=history_scans))
    out = []
    queries = query_paths(scans, gmap, history, max_scans=history_scans)
    for j, (q, path) in enumerate(queries):
        if j % 100 == 0:
            print(f"  {j}/{len(queries)}", file=sys.stderr, flush=True)
        feats = loc.features(q)
        cands, _ = loc.candidates(feats, history=[(loc.features(h), T) for h, T in path])
        img = RangeImage(q)
        pts = feats.oriented.scan_points
        rec = []
        for c in cands:
            row = {"fit": c.fit, "one": bool(c.one_correspondence)}
            for name, turn in VARIANTS.items():
                t0 = time.process_time()
                if turn is None:
                    T, f = c.T_world_query, float(gmap.fits([c.T_world_query], pts)[0])
                else:
                    T, f = loc.settle(c.T_world_query, pts, turn=turn)
                ms = 1000 * (time.process_time() - t0)
                score, _ = loc.score_pose(T, img)
                d, a = pose_error(T, q.true_pose)
                row[name] = {"pose": list(T.as_xytheta()), "scan_fit": f, "score": score,
                             "error_m": d, "error_rad": a, "cpu_ms": ms}
            rec.append(row)
        out.append({"scan": q.index, "path_scans": len(path), "candidates": rec})
    return out


def _ok(v: dict, tol=(0.5, 0.2)) -> bool:
    return v["error_m"] <= tol[0] and v["error_rad"] <= tol[1]


def decide(cands: list[dict], variant: str, min_fit: float, min_score: float,
           ratio: float, scored_ratio: float, margin: float) -> dict | None:
    """The localiser's rule with a path (:meth:`mcsmatch.localisation.Localiser.localise`):
    the best path fit answers, at its settled pose; rejected on path fit < ``min_fit``, score <
    ``min_score``, or a rival (the best other candidate more than 1 m or 0.2 rad from both the
    answer's path pose and its settled pose) with path fit >= ``ratio`` * best unless the
    answer's score beats the rival's by ``margin``, or >= ``scored_ratio`` * best with a settled
    score at least the answer's."""
    from mcsmatch.geometry import Pose2D
    from mcsmatch.localisation import different_answers

    if not cands:
        return None
    best = cands[0]
    v = best[variant]
    if best["fit"] < min_fit or v["score"] < min_score:
        return None
    P, T = Pose2D.from_xytheta(best["none"]["pose"]), Pose2D.from_xytheta(v["pose"])
    rival = next((c for c in cands[1:]
                  if different_answers(Pose2D.from_xytheta(c["none"]["pose"]), P)
                  and different_answers(Pose2D.from_xytheta(c["none"]["pose"]), T)), None)
    if rival is None:
        return v
    rival_score = rival[variant]["score"] if variant != "none" else math.nan
    if rival["fit"] >= ratio * best["fit"] and not v["score"] - rival_score >= margin:
        return None
    if rival["fit"] >= scored_ratio * best["fit"] and rival_score >= v["score"]:
        return None
    return v


def report(name: str, records: list[dict], rule: tuple[float, ...]) -> None:
    """Per variant: best-path-fit candidate correct, success and false rate of ``rule``."""
    n = len(records)
    for variant in VARIANTS:
        best_ok = sum(bool(r["candidates"]) and _ok(r["candidates"][0][variant])
                      for r in records)
        acc = right = 0
        for r in records:
            v = decide(r["candidates"], variant, *rule)
            if v is not None:
                acc += 1
                right += _ok(v)
        ms = [r["candidates"][0][variant]["cpu_ms"] for r in records if r["candidates"]]
        print(f"{name:>14} {variant:>5}: best correct {best_ok / n:.3f}, success "
              f"{right / n:.3f}, false {(acc - right) / max(acc, 1):.3f} ({acc} accepted), "
              f"settle median {sorted(ms)[len(ms) // 2]:.1f} ms CPU")


def figure(log: str, index: int, path_png: str, every: int = 10, history: float = 16.0,
           history_scans: int = 20) -> None:
    """One query's readings on the map at the path's best pose and at that pose settled by the
    scan (``python experiments/localise_drift.py LOG --figure SCAN PNG``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mcsmatch.cli.localise import load_scans
    from mcsmatch.localisation import GlobalMap, LocaliseParams, Localiser, recent_path
    from mcsmatch.pose import pose_error

    scans = load_scans(log)
    gmap = GlobalMap.from_scans(scans, every=every)
    in_map = {p.scan_index for p in gmap.places}
    i = next(k for k, s in enumerate(scans) if s.index == index)
    q = scans[i]
    path = recent_path(scans, i, history, max_scans=history_scans,
                       skip=lambda k: scans[k].index in in_map)
    loc = Localiser(gmap, "single", LocaliseParams(history=history, history_scans=history_scans))
    feats = loc.features(q)
    cands, _ = loc.candidates(feats, history=[(loc.features(h), T) for h, T in path])
    pts = feats.oriented.scan_points
    T_path = cands[0].T_world_query
    T_set, _ = loc.settle(T_path, pts)
    mp = gmap.world.oriented.scan_points
    c = q.true_pose
    near = (np.abs(mp[:, 0] - c.x) < 9) & (np.abs(mp[:, 1] - c.y) < 9)
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.5))
    for ax, T, what in ((axes[0], T_path, "the path's best pose"),
                        (axes[1], T_set, "settled by the scan's own readings")):
        d, a = pose_error(T, q.true_pose)
        f = float(gmap.fits([T], pts)[0])
        w = T.apply(pts)
        ax.plot(mp[near, 0], mp[near, 1], ".", ms=1, color="0.6", label="map readings")
        ax.plot(w[:, 0], w[:, 1], ".", ms=2.5, color="tab:red" if a > 0.2 or d > 0.5
                else "tab:green", label=f"scan {index}'s readings")
        ax.plot([T.x], [T.y], "k^", ms=7, label="pose")
        ax.set_title(f"{what}\n{d:.2f} m, {a:.2f} rad from the corrected pose; scan fit "
                     f"{f:.2f}", fontsize=10)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.legend(loc="lower left", fontsize=8)
    axes[0].set_ylabel("y (m)")
    fig.suptitle(f"{Path(log).name}: query {index} with {len(path)} scans of path", fontsize=11)
    fig.tight_layout()
    fig.savefig(path_png, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    from mcsmatch.cli.localise import experiment_parser

    ap = experiment_parser(__doc__.splitlines()[0], out="results/localise_drift")
    ap.add_argument("--history", type=float, default=16.0,
                    help="metres of recent path joining each query (default 16, LocaliseParams)")
    ap.add_argument("--history-scans", type=int, default=20,
                    help="at most this many earlier scans join (default 20, LocaliseParams)")
    ap.add_argument("--rule", nargs=5, type=float, default=(0.3, 0.0, 0.9, 0.85, 0.5),
                    metavar=("MIN_FIT", "MIN_SCORE", "RATIO", "SCORED_RATIO", "MARGIN"),
                    help="LocaliseParams path_min_fit, min_score, path_ambiguity_ratio, "
                    "path_scored_ratio, path_score_margin (default: the defaults)")
    ap.add_argument("--figure", nargs=2, metavar=("SCAN", "PNG"),
                    help="draw query SCAN of the first log at the path's pose and settled "
                    "(default: no figure)")
    a = ap.parse_args(argv)
    if a.figure:
        figure(a.logs[0], int(a.figure[0]), a.figure[1], a.map_every, a.history,
               a.history_scans)
        return 0
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    for log in a.logs:
        name = Path(log).name.split(".")[0]
        f = out / f"{name}_drift.json"
        if a.from_json:
            recs = json.loads(f.read_text())
        else:
            print(f"localising {log} ...", file=sys.stderr, flush=True)
            recs = collect(log, a.map_every, a.history, a.history_scans)
            f.write_text(json.dumps(recs))
        report(name, recs, tuple(a.rule))
    return 0


if __name__ == "__main__":
    sys.exit(main())
