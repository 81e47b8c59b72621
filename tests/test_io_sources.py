"""Scan sources: open_scans dispatch, a toy source registered here alone, TUM ground truth, CLI."""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from mcsmatch.cli import main
from mcsmatch.cli._common import load_scans
from mcsmatch.errors import LogFormatError
from mcsmatch.geometry import Pose2D
from mcsmatch.io import (
    SOURCES,
    CarmenLog,
    SourceError,
    open_scans,
    read_carmen,
    register_source,
    resolve_source,
    write_carmen,
)
from mcsmatch.io.trajectory import (
    ns_to_stamp,
    poses_at,
    quaternion_from_yaw,
    read_tum,
    stamp_to_ns,
    write_tum,
    yaw_from_quaternion,
)
from mcsmatch.scan import Scan
from mcsmatch.simulator import simulate_run

DATA = Path(__file__).resolve().parents[2] / "shared" / "datasets"


# ----------------------------------------------------------------------------------------------
# a new source in one file plus one registration line: this test module is the "file"
# ----------------------------------------------------------------------------------------------
def _open_ring(target: str, *, radius: float = 2.0) -> SimpleNamespace:
    """``ring:N``: N scans of a circular room of the given radius, the robot turning in place."""
    n = int(target or "3")
    angles = np.linspace(-math.pi / 2, math.pi / 2, 181)
    scans = [Scan(ranges=np.full(181, radius), angles=angles, timestamp=float(k),
                  odometry=Pose2D(0.0, 0.0, 0.1 * k), true_pose=Pose2D(0.0, 0.0, 0.1 * k),
                  index=k) for k in range(n)]
    return SimpleNamespace(scans=scans)


@pytest.fixture
def ring_source(monkeypatch):
    monkeypatch.setattr("mcsmatch.io.sources.SOURCES", dict(SOURCES))
    import mcsmatch.io.sources as sources

    register_source("ring", schemes=("ring",), suffixes=(".ring",))(_open_ring)  # the one line
    yield sources.SOURCES


def test_a_source_registered_in_a_test_module_is_opened_by_scheme_suffix_and_cli(
        ring_source, tmp_path, capsys):
    assert "ring" in ring_source
    run = open_scans("ring:4", radius=3.0)
    assert len(run.scans) == 4 and run.scans[2].ranges[0] == 3.0
    f = tmp_path / "room.RING"
    f.write_text("5")
    spec, target = resolve_source(f)
    assert spec.name == "ring" and target == str(f)
    with pytest.raises(SourceError, match=r"ring source does not take option\(s\) topic "
                       r"\(it takes: radius\)"):
        open_scans("ring:2", topic="/scan")
    # every command reads it: features of a scan of the toy source
    assert main(["features", "ring:3", "1", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["n_beams"] == 181
    assert "ring" not in SOURCES  # the registry of the package is untouched (monkeypatched)


def test_builtin_dispatch(tmp_path):
    intel = DATA / "carmen" / "intel-corrected.log.gz"
    names = {name: resolve_source(src)[0].name for name, src in [
        ("sim", "sim"), ("sim3", "sim:3"), ("carmen:", f"carmen:{intel}")]}
    assert names == {"sim": "sim", "sim3": "sim", "carmen:": "carmen"}
    odd = tmp_path / "run.txt"  # any other file: the CARMEN fallback
    write_carmen(odd, [Scan.from_fov([1.0, 2.0, 3.0], timestamp=1.0)])
    log = open_scans(odd)
    assert isinstance(log, CarmenLog) and len(log.scans) == 1
    for name in ("run.bag", "run.mcap", "run.db3"):
        (tmp_path / name).write_bytes(b"x")
        assert resolve_source(tmp_path / name)[0].name == "rosbag"
    bagdir = tmp_path / "ros2bag"
    bagdir.mkdir()
    (bagdir / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    assert resolve_source(bagdir)[0].name == "rosbag"
    with pytest.raises(SourceError, match="no scan source reads this directory"):
        resolve_source(tmp_path)
    with pytest.raises(FileNotFoundError, match="no such log file: nope.log"):
        open_scans("nope.log")
    with pytest.raises(SourceError, match="non-negative integer seed"):
        open_scans("sim:x")
    if (DATA / "victoria_park").is_dir():
        vp = open_scans(DATA / "victoria_park", max_scans=2)
        assert len(vp.scans) == 2 and vp.scans[0].n_beams == 361


def test_sim_source_is_simulate_run():
    run = open_scans("sim:2", max_scans=5)
    ref = simulate_run(seed=2, n_scans=5)
    for a, b in zip(run.scans, ref.scans, strict=True):
        assert np.array_equal(a.ranges, b.ranges) and a.true_pose == b.true_pose
    # hints: on_error and progress are dropped by a source with no lines to skip
    assert len(load_scans("sim:2", on_error="warn", max_scans=2)) == 2


def test_load_scans_is_open_scans(tmp_path):
    p = tmp_path / "a.log"
    write_carmen(p, [Scan.from_fov([1.0, 2.0], timestamp=0.5, odometry=Pose2D(1, 2, 0.3))])
    a, b = load_scans(str(p)), read_carmen(p).scans
    assert len(a) == len(b) == 1 and np.array_equal(a[0].ranges, b[0].ranges)
    assert a[0].odometry == b[0].odometry


# ----------------------------------------------------------------------------------------------
# TUM trajectories and poses at scan times
# ----------------------------------------------------------------------------------------------
def test_quaternion_yaw_is_lossless_where_the_plain_formula_is_not():
    rng = np.random.default_rng(5)
    thetas = rng.uniform(-math.pi, math.pi, 3000)
    plain = sum(2 * math.atan2(math.sin(t / 2), math.cos(t / 2)) != t for t in thetas)
    assert plain > 50  # the problem is real
    for t in thetas:
        q = quaternion_from_yaw(float(t))
        assert yaw_from_quaternion(*q) == t
        assert abs(math.hypot(q[2], q[3]) - 1.0) < 1e-15
    # a general (non-planar-written) quaternion: yaw of a 90 degree turn
    assert yaw_from_quaternion(0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)) == pytest.approx(
        math.pi / 2)


def test_stamps_round_trip_through_nanoseconds():
    for t in (0.0, 1.5, 1234.567891, 1_700_000_000.123456, 1e9 + 0.000001):
        assert ns_to_stamp(stamp_to_ns(t)) == t
    assert stamp_to_ns(1.000000001) == 1_000_000_001


def test_tum_round_trip_and_poses_at(tmp_path):
    p = tmp_path / "gt.tum"
    times = [0.0, 1.0, 2.0, 10.0]
    poses = [Pose2D(0, 0, 3.1), Pose2D(1.0, 0.5, -3.1), Pose2D(2.0, 1.0, 0.0), Pose2D(3, 3, 1)]
    assert write_tum(p, times, poses) == 4
    t, xyz = read_tum(p)
    assert t.tolist() == times and [tuple(r) for r in xyz] == [q.as_xytheta() for q in poses]
    got = poses_at(t, xyz, [1.0, 0.5, 1.5, 5.0, -1.0, 11.0], max_gap=2.0)
    assert got[0] == poses[1]  # exact sample, bit for bit
    assert got[1].x == pytest.approx(0.5) and got[1].y == pytest.approx(0.25)
    # heading interpolated the short way across +-pi: 3.1 -> -3.1 passes through pi
    assert abs(abs(got[1].theta) - math.pi) < 1e-9
    assert got[2].theta == pytest.approx(-1.55)
    assert got[3] is None  # 8 s gap > max_gap
    assert poses_at(t, xyz, [0.5])[0] is None  # 1 s gap > MAX_GAP (0.5 s)
    assert got[4] is None and got[5] is None  # outside the trajectory
    nan = poses_at(np.array([0.0, 1.0, 2.0]), np.array([[0, 0, 0], [np.nan] * 3, [2, 0, 0]]),
                   [1.0, 0.5, 1.5], max_gap=5)
    assert nan == [None, None, None]  # an unknown sample is never interpolated across


def test_tum_errors(tmp_path):
    bad = tmp_path / "bad.tum"
    bad.write_text("# header\n0 1 2 3 0 0 0 1\n1 2 3\n")
    with pytest.raises(LogFormatError, match="bad.tum:3: TUM line needs 8 numbers"):
        read_tum(bad)
    bad.write_text("# only comments\n")
    with pytest.raises(LogFormatError, match="no pose"):
        read_tum(bad)
    with pytest.raises(LogFormatError, match="cannot read TUM"):
        read_tum(tmp_path / "missing.tum")


def test_truth_from_a_tum_file_for_any_source(tmp_path):
    run = simulate_run(seed=4, n_scans=6)
    tum = tmp_path / "truth.tum"
    write_tum(tum, [s.timestamp for s in run.scans], [s.true_pose for s in run.scans])
    log = tmp_path / "run.log"
    write_carmen(log, [s.with_poses() for s in run.scans])
    # the CARMEN copy holds the true pose as its laser pose: blank it with ground_truth="none"
    plain = open_scans(log, ground_truth="none")
    assert all(s.true_pose is None for s in plain.scans)
    with_truth = open_scans(log, ground_truth="none", truth=tum)
    assert [s.true_pose for s in with_truth.scans] == [s.true_pose for s in run.scans]
    assert isinstance(with_truth, CarmenLog)
    far = tmp_path / "far.tum"
    write_tum(far, [1000.0, 1001.0], [Pose2D(), Pose2D()])
    with pytest.raises(LogFormatError, match="no scan time falls within the trajectory"):
        open_scans(log, truth=far)
    assert main(["match", str(log), "0", "1", "--truth", str(tum), "--json"]) == 0


def test_cli_rejects_a_bag_option_on_a_carmen_log(tmp_path, capsys):
    p = tmp_path / "a.log.gz"
    with gzip.open(p, "wt") as fh:
        write_carmen(fh, [Scan.from_fov([1.0, 2.0, 3.0]), Scan.from_fov([1.0, 2.0, 3.0])])
    assert main(["match", str(p), "0", "1", "--topic", "/scan"]) == 1
    err = capsys.readouterr().err
    assert "carmen source does not take option(s) topic" in err
