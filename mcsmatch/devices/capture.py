"""Record a live laser to a CARMEN log: the library function behind ``mcsmatch capture``.

:func:`capture` opens the port, brings the device up (SICK: baud detection and switch, variant,
continuous output; Hokuyo: SCIP 2.0 bring-up and an MD stream), and writes every good scan to a
CARMEN log as it arrives, each as whole flushed lines (:class:`~mcsmatch.io.carmen.CarmenWriter`),
so Ctrl-C, an unplugged device or a killed process leaves a complete, readable file holding every
good scan received. Live counters go to ``on_status``; ``on_scan`` lets the caller run
recognition on each scan (the CLI does, with a map).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import serial

from ..errors import DeviceError, ProtocolError
from ..scan import Scan
from .readers import HokuyoURG, ReaderStats, SickLMS2xx

logger = logging.getLogger(__name__)

__all__ = ["CaptureStats", "capture", "LASER_TYPES"]

#: CARMEN laser_type codes (PROTOCOLS.md §3.1).
LASER_TYPES = {"sick": 0, "hokuyo": 2}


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
        Seconds since the first scan was requested.
    crc_errors, bad_frames, resyncs, skipped_bytes : int
        From the reader (:class:`~mcsmatch.devices.readers.ReaderStats`).
    stop_reason : str
        ``"scans"``, ``"seconds"``, ``"stopped"`` (event), ``"interrupted"`` (Ctrl-C),
        ``"device_error"`` (unplugged, silent; see ``error``), ``"stream_end"``, or ``"running"``.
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
    stop_reason: str = "running"
    error: str | None = None
    reader: ReaderStats = field(default_factory=ReaderStats, repr=False)

    @property
    def scans_per_second(self) -> float:
        return self.scans / self.elapsed if self.elapsed > 0 else 0.0

    def line(self) -> str:
        """A one-line summary for a live display."""
        return (f"{self.scans} scans  {self.scans_per_second:5.1f} scans/s  "
                f"CRC errors {self.crc_errors}  bad frames {self.bad_frames}  "
                f"resyncs {self.resyncs}")

    def _update(self, reader_stats: ReaderStats, t0: float) -> None:
        self.reader = reader_stats
        self.crc_errors = reader_stats.crc_errors
        self.bad_frames = reader_stats.bad_frames
        self.resyncs = reader_stats.resyncs
        self.skipped_bytes = reader_stats.skipped_bytes
        self.elapsed = time.monotonic() - t0


def capture(
    port_url: str | serial.SerialBase,
    protocol: str,
    out_path,
    *,
    scans: int | None = None,
    seconds: float | None = None,
    baudrate: int | None = None,
    on_scan: Callable[[Scan], None] | None = None,
    on_status: Callable[[CaptureStats], None] | None = None,
    status_interval: float = 0.5,
    stop: threading.Event | None = None,
    timeout: float = 2.0,
    variant: tuple[int, float] | str | None = "auto",
    units: str | None = None,
    hokuyo_baudrates: tuple[int, ...] | None = None,
    fsync: bool = False,
) -> CaptureStats:
    """Record scans from a SICK LMS2xx or Hokuyo SCIP 2.0 laser into a CARMEN log.

    Parameters
    ----------
    port_url : str or serial port
        Device path or pyserial URL (``/dev/ttyUSB0``, ``socket://192.168.0.10:10940``, ...),
        or an open port.
    protocol : {"sick", "hokuyo"}
    out_path : str or path-like or file
        The CARMEN log (``.gz`` writes gzip).
    scans : int, optional
        Stop after this many scans.
    seconds : float, optional
        Stop after this long (measured from the start of streaming).
    baudrate : int, optional
        SICK: the rate to switch the LMS to (default 38400; 500000 needs RS-422).
        Hokuyo RS-232: the rate to switch to with SS (default: stay). Ignored on USB/TCP.
    on_scan : callable, optional
        Called with each :class:`~mcsmatch.scan.Scan` after it is written.
    on_status : callable, optional
        Called with the live :class:`CaptureStats` every ``status_interval`` seconds and at the end.
    stop : threading.Event, optional
        Set it to end the capture cleanly.
    timeout : float
        Seconds without a scan before the device counts as silent (DeviceTimeout).
    variant : (angle deg, resolution deg) or "auto" or None
        SICK scan variant. ``"auto"`` (default) asks for the paper's 180 degrees at 0.5 degree
        and keeps the device's own variant if it refuses (LMS-FAST S14 units have no 0x3B);
        an explicit variant that is refused raises; None leaves the device's.
    units : {"cm", "mm"}, optional
        SICK distance unit; None leaves the device's.
    hokuyo_baudrates : tuple of int, optional
        Hokuyo RS-232: rates to try while looking for the sensor.
    fsync : bool
        fsync the log after every scan.

    Returns
    -------
    CaptureStats
        Never raises for a device lost mid-run: ``stop_reason="device_error"`` and ``error``
        say what happened, and the log holds every good scan before it.

    Raises
    ------
    DeviceError, DeviceTimeout, ProtocolError
        The port cannot be opened or the device does not come up (no log is created then).
    ValueError
        Bad arguments.

    Notes
    -----
    Each scan costs one CRC/check-character verification and one vectorised decode (O(n)) plus
    one formatted line; measured throughput is in ``benchmarks/bench_devices.py``.
    """
    from ..io.carmen import CarmenWriter  # heavy-ish; the devices package does not need it

    protocol = protocol.lower()
    if protocol not in LASER_TYPES:
        raise ValueError(f"protocol must be 'sick' or 'hokuyo', got {protocol!r}")
    if scans is not None and scans < 1:
        raise ValueError(f"scans must be >= 1, got {scans}")
    if seconds is not None and not seconds > 0:
        raise ValueError(f"seconds must be > 0, got {seconds}")
    stop = stop or threading.Event()

    if protocol == "sick":
        reader: SickLMS2xx | HokuyoURG = SickLMS2xx(port_url, timeout=timeout)
    else:
        reader = HokuyoURG(port_url, timeout=timeout)
    stats = CaptureStats(path=str(getattr(out_path, "name", out_path)), port=reader.port_name,
                         protocol=protocol)
    writer = None
    t0: float | None = None
    try:
        if isinstance(reader, SickLMS2xx):
            stats.device = reader.connect(baudrate=baudrate or 38400)
            if units is not None:
                reader.set_units(units)
            if variant == "auto":
                try:
                    reader.set_variant(180, 0.5)
                except ProtocolError as exc:
                    logger.warning("keeping the LMS's own scan variant: %s", exc)
            elif variant is not None:
                reader.set_variant(int(variant[0]), float(variant[1]))
        else:
            reader.connect(baudrates=hokuyo_baudrates, target_baud=baudrate)
            v = reader.version
            stats.device = " ".join(x for x in (v.get("PROD", ""), v.get("FIRM", ""),
                                                v.get("SERI", "")) if x)
        writer = CarmenWriter(out_path, laser_type=LASER_TYPES[protocol], fsync=fsync)
        writer.write_comment(f"mcsmatch capture: {protocol} on {stats.port}: {stats.device}")
        if isinstance(reader, SickLMS2xx):
            reader.start_continuous()
        else:
            reader.start_stream()
        t0 = time.monotonic()
        last_status = t0
        while True:
            if stop.is_set():
                stats.stop_reason = "stopped"
                break
            if scans is not None and stats.scans >= scans:
                stats.stop_reason = "scans"
                break
            if seconds is not None and time.monotonic() - t0 >= seconds:
                stats.stop_reason = "seconds"
                break
            if isinstance(reader, HokuyoURG) and not reader.streaming:
                stats.stop_reason = "stream_end"
                break
            scan = reader.read_scan(timeout)
            writer.write_scan(scan)
            stats.scans += 1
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
    except DeviceError as exc:
        if writer is None:
            reader.close()
            raise
        stats.stop_reason = "device_error"
        stats.error = str(exc)
        logger.warning("capture ended by a device error: %s", exc)
    finally:
        if writer is not None:
            writer.close()
            if stats.stop_reason != "device_error":
                _stop_device(reader)
        reader.close()
    if t0 is not None:
        stats._update(reader.stats, t0)
    if on_status is not None:
        on_status(stats)
    return stats


def _stop_device(reader: SickLMS2xx | HokuyoURG) -> None:
    """Best effort: leave the device idle (the log is already closed)."""
    try:
        if isinstance(reader, SickLMS2xx):
            if reader.streaming:
                reader.stop_continuous()
        elif reader.streaming:
            reader.stop_stream()
    except (DeviceError, OSError) as exc:
        logger.debug("could not stop the device: %s", exc)
