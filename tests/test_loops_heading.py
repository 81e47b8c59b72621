"""The loop closure's heading test (LoopParams.heading_check): the odometry refutes twins turned
by pi that the scans cannot, and a run without odometry is run as with the test off."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import pytest

from mcsmatch.geometry import Pose2D
from mcsmatch.loops import LoopCandidate, LoopParams, find_loops, heading_gate
from mcsmatch.simulator import simulate_run

ACES_CUT = (270, 345)
TWIN_QUERY = 334        # the log's index; its twin corridor is scan 285, turned by pi


@pytest.fixture(scope="module")
def aces_cut():
    """ACES scans 270-344: the robot drives a corridor (280-293), turns round at its end and
    comes back along it (325-340), which is symmetric enough that a scan facing back matches
    the earlier scans facing forth, turned by pi."""
    from conftest import DATASETS

    from mcsmatch.io.carmen import read_carmen

    path = DATASETS / "carmen" / "aces-corrected.log.gz"
    if not path.exists():
        pytest.skip(f"real data not found at {path}")
    return read_carmen(path).scans[slice(*ACES_CUT)]


@pytest.fixture(scope="module")
def aces_runs(aces_cut):
    """The cut run with the heading test off and with the default (1 rad), CPU clock."""
    import mcsmatch

    with mcsmatch.deadline_clock("cpu"):
        off = find_loops(aces_cut, params=LoopParams(heading_check=0.0))
        on = find_loops(aces_cut)
    return off, on


def _error(scans, c) -> Pose2D:
    return (scans[c.ref].true_pose.inv() @ scans[c.query].true_pose).inv() @ c.T_ref_query


@pytest.mark.slow
def test_the_odometry_refutes_a_twin_corridor_turned_by_pi(aces_cut, aces_runs):
    """Off: the answer of scan 334 is scan 285 turned by pi, confidently (its path fits and
    its neighbours confirm it: 10 agreeing origins, 1 against). On: no candidate turned by pi is
    left, and the run's recall at precision 0.99 rises from 0 (a twin tops the ranking)."""
    off, on = aces_runs
    q = TWIN_QUERY - ACES_CUT[0]
    twin = off.outcomes[q].best
    assert twin is not None and not off.correct[q]
    assert abs(abs(_error(aces_cut, twin).theta) - math.pi) < 0.2
    assert twin.score > 1.0 and off.outcomes[q].agree >= 8 > 2 >= off.outcomes[q].disagree
    assert off.summary()["recall_at_precision_0.99"] == 0.0
    for o in on.outcomes:
        for c in o.candidates:
            assert abs(_error(aces_cut, c).theta) < 1.0 + 0.3   # odometry error < 0.3 rad here
    assert on.outcomes[q].best is None or on.correct[q]
    s = on.summary()
    assert s["heading_check_rad"] == 1.0 and s["heading_rejected"] > 0
    assert s["recall_at_precision_0.99"] >= 0.6 > off.summary()["recall_at_precision_0.99"]
    assert off.summary()["heading_rejected"] == 0


def test_heading_gate_tests_only_where_the_odometry_is():
    odo = [Pose2D(0.0, 0.0, 0.0), Pose2D(3.0, 0.0, 0.5), Pose2D(1.0, 0.0, math.pi - 0.1)]
    same = LoopCandidate(2, 0, Pose2D(1.0, 0.0, 0.0), 1.3, 0.9, 8, 300, 2, 1.0)
    turned = replace(same, T_ref_query=Pose2D(1.0, 0.0, -math.pi + 0.05))   # wraps: 0.15 off
    other_ref = replace(same, ref=1, T_ref_query=Pose2D(-2.0, 0.0, math.pi - 0.6))
    kept, dropped = heading_gate([same, turned, other_ref], odo, 2, 1.0)
    assert kept == [turned, other_ref] and dropped == 1
    assert heading_gate([same, turned], odo, 2, 0.0) == ([same, turned], 0)     # off
    assert heading_gate([same], [None, None, odo[2]], 2, 1.0) == ([same], 0)    # ref: none
    assert heading_gate([same], odo[:2] + [None], 2, 1.0) == ([same], 0)        # query: none
    for bad in (-0.1, 4.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="heading_check"):
            LoopParams(heading_check=bad)


def test_without_odometry_the_run_is_the_run_with_the_test_off():
    """A log recorded without odometry (orebro has it on 18 of 237 scans): nothing to test,
    the same candidates and answers as with the test off, nothing dropped."""
    scans = [replace(s, odometry=None) for s in simulate_run(seed=1, n_scans=440).scans[::8]]
    small = LoopParams(shortlist=3, propagate=1, max_propagated=2)
    on = find_loops(scans, params=small)
    off = find_loops(scans, params=replace(small, heading_check=0.0))
    assert on.summary()["heading_rejected"] == 0
    assert [[(c.ref, c.T_ref_query, c.score) for c in o.candidates] for o in on.outcomes] == \
        [[(c.ref, c.T_ref_query, c.score) for c in o.candidates] for o in off.outcomes]
    assert sum(len(o.candidates) for o in on.outcomes) > 0


def test_cli_heading_check_option(capsys):
    from mcsmatch.cli import main

    rc = main(["loops", "sim:1", "--max-scans", "200", "--every", "8", "--shortlist", "3",
               "--heading-check", "0", "--json"])
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 0 and doc["heading_check_rad"] == 0.0 and doc["heading_rejected"] == 0
    assert main(["loops", "sim:1", "--max-scans", "50", "--heading-check", "7"]) != 0
    assert "heading_check" in capsys.readouterr().err
