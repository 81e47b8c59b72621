"""Maximum-clique benchmarks: ours against cliquematch (C++) and igraph (C) on the same graphs.

Run (one run, so that the ratios compare like with like on this shared machine)::

    .venv/bin/pytest benchmarks/bench_clique.py --benchmark-enable --benchmark-only \\
        --benchmark-json=results/bench_clique.json
    .venv/bin/python benchmarks/bench_clique.py results/bench_clique.json   # the ratio tables

Graphs, built outside the timed region:

* ``distance``: issue 10's external graphs: two point sets (:func:`mcsmatch.synthetic.
  random_scene`, 20 m square, sigma 0.03 m, the given fraction outliers), every pair ``(i, j)``
  a vertex, ``(i, j) ~ (k, l)`` iff ``i != k``, ``j != l`` and the distances ``|p_i p_k|`` and
  ``|q_j q_l|`` differ by less than eps = 0.1 m; given to ``max_clique`` as a bare CSR object
  (validated on each call, as any foreign CSR is);
* ``association``: the project's own :func:`mcsmatch.association.build_association_graph` of
  the same kind of scene.

Peers: ``cliquematch`` (``Graph.from_edgelist`` + ``get_max_clique``, exact; the graph build
is inside its timing, as our CSR validation is inside ours) and igraph (``clique_number``, the
size only: it cannot return a clique cheaper). ``test_end_to_end`` times the whole
``mcsmatch.match(ref, query, method="mcs")`` (features to verified pose), to be compared with
cliquematch's clique search alone on the same scene's association graph;
``test_end_to_end_interleaved`` alternates the two (30 and 60 features), so that both see the
same load. Clique size,
optimality and the truth found are in ``benchmark.extra_info``; time is never asserted.
"""

from __future__ import annotations

import json
import resource
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

import mcsmatch
from mcsmatch.association import build_association_graph
from mcsmatch.clique import max_clique
from mcsmatch.clique.base import canonical_csr
from mcsmatch.clique.native import available as kernel_available
from mcsmatch.synthetic import random_scene

try:
    import cliquematch
except ImportError:  # pragma: no cover
    cliquematch = None
try:
    import igraph
except ImportError:  # pragma: no cover
    igraph = None

SIZES = [30, 60, 100, 150]
OUTLIERS = [0.5, 0.75]
EPS = 0.1          # m, the distance tolerance of the `distance` graphs
TIME_LIMIT = 300.0  # s, a safety net only: a run that hits it is recorded as optimal=False


def _rounds(n: int) -> int:
    return 10 if n <= 30 else (5 if n <= 60 else (2 if n <= 100 else 1))


def _scene(n: int, outliers: float):
    return random_scene(n, outlier_ratio=outliers, sigma=0.03, extent=20.0,
                        rng=n * 1000 + int(outliers * 100))


class _Csr:
    """A bare CSR graph (what a foreign caller hands to max_clique)."""

    def __init__(self, n: int, indptr: np.ndarray, indices: np.ndarray):
        self.n_vertices, self.indptr, self.indices = n, indptr, indices


def distance_graph(ref_xy: np.ndarray, query_xy: np.ndarray, eps: float = EPS) -> _Csr:
    """Issue 10's graph: pairs as vertices, edges where pairwise distances agree within eps."""
    m, k = len(ref_xy), len(query_xy)
    d_ref = np.linalg.norm(ref_xy[:, None] - ref_xy[None], axis=2)
    d_qry = np.linalg.norm(query_xy[:, None] - query_xy[None], axis=2)
    rows, cols = [], []
    for i in range(m):   # one ref feature at a time: (k, m, k) booleans, not (m, k, m, k)
        ok = np.abs(d_ref[i][None, :, None] - d_qry[:, None, :]) < eps      # (j, i2, j2)
        ok[:, i, :] = False
        ok[np.arange(k), :, np.arange(k)] = False
        j, i2, j2 = np.nonzero(ok)
        rows.append(i * k + j)
        cols.append(i2 * k + j2)
    indptr, indices = canonical_csr(m * k, np.concatenate(rows).astype(np.int64),
                                    np.concatenate(cols).astype(np.int64))
    return _Csr(m * k, indptr, indices.astype(np.int32))


@lru_cache(maxsize=2)
def _graph(kind: str, n: int, outliers: float):
    scene = _scene(n, outliers)
    if kind == "distance":
        g = distance_graph(scene.ref.points, scene.query.points)
    else:
        g = build_association_graph(scene.ref, scene.query)
    rows = np.repeat(np.arange(g.n_vertices), np.diff(g.indptr))
    keep = rows < g.indices
    edges = np.column_stack([rows[keep] + 1, g.indices[keep] + 1]).astype(np.uint64)  # 1-based
    return scene, g, edges


def _peer_cases():
    for kind in ("distance", "association"):
        for n in SIZES:
            for outliers in OUTLIERS:
                for solver in ("native", "cliquematch", "igraph"):
                    marks = []
                    if solver == "native" and not kernel_available():
                        marks.append(pytest.mark.skip(reason="compiled kernel not built"))
                    if solver == "cliquematch" and cliquematch is None:
                        marks.append(pytest.mark.skip(reason="cliquematch not installed"))
                    if solver == "igraph" and igraph is None:
                        marks.append(pytest.mark.skip(reason="igraph not installed"))
                    yield pytest.param(kind, n, outliers, solver, marks=marks,
                                       id=f"{kind}-{n}x{n}-out{outliers}-{solver}")


@pytest.mark.parametrize(("kind", "n", "outliers", "solver"), list(_peer_cases()))
def test_peer(benchmark, kind, n, outliers, solver):
    """Ours (the compiled kernel) against cliquematch and igraph on the same graph."""
    benchmark.group = f"peer-{kind}-{n}x{n}-out{outliers}"
    scene, g, edges = _graph(kind, n, outliers)
    if solver == "native":
        def run():
            r = max_clique(g, solver="native", time_limit=TIME_LIMIT)
            return list(r.vertices), r.optimal
    elif solver == "cliquematch":
        def run():
            G = cliquematch.Graph.from_edgelist(edges, g.n_vertices)
            return [v - 1 for v in G.get_max_clique()], True
    else:
        def run():
            G = igraph.Graph(n=g.n_vertices, edges=(edges - 1).astype(np.int64))
            return [None] * G.clique_number(), True
    vertices, optimal = benchmark.pedantic(run, rounds=_rounds(n), iterations=1,
                                           warmup_rounds=1 if n <= 60 else 0)
    benchmark.extra_info.update(
        solver=solver, kind=kind, n_vertices=int(g.n_vertices), n_edges=int(len(edges)),
        clique_size=len(vertices), optimal=bool(optimal), n_inliers=len(scene.correspondences))
    assert len(vertices) >= 3


@pytest.mark.parametrize("outliers", OUTLIERS)
@pytest.mark.parametrize("n", SIZES)
def test_end_to_end(benchmark, n, outliers):
    """``mcsmatch.match(..., method="mcs")`` with its defaults: graph, clique, pose, checks."""
    benchmark.group = f"peer-association-{n}x{n}-out{outliers}"
    scene = _scene(n, outliers)
    result = benchmark.pedantic(mcsmatch.match, args=(scene.ref, scene.query),
                                kwargs=dict(method="mcs"), rounds=_rounds(n), iterations=1,
                                warmup_rounds=1 if n <= 60 else 0)
    benchmark.extra_info.update(
        solver="match", accepted=bool(result), n_matched=int(result.n_matched),
        optimal=bool(result.optimal), n_inliers=len(scene.correspondences),
        pose_ok=bool(result and result.T_ref_query.isclose(scene.T_ref_query, atol=0.1,
                                                            atol_theta=0.02)))


@pytest.mark.skipif(cliquematch is None, reason="cliquematch not installed")
@pytest.mark.parametrize("outliers", OUTLIERS)
@pytest.mark.parametrize("n", [30, 60])
def test_end_to_end_interleaved(benchmark, n, outliers):
    """The whole match and cliquematch's clique alone, alternated 200 (30) or 40 (60) times:
    on a shared, loaded machine the two medians then see the same load, so their ratio is the
    robust figure (``test_end_to_end`` and ``test_peer`` run minutes apart in a full run)."""
    import time

    benchmark.group = f"interleaved-{n}x{n}-out{outliers}"
    scene, g, edges = _graph("association", n, outliers)
    reps = 200 if n <= 30 else 40

    def run():
        t_match, t_peer = [], []
        for _ in range(reps):
            t0 = time.perf_counter()
            mcsmatch.match(scene.ref, scene.query, method="mcs")
            t1 = time.perf_counter()
            cliquematch.Graph.from_edgelist(edges, g.n_vertices).get_max_clique()
            t_peer.append(time.perf_counter() - t1)
            t_match.append(t1 - t0)
        return float(np.median(t_match)), float(np.median(t_peer))

    m, c = benchmark.pedantic(run, rounds=1, iterations=1, warmup_rounds=1)
    benchmark.extra_info.update(solver="interleaved", match_median=m, cliquematch_median=c,
                                ratio=m / c, reps=reps)


@pytest.mark.parametrize("solver", ["native", "bitset", "cpsat"])
@pytest.mark.parametrize(("n", "outliers"), [(30, 0.5), (60, 0.5), (60, 0.75), (100, 0.5)])
def test_backends(benchmark, solver, n, outliers):
    """Our backends on the project's association graphs (the pure-Python fallback included)."""
    if solver == "native" and not kernel_available():
        pytest.skip("compiled kernel not built")
    benchmark.group = f"backends-{n}x{n}-out{outliers}"
    scene, g, _ = _graph("association", n, outliers)
    r = benchmark.pedantic(max_clique, args=(g,), kwargs=dict(solver=solver,
                                                              time_limit=TIME_LIMIT),
                           rounds=_rounds(n), iterations=1, warmup_rounds=0)
    benchmark.extra_info.update(solver=solver, clique_size=len(r), optimal=r.optimal)


@pytest.mark.skipif(not kernel_available(), reason="compiled kernel not built")
@pytest.mark.parametrize("n_map", [10_000, 40_000])
def test_map_scale(benchmark, n_map):
    """30 scan features against a map: 3 x 10^5 and 1.2 x 10^6 vertices, mean degree 20, a
    planted 20-clique; peak memory (ru_maxrss, whole process) recorded beside the time."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from test_clique import _map_scale_graph

    g, truth = _map_scale_graph(30, n_map, 20, 20, seed=n_map)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    r = benchmark.pedantic(max_clique, args=(g,), kwargs=dict(time_limit=1.0), rounds=3,
                           iterations=1)
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    benchmark.extra_info.update(n_vertices=g.n_vertices, n_entries=int(g.indices.size),
                                found_truth=bool(np.array_equal(r.vertices, truth)),
                                optimal=r.optimal, peak_rss_growth_mb=(after - before) / 1024)


# ----------------------------------------------------------------------------------------------
def ratio_tables(path: str) -> str:
    """Markdown tables of medians and ratios from a ``--benchmark-json`` file of this module."""
    data = json.load(open(path))
    med: dict = {}
    for b in data["benchmarks"]:
        info = b["extra_info"]
        if b["name"].startswith("test_peer"):
            med[(info["kind"], b["params"]["n"], b["params"]["outliers"], info["solver"])] = \
                b["stats"]["median"]
        elif b["name"].startswith("test_end_to_end_interleaved"):
            med[("interleaved", b["params"]["n"], b["params"]["outliers"])] = info
        elif b["name"].startswith("test_end_to_end"):
            med[("association", b["params"]["n"], b["params"]["outliers"], "match")] = \
                b["stats"]["median"]
    out = []
    for kind in ("distance", "association"):
        cols = ["native", "cliquematch", "igraph"] + (["match"] if kind == "association" else [])
        head = "| features | outliers | " + " | ".join(f"{c} ms" for c in cols) + \
            " | ours / cliquematch | ours / igraph |" + \
            (" match / cliquematch |" if kind == "association" else "")
        out += [f"\n{kind} graphs\n", head, "|" + "---|" * (head.count("|") - 1)]
        for n in SIZES:
            for o in OUTLIERS:
                t = {c: med.get((kind, n, o, c)) for c in cols}
                cells = [f"{t[c] * 1e3:.1f}" if t[c] else "-" for c in cols]

                def ratio(a, b, t=t):
                    return f"{t[a] / t[b]:.2f}" if t[a] and t[b] else "-"
                row = f"| {n} | {int(o * 100)} % | " + " | ".join(cells) + \
                    f" | {ratio('native', 'cliquematch')} | {ratio('native', 'igraph')} |"
                if kind == "association":
                    row += f" {ratio('match', 'cliquematch')} |"
                out.append(row)
    inter = [(k[1], k[2], v) for k, v in med.items() if k[0] == "interleaved"]
    if inter:
        out += ["\ninterleaved (the whole match and cliquematch alternated)\n",
                "| features | outliers | match ms | cliquematch ms | match / cliquematch |",
                "|---|---|---|---|---|"]
        for n, o, v in sorted(inter):
            out.append(f"| {n} | {int(o * 100)} % | {v['match_median'] * 1e3:.2f} | "
                       f"{v['cliquematch_median'] * 1e3:.2f} | {v['ratio']:.2f} |")
    return "\n".join(out)


if __name__ == "__main__":
    print(ratio_tables(sys.argv[1]))
