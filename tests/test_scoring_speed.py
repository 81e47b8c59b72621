"""The sensor model's fast classification gives the codes of the straightforward one.

The reference is :meth:`RangeImage.classify` as it was before the per-beam windows were
precomputed (issue 11, p95 per localisation query): clipped window columns gathered per point,
``all`` over the window for a conflict, the codes assigned by precedence. Equality is exact.
"""

from __future__ import annotations

import numpy as np
import pytest

import mcsmatch.scoring as scoring_mod
from mcsmatch.cli._common import load_scans
from mcsmatch.scan import Scan
from mcsmatch.scoring import RangeImage, SensorModelParams, _counts, _transform, score_alignments
from mcsmatch.simulator import simulate_run


def _classify_reference(img: RangeImage, pts, params):
    x, y = pts[..., 0], pts[..., 1]
    rho = np.hypot(x, y)
    idx = img.beam_of(np.arctan2(y, x))
    code = np.full(rho.shape, 3, dtype=np.int8)
    ok = (idx >= 0) & (rho >= params.min_range) & (rho < img.max_range)
    if not np.any(ok):
        return code
    r, j = rho[ok], idx[ok]
    w = params.window
    cols = np.clip(j[:, None] + np.arange(-w, w + 1)[None, :], 0, img.n_beams - 1)
    tol = params.k * (params.sigma_0 + params.sigma_rel * r)
    surf, free = img.surface[cols], img.free_range[cols]
    with np.errstate(invalid="ignore"):
        hit = np.any(np.abs(surf - r[:, None]) <= tol[:, None], axis=1)
        conflict = np.all(free - tol[:, None] > r[:, None], axis=1)
        occluded = img.free_range[j] + tol < r
    sub = np.full(r.shape, 3, dtype=np.int8)
    sub[occluded] = 2
    sub[conflict & ~hit] = 1
    sub[hit] = 0
    code[ok] = sub
    return code


def _counts_reference(codes):
    return np.stack([(codes == c).sum(axis=-1) for c in range(4)], axis=-1)


def _scans():
    run = simulate_run(seed=2, n_scans=40)
    out = [run.scans[k] for k in (0, 13, 27)]
    rng = np.random.default_rng(4)
    # unknown beams and no returns, a narrow field of view, non-uniform angles
    r = run.scans[5].ranges.copy()
    r[rng.integers(0, r.size, 40)] = np.nan
    r[rng.integers(0, r.size, 30)] = run.scans[5].max_range + 1.0
    out.append(Scan(r, run.scans[5].angles, max_range=run.scans[5].max_range))
    ang = np.sort(rng.uniform(-1.2, 1.4, 90))
    out.append(Scan(rng.uniform(0.5, 6.0, 90), ang, max_range=8.0))
    out.append(Scan.from_fov([2.0] * 5, fov=0.1))
    return out


@pytest.fixture(params=["numpy", "compiled"])
def kernel(request, monkeypatch):
    """Run a test with the numpy classification and with the compiled one (``_sensor.c``)."""
    if request.param == "numpy":
        monkeypatch.setattr(scoring_mod, "_native", None)
    elif scoring_mod._native is None:
        pytest.skip("mcsmatch._sensor is not built (no C compiler at install)")
    return request.param


@pytest.mark.parametrize("params", [SensorModelParams(), SensorModelParams(window=0),
                                    SensorModelParams(window=3, k=1.0, min_range=0.5)])
def test_classify_equals_the_reference(params, kernel):
    rng = np.random.default_rng(7)
    for scan in _scans():
        img = RangeImage(scan)
        # readings of the scan itself, jittered, and points everywhere around the sensor
        near = img.points[None] + rng.normal(0.0, 0.05, (4,) + img.points.shape)
        around = rng.uniform(-9.0, 9.0, (3, 500, 2))
        for pts in (img.points, near, around, np.zeros((0, 2))):
            fast, ref = img.classify(pts, params), _classify_reference(img, pts, params)
            assert fast.dtype == ref.dtype and np.array_equal(fast, ref)
        codes = img.classify(around, params)
        assert np.array_equal(_counts(codes), _counts_reference(codes))
        assert set(np.unique(codes).tolist()) <= {0, 1, 2, 3}


@pytest.mark.slow
def test_scores_on_a_real_log_equal_the_reference_counts(kernel):
    """CSAIL scans against their neighbours: each score's counts from the reference codes."""
    scans = load_scans("../shared/datasets/carmen/csail-corrected.log.gz")[:60:3]
    p = SensorModelParams()
    rng = np.random.default_rng(0)
    for a, b in zip(scans, scans[1:]):
        R, Q = RangeImage(a), RangeImage(b)
        T = a.true_pose.inv() @ b.true_pose
        poses = np.array([T.as_xytheta()]) + rng.normal(0, [0.2, 0.2, 0.05], (8, 3))
        got = score_alignments(R, Q, poses, p)
        for xyt, s in zip(poses, got, strict=True):
            q = _transform(Q.points, xyt[None, :])[0]
            cq = _counts_reference(_classify_reference(R, q, p))
            assert (s.hits_query, s.conflicts_query) == (cq[0], cq[1])


def test_compiled_classify_rejects_inconsistent_arrays():
    if scoring_mod._native is None:
        pytest.skip("mcsmatch._sensor is not built (no C compiler at install)")
    img = RangeImage(Scan.from_fov([2.0] * 9, fov=1.0))
    surf, free_min = img.windows(1)
    rho, idx = np.ones(4), np.zeros(4, dtype=np.int64)
    with pytest.raises(ValueError):
        scoring_mod._native.classify(rho, idx, surf, free_min[:-1], img.free_range, 1, 0.1,
                                     10.0, 2.0, 0.05, 0.01, np.empty(4, np.int8))
    with pytest.raises(TypeError):
        scoring_mod._native.classify(rho, idx, surf, free_min, img.free_range, 1, 0.1, 10.0,
                                     2.0, 0.05, 0.01, np.empty(4, np.int64))
