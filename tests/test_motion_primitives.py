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
from bt_insert.errors import ConfigError, InputError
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
    Reseat,
    Retract,
    SeatPush,
    SpiralSearch,
    Stop,
    Unload,
    Wiggle,
    pose_error,
    transit_floor_z_mm,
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


Lateral = Callable[[FloatArray, float], FloatArray]
"""World x, y force of the environment on the tool at a pose and time."""


def no_lateral(pose: FloatArray, t: float) -> FloatArray:
    return np.zeros(2)


def wrench_on(
    surface: Surface, pose: FloatArray, t: float, lateral: Lateral = no_lateral
) -> Wrench:
    penetration = max(0.0, surface(pose, t) - pose[2, 3])
    world = np.array([*lateral(pose, t), STIFFNESS * penetration])
    return Wrench(pose[:3, :3].T @ world, np.zeros(3), t)


def drive(
    primitive: Primitive,
    start: MotionState,
    surface: Surface | None = None,
    max_cycles: int = 20_000,
    measured: Callable[[FloatArray], FloatArray] = lambda commanded: commanded,
    lateral: Lateral = no_lateral,
) -> tuple[MotionState, FloatArray]:
    """Runs a primitive to its end; returns the last state and all commanded poses."""
    primitive.begin(start, DT, 0.0)
    pose, t, poses = start.pose, 0.0, []
    state = start
    for _ in range(max_cycles):
        surface_now = surface or (lambda pose, t: -math.inf)
        wrench = wrench_on(surface_now, measured(pose), t, lateral)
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


def test_a_move_clear_of_the_floor_runs_at_transit_limits_and_one_below_at_motions() -> None:
    motion = CONFIG.motion
    target = tool_down_pose(250.0, 0.0, 300.0, 0.4)
    fast = MoveTo(target, CONFIG, transit_floor_z_mm=100.0 - 8.1)
    _, poses = drive(fast, AT_100)
    assert fast.status is PrimitiveStatus.SUCCEEDED, fast.reason
    speed, acceleration, _ = derivatives(poses)
    assert motion.max_velocity_mm_s < speed.max() <= motion.transit.max_velocity_mm_s * 1.001
    assert acceleration.max() <= motion.transit.max_acceleration_mm_s2 * 1.001
    # The start lies less than the transit's braking distance above the floor (8 mm at
    # 200 mm/s and 2,500 mm/s^2): the motion limits hold.
    slow = MoveTo(target, CONFIG, transit_floor_z_mm=100.0 - 7.5)
    _, slow_poses = drive(slow, AT_100)
    assert derivatives(slow_poses)[0].max() <= motion.max_velocity_mm_s * 1.001
    assert len(slow_poses) > len(poses)
    off = config_from_dict({"motion": {"transit": {"enabled": False}}})
    _, off_poses = drive(MoveTo(target, off, transit_floor_z_mm=0.0), AT_100)
    assert derivatives(off_poses)[0].max() <= motion.max_velocity_mm_s * 1.001


def test_a_stop_brakes_a_transit_move_at_the_transits_deceleration() -> None:
    motion = CONFIG.motion
    moving = MotionState(
        AT_100.pose, np.array([motion.transit.max_velocity_mm_s, 0, 0, 0, 0, 0]), np.zeros(6)
    )
    distances = {}
    for enabled in (True, False):
        config = config_from_dict({"motion": {"transit": {"enabled": enabled}}})
        stop = Stop(config)
        state, poses = drive(stop, moving)
        assert stop.status is PrimitiveStatus.SUCCEEDED and state.is_at_rest()
        distances[enabled] = float(np.linalg.norm(poses[-1, :3, 3] - AT_100.pose[:3, 3]))
        limits = motion.transit if enabled else motion
        assert derivatives(poses)[1][2:].max() <= limits.max_acceleration_mm_s2 * 1.001
    assert distances[True] < 0.6 * distances[False]
    # Slower than motion's top speed, a stop brakes as it always did.
    slow = MotionState(AT_100.pose, np.array([100.0, 0, 0, 0, 0, 0]), np.zeros(6))
    assert Stop(CONFIG).trajectory_limits(slow) is CONFIG.motion


def test_the_transit_floor_is_the_highest_plate_and_its_clearance() -> None:
    insertion = CONFIG.insertion
    floor = transit_floor_z_mm([70.0, 72.5, 71.0], insertion)
    assert floor == pytest.approx(72.5 + insertion.plate_clearance_mm)
    with pytest.raises(InputError, match="finite plate heights"):
        transit_floor_z_mm([], insertion)
    with pytest.raises(InputError, match="finite plate heights"):
        transit_floor_z_mm([70.0, math.nan], insertion)
    with pytest.raises(InputError, match="transit_floor_z_mm"):
        MoveTo(AT_100.pose, CONFIG, transit_floor_z_mm=math.inf)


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


def test_spiral_fails_when_the_peg_is_caught_part_way_in() -> None:
    start, contact_z = contact_start(SMALL_SPIRAL)
    search = SpiralSearch(contact_z, SMALL_SPIRAL)
    centre = start.position[:2] + search.spiral.point(2 * math.pi)
    surface = hole_at(centre, 0.3, PLATE_Z - 0.6)

    def walls(pose: FloatArray, t: float) -> FloatArray:
        # Held in the opening, the wrist deflects as the setpoint moves on: 5 N/mm.
        if surface(pose, t) < PLATE_Z:
            return -5.0 * (pose[:2, 3] - centre)
        return np.zeros(2)

    drive(search, start, surface, lateral=walls)
    assert search.status is PrimitiveStatus.FAILED
    assert "caught" in search.reason and "jam_force_n" in search.reason


def test_spiral_moves_on_from_a_lead_in_it_cannot_pass() -> None:
    start, contact_z = contact_start(SMALL_SPIRAL)
    search = SpiralSearch(contact_z, SMALL_SPIRAL)
    # A dip of 0.3 mm on the path (a chamfer the peg cannot get past), a hole further on.
    dip = start.position[:2] + search.spiral.point(0.6 * 2 * math.pi)
    hole = start.position[:2] + search.spiral.point(1.6 * 2 * math.pi)
    in_hole = hole_at(hole, 0.3, PLATE_Z - 10.0)

    def surface(pose: FloatArray, t: float) -> float:
        if math.hypot(pose[0, 3] - dip[0], pose[1, 3] - dip[1]) < 0.3:
            return PLATE_Z - 0.3
        return in_hole(pose, t)

    drive(search, start, surface)
    assert search.status is PrimitiveStatus.SUCCEEDED, search.reason
    assert search.metrics.spiral_turns == pytest.approx(1.6, abs=0.1)


def test_seat_push_presses_to_its_bound_and_seats_a_plug_past_its_detent() -> None:
    floor = PLATE_Z - 8.0
    detent_top = floor + 1.5
    passed = False

    def plug_in_receptacle(pose: FloatArray, t: float) -> float:
        # The tip rests on the detent until the push beats 9 N, then goes to the floor.
        nonlocal passed
        passed = passed or STIFFNESS * (detent_top - pose[2, 3]) >= 9.0
        return floor if passed else detent_top

    entered = MotionState.at_rest(tool_down_pose(0.0, 0.0, PLATE_Z - 1.0))
    seat = SeatPush(PLATE_Z, 8.0, CONFIG)
    _, poses = drive(seat, entered, plug_in_receptacle)
    assert seat.status is PrimitiveStatus.SUCCEEDED, seat.reason
    assert seat.metrics.seating_force_n == pytest.approx(9.0, abs=0.5)
    forces = STIFFNESS * np.maximum(0.0, plug_in_receptacle(poses[-1], 0.0) - poses[:, 2, 3])
    assert forces.max() <= CONFIG.insertion.seat.force_n + 1.0
    assert forces[-1] == pytest.approx(CONFIG.insertion.seat.force_n, abs=0.5)
    # The depth is the tip's: the wrist's compression under the push is taken out, down to
    # the contact force the reference height (PLATE_Z, the unloaded tip here) is read at.
    assert CONFIG.insertion.seat.axial_stiffness_n_per_mm == STIFFNESS
    compression = CONFIG.insertion.contact_force_n / STIFFNESS
    assert seat.metrics.depth_mm == pytest.approx(8.0 + compression, abs=0.02)
    assert np.allclose(poses[:, :2, 3], 0.0)


def test_seat_push_fails_when_the_allowed_force_cannot_pass_the_detent() -> None:
    detent_top = PLATE_Z - 6.5
    weak = config_from_dict({"insertion": {"seat": {"force_n": 7.0}}})
    seat = SeatPush(PLATE_Z, 8.0, weak)
    entered = MotionState.at_rest(tool_down_pose(0.0, 0.0, PLATE_Z - 1.0))
    drive(seat, entered, lambda pose, t: detent_top)
    assert seat.status is PrimitiveStatus.FAILED
    assert "blocked" in seat.reason and "short of the insertion depth 8.00" in seat.reason
    with pytest.raises(InputError, match="insertion depth"):
        SeatPush(PLATE_Z, -1.0, CONFIG)


def test_seat_push_with_a_wiggle_draws_its_figure_eight_while_it_seats() -> None:
    floor = PLATE_Z - 8.0
    entered = MotionState.at_rest(tool_down_pose(0.0, 0.0, PLATE_Z - 1.0))
    seat = SeatPush(PLATE_Z, 8.0, CONFIG, wiggle_mm=0.1, wiggle_speed_mm_s=2.0)
    _, poses = drive(seat, entered, lambda pose, t: floor)
    assert seat.status is PrimitiveStatus.SUCCEEDED, seat.reason
    # Tracked a few cycles ahead within the arm's limits, the amplitude holds within 10 %.
    reach = np.abs(poses[:, :2, 3]).max(axis=0)
    assert np.all(reach > 0.09) and np.all(reach <= 0.11)
    assert seat.workspace_points(entered)[:, :2].max() == pytest.approx(0.1)
    with pytest.raises(InputError, match="wiggle"):
        SeatPush(PLATE_Z, 8.0, CONFIG, wiggle_mm=-0.1)


Pull = Callable[[FloatArray], float]
"""Pressing force along the tool axis (negative: pulling) at a commanded pose."""


def drive_pull(
    primitive: Primitive, start: MotionState, pressing: Pull, lateral: FloatArray
) -> tuple[list[float], FloatArray]:
    """Runs a primitive against a force that may pull; returns the forces and the poses."""
    primitive.begin(start, DT, 0.0)
    pose, t, forces, poses = start.pose, 0.0, [], []
    for _ in range(20_000):
        force = pressing(pose)
        world = np.array([*lateral, force])
        wrench = Wrench(pose[:3, :3].T @ world, np.zeros(3), t)
        pose = primitive.update(pose, wrench, t).pose
        forces.append(force)
        poses.append(pose)
        t += DT
        if primitive.done:
            break
    return forces, np.array(poses)


PRESSED = MotionState.at_rest(tool_down_pose(0.0, 0.0, PLATE_Z - 12.0 / STIFFNESS))


def test_unload_lifts_off_what_it_pressed_and_measures_the_lateral_force() -> None:
    def on_a_tongue(pose: FloatArray) -> float:
        return STIFFNESS * max(0.0, PLATE_Z - pose[2, 3])

    unload = Unload(PLATE_Z + 5.0, CONFIG)
    _, poses = drive_pull(unload, PRESSED, on_a_tongue, np.array([0.5, -0.25]))
    assert unload.status is PrimitiveStatus.SUCCEEDED, unload.reason
    # Relieved below half the contact force 0.0125 mm under the face, then 0.5 mm up.
    lift = CONFIG.insertion.seat.reseat_lift_mm
    assert poses[-1, 2, 3] == pytest.approx(PLATE_Z - 0.0125 + lift, abs=0.02)
    assert unload.metrics.lateral_force_n == pytest.approx((0.5, -0.25))
    assert np.allclose(poses[:, :2, 3], 0.0)


def test_unload_does_not_pull_out_a_plug_the_receptacle_holds() -> None:
    def retained(pose: FloatArray) -> float:
        return STIFFNESS * (PLATE_Z - pose[2, 3])  # the tip cannot move either way

    unload = Unload(PLATE_Z + 5.0, CONFIG)
    forces, poses = drive_pull(unload, PRESSED, retained, np.zeros(2))
    assert unload.status is PrimitiveStatus.SUCCEEDED
    pull = CONFIG.insertion.seat.reseat_pull_force_n
    assert -min(forces) == pytest.approx(pull, abs=0.3)
    assert poses[-1, 2, 3] < PLATE_Z + pull / STIFFNESS + 0.01


def test_unload_never_rises_above_its_ceiling() -> None:
    unload = Unload(PLATE_Z + 0.1, CONFIG)
    _, poses = drive_pull(unload, PRESSED, lambda pose: 0.0, np.zeros(2))
    assert unload.status is PrimitiveStatus.SUCCEEDED
    assert poses[:, 2, 3].max() <= PLATE_Z + 0.1 + 0.01
    assert unload.workspace_points(PRESSED)[0, 2] == pytest.approx(PLATE_Z + 0.1)


def test_reseat_gives_up_on_a_floor_it_cannot_pass_after_its_re_seats() -> None:
    floor = PLATE_Z - 1.2
    blocked = MotionState.at_rest(tool_down_pose(0.0, 0.0, floor - 12.0 / STIFFNESS))
    three = config_from_dict({"insertion": {"seat": {"reseat_attempts": 3}}})
    reseat = Reseat(PLATE_Z, 8.0, three)
    _, poses = drive(reseat, blocked, lambda pose, t: floor)
    assert reseat.status is PrimitiveStatus.FAILED
    seat = three.insertion.seat
    assert reseat.metrics.reseats == 3
    assert reseat.reason.startswith("after 3 re-seats: blocked 1.")
    forces = STIFFNESS * np.maximum(0.0, floor - poses[:, 2, 3])
    assert forces.max() <= seat.force_n + 0.5
    # Lifted off the floor each time, never out of the opening; wiggled, never re-centred
    # (no lateral force).
    assert floor < poses[:, 2, 3].max() <= PLATE_Z - CONFIG.insertion.insertion_depth_mm + 0.5
    assert np.abs(poses[:, :2, 3]).max() <= 1.1 * seat.reseat_wiggle_mm


def test_reseat_recentres_on_a_plug_the_walls_hold_and_seats_it() -> None:
    # The walls hold the plug 0.3 mm along +x of the start: the wrist pulls on it with
    # 5 N/mm; it passes the face 1.2 mm down only with the setpoint within 0.05 mm of it.
    stiffness = CONFIG.insertion.seat.reseat_stiffness_n_per_mm
    no_wiggle = config_from_dict({"insertion": {"seat": {"reseat_wiggle_mm": 0.0}}})
    passed = False

    def face(pose: FloatArray, t: float) -> float:
        nonlocal passed
        passed = passed or abs(pose[0, 3] - 0.3) < 0.05
        return PLATE_Z - 8.0 if passed else PLATE_Z - 1.2

    def wall(pose: FloatArray, t: float) -> FloatArray:
        return np.array([stiffness * (0.3 - pose[0, 3]), 0.0])

    blocked = MotionState.at_rest(tool_down_pose(0.0, 0.0, PLATE_Z - 1.5))
    reseat = Reseat(PLATE_Z, 8.0, no_wiggle)
    _, poses = drive(reseat, blocked, face, lateral=wall)
    assert reseat.status is PrimitiveStatus.SUCCEEDED, reseat.reason
    assert reseat.metrics.reseats == 1
    assert "re-seat 1 freed the plug (re-centred by 0.30 mm)" in reseat.reason
    assert poses[-1, 0, 3] == pytest.approx(0.3, abs=0.01)
    # The tip's depth: the compression under the push is taken out (see the seat push test).
    compression = CONFIG.insertion.contact_force_n / STIFFNESS
    assert reseat.metrics.depth_mm == pytest.approx(8.0 + compression, abs=0.05)


def test_reseat_stops_at_once_when_the_push_goes_past_the_depth() -> None:
    blocked = MotionState.at_rest(tool_down_pose(0.0, 0.0, PLATE_Z - 1.5))
    reseat = Reseat(PLATE_Z, 8.0, CONFIG)
    drive(reseat, blocked, lambda pose, t: PLATE_Z - 20.0)
    assert reseat.status is PrimitiveStatus.FAILED
    assert reseat.metrics.reseats == 1
    assert "past the insertion depth" in reseat.reason


def test_reseat_is_refused_when_re_seating_is_off() -> None:
    off = config_from_dict({"insertion": {"seat": {"reseat_attempts": 0}}})
    with pytest.raises(InputError, match="reseat_attempts is 0"):
        Reseat(PLATE_Z, 8.0, off)
    with pytest.raises(InputError, match="insertion depth"):
        Reseat(PLATE_Z, 0.0, CONFIG)


def test_seat_force_must_stay_well_below_the_safety_limit() -> None:
    with pytest.raises(ConfigError, match=r"insertion\.seat\.force_n"):
        config_from_dict({"insertion": {"seat": {"force_n": 14.0}}})
    config_from_dict({"insertion": {"seat": {"force_n": 14.0}}, "safety": {"max_force_n": 20.0}})


def test_wiggle_meets_the_walls_of_a_hole_and_measures_the_play() -> None:
    clearance, k = 0.2, 5.0

    def walls(pose: FloatArray, t: float) -> FloatArray:
        # A peg in a square hole: free within the clearance, then the wrist deflects.
        offset = pose[:2, 3]
        return -k * np.sign(offset) * np.maximum(0.0, np.abs(offset) - clearance)

    start = MotionState.at_rest(tool_down_pose(0.05, -0.1, PLATE_Z - 5.0))
    wiggle = Wiggle(CONFIG)
    state, poses = drive(
        wiggle, start, lambda pose, t: PLATE_Z - 5.0 + 0.5 / STIFFNESS, lateral=walls
    )
    assert wiggle.status is PrimitiveStatus.SUCCEEDED, wiggle.reason
    assert wiggle.metrics.wiggle_free is None
    assert wiggle.metrics.wiggle_axes_deg == (0.0, 90.0, 45.0, 135.0)
    threshold = CONFIG.insertion.wiggle.force_n
    side, diagonal = 2 * clearance, 2 * clearance * math.sqrt(2.0)
    deflected = 2 * threshold / k
    expected = (side + deflected,) * 2 + (diagonal + deflected,) * 2
    assert wiggle.metrics.wiggle_play_mm == pytest.approx(expected, abs=0.03)
    # With the compliance taken out from the force ramp, the play is the clearance: the
    # square's side along x and y, its diagonal along the diagonals.
    fit = wiggle.metrics.wiggle_fit_play_mm
    assert fit == pytest.approx((side, side, diagonal, diagonal), abs=0.03)
    # It ends in the middle of the play, and pushes little past the threshold (it brakes
    # within a few cycles at its slow speed).
    assert np.allclose(state.position[:2], 0.0, atol=0.03)
    pushes = [np.linalg.norm(walls(p, 0.0)) for p in poses]
    assert max(pushes) <= threshold + 0.3


def test_wiggle_lets_the_wrist_go_slack_before_it_probes() -> None:
    clearance, k = 0.2, 5.0

    def walls(pose: FloatArray, t: float) -> FloatArray:
        offset = pose[:2, 3]
        return -k * np.sign(offset) * np.maximum(0.0, np.abs(offset) - clearance)

    # The seat push left the setpoint 0.45 mm past the +x wall: 2.25 N against the plug,
    # above the wall force, before the probe has moved.
    start = MotionState.at_rest(tool_down_pose(clearance + 0.45, 0.1, PLATE_Z - 5.0))
    wiggle = Wiggle(CONFIG)
    drive(wiggle, start, lambda pose, t: PLATE_Z - 5.0 + 0.5 / STIFFNESS, lateral=walls)
    assert wiggle.status is PrimitiveStatus.SUCCEEDED, wiggle.reason
    side, diagonal = 2 * clearance, 2 * clearance * math.sqrt(2.0)
    fit = wiggle.metrics.wiggle_fit_play_mm
    assert fit == pytest.approx((side, side, diagonal, diagonal), abs=0.03)


def test_wiggle_wants_the_opposite_wall_within_its_travel_of_the_first() -> None:
    k = 5.0
    travel = CONFIG.insertion.wiggle.travel_mm
    deflected = CONFIG.insertion.wiggle.force_n / k

    def walls(low_x: float) -> Lateral:
        def force(pose: FloatArray, t: float) -> FloatArray:
            # Along x free from low_x to 0.05 mm, along y 0.2 mm either way: a long free set
            # the probe starts in the middle of, 0.05 mm short of its +x wall.
            x, y = pose[:2, 3]
            fx = -k * (max(0.0, x - 0.05) + min(0.0, x - low_x))
            fy = -k * (max(0.0, y - 0.2) + min(0.0, y + 0.2))
            return np.array([fx, fy])

        return force

    def press(pose: FloatArray, t: float) -> float:
        return PLATE_Z - 5.0 + 0.5 / STIFFNESS

    start = MotionState.at_rest(tool_down_pose(-0.3, 0.0, PLATE_Z - 5.0))
    # The -x wall lies within the travel of the +x wall (with the wrist's deflection there).
    within = 0.05 - (travel - deflected - 0.1)
    held = Wiggle(CONFIG)
    drive(held, start, press, lateral=walls(within))
    assert held.metrics.wiggle_free is None, held.reason
    assert held.metrics.wiggle_fit_play_mm[0] == pytest.approx(0.05 - within, abs=0.03)
    # Beyond it, the probe reads no wall, however near the middle it started.
    beyond = 0.05 - (travel - deflected + 0.1)
    free = Wiggle(CONFIG)
    drive(free, start, press, lateral=walls(beyond))
    assert free.metrics.wiggle_free == "-x"


def test_wiggle_finds_no_wall_for_a_peg_resting_on_the_plate() -> None:
    def friction(pose: FloatArray, t: float) -> FloatArray:
        return np.array([-0.15, 0.0])  # sliding friction against +x, below the threshold

    start = MotionState.at_rest(tool_down_pose(0.0, 0.0, PLATE_Z))
    wiggle = Wiggle(CONFIG)
    _, poses = drive(wiggle, start, flat, lateral=friction)
    assert wiggle.status is PrimitiveStatus.SUCCEEDED
    assert wiggle.metrics.wiggle_free == "+x"
    assert "no wall within 1.50 mm" in wiggle.reason
    travel = np.abs(poses[:, 0, 3]).max()
    assert CONFIG.insertion.wiggle.travel_mm <= travel <= CONFIG.insertion.wiggle.travel_mm + 0.02


def test_workspace_points_cover_each_primitive() -> None:
    assert np.allclose(GuardedDescend(CONFIG).workspace_points(AT_100), [[0.0, 0.0, 92.0]])
    corners = SpiralSearch(97.0, CONFIG).workspace_points(AT_100)
    radius = CONFIG.insertion.spiral.max_radius_mm
    assert corners[:, :2].min() == -radius and corners[:, :2].max() == radius
    assert corners[:, 2].min() == pytest.approx(97.0 - CONFIG.insertion.insertion_depth_mm)
    assert np.allclose(Retract(10.0, CONFIG).workspace_points(AT_100), [[0.0, 0.0, 110.0]])
    # A re-seat reaches from the lift's ceiling to the push's bottom, and sideways as far as
    # every re-centring (the jam force over the wrist, each) and the wiggle may take it.
    points = Reseat(97.0, 8.0, CONFIG).workspace_points(AT_100)
    seat = CONFIG.insertion.seat
    assert points[:, 2].max() == 100.0 and points[:, 2].min() == pytest.approx(97.0 - 8.5)
    reach = seat.reseat_attempts * 3.0 / 5.0 + seat.reseat_wiggle_mm
    assert points[:, :2].max() == pytest.approx(reach)


def test_pose_error_measures_position_and_angle() -> None:
    a = tool_down_pose(0.0, 0.0, 0.0, 0.0)
    b = tool_down_pose(3.0, 4.0, 0.0, 0.1)
    position, angle = pose_error(a, b)
    assert position == pytest.approx(5.0)
    assert angle == pytest.approx(0.1)
    assert np.linalg.norm(rotation_vector(a[:3, :3] @ b[:3, :3].T)) == pytest.approx(0.1)
