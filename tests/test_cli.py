"""The ``mcsmatch`` command: demo, match, features, capture, errors (evaluate has its own file)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import mcsmatch
from mcsmatch import __version__
from mcsmatch.cli import EXIT_BROKEN_PIPE, EXIT_USAGE, main

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("module", ["mcsmatch.cli", "mcsmatch"])
def test_version(module):
    out = subprocess.run([sys.executable, "-m", module, "--version"], capture_output=True,
                         text=True, check=True)
    assert out.stdout.strip() == f"mcsmatch {__version__}"


def test_match_json_on_the_simulator(capsys):
    assert main(["match", "sim", "100", "101", "--matcher", "mcs", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    for key in ("matcher", "accepted", "n_matched", "x", "y", "theta", "match_ms"):
        assert key in d
    assert d["matcher"] == "mcs" and d["accepted"] is True
    # scan 101 is 0.2 m further along the route: the pose agrees with the simulator's truth
    assert abs(d["x"] - d["true"]["x"]) < 0.1 and abs(d["theta"] - d["true"]["theta"]) < 0.03
    assert d["error"]["distance"] < 0.1
    # the raw scans reach the matcher: the true pose is scored by the sensor model, and well
    sc = d["score"]
    assert sc is not None and sc["score"] > 1.0 and sc["hits"] > 10 * max(sc["conflicts"], 1)


def test_match_gate_without_odometry_is_an_error(tmp_path, capsys):
    """--gate on scans without odometry cannot gate: said so, not a match silently ungated."""
    from mcsmatch.io import write_carmen
    from mcsmatch.scan import Scan
    from mcsmatch.simulator import simulate_run

    scans = [Scan(ranges=s.ranges, angles=s.angles, timestamp=s.timestamp,
                  max_range=s.max_range) for s in simulate_run(seed=0, n_scans=12).scans]
    p = tmp_path / "raw.log"
    write_carmen(p, scans)  # RAWLASER1 lines: no odometry
    assert main(["match", str(p), "0", "10", "--gate"]) == 1
    assert "--gate needs odometry on both scans; scans I and J" in capsys.readouterr().err
    assert main(["match", str(p), "0", "10", "--gate", "odometry"]) == 1  # the same, spelt out
    capsys.readouterr()
    assert main(["match", str(p), "0", "10", "--json"]) == 0  # the scans alone still match
    assert main(["match", str(p), "0", "10", "--gate", "none", "--json"]) == 0  # as elsewhere


def test_match_real_log_text_and_plot(intel_path, tmp_path, capsys):
    png = tmp_path / "m.png"
    assert main(["match", str(intel_path), "200", "201", "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "triad: scan 201 against scan 200" in out and "true pose" in out
    assert "sensor-model score:" in out
    assert png.stat().st_size > 10_000


def test_features_json_and_plot(tmp_path, capsys):
    png = tmp_path / "f.png"
    assert main(["features", "sim", "50", "--json", "--plot", str(png)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert len(d["points"]) == len(d["kinds"]) >= 5 and len(d["lines"]) >= 3
    assert set(d["kinds"]) <= {"point", "edge"}
    assert png.stat().st_size > 10_000


def test_demo_small_run(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--scans", "120", "--places", "3"]) == 0
    text = capsys.readouterr().out
    assert "precision" in text and "triad" in text and "mcs" in text
    for name in ("fig10_within_gate.png", "fig11_outside_gate.png", "fig12_false_vs_features.png",
                 "summary.json", "matches.csv", "config.json"):
        assert (out / name).stat().st_size > 0
    summaries = json.loads((out / "summary.json").read_text())
    assert {s["matcher"] for s in summaries} == set(mcsmatch.MATCHERS)  # every registered one
    assert all(s["matches_attempted"] == 120 * 3 - 3 for s in summaries)  # own scans excluded
    assert all(s["true_accepted"] > 0 for s in summaries)


@pytest.mark.parametrize("argv, message", [
    (["match", "no/such/log.gz", "0", "1"], "no such log file"),
    (["match", "sim", "0", "100000"], "out of range"),
    (["match", "sim", "0", "1", "--matcher", "nope"], "unknown matcher"),
    (["features", "sim", "99999"], "out of range"),
    (["match", "sim", "x", "1"], "invalid int value"),
    (["no-such-command"], "invalid choice"),
    (["match", "sim:abc", "0", "1"], "integer seed"),
    # issue 12.12: Python's "from the end" would silently match the last scan as "scan -1"
    (["match", "sim", "-1", "1"], "I index -1 is negative"),
    (["match", "sim", "0", "-2"], "J index -2 is negative"),
    (["features", "sim", "-1"], "scan index -1 is negative"),
    (["evaluate", "sim", "--window", "-1"], "--window must be 0 (every place) or positive, got -1"),
    # an option the subcommand does not take: the error names the subcommand and its --help
    (["match", "sim", "0", "1", "--bogus"],
     "mcsmatch match: error: unrecognized arguments: --bogus (see mcsmatch match --help)"),
    (["match", "sim", "0", "1", "--gate", "anchored"], "invalid choice: 'anchored'"),
])
def test_known_errors_print_one_line_and_exit_1(argv, message, capsys):
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's own errors exit through the parser
        rc = exc.code
    assert rc == 1
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and err.startswith("mcsmatch")


@pytest.mark.parametrize("command", [["evaluate", "sim"], ["loops", "sim"], ["localise", "sim"],
                                     ["detect", "sim"], ["convert", "sim", "{out}"]])
def test_max_scans_means_the_same_in_every_command(command, tmp_path, capsys):
    """One option, one check (cli/_common.add_max_scans_argument): below 1 it is refused in
    one line before anything is read or written; 2 cuts the source to its first two scans."""
    argv = [a.format(out=tmp_path / "o.log") for a in command]
    assert main(argv + ["--max-scans", "0"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.endswith("--max-scans must be at least 1, got 0") and len(err.splitlines()) == 1
    if command[0] == "convert":
        from mcsmatch.io import open_scans

        assert main(argv + ["--max-scans", "2"]) == 0

        assert len(open_scans(tmp_path / "o.log").scans) == 2


@pytest.mark.parametrize("command", [["features", "{log}", "0"], ["match", "{log}", "0", "1"],
                                     ["loops", "{log}"], ["convert", "{log}", "{out}"]])
def test_a_log_without_laser_lines_says_so_once(command, tmp_path, capsys):
    """An ODOM-only log: one line saying it has no scans and which lines would be scans, the
    same for every command (each used to fail its own way: "index 0 out of range", "got 0")."""
    log = tmp_path / "odom.log"
    log.write_text("".join(f"ODOM {0.1 * k} 0 0 0 0 0 {k} host {k}\n" for k in range(20)))
    argv = [a.format(log=log, out=tmp_path / "o.log") for a in command]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"{log}: no laser scans in it" in err
    assert "FLASER" in err and not (tmp_path / "o.log").exists()


def test_malformed_log_is_one_clear_line(tmp_path, capsys):
    bad = tmp_path / "bad.log"
    bad.write_text("FLASER 3 1.0 2.0\n")
    assert main(["match", str(bad), "0", "1"]) == 1
    err = capsys.readouterr().err
    assert "bad.log:1" in err


@pytest.mark.timeout(60)
def test_capture_from_an_emulator_over_a_pty(tmp_path, capsys):
    from mcsmatch.devices import SickLMSEmulator
    from mcsmatch.devices.pty import PtyServer
    from mcsmatch.io.carmen import read_carmen

    log = tmp_path / "run.log"
    with PtyServer(SickLMSEmulator(seed=3)) as srv:
        rc = main(["capture", "--port", srv.url, "--protocol", "sick", "--out", str(log),
                   "--scans", "5", "--baud", "500000"])
    assert rc == 0
    assert "captured 5 scans" in capsys.readouterr().out
    scans = read_carmen(log).scans
    assert len(scans) == 5 and scans[0].n_beams == 361


@pytest.mark.timeout(90)
def test_capture_with_a_map_prints_recognised_places(tmp_path, capsys):
    """Live recognition: the emulator walks the simulated route from its start, where a place is."""
    from mcsmatch.devices import SickLMSEmulator
    from mcsmatch.devices.pty import PtyServer
    from mcsmatch.places import TopologicalMap
    from mcsmatch.simulator import simulate_run

    run = simulate_run(seed=3, n_scans=3)
    map_path = tmp_path / "map.json.gz"
    TopologicalMap.from_run(run.scans, [0], pose_source="true_pose").save(map_path)
    with PtyServer(SickLMSEmulator(seed=3)) as srv:
        rc = main(["capture", "--port", srv.url, "--protocol", "sick", "--out",
                   str(tmp_path / "run.log"), "--scans", "3", "--baud", "500000",
                   "--map", str(map_path)])
    out = capsys.readouterr().out
    assert rc == 0 and "captured 3 scans" in out
    assert "scan 0: place p0, score " in out  # the emulator starts at the place


def test_bare_command_prints_the_usage_and_exits_2(capsys):
    """Issue 12.11: ``mcsmatch`` alone is a usage error (exit 2, usage on stderr), not success."""
    assert main([]) == EXIT_USAGE == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("usage: mcsmatch")
    for command in ("demo", "match", "features", "evaluate", "bench"):
        assert command in captured.err


def test_bare_command_exit_code_in_a_real_process():
    out = subprocess.run([sys.executable, "-m", "mcsmatch.cli"], capture_output=True, text=True,
                         env=_env(), timeout=60)
    assert out.returncode == 2 and out.stdout == "" and "usage: mcsmatch" in out.stderr


def _env() -> dict[str, str]:
    """This checkout first on the path, whatever the environment installed."""
    return {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}


def _run_into_a_closed_pipe(argv: list[str]) -> subprocess.CompletedProcess:
    """Run the command with standard output a real pipe whose reader has already gone.

    This is ``mcsmatch ... | head`` made deterministic: ``head`` exits after its lines, and every
    later write of the command fails with EPIPE; here the reader is closed before the command
    starts, so its first write (or the flush at exit) fails.
    """
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        return subprocess.run([sys.executable, "-m", "mcsmatch.cli", *argv], stdout=write_end,
                              stderr=subprocess.PIPE, text=True, env=_env(), timeout=120)
    finally:
        os.close(write_end)


@pytest.mark.parametrize("argv", [
    ["features", "sim", "50"],            # output printed by a subcommand
    ["match", "sim", "100", "101", "--json"],
    ["--version"],                        # output printed by argparse itself
])
def test_broken_pipe_exits_quietly_like_unix_tools(argv):
    """Issue 12.10: no "Broken pipe" error line and no traceback; 141 = 128 + SIGPIPE."""
    out = _run_into_a_closed_pipe(argv)
    assert out.stderr == ""
    assert out.returncode == EXIT_BROKEN_PIPE == 141


def test_a_broken_pipe_that_is_not_stdout_is_still_an_error(monkeypatch, capsys):
    """A device connection that breaks (``socket://``) is a real error: one line, exit 1."""
    from mcsmatch.cli import features

    def broken(args):
        raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(features, "run", broken)
    assert main(["features", "sim", "0"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("mcsmatch features: error:") and "Broken pipe" in err


@pytest.mark.parametrize(("argv", "message"), [
    (["loops", "sim", "--out", "{afile}"], "--out {afile}: exists and is not a folder"),
    (["evaluate", "sim", "--out", "{afile}/sub"], "cannot make it under {afile}"),
    (["demo", "--out", "{afile}"], "exists and is not a folder"),
    (["evaluate", "sim", "--save-map", "{tmp}"], "is a folder, not a file"),
    (["localise", "sim", "--save-map", "{tmp}/no/map.npz"], "there is no folder"),
    (["match", "sim", "0", "1", "--plot", "{tmp}/m.txt"], "matplotlib writes"),
    (["features", "sim", "0", "--plot", "{tmp}/none/f.png"], "there is no folder"),
])
def test_output_paths_are_refused_before_the_work(argv, message, tmp_path, capsys, monkeypatch):
    """A bad --out / --save-map / --plot fails at once, naming the option (an Intel loops run
    takes minutes: the error used to come after it, as [Errno 17] File exists)."""
    import mcsmatch.io

    afile = tmp_path / "afile"
    afile.write_text("x")
    fill = {"afile": str(afile), "tmp": str(tmp_path)}

    def no_work(*a, **k):
        raise AssertionError("the scans were read: the path was not checked first")

    monkeypatch.setattr(mcsmatch.io, "open_scans", no_work)
    assert main([a.format(**fill) for a in argv]) == 1
    assert message.format(**fill) in capsys.readouterr().err
