"""The Hokuyo SCIP 2.0 reader: a :class:`~mcsmatch.devices.base.LaserReader` on pyserial.

USB (CDC-ACM), RS-232 or TCP (``socket://host:10940``); the replies are parsed and decoded by the
pure functions of :mod:`~mcsmatch.devices.hokuyo.wire` (PROTOCOLS.md Part 2).
"""

from __future__ import annotations

import logging
import statistics
import time

import numpy as np
import serial

from ...errors import DeviceError, DeviceTimeout, ProtocolError
from ...scan import Scan
from ..base import SerialReader
from . import wire as scip

logger = logging.getLogger(__name__)

__all__ = ["HokuyoURG", "STATUS_HINTS"]


_SCIP_RATES = (19200, 57600, 115200, 250000, 500000, 750000, 38400)


class HokuyoURG(SerialReader):
    """A Hokuyo URG-04LX family scanner speaking SCIP 2.0, on USB/RS-232 or TCP (Part 2).

    Parameters
    ----------
    port : str or serial port
        ``/dev/ttyACM0`` (USB), ``/dev/ttyUSB0`` (RS-232 adapter), ``socket://host:10940``
        (Ethernet models), or an open pyserial port.
    baudrate : int
        Host rate for RS-232 (19200 after power-up); irrelevant on USB and TCP.
    timeout : float
        Seconds to wait for a reply or a scan before :class:`DeviceTimeout`.

    Examples
    --------
    Not run here (needs a device or an emulator)::

        with HokuyoURG("/dev/ttyACM0") as urg:
            urg.connect()
            scan = urg.get_scan()                 # GD over AMIN..AMAX
            urg.start_stream()                    # MD, unlimited
            for scan in urg.scans(max_scans=50):
                ...
    """

    def __init__(self, port: str | serial.SerialBase, *, baudrate: int = 19200,
                 timeout: float = 2.0):
        super().__init__(port, baudrate=baudrate, timeout=timeout, framer=scip.ReplyParser())
        self.params = scip.URG_04LX
        self.version: dict[str, str] = {}
        self.unwrap = scip.TimestampUnwrapper()
        self.clock_offset: float | None = None
        self.laser_on = False
        self._stream: scip.ScanRequest | None = None
        self._last_ts: int | None = None
        self._tag = 0

    def _sync_stats(self) -> None:
        self.stats.resyncs = self.framer.resyncs
        self.stats.crc_errors = self.framer.bad_replies
        self.stats.bad_frames = self.framer.bad_replies + self._undecodable

    def _drain(self, quiet: float = 0.2, limit: float = 2.0) -> None:
        """Read and discard until ``quiet`` seconds pass without data."""
        end = time.monotonic() + limit
        last = time.monotonic()
        while time.monotonic() < end and time.monotonic() - last < quiet:
            if self._read_some():
                last = time.monotonic()
        self._reset_framing()

    def command(self, cmd: str, params: str = "", *, ok: tuple[str, ...] = ("00",),
                timeout: float | None = None) -> scip.ScipReply:
        """Send a SCIP command and wait for its reply (matched by its echo).

        Replies to other commands (e.g. stream data still in flight) are skipped.

        Raises
        ------
        DeviceTimeout
            No reply with this echo within ``timeout``.
        ProtocolError
            The status is not in ``ok`` (message gives the code and its meaning).
        """
        timeout = self.timeout if timeout is None else timeout
        line = scip.command(cmd, params)
        echo = line[:-1]
        self._write(line)
        deadline = time.monotonic() + timeout
        while True:
            r = self._next_frame(deadline)
            if r is None:
                raise DeviceTimeout(f"{self.port_name}: no reply to {echo.decode()} within "
                                    f"{timeout:.1f} s (expected '{echo.decode()}' echo + status)")
            if r.echo != echo:
                continue
            if not r.status_ok:
                raise ProtocolError(f"{self.port_name}: {echo.decode()} reply failed its check "
                                    f"character")
            if r.bad_lines and cmd[:2] in ("VV", "PP", "II"):
                # some URG-04LX units send an info line with a "wrong" sum (urg_c PR #4)
                logger.warning("%s: %d %s info line(s) failed their check character",
                               self.port_name, r.bad_lines, cmd[:2])
            elif r.bad_lines:
                raise ProtocolError(f"{self.port_name}: {echo.decode()} reply has {r.bad_lines} "
                                    f"line(s) failing their check character")
            if r.status_text not in ok:
                meaning = STATUS_HINTS.get((cmd[:2], r.status_text)) or \
                    scip.STATUS_MEANINGS.get(r.status_text, "error")
                raise ProtocolError(f"{self.port_name}: {echo.decode()} answered status "
                                    f"{r.status_text} ({meaning})")
            return r

    # bring-up ---------------------------------------------------------------------------
    def _probe(self, timeout: float) -> bool:
        self._flush_input()
        self._reset_framing()
        self._write(b"\n")
        try:
            r = self.command("QT", ok=("00", "0E", "E", "0"), timeout=timeout)
        except (DeviceTimeout, ProtocolError):
            return False
        if r.status_text == "E":  # SCIP 1.1 firmware
            self._write(b"SCIP2.0\n")
            self._drain(0.2)
            try:
                self.command("QT", timeout=timeout)
            except (DeviceTimeout, ProtocolError):
                return False
        elif r.status_text == "0E":  # in time-sync mode
            try:
                self.command("TM2", ok=("00", "03"), timeout=timeout)
                self.command("QT", timeout=timeout)
            except (DeviceTimeout, ProtocolError):
                return False
        return True

    def connect(self, *, baudrate: int | None = None, baudrates: tuple[int, ...] | None = None,
                target_baud: int | None = None, probe_timeout: float = 0.5) -> scip.HokuyoParams:
        """Bring the sensor up (§2.11): stop any stream, ensure SCIP 2.0, read VV and PP.

        Parameters
        ----------
        baudrates : tuple of int, optional
            RS-232 only: rates to try after the current one. ``None`` tries only the current
            rate (right for USB and TCP, where the rate is meaningless, §2.13).
        target_baud, baudrate : int, optional
            RS-232 only: switch to this rate with SS afterwards (``baudrate`` is the
            :class:`~mcsmatch.devices.base.LaserReader` spelling; either may be given).

        Returns
        -------
        HokuyoParams
            Geometry from PP.
        """
        if baudrate is not None and target_baud is not None and baudrate != target_baud:
            raise DeviceError(f"baudrate {baudrate} and target_baud {target_baud} disagree")
        target_baud = target_baud if target_baud is not None else baudrate
        order = [int(getattr(self.port, "baudrate", 0) or 0)]
        if baudrates:
            order += [b for b in baudrates if b != order[0]]
        for i, baud in enumerate(order):
            if i:
                self._set_baud(baud)
                time.sleep(0.05)
            if self._probe(probe_timeout):
                break
        else:
            raise DeviceTimeout(f"{self.port_name}: no SCIP 2.0 sensor answered QT at "
                                f"{', '.join(map(str, order))} baud")
        self._drain(0.1)
        self.laser_on = False
        self._stream = None
        if target_baud is not None and target_baud != order[i]:
            self.set_baud(target_baud)
        self.version = scip.parse_info(self.command("VV"))
        self.params = scip.HokuyoParams.from_info(scip.parse_info(self.command("PP")))
        return self.params

    @property
    def device_info(self) -> str:
        """Product, firmware and serial number from VV, empty before :meth:`connect`."""
        v = self.version
        return " ".join(x for x in (v.get("PROD", ""), v.get("FIRM", ""), v.get("SERI", "")) if x)

    def start(self) -> None:
        """:class:`~mcsmatch.devices.base.LaserReader` ``start``: an unlimited MD stream over
        AMIN..AMAX (:meth:`start_stream`)."""
        self.start_stream()

    def stop(self) -> None:
        """:class:`~mcsmatch.devices.base.LaserReader` ``stop``: :meth:`stop_stream` if
        streaming (idempotent)."""
        if self.streaming:
            self.stop_stream()

    def set_baud(self, baud: int) -> None:
        """SS: switch the sensor's RS-232 rate, then the host's (03 'already' is fine)."""
        r = self.command("SS", f"{baud:06d}", ok=("00", "03", "04"))
        if r.status_text == "00":
            self._set_baud(baud)
            time.sleep(0.05)
            self._drain(0.05)

    def status(self) -> dict[str, str]:
        """II: the sensor's state lines as a dict."""
        return scip.parse_info(self.command("II"))

    def laser(self, on: bool) -> None:
        """BM (on; '02 already on' accepted) or QT (off, also stops a stream)."""
        if on:
            self.command("BM", ok=("00", "02"))
        else:
            self.command("QT")
            self._stream = None
        self.laser_on = on

    def reset(self, *, partial: bool = False) -> None:
        """RS (full: laser off, default rate and speed, timer reset) or RT (partial)."""
        self.command("RT" if partial else "RS")
        self._stream = None
        self.laser_on = False
        self.unwrap.reset()
        self._last_ts = None

    def sync_time(self, samples: int = 5) -> float:
        """TM0, ``samples`` x TM1, TM2: offset = median(sensor - host midpoint) seconds (§2.10).

        Stores and returns :attr:`clock_offset`; ``host_time = sensor_time - clock_offset``.
        """
        if samples < 1:
            raise DeviceError("sync_time needs at least one sample")
        self.command("TM0", ok=("00", "02"))
        offsets = []
        try:
            for _ in range(samples):
                t0 = time.monotonic()
                r = self.command("TM1")
                t1 = time.monotonic()
                if not r.lines or len(r.lines[0]) != 4:
                    raise ProtocolError(f"{self.port_name}: TM1 reply has no time line")
                offsets.append(scip.decode_value(r.lines[0]) / 1000.0 - (t0 + t1) / 2.0)
        finally:
            self.command("TM2", ok=("00", "03"))
        self.laser_on = False
        self._stream = None
        self.clock_offset = statistics.median(offsets)
        return self.clock_offset

    # scans ------------------------------------------------------------------------------
    def _request(self, cmd: str, start: int | None, end: int | None, cluster: int,
                 interval: int = 0, count: int = 0) -> scip.ScanRequest:
        p = self.params
        start = p.amin if start is None else start
        end = p.amax if end is None else end
        for name, v, hi in (("start", start, p.last_step), ("end", end, p.last_step),
                            ("cluster", cluster, 99), ("interval", interval, 9),
                            ("count", count, 99)):
            if not 0 <= v <= hi:
                raise DeviceError(f"{cmd} {name} must be in 0..{hi}, got {v}")
        if end < start:
            raise DeviceError(f"{cmd} end step {end} is before start step {start}")
        return scip.ScanRequest(cmd, start, end, cluster, interval, count)

    def _to_scan(self, data: scip.HokuyoScanData, host_time: float) -> Scan:
        p = self.params
        req = data.request
        c = max(req.cluster, 1)
        # nominal cluster centres (evenly spaced even when the last cluster is cut by ``end``)
        angles = p.step_angle(req.start + c * np.arange(data.values.size) + (c - 1) / 2.0)
        ranges = scip.ranges_from_mm(data.values, p)
        device_time = self.unwrap(data.timestamp_ms)
        return self._new_scan(ranges=ranges, angles=angles, timestamp=host_time,
                              max_range=p.dmax_mm / 1000.0, min_range=p.dmin_mm / 1000.0,
                              device_timestamp=device_time)

    def get_scan(self, start: int | None = None, end: int | None = None, cluster: int = 1, *,
                 two_char: bool = False) -> Scan:
        """GD (3-char, full range) or GS (2-char, <= 4095 mm): one scan; switches the laser on."""
        if self._stream is not None:
            raise DeviceError(f"{self.port_name}: stop the stream before get_scan()")
        req = self._request("GS" if two_char else "GD", start, end, cluster)
        if not self.laser_on:
            self.laser(True)
        r = self.command(req.command, req.line()[2:].decode())
        try:
            data = scip.decode_scan_reply(r)
        except ProtocolError as exc:
            self._count_undecodable()
            raise ProtocolError(f"{self.port_name}: {exc}") from exc
        return self._to_scan(data, time.monotonic())

    def start_stream(self, start: int | None = None, end: int | None = None, cluster: int = 1,
                     interval: int = 0, count: int = 0, *, two_char: bool = False) -> None:
        """MD/MS: stream ``count`` scans (0 = until :meth:`stop_stream`), one per interval+1."""
        req = self._request("MS" if two_char else "MD", start, end, cluster, interval, count)
        self.command(req.command, req.line()[2:].decode())
        self._stream = req
        self._remaining = count
        self.framer.resync_prefixes = (req.echo_prefix(),)
        self.laser_on = True

    def stop_stream(self) -> None:
        """QT, consuming the partial scan in flight until the QT echo (§2.7 step 5)."""
        self._stream = None
        self.framer.resync_prefixes = ()
        self.command("QT")
        self.laser_on = False

    @property
    def streaming(self) -> bool:
        return self._stream is not None

    def read_scan(self, timeout: float | None = None) -> Scan:
        """The next streamed scan. Error-status replies (21-98) are skipped and counted."""
        req = self._stream
        if req is None:
            raise DeviceError(f"{self.port_name}: no stream running (call start_stream())")
        timeout = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + timeout
        prefix = req.echo_prefix()
        while True:
            r = self._next_frame(deadline)
            if r is None:
                raise DeviceTimeout(
                    f"{self.port_name}: no {req.command} scan within {timeout:.1f} s "
                    f"(expected '{prefix.decode()}..' replies with status 99)")
            if not r.valid:
                continue  # damaged: counted by the parser
            if not r.echo.startswith(prefix):
                self._count_undecodable()  # a damaged echo (nothing else is in flight)
                continue
            if r.status_text == "00":
                continue  # the acknowledgement
            if r.status_text != "99":
                self.stats.error_statuses += 1
                logger.warning("%s: stream reply with status %s skipped", self.port_name,
                               r.status_text)
                continue
            try:
                data = scip.decode_scan_reply(r)
            except ProtocolError as exc:
                self._count_undecodable()
                logger.debug("%s: undecodable scan reply: %s", self.port_name, exc)
                continue
            if self._last_ts is not None and data.timestamp_ms == self._last_ts:
                self.stats.duplicates += 1
                continue
            self._last_ts = data.timestamp_ms
            scan = self._to_scan(data, time.monotonic())
            if req.count and data.request.remaining == 0:
                self._stream = None
                self.framer.resync_prefixes = ()
                self.laser_on = False
            return scan


#: Command-specific meanings of statuses (§2.6).
STATUS_HINTS: dict[tuple[str, str], str] = {
    ("BM", "01"): "laser malfunction",
    ("GD", "10"): "laser is off",
    ("GS", "10"): "laser is off",
    ("GD", "04"): "end step out of range",
    ("MD", "04"): "end step out of range",
    ("GD", "05"): "end step before start step",
    ("SS", "02"): "invalid bit rate",
    ("SS", "04"): "bit rate not supported",
    ("TM", "04"): "TM1 while not in time mode",
}
