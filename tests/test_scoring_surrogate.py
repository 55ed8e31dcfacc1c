"""The surrogate scorer: a VLM's identification confusions and yaw flips at set rates."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from bt_insert.config import ScoringConfig
from bt_insert.errors import ConfigError, InputError
from bt_insert.scoring.answer import Answer
from bt_insert.scoring.factory import build_scorer
from bt_insert.scoring.geometric import GeometricScorer
from bt_insert.scoring.ranking import rank
from bt_insert.scoring.surrogate import (
    PAPER_IDENTIFICATION_ACCURACY,
    SurrogateScorer,
    confusion_weights,
    opening_descriptor,
    shows_neighbour,
)
from bt_insert.testing import sim_cell_config
from bt_insert.views import View, ViewPair

SIZE = 64


def _view(w_px: int, h_px: int, tag: int, neighbour: bool = False, mm_per_px: float = 0.2) -> View:
    """A cross view: a w x h opening 4 mm deep in a plate 300 mm away; ``tag`` marks pixels."""
    mask = np.zeros((SIZE, SIZE), bool)
    top, left = (SIZE - h_px) // 2, (SIZE - w_px) // 2
    mask[top : top + h_px, left : left + w_px] = True
    depth = np.full((SIZE, SIZE), 300.0, np.float32)
    depth[mask] = 304.0
    if neighbour:
        depth[:10, :30] = 306.0  # part of another opening, in the crop's corner
    image = np.full((SIZE, SIZE, 3), 200, np.uint8)
    image[mask] = 30
    image[0, 0] = (tag % 256, tag // 256 % 256, 7)
    return View(image, "cross", mm_per_px=mm_per_px, depth_mm=depth, mask=mask)


def _pair(view: View) -> ViewPair:
    return ViewPair(view, view)


class FixedScorer:
    """Answers every query with given answers (the peg's tag picks nothing)."""

    name = "fixed"

    def __init__(self, holes: Sequence[Answer], rotations: Sequence[Answer] = ()) -> None:
        self.holes = list(holes)
        self.rotations = list(rotations)

    def score_holes(self, peg: ViewPair, holes: Sequence[ViewPair]) -> list[Answer]:
        return list(self.holes[: len(holes)])

    def score_rotations(self, peg: ViewPair, rotations: Sequence[ViewPair]) -> list[Answer]:
        return list(self.rotations[: len(rotations)])


RIGHT_FIRST = [Answer(True, 0.9), Answer(False, 0.6), Answer(False, 0.8)]
HOLES = [_pair(_view(30, 12, 1)), _pair(_view(29, 12, 2)), _pair(_view(12, 12, 3))]


def _peg(tag: int) -> ViewPair:
    return _pair(_view(30, 12, 1000 + tag))


def test_perfect_rates_leave_the_answers_alone() -> None:
    scorer = SurrogateScorer(FixedScorer(RIGHT_FIRST), identification_accuracy=1.0)
    for tag in range(20):
        assert scorer.score_holes(_peg(tag), HOLES) == RIGHT_FIRST


def test_a_confusion_puts_a_confident_wrong_yes_first_and_the_right_hole_second() -> None:
    scorer = SurrogateScorer(FixedScorer(RIGHT_FIRST), identification_accuracy=0.0)
    for tag in range(20):
        answers = scorer.score_holes(_peg(tag), HOLES)
        order = rank(answers)
        assert order[0] != 0 and order[1] == 0
        wrong = answers[order[0]]
        assert wrong.yes and wrong.probability > RIGHT_FIRST[0].probability


def test_confusions_go_to_similar_openings() -> None:
    scorer = SurrogateScorer(FixedScorer(RIGHT_FIRST), identification_accuracy=0.0)
    firsts = [rank(scorer.score_holes(_peg(tag), HOLES))[0] for tag in range(200)]
    # Hole 1 has nearly the outline of hole 0; hole 2 is a square a third its size.
    assert firsts.count(1) > 0.9 * len(firsts)
    weights = confusion_weights(HOLES, 0)
    assert weights[0] == 0.0 and weights.sum() == pytest.approx(1.0)
    assert weights[1] > 10 * weights[2]


def test_a_neighbour_in_the_crop_makes_a_confusion_likelier() -> None:
    plain = [_pair(_view(30, 12, 1)), _pair(_view(20, 12, 2)), _pair(_view(20, 12, 3))]
    crowded = [plain[0], plain[1], _pair(_view(20, 12, 3, neighbour=True))]
    assert not shows_neighbour(plain[2].cross)
    assert shows_neighbour(crowded[2].cross)
    assert confusion_weights(plain, 0)[2] == pytest.approx(confusion_weights(plain, 0)[1])
    assert confusion_weights(crowded, 0)[2] == pytest.approx(3 * confusion_weights(crowded, 0)[1])


def test_descriptor_is_at_absolute_scale() -> None:
    area, elongation = opening_descriptor(_view(30, 12, 1, mm_per_px=0.5)) or (0.0, 0.0)
    assert area == pytest.approx(30 * 12 * 0.25)
    assert elongation == pytest.approx(30 / 12, rel=0.1)
    assert opening_descriptor(View(np.zeros((8, 8, 3), np.uint8), "cross")) is None


def test_the_measured_rate_matches_the_set_rate_and_queries_repeat_exactly() -> None:
    scorer = SurrogateScorer(FixedScorer(RIGHT_FIRST), seed=3)
    n = 400
    errors = sum(rank(scorer.score_holes(_peg(tag), HOLES))[0] != 0 for tag in range(n))
    expected = n * (1 - PAPER_IDENTIFICATION_ACCURACY)
    assert abs(errors - expected) < 4 * np.sqrt(expected)  # binomial, 4 sigma
    assert scorer.score_holes(_peg(5), HOLES) == scorer.score_holes(_peg(5), HOLES)
    other_seed = SurrogateScorer(FixedScorer(RIGHT_FIRST), seed=4)
    assert [other_seed.score_holes(_peg(t), HOLES) for t in range(40)] != [
        scorer.score_holes(_peg(t), HOLES) for t in range(40)
    ]


def test_lower_accuracy_errs_on_a_superset_of_queries() -> None:
    def errors(accuracy: float) -> set[int]:
        scorer = SurrogateScorer(FixedScorer(RIGHT_FIRST), identification_accuracy=accuracy)
        return {t for t in range(100) if rank(scorer.score_holes(_peg(t), HOLES))[0] != 0}

    assert errors(0.9) <= errors(0.6) <= errors(0.3)
    assert len(errors(0.3)) > len(errors(0.9))


KEYED = [Answer(True, 0.95), Answer(False, 0.9), Answer(False, 0.7), Answer(False, 0.9)]
SYMMETRIC = [Answer(True, 0.95), Answer(False, 0.9), Answer(True, 0.94), Answer(False, 0.9)]
ROTATIONS = [_pair(_view(30, 12, 10 + r)) for r in range(4)]


def test_a_keyed_shape_is_flipped_half_a_turn() -> None:
    scorer = SurrogateScorer(FixedScorer([], KEYED), yaw_flip_rate=1.0)
    answers = scorer.score_rotations(_peg(0), ROTATIONS)
    assert rank(answers)[:2] == [2, 0]
    assert answers[2].yes and answers[2].probability > 0.95


def test_a_shape_symmetric_under_half_a_turn_is_not_flipped() -> None:
    scorer = SurrogateScorer(FixedScorer([], SYMMETRIC), yaw_flip_rate=1.0)
    assert scorer.score_rotations(_peg(0), ROTATIONS) == SYMMETRIC


def test_twelve_rotations_flip_to_the_one_six_steps_on() -> None:
    answers = [Answer(False, 0.9)] * 12
    answers[4] = Answer(True, 0.9, angle_deg=-3.0)
    answers[10] = Answer(False, 0.5, angle_deg=2.0)
    scorer = SurrogateScorer(FixedScorer([], answers), yaw_flip_rate=1.0)
    flipped = scorer.score_rotations(_peg(0), [ROTATIONS[0]] * 12)
    assert rank(flipped)[0] == 10
    assert flipped[10].angle_deg == 2.0  # the flipped view keeps its own residual


def test_rates_are_checked() -> None:
    with pytest.raises(InputError, match=r"scoring\.surrogate\.yaw_flip_rate"):
        SurrogateScorer(FixedScorer(RIGHT_FIRST), yaw_flip_rate=1.5)
    with pytest.raises(ConfigError, match=r"scoring\.surrogate\.identification_accuracy"):
        sim_cell_config(scoring__surrogate__identification_accuracy=-0.1)


def test_the_factory_wraps_the_inner_scorer() -> None:
    scorer = build_scorer(ScoringConfig(scorer="surrogate"))
    assert isinstance(scorer, SurrogateScorer)
    assert isinstance(scorer.inner, GeometricScorer)
    assert scorer.name == "surrogate(geometric)"
    assert scorer.identification_accuracy == pytest.approx(37 / 41)
