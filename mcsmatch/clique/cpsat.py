"""``"cpsat"``: OR-Tools CP-SAT on shrunken, tightened models; proves optimality.

The same incumbent and core reduction as the bitset backend (:func:`._bitops._prepare`), then
the colouring of the whole graph proves that no larger clique avoids the vertices whose colour
exceeds the incumbent size. If those vertices and their neighbourhoods are few
(<= ``_CPSAT_SINGLE_MODEL``), one model over them ("at least one high-colour vertex", "larger
than the incumbent"); otherwise each high-colour vertex that the neighbourhood bounds (core
peeling, colouring) cannot close gets its own model over its remaining neighbourhood. Models
are exact and tight: ``AddAtMostOne`` per ref feature, per query feature and per colour class,
and lifted ``AddAtMostOne({v} + S minus N(v))`` for every remaining non-edge; infeasible means
the incumbent is optimal. When the bounds close everything CP-SAT is not called
(``stats["cpsat_status"] == "NOT_NEEDED"``), which is the common case on scene graphs.
"""

from __future__ import annotations

import math
import os

import numpy as np
from numpy.typing import NDArray

from .._deadline import now
from ..errors import SolverError
from ._bitops import (
    _bits_to_list,
    _bits_to_mask,
    _colour_count,
    _colour_sort,
    _core_filter_words,
    _list_to_bits,
    _prepare,
    _Search,
)
from .base import Graph, Timeout, register, trivial_upper

# one model over all high-colour vertices and their neighbourhoods when that holds at most this
# many vertices, else one model per high-colour vertex left open by the neighbourhood bounds (a
# single model over thousands of vertices is too large to build)
_CPSAT_SINGLE_MODEL = 300


def _cpsat_max_clique(verts: list[int], search: _Search, groups: list[NDArray] | None,
                      at_least: int, require: list[int], avoid_budget: int | None,
                      deadline: float, seed: int, workers: int | None, stats: dict):
    """One CP-SAT model: a maximum clique of at least ``at_least`` vertices among ``verts``.

    Exactness: every non-adjacent pair of ``verts`` is covered by an at-most-one constraint,
    built tight rather than pairwise: one per ref feature and per query feature (``groups``), one
    per colour class of a greedy colouring, and for each vertex ``v`` and each later class ``S``
    the lifted ``AtMostOne({v} + S \\ N(v))`` (an independent set). ``require``: at least one
    of these must be chosen; ``avoid_budget``: at most that many avoid vertices.

    Returns ``(status_name, chosen_vertices, best_bound)``.
    """
    from ortools.sat.python import cp_model

    nadj = search.nadj
    pos = {v: i for i, v in enumerate(verts)}
    model = cp_model.CpModel()
    x = [model.new_bool_var(f"x{v}") for v in verts]
    if require:
        model.add_bool_or([x[pos[v]] for v in require])
    model.add(sum(x) >= at_least)
    if avoid_budget is not None:
        av = [x[i] for i, v in enumerate(verts) if (search.avoid >> v) & 1]
        if len(av) > avoid_budget:
            model.add(sum(av) <= avoid_budget)
    n_amo = n_lits = 0
    covered = []
    if groups is not None:
        idx = np.asarray(verts, dtype=np.int64)
        for grp in groups:
            gm = grp[idx]
            covered.append(gm)
            order_g = np.argsort(gm, kind="stable")
            splits = np.flatnonzero(np.diff(gm[order_g])) + 1
            for block in np.split(order_g, splits):
                if block.size >= 2:
                    model.add_at_most_one([x[i] for i in block.tolist()])
                    n_amo += 1
                    n_lits += block.size
    classes: list[int] = []
    P = _list_to_bits(verts)
    while P:
        Q, cls = P, 0
        while Q:
            low = Q & -Q
            Q &= nadj[low.bit_length() - 1]
            cls |= low
        P ^= cls
        classes.append(cls)
    for cls in classes:
        members = _bits_to_list(cls)
        if len(members) >= 2:
            model.add_at_most_one([x[pos[v]] for v in members])
            n_amo += 1
            n_lits += len(members)
    for ci, cls in enumerate(classes):
        for v in _bits_to_list(cls):
            i = pos[v]
            for cls2 in classes[ci + 1:]:
                T = cls2 & nadj[v]
                if not T:
                    continue
                js = [pos[u] for u in _bits_to_list(T)]
                if covered:   # pairs sharing a feature are covered by the group constraints
                    js = [j for j in js if all(gm[i] != gm[j] for gm in covered)]
                if js:
                    model.add_at_most_one([x[i]] + [x[j] for j in js])
                    n_amo += 1
                    n_lits += len(js) + 1
    model.maximize(sum(x))
    solver = cp_model.CpSolver()
    remaining = deadline - now()
    if math.isfinite(remaining):
        solver.parameters.max_time_in_seconds = max(remaining, 1e-3)
    solver.parameters.num_workers = workers or min(2, os.cpu_count() or 1)
    solver.parameters.random_seed = int(seed)
    status = solver.solve(model)
    name = solver.status_name(status)
    stats["cpsat_calls"] = stats.get("cpsat_calls", 0) + 1
    stats["cpsat_wall_time"] = stats.get("cpsat_wall_time", 0.0) + solver.wall_time
    stats["model_vertices"] = max(stats.get("model_vertices", 0), len(verts))
    stats["model_at_most_one"] = stats.get("model_at_most_one", 0) + n_amo
    stats["model_literals"] = stats.get("model_literals", 0) + n_lits
    chosen = []
    if status in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        chosen = [v for i, v in enumerate(verts) if solver.boolean_value(x[i])]
    elif status not in (cp_model.INFEASIBLE, cp_model.UNKNOWN):
        raise SolverError(f"CP-SAT failed on the clique model: {name}")
    # UNKNOWN (time out before any solution) carries no usable bound: the caller then falls
    # back to the colouring bound
    bound = (solver.best_objective_bound
             if status in (cp_model.OPTIMAL, cp_model.FEASIBLE) else None)
    return name, chosen, bound


@register("cpsat")   # ortools is a core dependency
def solve_cpsat(g: Graph, *, deadline, seed, workers, initial, avoid, shared):
    stats: dict = {}
    if g.n == 0:
        return [], True, 0, stats
    upper_cap = trivial_upper(g)
    try:
        search, old, universe, csr, best_ids = _prepare(g, initial, avoid, shared, deadline,
                                                         stats, upper_cap)
    except Timeout as stop:
        quick = stop.args[0]
        stats["cpsat_status"] = "NOT_RUN (time limit)"
        return quick, len(quick) >= upper_cap, upper_cap, stats
    adj, nadj = search.adj, search.nadj
    groups = None if g.groups is None else [grp[old] for grp in g.groups]
    if search.avoid and shared == 0:
        universe &= search.navoid
    best = len(best_ids)
    found: list[int] | None = None          # a larger clique found by CP-SAT (relabelled ids)
    # colouring bound: the vertices of colour <= best cannot hold a larger clique together
    order, colours = _colour_sort(universe, nadj, best + 1)
    stats["root_colours"] = colours[-1] if colours else best
    high = [v for v, c in zip(order, colours) if c > best]
    stats["high_colour_vertices"] = len(high)
    statuses: list[str] = []
    M_bits = _list_to_bits(high)
    for v in high:
        M_bits |= adj[v] & universe
    if high and M_bits.bit_count() <= _CPSAT_SINGLE_MODEL:
        # one model: a larger clique holds at least one high-colour vertex
        name, chosen, bound = _cpsat_max_clique(
            _bits_to_list(M_bits), search, groups, best + 1, high,
            shared if search.avoid and shared else None, deadline, seed, workers, stats)
        statuses.append(name)
        if chosen:
            found = chosen
        optimal = name in ("OPTIMAL", "INFEASIBLE")
        upper = None if optimal else (int(math.floor(bound + 1e-6)) if bound is not None
                                      else stats["root_colours"])
    else:
        # one model per high-colour vertex u that the cheap bounds cannot close, highest colour
        # first, each on N(u) within the vertices not yet closed (MCQ's top level, CP-SAT below)
        indptr, indices = csr
        in_R = _bits_to_mask(universe, len(adj))
        optimal, upper = True, None
        for idx in range(len(high) - 1, -1, -1):
            u = high[idx]
            cu = colours[len(colours) - len(high) + idx]
            if cu <= best:
                break
            if now() > deadline:
                optimal, upper = False, cu
                break
            row = indices[indptr[u]:indptr[u + 1]]
            na = 1 if search.avoid and (search.avoid >> u) & 1 else 0
            cand = row[in_R[row]]
            if search.avoid and na >= shared:
                cand = cand[~search.avoid_mask[cand]]
            cand = _core_filter_words(cand, search.words, best - 1)
            closed = cand.size < best
            if not closed:
                P = _list_to_bits(cand.tolist())
                closed = _colour_count(P, nadj) < best
            if not closed:
                budget = shared - na if search.avoid and shared and na < shared else None
                name, chosen, bound = _cpsat_max_clique(
                    cand.tolist(), search, groups, best, [], budget, deadline, seed, workers,
                    stats)
                statuses.append(name)
                if chosen:
                    found = [u] + chosen
                    best = len(found)
                if name not in ("OPTIMAL", "INFEASIBLE"):
                    optimal, upper = False, cu
                    break
            in_R[u] = False
    stats["cpsat_status"] = ",".join(sorted(set(statuses))) if statuses else "NOT_NEEDED"
    stats["proof"] = "cpsat" if statuses else "colouring and neighbourhood bounds"
    clique = [int(old[v]) for v in found] if found is not None else best_ids
    if upper is not None:
        upper = min(upper_cap, max(int(upper), len(clique)))
    return clique, optimal, upper, stats
