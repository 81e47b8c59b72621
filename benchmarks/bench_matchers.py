"""Matcher benchmarks: end-to-end match time over matcher x feature count x outlier ratio.

Run with ``make bench`` (or ``pytest benchmarks/bench_matchers.py --benchmark-enable
--benchmark-only``). Scenes are built outside the timed region; the quality of each answer
(matched features, true correspondences found, pose error, optimality) is recorded beside the time
in ``benchmark.extra_info``. Targets (issue 2 and 3) are checked by reading the report, never by a
timed test: triad median under 20 ms at 30 features; MCS under 5 / 50 / 250 ms at 30 / 60 / 100.
"""

from __future__ import annotations

import pytest
from _helpers import peak_mib  # benchmarks/, on sys.path as the folder of these files

from mcsmatch.matching import MATCHERS, get_matcher  # registers every built-in matcher
from mcsmatch.pose import pose_error
from mcsmatch.synthetic import random_scene

TRIAD_SIZES = [10, 20, 30, 50, 80]
MCS_SIZES = [10, 20, 30, 60, 100, 150]
OUTLIERS = [0.25, 0.5, 0.75]


def _cases():
    for name in sorted(MATCHERS):
        sizes = TRIAD_SIZES if name == "triad" else MCS_SIZES
        for n in sizes:
            for outliers in OUTLIERS:
                yield pytest.param(name, n, outliers, id=f"{name}-{n}x{n}-out{outliers}")


@pytest.mark.parametrize(("name", "n", "outliers"), list(_cases()))
def test_match_speed(benchmark, name, n, outliers):
    scene = random_scene(n, outlier_ratio=outliers, sigma=0.03, rng=n * 1000 + int(outliers * 100))
    matcher = get_matcher(name)
    rounds = 20 if n <= 30 else (5 if n <= 60 else 3)
    result = benchmark.pedantic(matcher.match, args=(scene.ref, scene.query), rounds=rounds,
                                iterations=1, warmup_rounds=1)
    truth = {tuple(c) for c in scene.correspondences}
    found = {tuple(c) for c in result.correspondences}
    info = benchmark.extra_info
    info.update(accepted=bool(result), n_matched=result.n_matched, optimal=result.optimal,
                true_found=len(found & truth), n_true=len(truth))
    if result.T_ref_query is not None:
        d, a = pose_error(result.T_ref_query, scene.T_ref_query)
        info.update(pose_error_m=round(d, 4), pose_error_rad=round(a, 5))
    for stage, seconds in result.timings.items():
        info[f"{stage}_ms"] = round(1000 * seconds, 3)


# --- issue 10: time and memory limits at scale (peak memory measured here, never in a test) ---
@pytest.mark.parametrize("name", ["mcs", "triad"])
@pytest.mark.parametrize("n", [200, 500, 1000])
def test_limits_at_scale(benchmark, name, n):
    """Dense clouds: wall time against the 1 s default limit, and the peak Python memory.

    ``tracemalloc`` (numpy allocations included) on one extra run outside the timed rounds; the
    association graph's budget is ``AssociationParams.memory_budget`` (512 MiB).
    """
    scene = random_scene(n, outlier_ratio=0.5, sigma=0.03, rng=n)
    matcher = get_matcher(name)
    result = benchmark.pedantic(matcher.match, args=(scene.ref, scene.query), rounds=3,
                                iterations=1, warmup_rounds=1)
    peak = peak_mib(lambda: matcher.match(scene.ref, scene.query))
    benchmark.extra_info.update(accepted=bool(result), n_matched=result.n_matched,
                                chance=result.chance, reduced=result.info.get("reduced", ""),
                                peak_mib=round(peak, 1))
    assert peak < 512
