"""Laying out and saving the evaluation figures (PNG) of :func:`mcsmatch.evaluation.write_results`.

Figures are built with :class:`matplotlib.figure.Figure` directly, not ``pyplot``: nothing is
shown, no backend is selected and no global figure state is touched (PNG files are rendered by
matplotlib's Agg canvas whatever backend the caller's process uses).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ..recognition import TopologicalMap
from ..scan import Scan
from . import plots as pe
from .metrics import Evaluation

__all__ = ["write_figures", "save_figure"]


def save_figure(fig: Figure, path: Path, *, dpi: int = 100) -> Path:
    """``tight_layout`` and write ``fig`` to ``path`` (format from the suffix)."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    return path


def write_figures(evaluations: Mapping[str, Evaluation], out: Path, *, against: str = "auto",
                  tmap: TopologicalMap | None = None, scans: Sequence[Scan] | None = None,
                  world: Any = None) -> dict[str, Path]:
    """Write ``fig10_within_gate.png``, ``fig11_outside_gate.png``,
    ``fig12_false_vs_features.png``, ``precision_recall.png``, ``recall_vs_distance.png``,
    ``precision_recall_score.png`` (when the matches were scored) and,
    given ``tmap`` and ``scans``, ``map.png`` (Figure 5) and ``fig7_place_recognitions.png``
    (Figure 7, the most often recognised place) into ``out``. ``world`` (walls and circles, e.g.
    the simulator's) is drawn under the map; without it, the scans at their poses are.

    ``against`` chooses the discrepancy of Figures 10-11: ``"predicted"`` (odometry, as in the
    paper), ``"truth"``, or ``"auto"`` (predicted when the records have predictions). Returns the
    files by short name (the file name without ``.png``).
    """
    out = Path(out)
    evs = list(evaluations.values())
    if against == "auto":
        has_pred = any(np.isfinite(e.column("gate_distance")).any() for e in evs if e.records)
        against = "predicted" if has_pred else "truth"
    written: dict[str, Path] = {}
    k = len(evs)

    def save(fig: Figure, name: str) -> None:
        written[name.rsplit(".", 1)[0]] = save_figure(fig, out / name)

    for name, inside in (("fig10_within_gate.png", True), ("fig11_outside_gate.png", False)):
        fig = Figure(figsize=(4.5 * k, 3.6))
        axes = fig.subplots(1, k, squeeze=False)
        for ax, e in zip(axes[0], evs):
            pe.plot_discrepancy_histogram(ax, e, inside=inside, against=against)
        save(fig, name)
    fig = Figure(figsize=(6, 3.8))
    pe.plot_false_rate_by_features(fig.subplots(), evs)
    save(fig, "fig12_false_vs_features.png")
    fig = Figure(figsize=(5.5, 4.2))
    pe.plot_precision_recall(fig.subplots(), evs)
    save(fig, "precision_recall.png")
    fig = Figure(figsize=(6, 3.8))
    pe.plot_recall_vs_distance(fig.subplots(), evs)
    save(fig, "recall_vs_distance.png")
    scored = [e for e in evs if e.records and np.isfinite(e.column("score")).any()]
    if scored:
        fig = Figure(figsize=(6, 4))
        pe.plot_precision_recall_by_score(fig.subplots(), scored, mark=scored[0].min_score)
        save(fig, "precision_recall_score.png")
    if tmap is not None and scans is not None:
        fig = Figure(figsize=(7, 6))
        pe.plot_map(fig.subplots(), tmap, scans, world=world)
        save(fig, "map.png")
        # Figure 7: where the most often recognised place was recognised from, per matcher
        fig = Figure(figsize=(5.5 * k, 5))
        axes = fig.subplots(1, k, squeeze=False)
        for ax, e in zip(axes[0], evs):
            counts: dict[str, int] = {}
            for r in e.records:
                if r.accepted and r.label == "true":
                    counts[r.place] = counts.get(r.place, 0) + 1
            if counts:
                pe.plot_place_recognitions(ax, e, tmap, scans, max(counts, key=counts.get))
            else:
                ax.set_title(f"{e.matcher}: no true recognition to show", fontsize=9)
        save(fig, "fig7_place_recognitions.png")
    return written
