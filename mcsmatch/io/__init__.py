"""Log readers and writers: CARMEN logs and the ACFR Victoria Park data set.

The readers are the edge of the pipeline ``scan -> features -> matcher -> pose -> place
decision``: they turn files into :class:`~mcsmatch.scan.Scan` objects (metres, radians) and, for
Victoria Park, ready-made :class:`~mcsmatch.features.FeatureSet` tree detections.
"""

from __future__ import annotations

from .carmen import CarmenLog, CarmenWriter, iter_carmen, read_carmen, write_carmen
from .victoria_park import VehicleModel, VictoriaPark, read_victoria_park

__all__ = [
    "CarmenLog",
    "CarmenWriter",
    "read_carmen",
    "iter_carmen",
    "write_carmen",
    "VictoriaPark",
    "VehicleModel",
    "read_victoria_park",
]
