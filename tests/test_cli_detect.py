"""``mcsmatch detect``: object detection from the command line (issue 11 item 5)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(*argv: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]), "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, "-m", "mcsmatch.cli", "detect", *argv], cwd=cwd,
                          capture_output=True, text=True, env=env, timeout=300)


@pytest.mark.slow
def test_detect_sim_json_has_the_issue_keys_and_writes_figures(tmp_path):
    # sim:4's scans 0, 20, 40, 60 see six objects: enough for every key, figure and curve point
    out = _run("sim:4", "--max-scans", "80", "--every", "20", "--json", "--out", "res",
               cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    for key in ("objects", "detected", "false_positives", "recall_at_zero_fp",
                "threshold_at_zero_fp", "curve", "per_model"):
        assert key in summary
    assert summary["objects"] > 0 and 0 <= summary["detected"] <= summary["objects"]
    assert summary["curve"] and all(0 <= c["precision"] <= 1 for c in summary["curve"])
    res = tmp_path / "res"
    for name in ("detect.json", "detect_precision_recall.png", "detect_scan.png"):
        assert (res / name).stat().st_size > 0
    full = json.loads((res / "detect.json").read_text())
    assert len(full["truth"]) == summary["objects"]
    for pm in summary["per_model"].values():   # the shape a real log's per_model has too
        assert set(pm) == {"objects", "detected", "false_positives"}


INTEL = ROOT.parent / "shared" / "datasets" / "carmen" / "intel-corrected.log.gz"


@pytest.mark.slow
@pytest.mark.skipif(not INTEL.exists(), reason="the CARMEN logs are not here")
def test_detect_on_a_real_log_writes_the_detections_figure_and_per_model_of_the_sim_shape(
        tmp_path):
    # intel scans 0-599 every 20th: scan 40 holds a bin-sized detection at 8 nats (seen)
    out = _run(str(INTEL), "--max-scans", "60", "--every", "20", "--json", "--out", "res",
               cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["objects"] is None and summary["scans"] == 3
    assert set(summary["per_model"]) == {"chair", "table", "pillar", "bin"}
    for pm in summary["per_model"].values():
        assert set(pm) == {"objects", "detected", "false_positives"}
        assert pm["objects"] is None and pm["false_positives"] is None
    assert sum(pm["detected"] for pm in summary["per_model"].values()) == summary["detected"]
    full = json.loads((tmp_path / "res" / "detect.json").read_text())
    assert len(full["detections"]) == summary["detected"]
    assert (tmp_path / "res" / "detect_scan.png").stat().st_size > 0
    assert "No artists with labels" not in out.stderr


def test_detect_bad_model_file_is_one_clear_line(tmp_path):
    (tmp_path / "db.json").write_text('{"models": [{"name": "x"}]}')
    out = _run("sim", "--models", "db.json", "--max-scans", "2", cwd=tmp_path)
    assert out.returncode == 1
    assert out.stderr.count("\n") == 1 and "empty outline" in out.stderr
    (tmp_path / "random.bin").write_bytes(bytes(range(256)))
    out = _run("sim", "--models", "random.bin", "--max-scans", "2", cwd=tmp_path)
    assert out.returncode == 1 and "random.bin: not a model database (binary" in out.stderr
    out = _run("sim", "--max-scans", "-1", cwd=tmp_path)
    assert out.returncode == 1 and "--max-scans must be at least 1, got -1" in out.stderr


def test_detect_a_custom_database_places_and_finds_its_own_models(tmp_path):
    from mcsmatch.objects import ModelDatabase, default_database

    ModelDatabase((default_database()["chair"],)).save(tmp_path / "chairs.json")
    out = _run("sim:2", "--models", "chairs.json", "--max-scans", "30", "--every", "3",
               "--json", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert set(summary["per_model"]) <= {"chair"}


def test_detect_sim_12_runs_now_that_its_world_places_every_object(tmp_path):
    # object_world(seed=12) could not place its third table (the first placement has no room
    # left for it): the placement is restarted, and `detect sim:12` runs (it exited 1)
    out = _run("sim:12", "--max-scans", "11", "--every", "5", "--json", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["scans"] == 3 and "removed" in summary["tracked"]


def test_detect_takes_the_scan_source_options(tmp_path, capsys):
    """Like every command that reads scans: a log with a malformed line is read with
    --skip-bad-lines (detect had none of the source options: --topic, --truth, ...)."""
    from mcsmatch.cli import main

    line = "FLASER 180 " + " ".join(["2.000"] * 180) + " 0 0 0 0 0 0 {t} host {t}\n"
    log = tmp_path / "bad.log"
    log.write_text(line.format(t=0) + "FLASER 180 1 2 3\n" + line.format(t=1))
    assert main(["detect", str(log), "--json"]) == 1
    assert "--skip-bad-lines" in capsys.readouterr().err
    assert main(["detect", str(log), "--json", "--skip-bad-lines", "--truth", "none"]) == 0
    assert json.loads(capsys.readouterr().out)["scans"] == 2


def test_detect_jobs_2_gives_the_same_json_as_jobs_1_and_progress_lines(tmp_path):
    args = ("sim:4", "--max-scans", "80", "--every", "20", "--json")
    one = _run(*args, "--jobs", "1", "--progress", "2", cwd=tmp_path)
    two = _run(*args, "--jobs", "2", cwd=tmp_path)
    assert one.returncode == 0 and two.returncode == 0, one.stderr + two.stderr
    a, b = json.loads(one.stdout), json.loads(two.stdout)
    for s in (a, b):
        s.pop("seconds")
        s["tracked"].pop("seconds")
    assert a == b and a["scans"] == 4 and a["detected"] > 0
    lines = [ln for ln in one.stderr.splitlines() if ln.startswith("detect sim:4:")]
    assert [ln.split(",")[0] for ln in lines] == ["detect sim:4: 2/4 scans",
                                                  "detect sim:4: 4/4 scans"]
    assert "detect sim:4:" not in two.stderr          # off by default
    for bad, message in ((("--jobs", "0"), "--jobs must be at least 1, got 0"),
                         (("--progress", "0"), "--progress must be at least 1 scan, got 0")):
        out = _run("sim", "--max-scans", "2", *bad, cwd=tmp_path)
        assert out.returncode == 1 and message in out.stderr
