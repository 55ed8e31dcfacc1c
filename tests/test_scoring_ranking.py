"""The paper's ranking rule and the "No probability" ablation."""

from __future__ import annotations

import pytest

from bt_insert.errors import InputError
from bt_insert.scoring.answer import Answer
from bt_insert.scoring.ranking import rank, rank_without_probability


def test_several_yes_rank_by_descending_probability_before_any_no() -> None:
    answers = [
        Answer(False, 0.6),
        Answer(True, 0.7),
        Answer(True, 0.9),
        Answer(False, 0.99),
        Answer(True, 0.55),
    ]
    assert rank(answers) == [2, 1, 4, 0, 3]


def test_all_no_rank_least_confident_rejection_first() -> None:
    answers = [Answer(False, 0.9), Answer(False, 0.51), Answer(False, 0.7)]
    assert rank(answers) == [1, 2, 0]


def test_ties_keep_input_order() -> None:
    answers = [Answer(False, 0.8), Answer(True, 0.8), Answer(False, 0.8), Answer(True, 0.8)]
    assert rank(answers) == [1, 3, 0, 2]
    assert rank([]) == []


def test_no_probability_rule_needs_exactly_one_yes() -> None:
    assert rank_without_probability(
        [Answer(False, 0.9), Answer(True, 0.6), Answer(False, 0.5)]
    ) == [1]
    assert rank_without_probability([Answer(True, 0.9), Answer(True, 0.6)]) == []
    assert rank_without_probability([Answer(False, 0.9), Answer(False, 0.6)]) == []


@pytest.mark.parametrize("probability", [-0.1, 1.5, float("nan")])
def test_answer_rejects_probability_outside_unit_interval(probability: float) -> None:
    with pytest.raises(InputError, match="probability"):
        Answer(True, probability)
