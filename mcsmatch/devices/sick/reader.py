"""The SICK LMS2xx reader: a :class:`~mcsmatch.devices.base.LaserReader` on a pyserial port.

Moves bytes and keeps time; the framing and decoding are the pure functions of
:mod:`~mcsmatch.devices.sick.wire` (PROTOCOLS.md Part 1).
"""

from __future__ import annotations

import logging
import time

import serial

from ...errors import DeviceError, DeviceTimeout, ProtocolError
from ...scan import Scan
from ..base import SerialReader
from . import wire as sick

logger = logging.getLogger(__name__)

__all__ = ["SickLMS2xx"]


class SickLMS2xx(SerialReader):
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
        super().__init__(port, baudrate=baudrate, timeout=timeout,
                         framer=sick.TelegramFramer(replies=True, address=address))
        self.address = address
        self.settle = settle
        self.measuring_mode = 0
        self.indices = False
        self.streaming = False
        self.type_string: str | None = None
        self.power_on: bytes | None = None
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
                ev = self._next_frame(deadline)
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
        self._reset_framing()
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
        self._reset_framing()
        if not self.probe(max(0.5, self.timeout / 2)):
            raise DeviceTimeout(f"{self.port_name}: LMS did not answer at {baud} baud after "
                                f"the switch")

    def connect(self, *, baudrate: int | None = 38400,
                candidates: tuple[int, ...] = (9600, 38400, 19200, 500000),
                variant: tuple[int, float] | str | None = None,
                units: str | None = None) -> str:
        """Find the LMS (any rate), switch to ``baudrate``, read its configuration.

        Parameters
        ----------
        baudrate : int or None
            Rate to switch to (None: 38400, the fastest RS-232 rate; 500000 needs RS-422).
        candidates : tuple of int
            Rates to look for the LMS at, after the host's present one (§1.11).
        variant : (angle deg, resolution deg) or "auto" or None
            Scan variant to set. ``"auto"`` asks for the paper's 180 degrees at 0.5 degree and
            keeps the device's own variant, with a warning, if it refuses (LMS-FAST S14 units
            have no 0x3B); an explicit variant that is refused raises ProtocolError; None
            (default) leaves the device's.
        units : {"cm", "mm"}, optional
            Distance unit to set (a configuration write); None leaves the device's.

        Returns
        -------
        str
            The type string (0xBA reply), also :attr:`device_info`.
        """
        baudrate = 38400 if baudrate is None else baudrate
        if baudrate not in sick.BAUD_RATES:
            raise DeviceError(f"LMS2xx rates are {sorted(sick.BAUD_RATES)}, got {baudrate}")
        if not (variant is None or variant == "auto"
                or (isinstance(variant, tuple) and len(variant) == 2)):
            raise DeviceError(f"variant must be (angle, resolution), 'auto' or None, got "
                              f"{variant!r}")
        self.detect_baud(candidates)
        self.set_baud(baudrate)
        self.read_config()
        if units is not None:
            self.set_units(units)
        if variant == "auto":
            try:
                self.set_variant(180, 0.5)
            except ProtocolError as exc:
                logger.warning("keeping the LMS's own scan variant: %s", exc)
        elif variant is not None:
            self.set_variant(int(variant[0]), float(variant[1]))
        return self.type_string or ""

    @property
    def device_info(self) -> str:
        """The type string the LMS reported (0xBA reply), empty before :meth:`connect`."""
        return self.type_string or ""

    def start(self) -> None:
        """:class:`~mcsmatch.devices.base.LaserReader` ``start``: :meth:`start_continuous`."""
        self.start_continuous()

    def stop(self) -> None:
        """:class:`~mcsmatch.devices.base.LaserReader` ``stop``: :meth:`stop_continuous` if
        streaming (idempotent)."""
        if self.streaming:
            self.stop_continuous()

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
        self._reset_framing()
        self.streaming = False
        deadline = time.monotonic() + boot_timeout
        while True:
            ev = self._next_frame(deadline)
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
            self._count_undecodable()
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
        return self._new_scan(ranges=m.ranges, angles=m.angles, timestamp=host_time,
                              max_range=m.max_range, min_range=0.0,
                              device_timestamp=device_time)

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
            ev = self._next_frame(deadline)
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
