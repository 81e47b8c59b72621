"""Look further back when the answer is ambiguous (issue 11, ACES and CSAIL).

For every query of a log (map: every ``--map-every``-th scan; the query's recent path joined
as in ``mcsmatch localise``), the localiser's own decision is recorded, and then its distinct
candidate poses (more than 1 m / 0.2 rad apart, best path fit first, at most ``--keep``) are
judged on a **longer path** (``--far`` metres of odometry, at most ``--far-scans`` scans, the
map's scans left out), fitted piecewise (:meth:`mcsmatch.localisation.Localiser.chain_fits`:
pieces of ``LocaliseParams.far_segment`` metres, each settled from where the one after it
left off, so the odometry's drift does not add up). Per candidate the record holds its pose
error, path fit, the scan's own fit at its settled pose, its sensor-model score and the
piecewise fits over the longer path (``chain``) and over the recent path (``chain_near``). The
records
(``DIR/LOG_far.json``) were read by the rule search reported in
:attr:`mcsmatch.localisation.LocaliseParams.far_history`; ``--rule`` prints the outcome of
that rule for contender ratio, ambiguity ratio and minimum fit.

    python experiments/localise_far.py LOG [LOG ...] --out DIR
    python experiments/localise_far.py LOG [LOG ...] --out DIR --from-json --rule 0.85 0.9 0.3
    python experiments/localise_far.py LOG --figure SCAN PNG
    python experiments/localise_far.py LOG --keep 8 --truth --out DIR   # the truth's fits too
    python experiments/localise_far.py LOG --figure SCAN PNG --shifted   # the second search

``--truth`` adds, per query, the scan's fit, the sensor-model score, the path's fit and the
piecewise fit over the longer path **at the corrected pose** (diagnosis only, no rule reads
it): how the rejected CSAIL queries were found to have the truth 0.5-3.2 m along the corridor
from every contender while fitting the longer path better than any of them
(:attr:`mcsmatch.localisation.LocaliseParams.far_shift`).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from mcsmatch.cli.localise import experiment_parser, load_scans
from mcsmatch.localisation import (
    GlobalMap,
    LocaliseParams,
    Localiser,
    distinct_candidates,
    path_pieces,
    query_paths,
    recent_path,
)
from mcsmatch.pose import pose_error
from mcsmatch.scoring import RangeImage


def collect(log: str, every: int, far: float, far_scans: int, keep: int, truth: bool = False
            ) -> list[dict]:
    scans = load_scans(log)
    gmap = GlobalMap.from_scans(scans, every=every)
    p = LocaliseParams()
    loc = Localiser(gmap, "single", p)
    in_map = {pl.scan_index for pl in gmap.places}
    where = {s.index: i for i, s in enumerate(scans)}
    out = []
    queries = query_paths(scans, gmap, p.history, max_scans=p.history_scans)
    for j, (q, path) in enumerate(queries):
        if j % 100 == 0:
            print(f"  {j}/{len(queries)}", file=sys.stderr, flush=True)
        longp = recent_path(scans, where[q.index], far, max_scans=far_scans,
                            skip=lambda k: scans[k].index in in_map)
        res = loc.localise(q, path)  # the path's rules alone
        res_far = loc.localise(q, path, longp)  # judged on the longer path
        feats = loc.features(q)
        cands, _ = loc.candidates(feats, history=[(loc.features(h), T) for h, T in path])
        img = RangeImage(q)
        pts = feats.oriented.scan_points
        kept = distinct_candidates(cands, keep)
        rows = []
        chains = loc.chain_fits([c.T_world_query for c in kept], longp)
        chains_near = loc.chain_fits([c.T_world_query for c in kept], path)
        for c, chain, chain_near in zip(kept, chains, chains_near, strict=True):
            T_s, f_s = loc.settle(c.T_world_query, pts, turn=p.settle_turn)
            score, _ = loc.score_pose(T_s, img)
            d, a = pose_error(T_s, q.true_pose)
            d0, a0 = pose_error(c.T_world_query, q.true_pose)
            rows.append({"fit": c.fit, "scan_fit": f_s, "score": score, "error_m": d,
                         "error_rad": a, "path_error_m": d0, "path_error_rad": a0,
                         "chain": chain, "chain_near": chain_near,
                         "pose": list(T_s.as_xytheta())})
        rec = {"scan": q.index, "path_scans": len(path), "far_scans": len(longp),
               "accepted": res.accepted, "reason": res.reason, "candidates": rows}
        if truth:  # diagnosis only: the corrected pose judged the same way
            T_t = q.true_pose
            rec["truth"] = {"scan_fit": float(gmap.fits([T_t], pts)[0]),
                            "score": loc.score_pose(T_t, img)[0],
                            "chain": loc.chain_fits([T_t], longp)[0],
                            "fit": float(gmap.fits([T_t], loc.path_points(
                                pts, [(loc.features(h), T) for h, T in path]))[0])}
        if res.T_world_query is not None:
            d, a = pose_error(res.T_world_query, q.true_pose)
            rec["correct"] = bool(res.accepted and d <= 0.5 and a <= 0.2)
            rec["answer_ok"] = bool(d <= 0.5 and a <= 0.2)
        rec["far_accepted"] = res_far.accepted
        rec["far_reason"] = res_far.reason
        if res_far.T_world_query is not None:
            d, a = pose_error(res_far.T_world_query, q.true_pose)
            rec["far_correct"] = bool(res_far.accepted and d <= 0.5 and a <= 0.2)
        out.append(rec)
    return out


def _ok(c: dict) -> bool:
    return c["error_m"] <= 0.5 and c["error_rad"] <= 0.2


def apply_rule(recs: list[dict], contender: float, ratio: float, min_fit: float
               ) -> tuple[float, float]:
    """Success and false rate when every query with a longer path is judged on it (the rule of
    :meth:`mcsmatch.localisation.Localiser.localise` with ``far``), the others as recorded."""
    acc = right = 0
    for r in recs:
        cs = r["candidates"]
        if r["far_scans"] > r["path_scans"] and cs:
            cont = sorted((c for c in cs if c["fit"] >= contender * cs[0]["fit"]),
                          key=lambda c: -(c["chain"][0] if c["chain"][0] is not None else -1))
            w = cont[0]
            f = w["chain"][0] if w["chain"][0] is not None else float("nan")
            second = cont[1]["chain"][0] if len(cont) > 1 else float("nan")
            good = f >= min_fit and w["score"] >= 0 and not second >= ratio * f
            acc += good
            right += good and _ok(w)
        else:
            acc += r["accepted"]
            right += r.get("correct", False)
    return right / len(recs), (acc - right) / max(acc, 1)


def figure(log: str, index: int, path_png: str, every: int = 10, shifted: bool = False
           ) -> None:
    """One query's longer path fitted piecewise at the answer and at the runner-up contender
    (``python experiments/localise_far.py LOG --figure SCAN PNG``); with ``shifted``
    (``--shifted``), at the best contender and at the second search's best shifted pose
    (:meth:`mcsmatch.localisation.Localiser.shifted_contenders`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    scans = load_scans(log)
    gmap = GlobalMap.from_scans(scans, every=every)
    in_map = {pl.scan_index for pl in gmap.places}
    i = next(k for k, s in enumerate(scans) if s.index == index)
    p = LocaliseParams()

    def skip(k: int) -> bool:
        return scans[k].index in in_map

    path = recent_path(scans, i, p.history, max_scans=p.history_scans, skip=skip)
    far = recent_path(scans, i, p.far_history, max_scans=p.far_history_scans, skip=skip)
    loc = Localiser(gmap, "single", p)
    cands, _ = loc.candidates(loc.features(scans[i]),
                              history=[(loc.features(h), T) for h, T in path])
    kept = distinct_candidates(cands, p.far_candidates)
    cont = [c for c in kept if c.fit >= p.path_scored_ratio * kept[0].fit]
    n0 = len(cont)
    if shifted:
        more = loc.shifted_contenders(cont, far)
        cont = cont + [c for c, _ in more]
    chains = loc.chain_fits([c.T_world_query for c in cont], far)
    order = sorted(range(len(cont)), key=lambda k: -chains[k][0])[:2]
    if shifted and more:  # the best contender and the best shifted pose
        order = [max(range(n0), key=lambda k: chains[k][0]),
                 max(range(n0, len(cont)), key=lambda k: chains[k][0])]
    groups = path_pieces(far, p.far_segment)  # the pieces chain_fits fitted
    mp = gmap.world.oriented.scan_points
    fig, axes = plt.subplots(1, len(order), figsize=(6 * len(order), 6.6), squeeze=False)
    for ax, k in zip(axes[0], order, strict=True):
        c = cont[k]
        fit, pieces = chains[k]
        ax.plot(mp[::2, 0], mp[::2, 1], ",", color="0.6")
        colours = plt.cm.viridis(np.linspace(0, 1, max(len(pieces), 1)))
        for g, (_, f_g, W), col in zip(groups, pieces, colours, strict=False):
            A_inv = g[0][1].inv()
            pts = np.concatenate([(A_inv @ T).apply(s.points()) for s, T in g])
            w = W.apply(pts[::3])
            ax.plot(w[:, 0], w[:, 1], ".", ms=1.5, color=col)
            ax.annotate(f"{f_g:.2f}", (W.x, W.y), fontsize=8, color="k")
        d, a = pose_error(c.T_world_query, scans[i].true_pose)
        ax.plot([c.T_world_query.x], [c.T_world_query.y], "r^", ms=9)
        kind = "second search's shifted pose" if k >= n0 else "contender"
        ax.set_title(f"{kind} {d:.1f} m, {a:.2f} rad from the corrected pose\n16 m path fit "
                     f"{c.fit:.2f}; {len(far)} scans fitted piecewise {fit:.2f}", fontsize=10)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
    axes[0][0].set_ylabel("y (m)")
    fig.suptitle(f"{Path(log).name}: query {index} (red triangle), its last "
                 f"{p.far_history:g} m of path in {p.far_segment:g} m pieces (colours, fit of "
                 "each at its newest scan)", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.savefig(path_png, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = experiment_parser(__doc__.splitlines()[0], out="results/localise_far")
    ap.add_argument("--far", type=float, default=48.0,
                    help="metres of the longer path (default 48, LocaliseParams.far_history)")
    ap.add_argument("--far-scans", type=int, default=60,
                    help="at most this many scans on it (default 60, far_history_scans)")
    ap.add_argument("--keep", type=int, default=4,
                    help="distinct candidates recorded per query (default 4, far_candidates)")
    ap.add_argument("--truth", action="store_true",
                    help="also record the corrected pose's fits (diagnosis, not for rules; default "
                    "off)")
    ap.add_argument("--rule", nargs=3, type=float, default=(0.85, 0.9, 0.3),
                    metavar=("CONTENDER", "RATIO", "MIN_FIT"),
                    help="path_scored_ratio, path_ambiguity_ratio, path_min_fit (default 0.85 0.9 "
                    "0.3: the defaults)")
    ap.add_argument("--figure", nargs=2, metavar=("SCAN", "PNG"),
                    help="draw query SCAN of the first log on its longer path (default: no "
                    "figure)")
    ap.add_argument("--shifted", action="store_true",
                    help="with --figure: the best contender beside the second search's best "
                    "shifted pose (default off)")
    a = ap.parse_args(argv)
    if a.figure:
        figure(a.logs[0], int(a.figure[0]), a.figure[1], a.map_every, a.shifted)
        return 0
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    for log in a.logs:
        name = Path(log).name.split(".")[0]
        f = out / f"{name}_far.json"
        if a.from_json:
            recs = json.loads(f.read_text())
        else:
            print(f"localising {log} ...", file=sys.stderr, flush=True)
            recs = collect(log, a.map_every, a.far, a.far_scans, a.keep, a.truth)
            f.write_text(json.dumps(recs, default=lambda o: list(o.as_xytheta())))
        base = (sum(r.get("correct", False) for r in recs) / len(recs),
                1 - sum(r.get("correct", False) for r in recs)
                / max(sum(r["accepted"] for r in recs), 1))
        s, fr = apply_rule(recs, *a.rule)
        print(f"{name}: path rules {base[0]:.3f} correct, {base[1]:.3f} false; judged on the "
              f"longer path {s:.3f}, {fr:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
