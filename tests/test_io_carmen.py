"""Tests of the CARMEN log reader and writer (mcsmatch.io.carmen)."""

from __future__ import annotations

import dataclasses
import gzip
import io
import math
import warnings
import zlib
from pathlib import Path

import numpy as np
import pytest

from mcsmatch.errors import LogFormatError, MCSMatchError, ScanError
from mcsmatch.geometry import Pose2D
from mcsmatch.io import CarmenWriter, iter_carmen, read_carmen, write_carmen
from mcsmatch.io.carmen import flaser_angles
from mcsmatch.scan import Scan

DATA = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "carmen"

# DATASETS.md table: file stem -> (scans, beams)
TABLE = {
    "intel": (910, 180),
    "aces": (440, 180),
    "csail": (406, 361),
    "seattle": (241, 361),
    "freiburg-101": (292, 360),
    "orebro": (237, 181),
    "belgioioso": (395, 361),
    "edmonton": (340, 180),
}


def _log(name: str) -> Path:
    path = DATA / f"{name}-corrected.log.gz"
    if not path.exists():
        pytest.skip(f"real dataset not available: {path}")
    return path


@pytest.fixture(scope="module")
def intel():
    return read_carmen(_log("intel"))


# ----------------------------------------------------------------------------------------------
# real logs
# ----------------------------------------------------------------------------------------------
def test_intel_scans_angles_and_poses(intel):
    scans = intel.scans
    assert len(scans) == 910
    assert intel.laser == "FLASER"
    assert all(s.n_beams == 180 for s in scans)
    deg = np.degrees(scans[0].angles)
    assert deg[0] == pytest.approx(-90.0) and deg[-1] == pytest.approx(89.0)
    assert np.allclose(np.diff(deg), 1.0)
    assert [s.index for s in scans] == list(range(910))
    assert all(s.true_pose is not None and s.odometry is not None for s in scans)
    xy = np.array([s.true_pose.as_xytheta() for s in scans])
    assert np.all(np.isfinite(xy))
    # PROVENANCE: corrected-path bbox x[-9.2,16.5] y[-22.1,3.9], first stamp 32.9068
    assert xy[:, 0].min() == pytest.approx(-9.2, abs=0.1)
    assert xy[:, 1].max() == pytest.approx(3.9, abs=0.1)
    assert scans[0].timestamp == pytest.approx(32.9068)
    assert scans[-1].timestamp == pytest.approx(2683.77)


def test_intel_no_return_readings_are_exactly_the_81_83_code(intel):
    allr = np.concatenate([s.ranges for s in intel.scans])
    n_code = int(np.sum(np.isclose(allr, 81.83)))
    n_no_return = sum(int(s.no_return_mask.sum()) for s in intel.scans)
    assert n_code == 4172 and n_no_return == n_code
    valid = np.concatenate([s.ranges[s.valid_mask] for s in intel.scans])
    assert valid.max() < 30.0  # the farthest real reading in the Intel lab is about 25 m


def test_intel_odometry_paired_with_last_raw_odom(intel):
    """Scan-to-scan odometry motion agrees with the corrected motion to a few cm (median)."""
    scans = intel.scans

    def agreement(shift: int) -> tuple[float, float, float]:
        """Median translation / heading error and heading-change correlation, odometry shifted."""
        dt, dth, turn_true, turn_odo = [], [], [], []
        for k in range(1, len(scans) - 1):
            true = scans[k - 1].true_pose.inv() @ scans[k].true_pose
            odo = scans[k - 1 + shift].odometry.inv() @ scans[k + shift].odometry
            d = true.inv() @ odo
            dt.append(d.distance)
            dth.append(abs(d.theta))
            turn_true.append(true.theta)
            turn_odo.append(odo.theta)
        return (float(np.median(dt)), float(np.median(dth)),
                float(np.corrcoef(turn_true, turn_odo)[0, 1]))

    med_t, med_th, corr = agreement(0)
    assert med_t < 0.10 and med_th < 0.05 and corr > 0.95
    # the check discriminates: odometry one scan late (or early) agrees far worse
    for shift in (1, -1):
        bad_t, bad_th, bad_corr = agreement(shift)
        assert bad_th > 2 * med_th and bad_corr < 0.9 and bad_t > med_t
    # and the odometry is not a copy of the corrected pose (GMapping re-anchors it at every
    # keyframe, so it stays within decimetres of the corrected pose, but it is not equal)
    offsets = [(s.odometry.inv() @ s.true_pose).distance for s in scans]
    assert np.median(offsets) > 0.02


def test_csail_361_beams_cover_180_inclusive():
    log = read_carmen(_log("csail"))
    s = log.scans[0]
    assert s.n_beams == 361
    assert math.degrees(s.angles[0]) == pytest.approx(-90.0)
    assert math.degrees(s.angles[-1]) == pytest.approx(90.0)
    assert s.angular_resolution == pytest.approx(math.radians(0.5))
    # csail's PARAM says robot_front_laser_max 50, but its no-return code is 81.91
    assert log.params["robot_front_laser_max"] == "50"
    assert 81.8 < log.max_range < 81.91
    for scan in log.scans[:50]:
        assert np.array_equal(scan.no_return_mask, np.isclose(scan.ranges, 81.91))


@pytest.mark.parametrize("name", [n for n in TABLE if n not in ("intel",)])
def test_every_dataset_loads_with_stated_counts(name):
    n_scans, n_beams = TABLE[name]
    log = read_carmen(_log(name))
    assert len(log.scans) == n_scans
    assert {s.n_beams for s in log.scans} == {n_beams}
    assert log.skipped == []
    first = np.degrees(log.scans[0].angles)
    assert first[0] == pytest.approx(-90.0)
    step = 180.0 / n_beams if n_beams in (180, 360) else 180.0 / (n_beams - 1)
    assert first[-1] == pytest.approx(-90.0 + step * (n_beams - 1))
    assert all(s.true_pose is not None for s in log.scans)
    # no reading far below the no-return cluster is called "no return", none of the cluster valid
    max_r = log.max_range
    allr = np.concatenate([s.ranges for s in log.scans])
    top = allr.max()
    assert top - 0.1 <= max_r < top
    valid = np.concatenate([s.ranges[s.valid_mask] for s in log.scans])
    assert valid.max() < max_r


def test_orebro_max_range_and_missing_raw_odometry():
    log = read_carmen(_log("orebro"))
    assert log.max_range == pytest.approx(32.758, abs=1e-6)  # 32.759 .. 32.767 are no-return
    assert all(s.timestamp == 0.0 for s in log.scans)  # unusable stamps read fine
    # Örebro's ODOM lines are GMapping's corrected-pose copies: no raw odometry to pair
    assert sum(s.odometry is None for s in log.scans) > 200


def test_aces_lone_reading_below_code_stays_valid():
    log = read_carmen(_log("aces"))
    allr = np.concatenate([s.ranges for s in log.scans])
    valid = np.concatenate([s.ranges[s.valid_mask] for s in log.scans])
    assert np.isclose(valid.max(), 49.91)  # a lone real reading just below the 50.0 code
    assert sum(int(s.no_return_mask.sum()) for s in log.scans) == int(np.sum(allr == 50.0))


def test_belgioioso_constant_timestamps_do_not_fail():
    log = read_carmen(_log("belgioioso"))
    stamps = {s.timestamp for s in log.scans}
    assert len(stamps) == 1  # unusable, but read; the index is the time axis
    assert [s.index for s in log.scans] == list(range(395))


def test_iter_carmen_streams_the_same_scans(intel):
    streamed = list(iter_carmen(_log("intel")))
    assert len(streamed) == len(intel.scans)
    for a, b in zip(streamed[::37], intel.scans[::37], strict=True):
        assert np.array_equal(a.ranges, b.ranges) and np.array_equal(a.angles, b.angles)
        assert a.odometry == b.odometry and a.true_pose == b.true_pose
        assert a.max_range == b.max_range and a.index == b.index


def test_ground_truth_modes_and_max_scans():
    path = _log("aces")
    none = read_carmen(path, ground_truth="none", max_scans=5)
    assert len(none.scans) == 5 and all(s.true_pose is None for s in none.scans)
    laser = read_carmen(path, ground_truth="laser", max_scans=5)
    assert all(s.true_pose is not None for s in laser.scans)
    assert len(read_carmen(path, max_scans=0).scans) == 0


# ----------------------------------------------------------------------------------------------
# synthetic files: format details and malformed input
# ----------------------------------------------------------------------------------------------
def _flaser(n: int, ranges, pose=(1.0, 2.0, 0.5), t=10.0) -> str:
    r = " ".join(f"{v:.2f}" for v in ranges)
    p = " ".join(f"{v}" for v in pose)
    return f"FLASER {n} {r} {p} {p} {t} host {t}\n"


def _odom(x, y, th, t=0.0) -> str:
    return f"ODOM {x} {y} {th} 0 0 0 {t} host {t}\n"


def _good_log(n_scans: int = 5) -> str:
    lines = ["# CARMEN Logfile\n", "PARAM robot_front_laser_max 80 nohost 0\n"]
    for k in range(n_scans):
        lines.append(_odom(0.1 * k, 0.0, 0.0, t=k))
        ranges = [1.0 + 0.01 * j for j in range(181)]
        ranges[7] = 81.91
        lines.append(_flaser(181, ranges, pose=(5.0 + k, 1.0, 0.1), t=float(k)))
    return "".join(lines)


def test_flaser_angle_conventions():
    for n, last in ((180, 89.0), (181, 90.0), (360, 89.5), (361, 90.0), (91, 90.0)):
        a = np.degrees(flaser_angles(n))
        assert a.size == n and a[0] == pytest.approx(-90.0) and a[-1] == pytest.approx(last)
        assert np.allclose(np.diff(a), np.diff(a)[0])


def test_plain_and_gzip_by_magic_not_suffix(tmp_path):
    text = _good_log()
    plain = tmp_path / "a.log"
    plain.write_text(text)
    gz_no_suffix = tmp_path / "b.log"  # gzip content, plain-looking name
    gz_no_suffix.write_bytes(gzip.compress(text.encode()))
    a, b = read_carmen(plain), read_carmen(gz_no_suffix)
    assert len(a.scans) == len(b.scans) == 5
    for s, t in zip(a.scans, b.scans, strict=True):
        assert np.array_equal(s.ranges, t.ranges) and s.odometry == t.odometry
    s = a.scans[2]
    assert s.odometry == Pose2D(0.2, 0.0, 0.0) and s.true_pose == Pose2D(7.0, 1.0, 0.1)
    assert s.timestamp == 2.0
    assert a.params == {"robot_front_laser_max": "80"}
    assert int(s.no_return_mask.sum()) == 1 and bool(s.no_return_mask[7])


def test_odom_pairing_uses_last_odom_in_file_order_not_timestamps(tmp_path):
    ranges = [2.0] * 180
    text = (_odom(1, 0, 0, t=50.0) + _odom(2, 0, 0, t=5.0)  # stamps go backwards
            + _flaser(180, ranges, t=6.0) + _flaser(180, ranges, t=7.0) + _odom(3, 0, 0, t=1.0)
            + _flaser(180, ranges, t=8.0))
    p = tmp_path / "o.log"
    p.write_text(text)
    odo = [s.odometry.x for s in read_carmen(p).scans]
    assert odo == [2.0, 2.0, 3.0]


def test_no_odom_lines_uses_the_laser_lines_own_odometry(tmp_path):
    p = tmp_path / "n.log"
    r = " ".join(["3.0"] * 180)
    p.write_text(f"FLASER 180 {r} 1 2 0.3 4 5 0.6 1.0 h 1.0\n")
    s = read_carmen(p).scans[0]
    assert s.odometry == Pose2D(4, 5, 0.6) and s.true_pose == Pose2D(1, 2, 0.3)


def test_gmapping_injected_odom_is_not_paired(tmp_path):
    ranges = [2.0] * 180
    text = (_odom(1, 0, 0) + _flaser(180, ranges, pose=(7.0, 7.0, 0.7)) + _odom(7.0, 7.0, 0.7)
            + "NEFF 50\n" + _odom(2, 0, 0) + _flaser(180, ranges, pose=(8.0, 7.0, 0.7))
            + _odom(8.0, 7.0, 0.7) + _flaser(180, ranges, pose=(9.0, 7.0, 0.7)))
    p = tmp_path / "g.log"
    p.write_text(text)
    scans = read_carmen(p).scans
    assert scans[0].odometry == Pose2D(1, 0, 0)
    assert scans[1].odometry == Pose2D(2, 0, 0)
    assert scans[2].odometry is None  # only the injected copy since the previous scan


def test_unknown_messages_and_comments_are_ignored(tmp_path):
    p = tmp_path / "u.log"
    p.write_text("# hello\nNEFF 3\nTRUEPOS 1 2 3 4 5 6 1 h 1\nWHATEVER a b c\n\n"
                 + _good_log(2))
    log = read_carmen(p)
    assert len(log.scans) == 2 and log.skipped == []


def test_empty_and_scanless_files_give_empty_logs(tmp_path):
    empty = tmp_path / "e.log"
    empty.write_text("")
    assert read_carmen(empty).scans == []
    only = tmp_path / "p.log"
    only.write_text("# CARMEN Logfile\nPARAM a b nohost 0\n" + _odom(0, 0, 0))
    log = read_carmen(only)
    assert log.scans == [] and log.params == {"a": "b"} and log.laser is None
    assert list(iter_carmen(only)) == []


def test_missing_file_raises_log_format_error(tmp_path):
    with pytest.raises(LogFormatError, match="nope.log") as info:
        read_carmen(tmp_path / "nope.log")
    assert isinstance(info.value.__cause__, FileNotFoundError)
    assert isinstance(info.value, MCSMatchError)


def test_bad_options_raise():
    with pytest.raises(ValueError, match="on_error"):
        read_carmen("x", on_error="ignore")
    with pytest.raises(ValueError, match="ground_truth"):
        read_carmen("x", ground_truth="gps")
    with pytest.raises(ValueError, match="laser"):
        read_carmen("x", laser="LIDAR")


BAD_LINES = [
    ("FLASER 180 1.0 2.0 3.0\n", "FLASER expects 191 tokens, got 5"),
    ("FLASER 180 " + " ".join(["1.0"] * 179) + " x 1 2 0.3 1 2 0.3 1 h 1\n", "non-numeric"),
    ("FLASER 180 " + " ".join(["1.0"] * 180) + " nan 2 0.3 1 2 0.3 1 h 1\n", "non-finite pose"),
    ("FLASER 180 " + " ".join(["-1.0"] * 180) + " 1 2 0.3 1 2 0.3 1 h 1\n", "negative range"),
    ("ODOM 1 2\n", "ODOM expects 10 tokens, got 3"),
    ("FLASER abc\n", "not an integer"),
]


@pytest.mark.parametrize(("bad", "why"), BAD_LINES)
def test_malformed_line_raises_with_file_and_line_number(tmp_path, bad, why):
    good = _good_log(3).splitlines(keepends=True)
    lines = good[:4] + [bad] + good[4:]  # bad line is line 5
    p = tmp_path / "intel.log"
    p.write_text("".join(lines))
    with pytest.raises(LogFormatError, match=f"^intel.log:5: .*{why}") as info:
        read_carmen(p)
    assert info.value.line == 5


@pytest.mark.parametrize(("bad", "why"), BAD_LINES)
def test_warn_mode_skips_bad_line_and_keeps_every_good_scan(tmp_path, bad, why, caplog):
    caplog.set_level("INFO", logger="mcsmatch.io.carmen")  # each skipped line: an INFO record
    good = _good_log(3).splitlines(keepends=True)
    p = tmp_path / "w.log"
    p.write_text("".join(good[:4] + [bad] + good[4:]))
    with pytest.warns(UserWarning, match="skipped 1 malformed"):
        log = read_carmen(p, on_error="warn")
    assert len(log.scans) == 3
    assert [s.timestamp for s in log.scans] == [0.0, 1.0, 2.0]
    assert len(log.skipped) == 1 and log.skipped[0][0] == 5 and why in log.skipped[0][1]
    assert any("w.log:5" in r.getMessage() for r in caplog.records)


def test_warn_mode_warns_once_with_the_count(tmp_path):
    good = _good_log(4).splitlines(keepends=True)
    p = tmp_path / "m.log"
    p.write_text("".join(good[:3] + ["FLASER 3 1\n"] + good[3:6] + ["ODOM x\n"] + good[6:]))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        log = read_carmen(p, on_error="warn")
    user = [w for w in caught if issubclass(w.category, UserWarning)]
    assert len(user) == 1 and "skipped 2" in str(user[0].message)
    assert len(log.scans) == 4


def test_truncated_last_line_and_gzip_stream(tmp_path):
    text = _good_log(4)
    cut = text[: len(text) - 300]  # mid-way through the last FLASER line
    p = tmp_path / "t.log"
    p.write_text(cut)
    # issue 12.3: a truncated last line (disk full) is skipped with a warning, even by default
    for mode in ("raise", "warn"):
        with pytest.warns(UserWarning, match="t.log: log ends early, line 10: the last line is "
                          "incomplete .FLASER expects 192 tokens"):
            log = read_carmen(p, on_error=mode)
        assert len(log.scans) == 3 and log.skipped == [] and "line 10" in log.truncated
    # a malformed line that is not the last one still raises
    p.write_text(cut.replace("FLASER 181", "FLASER 18", 1) + "\n")
    with pytest.raises(LogFormatError, match="t.log:4: FLASER expects"):
        read_carmen(p)
    gz = tmp_path / "t.log.gz"
    blob = gzip.compress(text.encode())
    gz.write_bytes(blob[: len(blob) - 40])  # no gzip trailer, last block cut
    # issue 12.2: every complete line before the damage is recovered, with a warning
    with pytest.warns(UserWarning, match="compressed stream is truncated or corrupt"):
        log = read_carmen(gz)
    assert log.truncated is not None
    # every scan whose line decompresses in full is kept, none other
    prefix = zlib.decompressobj(16 + zlib.MAX_WBITS).decompress(blob[: len(blob) - 40]).decode()
    complete = prefix[: prefix.rfind("\n") + 1]
    assert len(log.scans) == complete.count("FLASER ") >= 1
    assert all(s.n_beams == 181 for s in log.scans)


def test_max_range_override_and_param_fallback(tmp_path):
    p = tmp_path / "m.log"
    # 3 scans with no no-return code at all: PARAM 80 is above every reading, so all valid
    p.write_text("PARAM robot_front_laser_max 80 nohost 0\n"
                 + "".join(_flaser(180, np.linspace(1, 9, 180), t=k) for k in range(3)))
    log = read_carmen(p)
    assert log.max_range == 80.0
    assert all(s.valid_mask.all() for s in log.scans)
    forced = read_carmen(p, max_range=5.0)
    assert all(s.max_range == 5.0 for s in forced.scans)
    assert int(forced.scans[0].no_return_mask.sum()) == int(np.sum(np.linspace(1, 9, 180) >= 5))
    p.write_text("".join(_flaser(180, np.linspace(1, 9, 180), t=k) for k in range(3)))
    assert all(s.valid_mask.all() for s in read_carmen(p).scans)  # no PARAM: M + 1 mm


def test_rawlaser_uses_its_own_angles_and_max_range(tmp_path):
    n = 5
    line = (f"RAWLASER1 0 -0.5 1.0 0.25 8.0 0.01 0 {n} 1 2 8 3 0.5 2 9 9 1.0 h 1.0\n")
    p = tmp_path / "r.log"
    p.write_text(line + "ROBOTLASER2 " + " ".join(["1"] * 30) + "\n")  # other laser: ignored
    log = read_carmen(p)
    s = log.scans[0]
    assert log.laser == "RAWLASER1" and len(log.scans) == 1
    assert np.allclose(s.angles, [-0.5, -0.25, 0.0, 0.25, 0.5])
    assert s.max_range == 8.0 and s.no_return_mask.tolist() == [False, False, True, False, False]
    assert s.odometry is None and s.true_pose is None


# ----------------------------------------------------------------------------------------------
# writer
# ----------------------------------------------------------------------------------------------
def _scans(rng, n_scans=6, n_beams=181, with_truth=True):
    scans = []
    for k in range(n_scans):
        r = rng.uniform(0.2, 29.0, n_beams)
        r[rng.integers(0, n_beams, 5)] = np.inf
        r[3] = 29.9996  # valid, would round up to max_range at %.3f
        r[4] = np.nan  # unknown
        odo = Pose2D(rng.normal(), rng.normal(), rng.uniform(-3, 3))
        true = Pose2D(rng.normal(), rng.normal(), rng.uniform(-3, 3)) if with_truth else None
        scans.append(Scan.from_fov(r, fov=math.pi, timestamp=1000.0 + 0.2 * k + 1e-4,
                                   odometry=odo, true_pose=true, max_range=30.0, index=k))
    return scans


def _assert_same(a: Scan, b: Scan):
    assert a.n_beams == b.n_beams
    assert np.allclose(a.angles, b.angles, atol=1e-6, rtol=0)
    assert np.array_equal(a.valid_mask, b.valid_mask)
    assert np.array_equal(a.no_return_mask, b.no_return_mask)
    assert np.array_equal(a.unknown_mask, b.unknown_mask)
    assert np.allclose(a.ranges[a.valid_mask], b.ranges[b.valid_mask], atol=1e-3, rtol=0)
    assert a.timestamp == pytest.approx(b.timestamp, abs=1e-6)
    assert a.max_range == b.max_range
    for p, q in ((a.odometry, b.odometry), (a.true_pose, b.true_pose)):
        assert (p is None) == (q is None)
        if p is not None:
            assert p.isclose(q, atol=2e-6, atol_theta=2e-6)


@pytest.mark.parametrize("suffix", [".log", ".log.gz"])
def test_writer_round_trip(tmp_path, suffix):
    rng = np.random.default_rng(7)
    scans = _scans(rng) + _scans(rng, n_scans=2, n_beams=361, with_truth=False)
    p = tmp_path / f"rt{suffix}"
    assert write_carmen(p, scans) == 8
    log = read_carmen(p)
    assert log.laser == "ROBOTLASER1" and len(log.scans) == 8
    for a, b in zip(scans, log.scans, strict=True):
        _assert_same(a, b)
    assert p.read_bytes()[:2] == (b"\x1f\x8b" if suffix.endswith(".gz") else b"# ")


def test_writer_every_scan_leaves_a_readable_log(tmp_path):
    rng = np.random.default_rng(1)
    scans = _scans(rng, n_scans=4)
    p = tmp_path / "live.log"
    with CarmenWriter(p, fsync=True) as w:
        for k, s in enumerate(scans):
            w.write_scan(s)
            now = read_carmen(p)  # another process reading the file mid-capture
            assert len(now.scans) == k + 1 and now.skipped == []
        w.write_comment("two\nlines")
    assert p.read_text().count("\n# two\n# lines\n") == 1
    with pytest.raises(ValueError, match="closed"):
        w.write_scan(scans[0])


def test_writer_gzip_is_readable_while_still_open(tmp_path):
    rng = np.random.default_rng(2)
    p = tmp_path / "live.log.gz"
    w = CarmenWriter(p)
    for s in _scans(rng, n_scans=3):
        w.write_scan(s)
    with pytest.warns(UserWarning, match="truncated"):  # no trailer yet: the capture "died"
        log = read_carmen(p, on_error="warn")
    assert len(log.scans) == 3
    w.close()
    assert len(read_carmen(p).scans) == 3


def test_killed_capture_truncated_mid_line_recovers_every_complete_scan(tmp_path):
    rng = np.random.default_rng(3)
    scans = _scans(rng, n_scans=5)
    p = tmp_path / "k.log"
    write_carmen(p, scans)
    data = p.read_bytes()
    last_line_start = data.rstrip(b"\n").rfind(b"\n") + 1
    p.write_bytes(data[: last_line_start + 700])  # killed while writing the 5th ROBOTLASER1
    with pytest.warns(UserWarning, match="last line is incomplete .ROBOTLASER1 expects"):
        log = read_carmen(p)
    assert len(log.scans) == 4
    for a, b in zip(scans[:4], log.scans, strict=True):
        _assert_same(a, b)


def test_writer_to_file_objects_and_options():
    rng = np.random.default_rng(4)
    s = _scans(rng, n_scans=1)[0]
    text = io.StringIO()
    with CarmenWriter(text, header=False, laser_type=2, hostname="robot") as w:
        w.write_scan(s)
        w.write_param("laser_type", "urg")
    out = text.getvalue()  # still open: the writer does not close what it was given
    lines = out.splitlines()
    assert lines[0].startswith("ODOM ") and lines[1].startswith("ROBOTLASER1 2 ")
    assert lines[1].split()[-2] == "robot" and lines[2].startswith("PARAM laser_type urg")
    binary = io.BytesIO()
    CarmenWriter(binary).close()
    assert binary.getvalue().startswith(b"# CARMEN Logfile") and not binary.closed


def test_writer_rejects_uneven_beams_and_non_scans(tmp_path):
    uneven = Scan(ranges=[1.0, 1.0, 1.0, 1.0], angles=[0.0, 0.1, 0.3, 0.4])
    with CarmenWriter(tmp_path / "x.log") as w:
        with pytest.raises(ScanError, match="evenly spaced"):
            w.write_scan(uneven)
        with pytest.raises(ScanError, match="needs a Scan"):
            w.write_scan([1, 2, 3])
    with pytest.raises(LogFormatError, match="cannot open"):
        CarmenWriter(tmp_path / "no_such_dir" / "x.log")


def test_writer_scan_without_truth_reads_back_without_truth(tmp_path):
    s = Scan.from_fov([1.0, 2.0, 3.0], odometry=Pose2D(1, 2, 3), timestamp=4.0)
    p = tmp_path / "o.log"
    write_carmen(p, [s])
    back = read_carmen(p).scans[0]
    assert back.true_pose is None and back.odometry.isclose(Pose2D(1, 2, 3), atol=1e-6)
    assert read_carmen(p, ground_truth="laser").scans[0].true_pose is not None


def test_a_standing_robot_keeps_its_odometry(tmp_path):
    # each scan's ODOM line repeats the laser pose of the line before (the robot stands still);
    # it is the robot's odometry, not GMapping's injected copy (scans 1.. read back as None)
    scans = [Scan.from_fov([1.0, 2.0, 3.0], timestamp=float(k), odometry=Pose2D(1.0, 2.0, 0.5))
             for k in range(4)]
    p = tmp_path / "still.log"
    write_carmen(p, scans)
    back = read_carmen(p).scans
    assert all(s.odometry is not None and s.odometry.isclose(Pose2D(1.0, 2.0, 0.5), atol=1e-6)
               for s in back)
    assert all(s.true_pose is None for s in back)


def test_a_scan_without_odometry_gets_no_invented_ground_truth(tmp_path):
    # an odometry source that has nothing yet (scan 0) or has a gap (scan 2): CARMEN cannot say
    # "unknown" in an ODOM log, so scan 2 reads back with the last ODOM, but neither gets the
    # writer's zero laser pose as ground truth (both read back with true_pose 0 0 0)
    odo = [None, Pose2D(1.0, 0.5, 0.1), None, Pose2D(3.0, 0.5, 0.1)]
    scans = [Scan.from_fov([1.0, 2.0, 3.0], timestamp=float(k), odometry=o)
             for k, o in enumerate(odo)]
    p = tmp_path / "gaps.log"
    write_carmen(p, scans)
    back = read_carmen(p).scans
    assert [s.true_pose for s in back] == [None] * 4
    assert back[0].odometry is None and back[2].odometry.isclose(odo[1], atol=1e-6)
    assert back[3].odometry.isclose(odo[3], atol=1e-6)


@pytest.mark.parametrize("suffix", [".log", ".log.gz"])
def test_scans_without_poses_read_back_without_odometry(tmp_path, suffix):
    # a laser alone (a bag with no odometry, a RAWLASER log): write_carmen writes RAWLASER1,
    # not ROBOTLASER1 with an invented 0 0 0 pose that read back as odometry
    bare = [dataclasses.replace(s, odometry=None, true_pose=None)
            for s in _scans(np.random.default_rng(8), n_scans=3)]
    p = tmp_path / f"bare{suffix}"
    assert write_carmen(p, bare) == 3
    log = read_carmen(p)
    assert log.laser == "RAWLASER1" and len(log.scans) == 3
    for a, b in zip(bare, log.scans, strict=True):
        _assert_same(a, b)
    with CarmenWriter(tmp_path / "raw.log", poses=False) as w, \
            pytest.raises(ScanError, match="has a pose"):
        w.write_scan(_scans(np.random.default_rng(9), n_scans=1)[0])  # RAWLASER1 would lose it


def test_iter_carmen_errors_surface_where_the_bad_line_is(tmp_path, caplog):
    caplog.set_level("INFO", logger="mcsmatch.io.carmen")
    good = _good_log(3).splitlines(keepends=True)
    p = tmp_path / "s.log"
    p.write_text("".join(good[:4] + ["FLASER 2 1.0\n"] + good[4:]))
    it = iter_carmen(p)
    first = next(it)  # the scan before the bad line streams out first
    assert first.timestamp == 0.0
    with pytest.raises(LogFormatError, match="s.log:5: FLASER expects 13 tokens, got 3"):
        next(it)
    caplog.clear()
    with pytest.warns(UserWarning, match="skipped 1"):
        scans = list(iter_carmen(p, on_error="warn"))
    assert [s.timestamp for s in scans] == [0.0, 1.0, 2.0]
    assert [s.index for s in scans] == [0, 1, 2]
    assert sum("s.log:5" in r.getMessage() for r in caplog.records) == 1  # logged once, not twice
    with pytest.raises(LogFormatError, match="cannot open"):
        iter_carmen(tmp_path / "missing.log")  # raised at the call, not at the first next()


def test_byte_order_mark_does_not_hide_the_first_line(tmp_path):
    line = "FLASER 3 1.0 2.0 3.0 0 0 0 0 0 0 1.0 host 1.0\n"
    path = tmp_path / "bom.log"
    second = line.replace("1.0 host 1.0", "2.0 host 2.0")
    path.write_bytes(b"\xef\xbb\xbf" + (line + second).encode())
    assert len(read_carmen(path).scans) == 2
