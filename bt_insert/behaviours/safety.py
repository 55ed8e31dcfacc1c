"""The force guard: runs beside the work and halts everything on a safety event or a
device fault."""

from __future__ import annotations

from py_trees.common import Status

from bt_insert import blackboard
from bt_insert.behaviours.attempts import IN_CONTACT_OUTCOMES
from bt_insert.behaviours.base import ContextBehaviour
from bt_insert.motion.control_loop import safety_violation


class ForceGuard(ContextBehaviour):
    """RUNNING while forces are within limits, data is fresh and no device failed;
    FAILURE otherwise.

    The control loop aborts motion within the cycle in which a limit is crossed; this
    guard turns that into the tree's failure and catches what happens between motions.
    A device or service fault in any behaviour (a camera without frames, a scorer that
    timed out) ends the run too: the episode is a fault whatever follows, so the arm
    must not go on to the next hypothesis.
    """

    def __init__(self, name: str = "Force Guard") -> None:
        super().__init__(name)
        self.board = blackboard.attach(self, write=("safety_fault",))

    def update(self) -> Status:
        """Checks the loop's safety fault, then the latest sample."""
        context = self.context
        sensor = context.cell.ft_sensor
        latest = None
        event = context.loop.safety_fault
        device = next((e for e in context.errors if e.device_fault), None)
        if event is not None:
            reason: str | None = f"{event.primitive}: {event.reason}"
        elif device is not None:
            reason = f"device fault in {device.behaviour}: {device.message}"
        else:
            try:
                latest = sensor.latest()
                stale = sensor.is_stale()
            except Exception as error:
                # A sensor that cannot be read is a fault like any other, never a crash.
                reason = f"force-torque sensor read failed: {type(error).__name__}: {error}"
            else:
                # The same rules the control loop applies every cycle, between motions too.
                reason = safety_violation(latest, stale, context.config)
        if reason is None and latest is not None:
            self.feedback_message = f"|F|={latest.force_norm:.2f} N"
            return Status.RUNNING
        # safety_violation reports a missing sample as stale; never run without one.
        reason = reason or "no force-torque sample"
        context.loop.cancel()
        self.board.safety_fault = reason
        context.attempts.close("safety", reason, supersede=IN_CONTACT_OUTCOMES)
        self.feedback_message = f"halted: {reason}"
        return Status.FAILURE
