"""Reproduce Figures 10-12 of Bailey et al. (§6) for every matcher, simulated and real.

Claim (§6, §8): matched relative poses concentrate inside the 0.4 m / 0.1 rad gate (Figure 10),
spread flat outside it (Figure 11), and false matches fall fast with the number of features
matched (Figure 12). Checked here for the triad matcher (§4) and the MCS matcher (§5):

* ``sim``: the simulated corridor with the paper's setup: six places spread evenly along the
  first of its two laps, every scan matched against every place, raw odometry gating;
* ``intel``, ``aces``, ``csail``: the SLAM-corrected CARMEN logs, places chosen automatically by
  distinctiveness every 4 m, odometry gate, 5 m odometry window (the ``mcsmatch evaluate``
  defaults).

For each dataset the raw data (``matches.csv``, ``summary.json``, ``config.json``) and the figures
are written to ``OUT/<dataset>/``; ``OUT/table.md`` gathers the headline numbers. Run::

    .venv/bin/python experiments/reproduce_figures.py --jobs 2            # every dataset
    .venv/bin/python experiments/reproduce_figures.py intel --jobs 2      # one
    .venv/bin/python experiments/reproduce_figures.py --gate anchored --jobs 2

``--gate anchored`` predicts from the last recognised place instead of the raw odometry
(:class:`mcsmatch.recognition.OdometryAnchor`); its results go to ``OUT/<dataset>-anchored/`` and
``OUT/table_anchored.md``. ``--map-poses true_pose`` gives the places the corrected poses (a
surveyed or SLAM-built map, as a robot would have after a mapping run): the anchored gate then
predicts across the loop closure from the map's geometry instead of the drifted odometry.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from mcsmatch.evaluation import evaluate_run, extract_all, resolve_matchers, write_results
from mcsmatch.recognition import TopologicalMap, choose_places, choose_places_evenly

DATASETS = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "carmen"
LOGS = {"intel": "intel-corrected.log.gz", "aces": "aces-corrected.log.gz",
        "csail": "csail-corrected.log.gz"}


def load(name: str):
    """A named data set (sim, intel, aces, csail) or any scan source (mcsmatch.io.open_scans)."""
    from mcsmatch.io import open_scans

    return open_scans(DATASETS / LOGS[name] if name in LOGS else name).scans


def run_one(name: str, out: Path, matchers: str, executor, spacing: float,
            gate: str = "odometry", map_poses: str = "odometry") -> list[dict]:
    t0 = time.perf_counter()
    scans = load(name)
    features = extract_all(scans, executor=executor)
    if name == "sim":
        # the default run is two laps of the corridor: six distinct places spread evenly over
        # the first lap (Figure 5); the second lap revisits them with drifted odometry
        idx, scores, window = choose_places_evenly(scans[: len(scans) // 2], 6), None, None
        selection = "six places evenly by distance along the first lap (Figure 5)"
    else:
        idx, scores = choose_places(scans, features, spacing=spacing, return_scores=True)
        window = 5.0
        selection = f"distinctive, one per {spacing:g} m"
    tmap = TopologicalMap.from_run(scans, idx, features=features, scores=scores,
                                   pose_source=map_poses,
                                   meta={"dataset": name, "selection": selection})
    evs = evaluate_run(scans, tmap, resolve_matchers(matchers), gate=gate, window=window,
                       features=features, executor=executor, log=name)
    wall = time.perf_counter() - t0
    config = {"dataset": name, "selection": selection, "window": window, "gate": gate,
              "map_poses": map_poses,
              "wall_seconds": wall, "command": " ".join(sys.argv)}
    tag = gate if map_poses == "odometry" else f"{gate}-surveyed"
    label = Path(name.rstrip("/")).name.split(".")[0].replace(":", "-") or "source"
    folder = out / (label if tag == "odometry" else f"{label}-{tag}")
    write_results(evs, folder, config, tmap=tmap, scans=scans)
    tmap.save(folder / "map.json.gz")
    rows = []
    for e in evs.values():
        s = e.summary()
        s["wall_seconds"] = wall
        s["log"] = name if tag == "odometry" else f"{name} ({tag})"
        rows.append(s)
    return rows


def table(rows: list[dict]) -> str:
    head = ("| data | matcher | scans | places | matches | accepted | precision | recall@1m | "
            "recall@2m | false % at 3/4/5/6/7+ features | median ms | p95 ms | run s |")
    lines = [head, "|" + "---|" * 13]
    for s in rows:
        fr = s["false_match_rate_by_features"]
        cnt = s["candidates_by_features"]
        seven = [k for k in fr if int(k) >= 7]
        n7 = sum(cnt[k] for k in seven)
        f7 = sum(fr[k] * cnt[k] for k in seven) / n7 if n7 else float("nan")
        parts = [f"{100 * fr[k]:.0f}" if k in fr else "-" for k in ("3", "4", "5", "6")]
        parts.append(f"{100 * f7:.0f}" if n7 else "-")

        def f(v):
            return "-" if v is None else f"{v:.3f}"

        lines.append(f"| {s['log']} | {s['matcher']} | {s['scans']} | {s['places']} | "
                     f"{s['matches_attempted']} | {s['accepted']} | {f(s['precision'])} | "
                     f"{f(s['recall_at_1m'])} | {f(s['recall_at_2m'])} | {'/'.join(parts)} | "
                     f"{s['median_match_ms']:.2f} | {s['p95_match_ms']:.2f} | "
                     f"{s['wall_seconds']:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("datasets", nargs="*", help="sim, intel, aces, csail, or any scan source: "
                    "a log, a ROS bag, sim:SEED (default: sim intel aces csail)")
    ap.add_argument("--matcher", default="all", help="matcher name, comma list or 'all'")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes")
    ap.add_argument("--spacing", type=float, default=4.0,
                    help="metres of path between places (choose_places)")
    ap.add_argument("--gate", default="odometry",
                    help="odometry (the paper's), anchored, none or mutual")
    ap.add_argument("--map-poses", default="odometry", choices=("odometry", "true_pose"),
                    help="place poses of the map: the run's odometry, or the corrected poses "
                    "(a surveyed / SLAM-built map)")
    ap.add_argument("--out", default="results/experiments/figures", help="folder of the figures")
    args = ap.parse_args(argv)
    args.datasets = args.datasets or ["sim", "intel", "aces", "csail"]
    bad = {d for d in args.datasets
           if d not in {"sim", *LOGS} and not d.startswith("sim:") and not Path(d).exists()}
    if bad:
        ap.error(f"unknown dataset(s) {sorted(bad)}; choose from sim, {', '.join(LOGS)} or give "
                 "a log / bag path")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ex = ProcessPoolExecutor(args.jobs) if args.jobs > 1 else None
    rows = []
    try:
        for name in args.datasets:
            if name in LOGS and not (DATASETS / LOGS[name]).exists():
                print(f"skipping {name}: {DATASETS / LOGS[name]} not found", file=sys.stderr)
                continue
            print(f"{name} ...", file=sys.stderr, flush=True)
            rows += run_one(name, out, args.matcher, ex, args.spacing, args.gate,
                            args.map_poses)
    finally:
        if ex is not None:
            ex.shutdown()
    suffix = "" if args.gate == "odometry" else f"_{args.gate}"
    suffix += "" if args.map_poses == "odometry" else "_surveyed"
    (out / f"table{suffix}.md").write_text(table(rows), encoding="utf-8")
    (out / f"summaries{suffix}.json").write_text(json.dumps(rows, indent=1), encoding="utf-8")
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
