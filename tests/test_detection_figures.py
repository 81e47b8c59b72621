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


def _near_one(n_tp: int, fps_at: tuple[int, ...], n_objects: int) -> DetectionEvaluation:
    """``n_tp`` true detections scoring 100, 99, ... with a false positive after the k-th of
    them for each k of ``fps_at``: precision from 1 down to about 1 - len(fps_at) / n_tp."""
    out, score = [], 100.0
    for k in range(n_tp):
        out.append((score, "tp"))
        score -= 1.0
        if k + 1 in fps_at:
            out.append((score, "fp"))
            score -= 1.0
    return _evaluation(out, n_objects=n_objects)


def test_the_zoom_holds_every_point_where_the_curves_leave_precision_one():
    from mcsmatch.detection import precision_recall_zoom

    # per scan: the first false positive after 85 of 100 objects; tracked: after 97
    per_scan, tracked = _near_one(96, (85, 90, 94), 100), _near_one(99, (97,), 100)
    lo, hi, plo, phi = precision_recall_zoom(per_scan, tracked)
    for ev in (per_scan, tracked):
        s = ev.summary()
        assert lo < s["recall_at_zero_fp"] < hi
        for c in ev.curve():
            if c["precision"] < 1.0:
                assert lo <= c["recall"] <= hi and plo < c["precision"] < phi
    assert phi > 1.0
    # the strip the curves differ in (precision 0.97-1) fills the panel: on the 0-1 axes it is
    # 3 % of the height, here more than half of it
    low = min(c["precision"] for ev in (per_scan, tracked) for c in ev.curve())
    assert (1.0 - low) / (phi - plo) > 0.5
    assert hi - lo < 0.25


def test_the_zoom_without_a_false_positive_and_with_nothing_scored():
    from mcsmatch.detection import precision_recall_zoom

    clean = _near_one(40, (), 50)
    lo, hi, plo, phi = precision_recall_zoom(clean)
    assert lo < 0.8 < hi and plo < 1.0 < phi and phi - plo <= 0.01
    assert precision_recall_zoom(_evaluation([], n_objects=0)) is None


def test_the_zoomed_panel_shows_only_the_region_and_the_whole_one_marks_it():
    from mcsmatch.detection import mark_zoom, precision_recall_zoom

    per_scan, tracked = _near_one(96, (85, 90, 94), 100), _near_one(99, (97,), 100)
    zoom = precision_recall_zoom(per_scan, tracked)
    fig, (ax, az) = plt.subplots(1, 2)
    plot_precision_recall(ax, per_scan, tracked=tracked)
    mark_zoom(ax, zoom)
    plot_precision_recall(az, per_scan, tracked=tracked, zoom=zoom)
    assert ax.get_xlim() == (0, 1.02) and ax.get_ylim() == (0, 1.02)
    assert az.get_xlim() == zoom[:2] and az.get_ylim() == zoom[2:]
    assert az.get_legend() is None and ax.get_legend() is not None
    (box,) = ax.patches
    assert box.get_xy() == (zoom[0], zoom[2]) and box.get_height() == zoom[3] - zoom[2]
    # every point of both curves is a marker in the zoomed panel
    for ln in az.get_lines()[:2]:
        assert ln.get_markevery() == 1
    plt.close(fig)
