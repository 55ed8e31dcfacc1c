"""The paper's ranking rule over Yes/No answers, and the "No probability" ablation."""

from __future__ import annotations

from collections.abc import Sequence

from bt_insert.scoring.answer import Answer


def rank(answers: Sequence[Answer]) -> list[int]:
    """Orders candidates best first: Yes by descending probability, then No by ascending.

    A confident No is the least likely match, so it goes last. Equal answers keep their
    input order, which makes the ranking deterministic.

    Args:
        answers: One answer per candidate.

    Returns:
        Candidate indices, best first.
    """

    def key(index: int) -> tuple[int, float, int]:
        answer = answers[index]
        if answer.yes:
            return (0, -answer.probability, index)
        return (1, answer.probability, index)

    return sorted(range(len(answers)), key=key)


def rank_without_probability(answers: Sequence[Answer]) -> list[int]:
    """The paper's "No probability" ablation: a match only when exactly one answer is Yes.

    Args:
        answers: One answer per candidate.

    Returns:
        ``[i]`` when candidate ``i`` is the only Yes, otherwise an empty list (no match).
    """
    yes = [index for index, answer in enumerate(answers) if answer.yes]
    return yes if len(yes) == 1 else []
