"""Live ``mcsmatch capture --map`` against the SICK emulator on a real pseudo-terminal, every
printed recognition judged against the emulator's true pose of its scan (issue 9, "Live")."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mcsmatch.devices.emulation import SentScan, SimulatedScans
from mcsmatch.devices.live import (
    FALSE_GATE,
    Recognition,
    judge,
    pair_log_with_sent,
    parse_recognitions,
    run_live,
    sim_map,
)
from mcsmatch.geometry import Pose2D
from mcsmatch.scan import Scan

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def corridor_map(tmp_path_factory):
    path = tmp_path_factory.mktemp("live") / "sim0.map.json.gz"
    tmap = sim_map(0)
    tmap.save(path)
    return path, tmap


@pytest.mark.slow
def test_live_capture_map_recognitions_are_true(corridor_map, tmp_path):
    """A few seconds of the LMS at its full rate (500 kbit/s, 37.5 scans/s) past the corridor's
    places: the real CLI recognises, and no recognition it prints is false."""
    path, tmap = corridor_map
    # route time 13 s: the robot starts 5.2 m along the route, in view of the first places
    report = run_live(path, tmp_path, protocol="sick", seconds=6.0, seed=1, start_time=13.0,
                      baud=500000)
    assert report.scans_logged > 0 and report.unpaired == 0  # every logged scan has its truth
    assert report.scans_logged == report.scans_processed + report.scans_skipped
    assert report.recognitions, "no place was recognised in the live run"
    assert all(math.isfinite(r.error_m) and r.seq >= 0 for r in report.recognitions)
    false = report.false
    assert not false, f"false recognitions: {false}"
    assert max(r.error_m for r in report.recognitions) < FALSE_GATE[0]


def test_parse_recognitions_reads_the_cli_lines():
    lines = ["noise", "scan 12: place p3, score 1.234, 9 features, pose x=+1.50 "
             "y=-0.25 theta=+0.100", "recognition: 3 scans (1.0 scans/s); kept up"]
    (r,) = parse_recognitions(lines)
    assert (r.scan, r.place, r.n_matched, r.score) == (12, "p3", 9, 1.234)
    assert r.T_place_scan.isclose(Pose2D(1.5, -0.25, 0.1))
    assert r.line() == lines[1]                 # the CLI prints Recognition.line()


def test_judge_and_pairing_find_a_wrong_pose(corridor_map):
    """The judge is not blind: a recognition printed at the wrong pose is false, the true one
    is not, and each log scan pairs with the sent scan it is (not its neighbour)."""
    _, tmap = corridor_map
    src = SimulatedScans(0, scan_rate_hz=75.0, start_time=13.0)
    angles = np.linspace(-math.pi / 2, math.pi / 2, 361)
    sent, logged = [], []
    for k in range(3):
        r, pose = src(k, angles)
        sent.append(SentScan(seq=k, rendered=r, raw=np.zeros(361, np.int64), true_pose=pose))
        logged.append(Scan(ranges=np.round(r, 2),
                           angles=angles, max_range=81.83))
    assert pair_log_with_sent(logged[1:], sent) == [1, 2]
    # a Hokuyo logs a slice of the steps it renders: the offset is found on the first pair
    cut = [Scan(ranges=s.ranges[40:300], angles=s.angles[40:300], max_range=81.83)
           for s in logged]
    assert pair_log_with_sent(cut[1:], sent) == [1, 2]
    pairs = pair_log_with_sent(logged[1:], sent)
    place = tmap["p1"]
    right = place.true_pose.inv() @ sent[2].true_pose
    recs = [Recognition(1, "p1", 8, 1.2, right),
            Recognition(1, "p1", 8, 1.2, right @ Pose2D(1.5, 0.0, 0.0)),
            Recognition(1, "p1", 8, 1.2, right @ Pose2D(0.0, 0.0, 0.7))]
    judged = judge(recs, tmap, logged[1:], sent, pairs)
    assert [r.is_false() for r in judged] == [False, True, True]
    assert judged[0].error_m < 1e-9 and judged[0].seq == 2


def test_the_live_recogniser_learns_views_with_learn_views_on(tmp_path, back_and_forth_poses):
    """``capture --map --learn-views on``: the live recogniser (one scan at a time, in the
    capture's child process) lets the places learn views, the 5 m delay measured by the scans'
    odometry. The back-and-forth corridor run of tests/test_recognition_learning.py against a
    map of two single-scan places: with learning more scans are recognised, none falsely;
    without odometry nothing learned ever serves, so nothing changes."""
    import dataclasses

    from mcsmatch.cli.devices import live_recogniser
    from mcsmatch.evaluation import extract_all
    from mcsmatch.recognition import TopologicalMap
    from mcsmatch.simulator import corridor_world, render_scan

    world = corridor_world(n_people=0, seed=0)
    rng = np.random.default_rng(5)
    poses = back_and_forth_poses
    scans = [render_scan(world, T, rng=rng, index=k, odometry=T) for k, T in enumerate(poses)]
    tmap = TopologicalMap.from_run(scans, [0, 12], features=extract_all(scans),
                                   pose_source="true_pose")
    path = tmp_path / "map.json.gz"
    tmap.save(path)

    def run(learn, strip_odometry=False):
        fn = live_recogniser(str(path), "mcs", 3, "none", learn=learn)
        got = []
        for s in scans:
            lines = fn(dataclasses.replace(s, odometry=None) if strip_odometry else s)
            got += [r for r in parse_recognitions(lines)]
        return got, fn.recogniser

    plain, _ = run(False)
    learnt, rec = run(True)
    blind, rec_blind = run(True, strip_odometry=True)
    assert len(rec.learn) >= 1 and len(learnt) > len(plain)
    for r in learnt:  # every recognition printed is at the true pose of its scan
        truth = tmap[r.place].true_pose.inv() @ scans[r.scan].true_pose
        assert r.T_place_scan.isclose(truth, atol=FALSE_GATE[0], atol_theta=FALSE_GATE[1])
    assert [(r.scan, r.place) for r in blind] == [(r.scan, r.place) for r in plain]
