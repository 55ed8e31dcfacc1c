"""The real cell: MELFA arm, RealSense wrist camera and Robotous RFT sensor on CAN."""

from __future__ import annotations

from collections.abc import Callable

from bt_insert.cell import Cell, WallClock
from bt_insert.config import Config
from bt_insert.drivers.melfa import MelfaRobot
from bt_insert.drivers.realsense import RealSenseCamera


def build_real_cell(config: Config) -> Cell:
    """Connects every device of ``config.cell`` and bundles them.

    The robot is connected first (the handshake reads its pose, which the camera needs
    at capture), then the force-torque sensor is started, then the camera. When one
    device fails, those already open are released before the error propagates.

    Args:
        config: Full configuration with ``cell.kind: real``.

    Returns:
        The cell; :meth:`Cell.close` stops the camera, the sensor and then the robot
        (sending the MELFA end command).

    Raises:
        DeviceError: If a device cannot be reached or pyrealsense2 is missing.
    """
    from bt_insert.drivers.rft import RFTSensor

    clock = WallClock()
    closers: list[Callable[[], None]] = []
    try:
        robot = MelfaRobot(config.cell.robot)
        robot.connect()
        closers.append(robot.close)
        ft_sensor = RFTSensor.from_config(
            config.cell.ft, clock, stale_periods=config.safety.stale_periods, threaded=True
        )
        closers.append(ft_sensor.close)
        ft_sensor.start()
        camera = RealSenseCamera.open(config.cell.camera, robot, config.cell.hand_eye, clock)
        closers.append(camera.close)
    except BaseException:
        while closers:
            closers.pop()()
        raise
    return Cell(
        robot=robot,
        camera=camera,
        ft_sensor=ft_sensor,
        clock=clock,
        T_tool_camera=config.cell.hand_eye,
        closers=closers,
    )
