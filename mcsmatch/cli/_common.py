"""Helpers shared by the subcommands: loading scans from a log or the simulator, progress lines."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ..errors import MCSMatchError
from ..scan import Scan

SIM_PREFIX = "sim"


def load_scans(source: str, *, on_error: str = "raise") -> list[Scan]:
    """Scans from a CARMEN log path, or from the simulator with ``sim`` or ``sim:SEED``."""
    if source == SIM_PREFIX or source.startswith(SIM_PREFIX + ":"):
        from ..simulator import simulate_run

        text = source.split(":", 1)[1] if ":" in source else "0"
        if not text.isdigit():
            raise MCSMatchError(f"{source!r}: sim:SEED needs a non-negative integer seed")
        return simulate_run(seed=int(text)).scans
    path = Path(source)
    if not path.exists():
        raise FileNotFoundError(f"no such log file: {source}")
    from ..io.carmen import read_carmen

    return read_carmen(path, on_error=on_error).scans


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


def executor_for(jobs: int):
    """A process pool for ``jobs > 1`` (a context manager), or a stand-in for ``None``."""
    if jobs < 1:
        raise MCSMatchError(f"--jobs must be at least 1, got {jobs}")
    if jobs == 1:
        return _NoExecutor()
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(max_workers=jobs)
