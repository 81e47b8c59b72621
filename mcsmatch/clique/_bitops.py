"""Bitset machinery of the pure-Python branch and bound, shared by the bitset and CP-SAT backends.

Adjacency rows are Python ``int`` bitsets (bit ``u`` of row ``v`` set iff ``u ~ v``), with a
``(V, ceil(V / 64))`` ``uint64`` copy for vectorised popcounts. Both are dense: ``O(V^2 / 8)``
bytes, 12.5 MB at ``V = 10^4``; the compiled kernel (:mod:`mcsmatch.clique.native`) is the one
for larger, sparse graphs.
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import NDArray

from .._deadline import now
from .base import Graph, Timeout

# number of greedy starts (highest-degree vertices) for the initial incumbent
GREEDY_STARTS = 8
# the greedy incumbent scores its candidates with one vectorised popcount over the uint64 rows
# when there are more than this many of them (its first steps), else with Python big-int ANDs
_GREEDY_VECTOR = 32
# check the clock every this many branch-and-bound nodes (a power of two minus one)
_CLOCK_MASK = 63
# the CSR greedy scores candidates by their neighbours among the candidates while that costs
# at most this many CSR entries per step, else by their degree (see _csr_greedy)
_CSR_GREEDY_WORK = 2_000_000


def _degree_prune(g: Graph, alive: NDArray[np.bool_], k: int, deadline: float) -> int:
    """Iteratively drop vertices with fewer than ``k`` alive neighbours (in place).

    A clique of size ``k + 1`` lives in the ``k``-core. ``O(E)`` per round; stops when a round
    removes fewer than 1 % of the alive vertices (not pruning is always safe). Returns the number
    of vertices removed.
    """
    if k <= 0 or g.n == 0:
        return 0
    removed = 0
    full = bool(alive.all())
    rows = None if full else np.repeat(np.arange(g.n, dtype=np.int64), np.diff(g.indptr))
    while True:
        if rows is None:
            deg = np.diff(g.indptr)
        else:
            deg = np.bincount(rows[alive[g.indices]], minlength=g.n)
        drop = alive & (deg < k)
        nd = int(drop.sum())
        if nd == 0:
            break
        alive &= ~drop
        removed += nd
        if nd < 0.01 * max(int(alive.sum()), 1) or now() > deadline:
            break
        if rows is None:
            rows = np.repeat(np.arange(g.n, dtype=np.int64), np.diff(g.indptr))
    return removed


def _relabel(g: Graph, alive: NDArray[np.bool_]) -> tuple[NDArray[np.int64], NDArray, NDArray]:
    """CSR of the subgraph induced by ``alive``, relabelled monotonically (rows stay sorted).

    ``O(E)``. Returns ``(old_ids, indptr, indices)`` with ``old_ids[new] = old``. (Relabelling
    by decreasing degree, so that the colourings need fewer colours, was measured slower on
    30x30 / 60x60 / 100x100 scenes: medians 1.3 / 22.6 / 265 ms natural against 2.0 / 38.4 /
    342 ms by degree; the sort costs more than the fewer colours save.)
    """
    deg = np.diff(g.indptr)
    old = np.flatnonzero(alive)
    n_new = old.size
    if n_new == 0:
        return old, np.zeros(1, np.int64), np.empty(0, np.int64)
    if n_new == g.n:
        return old, g.indptr, g.indices
    new_id = np.full(g.n, -1, dtype=np.int64)
    new_id[old] = np.arange(n_new)
    keep = np.repeat(alive, deg) & alive[g.indices]
    cols = new_id[g.indices[keep]]
    rows = np.repeat(np.arange(g.n, dtype=np.int64), deg)[keep]
    indptr = np.zeros(n_new + 1, dtype=np.int64)
    np.cumsum(np.bincount(new_id[rows], minlength=n_new), out=indptr[1:])
    return old, indptr, cols


def _bitsets(n: int, indptr: NDArray, indices: NDArray) -> tuple[list[int], NDArray[np.uint64]]:
    """Adjacency rows as Python ints (bit ``u`` of row ``v`` set iff ``u ~ v``) and as words.

    Needs duplicate-free rows. Vectorised: the bits of each byte are OR-ed with one unbuffered
    ``np.add.at`` over the CSR entries (distinct bits: their sum is their OR). Returns the ints
    and the same rows as a ``(n, W)`` uint64 matrix (little-endian bit order,
    ``W = ceil(n / 64)``). ``O(E + n^2 / 8)``.
    """
    words = max((n + 63) // 64, 1)
    nbytes = 8 * words
    buf = np.zeros(n * nbytes, dtype=np.uint8)
    if n and indices.size:
        cols = np.asarray(indices)
        itype = np.int32 if n * nbytes < 2**31 else np.int64
        byte = np.repeat(np.arange(0, n * nbytes, nbytes, dtype=itype), np.diff(indptr))
        byte += (cols >> 3).astype(itype, copy=False)
        weights = np.left_shift(np.uint8(1), (cols & 7).astype(np.uint8))
        # OR the bits of each byte: a row has no duplicate entry, so the bits added to one byte
        # are distinct and their sum is their OR (numpy >= 2 runs the unbuffered add 4x faster
        # than a reduceat over byte runs: 11 against 43 ms for the 2.7 million entries of a
        # 100x100 association graph)
        np.add.at(buf, byte, weights)
    raw = memoryview(buf)   # slices of a view: no copy of the whole buffer (6 ms at V = 10^4)
    fb = int.from_bytes
    rows = [fb(raw[i:i + nbytes], "little") for i in range(0, n * nbytes, nbytes)]
    return rows, buf.view(np.uint64).reshape(n, words)


if hasattr(np, "bitwise_count"):
    def _popcount_rows(x: NDArray[np.uint64]) -> NDArray[np.int64]:
        # int32 sums are enough (a row has fewer than 2^31 bits) and faster than int64 ones
        return np.bitwise_count(x).sum(axis=1, dtype=np.int32)
else:  # pragma: no cover - numpy < 2.0
    _POP8 = np.array([bin(i).count("1") for i in range(256)], dtype=np.uint8)

    def _popcount_rows(x: NDArray[np.uint64]) -> NDArray[np.int64]:
        return _POP8[x.view(np.uint8)].reshape(x.shape[0], -1).sum(axis=1, dtype=np.int64)


def _bits_to_list(x: int) -> list[int]:
    out = []
    while x:
        low = x & -x
        out.append(low.bit_length() - 1)
        x ^= low
    return out


def _colour_sort(P: int, nadj: list[int], kmin: int) -> tuple[list[int], list[int]]:
    """Greedy sequential colouring of the bitset ``P`` (BBMC's colour sort).

    Returns the vertices of colour ``>= kmin`` and their colours, in non-decreasing colour order
    (colour classes are maximal independent sets built in bit order). ``nadj[v]`` is
    ``~(adj[v] | 1 << v)``. ``O(|P|)`` bitset operations.
    """
    order: list[int] = []
    colours: list[int] = []
    k = 0
    while P:
        k += 1
        Q = P
        if k >= kmin:
            while Q:
                low = Q & -Q
                v = low.bit_length() - 1
                Q &= nadj[v]
                P ^= low
                order.append(v)
                colours.append(k)
        else:
            while Q:
                low = Q & -Q
                Q &= nadj[low.bit_length() - 1]
                P ^= low
    return order, colours


def _colour_sort_adj(P: int, adj: list[int], kmin: int) -> tuple[list[int], list[int]]:
    """:func:`_colour_sort` (same answer) from the adjacency rows instead of their complements.

    ``Q ^= (Q & adj[v]) | low`` takes out ``v`` and its neighbours with non-negative ints only:
    about 15 % slower per vertex than ``Q &= nadj[v]``, but the root colouring is then the only
    user of the rows, and it spares building ``nadj`` (:attr:`_Search.nadj`) when the root bounds
    settle the search. ``O(|P|)`` bitset operations.
    """
    order: list[int] = []
    colours: list[int] = []
    k = 0
    while P:
        k += 1
        Q = P
        if k >= kmin:
            while Q:
                low = Q & -Q
                v = low.bit_length() - 1
                Q ^= (Q & adj[v]) | low
                P ^= low
                order.append(v)
                colours.append(k)
        else:
            while Q:
                low = Q & -Q
                Q ^= (Q & adj[low.bit_length() - 1]) | low
                P ^= low
    return order, colours


def _colour_count(P: int, nadj: list[int]) -> int:
    """Number of colours of the greedy sequential colouring of ``P`` (an upper bound on its
    clique number). ``O(|P|)`` bitset operations."""
    k = 0
    while P:
        k += 1
        Q = P
        while Q:
            low = Q & -Q
            Q &= nadj[low.bit_length() - 1]
            P ^= low
    return k


def _core_filter_words(cand: NDArray[np.int64], words: NDArray[np.uint64], need: int
                       ) -> NDArray[np.int64]:
    """Iterated core filter on the uint64 row matrix: vectorised popcounts, one call per round.

    Used at the top level, where candidate sets are large (the neighbourhood of a vertex): one
    ``(|cand|, W)`` AND and popcount per round instead of ``|cand|`` Python big-int operations.
    """
    if need <= 0:
        return cand
    while cand.size > need:
        mask = np.zeros(words.shape[1] * 64, dtype=bool)
        mask[cand] = True
        P = np.packbits(mask, bitorder="little").view(np.uint64)
        support = _popcount_rows(words[cand] & P)
        keep = cand[support >= need]
        if keep.size == cand.size:
            return cand
        cand = keep
    return cand[:0]


def _screen(vs: list[int], in_R: NDArray[np.bool_], indptr: NDArray, indices: NDArray,
            words: NDArray[np.uint64], need: int) -> NDArray[np.bool_]:
    """For each top-level vertex ``v`` in ``vs``: can ``N(v) & R`` hold a clique of ``need + 1``?

    One vectorised round of :func:`_core_filter_words` for the whole batch: ``False`` means at
    most ``need`` neighbours of ``v`` in ``R`` have ``need`` neighbours in ``N(v) & R``, so no
    such clique exists. ``O(sum deg(v) * V / 64)`` word operations.
    """
    if need <= 0:
        return np.ones(len(vs), dtype=bool)
    va = np.asarray(vs, dtype=np.int64)
    starts, ends = indptr[va], indptr[va + 1]
    lens = ends - starts
    total = int(lens.sum())
    if total == 0:
        return np.zeros(len(vs), dtype=bool)
    owner = np.repeat(np.arange(len(vs)), lens)
    pos = np.arange(total) - np.repeat(np.cumsum(lens) - lens, lens) + np.repeat(starts, lens)
    u = indices[pos]
    inside = in_R[u]
    u, owner = u[inside], owner[inside]
    mask = np.zeros(words.shape[1] * 64, dtype=bool)
    mask[:in_R.size] = in_R
    R_words = np.packbits(mask, bitorder="little").view(np.uint64)
    P_words = words[va] & R_words
    bounds = np.searchsorted(owner, np.arange(len(vs) + 1))
    out = np.zeros(len(vs), dtype=bool)
    for b in range(len(vs)):
        ub = u[bounds[b]:bounds[b + 1]]
        if ub.size > need:
            # all but the last `need` neighbours first: if none of them has the support, the
            # last `need` cannot make more than `need` (the common case, ~20 % less work)
            passed = 0
            for part in (ub[:ub.size - need], ub[ub.size - need:]):
                rows = words[part]                  # a copy: AND in place, no temporary
                np.bitwise_and(rows, P_words[b], out=rows)
                passed += int(np.count_nonzero(_popcount_rows(rows) >= need))
                if not passed:
                    break
            out[b] = passed > need
    return out


def _list_to_bits(vertices: list[int]) -> int:
    x = 0
    for v in vertices:
        x |= 1 << v
    return x


def _bits_to_mask(x: int, n: int) -> NDArray[np.bool_]:
    """``(n,)`` bool array of the bits of ``x``."""
    if n == 0:
        return np.zeros(0, dtype=bool)
    raw = np.frombuffer(x.to_bytes((n + 7) // 8, "little"), dtype=np.uint8)
    return np.unpackbits(raw, bitorder="little")[:n].astype(bool)


def _mask_to_bits(mask: NDArray[np.bool_]) -> int:
    return int.from_bytes(np.packbits(mask, bitorder="little").tobytes(), "little")


class _Search:
    """State of one bitset branch and bound (MCQ/BBMC with an avoid-set side constraint)."""

    def __init__(self, adj: list[int], words: NDArray[np.uint64], avoid_mask: NDArray[np.bool_],
                 shared: int, deadline: float):
        self.adj = adj
        self.words = words
        self.avoid_mask = avoid_mask
        avoid_bits = _mask_to_bits(avoid_mask) if avoid_mask.any() else 0
        self._nadj: list[int] | None = None
        self.avoid = avoid_bits
        self.navoid = ~avoid_bits
        self.shared = shared
        self.deadline = deadline
        self.best: list[int] = []
        self.nodes = 0
        self.top_bound: int | None = None

    @property
    def nadj(self) -> list[int]:
        """``nadj[v] = ~(adj[v] | 1 << v)``, built on first use (``O(V^2 / 64)``, 7 ms at
        ``V = 10^4``): when the root bounds settle the search, nothing needs it."""
        if self._nadj is None:
            self._nadj = [~(a | (1 << v)) for v, a in enumerate(self.adj)]
        return self._nadj

    # candidates after adding v to a clique holding `na` avoid vertices
    def _restrict(self, P: int, v: int, na: int) -> tuple[int, int]:
        P &= self.adj[v]
        if self.avoid and (self.avoid >> v) & 1:
            na += 1
        if self.avoid and na >= self.shared:
            P &= self.navoid
        return P, na

    def greedy(self, starts: list[int], universe: int) -> None:
        """Grow a clique from each start, adding the candidate with most candidate neighbours."""
        adj = self.adj
        n, n_words = len(adj), self.words.shape[1]
        for i, s in enumerate(starts):
            if i and now() > self.deadline:
                break   # the first start always runs, so that there is an answer
            if s in self.best or adj[s].bit_count() < len(self.best):
                continue   # already in the incumbent, or cannot be in a larger clique
            na0 = 0
            if self.avoid and (self.avoid >> s) & 1:
                if self.shared == 0:
                    continue
                na0 = 1
            C = [s]
            P, na = self._restrict(universe, s, 0)
            na = max(na, na0)
            while P:
                if P.bit_count() > _GREEDY_VECTOR:
                    # many candidates (the first steps): score them all with one popcount over
                    # the word rows; argmax takes the first maximum, like the scan below
                    cand = np.flatnonzero(_bits_to_mask(P, n))
                    P_words = np.frombuffer(P.to_bytes(8 * n_words, "little"), dtype=np.uint64)
                    rows = self.words[cand]
                    np.bitwise_and(rows, P_words, out=rows)
                    best_u = int(cand[int(np.argmax(_popcount_rows(rows)))])
                else:
                    best_u, best_s = -1, -1
                    Q = P
                    while Q:
                        low = Q & -Q
                        Q ^= low
                        u = low.bit_length() - 1
                        sc = (adj[u] & P).bit_count()
                        if sc > best_s:
                            best_s, best_u = sc, u
                C.append(best_u)
                P, na = self._restrict(P, best_u, na)
            if len(C) > len(self.best):
                self.best = C

    def run(self, universe: int, indptr: NDArray, indices: NDArray) -> None:
        """Exact search for a clique larger than ``self.best`` inside ``universe``.

        ``indptr``/``indices`` are the CSR of the same (relabelled) graph: at the top level the
        candidate lists come from it instead of from bit scans.
        """
        adj = self.adj
        P0 = universe & self.navoid if (self.avoid and self.shared == 0) else universe
        order, colours = _colour_sort_adj(P0, adj, len(self.best) + 1)
        self.top_bound = colours[-1] if colours else len(self.best)
        in_R = _bits_to_mask(P0, len(adj))
        survives: dict[int, bool] = {}
        mean_deg = max(float(np.diff(indptr).mean()) if len(adj) else 1.0, 1.0)
        batch = int(min(64, max(1, 1_500_000 // (mean_deg * self.words.shape[1]))))
        for idx in range(len(order) - 1, -1, -1):
            best = len(self.best)
            if colours[idx] <= best:
                break
            if now() > self.deadline:
                raise Timeout
            self.top_bound = colours[idx]
            v = order[idx]
            if v not in survives:
                # vectorised first peeling round for the next few top-level vertices at once,
                # against the current R (a superset of theirs when their turn comes: safe)
                vs = order[max(0, idx - batch + 1):idx + 1]
                ok = _screen(vs, in_R, indptr, indices, self.words, best - 1)
                survives.update(zip(vs, ok.tolist()))
            if survives[v]:
                row = indices[indptr[v]:indptr[v + 1]]
                na = 1 if self.avoid and (self.avoid >> v) & 1 else 0
                if self.avoid and na >= self.shared:
                    cand = row[in_R[row] & ~self.avoid_mask[row]]
                else:
                    cand = row[in_R[row]]
                cand = _core_filter_words(cand, self.words, best - 1)
                if cand.size >= best:
                    self._expand([v], _list_to_bits(cand.tolist()), na)
            in_R[v] = False
        self.top_bound = None

    def _expand(self, C: list[int], P: int, na: int) -> None:
        self.nodes += 1
        if not self.nodes & _CLOCK_MASK and now() > self.deadline:
            raise Timeout
        if not P:
            if len(C) > len(self.best):
                self.best = list(C)
            return
        size = len(C)
        if self.avoid and na < self.shared:
            # a clique in P has at most (shared - na) avoid vertices: bound the two parts apart
            PN = P & self.navoid
            if PN != P:
                extra = min(self.shared - na, (P & self.avoid).bit_count())
                if size + extra + _colour_count(PN, self.nadj) <= len(self.best):
                    return
        order, colours = _colour_sort(P, self.nadj, len(self.best) - size + 1)
        for idx in range(len(order) - 1, -1, -1):
            if size + colours[idx] <= len(self.best):
                return
            v = order[idx]
            NP, nna = self._restrict(P, v, na)
            C.append(v)
            if NP:
                self._expand(C, NP, nna)
            elif size + 1 > len(self.best):
                self.best = list(C)
            C.pop()
            P ^= 1 << v


def _csr_greedy(g: Graph, start: int, avoid_mask: NDArray[np.bool_], shared: int,
                deadline: float = float("inf")) -> list[int]:
    """A greedy clique grown on the CSR arrays alone (no bitsets), from ``start``.

    Each step adds the candidate with the most neighbours among the candidates (one vectorised
    count over the candidates' rows), honouring the avoid constraint; when that count would
    read more than ``_CSR_GREEDY_WORK`` CSR entries (dense graphs: 100 identical points give
    10^4 candidates of degree 9,801, 10^8 entries per step, which hung for minutes), the
    candidate of highest degree is taken instead, ``O(|cand| log |cand|)`` per step. Stops
    growing at ``deadline`` (the clique so far is still a clique). About 1 ms on a 100x100
    association graph of a random scene.
    """
    use_avoid = bool(avoid_mask.any())
    if use_avoid and avoid_mask[start] and shared == 0:
        return []
    clique = [start]
    na = int(avoid_mask[start]) if use_avoid else 0
    cand = np.asarray(g.indices[g.indptr[start]:g.indptr[start + 1]], dtype=np.int64)
    inside = np.zeros(g.n, dtype=bool)
    degree = np.diff(g.indptr)
    while cand.size:
        if use_avoid and na >= shared:
            cand = cand[~avoid_mask[cand]]
            if not cand.size:
                break
        starts, lens = g.indptr[cand], degree[cand]
        total = int(lens.sum())
        if total > _CSR_GREEDY_WORK:
            score = lens
        elif total:
            inside[cand] = True
            pos = np.arange(total) - np.repeat(np.cumsum(lens) - lens - starts, lens)
            hits = inside[g.indices[pos]]
            score = np.add.reduceat(hits, np.cumsum(lens) - lens)
            score = np.where(lens > 0, score, 0)
            inside[cand] = False
        else:
            score = np.zeros(cand.size, dtype=np.int64)
        u = int(cand[int(np.argmax(score))])
        clique.append(u)
        na += int(use_avoid and avoid_mask[u])
        row = g.indices[g.indptr[u]:g.indptr[u + 1]]
        inside[row] = True          # cand & N(u) by a marker: O(|cand| + deg u), no sort
        cand = cand[inside[cand]]
        inside[row] = False
        if now() > deadline:
            break
    return clique


def _prepare(g: Graph, initial: NDArray, avoid: NDArray, shared: int, deadline: float,
             stats: dict, upper_cap: int | None = None):
    """Incumbent, core reduction and bitsets shared by the bitset and CP-SAT backends.

    0. when the time limit is close, a greedy clique on the CSR (cheap) improves ``initial``
       (raises :class:`Timeout` carrying it when it reaches ``upper_cap``, a known bound);
    1. drop the vertices of degree < ``len(initial)`` (iterated), compact the rest and build
       the bitsets (raises :class:`Timeout` carrying the incumbent when the time limit leaves
       no time for that);
    2. grow greedy cliques from the highest-degree vertices; the incumbent is the larger of
       that and ``initial``;
    3. drop the vertices of degree < incumbent size (they cannot be in a larger clique): they
       leave the search universe.

    Returns ``(search, old_ids, universe, (indptr, indices), incumbent_ids)``: ``search`` works
    on the relabelled graph (bit ``i`` is vertex ``old_ids[i]``) and knows the incumbent size;
    ``incumbent_ids`` are original vertex ids.
    """
    t = time.perf_counter()
    n = g.n
    avoid_mask = np.zeros(n, dtype=bool)
    avoid_mask[avoid] = True
    deg = np.diff(g.indptr)
    # bitsets and root colouring take ~13 ns per CSR entry on an idle machine (measured at
    # 100x100 and 150x150; 33-96 ns on the 12.5 million entries of 60 identical points, under
    # load; the estimate takes 60 ns), so when the time limit is that close, first grow a
    # greedy clique on the CSR alone, and answer with it if no time is left
    initial = [int(v) for v in initial]
    bitset_cost = 6e-8 * float(g.indices.size) + 4e-6 * n
    if n and deadline - now() < 2.0 * bitset_cost:
        # several starts, as the bitset greedy does, while the time allows
        quick: list[int] = []
        for start in np.argsort(-deg, kind="stable")[:GREEDY_STARTS]:
            # each start stops growing at the deadline: a partial greedy clique is an answer
            grown = _csr_greedy(g, int(start), avoid_mask, shared, deadline)
            if len(grown) > len(quick):
                quick = grown
            if now() > deadline or (upper_cap and len(quick) >= upper_cap):
                break
        stats["csr_greedy_size"] = len(quick)
        if len(quick) > len(initial):
            initial = quick
        if upper_cap and len(initial) >= upper_cap:
            raise Timeout(initial)   # the incumbent meets the trivial bound: nothing to search
    alive = np.ones(n, dtype=bool)
    removed = _degree_prune(g, alive, len(initial), deadline)
    if deadline - now() < bitset_cost:
        raise Timeout(initial)
    if alive.sum() < 0.5 * n:
        old, indptr, indices = _relabel(g, alive)
        universe = (1 << old.size) - 1
    else:   # compacting costs more than the smaller bitsets save: mask the universe instead
        old, indptr, indices = np.arange(n), g.indptr, g.indices
        universe = _mask_to_bits(alive)
    search = _Search(*_bitsets(old.size, indptr, indices), avoid_mask[old], shared, deadline)
    stats["bitset_time"] = time.perf_counter() - t
    if old.size:
        starts = np.argsort(-deg[old], kind="stable")[:GREEDY_STARTS]
        search.greedy([int(v) for v in starts if (universe >> int(v)) & 1], universe)
    stats["greedy_size"] = len(search.best)
    if len(search.best) > len(initial):
        best_ids = [int(old[v]) for v in search.best]
        sub = Graph(old.size, indptr, indices, None, None)
        alive_sub = _bits_to_mask(universe, old.size)
        more = _degree_prune(sub, alive_sub, len(best_ids), deadline)
        removed += more
        if more:
            universe = _mask_to_bits(alive_sub)
    else:
        best_ids = list(initial)
    stats["core_removed"] = removed
    stats["reduced_vertices"] = universe.bit_count()
    # the search needs the incumbent's size only; -1 marks "not found by the search"
    search.best = [-1] * len(best_ids)
    stats["prepare_time"] = time.perf_counter() - t
    return search, old, universe, (indptr, indices), best_ids


def _result_ids(search: _Search, old: NDArray, best_ids: list[int]) -> list[int]:
    if search.best and search.best[0] >= 0:
        return [int(old[v]) for v in search.best]
    return list(best_ids)

