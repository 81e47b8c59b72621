"""The protocol table (issue 8 item 5): adding a laser is one module and one table line.

This module *is* the one new module: a toy laser with a line-based ASCII protocol, its reader,
its emulator and its :class:`LaserProtocol`, registered with one line. Through that line alone,
``capture``, the emulator server and the CLI choices all serve it.
"""

from __future__ import annotations

import ast
import threading
import time
import tokenize
from collections import deque
from pathlib import Path

import numpy as np
import pytest

from mcsmatch.cli import main
from mcsmatch.devices import (
    PROTOCOLS,
    HokuyoURG,
    LaserProtocol,
    LaserReader,
    SerialReader,
    SickLMS2xx,
    capture,
    get_protocol,
    open_reader,
    protocol_names,
    register_protocol,
    run_emulator,
)
from mcsmatch.devices.emulation import Outgoing, SentScan
from mcsmatch.devices.pty import make_emulator
from mcsmatch.errors import DeviceError, DeviceTimeout, ProtocolError
from mcsmatch.io.carmen import read_carmen
from mcsmatch.scan import Scan

pytestmark = pytest.mark.timeout(60)

ANGLES = np.linspace(-np.pi / 4, np.pi / 4, 7)


def toy_ranges(seq: int) -> np.ndarray:
    return np.round(1.0 + 0.25 * np.arange(ANGLES.size) + 0.001 * seq, 3)


# ============================================================ the toy laser: its whole module
class ToyReader(SerialReader):
    """``ID`` -> ``TOY ...``; ``GO`` -> ``OK`` then ``S seq r1 .. r7`` lines; ``HALT`` -> ``OK``."""

    def __init__(self, port, *, timeout: float = 2.0):
        super().__init__(port, baudrate=115200, timeout=timeout)
        self._buf = b""
        self._lines: deque[bytes] = deque()
        self._streaming = False
        self._info = ""

    def _line(self, deadline: float) -> bytes:
        while not self._lines:
            if time.monotonic() >= deadline:
                raise DeviceTimeout(f"{self.port_name}: the toy laser is silent")
            self._buf += self._read_some()
            *done, self._buf = self._buf.split(b"\n")
            self._lines.extend(done)
        return self._lines.popleft()

    def _ask(self, cmd: bytes, expect: bytes) -> bytes:
        self._write(cmd + b"\n")
        deadline = time.monotonic() + self.timeout
        while True:
            line = self._line(deadline)
            if line.startswith(expect):
                return line

    @property
    def device_info(self) -> str:
        return self._info

    @property
    def streaming(self) -> bool:
        return self._streaming

    def connect(self, *, baudrate=None, gain: int = 1) -> str:
        if gain not in (1, 2):
            raise ProtocolError(f"gain {gain}")
        self._info = self._ask(b"ID", b"TOY").decode()
        return self._info

    def start(self) -> None:
        self._ask(b"GO", b"OK")
        self._streaming = True

    def read_scan(self, timeout: float | None = None) -> Scan:
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        while True:
            tok = self._line(deadline).split()
            if tok and tok[0] == b"S":
                self.stats.scans += 1
                return Scan(ranges=[float(t) for t in tok[2:]], angles=ANGLES, max_range=10.0,
                            timestamp=time.monotonic(), index=int(tok[1]))

    def stop(self) -> None:
        if self._streaming:
            self._streaming = False
            self._ask(b"HALT", b"OK")


class ToyEmulator:
    """The toy laser's state machine (the shape mcsmatch.devices.emulation describes)."""

    serial_model = False
    baud = 0

    def __init__(self, *, seed: int = 0, faults=None, rate_hz: float = 40.0):
        self.rate = rate_hz
        self.sent: list[SentScan] = []
        self.streaming = False
        self._line = b""
        self._out: deque[Outgoing] = deque()
        self._seq = 0
        self._next = 0.0

    def receive(self, data: bytes, now: float) -> None:
        self._line += data
        *lines, self._line = self._line.split(b"\n")
        for cmd in lines:
            if cmd == b"ID":
                self._out.append(Outgoing(b"TOY laser 7 beams\n"))
            elif cmd == b"GO":
                self.streaming, self._next = True, now
                self._out.append(Outgoing(b"OK\n"))
            elif cmd == b"HALT":
                self.streaming = False
                self._out.append(Outgoing(b"OK\n"))

    def next_output(self, now: float) -> Outgoing | None:
        if self._out:
            return self._out.popleft()
        if self.streaming and now >= self._next:
            r = toy_ranges(self._seq)
            unit = Outgoing(f"S {self._seq} {' '.join(f'{v:.3f}' for v in r)}\n".encode(),
                            scan=SentScan(self._seq, r, np.rint(r * 1000).astype(np.int64), None))
            self._seq += 1
            self._next += 1.0 / self.rate
            return unit
        return None

    def next_event_in(self, now: float) -> float:
        return max(0.0, self._next - now) if self.streaming else 0.05


TOY = LaserProtocol(name="toy", description="a toy ASCII laser (tests only)", reader=ToyReader,
                    emulator=ToyEmulator, laser_type=99, connect_options=("gain",))


# ================================================================================ the tests
@pytest.fixture
def toy():
    register_protocol(TOY)  # the one table line
    try:
        yield TOY
    finally:
        PROTOCOLS.pop("toy", None)


def test_capture_emulator_server_and_cli_all_serve_a_registered_protocol(toy, tmp_path, capsys):
    urls: list[str] = []
    ready, stop = threading.Event(), threading.Event()
    th = threading.Thread(target=run_emulator, args=("toy",), daemon=True,
                          kwargs={"on_ready": lambda u: (urls.append(u), ready.set()),
                                  "stop": stop})
    th.start()
    try:
        assert ready.wait(10)
        out = tmp_path / "toy.log.gz"
        rc = main(["capture", "--port", urls[0], "--protocol", "toy", "--out", str(out),
                   "--scans", "12"])
        printed = capsys.readouterr().out
        assert rc == 0 and "captured 12 scans from TOY laser 7 beams" in printed
        stats = capture(urls[0], "toy", tmp_path / "lib.log", scans=5, gain=2)
        assert stats.stop_reason == "scans" and stats.protocol == "toy"
    finally:
        stop.set()
        th.join(10)
    scans = read_carmen(out).scans
    assert len(scans) == 12
    first = scans[0].index
    for k, s in enumerate(scans):  # what the toy sent, in order, in the log (laser type 99)
        np.testing.assert_allclose(s.ranges, toy_ranges(first + k), atol=5e-4)
        np.testing.assert_allclose(s.angles, ANGLES, atol=1e-9)
    assert "RAWLASER1 99 " in (tmp_path / "lib.log").read_text()


def test_table_lookups_choices_and_options(toy, tmp_path, capsys):
    assert protocol_names() == ["sick", "hokuyo", "toy"]
    assert get_protocol("TOY") is TOY
    assert isinstance(make_emulator("toy"), ToyEmulator)
    with pytest.raises(SystemExit):
        main(["capture", "--port", "loop://", "--protocol", "laser9", "--out", "x.log"])
    assert "choose from sick, hokuyo, toy" in capsys.readouterr().err.replace("'", "")
    with pytest.raises(ValueError, match="toy has no option 'variant'; its options: gain"):
        capture("loop://", "toy", tmp_path / "x.log", variant="auto")
    with pytest.raises(DeviceError, match=r"cannot be served over TCP \(only hokuyo\)"):
        run_emulator("toy", tcp="127.0.0.1:0")
    with pytest.raises(ValueError, match="already registered"):
        register_protocol(TOY)
    with pytest.raises(TypeError, match="needs a LaserProtocol"):
        register_protocol({"name": "x"})
    with pytest.raises(ValueError, match="lower-case word"):
        LaserProtocol(name="Two Words", description="", reader=ToyReader)
    with pytest.raises(ValueError, match="not in connect_options"):
        LaserProtocol(name="bad", description="", reader=ToyReader, capture_defaults={"x": 1})
    with pytest.raises(DeviceError, match="unknown laser protocol 'velodyne'; known: sick, "
                       "hokuyo, toy"):
        open_reader("velodyne", "loop://")


def test_every_reader_is_a_laser_reader():
    with SickLMS2xx("loop://") as a, HokuyoURG("loop://") as b, ToyReader("loop://") as c:
        assert all(isinstance(r, LaserReader) for r in (a, b, c))
        assert not isinstance(object(), LaserReader)


def test_protocol_names_are_written_only_in_their_packages_and_the_table():
    """No ``"sick"`` / ``"hokuyo"`` string literal anywhere else in the package (the issue found
    them hard-coded in five places)."""
    pkg = Path(__file__).resolve().parents[1] / "mcsmatch"
    allowed = {pkg / "devices" / "protocols.py"}
    offenders = []
    for path in pkg.rglob("*.py"):
        if path in allowed or {"sick", "hokuyo"} & set(path.relative_to(pkg).parts):
            continue
        with open(path, "rb") as f:
            for tok in tokenize.tokenize(f.readline):
                if tok.type == tokenize.STRING:
                    try:
                        value = ast.literal_eval(tok.string)
                    except (ValueError, SyntaxError):  # f-strings are not names
                        continue
                    if isinstance(value, str) and value.lower() in ("sick", "hokuyo"):
                        offenders.append(f"{path.relative_to(pkg)}:{tok.start[0]}")
    assert not offenders, offenders
