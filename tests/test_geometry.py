"""Pose maths: transforms, xyzabc round trips, tool-down poses, look-at, angles."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bt_insert import geometry as g

angles = st.floats(-math.pi, math.pi, allow_nan=False)


@given(angles, st.floats(-1.5, 1.5), angles)
@settings(max_examples=60, deadline=None)
def test_xyzabc_round_trip(a: float, b: float, c: float) -> None:
    pose = np.array([10.0, -20.0, 30.0, a, b, c])
    T = g.transform_from_xyzabc(pose)
    back = g.transform_from_xyzabc(g.xyzabc_from_transform(T))
    assert np.allclose(T, back, atol=1e-9)


def test_invert_and_compose() -> None:
    T = g.make_transform(g.rot_z(0.3) @ g.rot_x(1.0), [1.0, 2.0, 3.0])
    assert np.allclose(g.compose(T, g.invert(T)), np.eye(4))
    p = np.array([[1.0, 0.0, 0.0], [0.0, 5.0, 1.0]])
    assert np.allclose(g.transform_points(g.invert(T), g.transform_points(T, p)), p)


def test_tool_down_pose_points_down_and_keeps_yaw() -> None:
    T = g.tool_down_pose(1.0, 2.0, 3.0, 0.7)
    assert np.allclose(T[:3, 2], [0.0, 0.0, -1.0])
    assert g.tool_yaw(T) == pytest.approx(0.7)


def test_look_at_down_has_image_up_along_world_y() -> None:
    T = g.look_at((0.0, 0.0, 500.0), (0.0, 0.0, 0.0))
    assert np.allclose(T[:3, 2], [0.0, 0.0, -1.0])
    assert np.allclose(T[:3, 1], [0.0, -1.0, 0.0])  # image down = world -y
    assert np.allclose(T[:3, 0], [1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="coincide"):
        g.look_at((1.0, 1.0, 1.0), (1.0, 1.0, 1.0))


def test_check_transform_rejects_non_rigid() -> None:
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(ValueError, match="rotation"):
        g.check_transform(bad, "T_tool_camera")
    with pytest.raises(ValueError, match="4x4"):
        g.check_transform(np.eye(3))


def test_wrap_and_difference() -> None:
    assert g.wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert g.wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert g.angle_difference(0.1, 2 * math.pi - 0.1) == pytest.approx(0.2)


def test_se2_apply_matches_matrix() -> None:
    pts = np.array([[1.0, 0.0], [0.0, 2.0]])
    M = g.se2_matrix(1.0, 2.0, math.pi / 2)
    homo = np.c_[pts, np.ones(2)] @ M.T
    assert np.allclose(g.se2_apply(1.0, 2.0, math.pi / 2, pts), homo[:, :2])
