"""The localiser's fast paths give the same answers as the code they replaced (issue 11: p95
time per query).

Each fast path of :mod:`mcsmatch.localisation` is compared with a copy of the code it replaced
(kept here), with the compiled raster cells (``mcsmatch/matching/_raster.c``) and with the
numpy fallback: the map fits, the ICP of one pose and the turns of :meth:`Localiser.settle` by
exact equality; the ICP of many poses (whose sums are now sequential, einsum and a matrix
product before) up to rounding, and compiled against numpy by exact equality; whole real
CSAIL queries judged on the longer path, old code against new, every field of the answer but
the time (the same decisions and reasons; fits and poses up to rounding).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import test_single_speed as _single_speed

import mcsmatch.localisation as loc_mod
import mcsmatch.matching.single as single_mod
from mcsmatch.geometry import Pose2D
from mcsmatch.localisation import (
    GlobalMap,
    LocaliseParams,
    Localiser,
    _apply_many,
    _raster_lookup,
    icp_refine,
    likelihood_fit,
)

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "datasets" / "carmen"
#: the fixture running a test with the numpy raster cells and with the compiled ones
#: (``_raster.c``), the one of the matcher's look-ups
kernel = _single_speed.kernel


# --- the replaced code (verbatim but for the names) ---------------------------------------------
def _fits_ref(gmap, poses, points, *, sigma=0.1):
    grid = gmap._raster()
    if points.shape[0] < 3 or grid is None or not len(poses):
        return np.full(len(poses), np.nan)
    xyt = np.array([T.as_xytheta() for T in poses])
    d, _ = _raster_lookup(grid, *_apply_many(xyt, points), nearest=False)
    return likelihood_fit(d, sigma).mean(axis=1)


def _refine_ref(gmap, T_world_query, points, *, iterations=8, sigma=0.1):
    grid = gmap._raster()
    if points.shape[0] < 3 or grid is None:
        return T_world_query, float("nan")
    return icp_refine(lambda q: _raster_lookup(grid, q[:, 0], q[:, 1]),
                      gmap.world.oriented.scan_points, points, T_world_query,
                      iterations=iterations, sigma=sigma)


def _refine_many_ref(gmap, poses, points, *, iterations=8, sigma=0.1):
    grid = gmap._raster()
    if points.shape[0] < 3 or grid is None or not len(poses):
        return [(T, float("nan")) for T in poses]
    map_pts = gmap.world.oriented.scan_points
    out = list(poses)

    def fit_of(xyt):
        d, j = _raster_lookup(grid, *_apply_many(xyt, points))
        return likelihood_fit(d, sigma).mean(axis=1), d, j

    fit, d, j = fit_of(np.array([T.as_xytheta() for T in poses], dtype=np.float64))
    final = fit.copy()
    active = np.arange(len(poses))
    for k in range(iterations):
        gate = loc_mod._icp_gate(k, iterations, sigma)
        ok = (d < gate) & (j >= 0)
        w = ok.astype(np.float64)
        wsum = w.sum(axis=1)
        p = map_pts[np.where(ok, j, 0)]
        safe = np.maximum(wsum, 1.0)[:, None]
        pc = np.einsum("an,anc->ac", w, p) / safe
        qc = (w @ points) / safe
        dp = p - pc[:, None, :]
        dq = points[None, :, :] - qc[:, None, :]
        dot = np.sum(w * (dq[..., 0] * dp[..., 0] + dq[..., 1] * dp[..., 1]), axis=1)
        cross = np.sum(w * (dq[..., 0] * dp[..., 1] - dq[..., 1] * dp[..., 0]), axis=1)
        theta = np.arctan2(cross, dot)
        c, s = np.cos(theta), np.sin(theta)
        new = np.column_stack([pc[:, 0] - (c * qc[:, 0] - s * qc[:, 1]),
                               pc[:, 1] - (s * qc[:, 0] + c * qc[:, 1]), theta])
        go = (wsum >= 3) & (np.hypot(dot, cross) >= 1e-12)
        f_new, d_new, j_new = fit_of(new[go]) if go.any() else (np.zeros(0),) * 3
        better = np.zeros_like(go)
        better[go] = ~(f_new < fit[go] - 1e-9)
        for i in np.flatnonzero(better).tolist():
            out[active[i]] = Pose2D(*new[i])
        final[active[better]] = f_new[better[go]]
        keep = better[go]
        active, fit = active[better], f_new[keep]
        d, j = d_new[keep], j_new[keep]
        if not active.size:
            break
    return [(T, float(f)) for T, f in zip(out, final, strict=True)]


def _spun_ref(poses, thetas):
    return np.array([(W @ Pose2D(0.0, 0.0, float(t))).as_xytheta() for W in poses
                     for t in thetas], dtype=np.float64).reshape(-1, 3)


def _chain_fits_ref(loc, poses, path, *, segment=None, readings=None, turn=None):
    """:meth:`Localiser.chain_fits` as it was before stop 21 (a Pose2D per pose and piece)."""
    p = loc.params
    segment = p.far_segment if segment is None else segment
    readings = p.far_readings if readings is None else readings
    turn = max(p.settle_turn, 0.0) if turn is None else turn
    groups = loc_mod.path_pieces(path, segment)
    step = 0.025
    k = int(round(turn / step)) if turn > 0 else 0
    spins = [Pose2D(0.0, 0.0, i * step) for i in range(-k, k + 1)]
    W_prev = list(poses)
    A_prev = Pose2D(0.0, 0.0, 0.0)
    pieces = [[] for _ in poses]
    for g in groups:
        A = g[0][1]
        A_inv = A.inv()
        pts = np.concatenate([(A_inv @ T).apply(s.points()) for s, T in g])
        pts = pts[::max(1, math.ceil(pts.shape[0] / readings))]
        if pts.shape[0] < 3 or not len(poses):
            continue
        link = A_prev.inv() @ A
        preds = [W @ link for W in W_prev]
        if len(spins) > 1:
            f = loc.gmap.fits_xyt(loc_mod._spun(preds, np.arange(-k, k + 1) * step), pts)
            f = np.nan_to_num(f, nan=-1.0).reshape(len(preds), len(spins))
            preds = [W @ spins[int(np.argmax(row))] for W, row in zip(preds, f, strict=True)]
        settled = loc.gmap.refine_many(preds, pts)
        if any(math.isnan(fit) for _, fit in settled):
            continue
        for c, (W, fit) in enumerate(settled):
            pieces[c].append((int(pts.shape[0]), float(fit), W))
        W_prev = [W for W, _ in settled]
        A_prev = A
    out = []
    for pc in pieces:
        if not pc:
            out.append((float("nan"), pc))
            continue
        n = np.array([m for m, *_ in pc], dtype=np.float64)
        out.append((float(np.dot(n, [f for _, f, _ in pc]) / n.sum()), pc))
    return out


def _use_replaced_code(monkeypatch) -> None:
    """Route the localiser through the replaced code."""
    monkeypatch.setattr(GlobalMap, "fits_xyt", lambda self, xyt, points, sigma=0.1: _fits_ref(
        self, [_Raw(r) for r in xyt], points, sigma=sigma))
    monkeypatch.setattr(GlobalMap, "refine_many", _refine_many_ref)
    monkeypatch.setattr(GlobalMap, "refine", _refine_ref)
    monkeypatch.setattr(loc_mod, "_spun", _spun_ref)


class _Raw:
    """A pose row as the replaced ``fits`` read it (``as_xytheta`` of a Pose2D built by ``@``)."""

    def __init__(self, row):
        self.row = tuple(float(v) for v in row)

    def as_xytheta(self):
        return self.row


# --- fixtures ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sim():
    from mcsmatch.simulator import simulate_run

    run = simulate_run(seed=3, n_scans=120)
    return run, GlobalMap.from_scans(run.scans, every=8)


def _poses(gmap, truth, rng, n=300):
    """Poses near the truth (where ICP converges), anywhere on the map, outside the raster,
    and with angles at the wrap (+-pi)."""
    lo, hi = gmap.positions.min(axis=0) - 5, gmap.positions.max(axis=0) + 5
    near = np.column_stack([truth.x + rng.normal(0, 0.2, n), truth.y + rng.normal(0, 0.2, n),
                            truth.theta + rng.normal(0, 0.1, n)])
    anywhere = np.column_stack([rng.uniform(lo[0] - 20, hi[0] + 20, n),
                                rng.uniform(lo[1] - 20, hi[1] + 20, n),
                                rng.uniform(-math.pi, math.pi, n)])
    edge = anywhere.copy()
    edge[:, 2] = np.where(rng.random(n) < 0.5, math.pi, -math.pi) - rng.normal(0, 1e-12, n)
    return [Pose2D(*r) for r in np.concatenate([near, anywhere, edge])]


# --- tests -------------------------------------------------------------------------------------
def test_padded_likelihood_raster_equals_the_term_after_the_lookup(sim):
    """The raster of likelihood terms, gathered, is the term of the gathered distance."""
    run, gmap = sim
    grid = gmap._raster()
    rng = np.random.default_rng(0)
    poses = _poses(gmap, run.scans[5].true_pose, rng)
    pts = run.scans[5].points()
    xyt = np.array([T.as_xytheta() for T in poses])
    d, j = _raster_lookup(grid, *_apply_many(xyt, pts))
    dist, near, like = loc_mod._padded(grid, 0.1)
    cells = grid.cells_of(xyt, pts)
    assert np.array_equal(dist.take(cells), d) and dist.take(cells).dtype == d.dtype
    assert np.array_equal(near.take(cells), j)
    term = likelihood_fit(d, 0.1)
    assert np.array_equal(like.take(cells), term) and like.take(cells).dtype == term.dtype
    assert (j < 0).any() and (j >= 0).any() and (term > 0).any()  # both kinds of cells seen


def test_fits_and_icp_equal_the_replaced_code(sim, kernel):
    run, gmap = sim
    rng = np.random.default_rng(1)
    for i in (5, 37, 90):
        pts = run.scans[i].points()
        poses = _poses(gmap, run.scans[i].true_pose, rng, n=40)
        assert np.array_equal(gmap.fits(poses, pts), _fits_ref(gmap, poses, pts))
        # refine_many's sums are now sequential (einsum and a matrix product before): the
        # same poses and fits up to rounding, the same poses improved
        new, old = gmap.refine_many(poses, pts), _refine_many_ref(gmap, poses, pts)
        for (T, f), (T0, f0) in zip(new, old, strict=True):
            assert np.allclose(T.as_xytheta(), T0.as_xytheta(), rtol=0, atol=1e-12)
            assert abs(f - f0) <= 1e-6  # a float32 mean: one reading's cell at most
        # a pose ICP cannot improve comes back as the object given
        assert [a is b for (a, _), (b, _) in zip(new, old, strict=True)] == [
            T is T0 for (T, _), T0 in zip(old, poses, strict=True)]
        assert sum(T is not T0 for (T, _), T0 in zip(new, poses, strict=True)) > 0
        for T in poses[:10] + poses[-5:]:
            a, b = gmap.refine(T, pts), _refine_ref(gmap, T, pts)
            assert a[0].as_xytheta() == b[0].as_xytheta() and (
                a[1] == b[1] or (math.isnan(a[1]) and math.isnan(b[1])))
    # degenerate input: the same NaN answers
    two = np.zeros((2, 2))
    assert np.isnan(gmap.fits(poses[:3], two)).all() and gmap.fits([], pts).shape == (0,)
    assert gmap.fits_xyt(np.zeros((0, 3)), pts).shape == (0,)
    assert all(math.isnan(f) for _, f in gmap.refine_many(poses[:2], two))


def test_icp_rounds_compiled_equal_numpy(sim, monkeypatch):
    """The ICP sums and whole ICP runs of many poses: compiled and numpy give the same bits."""
    if single_mod._native is None:
        pytest.skip("mcsmatch.matching._raster is not built (no C compiler at install)")
    run, gmap = sim
    grid = gmap._raster()
    dist, near, _ = loc_mod._padded(grid, 0.1)
    mx, my = gmap._map_columns()
    rng = np.random.default_rng(4)
    native = single_mod._native
    for i in (5, 37, 90):
        pts = run.scans[i].points()
        poses = _poses(gmap, run.scans[i].true_pose, rng, n=40)
        xyt = np.array([T.as_xytheta() for T in poses])
        for gate in (0.3, 0.3000000119, 0.05):  # 0.3000000119: float32 rounds it to 0.3
            fast = grid.icp_sums(dist, near, mx, my, np.float32(gate), xyt, pts)
            monkeypatch.setattr(single_mod, "_native", None)
            slow = grid.icp_sums(dist, near, mx, my, np.float32(gate), xyt, pts)
            monkeypatch.setattr(single_mod, "_native", native)
            assert np.array_equal(fast, slow)
            assert (fast[:, 0] == 0).any() and (fast[:, 0] >= 3).any()
        fast = gmap.refine_many(poses, pts)
        monkeypatch.setattr(single_mod, "_native", None)
        slow = gmap.refine_many(poses, pts)
        monkeypatch.setattr(single_mod, "_native", native)
        assert [(T.as_xytheta(), f) for T, f in fast] == [(T.as_xytheta(), f) for T, f in slow]
    # the sums are those of the closed form: a hand check on one pose near the truth
    pts = run.scans[37].points()
    xyt = np.array([run.scans[37].true_pose.as_xytheta()])
    wsum, pcx, pcy, qcx, qcy, dot, cross = grid.icp_sums(dist, near, mx, my, np.float32(0.3),
                                                         xyt, pts)[0]
    d, j = _raster_lookup(grid, *_apply_many(xyt, pts))
    ok = (d[0] < np.float32(0.3)) & (j[0] >= 0)
    p, q = gmap.world.oriented.scan_points[j[0][ok]], pts[ok]
    assert wsum == ok.sum() and np.allclose([pcx, pcy], p.mean(axis=0), atol=1e-9)
    assert np.allclose([qcx, qcy], q.mean(axis=0), atol=1e-9)
    dp, dq = p - p.mean(axis=0), q - q.mean(axis=0)
    assert np.isclose(dot, np.sum(dq * dp), rtol=1e-9)
    assert np.isclose(cross, np.sum(dq[:, 0] * dp[:, 1] - dq[:, 1] * dp[:, 0]), rtol=1e-9)
    for kernel_ in (native, None):  # degenerate sizes: zeros, no error
        monkeypatch.setattr(single_mod, "_native", kernel_)
        assert grid.icp_sums(dist, near, mx, my, np.float32(0.3), xyt[:0], pts).shape == (0, 7)
        assert not grid.icp_sums(dist, near, mx, my, np.float32(0.3), xyt,
                                 np.zeros((0, 2))).any()


def test_a_stale_extension_without_icp_sums_falls_back_to_numpy(sim, monkeypatch):
    """An extension built before ``icp_sums`` existed still localises (numpy, the same bits)."""
    run, gmap = sim
    pts = run.scans[37].points()
    poses = _poses(gmap, run.scans[37].true_pose, np.random.default_rng(5), n=10)
    want = [(T.as_xytheta(), f) for T, f in gmap.refine_many(poses, pts)]

    native = single_mod._native
    if native is None:
        pytest.skip("mcsmatch.matching._raster is not built (no C compiler at install)")

    class Stale:  # the module's other kernels, without icp_sums
        def __getattr__(self, name):
            if name == "icp_sums":
                raise AttributeError(name)
            return getattr(native, name)

    monkeypatch.setattr(single_mod, "_native", Stale())
    assert [(T.as_xytheta(), f) for T, f in gmap.refine_many(poses, pts)] == want


def test_turns_as_arrays_equal_the_composed_poses():
    rng = np.random.default_rng(2)
    poses = [Pose2D(*r) for r in np.column_stack([rng.normal(0, 30, 200),
                                                  rng.normal(0, 30, 200),
                                                  rng.uniform(-math.pi, math.pi, 200)])]
    poses += [Pose2D(0.0, -0.0, math.pi - 1e-13), Pose2D(1.0, 2.0, -math.pi),
              Pose2D(-0.0, 0.0, 3.0)]
    k, step = 12, 0.025
    thetas = np.arange(-k, k + 1) * step
    assert np.array_equal(loc_mod._spun(poses, thetas), _spun_ref(poses, thetas))
    assert loc_mod._spun([], thetas).shape == (0, 3)


def test_settle_and_chain_fits_equal_the_replaced_code(sim, kernel, monkeypatch):
    run, gmap = sim
    loc = Localiser(gmap, "single")
    from mcsmatch.localisation import recent_path

    i = 100
    path = recent_path(run.scans, i, 40.0, max_scans=60)
    rng = np.random.default_rng(3)
    poses = _poses(gmap, run.scans[i].true_pose, rng, n=4)[:3] + [run.scans[i].true_pose]
    pts = run.scans[i].points()
    new_settle = [loc.settle(T, pts) for T in poses]
    new_chain = loc.chain_fits(poses, path, segment=1.0)
    _use_replaced_code(monkeypatch)
    old_settle = [loc.settle(T, pts) for T in poses]
    old_chain = loc.chain_fits(poses, path, segment=1.0)
    assert [(T.as_xytheta(), f) for T, f in new_settle] == [
        (T.as_xytheta(), f) for T, f in old_settle]

    # the pieces' ICP (refine_many) is equal up to rounding, the rest exactly
    for (f, pc), (f0, pc0) in zip(new_chain, old_chain, strict=True):
        assert abs(f - f0) <= 1e-6 and [n for n, *_ in pc] == [n for n, *_ in pc0]
        for (_, g, W), (_, g0, W0) in zip(pc, pc0, strict=True):
            assert abs(g - g0) <= 1e-6
            assert np.allclose(W.as_xytheta(), W0.as_xytheta(), rtol=0, atol=1e-9)
    assert len(new_chain[-1][1]) >= 3  # several pieces were fitted


def _same_chains(new, old) -> bool:
    return [(f, [(n, g, W.as_xytheta()) for n, g, W in pc]) for f, pc in new] == [
        (f, [(n, g, W.as_xytheta()) for n, g, W in pc]) for f, pc in old]


def test_chain_fits_without_pose_objects_equal_the_pose_by_pose_code(sim, kernel):
    """Stop 21: the piecewise fits composed on arrays (no Pose2D per pose and piece) give the
    same numbers as the code that composed Pose2D objects, bit for bit: the means, each piece's
    fit and settled pose; ``chain_means`` the means alone; poses turned 180° and near +-pi."""
    from mcsmatch.localisation import recent_path

    run, gmap = sim
    loc = Localiser(gmap, "single")
    i = 100
    path = recent_path(run.scans, i, 40.0, max_scans=60)
    rng = np.random.default_rng(5)
    T = run.scans[i].true_pose
    poses = _poses(gmap, T, rng, n=6)[:5] + [T, T @ Pose2D(0.0, 0.0, math.pi),
                                              Pose2D(T.x, T.y, math.pi - 1e-12)]
    for kw in ({"segment": 1.0}, {"segment": 3.0, "turn": 0.0}, {}):
        new = loc.chain_fits(poses, path, **kw)
        old = _chain_fits_ref(loc, poses, path, **kw)
        assert _same_chains(new, old), kw
        assert loc.chain_means(poses, path, **kw) == [f for f, _ in old]
    assert len(new[-1][1]) >= 2
    assert loc.chain_fits([], path) == [] and loc.chain_means(poses[:1], []) != [0.0]


@pytest.mark.slow
def test_real_csail_chain_fits_equal_the_pose_by_pose_code():
    """Real CSAIL queries on their 48 m paths (4 of each query's candidates): the same numbers
    as the Pose2D code, bit for bit."""
    from mcsmatch.cli.localise import load_scans
    from mcsmatch.localisation import query_tasks

    path = DATA / "csail-corrected.log.gz"
    if not path.exists():
        pytest.skip(f"{path} is not there")
    scans = load_scans(str(path))
    gmap = GlobalMap.from_scans(scans, every=10)
    loc = Localiser(gmap, "single")
    tasks = [t for t in query_tasks(scans, gmap, LocaliseParams())
             if t[0].index in {185, 243, 274, 336}]
    for q, h, f in tasks:
        cands, _ = loc.candidates(loc.features(q), history=[(loc.features(x), T) for x, T in h])
        poses = [c.T_world_query for c in cands[:4]]
        assert _same_chains(loc.chain_fits(poses, f), _chain_fits_ref(loc, poses, f)), q.index


@pytest.mark.slow
def test_real_csail_queries_on_the_longer_path_are_unchanged(monkeypatch):
    """Real CSAIL queries (judged on the 48 m path), new code against the replaced code:
    every field of every answer but the times."""
    from mcsmatch.cli._common import load_scans
    from mcsmatch.localisation import query_tasks

    path = DATA / "csail-corrected.log.gz"
    if not path.exists():
        pytest.skip(f"{path} is not there")
    scans = load_scans(str(path))
    gmap = GlobalMap.from_scans(scans, every=10)
    params = LocaliseParams()
    # queries 376, 377 and 259 (the far path's tests) and a few spread over the run
    want = {376, 377, 259, 42, 151, 603, 1001}
    tasks = [t for t in query_tasks(scans, gmap, params) if t[0].index in want]

    def run_all():
        loc = Localiser(gmap, "single", params)
        out = []
        for q, h, f in tasks:
            r = loc.localise_along(q, h, f)
            out.append(tuple(None if isinstance(v, float) and math.isnan(v) else v for v in (
                r.accepted, r.T_world_query.as_xytheta(), r.place, r.n_matched, r.score,
                r.reason, r.fit, r.rival_fit, r.far_fit, r.far_rival_fit,
                r.single_correspondence)))
        return out

    new = run_all()
    _use_replaced_code(monkeypatch)
    old = run_all()
    # the same decisions, places, counts and reasons; fits and poses up to rounding (the ICP
    # of many poses now sums sequentially)
    for a, b in zip(new, old, strict=True):
        assert (a[0], a[2], a[3], a[5], a[10]) == (b[0], b[2], b[3], b[5], b[10])
        assert np.allclose(a[1], b[1], rtol=0, atol=1e-9)
        for u, v in zip(a[4:10], b[4:10]):
            if not isinstance(u, str):
                assert (u is None and v is None) or abs(u - v) <= 1e-6
    assert len(new) >= 5 and sum(r[8] is not None for r in new) >= 3  # far-path answers
