"""One global-localisation query and its parts (issue 11: p95 under 50 ms per query).

Run::

    .venv/bin/pytest benchmarks/bench_localise.py --benchmark-enable --benchmark-only \\
        --benchmark-columns=min,median,max,rounds --benchmark-group-by=group

The map is built as ``mcsmatch localise LOG`` builds it (every 10th scan of a corrected CARMEN
log at its corrected pose, :meth:`~mcsmatch.localisation.GlobalMap.from_scans`); the queries
are every ``QUERY_STEP``-th query with its recent paths
(:func:`~mcsmatch.localisation.query_paths`, ``history`` and ``far_history``); each round
times all of them once (divide by ``extra_info["queries"]`` for per query). Timed, per log:

* ``localise``: :meth:`Localiser.localise` with the query's recent and longer paths (the
  earlier scans' candidates cached first, as the evaluation does), now and with stop 20's
  piecewise fits (``stop20``: a Pose2D per pose and piece, the pieces' readings made at every
  call; the same answers);
* ``hypotheses``: the ``single`` matcher's hypotheses against the whole map
  (:meth:`SingleMatcher.hypotheses`), with the compiled raster look-ups and without
  (``_raster.c`` switched off: the numpy fallback, same answers);
* ``count_verified`` / ``sensor_score``: the hypotheses' two raster look-ups on 200 poses, the
  code before this stop (``Grid.lookup`` with bounds masks, from ``tests/test_single_speed.py``),
  the numpy fallback and the compiled loop, in one run so that their ratio is meaningful on a
  loaded machine;
* ``score_pose``: the range-image sensor model of the localiser's answer
  (:meth:`Localiser.score_pose`: the views chosen, then scored), compiled and numpy.
* ``refine_many`` / ``map_fits`` / ``chain_fits``: the localiser's ICP of the 8 pooled
  candidates of each query with its path's readings (:meth:`GlobalMap.refine_many`), the map
  fits of 200 poses (:meth:`GlobalMap.fits`) and the piecewise fit of 4 poses over the longer
  path (:meth:`Localiser.chain_fits`): the code before stop 18 (``before``, from
  ``tests/test_localisation_speed.py``), the numpy fallback and the compiled loops, and (for
  ``chain_fits``) stop 20's Pose2D-per-pose code on the compiled loops (``stop20``).

Time is never asserted; ``extra_info`` holds the map's size and the number of queries.
"""

from __future__ import annotations

import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

import mcsmatch.matching.single as single_mod
import mcsmatch.scoring as scoring_mod
from mcsmatch.localisation import GlobalMap, LocaliseParams, Localiser, query_tasks
from mcsmatch.matching.base import AcceptanceParams
from mcsmatch.scoring import RangeImage

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_localisation_speed import (  # noqa: E402
    _chain_fits_ref,
    _fits_ref,
    _refine_many_ref,
    _use_replaced_code,
)
from test_single_speed import _count_verified_lookup, _sensor_score_lookup  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "datasets" / "carmen"
LOGS = ["csail", "aces", "intel"]
#: every 25th query of the log: 15-33 queries spread over the run
QUERY_STEP = 25


@lru_cache(maxsize=1)
def _setup(log: str):
    from mcsmatch.cli.localise import load_scans

    path = DATA / f"{log}-corrected.log.gz"
    if not path.exists():
        pytest.skip(f"{path} is not there")
    scans = load_scans(str(path))
    gmap = GlobalMap.from_scans(scans, every=10)
    params = LocaliseParams()
    tasks = query_tasks(scans, gmap, params)[::QUERY_STEP]
    loc = Localiser(gmap, "single", params)
    for q, history, f in tasks:  # features and the earlier scans' candidates, as evaluated
        loc.localise_along(q, history, f)
    return gmap, loc, tasks


def _kernels(monkeypatch, variant: str) -> None:
    if variant == "numpy":
        monkeypatch.setattr(single_mod, "_native", None)
        monkeypatch.setattr(scoring_mod, "_native", None)
    elif single_mod._native is None or scoring_mod._native is None:
        pytest.skip("the compiled kernels are not built")


def _stop20_chains(monkeypatch) -> None:
    """The piecewise fits as before stop 21: a Pose2D per pose and piece, the pieces' readings
    made again at every call (``_chain_fits_ref``, the same numbers)."""
    monkeypatch.setattr(Localiser, "chain_means", lambda self, poses, path, **kw: [
        f for f, _ in _chain_fits_ref(self, poses, path, **kw)])


@pytest.mark.parametrize("variant", ["now", "stop20"])
@pytest.mark.parametrize("log", LOGS)
def test_localise(benchmark, log, variant, monkeypatch):
    gmap, loc, tasks = _setup(log)
    benchmark.group = f"{log}: localise, {len(tasks)} queries"
    benchmark.extra_info.update(log=log, queries=len(tasks), places=len(gmap), variant=variant)
    if variant == "stop20":
        _stop20_chains(monkeypatch)

    def run():
        loc._piece_cache.clear()  # each round pays for its pieces, as a new query does
        return [loc.localise(q, h, f) for q, h, f in tasks]

    benchmark.pedantic(run, rounds=3, iterations=1, warmup_rounds=1)


@pytest.mark.parametrize("variant", ["compiled", "numpy"])
@pytest.mark.parametrize("log", LOGS)
def test_hypotheses(benchmark, log, variant, monkeypatch):
    gmap, loc, tasks = _setup(log)
    _kernels(monkeypatch, variant)
    feats = [loc.features(q) for q, *_ in tasks]
    benchmark.group = f"{log}: single hypotheses, {len(tasks)} queries"
    benchmark.extra_info.update(log=log, queries=len(tasks), variant=variant)
    benchmark.pedantic(lambda: [loc.matcher.hypotheses(gmap.world, f) for f in feats],
                       rounds=3, iterations=1, warmup_rounds=1)


def _lookup_case(log: str):
    gmap, loc, tasks = _setup(log)
    ri = single_mod._index(gmap.world, loc.matcher.params)
    rng = np.random.default_rng(0)
    lo, hi = gmap.positions.min(axis=0), gmap.positions.max(axis=0)
    poses = np.column_stack([rng.uniform(lo[0], hi[0], 200), rng.uniform(lo[1], hi[1], 200),
                             rng.uniform(-np.pi, np.pi, 200)])
    feats = loc.features(tasks[0][0])
    return ri, feats, poses


@pytest.mark.parametrize("variant", ["before", "numpy", "compiled"])
@pytest.mark.parametrize("log", LOGS)
def test_count_verified(benchmark, log, variant, monkeypatch):
    ri, feats, poses = _lookup_case(log)
    acc = AcceptanceParams()
    benchmark.group = f"{log}: count_verified, 200 poses"
    benchmark.extra_info.update(log=log, variant=variant)
    if variant == "before":
        benchmark(_count_verified_lookup, ri, feats, poses, acc)
        return
    _kernels(monkeypatch, variant)
    benchmark(single_mod._count_verified, ri, feats, poses, acc)


@pytest.mark.parametrize("variant", ["before", "numpy", "compiled"])
@pytest.mark.parametrize("log", LOGS)
def test_sensor_score(benchmark, log, variant, monkeypatch):
    ri, feats, poses = _lookup_case(log)
    pts = single_mod._score_points(feats, 60)
    benchmark.group = f"{log}: likelihood-field score, 200 poses"
    benchmark.extra_info.update(log=log, variant=variant)
    if variant == "before":
        benchmark(_sensor_score_lookup, ri, pts, poses, 0.1)
        return
    _kernels(monkeypatch, variant)
    benchmark(single_mod._sensor_score, ri, pts, poses, 0.1)


@pytest.mark.parametrize("variant", ["compiled", "numpy"])
@pytest.mark.parametrize("log", LOGS)
def test_score_pose(benchmark, log, variant, monkeypatch):
    gmap, loc, tasks = _setup(log)
    _kernels(monkeypatch, variant)
    cases = []
    for q, h, f in tasks:
        r = loc.localise(q, h, f)
        if r.T_world_query is not None:
            cases.append((r.T_world_query, RangeImage(q)))
    benchmark.group = f"{log}: sensor model of the answer, {len(cases)} queries"
    benchmark.extra_info.update(log=log, queries=len(cases), variant=variant)
    benchmark.pedantic(lambda: [loc.score_pose(T, img) for T, img in cases], rounds=3,
                       iterations=1, warmup_rounds=2)


def _icp_cases(log: str):
    """Per query: its 8 best pooled candidate poses and the readings of it and its path, as
    :meth:`Localiser.candidates` refines them."""
    gmap, loc, tasks = _setup(log)
    cases = []
    for q, h, _ in tasks:
        cands, _ = loc.candidates(loc.features(q), history=[(loc.features(s), T) for s, T in h])
        pts = [loc.features(q).oriented.scan_points]
        extra = [T.apply(loc.features(s).oriented.scan_points) for s, T in h]
        if extra:
            e = np.concatenate(extra)
            pts.append(e[::max(1, -(-e.shape[0] // loc.params.path_readings))])
        cases.append(([c.T_world_query for c in cands[:8]], np.concatenate(pts)))
    return gmap, loc, tasks, cases


@pytest.mark.parametrize("variant", ["before", "numpy", "compiled"])
@pytest.mark.parametrize("log", LOGS)
def test_refine_many(benchmark, log, variant, monkeypatch):
    gmap, _, _, cases = _icp_cases(log)
    benchmark.group = f"{log}: ICP of 8 candidates with the path, {len(cases)} queries"
    benchmark.extra_info.update(log=log, queries=len(cases), variant=variant)
    if variant == "before":
        run = [lambda p=p, q=q: _refine_many_ref(gmap, p, q) for p, q in cases]
    else:
        _kernels(monkeypatch, variant)
        run = [lambda p=p, q=q: gmap.refine_many(p, q) for p, q in cases]
    benchmark.pedantic(lambda: [r() for r in run], rounds=3, iterations=1, warmup_rounds=1)


@pytest.mark.parametrize("variant", ["before", "numpy", "compiled"])
@pytest.mark.parametrize("log", LOGS)
def test_map_fits(benchmark, log, variant, monkeypatch):
    gmap, loc, tasks = _setup(log)
    from mcsmatch.geometry import Pose2D

    _, feats, poses = _lookup_case(log)
    objs = [Pose2D(*r) for r in poses]
    pts = feats.oriented.scan_points
    benchmark.group = f"{log}: map fits, 200 poses"
    benchmark.extra_info.update(log=log, variant=variant)
    if variant == "before":
        benchmark(_fits_ref, gmap, objs, pts)
        return
    _kernels(monkeypatch, variant)
    benchmark(gmap.fits, objs, pts)


@pytest.mark.parametrize("variant", ["before", "numpy", "compiled", "stop20"])
@pytest.mark.parametrize("log", LOGS)
def test_chain_fits(benchmark, log, variant, monkeypatch):
    gmap, loc, tasks, cases = _icp_cases(log)
    far = [(p[:4], f) for (p, _), (_, h, f) in zip(cases, tasks, strict=True)
           if len(f) > len(h) and p]
    benchmark.group = f"{log}: piecewise fit of 4 poses on the longer path, {len(far)} queries"
    benchmark.extra_info.update(log=log, queries=len(far), variant=variant)
    if variant == "before":
        _use_replaced_code(monkeypatch)
    elif variant == "stop20":  # compiled kernels, a Pose2D per pose and piece
        _kernels(monkeypatch, "compiled")
        benchmark.pedantic(lambda: [_chain_fits_ref(loc, p, f) for p, f in far], rounds=3,
                           iterations=1, warmup_rounds=1)
        return
    else:
        _kernels(monkeypatch, variant)

    def run():
        loc._piece_cache.clear()  # each round pays for its pieces
        return [loc.chain_fits(p, f) for p, f in far]

    benchmark.pedantic(run, rounds=3, iterations=1, warmup_rounds=1)
