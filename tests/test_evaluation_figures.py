"""The evaluation figures say what they show: Figure 10/11 populations and overflow, axis labels,
integer ticks, labels that do not overlap, curves that stay visible, the world under the map."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
from matplotlib.figure import Figure

from mcsmatch.evaluation import Evaluation, MatchRecord
from mcsmatch.evaluation import plots as pe
from mcsmatch.features import FeatureSet
from mcsmatch.geometry import Pose2D
from mcsmatch.recognition import Place, TopologicalMap
from mcsmatch.scan import Scan

_BASE = MatchRecord(
    matcher="m", scan=0, place="p0", place_scan=0, n_scan_features=10, n_place_features=10,
    n_matched=5, has_pose=True, candidate=True, accepted=False, gate_ok=False, label="false",
    x=0.0, y=0.0, theta=0.0, pred_x=0.0, pred_y=0.0, pred_theta=0.0, true_x=0.0, true_y=0.0,
    true_theta=0.0, true_distance=0.0, error_distance=0.0, error_angle=0.0, gate_distance=0.0,
    gate_angle=0.0, match_ms=1.0, optimal=True, reason="")


def _evaluation(records, name="m", pairs=()):
    pairs = list(pairs)
    return Evaluation(
        name, tuple(records), np.array([p[0] for p in pairs], dtype=np.int64),
        np.zeros(len(pairs), dtype=np.int64), np.array([p[1] for p in pairs], float),
        np.zeros(len(pairs)), ("p0",), 10, 3, "odometry")


def _rec(d, a=0.0, label="false", n=5, **kw):
    return dataclasses.replace(_BASE, gate_distance=d, gate_angle=a, label=label, n_matched=n,
                               **kw)


def _bar_total(ax) -> float:
    """Sum of the stacked histogram bars (each patch's height is its own count)."""
    return float(sum(p.get_height() for c in ax.containers for p in c.patches))


def _draw(fig: Figure):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return canvas.get_renderer()


def _overlaps(texts, renderer) -> list[tuple[str, str]]:
    boxes = [(t.get_text(), t.get_window_extent(renderer)) for t in texts if t.get_text()]
    return [(a, b) for (a, ba), (b, bb) in itertools.combinations(boxes, 2) if ba.overlaps(bb)]


def test_figure11_counts_every_candidate_with_an_overflow_bin():
    far = [30.0, 45.0, 120.0]
    recs = [_rec(d) for d in [0.5, 1.0, 3.3, 7.9, 19.95] + far] + [_rec(0.1)]
    ev = _evaluation(recs)
    fig = Figure()
    ax = fig.subplots()
    pe.plot_discrepancy_histogram(ax, ev, inside=False)
    assert _bar_total(ax) == 8  # every candidate outside the gate, the far ones too
    title = ax.get_title()
    assert "8 candidates outside the 0.4 m, 0.1 rad gate" in title
    assert "3 beyond 20 m in the last bin" in title
    assert any(t.get_text().startswith("> 20 m") for t in ax.texts)
    assert ax.get_xlim()[1] >= 20.25
    # nothing beyond the cut: no overflow bin, no note
    fig2 = Figure()
    ax2 = fig2.subplots()
    pe.plot_discrepancy_histogram(ax2, _evaluation([_rec(d) for d in (0.5, 2.0, 4.0)]),
                                  inside=False)
    assert _bar_total(ax2) == 3 and "beyond" not in ax2.get_title() and not ax2.texts


def test_figure10_is_inside_both_gate_limits_and_figure11_has_the_rest():
    recs = [_rec(0.1, 0.02, "true", accepted=True, gate_ok=True),
            _rec(0.3, 0.05, "true", accepted=True, gate_ok=True),
            _rec(0.2, 0.30, "false"),      # close in distance, turned: outside the gate
            _rec(2.0, 0.01, "false")]
    ev = _evaluation(recs)
    fig = Figure()
    ax10, ax11 = fig.subplots(1, 2)
    pe.plot_discrepancy_histogram(ax10, ev, inside=True)
    pe.plot_discrepancy_histogram(ax11, ev, inside=False)
    assert _bar_total(ax10) == 2 and _bar_total(ax11) == 2
    labels10 = [t.get_text() for t in ax10.get_legend().get_texts()]
    assert "false (0)" in labels10 and "true (2)" in labels10
    assert "inside the 0.4 m, 0.1 rad gate" in ax10.get_title()
    # inside the gate with N = 3 and the odometry gate is exactly the accepted matches
    d, a, _ = ev.pose_discrepancies()
    assert int(((d <= 0.4) & (a <= 0.1)).sum()) == sum(r.accepted for r in recs)


def test_figure12_integer_ticks_and_readable_labels_that_do_not_overlap():
    rng = np.random.default_rng(0)
    evs = []
    for name in ("mcs", "triad"):
        recs = [_rec(0.1, label="false" if rng.random() < 2.0 / n else "true", n=n)
                for n in range(3, 21) for _ in range(int(rng.integers(50, 1500) // n))]
        evs.append(_evaluation(recs, name))
    fig = Figure(figsize=(6, 3.8))
    ax = fig.subplots()
    pe.plot_false_rate_by_features(ax, evs)
    fig.tight_layout()
    renderer = _draw(fig)
    ticks = ax.get_xticks()
    assert len(ticks) and all(float(t).is_integer() for t in ticks)
    assert set(range(3, 21)) <= {int(t) for t in ticks}
    counts = [t for t in ax.texts]
    assert len(counts) == 2 * 18 and all(t.get_fontsize() >= 7 for t in counts)
    assert _overlaps(counts, renderer) == []


def _pr_evaluation(name, shift, n_pairs=40):
    """Records whose precision/recall over N move little between thresholds (crowded labels)."""
    recs, pairs = [], [(i, 0.5) for i in range(n_pairs)]
    for i in range(n_pairs):
        n = 3 + (i % 13)
        recs.append(_rec(0.1, label="true", n=n, scan=i, accepted=True, gate_ok=True))
        if i % (3 + shift) == 0:
            recs.append(_rec(0.1, label="false", n=3 + (i % 4), scan=i, place="p0",
                             accepted=True, gate_ok=True))
    return _evaluation(recs, name, pairs)


def test_precision_recall_labels_do_not_overlap_and_every_curve_shows():
    evs = [_pr_evaluation("mcs", 0), _pr_evaluation("triad", 0)]  # identical curves
    fig = Figure(figsize=(5.5, 4.2))
    ax = fig.subplots()
    pe.plot_precision_recall(ax, evs)
    fig.tight_layout()
    renderer = _draw(fig)
    assert _overlaps(ax.texts, renderer) == []
    assert {t.get_text() for t in ax.texts} >= {"N=3"}
    lines = [ln for ln in ax.get_lines() if ln.get_label() in ("mcs", "triad")]
    mcs, triad = sorted(lines, key=lambda ln: ln.get_label())
    # the same points: the first curve is drawn on top, the second hollow and dashed
    assert np.allclose(mcs.get_xydata(), triad.get_xydata(), equal_nan=True)
    assert mcs.get_zorder() > triad.get_zorder()
    assert triad.get_linestyle() != mcs.get_linestyle() and triad.get_marker() != mcs.get_marker()
    assert triad.get_markerfacecolor() == "none"


def _square_run():
    f = FeatureSet.from_points([[1.0, 0.0], [0.0, 1.0], [2.0, 2.0]])
    scans = [Scan.from_fov([2.0, 3.0, 4.0], fov=np.pi, true_pose=Pose2D(float(i), 0.0, 0.0),
                           index=i) for i in range(20)]
    tmap = TopologicalMap((Place("p0", 2, f, true_pose=Pose2D(2.0, 0.0, 0.0)),))
    return scans, tmap


def test_map_draws_the_world_walls_or_the_scans_at_their_poses():
    scans, tmap = _square_run()

    class World:
        walls = np.array([[[0.0, -3.0], [20.0, -3.0]], [[0.0, 3.0], [20.0, 3.0]],
                          [[20.0, -3.0], [20.0, 3.0]]])
        circles = np.array([[5.0, 1.0, 0.1]])

    fig = Figure()
    ax = fig.subplots()
    pe.plot_map(ax, tmap, scans, world=World())
    walls = [ln for ln in ax.get_lines() if ln.get_color() == "0.25"]
    assert len(walls) == 3
    assert any(p.get_label() == "poles, columns" for p in ax.patches)
    # a real log: the returns of the scans drawn at their (corrected) poses
    fig = Figure()
    ax = fig.subplots()
    pe.plot_map(ax, tmap, scans)
    (cloud,) = [c for c in ax.collections if c.get_label() == "scans at their poses"]
    pts = cloud.get_offsets()
    assert len(pts) == 20 * 3
    first = scans[5].true_pose.apply(scans[5].points())
    assert any(np.allclose(first[0], p) for p in pts)


def test_figure7_has_axis_labels():
    scans, tmap = _square_run()
    recs = [_rec(0.1, label="true", scan=i, accepted=True, gate_ok=True) for i in (4, 6)]
    fig = Figure()
    ax = fig.subplots()
    pe.plot_place_recognitions(ax, _evaluation(recs), tmap, scans, "p0")
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"


@pytest.mark.parametrize("inside", [True, False])
def test_empty_evaluation_figures_are_defined(inside):
    fig = Figure()
    ax = fig.subplots()
    pe.plot_discrepancy_histogram(ax, _evaluation([]), inside=inside)
    assert _bar_total(ax) == 0 and "0 candidates" in ax.get_title()


def test_precision_recall_by_score_figure():
    recs = [_rec(0.1, label="true", scan=i, accepted=True, gate_ok=True, score=1.0 + 0.01 * i)
            for i in range(10)]
    recs += [_rec(5.0, label="false", scan=i, accepted=True, gate_ok=True, score=0.2 + 0.1 * i)
             for i in range(8)]
    ev = _evaluation(recs, pairs=[(i, 0.5) for i in range(10)])
    rows = ev.precision_recall_by_score([0.0, 0.95, 1.2])
    assert [r["accepted"] for r in rows] == [18, 10 + 0, 0]
    assert rows[1]["precision"] == 1.0 and rows[1]["recall_at_1m"] == 1.0
    fig = Figure()
    ax = fig.subplots()
    pe.plot_precision_recall_by_score(ax, [ev], mark=1.0)
    assert len(ax.get_lines()) == 4  # precision, recall, the 0.99 line, the mark
    assert ax.get_xlabel().startswith("sensor-model score threshold")
