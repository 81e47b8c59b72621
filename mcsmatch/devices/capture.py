"""Record a live laser to a CARMEN log: the library function behind ``mcsmatch capture``.

:func:`capture` looks the protocol up in the table (:mod:`~mcsmatch.devices.protocols`), opens its
reader, brings the device up through the :class:`~mcsmatch.devices.base.LaserReader` methods
(``connect``, ``start``, ``read_scan``, ``stop``, ``close``) and writes every good scan to a
CARMEN log as it arrives. What the log promises:

* **Every scan is on disk when the next is read.** Each scan is written as whole lines and
  flushed. A ``.gz`` log is a sequence of complete gzip members, one per write (RFC 1952 allows
  concatenated members and every gzip reader reads them as one stream), so a process killed
  even with SIGKILL leaves a valid gzip file holding every scan before the one in flight.
  The cost: each member compresses alone, so the file is about 1.6 times one stream's size
  (150 emulated 361-beam scans: 353 kB plain, 74 kB as one stream at the members' level 6,
  116 kB as members), still a third of the plain text.
* **A full disk is an error that says how many scans were written**
  (:class:`CaptureWriteError`); the log holds those scans.
* **No invented odometry.** A laser alone has no odometry, so by default every scan goes out as
  ``RAWLASER1``, the CARMEN message without poses, which :func:`~mcsmatch.io.carmen.read_carmen`
  reads back with ``odometry=None`` (earlier versions wrote ``ROBOTLASER1`` lines with a zero
  pose, which read back as odometry 0 0 0). Given an odometry source (:class:`OdometryFile`,
  or any callable), scans carry its pose and go out as ``ODOM`` + ``ROBOTLASER1``.
* **Recognition never slows the recording.** A ``worker`` (the CLI's live place recogniser)
  runs in its own thread behind a bounded queue; when it falls behind, the oldest waiting scans
  are skipped for it (never for the log) and counted in :attr:`CaptureStats.worker_skipped`.

Live counters go to ``on_status``.
"""

from __future__ import annotations

import bisect
import contextlib
import errno
import gzip
import logging
import math
import os
import threading
import time
import warnings
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import serial

from ..errors import DeviceError, LogFormatError, MCSMatchError
from ..geometry import Pose2D
from ..scan import Scan
from .base import LaserReader, ReaderStats
from .protocols import get_protocol

logger = logging.getLogger(__name__)

__all__ = ["CaptureStats", "CaptureWriteError", "OdometryFile", "ProcessWorker", "capture"]


class CaptureWriteError(MCSMatchError, OSError):
    """Writing the capture's log failed (disk full, quota, I/O error).

    The message names the log and how many scans it holds; so do the attributes.

    Attributes
    ----------
    path : str
    scans : int
        Scans completely written before the failure (the log holds them).
    stats : CaptureStats
    """

    def __init__(self, message: str, *, path: str, scans: int, stats: CaptureStats,
                 errno_: int | None = None):
        super().__init__(message)
        self.path = path
        self.scans = scans
        self.stats = stats
        self.errno = errno_


@dataclass(slots=True)
class CaptureStats:
    """What a capture did (updated live; passed to ``on_status``).

    Attributes
    ----------
    path : str
        The log written.
    port : str
    protocol : str
    device : str
        Type/version string the device reported.
    scans : int
        Scans written to the log.
    elapsed : float
        Seconds from the start of streaming to the end of the recording (not counting the
        ``worker`` finishing its queue).
    crc_errors, bad_frames, resyncs, skipped_bytes : int
        From the reader (:class:`~mcsmatch.devices.base.ReaderStats`).
    worker_done : int
        Scans the ``worker`` finished.
    worker_skipped : int
        Scans the ``worker`` never saw because it fell behind (the log has them all).
    worker_backlog : int
        Scans waiting for the ``worker`` right now.
    odometry : str
        ``"none"`` (no source: RAWLASER1 lines, odometry unknown) or the source's name.
    scans_without_odometry : int
        With an odometry source: scans it had no pose for (written without ODOM; CARMEN pairs
        such a scan with the last ODOM before it, so it reads back with the previous scan's
        odometry, or None before the first).
    stop_reason : str
        ``"scans"``, ``"seconds"``, ``"stopped"`` (the ``stop`` event, e.g. SIGTERM in the
        CLI), ``"interrupted"`` (Ctrl-C), ``"device_error"`` (unplugged, silent; see
        ``error``), ``"stream_end"`` (a finite stream ended), ``"write_error"`` (see
        :class:`CaptureWriteError`), or ``"running"``.
    error : str or None
        The device error that ended the capture, if any. The log is complete up to it.
    """

    path: str
    port: str
    protocol: str
    device: str = ""
    scans: int = 0
    elapsed: float = 0.0
    crc_errors: int = 0
    bad_frames: int = 0
    resyncs: int = 0
    skipped_bytes: int = 0
    worker_done: int = 0
    worker_skipped: int = 0
    worker_backlog: int = 0
    odometry: str = "none"
    scans_without_odometry: int = 0
    stop_reason: str = "running"
    error: str | None = None
    reader: ReaderStats = field(default_factory=ReaderStats, repr=False)

    @property
    def scans_per_second(self) -> float:
        return self.scans / self.elapsed if self.elapsed > 0 else 0.0

    @property
    def worker_per_second(self) -> float:
        """Scans per second the ``worker`` finished."""
        return self.worker_done / self.elapsed if self.elapsed > 0 else 0.0

    def line(self) -> str:
        """A one-line summary for a live display (says when the worker falls behind)."""
        text = (f"{self.scans} scans  {self.scans_per_second:5.1f} scans/s  "
                f"CRC errors {self.crc_errors}  bad frames {self.bad_frames}  "
                f"resyncs {self.resyncs}")
        if self.worker_done or self.worker_skipped or self.worker_backlog:
            text += f"  recognised {self.worker_done} ({self.worker_per_second:.1f}/s)"
            if self.worker_skipped:
                text += f", FALLING BEHIND: skipped {self.worker_skipped}"
        return text

    def _update(self, reader_stats: ReaderStats, t0: float, now: float | None = None) -> None:
        self.reader = reader_stats
        self.crc_errors = reader_stats.crc_errors
        self.bad_frames = reader_stats.bad_frames
        self.resyncs = reader_stats.resyncs
        self.skipped_bytes = reader_stats.skipped_bytes
        self.elapsed = (time.monotonic() if now is None else now) - t0


# ============================================================================ the log file
class _LogSink:
    """The text file :class:`~mcsmatch.io.carmen.CarmenWriter` writes into during a capture.

    With ``gz`` each ``write`` becomes one complete gzip member (concatenated members are one
    valid gzip stream), so the file is valid after every write, even if the process is killed.
    The file is unbuffered: each write is one ``write(2)`` of whole lines (or one whole member),
    so there is nothing to flush and a killed process cannot leave half of one behind. When a
    write fails (disk full), the file is cut back to the end of the last complete write, so the
    log stays readable; the error propagates.
    """

    mode = "w"  # a text file for CarmenWriter

    def __init__(self, path: str, *, gz: bool):
        self.name = path
        self._gz = gz
        self._f = open(path, "wb", buffering=0)  # noqa: SIM115 - closed in close()
        self._good = 0  # bytes of complete writes
        self.closed = False

    def write(self, text: str) -> int:
        data = text.encode("utf-8")
        if self._gz:
            data = gzip.compress(data, compresslevel=6, mtime=0)
        view = memoryview(data)
        try:
            while view:
                n = self._f.write(view)
                if not n:
                    raise OSError(errno.EIO, "the log accepted no bytes")
                view = view[n:]
        except OSError:
            with contextlib.suppress(OSError):
                os.ftruncate(self._f.fileno(), self._good)
                os.lseek(self._f.fileno(), self._good, os.SEEK_SET)
            raise
        self._good += len(data)
        return len(text)

    def flush(self) -> None:
        """Nothing is buffered (see the class notes)."""

    def fileno(self) -> int:
        return self._f.fileno()

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._f.close()


# ============================================================================== odometry
CLOCK_MISMATCH_S = 3600.0
"""Seconds between an odometry file's times and a scan's beyond which :class:`OdometryFile`
warns that the two are not one clock (once per file)."""


class OdometryFile:
    """An odometry source read from a text file, which may still be growing (``tail -f``).

    Lines are either ``t x y theta`` (seconds since the epoch, metres, radians; whitespace
    separated) or CARMEN ``ODOM x y theta tv rv accel ipc_t host logger_t`` lines (timestamped
    by ``logger_t``); ``#`` comments and blank lines are skipped. Each call reads whatever was
    appended since the last one, so a robot's odometry logger can write the file while the
    laser is captured.

    Calling it with a time ``t`` (epoch seconds) returns the pose at ``t``: interpolated
    between the samples around it (heading along the shorter arc), or the last sample before
    ``t`` when it is at most ``max_age`` seconds old, else None (unknown: the scan is written
    without an ODOM line rather than with a stale or invented pose; see
    :attr:`CaptureStats.scans_without_odometry` for how it reads back).

    Parameters
    ----------
    path : str or path-like
    max_age : float
        Seconds a last sample stays valid when no later one has arrived yet. 0.5 s: robots
        publish odometry at 10-100 Hz, so a live file is never that far behind; a file that
        stopped growing must not lend its last pose to every later scan.

    Raises
    ------
    DeviceError
        The file cannot be opened.
    LogFormatError
        A line is not a pose (names the file and the line): a bad input, not a device that
        failed, so a capture does not report it as "device lost".
    """

    def __init__(self, path: str | os.PathLike, *, max_age: float = 0.5):
        if not (isinstance(max_age, (int, float)) and max_age >= 0):
            raise DeviceError(f"max_age must be >= 0 seconds, got {max_age!r}")
        self.name = os.fspath(path)
        self.max_age = float(max_age)
        try:
            self._fh = open(self.name, encoding="utf-8", errors="replace")  # noqa: SIM115
        except OSError as exc:
            raise DeviceError(f"cannot open odometry file {self.name}: "
                              f"{exc.strerror or exc}") from exc
        self._t: list[float] = []
        self._pose: list[tuple[float, float, float]] = []
        self._line_no = 0
        self._partial = ""
        self._clock_checked = False

    def _parse(self, line: str) -> None:
        tok = line.split()
        if not tok or tok[0].startswith("#"):
            return
        try:
            if tok[0] == "ODOM":
                if len(tok) < 10:
                    raise ValueError("ODOM needs 10 fields")
                t, x, y, th = float(tok[-1]), float(tok[1]), float(tok[2]), float(tok[3])
            elif tok[0].isalpha():
                return  # another CARMEN message in a full log
            else:
                if len(tok) < 4:
                    raise ValueError("expected 't x y theta'")
                t, x, y, th = (float(v) for v in tok[:4])
        except ValueError as exc:
            raise LogFormatError(f"not an odometry line ({exc}): {line.strip()[:60]!r}",
                                 path=self.name, line=self._line_no) from exc
        if not all(math.isfinite(v) for v in (t, x, y, th)):
            raise LogFormatError("non-finite odometry", path=self.name, line=self._line_no)
        if self._t and t < self._t[-1]:
            logger.debug("%s:%d: odometry time goes back; sample skipped", self.name,
                         self._line_no)
            return
        self._t.append(t)
        self._pose.append((x, y, th))

    def poll(self) -> int:
        """Read what was appended since the last call; returns the number of samples held."""
        chunk = self._fh.read()
        if chunk:
            text = self._partial + chunk
            lines = text.split("\n")
            self._partial = lines.pop()  # an unfinished last line waits for its end
            for line in lines:
                self._line_no += 1
                self._parse(line)
        return len(self._t)

    def __call__(self, t: float) -> Pose2D | None:
        self.poll()
        if not self._t:
            return None
        self._check_clock(t)
        k = bisect.bisect_right(self._t, t)  # samples [0, k) are <= t; O(log M) on the list
        if k == 0:
            return None
        t0, p0 = self._t[k - 1], self._pose[k - 1]
        if k < len(self._t):
            t1, p1 = self._t[k], self._pose[k]
            a = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
            dth = math.remainder(p1[2] - p0[2], 2.0 * math.pi)
            return Pose2D(p0[0] + a * (p1[0] - p0[0]), p0[1] + a * (p1[1] - p0[1]),
                          p0[2] + a * dth)
        if t - t0 > self.max_age:
            return None
        return Pose2D(*p0)

    def _check_clock(self, t: float) -> None:
        """Warn once when the file's times and the scans' are not one clock: every scan would
        go without odometry and the capture's summary alone would not say why. An hour apart
        is no robot's lag; it is a file in milliseconds, or one stamped since boot."""
        if self._clock_checked:
            return
        self._clock_checked = True
        gap = min(abs(t - self._t[0]), abs(t - self._t[-1]))
        if gap > CLOCK_MISMATCH_S and not self._t[0] <= t <= self._t[-1]:
            hint = (" (in milliseconds? times must be epoch seconds)" if self._t[0] > 1e3 * t / 2
                    else " (times must be epoch seconds)")
            warnings.warn(f"{self.name}: odometry times {self._t[0]:.6g}..{self._t[-1]:.6g} "
                          f"and the scan time {t:.6g} are {gap:.3g} s apart: scans will go "
                          f"without odometry{hint}", stacklevel=2)

    def close(self) -> None:
        self._fh.close()


# ================================================================================ worker
class _Worker:
    """Runs ``fn(scan)`` in a thread behind a bounded queue that drops its oldest scans."""

    def __init__(self, fn: Callable[[Scan], Any], backlog: int, stats: CaptureStats):
        self._fn = fn
        self._queue: deque[Scan] = deque()
        self._backlog = backlog
        self._cv = threading.Condition()
        self._closing = False
        self._stats = stats
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="capture-worker", daemon=True)
        self._thread.start()

    def put(self, scan: Scan) -> None:
        with self._cv:
            if len(self._queue) >= self._backlog:
                self._queue.popleft()
                self._stats.worker_skipped += 1
                if self._stats.worker_skipped == 1:
                    logger.warning("live processing falls behind the laser: skipping scans "
                                   "for it (the log keeps them all)")
            self._queue.append(scan)
            self._stats.worker_backlog = len(self._queue)
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._queue and not self._closing:
                    self._cv.wait()
                if not self._queue:
                    return
                scan = self._queue.popleft()
                self._stats.worker_backlog = len(self._queue)
            try:
                self._fn(scan)
            except BaseException as exc:  # handed to the capture, which re-raises it
                self.error = exc
                with self._cv:
                    self._stats.worker_skipped += len(self._queue)
                    self._queue.clear()
                    self._stats.worker_backlog = 0
                return
            self._stats.worker_done += 1

    @property
    def failed(self) -> bool:
        return self.error is not None

    def close(self, *, drain: bool, timeout: float = 30.0) -> None:
        """Stop the thread: after the queued scans (``drain``) or at once (they are skipped)."""
        with self._cv:
            if not drain:
                self._stats.worker_skipped += len(self._queue)
                self._queue.clear()
                self._stats.worker_backlog = 0
            self._closing = True
            self._cv.notify()
        self._thread.join(timeout)


class ProcessWorker:
    """Run a per-scan function in a child process; calling the object sends a scan and waits.

    Give it to :func:`capture` as ``worker``: the capture's worker thread then only waits on a
    pipe (the GIL is free), while the child does the heavy work on another core, so neither the
    reader nor the recognition is slowed by the other (Python threads share one core for
    Python code; measured in ``benchmarks/bench_devices.py``).

    Parameters
    ----------
    factory : callable
        A module-level function (picklable by name): ``factory(*args) -> fn``, called once in
        the child; ``fn(scan)`` is then called per scan and its return value (picklable) is
        what calling this object returns.
    *args
        Picklable arguments of ``factory``.
    start_timeout : float
        Seconds to wait for the child to be ready (importing the package and building ``fn``:
        loading a map, a matcher) before :class:`~mcsmatch.errors.DeviceError`.
    nice : int
        Added to the child's nice value (POSIX; 10 by default): when the machine has no core to
        spare, the recording wins and the per-scan work falls behind (and says so) instead.

    Notes
    -----
    The child is started with the ``spawn`` method (safe in a process with threads) as soon as
    the object is made, so its start-up overlaps the device bring-up. An exception in the
    child is re-raised by the call; a child that dies raises MCSMatchError. Use as a context
    manager, or call :meth:`close`.
    """

    def __init__(self, factory: Callable[..., Callable[[Scan], Any]], *args: Any,
                 start_timeout: float = 120.0, nice: int = 10):
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_process_worker_main, args=(child, factory, args, nice),
                                 name="mcsmatch-worker", daemon=True)
        self._proc.start()
        child.close()
        self._start_timeout = float(start_timeout)
        self._ready = False
        self._lock = threading.Lock()

    def _wait_ready(self) -> None:
        if not self._conn.poll(self._start_timeout):
            raise DeviceError(f"the worker process did not start within "
                              f"{self._start_timeout:.0f} s")
        kind, value = self._recv()
        if kind == "error":
            raise value
        self._ready = True

    def _recv(self) -> tuple[str, Any]:
        try:
            return self._conn.recv()
        except (EOFError, OSError) as exc:
            raise MCSMatchError(f"the worker process died (exit code "
                                f"{self._proc.exitcode})") from exc

    def __call__(self, scan: Scan) -> Any:
        with self._lock:
            if not self._ready:
                self._wait_ready()
            try:
                self._conn.send(scan)
            except (BrokenPipeError, OSError) as exc:
                raise MCSMatchError(f"the worker process died (exit code "
                                    f"{self._proc.exitcode})") from exc
            kind, value = self._recv()
        if kind == "error":
            raise value
        return value

    def close(self, timeout: float = 5.0) -> None:
        """Ask the child to stop, then wait for it (killed after ``timeout``). Idempotent."""
        with contextlib.suppress(OSError, ValueError):
            self._conn.send(None)
        self._proc.join(timeout)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(timeout)
        with contextlib.suppress(OSError):
            self._conn.close()

    def __enter__(self) -> ProcessWorker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _process_worker_main(conn, factory, args, nice: int = 0) -> None:
    """The child's loop: build ``fn``, then answer one message per scan until None.

    Ctrl-C and SIGTERM are left to the parent (the whole process group gets them from a
    terminal or a service manager): the child ends when told, or when the parent's end of the
    pipe closes.
    """
    import signal

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    if nice:
        with contextlib.suppress(OSError, AttributeError):
            os.nice(nice)
    try:
        fn = factory(*args)
    except BaseException as exc:  # reported to the parent, which raises it
        conn.send(("error", exc))
        return
    conn.send(("ready", None))
    while True:
        try:
            scan = conn.recv()
        except (EOFError, OSError):
            return
        if scan is None:
            return
        try:
            conn.send(("ok", fn(scan)))
        except BaseException as exc:
            conn.send(("error", exc))


# =============================================================================== capture
def capture(
    port_url: str | serial.SerialBase,
    protocol: str,
    out_path,
    *,
    scans: int | None = None,
    seconds: float | None = None,
    baudrate: int | None = None,
    on_scan: Callable[[Scan], None] | None = None,
    worker: Callable[[Scan], Any] | None = None,
    worker_backlog: int = 4,
    odometry: Callable[[float], Pose2D | None] | str | os.PathLike | None = None,
    on_status: Callable[[CaptureStats], None] | None = None,
    status_interval: float = 0.5,
    stop: threading.Event | None = None,
    timeout: float = 2.0,
    fsync: bool = False,
    options: Mapping[str, Any] | None = None,
    **connect_options: Any,
) -> CaptureStats:
    """Record scans from a laser (any protocol in the table) into a CARMEN log.

    Parameters
    ----------
    port_url : str or serial port
        Device path or pyserial URL (``/dev/ttyUSB0``, ``socket://192.168.0.10:10940``, ...),
        or an open port.
    protocol : str
        A name in :data:`~mcsmatch.devices.protocols.PROTOCOLS` (``"sick"``, ``"hokuyo"``).
    out_path : str or path-like or file
        The CARMEN log (overwritten; ``.gz`` writes gzip members, see the module notes). A file
        object (text or binary) is written as plain text and left open; a failed write cannot
        be cut back there.
    scans : int, optional
        Stop after this many scans.
    seconds : float, optional
        Stop after this long (measured from the start of streaming).
    baudrate : int, optional
        Line rate to switch to, passed to ``reader.connect`` (SICK: default 38400, 500000
        needs RS-422; Hokuyo RS-232: the SS rate, default stay; ignored on USB/TCP).
    on_scan : callable, optional
        Called in the capture loop with each :class:`~mcsmatch.scan.Scan` after it is written.
        It delays the next read: keep it fast (or use ``worker``). An exception it raises ends
        the capture (KeyboardInterrupt: ``"interrupted"``; others propagate after the log is
        closed).
    worker : callable, optional
        Called in a background thread with each scan (the CLI's live recogniser). The queue
        holds ``worker_backlog`` scans; when it is full the oldest is skipped for the worker
        and counted (``worker_skipped``), so a slow worker never slows the recording. At the
        end the scans still queued are processed (when the capture ended normally) or skipped.
        An exception it raises stops the capture and is re-raised after the log is closed.
    worker_backlog : int
        Queue bound (4: about 0.1 s of an LMS at 37.5 scans/s, 0.4 s of a URG-04LX: the worker
        sees recent scans rather than a growing backlog).
    odometry : callable or path, optional
        ``odometry(t) -> Pose2D or None`` with ``t`` the scan's time in epoch seconds, or a
        path read by :class:`OdometryFile`. None (default): the log says "odometry unknown"
        (RAWLASER1 lines).
    on_status : callable, optional
        Called with the live :class:`CaptureStats` every ``status_interval`` seconds and at the
        end.
    stop : threading.Event, optional
        Set it to end the capture cleanly (``stop_reason="stopped"``); the CLI sets it on
        SIGTERM.
    timeout : float
        Seconds without a scan before the device counts as silent (DeviceTimeout).
    fsync : bool
        fsync the log after every scan (survives power loss; slower).
    options : mapping, optional
    **connect_options
        Protocol options for ``reader.connect`` (both spellings merge), limited to the table
        entry's ``connect_options``: SICK ``variant`` ((angle, resolution), ``"auto"``: the
        default, or None), ``units`` (``"cm"``/``"mm"``), ``candidates``; Hokuyo ``baudrates``
        (RS-232 rates to search).

    Returns
    -------
    CaptureStats
        Never raises for a device lost mid-run: ``stop_reason="device_error"`` and ``error``
        say what happened, and the log holds every good scan before it.

    Raises
    ------
    DeviceError, DeviceTimeout, ProtocolError
        Unknown protocol, the port cannot be opened, or the device does not come up (no log is
        created then).
    CaptureWriteError
        The log cannot be created or written (disk full): the message says how many scans it
        holds.
    ValueError
        Bad arguments (the message names the value).

    Notes
    -----
    Each scan costs one CRC/check-character verification and one vectorised decode (O(n)) plus
    one formatted line (and one gzip member); measured throughput is in
    ``benchmarks/bench_devices.py`` and ``docs/devices.md``.
    """
    from ..io.carmen import CarmenWriter  # heavy-ish; the devices package does not need it

    entry = get_protocol(protocol)
    if scans is not None and (isinstance(scans, bool) or not isinstance(scans, int)
                              or scans < 1):
        raise ValueError(f"scans must be an integer >= 1, got {scans!r}")
    if seconds is not None and not (isinstance(seconds, (int, float)) and seconds > 0):
        raise ValueError(f"seconds must be > 0, got {seconds!r}")
    if isinstance(worker_backlog, bool) or not isinstance(worker_backlog, int) \
            or worker_backlog < 1:
        raise ValueError(f"worker_backlog must be an integer >= 1, got {worker_backlog!r}")
    opts = {**entry.capture_defaults, **(options or {}), **connect_options}
    unknown = sorted(set(opts) - set(entry.connect_options))
    if unknown:
        raise ValueError(f"{entry.name} has no option {', '.join(map(repr, unknown))}; its "
                         f"options: {', '.join(entry.connect_options) or 'none'}")
    if baudrate is not None:
        opts["baudrate"] = baudrate
    odo_source: Callable[[float], Pose2D | None] | None
    own_odometry = None
    if odometry is None or callable(odometry):
        odo_source = odometry
    else:
        odo_source = own_odometry = OdometryFile(odometry)
        try:
            own_odometry.poll()  # what the file holds now is checked before the port opens
        except BaseException:
            own_odometry.close()
            raise
    stop = stop or threading.Event()

    try:
        reader: LaserReader = entry.reader(port_url, timeout=timeout)
    except BaseException:
        if own_odometry is not None:
            own_odometry.close()
        raise
    is_path = isinstance(out_path, (str, os.PathLike))
    path = os.fspath(out_path) if is_path else str(getattr(out_path, "name", out_path))
    stats = CaptureStats(path=path, port=reader.port_name, protocol=entry.name)
    if odo_source is not None:
        stats.odometry = str(getattr(odo_source, "name", type(odo_source).__name__))
    writer = None
    sink: _LogSink | None = None
    work: _Worker | None = None
    write_exc: OSError | None = None
    t0: float | None = None
    wall_offset = time.time() - time.monotonic()  # from the readers' clock to epoch seconds
    try:
        try:
            reader.connect(**opts)
            stats.device = reader.device_info
            if is_path:
                sink = _LogSink(path, gz=path.endswith(".gz"))
            # no odometry source: RAWLASER1 lines, the CARMEN message without poses
            writer = CarmenWriter(sink if is_path else out_path, laser_type=entry.laser_type,
                                  fsync=fsync, poses=odo_source is not None, header=False)
            writer.write_header()  # a failure here is a write error: the log exists
            writer.write_comment(f"mcsmatch capture: {entry.name} on {stats.port}: "
                                 f"{stats.device}")
        except OSError as exc:
            if isinstance(exc, DeviceError):
                raise
            write_exc = exc
            raise
        if worker is not None:
            work = _Worker(worker, worker_backlog, stats)
        if not stop.is_set():
            reader.start()
        t0 = time.monotonic()
        last_status = t0
        while True:
            if stop.is_set():
                stats.stop_reason = "stopped"
                break
            if work is not None and work.failed:
                stats.stop_reason = "worker_error"
                break
            if scans is not None and stats.scans >= scans:
                stats.stop_reason = "scans"
                break
            if seconds is not None and time.monotonic() - t0 >= seconds:
                stats.stop_reason = "seconds"
                break
            if not reader.streaming:
                stats.stop_reason = "stream_end"
                break
            # the reader stamps scans with the host's monotonic clock; the log gets epoch
            # seconds, as CARMEN logs have, and as the odometry and TUM truth it is aligned with
            scan = reader.read_scan(timeout)
            scan = replace(scan, timestamp=scan.timestamp + wall_offset)
            if odo_source is not None:
                pose = odo_source(scan.timestamp)
                if pose is None:
                    stats.scans_without_odometry += 1
                else:
                    scan = scan.with_poses(odometry=pose)
            try:
                writer.write_scan(scan)
            except OSError as exc:
                write_exc = exc
                raise
            stats.scans += 1
            if work is not None:
                work.put(scan)
            if on_scan is not None:
                on_scan(scan)
            now = time.monotonic()
            if on_status is not None and now - last_status >= status_interval:
                stats._update(reader.stats, t0)
                on_status(stats)
                last_status = now
        stats._update(reader.stats, t0)
    except KeyboardInterrupt:
        stats.stop_reason = "interrupted"
    except OSError as exc:
        if exc is write_exc:
            stats.stop_reason = "write_error"
        elif not isinstance(exc, DeviceError):
            raise
        elif writer is None:
            reader.close()
            raise
        else:
            stats.stop_reason = "device_error"
            stats.error = str(exc)
            logger.info("capture ended by a device error: %s", exc)  # in stats.error too
    finally:
        t_end = time.monotonic()  # the recording ends here: draining the worker is not in it
        if work is not None:
            work.close(drain=stats.stop_reason in ("scans", "seconds", "stream_end",
                                                   "stopped", "device_error"))
        close_exc: BaseException | None = None
        if writer is not None:
            try:
                writer.close()
            except (MCSMatchError, OSError) as exc:
                close_exc = exc
        if sink is not None:
            try:
                sink.close()
            except OSError as exc:
                close_exc = close_exc or exc
        if stats.stop_reason != "device_error":
            _stop_device(reader, hurry=stats.stop_reason in ("interrupted", "stopped"))
        reader.close()
        if own_odometry is not None:
            own_odometry.close()
        if write_exc is None and close_exc is not None:
            write_exc = close_exc  # type: ignore[assignment]
            stats.stop_reason = "write_error"
    if t0 is not None:
        stats._update(reader.stats, t0, t_end)
    if on_status is not None:
        on_status(stats)
    if write_exc is not None:
        reason = getattr(write_exc, "strerror", None) or str(write_exc)
        if getattr(write_exc, "errno", None) == errno.ENOSPC:
            reason = "no space left on device"
        n = writer.n_scans if writer is not None else 0
        if writer is None:
            message = f"cannot create the log {path}: {reason}"
        else:
            message = (f"writing {path} failed after {n} scan{'s' if n != 1 else ''} "
                       f"({reason}); the log holds those {n} scans"
                       + ("" if sink is not None or not n else
                          " (its last line may be cut short)"))
        raise CaptureWriteError(message, path=path, scans=n, stats=stats,
                                errno_=getattr(write_exc, "errno", None)) from write_exc
    if work is not None and work.error is not None:
        raise work.error
    return stats


#: The reader timeout while a capture stopped by the user (Ctrl-C, SIGTERM) stops the laser,
#: whatever ``--timeout`` says: a silent Hokuyo made Ctrl-C wait a 30 s timeout out. It bounds
#: each reply a Hokuyo waits for; a SICK's mode change keeps its own floor of 3 s per try (of
#: three), so a silent SICK still takes up to about 9 s (read from the code, not measured).
STOP_WAIT_S = 2.0


def _stop_device(reader: LaserReader, *, hurry: bool = False) -> None:
    """Best effort: leave the device idle (the log is already closed).

    ``hurry`` (the user stopped the capture): the reader's timeout is cut to
    :data:`STOP_WAIT_S` meanwhile, and a further Ctrl-C skips the stop, so the summary is still
    printed.
    """
    saved = getattr(reader, "timeout", None)
    if hurry and saved is not None:
        reader.timeout = min(saved, STOP_WAIT_S)
    try:
        with contextlib.suppress(DeviceError, OSError):
            if reader.streaming:
                reader.stop()
    except KeyboardInterrupt:
        if not hurry:
            raise
        logger.warning("stopping the laser was skipped (interrupted again)")
    finally:
        if hurry and saved is not None:
            reader.timeout = saved
