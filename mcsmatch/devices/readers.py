"""Readers for live lasers on pyserial: SICK LMS2xx and Hokuyo SCIP 2.0.

Ports are opened with :func:`serial.serial_for_url`, so a device path (``/dev/ttyUSB0``,
``/dev/ttyACM0``), ``loop://``, ``socket://host:port`` (Ethernet Hokuyo, port 10940) and
``spy://`` all work; a reader also accepts an already-open port object (tests inject one).
Framing and decoding live in :mod:`~mcsmatch.devices.sick` and :mod:`~mcsmatch.devices.hokuyo`;
the readers only move bytes, keep time with :func:`time.monotonic` and turn replies into
:class:`~mcsmatch.scan.Scan` objects (host monotonic ``timestamp``, the device's own clock in
``device_timestamp`` when it has one).

Errors: :class:`~mcsmatch.errors.DeviceTimeout` names the port and what was expected;
:class:`~mcsmatch.errors.ProtocolError` for NAKs, refusals and error statuses;
:class:`~mcsmatch.errors.DeviceError` when the port fails (unplugged adapter, closed socket).
"""

from __future__ import annotations

import logging
import statistics
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import serial

from ..errors import DeviceError, DeviceTimeout, ProtocolError
from ..scan import Scan
from . import hokuyo as scip
from . import sick

logger = logging.getLogger(__name__)

__all__ = ["open_port", "ReaderStats", "SickLMS2xx", "HokuyoURG", "open_reader"]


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


class _Reader:
    """Port handling shared by both readers."""

    def __init__(self, port: str | serial.SerialBase, *, baudrate: int, timeout: float):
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
        self._undecodable = 0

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


# ======================================================================================= SICK
class SickLMS2xx(_Reader):
    """A SICK LMS 200/211/220/221/291 on a serial line (PROTOCOLS.md Part 1).

    Parameters
    ----------
    port : str or serial port
        URL/path, or an open pyserial port (left open by :meth:`close`).
    address : int
        LMS address (0 by default; replies carry ``0x80 | address``).
    baudrate : int
        Rate the host starts at (the LMS powers up at 9600 unless a permanent rate is stored).
    timeout : float
        Seconds to wait for an answer or a scan before :class:`DeviceTimeout`.
    settle : float
        Pause after switching the host's rate (drivers use 0.25-1 s, §1.5).

    Examples
    --------
    A typical bring-up (not run here: it needs a device or an emulator)::

        with SickLMS2xx("/dev/ttyUSB0") as lms:
            lms.connect(baudrate=38400)           # find the LMS, switch to 38400
            lms.set_variant(180, 0.5)              # 361 values
            lms.start_continuous()
            for scan in lms.scans(max_scans=100):
                ...
    """

    def __init__(self, port: str | serial.SerialBase, *, address: int = 0,
                 baudrate: int = 9600, timeout: float = 2.0, settle: float = 0.1):
        super().__init__(port, baudrate=baudrate, timeout=timeout)
        self.address = address
        self.settle = settle
        self.framer = sick.TelegramFramer(replies=True, address=address)
        self.measuring_mode = 0
        self.indices = False
        self.streaming = False
        self.type_string: str | None = None
        self.power_on: bytes | None = None
        self._queue: deque[sick.Telegram | sick.Handshake] = deque()
        self._scan_count = 0
        self._last_index: int | None = None
        self._index_base = 0
        self._last_status_byte = 0x10
        #: The last decoded B0 telegram (status byte, field/reflectivity flags, raw values).
        self.last_measurement: sick.SickMeasurement | None = None

    @property
    def baudrate(self) -> int:
        return int(self.port.baudrate)

    def _sync_stats(self) -> None:
        f, s = self.framer, self.stats
        s.crc_errors = f.crc_errors
        s.bad_frames = f.crc_errors + f.bad_lengths + self._undecodable
        s.resyncs = f.resyncs
        s.skipped_bytes = f.skipped_bytes

    def _pump(self) -> None:
        data = self._read_some()
        if data:
            self._queue.extend(self.framer.feed(data))
            self._sync_stats()

    def _next_event(self, deadline: float) -> sick.Telegram | sick.Handshake | None:
        while not self._queue:
            if time.monotonic() >= deadline:
                return None
            self._pump()
        return self._queue.popleft()

    # commands -------------------------------------------------------------------------
    def transact(self, telegram: bytes, expect: int, *, timeout: float | None = None,
                 retries: int = 2, what: str = "reply") -> sick.Telegram:
        """Send a host telegram and return the reply with code ``expect``.

        Measured-value telegrams arriving meanwhile (a stream being stopped) are skipped.
        A NAK re-sends after 30 ms (at most ``retries`` times); a 0x92 reply raises.

        Raises
        ------
        DeviceTimeout
            No reply within ``timeout`` (per attempt).
        ProtocolError
            NAKs on every attempt, or the LMS answered 0x92 (command not possible now).
        """
        timeout = self.timeout if timeout is None else timeout
        naks = 0
        for attempt in range(retries + 1):
            if attempt:
                self.stats.retries += 1
            self._write(telegram)
            deadline = time.monotonic() + timeout
            while True:
                ev = self._next_event(deadline)
                if ev is None:
                    break
                if isinstance(ev, sick.Handshake):
                    if not ev.ack:
                        # a NAK: the LMS sends nothing more, so retry unless the expected
                        # reply still turns up within 100 ms (>= 30 ms pause before a retry)
                        naks += 1
                        self.stats.naks += 1
                        deadline = min(deadline, time.monotonic() + 0.1)
                    continue
                if ev.command == expect:
                    return ev
                if ev.command == 0x92:
                    raise ProtocolError(
                        f"{self.port_name}: LMS refused command 0x{telegram[4]:02X} "
                        f"(0x92: not possible in this state)")
                if ev.command == 0x90:
                    self.power_on = ev.body
                # B0 frames of a stream being stopped, or stale replies: skip
        if naks:
            raise ProtocolError(f"{self.port_name}: LMS answered NAK to command "
                                f"0x{telegram[4]:02X} {naks} times (of {retries + 1} tries)")
        raise DeviceTimeout(f"{self.port_name}: no {what} (0x{expect:02X}) from the LMS within "
                            f"{timeout:.1f} s at {self.baudrate} baud")

    def _mode(self, mode: int, params: bytes = b"", *, what: str, timeout: float = 3.0) -> int:
        t = self.transact(sick.cmd_mode(mode, params, self.address), 0xA0, what=what,
                          timeout=max(timeout, self.timeout))
        if not t.body:
            raise ProtocolError(f"{self.port_name}: empty 0xA0 reply to {what}")
        return t.body[0]

    def probe(self, timeout: float = 0.4) -> bool:
        """Whether an LMS answers at the host's current rate (stop-stream, then type request).

        Only an ACK followed by a CRC-valid reply with the expected code counts (§1.11): a stray
        0x06 in garbage proves nothing.
        """
        self._flush_input()
        self.framer.reset()
        self._queue.clear()
        try:
            self.transact(sick.cmd_mode(sick.MODE_ON_REQUEST, b"", self.address), 0xA0,
                          timeout=timeout, retries=0, what="stop-output reply")
            t = self.transact(sick.cmd_type(self.address), 0xBA, timeout=timeout, retries=1,
                              what="type reply")
        except (DeviceTimeout, ProtocolError):
            return False
        self.type_string = t.body.decode("ascii", "replace")
        self.streaming = False
        return True

    def detect_baud(self, candidates: tuple[int, ...] = (9600, 38400, 19200, 500000), *,
                    probe_timeout: float = 0.4) -> int:
        """Find the LMS's current rate, trying the host's present rate first (§1.11).

        Returns the rate (the host port is left at it). Raises DeviceTimeout naming the port
        and the rates tried when none answers.
        """
        order = [self.baudrate] + [b for b in candidates if b != self.baudrate]
        for baud in order:
            self._set_baud(baud)
            if baud != order[0]:
                time.sleep(self.settle)
            if self.probe(probe_timeout):
                logger.info("%s: LMS answers at %d baud (%s)", self.port_name, baud,
                            self.type_string)
                return baud
        raise DeviceTimeout(f"{self.port_name}: no LMS2xx answered at any of "
                            f"{', '.join(map(str, order))} baud (expected ACK + 0xBA type reply)")

    def set_baud(self, baud: int) -> None:
        """Switch the LMS to ``baud`` (reply at the old rate), then the host; verify it answers."""
        if baud == self.baudrate:
            return
        if baud not in sick.BAUD_RATES:
            raise DeviceError(f"LMS2xx rates are {sorted(sick.BAUD_RATES)}, got {baud}")
        result = self._mode(sick.BAUD_RATES[baud], what=f"switch to {baud} baud")
        if result != 0:
            raise ProtocolError(f"{self.port_name}: LMS refused {baud} baud (result {result})")
        try:
            self.port.flush()
        except (serial.SerialException, OSError):
            pass
        self._set_baud(baud)
        time.sleep(self.settle)
        self.framer.reset()
        self._queue.clear()
        if not self.probe(max(0.5, self.timeout / 2)):
            raise DeviceTimeout(f"{self.port_name}: LMS did not answer at {baud} baud after "
                                f"the switch")

    def connect(self, *, baudrate: int = 38400,
                candidates: tuple[int, ...] = (9600, 38400, 19200, 500000)) -> str:
        """Find the LMS (any rate), switch to ``baudrate``, read its configuration.

        Returns the type string (0xBA reply).
        """
        if baudrate not in sick.BAUD_RATES:
            raise DeviceError(f"LMS2xx rates are {sorted(sick.BAUD_RATES)}, got {baudrate}")
        self.detect_baud(candidates)
        self.set_baud(baudrate)
        self.read_config()
        return self.type_string or ""

    def enter_installation_mode(self, password: str = sick.DEFAULT_PASSWORD) -> None:
        """Mode 0x00 with the password; raises ProtocolError on a refusal (bad password)."""
        result = self._mode(sick.MODE_INSTALLATION, password.encode("ascii"),
                            what="installation-mode reply")
        if result != 0:
            reason = {1: "wrong password", 2: "LMS fault"}.get(result, f"result {result}")
            raise ProtocolError(f"{self.port_name}: LMS refused installation mode ({reason})")

    def stop_continuous(self) -> None:
        """Mode 0x25 (values on request); B0 frames still in flight are skipped."""
        result = self._mode(sick.MODE_ON_REQUEST, what="stop-output reply")
        if result != 0:
            raise ProtocolError(f"{self.port_name}: LMS refused mode 25 (result {result})")
        self.streaming = False

    def start_continuous(self) -> None:
        """Mode 0x24: the LMS streams B0 telegrams (no ACKs) until :meth:`stop_continuous`."""
        result = self._mode(sick.MODE_CONTINUOUS, what="start-output reply")
        if result != 0:
            raise ProtocolError(f"{self.port_name}: LMS refused continuous mode (result {result})")
        self.streaming = True

    def set_variant(self, angle_deg: int, resolution_deg: float) -> tuple[int, int]:
        """Switch to 100/180 degrees at 0.25/0.5/1 degree (in mode 25). Returns the variant.

        Raises ProtocolError when the LMS refuses (e.g. 180 degrees at 0.25).
        """
        res = int(round(resolution_deg * 100))
        if self.streaming:
            self.stop_continuous()
        t = self.transact(sick.cmd_variant(angle_deg, res, self.address), 0xBB,
                          what="variant reply")
        body = t.body
        if len(body) < 5:
            raise ProtocolError(f"{self.port_name}: short 0xBB variant reply")
        got = (body[1] | (body[2] << 8), body[3] | (body[4] << 8))
        if body[0] != 1:
            raise ProtocolError(f"{self.port_name}: LMS refused variant {angle_deg} deg / "
                                f"{resolution_deg} deg (still {got[0]} / {got[1] / 100})")
        return got

    def read_config(self) -> sick.SickConfig:
        """0x74: the configuration block; remembers the measuring mode and index setting."""
        cfg = sick.parse_config(self.transact(sick.cmd_read_config(self.address), 0xF4,
                                              what="configuration reply"))
        self.measuring_mode = cfg.measuring_mode
        self.indices = cfg.indices
        return cfg

    def write_config(self, block: bytes, password: str = sick.DEFAULT_PASSWORD) -> sick.SickConfig:
        """Installation mode, 0x77 write, back to mode 25. Returns the confirmed block."""
        self.enter_installation_mode(password)
        t = self.transact(sick.cmd_write_config(block, self.address), 0xF7,
                          what="configuration-write reply", timeout=max(15.0, self.timeout))
        cfg = sick.parse_config(t)
        self.measuring_mode = cfg.measuring_mode
        self.indices = cfg.indices
        self.stop_continuous()
        return cfg

    def set_units(self, unit: str) -> None:
        """``"cm"`` (81.91 m full scale) or ``"mm"`` (8.191 m): read-modify-write of the config."""
        codes = {"cm": 0, "mm": 1}
        if unit not in codes:
            raise DeviceError(f"unit must be 'cm' or 'mm', got {unit!r}")
        cfg = self.read_config()
        if cfg.unit != codes[unit]:
            self.write_config(cfg.replace(unit=codes[unit]))

    def set_indices(self, enabled: bool) -> None:
        """Enable/disable the real-time scan/telegram index bytes (config availability 0x02)."""
        cfg = self.read_config()
        avail = (cfg.availability | 0x02) if enabled else (cfg.availability & ~0x02)
        if avail != cfg.availability:
            self.write_config(cfg.replace(availability=avail))

    def request_status(self) -> sick.SickDeviceStatus:
        """0x31: the B1 status block."""
        return sick.parse_device_status(self.transact(sick.cmd_status(self.address), 0xB1,
                                                      what="status reply"))

    def reset(self, *, boot_timeout: float = 60.0) -> bytes:
        """0x10 reset: wait for 0x91, then for the 0x90 power-on telegram at the power-up rate.

        Returns the power-on text. The host is switched to 9600 (the power-up rate of an LMS
        without a permanent rate) while waiting.
        """
        self.transact(sick.cmd_reset(self.address), 0x91, what="reset confirmation")
        self._set_baud(9600)
        self.framer.reset()
        self._queue.clear()
        self.streaming = False
        deadline = time.monotonic() + boot_timeout
        while True:
            ev = self._next_event(deadline)
            if ev is None:
                raise DeviceTimeout(f"{self.port_name}: no 0x90 power-on telegram within "
                                    f"{boot_timeout:.0f} s after reset")
            if isinstance(ev, sick.Telegram) and ev.command == 0x90:
                self.power_on = ev.body
                return ev.body

    # scans ------------------------------------------------------------------------------
    def _to_scan(self, t: sick.Telegram, host_time: float) -> Scan | None:
        try:
            m = sick.decode_measurement(t, measuring_mode=self.measuring_mode,
                                        indices=self.indices)
        except ProtocolError as exc:
            self._undecodable += 1
            self._sync_stats()
            logger.debug("%s: undecodable B0 telegram: %s", self.port_name, exc)
            return None
        if m.status.raw != self._last_status_byte:
            self._last_status_byte = m.status.raw
            if not m.status.ok:
                logger.warning("%s: LMS status 0x%02X (%s%s%s)", self.port_name, m.status.raw,
                               m.status.level, ", pollution" if m.status.pollution else "",
                               ", implausible values" if m.status.implausible else "")
        self.last_measurement = m
        device_time = None
        if m.scan_index is not None:  # real-time indices: a mirror-scan counter (u8)
            if self._last_index is not None:
                self._index_base += (m.scan_index - self._last_index) % 256
            self._last_index = m.scan_index
            device_time = self._index_base / sick.mirror_rate_hz(m.n_values)
        scan = Scan(ranges=m.ranges, angles=m.angles, timestamp=host_time,
                    max_range=m.max_range, min_range=0.0,
                    device_timestamp=device_time, index=self._scan_count)
        self._scan_count += 1
        self.stats.scans += 1
        return scan

    def request_scan(self) -> Scan:
        """0x30 01: one complete scan on request (mode 25)."""
        if self.streaming:
            raise DeviceError(f"{self.port_name}: stop continuous output before request_scan()")
        t = self.transact(sick.cmd_request_scan(self.address), 0xB0, what="measured values")
        scan = self._to_scan(t, time.monotonic())
        if scan is None:
            raise ProtocolError(f"{self.port_name}: undecodable measured-values telegram")
        return scan

    def read_scan(self, timeout: float | None = None) -> Scan:
        """The next streamed scan (continuous mode). Raises DeviceTimeout after ``timeout``."""
        timeout = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + timeout
        while True:
            ev = self._next_event(deadline)
            if ev is None:
                raise DeviceTimeout(
                    f"{self.port_name}: no B0 measured-values telegram within {timeout:.1f} s "
                    f"(expected continuous output at {self.baudrate} baud)")
            if isinstance(ev, sick.Telegram) and ev.command == 0xB0:
                scan = self._to_scan(ev, time.monotonic())
                if scan is not None:
                    return scan
            elif isinstance(ev, sick.Handshake) and not ev.ack:
                self.stats.naks += 1

    def scans(self, max_scans: int | None = None, *, timeout: float | None = None
              ) -> Iterator[Scan]:
        """Iterate over streamed scans (starts continuous output if needed)."""
        if not self.streaming:
            self.start_continuous()
        n = 0
        while max_scans is None or n < max_scans:
            yield self.read_scan(timeout)
            n += 1


# ===================================================================================== HOKUYO
_SCIP_RATES = (19200, 57600, 115200, 250000, 500000, 750000, 38400)


class HokuyoURG(_Reader):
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
        super().__init__(port, baudrate=baudrate, timeout=timeout)
        self.parser = scip.ReplyParser()
        self.params = scip.URG_04LX
        self.version: dict[str, str] = {}
        self.unwrap = scip.TimestampUnwrapper()
        self.clock_offset: float | None = None
        self.laser_on = False
        self._stream: scip.ScanRequest | None = None
        self._replies: deque[scip.ScipReply] = deque()
        self._scan_count = 0
        self._last_ts: int | None = None
        self._tag = 0

    def _sync_stats(self) -> None:
        self.stats.resyncs = self.parser.resyncs
        self.stats.crc_errors = self.parser.bad_replies
        self.stats.bad_frames = self.parser.bad_replies + self._undecodable

    def _next_reply(self, deadline: float) -> scip.ScipReply | None:
        while not self._replies:
            if time.monotonic() >= deadline:
                return None
            data = self._read_some()
            if data:
                self._replies.extend(self.parser.feed(data))
                self._sync_stats()
        return self._replies.popleft()

    def _drain(self, quiet: float = 0.2, limit: float = 2.0) -> None:
        """Read and discard until ``quiet`` seconds pass without data."""
        end = time.monotonic() + limit
        last = time.monotonic()
        while time.monotonic() < end and time.monotonic() - last < quiet:
            if self._read_some():
                last = time.monotonic()
        self.parser.reset()
        self._replies.clear()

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
            r = self._next_reply(deadline)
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
        self.parser.reset()
        self._replies.clear()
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

    def connect(self, *, baudrates: tuple[int, ...] | None = None, target_baud: int | None = None,
                probe_timeout: float = 0.5) -> scip.HokuyoParams:
        """Bring the sensor up (§2.11): stop any stream, ensure SCIP 2.0, read VV and PP.

        Parameters
        ----------
        baudrates : tuple of int, optional
            RS-232 only: rates to try after the current one. ``None`` tries only the current
            rate (right for USB and TCP, where the rate is meaningless, §2.13).
        target_baud : int, optional
            RS-232 only: switch to this rate with SS afterwards.

        Returns
        -------
        HokuyoParams
            Geometry from PP.
        """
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
        scan = Scan(ranges=ranges, angles=angles, timestamp=host_time,
                    max_range=p.dmax_mm / 1000.0, min_range=p.dmin_mm / 1000.0,
                    device_timestamp=device_time, index=self._scan_count)
        self._scan_count += 1
        self.stats.scans += 1
        return scan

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
            self._undecodable += 1
            self._sync_stats()
            raise ProtocolError(f"{self.port_name}: {exc}") from exc
        return self._to_scan(data, time.monotonic())

    def start_stream(self, start: int | None = None, end: int | None = None, cluster: int = 1,
                     interval: int = 0, count: int = 0, *, two_char: bool = False) -> None:
        """MD/MS: stream ``count`` scans (0 = until :meth:`stop_stream`), one per interval+1."""
        req = self._request("MS" if two_char else "MD", start, end, cluster, interval, count)
        self.command(req.command, req.line()[2:].decode())
        self._stream = req
        self._remaining = count
        self.parser.resync_prefixes = (req.echo_prefix(),)
        self.laser_on = True

    def stop_stream(self) -> None:
        """QT, consuming the partial scan in flight until the QT echo (§2.7 step 5)."""
        self._stream = None
        self.parser.resync_prefixes = ()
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
            r = self._next_reply(deadline)
            if r is None:
                raise DeviceTimeout(
                    f"{self.port_name}: no {req.command} scan within {timeout:.1f} s "
                    f"(expected '{prefix.decode()}..' replies with status 99)")
            if not r.valid:
                continue  # damaged: counted by the parser
            if not r.echo.startswith(prefix):
                self._undecodable += 1  # a damaged echo (nothing else is in flight)
                self._sync_stats()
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
                self._undecodable += 1
                self._sync_stats()
                logger.debug("%s: undecodable scan reply: %s", self.port_name, exc)
                continue
            if self._last_ts is not None and data.timestamp_ms == self._last_ts:
                self.stats.duplicates += 1
                continue
            self._last_ts = data.timestamp_ms
            scan = self._to_scan(data, time.monotonic())
            if req.count and data.request.remaining == 0:
                self._stream = None
                self.parser.resync_prefixes = ()
                self.laser_on = False
            return scan

    def scans(self, max_scans: int | None = None, *, timeout: float | None = None
              ) -> Iterator[Scan]:
        """Iterate over streamed scans (starts an unlimited MD stream if none runs)."""
        if self._stream is None:
            self.start_stream()
        n = 0
        while (max_scans is None or n < max_scans) and self._stream is not None:
            yield self.read_scan(timeout)
            n += 1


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


def open_reader(protocol: str, port: str | serial.SerialBase, **kwargs) -> SickLMS2xx | HokuyoURG:
    """A :class:`SickLMS2xx` (``"sick"``) or :class:`HokuyoURG` (``"hokuyo"``) on ``port``."""
    p = protocol.lower()
    if p == "sick":
        return SickLMS2xx(port, **kwargs)
    if p == "hokuyo":
        return HokuyoURG(port, **kwargs)
    raise DeviceError(f"unknown protocol {protocol!r}; choose 'sick' or 'hokuyo'")
