"""ruckig over a Cartesian pose: six axes, jerk-limited, one update per control cycle.

The six axes are world x, y, z in mm and a rotation vector in rad, expressed in the world
frame, of the orientation relative to a reference orientation ``R0`` taken when the
generator is reset (``R = Exp(r) @ R0``). A primitive resets the generator at its start, so
the rotation vector starts at zero, where its rate is exactly the angular velocity, and a
straight move from zero turns about one fixed axis (the shortest rotation).

Limits come from :class:`~bt_insert.config.MotionConfig` and apply to the norm of the
linear (or angular) vector: ruckig bounds each axis separately, so the per-axis bounds are
the configured bound times a unit vector of *scales* (:func:`direction_scales`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import ruckig
from numpy.typing import ArrayLike

from bt_insert.config import MotionConfig, TransitConfig
from bt_insert.errors import BtInsertError
from bt_insert.geometry import (
    FloatArray,
    rotation_from_vector,
    rotation_vector,
    skew,
)

_SCALE_FLOOR = 0.02
"""Smallest per-axis share of a limit, so an axis that should not move can still brake."""


@dataclass(frozen=True)
class MotionState:
    """Commanded kinematic state of the tool.

    Attributes:
        pose: ``T_world_tool`` (4x4).
        velocity: Linear velocity (mm/s) then angular velocity (rad/s), world frame.
        acceleration: Linear (mm/s^2) then angular (rad/s^2) acceleration, world frame.
    """

    pose: FloatArray
    velocity: FloatArray = field(default_factory=lambda: np.zeros(6))
    acceleration: FloatArray = field(default_factory=lambda: np.zeros(6))

    @classmethod
    def at_rest(cls, pose: ArrayLike) -> MotionState:
        """State at ``pose`` with zero velocity and acceleration.

        Args:
            pose: ``T_world_tool``.

        Returns:
            The state.
        """
        return cls(np.array(pose, dtype=float))

    @property
    def position(self) -> FloatArray:
        """Tool position in mm."""
        return self.pose[:3, 3]

    def is_at_rest(self, tolerance: float = 1e-9) -> bool:
        """True when velocity and acceleration vanish.

        Args:
            tolerance: Largest magnitude (per component) still counted as zero.

        Returns:
            Whether the tool is at rest.
        """
        return bool(
            np.all(np.abs(self.velocity) <= tolerance)
            and np.all(np.abs(self.acceleration) <= tolerance)
        )


class TrajectoryError(BtInsertError, RuntimeError):
    """ruckig could not compute the next cycle of a trajectory."""


def direction_scales(direction: ArrayLike, floor: float = _SCALE_FLOOR) -> FloatArray:
    """Per-axis shares of a vector limit such that the vector's norm stays within it.

    Each share is the absolute direction cosine, at least ``floor``, and the shares are
    renormalised to a unit vector: then ``|v_i| <= s_i * limit`` for all ``i`` implies
    ``|v| <= limit``. Along ``direction`` the full limit is available.

    Args:
        direction: 3-vector; zero (or tiny) gives equal shares.
        floor: Minimum share before renormalisation.

    Returns:
        Unit 3-vector of non-negative shares.
    """
    d = np.abs(np.asarray(direction, dtype=float).reshape(3))
    norm = float(np.linalg.norm(d))
    if norm < 1e-12:
        return np.full(3, 1.0 / math.sqrt(3.0))
    shares = np.maximum(d / norm, floor)
    return shares / float(np.linalg.norm(shares))


def _widened(shares: FloatArray, velocity: FloatArray) -> FloatArray:
    """Shares at least as large as the direction cosines of ``velocity``, renormalised."""
    speed = float(np.linalg.norm(velocity))
    if speed < 1e-9:
        return shares / float(np.linalg.norm(shares))
    combined = np.maximum(shares, np.abs(velocity) / speed)
    return combined / float(np.linalg.norm(combined))


def _left_jacobian(rotvec: FloatArray) -> FloatArray:
    """Maps rotation-vector rates to world angular velocity at ``rotvec``."""
    angle = float(np.linalg.norm(rotvec))
    K = skew(rotvec)
    if angle < 1e-6:
        return np.eye(3) + 0.5 * K
    return (
        np.eye(3)
        + ((1.0 - math.cos(angle)) / angle**2) * K
        + ((angle - math.sin(angle)) / angle**3) * (K @ K)
    )


class CartesianGenerator:
    """A six-axis ruckig generator for the tool pose, stepped once per control cycle.

    Args:
        cycle_time: Control cycle in seconds.
        motion: Limits (velocity, acceleration, jerk; linear and angular): ``motion``'s,
            or ``motion.transit``'s for a move clear of every surface.
    """

    def __init__(self, cycle_time: float, motion: MotionConfig | TransitConfig) -> None:
        self._cycle_time = float(cycle_time)
        self._motion = motion
        self._otg = ruckig.Ruckig(6, self._cycle_time)
        self._input = ruckig.InputParameter(6)
        self._output = ruckig.OutputParameter(6)
        self._R0 = np.eye(3)
        self._sync_fallbacks = 0
        self._mode: tuple[frozenset[int], frozenset[int], ruckig.Synchronization] | None = None
        self.set_scales(np.full(3, 1.0 / math.sqrt(3.0)), np.full(3, 1.0 / math.sqrt(3.0)))

    @property
    def cycle_time(self) -> float:
        """Control cycle in seconds."""
        return self._cycle_time

    @property
    def sync_fallbacks(self) -> int:
        """Cycles in which ruckig's synchronisation failed and the axes ran unsynchronised."""
        return self._sync_fallbacks

    @property
    def reference_rotation(self) -> FloatArray:
        """``R0``: the orientation at which the rotation coordinates are zero."""
        return self._R0.copy()

    def reset(self, state: MotionState) -> None:
        """Starts from a commanded state; its orientation becomes the reference.

        Args:
            state: Current commanded state.
        """
        self._R0 = np.array(state.pose[:3, :3], dtype=float)
        self._input.current_position = [*state.pose[:3, 3].tolist(), 0.0, 0.0, 0.0]
        self._input.current_velocity = np.asarray(state.velocity, dtype=float).tolist()
        self._input.current_acceleration = np.asarray(state.acceleration, dtype=float).tolist()
        self._otg.reset()

    def set_scales(self, linear: ArrayLike, angular: ArrayLike) -> None:
        """Sets the per-axis shares of the linear and angular limits.

        The shares are widened along the current velocity (and renormalised), so a
        generator taking over a moving tool can brake it on every axis: an axis that is
        moving fast with a tiny share would need seconds and a long detour to stop.

        Args:
            linear: Shares of x, y, z (see :func:`direction_scales`).
            angular: Shares of rx, ry, rz.
        """
        m = self._motion
        velocity = self.velocity
        lin = _widened(np.asarray(linear, dtype=float).reshape(3), velocity[:3])
        ang = _widened(np.asarray(angular, dtype=float).reshape(3), velocity[3:])
        self._input.max_velocity = [
            *(lin * m.max_velocity_mm_s).tolist(),
            *(ang * m.max_angular_velocity_rad_s).tolist(),
        ]
        self._input.max_acceleration = [
            *(lin * m.max_acceleration_mm_s2).tolist(),
            *(ang * m.max_angular_acceleration_rad_s2).tolist(),
        ]
        self._input.max_jerk = [
            *(lin * m.max_jerk_mm_s3).tolist(),
            *(ang * m.max_angular_jerk_rad_s3).tolist(),
        ]

    def coordinates(self, pose: ArrayLike) -> FloatArray:
        """Generator coordinates of a pose: position and rotation vector relative to ``R0``.

        Args:
            pose: ``T_world_tool``.

        Returns:
            The 6-vector.
        """
        T = np.asarray(pose, dtype=float)
        return np.concatenate([T[:3, 3], rotation_vector(T[:3, :3] @ self._R0.T)])

    @property
    def position(self) -> FloatArray:
        """Current coordinates (6-vector)."""
        return np.array(self._input.current_position, dtype=float)

    @property
    def velocity(self) -> FloatArray:
        """Current coordinate rates (6-vector)."""
        return np.array(self._input.current_velocity, dtype=float)

    def update(
        self,
        target_position: ArrayLike,
        target_velocity: ArrayLike | None = None,
        velocity_axes: Iterable[int] = (),
        synchronization: ruckig.Synchronization = ruckig.Synchronization.Phase,
        independent_axes: Iterable[int] = (),
        minimum_duration: float | None = None,
    ) -> bool:
        """Advances one cycle towards a target.

        Args:
            target_position: 6 coordinates to reach (ignored on velocity axes).
            target_velocity: 6 rates to have at the target (zero when omitted); on velocity
                axes the rate to reach.
            velocity_axes: Indices of axes that use ruckig's velocity interface.
            synchronization: How the axes are synchronised.
            independent_axes: Axes that are not synchronised with the others.
            minimum_duration: Lower bound on the trajectory duration in seconds.

        Returns:
            True when the target is reached (ruckig ``Finished``).

        Raises:
            TrajectoryError: If ruckig fails on the input (non-finite target, ...), also
                without synchronisation.
        """
        inp = self._input
        inp.target_position = np.asarray(target_position, dtype=float).reshape(6).tolist()
        inp.target_velocity = (
            [0.0] * 6
            if target_velocity is None
            else np.asarray(target_velocity, dtype=float).reshape(6).tolist()
        )
        inp.target_acceleration = [0.0] * 6
        mode = (frozenset(velocity_axes), frozenset(independent_axes), synchronization)
        if mode != self._mode:
            # Interfaces rarely change between cycles; setting them costs as much as ruckig.
            self._apply_mode(*mode)
        inp.minimum_duration = minimum_duration
        try:
            result = self._update_once()
        except TrajectoryError:
            if synchronization == ruckig.Synchronization.No and not mode[1]:
                raise
            # ruckig's synchronisation step fails on rare, valid inputs (pantor/ruckig#24,
            # #96, #129); for one cycle every axis then moves on its own, which stays
            # inside the limits.
            self._sync_fallbacks += 1
            self._mode = None
            inp.per_dof_synchronization = None
            inp.synchronization = ruckig.Synchronization.No
            inp.minimum_duration = None
            result = self._update_once()
        self._output.pass_to_input(inp)
        return bool(result == ruckig.Result.Finished)

    def _update_once(self) -> ruckig.Result:
        try:
            return self._otg.update(self._input, self._output)
        except ruckig.RuckigError as error:
            raise TrajectoryError(f"ruckig: {str(error).strip()}") from None
        except ValueError as error:
            # The binding raises ValueError for result codes its enum lacks (e.g. -101,
            # trajectory duration out of range).
            raise TrajectoryError(f"ruckig: {error}") from None

    def _apply_mode(
        self,
        velocity_axes: frozenset[int],
        independent_axes: frozenset[int],
        synchronization: ruckig.Synchronization,
    ) -> None:
        inp = self._input
        if velocity_axes and len(velocity_axes) < 6:
            inp.per_dof_control_interface = [
                ruckig.ControlInterface.Velocity
                if k in velocity_axes
                else ruckig.ControlInterface.Position
                for k in range(6)
            ]
            inp.control_interface = ruckig.ControlInterface.Position
        else:
            inp.per_dof_control_interface = None
            inp.control_interface = (
                ruckig.ControlInterface.Velocity
                if velocity_axes
                else ruckig.ControlInterface.Position
            )
        if independent_axes:
            inp.per_dof_synchronization = [
                ruckig.Synchronization.No if k in independent_axes else synchronization
                for k in range(6)
            ]
        else:
            inp.per_dof_synchronization = None
        inp.synchronization = synchronization
        self._mode = (velocity_axes, independent_axes, synchronization)

    def state(self) -> MotionState:
        """The commanded state after the last update.

        Returns:
            Pose, world velocity and acceleration. The angular acceleration omits the term
            of the changing Jacobian, which vanishes for rotations about a fixed axis.
        """
        q = self._input.current_position
        qd = np.array(self._input.current_velocity, dtype=float)
        qdd = np.array(self._input.current_acceleration, dtype=float)
        pose = np.eye(4)
        pose[:3, 3] = q[:3]
        if q[3] == 0.0 and q[4] == 0.0 and q[5] == 0.0:
            # Contact primitives hold the orientation: skip the exponential map.
            pose[:3, :3] = self._R0
            return MotionState(pose, qd, qdd)
        rotvec = np.array(q[3:6], dtype=float)
        pose[:3, :3] = rotation_from_vector(rotvec) @ self._R0
        J = _left_jacobian(rotvec)
        qd[3:] = J @ qd[3:]
        qdd[3:] = J @ qdd[3:]
        return MotionState(pose, qd, qdd)
