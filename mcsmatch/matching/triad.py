"""The exhaustive triad matcher of §4 (Bailey et al. 2000), the paper's baseline.

Triad list generation (§4): every combination of three point features ``{i, j, k}`` of a scan,
labelled so that the sides are in ascending order ``D_ij <= D_ik <= D_jk``, with the angle
``∠jik`` at the vertex opposite the longest side. The angle is kept **signed** (from ``i->j`` to
``i->k``, counter-clockwise positive): the side lengths alone cannot tell a triangle from its mirror
image, and the sign of that angle is what rejects mirror-image matches, as the paper intends.

Triad matching (§4): every query triad is compared with every map (ref) triad; a pair matches when
all three sides agree within ``distance_tolerance`` and the signed angles within
``angle_tolerance``. Each match maps query ``{i, j, k}`` to ref ``{m, n, o}`` and increments the
vote matrix ``M`` at ``(i, m), (j, n), (k, o)``. The three strongest mappings give the pose, which
is verified by nearest neighbours (shared with the MCS matcher, :mod:`mcsmatch.matching.base`).

"Exhaustive" is about the result: every pair of triads within tolerance is found, but not by a
Python loop over triad pairs. The ref triads' sorted sides go into a KD-tree (Chebyshev metric,
radius = the distance tolerance), so that all pairs within the box are found in
O(T log T + matches) after the O(N^3) triad generation. When two sides of a triangle are within
tolerance of each other their order is ambiguous under noise; such triads are entered once per
admissible labelling, so that a noisy swap does not lose the match.

Departures from the paper, each a parameter: the pose is refitted to all verified pairs (the paper
uses the three mappings only); the top three mappings are taken greedily with distinct rows and
columns and several such triples are tried (``n_candidates``), the best verified one kept.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from .._deadline import Chunks, note_timeout, now, share
from ..features import FeatureSet
from ..pose import fit_rigid_transform
from .base import AcceptanceParams, BaseMatcher, Candidates, Hypothesis
from .registry import register_matcher

__all__ = ["TriadParams", "TriadMatcher", "triad_list", "match_triads", "match_triads_bruteforce",
           "count_triad_matches", "TRIADS_PER_SECOND", "TRIAD_MATCHES_PER_SECOND",
           "TRIAD_COUNT_SHARE", "TRIAD_CHUNK"]

#: Triads (of both scans) generated and matched per second, for the time budget: about 250,000
#: measured at 80 points on a quiet machine (82,160 triads per scan, ~0.3 s per match, ties
#: included); 100,000 leaves room for a loaded machine.
TRIADS_PER_SECOND = 100_000
#: Matching triad pairs listed, voted and posed per second: about 2 million measured on a quiet
#: machine; 500,000 for a loaded one. A quarter of the time left goes to them.
TRIAD_MATCHES_PER_SECOND = 500_000
#: Share of the time limit after which the counting of triad matches stops (the hard stop on a
#: machine slower than the rates above): the points are then halved and counted again until the
#: limit. 0.75: on a quiet machine the counting of the sized problem takes up to about half the
#: limit (0.47 s of a 1 s limit at 1,000 points: three counts, the first of 2 million matches at
#: 53 points), so it stops there only when the machine runs at two thirds of that speed or less.
TRIAD_COUNT_SHARE = 0.75
#: Query triads in the first chunk of the counting and the matching under a deadline (then
#: sized by time to about 10 ms each, :class:`~mcsmatch._deadline.Chunks`; the deadline is read
#: between chunks; triples to list: four times this). Without a deadline: one chunk.
TRIAD_CHUNK = 1024
#: Every this-many-th query triad is counted first to estimate the matches (one KD-tree count,
#: a sixteenth of the full one); when the estimate is under half the budget the matches are
#: listed at once, counted as they are listed (:func:`_match_within`), instead of counted and
#: then listed: the exact count was about half of the matcher's time at 30 features a scan
#: (cProfile, 24 matches: 0.67 of 1.54 s). The listing then shares the counting's deadline
#: (:data:`TRIAD_COUNT_SHARE` of the limit): past it, the points are halved as for the count.
TRIAD_SAMPLE_STEP = 16

# the six labellings of a triangle's vertices, as permutations of (a, b, c)
_PERMS = np.array(list(itertools.permutations(range(3))), dtype=np.int64)


@dataclass(frozen=True, slots=True)
class TriadParams:
    """Parameters of the triad matcher.

    Attributes
    ----------
    distance_tolerance : float
        Side lengths of two triads match within this (m). The paper gives no value; 0.15 m is
        about 3.5 sigma of the difference of two distances with 0.03 m point noise.
    angle_tolerance : float
        Signed angles ``∠jik`` match within this (rad).
    max_features : int or None
        Use at most this many point features per scan (the nearest ones); ``None`` uses all.
        C(N, 3) grows as N^3: 80 features make 82,160 triads.
    n_candidates : int
        Number of top-three mapping sets tried (1 = the paper's single choice).
    time_limit : float or None
        Seconds for the search and verification (after feature extraction). The paper has no
        limit; without one, 150 points took 8.6 s and 200 a MemoryError. The problem is sized
        beforehand, from fixed rates so that the same input gives the same answer on a quiet
        machine: only the points nearest the sensor are used, as many as give at most
        :data:`TRIADS_PER_SECOND` x 0.5 x the limit triads, and ``stats["reduced"]`` says so.
        A hard stop then holds the limit on a loaded machine (issue 10): the listing of triads
        and the counting of their matches stop at :data:`TRIAD_COUNT_SHARE` of the limit (the
        points are halved and listed and counted again, until the limit; a second stop gives
        no candidate), the matching of triads at the limit, chunk by chunk
        (:data:`TRIAD_CHUNK`), with the votes of the triads matched so far; verification
        checks every hypothesis after the first only before the limit. ``stats["timed_out"]``
        says which step stopped, and the result is not optimal. Default 1.0 s, as for the MCS
        matcher; ``None``: unbounded (memory still is).
    max_triad_matches : int
        Memory budget: at most this many matching triad pairs (counted before they are listed,
        ``cKDTree.count_neighbors``); over it, or over what a quarter of the time left allows at
        :data:`TRIAD_MATCHES_PER_SECOND`, the points are reduced further. Default 5 million
        (about 250 MB at the peak: 30 identical points made 10^8 and a MemoryError).
    """

    distance_tolerance: float = 0.15
    angle_tolerance: float = 0.1
    max_features: int | None = None
    n_candidates: int = 3
    time_limit: float | None = 1.0
    max_triad_matches: int = 5_000_000

    def __post_init__(self) -> None:
        if not (self.distance_tolerance > 0 and self.angle_tolerance > 0):
            raise ValueError("triad tolerances must be positive")
        if self.n_candidates < 1:
            raise ValueError("n_candidates must be at least 1")
        if self.max_features is not None and self.max_features < 3:
            raise ValueError("max_features must be at least 3 (or None for all)")
        if self.time_limit is not None and not self.time_limit > 0:
            raise ValueError(f"time_limit must be positive (or None), got {self.time_limit!r}")
        if not self.max_triad_matches >= 1:
            raise ValueError(f"max_triad_matches must be >= 1, got {self.max_triad_matches!r}")


@dataclass(frozen=True, eq=False, slots=True)
class TriadList:
    """All triads of one scan (§4 "triad list generation").

    Attributes
    ----------
    vertices : ndarray, shape (T, 3)
        Feature indices ``(i, j, k)`` labelled so that ``sides`` ascend.
    sides : ndarray, shape (T, 3)
        ``(D_ij, D_ik, D_jk)`` in metres, ascending.
    angle : ndarray, shape (T,)
        Signed angle ``∠jik`` (rad), from ``i->j`` to ``i->k``.
    """

    vertices: NDArray[np.int64]
    sides: NDArray[np.float64]
    angle: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.vertices.shape[0])


def _combinations3(n: int) -> NDArray[np.int64]:
    """All ``i < j < k`` index triples of ``range(n)``, shape ``(C(n,3), 3)``, lexicographic."""
    i, j, k = np.nonzero(np.triu(np.ones((n, n), bool), 1)[:, :, None]
                         & np.triu(np.ones((n, n), bool), 1)[None, :, :])
    return np.column_stack([i, j, k]).astype(np.int64)


def triad_list(points: NDArray[np.float64], *, tie_tolerance: float = 0.0) -> TriadList:
    """Build the triad list of a point set, sorted by the shortest side (§4).

    Parameters
    ----------
    points : ndarray, shape (N, 2)
    tie_tolerance : float
        When two sides differ by at most this, the triad is also listed under each other
        labelling whose sides ascend within the tolerance (so that a noisy swap of nearly equal
        sides still matches). 0 lists each triad once, under its exact labelling.

    Complexity: O(N^3) time and memory (C(N, 3) triads).
    """
    return _triad_list(points, tie_tolerance, None)[0]


def _labellings(pts: NDArray[np.float64], combos: NDArray[np.int64], tie_tolerance: float
                ) -> list[NDArray[np.int64]]:
    """The canonical labelling of each combo, then (with ties) each tied labelling per perm."""
    # side opposite each vertex of the combo (a, b, c): |bc|, |ac|, |ab|
    pa, pb, pc = pts[combos[:, 0]], pts[combos[:, 1]], pts[combos[:, 2]]
    opposite = np.column_stack([np.hypot(*(pc - pb).T), np.hypot(*(pc - pa).T),
                                np.hypot(*(pb - pa).T)])
    # ascending sides are opposite (k, j, i): D_ij is opposite k, D_ik opposite j, D_jk opposite i
    order = np.argsort(opposite, axis=1, kind="stable")
    kji = np.take_along_axis(combos, order, axis=1)
    vertices = [kji[:, ::-1]]
    if tie_tolerance > 0:
        srt = np.take_along_axis(opposite, order, axis=1)
        tie = (srt[:, 1] - srt[:, 0] <= tie_tolerance) | (srt[:, 2] - srt[:, 1] <= tie_tolerance)
        t_combos, t_opp = combos[tie], opposite[tie]
        for perm in _PERMS:
            # labelling (i, j, k) = combo[perm]: D_ij = opp[k], D_ik = opp[j], D_jk = opp[i]
            d_ij, d_ik, d_jk = t_opp[:, perm[2]], t_opp[:, perm[1]], t_opp[:, perm[0]]
            ok = (d_ij <= d_ik + tie_tolerance) & (d_ik <= d_jk + tie_tolerance)
            cand = t_combos[:, perm][ok]
            canonical = kji[tie][ok][:, ::-1]
            vertices.append(cand[np.any(cand != canonical, axis=1)])
    return vertices


def _triad_list(points: NDArray[np.float64], tie_tolerance: float, deadline: float | None
                ) -> tuple[TriadList, bool]:
    """``(triad_list(...), complete)``: with a ``deadline``, the triples are labelled in chunks
    (:class:`~mcsmatch._deadline.Chunks`) and past it the listing stops (``complete`` False,
    an empty list)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    n = pts.shape[0]
    if n < 3:
        return TriadList(np.empty((0, 3), np.int64), np.empty((0, 3)), np.empty(0)), True
    parts: list[list[NDArray[np.int64]]] = []
    if deadline is None or math.comb(n, 3) <= 4 * TRIAD_CHUNK:
        parts.append(_labellings(pts, _combinations3(n), tie_tolerance))
        complete = True
    else:
        # the triples by blocks of their first two indices (lexicographic, as _combinations3
        # lists them), never all at once: C(n, 3) index triples alone outgrow a loaded second
        pi, pj = np.triu_indices(n, 1)
        chunks = Chunks(pi.shape[0], deadline, first=64)
        for p0, p1 in chunks:
            i, j = pi[p0:p1], pj[p0:p1]
            cnt = n - 1 - j
            kk = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt) \
                + np.repeat(j + 1, cnt)
            combos = np.column_stack([np.repeat(i, cnt), np.repeat(j, cnt), kk]).astype(np.int64)
            parts.append(_labellings(pts, combos, tie_tolerance))
        complete = chunks.complete
    if not complete:   # the caller cannot use part of a list: no time spent on its sides
        return TriadList(np.empty((0, 3), np.int64), np.empty((0, 3)), np.empty(0)), False
    # every chunk's canonical labellings first, then each perm's: the order of one pass
    v = np.concatenate([part[slot] for slot in range(len(parts[0])) for part in parts])
    a, b, c = pts[v[:, 0]], pts[v[:, 1]], pts[v[:, 2]]
    u, w = b - a, c - a
    sides = np.column_stack([np.hypot(*u.T), np.hypot(*w.T), np.hypot(*(c - b).T)])
    angle = np.arctan2(u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0], np.sum(u * w, axis=1))
    by_shortest = np.argsort(sides[:, 0], kind="stable")
    return TriadList(v[by_shortest], sides[by_shortest], angle[by_shortest]), complete


def match_triads(ref: TriadList, query: TriadList, params: TriadParams, *,
                 deadline: float | None = None) -> NDArray[np.int64]:
    """Every pair (ref triad, query triad) within tolerance, as ``(P, 2)`` triad indices.

    All three sides within ``distance_tolerance`` (a KD-tree in the Chebyshev metric over the
    sides) and the signed angles within ``angle_tolerance``. Complexity O(T log T + P). With
    a ``deadline`` (an instant of :func:`~mcsmatch._deadline.now`) the query triads are taken
    in chunks sized to about 10 ms each (:class:`~mcsmatch._deadline.Chunks`, from
    :data:`TRIAD_CHUNK`) and only the pairs of the chunks started before it are returned.
    """
    return _match_triads(ref, query, params, deadline)[0]


def _match_triads(ref: TriadList, query: TriadList, params: TriadParams,
                  deadline: float | None) -> tuple[NDArray[np.int64], bool]:
    """:func:`match_triads` and whether every chunk was done (False: stopped at ``deadline``)."""
    if len(ref) == 0 or len(query) == 0:
        return np.empty((0, 2), dtype=np.int64), True
    tree_r = cKDTree(ref.sides)
    parts = []
    chunks = Chunks(len(query), deadline, first=TRIAD_CHUNK)
    for c0, c1 in chunks:
        found = tree_r.sparse_distance_matrix(cKDTree(query.sides[c0:c1]),
                                              params.distance_tolerance, p=np.inf,
                                              output_type="ndarray")
        if found.size == 0:
            continue
        r_idx, q_idx = found["i"].astype(np.int64), found["j"].astype(np.int64) + c0
        dang = np.abs(np.angle(np.exp(1j * (ref.angle[r_idx] - query.angle[q_idx]))))
        keep = dang <= params.angle_tolerance
        parts.append(np.column_stack([r_idx[keep], q_idx[keep]]))
    if not parts:
        return np.empty((0, 2), dtype=np.int64), chunks.complete
    return (parts[0] if len(parts) == 1 else np.concatenate(parts)), chunks.complete


def _match_within(ref: TriadList, query: TriadList, params: TriadParams,
                  deadline: float | None, max_pairs: int
                  ) -> tuple[NDArray[np.int64] | None, int, bool]:
    """``(pairs, n_pairs, complete)``: the triad matches if there are at most ``max_pairs``
    pairs agreeing on their sides, else ``None`` with their exact count.

    The same pairs and the same count as :func:`_match_triads` and
    :func:`_count_triad_matches` (``n_pairs`` counts the side agreements, before the angle
    test), in one pass when a sampled count (every :data:`TRIAD_SAMPLE_STEP`-th query triad)
    predicts few: the listing stops as soon as its side agreements pass ``max_pairs`` and the
    rest is only counted. What it returns depends on the data alone, never on the chunks;
    ``complete`` False: stopped at ``deadline``.
    """
    if len(ref) == 0 or len(query) == 0:
        return np.empty((0, 2), dtype=np.int64), 0, True
    tol = params.distance_tolerance
    tree_r = cKDTree(ref.sides)
    sampled = int(tree_r.count_neighbors(cKDTree(query.sides[::TRIAD_SAMPLE_STEP]), tol,
                                         p=np.inf))
    if sampled * TRIAD_SAMPLE_STEP > max_pairs / 2:
        n_pairs, complete = _count_triad_matches(ref, query, params, deadline, tree_r)
        return None, n_pairs, complete
    parts, n_pairs = [], 0
    chunks = Chunks(len(query), deadline, first=TRIAD_CHUNK)
    for c0, c1 in chunks:
        found = tree_r.sparse_distance_matrix(cKDTree(query.sides[c0:c1]), tol, p=np.inf,
                                              output_type="ndarray")
        n_pairs += found.size
        if n_pairs > max_pairs:  # more than predicted: count the rest, list nothing
            rest, complete = _count_triad_matches(ref, query, params, deadline, tree_r,
                                                  start=c1)
            return None, n_pairs + rest, chunks.complete and complete
        if found.size:
            r_idx, q_idx = found["i"].astype(np.int64), found["j"].astype(np.int64) + c0
            dang = np.abs(np.angle(np.exp(1j * (ref.angle[r_idx] - query.angle[q_idx]))))
            keep = dang <= params.angle_tolerance
            parts.append(np.column_stack([r_idx[keep], q_idx[keep]]))
    pairs = (np.concatenate(parts) if len(parts) > 1 else parts[0] if parts
             else np.empty((0, 2), dtype=np.int64))
    return pairs, n_pairs, chunks.complete


def count_triad_matches(ref: TriadList, query: TriadList, params: TriadParams) -> int:
    """How many triad pairs have all three sides within tolerance (an upper bound on
    :func:`match_triads`, which also checks the angle), without listing them. O(T log T)."""
    return _count_triad_matches(ref, query, params, None)[0]


def _count_triad_matches(ref: TriadList, query: TriadList, params: TriadParams,
                         deadline: float | None, tree_r: cKDTree | None = None, *,
                         start: int = 0) -> tuple[int, bool]:
    """``(count, complete)`` of :func:`count_triad_matches`, chunk by chunk of the query
    triads from ``start``; at ``deadline`` it stops (``complete`` False) with the count of the
    chunks done. ``tree_r``: the KD-tree of ``ref.sides``, if the caller has it."""
    sides = query.sides[start:]
    if len(ref) == 0 or len(sides) == 0:
        return 0, True
    tree_r = cKDTree(ref.sides) if tree_r is None else tree_r
    total = 0
    chunks = Chunks(len(sides), deadline, first=TRIAD_CHUNK)
    for c0, c1 in chunks:
        total += int(tree_r.count_neighbors(cKDTree(sides[c0:c1]),
                                            params.distance_tolerance, p=np.inf))
    return total, chunks.complete


def match_triads_bruteforce(ref: TriadList, query: TriadList,
                            params: TriadParams) -> NDArray[np.int64]:
    """Reference implementation of :func:`match_triads`: an explicit double loop (tests only)."""
    out = []
    for qi in range(len(query)):
        for ri in range(len(ref)):
            if np.all(np.abs(ref.sides[ri] - query.sides[qi]) <= params.distance_tolerance):
                d = abs(math.remainder(ref.angle[ri] - query.angle[qi], 2 * math.pi))
                if d <= params.angle_tolerance:
                    out.append((ri, qi))
    return np.array(out, dtype=np.int64).reshape(-1, 2)


def vote_matrix(ref: TriadList, query: TriadList, pairs: NDArray[np.int64],
                n_ref: int, n_query: int) -> NDArray[np.int64]:
    """The vote matrix ``M`` of §4, shape ``(n_query, n_ref)``: query feature x ref feature.

    A labelling entered twice for a tie votes once per matched labelling pair.
    """
    M = np.zeros((n_query, n_ref), dtype=np.int64)
    if pairs.size:
        qv = query.vertices[pairs[:, 1]]
        rv = ref.vertices[pairs[:, 0]]
        np.add.at(M, (qv.reshape(-1), rv.reshape(-1)), 1)
    return M


def strongest_mappings(M: NDArray[np.int64], count: int = 3,
                       skip: int = 0) -> NDArray[np.int64]:
    """The ``count`` strongest mappings of ``M`` with distinct rows and columns (greedy).

    Returns ``(count, 2)`` ``[query, ref]`` pairs (fewer if ``M`` runs out of votes). ``skip``
    drops the first ``skip`` of the greedy sequence's candidates for the third mapping, to form
    alternative triples.
    """
    order = np.argsort(-M, axis=None, kind="stable")
    rows, cols = np.unravel_index(order, M.shape)
    used_r: set[int] = set()
    used_c: set[int] = set()
    out: list[tuple[int, int]] = []
    skipped = 0
    for r, c in zip(rows.tolist(), cols.tolist()):
        if M[r, c] == 0:
            break
        if r in used_r or c in used_c:
            continue
        if len(out) == count - 1 and skipped < skip:
            skipped += 1
            continue
        out.append((r, c))
        used_r.add(r)
        used_c.add(c)
        if len(out) == count:
            break
    return np.array(out, dtype=np.int64).reshape(-1, 2)


@register_matcher("triad")
class TriadMatcher(BaseMatcher):
    """The exhaustive triad matcher of §4 (point features only, as in the paper).

    Parameters
    ----------
    params : TriadParams, optional
    acceptance : AcceptanceParams, optional
        Verification (``d_max``) and acceptance (``N``, the odometry gate).

    Examples
    --------
    >>> from mcsmatch.synthetic import random_scene
    >>> scene = random_scene(20, outlier_ratio=0.25, rng=3)
    >>> result = TriadMatcher().match(scene.ref, scene.query)
    >>> bool(result), result.n_matched >= 12, result.T_ref_query.isclose(
    ...     scene.T_ref_query, atol=0.1, atol_theta=0.02)
    (True, True, True)
    """

    name: ClassVar[str] = "triad"

    def __init__(self, params: TriadParams | None = None,
                 acceptance: AcceptanceParams | None = None, **kwargs: Any) -> None:
        super().__init__(acceptance)
        self.params = params or TriadParams(**kwargs)

    def _usable(self, features: FeatureSet) -> int:
        return features.n_points

    def _verification_features(self, features: FeatureSet) -> FeatureSet:
        return features.points_only()

    @property
    def time_limit(self) -> float | None:
        return self.params.time_limit

    def _select(self, features: FeatureSet, cap: int | None = None) -> NDArray[np.int64]:
        n = features.n_points
        caps = [c for c in (self.params.max_features, cap) if c is not None]
        cap = min(caps) if caps else None
        if cap is None or n <= cap:
            return np.arange(n)
        return np.sort(np.argsort(np.hypot(*features.points.T), kind="stable")[:cap])

    def _time_cap(self, n_ref: int, n_query: int, deadline: float | None) -> int | None:
        """The most points per scan whose triads fit half the time left (None: no cap)."""
        if deadline is None:
            return None
        budget = 0.5 * max(deadline - now(), 0.0) * TRIADS_PER_SECOND
        n = max(n_ref, n_query)
        if 2 * math.comb(n, 3) <= budget:
            return None
        k = 3
        while k < n and 2 * math.comb(k + 1, 3) <= budget:
            k += 1
        return k

    def candidates(self, ref: FeatureSet, query: FeatureSet, *,
                   deadline: float | None = None) -> Candidates:
        """Up to ``n_candidates`` poses from the three strongest triad mappings (§4).

        Each hypothesis carries its three mappings as ``[ref, query]`` point indices and, as
        ``support``, the votes of the weakest of the three. The search is exhaustive
        (``optimal`` True).
        """
        p = self.params
        t0, start = time.perf_counter(), now()  # timings; the deadline's clock
        stats: dict[str, Any] = {}
        cap = self._time_cap(ref.n_points, query.n_points, deadline)
        max_pairs = p.max_triad_matches
        if deadline is not None:
            max_pairs = min(max_pairs, int(0.25 * max(deadline - start, 0.0)
                                           * TRIAD_MATCHES_PER_SECOND))
        # the hard stop (issue 10): the sizing above is deterministic, from fixed rates; on a
        # loaded machine the counting stops at TRIAD_COUNT_SHARE of the limit, the matching at it
        count_deadline = share(start, deadline, TRIAD_COUNT_SHARE)
        while True:
            ref_sel, query_sel = self._select(ref, cap), self._select(query, cap)
            ref_pts, query_pts = ref.points[ref_sel], query.points[query_sel]
            tri_r, listed_r = _triad_list(ref_pts, p.distance_tolerance, count_deadline)
            tri_q, listed_q = _triad_list(query_pts, 0.0, count_deadline)
            pairs, n_pairs, counted = (_match_within(tri_r, tri_q, p, count_deadline, max_pairs)
                                       if listed_r and listed_q else (None, 0, False))
            k = max(len(ref_sel), len(query_sel))
            if not counted:
                # the machine is slower than the planned rate: halve the points (a 64th of the
                # matches, k^6) and count again, now until the limit itself; a second timeout
                # gives no candidate
                note_timeout(stats, "triad listing and counting")
                if count_deadline == deadline or k <= 3:
                    if len(ref_sel) < ref.n_points or len(query_sel) < query.n_points:
                        stats["reduced"] = (f"{ref.n_points}x{query.n_points} points -> "
                                            f"{len(ref_sel)}x{len(query_sel)} nearest, then "
                                            "out of time")
                    return Candidates((), optimal=False, stats=stats,
                                      timings={"triads": time.perf_counter() - t0})
                count_deadline = deadline
                cap = max(3, min(k - 1, k // 2))
                continue
            if n_pairs <= max_pairs or k <= 3:
                break
            # matches grow as k^6: shrink to the budget, by at least one point
            cap = max(3, min(k - 1, int(k * (0.9 * max(max_pairs, 1) / n_pairs) ** (1 / 6))))
        if cap is not None and (len(ref_sel) < ref.n_points or len(query_sel) < query.n_points):
            stats["reduced"] = (f"{ref.n_points}x{query.n_points} points -> "
                                f"{len(ref_sel)}x{len(query_sel)} nearest to fit the time/memory "
                                "budget")
        t1 = time.perf_counter()
        if n_pairs > max_pairs:  # three points each still too many: identical points
            stats["reduced"] = f"{n_pairs:,} triad matches even at 3 points: degenerate input"
            return Candidates((), optimal=False, timings={"triads": t1 - t0}, stats=stats)
        matched = pairs is not None  # listed while counting (few matches), else list them now
        if not matched:
            pairs, matched = _match_triads(tri_r, tri_q, p, deadline)
        if not matched:
            note_timeout(stats, "triad matching")
        t2 = time.perf_counter()
        M = vote_matrix(tri_r, tri_q, pairs, len(ref_pts), len(query_pts))
        hypotheses: list[Hypothesis] = []
        for k in range(p.n_candidates):
            maps = strongest_mappings(M, 3, skip=k)
            if maps.shape[0] < 3:
                break
            T = fit_rigid_transform(ref_pts[maps[:, 1]], query_pts[maps[:, 0]])
            if T is not None:
                corr = np.column_stack([ref_sel[maps[:, 1]], query_sel[maps[:, 0]]])
                hypotheses.append(Hypothesis(T, corr, int(M[maps[:, 0], maps[:, 1]].min())))
        t3 = time.perf_counter()
        stats.update(n_triads_ref=len(tri_r), n_triads_query=len(tri_q),
                     n_triad_matches=int(pairs.shape[0]), max_votes=int(M.max(initial=0)))
        return Candidates(tuple(hypotheses),
                          optimal="reduced" not in stats and "timed_out" not in stats,
                          timings={"triads": t1 - t0, "triad_matching": t2 - t1,
                                   "votes_pose": t3 - t2},
                          stats=stats, n_tried=len(hypotheses))
