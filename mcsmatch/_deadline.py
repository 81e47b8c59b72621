"""Deadlines shared by the matchers' long loops (issue 10: limits that hold under load).

A deadline is an instant of :func:`now` or ``None`` (no limit). The matchers size their work from
fixed rates, so that the same input gives the same answer on a quiet machine; these helpers add
the hard stop that a loaded machine needs: every long loop (graph-build chunks, triad counting
and matching chunks, verification of further hypotheses, the single matcher's batches, the clique
searches) asks :func:`expired` between steps and returns its best so far, marked not optimal.

**Which clock** (:func:`deadline_clock`): ``"wall"`` (the default, :func:`time.perf_counter`)
bounds the time a caller waits: what a live laser needs. ``"cpu"`` (:func:`time.thread_time`,
the CPU seconds of the calling thread) bounds the work instead: a thread that waits for a core
does not spend its budget, so a hard stop fires only when the work itself is too large, and a
run gives the same answers on a busy machine as on a quiet one. The batch runs (``evaluate``,
``loops``, ``localise``, ``recognise``, ``detect``, ``demo``; :class:`mcsmatch.parallel.Runner`
tasks and the CLI's worker pools) use it: measured at stop 22 with
``experiments/time_limit_clock.py`` (150 CSAIL revisit pairs, triad with its 1 s limit, four
busy processes beside it, load 8-10), the wall clock's hard stop cut 14 matches and 12 answers
changed, the CPU clock's none. The CP-SAT backend's own search limit is the solver's wall
clock either way (it is given the time left on the chosen clock).
"""

from __future__ import annotations

import contextlib
import contextvars
import time
from collections.abc import Iterator

__all__ = ["now", "deadline_clock", "set_deadline_clock", "clock_name", "call_on_clock", "CLOCKS",
           "expired", "share", "note_timeout", "Chunks"]

#: The clocks a deadline can be read on: name -> function returning seconds.
CLOCKS = {"wall": time.perf_counter, "cpu": time.thread_time}
_CLOCK: contextvars.ContextVar[str] = contextvars.ContextVar("mcsmatch_deadline_clock",
                                                             default="wall")


def now() -> float:
    """The current instant on the deadline clock of this thread (see :func:`deadline_clock`)."""
    return CLOCKS[_CLOCK.get()]()


def clock_name() -> str:
    """``"wall"`` or ``"cpu"``: the deadline clock in force in this thread."""
    return _CLOCK.get()


@contextlib.contextmanager
def deadline_clock(name: str) -> Iterator[None]:
    """Read every deadline started inside the block on the clock ``name`` (``"wall"`` or
    ``"cpu"``; module docstring). Per thread (a :class:`contextvars.ContextVar`): another
    thread keeps its own. A deadline must be read on the clock it was set on: do not carry one
    out of the block.

    >>> with deadline_clock("cpu"):
    ...     clock_name()
    'cpu'
    >>> clock_name()
    'wall'
    """
    token = _CLOCK.set(_checked(name))
    try:
        yield
    finally:
        _CLOCK.reset(token)


def set_deadline_clock(name: str) -> None:
    """Use the clock ``name`` from now on in this thread: for a worker process's initializer or
    a task sent to a worker (:class:`mcsmatch.parallel.Runner`); elsewhere prefer the ``with``
    form, :func:`deadline_clock`."""
    _CLOCK.set(_checked(name))


def call_on_clock(clock: str, fn, *args):
    """``fn(*args)`` with its deadlines read on ``clock``: a task sent to another thread or
    process, which does not inherit the sender's :func:`deadline_clock` (``functools.partial(
    call_on_clock, clock_name(), fn)`` carries it; picklable when ``fn`` is).

    >>> import functools
    >>> with deadline_clock("cpu"):
    ...     task = functools.partial(call_on_clock, clock_name(), clock_name)
    >>> task()
    'cpu'
    """
    with deadline_clock(clock):
        return fn(*args)


def _checked(name: str) -> str:
    if name not in CLOCKS:
        raise ValueError(f"deadline clock must be one of {sorted(CLOCKS)}, got {name!r}")
    return name


def expired(deadline: float | None) -> bool:
    """Whether ``deadline`` (an instant of :func:`now`, or None: never) has passed."""
    return deadline is not None and now() > deadline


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
        An instant of :func:`now` (None: never stop; one range when ``first >= n``).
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
            t = now()
            yield start, end
            dt = now() - t
            if dt < 0.5 * self.target:
                size *= 2
            elif dt > 2.0 * self.target:
                size = max(1, size // 2)
            start = end
