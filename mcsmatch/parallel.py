"""Run independent chunks of work serially, on a local dask cluster, or on an existing one.

All-pairs work over a run grows with the square of its length (issue 9 item 6). The runner here
is deliberately small: a pure function ``fn(context, chunk) -> result`` is applied to every
chunk, the shared ``context`` (scans, features, ...) is sent to each worker once, and the
results come back **in chunk order**, so the outcome is the same whatever ran it:

* ``jobs=1`` and no scheduler: a plain loop in this process (no dask needed);
* ``jobs=N``: a ``dask.distributed.LocalCluster`` of ``N`` single-threaded worker processes,
  started for the call and closed after it;
* ``scheduler="tcp://host:8786"``: an existing cluster (``dask scheduler`` and ``dask worker``
  processes started elsewhere; the workers need mcsmatch importable).

``fn`` must be importable by name (a module-level function) so that workers can unpickle it.
dask is imported only when a cluster is used. Each chunk runs on the caller's deadline clock
(:func:`mcsmatch.deadline_clock`: the command line's batch commands use the CPU clock, so that a
matcher's time limit cuts the same work on a busy worker as in a quiet loop).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Sequence
from typing import Any, TypeVar

from ._deadline import call_on_clock, clock_name
from .errors import MCSMatchError

__all__ = ["Runner", "map_chunks", "chunked"]

logger = logging.getLogger(__name__)

T = TypeVar("T")
R = TypeVar("R")


def chunked(items: Sequence[T], size: int) -> list[list[T]]:
    """Consecutive chunks of at most ``size`` items (the last may be shorter).

    >>> chunked([1, 2, 3, 4, 5], 2)
    [[1, 2], [3, 4], [5]]
    """
    if not isinstance(size, int) or size < 1:
        raise ValueError(f"chunk size must be a positive integer, got {size!r}")
    items = list(items)
    return [items[i:i + size] for i in range(0, len(items), size)]


class Runner:
    """Where chunks run: in process, on a LocalCluster, or on a given scheduler.

    Use as a context manager (the cluster, if any, lives until ``__exit__``), then call
    :meth:`map` as often as needed (the cluster is reused).

    Parameters
    ----------
    jobs : int
        Worker processes of a LocalCluster (``1``: no cluster, run in this process).
    scheduler : str, optional
        Address of an existing dask scheduler (``tcp://host:8786``); ``jobs`` is then ignored.
    timeout : float
        Seconds to wait for the scheduler to answer (10).

    Raises
    ------
    MCSMatchError
        ``jobs < 1``, dask missing, or the scheduler cannot be reached.

    Examples
    --------
    >>> with Runner(jobs=1) as runner:
    ...     runner.map(_sum_chunk, [[1, 2], [3]], context=10)
    [13, 13]
    """

    def __init__(self, jobs: int = 1, scheduler: str | None = None, *,
                 timeout: float = 10.0) -> None:
        if not isinstance(jobs, int) or jobs < 1:
            raise MCSMatchError(f"jobs must be a positive integer, got {jobs!r}")
        self.jobs = jobs
        self.scheduler = scheduler
        self.timeout = float(timeout)
        self._client = None
        self._cluster = None
        self._dask_level: int | None = None

    @property
    def distributed(self) -> bool:
        return self.scheduler is not None or self.jobs > 1

    def __enter__(self) -> Runner:
        if not self.distributed:
            return self
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError as exc:  # pragma: no cover - dask is a dependency
            raise MCSMatchError(f"parallel runs need dask.distributed ({exc})") from exc
        # dask's own config puts its loggers at INFO: a run would print forty lines of
        # scheduler and worker chatter through the CLI's handler. Keep them at WARNING (the
        # workers at ERROR: their shutdown heartbeats) unless mcsmatch itself logs INFO (-v);
        # a task's exception still reaches :meth:`map`, which raises it.
        chatty = logger.isEnabledFor(logging.INFO)
        dask_logger = logging.getLogger("distributed")
        self._dask_level = dask_logger.level
        if not chatty:
            dask_logger.setLevel(logging.WARNING)
        try:
            if self.scheduler is not None:
                self._client = Client(self.scheduler, timeout=f"{self.timeout}s")
            else:
                self._cluster = LocalCluster(
                    n_workers=self.jobs, threads_per_worker=1, processes=True,
                    dashboard_address=":0",
                    silence_logs=logging.INFO if chatty else logging.ERROR)
                self._client = Client(self._cluster)
        except (OSError, TimeoutError) as exc:
            self.__exit__(None, None, None)
            where = self.scheduler or f"a local cluster of {self.jobs} workers"
            raise MCSMatchError(f"cannot use dask scheduler {where}: {exc}") from exc
        logger.info("dask client %s", self._client)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None
        if self._dask_level is not None:
            logging.getLogger("distributed").setLevel(self._dask_level)
            self._dask_level = None

    @property
    def n_workers(self) -> int:
        """Workers that will run chunks (1 in process)."""
        if self._client is None:
            return 1
        return max(1, len(self._client.scheduler_info().get("workers", {})))

    def map(self, fn: Callable[[Any, T], R], chunks: Iterable[T], *,
            context: Any = None, progress: Callable[[int, int], None] | None = None
            ) -> list[R]:
        """``[fn(context, chunk) for chunk in chunks]``, wherever the runner runs them.

        The context is scattered to every worker once per call (broadcast), so it is pickled
        once rather than once per chunk. Results come back in chunk order; an exception in a
        chunk is raised here. ``progress(done, total)``, if given, is called in this process
        after each chunk finishes (in the order they finish on a cluster), counting chunks.
        """
        chunks = list(chunks)
        if not self.distributed:
            out = []
            for c in chunks:
                out.append(fn(context, c))
                if progress is not None:
                    progress(len(out), len(chunks))
            return out
        if self._client is None:
            raise MCSMatchError("Runner.map on a cluster needs the runner entered (with ...)")
        # a one-element list: the context travels as one object (a dict would be split into
        # one future per value)
        [ctx] = self._client.scatter([context], broadcast=True, hash=False)
        clock = clock_name()
        futures = [self._client.submit(call_on_clock, clock, fn, ctx, c, pure=False)
                   for c in chunks]
        try:
            if progress is not None:
                from distributed import as_completed

                for done, _ in enumerate(as_completed(futures), 1):
                    progress(done, len(futures))
            return self._client.gather(futures)
        finally:
            self._client.cancel(futures + [ctx])


def map_chunks(fn: Callable[[Any, T], R], chunks: Iterable[T], *, context: Any = None,
               jobs: int = 1, scheduler: str | None = None) -> list[R]:
    """One-shot form of :class:`Runner`: start, map, close."""
    with Runner(jobs, scheduler) as runner:
        return runner.map(fn, chunks, context=context)


def _sum_chunk(context: int, chunk: list[int]) -> int:
    """For the doctest: ``context + sum(chunk)``."""
    return context + sum(chunk)
