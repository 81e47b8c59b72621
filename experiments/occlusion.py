"""Occlusion: global localisation success against the fraction of the scan left visible.

Claim (issue 11 item 4): with three quarters of the scan masked, the single-correspondence
matcher (``single``) localises clearly more scans than ``triad`` and ``mcs``, because one
distinctive structure (a corner, a door jamb, a wall segment) is enough for it while the others
need three features; with the full scan it is not worse than ``mcs``.

Set-up, for each matcher and each visible fraction (1, 3/4, 1/2, 1/4):

* **real**: the Intel log (``../shared/datasets/carmen/intel-corrected.log.gz``), a global map of
  every 10th scan at its corrected pose, queries every ``--query-step``-th other scan with all
  but one random contiguous sector of beams masked (:func:`mcsmatch.localisation.mask_scan`);
* **sim**: the simulated corridor (``simulate_run(seed=0)``, 3 people), the map likewise; the
  queries re-rendered at their true poses in the same corridor with ``--people`` people walking
  through (:func:`mcsmatch.simulator.corridor_world`), then masked the same way.

A query is localised correctly within 0.5 m and 0.2 rad of its true pose
(:func:`mcsmatch.localisation.evaluate_localisation`). The raw results go to
``OUT/occlusion.json`` and the figure, drawn from that file, to ``OUT/occlusion.png``::

    python experiments/occlusion.py --out results/occlusion [--jobs 2]
    python experiments/occlusion.py --plot-only --out results/occlusion
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
INTEL = ROOT.parent / "shared" / "datasets" / "carmen" / "intel-corrected.log.gz"
FRACTIONS = (1.0, 0.75, 0.5, 0.25)
MATCHERS = ("single", "mcs", "triad")


def _queries(scans, every, step, fraction, seed, rerender=None):
    from mcsmatch.localisation import mask_scan

    out = []
    for i, s in enumerate(scans):
        if i % every == 0:
            out.append(s)
            continue
        if (i % every) % step != 1 % step:
            continue
        q = rerender(s) if rerender is not None else s
        out.append(mask_scan(q, fraction, rng=seed * 100003 + i))
    return out


def run(args) -> dict:
    import numpy as np

    from mcsmatch.cli.localise import executor_for
    from mcsmatch.io.carmen import read_carmen
    from mcsmatch.localisation import GlobalMap, LocaliseParams, evaluate_localisation
    from mcsmatch.simulator import corridor_world, render_scan, simulate_run

    datasets = {}
    if INTEL.exists() and "real" in args.data:
        datasets["real: Intel"] = (read_carmen(INTEL).scans, None)
    if "sim" in args.data:
        run_ = simulate_run(seed=0)
        crowd = corridor_world(n_people=args.people, seed=7)
        rng = np.random.default_rng(11)

        def rerender(s, run_=run_, crowd=crowd, rng=rng):
            return render_scan(crowd, s.true_pose, run_.laser, time=s.timestamp, rng=rng,
                               index=s.index, odometry=s.odometry)

        datasets[f"sim: corridor, {args.people} people"] = (run_.scans, rerender)
    results = {"fractions": list(FRACTIONS), "matchers": list(MATCHERS), "every": args.every,
               "query_step": args.query_step, "data": {}}
    with executor_for(args.jobs) as ex:
        for label, (scans, rerender) in datasets.items():
            gmap = GlobalMap.from_scans(scans, every=args.every)
            rows = []
            for frac in FRACTIONS:
                t0 = time.time()
                qs = _queries(scans, args.every, args.query_step, frac, 1, rerender)
                # one masked scan per query, no recent path: the figure is about what a
                # single scan shows (LocaliseParams.history would bring unmasked scans)
                out = evaluate_localisation(qs, every=args.every, matchers=MATCHERS, gmap=gmap,
                                            executor=ex, jobs=args.jobs, log=label,
                                            params=LocaliseParams(history=0.0))
                for r in out["results"]:
                    rows.append({"fraction": frac, **r})
                    print(f"{label:32s} visible {frac:4.2f} {r['matcher']:>6}: "
                          f"{100 * r['success_rate']:5.1f} % correct, false "
                          f"{100 * r['false_rate']:4.1f} %, median {r['median_ms']:.0f} ms "
                          f"({time.time() - t0:.0f} s)", flush=True)
            results["data"][label] = rows
    return results


def plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {"single": "tab:green", "mcs": "tab:blue", "triad": "tab:orange"}
    labels = list(results["data"])
    fig, axes = plt.subplots(1, len(labels), figsize=(5.5 * len(labels), 4), squeeze=False)
    for ax, label in zip(axes[0], labels, strict=True):
        rows = results["data"][label]
        for m in results["matchers"]:
            pts = sorted((r["fraction"], r["success_rate"]) for r in rows if r["matcher"] == m)
            ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", color=colours.get(m),
                    label=m)
        ax.set_xlabel("fraction of the scan visible")
        ax.set_ylabel("correctly localised (0.5 m, 0.2 rad)")
        ax.set_ylim(0, 1.02)
        ax.invert_xaxis()
        ax.grid(alpha=0.3)
        ax.set_title(label)
        ax.legend()
    fig.suptitle(f"global localisation under occlusion (map every {results['every']} scans)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="results/occlusion",
                    help="folder of occlusion.json and the figure (default results/occlusion)")
    ap.add_argument("--every", type=int, default=10, help="map every K-th scan (default 10)")
    ap.add_argument("--query-step", type=int, default=3,
                    help="query the scans 1, 1+N, 1+2N, ... after each map scan (default 3; "
                    "N >= --every - 1 keeps one query per map interval)")
    ap.add_argument("--people", type=int, default=10, help="people in the sim queries (default 10)")
    ap.add_argument("--data", default="real,sim", help="real, sim or both (default real,sim: both)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    ap.add_argument("--plot-only", action="store_true",
                    help="re-plot OUT/occlusion.json (default off)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if not args.plot_only:
        results = run(args)
        (out / "occlusion.json").write_text(json.dumps(results, indent=1))
    results = json.loads((out / "occlusion.json").read_text())
    plot(results, out / "occlusion.png")
    print(f"wrote {out / 'occlusion.json'} and {out / 'occlusion.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
