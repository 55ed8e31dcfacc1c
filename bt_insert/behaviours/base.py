"""Two base behaviours: one that runs a motion primitive, one that runs a background job.

Both keep ``update()`` non-blocking: motion runs in the control loop, jobs on the worker;
``update()`` polls and returns RUNNING meanwhile. Preemption (``terminate(INVALID)``)
cancels the motion (the loop ramps it to a stop) or the job.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future
from typing import Any, Generic, TypeVar

import py_trees
from py_trees.common import Status

from bt_insert.behaviours.context import Context, context_from
from bt_insert.errors import BtInsertError
from bt_insert.motion.primitives import PrimitiveStatus

T = TypeVar("T")


class ContextBehaviour(py_trees.behaviour.Behaviour):
    """A behaviour that receives the run-time :class:`Context` in ``setup()``.

    Args:
        name: Behaviour name (alphanumeric and spaces: dot output breaks on ``:``).
    """

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self._context: Context | None = None

    def setup(self, **kwargs: Any) -> None:
        """Stores the context passed as ``setup(context=...)``."""
        self._context = context_from(kwargs, self.name)

    @property
    def context(self) -> Context:
        """The run-time context.

        Raises:
            RuntimeError: If ``setup()`` was not called.
        """
        if self._context is None:
            raise RuntimeError(f"{self.name}: setup(context=...) was not called")
        return self._context


class MotionBehaviour(ContextBehaviour):
    """Runs one motion primitive in the control loop.

    Subclasses implement :meth:`make_primitive` and may override :meth:`on_success`,
    :meth:`on_failure` and :meth:`progress`.
    """

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.handle: Any = None

    def make_primitive(self) -> Any:
        """Builds the primitive to run.

        Returns:
            The primitive.

        Raises:
            BtInsertError: When the inputs are missing or invalid; the message becomes the
                feedback and the behaviour fails.
        """
        raise NotImplementedError

    def initialise(self) -> None:
        """Starts the primitive."""
        self.handle = None
        try:
            self.handle = self.context.loop.run(self.make_primitive())
        except BtInsertError as error:
            self.feedback_message = str(error)
            self.on_failure(str(error))

    def update(self) -> Status:
        """Polls the primitive."""
        if self.handle is None:
            return Status.FAILURE
        status = self.handle.status
        if status == PrimitiveStatus.RUNNING:
            self.feedback_message = self.progress()
            return Status.RUNNING
        if status == PrimitiveStatus.SUCCEEDED:
            return self.on_success()
        self.feedback_message = self.handle.reason or status.name.lower()
        self.on_failure(self.feedback_message)
        return Status.FAILURE

    def terminate(self, new_status: Status) -> None:
        """Cancels the motion when preempted, so the robot never keeps moving."""
        if new_status == Status.INVALID and self.handle is not None and not self.handle.done:
            self.context.loop.cancel()
            self.feedback_message = "preempted: motion cancelled"

    def progress(self) -> str:
        """Feedback while running."""
        return f"moving ({self.handle.metrics.elapsed_s:.2f} s)"

    def on_success(self) -> Status:
        """Called once when the primitive succeeded; returns the behaviour's status."""
        self.feedback_message = (
            self.handle.reason or f"done in {self.handle.metrics.elapsed_s:.2f} s"
        )
        return Status.SUCCESS

    def on_failure(self, reason: str) -> None:
        """Called once when the primitive failed or could not start."""


class WorkerBehaviour(ContextBehaviour, Generic[T]):
    """Runs one job on the worker and turns its result into a status.

    Subclasses implement :meth:`prepare` (on the tree thread: read the blackboard and
    return the job) and :meth:`on_result`.
    """

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self._future: Future[T] | None = None

    def prepare(self) -> Callable[[], T]:
        """Reads the inputs and returns the job to run in the background.

        Returns:
            A callable without arguments.

        Raises:
            BtInsertError: When the inputs are missing; the behaviour fails with the message.
        """
        raise NotImplementedError

    def on_result(self, result: T) -> Status:
        """Stores the job's result; returns the behaviour's status."""
        raise NotImplementedError

    def initialise(self) -> None:
        """Submits the job."""
        self._future = None
        try:
            job = self.prepare()
        except BtInsertError as error:
            self.feedback_message = str(error)
            return
        self._future = self.context.worker.submit(job)
        self.feedback_message = "working"

    def update(self) -> Status:
        """Polls the job."""
        if self._future is None:
            return Status.FAILURE
        if not self._future.done():
            return Status.RUNNING
        error = self._future.exception()
        if error is not None:
            self.feedback_message = f"{type(error).__name__}: {error}"
            self.logger.error(self.feedback_message)
            return Status.FAILURE
        return self.on_result(self._future.result())

    def terminate(self, new_status: Status) -> None:
        """Cancels the job when preempted."""
        if new_status == Status.INVALID and self._future is not None and not self._future.done():
            self._future.cancel()
            self.feedback_message = "preempted: job cancelled"
