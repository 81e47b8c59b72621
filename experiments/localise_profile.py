"""Where a global-localisation query spends its CPU time (issue 11: p95 under 50 ms per query).

Run::

    PYTHONPATH=. .venv/bin/python experiments/localise_profile.py LOG [--step 3] [--cprofile]
        [--json OUT]

``LOG`` is a name of ``../shared/datasets/carmen/`` (``csail``, ``aces``, ``intel``...). The map
and the queries are those of ``mcsmatch localise LOG`` (every 10th scan, the default
:class:`~mcsmatch.localisation.LocaliseParams`); every ``--step``-th query is localised in this
one process as :func:`~mcsmatch.localisation.evaluate_localisation` does (the earlier scans'
candidates computed first, untimed). Each query is localised once plainly (its ``cpu_ms``),
once with a CPU timer round each of the parts in ``TIMED`` (what the README quotes: the timers
add a few microseconds per call) and, with ``--cprofile``, once more under :mod:`cProfile` for
the finer parts in ``PARTS`` (the profiler inflates Python-heavy parts two- to threefold).
Printed: the median and p95 of ``cpu_ms``, and for all queries and for the slowest tenth the
mean CPU ms per query in each part (cumulative: a part includes what it calls, so parts
overlap where one calls another).
"""

from __future__ import annotations

import argparse
import cProfile
import functools
import json
import pstats
import sys
import time
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "datasets" / "carmen"

#: (label, class name, method name): the parts timed by CPU timers (``Localiser`` or ``GlobalMap``).
TIMED = [
    ("localise (whole)", "Localiser", "localise"),
    ("features of the query", "Localiser", "features"),
    ("candidates (pooled + ICP)", "Localiser", "candidates"),
    ("  the query's single hypotheses", "Localiser", "_compute_raw"),
    ("judged on the longer path: piecewise fits", "Localiser", "_chain"),
    ("settle", "Localiser", "settle"),
    ("score_pose (sensor model)", "Localiser", "score_pose"),
    ("ICP of many poses (refine_many, pieces)", "GlobalMap", "_refine_rows"),
    ("ICP of one pose (refine)", "GlobalMap", "refine"),
    ("map fits (fits_xyt)", "GlobalMap", "fits_xyt"),
]

#: (label, module file suffix, function name): the parts of a query under cProfile.
PARTS = [
    ("localise (whole)", "localisation.py", "localise"),
    ("features of the query", "localisation.py", "features"),
    ("candidates (pooled + ICP)", "localisation.py", "candidates"),
    ("  single hypotheses", "single.py", "hypotheses"),
    ("  quick fits + settle turns", "localisation.py", "fits"),
    ("  ICP of many poses", "localisation.py", "_refine_rows"),
    ("  ICP refine (one pose)", "localisation.py", "refine"),
    ("judge far (_judge_far)", "localisation.py", "_judge_far"),
    ("  piecewise fits (_chain)", "localisation.py", "_chain"),
    ("  settle", "localisation.py", "settle"),
    ("  count_verified", "single.py", "_count_verified"),
    ("score_pose (sensor model)", "localisation.py", "score_pose"),
    ("  views", "localisation.py", "_views"),
    ("RangeImage", "scoring.py", "__init__"),
    ("raster lookups (_raster_lookup)", "localisation.py", "_raster_lookup"),
    ("likelihood_fit", "localisation.py", "likelihood_fit"),
    ("s.points()", "scan.py", "points"),
]


def _cumulative(stats: pstats.Stats) -> dict[str, float]:
    out = {label: 0.0 for label, *_ in PARTS}
    for (file, _line, func), (_cc, _nc, _tt, ct, _callers) in stats.stats.items():
        for label, suffix, name in PARTS:
            if func == name and file.endswith(suffix):
                out[label] += 1000.0 * ct
    return out


def _timers(acc: dict[str, float]):
    """Wrap the ``TIMED`` methods with CPU timers adding into ``acc``; returns an undo."""
    import mcsmatch.localisation as loc_mod

    undo = []
    for label, cls_name, name in TIMED:
        cls = getattr(loc_mod, cls_name)
        f = cls.__dict__[name]

        @functools.wraps(f)
        def timed(*a, _f=f, _label=label, **k):
            c = time.process_time()
            try:
                return _f(*a, **k)
            finally:
                acc[_label] = acc.get(_label, 0.0) + 1000.0 * (time.process_time() - c)

        setattr(cls, name, timed)
        undo.append((cls, name, f))

    def restore():
        for cls, name, f in undo:
            setattr(cls, name, f)

    return restore


def main(argv: list[str] | None = None) -> int:
    from mcsmatch.cli.localise import load_scans
    from mcsmatch.localisation import GlobalMap, LocaliseParams, Localiser, query_tasks

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("log",
                    help="intel, aces or csail (../shared/datasets/carmen/LOG-corrected.log.gz)")
    ap.add_argument("--step", type=int, default=3, help="every STEP-th query (default 3)")
    ap.add_argument("--cprofile", action="store_true",
                    help="also profile each query (the finer parts, inflated; default off)")
    ap.add_argument("--json", default=None,
                    help="write the per-query figures here (default: not written)")
    args = ap.parse_args(argv)
    scans = load_scans(str(DATA / f"{args.log}-corrected.log.gz"))
    gmap = GlobalMap.from_scans(scans, every=10)
    params = LocaliseParams()
    tasks = query_tasks(scans, gmap, params)[::args.step]
    loc = Localiser(gmap, "single", params)
    loc.localise(tasks[0][0])  # one-time imports and rasters, untimed
    rows = []
    for q, history, f in tasks:
        for h, _ in history:
            loc.raw_candidates(loc.features(h))
        loc.forget(q)
        c0 = time.process_time()
        loc.localise(q, history, f)
        cpu = 1000.0 * (time.process_time() - c0)
        loc.forget(q)
        timed: dict[str, float] = {}
        restore = _timers(timed)
        try:
            res = loc.localise(q, history, f)
        finally:
            restore()
        row = {"scan": q.index, "cpu_ms": cpu, "far": len(f) > len(history),
               "accepted": bool(res), "timers": timed}
        if args.cprofile:
            loc.forget(q)
            prof = cProfile.Profile(time.process_time)
            prof.enable()
            loc.localise(q, history, f)
            prof.disable()
            row["parts"] = _cumulative(pstats.Stats(prof))
        rows.append(row)
    cpu = np.array([r["cpu_ms"] for r in rows])
    slow = [r for r in rows if r["cpu_ms"] >= np.percentile(cpu, 90)]
    print(f"{args.log}: {len(rows)} queries, cpu ms median {np.median(cpu):.1f} p95 "
          f"{np.percentile(cpu, 95):.1f}; slowest tenth {len(slow)} queries "
          f"(judged on the longer path: {sum(r['far'] for r in slow)})")
    print(f"{'part (CPU timers, ms per query)':40s} {'all':>8s} {'slowest 10%':>12s}")
    for label, *_ in TIMED:
        a = np.mean([r["timers"].get(label, 0.0) for r in rows])
        b = np.mean([r["timers"].get(label, 0.0) for r in slow])
        print(f"{label:40s} {a:8.1f} {b:12.1f}")
    if args.cprofile:
        print(f"{'part (profiled ms per query)':40s} {'all':>8s} {'slowest 10%':>12s}")
        for label, *_ in PARTS:
            a = np.mean([r["parts"][label] for r in rows])
            b = np.mean([r["parts"][label] for r in slow])
            print(f"{label:40s} {a:8.1f} {b:12.1f}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
