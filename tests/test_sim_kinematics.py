"""The simulated arm's kinematics: the RV-4FRL's geometry, inverse against forward
kinematics, and the first-order effect of joint and link errors on the tool."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bt_insert import geometry
from bt_insert.geometry import FloatArray, tool_down_pose
from bt_insert.sim import kinematics
from bt_insert.sim.kinematics import JointErrors, forward_kinematics, inverse_kinematics


def _poses(rng: np.random.Generator, n: int, tilt_rad: float) -> list[FloatArray]:
    """Tool poses in front of the arm, pointing down and tilted by up to about ``tilt_rad``."""
    poses = []
    for _ in range(n):
        x, y, z = rng.uniform([200.0, -200.0, 50.0], [500.0, 200.0, 400.0])
        tilt = geometry.rotation_from_vector([*rng.normal(0.0, tilt_rad, 2), 0.0])
        down = tool_down_pose(float(x), float(y), float(z), float(rng.uniform(-3.1, 3.1)))
        poses.append(geometry.make_transform(tilt @ down[:3, :3], down[:3, 3]))
    return poses


def test_the_arm_reaches_as_far_as_the_datasheet_says() -> None:
    # Stretched (J3 lines the forearm up with the upper arm), the wrist centre is 649 mm
    # from J2: the RV-4FRL's reach to the wrist centre.
    stretched = math.atan2(kinematics.ELBOW_OFFSET_MM, kinematics.FOREARM_MM)
    T = forward_kinematics((0.0, math.pi / 2, stretched, 0.0, 0.0, 0.0))
    wrist = T[:3, 3] - (kinematics.TCP_LENGTH_MM + kinematics.WRIST_TO_FLANGE_MM) * T[:3, 2]
    shoulder = np.array([0.0, 0.0, kinematics.SHOULDER_HEIGHT_MM])
    assert float(np.linalg.norm(wrist - shoulder)) == pytest.approx(649.0, abs=0.5)
    # Upright at zero angles: the tool straight above the base.
    upright = forward_kinematics((0.0,) * 6)
    assert upright[:3, 3] == pytest.approx([-50.0, 0.0, 350 + 310 + 335 + 85 + 150])


def test_inverse_kinematics_inverts_the_forward_kinematics() -> None:
    rng = np.random.default_rng(0)
    for T in _poses(rng, 300, 0.3):
        joints = inverse_kinematics(T)
        np.testing.assert_allclose(forward_kinematics(joints), T, atol=1e-9)
        # Elbow up, wrist not flipped.
        assert joints[2] > 0.0 and 0.0 < joints[4] < math.pi


def test_a_yaw_change_on_the_spot_turns_j6_alone() -> None:
    rng = np.random.default_rng(1)
    for T in _poses(rng, 50, 0.0):
        yaw = float(rng.uniform(-3.0, 3.0))
        turned = T @ geometry.make_transform(geometry.rot_z(yaw))
        before, after = inverse_kinematics(T), inverse_kinematics(turned)
        np.testing.assert_allclose(before[:5], after[:5], atol=1e-12)
        assert geometry.angle_difference(after[5], before[5]) == pytest.approx(yaw, abs=1e-9)


def test_out_of_reach_the_arm_stretches_toward_the_pose() -> None:
    near = inverse_kinematics(tool_down_pose(600.0, 0.0, 500.0, 0.0))
    far = inverse_kinematics(tool_down_pose(900.0, 0.0, 500.0, 0.0))
    stretched = math.atan2(kinematics.ELBOW_OFFSET_MM, kinematics.FOREARM_MM)
    assert near[2] == pytest.approx(stretched) and far[2] == pytest.approx(stretched)
    assert all(math.isfinite(j) for j in far)


def test_the_first_order_error_matches_the_arm_built_with_its_errors() -> None:
    rng = np.random.default_rng(2)
    # Larger than the realistic errors (0.02 deg, 0.6 mm), so the test is the harder.
    errors = JointErrors.of(
        rng.normal(0.0, 3e-4, (6, 3)), rng.normal(0.0, 0.3, (6, 3)), rng.normal(0.0, 0.05, 3)
    )
    largest = 0.0
    for T in _poses(rng, 100, 0.3):
        joints = inverse_kinematics(T)
        exact = forward_kinematics(joints, errors)
        dp, dr = kinematics.tool_error(joints, T[:3, :3], errors)
        moved = exact[:3, 3] - T[:3, 3]
        turned = geometry.rotation_vector(exact[:3, :3] @ T[:3, :3].T)
        largest = max(largest, float(np.linalg.norm(moved)))
        # What first order leaves out is of the order of the angles (1e-3) times the error.
        assert np.linalg.norm(np.subtract(dp, moved)) < 2e-3 * np.linalg.norm(moved)
        assert np.linalg.norm(np.subtract(dr, turned)) < 2e-3 * np.linalg.norm(turned)
    assert largest > 1.0


def test_the_tcp_error_turns_with_the_flange() -> None:
    errors = JointErrors.of(np.zeros((6, 3)), np.zeros((6, 3)), np.array([0.05, 0.0, 0.02]))
    T = tool_down_pose(400.0, 0.0, 100.0, 0.0)
    quarter = tool_down_pose(400.0, 0.0, 100.0, math.pi / 2)
    dp, dr = kinematics.tool_error(inverse_kinematics(T), T[:3, :3], errors)
    dq, _ = kinematics.tool_error(inverse_kinematics(quarter), quarter[:3, :3], errors)
    # Tool down: the flange's x is world x, its z world -z; a quarter turn puts x on y.
    assert dp == pytest.approx((0.05, 0.0, -0.02)) and dr == (0.0, 0.0, 0.0)
    assert dq == pytest.approx((0.0, 0.05, -0.02))
