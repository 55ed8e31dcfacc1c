"""Primitives as state machines over (measured pose, wrench), without a cell.

The measured pose is the commanded one (a stiff robot) and the wrench comes from a contact
spring against a small height map, so each primitive's logic is exercised on its own.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from bt_insert.cell import Wrench
from bt_insert.config import Config, config_from_dict
from bt_insert.errors import InputError
from bt_insert.geometry import (
    FloatArray,
    make_transform,
    rot_x,
    rot_z,
    rotation_vector,
    tool_down_pose,
)
from bt_insert.motion.primitives import (
    GuardedDescend,
    MoveTo,
    Primitive,
    PrimitiveStatus,
    Retract,
    SpiralSearch,
    Stop,
    pose_error,
)
from bt_insert.motion.trajectory import MotionState

DT = 0.0035
STIFFNESS = 40.0
PLATE_Z = 97.0
CONFIG = Config()

Surface = Callable[[FloatArray, float], float]
"""Height of the surface under the tool at a pose and time."""


def flat(pose: FloatArray, t: float) -> float:
    return PLATE_Z


def wrench_on(surface: Surface, pose: FloatArray, t: float) -> Wrench:
    penetration = max(0.0, surface(pose, t) - pose[2, 3])
    return Wrench(np.array([0.0, 0.0, -STIFFNESS * penetration]), np.zeros(3), t)


def drive(
    primitive: Primitive,
    start: MotionState,
    surface: Surface | None = None,
    max_cycles: int = 20_000,
    measured: Callable[[FloatArray], FloatArray] = lambda commanded: commanded,
) -> tuple[MotionState, FloatArray]:
    """Runs a primitive to its end; returns the last state and all commanded poses."""
    primitive.begin(start, DT, 0.0)
    pose, t, poses = start.pose, 0.0, []
    state = start
    for _ in range(max_cycles):
        wrench = wrench_on(surface or (lambda pose, t: -math.inf), measured(pose), t)
        state = primitive.update(measured(pose), wrench, t)
        pose = state.pose
        poses.append(pose)
        t += DT
        if primitive.done:
            break
    return state, np.array(poses)


def derivatives(poses: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Norms of the finite-difference velocity, acceleration and jerk of commanded positions."""
    positions = np.vstack([poses[:1, :3, 3], poses[:, :3, 3]])
    velocity = np.diff(positions, axis=0) / DT
    acceleration = np.diff(velocity, axis=0) / DT
    jerk = np.diff(acceleration, axis=0) / DT
    return (
        np.linalg.norm(velocity, axis=1),
        np.linalg.norm(acceleration, axis=1),
        np.linalg.norm(jerk, axis=1),
    )


AT_100 = MotionState.at_rest(tool_down_pose(0.0, 0.0, 100.0, 0.0))


def test_move_to_reaches_a_tilted_pose_inside_the_limits() -> None:
    target = make_transform(rot_z(0.8) @ rot_x(math.pi - 0.5), [60.0, -30.0, 180.0])
    move = MoveTo(target, CONFIG)
    state, poses = drive(move, AT_100)
    assert move.status is PrimitiveStatus.SUCCEEDED, move.reason
    position_error, angle_error = pose_error(state.pose, target)
    assert position_error <= CONFIG.motion.position_tolerance_mm
    assert math.degrees(angle_error) <= CONFIG.motion.angle_tolerance_deg
    speed, acceleration, jerk = derivatives(poses)
    motion = CONFIG.motion
    assert speed.max() <= motion.max_velocity_mm_s * 1.001
    assert acceleration.max() <= motion.max_acceleration_mm_s2 * 1.001
    assert jerk.max() <= motion.max_jerk_mm_s3 * 1.001
    assert move.metrics.cycles == len(poses)


def test_move_to_fails_when_the_measured_pose_does_not_follow() -> None:
    move = MoveTo(tool_down_pose(10.0, 0.0, 100.0), CONFIG)
    drive(move, AT_100, measured=lambda commanded: AT_100.pose)
    assert move.status is PrimitiveStatus.FAILED
    assert "did not settle" in move.reason and "10.000 mm" in move.reason


def test_move_to_refuses_a_non_rigid_target() -> None:
    with pytest.raises(InputError, match="MoveTo target"):
        MoveTo(np.diag([2.0, 1.0, 1.0, 1.0]), CONFIG)


def test_primitives_are_single_use() -> None:
    stop = Stop(CONFIG)
    drive(stop, AT_100)
    assert stop.status is PrimitiveStatus.SUCCEEDED
    with pytest.raises(RuntimeError, match="single use"):
        stop.begin(AT_100, DT, 0.0)


def test_retract_rises_straight_up_keeping_xy_and_orientation() -> None:
    start = MotionState.at_rest(tool_down_pose(5.0, 6.0, 100.0, 0.3))
    retract = Retract(40.0, CONFIG)
    state, poses = drive(retract, start)
    assert retract.status is PrimitiveStatus.SUCCEEDED
    assert np.allclose(state.pose[:3, 3], [5.0, 6.0, 140.0])
    assert np.allclose(poses[:, :2, 3], [5.0, 6.0])
    assert np.allclose(state.pose[:3, :3], start.pose[:3, :3])
    assert Retract(150.0, CONFIG, absolute=True).target_pose(start)[2, 3] == 150.0


def test_retract_never_descends() -> None:
    below = Retract(50.0, CONFIG, absolute=True)
    assert np.allclose(below.target_pose(AT_100), AT_100.pose)
    drive(below, AT_100)
    assert below.status is PrimitiveStatus.SUCCEEDED
    with pytest.raises(InputError, match="positive"):
        Retract(-1.0, CONFIG)


def test_stop_ramps_a_moving_tool_to_rest() -> None:
    moving = MotionState(
        tool_down_pose(0.0, 0.0, 100.0), np.array([120.0, 0.0, -40.0, 0.0, 0.0, 0.8]), np.zeros(6)
    )
    stop = Stop(CONFIG)
    state, poses = drive(stop, moving)
    assert stop.status is PrimitiveStatus.SUCCEEDED
    assert state.is_at_rest()
    _, acceleration, jerk = derivatives(poses)
    assert acceleration[1:].max() <= CONFIG.motion.max_acceleration_mm_s2 * 1.001
    assert jerk[2:].max() <= CONFIG.motion.max_jerk_mm_s3 * 1.001


def test_guarded_descend_settles_on_the_contact_force() -> None:
    descend = GuardedDescend(CONFIG)
    _, poses = drive(descend, AT_100, flat)
    assert descend.status is PrimitiveStatus.SUCCEEDED, descend.reason
    forces = STIFFNESS * np.maximum(0.0, PLATE_Z - poses[:, 2, 3])
    assert forces[-1] == pytest.approx(1.0, abs=CONFIG.insertion.contact_force_tolerance_n)
    assert forces.max() < 2.0
    assert descend.metrics.contact_height_mm == pytest.approx(PLATE_Z - 1.0 / STIFFNESS, abs=0.01)
    # Free-space descent at the approach speed.
    speed, _, _ = derivatives(poses)
    assert speed[100:200] == pytest.approx(CONFIG.insertion.approach_speed_mm_s)
    assert np.allclose(poses[:, :2, 3], 0.0)


def test_guarded_descend_fails_below_its_search_depth() -> None:
    descend = GuardedDescend(CONFIG)
    state, _ = drive(descend, AT_100, lambda pose, t: 50.0)
    assert descend.status is PrimitiveStatus.FAILED
    assert "no contact within 8.0 mm" in descend.reason
    assert state.position[2] == pytest.approx(92.0, abs=0.05)


def test_guarded_descend_notices_a_peg_that_drops_straight_in() -> None:
    descend = GuardedDescend(CONFIG, expected_surface_z_mm=PLATE_Z)
    state, _ = drive(descend, AT_100, lambda pose, t: PLATE_Z - 10.0)
    assert descend.status is PrimitiveStatus.SUCCEEDED, descend.reason
    assert "entered the hole" in descend.reason
    assert descend.metrics.contact_height_mm == PLATE_Z
    insertion = CONFIG.insertion
    assert state.position[2] == pytest.approx(
        PLATE_Z - insertion.insertion_depth_mm - insertion.surface_margin_mm, abs=0.01
    )
    with pytest.raises(InputError, match="expected_surface_z_mm"):
        GuardedDescend(CONFIG, expected_surface_z_mm=math.nan)


def test_guarded_descend_takes_a_plate_below_its_estimate_for_contact_not_a_hole() -> None:
    # Regression (fault campaign): the depth camera put the plate 2.5 mm too high; the
    # descent passed the estimate by the insertion depth in free air, and the episode was
    # reported inserted with the peg above the plate. The plate is found by force instead.
    surface = PLATE_Z - 2.5
    descend = GuardedDescend(CONFIG, expected_surface_z_mm=PLATE_Z)
    drive(descend, AT_100, lambda pose, t: surface)
    assert descend.status is PrimitiveStatus.SUCCEEDED, descend.reason
    assert "entered the hole" not in descend.reason
    assert descend.metrics.contact_height_mm == pytest.approx(surface - 1.0 / STIFFNESS, abs=0.05)


def test_guarded_descend_fails_when_contact_does_not_settle() -> None:
    # A surface vibrating by +-0.1 mm at 5 Hz swings the force by +-4 N around any hold.
    config = config_from_dict({"insertion": {"contact_settle_timeout_s": 0.5}})
    descend = GuardedDescend(config)
    drive(descend, AT_100, lambda pose, t: PLATE_Z + 0.1 * math.sin(2 * math.pi * 5 * t))
    assert descend.status is PrimitiveStatus.FAILED
    assert "did not settle" in descend.reason


SMALL_SPIRAL = config_from_dict(
    {"insertion": {"spiral": {"max_radius_mm": 1.0, "turns": 2.0, "stuck_timeout_s": 0.5}}}
)


def contact_start(config: Config = CONFIG) -> tuple[MotionState, float]:
    descend = GuardedDescend(config)
    state, _ = drive(descend, AT_100, flat)
    assert descend.metrics.contact_height_mm is not None
    return state, descend.metrics.contact_height_mm


def hole_at(centre: FloatArray, radius: float, floor_z: float) -> Surface:
    """A round hole; a tip that entered it stays in it (the walls) until above the plate."""
    captured = False

    def surface(pose: FloatArray, t: float) -> float:
        nonlocal captured
        over = math.hypot(pose[0, 3] - centre[0], pose[1, 3] - centre[1]) < radius
        captured = (captured or over) and (over or pose[2, 3] < PLATE_Z)
        return floor_z if captured else PLATE_Z

    return surface


def test_spiral_finds_a_hole_on_its_path_and_reports_radius_and_turns() -> None:
    start, contact_z = contact_start(SMALL_SPIRAL)
    search = SpiralSearch(contact_z, SMALL_SPIRAL)
    theta = 1.5 * 2 * math.pi
    centre = start.position[:2] + search.spiral.point(theta)
    state, _ = drive(search, start, hole_at(centre, 0.3, PLATE_Z - 10.0))
    assert search.status is PrimitiveStatus.SUCCEEDED, search.reason
    # It stops where it first meets the hole: 0.3 mm before the centre, 0.06 turns at 0.75 mm.
    assert search.metrics.spiral_turns == pytest.approx(1.5 - 0.064, abs=0.02)
    assert search.metrics.spiral_radius_mm == pytest.approx(0.75 - 0.032, abs=0.02)
    assert state.position[2] <= contact_z - SMALL_SPIRAL.insertion.insertion_depth_mm
    # The search paused over the hole: the tool went straight down inside it.
    assert np.hypot(*(state.position[:2] - centre)) < 0.3
    assert search.metrics.contact_height_mm == contact_z


def test_spiral_fails_when_radius_and_turns_run_out() -> None:
    start, contact_z = contact_start(SMALL_SPIRAL)
    search = SpiralSearch(contact_z, SMALL_SPIRAL)
    _, poses = drive(search, start, flat)
    assert search.status is PrimitiveStatus.FAILED
    assert "spiral exhausted" in search.reason
    assert search.metrics.spiral_radius_mm == pytest.approx(1.0)
    assert search.metrics.spiral_turns == pytest.approx(2.0)
    radii = np.hypot(*(poses[:, :2, 3] - start.position[:2]).T)
    assert radii.max() <= 1.0 + 0.01
    forces = STIFFNESS * np.maximum(0.0, PLATE_Z - poses[:, 2, 3])
    assert forces[100:] == pytest.approx(1.0, abs=0.05)
    speed = np.linalg.norm(np.diff(poses[:, :2, 3], axis=0), axis=1) / DT
    assert np.median(speed) == pytest.approx(
        SMALL_SPIRAL.insertion.spiral.tangential_speed_mm_s, rel=0.01
    )


def test_spiral_fails_when_the_peg_is_stuck_part_way_in() -> None:
    start, contact_z = contact_start(SMALL_SPIRAL)
    search = SpiralSearch(contact_z, SMALL_SPIRAL)
    centre = start.position[:2] + search.spiral.point(2 * math.pi)
    drive(search, start, hole_at(centre, 0.3, PLATE_Z - 1.0))
    assert search.status is PrimitiveStatus.FAILED
    assert "stuck" in search.reason


def test_workspace_points_cover_each_primitive() -> None:
    assert np.allclose(GuardedDescend(CONFIG).workspace_points(AT_100), [[0.0, 0.0, 92.0]])
    corners = SpiralSearch(97.0, CONFIG).workspace_points(AT_100)
    assert corners[:, :2].min() == -5.0 and corners[:, :2].max() == 5.0
    assert corners[:, 2].min() == pytest.approx(95.0)
    assert np.allclose(Retract(10.0, CONFIG).workspace_points(AT_100), [[0.0, 0.0, 110.0]])


def test_pose_error_measures_position_and_angle() -> None:
    a = tool_down_pose(0.0, 0.0, 0.0, 0.0)
    b = tool_down_pose(3.0, 4.0, 0.0, 0.1)
    position, angle = pose_error(a, b)
    assert position == pytest.approx(5.0)
    assert angle == pytest.approx(0.1)
    assert np.linalg.norm(rotation_vector(a[:3, :3] @ b[:3, :3].T)) == pytest.approx(0.1)
