"""Yaw beyond the 90-degree grid: the ``fine`` candidates and their ranking rule."""

from __future__ import annotations

import math

import pytest

from bt_insert import blackboard
from bt_insert.behaviours.matching import (
    FINE_ROTATIONS_DEG,
    EstimateYaw,
    hypotheses_from_ranking,
)
from bt_insert.errors import ConfigError
from bt_insert.records import YawHypothesis
from bt_insert.scoring.answer import Answer
from bt_insert.scoring.ranking import rank
from bt_insert.testing import (
    blackboard_values,
    run_perception,
    sim_cell_config,
    simulated_context,
    tick_until_done,
)


def test_fine_hypotheses_add_the_residual_and_drop_duplicates() -> None:
    answers = [Answer(False, 0.9)] * 12
    answers[1] = Answer(True, 0.9, angle_deg=-4.0)  # 30 - 4 = 26
    answers[2] = Answer(True, 0.8, angle_deg=-22.0)  # 60 - 22 = 38: the same yaw as the best
    answers[7] = Answer(True, 0.7, angle_deg=-2.0)  # 210 - 2 = 208: the flip
    hypotheses = hypotheses_from_ranking(
        10.0, answers, rank(answers), math.radians, 2, FINE_ROTATIONS_DEG, refine=True
    )
    assert [h.image_angle_deg for h in hypotheses] == pytest.approx([36.0, 218.0])
    assert [h.rotation_deg for h in hypotheses] == [30, 210]
    # Refined to within a few degrees of the rectangle's grid: taken on it.
    near_grid = [Answer(True, 0.9, angle_deg=-2.5), *answers[1:]]
    snapped = hypotheses_from_ranking(
        10.0, near_grid, [0, 1], math.radians, 2, FINE_ROTATIONS_DEG, refine=True
    )
    assert [h.image_angle_deg for h in snapped] == pytest.approx([10.0, 36.0])
    # The paper's rule: the rotation alone, the residual ignored.
    rect = hypotheses_from_ranking(10.0, answers[:4], [1, 2], math.radians, 2)
    assert [h.image_angle_deg for h in rect] == pytest.approx([100.0, 190.0])


def test_more_than_four_yaws_need_the_fine_candidates() -> None:
    with pytest.raises(ConfigError, match=r"insertion\.n_se2 = 6 exceeds the 4 .*fine"):
        sim_cell_config(insertion__n_se2=6, scoring__yaw_candidates="rect4")
    assert sim_cell_config(insertion__n_se2=6).insertion.n_se2 == 6  # fine, the default
    with pytest.raises(ConfigError, match=r"insertion\.n_se2"):
        sim_cell_config(insertion__n_se2=13, scoring__yaw_candidates="fine")


def _best_yaw_errors(scene: str, peg: str) -> tuple[dict[str, float], float]:
    # Detection, views and hole ranking do not depend on the yaw candidates: perception
    # runs once, and each mode estimates the yaw from what it found.
    found = run_perception(sim_cell_config(scene=scene, peg=peg, seed=0))
    name = found.hole_names[found.hole_ranking[0]]
    assert name == peg
    hole = found.truth.scene.hole(peg)
    errors = {}
    for mode in ("rect4", "fine"):
        config = sim_cell_config(scene=scene, peg=peg, seed=0, scoring__yaw_candidates=mode)
        with simulated_context(config) as context, blackboard_values(**found.values()):
            estimate = EstimateYaw(hole_rank=0)
            tick_until_done(estimate, context)
            best: YawHypothesis = blackboard.read_value("yaw_hypotheses")[0][0]
        errors[mode] = hole.yaw_error_deg(best.world_yaw)
    # What the hole's lead-in can turn a peg by, as the evaluation judges it.
    return errors, hole.spec.capture_yaw_deg


@pytest.mark.episode
@pytest.mark.parametrize(("scene", "peg"), [("printed", "keyed-disc"), ("puzzle", "leaf")])
def test_a_key_off_the_rectangle_grid_is_found_by_the_fine_candidates(scene: str, peg: str) -> None:
    errors, capture = _best_yaw_errors(scene, peg)
    # Every 90-degree hypothesis of the rectangle misses the mating yaw by more than the
    # lead-in corrects; the refined ones land within 4 degrees. (A large piece's lead-in
    # turns it by less: the leaf's 3.2 degrees, which the refinement misses by 0.6.)
    assert errors["rect4"] > 2 * capture
    assert errors["fine"] < 4.0
