"""``"networkx"``: :func:`networkx.max_weight_clique`, the reference the tests compare with.

With a time limit or an ``avoid`` set, maximal-clique enumeration (:func:`networkx.find_cliques`)
instead, checking the clock after each clique (so at least one comes back). Slow (52 ms at 30x30
features): an oracle only.
"""

from __future__ import annotations

import math

import numpy as np

from .._deadline import now
from .base import Graph, register, trivial_upper


@register("networkx")
def solve_networkx(g: Graph, *, deadline, seed, workers, initial, avoid, shared):
    import networkx as nx

    G = nx.Graph()
    G.add_nodes_from(range(g.n))
    rows = np.repeat(np.arange(g.n, dtype=np.int64), np.diff(g.indptr))
    cols = np.asarray(g.indices, dtype=np.int64)
    keep = rows < cols
    G.add_edges_from(zip(rows[keep].tolist(), cols[keep].tolist()))
    stats: dict = {}
    if avoid.size == 0 and math.isinf(deadline):
        clique, _ = nx.max_weight_clique(G, weight=None)
        return list(clique), True, None, stats
    avoid_set = set(avoid.tolist())
    best: list[int] = list(initial)
    count = 0
    for k in nx.find_cliques(G):
        count += 1
        if avoid_set:
            inside = [v for v in k if v in avoid_set]
            k = [v for v in k if v not in avoid_set] + inside[:shared]
        if len(k) > len(best):
            best = k
        # after the clique, not before: past the limit (building G may take it all on a loaded
        # machine) the answer is still the first maximal clique, never nothing
        if now() > deadline:
            stats["maximal_cliques"] = count
            return best, False, trivial_upper(g), stats
    stats["maximal_cliques"] = count
    return best, True, None, stats


