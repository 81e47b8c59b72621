"""Hokuyo SCIP 2.0 (URG-04LX family): check characters, encodings, replies and scan decoding.

Pure functions and classes over ``bytes``, independent of any port. Implements PROTOCOLS.md
Part 2: message format (§2.2), check character (§2.3), 2/3/4-character encodings (§2.4),
geometry (§2.5), commands (§2.6), data blocks and MD/MS streaming (§2.7), error codes below
DMIN (§2.8), generic errors (§2.9) and timestamp unwrapping (§2.10).

Ranges come out in metres (REP-117: ``+inf`` no echo / beyond DMAX, ``nan`` error codes), angles
in radians, counter-clockwise from the front: ``theta = (step - AFRT) * 2 pi / ARES``.
"""

from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ...errors import ProtocolError

logger = logging.getLogger(__name__)

__all__ = [
    "check_char",
    "encode_value",
    "decode_value",
    "encode_values",
    "decode_values",
    "encode_line",
    "split_data",
    "ScipReply",
    "ReplyParser",
    "HokuyoParams",
    "URG_04LX",
    "parse_info",
    "ScanRequest",
    "parse_scan_request",
    "decode_scan_reply",
    "HokuyoScanData",
    "ranges_from_mm",
    "TimestampUnwrapper",
    "STATUS_MEANINGS",
    "TIMESTAMP_MODULUS",
    "BAUD_RATES",
    "command",
]

TIMESTAMP_MODULUS = 1 << 24
#: The RS-232 bit rates the SS command accepts (SCIP 2.0; USB models ignore the rate).
BAUD_RATES: tuple[int, ...] = (19200, 38400, 57600, 115200, 250000, 500000, 750000)
#: Generic and common status codes (§2.6, §2.9).
STATUS_MEANINGS: dict[str, str] = {
    "00": "command accepted",
    "99": "scan data follows",
    "0A": "cannot create reply",
    "0B": "buffer shortage or command repeated",
    "0C": "insufficient parameters (1)",
    "0D": "undefined command (1)",
    "0E": "undefined command (2)",
    "0F": "insufficient parameters (2)",
    "0G": "string longer than 16 characters",
    "0H": "invalid characters in string",
    "0I": "sensor in firmware-update mode",
    "0M": "unstable (UST)",
}
_STRING_RE = re.compile(rb"^[A-Za-z0-9 ._+@]{0,16}$")


# --------------------------------------------------------------------------- check and encode
def check_char(text: bytes | str) -> int:
    """The SCIP check character: ``(sum of bytes & 0x3F) + 0x30`` (§2.3). Returns its code.

    Examples
    --------
    >>> chr(check_char(b"00")), chr(check_char(b"99")), chr(check_char(b"PROT:SCIP 2.0"))
    ('P', 'b', 'N')
    """
    if isinstance(text, str):
        text = text.encode("ascii")
    return (sum(text) & 0x3F) + 0x30


def encode_value(value: int, width: int) -> bytes:
    """Encode a non-negative integer in ``width`` (2, 3 or 4) SCIP characters (§2.4).

    Examples
    --------
    >>> encode_value(1234, 2), encode_value(5432, 3), encode_value(16_000_000, 4)
    (b'CB', b'1Dh', b'm2@0')
    """
    if width not in (2, 3, 4):
        raise ProtocolError(f"SCIP encodings are 2, 3 or 4 characters wide, got {width}")
    value = int(value)
    if not 0 <= value < 1 << (6 * width):
        raise ProtocolError(f"{value} does not fit in {width} SCIP characters")
    return bytes(((value >> (6 * (width - 1 - i))) & 0x3F) + 0x30 for i in range(width))


def decode_value(chars: bytes | str) -> int:
    """Decode SCIP characters (most significant group first) into an integer."""
    if isinstance(chars, str):
        chars = chars.encode("ascii")
    v = 0
    for c in chars:
        if not 0x30 <= c <= 0x6F:
            raise ProtocolError(f"character 0x{c:02X} is outside the SCIP encoding range")
        v = (v << 6) | (c - 0x30)
    return v


def encode_values(values: NDArray[np.integer] | list[int], width: int) -> bytes:
    """Encode a sequence of integers, ``width`` characters each (vectorised, O(n))."""
    v = np.asarray(values, dtype=np.int64).reshape(-1)
    if v.size and (v.min() < 0 or v.max() >= 1 << (6 * width)):
        raise ProtocolError(f"values out of range for {width}-character encoding")
    shifts = 6 * np.arange(width - 1, -1, -1)
    chars = ((v[:, None] >> shifts[None, :]) & 0x3F) + 0x30
    return chars.astype(np.uint8).tobytes()


def decode_values(data: bytes, width: int) -> NDArray[np.int64]:
    """Decode concatenated ``width``-character values (vectorised, O(n))."""
    if len(data) % width:
        raise ProtocolError(f"{len(data)} data characters is not a multiple of {width}")
    a = np.frombuffer(data, dtype=np.uint8)
    if a.size and (a.min() < 0x30 or a.max() > 0x6F):
        raise ProtocolError("data characters outside the SCIP encoding range 0x30-0x6F")
    groups = (a.astype(np.int64) - 0x30).reshape(-1, width)
    shifts = 6 * np.arange(width - 1, -1, -1)
    return (groups << shifts[None, :]).sum(axis=1)


def encode_line(text: bytes) -> bytes:
    """``text + check char + LF`` (a status, timestamp or data line)."""
    return bytes(text) + bytes((check_char(text), 0x0A))


def split_data(encoded: bytes) -> bytes:
    """Cut encoded values into 64-character lines, each with its check char and LF (§2.7)."""
    out = bytearray()
    for i in range(0, len(encoded), 64):
        out += encode_line(encoded[i : i + 64])
    return bytes(out)


def command(cmd: str, params: str = "", tag: str | None = None) -> bytes:
    """A host command line ``CMD PARAMS [;TAG] LF`` (§2.2); ``tag`` is echoed back verbatim."""
    text = (cmd + params).encode("ascii")
    if tag is not None:
        t = tag.encode("ascii")
        if not _STRING_RE.match(t):
            raise ProtocolError(f"SCIP tag {tag!r}: at most 16 of letters, digits, space ._+@")
        text += b";" + t
    return text + b"\n"


# ---------------------------------------------------------------------------------- replies
@dataclass(frozen=True, slots=True)
class ScipReply:
    """One reply block: echo, status and payload lines (check characters removed and verified).

    Attributes
    ----------
    echo : bytes
        The command echo line.
    status : bytes
        The two status characters (e.g. ``b"00"``, ``b"99"``, ``b"0E"``); a one-character status
        (SCIP 1.1 answering) is kept as it is.
    lines : tuple of bytes
        Payload lines without their check character.
    bad_lines : int
        Payload lines whose check character was wrong (they are kept, unverified, in ``lines``).
    status_ok : bool
        The status line's check character verified.
    """

    echo: bytes
    status: bytes
    lines: tuple[bytes, ...]
    bad_lines: int
    status_ok: bool

    @property
    def command(self) -> str:
        return self.echo[:2].decode("ascii", "replace")

    @property
    def status_text(self) -> str:
        return self.status.decode("ascii", "replace")

    @property
    def valid(self) -> bool:
        """The status line and every payload line verified."""
        return self.status_ok and self.bad_lines == 0


def _parse_block(lines: list[bytes]) -> ScipReply | None:
    if len(lines) < 2:
        return None
    echo, st = lines[0], lines[1]
    if len(st) == 3:
        status, status_ok = st[:2], check_char(st[:2]) == st[2]
    elif len(st) == 1:
        status, status_ok = st, True  # SCIP 1.1 one-character status, no check char
    else:
        status, status_ok = st[:2], False
    payload = []
    bad = 0
    for ln in lines[2:]:
        if len(ln) < 2 or check_char(ln[:-1]) != ln[-1]:
            # info lines "KEY:VALUE;S" exclude the ';' (§2.3)
            if len(ln) >= 3 and ln[-2:-1] == b";" and check_char(ln[:-2]) == ln[-1]:
                payload.append(ln[:-2])
                continue
            bad += 1
            if len(ln) >= 3 and ln[-2:-1] == b";" and b":" in ln:
                payload.append(ln[:-2])  # an info line with a wrong sum: keep KEY:VALUE
            else:
                payload.append(ln[:-1] if ln else ln)
            continue
        payload.append(ln[:-1])
    return ScipReply(echo, status, tuple(payload), bad, status_ok)


@dataclass(slots=True)
class ReplyParser:
    """Incremental SCIP reply parser: split on LF, a reply ends at an empty line (§2.2).

    ``feed(data) -> list[ScipReply]``; partial replies stay buffered. CR is ignored.

    Attributes
    ----------
    resync_prefixes : tuple of bytes
        Echo prefixes the caller expects (e.g. ``(b"MD0044072501",)`` while streaming). When a
        block fails verification and one of these occurs inside it, the block is cut there and
        the tail is parsed as its own reply, so a corrupted terminator does not also cost the
        following intact reply.
    bad_replies : int
        Blocks returned with a failed check character, plus blocks too short to be replies.
    resyncs : int
        Blocks re-cut at an expected echo prefix.

    Notes
    -----
    LF never occurs inside a line (all characters are 0x20-0x7E), so splitting is exact; a
    corrupted LF merges or splits lines, which the check characters then reject. O(bytes).
    """

    resync_prefixes: tuple[bytes, ...] = ()
    bad_replies: int = 0
    resyncs: int = 0
    _buf: bytearray = field(default_factory=bytearray, repr=False)
    _lines: list[bytes] = field(default_factory=list, repr=False)

    def feed(self, data: bytes) -> list[ScipReply]:
        """Add received bytes; return the replies they complete."""
        self._buf += data
        out: list[ScipReply] = []
        while True:
            i = self._buf.find(b"\n")
            if i < 0:
                break
            line = bytes(self._buf[:i]).replace(b"\r", b"")
            del self._buf[: i + 1]
            if line:
                self._lines.append(line)
                continue
            if not self._lines:
                continue  # stray empty line (e.g. a host flush echo)
            block, self._lines = self._lines, []
            out.extend(self._finish(block))
        return out

    def _finish(self, block: list[bytes]) -> list[ScipReply]:
        reply = _parse_block(block)
        # search for an expected echo inside the block: a damaged terminator merged two
        # replies (the merged lines may even all pass their 6-bit check characters)
        for prefix in self.resync_prefixes:
            for k, ln in enumerate(block):
                j = ln.find(prefix)
                if j < 0 or (k == 0 and j == 0):
                    continue
                head = block[:k] + ([ln[:j]] if j else [])
                tail = [ln[j:]] + block[k + 1 :]
                self.resyncs += 1
                first = _parse_block(head)
                if j and (first is None or not first.valid):
                    # only the terminator was hit: the reply before it may be whole
                    alt = _parse_block(block[:k])
                    if alt is not None and alt.valid:
                        first = alt
                result = []
                if first is not None:
                    if not first.valid:
                        self.bad_replies += 1
                    result.append(first)
                result.extend(self._finish(tail))
                return result
        if reply is not None and reply.valid:
            return [reply]
        self.bad_replies += 1
        if reply is None:
            return [ScipReply(block[0], b"", tuple(block[1:]), len(block), False)]
        return [reply]

    def reset(self) -> None:
        self._buf.clear()
        self._lines.clear()

    @property
    def pending(self) -> int:
        return len(self._buf) + sum(len(x) + 1 for x in self._lines)


def parse_info(reply: ScipReply) -> dict[str, str]:
    """``KEY:VALUE`` lines of a VV/PP/II reply as a dict (check chars already verified)."""
    info: dict[str, str] = {}
    for ln in reply.lines:
        key, sep, value = ln.decode("ascii", "replace").partition(":")
        if sep:
            info[key] = value
    return info


# ---------------------------------------------------------------------------------- geometry
@dataclass(frozen=True, slots=True)
class HokuyoParams:
    """Sensor geometry from the PP reply (§2.5).

    Attributes
    ----------
    model : str
    dmin_mm, dmax_mm : int
        Valid distance range, millimetres.
    ares : int
        Steps per full turn.
    amin, amax, afrt : int
        First and last valid step, front step.
    scan_rpm : int
        Motor speed (600 rpm = 10 scans/s).
    """

    model: str = "URG-04LX(Hokuyo Automatic Co.,Ltd.)"
    dmin_mm: int = 20
    dmax_mm: int = 5600
    ares: int = 1024
    amin: int = 44
    amax: int = 725
    afrt: int = 384
    scan_rpm: int = 600
    last_step: int = 768

    @classmethod
    def from_info(cls, info: dict[str, str]) -> HokuyoParams:
        """From :func:`parse_info` of a PP reply; every geometry key must be present."""
        need = ("DMIN", "DMAX", "ARES", "AMIN", "AMAX", "AFRT", "SCAN")
        missing = [k for k in need if k not in info]
        if missing:
            raise ProtocolError(f"PP reply lacks {', '.join(missing)}")
        try:
            vals = {k: int(info[k].split("[")[0]) for k in need}
        except ValueError as exc:
            raise ProtocolError(f"PP reply has a non-numeric geometry field ({exc})") from exc
        return cls(
            model=info.get("MODL", ""),
            dmin_mm=vals["DMIN"],
            dmax_mm=vals["DMAX"],
            ares=vals["ARES"],
            amin=vals["AMIN"],
            amax=vals["AMAX"],
            afrt=vals["AFRT"],
            scan_rpm=vals["SCAN"],
            last_step=max(vals["AMAX"], 768 if vals["ARES"] == 1024 else vals["AMAX"]),
        )

    @property
    def scan_period(self) -> float:
        """Seconds per revolution."""
        return 60.0 / self.scan_rpm

    def step_angle(self, step: NDArray[np.float64] | float) -> NDArray[np.float64] | float:
        """Angle (radians, CCW from the front) of a step index."""
        return (np.asarray(step, dtype=np.float64) - self.afrt) * (2.0 * math.pi / self.ares)


URG_04LX = HokuyoParams()


@dataclass(frozen=True, slots=True)
class ScanRequest:
    """Parsed GD/GS/MD/MS parameters (§2.6)."""

    command: str
    start: int
    end: int
    cluster: int
    interval: int = 0
    count: int = 0
    remaining: int | None = None
    tag: str = ""

    @property
    def width(self) -> int:
        """Characters per value: 2 for GS/MS, 3 for GD/MD."""
        return 2 if self.command[1] == "S" else 3

    @property
    def n_values(self) -> int:
        return math.ceil((self.end - self.start + 1) / max(self.cluster, 1))

    @property
    def streaming(self) -> bool:
        return self.command[0] == "M"

    def echo_prefix(self) -> bytes:
        """The part of an echo that is the same for every scan of a stream."""
        base = f"{self.command}{self.start:04d}{self.end:04d}{self.cluster:02d}"
        return (base + (f"{self.interval:d}" if self.streaming else "")).encode("ascii")

    def line(self, remaining: int | None = None) -> bytes:
        """The command line text (no LF); ``remaining`` replaces the scan count in MD echoes."""
        text = self.echo_prefix()
        if self.streaming:
            n = self.count if remaining is None else remaining
            text += f"{n:02d}".encode("ascii")
        if self.tag:
            text += b";" + self.tag.encode("ascii")
        return text


_SCAN_RE = re.compile(rb"^([GM][DS])(\d{4})(\d{4})(\d{2})(?:(\d)(\d{2}))?(?:;(.*))?$")


def parse_scan_request(line: bytes) -> ScanRequest:
    """Parse a GD/GS (``GDssssEEEEcc``) or MD/MS (``MDssssEEEEcciNN``) line or echo."""
    m = _SCAN_RE.match(line)
    if not m:
        raise ProtocolError(f"not a GD/GS/MD/MS command: {line!r}")
    cmd = m.group(1).decode()
    streaming = cmd[0] == "M"
    if streaming != (m.group(5) is not None):
        raise ProtocolError(f"{cmd} parameters malformed: {line!r}")
    return ScanRequest(
        command=cmd,
        start=int(m.group(2)),
        end=int(m.group(3)),
        cluster=int(m.group(4)),
        interval=int(m.group(5)) if streaming else 0,
        count=int(m.group(6)) if streaming else 0,
        remaining=int(m.group(6)) if streaming else None,
        tag=(m.group(7) or b"").decode("ascii", "replace"),
    )


@dataclass(frozen=True, eq=False, slots=True)
class HokuyoScanData:
    """One decoded scan reply.

    Attributes
    ----------
    request : ScanRequest
        Parameters echoed by this reply (``remaining`` counts down in MD/MS streams).
    timestamp_ms : int
        The sensor's 24-bit millisecond clock at step 0 of the scan.
    values : ndarray of int64, shape (n,)
        Raw values in millimetres; below DMIN they are error codes (§2.8).
    """

    request: ScanRequest
    timestamp_ms: int
    values: NDArray[np.int64]


def decode_scan_reply(reply: ScipReply) -> HokuyoScanData:
    """Decode a GD/GS reply (status 00) or an MD/MS scan reply (status 99).

    Raises
    ------
    ProtocolError
        Failed check characters, a non-data status, wrong line lengths or a value count that
        does not match the echoed request. Values split across lines are handled by joining
        the data lines before decoding (§2.7).

    Notes
    -----
    Every data line but the last must hold exactly 64 characters, and the total must be
    ``n_values * width``: this also catches a dropped character whose code is a multiple of 64
    (``'@'``), which the check character cannot see. O(n).
    """
    if not reply.valid:
        raise ProtocolError(f"{reply.command} reply failed its check characters")
    req = parse_scan_request(reply.echo)
    want_status = b"99" if req.streaming else b"00"
    if reply.status != want_status:
        raise ProtocolError(
            f"{req.command} reply has status {reply.status_text} "
            f"({STATUS_MEANINGS.get(reply.status_text, 'error')}), no scan data"
        )
    if not reply.lines:
        raise ProtocolError(f"{req.command} reply has no timestamp line")
    ts_line, data_lines = reply.lines[0], reply.lines[1:]
    if len(ts_line) != 4:
        raise ProtocolError(f"timestamp line has {len(ts_line)} characters, expected 4")
    if any(len(ln) != 64 for ln in data_lines[:-1]) or (data_lines and not data_lines[-1]):
        raise ProtocolError(f"{req.command} data lines are not 64 characters long")
    data = b"".join(data_lines)
    expected = req.n_values * req.width
    if len(data) != expected:
        raise ProtocolError(
            f"{req.command} reply has {len(data)} data characters, expected {expected} "
            f"({req.n_values} values)"
        )
    return HokuyoScanData(req, decode_value(ts_line), decode_values(data, req.width))


def ranges_from_mm(
    values: NDArray[np.integer], params: HokuyoParams = URG_04LX
) -> NDArray[np.float64]:
    """Millimetre values to metres with REP-117 codes (§2.8, URG-04LX table).

    Code 0 ("possibly at 22 m", no echo) and values above DMAX are ``+inf``; codes 1-19 (low
    intensity, strong reflector, non-measurable step...) are ``nan``. For sensors with
    ``DMAX > 20000`` (UTM-30LX table) every code below DMIN is ``nan`` except 1 (no object: inf).
    """
    v = np.asarray(values, dtype=np.int64)
    r = v.astype(np.float64) / 1000.0
    err = v < params.dmin_mm
    r[err] = np.nan
    if params.dmax_mm > 20000:
        r[v == 1] = np.inf
    else:
        r[v == 0] = np.inf
    r[v > params.dmax_mm] = np.inf
    return r


@dataclass(slots=True)
class TimestampUnwrapper:
    """Unwrap the 24-bit millisecond clock (wraps every 16 777.216 s, §2.10).

    ``__call__(ts_ms) -> seconds`` since the first call's epoch, adding 2**24 ms at each wrap.
    A value that goes backwards by less than ``jitter_ms`` is taken as jitter, not a wrap.
    """

    jitter_ms: int = 1000
    wraps: int = 0
    _last: int | None = None

    def __call__(self, ts_ms: int) -> float:
        if not 0 <= ts_ms < TIMESTAMP_MODULUS:
            raise ProtocolError(f"Hokuyo timestamp {ts_ms} outside 24 bits")
        if self._last is not None and ts_ms < self._last - self.jitter_ms:
            self.wraps += 1
        self._last = ts_ms
        return (ts_ms + self.wraps * TIMESTAMP_MODULUS) / 1000.0

    def reset(self) -> None:
        self.wraps = 0
        self._last = None
