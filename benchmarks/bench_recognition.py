"""Benchmarks of a full recognition query (issue 9: "a full query").

Run with ``pytest benchmarks/bench_recognition.py --benchmark-enable --benchmark-only``. A map of
the simulated corridor's first lap (places every 4 m, single scans or submaps) is queried with a
scan of the second lap: every place matched (MCS), every matched pose scored against the place's
rays, the places ranked (:meth:`mcsmatch.recognition.Recogniser.query`). The map and the query are
built outside the timed region; ``extra_info`` records the places and the best candidate.
"""

from __future__ import annotations

import pytest

from mcsmatch.evaluation import extract_all
from mcsmatch.matching import get_matcher
from mcsmatch.recognition import DEFAULT_MIN_SCORE, Recogniser, TopologicalMap, choose_places
from mcsmatch.simulator import simulate_run


@pytest.fixture(scope="module")
def corridor():
    scans = simulate_run(seed=0).scans
    feats = extract_all(scans)
    lap = len(scans) // 2
    idx = choose_places(scans[:lap], feats[:lap], spacing=4.0)
    return scans, feats, lap, idx


@pytest.mark.parametrize("submap", [False, True], ids=["single", "submap"])
def test_full_query_against_the_corridor_map(benchmark, corridor, submap):
    scans, feats, lap, idx = corridor
    tmap = TopologicalMap.from_run(scans, idx, features=feats, submap=submap)
    rec = Recogniser(tmap, get_matcher("mcs"), gate="none", min_score=DEFAULT_MIN_SCORE)
    q = lap + 40
    rec.query(scans[q], features=feats[q])  # build the cached range images first
    ranked = benchmark(rec.query, scans[q], features=feats[q])
    best = ranked[0]
    benchmark.extra_info.update(places=len(tmap), best=best.place.id, score=best.score,
                                n_matched=best.n_matched, accepted=best.accepted)
    assert best.accepted
