"""A faithful SICK LMS2xx emulator (PROTOCOLS.md §1.3, §1.6, §1.9, §1.15).

A transport-free state machine: :meth:`SickLMSEmulator.receive` takes the bytes the host sent,
:meth:`SickLMSEmulator.next_output` returns the next unit the device puts on the line;
:mod:`~mcsmatch.devices.pty` serves it over a pseudo-terminal.
"""

from __future__ import annotations

import logging
from collections import deque

import numpy as np

from ...errors import DeviceError
from ..emulation import Faults, Outgoing, ScanSource, SentScan, default_source
from . import wire as sick

logger = logging.getLogger(__name__)

__all__ = ["SickLMSEmulator", "make_emulator"]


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
        self._source = source if source is not None else default_source(seed, 30.0, 75.0)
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


def make_emulator(*, seed: int = 0, faults: Faults | None = None, **kwargs) -> SickLMSEmulator:
    """The LMS that ``mcsmatch emulate sick`` serves (the protocol table's emulator factory).

    ``faults.baud`` is the rate it powers up at (an LMS with a stored permanent rate, §1.1);
    ``kwargs`` go to :class:`SickLMSEmulator`.
    """
    if faults is not None and faults.baud is not None:
        kwargs.setdefault("power_up_baud", faults.baud)
    return SickLMSEmulator(seed=seed, **kwargs)
