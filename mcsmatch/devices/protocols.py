"""The table of laser protocols: the one place that maps a protocol name to its code.

:func:`~mcsmatch.devices.capture.capture`, the emulator servers (:mod:`mcsmatch.devices.pty`)
and the CLI choices (``mcsmatch capture --protocol``, ``mcsmatch emulate KIND``) all read
:data:`PROTOCOLS`. Adding a laser takes one new module (or package) defining its reader, its
emulator and a :class:`~mcsmatch.devices.base.LaserProtocol`, and one line in the table below;
code outside the tree calls :func:`register_protocol` instead (``tests/test_devices_protocols.py``
adds a toy laser that way and captures from it through the CLI).
"""

from __future__ import annotations

from ..errors import DeviceError
from . import hokuyo, sick
from .base import LaserProtocol, LaserReader

__all__ = ["PROTOCOLS", "register_protocol", "get_protocol", "protocol_names", "open_reader"]

#: Protocol name -> its table entry, in the order the CLI lists them.
PROTOCOLS: dict[str, LaserProtocol] = {
    "sick": sick.PROTOCOL,
    "hokuyo": hokuyo.PROTOCOL,
}


def register_protocol(entry: LaserProtocol, *, replace: bool = False) -> LaserProtocol:
    """Add ``entry`` to :data:`PROTOCOLS` (for lasers defined outside this package).

    Raises
    ------
    TypeError
        ``entry`` is not a :class:`~mcsmatch.devices.base.LaserProtocol`.
    ValueError
        The name is taken and ``replace`` is false.
    """
    if not isinstance(entry, LaserProtocol):
        raise TypeError(f"register_protocol needs a LaserProtocol, got {type(entry).__name__}")
    if entry.name in PROTOCOLS and not replace:
        raise ValueError(f"protocol {entry.name!r} is already registered")
    PROTOCOLS[entry.name] = entry
    return entry


def get_protocol(name: str) -> LaserProtocol:
    """The entry for ``name`` (case-insensitive).

    Raises
    ------
    DeviceError
        Unknown name; the message lists the known ones.
    """
    entry = PROTOCOLS.get(str(name).lower())
    if entry is None:
        raise DeviceError(f"unknown laser protocol {name!r}; known: {', '.join(PROTOCOLS)}")
    return entry


def protocol_names() -> list[str]:
    """The registered names, in table order (the CLI's choices)."""
    return list(PROTOCOLS)


def open_reader(protocol: str, port, **kwargs) -> LaserReader:
    """The reader of ``protocol`` on ``port`` (a URL/path or an open pyserial port).

    ``kwargs`` go to the reader's constructor (``timeout=...``). Raises DeviceError for an
    unknown protocol, naming the known ones.
    """
    return get_protocol(protocol).reader(port, **kwargs)
