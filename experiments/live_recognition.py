"""Live ``mcsmatch capture --map`` against the emulators, every recognition judged by the truth.

Issue 9's live item: ``capture --map`` against the emulator streaming the simulated corridor, at
the emulator's full scan rate, with at most 1 % of its recognitions false. This script

1. builds the corridor's map (:func:`mcsmatch.devices.live.sim_map`: the places and submaps
   ``mcsmatch evaluate sim:0 --gate none --save-map`` makes) or reads ``--map``;
2. serves the SICK LMS200 emulator (500 kbit/s, 180 deg at 0.5 deg, 37.5 scans/s) and/or the
   Hokuyo URG-04LX emulator (USB, 10 scans/s) on a real pseudo-terminal;
3. runs the real CLI, ``mcsmatch capture --port PTY --protocol P --map MAP --seconds S``, as a
   subprocess, and judges every printed recognition against the emulator's true pose of that
   scan (:func:`mcsmatch.devices.live.run_live`).

A recognition is false when the recognised pose is more than 1 m or 0.5 rad from the truth
(the stricter evaluate label, 0.4 m / 0.1 rad, is counted too). The default length is one lap of
the corridor (about 72 m of route: 360 s for the LMS, whose 0.5-degree scans advance the
simulator at 0.2 m/s, 180 s for the URG at 0.4 m/s).

    PYTHONPATH=. python experiments/live_recognition.py --out /tmp/live
    PYTHONPATH=. python experiments/live_recognition.py --protocol hokuyo --seconds 60

Writes ``OUT/<protocol>/summary.json``, ``recognitions.csv`` (every recognition with its error)
and the capture's log and output; prints one summary line per protocol.
"""

from __future__ import annotations

import argparse
import csv
import json
import shlex
import sys
from pathlib import Path

from mcsmatch.devices.live import run_live, sim_map

#: One lap of the corridor (s) at each emulator's default pace.
LAP_SECONDS = {"sick": 360.0, "hokuyo": 180.0}
#: The line rate each emulator's full scan rate needs (the URG is USB: no rate).
FULL_RATE_BAUD = {"sick": 500000}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--protocol", default="sick,hokuyo", help="sick, hokuyo or both (comma)")
    p.add_argument("--seconds", type=float, default=None,
                   help="recording time per protocol (None: one lap of the corridor)")
    p.add_argument("--map", default=None, help="saved map (None: built from sim:MAP_SEED)")
    p.add_argument("--map-seed", type=int, default=0, help="simulator seed of the map's run")
    p.add_argument("--seed", type=int, default=0, help="the emulator's simulator seed")
    p.add_argument("--start-time", type=float, default=0.0,
                   help="route time (s) of the emulator's first scan")
    p.add_argument("--backlog", type=int, default=None, help="capture --backlog")
    p.add_argument("--capture-args", default="", help="more capture options, quoted")
    p.add_argument("--out", default="results/live_recognition", help="results folder")
    args = p.parse_args(argv)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    map_path = args.map
    if map_path is None:
        map_path = str(out / f"sim{args.map_seed}.map.json.gz")
        sim_map(args.map_seed).save(map_path)
    rows = []
    for protocol in [s.strip() for s in args.protocol.split(",") if s.strip()]:
        seconds = args.seconds if args.seconds is not None else LAP_SECONDS[protocol]
        report = run_live(map_path, out / protocol, protocol=protocol, seconds=seconds,
                          seed=args.seed, start_time=args.start_time,
                          baud=FULL_RATE_BAUD.get(protocol), backlog=args.backlog,
                          extra_args=shlex.split(args.capture_args))
        summary = report.summary()
        summary["command"] = " ".join(report.command)
        summary["map"] = map_path
        (out / protocol / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
        with open(out / protocol / "recognitions.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["scan", "seq", "place", "n_matched", "score", "x", "y", "theta",
                        "error_m", "error_rad", "false"])
            for r in report.recognitions:
                T = r.T_place_scan
                w.writerow([r.scan, r.seq, r.place, r.n_matched, f"{r.score:.3f}",
                            f"{T.x:.2f}", f"{T.y:.2f}", f"{T.theta:.3f}", f"{r.error_m:.4f}",
                            f"{r.error_rad:.4f}", int(r.is_false(report.gate))])
        rows.append(summary)
        s = summary
        print(f"{protocol}: {s['seconds']:.0f} s, sent {s['scans_sent']}, logged "
              f"{s['scans_logged']} ({s['scans_per_second']:.1f} scans/s); recogniser processed "
              f"{s['scans_processed_by_recogniser']} scans "
              f"({s['recognition_scans_per_second']:.1f}/s), skipped "
              f"{s['scans_skipped_backlog']} (backlog, {s['skipped_fraction']:.1%});"
              f" recognitions {s['recognitions']} on {s['scans_with_recognition']} scans, false "
              f"{s['false']} (rate {s['false_rate']}), false at 0.4 m/0.1 rad "
              f"{s['false_strict']}; median error {s['median_error_m']} m / "
              f"{s['median_error_rad']} rad", flush=True)
        for r in report.false:
            print(f"  FALSE scan {r.scan} (seq {r.seq}): place {r.place}, {r.n_matched} "
                  f"features, score {r.score:.3f}, error {r.error_m:.2f} m / "
                  f"{r.error_rad:.3f} rad", flush=True)
    (out / "summary.json").write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
