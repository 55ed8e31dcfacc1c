"""Cell protocols: what the executive needs from a robot, a camera, a force-torque
sensor and a clock, and the ``Cell`` that bundles them.

Drivers (``bt_insert.drivers``) and the simulator (``bt_insert.sim``) implement these
protocols. Only :func:`bt_insert.factory.build_cell` knows that either exists.

Frames and signs (see :mod:`bt_insert.geometry` for units):

* ``Robot.read_pose`` returns ``T_world_tool``: the tool centre point at the peg tip,
  tool z pointing out of the flange towards the workpiece.
* ``Wrench.force`` is the force the environment applies on the tool, in the tool frame.
  Pressing the peg down on a surface therefore reads ``Fz < 0``;
  :attr:`Wrench.pressing_force` gives it as a positive number.
* ``RGBDFrame.T_world_camera`` is the pose of the optical frame (x right, y down,
  z forward) at capture; depth is in millimetres along the optical axis, 0 = no depth.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from bt_insert.errors import InputError
from bt_insert.geometry import invert, transform_points
from bt_insert.records import EpisodeBelief

_T = TypeVar("_T")

AXES = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")


@runtime_checkable
class Clock(Protocol):
    """Source of time for the whole cell: wall time or lockstep virtual time."""

    @property
    def is_virtual(self) -> bool:
        """True when time only advances when the simulation is stepped."""
        ...

    def now(self) -> float:
        """Current time in seconds (monotonic)."""
        ...


class WallClock:
    """Monotonic wall-clock time."""

    @property
    def is_virtual(self) -> bool:
        """Always False."""
        return False

    def now(self) -> float:
        """Returns ``time.monotonic()``."""
        return time.monotonic()


class VirtualClock:
    """Lockstep virtual time; advances only when :meth:`advance` is called.

    Args:
        start: Initial time in seconds.
    """

    def __init__(self, start: float = 0.0) -> None:
        self._now = float(start)

    @property
    def is_virtual(self) -> bool:
        """Always True."""
        return True

    def now(self) -> float:
        """Current virtual time in seconds."""
        return self._now

    def advance(self, dt: float) -> float:
        """Moves time forward.

        Args:
            dt: Step in seconds, non-negative.

        Returns:
            The new time.

        Raises:
            ValueError: If ``dt`` is negative or not finite.
        """
        if not math.isfinite(dt) or dt < 0.0:
            raise ValueError(f"VirtualClock.advance: dt must be finite and >= 0, got {dt}")
        self._now += dt
        return self._now


@dataclass(frozen=True)
class Wrench:
    """One force-torque sample.

    Attributes:
        force: Fx, Fy, Fz in newtons (environment on tool, tool frame).
        torque: Tx, Ty, Tz in newton metres.
        timestamp: Clock time of reception in seconds.
        overload: Names of the axes whose overload bit was set (subset of ``AXES``).
        sequence: Number of the sample in its sensor's stream, counting from 1 and never
            reset (a tare does not restart it); 0 when the source does not number samples.
    """

    force: NDArray[np.float64]
    torque: NDArray[np.float64]
    timestamp: float
    overload: tuple[str, ...] = ()
    sequence: int = 0

    @property
    def pressing_force(self) -> float:
        """Force pressing the tool onto the workpiece along its axis, N (>= 0 in contact)."""
        return float(-self.force[2])

    @property
    def force_norm(self) -> float:
        """Magnitude of the force vector in N (computed once: the loop, the guard and the
        metrics all ask every cycle)."""
        # Kept beside the fields rather than by functools.cached_property, which takes a
        # lock on every read before Python 3.12.
        norm: float | None = self.__dict__.get("_force_norm")
        if norm is None:
            norm = float(np.linalg.norm(self.force))
            object.__setattr__(self, "_force_norm", norm)
        return norm


@runtime_checkable
class ForceTorqueSensor(Protocol):
    """A wrist force-torque sensor."""

    def latest(self) -> Wrench | None:
        """Most recent complete sample, or None before the first one."""
        ...

    def samples_since(self, sequence: int) -> list[Wrench]:
        """The samples numbered after ``sequence`` that the sensor still holds, oldest first.

        A reader that checks every sample (the control loop's safety rules) passes the
        :attr:`Wrench.sequence` of the last one it saw, so nothing that arrived between two
        of its cycles goes unseen. A gap in the numbers of what is returned means samples
        were no longer held (or never reached this reader).

        Args:
            sequence: The last sample already seen; 0 for everything held.
        """
        ...

    def bias(self) -> None:
        """Tares the sensor: subsequent samples read zero under the current load."""
        ...

    def clear_bias(self) -> None:
        """Removes the tare."""
        ...

    def is_stale(self, now: float | None = None) -> bool:
        """True when no complete sample arrived within the configured number of periods."""
        ...

    def close(self) -> None:
        """Stops streaming and releases the device."""
        ...


@runtime_checkable
class Robot(Protocol):
    """An arm that takes one Cartesian setpoint per control cycle."""

    @property
    def cycle_time(self) -> float:
        """Control cycle in seconds (MELFA: 0.0035 or 0.0071)."""
        ...

    def read_pose(self) -> NDArray[np.float64]:
        """Latest measured ``T_world_tool`` (4x4)."""
        ...

    def command(self, T_world_tool: NDArray[np.float64]) -> None:
        """Sends the setpoint of the current cycle.

        Raises:
            DeviceError: If the robot is faulted or the setpoint is refused.
        """
        ...

    def stop(self) -> None:
        """Stops streaming setpoints; the robot holds its last commanded pose."""
        ...


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of a colour-aligned depth camera.

    Attributes:
        width: Image width in pixels.
        height: Image height in pixels.
        fx: Focal length along x in pixels.
        fy: Focal length along y in pixels.
        cx: Principal point x in pixels.
        cy: Principal point y in pixels.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise InputError(
                f"camera intrinsics: image size must be positive, got {self.width}x{self.height}"
            )
        if not (self.fx > 0 and self.fy > 0):
            raise InputError(
                f"camera intrinsics: focal lengths must be positive, got fx={self.fx} fy={self.fy}"
            )

    @property
    def K(self) -> NDArray[np.float64]:  # noqa: N802 - the camera matrix is K everywhere
        """3x3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def d435_1280x720(cls) -> CameraIntrinsics:
        """Nominal Intel RealSense D435 colour intrinsics at 1280x720."""
        return cls(width=1280, height=720, fx=920.0, fy=920.0, cx=639.5, cy=359.5)

    def scaled(self, width: int, height: int) -> CameraIntrinsics:
        """Intrinsics of the same lens at another resolution.

        Args:
            width: New width in pixels.
            height: New height in pixels.

        Returns:
            Scaled intrinsics.
        """
        sx, sy = width / self.width, height / self.height
        return CameraIntrinsics(
            width=width,
            height=height,
            fx=self.fx * sx,
            fy=self.fy * sy,
            cx=(self.cx + 0.5) * sx - 0.5,
            cy=(self.cy + 0.5) * sy - 0.5,
        )


@dataclass
class RGBDFrame:
    """One colour-aligned RGB-D capture.

    Attributes:
        rgb: (H, W, 3) uint8 image, RGB order.
        depth_mm: (H, W) uint16 depth along the optical axis in mm; 0 where missing.
        intrinsics: Intrinsics of both images.
        T_world_camera: Pose of the optical frame at capture.
        timestamp: Clock time of capture in seconds.
    """

    rgb: NDArray[np.uint8]
    depth_mm: NDArray[np.uint16]
    intrinsics: CameraIntrinsics
    T_world_camera: NDArray[np.float64]
    timestamp: float = 0.0

    def check(self) -> RGBDFrame:
        """Validates shapes and types.

        Returns:
            self, for chaining.

        Raises:
            InputError: On an empty image, mismatched sizes or wrong dtypes.
        """
        if self.intrinsics is None:
            raise InputError("RGBDFrame: missing intrinsics")
        if self.depth_mm is None or self.depth_mm.size == 0:
            raise InputError("RGBDFrame: empty depth image")
        if self.depth_mm.ndim != 2:
            raise InputError(f"RGBDFrame: depth must be 2-D, got shape {self.depth_mm.shape}")
        if self.rgb is None or self.rgb.ndim != 3 or self.rgb.shape[2] != 3:
            shape = None if self.rgb is None else self.rgb.shape
            raise InputError(f"RGBDFrame: rgb must be (H, W, 3), got shape {shape}")
        if self.rgb.shape[:2] != self.depth_mm.shape:
            raise InputError(
                f"RGBDFrame: rgb {self.rgb.shape[1]}x{self.rgb.shape[0]} and depth "
                f"{self.depth_mm.shape[1]}x{self.depth_mm.shape[0]} differ in size"
            )
        h, w = self.depth_mm.shape
        if (w, h) != (self.intrinsics.width, self.intrinsics.height):
            raise InputError(
                f"RGBDFrame: images are {w}x{h} but intrinsics say "
                f"{self.intrinsics.width}x{self.intrinsics.height}"
            )
        if not np.any(self.depth_mm):
            raise InputError("RGBDFrame: depth image has no valid pixel")
        return self


@dataclass(frozen=True)
class CaptureRegion:
    """A hint to a camera: the caller only needs the pixels that show this world sphere.

    A real camera returns its full frame anyway; the simulated one renders only the
    pixels inside the region's projection and leaves the rest empty (depth 0), which is
    what makes close-up views cheap to simulate.

    Attributes:
        center_world: (3,) centre of the sphere in the world, mm.
        radius_mm: Its radius.
    """

    center_world: NDArray[np.float64]
    radius_mm: float

    def pixel_box(
        self, intrinsics: CameraIntrinsics, T_world_camera: NDArray[np.float64]
    ) -> tuple[int, int, int, int] | None:
        """Pixel box ``(x0, y0, x1, y1)`` (end exclusive) covering the sphere's projection.

        Args:
            intrinsics: Camera intrinsics.
            T_world_camera: Camera pose.

        Returns:
            The box clipped to the image, or None when the sphere is not in front of the
            camera or misses the image.
        """
        center = transform_points(invert(T_world_camera), np.asarray(self.center_world, float))
        r = float(self.radius_mm)
        if center[2] - r <= 1e-6:
            return None
        corners = center + r * np.array(
            [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float
        )
        u = intrinsics.fx * corners[:, 0] / corners[:, 2] + intrinsics.cx
        v = intrinsics.fy * corners[:, 1] / corners[:, 2] + intrinsics.cy
        x0 = max(0, int(np.floor(u.min())))
        y0 = max(0, int(np.floor(v.min())))
        x1 = min(intrinsics.width, int(np.ceil(u.max())) + 1)
        y1 = min(intrinsics.height, int(np.ceil(v.max())) + 1)
        if x0 >= x1 or y0 >= y1:
            return None
        return x0, y0, x1, y1


@runtime_checkable
class Camera(Protocol):
    """An RGB-D camera whose world pose at capture is known."""

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Intrinsics of the aligned colour and depth images."""
        ...

    def capture(self, region: CaptureRegion | None = None) -> RGBDFrame:
        """Captures one aligned RGB-D frame with the camera's world pose at that instant.

        Args:
            region: Optional hint of the part of the scene the caller needs; pixels outside
                it may be left empty. A camera is free to ignore it.
        """
        ...


@runtime_checkable
class PegViewCamera(Protocol):
    """A camera that views the held peg's tip from below (a peg camera)."""

    def capture_cross(self) -> RGBDFrame:
        """Looks straight up at the tip."""
        ...

    def capture_angled(self, angle_deg: float = 30.0) -> RGBDFrame:
        """Looks up at the tip from ``angle_deg`` off the peg axis."""
        ...


@runtime_checkable
class GroundTruth(Protocol):
    """A simulator's truth about an episode, for tests and evaluation only.

    The runner writes both into ``summary.json``; the executive never reads either.
    """

    def summary(self) -> dict[str, Any]:
        """JSON-friendly truth: the scene, where the peg is, the errors drawn."""
        ...

    def error_budget(self, belief: EpisodeBelief) -> dict[str, Any]:
        """What the executive believed against the truth: localisation, yaw and in-hand
        estimate errors, forces.

        Args:
            belief: What the executive believed at the end of the episode.
        """
        ...


class ServiceFaults(Protocol):
    """Wraps the services of an episode with injected faults (simulation only)."""

    def wrap_scorer(self, scorer: _T) -> _T:
        """The scorer the behaviours use instead of ``scorer``."""
        ...

    def wrap_job(self, fn: Callable[..., _T]) -> Callable[..., _T]:
        """The background job run instead of ``fn``."""
        ...


@dataclass
class Cell:
    """The robot cell as the executive sees it.

    Attributes:
        robot: The arm.
        camera: The wrist RGB-D camera.
        ft_sensor: The wrist force-torque sensor.
        clock: Time source shared by all devices.
        T_tool_camera: Hand-eye transform (camera optical frame in the tool frame).
        peg_camera: Optional camera that views the grasped peg (cross-section and angled).
        peg_seated_depth_mm: Insertion depth of the held plug (how deep its tip goes into
            its receptacle when seated), when the cell knows it; the configuration's
            ``insertion.seat.depth_mm`` takes precedence.
        peg_free_set_mm: Free set of the held plug in its mate, when the cell knows it:
            ``(N, 2)`` polygon vertices in the plug's frame, mm, the positions of its centre
            where it fits (:mod:`bt_insert.motion.fit`); the configuration's
            ``insertion.wiggle.free_set_mm`` and ``expected_play_mm`` take precedence.
        advance: In lockstep simulation, moves the world forward by ``dt`` seconds
            (robot integration, contact, sensor frames, clock). None on a real cell.
        ground_truth: Simulator-only access to the true scene state, for tests and
            evaluation (a :class:`GroundTruth`, with more for tests). The executive never
            reads it.
        closers: Functions called by :meth:`close`, last registered first.
        control_loop: A control loop the cell comes with, when the loop must own the arm
            and the sensor (the real cell's loop in a process of its own, whose robot and
            sensor are what :attr:`robot` and :attr:`ft_sensor` show); None lets the
            runner build a :class:`~bt_insert.motion.control_loop.ControlLoop` on the cell.
        service_faults: Faults the simulated cell injects into the services the runner
            builds for it (the scorer, background jobs): a :class:`ServiceFaults`. None on
            a real cell.
    """

    robot: Robot
    camera: Camera
    ft_sensor: ForceTorqueSensor
    clock: Clock
    T_tool_camera: NDArray[np.float64]
    peg_camera: PegViewCamera | None = None
    peg_seated_depth_mm: float | None = None
    peg_free_set_mm: NDArray[np.float64] | None = None
    advance: Callable[[float], None] | None = None
    ground_truth: Any = None
    closers: list[Callable[[], None]] = field(default_factory=list)
    control_loop: Any = None
    service_faults: ServiceFaults | None = None

    @property
    def lockstep(self) -> bool:
        """True when the cell runs in lockstep virtual time."""
        return self.advance is not None

    def close(self) -> None:
        """Stops the robot and releases every device; safe to call twice.

        Every closer runs even when the robot or an earlier closer fails; the first
        failure is raised once all have run.

        Raises:
            Exception: The first exception raised by ``robot.stop()`` or a closer.
        """
        first: Exception | None = None
        steps: list[Callable[[], None]] = [self.robot.stop]
        while steps or self.closers:
            step = steps.pop() if steps else self.closers.pop()
            try:
                step()
            except Exception as error:
                first = first or error
        if first is not None:
            raise first
