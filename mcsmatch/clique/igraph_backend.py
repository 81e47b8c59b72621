"""``"igraph"``: ``igraph.Graph.largest_cliques`` (optional python-igraph), an external C yardstick.

It cannot be interrupted: the time limit is checked only after its search
(``stats["past_time_limit"]``).
"""

from __future__ import annotations

import numpy as np

from .._deadline import now
from .base import Graph, register


@register("igraph", requires="igraph", install="python-igraph")
def solve_igraph(g: Graph, *, deadline, seed, workers, initial, avoid, shared):
    import igraph as ig

    rows = np.repeat(np.arange(g.n, dtype=np.int64), np.diff(g.indptr))
    cols = np.asarray(g.indices, dtype=np.int64)
    keep = rows < cols
    G = ig.Graph(n=g.n, edges=np.column_stack([rows[keep], cols[keep]]).tolist())
    stats: dict = {}
    if g.n == 0:
        return [], True, None, stats
    if avoid.size == 0:
        cliques = G.largest_cliques()
        best = list(cliques[0]) if cliques else []
        stats["n_largest"] = len(cliques)
    else:
        avoid_set = set(avoid.tolist())
        best = list(initial)
        for k in G.maximal_cliques():
            inside = [v for v in k if v in avoid_set]
            k = [v for v in k if v not in avoid_set] + inside[:shared]
            if len(k) > len(best):
                best = k
    if len(initial) > len(best):
        best = list(initial)
    late = now() > deadline
    stats["past_time_limit"] = late
    return best, True, None, stats


