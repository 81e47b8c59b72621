"""``"bitset"``: exact branch and bound over Python ``int`` bitsets (the pure-Python backend).

Tomita's MCQ with San Segundo's bitset encoding (BBMC): greedy sequential colouring gives the
bound, vertices are branched in decreasing colour order. Before branching, a greedy incumbent
(grown from the highest-degree vertices, each step adding the candidate with the most candidate
neighbours) discards every vertex of degree below the incumbent size (iterated: a core
reduction against the incumbent). The colouring of the whole graph then leaves as top-level
branches only the vertices whose colour exceeds the incumbent size (0 to 7 of 900 or 3,600
vertices at 30x30 and 60x60 with 50 % outliers; 3, 850 and 4,585 of 10,000 at 100x100 with 25,
50 and 75 % outliers: the greedy colouring needs ~60 colours whatever the clique size, so the
fewer the inliers, the more branches); their candidate sets are peeled to the ``(best - 1)``-core
with vectorised popcounts over a ``uint64`` copy of the adjacency, in batches, before any bitset
branching. Under an ``avoid``/``max_shared`` constraint the bound adds the colouring of the
non-avoid candidates and ``min(max_shared - shared so far, avoid candidates)``. Anytime: the
clock is read every 64 nodes and the best clique so far is returned at the limit.

Memory: dense bitsets, ``O(V^2 / 8)`` bytes. This is the fallback of ``"auto"`` when the compiled
kernel (:mod:`mcsmatch.clique.native`) is not built.
"""

from __future__ import annotations

import time

from .._deadline import now
from ._bitops import _prepare, _result_ids
from .base import Graph, Timeout, register, trivial_upper


@register("bitset")
def solve_bitset(g: Graph, *, deadline, seed, workers, initial, avoid, shared):
    stats: dict = {}
    if g.n == 0:
        return [], True, 0, stats
    upper_cap = trivial_upper(g)
    try:
        search, old, universe, csr, best_ids = _prepare(g, initial, avoid, shared, deadline,
                                                         stats, upper_cap)
    except Timeout as stop:   # the time limit is too close to build the bitsets
        quick = stop.args[0]
        return quick, len(quick) >= upper_cap, upper_cap, stats
    if now() > deadline:
        return best_ids, len(best_ids) >= upper_cap, upper_cap, stats
    t = time.perf_counter()
    optimal = True
    try:
        search.run(universe, *csr)
    except Timeout:
        optimal = False
    stats["nodes"] = search.nodes
    stats["search_time"] = time.perf_counter() - t
    clique = _result_ids(search, old, best_ids)
    upper = None
    if not optimal:
        upper = min(upper_cap, search.top_bound if search.top_bound is not None else upper_cap)
        optimal = len(clique) >= upper
    return clique, optimal, upper, stats


