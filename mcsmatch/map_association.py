"""A scan against a whole map: the association graph built sparsely (issue 10 item 5).

Global localisation matches one scan (tens of features) against a map of thousands of features
in one frame. The association graph of §5 (:mod:`mcsmatch.association`) then has ``M x S``
candidate correspondences (``3 x 10^3`` map points x 30 scan points: 90,000 vertices) and, with
every distance compared, millions of edges: 7.5 million for a 3,000-point map, 23 s to build.
This module builds the same kind of graph in two sparse steps:

1. **Candidates by local triangles** (the paper's triads, §4, used as local descriptors). For
   each scan point ``i`` its ``k`` nearest scan neighbours (``neighbours``, default 8) give
   ``C(k, 2)`` triangles ``(i, j, l)``. A map point ``a`` *supports* ``(i, a)`` with the
   triangle when two map points ``b, c`` near ``a`` make a triangle ``(a, b, c)`` whose three
   sides agree with ``(i, j, l)``'s within the association tolerance and which turns the same
   way (a proper rotation; the sign is only checked when the scan triangle is more than
   ``2 distance_tolerance`` high, since noise can flip a flat one). The map pairs near each map
   point come from one KD-tree query (``cKDTree.query_pairs`` up to the longest neighbour
   distance); the triangles are found by a sort-and-join over ``(i, a)``, never a loop over map
   points. The support of ``(i, a)`` is the number of its ``k`` -neighbour triangles matched;
   candidates with at least ``min_support`` (default 1) are kept, at most ``max_vertices`` of
   them (the best supported first).
2. **Edges by the distance join**: ``(a, i) ~ (b, j)`` iff ``|d_ab - d_ij|`` is within the
   tolerance of :class:`~mcsmatch.association.AssociationParams`, for the map pairs a KD-tree
   finds within the longest scan distance (plus tolerance), joined with the sorted scan pairs by
   the compiled helper of :mod:`mcsmatch.clique._kernel` (or numpy, in bounded chunks), keeping
   only edges between kept candidates.

Why triangles and not distances to the ``k`` nearest neighbours: a scan sees part of what the
map holds and adds its own clutter, so ranks of neighbour distances do not survive; and in a
cloud of random points one distance is matched somewhere around almost every map point
(measured on a 3,000-point map of 0.075 points per m^2: 15 inlier scan points scored 2-8 of 8,
random candidates 4 on average). A triangle is matched by chance far less often (about once in
a hundred at that density), and a true inlier with ``m`` inlier neighbours has ``C(m, 2)`` true
triangles, so one outlier neighbour does not hide it.

The pruning is a heuristic: a true correspondence whose neighbours are all outliers has no
supporting triangle and is not a vertex. The clique of the remaining true correspondences still
fixes the pose, and the verification against the whole map
(:func:`~mcsmatch.matching.base.verify_pose`) recovers the rest. ``min_support=0`` keeps every
candidate (the exact graph of :func:`~mcsmatch.association.build_association_graph` on the
points; tested equal).

Points only: map lines are ignored (a map's walls repeat too much to be candidates one by one).
Memory is bounded by ``association.memory_budget``: the map pairs, the triangle join and the
edges are counted before they are allocated and a problem over the budget raises
:class:`~mcsmatch.errors.ResourceLimitError` (the candidates of one scan point are capped by
``max_vertices`` first).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from . import association as _assoc
from ._deadline import expired, note_timeout, share
from .association import (
    BYTES_PER_EDGE,
    AssociationGraph,
    AssociationParams,
    _csr_from_edges,
    _max_partner,
    _point_windows,
)
from .errors import ResourceLimitError
from .features import FeatureSet
from .geometry import Pose2D
from .matching.base import AcceptanceParams
from .matching.mcs import GRAPH_HARD_SHARE, MCSMatcher, MCSParams

__all__ = ["MapAssociationParams", "triangle_support", "build_map_association_graph",
           "MapMatcher", "match_to_map"]

logger = logging.getLogger(__name__)

try:
    from .clique._kernel import triangle_support as _native_triangle_support
except ImportError:  # pragma: no cover - no compiled kernel: the numpy code below
    _native_triangle_support = None
#: whether triangle_support uses the compiled loop (False: the numpy code; tested equal)
USE_NATIVE_SUPPORT = _native_triangle_support is not None

# bytes per map pair (two int32 ends and a float64 distance, both orientations, the sort order)
_BYTES_PER_MAP_PAIR = 48
# bytes per triangle-join entry (i, slot, a, b and the int64 sort key) and per checked pair
_BYTES_PER_ENTRY = 40
_BYTES_PER_TRIANGLE = 48
# under a deadline, the edge join goes in chunks of map pairs of about this many (map pair,
# scan pair) cells (the join's work; the deadline is read between chunks)
_EDGE_CHUNK_CELLS = 20_000_000
# map pairs per chunk of the numpy edge join (bounded intermediate arrays)
_NUMPY_EDGE_CHUNK = 50_000


@dataclass(frozen=True, slots=True)
class MapAssociationParams:
    """Parameters of the sparse scan-to-map association graph.

    Attributes
    ----------
    association : AssociationParams
        Tolerances (the point-point ones: ``distance_tolerance``, ``distance_tolerance_rate``),
        ``allow_edge_point`` and ``memory_budget``, as for scan-to-scan graphs.
    neighbours : int
        ``k``, the nearest scan points that make the triangles of a scan point (``C(k, 2)``
        triangles each). Default 8: with half the scan outliers an inlier keeps about 4 inlier
        neighbours, so 6 true triangles; more neighbours cost ``k^2`` and reach farther, where
        the view changes more.
    min_support : int
        Matched triangles a candidate ``(scan point, map point)`` needs to become a vertex.
        Default 1: a chance triangle match is rare (see the module notes), so one already
        discriminates; 0 keeps every candidate (the exact, dense graph).
    max_vertices : int
        At most this many candidates (the best supported; all of a support level or none, so
        the choice does not depend on the order of the map). Default 200,000: graphs of that
        size and their edges are solved well within a second by the native clique kernel.
    """

    association: AssociationParams = field(default_factory=AssociationParams)
    neighbours: int = 8
    min_support: int = 1
    max_vertices: int = 200_000

    def __post_init__(self) -> None:
        if not isinstance(self.association, AssociationParams):
            raise TypeError("MapAssociationParams.association must be an AssociationParams")
        for name, low in (("neighbours", 2), ("min_support", 0), ("max_vertices", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ValueError(f"MapAssociationParams.{name} must be a whole number >= {low}, "
                                 f"got {value!r}")


def _check_budget(what: str, nbytes: float, budget: int) -> None:
    if nbytes > budget:
        raise ResourceLimitError(
            f"the scan-to-map association would need about {nbytes / 2**20:,.0f} MiB for "
            f"{what}, over the memory budget of {budget / 2**20:,.0f} MiB "
            "(AssociationParams.memory_budget); use a smaller map (a region around a prior), "
            "fewer neighbours, a higher min_support or a larger budget")


def _map_pairs(map_xy: NDArray, max_distance: float, budget: int
               ) -> tuple[NDArray[np.int32], NDArray[np.int32], NDArray[np.float64]]:
    """Unordered map pairs ``(a < b, d_ab)`` with ``d_ab <= max_distance`` (KD-tree), counted
    against the budget before they are listed. ``O(M log M + pairs)``."""
    from scipy.spatial import cKDTree

    n = map_xy.shape[0]
    if n < 2 or not max_distance > 0:
        return np.empty(0, np.int32), np.empty(0, np.int32), np.empty(0)
    tree = cKDTree(map_xy)
    n_pairs = (int(tree.count_neighbors(tree, max_distance)) - n) // 2
    _check_budget(f"{n_pairs:,} map pairs within {max_distance:.1f} m",
                  n_pairs * _BYTES_PER_MAP_PAIR, budget)
    pairs = tree.query_pairs(max_distance, output_type="ndarray")
    a = pairs[:, 0].astype(np.int32)
    b = pairs[:, 1].astype(np.int32)
    d = np.hypot(map_xy[b, 0] - map_xy[a, 0], map_xy[b, 1] - map_xy[a, 1])
    keep = d <= max_distance
    return a[keep], b[keep], d[keep]


def _scan_neighbours(xy: NDArray, k: int) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """``(S, k)`` indices and distances of each scan point's ``k`` nearest other points."""
    d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    np.fill_diagonal(d, np.inf)
    nn = np.argsort(d, axis=1, kind="stable")[:, :k]
    return nn, np.take_along_axis(d, nn, axis=1)


def triangle_support(map_features: FeatureSet, scan_features: FeatureSet,
                     params: MapAssociationParams | None = None) -> NDArray[np.int64]:
    """How many local triangles support each candidate correspondence (step 1 of the module).

    Parameters
    ----------
    map_features, scan_features : FeatureSet
        ``M`` map points (map frame) and ``S`` scan points (sensor frame), metres.
    params : MapAssociationParams, optional

    Returns
    -------
    ndarray of int64, shape (M, S)
        ``support[a, i]``: how many of the ``C(k, 2)`` triangles of scan point ``i`` and its
        ``k`` nearest scan neighbours have a matching triangle at map point ``a``.

    Raises
    ------
    ResourceLimitError
        When the map pairs or the triangle join would exceed ``association.memory_budget``.

    Notes
    -----
    ``O(M log M + S k W + T log T)`` time for ``W`` map pairs per neighbour distance window and
    ``T`` joined entries (about ``S k M x`` the chance that a map point has another one at a
    given distance), ``O(M S + T)`` memory. Measured on random maps of 0.075 points per m^2: see
    ``benchmarks/bench_map.py``.
    """
    p = params or MapAssociationParams()
    prm = p.association
    M, S = map_features.n_points, scan_features.n_points
    support = np.zeros((M, S), dtype=np.int64)
    k = min(p.neighbours, S - 1)
    if M < 3 or k < 2:
        return support
    mxy, sxy = map_features.points, scan_features.points
    nn, dd = _scan_neighbours(sxy, k)
    lower, upper = _point_windows(dd.reshape(-1), prm)
    a_idx, b_idx, d_ab = _map_pairs(mxy, float(upper.max()), prm.memory_budget)
    if _native_triangle_support is not None and USE_NATIVE_SUPPORT:
        # each map point's neighbours sorted by distance (CSR), then the compiled loop
        a_all = np.concatenate([a_idx, b_idx])
        b_all = np.concatenate([b_idx, a_idx])
        d_all = np.concatenate([d_ab, d_ab])
        order = np.argsort(a_all, kind="stable")          # rows; the kernel sorts each row
        indptr = np.zeros(M + 1, dtype=np.int64)
        np.cumsum(np.bincount(a_all, minlength=M), out=indptr[1:])
        out = np.empty((M, S), dtype=np.int32)
        _native_triangle_support(
            np.ascontiguousarray(mxy), indptr, np.ascontiguousarray(b_all[order]),
            np.ascontiguousarray(d_all[order]), np.ascontiguousarray(sxy),
            np.ascontiguousarray(nn, dtype=np.int32), np.ascontiguousarray(dd), int(k),
            float(prm.distance_tolerance), float(prm.distance_tolerance_rate),
            2.0 * prm.distance_tolerance, out)
        return out.astype(np.int64)
    # both orientations, sorted by distance: the window of a neighbour distance is one slice
    a_all = np.concatenate([a_idx, b_idx])
    b_all = np.concatenate([b_idx, a_idx])
    d_all = np.concatenate([d_ab, d_ab])
    order = np.argsort(d_all, kind="stable")
    a_all, b_all, d_all = a_all[order], b_all[order], d_all[order]
    lo = np.searchsorted(d_all, lower, side="left")
    hi = np.searchsorted(d_all, upper, side="right")
    cnt = np.maximum(hi - lo, 0)
    total = int(cnt.sum())
    _check_budget(f"{total:,} triangle-join entries", total * _BYTES_PER_ENTRY, prm.memory_budget)
    if total == 0:
        return support
    # entries (i, slot, a, b): map pair (a, b) at the distance of scan pair (i, nn[i, slot])
    flat = np.repeat(np.arange(S * k, dtype=np.int64), cnt)
    pos = np.arange(total, dtype=np.int64) + np.repeat(lo - (np.cumsum(cnt) - cnt), cnt)
    ea, eb = a_all[pos], b_all[pos]
    ok = _assoc.distances_agree(dd.reshape(-1)[flat], d_all[pos], prm)
    flat, ea, eb = flat[ok], ea[ok], eb[ok]
    ei, es = np.divmod(flat, k)
    del pos, ok, flat
    # group by (i, a); every two entries of a group with different slots make a triangle
    key = ei * M + ea
    order = np.argsort(key, kind="stable")
    key, ei, es, ea, eb = key[order], ei[order], es[order], ea[order], eb[order]
    n_e = key.shape[0]
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    ends = np.r_[starts[1:], n_e]
    group_end = np.repeat(ends, ends - starts)
    later = group_end - np.arange(n_e) - 1                # entries after each one in its group
    n_tri = int(later.sum())
    _check_budget(f"{n_tri:,} candidate triangles", n_tri * _BYTES_PER_TRIANGLE,
                  prm.memory_budget)
    if n_tri == 0:
        return support
    first = np.repeat(np.arange(n_e, dtype=np.int64), later)
    second = first + 1 + (np.arange(n_tri, dtype=np.int64)
                          - np.repeat(np.cumsum(later) - later, later))
    s1, s2 = es[first], es[second]
    b1, b2 = eb[first], eb[second]
    keep = (s1 != s2) & (b1 != b2)
    first, s1, s2, b1, b2 = first[keep], s1[keep], s2[keep], b1[keep], b2[keep]
    i = ei[first]
    a = ea[first]
    j, l = nn[i, s1], nn[i, s2]
    # third side
    d_jl = np.hypot(*(sxy[l] - sxy[j]).T)
    d_bc = np.hypot(*(mxy[b2] - mxy[b1]).T)
    keep = _assoc.distances_agree(d_jl, d_bc, prm)
    # turning direction: a proper rotation keeps the sign of the signed area
    u1, u2 = sxy[j] - sxy[i], sxy[l] - sxy[i]
    cross_s = u1[:, 0] * u2[:, 1] - u1[:, 1] * u2[:, 0]
    v1, v2 = mxy[b1] - mxy[a], mxy[b2] - mxy[a]
    cross_m = v1[:, 0] * v2[:, 1] - v1[:, 1] * v2[:, 0]
    height = np.abs(cross_s) / np.maximum(np.maximum(dd[i, s1], dd[i, s2]), 1e-12)
    flat_triangle = height <= 2.0 * prm.distance_tolerance
    keep &= flat_triangle | (np.sign(cross_s) == np.sign(cross_m))
    i, a, s1, s2 = i[keep], a[keep], s1[keep], s2[keep]
    # distinct (slot pair) per candidate
    lo_s, hi_s = np.minimum(s1, s2), np.maximum(s1, s2)
    tri_key = np.unique(((i * M + a) * k + lo_s) * k + hi_s)
    cand = tri_key // (k * k)                              # i * M + a
    counts = np.bincount(cand, minlength=S * M).reshape(S, M)
    return np.ascontiguousarray(counts.T)


def _select(support: NDArray[np.int64], p: MapAssociationParams) -> NDArray[np.bool_]:
    """Candidates with at least ``min_support``, raised until at most ``max_vertices`` remain."""
    keep = support >= p.min_support
    if int(keep.sum()) <= p.max_vertices:
        return keep
    levels = np.bincount(support.reshape(-1))
    at_least = np.cumsum(levels[::-1])[::-1]              # at_least[s] = #(support >= s)
    s = int(np.argmax(at_least <= p.max_vertices)) if (at_least <= p.max_vertices).any() \
        else levels.shape[0]
    return support >= max(s, p.min_support, 1)


def build_map_association_graph(map_features: FeatureSet, scan_features: FeatureSet,
                                params: MapAssociationParams | None = None,
                                *, stats: dict | None = None,
                                deadline: float | None = None) -> AssociationGraph:
    """The association graph of a scan against a map, built sparsely (see the module notes).

    Parameters
    ----------
    map_features : FeatureSet
        ``M`` map points in the map frame (m); lines are ignored. The graph's ``ref`` side.
    scan_features : FeatureSet
        ``S`` scan points in the sensor frame (m). The graph's ``query`` side.
    params : MapAssociationParams, optional
    stats : dict, optional
        Filled with figures: candidates before and after the triangle test, the support level
        used, map pairs, seconds per step; ``"timed_out": "edges"`` when the deadline cut the edges.
    deadline : float, optional
        An instant of :func:`~mcsmatch._deadline.now` (the :class:`MapMatcher`'s share of its time
        limit): the edge join goes in chunks and stops there, and the edges are cut to what the
        CSR assembly can still build in time (as in
        :func:`~mcsmatch.association.build_association_graph`); when the triangle support alone
        overruns it, the graph has its vertices and no edges. The graph is then marked
        ``complete=False`` (a subgraph: every clique of it is a clique of the full graph).

    Returns
    -------
    AssociationGraph
        Vertices ``(map point, scan point)`` sorted by map then scan index (``ref_feature`` and
        ``query_feature``), the same type :func:`mcsmatch.clique.max_clique` takes. With
        ``min_support=0`` it equals :func:`~mcsmatch.association.build_association_graph`
        ``(map_features, scan_features, AssociationParams(use_lines=False))`` on the points.

    Raises
    ------
    TypeError
        For inputs that are not :class:`FeatureSet` / :class:`MapAssociationParams`.
    ResourceLimitError
        When a step would exceed ``association.memory_budget`` (counted before allocating).

    Notes
    -----
    Time ``O(M log M + W_D + T log T + E)``: ``W_D`` map pairs within the scan's longest
    distance (one KD-tree query), ``T`` triangle-join entries, ``E`` edges. Memory
    ``O(M S + W_D + T + E)``, each term checked against the budget first.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> world = rng.uniform(0, 40, (120, 2))
    >>> scan = FeatureSet.from_points(world[:12] - [3.0, 1.0])      # a translated view
    >>> g = build_map_association_graph(FeatureSet.from_points(world), scan)
    >>> g.n_vertices < 120 * 12, bool(np.all(np.isin(np.arange(12) * 13, g.ref_feature * 12
    ...                                                + g.query_feature)))
    (True, True)
    """
    if not isinstance(map_features, FeatureSet) or not isinstance(scan_features, FeatureSet):
        raise TypeError("build_map_association_graph expects two FeatureSet instances")
    p = params if params is not None else MapAssociationParams()
    if not isinstance(p, MapAssociationParams):
        raise TypeError("params must be a MapAssociationParams")
    prm = p.association
    stats = {} if stats is None else stats
    t0 = time.perf_counter()
    M, S = map_features.n_points, scan_features.n_points
    fq = S
    if M * S >= 2**31:
        raise ResourceLimitError(f"{M:,} x {S:,} candidates exceed 2^31 vertex ids")
    _check_budget(f"{M:,} x {S:,} candidate flags", 16.0 * M * S, prm.memory_budget)
    if p.min_support > 0:
        support = triangle_support(map_features, scan_features, p)
        keep = _select(support, p)
        stats["support_level"] = int(support[keep].min()) if keep.any() else None
    else:
        keep = np.ones((M, S), dtype=bool)
    if not prm.allow_edge_point:
        keep &= map_features.point_kinds[:, None] == scan_features.point_kinds[None, :]
    t1 = time.perf_counter()
    ref_feature, query_feature = np.nonzero(keep)
    n_vertices = int(ref_feature.shape[0])
    vid = np.full(M * S, -1, dtype=np.int32)
    vid[ref_feature * fq + query_feature] = np.arange(n_vertices, dtype=np.int32)
    stats.update(candidates=M * S, vertices=n_vertices, support_seconds=t1 - t0)
    us: list[NDArray] = []
    vs: list[NDArray] = []
    complete, join_seconds = True, 0.0
    if expired(deadline):   # the triangle support took the time: vertices without edges
        complete = False
    elif n_vertices >= 2 and S >= 2:
        mxy, sxy = map_features.points, scan_features.points
        qk, ql, dq = _assoc._pairwise_distance(sxy)
        ra, rb, dr = _map_pairs(mxy, _max_partner(float(dq.max(initial=0.0)), prm),
                                prm.memory_budget)
        stats["map_pairs"] = int(ra.shape[0])
        lower, upper = _point_windows(dr, prm)
        n_chunks = 1 if deadline is None else int(min(
            _assoc._MAX_CHUNKS, max(1, ra.shape[0] * max(dq.shape[0], 1) // _EDGE_CHUNK_CELLS)))
        if not _assoc.USE_NATIVE:   # numpy: bounded intermediate arrays
            n_chunks = max(n_chunks, -(-ra.shape[0] // _NUMPY_EDGE_CHUNK))
        tj = time.perf_counter()
        u_, v_, complete = _assoc._point_edge_chunks(
            dr, ra, rb, lower, upper, dq, qk, ql, vid, fq, prm, n_chunks, deadline,
            check=lambda m: _check_budget(f"{m:,} edges", m * BYTES_PER_EDGE,
                                          prm.memory_budget))
        join_seconds = time.perf_counter() - tj
        us.extend(u_)
        vs.extend(v_)
    if deadline is not None:
        us, vs, fits = _assoc._cut_to_deadline(us, vs, join_seconds, deadline)
        complete = complete and fits
    if not complete:
        note_timeout(stats, "edges")
    indptr, indices = _csr_from_edges(n_vertices, us, vs)
    graph = AssociationGraph(n_vertices=n_vertices, ref_feature=ref_feature,
                             query_feature=query_feature, indptr=indptr, indices=indices,
                             n_ref_features=M, n_query_features=S, complete=complete)
    stats.update(edges=graph.n_edges, edge_seconds=time.perf_counter() - t1)
    logger.debug("map association graph: %d map x %d scan points -> %r", M, S, graph)
    return graph


# ----------------------------------------------------------------------------------------------
class MapMatcher(MCSMatcher):
    """The MCS matcher against a map: the sparse graph above, then clique, pose and checks.

    ``MapMatcher(...).match(map_features, scan_features)``: ``ref`` is the map. Not registered
    as a matcher (it needs a map, not a scan, as ``ref``, so the scan-pair commands cannot run
    it). Points only. The clique is at best optimal on the pruned graph, so results are marked
    not optimal unless ``min_support == 0``.

    Parameters
    ----------
    params : MCSParams, optional
    acceptance : AcceptanceParams, optional
    map_params : MapAssociationParams, optional
        Default: the defaults, with ``params``' association tolerances.
    **kwargs
        Fields of :class:`~mcsmatch.matching.mcs.MCSParams` or
        :class:`~mcsmatch.association.AssociationParams`, as for the MCS matcher.
    """

    name: ClassVar[str] = "mcs-map"

    def __init__(self, params: MCSParams | None = None,
                 acceptance: AcceptanceParams | None = None,
                 map_params: MapAssociationParams | None = None, **kwargs: Any) -> None:
        super().__init__(params, acceptance, **kwargs)
        if map_params is None:
            map_params = MapAssociationParams(association=self.params.association)
        elif not isinstance(map_params, MapAssociationParams):
            raise TypeError("map_params must be a MapAssociationParams")
        self.map_params = map_params

    def _warm_up(self) -> None:
        """Nothing to warm beyond the MCS matcher's imports (the map graph has no caches)."""

    def _usable(self, features: FeatureSet) -> int:
        return features.n_points

    def _verification_features(self, features: FeatureSet) -> FeatureSet:
        """The points alone. A match asks for each side twice (the graph, then verification):
        the last two subsets are remembered by identity, so a map with lines is cut once."""
        if features.n_lines == 0:
            return features
        memo = getattr(self, "_points_memo", ())
        for fs, points in memo:
            if fs is features:
                return points
        points = features.points_only()
        self._points_memo = ((features, points),) + tuple(memo[:1])
        return points

    def _graph(self, ref: FeatureSet, query: FeatureSet, t0: float, deadline: float | None,
               stats: dict[str, Any]):
        ref_p = self._verification_features(ref)
        query_p = self._verification_features(query)
        g_stats: dict[str, Any] = {}
        graph = build_map_association_graph(ref_p, query_p, self.map_params, stats=g_stats,
                                            deadline=share(t0, deadline, GRAPH_HARD_SHARE))
        stats["map_graph"] = g_stats
        if not graph.complete:
            note_timeout(stats, "graph")
        return (graph, ref_p, query_p, None, None,
                self.map_params.min_support == 0 and graph.complete)


def match_to_map(scan_features: FeatureSet, map_features: FeatureSet, *,
                 predicted: Pose2D | Any = None, map_params: MapAssociationParams | None = None,
                 **params: Any):
    """Localise a scan in a map: the pose of the scan in the map frame, or a falsy result.

    Parameters
    ----------
    scan_features : FeatureSet
        The scan's points in its sensor frame (m).
    map_features : FeatureSet
        The map's points in the map frame (m), e.g. thousands of landmarks.
    predicted : Pose2D or (x, y, theta), optional
        A prior pose of the scan in the map; the odometry gate then applies.
    map_params : MapAssociationParams, optional
        The sparse graph's parameters.
    **params
        Fields of :class:`~mcsmatch.matching.base.AcceptanceParams` (``d_max``, ``max_nfa``,
        ``min_matches``...), :class:`~mcsmatch.matching.mcs.MCSParams` (``time_limit``...) or
        :class:`~mcsmatch.association.AssociationParams`.

    Returns
    -------
    MatchResult
        ``T_ref_query`` is the scan's pose in the map frame; ``correspondences`` are
        ``[map index, scan index]``. Accepted under the same rules as scan matching (``N``, the
        chance test against the map's density and extent, the gate when ``predicted``).

    Notes
    -----
    Cost: :func:`build_map_association_graph`, one clique search, verification against the
    whole map (``O(M S)``, greedy above 90,000 cells), all within ``time_limit`` (default 1 s):
    the graph's edge join stops at :data:`~mcsmatch.matching.mcs.GRAPH_HARD_SHARE` of it (the
    triangle support, one compiled pass, is read before the join), the clique search at the
    limit; the result is then marked not optimal and ``info["timed_out"]`` says where.
    """
    fields = set(AcceptanceParams.__dataclass_fields__)
    acc = {k: params.pop(k) for k in list(params) if k in fields}
    matcher = MapMatcher(acceptance=AcceptanceParams(**acc), map_params=map_params, **params)
    return matcher.match(map_features, scan_features, predicted=predicted)
