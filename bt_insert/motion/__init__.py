"""Motion: fixed-cycle control loop and the ruckig-based primitives.

The behaviours build primitives from the configuration and targets and hand them to the
:class:`ControlLoop`, which runs one at a time at the robot's cycle::

    loop = ControlLoop(cell, config)
    loop.start()
    handle = loop.run(GuardedDescend(config))
    ...  # lockstep: loop.step(config.cycles_per_tick) per tick; wall time: it runs itself
    if handle.done and handle.status is PrimitiveStatus.SUCCEEDED:
        contact_z = handle.metrics.contact_height_mm
"""

from bt_insert.motion.admittance import AdmittanceLaw, admittance_speed
from bt_insert.motion.control_loop import ControlLoop, MotionBusyError, MotionHandle, SafetyEvent
from bt_insert.motion.primitives import (
    GuardedDescend,
    MotionMetrics,
    MoveTo,
    Primitive,
    PrimitiveStatus,
    Reseat,
    Retract,
    SeatPush,
    SpiralSearch,
    Stop,
    Unload,
    Wiggle,
)
from bt_insert.motion.spiral import ArchimedeanSpiral
from bt_insert.motion.trajectory import CartesianGenerator, MotionState, TrajectoryError

__all__ = [
    "AdmittanceLaw",
    "ArchimedeanSpiral",
    "CartesianGenerator",
    "ControlLoop",
    "GuardedDescend",
    "MotionBusyError",
    "MotionHandle",
    "MotionMetrics",
    "MotionState",
    "MoveTo",
    "Primitive",
    "PrimitiveStatus",
    "Reseat",
    "Retract",
    "SafetyEvent",
    "SeatPush",
    "SpiralSearch",
    "Stop",
    "TrajectoryError",
    "Unload",
    "Wiggle",
    "admittance_speed",
]
