"""``mcsmatch evaluate`` and ``mcsmatch bench`` on a small real log (the first 80 Intel scans)."""

from __future__ import annotations

import csv
import json

import pytest

from mcsmatch.cli import main
from mcsmatch.cli.evaluate import DEFAULT_HYPOTHESES

REQUIRED = ("matcher", "log", "scans", "places", "matches_attempted", "accepted",
            "true_accepted", "false_accepted", "precision", "recall_at_1m", "recall_at_2m",
            "false_match_rate_by_features", "median_match_ms", "p95_match_ms")


def _json_lines(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.strip()]


def _csv_without_timing(path) -> list[dict]:
    with open(path) as fh:
        return [{k: v for k, v in row.items() if k != "match_ms"} for row in csv.DictReader(fh)]


@pytest.fixture
def intel_80(intel_path):
    """The Intel log (the tests read only its first scans with --max-scans)."""
    return str(intel_path)


def test_evaluate_json_keys_and_sane_values(intel_80, tmp_path, capsys):
    out = tmp_path / "res"
    rc = main(["evaluate", intel_80, "--max-scans", "80", "--json", "--out", str(out),
               "--no-figures", "--save-map", str(tmp_path / "map.json.gz")])
    assert rc == 0
    lines = _json_lines(capsys.readouterr().out)
    assert len(lines) == 1
    s = lines[0]
    for key in REQUIRED:
        assert key in s, key
    assert s["matcher"] == "triad" and s["scans"] == 80 and s["places"] >= 5
    # own scans excluded, places beyond the 5 m window not tried
    assert 0 < s["matches_attempted"] <= 80 * s["places"] - s["places"]
    assert s["accepted"] == s["true_accepted"] + s["false_accepted"] + s["unknown_accepted"]
    assert 0 < s["accepted"] <= s["matches_attempted"]
    assert 0.9 <= s["precision"] <= 1.0
    assert 0.0 < s["recall_at_1m"] <= 1.0 and 0.0 < s["recall_at_2m"] <= 1.0
    assert s["recall_at_2m"] <= s["recall_at_1m"] + 1e-12 or s["pairs_seen_at_2m"] > 0
    assert all(0.0 <= v <= 1.0 for v in s["false_match_rate_by_features"].values())
    assert all(int(k) >= 3 for k in s["false_match_rate_by_features"])
    assert 0 < s["median_match_ms"] <= s["p95_match_ms"] < 1000
    assert s["own_scan_excluded"] is True and s["gate"] == "odometry" and s["min_matches"] == 3
    assert s["window"] == 5.0
    for name in ("summary.json", "config.json", "matches.csv", "precision_recall.csv"):
        assert (out / name).exists()
    assert len(_csv_without_timing(out / "matches.csv")) == s["matches_attempted"]
    assert main(["evaluate", intel_80, "--max-scans", "80", "--json", "--no-figures", "--out",
                 str(tmp_path / "all"), "--window", "0", "--gate", "none",
                 "--save-map", str(tmp_path / "submaps.json.gz")]) == 0
    every = _json_lines(capsys.readouterr().out)[0]
    # every place tried but by the scans it is made of (its own and its submap views)
    from mcsmatch.recognition import TopologicalMap
    from mcsmatch.recognition.recogniser import member_scans

    submaps = TopologicalMap.load(tmp_path / "submaps.json.gz")
    assert len(submaps) == s["places"]
    assert every["matches_attempted"] == sum(80 - len(member_scans(p)) for p in submaps.places)
    assert every["matches_attempted"] < 80 * s["places"] - s["places"]
    # without a prediction the matchers' chance test (AcceptanceParams.max_nfa) considers every
    # pose, not only those in the gate, so it is stricter: fewer may be accepted than with the gate
    assert every["window"] is None and every["accepted"] > 0
    # the saved map gives the same evaluation when passed back with --places
    rc = main(["evaluate", intel_80, "--max-scans", "80", "--json", "--no-figures",
               "--out", str(tmp_path / "again"), "--places", str(tmp_path / "map.json.gz")])
    assert rc == 0
    again = _json_lines(capsys.readouterr().out)[0]
    for key in ("places", "accepted", "true_accepted", "precision", "recall_at_1m"):
        assert again[key] == s[key]


def test_jobs_2_equals_jobs_1(intel_80, tmp_path, capsys):
    args = ["evaluate", intel_80, "--max-scans", "60", "--json", "--no-figures",
            "--matcher", "all"]
    assert main(args + ["--out", str(tmp_path / "j1"), "--jobs", "1"]) == 0
    one = _json_lines(capsys.readouterr().out)
    assert main(args + ["--out", str(tmp_path / "j2"), "--jobs", "2"]) == 0
    two = _json_lines(capsys.readouterr().out)
    timing = ("median_match_ms", "p95_match_ms", "mean_match_ms", "total_match_s", "run_seconds",
              "extraction_seconds", "wall_seconds", "results")
    for a, b in zip(one, two):
        assert {k: v for k, v in a.items() if k not in timing} == \
            {k: v for k, v in b.items() if k not in timing}
    assert _csv_without_timing(tmp_path / "j1" / "matches.csv") == \
        _csv_without_timing(tmp_path / "j2" / "matches.csv")


def test_evaluate_text_output_and_given_places(intel_80, tmp_path, capsys):
    rc = main(["evaluate", intel_80, "--max-scans", "50", "--places", "5,20,40",
               "--out", str(tmp_path / "r")])
    assert rc == 0
    text = capsys.readouterr().out
    assert "50 scans, 3 places" in text and "precision" in text and "triad" in text
    for fig in ("fig10_within_gate.png", "fig11_outside_gate.png", "fig12_false_vs_features.png",
                "precision_recall.png", "recall_vs_distance.png", "map.png"):
        assert (tmp_path / "r" / fig).stat().st_size > 1000


@pytest.mark.parametrize("extra, message", [
    (["--places", "5,99999"], "out of range"),
    (["--places", "a,b"], "comma-separated"),
    (["--matcher", "nosuch"], "unknown matcher"),
    (["--min-matches", "2"], "at least 3"),
    (["--jobs", "0"], "at least 1"),
    (["--window", "-1"], "--window must be 0 (every place) or positive, got -1"),
    (["--window", "-0.5", "--gate", "none"], "got -0.5"),
    (["--gate", "none", "--accept", "each", "--learn-views", "on"], "needs --accept distinct"),
    (["--gate", "anchored", "--learn-views", "on"], "needs --accept distinct"),
    (["--see-angle", "-10"], "--see-angle is a heading difference in degrees, in (0, 180]"),
    (["--place-heading", "-5"], "--place-heading is a heading difference"),
    (["--spacing", "nan"], "--spacing must be a finite number, got nan"),
    (["--max-scans", "-1"], "--max-scans must be at least 1, got -1"),
    (["--gate", "none", "--rescue", "lots"], "--rescue must be a score or 'off', got 'lots'"),
    (["--gate", "none", "--rescue", "inf"], "--rescue must be finite"),
    (["--gate", "none", "--peak", "lots"], "--peak must be a score drop or 'off', got 'lots'"),
    (["--gate", "none", "--peak", "nan"], "--peak must be finite"),
    (["--gate", "none", "--min-score", "off", "--accept", "each", "--peak", "0.3"],
     "--peak needs a score threshold (--min-score)"),
    (["--gate", "none", "--view-check", "lots"], "--view-check must be a score or 'off', got"),
    (["--gate", "none", "--view-check", "inf"], "--view-check must be finite"),
    (["--gate", "none", "--min-score", "off", "--accept", "each", "--view-check", "0"],
     "--view-check needs a score threshold (--min-score)"),
    (["--gate", "none", "--accept", "each", "--turned-rival", "lone"],
     "--turned-rival lone needs --accept distinct"),
    (["--gate", "none", "--hypotheses", "0"], "--hypotheses must be at least 1, got 0"),
    (["--gate", "none", "--alternative-rivals", "on"], "needs --hypotheses 2 or more"),
    (["--gate", "none", "--accept", "each", "--hypotheses", "3", "--alternative-rivals", "on"],
     "--alternative-rivals on needs --accept distinct"),
])
def test_bad_arguments_fail_cleanly(intel_80, tmp_path, capsys, extra, message):
    rc = main(["evaluate", intel_80, "--max-scans", "20", "--out", str(tmp_path)] + extra)
    assert rc == 1
    assert message in capsys.readouterr().err


def test_missing_log_and_corrupt_map(tmp_path, capsys):
    assert main(["evaluate", str(tmp_path / "nope.log")]) == 1
    assert "no such log" in capsys.readouterr().err


def test_corrupt_map_file_is_one_clear_line(intel_80, tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "mcsmatch.topological_map", "version": 99, "places": []}')
    rc = main(["evaluate", intel_80, "--max-scans", "20", "--places", str(bad),
               "--out", str(tmp_path / "o")])
    assert rc == 1
    assert "newer than this mcsmatch supports" in capsys.readouterr().err


def test_bench_cli(tmp_path, capsys):
    rc = main(["bench", "--matcher", "triad", "--features", "8,12", "--outliers", "0,0.5",
               "--repeats", "2", "--json", "--out", str(tmp_path)])
    assert rc == 0
    rows = _json_lines(capsys.readouterr().out)
    assert len(rows) == 4 and {r["n_features"] for r in rows} == {8, 12}
    assert all(r["recovered"] == 1.0 for r in rows if r["outlier_ratio"] == 0.0)
    assert (tmp_path / "bench.png").exists() and (tmp_path / "bench.md").exists()
    assert main(["bench", "--outliers", "1.5", "--out", str(tmp_path)]) == 1


def test_place_heading_adds_places_for_opposite_revisits(intel_80, tmp_path, capsys):
    base = ["evaluate", intel_80, "--max-scans", "200", "--json", "--no-figures",
            "--matcher", "triad"]
    assert main(base + ["--out", str(tmp_path / "a")]) == 0
    by_position = _json_lines(capsys.readouterr().out)[0]
    assert main(base + ["--out", str(tmp_path / "b"), "--place-heading", "90"]) == 0
    by_pose = _json_lines(capsys.readouterr().out)[0]
    assert by_pose["places"] > by_position["places"]


def test_a_map_without_places_is_refused(intel_80, tmp_path, capsys):
    empty = tmp_path / "empty.json"
    empty.write_text('{"format": "mcsmatch.topological_map", "version": 1, "places": [], '
                     '"edges": []}')
    rc = main(["evaluate", intel_80, "--max-scans", "20", "--places", str(empty),
               "--out", str(tmp_path / "o")])
    assert rc == 1
    err = capsys.readouterr().err
    assert "the map has no places" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()  # refused before any work


def test_text_output_explains_recall_at_2m(intel_80, tmp_path, capsys):
    rc = main(["evaluate", intel_80, "--max-scans", "80", "--no-figures", "--matcher", "all",
               "--out", str(tmp_path / "r")])
    assert rc == 0
    text = capsys.readouterr().out
    assert "recall@2m counts the pairs within 1 m and those 1-2 m apart" in text
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    for s in summary:
        # recall within 2 m is the pair-weighted mean of recall within 1 m and the 1-2 m band
        n1, n2 = s["pairs_seen_at_1m"], s["pairs_seen_at_2m"]
        assert n2 > n1 > 0
        mixed = (n1 * s["recall_at_1m"] + (n2 - n1) * s["recall_1m_to_2m"]) / n2
        assert mixed == pytest.approx(s["recall_at_2m"])
        assert f"{s['matcher']} {s['recall_1m_to_2m']:.3f}" in text


def test_shortlist_tries_k_places_per_scan(intel_80, tmp_path, capsys):
    rc = main(["evaluate", intel_80, "--max-scans", "60", "--json", "--no-figures",
               "--gate", "none", "--shortlist", "3", "--out", str(tmp_path / "s")])
    assert rc == 0
    s = _json_lines(capsys.readouterr().out)[0]
    assert s["places"] > 3 and s["shortlist"] == 3 and s["window"] is None
    assert s["matches_attempted"] == 60 * 3
    for extra, message in ((["--shortlist", "0"], "at least 1"),
                           (["--shortlist", "3", "--window", "2"], "replaces the odometry")):
        assert main(["evaluate", intel_80, "--max-scans", "20", "--out", str(tmp_path)]
                    + extra) == 1
        assert message in capsys.readouterr().err


def test_a_log_mostly_without_odometry_is_evaluated_on_the_scans_alone(tmp_path, capsys):
    """The default odometry gate needs odometry: without it (most scans), --gate none is used
    and said, instead of N alone accepting chance matches."""
    from mcsmatch.io import write_carmen
    from mcsmatch.io.trajectory import write_tum
    from mcsmatch.scan import Scan
    from mcsmatch.simulator import simulate_run

    run = simulate_run(seed=0, n_scans=40).scans
    p = tmp_path / "noodo.log"  # laser lines alone (RAWLASER1), the truth in a TUM file
    write_carmen(p, [Scan(ranges=s.ranges, angles=s.angles, timestamp=s.timestamp,
                          max_range=s.max_range) for s in run])
    write_tum(tmp_path / "truth.tum", [s.timestamp for s in run], [s.true_pose for s in run])
    assert main(["evaluate", str(p), "--truth", str(tmp_path / "truth.tum"), "--matcher", "mcs",
                 "--json", "--no-figures", "--out", str(tmp_path / "r")]) == 0
    cap = capsys.readouterr()
    assert "0 of 40 scans have odometry: --gate none" in cap.err
    out = json.loads(cap.out.splitlines()[-1])
    assert out["gate"] == "none"
    assert out["view_check"] == 0.0  # the odometry-free defaults follow: the views' veto on
    assert out["hypotheses"] == DEFAULT_HYPOTHESES == 1  # one hypothesis per pair (stop 23)
