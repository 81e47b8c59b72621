"""Readers against emulators over real pseudo-terminals (and TCP): bring-up, baud changes,
streaming, single scans, every injected fault, silence, disappearance, and captures to CARMEN
logs checked against the emulator's ground truth (PROTOCOLS.md Parts 1-3)."""

from __future__ import annotations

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

from mcsmatch.devices import (
    Faults,
    HokuyoURG,
    HokuyoURGEmulator,
    PtyServer,
    SickLMS2xx,
    SickLMSEmulator,
    TcpServer,
    capture,
    run_emulator,
    sick,
)
from mcsmatch.devices import hokuyo as scip
from mcsmatch.devices.emulation import SentScan
from mcsmatch.errors import DeviceError, DeviceTimeout, ProtocolError
from mcsmatch.io.carmen import read_carmen

pytestmark = pytest.mark.timeout(90)

FAST_URG = scip.HokuyoParams(scan_rpm=3000)  # 50 scans/s (UTM-like speed) keeps tests short


# ------------------------------------------------------------------------------- helpers
def _sick_matches(ranges: np.ndarray, sent: SentScan, unit: float, tol: float = 0.0,
                  max_range: float = 81.83) -> bool:
    """Received ranges agree with what the simulator rendered, to the quantisation."""
    r, g = np.asarray(ranges), sent.rendered
    if r.shape != g.shape:
        return False
    nan_ok = np.array_equal(np.isnan(r), np.isnan(g))
    inf_g = np.isinf(g) | (g >= max_range)
    fin = np.isfinite(g) & ~inf_g
    return bool(nan_ok and np.all(np.isinf(r[inf_g]))
                and np.all(np.abs(r[fin] - g[fin]) <= unit / 2 + tol + 1e-9))


def _check_sequence(received, sent: list[SentScan], match) -> list[SentScan]:
    """Every received scan is a sent one, in order, none twice, and no intact one is missing.

    Returns the matched ground-truth records.
    """
    assert received, "no scans received"
    matched = []
    pos = 0
    for scan in received:
        start = pos
        while pos < len(sent) and not match(scan, sent[pos]):
            pos += 1
        assert pos < len(sent), f"received scan {scan.index} matches no sent scan"
        lost = [s.seq for s in sent[start:pos] if s.intact]
        assert not lost, f"intact scans {lost} were sent but not received"
        matched.append(sent[pos])
        pos += 1
    return matched


def _sick(faults=None, seed: int = 0, **kw) -> tuple[SickLMSEmulator, PtyServer]:
    emu = SickLMSEmulator(seed=seed, **kw)
    return emu, PtyServer(emu, faults=faults, seed=seed)


def _urg(faults=None, seed: int = 0, **kw) -> tuple[HokuyoURGEmulator, PtyServer]:
    kw.setdefault("usb", True)
    kw.setdefault("params", FAST_URG)
    emu = HokuyoURGEmulator(seed=seed, **kw)
    return emu, PtyServer(emu, faults=faults, seed=seed)


def _urg_expected(rendered: np.ndarray, params: scip.HokuyoParams, *, dmax_is_far=False):
    """What the wire carries for rendered ranges (m): masks ``far``, ``error``, ``finite``.

    The device sends whole millimetres (SCIP 2.0 §2.8): a range that rounds above DMAX is "no
    echo", one that rounds below DMIN an error code. Classifying by the rounded value, not the
    rendered one, matters at the boundary: 5.6003 m is sent as 5600 mm, a valid reading (a
    test that called it "far" failed whenever a scene put a beam within 0.5 mm of DMAX).
    ``dmax_is_far``: a reading of exactly DMAX is no return too (a :class:`Scan`'s valid
    readings lie in ``[min_range, max_range)``, so a log read back marks it so).
    """
    with np.errstate(invalid="ignore"):
        mm = np.rint(rendered * 1000.0)
        far = np.isinf(rendered) | (mm >= params.dmax_mm if dmax_is_far else mm > params.dmax_mm)
        error = np.isnan(rendered) | (~far & (mm < params.dmin_mm))
    return far, error, ~far & ~error


def _urg_match(params: scip.HokuyoParams):
    def match(scan, sent: SentScan) -> bool:
        ms = int(round(scan.device_timestamp * 1000)) % scip.TIMESTAMP_MODULUS
        if ms != sent.device_time_ms:
            return False
        g = sent.rendered[params.amin: params.amax + 1]
        r = scan.ranges
        far, error, fin = _urg_expected(g, params)
        return bool(np.all(np.isinf(r[far])) and np.all(np.isnan(r[error]))
                    and np.all(np.abs(r[fin] - g[fin]) <= 0.0005 + 1e-9))
    return match


# =========================================================================== SICK LMS2xx
def test_sick_bringup_baud_change_variant_single_scan():
    emu, srv = _sick()
    with srv, SickLMS2xx(srv.url, timeout=3.0) as lms:
        assert lms.baudrate == 9600  # power-up rate
        assert lms.connect(baudrate=38400) == "LMS200;30106"
        assert lms.baudrate == 38400 and emu.baud == 38400
        status = lms.request_status()
        assert status.baud == 38400 and status.operating_mode == 0x25
        assert lms.set_variant(180, 1.0) == (180, 100)
        scan = lms.request_scan()
        assert scan.n_beams == 181 and scan.angles[0] == pytest.approx(-math.pi / 2)
        assert _sick_matches(scan.ranges, emu.sent[-1], 0.01)
        assert emu.sent[-1].true_pose is not None
        with pytest.raises(ProtocolError, match="refused variant"):
            lms.set_variant(180, 0.25)
        with pytest.raises(ProtocolError, match="wrong password"):
            lms.enter_installation_mode("BADPASS1")


def test_sick_stream_at_500k_keeps_up_with_the_mirror():
    emu, srv = _sick()
    with srv, SickLMS2xx(srv.url, timeout=3.0) as lms:
        lms.connect(baudrate=500000)
        lms.set_variant(180, 1.0)
        lms.start_continuous()
        lms.read_scan()
        t0 = time.monotonic()
        scans = [lms.read_scan() for _ in range(40)]
        rate = 40 / (time.monotonic() - t0)
        lms.stop_continuous()
        assert not emu.streaming
    # 75 Hz at 1 degree is beyond what 38400 baud carries (10.3 Hz): proves the 500 k line
    assert rate > 15.0  # generous for a loaded machine; the benchmark measures ~75
    assert np.all(np.diff([s.timestamp for s in scans]) > 0)
    _check_sequence(scans, emu.sent[1:], lambda s, g: _sick_matches(s.ranges, g, 0.01))
    assert lms.stats.bad_frames == 0


def test_sick_finds_a_device_at_the_wrong_baud_rate():
    emu, srv = _sick(faults=Faults(baud=38400), power_up_baud=38400)
    with srv, SickLMS2xx(srv.url, timeout=3.0) as lms:
        lms.connect(baudrate=500000)
        assert srv.garbled_bytes > 0  # the 9600 attempt saw garbage
        assert lms.baudrate == 500000 == emu.baud
        scans = list(lms.scans(max_scans=5))
    _check_sequence(scans, emu.sent, lambda s, g: _sick_matches(s.ranges, g, 0.01))


@pytest.mark.parametrize(("spec", "corrupting"), [
    ("flip=0.3", True), ("drop=0.3", True), ("garbage=0.5", False), ("split", False),
    ("stall=0.2,stall_s=0.2", False), ("flip=0.15,drop=0.15,garbage=0.3,split,stall=0.1", True)])
def test_sick_survives_faults(spec, corrupting):
    faults = Faults.parse(spec + ",protect=3")
    emu, srv = _sick(faults=faults, seed=7)
    with srv, SickLMS2xx(srv.url, timeout=5.0) as lms:
        lms.connect(baudrate=500000)
        lms.start_continuous()
        scans = [lms.read_scan() for _ in range(30)]
    matched = _check_sequence(scans, emu.sent, lambda s, g: _sick_matches(s.ranges, g, 0.01))
    last = emu.sent.index(matched[-1])
    corrupted = sum(not s.intact for s in emu.sent[: last + 1])
    assert all(g.intact for g in matched)  # a CRC-checked frame is never a corrupted one
    if corrupting:
        assert corrupted > 0
        assert lms.stats.bad_frames >= corrupted  # each damaged telegram was counted
    else:
        assert corrupted == 0 and lms.stats.crc_errors == 0
    if "garbage" in spec:
        assert lms.stats.skipped_bytes > 0 and lms.stats.resyncs > 0


def test_sick_units_indices_and_reset():
    emu, srv = _sick()
    with srv, SickLMS2xx(srv.url, timeout=3.0) as lms:
        lms.connect(baudrate=500000)
        lms.set_units("mm")
        lms.set_indices(True)
        assert emu.unit_m == 0.001 and emu.config[4] & 0x02
        scans = list(lms.scans(max_scans=6))
        assert scans[0].max_range == pytest.approx(0x1FF7 * 0.001)
        dt = np.diff([s.device_timestamp for s in scans])
        assert np.all(dt > 0) and np.allclose(dt * 37.5, np.round(dt * 37.5))  # mirror ticks
        _check_sequence(scans, emu.sent,
                        lambda s, g: _sick_matches(s.ranges, g, 0.001, max_range=8.183))
        lms.stop_continuous()
        # a real LMS takes seconds to boot after a reset; with no boot delay its 0x90 telegram
        # raced the host's switch to 9600 baud and was garbled by the pty's rate check (1 run
        # in 6 failed, on a quiet machine too)
        emu.boot_delay = 0.5
        assert lms.reset(boot_timeout=10.0) == b"LMS200;301063;V02.06 "
        assert emu.baud == 9600 and lms.baudrate == 9600
        assert lms.probe()


def test_sick_silent_device_times_out_naming_port():
    faults = Faults(stall_rate=1.0, stall_s=60.0, protect_scans=2)
    emu, srv = _sick(faults=faults)
    with srv, SickLMS2xx(srv.url, timeout=3.0) as lms:
        lms.connect(baudrate=500000)
        lms.start_continuous()
        lms.read_scan()
        lms.read_scan()
        t0 = time.monotonic()
        with pytest.raises(DeviceTimeout) as err:
            lms.read_scan(timeout=1.0)
        elapsed = time.monotonic() - t0
        srv._stop.set()
    assert 1.0 <= elapsed < 3.0
    assert srv.url in str(err.value) and "B0" in str(err.value)


def test_sick_no_device_at_all():
    master, slave = os.openpty()
    try:
        with SickLMS2xx(os.ttyname(slave), timeout=1.0, settle=0.0) as lms:
            t0 = time.monotonic()
            with pytest.raises(DeviceTimeout, match="9600, 38400, 19200, 500000"):
                lms.detect_baud(probe_timeout=0.2)
            assert time.monotonic() - t0 < 10.0
    finally:
        os.close(master)
        os.close(slave)


def test_open_port_errors_are_clear():
    with pytest.raises(DeviceError, match="cannot open /dev/nonexistent_laser"):
        SickLMS2xx("/dev/nonexistent_laser")
    with pytest.raises(DeviceError, match="timeout must be a positive"):
        HokuyoURG("loop://", timeout=0)


# ============================================================================== capture
def test_sick_capture_log_matches_ground_truth(tmp_path):
    emu, srv = _sick(seed=3)
    out = tmp_path / "run.log"
    statuses = []
    seen = []
    with srv:
        stats = capture(srv.url, "sick", out, scans=25, baudrate=500000, on_scan=seen.append,
                        on_status=statuses.append, status_interval=0.1)
    assert stats.stop_reason == "scans" and stats.scans == 25 and stats.error is None
    assert stats.device == "LMS200;30106" and statuses and statuses[-1] is stats
    assert "\nRAWLASER1 0 " in out.read_text()  # CARMEN laser type 0: SICK LMS; no pose
    assert stats.scans_per_second > 5
    log = read_carmen(out)
    assert len(log.scans) == 25
    # the log's ranges are the emulator's rendered ones (cm on the wire, %.3f in the log)
    _check_sequence(log.scans, emu.sent, lambda s, g: _sick_matches(
        np.where(s.no_return_mask, np.inf, np.where(s.unknown_mask, np.nan, s.ranges)), g, 0.01,
        tol=0.0005))
    assert np.allclose([s.timestamp for s in log.scans], [s.timestamp for s in seen], atol=1e-6)


def test_capture_survives_a_device_that_disappears(tmp_path):
    emu, srv = _sick(faults=Faults(disappear_after=12))
    out = tmp_path / "unplugged.log"
    with srv:
        stats = capture(srv.url, "sick", out, seconds=30, baudrate=500000, timeout=5.0)
    assert stats.stop_reason == "device_error" and srv.vanished
    assert srv.url in stats.error
    assert not emu.sent[-1].intact  # the device vanished in the middle of a telegram
    log = read_carmen(out)  # complete and readable
    assert len(log.scans) == stats.scans >= 5
    _check_sequence(log.scans, emu.sent, lambda s, g: _sick_matches(
        np.where(s.no_return_mask, np.inf, np.where(s.unknown_mask, np.nan, s.ranges)), g, 0.01,
        tol=0.0005))


_KILL_SCRIPT = """
import sys
from mcsmatch.devices import PtyServer, SickLMSEmulator, capture
emu = SickLMSEmulator(seed=1)
srv = PtyServer(emu).start()
capture(srv.url, "sick", sys.argv[1], baudrate=500000)
"""


def test_capture_killed_mid_run_leaves_a_complete_log(tmp_path):
    out = tmp_path / "killed.log"
    proc = subprocess.Popen([sys.executable, "-c", _KILL_SCRIPT, str(out)],
                            cwd=Path(__file__).resolve().parents[1])
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if out.exists() and out.read_text().count("\nRAWLASER1 ") >= 15:
                break
            time.sleep(0.05)
        else:
            pytest.fail("capture subprocess wrote no scans")
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    text = out.read_text()
    log = read_carmen(out)  # on_error="raise": every line parses
    n_lines = sum(line.startswith("RAWLASER1 ") for line in text.splitlines())
    assert len(log.scans) == n_lines >= 15
    assert text.endswith("\n")
    assert all(s.n_beams == 361 for s in log.scans)


# ================================================================================ Hokuyo
def test_hokuyo_bringup_single_scans_stream_and_time_sync():
    emu, srv = _urg()
    with srv, HokuyoURG(srv.url, timeout=3.0) as urg:
        params = urg.connect()
        assert params == FAST_URG and urg.version["PROT"] == "SCIP 2.0"
        assert urg.status()["LASR"] == "OFF"
        offset = urg.sync_time(3)
        assert abs((offset + time.monotonic()) * 1000 % scip.TIMESTAMP_MODULUS
                   - emu.timer_ms(srv.now())) < 200
        scan = urg.get_scan()
        assert scan.n_beams == 682 and scan.max_range == 5.6 and scan.min_range == 0.02
        assert scan.angles[0] == pytest.approx(-2.0862138, abs=1e-6)
        _check_sequence([scan], emu.sent, _urg_match(params))
        few = urg.get_scan(384, 393, cluster=3)
        assert few.n_beams == 4
        # move the sensor clock to 200 ms before its 24-bit wrap: the stream crosses it
        emu._timer_at_boot = (scip.TIMESTAMP_MODULUS - 200
                              - int((srv.now() - emu._boot) * 1000)) % scip.TIMESTAMP_MODULUS
        urg.start_stream()
        scans = [urg.read_scan() for _ in range(25)]
        urg.stop_stream()
        assert not emu.laser_on and emu._stream is None
    dt = np.diff([s.device_timestamp for s in scans])
    assert np.all(dt > 0) and np.allclose(dt / 0.02, np.round(dt / 0.02), atol=1e-6)  # 50 Hz
    assert np.median(dt) == pytest.approx(0.02)  # unwrapped across 2**24 ms: no 16777 s jump
    assert urg.unwrap.wraps == 1
    _check_sequence(scans, emu.sent[2:], _urg_match(params))  # after the two GD scans


def test_hokuyo_finite_stream_and_refusals():
    emu, srv = _urg()
    with srv, HokuyoURG(srv.url, timeout=3.0) as urg:
        urg.connect()
        urg.start_stream(100, 200, cluster=2, interval=1, count=3)
        scans = list(urg.scans())
        assert len(scans) == 3 and not urg.streaming
        assert all(s.n_beams == 51 for s in scans)
        dt = np.diff([s.device_timestamp for s in scans]) / 0.04  # every 2nd revolution
        assert np.all(dt >= 1 - 1e-6) and np.allclose(dt, np.round(dt), atol=1e-6)
        urg.start_stream(two_char=True, count=2)  # MS: 2-character values, <= 4095 mm
        short = list(urg.scans())
        assert len(short) == 2
        fin = np.concatenate([s.ranges[np.isfinite(s.ranges)] for s in short])
        assert fin.size > 100 and fin.max() <= 4.095
        gs = urg.get_scan(two_char=True)
        assert gs.n_beams == 682 and np.nanmax(gs.ranges[np.isfinite(gs.ranges)]) <= 4.095
        urg.laser(False)
        with pytest.raises(DeviceError, match="end step"):
            urg.get_scan(300, 200)
        with pytest.raises(ProtocolError, match="status 04"):
            urg.command("GD", "0044080001")
        with pytest.raises(ProtocolError, match="status 0E"):
            urg.command("ZZ")


def test_hokuyo_over_tcp_capture(tmp_path):
    emu = HokuyoURGEmulator(seed=2, usb=True, params=FAST_URG)
    out = tmp_path / "tcp.log"
    with TcpServer(emu, port=0) as srv:
        assert srv.url.startswith("socket://127.0.0.1:")
        stats = capture(srv.url, "hokuyo", out, scans=10)
    assert stats.stop_reason == "scans" and "URG-04LX" in stats.device
    log = read_carmen(out)
    assert len(log.scans) == 10 and log.scans[0].n_beams == 682
    assert "\nRAWLASER1 2 " in out.read_text()  # CARMEN laser type 2: Hokuyo URG
    p = FAST_URG

    def match(s, g: SentScan) -> bool:  # the log keeps mm (%.3f); unknown 0.000, no return max
        rr = np.where(s.no_return_mask, np.inf, np.where(s.unknown_mask, np.nan, s.ranges))
        gg = g.rendered[p.amin: p.amax + 1]
        far, error, fin = _urg_expected(gg, p, dmax_is_far=True)
        return bool(np.all(np.isinf(rr[far])) and np.all(np.isnan(rr[error]))
                    and np.all(np.abs(rr[fin] - gg[fin]) <= 0.0005 + 1e-9))

    _check_sequence(log.scans, emu.sent, match)


def test_hokuyo_readings_at_the_range_limits(tmp_path):
    """Readings within 0.5 mm of DMAX and DMIN reach the reader and a log as the wire says.

    A reading rendered at 5.6003 m is sent as 5600 mm: valid for the reader, no return once a
    log is read back (a Scan's valid range is [min, max)); 5.6006 m rounds above DMAX (no echo),
    0.0196 m to 20 mm (valid), 0.0194 m to 19 mm (an error code). Scenes put such beams at
    random, so a test classifying by the rendered value failed now and then.
    """
    edge = np.array([5.5996, 5.6003, 5.6006, 0.0196, 0.0194, 3.0])

    def source(seq, angles):
        return np.resize(edge, angles.shape), None

    emu = HokuyoURGEmulator(source, usb=True, params=FAST_URG)
    with PtyServer(emu) as srv, HokuyoURG(srv.url, timeout=3.0) as urg:
        params = urg.connect()
        scan = urg.get_scan()
    _check_sequence([scan], emu.sent, _urg_match(params))
    rendered = emu.sent[-1].rendered[params.amin: params.amax + 1]
    for value, want in zip(edge, (5.6, 5.6, np.inf, 0.02, np.nan, 3.0)):
        np.testing.assert_array_equal(scan.ranges[rendered == value], want)

    tcp_emu = HokuyoURGEmulator(source, usb=True, params=FAST_URG)
    with TcpServer(tcp_emu, port=0) as tcp:
        capture(tcp.url, "hokuyo", tmp_path / "edge.log", scans=2)
    logged = read_carmen(tmp_path / "edge.log").scans[0]
    far, _, fin = _urg_expected(rendered, params, dmax_is_far=True)
    assert far[rendered == 5.5996].all() and fin[rendered == 0.0196].all()  # 5600 mm: max range
    assert np.array_equal(logged.no_return_mask, far) and np.array_equal(logged.valid_mask, fin)


def test_hokuyo_serial_baud_search_and_ss():
    emu, srv = _urg(usb=False, baud=115200, params=scip.URG_04LX)
    with srv, HokuyoURG(srv.url, baudrate=19200, timeout=3.0) as urg:
        urg.connect(baudrates=(19200, 57600, 115200), target_baud=57600)
        assert srv.garbled_bytes > 0
        assert emu.baud == 57600 == urg.port.baudrate
        urg.start_stream()
        scans = [urg.read_scan(timeout=5.0) for _ in range(2)]
        urg.stop_stream()
    _check_sequence(scans, emu.sent, _urg_match(scip.URG_04LX))


@pytest.mark.parametrize(("spec", "corrupting"), [
    ("flip=0.3", True), ("drop=0.3", True), ("garbage=0.5", False), ("split", False),
    ("stall=0.2,stall_s=0.2", False), ("flip=0.15,drop=0.15,garbage=0.3,split,stall=0.1", True)])
def test_hokuyo_survives_faults(spec, corrupting):
    emu, srv = _urg(faults=Faults.parse(spec + ",protect=2"), seed=5)
    with srv, HokuyoURG(srv.url, timeout=5.0) as urg:
        params = urg.connect()
        urg.start_stream()
        scans = [urg.read_scan() for _ in range(30)]
    matched = _check_sequence(scans, emu.sent, _urg_match(params))
    ts = [s.device_timestamp for s in scans]
    assert len(set(ts)) == len(ts)  # no duplicates
    last = emu.sent.index(matched[-1])
    corrupted = sum(not s.intact for s in emu.sent[: last + 1])
    if corrupting:
        assert corrupted > 0
        assert urg.stats.bad_frames + sum(not g.intact for g in matched) >= corrupted
    else:
        assert corrupted == 0 and urg.stats.bad_frames == 0


def test_hokuyo_recovers_from_scip11_time_mode_and_stale_stream():
    emu, srv = _urg(scip1=True)
    with srv:
        with HokuyoURG(srv.url, timeout=3.0) as urg:
            urg.connect()
            assert emu.scip_version == 2
            urg.command("TM0")  # leave it stuck in time-sync mode
        with HokuyoURG(srv.url, timeout=3.0) as urg:
            urg.connect()
            assert not emu.tm_mode
            urg.start_stream()  # a program that dies while streaming...
            urg.read_scan()
        with HokuyoURG(srv.url, timeout=3.0) as urg:  # ...and the next one starts up cleanly
            urg.connect()
            assert emu._stream is None
            assert urg.get_scan().n_beams == 682


def test_hokuyo_silent_device_times_out_naming_port():
    emu, srv = _urg(faults=Faults(stall_rate=1.0, stall_s=60.0, protect_scans=2))
    with srv, HokuyoURG(srv.url, timeout=3.0) as urg:
        urg.connect()
        urg.start_stream()
        urg.read_scan()
        urg.read_scan()
        t0 = time.monotonic()
        with pytest.raises(DeviceTimeout) as err:
            urg.read_scan(timeout=1.0)
        elapsed = time.monotonic() - t0
        srv._stop.set()
    assert 1.0 <= elapsed < 3.0
    assert srv.url in str(err.value) and "MD0044072501" in str(err.value)


# ========================================================================= run_emulator
@pytest.mark.parametrize("kind", ["sick", "hokuyo"])
def test_run_emulator_serves_until_stopped(kind):
    urls: list[str] = []
    ready = threading.Event()
    stop = threading.Event()

    def on_ready(url: str) -> None:
        urls.append(url)
        ready.set()

    th = threading.Thread(target=run_emulator, args=(kind,),
                          kwargs={"on_ready": on_ready, "stop": stop, "seed": 4}, daemon=True)
    th.start()
    assert ready.wait(30)
    try:
        if kind == "sick":
            with SickLMS2xx(urls[0], timeout=3.0) as lms:
                lms.connect(baudrate=38400)
                assert lms.request_scan().n_beams == 361
        else:
            with HokuyoURG(urls[0], timeout=3.0) as urg:
                urg.connect()
                assert urg.get_scan().n_beams == 682
    finally:
        stop.set()
        th.join(10)
    assert not th.is_alive()


def test_run_emulator_rejects_bad_requests():
    with pytest.raises(DeviceError, match=r"cannot be served over TCP \(only hokuyo\)"):
        run_emulator("sick", tcp="127.0.0.1:0")
    with pytest.raises(DeviceError, match="unknown emulator"):
        run_emulator("velodyne")
    with pytest.raises(DeviceError, match="unknown fault"):
        run_emulator("sick", faults="explode=1")


# ============================================================== more transports and control
def test_capture_interrupted_and_stopped_leave_complete_logs(tmp_path):
    emu, srv = _sick()
    with srv:
        def interrupt(scan) -> None:
            if scan.index == 4:
                raise KeyboardInterrupt

        stats = capture(srv.url, "sick", tmp_path / "ctrl_c.log", baudrate=500000,
                        on_scan=interrupt)
        assert stats.stop_reason == "interrupted" and stats.scans == 5
        assert not emu.streaming  # the capture stopped the device on its way out
        assert len(read_carmen(tmp_path / "ctrl_c.log").scans) == 5

        stop = threading.Event()
        stats = capture(srv.url, "sick", tmp_path / "stop.log", baudrate=500000,
                        on_scan=lambda s: stop.set() if s.index == 2 else None, stop=stop)
        assert stats.stop_reason == "stopped" and stats.scans == 3

        with pytest.raises(ProtocolError, match="refused variant"):  # nothing is recorded
            capture(srv.url, "sick", tmp_path / "bad.log", scans=1, variant=(180, 0.25))
        assert not (tmp_path / "bad.log").exists()
    with pytest.raises(DeviceError, match="unknown laser protocol 'velodyne'; known: sick, hokuyo"):
        capture("loop://", "velodyne", tmp_path / "x.log")
    with pytest.raises(ValueError, match="sick has no option 'baudrates'; its options: variant"):
        capture("loop://", "sick", tmp_path / "x.log", baudrates=(9600,))


def test_nak_is_retried_then_reported():
    emu, srv = _sick()
    with srv, SickLMS2xx(srv.url, timeout=2.0) as lms:
        lms.connect(baudrate=38400)
        bad = bytearray(sick.cmd_status())
        bad[-1] ^= 0x01
        with pytest.raises(ProtocolError, match="NAK to command 0x31 3 times"):
            lms.transact(bytes(bad), 0xB1)
        assert lms.stats.naks == 3 and lms.stats.retries == 2
        assert lms.request_status().baud == 38400  # and the link still works


def test_loop_and_spy_urls(tmp_path):
    with SickLMS2xx("loop://", timeout=0.5, settle=0.0) as lms:  # our own telegrams come back
        with pytest.raises(DeviceTimeout, match="loop://"):
            lms.detect_baud((9600,), probe_timeout=0.2)
    emu, srv = _urg()
    trace = tmp_path / "spy.txt"
    with srv, HokuyoURG(f"spy://{srv.url}?file={trace}", timeout=3.0) as urg:
        urg.connect()
        assert urg.get_scan().n_beams == 682
        urg.reset(partial=True)
        assert not emu.laser_on
        urg.reset()
    assert "VV" in trace.read_text()


def test_sick_reader_joins_a_stream_left_running_at_another_rate():
    emu, srv = _sick()
    with srv:
        with SickLMS2xx(srv.url, timeout=3.0) as first:
            first.connect(baudrate=500000)
            first.start_continuous()
            first.read_scan()  # ...and the program dies without stopping the stream
        with SickLMS2xx(srv.url, timeout=3.0) as lms:  # opens at 9600: garbage at first
            lms.connect(baudrate=500000)
            assert not emu.streaming and lms.baudrate == 500000
            assert srv.garbled_bytes > 0
            n_before = len(emu.sent)
            scans = list(lms.scans(max_scans=5))
    _check_sequence(scans, emu.sent[n_before:], lambda s, g: _sick_matches(s.ranges, g, 0.01))
