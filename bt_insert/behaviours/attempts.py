"""The attempt log: the one writer of ``/insert/attempts``.

An insertion attempt spans several behaviours. Approach begins it; Contact, Spiral and
the later steps report what they measured and how they ended; the force guard marks it
when a safety rule fires. None of them writes the key: each calls the context's
:class:`AttemptLog`, which replaces the current (immutable) record with an updated copy,
so the list on the blackboard only ever changes as a whole and always in one place.

A new step of the attempt (seating the peg, say) subclasses
:class:`~bt_insert.behaviours.insertion.AttemptStep` with its own ``step`` name, reports
what it measures through :meth:`AttemptLog.report` (a new field on
:class:`~bt_insert.records.AttemptRecord`), and, if it ends pressed against the plate, adds
its outcome to :data:`IN_CONTACT_OUTCOMES`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Collection, Sequence
from typing import Any

from bt_insert import blackboard
from bt_insert.cell import Clock
from bt_insert.records import AttemptRecord

RUNNING = "running"
"""Outcome of an attempt that has not ended yet."""

IN_CONTACT_OUTCOMES: tuple[str, ...] = ("contact", "spiral", "seat", "verify")
"""Outcomes of the steps that end pressed against the plate: a safety fault that follows
overrides them, since it is most likely what they ran into."""


class AttemptLog:
    """Begins attempts and replaces the current record as the steps report.

    Args:
        clock: The cell's clock, for the start and end times.
        on_close: Completes a record as it closes, given it and every record (it last):
            the hole beliefs add the belief after the attempt's evidence.
    """

    def __init__(
        self,
        clock: Clock,
        on_close: Callable[[AttemptRecord, Sequence[AttemptRecord]], AttemptRecord] | None = None,
    ) -> None:
        self._clock = clock
        self._on_close = on_close
        self._board = blackboard.client("AttemptLog", "Attempt Log", write=("attempts",))

    def records(self) -> list[AttemptRecord]:
        """Every attempt so far, in order (empty before the first)."""
        if not self._board.exists("attempts"):
            return []
        return list(self._board.attempts)

    def current(self) -> AttemptRecord | None:
        """The latest attempt, running or not."""
        records = self.records()
        return records[-1] if records else None

    def running(self) -> AttemptRecord | None:
        """The latest attempt if it has not ended."""
        record = self.current()
        return record if record is not None and record.outcome == RUNNING else None

    def require_running(self) -> AttemptRecord:
        """The running attempt, for the steps that cannot work without one.

        Returns:
            The running record.

        Raises:
            MissingInputError: If no attempt is running; names the key and its writer.
        """
        record = self.running()
        if record is None:
            detail = "no attempt is running" if self.records() else "no attempt has begun"
            raise blackboard.MissingInputError(blackboard.KEYS["attempts"], detail)
        return record

    def begin(
        self,
        *,
        hole_rank: int,
        hole_index: int,
        yaw_rank: int,
        world_yaw: float,
        target_xyz: tuple[float, float, float],
    ) -> AttemptRecord:
        """Appends a new running attempt.

        Args:
            hole_rank: Rank of the hole in the hole ranking (0 = best).
            hole_index: Index of the candidate among the detections.
            yaw_rank: Rank of the yaw hypothesis (0 = best).
            world_yaw: Commanded tool yaw, radians.
            target_xyz: Hole position used for the approach, mm.

        Returns:
            The new record.
        """
        record = AttemptRecord(
            hole_rank=hole_rank,
            hole_index=hole_index,
            yaw_rank=yaw_rank,
            world_yaw=world_yaw,
            target_xyz=target_xyz,
            started_s=self._clock.now(),
        )
        self._board.attempts = [*self.records(), record]
        return record

    def report(self, **changes: Any) -> AttemptRecord | None:
        """Replaces the running attempt with a copy that has ``changes``.

        Args:
            **changes: Fields of :class:`~bt_insert.records.AttemptRecord` and their values.

        Returns:
            The new record, or None when no attempt is running (a step ticked on its own).

        Raises:
            TypeError: If a field does not exist.
        """
        record = self.running()
        if record is None:
            return None
        return self._replace_current(dataclasses.replace(record, **changes))

    def close(
        self, outcome: str, reason: str, *, supersede: Collection[str] = ()
    ) -> AttemptRecord | None:
        """Ends the running attempt with an outcome.

        Args:
            outcome: ``inserted`` or the failing step (``approach``, ``contact``, ...).
            reason: Human-readable reason.
            supersede: Outcomes of an already ended attempt that this one replaces.

        Returns:
            The closed record, or None when there was nothing to close.
        """
        record = self.current()
        if record is None or (record.outcome != RUNNING and record.outcome not in supersede):
            return None
        ended = dataclasses.replace(
            record, outcome=outcome, reason=reason, ended_s=self._clock.now()
        )
        if self._on_close is not None:
            ended = self._on_close(ended, [*self.records()[:-1], ended])
        return self._replace_current(ended)

    def _replace_current(self, record: AttemptRecord) -> AttemptRecord:
        # A new list each time: the tick log sees the change and readers never see a
        # record half-updated.
        self._board.attempts = [*self.records()[:-1], record]
        return record
