"""CARMEN log files: read FLASER / RAWLASER / ROBOTLASER scans with odometry, write ROBOTLASER1.

The reader turns a CARMEN log (plain text or gzip, recognised by its magic bytes) into
:class:`~mcsmatch.scan.Scan` objects, the input of the pipeline
``scan -> features -> matcher -> pose -> place decision``. The writer records scans incrementally
(live capture) so that the file is a complete, readable log after every scan.

Format (CARMEN ``logger/writelog.c``, see PROTOCOLS.md Part 3): one message per line, fields
separated by spaces, every message ending in ``ipc_timestamp ipc_hostname logger_timestamp``.

========================  =====================================================================
message                   fields after the keyword (before the three trailing fields)
========================  =====================================================================
``FLASER``                ``n r_1..r_n x y theta odom_x odom_y odom_theta``
``RAWLASER1``..``4``      ``laser_type start_angle fov resolution max_range accuracy
                          remission_mode n r_1..r_n n_rem m_1..m_k``
``ROBOTLASER1``, ``2``    as RAWLASER, then ``laser_x laser_y laser_theta robot_x robot_y
                          robot_theta tv rv forward_safety side_safety turn_axis``
``ODOM``                  ``x y theta tv rv accel``
``PARAM``                 ``name value`` (older logs end in ``nohost 0``: two trailing fields)
========================  =====================================================================

Conventions of this reader
--------------------------
* **Which laser.** One log may hold several lasers (front/rear, or the same laser as both
  RAWLASER1 and ROBOTLASER1). By default the first laser message type met in the file is read
  and the others are ignored; pass ``laser="ROBOTLASER2"`` (etc.) to choose. ``RLASER`` (old rear
  laser) and unknown message types are ignored, never errors.
* **Beam angles.** RAWLASER / ROBOTLASER: ``start_angle + k * resolution``. FLASER carries no
  angles (DATASETS.md): beams start at -90 degrees; n = 180 or 360 step 180/n degrees (the last
  beam at +89 or +89.5 degrees); n = 181 or 361, and any other n, spread 180 degrees inclusive.
* **Maximum range** (:attr:`Scan.max_range`; readings ``>=`` it are "no return"). RAWLASER /
  ROBOTLASER: the line's own ``maximum_range`` field. FLASER has none, so per file, in order
  (issue 12.1: never from the largest value seen, so one corrupt 500 m reading changes nothing):

  1. ``max_range=``, when given.
  2. The laser's **no-return code**, when the readings show one: a value read at 10 or more
     bearings in two or more scans (or within 5 mm of a known code: 32.767, 50, 81.83, 81.91 m)
     that stands out, with fewer real readings in the metre below it than its own count and at
     most a tenth of its count above it; the highest such value. ``max_range`` is then 1 mm
     below the smallest value within 0.1 m under the code that is repeated, near a known code,
     or the code itself (so a lone real reading in the margin, like aces' 49.91 under its 50.0
     code, stays valid). The spread test keeps a standing robot's farthest beam (one bearing,
     however many scans) and one corrupt line of identical values from passing as the code.
  3. The declared PARAM ``laser_front_laser_max_range`` / ``robot_front_laser_max``.
  4. :data:`DEFAULT_FLASER_MAX_RANGE`, 81.91 m (the largest SICK code).

  The code comes before the PARAMs because the PARAMs of real logs are consumers' settings, not
  the laser's: csail declares ``robot_front_laser_max 50`` and Edmonton 10, yet their no-return
  codes are 81.91 and about 51.15 m and Edmonton has real readings above 10 m. On all eight
  Radish logs this gives the same maximum range as the earlier largest-value rule. Readings
  above what the laser can report (the code, the declared or default maximum, a line's own
  field) are read as no-returns, counted in :attr:`CarmenLog.n_out_of_range`, and announced by
  one ``UserWarning``; :attr:`CarmenLog.n_no_return` counts every no-return reading.
* **Minimum range.** :data:`MIN_RANGE` (1 mm): a logged 0.000 means "no measurement" (the
  writer also writes unknown readings as 0.000).
* **Odometry.** Each laser line is paired with the *last* ODOM line before it in file order (ODOM
  timestamps are not monotonic; in the GMapping logs the last ODOM before a FLASER has exactly
  the FLASER's logger timestamp). In a log with no ODOM line at all, the laser line's own odometry
  triple is used (FLASER ``odom_*``, ROBOTLASER ``robot_*``). A laser line before the first ODOM
  line of a log that has ODOM lines gets ``odometry=None``. RAWLASER lines have no pose.
* **GMapping's injected ODOM lines.** The ``*-corrected`` logs are GMapping outputs: right after
  each FLASER comes an ``ODOM`` line repeating the FLASER's *corrected* pose (timestamp 0). It is
  not odometry and is never paired (an ODOM line after a ROBOTLASER line whose laser pose equals
  its robot pose is the robot standing still, not a copy). In such a log (at least one injected
  line) a laser line with no raw ODOM line since the previous laser line gets ``odometry=None``
  rather than stale odometry: keyframes are by construction taken after motion. Örebro's log has
  no raw odometry at all (its ODOM lines are all corrected poses), so most of its scans have
  ``odometry=None``.
* **Ground truth.** ``ground_truth="laser"``: ``true_pose`` is the laser pose (FLASER's first
  triple, ROBOTLASER's ``laser_*``); ``"none"``: ``None``; ``"auto"`` (default): like ``"laser"``
  for FLASER (the SLAM-corrected pose of the ``*-corrected`` logs), and for ROBOTLASER unless the
  laser pose equals the line's own robot pose within 1e-6 (the writer's way of saying "no ground
  truth"). ``"auto"`` cannot tell a raw log's odometric laser pose from a corrected one: use
  ``"none"`` for raw logs.
* **Timestamps** are the ``logger_timestamp`` (last field). Logs with constant or zero stamps
  (Belgioioso, Örebro) read fine; use :attr:`Scan.index` as the time axis there.
* **Errors.** A missing or unreadable file raises :class:`~mcsmatch.errors.LogFormatError` (its
  ``__cause__`` is the ``OSError``). A malformed line (wrong token count, non-numeric field, NaN
  pose, negative range) raises ``LogFormatError`` naming ``file:line`` with
  ``on_error="raise"``; with ``on_error="warn"`` it is logged, skipped, recorded in
  :attr:`CarmenLog.skipped`, and one :class:`UserWarning` with the count is issued at the end.
  An empty file or one with no scans gives a :class:`CarmenLog` with no scans; a file that is not
  a CARMEN log at all (no line starts with an upper-case message name, or binary data) raises
  "not a CARMEN log" whatever ``on_error`` says (issue 12.15).
* **Logs cut short** (a killed capture, a full disk; issues 12.2, 12.3): a truncated or corrupt
  gzip stream, and an incomplete last line (no newline, and it does not parse), end the log
  there, whatever ``on_error`` says: every complete line before is read, one ``UserWarning``
  says where, and :attr:`CarmenLog.truncated` says why. A gzip file with nothing readable raises.
"""

from __future__ import annotations

import gzip
import io
import logging
import math
import os
import re
import warnings
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from ..errors import LogFormatError, MCSMatchError, ScanError
from ..geometry import Pose2D
from ..scan import Scan

__all__ = [
    "CarmenLog",
    "read_carmen",
    "iter_carmen",
    "CarmenWriter",
    "write_carmen",
    "LASER_MESSAGES",
    "MIN_RANGE",
]

logger = logging.getLogger(__name__)

#: Laser message types the reader understands.
LASER_MESSAGES = (
    "FLASER",
    "ROBOTLASER1",
    "ROBOTLASER2",
    "RAWLASER1",
    "RAWLASER2",
    "RAWLASER3",
    "RAWLASER4",
)
#: Readings below this (metres) are "unknown": CARMEN logs write 0 for "no measurement".
MIN_RANGE = 1e-3
#: Width (metres) of the no-return cluster below the largest FLASER reading.
NO_RETURN_MARGIN = 0.1
#: No-return codes seen in public CARMEN logs (metres): SICK 32.767 (mm mode), 50, 81.83, 81.91.
KNOWN_NO_RETURN_CODES = (32.767, 50.0, 81.83, 81.91)
#: PARAM names that may state the front laser's maximum range (checked in this order).
MAX_RANGE_PARAMS = ("laser_front_laser_max_range", "robot_front_laser_max")
#: FLASER maximum range when the file shows no no-return code and declares none: 81.91 m, the
#: largest range code of the SICK LMS/PLS lasers CARMEN's FLASER message was written for (8191
#: cm, 13 bits); readings at or above it are no-returns.
DEFAULT_FLASER_MAX_RANGE = 81.91
_MIN_CLUSTER_MODE = 10
_POSE_EQUAL_TOL = 1e-6
_GZIP_MAGIC = b"\x1f\x8b"

_ON_ERROR = ("raise", "warn")
_GROUND_TRUTH = ("auto", "none", "laser")


@dataclass(frozen=True, eq=False)
class CarmenLog:
    """The scans and parameters read from one CARMEN log.

    Attributes
    ----------
    path : str
        The file read.
    scans : list of Scan
        Scans in file order, ``scans[k].index == k``.
    params : dict of str to str
        ``PARAM name value`` lines (a later line overrides an earlier one).
    skipped : list of (int, str)
        ``(line number, reason)`` of the malformed lines skipped with ``on_error="warn"``
        (line numbers start at 1).
    laser : str or None
        The laser message type the scans came from (``None`` when the log has no laser line).
    max_range : float or None
        The maximum range chosen for FLASER scans (see the module notes), ``None`` without FLASER.
    max_range_source : str or None
        Where that came from: ``"no-return code 81.83 m"``, ``"PARAM robot_front_laser_max"``,
        ``"default (SICK's largest code)"`` or ``"max_range="``.
    n_no_return : int
        Readings at or above their scan's maximum range (no-returns), over the scans returned.
    n_out_of_range : int
        Of those, readings above what the laser can report (above the FLASER no-return code or
        the declared maximum, above a RAWLASER/ROBOTLASER line's own ``maximum_range``): a
        corrupt line or a foreign laser. Read as no-returns; a ``UserWarning`` gives the count.
    truncated : str or None
        Why the log ends early (a truncated gzip stream, an incomplete last line), else None.
    """

    path: str
    scans: list[Scan]
    params: dict[str, str]
    skipped: list[tuple[int, str]] = field(default_factory=list)
    laser: str | None = None
    max_range: float | None = None
    max_range_source: str | None = None
    n_no_return: int = 0
    n_out_of_range: int = 0
    truncated: str | None = None

    def __len__(self) -> int:
        return len(self.scans)

    def __iter__(self) -> Iterator[Scan]:
        return iter(self.scans)

    def __getitem__(self, k: int) -> Scan:
        return self.scans[k]

    def __repr__(self) -> str:
        return (f"CarmenLog(path={self.path!r}, scans={len(self.scans)}, laser={self.laser}, "
                f"params={len(self.params)}, skipped={len(self.skipped)})")


# ----------------------------------------------------------------------------------------------
# line parsing
# ----------------------------------------------------------------------------------------------
class _BadLine(Exception):
    """A malformed line; the message says why (file and line are added by the caller)."""


@dataclass(slots=True)
class _Raw:
    """A parsed laser line before it becomes a Scan."""

    line: int
    kind: str
    ranges: NDArray[np.float64]
    angles: NDArray[np.float64] | None  # None for FLASER (derived from n)
    max_range: float | None  # None for FLASER (chosen per file)
    laser_pose: tuple[float, float, float] | None
    robot_pose: tuple[float, float, float] | None
    timestamp: float


def _floats(tokens: list[str], what: str) -> NDArray[np.float64]:
    try:
        return np.array(tokens, dtype=np.float64)
    except ValueError as exc:
        bad = next((t for t in tokens if not _is_float(t)), "?")
        raise _BadLine(f"{what}: non-numeric value {bad!r}") from exc


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _int(token: str, what: str) -> int:
    try:
        value = int(token)
    except ValueError:
        try:
            f = float(token)
        except ValueError:
            raise _BadLine(f"{what}: not an integer: {token!r}") from None
        if not f.is_integer():
            raise _BadLine(f"{what}: not an integer: {token!r}") from None
        value = int(f)
    if value < 0:
        raise _BadLine(f"{what}: negative count {value}")
    return value


def _pose(values: NDArray[np.float64], what: str) -> tuple[float, float, float]:
    if not np.all(np.isfinite(values)):
        raise _BadLine(f"{what}: non-finite pose {values.tolist()}")
    return (float(values[0]), float(values[1]), float(values[2]))


def _timestamp(tokens: list[str]) -> float:
    """logger_timestamp (last field); falls back to ipc_timestamp, then 0, if not finite."""
    for tok in (tokens[-1], tokens[-3]):
        try:
            t = float(tok)
        except ValueError:
            continue
        if math.isfinite(t):
            return t
    return 0.0


def _check_ranges(ranges: NDArray[np.float64], kind: str) -> None:
    if np.any(ranges < 0):  # NaN compares False: NaN readings are "unknown", allowed
        raise _BadLine(f"{kind}: negative range reading {float(ranges[ranges < 0][0])}")


def _parse_flaser(tokens: list[str]) -> _Raw:
    if len(tokens) < 2:
        raise _BadLine(f"{tokens[0]} expects at least 2 tokens, got {len(tokens)}")
    n = _int(tokens[1], "FLASER num_readings")
    want = n + 11
    if len(tokens) != want:
        raise _BadLine(f"FLASER expects {want} tokens, got {len(tokens)}")
    ranges = _floats(tokens[2:2 + n], "FLASER ranges")
    _check_ranges(ranges, "FLASER")
    poses = _floats(tokens[2 + n:8 + n], "FLASER poses")
    return _Raw(
        line=0, kind="FLASER", ranges=ranges, angles=None, max_range=None,
        laser_pose=_pose(poses[:3], "FLASER laser pose"),
        robot_pose=_pose(poses[3:], "FLASER odometry pose"),
        timestamp=_timestamp(tokens),
    )


def _parse_rawlaser(tokens: list[str], robot: bool) -> _Raw:
    kind = tokens[0]
    if len(tokens) < 9:
        raise _BadLine(f"{kind} expects at least 9 tokens, got {len(tokens)}")
    head = _floats(tokens[1:8], f"{kind} header")
    n = _int(tokens[8], f"{kind} num_readings")
    if len(tokens) < 10 + n:
        raise _BadLine(f"{kind} expects at least {10 + n} tokens, got {len(tokens)}")
    k = _int(tokens[9 + n], f"{kind} num_remissions")
    tail = 11 + 3 if robot else 3
    want = 10 + n + k + tail
    if len(tokens) != want:
        raise _BadLine(f"{kind} expects {want} tokens, got {len(tokens)}")
    _, start, _fov, res, max_range, _acc, _mode = head
    if not (math.isfinite(start) and math.isfinite(res) and (res > 0 or n <= 1)):
        raise _BadLine(f"{kind}: bad start_angle/resolution {start}, {res}")
    ranges = _floats(tokens[9:9 + n], f"{kind} ranges")
    _check_ranges(ranges, kind)
    laser_pose = robot_pose = None
    if robot:
        p = 10 + n + k
        poses = _floats(tokens[p:p + 6], f"{kind} poses")
        laser_pose = _pose(poses[:3], f"{kind} laser pose")
        robot_pose = _pose(poses[3:], f"{kind} robot pose")
    mr = float(max_range) if math.isfinite(max_range) and max_range > MIN_RANGE else None
    return _Raw(
        line=0, kind=kind, ranges=ranges, angles=start + res * np.arange(n), max_range=mr,
        laser_pose=laser_pose, robot_pose=robot_pose, timestamp=_timestamp(tokens),
    )


def _parse_odom(tokens: list[str]) -> tuple[float, float, float]:
    if len(tokens) != 10:
        raise _BadLine(f"ODOM expects 10 tokens, got {len(tokens)}")
    return _pose(_floats(tokens[1:4], "ODOM pose"), "ODOM")


def _parse_param(tokens: list[str]) -> tuple[str, str]:
    if len(tokens) < 3:
        raise _BadLine(f"PARAM expects at least 3 tokens, got {len(tokens)}")
    value = " ".join(tokens[2:-3]) if len(tokens) >= 7 else tokens[2]
    return tokens[1], value


def flaser_angles(n: int) -> NDArray[np.float64]:
    """Beam angles (radians, shape ``(n,)``) of an ``n``-beam FLASER line.

    Beams start at -90 degrees; n = 180 or 360 step 180/n degrees (last beam at +89 / +89.5);
    any other n (181 and 361 included) spreads 180 degrees inclusive. O(n).
    """
    if n <= 1:
        return np.full(n, -math.pi / 2)
    step = math.pi / n if n in (180, 360) else math.pi / (n - 1)
    return -math.pi / 2 + step * np.arange(n)


# ----------------------------------------------------------------------------------------------
# file access
# ----------------------------------------------------------------------------------------------
class _LogFile:
    """A log opened as text (gunzipped when it starts with the gzip magic), closing everything.

    ``position()`` is the byte offset reached in the file on disk (compressed bytes for gzip),
    for progress reports.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        name = os.fspath(path)
        try:
            self.raw: IO[bytes] = open(name, "rb")  # noqa: SIM115 - closed by close()
        except OSError as exc:
            raise LogFormatError(f"cannot open log ({exc.strerror or exc})", path=name) from exc
        try:
            magic = self.raw.read(2)
            self.raw.seek(0)
            self.size = os.fstat(self.raw.fileno()).st_size
        except OSError as exc:
            self.raw.close()
            raise LogFormatError(f"cannot read log ({exc})", path=name) from exc
        self.gzip = magic == _GZIP_MAGIC
        stream: Any = gzip.GzipFile(fileobj=self.raw, mode="rb") if self.gzip else self.raw
        self._stream = stream
        # utf-8-sig: a byte-order mark must not hide the first line's message type
        self.text = io.TextIOWrapper(stream, encoding="utf-8-sig", errors="replace",
                                     newline=None)

    def position(self) -> int:
        try:
            return self.raw.tell()
        except (OSError, ValueError):
            return 0

    def __enter__(self) -> _LogFile:
        return self

    def __exit__(self, *exc: object) -> None:
        for f in (self.text, self._stream, self.raw):
            try:
                f.close()
            except (OSError, EOFError, zlib.error, ValueError):
                pass


#: CARMEN message names are upper-case words (FLASER, ODOM, PARAM, NEFF, SYNC, TRUEPOS ...).
_MESSAGE_NAME = re.compile(r"[A-Z][A-Z0-9_]*\Z")
_PROGRESS_LINES = 4096  # lines between progress calls


class _Parser:
    """Walks the lines of one log and yields raw laser records with their paired odometry.

    One pass, O(total tokens). Errors are raised or recorded according to ``on_error``.
    """

    def __init__(self, path: str | os.PathLike, on_error: str, laser: str | None, *,
                 quiet: bool = False, progress: Any = None):
        self.path = os.fspath(path)
        self.progress = progress
        self.truncated: str | None = None  # why the log ends early (damaged gzip, cut line)
        self.n_lines = 0  # non-blank, non-comment lines
        self.n_named = 0  # ... of which start with a CARMEN-style message name
        self.binary = False
        self.quiet = quiet  # record bad lines without logging (the survey pass of iter_carmen)
        self.name = os.path.basename(self.path)
        self.on_error = on_error
        self.laser = laser
        self.params: dict[str, str] = {}
        self.skipped: list[tuple[int, str]] = []
        self.n_odom = 0
        self.n_injected = 0
        self.flaser_ranges: list[NDArray[np.float64]] = []

    def _fail(self, line: int, reason: str) -> None:
        if self.on_error == "raise":
            raise LogFormatError(reason, path=self.name, line=line)
        if not self.quiet:  # at INFO: the one UserWarning at the end sums them up
            logger.info("%s:%d: %s (line skipped)", self.name, line, reason)
        self.skipped.append((line, reason))

    def records(self, *, survey: bool = False) -> Iterator[tuple[_Raw, tuple | None, bool]]:
        """Yield ``(raw laser record, last raw ODOM pose before it or None, fresh)`` in order.

        ``fresh``: that ODOM line came after the previous laser line. With ``survey`` only counts
        ODOM lines, collects FLASER ranges and params, yields nothing.
        """
        odom: tuple[float, float, float] | None = None
        fresh = False
        after_laser: tuple[float, float, float] | None = None  # pose of the line just before
        lineno = 0
        with _LogFile(self.path) as log:
            fh = log.text
            try:
                for lineno, line in enumerate(fh, start=1):  # noqa: B007 - used after the loop
                    if self.progress is not None and lineno % _PROGRESS_LINES == 0:
                        self.progress(log.position(), log.size)
                    tokens = line.split()
                    if not tokens or tokens[0].startswith("#"):
                        continue
                    self.n_lines += 1
                    kind = tokens[0]
                    if _MESSAGE_NAME.match(kind):
                        self.n_named += 1
                    elif "\x00" in line or "\ufffd" in line:
                        self.binary = True
                    just_after, after_laser = after_laser, None
                    try:
                        if kind == "ODOM":
                            pose = _parse_odom(tokens)
                            self.n_odom += 1
                            if _same_pose(pose, just_after):
                                self.n_injected += 1  # GMapping's copy of the corrected pose
                            else:
                                odom, fresh = pose, True
                        elif kind == "PARAM":
                            name, value = _parse_param(tokens)
                            self.params[name] = value
                        elif kind in LASER_MESSAGES:
                            if self.laser is None:
                                self.laser = kind
                            if kind != self.laser:
                                continue
                            if kind == "FLASER":
                                raw = _parse_flaser(tokens)
                                if survey:
                                    self.flaser_ranges.append(raw.ranges)
                            else:
                                raw = _parse_rawlaser(tokens, kind.startswith("ROBOT"))
                            raw.line = lineno
                            # an ODOM line next that repeats this laser pose is GMapping's
                            # (which writes its corrected pose into both FLASER triples), but
                            # for a ROBOTLASER whose laser pose is its robot pose (the writer's
                            # "no ground truth") it is the robot's own next pose (standing still)
                            after_laser = raw.laser_pose if kind == "FLASER" or not _same_pose(
                                raw.laser_pose, raw.robot_pose) else None
                            if not survey:
                                yield raw, odom, fresh
                            fresh = False
                    except _BadLine as exc:
                        if not line.endswith("\n"):  # the last line, cut short (disk full, kill)
                            self._truncated(lineno, f"the last line is incomplete ({exc})")
                        else:
                            self._fail(lineno, str(exc))
            except (EOFError, zlib.error, gzip.BadGzipFile, OSError) as exc:
                if self.n_lines == 0:
                    raise LogFormatError(f"corrupt compressed stream, nothing readable ({exc})",
                                         path=self.name) from exc
                self._truncated(lineno + 1, f"the compressed stream is truncated or corrupt after"
                                f" line {lineno} ({exc}); every complete line before it was read")
            if self.progress is not None:
                self.progress(log.size, log.size)
        self._check_is_carmen()

    def _truncated(self, line: int, reason: str) -> None:
        """A log cut short (killed capture, full disk): keep what came before, say so."""
        self.truncated = f"line {line}: {reason}"
        if not self.quiet:  # the UserWarning of finish_warnings says it to the user
            logger.debug("%s:%d: %s", self.name, line, reason)

    def _check_is_carmen(self) -> None:
        """Refuse a file that is not a CARMEN log at all (issue 12.15), whatever ``on_error``."""
        mostly_binary = self.binary and self.n_named * 2 < self.n_lines
        if self.n_lines and (self.n_named == 0 or mostly_binary):
            what = "binary data" if self.binary else "text"
            raise LogFormatError(
                f"not a CARMEN log: {what}, and {self.n_named} of its {self.n_lines} lines start "
                "with a CARMEN message name (FLASER, ROBOTLASER1, RAWLASER1, ODOM, PARAM ...)",
                path=self.name)

    def finish_warnings(self) -> None:
        if self.truncated:
            warnings.warn(f"{self.name}: log ends early, {self.truncated}", UserWarning,
                          stacklevel=3)
        if self.skipped:
            warnings.warn(
                f"{self.name}: skipped {len(self.skipped)} malformed line(s); "
                f"first at line {self.skipped[0][0]}: {self.skipped[0][1]}",
                UserWarning,
                stacklevel=3,
            )


@dataclass(frozen=True, slots=True)
class _MaxRange:
    """The FLASER maximum range of one file and where it came from."""

    value: float
    source: str  # "no-return code 81.83 m", "PARAM robot_front_laser_max", "default"
    ceiling: float  # the largest reading the laser can report: readings above are out of range


def _choose_max_range(ranges: list[NDArray[np.float64]], params: dict[str, str]) -> _MaxRange:
    """The FLASER maximum range of one file (see the module notes). O(R log R), R readings."""
    allr = np.concatenate(ranges) if ranges else np.zeros(0)
    scan_of = np.repeat(np.arange(len(ranges)), [r.size for r in ranges])
    beam_of = np.concatenate([np.arange(r.size) for r in ranges]) if ranges else scan_of
    finite = np.isfinite(allr)
    allr, scan_of, beam_of = allr[finite], scan_of[finite], beam_of[finite]
    code = _no_return_code(allr, scan_of, beam_of)
    if code is not None:
        values, counts = np.unique(allr[(allr >= code - NO_RETURN_MARGIN) & (allr <= code)],
                                   return_counts=True)
        codes = np.asarray(KNOWN_NO_RETURN_CODES)
        near_code = np.min(np.abs(values[:, None] - codes[None, :]), axis=1) <= 0.005
        # no-return values: repeated, a known code, or the code itself (a lone real reading in
        # the margin, like aces' 49.91 below its 50.0 code, stays valid)
        keep = (counts >= 2) | near_code | (values == code)
        value = max(float(values[keep].min()) - 1e-3, 2 * MIN_RANGE)
        return _MaxRange(value, f"no-return code {code:g} m", code)
    for name in MAX_RANGE_PARAMS:
        try:
            declared = float(params.get(name, "nan"))
        except ValueError:
            continue
        if math.isfinite(declared) and declared > 2 * MIN_RANGE:
            return _MaxRange(declared, f"PARAM {name}", declared)
    return _MaxRange(DEFAULT_FLASER_MAX_RANGE, "default (SICK's largest code)",
                     DEFAULT_FLASER_MAX_RANGE)


def _no_return_code(allr: NDArray[np.float64], scan_of: NDArray[np.intp],
                    beam_of: NDArray[np.intp]) -> float | None:
    """The laser's no-return code in these readings, or None (see the module notes).

    ``allr`` holds every finite reading, ``scan_of`` / ``beam_of`` the scan and beam index of
    each. A candidate is a value read at :data:`_MIN_CLUSTER_MODE` (10) or more bearings in two
    or more scans, or one within 5 mm of a known code. A laser reports its code wherever a beam
    sees nothing, so at many bearings and in many scans (52 to 361 bearings and 6 to 414 scans
    in the eight Radish logs); a real surface seen by one beam of a standing robot, or one
    corrupt line of identical values, is no candidate however often it repeats. A candidate is
    the code when it stands out: fewer real readings in the metre below it (down to 0.1 m
    under it) than its own count, and at most a tenth of its count above it (readings above
    the code are out of range: a corrupt line, a foreign laser). The highest such candidate
    wins. O(R log R), plus O(R) for the spread of each value that passes the count tests.
    """
    if allr.size == 0:
        return None
    values, counts = np.unique(allr, return_counts=True)
    cum = np.concatenate([[0], np.cumsum(counts)])  # readings below values[i]: cum[i]
    total = int(cum[-1])
    codes = np.asarray(KNOWN_NO_RETURN_CODES)
    near_known = np.min(np.abs(values[:, None] - codes[None, :]), axis=1) <= 0.005
    cand = np.flatnonzero((counts >= _MIN_CLUSTER_MODE) | near_known)
    best_below = np.maximum.accumulate(counts[cand]) if cand.size else cand
    for j in range(cand.size - 1, -1, -1):
        i = int(cand[j])
        v, c = float(values[i]), int(counts[i])
        above = total - int(cum[i + 1])
        if above > int(best_below[j]) // 10:
            return None  # readings above only grow further down: no candidate left qualifies
        if above > c // 10:
            continue
        lo = int(np.searchsorted(values, v - 1.0, side="left"))
        hi = int(np.searchsorted(values, v - NO_RETURN_MARGIN, side="left"))
        if int(cum[hi] - cum[lo]) >= c:
            continue
        if not near_known[i]:  # the spread, checked last: O(R) for the few values that get here
            at = allr == v
            if (np.unique(beam_of[at]).size < _MIN_CLUSTER_MODE
                    or np.unique(scan_of[at]).size < 2):
                continue
        return v
    return None


def _same_pose(a: tuple | None, b: tuple | None) -> bool:
    """Both poses known and equal within :data:`_POSE_EQUAL_TOL` (metres and radians)."""
    return (a is not None and b is not None
            and bool(np.allclose(a, b, rtol=0.0, atol=_POSE_EQUAL_TOL)))


def _check_options(on_error: str, ground_truth: str, max_scans: int | None = None) -> None:
    if on_error not in _ON_ERROR:
        raise ValueError(f"on_error must be one of {_ON_ERROR}, got {on_error!r}")
    if ground_truth not in _GROUND_TRUTH:
        raise ValueError(f"ground_truth must be one of {_GROUND_TRUTH}, got {ground_truth!r}")
    if max_scans is not None and (not isinstance(max_scans, int) or max_scans < 0):
        raise ValueError(f"max_scans must be a non-negative int or None, got {max_scans!r}")


def _make_scan(raw: _Raw, odom: tuple | None, *, index: int, has_odom: bool,
               flaser_max: float | None, ground_truth: str) -> Scan:
    if has_odom:
        odometry = odom  # None when stale in a GMapping log (see the module notes)
    else:
        odometry = raw.robot_pose
    true_pose = None
    if raw.laser_pose is not None and ground_truth != "none":
        true_pose = raw.laser_pose
        if ground_truth == "auto" and raw.kind != "FLASER" and _same_pose(raw.laser_pose,
                                                                          raw.robot_pose):
            true_pose = None
    angles = flaser_angles(raw.ranges.size) if raw.angles is None else raw.angles
    max_range = raw.max_range if raw.max_range is not None else flaser_max
    if max_range is None:
        finite = raw.ranges[np.isfinite(raw.ranges)]
        max_range = float(finite.max()) + 1e-3 if finite.size else 81.91
    return Scan(
        ranges=raw.ranges,
        angles=angles,
        timestamp=raw.timestamp,
        odometry=None if odometry is None else Pose2D(*odometry),
        true_pose=None if true_pose is None else Pose2D(*true_pose),
        max_range=max_range,
        min_range=min(MIN_RANGE, max_range / 2),
        index=index,
    )


def _scans(parser: _Parser, records: Iterable[tuple[_Raw, tuple | None, bool]], *,
           has_odom: bool, gmapping: bool, flaser_max: float | None, ground_truth: str,
           max_scans: int | None) -> Iterator[Scan]:
    k = 0
    for raw, odom, fresh in records:
        if max_scans is not None and k >= max_scans:
            return
        if gmapping and not fresh:
            odom = None
        try:
            scan = _make_scan(raw, odom, index=k, has_odom=has_odom, flaser_max=flaser_max,
                              ground_truth=ground_truth)
        except ScanError as exc:
            parser._fail(raw.line, f"{raw.kind}: {exc}")
            continue
        k += 1
        yield scan


# ----------------------------------------------------------------------------------------------
# public readers
# ----------------------------------------------------------------------------------------------
def read_carmen(
    path: str | os.PathLike,
    *,
    on_error: str = "raise",
    ground_truth: str = "auto",
    max_scans: int | None = None,
    laser: str | None = None,
    max_range: float | None = None,
    progress: Any = None,
) -> CarmenLog:
    """Read a CARMEN log (plain or gzip) into scans with odometry and ground-truth poses.

    Parameters
    ----------
    path : str or os.PathLike
        The log file; gzip is recognised by its magic bytes, whatever the suffix.
    on_error : {"raise", "warn"}
        ``"raise"``: a malformed line raises :class:`LogFormatError` (``"file:line: why"``).
        ``"warn"``: it is logged, skipped and listed in :attr:`CarmenLog.skipped`; one
        ``UserWarning`` with the count is issued.
    ground_truth : {"auto", "none", "laser"}
        Where :attr:`Scan.true_pose` comes from (see the module notes).
    max_scans : int, optional
        Stop after this many scans.
    laser : str, optional
        Laser message type to read (one of :data:`LASER_MESSAGES`); default: the first one met.
    max_range : float, optional
        Force :attr:`Scan.max_range` (metres) for every scan instead of the per-file choice.
    progress : callable, optional
        ``progress(bytes read, file size)`` every few thousand lines (compressed bytes for
        gzip), for a progress display; the reader itself never prints.

    The whole file is parsed even with ``max_scans`` (the FLASER maximum range is chosen per
    file), so a malformed line anywhere counts.

    Returns
    -------
    CarmenLog
        Scans: ``ranges`` ``(n,)`` metres, ``angles`` ``(n,)`` radians, ``index`` = position.

    Raises
    ------
    LogFormatError
        Missing/unreadable file, or (``on_error="raise"``) a malformed line.
    ValueError
        An unknown option value.

    Notes
    -----
    One pass over the file, O(total tokens); the 910-scan Intel log (14541 ODOM lines, 450 kB
    gzip) reads in about 0.2 s. Feeds the scan stage of Bailey et al. (§3 takes scans).

    Examples
    --------
    >>> import tempfile, os
    >>> d = tempfile.mkdtemp(); p = os.path.join(d, "x.log")
    >>> write_carmen(p, [Scan.from_fov([1.0, 2.0, 3.0], timestamp=1.5)])
    1
    >>> log = read_carmen(p)
    >>> len(log.scans), log.scans[0].ranges.tolist(), log.scans[0].timestamp
    (1, [1.0, 2.0, 3.0], 1.5)
    """
    _check_options(on_error, ground_truth, max_scans)
    if laser is not None and laser not in LASER_MESSAGES:
        raise ValueError(f"laser must be one of {LASER_MESSAGES}, got {laser!r}")
    parser = _Parser(path, on_error, laser, progress=progress)
    records = list(parser.records())
    flaser = [r.ranges for r, _, _ in records if r.kind == "FLASER"]
    if max_range is not None:
        chosen: _MaxRange | None = _MaxRange(max_range, "max_range=", max_range)
        for raw, _, _ in records:
            raw.max_range = max_range
    else:
        chosen = _choose_max_range(flaser, parser.params) if flaser else None
    flaser_max = None if chosen is None else chosen.value
    scans = list(_scans(parser, records, has_odom=parser.n_odom > 0,
                        gmapping=parser.n_injected > 0, flaser_max=flaser_max,
                        ground_truth=ground_truth, max_scans=max_scans))
    n_no_return = sum(int(np.count_nonzero(s.no_return_mask)) for s in scans)
    n_out = _count_out_of_range(records[:len(scans)] if max_scans is not None else records,
                                chosen)
    parser.finish_warnings()
    if ground_truth == "auto" and _truth_is_odometry(scans):
        warnings.warn(f"{parser.name}: every scan's laser pose equals its odometry: a raw log, "
                      "whose 'ground truth' would be its own odometry; read it with "
                      "ground_truth='none' (the command line's --truth none) unless that is "
                      "meant", UserWarning, stacklevel=2)
    if n_out and max_range is None:  # a forced max_range is the caller's choice: no warning
        warnings.warn(f"{parser.name}: {n_out} reading(s) above the laser's maximum range "
                      f"({chosen.source if chosen and flaser else 'the lines' + chr(39) + ' own'})"
                      " read as no-returns", UserWarning, stacklevel=2)
    logger.debug("%s: %d scans (%s), %d ODOM lines, %d skipped, max range %s (%s)", parser.name,
                 len(scans), parser.laser, parser.n_odom, len(parser.skipped), flaser_max,
                 None if chosen is None else chosen.source)
    return CarmenLog(path=os.fspath(path), scans=scans, params=dict(parser.params),
                     skipped=list(parser.skipped), laser=parser.laser,
                     max_range=flaser_max if flaser else None,
                     max_range_source=chosen.source if (chosen and flaser) else None,
                     n_no_return=n_no_return, n_out_of_range=n_out, truncated=parser.truncated)


def _truth_is_odometry(scans: list[Scan]) -> bool:
    """Whether at least two scans have both poses and every such pose pair agrees to 1e-6.

    What a raw FLASER log looks like to ``ground_truth="auto"``: its laser pose is the odometry.
    A corrected log's laser poses are SLAM's and differ from the odometry almost everywhere.
    """
    both = [(s.true_pose, s.odometry) for s in scans
            if s.true_pose is not None and s.odometry is not None]
    return len(both) >= 2 and all(_same_pose(t.as_xytheta(), o.as_xytheta()) for t, o in both)


def _count_out_of_range(records: list, chosen: _MaxRange | None) -> int:
    """Readings above what the laser can report (FLASER: the ceiling; others: their field)."""
    n = 0
    for raw, _, _ in records:
        limit = raw.max_range if raw.kind != "FLASER" else (
            None if chosen is None else chosen.ceiling)
        if limit is not None:
            n += int(np.count_nonzero(raw.ranges > limit))
    return n


def iter_carmen(
    path: str | os.PathLike,
    *,
    on_error: str = "raise",
    ground_truth: str = "auto",
    laser: str | None = None,
    max_range: float | None = None,
) -> Iterator[Scan]:
    """Stream the scans of a CARMEN log one at a time (same scans as :func:`read_carmen`).

    Memory stays O(one line) except for the FLASER maximum-range survey, which keeps the range
    readings of a first, quick pass over the file (skipped when ``max_range`` is given and there
    is nothing else to survey). Parameters as :func:`read_carmen`. O(total tokens), two passes.

    Yields
    ------
    Scan
        In file order, ``index`` counting from 0.
    """
    _check_options(on_error, ground_truth)
    if laser is not None and laser not in LASER_MESSAGES:
        raise ValueError(f"laser must be one of {LASER_MESSAGES}, got {laser!r}")
    # First pass: is there any ODOM line, which laser comes first, the FLASER max range.
    # Errors are reported by the second pass only.
    survey = _Parser(path, "warn", laser, quiet=True)  # bad lines are reported by pass two
    for _ in survey.records(survey=True):
        pass
    flaser_max = max_range
    if flaser_max is None and survey.flaser_ranges:
        flaser_max = _choose_max_range(survey.flaser_ranges, survey.params).value
    survey.flaser_ranges.clear()
    parser = _Parser(path, on_error, survey.laser)

    def gen() -> Iterator[Scan]:
        records = parser.records()
        if max_range is not None:
            records = ((_with_max(r, max_range), o, f) for r, o, f in records)
        yield from _scans(parser, records, has_odom=survey.n_odom > 0,
                          gmapping=survey.n_injected > 0, flaser_max=flaser_max,
                          ground_truth=ground_truth, max_scans=None)
        parser.finish_warnings()

    return gen()


def _with_max(raw: _Raw, max_range: float) -> _Raw:
    raw.max_range = max_range
    return raw


# ----------------------------------------------------------------------------------------------
# writer
# ----------------------------------------------------------------------------------------------
_HEADER = (
    "# CARMEN Logfile\n"
    "# file format is one message per line\n"
    "# message_name [message contents] ipc_timestamp ipc_hostname logger_timestamp\n"
    "# message formats defined: PARAM SYNC ODOM ROBOTLASER1\n"
    "# ODOM x y theta tv rv accel\n"
    "# ROBOTLASER1 laser_type start_angle field_of_view angular_resolution maximum_range "
    "accuracy remission_mode num_readings [range_readings] num_remissions "
    "laser_pose_x laser_pose_y laser_pose_theta robot_pose_x robot_pose_y robot_pose_theta "
    "laser_tv laser_rv forward_safety_dist side_safty_dist turn_axis\n"
    "# written by mcsmatch: laser pose = ground truth (odometry when unknown), "
    "ranges %.3f m, no return = maximum_range, unknown = 0.000\n"
)
_RAW_HEADER = (
    "# CARMEN Logfile\n"
    "# file format is one message per line\n"
    "# message_name [message contents] ipc_timestamp ipc_hostname logger_timestamp\n"
    "# message formats defined: PARAM SYNC RAWLASER1\n"
    "# RAWLASER1 laser_type start_angle field_of_view angular_resolution maximum_range "
    "accuracy remission_mode num_readings [range_readings] num_remissions [remissions]\n"
    "# written by mcsmatch: no poses, so RAWLASER1 (odometry unknown), "
    "ranges %.3f m, no return = maximum_range, unknown = 0.000\n"
)
_ANGLE_TOL = 1e-6


def _fmt(x: float) -> str:
    return f"{x:.6f}"


class CarmenWriter:
    """Incremental CARMEN log writer for live capture: every call writes whole lines and flushes.

    Parameters
    ----------
    path_or_file : str, os.PathLike or file object
        A path (overwritten; a ``.gz`` suffix writes gzip, sync-flushed after every scan so a
        killed capture stays decodable up to its last scan) or an open text or binary file
        (not closed by :meth:`close`).
    laser_type : int
        CARMEN laser type code (0 SICK LMS, 1 SICK PLS, 2 Hokuyo URG, 3 simulated, 99 unknown).
    fsync : bool
        Also ``os.fsync`` after every scan (survives power loss; slower).
    header : bool
        Write the ``# CARMEN Logfile`` comment header first.
    poses : bool
        True (default): ``ODOM`` + ``ROBOTLASER1`` lines. False: ``RAWLASER1`` lines, the CARMEN
        message without poses, for scans that have none (a laser alone): they read back with
        ``odometry=None`` instead of an invented pose; a scan with a pose is then refused.
    hostname : str
        The ``ipc_hostname`` field (no spaces).

    Notes
    -----
    :meth:`write_scan` writes ``ODOM`` (when the scan has odometry) then ``ROBOTLASER1`` (or
    only ``RAWLASER1`` with ``poses=False``): ranges with ``%.3f`` (a valid reading never rounds
    up to the maximum range), no-return readings as the maximum range, unknown ones as
    ``0.000``; laser pose = ``true_pose`` if known, else the odometry, else zero; robot pose =
    odometry if known, else the laser pose. Beams must be evenly spaced (within 1e-6 rad). A scan
    without odometry in a log with ODOM lines reads back with the last ODOM before it (CARMEN
    pairs each laser line with the latest odometry and has no "unknown"), and without ground
    truth. O(n) per scan.
    """

    def __init__(self, path_or_file: str | os.PathLike | IO, *, laser_type: int = 0,
                 fsync: bool = False, header: bool = True, hostname: str = "mcsmatch",
                 poses: bool = True):
        if not isinstance(laser_type, int) or laser_type < 0:
            raise ValueError(f"laser_type must be a non-negative int, got {laser_type!r}")
        if not hostname or any(c.isspace() for c in hostname):
            raise ValueError(f"hostname must be a non-empty word, got {hostname!r}")
        self._laser_type = laser_type
        self._poses = bool(poses)
        self._fsync = fsync
        self._hostname = hostname
        self._owns = isinstance(path_or_file, (str, os.PathLike))
        self._wrapped = False  # we put a TextIOWrapper around a caller's binary file
        self._gzip: gzip.GzipFile | None = None
        self._binary: IO[bytes] | None = None  # the OS-level file to fsync, when known
        self.n_scans = 0
        if self._owns:
            p = os.fspath(path_or_file)
            try:
                if p.endswith(".gz"):
                    self._binary = open(p, "wb")  # noqa: SIM115
                    self._gzip = gzip.GzipFile(fileobj=self._binary, mode="wb")
                    self._fh: IO[str] = io.TextIOWrapper(self._gzip, encoding="utf-8",
                                                         newline="\n", write_through=True)
                else:
                    self._fh = open(p, "w", encoding="utf-8", newline="\n")  # noqa: SIM115
            except OSError as exc:
                raise LogFormatError(f"cannot open for writing ({exc.strerror or exc})",
                                     path=p) from exc
            self.path: str | None = p
        else:
            f = path_or_file
            if isinstance(f, (io.RawIOBase, io.BufferedIOBase)) or "b" in getattr(f, "mode", ""):
                self._fh = io.TextIOWrapper(f, encoding="utf-8", newline="\n",
                                            write_through=True)
                self._wrapped = True
            else:
                self._fh = f
            self.path = getattr(f, "name", None) if isinstance(getattr(f, "name", None),
                                                               str) else None
        self._closed = False
        if header:
            self.write_header()

    # context manager ------------------------------------------------------------------------
    def __enter__(self) -> CarmenWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # writing --------------------------------------------------------------------------------
    def _write(self, text: str) -> None:
        if self._closed:
            raise ValueError("CarmenWriter is closed")
        self._fh.write(text)
        self._fh.flush()
        if self._gzip is not None:
            self._gzip.flush(zlib.Z_SYNC_FLUSH)
        if self._binary is not None:
            self._binary.flush()
        if self._fsync:
            target = self._binary if self._binary is not None else self._fh
            try:
                os.fsync(target.fileno())
            except (OSError, AttributeError, io.UnsupportedOperation):
                logger.debug("fsync not supported on %r", target)

    def write_header(self) -> None:
        """Write the ``# CARMEN Logfile`` comment header (the constructor's ``header=True``)."""
        self._write(_HEADER if self._poses else _RAW_HEADER)

    def write_comment(self, text: str) -> None:
        """Write ``# text`` (one line per line of ``text``)."""
        lines = str(text).splitlines() or [""]
        self._write("".join(f"# {line}\n" for line in lines))

    def write_param(self, name: str, value: str) -> None:
        """Write a ``PARAM name value`` line (neither may contain spaces)."""
        name, value = str(name), str(value)
        if not name or not value or any(c.isspace() for c in name + value):
            raise ValueError(f"PARAM name and value must be non-empty words: {name!r} {value!r}")
        self._write(f"PARAM {name} {value} 0.000000 {self._hostname} 0.000000\n")

    def write_scan(self, scan: Scan) -> None:
        """Append one scan: an ``ODOM`` line if it has odometry, then ``ROBOTLASER1``
        (``poses=False``: one ``RAWLASER1`` line).

        Raises
        ------
        ScanError
            The beams are not evenly spaced (CARMEN stores start angle and resolution only), or
            ``poses=False`` and the scan has a pose (RAWLASER1 would lose it).
        """
        if not isinstance(scan, Scan):
            raise ScanError(f"CarmenWriter.write_scan needs a Scan, got {type(scan).__name__}")
        if not self._poses and (scan.odometry is not None or scan.true_pose is not None):
            raise ScanError(f"scan {scan.index} has a pose, but this CARMEN log is written "
                            "without poses (RAWLASER1; CarmenWriter(poses=False))")
        n = scan.n_beams
        start = float(scan.angles[0]) if n else 0.0
        res = float((scan.angles[-1] - scan.angles[0]) / (n - 1)) if n > 1 else 0.0
        if n > 2:
            err = np.max(np.abs(scan.angles - (start + res * np.arange(n))))
            if err > _ANGLE_TOL:
                raise ScanError(f"CARMEN ROBOTLASER needs evenly spaced beams (off by {err:.2e} "
                                "rad)")
        fov = res * (n - 1) if n > 1 else 0.0
        max_str = f"{scan.max_range:.9g}"
        r = scan.ranges
        valid = scan.valid_mask
        vals = np.round(np.where(valid, r, 0.0), 3)
        up = valid & (vals >= scan.max_range)
        vals[up] = np.floor(r[up] * 1000.0) / 1000.0
        tokens = [f"{v:.3f}" for v in vals]
        for i in np.flatnonzero(scan.no_return_mask):
            tokens[i] = max_str
        ts = f"{scan.timestamp:.6f}"
        head = (f"{self._laser_type} {start:.12g} {fov:.12g} {res:.12g} {max_str} 0.01 0 {n} "
                f"{' '.join(tokens)}{' ' if tokens else ''}0")
        if not self._poses:
            self._write(f"RAWLASER1 {head} {ts} {self._hostname} {ts}\n")
            self.n_scans += 1
            return
        odo = scan.odometry
        laser_pose = scan.true_pose or odo or Pose2D.identity()
        robot_pose = odo or laser_pose
        parts = []
        if odo is not None:
            parts.append(f"ODOM {_fmt(odo.x)} {_fmt(odo.y)} {_fmt(odo.theta)} 0 0 0 "
                         f"{ts} {self._hostname} {ts}\n")
        parts.append(
            f"ROBOTLASER1 {head} "
            f"{_fmt(laser_pose.x)} {_fmt(laser_pose.y)} {_fmt(laser_pose.theta)} "
            f"{_fmt(robot_pose.x)} {_fmt(robot_pose.y)} {_fmt(robot_pose.theta)} "
            f"0 0 0 0 0 {ts} {self._hostname} {ts}\n"
        )
        self._write("".join(parts))
        self.n_scans += 1

    def close(self) -> None:
        """Flush and close (a file object passed in is flushed, not closed). Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._owns:
                self._fh.close()
                if self._binary is not None:
                    self._binary.close()
            else:
                self._fh.flush()
                if self._wrapped:
                    self._fh.detach()  # leave the caller's file open
        except (OSError, ValueError) as exc:
            raise MCSMatchError(f"closing CARMEN log failed: {exc}") from exc


def write_carmen(path: str | os.PathLike | IO, scans: Iterable[Scan], *,
                 poses: bool | None = None, **kwargs: Any) -> int:
    """Write scans to a new CARMEN log; return how many were written.

    ``poses``: ODOM + ROBOTLASER1 lines (True) or RAWLASER1 lines (False); None (default): True
    when any scan has odometry or a true pose (the scans are listed first to find out), so scans
    of a laser alone read back with ``odometry=None``, not an invented 0 0 0. Other ``kwargs``
    go to :class:`CarmenWriter` (``laser_type``, ``fsync``, ``header``, ``hostname``).
    O(total beams).
    """
    if poses is None:
        scans = list(scans)
        poses = any(s.odometry is not None or s.true_pose is not None for s in scans)
    with CarmenWriter(path, poses=poses, **kwargs) as writer:
        for scan in scans:
            writer.write_scan(scan)
        return writer.n_scans


# ----------------------------------------------------------------------------------------------
# the scan source (mcsmatch.io.open_scans)
# ----------------------------------------------------------------------------------------------
from .sources import register_source  # noqa: E402 - the registry imports nothing from here


@register_source("carmen", schemes=("carmen",), suffixes=(".log", ".log.gz", ".gz", ".clf"),
                 fallback=True,
                 description="CARMEN log, plain or gzip (FLASER, RAWLASER, ROBOTLASER with ODOM); "
                 "any file no other source claims")
def open_carmen(target: str, *, on_error: str = "raise", ground_truth: str = "auto",
                max_scans: int | None = None, laser: str | None = None,
                max_range: float | None = None, progress: Any = None) -> CarmenLog:
    """A CARMEN log (:func:`read_carmen` with the same options)."""
    return read_carmen(target, on_error=on_error, ground_truth=ground_truth,
                       max_scans=max_scans, laser=laser, max_range=max_range, progress=progress)
