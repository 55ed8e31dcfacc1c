"""The control loop on the simulated cell (lockstep, deterministic) and on wall time."""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Iterator

import numpy as np
import pytest

from bt_insert.cell import Cell, WallClock, Wrench
from bt_insert.config import Config, config_from_dict
from bt_insert.errors import InputError
from bt_insert.factory import build_cell
from bt_insert.geometry import FloatArray, make_transform, rot_x, rot_z, tool_down_pose
from bt_insert.motion import control_loop
from bt_insert.motion.control_loop import (
    ControlLoop,
    MotionBusyError,
    MotionHandle,
    RepeatedSamples,
    sample_violation,
)
from bt_insert.motion.primitives import (
    GuardedDescend,
    MoveTo,
    PrimitiveStatus,
    Retract,
    SeatPush,
    SpiralSearch,
    Stop,
    Wiggle,
    pose_error,
)
from bt_insert.motion.spiral import ArchimedeanSpiral
from bt_insert.sim.robot import SimRobot


def sim_config(peg: str = "dc-jack", **sections: dict[str, object]) -> Config:
    # An ideal cell: these tests aim the motion primitives at holes whose truth they know.
    data: dict[str, dict[str, object]] = {
        "sim": {"peg": peg, "record_trajectory": 20_000, "preset": "ideal"}
    }
    for name, values in sections.items():
        data.setdefault(name, {}).update(values)
    return config_from_dict(data)


@pytest.fixture
def config() -> Config:
    return sim_config()


@pytest.fixture
def cell(config: Config) -> Iterator[Cell]:
    cell = build_cell(config)
    yield cell
    cell.close()


@pytest.fixture
def loop(cell: Cell, config: Config) -> Iterator[ControlLoop]:
    loop = ControlLoop(cell, config)
    loop.start()
    yield loop
    loop.close()


def finish(loop: ControlLoop, handle: MotionHandle, max_cycles: int, chunk: int = 10) -> int:
    """Steps the loop until the primitive ends; returns the cycles it took."""
    cycles = 0
    while not handle.done:
        assert cycles < max_cycles, f"{handle.name} still running after {cycles} cycles"
        loop.step(chunk)
        cycles += chunk
    return cycles


def above(
    cell: Cell, name: str, height_mm: float, offset_mm: tuple[float, float] = (0.0, 0.0)
) -> FloatArray:
    """Tool-down pose over a hole at its yaw, ``height_mm`` above the plate top."""
    hole = cell.ground_truth.scene.hole(name)
    x, y = hole.xy + np.asarray(offset_mm)
    return tool_down_pose(float(x), float(y), hole.top_z + height_mm, hole.yaw)


def recorded_positions(cell: Cell) -> FloatArray:
    """Positions of the setpoints the simulated robot applied, one per cycle."""
    assert isinstance(cell.robot, SimRobot)
    return np.array([pose[:3, 3] for _, pose in cell.robot.trajectory])


def approach_and_touch(
    loop: ControlLoop, cell: Cell, config: Config, offset_mm: tuple[float, float]
) -> float:
    """Moves 3 mm above the peg's hole (offset laterally) and makes contact; the contact z."""
    name = config.sim.peg
    move = loop.run(
        MoveTo(above(cell, name, config.insertion.approach_height_mm, offset_mm), config)
    )
    finish(loop, move, 2000)
    assert move.status is PrimitiveStatus.SUCCEEDED, move.reason
    descend = loop.run(GuardedDescend(config))
    finish(loop, descend, 2000)
    assert descend.status is PrimitiveStatus.SUCCEEDED, descend.reason
    contact = descend.metrics.contact_height_mm
    assert contact is not None
    return contact


def test_move_to_ends_within_tolerance_of_a_tilted_target(
    loop: ControlLoop, cell: Cell, config: Config
) -> None:
    start = cell.robot.read_pose()
    target = make_transform(
        rot_z(0.6) @ rot_x(math.pi - math.radians(30.0)), start[:3, 3] + [40.0, -25.0, -60.0]
    )
    handle = loop.run(MoveTo(target, config))
    finish(loop, handle, 1000, chunk=1)
    assert handle.status is PrimitiveStatus.SUCCEEDED, handle.reason
    position_error, angle_error = pose_error(cell.robot.read_pose(), target)
    assert position_error <= 0.05
    assert math.degrees(angle_error) <= 0.1
    assert handle.metrics.cycles > 0 and handle.metrics.elapsed_s > 0.0


def test_guarded_descend_holds_one_newton_never_above_two(
    loop: ControlLoop, cell: Cell, config: Config
) -> None:
    # A free patch of the plate, between the USB-C and RJ45 openings.
    free = (above(cell, "usb-c", 3.0) + above(cell, "rj45", 3.0)) / 2.0
    finish(loop, loop.run(MoveTo(free, config)), 2000)
    handle = loop.run(GuardedDescend(config))
    forces = []
    while not handle.done:
        loop.step(1)
        forces.append(-float(cell.ground_truth.wrench[2]))
        assert len(forces) < 3000
    assert handle.status is PrimitiveStatus.SUCCEEDED, handle.reason
    assert abs(forces[-1] - 1.0) <= 0.3
    assert max(forces) <= 2.0
    contact = handle.metrics.contact_height_mm
    assert contact == pytest.approx(cell.ground_truth.scene.plate.top_z, abs=0.1)
    # The loop keeps pressing gently after the primitive: the hold streams the last pose.
    loop.step(50)
    assert abs(-float(cell.ground_truth.wrench[2]) - 1.0) <= 0.3


def on_the_spiral(turns: float) -> tuple[float, float]:
    """The approach offset that puts the hole right on the spiral's path after ``turns``."""
    point = ArchimedeanSpiral.from_config(Config().insertion.spiral).point(turns * 2 * math.pi)
    return -float(point[0]), -float(point[1])


# The DC plug and the USB-A plug have 0.2-0.4 mm of play: the 0.29 mm pitch of the spiral
# finds them from anywhere. The USB-C plug has 0.05 mm: the spiral finds it where its
# path crosses the opening, not from any offset.
@pytest.mark.episode
@pytest.mark.parametrize(
    ("peg", "offset"),
    [
        ("dc-jack", (4.5 / math.sqrt(2.0), -4.5 / math.sqrt(2.0))),
        ("usb-a", (3.0, 0.0)),
        ("usb-c", on_the_spiral(2.8)),
    ],
    ids=["dc-jack-4.5mm", "usb-a-3mm", "usb-c-1.4mm"],
)
def test_spiral_finds_the_hole_from_a_lateral_offset_and_the_push_seats_it(
    peg: str, offset: tuple[float, float]
) -> None:
    config = sim_config(peg)
    cell = build_cell(config)
    loop = ControlLoop(cell, config)
    truth = cell.ground_truth
    hole = truth.scene.hole(peg)
    try:
        loop.start()
        contact = approach_and_touch(loop, cell, config, offset)
        handle = loop.run(SpiralSearch(contact, config))
        finish(loop, handle, 14_000, chunk=35)
        assert handle.status is PrimitiveStatus.SUCCEEDED, handle.reason
        radius = handle.metrics.spiral_radius_mm
        assert radius == pytest.approx(math.hypot(*offset), abs=0.6)
        # Entered, not seated: the plug's last millimetres take the seating push.
        assert truth.state.hole_index == hole.index and truth.inserted_hole is None
        seat = loop.run(SeatPush(contact, truth.peg.seated_depth_mm, config))
        finish(loop, seat, 5_000)
        assert seat.status is PrimitiveStatus.SUCCEEDED, seat.reason
        assert truth.inserted_hole is hole
        # What it took is the receptacle's seating force plus some wall friction.
        needed = seat.metrics.seating_force_n
        assert hole.spec.seating_force_n <= needed <= hole.spec.seating_force_n + 2.5
        assert seat.metrics.peak_force_n < config.safety.max_force_n
        wiggle = loop.run(Wiggle(config))
        finish(loop, wiggle, 5_000)
        assert wiggle.status is PrimitiveStatus.SUCCEEDED, wiggle.reason
        assert wiggle.metrics.wiggle_free is None
        assert max(wiggle.metrics.wiggle_play_mm) < config.insertion.wiggle.travel_mm
        retract = loop.run(Retract(config.insertion.retract_height_mm, config))
        finish(loop, retract, 3000)
        assert retract.status is PrimitiveStatus.SUCCEEDED, retract.reason
        assert truth.inserted_hole is None and truth.state.hole_index is None
    finally:
        loop.close()
        cell.close()


def test_a_well_aimed_peg_drops_in_during_the_descent(
    loop: ControlLoop, cell: Cell, config: Config
) -> None:
    hole = cell.ground_truth.scene.hole(config.sim.peg)
    finish(loop, loop.run(MoveTo(above(cell, hole.name, 3.0), config)), 2000)
    descend = loop.run(GuardedDescend(config, expected_surface_z_mm=hole.top_z))
    finish(loop, descend, 2000)
    assert descend.status is PrimitiveStatus.SUCCEEDED, descend.reason
    assert "entered the hole" in descend.reason
    assert descend.metrics.contact_height_mm == hole.top_z
    spiral = loop.run(SpiralSearch(hole.top_z, config))
    finish(loop, spiral, 10, chunk=1)
    assert spiral.status is PrimitiveStatus.SUCCEEDED, spiral.reason
    assert spiral.metrics.spiral_turns == 0.0
    assert cell.ground_truth.state.hole_index == hole.index


@pytest.mark.parametrize("peg", ["hdmi", "usb-a", "rj45"])
def test_a_3_deg_yaw_error_on_a_keyed_connector_does_not_insert_by_descent(peg: str) -> None:
    # Pressing 1 N, a lead-in can turn the plug by a fraction of a degree against the
    # wrist: at half a degree the plug drops in, at 3 degrees it stops on the rim (or, the
    # USB-A plug, on the receptacle's tongue), far from seated.
    depths = {}
    for yaw_error_deg in (0.5, 3.0):
        config = sim_config(peg, insertion={"contact_search_depth_mm": 20.0})
        cell = build_cell(config)
        loop = ControlLoop(cell, config)
        try:
            loop.start()
            hole = cell.ground_truth.scene.hole(peg)
            x, y = hole.xy
            yaw = hole.yaw + math.radians(yaw_error_deg)
            pose = tool_down_pose(float(x), float(y), hole.top_z + 3.0, yaw)
            finish(loop, loop.run(MoveTo(pose, config)), 2000)
            descend = loop.run(GuardedDescend(config, expected_surface_z_mm=hole.top_z))
            finish(loop, descend, 3000)
            assert descend.status is PrimitiveStatus.SUCCEEDED, descend.reason
            # Then down again until it presses 1 N on whatever stops it.
            descend = loop.run(GuardedDescend(config))
            finish(loop, descend, 8000)
            assert descend.status is PrimitiveStatus.SUCCEEDED, descend.reason
            state = cell.ground_truth.state
            assert not state.seated
            depths[yaw_error_deg] = state.depth_mm
        finally:
            loop.close()
            cell.close()
    seated_depth = cell.ground_truth.peg.seated_depth_mm
    assert depths[0.5] >= seated_depth - hole.spec.seating_travel_mm - 0.05
    assert depths[3.0] <= 1.0 + 1e-6


def test_a_motion_that_ends_while_moving_hands_over_to_the_brake_without_a_stall(
    loop: ControlLoop, cell: Cell, config: Config
) -> None:
    # Regression (fault campaign): the descent ended while moving at the approach speed,
    # its last setpoint repeated the one before, and the arm stood still for one cycle
    # before the brake set it moving again: a jerk of 30 times the limit.
    hole = cell.ground_truth.scene.hole(config.sim.peg)
    finish(loop, loop.run(MoveTo(above(cell, hole.name, 3.0), config)), 2000)
    descend = loop.run(GuardedDescend(config, expected_surface_z_mm=hole.top_z))
    finish(loop, descend, 2000)
    assert "entered the hole" in descend.reason
    loop.step(200)
    assert isinstance(cell.robot, SimRobot)
    z = np.array([pose[2, 3] for _, pose in cell.robot.trajectory])
    dt = cell.robot.cycle_time
    jerk = np.abs(np.diff(z, n=3)) / dt**3
    assert jerk.max() <= config.motion.max_jerk_mm_s3 * 1.001


# What fails here is the extent of the spiral, not its speed: a 5 mm, 10-turn spiral walked
# at 10 mm/s instead of 4 keeps the whole 157 mm to ~4500 cycles.
SHORT_FAST_SPIRAL = {"tangential_speed_mm_s": 10.0, "max_radius_mm": 5.0, "turns": 10.0}


@pytest.mark.parametrize(
    "config", [sim_config(insertion={"spiral": SHORT_FAST_SPIRAL})], ids=["10mm_s"]
)
def test_spiral_fails_cleanly_beyond_its_radius(
    loop: ControlLoop, cell: Cell, config: Config
) -> None:
    contact = approach_and_touch(loop, cell, config, (0.0, 5.6))
    handle = loop.run(SpiralSearch(contact, config))
    finish(loop, handle, 5_000, chunk=35)
    assert handle.status is PrimitiveStatus.FAILED
    assert not handle.safety
    assert "spiral exhausted" in handle.reason
    assert handle.metrics.spiral_radius_mm == pytest.approx(5.0)
    assert handle.metrics.spiral_turns == pytest.approx(10.0)
    assert cell.ground_truth.inserted_hole is None
    loop.step(20)
    assert not loop.moving


def test_cancel_mid_move_brakes_inside_the_limits(
    loop: ControlLoop, cell: Cell, config: Config
) -> None:
    start = cell.robot.read_pose()
    handle = loop.run(MoveTo(start @ make_transform(translation=[150.0, 80.0, 100.0]), config))
    loop.step(60)
    assert handle.status is PrimitiveStatus.RUNNING
    speed_at_cancel = float(np.linalg.norm(loop.commanded.velocity[:3]))
    assert speed_at_cancel > 100.0
    loop.cancel()
    assert handle.status is PrimitiveStatus.CANCELLED
    cycles = 0
    while loop.moving:
        loop.step(1)
        cycles += 1
        assert cycles < 500
    loop.step(10)
    setpoints = recorded_positions(cell)
    dt = cell.robot.cycle_time
    velocity = np.diff(setpoints, axis=0) / dt
    acceleration = np.diff(velocity, axis=0) / dt
    jerk = np.diff(acceleration, axis=0) / dt
    motion = config.motion
    assert np.linalg.norm(velocity, axis=1).max() <= motion.max_velocity_mm_s * 1.001
    assert np.linalg.norm(acceleration, axis=1).max() <= motion.max_acceleration_mm_s2 * 1.001
    assert np.linalg.norm(jerk, axis=1).max() <= motion.max_jerk_mm_s3 * 1.001
    # It stopped short of the target and holds there.
    assert np.all(setpoints[-10:] == setpoints[-1])
    assert np.linalg.norm(setpoints[-1] - setpoints[0]) < np.linalg.norm([150.0, 80.0, 100.0])


def test_a_primitive_run_during_the_brake_takes_over_smoothly(
    loop: ControlLoop, cell: Cell, config: Config
) -> None:
    # The tree's pattern on preemption: cancel, then start the retract at once.
    start = cell.robot.read_pose()
    loop.run(MoveTo(start @ make_transform(translation=[100.0, 0.0, 50.0]), config))
    loop.step(40)
    loop.cancel()
    loop.step(3)
    assert loop.moving
    retract = loop.run(Retract(30.0, config))
    finish(loop, retract, 1000, chunk=1)
    assert retract.status is PrimitiveStatus.SUCCEEDED, retract.reason
    setpoints = recorded_positions(cell)
    dt = cell.robot.cycle_time
    acceleration = np.diff(setpoints, n=2, axis=0) / dt**2
    jerk = np.diff(setpoints, n=3, axis=0) / dt**3
    assert (
        np.linalg.norm(acceleration, axis=1).max() <= config.motion.max_acceleration_mm_s2 * 1.001
    )
    assert np.linalg.norm(jerk, axis=1).max() <= config.motion.max_jerk_mm_s3 * 1.001


def test_force_spike_aborts_within_one_cycle(loop: ControlLoop, cell: Cell, config: Config) -> None:
    handle = loop.run(
        MoveTo(cell.robot.read_pose() @ make_transform(translation=[0.0, 0.0, 50.0]), config)
    )
    loop.step(20)
    cell.ground_truth.inject_force(25.0, 0.5)
    # The spike reaches the driver while the world advances after this cycle ...
    loop.step(1)
    latest = cell.ft_sensor.latest()
    assert latest is not None and latest.pressing_force > 20.0
    assert handle.status is PrimitiveStatus.RUNNING
    # ... and the next cycle, the first to read it, aborts.
    loop.step(1)
    assert handle.status is PrimitiveStatus.FAILED
    assert handle.safety
    match = re.search(r"force (\d+\.\d+) N above safety\.max_force_n 15\.00 N", handle.reason)
    assert match is not None and float(match.group(1)) == pytest.approx(25.0, abs=0.1)
    fault = loop.safety_fault
    assert fault is not None and fault.primitive == "MoveTo"
    while loop.moving:
        loop.step(1)
    # A retract is still allowed under the load, so a jammed peg can be backed out.
    retract = loop.run(Retract(10.0, config))
    finish(loop, retract, 1000)
    assert retract.status is PrimitiveStatus.SUCCEEDED, retract.reason


# At 1 kHz about three samples arrive per 3.5 ms cycle, all decoded at its end; the spike
# strikes the first sample decoded after its onset, so the cycle's newest one is clean.
SPIKE_CONFIG = sim_config(
    sim={"ft_rate_hz": 1000, "faults": {"wrench_spike": {"rate": 1.0, "count": 1, "onset_s": 0.1}}}
)


@pytest.mark.parametrize("config", [SPIKE_CONFIG])
def test_a_spike_between_two_cycles_aborts_though_the_newest_sample_is_safe(
    loop: ControlLoop, cell: Cell, config: Config
) -> None:
    handle = loop.run(
        MoveTo(cell.robot.read_pose() @ make_transform(translation=[0.0, 0.0, 50.0]), config)
    )
    spiked: list[Wrench] = []
    while not spiked:
        loop.step(1)
        spiked = [w for w in cell.ft_sensor.samples_since(0) if w.pressing_force > 100.0]
    assert handle.status is PrimitiveStatus.RUNNING
    latest = cell.ft_sensor.latest()
    assert latest is not None and latest.pressing_force < 5.0
    assert len(spiked) == 1 and spiked[0].sequence < latest.sequence
    loop.step(1)
    assert handle.status is PrimitiveStatus.FAILED and handle.safety
    assert f"sample {spiked[0].sequence} at t=" in handle.reason
    assert "above safety.max_force_n" in handle.reason
    while loop.moving:
        loop.step(1)


def test_an_unsafe_sample_between_motions_is_a_safety_fault(
    loop: ControlLoop, cell: Cell, config: Config
) -> None:
    loop.step(5)
    assert loop.safety_fault is None
    cell.ground_truth.inject_force(25.0, 0.01)
    loop.step(4)
    fault = loop.safety_fault
    assert fault is not None and fault.primitive == "Hold"
    assert "above safety.max_force_n" in fault.reason
    cell.ground_truth.inject_force(40.0, 0.01)
    loop.step(4)
    assert loop.safety_fault == fault, "the first fault between motions is the one kept"


@pytest.mark.parametrize("config", [sim_config(cell={"ft": {"history": 4}})])
def test_samples_the_sensor_no_longer_holds_abort_the_primitive(
    loop: ControlLoop, cell: Cell, config: Config
) -> None:
    handle = loop.run(GuardedDescend(config))
    loop.step(10)
    assert handle.status is PrimitiveStatus.RUNNING
    # The world goes on while the loop stalls for longer than the driver's history lasts.
    assert cell.advance is not None
    cell.advance(10 * config.cell.cycle_time_s)
    loop.step(1)
    assert handle.status is PrimitiveStatus.FAILED and handle.safety
    assert re.search(r"\d+ force-torque samples went unchecked \(after sample \d+", handle.reason)
    while loop.moving:
        loop.step(1)


def test_repeated_samples_count_bit_identical_numbered_samples() -> None:
    check = RepeatedSamples(3)
    same = [Wrench(np.array([0.0, 0.0, -1.0]), np.zeros(3), 0.001 * k, (), k) for k in (1, 2)]
    assert [check.add(w) for w in same] == [None, None]
    moved = Wrench(np.array([0.0, 0.02, -1.0]), np.zeros(3), 0.003, (), 3)
    assert check.add(moved) is None, "one axis moving by one count breaks the run"
    repeats = [dataclasses.replace(moved, sequence=k, timestamp=0.001 * k) for k in (4, 5)]
    assert check.add(repeats[0]) is None
    reason = check.add(repeats[1])
    assert reason is not None and "frozen: 3 bit-identical samples" in reason
    # Unnumbered samples cannot be told from a second read of the same one; NaN never
    # repeats; a limit of 0 disables the check.
    assert RepeatedSamples(2).add(dataclasses.replace(moved, sequence=0)) is None
    nan = Wrench(np.full(3, math.nan), np.zeros(3), 0.0, (), 1)
    check = RepeatedSamples(2)
    assert check.add(nan) is None and check.add(dataclasses.replace(nan, sequence=2)) is None
    off = RepeatedSamples(0)
    assert all(off.add(dataclasses.replace(moved, sequence=k)) is None for k in range(1, 9))


FROZEN_CONFIG = sim_config(
    sim={"faults": {"ft_frozen": {"rate": 1.0, "count": 1, "onset_s": 0.1, "duration_s": 5.0}}}
)


@pytest.mark.parametrize("config", [FROZEN_CONFIG])
def test_a_frozen_sensor_stream_aborts_the_primitive(
    loop: ControlLoop, cell: Cell, config: Config
) -> None:
    # The frames keep arriving on time, so the data is not stale: only its values stopped.
    handle = loop.run(GuardedDescend(config))
    cycles = finish(loop, handle, 2000, chunk=1)
    assert handle.status is PrimitiveStatus.FAILED and handle.safety
    assert "frozen: 50 bit-identical samples in a row" in handle.reason
    assert not cell.ft_sensor.is_stale()
    frozen_s = config.safety.frozen_samples / config.sim.ft_rate_hz
    assert cycles * config.cell.cycle_time_s <= 0.1 + frozen_s + 0.02
    while loop.moving:
        loop.step(1)


def test_stale_force_data_aborts_the_primitive(
    loop: ControlLoop, cell: Cell, config: Config
) -> None:
    handle = loop.run(GuardedDescend(config))
    loop.step(10)
    cell.ft_sensor.stop_streaming()  # type: ignore[attr-defined]
    cycles = finish(loop, handle, 50, chunk=1)
    assert handle.status is PrimitiveStatus.FAILED
    assert handle.safety
    assert "stale" in handle.reason and "5 sensor periods" in handle.reason
    # Stale once five sensor periods pass without data: the first cycle after that aborts.
    stale_s = config.safety.stale_periods / config.sim.ft_rate_hz
    assert cycles <= math.ceil(stale_s / config.cell.cycle_time_s) + 1
    while loop.moving:
        loop.step(1)


def test_targets_outside_the_workspace_are_refused(
    loop: ControlLoop, cell: Cell, config: Config
) -> None:
    high = tool_down_pose(400.0, 0.0, 900.0)
    with pytest.raises(InputError, match=r"z=900.00 mm is above motion.workspace.max_mm z=800.00"):
        loop.run(MoveTo(high, config))
    wide = tool_down_pose(-700.0, 0.0, 100.0)
    with pytest.raises(
        InputError, match=r"x=-700.00 mm is below motion.workspace.min_mm x=-600.00"
    ):
        loop.run(MoveTo(wide, config))
    assert not loop.moving


def test_a_primitive_that_runs_past_its_bound_is_a_safety_fault() -> None:
    # Accepted settings that make a descent crawl: it must end at the bound, not hang.
    config = sim_config(insertion={"approach_speed_mm_s": 0.01}, motion={"max_primitive_s": 15.0})
    cell = build_cell(config)
    loop = ControlLoop(cell, config)
    try:
        loop.start()
        move = loop.run(MoveTo(above(cell, config.sim.peg, 3.0), config))
        finish(loop, move, 2000)
        descend = loop.run(GuardedDescend(config))
        finish(loop, descend, 10_000, chunk=100)
        assert descend.status is PrimitiveStatus.FAILED and descend.safety
        assert re.match(
            r"GuardedDescend ran 15\.0 s, longer than motion\.max_primitive_s 15 s", descend.reason
        ), descend.reason
        assert 15.0 < descend.metrics.elapsed_s < 15.0 + 2 * loop.cycle_time
        fault = loop.safety_fault
        assert fault is not None and fault.primitive == "GuardedDescend"
        loop.step(200)
        assert not loop.moving
    finally:
        loop.close()
        cell.close()


def test_one_primitive_at_a_time(loop: ControlLoop, cell: Cell, config: Config) -> None:
    first = loop.run(Retract(20.0, config))
    with pytest.raises(MotionBusyError, match="Retract is still running"):
        loop.run(Stop(config))
    finish(loop, first, 1000)
    second = loop.run(Stop(config))
    finish(loop, second, 10, chunk=1)
    assert second.status is PrimitiveStatus.SUCCEEDED


class FollowingRobot:
    """An in-memory robot for the wall-time loop: the measured pose is the last setpoint."""

    def __init__(self, cycle_time: float) -> None:
        self._cycle_time = cycle_time
        self.pose = tool_down_pose(0.0, 0.0, 100.0)
        self.commands = 0
        self.stopped = False

    @property
    def cycle_time(self) -> float:
        return self._cycle_time

    def read_pose(self) -> FloatArray:
        return self.pose.copy()

    def command(self, T_world_tool: FloatArray) -> None:
        self.pose = np.array(T_world_tool)
        self.commands += 1

    def stop(self) -> None:
        self.stopped = True


class QuietSensor:
    """A force-torque sensor in free space whose samples are always fresh."""

    def __init__(self) -> None:
        self._clock = WallClock()

    def samples_since(self, sequence: int) -> list[Wrench]:
        return [self.latest()]

    def latest(self) -> Wrench:
        return Wrench(np.zeros(3), np.zeros(3), self._clock.now())

    def bias(self) -> None:
        pass

    def clear_bias(self) -> None:
        pass

    def is_stale(self, now: float | None = None) -> bool:
        return False

    def close(self) -> None:
        pass


def wall_time_cell(robot: FollowingRobot) -> Cell:
    """A wall-clock cell of in-memory devices; the control loop never uses the camera."""
    return Cell(
        robot=robot,
        camera=None,  # type: ignore[arg-type]
        ft_sensor=QuietSensor(),
        clock=WallClock(),
        T_tool_camera=np.eye(4),
    )


def test_step_needs_a_lockstep_cell() -> None:
    cell = wall_time_cell(FollowingRobot(0.001))
    loop = ControlLoop(cell, Config())
    with pytest.raises(RuntimeError, match="lockstep"):
        loop.step(1)


def test_wall_time_loop_runs_primitives_in_its_thread() -> None:
    robot = FollowingRobot(0.001)
    cell = wall_time_cell(robot)
    config = Config()
    loop = ControlLoop(cell, config)
    loop.start()
    try:
        target = tool_down_pose(2.0, 0.0, 100.0, 0.1)
        handle = loop.run(MoveTo(target, config))
        assert handle.wait(10.0)
        assert handle.status is PrimitiveStatus.SUCCEEDED, handle.reason
        assert pose_error(robot.read_pose(), target)[0] <= 0.05
        assert loop.cycles >= handle.metrics.cycles > 0
        assert len(loop.wakeup_lateness_s()) > 0
        assert loop.missed_deadlines >= 0
    finally:
        loop.close()
    assert robot.stopped
    assert robot.commands == loop.cycles


def test_samples_found_safe_on_floats_are_those_the_rules_find_safe(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    config = Config()
    limits = (config.safety.max_force_n, config.safety.max_torque_nm)
    rng = np.random.default_rng(5)
    samples = []
    for limit, axis in ((limits[0], 0), (limits[1], 1)):
        for backing_off in (False, True):
            scale = config.safety.backoff_factor if backing_off else 1.0
            # Magnitudes a few ulps either side of the limit, in random directions.
            for ulps in (-3, -1, 0, 1, 3, -(10**7), 10**7):
                direction = rng.normal(size=3)
                size = scale * limit * (1.0 + ulps * np.finfo(float).eps)
                values = [np.zeros(3), np.zeros(3)]
                values[axis] = size * direction / np.linalg.norm(direction)
                samples.append((Wrench(values[0], values[1], 0.0, (), 1), backing_off))
    odd = [np.array([math.nan, 0.0, 0.0]), np.array([math.inf, 0.0, 0.0]), np.full(3, 1e200)]
    samples += [(Wrench(f, np.zeros(3), 0.0, (), 1), False) for f in odd]
    samples += [(Wrench(np.zeros(3), f, 0.0, (), 1), False) for f in odd]
    samples.append((Wrench(np.zeros(3), np.zeros(3), 0.0, ("Fz",), 1), False))
    samples.append((Wrench(np.zeros(3, dtype=np.float32), np.zeros(3), 0.0, (), 1), False))
    with np.errstate(over="ignore"):  # 1e200 squared
        found = [sample_violation(w, config, backing_off) for w, backing_off in samples]
        assert sum(reason is None for reason in found) >= 8
        monkeypatch.setattr(control_loop, "_clearly_safe", lambda *_: False)
        assert found == [sample_violation(w, config, backing_off) for w, backing_off in samples]
