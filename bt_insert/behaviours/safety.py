"""The force guard: runs beside the work and halts everything on a safety event."""

from __future__ import annotations

from py_trees.common import Status

from bt_insert import blackboard
from bt_insert.behaviours.base import ContextBehaviour
from bt_insert.cell import Wrench


def safety_violation(
    wrench: Wrench | None,
    stale: bool,
    max_force_n: float,
    max_torque_nm: float,
) -> str | None:
    """Why the current force-torque state is unsafe, or None when it is fine.

    Args:
        wrench: Latest sample (None before the first one).
        stale: Whether the sensor reports stale data.
        max_force_n: Force limit.
        max_torque_nm: Torque limit.

    Returns:
        A reason, or None.
    """
    if stale:
        return "force-torque data is stale"
    if wrench is None:
        return None
    if wrench.overload:
        return f"force-torque sensor overload on {', '.join(wrench.overload)}"
    force = wrench.force_norm
    if force > max_force_n:
        return f"force {force:.2f} N above the limit {max_force_n:.2f} N"
    torque = float((wrench.torque**2).sum() ** 0.5)
    if torque > max_torque_nm:
        return f"torque {torque:.3f} N m above the limit {max_torque_nm:.3f} N m"
    return None


class ForceGuard(ContextBehaviour):
    """RUNNING while forces are within limits and data is fresh; FAILURE otherwise.

    The control loop aborts motion within the cycle in which a limit is crossed; this
    guard turns that into the tree's failure and catches what happens between motions.
    """

    def __init__(self, name: str = "Force Guard") -> None:
        super().__init__(name)
        self.board = blackboard.attach(self, read=("attempts",), write=("safety_fault", "attempts"))

    def update(self) -> Status:
        """Checks the loop's safety fault, then the latest sample."""
        context = self.context
        safety = context.config.safety
        sensor = context.cell.ft_sensor
        event = context.loop.safety_fault
        reason = None if event is None else f"{event.primitive}: {event.reason}"
        if reason is None:
            reason = safety_violation(
                sensor.latest(), sensor.is_stale(), safety.max_force_n, safety.max_torque_nm
            )
        if reason is None:
            latest = sensor.latest()
            self.feedback_message = "ok" if latest is None else f"|F|={latest.force_norm:.2f} N"
            return Status.RUNNING
        context.loop.cancel()
        self.board.safety_fault = str(reason)
        if self.board.exists("attempts") and self.board.attempts:
            record = self.board.attempts[-1]
            if record.outcome in ("running", "contact", "spiral"):
                record.outcome = "safety"
                record.reason = str(reason)
                record.ended_s = context.cell.clock.now()
        self.feedback_message = f"halted: {reason}"
        return Status.FAILURE
