"""`mcsmatch bench`'s harness (mcsmatch.evaluation.bench): what it times."""

from __future__ import annotations

import time

from mcsmatch.evaluation import bench_matchers
from mcsmatch.matching.triad import TriadMatcher


def test_one_time_costs_are_not_timed_in_the_first_cell(monkeypatch):
    """A matcher's one-time warm-up (imports: 0.3-0.6 s of scipy.optimize on a cold process)
    is paid before the clock: it made the first cell's p95 200 ms against 5 ms for the next."""
    cold = [True]

    def slow_first_warm_up(self) -> float:
        if cold[0]:
            cold[0] = False
            time.sleep(1.0)
            return 1.0
        return 0.0

    monkeypatch.setattr(TriadMatcher, "warm_up", slow_first_warm_up)
    (row,) = bench_matchers("triad", feature_counts=(8,), outlier_ratios=(0.0,), repeats=2)
    assert not cold[0]  # the warm-up ran
    assert row["p95_ms"] < 500.0, row  # 8 features match in about a millisecond
