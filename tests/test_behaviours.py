"""Each behaviour ticked on its own against the simulated cell: success, failure, preemption."""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import py_trees
import pytest
from episode_support import hole_index_of, sim_config, start_context, tick_until_done
from py_trees.common import Status

from bt_insert import blackboard
from bt_insert.behaviours.base import MotionBehaviour
from bt_insert.behaviours.context import Context
from bt_insert.behaviours.insertion import Approach, Contact, Retract, Spiral, VerifyInserted
from bt_insert.behaviours.matching import EstimateYaw, RankHoles
from bt_insert.behaviours.perception import CaptureViews, DetectHoles, MoveToOverview
from bt_insert.behaviours.safety import ForceGuard
from bt_insert.geometry import angle_difference
from bt_insert.trees.insertion import create_perceive

PERCEPTION_KEYS = (
    "overview",
    "candidates",
    "peg_views",
    "hole_views",
    "hole_answers",
    "hole_ranking",
)


@pytest.fixture(scope="module")
def perceived() -> Iterator[dict[str, Any]]:
    """Runs the perception sequence once; tests reuse its blackboard values."""
    py_trees.blackboard.Blackboard.clear()
    context = start_context(sim_config())
    root = create_perceive()
    tick_until_done(root, context)
    assert root.status == Status.SUCCESS, root.tip().feedback_message
    values = {name: blackboard.read_value(name) for name in PERCEPTION_KEYS}
    values["truth"] = context.cell.ground_truth
    context.loop.close()
    context.cell.close()
    yield values


@pytest.fixture
def context() -> Iterator[Context]:
    context = start_context(sim_config())
    yield context
    context.worker.close()
    context.loop.close()
    context.cell.close()


def _restore(values: dict[str, Any], *names: str) -> None:
    for name in names:
        py_trees.blackboard.Blackboard.set(blackboard.KEYS[name].path, values[name])


def _tick_some(tree: py_trees.trees.BehaviourTree, context: Context, ticks: int) -> None:
    for _ in range(ticks):
        tree.tick()
        context.worker.drain()
        context.loop.step(context.config.cycles_per_tick)


def test_move_to_overview_succeeds(context: Context) -> None:
    behaviour = MoveToOverview()
    tick_until_done(behaviour, context)
    assert behaviour.status == Status.SUCCESS
    camera = context.cell.robot.read_pose() @ context.cell.T_tool_camera
    assert camera[2, 3] == pytest.approx(context.config.detection.overview_height_mm, abs=0.1)


def test_preempted_motion_brakes_to_rest_without_a_jump(context: Context) -> None:
    behaviour = MoveToOverview()
    tree = py_trees.trees.BehaviourTree(behaviour)
    tree.setup(context=context)
    _tick_some(tree, context, 8)
    assert behaviour.status == Status.RUNNING and context.loop.moving
    previous = context.loop.commanded.position.copy()
    behaviour.stop(Status.INVALID)
    assert "preempted" in behaviour.feedback_message
    steps = []
    for _ in range(2000):
        context.loop.step(1)
        position = context.loop.commanded.position.copy()
        steps.append(np.linalg.norm(position - previous))
        previous = position
        if not context.loop.moving:
            break
    assert not context.loop.moving
    cycle_mm = context.config.motion.max_velocity_mm_s * context.loop.cycle_time
    assert max(steps) <= cycle_mm * 1.01
    assert all(b <= a + 1e-6 for a, b in itertools.pairwise(steps[5:]))


def test_detect_holes_finds_every_hole_and_fails_over_an_empty_table() -> None:
    context = start_context(sim_config())
    try:
        tick_until_done(MoveToOverview(), context)
        detect = DetectHoles()
        tick_until_done(detect, context)
        assert detect.status == Status.SUCCESS
        assert len(blackboard.read_value("candidates")) == 3
    finally:
        context.loop.close()
        context.cell.close()
    py_trees.blackboard.Blackboard.clear()
    empty = start_context(sim_config(detection__overview_xy_mm=[0.0, 400.0]))
    try:
        tick_until_done(MoveToOverview(), empty)
        detect = DetectHoles()
        tick_until_done(detect, empty)
        assert detect.status == Status.FAILURE
        assert "no hole candidates" in detect.feedback_message
    finally:
        empty.loop.close()
        empty.cell.close()


def test_perception_ranks_the_mating_hole_first(
    perceived: dict[str, Any], context: Context
) -> None:
    hdmi = hole_index_of(context, "hdmi", perceived["candidates"])
    assert perceived["hole_ranking"][0] == hdmi
    assert len(perceived["hole_views"]) == 3
    assert perceived["peg_views"].cross.mm_per_px is not None


def test_rank_holes_fails_without_views(context: Context, perceived: dict[str, Any]) -> None:
    _restore(perceived, "peg_views")
    py_trees.blackboard.Blackboard.set(blackboard.KEYS["hole_views"].path, [])
    behaviour = RankHoles()
    tick_until_done(behaviour, context)
    assert behaviour.status == Status.FAILURE
    assert "no hole views" in behaviour.feedback_message


def test_estimate_yaw_matches_the_true_hole_yaw(
    perceived: dict[str, Any], context: Context
) -> None:
    _restore(perceived, "candidates", "peg_views", "hole_views", "hole_ranking")
    behaviour = EstimateYaw(0)
    tick_until_done(behaviour, context)
    assert behaviour.status == Status.SUCCESS
    best = blackboard.read_value("yaw_hypotheses")[0][0]
    truth = context.cell.ground_truth.scene.hole("hdmi")
    assert abs(math.degrees(angle_difference(best.world_yaw, truth.yaw))) < 4.0


def test_estimate_yaw_fails_for_a_rank_beyond_the_candidates(
    perceived: dict[str, Any], context: Context
) -> None:
    _restore(perceived, "candidates", "peg_views", "hole_views", "hole_ranking")
    behaviour = EstimateYaw(5)
    tick_until_done(behaviour, context)
    assert behaviour.status == Status.FAILURE
    assert "no hole of rank 6" in behaviour.feedback_message


def _attempt(
    context: Context, perceived: dict[str, Any], yaw_offset: float = 0.0
) -> py_trees.composites.Sequence:
    _restore(perceived, "candidates", "hole_ranking")
    truth = context.cell.ground_truth.scene.hole("hdmi")
    from bt_insert.records import YawHypothesis

    hypothesis = YawHypothesis(0, 0.0, truth.yaw + yaw_offset, True, 0.9)
    py_trees.blackboard.Blackboard.set(blackboard.KEYS["yaw_hypotheses"].path, {0: [hypothesis]})
    return py_trees.composites.Sequence(
        "Attempt",
        memory=True,
        children=[Retract(), Approach(0, 0), Contact(), Spiral(), VerifyInserted()],
    )


def test_attempt_inserts_the_peg(perceived: dict[str, Any], context: Context) -> None:
    root = _attempt(context, perceived)
    tick_until_done(root, context)
    assert root.status == Status.SUCCESS, [c.feedback_message for c in root.children]
    assert context.cell.ground_truth.inserted_hole.name == "hdmi"
    record = blackboard.read_value("attempts")[-1]
    assert record.outcome == "inserted" and blackboard.read_value("inserted") is True


def test_attempt_at_a_wrong_yaw_fails_in_contact_or_spiral(
    perceived: dict[str, Any], context: Context
) -> None:
    root = _attempt(context, perceived, yaw_offset=math.pi / 2)
    context.config.insertion.spiral.turns = 2.0  # a short search keeps the test fast
    tick_until_done(root, context)
    assert root.status == Status.FAILURE
    record = blackboard.read_value("attempts")[-1]
    assert record.outcome in ("contact", "spiral")
    assert context.cell.ground_truth.inserted_hole is None


def test_preempted_spiral_stops_the_robot(perceived: dict[str, Any], context: Context) -> None:
    root = _attempt(context, perceived, yaw_offset=math.pi / 2)
    tree = py_trees.trees.BehaviourTree(root)
    tree.setup(context=context)
    spiral = root.children[3]
    for _ in range(5000):
        _tick_some(tree, context, 1)
        if spiral.status == Status.RUNNING and context.loop.commanded.velocity[:2].any():
            break
    assert spiral.status == Status.RUNNING
    root.stop(Status.INVALID)
    assert isinstance(spiral, MotionBehaviour) and spiral.handle.status.name == "CANCELLED"
    for _ in range(500):
        context.loop.step(1)
        if not context.loop.moving:
            break
    assert not context.loop.moving


def test_force_guard_runs_while_safe_and_fails_on_overload(context: Context) -> None:
    guard = ForceGuard()
    tree = py_trees.trees.BehaviourTree(guard)
    tree.setup(context=context)
    _tick_some(tree, context, 3)
    assert guard.status == Status.RUNNING
    context.cell.ground_truth.inject_force(40.0, 0.5)
    context.loop.step(2)
    tree.tick()
    assert guard.status == Status.FAILURE
    assert "above safety.max_force_n" in guard.feedback_message
    assert "above safety.max_force_n" in blackboard.read_value("safety_fault")


def test_capture_views_preempted_cancels_its_move(
    perceived: dict[str, Any], context: Context
) -> None:
    _restore(perceived, "candidates")
    behaviour = CaptureViews()
    tree = py_trees.trees.BehaviourTree(behaviour)
    tree.setup(context=context)
    _tick_some(tree, context, 5)
    assert behaviour.status == Status.RUNNING
    behaviour.stop(Status.INVALID)
    assert behaviour.handle.status.name == "CANCELLED"
