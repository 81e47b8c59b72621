"""``mcsmatch localise LOG --map-every K``: global localisation (the kidnapped robot).

Builds a global map from every ``K``-th scan of LOG at its corrected pose (or loads one saved
with ``--save-map``), localises every other scan against the whole map with no prior pose, and
judges each answer by the scan's corrected pose (correct within 0.5 m and 0.2 rad). Each query
brings the scans of its last ``--history`` metres of odometry path (default 16; 0: the scan
alone; the map's own scans are left out): the path picks the place, and the pose is settled by
the query scan's own readings (``LocaliseParams.settle_turn``); the contending poses are judged
on ``--far-history`` metres of path (default 48), fitted piecewise. With
``--json``: one JSON object per matcher, one per line, with the keys ``matcher``, ``log``,
``queries``, ``map_places``, ``localised``, ``correct``, ``success_rate``, ``false_rate``,
``median_ms``, ``p95_ms`` (and ``single_correspondence``). ``--out DIR`` writes the per-query
records (``localise.json``) and two figures: success against distance to the nearest map place,
and the map with the localised poses. Library: :mod:`mcsmatch.localisation`.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from ._common import add_max_scans_argument, add_source_arguments, executor_for, load_scans

#: ``load_scans`` (a log, a folder or ``sim[:SEED]`` as ``mcsmatch localise`` reads it) and
#: ``executor_for`` (the worker pool of ``--jobs``) are public here for the experiment scripts.
__all__ = ["register", "run", "load_scans", "executor_for", "experiment_parser"]


def register(sub) -> None:
    p = sub.add_parser(
        "localise", help="global localisation of every scan of a log in a map of the same log",
        description="Build a global map from every K-th scan of LOG (a CARMEN log with "
        "corrected poses, or 'sim[:SEED]') and localise every other scan in it with no prior "
        "pose. With --json: one JSON object per matcher, one per line.")
    p.add_argument("log")
    add_source_arguments(p)
    p.add_argument("--map-every", type=int, default=10, metavar="K",
                   help="map places: every K-th scan (default 10)")
    p.add_argument("--map", default=None, metavar="PATH",
                   help="load the map from PATH (.npz saved with --save-map) instead")
    p.add_argument("--save-map", default=None, metavar="PATH", help="save the map (.npz)")
    p.add_argument("--matcher", default="single",
                   help="single, mcs, triad, or all (default single)")
    p.add_argument("--history", type=float, default=None, metavar="METRES",
                   help="scans of the robot's recent path (odometry) that join each query, "
                   "in metres of path (default: LocaliseParams().history; 0: the scan alone)")
    p.add_argument("--far-history", type=float, default=None, metavar="METRES",
                   help="metres of path on which the contending poses are judged, fitted "
                   "piecewise (default: LocaliseParams().far_history; 0: never)")
    add_max_scans_argument(p)
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--json", action="store_true", help="one JSON object per matcher per line")
    p.add_argument("--out", default=None, help="write localise.json and the figures here")
    p.add_argument("--progress", action="store_true",
                   help="show progress on stderr even when it is not a terminal")
    p.set_defaults(run=run)


def experiment_parser(description: str, *, out: str | None = None):
    """The command line the localisation experiments (``experiments/localise_*.py``) share:
    ``logs`` (CARMEN logs with corrected poses) and ``--map-every K`` (default 10, as
    ``mcsmatch localise``); with ``out``, also ``--out DIR`` (the folder of the per-query
    records, default ``out``) and ``--from-json`` (re-read them instead of computing them).
    Returns the :class:`argparse.ArgumentParser`, for the script's own options."""
    import argparse

    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("logs", nargs="+", help="CARMEN logs with corrected poses (*-corrected.log.gz)")
    ap.add_argument("--map-every", type=int, default=10,
                    help="map places: every K-th scan (default 10, as mcsmatch localise)")
    if out is not None:
        ap.add_argument("--out", default=out,
                        help=f"folder of the per-query records (default {out})")
        ap.add_argument("--from-json", action="store_true",
                        help="re-read the records in --out (default off: compute them)")
    return ap


def run(args) -> int:
    from ..errors import MCSMatchError
    from ..localisation import LOCALISE_MATCHERS, GlobalMap, LocaliseParams, evaluate_localisation
    from ._common import Progress, load_scans_from_args

    names = list(LOCALISE_MATCHERS) if args.matcher == "all" else [
        s.strip() for s in args.matcher.split(",") if s.strip()]
    for name in names:
        if name not in LOCALISE_MATCHERS:
            raise MCSMatchError(f"unknown matcher {name!r} for localise; choose from "
                                f"{', '.join(LOCALISE_MATCHERS)} or all")
    if args.map_every < 1:
        raise MCSMatchError(f"--map-every must be at least 1, got {args.map_every}")
    overrides = {k: v for k, v in (("history", args.history),
                                   ("far_history", args.far_history)) if v is not None}
    try:
        params = LocaliseParams(**overrides)
    except ValueError as exc:
        raise MCSMatchError(str(exc)) from exc
    scans = load_scans_from_args(args)  # checks --max-scans first
    if len(scans) < 2:
        raise MCSMatchError(f"{args.log}: need at least 2 scans, got {len(scans)}")
    if any(s.true_pose is None for s in scans):
        raise MCSMatchError(f"{args.log}: every scan needs a corrected pose (a *-corrected "
                            "log or the simulator) to build the map and judge the answers")
    gmap = GlobalMap.load(args.map) if args.map else GlobalMap.from_scans(
        scans, every=args.map_every)
    if args.save_map:
        gmap.save(args.save_map)
    with executor_for(args.jobs) as ex:
        progress = Progress(f"localise {Path(args.log).name}", stream=sys.stderr,
                            force=args.progress)
        out = evaluate_localisation(scans, every=args.map_every, matchers=names, executor=ex,
                                    jobs=args.jobs, log=Path(args.log).name, gmap=gmap,
                                    params=params,
                                    progress=progress)
    if args.out:
        folder = Path(args.out)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "localise.json").write_text(json.dumps(_no_nan(out), indent=1))
        _figures(out, gmap, folder)
    for summary in out["results"]:
        if args.json:
            print(json.dumps(_no_nan(summary)))
        elif not summary["queries"]:
            print(f"{summary['matcher']:>6}: 0 queries (every scan is a map place: a larger "
                  "--map-every or a longer log)")
        else:
            print(f"{summary['matcher']:>6}: {summary['correct']}/{summary['queries']} correct "
                  f"({100 * summary['success_rate']:.1f} %), {summary['localised']} localised, "
                  f"false rate {100 * summary['false_rate']:.2f} %, median "
                  f"{summary['median_ms']:.1f} ms, p95 {summary['p95_ms']:.1f} ms "
                  f"({summary['map_places']} map places)")
            if summary["history_m"] > 0 and summary["with_path"] < summary["queries"]:
                print(f"        {summary['queries'] - summary['with_path']} queries had no "
                      "recent path (no odometry before them): localised from the scan alone, "
                      f"accepted only at a map fit of {params.nopath_min_fit:g} "
                      "(LocaliseParams.nopath_min_fit)")
    sys.stdout.flush()
    return 0


def _no_nan(value):
    """``value`` with every NaN or infinite float as None (JSON has no NaN: strict parsers
    reject it)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _no_nan(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_no_nan(v) for v in value]
    return value


def _figures(out, gmap, folder: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")  # the CLI draws to files (the library never calls this)
    import matplotlib.pyplot as plt
    import numpy as np

    from ..localisation import plot_localisation_map, plot_success_vs_distance

    fig, ax = plt.subplots(figsize=(6, 4))
    plot_success_vs_distance(out, ax)
    fig.tight_layout()
    fig.savefig(folder / "localise_success_vs_distance.png", dpi=120)
    plt.close(fig)
    span = np.ptp(gmap.positions, axis=0) + 10.0  # the places' extent, plus the walls around
    size = (7.0, float(np.clip(7.0 * span[1] / span[0], 3.5, 9.0)))  # follow the map's shape
    for name in out["records"]:
        fig, ax = plt.subplots(figsize=size)
        plot_localisation_map(out, gmap, name, ax)
        fig.tight_layout()
        fig.savefig(folder / f"localise_map_{name}.png", dpi=120)
        plt.close(fig)
