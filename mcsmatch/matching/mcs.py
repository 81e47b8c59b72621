"""The maximal-common-subgraph matcher: the §5 proposal of Bailey et al. (2000), built and tested.

§5 proposes matching two scans as a Maximal Common Subgraph: features are nodes, their pairwise
relations (point-point distance, point-line perpendicular distance, line-line acute angle) are edge
labels, and the largest subgraph common to both scans gives the correspondences directly. Finding
the MCS of two such graphs is the same as finding a **maximum clique of their association graph**
(Barrow and Burstall 1976): vertices are candidate correspondences, edges join pairs of
correspondences whose relations agree (:mod:`mcsmatch.association`). The clique is solved exactly
(:func:`mcsmatch.clique.max_clique`, CP-SAT among the backends).

After the clique:

1. **Mirror images.** Distances and unsigned angles cannot tell a layout from its mirror image, so a
   clique may be a reflection. The pose is fitted with a *proper* rotation
   (:func:`mcsmatch.pose.fit_pose`); clique members that this pose cannot align within ``d_max`` are
   dropped. A reflected clique leaves almost nothing, and a different clique is then sought
   (``max_retries``). Line pairs use signed point-line distances (the normal points away from the
   observing sensor), which a reflection also breaks.
2. **Verification and acceptance**: as for the triad matcher (:mod:`mcsmatch.matching.base`):
   nearest neighbours within ``d_max``, least-squares refit, at least ``N`` features, odometry gate.
3. **Ambiguity** (``check_ambiguity=True``): a second search for a clique that shares at most half
   of the first one's vertices. If it is as large and its pose differs beyond the odometry gate, the
   result is marked ``ambiguous`` — the look-alike the paper's railing poles produce.

Complexity: the graph has up to ``n_ref * n_query`` vertices; maximum clique is NP-hard, but on
these sparse graphs (density 1-3 %) bounds and pruning make it fast; see the benchmarks.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from .._deadline import expired, note_timeout, now, share
from ..association import (
    BYTES_PER_EDGE,
    AssociationParams,
    association_edge_bound,
    build_association_graph,
    estimate_association_edges,
)
from ..clique import max_clique
from ..features import FeatureSet
from ..geometry import Pose2D
from ..pose import alignment_residuals, fit_pose, pose_error
from .base import AcceptanceParams, BaseMatcher
from .protocol import Ambiguity, Candidates, Hypothesis
from .registry import register_matcher

__all__ = ["MCSParams", "MCSMatcher", "GRAPH_EDGES_PER_SECOND", "GRAPH_TIME_SHARE",
           "GRAPH_HARD_SHARE"]

#: Association-graph edges built per second, for the time budget: measured about 28 million/s on
#: a quiet machine (1.38 M edges at 100x100 points in ~50 ms); 10 million leaves room for a loaded
#: one.
GRAPH_EDGES_PER_SECOND = 10_000_000
#: Share of the time limit the graph may take (sized before it is built); the clique search, the
#: pose and the verification get the rest. 0.3: on the 100x100 benchmark scenes the graph takes
#: about a third of the match.
GRAPH_TIME_SHARE = 0.3
#: The graph's hard stop (issue 10: limits that hold under load): past this share of the time
#: limit the edge join stops and the edges are cut to what the CSR assembly can build in time
#: (:func:`~mcsmatch.association.build_association_graph`'s ``deadline``), and the sizing
#: stops reducing; the graph is then a subgraph, the result not optimal. 0.6: twice the
#: planned share, so a quiet machine (where the sized graph takes about half its planned
#: share) never reaches it, and the clique search keeps 40 % of the limit on a loaded one.
GRAPH_HARD_SHARE = 0.6

def _nearest_points(fs: FeatureSet, k: int) -> NDArray[np.int64]:
    """Indices of the ``k`` points nearest the sensor (the most precise), in index order."""
    if fs.n_points <= k:
        return np.arange(fs.n_points)
    return np.sort(np.argsort(np.hypot(*fs.points.T), kind="stable")[:k])


# _sampled_edges samples this many points of each scan (all of them when there are fewer)
_SAMPLE_POINTS = 64


def _sampled_edges(ref: FeatureSet, query: FeatureSet, assoc: AssociationParams) -> float:
    """A quick estimate of the graph's edges from 64-point samples of each scan. O(64^2 log 64).

    The fraction of agreeing (ref pair, query pair) distances in the samples, times the number
    of pairs, plus the line terms' upper bound; within a factor of about 1.5 on random scenes.
    """
    def sample(fs: FeatureSet) -> FeatureSet:
        if fs.n_points <= _SAMPLE_POINTS:
            return fs
        keep = np.linspace(0, fs.n_points - 1, _SAMPLE_POINTS).astype(np.int64)
        return fs.subset(keep, np.arange(fs.n_lines))

    sr, sq = sample(ref), sample(query)
    e = float(estimate_association_edges(sr, sq, assoc))
    pairs = lambda n: n * (n - 1) / 2.0  # noqa: E731
    scale = (pairs(ref.n_points) * pairs(query.n_points)
             / max(pairs(sr.n_points) * pairs(sq.n_points), 1.0))
    return e * max(scale, 1.0)


def _reduce_to_budget(ref: FeatureSet, query: FeatureSet, assoc: AssociationParams,
                      max_edges: int, deadline: float | None = None
                      ) -> tuple[NDArray[np.int64], NDArray[np.int64], int] | None:
    """The nearest points of each scan whose graph fits ``max_edges`` (lines all kept).

    Returns ``(ref point ids, query point ids, exact edge count)``, or None when even three points
    each do not fit, or when ``deadline`` passes before a fitting size is found. The edge count
    grows as ``k^4``: a first ``k`` from the sampled estimate, then exact counts, shrinking ``k``
    by a tenth until it fits (usually once or twice).
    """
    n = max(ref.n_points, query.n_points)
    approx = _sampled_edges(ref, query, assoc)
    k = n if approx <= 0 else int(n * min(1.0, (0.8 * max_edges / approx) ** 0.25))
    k = max(3, min(k, n))
    while True:
        ir, iq = _nearest_points(ref, k), _nearest_points(query, k)
        e = estimate_association_edges(ref.subset(ir, np.arange(ref.n_lines)),
                                       query.subset(iq, np.arange(query.n_lines)), assoc)
        if e <= max_edges:
            return ir, iq, e
        if k == 3 or expired(deadline):
            return None
        k = max(3, min(k - 1, int(k * 0.9 * (max_edges / e) ** 0.25) if max_edges > 0 else 3))


@functools.lru_cache(maxsize=1)
def _default_params() -> MCSParams:
    """``MCSParams()``, built once (frozen: one instance serves every default matcher)."""
    return MCSParams()


def _combined(point_ids: NDArray[np.int64], fs: FeatureSet) -> NDArray[np.int64]:
    """Map combined indices of a subset (kept points, then every line) back to ``fs``'s."""
    return np.concatenate([point_ids, fs.n_points + np.arange(fs.n_lines)]).astype(np.int64)


@dataclass(frozen=True, slots=True)
class MCSParams:
    """Parameters of the MCS matcher.

    Attributes
    ----------
    association : AssociationParams
        Tolerances and kind rules of the association graph (§5 relations).
    solver : str
        Clique backend: ``"auto"`` (the compiled ``"native"`` kernel when built, else
        ``"bitset"``), ``"native"``, ``"bitset"``, ``"cpsat"``, ``"networkx"`` or ``"igraph"``
        (:data:`mcsmatch.clique.SOLVERS`).
    time_limit : float or None
        Seconds for the whole match after feature extraction: the graph, every clique search
        (retries and the ambiguity search share it), the pose and the verification. The graph
        construction cannot be interrupted, so it is sized beforehand: when its exact edge count
        (:func:`~mcsmatch.association.estimate_association_edges`) would take more than
        :data:`GRAPH_TIME_SHARE` of the limit at :data:`GRAPH_EDGES_PER_SECOND`, or more memory than
        ``association.memory_budget``, only the points nearest the sensor are kept (as many as
        fit; every line is kept) and ``stats["reduced"]`` says so. The rate is a constant, so
        the same input always gives the same answer; a heavily loaded machine may overrun the
        limit (measured 1.0-2.3 s for a 1 s limit at load 9-11 on 2 cores). At the limit the
        best clique so far is used and the result is marked not optimal.
    seed, workers : int, int or None
        Passed to the solver (CP-SAT's random seed and worker count).
    max_retries : int
        How many further cliques, disjoint from the rejected ones and at least half as large as
        the first, to try when a clique does not survive the mirror check (fewer than half its
        members aligned by a proper rotation).
    check_ambiguity : bool
        Search for a second, different clique of the same size (costs a second clique search).
    n_hypotheses : int
        Cliques offered as hypotheses: after the best, up to ``n_hypotheses - 1`` more, each
        sharing at most half of the first's vertices (one clique search each, within the time
        limit). With raw scans or a ``scorer`` (a place's views), :meth:`match` keeps the one
        the sensor model scores best (issue 9; ``mcsmatch evaluate`` / ``recognise
        --hypotheses K``). Default 1 (the paper's single maximum clique, and the speed of one
        search); 3 cost about 1.7 times the match time on Intel (median 9 -> 16 ms a pair).
    """

    association: AssociationParams = field(default_factory=AssociationParams)
    solver: str = "auto"
    time_limit: float | None = 1.0
    seed: int = 0
    workers: int | None = None
    max_retries: int = 2
    check_ambiguity: bool = False
    n_hypotheses: int = 1

    def __post_init__(self) -> None:
        if isinstance(self.n_hypotheses, bool) or not isinstance(self.n_hypotheses, int) \
                or self.n_hypotheses < 1:
            raise ValueError(f"n_hypotheses must be a whole number >= 1, got {self.n_hypotheses!r}")
        from ..clique import SOLVERS

        if self.solver not in SOLVERS:
            raise ValueError(f"unknown clique solver {self.solver!r}; choose one of {SOLVERS}")
        if self.time_limit is not None and not self.time_limit > 0:
            raise ValueError("time_limit must be positive (or None)")
        if self.max_retries < 0:
            raise ValueError("max_retries must be >= 0")


@register_matcher("mcs")
class MCSMatcher(BaseMatcher):
    """Maximum common subgraph matcher over points and lines (§5), behind the common interface.

    Parameters
    ----------
    params : MCSParams, optional
    acceptance : AcceptanceParams, optional
    **kwargs
        Fields of :class:`MCSParams`, or of :class:`~mcsmatch.association.AssociationParams`
        (e.g. ``distance_tolerance=0.1``, ``use_lines=False``).

    Examples
    --------
    >>> from mcsmatch.synthetic import random_scene
    >>> scene = random_scene(30, outlier_ratio=0.5, rng=3)
    >>> result = MCSMatcher().match(scene.ref, scene.query)
    >>> bool(result), result.optimal, result.n_matched >= 14
    (True, True, True)
    """

    name: ClassVar[str] = "mcs"

    def __init__(self, params: MCSParams | None = None,
                 acceptance: AcceptanceParams | None = None, **kwargs: Any) -> None:
        super().__init__(acceptance)
        if params is None and not kwargs:
            params = _default_params()
        elif params is None:
            assoc_fields = set(AssociationParams.__dataclass_fields__)
            assoc = {k: kwargs.pop(k) for k in list(kwargs) if k in assoc_fields}
            params = MCSParams(association=AssociationParams(**assoc), **kwargs)
        elif kwargs:
            raise TypeError("pass either params or keyword parameters, not both")
        self.params = params

    @property
    def time_limit(self) -> float | None:
        return self.params.time_limit

    def candidates(self, ref: FeatureSet, query: FeatureSet, *,
                   deadline: float | None = None) -> Candidates:
        """The pose of the maximum clique that survives the mirror check (§5).

        The hypothesis carries the clique members a proper rotation aligns as its
        correspondences and their number as ``support``; ``optimal`` says whether the clique
        search proved it maximum before ``deadline``.
        """
        p = self.params
        t0, start = time.perf_counter(), now()  # timings; the deadline's clock
        if deadline is None and p.time_limit is not None:
            deadline = start + p.time_limit

        def remaining() -> float | None:
            # one budget for the whole match: graph, every clique search, the ambiguity search
            return None if deadline is None else max(deadline - now(), 1e-3)

        stats: dict[str, Any] = {}
        built = self._graph(ref, query, start, deadline, stats)
        if built is None:
            return Candidates((), optimal=False, timings={"graph": time.perf_counter() - t0},
                              stats=stats)
        graph, ref, query, ref_map, query_map, exact = built
        t1 = time.perf_counter()
        timings = {"graph": t1 - t0}
        stats.update(n_vertices=int(graph.n_vertices), n_edges=int(graph.n_edges))
        if graph.n_vertices == 0:
            timings["clique"] = 0.0
            return Candidates((), optimal=True, timings=timings, stats=stats)
        hypotheses: list[Hypothesis] = []
        optimal = True
        rejected: set[int] = set()
        clique_time = pose_time = 0.0
        accepted_clique = None
        tried = 0
        for attempt in range(1 + p.max_retries):
            if attempt and expired(deadline):
                note_timeout(stats, "retries")
                break
            tc = time.perf_counter()
            avoid = sorted(rejected) if rejected else None
            res = max_clique(graph, solver=p.solver, time_limit=remaining(), seed=p.seed,
                             workers=p.workers, avoid=avoid, max_shared=0 if avoid else None)
            tp = time.perf_counter()
            clique_time += tp - tc
            if attempt == 0:
                optimal = bool(res.optimal)
                stats.update(first_clique_size=len(res), solver=res.solver,
                             solver_stats=res.stats)
            if len(res) < 3 or (attempt and 2 * len(res) < stats["first_clique_size"]):
                break  # a retry far smaller than the reflection it replaces is a chance clique
            tried += 1
            corr = graph.correspondences(res.vertices).astype(np.int64)
            T, kept_corr = self._consistent_pose(ref, query, corr)
            kept = int(kept_corr.shape[0])
            pose_time += time.perf_counter() - tp
            # a reflected clique leaves few members a proper rotation can align
            if T is not None and kept >= 3 and 2 * kept >= len(res):
                if ref_map is not None:
                    kept_corr = np.column_stack([ref_map[kept_corr[:, 0]],
                                                 query_map[kept_corr[:, 1]]])
                # T is fit_pose(kept_corr) on these features (not after a reduction's remap)
                hypotheses.append(Hypothesis(T, kept_corr, kept, fitted=ref_map is None))
                accepted_clique = res
                optimal = bool(res.optimal)
                stats.update(clique_size=len(res), clique_consistent=kept)
                break
            stats["mirror_rejected"] = stats.get("mirror_rejected", 0) + 1
            rejected.update(res.vertices.tolist())
        stats.setdefault("clique_size", stats.get("first_clique_size", 0))
        if accepted_clique is not None and p.n_hypotheses > 1:
            used = set(accepted_clique.vertices.tolist())
            for _ in range(p.n_hypotheses - 1):
                if expired(deadline):
                    note_timeout(stats, "hypotheses")
                    break
                tc = time.perf_counter()
                alt = max_clique(graph, solver=p.solver, time_limit=remaining(), seed=p.seed,
                                 workers=p.workers, avoid=sorted(used),
                                 max_shared=len(accepted_clique) // 2)
                clique_time += time.perf_counter() - tc
                if len(alt) < 3:
                    break
                tried += 1
                used.update(alt.vertices.tolist())
                T, kept_corr = self._consistent_pose(
                    ref, query, graph.correspondences(alt.vertices).astype(np.int64))
                if T is not None and kept_corr.shape[0] >= 3:
                    if ref_map is not None:
                        kept_corr = np.column_stack([ref_map[kept_corr[:, 0]],
                                                     query_map[kept_corr[:, 1]]])
                    hypotheses.append(Hypothesis(T, kept_corr, int(kept_corr.shape[0]),
                                                 fitted=ref_map is None))
        timings["clique"] = clique_time
        timings["pose"] = pose_time
        ambiguity = None
        if p.check_ambiguity and accepted_clique is not None:
            ambiguity = self._ambiguity(graph, ref, query, accepted_clique,
                                        hypotheses[0].T_ref_query, remaining())
        return Candidates(tuple(hypotheses), optimal=optimal and ref_map is None and exact
                          and "timed_out" not in stats,
                          timings=timings, ambiguity=ambiguity, stats=stats, n_tried=tried)

    def _graph(self, ref: FeatureSet, query: FeatureSet, t0: float, deadline: float | None,
               stats: dict[str, Any]):
        """The association graph to search, sized to the time and memory budget (``t0``: the
        match's start on the deadline clock, :func:`~mcsmatch._deadline.now`).

        Returns ``(graph, ref, query, ref_map, query_map, exact)``: the features the graph
        indexes (a subset when reduced, with ``ref_map``/``query_map`` mapping their combined
        indices back; None when not), and whether a maximum clique of it is the maximum of the
        full problem; or None when nothing fits. A subclass may build another graph (the
        scan-to-map matcher of :mod:`mcsmatch.map_association`).
        """
        p = self.params
        ref_map = query_map = None
        max_edges = (p.association.memory_budget - 16 * ref.n_features * query.n_features) \
            // BYTES_PER_EDGE
        if deadline is not None:
            max_edges = min(max_edges, int(GRAPH_TIME_SHARE * max(deadline - t0, 0.0)
                                           * GRAPH_EDGES_PER_SECOND))
        # the exact count costs O(P^2 log P): skip it when the O(1) bound already fits (small
        # problems: the same decision, since the bound is never below the count) or when the
        # sample says "far over"
        edges = association_edge_bound(ref, query, p.association)
        if edges > max_edges:
            if max(ref.n_points, query.n_points) <= _SAMPLE_POINTS:  # the sample is everything
                edges = estimate_association_edges(ref, query, p.association)
            else:
                approx = _sampled_edges(ref, query, p.association)
                edges = (int(approx) if approx > 4 * max_edges
                         else estimate_association_edges(ref, query, p.association))
        hard = share(t0, deadline, GRAPH_HARD_SHARE)
        if edges > max_edges:
            kept = _reduce_to_budget(ref, query, p.association, max(max_edges, 0), hard)
            if kept is None:
                if expired(hard):
                    note_timeout(stats, "graph sizing")
                    stats["reduced"] = f"graph of {edges:,} edges: no size found in time"
                else:
                    stats["reduced"] = f"graph of {edges:,} edges over budget even at 3 points"
                return None
            ir, iq, e = kept
            stats["reduced"] = (f"{ref.n_points}x{query.n_points} points -> {ir.size}x{iq.size} "
                                f"nearest ({edges:,} -> {e:,} edges) to fit the time/memory "
                                "budget")
            ref_map, query_map = _combined(ir, ref), _combined(iq, query)
            ref = ref.subset(ir, np.arange(ref.n_lines))
            query = query.subset(iq, np.arange(query.n_lines))
            edges = e
        # `edges` bounds this graph's edges (the O(1) bound or the exact count) and fits the
        # memory budget (max_edges): the build need not count them again
        graph = build_association_graph(ref, query, p.association, n_edges=edges,
                                        deadline=hard)
        if not graph.complete:
            note_timeout(stats, "graph")
        return graph, ref, query, ref_map, query_map, graph.complete

    def _consistent_pose(self, ref: FeatureSet, query: FeatureSet,
                         corr: NDArray[np.int64]) -> tuple[Pose2D | None, NDArray[np.int64]]:
        """Fit a proper-rotation pose, drop members it cannot align, refit (twice at most).

        Returns the pose (None when none fits) and the members kept (``(K, 2)``).
        """
        d_max = self.acceptance.d_max
        for _ in range(3):
            T = fit_pose(ref, query, corr)
            if T is None:
                return None, corr[:0]
            res = alignment_residuals(ref, query, corr, T)
            good = res <= d_max
            if good.all():
                return T, corr
            if good.sum() < 3:
                return None, corr[good]
            corr = corr[good]
        return fit_pose(ref, query, corr), corr

    def _ambiguity(self, graph, ref, query, first, T_first: Pose2D,
                   time_limit: float | None) -> Ambiguity:
        p = self.params
        alt = max_clique(graph, solver=p.solver, time_limit=time_limit, seed=p.seed,
                         workers=p.workers, avoid=first.vertices,
                         max_shared=len(first) // 2)
        if len(alt) >= 3:
            corr = graph.correspondences(alt.vertices).astype(np.int64)
            T_alt, kept_corr = self._consistent_pose(ref, query, corr)
            kept = int(kept_corr.shape[0])
            if T_alt is not None:
                d, a = pose_error(T_alt, T_first)
                acc = self.acceptance
                ambiguous = bool(len(alt) >= len(first) and kept >= 3
                                 and (d > acc.gate_distance or a > acc.gate_angle))
                return Ambiguity(ambiguous, len(alt), bool(alt.optimal), kept, T_alt, (d, a))
            return Ambiguity(False, len(alt), bool(alt.optimal), kept)
        return Ambiguity(False, len(alt), bool(alt.optimal))
