"""Figures of object detection (issue 11 item 5): both precision-recall curves visible, no
legend warning on a run with nothing to plot."""

from __future__ import annotations

import warnings

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from mcsmatch.detection import DetectionEvaluation, plot_precision_recall  # noqa: E402


def _evaluation(scores_outcomes, n_objects=4) -> DetectionEvaluation:
    dets = [{"scan": 0, "model": "bin", "score": s, "outcome": o} for s, o in scores_outcomes]
    truth = [{"scan": 0, "object": i, "model": "bin", "beams": 20, "distance": 2.0,
              "score": None} for i in range(n_objects)]
    return DetectionEvaluation(detections=dets, truth=truth, min_beams=10, threshold=8.0,
                               n_scans=1)


def test_tracked_curve_equal_to_the_per_scan_one_stays_visible_on_top_of_it():
    same = [(30.0, "tp"), (20.0, "tp"), (12.0, "fp"), (10.0, "tp")]
    ev = _evaluation(same)
    fig, ax = plt.subplots()
    plot_precision_recall(ax, ev, tracked=_evaluation(same))
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    per_scan = next(ln for k, ln in lines.items() if k.startswith("per scan, over"))
    tracked = next(ln for k, ln in lines.items() if k.startswith("tracked over"))
    # the same points, drawn so that both show: the tracked line thinner, on top, with another
    # line style and marker
    assert list(per_scan.get_xdata()) == list(tracked.get_xdata())
    assert tracked.get_zorder() > per_scan.get_zorder()
    assert tracked.get_linewidth() < per_scan.get_linewidth()
    assert tracked.get_linestyle() != per_scan.get_linestyle()
    assert tracked.get_marker() not in (None, "None", "", per_scan.get_marker())
    assert per_scan.get_marker() not in (None, "None", "")
    assert ax.get_legend() is not None
    plt.close(fig)


def test_a_run_with_nothing_scored_draws_no_legend_and_no_warning():
    ev = _evaluation([], n_objects=0)
    fig, ax = plt.subplots()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # matplotlib's "No artists with labels" is a UserWarning
        plot_precision_recall(ax, ev, tracked=_evaluation([], n_objects=0))
    assert ax.get_legend() is None
    plt.close(fig)
