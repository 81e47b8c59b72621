"""Issue 12 reader defects: max range from one outlier (12.1), damaged logs (12.2, 12.3),
binary garbage (12.15), progress while loading (12.17)."""

from __future__ import annotations

import gzip
import warnings
from pathlib import Path

import numpy as np
import pytest

from mcsmatch.cli import main
from mcsmatch.errors import LogFormatError
from mcsmatch.io import read_carmen, write_carmen
from mcsmatch.io.carmen import DEFAULT_FLASER_MAX_RANGE
from mcsmatch.scan import Scan

DATA = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "carmen"
INTEL = DATA / "intel-corrected.log.gz"


@pytest.fixture(scope="module")
def intel_lines():
    if not INTEL.exists():
        pytest.skip(f"real dataset not available: {INTEL}")
    with gzip.open(INTEL, "rt") as fh:
        return fh.readlines()


def _quiet_read(path, **kw):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        log = read_carmen(path, **kw)
    return log, [str(w.message) for w in caught if issubclass(w.category, UserWarning)]


# ----------------------------------------------------------------------------------------------
# 12.1: one 500 m reading must not change the whole log
# ----------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_one_outlier_reading_changes_nothing_but_itself(intel_lines, tmp_path):
    lines = list(intel_lines)
    k = [i for i, line in enumerate(lines) if line.startswith("FLASER")][300]
    tokens = lines[k].split(" ")
    assert tokens[0] == "FLASER" and tokens[1] == "180"
    tokens[2 + 40] = "500.000"  # beam 40 of the 301st scan
    lines[k] = " ".join(tokens)
    bad = tmp_path / "intel-outlier.log.gz"
    with gzip.open(bad, "wt") as fh:
        fh.writelines(lines)
    ref = read_carmen(INTEL)
    with pytest.warns(UserWarning, match=r"1 reading\(s\) above the laser's maximum range "
                      r"\(no-return code 81.83 m\) read as no-returns"):
        log = read_carmen(bad)
    assert log.max_range == ref.max_range == pytest.approx(81.829)
    assert log.max_range_source == "no-return code 81.83 m"
    assert log.n_out_of_range == 1 and ref.n_out_of_range == 0
    assert log.n_no_return == ref.n_no_return + 1 == 4173
    for i, (a, b) in enumerate(zip(ref.scans, log.scans, strict=True)):
        assert a.max_range == b.max_range
        if i != 300:
            assert np.array_equal(a.ranges, b.ranges)
            assert np.array_equal(a.valid_mask, b.valid_mask)
    odd = log.scans[300]
    assert odd.ranges[40] == 500.0 and odd.no_return_mask[40] and not odd.valid_mask[40]
    others = np.ones(180, bool)
    others[40] = False
    assert np.array_equal(odd.valid_mask[others], ref.scans[300].valid_mask[others])


def _flaser(ranges, t=0.0) -> str:
    r = " ".join(f"{v:.3f}" for v in ranges)
    return f"FLASER {len(ranges)} {r} 0 0 0 0 0 0 {t} host {t}\n"


def test_no_code_uses_the_declared_max_then_the_default(tmp_path):
    p = tmp_path / "m.log"
    ranges = np.linspace(1, 9, 180)
    ranges[5] = 500.0  # one outlier, no no-return code in the file
    p.write_text("".join(_flaser(ranges, t=k) for k in range(3)))
    log, msgs = _quiet_read(p)
    assert log.max_range == DEFAULT_FLASER_MAX_RANGE and log.max_range_source.startswith("default")
    assert log.n_out_of_range == 3 and any("3 reading(s) above" in m for m in msgs)
    assert all(s.no_return_mask[5] and s.valid_mask[6:].all() for s in log.scans)
    p.write_text("PARAM robot_front_laser_max 8 nohost 0\n"
                 + "".join(_flaser(ranges, t=k) for k in range(3)))
    log, _ = _quiet_read(p)
    assert log.max_range == 8.0 and log.max_range_source == "PARAM robot_front_laser_max"
    assert int(log.scans[0].no_return_mask.sum()) == int(np.sum(ranges >= 8.0))


def test_a_tall_spike_of_real_readings_is_not_taken_for_a_code(tmp_path):
    # a robot standing in front of a wall: beam 90 reads 3.456 m in every one of 50 scans,
    # while other beams see farther; that spike is no no-return code
    rng = np.random.default_rng(0)
    lines = []
    for k in range(50):
        r = np.round(rng.uniform(1, 20, 180), 3)
        r[90] = 3.456
        lines.append(_flaser(r, t=k))
    p = tmp_path / "still.log"
    p.write_text("".join(lines))
    log, _ = _quiet_read(p)
    assert log.max_range == DEFAULT_FLASER_MAX_RANGE
    assert all(s.valid_mask.all() for s in log.scans)


def test_the_farthest_reading_of_a_standing_robot_is_not_taken_for_a_code(tmp_path):
    # a robot standing still: beam 90 sees 12.00 m through a doorway in each of 50 scans and
    # is the farthest reading of the log; one bearing is no no-return code (it was: 50 real
    # readings became no-returns)
    rng = np.random.default_rng(1)
    room = rng.uniform(2, 6, 180)
    room[90] = 12.0
    p = tmp_path / "doorway.log"
    p.write_text("".join(_flaser(np.round(room + rng.normal(0, 0.002, 180), 2), t=k)
                         for k in range(50)))
    log, _ = _quiet_read(p)
    assert log.max_range == DEFAULT_FLASER_MAX_RANGE
    assert all(s.valid_mask.all() for s in log.scans)
    assert sum(s.ranges[90] == 12.0 for s in log.scans) >= 40  # the spike is really there


def test_one_corrupt_line_of_identical_values_is_not_taken_for_the_code(tmp_path):
    # 50 scans with a few 81.91 no-returns each, and one corrupt line reading 500 m on every
    # beam: the corrupt line is out of range, the 81.91 readings stay no-returns (they became
    # valid 81.91 m readings when the corrupt value was taken for the code)
    rng = np.random.default_rng(2)
    lines = []
    for k in range(50):
        r = np.round(rng.uniform(0.5, 20, 180), 3)
        r[k % 170:k % 170 + 3] = 81.91
        lines.append(_flaser(np.full(180, 500.0) if k == 25 else r, t=k))
    p = tmp_path / "corrupt.log"
    p.write_text("".join(lines))
    log, msgs = _quiet_read(p)
    assert log.max_range <= 81.91
    assert log.n_out_of_range == 180 and any("180 reading(s) above" in m for m in msgs)
    assert all(not s.valid_mask[np.isclose(s.ranges, 81.91)].any() for s in log.scans)


# ----------------------------------------------------------------------------------------------
# 12.2 / 12.3: killed or disk-full captures stay readable
# ----------------------------------------------------------------------------------------------
def test_truncated_gzip_capture_recovers_every_complete_line_by_default(tmp_path, capsys):
    rng = np.random.default_rng(4)
    scans = [Scan.from_fov(np.round(rng.uniform(0.5, 8, 181), 3), timestamp=float(k))
             for k in range(40)]
    p = tmp_path / "k.log.gz"
    write_carmen(p, scans)  # sync-flushed gzip members, as capture writes
    blob = p.read_bytes()
    for cut in (len(blob) - 8, len(blob) // 2, len(blob) // 5):
        p.write_bytes(blob[:cut])
        with pytest.warns(UserWarning, match="log ends early"):
            log = read_carmen(p)
        assert 0 < len(log.scans) <= 40 and log.truncated
        for a, b in zip(scans, log.scans, strict=False):
            assert np.array_equal(a.ranges, b.ranges)
    # a CLI command reads it too (it used to fail with "truncated or corrupt compressed stream")
    # and says so once, in one line of its own (not the library's source line, not twice)
    p.write_bytes(blob[: len(blob) // 2])
    capsys.readouterr()
    assert main(["features", str(p), "0", "--json"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mcsmatch features: warning: k.log.gz: log ends "
                                               "early"), err


def test_a_raw_log_is_flagged_and_read_without_truth_on_request(tmp_path, capsys):
    """A raw FLASER log's laser pose is its odometry: "auto" warns, ``truth="none"`` drops it."""
    from mcsmatch.io import open_scans

    def flaser_log(path, shift):  # FLASER n ranges.. laser x y theta, odom x y theta, stamps
        lines = [f"FLASER 180 {' '.join(['2.0'] * 180)} {0.1 * k + shift} 0.0 {0.01 * k} "
                 f"{0.1 * k} 0.0 {0.01 * k} {k}.0 host {k}.0" for k in range(5)]
        path.write_text("\n".join(lines) + "\n")

    p = tmp_path / "raw.log"
    flaser_log(p, 0.0)
    with pytest.warns(UserWarning, match="laser pose equals its odometry: a raw log"):
        log = read_carmen(p)
    assert len(log.scans) == 5 and all(s.true_pose is not None for s in log.scans)
    # a corrected log (truth differs from the odometry) says nothing
    flaser_log(tmp_path / "c.log", 0.05)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_carmen(tmp_path / "c.log")
    # --truth none: no ground truth and no warning, the odometry kept
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        scans = open_scans(str(p), truth="none").scans
    assert all(s.true_pose is None and s.odometry is not None for s in scans)
    assert all(s.true_pose is None for s in open_scans("sim:1", max_scans=3, truth="none").scans)
    capsys.readouterr()
    assert main(["evaluate", str(p), "--truth", "none", "--no-figures"]) == 1
    assert "no ground-truth poses" in capsys.readouterr().err


def test_gzip_with_nothing_readable_is_an_error(tmp_path):
    p = tmp_path / "z.log.gz"
    p.write_bytes(b"\x1f\x8b\x08\x00" + b"\xff" * 64)
    with pytest.raises(LogFormatError, match="corrupt compressed stream, nothing readable"):
        read_carmen(p)


# ----------------------------------------------------------------------------------------------
# 12.15: not a CARMEN log at all
# ----------------------------------------------------------------------------------------------
def test_binary_garbage_says_it_is_not_a_carmen_log(tmp_path, capsys):
    p = tmp_path / "garbage.log"
    p.write_bytes(np.random.default_rng(1).integers(0, 256, 20_000, dtype=np.uint8).tobytes())
    for mode in ("raise", "warn"):
        with pytest.raises(LogFormatError, match="garbage.log: not a CARMEN log: binary data"):
            read_carmen(p, on_error=mode)
    assert main(["match", str(p), "0", "1"]) == 1
    err = capsys.readouterr().err
    assert "not a CARMEN log" in err and "0 scans" not in err
    text = tmp_path / "notes.txt"
    text.write_text("hello world\nthis is not a log\n")
    with pytest.raises(LogFormatError, match="not a CARMEN log: text, and 0 of its 2 lines"):
        read_carmen(text)
    # an empty file or a comment-only file is still an empty log, not an error
    (tmp_path / "e.log").write_text("# CARMEN Logfile\n")
    assert read_carmen(tmp_path / "e.log").scans == []


def test_skip_bad_lines_option(tmp_path, capsys, caplog):
    p = tmp_path / "b.log"
    good = _flaser(np.linspace(1, 5, 180), t=0) + _flaser(np.linspace(1, 5, 180), t=1)
    p.write_text(good + "FLASER 180 1 2 3\n" + _flaser(np.linspace(1, 5, 180), t=2))
    assert main(["features", str(p), "2", "--json"]) == 1
    err = capsys.readouterr().err
    assert "b.log:3: FLASER expects 191 tokens" in err
    assert "(--skip-bad-lines skips malformed lines)" in err  # the way out is named
    with caplog.at_level("INFO", logger="mcsmatch.io.carmen"):
        assert main(["features", str(p), "2", "--json", "--skip-bad-lines"]) == 0
    assert "mcsmatch features: warning: b.log: skipped 1 malformed" in capsys.readouterr().err
    # each skipped line is logged at INFO only: the warning above is the one line a user sees
    assert [r.levelname for r in caplog.records if "line skipped" in r.getMessage()] == ["INFO"]


# ----------------------------------------------------------------------------------------------
# 12.17: progress while loading
# ----------------------------------------------------------------------------------------------
def test_progress_callback_reaches_the_file_size(intel_lines):
    calls = []
    read_carmen(INTEL, progress=lambda done, total: calls.append((done, total)))
    size = INTEL.stat().st_size
    assert len(calls) > 3 and calls[-1] == (size, size)
    done = [d for d, _ in calls]
    assert done == sorted(done) and all(t == size for _, t in calls)


def test_cli_progress_line_only_for_loads_over_a_second(monkeypatch, capsys):
    from mcsmatch.cli import _common

    lines = []

    class FakeProgress:
        def __init__(self, label):
            self.label, self.enabled = label, True

        def __call__(self, done, total):
            lines.append((self.label, done, total))

    monkeypatch.setattr(_common, "Progress", FakeProgress)
    slow = _common._DelayedProgress("loading x", delay=0.0)
    slow(5, 10)
    fast = _common._DelayedProgress("loading y", delay=60.0)
    fast(5, 10)
    assert lines == [("loading x", 5, 10)]


def _run_on_pty(code: str) -> str:
    """Run ``code`` in a child Python whose stderr is a real pseudo-terminal; its stderr text."""
    import os
    import pty
    import subprocess
    import sys

    master, slave = pty.openpty()
    try:
        proc = subprocess.Popen([sys.executable, "-c", code], stderr=slave,
                                stdout=subprocess.DEVNULL, env=dict(os.environ))
        os.close(slave)
        chunks = []
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO: the child closed the terminal
                break
            if not data:
                break
            chunks.append(data)
        proc.wait(timeout=60)
    finally:
        os.close(master)
    return b"".join(chunks).decode(errors="replace")


@pytest.mark.slow
@pytest.mark.skipif(not INTEL.exists(), reason="real dataset not available")
def test_progress_line_on_a_real_terminal_and_none_on_a_pipe():
    import subprocess
    import sys

    code = ("from mcsmatch.cli._common import _DelayedProgress\n"
            "from mcsmatch.io import open_scans\n"
            f"open_scans({str(INTEL)!r}, progress=_DelayedProgress('loading intel', delay=0))\n")
    text = _run_on_pty(code)
    assert "loading intel: " in text and "(100%)" in text
    piped = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           check=True)
    assert piped.stderr == ""  # not a terminal: no progress line in logs or pipes
