"""Live capture from 2D lasers: SICK LMS2xx and Hokuyo SCIP 2.0, emulators, recording.

One package per protocol, one table of protocols, one reader interface (issue 8 item 5):

* :mod:`~mcsmatch.devices.sick`, :mod:`~mcsmatch.devices.hokuyo`: a protocol each: the pure wire
  code over bytes (``wire``: CRC / check characters, framing with resynchronisation, encodings,
  decoding), a reader on pyserial ports (``reader``), an emulator (``emulator``) and the
  protocol's table entry (``PROTOCOL``);
* :mod:`~mcsmatch.devices.base`: :class:`LaserReader` (connect, start, read_scan, stop, close),
  :class:`LaserProtocol` (a table row), the shared pyserial plumbing;
* :mod:`~mcsmatch.devices.protocols`: :data:`PROTOCOLS`, the table that capture, the emulator
  servers and the CLI read; :func:`register_protocol` adds a laser from outside;
* :mod:`~mcsmatch.devices.emulation` and :mod:`~mcsmatch.devices.pty`: what the emulators share
  (scan sources, faults) and the pseudo-terminal / TCP servers that serve them;
* :mod:`~mcsmatch.devices.capture`: :func:`capture`, recording to a CARMEN log.

See ``docs/devices.md`` for connecting real devices and for adding a laser.
"""

from __future__ import annotations

from . import hokuyo, sick  # noqa: F401 - the protocol packages, as attributes
from .base import LaserProtocol, LaserReader, ReaderStats, SerialReader, open_port
from .capture import CaptureStats, CaptureWriteError, OdometryFile, ProcessWorker, capture
from .emulation import Faults, SimulatedScans
from .hokuyo import HokuyoURG, HokuyoURGEmulator
from .protocols import PROTOCOLS, get_protocol, open_reader, protocol_names, register_protocol
from .pty import PtyServer, TcpServer, run_emulator
from .sick import SickLMS2xx, SickLMSEmulator

__all__ = [
    "capture",
    "CaptureStats",
    "CaptureWriteError",
    "OdometryFile",
    "ProcessWorker",
    "run_emulator",
    "Faults",
    "SickLMSEmulator",
    "HokuyoURGEmulator",
    "SimulatedScans",
    "PtyServer",
    "TcpServer",
    "SickLMS2xx",
    "HokuyoURG",
    "LaserReader",
    "LaserProtocol",
    "SerialReader",
    "ReaderStats",
    "PROTOCOLS",
    "register_protocol",
    "get_protocol",
    "protocol_names",
    "open_port",
    "open_reader",
]
