"""Evaluation against ground truth: labelling, metrics on a synthetic run with a known answer,
executors (results independent of them), written results, the synthetic bench harness."""

from __future__ import annotations

import csv
import json
import math
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest

from mcsmatch import deadline_clock
from mcsmatch._deadline import clock_name
from mcsmatch.evaluation import (
    Evaluation,
    bench_matchers,
    evaluate_run,
    label_match,
    resolve_matchers,
    write_bench,
    write_results,
)
from mcsmatch.evaluation.run import run_tasks
from mcsmatch.features import FeatureSet
from mcsmatch.geometry import Pose2D
from mcsmatch.matching import get_matcher
from mcsmatch.places import TopologicalMap
from mcsmatch.scan import Scan


# ---- labelling -------------------------------------------------------------------------------
def test_label_true_false_and_unknown():
    place, scan = Pose2D(3.0, -1.0, 0.7), Pose2D(3.5, -0.2, 0.9)
    truth = place.inv() @ scan
    # a true match: within 0.4 m and 0.1 rad of the truth
    assert label_match(truth @ Pose2D(0.1, -0.1, 0.05), place, scan) is True
    # the paper's Figure 9: features mapped 1.8 m to the left -> pose 1.8 m off
    fig9 = Pose2D(truth.x, truth.y + 1.8, truth.theta)
    assert label_match(fig9, place, scan) is False
    # right position, wrong heading
    assert label_match(Pose2D(truth.x, truth.y, truth.theta + 0.15), place, scan) is False
    # just inside and just outside the 0.4 m gate; the gate is a parameter
    assert label_match(Pose2D(truth.x + 0.399, truth.y, truth.theta), place, scan) is True
    assert label_match(Pose2D(truth.x + 0.401, truth.y, truth.theta), place, scan) is False
    assert label_match(fig9, place, scan, gate_distance=2.0) is True
    # no ground truth, or no pose: unknown
    assert label_match(truth, None, scan) is None
    assert label_match(truth, place, None) is None
    assert label_match(None, place, scan) is None


# ---- a synthetic run with a known answer ------------------------------------------------------
def _features_at(world, T, rng, radius=7.0, sigma=0.02):
    local = T.inv().apply(world)
    keep = np.hypot(*local.T) < radius
    return FeatureSet.from_points(local[keep] + rng.normal(0, sigma, (int(keep.sum()), 2)))


@pytest.fixture(scope="module")
def run():
    """A loop (out and back along y = 0, then a repeat) in a random point world; odometry
    offset 0.6 m on the second half so the odometry gate rejects the return leg."""
    rng = np.random.default_rng(7)
    world = rng.uniform(-12, 12, (90, 2))
    xs = list(np.arange(-6.0, 6.0, 0.6)) * 2
    scans, feats = [], []
    for i, x in enumerate(xs):
        T = Pose2D(float(x), 0.0, 0.02 * (i % 5))
        odo = T if i < len(xs) // 2 else T @ Pose2D(0.0, 0.6, 0.0)
        scans.append(Scan.from_fov([1.0, 2.0, 3.0], true_pose=T, odometry=odo, index=i))
        feats.append(_features_at(world, T, rng))
    # a scan without ground truth
    scans[5] = Scan.from_fov([1.0, 2.0, 3.0], odometry=scans[5].odometry, index=5)
    tmap = TopologicalMap.from_run(scans, [2, 9, 15], features=feats)
    return scans, feats, tmap


def test_evaluate_counts_and_metrics_by_hand(run):
    scans, feats, tmap = run
    ev = evaluate_run(scans, tmap, "triad", gate="none", features=feats)["triad"]
    n, k = len(scans), len(tmap)
    assert len(ev.records) == n * k - k  # own scans excluded
    assert not any(r.scan == r.place_scan for r in ev.records)
    # recompute the headline numbers from the records by hand
    acc = [r for r in ev.records if r.accepted]
    true_acc = [r for r in acc if r.label == "true"]
    false_acc = [r for r in acc if r.label == "false"]
    s = ev.summary()
    assert s["accepted"] == len(acc) and s["true_accepted"] == len(true_acc)
    assert s["false_accepted"] == len(false_acc)
    assert s["unknown_accepted"] == sum(r.label == "unknown" for r in acc) >= 1  # scan 5
    assert s["precision"] == pytest.approx(len(true_acc) / (len(true_acc) + len(false_acc)))
    # recall at 1 m by brute force over every (scan, place) with ground truth
    seen = hit = 0
    hits = {(r.scan, r.place) for r in true_acc}
    for p in tmap.places:
        for i, sc in enumerate(scans):
            if i == p.scan_index or sc.true_pose is None:
                continue
            if (p.true_pose.inv() @ sc.true_pose).distance <= 1.0:
                seen += 1
                hit += (i, p.id) in hits
    assert s["pairs_seen_at_1m"] == seen > 0
    assert s["recall_at_1m"] == pytest.approx(hit / seen)
    # on this clean world the matcher finds the nearby places, and is right
    assert s["recall_at_1m"] > 0.9 and s["precision"] > 0.95
    for key in ("median_match_ms", "p95_match_ms"):
        assert s[key] > 0
    assert s["p95_match_ms"] >= s["median_match_ms"]
    json.dumps(s, allow_nan=False)


def test_recall_at_every_threshold_by_brute_force(run):
    """The vectorised pair lookup behind every recall figure, against sets of (scan, place)."""
    scans, feats, tmap = run
    ev = evaluate_run(scans, tmap, "triad", gate="none", features=feats)["triad"]
    seen = [(i, p.id) for p in tmap.places for i, sc in enumerate(scans)
            if i != p.scan_index and sc.true_pose is not None
            and (p.true_pose.inv() @ sc.true_pose).distance <= 2.0]
    recalls = []
    for n in range(3, 40, 3):
        hits = {(r.scan, r.place) for r in ev.records if r.label == "true" and r.has_pose
                and r.n_matched >= n and r.gate_ok and not r.chance}
        want = sum(pair in hits for pair in seen) / len(seen)
        assert ev.recall(2.0, n) == pytest.approx(want)
        recalls.append(want)
    assert recalls[0] > 0.5 and recalls[-1] < recalls[0]  # the thresholds change the answer


def test_odometry_gate_and_window(run):
    scans, feats, tmap = run
    none = evaluate_run(scans, tmap, "triad", gate="none", features=feats)["triad"]
    odo = evaluate_run(scans, tmap, "triad", gate="odometry", features=feats)["triad"]
    half = len(scans) // 2
    # the second half's odometry is 0.6 m off: the gate rejects its true matches
    assert any(r.accepted and r.scan >= half for r in none.records)
    assert not any(r.accepted and r.scan >= half and r.place_scan < half for r in odo.records)
    assert odo.recall(1.0) < none.recall(1.0)
    rec = next(r for r in odo.records if r.scan == 3 and r.place == "p0")
    assert rec.gate_distance == pytest.approx(
        math.hypot(rec.x - rec.pred_x, rec.y - rec.pred_y))
    # a 3 m window: far places are not tried, and their pairs count as missed, not dropped
    win = evaluate_run(scans, tmap, "triad", gate="none", window=3.0, features=feats)["triad"]
    assert len(win.records) < len(none.records)
    assert win.summary()["pairs_seen_at_2m"] == none.summary()["pairs_seen_at_2m"]


def test_threshold_curve_and_figure12_consistency(run):
    scans, feats, tmap = run
    ev = evaluate_run(scans, tmap, resolve_matchers("triad", min_matches=3), gate="none",
                      features=feats)["triad"]
    rows = ev.precision_recall(range(3, 10))
    assert rows[0]["accepted"] == ev.summary()["accepted"]  # N = 3 is the matcher's own N
    assert all(a["accepted"] >= b["accepted"] for a, b in zip(rows, rows[1:]))
    assert all(a["recall_at_1m"] >= b["recall_at_1m"] for a, b in zip(rows, rows[1:]))
    # a stricter matcher gives exactly the curve's point at its N
    strict = evaluate_run(scans, tmap, resolve_matchers("triad", min_matches=6), gate="none",
                          features=feats)["triad"]
    assert strict.summary()["accepted"] == rows[3]["accepted"]
    assert strict.summary()["recall_at_1m"] == pytest.approx(rows[3]["recall_at_1m"])
    fr = ev.false_rate_by_features()
    total = sum(c for c, _ in fr.values())
    labelled = sum(r.has_pose and r.n_matched >= 3 and r.label in ("true", "false")
                   for r in ev.records)
    assert total == labelled
    edges, rec, cnt = ev.recall_vs_distance([0.0, 1.0, 2.0, 4.0])
    assert cnt.sum() == int((ev.pair_distance < 4.0).sum()) and rec[0] >= rec[-1]


class _MapOnly:
    """An executor with only ``.map`` (like ``multiprocessing.Pool``)."""

    def map(self, fn, items):
        return [fn(x) for x in items]


def test_executor_tasks_run_on_the_callers_clock():
    # an executor's threads and processes do not inherit the caller's deadline clock; run_tasks
    # sends it with every task (without that, the pool's tasks would read the wall clock)
    for make in (lambda: ThreadPoolExecutor(max_workers=2),
                 lambda: ProcessPoolExecutor(max_workers=2)):
        with make() as ex, deadline_clock("cpu"):
            got = run_tasks(_clock_of_task, [0, 1, 2, 3], ex, lambda k: None)
        assert got == ["cpu"] * 4
    with deadline_clock("cpu"):
        assert run_tasks(_clock_of_task, [0, 1], _MapOnly(), lambda k: None) == ["cpu"] * 2


def _clock_of_task(_task: int) -> str:
    return clock_name()


def test_results_do_not_depend_on_the_executor(run):
    # the default triad (1 s limit) on the CPU clock: a loaded machine cannot cut a match in one
    # run and not in another
    scans, feats, tmap = run
    calls = []
    with deadline_clock("cpu"):
        base = evaluate_run(scans, tmap, "triad", features=feats, chunk_size=7,
                            progress=lambda d, t: calls.append((d, t)))["triad"]
        with ThreadPoolExecutor(max_workers=2) as ex:
            thr = evaluate_run(scans, tmap, "triad", features=feats, executor=ex)["triad"]
        mp = evaluate_run(scans, tmap, "triad", features=feats, executor=_MapOnly())["triad"]
    assert calls[-1] == (len(scans), len(scans))
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)
    keys = [r.key() for r in base.records]
    assert [r.key() for r in thr.records] == keys
    assert [r.key() for r in mp.records] == keys
    with pytest.raises(TypeError, match="submit"):
        evaluate_run(scans, tmap, "triad", features=feats, executor=object())


def test_process_pool_matches_in_process(run):
    scans, feats, tmap = run
    with deadline_clock("cpu"):
        base = evaluate_run(scans, tmap, "triad", features=feats)["triad"]
        with ProcessPoolExecutor(max_workers=2) as ex:
            par = evaluate_run(scans, tmap, "triad", features=feats, executor=ex,
                               chunk_size=4)["triad"]
    assert [r.key() for r in par.records] == [r.key() for r in base.records]
    assert par.summary()["precision"] == base.summary()["precision"]


def test_mutual_gate_runs_without_odometry(run):
    scans, feats, tmap = run
    ev = evaluate_run(scans, tmap, "triad", gate="mutual", features=feats)["triad"]
    s = ev.summary()
    assert s["accepted"] > 0 and s["precision"] > 0.9
    for r in ev.records:
        assert r.accepted == r.gate_ok and (not r.accepted or r.candidate)


def test_bad_input_is_a_clear_error(run):
    scans, feats, tmap = run
    with pytest.raises(ValueError, match="gate"):
        evaluate_run(scans, tmap, "triad", gate="encoders", features=feats)
    with pytest.raises(ValueError, match="unknown matcher"):
        evaluate_run(scans, tmap, "nope", features=feats)
    from mcsmatch.errors import ScanError

    with pytest.raises(ScanError, match="feature sets"):
        evaluate_run(scans, tmap, "triad", features=feats[:3])
    with pytest.raises(ScanError, match="outside the run"):
        evaluate_run(scans[:10], tmap, "triad", features=feats[:10])


def test_write_results(run, tmp_path):
    scans, feats, tmap = run
    evs = evaluate_run(scans, tmap, {"triad": get_matcher("triad"),
                                     "triad5": get_matcher("triad", min_matches=5)},
                       features=feats)
    files = write_results(evs, tmp_path / "out", {"log": "synthetic"}, tmap=tmap, scans=scans)
    for name in ("config", "summary", "matches", "fig10_within_gate", "fig11_outside_gate",
                 "fig12_false_vs_features", "precision_recall", "recall_vs_distance", "map",
                 "fig7_place_recognitions"):
        assert files[name].exists() and files[name].stat().st_size > 0, name
    with open(files["matches"]) as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == sum(len(e.records) for e in evs.values())
    assert {r["matcher"] for r in rows} == {"triad", "triad5"}
    summary = json.loads(files["summary"].read_text())
    assert [s["matcher"] for s in summary] == ["triad", "triad5"]
    assert summary[1]["min_matches"] == 5
    config = json.loads(files["config"].read_text())
    assert config["config"]["log"] == "synthetic"
    assert config["evaluations"]["triad5"]["acceptance"]["min_matches"] == 5
    assert files["fig10_within_gate"].read_bytes()[:4] == b"\x89PNG"


def test_empty_evaluation_is_defined():
    ev = Evaluation("x", (), np.zeros(0, int), np.zeros(0, int), np.zeros(0), np.zeros(0),
                    (), 0, 3, "none")
    s = ev.summary()
    assert s["accepted"] == 0 and s["precision"] is None and s["recall_at_1m"] is None
    json.dumps(s, allow_nan=False)


# ---- synthetic benchmark harness -------------------------------------------------------------
def test_bench_harness(tmp_path):
    rows = bench_matchers("triad", feature_counts=(8, 16), outlier_ratios=(0.0, 0.5),
                          repeats=3, seed=1)
    assert len(rows) == 4
    clean = [r for r in rows if r["outlier_ratio"] == 0.0]
    assert all(r["recovered"] == 1.0 and r["wrong_pose"] == 0.0 for r in clean)
    assert all(r["median_ms"] > 0 and r["p95_ms"] >= r["median_ms"] for r in rows)
    assert all(0 <= r["unrelated_max_matched"] < r["n_features"] for r in rows)
    # reproducible apart from the timings
    again = bench_matchers("triad", feature_counts=(8, 16), outlier_ratios=(0.0, 0.5),
                           repeats=3, seed=1)
    strip = [{k: v for k, v in r.items() if not k.endswith("_ms")} for r in rows]
    assert strip == [{k: v for k, v in r.items() if not k.endswith("_ms")} for r in again]
    files = write_bench(rows, tmp_path)
    assert files["png"].read_bytes()[:4] == b"\x89PNG"
    assert files["md"].read_text().count("\n") == 2 + len(rows)
    with pytest.raises(ValueError):
        write_bench([], tmp_path)


@pytest.fixture(scope="module")
def drifting_loop():
    """Two laps of a 5 m circle; odometry drifts 0.012 rad per step (0.29 rad per lap)."""
    rng = np.random.default_rng(3)
    world = rng.uniform(-14, 14, (60, 2))
    n_lap = 24
    true = [Pose2D(5 * math.cos(a), 5 * math.sin(a), a + math.pi / 2)
            for a in 2 * math.pi * np.arange(2 * n_lap) / n_lap]
    odo = [true[0]]
    for a, b in zip(true[:-1], true[1:]):
        step = a.inv() @ b
        odo.append(odo[-1] @ Pose2D(step.x, step.y, step.theta + 0.012))
    scans = [Scan.from_fov([1.0, 2.0, 3.0], true_pose=t, odometry=o, index=i)
             for i, (t, o) in enumerate(zip(true, odo))]
    feats = [_features_at(world, t, rng, radius=8.0) for t in true]
    tmap = TopologicalMap.from_run(scans, [0, 6, 12, 18], features=feats)
    return scans, feats, tmap, n_lap


def test_anchored_gate_survives_drift_on_a_second_lap(drifting_loop):
    scans, feats, tmap, n_lap = drifting_loop
    # the two runs below must match alike: on the wall clock the triad matcher's 1 s limit cut
    # one run's search short at load 8 (a different n_matched); on the CPU clock (what the
    # command line uses) waiting for a core does not spend the limit
    triad = {"triad": get_matcher("triad")}
    with deadline_clock("cpu"):
        odo = evaluate_run(scans, tmap, triad, gate="odometry", features=feats)["triad"]
        anc = evaluate_run(scans, tmap, triad, gate="anchored", features=feats)["triad"]

    def lap2_hits(ev):
        return sum(r.accepted and r.label == "true" and r.scan >= n_lap + 2 for r in ev.records)

    assert lap2_hits(odo) <= 2  # raw odometry is 0.3 rad off after a lap: the gate rejects
    assert lap2_hits(anc) >= 15
    assert anc.recall(1.0) > odo.recall(1.0) + 0.3 and anc.precision() >= 0.99
    # identical matching, only the gate differs
    assert [(r.scan, r.place, r.n_matched) for r in anc.records] == \
        [(r.scan, r.place, r.n_matched) for r in odo.records]
    # the sequential API gives the same decisions as the evaluation's second pass
    from mcsmatch.places import recognise_run

    seq = recognise_run(scans, tmap, triad["triad"], features=feats, gate="anchored")
    got = {(i, pm.place_id) for i, pms in enumerate(seq) for pm in pms if pm}
    assert got == {(r.scan, r.place) for r in anc.records if r.accepted}
    # ... also with an odometry window (measured from the raw odometry in both)
    anc_w = evaluate_run(scans, tmap, triad, gate="anchored", window=1.5,
                         features=feats)["triad"]
    seq_w = recognise_run(scans, tmap, triad["triad"], features=feats, gate="anchored",
                          window=1.5)
    tried = {(i, pm.place_id) for i, pms in enumerate(seq_w) for pm in pms}
    assert tried == {(r.scan, r.place) for r in anc_w.records}
    got_w = {(i, pm.place_id) for i, pms in enumerate(seq_w) for pm in pms if pm}
    assert got_w == {(r.scan, r.place) for r in anc_w.records if r.accepted}


def test_missing_odometry_is_reported_not_silent(run, caplog):
    scans, feats, tmap = run
    blind = [Scan.from_fov([1.0, 2.0, 3.0], true_pose=s.true_pose, index=s.index) for s in scans]
    with caplog.at_level("WARNING", logger="mcsmatch.evaluation"):
        ev = evaluate_run(blind, tmap, "triad", gate="odometry", features=feats)["triad"]
    s = ev.summary()
    assert s["matches_without_prediction"] == s["matches_attempted"] > 0
    assert "no odometry prediction" in caplog.text
    full = evaluate_run(scans, tmap, "triad", gate="odometry", features=feats)["triad"]
    assert full.summary()["matches_without_prediction"] == 0


def test_bench_experiment_script_runs(tmp_path, capsys):
    import runpy
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "experiments" / "bench_speed_outliers.py"
    argv = sys.argv
    sys.argv = [str(script), "--matcher", "triad", "--features", "8", "--outliers", "0,0.5",
                "--repeats", "2", "--out", str(tmp_path)]
    try:
        with pytest.raises(SystemExit) as done:
            runpy.run_path(str(script), run_name="__main__")
    finally:
        sys.argv = argv
    assert done.value.code == 0
    assert "| triad | 8 | 0.50 |" in capsys.readouterr().out
    assert json.loads((tmp_path / "bench.json").read_text())["config"]["repeats"] == 2
