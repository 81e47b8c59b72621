"""Draw one simulated scan's detections and the explain records near a point (issue 11 item 5).

How a false positive or a miss of ``mcsmatch detect sim:SEED --every K`` was read: the scan
(index ``K * i`` of the run, the ``i``-th searched scan), the world's walls, circles, people
and objects around the sensor, every detection above ``--min-score`` and every explain record
within ``--radius`` of ``--at X Y`` (sensor frame) printed with its evidence.

    python experiments/detect_inspect.py --seed 14 --every 5 --scan 1 --at 2.7 0 --out f.png
"""

from __future__ import annotations

import argparse
import math


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, required=True, help="the simulator's seed (required)")
    p.add_argument("--every", type=int, default=5,
                   help="every K-th scan of the run is searched (default 5)")
    p.add_argument("--scan", type=int, required=True,
                   help="index among the searched scans (required)")
    p.add_argument("--at", type=float, nargs=2, default=None, metavar=("X", "Y"),
                   help="sensor-frame point whose explain records are printed (default: none)")
    p.add_argument("--radius", type=float, default=0.6,
                   help="explain records within this (m) of --at are printed (default 0.6)")
    p.add_argument("--min-score", type=float, default=8.0,
                   help="detections from this score (nats) are printed (default 8)")
    p.add_argument("--span", type=float, default=4.0,
                   help="half width of the view (m; default 4)")
    p.add_argument("--out", default=None, help="PNG to draw (default: none)")
    args = p.parse_args(argv)

    from mcsmatch.detection import detect_objects
    from mcsmatch.objects import default_database
    from mcsmatch.simulator import object_world, simulate_run, visible_objects

    db = default_database()
    world = object_world(seed=args.seed)
    n = args.scan * args.every + 1
    scan = simulate_run(seed=args.seed, world=world, n_scans=n).scans[args.scan * args.every]
    explain: list = []
    dets = detect_objects(scan, db, min_score=-math.inf, explain=explain)
    truth = visible_objects(world, scan.true_pose, time=scan.timestamp)
    print(f"scan {scan.index}: true pose {scan.true_pose}")
    for t in truth:
        if t["beams"]:
            print(f"  true {t['name']:7s} at {t['pose'].x:6.2f} {t['pose'].y:6.2f} "
                  f"{t['pose'].theta:6.2f}  beams {t['beams']}")
    for d in dets:
        if d.score >= args.min_score:
            print(f"  detected {d.model:7s} at {d.pose.x:6.2f} {d.pose.y:6.2f} "
                  f"{d.pose.theta:6.2f} score {d.score:6.2f}  {d.evidence}")
    if args.at is not None:
        ax_, ay_ = args.at
        for r in sorted(explain, key=lambda r: -r["evidence"].score):
            P = r["pose"]
            if math.hypot(P.x - ax_, P.y - ay_) <= args.radius:
                print(f"  explain {r['model']:7s} g{r['group']:6d} at {P.x:6.2f} {P.y:6.2f} "
                      f"{P.theta:6.2f}: {r['verdict']}  {r['evidence']}")
    if args.out:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import numpy as np

        inv = scan.true_pose.inv()
        fig, ax = plt.subplots(figsize=(8, 8))
        for a, b in world.walls:
            pa, pb = inv.apply(np.array([a, b]))
            ax.plot([pa[0], pb[0]], [pa[1], pb[1]], color="0.6", lw=1)
        for x, y, r in world.circles:
            c = inv.apply(np.array([[x, y]]))[0]
            ax.add_patch(plt.Circle(c, r, fill=False, color="0.6"))
        for x, y, r in world.people_at(scan.timestamp):
            c = inv.apply(np.array([[x, y]]))[0]
            ax.add_patch(plt.Circle(c, r, fill=False, color="tab:purple", lw=1.5))
        pts = scan.points() if callable(getattr(scan, "points", None)) else None
        if pts is None:
            a = scan.angles
            pts = np.column_stack([scan.ranges * np.cos(a), scan.ranges * np.sin(a)])
        ax.plot(pts[:, 0], pts[:, 1], ".", ms=3, color="k")
        for d in dets:
            if d.score < args.min_score:
                continue
            o = db[d.model].outline(0.01)
            q = d.pose.apply(o)
            ax.plot(q[:, 0], q[:, 1], ".", ms=1, color="tab:red")
            ax.annotate(f"{d.model} {d.score:.1f}", (d.pose.x, d.pose.y), color="tab:red",
                        fontsize=8)
        if args.at is not None:       # the candidates near --at, with the check that dropped them
            shown = 0
            for r in sorted(explain, key=lambda r: -r["evidence"].score):
                P = r["pose"]
                if (math.hypot(P.x - args.at[0], P.y - args.at[1]) > args.radius
                        or r["evidence"].score < args.min_score or shown >= 2
                        or r["verdict"] == "candidate"):     # drawn in red if reported
                    continue
                shown += 1
                q = P.apply(db[r["model"]].outline(0.01))
                ax.plot(q[:, 0], q[:, 1], ".", ms=1, color="tab:orange")
                ax.annotate(f"{r['model']} {r['evidence'].score:.1f}: {r['verdict']}",
                            (P.x - 0.1 * args.span, P.y + 0.12 * args.span * shown),
                            color="tab:orange", fontsize=8)   # above the outlines
        for t in truth:
            if t["beams"]:
                q = t["pose"].apply(db[t["name"]].outline(0.01))
                ax.plot(q[:, 0], q[:, 1], ".", ms=1, color="tab:green")
        ax.plot([0], [0], "b^")
        c = args.at if args.at is not None else (0.0, 0.0)
        ax.set_xlim(c[0] - args.span, c[0] + args.span)
        ax.set_ylim(c[1] - args.span, c[1] + args.span)
        ax.set_aspect("equal")
        ax.set_title(f"seed {args.seed}, scan {scan.index}: readings (black), world (grey), "
                     "detections (red),\ncandidates dropped near the point (orange), truth "
                     "(green), people (purple)", fontsize=8)
        fig.tight_layout()
        fig.savefig(args.out, dpi=110)
        plt.close(fig)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
