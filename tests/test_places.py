"""Topological map: construction, file format (round trip, corrupt files), place selection,
distinctiveness, recognition with the odometry, none and mutual gates."""

from __future__ import annotations

import gzip
import json
import math

import numpy as np
import pytest

from mcsmatch.errors import MapFormatError, ScanError
from mcsmatch.features import FeatureSet
from mcsmatch.geometry import Pose2D
from mcsmatch.matching import get_matcher
from mcsmatch.places import (
    MAP_VERSION,
    Place,
    TopologicalMap,
    choose_places,
    choose_places_evenly,
    distinctiveness,
    information_matrix,
    match_places,
    mutual_validation,
    path_lengths,
    recognise_run,
)
from mcsmatch.scan import Scan


def _world(rng, n=60, extent=30.0):
    return rng.uniform(-extent / 2, extent / 2, (n, 2))


def _features_at(world, T_world_scan, rng, *, radius=8.0, sigma=0.02):
    local = T_world_scan.inv().apply(world)
    keep = np.hypot(*local.T) < radius
    return FeatureSet.from_points(local[keep] + rng.normal(0, sigma, (int(keep.sum()), 2)))


def _run(rng, n=12, step=1.0, odom_error=0.0):
    """Scans along the x axis (true poses), odometry offset by a growing error."""
    world = _world(rng)
    scans, feats = [], []
    for i in range(n):
        T = Pose2D(-5.0 + step * i, 0.0, 0.05 * i)
        odo = Pose2D(T.x + odom_error * i, T.y, T.theta)
        ranges = np.where(np.arange(5) == 2, np.inf, 1.0 + 0.1 * i)
        scans.append(Scan.from_fov(ranges, true_pose=T, odometry=odo, index=i))
        feats.append(_features_at(world, T, rng))
    return world, scans, feats


# ---- map and file format -------------------------------------------------------------------
def test_from_run_places_edges_and_poses(rng):
    _, scans, feats = _run(rng)
    m = TopologicalMap.from_run(scans, [8, 2, 5, 2], features=feats)
    assert m.scan_indices == (2, 5, 8) and m.ids == ("p0", "p1", "p2")
    assert [(e.a, e.b) for e in m.edges] == [("p0", "p1"), ("p1", "p2")]
    e = m.edges[0]
    assert e.length == pytest.approx(3.0)
    assert e.T_a_b.isclose(scans[2].odometry.inv() @ scans[5].odometry, atol=1e-12)
    assert m["p1"].pose == scans[5].odometry and m["p1"].true_pose == scans[5].true_pose
    assert m.neighbours("p1") == ["p0", "p2"]
    g = m.to_networkx()
    assert g.number_of_nodes() == 3 and g.number_of_edges() == 2
    with pytest.raises(ScanError, match="outside the run"):
        TopologicalMap.from_run(scans, [99], features=feats)
    with pytest.raises(KeyError, match="no place"):
        m["nope"]


def test_duplicate_ids_and_dangling_edges_rejected(rng):
    f = FeatureSet.from_points(rng.normal(size=(4, 2)))
    with pytest.raises(ScanError, match="duplicate"):
        TopologicalMap((Place("a", 0, f), Place("a", 1, f)))
    from mcsmatch.places import Edge

    with pytest.raises(ScanError, match="unknown place"):
        TopologicalMap((Place("a", 0, f),), (Edge("a", "b", Pose2D(), 1.0),))


@pytest.mark.parametrize("name", ["map.json", "map.json.gz"])
def test_save_load_round_trip(rng, tmp_path, name):
    _, scans, feats = _run(rng)
    lines = FeatureSet.from_arrays(points=[[1.0, 2.0], [3.0, -1.0]], point_kinds=[0, 1],
                                   line_rho=[2.0], line_alpha=[0.3])
    feats[4] = lines
    m = TopologicalMap.from_run(scans, [1, 4, 9], features=feats, scores=list(range(12)),
                                meta={"log": "test"})
    path = tmp_path / name
    m.save(path)
    if name.endswith(".gz"):
        assert path.read_bytes()[:2] == b"\x1f\x8b"
    back = TopologicalMap.load(path)
    assert back.ids == m.ids and back.scan_indices == m.scan_indices
    assert back.meta["log"] == "test"
    for a, b in zip(m.places, back.places):
        np.testing.assert_array_equal(a.features.points, b.features.points)
        np.testing.assert_array_equal(a.features.point_kinds, b.features.point_kinds)
        np.testing.assert_array_equal(a.features.line_rho, b.features.line_rho)
        np.testing.assert_array_equal(a.features.line_endpoints, b.features.line_endpoints)
        assert a.pose == b.pose and a.odometry == b.odometry and a.true_pose == b.true_pose
        assert a.score == b.score
        np.testing.assert_array_equal(a.scan.ranges, b.scan.ranges)  # inf survives
        assert np.isinf(b.scan.ranges[2])
    assert [(e.a, e.b, e.T_a_b, e.length) for e in back.edges] == \
        [(e.a, e.b, e.T_a_b, e.length) for e in m.edges]


def _good_doc(rng):
    _, scans, feats = _run(rng, n=4)
    return TopologicalMap.from_run(scans, [0, 2], features=feats, keep_scans=False).to_dict()


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d.update(format="something.else"), "not a mcsmatch topological map"),
    (lambda d: d.update(version=MAP_VERSION + 1), "newer than this mcsmatch supports"),
    (lambda d: d.update(version=True), "positive integer"),
    (lambda d: d.update(places="oops"), "must be lists"),
    (lambda d: d["places"][0]["features"].update(points=[[1.0, 2.0, 3.0]]), "bad features"),
    (lambda d: d["places"][0]["features"].pop("line_rho"), "features lack"),
    (lambda d: d["places"][0].update(pose=[1.0, "x", 0.0]), "finite number"),
    (lambda d: d["places"][1].update(id=d["places"][0]["id"]), "duplicate place id"),
    (lambda d: d["edges"][0].update(b="ghost"), "unknown place"),
    (lambda d: d["places"][0].update(scan_index=1.5), "scan_index"),
])
def test_corrupt_or_foreign_documents_rejected(rng, tmp_path, mutate, message):
    doc = _good_doc(rng)
    mutate(doc)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(MapFormatError, match=message):
        TopologicalMap.load(path)


def test_unreadable_files_rejected(rng, tmp_path):
    m = TopologicalMap.from_dict(_good_doc(rng))
    good = tmp_path / "m.json.gz"
    m.save(good)
    raw = good.read_bytes()
    truncated = tmp_path / "trunc.json.gz"
    truncated.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(MapFormatError, match="not a readable map"):
        TopologicalMap.load(truncated)
    text = tmp_path / "text.json"
    text.write_text("{not json")
    with pytest.raises(MapFormatError, match="not a readable map"):
        TopologicalMap.load(text)
    npz = tmp_path / "global.npz"  # the other command's map: say which command takes it
    np.savez(npz, a=np.zeros(3))
    with pytest.raises(MapFormatError, match="localise --save-map.*evaluate --save-map"):
        TopologicalMap.load(npz)
    foreign = tmp_path / "list.json.gz"
    foreign.write_bytes(gzip.compress(b"[1, 2, 3]"))
    with pytest.raises(MapFormatError, match="not a mcsmatch"):
        TopologicalMap.load(foreign)
    with pytest.raises(OSError):
        TopologicalMap.load(tmp_path / "missing.json")


# ---- place selection ----------------------------------------------------------------------
def test_path_lengths_and_even_choice(rng):
    _, scans, _ = _run(rng, n=11, step=0.5)
    L = path_lengths(scans)
    assert L[0] == 0 and L[-1] == pytest.approx(5.0)
    idx = choose_places_evenly(scans, 5)
    assert idx == [1, 3, 5, 7, 9]
    with pytest.raises(ValueError):
        choose_places_evenly(scans, 0)


def test_information_matrix_sees_degenerate_geometry():
    # two parallel walls (a corridor): nothing constrains motion along them
    corridor = FeatureSet.from_arrays(line_rho=[1.0, 1.0], line_alpha=[math.pi / 2, -math.pi / 2])
    lam = np.linalg.eigvalsh(information_matrix(corridor))
    assert lam[0] == pytest.approx(0.0, abs=1e-12) and lam[-1] > 1.0
    corner = FeatureSet.from_arrays(line_rho=[1.0, 1.0], line_alpha=[0.0, math.pi / 2])
    assert np.linalg.eigvalsh(information_matrix(corner))[0] > 0.5
    # points: closed form for two points at (1, 0) and (-1, 0): diag(2, 2, 2)
    two = FeatureSet.from_points([[1.0, 0.0], [-1.0, 0.0]])
    np.testing.assert_allclose(information_matrix(two), np.diag([2.0, 2.0, 2.0]))
    np.testing.assert_allclose(information_matrix(two, np.array([0.5, 0.5])),
                               np.diag([1.0, 1.0, 1.0]))


def test_distinctiveness_weights_stable_features(rng):
    world = _world(rng)
    poses = [Pose2D(0.3 * i, 0.0, 0.0) for i in range(5)]
    stable = [_features_at(world, T, rng) for T in poses]
    # the same middle scan but its neighbours see a different world: nothing is re-observed
    other = _world(np.random.default_rng(99))
    unstable = [_features_at(other, T, rng) for T in poses]
    unstable[2] = stable[2]
    d_stable = distinctiveness(stable, poses, 2)
    d_unstable = distinctiveness(unstable, poses, 2)
    assert d_stable.n_features == d_unstable.n_features == stable[2].n_features
    assert d_stable.stability > 0.9 and d_unstable.stability < 0.3
    assert d_stable.score > 3 * d_unstable.score
    empty = distinctiveness([FeatureSet.empty()], [None], 0)
    assert empty.score == 0.0 and empty.n_features == 0


def test_choose_places_one_per_stretch_and_no_revisit_duplicates(rng):
    world = _world(rng, n=80, extent=40.0)
    # out 10 m and back: the return leg revisits the places of the outward leg
    xs = list(np.arange(0.0, 10.0, 0.5)) + list(np.arange(10.0, -0.01, -0.5))
    scans, feats = [], []
    for i, x in enumerate(xs):
        T = Pose2D(float(x), 0.0, 0.0)
        scans.append(Scan.from_fov([1.0, 1.0, 1.0], odometry=T, true_pose=T, index=i))
        feats.append(_features_at(world, T, rng, radius=10.0))
    feats[3] = FeatureSet.from_points(feats[3].points[:2])  # too few features
    idx, scores = choose_places(scans, feats, spacing=2.0, return_scores=True)
    assert len(scores) == len(scans)
    L = path_lengths(scans)
    assert 3 not in idx
    # at most one place per 2 m stretch, and none of the return leg duplicates an earlier one
    assert len({int(L[i] // 2.0) for i in idx}) == len(idx)
    poses = [scans[i].odometry for i in idx]
    for a in range(len(poses)):
        for b in range(a + 1, len(poses)):
            assert math.hypot(poses[a].x - poses[b].x, poses[a].y - poses[b].y) >= 1.0
    assert all(xs[i] <= 10.0 for i in idx) and len(idx) >= 4
    # in each stretch, the chosen scan beats every eligible scan of the stretch that is not
    # within the separation of another place (those were open to choice)
    for i in idx:
        others = [scans[c].odometry for c in idx if c != i]
        same = [j for j in range(len(scans)) if int(L[j] // 2.0) == int(L[i] // 2.0)
                and feats[j].n_features >= 6
                and all(abs(scans[j].odometry.x - o.x) >= 1.0 for o in others)]
        assert all(scores[i] >= scores[j] for j in same)
    first = choose_places(scans, feats, spacing=2.0, method="distance")
    assert first[0] == 0


# ---- recognition ------------------------------------------------------------------------
def test_match_places_gates(rng):
    world, scans, feats = _run(rng, n=10, step=0.5)
    m = TopologicalMap.from_run(scans, [2, 7], features=feats)
    matcher = get_matcher("triad", min_matches=4)
    got = match_places(feats[3], m, matcher, odometry=scans[3].odometry, gate="odometry")
    assert [pm.place_id for pm in got] == ["p0", "p1"] and all(got)
    truth = scans[2].true_pose.inv() @ scans[3].true_pose
    assert got[0].result.T_ref_query.isclose(truth, atol=0.1, atol_theta=0.02)
    assert got[0].predicted.isclose(truth, atol=1e-9)
    # a bad prediction (odometry 3 m off) makes the odometry gate reject, not the plain rule
    off = scans[3].odometry @ Pose2D(3.0, 0.0, 0.0)
    gated = match_places(feats[3], m, matcher, odometry=off, gate="odometry")
    plain = match_places(feats[3], m, matcher, odometry=off, gate="none")
    assert not any(gated) and all(pm.candidate for pm in gated) and all(plain)
    # window: only places within 1 m of the predicted pose are tried
    near = match_places(feats[3], m, matcher, odometry=scans[3].odometry, window=1.0)
    assert [pm.place_id for pm in near] == ["p0"]
    assert match_places(feats[3], m, matcher, exclude=["p0"], gate="none")[0].place_id == "p1"
    with pytest.raises(ValueError, match="gate"):
        match_places(feats[3], m, matcher, gate="bogus")


def test_mutual_validation_needs_agreeing_places(rng):
    world, scans, feats = _run(rng, n=10, step=0.5)
    matcher = get_matcher("triad", min_matches=4)
    m = TopologicalMap.from_run(scans, [2, 5, 7], features=feats, pose_source="true_pose")
    got = match_places(feats[4], m, matcher, gate="mutual")
    assert all(got) and set(got[0].validated_by) == {"p1", "p2"}
    # move one place in the map by 2 m: it no longer agrees with the others
    moved = [p if p.id != "p2" else Place(p.id, p.scan_index, p.features,
                                          pose=p.pose @ Pose2D(2.0, 0.0, 0.0))
             for p in m.places]
    m2 = TopologicalMap(tuple(moved))
    got2 = {pm.place_id: pm for pm in match_places(feats[4], m2, matcher, gate="mutual")}
    assert got2["p0"] and got2["p1"] and not got2["p2"]
    assert got2["p2"].candidate
    valid = mutual_validation(list(got2.values()), m2, min_support=2)
    assert valid == {}
    # one place alone can never validate itself
    single = TopologicalMap((m.places[0],))
    assert not any(match_places(feats[4], single, matcher, gate="mutual"))


def test_recognise_run_excludes_own_scan(rng):
    _, scans, feats = _run(rng, n=6, step=0.5)
    m = TopologicalMap.from_run(scans, [2], features=feats)
    out = recognise_run(scans, m, get_matcher("triad"), features=feats, gate="none")
    assert [len(x) for x in out] == [1, 1, 0, 1, 1, 1]
    assert out[3][0] and out[3][0].place_id == "p0"
    with_own = recognise_run(scans, m, get_matcher("triad"), features=feats, exclude_own=False)
    assert len(with_own[2]) == 1 and with_own[2][0].result.n_matched == feats[2].n_points
    with pytest.raises(ScanError):
        recognise_run(scans, m, get_matcher("triad"), features=feats[:3])


def test_revisit_in_the_opposite_direction_is_a_new_place(rng):
    world = _world(rng, n=120, extent=40.0)
    out = [Pose2D(float(x), 0.0, 0.0) for x in np.arange(0.0, 10.0, 0.5)]
    back = [Pose2D(float(x), 0.0, math.pi) for x in np.arange(10.0, -0.01, -0.5)]
    scans, feats = [], []
    for i, T in enumerate(out + back):
        scans.append(Scan.from_fov([1.0, 1.0, 1.0], odometry=T, true_pose=T, index=i))
        feats.append(_features_at(world, T, rng, radius=10.0))
    n_out = len(out)
    by_pose = choose_places(scans, feats, spacing=2.0, same_heading=math.pi / 2)
    by_position = choose_places(scans, feats, spacing=2.0)
    back_by_pose = [i for i in by_pose if i >= n_out]
    back_by_position = [i for i in by_position if i >= n_out]
    # facing the other way, the way back gets places of its own next to the outward ones
    assert len(back_by_pose) > len(back_by_position)
    near_out = [i for i in back_by_pose
                if min(abs(scans[i].odometry.x - scans[j].odometry.x) for j in by_pose
                       if j < n_out) < 1.0]
    assert near_out


def test_odometry_anchor_uses_the_shorter_odometry_path():
    from mcsmatch.places import OdometryAnchor

    f = FeatureSet.from_points([[1.0, 0.0], [0.0, 1.0], [2.0, 2.0]])
    # places a (scan 0) and b (scan 10) along a straight 10 m run; odometry = truth + offset
    a = Place("a", 0, f, pose=Pose2D(0, 0, 0), odometry=Pose2D(0, 0, 0))
    b = Place("b", 10, f, pose=Pose2D(10, 0, 0), odometry=Pose2D(10, 0, 0))
    m = TopologicalMap((a, b))
    lengths = np.arange(0.0, 41.0)  # scan i at i metres of path
    anchor = OdometryAnchor(m, lengths)
    assert anchor.predict(b, Pose2D(12, 0, 0)) == predicted_pose_b(12)  # no anchor yet: raw
    # recognise a at scan 30 (a revisit; odometry there has drifted 2 m)
    anchor.current = 30
    anchor.update("a", Pose2D(0.0, 0.0, 0.0), odometry=Pose2D(2.0, 0.0, 0.0))
    # scan 31, 1 m on: for b, the anchored path (1 m + 10 m between a and b) beats the raw one
    # (21 m since b's scan), and the anchored prediction is drift-free
    anchor.current = 31
    assert anchor.predict(b, Pose2D(3.0, 0.0, 0.0)).isclose(Pose2D(-9.0, 0.0, 0.0))
    # scan 11, just after b on the first pass: raw (1 m) beats anchored (|11-30| + 10 m)
    anchor.current = 11
    assert anchor.predict(b, Pose2D(11.0, 0.0, 0.0)).isclose(Pose2D(1.0, 0.0, 0.0))
    # without lengths the anchor is always used
    plain = OdometryAnchor(m)
    plain.update("a", Pose2D(0.0, 0.0, 0.0), odometry=Pose2D(2.0, 0.0, 0.0))
    assert plain.predict(b, Pose2D(11.0, 0.0, 0.0)).isclose(Pose2D(-1.0, 0.0, 0.0))


def predicted_pose_b(x):
    return Pose2D(10, 0, 0).inv() @ Pose2D(x, 0, 0)
