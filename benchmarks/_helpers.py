"""Shared by the benchmark modules (not collected: no ``bench_`` prefix)."""

from __future__ import annotations

import tracemalloc


def peak_mib(fn) -> float:
    """Peak of Python allocations (numpy's buffers included) during one call of ``fn``, MiB.

    Measured with ``tracemalloc`` on an extra, untimed call: tracing slows the call down.
    """
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1] / 2**20
    finally:
        tracemalloc.stop()
