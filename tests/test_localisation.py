"""Global localisation (issue 11 item 3): a global map, its descriptor index, the localiser."""

import json

import numpy as np
import pytest

from mcsmatch.errors import MapFormatError, MCSMatchError
from mcsmatch.extraction import extract_features
from mcsmatch.localisation import (
    GlobalMap,
    LocaliseParams,
    Localiser,
    evaluate_localisation,
    mask_scan,
)
from mcsmatch.pose import pose_error


@pytest.fixture(scope="module")
def sim_run():
    from mcsmatch.simulator import simulate_run

    return simulate_run(seed=4, n_scans=160)


@pytest.fixture(scope="module")
def sim_map(sim_run):
    return GlobalMap.from_scans(sim_run.scans, every=10)


def test_map_holds_every_place_in_one_frame(sim_run, sim_map):
    assert len(sim_map) == 16 and [p.scan_index for p in sim_map.places] == list(range(0, 160, 10))
    f0 = sim_map.places[3].features
    world = f0.transformed(sim_map.places[3].T_world_place)
    i0 = int(np.sum([p.features.n_points for p in sim_map.places[:3]]))
    np.testing.assert_allclose(sim_map.world.points[i0:i0 + f0.n_points], world.points)
    assert sim_map.world.oriented is not None
    assert np.all(sim_map.place_of_point[i0:i0 + f0.n_points] == 3)


def test_descriptor_index_returns_the_true_place(sim_run, sim_map):
    """Each map scan, as a query, finds its own place first in the shortlist; a scan between
    two places has one of the two nearest places in its shortlist of three."""
    for k in range(len(sim_map)):
        f = extract_features(sim_run.scans[10 * k], oriented=True)
        assert sim_map.shortlist(f, 1)[0] == k
    hits = 0
    for i in range(5, 155, 10):
        f = extract_features(sim_run.scans[i], oriented=True)
        near = set(sim_map.nearest_places((sim_run.scans[i].true_pose.x,
                                           sim_run.scans[i].true_pose.y), 2).tolist())
        hits += bool(near & set(sim_map.shortlist(f, 3).tolist()))
    assert hits >= 13  # of 15


@pytest.mark.parametrize("matcher", ["single", "mcs", "triad"])
def test_localises_scans_with_no_prior_pose(sim_run, sim_map, matcher):
    loc = Localiser(sim_map, matcher)
    good = 0
    queries = range(3, 157, 11)
    for i in queries:
        r = loc.localise(sim_run.scans[i])
        if r:
            d, a = pose_error(r.T_world_query, sim_run.scans[i].true_pose)
            assert d < 0.5 and a < 0.2, (i, r)  # no false localisation here
            good += 1
    assert good >= (0.8 if matcher != "triad" else 0.5) * len(queries)


def test_evaluate_summary_keys_and_save_load(sim_run, sim_map, tmp_path):
    scans = sim_run.scans[:40]
    out = evaluate_localisation(scans, every=10, matchers=["single"], log="sim")
    s = out["results"][0]
    assert set(s) >= {"matcher", "log", "queries", "map_places", "localised", "correct",
                      "success_rate", "false_rate", "median_ms", "p95_ms"}
    assert s["queries"] == 36 and s["map_places"] == 4
    assert s["success_rate"] == s["correct"] / s["queries"] and s["success_rate"] > 0.8
    # the first query has no scan before it; every later one has a recent path
    assert s["with_path"] == s["queries"] - 1
    alone = evaluate_localisation(scans, every=10, matchers=["single"],
                                  params=LocaliseParams(history=0.0))["results"][0]
    assert alone["with_path"] == 0
    json.dumps(out)
    path = tmp_path / "map.npz"
    sim_map.save(path)
    back = GlobalMap.load(path)
    assert len(back) == len(sim_map)
    np.testing.assert_allclose(back.world.points, sim_map.world.points)
    (tmp_path / "bad.npz").write_bytes(b"not a map")
    with pytest.raises(MapFormatError):
        GlobalMap.load(tmp_path / "bad.npz")
    # empty, cut short, damaged: one clear error each, never numpy's or zipfile's own
    blob = path.read_bytes()
    for name, data, why in (("empty.npz", b"", "empty or cut short"),
                            ("cut.npz", blob[:len(blob) // 3], "a damaged archive"),
                            ("pickle.npz", b"\x80\x04\x95" + bytes(64), "not an .npz archive")):
        (tmp_path / name).write_bytes(data)
        with pytest.raises(MapFormatError, match=f"not a global map saved by .*{why}"):
            GlobalMap.load(tmp_path / name)


def test_cli_localise_degenerate_runs_and_json_without_nan(tmp_path, capsys):
    from mcsmatch.cli import main

    assert main(["localise", "sim", "--max-scans", "-1"]) == 1
    assert "--max-scans must be at least 1" in capsys.readouterr().err
    assert main(["localise", "sim", "--max-scans", "3", "--map-every", "1", "--json"]) == 0
    line = capsys.readouterr().out.strip()
    assert "NaN" not in line and json.loads(line)["success_rate"] is None
    assert main(["localise", "sim", "--max-scans", "3", "--map-every", "1"]) == 0
    assert "0 queries (every scan is a map place" in capsys.readouterr().out
    (tmp_path / "m.npz").write_bytes(b"")
    assert main(["localise", "sim", "--max-scans", "30", "--map", str(tmp_path / "m.npz")]) == 1
    assert "not a global map saved by" in capsys.readouterr().err


def test_mask_scan_and_bad_input(sim_run):
    s = sim_run.scans[10]
    m = mask_scan(s, 0.25, rng=1)
    assert int(np.isfinite(m.ranges).sum()) <= int(0.25 * s.n_beams) + 1
    assert mask_scan(s, 1.0) is s
    with pytest.raises(MCSMatchError, match="visible"):
        mask_scan(s, 1.5)
    with pytest.raises(MCSMatchError, match="map-every"):
        GlobalMap.from_scans(sim_run.scans, every=0)
    with pytest.raises(ValueError, match="unknown localisation matcher"):
        Localiser(GlobalMap.from_scans(sim_run.scans[:20], every=10), "nope")
    with pytest.raises(ValueError):
        LocaliseParams(n_views=0)


@pytest.mark.slow
def test_cli_localise_json(intel_path, tmp_path, capsys):
    from mcsmatch.cli import main

    assert main(["localise", str(intel_path), "--max-scans", "60", "--map-every", "10",
                 "--matcher", "single,mcs", "--json", "--out", str(tmp_path)]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["matcher"] for r in rows] == ["single", "mcs"]
    assert all(r["queries"] == 54 and r["map_places"] == 6 for r in rows)
    assert (tmp_path / "localise_success_vs_distance.png").stat().st_size > 10_000
    assert (tmp_path / "localise_map_single.png").stat().st_size > 10_000
    assert main(["localise", str(intel_path), "--matcher", "nope"]) == 1
    assert "unknown matcher" in capsys.readouterr().err
    assert main(["localise", str(intel_path), "--far-history", "-1"]) == 1
    assert "far_history" in capsys.readouterr().err


def test_success_vs_distance_writes_the_queries_per_bin():
    from matplotlib.figure import Figure

    from mcsmatch.localisation import plot_success_vs_distance

    recs = [{"nearest_place_m": d, "correct": ok}
            for d, ok in [(0.1, True), (0.2, False), (0.7, True), (2.5, False)]]
    out = {"map": {"every": 10}, "results": [{"log": "x"}],
           "records": {"single": recs, "mcs": recs}}
    ax = Figure().subplots()
    plot_success_vs_distance(out, ax, bins=(0.0, 0.5, 1.0, 2.0, 3.0))
    assert [t.get_text() for t in ax.texts] == ["2", "1", "0", "1"]
    y = ax.get_lines()[0].get_ydata()
    assert y[0] == 0.5 and y[1] == 1.0 and np.isnan(y[2]) and y[3] == 0.0


def test_a_query_without_its_path_needs_the_strict_fit(sim_run, sim_map):
    """LocaliseParams.nopath_min_fit: with a path asked for (history > 0) and none there (no
    odometry), the scan alone needs that fit; ``history=0`` keeps ``min_fit``."""
    q = sim_run.scans[47]
    alone = Localiser(sim_map, "single", LocaliseParams(history=0.0)).localise(q)
    assert alone and 0.7 <= alone.fit < 1.0
    strict = LocaliseParams(nopath_min_fit=alone.fit + 1e-6)
    r = Localiser(sim_map, "single", strict).localise(q)
    assert not r and r.reason == f"map fit {alone.fit:.2f} < {alone.fit + 1e-6:g}"
    assert r.T_world_query.as_xytheta() == alone.T_world_query.as_xytheta()
    ok = Localiser(sim_map, "single", LocaliseParams(nopath_min_fit=alone.fit - 1e-6)).localise(q)
    assert ok and ok.T_world_query.as_xytheta() == alone.T_world_query.as_xytheta()
    assert LocaliseParams().nopath_min_fit == 0.92  # the default (how chosen: its docstring)


def test_map_figure_draws_every_query_it_counts(sim_map):
    """The not-localised queries are drawn at their true pose, each wrong estimate is joined to
    its truth (a new user's review: the title counted them, the figure did not show them)."""
    from matplotlib.figure import Figure

    from mcsmatch.localisation import plot_localisation_map

    def rec(pose, truth, accepted, correct):
        return {"pose": pose, "true_pose": truth, "accepted": accepted, "correct": correct}

    recs = [rec([1.0, 2.0, 0.0], [1.1, 2.0, 0.0], True, True),
            rec([5.0, 5.0, 0.0], [9.0, 7.0, 0.1], True, False),  # wrong
            rec([3.0, 3.0, 0.0], [4.0, -1.0, 0.0], False, False),  # rejected
            rec(None, [6.0, -2.0, 0.0], False, False)]  # no candidate at all
    ax = Figure().subplots()
    plot_localisation_map({"records": {"single": recs}}, sim_map, "single", ax)
    assert ax.get_title() == "single: 1 correct, 1 wrong, 2 not localised of 4"
    drawn = {(tuple(ln.get_xdata()), tuple(ln.get_ydata())) for ln in ax.get_lines()}
    assert ((4.0, 6.0), (-1.0, -2.0)) in drawn  # both not localised, at the truth
    assert ((5.0, 9.0), (5.0, 7.0)) in drawn  # the wrong estimate joined to its truth
    assert ((9.0,), (7.0,)) in drawn and ((5.0,), (5.0,)) in drawn
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(t.startswith("not localised (2)") for t in labels)


@pytest.mark.slow
def test_views_are_the_map_scans_with_most_evidence():
    """ACES scan 93, 0.1 m from map place 9 (scan 90): scored at its true pose, the answer must
    rest on the near places. Ranked by the in-view fraction, places 8.5 m and 17 m down the
    corridor won and the true pose scored 0.10 (accepted poses score about 1)."""
    from conftest import DATASETS

    from mcsmatch.cli._common import load_scans
    from mcsmatch.scoring import RangeImage

    aces = DATASETS / "carmen" / "aces-corrected.log.gz"
    if not aces.exists():
        pytest.skip(f"real data not found at {aces}")
    scans = load_scans(str(aces))
    gmap = GlobalMap.from_scans(scans, every=10)
    query = next(s for s in scans if s.index == 93)
    score, views = Localiser(gmap, "single").score_pose(query.true_pose, RangeImage(query))
    near = [v for v in views if np.hypot(*(gmap.positions[v] - [query.true_pose.x,
                                                              query.true_pose.y])) < 1.0]
    assert views[0] in near and len(near) >= 2
    assert score > 1.0


def test_process_pool_gives_the_serial_records_and_progress_reaches_the_total(sim_run):
    from concurrent.futures import ProcessPoolExecutor

    scans = sim_run.scans[:60]
    calls = []
    serial = evaluate_localisation(scans, every=10, matchers=["single", "triad"],
                                   progress=lambda d, t: calls.append((d, t)))
    with ProcessPoolExecutor(max_workers=2) as ex:
        pooled = evaluate_localisation(scans, every=10, matchers=["single", "triad"],
                                       executor=ex, jobs=2)
    timing = {"ms", "cpu_ms"}
    for name in ("single", "triad"):
        a, b = serial["records"][name], pooled["records"][name]
        assert [r["scan"] for r in a] == [r["scan"] for r in b] == [
            s.index for s in scans if s.index % 10]
        assert [{k: v for k, v in r.items() if k not in timing} for r in a] == [
            {k: v for k, v in r.items() if k not in timing} for r in b]
    done = [d for d, _ in calls]
    assert done == sorted(done) and calls[-1] == (2 * 54, 2 * 54)


def test_recent_path_walks_back_along_the_odometry(sim_run):
    """The history of a query: earlier scans within the metres of path, nearest first, at their
    odometry poses in the query's frame; skipped scans still count towards the path."""
    from mcsmatch.localisation import recent_path

    scans = sim_run.scans
    i = 50
    steps = [(scans[k].odometry.inv() @ scans[k + 1].odometry).distance for k in range(i)]
    path = recent_path(scans, i, 2.0, max_scans=100)
    k_back = len(path)
    assert k_back >= 1 and sum(steps[i - k_back:]) <= 2.0 < sum(steps[i - k_back - 1:])
    assert [s.index for s, _ in path] == list(range(i - 1, i - 1 - k_back, -1))
    for s, T in path:
        want = scans[i].odometry.inv() @ s.odometry
        np.testing.assert_allclose(T.as_xytheta(), want.as_xytheta())
    assert len(recent_path(scans, i, 2.0, max_scans=2)) == 2
    skipped = recent_path(scans, i, 2.0, max_scans=100, skip=lambda k: k % 10 == 0)
    assert [s.index for s, _ in skipped] == [s.index for s, _ in path if s.index % 10]
    assert recent_path(scans, i, 0.0) == [] and recent_path(scans, 0, 5.0) == []


@pytest.mark.slow
def test_recent_path_resolves_a_corridor_turned_round():
    """ACES scan 53: alone, its best-fitting candidate is 43 m away and turned 180° (a
    look-alike corridor, fit 0.83); with the scans of its last 16 m of path (the map's own
    scans left out), the answer is accepted at the true pose."""
    from conftest import DATASETS

    from mcsmatch.cli._common import load_scans
    from mcsmatch.localisation import recent_path

    aces = DATASETS / "carmen" / "aces-corrected.log.gz"
    if not aces.exists():
        pytest.skip(f"real data not found at {aces}")
    scans = load_scans(str(aces))
    gmap = GlobalMap.from_scans(scans, every=10)
    i = next(k for k, s in enumerate(scans) if s.index == 53)
    loc = Localiser(gmap, "single")
    alone, _ = loc.candidates(loc.features(scans[i]))
    assert pose_error(alone[0].T_world_query, scans[i].true_pose)[0] > 10.0
    path = recent_path(scans, i, loc.params.history, max_scans=loc.params.history_scans,
                       skip=lambda k: k % 10 == 0)
    assert len(path) >= 5
    r = loc.localise(scans[i], path)
    d, a = pose_error(r.T_world_query, scans[i].true_pose)
    assert r.accepted and d < 0.5 and a < 0.2, r


def _drifted_path(scans, i, per_metre, n=22, skip=10):
    """The scans before ``scans[i]`` (every ``skip``-th left out: the map's) at their true poses
    in its frame, turned about the query by ``per_metre`` rad per metre of path behind it: an
    odometry whose heading drifts."""
    from mcsmatch.geometry import Pose2D

    out, metres = [], 0.0
    for k in range(i - 1, i - 1 - n, -1):
        metres += (scans[k].true_pose.inv() @ scans[k + 1].true_pose).distance
        if k % skip:
            T = scans[i].true_pose.inv() @ scans[k].true_pose
            out.append((scans[k], Pose2D(0.0, 0.0, per_metre * metres) @ T))
    return out


@pytest.mark.parametrize("i", [45, 105])
def test_a_drifting_path_still_yields_the_scans_own_pose(sim_run, sim_map, i):
    """A path whose odometry heading drifts 0.1 rad per metre (0.4 rad at its far end): fitted
    with all its readings, the pose settles 0.09-0.14 rad off; settled with the scan's own
    readings (LocaliseParams.settle_turn), the answer is the scan's pose."""
    scans = sim_run.scans
    path = _drifted_path(scans, i, 0.1)
    old = Localiser(sim_map, "single", LocaliseParams(settle_turn=-1.0)).localise(scans[i], path)
    assert pose_error(old.T_world_query, scans[i].true_pose)[1] > 0.08
    r = Localiser(sim_map, "single").localise(scans[i], path)
    d, a = pose_error(r.T_world_query, scans[i].true_pose)
    assert r.accepted and d < 0.03 and a < 0.02, r


def test_settle_finds_the_scans_pose_from_a_turned_one(sim_run, sim_map):
    """From 0.25 rad and 0.15 m off (a drifted path's pose), the scan's own readings bring the
    pose back; a pose turned by more than ``turn`` is only refined by ICP; no readings: the
    pose is returned unchanged with a NaN fit."""
    from mcsmatch.geometry import Pose2D

    q = sim_run.scans[75]
    loc = Localiser(sim_map, "single")
    pts = loc.features(q).oriented.scan_points
    off = q.true_pose @ Pose2D(0.15, 0.0, 0.25)
    T, f = loc.settle(off, pts)
    d, a = pose_error(T, q.true_pose)
    assert d < 0.03 and a < 0.01 and f > 0.8
    assert f > float(sim_map.fits([off], pts)[0])
    T, f = loc.settle(off, np.zeros((0, 2)))
    assert T is off and np.isnan(f)
    with pytest.raises(ValueError, match="settle_turn"):
        LocaliseParams(settle_turn=float("nan"))


@pytest.mark.slow
def test_csail_drifted_path_pose_is_settled_by_the_scan(csail_far):
    """CSAIL scan 61 with its 18 scans of path: the path's best pose was the right place
    0.30 rad off (accepted, a false localisation); settled by the scan it is within 0.05 m and
    0.01 rad of the corrected pose."""
    scans, gmap = csail_far
    q, path, _ = _paths(scans, 61)
    old = Localiser(gmap, "single", LocaliseParams(settle_turn=-1.0)).localise(q, path)
    assert pose_error(old.T_world_query, q.true_pose)[1] > 0.2
    r = Localiser(gmap, "single").localise(q, path)
    d, a = pose_error(r.T_world_query, q.true_pose)
    assert r.accepted and d < 0.05 and a < 0.01, r


def test_refine_many_gives_refine_pose_by_pose(sim_run, sim_map):
    """The batched ICP of the path's candidates is :meth:`GlobalMap.refine` of each (same
    poses and fits to rounding), including a pose too far off to move (given back as is)."""
    from mcsmatch.geometry import Pose2D

    q = sim_run.scans[75]
    pts = extract_features(q, oriented=True).oriented.scan_points
    rng = np.random.default_rng(3)
    poses = [q.true_pose @ Pose2D(*rng.normal(0.0, [0.3, 0.3, 0.1])) for _ in range(6)]
    poses.append(Pose2D(1e3, 1e3, 0.0))  # outside the map raster: nothing to pair with
    many = sim_map.refine_many(poses, pts)
    for T, (T_b, f_b) in zip(poses, many, strict=True):
        T_a, f_a = sim_map.refine(T, pts)
        np.testing.assert_allclose(T_b.as_xytheta(), T_a.as_xytheta(), atol=1e-9)
        assert f_a == pytest.approx(f_b, abs=1e-12)
    assert many[-1][0] is poses[-1] and many[-1][1] == 0.0
    assert pose_error(many[0][0], q.true_pose)[0] < pose_error(poses[0], q.true_pose)[0]
    assert all(np.isnan(f) for _, f in sim_map.refine_many(poses[:2], np.zeros((2, 2))))


@pytest.mark.parametrize("i", [75, 155])
def test_chain_fits_follow_a_long_drifting_path(sim_run, sim_map, i):
    """60 scans (12 m) of path whose odometry heading drifts 0.02 rad per metre: placed by
    odometry in one piece they fit the map 0.31-0.34 at the true pose; fitted piecewise (2 m
    pieces, each settled where the next left off) 0.85 or more, with every piece above 0.75,
    while the pose 3 m off stays below 0.25, and every piece settles within 0.3 (m + rad) of
    a scan's true pose (the oldest scan placed by odometry is 2.3-3.1 off). One piece as long
    as the path is the rigid fit settled once: the drift is left in."""
    from mcsmatch.geometry import Pose2D

    path = _drifted_path(sim_run.scans, i, 0.02, n=60)
    T = sim_run.scans[i].true_pose
    loc = Localiser(sim_map, "single")
    pts = np.concatenate([Tq.apply(s.points()) for s, Tq in path])
    assert float(sim_map.fits([T], pts)[0]) < 0.4
    (good, pieces), (wrong, _) = loc.chain_fits([T, T @ Pose2D(3.0, 0.0, 0.0)], path,
                                                segment=2.0)
    assert good > 0.85 and min(f for _, f, _ in pieces) > 0.75 and wrong < 0.25
    assert len(pieces) == 6 and sum(n for n, *_ in pieces) <= 6 * loc.params.far_readings
    # each piece settled onto the true pose of a scan of the path (the drift undone)
    for _, _, W in pieces:
        assert min(sum(pose_error(W, s.true_pose)) for s, _ in path) < 0.3
    one, = loc.chain_fits([T], path, segment=100.0)
    assert len(one[1]) == 1 and one[0] < 0.6
    assert loc.chain_fits([T], [])[0][0] != loc.chain_fits([T], [])[0][0]  # NaN: no piece
    with pytest.raises(ValueError, match="far_segment"):
        LocaliseParams(far_segment=0.0)


def _real_log(name: str):
    """A real log's scans and its map of every 10th scan (skipped without the data)."""
    from conftest import DATASETS

    from mcsmatch.cli._common import load_scans

    path = DATASETS / "carmen" / f"{name}-corrected.log.gz"
    if not path.exists():
        pytest.skip(f"real data not found at {path}")
    scans = load_scans(str(path))
    return scans, GlobalMap.from_scans(scans, every=10)


@pytest.fixture(scope="module")
def aces_far():
    """ACES and its map of every 10th scan (the queries' paths are taken by each test)."""
    return _real_log("aces")


@pytest.mark.slow
@pytest.mark.parametrize("index, before, after", [
    (264, "ambiguous", True),   # a rival 39 m away fits 16 m of path within 6 %
    (336, "ambiguous", True),   # a rival scores as well as the truth
    (268, "accepted", False),   # the corridor turned 180°, accepted with no rival in sight
])
def test_longer_path_tells_the_aces_twins_apart(aces_far, index, before, after):
    """ACES: judged on 48 m of path fitted piecewise (LocaliseParams.far_history), a query the
    16 m path left ambiguous is accepted at its true pose, and one the 16 m path accepted 35 m
    and 180° off (the look-alike corridor) is rejected; with ``far_history=0`` (the rule
    off) the path's rules decide as before."""
    from mcsmatch.localisation import recent_path

    scans, gmap = aces_far
    i = next(k for k, s in enumerate(scans) if s.index == index)
    p = LocaliseParams()
    path = recent_path(scans, i, p.history, max_scans=p.history_scans,
                       skip=lambda k: k % 10 == 0)
    far = recent_path(scans, i, p.far_history, max_scans=p.far_history_scans,
                      skip=lambda k: k % 10 == 0)
    assert len(far) > len(path)
    old = Localiser(gmap, "single", LocaliseParams(far_history=0.0)).localise(
        scans[i], path, far)
    assert old.reason.startswith(before) and np.isnan(old.far_fit), old
    r = Localiser(gmap, "single").localise(scans[i], path, far)
    d, a = pose_error(r.T_world_query, scans[i].true_pose)
    assert r.accepted is after and r.far_fit >= p.path_min_fit or not after, r
    if after:
        assert d < 0.5 and a < 0.2 and not r.far_rival_fit >= 0.9 * r.far_fit, r
    else:
        assert d > 10.0, r


@pytest.fixture(scope="module")
def csail_far():
    return _real_log("csail")


def _paths(scans, index):
    from mcsmatch.localisation import recent_path

    i = next(k for k, s in enumerate(scans) if s.index == index)
    p = LocaliseParams()
    path = recent_path(scans, i, p.history, max_scans=p.history_scans,
                       skip=lambda k: k % 10 == 0)
    far = recent_path(scans, i, p.far_history, max_scans=p.far_history_scans,
                      skip=lambda k: k % 10 == 0)
    return scans[i], path, far


@pytest.mark.slow
def test_longer_path_accepts_a_drifted_csail_path(csail_far):
    """CSAIL query 376: its 16 m of path fit 0.28 at the right place (odometry drift; below
    ``path_min_fit``, rejected); fitted piecewise over 48 m it fits 0.41 (no other candidate
    fits the 16 m path within 0.85 of it): accepted within 0.5 m / 0.2 rad."""
    scans, gmap = csail_far
    q, path, far = _paths(scans, 376)
    old = Localiser(gmap, "single", LocaliseParams(far_history=0.0)).localise(q, path, far)
    assert not old.accepted and old.reason.startswith("map fit"), old
    r = Localiser(gmap, "single").localise(q, path, far)
    d, a = pose_error(r.T_world_query, q.true_pose)
    assert r.accepted and d < 0.5 and a < 0.2 and r.far_fit > 0.35, r
    assert not r.far_rival_fit >= 0.9 * r.far_fit, r


@pytest.mark.slow
def test_longer_path_needs_no_sensor_model_score(csail_far):
    """CSAIL query 377: the scan's beams disagree with the map's views (score below 0, the
    path's rules reject it), but 48 m of path fit 0.41 there and nothing else comes close:
    accepted at the true pose; the score is still reported."""
    scans, gmap = csail_far
    q, path, far = _paths(scans, 377)
    old = Localiser(gmap, "single", LocaliseParams(far_history=0.0)).localise(q, path, far)
    assert not old.accepted, old
    r = Localiser(gmap, "single").localise(q, path, far)
    d, a = pose_error(r.T_world_query, q.true_pose)
    assert r.accepted and r.score < 0.0 and d < 0.5 and a < 0.2, r


@pytest.mark.slow
def test_contenders_settling_onto_one_pose_are_one_answer(csail_far):
    """CSAIL query 259: its two best contenders are path poses 0.25 rad apart that fit the
    48 m path alike (0.44), and the scan settles both onto the true pose: one answer,
    accepted, not ambiguous."""
    from mcsmatch.localisation import different_answers

    scans, gmap = csail_far
    q, path, far = _paths(scans, 259)
    loc = Localiser(gmap, "single")
    cands, _ = loc.candidates(loc.features(q), history=[(loc.features(h), T) for h, T in path])
    a = cands[0]
    b = next(c for c in cands if different_answers(c.T_world_query, a.T_world_query))
    fa, fb = (f for f, _ in loc.chain_fits([a.T_world_query, b.T_world_query], far))
    assert min(fa, fb) >= 0.9 * max(fa, fb)  # the rivals' rule alone would call it ambiguous
    pts = loc.features(q).oriented.scan_points
    assert not different_answers(loc.settle(a.T_world_query, pts)[0],
                                 loc.settle(b.T_world_query, pts)[0])
    r = loc.localise(q, path, far)
    d, e = pose_error(r.T_world_query, q.true_pose)
    assert r.accepted and d < 0.5 and e < 0.2, r


@pytest.mark.slow
@pytest.mark.parametrize("index, before", [
    (185, "fit over"),   # the contenders 2.8 m along the corridor fit 48 m of path 0.20
    (336, "ambiguous"),  # the right corridor's contender 1.4 m off, the block turned 180° ties
    (339, "accepted"),   # the block turned 180° (8 m off) accepted at 0.32 < 0.3 / 0.9
])
def test_a_rejected_answer_is_searched_again_along_the_heading(csail_far, index, before):
    """CSAIL: the right corridor's contenders of these queries sit 1.4-2.8 m along it from the
    truth (ICP's 0.3 m gates cannot move them), so the longer path rejects the answer, or
    accepts the block turned 180° at a fit below 0.3 / 0.9 (339); the second search
    (LocaliseParams.far_shift) shifts each contender along its heading, and the shifted pose
    fits the 48 m path 0.46-0.49: accepted within 0.5 m / 0.2 rad. With ``far_shift=0`` (the
    rule off) the answer stays as it was (rejected, or 8 m off)."""
    scans, gmap = csail_far
    q, path, far = _paths(scans, index)
    old = Localiser(gmap, "single", LocaliseParams(far_shift=0.0)).localise(q, path, far)
    assert old.reason.startswith(before) and old.shift == 0.0, old
    assert not old.accepted or (pose_error(old.T_world_query, q.true_pose)[0] > 5.0
                                and old.far_fit < 0.3 / 0.9), old
    r = Localiser(gmap, "single").localise(q, path, far)
    d, a = pose_error(r.T_world_query, q.true_pose)
    assert r.accepted and d < 0.5 and a < 0.2 and r.shift != 0.0, r
    assert r.far_fit > 0.4 and not r.far_rival_fit >= 0.9 * r.far_fit, r
    assert "shift along the heading" in r.reason


@pytest.mark.slow
def test_the_second_search_is_singles_only(aces_far):
    """ACES query 64 with ``mcs``: its contenders (one per shortlisted place) are all the
    corridor 31 m away and fit 48 m of path 0.23 (rejected); shifted along the heading, one
    would fit 0.31 with no true contender left to be its runner-up, a false answer. The second
    search is not run for ``mcs`` (or ``triad``): still rejected, nothing shifted."""
    scans, gmap = aces_far
    q, path, far = _paths(scans, 64)
    r = Localiser(gmap, "mcs").localise(q, path, far)
    assert not r.accepted and r.shift == 0.0 and r.reason.startswith("fit over"), r
    loc = Localiser(gmap, "mcs")
    cands, _ = loc.candidates(loc.features(q), history=[(loc.features(h), T) for h, T in path])
    more = loc.shifted_contenders(cands[:1], far)
    assert more and pose_error(more[0][0].T_world_query, q.true_pose)[0] > 20.0


def test_far_shift_parameters_are_checked():
    """Bad second-search parameters are refused with the parameter's name."""
    for bad in ({"far_shift": -1.0}, {"far_shift_step": 0.0}, {"far_shift": float("nan")}):
        with pytest.raises(ValueError, match="far_shift"):
            LocaliseParams(**bad)


def test_a_longer_path_without_readings_rejects_with_a_reason(sim_run, sim_map):
    """Degenerate input: the longer path's scans read nothing (every beam unknown). No piece
    can be fitted, the fit over it is NaN, and the answer is rejected saying so (not raised);
    the same scans as a recent path of readings give an accepted answer."""
    scans = sim_run.scans
    path = _drifted_path(scans, 105, 0.0, n=22)
    far = _drifted_path(scans, 105, 0.0, n=60)
    blank = [(mask_scan(s, 0.0), T) for s, T in far]
    loc = Localiser(sim_map, "single")
    r = loc.localise(scans[105], path, blank)
    assert not r.accepted and np.isnan(r.far_fit) and "fit over" in r.reason, r
    ok = loc.localise(scans[105], path, far)
    d, a = pose_error(ok.T_world_query, scans[105].true_pose)
    assert ok.accepted and ok.far_fit > 0.8 and d < 0.1 and a < 0.05, ok


@pytest.mark.slow
def test_the_path_pose_stays_when_the_scan_cannot_tell(csail_far):
    """CSAIL query 243: the scan sees a room the map's scans hardly saw; it fits the path's pose
    (0.11 m / 0.196 rad from the corrected pose) 0.21 and its best turn 0.22, 0.24 rad further
    round. With ``settle_keep=0`` (the rule off) the settled pose is the answer: accepted,
    0.44 rad off (wrong); by default the path's pose stays (the scan fits it within 0.9 of the
    settled pose): accepted within 0.5 m / 0.2 rad."""
    scans, gmap = csail_far
    q, path, far = _paths(scans, 243)
    old = Localiser(gmap, "single", LocaliseParams(settle_keep=0.0)).localise(q, path, far)
    d, a = pose_error(old.T_world_query, q.true_pose)
    assert old.accepted and a > 0.4, old
    loc = Localiser(gmap, "single")
    r = loc.localise(q, path, far)
    d, a = pose_error(r.T_world_query, q.true_pose)
    assert r.accepted and d < 0.5 and a < 0.2, r
    pts = loc.features(q).oriented.scan_points
    f_answer, f_old = gmap.fits([r.T_world_query, old.T_world_query], pts)
    assert 0.9 * f_old <= f_answer < f_old  # the scan fits the settled pose only a little better


def test_settle_keep_is_checked():
    """``settle_keep`` outside [0, 1] is refused with its name."""
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="settle_keep"):
            LocaliseParams(settle_keep=bad)
