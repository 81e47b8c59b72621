"""``mcsmatch recognise LOG --map MAP``: a run against a saved map, no odometry; and the
odometry-free defaults of ``evaluate --gate none`` (score acceptance, submap places, the bound)."""

from __future__ import annotations

import json

import pytest

from mcsmatch.cli import main
from mcsmatch.cli.evaluate import DEFAULT_HYPOTHESES
from mcsmatch.recognition import DEFAULT_MIN_SCORE, TopologicalMap
from mcsmatch.recognition.acceptance import PEAK_DROP, VIEW_VETO_SCORE
from mcsmatch.recognition.recogniser import RESCUE_SCORE


@pytest.fixture
def intel_map(intel_path, tmp_path, capsys):
    """A map of the first 70 Intel scans, saved by evaluate (gate none: submap places)."""
    path = tmp_path / "map.json.gz"
    rc = main(["evaluate", str(intel_path), "--max-scans", "70", "--gate", "none", "--json",
               "--no-figures", "--matcher", "mcs", "--out", str(tmp_path / "ev"),
               "--save-map", str(path)])
    assert rc == 0
    s = json.loads(capsys.readouterr().out.splitlines()[0])
    return path, s


@pytest.mark.slow
def test_evaluate_gate_none_uses_the_score_submaps_and_every_place(intel_map):
    path, s = intel_map
    assert s["gate"] == "none" and s["min_score"] == DEFAULT_MIN_SCORE
    assert s["window"] is None and s["place_views"] == "submap"
    from mcsmatch.recognition.recogniser import member_scans

    tmap = TopologicalMap.load(path)
    # every place tried, but not by the scans it is made of (its own and its submap views)
    assert s["matches_attempted"] == sum(70 - len(member_scans(p)) for p in tmap.places)
    assert s["precision"] >= 0.95 and s["recall_at_1m"] > 0.3
    assert 0 < s["recall_bound_at_1m"] <= 1 and s["bound_pairs_at_1m"] > 0
    tmap = TopologicalMap.load(path)
    assert any(len(p.views) > 1 for p in tmap.places)


@pytest.mark.slow
def test_recognise_a_run_against_a_saved_map(intel_path, intel_map, capsys):
    path, _ = intel_map
    rc = main(["recognise", str(intel_path), "--map", str(path), "--max-scans", "110",
               "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["scans"] == 110 and out["min_score"] == DEFAULT_MIN_SCORE
    # the odometry-free defaults of evaluate --gate none: poses refined, refusals rescued
    assert (out["refine"], out["rescue"]) == ("all", RESCUE_SCORE)
    assert out["peak"] == PEAK_DROP  # and the peak test
    assert out["view_check"] == VIEW_VETO_SCORE  # and the views' veto
    assert out["hypotheses"] == DEFAULT_HYPOTHESES == 1  # one hypothesis per pair (stop 23)
    assert out["recognised"] == len(out["recognitions"]) > 30
    assert out["judged"] == out["recognised"]  # one corrected frame: every one is judged
    assert out["precision"] >= 0.95
    assert all(r["score"] >= DEFAULT_MIN_SCORE and r["n_matched"] >= 3
               for r in out["recognitions"])
    # scans 70..109 were not in the map's run: still recognised
    assert any(r["scan"] >= 75 for r in out["recognitions"])
    # a stricter threshold recognises fewer scans; text output names them
    assert main(["recognise", str(intel_path), "--map", str(path), "--max-scans", "40",
                 "--min-score", "1.3"]) == 0
    text = capsys.readouterr().out
    assert "40 scans against" in text and "score >= 1.3" in text


def test_recognise_refuses_unusable_maps(intel_path, tmp_path, capsys):
    empty = tmp_path / "empty.json"
    empty.write_text('{"format": "mcsmatch.topological_map", "version": 2, "places": [], '
                     '"edges": []}')
    assert main(["recognise", str(intel_path), "--map", str(empty)]) == 1
    assert "no places" in capsys.readouterr().err
    assert main(["recognise", str(intel_path), "--map", str(tmp_path / "none.json")]) == 1
    assert "none.json" in capsys.readouterr().err
    assert main(["recognise", str(intel_path), "--map", str(empty), "--min-score",
                 "nan"]) == 1
    assert "finite" in capsys.readouterr().err
    assert main(["recognise", str(intel_path), "--map", str(empty), "--rescue", "lots"]) == 1
    assert "--rescue must be a score or 'off', got 'lots'" in capsys.readouterr().err
    assert main(["recognise", str(intel_path), "--map", str(empty), "--peak", "lots"]) == 1
    assert "--peak must be a score drop or 'off', got 'lots'" in capsys.readouterr().err


@pytest.mark.slow
def test_recognise_warns_when_the_truth_is_in_another_frame(intel_path, intel_map, tmp_path,
                                                             capsys):
    """The run's truth turned and shifted (another correction of the building): every
    recognition "false"; a warning says why, and --truth none judges nothing."""
    from mcsmatch.geometry import Pose2D
    from mcsmatch.io import open_scans
    from mcsmatch.io.trajectory import write_tum

    path, _ = intel_map
    scans = open_scans(str(intel_path), max_scans=110).scans
    moved = Pose2D(5.0, -3.0, 0.7)
    tum = tmp_path / "shifted.tum"
    write_tum(tum, [s.timestamp for s in scans], [moved @ s.true_pose for s in scans])
    args = ["recognise", str(intel_path), "--map", str(path), "--max-scans", "110", "--json"]
    assert main(args + ["--truth", str(tum)]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["true"] == 0
    assert "disagree with the ground truth: is the run's truth in another frame" in cap.err
    assert main(args + ["--truth", "none"]) == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert out["judged"] == 0 and out["recognised"] > 30 and "another frame" not in cap.err


def test_recognise_learn_views_teaches_places_from_the_run(tmp_path, capsys,
                                                          back_and_forth_poses):
    """``--learn-views on``: the places learn views from this run. The back-and-forth corridor
    run of tests/test_recognition_learning.py against a map of two single-scan places: with
    learning, views are learned, and more scans are recognised, none of them falsely; without,
    no view is learned."""

    import numpy as np

    from mcsmatch.evaluation import extract_all
    from mcsmatch.geometry import Pose2D
    from mcsmatch.io import write_carmen
    from mcsmatch.simulator import corridor_world, render_scan

    world = corridor_world(n_people=0, seed=0)
    rng = np.random.default_rng(5)
    poses = back_and_forth_poses
    # odometry drifting 1 mm per scan, so that the log's laser poses read back as the truth
    scans = [render_scan(world, T, rng=rng, index=k, odometry=T @ Pose2D(0.0, 0.001 * (k + 1), 0.0))
             for k, T in enumerate(poses)]
    tmap = TopologicalMap.from_run(scans, [0, 12], features=extract_all(scans),
                                   pose_source="true_pose")
    mpath, log = tmp_path / "map.json.gz", tmp_path / "run-corrected.log"
    tmap.save(mpath)
    write_carmen(log, scans)
    out = {}
    for mode in ("off", "on"):
        assert main(["recognise", str(log), "--map", str(mpath), "--json",
                     "--learn-views", mode]) == 0
        out[mode] = json.loads(capsys.readouterr().out)
    off, on = out["off"], out["on"]
    assert off["learn_views"] is False and off["views_learned"] == 0
    assert on["learn_views"] is True and on["views_learned"] >= 1
    assert on["judged"] == on["recognised"] > off["recognised"]
    assert on["false"] == 0 == off["false"]
    assert main(["recognise", str(log), "--map", str(mpath), "--learn-views", "on",
                 "--accept", "each"]) == 1
    assert "needs --accept distinct" in capsys.readouterr().err
