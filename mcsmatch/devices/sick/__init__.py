"""SICK LMS 200/211/220/221/291 (LMS2xx): the binary telegram protocol, a reader, an emulator.

One protocol, one package (PROTOCOLS.md Part 1):

* :mod:`~mcsmatch.devices.sick.wire`: pure code over bytes (CRC, framing with
  resynchronisation, commands, measured-value decoding); its names are re-exported here, so
  ``from mcsmatch.devices import sick; sick.crc16(...)`` works;
* :mod:`~mcsmatch.devices.sick.reader`: :class:`SickLMS2xx`, a
  :class:`~mcsmatch.devices.base.LaserReader` on a pyserial port;
* :mod:`~mcsmatch.devices.sick.emulator`: :class:`SickLMSEmulator`;
* :data:`PROTOCOL`: this package's entry in the table of :mod:`mcsmatch.devices.protocols`.
"""

from __future__ import annotations

from ..base import LaserProtocol
from .emulator import SickLMSEmulator, make_emulator
from .reader import SickLMS2xx
from .wire import *  # noqa: F403 - the wire protocol is this package's namespace
from .wire import __all__ as _wire_all

#: The table entry: CARMEN ``laser_type`` 0 is SICK_LMS (PROTOCOLS.md §3.1).
PROTOCOL = LaserProtocol(
    name="sick",
    description="SICK LMS2xx binary telegrams over RS-232/RS-422 (9600-500000 baud)",
    reader=SickLMS2xx,
    emulator=make_emulator,
    laser_type=0,
    connect_options=("variant", "units", "candidates"),
    capture_defaults={"variant": "auto"},
    tcp=False,
    baud_rates=tuple(sorted(BAUD_RATES)),  # noqa: F405 - from .wire
)

__all__ = [*_wire_all, "SickLMS2xx", "SickLMSEmulator", "make_emulator", "PROTOCOL"]
