"""Kinematics of the simulated arm, a Mitsubishi MELFA RV-4FRL, and how its joint and link
errors move the tool.

An arm's absolute positioning error comes from its joints and links: zero offsets of the
joint encoders, link lengths and axis directions off their nominal values, the tool centre
point off its calibrated place (:class:`~bt_insert.sim.errors.PositioningError` sizes
them). This module gives the arm's geometry, the joint angles of a tool pose
(:func:`inverse_kinematics`), the tool pose of joint angles with or without those errors
(:func:`forward_kinematics`), and the error's first-order effect on the tool
(:func:`tool_error`), which the simulator evaluates as the arm moves.

Dimensions (mm) are the manufacturer's robot description (MitsubishiElectric
``melfa_ros2_driver``, ``melfa_description/urdf/rv4frl/rv4frl.urdf``); they agree with
the RV-4FRL datasheet's 649 mm reach to the wrist centre (310 + sqrt(335^2 + 50^2)).
At zero angles the arm stands upright. J1 turns about the base's vertical axis; J2, J3
and J5 about the y axis of their link (positive leans forward); J4 and J6 about their
link's own z axis (along the forearm, along the flange). Link vectors, each in the frame
of its link (the one the joint before it turns; :data:`LINKS`):

* J1 to J2: :data:`SHOULDER_HEIGHT_MM` up;
* J2 to J3: the upper arm, :data:`UPPER_ARM_MM`;
* J3 to J4: :data:`ELBOW_OFFSET_MM` back (J4's axis runs beside J3);
* J4 to J5 (the wrist centre): the forearm, :data:`FOREARM_MM`;
* J5 to J6 (the flange): :data:`WRIST_TO_FLANGE_MM`;
* the flange to the tool centre point: :data:`TCP_LENGTH_MM` along the flange axis, the
  tool frame turned as the flange.

The simulated cell's world frame is the arm's base frame: the plate lies 300-450 mm in
front of it. The inverse kinematics takes the configuration the MELFA driver streams
(right-handed, above, non-flip: elbow up, wrist not flipped). Out of reach the arm is taken
stretched toward the pose, so its error stays defined and continuous; on the J1 axis, or
with the tool axis along the forearm (the wrist singularity), a joint angle is arbitrary:
poses this cell never asks for.

The inverse kinematics and the error work on Python floats: the simulator asks for them as
the arm moves, and a few hundred float operations cost less than numpy calls on 3x3
matrices would.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from bt_insert import geometry
from bt_insert.geometry import FloatArray

SHOULDER_HEIGHT_MM = 350.0
"""J2 above J1's base point."""
UPPER_ARM_MM = 310.0
"""J2 to J3."""
ELBOW_OFFSET_MM = 50.0
"""J4's axis behind J3, across the forearm."""
FOREARM_MM = 335.0
"""J3's level to the wrist centre (J5), along J4."""
WRIST_TO_FLANGE_MM = 85.0
"""Wrist centre to the flange, along J6."""
TCP_LENGTH_MM = 150.0
"""Flange to the tool centre point: a 30 mm force-torque sensor and a 120 mm parallel
gripper to its finger tips (the tool this cell models)."""

Vector = tuple[float, float, float]
Joints = tuple[float, float, float, float, float, float]
"""J1 to J6 in radians."""

LINKS: tuple[Vector, ...] = (
    (0.0, 0.0, SHOULDER_HEIGHT_MM),
    (0.0, 0.0, UPPER_ARM_MM),
    (-ELBOW_OFFSET_MM, 0.0, 0.0),
    (0.0, 0.0, FOREARM_MM),
    (0.0, 0.0, WRIST_TO_FLANGE_MM),
    (0.0, 0.0, TCP_LENGTH_MM),
)
"""From each joint to the next (the last: J6 to the tool centre point), in the frame of
the link the joint turns."""
AXES = "zyyzyz"
"""Each joint's axis in the frame of the link that carries it."""

_FOREARM = math.hypot(FOREARM_MM, ELBOW_OFFSET_MM)
"""J3 to the wrist centre."""
_FOREARM_ANGLE = math.atan2(ELBOW_OFFSET_MM, FOREARM_MM)
"""How far the line J3-wrist centre leans back from the forearm at zero J3."""
_TOOL_TO_WRIST = WRIST_TO_FLANGE_MM + TCP_LENGTH_MM
"""Tool centre point to the wrist centre, back along the tool axis."""


@dataclass(frozen=True)
class JointErrors:
    """The arm's geometric errors: a thousandth of its links or less, so first order does.

    Attributes:
        rotation: Per joint J1 to J6, a small rotation (rad) at the joint, in the frame of
            the link that carries it: the component along the joint's axis is the zero
            offset of its encoder, the others are the axis' misalignment.
        translation: Per joint, the joint's displacement (mm) from its nominal place in the
            same frame: the length and offset errors of the link before it.
        tcp: The tool centre point's displacement from its calibrated place, flange frame
            (mm): it turns with the flange.
    """

    rotation: tuple[Vector, ...]
    translation: tuple[Vector, ...]
    tcp: Vector

    @classmethod
    def of(cls, rotation: FloatArray, translation: FloatArray, tcp: FloatArray) -> JointErrors:
        """Errors from arrays.

        Args:
            rotation: (6, 3) rad.
            translation: (6, 3) mm.
            tcp: (3,) mm.

        Returns:
            The errors as Python floats.
        """
        return cls(
            rotation=tuple(_vector(v) for v in np.asarray(rotation, dtype=float)),
            translation=tuple(_vector(v) for v in np.asarray(translation, dtype=float)),
            tcp=_vector(np.asarray(tcp, dtype=float)),
        )


def _vector(v: Sequence[float] | FloatArray) -> Vector:
    return float(v[0]), float(v[1]), float(v[2])


def _turn(axis: str, c: float, s: float, v: Vector) -> Vector:
    """``v`` turned about the link's ``axis`` (``z`` or ``y``) by the angle of (c, s)."""
    x, y, z = v
    if axis == "z":
        return c * x - s * y, s * x + c * y, z
    return c * x + s * z, y, c * z - s * x


def inverse_kinematics(T_world_tool: FloatArray) -> Joints:
    """Joint angles that put the nominal arm's tool at a pose (elbow up, non-flip).

    Args:
        T_world_tool: Tool pose in the base frame, mm.

    Returns:
        J1 to J6 in radians; J1, J4 and J6 in (-pi, pi], J5 in [0, pi].
    """
    T = np.asarray(T_world_tool, dtype=float).tolist()
    x_axis: Vector = (T[0][0], T[1][0], T[2][0])
    z_axis: Vector = (T[0][2], T[1][2], T[2][2])
    wx = T[0][3] - _TOOL_TO_WRIST * z_axis[0]
    wy = T[1][3] - _TOOL_TO_WRIST * z_axis[1]
    wz = T[2][3] - _TOOL_TO_WRIST * z_axis[2]
    j1 = math.atan2(wy, wx)
    reach, height = math.hypot(wx, wy), wz - SHOULDER_HEIGHT_MM
    # The triangle J2, J3, wrist centre; out of reach (a cosine beyond 1) the arm stretches.
    cos_bend = (reach**2 + height**2 - UPPER_ARM_MM**2 - _FOREARM**2) / (
        2.0 * UPPER_ARM_MM * _FOREARM
    )
    bend = math.acos(min(1.0, max(-1.0, cos_bend)))
    j2 = math.atan2(reach, height) - math.atan2(
        _FOREARM * math.sin(bend), UPPER_ARM_MM + _FOREARM * math.cos(bend)
    )
    j3 = bend + _FOREARM_ANGLE
    # The tool's axes in the forearm's frame (before J4): undo J1, then J2 + J3.
    turns = (("z", -j1), ("y", -(j2 + j3)))
    for axis, angle in turns:
        c, s = math.cos(angle), math.sin(angle)
        z_axis, x_axis = _turn(axis, c, s, z_axis), _turn(axis, c, s, x_axis)
    j4 = math.atan2(z_axis[1], z_axis[0])
    j5 = math.atan2(math.hypot(z_axis[0], z_axis[1]), z_axis[2])
    # J6 is what is left of the tool's turn about its axis: its x axis in the wrist frame.
    for axis, angle in (("z", -j4), ("y", -j5)):
        x_axis = _turn(axis, math.cos(angle), math.sin(angle), x_axis)
    j6 = math.atan2(x_axis[1], x_axis[0])
    return j1, j2, j3, j4, j5, j6


def forward_kinematics(joints: Joints, errors: JointErrors | None = None) -> FloatArray:
    """The tool pose of joint angles, exactly, on the nominal arm or with its errors.

    Args:
        joints: J1 to J6 in radians.
        errors: The arm's errors; None for the nominal arm.

    Returns:
        ``T_world_tool``.
    """
    T = np.eye(4)
    for k, (axis, angle) in enumerate(zip(AXES, joints, strict=True)):
        if errors is not None:
            error = geometry.rotation_from_vector(errors.rotation[k])
            T = T @ geometry.make_transform(error, errors.translation[k])
        turn = geometry.rot_z(angle) if axis == "z" else geometry.rot_y(angle)
        T = T @ geometry.make_transform(turn) @ geometry.make_transform(np.eye(3), LINKS[k])
    if errors is not None:
        T = T @ geometry.make_transform(np.eye(3), errors.tcp)
    return T


def tool_error(joints: Joints, flange: FloatArray, errors: JointErrors) -> tuple[Vector, Vector]:
    """The first-order displacement of the tool by the arm's errors, world frame.

    A rotation error ``w`` at joint k turns everything beyond it about the joint, moving the
    tool by ``w x (tool - joint)``; a translation error shifts it. Summed from the tool back
    to the base, each sum kept in the frame of the link it has reached, that is three vector
    turns and a cross product per joint.

    Args:
        joints: J1 to J6 in radians (J6 is not needed: the flange orientation carries it).
        flange: (3, 3) orientation of the flange (the tool's rotation).
        errors: The arm's errors.

    Returns:
        ``(dp, dr)``: the tool centre point's displacement (mm) and the rotation vector of
        the tool's turn (rad), world frame.
    """
    w, d = errors.rotation, errors.translation
    # At J6, in the wrist frame: J6 turns about the tool axis, on which the tool lies, so
    # the lever (joint to tool) is the link and the sums do not depend on J6.
    lx, ly, lz = LINKS[5]
    tx, ty, tz = w[5]
    mx = d[5][0] + ty * lz - tz * ly
    my = d[5][1] + tz * lx - tx * lz
    mz = d[5][2] + tx * ly - ty * lx
    # Written out on floats: this runs whenever the arm has moved.
    for k in range(4, -1, -1):
        c, s = math.cos(joints[k]), math.sin(joints[k])
        ax, ay, az = LINKS[k]
        lx, ly, lz = lx + ax, ly + ay, lz + az
        if AXES[k] == "z":
            lx, ly = c * lx - s * ly, s * lx + c * ly
            tx, ty = c * tx - s * ty, s * tx + c * ty
            mx, my = c * mx - s * my, s * mx + c * my
        else:
            lx, lz = c * lx + s * lz, c * lz - s * lx
            tx, tz = c * tx + s * tz, c * tz - s * tx
            mx, mz = c * mx + s * mz, c * mz - s * mx
        wx, wy, wz = w[k]
        dx, dy, dz = d[k]
        tx, ty, tz = tx + wx, ty + wy, tz + wz
        mx += dx + wy * lz - wz * ly
        my += dy + wz * lx - wx * lz
        mz += dz + wx * ly - wy * lx
    R = np.asarray(flange, dtype=float).tolist()
    px, py, pz = errors.tcp
    return (
        (
            mx + R[0][0] * px + R[0][1] * py + R[0][2] * pz,
            my + R[1][0] * px + R[1][1] * py + R[1][2] * pz,
            mz + R[2][0] * px + R[2][1] * py + R[2][2] * pz,
        ),
        (tx, ty, tz),
    )
