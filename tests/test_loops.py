"""Loop closure over a run (mcsmatch.loops), its protocol, exports, the dask runner and the CLI."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from mcsmatch.errors import MCSMatchError, ScanError
from mcsmatch.geometry import Pose2D
from mcsmatch.loops import (
    AnchorVotes,
    LoopCandidate,
    LoopParams,
    LoopResult,
    QueryOutcome,
    find_loops,
    loop_ground_truth,
    loop_shortlist,
    path_readings,
    travel_distances,
)
from mcsmatch.parallel import Runner, chunked, map_chunks
from mcsmatch.scan import Scan
from mcsmatch.simulator import simulate_run

SMALL = LoopParams(shortlist=3, propagate=1, max_propagated=2)
#: The votes and the lending of stops 19-22 (one vote per neighbouring query, the best score the
#: answer, only earlier queries lend): what the hand-made cases of those mechanisms are about.
PER_QUERY = LoopParams(votes="query", answer="score", pool_direction="earlier")


@pytest.fixture(scope="module")
def two_laps() -> list[Scan]:
    """Every 8th scan of 1.2 laps of the simulated corridor (1.6 m apart): revisits at the end."""
    return simulate_run(seed=1, n_scans=440).scans[::8]


@pytest.fixture(scope="module")
def serial_result(two_laps) -> LoopResult:
    return find_loops(two_laps, matcher="mcs", params=SMALL, log="sim")


def _scan_at(x: float, y: float, theta: float) -> Scan:
    p = Pose2D(x, y, theta)
    return Scan.from_fov([1.0] * 5, odometry=p, true_pose=p)


# --- the query's recent path -------------------------------------------------------------------
def test_path_readings_walk_back_along_the_odometry():
    scans = [_scan_at(float(x), 0.0, 0.0) for x in range(11)]
    pts = [s.points() for s in scans]
    odo = [s.odometry for s in scans]
    got = path_readings(pts, odo, 10, 3.5)
    # scans 9, 8, 7 (1, 2 and 3 m back), each placed 1-3 m behind the query
    assert got.shape == (3 * pts[0].shape[0], 2)
    assert np.allclose(got[:pts[0].shape[0]], pts[9] + [-1.0, 0.0])
    assert np.allclose(got[-pts[0].shape[0]:], pts[7] + [-3.0, 0.0])
    assert path_readings(pts, odo, 10, 3.5, max_scans=1).shape[0] == pts[0].shape[0]
    assert path_readings(pts, odo, 10, 0.0).shape == (0, 2)
    odo[8] = None                                           # the walk stops at a gap
    assert path_readings(pts, odo, 10, 3.5).shape[0] == pts[0].shape[0]
    assert path_readings(pts, [None] * 11, 10, 3.5).shape == (0, 2)


def test_path_gate_drops_poses_the_path_does_not_fit(two_laps):
    from mcsmatch.loops import _database_mask, _path_gate
    from mcsmatch.scoring import RangeImage

    params = LoopParams()
    travel = travel_distances(two_laps)
    exists, _ = loop_ground_truth(two_laps, travel, params)
    q = int(np.flatnonzero(exists)[-3])
    allowed = _database_mask(travel, q, params.min_travel)
    xy = np.array([[s.true_pose.x, s.true_pose.y] for s in two_laps])
    db = np.flatnonzero(allowed)
    r = int(db[np.argmin(np.hypot(*(xy[db] - xy[q]).T))])
    truth = two_laps[r].true_pose.inv() @ two_laps[q].true_pose
    context = {"params": params, "travel": travel, "images": [RangeImage(s) for s in two_laps],
               "odometry": [s.odometry for s in two_laps]}

    def cand(T, score):
        return LoopCandidate(q, r, T, score, 0.9, 5, 100, 0, 1.0)

    # look-alikes score better than the truth: 2 m along, turned 180°, 0.3 rad off
    wrong = [cand(truth @ Pose2D(*d), 1.3) for d in ((2, 0, 0), (0, 0, math.pi), (0.5, 0, 0.3))]
    kept, dropped = _path_gate(context, q, allowed, wrong + [cand(truth, 1.0)])
    assert dropped == 3 and len(kept) == 1
    assert kept[0].T_ref_query == truth and kept[0].path_fit > 0.8
    # a ref scan without odometry has no neighbourhood to fit: it stands, and ends the judging
    blind = {**context, "odometry": [None if k == r else o
                                     for k, o in enumerate(context["odometry"])]}
    kept, dropped = _path_gate(blind, q, allowed, wrong)
    assert dropped == 0 and len(kept) == 3
    # off: nothing judged, nothing dropped
    off = {**context, "params": LoopParams(path=0.0)}
    kept, dropped = _path_gate(off, q, allowed, wrong)
    assert dropped == 0 and len(kept) == 3 and all(math.isnan(c.path_fit) for c in kept)


# --- protocol ----------------------------------------------------------------------------------
def test_ground_truth_needs_travel_and_heading():
    # out 12 m along x, back along the same line facing the other way, then turned again
    scans = [_scan_at(x, 0.0, 0.0) for x in range(13)]
    scans += [_scan_at(12.0 - x, 0.5, math.pi) for x in range(1, 4)]
    scans += [_scan_at(8.0, 0.5, 0.2)]
    travel = travel_distances(scans)
    exists, nearest = loop_ground_truth(scans, travel, LoopParams())
    assert not exists[:13].any()                          # no scan 10 m of travel back is near
    # the return leg faces pi away from the outbound scans: no loop, nothing facing within 1 rad
    assert not exists[13:16].any() and np.isinf(nearest[13:16]).all()
    # the last scan faces the outbound way; 16.1 m of travel: scans 0-6 are the database, and
    # scan 6 at (6, 0) is the nearest (scan 8 at 0.5 m is only 8.1 m of travel back)
    assert travel[-1] == pytest.approx(12.0 + math.hypot(1.0, 0.5) + 3.0)
    assert exists[16] and nearest[16] == pytest.approx(math.hypot(2.0, 0.5))


def test_pr_curve_and_thresholds_on_a_hand_made_result():
    def outcome(q, score):
        c = LoopCandidate(q, 0, Pose2D(), score, 0.5, 3, 10, 1, 1.0)
        return QueryOutcome(q, (0,), (c,), 1.0)

    outcomes = [outcome(q, s) for q, s in enumerate([0.9, 0.8, 0.7, 0.6])]
    outcomes.append(QueryOutcome(4, (0,), (), 1.0))       # a query with no accepted candidate
    r = LoopResult("x", "log", outcomes, LoopParams(),
                   exists=np.array([True, True, False, True, True]),
                   nearest=np.zeros(5), correct=np.array([True, False, True, True, False]))
    t, p, rec = r.pr_curve()
    assert t.tolist() == [0.9, 0.8, 0.7, 0.6]
    np.testing.assert_allclose(p, [1.0, 0.5, 2 / 3, 0.75])
    # recall counts correct queries for which a loop exists (query 2 is correct but has none)
    np.testing.assert_allclose(rec, [0.25, 0.25, 0.25, 0.5])
    assert r.recall_at_precision(1.0) == (0.25, 0.9)
    assert r.recall_at_precision(0.7) == (0.5, 0.6)
    assert r.recall_at_precision(0.99) == (0.25, 0.9)
    assert r.threshold() == 0.9 and len(r.closures()) == 1
    s = r.summary()
    assert s["queries"] == 5 and s["loops_existing"] == 4
    assert s["recall_at_precision_0.99"] == 0.25 and s["threshold_at_precision_0.99"] == 0.9
    # g2o and CSV of the reported closures
    g2o = r.to_g2o().splitlines()
    assert g2o == ["EDGE_SE2 0 0 0.000000 0.000000 0.000000 100 0 0 100 0 400"]
    csv_lines = r.to_csv(threshold=0.65).splitlines()
    assert csv_lines[0].startswith("query,ref,x,y,theta,score") and len(csv_lines) == 4
    assert [line.split(",")[-1] for line in csv_lines[1:]] == ["1", "0", "1"]


def test_sim_loops_are_found_and_judged(serial_result, two_laps):
    r = serial_result
    assert r.has_truth and len(r.outcomes) == len(two_laps)
    n_exist = int(r.exists.sum())
    assert n_exist >= 8                                   # the second lap revisits the first
    # early queries have no database: nothing 10 m of travel back
    assert r.outcomes[0].shortlist == () and r.outcomes[0].best is None
    s = r.summary()
    assert s["recall_at_precision_0.99"] >= 0.6
    # a correct best candidate agrees with the true relative pose within 0.5 m and 0.2 rad
    for o in r.outcomes:
        b = o.best
        if b is not None and r.correct[o.query]:
            truth = two_laps[b.ref].true_pose.inv() @ two_laps[b.query].true_pose
            err = truth.inv() @ b.T_ref_query
            assert err.distance <= 0.5 and abs(err.theta) <= 0.2
        for c in o.candidates:                             # only the earlier run is searched
            assert c.ref < c.query


def test_exports_and_figures(serial_result, tmp_path):
    names = serial_result.write(tmp_path)
    for name in ("summary.json", "loops.csv", "loops.g2o", "candidates.csv", "loops_pr.png",
                 "loops_recall_vs_distance.png", "loops_confusion.png"):
        assert name in names and (tmp_path / name).stat().st_size > 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["params"]["shortlist"] == 3
    edges = (tmp_path / "loops.g2o").read_text().splitlines()
    assert len(edges) == summary["reported"] > 0
    for line in edges:
        tok = line.split()
        assert tok[0] == "EDGE_SE2" and len(tok) == 12 and int(tok[1]) < int(tok[2])


def test_bad_input():
    with pytest.raises(ValueError, match="shortlist"):
        LoopParams(shortlist=0)
    with pytest.raises(ValueError, match="propagate"):
        LoopParams(propagate=-1)
    with pytest.raises(ValueError, match="unknown matcher"):
        find_loops([_scan_at(0, 0, 0)], matcher="nope")
    with pytest.raises(ScanError, match="need odometry on every scan, or else a true pose"):
        travel_distances([Scan.from_fov([1.0])])
    with pytest.raises(MCSMatchError, match="jobs"):
        Runner(jobs=0)
    with pytest.raises(ValueError, match="chunk size"):
        chunked([1], 0)


def test_degenerate_runs():
    assert find_loops([], params=SMALL).outcomes == []
    one = find_loops([_scan_at(0, 0, 0)], params=SMALL)
    assert one.outcomes[0].best is None and one.summary()["queries"] == 0


# --- dask ------------------------------------------------------------------------------------
def _square(context, chunk):
    return [context * x * x for x in chunk]


@pytest.mark.slow
def test_dask_local_cluster_equals_serial(two_laps, serial_result):
    pytest.importorskip("dask.distributed")
    with Runner(jobs=2) as runner:
        assert runner.n_workers == 2
        assert runner.map(_square, chunked(list(range(10)), 3), context=2) == \
            [[0, 2, 8], [18, 32, 50], [72, 98, 128], [162]]
        ticks = []
        parallel = find_loops(two_laps, matcher="mcs", params=SMALL, runner=runner, log="sim",
                              progress=lambda *a: ticks.append(a))
        # the votes' anchors and the oriented features travel to the workers too
        voted = replace(SMALL, rerank=6)
        single_par = find_loops(two_laps, matcher="single", params=voted, runner=runner)
    single_ser = find_loops(two_laps, matcher="single", params=voted)
    assert [o.shortlist for o in single_ser.outcomes] == [o.shortlist for o in single_par.outcomes]
    assert [(c.ref, c.T_ref_query, c.score) for o in single_ser.outcomes for c in o.candidates] \
        == [(c.ref, c.T_ref_query, c.score) for o in single_par.outcomes for c in o.candidates]
    assert map_chunks(_square, [[3]], context=1) == [[9]]
    # progress from the cluster: every pass reaches its total, in this process
    n = len(two_laps)
    assert ("features", n, n) in ticks and ("queries", n, n) in ticks
    assert all(0 < done <= total for _, done, total in ticks)
    a, b = serial_result, parallel
    assert [o.shortlist for o in a.outcomes] == [o.shortlist for o in b.outcomes]
    for oa, ob in zip(a.outcomes, b.outcomes):
        assert [(c.ref, c.T_ref_query, c.score, c.n_matched) for c in oa.candidates] == \
            [(c.ref, c.T_ref_query, c.score, c.n_matched) for c in ob.candidates]
        assert np.array_equal([c.path_fit for c in oa.candidates],
                              [c.path_fit for c in ob.candidates], equal_nan=True)
        assert oa.path_rejected == ob.path_rejected
    assert np.array_equal(a.correct, b.correct)
    sa, sb = a.summary(), b.summary()
    for key in ("recall_at_precision_0.99", "recall_at_precision_1",
                "threshold_at_precision_0.99", "loops_existing", "queries"):
        assert sa[key] == sb[key]


def test_unreachable_scheduler_is_a_clear_error():
    pytest.importorskip("dask.distributed")
    with pytest.raises(MCSMatchError, match="cannot use dask scheduler"):
        with Runner(scheduler="tcp://127.0.0.1:9", timeout=2.0):
            pass


# --- CLI ---------------------------------------------------------------------------------------
def test_cli_loops_json_and_out(tmp_path, capsys):
    from mcsmatch.cli import main

    rc = main(["loops", "sim:1", "--max-scans", "440", "--every", "8", "--shortlist", "3",
               "--json", "--out", str(tmp_path)])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out.strip())
    for key in ("matcher", "log", "queries", "loops_existing", "recall_at_precision_0.99",
                "recall_at_precision_1", "threshold_at_precision_0.99", "median_query_ms",
                "p95_query_ms", "wall_s"):
        assert key in doc
    assert doc["matcher"] == "mcs" and doc["queries"] > 0 and doc["loops_existing"] > 0
    assert doc["path_m"] == 8.0 and doc["path_rejected"] >= 0
    assert (tmp_path / "loops.g2o").exists() and (tmp_path / "loops_pr.png").exists()
    assert "path_fit" in (tmp_path / "candidates.csv").read_text().splitlines()[0]
    # with --every 8 the exports name the log's scans (0, 8, 16, ...), not positions in the run
    edges = [line.split() for line in (tmp_path / "loops.g2o").read_text().splitlines()]
    ids = {int(t[k]) for t in edges for k in (1, 2)}
    assert edges and all(i % 8 == 0 for i in ids) and max(ids) >= 440 // 8
    rows = (tmp_path / "loops.csv").read_text().splitlines()[1:]
    assert {int(r.split(",")[0]) for r in rows} == {int(t[2]) for t in edges}
    # --path 0: the single-scan protocol, nothing judged by a path
    rc = main(["loops", "sim:1", "--max-scans", "440", "--every", "8", "--shortlist", "3",
               "--json", "--path", "0"])
    off = json.loads(capsys.readouterr().out.strip())
    assert rc == 0 and off["path_m"] == 0.0 and off["path_rejected"] == 0
    # --pool 0: no answer lent along the path
    assert doc["pool_m"] == 8.0 and "pooled_from" in (tmp_path / "candidates.csv").read_text()
    rc = main(["loops", "sim:1", "--max-scans", "440", "--every", "8", "--shortlist", "1",
               "--json", "--pool", "0", "--answer", "score", "--rerank", "3",
               "--chance-test", "off"])
    off = json.loads(capsys.readouterr().out.strip())
    assert rc == 0 and off["pool_m"] == 0.0 and off["pooled_answers"] == 0
    assert doc["rerank"] == 0 and doc["chance_test"] is True
    assert off["rerank"] == 3 and off["chance_test"] is False
    # --answer: which candidate is the answer (the highest confidence by default)
    assert doc["answer"] == "confidence" and off["answer"] == "score"


def test_cli_loops_errors(capsys):
    from mcsmatch.cli import main

    assert main(["loops", "sim", "--jobs", "0"]) == 1
    assert "--jobs must be at least 1" in capsys.readouterr().err
    assert main(["loops", "sim", "--matcher", "nope"]) == 1
    assert "unknown matcher" in capsys.readouterr().err
    assert main(["loops", "/no/such.log"]) == 1
    assert "no such log file" in capsys.readouterr().err
    assert main(["loops", "sim", "--rerank", "5"]) == 1         # fewer than the shortlist
    assert "LoopParams.rerank must be 0 (off) or an int >= shortlist" in capsys.readouterr().err
    assert main(["loops", "sim", "--path", "-1"]) == 1
    assert "path and path_neighbourhood must be >= 0" in capsys.readouterr().err
    assert main(["loops", "sim", "--path", "nan"]) == 1
    assert "LoopParams.path must be a finite number" in capsys.readouterr().err
    assert main(["loops", "sim", "--pool", "-2"]) == 1
    assert "pool must be >= 0" in capsys.readouterr().err


def test_cli_loops_on_runs_too_short_or_without_loops(capsys):
    """No query at all, or queries but no loop: a plain statement, recall null, no crash."""
    from mcsmatch.cli import main

    assert main(["loops", "sim", "--max-scans", "30"]) == 0
    out = capsys.readouterr().out
    assert "0 queries: no scan has 10 m of travel before it" in out
    assert main(["loops", "sim", "--max-scans", "120", "--every", "4", "--shortlist", "2"]) == 0
    out = capsys.readouterr().out
    assert "loops existing: 0" in out and "recall is undefined" in out
    assert main(["loops", "sim", "--max-scans", "120", "--every", "4", "--shortlist", "2",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["queries"] > 0 and doc["loops_existing"] == 0
    assert doc["recall_at_precision_0.99"] is None and doc["recall_any_threshold"] is None


def test_without_ground_truth_the_same_candidates_and_the_default_threshold(two_laps,
                                                                            serial_result):
    bare = [Scan(ranges=s.ranges, angles=s.angles, odometry=s.odometry, max_range=s.max_range)
            for s in two_laps]
    r = find_loops(bare, matcher="mcs", params=SMALL)
    assert not r.has_truth and r.correct is None
    def key(result):
        return [[(c.ref, c.T_ref_query, c.score, c.n_matched) for c in o.candidates]
                for o in result.outcomes]

    assert key(r) == key(serial_result)
    s = r.summary()
    assert s["loops_existing"] is None and s["recall_at_precision_0.99"] is None
    assert r.threshold() == SMALL.min_score
    assert all(c.score >= SMALL.min_score for c in r.closures())
    with pytest.raises(MCSMatchError, match="ground truth"):
        r.pr_curve()


# --- answers lent along the path (LoopParams.pool) ----------------------------------------------
def test_answers_along_the_path_are_lent_composed_with_the_odometry():
    from mcsmatch.loops import _pool_candidates

    scans = [_scan_at(float(x), 0.0, 0.0) for x in range(30)]      # 1 m apart along x
    odo = [s.odometry for s in scans]
    travel = travel_distances(scans)
    params = PER_QUERY

    def outcome(q, ref=None, T=None, score=1.3):
        cands = () if ref is None else (LoopCandidate(q, ref, T, score, 0.5, 5, 10, 0, 1.0),)
        return QueryOutcome(q, (0,), cands, 1.0)

    outcomes = [outcome(q) for q in range(30)]
    T_lender = Pose2D(0.2, -0.1, 0.05)
    outcomes[20] = outcome(20, 3, T_lender)                 # a confident answer ...
    outcomes[22] = outcome(22, 4, T_lender, score=params.pool_min_score - 0.01)  # ... and not
    lent = _pool_candidates(outcomes, odo, travel, params)
    # queries 21..28 lie within 8 m after the lender; 29 is 9 m on; 20 has nothing earlier
    assert sorted(lent) == list(range(21, 29))
    for q, items in lent.items():
        assert [(r, lender, score) for r, _, lender, score in items] == [(3, 20, 1.3)]
        expected = T_lender @ (odo[20].inv() @ odo[q])
        assert items[0][1].isclose(expected)
        assert items[0][1].isclose(T_lender @ Pose2D(q - 20.0, 0.0, 0.0))
    # a query that already has that ref and pose is not lent it again
    outcomes[25] = outcome(25, 3, T_lender @ Pose2D(5.0, 0.1, 0.0), score=0.2)
    assert 25 not in _pool_candidates(outcomes, odo, travel, params)
    assert _pool_candidates(outcomes, odo, travel, LoopParams(pool=0.0)) == {}
    with pytest.raises(ValueError, match="pool"):
        LoopParams(pool=-1.0)


def test_lent_answers_close_loops_the_shortlist_misses(two_laps):
    """With a shortlist of one scan, a query whose shortlist misses is closed by the answer of
    a query a few metres before it (fails with pooling off)."""
    one = replace(PER_QUERY, shortlist=1, propagate=0)
    off = find_loops(two_laps, params=replace(one, pool=0.0))
    on = find_loops(two_laps, params=one)
    rescued = [o.query for o in on.outcomes
               if on.correct[o.query] and not off.correct[o.query]]
    assert rescued and all(on.outcomes[q].best.pooled_from >= 0 for q in rescued)
    for q in rescued:
        assert on.outcomes[q].best.pooled_from < q
    assert on.summary()["recall_any_threshold"] > off.summary()["recall_any_threshold"]


def test_a_lent_answer_is_no_more_certain_than_its_lender(two_laps):
    from mcsmatch.loops import _pooled_chunk
    from mcsmatch.scoring import RangeImage

    params = LoopParams()
    travel = travel_distances(two_laps)
    exists, _ = loop_ground_truth(two_laps, travel, params)
    q = int(np.flatnonzero(exists)[-3])
    db = np.flatnonzero(travel <= travel[q] - params.min_travel)
    xy = np.array([[s.true_pose.x, s.true_pose.y] for s in two_laps])
    r = int(db[np.argmin(np.hypot(*(xy[db] - xy[q]).T))])
    truth = two_laps[r].true_pose.inv() @ two_laps[q].true_pose
    context = {"params": params, "travel": travel, "images": [RangeImage(s) for s in two_laps],
               "odometry": [s.odometry for s in two_laps]}
    off = truth @ Pose2D(0.15, -0.1, 0.04)           # drifted along the path
    [(q_, kept, _, _, _)] = _pooled_chunk(context, [(q, (), [(r, off, q - 1, 5.0)])])
    [c] = kept
    assert q_ == q and c.pooled_from == q - 1 and c.n_matched == 0
    # refined onto the database around r (placed by the simulator's noisy odometry): 0.18 m /
    # 0.04 rad off before, 0.07 m / 0.012 rad after
    err = truth.inv() @ c.T_ref_query
    assert err.distance < 0.1 and abs(err.theta) < 0.02
    assert 1.0 < c.score < 5.0                       # its own sensor-model score
    [(_, [capped], _, _, _)] = _pooled_chunk(context, [(q, (), [(r, off, q - 1, 0.4)])])
    assert capped.score == 0.4 and capped.T_ref_query == c.T_ref_query


def test_a_lent_answer_is_scored_against_the_database_view_nearest_its_pose(two_laps):
    """A lender's ref a few metres from the query sees less of it than the database scan at the
    lent pose: the lent candidate keeps the better of the two scores (ref and pose unchanged)."""
    from mcsmatch.loops import _nearest_view, _pooled_chunk
    from mcsmatch.scoring import RangeImage, score_alignment

    params = LoopParams()
    travel = travel_distances(two_laps)
    exists, _ = loop_ground_truth(two_laps, travel, params)
    q = int(np.flatnonzero(exists)[-3])
    allowed = travel <= travel[q] - params.min_travel
    allowed[q:] = False
    db = np.flatnonzero(allowed)
    xy = np.array([[s.true_pose.x, s.true_pose.y] for s in two_laps])
    nearest = int(db[np.argmin(np.hypot(*(xy[db] - xy[q]).T))])
    far = nearest - 3                                  # ~5 m back along the first lap
    images = [RangeImage(s) for s in two_laps]
    context = {"params": params, "travel": travel, "images": images,
               "odometry": [s.odometry for s in two_laps]}
    truth = two_laps[far].true_pose.inv() @ two_laps[q].true_pose
    [(_, [c], _, _, _)] = _pooled_chunk(context, [(q, (), [(far, truth, q - 1, 5.0)])])
    assert c.ref == far and c.pooled_from == q - 1
    k, T_k_q = _nearest_view(context, allowed, far, c.T_ref_query)
    assert abs(k - nearest) <= 1                       # the database scan at the query's pose
    own = score_alignment(images[far], images[q], c.T_ref_query).score
    view = score_alignment(images[k], images[q], T_k_q).score
    assert c.score == max(own, view) and view > own + 0.1


# --- votes of the neighbouring queries (LoopParams.sequence) -------------------------------------
def _revisit(wrong_score: float = 1.35):
    """A hand-made revisit: database scans 0-10 one metre apart along x (travel 0-10 m); queries
    20-26 pass them again 0.2 m aside, travel 200-206 m, in an odometry frame drifted far from
    the first visit's. Every query's best candidate is the truth on database scan 2 + k, but
    query 23's is a look-alike 3 m along with a higher score."""
    n = 30
    odo = [Pose2D(float(k), 0.0, 0.0) for k in range(11)]
    odo += [Pose2D(50.0 + k, 0.0, 0.0) for k in range(11, 20)]
    odo += [Pose2D(100.0 + k, 50.0, 0.0) for k in range(10)]
    travel = np.array([float(k) for k in range(11)] + [20.0 + 10 * k for k in range(9)]
                      + [200.0 + k for k in range(10)])
    truth = Pose2D(0.0, 0.2, 0.0)
    outcomes = [QueryOutcome(q, (), (), 1.0) for q in range(n)]
    for k in range(7):
        q = 20 + k
        c = LoopCandidate(q, 2 + k, truth, 1.0, 0.8, 5, 100, 0, 1.0)
        if q == 23:
            c = LoopCandidate(q, 7, Pose2D(3.0, 0.2, 0.0), wrong_score, 0.8, 5, 100, 0, 1.0)
        outcomes[q] = QueryOutcome(q, (c.ref,), (c,), 1.0)
    exists = np.zeros(n, dtype=bool)
    exists[20:27] = True
    correct = exists.copy()
    correct[23] = False
    return outcomes, odo, travel, exists, correct


def test_sequence_votes_discount_an_answer_its_neighbours_contradict():
    from mcsmatch.loops import sequence_support

    outcomes, odo, travel, exists, correct = _revisit()
    voted = sequence_support(outcomes, odo, travel, PER_QUERY)
    # composed through the query odometry and the database odometry, the six true answers agree
    # with each other and contradict the look-alike 3 m along
    assert [(o.agree, o.disagree) for o in voted[20:27]] == [(5, 1)] * 3 + [(0, 6)] + [(5, 1)] * 3
    # the score times Laplace's rule of succession, (agree + 1) / (votes + 2)
    assert voted[23].confidence == pytest.approx(1.35 / 8)
    assert voted[20].confidence == pytest.approx(6 / 8)
    assert voted[0].confidence == -math.inf and voted[0].agree == -1  # no answer
    # the threshold is swept on the confidence: the look-alike no longer outranks the truth
    on = LoopResult("x", "log", voted, PER_QUERY, exists=exists, nearest=np.zeros(30),
                    correct=correct)
    assert on.recall_at_precision(0.99) == (pytest.approx(6 / 7), pytest.approx(6 / 8))
    assert all(c.query != 23 for c in on.closures())
    # with the votes off the look-alike scores highest: no threshold reaches precision 0.99
    off_params = replace(PER_QUERY, sequence=0.0)
    off_outcomes = sequence_support(outcomes, odo, travel, off_params)
    assert all(o.agree == -1 for o in off_outcomes)
    off = LoopResult("x", "log", off_outcomes, off_params, exists=exists, nearest=np.zeros(30),
                     correct=correct)
    assert off.recall_at_precision(0.99) == (0.0, None)
    # a narrower window hears fewer neighbours; only candidates on database scans near the
    # answer's vote (here only query 25's, on scan 7 itself)
    near = sequence_support(outcomes, odo, travel, replace(PER_QUERY, sequence=1.0))
    assert (near[23].agree, near[23].disagree) == (0, 2)
    close = sequence_support(outcomes, odo, travel, replace(PER_QUERY, path_neighbourhood=0.5))
    assert (close[23].agree, close[23].disagree) == (0, 1)
    assert close[23].confidence == pytest.approx(1.35 / 3)
    # an answer nobody votes on keeps half its score; without odometry it is not counted
    alone = sequence_support(outcomes, odo, travel, replace(PER_QUERY, sequence=0.5))
    assert (alone[23].agree, alone[23].disagree) == (0, 0)
    assert alone[23].confidence == pytest.approx(1.35 / 2)
    blind = sequence_support(outcomes, odo[:23] + [None] + odo[24:], travel, PER_QUERY)
    assert blind[23].agree == -1 and blind[23].confidence == 1.35


def test_sequence_votes_ignore_the_same_evidence_lent_back():
    from mcsmatch.loops import sequence_support

    outcomes, odo, travel, _, _ = _revisit()
    # query 24 holds the look-alike of 23, lent by it: that is 23's own evidence, not a vote
    wrong = outcomes[23].candidates[0]
    lent = replace(wrong, query=24, T_ref_query=wrong.T_ref_query @ Pose2D(1.0, 0.0, 0.0),
                   score=1.35, pooled_from=23)
    outcomes[24] = replace(outcomes[24], candidates=outcomes[24].candidates + (lent,))
    voted = sequence_support(outcomes, odo, travel, PER_QUERY)
    assert (voted[23].agree, voted[23].disagree) == (0, 6)
    # ... and query 24's own answer is now the lent look-alike: 23, its lender, does not vote
    assert voted[24].best is lent and (voted[24].agree, voted[24].disagree) == (0, 5)
    # counted as an independent match it would agree
    independent = replace(lent, pooled_from=-1)
    outcomes[24] = replace(outcomes[24], candidates=outcomes[24].candidates[:1] + (independent,))
    assert sequence_support(outcomes, odo, travel, PER_QUERY)[23].agree == 1


def test_sequence_votes_on_the_simulated_run(serial_result):
    r = serial_result
    answered = [o for o in r.outcomes if o.best is not None]
    assert answered and all(o.agree >= 0 and o.disagree >= 0 for o in answered)
    assert any(o.agree > 0 for o in answered)
    for o in answered:
        assert o.confidence == pytest.approx(o.best.score * (o.agree + 1)
                                             / (o.agree + o.disagree + 2))
    np.testing.assert_array_equal(r.best_scores(), [o.confidence for o in r.outcomes])
    assert r.summary()["sequence_m"] == 8.0


def test_answer_by_confidence_picks_the_candidate_its_neighbours_confirm():
    from mcsmatch.loops import sequence_support

    outcomes, odo, travel, exists, _ = _revisit()
    # query 23 holds the truth on scan 5 as well, below the look-alike on the score
    true23 = LoopCandidate(23, 5, Pose2D(0.0, 0.2, 0.0), 1.0, 0.8, 5, 100, 0, 1.0)
    outcomes[23] = replace(outcomes[23], candidates=outcomes[23].candidates + (true23,))

    def run(answer):
        params = replace(PER_QUERY, answer=answer)
        voted = sequence_support(outcomes, odo, travel, params)
        correct = np.array([o.best is not None and o.best.T_ref_query == Pose2D(0.0, 0.2, 0.0)
                            for o in voted])
        return voted, LoopResult("x", "log", voted, params, exists=exists,
                                 nearest=np.zeros(30), correct=correct)

    # by the score the look-alike stays the answer, contradicted by all six neighbours
    by_score, r_score = run("score")
    assert by_score[23].best.ref == 7 and by_score[23].chosen == -1
    assert (by_score[23].agree, by_score[23].disagree) == (0, 6)
    assert r_score.recall_at_precision(0.99)[0] == pytest.approx(6 / 7)
    # by the confidence the truth, which all six confirm, is the answer: every loop closed
    by_conf, r_conf = run("confidence")
    assert by_conf[23].best is true23 and by_conf[23].chosen == 1
    assert (by_conf[23].agree, by_conf[23].disagree) == (6, 0)
    assert by_conf[23].confidence == pytest.approx(1.0 * 7 / 8)
    assert r_conf.recall_at_precision(0.99) == (pytest.approx(1.0), pytest.approx(7 / 8))
    # the other queries keep their single candidate; the result says which rule chose
    assert [o.best for o in by_conf[20:27] if o.query != 23] == \
        [o.best for o in by_score[20:27] if o.query != 23]
    assert r_conf.summary()["answer"] == "confidence"
    with pytest.raises(ValueError, match="answer"):
        LoopParams(answer="best")


# --- votes per origin of evidence, lending both ways (LoopParams.votes, pool_direction) --------
def test_votes_per_origin_count_copies_of_one_lent_answer_once():
    """Copies of query 26's look-alike lent to five neighbours of query 23 confirm 23's own
    look-alike once per neighbour holding a copy when votes count per query; per origin of
    evidence they are one vote, 26's, and the neighbours' own true answers disagree."""
    from mcsmatch.loops import origin, sequence_support

    outcomes, odo, travel, exists, correct = _revisit()
    lender = 26
    for q in (20, 21, 22, 24, 25, 26):
        w = LoopCandidate(q, 7, Pose2D(3.0 + (q - 23), 0.2, 0.0), 0.9, 0.8, 5, 100, 0, 1.0,
                          pooled_from=-1 if q == lender else lender)
        outcomes[q] = replace(outcomes[q], candidates=outcomes[q].candidates + (w,))
    assert {origin(c) for q in (20, 25) for c in outcomes[q].candidates} == {20, 25, 26}
    by_query = sequence_support(outcomes, odo, travel, PER_QUERY)
    assert (by_query[23].agree, by_query[23].disagree) == (6, 0)
    by_origin = sequence_support(outcomes, odo, travel, replace(PER_QUERY, votes="origin"))
    assert (by_origin[23].agree, by_origin[23].disagree) == (1, 5)
    # a true answer keeps its votes: its neighbours' own candidates are independent matches
    assert (by_origin[22].agree, by_origin[22].disagree) == (5, 1) == \
        (by_query[22].agree, by_query[22].disagree)

    def recall(voted, params):
        return LoopResult("x", "log", voted, params, exists=exists, nearest=np.zeros(30),
                          correct=correct).recall_at_precision(0.99)[0]

    # per query the copies lift the look-alike above every true answer: nothing is closed
    assert recall(by_query, PER_QUERY) == 0.0
    assert recall(by_origin, replace(PER_QUERY, votes="origin")) == pytest.approx(6 / 7)
    assert by_origin[23].confidence == pytest.approx(1.35 * 2 / 8)
    # the answer's own origin does not vote for it: 26's look-alike is confirmed by nobody
    # else's match (its copies), and the copies' queries' own true answers disagree
    own26 = next(c for c in outcomes[26].candidates if c.ref == 7)
    outcomes[26] = replace(outcomes[26], candidates=(own26,))
    voted = sequence_support(outcomes, odo, travel, replace(PER_QUERY, votes="origin"))
    assert voted[26].best is own26 and voted[26].agree == 1     # 23's own look-alike
    with pytest.raises(ValueError, match="votes"):
        LoopParams(votes="each")


def test_answers_are_lent_by_later_queries_too_when_asked():
    from mcsmatch.loops import _pool_candidates

    scans = [_scan_at(float(x), 0.0, 0.0) for x in range(30)]      # 1 m apart along x
    odo = [s.odometry for s in scans]
    travel = travel_distances(scans)
    outcomes = [QueryOutcome(q, (0,), (), 1.0) for q in range(30)]
    T_lender = Pose2D(0.2, -0.1, 0.05)
    outcomes[20] = QueryOutcome(20, (3,), (LoopCandidate(20, 3, T_lender, 1.3, 0.5, 5, 10, 0,
                                                         1.0),), 1.0)
    earlier = _pool_candidates(outcomes, odo, travel, PER_QUERY)
    both = _pool_candidates(outcomes, odo, travel, LoopParams(pool_direction="both"))
    assert LoopParams().pool_direction == "both" and LoopParams().votes == "origin"
    assert sorted(earlier) == list(range(21, 29))
    # 12..19 lie within 8 m before the lender; scan 3 is in the database of 13.. only (10 m)
    assert sorted(both) == list(range(13, 20)) + list(range(21, 29))
    for q in range(13, 20):
        [(r, T, lender, score)] = both[q]
        assert (r, lender, score) == (3, 20, 1.3)
        assert T.isclose(T_lender @ Pose2D(q - 20.0, 0.0, 0.0))
    assert all(both[q] == earlier[q] for q in earlier)
    with pytest.raises(ValueError, match="pool_direction"):
        LoopParams(pool_direction="later")


def test_the_context_does_not_change_size_while_a_worker_caches_trees(two_laps):
    """A dask worker may serialise the scattered context for a peer while its task caches
    neighbourhood trees: the cache lives in a fixed key and pickles empty (a key added to the
    context hung an Intel --jobs 2 run: 'dictionary changed size during iteration')."""
    import pickle

    from mcsmatch.loops import _neighbourhood, _TreeCache
    from mcsmatch.scoring import RangeImage

    travel = travel_distances(two_laps)
    context = {"params": LoopParams(), "travel": travel,
               "images": [RangeImage(s) for s in two_laps],
               "odometry": [s.odometry for s in two_laps], "_trees": _TreeCache()}
    keys = list(context)
    tree = _neighbourhood(context, 5, len(two_laps) - 1)
    assert tree is not None and list(context) == keys and len(context["_trees"]) == 1
    assert _neighbourhood(context, 5, len(two_laps) - 1) is tree          # cached
    copy = pickle.loads(pickle.dumps(context))
    assert isinstance(copy["_trees"], _TreeCache) and len(copy["_trees"]) == 0
    # a context without a cache (a script's) builds the tree each time and stays as it is
    bare = {k: v for k, v in context.items() if k != "_trees"}
    assert _neighbourhood(bare, 5, len(two_laps) - 1) is not None and "_trees" not in bare


def test_cli_loops_progress_line_per_pass(capsys, monkeypatch):
    import io
    import sys

    from mcsmatch.cli import main

    argv = ["loops", "sim:1", "--max-scans", "200", "--every", "8", "--shortlist", "2",
            "--json"]
    assert main(argv) == 0
    assert capsys.readouterr().err == ""          # not a terminal: no progress line
    assert main(argv + ["--progress"]) == 0
    captured = capsys.readouterr()
    json.loads(captured.out.strip())              # stdout stays one JSON object
    n = 200 // 8
    assert f"loops sim:1 mcs: queries: {n}/{n} (100%)" in captured.err
    assert f"loops sim:1 mcs: features: {n}/{n} (100%)" in captured.err

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    tty = Terminal()
    monkeypatch.setattr(sys, "stderr", tty)
    assert main(argv) == 0                        # --json on a terminal: off unless asked
    assert tty.getvalue() == ""
    assert main(argv[:-1]) == 0                   # the text report on a terminal: on
    assert f"queries: {n}/{n} (100%)" in tty.getvalue()


# --- the second stage of the shortlist (LoopParams.shortlist_more) ------------------------------
def test_second_stage_matches_more_neighbours_for_the_weak_queries_only(two_laps):
    """With a shortlist of one scan, the queries whose best candidate is weak match the next
    signature neighbours too and close loops the first stage missed (fails with it off)."""
    one = LoopParams(shortlist=1, propagate=0, pool=0.0)
    off = find_loops(two_laps, params=one)
    on = find_loops(two_laps, params=replace(one, shortlist_more=4))
    for a, b in zip(off.outcomes, on.outcomes):
        assert b.shortlist[:len(a.shortlist)] == a.shortlist
        weak = a.best is None or a.best.score < one.more_below
        n_db = int(np.sum(travel_distances(two_laps) <= on.travel[a.query] - one.min_travel))
        # only the weak queries with a database beyond the first stage get more
        assert len(b.shortlist) == (min(n_db, 5) if weak and n_db > 1 else len(a.shortlist))
        if not weak:     # the same candidates (match_ms aside: a timing)
            assert [replace(c, match_ms=0.0) for c in b.candidates] == \
                [replace(c, match_ms=0.0) for c in a.candidates]
    assert on.summary()["recall_any_threshold"] > off.summary()["recall_any_threshold"]
    assert on.summary()["shortlist_more"] == 4 and off.summary()["more_below"] is None
    # a threshold nobody reaches sends every query with a database to the second stage
    every = find_loops(two_laps, params=replace(one, shortlist_more=1, more_below=99.0))
    assert all(len(o.shortlist) == 2 for o in every.outcomes if len(o.shortlist) and
               np.sum(every.travel <= every.travel[o.query] - one.min_travel) > 1)
    with pytest.raises(ValueError, match="shortlist_more"):
        LoopParams(shortlist_more=-1)


# --- retrieval by descriptor votes ---------------------------------------------------------------
@pytest.fixture(scope="module")
def intel_start():
    """The first 171 scans of Intel with their oriented features (None without the data)."""
    from conftest import INTEL

    from mcsmatch.extraction import extract_features
    from mcsmatch.io.carmen import read_carmen

    if not INTEL.exists():
        pytest.skip(f"real data not found at {INTEL}")
    scans = read_carmen(INTEL).scans[:171]
    return scans, [extract_features(s, oriented=True) for s in scans]


def test_anchor_votes_are_the_global_maps_shortlist_over_the_database(intel_start):
    """The Fenwick blocks give the votes of one index over the prefix: the localiser's own
    shortlist over a map of those scans (set far apart, so no anchor spans two of them)."""
    from mcsmatch.localisation import GlobalMap, MapPlace

    scans, feats = intel_start
    votes = AnchorVotes(feats)
    assert len(votes) == len(scans) and votes.anchors(0) > 0
    for m in (7, 37, 64):
        gmap = GlobalMap([MapPlace(i, Pose2D(100.0 * i, 0.0, 0.0), feats[i], scans[i])
                          for i in range(m)])
        for q in (90, 150):
            mine, v = votes.shortlist(feats[q], m, m)
            assert mine.size >= min(m, 10) - 2 and np.all(np.diff(v) <= 0) and np.all(mine < m)
            assert mine.tolist() == gmap.shortlist(feats[q], m)[:mine.size].tolist()
            assert np.array_equal(votes.votes(feats[q], m)[mine], v)


def test_anchor_votes_find_a_copy_of_the_query_only_inside_the_database(intel_start):
    scans, feats = intel_start
    run = feats[:60] + [feats[150]] + feats[60:100]     # scan 150 copied to position 60
    votes = AnchorVotes(run)
    assert votes.shortlist(feats[150], 61, 5)[0][0] == 60      # its copy, first
    v = votes.votes(feats[150], 60)                       # the database ends before the copy
    assert v.shape == (60,) and 60 not in votes.shortlist(feats[150], 60, 60)[0]
    assert votes.votes(feats[150], 0).shape == (0,)
    assert votes.votes(type(feats[0]).empty(), 61).sum() == 0.0     # no anchor, no vote


def test_rerank_keeps_the_true_scan_the_signature_misses(intel_start):
    """Intel query 170 revisits scans 79-80 (within 3 m and 1 rad): the 20 nearest
    signatures hold neither, the 40 nearest re-ranked by descriptor votes do."""
    from mcsmatch.signature import SignatureIndex, scan_signature

    scans, feats = intel_start
    q = 170
    index = SignatureIndex([scan_signature(s, f) for s, f in zip(scans, feats, strict=True)])
    params = LoopParams()
    travel = travel_distances(scans)
    allowed = (travel <= travel[q] - params.min_travel) & (np.arange(len(scans)) < q)
    xy = np.array([[s.true_pose.x, s.true_pose.y] for s in scans])
    dth = [abs((s.true_pose.inv() @ scans[q].true_pose).theta) for s in scans]
    true = {r for r in np.flatnonzero(allowed).tolist()
            if np.hypot(*(xy[r] - xy[q])) <= params.loop_distance
            and dth[r] <= params.loop_angle}
    assert true
    plain = loop_shortlist(index, q, allowed, params)
    assert len(plain) == params.shortlist and not true & set(plain)
    voted = replace(params, rerank=40)
    reranked = loop_shortlist(index, q, allowed, voted, votes=AnchorVotes(feats), query=feats[q])
    assert len(reranked) == params.shortlist and true & set(reranked)
    # the same 40 neighbours, only reordered
    wide = loop_shortlist(index, q, allowed, replace(params, shortlist=40))
    assert set(reranked) <= set(wide)
    with pytest.raises(ValueError, match="AnchorVotes"):
        loop_shortlist(index, q, allowed, voted)


def test_rerank_must_reach_past_the_shortlist():
    with pytest.raises(ValueError, match="rerank"):
        LoopParams(rerank=10)          # fewer than the 20 matched
    with pytest.raises(ValueError, match="rerank"):
        LoopParams(rerank=-1)
    assert LoopParams(rerank=20).rerank == 20 and LoopParams().rerank == 0


def test_chance_test_off_lets_the_score_judge_every_match(two_laps, serial_result):
    """Without the matcher's chance test (max_nfa None) the matches it refused are scored
    too; the matcher's own max_nfa, when given, wins."""
    off = find_loops(two_laps, matcher="mcs", params=replace(SMALL, chance_test=False))
    assert off.summary()["chance_test"] is False and serial_result.summary()["chance_test"]
    n_on = sum(len(o.candidates) + o.path_rejected for o in serial_result.outcomes)
    n_off = sum(len(o.candidates) + o.path_rejected for o in off.outcomes)
    assert n_off > n_on
    kept = find_loops(two_laps, matcher="mcs", params=replace(SMALL, chance_test=False),
                      matcher_params={"max_nfa": 1.0})
    assert [[(c.ref, c.T_ref_query, c.score) for c in o.candidates] for o in kept.outcomes] == \
        [[(c.ref, c.T_ref_query, c.score) for c in o.candidates] for o in serial_result.outcomes]
    with pytest.raises(ValueError, match="chance_test"):
        LoopParams(chance_test="off")
