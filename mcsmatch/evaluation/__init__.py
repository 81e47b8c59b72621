"""Place recognition evaluated against ground truth along a run (§6 of Bailey et al.).

The paper matched every scan of a run against six places and judged each match by the corrected
(SLAM) poses. This package does the same for any run whose scans carry ``true_pose`` (CARMEN
corrected logs, the simulator), for any registered matcher, one job per module:

* :mod:`~mcsmatch.evaluation.records`: judging one match (:func:`label_match`) and its
  :class:`MatchRecord` (a row of ``matches.csv``);
* :mod:`~mcsmatch.evaluation.metrics`: :class:`Evaluation`, precision, recall at a radius, the
  false-match rate by features matched (Figure 12), precision-recall over ``N``, recall versus
  distance, the Figure 10/11 discrepancies, timings, the JSON summary;
* :mod:`~mcsmatch.evaluation.run`: :func:`evaluate_run` (features once per scan, chunks of scans
  over an optional executor, one :class:`~mcsmatch.recognition.Recogniser` per matcher);
* :mod:`~mcsmatch.evaluation.results`: :func:`write_results` (CSV, JSON, configuration);
* :mod:`~mcsmatch.evaluation.figures` and :mod:`~mcsmatch.evaluation.plots`: the figures (imported
  only when written: matplotlib is not needed to evaluate);
* :mod:`~mcsmatch.evaluation.bench`: the synthetic speed and false-match harness.

Dependencies point one way: records <- metrics <- run, results <- figures <- plots; nothing here
imports :mod:`mcsmatch.plotting_eval` (a re-export of :mod:`~mcsmatch.evaluation.plots`).
"""

from __future__ import annotations

from .bench import bench_matchers, bench_table, write_bench
from .metrics import Evaluation
from .records import TRUE_GATE, MatchRecord, label_match
from .results import write_results
from .run import evaluate_run, extract_all, resolve_matchers

__all__ = [
    "TRUE_GATE",
    "MatchRecord",
    "Evaluation",
    "label_match",
    "resolve_matchers",
    "extract_all",
    "evaluate_run",
    "write_results",
    "bench_matchers",
    "write_bench",
    "bench_table",
]
