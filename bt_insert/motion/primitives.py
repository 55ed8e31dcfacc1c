"""Motion primitives: state machines from (measured pose, wrench) to one setpoint per cycle.

A primitive holds no reference to hardware. The control loop calls :meth:`Primitive.begin`
with the commanded state when the primitive takes over, then :meth:`Primitive.update` once
per cycle with the measured pose and the latest wrench; each update returns the next
commanded state, produced by ruckig. A primitive sets its own status when it succeeds or
fails; safety aborts and cancels come from the loop.

All primitives assume a tool pointing down while in contact (``tool_down_pose``): pressing
is along world -z, and the pressing force is :attr:`~bt_insert.cell.Wrench.pressing_force`.
"""

from __future__ import annotations

import enum
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
import ruckig
from numpy.typing import ArrayLike

from bt_insert.cell import Wrench
from bt_insert.config import Config
from bt_insert.errors import InputError
from bt_insert.geometry import FloatArray, check_transform, rotation_vector
from bt_insert.motion.admittance import AdmittanceLaw
from bt_insert.motion.spiral import ArchimedeanSpiral
from bt_insert.motion.trajectory import CartesianGenerator, MotionState, direction_scales

_Z = 2
_ALL_AXES = (0, 1, 2, 3, 4, 5)
_EQUAL_SHARES = np.full(3, 1.0 / math.sqrt(3.0))
_SPIRAL_LOOKAHEAD_CYCLES = 5
"""The spiral target leads the tool by a few cycles: ruckig then tracks it within ~0.04 mm
at constant speed, where a one-cycle lead makes the speed oscillate by +-40 %."""
_PROGRESS_MM = 0.01
"""A paused spiral counts as sinking while the tool gets this much lower."""
_PAUSE_FORCE_FRACTION = 0.5
"""Below this share of the contact force the peg has lost its support (it is falling into
a hole): the spiral pauses at once, before the drop shows in z, so the setpoint does not
drag a captured peg sideways."""


class PrimitiveStatus(enum.Enum):
    """Outcome of a primitive."""

    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"


@dataclass
class MotionMetrics:
    """What a primitive measured while it ran.

    Attributes:
        contact_height_mm: World z of the tool when contact settled (GuardedDescend), or
            the contact height a spiral searched at; None when not applicable.
        spiral_radius_mm: Radius of the spiral reached, mm.
        spiral_turns: Turns of the spiral reached.
        elapsed_s: Time since the primitive began, s.
        peak_force_n: Largest force magnitude read while it ran, N.
        cycles: Control cycles it ran.
    """

    contact_height_mm: float | None = None
    spiral_radius_mm: float = 0.0
    spiral_turns: float = 0.0
    elapsed_s: float = 0.0
    peak_force_n: float = 0.0
    cycles: int = 0


def pose_error(T_a: ArrayLike, T_b: ArrayLike) -> tuple[float, float]:
    """Distance between two poses.

    Args:
        T_a: 4x4 pose.
        T_b: 4x4 pose.

    Returns:
        Position error in mm and rotation angle between the orientations in rad.
    """
    A = np.asarray(T_a, dtype=float)
    B = np.asarray(T_b, dtype=float)
    position = float(np.linalg.norm(A[:3, 3] - B[:3, 3]))
    angle = float(np.linalg.norm(rotation_vector(A[:3, :3] @ B[:3, :3].T)))
    return position, angle


class Primitive(ABC):
    """Base of every motion primitive; single use.

    Args:
        config: Full configuration (limits, insertion parameters).
        name: Name shown in handles and reasons.

    Attributes:
        relieves_force: True for primitives that only move away from contact or stop
            (Retract, Stop); the loop does not abort them on the force limit, so a jammed
            peg can still be backed out.
    """

    relieves_force = False

    def __init__(self, config: Config, name: str) -> None:
        self.name = name
        self.config = config
        self.status = PrimitiveStatus.RUNNING
        self.reason = ""
        self.metrics = MotionMetrics()
        self._generator: CartesianGenerator | None = None
        self._start_time = 0.0

    @property
    def done(self) -> bool:
        """True once the primitive left RUNNING."""
        return self.status is not PrimitiveStatus.RUNNING

    @property
    def generator(self) -> CartesianGenerator:
        """The trajectory generator; exists after :meth:`begin`.

        Raises:
            RuntimeError: Before :meth:`begin`.
        """
        if self._generator is None:
            raise RuntimeError(f"{self.name}: not started")
        return self._generator

    def workspace_points(self, start: MotionState) -> FloatArray:
        """Extreme positions the primitive may command from ``start``, for the workspace check.

        Args:
            start: Commanded state the primitive would begin from.

        Returns:
            (N, 3) positions in mm; the loop refuses the primitive if any is outside.

        Raises:
            InputError: If the targets make no sense from ``start``.
        """
        return start.position.reshape(1, 3).copy()

    def begin(self, start: MotionState, cycle_time: float, now: float) -> None:
        """Takes over from the commanded state.

        Args:
            start: Current commanded state (pose, velocity, acceleration).
            cycle_time: Control cycle in seconds.
            now: Clock time in seconds.

        Raises:
            RuntimeError: If the primitive already ran (primitives are single use).
            InputError: If its targets are invalid from ``start``.
        """
        if self._generator is not None:
            raise RuntimeError(f"{self.name}: already started; primitives are single use")
        self._generator = CartesianGenerator(cycle_time, self.config.motion)
        self._generator.reset(start)
        self._start_time = now
        self._on_begin(start, now)

    def update(self, measured_pose: FloatArray, wrench: Wrench | None, now: float) -> MotionState:
        """Computes the setpoint of one cycle.

        Args:
            measured_pose: Measured ``T_world_tool``.
            wrench: Latest force-torque sample (None if none arrived yet).
            now: Clock time in seconds.

        Returns:
            The commanded state for this cycle.
        """
        generator = self.generator
        self.metrics.cycles += 1
        self.metrics.elapsed_s = now - self._start_time
        if wrench is not None:
            self.metrics.peak_force_n = max(self.metrics.peak_force_n, wrench.force_norm)
        if not self.done:
            self._on_update(np.asarray(measured_pose, dtype=float), wrench, now)
        return generator.state()

    def abort(self, status: PrimitiveStatus, reason: str) -> None:
        """Ends the primitive from outside (cancel, safety).

        Args:
            status: CANCELLED or FAILED.
            reason: Why.
        """
        if not self.done:
            self.status = status
            self.reason = reason

    def _succeed(self, reason: str) -> None:
        self.status = PrimitiveStatus.SUCCEEDED
        self.reason = reason

    def _fail(self, reason: str) -> None:
        self.status = PrimitiveStatus.FAILED
        self.reason = reason

    def _pressing_force(self, wrench: Wrench | None) -> float:
        if wrench is None:
            raise InputError(f"{self.name}: no force-torque sample yet")
        return wrench.pressing_force

    @abstractmethod
    def _on_begin(self, start: MotionState, now: float) -> None:
        """Sets up targets and limits; the generator is already reset to ``start``."""

    @abstractmethod
    def _on_update(self, measured_pose: FloatArray, wrench: Wrench | None, now: float) -> None:
        """Advances the generator by one cycle and sets the status when done."""


class MoveTo(Primitive):
    """Jerk-limited straight move to a full pose (ruckig position interface, phase-synchronised).

    Position and orientation (as a rotation vector from the start orientation) move along
    one straight line in the generator coordinates, so the rotation is about a fixed axis
    and the linear and angular limits hold as vector norms. Succeeds when the measured pose
    is within ``motion.position_tolerance_mm`` and ``motion.angle_tolerance_deg`` of the
    target; fails if it is not, ``motion.settle_timeout_s`` after the trajectory ended.

    Args:
        target: ``T_world_tool`` to reach.
        config: Full configuration.
        name: Name shown in handles.

    Raises:
        InputError: If ``target`` is not a rigid 4x4 transform.
    """

    def __init__(self, target: ArrayLike, config: Config, name: str = "MoveTo") -> None:
        super().__init__(config, name)
        try:
            self._target = check_transform(target, f"{name} target")
        except ValueError as error:
            raise InputError(str(error)) from None
        self._goal = self._target
        self._goal_coordinates = np.zeros(6)
        self._trajectory_end: float | None = None

    def target_pose(self, start: MotionState) -> FloatArray:
        """The pose this move ends at when started from ``start``.

        Args:
            start: Commanded state at the start.

        Returns:
            ``T_world_tool``.
        """
        return self._target

    def workspace_points(self, start: MotionState) -> FloatArray:
        """The target position (the straight line between two points of a box stays inside).

        Args:
            start: Commanded state at the start.

        Returns:
            (1, 3) target position.
        """
        return self.target_pose(start)[:3, 3].reshape(1, 3).copy()

    def _on_begin(self, start: MotionState, now: float) -> None:
        generator = self.generator
        self._goal = self.target_pose(start)
        self._goal_coordinates = generator.coordinates(self._goal)
        displacement = self._goal_coordinates - generator.position
        generator.set_scales(direction_scales(displacement[:3]), direction_scales(displacement[3:]))

    def _on_update(self, measured_pose: FloatArray, wrench: Wrench | None, now: float) -> None:
        if not self.generator.update(self._goal_coordinates):
            return
        if self._trajectory_end is None:
            self._trajectory_end = now
        position_error, angle_error = pose_error(measured_pose, self._goal)
        motion = self.config.motion
        if position_error <= motion.position_tolerance_mm and angle_error <= math.radians(
            motion.angle_tolerance_deg
        ):
            self._succeed(
                f"reached the target within {position_error:.3f} mm and "
                f"{math.degrees(angle_error):.3f} deg"
            )
        elif now - self._trajectory_end > motion.settle_timeout_s:
            self._fail(
                f"measured pose did not settle: {position_error:.3f} mm / "
                f"{math.degrees(angle_error):.3f} deg from the target after "
                f"{motion.settle_timeout_s:.2f} s (tolerance {motion.position_tolerance_mm} mm / "
                f"{motion.angle_tolerance_deg} deg)"
            )


class Retract(MoveTo):
    """Straight up to a safe height, keeping x, y and the orientation.

    A retract never descends: a tool already above an absolute height stays where it is
    (and the primitive succeeds at once).

    Args:
        height_mm: Rise above the current commanded z, or, with ``absolute``, the world z
            to reach at least.
        config: Full configuration.
        absolute: Whether ``height_mm`` is a world z.
        name: Name shown in handles.

    Raises:
        InputError: If a relative height is not positive.
    """

    relieves_force = True

    def __init__(
        self, height_mm: float, config: Config, absolute: bool = False, name: str = "Retract"
    ) -> None:
        if not math.isfinite(height_mm) or (not absolute and height_mm <= 0.0):
            raise InputError(f"{name}: height_mm must be a positive number, got {height_mm}")
        self._height_mm = float(height_mm)
        self._absolute = absolute
        super().__init__(np.eye(4), config, name)

    def target_pose(self, start: MotionState) -> FloatArray:
        """The start pose raised to the requested height.

        Args:
            start: Commanded state at the start.

        Returns:
            ``T_world_tool`` at or above the start.
        """
        goal = np.array(start.pose, dtype=float)
        z_start = float(goal[2, 3])
        goal[2, 3] = max(self._height_mm, z_start) if self._absolute else z_start + self._height_mm
        return goal


class Stop(Primitive):
    """Ramp to zero velocity and acceleration within the jerk limit (ruckig velocity interface).

    Args:
        config: Full configuration.
        name: Name shown in handles.
    """

    relieves_force = True

    def __init__(self, config: Config, name: str = "Stop") -> None:
        super().__init__(config, name)

    def _on_begin(self, start: MotionState, now: float) -> None:
        # Sharing the limits along the current velocity keeps the braking vector inside the
        # norm limits and, with phase synchronisation, on the line of motion.
        self.generator.set_scales(
            direction_scales(start.velocity[:3]), direction_scales(start.velocity[3:])
        )

    def _on_update(self, measured_pose: FloatArray, wrench: Wrench | None, now: float) -> None:
        if self.generator.update(np.zeros(6), np.zeros(6), velocity_axes=_ALL_AXES):
            self._succeed("at rest")


class GuardedDescend(Primitive):
    """Lower along world -z until the contact force is reached, then hold it.

    Before contact the tool descends at ``insertion.approach_speed_mm_s`` under an
    admittance law whose damping is ``contact_force / approach_speed`` (so free-space
    speed is exactly the approach speed and the speed falls to zero as the force reaches
    its target). Once the pressing force first reaches ``insertion.contact_force_n`` the
    configured admittance (``motion.admittance``) holds it. Succeeds when the force stayed
    within ``contact_force_tolerance_n`` for ``contact_settle_s`` (recording the contact
    height); fails when the tool passes ``contact_search_depth_mm`` below its start with no
    contact, or when contact does not settle within ``contact_settle_timeout_s``.

    A peg aimed well enough falls into the hole without touching the plate. Given the
    expected surface height, the descent then succeeds as soon as the tool is
    ``insertion.insertion_depth_mm`` below it with no contact, recording the expected
    surface as the contact height (a following :class:`SpiralSearch` ends at once).

    Args:
        config: Full configuration.
        name: Name shown in handles.
        expected_surface_z_mm: World z of the surface around the hole (the hole
            candidate's height), if known.

    Raises:
        InputError: If ``expected_surface_z_mm`` is not finite.
    """

    def __init__(
        self,
        config: Config,
        name: str = "GuardedDescend",
        expected_surface_z_mm: float | None = None,
    ) -> None:
        super().__init__(config, name)
        if expected_surface_z_mm is not None and not math.isfinite(expected_surface_z_mm):
            raise InputError(
                f"{name}: expected_surface_z_mm must be finite, got {expected_surface_z_mm}"
            )
        self._expected_surface = expected_surface_z_mm
        insertion = config.insertion
        self._approach_law = AdmittanceLaw(
            insertion.contact_force_n,
            insertion.contact_force_n / insertion.approach_speed_mm_s,
            insertion.approach_speed_mm_s,
        )
        self._hold_law = AdmittanceLaw.from_config(
            config.motion.admittance, insertion.contact_force_n
        )
        self._z_start = 0.0
        self._hold = np.zeros(6)
        self._contact_time: float | None = None
        self._settled_since: float | None = None

    def workspace_points(self, start: MotionState) -> FloatArray:
        """The deepest point of the search.

        Args:
            start: Commanded state at the start.

        Returns:
            (1, 3) position ``contact_search_depth_mm`` below the start.
        """
        deepest = start.position.copy()
        deepest[_Z] -= self.config.insertion.contact_search_depth_mm
        return deepest.reshape(1, 3)

    def _on_begin(self, start: MotionState, now: float) -> None:
        generator = self.generator
        self._z_start = float(start.position[_Z])
        self._hold = generator.position
        generator.set_scales(direction_scales([0.0, 0.0, 1.0]), _EQUAL_SHARES)

    def _on_update(self, measured_pose: FloatArray, wrench: Wrench | None, now: float) -> None:
        insertion = self.config.insertion
        force = self._pressing_force(wrench)
        z = float(measured_pose[2, 3])
        if self._contact_time is None and force >= insertion.contact_force_n:
            self._contact_time = now
        # The expected surface is a depth-camera estimate, not an observation: only a
        # descent past it by more than its error (surface_margin_mm) is in the hole.
        entered_z = (
            None
            if self._expected_surface is None
            else self._expected_surface - insertion.insertion_depth_mm - insertion.surface_margin_mm
        )
        if self._contact_time is None and entered_z is not None and z < entered_z:
            assert self._expected_surface is not None
            self.metrics.contact_height_mm = self._expected_surface
            self._succeed(
                f"peg entered the hole during the descent: z {z:.2f} mm is "
                f"{self._expected_surface - z:.2f} mm below the expected surface without contact"
            )
            return
        deepest = self._z_start - insertion.contact_search_depth_mm
        if entered_z is not None:
            deepest = min(deepest, entered_z - 1e-6)
        if self._contact_time is None and z < deepest:
            self._fail(
                f"no contact within {insertion.contact_search_depth_mm:.1f} mm below the start "
                f"z {self._z_start:.2f} mm (pressing force {force:.2f} N < "
                f"{insertion.contact_force_n:.2f} N)"
            )
            return
        law = self._approach_law if self._contact_time is None else self._hold_law
        velocity = np.zeros(6)
        velocity[_Z] = -law.speed(force)
        self.generator.update(
            self._hold,
            velocity,
            velocity_axes=(_Z,),
            synchronization=ruckig.Synchronization.No,
        )
        if self._contact_time is None:
            return
        if abs(force - insertion.contact_force_n) <= insertion.contact_force_tolerance_n:
            if self._settled_since is None:
                self._settled_since = now
            if now - self._settled_since >= insertion.contact_settle_s:
                self.metrics.contact_height_mm = z
                self._succeed(f"contact at z {z:.3f} mm with {force:.2f} N")
                return
        else:
            self._settled_since = None
        if now - self._contact_time > insertion.contact_settle_timeout_s:
            self._fail(
                f"contact force did not settle: {force:.2f} N, target "
                f"{insertion.contact_force_n:.2f} +- {insertion.contact_force_tolerance_n:.2f} N "
                f"after {insertion.contact_settle_timeout_s:.1f} s"
            )


class SpiralSearch(Primitive):
    """Archimedean spiral around the start xy in light contact until the peg drops in.

    The spiral (``insertion.spiral``) is walked at constant tangential speed; each cycle the
    point a few cycles ahead is given to ruckig as the xy target with the spiral's velocity
    there (no offline waypoints needed). Along z the admittance law holds
    ``insertion.contact_force_n``. While the pressing force is below half the contact force,
    or the tool is more than ``spiral.pause_drop_mm`` below the contact height, the spiral
    pauses so the peg can fall in.

    Succeeds when the measured tool z is ``insertion.insertion_depth_mm`` below
    ``contact_height_mm``. Fails when the spiral's radius and turns run out, or when the
    spiral stays paused without the tool getting lower for ``spiral.stuck_timeout_s``.

    Args:
        contact_height_mm: World z of the tool at contact (from :class:`GuardedDescend`).
        config: Full configuration.
        name: Name shown in handles.

    Raises:
        InputError: If ``contact_height_mm`` is not finite.
    """

    def __init__(
        self, contact_height_mm: float, config: Config, name: str = "SpiralSearch"
    ) -> None:
        super().__init__(config, name)
        if not math.isfinite(contact_height_mm):
            raise InputError(f"{name}: contact_height_mm must be finite, got {contact_height_mm}")
        self._contact_height = float(contact_height_mm)
        self._spiral = ArchimedeanSpiral.from_config(config.insertion.spiral)
        self._law = AdmittanceLaw.from_config(
            config.motion.admittance, config.insertion.contact_force_n
        )
        self.metrics.contact_height_mm = self._contact_height
        self._centre = np.zeros(6)
        self._arc_length = 0.0
        self._theta = 0.0
        self._paused_since: float | None = None
        self._lowest_paused_z = math.inf

    @property
    def spiral(self) -> ArchimedeanSpiral:
        """The spiral walked."""
        return self._spiral

    def workspace_points(self, start: MotionState) -> FloatArray:
        """Corners of the spiral's bounding square and the insertion depth below it.

        Args:
            start: Commanded state at the start.

        Returns:
            (5, 3) positions.
        """
        x, y, z = (float(v) for v in start.position)
        r = self._spiral.max_radius_mm
        bottom = self._contact_height - self.config.insertion.insertion_depth_mm
        return np.array(
            [
                [x - r, y - r, z],
                [x + r, y - r, z],
                [x - r, y + r, z],
                [x + r, y + r, z],
                [x, y, bottom],
            ]
        )

    def _on_begin(self, start: MotionState, now: float) -> None:
        self._centre = self.generator.position
        # Half of the linear limits to each of x and y, the rest to z: the norm still holds.
        self.generator.set_scales(np.array([0.5, 0.5, math.sqrt(0.5)]), _EQUAL_SHARES)

    def _on_update(self, measured_pose: FloatArray, wrench: Wrench | None, now: float) -> None:
        insertion = self.config.insertion
        spiral_config = insertion.spiral
        force = self._pressing_force(wrench)
        drop = self._contact_height - float(measured_pose[2, 3])
        self._report()
        if drop >= insertion.insertion_depth_mm:
            self._succeed(
                f"inserted: {drop:.2f} mm below the contact height at spiral radius "
                f"{self.metrics.spiral_radius_mm:.2f} mm after "
                f"{self.metrics.spiral_turns:.2f} turns"
            )
            return
        if self._arc_length >= self._spiral.length_mm:
            self._fail(
                f"spiral exhausted: radius {self.metrics.spiral_radius_mm:.2f} mm of "
                f"{self._spiral.max_radius_mm:.2f} and {self.metrics.spiral_turns:.2f} of "
                f"{self._spiral.turns:g} turns without insertion"
            )
            return
        velocity = np.zeros(6)
        velocity[_Z] = -self._law.speed(force)
        falling = force < _PAUSE_FORCE_FRACTION * insertion.contact_force_n
        if falling or drop >= spiral_config.pause_drop_mm:
            z = float(measured_pose[2, 3])
            if self._paused_since is None or z < self._lowest_paused_z - _PROGRESS_MM:
                # Still sinking: the peg is falling in, not stuck.
                self._paused_since = now
                self._lowest_paused_z = z
            if now - self._paused_since > spiral_config.stuck_timeout_s:
                self._fail(
                    f"peg stuck {drop:.2f} mm below the contact height for "
                    f"{spiral_config.stuck_timeout_s:.1f} s at spiral radius "
                    f"{self.metrics.spiral_radius_mm:.2f} mm"
                )
                return
            # Brake x and y where they are; z keeps following the force.
            self.generator.update(
                self._centre,
                velocity,
                velocity_axes=_ALL_AXES[:3],
                synchronization=ruckig.Synchronization.No,
            )
            return
        self._paused_since = None
        self._lowest_paused_z = math.inf
        speed = spiral_config.tangential_speed_mm_s
        cycle_time = self.generator.cycle_time
        self._arc_length = min(self._arc_length + speed * cycle_time, self._spiral.length_mm)
        self._theta = self._spiral.theta_at(self._arc_length, self._theta)
        lookahead = _SPIRAL_LOOKAHEAD_CYCLES * cycle_time
        theta_ahead = self._spiral.theta_at(self._arc_length + speed * lookahead, self._theta)
        target = self._centre.copy()
        target[:2] += self._spiral.point(theta_ahead)
        if theta_ahead < self._spiral.max_theta:
            velocity[:2] = self._spiral.velocity(theta_ahead, speed)
        self.generator.update(
            target,
            velocity,
            velocity_axes=(_Z,),
            synchronization=ruckig.Synchronization.Time,
            independent_axes=(_Z, 3, 4, 5),
            minimum_duration=lookahead,
        )

    def _report(self) -> None:
        self.metrics.spiral_radius_mm = self._spiral.radius(self._theta)
        self.metrics.spiral_turns = self._spiral.turns_at(self._theta)
