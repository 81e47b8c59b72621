"""The exception hierarchy of mcsmatch.

Every error the library raises on purpose derives from :class:`MCSMatchError`, so a caller (or the
``mcsmatch`` CLI) can catch one root and print one clear line. "No match" is *not* an error: the
matchers return a falsy :class:`~mcsmatch.matching.base.MatchResult` for it.
"""

from __future__ import annotations

__all__ = [
    "MCSMatchError",
    "ScanError",
    "LogFormatError",
    "MapFormatError",
    "DeviceError",
    "DeviceTimeout",
    "ProtocolError",
    "SolverError",
    "ResourceLimitError",
]


class MCSMatchError(Exception):
    """Root of every error mcsmatch raises deliberately."""


class ScanError(MCSMatchError, ValueError):
    """A scan or feature set is malformed (wrong shapes, negative ranges, non-finite poses...)."""


class LogFormatError(MCSMatchError, ValueError):
    """A log file line cannot be parsed. The message names the file and the line number."""

    def __init__(self, message: str, *, path: str | None = None, line: int | None = None):
        where = ""
        if path is not None:
            where = f"{path}:{line}: " if line is not None else f"{path}: "
        super().__init__(where + message)
        self.path = path
        self.line = line


class MapFormatError(MCSMatchError, ValueError):
    """A topological-map file is corrupt, foreign or of an unsupported version."""


class DeviceError(MCSMatchError, OSError):
    """A laser device or its serial port failed (open, unplug, refusal)."""


class DeviceTimeout(DeviceError, TimeoutError):
    """A device did not answer in time; the message names the port and what was expected."""


class ProtocolError(DeviceError):
    """A device answered, but not as its protocol says (NAK, refusal, bad status)."""


class SolverError(MCSMatchError, RuntimeError):
    """A clique solver failed with no usable answer (a time limit is not this: it is anytime)."""


class ResourceLimitError(MCSMatchError, RuntimeError):
    """A problem would exceed a documented memory or size budget; the message gives the estimate,
    the budget, and the parameter that sets it. Raised before the memory is allocated."""
