"""Live capture from 2D lasers: SICK LMS2xx and Hokuyo SCIP 2.0, emulators, recording.

Layers, from the wire up (PROTOCOLS.md Parts 1-3):

* :mod:`~mcsmatch.devices.sick`, :mod:`~mcsmatch.devices.hokuyo`: pure protocol code over
  bytes (CRC / check characters, framing with resynchronisation, encodings, decoding);
* :mod:`~mcsmatch.devices.readers`: :class:`SickLMS2xx` and :class:`HokuyoURG` on pyserial ports
  (``serial.serial_for_url``: device paths, ``socket://``, ``loop://``, ``spy://``);
* :mod:`~mcsmatch.devices.emulators` and :mod:`~mcsmatch.devices.pty`: faithful emulators
  rendering the simulator's corridor, served over a pseudo-terminal or TCP, with faults;
* :mod:`~mcsmatch.devices.capture`: :func:`capture`, recording to a CARMEN log.

See ``docs/devices.md`` for connecting real devices.
"""

from __future__ import annotations

from .capture import CaptureStats, capture
from .emulators import Faults, HokuyoURGEmulator, SickLMSEmulator, SimulatedScans
from .pty import PtyServer, TcpServer, run_emulator
from .readers import HokuyoURG, ReaderStats, SickLMS2xx, open_port, open_reader

__all__ = [
    "capture",
    "CaptureStats",
    "run_emulator",
    "Faults",
    "SickLMSEmulator",
    "HokuyoURGEmulator",
    "SimulatedScans",
    "PtyServer",
    "TcpServer",
    "SickLMS2xx",
    "HokuyoURG",
    "ReaderStats",
    "open_port",
    "open_reader",
]
