"""The simulated cell: scene, held peg, stiff robot, contact, cameras, and a simulated RFT
sensor on an in-process CAN bus (``sim.ft_bus``), all in lockstep virtual time.

``Cell.advance(dt)`` runs ``dt / cycle_time`` control cycles; each cycle applies the
robot's setpoint, solves the contact, lets the simulated sensor emit the frames due, lets
the host side decode them, and moves the virtual clock.

The host side of the CAN link is handed in (``connect_ft``) rather than imported: the
simulator depends on the RFT codec only, and :func:`bt_insert.factory.build_cell` plugs in
the real driver, so the simulated cell exercises the same reassembly, staleness and
fault handling as hardware.
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Callable
from typing import Any, Protocol

import can
import numpy as np
from numpy.typing import ArrayLike

from bt_insert import geometry
from bt_insert.cell import CameraIntrinsics, Cell, ForceTorqueSensor, VirtualClock
from bt_insert.config import Config, FTSensorConfig
from bt_insert.errors import InputError
from bt_insert.geometry import FloatArray
from bt_insert.records import AttemptRecord, EpisodeBelief
from bt_insert.sim.contact import ContactModel, ContactState
from bt_insert.sim.errors import CellErrors, Grasp, draw_cell_errors
from bt_insert.sim.faults import FaultInjector, FaultyDeviceBus, SafetyMonitor
from bt_insert.sim.peg import PegSpec, free_set_in
from bt_insert.sim.robot import SimRobot
from bt_insert.sim.scene import PlacedHole, Scene
from bt_insert.sim.scene_file import load_scene

START_HEIGHT_MM = 300.0
"""The tool starts pointing down this far above the plate centre."""
ATTEMPT_REACH_MM = 5.0
"""An attempt aims at a hole when its target lies within the hole's radius plus this."""
BUDGET_FIELDS = (
    "localisation_error_mm",
    "yaw_error_deg",
    "in_hand_offset_error_mm",
    "in_hand_yaw_error_deg",
    "insertion_offset_mm",
    "insertion_yaw_error_deg",
    "spiral_radius_mm",
    "peak_force_n",
    "seating_force_n",
)
"""Numeric fields of :meth:`SimGroundTruth.error_budget`, None where not known."""

NOISE_BLOCK = 256
"""Sensor noise samples drawn at once."""

_channel_numbers = itertools.count()


class LockstepForceTorqueSensor(ForceTorqueSensor, Protocol):
    """The host side of the simulated F/T link, driven by the cell's cycles."""

    def start(self) -> None:
        """Configures the sensor and starts its stream."""
        ...

    def poll(self) -> int:
        """Decodes every frame received since the last call; returns how many."""
        ...


FTConnector = Callable[
    [FTSensorConfig, VirtualClock, int, Callable[[], None]], LockstepForceTorqueSensor
]
"""Opens the host side of the F/T bus: ``(bus settings, clock, stale periods, pump)``.

``pump`` lets the simulated sensor process what the host sent, for a host that waits for
a command's reply within one cycle.
"""


class SimGroundTruth:
    """What really happens in the simulated cell, for tests and evaluation only.

    Args:
        scene: The scene.
        peg: The held peg.
        contact: The contact model the cell steps.
        clock: The cell's clock (injected forces expire on it).
        force_noise_n: Standard deviation of the sensor noise on each force axis.
        seed: Seed of the sensor noise.
        errors: The cell's drawn errors; none when None.
    """

    def __init__(
        self,
        scene: Scene,
        peg: PegSpec,
        contact: ContactModel,
        clock: VirtualClock,
        force_noise_n: float,
        seed: int,
        errors: CellErrors | None = None,
    ) -> None:
        self.scene = scene
        self.peg = peg
        self.mating_holes = scene.mating_holes(peg)
        self.contact = contact
        self.errors = errors
        self._clock = clock
        self._noise = force_noise_n
        self._rng = np.random.default_rng(seed)
        self._noise_block = np.zeros((0, 3))
        self._noise_row = 0
        self._injected = np.zeros(6)
        self._injected_until = -math.inf
        self.faults: FaultInjector | None = None
        self.monitor: SafetyMonitor | None = None
        self.sensor_reading: Callable[[FloatArray], FloatArray] | None = None
        """Turns the tool-frame wrench into the sensor's reading; None: it reads it as is."""

    @property
    def state(self) -> ContactState | None:
        """Contact state after the last cycle; None before the first."""
        return self.contact.state

    @property
    def peg_hole(self) -> PlacedHole | None:
        """The first hole the peg mates, None for a decoy."""
        return self.mating_holes[0] if self.mating_holes else None

    def summary(self) -> dict[str, object]:
        """JSON-friendly truth for episode summaries.

        Returns:
            Scene name, hole names and world poses, the peg and its mating holes, the hole
            it is seated in (``inserted_hole``, None unless seated in a mate), the hole its
            tip is in at all (``engaged_hole``) and how deep.
        """
        inserted = self.inserted_hole
        state = self.contact.state
        engaged = None if state is None or state.hole_index is None else state.hole_index
        return {
            "scene": self.scene.name,
            "hole_names": [hole.name for hole in self.scene.holes],
            "holes": [
                {
                    "name": hole.name,
                    "xy_mm": [float(v) for v in hole.xy],
                    "yaw_rad": float(hole.yaw),
                }
                for hole in self.scene.holes
            ],
            "peg": self.peg.name,
            "peg_hole": None if self.peg_hole is None else self.peg_hole.name,
            "mating_holes": [hole.name for hole in self.mating_holes],
            "seated_depth_mm": self.peg.seated_depth_mm,
            "inserted_hole": None if inserted is None else inserted.name,
            "engaged_hole": None if engaged is None else self.scene.holes[engaged].name,
            "depth_mm": float(self.depth_mm),
            "errors": None if self.errors is None else self.errors.summary(),
            **self._fault_summary(),
        }

    def _fault_summary(self) -> dict[str, object]:
        if self.faults is None or self.monitor is None:
            return {}
        return {"faults": self.faults.summary(), "monitor": self.monitor.summary()}

    def in_hand_truth(self) -> tuple[FloatArray, float]:
        """Where the peg's tip silhouette truly is in the gripper.

        Returns:
            Its centre in the tool's yaw frame (mm) and the peg's yaw relative to the tool
            (rad), what :class:`~bt_insert.records.InHandEstimate` estimates.
        """
        grasp = self.errors.grasp if self.errors is not None else None
        offset = np.zeros(2) if grasp is None else np.asarray(grasp.offset_mm, dtype=float)
        yaw = 0.0 if grasp is None else grasp.yaw_rad
        return offset + geometry.rot_z(yaw)[:2, :2] @ self.peg.footprint_centroid, yaw

    def error_budget(self, belief: EpisodeBelief) -> dict[str, Any]:
        """What the executive believed against the truth, for the chosen hole.

        The chosen hole is the one of the inserting attempt, or of the first attempt when
        none inserted. Errors are in the plane of the plate (world xy):

        * ``localisation_error_mm``: the hole centre the executive used against the true
          centre of the opening;
        * ``yaw_error_deg``: the peg yaw hypothesis against the nearest mating yaw;
        * ``in_hand_offset_error_mm`` and ``in_hand_yaw_error_deg``: the in-hand estimate
          against the true grasp (None without an estimate, or without a measured yaw);
        * ``insertion_offset_mm`` and ``insertion_yaw_error_deg``: where the peg truly was
          at the approach pose, against the hole: what contact and spiral had to absorb;
        * ``spiral_radius_mm``: the radius the spiral search reached;
        * ``peak_force_n``: the largest force the executive read in the attempt;
        * ``seating_force_n``: the largest pressing force before the peg reached its
          insertion depth, what seating it took (None when it was not pushed).

        Args:
            belief: What the executive believed.

        Every attempt also gets its own truth under ``attempts`` (see
        :meth:`attempt_truth`), from which an evaluation tells a yaw the compliance could
        not absorb from an offset the spiral could not reach.

        Returns:
            The fields of :data:`BUDGET_FIELDS` plus ``hole`` (the chosen hole's name) and
            ``attempts`` (one :meth:`attempt_truth` per attempt, in order).
        """
        budget: dict[str, Any] = {"hole": None, **dict.fromkeys(BUDGET_FIELDS)}
        budget["attempts"] = [self.attempt_truth(a) for a in belief.attempts]
        estimate = belief.in_hand
        if estimate is not None:
            centre, yaw = self.in_hand_truth()
            budget["in_hand_offset_error_mm"] = _rounded(
                float(np.hypot(*(np.asarray(estimate.offset_mm) - centre)))
            )
            if estimate.yaw_measured:
                # Outline axes are 90 degrees apart: the estimate names the nearest one.
                error = math.remainder(estimate.yaw_rad - yaw, math.pi / 2.0)
                budget["in_hand_yaw_error_deg"] = _rounded(abs(math.degrees(error)))
        attempt = next((a for a in belief.attempts if a.outcome == "inserted"), None)
        if attempt is None and belief.attempts:
            attempt = belief.attempts[0]
        hole = None if attempt is None else self.scene.hole_at(attempt.target_xyz, ATTEMPT_REACH_MM)
        if attempt is None or hole is None:
            return budget
        budget["hole"] = hole.name
        opening = hole.to_world(hole.spec.opening_centroid)[0]
        budget["localisation_error_mm"] = _rounded(
            float(np.hypot(*(np.asarray(attempt.target_xyz[:2]) - opening)))
        )
        if attempt.peg_yaw is not None:
            budget["yaw_error_deg"] = _rounded(hole.yaw_error_deg(attempt.peg_yaw))
        budget.update(self._insertion_errors(attempt, hole))
        if attempt.spiral_radius_mm is not None:
            budget["spiral_radius_mm"] = _rounded(attempt.spiral_radius_mm)
        budget["peak_force_n"] = _rounded(attempt.peak_force_n)
        if attempt.seating_force_n is not None:
            budget["seating_force_n"] = _rounded(attempt.seating_force_n)
        return budget

    def attempt_truth(self, attempt: AttemptRecord) -> dict[str, Any]:
        """Where one attempt truly put the peg, against the hole it aimed at.

        Args:
            attempt: The executive's record of the attempt.

        Returns:
            ``hole`` (the hole aimed at, None when near none), ``insertion_offset_mm`` and
            ``insertion_yaw_error_deg`` (the peg at the approach pose against that hole)
            ``capture_mm`` (the hole's clearance plus chamfer: how far off centre a
            peg still drops in) and ``capture_yaw_deg`` (the yaw error that clearance
            plus chamfer allow at the hole's radius: the most the lead-in can turn a
            peg, before the force budget of :mod:`bt_insert.sim.contact` limits it
            further); the numbers are None without a hole.
        """
        hole = self.scene.hole_at(attempt.target_xyz, ATTEMPT_REACH_MM)
        if hole is None:
            return {
                "hole": None,
                "insertion_offset_mm": None,
                "insertion_yaw_error_deg": None,
                "capture_mm": None,
                "capture_yaw_deg": None,
            }
        return {
            "hole": hole.name,
            **self._insertion_errors(attempt, hole),
            "capture_mm": _rounded(hole.spec.capture_mm),
            "capture_yaw_deg": _rounded(hole.spec.capture_yaw_deg),
        }

    def _insertion_errors(self, attempt: AttemptRecord, hole: PlacedHole) -> dict[str, float]:
        x, y, z = attempt.tool_xyz if attempt.tool_xyz is not None else attempt.target_xyz
        T_tool = geometry.tool_down_pose(x, y, z, attempt.world_yaw)
        grasp = Grasp()
        if self.errors is not None:
            T_tool = self.errors.positioning.static_pose(T_tool)
            grasp = self.errors.grasp
        T_peg = T_tool @ grasp.T_tool_peg()
        return {
            "insertion_offset_mm": _rounded(float(np.hypot(*(T_peg[:2, 3] - hole.xy)))),
            "insertion_yaw_error_deg": _rounded(hole.yaw_error_deg(geometry.tool_yaw(T_peg))),
        }

    @property
    def inserted_hole(self) -> PlacedHole | None:
        """The mating hole the peg is seated in, or None."""
        state = self.contact.state
        index = None if state is None else state.inserted_hole
        return None if index is None else self.scene.holes[index]

    @property
    def depth_mm(self) -> float:
        """Depth of the peg tip below the plate top (0 above it)."""
        state = self.contact.state
        return 0.0 if state is None else state.depth_mm

    @property
    def wrench(self) -> FloatArray:
        """True wrench on the tool, tool frame, injected force included, without noise."""
        state = self.contact.state
        base = np.zeros(6) if state is None else state.wrench
        if self._clock.now() < self._injected_until:
            return base + self._injected
        return base.copy()

    def inject_force(self, force_n: float | ArrayLike, duration_s: float) -> None:
        """Adds an external load on the tool for a while (a collision, a person pushing).

        Args:
            force_n: A number is a pressing force in N along the tool axis (it reads
                ``Fz = -force_n``); a 3-vector is a force and a 6-vector a wrench in the
                tool frame.
            duration_s: How long the load lasts, virtual seconds from now.

        Raises:
            InputError: On a wrong shape, a non-finite value or a negative duration.
        """
        values = np.atleast_1d(np.asarray(force_n, dtype=float)).reshape(-1)
        if values.size == 1:
            wrench = np.array([0.0, 0.0, -values[0], 0.0, 0.0, 0.0])
        elif values.size == 3:
            wrench = np.concatenate([values, np.zeros(3)])
        elif values.size == 6:
            wrench = values.copy()
        else:
            raise InputError(f"inject_force: expected 1, 3 or 6 values, got {values.size}")
        if not np.all(np.isfinite(wrench)) or not (math.isfinite(duration_s) and duration_s >= 0):
            raise InputError("inject_force: force and duration must be finite, duration >= 0")
        self._injected = wrench
        self._injected_until = self._clock.now() + duration_s

    def sensor_wrench(self) -> FloatArray:
        """One sensor reading: the true wrench plus seeded Gaussian force noise, then what
        the sensor adds (:attr:`sensor_reading`: payload, offset, drift, torque noise)."""
        w = self.wrench
        if self._noise > 0.0:
            w[:3] += self._next_noise()
        return w if self.sensor_reading is None else self.sensor_reading(w)

    def _next_noise(self) -> FloatArray:
        # Drawn in blocks: the generator's stream is the same, draw by draw, whether it
        # is asked for 3 values at a time or for NOISE_BLOCK rows of 3 at once.
        if self._noise_row >= len(self._noise_block):
            self._noise_block = self._rng.normal(0.0, self._noise, (NOISE_BLOCK, 3))
            self._noise_row = 0
        row = self._noise_block[self._noise_row]
        self._noise_row += 1
        return row


def _rounded(value: float) -> float:
    return round(value, 4)


def free_set_mm(scene: Scene, peg: PegSpec) -> FloatArray | None:
    """The held peg's free set in its mates, as its drawings would give it.

    The positions of the plug's centre where it still seats in a mate
    (:func:`~bt_insert.sim.peg.free_set_in`, from the nominal outlines and features, not
    the contact model's rasters); with several mates, their points together, whose
    convex hull the verdict takes (a peg's frame is its mates' hole frame).

    Args:
        scene: The scene.
        peg: The held peg.

    Returns:
        ``(N, 2)`` points on the free set's edge in the peg frame, mm, or None for a
        decoy that mates nothing.
    """
    mates = scene.mating_holes(peg)
    if not mates:
        return None
    return np.vstack([free_set_in(peg, h.spec) for h in mates])


def start_pose(scene: Scene) -> FloatArray:
    """The simulated robot's initial pose: tool down, 300 mm above the plate centre.

    Args:
        scene: The scene.

    Returns:
        ``T_world_tool``.
    """
    x, y = scene.plate.T_world_plate[:2, 3]
    return geometry.tool_down_pose(float(x), float(y), scene.plate.top_z + START_HEIGHT_MM, 0.0)


def check_reachable(scene: Scene, config: Config) -> None:
    """Checks that the start pose and every hole of a scene lie inside ``motion.workspace``.

    A scene is input: a plate placed out of the arm's box is a mistake in the file or the
    configuration, reported before anything moves rather than as a refused motion later.

    Args:
        scene: The scene, its placement drawn.
        config: Full configuration (``motion.workspace``, ``insertion``).

    Raises:
        InputError: Naming the hole (or the start pose), the point and the box.
    """
    box = config.motion.workspace
    low, high = np.asarray(box.min_mm), np.asarray(box.max_mm)
    above = max(config.insertion.retract_height_mm, config.insertion.approach_height_mm)
    points = [("the start pose above the plate", start_pose(scene)[:3, 3])]
    for hole in scene.holes:
        x, y = (float(v) for v in hole.xy)
        points.append((f"hole {hole.name!r}", np.array([x, y, hole.top_z + above])))
        points.append((f"hole {hole.name!r}", np.array([x, y, hole.top_z - hole.spec.depth_mm])))
    for what, point in points:
        if np.all(point >= low) and np.all(point <= high):
            continue
        raise InputError(
            f"scene {scene.name!r} (sim.seed {scene.seed}): {what} needs the tool at "
            f"({point[0]:.1f}, {point[1]:.1f}, {point[2]:.1f}) mm, outside motion.workspace "
            f"min_mm {tuple(box.min_mm)} max_mm {tuple(box.max_mm)}; move the plate "
            "(plate.placement) or widen the workspace"
        )


def build_sim_cell(config: Config, *, connect_ft: FTConnector, scene: Scene | None = None) -> Cell:
    """Builds the lockstep simulated cell.

    Args:
        config: Full configuration (``cell``, ``sim``, ``safety`` sections are used).
        connect_ft: Opens the host side of the F/T bus (the real driver in
            :func:`bt_insert.factory.build_cell`).
        scene: A scene to use instead of loading ``config.sim.scene`` with ``config.sim.seed``.

    Returns:
        The cell, its force-torque sensor already streaming; ``cell.ground_truth`` is a
        :class:`SimGroundTruth`. Call :meth:`Cell.close` when done.

    Raises:
        InputError: If the scene cannot be loaded, has no peg named ``config.sim.peg``, or
            lies outside ``motion.workspace``.
        DeviceError: If the virtual CAN bus or the sensor start-up fails.
    """
    from bt_insert.sim.camera import PegCamera, SimCamera
    from bt_insert.sim.rft_device import SimulatedRFT

    sim = config.sim
    if scene is None:
        scene = load_scene(sim.scene, seed=sim.seed)
    check_reachable(scene, config)
    peg = scene.peg(sim.peg)
    clock = VirtualClock()
    cycle = config.cell.cycle_time_s
    errors = draw_cell_errors(sim, cycle)
    robot = SimRobot(
        cycle,
        start_pose(scene),
        max_step_mm=sim.robot_max_step_mm,
        record=sim.record_trajectory,
        positioning=None if errors.model.is_ideal else errors.positioning,
    )
    grasp = errors.grasp
    contact = ContactModel(
        scene,
        peg,
        stiffness_n_per_mm=sim.contact_stiffness_n_per_mm,
        lateral_stiffness_n_per_mm=sim.lateral_stiffness_n_per_mm,
        yaw_stiffness_nm_per_rad=sim.yaw_stiffness_nm_per_rad,
        tilt_stiffness_nm_per_rad=sim.tilt_stiffness_nm_per_rad,
        friction=sim.friction_coefficient,
        grasp_offset_mm=grasp.offset_mm,
        grasp_yaw_rad=grasp.yaw_rad,
        grasp_tilt_rad=grasp.tilt_rad,
    )
    truth = SimGroundTruth(scene, peg, contact, clock, sim.force_noise_n, sim.seed, errors=errors)
    T_tool_sensor = np.asarray(config.cell.ft.T_tool_sensor, dtype=float)
    if not (errors.ft.is_ideal and np.allclose(T_tool_sensor, np.eye(4))):
        truth.sensor_reading = errors.ft.reader(T_tool_sensor, robot.true_pose, clock)
    contact.update(robot.true_pose())
    injector: FaultInjector | None = None
    monitor: SafetyMonitor | None = None
    if sim.faults.active:
        seed = sim.seed if sim.faults.seed is None else sim.faults.seed
        injector = truth.faults = FaultInjector(sim.faults, seed, clock)
        monitor = truth.monitor = SafetyMonitor(
            cycle, config.safety.max_force_n, config.motion.max_jerk_mm_s3
        )

    T_tool_camera = config.cell.hand_eye
    camera = SimCamera(
        scene,
        robot,
        T_tool_camera,
        CameraIntrinsics.d435_1280x720(),
        clock,
        errors.noise,
        sim.seed,
        true_T_tool_camera=T_tool_camera @ errors.hand_eye,
        true_tool_pose=robot.true_pose,
        calibration=errors.camera_calibration,
    )
    wrist_camera = camera if injector is None else injector.camera(camera)
    peg_camera = PegCamera(
        peg,
        clock,
        errors.noise,
        sim.seed,
        grasp=grasp,
        calibration_error=errors.peg_camera,
        calibration=errors.peg_camera_calibration,
    )

    # A channel of its own per cell, so cells built side by side never hear each other.
    channel = f"{config.cell.ft.channel or 'bt_insert_ft'}-{os.getpid()}-{next(_channel_numbers)}"
    ft_config = config.cell.ft.model_copy(
        update={"interface": sim.ft_bus, "channel": channel, "rate_hz": sim.ft_rate_hz}
    )
    device_bus: can.BusABC = can.Bus(interface=sim.ft_bus, channel=channel)
    wrench_source = truth.sensor_wrench
    faulty_bus: FaultyDeviceBus | None = None
    if injector is not None:
        device_bus = faulty_bus = injector.device_bus(
            device_bus, ft_config.data_ids, ft_config.host_id
        )
        wrench_source = injector.wrench_source(wrench_source, ft_config.model)
    closers: list[Callable[[], None]] = [device_bus.shutdown]
    try:
        device = SimulatedRFT(
            device_bus,
            wrench_source,
            model=ft_config.model,
            host_id=ft_config.host_id,
            data_ids=ft_config.data_ids,
            seed=sim.seed,
        )
        sensor = connect_ft(
            ft_config, clock, config.safety.stale_periods, lambda: device.step(clock.now())
        )
        closers.append(sensor.close)
        sensor.start()
    except BaseException:
        while closers:
            closers.pop()()
        raise
    host_sensor = sensor if injector is None else injector.sensor(sensor)

    steps_per_second = 1.0 / cycle

    def advance(dt: float) -> None:
        cycles = round(dt * steps_per_second)
        if not math.isfinite(dt) or cycles < 0 or abs(cycles * cycle - dt) > 1e-6 * max(1.0, dt):
            raise ValueError(f"advance: dt={dt} s is not a whole number of {cycle} s cycles")
        for _ in range(cycles):
            now = clock.advance(cycle)
            robot.step(now)
            contact.update(robot.true_pose())
            if monitor is not None:
                monitor.observe(truth.wrench, robot.read_pose()[:3, 3])
            if faulty_bus is not None:
                faulty_bus.step()
            device.step(now)
            host_sensor.poll()

    return Cell(
        robot=robot,
        camera=wrist_camera,
        ft_sensor=host_sensor,
        clock=clock,
        T_tool_camera=T_tool_camera,
        peg_camera=peg_camera,
        peg_seated_depth_mm=peg.seated_depth_mm,
        peg_free_set_mm=free_set_mm(scene, peg),
        advance=advance,
        ground_truth=truth,
        closers=closers,
        service_faults=injector,
    )
