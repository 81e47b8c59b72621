"""Serve a device emulator over a pseudo-terminal (or TCP), with line pacing and faults.

A :class:`PtyServer` opens a pseudo-terminal pair (``os.openpty``), puts its side in raw mode
and runs the emulator in a background thread; the reader opens ``server.url`` (the slave
``/dev/pts/N``) through pyserial exactly as it would open ``/dev/ttyUSB0``. The server:

* reads the host's configured bit rate from the slave's termios (``termios.tcgetattr``) and, when
  it differs from the emulated device's rate, turns everything both ways into garbage, the way a
  baud mismatch looks on a real line (PROTOCOLS.md §1.15);
* paces output at the device's line rate (10 bits per byte), so a 361-value LMS scan takes
  15 ms at 500 kbit/s and 0.76 s at 9600 baud, like the real thing;
* applies :class:`~mcsmatch.devices.emulation.Faults` (flipped bits, dropped and split bytes,
  stalls, garbage, disappearance) through a :class:`~mcsmatch.devices.emulation.FaultInjector`.

:class:`TcpServer` does the same over a TCP socket (the Ethernet Hokuyo models listen on port
10940); the reader connects with ``socket://host:port``. :func:`run_emulator` is the library
function behind ``mcsmatch emulate``.
"""

from __future__ import annotations

import errno
import logging
import os
import random
import select
import socket
import termios
import threading
import time
import tty
from abc import ABC, abstractmethod
from collections.abc import Callable

from ..errors import DeviceError
from .emulation import FaultInjector, Faults, Outgoing

logger = logging.getLogger(__name__)

__all__ = ["EmulatorServer", "PtyServer", "TcpServer", "make_emulator", "run_emulator"]

_SPEEDS = {getattr(termios, f"B{r}"): r for r in (
    50, 75, 110, 134, 150, 200, 300, 600, 1200, 1800, 2400, 4800, 9600, 19200, 38400, 57600,
    115200, 230400, 460800, 500000, 576000, 921600, 1000000) if hasattr(termios, f"B{r}")}


class EmulatorServer(ABC):
    """Run an emulator on a byte channel in a background thread (base of the pty/TCP servers).

    Parameters
    ----------
    emulator : object
        A protocol's emulator (the shape :mod:`mcsmatch.devices.emulation` describes).
    faults : Faults or str or None
        Faults to inject (see :meth:`Faults.parse` for the string form).
    seed : int
        Seed of the fault injector and of the garbage a baud mismatch produces.
    pace : bool
        Rate-limit output to the device's bit rate (``emulator.baud``). Off for USB/TCP models.

    Attributes
    ----------
    injector : FaultInjector
    vanished : bool
        The device disappeared (``Faults.disappear_after``).
    garbled_bytes : int
        Bytes turned into garbage by a baud mismatch.
    """

    def __init__(self, emulator, *,
                 faults: Faults | str | None = None, seed: int = 0, pace: bool = True):
        self.emulator = emulator
        self.faults = Faults.parse(faults)
        self.injector = FaultInjector(self.faults, random.Random(seed))
        self._rng = random.Random(seed + 1)
        self.pace = pace
        self.vanished = False
        self.garbled_bytes = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = time.monotonic()
        self.error: BaseException | None = None

    # channel hooks (overridden) -------------------------------------------------------------
    @abstractmethod
    def _fileno(self) -> int | None:
        """Channel hook: see the subclasses."""

    @abstractmethod
    def _read(self) -> bytes:
        """Channel hook: see the subclasses."""

    @abstractmethod
    def _write(self, data: bytes) -> int:
        """Channel hook: see the subclasses."""

    def _host_baud(self) -> int | None:
        return None

    @abstractmethod
    def _vanish(self) -> None:
        """Channel hook: see the subclasses."""

    def _poll_channel(self) -> None:  # noqa: B027 - optional hook, a no-op by default
        """Accept connections etc. (TCP)."""

    @property
    @abstractmethod
    def url(self) -> str:
        """Where a client connects."""

    # lifecycle --------------------------------------------------------------------------
    def start(self) -> EmulatorServer:
        """Start the serving thread; returns self."""
        self._thread = threading.Thread(target=self._serve, name=f"emulator-{self.url}",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the thread and close the channel."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        self._close()

    def _close(self) -> None:  # noqa: B027 - optional hook, a no-op by default
        """Release the channel (subclasses that hold one)."""

    def __enter__(self) -> EmulatorServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def now(self) -> float:
        """Emulator time: seconds since the server was created."""
        return time.monotonic() - self._t0

    @property
    def mismatch(self) -> bool:
        """The host's configured rate differs from the device's (only for serial models)."""
        if not getattr(self.emulator, "serial_model", False):
            return False
        host = self._host_baud()
        return host is not None and host != self.emulator.baud

    # the loop ---------------------------------------------------------------------------
    def _serve(self) -> None:
        steps: list[bytes | float] = []
        current: Outgoing | None = None
        line_free_at = 0.0
        stall_until = 0.0
        try:
            while not self._stop.is_set():
                self._poll_channel()
                fd = self._fileno()
                now = self.now()
                if steps or current is not None:
                    wait = min(max(0.0, max(line_free_at, stall_until) - now), 0.005)
                else:
                    wait = min(self.emulator.next_event_in(now), 0.01)
                if fd is not None:
                    r, _, _ = select.select([fd], [], [], wait)
                    if r:
                        data = self._read()
                        if data:
                            if self.mismatch:
                                self.garbled_bytes += len(data)
                            else:
                                self.emulator.receive(data, self.now())
                else:
                    self._stop.wait(wait)
                now = self.now()
                if not steps and current is None:
                    unit = self.emulator.next_output(now)
                    if unit is not None:
                        current = unit
                        steps = self.injector.plan(unit)
                        if unit.scan is not None:
                            self.emulator.sent.append(unit.scan)
                # write what the line allows
                while steps and now >= line_free_at and now >= stall_until:
                    step = steps[0]
                    if isinstance(step, float):
                        stall_until = now + step
                        steps.pop(0)
                        continue
                    baud = getattr(self.emulator, "baud", 0)
                    budget = len(step)
                    if self.pace and baud:
                        budget = min(budget, max(16, baud // 10 // 200))  # ~5 ms of line time
                    chunk = step[:budget]
                    if self.mismatch:
                        self.garbled_bytes += len(chunk)
                        chunk = bytes(self._rng.randrange(256) for _ in chunk)
                    written = self._write(chunk)
                    if written <= 0:  # host not reading (buffer full) or no client
                        line_free_at = now + 0.002
                        break
                    if written < len(step):
                        steps[0] = step[written:]
                    else:
                        steps.pop(0)
                    if self.pace and baud:
                        line_free_at = max(line_free_at, now) + written * 10.0 / baud
                    now = self.now()
                if not steps and current is not None:
                    if current.then_baud is not None:
                        self.emulator.set_baud(current.then_baud)
                    current = None
                    if self.injector.vanish_now and not self.vanished:
                        logger.info("emulated device disappears after %d scans",
                                    self.injector.scans_sent)
                        self.vanished = True
                        self._vanish()
                        return
        except Exception as exc:  # keep the failure for the test/CLI instead of dying silently
            logger.exception("emulator server failed")
            self.error = exc


class PtyServer(EmulatorServer):
    """Serve an emulator on a pseudo-terminal; connect to :attr:`url` (``/dev/pts/N``).

    The emulator keeps the slave side open too, so the pty survives the reader closing and
    re-opening it; :attr:`Faults.disappear_after` closes both sides (the reader then gets the
    same ``SerialException`` an unplugged USB adapter gives).

    Examples
    --------
    >>> from mcsmatch.devices.sick import SickLMSEmulator
    >>> with PtyServer(SickLMSEmulator(source=lambda k, a: (a * 0 + 2.0, None))) as srv:
    ...     srv.url.startswith("/dev/")
    True
    """

    def __init__(self, emulator, *, faults=None, seed: int = 0, pace: bool | None = None):
        if pace is None:
            pace = getattr(emulator, "serial_model", True)
        super().__init__(emulator, faults=faults, seed=seed, pace=pace)
        self._master, self._slave = os.openpty()
        tty.setraw(self._master)
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self._name = os.ttyname(self._slave)
        self._closed = False

    @property
    def url(self) -> str:
        return self._name

    def _fileno(self) -> int | None:
        return None if self._closed else self._master

    def _read(self) -> bytes:
        try:
            return os.read(self._master, 4096)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno == errno.EIO:
                return b""
            raise

    def _write(self, data: bytes) -> int:
        if self._closed:
            return 0
        try:
            return os.write(self._master, data)
        except BlockingIOError:
            return 0
        except OSError as exc:
            if exc.errno in (errno.EIO, errno.EAGAIN):
                return 0
            raise

    def _host_baud(self) -> int | None:
        if self._closed:
            return None
        try:
            return _SPEEDS.get(termios.tcgetattr(self._slave)[5])
        except termios.error:
            return None

    def _vanish(self) -> None:
        self._close()

    def _close(self) -> None:
        if not self._closed:
            self._closed = True
            for fd in (self._master, self._slave):
                try:
                    os.close(fd)
                except OSError:
                    pass


class TcpServer(EmulatorServer):
    """Serve an emulator on TCP (Ethernet Hokuyo models: port 10940); one client at a time.

    Connect with ``socket://host:port`` (:attr:`url`). Port 0 picks a free port.
    """

    def __init__(self, emulator, *, host: str = "127.0.0.1", port: int = 10940, faults=None,
                 seed: int = 0):
        super().__init__(emulator, faults=faults, seed=seed, pace=False)
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._listener.bind((host, port))
        except OSError as exc:
            self._listener.close()
            raise DeviceError(f"cannot listen on {host}:{port}: {exc}") from exc
        self._listener.listen(1)
        self._listener.setblocking(False)
        self._host, self._port = self._listener.getsockname()[:2]
        self._client: socket.socket | None = None

    @property
    def url(self) -> str:
        return f"socket://{self._host}:{self._port}"

    def _poll_channel(self) -> None:
        if self._client is None and self._listener is not None:
            try:
                conn, _ = self._listener.accept()
            except (BlockingIOError, OSError):
                return
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._client = conn

    def _fileno(self) -> int | None:
        return self._client.fileno() if self._client is not None else None

    def _read(self) -> bytes:
        assert self._client is not None
        try:
            data = self._client.recv(4096)
        except BlockingIOError:
            return b""
        except OSError:
            data = b""
        if not data:  # client went away: wait for the next one
            self._client.close()
            self._client = None
        return data

    def _write(self, data: bytes) -> int:
        if self._client is None:
            return 0
        try:
            return self._client.send(data)
        except BlockingIOError:
            return 0
        except OSError:
            self._client.close()
            self._client = None
            return 0

    def _vanish(self) -> None:
        self._close()

    def _close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._listener is not None:
            self._listener.close()
            self._listener = None


def make_emulator(kind: str, *, seed: int = 0, faults: Faults | str | dict | None = None,
                  **kwargs):
    """The emulator of protocol ``kind`` (the table's factory), as ``mcsmatch emulate`` serves it.

    ``faults.baud`` sets its power-up rate where the protocol has one; ``kwargs`` go to the
    protocol's emulator factory (e.g. ``usb=True``, ``power_up_baud=38400``).

    Raises
    ------
    DeviceError
        Unknown kind (the message lists the known ones), or a protocol without an emulator.
    """
    from .protocols import PROTOCOLS

    entry = PROTOCOLS.get(str(kind).lower())
    if entry is None:
        raise DeviceError(f"unknown emulator kind {kind!r}; choose one of {', '.join(PROTOCOLS)}")
    if entry.emulator is None:
        raise DeviceError(f"protocol {entry.name!r} has no emulator")
    return entry.emulator(seed=seed, faults=Faults.parse(faults), **kwargs)


def run_emulator(kind: str, *, tcp: str | None = None, seed: int = 0,
                 faults: Faults | str | dict | None = None,
                 on_ready: Callable[[str], None] | None = None,
                 stop: threading.Event | None = None, **emulator_kwargs) -> None:
    """Serve the emulator of protocol ``kind`` (``"sick"``, ``"hokuyo"``, ...) until stopped.

    Parameters
    ----------
    kind : str
        A name in :data:`mcsmatch.devices.protocols.PROTOCOLS`.
    tcp : str, optional
        ``HOST:PORT`` to serve on TCP instead of a pseudo-terminal (protocols whose table
        entry says ``tcp=True``: the Ethernet Hokuyo models use port 10940).
    seed : int
        Seed of the simulated run the scans are rendered from, and of the faults.
    faults : Faults, dict or str, optional
        E.g. ``"flip=0.05,split,stall=0.1"`` (see :meth:`Faults.parse`).
    on_ready : callable, optional
        Called once with the URL to connect to (``/dev/pts/N`` or ``socket://host:port``).
    stop : threading.Event, optional
        Serving ends when it is set (or on KeyboardInterrupt, which is not propagated).
    **emulator_kwargs
        Passed to the protocol's emulator factory (e.g. ``usb=True``, ``power_up_baud=38400``).

    Raises
    ------
    DeviceError
        Unknown kind, TCP for a protocol without it, bad faults, or the TCP address cannot be
        bound.
    """
    from .protocols import PROTOCOLS

    f = Faults.parse(faults)
    emu = make_emulator(kind, seed=seed, faults=f, **emulator_kwargs)
    entry = PROTOCOLS[str(kind).lower()]
    if tcp is not None:
        if not entry.tcp:
            tcp_ok = [p.name for p in PROTOCOLS.values() if p.tcp]
            raise DeviceError(f"the {entry.name} emulator cannot be served over TCP (only "
                              f"{', '.join(tcp_ok) or 'none'})")
        host, _, port = tcp.rpartition(":")
        try:
            port_no = int(port)
        except ValueError as exc:
            raise DeviceError(f"--tcp needs HOST:PORT, got {tcp!r}") from exc
        server: EmulatorServer = TcpServer(emu, host=host or "127.0.0.1", port=port_no,
                                           faults=f, seed=seed)
    else:
        server = PtyServer(emu, faults=f, seed=seed)
    stop = stop or threading.Event()
    server.start()
    logger.info("%s emulator serving on %s", entry.name, server.url)
    if on_ready is not None:
        on_ready(server.url)
    try:
        while not stop.wait(0.2):
            if server.vanished or server.error is not None:
                break
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    if server.error is not None:
        raise DeviceError(f"{entry.name} emulator failed: {server.error}") from server.error
