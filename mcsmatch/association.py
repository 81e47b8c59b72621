"""The association (correspondence) graph of two feature sets (§5 of Bailey et al.).

§5 of the paper proposes to match two scans by the *maximal common subgraph* of their feature
graphs, in which the nodes are the point and line features and the edges carry the point-point
distances, the point-line perpendicular distances and the line-line acute angles. The classical
reduction (Barrow and Burstall; Bron and Kerbosch) turns that problem into a maximum clique:

* a **vertex** is a candidate correspondence ``(ref feature, query feature)`` of compatible kinds
  (points with points, lines with lines);
* two vertices ``(i, k)`` and ``(j, l)`` are **adjacent** iff ``i != j``, ``k != l`` and the
  relation between ``i`` and ``j`` in the ref scan agrees, within tolerance, with the relation
  between ``k`` and ``l`` in the query scan.

A clique is then a set of correspondences that is one-to-one and pairwise geometrically
consistent: a common subgraph. :func:`mcsmatch.clique.max_clique` finds the largest one.

Relations (all invariant under rigid motion, so the graph does not depend on the unknown pose):

* point-point: Euclidean distance ``d``; compatible iff ``|d_ref - d_query| <= a + r (d_ref +
  d_query) / 2`` with ``a = distance_tolerance`` and ``r = distance_tolerance_rate`` (the error of a
  laser range-bearing point grows with range, so the tolerance grows with the distance compared);
* point-line: the *signed* perpendicular distance ``rho - p . n`` (line normals point away from
  the sensor that observed the line, see :mod:`mcsmatch.features`); compatible iff the two signed
  distances differ by at most ``point_line_tolerance``;
* line-line, ``line_relation="acute"`` (the paper's §5): the acute angle between the two lines,
  in ``[0, pi/2]``; compatible iff the two acute angles differ by at most ``angle_tolerance``.
* line-line, ``line_relation="oriented"`` (the default, a departure from the paper): the *signed*
  angle from one line's normal to the other's, in ``[-pi, pi)`` (normals point away from the
  observing sensor, so this angle is invariant under rigid motion), compared circularly within
  ``angle_tolerance``; and for nearly parallel pairs (within ``parallel_angle``), also their
  separation (``rho_b - rho_a`` for normals pointing the same way, ``rho_b + rho_a`` for opposite
  ones) within ``line_separation_tolerance``. Why: in a building most walls are parallel or
  perpendicular, so with acute angles every pair of parallel walls matches every other pair and
  the line part of the graph is nearly complete: the clique search slows down by orders of
  magnitude and the lines constrain nothing. Signed angles and separations make line pairs as
  discriminative as point pairs, and they also break the mirror symmetry that unsigned angles
  have.

The graph is built sparsely: the pairwise relations of each scan are computed once
(``O(F^2)``), the query relations are sorted and each ref relation finds its compatible query
relations by binary search (:func:`numpy.searchsorted`); each match of a ref pair with a query
pair gives two edges. The cost is ``O(F_r^2 log F_q + E log E)`` for ``E`` edges, never the
``O((F_r F_q)^2)`` of a dense vertex-pair matrix.
"""

from __future__ import annotations

import functools
import logging
import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._deadline import now
from .errors import ResourceLimitError, ScanError
from .features import FeatureSet

__all__ = ["AssociationParams", "AssociationGraph", "build_association_graph",
           "estimate_association_edges", "association_edge_bound", "pair_indices",
           "BYTES_PER_EDGE"]

#: Peak bytes of construction memory per undirected edge (the window search's int64 index and
#: float64 distance arrays, the two int32 endpoint lists, the 2E int32 sort keys): measured with
#: tracemalloc at 100x100 and 200x200 random points (``benchmarks/bench_matchers.py``), rounded up.
BYTES_PER_EDGE = 64

# above this many point pairs in one scan, its pairs come from a KD-tree limited to the longest
# distance the other scan could match (exact), not from all pairs
_KDTREE_PAIRS = 200_000

logger = logging.getLogger(__name__)

try:   # the compiled helpers of mcsmatch.clique._kernel: the same graph, built 3-5x faster
    from .clique._kernel import csr as _native_csr
    from .clique._kernel import point_edges as _native_point_edges
except ImportError:  # pragma: no cover - no C compiler at install: the numpy code below
    _native_csr = _native_point_edges = None

#: Whether the point-point edge join and the CSR assembly use the compiled helpers (set False to
#: force the numpy code; the tests check that both give the same graph).
USE_NATIVE = _native_point_edges is not None

# Relative slack used to widen the binary-search windows before the exact tolerance test, so
# that the rearranged bounds never lose a pair the exact test accepts (floating-point rounding).
_WINDOW_SLACK = 1e-9


@dataclass(frozen=True, slots=True)
class AssociationParams:
    """Tolerances and switches of the association graph.

    Attributes
    ----------
    distance_tolerance : float
        Absolute part (m) of the tolerance on point-point distances. Default 0.15 m: about
        3-4 sigma of the difference of two distances between points whose coordinates carry
        3 cm of noise each (a well-segmented pole or leg), plus the centroid bias of a cluster
        seen from two viewpoints.
    distance_tolerance_rate : float
        Growth (m per m) of the point-point tolerance with the distances compared (their mean).
        Default 0.01 m/m: bearing errors of about half a degree move a point by ~1 cm per metre.
    point_line_tolerance : float
        Tolerance (m) on signed perpendicular point-line distances. Default 0.15 m, like the
        absolute point-point tolerance (a line fitted to many readings is at least as precise as
        one point).
    angle_tolerance : float
        Tolerance (rad) on line-line acute angles. Default 3 degrees: the normal of a fitted wall
        segment is typically good to about one degree.
    allow_edge_point : bool
        Whether a foreground EDGE may correspond to a foreground POINT. Default True: the kind
        depends on what lies behind the object, which changes with the viewpoint (a column in
        front of a wall is an EDGE from one side and a POINT from another).
    use_lines : bool
        Whether line features become vertices. Default True (the paper's §5 uses points and
        lines); False gives the point-only graph of the triad matcher's features.
    line_relation : {"oriented", "acute"}
        The line-line relation (see the module docstring): ``"acute"`` is the paper's,
        ``"oriented"`` (default) adds the sign of the angle and, for parallel lines, their
        separation.
    parallel_angle : float
        ``"oriented"`` only: pairs whose normals are within this angle (rad) of parallel or
        anti-parallel also compare their separation. Default 10 degrees.
    line_separation_tolerance : float
        ``"oriented"`` only: tolerance (m) on the separation of nearly parallel lines. Default
        0.3 m: twice the point-line tolerance, since the separation of two lines that are not
        exactly parallel changes along them (by about angle x the sensor displacement).
    memory_budget : int
        Bytes the graph's construction may use at its peak (estimated before anything is
        allocated, :func:`estimate_association_edges` x :data:`BYTES_PER_EDGE`). Over it,
        :func:`build_association_graph` raises :class:`~mcsmatch.errors.ResourceLimitError`
        instead of a MemoryError or the OOM killer; the MCS matcher first reduces the features to
        fit. Default 512 MiB: about 8 million edges, six times the 100x100-point graph of the
        benchmarks, and room for a 2D laser computer alongside everything else it runs.
    """

    distance_tolerance: float = 0.15
    distance_tolerance_rate: float = 0.01
    point_line_tolerance: float = 0.15
    angle_tolerance: float = math.radians(3.0)
    allow_edge_point: bool = True
    use_lines: bool = True
    line_relation: str = "oriented"
    parallel_angle: float = math.radians(10.0)
    line_separation_tolerance: float = 0.3
    memory_budget: int = 512 * 2**20

    def __post_init__(self) -> None:
        b = self.memory_budget
        if isinstance(b, bool) or not isinstance(b, (int, np.integer)) or b <= 0:
            raise ValueError(f"AssociationParams.memory_budget must be a positive number of "
                             f"bytes, got {b!r}")
        if self.line_relation not in ("oriented", "acute"):
            raise ValueError("AssociationParams.line_relation must be 'oriented' or 'acute', "
                             f"got {self.line_relation!r}")
        for name in ("distance_tolerance", "distance_tolerance_rate", "point_line_tolerance",
                     "angle_tolerance", "parallel_angle", "line_separation_tolerance"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f"AssociationParams.{name} must be a finite number >= 0, "
                                 f"got {value!r}")
        if self.distance_tolerance_rate >= 1.0:
            raise ValueError("AssociationParams.distance_tolerance_rate must be < 1 m/m")
        if self.angle_tolerance >= math.pi / 2:
            raise ValueError("AssociationParams.angle_tolerance must be < pi/2 rad")


def _readonly(values: ArrayLike, dtype, name: str) -> NDArray:
    arr = np.ascontiguousarray(values, dtype=dtype)
    if arr.ndim != 1:
        raise ScanError(f"AssociationGraph.{name} must be one-dimensional, got shape {arr.shape}")
    if arr.flags.writeable:
        arr = arr.view()          # a read-only view; the caller's array keeps its flags
        arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False, slots=True)
class AssociationGraph:
    """An undirected association graph in CSR form (vertices are candidate correspondences).

    Attributes
    ----------
    n_vertices : int
        ``V``, the number of candidate correspondences.
    ref_feature, query_feature : ndarray of int64, shape (V,)
        Combined feature index (points first, then lines) of each vertex in the ref and the query
        feature set. Vertices are sorted by ``(ref_feature, query_feature)``.
    indptr : ndarray of int64, shape (V + 1,)
        CSR row pointers: the neighbours of ``v`` are ``indices[indptr[v]:indptr[v + 1]]``.
    indices : ndarray of int32, shape (2 E,)
        CSR column indices; the adjacency is symmetric, each row sorted, without self loops.
    n_ref_features, n_query_features : int
        Sizes of the two feature sets the graph was built from (0 when unknown).
    complete : bool
        False when the build stopped at its deadline (:func:`build_association_graph`): the
        graph then holds only some of the edges, so every clique of it is a clique of the full
        graph, but its maximum clique need not be the maximum.

    Notes
    -----
    Vertices sharing a ref feature (or a query feature) are never adjacent, so a clique is a
    one-to-one correspondence set; :attr:`groups` exposes that structure to the clique solvers.
    """

    n_vertices: int
    ref_feature: NDArray[np.int64]
    query_feature: NDArray[np.int64]
    indptr: NDArray[np.int64]
    indices: NDArray[np.int32]
    n_ref_features: int = 0
    n_query_features: int = 0
    complete: bool = True

    def __post_init__(self) -> None:
        n = int(self.n_vertices)
        if n < 0:
            raise ScanError("AssociationGraph.n_vertices must be >= 0")
        object.__setattr__(self, "n_vertices", n)
        ref = _readonly(self.ref_feature, np.int64, "ref_feature")
        qry = _readonly(self.query_feature, np.int64, "query_feature")
        indptr = _readonly(self.indptr, np.int64, "indptr")
        indices = _readonly(self.indices, np.int32 if n < 2**31 else np.int64, "indices")
        if ref.shape != (n,) or qry.shape != (n,):
            raise ScanError(f"AssociationGraph: ref_feature/query_feature must have shape ({n},)")
        if indptr.shape != (n + 1,) or indptr[0] != 0 or indptr[-1] != indices.shape[0]:
            raise ScanError("AssociationGraph: indptr must have shape (V+1,), start at 0 and end "
                            "at len(indices)")
        if indices.size and (indices.min() < 0 or indices.max() >= n):
            raise ScanError("AssociationGraph: indices out of range [0, V)")
        for name, value in (("ref_feature", ref), ("query_feature", qry), ("indptr", indptr),
                            ("indices", indices)):
            object.__setattr__(self, name, value)

    # ------------------------------------------------------------------------------------------
    @property
    def groups(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """``(ref_feature, query_feature)``: vertices sharing a value are mutually non-adjacent."""
        return self.ref_feature, self.query_feature

    @property
    def n_edges(self) -> int:
        """Number of undirected edges ``E``."""
        return int(self.indices.shape[0] // 2)

    @property
    def density(self) -> float:
        """``2 E / (V (V - 1))``, 0.0 for fewer than two vertices."""
        n = self.n_vertices
        return 0.0 if n < 2 else 2.0 * self.n_edges / (n * (n - 1.0))

    @property
    def degree(self) -> NDArray[np.int64]:
        """``(V,)`` vertex degrees."""
        return np.diff(self.indptr)

    def neighbours(self, v: int) -> NDArray[np.int32]:
        """Sorted neighbours of vertex ``v`` (a read-only view)."""
        if not 0 <= v < self.n_vertices:
            raise IndexError(f"vertex {v} out of range [0, {self.n_vertices})")
        return self.indices[self.indptr[v]:self.indptr[v + 1]]

    def correspondences(self, vertices: ArrayLike) -> NDArray[np.int64]:
        """``(K, 2)`` array of ``[ref_feature, query_feature]`` for the given vertex ids."""
        v = np.asarray(vertices, dtype=np.int64).reshape(-1)
        if v.size and (v.min() < 0 or v.max() >= self.n_vertices):
            raise IndexError("vertex ids out of range")
        return np.column_stack([self.ref_feature[v], self.query_feature[v]])

    def edge_list(self) -> NDArray[np.int64]:
        """``(E, 2)`` array of the undirected edges ``(u, v)`` with ``u < v``, sorted."""
        rows = np.repeat(np.arange(self.n_vertices, dtype=np.int64), self.degree)
        cols = self.indices.astype(np.int64)
        keep = rows < cols
        return np.column_stack([rows[keep], cols[keep]])

    def to_networkx(self):
        """The graph as a :class:`networkx.Graph` (nodes ``0..V-1`` with ``ref``/``query`` data)."""
        import networkx as nx

        g = nx.Graph()
        g.add_nodes_from((int(v), {"ref": int(r), "query": int(q)})
                         for v, (r, q) in enumerate(zip(self.ref_feature, self.query_feature)))
        g.add_edges_from(self.edge_list().tolist())
        return g

    def __repr__(self) -> str:
        return (f"AssociationGraph(n_vertices={self.n_vertices}, n_edges={self.n_edges}, "
                f"density={self.density:.4f})")


# ----------------------------------------------------------------------------------------------
def _window_pairs(values_ref: NDArray, values_query: NDArray, lower: NDArray,
                  upper: NDArray) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """All ``(r, q)`` with ``lower[r] <= values_query[q] <= upper[r]`` (sorted search).

    ``O(R log Q + K)`` for ``K`` pairs returned; ``values_ref`` only fixes the length ``R``.
    """
    n_r = values_ref.shape[0]
    if n_r == 0 or values_query.shape[0] == 0:
        return np.empty(0, np.int64), np.empty(0, np.int64)
    order = np.argsort(values_query, kind="stable")
    sorted_q = values_query[order]
    lo = np.searchsorted(sorted_q, lower, side="left")
    hi = np.searchsorted(sorted_q, upper, side="right")
    cnt = np.maximum(hi - lo, 0)
    total = int(cnt.sum())
    if total == 0:
        return np.empty(0, np.int64), np.empty(0, np.int64)
    r = np.repeat(np.arange(n_r, dtype=np.int64), cnt)
    starts = np.cumsum(cnt) - cnt
    pos = np.arange(total, dtype=np.int64) + np.repeat(lo - starts, cnt)
    return r, order[pos]


def _window_count(values_query: NDArray, lower: NDArray, upper: NDArray) -> int:
    """How many pairs :func:`_window_pairs` would return, without building them. O(R log Q)."""
    if lower.shape[0] == 0 or values_query.shape[0] == 0:
        return 0
    sorted_q = np.sort(values_query)
    lo = np.searchsorted(sorted_q, lower, side="left")
    hi = np.searchsorted(sorted_q, upper, side="right")
    return int(np.maximum(hi - lo, 0).sum())


@functools.lru_cache(maxsize=64)
def pair_indices(n: int) -> tuple[NDArray[np.int32], NDArray[np.int32]]:
    """``np.triu_indices(n, 1)`` as read-only int32 arrays, cached: the ``C(n, 2)`` pairs
    ``i < j`` of ``n`` points in row-major order (a scan pair asks for the same few sizes over
    and over; building them was a tenth of a 30x30 match). Shared with the chance test
    (:mod:`mcsmatch.matching.significance`)."""
    i, j = (t.astype(np.int32) for t in np.triu_indices(n, 1))
    i.setflags(write=False)
    j.setflags(write=False)
    return i, j


def _pairwise_distance(xy: NDArray[np.float64], max_distance: float = math.inf
                       ) -> tuple[NDArray, NDArray, NDArray]:
    """Pairs ``(i, j, d_ij)`` with ``i < j`` of a ``(P, 2)`` point array, ``d_ij <= max_distance``.

    All upper-triangle pairs in row-major order when there are few or no bound is given;
    otherwise the pairs a KD-tree finds within ``max_distance`` (the same set, sorted the same
    way), so that a map of thousands of points against a scan never lists its far pairs.
    """
    n = xy.shape[0]
    if n * (n - 1) // 2 > _KDTREE_PAIRS and math.isfinite(max_distance):
        from scipy.spatial import cKDTree

        pairs = cKDTree(xy).query_pairs(max_distance, output_type="ndarray")
        if pairs.shape[0]:
            pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
        i, j = pairs[:, 0].astype(np.int32), pairs[:, 1].astype(np.int32)
    else:
        i, j = pair_indices(n)
    d = np.hypot(xy[j, 0] - xy[i, 0], xy[j, 1] - xy[i, 1])
    if math.isfinite(max_distance):
        keep = d <= max_distance
        if not keep.all():
            i, j, d = i[keep], j[keep], d[keep]
    return i, j, d


def _point_windows(dr: NDArray, params: AssociationParams) -> tuple[NDArray, NDArray]:
    """Bounds on query distances that can match ref distances ``dr`` (slack included)."""
    a, r = params.distance_tolerance, params.distance_tolerance_rate
    # |dr - dq| <= a + r (dr + dq) / 2  <=>  lower(dr) <= dq <= upper(dr)
    lower = (dr * (1.0 - r / 2.0) - a) / (1.0 + r / 2.0)
    upper = (dr * (1.0 + r / 2.0) + a) / (1.0 - r / 2.0)
    slack = _WINDOW_SLACK * (1.0 + np.abs(dr))
    return lower - slack, upper + slack


def _max_partner(d_max_other: float, params: AssociationParams) -> float:
    """The longest distance that can match a distance of at most ``d_max_other`` (exact bound)."""
    a, r = params.distance_tolerance, params.distance_tolerance_rate
    return (d_max_other * (1.0 + r / 2.0) + a) / (1.0 - r / 2.0) * (1 + 1e-9) + 1e-9


def _diameter_bound(xy: NDArray[np.float64]) -> float:
    """An upper bound on the largest pairwise distance (the bounding box's diagonal). O(P)."""
    if xy.shape[0] < 2:
        return 0.0
    w, h = np.ptp(xy, axis=0)
    return float(math.hypot(w, h))


def association_edge_bound(ref: FeatureSet, query: FeatureSet,
                           params: AssociationParams | None = None) -> int:
    """A trivial upper bound on the edges of the association graph, in O(1).

    Every (ref pair, query pair) of points can give two edges, every (ref point-line, query
    point-line) one, every (ref line pair, query line pair) two:
    ``2 C(P_r,2) C(P_q,2) + P_r L_r P_q L_q + 2 C(L_r,2) C(L_q,2)``. It is never below
    :func:`estimate_association_edges`, so when it fits a budget the exact count (O(P^2 log P))
    need not be computed: that is how small problems (30 x 30 features: at most 378,450 edges)
    skip it.

    Examples
    --------
    >>> a = FeatureSet.from_points([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0]])
    >>> association_edge_bound(a, a) >= estimate_association_edges(a, a)
    True
    """
    if params is None:
        params = AssociationParams()
    pr, pq = ref.n_points, query.n_points
    lr, lq = (ref.n_lines, query.n_lines) if params.use_lines else (0, 0)
    pairs = lambda n: n * (n - 1) // 2  # noqa: E731
    return int(2 * pairs(pr) * pairs(pq) + pr * lr * pq * lq + 2 * pairs(lr) * pairs(lq))


def estimate_association_edges(ref: FeatureSet, query: FeatureSet,
                               params: AssociationParams | None = None) -> int:
    """The number of edges :func:`build_association_graph` would create (an upper bound).

    Exact for the point-point part (the same window search, counted rather than listed), an
    upper bound for the point-line and line-line parts. O(P^2 log P + P L log(P L) + L^2):
    milliseconds at 1,000 points, and no more memory than the pair lists of one scan.

    Examples
    --------
    >>> a = FeatureSet.from_points([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0]])
    >>> estimate_association_edges(a, a), build_association_graph(a, a).n_edges
    (6, 6)
    """
    if params is None:
        params = AssociationParams()
    pr, pq = ref.n_points, query.n_points
    lr, lq = (ref.n_lines, query.n_lines) if params.use_lines else (0, 0)
    total = 0
    if pr >= 2 and pq >= 2:
        _, _, dq = _pairwise_distance(query.points,
                                      _max_partner(_diameter_bound(ref.points), params))
        _, _, dr = _pairwise_distance(ref.points, _max_partner(float(dq.max(initial=0.0)),
                                                               params))
        lower, upper = _point_windows(dr, params)
        total += 2 * _window_count(dq, lower, upper)
    if pr and pq and lr and lq:
        sr = (ref.line_rho[None, :] - ref.points @ ref.line_normals.T).reshape(-1)
        sq = (query.line_rho[None, :] - query.points @ query.line_normals.T).reshape(-1)
        tol = params.point_line_tolerance
        total += _window_count(sq, sr - tol - _WINDOW_SLACK * (1 + np.abs(sr)),
                               sr + tol + _WINDOW_SLACK * (1 + np.abs(sr)))
    if lr >= 2 and lq >= 2:
        total += 2 * (lr * (lr - 1) // 2) * (lq * (lq - 1) // 2)
    return int(total)


def _acute_angle(alpha_a: NDArray, alpha_b: NDArray) -> NDArray[np.float64]:
    """Acute angle in ``[0, pi/2]`` between lines of normal angles ``alpha_a``, ``alpha_b``."""
    t = np.abs(np.mod(alpha_a - alpha_b, np.pi))
    return np.minimum(t, np.pi - t)


def _wrap(angle: NDArray) -> NDArray[np.float64]:
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def _oriented_relation(fs: FeatureSet, a: NDArray, c: NDArray, parallel_angle: float
                       ) -> tuple[NDArray, NDArray, NDArray[np.bool_]]:
    """Signed normal angle ``c - a``, separation and near-parallel flag of line pairs ``(a, c)``.

    The separation is ``rho_c - rho_a`` when the normals point the same way and
    ``rho_c + rho_a`` when they are opposite: for exactly parallel lines both are invariant under
    rigid motion (a translation adds ``n . t`` to each ``rho``).
    """
    d = _wrap(fs.line_alpha[c] - fs.line_alpha[a])
    same = np.cos(d) > 0
    sep = np.where(same, fs.line_rho[c] - fs.line_rho[a], fs.line_rho[c] + fs.line_rho[a])
    parallel = np.abs(np.sin(d)) <= math.sin(parallel_angle)
    return d, sep, parallel


def build_association_graph(ref: FeatureSet, query: FeatureSet,
                            params: AssociationParams | None = None, *,
                            n_edges: int | None = None,
                            deadline: float | None = None) -> AssociationGraph:
    """Build the association graph of two feature sets (§5, maximal common subgraph).

    Parameters
    ----------
    ref, query : FeatureSet
        Features of the two scans, each in its own sensor frame (metres, radians).
    params : AssociationParams, optional
        Tolerances and switches; defaults to ``AssociationParams()``.
    n_edges : int, optional
        :func:`estimate_association_edges` of these inputs, or any upper bound of it
        (:func:`association_edge_bound`), when the caller has it already (the MCS matcher sizes
        the graph before building it): the memory-budget check uses it instead of counting
        again. Without it the O(1) bound is tried first and the exact count only when the bound
        does not fit the budget.
    deadline : float, optional
        An instant of :func:`~mcsmatch._deadline.now` (the MCS matcher's hard stop under load). The
        point-point edges are then joined in chunks of contiguous ref pairs (about
        :data:`EDGES_PER_CHUNK` edges each) and the join stops at the deadline; before the CSR
        assembly (which cannot stop midway) the edges are cut to what the time left allows, at
        the rate the join has just shown (:data:`CSR_PER_JOIN`). Either way the graph keeps a
        prefix of the edges (a subgraph: its cliques are cliques of the full graph) and is
        marked ``complete=False``. None (default): one join, every edge.

    Returns
    -------
    AssociationGraph
        ``V`` vertices (compatible feature pairs, sorted by ref then query index) and the edges
        of pairwise-consistent correspondences. Empty feature sets give an empty graph.

    Raises
    ------
    TypeError
        If ``ref``/``query`` are not :class:`FeatureSet` or ``params`` is not
        :class:`AssociationParams`.
    ResourceLimitError
        If building the graph would need more than ``params.memory_budget`` bytes.

    Notes
    -----
    Complexity ``O(P_r^2 log P_q + L_r^2 log L_q + P_r L_r log(P_q L_q) + E log E)`` time (the
    last term is the one sort that makes the CSR rows sorted) and ``O(P_r^2 + P_q^2 + F_r F_q
    + E)`` memory for ``P`` points, ``L`` lines, ``F`` features and ``E`` edges. With random
    points in a 20 m square and the default tolerances the density is about 2.8 %, about
    ``0.014 (P_r P_q)^2`` edges: 1.4 million at 100 x 100 points, built in about 45 ms.

    Examples
    --------
    >>> from mcsmatch.features import FeatureSet
    >>> a = FeatureSet.from_points([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0]])
    >>> g = build_association_graph(a, a)
    >>> g.n_vertices, g.n_edges      # 3 x 3 pairs; each distance matches itself only
    (9, 6)
    """
    if not isinstance(ref, FeatureSet) or not isinstance(query, FeatureSet):
        raise TypeError("build_association_graph expects two FeatureSet instances")
    if params is None:
        params = AssociationParams()
    elif not isinstance(params, AssociationParams):
        raise TypeError("params must be an AssociationParams")

    pr, pq = ref.n_points, query.n_points
    lr, lq = (ref.n_lines, query.n_lines) if params.use_lines else (0, 0)
    fr, fq = ref.n_features, query.n_features
    if n_edges is not None:
        edges = int(n_edges)
    else:
        # the O(1) bound first: when it fits, the exact count cannot exceed the budget either
        edges = association_edge_bound(ref, query, params)
    need = edges * BYTES_PER_EDGE + 16 * fr * fq
    if need > params.memory_budget and n_edges is None:
        edges = estimate_association_edges(ref, query, params)
        need = edges * BYTES_PER_EDGE + 16 * fr * fq
    if need > params.memory_budget:
        raise ResourceLimitError(
            f"the association graph of {fr} x {fq} features would have about {edges:,} edges "
            f"and need about {need / 2**20:,.0f} MiB to build, over the memory budget of "
            f"{params.memory_budget / 2**20:,.0f} MiB (AssociationParams.memory_budget); use "
            "fewer features or a larger budget")

    # ---- vertices: compatible pairs, in (ref, query) order ------------------------------------
    if params.allow_edge_point and fr == pr + lr and fq == pq + lq and (
            (lr == 0 and lq == 0) or (lr == ref.n_lines and lq == query.n_lines
                                      and pr == 0 and pq == 0)):
        # every (ref, query) feature pair is a vertex: the arrays np.nonzero would give
        n_vertices = fr * fq
        ref_feature = np.repeat(np.arange(fr, dtype=np.int64), fq)
        query_feature = np.tile(np.arange(fq, dtype=np.int64), fr)
        vid = np.arange(n_vertices, dtype=np.int32 if n_vertices < 2**31 else np.int64)
        all_points_ok = True
    else:
        kr = ref.point_kinds.astype(np.int64)
        kq = query.point_kinds.astype(np.int64)
        if params.allow_edge_point:
            point_ok = np.ones((pr, pq), dtype=bool)
        else:
            point_ok = kr[:, None] == kq[None, :]
        compat = np.zeros((fr, fq), dtype=bool)
        compat[:pr, :pq] = point_ok
        compat[pr:pr + lr, pq:pq + lq] = True
        ref_feature, query_feature = np.nonzero(compat)
        n_vertices = int(ref_feature.shape[0])
        # flat (fr * fq) lookup table feature pair -> vertex id (-1: incompatible kinds)
        vid = np.full(fr * fq, -1, dtype=np.int32 if n_vertices < 2**31 else np.int64)
        vid[ref_feature * fq + query_feature] = np.arange(n_vertices, dtype=vid.dtype)
        all_points_ok = bool(point_ok.all())
    us: list[NDArray] = []
    vs: list[NDArray] = []
    complete, join_seconds = True, 0.0

    def add_symmetric_matches(ri, rj, qk, ql):
        # a match of ref pair {i, j} with query pair {k, l}: (i,k)-(j,l) and (i,l)-(j,k)
        ri = ri * fq
        rj = rj * fq
        for a, b in ((vid[ri + qk], vid[rj + ql]), (vid[ri + ql], vid[rj + qk])):
            if not all_points_ok:             # some point kinds are incompatible
                ok = (a >= 0) & (b >= 0)
                a, b = a[ok], b[ok]
            us.append(a)
            vs.append(b)

    # ---- point-point distances ----------------------------------------------------------------
    if pr >= 2 and pq >= 2:
        # each scan's pairs only up to the longest distance the other scan can match (exact)
        qk, ql, dq = _pairwise_distance(query.points,
                                        _max_partner(_diameter_bound(ref.points), params))
        ri, rj, dr = _pairwise_distance(ref.points,
                                        _max_partner(float(dq.max(initial=0.0)), params))
        lower, upper = _point_windows(dr, params)
        n_chunks = 1 if deadline is None else int(min(_MAX_CHUNKS, max(1, edges
                                                                         // EDGES_PER_CHUNK)))
        tj = time.perf_counter()
        u_, v_, complete = _point_edge_chunks(dr, ri, rj, lower, upper, dq, qk, ql, vid, fq,
                                              params, n_chunks, deadline)
        join_seconds = time.perf_counter() - tj
        us.extend(u_)
        vs.extend(v_)

    # ---- point-line signed perpendicular distances ---------------------------------------------
    if pr and pq and lr and lq:
        nr = ref.line_normals
        nq = query.line_normals
        sr = (ref.line_rho[None, :] - ref.points @ nr.T).reshape(-1)        # (pr * lr,)
        sq = (query.line_rho[None, :] - query.points @ nq.T).reshape(-1)    # (pq * lq,)
        tol = params.point_line_tolerance
        slack = _WINDOW_SLACK * (1.0 + np.abs(sr))
        a_idx, b_idx = _window_pairs(sr, sq, sr - tol - slack, sr + tol + slack)
        exact = np.abs(sr[a_idx] - sq[b_idx]) <= tol
        a_idx, b_idx = a_idx[exact], b_idx[exact]
        p_i, l_a = np.divmod(a_idx, lr)
        p_k, l_b = np.divmod(b_idx, lq)
        u = vid[p_i * fq + p_k]
        v = vid[(pr + l_a) * fq + pq + l_b]
        ok = (u >= 0) & (v >= 0)
        us.append(u[ok])
        vs.append(v[ok])

    # ---- line-line relations -----------------------------------------------------------------
    if lr >= 2 and lq >= 2:
        la, lc = (t.astype(np.int64) for t in pair_indices(lr))  # np.triu_indices(lr, 1)
        lb, ld = (t.astype(np.int64) for t in pair_indices(lq))
        tol = params.angle_tolerance
        if params.line_relation == "acute":
            tr = _acute_angle(ref.line_alpha[la], ref.line_alpha[lc])
            tq = _acute_angle(query.line_alpha[lb], query.line_alpha[ld])
            a_idx, b_idx = _window_pairs(tr, tq, tr - tol - _WINDOW_SLACK,
                                         tr + tol + _WINDOW_SLACK)
            exact = np.abs(tr[a_idx] - tq[b_idx]) <= tol
            a_idx, b_idx = a_idx[exact], b_idx[exact]
            add_symmetric_matches(pr + la[a_idx], pr + lc[a_idx], pq + lb[b_idx],
                                  pq + ld[b_idx])
        else:
            dr, sep_r, par_r = _oriented_relation(ref, la, lc, params.parallel_angle)
            dq, sep_q, _ = _oriented_relation(query, lb, ld, params.parallel_angle)
            sep_tol = params.line_separation_tolerance
            # straight mapping a->b, c->d compares (dr, sep_r) with (dq, sep_q); the crossed one
            # a->d, c->b with the relation of (d, b): angle -dq, separation -sep_q when the
            # normals point the same way and sep_q when they are opposite
            same_q = np.cos(dq) > 0
            n_q = dq.shape[0]
            for sign_angle, sep_other, qa, qc in (
                    (1.0, sep_q, lb, ld), (-1.0, np.where(same_q, -sep_q, sep_q), ld, lb)):
                # circular window search: the query angles also at +-2 pi
                vals = sign_angle * dq
                ext = np.concatenate([vals, vals + 2.0 * np.pi, vals - 2.0 * np.pi])
                a_idx, b_ext = _window_pairs(dr, ext, dr - tol - _WINDOW_SLACK,
                                             dr + tol + _WINDOW_SLACK)
                b_idx = b_ext % n_q
                ok = np.abs(_wrap(dr[a_idx] - vals[b_idx])) <= tol
                ok &= ~par_r[a_idx] | (np.abs(sep_r[a_idx] - sep_other[b_idx]) <= sep_tol)
                a_idx, b_idx = a_idx[ok], b_idx[ok]
                # an angle within tol of +-pi can be found twice (at v and v +- 2 pi)
                key = np.unique(a_idx * n_q + b_idx)
                a_idx, b_idx = np.divmod(key, n_q)
                us.append(vid[(pr + la[a_idx]) * fq + pq + qa[b_idx]])
                vs.append(vid[(pr + lc[a_idx]) * fq + pq + qc[b_idx]])

    if deadline is not None:
        us, vs, fits = _cut_to_deadline(us, vs, join_seconds, deadline)
        complete = complete and fits
    indptr, indices = _csr_from_edges(n_vertices, us, vs)
    graph = AssociationGraph(n_vertices=n_vertices, ref_feature=ref_feature,
                             query_feature=query_feature, indptr=indptr, indices=indices,
                             n_ref_features=fr, n_query_features=fq, complete=complete)
    logger.debug("association graph: %d x %d features -> %r", fr, fq, graph)
    return graph


def distances_agree(d1: NDArray, d2: NDArray, params: AssociationParams) -> NDArray[np.bool_]:
    """The graph's point-point test ``|d1 - d2| <= a + r (d1 + d2) / 2`` (m; ``a``, ``r``:
    ``params.distance_tolerance``, ``params.distance_tolerance_rate``), elementwise."""
    a, r = params.distance_tolerance, params.distance_tolerance_rate
    return np.abs(d1 - d2) <= a + r * (d1 + d2) / 2.0


#: Point-point edges per chunk of the join under a deadline (about 6-30 ms on a quiet machine):
#: the deadline is read between chunks. Problems under this many edges are one chunk.
EDGES_PER_CHUNK = 1_000_000
_MAX_CHUNKS = 64
#: How much longer the CSR assembly takes than the join of the same edges, for the cut before
#: it: measured 6.0 at 100x100 random points (1.4 M edges), 7.9 at 150x150 (7.0 M), 20 at
#: 200x200 (22 M, beyond the default memory budget) and 0.7 below 0.2 M edges (a scratch
#: timing of the two compiled calls inside ``build_association_graph``, quiet machine). 8 at
#: every size: it over-predicts small graphs, which fit the time left anyway.
CSR_PER_JOIN = 8.0


def _point_edge_chunks(dr, ri, rj, lower, upper, dq, qk, ql, vid, fq,
                       params: AssociationParams, n_chunks: int, deadline: float | None,
                       check=None) -> tuple[list[NDArray], list[NDArray], bool]:
    """The point-point edges of ref pairs ``(ri, rj, dr)`` against query pairs ``(qk, ql, dq)``
    in ``n_chunks`` slices of contiguous ref pairs: ``(us, vs, complete)``, lists of edge end
    arrays, ``complete`` False when ``deadline`` stopped the join after a chunk (the first
    chunk is always joined). Vertex ids ``vid[ref * fq + query]``; edges with a negative id
    are skipped. ``check(m)``, when given, is called with the running edge count before the
    edges of a chunk are allocated (a memory budget may raise there). The compiled join when
    :data:`USE_NATIVE`, else numpy; the same edges either way. O(P_r log P_q + E)."""
    a, r = params.distance_tolerance, params.distance_tolerance_rate
    order = np.argsort(dq, kind="stable")
    dq_s = np.ascontiguousarray(dq[order], np.float64)
    qk_s = np.ascontiguousarray(qk[order], np.int32)
    ql_s = np.ascontiguousarray(ql[order], np.int32)
    native = USE_NATIVE and vid.dtype == np.int32
    if native:
        vid32 = np.ascontiguousarray(vid, np.int32)
    bounds = np.linspace(0, dr.shape[0], n_chunks + 1).astype(np.int64) if n_chunks > 1 \
        else np.array([0, dr.shape[0]])
    us: list[NDArray] = []
    vs: list[NDArray] = []
    m_total = 0
    for c in range(bounds.shape[0] - 1):
        if c and deadline is not None and now() > deadline:
            return us, vs, False
        sl = slice(int(bounds[c]), int(bounds[c + 1]))
        if native:
            args = (np.ascontiguousarray(dr[sl], np.float64),
                    np.ascontiguousarray(ri[sl], np.int32),
                    np.ascontiguousarray(rj[sl], np.int32),
                    np.ascontiguousarray(lower[sl], np.float64),
                    np.ascontiguousarray(upper[sl], np.float64), dq_s, qk_s, ql_s, vid32, int(fq),
                    float(a), float(r))
            m = _native_point_edges(*args, None, None)
            if check is not None:
                check(m_total + m)
            u = np.empty(m, dtype=np.int32)
            v = np.empty(m, dtype=np.int32)
            _native_point_edges(*args, u, v)
            us.append(u)
            vs.append(v)
            m_total += m
            continue
        pr_idx, pq_idx = _window_pairs(dr[sl], dq_s, lower[sl], upper[sl])
        exact = distances_agree(dr[sl][pr_idx], dq_s[pq_idx], params)
        pr_idx, pq_idx = pr_idx[exact], pq_idx[exact]
        i_ = ri[sl][pr_idx].astype(np.int64) * fq
        j_ = rj[sl][pr_idx].astype(np.int64) * fq
        k_, l_ = qk_s[pq_idx], ql_s[pq_idx]
        for x, y in ((vid[i_ + k_], vid[j_ + l_]), (vid[i_ + l_], vid[j_ + k_])):
            ok = (x >= 0) & (y >= 0)
            if not ok.all():
                x, y = x[ok], y[ok]
            if check is not None:
                check(m_total + x.shape[0])
            us.append(x)
            vs.append(y)
            m_total += x.shape[0]
    return us, vs, True


def _cut_to_deadline(us: list[NDArray], vs: list[NDArray], join_seconds: float,
                     deadline: float) -> tuple[list[NDArray], list[NDArray], bool]:
    """Keep the prefix of the edge lists that the CSR assembly can build before ``deadline``
    (predicted at :data:`CSR_PER_JOIN` times the join's own rate): ``(us, vs, all kept)``.

    Graphs under :data:`EDGES_PER_CHUNK` edges are never cut: their CSR takes milliseconds,
    while the join's time, which the prediction scales, is then mostly fixed costs and, on a
    loaded machine, preemption (a 5,000-edge graph of a 1 s match was cut once, measured)."""
    m = sum(u.shape[0] for u in us)
    if m < EDGES_PER_CHUNK:
        return us, vs, True
    left = deadline - now()
    predicted = CSR_PER_JOIN * join_seconds
    if predicted <= left:
        return us, vs, True
    keep = int(m * max(left, 0.0) / predicted)
    cut_u: list[NDArray] = []
    cut_v: list[NDArray] = []
    for u, v in zip(us, vs, strict=True):
        if keep <= 0:
            break
        cut_u.append(u[:keep])
        cut_v.append(v[:keep])
        keep -= u.shape[0]
    return cut_u, cut_v, False


def _csr_from_edges(n: int, us: list[NDArray], vs: list[NDArray]
                    ) -> tuple[NDArray[np.int64], NDArray]:
    """Symmetric, row-sorted CSR arrays from undirected edge lists (each edge once, ``u != v``).

    One sort of ``2 E`` keys ``u * V + v``: ``O(E log E)``. The keys are int32 when ``V^2 <
    2^31`` (``V <= 46,340``): half the memory traffic of int64 keys, and the row offsets are
    subtracted in place instead of masked out (measured 2.2x faster than int64 keys on the 2.7
    million keys of a 100x100 graph).
    """
    if not us or sum(len(u) for u in us) == 0:
        return np.zeros(n + 1, dtype=np.int64), np.empty(0, dtype=np.int32)
    if USE_NATIVE and n < 2**31:
        # counting sort by row, then each (short) row sorted: O(E + V), the same arrays
        u = np.concatenate(us).astype(np.int32, copy=False) if len(us) > 1 else \
            np.ascontiguousarray(us[0], dtype=np.int32)
        v = np.concatenate(vs).astype(np.int32, copy=False) if len(vs) > 1 else \
            np.ascontiguousarray(vs[0], dtype=np.int32)
        indptr = np.empty(n + 1, dtype=np.int64)
        indices = np.empty(2 * u.shape[0], dtype=np.int32)
        _native_csr(n, u, v, indptr, indices)
        return indptr, indices
    if n * n < 2**31:
        u = np.concatenate(us).astype(np.int32, copy=False)
        v = np.concatenate(vs).astype(np.int32, copy=False)
        m = u.shape[0]
        keys = np.empty(2 * m, dtype=np.int32)
        np.multiply(u, np.int32(n), out=keys[:m])
        keys[:m] += v
        np.multiply(v, np.int32(n), out=keys[m:])
        keys[m:] += u
        keys.sort()
        row_start = np.arange(n + 1, dtype=np.int32) * np.int32(n)   # n * n < 2^31: no overflow
        indptr = np.searchsorted(keys, row_start).astype(np.int64)
        keys -= np.repeat(row_start[:-1], np.diff(indptr))
        return indptr, keys
    u = np.concatenate(us).astype(np.int64)
    v = np.concatenate(vs).astype(np.int64)
    m = u.shape[0]
    keys = np.empty(2 * m, dtype=np.int64)
    np.left_shift(u, 32, out=keys[:m])
    keys[:m] |= v
    np.left_shift(v, 32, out=keys[m:])
    keys[m:] |= u
    keys.sort()
    indices = (keys & 0xFFFFFFFF).astype(np.int32 if n < 2**31 else np.int64)
    bounds = np.arange(n + 1, dtype=np.int64) << 32
    indptr = np.searchsorted(keys, bounds).astype(np.int64)
    return indptr, indices
