"""Closed-loop insertion against the simulated cell: the depth reference from the hole's rim,
re-localising the next attempt from what the last one felt, and demoting a wrong opening."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from bt_insert import blackboard
from bt_insert.behaviours.beliefs import demotion
from bt_insert.behaviours.context import Context
from bt_insert.behaviours.insertion import (
    Approach,
    Contact,
    HoleOpen,
    MoveBeside,
    Retract,
    Seat,
    Spiral,
    TouchPlate,
    VerifyInserted,
)
from bt_insert.motion.depth import depth_reference, uncompressed_drop
from bt_insert.records import AttemptRecord, YawHypothesis
from bt_insert.testing import PerceptionResult, blackboard_values, tick_until_done


def _inputs(
    context: Context, perception: PerceptionResult, hypotheses: int = 1
) -> dict[str, object]:
    truth = context.cell.ground_truth.scene.hole("hdmi")
    yaws = [YawHypothesis(0, 0.0, truth.yaw, True, 0.9) for _ in range(hypotheses)]
    return {**perception.values("candidates", "hole_ranking"), "yaw_hypotheses": {0: yaws}}


def _moved(
    perception: PerceptionResult, inputs: dict[str, object], dxy: tuple[float, float]
) -> list[object]:
    """The candidates with the best-ranked one's position off by ``dxy`` (a perception error)."""
    index = int(inputs["hole_ranking"][0])  # type: ignore[index]
    moved: list[object] = list(perception.candidates)
    hole = perception.candidates[index]
    moved[index] = dataclasses.replace(
        hole, centroid_world=np.add(hole.centroid_world, (dxy[0], dxy[1], 0.0))
    )
    return moved


def _attempt(yaw_rank: int = 0) -> py_trees.composites.Sequence:
    return py_trees.composites.Sequence(
        f"Attempt {yaw_rank + 1}",
        memory=True,
        children=[
            HoleOpen(0, f"Hole Open {yaw_rank + 1}"),
            Retract(f"Retract {yaw_rank + 1}"),
            Approach(0, yaw_rank),
            Contact(f"Contact {yaw_rank + 1}"),
            Spiral(f"Spiral {yaw_rank + 1}"),
            Seat(f"Seat {yaw_rank + 1}"),
            VerifyInserted(f"Verify Inserted {yaw_rank + 1}"),
        ],
    )


def _touch() -> py_trees.composites.Sequence:
    return py_trees.composites.Sequence(
        "Touch", memory=True, children=[Retract("Retract Beside"), MoveBeside(0), TouchPlate(0)]
    )


def test_the_rim_is_the_reference_within_its_band_of_the_touch_beside() -> None:
    assert depth_reference(70.1, None, 70.9, 70.1, 1.5).source == "rim"
    assert depth_reference(None, 70.2, 70.9, 70.0, 1.5).source == "earlier rim"
    assert depth_reference(68.0, None, 70.9, 68.0, 1.5).source == "beside"
    assert depth_reference(None, None, 70.9, 65.0, 1.5).height_mm == 70.9
    assert depth_reference(None, None, None, 65.0, 1.5).source == "contact"


def test_the_wrists_compression_is_not_depth() -> None:
    # 12 N on 40 N/mm reads 0.275 mm deeper than the 1 N the reference was read at.
    assert uncompressed_drop(8.275, 12.0, 1.0, 40.0) == pytest.approx(8.0)
    assert math.isnan(uncompressed_drop(math.nan, 12.0, 1.0, 40.0))


@pytest.mark.episode
def test_a_seated_plug_is_accepted_although_the_touch_beside_was_0_9_mm_off(
    sim_perception: PerceptionResult, sim_context: Context
) -> None:
    """The touch beside the hole reads 0.9 mm high (another pose, a tilted plate): judged
    from it the seated plug would be 0.9 mm too deep, past the 0.5 mm tolerance. The
    attempt, aimed 1.5 mm off as perception leaves it, lands on the hole's rim and judges
    from the rim instead."""
    inputs = _inputs(sim_context, sim_perception)
    inputs["candidates"] = _moved(sim_perception, inputs, (1.5, 0.0))
    with blackboard_values(**inputs):
        touch = _touch()
        tick_until_done(touch, sim_context)
        assert touch.status == Status.SUCCESS
        heights = dict(blackboard.read_value("plate_heights"))
        index = next(iter(heights))
        touched = heights[index]
        py_trees.blackboard.Blackboard.set(
            blackboard.KEYS["plate_heights"].path, {index: touched + 0.9}
        )
        attempt = _attempt()
        tick_until_done(attempt, sim_context)
        record = blackboard.read_value("attempts")[-1]
        assert attempt.status == Status.SUCCESS, record.reason
        assert record.outcome == "inserted"
        assert sim_context.cell.ground_truth.inserted_hole.name == "hdmi"
        assert record.reference_source == "rim"
        assert record.reference_height_mm == pytest.approx(touched, abs=0.2)


@pytest.mark.episode
def test_a_hole_4_mm_off_its_estimate_is_found_by_the_next_attempt_through_the_update(
    sim_perception: PerceptionResult, sim_context: Context
) -> None:
    """A cell calibrated to 1.2 mm (1 sigma) meets a hole 4 mm off: the first spiral, sized to
    2.45 sigma, misses it at the right yaw. The miss moves the belief's mass out of the
    disc it searched, and the next attempt's spiral, from the updated belief, reaches the
    hole."""
    belief = sim_context.config.insertion.belief
    belief.prior_sigma_mm, belief.detection_probability = 1.2, 0.95
    inputs = _inputs(sim_context, sim_perception, hypotheses=2)
    index = int(inputs["hole_ranking"][0])  # type: ignore[index]
    true_xy = np.array(sim_perception.candidates[index].centroid_world[:2], dtype=float)
    inputs["candidates"] = _moved(sim_perception, inputs, (0.0, 4.0))
    with blackboard_values(**inputs):
        first, second = _attempt(0), _attempt(1)
        tick_until_done(first, sim_context)
        records = blackboard.read_value("attempts")
        assert first.status == Status.FAILURE
        assert records[0].outcome == "spiral", records[0].reason
        before, after = records[0].belief_before, records[0].belief_after
        assert before is not None and after is not None
        assert records[0].search_radius_mm is not None
        assert records[0].search_radius_mm < 4.0 - belief.capture_mm
        tick_until_done(second, sim_context)
        records = blackboard.read_value("attempts")
        assert second.status == Status.SUCCESS, records[-1].reason
        assert sim_context.cell.ground_truth.inserted_hole.name == "hdmi"
        assert records[-1].search_radius_mm > records[0].search_radius_mm
        assert records[-1].belief_after is not None
        # The verified insertion pins the hole: the belief after it is on the true hole.
        assert math.dist(records[-1].belief_after.mode_xy_mm, true_xy) < 0.5


def test_a_plug_past_its_seated_depth_demotes_the_hole(
    sim_perception: PerceptionResult, sim_context: Context
) -> None:
    inputs = _inputs(sim_context, sim_perception, hypotheses=2)
    index = int(inputs["hole_ranking"][0])  # type: ignore[index]
    wrong = AttemptRecord(
        hole_rank=0,
        hole_index=index,
        yaw_rank=0,
        world_yaw=0.0,
        target_xyz=(0.0, 0.0, 0.0),
        outcome="seat",
        wrong_opening="the plug went 9.20 mm in, past its seated depth 6.50 mm",
    )
    assert demotion(index, [wrong]) is not None
    assert demotion(index + 1, [wrong]) is None
    with blackboard_values(**inputs, attempts=[wrong]):
        attempt = _attempt(1)
        tick_until_done(attempt, sim_context)
        assert attempt.status == Status.FAILURE
        gate = attempt.children[0]
        assert gate.status == Status.FAILURE and "demoted" in gate.feedback_message
        # Nothing moved and no attempt began.
        assert len(blackboard.read_value("attempts")) == 1
