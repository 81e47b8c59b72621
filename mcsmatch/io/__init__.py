"""Scan sources: log readers and writers behind one entry point, :func:`open_scans`.

The readers are the edge of the pipeline ``scan -> features -> matcher -> pose -> place
decision``: they turn files into :class:`~mcsmatch.scan.Scan` objects (metres, radians) and, for
Victoria Park, ready-made :class:`~mcsmatch.features.FeatureSet` tree detections.
:func:`open_scans` picks the reader by scheme, suffix or content (:mod:`mcsmatch.io.sources`);
a new format is one new module registering an opener plus one import line below.
"""

from __future__ import annotations

# the built-in sources register themselves on import (one line per source)
from .carmen import CarmenLog, CarmenWriter, iter_carmen, read_carmen, write_carmen  # noqa: I001
from .rosbag import BagLog, read_bag, write_bag
from .sources import (
    SOURCES,
    SourceError,
    open_scans,
    register_source,
    resolve_source,
    source_formats,
)
from .trajectory import read_tum, write_tum
from .victoria_park import VehicleModel, VictoriaPark, read_victoria_park

__all__ = [
    "open_scans",
    "register_source",
    "resolve_source",
    "source_formats",
    "SOURCES",
    "SourceError",
    "CarmenLog",
    "CarmenWriter",
    "read_carmen",
    "iter_carmen",
    "write_carmen",
    "VictoriaPark",
    "VehicleModel",
    "read_victoria_park",
    "BagLog",
    "read_bag",
    "write_bag",
    "read_tum",
    "write_tum",
]
