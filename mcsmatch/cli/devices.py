"""``mcsmatch emulate`` and ``mcsmatch capture``: device emulators and live recording.

The library functions behind them are :func:`mcsmatch.devices.pty.run_emulator` and
:func:`mcsmatch.devices.capture.capture`; see ``docs/devices.md`` for connecting real lasers.
"""

from __future__ import annotations

import argparse
import sys


def register(sub) -> None:
    e = sub.add_parser("emulate", help="run a SICK LMS2xx or Hokuyo SCIP 2.0 emulator",
                       description="Serve an emulated laser over a pseudo-terminal (or TCP for "
                       "the Hokuyo) and print where to connect. Scans are rendered from the "
                       "simulated corridor. Ctrl-C stops it.")
    e.add_argument("kind", choices=["sick", "hokuyo"])
    e.add_argument("--tcp", metavar="HOST:PORT", help="serve over TCP (Hokuyo Ethernet models)")
    e.add_argument("--seed", type=int, default=0, help="simulator and fault seed")
    e.add_argument("--faults", default=None,
                   help="faults to inject, e.g. 'flip=0.01,split,stall=0.05' (see docs)")
    e.set_defaults(run=run_emulate)

    c = sub.add_parser("capture", help="record scans from a laser to a CARMEN log",
                       description="Record a SICK LMS2xx or Hokuyo SCIP 2.0 laser to a CARMEN "
                       "log, written and flushed scan by scan (Ctrl-C leaves a complete log). "
                       "With --map, print places as they are recognised.")
    c.add_argument("--port", required=True,
                   help="device path or pyserial URL (/dev/ttyUSB0, socket://HOST:10940, ...)")
    c.add_argument("--protocol", required=True, choices=["sick", "hokuyo"])
    c.add_argument("--out", required=True, help="CARMEN log to write (.gz for gzip)")
    stop = c.add_mutually_exclusive_group()
    stop.add_argument("--scans", type=int, help="stop after N scans")
    stop.add_argument("--seconds", type=float, help="stop after S seconds")
    c.add_argument("--baud", type=int, default=None,
                   help="SICK: rate to switch to (default 38400); Hokuyo RS-232: SS rate")
    c.add_argument("--timeout", type=float, default=2.0,
                   help="seconds without a scan before the device counts as silent")
    c.add_argument("--map", metavar="MAP", help="topological map file: recognise places live")
    c.add_argument("--matcher", default="mcs", help="matcher for --map (default mcs)")
    c.add_argument("--min-matches", type=int, default=7,
                   help="--map: features needed (default 7: a live laser has no odometry "
                   "gate, and the paper saw no false match above six features)")
    c.add_argument("--gate", choices=["none", "mutual"], default="none",
                   help="--map: 'mutual' accepts a place only when another place seen in the "
                   "same scan agrees with the map (§6); default none")
    c.set_defaults(run=run_capture)


def run_emulate(args: argparse.Namespace) -> int:
    from ..devices.pty import run_emulator

    def ready(url: str) -> None:
        print(f"{args.kind} emulator ready: connect to {url}", flush=True)
        print("  e.g. mcsmatch capture --port " + url + f" --protocol {args.kind} "
              "--out run.log --scans 20", flush=True)

    run_emulator(args.kind, tcp=args.tcp, seed=args.seed, faults=args.faults, on_ready=ready)
    return 0


def run_capture(args: argparse.Namespace) -> int:
    from ..devices.capture import capture

    on_scan = None
    if args.map:
        on_scan = _live_recogniser(args.map, args.matcher, args.min_matches, args.gate)
    tty = sys.stderr.isatty()

    def status(stats) -> None:
        if tty:
            sys.stderr.write("\r" + stats.line() + "   ")
            sys.stderr.flush()

    stats = capture(args.port, args.protocol, args.out, scans=args.scans, seconds=args.seconds,
                    baudrate=args.baud, timeout=args.timeout, on_scan=on_scan, on_status=status)
    if tty:
        sys.stderr.write("\n")
    print(f"captured {stats.scans} scans from {stats.device or args.protocol} on {stats.port} "
          f"in {stats.elapsed:.1f} s ({stats.scans_per_second:.1f} scans/s) to {stats.path}; "
          f"CRC errors {stats.crc_errors}, bad frames {stats.bad_frames}, "
          f"resyncs {stats.resyncs}; stopped: {stats.stop_reason}")
    if stats.error:
        print(f"mcsmatch capture: device lost: {stats.error} (the log is complete up to it)",
              file=sys.stderr)
        return 1
    return 0


def _live_recogniser(map_path: str, matcher_name: str, min_matches: int, gate: str):
    """An ``on_scan`` callback printing the places each captured scan recognises.

    There is no odometry on a live laser, so the §6 odometry gate cannot apply: recognitions
    rest on the number of matched features (and, with ``gate="mutual"``, on places confirming
    each other). On Intel without a gate, N = 3 gives precision below 0.5; hence the higher
    default N.
    """
    from ..extraction import extract_features
    from ..matching import get_matcher
    from ..places import TopologicalMap, match_places

    tmap = TopologicalMap.load(map_path)
    matcher = get_matcher(matcher_name, min_matches=min_matches)

    def on_scan(scan) -> None:
        hits = [m for m in match_places(extract_features(scan), tmap, matcher, gate=gate)
                if m.accepted]
        for m in hits:
            T = m.result.T_ref_query
            print(f"scan {scan.index}: place {m.place_id} recognised, {m.result.n_matched} "
                  f"features, pose x={T.x:+.2f} y={T.y:+.2f} theta={T.theta:+.3f}", flush=True)

    return on_scan
