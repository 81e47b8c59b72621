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

import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from ..association import AssociationParams, build_association_graph
from ..clique import max_clique
from ..features import FeatureSet
from ..geometry import Pose2D
from ..pose import alignment_residuals, fit_pose, pose_error
from .base import AcceptanceParams, BaseMatcher
from .protocol import Ambiguity, Candidates, Hypothesis
from .registry import register_matcher

__all__ = ["MCSParams", "MCSMatcher"]


@dataclass(frozen=True, slots=True)
class MCSParams:
    """Parameters of the MCS matcher.

    Attributes
    ----------
    association : AssociationParams
        Tolerances and kind rules of the association graph (§5 relations).
    solver : str
        Clique backend: ``"auto"``, ``"bitset"``, ``"cpsat"``, ``"networkx"`` or ``"igraph"``.
    time_limit : float or None
        Seconds for the whole match after feature extraction: the graph, every clique search
        (retries and the ambiguity search share it) and the pose. The graph construction itself
        cannot be interrupted; at the limit the best clique so far is used and the result is
        marked not optimal.
    seed, workers : int, int or None
        Passed to the solver (CP-SAT's random seed and worker count).
    max_retries : int
        How many further cliques, disjoint from the rejected ones and at least half as large as
        the first, to try when a clique does not survive the mirror check (fewer than half its
        members aligned by a proper rotation).
    check_ambiguity : bool
        Search for a second, different clique of the same size (costs a second clique search).
    """

    association: AssociationParams = field(default_factory=AssociationParams)
    solver: str = "auto"
    time_limit: float | None = 1.0
    seed: int = 0
    workers: int | None = None
    max_retries: int = 2
    check_ambiguity: bool = False

    def __post_init__(self) -> None:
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
        if params is None:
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
        t0 = time.perf_counter()
        if deadline is None and p.time_limit is not None:
            deadline = t0 + p.time_limit

        def remaining() -> float | None:
            # one budget for the whole match: graph, every clique search, the ambiguity search
            return None if deadline is None else max(deadline - time.perf_counter(), 1e-3)

        graph = build_association_graph(ref, query, p.association)
        t1 = time.perf_counter()
        timings = {"graph": t1 - t0}
        stats: dict[str, Any] = {"n_vertices": int(graph.n_vertices),
                                 "n_edges": int(graph.n_edges)}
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
                hypotheses.append(Hypothesis(T, kept_corr, kept))
                accepted_clique = res
                optimal = bool(res.optimal)
                stats.update(clique_size=len(res), clique_consistent=kept)
                break
            stats["mirror_rejected"] = stats.get("mirror_rejected", 0) + 1
            rejected.update(res.vertices.tolist())
        stats.setdefault("clique_size", stats.get("first_clique_size", 0))
        timings["clique"] = clique_time
        timings["pose"] = pose_time
        ambiguity = None
        if p.check_ambiguity and accepted_clique is not None:
            ambiguity = self._ambiguity(graph, ref, query, accepted_clique,
                                        hypotheses[0].T_ref_query, remaining())
        return Candidates(tuple(hypotheses), optimal=optimal, timings=timings,
                          ambiguity=ambiguity, stats=stats, n_tried=tried)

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
