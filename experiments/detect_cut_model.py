"""Cut an object model out of one scan and save it as a model database (issue 11 item 5).

Issue 11 says the models may be "cut out of a real scan". This takes the readings of scan
``--scan K`` (its index in LOG, or in the simulated run for ``sim:SEED``) within ``--radius``
of ``--at X Y`` (the sensor frame, metres), contiguous in beam order (the longest run of such
readings), makes the box they outline (:func:`mcsmatch.objects.model_from_readings`: two faces
seen across a corner) and saves it, alone or beside the built-in models (``--with-default``),
as a database for ``mcsmatch detect LOG --models DB``. ``--plot PNG`` draws the readings and
the model at its fitted pose.

    python experiments/detect_cut_model.py sim:3 --scan 40 --at 2.1 -0.6 --name box --out db.json
"""

from __future__ import annotations

import argparse
import math


def cut(scans, k: int, at: tuple[float, float], radius: float, name: str):
    """``(model, readings, detection)``: the model cut from scan ``k`` and the detector's
    candidate of it nearest ``at`` in that scan (None when it keeps none there)."""
    import numpy as np

    from mcsmatch.detection import detect_objects
    from mcsmatch.errors import MCSMatchError
    from mcsmatch.objects import ModelDatabase, model_from_readings

    if not 0 <= k < len(scans):
        raise MCSMatchError(f"--scan {k}: the log has scans 0-{len(scans) - 1}")
    scan = scans[k]
    pts = scan.points()
    near = np.hypot(pts[:, 0] - at[0], pts[:, 1] - at[1]) <= radius
    # the longest run of consecutive beams near the point: one object's readings in beam order
    best, run = (0, 0), None
    for i, ok in enumerate([*near.tolist(), False]):
        if ok and run is None:
            run = i
        elif not ok and run is not None:
            if i - run > best[1] - best[0]:
                best = (run, i)
            run = None
    readings = pts[best[0]:best[1]]
    model = model_from_readings(readings, name)
    found = detect_objects(scan, ModelDatabase((model,)), min_score=-math.inf)
    there = [d for d in found if math.hypot(d.pose.x - at[0], d.pose.y - at[1]) <= radius]
    return model, readings, (there[0] if there else None)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("log", help="a scan source, or sim[:SEED]")
    p.add_argument("--scan", type=int, required=True,
                   help="index of the scan to cut the model from (0-based; required)")
    p.add_argument("--at", type=float, nargs=2, required=True, metavar=("X", "Y"),
                   help="sensor-frame point (m) on the object (required)")
    p.add_argument("--radius", type=float, default=0.4,
                   help="readings within this (m) of --at are the object's (default 0.4)")
    p.add_argument("--name", required=True, help="the new model's name (required)")
    p.add_argument("--out", required=True, help="the database (JSON) to write (required)")
    p.add_argument("--with-default", action="store_true",
                   help="save the built-in models beside it (default: the cut model only)")
    p.add_argument("--plot", default=None,
                   help="PNG of the readings, the cut outline and the detection (default: none)")
    args = p.parse_args(argv)

    from mcsmatch.cli.detect import sim_seed
    from mcsmatch.objects import ModelDatabase, default_database

    seed = sim_seed(args.log)
    if seed is not None:
        from mcsmatch.simulator import object_world, simulate_run

        scans = simulate_run(seed=seed, world=object_world(seed=seed),
                             n_scans=args.scan + 1).scans
    else:
        from mcsmatch.cli._common import load_scans

        scans = load_scans(args.log)
    model, readings, det = cut(scans, args.scan, tuple(args.at), args.radius, args.name)
    models = (model, *(m for m in default_database() if m.name != model.name)) \
        if args.with_default else (model,)
    ModelDatabase(models).save(args.out)
    where = ("the detector keeps no candidate of it there" if det is None else
             f"the detector's candidate there at {det.pose.x:.2f} {det.pose.y:.2f} "
             f"{det.pose.theta:.2f}, score {det.score:.1f} ({det.evidence.hits} hits)")
    print(f"{args.name}: {model.description}, symmetry {model.symmetry}, from "
          f"{readings.shape[0]} readings of scan {args.scan}; {where}; saved {args.out}")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        scan = scans[args.scan]
        pts = scan.points()
        fig, ax = plt.subplots(figsize=(6, 6))
        ax.plot(pts[:, 0], pts[:, 1], ".", ms=2, color="0.5", label="readings")
        ax.plot(readings[:, 0], readings[:, 1], ".", ms=5, color="k", label="cut readings")
        for i, part in enumerate(model.outline_parts(det.pose) if det else ()):
            ax.plot(part[:, 0], part[:, 1], "-", color="tab:red", lw=1.5,
                    label=None if i else f"{args.name} ({model.description}), "
                    f"score {det.score:.1f}")
        ax.set_xlim(args.at[0] - 2, args.at[0] + 2)
        ax.set_ylim(args.at[1] - 2, args.at[1] + 2)
        ax.set_aspect("equal")
        ax.legend(fontsize=7, loc="lower left")
        ax.set_title(f"{args.log} scan {args.scan}: the model cut out", fontsize=9)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
        plt.close(fig)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
