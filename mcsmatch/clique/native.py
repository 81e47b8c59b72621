"""``"native"``: the compiled kernel (``_kernel.c``): per-vertex decomposition and BBMC in C.

The exact search of :mod:`.bitset`, restructured for large graphs and compiled (a plain C
extension built by setuptools at ``pip install``; no dependency beyond the Python headers):

1. incumbent: ``initial``, then greedy cliques grown from the ``GREEDY_STARTS`` highest-degree
   vertices on a local bitset graph of each start's neighbourhood;
2. k-core pruning against the incumbent, ``O(E)`` (a queue up to 65,536 vertices, sweeps over
   the CSR rows beyond: the same k-core);
3. a greedy colouring of the remaining graph (vertices by non-increasing degree, ``O(E)``);
   only vertices whose colour exceeds the incumbent are branched on (MCQ's top level);
4. per top-level vertex ``v``: its earlier neighbours, one core-peeling round (each needs
   ``best - 1`` neighbours among them) by word popcounts over global adjacency bitsets when
   they fit ``BITSET_BUDGET`` (built when the first top-level vertex is searched:
   ``stats["global_bitsets"]`` says whether they were), else by a marker scan of the CSR rows;
   the survivors become a small local bitset graph (sorted by that count), peeled again,
   bounded by a colouring;
5. BBMC (colour-sort bound, branching in decreasing colour order) on the local graph.

Why this design (measured, ``benchmarks/bench_clique.py``): the pure-Python backend spends
its time in Python-level bitset operations over ``V``-bit integers; the decomposition keeps
every branch-and-bound operation on a bitset of the candidate set only (a few words instead of
``V / 64``), and needs no dense structure at all on sparse graphs (``10^5 - 10^6`` vertices):
memory is ``O(V + E)`` plus at most ``BITSET_BUDGET`` and ``LOCAL_BUDGET`` bytes. A numba
kernel was the alternative; it adds a large dependency and a compile time at every cold start
(or a cache to manage), where a C extension builds once at install.

Small graphs (issue 10 item 2, fixed costs at 30 features): the queue peeling, the lazy bitsets
and a branch-free colouring loop took the kernel from about 250 to 82 us on the 900-vertex
graph of 30 x 30 features at 50 % outliers (115 us at 75 %), the same cliques, bounds and
counters (checked against the previous kernel on the benchmark scenes of 30-100 features).

The GIL is released during the search. Anytime: the clock is read every 1,024 nodes and at
every top-level vertex, on the deadline clock in force (``cpu_clock=True`` inside
:func:`mcsmatch._deadline.deadline_clock` ``("cpu")``: the thread's CPU time). When a local
problem would exceed ``LOCAL_BUDGET`` it is skipped and the answer is reported not optimal
(``stats["local_too_large"]``).

When the extension is not built, this backend raises :class:`~mcsmatch.errors.SolverError`
and ``"auto"`` uses ``"bitset"`` instead.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from .._deadline import clock_name, now
from .base import Graph, register, trivial_upper

try:
    from ._kernel import max_clique as _kernel_max_clique
except ImportError:  # pragma: no cover - exercised by monkeypatching in the tests
    _kernel_max_clique = None
try:
    from ._kernel import VERSION as BUILT_KERNEL_VERSION
except ImportError:  # no kernel (-1), or one built before the constant (0: stop 22's and older)
    BUILT_KERNEL_VERSION = -1 if _kernel_max_clique is None else 0

#: The interface version of ``_kernel.c`` this module calls (its ``MCS_KERNEL_VERSION``);
#: ``BUILT_KERNEL_VERSION`` is the one the compiled kernel was built with.
KERNEL_VERSION = 2


def reads_cpu_clock(built_version: int) -> bool:
    """Whether a kernel built with interface version ``built_version`` takes ``cpu_clock``
    (version 2 on): one built from an older source, in a checkout updated without
    reinstalling, does not."""
    return built_version >= 2


_KERNEL_CPU_CLOCK = reads_cpu_clock(BUILT_KERNEL_VERSION)
if 0 <= BUILT_KERNEL_VERSION < KERNEL_VERSION:  # pragma: no cover - a stale build
    warnings.warn("mcsmatch's compiled clique kernel is older than its source: its time limits "
                  "stay on the wall clock (rebuild it: pip install -e .)", RuntimeWarning,
                  stacklevel=2)

# greedy starts (highest-degree vertices) for the incumbent; the C greedy costs one local graph
# build per start (about 0.1 ms at 100x100 features), so it affords twice the Python backend's 8
GREEDY_STARTS = 16
# global adjacency bitsets (V^2 / 8 bytes) are used for the peeling round when they fit this:
# 128 MB holds V = 32,000 (150x150 features: 63 MB); larger graphs use the CSR rows only
BITSET_BUDGET = 128 * 2**20
# a local bitset graph (m^2 / 8 bytes for m candidates) larger than this is not searched
LOCAL_BUDGET = 256 * 2**20


def available() -> bool:
    """Whether the compiled kernel is importable."""
    return _kernel_max_clique is not None


@register("native", requires="mcsmatch.clique._kernel",
          install="mcsmatch's compiled kernel (reinstall with a C compiler: pip install -e .)")
def solve_native(g: Graph, *, deadline, seed, workers, initial, avoid, shared):
    if g.n == 0:
        return [], True, 0, {}
    upper_cap = trivial_upper(g)
    indices = np.ascontiguousarray(g.indices, dtype=np.int32)
    indptr = np.ascontiguousarray(g.indptr, dtype=np.int64)
    init = np.ascontiguousarray(initial, dtype=np.int32)
    avoid_mask = None
    if avoid.size:
        avoid_mask = np.zeros(g.n, dtype=np.uint8)
        avoid_mask[avoid] = 1
        if shared == 0:
            upper_cap = min(upper_cap, int(g.n - avoid.size))
    remaining = -1.0 if math.isinf(deadline) else max(deadline - now(), 0.0)
    clique, optimal, upper, stats = _kernel_max_clique(
        g.n, indptr, indices, init, avoid_mask, int(shared), remaining, int(upper_cap),
        GREEDY_STARTS, BITSET_BUDGET, LOCAL_BUDGET,
        **({"cpu_clock": clock_name() == "cpu"} if _KERNEL_CPU_CLOCK else {}))
    return clique, optimal, upper, stats
