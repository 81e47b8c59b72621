"""Faithful device emulators: a SICK LMS2xx and a Hokuyo URG-04LX (SCIP 2.0), plus fault injection.

The emulators are transport-free state machines: :meth:`receive` takes the bytes the host sent,
:meth:`next_output` returns the next unit the device puts on the line when the line is free (a
reply, an ACK byte, or a streamed scan). :mod:`mcsmatch.devices.pty` serves them over a
pseudo-terminal (or TCP) so that a reader talks to a real tty through pyserial.

They answer as PROTOCOLS.md says (§1.3, §1.6, §1.9, §1.15 for the LMS; §2.6-§2.9, §2.15 for SCIP),
including refusals, NAKs and status codes, and render their scans from the package's simulator
(:mod:`mcsmatch.simulator`, walking a simulated run's poses) unless given another source, so a
recorded run is realistic. Every scan they send is recorded in :attr:`sent` with its ground truth
(true pose, rendered ranges, the raw values sent and whether the transport corrupted it).
"""

from __future__ import annotations

import logging
import random
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..errors import DeviceError
from ..geometry import Pose2D
from . import hokuyo as scip
from . import sick

logger = logging.getLogger(__name__)

__all__ = [
    "Faults",
    "Outgoing",
    "SentScan",
    "ScanSource",
    "SimulatedScans",
    "SickLMSEmulator",
    "HokuyoURGEmulator",
    "FaultInjector",
]

#: A scan source: ``source(k, angles) -> (ranges_m (n,), true_pose or None)`` for scan ``k``
#: with beam angles ``angles`` (radians, x forward). ``inf`` = no return, ``nan`` = dropout.
ScanSource = Callable[[int, NDArray[np.float64]], tuple[NDArray[np.float64], Pose2D | None]]


@dataclass(frozen=True, slots=True)
class Faults:
    """Faults the transport injects into what a device sends (and a wrong baud rate).

    Attributes
    ----------
    flip_rate : float
        Probability per unit (telegram / reply) that one random bit is flipped.
    drop_rate : float
        Probability per unit that one random byte is dropped.
    garbage_rate : float
        Probability per unit that 1-16 random bytes are inserted before it.
    split : bool
        Write every unit in random 1-7 byte pieces (reads then return fragments).
    stall_rate : float
        Probability per unit of a pause of ``stall_s`` seconds in the middle of it.
    stall_s : float
    disappear_after : int or None
        The device vanishes (port closed: unplugged) after sending this many scans, in the
        middle of the next one.
    baud : int or None
        The device's actual power-up rate, e.g. 38400 for an LMS with a stored permanent rate,
        when the host expects another: until the host finds it, both sides see garbage.
    protect_scans : int
        Leave the first this-many scans untouched (so start-up always succeeds).
    """

    flip_rate: float = 0.0
    drop_rate: float = 0.0
    garbage_rate: float = 0.0
    split: bool = False
    stall_rate: float = 0.0
    stall_s: float = 0.3
    disappear_after: int | None = None
    baud: int | None = None
    protect_scans: int = 0

    @classmethod
    def parse(cls, spec: str | dict | Faults | None) -> Faults:
        """From a ``Faults``, a dict, or a CLI string like ``"flip=0.1,split,disappear=50"``."""
        if spec is None:
            return cls()
        if isinstance(spec, Faults):
            return spec
        if isinstance(spec, dict):
            return cls(**spec)
        names = {"flip": "flip_rate", "drop": "drop_rate", "garbage": "garbage_rate",
                 "stall": "stall_rate", "disappear": "disappear_after", "split": "split",
                 "baud": "baud", "stall_s": "stall_s", "protect": "protect_scans"}
        kw: dict = {}
        for part in filter(None, (p.strip() for p in str(spec).split(","))):
            key, _, value = part.partition("=")
            if key not in names:
                raise DeviceError(f"unknown fault {key!r}; known: {', '.join(sorted(names))}")
            attr = names[key]
            if attr == "split":
                kw[attr] = value.lower() not in ("0", "false", "no") if value else True
            elif attr in ("disappear_after", "baud", "protect_scans"):
                kw[attr] = int(value)
            else:
                kw[attr] = float(value)
        return cls(**kw)

    @property
    def any(self) -> bool:
        return bool(self.flip_rate or self.drop_rate or self.garbage_rate or self.split
                    or self.stall_rate or self.disappear_after is not None)


@dataclass(slots=True)
class Outgoing:
    """One unit the device puts on the line.

    ``scan`` links a streamed/requested scan to its :class:`SentScan`; ``then_baud`` switches
    the device's rate once the unit is on the wire (baud change replies come at the old rate);
    ``then_power_up`` marks a reset: the device reboots afterwards.
    """

    data: bytes
    scan: SentScan | None = None
    then_baud: int | None = None
    not_before: float = 0.0


@dataclass(eq=False, slots=True)
class SentScan:
    """Ground truth of one scan the emulator sent.

    Attributes
    ----------
    seq : int
        The device's scan counter (mirror revolutions / sensor scans since boot).
    rendered : ndarray (n,)
        Ranges the simulator produced (metres, before quantisation).
    raw : ndarray (n,)
        Integer values put in the telegram (device units, codes included).
    true_pose : Pose2D or None
    device_time_ms : int or None
        Hokuyo 24-bit clock of step 0.
    intact : bool
        False when the transport corrupted the unit (flip, drop, cut by a disappearance).
    """

    seq: int
    rendered: NDArray[np.float64]
    raw: NDArray[np.int64]
    true_pose: Pose2D | None
    device_time_ms: int | None = None
    intact: bool = True


class SimulatedScans:
    """Scans rendered by :mod:`mcsmatch.simulator` along its corridor route (a :data:`ScanSource`).

    The device's scan ``k`` is taken at time ``t = k / scan_rate_hz`` with the robot at arc
    length ``speed * t`` along ``corridor_world(seed).route`` (the weaving path of
    :func:`~mcsmatch.simulator.simulate_run`, looping forever), people walking as at time ``t``,
    and the beam angles the device asks for. Poses come from
    :func:`~mcsmatch.simulator.route_poses` directly, so start-up costs milliseconds rather than
    rendering a whole run.

    Parameters
    ----------
    seed : int
        Seed of the world (its people) and of the range noise.
    scan_rate_hz : float
        The device's scan counter rate (75 Hz LMS mirror, 10 Hz URG-04LX).
    speed : float
        Robot speed, m/s (the simulator's default 0.4).
    max_range : float
        Metres; nothing hit within it reads ``inf`` (no return).
    range_sigma : float
        Range noise (metres, 1 sigma).
    error_rate : float
        Probability of an erroneous (NaN) reading, which the device sends as an error code.
    """

    def __init__(self, seed: int = 0, *, scan_rate_hz: float = 75.0, speed: float = 0.4,
                 max_range: float = 30.0, range_sigma: float = 0.01, error_rate: float = 0.002):
        from .. import simulator  # imported lazily: the protocol layers do not need it

        if not (scan_rate_hz > 0 and speed >= 0):
            raise DeviceError("scan_rate_hz must be > 0 and speed >= 0")
        self._sim = simulator
        self._world = simulator.corridor_world(seed=seed)
        self._rng = np.random.default_rng(seed)
        self._rate = scan_rate_hz
        self._speed = speed
        self._max_range = max_range
        self._sigma = range_sigma
        self._error_rate = error_rate
        self._lasers: dict[tuple[int, float], object] = {}

    def pose_at(self, t: float) -> Pose2D:
        """True pose ``T_world_robot`` at time ``t`` seconds."""
        return self._sim.route_poses(self._world, [self._speed * t])[0]

    def __call__(self, k: int, angles: NDArray[np.float64]) -> tuple[NDArray[np.float64], Pose2D]:
        t = k / self._rate
        pose = self.pose_at(t)
        n = int(angles.size)
        fov = float(angles[-1] - angles[0]) if n > 1 else 0.0
        key = (n, round(fov, 9))
        laser = self._lasers.get(key)
        if laser is None:
            laser = self._sim.LaserModel(fov=fov, resolution=fov / (n - 1),
                                         max_range=self._max_range, range_sigma=self._sigma,
                                         dropout=0.0, rate_hz=self._rate)
            self._lasers[key] = laser
        scan = self._sim.render_scan(self._world, pose, laser, time=t, rng=self._rng, index=k)
        r = np.asarray(scan.ranges, dtype=np.float64)
        if r.size != n or not np.allclose(scan.angles, angles, atol=1e-9):
            r = np.interp(angles, scan.angles, r)  # the model spaced its beams differently
        r = np.where(r >= self._max_range, np.inf, r)
        if self._error_rate:
            r = np.where(self._rng.random(n) < self._error_rate, np.nan, r)
        return r, pose


def _default_source(seed: int, max_range: float, rate_hz: float) -> ScanSource:
    return SimulatedScans(seed, scan_rate_hz=rate_hz, max_range=max_range)


# ======================================================================================= SICK
class SickLMSEmulator:
    """An LMS2xx that answers as PROTOCOLS.md §1 says.

    Parameters
    ----------
    source : ScanSource, optional
        Where scans come from; default :class:`SimulatedScans` (seed ``seed``, 30 m laser).
    seed : int
    address : int
        Device address (replies carry ``0x80 | address``).
    power_up_baud : int
        Rate after power-up / reset (9600 unless a permanent rate was stored).
    type_string : str
        The 0xBA type reply text.
    power_on_text : str
        Text of the 0x90 power-on telegram.
    unit_mm : bool
        Initial unit (config byte 6): mm (8.191 m full scale) or cm (81.91 m).
    variant : (int, int)
        Initial (angle degrees, resolution 1/100 degree).
    indices : bool
        Real-time indices (config availability flag 0x02) initially enabled.
    boot_delay : float
        Seconds from (re)boot to the power-on telegram.
    send_power_on : bool
        Send the 0x90 telegram at start (it is always sent after a 0x10 reset).

    Notes
    -----
    The mirror turns at 75 Hz; complete scans exist every ``1 / mirror_rate`` seconds (75, 37.5,
    18.75 Hz for 1, 0.5, 0.25 degree). In continuous mode, whenever the line is free the newest
    complete scan not yet sent goes out (older ones are silently dropped, as on the real device at
    low bit rates, §1.9). Unknown commands get ACK then a 0x92 reply; bad CRCs get a NAK.
    """

    serial_model = True

    def __init__(self, source: ScanSource | None = None, *, seed: int = 0, address: int = 0,
                 power_up_baud: int = 9600, type_string: str = "LMS200;30106",
                 power_on_text: str = "LMS200;301063;V02.06 ", unit_mm: bool = False,
                 variant: tuple[int, int] = (180, 50), indices: bool = False,
                 boot_delay: float = 0.0, send_power_on: bool = True,
                 password: str = sick.DEFAULT_PASSWORD):
        if power_up_baud not in sick.BAUD_RATES:
            raise DeviceError(f"LMS2xx rates are {sorted(sick.BAUD_RATES)}, got {power_up_baud}")
        if variant not in sick.VARIANTS:
            raise DeviceError(f"invalid LMS variant {variant}; valid: {sorted(sick.VARIANTS)}")
        self._source = source if source is not None else _default_source(seed, 30.0, 75.0)
        self._seed = seed
        self.address = address
        self.power_up_baud = power_up_baud
        self.type_string = type_string
        self.power_on_text = power_on_text
        self.password = password
        self.boot_delay = boot_delay
        self._framer = sick.TelegramFramer(replies=False)
        self._out: deque[Outgoing] = deque()
        self.sent: list[SentScan] = []
        self.commands: list[int] = []
        self._init_unit_mm = unit_mm
        self._init_variant = variant
        self._init_indices = indices
        self._reset_state(0.0)
        self._t0 = 0.0
        if send_power_on:
            self._out.append(Outgoing(self._power_on(), not_before=boot_delay))

    # state ----------------------------------------------------------------------------
    def _reset_state(self, now: float) -> None:
        self.baud = self.power_up_baud
        self.mode = sick.MODE_ON_REQUEST
        self.variant = self._init_variant
        self.installation = False
        cfg = bytearray(34)
        cfg[4] = 0x02 if self._init_indices else 0x00
        cfg[5] = 0x00  # measuring mode 00: 8 m / 80 m, fields A, B, dazzle
        cfg[6] = 1 if self._init_unit_mm else 0
        self.config = cfg
        self._t0 = now
        self._last_streamed = -1
        self._telegram_counter = 0

    @property
    def source(self) -> ScanSource:
        return self._source

    @property
    def n_values(self) -> int:
        return sick.VARIANTS[self.variant]

    @property
    def unit_m(self) -> float:
        return 0.001 if self.config[6] == 1 else 0.01

    @property
    def streaming(self) -> bool:
        return self.mode == sick.MODE_CONTINUOUS

    def _reply(self, payload: bytes, status: int = 0x10) -> bytes:
        return sick.build_telegram(payload + bytes((status,)), address=self.address, reply=True)

    def _power_on(self) -> bytes:
        return self._reply(b"\x90" + self.power_on_text.encode("ascii"))

    def _queue(self, *data: bytes, then_baud: int | None = None) -> None:
        for i, d in enumerate(data):
            self._out.append(Outgoing(d, then_baud=then_baud if i == len(data) - 1 else None))

    # scans ----------------------------------------------------------------------------
    def _scan_seq(self, now: float) -> int:
        return max(0, int((now - self._t0) * sick.mirror_rate_hz(self.n_values)))

    def _scan_telegram(self, seq: int) -> Outgoing:
        angles = sick.beam_angles(self.n_values)
        rendered, pose = self.source(seq, angles)
        rendered = np.asarray(rendered, dtype=np.float64)
        indices = None
        if self.config[4] & 0x02:
            indices = (seq & 0xFF, self._telegram_counter & 0xFF)
        self._telegram_counter += 1
        payload = sick.encode_measurement(rendered, unit_m=self.unit_m,
                                          measuring_mode=self.config[5], indices=indices,
                                          status=0x10)
        raw = np.frombuffer(payload, dtype="<u2", count=rendered.size, offset=3).astype(np.int64)
        rec = SentScan(seq=seq, rendered=rendered, raw=raw, true_pose=pose)
        frame = sick.build_telegram(payload, address=self.address, reply=True)
        return Outgoing(frame, scan=rec)

    # host input -----------------------------------------------------------------------
    def receive(self, data: bytes, now: float) -> None:
        """Process bytes from the host (any fragmentation)."""
        before = self._framer.crc_errors
        telegrams = self._framer.feed(data)
        for _ in range(self._framer.crc_errors - before):
            self._queue(bytes((sick.NAK,)))
        for t in telegrams:
            if not isinstance(t, sick.Telegram):
                continue
            if t.address not in (self.address, 0):
                continue
            self.commands.append(t.command)
            self._handle(t, now)

    def _handle(self, t: sick.Telegram, now: float) -> None:
        ack = bytes((sick.ACK,))
        cmd, data = t.command, t.data
        if cmd == 0x20 and data:
            mode = data[0]
            if mode == sick.MODE_INSTALLATION:
                if len(data) != 9:
                    self._queue(bytes((sick.NAK,)))
                    return
                ok = data[1:].decode("ascii", "replace") == self.password
                self.installation = ok
                self._queue(ack, self._reply(b"\xa0" + (b"\x00" if ok else b"\x01")))
            elif mode in (sick.MODE_CONTINUOUS, sick.MODE_ON_REQUEST) and len(data) == 1:
                self._queue(ack, self._reply(b"\xa0\x00"))
                if mode == sick.MODE_CONTINUOUS and not self.streaming:
                    self._last_streamed = self._scan_seq(now) - 1
                self.mode = mode
                self.installation = False
            elif mode in sick.BAUD_RATES.values() and len(data) == 1:
                new = next(b for b, m in sick.BAUD_RATES.items() if m == mode)
                self._queue(ack, self._reply(b"\xa0\x00"), then_baud=new)
            else:
                self._queue(ack, self._reply(b"\x92" + bytes((cmd,))))
        elif cmd == 0x30 and data == b"\x01":
            self._queue(ack)
            self._out.append(self._scan_telegram(self._scan_seq(now)))
        elif cmd == 0x31 and not data:
            self._queue(ack, self._reply(b"\xb1" + self._status_block()))
        elif cmd == 0x32 and not data:
            self._queue(ack, self._reply(b"\xb2"))
        elif cmd == 0x3A and not data:
            self._queue(ack, self._reply(b"\xba" + self.type_string.encode("ascii")))
        elif cmd == 0x3B and len(data) == 4 and not self.streaming:
            angle = data[0] | (data[1] << 8)
            res = data[2] | (data[3] << 8)
            ok = (angle, res) in sick.VARIANTS
            if ok:
                self.variant = (angle, res)
                self._t0 = now  # the interleave restarts
            a, r = self.variant
            body = bytes((0xBB, 1 if ok else 0)) + a.to_bytes(2, "little") + r.to_bytes(2, "little")
            self._queue(ack, self._reply(body))
        elif cmd == 0x74 and not data:
            self._queue(ack, self._reply(b"\xf4" + bytes(self.config)))
        elif cmd == 0x77 and len(data) in (32, 34) and self.installation:
            cfg = bytearray(self.config)
            cfg[: len(data)] = data
            if cfg[6] not in (0, 1) or cfg[5] not in (0, 1, 2, 3, 4, 5, 6, 0x0F):
                self._queue(ack, self._reply(b"\xf7\x00" + bytes(self.config)))
                return
            self.config = cfg
            self._queue(ack, self._reply(b"\xf7\x01" + bytes(cfg)))
        elif cmd == 0x10 and not data:
            self._queue(ack, self._reply(b"\x91"), then_baud=self.power_up_baud)
            baud = self.baud
            self._reset_state(now)
            self.baud = baud  # the 0x91 reply still goes out at the old rate
            self._out.append(Outgoing(self._power_on(), not_before=now + self.boot_delay))
        else:
            self._queue(ack, self._reply(b"\x92" + bytes((cmd,))))

    def _status_block(self) -> bytes:
        p = bytearray(153)  # index 0 is the B1 byte, dropped below
        p[1:8] = b"V02.10 "
        p[8] = self.mode
        p[9] = 0
        p[18] = 0
        p[102] = self.config[5]
        p[107:109] = self.variant[0].to_bytes(2, "little")
        p[109:111] = self.variant[1].to_bytes(2, "little")
        p[116:118] = sick.baud_code(self.baud).to_bytes(2, "little")
        p[119] = 0
        p[120] = self.address
        p[122] = self.config[6]
        p[124:131] = b"B02.00 "
        return bytes(p[1:])

    # output ---------------------------------------------------------------------------
    def next_output(self, now: float) -> Outgoing | None:
        """The next unit to send now that the line is free (None: nothing to send yet)."""
        if self._out:
            if self._out[0].not_before > now:
                return None
            return self._out.popleft()
        if self.streaming:
            seq = self._scan_seq(now)
            if seq > self._last_streamed:
                self._last_streamed = seq
                return self._scan_telegram(seq)
        return None

    def next_event_in(self, now: float) -> float:
        """Seconds until :meth:`next_output` may return something new."""
        if self._out:
            return max(0.0, self._out[0].not_before - now)
        if self.streaming:
            rate = sick.mirror_rate_hz(self.n_values)
            return max(0.0, (self._scan_seq(now) + 1) / rate - (now - self._t0))
        return 0.05

    def set_baud(self, baud: int) -> None:
        self.baud = baud


# ===================================================================================== HOKUYO
_VV_LINES = (
    "VEND:Hokuyo Automatic Co.,Ltd.",
    "PROD:SOKUIKI Sensor URG-04LX-UG01(Simple-URG)",
    "FIRM:3.4.03(17/Dec./2012)",
    "PROT:SCIP 2.0",
    "SERI:H1510998",
)
_SCIP_BAUDS = (19200, 38400, 57600, 115200, 250000, 500000, 750000)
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
        self._source = source if source is not None else _default_source(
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
        if rate not in _SCIP_BAUDS:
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


# ================================================================================ faults
@dataclass(slots=True)
class FaultInjector:
    """Applies :class:`Faults` to outgoing units; returns write steps and marks corruption.

    ``plan(unit) -> list of bytes | float`` (bytes to write, or a stall in seconds). A unit whose
    bytes were altered gets ``unit.scan.intact = False``; units before ``protect_scans`` scans
    and replies that are not scans are never altered except by ``split``.
    """

    faults: Faults
    rng: random.Random = field(default_factory=lambda: random.Random(0))
    scans_sent: int = 0
    corrupted: int = 0
    cut: bool = False

    def plan(self, unit: Outgoing) -> list[bytes | float]:
        f = self.faults
        data = bytearray(unit.data)
        steps: list[bytes | float] = []
        is_scan = unit.scan is not None
        active = is_scan and self.scans_sent >= f.protect_scans
        if is_scan and f.disappear_after is not None and self.scans_sent >= f.disappear_after:
            # unplugged in the middle of a telegram: a prefix goes out, then the device is gone
            unit.scan.intact = False
            self.corrupted += 1
            self.cut = True
            return [bytes(data[: self.rng.randrange(1, max(2, len(data)))])]
        if is_scan:
            self.scans_sent += 1
        altered = False
        if active and f.garbage_rate and self.rng.random() < f.garbage_rate:
            steps.append(bytes(self.rng.randrange(256) for _ in range(self.rng.randint(1, 16))))
        if active and f.flip_rate and self.rng.random() < f.flip_rate:
            i = self.rng.randrange(len(data))
            data[i] ^= 1 << self.rng.randrange(8)
            altered = True
        if active and f.drop_rate and self.rng.random() < f.drop_rate and len(data) > 1:
            del data[self.rng.randrange(len(data))]
            altered = True
        if altered:
            self.corrupted += 1
            unit.scan.intact = False
        stall_at = -1
        if active and f.stall_rate and self.rng.random() < f.stall_rate:
            stall_at = self.rng.randrange(1, max(2, len(data)))
        if f.split:
            pos = 0
            while pos < len(data):
                k = self.rng.randint(1, 7)
                if pos < stall_at <= pos + k:
                    steps.append(bytes(data[pos:stall_at]))
                    steps.append(f.stall_s)
                    k = stall_at - pos
                    pos = stall_at
                    continue
                steps.append(bytes(data[pos : pos + k]))
                pos += k
        elif stall_at > 0:
            steps += [bytes(data[:stall_at]), f.stall_s, bytes(data[stall_at:])]
        else:
            steps.append(bytes(data))
        return steps

    @property
    def vanish_now(self) -> bool:
        """True once ``disappear_after`` scans were sent and the next one was cut short."""
        return self.cut

