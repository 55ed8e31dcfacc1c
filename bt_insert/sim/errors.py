"""The simulated cell's errors: what the cell truly is against what the executive believes.

The simulator renders and moves with the true poses and reports the believed ones:

* **hand-eye calibration** (per session): the wrist camera truly sits at
  ``T_tool_camera @ hand_eye`` while the cell reports the calibrated ``T_tool_camera``;
* **robot absolute accuracy** (per session, from the arm's joint, link and tool centre
  point errors) and **repeatability** (a slow drift): the arm reports the pose its
  kinematic model computes, but is truly a fraction of a millimetre elsewhere
  (:class:`PositioningError`);
* **grasp** (per episode): the peg sits in the gripper off the tool centre point, turned
  and tilted (:class:`Grasp`);
* **peg camera calibration** (per session): the fixed camera that views the peg reports
  its calibrated pose relative to the tool;
* the cameras' **depth scale and RGB-depth registration** (per session,
  :class:`~bt_insert.sim.noise.SensorCalibration`);
* the force-torque sensor's **payload, start-up offset, temperature drift and torque
  noise** (:mod:`bt_insert.sim.ft_errors`, where the sizes are sourced).

Sizes come from a preset (``sim.preset``: ``ideal``, ``realistic``, ``harsh`` = twice
realistic), each overridable (``sim.errors.*``). Realistic sizes, 1 sigma per axis:

* hand-eye 1.5 mm and 0.25 deg: eye-in-hand calibration (Tsai/Park) on about 15 poses
  leaves 1-3 mm and 0.2-0.5 deg (drawn independently here; a real calibration's rotation
  and translation errors partly compensate each other at the target distance);
* robot 0.6 mm RMS (3-D) and 0.02 deg over the working cube, TCP 0.05 mm RMS (3-D),
  repeatability +-0.02 mm:

  - ISO 9283 (Manipulating industrial robots - performance criteria and related test
    methods) defines pose accuracy (AP: the mean attained pose against the commanded one)
    and repeatability (RP: the mean distance to the attained poses' barycentre plus 3
    standard deviations), measured at poses in a cube in the working space. The RV-4FRL
    datasheet gives RP +-0.02 mm, read here as 3 sigma of the drift;
  - datasheets give no AP: an arm of this size without absolute calibration is good to
    0.3-1 mm, pose dependent. Calibration studies put about 90 % of it in the geometric
    errors when the tool bears no load (joint zero offsets, link lengths, axis
    misalignment; e.g. Klimchik, Pashkevich et al., ICIRA 2013; Mooring, Roth and Driels,
    Fundamentals of Manipulator Calibration, 1991): those are what the model draws, on the
    RV-4FRL's kinematics (:mod:`bt_insert.sim.kinematics`);
  - a tool centre point taught or calibrated on a reference tip from several orientations
    is left 0.02-0.1 mm off; fixed in the flange, that offset turns with the tool, so a
    tool-yaw change on the spot (a J6 turn) moves the tool by at most twice it;
  - the orientation figure is the configured one: an error made of joint zero offsets
    alone would come with about 0.1 deg at 0.6 mm, so most of the translation here is the
    links' length and offset errors;
* grasp 0.5 mm, 1 deg yaw, 0.5 deg tilt: a parallel gripper re-grasping a plug;
* peg camera 0.1 mm and 0.1 deg: a fixed camera calibrated against a reference pin held
  at the tool centre point; that fixes where the tip appears (to the pin's sub-pixel
  centroid and the robot's repeatability), so the rotation error turns the camera about
  the tip rather than moving the tip 0.3 m away by half a millimetre.

Session errors are drawn from ``sim.errors.session_seed``, or from ``sim.seed`` when it is
unset: cells built with the same seed share a calibration (in ``eval e2e`` the pegs of one
placement do). Episode errors are drawn from ``sim.seed`` and the peg held, so each peg of
a placement is grasped anew. Nothing outside
``bt_insert.sim`` sees the true values; :class:`~bt_insert.sim.cell.SimGroundTruth`
reports them for tests and evaluation.
"""

from __future__ import annotations

import functools
import math
import zlib
from dataclasses import asdict, dataclass, replace

import numpy as np

from bt_insert import geometry
from bt_insert.config import SimConfig
from bt_insert.geometry import FloatArray
from bt_insert.sim import kinematics
from bt_insert.sim.ft_errors import FTErrors, draw_ft_errors
from bt_insert.sim.noise import NoiseProfile, SensorCalibration

PRESET_NOISE = {"ideal": "none", "realistic": "realistic", "harsh": "harsh"}
"""Sensor noise profile of each preset."""
TOOL_FROM_YAW_FRAME = geometry.make_transform(geometry.rot_x(math.pi))
"""``T_tool_yaw``: the tool's yaw frame (world axes turned by the tool yaw, z up) in the
tool frame of a tool pointing down. Grasp offsets and in-hand estimates are given in it."""

_SESSION, _EPISODE = 1, 2
_HAND_EYE, _ROBOT_FIELD, _PEG_CAMERA, _WRIST_SENSOR, _PEG_SENSOR = 1, 2, 3, 4, 5
_FT_PAYLOAD = 6
_REPEATABILITY, _GRASP, _FT_STARTUP = 1, 2, 3


@dataclass(frozen=True)
class ErrorModel:
    """Sizes of the cell's errors (1 sigma per axis unless stated; 0 = none).

    Attributes:
        hand_eye_mm: Hand-eye translation error.
        hand_eye_deg: Hand-eye rotation error.
        robot_accuracy_mm: RMS of the 3-D absolute positioning error over the working cube
            (the TCP's calibration error not counted).
        robot_accuracy_deg: RMS of the 3-D absolute orientation error.
        robot_tcp_mm: RMS of the 3-D error of the tool centre point's calibration (fixed in
            the flange, on top of ``robot_accuracy_mm``).
        robot_repeatability_mm: Repeatability band (+-, read as 3 sigma of a slow drift).
        grasp_offset_mm: Peg offset from the tool centre point.
        grasp_yaw_deg: Peg yaw in the gripper.
        grasp_tilt_deg: Peg tilt in the gripper, about each horizontal axis.
        peg_camera_mm: Calibration error of the peg camera's position.
        peg_camera_deg: Calibration error of its orientation.
        ft_offset_n: Force-torque sensor's start-up force offset
            (:mod:`bt_insert.sim.ft_errors` gives the sources of these).
        ft_offset_nm: Its start-up torque offset.
        ft_drift_n_per_min: Its force drift rate (temperature).
        ft_drift_nm_per_min: Its torque drift rate.
        ft_torque_noise_nm: Its torque noise.
        ft_payload_kg: Gripper and peg mass on the sensor (not scaled by ``harsh``).
        ft_payload_cog_mm: The payload's centre of gravity down the tool axis.
        ft_payload_cog_lateral_mm: Its offset from the axis, 1 sigma per session.
    """

    hand_eye_mm: float = 0.0
    hand_eye_deg: float = 0.0
    robot_accuracy_mm: float = 0.0
    robot_accuracy_deg: float = 0.0
    robot_tcp_mm: float = 0.0
    robot_repeatability_mm: float = 0.0
    grasp_offset_mm: float = 0.0
    grasp_yaw_deg: float = 0.0
    grasp_tilt_deg: float = 0.0
    peg_camera_mm: float = 0.0
    peg_camera_deg: float = 0.0
    ft_offset_n: float = 0.0
    ft_offset_nm: float = 0.0
    ft_drift_n_per_min: float = 0.0
    ft_drift_nm_per_min: float = 0.0
    ft_torque_noise_nm: float = 0.0
    ft_payload_kg: float = 0.0
    ft_payload_cog_mm: float = 0.0
    ft_payload_cog_lateral_mm: float = 0.0

    @classmethod
    def preset(cls, name: str) -> ErrorModel:
        """The error sizes of a preset.

        Args:
            name: ``ideal``, ``realistic`` or ``harsh``.

        Returns:
            The model.

        Raises:
            ValueError: If the name is unknown (the configuration validates it first).
        """
        realistic = cls(
            hand_eye_mm=1.5,
            hand_eye_deg=0.25,
            robot_accuracy_mm=0.6,
            robot_accuracy_deg=0.02,
            robot_tcp_mm=0.05,
            robot_repeatability_mm=0.02,
            grasp_offset_mm=0.5,
            grasp_yaw_deg=1.0,
            grasp_tilt_deg=0.5,
            peg_camera_mm=0.1,
            peg_camera_deg=0.1,
            ft_offset_n=2.0,
            ft_offset_nm=0.05,
            ft_drift_n_per_min=0.2,
            ft_drift_nm_per_min=0.005,
            ft_torque_noise_nm=0.0005,
            ft_payload_kg=0.8,
            ft_payload_cog_mm=60.0,
            ft_payload_cog_lateral_mm=2.0,
        )
        # The payload is a property of the cell, not an error: harsh keeps its mass.
        harsh = replace(
            realistic.scaled(2.0),
            ft_payload_kg=realistic.ft_payload_kg,
            ft_payload_cog_mm=realistic.ft_payload_cog_mm,
        )
        presets = {"ideal": cls(), "realistic": realistic, "harsh": harsh}
        if name not in presets:
            raise ValueError(f"unknown preset {name!r}; choose one of {', '.join(presets)}")
        return presets[name]

    def scaled(self, factor: float) -> ErrorModel:
        """Every size multiplied by ``factor``.

        Args:
            factor: Multiplier.

        Returns:
            The scaled model.
        """
        return ErrorModel(**{k: v * factor for k, v in asdict(self).items()})

    @classmethod
    def from_config(cls, sim: SimConfig) -> ErrorModel:
        """The preset's sizes with ``sim.errors`` overrides applied.

        Args:
            sim: The ``sim`` section.

        Returns:
            The model.
        """
        overrides = sim.errors.model_dump()
        base = cls.preset(sim.preset)
        return replace(
            base, **{k: v for k, v in overrides.items() if k in asdict(base) and v is not None}
        )

    @property
    def is_ideal(self) -> bool:
        """True when every size is zero."""
        return self == ErrorModel()


def noise_profile(sim: SimConfig) -> NoiseProfile:
    """The camera sensor model of a configuration: the preset's (or ``sim.noise``) with the
    ``sim.errors`` sensor overrides.

    Args:
        sim: The ``sim`` section.

    Returns:
        The profile.
    """
    errors = sim.errors
    profile = NoiseProfile.from_name(sim.noise or PRESET_NOISE[sim.preset])
    return profile.with_values(
        disparity_sigma_px=errors.depth_disparity_px,
        depth_scale_sigma=errors.depth_scale,
        registration_sigma_px=errors.registration_px,
    )


def perturbation(rng: np.random.Generator, sigma_mm: float, sigma_deg: float) -> FloatArray:
    """A random rigid transform: Gaussian translation and rotation vector per axis.

    Args:
        rng: Random generator.
        sigma_mm: Translation standard deviation per axis.
        sigma_deg: Rotation standard deviation per axis.

    Returns:
        The 4x4 transform (identity for zero sizes; the generator is used either way).
    """
    t = rng.normal(0.0, 1.0, 3) * sigma_mm
    r = rng.normal(0.0, 1.0, 3) * math.radians(sigma_deg)
    return geometry.make_transform(geometry.rotation_from_vector(r), t)


def _rigid_error(T: FloatArray) -> tuple[float, float]:
    """Translation (mm) and rotation angle (deg) of a perturbation."""
    angle = float(np.linalg.norm(geometry.rotation_vector(T[:3, :3])))
    return float(np.linalg.norm(T[:3, 3])), math.degrees(angle)


@dataclass(frozen=True)
class Grasp:
    """How the peg truly sits in the gripper.

    Attributes:
        offset_mm: Peg frame origin (tip centre) in the tool's yaw frame.
        yaw_rad: Peg yaw minus tool yaw.
        tilt_rad: Rotation-vector x and y of the peg axis' tilt, yaw frame.
    """

    offset_mm: tuple[float, float] = (0.0, 0.0)
    yaw_rad: float = 0.0
    tilt_rad: tuple[float, float] = (0.0, 0.0)

    def T_yaw_peg(self) -> FloatArray:  # noqa: N802 - transforms are named T_a_b
        """The peg frame (z from the tip into the body) in the tool's yaw frame."""
        tilt = geometry.rotation_from_vector([self.tilt_rad[0], self.tilt_rad[1], 0.0])
        R = geometry.rot_z(self.yaw_rad) @ tilt
        return geometry.make_transform(R, [self.offset_mm[0], self.offset_mm[1], 0.0])

    def T_tool_peg(self) -> FloatArray:  # noqa: N802
        """The peg frame in the tool frame."""
        return TOOL_FROM_YAW_FRAME @ self.T_yaw_peg()

    @property
    def tilt_deg(self) -> float:
        """Angle between the peg axis and the tool axis, degrees."""
        return math.degrees(math.hypot(*self.tilt_rad))

    def summary(self) -> dict[str, object]:
        """JSON-friendly values (mm, degrees)."""
        return {
            "offset_mm": [round(v, 4) for v in self.offset_mm],
            "yaw_deg": round(math.degrees(self.yaw_rad), 4),
            "tilt_deg": [round(math.degrees(v), 4) for v in self.tilt_rad],
        }


class PositioningError:
    """Absolute positioning error of the arm: its joints' and links' errors plus a drift.

    The arm is the RV-4FRL of :mod:`bt_insert.sim.kinematics`. Per session every joint gets
    a small rotation (its encoder's zero offset about the axis, the axis' misalignment
    across it) and a displacement (the length and offset errors of the link before it), in
    the frame of the link that carries the joint, and the tool centre point an offset in
    the flange frame. A pose the arm is asked for is turned into joint angles; the tool
    truly sits where those errors move it at those angles (to first order: the errors are
    three orders below the links). So a turn of J6 alone (a tool-yaw change on the spot)
    moves the tool only by the TCP offset turning with the flange, while a move of J1-J3
    turns the link errors and changes the error by the order of the accuracy.

    The rotations are scaled so the RMS of the 3-D orientation error over
    :data:`REFERENCE_POSES` tool-down poses in the cell's working cube (x 200-500 mm,
    y -200-200 mm, z 50-450 mm, any yaw) is ``accuracy_deg``, then the displacements so
    the RMS of the 3-D translation error there is ``accuracy_mm`` (the TCP offset adds to
    it). A joint's rotation also moves the tool; if that alone exceeds ``accuracy_mm``,
    the displacements are the ones that bring the RMS closest. The repeatability is an
    Ornstein-Uhlenbeck drift of the translation with a time constant of
    :data:`DRIFT_TIME_S`, one step per control cycle.

    Args:
        accuracy_mm: RMS of the arm's 3-D translation error (the TCP offset not counted).
        accuracy_deg: RMS of the 3-D rotation error.
        tcp_mm: RMS of the 3-D TCP offset error (per axis: this over sqrt(3)).
        repeatability_mm: +- band of the drift (3 sigma).
        field_rng: Generator of the joint, link and TCP errors (per session).
        drift_rng: Generator of the drift (per episode).
        cycle_time: Control cycle, s.

    Attributes:
        joint_errors: The drawn joint, link and TCP errors, scaled.
    """

    REFERENCE_POSES = 256
    DRIFT_TIME_S = 1.0
    REUSE_MM = 0.05
    """The error is reused while the pose moved less than this (its gradient is below 0.004)."""
    REUSE_AXIS = 1e-3
    """... and its x and z axes turned less than this (rad)."""
    _BLOCK = 4096

    def __init__(
        self,
        accuracy_mm: float,
        accuracy_deg: float,
        tcp_mm: float,
        repeatability_mm: float,
        field_rng: np.random.Generator,
        drift_rng: np.random.Generator,
        cycle_time: float,
    ) -> None:
        rotation = field_rng.normal(0.0, 1.0, (6, 3))
        # The base frame is the arm's own (J1's axis at the base point): no J1 displacement.
        translation = np.vstack([np.zeros(3), field_rng.normal(0.0, 1.0, (5, 3))])
        tcp = field_rng.normal(0.0, 1.0, 3) * (tcp_mm / math.sqrt(3.0))
        rotation_scale, translation_scale = _scales(
            rotation, translation, accuracy_mm, math.radians(accuracy_deg)
        )
        self.joint_errors = kinematics.JointErrors.of(
            rotation * rotation_scale, translation * translation_scale, tcp
        )
        sigma = repeatability_mm / 3.0
        self._rng = drift_rng
        self._alpha = math.exp(-cycle_time / self.DRIFT_TIME_S)
        self._kick = sigma * math.sqrt(1.0 - self._alpha**2)
        self._drift = drift_rng.normal(0.0, 1.0, 3) * sigma
        self._kicks = np.empty((0, 3))
        self._cached: tuple[tuple[tuple[float, ...], ...], FloatArray, FloatArray] | None = None
        self._last_static: tuple[bytes, FloatArray] | None = None

    def field(self, T_world_tool: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The pose's translation error (mm) and rotation-vector error (rad), world frame.

        Args:
            T_world_tool: Believed tool pose.

        Returns:
            ``(dp, dr)``, each (3,).
        """
        T = np.asarray(T_world_tool, dtype=float)
        joints = kinematics.inverse_kinematics(T)
        dp, dr = kinematics.tool_error(joints, T[:3, :3], self.joint_errors)
        return np.array(dp), np.array(dr)

    def true_pose(self, T_world_tool: FloatArray) -> FloatArray:
        """Where the tool truly is when the arm believes it is at ``T_world_tool``.

        Args:
            T_world_tool: Believed tool pose.

        Returns:
            The true pose.
        """
        out = self.static_pose(T_world_tool)
        out[:3, 3] += self._drift
        return out

    def static_pose(self, T_world_tool: FloatArray) -> FloatArray:
        """:meth:`true_pose` without the drift (the pose-dependent error alone)."""
        T = np.asarray(T_world_tool, dtype=float)
        # An arm holding still asks again for the same pose: the field gives it the same
        # error as last time (see :meth:`_error`), so the same answer.
        key = T.tobytes()
        if self._last_static is not None and self._last_static[0] == key:
            return self._last_static[1].copy()
        dp, R_error = self._error(T)
        out = T.copy()
        out[:3, :3] = R_error @ T[:3, :3]
        out[:3, 3] = T[:3, 3] + dp
        self._last_static = (key, out.copy())
        return out

    def _error(self, T: FloatArray) -> tuple[FloatArray, FloatArray]:
        # The control loop asks every cycle; the field barely changes over a cycle's motion.
        position = (float(T[0, 3]), float(T[1, 3]), float(T[2, 3]))
        axes = (float(T[0, 0]), float(T[1, 0]), float(T[0, 2]), float(T[1, 2]))
        if self._cached is not None:
            (last_position, last_axes), dp, R_error = self._cached
            near = self.REUSE_MM
            turned = self.REUSE_AXIS
            if (
                abs(position[0] - last_position[0]) < near
                and abs(position[1] - last_position[1]) < near
                and abs(position[2] - last_position[2]) < near
                and abs(axes[0] - last_axes[0]) < turned
                and abs(axes[1] - last_axes[1]) < turned
                and abs(axes[2] - last_axes[2]) < turned
                and abs(axes[3] - last_axes[3]) < turned
            ):
                return dp, R_error
        dp, dr = self.field(T)
        R_error = geometry.rotation_from_vector(dr)
        self._cached = ((position, axes), dp, R_error)
        return dp, R_error

    def step(self) -> None:
        """Advances the repeatability drift by one control cycle."""
        if self._kick <= 0.0:
            return
        if not len(self._kicks):
            self._kicks = self._rng.normal(0.0, self._kick, (self._BLOCK, 3))
        self._drift = self._alpha * self._drift + self._kicks[-1]
        self._kicks = self._kicks[:-1]


@functools.cache
def _reference_poses() -> tuple[tuple[kinematics.Joints, FloatArray], ...]:
    """Joint angles and flange orientation of the poses the accuracy is the RMS over."""
    rng = np.random.default_rng(9283)
    low, high = [200.0, -200.0, 50.0], [500.0, 200.0, 450.0]
    poses = []
    for _ in range(PositioningError.REFERENCE_POSES):
        x, y, z = rng.uniform(low, high)
        T = geometry.tool_down_pose(float(x), float(y), float(z), float(rng.uniform(-np.pi, np.pi)))
        poses.append((kinematics.inverse_kinematics(T), T[:3, :3]))
    return tuple(poses)


def _scales(
    rotation: FloatArray, translation: FloatArray, accuracy_mm: float, accuracy_rad: float
) -> tuple[float, float]:
    """Scales of unit joint rotations and displacements that give the accuracy's RMS.

    Args:
        rotation: (6, 3) unit joint rotations.
        translation: (6, 3) unit joint displacements.
        accuracy_mm: Target RMS of the 3-D translation error over the reference poses.
        accuracy_rad: Target RMS of the 3-D rotation error there.

    Returns:
        ``(a, b)``: the rotations' scale sets the orientation RMS alone (displacements
        turn nothing); the error is linear in both, so the displacements' scale ``b``
        solves ``B b^2 + 2 a C b + a^2 A = accuracy_mm^2`` (A, B: mean squares of the two
        translation responses, C: their mean product).
    """
    zero = np.zeros((6, 3))
    turns = kinematics.JointErrors.of(rotation, zero, np.zeros(3))
    shifts = kinematics.JointErrors.of(zero, translation, np.zeros(3))
    p_turn, r_turn, p_shift = [], [], []
    for joints, flange in _reference_poses():
        dp, dr = kinematics.tool_error(joints, flange, turns)
        p_turn.append(dp)
        r_turn.append(dr)
        p_shift.append(kinematics.tool_error(joints, flange, shifts)[0])
    P_turn, P_shift = np.array(p_turn), np.array(p_shift)
    a = accuracy_rad / math.sqrt(float(np.mean(np.sum(np.square(r_turn), axis=1))))
    A = float(np.mean(np.sum(P_turn**2, axis=1)))
    B = float(np.mean(np.sum(P_shift**2, axis=1)))
    C = float(np.mean(np.sum(P_turn * P_shift, axis=1)))
    # The non-negative root; without one (the rotations alone overshoot), the nearest.
    half_p, q = a * C / B, (a * a * A - accuracy_mm**2) / B
    return a, max(0.0, -half_p + math.sqrt(max(0.0, half_p**2 - q)))


@dataclass(frozen=True)
class CellErrors:
    """One realisation of the error model for a simulated cell.

    Attributes:
        model: The sizes it was drawn with.
        preset: Name of the preset.
        noise: The sensor model of both cameras.
        hand_eye: True ``T_tool_camera`` is the believed one times this.
        peg_camera: True peg camera pose in the tool frame is this times the believed one
            (a turn about the tool centre point and a shift).
        grasp: The true grasp.
        positioning: The arm's positioning error.
        camera_calibration: Depth scale and registration of the wrist camera.
        peg_camera_calibration: The same for the peg camera.
        ft: The force-torque sensor's payload, offset, drift and torque noise.
    """

    model: ErrorModel
    preset: str
    noise: NoiseProfile
    hand_eye: FloatArray
    peg_camera: FloatArray
    grasp: Grasp
    positioning: PositioningError
    camera_calibration: SensorCalibration
    peg_camera_calibration: SensorCalibration
    ft: FTErrors

    def summary(self) -> dict[str, object]:
        """JSON-friendly drawn values, for episode summaries."""
        he_mm, he_deg = _rigid_error(self.hand_eye)
        pc_mm, pc_deg = _rigid_error(self.peg_camera)
        return {
            "preset": self.preset,
            "noise": self.noise.name,
            "hand_eye_mm": round(he_mm, 4),
            "hand_eye_deg": round(he_deg, 4),
            "grasp": self.grasp.summary(),
            "peg_camera_mm": round(pc_mm, 4),
            "peg_camera_deg": round(pc_deg, 4),
            "depth_scale": round(self.camera_calibration.depth_scale, 6),
            "registration_px": [round(v, 3) for v in self.camera_calibration.registration_px],
            "ft": self.ft.summary(),
        }


def _stream(seed: int, scope: int, stream: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, scope, stream]))


def draw_cell_errors(sim: SimConfig, cycle_time: float) -> CellErrors:
    """Draws the session and episode errors of a simulated cell.

    Args:
        sim: The ``sim`` section (preset, overrides, seeds, nominal grasp).
        cycle_time: Control cycle, s (for the repeatability drift).

    Returns:
        The errors; all identities and zeros for the ``ideal`` preset.
    """
    model = ErrorModel.from_config(sim)
    noise = noise_profile(sim)
    session = sim.seed if sim.errors.session_seed is None else sim.errors.session_seed
    episode = [sim.seed, zlib.crc32(sim.peg.encode("utf-8"))]
    grasp_rng = np.random.default_rng(np.random.SeedSequence([*episode, _EPISODE, _GRASP]))
    offset = grasp_rng.normal(0.0, 1.0, 2) * model.grasp_offset_mm
    yaw = float(grasp_rng.normal(0.0, 1.0)) * math.radians(model.grasp_yaw_deg)
    tilt = grasp_rng.normal(0.0, 1.0, 2) * math.radians(model.grasp_tilt_deg)
    nominal_tilt = [math.radians(v) for v in sim.peg_grasp_tilt_deg]
    grasp = Grasp(
        offset_mm=(
            sim.peg_grasp_offset_mm[0] + float(offset[0]),
            sim.peg_grasp_offset_mm[1] + float(offset[1]),
        ),
        yaw_rad=math.radians(sim.peg_grasp_yaw_deg) + yaw,
        tilt_rad=(nominal_tilt[0] + float(tilt[0]), nominal_tilt[1] + float(tilt[1])),
    )
    return CellErrors(
        model=model,
        preset=sim.preset,
        noise=noise,
        hand_eye=perturbation(
            _stream(session, _SESSION, _HAND_EYE), model.hand_eye_mm, model.hand_eye_deg
        ),
        peg_camera=perturbation(
            _stream(session, _SESSION, _PEG_CAMERA), model.peg_camera_mm, model.peg_camera_deg
        ),
        grasp=grasp,
        positioning=PositioningError(
            model.robot_accuracy_mm,
            model.robot_accuracy_deg,
            model.robot_tcp_mm,
            model.robot_repeatability_mm,
            _stream(session, _SESSION, _ROBOT_FIELD),
            np.random.default_rng(np.random.SeedSequence([*episode, _EPISODE, _REPEATABILITY])),
            cycle_time,
        ),
        camera_calibration=noise.draw_calibration(_stream(session, _SESSION, _WRIST_SENSOR)),
        peg_camera_calibration=noise.draw_calibration(_stream(session, _SESSION, _PEG_SENSOR)),
        ft=draw_ft_errors(
            offset_n=model.ft_offset_n,
            offset_nm=model.ft_offset_nm,
            drift_n_per_min=model.ft_drift_n_per_min,
            drift_nm_per_min=model.ft_drift_nm_per_min,
            torque_noise_nm=model.ft_torque_noise_nm,
            payload_kg=model.ft_payload_kg,
            payload_cog_mm=model.ft_payload_cog_mm,
            payload_cog_lateral_mm=model.ft_payload_cog_lateral_mm,
            session_rng=_stream(session, _SESSION, _FT_PAYLOAD),
            episode_rng=np.random.default_rng(
                np.random.SeedSequence([*episode, _EPISODE, _FT_STARTUP])
            ),
        ),
    )
