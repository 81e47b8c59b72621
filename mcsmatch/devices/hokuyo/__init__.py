"""Hokuyo URG-04LX family, SCIP 2.0: the protocol, a reader, an emulator.

One protocol, one package (PROTOCOLS.md Part 2):

* :mod:`~mcsmatch.devices.hokuyo.wire`: pure code over bytes (check characters, encodings,
  replies, scan decoding); its names are re-exported here (``from mcsmatch.devices import
  hokuyo as scip; scip.decode_value(...)``);
* :mod:`~mcsmatch.devices.hokuyo.reader`: :class:`HokuyoURG`, a
  :class:`~mcsmatch.devices.base.LaserReader` on USB, RS-232 or TCP;
* :mod:`~mcsmatch.devices.hokuyo.emulator`: :class:`HokuyoURGEmulator`;
* :data:`PROTOCOL`: this package's entry in the table of :mod:`mcsmatch.devices.protocols`.
"""

from __future__ import annotations

from ..base import LaserProtocol
from .emulator import HokuyoURGEmulator, make_emulator
from .reader import HokuyoURG
from .wire import *  # noqa: F403 - the wire protocol is this package's namespace
from .wire import __all__ as _wire_all

#: The table entry: CARMEN ``laser_type`` 2 is HOKUYO_URG (PROTOCOLS.md §3.1).
PROTOCOL = LaserProtocol(
    name="hokuyo",
    description="Hokuyo SCIP 2.0 (URG-04LX family) over USB, RS-232 or TCP (port 10940)",
    reader=HokuyoURG,
    emulator=make_emulator,
    laser_type=2,
    connect_options=("baudrates",),
    tcp=True,
    baud_rates=BAUD_RATES,  # noqa: F405 - from .wire
)

__all__ = [*_wire_all, "HokuyoURG", "HokuyoURGEmulator", "make_emulator", "PROTOCOL"]
