"""``mcsmatch emulate`` and ``mcsmatch capture``: device emulators and live recording.

The library functions behind them are :func:`mcsmatch.devices.pty.run_emulator` and
:func:`mcsmatch.devices.capture.capture`; the protocol choices come from the table in
:mod:`mcsmatch.devices.protocols`. See ``docs/devices.md`` for connecting real lasers.

Exit codes of ``capture``: 0 when the capture ended as asked (scan count, time, Ctrl-C,
SIGTERM, a finite stream's end; the log is complete), 1 for an error (the device was lost
mid-run, the log could not be written, bad arguments), 2 for usage errors (argparse).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading

from ..recognition.acceptance import PEAK_DROP, VIEW_VETO_SCORE
from ..recognition.recogniser import RESCUE_SCORE
from .evaluate import (
    DEFAULT_REFINE,
    add_peak_argument,
    add_refine_arguments,
    add_view_check_argument,
    peak_from_args,
    refine_from_args,
    view_check_from_args,
)


def register(sub) -> None:
    from ..devices.protocols import PROTOCOLS

    with_emulator = [p.name for p in PROTOCOLS.values() if p.emulator is not None]
    e = sub.add_parser("emulate", help="run a laser emulator (" + ", ".join(with_emulator) + ")",
                       description="Serve an emulated laser over a pseudo-terminal (or TCP for "
                       "Ethernet models) and print where to connect. Scans are rendered from "
                       "the simulated corridor. Ctrl-C stops it.")
    e.add_argument("kind", choices=with_emulator)
    e.add_argument("--tcp", metavar="HOST:PORT", help="serve over TCP (Hokuyo Ethernet models)")
    e.add_argument("--seed", type=int, default=0, help="simulator and fault seed")
    e.add_argument("--faults", default=None,
                   help="faults to inject, e.g. 'flip=0.01,split,stall=0.05' (see docs)")
    e.set_defaults(run=run_emulate)

    names = list(PROTOCOLS)
    c = sub.add_parser("capture", help="record scans from a laser to a CARMEN log",
                       description="Record a laser (" + "; ".join(
                           f"{p.name}: {p.description}" for p in PROTOCOLS.values())
                       + ") to a CARMEN log, written and flushed scan by scan: Ctrl-C, SIGTERM "
                       "or even SIGKILL leave a readable log. With --map, print places as "
                       "they are recognised.")
    c.add_argument("--port", required=True,
                   help="device path or pyserial URL (/dev/ttyUSB0, socket://HOST:10940, ...)")
    c.add_argument("--protocol", required=True, choices=names)
    c.add_argument("--out", required=True, help="CARMEN log to write (.gz for gzip); an "
                   "existing file is refused (a recording cannot be made again) unless "
                   "--overwrite")
    c.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    stop = c.add_mutually_exclusive_group()
    stop.add_argument("--scans", type=int, help="stop after N scans")
    stop.add_argument("--seconds", type=float, help="stop after S seconds")
    c.add_argument("--baud", type=int, default=None,
                   help="SICK: rate to switch to (default 38400); Hokuyo RS-232: SS rate")
    c.add_argument("--timeout", type=float, default=2.0,
                   help="seconds without a scan before the device counts as silent")
    c.add_argument("--odometry", metavar="FILE",
                   help="odometry source: a text file of 't x y theta' lines (epoch seconds, "
                   "m, rad) or CARMEN ODOM lines, read as it grows. Without it the log says "
                   "odometry unknown (RAWLASER1 lines), never 0 0 0")
    c.add_argument("--map", metavar="MAP", help="topological map file: recognise places live")
    c.add_argument("--learn-views", choices=("on", "off"), default="off",
                   help="--map: places learn views from this run: a very confident recognition "
                   "becomes a view of its place for scans 5 m of path later (the path measured "
                   "by --odometry; mcsmatch.recognition.learning; default off)")
    c.add_argument("--matcher", default="mcs", help="matcher for --map (default mcs)")
    c.add_argument("--min-matches", type=int, default=7,
                   help="--map: features needed (default 7: a live laser has no odometry "
                   "gate, and the paper saw no false match above six features)")
    c.add_argument("--gate", choices=["none", "mutual"], default="none",
                   help="--map: 'mutual' accepts a place only when another place seen in the "
                   "same scan agrees with the map (§6); default none")
    add_refine_arguments(c, " as evaluate --gate none; with --map")
    add_peak_argument(c, " as evaluate --gate none; with --map")
    add_view_check_argument(c, " as evaluate --gate none; with --map")
    c.add_argument("--backlog", type=int, default=4,
                   help="--map: scans waiting for recognition before the oldest is skipped "
                   "(default 4; the log keeps every scan)")
    c.set_defaults(run=run_capture)


def run_emulate(args: argparse.Namespace) -> int:
    from ..devices.emulation import Faults
    from ..devices.pty import run_emulator

    faults = Faults.parse(args.faults)  # a bad spec fails here, before anything is served

    def ready(url: str) -> None:
        print(f"{args.kind} emulator ready: connect to {url}", flush=True)
        print("  e.g. mcsmatch capture --port " + url + f" --protocol {args.kind} "
              "--out run.log --scans 20", flush=True)

    run_emulator(args.kind, tcp=args.tcp, seed=args.seed, faults=faults, on_ready=ready)
    return 0


def run_capture(args: argparse.Namespace) -> int:
    from ..devices.capture import capture

    if args.scans is not None and args.scans < 1:
        raise ValueError(f"--scans must be at least 1, got {args.scans}")
    if args.seconds is not None and not args.seconds > 0:
        raise ValueError(f"--seconds must be positive, got {args.seconds}")
    if not args.timeout > 0:
        raise ValueError(f"--timeout must be positive, got {args.timeout}")
    if os.path.lexists(args.out) and not args.overwrite:  # before the port: nothing is lost
        raise ValueError(f"--out {args.out} exists already: choose another name, or pass "
                         "--overwrite to replace it")
    if args.backlog < 1:
        raise ValueError(f"--backlog must be at least 1, got {args.backlog}")
    if args.baud is not None:  # before the port is opened: a typo must not reach the laser
        from ..devices.protocols import PROTOCOLS

        rates = PROTOCOLS[args.protocol].baud_rates
        if rates and args.baud not in rates:
            raise ValueError(f"--baud {args.baud} is not a {args.protocol} rate; it takes "
                             f"{', '.join(map(str, rates))}")
    worker = child = None
    if args.map:
        from ..devices.capture import ProcessWorker
        from ..matching import get_matcher

        _check_map(args.map)
        get_matcher(args.matcher, min_matches=args.min_matches)  # bad values fail here
        from ..recognition import DEFAULT_MIN_SCORE

        refine, rescue = refine_from_args(args, True)
        peak = peak_from_args(args, True, DEFAULT_MIN_SCORE)
        view_check = view_check_from_args(args, True, DEFAULT_MIN_SCORE)
        child = ProcessWorker(live_recogniser, args.map, args.matcher, args.min_matches,
                              args.gate, None, None, getattr(args, "learn_views", "off") == "on",
                              refine, rescue, peak, view_check)

        def worker(scan) -> None:
            for line in child(scan):
                if tty:  # clear the status line first, or the recognition starts inside it
                    sys.stderr.write("\r\033[K")
                    sys.stderr.flush()
                print(line, flush=True)
    tty = sys.stderr.isatty()

    def status(stats) -> None:
        if tty:
            sys.stderr.write("\r" + stats.line() + "   ")
            sys.stderr.flush()

    stop = threading.Event()
    signals: list[int] = []

    def on_sigterm(signum, frame) -> None:
        if signals:  # a second SIGTERM: stop waiting for the device
            raise KeyboardInterrupt
        signals.append(signum)
        stop.set()

    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        stats = capture(args.port, args.protocol, args.out, scans=args.scans,
                        seconds=args.seconds, baudrate=args.baud, timeout=args.timeout,
                        worker=worker, worker_backlog=args.backlog, odometry=args.odometry,
                        on_status=status, stop=stop)
    finally:
        if child is not None:
            child.close()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        if tty:
            sys.stderr.write("\n")
    reason = "SIGTERM" if signals and stats.stop_reason == "stopped" else stats.stop_reason
    odo = ("odometry unknown (RAWLASER1)" if stats.odometry == "none" else
           f"odometry from {stats.odometry} ({stats.scans_without_odometry} scans without)")
    print(f"captured {stats.scans} scans from {stats.device or args.protocol} on {stats.port} "
          f"in {stats.elapsed:.1f} s ({stats.scans_per_second:.1f} scans/s) to {stats.path}; "
          f"CRC errors {stats.crc_errors}, bad frames {stats.bad_frames}, "
          f"resyncs {stats.resyncs}; {odo}; stopped: {reason}", flush=True)
    if worker is not None:
        behind = (f"; FELL BEHIND the laser: {stats.worker_skipped} scans skipped for "
                  f"recognition (all are in the log)" if stats.worker_skipped else
                  "; kept up with the laser")
        print(f"recognition: {stats.worker_done} scans ({stats.worker_per_second:.1f} scans/s)"
              f"{behind}", flush=True)
    if stats.error:
        print(f"mcsmatch capture: device lost: {stats.error} (the log is complete up to it)",
              file=sys.stderr)
        return 1
    return 0


def _check_map(map_path: str):
    """Load the map in the parent (fail fast, before the device); refuse a map with no places.

    Raises
    ------
    MapFormatError
        The map cannot be read, or has no places (nothing could ever be recognised).
    """
    from ..errors import MapFormatError
    from ..recognition import TopologicalMap

    tmap = TopologicalMap.load(map_path)
    if len(tmap) == 0:
        raise MapFormatError(f"{map_path}: the map has no places, so nothing can be recognised; "
                             "build one with places (mcsmatch evaluate --save-map, or "
                             "mcsmatch.recognition.TopologicalMap)")
    return tmap


def live_recogniser(map_path: str, matcher_name: str, min_matches: int, gate: str,
                    min_score: float | None = None, distinct=None, learn: bool = False,
                    refine: bool | str = DEFAULT_REFINE, rescue: float | None = RESCUE_SCORE,
                    peak: float | None = PEAK_DROP, view_check: float | None = VIEW_VETO_SCORE):
    """``fn(scan) -> list of str``: the lines saying which places a scan recognises.

    One :class:`~mcsmatch.recognition.Recogniser` (map, matcher, all places as candidates, the
    gate) serves every scan, as in the batch run and the evaluation. ``capture --map`` runs it
    in a child process (:class:`~mcsmatch.devices.capture.ProcessWorker`, so it has a core of
    its own) and prints the lines. There is no odometry on a live laser in the map's frame, so
    the §6 odometry gate cannot apply: a recognition needs the sensor-model score
    (``min_score``, default :data:`mcsmatch.recognition.DEFAULT_MIN_SCORE`) and must be
    distinctive among the places the scan matches (``distinct``, default
    :class:`~mcsmatch.recognition.acceptance.DistinctParams()`: the best place beats every place
    implying a pose elsewhere in the map; the rule is per scan, so it works one scan at a
    time), as ``mcsmatch recognise`` and ``evaluate --gate none`` do. With ``learn`` the places
    learn views from the live run (:mod:`mcsmatch.recognition.learning`, ``capture --learn-views
    on``): the path length that delays a view by 5 m is summed from the scans' odometry (the
    distance travelled means the same in any frame); a scan without odometry adds nothing, so
    without odometry no learned view ever serves. ``refine`` and ``rescue`` go to the
    :class:`~mcsmatch.recognition.Recogniser` (default: those of ``evaluate --gate none``, every
    pose refined and the chance test's refusals at score 1.2 or more rescued), and so does
    ``peak`` (default that of ``evaluate --gate none`` too: the pose must score 0.3 more than the
    pose 1 m off along either axis; None: no peak test) and ``view_check`` (the views' veto of
    ``evaluate --gate none``, stop 22: every view of the place overlapping the scan must score
    at least 0 on its own; None: off).
    """
    import math

    from ..devices.live import Recognition
    from ..extraction import extract_features
    from ..matching import get_matcher
    from ..recognition import DEFAULT_MIN_SCORE, LearnParams, Recogniser
    from ..recognition.acceptance import DistinctParams

    recogniser = Recogniser(_check_map(map_path),
                            get_matcher(matcher_name, min_matches=min_matches), gate=gate,
                            min_score=DEFAULT_MIN_SCORE if min_score is None else min_score,
                            distinct=DistinctParams() if distinct is None else distinct,
                            learn=LearnParams() if learn else None, refine=refine,
                            rescue=rescue, peak=peak, view_check=view_check)
    path = {"length": 0.0, "last": None}

    def recognise(scan) -> list[str]:
        # odometry from --odometry is in the robot's frame, not the map's: not used to predict,
        # only (with learn) to measure the distance travelled
        length = None
        if learn:
            if scan.odometry is not None:
                last = path["last"]
                if last is not None:
                    path["length"] += math.hypot(scan.odometry.x - last.x,
                                                 scan.odometry.y - last.y)
                path["last"] = scan.odometry
            length = path["length"]
        lines = []
        for m in recogniser.recognise(extract_features(scan), odometry=None, scan=scan,
                                      length=length):
            if m.accepted:
                lines.append(Recognition(scan.index, m.place_id, m.result.n_matched, m.score,
                                         m.result.T_ref_query).line())
        return lines

    recognise.recogniser = recogniser  # type: ignore[attr-defined]
    return recognise
