"""SICK LMS2xx binary telegram protocol: CRC, framing, commands and measured-value decoding.

Pure functions and classes over ``bytes``; nothing here touches a port. The byte layouts follow
``PROTOCOLS.md`` Part 1 (§1.2 framing, §1.3 handshake, §1.4 CRC, §1.6 commands, §1.7 the 0xB0
measured-values reply, §1.8 status byte, §1.11 resynchronisation, §1.12 status/configuration
blocks). The scans feed the paper's pipeline (Bailey et al. §3 extracts features from them); the
paper's own data came from an LMS at 19200 baud, 180 degrees, 0.5 degree, in cm.

Conventions: ranges in metres, angles in radians in the sensor frame (x forward, y left); the LMS
frame (0 degrees right, 90 ahead) is rotated by -90 degrees on decoding (§1.7 "Angles").
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ...errors import ProtocolError

logger = logging.getLogger(__name__)

__all__ = [
    "STX",
    "ACK",
    "NAK",
    "BAUD_RATES",
    "MAX_FRAME_LEN",
    "DEFAULT_PASSWORD",
    "VARIANTS",
    "crc16",
    "build_telegram",
    "request",
    "Telegram",
    "Handshake",
    "TelegramFramer",
    "SickStatus",
    "decode_status",
    "SickMeasurement",
    "decode_measurement",
    "encode_measurement",
    "variant_from_count",
    "beam_angles",
    "baud_code",
    "baud_from_code",
    "cmd_request_scan",
    "cmd_mode",
    "cmd_install_mode",
    "cmd_set_baud",
    "cmd_variant",
    "cmd_status",
    "cmd_type",
    "cmd_reset",
    "cmd_errors",
    "cmd_read_config",
    "cmd_write_config",
    "MODE_INSTALLATION",
    "MODE_CONTINUOUS",
    "MODE_ON_REQUEST",
    "SickConfig",
    "parse_config",
    "SickDeviceStatus",
    "parse_device_status",
]

STX = 0x02
ACK = 0x06
NAK = 0x15
#: Bit rates of the LMS2xx serial interface (bit/s), with the 0x20 mode byte selecting each (§1.6).
BAUD_RATES: dict[int, int] = {38400: 0x40, 19200: 0x41, 9600: 0x42, 500000: 0x48}
#: Largest total frame accepted: a 401-point B0 with index bytes is 814 bytes (§1.2).
MAX_FRAME_LEN = 816
DEFAULT_PASSWORD = "SICK_LMS"
MODE_INSTALLATION = 0x00
MODE_CONTINUOUS = 0x24
MODE_ON_REQUEST = 0x25
#: Valid (scan angle degrees, resolution in 1/100 degree) -> number of values (§1.6 notes).
VARIANTS: dict[tuple[int, int], int] = {
    (180, 100): 181,
    (180, 50): 361,
    (100, 100): 101,
    (100, 50): 201,
    (100, 25): 401,
}
_COUNT_TO_VARIANT = {n: v for v, n in VARIANTS.items()}


# ------------------------------------------------------------------------------------------ CRC
def crc16(data: bytes | bytearray | memoryview) -> int:
    """The SICK LMS CRC16 (generator 0x8005, one shift per byte mixing the previous byte).

    Parameters
    ----------
    data : bytes
        The covered bytes: STX through the last data/status byte.

    Returns
    -------
    int
        The 16-bit register; it is transmitted low byte first.

    Notes
    -----
    Implements PROTOCOLS.md §1.4 exactly. This is neither CRC-16/ARC nor BUYPASS. O(len(data)).

    Examples
    --------
    >>> hex(crc16(b"123456789"))
    '0xa656'
    """
    crc = 0
    prev = 0
    for b in data:
        if crc & 0x8000:
            crc = ((crc << 1) & 0xFFFF) ^ 0x8005
        else:
            crc = (crc << 1) & 0xFFFF
        crc ^= (prev << 8) | b
        prev = b
    return crc


def build_telegram(payload: bytes, *, address: int = 0, reply: bool = False) -> bytes:
    """Frame ``payload`` (command byte onward) as an LMS telegram: STX ADR LEN payload CRC.

    ``reply=True`` builds a telegram as the LMS sends it (address ORed with 0x80); the payload of
    a reply must already end with its status byte (§1.2).

    Examples
    --------
    >>> build_telegram(b"\\x20\\x24").hex(" ")
    '02 00 02 00 20 24 34 08'
    """
    if not payload:
        raise ProtocolError("SICK telegram payload must contain at least the command byte")
    if not 0 <= address <= 0x7F:
        raise ProtocolError(f"SICK address must be 0..127, got {address}")
    if len(payload) + 6 > MAX_FRAME_LEN:
        raise ProtocolError(f"SICK telegram too long ({len(payload) + 6} > {MAX_FRAME_LEN} bytes)")
    adr = address | 0x80 if reply else address
    head = bytes((STX, adr, len(payload) & 0xFF, len(payload) >> 8)) + bytes(payload)
    crc = crc16(head)
    return head + bytes((crc & 0xFF, crc >> 8))


def request(payload: bytes, address: int = 0) -> bytes:
    """A host-to-LMS telegram carrying ``payload`` (shorthand for :func:`build_telegram`)."""
    return build_telegram(payload, address=address, reply=False)


# ------------------------------------------------------------------------------- framing
@dataclass(frozen=True, slots=True)
class Telegram:
    """One CRC-valid telegram.

    Attributes
    ----------
    address : int
        Device address (0..127), without the 0x80 reply bit.
    reply : bool
        True when sent by the LMS (address byte had bit 7 set).
    command : int
        Command (host) or reply code (LMS).
    data : bytes
        Bytes after the command byte; for replies the last one is the status byte.
    raw : bytes
        The whole frame as it was on the wire.
    """

    address: int
    reply: bool
    command: int
    data: bytes
    raw: bytes

    @property
    def status(self) -> int | None:
        """The status byte of an LMS reply (None for host telegrams)."""
        return self.data[-1] if self.reply and self.data else None

    @property
    def body(self) -> bytes:
        """The data bytes without the status byte (for replies)."""
        return self.data[:-1] if self.reply else self.data


@dataclass(frozen=True, slots=True)
class Handshake:
    """A standalone, unframed ACK (0x06) or NAK (0x15) byte seen between telegrams (§1.3)."""

    ack: bool


@dataclass(slots=True)
class TelegramFramer:
    """Incremental SICK telegram parser with its own buffer and resynchronisation (§1.11).

    Feed it whatever the transport returned; it returns the complete CRC-valid telegrams and the
    standalone handshake bytes, in order, and keeps partial frames for the next call.

    Parameters
    ----------
    replies : bool
        True (default) parses the LMS-to-host direction (address byte ``0x80 | address``);
        False parses host-to-LMS telegrams (what an emulator receives).
    address : int or None
        Accept only this device address; None accepts any.
    max_frame : int
        Larger claimed frames are rejected at once as garbage.

    Attributes
    ----------
    crc_errors : int
        Complete candidate frames whose CRC did not match.
    bad_lengths : int
        Candidates rejected on their length field (LEN < 1 or frame > ``max_frame``).
    skipped_bytes : int
        Bytes discarded while hunting for a frame (handshake bytes are not counted).
    resyncs : int
        Times a run of discarded bytes ended at a valid frame or a new candidate (one per
        loss of synchronisation).
    frames : int
        Valid telegrams returned.

    Notes
    -----
    Handshake bytes are reported only while the framer is in sync (after a valid frame, at the
    start, or after :meth:`reset`); a 0x06 or 0x15 met while skipping garbage (a partial frame
    seen on opening a port mid-stream, a corrupted frame) is garbage, never an ACK or NAK.

    Algorithm: find ``02 ADR``; read LEN; wait for ``LEN + 6`` bytes; check the CRC. On a bad CRC
    advance **one byte** past that STX and search again, so a corrupted header that claims a long
    length cannot swallow the good frame that follows (§1.11 step 4). A frame is never dropped
    for arriving slowly: the caller decides about stalls (:meth:`discard_partial`). Each byte is
    examined O(1) times except after CRC failures, where a bad frame costs O(frame) again; the
    CRC makes a false frame in random data a 1 in 65536 event per ``02 ADR`` candidate.

    Examples
    --------
    >>> f = TelegramFramer()
    >>> out = f.feed(bytes.fromhex("06 02 80 03 00 A0 00 10 16 0A"))
    >>> out[0], hex(out[1].command), out[1].status
    (Handshake(ack=True), '0xa0', 16)
    """

    replies: bool = True
    address: int | None = None
    max_frame: int = MAX_FRAME_LEN
    crc_errors: int = 0
    bad_lengths: int = 0
    skipped_bytes: int = 0
    resyncs: int = 0
    frames: int = 0
    _buf: bytearray = field(default_factory=bytearray, repr=False)
    _skipping: bool = field(default=False, repr=False)

    def _addr_ok(self, adr: int) -> bool:
        if self.replies:
            if not adr & 0x80:
                return False
            adr &= 0x7F
        elif adr & 0x80:
            return False
        return self.address is None or adr == self.address

    def _skip(self, n: int) -> None:
        self.skipped_bytes += n
        self._skipping = True

    def feed(self, data: bytes | bytearray | memoryview) -> list[Telegram | Handshake]:
        """Add received bytes; return the telegrams and handshake bytes completed by them."""
        buf = self._buf
        buf += data
        out: list[Telegram | Handshake] = []
        pos = 0
        n = len(buf)
        while pos < n:
            b = buf[pos]
            if b != STX:
                if (b == ACK or b == NAK) and not self._skipping:
                    out.append(Handshake(b == ACK))
                else:  # inside garbage a 06/15 byte is just garbage
                    self._skip(1)
                pos += 1
                continue
            if n - pos < 4:
                break  # need the address and length bytes
            if not self._addr_ok(buf[pos + 1]):
                self._skip(1)
                pos += 1
                continue
            length = buf[pos + 2] | (buf[pos + 3] << 8)
            total = length + 6
            if length < 1 or total > self.max_frame:
                self.bad_lengths += 1
                self._skip(1)
                pos += 1
                continue
            if n - pos < total:
                break  # incomplete: wait for more bytes
            frame = bytes(buf[pos : pos + total])
            crc = frame[-2] | (frame[-1] << 8)
            if crc16(memoryview(frame)[:-2]) != crc:
                self.crc_errors += 1
                self._skip(1)
                pos += 1
                continue
            if self._skipping:
                self.resyncs += 1
                self._skipping = False
            adr = frame[1]
            out.append(
                Telegram(
                    address=adr & 0x7F,
                    reply=bool(adr & 0x80),
                    command=frame[4],
                    data=frame[5:-2],
                    raw=frame,
                )
            )
            self.frames += 1
            pos += total
        del buf[:pos]
        return out

    @property
    def pending(self) -> int:
        """Bytes held back waiting for the rest of a frame."""
        return len(self._buf)

    def discard_partial(self) -> list[Telegram | Handshake]:
        """Give up on the frame being assembled (e.g. after a timeout): skip its STX, re-parse.

        Returns whatever the remaining bytes complete (usually nothing).
        """
        if not self._buf:
            return []
        rest = bytes(self._buf[1:])
        self._buf.clear()
        self._skip(1)
        return self.feed(rest)

    def reset(self) -> None:
        """Drop the buffer (e.g. after changing the bit rate); counters are kept."""
        self._buf.clear()
        self._skipping = False


# ---------------------------------------------------------------------------- status byte
_STATUS_LEVELS = ("ok", "info", "warning", "error", "fatal")


@dataclass(frozen=True, slots=True)
class SickStatus:
    """The status byte that ends every LMS reply (§1.8).

    Attributes
    ----------
    raw : int
        The byte.
    code : int
        Bits 0-2: 0 ok, 1 info, 2 warning, 3 error, 4 fatal (5-7 reserved).
    device_class : int
        Bits 3-4 (healthy LMS2xx units report 0b10, so a normal status byte is 0x10).
    restart, implausible, pollution : bool
        Bits 5, 6 and 7.
    """

    raw: int
    code: int
    device_class: int
    restart: bool
    implausible: bool
    pollution: bool

    @property
    def level(self) -> str:
        """``'ok'``, ``'info'``, ``'warning'``, ``'error'``, ``'fatal'`` or ``'reserved'``."""
        return _STATUS_LEVELS[self.code] if self.code < len(_STATUS_LEVELS) else "reserved"

    @property
    def ok(self) -> bool:
        """True when the code is ok or info and no fault bit is set."""
        return self.code <= 1 and not (self.implausible or self.pollution)


def decode_status(byte: int) -> SickStatus:
    """Decode an LMS status byte (§1.8).

    Examples
    --------
    >>> s = decode_status(0x10)
    >>> s.level, s.device_class, s.ok
    ('ok', 2, True)
    """
    if not 0 <= byte <= 0xFF:
        raise ProtocolError(f"status byte out of range: {byte}")
    return SickStatus(
        raw=byte,
        code=byte & 0x07,
        device_class=(byte >> 3) & 0x03,
        restart=bool(byte & 0x20),
        implausible=bool(byte & 0x40),
        pollution=bool(byte & 0x80),
    )


# ---------------------------------------------------------------------------- B0 decoding
#: Measuring mode (config byte 5) -> number of distance bits in a value word (§1.7).
_DISTANCE_BITS = {0x00: 13, 0x01: 13, 0x02: 13, 0x03: 14, 0x04: 14, 0x05: 15, 0x06: 15, 0x0F: 16}


def variant_from_count(n: int) -> tuple[int, int] | None:
    """The (angle degrees, resolution 1/100 degree) variant that yields ``n`` values, if any."""
    return _COUNT_TO_VARIANT.get(n)


def beam_angles(n: int, *, partial_index: int = 0) -> NDArray[np.float64]:
    """Beam angles ``(n,)`` in radians, x forward, for an ``n``-value LMS scan (§1.7 "Angles").

    Value i lies at ``start + i * res`` in the LMS frame with ``start = (180 - width) / 2``;
    subtracting 90 degrees gives the x-forward frame. Counts that match no variant are spread
    evenly over 180 degrees. ``partial_index`` shifts by multiples of 0.25 degree (partial scans).
    """
    variant = variant_from_count(n)
    if variant is None:
        width, res = 180.0, (180.0 / (n - 1) if n > 1 else 1.0)
    else:
        width, res = float(variant[0]), variant[1] / 100.0
    start = (180.0 - width) / 2.0 - 90.0 + 0.25 * partial_index
    return np.deg2rad(start + res * np.arange(n, dtype=np.float64))


@dataclass(frozen=True, eq=False, slots=True)
class SickMeasurement:
    """One decoded 0xB0 measured-values telegram (§1.7).

    Attributes
    ----------
    raw_values : ndarray of uint16, shape (n,)
        Value words as sent.
    ranges : ndarray of float64, shape (n,)
        Metres. ``nan`` for error codes (no stop, dazzle, overflow, low SNR, channel error,
        reserved), ``+inf`` for "measured value > maximum".
    flags : ndarray of uint8, shape (n,)
        The bits above the distance bits (field A/B/C, dazzle or reflectivity, by measuring mode).
    angles : ndarray of float64, shape (n,)
        Beam angles, radians, x forward.
    unit_m : float
        Metres per distance count: 0.01 (cm) or 0.001 (mm) from count-word bits 14-15.
    max_range : float
        Largest expressible distance in metres (first special code times ``unit_m``).
    partial : bool
        Count-word bit 13 (partial scan).
    partial_index : int
        Count-word bits 11-12.
    scan_index, telegram_index : int or None
        The real-time index bytes when enabled (config availability flag 0x02).
    status : SickStatus
        The reply's status byte.
    """

    raw_values: NDArray[np.uint16]
    ranges: NDArray[np.float64]
    flags: NDArray[np.uint8]
    angles: NDArray[np.float64]
    unit_m: float
    max_range: float
    partial: bool
    partial_index: int
    scan_index: int | None
    telegram_index: int | None
    status: SickStatus

    @property
    def n_values(self) -> int:
        return int(self.raw_values.size)


def decode_measurement(
    telegram: Telegram | bytes, *, measuring_mode: int = 0, indices: bool = False
) -> SickMeasurement:
    """Decode a 0xB0 reply into ranges (metres), flags and angles.

    Parameters
    ----------
    telegram : Telegram or bytes
        A framed reply, or its payload from the 0xB0 byte through the status byte.
    measuring_mode : int
        Configuration byte 5 (§1.7 table): it decides how many low bits carry the distance.
        The telegram does not say; the reader learns it from the 0x74 configuration.
    indices : bool
        Real-time indices enabled: two index bytes precede the status byte.

    Returns
    -------
    SickMeasurement

    Raises
    ------
    ProtocolError
        Not a B0 telegram, a length that does not match the count word, or a reserved unit.

    Notes
    -----
    Special codes just below the distance mask (REP-117 mapping, §1.7): mask (no stop), -1
    (dazzle), -2 (overflow), -4 (SNR), -5 (channel 1) and other reserved codes >= mask - 8 are
    NaN; mask - 8 ("> maximum") is ``+inf``. Unit ``10`` in bits 14-15 is treated as decimetres
    (CARMEN/Player write it; undocumented). Mode 0x3F (reflectivity) has no range and is refused.
    Vectorised with numpy: O(n).
    """
    if isinstance(telegram, Telegram):
        if not telegram.reply:
            raise ProtocolError("decode_measurement needs an LMS reply, got a host telegram")
        payload = bytes((telegram.command,)) + telegram.data
    else:
        payload = bytes(telegram)
    if len(payload) < 4 or payload[0] != 0xB0:
        head = payload[:1].hex() or "nothing"
        raise ProtocolError(f"not a 0xB0 measured-values reply (starts with {head})")
    count_word = payload[1] | (payload[2] << 8)
    n = count_word & 0x03FF
    extra = 2 if indices else 0
    expected = 3 + 2 * n + extra + 1
    if len(payload) != expected:
        raise ProtocolError(
            f"B0 telegram claims {n} values ({expected} payload bytes) but has {len(payload)}"
        )
    unit_bits = count_word >> 14
    if unit_bits == 0:
        unit = 0.01
    elif unit_bits == 1:
        unit = 0.001
    elif unit_bits == 2:
        unit = 0.1
    else:
        raise ProtocolError(f"B0 count word 0x{count_word:04X} has the reserved unit 11")
    if measuring_mode not in _DISTANCE_BITS:
        raise ProtocolError(
            f"measuring mode 0x{measuring_mode:02X} is not a distance mode "
            f"(known: {sorted(_DISTANCE_BITS)})"
        )
    bits = _DISTANCE_BITS[measuring_mode]
    mask = (1 << bits) - 1
    raw = np.frombuffer(payload, dtype="<u2", count=n, offset=3).astype(np.uint16)
    dist = raw & np.uint16(mask)
    flags = (raw >> np.uint16(bits)).astype(np.uint8) if bits < 16 else np.zeros(n, np.uint8)
    ranges = dist.astype(np.float64) * unit
    special_lo = mask - 8  # 0x1FF7 in the 8/80 m modes: "measured value > maximum"
    ranges[dist > special_lo] = np.nan
    ranges[dist == special_lo] = np.inf
    scan_index = payload[-3] if indices else None
    telegram_index = payload[-2] if indices else None
    ranges.setflags(write=False)
    raw.setflags(write=False)
    flags.setflags(write=False)
    angles = beam_angles(n, partial_index=(count_word >> 11) & 0x03)
    angles.setflags(write=False)
    return SickMeasurement(
        raw_values=raw,
        ranges=ranges,
        flags=flags,
        angles=angles,
        unit_m=unit,
        max_range=special_lo * unit,
        partial=bool(count_word & 0x2000),
        partial_index=(count_word >> 11) & 0x03,
        scan_index=scan_index,
        telegram_index=telegram_index,
        status=decode_status(payload[-1]),
    )


def encode_measurement(
    ranges_m: NDArray[np.float64] | list[float],
    *,
    unit_m: float = 0.01,
    measuring_mode: int = 0,
    flags: NDArray[np.integer] | None = None,
    indices: tuple[int, int] | None = None,
    status: int = 0x10,
) -> bytes:
    """Encode ranges (metres) as a 0xB0 reply payload (from 0xB0 through the status byte).

    The inverse of :func:`decode_measurement`, used by the emulator. ``+inf`` and ranges beyond
    the maximum become the "> maximum" code, NaN becomes "no stop" (the mask). Ranges are rounded
    to the unit.
    """
    r = np.asarray(ranges_m, dtype=np.float64).reshape(-1)
    n = r.size
    if n > 0x03FF:
        raise ProtocolError(f"a B0 telegram holds at most 1023 values, got {n}")
    units = {0.01: 0, 0.001: 1, 0.1: 2}
    if unit_m not in units:
        raise ProtocolError(f"unit_m must be 0.01, 0.001 or 0.1, got {unit_m}")
    bits = _DISTANCE_BITS.get(measuring_mode)
    if bits is None:
        raise ProtocolError(f"measuring mode 0x{measuring_mode:02X} is not a distance mode")
    mask = (1 << bits) - 1
    over = mask - 8
    with np.errstate(invalid="ignore"):
        counts = np.rint(np.where(np.isfinite(r), r, 0.0) / unit_m)
    counts = np.where(np.isnan(r), mask, np.where(np.isinf(r) | (counts >= over), over, counts))
    if np.any(counts < 0):
        raise ProtocolError("negative range cannot be encoded")
    words = counts.astype(np.uint32)
    if flags is not None and bits < 16:
        words |= (np.asarray(flags, dtype=np.uint32) & ((1 << (16 - bits)) - 1)) << bits
    count_word = n | (units[unit_m] << 14)
    out = bytearray((0xB0, count_word & 0xFF, count_word >> 8))
    out += words.astype("<u2").tobytes()
    if indices is not None:
        out += bytes((indices[0] & 0xFF, indices[1] & 0xFF))
    out.append(status)
    return bytes(out)


# -------------------------------------------------------------------------------- commands
def baud_code(baud: int) -> int:
    """The B1 status word for a bit rate: ``0x8000 + 10**6 / baud - 1`` (§1.12)."""
    if baud not in BAUD_RATES:
        raise ProtocolError(f"LMS2xx bit rates are {sorted(BAUD_RATES)}, got {baud}")
    return 0x8000 + 10**6 // baud - 1


def baud_from_code(code: int) -> int:
    """Inverse of :func:`baud_code` (raises ProtocolError on an unknown code)."""
    for baud in BAUD_RATES:
        if baud_code(baud) == code:
            return baud
    raise ProtocolError(f"unknown LMS baud code 0x{code:04X}")


def cmd_request_scan(address: int = 0) -> bytes:
    """``30 01``: request the measured values of one complete scan (§1.6)."""
    return request(b"\x30\x01", address)


def cmd_mode(mode: int, params: bytes = b"", address: int = 0) -> bytes:
    """``20 MODE [params]``: switch operating mode (§1.6 mode table)."""
    if not 0 <= mode <= 0xFF:
        raise ProtocolError(f"operating mode must be a byte, got {mode}")
    return request(bytes((0x20, mode)) + bytes(params), address)


def cmd_install_mode(password: str = DEFAULT_PASSWORD, address: int = 0) -> bytes:
    """``20 00 <8-byte password>``: enter installation (configuration) mode."""
    pw = password.encode("ascii")
    if len(pw) != 8:
        raise ProtocolError(f"the LMS password is 8 ASCII characters, got {len(pw)}")
    return cmd_mode(MODE_INSTALLATION, pw, address)


def cmd_set_baud(baud: int, address: int = 0) -> bytes:
    """``20 4x``: switch the LMS to ``baud`` (the 0xA0 reply still comes at the old rate)."""
    if baud not in BAUD_RATES:
        raise ProtocolError(f"LMS2xx bit rates are {sorted(BAUD_RATES)}, got {baud}")
    return cmd_mode(BAUD_RATES[baud], b"", address)


def cmd_variant(angle_deg: int, resolution_cdeg: int, address: int = 0) -> bytes:
    """``3B angle(u16) res(u16)``: switch the scan variant (angle 100/180, res 25/50/100)."""
    body = int(angle_deg).to_bytes(2, "little") + int(resolution_cdeg).to_bytes(2, "little")
    return request(b"\x3b" + body, address)


def cmd_status(address: int = 0) -> bytes:
    """``31``: request the 0xB1 status block."""
    return request(b"\x31", address)


def cmd_type(address: int = 0) -> bytes:
    """``3A``: request the LMS type string (0xBA)."""
    return request(b"\x3a", address)


def cmd_reset(address: int = 0) -> bytes:
    """``10``: initialise and reset (0x91, later the 0x90 power-on telegram)."""
    return request(b"\x10", address)


def cmd_errors(address: int = 0) -> bytes:
    """``32``: request error/test messages (0xB2); the usual baud-probe "ping"."""
    return request(b"\x32", address)


def cmd_read_config(address: int = 0) -> bytes:
    """``74``: read the configuration block (0xF4)."""
    return request(b"\x74", address)


def cmd_write_config(config: bytes, address: int = 0) -> bytes:
    """``77 <config>``: write the 32- or 34-byte configuration block (installation mode)."""
    if len(config) not in (32, 34):
        raise ProtocolError(f"the configuration block has 32 or 34 bytes, got {len(config)}")
    return request(b"\x77" + bytes(config), address)


# ------------------------------------------------------------------ configuration and status
@dataclass(frozen=True, slots=True)
class SickConfig:
    """The 0x74/0x77 configuration block (§1.12); ``raw`` keeps every byte for read-modify-write.

    Attributes
    ----------
    blanking_cm : int
    availability : int
        0x01 high availability, 0x02 real-time indices, 0x04 dazzle ignored.
    measuring_mode : int
    unit : int
        0 cm, 1 mm (2 dm, undocumented).
    raw : bytes
    """

    blanking_cm: int
    availability: int
    measuring_mode: int
    unit: int
    raw: bytes

    @property
    def indices(self) -> bool:
        """Real-time scan/telegram indices are appended to B0 telegrams."""
        return bool(self.availability & 0x02)

    def replace(self, *, unit: int | None = None, availability: int | None = None,
                measuring_mode: int | None = None) -> bytes:
        """The raw block with the given fields changed (read-modify-write, never synthesised)."""
        raw = bytearray(self.raw)
        if availability is not None:
            raw[4] = availability
        if measuring_mode is not None:
            raw[5] = measuring_mode
        if unit is not None:
            raw[6] = unit
        return bytes(raw)


def parse_config(telegram: Telegram) -> SickConfig:
    """Parse an 0xF4 (read) or 0xF7 (write confirmation, after its ok byte) reply."""
    if telegram.command == 0xF4:
        raw = telegram.body
    elif telegram.command == 0xF7:
        if not telegram.body or telegram.body[0] != 0x01:
            raise ProtocolError("the LMS refused the configuration write (F7 ok byte != 01)")
        raw = telegram.body[1:]
    else:
        raise ProtocolError(f"expected an F4/F7 configuration reply, got 0x{telegram.command:02X}")
    if len(raw) not in (32, 34):
        raise ProtocolError(f"configuration block has {len(raw)} bytes, expected 32 or 34")
    return SickConfig(
        blanking_cm=raw[0] | (raw[1] << 8),
        availability=raw[4],
        measuring_mode=raw[5],
        unit=raw[6],
        raw=bytes(raw),
    )


@dataclass(frozen=True, slots=True)
class SickDeviceStatus:
    """Fields of the 0xB1 status reply a capture needs (§1.12 offsets, counted from the B1 byte).

    Attributes
    ----------
    software_version : str
    operating_mode : int
    device_ok : bool
    measuring_mode : int
    scan_angle : int
        Degrees (100 or 180).
    resolution_cdeg : int
        1/100 degree (25, 50, 100).
    baud : int
    permanent_baud : bool
    address : int
    unit : int
        0 cm, 1 mm.
    """

    software_version: str
    operating_mode: int
    device_ok: bool
    measuring_mode: int
    scan_angle: int
    resolution_cdeg: int
    baud: int
    permanent_baud: bool
    address: int
    unit: int


def parse_device_status(telegram: Telegram) -> SickDeviceStatus:
    """Parse a 0xB1 status reply (152 data bytes + status, §1.12)."""
    if telegram.command != 0xB1:
        raise ProtocolError(f"expected a B1 status reply, got 0x{telegram.command:02X}")
    p = bytes((0xB1,)) + telegram.body  # offsets in the table include the B1 byte
    if len(p) < 131:
        raise ProtocolError(f"B1 status reply too short ({len(p) - 1} data bytes)")

    def u16(off: int) -> int:
        return p[off] | (p[off + 1] << 8)

    return SickDeviceStatus(
        software_version=p[1:8].decode("ascii", "replace"),
        operating_mode=p[8],
        device_ok=p[9] == 0,
        measuring_mode=p[102],
        scan_angle=u16(107),
        resolution_cdeg=u16(109),
        baud=baud_from_code(u16(116)),
        permanent_baud=bool(p[119]),
        address=p[120],
        unit=p[122],
    )


def mirror_rate_hz(n_values: int) -> float:
    """Complete-scan rate limited by the mirror: 75 Hz at 1 degree, halved per interleave."""
    variant = variant_from_count(n_values)
    res = variant[1] if variant else 100
    return 75.0 * res / 100.0


def line_rate_hz(n_values: int, baud: int, *, indices: bool = False) -> float:
    """Scans per second the line can carry: ``baud / (10 * (2n + 10))`` (§1.9 table)."""
    frame = 2 * n_values + (12 if indices else 10)
    return baud / (10.0 * frame)


def max_scan_rate_hz(n_values: int, baud: int) -> float:
    """``min(mirror rate, line rate)``: what a continuous stream delivers at best."""
    return min(mirror_rate_hz(n_values), line_rate_hz(n_values, baud))


__all__ += ["mirror_rate_hz", "line_rate_hz", "max_scan_rate_hz"]
