"""The signature shortlist keeps the true place (issue 9 item 2), on the simulated corridor."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mcsmatch.evaluation import extract_all
from mcsmatch.recognition import Query, Recogniser, Shortlist, TopologicalMap, choose_places
from mcsmatch.simulator import simulate_run


@pytest.fixture(scope="module")
def corridor():
    scans = simulate_run(seed=1).scans
    feats = extract_all(scans)
    lap = len(scans) // 2
    tmap = TopologicalMap.from_run(scans, choose_places(scans[:lap], feats[:lap], spacing=4.0),
                                   features=feats)
    return scans, feats, lap, tmap


def _true_place(tmap, scan):
    best = None
    for p in tmap.places:
        rel = p.true_pose.inv() @ scan.true_pose
        if rel.distance <= 1.0 and abs(rel.theta) <= math.pi / 2:
            if best is None or rel.distance < best[0]:
                best = (rel.distance, p.id)
    return None if best is None else best[1]


@pytest.mark.slow
def test_the_shortlist_keeps_the_true_place(corridor):
    scans, feats, lap, tmap = corridor
    k = 5
    sl = Shortlist(tmap, k=k)
    assert len(sl.index) == len(tmap) > 2 * k
    kept = total = 0
    for i in range(lap, len(scans), 3):  # the second lap against the first lap's places
        truth = _true_place(tmap, scans[i])
        if truth is None:
            continue
        picked = sl.select(tmap, Query(feats[i], index=i, scan=scans[i]))
        assert len(picked) == k
        total += 1
        kept += truth in [p.id for p in picked]
    assert total > 30
    # measured: 59 of 60 second-lap queries keep their place among 5 of the 18 places
    # (k = 3: 56, k = 1: 46, k = 10: 60)
    assert kept / total >= 0.9, (kept, total)
    # excluded places are never returned; no scan: no shortlist (every place)
    some = sl.select(tmap, Query(feats[lap], scan=scans[lap]), exclude={tmap.ids[0]})
    assert tmap.ids[0] not in [p.id for p in some]
    assert len(sl.select(tmap, Query(feats[lap]))) == len(tmap)
    with pytest.raises(ValueError, match="shortlist length"):
        Shortlist(tmap, k=0)


@pytest.mark.slow
def test_a_recogniser_with_the_shortlist_matches_only_k_places(corridor):
    from mcsmatch.matching import get_matcher

    scans, feats, lap, tmap = corridor
    rec = Recogniser(tmap, get_matcher("mcs"), gate="none", min_score=1.0,
                     candidates=Shortlist(tmap, k=4))
    q = lap + 30
    got = rec.recognise(feats[q], scan=scans[q], index=q)
    assert len(got) == 4
    full = Recogniser(tmap, get_matcher("mcs"), gate="none", min_score=1.0)
    best_full = full.query(scans[q], features=feats[q])[0]
    best_short = rec.query(scans[q], features=feats[q])[0]
    assert best_full.accepted and best_short.place.id == best_full.place.id
    assert np.isclose(best_short.score, best_full.score)
