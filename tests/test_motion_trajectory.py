"""The ruckig wrapper: limit shares, rotation coordinates, position and velocity updates."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bt_insert.config import MotionConfig
from bt_insert.geometry import (
    make_transform,
    rot_x,
    rot_y,
    rot_z,
    rotation_from_vector,
    rotation_vector,
    tool_down_pose,
)
from bt_insert.motion.trajectory import CartesianGenerator, MotionState, direction_scales

DT = 0.0035
MOTION = MotionConfig()

vectors = st.lists(st.floats(-10.0, 10.0), min_size=3, max_size=3)


@settings(max_examples=100, deadline=None)
@given(rotvec=vectors)
def test_rotation_vector_round_trips(rotvec: list[float]) -> None:
    r = np.array(rotvec)
    angle = np.linalg.norm(r)
    # Reduce to the principal angle in [0, pi] the inverse returns.
    if angle > 1e-9:
        wrapped = math.remainder(angle, 2 * math.pi)
        r = r / angle * wrapped
        if wrapped < 0:
            r = -r
    R = rotation_from_vector(r)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.allclose(rotation_from_vector(rotation_vector(R)), R, atol=1e-9)


def test_rotation_vector_near_pi_keeps_the_axis() -> None:
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    for angle in (math.pi, math.pi - 1e-6):
        r = rotation_vector(rotation_from_vector(axis * angle))
        assert np.linalg.norm(r) == pytest.approx(angle, abs=1e-6)
        assert abs(np.dot(r / np.linalg.norm(r), axis)) == pytest.approx(1.0, abs=1e-6)


@settings(max_examples=200, deadline=None)
@given(direction=vectors, velocity=vectors)
def test_direction_scales_bound_the_norm(direction: list[float], velocity: list[float]) -> None:
    shares = direction_scales(direction)
    assert np.linalg.norm(shares) == pytest.approx(1.0)
    assert np.all(shares > 0.0)
    # Any vector within every per-axis share of a limit is within the limit.
    v = np.clip(np.array(velocity), -shares, shares)
    assert np.linalg.norm(v) <= 1.0 + 1e-12


def test_direction_scales_give_the_full_limit_along_an_axis() -> None:
    shares = direction_scales([0.0, 0.0, -3.0])
    assert shares[2] == pytest.approx(1.0, abs=1e-3)
    assert np.allclose(direction_scales([0.0, 0.0, 0.0]), 1 / math.sqrt(3))


def test_coordinates_are_position_and_rotation_from_the_reference() -> None:
    generator = CartesianGenerator(DT, MOTION)
    start = tool_down_pose(10.0, 20.0, 30.0, 0.4)
    generator.reset(MotionState.at_rest(start))
    assert np.allclose(generator.coordinates(start), [10, 20, 30, 0, 0, 0])
    turned = tool_down_pose(10.0, 20.0, 30.0, 0.9)
    assert np.allclose(generator.coordinates(turned)[3:], [0.0, 0.0, 0.5])
    assert np.allclose(generator.state().pose, start)


def test_position_update_reaches_a_tilted_pose_inside_the_limits() -> None:
    generator = CartesianGenerator(DT, MOTION)
    start = tool_down_pose(0.0, 0.0, 200.0, 0.0)
    target = make_transform(rot_z(0.7) @ rot_y(0.5) @ rot_x(math.pi), [80.0, -40.0, 260.0])
    generator.reset(MotionState.at_rest(start))
    goal = generator.coordinates(target)
    displacement = goal - generator.position
    generator.set_scales(direction_scales(displacement[:3]), direction_scales(displacement[3:]))
    poses = []
    for _ in range(2000):
        finished = generator.update(goal)
        state = generator.state()
        poses.append(state.pose)
        assert np.linalg.norm(state.velocity[:3]) <= MOTION.max_velocity_mm_s * (1 + 1e-9)
        assert np.linalg.norm(state.velocity[3:]) <= MOTION.max_angular_velocity_rad_s * (1 + 1e-9)
        assert np.linalg.norm(state.acceleration[:3]) <= MOTION.max_acceleration_mm_s2 * (1 + 1e-9)
        if finished:
            break
    assert finished
    assert np.allclose(poses[-1], target, atol=1e-9)
    assert generator.state().is_at_rest()
    # The rotation is about one fixed axis: every intermediate orientation lies on it.
    axis = rotation_vector(target[:3, :3] @ start[:3, :3].T)
    for pose in poses[:: len(poses) // 10]:
        r = rotation_vector(pose[:3, :3] @ start[:3, :3].T)
        assert np.linalg.norm(np.cross(r, axis)) < 1e-9


def test_velocity_update_brakes_to_rest_within_the_limits() -> None:
    generator = CartesianGenerator(DT, MOTION)
    moving = MotionState(
        tool_down_pose(0.0, 0.0, 100.0, 0.0),
        np.array([100.0, -50.0, 20.0, 0.0, 0.0, 0.5]),
        np.array([200.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
    )
    generator.reset(moving)
    generator.set_scales(
        direction_scales(moving.velocity[:3]), direction_scales(moving.velocity[3:])
    )
    positions = [moving.position.copy()]
    for _ in range(1000):
        finished = generator.update(np.zeros(6), np.zeros(6), velocity_axes=range(6))
        positions.append(generator.state().position)
        if finished:
            break
    assert finished
    assert generator.state().is_at_rest()
    velocity = np.diff(np.array(positions), axis=0) / DT
    acceleration = np.diff(velocity, axis=0) / DT
    assert np.linalg.norm(velocity, axis=1).max() <= MOTION.max_velocity_mm_s
    assert np.linalg.norm(acceleration, axis=1).max() <= MOTION.max_acceleration_mm_s2 * 1.001
