"""The control loop in its own process: the ControlLoop API across a process boundary.

The devices are a robot that takes every setpoint as its measured pose and a sensor that
reads a flat plate as a spring under the tool; the factory that opens them is a module
function, so the spawned control process can import it.
"""

from __future__ import annotations

import functools
import os
import signal
import time

import numpy as np
import pytest

from bt_insert.cell import WallClock, Wrench
from bt_insert.config import Config
from bt_insert.errors import DeviceError, InputError
from bt_insert.geometry import FloatArray, tool_down_pose
from bt_insert.motion.control_loop import MotionBusyError
from bt_insert.motion.loop_process import MotionDevices, ProcessControlLoop
from bt_insert.motion.primitives import GuardedDescend, MoveTo, PrimitiveStatus, SpiralSearch

PLATE_Z = 97.0
START = tool_down_pose(0.0, 0.0, 100.0, 0.0)
CYCLE_S = 0.004


class EchoRobot:
    """Takes every setpoint as its measured pose."""

    def __init__(self) -> None:
        self.pose = START.copy()

    @property
    def cycle_time(self) -> float:
        return CYCLE_S

    def read_pose(self) -> FloatArray:
        return self.pose.copy()

    def command(self, T_world_tool: FloatArray) -> None:
        self.pose = np.array(T_world_tool, dtype=float)

    def stop(self) -> None:
        pass


class PlateSensor:
    """A plate at ``PLATE_Z`` pushing back on the tool with ``stiffness`` N/mm."""

    def __init__(self, robot: EchoRobot, clock: WallClock, stiffness: float) -> None:
        self._robot, self._clock, self._stiffness = robot, clock, stiffness
        self.biased = False

    def samples_since(self, sequence: int) -> list[Wrench]:
        return [self.latest()]

    def latest(self) -> Wrench:
        depth = max(0.0, PLATE_Z - float(self._robot.pose[2, 3]))
        force = np.array([0.0, 0.0, -self._stiffness * depth])
        return Wrench(force, np.zeros(3), self._clock.now())

    def is_stale(self, now: float | None = None) -> bool:
        return False

    def bias(self) -> None:
        self.biased = True

    def clear_bias(self) -> None:
        self.biased = False

    def close(self) -> None:
        pass


def plate_devices(stiffness: float = 40.0) -> MotionDevices:
    clock = WallClock()
    robot = EchoRobot()
    return MotionDevices(robot, PlateSensor(robot, clock, stiffness), clock)


def broken_devices() -> MotionDevices:
    raise DeviceError("CAN channel can7 not found")


def test_primitives_run_in_the_control_process() -> None:
    config = Config()
    loop = ProcessControlLoop(plate_devices, config)
    try:
        assert loop.cycle_time == CYCLE_S and not loop.lockstep
        np.testing.assert_allclose(loop.robot.read_pose(), START)
        with pytest.raises(RuntimeError, match="start"):
            loop.run(GuardedDescend(config))
        loop.start()
        descend = loop.run(GuardedDescend(config))
        with pytest.raises(MotionBusyError, match="GuardedDescend is still running"):
            loop.run(GuardedDescend(config))
        assert descend.wait(10.0), descend.status
        assert descend.status is PrimitiveStatus.SUCCEEDED, descend.reason
        contact = descend.metrics.contact_height_mm
        assert contact is not None and abs(contact - PLATE_Z) < 0.1
        # The tree's views of the devices come from shared memory.
        assert abs(loop.robot.read_pose()[2, 3] - contact) < 0.1
        wrench = loop.ft_sensor.latest()
        assert wrench is not None and wrench.pressing_force > 0.5
        assert not loop.ft_sensor.is_stale()
        loop.ft_sensor.bias()
        spiral = loop.run(SpiralSearch(contact, config))
        deadline = time.monotonic() + 5.0
        while spiral.metrics.spiral_radius_mm < 0.5 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert spiral.status is PrimitiveStatus.RUNNING and loop.moving
        loop.cancel()
        assert spiral.status is PrimitiveStatus.CANCELLED  # at once, as on ControlLoop
        deadline = time.monotonic() + 5.0
        while loop.moving and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not loop.moving
        assert loop.cycles > 50 and loop.safety_fault is None
        assert len(loop.wakeup_lateness_s()) > 50
        far = tool_down_pose(0.0, 0.0, 5000.0, 0.0)
        with pytest.raises(InputError, match=r"motion\.workspace"):
            loop.run(MoveTo(far, config))
        with pytest.raises(RuntimeError, match="wall time"):
            loop.step()
    finally:
        loop.close()
    loop.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        loop.run(GuardedDescend(config))


def test_a_safety_abort_in_the_child_reaches_the_handle() -> None:
    config = Config()
    # A stiff plate: the first contact cycle already presses far above the force limit.
    loop = ProcessControlLoop(functools.partial(plate_devices, 1.0e5), config)
    try:
        loop.start()
        descend = loop.run(GuardedDescend(config))
        assert descend.wait(10.0)
        assert descend.status is PrimitiveStatus.FAILED and descend.safety
        assert "above safety.max_force_n" in descend.reason
        deadline = time.monotonic() + 2.0
        while loop.safety_fault is None and time.monotonic() < deadline:
            time.sleep(0.01)
        fault = loop.safety_fault
        assert fault is not None and fault.primitive == "GuardedDescend"
    finally:
        loop.close()


def test_a_dead_control_process_fails_the_motion() -> None:
    config = Config()
    loop = ProcessControlLoop(plate_devices, config)
    try:
        loop.start()
        move = loop.run(MoveTo(tool_down_pose(30.0, 0.0, 150.0, 0.0), config))
        time.sleep(0.05)
        os.kill(loop._process.pid, signal.SIGKILL)
        assert move.wait(5.0)
        assert move.status is PrimitiveStatus.FAILED and move.safety
        assert "control process stopped" in move.reason
        fault = loop.safety_fault
        assert fault is not None and "control process stopped" in fault.reason
        with pytest.raises(RuntimeError, match="process stopped"):
            loop.run(MoveTo(START, config))
    finally:
        loop.close()


def test_devices_that_do_not_open_name_the_error() -> None:
    with pytest.raises(DeviceError, match=r"could not open the devices.*can7"):
        ProcessControlLoop(broken_devices, Config())
