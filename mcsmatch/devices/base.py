"""What every laser reader offers, and the pyserial plumbing the built-in readers share.

:class:`LaserReader` is the protocol a reader implements so that
:func:`~mcsmatch.devices.capture.capture` and the CLI can drive any laser the same way (issue 8
item 5): ``connect`` (find the device, bring it up), ``start`` (continuous output), ``read_scan``
(the next :class:`~mcsmatch.scan.Scan`), ``stop`` (back to idle) and ``close`` (release the
port). Which reader serves which protocol name is the table in
:mod:`~mcsmatch.devices.protocols`.

Ports are opened with :func:`serial.serial_for_url`, so a device path (``/dev/ttyUSB0``,
``/dev/ttyACM0``), ``loop://``, ``socket://host:port`` (Ethernet Hokuyo, port 10940) and
``spy://`` all work; a reader also accepts an already-open port object (tests inject one).
Readers keep time with :func:`time.monotonic` and stamp scans with it (``timestamp``), the
device's own clock going to ``device_timestamp`` when it has one.

Errors: :class:`~mcsmatch.errors.DeviceTimeout` names the port and what was expected;
:class:`~mcsmatch.errors.ProtocolError` for NAKs, refusals and error statuses;
:class:`~mcsmatch.errors.DeviceError` when the port fails (unplugged adapter, closed socket).
"""

from __future__ import annotations

import logging
import re
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import serial

from ..errors import DeviceError
from ..scan import Scan

logger = logging.getLogger(__name__)

__all__ = ["LaserReader", "LaserProtocol", "ReaderStats", "SerialReader", "open_port"]


def open_port(url: str, *, baudrate: int = 9600, timeout: float = 0.05,
              exclusive: bool | None = None) -> serial.SerialBase:
    """Open ``url`` with :func:`serial.serial_for_url` in raw 8N1 mode.

    Parameters
    ----------
    url : str
        Device path or pyserial URL (``loop://``, ``socket://host:port``, ``spy://...``).
    baudrate : int
        Initial bit rate (ignored by sockets and USB CDC devices).
    timeout : float
        Read timeout of a single ``read`` call, seconds (the readers keep their own deadlines).
    exclusive : bool, optional
        Lock the port (POSIX ``flock``) so a second program cannot open it; default on for
        device paths.

    Raises
    ------
    DeviceError
        The port cannot be opened (missing, permission denied: add yourself to ``dialout``).
    """
    kwargs: dict = {"baudrate": baudrate, "timeout": timeout, "bytesize": 8, "parity": "N",
                    "stopbits": 1, "xonxoff": False, "rtscts": False}
    if exclusive is None:
        exclusive = "://" not in url
    if exclusive:
        kwargs["exclusive"] = True
    try:
        return serial.serial_for_url(url, **kwargs)
    except (serial.SerialException, OSError, ValueError) as exc:
        hint = ""
        if "ermission" in str(exc):
            hint = " (add your user to the 'dialout' group and log in again)"
        raise DeviceError(f"cannot open {url}: {exc}{hint}") from exc


@runtime_checkable
class LaserReader(Protocol):
    """The interface :func:`~mcsmatch.devices.capture.capture` drives a laser through.

    A reader is built by its protocol's table entry as ``reader(port, timeout=seconds)``
    (:class:`~mcsmatch.devices.protocols.LaserProtocol`) and used in this order::

        reader.connect(baudrate=None, **options)   # find and configure the device
        reader.start()                             # continuous output
        while ...: reader.read_scan(timeout)       # one Scan each, in arrival order
        reader.stop()                              # back to idle (best effort on the way out)
        reader.close()                             # release the port

    Attributes
    ----------
    stats : ReaderStats
        Live counters (CRC errors, resyncs, ...), read by the capture's status display.
    port_name : str
        The port, as error messages and summaries name it.
    device_info : str
        What the device reported about itself after ``connect`` (type, firmware, serial).
    streaming : bool
        Continuous output is running. A reader whose stream ends by itself (a finite SCIP
        ``MD`` request) turns it False, and the capture stops with ``"stream_end"``.
    """

    stats: ReaderStats

    @property
    def port_name(self) -> str: ...

    @property
    def device_info(self) -> str: ...

    @property
    def streaming(self) -> bool: ...

    def connect(self, *, baudrate: int | None = None, **options: Any) -> Any:
        """Find the device and bring it up; ``baudrate``: the line rate to switch to."""
        ...

    def start(self) -> None:
        """Start continuous output."""
        ...

    def read_scan(self, timeout: float | None = None) -> Scan:
        """The next scan; raises :class:`~mcsmatch.errors.DeviceTimeout` after ``timeout``."""
        ...

    def stop(self) -> None:
        """Stop continuous output (idempotent)."""
        ...

    def close(self) -> None:
        """Release the port (idempotent)."""
        ...


@dataclass(frozen=True, slots=True, eq=False)
class LaserProtocol:
    """One row of the protocol table (:data:`mcsmatch.devices.protocols.PROTOCOLS`).

    Everything that knows a protocol by name reads it from here: :func:`capture
    <mcsmatch.devices.capture.capture>` (which reader, which CARMEN laser type, which options),
    the emulator servers (:func:`~mcsmatch.devices.pty.make_emulator`,
    :func:`~mcsmatch.devices.pty.run_emulator`) and the ``--protocol`` / ``emulate`` choices of
    the CLI.

    Attributes
    ----------
    name : str
        The name on the command line (a lower-case word: ``"sick"``, ``"hokuyo"``).
    description : str
        One line for ``--help`` and the docs.
    reader : callable
        ``reader(port, timeout=seconds) -> LaserReader``; ``port`` is a URL/path or an open
        pyserial port.
    emulator : callable or None
        ``emulator(seed=int, faults=Faults, **kwargs)`` -> an emulator object (the shape
        :mod:`mcsmatch.devices.emulation` describes) that ``mcsmatch emulate NAME`` serves;
        None if the protocol has none.
    laser_type : int
        CARMEN ``laser_type`` code written into ``ROBOTLASER1`` lines (0 SICK LMS, 1 SICK PLS,
        2 Hokuyo URG, 3 simulated, 4 SICK S300, 99 unknown; PROTOCOLS.md §3.1).
    connect_options : tuple of str
        Keyword options of ``reader.connect`` a capture may pass through (besides
        ``baudrate``); anything else is refused with a clear error.
    capture_defaults : mapping
        Options a capture passes to ``connect`` unless the caller overrides them.
    tcp : bool
        The emulator may be served over TCP (Ethernet models).
    baud_rates : tuple of int
        The bit rates ``--baud`` may ask for (checked before the port is opened); empty: any.
    """

    name: str
    description: str
    reader: Callable[..., LaserReader]
    emulator: Callable[..., Any] | None = None
    laser_type: int = 99
    connect_options: tuple[str, ...] = ()
    capture_defaults: Mapping[str, Any] = field(default_factory=dict)
    tcp: bool = False
    baud_rates: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not re.fullmatch(r"[a-z][a-z0-9_-]*", self.name):
            raise ValueError(f"protocol name must be a lower-case word, got {self.name!r}")
        if not callable(self.reader):
            raise TypeError(f"protocol {self.name!r}: reader must be callable")
        if self.emulator is not None and not callable(self.emulator):
            raise TypeError(f"protocol {self.name!r}: emulator must be callable or None")
        if not isinstance(self.laser_type, int) or self.laser_type < 0:
            raise ValueError(f"protocol {self.name!r}: laser_type must be a CARMEN code >= 0")
        unknown = set(self.capture_defaults) - set(self.connect_options)
        if unknown:
            raise ValueError(f"protocol {self.name!r}: capture_defaults {sorted(unknown)} are "
                             f"not in connect_options")


@dataclass(slots=True)
class ReaderStats:
    """Counters a reader keeps (what a capture shows while it runs).

    Attributes
    ----------
    scans : int
        Good scans returned.
    bad_frames : int
        Frames/replies rejected: CRC or check-character failures, bad lengths, undecodable.
    crc_errors : int
        SICK CRC mismatches / SCIP check-character failures.
    resyncs : int
        Times the framer lost and regained synchronisation.
    skipped_bytes : int
        Garbage bytes discarded between frames.
    naks : int
        NAK bytes received (SICK).
    retries : int
        Commands re-sent after a NAK or a missing answer.
    error_statuses : int
        Stream replies carrying an error status instead of data (SCIP 21-98), skipped.
    duplicates : int
        Scans dropped because they repeated the previous one's device timestamp.
    bytes_in : int
    """

    scans: int = 0
    bad_frames: int = 0
    crc_errors: int = 0
    resyncs: int = 0
    skipped_bytes: int = 0
    naks: int = 0
    retries: int = 0
    error_statuses: int = 0
    duplicates: int = 0
    bytes_in: int = 0


class SerialReader:
    """Port handling shared by the serial readers (a base class, not part of the protocol).

    Opens ``port`` with :func:`open_port` when given a URL (and closes it in :meth:`close`), or
    uses an already-open pyserial port (left open). ``framer``, optional, is the protocol's pure
    byte parser (``feed(bytes) -> list of frames``, ``reset()``); :meth:`_next_frame` pumps the
    port through it (a reader without one uses :meth:`_read_some` directly). Subclasses
    implement the :class:`LaserReader` methods on top of :meth:`_next_frame`, :meth:`_write` and
    :meth:`_new_scan`, and keep :attr:`stats` in step with the framer's counters in
    :meth:`_sync_stats`.
    """

    def __init__(self, port: str | serial.SerialBase, *, baudrate: int, timeout: float,
                 framer: Any = None):
        if not (isinstance(timeout, (int, float)) and timeout > 0):
            raise DeviceError(f"timeout must be a positive number of seconds, got {timeout!r}")
        if isinstance(port, str):
            self.port = open_port(port, baudrate=baudrate)
            self._owns_port = True
        else:
            self.port = port
            self._owns_port = False
            try:
                if getattr(self.port, "timeout", None) in (None, 0):
                    self.port.timeout = 0.05
            except (ValueError, serial.SerialException):
                pass
        self.timeout = float(timeout)
        self.stats = ReaderStats()
        self.framer = framer
        self._frames: deque[Any] = deque()  # framed, not yet consumed
        self._undecodable = 0
        self._scan_count = 0

    @property
    def port_name(self) -> str:
        return str(getattr(self.port, "name", None) or getattr(self.port, "port", "?"))

    def _read_some(self) -> bytes:
        """Whatever the port has (waits up to the port's read timeout)."""
        try:
            n = self.port.in_waiting
            data = self.port.read(n if n > 0 else 1)
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(f"{self.port_name}: port failed while reading ({exc}); "
                              f"device unplugged or switched off?") from exc
        self.stats.bytes_in += len(data)
        return data

    def _sync_stats(self) -> None:
        """Copy the framer's counters into :attr:`stats` (after every feed)."""

    def _next_frame(self, deadline: float) -> Any:
        """The next frame off the port, or None once ``time.monotonic()`` reaches ``deadline``."""
        while not self._frames:
            if time.monotonic() >= deadline:
                return None
            data = self._read_some()
            if data:
                self._frames.extend(self.framer.feed(data))
                self._sync_stats()
        return self._frames.popleft()

    def _reset_framing(self) -> None:
        """Forget partial and queued frames (after a rate switch, a probe, a reset)."""
        self.framer.reset()
        self._frames.clear()

    def _count_undecodable(self) -> None:
        """A frame passed the framer's checks but does not decode: count it as a bad frame."""
        self._undecodable += 1
        self._sync_stats()

    def _new_scan(self, **fields: Any) -> Scan:
        """A :class:`Scan` from ``fields``, numbered in arrival order and counted."""
        scan = Scan(index=self._scan_count, **fields)
        self._scan_count += 1
        self.stats.scans += 1
        return scan

    def scans(self, max_scans: int | None = None, *, timeout: float | None = None
              ) -> Iterator[Scan]:
        """Iterate over streamed scans (``start()`` first if not streaming), until ``max_scans``
        or until the stream ends by itself (a finite SCIP request)."""
        if not self.streaming:
            self.start()
        n = 0
        while (max_scans is None or n < max_scans) and self.streaming:
            yield self.read_scan(timeout)
            n += 1

    def _write(self, data: bytes) -> None:
        try:
            self.port.write(data)
            self.port.flush()
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(f"{self.port_name}: port failed while writing ({exc})") from exc

    def _set_baud(self, baud: int) -> None:
        try:
            self.port.baudrate = baud
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceError(f"{self.port_name}: cannot set {baud} baud ({exc})") from exc

    def _flush_input(self) -> None:
        try:
            self.port.reset_input_buffer()
        except (serial.SerialException, OSError, AttributeError):
            pass

    def close(self) -> None:
        """Close the port if this reader opened it."""
        if self._owns_port:
            try:
                self.port.close()
            except (serial.SerialException, OSError):
                pass

    def __enter__(self):
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
