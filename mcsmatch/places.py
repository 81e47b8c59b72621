"""Deprecated home of the topological map and recognition: use :mod:`mcsmatch.recognition`.

Every public name of the former ``places`` module is re-exported from its new module, so
``from mcsmatch.places import TopologicalMap`` keeps working. ``Gate`` is now the gate strategy
class; the gate *names* are :data:`~mcsmatch.recognition.GATES` (``GateName`` for annotations).
"""

from __future__ import annotations

from .recognition import (  # noqa: F401
    GATES,
    MAP_FORMAT,
    MAP_VERSION,
    Distinctiveness,
    Edge,
    Gate,
    GateName,
    OdometryAnchor,
    Place,
    PlaceMatch,
    Recogniser,
    TopologicalMap,
    choose_places,
    choose_places_evenly,
    distinctiveness,
    information_matrix,
    match_places,
    mutual_validation,
    path_lengths,
    predicted_pose,
    recognise_run,
)

__all__ = ["MAP_FORMAT", "MAP_VERSION", "Place", "Edge", "TopologicalMap", "Distinctiveness",
           "PlaceMatch", "Gate", "GateName", "GATES", "distinctiveness", "information_matrix",
           "path_lengths", "choose_places_evenly", "choose_places", "predicted_pose",
           "match_places", "mutual_validation", "OdometryAnchor", "recognise_run", "Recogniser"]
