"""The worker: jobs run in the background, drain waits for them, queued jobs cancel."""

from __future__ import annotations

import threading

from bt_insert.worker import Worker


def test_drain_waits_for_every_job_and_queued_jobs_can_be_cancelled() -> None:
    worker = Worker(threads=1)
    gate = threading.Event()
    first = worker.submit(gate.wait, 10.0)
    second = worker.submit(lambda: 42)
    assert second.cancel()  # still queued behind the first job
    gate.set()
    worker.drain()
    assert first.done() and first.result() is True
    assert second.cancelled()
    third = worker.submit(lambda: 7)
    worker.drain()
    assert third.result() == 7
    worker.close()
