"""Live place recognition against an emulated laser, judged by the emulator's ground truth.

``mcsmatch capture --map MAP`` recognises places in a live laser stream with no odometry in the
map's frame (issue 9, "Live"). This module measures how often it is wrong, end to end, with the
real pieces:

* the map is the simulated corridor's (:func:`sim_map`: the places ``mcsmatch evaluate sim
  --gate none --save-map`` chooses, with the simulator's true poses on them);
* the emulator (:mod:`mcsmatch.devices.sick` or :mod:`mcsmatch.devices.hokuyo`) streams the same
  corridor on a real pseudo-terminal (:class:`~mcsmatch.devices.pty.PtyServer`) at its full scan
  rate, and remembers the true pose of every scan it sent
  (:class:`~mcsmatch.devices.emulation.SentScan`);
* ``mcsmatch capture --map`` runs as a subprocess (the CLI a user runs), writing the log and
  printing one line per recognition;
* :func:`judge` pairs each printed recognition with the scan it was made on (the printed scan
  index is the scan's position in the capture's log; the log's ranges are matched to the
  emulator's rendered ones, to the device's quantisation) and compares the recognised pose,
  ``T_world_place @ T_place_scan``, with the emulator's true pose of that scan.

:func:`run_live` does all of it and returns a :class:`LiveReport`; ``experiments/
live_recognition.py`` is its command line. Library code: nothing is printed.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import re
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DeviceError
from ..geometry import Pose2D

logger = logging.getLogger(__name__)

__all__ = ["FALSE_GATE", "Recognition", "LiveReport", "sim_map", "parse_recognitions",
           "pair_log_with_sent", "judge", "run_live"]

#: A recognition is false when its pose is more than this far (m, rad) from the truth: the
#: "place pose more than 1 m / 0.5 rad from the truth" rule of issue 9's live item. The stricter
#: evaluate label (:data:`mcsmatch.evaluation.records.TRUE_GATE`, 0.4 m / 0.1 rad) is reported
#: beside it.
FALSE_GATE = (1.0, 0.5)

#: The line of :meth:`Recognition.line`.
_LINE = re.compile(
    r"^scan (?P<scan>\d+): place (?P<place>\S+), score (?P<score>[-+0-9.naif]+), "
    r"(?P<n>\d+) features, pose x=(?P<x>[-+0-9.]+) y=(?P<y>[-+0-9.]+) "
    r"theta=(?P<theta>[-+0-9.]+)$")
_CAPTURED = re.compile(r"^captured (?P<scans>\d+) scans .* in (?P<s>[0-9.]+) s "
                       r"\((?P<rate>[0-9.]+) scans/s\)")
_RECOG = re.compile(r"^recognition: (?P<done>\d+) scans \((?P<rate>[0-9.]+) scans/s\)"
                    r"(?:; FELL BEHIND the laser: (?P<skipped>\d+) scans skipped)?")


@dataclass(frozen=True, slots=True)
class Recognition:
    """One recognition ``capture --map`` printed, with its truth once judged.

    Attributes
    ----------
    scan : int
        The scan's index in the capture (its position in the log, 0-based).
    place : str
        Place id in the map.
    n_matched : int
    score : float
        Sensor-model score (nats per beam in view).
    T_place_scan : Pose2D
        The recognised pose of the scan in the place's frame (as printed: cm, mrad).
    error_m, error_rad : float
        Distance and angle between the recognised world pose ``T_world_place @ T_place_scan``
        and the emulator's true pose of the scan (NaN until judged, or without truth).
    seq : int
        The emulator's scan counter of that scan (-1 until judged).
    """

    scan: int
    place: str
    n_matched: int
    score: float
    T_place_scan: Pose2D
    error_m: float = math.nan
    error_rad: float = math.nan
    seq: int = -1

    def line(self) -> str:
        """The line ``capture --map`` prints for it (read back by :func:`parse_recognitions`):
        the fields and order of ``mcsmatch recognise``'s lines, so one pattern reads both."""
        T = self.T_place_scan
        return (f"scan {self.scan}: place {self.place}, score {self.score:.3f}, "
                f"{self.n_matched} features, pose x={T.x:+.2f} y={T.y:+.2f} theta={T.theta:+.3f}")

    def is_false(self, gate: tuple[float, float] = FALSE_GATE) -> bool:
        """Outside ``gate`` (m, rad) of the truth (NaN errors: not judged, not false)."""
        return bool(self.error_m > gate[0] or self.error_rad > gate[1])


@dataclass(slots=True)
class LiveReport:
    """What a live run did and how often its recognitions were wrong.

    Attributes
    ----------
    protocol : str
    seconds : float
        Recording time the capture reported (s).
    scans_sent : int
        Scans the emulator put on the line while the capture ran.
    scans_logged : int
        Scans the capture wrote to its log (every scan it received).
    scans_per_second : float
        The capture's recording rate (the laser's rate when it keeps up).
    scans_processed : int
        Scans the recogniser processed (recognised a place or not).
    scans_skipped : int
        Scans the worker skipped because its backlog was full (they are in the log).
    recognition_per_second : float
    recognitions : list of Recognition
        Every recognition printed, judged.
    unpaired : int
        Log scans that matched no sent scan (0 unless the pairing failed).
    gate, strict_gate : (float, float)
        The false rule (m, rad) and the evaluate label's gate.
    command : list of str
        The capture command that ran (the pseudo-terminal's path shown as ``PTY``).
    """

    protocol: str
    seconds: float = 0.0
    scans_sent: int = 0
    scans_logged: int = 0
    scans_per_second: float = 0.0
    scans_processed: int = 0
    scans_skipped: int = 0
    recognition_per_second: float = 0.0
    recognitions: list[Recognition] = field(default_factory=list)
    unpaired: int = 0
    gate: tuple[float, float] = FALSE_GATE
    strict_gate: tuple[float, float] = (0.4, 0.1)
    command: list[str] = field(default_factory=list)

    @property
    def false(self) -> list[Recognition]:
        return [r for r in self.recognitions if r.is_false(self.gate)]

    @property
    def false_strict(self) -> list[Recognition]:
        return [r for r in self.recognitions if r.is_false(self.strict_gate)]

    @property
    def false_rate(self) -> float:
        """False recognitions over recognitions (NaN when there were none)."""
        n = len(self.recognitions)
        return len(self.false) / n if n else math.nan

    @property
    def scans_with_recognition(self) -> int:
        return len({r.scan for r in self.recognitions})

    def summary(self) -> dict[str, Any]:
        """JSON-ready figures (no per-recognition rows)."""
        n = len(self.recognitions)
        done = self.scans_processed + self.scans_skipped
        return {
            "protocol": self.protocol, "seconds": round(self.seconds, 2),
            "scans_sent": self.scans_sent, "scans_logged": self.scans_logged,
            "scans_per_second": round(self.scans_per_second, 2),
            "scans_processed_by_recogniser": self.scans_processed,
            "scans_skipped_backlog": self.scans_skipped,
            "skipped_fraction": round(self.scans_skipped / done, 4) if done else None,
            "recognition_scans_per_second": round(self.recognition_per_second, 2),
            "recognitions": n, "scans_with_recognition": self.scans_with_recognition,
            "false": len(self.false),
            "false_rate": None if not n else round(self.false_rate, 4),
            "false_gate": list(self.gate),
            "false_strict": len(self.false_strict),
            "strict_gate": list(self.strict_gate),
            "unpaired_log_scans": self.unpaired,
            "median_error_m": _median([r.error_m for r in self.recognitions]),
            "median_error_rad": _median([r.error_rad for r in self.recognitions]),
        }


def _median(values: Sequence[float]) -> float | None:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return round(float(np.median(v)), 4) if v.size else None


# ------------------------------------------------------------------------------------ the map
def sim_map(seed: int = 0, *, n_scans: int | None = None, submap: bool = True):
    """The map of the simulated corridor that ``mcsmatch evaluate sim:SEED --gate none`` builds.

    The places are chosen as evaluate chooses them with its defaults (the most distinctive scan
    of every 4 m of path, :func:`~mcsmatch.recognition.choose_places`), made local submaps
    (``submap``, evaluate's default without odometry), with the simulator's true poses on them
    (``Place.true_pose``), which is what the live run is judged against. The emulators render
    the same walls (:class:`~mcsmatch.devices.emulation.SimulatedScans` uses
    ``corridor_world(seed)``; the seed only moves the people).

    Parameters
    ----------
    seed : int
        Simulator seed of the run the map is built from.
    n_scans : int, optional
        Scans of that run (default two laps, 701 scans, as ``sim:SEED``).
    submap : bool

    Returns
    -------
    TopologicalMap

    Notes
    -----
    Renders the run (~0.6 s), extracts its features and builds the submaps: about 5-10 s for
    the default run (the matching that ``evaluate`` then does is not needed here).
    """
    from ..evaluation.run import extract_all
    from ..recognition import TopologicalMap, choose_places
    from ..simulator import simulate_run

    run = simulate_run(seed=seed, n_scans=n_scans)
    scans = run.scans
    features = extract_all(scans)
    idx, scores = choose_places(scans, features,  # its defaults are evaluate's
                                return_scores=True)
    meta = {"log": f"sim:{seed}", "selection": "distinctive every 4 m",
            "place_views": "submap" if submap else "single"}
    return TopologicalMap.from_run(scans, idx, features=features, scores=scores, meta=meta,
                                   submap=submap)


# --------------------------------------------------------------------------- parsing, pairing
def parse_recognitions(lines: Sequence[str]) -> list[Recognition]:
    """The recognitions among ``capture --map``'s output lines (other lines are ignored)."""
    out = []
    for line in lines:
        m = _LINE.match(line.strip())
        if m:
            out.append(Recognition(
                scan=int(m["scan"]), place=m["place"], n_matched=int(m["n"]),
                score=float(m["score"]),
                T_place_scan=Pose2D(float(m["x"]), float(m["y"]), float(m["theta"]))))
    return out


def _log_ranges(scan) -> np.ndarray:
    """A logged scan's ranges with the no-return beams as inf and unknown ones as NaN."""
    r = np.asarray(scan.ranges, dtype=float)
    return np.where(scan.no_return_mask, np.inf, np.where(scan.unknown_mask, np.nan, r))


def pair_log_with_sent(log_scans: Sequence[Any], sent: Sequence[Any], *,
                       tol: float = 0.0056, first_beam: int | None = None) -> list[int]:
    """For every logged scan, the position in ``sent`` of the emulator scan it is (-1: none).

    A logged scan is the sent scan whose rendered ranges (from beam ``first_beam`` on) agree with
    the logged ones within ``tol`` on every beam both hold a finite range for (at least a quarter
    of the beams). The default 5.6 mm is the coarsest device unit's half (the LMS's cm) plus the
    log's mm rounding. ``first_beam`` None: found on the first pair (a Hokuyo sends steps
    ``amin..amax`` of its ``0..ares`` rendering) and kept. Scans arrive in order, so the search
    goes forward from the last pair: O(n) for a capture that lost nothing. Consecutive renderings
    differ by the range noise (1 cm sigma) on hundreds of beams, so a pair is never ambiguous.
    """
    pairs = []
    pos = 0
    for scan in log_scans:
        r = _log_ranges(scan)
        found = -1
        for j in range(pos, len(sent)):
            g_all = np.asarray(sent[j].rendered, dtype=float)
            offsets = (range(g_all.size - r.size + 1) if first_beam is None
                       else (first_beam,))
            for off in offsets:
                g = g_all[off: off + r.size]
                if g.size != r.size:
                    continue
                both = np.isfinite(r) & np.isfinite(g)
                if both.sum() >= max(3, r.size // 4) and \
                        np.all(np.abs(r[both] - g[both]) <= tol):
                    found, first_beam = j, off
                    break
            if found >= 0:
                break
        pairs.append(found)
        if found >= 0:
            pos = found + 1
    return pairs


def judge(recognitions: Sequence[Recognition], tmap, log_scans: Sequence[Any],
          sent: Sequence[Any], pairs: Sequence[int]) -> list[Recognition]:
    """Each recognition with its error against the true pose of its scan.

    ``pairs[k]`` is the position in ``sent`` of log scan ``k`` (:func:`pair_log_with_sent`).
    The recognised world pose is ``place.true_pose @ T_place_scan``; its distance and angle from
    ``sent[pairs[scan]].true_pose`` are the errors (NaN when either truth is missing).
    """
    from ..pose import pose_error

    out = []
    for r in recognitions:
        j = pairs[r.scan] if 0 <= r.scan < len(pairs) else -1
        truth = sent[j].true_pose if j >= 0 else None
        place_true = tmap[r.place].true_pose
        if truth is None or place_true is None:
            out.append(r)
            continue
        d, a = pose_error(place_true @ r.T_place_scan, truth)
        out.append(dataclasses.replace(r, error_m=d, error_rad=a, seq=int(sent[j].seq)))
    return out


# -------------------------------------------------------------------------------- the run
def run_live(map_path: str | os.PathLike, out_dir: str | os.PathLike, protocol: str, *,
             seconds: float = 60.0, seed: int = 0, start_time: float = 0.0,
             baud: int | None = None, matcher: str = "mcs", backlog: int | None = None,
             extra_args: Sequence[str] = (), python: str | None = None,
             env: dict[str, str] | None = None, timeout: float | None = None) -> LiveReport:
    """Stream the simulated corridor from an emulator to ``mcsmatch capture --map`` and judge it.

    Parameters
    ----------
    map_path : path
        A saved map of the corridor (:func:`sim_map`, then ``TopologicalMap.save``).
    out_dir : path
        Where the capture's log (``capture.log``) and output (``capture.out``) go.
    protocol : str
        A protocol of the table with an emulator, served as ``mcsmatch emulate`` serves it
        (:func:`~mcsmatch.devices.pty.make_emulator`): the LMS200 (180 degrees at 0.5 degree,
        its mirror rate 37.5 scans/s, reached at ``baud=500000``), the URG-04LX on USB (682
        beams, 10 scans/s).
    seconds : float
        Recording time (``capture --seconds``).
    seed : int
        The emulator's simulator seed (the people and the noise; the walls are the map's).
    start_time : float
        Route time (s) of the emulator's first scan
        (:class:`~mcsmatch.devices.emulation.SimulatedScans`); 0: the route's start, as
        ``mcsmatch emulate`` streams it.
    baud : int, optional
        ``capture --baud`` (the LMS's full rate needs 500000; default: the CLI's).
    matcher : str
    backlog : int, optional
        ``capture --backlog`` (default: the CLI's).
    extra_args : sequence of str
        More ``capture`` options (e.g. ``--min-matches 5``).
    python : str, optional
        Interpreter for the CLI (default this one); ``env`` its environment (default this
        process's, with this package first on ``PYTHONPATH``).
    timeout : float, optional
        Seconds to wait for the capture to end (default ``seconds + 120``).

    Returns
    -------
    LiveReport

    Raises
    ------
    DeviceError
        The capture failed (its exit code and last output lines are in the message) or the
        emulator broke.
    """
    from ..io.carmen import read_carmen
    from ..recognition import TopologicalMap
    from .emulation import SimulatedScans
    from .pty import PtyServer, make_emulator

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / "capture.log"
    tmap = TopologicalMap.load(map_path)
    emu = make_emulator(protocol, seed=seed)
    if start_time:
        if not isinstance(getattr(emu, "source", None), SimulatedScans):
            raise DeviceError(f"run_live: the {protocol} emulator does not render the simulator, "
                              "so start_time cannot move it")
        emu.source.start_time = start_time
    if env is None:
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = os.pathsep.join([root] + [p for p in env.get(
            "PYTHONPATH", "").split(os.pathsep) if p])
    srv = PtyServer(emu, seed=seed)
    cmd = [python or sys.executable, "-m", "mcsmatch.cli", "capture", "--port", srv.url,
           "--protocol", protocol, "--out", str(log_path), "--map", str(map_path),
           "--matcher", matcher, "--seconds", f"{seconds:g}"]
    if baud is not None:
        cmd += ["--baud", str(baud)]
    if backlog is not None:
        cmd += ["--backlog", str(backlog)]
    cmd += list(extra_args)
    report = LiveReport(protocol=protocol, command=[c if c != srv.url else "PTY" for c in cmd])
    with srv:
        t0 = time.monotonic()
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env,
                              timeout=timeout if timeout is not None else seconds + 120)
        logger.info("capture ran %.1f s", time.monotonic() - t0)
        sent = list(emu.sent)
    (out / "capture.out").write_text(proc.stdout + proc.stderr)
    if srv.error is not None:
        raise DeviceError(f"the {protocol} emulator failed: {srv.error}")
    lines = proc.stdout.splitlines()
    if proc.returncode != 0:
        tail = "\n".join((proc.stdout + proc.stderr).strip().splitlines()[-5:])
        raise DeviceError(f"capture exited with {proc.returncode}:\n{tail}")
    for line in lines:
        if m := _CAPTURED.match(line):
            report.seconds = float(m["s"])
            report.scans_per_second = float(m["rate"])
        elif m := _RECOG.match(line):
            report.scans_processed = int(m["done"])
            report.recognition_per_second = float(m["rate"])
            report.scans_skipped = int(m["skipped"] or 0)
    log = read_carmen(log_path)
    report.scans_logged = len(log.scans)
    report.scans_sent = len(sent)
    pairs = pair_log_with_sent(log.scans, sent)
    report.unpaired = sum(p < 0 for p in pairs)
    report.recognitions = judge(parse_recognitions(lines), tmap, log.scans, sent, pairs)
    return report
