"""The evaluation figures, now :mod:`mcsmatch.evaluation.plots` (re-exported here unchanged)."""

from __future__ import annotations

from .evaluation.plots import (  # noqa: F401
    plot_bench_false,
    plot_bench_speed,
    plot_discrepancy_histogram,
    plot_false_rate_by_features,
    plot_map,
    plot_place_recognitions,
    plot_precision_recall,
    plot_precision_recall_by_score,
    plot_recall_vs_distance,
)

__all__ = ["plot_discrepancy_histogram", "plot_false_rate_by_features", "plot_precision_recall",
           "plot_recall_vs_distance", "plot_map", "plot_place_recognitions", "plot_bench_speed",
           "plot_bench_false", "plot_precision_recall_by_score"]
