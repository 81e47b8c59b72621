"""Writing an evaluation's results: ``config.json``, ``summary.json``, ``matches.csv``,
``precision_recall.csv`` and (through :mod:`mcsmatch.evaluation.figures`) the figures."""

from __future__ import annotations

import csv
import json
import math
import os
import platform
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..recognition import TopologicalMap
from ..scan import Scan
from .metrics import Evaluation
from .records import FIELDS

__all__ = ["write_results", "write_json"]


def write_results(evaluations: Mapping[str, Evaluation], out_dir: str | os.PathLike,
                  config: Mapping[str, Any] | None = None, *, figures: bool = True,
                  against: str = "auto", tmap: TopologicalMap | None = None,
                  scans: Sequence[Scan] | None = None, world: Any = None) -> dict[str, Path]:
    """Write the figures, the CSV of every match, the JSON summary and the configuration.

    Files in ``out_dir`` (created): ``config.json`` (``config`` plus each evaluation's own
    configuration and the versions), ``summary.json`` (a list, one summary per matcher),
    ``matches.csv`` (every :class:`MatchRecord` of every matcher), ``precision_recall.csv``,
    and with ``figures``: ``fig10_within_gate.png``, ``fig11_outside_gate.png``,
    ``fig12_false_vs_features.png``, ``precision_recall.png``, ``recall_vs_distance.png``
    (matchers side by side) and, given ``tmap`` and ``scans``, ``map.png`` (Figure 5) and
    ``fig7_place_recognitions.png`` (Figure 7, the most often recognised place); ``world``
    (walls and circles, e.g. the simulator's ``World``) is drawn under the map, else the scans
    at their poses are.

    ``against`` chooses the discrepancy of Figures 10-11: ``"predicted"`` (odometry, as in the
    paper), ``"truth"``, or ``"auto"`` (predicted when the records have predictions).

    Returns
    -------
    dict of str to Path
        The files written, by short name.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    import numpy
    import scipy

    from .. import __version__

    cfg = {"config": _jsonable(dict(config or {})),
           "evaluations": {k: _jsonable(e.config) for k, e in evaluations.items()},
           "versions": {"mcsmatch": __version__, "numpy": numpy.__version__,
                        "scipy": scipy.__version__, "python": platform.python_version()},
           "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    written["config"] = write_json(out / "config.json", cfg)
    written["summary"] = write_json(out / "summary.json",
                                     [e.summary() for e in evaluations.values()])
    path = out / "matches.csv"
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(FIELDS)
        for e in evaluations.values():
            for r in e.records:
                w.writerow([_csv_value(getattr(r, f)) for f in FIELDS])
    written["matches"] = path
    path = out / "precision_recall.csv"
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = None
        for e in evaluations.values():
            for row in e.precision_recall():
                row = {"matcher": e.matcher, **row}
                if w is None:
                    w = csv.DictWriter(fh, fieldnames=list(row))
                    w.writeheader()
                w.writerow(row)
    written["precision_recall_csv"] = path
    if figures:
        from .figures import write_figures

        written.update(write_figures(evaluations, out, against=against, tmap=tmap, scans=scans,
                                     world=world))
    return written


def _csv_value(v: Any) -> Any:
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    return v


def _jsonable(v: Any) -> Any:
    return json.loads(json.dumps(v, default=str))


def write_json(path: Path, doc: Any) -> Path:
    text = json.dumps(_jsonable(doc), indent=2, allow_nan=False)  # fails before the file exists
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)
    return path

