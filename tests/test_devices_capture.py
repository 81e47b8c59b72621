"""Capture robustness (issue 12 items 2, 3, 4, 12, 14, 20, 21): killed captures, a full disk,
SIGTERM, fault specs, empty maps, a slow live recogniser, and odometry that is never invented.

The captures run against the emulators over real pseudo-terminals; the kill and SIGTERM tests
run the real ``mcsmatch capture`` command in a subprocess and signal it.
"""

from __future__ import annotations

import dataclasses
import errno
import gzip
import io
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from mcsmatch.cli import main
from mcsmatch.devices import (
    CaptureWriteError,
    Faults,
    OdometryFile,
    PtyServer,
    SickLMSEmulator,
    capture,
)
from mcsmatch.errors import DeviceError, LogFormatError
from mcsmatch.io.carmen import read_carmen

pytestmark = pytest.mark.timeout(90)

ROOT = Path(__file__).resolve().parents[1]


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _cli(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "mcsmatch.cli", *args], cwd=ROOT, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _count_lines(path: Path, word: str) -> int:
    opener = gzip.open if path.suffix == ".gz" else open
    try:
        with opener(path, "rt") as f:
            return sum(line.startswith(word) for line in f)
    except (OSError, EOFError):
        return 0


def _wait_for_scans(path: Path, n: int, proc: subprocess.Popen, limit: float = 60.0) -> None:
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"capture exited early (rc {proc.returncode}): {proc.stderr.read()}")
        if path.exists() and _count_lines(path, "RAWLASER1 ") >= n:
            return
        time.sleep(0.05)
    pytest.fail("the capture subprocess wrote no scans")


def _same(scan, sent) -> bool:
    """A logged scan is this sent one (cm on the wire, %.3f in the log)."""
    r = np.where(scan.no_return_mask, np.inf, np.where(scan.unknown_mask, np.nan, scan.ranges))
    g = np.where(sent.rendered >= 81.83, np.inf, sent.rendered)
    return bool(g.shape == r.shape and np.array_equal(np.isnan(g), np.isnan(r))
                and np.array_equal(np.isinf(g), np.isinf(r))
                and np.all(np.abs(r[np.isfinite(r)] - g[np.isfinite(g)]) <= 0.0051))


def _positions(scans, emu: SickLMSEmulator) -> list[int]:
    """Where each logged scan is in what the emulator sent (fails if one was never sent)."""
    out, pos = [], 0
    for scan in scans:
        while pos < len(emu.sent) and not _same(scan, emu.sent[pos]):
            pos += 1
        assert pos < len(emu.sent), f"logged scan {scan.index} was never sent"
        out.append(pos)
        pos += 1
    return out


def _ranges_agree(scans, emu: SickLMSEmulator) -> None:
    _positions(scans, emu)


# ================================================================ 12.2 / 12.4: killed captures
def test_sigkill_during_a_gz_capture_leaves_a_valid_gzip_log(tmp_path):
    """12.2: every scan is a complete gzip member, so SIGKILL loses at most the one in flight."""
    out = tmp_path / "k.log.gz"
    emu = SickLMSEmulator(seed=1)
    with PtyServer(emu) as srv:
        proc = _cli("capture", "--port", srv.url, "--protocol", "sick", "--out", str(out),
                    "--baud", "500000")
        try:
            _wait_for_scans(out, 20, proc)
            proc.send_signal(signal.SIGKILL)
            proc.wait(10)
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.communicate()
    assert proc.returncode == -signal.SIGKILL
    with gzip.open(out, "rt") as f:  # the stdlib reads every member; no truncated stream
        text = f.read()
    assert text.endswith("\n")
    n_lines = text.count("\nRAWLASER1 ")
    log = read_carmen(out)  # on_error="raise": every line parses
    assert len(log.scans) == n_lines >= 20
    assert all(s.n_beams == 361 and s.odometry is None for s in log.scans)
    _ranges_agree(log.scans[:5], emu)


@pytest.mark.parametrize("name", ["t.log.gz", "t.log"])
def test_sigterm_stops_flushes_summarises_and_exits_0(tmp_path, name):
    """12.4: SIGTERM is treated like Ctrl-C: the device is stopped, the log closed, the summary
    printed, exit status 0; the log reads back whole (gzip with its end-of-stream marker)."""
    out = tmp_path / name
    emu = SickLMSEmulator(seed=2)
    with PtyServer(emu) as srv:
        proc = _cli("capture", "--port", srv.url, "--protocol", "sick", "--out", str(out),
                    "--baud", "500000")
        try:
            _wait_for_scans(out, 10, proc)
            proc.send_signal(signal.SIGTERM)
            stdout, stderr = proc.communicate(timeout=20)
        finally:
            if proc.poll() is None:
                proc.kill()
        time.sleep(0.2)
        assert not emu.streaming  # the capture stopped the laser on its way out
    assert proc.returncode == 0, stderr
    assert "stopped: SIGTERM" in stdout, stdout
    n = int(stdout.split("captured ")[1].split(" scans")[0])
    if name.endswith(".gz"):
        gzip.decompress(out.read_bytes())  # complete members, none cut
    assert len(read_carmen(out).scans) == n >= 10


# ==================================================================== 12.3: the disk fills up
class _FillingFile(io.StringIO):
    """A text log that runs out of space after ``room`` characters."""

    def __init__(self, room: int):
        super().__init__()
        self.room = room
        self.name = "full.log"

    def write(self, text: str) -> int:
        if self.tell() + len(text) > self.room:
            raise OSError(errno.ENOSPC, "No space left on device")
        return super().write(text)


def test_disk_full_error_says_how_many_scans_were_written(tmp_path):
    emu = SickLMSEmulator(seed=4)
    f = _FillingFile(room=40_000)
    with PtyServer(emu) as srv:
        with pytest.raises(CaptureWriteError, match=r"writing full.log failed after (\d+) scans "
                           r"\(no space left on device\); the log holds those \1 scans") as err:
            capture(srv.url, "sick", f, baudrate=500000, seconds=20)
        time.sleep(0.2)
        assert not emu.streaming  # stopped anyway
    n = err.value.scans
    assert n >= 5 and err.value.stats.scans == n and err.value.stats.stop_reason == "write_error"
    assert err.value.errno == errno.ENOSPC
    assert f.getvalue().count("\nRAWLASER1 ") == n  # a file object: no invented odometry either


def test_disk_full_on_a_real_device_file():
    """/dev/full answers every write with ENOSPC, as a full disk does."""
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full")
    with PtyServer(SickLMSEmulator(seed=4)) as srv:
        with pytest.raises(CaptureWriteError, match=r"writing /dev/full failed after 0 scans "
                           r"\(no space left on device\)"):
            capture(srv.url, "sick", "/dev/full", baudrate=500000, scans=3)


_LIMIT_SCRIPT = """
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)   # a write past the limit fails with EFBIG
resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[1]), int(sys.argv[1])))
from mcsmatch.cli import main
sys.exit(main(sys.argv[2:]))
"""


def test_cli_file_size_limit_mid_capture_keeps_a_clean_log(tmp_path):
    """A real kernel refusal mid-capture (RLIMIT_FSIZE): one error line with the count, exit 1,
    and the log cut back to its last whole scan, so it reads without any repair."""
    out = tmp_path / "limited.log"
    with PtyServer(SickLMSEmulator(seed=5)) as srv:
        proc = subprocess.run(
            [sys.executable, "-c", _LIMIT_SCRIPT, "60000", "capture", "--port", srv.url,
             "--protocol", "sick", "--out", str(out), "--baud", "500000", "--seconds", "30"],
            cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1, proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert "mcsmatch capture: error: writing" in line and "File too large" in line, line
    n = int(line.split("failed after ")[1].split(" scans")[0])
    assert f"the log holds those {n} scans" in line
    text = out.read_text()
    assert text.endswith("\n") and text.count("\nRAWLASER1 ") == n >= 5
    assert len(read_carmen(out).scans) == n
    assert out.stat().st_size <= 60000


# ================================================================= 12.12: fault specifications
@pytest.mark.parametrize(("spec", "message"), [
    ("flip=2", "fault 'flip': 2.0 is not a probability"),
    ("disappear=-1", "fault 'disappear': -1 is not an integer >= 0"),
    ("stall_s=-1", "fault 'stall_s': -1.0 is not a duration"),
    ("split=3", "fault 'split': '3' is not on or off"),
    ("flip=abc", "fault 'flip': 'abc' is not a number"),
    ("drop=nan", "fault 'drop': nan is not a probability"),
    ("stall", "fault 'stall' needs a value"),
    ("explode=1", "unknown fault 'explode'"),
])
def test_nonsense_fault_values_are_refused_naming_fault_and_value(spec, message, capsys):
    with pytest.raises(DeviceError, match=message.replace("(", r"\(")):
        Faults.parse(spec)
    assert main(["emulate", "sick", "--faults", spec]) == 1  # refused before serving anything
    err = capsys.readouterr().err.strip()
    assert err.startswith("mcsmatch emulate: error:") and message in err and "\n" not in err


def test_fault_values_that_make_sense_are_kept():
    f = Faults.parse("flip=0.1,split,stall=0.05,stall_s=0,disappear=0,protect=2,baud=38400")
    assert (f.flip_rate, f.split, f.stall_rate, f.stall_s, f.disappear_after, f.protect_scans,
            f.baud) == (0.1, True, 0.05, 0.0, 0, 2, 38400)
    assert Faults.parse("split=off").split is False
    with pytest.raises(DeviceError, match="'garbage': 1.5"):
        Faults(garbage_rate=1.5)  # the dataclass checks too, not only the string form


# ========================================================================= 12.14: empty maps
def test_capture_refuses_a_map_with_no_places(tmp_path, capsys):
    from mcsmatch.places import TopologicalMap

    empty = tmp_path / "empty.json.gz"
    TopologicalMap(places=()).save(empty)
    out = tmp_path / "never.log"
    rc = main(["capture", "--port", "/dev/nonexistent-laser", "--protocol", "sick",
               "--out", str(out), "--map", str(empty)])
    err = capsys.readouterr().err
    assert rc == 1 and "the map has no places" in err and str(empty) in err
    assert not out.exists()  # refused before the device or the log were touched


def test_capture_refuses_a_bad_peak_before_the_laser(tmp_path, capsys):
    from mcsmatch.places import TopologicalMap
    from mcsmatch.simulator import simulate_run

    run = simulate_run(seed=3, n_scans=2)
    map_path = tmp_path / "map.json.gz"
    TopologicalMap.from_run(run.scans, [0], pose_source="true_pose").save(map_path)
    out = tmp_path / "never.log"
    rc = main(["capture", "--port", "/dev/nonexistent-laser", "--protocol", "sick",
               "--out", str(out), "--map", str(map_path), "--peak", "high"])
    err = capsys.readouterr().err
    assert rc == 1 and "--peak must be a score drop or 'off', got 'high'" in err
    assert not out.exists()
    rc = main(["capture", "--port", "/dev/nonexistent-laser", "--protocol", "sick",
               "--out", str(out), "--map", str(map_path), "--view-check", "strict"])
    err = capsys.readouterr().err
    assert rc == 1 and "--view-check" in err and "'strict'" in err
    assert not out.exists()


def test_capture_refuses_a_bit_rate_the_laser_does_not_have(tmp_path, capsys):
    out = tmp_path / "never.log"
    for protocol, good in (("sick", "9600, 19200, 38400, 500000"),
                           ("hokuyo", "19200, 38400, 57600, 115200")):
        rc = main(["capture", "--port", "/dev/nonexistent-laser", "--protocol", protocol,
                   "--out", str(out), "--baud", "12345"])
        err = capsys.readouterr().err
        assert rc == 1 and f"--baud 12345 is not a {protocol} rate; it takes {good}" in err
    assert not out.exists()  # refused before the port was opened


# ================================================================ 12.20: a slow live recogniser
def test_a_slow_worker_never_slows_the_log_and_its_skips_are_counted(tmp_path):
    """LMS at 500 kbit/s, 0.5 degree: 37.5 scans/s. A worker needing 0.1 s per scan handles
    10/s; the log must still get every scan the laser sent while it ran, and the worker's skips
    are counted.

    (Checked against what the emulator sent, not the nominal rate, so a loaded machine, whose
    emulator thread may send fewer, does not fail the test.)"""
    emu = SickLMSEmulator(seed=6)
    seen = []

    def slow(scan) -> None:
        time.sleep(0.1)
        seen.append(scan.index)

    with PtyServer(emu) as srv:
        stats = capture(srv.url, "sick", tmp_path / "live.log", baudrate=500000, seconds=3.0,
                        worker=slow, worker_backlog=3)
    logged = read_carmen(tmp_path / "live.log").scans
    pos = _positions(logged, emu)
    assert pos == list(range(pos[0], pos[0] + len(pos)))  # none of the sent scans missing
    # a log paced by the worker would get at most its 10 scans/s (+ the backlog); the worker
    # handles at most 3 s / 0.1 s + backlog + the one in hand (sleep never returns early). Both
    # bounds hold at any load (the emulator thread of a loaded machine sends fewer than 37.5/s,
    # which failed the nominal-rate bounds used before: > 18.75 scans/s, > 40 % skipped)
    assert stats.scans_per_second > 12.5, stats.line()
    assert 0 < stats.worker_skipped and stats.worker_done <= 30 + 3 + 1, stats.line()
    assert stats.worker_done == len(seen)
    assert stats.worker_done + stats.worker_skipped == stats.scans
    assert seen == sorted(seen)  # in order, the newest kept
    assert seen[-1] == stats.scans - 1  # the queued scans were processed at the end
    assert "FALLING BEHIND: skipped" in stats.line()
    assert len(logged) == stats.scans


def test_a_worker_that_keeps_up_skips_nothing_and_its_error_stops_the_capture(tmp_path):
    with PtyServer(SickLMSEmulator(seed=7)) as srv:
        got = []
        stats = capture(srv.url, "sick", tmp_path / "a.log", baudrate=500000, scans=20,
                        worker=lambda s: got.append(s.index))
        assert stats.worker_skipped == 0 and got == list(range(20))

        def broken(scan) -> None:
            if scan.index == 3:
                raise RuntimeError("recogniser broke")

        with pytest.raises(RuntimeError, match="recogniser broke"):
            capture(srv.url, "sick", tmp_path / "b.log", baudrate=500000, seconds=20,
                    worker=broken)
    assert 4 <= len(read_carmen(tmp_path / "b.log").scans) < 200  # closed, readable


def test_cli_map_capture_reports_the_recognition_rate(tmp_path, capsys):
    from mcsmatch.places import TopologicalMap
    from mcsmatch.simulator import simulate_run

    run = simulate_run(seed=3, n_scans=3)
    map_path = tmp_path / "map.json.gz"
    TopologicalMap.from_run(run.scans, [0], pose_source="true_pose").save(map_path)
    with PtyServer(SickLMSEmulator(seed=3)) as srv:
        rc = main(["capture", "--port", srv.url, "--protocol", "sick", "--out",
                   str(tmp_path / "run.log"), "--seconds", "1.5", "--baud", "500000",
                   "--map", str(map_path), "--backlog", "2"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "scan 0: place p0, score " in out
    line = [x for x in out.splitlines() if x.startswith("recognition: ")][0]
    done = int(line.split()[1])
    captured = int(out.split("captured ")[1].split(" scans")[0])
    if "FELL BEHIND" in line:
        skipped = int(line.split("laser: ")[1].split(" scans")[0])
        assert done + skipped == captured
    else:
        assert done == captured and "kept up with the laser" in line


# ===================================================================== 12.21: odometry
def test_without_an_odometry_source_the_log_says_unknown_not_zero(tmp_path):
    with PtyServer(SickLMSEmulator(seed=8)) as srv:
        stats = capture(srv.url, "sick", tmp_path / "n.log", baudrate=500000, scans=5)
    text = (tmp_path / "n.log").read_text()
    assert stats.odometry == "none"
    assert "ODOM" not in text.replace("odometry", "") and "ROBOTLASER1 " not in text
    scans = read_carmen(tmp_path / "n.log").scans
    assert len(scans) == 5
    assert all(s.odometry is None and s.true_pose is None for s in scans)
    buf = io.BytesIO()  # a binary file object of the caller's: the same lines, left open
    with PtyServer(SickLMSEmulator(seed=8)) as srv:
        capture(srv.url, "sick", buf, baudrate=500000, scans=3)
    (tmp_path / "b.log").write_bytes(buf.getvalue())
    assert [s.odometry for s in read_carmen(tmp_path / "b.log").scans] == [None] * 3


def test_odometry_file_poses_are_written_with_the_scans(tmp_path):
    """A robot's odometry logger writes 't x y theta' at 50 Hz while the laser is captured; the
    scans carry the pose at their own time, read back as ODOM lines."""
    odo = tmp_path / "odom.txt"
    t_start = time.time()
    v, w = 0.5, 0.2  # m/s, rad/s

    def pose(t: float) -> tuple[float, float, float]:
        return (v * (t - t_start), 0.1, math.remainder(w * (t - t_start), 2 * math.pi))

    stop = threading.Event()

    def logger_thread() -> None:
        with open(odo, "w") as f:
            f.write("# t x y theta\n")
            while not stop.is_set():
                t = time.time()
                x, y, th_ = pose(t)
                f.write(f"{t:.6f} {x:.6f} {y:.6f} {th_:.6f}\n")
                f.flush()
                time.sleep(0.02)

    th = threading.Thread(target=logger_thread, daemon=True)
    th.start()
    try:
        time.sleep(0.1)
        with PtyServer(SickLMSEmulator(seed=9)) as srv:
            stats = capture(srv.url, "sick", tmp_path / "o.log", baudrate=500000, scans=15,
                            odometry=odo)
    finally:
        stop.set()
        th.join(5)
    assert stats.odometry == str(odo) and stats.scans_without_odometry <= 2
    scans = read_carmen(tmp_path / "o.log").scans
    with_odo = [s for s in scans if s.odometry is not None]
    assert len(with_odo) >= 13
    assert t_start < scans[0].timestamp < scans[-1].timestamp < time.time()  # epoch seconds
    # each scan has the pose of its own time (interpolated), or of the last sample when it is
    # at most max_age = 0.5 s old: a loaded machine's logger thread lags (0.021 m at 0.5 m/s
    # failed a 0.02 m bound at load 9). The pose says when it was taken: x = v (t - t_start)
    lags = []
    for s in with_odo:
        t_pose = t_start + s.odometry.x / v
        lags.append(s.timestamp - t_pose)
        assert -0.02 < lags[-1] < 0.5 + 0.02 and abs(s.odometry.y - 0.1) < 1e-6
        assert abs(math.remainder(s.odometry.theta - pose(t_pose)[2], 2 * math.pi)) < 0.01
        assert s.true_pose is None  # the odometry is not ground truth
    assert min(lags) < 0.04  # and when the logger keeps up, the scan's own time


def test_odometry_file_interpolates_waits_for_line_ends_and_ages(tmp_path):
    p = tmp_path / "odo.txt"
    p.write_text("# comment\n10.0 0 0 3.1\n11.0 1 2 -3.1\nODOM 5 6 0.5 0 0 0 12.0 robot 12.0\n"
                 "13.0 7 8")  # the last line is still being written
    odo = OdometryFile(p, max_age=0.5)
    assert odo(9.0) is None  # before the first sample
    mid = odo(10.5)
    assert (mid.x, mid.y) == pytest.approx((0.5, 1.0))
    assert abs(math.remainder(mid.theta - math.pi, 2 * math.pi)) < 1e-9  # the short way round
    assert odo(12.3).x == 5.0 and odo(12.6) is None  # last sample too old: unknown
    with open(p, "a") as f:
        f.write(" 0.25\n")
    assert odo(13.2).x == 7.0 and odo(13.2).theta == 0.25
    with open(p, "a") as f:
        f.write("14.0 x 1 2\n")
    with pytest.raises(LogFormatError, match=r"odo.txt:6: not an odometry line"):
        odo(14.0)
    with pytest.raises(DeviceError, match="cannot open odometry file"):
        OdometryFile(tmp_path / "missing.txt")



@pytest.mark.parametrize("times, hint", [((1.8e12, 1.8e12 + 100), "in milliseconds?"),
                                         ((6.7e4, 6.7e4 + 100), "must be epoch seconds")])
def test_odometry_file_on_another_clock_warns_once(times, hint, tmp_path):
    """Odometry in milliseconds (or seconds since boot) next to epoch-stamped scans: every scan
    would go without odometry; the user is told once, with the two clocks' values."""
    import warnings

    p = tmp_path / "odo.txt"
    p.write_text(f"{times[0]} 0 0 0\n{times[1]} 1 0 0\n")
    odo = OdometryFile(p)
    scan_time = 1.8e9
    with pytest.warns(UserWarning, match=hint) as seen:
        assert odo(scan_time) is None and odo(scan_time + 0.1) is None
    assert len(seen) == 1 and "odometry times" in str(seen[0].message)
    same_clock = OdometryFile(p)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a scan between the samples: one clock, no warning
        assert same_clock(times[0] + 50) is not None


def test_rawlaser_lines_read_back_as_the_robotlaser_ones_on_a_real_log(intel_path, tmp_path):
    """RAWLASER1 lines (CarmenWriter(poses=False), capture's log sink) keep every range bit for
    bit (real Intel scans, with their no-returns), and only the poses go: odometry and ground
    truth read back as None."""
    from mcsmatch.devices.capture import _LogSink
    from mcsmatch.io.carmen import CarmenWriter

    scans = read_carmen(intel_path).scans[:60]
    bare = [dataclasses.replace(s, odometry=None, true_pose=None) for s in scans]  # a laser alone
    robot = tmp_path / "robot.log"
    with CarmenWriter(robot, laser_type=0) as w:
        for s in scans:
            w.write_scan(s)
    for name in ("raw.log", "raw.log.gz"):
        sink = _LogSink(str(tmp_path / name), gz=name.endswith(".gz"))
        with CarmenWriter(sink, laser_type=0, poses=False) as w:
            for s in bare:
                w.write_scan(s)
        sink.close()
        a, b = read_carmen(robot).scans, read_carmen(tmp_path / name).scans
        assert len(a) == len(b) == 60
        assert sum(int(s.no_return_mask.sum()) for s in b) > 0  # the test covers no-returns
        for x, y in zip(a, b):
            assert np.array_equal(x.ranges, y.ranges) and np.array_equal(x.angles, y.angles)
            assert x.max_range == y.max_range and x.timestamp == y.timestamp
            assert np.array_equal(x.no_return_mask, y.no_return_mask)
            assert x.odometry is not None and y.odometry is None and y.true_pose is None


def test_protocol_options_reach_the_device(tmp_path):
    """Options pass through the table to ``connect``: the SICK's unit and variant change."""
    emu = SickLMSEmulator(seed=10)
    with PtyServer(emu) as srv:
        stats = capture(srv.url, "sick", tmp_path / "mm.log", baudrate=500000, scans=4,
                        units="mm", options={"variant": (180, 1.0)})
    assert stats.scans == 4
    scans = read_carmen(tmp_path / "mm.log").scans
    assert all(s.n_beams == 181 and 8.1 < s.max_range < 8.2 for s in scans)  # mm: 8.19 m


def test_process_worker_results_errors_and_death():
    import operator

    from mcsmatch.devices import ProcessWorker
    from mcsmatch.errors import MCSMatchError
    from mcsmatch.scan import Scan

    scan = Scan(ranges=[1.0, 2.0, 3.0], angles=[-0.1, 0.0, 0.1], index=7)
    with ProcessWorker(operator.attrgetter, "n_beams") as w:  # fn(scan) = scan.n_beams
        assert w(scan) == 3
        with pytest.raises(AttributeError):
            w((1, 2))  # fn raises in the child: re-raised here...
        assert w(scan) == 3  # ...and the child keeps serving
    with pytest.raises(MCSMatchError, match="worker process died"):
        w(scan)  # closed: the child is gone
    with ProcessWorker(int, "not a number") as w:  # building fn fails in the child
        with pytest.raises(ValueError, match="invalid literal"):
            w((1, 2))


class _SilentReader:
    """A streaming laser whose stop waits its whole timeout (a device gone silent)."""

    def __init__(self, timeout: float, interrupt: bool = False):
        self.timeout, self.streaming, self.interrupt, self.waited = timeout, True, interrupt, None

    def stop(self) -> None:
        self.waited = self.timeout
        if self.interrupt:
            raise KeyboardInterrupt  # the user presses Ctrl-C again while it waits


def test_a_user_stop_waits_briefly_for_the_laser_and_a_second_ctrl_c_skips_it():
    from mcsmatch.devices.capture import STOP_WAIT_S, _stop_device

    reader = _SilentReader(timeout=30.0)
    _stop_device(reader)  # the capture ended as asked: the laser gets its --timeout
    assert reader.waited == 30.0
    reader = _SilentReader(timeout=30.0)
    _stop_device(reader, hurry=True)  # Ctrl-C / SIGTERM: at most STOP_WAIT_S, then restored
    assert reader.waited == STOP_WAIT_S < 30.0 and reader.timeout == 30.0
    _stop_device(_SilentReader(30.0, interrupt=True), hurry=True)  # swallowed: summary follows
    with pytest.raises(KeyboardInterrupt):
        _stop_device(_SilentReader(30.0, interrupt=True))


def test_capture_never_overwrites_a_recording_and_checks_odometry_before_the_port(tmp_path,
                                                                                 capsys):
    """An existing --out is refused before the port opens (a live run cannot be made again);
    --overwrite replaces it. A bad --odometry file is refused before the port opens too,
    naming its line, not reported as a lost device."""
    from mcsmatch.cli import main

    old = tmp_path / "run.log"
    old.write_text("60 scans of yesterday\n")
    base = ["capture", "--port", "/dev/nonexistent-laser", "--protocol", "sick", "--scans", "2"]
    assert main([*base, "--out", str(old)]) == 1
    err = capsys.readouterr().err
    assert "exists already" in err and "--overwrite" in err and "nonexistent" not in err
    assert old.read_text() == "60 scans of yesterday\n"
    assert main([*base, "--out", str(old), "--overwrite"]) == 1  # now the port is tried
    assert "nonexistent-laser" in capsys.readouterr().err
    bad = tmp_path / "odo.txt"
    bad.write_text("1.0 0 0 0\n1 2\n")
    assert main([*base, "--out", str(tmp_path / "new.log"), "--odometry", str(bad)]) == 1
    err = capsys.readouterr().err
    assert "odo.txt:2: not an odometry line" in err and "device lost" not in err
    assert "nonexistent" not in err and not (tmp_path / "new.log").exists()
