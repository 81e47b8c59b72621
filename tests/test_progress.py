"""Progress on long steps (issue 12.17): the simulator and feature extraction report it."""

from __future__ import annotations

import io

from mcsmatch.cli._common import Progress
from mcsmatch.evaluation import extract_all
from mcsmatch.simulator import simulate_run


def test_simulation_and_extraction_report_progress_to_the_end():
    sim_calls: list[tuple[int, int]] = []
    run = simulate_run(seed=3, n_scans=40, progress=lambda d, t: sim_calls.append((d, t)))
    assert sim_calls == [(k, 40) for k in range(1, 41)]
    ext_calls: list[tuple[int, int]] = []
    feats = extract_all(run.scans, chunk_size=16, progress=lambda d, t: ext_calls.append((d, t)))
    assert len(feats) == 40
    assert ext_calls == [(16, 40), (32, 40), (40, 40)]


def test_progress_line_is_drawn_on_a_terminal_stream():
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    out = Tty()
    simulate_run(seed=3, n_scans=5, progress=Progress("simulating", stream=out))
    text = out.getvalue()
    assert "simulating: 5/5 (100%)" in text and text.endswith("\n")
    piped = io.StringIO()  # not a terminal: nothing is drawn
    simulate_run(seed=3, n_scans=5, progress=Progress("simulating", stream=piped))
    assert piped.getvalue() == ""
