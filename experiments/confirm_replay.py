"""Replay the neighbour confirmation (mcsmatch.recognition.confirmation) on an evaluation's records.

Usage::

    mcsmatch evaluate LOG --matcher mcs --gate none --confirm off --out DIR --no-figures
    python experiments/confirm_replay.py LOG DIR/matches.csv [--distance 2,3,4] [--turn 0.2,0.3]

For every neighbourhood (m of path) and heading tolerance (rad) it prints how many of the
accepted true and false recognitions a neighbouring scan confirms (0.5 m distance tolerance).
This is how ``CONFIRM_DISTANCE`` and ``CONFIRM_TURN`` were chosen (docs/results.md).
"""

from __future__ import annotations

import argparse
import csv
import math

import numpy as np

from mcsmatch.cli._common import load_scans
from mcsmatch.geometry import Pose2D
from mcsmatch.recognition.confirmation import CONFIRM_SHIFT, confirmed
from mcsmatch.recognition.selection import path_lengths


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("log", help="the evaluated log (any scan source)")
    ap.add_argument("matches", help="the evaluate run's DIR/matches.csv (run with --confirm off)")
    ap.add_argument("--distance", default="2,3,4",
                    help="comma list of neighbourhoods, metres of path")
    ap.add_argument("--turn", default="0.2,0.3", help="comma list of heading tolerances, radians")
    a = ap.parse_args(argv)
    scans = load_scans(a.log)
    L = path_lengths(scans)
    odo = [s.odometry for s in scans]
    with open(a.matches) as fh:
        rows = [r for r in csv.DictReader(fh)
                if r["accepted"] == "True" and r["has_pose"] == "True"]
    T = [Pose2D(float(r["x"]), float(r["y"]), float(r["theta"])) for r in rows]
    label = np.array([r["label"] for r in rows])
    print(f"{a.log}: {len(scans)} scans, median step {float(np.median(np.diff(L))):.2f} m; "
          f"accepted true {int((label == 'true').sum())}, false {int((label == 'false').sum())}")
    for d in (float(v) for v in a.distance.split(",")):
        for t in (float(v) for v in a.turn.split(",")):
            ok = confirmed([int(r["scan"]) for r in rows], [r["place"] for r in rows], T, L, odo,
                           distance=d, max_shift=CONFIRM_SHIFT, max_turn=t)
            print(f"distance {d:g} m, turn {t:g} rad ({math.degrees(t):.0f} deg): kept true "
                  f"{int((ok & (label == 'true')).sum())}, false "
                  f"{int((ok & (label == 'false')).sum())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
