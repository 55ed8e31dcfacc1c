"""The simulated cell's error model: presets, draws, and every error reaching the true
poses (render, contact) while the cell reports the believed ones; the error budget."""

from __future__ import annotations

import math
from dataclasses import asdict, replace
from typing import Any

import numpy as np
import pytest

from bt_insert.cell import Cell, GroundTruth
from bt_insert.config import Config, with_overrides
from bt_insert.errors import ConfigError
from bt_insert.factory import build_cell
from bt_insert.geometry import tool_down_pose
from bt_insert.perception.localisation import detect_holes
from bt_insert.perception.segmentation import ClassicalSegmenter
from bt_insert.records import AttemptRecord, EpisodeBelief, InHandEstimate
from bt_insert.sim.camera import SimCamera
from bt_insert.sim.contact import ContactModel
from bt_insert.sim.errors import ErrorModel, PositioningError, draw_cell_errors, noise_profile
from bt_insert.sim.peg import peg_for
from bt_insert.sim.robot import SimRobot
from bt_insert.sim.scene_file import load_scene


def config(**overrides: Any) -> Config:
    """Keys use ``__`` for dots."""
    return with_overrides(
        Config(), {key.replace("__", "."): value for key, value in overrides.items()}
    )


def test_presets_load_and_ideal_draws_no_error() -> None:
    ideal = draw_cell_errors(config(sim__preset="ideal").sim, 0.0035)
    assert ideal.model.is_ideal and ideal.noise.is_clean
    np.testing.assert_array_equal(ideal.hand_eye, np.eye(4))
    np.testing.assert_array_equal(ideal.peg_camera, np.eye(4))
    assert asdict(ideal.grasp) == {"offset_mm": (0.0, 0.0), "yaw_rad": 0.0, "tilt_rad": (0.0, 0.0)}
    assert ideal.camera_calibration.is_ideal and ideal.peg_camera_calibration.is_ideal
    pose = tool_down_pose(400.0, -30.0, 120.0, 0.7)
    np.testing.assert_array_equal(ideal.positioning.true_pose(pose), pose)
    realistic, harsh = ErrorModel.preset("realistic"), ErrorModel.preset("harsh")
    assert realistic.hand_eye_mm == 1.5 and realistic.hand_eye_deg == 0.25
    assert realistic.grasp_offset_mm == 0.5 and realistic.grasp_yaw_deg == 1.0
    assert realistic.grasp_tilt_deg == 0.5
    # The payload is the cell's, not an error: harsh doubles everything else.
    assert harsh == replace(
        realistic.scaled(2.0),
        ft_payload_kg=realistic.ft_payload_kg,
        ft_payload_cog_mm=realistic.ft_payload_cog_mm,
    )
    assert noise_profile(config().sim).name == "realistic"  # the default preset
    assert noise_profile(config(sim__preset="harsh").sim).disparity_sigma_px == pytest.approx(0.16)


def test_error_overrides_replace_the_preset_values() -> None:
    sim = config(sim__errors__hand_eye_mm=0.4, sim__errors__depth_scale=0.0).sim
    model = ErrorModel.from_config(sim)
    assert model.hand_eye_mm == 0.4
    assert model.hand_eye_deg == ErrorModel.preset("realistic").hand_eye_deg
    assert noise_profile(sim).depth_scale_sigma == 0.0
    ideal_but_noisy = config(sim__preset="ideal", sim__noise="realistic").sim
    assert noise_profile(ideal_but_noisy).name == "realistic"
    assert ErrorModel.from_config(ideal_but_noisy).is_ideal


def test_bad_preset_and_error_values_name_the_key() -> None:
    with pytest.raises(ConfigError, match=r"sim\.preset"):
        config(sim__preset="brutal")
    with pytest.raises(ConfigError, match=r"sim\.errors\.hand_eye_mm"):
        config(sim__errors__hand_eye_mm=-1.0)


def test_session_errors_follow_the_session_seed_and_grasps_the_episode() -> None:
    a = draw_cell_errors(config(sim__seed=1, sim__errors__session_seed=7).sim, 0.0035)
    b = draw_cell_errors(config(sim__seed=2, sim__errors__session_seed=7).sim, 0.0035)
    c = draw_cell_errors(config(sim__seed=1).sim, 0.0035)
    np.testing.assert_array_equal(a.hand_eye, b.hand_eye)
    np.testing.assert_array_equal(a.peg_camera, b.peg_camera)
    assert a.camera_calibration == b.camera_calibration
    assert a.grasp != b.grasp
    assert a.grasp == c.grasp and not np.array_equal(a.hand_eye, c.hand_eye)
    # Another peg in the same session (a placement of eval e2e) is grasped anew.
    d = draw_cell_errors(config(sim__seed=1, sim__peg="usb-c").sim, 0.0035)
    np.testing.assert_array_equal(c.hand_eye, d.hand_eye)
    assert c.grasp != d.grasp


def test_drawn_sizes_match_the_model() -> None:
    draws = [draw_cell_errors(config(sim__seed=s).sim, 0.0035) for s in range(400)]
    hand_eye = np.array([d.hand_eye[:3, 3] for d in draws])
    offsets = np.array([d.grasp.offset_mm for d in draws])
    yaws = np.degrees([d.grasp.yaw_rad for d in draws])
    scales = np.array([d.camera_calibration.depth_scale for d in draws])
    assert hand_eye.std(axis=0) == pytest.approx([1.5] * 3, rel=0.15)
    assert offsets.std(axis=0) == pytest.approx([0.5, 0.5], rel=0.15)
    assert yaws.std() == pytest.approx(1.0, rel=0.15)
    assert (scales - 1.0).std() == pytest.approx(0.005, rel=0.15)


def _cube_poses(rng: np.random.Generator, n: int) -> list[Any]:
    """Tool-down poses at any yaw in front of the arm, where the cell works."""
    return [
        tool_down_pose(*rng.uniform([200, -200, 50], [500, 200, 450]), rng.uniform(-3.1, 3.1))
        for _ in range(n)
    ]


def _arm(seed: int, tcp_mm: float = 0.05) -> PositioningError:
    """A realistic arm's error, session ``seed``."""
    rng = np.random.default_rng(seed)
    return PositioningError(0.6, 0.02, tcp_mm, 0.02, rng, np.random.default_rng(4), 0.0035)


def _rms(arm: PositioningError, poses: list[Any]) -> tuple[float, float]:
    """RMS of the translation (mm) and rotation (deg) errors over the poses."""
    errors = [arm.field(T) for T in poses]
    mm = math.sqrt(np.mean([np.sum(dp**2) for dp, _ in errors]))
    rad = math.sqrt(np.mean([np.sum(dr**2) for _, dr in errors]))
    return mm, math.degrees(rad)


def test_the_positioning_error_has_the_configured_size() -> None:
    poses = _cube_poses(np.random.default_rng(3), 200)
    for seed in range(5):
        rms_mm, rms_deg = _rms(_arm(seed, tcp_mm=0.0), poses)
        assert rms_mm == pytest.approx(0.6, rel=0.05) and rms_deg == pytest.approx(0.02, rel=0.05)
    # The TCP offset is drawn at its RMS per session and adds to the arm's.
    tcp = np.array([_arm(seed).joint_errors.tcp for seed in range(300)])
    assert math.sqrt(np.mean(np.sum(tcp**2, axis=1))) == pytest.approx(0.05, rel=0.1)

    def sized(mm: float, deg: float) -> PositioningError:
        return PositioningError(mm, deg, 0.0, 0.0, *map(np.random.default_rng, (1, 2)), 0.0035)

    assert _rms(sized(0.0, 0.0), poses) == (0.0, 0.0)
    assert _rms(sized(0.6, 0.0), poses)[1] == 0.0
    # Joint rotations move the tool too (this draw's 0.1 deg by 0.46 mm): asked for them
    # and no translation, the arm gets the least its link errors can leave against them.
    rms_mm, rms_deg = _rms(sized(0.0, 0.1), poses)
    assert rms_deg == pytest.approx(0.1, rel=0.05) and 0.1 < rms_mm < 0.4


def test_a_yaw_change_on_the_spot_moves_the_tool_by_the_tcp_error_only() -> None:
    rng = np.random.default_rng(5)
    moved = []
    for seed in range(40):
        arm = _arm(seed)
        bound = 2.0 * float(np.hypot(*arm.joint_errors.tcp[:2]))
        rigid = _arm(seed, tcp_mm=0.0)
        for T in _cube_poses(rng, 10):
            x, y, z = T[:3, 3]
            turned = tool_down_pose(x, y, z, rng.uniform(-3.1, 3.1))
            step = np.linalg.norm(arm.static_pose(turned)[:3, 3] - arm.static_pose(T)[:3, 3])
            # A J6 turn swings the TCP offset about the flange axis and moves nothing else.
            assert step <= bound + 1e-9
            np.testing.assert_allclose(rigid.field(turned)[0], rigid.field(T)[0], atol=1e-9)
            moved.append(step)
    # A calibrated TCP (0.05 mm RMS): tens of microns, where a J1-J3 move costs the accuracy.
    assert np.median(moved) < 0.06 and np.percentile(moved, 95) < 0.2


def test_the_positioning_error_is_smooth_and_changes_with_a_large_move() -> None:
    rng = np.random.default_rng(6)
    near_steps, far_changes = [], []
    for seed in range(10):
        arm = _arm(seed)
        poses = _cube_poses(rng, 40)
        for a, b in zip(poses[::2], poses[1::2], strict=True):
            nudged = a.copy()
            nudged[:3, 3] += rng.normal(0.0, 1.0, 3)  # about a millimetre and a half
            near_steps.append(np.linalg.norm(arm.field(nudged)[0] - arm.field(a)[0]))
            if np.linalg.norm(a[:3, 3] - b[:3, 3]) > 250.0:
                far_changes.append(np.linalg.norm(arm.field(a)[0] - arm.field(b)[0]))
    assert max(near_steps) < 0.01
    # Across the cube the joints turn by tens of degrees and so do the link errors.
    rms_change = math.sqrt(np.mean(np.square(far_changes)))
    assert len(far_changes) > 30 and 0.3 < rms_change < 1.2


def test_the_positioning_error_is_fixed_by_its_seed() -> None:
    T = tool_down_pose(400.0, 20.0, 90.0, 0.4)
    np.testing.assert_array_equal(_arm(7).static_pose(T), _arm(7).static_pose(T))
    assert not np.array_equal(_arm(7).static_pose(T), _arm(8).static_pose(T))
    sim = config(sim__seed=3).sim
    first, again = draw_cell_errors(sim, 0.0035), draw_cell_errors(sim, 0.0035)
    assert first.positioning.joint_errors == again.positioning.joint_errors
    # The arm is the session's: another peg (another episode) on the same cell shares it.
    other_peg = draw_cell_errors(config(sim__seed=3, sim__peg="usb-c").sim, 0.0035)
    assert other_peg.positioning.joint_errors == first.positioning.joint_errors


def test_the_tcp_error_has_a_knob_and_preset_values() -> None:
    assert ErrorModel.preset("realistic").robot_tcp_mm == 0.05
    assert ErrorModel.preset("harsh").robot_tcp_mm == pytest.approx(0.1)
    assert ErrorModel.preset("ideal").robot_tcp_mm == 0.0
    sim = config(sim__errors__robot_tcp_mm=0.0).sim
    assert ErrorModel.from_config(sim).robot_tcp_mm == 0.0
    assert draw_cell_errors(sim, 0.0035).positioning.joint_errors.tcp == (0.0, 0.0, 0.0)
    with pytest.raises(ConfigError, match=r"sim\.errors\.robot_tcp_mm"):
        config(sim__errors__robot_tcp_mm=-0.1)


def test_the_repeatability_drift_stays_in_its_band() -> None:
    arm = _arm(3)
    T = tool_down_pose(400.0, 0.0, 100.0, 0.3)
    drift = []
    for _ in range(20_000):
        arm.step()
        drift.append(arm.true_pose(T)[:3, 3] - arm.static_pose(T)[:3, 3])
    # +-0.02 mm read as 3 sigma.
    assert np.abs(drift).max() < 0.03 and 0.003 < np.std(drift) < 0.012


def _localisation_errors(cell: Cell) -> list[float]:
    """Distance of every detected hole from the true one, from the start pose's view."""
    frame = cell.camera.capture()
    detection = Config().detection
    candidates = detect_holes(frame, ClassicalSegmenter(detection), detection)
    holes = cell.ground_truth.scene.holes
    out = []
    for candidate in candidates:
        out.append(min(float(np.hypot(*(candidate.centroid_world[:2] - h.xy))) for h in holes))
    return out


@pytest.mark.episode
def test_an_injected_calibration_error_reaches_perception() -> None:
    medians = []
    for mm, deg in ((0.0, 0.0), (1.5, 0.25), (3.0, 0.5)):
        per_seed = []
        for seed in range(3):
            cell = build_cell(
                config(
                    sim__preset="ideal",
                    sim__seed=seed,
                    sim__errors__hand_eye_mm=mm,
                    sim__errors__hand_eye_deg=deg,
                )
            )
            try:
                assert isinstance(cell.camera, SimCamera)
                per_seed.append(float(np.median(_localisation_errors(cell))))
                # The camera renders from the true hand-eye; the frame reports the calibrated one.
                true_pose = cell.camera.last_true_pose
                assert true_pose is not None
                believed = cell.robot.read_pose() @ cell.T_tool_camera
                np.testing.assert_allclose(
                    true_pose, believed @ cell.ground_truth.errors.hand_eye, atol=1e-9
                )
            finally:
                cell.close()
        medians.append(float(np.mean(per_seed)))
    assert medians[0] < 0.4
    assert medians[0] < medians[1] < medians[2]
    assert medians[2] > 1.5


def test_the_robot_positioning_error_reaches_contact_and_render() -> None:
    cell = build_cell(config(sim__preset="ideal", sim__errors__robot_accuracy_mm=1.0, sim__seed=5))
    try:
        robot = cell.robot
        assert isinstance(robot, SimRobot) and cell.advance is not None
        believed, true = robot.read_pose(), robot.true_pose()
        offset = float(np.linalg.norm(true[:3, 3] - believed[:3, 3]))
        assert 0.05 < offset < 3.0
        cell.advance(robot.cycle_time)
        contact: ContactModel = cell.ground_truth.contact
        assert cell.ground_truth.state.peg_pose == contact.peg_pose(robot.true_pose())
        assert cell.ground_truth.state.peg_pose != contact.peg_pose(robot.read_pose())
        frame = cell.camera.capture()
        assert isinstance(cell.camera, SimCamera)
        np.testing.assert_allclose(frame.T_world_camera, robot.read_pose() @ cell.T_tool_camera)
        np.testing.assert_allclose(
            cell.camera.last_true_pose, robot.true_pose() @ cell.T_tool_camera, atol=1e-9
        )
    finally:
        cell.close()


def test_the_grasp_error_reaches_contact_and_the_peg_camera() -> None:
    cell = build_cell(config(sim__seed=11))  # realistic
    try:
        truth = cell.ground_truth
        grasp = truth.errors.grasp
        assert grasp.offset_mm != (0.0, 0.0) and grasp.yaw_rad != 0.0 and grasp.tilt_deg > 0.0
        contact: ContactModel = truth.contact
        np.testing.assert_array_equal(contact.grasp_offset, grasp.offset_mm)
        assert contact.grasp_yaw == grasp.yaw_rad and contact.grasp_tilt == grasp.tilt_rad
        assert cell.peg_camera is not None and cell.peg_camera.grasp == grasp
    finally:
        cell.close()


def test_a_tilted_peg_rests_on_its_lowest_corner() -> None:
    scene = load_scene("nuc-backpanel", seed=0)
    peg = peg_for(scene.hole("hdmi").spec)
    plate = scene.plate
    # A spot of bare plate 20 mm beside the plate centre line, between two holes.
    x, y = plate.T_world_plate[:2, 3] + plate.T_world_plate[:2, 1] * 20.0
    pose = tool_down_pose(float(x), float(y), plate.top_z - 0.5, 0.0)
    flat = ContactModel(scene, peg).update(pose)
    tilt = 0.01
    tilted = ContactModel(scene, peg, grasp_tilt_rad=(tilt, 0.0)).update(pose)
    # Turning about x lowers the face's -y edge by tilt * (its distance from the axis).
    lowest = float(-peg.footprint[0][:, 1].min()) * tilt
    assert tilted.rest_z - flat.rest_z == pytest.approx(lowest, rel=0.1)


def _believed(truth: Any, dx: float, dyaw_deg: float, in_hand: InHandEstimate | None) -> Any:
    hole = truth.peg_hole
    x, y = hole.xy
    record = AttemptRecord(
        hole_rank=0,
        hole_index=0,
        yaw_rank=0,
        world_yaw=hole.yaw,
        target_xyz=(float(x) + dx, float(y), hole.top_z),
        peg_yaw=hole.yaw + math.radians(dyaw_deg),
        tool_xyz=(float(x) + dx, float(y), hole.top_z + 3.0),
        outcome="inserted",
        spiral_radius_mm=0.7,
    )
    return EpisodeBelief(attempts=(record,), hole_centres=((x, y, hole.top_z),), in_hand=in_hand)


def test_the_error_budget_compares_the_belief_with_the_truth() -> None:
    cell = build_cell(config(sim__preset="ideal", sim__peg="usb-a"))
    try:
        truth = cell.ground_truth
        assert isinstance(truth, GroundTruth)
        # The real USB-A plug's shell sits off the tool centre line: the true silhouette
        # centre is its footprint centroid, the estimate is 0.5 mm from it.
        cx, cy = (float(v) for v in truth.peg.footprint_centroid)
        estimate = InHandEstimate((cx + 0.3, cy - 0.4), math.radians(0.5), True, 500)
        budget = truth.error_budget(_believed(truth, 0.8, 2.0, estimate))
        assert budget["hole"] == "usb-a"
        assert budget["localisation_error_mm"] == pytest.approx(0.8, abs=0.01)
        assert budget["yaw_error_deg"] == pytest.approx(2.0, abs=1e-3)
        assert budget["in_hand_offset_error_mm"] == pytest.approx(0.5, abs=0.01)
        assert budget["in_hand_yaw_error_deg"] == pytest.approx(0.5, abs=1e-3)
        assert budget["insertion_offset_mm"] == pytest.approx(0.8, abs=1e-3)
        assert budget["insertion_yaw_error_deg"] == pytest.approx(0.0, abs=1e-6)
        assert budget["spiral_radius_mm"] == 0.7
        # The forces come from the attempt record (none were read in this hand-made one).
        assert budget["peak_force_n"] == 0.0 and budget["seating_force_n"] is None
        empty = truth.error_budget(EpisodeBelief((), (), None))
        assert empty["hole"] is None and empty["localisation_error_mm"] is None
    finally:
        cell.close()


def test_a_grasp_error_shows_in_the_insertion_offset() -> None:
    cell = build_cell(
        config(sim__preset="ideal", sim__peg="usb-a", sim__peg_grasp_offset_mm=[0.6, 0.0])
    )
    try:
        # The tool aimed at the hole, the peg 0.6 mm off it; a correction would cancel it.
        budget = cell.ground_truth.error_budget(_believed(cell.ground_truth, 0.0, 0.0, None))
        assert budget["insertion_offset_mm"] == pytest.approx(0.6, abs=1e-3)
        assert budget["in_hand_offset_error_mm"] is None
    finally:
        cell.close()


def test_the_command_line_selects_the_preset_and_the_sensor() -> None:
    from bt_insert.cli import build_parser
    from bt_insert.cli.run import load_run_config

    default = load_run_config(build_parser().parse_args(["run"]))
    assert default.sim.preset == "realistic" and default.sim.noise is None
    chosen = load_run_config(
        build_parser().parse_args(["run", "--preset", "harsh", "--noise", "none"])
    )
    assert chosen.sim.preset == "harsh" and chosen.sim.noise == "none"
    e2e = build_parser().parse_args(["eval", "e2e", "--preset", "ideal"])
    assert e2e.preset == "ideal"
