"""The device emulators and their shared machinery, under one name.

The emulators live with their protocols (:mod:`mcsmatch.devices.sick.emulator`,
:mod:`mcsmatch.devices.hokuyo.emulator`), the shared parts in :mod:`mcsmatch.devices.emulation`;
this module gathers them for callers that want "the emulators" (``from
mcsmatch.devices.emulators import SickLMSEmulator``).
"""

from __future__ import annotations

from .emulation import (
    FaultInjector,
    Faults,
    Outgoing,
    ScanSource,
    SentScan,
    SimulatedScans,
    default_source,
)
from .hokuyo.emulator import HokuyoURGEmulator
from .sick.emulator import SickLMSEmulator

__all__ = [
    "Faults",
    "Outgoing",
    "SentScan",
    "ScanSource",
    "SimulatedScans",
    "SickLMSEmulator",
    "HokuyoURGEmulator",
    "FaultInjector",
    "default_source",
]
