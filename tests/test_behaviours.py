"""Each behaviour ticked on its own against the simulated cell: success, failure, preemption.

The cell, the canned perception and the tick helpers come from the ``bt_insert.testing``
plugin (the suite's conftest points it at the three-hole plate).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import cv2
import numpy as np
import py_trees
import pytest
from py_trees.common import Status
from three_holes import three_holes_config

from bt_insert import blackboard
from bt_insert.behaviours.base import ContextBehaviour, MotionBehaviour
from bt_insert.behaviours.context import Context
from bt_insert.behaviours.insertion import (
    Approach,
    Contact,
    MoveBeside,
    Retract,
    Seat,
    Spiral,
    TouchPlate,
    VerifyInserted,
)
from bt_insert.behaviours.matching import EstimateYaw, RankHoles
from bt_insert.behaviours.perception import CaptureViews, DetectHoles, MoveToOverview
from bt_insert.behaviours.safety import ForceGuard
from bt_insert.errors import DeviceError
from bt_insert.geometry import angle_difference
from bt_insert.records import InHandEstimate, YawHypothesis
from bt_insert.testing import (
    PerceptionResult,
    blackboard_values,
    settle,
    simulated_context,
    tick_times,
    tick_until_done,
)
from bt_insert.trees.insertion import guarded


def test_move_to_overview_succeeds(sim_context: Context) -> None:
    behaviour = MoveToOverview()
    tick_until_done(behaviour, sim_context)
    assert behaviour.status == Status.SUCCESS
    camera = sim_context.cell.robot.read_pose() @ sim_context.cell.T_tool_camera
    overview_height = sim_context.config.detection.overview_height_mm
    assert camera[2, 3] == pytest.approx(overview_height, abs=0.1)


def test_preempted_motion_brakes_to_rest_without_a_jump(sim_context: Context) -> None:
    loop = sim_context.loop
    behaviour = MoveToOverview()
    tree = py_trees.trees.BehaviourTree(behaviour)
    tree.setup(context=sim_context)
    tick_times(tree, sim_context, 8)
    assert behaviour.status == Status.RUNNING and loop.moving
    previous = loop.commanded.position.copy()
    behaviour.stop(Status.INVALID)
    assert "preempted" in behaviour.feedback_message
    steps = []
    for _ in range(2000):
        loop.step(1)
        position = loop.commanded.position.copy()
        steps.append(np.linalg.norm(position - previous))
        previous = position
        if not loop.moving:
            break
    assert not loop.moving
    cycle_mm = sim_context.config.motion.max_velocity_mm_s * loop.cycle_time
    assert max(steps) <= cycle_mm * 1.01
    assert all(b <= a + 1e-6 for a, b in itertools.pairwise(steps[5:]))


def test_detect_holes_finds_every_hole_and_fails_over_an_empty_table() -> None:
    with simulated_context(three_holes_config()) as context:
        tick_until_done(MoveToOverview(), context)
        detect = DetectHoles()
        tick_until_done(detect, context)
        assert detect.status == Status.SUCCESS
        assert len(blackboard.read_value("candidates")) == 3
    py_trees.blackboard.Blackboard.clear()
    with simulated_context(three_holes_config(detection__overview_xy_mm=[0.0, 400.0])) as empty:
        tick_until_done(MoveToOverview(), empty)
        detect = DetectHoles()
        tick_until_done(detect, empty)
        assert detect.status == Status.FAILURE
        assert "no hole candidates" in detect.feedback_message


def test_perception_ranks_the_mating_hole_first(sim_perception: PerceptionResult) -> None:
    assert sim_perception.hole_ranking[0] == sim_perception.candidate_index("hdmi")
    assert len(sim_perception.hole_views) == 3
    assert sim_perception.peg_views.cross.mm_per_px is not None


def test_rank_holes_fails_without_views(
    sim_context: Context, sim_perception: PerceptionResult
) -> None:
    with blackboard_values(**sim_perception.values("peg_views"), hole_views=[]):
        behaviour = RankHoles()
        tick_until_done(behaviour, sim_context)
        assert behaviour.status == Status.FAILURE
        assert "no hole views" in behaviour.feedback_message


YAW_INPUTS = ("candidates", "peg_views", "hole_views", "hole_ranking")


def test_estimate_yaw_matches_the_true_hole_yaw(
    sim_perception: PerceptionResult, sim_context: Context
) -> None:
    with blackboard_values(**sim_perception.values(*YAW_INPUTS)):
        behaviour = EstimateYaw(0)
        tick_until_done(behaviour, sim_context)
        assert behaviour.status == Status.SUCCESS
        best = blackboard.read_value("yaw_hypotheses")[0][0]
    truth = sim_context.cell.ground_truth.scene.hole("hdmi")
    assert abs(math.degrees(angle_difference(best.world_yaw, truth.yaw))) < 4.0


def test_estimate_yaw_fails_for_a_rank_beyond_the_candidates(
    sim_perception: PerceptionResult, sim_context: Context
) -> None:
    with blackboard_values(**sim_perception.values(*YAW_INPUTS)):
        behaviour = EstimateYaw(5)
        tick_until_done(behaviour, sim_context)
        assert behaviour.status == Status.FAILURE
        assert "no hole of rank 6" in behaviour.feedback_message


def _attempt_inputs(
    context: Context, perception: PerceptionResult, yaw_offset: float = 0.0
) -> dict[str, object]:
    """The blackboard an attempt at the best hole reads, with a yaw hypothesis off the truth."""
    truth = context.cell.ground_truth.scene.hole("hdmi")
    hypothesis = YawHypothesis(0, 0.0, truth.yaw + yaw_offset, True, 0.9)
    return {**perception.values("candidates", "hole_ranking"), "yaw_hypotheses": {0: [hypothesis]}}


def _attempt() -> py_trees.composites.Sequence:
    return py_trees.composites.Sequence(
        "Attempt",
        memory=True,
        children=[Retract(), Approach(0, 0), Contact(), Spiral(), Seat(), VerifyInserted()],
    )


def _touch_then_attempt() -> py_trees.composites.Sequence:
    touch = py_trees.composites.Sequence(
        "Touch", memory=True, children=[Retract(), MoveBeside(0), TouchPlate(0)]
    )
    return py_trees.composites.Sequence("Hole", memory=True, children=[touch, _attempt()])


def test_attempt_inserts_the_peg(sim_perception: PerceptionResult, sim_context: Context) -> None:
    # As in the tree, the plate is touched beside the hole first: depths are judged from it.
    with blackboard_values(**_attempt_inputs(sim_context, sim_perception)):
        root = _touch_then_attempt()
        tick_until_done(root, sim_context)
        assert root.status == Status.SUCCESS, [
            c.feedback_message for c in root.children[1].children
        ]
        assert sim_context.cell.ground_truth.inserted_hole.name == "hdmi"
        record = blackboard.read_value("attempts")[-1]
        assert record.outcome == "inserted" and blackboard.read_value("inserted") is True
        assert record.contact_height_mm is not None and record.spiral_turns is not None
        # The verdict is recorded with what it measured: the play against what a mate allows,
        # and how far from the approach the peg went in (within the spiral's reach).
        assert record.fit_verdict and record.fit_verdict.startswith("held by walls")
        assert record.fit_max_play_mm is not None and record.fit_play_mm is not None
        assert record.fit_axes_deg == (0.0, 90.0, 45.0, 135.0)
        assert all(
            p is not None and p <= limit
            for p, limit in zip(record.fit_play_mm, record.fit_max_play_mm, strict=True)
        )
        spiral = sim_context.config.insertion.spiral.max_radius_mm
        assert record.entry_offset_mm is not None and record.entry_offset_mm <= spiral + 1.0


def test_attempt_at_a_wrong_yaw_fails_in_contact_or_spiral(
    sim_perception: PerceptionResult, sim_context: Context
) -> None:
    with blackboard_values(**_attempt_inputs(sim_context, sim_perception, math.pi / 2)):
        root = _attempt()
        sim_context.config.insertion.spiral.turns = 2.0  # a short search keeps the test fast
        tick_until_done(root, sim_context)
        assert root.status == Status.FAILURE
        record = blackboard.read_value("attempts")[-1]
        assert record.outcome in ("contact", "spiral")
        assert sim_context.cell.ground_truth.inserted_hole is None


def test_preempted_spiral_stops_the_robot(
    sim_perception: PerceptionResult, sim_context: Context
) -> None:
    loop = sim_context.loop
    with blackboard_values(**_attempt_inputs(sim_context, sim_perception, math.pi / 2)):
        root = _attempt()
        tree = py_trees.trees.BehaviourTree(root)
        tree.setup(context=sim_context)
        spiral = root.children[3]
        for _ in range(5000):
            tick_times(tree, sim_context, 1)
            if spiral.status == Status.RUNNING and loop.commanded.velocity[:2].any():
                break
        assert spiral.status == Status.RUNNING
        root.stop(Status.INVALID)
    assert isinstance(spiral, MotionBehaviour) and spiral.handle is not None
    assert spiral.handle.status.name == "CANCELLED"
    settle(sim_context, max_cycles=500)


def test_force_guard_runs_while_safe_and_fails_on_overload(sim_context: Context) -> None:
    guard = ForceGuard()
    tree = py_trees.trees.BehaviourTree(guard)
    tree.setup(context=sim_context)
    tick_times(tree, sim_context, 3)
    assert guard.status == Status.RUNNING
    sim_context.cell.ground_truth.inject_force(40.0, 0.5)
    sim_context.loop.step(2)
    tree.tick()
    assert guard.status == Status.FAILURE
    assert "above safety.max_force_n" in guard.feedback_message
    assert "above safety.max_force_n" in blackboard.read_value("safety_fault")


class FailingCamera(ContextBehaviour):
    """A behaviour whose device fails on its first tick."""

    def update(self) -> Status:
        raise DeviceError("camera: no frame arrived within the timeout")


def test_force_guard_halts_the_work_after_a_device_fault(sim_context: Context) -> None:
    # Without the guard the selector would go on to its next child and move the arm.
    fallback = py_trees.composites.Selector(
        "Fallback", memory=True, children=[FailingCamera("Detect"), MoveToOverview()]
    )
    root = guarded("Insert", fallback)
    tree = py_trees.trees.BehaviourTree(root)
    tree.setup(context=sim_context)
    tick_times(tree, sim_context, 3)
    assert root.status == Status.FAILURE
    assert "device fault in Detect: camera: no frame arrived" in blackboard.read_value(
        "safety_fault"
    )
    settle(sim_context, max_cycles=500)
    assert not sim_context.loop.moving


def test_capture_views_preempted_cancels_its_move(
    sim_perception: PerceptionResult, sim_context: Context
) -> None:
    with blackboard_values(**sim_perception.values("candidates")):
        behaviour = CaptureViews()
        tree = py_trees.trees.BehaviourTree(behaviour)
        tree.setup(context=sim_context)
        tick_times(tree, sim_context, 5)
        assert behaviour.status == Status.RUNNING
        behaviour.stop(Status.INVALID)
    assert behaviour.handle is not None and behaviour.handle.status.name == "CANCELLED"


def test_capture_views_estimates_the_peg_in_hand(sim_perception: PerceptionResult) -> None:
    config = three_holes_config(sim__peg_grasp_offset_mm=[0.7, -0.3])
    with (
        simulated_context(config) as context,
        blackboard_values(**sim_perception.values("candidates")),
    ):
        behaviour = CaptureViews()
        tick_until_done(behaviour, context, max_ticks=40_000)
        assert behaviour.status == Status.SUCCESS, behaviour.feedback_message
        estimate = blackboard.read_value("in_hand")
        assert estimate is not None
        np.testing.assert_allclose(estimate.offset_mm, (0.7, -0.3), atol=0.1)
        assert "in hand" in behaviour.feedback_message


def test_capture_views_moves_at_transit_speed_clear_of_the_plate(
    sim_perception: PerceptionResult,
) -> None:
    """The views are taken 300 mm above the plate: their moves need not crawl."""
    ticks = {}
    for transit in (True, False):
        config = three_holes_config(motion__transit__enabled=transit)
        with (
            simulated_context(config) as context,
            blackboard_values(**sim_perception.values("candidates")),
        ):
            behaviour = CaptureViews()
            tree = tick_until_done(behaviour, context, max_ticks=40_000)
            assert behaviour.status == Status.SUCCESS, behaviour.feedback_message
            ticks[transit] = tree.count
    assert ticks[True] < 0.8 * ticks[False]


def test_peg_views_from_files_give_no_in_hand_estimate(
    sim_perception: PerceptionResult, tmp_path: Path
) -> None:
    image = np.full((64, 64, 3), 200, np.uint8)
    for name in ("cross.png", "angled.png"):
        cv2.imwrite(str(tmp_path / name), image)
    config = three_holes_config(
        views__peg__source="files",
        views__peg__cross_section=str(tmp_path / "cross.png"),
        views__peg__angled=str(tmp_path / "angled.png"),
    )
    with simulated_context(config) as context:
        with blackboard_values(**sim_perception.values("candidates")):
            behaviour = CaptureViews()
            tick_until_done(behaviour, context, max_ticks=40_000)
            assert behaviour.status == Status.SUCCESS
            assert blackboard.read_value("in_hand", default="unset") is None
            assert "no in-hand estimate" in behaviour.feedback_message
        with blackboard_values(**_attempt_inputs(context, sim_perception)):
            approach = Approach(0, 0)
            tick_until_done(approach, context)
            record = blackboard.read_value("attempts")[-1]
            assert record.in_hand_corrected is False
            assert record.tool_xyz[:2] == record.target_xyz[:2]


def test_approach_puts_the_peg_not_the_tool_over_the_hole(
    sim_perception: PerceptionResult, sim_context: Context
) -> None:
    estimate = InHandEstimate((0.9, -0.6), math.radians(2.0), True, 500)
    inputs = {**_attempt_inputs(sim_context, sim_perception), "in_hand": estimate}
    with blackboard_values(**inputs):
        approach = Approach(0, 0)
        tick_until_done(approach, sim_context)
        assert approach.status == Status.SUCCESS
        record = blackboard.read_value("attempts")[-1]
    assert record.in_hand_corrected
    pose = sim_context.cell.robot.read_pose()
    yaw = math.atan2(pose[1, 0], pose[0, 0])
    assert math.degrees(angle_difference(yaw, record.peg_yaw)) == pytest.approx(-2.0, abs=0.15)
    c, s = math.cos(yaw), math.sin(yaw)
    ox, oy = estimate.offset_mm
    peg = pose[:2, 3] + np.array([c * ox - s * oy, s * ox + c * oy])
    np.testing.assert_allclose(peg, record.target_xyz[:2], atol=0.1)


def _shifted_candidates(perception: PerceptionResult, dz_mm: float) -> list[object]:
    """The detected holes with their plate height off by ``dz_mm`` (a depth-scale error)."""
    return [
        dataclasses.replace(c, centroid_world=np.add(c.centroid_world, (0.0, 0.0, dz_mm)))
        for c in perception.candidates
    ]


@pytest.mark.parametrize("dz_mm", [-7.0, 7.0])
def test_touching_the_plate_replaces_a_perceived_height_several_mm_off(
    sim_perception: PerceptionResult, sim_context: Context, dz_mm: float
) -> None:
    # 7 mm is over two sigmas of the realistic preset's plate-height error: a position
    # move to 3 mm above that belief would drive into the plate (dz < 0) or let a peg
    # resting on it pass as entered (dz > 0).
    inputs = _attempt_inputs(sim_context, sim_perception)
    inputs["candidates"] = _shifted_candidates(sim_perception, dz_mm)
    plate_z = sim_context.cell.ground_truth.scene.plate.top_z
    with blackboard_values(**inputs):
        root = _touch_then_attempt()
        tick_until_done(root, sim_context)
        assert root.status == Status.SUCCESS, [c.feedback_message for c in root.children]
        index = int(inputs["hole_ranking"][0])
        touched = blackboard.read_value("plate_heights")[index]
        # The arm's positioning and the grasp tilt leave well under a millimetre.
        assert abs(touched - plate_z) < 1.0, (touched, plate_z)
        record = blackboard.read_value("attempts")[-1]
        assert record.outcome == "inserted"
        assert abs(record.target_xyz[2] - touched) < 1e-9
        assert sim_context.cell.ground_truth.inserted_hole.name == "hdmi"
        assert record.peak_force_n < sim_context.config.safety.max_force_n


@pytest.mark.parametrize("dz_mm", [-7.0, 7.0])
def test_without_a_touch_the_descent_finds_the_plate_by_force_and_claims_nothing_unseen(
    sim_perception: PerceptionResult, sim_context: Context, dz_mm: float
) -> None:
    inputs = _attempt_inputs(sim_context, sim_perception)
    inputs["candidates"] = _shifted_candidates(sim_perception, dz_mm)
    with blackboard_values(**inputs):
        root = _attempt()
        tick_until_done(root, sim_context)
        record = blackboard.read_value("attempts")[-1]
        # The approach stops plate_clearance_mm above the belief: clear of a plate higher
        # than perceived, so the force guard never has to stop a position move.
        clearance = sim_context.config.insertion.plate_clearance_mm
        assert abs(record.tool_xyz[2] - (record.target_xyz[2] + clearance)) < 1e-9
        assert record.peak_force_n < sim_context.config.safety.max_force_n
        # With no plate reference a peg that fell in before touching anything cannot be
        # judged seated: the attempt may fail with the peg in, never succeed without it.
        inserted = sim_context.cell.ground_truth.inserted_hole
        if root.status == Status.SUCCESS:
            assert inserted is not None and inserted.name == "hdmi"
        else:
            assert record.outcome in ("contact", "spiral", "seat", "verify"), record
