"""Helpers shared by the subcommands: loading scans from any scan source, progress lines."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from ..errors import LogFormatError, MCSMatchError
from ..scan import Scan

SIM_PREFIX = "sim"
#: Loads shorter than this (seconds) show no progress line (12.17: "every step over a second").
PROGRESS_DELAY = 1.0


def load_scans(source: str, *, on_error: str = "raise", progress=None, **options) -> list[Scan]:
    """The scans of any scan source (:func:`mcsmatch.io.open_scans`): a log, a bag, ``sim:SEED``.

    A thin wrapper: ``open_scans(source, on_error=..., **options).scans``; ``on_error`` is passed
    only to sources that take it when it is not the default.
    """
    from ..io import open_scans

    if on_error != "raise":
        options["on_error"] = on_error
    return open_scans(source, progress=progress, **options).scans


def add_source_arguments(parser) -> None:
    """The options every command that reads a scan source takes (after its ``log`` argument)."""
    g = parser.add_argument_group(
        "scan source", "LOG is a CARMEN log (plain or gzip), a ROS 1 bag (.bag), a ROS 2 bag "
        "(directory, .db3 or .mcap), a Victoria Park directory or 'sim[:SEED]'")
    g.add_argument("--topic", help="ROS bag: the sensor_msgs/LaserScan topic (needed when the bag "
                   "has several)")
    g.add_argument("--odom", metavar="TOPIC|tf", help="ROS bag: odometry from this "
                   "nav_msgs/Odometry topic or from 'tf' (default: the bag's only odometry topic, "
                   "else tf)")
    g.add_argument("--truth", metavar="TUM|/TOPIC|none", help="ground-truth poses from a TUM "
                   "trajectory file (any source) or a bag's odometry topic; 'none': no ground "
                   "truth (a raw log, whose poses are its odometry)")
    g.add_argument("--skip-bad-lines", action="store_true", help="skip malformed log lines "
                   "(or bag messages) with a warning instead of failing")


class _DelayedProgress:
    """Drive a :class:`Progress` line only once the load has taken :data:`PROGRESS_DELAY` s."""

    def __init__(self, label: str, delay: float = PROGRESS_DELAY) -> None:
        self._label = label
        self._delay = delay
        self._t0 = time.monotonic()
        self._line: Progress | None = None

    def __call__(self, done: int, total: int) -> None:
        if self._line is None:
            if time.monotonic() - self._t0 < self._delay:
                return
            self._line = Progress(self._label)
        if self._line.enabled:
            self._line(done, total)


def add_max_scans_argument(parser) -> None:
    """``--max-scans N``: only the first N scans of the source (:func:`load_scans_from_args`
    checks and applies it)."""
    parser.add_argument("--max-scans", type=int, default=None, metavar="N",
                        help="use only the first N scans of the source")


def check_max_scans(args) -> None:
    """Refuse a ``--max-scans`` below 1 (before any scan is read)."""
    n = getattr(args, "max_scans", None)
    if n is not None and n < 1:
        raise MCSMatchError(f"--max-scans must be at least 1, got {n}")


def load_scans_from_args(args) -> list[Scan]:
    """The scans named by ``args.log`` with the :func:`add_source_arguments` options, cut to
    the first ``args.max_scans`` when the command has :func:`add_max_scans_argument`."""
    check_max_scans(args)
    options = {"topic": getattr(args, "topic", None), "odom": getattr(args, "odom", None),
               "truth": getattr(args, "truth", None)}
    on_error = "warn" if getattr(args, "skip_bad_lines", False) else "raise"
    label = f"loading {Path(str(args.log).rstrip('/')).name or args.log}"
    try:
        scans = load_scans(args.log, on_error=on_error, progress=_DelayedProgress(label),
                           **options)
    except LogFormatError as exc:
        if on_error != "raise" or exc.line is None:
            raise
        raise LogFormatError(f"{exc} (--skip-bad-lines skips malformed lines)") from exc
    if not scans:  # say why here, once, rather than "index 0 out of range" or "got 0" later
        raise LogFormatError(f"no laser scans in it ({_SCAN_KINDS})", path=str(args.log))
    return scans[:getattr(args, "max_scans", None)]


_SCAN_KINDS = ("a CARMEN log's scans are its FLASER, RAWLASER1-4 and ROBOTLASER1 lines; a bag's "
               "its sensor_msgs/LaserScan messages, --topic picks the topic")


def pick(scans: list[Scan], index: int, what: str) -> Scan:
    """Scan ``index`` (0-based, as printed) of ``scans``; ``what`` names the argument in errors.

    Negative indices are refused: Python's "count from the end" would silently match the last
    scan and print it as "scan -1", which names no scan of the log.

    Raises
    ------
    MCSMatchError
        ``index`` is negative or not below ``len(scans)``; the message names the value.
    """
    if index < 0:
        numbered = f"from 0 to {len(scans) - 1}" if scans else "from 0"
        raise MCSMatchError(f"{what} index {index} is negative: scans are numbered {numbered} "
                            f"(the log has {len(scans)} scans)")
    if index >= len(scans):
        raise MCSMatchError(f"{what} index {index} out of range: the log has {len(scans)} scans")
    return scans[index]


class Progress:
    """A one-line progress display on stderr (only when stderr is a terminal, or forced)."""

    def __init__(self, label: str, *, stream=None, force: bool = False,
                 interval: float = 0.2) -> None:
        self.label = label
        self.stream = sys.stderr if stream is None else stream
        self.enabled = force or self.stream.isatty()
        self.interval = interval
        self._last = 0.0
        self._t0 = time.monotonic()

    def __call__(self, done: int, total: int) -> None:
        now = time.monotonic()
        if not self.enabled or (now - self._last < self.interval and done < total):
            return
        self._last = now
        rate = done / max(now - self._t0, 1e-9)
        eta = (total - done) / rate if rate > 0 else float("inf")
        self.stream.write(f"\r{self.label}: {done}/{total} ({100.0 * done / max(total, 1):.0f}%)"
                          f", {rate:.1f}/s, eta {eta:.0f} s   ")
        if done >= total:
            self.stream.write("\n")
        self.stream.flush()


def matcher_names(spec: str) -> list[str]:
    """``"all"`` or comma-separated registry names -> a list of names (validated)."""
    from ..matching import MATCHERS, get_matcher

    names = sorted(MATCHERS) if spec == "all" else [s.strip() for s in spec.split(",") if s]
    for name in names:
        get_matcher(name)  # raises ValueError listing the valid names
    return names


class _NoExecutor:
    def __enter__(self):
        return None

    def __exit__(self, *exc) -> None:
        return None


def _init_worker(clock: str) -> None:
    """Worker initializer: Ctrl-C is the parent's to handle (a worker's traceback is noise);
    the matchers' deadlines are read on the parent's clock (``clock``: see
    :func:`mcsmatch.deadline_clock`)."""
    import signal

    from .._deadline import set_deadline_clock

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    set_deadline_clock(clock)


def executor_for(jobs: int):
    """A process pool for ``jobs > 1`` (a context manager), or a stand-in for ``None``.

    Leaving the pool's ``with`` by an exception (Ctrl-C, an error in a task) cancels the tasks
    not started and ends the workers at once: a plain pool waited for every task submitted
    (158 s of an Intel ``evaluate --jobs 2`` after Ctrl-C). Workers ignore SIGINT and read
    the matchers' deadlines on the caller's clock.
    """
    if jobs < 1:
        raise MCSMatchError(f"--jobs must be at least 1, got {jobs}")
    if jobs == 1:
        return _NoExecutor()
    from concurrent.futures import ProcessPoolExecutor

    class _Pool(ProcessPoolExecutor):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self._unfinished = set()  # futures submitted and not done yet

        def submit(self, fn, /, *args, **kwargs):
            future = super().submit(fn, *args, **kwargs)
            self._unfinished.add(future)
            future.add_done_callback(self._unfinished.discard)
            return future

        def __exit__(self, exc_type, exc, tb):
            if exc_type is None:
                return super().__exit__(exc_type, exc, tb)
            processes = list((getattr(self, "_processes", None) or {}).values())
            # cancel here, not only through shutdown(cancel_futures=True): that is done later
            # by the pool's manager thread, which under load saw the terminated workers first
            # and failed the waiting tasks as BrokenProcessPool instead of cancelling them
            for future in list(self._unfinished):
                future.cancel()  # refused (False) by the tasks already running
            self.shutdown(wait=False, cancel_futures=True)
            for process in processes:  # the running tasks too: nobody waits for them
                process.terminate()
            for process in processes:
                process.join(timeout=5)
            return False

    from .._deadline import clock_name

    return _Pool(max_workers=jobs, initializer=_init_worker, initargs=(clock_name(),))


#: The commands whose ``--out`` is a results folder (capture's is the log file; convert's OUT
#: is positional), and their other output paths checked before the work starts.
OUTPUT_FOLDER_COMMANDS = frozenset({"evaluate", "loops", "localise", "detect", "demo", "bench"})
_OUTPUT_FILES = {"save_map": "--save-map", "plot": "--plot"}


def _writable_parent(path: Path) -> Path | None:
    """The nearest existing ancestor of ``path`` if it is not a writable folder, else None."""
    parent = path.absolute().parent
    while not parent.exists():
        parent = parent.parent
    return None if parent.is_dir() and os.access(parent, os.W_OK | os.X_OK) else parent


def check_outputs(args) -> None:
    """Refuse, before any work, output paths a command could only fail on at the end.

    A results folder (``--out`` of :data:`OUTPUT_FOLDER_COMMANDS`) must be a folder or makable
    under a writable one; ``--save-map`` and ``--plot`` files need a writable folder to be
    written in (none is made for them); ``--plot`` must name a format matplotlib writes. An
    Intel ``loops`` run takes minutes: a mistyped ``--out`` found after it threw the run away
    with ``[Errno 17] File exists``.

    Raises
    ------
    ValueError
        Naming the option and the path.
    """
    out = getattr(args, "out", None)
    if out and args.command in OUTPUT_FOLDER_COMMANDS:
        folder = Path(out)
        if folder.exists() and not folder.is_dir():
            raise ValueError(f"--out {out}: exists and is not a folder")
        if not folder.exists() and (bad := _writable_parent(folder)) is not None:
            raise ValueError(f"--out {out}: cannot make it under {bad} (not a writable folder)")
    for name, option in _OUTPUT_FILES.items():
        value = getattr(args, name, None)
        if not value or not isinstance(value, (str, os.PathLike)):
            continue
        path = Path(value)
        parent = path.absolute().parent
        if path.is_dir():
            raise ValueError(f"{option} {value}: is a folder, not a file")
        if not parent.is_dir():  # the file is written where it is named, no folder made
            raise ValueError(f"{option} {value}: there is no folder {parent}")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise ValueError(f"{option} {value}: cannot write in {parent}")
        if name == "plot":
            from matplotlib.figure import Figure

            formats = Figure().canvas.get_supported_filetypes()
            suffix = path.suffix.lower().lstrip(".")
            if suffix not in formats:
                raise ValueError(f"--plot {value}: matplotlib writes {', '.join(sorted(formats))}"
                                 f" (the name's suffix says which), not {suffix or 'no suffix'!r}")
