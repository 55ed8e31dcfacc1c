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
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import ruckig
from numpy.typing import ArrayLike

from bt_insert.cell import Wrench
from bt_insert.config import Config, InsertionConfig, MotionConfig, TransitConfig
from bt_insert.errors import InputError
from bt_insert.geometry import FloatArray, check_transform, rotation_vector
from bt_insert.motion.admittance import AdmittanceLaw, admittance_speed
from bt_insert.motion.depth import (
    drop_below_contact,
    has_entered,
    is_past_depth,
    is_seated,
    is_short,
    uncompressed_drop,
)
from bt_insert.motion.fit import axis_name, probe_axes_deg, zero_force_position
from bt_insert.motion.reseat import figure_eight, lift_ceiling, recentre_step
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
_MIN_RIM_SAMPLES = 50
"""Sliding samples (0.18 s at the 3.5 ms cycle) before the spiral reports a rim height."""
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
        depth_mm: Drop below the contact height where it ended (SeatPush), mm.
        seating_force_n: Largest pressing force before the peg reached its insertion
            depth (SeatPush): what it took to seat it, N.
        wiggle_axes_deg: The axes the Wiggle probed, in order, degrees from the tool's x
            axis (:func:`~bt_insert.motion.fit.probe_axes_deg`).
        wiggle_play_mm: Per axis, the distance between the tool positions where its two
            walls stopped it (Wiggle), the wrist's compliance included; None for an axis
            not probed to its end.
        wiggle_fit_play_mm: The same play with the compliance taken out
            (:func:`~bt_insert.motion.fit.zero_force_position` on each wall): a chord of
            the plug's free set.
        wiggle_free: The first direction that met no wall within the travel (Wiggle), or
            None when every leg met one.
        entered: Whether the peg entered an opening (GuardedDescend, SpiralSearch).
        rim_height_mm: Median tool height while the spiral slid on the plate under the
            contact force (SpiralSearch, set when it ends): the rim around the hole as this
            attempt felt it; None with fewer than
            :data:`_MIN_RIM_SAMPLES` samples.
        centre_xy_mm: Where the spiral was centred (SpiralSearch), world mm.
        pause_xy_mm: Tool positions where the spiral paused because the peg sank or a
            wall caught it (SpiralSearch): the edge of an opening, world mm.
        lateral_force_n: World x and y of the lateral force averaged while the tool held
            still after the lift (Unload), N.
        reseats: Re-seats begun (Reseat).
    """

    contact_height_mm: float | None = None
    spiral_radius_mm: float = 0.0
    spiral_turns: float = 0.0
    elapsed_s: float = 0.0
    peak_force_n: float = 0.0
    cycles: int = 0
    depth_mm: float | None = None
    seating_force_n: float | None = None
    wiggle_axes_deg: tuple[float, ...] = ()
    wiggle_play_mm: tuple[float | None, ...] = ()
    wiggle_fit_play_mm: tuple[float | None, ...] = ()
    wiggle_free: str | None = None
    entered: bool = False
    rim_height_mm: float | None = None
    centre_xy_mm: tuple[float, float] | None = None
    pause_xy_mm: tuple[tuple[float, float], ...] = ()
    lateral_force_n: tuple[float, float] | None = None
    reseats: int = 0

    def copy(self) -> MotionMetrics:
        """A shallow copy, as ``dataclasses.replace(self)`` makes (every field holds an
        immutable value) at a fifth of its cost: the loop publishes one every cycle.

        Returns:
            The copy.
        """
        copied = object.__new__(type(self))
        copied.__dict__.update(self.__dict__)
        return copied


def _square_corners(centre: FloatArray, half_side: float) -> FloatArray:
    """The four corners of a horizontal square around a position, (4, 3)."""
    signs = np.array([[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [-1.0, 1.0, 0.0], [1.0, 1.0, 0.0]])
    return np.asarray(centre, dtype=float).reshape(1, 3) + half_side * signs


def _track_xy(
    generator: CartesianGenerator, target: FloatArray, velocity: FloatArray, lookahead: float
) -> None:
    """One cycle towards a moving x, y target ``lookahead`` ahead, z on its velocity."""
    generator.update(
        target,
        velocity,
        velocity_axes=(_Z,),
        synchronization=ruckig.Synchronization.Time,
        independent_axes=(_Z, 3, 4, 5),
        minimum_duration=lookahead,
    )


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
            (Retract, Stop); the loop applies the force and torque limits to them
            ``safety.backoff_factor`` times higher, so a jammed peg can still be backed
            out while a collision on the way still stops the arm.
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

    def trajectory_limits(self, start: MotionState) -> MotionConfig | TransitConfig:
        """The limits the trajectory generator plans with: ``motion``'s.

        Args:
            start: Commanded state at the start.

        Returns:
            The limits.
        """
        return self.config.motion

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
        self._generator = CartesianGenerator(cycle_time, self.trajectory_limits(start))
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
        return self._setpoint(generator)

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

    def _setpoint(self, generator: CartesianGenerator) -> MotionState:
        """The commanded state of this cycle: the generator's, unless a subclass commands
        through primitives of its own (:class:`Reseat`)."""
        return generator.state()

    @abstractmethod
    def _on_begin(self, start: MotionState, now: float) -> None:
        """Sets up targets and limits; the generator is already reset to ``start``."""

    @abstractmethod
    def _on_update(self, measured_pose: FloatArray, wrench: Wrench | None, now: float) -> None:
        """Advances the generator by one cycle and sets the status when done."""


def transit_floor_z_mm(plate_heights_mm: Iterable[float], insertion: InsertionConfig) -> float:
    """World z above which a position-controlled move meets no plate it was told of.

    Perception's plate heights are off by up to ``insertion.plate_clearance_mm`` (its
    ``clearance_sigmas`` times ``plate_height_sigma_mm``); above the highest of them by that
    much, a move may run at transit speed.

    Args:
        plate_heights_mm: World z of the plate at every hole perceived (or touched).
        insertion: The insertion section.

    Returns:
        The floor's world z, mm.

    Raises:
        InputError: If there is no height, or one is not finite.
    """
    heights = [float(h) for h in plate_heights_mm]
    if not heights or not all(math.isfinite(h) for h in heights):
        raise InputError(f"a transit floor needs finite plate heights, got {heights}")
    return max(heights) + insertion.plate_clearance_mm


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
        transit_floor_z_mm: World z above which no surface can be met (see
            :func:`transit_floor_z_mm`): a move whose start and target both lie above it
            by the transit's braking distance runs at ``motion.transit``'s limits. None
            keeps ``motion``'s.

    Raises:
        InputError: If ``target`` is not a rigid 4x4 transform or the floor is not finite.
    """

    def __init__(
        self,
        target: ArrayLike,
        config: Config,
        name: str = "MoveTo",
        transit_floor_z_mm: float | None = None,
    ) -> None:
        super().__init__(config, name)
        try:
            self._target = check_transform(target, f"{name} target")
        except ValueError as error:
            raise InputError(str(error)) from None
        if transit_floor_z_mm is not None and not math.isfinite(transit_floor_z_mm):
            raise InputError(f"{name}: transit_floor_z_mm must be finite, got {transit_floor_z_mm}")
        self._transit_floor = transit_floor_z_mm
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

    def trajectory_limits(self, start: MotionState) -> MotionConfig | TransitConfig:
        """``motion.transit``'s limits when the whole straight path lies high above the floor.

        The path runs straight from the start to the target and brakes to rest there, so
        its lowest point is the lower of the two. It must clear the floor by the distance
        a transit move needs to brake to rest: a plate that is higher than perception's
        clearance allows (a fault) is then still met at ``motion``'s speeds at most.

        Args:
            start: Commanded state at the start.

        Returns:
            The limits.
        """
        motion = self.config.motion
        if self._transit_floor is None or not motion.transit.enabled:
            return motion
        transit = motion.transit
        braking = transit.max_velocity_mm_s**2 / (2.0 * transit.max_acceleration_mm_s2)
        lowest = min(float(start.position[_Z]), float(self.target_pose(start)[2, 3]))
        return transit if lowest >= self._transit_floor + braking else motion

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

    def trajectory_limits(self, start: MotionState) -> MotionConfig | TransitConfig:
        """``motion.transit``'s limits to brake a transit move, else ``motion``'s.

        A transit move's clearance above the plate counts on braking at its own
        deceleration; ``motion``'s would stop it farther along its path.

        Args:
            start: Commanded state at the start.

        Returns:
            The limits.
        """
        motion = self.config.motion
        linear = float(np.linalg.norm(start.velocity[:3]))
        angular = float(np.linalg.norm(start.velocity[3:]))
        fast = linear > motion.max_velocity_mm_s or angular > motion.max_angular_velocity_rad_s
        return motion.transit if fast and motion.transit.enabled else motion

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
    expected surface height, the descent then succeeds as soon as the peg has entered
    (:func:`~bt_insert.motion.depth.has_entered`) with no contact, recording the expected
    surface as the contact height (a following :class:`SpiralSearch` ends at once). A peg
    that touched a lead-in and then dropped in succeeds the same way, from the height where
    it first touched.

    Args:
        config: Full configuration.
        name: Name shown in handles.
        expected_surface_z_mm: World z of the surface around the hole (the hole
            candidate's height), if known.
        search_depth_mm: How far below the start contact must come;
            ``insertion.contact_search_depth_mm`` when None.

    Raises:
        InputError: If ``expected_surface_z_mm`` is not finite or ``search_depth_mm`` is not
            positive.
    """

    def __init__(
        self,
        config: Config,
        name: str = "GuardedDescend",
        expected_surface_z_mm: float | None = None,
        search_depth_mm: float | None = None,
    ) -> None:
        super().__init__(config, name)
        if expected_surface_z_mm is not None and not math.isfinite(expected_surface_z_mm):
            raise InputError(
                f"{name}: expected_surface_z_mm must be finite, got {expected_surface_z_mm}"
            )
        insertion = config.insertion
        if search_depth_mm is None:
            search_depth_mm = insertion.contact_search_depth_mm
        if not (math.isfinite(search_depth_mm) and search_depth_mm > 0.0):
            raise InputError(f"{name}: search_depth_mm must be > 0, got {search_depth_mm}")
        self._search_depth = float(search_depth_mm)
        self._expected_surface = expected_surface_z_mm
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
        self._contact_z = math.nan
        self._settled_since: float | None = None

    def workspace_points(self, start: MotionState) -> FloatArray:
        """The deepest point of the search.

        Args:
            start: Commanded state at the start.

        Returns:
            (1, 3) position the search depth below the start.
        """
        deepest = start.position.copy()
        deepest[_Z] -= self._search_depth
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
            self._contact_z = z
        # The expected surface is an estimate, not an observation: a descent without contact
        # is in the hole only past it by more than its error (surface_margin_mm).
        if self._contact_time is None:
            reference, margin = self._expected_surface, insertion.surface_margin_mm
        else:
            reference, margin = self._contact_z, 0.0
        drop = math.nan if reference is None else drop_below_contact(reference, z)
        if reference is not None and has_entered(drop - margin, insertion):
            self.metrics.contact_height_mm = reference
            self.metrics.entered = True
            where = (
                "without contact below the expected surface"
                if self._contact_time is None
                else "below where it touched"
            )
            self._succeed(
                f"peg entered the hole during the descent: z {z:.2f} mm is "
                f"{reference - z:.2f} mm {where}"
            )
            return
        deepest = self._z_start - self._search_depth
        if self._expected_surface is not None:
            entered_z = (
                self._expected_surface - insertion.insertion_depth_mm - insertion.surface_margin_mm
            )
            deepest = min(deepest, entered_z - 1e-6)
        if self._contact_time is None and z < deepest:
            self._fail(
                f"no contact within {self._search_depth:.1f} mm below the start "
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
    pauses so the peg can fall in; so does a lateral force above ``spiral.catch_force_n``
    (a wall holds the peg, which may sink once the tool stops dragging it).

    Succeeds when the peg has entered (:func:`~bt_insert.motion.depth.has_entered`: the
    tool ``insertion.insertion_depth_mm`` below ``contact_height_mm``). A pause that does
    not sink further for ``spiral.stuck_timeout_s`` (the peg rests on a lead-in it cannot
    pass) moves on along the spiral while the lateral force stays below
    ``spiral.jam_force_n``, and fails when it does not (the peg is caught in an opening).
    The spiral also fails when the lateral force passes that bound while it moves (it would
    drag a caught peg), and when its radius and turns run out.

    While it slides on the plate under the contact force it records the tool's height
    (``metrics.rim_height_mm``, the rim around the hole) and where it paused
    (``metrics.pause_xy_mm``, the edges of openings it brushed), for the attempt's depth
    reference and the belief of the hole.

    Args:
        contact_height_mm: World z of the tool at contact (from :class:`GuardedDescend`).
        config: Full configuration.
        name: Name shown in handles.
        spiral: The spiral to walk; ``insertion.spiral``'s when None.

    Raises:
        InputError: If ``contact_height_mm`` is not finite.
    """

    def __init__(
        self,
        contact_height_mm: float,
        config: Config,
        name: str = "SpiralSearch",
        spiral: ArchimedeanSpiral | None = None,
    ) -> None:
        super().__init__(config, name)
        if not math.isfinite(contact_height_mm):
            raise InputError(f"{name}: contact_height_mm must be finite, got {contact_height_mm}")
        self._contact_height = float(contact_height_mm)
        self._spiral = spiral or ArchimedeanSpiral.from_config(config.insertion.spiral)
        self._rim_samples: list[float] = []
        self._law = AdmittanceLaw.from_config(
            config.motion.admittance, config.insertion.contact_force_n
        )
        self.metrics.contact_height_mm = self._contact_height
        self._centre = np.zeros(6)
        self._arc_length = 0.0
        self._theta = 0.0
        self._paused_since: float | None = None
        self._lowest_paused_z = math.inf
        # The least drop since the spiral last moved on: sinking is measured from it.
        self._baseline_drop = 0.0
        # Whether a lateral force above spiral.catch_force_n pauses the spiral.
        self._catch_armed = True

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
        x, y, _ = (float(v) for v in start.position)
        bottom = self._contact_height - self.config.insertion.insertion_depth_mm
        corners = _square_corners(start.position, self._spiral.max_radius_mm)
        return np.vstack([corners, [[x, y, bottom]]])

    def _on_begin(self, start: MotionState, now: float) -> None:
        self._centre = self.generator.position
        self.metrics.centre_xy_mm = (float(self._centre[0]), float(self._centre[1]))
        # Half of the linear limits to each of x and y, the rest to z: the norm still holds.
        self.generator.set_scales(np.array([0.5, 0.5, math.sqrt(0.5)]), _EQUAL_SHARES)

    def _on_update(self, measured_pose: FloatArray, wrench: Wrench | None, now: float) -> None:
        insertion = self.config.insertion
        spiral_config = insertion.spiral
        force = self._pressing_force(wrench)
        lateral = float(np.hypot(*wrench.force[:2])) if wrench is not None else 0.0
        drop = drop_below_contact(self._contact_height, float(measured_pose[2, 3]))
        self._report()
        if has_entered(drop, insertion):
            self._succeed(
                f"entered: {drop:.2f} mm below the contact height at spiral radius "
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
        self._baseline_drop = min(self._baseline_drop, drop)
        falling = force < _PAUSE_FORCE_FRACTION * insertion.contact_force_n
        if lateral < spiral_config.catch_force_n:
            self._catch_armed = True
        caught = self._catch_armed and lateral >= spiral_config.catch_force_n
        if falling or caught or drop - self._baseline_drop >= spiral_config.pause_drop_mm:
            z = float(measured_pose[2, 3])
            if self._paused_since is None:
                here = (float(measured_pose[0, 3]), float(measured_pose[1, 3]))
                self.metrics.pause_xy_mm = (*self.metrics.pause_xy_mm, here)
            if self._paused_since is None or z < self._lowest_paused_z - _PROGRESS_MM:
                # Still sinking: the peg is falling in, not stuck.
                self._paused_since = now
                self._lowest_paused_z = z
            if now - self._paused_since <= spiral_config.stuck_timeout_s:
                # Brake x and y where they are; z keeps following the force.
                self.generator.update(
                    self._centre,
                    velocity,
                    velocity_axes=_ALL_AXES[:3],
                    synchronization=ruckig.Synchronization.No,
                )
                return
            if lateral >= spiral_config.jam_force_n:
                self._fail(
                    f"peg caught {drop:.2f} mm below the contact height at spiral radius "
                    f"{self.metrics.spiral_radius_mm:.2f} mm: lateral force {lateral:.2f} N "
                    f">= insertion.spiral.jam_force_n {spiral_config.jam_force_n:.2f} N"
                )
                return
            # Resting on a lead-in it cannot pass, or held by an edge it does not sink
            # past: move on along the spiral (the lateral force must fall before it can
            # pause the spiral again).
            self._baseline_drop = drop
            self._catch_armed = False
        elif lateral >= spiral_config.jam_force_n:
            self._fail(
                f"lateral force {lateral:.2f} N >= insertion.spiral.jam_force_n "
                f"{spiral_config.jam_force_n:.2f} N at spiral radius "
                f"{self.metrics.spiral_radius_mm:.2f} mm: the peg is caught"
            )
            return
        self._paused_since = None
        self._lowest_paused_z = math.inf
        if abs(force - insertion.contact_force_n) <= insertion.contact_force_tolerance_n:
            self._rim_samples.append(float(measured_pose[2, 3]))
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
        _track_xy(self.generator, target, velocity, lookahead)

    def _report(self) -> None:
        self.metrics.spiral_radius_mm = self._spiral.radius(self._theta)
        self.metrics.spiral_turns = self._spiral.turns_at(self._theta)

    def _report_rim(self) -> None:
        if len(self._rim_samples) >= _MIN_RIM_SAMPLES:
            self.metrics.rim_height_mm = float(np.median(self._rim_samples))

    def _succeed(self, reason: str) -> None:
        self._report_rim()
        self.metrics.entered = True
        super()._succeed(reason)

    def _fail(self, reason: str) -> None:
        self._report_rim()
        super()._fail(reason)

    def abort(self, status: PrimitiveStatus, reason: str) -> None:
        """Ends the search from outside (cancel, safety), keeping the rim it felt.

        Args:
            status: CANCELLED or FAILED.
            reason: Why.
        """
        if not self.done:
            self._report_rim()
        super().abort(status, reason)


def _check_push_depths(name: str, contact_height_mm: float, expected_depth_mm: float) -> None:
    if not (math.isfinite(contact_height_mm) and math.isfinite(expected_depth_mm)):
        raise InputError(f"{name}: contact height and insertion depth must be finite")
    if expected_depth_mm <= 0.0:
        raise InputError(f"{name}: insertion depth must be positive, got {expected_depth_mm}")


def _push_bottom(
    start: MotionState, contact_height_mm: float, expected_depth_mm: float, config: Config
) -> FloatArray:
    """The deepest a seating push may go (insertion depth and tolerance), under the start."""
    bottom = start.position.copy()
    deepest = expected_depth_mm + config.insertion.seat.depth_tolerance_mm
    bottom[_Z] = min(bottom[_Z], contact_height_mm - deepest)
    return bottom


class SeatPush(Primitive):
    """Presses an entered peg home under force control, up to a bounded force.

    x, y and the orientation are held (the wrist's compliance lets the peg centre itself);
    along z the tool follows a falling peg at ``seat.max_speed_mm_s`` until it presses
    ``insertion.contact_force_n``; from then on an admittance law
    (``seat.damping_n_s_per_mm``) tracks a pressing force that ramps up to
    ``insertion.seat.force_n`` at ``seat.force_rate_n_s``. Every peg gets the full push:
    one stuck at a detent passes it only there. Once the tool has stopped sinking under
    the full force for ``seat.settle_s``, the push succeeds if the peg is seated
    (:func:`~bt_insert.motion.depth.is_seated`) and fails if it is short of its insertion
    depth (a detent the allowed force cannot pass, a jam, an opening that is not its
    mate). It fails at once when the peg goes past its insertion depth
    (:func:`~bt_insert.motion.depth.is_past_depth`: a larger opening), and after
    ``seat.timeout_s``.

    With a wiggle, x and y follow a figure eight of that amplitude around the held point
    (:func:`~bt_insert.motion.reseat.figure_eight`) instead of holding still, as the
    re-seat's push does.

    Args:
        contact_height_mm: World z of the tool at contact.
        expected_depth_mm: The plug's insertion depth below the contact height.
        config: Full configuration.
        name: Name shown in handles.
        wiggle_mm: Amplitude of the figure eight along each axis, mm; 0 holds x and y.
        wiggle_speed_mm_s: Its top speed, mm/s.

    Raises:
        InputError: If a height or depth is not finite, the depth is not positive, or the
            wiggle is negative or its speed not positive.
    """

    def __init__(
        self,
        contact_height_mm: float,
        expected_depth_mm: float,
        config: Config,
        name: str = "SeatPush",
        *,
        wiggle_mm: float = 0.0,
        wiggle_speed_mm_s: float = 1.0,
    ) -> None:
        super().__init__(config, name)
        _check_push_depths(name, contact_height_mm, expected_depth_mm)
        if not (0.0 <= wiggle_mm < math.inf and 0.0 < wiggle_speed_mm_s < math.inf):
            raise InputError(
                f"{name}: the wiggle ({wiggle_mm} mm) must be >= 0 and its speed "
                f"({wiggle_speed_mm_s} mm/s) positive"
            )
        self._contact_height = float(contact_height_mm)
        self._expected = float(expected_depth_mm)
        self._wiggle = (float(wiggle_mm), float(wiggle_speed_mm_s))
        self._hold = np.zeros(6)
        self._lowest_z = math.inf
        self._still_since = 0.0
        self._pressed_since: float | None = None
        self._reached = False
        self.metrics.contact_height_mm = self._contact_height

    def workspace_points(self, start: MotionState) -> FloatArray:
        """The deepest the push may go (the insertion depth and its tolerance), under the start
        and as far out as its wiggle.

        Args:
            start: Commanded state at the start.

        Returns:
            (4, 3) positions.
        """
        bottom = _push_bottom(start, self._contact_height, self._expected, self.config)
        return _square_corners(bottom, self._wiggle[0])

    def _on_begin(self, start: MotionState, now: float) -> None:
        self._hold = self.generator.position
        self._still_since = now
        # A wiggle moves x and y as the spiral does: half of the linear limits each.
        axes = [0.0, 0.0, 1.0] if self._wiggle[0] == 0.0 else [0.5, 0.5, math.sqrt(0.5)]
        self.generator.set_scales(direction_scales(axes), _EQUAL_SHARES)

    def _desired_force(self, force: float, now: float) -> float:
        insertion = self.config.insertion
        if self._pressed_since is None:
            if force < insertion.contact_force_n:
                return insertion.contact_force_n
            self._pressed_since = now
        ramped = insertion.contact_force_n + insertion.seat.force_rate_n_s * (
            now - self._pressed_since
        )
        return min(insertion.seat.force_n, ramped)

    def _on_update(self, measured_pose: FloatArray, wrench: Wrench | None, now: float) -> None:
        insertion = self.config.insertion
        seat = insertion.seat
        force = self._pressing_force(wrench)
        z = float(measured_pose[2, 3])
        # The tip's drop: the wrist's compression under the push is not depth.
        drop = uncompressed_drop(
            drop_below_contact(self._contact_height, z),
            force,
            insertion.contact_force_n,
            seat.axial_stiffness_n_per_mm,
        )
        self.metrics.depth_mm = drop
        desired = self._desired_force(force, now)
        if not self._reached:
            # What it took: the largest force before the peg first reached its depth.
            self.metrics.seating_force_n = max(self.metrics.seating_force_n or 0.0, force)
            self._reached = is_seated(drop, self._expected, seat)
        if is_past_depth(drop, self._expected, seat):
            self._fail(
                f"went {drop:.2f} mm below the reference height, past the insertion depth "
                f"{self._expected:.2f} mm (+ insertion.seat.depth_tolerance_mm "
                f"{seat.depth_tolerance_mm:.2f}): an opening that is not its mate"
            )
            return
        if z < self._lowest_z - _PROGRESS_MM:
            self._lowest_z = z
            self._still_since = now
        full = desired >= seat.force_n and force >= seat.force_n - seat.force_tolerance_n
        if full and now - self._still_since >= seat.settle_s:
            if is_seated(drop, self._expected, seat):
                self._succeed(
                    f"seated {drop:.2f} mm below the contact height (insertion depth "
                    f"{self._expected:.2f} mm); it took {self.metrics.seating_force_n:.1f} N"
                )
            else:
                self._fail(
                    f"blocked {drop:.2f} mm below the contact height, short of the insertion "
                    f"depth {self._expected:.2f} mm, under {force:.1f} N "
                    f"(insertion.seat.force_n {seat.force_n:.1f} N)"
                )
            return
        if now - self._start_time > seat.timeout_s:
            self._fail(
                f"not seated after {seat.timeout_s:.1f} s: {drop:.2f} mm below the contact "
                f"height of {self._expected:.2f} mm, pressing {force:.1f} N"
            )
            return
        velocity = np.zeros(6)
        if self._pressed_since is None:
            # Still falling freely behind the peg: follow it at full speed.
            velocity[_Z] = -seat.max_speed_mm_s
        else:
            velocity[_Z] = -admittance_speed(
                force, desired, seat.damping_n_s_per_mm, seat.max_speed_mm_s
            )
        amplitude, speed = self._wiggle
        if amplitude == 0.0:
            self.generator.update(
                self._hold, velocity, velocity_axes=(_Z,), synchronization=ruckig.Synchronization.No
            )
            return
        # A moving point is tracked as the spiral tracks its path: a few cycles ahead.
        lookahead = _SPIRAL_LOOKAHEAD_CYCLES * self.generator.cycle_time
        offset, rate = figure_eight(now - self._start_time + lookahead, amplitude, speed)
        target = self._hold.copy()
        target[:2] += offset
        velocity[:2] = rate
        _track_xy(self.generator, target, velocity, lookahead)


class Wiggle(Primitive):
    """A small, force-guarded lateral probe of a peg in a hole.

    First the axial press relaxes to ``wiggle.press_force_n`` and the wrist goes slack
    laterally: the setpoint follows the lateral force, at ``wiggle.speed_mm_s`` and slower
    in proportion below the onset force, until it is under a quarter of that (at most
    ``wiggle.settle_s`` for both), so that no leg starts past a wall's force ramp.
    Then along each of ``wiggle.directions`` axes in turn
    (:func:`~bt_insert.motion.fit.probe_axes_deg`: the tool's x and y axes first, which
    centre the peg, then the diagonals), the tool moves one way at
    ``insertion.wiggle.speed_mm_s`` until the lateral force against the motion reaches
    ``wiggle.force_n`` (a wall: strong enough to climb a lead-in under the press, which a
    vertical wall resists) and then the other way until it meets the opposite wall,
    then returns to the middle; along z it keeps holding the press
    (``wiggle.damping_n_s_per_mm``, ``wiggle.max_speed_mm_s``). A peg in its
    hole meets the walls within the clearance; a peg resting on the plate, or partly in a
    larger opening, slides on. Succeeds once the probe is done: every leg met a wall
    (``metrics.wiggle_axes_deg`` lists the axes, ``metrics.wiggle_play_mm`` the distance
    between the walls along each, and ``metrics.wiggle_fit_play_mm`` the same with the
    compliance taken out from where the force passed ``wiggle.onset_fraction`` of the wall
    force), or a leg went ``wiggle.travel_mm`` without meeting one
    (``metrics.wiggle_free`` names it, and the probe stops there; the way to an axis's
    second wall is counted from where the peg touched its first). Only the measured pose
    and force are used.

    Args:
        config: Full configuration.
        name: Name shown in handles.
    """

    def __init__(self, config: Config, name: str = "Wiggle") -> None:
        super().__init__(config, name)
        self._hold = np.zeros(6)
        self._axes: list[FloatArray] = []
        self._leg = 0
        self._leg_start = np.zeros(2)
        self._walls: list[FloatArray] = []
        # Per wall: the compliance-free contact point (see bt_insert.motion.fit).
        self._contacts: list[FloatArray] = []
        self._onset: tuple[float, float] | None = None
        wiggle = config.insertion.wiggle
        self._law = AdmittanceLaw(
            wiggle.press_force_n, wiggle.damping_n_s_per_mm, wiggle.max_speed_mm_s
        )
        self._probing = False

    def workspace_points(self, start: MotionState) -> FloatArray:
        """The square the probe may reach around the start.

        Args:
            start: Commanded state at the start.

        Returns:
            (4, 3) positions.
        """
        return _square_corners(start.position, 2.0 * self.config.insertion.wiggle.travel_mm)

    def _on_begin(self, start: MotionState, now: float) -> None:
        self._hold = self.generator.position
        R = np.asarray(start.pose, dtype=float)[:3, :3]
        angles = probe_axes_deg(self.config.insertion.wiggle.directions)
        for angle in angles:
            c, s = math.cos(math.radians(angle)), math.sin(math.radians(angle))
            axis = c * R[:2, 0] + s * R[:2, 1]
            norm = float(np.linalg.norm(axis))
            # A tool that is not pointing down still gets horizontal directions.
            self._axes.append(axis / norm if norm > 1e-6 else np.array([c, s]))
        self.metrics.wiggle_axes_deg = angles
        self.metrics.wiggle_play_mm = (None,) * len(angles)
        self.metrics.wiggle_fit_play_mm = (None,) * len(angles)
        self._leg_start = self._hold[:2].copy()
        self.generator.set_scales(np.array([0.5, 0.5, math.sqrt(0.5)]), _EQUAL_SHARES)

    def _direction(self) -> FloatArray:
        # Legs per axis: towards +axis, towards -axis, back to the middle.
        axis = self._axes[self._leg // 3]
        return axis if self._leg % 3 == 0 else -axis

    def _on_update(self, measured_pose: FloatArray, wrench: Wrench | None, now: float) -> None:
        wiggle = self.config.insertion.wiggle
        force = self._pressing_force(wrench)
        assert wrench is not None
        velocity = np.zeros(6)
        velocity[_Z] = -self._law.speed(force)
        position = self.generator.position
        world_force = np.asarray(measured_pose, dtype=float)[:3, :3] @ wrench.force
        if not self._probing:
            # The seat push may leave the setpoint off the plug the walls hold, the wrist
            # deflected: a leg towards that wall would start past its force ramp. The
            # setpoint follows the lateral force until it is slack: at the probe's speed,
            # slowing in proportion below the onset force.
            lateral = world_force[:2]
            onset_n = wiggle.onset_fraction * wiggle.force_n
            pull = float(np.linalg.norm(lateral))
            slack = pull <= 0.25 * onset_n
            relaxed = abs(force - wiggle.press_force_n) <= 0.25 * wiggle.press_force_n
            if (relaxed and slack) or now - self._start_time >= wiggle.settle_s:
                self._probing = True
                self._leg_start = position[:2].copy()
            else:
                if not slack:
                    velocity[:2] = wiggle.speed_mm_s * lateral / max(pull, onset_n)
                target = position.copy()
                target[3:] = self._hold[3:]
                self.generator.update(
                    target,
                    velocity,
                    velocity_axes=(0, 1, _Z),
                    synchronization=ruckig.Synchronization.No,
                )
                return
        if self._leg % 3 == 2:
            # Back to the middle between the two walls, position-controlled in x and y.
            a, b = self._walls[-2], self._walls[-1]
            target = position.copy()
            target[:2] = (a + b) / 2.0
            target[3:] = self._hold[3:]
            if (
                self.generator.update(
                    target, velocity, velocity_axes=(_Z,), synchronization=ruckig.Synchronization.No
                )
                or np.linalg.norm(position[:2] - target[:2]) < 1e-3
            ):
                self._next_leg(position)
            return
        direction = self._direction()
        against = -float(world_force[:2] @ direction)
        travelled = float(np.linalg.norm(position[:2] - self._leg_start))
        measured = np.asarray(measured_pose, dtype=float)[:2, 3].copy()
        along = float((measured - self._leg_start) @ direction)
        if self._onset is None and against >= wiggle.onset_fraction * wiggle.force_n:
            self._onset = (along, against)
        if against >= wiggle.force_n:
            self._walls.append(measured)
            onset = self._onset if self._onset is not None else (along, against)
            contact = zero_force_position(onset[0], onset[1], along, against)
            self._contacts.append(measured - (along - contact) * direction)
            if self._leg % 3 == 1:
                axis = self._leg // 3
                play = list(self.metrics.wiggle_play_mm)
                play[axis] = float(np.linalg.norm(self._walls[-1] - self._walls[-2]))
                self.metrics.wiggle_play_mm = tuple(play)
                fit = list(self.metrics.wiggle_fit_play_mm)
                fit[axis] = float(np.linalg.norm(self._contacts[-1] - self._contacts[-2]))
                self.metrics.wiggle_fit_play_mm = tuple(fit)
            self._next_leg(position)
            return
        if travelled >= wiggle.travel_mm:
            sign = "+" if self._leg % 3 == 0 else "-"
            angle = self.metrics.wiggle_axes_deg[self._leg // 3]
            self.metrics.wiggle_free = f"{sign}{axis_name(angle)}"
            self._succeed(
                f"no wall within {wiggle.travel_mm:.2f} mm along tool {self.metrics.wiggle_free}"
            )
            return
        velocity[:2] = wiggle.speed_mm_s * direction
        target = position.copy()
        target[3:] = self._hold[3:]
        self.generator.update(
            target, velocity, velocity_axes=(0, 1, _Z), synchronization=ruckig.Synchronization.No
        )

    def _next_leg(self, position: FloatArray) -> None:
        self._leg += 1
        if self._leg % 3 == 1:
            # The way to the opposite wall is measured from where the plug touched the first:
            # the middle it started from may lie anywhere in the free set.
            self._leg_start = self._contacts[-1].copy()
        else:
            self._leg_start = position[:2].copy()
        self._onset = None
        if self._leg == 3 * len(self._axes):
            shown = ", ".join(
                f"{axis_name(a)} {p:.2f}"
                for a, p in zip(
                    self.metrics.wiggle_axes_deg, self.metrics.wiggle_play_mm, strict=True
                )
                if p is not None
            )
            self._succeed(f"walls met: play along tool {shown} mm")


_MEASURE_S = 0.05
"""The lateral force is averaged over this long at rest: 14 samples at a 3.5 ms cycle take
the sensor's noise down by almost four."""
_LIFT_TIME_CONSTANT_S = 0.05
"""The lift slows in proportion to the height it has left, reaching it in a few of these
without overshoot (a stop from full speed would carry the tool 0.05 mm on at the jerk
limit)."""
_LIFT_REST_MM_S = 0.01
"""Below this rising speed the lift counts as done."""


class Unload(Primitive):
    """Relieves a press and lifts the tool slightly, then measures the lateral force at rest.

    Along world z the tool rises, x, y and the orientation held, until it is
    ``seat.reseat_lift_mm`` above where the pressing force fell below half the contact force
    (the plug no longer presses on what stopped it), never above ``ceiling_z_mm``. Its
    speed is at most ``seat.max_speed_mm_s``, slows as it nears that height, and follows the
    admittance law (``seat.damping_n_s_per_mm``) towards a pull of
    ``seat.reseat_pull_force_n``: a plug the receptacle holds is not pulled harder than
    that. Once it has stopped rising it averages the lateral force in world x and y over 50
    ms at rest (``metrics.lateral_force_n``) and succeeds. Only the measured pose and force
    are used.

    Args:
        ceiling_z_mm: Highest world z of the tool.
        config: Full configuration.
        name: Name shown in handles.
        hold_xy_mm: World x and y to hold (a re-seat's centre); None holds the start's.

    Raises:
        InputError: If the ceiling or the held position is not finite.
    """

    def __init__(
        self,
        ceiling_z_mm: float,
        config: Config,
        name: str = "Unload",
        hold_xy_mm: tuple[float, float] | None = None,
    ) -> None:
        super().__init__(config, name)
        if not math.isfinite(ceiling_z_mm):
            raise InputError(f"{name}: ceiling_z_mm must be finite, got {ceiling_z_mm}")
        if hold_xy_mm is not None and not all(math.isfinite(v) for v in hold_xy_mm):
            raise InputError(f"{name}: hold_xy_mm must be finite, got {hold_xy_mm}")
        self._ceiling = float(ceiling_z_mm)
        self._hold_xy = hold_xy_mm
        self._hold = np.zeros(6)
        self._stop_z: float | None = None
        self._rising = True
        self._at_rest_since: float | None = None
        self._forces: list[FloatArray] = []

    def workspace_points(self, start: MotionState) -> FloatArray:
        """The highest the lift may go, above the start (or the held position).

        Args:
            start: Commanded state at the start.

        Returns:
            (1, 3) position.
        """
        top = start.position.copy()
        if self._hold_xy is not None:
            top[:2] = self._hold_xy
        top[_Z] = max(top[_Z], self._ceiling)
        return top.reshape(1, 3)

    def _on_begin(self, start: MotionState, now: float) -> None:
        self._hold = self.generator.position
        if self._hold_xy is not None:
            self._hold[:2] = self._hold_xy
        self.generator.set_scales(direction_scales([0.0, 0.0, 1.0]), _EQUAL_SHARES)

    def _rise_speed(self, force: float, z: float) -> float:
        """Upward speed: towards the lift's height, never pulling beyond the pull force."""
        insertion = self.config.insertion
        seat = insertion.seat
        if self._stop_z is None and force < _PAUSE_FORCE_FRACTION * insertion.contact_force_n:
            self._stop_z = z + seat.reseat_lift_mm
        top = self._ceiling if self._stop_z is None else min(self._stop_z, self._ceiling)
        relieving = -admittance_speed(
            force, -seat.reseat_pull_force_n, seat.damping_n_s_per_mm, seat.max_speed_mm_s
        )
        return max(0.0, min(relieving, (top - z) / _LIFT_TIME_CONSTANT_S))

    def _on_update(self, measured_pose: FloatArray, wrench: Wrench | None, now: float) -> None:
        force = self._pressing_force(wrench)
        assert wrench is not None
        z = float(measured_pose[2, 3])
        velocity = np.zeros(6)
        if self._rising:
            velocity[_Z] = self._rise_speed(force, z)
            self._rising = velocity[_Z] >= _LIFT_REST_MM_S
            if not self._rising:
                velocity[_Z] = 0.0
        at_rest = self.generator.update(
            self._hold, velocity, velocity_axes=(_Z,), synchronization=ruckig.Synchronization.No
        )
        if self._rising or not at_rest:
            return
        if self._at_rest_since is None:
            self._at_rest_since = now
        self._forces.append((np.asarray(measured_pose, dtype=float)[:3, :3] @ wrench.force)[:2])
        if now - self._at_rest_since < _MEASURE_S:
            return
        mean = np.mean(self._forces, axis=0)
        self.metrics.lateral_force_n = (float(mean[0]), float(mean[1]))
        self._succeed(
            f"lifted to z {z:.2f} mm, pressing {force:.2f} N, lateral force "
            f"{math.hypot(*mean):.2f} N"
        )


class Reseat(Primitive):
    """Re-seats a plug that stopped short of its insertion depth, a bounded number of times.

    A re-seat runs three primitives in turn (see :mod:`bt_insert.motion.reseat`):

    1. :class:`Unload` relieves the press and lifts the plug slightly, never above
       :func:`~bt_insert.motion.reseat.lift_ceiling` (the plug stays in the opening);
    2. :class:`MoveTo` moves the setpoint onto the plug by the wrist's deflection:
       :func:`~bt_insert.motion.reseat.recentre_step` of the lateral force measured at rest,
       over ``seat.reseat_stiffness_n_per_mm``, the force taken at most
       ``insertion.spiral.jam_force_n``;
    3. :class:`SeatPush` pushes again up to ``seat.force_n`` while drawing a figure eight of
       ``seat.reseat_wiggle_mm`` at ``seat.reseat_wiggle_speed_mm_s``.

    Succeeds when a push seats the plug. A push that stops short again
    (:func:`~bt_insert.motion.depth.is_short`) begins the next re-seat, up to
    ``seat.reseat_attempts``; the primitive fails when they are used up, at once when a
    push goes past the insertion depth (an opening that is not the mate: pushing again
    cannot help), and when a step fails. It is one primitive to the control loop: the force
    limits hold throughout, and a cancel brakes it like any other.

    Args:
        contact_height_mm: World z of the tool at contact (the depth reference).
        expected_depth_mm: The plug's insertion depth below the contact height.
        config: Full configuration.
        name: Name shown in handles.

    Raises:
        InputError: If a height or depth is not finite, the depth is not positive, or
            ``insertion.seat.reseat_attempts`` is 0.
    """

    def __init__(
        self,
        contact_height_mm: float,
        expected_depth_mm: float,
        config: Config,
        name: str = "Reseat",
    ) -> None:
        super().__init__(config, name)
        _check_push_depths(name, contact_height_mm, expected_depth_mm)
        if config.insertion.seat.reseat_attempts < 1:
            raise InputError(f"{name}: insertion.seat.reseat_attempts is 0: re-seating is off")
        self._contact_height = float(contact_height_mm)
        self._expected = float(expected_depth_mm)
        self._child: Primitive | None = None
        self._commanded: MotionState | None = None
        self._centre: tuple[float, float] | None = None
        self._shift_mm = 0.0
        self.metrics.contact_height_mm = self._contact_height

    def workspace_points(self, start: MotionState) -> FloatArray:
        """The lift's ceiling and the push's bottom, as far out as every re-centring and the
        wiggle may take the tool.

        Args:
            start: Commanded state at the start.

        Returns:
            (8, 3) positions.
        """
        insertion = self.config.insertion
        seat = insertion.seat
        step = insertion.spiral.jam_force_n / seat.reseat_stiffness_n_per_mm
        reach = seat.reseat_attempts * step + seat.reseat_wiggle_mm
        top = start.position.copy()
        top[_Z] = max(top[_Z], lift_ceiling(self._contact_height, insertion))
        bottom = _push_bottom(start, self._contact_height, self._expected, self.config)
        return np.vstack([_square_corners(top, reach), _square_corners(bottom, reach)])

    def _on_begin(self, start: MotionState, now: float) -> None:
        self._commanded = start
        self._lift(start, now)

    def _setpoint(self, generator: CartesianGenerator) -> MotionState:
        return generator.state() if self._commanded is None else self._commanded

    def _start(self, child: Primitive, state: MotionState, now: float) -> None:
        child.begin(state, self.generator.cycle_time, now)
        self._child = child

    def _lift(self, state: MotionState, now: float) -> None:
        # A push ends wherever its wiggle was: the next lift goes back to the re-centred
        # point, so that re-seats never wander off by the wiggle.
        self.metrics.reseats += 1
        ceiling = lift_ceiling(self._contact_height, self.config.insertion)
        lift = Unload(ceiling, self.config, name=f"{self.name} lift", hold_xy_mm=self._centre)
        self._start(lift, state, now)

    def _on_update(self, measured_pose: FloatArray, wrench: Wrench | None, now: float) -> None:
        child = self._child
        assert child is not None
        state = self._commanded = child.update(measured_pose, wrench, now)
        if isinstance(child, SeatPush):
            self.metrics.depth_mm = child.metrics.depth_mm
            self.metrics.seating_force_n = child.metrics.seating_force_n
        if not child.done:
            return
        count = self.metrics.reseats
        if isinstance(child, SeatPush):
            self._after_push(child, state, now)
        elif child.status is not PrimitiveStatus.SUCCEEDED:
            self._fail(f"re-seat {count}: {child.name}: {child.reason}")
        elif isinstance(child, Unload):
            self._recentre(child, state, now)
        else:
            self._push(state, now)

    def _recentre(self, lift: Unload, state: MotionState, now: float) -> None:
        insertion = self.config.insertion
        force = lift.metrics.lateral_force_n
        assert force is not None
        shift = recentre_step(
            force, insertion.seat.reseat_stiffness_n_per_mm, insertion.spiral.jam_force_n
        )
        self._shift_mm = float(np.hypot(*shift))
        target = np.array(state.pose, dtype=float)
        target[:2, 3] += shift
        self._centre = (float(target[0, 3]), float(target[1, 3]))
        self._start(MoveTo(target, self.config, name=f"{self.name} recentre"), state, now)

    def _push(self, state: MotionState, now: float) -> None:
        seat = self.config.insertion.seat
        push = SeatPush(
            self._contact_height,
            self._expected,
            self.config,
            name=f"{self.name} push",
            wiggle_mm=seat.reseat_wiggle_mm,
            wiggle_speed_mm_s=seat.reseat_wiggle_speed_mm_s,
        )
        self._start(push, state, now)

    def _after_push(self, push: SeatPush, state: MotionState, now: float) -> None:
        seat = self.config.insertion.seat
        count = self.metrics.reseats
        if push.status is PrimitiveStatus.SUCCEEDED:
            self._succeed(
                f"re-seat {count} freed the plug (re-centred by {self._shift_mm:.2f} mm): "
                f"{push.reason}"
            )
            return
        depth = push.metrics.depth_mm
        if (
            count < seat.reseat_attempts
            and depth is not None
            and is_short(depth, self._expected, seat)
        ):
            self._lift(state, now)
            return
        self._fail(f"after {count} re-seat{'s' if count > 1 else ''}: {push.reason}")
