"""Wall-clock deadlines shared by the matchers' long loops (issue 10: limits that hold under load).

A deadline is a :func:`time.perf_counter` instant or ``None`` (no limit). The matchers size their
work from fixed rates, so that the same input gives the same answer on a quiet machine; these
helpers add the hard stop that a loaded machine needs: every long loop (graph-build chunks,
triad counting and matching chunks, verification of further hypotheses, the single matcher's
batches) asks :func:`expired` between steps and returns its best so far, marked not optimal.
"""

from __future__ import annotations

import time

__all__ = ["expired", "share", "note_timeout", "Chunks"]


def expired(deadline: float | None) -> bool:
    """Whether ``deadline`` (a :func:`time.perf_counter` instant, or None: never) has passed."""
    return deadline is not None and time.perf_counter() > deadline


def note_timeout(info: dict, step: str) -> None:
    """Add ``step`` to ``info["timed_out"]``, the comma-separated steps a deadline cut."""
    info["timed_out"] = ", ".join(filter(None, (info.get("timed_out"), step)))


def share(t0: float, deadline: float | None, fraction: float) -> float | None:
    """The instant ``fraction`` of the way from ``t0`` to ``deadline`` (None stays None)."""
    if deadline is None:
        return None
    return t0 + fraction * max(deadline - t0, 0.0)


class Chunks:
    """``[start, end)`` ranges over ``range(n)`` sized by time, stopping at a deadline.

    Iterating yields ranges whose length doubles while a chunk (the caller's work on it, timed
    from one range to the next) takes under half of ``target`` seconds and halves while it
    takes over twice ``target``, from ``first`` items; before each range the deadline is read,
    and past it the iteration ends with :attr:`complete` False. The caller's results must not
    depend on the chunk boundaries (sums, unions): then only *whether* it finished depends on
    the machine's speed, never *what* a finished run computes.

    Parameters
    ----------
    n : int
        Items to cover.
    deadline : float or None
        A :func:`time.perf_counter` instant (None: never stop; one range when ``first >= n``).
    first : int
        Items in the first range.
    target : float
        Seconds a chunk should take: the deadline is overrun by about this much at most. 10 ms
        by default, below the margins of a 1 s limit and long enough that the per-chunk cost
        (a KD-tree build, a few numpy calls) stays a few per cent.
    """

    def __init__(self, n: int, deadline: float | None, *, first: int = 256,
                 target: float = 0.01) -> None:
        self.n, self.deadline, self.first, self.target = int(n), deadline, max(1, first), target
        self.complete = True

    def __iter__(self):
        start, size = 0, self.first if self.deadline is not None else max(self.n, 1)
        while start < self.n:
            if expired(self.deadline):
                self.complete = False
                return
            end = min(self.n, start + size)
            t = time.perf_counter()
            yield start, end
            dt = time.perf_counter() - t
            if dt < 0.5 * self.target:
                size *= 2
            elif dt > 2.0 * self.target:
                size = max(1, size // 2)
            start = end
