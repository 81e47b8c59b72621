"""ROS 1 / ROS 2 (sqlite3, MCAP) bags written in the suite from the real Intel log, read back."""

from __future__ import annotations

import json
import math
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from mcsmatch.cli import main
from mcsmatch.errors import LogFormatError
from mcsmatch.geometry import Pose2D
from mcsmatch.io import open_scans, read_carmen, write_carmen
from mcsmatch.io.rosbag import (
    _simplest_between,
    mcap_file,
    read_bag,
    widen_angle,
    widen_float32,
    write_bag,
)
from mcsmatch.scan import Scan

INTEL = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "carmen" / \
    "intel-corrected.log.gz"
N_SUBSET = 120  # scans of Intel used by the fast tests (the slow test takes all 910)


@pytest.fixture(scope="module")
def intel_log():
    if not INTEL.exists():
        pytest.skip(f"real dataset not available: {INTEL}")
    return read_carmen(INTEL)


@pytest.fixture(scope="module")
def subset(intel_log):
    return intel_log.scans[:N_SUBSET]


def _same(a: Scan, b: Scan) -> None:
    """Bit-identical scans: every array and pose equal, not close."""
    assert np.array_equal(a.ranges, b.ranges, equal_nan=True)
    assert np.array_equal(a.angles, b.angles)
    assert a.odometry == b.odometry and a.true_pose == b.true_pose
    assert a.timestamp == b.timestamp and a.index == b.index
    assert a.max_range == b.max_range and a.min_range == b.min_range


def _bag(kind: str, scans, tmp: Path, **kw) -> Path:
    tmp.mkdir(parents=True, exist_ok=True)
    if kind == "ros1":
        path = tmp / "intel.bag"
        write_bag(scans, path, **kw)
        return path
    if kind == "ros2-sqlite3":
        path = tmp / "intel_ros2"
        write_bag(scans, path, storage="sqlite3", **kw)
        return path
    path = tmp / "intel_mcap"
    write_bag(scans, path, storage="mcap", **kw)
    return mcap_file(path) if kind == "mcap-file" else path


KINDS = ["ros1", "ros2-sqlite3", "ros2-mcap", "mcap-file"]


@pytest.mark.parametrize("kind", KINDS)
def test_intel_scans_read_back_from_a_bag_bit_identical(kind, subset, tmp_path):
    bag = _bag(kind, subset, tmp_path)
    log = open_scans(bag)
    assert log.topic == "/scan" and log.odometry == "/odom" and log.truth == "/ground_truth"
    assert len(log.scans) == len(subset)
    for a, b in zip(subset, log.scans, strict=True):
        _same(a, b)
    # the subset has scans with no odometry (GMapping keyframes): still None after the trip
    assert any(s.odometry is None for s in subset) == any(s.odometry is None for s in log.scans)
    assert log.n_no_return == sum(int(s.no_return_mask.sum()) for s in subset) > 0


def test_odometry_from_tf(subset, tmp_path):
    bag = tmp_path / "tf.bag"
    write_bag(subset, bag, odom_topic="/wheel_odom", tf=True)
    log = read_bag(bag, odom="tf")
    assert log.odometry == "tf:odom:base_link"
    for a, b in zip(subset, log.scans, strict=True):
        # tf has no "unknown" message: a scan without odometry takes tf interpolated (or none)
        if a.odometry is not None:
            assert a.odometry == b.odometry
    with pytest.raises(LogFormatError, match=r"no tf transform 'tf:map:laser'.*odom->base_link"):
        read_bag(bag, odom="tf:map:laser")
    assert read_bag(bag, odom="none").scans[0].odometry is None


def test_several_lasers_need_a_topic_and_the_error_lists_them(subset, tmp_path):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    front = tmp_path / "front.bag"
    write_bag(subset[:5], front)
    # a second laser topic: copy every message of the front bag, plus /rear_scan
    from rosbags.highlevel import AnyReader

    two = tmp_path / "two.bag"
    store = get_typestore(Stores.ROS1_NOETIC)
    with AnyReader([front]) as reader, Writer(two) as writer:
        conns = {}
        for c in reader.connections:
            conns[c.topic] = writer.add_connection(c.topic, c.msgtype, typestore=store)
        conns["/rear_scan"] = writer.add_connection("/rear_scan", "sensor_msgs/msg/LaserScan",
                                                    typestore=store)
        for c, t, raw in reader.messages():
            writer.write(conns[c.topic], t, raw)
            if c.topic == "/scan":
                writer.write(conns["/rear_scan"], t, raw)
    with pytest.raises(LogFormatError, match=r"2 LaserScan topics: /rear_scan \(5 messages\), "
                       r"/scan \(5 messages\); choose one with topic= \(--topic\)"):
        open_scans(two)
    log = open_scans(two, topic="/rear_scan")
    assert log.topic == "/rear_scan" and len(log.scans) == 5
    with pytest.raises(LogFormatError, match="no topic '/nope'"):
        open_scans(two, topic="/nope")
    with pytest.raises(LogFormatError, match="'/odom' is nav_msgs/msg/Odometry, not"):
        open_scans(two, topic="/odom")


def test_truth_topic_choice_and_errors(subset, tmp_path):
    bag = tmp_path / "gt.bag"
    write_bag(subset[:10], bag, truth_topic="/mocap/gt")
    log = open_scans(bag)
    assert log.truth == "/mocap/gt" and log.scans[3].true_pose == subset[3].true_pose
    assert open_scans(bag, truth="none").scans[3].true_pose is None
    # truth from the odometry topic (an explicit choice), odometry from none
    other = open_scans(bag, truth="/odom", odom="none")
    assert other.scans[3].true_pose == subset[3].odometry and other.scans[3].odometry is None
    with pytest.raises(LogFormatError, match="truth topic '/scan' is not an Odometry"):
        open_scans(bag, truth="/scan")
    with pytest.raises(LogFormatError, match="odometry topic '/scan' is not a nav_msgs"):
        open_scans(bag, odom="/scan")


def test_not_a_bag_and_existing_targets(tmp_path, subset):
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"\x00\x01garbage" * 100)
    with pytest.raises(LogFormatError, match="junk.bag: not a readable ROS bag"):
        open_scans(junk)
    empty = tmp_path / "empty"
    write_bag([], empty)
    assert open_scans(empty).scans == []  # a LaserScan topic with no message: no scans
    with pytest.raises(LogFormatError, match="never overwritten"):
        write_bag(subset[:2], empty)
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    odom_only = tmp_path / "odom.bag"
    with Writer(odom_only) as writer:
        writer.add_connection("/odom", "nav_msgs/msg/Odometry",
                              typestore=get_typestore(Stores.ROS1_NOETIC))
    with pytest.raises(LogFormatError, match=r"no sensor_msgs/LaserScan topic \(topics: /odom "
                       r"\(nav_msgs/msg/Odometry\)\)"):
        open_scans(odom_only)


def test_bad_laser_message_raises_or_is_skipped(tmp_path):
    good = Scan.from_fov([1.0, 2.0, 3.0], timestamp=1.0, max_range=10.0)
    zero = Scan.from_fov([1.0, 2.0, 3.0], timestamp=2.0, max_range=10.0)
    bag = tmp_path / "bad.bag"
    write_bag([good, zero, good.with_poses()], bag)
    # corrupt the second message: range_max 0 (a driver that never set it)
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    out = tmp_path / "bad2.bag"
    with AnyReader([bag]) as reader, Writer(out) as writer:
        conns = {c.topic: writer.add_connection(c.topic, c.msgtype, typestore=store)
                 for c in reader.connections}
        for k, (c, t, raw) in enumerate(reader.messages()):
            if k == 1:
                msg = reader.deserialize(raw, c.msgtype)
                msg.range_max = 0.0
                raw = store.serialize_ros1(msg, c.msgtype)
            writer.write(conns[c.topic], t, raw)
    with pytest.raises(LogFormatError, match="/scan message 2: range_max must be finite"):
        read_bag(out)
    with pytest.warns(UserWarning, match="skipped 1 bad LaserScan"):
        log = read_bag(out, on_error="warn")
    assert len(log.scans) == 2 and log.skipped[0][0] == 2


def test_widening_rules():
    rng = np.random.default_rng(1)
    mm = rng.integers(0, 82_000, 5000) / 1000.0  # millimetre readings up to 82 m
    assert np.array_equal(widen_float32(mm.astype(np.float32)), mm)
    # arbitrary float32 values: the result is always within the float32's rounding interval
    x = rng.uniform(0, 100, 5000).astype(np.float32)
    assert np.array_equal(widen_float32(x).astype(np.float32), x)
    # and it is the shortest decimal, as repr of a float32 prints it
    assert [float(repr(float(v))) for v in widen_float32(x[:200])] == \
        [float(str(v)) for v in x[:200]]
    assert np.isinf(widen_float32(np.float32(np.inf))) and np.isnan(widen_float32(np.nan))
    for value in (-math.pi / 2, math.pi / 180, math.pi / 360, math.pi / 512, -3 * math.pi / 4,
                  2 * math.pi / 1024):
        assert widen_angle(np.float32(value)) == value
    odd = np.float32(0.123456)
    assert np.float32(widen_angle(odd)) == odd  # not a nice multiple of pi: still float32-exact
    assert _simplest_between(Fraction(1, 3) - Fraction(1, 10**6), Fraction(1, 3)) == Fraction(1, 3)


def test_match_and_features_agree_on_log_and_bag(subset, tmp_path, capsys):
    log = tmp_path / "intel.log"
    write_carmen(log, subset)  # the same scans as a CARMEN log written by mcsmatch
    bag = _bag("ros2-sqlite3", subset, tmp_path)
    outs = []
    for src in (str(INTEL), str(bag)):
        assert main(["match", src, "100", "101", "--matcher", "mcs", "--json"]) == 0
        d = json.loads(capsys.readouterr().out)
        outs.append({k: d[k] for k in ("accepted", "n_matched", "x", "y", "theta", "true")})
    assert outs[0] == outs[1]


def test_convert_bag_to_carmen_and_back(subset, tmp_path, capsys):
    bag = _bag("ros1", subset[:30], tmp_path)
    out = tmp_path / "converted.log"
    assert main(["convert", str(bag), str(out)]) == 0
    assert "30 scans" in capsys.readouterr().out
    back = read_carmen(out)
    assert len(back.scans) == 30
    for a, b in zip(subset[:30], back.scans, strict=True):
        assert np.allclose(a.angles, b.angles, atol=1e-9)  # ROBOTLASER: 12 significant digits
        assert a.odometry.isclose(b.odometry, atol=1e-6, atol_theta=1e-6)  # written %.6f
        assert np.array_equal(a.no_return_mask, b.no_return_mask)
        assert np.array_equal(a.ranges[a.valid_mask], b.ranges[b.valid_mask])
    # and a CARMEN log to a bag
    bag2 = tmp_path / "again.bag"
    assert main(["convert", str(out), str(bag2)]) == 0
    assert len(open_scans(bag2).scans) == 30
    assert main(["convert", str(out), str(bag2)]) == 1  # never overwrites
    assert "never overwritten" in capsys.readouterr().err
    # an empty log converts to nothing, and says so
    (tmp_path / "empty.log").write_text("")
    assert main(["convert", str(tmp_path / "empty.log"), str(tmp_path / "e.bag")]) == 1
    assert "no laser scans in it" in capsys.readouterr().err
    assert not (tmp_path / "e.bag").exists()
    # --max-scans cuts a run down: the first N scans, unchanged
    cut = tmp_path / "cut.bag"
    assert main(["convert", str(out), str(cut), "--max-scans", "7"]) == 0
    first = open_scans(cut).scans
    assert len(first) == 7 and all(np.array_equal(a.ranges, b.ranges)
                                    for a, b in zip(first, open_scans(out).scans[:7]))


def test_convert_takes_the_format_from_the_name_or_refuses_it(subset, tmp_path, capsys):
    from mcsmatch.cli.convert import output_format

    assert [output_format(n, None) for n in ("a.bag", "a.log.gz", "a.mcap", "run/", "a")] == \
        ["ros1", "carmen", "mcap", "ros2", "ros2"]
    assert output_format("q.json", "ros2") == "ros2"
    log = tmp_path / "few.log"
    write_carmen(log, subset[:5])
    assert main(["convert", str(log), str(tmp_path / "q.json")]) == 1  # a typo is not a bag
    assert "cannot tell the output format" in capsys.readouterr().err
    assert not (tmp_path / "q.json").exists()
    assert main(["convert", str(log), str(tmp_path / "run.mcap")]) == 0
    assert "(mcap)" in capsys.readouterr().out
    assert len(open_scans(tmp_path / "run.mcap").scans) == 5


def test_unknown_poses_survive_and_nan_is_not_interpolated(tmp_path):
    scans = [Scan.from_fov([1.0, 2.0], timestamp=t, odometry=o, true_pose=g)
             for t, o, g in [(0.0, Pose2D(0, 0, 0), None), (0.1, None, Pose2D(1, 1, 1)),
                             (0.2, Pose2D(2, 0, 0.5), None)]]
    log = open_scans(_bag("ros2-mcap", scans, tmp_path))
    assert [s.odometry for s in log.scans] == [s.odometry for s in scans]
    assert [s.true_pose for s in log.scans] == [s.true_pose for s in scans]


@pytest.mark.slow
def test_full_intel_log_through_ros1_and_ros2_bags_bit_identical(intel_log, tmp_path):
    for kind in ("ros1", "ros2-mcap"):
        bag = _bag(kind, intel_log.scans, tmp_path / kind)
        log = open_scans(bag)
        assert len(log.scans) == 910
        for a, b in zip(intel_log.scans, log.scans, strict=True):
            _same(a, b)


def _evaluate(src: str, out: Path, capsys, *extra: str) -> list[dict]:
    assert main(["evaluate", src, "--matcher", "all", "--json", "--no-figures", "--out", str(out),
                 *extra]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines() if line.strip()]
    keep = ("matcher", "scans", "places", "matches_attempted", "candidates", "accepted",
            "true_accepted", "false_accepted", "precision", "recall_at_1m", "recall_at_2m",
            "false_match_rate_by_features")
    return [{k: r[k] for k in keep} for r in rows]


@pytest.mark.slow
def test_evaluate_gives_the_same_figures_on_the_log_and_its_bags(subset, tmp_path, capsys):
    n = 60
    from_log = _evaluate(str(INTEL), tmp_path / "a", capsys, "--max-scans", str(n))
    assert {"mcs", "triad"} <= {r["matcher"] for r in from_log}  # and any other registered one
    assert all(r["true_accepted"] > 5 for r in from_log)
    for kind in ("ros1", "ros2-sqlite3"):
        bag = _bag(kind, subset[:n], tmp_path / kind)
        assert _evaluate(str(bag), tmp_path / f"b{kind}", capsys) == from_log, kind


def test_a_robot_style_bag_odometry_at_its_own_rate_is_interpolated(tmp_path):
    """Like a real robot's bag: odometry at 20 Hz on its own clock, no-returns as +inf."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    from mcsmatch.io.trajectory import quaternion_from_yaw

    store = get_typestore(Stores.ROS2_HUMBLE)
    T = store.types
    path = tmp_path / "robot"

    def header(t: float, frame: str):
        ns = round(t * 1e9)
        return T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
            frame_id=frame)

    def odom(t: float):
        x, theta = 0.5 * t, 0.1 * t  # driving at 0.5 m/s, turning at 0.1 rad/s
        q = quaternion_from_yaw(theta)
        V = T["geometry_msgs/msg/Vector3"]
        return T["nav_msgs/msg/Odometry"](
            header=header(t, "odom"), child_frame_id="base_link",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](
                pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=x, y=0.0, z=0.0),
                    orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=q[2], w=q[3])),
                covariance=np.zeros(36)),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](linear=V(x=0.5, y=0.0, z=0.0),
                                                   angular=V(x=0.0, y=0.0, z=0.1)),
                covariance=np.zeros(36)))

    ranges = np.full(271, 4.0, dtype=np.float32)
    ranges[10] = np.inf  # REP 117: no return
    with Writer(path, version=9) as w:
        c_scan = w.add_connection("/front/scan", "sensor_msgs/msg/LaserScan", typestore=store)
        c_odom = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=store)
        for k in range(41):  # odometry every 50 ms, 0 .. 2 s
            t = 0.05 * k
            w.write(c_odom, round(t * 1e9), store.serialize_cdr(odom(t), "nav_msgs/msg/Odometry"))
        for t in (0.125, 0.975, 1.5):  # scans between odometry samples
            msg = T["sensor_msgs/msg/LaserScan"](
                header=header(t, "laser"), angle_min=-3 * math.pi / 4,
                angle_max=3 * math.pi / 4, angle_increment=math.pi / 180, time_increment=0.0,
                scan_time=0.025, range_min=0.05, range_max=30.0, ranges=ranges,
                intensities=np.zeros(0, dtype=np.float32))
            w.write(c_scan, round(t * 1e9), store.serialize_cdr(msg, "sensor_msgs/msg/LaserScan"))
    log = open_scans(path)
    assert log.topic == "/front/scan" and log.odometry == "/odom" and log.truth is None
    s = log.scans[1]
    assert s.timestamp == 0.975 and s.max_range == 30.0 and s.min_range == 0.05
    assert s.angles[0] == -3 * math.pi / 4 and s.n_beams == 271
    assert s.no_return_mask[10] and s.valid_mask.sum() == 270
    for scan in log.scans:  # linear motion: interpolation is exact up to rounding
        t = scan.timestamp
        assert scan.odometry.isclose(Pose2D(0.5 * t, 0.0, 0.1 * t), atol=1e-12, atol_theta=1e-12)
    assert log.n_no_return == 3 and all(sc.true_pose is None for sc in log.scans)
