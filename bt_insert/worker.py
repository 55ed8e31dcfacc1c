"""Background work for behaviours whose ``update()`` must not block.

Perception and scoring run on a :class:`Worker`; a behaviour submits a job in
``initialise()`` and polls the future in ``update()``. A preempted behaviour cancels its
job if it has not started; a running job finishes and its result is dropped. In lockstep
simulation the runner calls :meth:`Worker.drain` between ticks, so every job finishes
within the tick that started it and runs are reproducible; on a real cell jobs simply run
while the tree ticks.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor, wait
from typing import Any, TypeVar

T = TypeVar("T")


class Worker:
    """A small thread pool that remembers its outstanding jobs.

    Args:
        threads: Number of worker threads.
        wrap_job: Applied to every job before it is scheduled (the simulated cell's fault
            injection); None runs jobs as given.
    """

    def __init__(
        self,
        threads: int = 1,
        wrap_job: Callable[[Callable[..., Any]], Callable[..., Any]] | None = None,
    ) -> None:
        self._pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="bt_insert_worker")
        self._wrap = wrap_job
        self._pending: set[Future[Any]] = set()
        self._lock = threading.Lock()

    def submit(self, fn: Callable[..., T], *args: Any, **kwargs: Any) -> Future[T]:
        """Schedules ``fn(*args, **kwargs)``.

        Args:
            fn: The job.
            *args: Positional arguments.
            **kwargs: Keyword arguments.

        Returns:
            Its future.
        """
        job = fn if self._wrap is None else self._wrap(fn)
        future = self._pool.submit(job, *args, **kwargs)
        with self._lock:
            self._pending.add(future)
        future.add_done_callback(self._forget)
        return future

    def _forget(self, future: Future[Any]) -> None:
        with self._lock:
            self._pending.discard(future)

    def drain(self) -> None:
        """Blocks until every submitted job has finished (lockstep runner only)."""
        with self._lock:
            pending = list(self._pending)
        if pending:
            wait(pending)

    def close(self) -> None:
        """Cancels queued jobs and waits for running ones."""
        self._pool.shutdown(wait=True, cancel_futures=True)
