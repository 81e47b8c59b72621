"""A faithful Hokuyo URG-04LX emulator speaking SCIP 2.0 (PROTOCOLS.md §2.6-§2.9, §2.15).

A transport-free state machine like :class:`~mcsmatch.devices.sick.emulator.SickLMSEmulator`;
:mod:`~mcsmatch.devices.pty` serves it over a pseudo-terminal or TCP.
"""

from __future__ import annotations

import logging
import random
from collections import deque

import numpy as np

from ..emulation import Faults, Outgoing, ScanSource, SentScan, default_source
from . import wire as scip

logger = logging.getLogger(__name__)

__all__ = ["HokuyoURGEmulator", "make_emulator"]


_VV_LINES = (
    "VEND:Hokuyo Automatic Co.,Ltd.",
    "PROD:SOKUIKI Sensor URG-04LX-UG01(Simple-URG)",
    "FIRM:3.4.03(17/Dec./2012)",
    "PROT:SCIP 2.0",
    "SERI:H1510998",
)
_ERROR_CODES = (1, 2, 7, 8, 9, 18, 19)


def _info_line(text: str) -> bytes:
    t = text.encode("ascii")
    return t + b";" + bytes((scip.check_char(t),)) + b"\n"


class HokuyoURGEmulator:
    """A URG-04LX speaking SCIP 2.0 (optionally booting in SCIP 1.1), per PROTOCOLS.md §2.

    Parameters
    ----------
    source : ScanSource, optional
        Default :class:`SimulatedScans` with a 5.6 m laser.
    seed : int
    params : HokuyoParams
        Geometry (URG-04LX by default).
    baud : int
        RS-232 rate after power-up (19200).
    usb : bool
        Model a USB (CDC-ACM) unit: the host's baud setting is irrelevant, SS is accepted without
        effect, the line is not rate-limited.
    scip1 : bool
        Boot in SCIP 1.1 (early firmware): only ``SCIP2.0`` is understood until sent.
    timer_start_ms : int
        Sensor clock at boot (24-bit; set near 2**24 to test wrap-around).

    Notes
    -----
    Scan clock: one revolution per ``60 / rpm`` s; the timestamp of a scan is the 24-bit
    millisecond clock at its step 0. MD/MS acknowledge at once, then deliver one scan per
    ``interval + 1`` revolutions, counting down the remaining scans in the echo; when the line
    is too slow the newest complete revolution is sent. QT stops a stream after the reply in
    progress. Validation order for GD/MD: non-numeric fields (01/02/03/06/07), end beyond the
    last step (04), end before start (05), GD with the laser off (10). Unknown commands: 0E.
    """

    def __init__(self, source: ScanSource | None = None, *, seed: int = 0,
                 params: scip.HokuyoParams = scip.URG_04LX, baud: int = 19200, usb: bool = False,
                 scip1: bool = False, timer_start_ms: int = 0):
        self._source = source if source is not None else default_source(
            seed, params.dmax_mm / 1000.0, 1.0 / params.scan_period)
        self._seed = seed
        self.params = params
        self.power_up_baud = baud
        self.usb = usb
        self.serial_model = not usb
        self._scip1_boot = scip1
        self._timer_start = timer_start_ms
        self.sent: list[SentScan] = []
        self.commands: list[bytes] = []
        self._line = bytearray()
        self._out: deque[Outgoing] = deque()
        self._reset(0.0, full=True)

    def _reset(self, now: float, *, full: bool) -> None:
        self.laser_on = False
        self.tm_mode = False
        self._stream: scip.ScanRequest | None = None
        self._remaining = 0
        self._next_seq = 0
        if full:
            self.baud = self.power_up_baud
            self.scip_version = 1 if self._scip1_boot else 2
            self._boot = now
            self._timer_at_boot = self._timer_start
            self.motor_level = 0

    @property
    def source(self) -> ScanSource:
        return self._source

    def timer_ms(self, now: float) -> int:
        """The 24-bit sensor clock at host time ``now``."""
        return int(self._timer_at_boot + (now - self._boot) * 1000.0) % scip.TIMESTAMP_MODULUS

    def _seq(self, now: float) -> int:
        """Index of the last complete revolution at ``now``."""
        return int((now - self._boot) / self.params.scan_period) - 1

    # host input -----------------------------------------------------------------------
    def receive(self, data: bytes, now: float) -> None:
        for b in data:
            if b in (0x0A, 0x0D):
                if self._line:
                    line, self._line = bytes(self._line), bytearray()
                    self.commands.append(line)
                    self._handle(line, now)
                continue
            self._line.append(b)

    def _status(self, echo: bytes, status: str, *lines: bytes) -> None:
        body = echo + b"\n" + scip.encode_line(status.encode("ascii")) + b"".join(lines) + b"\n"
        self._out.append(Outgoing(body))

    def _handle(self, line: bytes, now: float) -> None:
        if self.scip_version == 1:
            if line == b"SCIP2.0":
                self.scip_version = 2
                self._out.append(Outgoing(line + b"\n0\n\n"))
            else:
                self._out.append(Outgoing(line + b"\nE\n\n"))  # SCIP 1.1: one-char status
            return
        cmd_part, sep, tag = line.partition(b";")
        if sep:
            if len(tag) > 16:
                self._status(line, "0G")
                return
            if not scip._STRING_RE.match(tag):
                self._status(line, "0H")
                return
        cmd, params = cmd_part[:2], cmd_part[2:]
        if self.tm_mode and cmd != b"TM":
            self._status(line, "0E")
            return
        handler = {
            b"VV": self._vv, b"PP": self._pp, b"II": self._ii, b"BM": self._bm, b"QT": self._qt,
            b"RS": self._rs, b"RT": self._rt, b"TM": self._tm, b"SS": self._ss, b"CR": self._cr,
            b"HS": self._hs, b"GD": self._gd, b"GS": self._gd, b"MD": self._md, b"MS": self._md,
        }.get(cmd)
        if line == b"SCIP2.0" or handler is None:
            self._status(line, "0E")
            return
        handler(line, params, now)

    def _vv(self, line: bytes, params: bytes, now: float) -> None:
        if params:
            self._status(line, "0C")
            return
        self._status(line, "00", *(_info_line(t) for t in _VV_LINES))

    def _pp(self, line: bytes, params: bytes, now: float) -> None:
        if params:
            self._status(line, "0C")
            return
        p = self.params
        self._status(line, "00", *(_info_line(t) for t in (
            f"MODL:{p.model}", f"DMIN:{p.dmin_mm}", f"DMAX:{p.dmax_mm}", f"ARES:{p.ares}",
            f"AMIN:{p.amin}", f"AMAX:{p.amax}", f"AFRT:{p.afrt}", f"SCAN:{p.scan_rpm}")))

    def _ii(self, line: bytes, params: bytes, now: float) -> None:
        if params:
            self._status(line, "0C")
            return
        mesm = "Measuring by Sensitive Mode" if self.laser_on else "IDLE"
        self._status(line, "00", *(_info_line(t) for t in (
            f"MODL:{self.params.model}", f"LASR:{'ON' if self.laser_on else 'OFF'}",
            f"SCSP:Initial({self.params.scan_rpm}[rpm])<-Default setting by user",
            f"MESM:{mesm}", f"SBPS:{self.baud}[bps]<-Default setting by user",
            f"TIME:{self.timer_ms(now):06X}", "STAT:Sensor works well.")))

    def _bm(self, line: bytes, params: bytes, now: float) -> None:
        if params:
            self._status(line, "0C")
            return
        self._status(line, "02" if self.laser_on else "00")
        self.laser_on = True

    def _qt(self, line: bytes, params: bytes, now: float) -> None:
        self._stream = None
        self.laser_on = False
        self._status(line, "00")

    def _rs(self, line: bytes, params: bytes, now: float) -> None:
        self._status(line, "00")
        baud = self.baud
        self._reset(now, full=True)
        self.baud = baud  # the reply goes out at the old rate, then the default applies
        if baud != self.power_up_baud:
            self._out[-1].then_baud = self.power_up_baud
        self.scip_version = 2  # RS does not drop a unit back to SCIP 1.1

    def _rt(self, line: bytes, params: bytes, now: float) -> None:
        self._reset(now, full=False)
        self._status(line, "00")

    def _tm(self, line: bytes, params: bytes, now: float) -> None:
        if params == b"0":
            if self.tm_mode:
                self._status(line, "02")
            else:
                self.tm_mode, self._stream, self.laser_on = True, None, False
                self._status(line, "00")
        elif params == b"1":
            if not self.tm_mode:
                self._status(line, "04")
            else:
                self._status(line, "00",
                             scip.encode_line(scip.encode_value(self.timer_ms(now), 4)))
        elif params == b"2":
            if not self.tm_mode:
                self._status(line, "03")
            else:
                self.tm_mode = False
                self._status(line, "00")
        else:
            self._status(line, "01")

    def _ss(self, line: bytes, params: bytes, now: float) -> None:
        if len(params) != 6 or not params.isdigit():
            self._status(line, "01")
            return
        rate = int(params)
        if rate not in scip.BAUD_RATES:
            self._status(line, "02")
        elif self.usb:
            self._status(line, "00")  # accepted, no effect on USB
        elif rate == self.baud:
            self._status(line, "03")
        else:
            self._status(line, "00")
            self._out[-1].then_baud = rate

    def _cr(self, line: bytes, params: bytes, now: float) -> None:
        if len(params) != 2 or not params.isdigit():
            self._status(line, "01")
            return
        level = int(params)
        if not (level <= 10 or level == 99):
            self._status(line, "02")
        elif level == self.motor_level:
            self._status(line, "03")
        else:
            self.motor_level = 0 if level == 99 else level
            self._status(line, "00")

    def _hs(self, line: bytes, params: bytes, now: float) -> None:
        if params not in (b"0", b"1"):
            self._status(line, "01")
        else:
            self._status(line, "00")

    def _scan_params(self, line: bytes, params: bytes, streaming: bool) -> str | None:
        """The error status for bad GD/MD parameters, or None."""
        need = 13 if streaming else 10
        if len(params) < need:
            return "0C"
        fields = [(params[0:4], "01"), (params[4:8], "02"), (params[8:10], "03")]
        if streaming:
            fields += [(params[10:11], "06"), (params[11:13], "07")]
        for text, code in fields:
            if not text.isdigit():
                return code
        if len(params) != need:
            return "0C"
        start, end = int(params[0:4]), int(params[4:8])
        if start > self.params.last_step:
            return "01"
        if end > self.params.last_step:
            return "04"
        if end < start:
            return "05"
        return None

    def _gd(self, line: bytes, params: bytes, now: float) -> None:
        err = self._scan_params(line, params, streaming=False)
        if err is None and not self.laser_on:
            err = "10"
        if err is not None:
            self._status(line, err)
            return
        req = scip.parse_scan_request(line.partition(b";")[0])
        seq = max(self._seq(now), 0)
        self._out.append(self._scan_reply(req, line, b"00", seq))

    def _md(self, line: bytes, params: bytes, now: float) -> None:
        err = self._scan_params(line, params, streaming=True)
        if err is not None:
            self._status(line, err)
            return
        req = scip.parse_scan_request(line)
        self._status(line, "00")
        self.laser_on = True
        self._stream = req
        self._remaining = req.count
        self._next_seq = self._seq(now) + 1  # the next revolution to complete

    def _scan_reply(self, req: scip.ScanRequest, echo: bytes, status: bytes, seq: int) -> Outgoing:
        p = self.params
        steps = np.arange(0, p.last_step + 1)
        angles = p.step_angle(steps)
        rendered, pose = self.source(seq, angles)
        rendered = np.asarray(rendered, dtype=np.float64)
        mm = np.where(np.isfinite(rendered), np.rint(rendered * 1000.0), 0.0)
        mm = np.where(np.isinf(rendered) | (mm > p.dmax_mm), 0, mm)  # no echo: code 0
        rng = random.Random(seq * 7919 + self._seed)
        nan_idx = np.flatnonzero(np.isnan(rendered))
        for i in nan_idx:
            mm[i] = rng.choice(_ERROR_CODES)
        mm = np.where((mm > 0) & (mm < p.dmin_mm) & ~np.isnan(rendered), 19, mm).astype(np.int64)
        if req.width == 2:
            mm = np.where(mm > 4095, 0, mm)  # 2-char values cannot express it: report no echo
        sel = mm[req.start : req.end + 1]
        c = max(req.cluster, 1)
        values = []
        for i in range(0, sel.size, c):
            chunk = sel[i : i + c]
            ok = chunk[chunk >= p.dmin_mm]
            values.append(int(ok.min()) if ok.size else int(chunk[0]))
        values_arr = np.asarray(values, dtype=np.int64)
        ts = int(self._timer_at_boot + (self._boot + seq * p.scan_period - self._boot) * 1000.0)
        ts %= scip.TIMESTAMP_MODULUS
        body = (echo + b"\n" + scip.encode_line(status)
                + scip.encode_line(scip.encode_value(ts, 4))
                + scip.split_data(scip.encode_values(values_arr, req.width)) + b"\n")
        rec = SentScan(seq=seq, rendered=rendered, raw=values_arr, true_pose=pose,
                       device_time_ms=ts)
        return Outgoing(body, scan=rec)

    # output ---------------------------------------------------------------------------
    def next_output(self, now: float) -> Outgoing | None:
        if self._out:
            return self._out.popleft()
        req = self._stream
        if req is None:
            return None
        latest = self._seq(now)
        if latest < self._next_seq:
            return None
        step = req.interval + 1
        if latest >= self._next_seq + 4 * step:
            # the line is too slow for the scan rate (e.g. 19200 baud): jump to the newest due
            # revolution; a short lag (host scheduling) is caught up without dropping scans
            self._next_seq += ((latest - self._next_seq) // step) * step
        seq = self._next_seq
        self._next_seq += step
        if req.count:
            self._remaining -= 1
            remaining = self._remaining
        else:
            remaining = 0
        out = self._scan_reply(req, req.line(remaining), b"99", seq)
        if req.count and remaining <= 0:
            self._stream = None
            self.laser_on = False
        return out

    def next_event_in(self, now: float) -> float:
        if self._out:
            return 0.0
        if self._stream is None:
            return 0.05
        due = self._boot + (self._next_seq + 1) * self.params.scan_period
        return max(0.0, due - now)

    def set_baud(self, baud: int) -> None:
        self.baud = baud


def make_emulator(*, seed: int = 0, faults: Faults | None = None, **kwargs) -> HokuyoURGEmulator:
    """The URG that ``mcsmatch emulate hokuyo`` serves (the protocol table's emulator factory).

    A USB unit (the host's bit rate does not matter) unless ``faults.baud`` is given: then an
    RS-232 unit powering up at that rate. ``kwargs`` go to :class:`HokuyoURGEmulator`.
    """
    if faults is not None and faults.baud is not None:
        kwargs.setdefault("baud", faults.baud)
        kwargs.setdefault("usb", False)
    kwargs.setdefault("usb", True)
    return HokuyoURGEmulator(seed=seed, **kwargs)
